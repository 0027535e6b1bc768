//! The dynamic-size (faer) solver and the fixed-size core solver agree.

use faer::Mat;
use imm_core::riccati::{Options, solve_care};
use imm_sim::riccati_dyn::{DynOptions, solve_care_dyn};
use nalgebra::SMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Relative agreement of the two solvers (the 1e-10): both are backward stable and
/// refined by Newton steps, so on these well-conditioned problems they agree to ~1e-14.
const AGREEMENT: f64 = 1e-10;

fn check<const N: usize>(rng: &mut ChaCha8Rng) -> usize {
    let mut solved = 0;
    for _ in 0..20 {
        let a = SMatrix::<f64, N, N>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let b = SMatrix::<f64, N, 2>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let c = SMatrix::<f64, N, N>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let q = c.transpose() * c + SMatrix::identity() * 0.1;
        let s = b * b.transpose();
        let Ok(fixed) = solve_care(&a, &s, &q, &Options::default()) else { continue };
        let to_faer = |m: &SMatrix<f64, N, N>| Mat::<f64>::from_fn(N, N, |i, j| m[(i, j)]);
        let dynamic = solve_care_dyn(
            to_faer(&a).as_ref(),
            to_faer(&s).as_ref(),
            to_faer(&q).as_ref(),
            &DynOptions::default(),
        )
        .expect("the faer solver solves what the core solves");
        let mut diff = 0.0f64;
        let mut norm = 0.0f64;
        for i in 0..N {
            for j in 0..N {
                diff += (fixed.x[(i, j)] - dynamic.x[(i, j)]).powi(2);
                norm += fixed.x[(i, j)].powi(2);
            }
        }
        let rel = (diff / norm).sqrt();
        assert!(rel <= AGREEMENT, "N = {N}: relative difference {rel}");
        solved += 1;
    }
    solved
}

#[test]
fn fixed_and_dynamic_solvers_agree_on_random_systems() {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let n = check::<1>(&mut rng)
        + check::<2>(&mut rng)
        + check::<3>(&mut rng)
        + check::<4>(&mut rng)
        + check::<5>(&mut rng)
        + check::<6>(&mut rng)
        + check::<7>(&mut rng)
        + check::<8>(&mut rng);
    // B B^T with random B: (A, B) is stabilisable almost surely; nearly all must solve
    assert!(n >= 150, "only {n} of 160 systems solved");
}
