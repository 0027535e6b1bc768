//! The stable basis of a cold `f64` solve without the Schur form: inverse iteration on the
//! Hessenberg form at the characteristic polynomial's eigenvalues.
//!
//! A cold solve in double precision has the Hamiltonian's Hessenberg form `h = Z^T H Z` and
//! its stable eigenvalues from the characteristic polynomial (module `charpoly`). The Francis
//! sweeps that turn `h` into a Schur form, and the back-substitution on that form, only serve
//! to find the stable eigenvectors. With the eigenvalues known, inverse iteration on `h` finds
//! them directly, at `O(K^2)` per eigenvalue instead of `O(K^3)` per sweep.
//!
//! Algorithm, for each stable eigenvalue `s` from the polynomial (a complex pair by its member
//! with `Im s > 0`, in complex arithmetic; a real one in real arithmetic):
//! 0. the recurrence on the rows of `(h - s I) y = 0` (`by_recurrence`): `y[K-1] = 1`, and
//!    row `i` gives `y[i-1]` through the subdiagonal entry, whose reciprocals serve every
//!    shift: `K^2 / 2` multiply-adds and no division per eigenvalue. Rows `1..K` then hold to
//!    rounding, so the residual is row 0's alone and known exactly, and so is the Rayleigh
//!    quotient's correction of `s`. The recurrence is unstable where the subdiagonal is small
//!    against the rest of its row, which is exactly what that residual shows; if it exceeds
//!    `RECURRENCE_TOL`, steps 1-3 take over;
//! 1. `h - s I = P L U` by Gaussian elimination with partial pivoting (a Hessenberg matrix
//!    needs one row exchange and one multiplier per column), pivots below `eps ||H||_1`
//!    replaced by it, as LAPACK `xLAEIN` does;
//! 2. inverse iteration: `U y1 = e` (`e` all ones, `xLAEIN`'s start), and unless `y1` has
//!    grown enough for its residual to be small (`one_step_enough`), `P L U y2 = y1 /
//!    ||y1||`; each step damps the other eigenvectors' components by about `|s - l| /
//!    |s - l'|` (`l` the eigenvalue nearest `s`, `l'` the next);
//! 3. the Rayleigh quotient `l = y^H h y / y^H y` replaces `s` (so the eigenvalue has the
//!    vector's accuracy, not the polynomial root's), and the pair `(l, y)` is accepted only if
//!    its residual `||h y - l y|| <= RESIDUAL_TOL ||H||_1 ||y||` and `Re l < -axis`;
//! 4. `v = Z y`, stored as in `eigvec`: `Re v` and, for a pair, `Im v`, unit columns, with
//!    the block-diagonal `L` of `H [X1; X2] = [X1; X2] L`.
//!
//! The eigenvectors so found are those of `H` up to the residual of step 0 or 3 (a backward
//! error of that size), as the Schur form's are up to its rounding. What neither can see is a
//! subspace that eigenvectors do not span well (close or defective stable eigenvalues): there
//! the computed vectors lean together and `X1` is ill-conditioned, just as with the Schur
//! form's back-substitution. Either way, the caller takes this basis only on trial: `X = X2
//! X1^-1` must pass the refinement's accuracy test (its first Newton correction at most
//! `sqrt(eps) ||X||`, module `eigenbasis`) and every acceptance check of the solve, or the
//! solve starts over with the Schur form. So the result is never less checked than the Schur
//! form's; it is only cheaper when it passes. Measured (callgrind,
//! `scripts/profile_riccati.sh`): on the IMM design the basis costs 3.5k instructions
//! (including 1.4k for mapping it back by the reflectors) instead of 12.7k for three Francis
//! sweeps and the back-substitution, every eigenvalue by the recurrence, and its `X` agrees
//! with the Schur form's to 1.5e-14 before refinement; the cold solve went 36.1k -> 20.2k with
//! the other changes of that round (`riccati/n4_f64` 3.65-3.71 -> 1.91-1.97 us, same day). On
//! the `N = 8` problem of `riccati/n8_f64`: 206k -> 153k instructions per solve, 19.1 ->
//! 14.4 us.
//!
//! For `f64` only (the drive's `f32` solves link none of it; see [`applies`]).

use super::eigvec::StableBasis;
use crate::linalg::hessenberg::{Reflectors, Sq};
use crate::scalar::{Real, c};
use nalgebra::Complex;

/// Whether cold solves try this basis first: where they have the polynomial's eigenvalues and
/// refine in the eigenvector basis, in double precision only.
pub(crate) fn applies<T: Real>() -> bool {
    super::charpoly::applies::<T>() && super::eigenbasis::applies::<T>()
}

/// The largest accepted eigenpair residual `||h y - l y|| / (||H||_1 ||y||)`: `sqrt(eps)`.
/// An eigenvector with this residual gives an `X` whose first Newton correction is still
/// about within the `sqrt(eps) ||X||` the eigenbasis step accepts (for a well-separated
/// spectrum); a larger residual means that inverse iteration did not converge (a shift too far
/// from its eigenvalue, or close eigenvalues), and the Schur form is cheaper than more steps.
const RESIDUAL_TOL: f64 = 1.5e-8;

/// The largest accepted residual of the recurrence (step 0), relative as [`RESIDUAL_TOL`]:
/// about 4500 `eps`. Where the recurrence is stable its residual is at the rounding level of
/// the factorised inverse iteration, a few `K eps`; a residual far above that means that it
/// amplified its rounding (a subdiagonal entry small against its row), and its eigenvector is
/// then less accurate than inverse iteration's, which takes over. Measured once: on the
/// random problems of `random_problems_agree_with_the_schur_basis` (5604 eigenvalues) the
/// residuals are below 1e-13 (97 %) or above 1 (3 %); on the IMM design in SI units with
/// `Q = I` (fixture `imm_si_qI_rho2e6`, condition 1.1e22) two of them are 6e-11 and 1.2e-10,
/// and accepting the first (a bound of 1e-10) left a forward error of 7e-9 instead of 2e-16.
const RECURRENCE_TOL: f64 = 1e-12;

/// The stable basis from the Hessenberg form `h` (`K = 2N`), the reflectors `refl` of its
/// transformation (`schur::hessenberg_reflectors`), the stable eigenvalues `shifts` (complex
/// pairs as consecutive entries, `Im > 0` first, as `charpoly::stable_eigenvalues` returns
/// them) and `hnorm = ||H||_1`; `None` when any eigenpair fails the checks of the module
/// documentation (the caller then takes the Schur form).
pub(crate) fn stable_basis<T: Real, const N: usize, const K: usize>(
    h: &Sq<T, K>,
    refl: &Reflectors<T, K>,
    shifts: &[Complex<T>; N],
    hnorm: T,
    imag_tol: T,
) -> Option<StableBasis<T, N>> {
    if K != 2 * N {
        return None;
    }
    let zero = T::zero();
    let axis = imag_tol * hnorm;
    let tol = c::<T>(RESIDUAL_TOL) * hnorm;
    let tiny = {
        let v = T::EPSILON * hnorm;
        if v > T::MIN_POSITIVE { v } else { T::MIN_POSITIVE }
    };
    // The subdiagonal's reciprocals for `by_recurrence`, if it has no zero.
    let mut inv_sub = [zero; K];
    let mut unreduced = true;
    for i in 1..K {
        inv_sub[i] = T::one() / h[i][i - 1];
        unreduced &= inv_sub[i].finite();
    }
    let inv_sub = if unreduced { Some(&inv_sub) } else { None };
    // The eigenvectors in `h`'s coordinates, a real one as one column, a pair as two (real
    // and imaginary part), with their eigenvalues; mapped back by `Z` all at once.
    let mut cols = [[zero; K]; N];
    let mut eig = [Complex::new(zero, zero); N];
    let mut col = 0;
    while col < N {
        let s = shifts[col];
        let pair = s.im > zero;
        if pair && !(col + 1 < N && shifts[col + 1].im == -s.im && shifts[col + 1].re == s.re) {
            return None;
        }
        let l = if pair {
            let (y, l) = eigenpair::<[Complex<T>; K], T, K>(h, inv_sub, s, tiny, tol)?;
            (cols[col], cols[col + 1]) = y.parts();
            l
        } else {
            let (y, l) = eigenpair::<[T; K], T, K>(h, inv_sub, s.re, tiny, tol)?;
            cols[col] = y;
            l
        };
        if !(l.re < -axis) || (pair && !(l.im > zero)) {
            return None;
        }
        eig[col] = l;
        col += if pair { 2 } else { 1 };
    }
    refl.apply_columns(&mut cols);
    let mut out = StableBasis::zeros();
    let mut col = 0;
    while col < N {
        let pair = eig[col].im > zero;
        let vim = if pair { &cols[col + 1] } else { &[zero; K] };
        out.put(col, &cols[col], vim, eig[col], pair).ok()?;
        col += if pair { 2 } else { 1 };
    }
    Some(out)
}

/// `sum_{j >= from} a_j b_j`.
#[inline(always)]
fn dot<T: Real, const K: usize>(a: &[T; K], b: &[T; K], from: usize) -> T {
    a[from..].iter().zip(b[from..].iter()).fold(T::zero(), |acc, (&x, &y)| acc + x * y)
}

/// A length-`K` vector of inverse iteration's arithmetic: real (`[T; K]`) for a real shift,
/// complex (`[Complex<T>; K]`) for a complex one. The `_from` operations work on the entries `from..K`, the part of a
/// Hessenberg or triangular row that is not zero.
trait Vector<T: Real, const K: usize>: Copy {
    /// The scalar: `T` or `Complex<T>`.
    type S: Copy + core::ops::Sub<Output = Self::S> + core::ops::Mul<Output = Self::S>;
    fn of_real(v: &[T; K]) -> Self;
    fn get(&self, j: usize) -> Self::S;
    fn set(&mut self, j: usize, v: Self::S);
    /// Exchanges the entries `from..` of `a` and `b`.
    fn swap_from(a: &mut Self, b: &mut Self, from: usize);
    /// `self_j -= m other_j` for `j >= from`.
    fn sub_scaled_from(&mut self, m: Self::S, other: &Self, from: usize);
    /// `sum_{j >= from} self_j y_j`.
    fn dot_from(&self, y: &Self, from: usize) -> Self::S;
    /// `sum_{j >= from} h_j y_j` for a real row `h`.
    fn real_dot_from(h: &[T; K], y: &Self, from: usize) -> Self::S;
    /// `y^H w` and `y^H y`.
    fn inner(y: &Self, w: &Self) -> (Self::S, T);
    /// `||w - l y||^2`.
    fn residual(w: &Self, l: Self::S, y: &Self) -> T;
    /// `|re| + |im|` of an entry, the pivot size of LAPACK's complex routines.
    fn abs1(v: Self::S) -> T;
    fn recip(v: Self::S) -> Self::S;
    fn of(v: T) -> Self::S;
    /// Multiplies every entry by `k`.
    fn scale(&mut self, k: T);
    /// `max_j abs1(self_j)`.
    fn max_abs1(&self) -> T;
    fn finite(v: Self::S) -> bool;
    /// The real and imaginary parts.
    fn parts(&self) -> ([T; K], [T; K]);
    fn to_complex(v: Self::S) -> Complex<T>;
}

impl<T: Real, const K: usize> Vector<T, K> for [T; K] {
    type S = T;
    fn of_real(v: &[T; K]) -> Self {
        *v
    }
    #[inline(always)]
    fn get(&self, j: usize) -> T {
        self[j]
    }
    #[inline(always)]
    fn set(&mut self, j: usize, v: T) {
        self[j] = v;
    }
    #[inline(always)]
    fn swap_from(a: &mut Self, b: &mut Self, from: usize) {
        a[from..].swap_with_slice(&mut b[from..]);
    }
    #[inline(always)]
    fn sub_scaled_from(&mut self, m: T, other: &Self, from: usize) {
        for (a, &b) in self[from..].iter_mut().zip(other[from..].iter()) {
            *a -= m * b;
        }
    }
    #[inline(always)]
    fn dot_from(&self, y: &Self, from: usize) -> T {
        dot(self, y, from)
    }
    #[inline(always)]
    fn real_dot_from(h: &[T; K], y: &Self, from: usize) -> T {
        dot(h, y, from)
    }
    fn inner(y: &Self, w: &Self) -> (T, T) {
        (dot(y, w, 0), dot(y, y, 0))
    }
    fn residual(w: &Self, l: T, y: &Self) -> T {
        w.iter().zip(y.iter()).fold(T::zero(), |acc, (&a, &b)| {
            let r = a - l * b;
            acc + r * r
        })
    }
    #[inline(always)]
    fn abs1(v: T) -> T {
        v.abs()
    }
    #[inline(always)]
    fn recip(v: T) -> T {
        T::one() / v
    }
    #[inline(always)]
    fn of(v: T) -> T {
        v
    }
    fn scale(&mut self, k: T) {
        for v in self.iter_mut() {
            *v *= k;
        }
    }
    fn max_abs1(&self) -> T {
        self.iter().fold(T::zero(), |m, v| if v.abs() > m { v.abs() } else { m })
    }
    #[inline(always)]
    fn finite(v: T) -> bool {
        v.finite()
    }
    fn parts(&self) -> ([T; K], [T; K]) {
        (*self, [T::zero(); K])
    }
    fn to_complex(v: T) -> Complex<T> {
        Complex::new(v, T::zero())
    }
}

impl<T: Real, const K: usize> Vector<T, K> for [Complex<T>; K] {
    type S = Complex<T>;
    fn of_real(v: &[T; K]) -> Self {
        v.map(|x| Complex::new(x, T::zero()))
    }
    #[inline(always)]
    fn get(&self, j: usize) -> Complex<T> {
        self[j]
    }
    #[inline(always)]
    fn set(&mut self, j: usize, v: Complex<T>) {
        self[j] = v;
    }
    #[inline(always)]
    fn swap_from(a: &mut Self, b: &mut Self, from: usize) {
        a[from..].swap_with_slice(&mut b[from..]);
    }
    #[inline(always)]
    fn sub_scaled_from(&mut self, m: Complex<T>, o: &Self, from: usize) {
        for (a, &b) in self[from..].iter_mut().zip(o[from..].iter()) {
            *a -= m * b;
        }
    }
    #[inline(always)]
    fn dot_from(&self, y: &Self, from: usize) -> Complex<T> {
        let zero = Complex::new(T::zero(), T::zero());
        self[from..].iter().zip(y[from..].iter()).fold(zero, |acc, (&a, &b)| acc + a * b)
    }
    #[inline(always)]
    fn real_dot_from(h: &[T; K], y: &Self, from: usize) -> Complex<T> {
        let zero = Complex::new(T::zero(), T::zero());
        h[from..].iter().zip(y[from..].iter()).fold(zero, |acc, (&a, &b)| acc + b.scale(a))
    }
    fn inner(y: &Self, w: &Self) -> (Complex<T>, T) {
        let zero = Complex::new(T::zero(), T::zero());
        let num = y.iter().zip(w.iter()).fold(zero, |acc, (&a, &b)| acc + a.conj() * b);
        (num, y.iter().fold(T::zero(), |acc, v| acc + v.norm_sqr()))
    }
    fn residual(w: &Self, l: Complex<T>, y: &Self) -> T {
        w.iter().zip(y.iter()).fold(T::zero(), |acc, (&a, &b)| acc + (a - l * b).norm_sqr())
    }
    #[inline(always)]
    fn abs1(v: Complex<T>) -> T {
        v.re.abs() + v.im.abs()
    }
    #[inline(always)]
    fn recip(v: Complex<T>) -> Complex<T> {
        // Scaled by the larger part (Smith's idea), so that no square overflows.
        let m = if v.re.abs() > v.im.abs() { v.re.abs() } else { v.im.abs() };
        let (a, b) = (v.re / m, v.im / m);
        let d = m * (a * a + b * b);
        Complex::new(a / d, -b / d)
    }
    #[inline(always)]
    fn of(v: T) -> Complex<T> {
        Complex::new(v, T::zero())
    }
    fn scale(&mut self, k: T) {
        for v in self.iter_mut() {
            *v = v.scale(k);
        }
    }
    fn max_abs1(&self) -> T {
        self.iter().fold(T::zero(), |m, v| {
            let a = v.re.abs() + v.im.abs();
            if a > m { a } else { m }
        })
    }
    #[inline(always)]
    fn finite(v: Complex<T>) -> bool {
        v.re.finite() && v.im.finite()
    }
    fn parts(&self) -> ([T; K], [T; K]) {
        (self.map(|v| v.re), self.map(|v| v.im))
    }
    fn to_complex(v: Complex<T>) -> Complex<T> {
        v
    }
}

/// The growth `||y1||_inf / ||e||_inf` after the first inverse-iteration step above which the
/// second is skipped: `1 / (K eps)`-level growth means that `s` is within about `K eps ||H||`
/// of an eigenvalue relative to the others, so one step has already damped the other
/// components to that level (LAPACK `xLAEIN`'s test, with its `0.1 / sqrt(K)` made explicit as
/// `1 / RESIDUAL_TOL`: the residual of `y1` is at most `||H||_1 / growth`).
fn one_step_enough<T: Real>(growth: T, tiny: T) -> bool {
    growth * tiny >= c::<T>(1.0 / RESIDUAL_TOL) * T::EPSILON
}

/// The eigenvector of the upper Hessenberg `h` at `s` by the recurrence on its rows (step 0
/// of the module documentation): `y[K-1] = 1`, and row `i = K-1, ..., 1` of `(h - s I) y = 0`
/// gives `y[i-1]` through the subdiagonal entry (`inv_sub[i] = 1 / h[i][i-1]`, all nonzero).
/// Rows `1..K` then hold to rounding (`K eps ||h|| ||y||`), and the residual is row 0's, `r0`:
/// the Rayleigh quotient is `l = s + conj(y0) r0 / ||y||^2`, and the residual of `(l, y)` is
/// `|r0| (1 - |y0|^2 / ||y||^2)^(1/2)`, accepted if within `tol ||y||` (else `None`, and the
/// caller factorises). `K^2 / 2` multiply-adds and no division; unstable where the
/// subdiagonal is small against the rest (the error then grows along the recurrence), which
/// is exactly what the residual test sees.
fn by_recurrence<V: Vector<T, K>, T: Real, const K: usize>(
    h: &Sq<T, K>,
    inv_sub: &[T; K],
    s: V::S,
    tol: T,
) -> Option<(V, Complex<T>)> {
    let mut y = V::of_real(&[T::zero(); K]);
    y.set(K - 1, V::of(T::one()));
    for i in (1..K).rev() {
        let acc = V::real_dot_from(&h[i], &y, i) - s * y.get(i);
        y.set(i - 1, V::of(T::zero()) - acc * V::of(inv_sub[i]));
    }
    let m = y.max_abs1();
    if !(m.finite() && m > T::zero()) {
        return None;
    }
    y.scale(T::one() / m);
    let r0 = V::real_dot_from(&h[0], &y, 0) - s * y.get(0);
    let (y0, den) = (V::to_complex(y.get(0)), V::inner(&y, &y).1);
    let r0c = V::to_complex(r0);
    let l = V::to_complex(s) + y0.conj() * r0c * (T::one() / den);
    let res2 = r0c.norm_sqr() * (T::one() - y0.norm_sqr() / den);
    if !(l.re.finite() && l.im.finite() && res2 <= tol * tol * den) {
        return None;
    }
    Some((y, l))
}

/// Steps 1-3 of the module documentation for one shift `s`: the eigenvector `y` of the upper
/// Hessenberg `h` (in `h`'s coordinates, largest entry 1) and its Rayleigh quotient; `None` if
/// the residual exceeds `tol` (absolute, against `||y||`) or anything is not finite.
fn eigenpair<V: Vector<T, K>, T: Real, const K: usize>(
    h: &Sq<T, K>,
    inv_sub: Option<&[T; K]>,
    s: V::S,
    tiny: T,
    tol: T,
) -> Option<(V, Complex<T>)> {
    let rtol = tol * c::<T>(RECURRENCE_TOL / RESIDUAL_TOL);
    if let Some(pair) = inv_sub.and_then(|r| by_recurrence::<V, T, K>(h, r, s, rtol)) {
        return Some(pair);
    }
    // u = h - s I, by rows (zero left of the subdiagonal).
    let mut u: [V; K] = core::array::from_fn(|i| V::of_real(&h[i]));
    for (i, r) in u.iter_mut().enumerate() {
        r.set(i, r.get(i) - s);
    }
    // P L U: row k+1 exchanged with row k (their entries from column k) when its entry in
    // column k is larger.
    let mut swapped = [false; K];
    let mut mult = [V::of(T::zero()); K];
    let mut inv_diag = [V::of(T::zero()); K];
    for k in 0..K {
        if k + 1 < K && V::abs1(u[k + 1].get(k)) > V::abs1(u[k].get(k)) {
            let (top, bottom) = u.split_at_mut(k + 1);
            V::swap_from(&mut top[k], &mut bottom[0], k);
            swapped[k] = true;
        }
        let mut d = u[k].get(k);
        if !(V::abs1(d) >= tiny) {
            d = V::of(tiny);
        }
        inv_diag[k] = V::recip(d);
        if k + 1 < K {
            let m = u[k + 1].get(k) * inv_diag[k];
            mult[k] = m;
            let (top, bottom) = u.split_at_mut(k + 1);
            bottom[0].sub_scaled_from(m, &top[k], k + 1);
        }
    }
    // Step 2: U y1 = e, then, unless y1 has grown enough, P L U y2 = y1 / ||y1||_inf.
    let mut y = V::of_real(&[T::one(); K]);
    for step in 0..2 {
        if step == 1 {
            for k in 0..K - 1 {
                let (mut a, mut b) = (y.get(k), y.get(k + 1));
                if swapped[k] {
                    (a, b) = (b, a);
                }
                y.set(k, a);
                y.set(k + 1, b - mult[k] * a);
            }
        }
        for i in (0..K).rev() {
            let acc = y.get(i) - u[i].dot_from(&y, i + 1);
            y.set(i, acc * inv_diag[i]);
        }
        let m = y.max_abs1();
        if !(m.finite() && m > T::zero()) {
            return None;
        }
        y.scale(T::one() / m);
        if step == 0 && one_step_enough(m, tiny) {
            break;
        }
    }
    // Step 3: the Rayleigh quotient and the residual, with w = h y.
    let mut w = y;
    for (i, hr) in h.iter().enumerate() {
        w.set(i, V::real_dot_from(hr, &y, if i == 0 { 0 } else { i - 1 }));
    }
    let (num, den) = V::inner(&y, &w);
    let l = num * V::of(T::one() / den);
    if !(V::finite(l) && V::residual(&w, l, &y) <= tol * tol * den) {
        return None;
    }
    Some((y, V::to_complex(l)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::hessenberg::hessenberg;
    use crate::linalg::schur;
    use crate::plant::{ImmParams, ImmServo};
    use crate::riccati::charpoly;
    use crate::riccati::hamiltonian;
    use crate::riccati::quadratic::hinf_quadratic;
    use crate::scaling::StateScaling;
    use nalgebra::{SMatrix, SVector};
    extern crate std;

    /// The recurrence (step 0) on a Hessenberg matrix with a tiny subdiagonal entry: for the
    /// eigenvalues whose eigenvectors live above that entry, the recurrence from `y[K-1] = 1`
    /// divides the rounding of the rows below by it; its residual shows that (`None`), and the
    /// factorised inverse iteration still finds every eigenpair to rounding. On the IMM design
    /// the recurrence serves every eigenvalue.
    #[test]
    fn recurrence_is_checked_by_its_residual() {
        let tiny_sub = 1e-13;
        let h: Sq<f64, 4> = [
            [-1.0, 2.0, 0.3, -0.7],
            [1.0, -3.0, 0.5, 0.1],
            [0.0, tiny_sub, -5.0, 1.5],
            [0.0, 0.0, 2.0, -7.0],
        ];
        let m = SMatrix::<f64, 4, 4>::from_fn(|i, j| h[i][j]);
        let e = schur::eigenvalues(&m, 480).ok().unwrap();
        let inv_sub = [0.0, 1.0, 1.0 / tiny_sub, 0.5];
        let hnorm = 11.0;
        let tol = RESIDUAL_TOL * hnorm;
        let rtol = RECURRENCE_TOL * hnorm;
        let mut refused = 0;
        for k in 0..4 {
            assert_eq!(e.im[k], 0.0);
            let l = e.re[k];
            refused +=
                usize::from(by_recurrence::<[f64; 4], f64, 4>(&h, &inv_sub, l, rtol).is_none());
            let (y, lr) =
                eigenpair::<[f64; 4], f64, 4>(&h, Some(&inv_sub), l, f64::EPSILON * hnorm, tol)
                    .unwrap();
            let r: f64 = (0..4)
                .map(|i| {
                    let hy: f64 = (0..4).map(|j| h[i][j] * y[j]).sum();
                    (hy - lr.re * y[i]).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            let yn = y.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(r <= 1e-14 * hnorm * yn, "eigenvalue {l}: residual {r:e}");
        }
        assert!(refused >= 1, "the recurrence was accepted everywhere");

        let plant = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let lin = StateScaling::<f64, 4>::imm_default()
            .scale_linearization(&plant.jacobian(&SVector::from([51.87, 3.097e6, 0.05, 0.1])));
        let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
        let s = hinf_quadratic(&lin.b, 0.1, 15.0, &SMatrix::<f64, 4, 4>::identity()).unwrap();
        let bal = hamiltonian::balance(&lin.a, &s, &q);
        let mut h: Sq<f64, 8> = [[0.0; 8]; 8];
        let mut z: Sq<f64, 8> = [[0.0; 8]; 8];
        for (i, row) in z.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let hnorm = hamiltonian::build(&bal, &mut h);
        hessenberg(&mut h, &mut z, true);
        let shifts = charpoly::stable_eigenvalues::<f64, 4, 8>(&h, hnorm).unwrap();
        let inv_sub: [f64; 8] =
            core::array::from_fn(|i| if i == 0 { 0.0 } else { 1.0 / h[i][i - 1] });
        let rtol = RECURRENCE_TOL * hnorm;
        for sft in shifts.iter().filter(|l| l.im >= 0.0) {
            let ok = if sft.im > 0.0 {
                by_recurrence::<[Complex<f64>; 8], f64, 8>(&h, &inv_sub, *sft, rtol).is_some()
            } else {
                by_recurrence::<[f64; 8], f64, 8>(&h, &inv_sub, sft.re, rtol).is_some()
            };
            assert!(ok, "IMM eigenvalue {sft}: the recurrence was refused");
        }
    }
}
