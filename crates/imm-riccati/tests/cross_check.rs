//! The dynamic-size (faer) solver and the fixed-size core solver agree.

use faer::Mat;
use faer::Side;
use imm_core::riccati::{Options, solve_care};
use imm_riccati::{DynOptions, solve_care_dyn};
use nalgebra::SMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Relative agreement of the two solvers (the 1e-10): both are backward stable and
/// refined by Newton steps, so on well-conditioned problems they agree to ~1e-14.
const AGREEMENT: f64 = 1e-10;

/// Where the equation's condition number `kappa` (see [`riccati_condition`]) makes
/// `kappa eps` larger than [`AGREEMENT`], each solution may be off by that first-order
/// bound, so they may differ by twice it. One of the 160 systems needs this: N = 6 with
/// `||X||_F = 6.3e4` and `kappa = 2.2e9`, where the two differ by 1.7e-10 and the core's
/// `X` is 8.8e-11 from a 50-digit reference (the Newton step's `f64` residual limits both).
const BOUND_FACTOR: f64 = 2.0;

/// The first-order relative condition number of `A^T X + X A - X S X + Q = 0` at `X`,
/// `||L^-1||_2 (||Q||_F + 2 ||A||_F ||X||_F + ||S||_F ||X||_F^2) / ||X||_F` with `L` the
/// Lyapunov operator of `A - S X` in Kronecker form; `||L^-1||_2 = 1 / sigma_min(L)`, from
/// the smallest eigenvalue of `L^T L` (ample accuracy for a tolerance).
fn riccati_condition<const N: usize>(
    a: &SMatrix<f64, N, N>,
    s: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    x: &SMatrix<f64, N, N>,
) -> f64 {
    let ac = a - s * x;
    // (L vec Y)[i + N j] = (Ac^T Y + Y Ac)[i][j].
    let l = Mat::<f64>::from_fn(N * N, N * N, |r, c| {
        let (i, j, k, m) = (r % N, r / N, c % N, c / N);
        let mut v = 0.0;
        if m == j {
            v += ac[(k, i)];
        }
        if k == i {
            v += ac[(m, j)];
        }
        v
    });
    let ltl = l.transpose() * &l;
    let ev = ltl.self_adjoint_eigenvalues(Side::Lower).expect("eigenvalues of L^T L");
    let smin = ev.iter().copied().fold(f64::MAX, f64::min).max(0.0).sqrt();
    let xn = x.norm();
    (q.norm() + 2.0 * a.norm() * xn + s.norm() * xn * xn) / (smin * xn)
}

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
        let kappa = riccati_condition(&a, &s, &q, &fixed.x);
        let tol = AGREEMENT.max(BOUND_FACTOR * kappa * f64::EPSILON);
        assert!(rel <= tol, "N = {N}: relative difference {rel:e}, kappa {kappa:e}");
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
