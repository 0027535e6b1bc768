//! The discrete-time algebraic Riccati equation (DARE) of any size, in `f64`:
//!
//! ```text
//! A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0,    Q = Q^T,  R = R^T invertible
//! ```
//!
//! for the symmetric *stabilising* solution `X` (all eigenvalues of `A - B K`,
//! `K = (R + B^T X B)^-1 B^T X A`, strictly inside the unit circle): scipy's
//! `solve_discrete_are` without `e` and `s` (the Python layer reduces those to this form).
//!
//! # Algorithm
//! 1. `n <= `[`MAX_N`]: imm-core's fixed-size `sampled::solve_dare` (structure-preserving
//!    doubling, two Newton steps, allocation-free), called with `B` padded by zero columns to
//!    `N` columns and `R` by an identity block (`B R^-1 B^T` and `X` are unchanged, the extra
//!    gain rows are zero; `m <= n` only). It needs a positive definite `R`. Its candidate goes
//!    through steps 3 and 4; a refusal, or a candidate that fails them, hands the problem to
//!    step 2, and the reason is kept in [`DareSolution::fallback`].
//! 2. Otherwise, or after a refusal: the structure-preserving doubling algorithm (SDA; Chu,
//!    Fan, Lin 2005) on the heap: `A0 = A`, `G0 = B R^-1 B^T` ([`lqr_quadratic`]: Cholesky,
//!    or LU for an indefinite `R`), `H0 = Q`; `W = I + G H`, `A' = A W^-1 A`,
//!    `G' = G + A W^-1 G A^T`, `H' = H + A^T H W^-1 A` (LU with partial pivoting for `W`);
//!    `H_k -> X` quadratically (the horizon doubles each step) until
//!    `||H_{k+1} - H_k||_1 <= `[`DOUBLING_TOL`]` ||H_{k+1}||_1`, at most
//!    [`MAX_DOUBLING_STEPS`] steps.
//! 3. Either candidate is refined by up to [`NEWTON_STEPS`] Newton (Hewer) steps: the
//!    correction `D` solves the Stein equation `D - A_c^T D A_c = Res(X)` (`A_c = A - B K`),
//!    solved by Smith's doubling `D <- D + M^T D M`, `M <- M^2`; a step is kept only if the
//!    relative residual falls.
//! 4. Verification: the relative residual [`dare_residual`] must be at most [`RESIDUAL_TOL`]
//!    and the spectral radius of `A - B K`, from its eigenvalues ([`real_eigenvalues`]), below
//!    1; otherwise a typed [`Error`] and no `X`.
//!
//! # Accuracy
//! A backward-stable solve has a forward error of about `cond(DARE) eps`. Measured: on 80
//! random stabilisable systems of `n = 1..20` (spectral radius of `A` in `[0.5, 1.3]`) the
//! result agrees with scipy's `solve_discrete_are` within 9.4e-12 (relative Frobenius norm;
//! `bindings/python/tests/test_dare.py` asserts 1e-9). On the DAREX collection (SLICOT BB02AD,
//! 29 instances, 50-digit references; `bindings/python/tests/test_darex_collection.py`) every
//! instance with an invertible `R` is solved with a forward error at most scipy's: 4e-10 on
//! 2.5 at `tau = 1e8` (scipy 1.8e-8), 8.2e-12 on 2.1 at `r = 1e7` (scipy 1.1e-8), below 1e-13
//! elsewhere; the three with a singular `R` (1.1, 1.2, 1.4) are refused
//! ([`Error::SingularR`]). The fixed-size path's forward errors are within 3.3x of the faer
//! path's (`tests/dare.rs` asserts 4x) or at the `10 cond eps` rounding level there.

use faer::prelude::Solve;
use faer::{Mat, MatRef, c64};
use imm_core::riccati::MAX_N;
use imm_core::sampled::{DareError, DareOptions, solve_dare as core_solve_dare};
use nalgebra::SMatrix;

use crate::care::RESIDUAL_TOL;
use crate::dense::{all_finite, fro_norm, norm1, symmetrise};
use crate::dispatch::Solver;
use crate::error::{Error, Operand};
use crate::quadratic::lqr_quadratic;
use crate::schur::real_eigenvalues;
use crate::validate::{check_abq, check_shape};

/// Largest number of doubling steps of the faer path: the horizon after `k` steps is `2^k`,
/// so 80 steps cover a closed-loop spectral radius up to `1 - 1e-20` (beyond that the
/// stabilising solution is not separated from the unit circle in `f64`).
pub const MAX_DOUBLING_STEPS: usize = 80;

/// Convergence test of the doubling: relative change of `H_k` in the 1-norm (`100 eps`, the
/// rounding level of one doubling step).
pub const DOUBLING_TOL: f64 = 100.0 * f64::EPSILON;

/// Newton (Hewer) steps after either solver (each one Stein equation); two suffice from a
/// doubling result whose error is already near `cond * eps`, the third is a guard.
pub const NEWTON_STEPS: usize = 3;

/// Largest number of squarings of Smith's doubling for the Stein equation (covers a closed
/// loop with spectral radius up to `1 - 2^-60`).
const SMITH_STEPS: usize = 60;

/// A verified stabilising DARE solution and what was measured about it.
#[derive(Clone, Debug)]
pub struct DareSolution {
    /// The symmetric stabilising solution `X`.
    pub x: Mat<f64>,
    /// The gain `K = (R + B^T X B)^-1 B^T X A` (`m x n`, control law `u = -K x`).
    pub gain: Mat<f64>,
    /// The solver whose candidate was refined and returned.
    pub solver: Solver,
    /// Relative residual of `X` ([`dare_residual`]).
    pub residual: f64,
    /// Spectral radius of `A - B K` (below 1).
    pub spectral_radius: f64,
    /// Eigenvalues of the closed loop `A - B K`.
    pub closed_loop_eigenvalues: Vec<c64>,
    /// Newton steps kept after the solver.
    pub refinement_steps: usize,
    /// Why the fixed-size solver's candidate was not returned ([`Error::DareCore`] for its own
    /// refusal, or the verdict of the refinement and verification), when the faer path then
    /// succeeded.
    pub fallback: Option<Error>,
}

/// A candidate `X` with its gain, residual matrix and relative residual.
struct Candidate {
    x: Mat<f64>,
    gain: Mat<f64>,
    res: Mat<f64>,
    rel: f64,
}

/// The residual of `X`: returns `(K, Res, rel)` with `K = (R + B^T X B)^-1 B^T X A`,
/// `Res = A^T X A - X - (A^T X B) K + Q` and
/// `rel = ||Res||_F / (||Q||_F + ||X||_F + ||A^T X A||_F)` (the core's definition), evaluated
/// in `f64`. `None` if `R + B^T X B` is singular or the result is not finite.
pub fn dare_residual(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    x: MatRef<'_, f64>,
) -> Option<(Mat<f64>, Mat<f64>, f64)> {
    let xb = x * b;
    let den = r + b.transpose() * &xb;
    let btxa = xb.transpose() * a;
    let gain = solve_checked(den.as_ref(), btxa.as_ref())?;
    let atxa = a.transpose() * x * a;
    let mut res = &atxa - x - btxa.transpose() * &gain + q;
    symmetrise(&mut res);
    let scale = fro_norm(q) + fro_norm(x) + fro_norm(atxa.as_ref());
    let nr = fro_norm(res.as_ref());
    let rel = if scale > 0.0 { nr / scale } else { nr };
    (all_finite(gain.as_ref()) && rel.is_finite()).then_some((gain, res, rel))
}

/// `M^-1 Y` by LU with partial pivoting; `None` if `M` is numerically singular (a pivot below
/// `n eps max|M|`) or the result is not finite.
fn solve_checked(m: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let n = m.nrows();
    let lu = m.partial_piv_lu();
    let u = lu.U();
    let scale = crate::dense::max_abs(m);
    let tiny = n as f64 * f64::EPSILON * scale;
    if (0..n).any(|i| !(u[(i, i)].abs() > tiny)) {
        return None;
    }
    let z = lu.solve(y);
    all_finite(z.as_ref()).then_some(z)
}

fn candidate(p: &Dare<'_>, x: Mat<f64>) -> Option<Candidate> {
    let (gain, res, rel) = dare_residual(p.a, p.b, p.q, p.r, x.as_ref())?;
    Some(Candidate { x, gain, res, rel })
}

/// The data `(A, B, Q, R)` of one equation.
#[derive(Clone, Copy)]
struct Dare<'a> {
    a: MatRef<'a, f64>,
    b: MatRef<'a, f64>,
    q: MatRef<'a, f64>,
    r: MatRef<'a, f64>,
}

fn core_n<const N: usize>(p: &Dare<'_>) -> Result<Mat<f64>, DareError> {
    let m = p.b.ncols();
    let a = SMatrix::<f64, N, N>::from_fn(|i, j| p.a[(i, j)]);
    let b = SMatrix::<f64, N, N>::from_fn(|i, j| if j < m { p.b[(i, j)] } else { 0.0 });
    let q = SMatrix::<f64, N, N>::from_fn(|i, j| p.q[(i, j)]);
    let r = SMatrix::<f64, N, N>::from_fn(|i, j| {
        if i < m && j < m {
            p.r[(i, j)]
        } else if i == j {
            1.0
        } else {
            0.0
        }
    });
    let sol = core_solve_dare(&a, &b, &q, &r, &DareOptions::default())?;
    Ok(Mat::from_fn(N, N, |i, j| sol.x[(i, j)]))
}

/// The fixed-size solver for `1 <= n <= MAX_N` and `m <= n` (the padding needs `m <= n`;
/// the caller checks both).
fn core(p: &Dare<'_>) -> Result<Mat<f64>, DareError> {
    match p.a.nrows() {
        1 => core_n::<1>(p),
        2 => core_n::<2>(p),
        3 => core_n::<3>(p),
        4 => core_n::<4>(p),
        5 => core_n::<5>(p),
        6 => core_n::<6>(p),
        7 => core_n::<7>(p),
        8 => core_n::<8>(p),
        _ => Err(DareError::Singular),
    }
}

/// The faer doubling (step 2 of the [module documentation](self)).
fn doubling(p: &Dare<'_>) -> Result<Mat<f64>, Error> {
    let n = p.a.nrows();
    let lqr = lqr_quadratic(p.b, p.r)?;
    let mut a = p.a.to_owned();
    let mut g = lqr.s;
    let mut h = p.q.to_owned();
    symmetrise(&mut h);
    let id = Mat::<f64>::identity(n, n);
    for _ in 0..MAX_DOUBLING_STEPS {
        let w = &id + &g * &h;
        let mut rhs = Mat::<f64>::zeros(n, 2 * n);
        rhs.as_mut().subcols_mut(0, n).copy_from(a.as_ref());
        rhs.as_mut().subcols_mut(n, n).copy_from(g.as_ref());
        let sol = solve_checked(w.as_ref(), rhs.as_ref()).ok_or(Error::DoublingSingular)?;
        let w_a = sol.as_ref().subcols(0, n);
        let w_g = sol.as_ref().subcols(n, n);
        let mut h_next = &h + a.transpose() * &h * w_a;
        symmetrise(&mut h_next);
        g = &g + &a * w_g * a.transpose();
        symmetrise(&mut g);
        a = &a * w_a;
        if !(all_finite(h_next.as_ref()) && all_finite(g.as_ref()) && all_finite(a.as_ref())) {
            return Err(Error::DoublingNotConverged);
        }
        let change = norm1((&h_next - &h).as_ref());
        h = h_next;
        if change <= DOUBLING_TOL * norm1(h.as_ref()) {
            return Ok(h);
        }
    }
    Err(Error::DoublingNotConverged)
}

/// Solves the Stein equation `D - F^T D F = E` by Smith's doubling; `None` if it does not
/// converge in [`SMITH_STEPS`] squarings (spectral radius of `F` not below 1).
fn stein(f: MatRef<'_, f64>, e: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let mut s = e.to_owned();
    let mut m = f.to_owned();
    for _ in 0..SMITH_STEPS {
        let inc = m.transpose() * &s * &m;
        s = &s + &inc;
        m = &m * &m;
        if !all_finite(s.as_ref()) {
            return None;
        }
        if norm1(inc.as_ref()) <= f64::EPSILON * norm1(s.as_ref()) {
            symmetrise(&mut s);
            return Some(s);
        }
    }
    None
}

/// Newton (Hewer) refinement (step 3): returns the best candidate and the steps kept.
fn refine(p: &Dare<'_>, x: Mat<f64>) -> Result<(Candidate, usize), Error> {
    let mut best = candidate(p, x).ok_or(Error::DoublingSingular)?;
    let mut kept = 0;
    for _ in 0..NEWTON_STEPS {
        let acl = p.a - p.b * &best.gain;
        let Some(d) = stein(acl.as_ref(), best.res.as_ref()) else { break };
        let mut xn = &best.x + &d;
        symmetrise(&mut xn);
        match candidate(p, xn) {
            Some(c) if c.rel < best.rel => {
                best = c;
                kept += 1;
            }
            _ => break,
        }
    }
    Ok((best, kept))
}

/// Refines and verifies a candidate (steps 3 and 4).
fn verified(p: &Dare<'_>, x: Mat<f64>, solver: Solver) -> Result<DareSolution, Error> {
    if !all_finite(x.as_ref()) {
        return Err(Error::NonFiniteResult);
    }
    let (best, kept) = refine(p, x)?;
    if !(best.rel <= RESIDUAL_TOL) {
        return Err(Error::ResidualAfterRefinement { rel_residual: best.rel });
    }
    let acl = p.a - p.b * &best.gain;
    let ev = real_eigenvalues(acl.as_ref()).ok_or(Error::NotConverged)?;
    let rho = ev.iter().map(|z| z.norm()).fold(0.0, f64::max);
    if !(rho < 1.0) {
        return Err(Error::NotSchurStable { spectral_radius: rho });
    }
    Ok(DareSolution {
        x: best.x,
        gain: best.gain,
        solver,
        residual: best.rel,
        spectral_radius: rho,
        closed_loop_eigenvalues: ev,
        refinement_steps: kept,
        fallback: None,
    })
}

/// The validation of [`solve_dare`] and [`solve_dare_dyn`]: shapes, finite, `q` symmetric, `r`
/// finite, symmetric and invertible. Returns `(n, m)`.
fn validated(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
) -> Result<(usize, usize), Error> {
    let n = check_abq(a, b, Operand::B, q)?;
    let m = b.ncols();
    if r.nrows() != r.ncols() {
        return Err(Error::NotSquare { which: Operand::R, rows: r.nrows(), cols: r.ncols() });
    }
    check_shape(r, Operand::R, m, m)?;
    lqr_quadratic(b, r)?;
    Ok((n, m))
}

/// The faer path alone (steps 2-4 of the [module documentation](self)) for any `n >= 1`: what
/// [`solve_dare`] runs for `n > 8` or after a refusal of the fixed-size solver (for comparing
/// the two paths).
///
/// # Errors
/// As [`solve_dare`], without [`Error::DareBothFailed`].
pub fn solve_dare_dyn(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
) -> Result<DareSolution, Error> {
    validated(a, b, q, r)?;
    let p = Dare { a, b, q, r };
    doubling(&p).and_then(|x| verified(&p, x, Solver::Faer))
}

/// Solves `A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0` for the verified
/// stabilising `X`, for any `n >= 1`, as the [module documentation](self) describes.
///
/// # Errors
/// The validation errors of `a`, `b`, `q` (shapes, finite, `q` symmetric) and of `r`
/// ([`lqr_quadratic`]: [`Error::SingularR`] among them; a singular `R`, which the DARE itself
/// allows, is refused), [`Error::DoublingSingular`], [`Error::DoublingNotConverged`],
/// [`Error::ResidualAfterRefinement`], [`Error::NotSchurStable`], [`Error::NotConverged`]
/// (closed-loop eigenvalues), and [`Error::DareBothFailed`] when the fixed-size solver refused
/// and the faer path failed too.
pub fn solve_dare(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
) -> Result<DareSolution, Error> {
    let (n, m) = validated(a, b, q, r)?;
    let p = Dare { a, b, q, r };
    let mut core_err = None;
    if n <= MAX_N && m <= n {
        match core(&p).map_err(Error::DareCore).and_then(|x| verified(&p, x, Solver::Fixed)) {
            Ok(sol) => return Ok(sol),
            Err(e) => core_err = Some(e),
        }
    }
    let faer = doubling(&p).and_then(|x| verified(&p, x, Solver::Faer));
    match (faer, core_err) {
        (Ok(mut sol), core) => {
            sol.fallback = core;
            Ok(sol)
        }
        (Err(e), None) => Err(e),
        (Err(e), Some(core)) => {
            Err(Error::DareBothFailed { core: Box::new(core), faer: Box::new(e) })
        }
    }
}
