//! The Hamiltonian `H = [[A, -S], [-Q, -A^T]]` and its symplectic diagonal balancing.
//!
//! Balancing is a similarity with `diag(D, D^-1)`, `D = diag(d_i)`, `d_i` powers of two (so it
//! is exact in floating point and keeps `H` Hamiltonian): `A' = D^-1 A D`, `S' = D^-1 S D^-1`,
//! `Q' = D Q D`. The stabilising solutions are related by `X = D^-1 X' D^-1`. Each `d_i` is
//! chosen as in LAPACK `xGEBAL`, equalising the 1-norms of the parts of `H` that grow with `d_i`
//! (column `i`, row `N+i`) and those that shrink (row `i`, column `N+i`).

use super::schur::Sq;
use crate::scalar::{Real, c};
use nalgebra::{SMatrix, SVector};

/// The balanced data and the balancing diagonal.
pub(crate) struct Balanced<T, const N: usize> {
    pub a: SMatrix<T, N, N>,
    pub s: SMatrix<T, N, N>,
    pub q: SMatrix<T, N, N>,
    pub d: SVector<T, N>,
}

/// Symplectic power-of-two balancing of `(A, S, Q)`.
pub(crate) fn balance<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
) -> Balanced<T, N> {
    let mut b = Balanced { a: *a, s: *s, q: *q, d: SVector::repeat(T::one()) };
    let two: T = c(2.0);
    let four: T = c(4.0);
    let fmax: T = c(1.152_921_504_606_847e18); // 2^60
    let fmin = T::one() / fmax;
    for _sweep in 0..10 {
        let mut changed = false;
        for i in 0..N {
            let mut cg = T::zero();
            let mut rs = T::zero();
            for j in 0..N {
                if j != i {
                    cg += b.a[(j, i)].abs();
                    rs += b.a[(i, j)].abs();
                }
                cg += b.q[(i, j)].abs();
                rs += b.s[(i, j)].abs();
            }
            if cg == T::zero() || rs == T::zero() || !(cg + rs).finite() {
                continue;
            }
            let mut f = T::one();
            while four * cg * f * f < rs && f < fmax {
                f *= two;
            }
            while cg * f * f > four * rs && f > fmin {
                f /= two;
            }
            if f == T::one() || cg * f + rs / f >= c::<T>(0.95) * (cg + rs) {
                continue;
            }
            changed = true;
            let fi = T::one() / f;
            b.d[i] *= f;
            for j in 0..N {
                b.a[(i, j)] *= fi;
                b.a[(j, i)] *= f;
                b.s[(i, j)] *= fi;
                b.s[(j, i)] *= fi;
                b.q[(i, j)] *= f;
                b.q[(j, i)] *= f;
            }
        }
        if !changed {
            break;
        }
    }
    b
}

/// Writes `[[A, -S], [-Q, -A^T]]` into the top-left `2N x 2N` corner of `h` and returns its
/// 1-norm.
pub(crate) fn build<T: Real, const N: usize, const K: usize>(
    b: &Balanced<T, N>,
    h: &mut Sq<T, K>,
) -> T {
    for i in 0..N {
        for j in 0..N {
            h[i][j] = b.a[(i, j)];
            h[i][j + N] = -b.s[(i, j)];
            h[i + N][j] = -b.q[(i, j)];
            h[i + N][j + N] = -b.a[(j, i)];
        }
    }
    let mut norm = T::zero();
    for j in 0..2 * N {
        let mut col = T::zero();
        for row in h.iter().take(2 * N) {
            col += row[j].abs();
        }
        if col > norm {
            norm = col;
        }
    }
    norm
}
