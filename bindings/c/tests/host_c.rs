//! The host C test: `tests/host_vd1.c` compiled with the system C compiler (`cc`, or `$CC`)
//! against `include/imm_control.h` and the host static library `libimm_control_c.a` that
//! cargo built next to this test, run, and its velocity RMSE compared with
//! `imm_sim::closed_loop::simulate` of the same scenario (the loop of
//! `crates/imm-sim/src/closed_loop.rs`: start on the flat reference, a tick every 0.5 ms
//! sampling the error before the update, 5 RK4 steps of 0.1 ms); the fixed-gain design
//! against the Rust firmware's frozen-gain law on its own vd1 loop
//! (`examples/firmware/src/scenario.rs`, included here).

// The firmware crate lints its own file.
#[allow(clippy::all)]
#[path = "../../../examples/firmware/src/scenario.rs"]
mod scenario;

use imm_core::control::{Design, GainPolicy};
use imm_core::reference::vd1;
use imm_sim::closed_loop::{SimConfig, simulate};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Relative agreement of the C program's RMSE with imm-sim's. Both run the same f64
/// operations in the same order; the only differences are the summation of the squared
/// errors (identical order) and the printing with 17 significant digits, so they agree to
/// rounding (issue 22 asks for 1e-9).
const RMSE_REL_TOL: f64 = 1e-9;

/// The host static library cargo built for this test: `deps/libimm_control_c-<hash>.a` (a
/// dependency's artifacts stay in `deps/`; `libimm_control_c.a` in the profile directory is
/// only written by a build of the library itself and may be stale), the newest of them.
fn staticlib() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("deps dir");
    let profile = deps.parent().unwrap_or(deps);
    let mut found: Vec<(std::time::SystemTime, PathBuf)> = Vec::new();
    let mut look = |dir: &Path, hashed: bool| {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let hit = if hashed {
                name.starts_with("libimm_control_c-") && name.ends_with(".a")
            } else {
                name == "libimm_control_c.a"
            };
            if let (true, Ok(t)) = (hit, e.metadata().and_then(|m| m.modified())) {
                found.push((t, e.path()));
            }
        }
    };
    look(deps, true);
    look(profile, false);
    found.into_iter().max_by_key(|(t, _)| *t).map(|(_, p)| p).unwrap_or_else(|| {
        panic!("libimm_control_c*.a not found in {} or {}", deps.display(), profile.display())
    })
}

/// Compiles `src` (relative to the crate) with the system C compiler into the test's temp dir.
fn compile(src: &str, name: &str) -> PathBuf {
    compile_with(src, name, &[])
}

/// [`compile`] with extra compiler arguments.
fn compile_with(src: &str, name: &str, extra: &[String]) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let status = Command::new(&cc)
        .args(["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(root.join("include"))
        .args(extra)
        .arg(root.join(src))
        .arg(staticlib())
        .args(["-lm", "-lpthread", "-ldl", "-o"])
        .arg(&out)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {cc}: {e}"));
    assert!(status.success(), "{cc} failed on {src}: {status}");
    out
}

/// Runs the program with the design argument; returns (rmse_v, ticks) of its RESULT line.
fn run(exe: &Path, design: u32) -> (f64, u64) {
    run_args(exe, &[design.to_string()])
}

/// Runs the program with `args` (the design and optionally the tick count).
fn run_args(exe: &Path, args: &[String]) -> (f64, u64) {
    let design = &args[0];
    let o = Command::new(exe).args(args).output().expect("run host_vd1");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "design {design}: {}\n{stdout}{}", o.status, {
        String::from_utf8_lossy(&o.stderr)
    });
    print!("{stdout}");
    let line = stdout.lines().find(|l| l.starts_with("RESULT ")).expect("RESULT line");
    let field = |key: &str| {
        line.split_whitespace()
            .find_map(|kv| kv.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {line}"))
            .to_string()
    };
    (field("rmse_v=").parse().expect("rmse_v"), field("ticks=").parse().expect("ticks"))
}

fn sim_rmse_v(policy: GainPolicy) -> (f64, u64) {
    let cfg = SimConfig {
        design: Design { policy, ..Design::paper_default() },
        ..SimConfig::nominal("vd1", vd1())
    };
    let ticks = imm_sim::closed_loop::ClosedLoop::new(cfg.clone()).expect("config").ticks();
    (simulate(cfg).expect("simulate").metrics.rmse[3], ticks)
}

#[test]
fn c_program_matches_imm_sim_paper_designs() {
    let exe = compile("tests/host_vd1.c", "host_vd1");
    for (design, policy) in [
        (imm_control_c::IMM_DESIGN_PAPER_EVERY_TICK, GainPolicy::EveryTick),
        (imm_control_c::IMM_DESIGN_PAPER_WARM, GainPolicy::Warm),
        (imm_control_c::IMM_DESIGN_PAPER_FROZEN, GainPolicy::Frozen),
    ] {
        let (c_rmse, c_ticks) = run(&exe, design);
        let (sim_rmse, sim_ticks) = sim_rmse_v(policy);
        println!("design {design}: C rmse_v {c_rmse:e}, imm-sim {sim_rmse:e}");
        assert_eq!(c_ticks, sim_ticks);
        let rel = (c_rmse - sim_rmse).abs() / sim_rmse.abs();
        assert!(rel <= RMSE_REL_TOL, "design {design}: C {c_rmse:e} vs sim {sim_rmse:e}");
    }
}

#[test]
fn c_program_runs_the_robust_design() {
    let exe = compile("tests/host_vd1.c", "host_vd1_robust");
    let (rmse, ticks) = run(&exe, imm_control_c::IMM_DESIGN_ROBUST);
    assert!(rmse.is_finite() && ticks > 0, "{rmse} {ticks}");
}

/// The Rust firmware's frozen-gain run in f64: its vd1 loop (`examples/firmware/src/scenario.rs`
/// `run`: flat start, `ticks` ticks of 0.5 ms, the error sampled before the update, 5 RK4
/// steps of 0.1 ms) with its `FrozenGain::baseline`; the velocity RMSE.
fn firmware_frozen_gain_rmse_v(ticks: u32) -> f64 {
    use scenario::TickController;
    let plant = imm_core::ImmServo::new(imm_core::ImmParams::<f64>::default()).expect("plant");
    let profile = vd1::<f64>();
    let mut law = scenario::FrozenGain::baseline(&plant);
    let mut x = plant.flat_reference(&profile.sample(0.0)).x;
    let mut sq = 0.0;
    for k in 0..ticks {
        let t = 5e-4 * f64::from(k as f32);
        let s = profile.sample(t);
        let r = plant.flat_reference(&s);
        let o = law.update(t, &x, &s, &r);
        sq += (x[3] - r.x[3]) * (x[3] - r.x[3]);
        let u = nalgebra::Vector1::new(o.u);
        for _ in 0..5 {
            x = imm_core::rk4_step(&plant, &x, &u, 1e-4);
        }
    }
    (sq / f64::from(ticks)).sqrt()
}

/// `IMM_DESIGN_GAIN` with the default gain (`imm_config_default`: the firmware's
/// `FROZEN_GAIN_SI`) over the firmware's 3640 ticks equals the Rust firmware's frozen-gain
/// run in f64 (the same law, plant, RK4 with h = ts / 5 = 1e-4 s exactly in f64, sampling).
#[test]
fn c_program_gain_design_matches_the_firmware_frozen_gain() {
    let exe = compile("tests/host_vd1.c", "host_vd1_gain");
    let ticks = 3640;
    let args = [imm_control_c::IMM_DESIGN_GAIN.to_string(), ticks.to_string()];
    let (c_rmse, c_ticks) = run_args(&exe, &args);
    let fw = firmware_frozen_gain_rmse_v(ticks);
    println!("gain design: C rmse_v {c_rmse:e}, firmware frozen_gain (f64) {fw:e}");
    assert_eq!(c_ticks, u64::from(ticks));
    let rel = (c_rmse - fw).abs() / fw;
    assert!(rel <= RMSE_REL_TOL, "C {c_rmse:e} vs firmware {fw:e}");
}

/// A machine the repository does not ship: the default axis at 0.5 ms (the configuration
/// `host_vd1.c` runs) with other robust-design settings: weights, a pressure limit, fewer
/// ADMM iterations, the plan engaged whenever predicted.
const MACHINE: &str = r#"
name = "host-test"
[controller]
design = "robust"
q = [0.02, 0.1, 1.0, 50.0]
r = 0.3
p_max = 4.0e6
admm_iterations = 5
engagement = "when_predicted"
[estimator]
sensors = ["speed", "pressure", "position", "velocity"]
"#;

/// The exported design of [`MACHINE`] (`imm-sim design --emit c`, in process) loaded by
/// `imm_init_robust_stored` in the C program (`host_vd1.c stored`) equals the f64 constrained
/// tracker imm-sim designs for the machine (`design_export::constrained_tracker`), run in Rust
/// on the loop of `host_vd1.c` (flat start, the error sampled before the update, 5 RK4 steps
/// of ts / 5), to [`RMSE_REL_TOL`]: the f64 literals of the export round-trip exactly.
#[test]
fn c_program_runs_an_exported_robust_design() {
    use imm_sim::design_export::{self, Emit};
    let m = design_export::parse(MACHINE, "<host-test>", "host-test").expect("machine");
    let e = design_export::design(&m).expect("design");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("exported_robust");
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let header = dir.join("design.h");
    std::fs::write(&header, design_export::emit(&e, Emit::C).expect("emit")).expect("write");
    let define = format!("-DIMM_DESIGN_FILE=\"{}\"", header.display());
    let exe = compile_with("tests/host_vd1.c", "host_vd1_stored", &[define]);
    let (c_rmse, c_ticks) = run_args(&exe, &["stored".to_string()]);

    let rcfg = m.robust.expect("robust machine");
    let mut c = design_export::constrained_tracker(&rcfg).expect("constrained tracker");
    let plant = imm_core::ImmServo::new(imm_core::ImmParams::<f64>::default()).expect("plant");
    assert_eq!(rcfg.model, *plant.params(), "the machine is the default axis");
    let profile = vd1::<f64>();
    let ts = 5e-4;
    assert_eq!(rcfg.timing.ts, ts);
    let ticks = (profile.duration() / ts - 1e-9).ceil() as u64;
    let mut x = plant.flat_reference(&profile.sample(0.0)).x;
    let mut sq = 0.0;
    for k in 0..ticks {
        let t = k as f64 * ts;
        let o = c.update(&x, &profile, t);
        sq += (x[3] - o.reference.x[3]) * (x[3] - o.reference.x[3]);
        let u = nalgebra::Vector1::new(o.u);
        for _ in 0..5 {
            x = imm_core::rk4_step(&plant, &x, &u, ts / 5.0);
        }
    }
    let rust = (sq / ticks as f64).sqrt();
    println!("exported robust design: C rmse_v {c_rmse:e}, Rust f64 tracker {rust:e}");
    assert_eq!(c_ticks, ticks);
    let rel = (c_rmse - rust).abs() / rust;
    assert!(rel <= RMSE_REL_TOL, "C {c_rmse:e} vs Rust {rust:e}");
}

/// What `host_cycle.c` prints, or the Rust f64 cycle computes the same way: ticks, the first
/// tick not filling, the command RMS \[V\], the end pressure \[Pa\] and the RMS of the pressure
/// error to the holding reference over the holding ticks \[Pa\].
#[derive(Debug)]
struct CycleResult {
    ticks: u64,
    first_hold: u64,
    values: [f64; 3],
}

fn run_cycle_program(exe: &Path, args: &[&str]) -> CycleResult {
    let o = Command::new(exe).args(args).output().expect("run host_cycle");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{stdout}{}", o.status, String::from_utf8_lossy(&o.stderr));
    print!("{stdout}");
    let line = stdout.lines().find(|l| l.starts_with("RESULT ")).expect("RESULT line");
    let field = |key: &str| -> String {
        line.split_whitespace()
            .find_map(|kv| kv.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in {line}"))
            .to_string()
    };
    CycleResult {
        ticks: field("ticks=").parse().unwrap(),
        first_hold: field("first_hold=").parse().unwrap(),
        values: ["u_rms=", "p_end=", "hold_rms="].map(|k| field(k).parse().unwrap()),
    }
}

/// The loop of `host_cycle.c` on imm-core's `CycleController20` in f64 (the plate cycle on
/// the default axis with `FL = 0`, the fill designed as `fill`).
fn rust_cycle(fill: imm_core::control::ConstrainedDesign<f64>) -> CycleResult {
    use imm_core::control::{
        CycleController20, CycleDesign, DEFAULT_STROKE_DELTA, HoldDesign, Phase, SwitchoverDesign,
    };
    use imm_core::{InjectionPlant, MeltModel, ProcessParams, Stage, VelocityProfile};
    let axis = imm_core::ImmServo::new(imm_core::ImmParams { fl: 0.0, ..Default::default() })
        .expect("axis");
    let st = [Stage { velocity: 0.06, stroke: 0.040 }, Stage { velocity: 0.03, stroke: 0.025 }];
    let profile = VelocityProfile::multi_stage(&st, 0.03, false).expect("profile");
    let design = CycleDesign {
        fill,
        process: ProcessParams::default(),
        switchover: SwitchoverDesign { stroke: Some(0.062), pressure: None, time: None },
        hold: HoldDesign::new(&[(3.0e6, 0.5)], 0.03).expect("hold"),
        stroke_delta: DEFAULT_STROKE_DELTA,
    };
    let mut c = CycleController20::new(axis, profile, design).expect("cycle");
    let melt = MeltModel::new(ProcessParams::default(), 0.084).expect("melt");
    let plant = InjectionPlant::new(axis, melt);
    let mut x = plant.rest_state(0.0);
    let ts = 5e-4;
    let (mut su, mut sp, mut ticks, mut hold, mut first_hold) = (0.0, 0.0, 0u64, 0u64, 0u64);
    for k in 0..6000u64 {
        let t = ts * f64::from(k as f32);
        let o = c.update(&nalgebra::Vector4::new(x[0], x[1], x[2], x[3]), t);
        ticks += 1;
        su += o.u * o.u;
        if o.phase != Phase::Fill && first_hold == 0 {
            first_hold = k;
        }
        match o.phase {
            Phase::Hold => {
                sp += (x[1] - o.hold_reference) * (x[1] - o.hold_reference);
                hold += 1;
            }
            Phase::Done => break,
            Phase::Fill => {}
        }
        let u = nalgebra::Vector1::new(o.u);
        for _ in 0..5 {
            x = imm_core::rk4_step(&plant, &x, &u, ts / 5.0);
        }
    }
    let values = [(su / ticks as f64).sqrt(), x[1], (sp / hold as f64).sqrt()];
    CycleResult { ticks, first_hold, values }
}

fn assert_cycle_equal(c: &CycleResult, r: &CycleResult, what: &str) {
    println!("{what}: C {c:?}, Rust f64 {r:?}");
    assert_eq!((c.ticks, c.first_hold), (r.ticks, r.first_hold), "{what}");
    for (a, b) in c.values.iter().zip(&r.values) {
        assert!((a - b).abs() <= RMSE_REL_TOL * b.abs(), "{what}: C {a:e} vs Rust {b:e}");
    }
}

/// The Rust firmware's cycle scenario as a C program (`host_cycle.c`), designed on the target
/// and from the exported cycle design of [`MACHINE`] (not shipped; `IMM_CYCLE_DESIGN` of
/// `imm-sim design --emit c`), equals imm-core's f64 `CycleController20` on the same loop:
/// ticks, switchover tick, command RMS, end pressure and holding-pressure error to 1e-9
/// relative.
#[test]
fn c_program_runs_the_cycle() {
    use imm_core::control::ConstrainedDesign;
    use imm_sim::design_export::{self, Emit};
    let exe = compile("tests/host_cycle.c", "host_cycle");
    let on_target = run_cycle_program(&exe, &[]);
    let fill =
        ConstrainedDesign { reanchor_position: false, ..ConstrainedDesign::with_period(5e-4) };
    assert_cycle_equal(&on_target, &rust_cycle(fill), "designed on target");

    let m = design_export::parse(MACHINE, "<host-test>", "host-test").expect("machine");
    let e = design_export::design(&m).expect("design");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("exported_cycle");
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let header = dir.join("design.h");
    std::fs::write(&header, design_export::emit(&e, Emit::C).expect("emit")).expect("write");
    let define = format!("-DIMM_DESIGN_FILE=\"{}\"", header.display());
    let exe = compile_with("tests/host_cycle.c", "host_cycle_stored", &[define]);
    let stored = run_cycle_program(&exe, &["stored"]);
    let mut rcfg = m.robust.expect("robust machine");
    rcfg.model.fl = 0.0;
    let c = design_export::constrained_tracker(&rcfg).expect("fill tracker");
    assert_cycle_equal(&stored, &rust_cycle(*c.design()), "exported machine");
}

/// Where the minimal example must end [m]: within 1 mm of vd1's stroke at 1.82 s (the
/// reference's 0.075225 m; the paper design tracks it to a few um).
const README_END: (f64, f64) = (0.075225, 1e-3);

/// The README's minimal example (the first C block after "## Minimal example") compiles with
/// `-Wall -Wextra -Werror` against the host library, runs, and ends on the stroke.
#[test]
fn readme_minimal_example_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md");
    let section = &readme[readme.find("## Minimal example").expect("the section")..];
    let start = section.find("```c\n").expect("a C block") + "```c\n".len();
    let code = &section[start..start + section[start..].find("```").expect("its end")];
    let src = Path::new(env!("CARGO_TARGET_TMPDIR")).join("readme_minimal.c");
    std::fs::write(&src, code).unwrap();
    let exe = compile(src.to_str().unwrap(), "readme_minimal");
    let o = Command::new(&exe).output().expect("run the README example");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}: {stdout}", o.status);
    let y: f64 = stdout
        .trim()
        .strip_prefix("end of stroke ")
        .and_then(|r| r.strip_suffix(" m"))
        .expect("its line")
        .parse()
        .unwrap();
    println!("README example: end of stroke {y} m");
    assert!((y - README_END.0).abs() <= README_END.1, "{y}");
}
