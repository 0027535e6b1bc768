//! Residual, symmetric Lyapunov solver and guarded Newton-Kleinman refinement.
//!
//! The Newton step is taken in correction form: with `Ac = A - S X` and the residual
//! `R(X) = A^T X + X A - X S X + Q`, solve `Ac^T D + D Ac = -R(X)` and set `X+ = X + D`
//! (then `R(X+) = -D S D`: quadratic convergence). The Lyapunov equation is solved as the
//! symmetric-vectorised `N(N+1)/2` linear system (LU with partial pivoting on a fixed buffer
//! of exactly that size, a compile-time constant per `N`). In the cold start, once a correction
//! is below `sqrt(eps) ||X||`, the next step may reuse that factorisation (a chord step, see
//! [`refine`]).
//!
//! The warm start's Hurwitz test of `A - S X0` is a Lyapunov certificate
//! ([`hurwitz_certificate`]) that reuses the first Newton step's factorisation; the cold start
//! computes the same certificate opportunistically and carries it over to the final `X`
//! ([`Certificate::max_re_bound`]).

use crate::scalar::{Real, all_finite, frobenius};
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

/// `(M + M^T)/2`.
#[inline]
pub(crate) fn sym<T: Real, const N: usize>(m: &SMatrix<T, N, N>) -> SMatrix<T, N, N> {
    let half = T::one() / (T::one() + T::one());
    (m + m.transpose()) * half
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

#[inline(always)]
fn packed(i: usize, j: usize, n: usize) -> usize {
    // Upper triangle, row by row: row i starts at i*n - i*(i-1)/2.
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    i * n - (i * i.saturating_sub(1)) / 2 + (j - i)
}

/// The LU factorisation with partial pivoting of the symmetric-vectorised Lyapunov operator
/// `Y -> Ac^T Y + Y Ac` on the `MM = N(N+1)/2` packed unknowns, stored as the elimination
/// record: step `col` interchanges rows `col` and `piv[col]`, then subtracts `l[col][r]` times
/// row `col` from each row `r > col` (positions at that step, so [`LyapLu::solve`] replays the
/// steps in order; stored by step, so that the replay reads contiguous rows); `U` on and above
/// the diagonal of `u`, the reciprocals of its diagonal in `dinv`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LyapLu<T, const MM: usize> {
    u: [[T; MM]; MM],
    l: [[T; MM]; MM],
    dinv: [T; MM],
    piv: [usize; MM],
}

impl<T: Real, const MM: usize> LyapLu<T, MM> {
    pub(crate) fn new() -> Self {
        let zero = T::zero();
        Self { u: [[zero; MM]; MM], l: [[zero; MM]; MM], dinv: [zero; MM], piv: [0; MM] }
    }

    /// Builds and factorises the operator of `ac` and solves `Ac^T Y_r + Y_r Ac = C_r` on the
    /// way (the right-hand sides eliminated with the matrix). `None` if `N(N+1)/2 != MM`, the
    /// operator is zero or not finite, a pivot is below `eps max|entry|` (numerically
    /// singular) or a solution is not finite.
    pub(crate) fn factor_solve<const N: usize, const R: usize>(
        &mut self,
        ac: &SMatrix<T, N, N>,
        c: [&SMatrix<T, N, N>; R],
    ) -> Option<[SMatrix<T, N, N>; R]> {
        let mut b = pack::<T, N, MM, R>(c)?;
        if !self.factor::<N, R>(ac, &mut b) {
            return None;
        }
        self.back_substitute(&mut b);
        unpack::<T, N, MM, R>(&b)
    }

    fn factor<const N: usize, const R: usize>(
        &mut self,
        ac: &SMatrix<T, N, N>,
        b: &mut [[T; R]; MM],
    ) -> bool {
        if N * (N + 1) / 2 != MM {
            return false;
        }
        let zero = T::zero();
        let mut idx = [[0usize; N]; N];
        for (i, r) in idx.iter_mut().enumerate() {
            for (j, v) in r.iter_mut().enumerate() {
                *v = packed(i, j, N).min(MM - 1);
            }
        }
        let a = &mut self.u;
        for row in a.iter_mut() {
            *row = [zero; MM];
        }
        let mut row = 0usize;
        for i in 0..N {
            for j in i..N {
                // Row `packed(i, j)`: the (i, j) entry of `Ac^T Y + Y Ac`.
                let ar = &mut a[row.min(MM - 1)];
                for k in 0..N {
                    ar[idx[k][j]] += ac[(k, i)];
                    ar[idx[i][k]] += ac[(k, j)];
                }
                row += 1;
            }
        }
        let mut amax = zero;
        for row in a.iter() {
            for v in row.iter() {
                let v = v.abs();
                amax = if v > amax { v } else { amax };
            }
        }
        if !(amax.finite() && amax > zero) {
            return false;
        }
        let tiny = amax * T::EPSILON;
        let l = &mut self.l;
        for col in 0..MM {
            let mut p = col;
            let mut pv = a[col][col].abs();
            for (r, row) in a.iter().enumerate().skip(col + 1) {
                let v = row[col].abs();
                if v > pv {
                    pv = v;
                    p = r;
                }
            }
            if !(pv > tiny) {
                return false;
            }
            self.piv[col] = p;
            if p != col {
                a.swap(p, col);
                b.swap(p, col);
            }
            let (top, rest) = a.split_at_mut(col + 1);
            let prow = &top[col];
            let inv = T::one() / prow[col];
            self.dinv[col] = inv;
            let (btop, brest) = b.split_at_mut(col + 1);
            let bc = btop[col];
            let it = rest.iter_mut().zip(l[col][col + 1..].iter_mut()).zip(brest.iter_mut());
            for ((row, lv), bv) in it {
                let f = row[col] * inv;
                *lv = f;
                if f != zero {
                    // Whole-row update (constant length, vectorised): the entries left of
                    // `col` are never read again, so updating them too changes nothing.
                    for (x, &pvv) in row.iter_mut().zip(prow.iter()) {
                        *x -= f * pvv;
                    }
                    for (x, &v) in bv.iter_mut().zip(bc.iter()) {
                        *x -= f * v;
                    }
                }
            }
        }
        true
    }

    /// Solves `Ac^T Y_r + Y_r Ac = C_r` for `R` symmetric right-hand sides with the stored
    /// factorisation (the elimination replayed on them). `None` if a solution is not finite.
    pub(crate) fn solve<const N: usize, const R: usize>(
        &self,
        c: [&SMatrix<T, N, N>; R],
    ) -> Option<[SMatrix<T, N, N>; R]> {
        let mut b = pack::<T, N, MM, R>(c)?;
        for col in 0..MM {
            let p = self.piv[col];
            if p != col {
                b.swap(p, col);
            }
            let bc = b[col];
            let lc = &self.l[col];
            for r in col + 1..MM {
                let f = lc[r];
                for k in 0..R {
                    b[r][k] -= f * bc[k];
                }
            }
        }
        self.back_substitute(&mut b);
        unpack::<T, N, MM, R>(&b)
    }

    fn back_substitute<const R: usize>(&self, b: &mut [[T; R]; MM]) {
        let u = &self.u;
        for col in (0..MM).rev() {
            let mut v = b[col];
            for (cc, &f) in u[col].iter().enumerate().skip(col + 1) {
                for (x, &bv) in v.iter_mut().zip(b[cc].iter()) {
                    *x -= f * bv;
                }
            }
            let inv = self.dinv[col];
            for x in v.iter_mut() {
                *x *= inv;
            }
            b[col] = v;
        }
    }
}

/// The packed upper triangles of `R` symmetric matrices, row `packed(i, j)` holding the
/// `(i, j)` entries. `None` if `N(N+1)/2 != MM`.
pub(crate) fn pack<T: Real, const N: usize, const MM: usize, const R: usize>(
    c: [&SMatrix<T, N, N>; R],
) -> Option<[[T; R]; MM]> {
    if N * (N + 1) / 2 != MM {
        return None;
    }
    let mut b = [[T::zero(); R]; MM];
    let mut row = 0usize;
    for i in 0..N {
        for j in i..N {
            for (br, cr) in b[row.min(MM - 1)].iter_mut().zip(c.iter()) {
                *br = cr[(i, j)];
            }
            row += 1;
        }
    }
    Some(b)
}

/// The symmetric matrices of packed solutions; `None` if one is not finite.
pub(crate) fn unpack<T: Real, const N: usize, const MM: usize, const R: usize>(
    b: &[[T; R]; MM],
) -> Option<[SMatrix<T, N, N>; R]> {
    let mut out = [SMatrix::<T, N, N>::zeros(); R];
    for (r, y) in out.iter_mut().enumerate() {
        let mut row = 0usize;
        for i in 0..N {
            for j in i..N {
                let v = b[row.min(MM - 1)][r];
                y[(i, j)] = v;
                y[(j, i)] = v;
                row += 1;
            }
        }
        if !y.iter().all(|v| v.finite()) {
            return None;
        }
    }
    Some(out)
}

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
    if cholesky_pd(p, delta) { Some(e_bound) } else { None }
}

/// `true` if the Cholesky factorisation of `P - delta I` (symmetric `P`) runs with positive
/// pivots.
pub(crate) fn cholesky_pd<T: Real, const N: usize>(p: &SMatrix<T, N, N>, delta: T) -> bool {
    let mut l = [[T::zero(); N]; N];
    for j in 0..N {
        let mut d = p[(j, j)] - delta;
        for v in l[j].iter().take(j) {
            d -= *v * *v;
        }
        if !(d > T::zero() && d.finite()) {
            return false;
        }
        let dj = d.sqrt();
        let inv = T::one() / dj;
        l[j][j] = dj;
        for i in j + 1..N {
            let mut v = p[(i, j)];
            for k in 0..j {
                v -= l[i][k] * l[j][k];
            }
            l[i][j] = v * inv;
        }
    }
    true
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

/// The partial-pivoting choice for column `col`: the row `>= col` with the largest `|a[(r, col)]|`
/// and that magnitude.
fn pivot<T: Real, const N: usize>(a: &SMatrix<T, N, N>, col: usize) -> (usize, T) {
    let mut p = col;
    let mut pv = a[(col, col)].abs();
    for r in col + 1..N {
        if a[(r, col)].abs() > pv {
            pv = a[(r, col)].abs();
            p = r;
        }
    }
    (p, pv)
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

/// Inverse by LU with partial pivoting. `None` if a pivot is zero or the result not finite.
/// The substitutions run on all `N` columns of the right-hand side `P` at once (row
/// operations of length `N`, multiplying by the pivots' reciprocals): `N` independent chains
/// that overlap, where one column after the other would wait on each division in turn.
pub(crate) fn inverse<T: Real, const N: usize>(m: &SMatrix<T, N, N>) -> Option<SMatrix<T, N, N>> {
    let mut a = *m;
    let mut perm = [0usize; N];
    for (i, p) in perm.iter_mut().enumerate() {
        *p = i;
    }
    let mut inv_diag = [T::zero(); N];
    for col in 0..N {
        let (p, pv) = pivot(&a, col);
        if !(pv > T::zero()) {
            return None;
        }
        if p != col {
            a.swap_rows(p, col);
            perm.swap(p, col);
        }
        let inv = T::one() / a[(col, col)];
        inv_diag[col] = inv;
        for r in col + 1..N {
            let f = a[(r, col)] * inv;
            a[(r, col)] = f;
            for cc in col + 1..N {
                let v = a[(col, cc)];
                a[(r, cc)] -= f * v;
            }
        }
    }
    // Rows of X with L U X = P: row i of P is e_{perm[i]}.
    let mut x = [[T::zero(); N]; N];
    for (row, &p) in x.iter_mut().zip(perm.iter()) {
        row[p] = T::one();
    }
    for i in 1..N {
        let (done, rest) = x.split_at_mut(i);
        for (j, xj) in done.iter().enumerate() {
            let l = a[(i, j)];
            for (v, &w) in rest[0].iter_mut().zip(xj.iter()) {
                *v -= l * w;
            }
        }
    }
    for i in (0..N).rev() {
        let (head, tail) = x.split_at_mut(i + 1);
        let xi = &mut head[i];
        for (j, xj) in tail.iter().enumerate() {
            let u = a[(i, i + 1 + j)];
            for (v, &w) in xi.iter_mut().zip(xj.iter()) {
                *v -= u * w;
            }
        }
        for v in xi.iter_mut() {
            *v *= inv_diag[i];
        }
    }
    let out = SMatrix::<T, N, N>::from_fn(|i, k| x[i][k]);
    if out.iter().all(|v| v.finite()) { Some(out) } else { None }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::riccati::schur::eigenvalues;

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
