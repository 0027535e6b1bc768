//! Validation of the Riccati data (step 1 of `solve_care`): supported dimension, valid
//! options, finite data, `Q` and `S` symmetric within `symmetry_tol` (then symmetrised); and
//! its memo for sequences of solves with the same weights (control ticks).

use super::error::RiccatiError;
use super::options::Options;
use crate::scalar::{Real, all_finite, sym};
use nalgebra::SMatrix;

/// The largest supported state dimension (the Hamiltonian is at most 16 x 16).
pub const MAX_N: usize = 8;

pub(crate) fn check_dim<const N: usize>() -> Result<(), RiccatiError> {
    if N == 0 || N > MAX_N { Err(RiccatiError::UnsupportedDimension) } else { Ok(()) }
}

pub(crate) fn max_abs<T: Real, const N: usize>(m: &SMatrix<T, N, N>) -> T {
    m.iter().fold(T::zero(), |acc, v| if v.abs() > acc { v.abs() } else { acc })
}

pub(crate) fn is_sym<T: Real, const N: usize>(m: &SMatrix<T, N, N>, tol: T) -> bool {
    let scale = max_abs(m);
    for i in 0..N {
        for j in i + 1..N {
            if !((m[(i, j)] - m[(j, i)]).abs() <= tol * scale) {
                return false;
            }
        }
    }
    true
}

/// Validated and symmetrised `(S, Q)`.
pub(crate) fn validate<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    opts: &Options<T>,
) -> Result<(SMatrix<T, N, N>, SMatrix<T, N, N>), RiccatiError> {
    validate_with(a, s, q, opts, &mut None).map(|(s, q, _)| (s, q))
}

/// The weights `(S, Q)` and symmetry tolerance that last passed [`validate`]: a sequence of
/// solves with the same weights (control ticks: only `A` moves) checks them once. Equal
/// inputs give equal checks, so [`validate_with`] returns what [`validate`] would.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ValidWeights<T, const N: usize> {
    s: SMatrix<T, N, N>,
    q: SMatrix<T, N, N>,
    symmetry_tol: T,
}

/// [`validate`], skipping the checks of `s` and `q` when they (and the symmetry tolerance)
/// equal the ones `memo` holds (the `bool` says so); `memo` is set to them when they pass.
#[allow(clippy::type_complexity)]
pub(crate) fn validate_with<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    opts: &Options<T>,
    memo: &mut Option<ValidWeights<T, N>>,
) -> Result<(SMatrix<T, N, N>, SMatrix<T, N, N>, bool), RiccatiError> {
    check_dim::<N>()?;
    if !opts.valid() {
        return Err(RiccatiError::InvalidOptions);
    }
    let same = memo.as_ref().is_some_and(|m| {
        // Every entry compared, without a branch each.
        let mut differ = m.symmetry_tol != opts.symmetry_tol;
        for (x, y) in m.s.iter().zip(s.iter()) {
            differ |= x != y;
        }
        for (x, y) in m.q.iter().zip(q.iter()) {
            differ |= x != y;
        }
        !differ
    });
    if !same {
        *memo = None;
    }
    if !(all_finite(a) && (same || (all_finite(s) && all_finite(q)))) {
        return Err(RiccatiError::NonFinite);
    }
    if !same {
        if !is_sym(q, opts.symmetry_tol) {
            return Err(RiccatiError::QNotSymmetric);
        }
        if !is_sym(s, opts.symmetry_tol) {
            return Err(RiccatiError::SNotSymmetric);
        }
        *memo = Some(ValidWeights { s: *s, q: *q, symmetry_tol: opts.symmetry_tol });
    }
    Ok((sym(s), sym(q), same))
}
