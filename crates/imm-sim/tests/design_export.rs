//! `imm-sim design`: machine files and exported designs (C header, Rust module, JSON).
//!
//! For the shipped default machine and for a heavier axis written here (mt 80 kg, fl 12 kN,
//! ts 1 ms): the JSON written by the CLI equals the in-process design, the C header compiles
//! with the system C compiler (`cc -std=c99 -Wall -Werror -fsyntax-only`), the Rust module
//! compiles with `rustc --crate-type lib --edition 2021`, and a bad field is an error naming it.
//! The C header's `IMM_ROBUST_DESIGN` compiles after the C API's `imm_control.h` (bindings/c)
//! for the host (double) and for the target (`IMM_TARGET_NONE`, float); for the default machine
//! its f32 values are bit for bit the constants the Rust firmware's build.rs stores and the
//! settings its f32 `ConstrainedDesign::with_period` computes.

use imm_core::control::{ConstrainedTracker20, RobustTracker};
use imm_core::{ImmParams, ImmServo};
use imm_sim::design_export::{self, DesignExport};
use std::path::{Path, PathBuf};
use std::process::Command;

/// JSON round trip of f64: serde_json writes the shortest representation that parses back to
/// the same value, so 1e-15 relative (a few ulp) is the brief's bound with margin to spare.
const REL_TOL: f64 = 1e-15;

const HEAVY: &str = r#"
name = "heavy"
description = "A heavier axis: 80 kg, 12 kN load, 1 ms period"
[plant]
mt = 80.0
fl = 12.0e3
[controller]
design = "robust"
[estimator]
sensors = ["speed", "pressure", "position", "velocity"]
[timing]
ts = 1e-3
"#;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imm-design-export-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn imm_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_imm-sim")).args(args).output().unwrap()
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= REL_TOL * a.abs().max(b.abs())
}

fn flat(v: &serde_json::Value, out: &mut Vec<f64>) {
    match v {
        serde_json::Value::Number(n) => out.push(n.as_f64().unwrap()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| flat(x, out)),
        serde_json::Value::Object(o) => o.values().for_each(|x| flat(x, out)),
        _ => {}
    }
}

/// Emits all three formats of `machine` and checks them; returns the parsed JSON.
fn check_machine(machine: &Path, dir: &Path) -> DesignExport {
    let m = machine.to_str().unwrap();
    // JSON: equal to the in-process design
    let json_path = dir.join("design.json");
    let o = imm_sim(&["design", m, "--emit", "json", "-o", json_path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&json_path).unwrap();
    let parsed: DesignExport = serde_json::from_str(&text).unwrap();
    let inproc = design_export::design(&design_export::load(machine).unwrap()).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    flat(&serde_json::from_str(&text).unwrap(), &mut a);
    flat(&serde_json::to_value(&inproc).unwrap(), &mut b);
    assert_eq!(a.len(), b.len());
    assert!(a.len() > 200, "{} numbers", a.len());
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(close(*x, *y), "number {i}: {x} vs {y}");
    }
    assert_eq!(parsed.source_fnv1a64, inproc.source_fnv1a64);

    // independently of the export code: the paper gain and the constrained tracker's gains
    let cfg = &design_export::load(machine).unwrap().paper;
    let model = ImmServo::new(cfg.model).unwrap();
    let t = RobustTracker::new(model, cfg.design).unwrap();
    for j in 0..4 {
        assert!(close(parsed.paper.gain[j], t.design_gain()[j]));
    }
    let r = parsed.robust.as_ref().expect("robust section");
    let rcfg = design_export::load(machine).unwrap().robust.unwrap();
    let c: ConstrainedTracker20<f64> = design_export::constrained_tracker(&rcfg).unwrap();
    for j in 0..4 {
        assert!(close(r.gain[j], c.gain()[j]));
        assert!(close(r.k_inf[j], c.cache().k_inf[j]));
        for i in 0..5 {
            assert!(close(r.kalman[i][j], c.observer().load_observer().gain()[(i, j)]));
        }
    }
    assert_eq!(r.k.len(), 20);
    assert!(r.transition.is_some(), "the default robust design estimates the mass");
    let pm = parsed.paper.margins.unwrap();
    let rm = r.margins.unwrap();
    assert!(pm.spectral_radius < 1.0 && rm.spectral_radius < 1.0);
    assert!(pm.gain_low < 1.0 && pm.gain_high > 1.0 && rm.gain_low < 1.0 && rm.gain_high > 1.0);

    // C header: compiles; a program using it too
    let h = dir.join("imm_design.h");
    let o = imm_sim(&["design", m, "--emit", "c", "-o", h.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let header = std::fs::read_to_string(&h).unwrap();
    assert!(header.contains(&format!("FNV-1a 64: {}", inproc.source_fnv1a64)));
    let c_main = dir.join("main.c");
    std::fs::write(
        &c_main,
        "#include \"imm_design.h\"\nint main(void) {\n  float s = IMM_TS + IMM_PAPER_GAIN[3];\n\
         #if IMM_HAS_ROBUST\n  s += IMM_ROBUST_K[IMM_ROBUST_HORIZON - 1][3] + IMM_ROBUST_KALMAN[4][3];\n\
         #endif\n  return s > 0.0f ? 0 : 1;\n}\n",
    )
    .unwrap();
    let o = Command::new("cc")
        .args(["-std=c99", "-Wall", "-Werror", "-fsyntax-only"])
        .arg(&c_main)
        .output()
        .expect("the system C compiler `cc`");
    assert!(o.status.success(), "cc: {}", String::from_utf8_lossy(&o.stderr));
    // after the C API's header: the struct initialiser, for the host and for the target
    let c_api = dir.join("api.c");
    std::fs::write(
        &c_api,
        "#include \"imm_control.h\"\n#include \"imm_design.h\"\n\
         int main(void) {\n  ImmConfig cfg;\n  imm_config_default(&cfg);\n  cfg.plant = IMM_PLANT;\n\
         cfg.u_min = IMM_PLANT_U_MIN;\n  cfg.u_max = IMM_PLANT_U_MAX;\n  cfg.ts = IMM_PLANT_TS;\n\
         cfg.paper = IMM_PAPER_DESIGN;\n\
         return IMM_ROBUST_DESIGN.k[19][3] > 0 && \
         IMM_CYCLE_DESIGN.hold_gain[2] > 0 && cfg.ts > 0 ? 0 : 1;\n}\n",
    )
    .unwrap();
    // the machine's plant, limits and period for ImmConfig: f32 (target) and f64 (host) values
    let p = &inproc.plant;
    for (n, v) in [("mt", p.mt), ("fl", p.fl), ("beta_e", p.beta_e), ("ct", p.ct)] {
        assert!(header.contains(&format!("    .{n} = {:?}f,", v as f32)), "{n}");
        assert!(header.contains(&format!("    .{n} = {v:?},")), "{n}");
    }
    for (n, v) in [("U_MAX", p.u_max), ("TS", inproc.ts)] {
        assert!(header.contains(&format!("IMM_PLANT_{n} = {:?}f;", v as f32)), "{n}");
        assert!(header.contains(&format!("IMM_PLANT_{n} = {v:?};")), "{n}");
    }
    // the paper design's settings for ImmConfig::paper: f32 (target) and f64 (host) values
    let d = &inproc.paper;
    for (n, v) in [("r", d.r), ("rho", d.rho), ("design_velocity", d.design_velocity)] {
        assert!(header.contains(&format!("    .{n} = {:?}f,", v as f32)), "{n}");
        assert!(header.contains(&format!("    .{n} = {v:?},")), "{n}");
    }
    for (n, v) in [("q", d.q), ("n", d.n), ("scale", d.scale)] {
        let f32s: Vec<String> = v.iter().map(|x| format!("{:?}f", *x as f32)).collect();
        let f64s: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        assert!(header.contains(&format!("    .{n} = {{{}}},", f32s.join(", "))), "{n}");
        assert!(header.contains(&format!("    .{n} = {{{}}},", f64s.join(", "))), "{n}");
    }
    let ff = u8::from(d.feedforward);
    assert!(header.contains(&format!("    .feedforward = {ff}u,")));
    assert!(header.contains(&format!("    .refinement_steps = {}u\n", d.refinement_steps)));
    for target in [false, true] {
        let o = Command::new("cc")
            .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", "-I"])
            .arg(root().join("bindings/c/include"))
            .args(target.then_some("-DIMM_TARGET_NONE"))
            .arg(&c_api)
            .output()
            .expect("the system C compiler `cc`");
        assert!(o.status.success(), "cc (target {target}): {}", String::from_utf8_lossy(&o.stderr));
    }

    // Rust module: compiles as a library
    let rs = dir.join("imm_design.rs");
    let o = imm_sim(&["design", m, "--emit", "rust", "-o", rs.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new("rustc")
        .args(["--crate-type", "lib", "--edition", "2021", "-D", "warnings", "--out-dir"])
        .arg(dir)
        .arg(&rs)
        .output()
        .unwrap();
    assert!(o.status.success(), "rustc: {}", String::from_utf8_lossy(&o.stderr));

    // reproducible: the same bytes twice
    let again = imm_sim(&["design", m, "--emit", "c"]);
    assert_eq!(String::from_utf8_lossy(&again.stdout), header);
    parsed
}

#[test]
fn default_machine_exports_all_formats() {
    let dir = tmp("default");
    let e = check_machine(&root().join("machines/default.toml"), &dir);
    // the shipped default machine is the default axis at the default period
    let d = ImmParams::<f64>::default();
    assert_eq!(e.plant.mt, d.mt);
    assert_eq!(e.plant.fl, d.fl);
    assert_eq!(e.plant.ct, d.ct);
    assert_eq!(e.ts, 5e-4);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn unshipped_heavier_machine_exports_all_formats() {
    let dir = tmp("heavy");
    let path = dir.join("heavy.toml");
    std::fs::write(&path, HEAVY).unwrap();
    let e = check_machine(&path, &dir);
    assert_eq!(e.machine, "heavy");
    assert_eq!((e.plant.mt, e.plant.fl, e.ts), (80.0, 12.0e3, 1e-3));
    // a different machine gives a different design
    let d =
        design_export::design(&design_export::load(&root().join("machines/default.toml")).unwrap())
            .unwrap();
    assert!(e.paper.gain != d.paper.gain);
    assert!(e.robust.unwrap().k_inf != d.robust.unwrap().k_inf);
    let _ = std::fs::remove_dir_all(dir);
}

/// A machine whose `[controller]` sets weights other than the paper design's defaults: its
/// export carries them (JSON, and `IMM_PAPER_DESIGN` for the C API, checked by
/// `check_machine`).
#[test]
fn unshipped_weights_machine_exports_its_paper_design() {
    let dir = tmp("weights");
    let path = dir.join("weights.toml");
    let text = "name = \"weights\"\n[controller]\ndesign = \"robust\"\n\
                q = [0.02, 0.2, 2.0, 150.0]\nr = 0.2\nrho = 20.0\nn = [1.0, 0.8, 1.0, 1.2]\n\
                scale = [50.0, 4.0e6, 0.1, 0.12]\ndesign_velocity = 0.08\nfeedforward = false\n\
                refinement_steps = 2\n[estimator]\n\
                sensors = [\"speed\", \"pressure\", \"position\", \"velocity\"]\n";
    std::fs::write(&path, text).unwrap();
    let e = check_machine(&path, &dir);
    let p = &e.paper;
    assert_eq!((p.q, p.r, p.rho), ([0.02, 0.2, 2.0, 150.0], 0.2, 20.0));
    assert_eq!((p.n, p.scale), ([1.0, 0.8, 1.0, 1.2], [50.0, 4.0e6, 0.1, 0.12]));
    assert_eq!((p.design_velocity, p.feedforward, p.refinement_steps), (0.08, false, 2));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_fields_are_named() {
    let cases: [(&str, &str); 5] = [
        ("[plant]\nmt = -1.0\n", "plant.mt"),
        ("[plant]\nmass = 50.0\n", "mass"),
        ("[timing]\nts = 0.0\n", "timing.ts"),
        ("[timing]\nh = 1e-4\n", "h"),
        ("[reference]\nsetpoint = 0.1\n", "reference"),
    ];
    for (text, field) in cases {
        let e = design_export::parse(text, "<bad>", "bad").unwrap_err();
        assert!(e.to_string().contains(field), "{text:?}: {e}");
    }
    let e = design_export::parse(
        "[estimator]\nmeas_std = [0.0, 1.0, 1.0, 1.0]\n[controller]\ndesign = \"robust\"\n",
        "<bad>",
        "bad",
    )
    .unwrap_err();
    assert!(e.field().is_some_and(|f| f.starts_with("estimator.")), "{e}");
    let e = design_export::parse("[controller]\ndesign = \"robust_lqr\"\n", "<bad>", "bad")
        .unwrap_err();
    assert_eq!(e.field(), Some("controller.design"));
    // fields no exported design uses: the estimator of a paper design, the simulated plant's
    // flow resistance
    for (text, field) in [
        ("[estimator]\nsensors = [\"speed\", \"pressure\"]\n", "estimator"),
        ("[controller]\ndesign = \"paper\"\n[estimator]\nload_scale = 1e3\n", "estimator"),
        ("[plant]\nflow_c = 2.8e4\n", "plant.flow_c"),
        ("[plant]\nflow_n = 1.5\n[controller]\ndesign = \"robust\"\n", "plant.flow_n"),
    ] {
        let e = design_export::parse(text, "<bad>", "bad").unwrap_err();
        assert_eq!(e.field(), Some(field), "{text:?}: {e}");
    }
    // the same estimator with the robust design is used
    let ok = "[controller]\ndesign = \"robust\"\n[estimator]\nload_scale = 1e3\n";
    assert!(design_export::parse(ok, "<ok>", "ok").is_ok());
    // through the CLI: exit code 2 and the field in the message
    let dir = tmp("bad");
    let p = dir.join("bad.toml");
    std::fs::write(&p, "[plant]\nmt = 0.0\n").unwrap();
    let o = imm_sim(&["design", p.to_str().unwrap(), "--emit", "json"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("plant.mt"));
    let _ = std::fs::remove_dir_all(dir);
}

/// The `IMM_TARGET_NONE` initialiser of `name` in `header`: each field's numbers (a nested
/// `.fill = {` opens no numbers of its own).
fn target_fields(header: &str, name: &str) -> Vec<(String, Vec<String>)> {
    let start = header.find("#ifdef IMM_TARGET_NONE").expect("target block");
    let end = start + header[start..].find("#else").expect("host block");
    let block = &header[start..end];
    let from = block.find(&format!("{name} = {{")).expect("the struct");
    let to = from + block[from..].find("\n};").expect("its end");
    block[from..to]
        .lines()
        .filter_map(|l| l.trim().strip_prefix('.'))
        .map(|l| {
            let (name, value) = l.split_once(" = ").expect("field = value");
            let nums = value
                .split(|c: char| "{}, ".contains(c))
                .filter(|t| !t.is_empty())
                .map(|t| t.trim_end_matches(['f', 'u']).to_string())
                .collect();
            (name.to_string(), nums)
        })
        .collect()
}

/// The default machine's exported f32 robust design is the Rust firmware's: the constants
/// its build.rs stores (the f64 `ConstrainedTracker20` of the default axis at 0.5 ms with
/// `ConstrainedDesign::with_period`: `ConstrainedCache::convert::<f32>`, the Kalman gain and
/// the transition `as f32`), and the settings the firmware's f32
/// `ConstrainedDesign::<f32>::with_period(5e-4)` holds, every value bit for bit (so the C
/// firmware's constrained run can equal the Rust firmware's to the last digit).
#[test]
fn default_machine_target_design_is_the_firmware_design() {
    use imm_core::control::{ConstrainedDesign, Engagement};
    let e =
        design_export::design(&design_export::load(&root().join("machines/default.toml")).unwrap())
            .unwrap();
    let header = design_export::emit(&e, design_export::Emit::C).unwrap();
    let fields = target_fields(&header, "IMM_ROBUST_DESIGN");
    assert_eq!(fields.len(), 30, "every field of ImmRobustDesign");

    let model = ImmServo::new(ImmParams::<f64>::default()).unwrap();
    let c = ConstrainedTracker20::new(model, ConstrainedDesign::with_period(5e-4)).unwrap();
    let k = c.cache().convert::<f32>();
    let l = c.observer().load_observer().gain().map(|v| v as f32);
    let p = c.observer().transition().unwrap().map(|v| v as f32);
    let d = ConstrainedDesign::<f32>::with_period(5e-4);
    let est = &d.estimating;
    let kd = &est.estimator;
    let m = d.mass.unwrap();
    let flag = |b: bool| f32::from(u8::from(b));
    let expect: Vec<(&str, Vec<f32>)> = vec![
        ("ts", vec![est.ts]),
        ("sensor_mask", vec![15.0]),
        ("has_p_max", vec![flag(d.p_max.is_finite())]),
        ("feedforward", vec![flag(est.base.feedforward)]),
        ("scale", est.base.scale.iter().copied().collect()),
        ("rho_u", vec![d.rho_u]),
        ("rho_p", vec![d.rho_p]),
        ("lambda", vec![d.lambda]),
        ("max_iterations", vec![d.max_iterations as f32]),
        ("eps_primal", vec![d.eps_primal]),
        ("eps_dual", vec![d.eps_dual]),
        ("engagement", vec![flag(d.engagement == Engagement::WhenPredicted)]),
        ("equilibrium_start", vec![flag(d.equilibrium_start)]),
        ("load_bandwidth", vec![est.load_bandwidth]),
        ("meas_std", kd.meas_std.iter().copied().collect()),
        ("process_std", kd.process_std.iter().copied().collect()),
        ("load_rate_std", vec![kd.load_rate_std]),
        ("load_scale", vec![kd.load_scale]),
        ("has_mass", vec![1.0]),
        ("mass_prior_std", vec![m.prior_std]),
        ("mass_rate_std", vec![m.rate_std]),
        ("mass_min_ratio", vec![m.min_ratio]),
        ("mass_max_ratio", vec![m.max_ratio]),
        ("phi", (0..16).map(|i| k.phi[(i / 4, i % 4)]).collect()),
        ("gamma", k.gamma.iter().copied().collect()),
        ("k_inf", k.k_inf.iter().copied().collect()),
        ("k", k.k.iter().flat_map(|r| r.iter().copied()).collect()),
        ("inv_quu", k.inv_quu.to_vec()),
        ("kalman", (0..20).map(|i| l[(i / 4, i % 4)]).collect()),
        ("transition", (0..25).map(|i| p[(i / 5, i % 5)]).collect()),
    ];
    assert!(!d.p_max.is_finite() && kd.sensors == [true; 4]);
    compare(&fields, &expect);

    // the cycle: build.rs's `cycle::design_f64` (the fill on the axis with FL = 0 with
    // `reanchor_position = false`, which does not enter the constants, and PressureLoop::new
    // with the default hold weights), as f32
    use imm_core::control::{DEFAULT_HOLD_Q, DEFAULT_HOLD_R, PressureLoop};
    let axis = ImmServo::new(ImmParams::<f64> { fl: 0.0, ..ImmParams::default() }).unwrap();
    let fd = ConstrainedDesign { reanchor_position: false, ..ConstrainedDesign::with_period(5e-4) };
    let fill = ConstrainedTracker20::new(axis, fd).unwrap();
    let base = fd.estimating.base;
    let hold =
        PressureLoop::new(axis, DEFAULT_HOLD_Q, DEFAULT_HOLD_R, 5e-4, base.u_min, base.u_max)
            .unwrap();
    let k = fill.cache().convert::<f32>();
    let l = fill.observer().load_observer().gain().map(|v| v as f32);
    let p = fill.observer().transition().unwrap().map(|v| v as f32);
    let mut expect_fill = expect;
    let matrices: [(&str, Vec<f32>); 7] = [
        ("phi", (0..16).map(|i| k.phi[(i / 4, i % 4)]).collect()),
        ("gamma", k.gamma.iter().copied().collect()),
        ("k_inf", k.k_inf.iter().copied().collect()),
        ("k", k.k.iter().flat_map(|r| r.iter().copied()).collect()),
        ("inv_quu", k.inv_quu.to_vec()),
        ("kalman", (0..20).map(|i| l[(i / 4, i % 4)]).collect()),
        ("transition", (0..25).map(|i| p[(i / 5, i % 5)]).collect()),
    ];
    for (name, values) in matrices {
        expect_fill.iter_mut().find(|(n, _)| *n == name).unwrap().1 = values;
    }
    expect_fill.push(("hold_gain", hold.gain().map(|v| v as f32).to_vec()));
    let cycle = target_fields(&header, "IMM_CYCLE_DESIGN");
    let cycle: Vec<_> = cycle.into_iter().filter(|(n, _)| n != "fill").collect();
    assert_eq!(cycle.len(), 31, "every field of ImmCycleDesign's fill and the hold gain");
    compare(&cycle, &expect_fill);
}

/// Exported numbers `fields` against `expect`, field by field, bit for bit.
fn compare(fields: &[(String, Vec<String>)], expect: &[(&str, Vec<f32>)]) {
    assert_eq!(fields.len(), expect.len());
    for ((name, nums), (ename, values)) in fields.iter().zip(expect) {
        assert_eq!(name, ename);
        let got: Vec<f32> = nums.iter().map(|t| t.parse::<f32>().unwrap()).collect();
        assert_eq!(got.len(), values.len(), "{name}");
        for (i, (g, v)) in got.iter().zip(values).enumerate() {
            assert_eq!(g.to_bits(), v.to_bits(), "{name}[{i}]: exported {g:e}, firmware {v:e}");
        }
    }
}
