//! The flatness-based reference: exact for the model, and C^3 at the blend boundaries.

use imm_control::core::plant::{ImmParams, ImmServo, Plant};
use imm_control::core::reference::{self, VelocityProfile};

/// `f(x_d, u_d) - dx_d/dt` relative to the largest |dx_d/dt| of the state along the profile:
/// the formulas are exact, so only rounding remains (terms of dx2 reach ~1e8 Pa/s while dx2
/// itself stays ~1e6, so ~1e-14 relative is what f64 gives).
const FLATNESS_TOL: f64 = 1e-9;
/// Jump of a derivative across a boundary sampled +/- 1 ns apart, relative to its peak: a C^k
/// profile changes by ~1e-9 * peak slope there, a discontinuous one by O(1).
const CONTINUITY_TOL: f64 = 1e-6;
/// The analytic dx_d/dt against a central difference of x_d(t) with a 1 us step: truncation
/// ~h^2 |x_d'''| ~1e-9 relative, rounding ~1e-16/1e-6 relative to |x_d|.
const DERIVATIVE_TOL: f64 = 1e-5;

fn check_profile(p: &VelocityProfile<f64>, plant: &ImmServo<f64>) {
    let n = 20_000;
    let samples: Vec<_> = (0..=n)
        .map(|k| plant.flat_reference(&p.sample(p.duration() * k as f64 / n as f64)))
        .collect();
    let mut peak = [0.0f64; 4];
    for r in &samples {
        for i in 0..4 {
            peak[i] = peak[i].max(r.dx[i].abs());
        }
    }
    // The analytic derivative is the time derivative of x_d(t), so that the identity below
    // cannot be met by a consistently wrong dx_d/dt.
    let h = 1e-6;
    for k in 1..n {
        let t = p.duration() * k as f64 / n as f64;
        let (a, b) =
            (plant.flat_reference(&p.sample(t - h)), plant.flat_reference(&p.sample(t + h)));
        let fd = (b.x - a.x) / (2.0 * h);
        for i in 0..4 {
            let e = (fd[i] - samples[k].dx[i]).abs() / peak[i];
            assert!(e <= DERIVATIVE_TOL, "state {i} at t = {t}: dx_d/dt off by {e} relative");
        }
    }
    for r in &samples {
        let f = plant.derivative(&r.x, &nalgebra::Vector1::new(r.u));
        for i in 0..4 {
            let e = (f[i] - r.dx[i]).abs() / peak[i];
            assert!(e <= FLATNESS_TOL, "state {i}: relative flatness defect {e}");
        }
    }
}

#[test]
fn flat_reference_is_exact_along_vd1_and_vd2() {
    let plant = ImmServo::new(ImmParams::default()).unwrap();
    check_profile(&reference::vd1(), &plant);
    check_profile(&reference::vd2(), &plant);
    // and for another plant (spring, heavier, softer oil): the formulas carry K and beta_e
    let params = ImmParams { k: 2e4, mt: 120.0, beta_e: 1.0e9, ..ImmParams::default() };
    check_profile(&reference::vd1(), &ImmServo::new(params).unwrap());
}

/// Model.md section 4 quotes the ranges along vd1: x2d 2.975-3.143 MPa, x1d 0.10-51.9 rad/s,
/// u_d -0.004..0.540 V.
#[test]
fn vd1_reference_ranges() {
    let plant = ImmServo::new(ImmParams::default()).unwrap();
    let p = reference::vd1::<f64>();
    let (mut p_lo, mut p_hi, mut n_hi, mut u_lo, mut u_hi) =
        (f64::MAX, 0.0f64, 0.0f64, f64::MAX, f64::MIN);
    for k in 0..=20_000 {
        let r = plant.flat_reference(&p.sample(p.duration() * k as f64 / 20_000.0));
        p_lo = p_lo.min(r.x[1]);
        p_hi = p_hi.max(r.x[1]);
        n_hi = n_hi.max(r.x[0]);
        u_lo = u_lo.min(r.u);
        u_hi = u_hi.max(r.u);
    }
    assert!(
        (p_lo / 1e6 - 2.975).abs() < 5e-3 && (p_hi / 1e6 - 3.143).abs() < 5e-3,
        "{p_lo} {p_hi}"
    );
    assert!((n_hi - 51.9).abs() < 0.1, "{n_hi}");
    assert!((u_lo + 0.004).abs() < 1e-3 && (u_hi - 0.540).abs() < 1e-3, "{u_lo} {u_hi}");
}

#[test]
fn profiles_are_c3_at_blend_boundaries() {
    for p in [
        reference::vd1::<f64>(),
        reference::vd2(),
        VelocityProfile::setpoint(0.05, 0.3, 0.03).unwrap(),
    ] {
        let mut peak = [0.0f64; 5];
        for k in 0..=50_000 {
            let s = p.sample(p.duration() * k as f64 / 50_000.0);
            for i in 0..5 {
                peak[i] = peak[i].max(s.y[i].abs());
            }
        }
        let eps = 1e-9;
        let bounds: Vec<f64> = p.boundaries().collect();
        assert!(bounds.len() >= 3);
        for &tb in &bounds[1..] {
            let (a, b) = (p.sample(tb - eps), p.sample(tb + eps));
            // velocity, acceleration, jerk and snap: v is C^3, so y is C^4
            for i in 1..5 {
                let jump = (b.y[i] - a.y[i]).abs() / peak[i].max(1e-300);
                assert!(jump <= CONTINUITY_TOL, "derivative {i} jumps by {jump} at t = {tb}");
            }
        }
    }
}
