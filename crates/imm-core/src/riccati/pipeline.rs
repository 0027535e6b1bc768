//! The pipeline shared by every solve path (cold, warm start, hinted, [`Refiner`](super::Refiner)):
//! steps 3-6 of `solve_care` on balanced data ([`eigen_solution`]: the Hamiltonian's Schur
//! form or the trial basis of inverse iteration, the stable basis, `X = X2 X1^-1`), step 7
//! ([`finish`]: Newton refinement in the eigenbasis or factorised) and step 8 ([`accept`]:
//! unbalancing and the acceptance checks).

use super::eigenbasis;
use super::error::RiccatiError;
use super::hamiltonian::{self, Balanced};
use super::newton::{self, refine, residual};
use super::options::{Diagnostics, Options, Solution};
use super::validate::check_dim;
use super::{charpoly, eigvec, invit};
use crate::linalg::hessenberg::{Reflectors, Sq, hessenberg_reflectors};
use crate::linalg::schur::{self, Hints};
use crate::linalg::{lu, symeig};
use crate::scalar::{Real, all_finite, frobenius, sym};
use nalgebra::{Complex, SMatrix, SVector};

/// Where [`eigen_solution`] puts the eigenvector basis of a cold solve, if asked to (a
/// separate output, so that the hinted solves do not carry it around).
pub(crate) type BasisOut<'a, T, const N: usize> =
    Option<&'a mut Option<eigenbasis::EigenBasis<T, N>>>;

/// What steps 3-6 of [`solve_care`](super::solve_care) produce.
pub(crate) struct EigenSolution<T, const N: usize> {
    /// The balanced `X` of the stable invariant subspace.
    pub(crate) xb: SMatrix<T, N, N>,
    /// The reciprocal condition number of `X1` (1-norm).
    pub(crate) rcond: T,
    /// The stable eigenvalues.
    pub(crate) eig: [Complex<T>; N],
    /// The basis came from inverse iteration (module `invit`), not from the Schur form: the
    /// solve must start over with the Schur form if this `X` fails.
    pub(crate) trial: bool,
}

/// Steps 3-6 of [`solve_care`](super::solve_care) on balanced data: the balanced `X` of the stable invariant
/// subspace, the rcond of `X1` and the stable eigenvalues. `previous` (approximate
/// eigenvalues, e.g. the previous tick's stable ones) gives the QR shifts `+-l` (see
/// `schur::hqr`); without it, in double precision, the shifts come from the characteristic
/// polynomial (module `charpoly`). `basis`, if given, receives the eigenvector basis of the
/// closed loop for the first refinement step (where `eigenbasis::applies`). With `trial`,
/// a cold solve first tries the basis from inverse iteration (module `invit`), marked so in
/// the result, and takes the Schur form only if that fails.
pub(crate) fn eigen_solution<T: Real, const N: usize>(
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
    let mut refl = Reflectors::<T, K>::new();
    hessenberg_reflectors(&mut h, &mut refl);
    let mut shifts = Hints::<T, K>::none();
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
    if let Some(basis) = tried
        && let Ok(e) = from_basis(basis, basis_out.as_deref_mut(), true)
    {
        return Ok(e);
    }
    refl.accumulate(&mut z);
    let eig = schur::hqr(&mut h, &mut z, true, true, opts.max_schur_iterations, &mut shifts)
        .map_err(|_| RiccatiError::SchurNotConverged)?;
    let basis = eigvec::stable_basis::<T, N, K>(&h, &z, &eig, hnorm, opts.imag_axis_tol)?;
    from_basis(basis, basis_out, false)
}

/// Step 6 of [`solve_care`](super::solve_care) for a stable basis: `X = X2 X1^-1` (balanced), the rcond of `X1`,
/// and the eigenvector basis into `basis_out` (where `eigenbasis::applies`).
pub(crate) fn from_basis<T: Real, const N: usize>(
    basis: eigvec::StableBasis<T, N>,
    basis_out: BasisOut<'_, T, N>,
    trial: bool,
) -> Result<EigenSolution<T, N>, RiccatiError> {
    let zero = T::zero();
    // X X1 = X2  <=>  X1^T X^T = X2^T.
    let inv_t = lu::inverse(&basis.x1.transpose()).ok_or(RiccatiError::SingularX1)?;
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

/// What a cold solve hands [`finish`].
pub(crate) struct ColdSolve<'a, T, const N: usize> {
    /// The Hamiltonian's stable eigenvalues (the closed loop's).
    pub(crate) eig: [Complex<T>; N],
    /// Where `eigenbasis::applies`, the eigenvector basis for the first step.
    pub(crate) basis: Option<&'a eigenbasis::EigenBasis<T, N>>,
    /// The basis is inverse iteration's, on trial (module `invit`): unless its first Newton
    /// step is accurate, [`finish`] fails rather than refining further.
    pub(crate) trial: bool,
}

/// Newton refinement in balanced coordinates, unbalancing, and the acceptance checks.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish<T: Real, const N: usize>(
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
pub(crate) fn accept<T: Real, const N: usize>(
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
    let x = sym(&bal.unbalance_x(xb));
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
