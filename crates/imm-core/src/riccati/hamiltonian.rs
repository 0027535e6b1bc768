//! The Hamiltonian `H = [[A, -S], [-Q, -A^T]]` and its symplectic diagonal balancing.
//!
//! Balancing is a similarity with `diag(D, D^-1)`, `D = diag(d_i)`, `d_i` powers of two (so it
//! is exact in floating point and keeps `H` Hamiltonian): `A' = D^-1 A D`, `S' = D^-1 S D^-1`,
//! `Q' = D Q D`. The stabilising solutions are related by `X = D^-1 X' D^-1`. Each `d_i` is
//! chosen as in LAPACK `xGEBAL`, equalising the 1-norms of the parts of `H` that grow with `d_i`
//! (column `i`, row `N+i`) and those that shrink (row `i`, column `N+i`).

use crate::linalg::hessenberg::Sq;
use crate::scalar::{Real, all_finite, c};
use nalgebra::{SMatrix, SVector};

/// The balanced data and the balancing diagonal.
pub(crate) struct Balanced<T, const N: usize> {
    pub a: SMatrix<T, N, N>,
    pub s: SMatrix<T, N, N>,
    pub q: SMatrix<T, N, N>,
    pub d: SVector<T, N>,
}

impl<T: Real, const N: usize> Balanced<T, N> {
    /// `(A, S, Q)` scaled with a given power-of-two diagonal `d` (an exact similarity,
    /// whatever data `d` was chosen for: a control tick reuses an earlier tick's). `None` if
    /// not finite.
    pub(crate) fn with_diagonal(
        d: SVector<T, N>,
        a: &SMatrix<T, N, N>,
        s: &SMatrix<T, N, N>,
        q: &SMatrix<T, N, N>,
    ) -> Option<Self> {
        // Powers of two: multiplying by the reciprocals is exact, as dividing is.
        let dinv = d.map(|v| T::one() / v);
        let bal = Balanced {
            a: SMatrix::from_fn(|i, j| a[(i, j)] * (d[j] * dinv[i])),
            s: SMatrix::from_fn(|i, j| s[(i, j)] * (dinv[i] * dinv[j])),
            q: SMatrix::from_fn(|i, j| q[(i, j)] * d[i] * d[j]),
            d,
        };
        let ok = all_finite(&bal.a) && all_finite(&bal.s) && all_finite(&bal.q);
        if ok { Some(bal) } else { None }
    }

    /// The balanced form `D X D` of an `X` of the unbalanced data (exact).
    pub(crate) fn balance_x(&self, x: &SMatrix<T, N, N>) -> SMatrix<T, N, N> {
        let d = &self.d;
        SMatrix::from_fn(|i, j| x[(i, j)] * d[i] * d[j])
    }

    /// The unbalanced `D^-1 Xb D^-1` of a balanced `xb` (exact).
    pub(crate) fn unbalance_x(&self, xb: &SMatrix<T, N, N>) -> SMatrix<T, N, N> {
        // Powers of two: multiplying by the reciprocals is exact, as dividing is.
        let dinv = self.d.map(|v| T::one() / v);
        SMatrix::from_fn(|i, j| xb[(i, j)] * (dinv[i] * dinv[j]))
    }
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
