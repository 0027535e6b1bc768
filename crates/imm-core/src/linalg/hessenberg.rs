//! Householder reduction of a square matrix to upper Hessenberg form, `Z^T H Z = h`
//! (EISPACK `orthes`), on exactly-sized `[[T; K]; K]` arrays (compile-time loop bounds).
//!
//! Algorithm: `K - 2` Householder reflectors, each applied from the left and the right by
//! row-wise (contiguous, vectorisable) rank-one updates; the reflectors are kept
//! ([`Reflectors`]) so that `Z` is formed only when needed ([`Reflectors::accumulate`]) or a
//! few vectors are mapped by it ([`Reflectors::apply_columns`]). Accuracy: backward stable,
//! `Z^T (H + E) Z = h` with `||E|| ~ K eps ||H||` and `Z` orthogonal to `~ K eps`. Cost:
//! `10/3 K^3` flops for `h`, `4/3 K^3` more to form `Z`, `K^2` per mapped vector.

use crate::scalar::Real;

/// A square work array.
pub(crate) type Sq<T, const K: usize> = [[T; K]; K];

/// `|a|` with the sign of `b` (Fortran `SIGN`).
#[inline(always)]
pub(crate) fn sign<T: Real>(a: T, b: T) -> T {
    if b >= T::zero() { a.abs() } else { -a.abs() }
}

/// The Householder reflectors of a Hessenberg reduction, `H_k = I - v_k v_k^T / hh_k` (`v_k`
/// zero in its entries `0..=k`; `1 / hh_k = 0` for a skipped column), whose product is the
/// transformation `Z = H_0 H_1 ... H_{K-3}` of `Z^T H Z = h`.
pub(crate) struct Reflectors<T, const K: usize> {
    v: Sq<T, K>,
    inv_hh: [T; K],
}

impl<T: Real, const K: usize> Reflectors<T, K> {
    /// No reflectors yet (the identity).
    pub(crate) fn new() -> Self {
        Self { v: [[T::zero(); K]; K], inv_hh: [T::zero(); K] }
    }

    /// `z <- Z^T z` (so `z = Z^T` from the identity: `z` is stored transposed, `z[j][r] =
    /// Z[r][j]`, as [`hqr`] takes it): `z <- H_k z` for `k = 0, 1, ...`, contiguous rows
    /// (vectorised).
    pub(crate) fn accumulate(&self, z: &mut Sq<T, K>) {
        for (k, (v, &inv_hh)) in self.v.iter().zip(self.inv_hh.iter()).enumerate().take(K - 2) {
            if inv_hh == T::zero() {
                continue;
            }
            let mut f = [T::zero(); K];
            for (zr, &vj) in z[k + 1..].iter().zip(v[k + 1..].iter()) {
                for (fr, &zv) in f.iter_mut().zip(zr.iter()) {
                    *fr += vj * zv;
                }
            }
            for fr in f.iter_mut() {
                *fr *= inv_hh;
            }
            for (zr, &vj) in z[k + 1..].iter_mut().zip(v[k + 1..].iter()) {
                for (zv, &fr) in zr.iter_mut().zip(f.iter()) {
                    *zv -= fr * vj;
                }
            }
        }
    }

    /// `x <- Z x` for each column `x` of `cols`: `H_{K-3}` first, about `K^2` multiply-adds
    /// per column (a fraction of forming `Z`, for the `N` vectors a cold solve maps back).
    /// Each reflector is applied to all columns before the next, so that the columns' chains
    /// of dependent products overlap.
    pub(crate) fn apply_columns<const M: usize>(&self, cols: &mut [[T; K]; M]) {
        for k in (0..K.saturating_sub(2)).rev() {
            let (v, inv_hh) = (&self.v[k], self.inv_hh[k]);
            if inv_hh == T::zero() {
                continue;
            }
            let mut d = [T::zero(); M];
            for (dc, x) in d.iter_mut().zip(cols.iter()) {
                for (&vj, &xj) in v[k + 1..].iter().zip(x[k + 1..].iter()) {
                    *dc += vj * xj;
                }
                *dc *= inv_hh;
            }
            for (&dc, x) in d.iter().zip(cols.iter_mut()) {
                for (xj, &vj) in x[k + 1..].iter_mut().zip(v[k + 1..].iter()) {
                    *xj -= dc * vj;
                }
            }
        }
    }
}

/// Reduces `h` to upper Hessenberg form by Householder reflections, accumulating them into
/// `z` (which must hold the identity on entry) when `want_z` (see [`hessenberg_reflectors`]).
pub(crate) fn hessenberg<T: Real, const K: usize>(
    h: &mut Sq<T, K>,
    z: &mut Sq<T, K>,
    want_z: bool,
) {
    let mut r = Reflectors::new();
    hessenberg_reflectors(h, &mut r);
    if want_z {
        r.accumulate(z);
    }
}

/// Reduces `h` to upper Hessenberg form by Householder reflections, recorded in `refl` (which
/// must be [`Reflectors::new`] on entry).
///
/// The active size is the array size `K` (callers use exactly-sized arrays, so that every loop
/// bound is a compile-time constant). Both one-sided updates run along rows (contiguous):
/// `f^T = v^T H` accumulated over rows, then `H <- H - v f^T / hh`; and `g = H v`, `H <- H -
/// g v^T / hh`.
pub(crate) fn hessenberg_reflectors<T: Real, const K: usize>(
    h: &mut Sq<T, K>,
    refl: &mut Reflectors<T, K>,
) {
    if K < 3 {
        return;
    }
    let zero = T::zero();
    // Range of the column's 1-norm in which its squares neither overflow nor lose accuracy to
    // underflow: there the reflector (invariant under scaling the column) is formed unscaled,
    // which keeps a division off the reduction's critical path.
    let safe_lo = (T::MIN_POSITIVE / T::EPSILON).sqrt();
    let safe_hi = T::MAX.sqrt() / T::of_f64(K as f64);
    for k in 0..K - 2 {
        // The column's 1-norm and its unscaled sum of squares in one pass: in the safe range
        // (the common case) the reflector is formed from these, with no second, dependent
        // pass over the column on the critical path.
        let mut scale = zero;
        let mut v = [zero; K];
        let mut ss = zero;
        for (vi, row) in v[k + 1..].iter_mut().zip(h[k + 1..].iter()) {
            let x = row[k];
            scale += x.abs();
            *vi = x;
            ss += x * x;
        }
        if scale == zero {
            continue;
        }
        if scale > safe_lo && scale < safe_hi {
            scale = T::one();
        } else {
            let inv_scale = T::one() / scale;
            ss = zero;
            for vi in v[k + 1..].iter_mut() {
                *vi *= inv_scale;
                ss += *vi * *vi;
            }
        }
        let g = -sign(ss.sqrt(), v[k + 1]);
        let hh = ss - v[k + 1] * g;
        // The updates multiply by `1 / hh`, computed while `f` accumulates.
        let inv_hh = T::one() / hh;
        v[k + 1] -= g;
        // From the left: rows k+1.., columns j0..; column k is then set to (scale*g, 0, ...).
        // For K >= 8, j0 = 0: whole rows of compile-time length, which unroll and vectorise
        // (the columns < k of these rows are zero and stay so); smaller K (the 4 x 4 closed
        // loops, and targets without SIMD) keep the shorter loops from k+1.
        let j0 = if K >= 8 { 0 } else { k + 1 };
        let mut f = [zero; K];
        for (row, &vi) in h[k + 1..].iter().zip(v[k + 1..].iter()) {
            for (fj, &hv) in f[j0..].iter_mut().zip(row[j0..].iter()) {
                *fj += vi * hv;
            }
        }
        for fj in f[j0..].iter_mut() {
            *fj *= inv_hh;
        }
        for (row, &vi) in h[k + 1..].iter_mut().zip(v[k + 1..].iter()) {
            for (hv, &fj) in row[j0..].iter_mut().zip(f[j0..].iter()) {
                *hv -= fj * vi;
            }
            row[k] = zero;
        }
        h[k + 1][k] = scale * g;
        // From the right: all rows, columns j0.. (`v` is zero in the columns <= k).
        for row in h.iter_mut() {
            let mut f = zero;
            for (&hv, &vj) in row[j0..].iter().zip(v[j0..].iter()) {
                f += hv * vj;
            }
            f *= inv_hh;
            for (hv, &vj) in row[j0..].iter_mut().zip(v[j0..].iter()) {
                *hv -= f * vj;
            }
        }
        (refl.v[k], refl.inv_hh[k]) = (v, inv_hh);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{SMatrix, SVector};

    /// The recorded reflectors give the transformation of the reduction: `Z` formed by
    /// `accumulate` satisfies `Z^T H Z = h` (upper Hessenberg), and `apply_columns` maps vectors by
    /// the same `Z`.
    #[test]
    fn reflectors_apply_the_accumulated_transformation() {
        let mut seed = 17u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let h0: Sq<f64, 8> = core::array::from_fn(|_| core::array::from_fn(|_| rnd()));
        let mut h = h0;
        let mut refl = Reflectors::new();
        hessenberg_reflectors(&mut h, &mut refl);
        let mut zt: Sq<f64, 8> =
            core::array::from_fn(|i| core::array::from_fn(|j| f64::from(u8::from(i == j))));
        refl.accumulate(&mut zt);
        let z = SMatrix::<f64, 8, 8>::from_fn(|i, j| zt[j][i]);
        let a = SMatrix::<f64, 8, 8>::from_fn(|i, j| h0[i][j]);
        let t = z.transpose() * a * z;
        for i in 0..8 {
            for j in 0..8 {
                let want = if i > j + 1 { 0.0 } else { h[i][j] };
                assert!((t[(i, j)] - want).abs() <= 1e-14 * a.norm(), "({i}, {j})");
            }
        }
        let x: [[f64; 8]; 3] = core::array::from_fn(|_| core::array::from_fn(|_| rnd()));
        let mut y = x;
        refl.apply_columns(&mut y);
        for (yc, xc) in y.iter().zip(x.iter()) {
            let want = z * SVector::<f64, 8>::from(*xc);
            for i in 0..8 {
                assert!((yc[i] - want[i]).abs() <= 1e-15 * 8.0, "{i}: {} vs {}", yc[i], want[i]);
            }
        }
    }
}
