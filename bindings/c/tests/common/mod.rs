//! Shared by the tests: an `ImmRobustDesign` from a constrained tracker designed in f64.

use imm_control_c::*;
use imm_core::control::ConstrainedTracker20;

/// The stored form of `c` (its cache, Kalman gain, transition and design settings), as
/// `imm-sim design --emit c` writes it for the host (f64).
pub fn stored(c: &ConstrainedTracker20<f64>) -> ImmRobustDesign {
    let d = c.design();
    let k = c.cache();
    let l = c.observer().load_observer().gain();
    let p = c.observer().transition();
    let e = &d.estimating;
    let sensors = e.estimator.sensors;
    let m = d.mass;
    let flag = |b: bool| u32::from(b);
    ImmRobustDesign {
        ts: e.ts,
        sensor_mask: (0..4).filter(|&i| sensors[i]).map(|i| 1u32 << i).sum(),
        has_p_max: flag(d.p_max.is_finite()),
        feedforward: flag(e.base.feedforward),
        scale: e.base.scale.into(),
        rho_u: d.rho_u,
        rho_p: d.rho_p,
        lambda: d.lambda,
        max_iterations: d.max_iterations,
        eps_primal: d.eps_primal,
        eps_dual: d.eps_dual,
        engagement: flag(d.engagement == imm_core::control::Engagement::WhenPredicted),
        equilibrium_start: flag(d.equilibrium_start),
        load_bandwidth: e.load_bandwidth,
        meas_std: e.estimator.meas_std.into(),
        process_std: e.estimator.process_std.into(),
        load_rate_std: e.estimator.load_rate_std,
        load_scale: e.estimator.load_scale,
        has_mass: flag(m.is_some()),
        mass_prior_std: m.map_or(0.0, |m| m.prior_std),
        mass_rate_std: m.map_or(0.0, |m| m.rate_std),
        mass_min_ratio: m.map_or(0.0, |m| m.min_ratio),
        mass_max_ratio: m.map_or(0.0, |m| m.max_ratio),
        phi: std::array::from_fn(|i| std::array::from_fn(|j| k.phi[(i, j)])),
        gamma: k.gamma.into(),
        k_inf: std::array::from_fn(|j| k.k_inf[j]),
        k: k.k.map(|r| std::array::from_fn(|j| r[j])),
        inv_quu: k.inv_quu,
        kalman: std::array::from_fn(|i| std::array::from_fn(|j| l[(i, j)])),
        transition: std::array::from_fn(|i| std::array::from_fn(|j| p.map_or(0.0, |p| p[(i, j)]))),
    }
}
