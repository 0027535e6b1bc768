//! Sweeps of injection cycles: the process parameters (`process.NAME` for the simulated melt
//! and cavity, `model_process.NAME` for the controller's model) can be varied, bad names are
//! refused with the valid ones listed, and the summary carries the cycle metrics.

use imm_sim::shipped::shipped;
use imm_sim::sweep::{PROCESS_NAMES, SweepError, SweepOptions, Vary, sweep};
use imm_sim::{SimConfig, simulate};
use std::num::NonZeroUsize;

/// The sweep's mean sums the same values as the test (in sample order); the tolerance allows
/// for a different summation order only (a few ulps of the largest term per addition).
const MEAN_RTOL: f64 = 1e-12;

fn plate() -> SimConfig {
    shipped("cycle_plate_two_stage").unwrap().unwrap().config
}

fn opts(samples: usize) -> SweepOptions {
    SweepOptions { threads: NonZeroUsize::new(2), ..SweepOptions::new(samples, 7) }
}

#[test]
fn process_parameters_are_varied_and_the_summary_has_the_cycle_metrics() {
    let vary = [
        Vary::parse("process.beta_m=1.05e9:1.95e9").unwrap(),
        Vary::parse("model_process.r0=3.4e11:6.2e11").unwrap(),
    ];
    let base = plate();
    let s = sweep(&base, &vary, &opts(3), &|| {}).unwrap();
    assert_eq!(s.completed, 3);
    let runs = s.cycle_runs.as_ref().expect("a cycle sweep has cycle_runs");
    assert_eq!(runs.len(), 3);
    for (vals, run) in s.values.iter().zip(runs) {
        assert!((1.05e9..=1.95e9).contains(&vals[0]) && (3.4e11..=6.2e11).contains(&vals[1]));
        // the same run by hand: the plant's bulk modulus, the model's nozzle resistance
        let mut cfg = base.clone();
        let c = cfg.cycle.as_mut().unwrap();
        c.process.beta_m = vals[0];
        c.model_process.r0 = vals[1];
        let want = simulate(cfg).unwrap().cycle.unwrap();
        assert_eq!(run.as_ref(), Some(&want));
    }
    let ran: Vec<_> = runs.iter().flatten().collect();
    let stats = s.cycle.as_ref().expect("a cycle sweep has cycle statistics");
    assert_eq!(stats.switched_over, 3);
    let mean = ran.iter().map(|m| m.fill_velocity_rmse).sum::<f64>() / 3.0;
    assert!((stats.fill_velocity_rmse.mean - mean).abs() <= MEAN_RTOL * mean);
    let worst = ran.iter().map(|m| m.peak_pressure).fold(f64::MIN, f64::max);
    assert_eq!(stats.peak_pressure.worst, worst);
    // the samples differ: the plant's melt was varied
    assert!(ran[0].switchover_pressure != ran[1].switchover_pressure);
    // JSON: the cycle keys only for a cycle sweep
    let v = serde_json::to_value(&s).unwrap();
    assert!(v["cycle"]["fill_velocity_rmse"]["worst"].is_number());
    assert!(v["cycle_runs"][0]["switchover_position"].is_number());
    let plain = SimConfig::nominal("vd1", imm_core::reference::vd1());
    let p = sweep(&plain, &[Vary::parse("mt=45:55").unwrap()], &opts(2), &|| {}).unwrap();
    assert!(p.cycle.is_none() && p.cycle_runs.is_none());
    let v = serde_json::to_value(&p).unwrap();
    assert!(v.get("cycle").is_none() && v.get("cycle_runs").is_none());
}

#[test]
fn a_rejected_process_sample_is_recorded() {
    // v_s0 below a_s * 62 mm: the antechamber runs out before the switchover stroke
    let vary = [Vary::parse("process.v_s0=1.0e-5:1.0e-5").unwrap()];
    let s = sweep(&plate(), &vary, &opts(2), &|| {}).unwrap();
    assert_eq!((s.completed, s.failed.len()), (0, 2));
    assert!(s.failed[0].error.to_string().contains("v_s0"), "{}", s.failed[0].error);
    assert_eq!(s.cycle_runs.as_deref(), Some(&[None, None][..]));
    assert!(s.cycle.as_ref().unwrap().fill_velocity_rmse.mean.is_nan());
}

#[test]
fn process_names_are_validated() {
    for name in PROCESS_NAMES {
        for prefix in ["process.", "model_process."] {
            let v = Vary::parse(&format!("{prefix}{name}=1:2")).unwrap();
            assert_eq!(v.name, format!("{prefix}{name}"));
        }
    }
    for bad in ["process.beta=1:2", "model_process.r2=1:2", "processes.r0=1:2", "model.r0=1:2"] {
        let e = Vary::parse(bad).unwrap_err();
        assert!(matches!(e, SweepError::UnknownParameter(_)), "{bad}: {e:?}");
        let msg = e.to_string();
        assert!(
            msg.contains("process.a_s|v_s0|beta_m|v_c|r0|r1|knee")
                && msg.contains("model_process.")
                && msg.contains("mt"),
            "{msg}"
        );
    }
    // a process parameter on a scenario without [cycle]
    let plain = SimConfig::nominal("vd1", imm_core::reference::vd1());
    let vary = [Vary::parse("process.beta_m=1e9:2e9").unwrap()];
    let e = sweep(&plain, &vary, &opts(1), &|| {}).unwrap_err();
    assert_eq!(e, SweepError::NotACycle("process.beta_m".into()));
    assert!(e.to_string().contains("[cycle]"), "{e}");
}

#[test]
fn cli_sweeps_a_cycle_and_refuses_a_process_parameter_without_one() {
    let exe = env!("CARGO_BIN_EXE_imm-sim");
    let out = std::process::Command::new(exe)
        .args(["sweep", "cycle_plate_two_stage", "--vary", "process.r1=4.2e11:7.8e11"])
        .args(["--samples", "2", "--threads", "2", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["names"][0], "process.r1");
    assert!(v["cycle"]["hold_pressure_overshoot"]["p95"].is_number(), "{v}");
    assert_eq!(v["cycle"]["switched_over"], 2);
    let out = std::process::Command::new(exe)
        .args(["sweep", "robust_vd1", "--vary", "process.beta_m=1e9:2e9", "--samples", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no [cycle]"));
    let out = std::process::Command::new(exe)
        .args(["sweep", "cycle_plate_two_stage", "--vary", "process.beta=1e9:2e9"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("model_process."));
}
