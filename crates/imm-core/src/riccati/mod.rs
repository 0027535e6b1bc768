//! The fixed-size Hamiltonian-eigenvector solver of the continuous algebraic Riccati equation
//!
//! ```text
//! A^T X + X A - X S X + Q = 0,      Q = Q^T >= 0,   S = S^T (possibly indefinite),
//! ```
//!
//! for the stabilising solution `X` (`A - S X` Hurwitz), as needed by eq. (25) of the paper
//! (`S = (2/r) B B^T - rho^-2 N N^T`, see [`hinf_quadratic`]) and by LQR (`S = B R^-1 B^T`, see
//! [`lqr_quadratic`]). `N = 1..=`[`MAX_N`], `f32` or `f64`, no allocation, no panic.
//!
//! # Algorithm ([`solve_care`], cold start)
//! 1. Validate: finite data, `Q` and `S` symmetric within `symmetry_tol` (then symmetrised).
//! 2. Symplectic power-of-two diagonal balancing of `H = [[A, -S], [-Q, -A^T]]`.
//! 3. Real Schur form `H = Z T Z^T`: Householder Hessenberg reduction and implicit Francis
//!    double-shift QR with deflation, on exactly `2N x 2N` arrays (one monomorphised size per
//!    `N`, compile-time loop bounds). A trailing `2 x 2` with real eigenvalues shifts twice at
//!    the one nearer its corner (LAPACK's rule), since the Hamiltonian's `+-l` pairs defeat the
//!    pair of shifts. Columns of `T` that belong only to trailing eigenvalues with `Re >= 0`
//!    are not updated (step 5 never reads them). In `f64` the first shifts of each deflation
//!    window are the Hamiltonian's eigenvalues from its characteristic polynomial `q(x^2)`
//!    (module `charpoly`: La Budde's recurrence, Laguerre's method, the last three roots in
//!    closed form), as for hinted solves: 14 -> 3 Francis sweeps on the scaled IMM design, a
//!    quarter of the sweeps on random problems; a sweep's deflation then also accepts a
//!    subdiagonal entry below `2N eps ||H||` (see `schur::hqr`). The reduction keeps its
//!    reflectors (`schur::Reflectors`), and `Z` is formed only for the Francis sweeps.
//! 4. Exactly `N` eigenvalues must have `Re < -imag_axis_tol ||H||_1` (and none may lie within
//!    that distance of the axis).
//! 5. Eigenvectors of the stable eigenvalues by back-substitution on `T`, mapped by `Z`; a
//!    complex pair contributes its real and imaginary parts. This basis `[X1; X2]` spans the
//!    stable invariant subspace. In `f64` (with at least one refinement step) the cold solve
//!    first skips the Francis sweeps of step 3: with the characteristic polynomial's
//!    eigenvalues, the eigenvectors of the Hessenberg form come directly (module `invit`: the
//!    recurrence on its rows, `K^2 / 2` multiply-adds per eigenvalue, whose residual is known
//!    exactly; pivoted inverse iteration where that residual is too large), mapped back by the
//!    reflectors. That basis is on trial: its `X` must pass the first eigenbasis Newton step's
//!    accuracy test (step 7) and every acceptance check (step 8), or the solve starts over
//!    with the Schur form. The solve ends with it on every random and IMM problem of the
//!    tests.
//! 6. `X = X2 X1^-1` by LU with partial pivoting (rcond of `X1` reported), symmetrised.
//!    (`X1^-1` itself is kept for the eigenbasis solves of step 7.)
//! 7. Up to `max_refinement_steps` guarded Newton-Kleinman steps (kept only if the residual
//!    falls); once a correction is below `sqrt(eps) ||X||`, the next step reuses the previous
//!    Lyapunov factorisation (a chord step), but only if its estimated remaining error
//!    `||D||^2 / ||D_prev||` is within `refine_tol ||X||`, else a full Newton step is taken
//!    (see `newton::refine`). The first factorisation also solves `Ac^T P + P Ac = -I` for a
//!    Lyapunov certificate of `Ac = A - S X0` (see below). In `f64` the cold solve first
//!    solves these Lyapunov equations in the eigenvector basis of step 5 instead, where
//!    `Ac = X1 L X1^-1` with `L` block diagonal (module `eigenbasis`: four products and tiny
//!    block solves, no factorisation), as long as the first correction is below
//!    `sqrt(eps) ||X||` (that solve loses `cond(X1)^2` in accuracy); else the factorised
//!    steps take over.
//! 8. Acceptance: relative residual `<= residual_tol` (on the caller's data; derived exactly from
//!    the balanced one, see `newton::Residual::unbalanced_rel`); `A - S X` Hurwitz, proven by the
//!    certificate of step 7 carried over to the final `X` (`newton::Certificate::max_re_bound`; the
//!    reported closed-loop eigenvalues are then the Hamiltonian's stable ones), or else by
//!    `max Re eig(A - S X) < 0` (the same QR algorithm, eigenvalues only, on exact `N x N`
//!    arrays, `schur::eigenvalues`); optionally `X > 0`. Anything else is a named
//!    [`RiccatiError`]. `min_eig_x` comes from a symmetric tridiagonal QL iteration (accurate to
//!    about `10 N eps ||X||_2`, see `symeig`); at `N <= 4`, first from a certified
//!    Rayleigh-quotient step started at `X^-1 1` (within `40 N eps ||X||_F`; it passes where the
//!    smallest eigenvalue stands out, as on the IMM design).
//!
//! [`refine_care`] (warm start) replaces steps 2-6 by a given `X0` (for instance the previous
//! control tick's solution): it checks that `A - S X0` is Hurwitz, runs Newton-Kleinman, applies
//! the same acceptance checks, and falls back to [`solve_care`] if any of this fails. The
//! Hurwitz check of `A - S X0` is a Lyapunov certificate rather than an eigenvalue computation:
//! the first Newton step's Lyapunov operator (`Ac = A - S X0`) is factorised once and also
//! solves `Ac^T P + P Ac = -I`; `Ac` is accepted as Hurwitz only if the computed `P` is
//! positive definite (Cholesky, with a margin covering its rounding) and the computed
//! Lyapunov residual is below 1/2 including its rounding bound, which proves `Re l < 0` for
//! every eigenvalue `l` of `Ac` (Lyapunov's theorem; details at `newton::hurwitz_certificate`).
//! A Hurwitz `Ac` too ill-conditioned to certify only costs a fallback to the cold solve. The
//! returned `X` still passes the step-8 acceptance either way: the certificate carried over to
//! it, with the eigenvalues of `A - S X` computed for the diagnostics (or, with
//! `Options::closed_loop_eigenvalues = false`, the certified bound on their real parts
//! reported instead), else the eigenvalue test.
//!
//! # Control ticks: the same solves, cheaper
//! Consecutive ticks solve nearly the same equation. Two entry points use that without
//! changing what is computed or checked:
//! - [`solve_care_hinted`] (module [`hinted`]): the cold solve above, with the previous
//!   ticks' eigenvalues `+-l` as the first QR shifts of each deflation window (14 -> 7
//!   Francis sweeps on the IMM design; a real pair `+-l` deflates in one sweep) and
//!   its eigenvector of `min eig X` as the start of a certified Rayleigh-quotient computation
//!   of `min_eig_x` (the every-tick policies of the controller);
//! - [`Refiner`] (module [`warm`]): the warm start with memory, chord steps on the Lyapunov
//!   operator kept from an earlier tick (its inverse), refreshed by a Newton step when they
//!   converge too slowly, the closed loop certified by the kept Lyapunov matrix (the
//!   controller's warm policy).
//!
//! # Accuracy
//! The Schur form is backward stable; the eigenvector basis loses accuracy in proportion to the
//! conditioning of the stable eigenvalues (close or defective ones), which the Newton steps then
//! recover as far as the Riccati equation's own condition number allows. Measured forward
//! relative errors `||X - X_ref||_F / ||X_ref||_F` against 60-digit mpmath references
//! (`tests/riccati_fixtures.rs`):
//! - `f64`: <= 5.4e-15 on random problems N = 1..8 with condition <= 1.2e4 (2.1e-14 at
//!   1.4e4), 1.3e-11 at condition 3e8, 1.1e-10 at 6e9; <= 3.9e-16 on the scaled IMM design at
//!   four operating points and rho = 12..100; <= 5.1e-16 on the same design in SI units
//!   (condition 2e25, handled by the symplectic balancing), 2.1e-16 with `Q = I` there
//!   (condition 1.1e22); 2.1e-16 and 1.2e-16 on CAREX 1.3 and 1.4. These are the cold solves
//!   that end with the inverse-iteration basis of step 5 (all of them here). (With the Schur
//!   form and the characteristic-polynomial shifts of step 3: <= 7.5e-15, 3.2e-14, 6.5e-12
//!   and 1.6e-10 on the random problems; the figures move with the rounding: one refinement
//!   step at `refine_tol` leaves `eps * cond`-level errors.)
//! - `f32`: <= 2e-7 on the scaled IMM design, 2e-7 on CAREX 1.3 and 1.4, <= 6.1e-6 on random
//!   problems with condition <= 1.4e4 (6.1e-6), 1.3e-3 at condition 3e8 and 1.9e-3 at 6e9
//!   (beyond `1 / eps`: where the residual test refuses, `ResidualTooLarge`, the test accepts
//!   that too): in `f32` expect about `1e-7 * cond` and design in scaled states (model.md
//!   section 6).
//!
//! These figures move by a few times between versions of the rounding details (which shifts
//! and reflector scalings are used): they are `eps * cond`-level errors, printed by
//! `cargo test --release --test riccati_fixtures -- --nocapture`.
//!
//! # Workspace
//! Everything lives on the stack: two `2N x 2N` arrays for the Schur form, `N x N` matrices, and
//! the two `N(N+1)/2`-square LU factors of the Lyapunov operator (10 x 10 at `N = 4`, 36 x 36 at
//! `N = 8`). A [`Refiner`] keeps one `N(N+1)/2`-square array between calls.

mod charpoly;
mod eigenbasis;
mod eigvec;
mod error;
mod hamiltonian;
pub mod hinted;
mod invit;
mod newton;
mod options;
mod rho;
mod schur;
pub mod sylvester;
mod symeig;
pub mod warm;
pub use error::RiccatiError;
pub use hinted::{SolveHints, solve_care_hinted};
pub use options::{Diagnostics, Options, RhoBracket, Solution};
pub use rho::{hinf_quadratic, lqr_quadratic, min_rho};
pub use warm::{
    CHORD_REFRESH, CHORD_TARGET_FRACTION, MAX_CHORD_STEPS, RefineKind, Refiner, lyapunov_unknowns,
};

use crate::scalar::{Real, all_finite, frobenius};
use hamiltonian::Balanced;
use nalgebra::{Complex, SMatrix, SVector};
use newton::{refine, residual, sym};
use schur::Sq;

/// The largest supported state dimension (the Hamiltonian is at most 16 x 16).
pub const MAX_N: usize = 8;

fn check_dim<const N: usize>() -> Result<(), RiccatiError> {
    if N == 0 || N > MAX_N { Err(RiccatiError::UnsupportedDimension) } else { Ok(()) }
}

fn max_abs<T: Real, const N: usize>(m: &SMatrix<T, N, N>) -> T {
    m.iter().fold(T::zero(), |acc, v| if v.abs() > acc { v.abs() } else { acc })
}

fn is_sym<T: Real, const N: usize>(m: &SMatrix<T, N, N>, tol: T) -> bool {
    let scale = max_abs(m);
    for i in 0..N {
        for j in i + 1..N {
            if !((m[(i, j)] - m[(j, i)]).abs() <= tol * scale) {
                return false;
            }
        }
    }
    true
}

/// Validated and symmetrised `(S, Q)`.
fn validate<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    opts: &Options<T>,
) -> Result<(SMatrix<T, N, N>, SMatrix<T, N, N>), RiccatiError> {
    validate_with(a, s, q, opts, &mut None).map(|(s, q, _)| (s, q))
}

/// The weights `(S, Q)` and symmetry tolerance that last passed [`validate`]: a sequence of
/// solves with the same weights (control ticks: only `A` moves) checks them once. Equal
/// inputs give equal checks, so [`validate_with`] returns what [`validate`] would.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ValidWeights<T, const N: usize> {
    s: SMatrix<T, N, N>,
    q: SMatrix<T, N, N>,
    symmetry_tol: T,
}

/// [`validate`], skipping the checks of `s` and `q` when they (and the symmetry tolerance)
/// equal the ones `memo` holds (the `bool` says so); `memo` is set to them when they pass.
#[allow(clippy::type_complexity)]
fn validate_with<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    opts: &Options<T>,
    memo: &mut Option<ValidWeights<T, N>>,
) -> Result<(SMatrix<T, N, N>, SMatrix<T, N, N>, bool), RiccatiError> {
    check_dim::<N>()?;
    if !opts.valid() {
        return Err(RiccatiError::InvalidOptions);
    }
    let same = memo.as_ref().is_some_and(|m| {
        // Every entry compared, without a branch each.
        let mut differ = m.symmetry_tol != opts.symmetry_tol;
        for (x, y) in m.s.iter().zip(s.iter()) {
            differ |= x != y;
        }
        for (x, y) in m.q.iter().zip(q.iter()) {
            differ |= x != y;
        }
        !differ
    });
    if !same {
        *memo = None;
    }
    if !(all_finite(a) && (same || (all_finite(s) && all_finite(q)))) {
        return Err(RiccatiError::NonFinite);
    }
    if !same {
        if !is_sym(q, opts.symmetry_tol) {
            return Err(RiccatiError::QNotSymmetric);
        }
        if !is_sym(s, opts.symmetry_tol) {
            return Err(RiccatiError::SNotSymmetric);
        }
        *memo = Some(ValidWeights { s: *s, q: *q, symmetry_tol: opts.symmetry_tol });
    }
    Ok((sym(s), sym(q), same))
}

/// Solves `A^T X + X A - X S X + Q = 0` for the stabilising `X` (cold start).
///
/// See the [module documentation](self) for the algorithm, the checks and the accuracy.
///
/// # Errors
/// A [`RiccatiError`] naming the first failed check; no `X` is returned unless its residual is
/// at most `opts.residual_tol` and `A - S X` is Hurwitz.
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

/// Where [`eigen_solution`] puts the eigenvector basis of a cold solve, if asked to (a
/// separate output, so that the hinted solves do not carry it around).
type BasisOut<'a, T, const N: usize> = Option<&'a mut Option<eigenbasis::EigenBasis<T, N>>>;

/// What steps 3-6 of [`solve_care`] produce.
struct EigenSolution<T, const N: usize> {
    /// The balanced `X` of the stable invariant subspace.
    xb: SMatrix<T, N, N>,
    /// The reciprocal condition number of `X1` (1-norm).
    rcond: T,
    /// The stable eigenvalues.
    eig: [Complex<T>; N],
    /// The basis came from inverse iteration (module `invit`), not from the Schur form: the
    /// solve must start over with the Schur form if this `X` fails.
    trial: bool,
}

/// Steps 3-6 of [`solve_care`] on balanced data: the balanced `X` of the stable invariant
/// subspace, the rcond of `X1` and the stable eigenvalues. `previous` (approximate
/// eigenvalues, e.g. the previous tick's stable ones) gives the QR shifts `+-l` (see
/// `schur::hqr`); without it, in double precision, the shifts come from the characteristic
/// polynomial (module `charpoly`). `basis`, if given, receives the eigenvector basis of the
/// closed loop for the first refinement step (where `eigenbasis::applies`). With `trial`,
/// a cold solve first tries the basis from inverse iteration (module `invit`), marked so in
/// the result, and takes the Schur form only if that fails.
fn eigen_solution<T: Real, const N: usize>(
    bal: &Balanced<T, N>,
    previous: Option<&[Complex<T>; N]>,
    basis: BasisOut<'_, T, N>,
    trial: bool,
    opts: &Options<T>,
) -> Result<EigenSolution<T, N>, RiccatiError> {
    check_dim::<N>()?;
    // The Schur form works on exactly `2N x 2N` arrays: one monomorphised size per `N`.
    match N {
        1 => eigen_k::<T, N, 2>(bal, previous, basis, trial, opts),
        2 => eigen_k::<T, N, 4>(bal, previous, basis, trial, opts),
        3 => eigen_k::<T, N, 6>(bal, previous, basis, trial, opts),
        4 => eigen_k::<T, N, 8>(bal, previous, basis, trial, opts),
        5 => eigen_k::<T, N, 10>(bal, previous, basis, trial, opts),
        6 => eigen_k::<T, N, 12>(bal, previous, basis, trial, opts),
        7 => eigen_k::<T, N, 14>(bal, previous, basis, trial, opts),
        _ => eigen_k::<T, N, 16>(bal, previous, basis, trial, opts),
    }
}

/// [`eigen_solution`] with `K = 2N`.
fn eigen_k<T: Real, const N: usize, const K: usize>(
    bal: &Balanced<T, N>,
    previous: Option<&[Complex<T>; N]>,
    mut basis_out: BasisOut<'_, T, N>,
    trial: bool,
    opts: &Options<T>,
) -> Result<EigenSolution<T, N>, RiccatiError> {
    if K != 2 * N {
        return Err(RiccatiError::UnsupportedDimension);
    }
    let zero = T::zero();
    let mut h: Sq<T, K> = [[zero; K]; K];
    let mut z: Sq<T, K> = [[zero; K]; K];
    for (i, row) in z.iter_mut().enumerate() {
        row[i] = T::one();
    }
    let hnorm = hamiltonian::build(bal, &mut h);
    if !hnorm.finite() {
        return Err(RiccatiError::NonFinite);
    }
    // The reflectors are kept, and `Z` formed only for the Schur form: the trial basis below
    // maps its few vectors back by the reflectors themselves.
    let mut refl = schur::Reflectors::<T, K>::new();
    schur::hessenberg_reflectors(&mut h, &mut refl);
    let mut shifts = schur::Hints::<T, K>::none();
    let cold_shifts = match previous {
        None if charpoly::applies::<T>() => charpoly::stable_eigenvalues::<T, N, K>(&h, hnorm),
        _ => None,
    };
    if let Some(e) = previous.or(cold_shifts.as_ref()) {
        // The Hamiltonian's spectrum is `+-l`: each previous stable `l` and its partner `-l`
        // (a complex pair once, by its member with positive imaginary part).
        for l in e.iter().filter(|l| l.im >= T::zero()) {
            shifts.push_pair(l.re, l.im);
        }
    }
    // The f64 cold solve first tries inverse iteration at the polynomial's eigenvalues (module
    // `invit`), which leaves `h` as it is for the Schur form if it fails.
    let tried = match (&cold_shifts, trial) {
        // (`applies` again: a compile-time constant, so that single precision links none of it.)
        (Some(e), true) if invit::applies::<T>() => {
            invit::stable_basis::<T, N, K>(&h, &refl, e, hnorm, opts.imag_axis_tol)
        }
        _ => None,
    };
    if let Some(basis) = tried {
        if let Ok(e) = from_basis(basis, basis_out.as_deref_mut(), true) {
            return Ok(e);
        }
    }
    refl.accumulate(&mut z);
    let eig = schur::hqr(&mut h, &mut z, true, true, opts.max_schur_iterations, &mut shifts)
        .map_err(|_| RiccatiError::SchurNotConverged)?;
    let basis = eigvec::stable_basis::<T, N, K>(&h, &z, &eig, hnorm, opts.imag_axis_tol)?;
    from_basis(basis, basis_out, false)
}

/// Step 6 of [`solve_care`] for a stable basis: `X = X2 X1^-1` (balanced), the rcond of `X1`,
/// and the eigenvector basis into `basis_out` (where `eigenbasis::applies`).
fn from_basis<T: Real, const N: usize>(
    basis: eigvec::StableBasis<T, N>,
    basis_out: BasisOut<'_, T, N>,
    trial: bool,
) -> Result<EigenSolution<T, N>, RiccatiError> {
    let zero = T::zero();
    // X X1 = X2  <=>  X1^T X^T = X2^T.
    let inv_t = newton::inverse(&basis.x1.transpose()).ok_or(RiccatiError::SingularX1)?;
    let n1 = basis.x1.column_iter().fold(zero, |m, c| {
        let v = c.lp_norm(1);
        if v > m { v } else { m }
    });
    // ||X1^-1||_1 = ||X1^-T||_inf.
    let ninv = inv_t.row_iter().fold(zero, |m, r| {
        let v = r.lp_norm(1);
        if v > m { v } else { m }
    });
    let rcond = T::one() / (n1 * ninv);
    if !(rcond.finite() && rcond > T::EPSILON) {
        return Err(RiccatiError::SingularX1);
    }
    let xt = inv_t * basis.x2.transpose();
    let xb = sym(&xt.transpose());
    if !all_finite(&xb) {
        return Err(RiccatiError::NonFinite);
    }
    if let Some(out) = basis_out.filter(|_| eigenbasis::applies::<T>()) {
        *out =
            Some(eigenbasis::EigenBasis::new(basis.x1, inv_t.transpose(), basis.lam, &basis.eig));
    }
    Ok(EigenSolution { xb, rcond, eig: basis.eig, trial })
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
    let xb = SMatrix::<T, N, N>::from_fn(|i, j| x0[(i, j)] * bal.d[i] * bal.d[j]);
    let xb = sym(&xb);
    // `finish` with `certify` first proves `A - S X0` Hurwitz by a Lyapunov certificate (see
    // `newton::hurwitz_certificate`), sharing the factorisation of the first Newton step, and
    // fails if it cannot.
    let steps = if opts.max_refinement_steps == 0 { 1 } else { opts.max_refinement_steps };
    if let Ok(sol) = finish(&q_sym, &bal, xb, steps, T::one(), None, true, opts) {
        return Ok(sol);
    }
    solve_care(a, &s_sym, &q_sym, opts)
}

/// What a cold solve hands [`finish`].
struct ColdSolve<'a, T, const N: usize> {
    /// The Hamiltonian's stable eigenvalues (the closed loop's).
    eig: [Complex<T>; N],
    /// Where `eigenbasis::applies`, the eigenvector basis for the first step.
    basis: Option<&'a eigenbasis::EigenBasis<T, N>>,
    /// The basis is inverse iteration's, on trial (module `invit`): unless its first Newton
    /// step is accurate, [`finish`] fails rather than refining further.
    trial: bool,
}

/// Newton refinement in balanced coordinates, unbalancing, and the acceptance checks.
#[allow(clippy::too_many_arguments)]
fn finish<T: Real, const N: usize>(
    q: &SMatrix<T, N, N>,
    bal: &Balanced<T, N>,
    mut xb: SMatrix<T, N, N>,
    steps: u8,
    rcond: T,
    cold: Option<ColdSolve<'_, T, N>>,
    certify: bool,
    opts: &Options<T>,
) -> Result<Solution<T, N>, RiccatiError> {
    let mut res_b = residual(&bal.a, &bal.s, &bal.q, &xb);
    let mut cert = None;
    // A cold solve first refines in its eigenvector basis (module `eigenbasis`): no
    // factorisation of the Lyapunov operator unless that basis is not accurate enough for a
    // step. The factorised steps then take over, and their first factorisation gives the
    // Lyapunov certificate; otherwise the eigenbasis solve gives it.
    let (mut kept, mut done) = (0, false);
    // (`applies` again: a compile-time constant, so that single precision links none of it.)
    let eb =
        cold.as_ref().and_then(|c| c.basis).filter(|_| steps > 0 && eigenbasis::applies::<T>());
    if let Some(eb) = eb {
        let ac0 = bal.a - bal.s * xb;
        let (a, s, qb) = (&bal.a, &bal.s, &bal.q);
        (kept, done) =
            eigenbasis::refine(eb, a, s, qb, &mut xb, &mut res_b, steps, opts.refine_tol);
        if done || kept == steps {
            done = true;
            cert = eigenbasis::certificate(eb, &ac0);
        } else if kept == 0 && cold.as_ref().is_some_and(|c| c.trial) {
            // The trial basis's X is not accurate enough: the caller takes the Schur form.
            // (Any error does; this one is never returned from the solve.)
            return Err(RiccatiError::ResidualTooLarge);
        }
    }
    if !done {
        kept += refine(
            &bal.a,
            &bal.s,
            &bal.q,
            &mut xb,
            &mut res_b,
            steps - kept,
            opts.refine_tol,
            certify,
            &mut cert,
        )
        .map_err(|_| RiccatiError::NotStabilizing)?;
    }
    let ac = bal.a - bal.s * xb;
    let bound = cert.as_ref().and_then(|c| c.max_re_bound(&ac));
    accept(q, bal, &xb, &res_b, kept, rcond, cold.map(|c| c.eig), bound, &ac, None, opts)
}

/// Unbalancing and the acceptance checks (step 8) of a refined balanced `xb` with residual
/// `res_b` and closed loop `ac = Ab - Sb Xb`; `bound` is the Lyapunov certificate's bound on
/// `max Re eig(ac)` when it holds. With `v_min`, an approximate eigenvector of the smallest
/// eigenvalue of `X` (a warm start's), `min_eig_x` is first tried by the certified
/// `symeig::min_eigenvalue_near`, and `v_min` is left aimed at the minimum.
#[allow(clippy::too_many_arguments)]
fn accept<T: Real, const N: usize>(
    q: &SMatrix<T, N, N>,
    bal: &Balanced<T, N>,
    xb: &SMatrix<T, N, N>,
    res_b: &newton::Residual<T, N>,
    kept: u8,
    rcond: T,
    hamiltonian_eig: Option<[Complex<T>; N]>,
    bound: Option<T>,
    ac: &SMatrix<T, N, N>,
    v_min: Option<&mut SVector<T, N>>,
    opts: &Options<T>,
) -> Result<Solution<T, N>, RiccatiError> {
    // Powers of two: multiplying by the reciprocals is exact, as dividing is.
    let dinv = bal.d.map(|v| T::one() / v);
    let x = SMatrix::<T, N, N>::from_fn(|i, j| xb[(i, j)] * (dinv[i] * dinv[j]));
    let x = sym(&x);
    if !all_finite(&x) {
        return Err(RiccatiError::NonFinite);
    }
    let res = res_b.unbalanced_rel(q, &bal.d);
    if !(res <= opts.residual_tol) {
        return Err(RiccatiError::ResidualTooLarge);
    }
    // Hurwitz test of the returned X: the Lyapunov certificate of the first Newton step,
    // carried over to the final X (`Certificate::max_re_bound`), with the Hamiltonian's stable
    // eigenvalues as the closed-loop ones (cold) or, if asked, only the certified bound
    // (warm); otherwise the eigenvalues of A - S X.
    let (max_re, stable_eigenvalues) = match (hamiltonian_eig, bound) {
        (Some(e), Some(_)) => {
            let max_re = e.iter().fold(-T::MAX, |m, v| if v.re > m { v.re } else { m });
            (max_re, e)
        }
        (None, Some(b)) if !opts.closed_loop_eigenvalues => (b, [Complex::new(T::NAN, T::NAN); N]),
        _ => closed_loop_eigenvalues(ac, opts)?,
    };
    if !(max_re < T::zero()) {
        return Err(RiccatiError::NotStabilizing);
    }
    let near = v_min.as_ref().and_then(|v| {
        let mut w = **v;
        symeig::min_eigenvalue_near(&x, &mut w).map(|m| (m, w))
    });
    let min_eig_x = match near {
        Some((m, w)) => {
            if let Some(v) = v_min {
                *v = w;
            }
            m
        }
        None => {
            // Without an approximate eigenvector (cold), first from `X^-1 1`.
            let m = if v_min.is_some() {
                symeig::min_eigenvalue(&x)
            } else {
                symeig::min_eigenvalue_cold(&x)
            }
            .map_err(|_| RiccatiError::SchurNotConverged)?;
            if let Some(v) = v_min {
                // Aim the eigenvector at the minimum for the next call (an exact shift: one
                // inverse-iteration step).
                if let Some(w) = symeig::inverse_step(&x, m, v, frobenius(&x) * T::EPSILON) {
                    *v = w;
                }
            }
            m
        }
    };
    if opts.require_positive_definite && !(min_eig_x > T::zero()) {
        return Err(RiccatiError::NotPositiveDefinite);
    }
    Ok(Solution {
        x,
        diagnostics: Diagnostics {
            residual: res,
            min_eig_x,
            max_re_closed_loop: max_re,
            rcond_x1: rcond,
            refinement_steps: kept,
            stable_eigenvalues,
        },
    })
}

/// The largest real part and the eigenvalues of the closed loop `ac` (Francis QR,
/// eigenvalues only).
#[allow(clippy::type_complexity)]
fn closed_loop_eigenvalues<T: Real, const N: usize>(
    ac: &SMatrix<T, N, N>,
    opts: &Options<T>,
) -> Result<(T, [Complex<T>; N]), RiccatiError> {
    let cl = schur::eigenvalues(ac, opts.max_schur_iterations)
        .map_err(|_| RiccatiError::SchurNotConverged)?;
    let mut max_re = -T::MAX;
    let mut e = [Complex::new(T::zero(), T::zero()); N];
    for (k, v) in e.iter_mut().enumerate() {
        if !(cl.re[k].finite() && cl.im[k].finite()) {
            return Err(RiccatiError::NonFinite);
        }
        if cl.re[k] > max_re {
            max_re = cl.re[k];
        }
        *v = Complex::new(cl.re[k], cl.im[k]);
    }
    Ok((max_re, e))
}
