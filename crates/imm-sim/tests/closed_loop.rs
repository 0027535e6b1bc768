//! The closed loop on the reference scenarios of docs/model.md section 8, with the default
//! design of sections 5-6.
//!
//! Each bound sits within 10x of what the run measures (printed by the tests with
//! `--nocapture`), so a regression of an order of magnitude fails.

use imm_core::control::GainPolicy;
use imm_core::reference::{vd1, vd2};
use imm_sim::{SimConfig, simulate, simulate_recorded};

/// Velocity RMSE bound with feedforward and the every-tick policy \[m/s\]: 0.01 mm/s
/// (measured 0.0047 mm/s on vd1 and 0.0034 mm/s on vd2, the `imm-sim paper` tables).
const FF_VELOCITY_RMSE_MAX: f64 = 0.01e-3;

fn vel_rmse(cfg: SimConfig) -> f64 {
    simulate(cfg).unwrap().metrics.rmse[3]
}

#[test]
fn feedforward_every_tick_tracks_vd1_and_vd2() {
    for (name, p) in [("vd1", vd1()), ("vd2", vd2())] {
        let cfg = SimConfig::nominal(name, p);
        let (u_min, u_max) = (cfg.design.u_min, cfg.design.u_max);
        let (res, recs) = simulate_recorded(cfg).unwrap();
        let m = res.metrics;
        assert!(m.rmse[3] <= FF_VELOCITY_RMSE_MAX, "{name}: velocity RMSE {} m/s", m.rmse[3]);
        assert!(recs.iter().all(|r| r.u >= u_min && r.u <= u_max), "{name}: u out of bounds");
        assert_eq!(m.riccati_failures, 0);
        assert!(recs.iter().all(|r| r.status == "solved"));
        eprintln!("{name}: rmse {:?}", m.rmse);
    }
}

#[test]
fn paper_pure_law_on_vd1() {
    let mut cfg = SimConfig::nominal("vd1_pure", vd1());
    cfg.design.feedforward = false;
    let v = vel_rmse(cfg);
    // measured 1.13 mm/s (`imm-sim run vd1_pure --json`)
    assert!((0.5e-3..=2.5e-3).contains(&v), "pure-law velocity RMSE {v} m/s");
}

#[test]
fn policies_agree_on_vd1() {
    let run = |policy| {
        let mut cfg = SimConfig::nominal("vd1", vd1());
        cfg.design.policy = policy;
        vel_rmse(cfg)
    };
    let every = run(GainPolicy::EveryTick);
    let warm = run(GainPolicy::Warm);
    let frozen = run(GainPolicy::Frozen);
    let every_k = run(GainPolicy::EveryK { k: 10 });
    let sched = run(GainPolicy::Schedule);
    eprintln!(
        "every {every:e} warm {warm:e} frozen {frozen:e} every_k {every_k:e} schedule {sched:e}"
    );
    assert!((warm - every).abs() <= 0.01 * every, "warm {warm} vs every-tick {every}");
    assert!(
        frozen <= 2.0 * every && frozen >= every / 2.0,
        "frozen {frozen} vs every-tick {every}"
    );
    assert!(every_k <= 2.0 * every && sched <= 2.0 * every);
}

#[test]
fn mass_perturbation_rows_grow_monotonically() {
    let mut prev = [0.0f64; 4];
    for a in [0.0, 0.1, 0.2, 0.3, 0.4, 0.5] {
        let mut cfg = SimConfig::nominal("mass", vd1());
        cfg.plant.mt = 50.0 * (1.0 + a);
        let m = simulate(cfg).unwrap().metrics;
        assert_eq!(m.riccati_failures, 0, "a = {a}");
        if a > 0.0 {
            // pressure and velocity errors grow with the unmodelled mass
            for i in [1usize, 3] {
                assert!(m.rmse[i] > prev[i], "a = {a}: rmse[{i}] {} <= {}", m.rmse[i], prev[i]);
            }
        }
        eprintln!("a = {a}: {:?}", m.rmse);
        prev = m.rmse;
    }
}
