//! The named failures of the Riccati solver.

/// Why a Riccati solve (or a constructor of its quadratic term, or `min_rho`) refused to
/// return a result. Every variant is a definite statement; none is ever returned together with
/// an `X`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RiccatiError {
    /// An input (matrix entry, scalar or option) is NaN or infinite, or an intermediate
    /// quantity overflowed.
    NonFinite,
    /// `N` is 0 or larger than [`MAX_N`](super::MAX_N).
    UnsupportedDimension,
    /// An option is out of range (a negative tolerance, a zero iteration budget).
    InvalidOptions,
    /// `Q` is not symmetric within `Options::symmetry_tol`.
    QNotSymmetric,
    /// `S` is not symmetric within `Options::symmetry_tol`.
    SNotSymmetric,
    /// The warm-start `X0` is not symmetric within `Options::symmetry_tol`.
    XNotSymmetric,
    /// The Hamiltonian has eigenvalues on, or within `Options::imag_axis_tol` of, the imaginary
    /// axis: no stabilising solution exists (or it is numerically indistinguishable from none).
    ImaginaryAxisEigenvalues,
    /// The Hamiltonian does not have exactly `N` eigenvalues with negative real part.
    StableCount {
        /// Number of eigenvalues found with negative real part.
        stable: u8,
        /// The number required (`N`).
        expected: u8,
    },
    /// The upper block `X1` of the stable invariant subspace basis is (numerically) singular:
    /// the stabilising solution does not exist or is unbounded.
    SingularX1,
    /// The QR iteration of the Schur decomposition did not converge within
    /// `Options::max_schur_iterations` sweeps.
    SchurNotConverged,
    /// The candidate `X` does not make `A - S X` Hurwitz.
    NotStabilizing,
    /// `X` is not positive definite although `Options::require_positive_definite` was set.
    NotPositiveDefinite,
    /// The relative residual of the candidate `X` exceeds `Options::residual_tol`.
    ResidualTooLarge,
    /// `R` (or the scalar `r`) is not symmetric positive definite.
    RNotPositiveDefinite,
    /// `rho` (or a tolerance of `min_rho`) is not finite and > 0.
    InvalidRho,
    /// `min_rho` found no `rho` in its search range that is feasible, or every tried `rho` was
    /// feasible (the disturbance term has no effect).
    RhoNotBracketed,
}

impl core::fmt::Display for RiccatiError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite => f.write_str("non-finite input or overflow in the Riccati solver"),
            Self::UnsupportedDimension => f.write_str("Riccati solver supports 1 <= N <= 8"),
            Self::InvalidOptions => f.write_str("invalid Riccati solver options"),
            Self::QNotSymmetric => f.write_str("Q is not symmetric"),
            Self::SNotSymmetric => f.write_str("S is not symmetric"),
            Self::XNotSymmetric => f.write_str("warm-start X0 is not symmetric"),
            Self::ImaginaryAxisEigenvalues => {
                f.write_str("Hamiltonian has eigenvalues on or near the imaginary axis")
            }
            Self::StableCount { stable, expected } => {
                write!(f, "Hamiltonian has {stable} stable eigenvalues, {expected} required")
            }
            Self::SingularX1 => f.write_str("X1 of the stable invariant subspace is singular"),
            Self::SchurNotConverged => f.write_str("Schur QR iteration did not converge"),
            Self::NotStabilizing => f.write_str("A - S X is not Hurwitz"),
            Self::NotPositiveDefinite => f.write_str("X is not positive definite"),
            Self::ResidualTooLarge => f.write_str("Riccati residual above tolerance"),
            Self::RNotPositiveDefinite => f.write_str("R is not symmetric positive definite"),
            Self::InvalidRho => f.write_str("rho or tolerance must be finite and > 0"),
            Self::RhoNotBracketed => f.write_str("could not bracket the minimal rho"),
        }
    }
}

impl core::error::Error for RiccatiError {}
