//! The Lyapunov certificate that the closed loop `Ac = A - S X` is Hurwitz: a computed
//! solution `P` of `Ac^T P + P Ac = -I`, proven positive definite and accurate enough
//! ([`hurwitz_certificate`], Lyapunov's theorem), and carried over to the `Ac` of a nearby `X`
//! ([`Certificate::max_re_bound`]). Used by every solve path instead of an eigenvalue
//! computation of `Ac` (the warm start must have it; the cold solve computes it on the way).

use crate::linalg::cholesky::positive_definite;
use crate::scalar::{Real, frobenius};
use nalgebra::SMatrix;

/// The Hurwitz certificate of `Ac` failed (the warm start is not known to be stabilising).
pub(crate) struct NotCertified;

/// A Lyapunov matrix: `P > 0` (proven) solving `(A - S X0)^T P + P (A - S X0) = -I` well
/// enough for [`hurwitz_certificate`]. Used again for the `A - S X` of a nearby `X`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Certificate<T, const N: usize> {
    pub p: SMatrix<T, N, N>,
}

impl<T: Real, const N: usize> Certificate<T, N> {
    /// `Some(b)` if `P` also proves `ac` Hurwitz, with `b < 0` an upper bound on the real
    /// parts of its eigenvalues.
    ///
    /// `Ac^T P + P Ac = -(I - E)`; when `||E||_F` plus its rounding bound, `e`, is at most 1/2
    /// ([`lyapunov_defect`]), every eigenpair `Ac v = l v` has
    /// `2 Re(l) v* P v = -v* (I - E) v <= -(1 - e) |v|^2`, so
    /// `Re l <= -(1 - e) / (2 ||P||_2) <= -(1 - e) / (2 ||P||_F)` (Lyapunov). The bound
    /// returned is shrunk by `1 - 16 N eps` for the rounding of the norms (relative errors of
    /// a few `N eps`).
    pub fn max_re_bound(&self, ac: &SMatrix<T, N, N>) -> Option<T> {
        let e = lyapunov_defect(ac, &self.p)?;
        let two = T::one() + T::one();
        let shrink = T::one() - T::of_f64(16.0 * N as f64) * T::EPSILON;
        let b = -(T::one() - e) / (two * frobenius(&self.p)) * shrink;
        if b.finite() && b < T::zero() { Some(b) } else { None }
    }
}

/// `||E||_F` for `E = Ac^T P + P Ac + I` plus a bound on its rounding error,
/// `2(N+2) eps ||Ac||_F ||P||_F`, if that is at most 1/2 (then `I - E > 0`).
fn lyapunov_defect<T: Real, const N: usize>(
    ac: &SMatrix<T, N, N>,
    p: &SMatrix<T, N, N>,
) -> Option<T> {
    let m = ac.tr_mul(p);
    let e = m + m.transpose() + SMatrix::<T, N, N>::identity();
    let nf = T::of_f64(N as f64);
    let two = T::one() + T::one();
    let round = two * (nf + two) * T::EPSILON * frobenius(ac) * frobenius(p);
    let e_bound = frobenius(&e) + round;
    if e_bound <= T::one() / two { Some(e_bound) } else { None }
}

/// `Some(e_bound)` if `p`, a computed solution of `Ac^T P + P Ac = -I`, proves that `Ac` is
/// Hurwitz (`e_bound`: `||E||_F` plus its rounding bound, see below).
///
/// Lyapunov's theorem: if `P > 0` and `Ac^T P + P Ac = -C` with `C > 0`, then for every
/// eigenpair `Ac v = l v`, `2 Re(l) v* P v = -v* C v < 0`, so `Re l < 0`. With the computed
/// `P` (exact as a floating-point matrix), `C = I - E` for `E = Ac^T P + P Ac + I`, and `C > 0`
/// whenever `||E||_2 <= ||E||_F < 1`. The test asks for `||E||_F` plus a bound on its rounding
/// error, `2(N+2) eps ||Ac||_F ||P||_F`, to be at most `1/2`, and for `P - delta I` to have a
/// Cholesky factorisation, with `delta = 2 N (N+1) eps max_i P_ii` at least Demmel's bound on
/// the backward error of floating-point Cholesky (so `P > 0` itself is proven, not just a
/// perturbation of it). The converse direction only matters for efficiency: a Hurwitz `Ac`
/// whose `P` is too ill-conditioned to certify is simply reported as not certified.
pub(crate) fn hurwitz_certificate<T: Real, const N: usize>(
    ac: &SMatrix<T, N, N>,
    p: &SMatrix<T, N, N>,
) -> Option<T> {
    let e_bound = lyapunov_defect(ac, p)?;
    let mut dmax = T::zero();
    for i in 0..N {
        if p[(i, i)] > dmax {
            dmax = p[(i, i)];
        }
    }
    let nf = T::of_f64(N as f64);
    let two = T::one() + T::one();
    let delta = two * nf * (nf + T::one()) * T::EPSILON * dmax;
    if positive_definite(p, delta) { Some(e_bound) } else { None }
}
