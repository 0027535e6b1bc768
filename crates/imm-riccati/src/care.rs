//! The faer path: the stabilising solution of `A^T X + X A - X S X + Q = 0` for any `n` from
//! the balanced Hamiltonian's stable invariant subspace (matrix sign function, eigenvectors as
//! the fallback), refined by guarded Newton-Kleinman steps and verified.
//!
//! # Algorithm
//! 1. Validate: shapes, finiteness, magnitude ([`MAX_ABS_ENTRY`](crate::MAX_ABS_ENTRY)),
//!    symmetry of `S` and `Q` ([`SYMMETRY_RTOL`](crate::SYMMETRY_RTOL)); symmetrise them.
//! 2. Form `H = [[A, -S], [-Q, -A^T]]` and balance it with a symplectic diagonal similarity
//!    `diag(D, D^-1)` of powers of two ([`balance`](crate::balance)).
//! 3. Stable subspace by the matrix sign function ([`sign`](crate::sign); default,
//!    [`DynOptions::sign_function`]): `X'` by least squares from `sign(H)`, `rcond_x1` that of
//!    the orthonormal basis `[I; X'] R^-1`, the imaginary-axis margin read off the closed
//!    loop. If any of this or of steps 4-5 fails, step 3' runs instead and alone decides the
//!    error returned.
//!
//!    3'. Eigenvectors of `H` ([`eigvec`](crate::eigvec)), orthonormalised, `X = U2 U1^-1`.
//! 4. Guarded Newton-Kleinman refinement ([`refine`](crate::refine)): steps kept only while
//!    the `f64` residual falls, at most [`DynOptions::max_refinement_steps`].
//! 5. Verify: finite `X`, closed-loop eigenvalues of `A - S X` strictly stable (from the real
//!    Schur form of the refinement; faer's eigenvalues if that iteration failed), relative
//!    residual below [`DynOptions::residual_tol`], and (by default) `X >= 0` within
//!    [`PSD_RTOL`] if `Q >= 0`.

use faer::{Mat, MatRef, Side, c64};

use crate::balance::symplectic_scaling;
use crate::dense::{all_finite, fro_norm};
use crate::eigvec::eigenvector_solution;
use crate::error::{Error, Operand};
use crate::refine::{DEFAULT_REFINEMENT_STEPS, Evaluation, Newton, StepRule, closed_loop};
use crate::residual::{rel_of, residual};
use crate::schur::RealSchur;
use crate::sign::{graph_basis_rcond, sign_subspace};
use crate::validate::{check_entries, check_shape, check_square_a, symmetric_part};

/// Eigenvalues of the balanced Hamiltonian with `|Re(lambda)| <= IMAG_AXIS_RTOL * ||H||_F` are
/// treated as lying on the imaginary axis. Rounding moves a simple eigenvalue by about
/// `eps * cond(lambda) * ||H||`, so this admits eigenvalue condition numbers up to about `5e5`;
/// the smallest legitimate margin in the test set is `1.3e-6` (the IMM design at `rho = 10.01`,
/// just above `rho* = 10.0`) and `9.5e-6` (CAREX 2.9).
pub const IMAG_AXIS_RTOL: f64 = 1e-10;

/// Smallest accepted reciprocal 1-norm condition number of the orthonormal `U1`. The forward
/// error of `X = U2 U1^-1` grows like `eps / rcond`, so below `1e-12` the result would carry at
/// most four correct digits; CAREX 2.9 (`n = 55`) needs `5e-5`.
pub const MIN_RCOND_X1: f64 = 1e-12;

/// Largest accepted relative residual of a returned `X` (see [`DynDiagnostics::rel_residual`];
/// the dispatcher applies it to the compensated residual). A backward-stable solve reaches
/// `1e-15 .. 1e-13` even on ill-conditioned equations; `1e-10` leaves three orders of
/// magnitude for badly scaled data while still rejecting a wrong subspace.
pub const RESIDUAL_TOL: f64 = 1e-10;

/// `X` counts as positive semidefinite if `lambda_min(X) >= -PSD_RTOL * max |lambda(X)|`. Zero
/// eigenvalues of `X` (unobservable stable modes) are perturbed by about `cond * eps * ||X||`.
pub const PSD_RTOL: f64 = 1e-9;

/// Options of [`solve_care_dyn`]; the defaults are the named constants of this crate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynOptions {
    /// Apply symplectic power-of-two balancing to the Hamiltonian (default `true`).
    pub balance: bool,
    /// Maximum number of guarded Newton-Kleinman steps (default [`DEFAULT_REFINEMENT_STEPS`]).
    pub max_refinement_steps: usize,
    /// Imaginary-axis tolerance relative to `||H||_F` (default [`IMAG_AXIS_RTOL`]).
    pub imag_axis_rtol: f64,
    /// Smallest accepted `rcond(X1)` (default [`MIN_RCOND_X1`]).
    pub min_rcond: f64,
    /// Largest accepted relative residual (default [`RESIDUAL_TOL`]).
    pub residual_tol: f64,
    /// If `Q >= 0` (within [`DynOptions::psd_rtol`]), refuse an `X` that is not positive
    /// semidefinite (default `true`). With `Q >= 0` and `S >= 0` (LQR) the stabilising `X` is
    /// always `>= 0`; with an indefinite `S` (H-infinity) an indefinite `X` means `rho <= rho*`.
    /// With an indefinite `Q` (e.g. CAREX 1.4) no sign of `X` is implied and nothing is checked.
    pub require_psd: bool,
    /// Relative tolerance of the semidefiniteness test (default [`PSD_RTOL`]).
    pub psd_rtol: f64,
    /// Try the matrix sign function for the stable subspace first (default `true`); the
    /// eigenvector method runs if it is off or the sign function path fails any check.
    pub sign_function: bool,
}

impl Default for DynOptions {
    fn default() -> Self {
        Self {
            balance: true,
            max_refinement_steps: DEFAULT_REFINEMENT_STEPS,
            imag_axis_rtol: IMAG_AXIS_RTOL,
            min_rcond: MIN_RCOND_X1,
            residual_tol: RESIDUAL_TOL,
            require_psd: true,
            psd_rtol: PSD_RTOL,
            sign_function: true,
        }
    }
}

/// Quality measures of a solution returned by [`solve_care_dyn`].
#[derive(Clone, Debug, PartialEq)]
pub struct DynDiagnostics {
    /// `||R(X)||_F / (||Q||_F + 2 ||A^T X||_F + ||X S X||_F)`, `R(X)` the Riccati residual
    /// evaluated in `f64`.
    pub rel_residual: f64,
    /// Smallest eigenvalue of `X`.
    pub min_eig_x: f64,
    /// Largest real part of the eigenvalues of `A - S X` (negative for a stabilising `X`).
    pub max_closed_loop_real: f64,
    /// Eigenvalues of the closed loop `A - S X`.
    pub closed_loop_eigenvalues: Vec<c64>,
    /// Reciprocal 1-norm condition number of the block `U1` of an orthonormal basis `[U1; U2]`
    /// of the (balanced) stable subspace: the orthonormalised eigenvector basis
    /// ([`SubspaceMethod::Eigenvectors`], estimated from the explicit inverse) or `[I; X'] R^-1`,
    /// `R^T R = I + X'^2` ([`SubspaceMethod::SignFunction`], exact). Both are bases of the same
    /// subspace, so the two values agree within a factor `n` (the 1-norm condition number is not
    /// invariant under a change of orthonormal basis).
    pub rcond_x1: f64,
    /// `min |Re(lambda)| / ||H||_F` over the balanced Hamiltonian's eigenvalues (on the sign
    /// function path, from the closed-loop eigenvalues: `-max Re lambda(A - S X) / ||H||_F`).
    pub imag_axis_margin: f64,
    /// Number of Newton-Kleinman refinement steps accepted (the residual fell).
    pub refinement_steps: usize,
    /// Relative residual before refinement.
    pub rel_residual_unrefined: f64,
    /// Which method produced the stable subspace.
    pub method: SubspaceMethod,
}

/// How the stable invariant subspace of the Hamiltonian was computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum SubspaceMethod {
    /// Scaled Newton iteration for the matrix sign function, then least squares.
    SignFunction,
    /// Eigenvectors of the Hamiltonian (faer), orthonormalised.
    Eigenvectors,
}

/// A stabilising solution with its diagnostics.
#[derive(Clone, Debug)]
pub struct DynSolution {
    /// The symmetric stabilising solution `X`.
    pub x: Mat<f64>,
    /// How good it is.
    pub diagnostics: DynDiagnostics,
    /// The real Schur form of the closed loop `A - S X` of the returned `X` (`None` if its QR
    /// iteration failed and the eigenvalues came from faer), for reuse by callers that refine
    /// `X` further.
    pub closed_loop_schur: Option<RealSchur>,
}

/// Solves the continuous-time algebraic Riccati equation `A^T X + X A - X S X + Q = 0` for its
/// symmetric stabilising solution, for any dimension `n`, by the faer path of the
/// [module documentation](self).
///
/// `S` may be indefinite (H-infinity). A solution is returned only after it has been verified
/// (finite, stabilising, small residual, and `X >= 0` if required).
///
/// # Accuracy
/// Relative residual near round-off; forward error about `cond(CARE) * eps` (the CAREX
/// examples 1.3 to 2.9 of `tests/riccati_dyn.rs` assert `1e-14 .. 1e-11`, with both subspace
/// methods).
///
/// # Errors
/// * [`Error::Empty`], [`Error::NotSquare`], [`Error::ShapeMismatch`]: bad shapes.
/// * [`Error::NonFinite`], [`Error::MagnitudeOutOfRange`]: bad entries.
/// * [`Error::NotSymmetric`]: `S` or `Q` not symmetric.
/// * [`Error::NotConverged`]: faer's eigenvalue iteration failed.
/// * [`Error::ImaginaryAxisEigenvalue`], [`Error::WrongStableCount`]: no stabilising solution
///   (e.g. not stabilisable/detectable, or `rho <= rho*`).
/// * [`Error::X1Singular`]: the stable subspace is not a graph subspace.
/// * [`Error::NonFiniteResult`], [`Error::NotStabilising`], [`Error::ResidualTooLarge`],
///   [`Error::NotPositiveSemidefinite`]: the verification of the computed `X` failed.
///
/// # Example
/// ```
/// use faer::mat;
/// use imm_riccati::{DynOptions, lqr_quadratic, solve_care_dyn};
/// // Double integrator, B = [0; 1], R = 1, Q = I.
/// let a = mat![[0.0, 1.0], [0.0, 0.0]];
/// let b = mat![[0.0], [1.0]];
/// let s = lqr_quadratic(b.as_ref(), mat![[1.0]].as_ref())?.s;
/// let q = mat![[1.0, 0.0], [0.0, 1.0]];
/// let sol = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default())?;
/// let x12 = sol.x[(0, 1)];
/// assert!((x12 - 1.0).abs() < 1e-12);
/// assert!(sol.diagnostics.max_closed_loop_real < 0.0);
/// # Ok::<(), imm_riccati::Error>(())
/// ```
pub fn solve_care_dyn(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    opts: &DynOptions,
) -> Result<DynSolution, Error> {
    let n = check_square_a(a)?;
    check_shape(s, Operand::S, n, n)?;
    check_shape(q, Operand::Q, n, n)?;
    check_entries(a, Operand::A)?;
    check_entries(s, Operand::S)?;
    check_entries(q, Operand::Q)?;
    let s = symmetric_part(s, Operand::S)?;
    let q = symmetric_part(q, Operand::Q)?;
    let (s, q) = (s.as_ref(), q.as_ref());

    // Balancing D (powers of two, exact) and the balanced data.
    let d = if opts.balance { symplectic_scaling(a, s, q) } else { vec![1.0; n] };
    let ab = Mat::from_fn(n, n, |i, j| d[i] * a[(i, j)] / d[j]);
    let sb = Mat::from_fn(n, n, |i, j| d[i] * s[(i, j)] * d[j]);
    let qb = Mat::from_fn(n, n, |i, j| q[(i, j)] / (d[i] * d[j]));
    let m = 2 * n;
    let h = Mat::from_fn(m, m, |i, j| match (i < n, j < n) {
        (true, true) => ab[(i, j)],
        (true, false) => -sb[(i, j - n)],
        (false, true) => -qb[(i - n, j)],
        (false, false) => -ab[(j - n, i - n)],
    });
    let h_norm = fro_norm(h.as_ref());

    if opts.sign_function
        && let Some(sol) = solve_by_sign(a, s, q, &d, h.as_ref(), h_norm, opts)
    {
        return Ok(sol);
    }
    let (x, rcond, rel_margin) =
        eigenvector_solution(h.as_ref(), &d, h_norm, opts.imag_axis_rtol, opts.min_rcond)?;
    refine_and_verify(a, s, q, x, rcond, rel_margin, SubspaceMethod::Eigenvectors, opts)
}

/// Step 3 by the matrix sign function ([`sign_subspace`]) on the balanced Hamiltonian `h`,
/// then the shared refinement and verification. `None` if any of it fails (the caller then runs
/// the eigenvector method, which also classifies the failure), including an imaginary-axis
/// margin below [`DynOptions::imag_axis_rtol`]: the Hamiltonian's eigenvalues are those of the
/// closed loop `A - S X` and their negatives, so the margin is `-max Re lambda(A - S X) / ||H||_F`.
fn solve_by_sign(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    d: &[f64],
    h: MatRef<'_, f64>,
    h_norm: f64,
    opts: &DynOptions,
) -> Option<DynSolution> {
    let n = a.nrows();
    let m = 2 * n;
    let mut hcol = Vec::with_capacity(m * m);
    for j in 0..m {
        for i in 0..m {
            hcol.push(h[(i, j)]);
        }
    }
    let xb = sign_subspace(&hcol, n)?;
    let rcond = graph_basis_rcond(xb.as_ref())?;
    if !(rcond >= opts.min_rcond) {
        return None;
    }
    let x = Mat::from_fn(n, n, |i, j| d[i] * xb[(i, j)] * d[j]);
    if !all_finite(x.as_ref()) {
        return None;
    }
    let mut sol =
        refine_and_verify(a, s, q, x, rcond, 0.0, SubspaceMethod::SignFunction, opts).ok()?;
    let margin = if h_norm > 0.0 { -sol.diagnostics.max_closed_loop_real / h_norm } else { 0.0 };
    if !(margin > opts.imag_axis_rtol) {
        return None;
    }
    sol.diagnostics.imag_axis_margin = margin;
    Some(sol)
}

/// `lambda_min(M) >= -rtol * max |lambda(M)|` for symmetric `M`.
fn is_psd(m: MatRef<'_, f64>, rtol: f64) -> Result<bool, Error> {
    let ev = m.self_adjoint_eigenvalues(Side::Lower).map_err(|_| Error::NotConverged)?;
    let min = ev.iter().copied().fold(f64::INFINITY, f64::min);
    let max_abs = ev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    Ok(min >= -rtol * max_abs)
}

/// Refinement and verification shared by both subspace methods: guarded Newton-Kleinman steps
/// from `x` (symmetric, unbalanced; [`StepRule::ResidualFalls`], `f64` residual), then the
/// checks of step 5 of the [module documentation](self).
#[allow(clippy::too_many_arguments)]
fn refine_and_verify(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    x: Mat<f64>,
    rcond: f64,
    rel_margin: f64,
    method: SubspaceMethod,
    opts: &DynOptions,
) -> Result<DynSolution, Error> {
    let (r, denom) = residual(a, s, q, x.as_ref());
    let rel_unrefined = rel_of(&r, denom);
    let mut nk = Newton::new(x, r, rel_unrefined, None);
    nk.iterate(a, s, q, StepRule::ResidualFalls, Evaluation::Plain, opts.max_refinement_steps);
    let (rel, steps) = (nk.rel, nk.steps);
    // The real Schur form of the final closed loop gives its eigenvalues.
    let (x, schur) = nk.into_closed_loop_schur(a, s);

    if !all_finite(x.as_ref()) {
        return Err(Error::NonFiniteResult);
    }
    let cl = match &schur {
        Some(sch) => sch.eigenvalues(),
        None => closed_loop(a, s, x.as_ref()).eigenvalues().map_err(|_| Error::NotConverged)?,
    };
    let max_real = cl.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    if max_real.is_nan() || max_real >= 0.0 {
        return Err(Error::NotStabilising { max_real });
    }
    if rel.is_nan() || rel > opts.residual_tol {
        return Err(Error::ResidualTooLarge { rel_residual: rel });
    }
    let ev = x.self_adjoint_eigenvalues(Side::Lower).map_err(|_| Error::NotConverged)?;
    let min_eig = ev.iter().copied().fold(f64::INFINITY, f64::min);
    let max_abs_eig = ev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    if opts.require_psd && min_eig < -opts.psd_rtol * max_abs_eig && is_psd(q, opts.psd_rtol)? {
        return Err(Error::NotPositiveSemidefinite { min_eig });
    }
    Ok(DynSolution {
        x,
        diagnostics: DynDiagnostics {
            rel_residual: rel,
            min_eig_x: min_eig,
            max_closed_loop_real: max_real,
            closed_loop_eigenvalues: cl,
            rcond_x1: rcond,
            imag_axis_margin: rel_margin,
            refinement_steps: steps,
            rel_residual_unrefined: rel_unrefined,
            method,
        },
        closed_loop_schur: schur,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadratic::lqr_quadratic;
    use faer::mat;

    #[test]
    fn scalar_lqr_matches_closed_form() {
        // a x + x a - x^2 b^2/r + q = 0 -> x = r (a + sqrt(a^2 + b^2 q / r)) / b^2
        let (a, b, r, q) = (0.7, 2.0, 3.0, 5.0);
        let s = lqr_quadratic(mat![[b]].as_ref(), mat![[r]].as_ref()).expect("S").s;
        let sol = solve_care_dyn(
            mat![[a]].as_ref(),
            s.as_ref(),
            mat![[q]].as_ref(),
            &DynOptions::default(),
        )
        .expect("solution");
        let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
        assert!((sol.x[(0, 0)] - exact).abs() < 1e-14 * exact);
    }
}
