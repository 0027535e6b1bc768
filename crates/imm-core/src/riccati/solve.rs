//! The public entry points of the cold solve ([`solve_care`], steps 1-8 of the
//! [module documentation](super)) and of the warm start ([`refine_care`]).

use super::error::RiccatiError;
use super::hamiltonian;
use super::invit;
use super::options::{Options, Solution};
use super::pipeline::{ColdSolve, EigenSolution, eigen_solution, finish};
use super::validate::{is_sym, validate};
use crate::scalar::{Real, all_finite, sym};
use nalgebra::SMatrix;

/// Solves `A^T X + X A - X S X + Q = 0` for the stabilising `X` (cold start).
///
/// See the [module documentation](super) for the algorithm, the checks and the accuracy.
///
/// # Errors
/// A [`RiccatiError`] naming the first failed check; no `X` is returned unless its residual is
/// at most `opts.residual_tol` and `A - S X` is Hurwitz.
///
/// # Example
/// Eq. (25) of the paper's default design (docs/model.md section 6): the injection axis
/// linearised at 100 mm/s and 3.1 MPa, in scaled states, `Qs = diag(0.01, 0.1, 1, 100)`,
/// `r = 0.1`, `rho = 15`, `N = I`.
/// ```
/// use imm_core::{ImmParams, ImmServo, Options, StateScaling, hinf_quadratic, solve_care};
/// use nalgebra::{Matrix4, Vector4};
///
/// let axis = ImmServo::new(ImmParams::<f64>::default())?;
/// let x0 = Vector4::new(51.87, 3.097e6, 0.05, 0.1);
/// let lin = StateScaling::<f64, 4>::imm_default().scale_linearization(&axis.jacobian(&x0));
/// let q = Matrix4::from_diagonal(&Vector4::new(0.01, 0.1, 1.0, 100.0));
/// let s = hinf_quadratic(&lin.b, 0.1, 15.0, &Matrix4::identity())?;
/// let sol = solve_care(&lin.a, &s, &q, &Options::default())?;
/// let d = &sol.diagnostics;
/// // Accepted: the residual is at the round-off level, `X > 0` and `A - S X` is Hurwitz.
/// assert!(d.residual <= Options::<f64>::default().residual_tol);
/// assert!(d.min_eig_x > 0.0 && d.max_re_closed_loop < 0.0);
/// let r = lin.a.transpose() * sol.x + sol.x * lin.a - sol.x * s * sol.x + q;
/// assert!(r.norm() <= 1e-9 * (sol.x * s * sol.x).norm());
/// # Ok::<(), Box<dyn core::error::Error>>(())
/// ```
pub fn solve_care<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    opts: &Options<T>,
) -> Result<Solution<T, N>, RiccatiError> {
    let (s, q) = validate(a, s, q, opts)?;
    let bal = hamiltonian::balance(a, &s, &q);
    let steps = opts.max_refinement_steps;
    // In f64 the basis from inverse iteration comes first (module `invit`); its `X` must pass
    // the eigenbasis Newton step and every check, or the solve starts over with the Schur form.
    let trial = steps > 0 && invit::applies::<T>();
    let mut basis = None;
    let e = eigen_solution(&bal, None, Some(&mut basis), trial, opts)?;
    let cold = |e: &EigenSolution<T, N>, basis| ColdSolve { eig: e.eig, basis, trial: e.trial };
    let first = finish(&q, &bal, e.xb, steps, e.rcond, Some(cold(&e, basis.as_ref())), false, opts);
    if !(e.trial && first.is_err()) {
        return first;
    }
    let mut basis = None;
    let e = eigen_solution(&bal, None, Some(&mut basis), false, opts)?;
    finish(&q, &bal, e.xb, steps, e.rcond, Some(cold(&e, basis.as_ref())), false, opts)
}

/// Refines a warm-start `x0` (e.g. the previous control tick's solution) by Newton-Kleinman.
///
/// Checks that `A - S X0` is Hurwitz, takes up to `max(1, opts.max_refinement_steps)` guarded
/// Newton steps and applies the acceptance checks of [`solve_care`]. If `A - S X0` is not
/// Hurwitz, a Newton step fails, or the result fails a check, it falls back to
/// [`solve_care`] (whose diagnostics are then returned).
///
/// # Errors
/// Validation errors of the inputs (including [`RiccatiError::XNotSymmetric`] and
/// [`RiccatiError::NonFinite`] for `x0`), else those of the fallback [`solve_care`].
pub fn refine_care<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    x0: &SMatrix<T, N, N>,
    opts: &Options<T>,
) -> Result<Solution<T, N>, RiccatiError> {
    let (s_sym, q_sym) = validate(a, s, q, opts)?;
    if !all_finite(x0) {
        return Err(RiccatiError::NonFinite);
    }
    if !is_sym(x0, opts.symmetry_tol) {
        return Err(RiccatiError::XNotSymmetric);
    }
    let bal = hamiltonian::balance(a, &s_sym, &q_sym);
    let xb = sym(&bal.balance_x(x0));
    // `finish` with `certify` first proves `A - S X0` Hurwitz by a Lyapunov certificate (see
    // `newton::hurwitz_certificate`), sharing the factorisation of the first Newton step, and
    // fails if it cannot.
    let steps = if opts.max_refinement_steps == 0 { 1 } else { opts.max_refinement_steps };
    if let Ok(sol) = finish(&q_sym, &bal, xb, steps, T::one(), None, true, opts) {
        return Ok(sol);
    }
    solve_care(a, &s_sym, &q_sym, opts)
}
