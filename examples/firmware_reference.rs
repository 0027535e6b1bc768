//! Host reference for the drive firmware (`examples/firmware`): the same vd1 closed loop
//! (plant, law, timing and metrics come from the firmware's own `scenario.rs`), run in f64 and
//! in f32 on the host, and the same injection cycle (policy `cycle`: the firmware's
//! `cycle.rs`, controller and plant in the same precision, its constants designed in f64 and
//! converted as the firmware's build.rs stores them). `scripts/firmware.sh` compares the
//! firmware's `RESULT` lines with the f64 lines printed here.
//!
//! Machine: the one the firmware is built for, the machine file named by the environment
//! variable `IMM_MACHINE` (a relative path is resolved against the repository root; unset or
//! empty: `machines/default.toml`), read at run time with imm-sim's machine parser
//! (`imm_sim::design_export::load`, the checks and field names of `imm-sim design`) and turned
//! into the firmware's `Machine` (`firmware/src/machine.rs`), from which both programs build
//! the same plant, timing and designs.
//!
//! Run: `cargo run --release --example firmware_reference` (with `IMM_MACHINE=...` for another
//! machine)
//!
//! Output: the machine, `HOST machine hash=<FNV-1a 64 of the file, hex> digest=<FNV-1a 64 of
//! the Machine's Debug text> ts=<s> name=<name>` (the firmware prints the same `MACHINE` line,
//! its digest computed by build.rs), then one line per policy and precision:
//! `HOST policy=<name> precision=<f64|f32> rmse_v=<m/s> ticks=<n> sat=<n> are_fail=<n>`
//! (for the cycle, `rmse_v` is the fill velocity RMSE against the profile over stroke)

#[path = "firmware/src/cycle.rs"]
mod cycle;
#[path = "firmware/src/machine.rs"]
mod machine;
#[path = "firmware/src/scenario.rs"]
mod scenario;
#[path = "firmware/src/tracker.rs"]
mod tracker;

use imm_core::control::Design;
use imm_core::{ImmServo, Real, reference};
use machine::{Constrained, Estimator, Machine, Weights};
use scenario::{FrozenGain, NoMeter, RunStats, Timing};
use std::path::{Path, PathBuf};

/// The machine file without `IMM_MACHINE` (relative to the repository root).
const DEFAULT_MACHINE: &str = "machines/default.toml";

/// The policies of the firmware, under the same names.
const POLICIES: &[&str] = &["frozen_gain", "every_tick", "warm", "estimating", "constrained"];

/// The machine file's path: `IMM_MACHINE` (relative to the repository root) or the default.
fn machine_path() -> (String, PathBuf) {
    let given = std::env::var("IMM_MACHINE").ok().filter(|s| !s.is_empty());
    let shown = given.unwrap_or_else(|| DEFAULT_MACHINE.to_string());
    let p = Path::new(&shown);
    let path = if p.is_absolute() {
        p.to_path_buf()
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
    };
    (shown, path)
}

/// The `[controller]` settings of `d` as the firmware's machine holds them.
fn weights(d: &Design<f64>) -> Weights {
    Weights {
        q: d.q.into(),
        r: d.r,
        rho: d.rho,
        n: d.n.into(),
        scale: d.scale.into(),
        design_velocity: d.design_velocity,
        feedforward: d.feedforward,
        refinement_steps: d.riccati.max_refinement_steps,
    }
}

/// The firmware's machine from imm-sim's: the paper design's configuration gives the axis,
/// the period and the paper weights, the robust design's the robust weights, the Kalman
/// filter and the constrained tracker's settings. The firmware's build.rs needs
/// `controller.design = "robust"` (it runs both), and so does this program.
fn machine_of(m: &imm_sim::design_export::Machine) -> Result<Machine, String> {
    let paper = &m.paper;
    let robust = m.robust.as_ref().ok_or_else(|| {
        format!(
            "{}: invalid field `controller.design`: the firmware runs the robust design's \
             policies (estimating, constrained, cycle) next to the paper design's; its machine \
             sets design = \"robust\"",
            m.origin
        )
    })?;
    if paper.flow != imm_sim::closed_loop::FlowResistance::default() {
        return Err(format!(
            "{}: invalid field `plant.flow_c`: the firmware's simulated plant (ImmServo) has no \
             flow-resistance term",
            m.origin
        ));
    }
    let rc = robust.robust.as_ref().ok_or("the robust design has no estimator")?;
    let cc = rc.constrained.as_ref().ok_or("the robust design is not the constrained tracker")?;
    let k = &rc.estimator;
    Ok(Machine {
        plant: paper.plant,
        ts: paper.timing.ts,
        paper: weights(&paper.design),
        robust: weights(&robust.design),
        estimator: Estimator {
            sensors: k.sensors,
            meas_std: k.meas_std.into(),
            process_std: k.process_std.into(),
            load_rate_std: k.load_rate_std,
            load_scale: k.load_scale,
            load_bandwidth: rc.load_bandwidth,
        },
        constrained: Constrained {
            p_max: cc.p_max,
            max_iterations: cc.admm_iterations,
            engagement: cc.engagement,
            equilibrium_start: cc.equilibrium_start,
            mass: cc.mass,
        },
    })
}

fn run_policy<T: Real>(name: &str, m: &Machine, timing: &Timing) -> Option<RunStats<T>> {
    let plant = ImmServo::new(m.params::<T>()).ok()?;
    let profile = reference::vd1::<T>();
    match name {
        "frozen_gain" => {
            let mut c = FrozenGain::baseline(&plant);
            Some(scenario::run(&plant, &profile, &mut c, timing, &mut NoMeter))
        }
        "every_tick" | "warm" => {
            let policy = match name {
                "every_tick" => imm_core::GainPolicy::EveryTick,
                _ => imm_core::GainPolicy::Warm,
            };
            let mut c = tracker::tracker(&plant, m, policy).ok()?;
            Some(scenario::run(&plant, &profile, &mut c, timing, &mut NoMeter))
        }
        "estimating" => {
            // Designed on the machine's f64 axis, as the firmware's build.rs designs its gains.
            let mut c = tracker::estimating(&plant, m).ok()?;
            Some(scenario::run(&plant, &profile, &mut c, timing, &mut NoMeter))
        }
        "constrained" => {
            // Designed on the machine's f64 axis, as the firmware's build.rs designs its constants.
            let c = tracker::constrained(&plant, m).ok()?;
            let mut c = tracker::Constrained::new(c, &profile);
            Some(scenario::run(&plant, &profile, &mut c, timing, &mut NoMeter))
        }
        _ => None,
    }
}

fn print<T: Real>(policy: &str, precision: &str, s: &RunStats<T>) {
    println!(
        "HOST policy={policy} precision={precision} rmse_v={:.9e} ticks={} sat={} are_fail={} \
         nonfinite={} max_ev={:.3e} rmse_y={:.3e} rmse_p={:.3e} y_end={:.6}",
        s.rmse_v.as_f64(),
        s.ticks,
        s.sat,
        s.fail,
        s.nonfinite,
        s.max_ev.as_f64(),
        s.rmse_y.as_f64(),
        s.rmse_p.as_f64(),
        s.x_end[2].as_f64()
    );
}

/// The injection cycle in `T` (see `firmware/src/cycle.rs`).
fn run_cycle<T: Real>(m: &Machine, timing: &Timing) -> Option<cycle::CycleStats<T>> {
    let mut c = cycle::host::<T>(m).ok()?;
    let plant = cycle::plant::<T>(m)?;
    Some(cycle::run(&mut c, &plant, timing, &mut NoMeter))
}

fn print_cycle<T: Real>(precision: &str, s: &cycle::CycleStats<T>) {
    println!(
        "HOST policy=cycle precision={precision} rmse_v={:.9e} ticks={} sat={} are_fail={} \
         nonfinite={} done={} max_ev={:.3e} switchover_y={:.6e} hold_rmse={:.3e} \
         hold_overshoot={:.3e}",
        s.rmse_v.as_f64(),
        s.ticks,
        s.sat,
        s.fail,
        s.nonfinite,
        s.done,
        s.max_ev.as_f64(),
        s.switchover_y.as_f64(),
        s.hold_rmse_rel.as_f64(),
        s.hold_overshoot.as_f64()
    );
}

fn main() {
    let (shown, path) = machine_path();
    let loaded = imm_sim::design_export::load(&path).map_err(|e| e.to_string());
    let (sim, m) = match loaded.and_then(|s| machine_of(&s).map(|m| (s, m))) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("firmware_reference: machine file {shown} (IMM_MACHINE): {e}");
            std::process::exit(2);
        }
    };
    let Some(timing) = Timing::for_period(m.ts) else {
        eprintln!(
            "firmware_reference: {shown}: invalid field `timing.ts`: {} s is not a whole number \
             (1 ..= 1000) of the firmware's RK4 steps of {} s",
            m.ts,
            scenario::H
        );
        std::process::exit(2);
    };
    println!("machine: {} ({shown})", sim.name);
    // The digest of the machine's values, as build.rs computes it for the firmware's line.
    let digest = imm_sim::design_export::fnv1a64(format!("{m:?}").as_bytes());
    println!(
        "HOST machine hash={:016x} digest={digest:016x} ts={} name={}",
        sim.hash, m.ts, sim.name
    );
    let mut ok = true;
    for &policy in POLICIES {
        match (run_policy::<f64>(policy, &m, &timing), run_policy::<f32>(policy, &m, &timing)) {
            (Some(a), Some(b)) => {
                print(policy, "f64", &a);
                print(policy, "f32", &b);
            }
            _ => {
                eprintln!("firmware_reference: cannot run policy {policy}");
                ok = false;
            }
        }
    }
    match (run_cycle::<f64>(&m, &timing), run_cycle::<f32>(&m, &timing)) {
        (Some(a), Some(b)) => {
            print_cycle("f64", &a);
            print_cycle("f32", &b);
        }
        _ => {
            eprintln!("firmware_reference: cannot run policy cycle");
            ok = false;
        }
    }
    if !ok {
        std::process::exit(1);
    }
}
