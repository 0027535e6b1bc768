//! Smallest eigenvalue of a small symmetric matrix (the `min_eig_x` diagnostic).
//!
//! The matrix is scaled by a power of two (exact) so that its largest entry is about 1,
//! reduced to tridiagonal form by the Householder reduction of [`super::hessenberg`]
//! (for a symmetric input the Hessenberg form is tridiagonal up to rounding; its diagonal and
//! sub-diagonal define the symmetric tridiagonal matrix used), and the eigenvalues of that
//! tridiagonal matrix are found by the implicit QL iteration with Wilkinson-type shifts
//! (EISPACK `tql1`). Every step is backward stable, so (Weyl) the computed smallest eigenvalue
//! is within about `10 N eps ||X||_2` of the exact one: a relative accuracy of `10 N eps` with
//! respect to `||X||_2` (`tests` check `100 N eps ||X||_F` against the nonsymmetric QR).
//! Cost for `N = 4`: about 1.8k instructions, against 5k for the nonsymmetric QR it replaces.

use super::cholesky::{Ldl, ldlt, positive_definite};
use super::hessenberg::{Sq, hessenberg};
use super::schur::NoConvergence;
use crate::scalar::{Real, frobenius};
use nalgebra::{SMatrix, SVector};

/// `sqrt(a^2 + b^2)` without overflow or destructive underflow.
#[inline]
fn pythag<T: Real>(a: T, b: T) -> T {
    let (a, b) = (a.abs(), b.abs());
    if a > b {
        let r = b / a;
        a * (T::one() + r * r).sqrt()
    } else if b > T::zero() {
        let r = a / b;
        b * (T::one() + r * r).sqrt()
    } else {
        T::zero()
    }
}

/// The smallest eigenvalue of the symmetric `x` (only its entries are read, it is not
/// re-symmetrised). Non-finite input or a QL iteration that does not converge within 30 sweeps
/// per eigenvalue gives [`NoConvergence`].
pub(crate) fn min_eigenvalue<T: Real, const N: usize>(
    x: &SMatrix<T, N, N>,
) -> Result<T, NoConvergence> {
    let zero = T::zero();
    let mut amax = zero;
    for v in x.iter() {
        if !v.finite() {
            return Err(NoConvergence);
        }
        let v = v.abs();
        amax = if v > amax { v } else { amax };
    }
    if amax == zero {
        return Ok(zero);
    }
    // Power-of-two scale to [1, 2): exact, and keeps squares of entries in range.
    let two = T::one() + T::one();
    let mut scale = T::one();
    let mut m = amax;
    while m >= two {
        m /= two;
        scale *= two;
    }
    while m < T::one() {
        m *= two;
        scale /= two;
    }
    let mut inv = T::one() / scale;
    if !(inv.finite() && scale.finite() && scale > zero) {
        // Subnormal or huge extremes: no scaling (the QL iteration copes, only less safely).
        scale = T::one();
        inv = T::one();
    }
    let mut h: Sq<T, N> = [[zero; N]; N];
    for (i, row) in h.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = x[(i, j)] * inv;
        }
    }
    let mut z: Sq<T, N> = [[zero; N]; N];
    hessenberg(&mut h, &mut z, false);
    let mut d = [zero; N];
    let mut e = [zero; N];
    for i in 0..N {
        d[i] = h[i][i];
        if i + 1 < N {
            // Average of the sub- and super-diagonal (equal up to rounding).
            e[i] = (h[i + 1][i] + h[i][i + 1]) / two;
        }
    }
    tql1(&mut d, &mut e)?;
    let mut mn = d[0];
    for &v in d.iter().skip(1) {
        mn = if v < mn { v } else { mn };
    }
    Ok(mn * scale)
}

/// One step of inverse iteration for a symmetric `x` without pivoting: `(X - shift I)^-1 v`
/// by `L D L^T` (`super::cholesky::ldlt`; only the lower triangle of `x` is read),
/// normalised; a pivot of magnitude below `tiny` (`eps ||X||_F`) is replaced by that (the usual treatment: a singular
/// `X - shift I` only means that `shift` is an eigenvalue). A third of the work of pivoted
/// elimination, and stable when `shift` is at most slightly above the smallest eigenvalue (the use in
/// [`min_eigenvalue_near`]): by Cauchy interlacing every leading principal submatrix of
/// `X - shift I` then has its eigenvalues at or above `lambda_min - shift`, so the pivots are
/// those of an (almost) semidefinite Cholesky factorisation. Elsewhere the result may be
/// poor, which only makes the certificate that follows fail. `None` if the result is zero or
/// not finite.
// Inlined on hosts (the tick's speed), shared on bare-metal targets (flash), as `frobenius`.
#[cfg_attr(not(target_os = "none"), inline(always))]
pub(crate) fn inverse_step<T: Real, const N: usize>(
    x: &SMatrix<T, N, N>,
    shift: T,
    v: &SVector<T, N>,
    tiny: T,
) -> Option<SVector<T, N>> {
    // l[i][j] (j < i): the unit lower factor; y: the forward solution.
    let Ldl { l, inv_d, .. } = ldlt(x, shift, Some(tiny))?;
    let mut y = *v;
    for j in 0..N {
        let mut yj = y[j];
        for k in 0..j {
            yj -= l[j][k] * y[k];
        }
        y[j] = yj;
    }
    for j in (0..N).rev() {
        // The reciprocal, not a second division on the substitution's critical path.
        let mut w = y[j] * inv_d[j];
        for i in j + 1..N {
            w -= l[i][j] * y[i];
        }
        y[j] = w;
    }
    let n = frobenius(&y);
    if n.finite() && n > T::zero() { Some(y / n) } else { None }
}

/// Rayleigh-quotient steps of [`min_eigenvalue_near`] at most: the iteration converges
/// cubically, so one takes an eigenvector error of 1e-4 (a control tick's change) to a
/// Rayleigh quotient at the round-off level; the second is for larger changes.
pub(crate) const RQI_STEPS: usize = 2;

/// The smallest eigenvalue of the symmetric `x`, certified, from an approximate eigenvector
/// `v` of it (unit length; for instance the previous control tick's); `v` is replaced by the
/// improved one. `None` when the certificate fails (use [`min_eigenvalue`]).
///
/// Rayleigh-quotient iteration (`w <- (X - rho I)^-1 w` normalised, `rho = w^T X w`, from
/// `w = v`; [`inverse_step`]), at most [`RQI_STEPS`] steps, each followed by the
/// certificate: with `delta = 32 N eps ||X||_F`, `X - sigma I`, `sigma = rho - delta`, must
/// pass the Cholesky test with Demmel's backward-error margin (as in the Lyapunov
/// certificate), which proves every eigenvalue above `sigma`, while the Rayleigh quotient is
/// never below `lambda_min` (up to its rounding, a few `N eps ||X||`). So
/// `|rho - lambda_min| <= delta` plus that rounding: within `40 N eps ||X||_F`, whatever `v`
/// was. The test passes once `rho - lambda_min` is below about `delta / 2`, which one step
/// reaches from a tick's change of `v`. Cost at `N = 4`: a sixth of [`min_eigenvalue`]'s.
#[cfg_attr(not(target_os = "none"), inline(always))]
pub(crate) fn min_eigenvalue_near<T: Real, const N: usize>(
    x: &SMatrix<T, N, N>,
    v: &mut SVector<T, N>,
) -> Option<T> {
    rayleigh_certified(x, v, RQI_STEPS)
}

/// [`min_eigenvalue_near`] with at most `steps` Rayleigh-quotient steps.
#[cfg_attr(not(target_os = "none"), inline(always))]
fn rayleigh_certified<T: Real, const N: usize>(
    x: &SMatrix<T, N, N>,
    v: &mut SVector<T, N>,
    steps: usize,
) -> Option<T> {
    let nf = T::of_f64(N as f64);
    let xnorm = frobenius(x);
    let delta = T::of_f64(32.0) * nf * T::EPSILON * xnorm;
    let two = T::one() + T::one();
    let chol_margin = two * nf * (nf + T::one()) * T::EPSILON;
    let (mut w, mut rho) = (*v, v.dot(&(x * *v)));
    for _ in 0..steps {
        w = inverse_step(x, rho, &w, xnorm * T::EPSILON)?;
        rho = w.dot(&(x * w));
        if !rho.finite() {
            return None;
        }
        let sigma = rho - delta;
        let mut m = *x;
        let mut dmax = T::zero();
        for i in 0..N {
            m[(i, i)] -= sigma;
            if m[(i, i)].abs() > dmax {
                dmax = m[(i, i)].abs();
            }
        }
        if positive_definite(&m, chol_margin * dmax) {
            *v = w;
            return Some(rho);
        }
    }
    None
}

/// The smallest eigenvalue of the symmetric `x` without an approximate eigenvector (a cold
/// solve's). One inverse-iteration step at 0 from the vector of ones, `v = X^-1 1`
/// normalised, is dominated by the eigenvector of the eigenvalue nearest 0 (the smallest, for
/// a positive definite `X`), the more so the smaller that eigenvalue is against the next.
/// `v` starts one certified Rayleigh-quotient step of [`min_eigenvalue_near`], whose
/// certificate bounds the result within `40 N eps ||X||_F`; if the certificate fails (close
/// smallest eigenvalues, an indefinite `X`), [`min_eigenvalue`]. Cost at `N = 4`: the cold
/// solve's acceptance 2.5k -> 1.6k instructions when the certificate passes (as on the IMM
/// design, whose `X` is ill-conditioned: the step starts close to the eigenvector); when it
/// fails, one inverse step and one Rayleigh step with its Cholesky test more than
/// [`min_eigenvalue`] (as on most random problems' `X`: of 400 random `N = 4` solutions, 97
/// were certified even with two Rayleigh steps; a probe, not a test). Above
/// [`COLD_START_MAX_N`], [`min_eigenvalue`] directly.
pub(crate) fn min_eigenvalue_cold<T: Real, const N: usize>(
    x: &SMatrix<T, N, N>,
) -> Result<T, NoConvergence> {
    if N > COLD_START_MAX_N {
        return min_eigenvalue(x);
    }
    let tiny = frobenius(x) * T::EPSILON;
    let ones = SVector::<T, N>::repeat(T::one());
    if let Some(mut v) = inverse_step(x, T::zero(), &ones, tiny)
        && let Some(m) = rayleigh_certified(x, &mut v, 1)
    {
        return Ok(m);
    }
    min_eigenvalue(x)
}

/// The largest `N` for which [`min_eigenvalue_cold`] tries the certified start: at `N = 8` a
/// failed attempt costs 3.1k instructions on top of [`min_eigenvalue`]'s 7.8k (the `X` of
/// `riccati/n8_f64`, callgrind), where random problems' `X` rarely has a smallest
/// eigenvalue that stands out.
pub(crate) const COLD_START_MAX_N: usize = 4;

/// Eigenvalues (unordered, in `d`) of the symmetric tridiagonal matrix with diagonal `d` and
/// sub-diagonal `e[..N-1]` (`e[N-1]` is ignored and destroyed): implicit QL with shifts.
fn tql1<T: Real, const N: usize>(d: &mut [T; N], e: &mut [T; N]) -> Result<(), NoConvergence> {
    let zero = T::zero();
    let two = T::one() + T::one();
    let eps = T::EPSILON;
    if N == 0 {
        return Ok(());
    }
    e[N - 1] = zero;
    for l in 0..N {
        let mut iter = 0u32;
        loop {
            let mut m = l;
            while m + 1 < N {
                let dd = d[m].abs() + d[m + 1].abs();
                if e[m].abs() <= eps * dd {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            iter += 1;
            if iter > 30 {
                return Err(NoConvergence);
            }
            let mut g = (d[l + 1] - d[l]) / (two * e[l]);
            let mut r = pythag(g, T::one());
            let sr = if g >= zero { r } else { -r };
            g = d[m] - d[l] + e[l] / (g + sr);
            let (mut s, mut c, mut p) = (T::one(), T::one(), zero);
            let mut early = false;
            let mut i = m;
            while i > l {
                i -= 1;
                let f = s * e[i];
                let b = c * e[i];
                r = pythag(f, g);
                e[i + 1] = r;
                if r == zero {
                    // Underflow: deflate and restart this eigenvalue.
                    d[i + 1] -= p;
                    e[m] = zero;
                    early = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + two * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
            }
            if early {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = zero;
        }
        if !d[l].finite() {
            return Err(NoConvergence);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::schur::eigenvalues;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn check<const N: usize>(seed: &mut u64, scale: f64) {
        let m = SMatrix::<f64, N, N>::from_fn(|_, _| lcg(seed) * scale);
        let x = (m + m.transpose()) * 0.5;
        let got = min_eigenvalue(&x).ok().unwrap();
        let e = eigenvalues(&x, 480).ok().unwrap();
        let want = e.re.iter().fold(f64::MAX, |a, &v| a.min(v));
        let norm = x.norm();
        assert!((got - want).abs() <= 100.0 * N as f64 * f64::EPSILON * norm, "{got} {want}");
    }

    #[test]
    fn matches_qr_on_random_symmetric() {
        let mut seed = 7u64;
        for _ in 0..200 {
            check::<1>(&mut seed, 1.0);
            check::<2>(&mut seed, 1e-30);
            check::<3>(&mut seed, 1e30);
            check::<4>(&mut seed, 1.0);
            check::<5>(&mut seed, 3.0);
            check::<8>(&mut seed, 1e-3);
        }
    }

    #[test]
    fn near_method_is_certified_or_declines() {
        let mut seed = 11u64;
        let (mut certified, mut total) = (0, 0);
        for k in 0..400 {
            let m = SMatrix::<f64, 4, 4>::from_fn(|_, _| lcg(&mut seed));
            let x = (m + m.transpose()) * 0.5 * 10f64.powi(k % 9 - 4);
            let want = min_eigenvalue(&x).ok().unwrap();
            // The exact eigenvector of the minimum, perturbed; and an arbitrary vector.
            let tiny = x.norm() * f64::EPSILON;
            let mut good = inverse_step(&x, want, &SVector::repeat(0.5), tiny).unwrap();
            good = inverse_step(&x, want, &good, tiny).unwrap();
            let p = SVector::<f64, 4>::from_fn(|_, _| lcg(&mut seed) * 1e-3);
            for mut v in [(good + p).normalize(), SVector::<f64, 4>::repeat(0.5)] {
                total += 1;
                if let Some(got) = min_eigenvalue_near(&x, &mut v) {
                    certified += 1;
                    let tol = 40.0 * 4.0 * f64::EPSILON * x.norm();
                    assert!((got - want).abs() <= tol, "{got} {want} {x}");
                }
            }
        }
        // Every start near the right eigenvector is certified; arbitrary ones often are not.
        assert!(certified >= 400 && certified < total, "{certified} of {total}");
    }

    /// The cold start agrees with the QL iteration within the certificate's `40 N eps
    /// ||X||_F` on random positive definite matrices `M M^T + c I` (`c = 1 .. 1e-7`) and on
    /// indefinite ones (where it falls back); it is certified where the smallest eigenvalue
    /// stands out (`c <= 1e-4` against `M M^T`'s, printed); and the vector of ones
    /// orthogonal to the smallest eigenvector costs only the fallback.
    #[test]
    fn cold_start_is_certified_or_falls_back() {
        let mut seed = 13u64;
        let (mut separated, mut certified) = (0, 0);
        for k in 0..400 {
            let m = SMatrix::<f64, 4, 4>::from_fn(|_, _| lcg(&mut seed));
            let c = 10f64.powi(-(k % 8));
            let x = if k % 4 == 3 {
                (m + m.transpose()) * 0.5
            } else {
                // The eigenvalue c on the unit vector w, the others at least 1 (U + I on
                // the complement of w, U positive semidefinite).
                let u =
                    m.column(0) * m.column(0).transpose() + m.column(1) * m.column(1).transpose();
                let w = m.column(2).normalize();
                let p = SMatrix::<f64, 4, 4>::identity() - w * w.transpose();
                p * (u + SMatrix::identity()) * p + w * w.transpose() * c
            } * 10f64.powi(k % 7 - 3);
            let want = min_eigenvalue(&x).ok().unwrap();
            let got = min_eigenvalue_cold(&x).ok().unwrap();
            let tol = 40.0 * 4.0 * f64::EPSILON * x.norm();
            assert!((got - want).abs() <= tol, "{got} {want} {x}");
            if k % 4 != 3 && c <= 1e-4 {
                separated += 1;
                let v = inverse_step(&x, 0.0, &SVector::repeat(1.0), x.norm() * f64::EPSILON);
                certified +=
                    usize::from(v.is_some_and(|mut v| rayleigh_certified(&x, &mut v, 1).is_some()));
            }
        }
        std::println!("cold start certified on {certified} of {separated} separated minima");
        assert!(certified * 10 >= separated * 9, "{certified} of {separated}");
        // diag(1, 2, 3) rotated so that the eigenvector of 1 is orthogonal to (1, 1, 1).
        let u = SMatrix::<f64, 3, 3>::from_columns(&[
            SVector::<f64, 3>::new(1.0, -1.0, 0.0).normalize(),
            SVector::<f64, 3>::new(1.0, 1.0, -2.0).normalize(),
            SVector::<f64, 3>::new(1.0, 1.0, 1.0).normalize(),
        ]);
        let d = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::from([1.0, 2.0, 3.0]));
        let x = u * d * u.transpose();
        let x = (x + x.transpose()) * 0.5;
        assert!((min_eigenvalue_cold(&x).ok().unwrap() - 1.0).abs() <= 1e-14);
    }

    #[test]
    fn known_spectra() {
        // diag(3, -2, 5, 1e-9) rotated by a fixed orthogonal matrix (a Householder reflector).
        let v = nalgebra::SVector::<f64, 4>::from([1.0, 2.0, -1.0, 0.5]).normalize();
        let h = SMatrix::<f64, 4, 4>::identity() - v * v.transpose() * 2.0;
        let dg =
            SMatrix::<f64, 4, 4>::from_diagonal(&nalgebra::SVector::from([3.0, -2.0, 5.0, 1e-9]));
        let x = h * dg * h.transpose();
        let x = (x + x.transpose()) * 0.5;
        assert!((min_eigenvalue(&x).ok().unwrap() + 2.0).abs() < 1e-14);
        let dg =
            SMatrix::<f64, 4, 4>::from_diagonal(&nalgebra::SVector::from([3.0, 2.0, 5.0, 1e-9]));
        let x = h * dg * h.transpose();
        let x = (x + x.transpose()) * 0.5;
        assert!((min_eigenvalue(&x).ok().unwrap() - 1e-9).abs() < 1e-14);
        // Repeated eigenvalues and the identity.
        let x = SMatrix::<f64, 4, 4>::identity() * 2.0;
        assert_eq!(min_eigenvalue(&x).ok().unwrap(), 2.0);
        assert_eq!(min_eigenvalue(&SMatrix::<f64, 3, 3>::zeros()).ok().unwrap(), 0.0);
        // Extreme magnitudes.
        let x = SMatrix::<f64, 2, 2>::new(3e-310, 0.0, 0.0, -1e-310);
        assert_eq!(min_eigenvalue(&x).ok().unwrap(), -1e-310);
        let x = SMatrix::<f64, 2, 2>::new(1e300, 0.0, 0.0, -1e307);
        assert_eq!(min_eigenvalue(&x).ok().unwrap(), -1e307);
        let mut x = SMatrix::<f32, 2, 2>::identity();
        x[(0, 1)] = f32::NAN;
        assert!(min_eigenvalue(&x).is_err());
    }
}
