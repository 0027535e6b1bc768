//! Dense solves `A X = B` for fixed sizes (Gaussian elimination with partial pivoting).
//!
//! nalgebra's `LU` needs `typenum` bounds for generic const dimensions; this small solver
//! needs none. Backward stable in practice (growth factor bounded by `2^(N-1)`, tiny for the
//! `N <= 8` used here).

use crate::scalar::Real;
use nalgebra::SMatrix;

/// Solves `A X = B`; `None` if a pivot is exactly zero or the result is not finite.
pub(crate) fn solve<T: Real, const N: usize, const K: usize>(
    a: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, K>,
) -> Option<SMatrix<T, N, K>> {
    let mut a = *a;
    let mut x = *b;
    for col in 0..N {
        let mut piv = col;
        let mut best = a[(col, col)].abs();
        for r in col + 1..N {
            let v = a[(r, col)].abs();
            if v > best {
                best = v;
                piv = r;
            }
        }
        if !(best > T::zero()) {
            return None;
        }
        if piv != col {
            a.swap_rows(col, piv);
            x.swap_rows(col, piv);
        }
        let d = a[(col, col)];
        for r in col + 1..N {
            let f = a[(r, col)] / d;
            if f != T::zero() {
                for j in col..N {
                    let v = a[(col, j)];
                    a[(r, j)] -= f * v;
                }
                for j in 0..K {
                    let v = x[(col, j)];
                    x[(r, j)] -= f * v;
                }
            }
        }
    }
    for col in (0..N).rev() {
        let d = a[(col, col)];
        for j in 0..K {
            let mut s = x[(col, j)];
            for k in col + 1..N {
                s -= a[(col, k)] * x[(k, j)];
            }
            x[(col, j)] = s / d;
        }
    }
    x.iter().all(|v| v.finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn solves_with_pivoting() {
        let a = Matrix3::new(0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0);
        let x = Vector3::new(1.0, -2.0, 0.5);
        let got = solve(&a, &(a * x)).unwrap();
        assert!((got - x).abs().max() < 1e-15);
        assert!(solve(&Matrix3::<f64>::zeros(), &x).is_none());
    }
}
