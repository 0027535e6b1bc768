//! The quadratic terms `S` of the Riccati equation: LQR (`S = B R^-1 B^T`) and the paper's
//! H-infinity form of eq. (25) (`S = (2/r) B B^T - rho^-2 N N^T`).

use super::error::RiccatiError;
use crate::scalar::{Real, all_finite, c};
use nalgebra::SMatrix;

/// `S = B R^-1 B^T` of the LQR Riccati equation, via the Cholesky factor of `R`
/// (`S = W^T W` with `W = L^-1 B^T`, so `S` is symmetric and `>= 0` by construction).
///
/// # Errors
/// [`RiccatiError::NonFinite`] for non-finite input; [`RiccatiError::RNotPositiveDefinite`] if
/// `R` is not symmetric (within `100 eps`) positive definite.
pub fn lqr_quadratic<T: Real, const N: usize, const M: usize>(
    b: &SMatrix<T, N, M>,
    r: &SMatrix<T, M, M>,
) -> Result<SMatrix<T, N, N>, RiccatiError> {
    if !(all_finite(b) && all_finite(r)) {
        return Err(RiccatiError::NonFinite);
    }
    let scale = r.iter().fold(T::zero(), |m, v| if v.abs() > m { v.abs() } else { m });
    for i in 0..M {
        for j in i + 1..M {
            if !((r[(i, j)] - r[(j, i)]).abs() <= T::EPSILON * c(100.0) * scale) {
                return Err(RiccatiError::RNotPositiveDefinite);
            }
        }
    }
    let chol = nalgebra::Cholesky::new(*r).ok_or(RiccatiError::RNotPositiveDefinite)?;
    let l = chol.l();
    let w = l.solve_lower_triangular(&b.transpose()).ok_or(RiccatiError::RNotPositiveDefinite)?;
    let s = w.tr_mul(&w);
    if all_finite(&s) { Ok(s) } else { Err(RiccatiError::NonFinite) }
}

/// `S = (2/r) B B^T - rho^-2 N N^T`, the quadratic term of the paper's eq. (25).
///
/// # Errors
/// [`RiccatiError::NonFinite`] for non-finite matrices or overflow;
/// [`RiccatiError::RNotPositiveDefinite`] unless `r` is finite and > 0;
/// [`RiccatiError::InvalidRho`] unless `rho` is finite and > 0.
pub fn hinf_quadratic<T: Real, const N: usize, const M: usize, const L: usize>(
    b: &SMatrix<T, N, M>,
    r: T,
    rho: T,
    n: &SMatrix<T, N, L>,
) -> Result<SMatrix<T, N, N>, RiccatiError> {
    if !(all_finite(b) && all_finite(n)) {
        return Err(RiccatiError::NonFinite);
    }
    if !(r.finite() && r > T::zero()) {
        return Err(RiccatiError::RNotPositiveDefinite);
    }
    if !(rho.finite() && rho > T::zero()) {
        return Err(RiccatiError::InvalidRho);
    }
    let two: T = c(2.0);
    let inv_rho = T::one() / rho;
    let nr = n * inv_rho;
    let s = b * b.transpose() * (two / r) - nr * nr.transpose();
    if all_finite(&s) { Ok(s) } else { Err(RiccatiError::NonFinite) }
}
