//! The bisection for `rho*`, the smallest `rho` for which eq. (25) has a stabilising solution.

use super::error::RiccatiError;
use super::options::{Options, RhoBracket};
use super::quadratic::hinf_quadratic;
use super::solve::solve_care;
use super::validate::validate;
use crate::scalar::{Real, c};
use nalgebra::SMatrix;

/// Bisection for the minimal attenuation level `rho*` of eq. (25): the smallest `rho` for which
/// [`solve_care`] with `S = hinf_quadratic(b, r, rho, n)` returns a stabilising `X >= 0`
/// (smallest eigenvalue `>= -1000 eps max|X|`).
///
/// Starting from `rho = 1`, the bracket is found by doubling or halving (at most 120 times),
/// then bisected until `hi - lo <= rtol * hi`. `opts` is passed to every solve (with
/// `require_positive_definite` it searches for `X > 0`).
///
/// # Errors
/// Validation errors of the data (as [`solve_care`] and [`hinf_quadratic`]);
/// [`RiccatiError::InvalidRho`] unless `0 < rtol < 1`; [`RiccatiError::RhoNotBracketed`] if no
/// tried `rho` is feasible or every tried `rho` is.
#[allow(clippy::too_many_arguments)]
pub fn min_rho<T: Real, const N: usize, const M: usize, const L: usize>(
    a: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, M>,
    q: &SMatrix<T, N, N>,
    r: T,
    n: &SMatrix<T, N, L>,
    rtol: T,
    opts: &Options<T>,
) -> Result<RhoBracket<T>, RiccatiError> {
    if !(rtol.finite() && rtol > T::zero() && rtol < T::one()) {
        return Err(RiccatiError::InvalidRho);
    }
    // Validate everything once, so that a data error is reported instead of "infeasible".
    let s1 = hinf_quadratic(b, r, T::one(), n)?;
    validate(a, &s1, q, opts)?;
    let psd = T::EPSILON * c(1000.0);
    let feasible = |rho: T| -> bool {
        let Ok(s) = hinf_quadratic(b, r, rho, n) else {
            return false;
        };
        match solve_care(a, &s, q, opts) {
            Ok(sol) => {
                let xm = sol.x.iter().fold(T::zero(), |m, v| if v.abs() > m { v.abs() } else { m });
                sol.diagnostics.min_eig_x >= -psd * xm
            }
            Err(_) => false,
        }
    };
    let two: T = c(2.0);
    let (mut lo, mut hi);
    if feasible(T::one()) {
        hi = T::one();
        lo = hi / two;
        let mut k = 0;
        while feasible(lo) {
            hi = lo;
            lo /= two;
            k += 1;
            if k > 120 || !(lo > T::zero()) {
                return Err(RiccatiError::RhoNotBracketed);
            }
        }
    } else {
        lo = T::one();
        hi = two;
        let mut k = 0;
        while !feasible(hi) {
            lo = hi;
            hi *= two;
            k += 1;
            if k > 120 || !hi.finite() {
                return Err(RiccatiError::RhoNotBracketed);
            }
        }
    }
    let mut k = 0;
    while hi - lo > rtol * hi && k < 200 {
        let mid = (lo + hi) / two;
        if !(mid > lo && mid < hi) {
            break;
        }
        if feasible(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
        k += 1;
    }
    Ok(RhoBracket { lo, hi })
}
