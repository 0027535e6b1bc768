//! Monte Carlo sweeps are reproducible for a fixed seed and vary what they say.

use imm_sim::SimConfig;
use imm_sim::sweep::{Vary, sweep};

fn base() -> SimConfig {
    let mut cfg = SimConfig::nominal(
        "sp",
        imm_core::reference::VelocityProfile::setpoint(0.05, 0.1, 0.03).unwrap(),
    );
    cfg.design.policy = imm_core::GainPolicy::Frozen;
    cfg
}

#[test]
fn same_seed_same_sweep_different_seed_different_sweep() {
    let vary = [Vary::parse("mt=40:80").unwrap(), Vary::parse("fl=5e3:15e3").unwrap()];
    let a = sweep(&base(), &vary, 6, 42, &|| {}).unwrap();
    let b = sweep(&base(), &vary, 6, 42, &|| {}).unwrap();
    let c = sweep(&base(), &vary, 6, 43, &|| {}).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.values, c.values);
    for v in &a.values {
        assert!((40.0..=80.0).contains(&v[0]) && (5e3..=15e3).contains(&v[1]));
    }
    assert!(a.rmse[3].worst >= a.rmse[3].p95 && a.rmse[3].p95 >= a.rmse[3].mean * 0.0);
    assert_eq!(a.runs.len(), 6);
}

#[test]
fn bad_vary_arguments_are_rejected() {
    assert!(Vary::parse("mt").is_err());
    assert!(Vary::parse("mt=80:40").is_err());
    assert!(Vary::parse("mass=40:80").is_err());
    assert!(Vary::parse("mt=nan:1").is_err());
    assert!(Vary::parse("model.mt=40:80").is_ok());
}
