//! The Riccati residual and guarded Newton-Kleinman refinement (step 7 of `solve_care`).
//!
//! The Newton step is taken in correction form: with `Ac = A - S X` and the residual
//! `R(X) = A^T X + X A - X S X + Q`, solve `Ac^T D + D Ac = -R(X)` and set `X+ = X + D`
//! (then `R(X+) = -D S D`: quadratic convergence). The Lyapunov equation is solved as the
//! symmetric-vectorised `N(N+1)/2` linear system (`linalg::lyapunov`: LU with partial pivoting
//! on a fixed buffer of exactly that size, a compile-time constant per `N`). In the cold start, once a correction
//! is below `sqrt(eps) ||X||`, the next step may reuse that factorisation (a chord step, see
//! [`refine`]).
//!
//! The warm start's Hurwitz test of `A - S X0` is a Lyapunov certificate (module
//! `certificate`, [`hurwitz_certificate`]) that reuses the first Newton step's factorisation; the cold start
//! computes the same certificate opportunistically and carries it over to the final `X`
//! ([`Certificate::max_re_bound`]).

use super::certificate::{Certificate, NotCertified, hurwitz_certificate};
use crate::linalg::lyapunov::LyapLu;
use crate::scalar::{Real, all_finite, frobenius, sym};
use nalgebra::SMatrix;

/// A residual matrix, its relative size and the terms that size is relative to.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Residual<T, const N: usize> {
    pub r: SMatrix<T, N, N>,
    pub rel: T,
    /// `A^T X`.
    pub atx: SMatrix<T, N, N>,
    /// `X S X`.
    pub xsx: SMatrix<T, N, N>,
    /// `||Q||_F + ||X S X||_F`, the part of the denominator of `rel` that does not depend on `A`.
    pub den_qx: T,
}

/// `||R||_F / den` as in [`residual`]: 0 for a zero `R`, `T::MAX` for a zero `den` otherwise.
fn relative<T: Real>(num: T, den: T) -> T {
    if den > T::zero() {
        num / den
    } else if num == T::zero() {
        T::zero()
    } else {
        T::MAX
    }
}

impl<T: Real, const N: usize> Residual<T, N> {
    /// The residual of the same `X` after `A` moved by `da` (same `S` and `Q`):
    /// `R + da^T X + X da`, one product instead of [`residual`]'s
    /// three. Its rounding error is that of a fresh evaluation plus `eps ||da^T X||`, so a
    /// residual moved once from a fresh one is as good as a fresh one.
    pub(crate) fn move_by(&mut self, da: &SMatrix<T, N, N>, x: &SMatrix<T, N, N>) {
        let m = da.tr_mul(x);
        self.atx += m;
        // `m + m^T` is exactly symmetric, as `self.r` is.
        self.r += m + m.transpose();
        let two = T::one() + T::one();
        self.rel = relative(frobenius(&self.r), self.den_qx + two * frobenius(&self.atx));
    }

    /// The relative residual of `X = D^-1 Xb D^-1` on the unbalanced data `(A, S, Q)`, from
    /// this residual of the balanced `Xb` (`Ab = D^-1 A D`, `Sb = D^-1 S D^-1`, `Qb = D Q D`,
    /// `D = diag(d)` of powers of two). Every product term of `Ab^T Xb` and `Xb Sb Xb` is the
    /// unbalanced one times `d_i d_j`, exactly, so dividing by `d_i d_j` gives bit for bit the
    /// residual evaluated on the unbalanced data (barring underflow to subnormals), without
    /// the second evaluation. `q` is the unbalanced `Q`.
    pub(crate) fn unbalanced_rel(&self, q: &SMatrix<T, N, N>, d: &nalgebra::SVector<T, N>) -> T {
        // Powers of two: multiplying by the reciprocals is exact, as dividing is. The sums of
        // squares are taken in `frobenius`'s order, so the result is bit for bit `residual`'s.
        let dinv = d.map(|v| T::one() / v);
        let w = SMatrix::<T, N, N>::from_fn(|i, j| dinv[i] * dinv[j]);
        let (r, p, m) =
            (self.r.component_mul(&w), self.atx.component_mul(&w), self.xsx.component_mul(&w));
        let two = T::one() + T::one();
        relative(frobenius(&r), frobenius(q) + frobenius(&m) + two * frobenius(&p))
    }
}

/// `R = A^T X + X A - X S X + Q` and `||R||_F / (||Q||_F + 2||A^T X||_F + ||X S X||_F)`.
pub(crate) fn residual<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    x: &SMatrix<T, N, N>,
) -> Residual<T, N> {
    let p = a.tr_mul(x);
    let xsx = x * (s * x);
    let r = sym(&(p + p.transpose() - xsx + q));
    let two = T::one() + T::one();
    let den_qx = frobenius(q) + frobenius(&xsx);
    let rel = relative(frobenius(&r), den_qx + two * frobenius(&p));
    Residual { r, rel, atx: p, xsx, den_qx }
}

/// Up to `steps` guarded Newton-Kleinman steps on `x` (whose residual is `res`): a step is kept
/// only if it lowers the relative residual; refinement stops at the first rejected step, a
/// singular Lyapunov equation, or a correction `||D||_F <= tol ||X||_F`. Returns the number of
/// kept steps.
///
/// A step after a kept correction `D_prev` with `||D_prev||_F <= sqrt(eps) ||X||_F` first
/// tries the previous step's factorisation of the Lyapunov operator (a simplified-Newton or
/// chord step, one forward and back substitution instead of a new `N(N+1)/2`-square LU). A
/// chord step converges linearly with a factor of about `||D|| / ||D_prev||`, so it leaves an
/// error of about `||D||^2 / ||D_prev||`; it is taken only if that is at most `tol ||X||_F`
/// (then it reaches the same round-off floor as the Newton step) and otherwise discarded for a
/// full Newton step. The guard applies to either.
///
/// The first factorisation also solves `Ac^T P + P Ac = -I` (`Ac = A - S X` of the initial
/// `x`) as a second right-hand side; if [`hurwitz_certificate`] accepts `(Ac, P)`, `cert` is
/// set, and [`Certificate::max_re_bound`] then proves the final closed loop Hurwitz without
/// an eigenvalue computation. With `certify` (the warm start) the certificate is required:
/// [`NotCertified`] is returned if it fails (it is computed on its own if no step ran).
///
/// The crate's two other correction loops share this one's step ([`guarded_step`]) but not
/// its operator or stop rule, so they stay separate loops: `eigenbasis::refine` (the cold
/// solve's first steps, in the eigenvector basis: 1.6k instructions per Lyapunov solve against
/// 4.7k for this loop's factorisation and two solves, callgrind, see there) and
/// `tick::kept::KeptOperator::chord` (chord steps with an operator inverted on an earlier
/// tick, stopped at a residual target: the `warm` item of `scripts/profile_riccati.sh`, 3,953
/// instructions per solve, against 12,113 for `warm_newton`'s factorised steps).
#[allow(clippy::too_many_arguments)]
pub(crate) fn refine<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    x: &mut SMatrix<T, N, N>,
    res: &mut Residual<T, N>,
    steps: u8,
    tol: T,
    certify: bool,
    cert: &mut Option<Certificate<T, N>>,
) -> Result<u8, NotCertified> {
    // The packed Lyapunov system has exactly `N(N+1)/2` unknowns: one monomorphised size per
    // `N`, so that every loop bound of its factorisation is a compile-time constant.
    match N {
        1 => refine_m::<T, N, 1>(a, s, q, x, res, steps, tol, certify, cert),
        2 => refine_m::<T, N, 3>(a, s, q, x, res, steps, tol, certify, cert),
        3 => refine_m::<T, N, 6>(a, s, q, x, res, steps, tol, certify, cert),
        4 => refine_m::<T, N, 10>(a, s, q, x, res, steps, tol, certify, cert),
        5 => refine_m::<T, N, 15>(a, s, q, x, res, steps, tol, certify, cert),
        6 => refine_m::<T, N, 21>(a, s, q, x, res, steps, tol, certify, cert),
        7 => refine_m::<T, N, 28>(a, s, q, x, res, steps, tol, certify, cert),
        _ => refine_m::<T, N, 36>(a, s, q, x, res, steps, tol, certify, cert),
    }
}

/// [`refine`] on one `MM = N(N+1)/2` LU buffer.
#[allow(clippy::too_many_arguments)]
fn refine_m<T: Real, const N: usize, const MM: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    x: &mut SMatrix<T, N, N>,
    res: &mut Residual<T, N>,
    steps: u8,
    tol: T,
    certify: bool,
    cert: &mut Option<Certificate<T, N>>,
) -> Result<u8, NotCertified> {
    let mut kept = 0u8;
    let mut first = true;
    let mut lu = LyapLu::<T, MM>::new();
    let mut chord = false;
    let mut dprev = T::zero();
    let chord_tol = T::EPSILON.sqrt();
    let neg_eye = -SMatrix::<T, N, N>::identity();
    for _ in 0..steps {
        if res.rel == T::zero() {
            break;
        }
        let rhs = -res.r;
        // A chord step converges linearly with a factor estimated by `||D|| / ||D_prev||`;
        // it is used only if the error it leaves, about that factor times `||D||`, is within
        // the stopping tolerance, and replaced by a full Newton step otherwise.
        let chord_d = if chord {
            match lu.solve::<N, 1>([&rhs]) {
                Some([d]) if frobenius(&d) * frobenius(&d) <= tol * frobenius(x) * dprev => Some(d),
                _ => None,
            }
        } else {
            None
        };
        let d = if let Some(d) = chord_d {
            d
        } else {
            // Every factorisation takes the certificate's right-hand side too: one
            // monomorphised factorisation (flash on the drive), at the cost of one extra
            // substitution after the first step.
            let ac = a - s * *x;
            let solved = lu.factor_solve::<N, 2>(&ac, [&rhs, &neg_eye]);
            if first {
                first = false;
                *cert = solved
                    .as_ref()
                    .and_then(|[_, p]| hurwitz_certificate(&ac, p).map(|_| Certificate { p: *p }));
                if certify && cert.is_none() {
                    return Err(NotCertified);
                }
            }
            let Some([d, _]) = solved else {
                break;
            };
            d
        };
        if !guarded_step(a, s, q, x, &d, res) {
            break;
        }
        kept += 1;
        let (dn, xnrm) = (frobenius(&d), frobenius(x));
        if dn <= tol * xnrm {
            break;
        }
        chord = dn <= chord_tol * xnrm;
        dprev = dn;
    }
    if certify && first {
        // No factorisation ran (`steps == 0`, or an exact `X0`): certify on its own.
        let ac = a - s * *x;
        let zero = SMatrix::<T, N, N>::zeros();
        *cert = lu
            .factor_solve::<N, 2>(&ac, [&zero, &neg_eye])
            .and_then(|[_, p]| hurwitz_certificate(&ac, &p).map(|_| Certificate { p }));
        if cert.is_none() {
            return Err(NotCertified);
        }
    }
    Ok(kept)
}

/// `x <- sym(x + d)` and `res` <- its residual, if that is finite and lowers the relative
/// residual `res` of `x`; `false` leaves both unchanged (the guard of every refinement step).
pub(crate) fn guarded_step<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    x: &mut SMatrix<T, N, N>,
    d: &SMatrix<T, N, N>,
    res: &mut Residual<T, N>,
) -> bool {
    let xn = sym(&(*x + d));
    if !all_finite(&xn) {
        return false;
    }
    let rn = residual(a, s, q, &xn);
    if !(rn.rel < res.rel) {
        return false;
    }
    *x = xn;
    *res = rn;
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::schur::eigenvalues;

    fn solve_p<const N: usize, const MM: usize>(
        ac: &SMatrix<f64, N, N>,
    ) -> Option<SMatrix<f64, N, N>> {
        let neg_eye = -SMatrix::<f64, N, N>::identity();
        LyapLu::<f64, MM>::new().factor_solve::<N, 1>(ac, [&neg_eye]).map(|[p]| p)
    }

    /// `P` of `Ac^T P + P Ac = -I` (N = 1, 2 or 4).
    fn lyap_p<const N: usize>(ac: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
        match N {
            1 => solve_p::<N, 1>(ac),
            2 => solve_p::<N, 3>(ac),
            _ => solve_p::<N, 10>(ac),
        }
    }

    /// The certificate of `ac` with `X0 = 0`, if it passes.
    fn certificate<const N: usize>(ac: &SMatrix<f64, N, N>) -> Option<Certificate<f64, N>> {
        let p = lyap_p(ac)?;
        hurwitz_certificate(ac, &p)?;
        Some(Certificate { p })
    }

    fn certified<const N: usize>(ac: &SMatrix<f64, N, N>) -> bool {
        certificate(ac).is_some()
    }

    fn max_re<const N: usize>(ac: &SMatrix<f64, N, N>) -> f64 {
        let e = eigenvalues(ac, 480).ok().unwrap();
        e.re.iter().fold(f64::MIN, |a, &v| a.max(v))
    }

    fn rot4(d: SMatrix<f64, 4, 4>) -> SMatrix<f64, 4, 4> {
        let v = nalgebra::SVector::<f64, 4>::from([1.0, -2.0, 0.5, 1.5]).normalize();
        let h = SMatrix::<f64, 4, 4>::identity() - v * v.transpose() * 2.0;
        h * d * h
    }

    fn pair(re: f64, im: f64) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(re, im, -im, re)
    }

    #[test]
    fn unbalanced_residual_is_exact() {
        // Balanced data Ab = D^-1 A D, Sb = D^-1 S D^-1, Qb = D Q D, Xb = D X D with powers of
        // two: the derived residual equals the direct evaluation on (A, S, Q, X) bit for bit.
        let a = SMatrix::<f64, 3, 3>::new(-1.3, 2.1e3, 0.7, 1e-4, -0.2, 5.0, 3.0, -1e2, -7.0);
        let s = SMatrix::<f64, 3, 3>::new(2.0, 0.1, 3e4, 0.1, 1e-3, 0.0, 3e4, 0.0, 5e8);
        let q = SMatrix::<f64, 3, 3>::new(1e-2, 0.0, 0.1, 0.0, 4.0, 0.0, 0.1, 0.0, 9e3);
        let x = SMatrix::<f64, 3, 3>::new(0.3, 1e-3, 2e-5, 1e-3, 7.0, -1e-2, 2e-5, -1e-2, 1e-6);
        let d = nalgebra::SVector::<f64, 3>::from([1.0 / 64.0, 8.0, 1024.0]);
        let ab = SMatrix::<f64, 3, 3>::from_fn(|i, j| a[(i, j)] * d[j] / d[i]);
        let sb = SMatrix::<f64, 3, 3>::from_fn(|i, j| s[(i, j)] / (d[i] * d[j]));
        let qb = SMatrix::<f64, 3, 3>::from_fn(|i, j| q[(i, j)] * d[i] * d[j]);
        let xb = SMatrix::<f64, 3, 3>::from_fn(|i, j| x[(i, j)] * d[i] * d[j]);
        let direct = residual(&a, &s, &q, &x).rel;
        assert!(direct > 0.0);
        assert_eq!(residual(&ab, &sb, &qb, &xb).unbalanced_rel(&q, &d), direct);
    }

    /// The residual moved by a change of `A` agrees with a fresh evaluation at the new `A` to
    /// the rounding of the evaluation (`MOVE_ROUNDING` times `eps` times the denominator of
    /// the relative residual), for small and large changes.
    #[test]
    fn moved_residual_matches_a_fresh_one() {
        const MOVE_ROUNDING: f64 = 16.0;
        let a = SMatrix::<f64, 3, 3>::new(-1.3, 2.1, 0.7, 1e-1, -0.2, 5.0, 3.0, -1.0, -7.0);
        let s = SMatrix::<f64, 3, 3>::new(2.0, 0.1, 0.3, 0.1, 1.0, 0.0, 0.3, 0.0, 5.0);
        let q = SMatrix::<f64, 3, 3>::new(1.0, 0.0, 0.1, 0.0, 4.0, 0.0, 0.1, 0.0, 9.0);
        let x = SMatrix::<f64, 3, 3>::new(0.3, 1e-1, 2e-2, 1e-1, 7.0, -1e-2, 2e-2, -1e-2, 1.0);
        for scale in [1e-8, 1e-4, 1e-1, 1.0] {
            let da =
                SMatrix::<f64, 3, 3>::from_fn(|i, j| scale * (1.0 + i as f64 - 0.7 * j as f64));
            let mut moved = residual(&a, &s, &q, &x);
            moved.move_by(&da, &x);
            let fresh = residual(&(a + da), &s, &q, &x);
            let den = fresh.den_qx + 2.0 * frobenius(&fresh.atx);
            let tol = MOVE_ROUNDING * f64::EPSILON * den;
            assert!(frobenius(&(moved.r - fresh.r)) <= tol, "{scale}");
            assert!(frobenius(&(moved.atx - fresh.atx)) <= tol, "{scale}");
            assert!((moved.rel - fresh.rel).abs() <= MOVE_ROUNDING * f64::EPSILON, "{scale}");
            assert_eq!(moved.r, moved.r.transpose());
        }
    }

    #[test]
    fn certificate_carries_over_to_small_changes_only() {
        let a = SMatrix::<f64, 2, 2>::new(-1.0, 1.0, 0.0, -2.0);
        let s = SMatrix::<f64, 2, 2>::identity();
        let x0 = SMatrix::<f64, 2, 2>::new(0.5, 0.1, 0.1, 0.3);
        let ac = a - s * x0;
        let p = lyap_p(&ac).unwrap();
        assert!(hurwitz_certificate(&ac, &p).is_some());
        let cert = Certificate { p };
        let b0 = cert.max_re_bound(&ac).unwrap();
        assert!(max_re(&ac) <= b0 && b0 < 0.0, "{} {b0}", max_re(&ac));
        let ac1 = a - s * (x0 * (1.0 + 1e-3));
        let b1 = cert.max_re_bound(&ac1).unwrap();
        assert!(max_re(&ac1) <= b1 && b1 < 0.0);
        // X = -3 I makes A - S X = A + 3 I unstable: never covered.
        assert!(cert.max_re_bound(&(a + SMatrix::<f64, 2, 2>::identity() * 3.0)).is_none());
        assert!(cert.max_re_bound(&SMatrix::<f64, 2, 2>::from_element(f64::NAN)).is_none());
    }

    #[test]
    fn certificate_accepts_hurwitz() {
        assert!(certified(&SMatrix::<f64, 1, 1>::new(-1e-6)));
        assert!(certified(&rot4(SMatrix::from_diagonal(&[-1.0, -2.0, -3.0, -4.0].into()))));
        assert!(certified(&pair(-0.01, 1.0)));
        assert!(certified(&pair(-1.0, 1e4)));
        assert!(certified(&SMatrix::<f64, 2, 2>::new(-1.0, 1e3, 0.0, -1.0)));
        let mut m = rot4(SMatrix::from_diagonal(&[-1.0, -2.0, -3.0, -4.0].into()));
        m.fixed_view_mut::<2, 2>(0, 0).copy_from(&pair(-0.5, 3.0));
        assert_eq!(certified(&m), max_re(&m) < 0.0);
    }

    #[test]
    fn certificate_rejects_non_hurwitz() {
        // A real eigenvalue in the right half plane, at the origin, just right of it.
        for lam in [0.5, 0.0, 1e-12, -0.0] {
            let d = SMatrix::from_diagonal(&[-1.0, -2.0, lam, -3.0].into());
            assert!(!certified(&rot4(d)), "{lam}");
        }
        // Complex pairs on, just right of, and well right of the imaginary axis.
        for (re, im) in [(0.0, 1.0), (1e-12, 1.0), (1e-9, 1e3), (0.01, 1.0), (2.0, 0.1)] {
            assert!(!certified(&pair(re, im)), "{re} {im}");
            let mut m = rot4(SMatrix::from_diagonal(&[-1.0, -2.0, -3.0, -4.0].into()));
            m.fixed_view_mut::<2, 2>(1, 1).copy_from(&pair(re, im));
            assert!(max_re(&m) >= -1e-15);
            assert!(!certified(&m), "{re} {im}");
        }
        // Non-normal, unstable by a hair.
        assert!(!certified(&SMatrix::<f64, 2, 2>::new(1e-10, 1e3, 0.0, -1.0)));
        assert!(!certified(&SMatrix::<f64, 2, 2>::zeros()));
    }

    #[test]
    fn certificate_implies_hurwitz_on_random_matrices() {
        let mut seed = 3u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let (mut yes, mut stable_margin) = (0, 0);
        for k in 0..3000 {
            let shift = 3.0 * rnd();
            let scale = 10f64.powi(k % 7 - 3);
            let m = SMatrix::<f64, 4, 4>::from_fn(|i, j| {
                scale * (rnd() + if i == j { shift } else { 0.0 })
            });
            let mr = max_re(&m);
            let cert = certificate(&m);
            let c = cert.is_some();
            assert!(!c || mr < 0.0, "certified a non-Hurwitz matrix: {m} {mr}");
            if let Some(cert) = cert {
                yes += 1;
                // The bound on the real parts holds (X = X0 = 0, any S).
                let b = cert.max_re_bound(&m).unwrap();
                assert!(mr <= b && b < 0.0, "bound {b} below max Re {mr}: {m}");
            }
            if mr < -1e-3 * m.norm() {
                stable_margin += 1;
                assert!(c, "missed a clearly Hurwitz matrix: {m} {mr}");
            }
        }
        assert!(yes > 300 && stable_margin > 300, "{yes} {stable_margin}");
    }
}
