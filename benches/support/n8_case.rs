//! The `N = 8` Riccati case of `riccati/n8_f64`, shared by `benches/riccati.rs` and
//! `examples/riccati_profile.rs` (mode `n8`): a deterministic pseudo-random stabilisable LQR
//! problem, two inputs, `Q = I`.

use imm_control::core::riccati::lqr_quadratic;
use nalgebra::SMatrix;

/// `(A, S, Q)` of the problem.
#[allow(clippy::type_complexity)]
pub fn n8_problem() -> (SMatrix<f64, 8, 8>, SMatrix<f64, 8, 8>, SMatrix<f64, 8, 8>) {
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let a8 = SMatrix::<f64, 8, 8>::from_fn(|_, _| rnd());
    let b8 = SMatrix::<f64, 8, 2>::from_fn(|_, _| rnd());
    let s8 = lqr_quadratic(&b8, &SMatrix::<f64, 2, 2>::identity()).expect("R is positive definite");
    (a8, s8, SMatrix::<f64, 8, 8>::identity())
}
