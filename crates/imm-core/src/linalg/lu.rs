//! Dense fixed-size LU factorisation with partial pivoting, `P A = L U`, on exactly-sized
//! row arrays (compile-time loop bounds), and the solves built on it: [`inverse`] and
//! [`solve`] for `nalgebra` matrices, and the packed Lyapunov operator of
//! [`super::lyapunov`].
//!
//! Algorithm: Gaussian elimination by rows (Doolittle), the pivot the largest magnitude in its
//! column; the record of the elimination is kept ([`Lu`]: step `col` interchanges rows `col`
//! and `piv[col]`, then subtracts `l[col][r]` times row `col` from each row `r > col`), so
//! that further right-hand sides replay it ([`Lu::solve`]). Row updates run over whole rows
//! (constant length, vectorised); the divisions are reciprocals of the pivots, multiplied.
//! Accuracy: backward stable in practice, `(A + E) x = b` with `|E| <= gamma_M |L||U|`,
//! `gamma_M = M eps / (1 - M eps)` (Higham, thm. 9.4); partial pivoting bounds the growth of
//! `|U|` by `2^(M-1)`, and it is small in practice. Cost: `2/3 M^3` flops for the factors,
//! `2 M^2` per right-hand side.
//!
//! nalgebra's `LU` needs `typenum` bounds for generic const dimensions; this one needs none.
//! The one other elimination of the crate, the Sylvester block solve of [`super::sylvester`],
//! stays its own: complete pivoting on a size known only at run time (`p q <= 4`), see there.

use crate::scalar::Real;
use nalgebra::SMatrix;

/// The LU factorisation with partial pivoting of an `M x M` matrix as the elimination record:
/// step `col` interchanges rows `col` and `piv[col]`, then subtracts `l[col][r]` times row
/// `col` from each row `r > col` (positions at that step, so that [`Lu::solve`] replays the
/// steps in order; stored by step, so that the replay reads contiguous rows); `U` on and above
/// the diagonal of `u`, the reciprocals of its diagonal in `dinv`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lu<T, const M: usize> {
    u: [[T; M]; M],
    l: [[T; M]; M],
    dinv: [T; M],
    piv: [usize; M],
}

impl<T: Real, const M: usize> Lu<T, M> {
    /// An empty record (zero matrix), to be filled through [`Lu::matrix_mut`].
    pub(crate) fn new() -> Self {
        let zero = T::zero();
        Self { u: [[zero; M]; M], l: [[zero; M]; M], dinv: [zero; M], piv: [0; M] }
    }

    /// The matrix to be factorised (rows), overwritten by `U` by [`Lu::factor`].
    pub(crate) fn matrix_mut(&mut self) -> &mut [[T; M]; M] {
        &mut self.u
    }

    /// Factorises the matrix held (see [`Lu::matrix_mut`]) and eliminates the `R` right-hand
    /// sides `b` (rows) with it. `false` if the matrix is zero or not finite, or a pivot is
    /// not above `tiny_rel * max|entry|` (numerically singular at `tiny_rel = eps`; exactly
    /// singular at `tiny_rel = 0`).
    pub(crate) fn factor<const R: usize>(&mut self, b: &mut [[T; R]; M], tiny_rel: T) -> bool {
        let zero = T::zero();
        let a = &mut self.u;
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
        let tiny = amax * tiny_rel;
        let l = &mut self.l;
        for col in 0..M {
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

    /// Solves for `R` right-hand sides (rows `b`, in place) with the stored factorisation:
    /// the elimination replayed on them, then the back substitution.
    pub(crate) fn solve<const R: usize>(&self, b: &mut [[T; R]; M]) {
        for col in 0..M {
            let p = self.piv[col];
            if p != col {
                b.swap(p, col);
            }
            let bc = b[col];
            let lc = &self.l[col];
            for r in col + 1..M {
                let f = lc[r];
                for k in 0..R {
                    b[r][k] -= f * bc[k];
                }
            }
        }
        self.back_substitute(b);
    }

    /// `U x = b` for the eliminated right-hand sides `b` (rows, in place).
    pub(crate) fn back_substitute<const R: usize>(&self, b: &mut [[T; R]; M]) {
        let u = &self.u;
        for col in (0..M).rev() {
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

/// `A X = B` for `N x N` `a` and `N x K` `b` by [`Lu`]: `None` if `a` is exactly singular (a
/// zero pivot) or not finite, or `X` is not finite. The right-hand sides are eliminated with
/// the matrix, all `K` columns at once (row operations of length `K`).
pub(crate) fn solve<T: Real, const N: usize, const K: usize>(
    a: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, K>,
) -> Option<SMatrix<T, N, K>> {
    let mut lu = Lu::<T, N>::new();
    for (i, row) in lu.matrix_mut().iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[(i, j)];
        }
    }
    let mut x: [[T; K]; N] = core::array::from_fn(|i| core::array::from_fn(|k| b[(i, k)]));
    if !lu.factor(&mut x, T::zero()) {
        return None;
    }
    lu.back_substitute(&mut x);
    let out = SMatrix::<T, N, K>::from_fn(|i, k| x[i][k]);
    out.iter().all(|v| v.finite()).then_some(out)
}

/// The inverse by [`solve`] with `B = I`: the substitutions run on all `N` columns at once
/// (row operations of length `N`, multiplying by the pivots' reciprocals), `N` independent
/// chains that overlap, where one column after the other would wait on each division in
/// turn. `None` if a pivot is zero or the result not finite.
pub(crate) fn inverse<T: Real, const N: usize>(m: &SMatrix<T, N, N>) -> Option<SMatrix<T, N, N>> {
    solve(m, &SMatrix::<T, N, N>::identity())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix4, Vector3};

    #[test]
    fn solves_with_pivoting() {
        let a = Matrix3::new(0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0);
        let x = Vector3::new(1.0, -2.0, 0.5);
        let got = solve(&a, &(a * x)).unwrap();
        assert!((got - x).abs().max() < 1e-15);
        assert!(solve(&Matrix3::<f64>::zeros(), &x).is_none());
        let singular = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 1.0, 1.0);
        assert!(inverse(&singular).is_none());
        assert!(inverse(&Matrix3::new(f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)).is_none());
    }

    /// `A A^-1 = I` to rounding on a matrix that needs row interchanges.
    #[test]
    fn inverse_of_a_permuted_matrix() {
        let a = Matrix4::new(
            0.0, 1.0, 2.0, 0.5, 3.0, 0.0, 1.0, 1.0, 1.0, 4.0, 0.0, 2.0, 2.0, 1.0, 5.0, 0.0,
        );
        let inv = inverse(&a).unwrap();
        let e = a * inv - Matrix4::identity();
        assert!(e.abs().max() < 1e-14, "{e}");
    }
}
