//! The typed failures of the solver: an input that is refused, or a numerical verdict.

use core::fmt;

use imm_core::riccati::RiccatiError as CoreError;
use imm_core::sampled::DareError;

use crate::validate::MAX_ABS_ENTRY;

/// Which matrix argument an error refers to. Displayed as the argument's name (`a`, `b`, ...),
/// the name of the parameter in [`solve_care_dyn`](crate::solve_care_dyn),
/// [`solve_lqr`](crate::solve_lqr) and the Python functions alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Operand {
    /// The state matrix `A`.
    A,
    /// The quadratic-term matrix `S`.
    S,
    /// The state weight `Q`.
    Q,
    /// The input matrix `B`.
    B,
    /// The input weight `R`.
    R,
    /// The disturbance input matrix `N`.
    N,
}

impl Operand {
    /// The argument's name (`"a"`, `"s"`, `"q"`, `"b"`, `"r"`, `"n"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::A => "a",
            Self::S => "s",
            Self::Q => "q",
            Self::B => "b",
            Self::R => "r",
            Self::N => "n",
        }
    }

    /// The matrix's symbol (`"A"`, `"S"`, ...), as the equations write it.
    pub fn symbol(self) -> &'static str {
        match self {
            Self::A => "A",
            Self::S => "S",
            Self::Q => "Q",
            Self::B => "B",
            Self::R => "R",
            Self::N => "N",
        }
    }

    /// The symbol of the free column count in a shape message (`(n, m)` for `B`, `(n, l)`
    /// for `N`).
    fn cols_symbol(self) -> &'static str {
        match self {
            Self::N => "l",
            _ => "m",
        }
    }
}

impl fmt::Display for Operand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which scalar argument an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Parameter {
    /// The scalar input weight `r` of eq. (25) (must be finite and `> 0`).
    R,
    /// The attenuation level `rho` of eq. (25) (must be finite and `> 0`).
    Rho,
    /// The relative tolerance of [`min_rho`](crate::min_rho) (must satisfy `0 < rtol < 1`).
    Rtol,
}

impl Parameter {
    /// The argument's name (`"r"`, `"rho"`, `"rtol"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::R => "r",
            Self::Rho => "rho",
            Self::Rtol => "rtol",
        }
    }
}

/// Which quadratic term overflowed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Quadratic {
    /// The LQR term `B R^-1 B^T`.
    Lqr,
    /// The H-infinity term `(2/r) B B^T - rho^-2 N N^T` of eq. (25).
    Hinf,
}

/// Why the solver refused to return a solution. Every variant is a definite statement; none is
/// ever returned together with an `X`.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// The problem has dimension zero (`a` is `0 x 0`).
    Empty,
    /// A matrix that must be square is not.
    NotSquare {
        /// The offending matrix.
        which: Operand,
        /// Its number of rows.
        rows: usize,
        /// Its number of columns.
        cols: usize,
    },
    /// A matrix does not have the shape its companions imply.
    ShapeMismatch {
        /// The offending matrix.
        which: Operand,
        /// Expected `(rows, cols)`.
        expected: (usize, usize),
        /// Actual `(rows, cols)`.
        actual: (usize, usize),
    },
    /// An input matrix (`B`, `N`) has the wrong number of rows or no columns.
    ColumnsMismatch {
        /// The offending matrix.
        which: Operand,
        /// The rows it must have (the state dimension `n`).
        rows: usize,
        /// Actual `(rows, cols)`.
        actual: (usize, usize),
    },
    /// A matrix contains NaN or an infinity.
    NonFinite {
        /// The offending matrix.
        which: Operand,
    },
    /// A matrix entry exceeds [`MAX_ABS_ENTRY`] in magnitude.
    MagnitudeOutOfRange {
        /// The offending matrix.
        which: Operand,
        /// Its largest absolute entry.
        max_abs: f64,
    },
    /// `S`, `Q` or `R` is not symmetric within [`SYMMETRY_RTOL`](crate::SYMMETRY_RTOL).
    NotSymmetric {
        /// The offending matrix.
        which: Operand,
        /// `max |M - M^T| / max |M|`.
        rel_asymmetry: f64,
    },
    /// `R` is singular (neither a Cholesky nor a pivoted LU factorisation exists).
    SingularR,
    /// A scalar parameter is out of range.
    InvalidParameter {
        /// The offending parameter.
        which: Parameter,
    },
    /// Forming the quadratic term overflowed `f64`.
    QuadraticOverflow {
        /// Which term.
        which: Quadratic,
    },
    /// The eigenvalue iteration (Hamiltonian or closed loop) did not converge.
    NotConverged,
    /// The Hamiltonian has an eigenvalue on or near the imaginary axis: no stabilising solution
    /// (for H-infinity: `rho` at or below its critical value).
    ImaginaryAxisEigenvalue {
        /// `min |Re(lambda)| / ||H||_F` over the eigenvalues of the balanced Hamiltonian.
        rel_margin: f64,
    },
    /// The Hamiltonian does not have exactly `n` stable eigenvalues.
    WrongStableCount {
        /// Number of eigenvalues with negative real part.
        stable: usize,
        /// The state dimension `n`.
        expected: usize,
    },
    /// The first block `X1` of the stable subspace basis is (numerically) singular.
    X1Singular {
        /// Reciprocal 1-norm condition estimate of the orthonormal `X1`.
        rcond: f64,
    },
    /// The computed `X` contains NaN or infinities.
    NonFiniteResult,
    /// The closed loop `A - S X` is not stable.
    NotStabilising {
        /// Largest real part of the eigenvalues of `A - S X`.
        max_real: f64,
    },
    /// The relative residual of the faer path's candidate exceeds
    /// [`DynOptions::residual_tol`](crate::DynOptions::residual_tol).
    ResidualTooLarge {
        /// The relative residual reached.
        rel_residual: f64,
    },
    /// The compensated relative residual of the final `X` (after polishing) exceeds
    /// [`RESIDUAL_TOL`](crate::RESIDUAL_TOL).
    ResidualAfterRefinement {
        /// The compensated relative residual.
        rel_residual: f64,
    },
    /// `X` has a clearly negative eigenvalue (checked on the faer path when
    /// [`DynOptions::require_psd`](crate::DynOptions::require_psd) is set).
    NotPositiveSemidefinite {
        /// Smallest eigenvalue of `X`.
        min_eig: f64,
    },
    /// The stabilising `X` of eq. (25) is not positive semidefinite: `rho` is at or below
    /// `rho*`.
    RhoAtOrBelowCritical {
        /// Smallest eigenvalue of `X`.
        min_eig: f64,
    },
    /// Newton's corrections shrink only linearly, by half per step (a double root of the
    /// Hamiltonian on the imaginary axis): no stabilising solution at this precision.
    SingularNewtonLimit {
        /// The last three ratios of successive corrections.
        ratios: [f64; 3],
        /// Largest real part of the closed-loop eigenvalues of the candidate.
        max_real: f64,
    },
    /// [`min_rho`](crate::min_rho) found no feasible `rho`, or every tried `rho` was feasible.
    RhoNotBracketed,
    /// The fixed-size core solver refused the input (an input error: no other solver would do
    /// better).
    Core(CoreError),
    /// A doubling step of the DARE solver ([`solve_dare`](crate::solve_dare)) met a singular
    /// `I + G H`, or `R + B^T X B` is singular for the candidate `X`.
    DoublingSingular,
    /// The DARE doubling did not converge in
    /// [`MAX_DOUBLING_STEPS`](crate::dare::MAX_DOUBLING_STEPS) steps or overflowed (no
    /// stabilising solution: unit-circle closed-loop modes, or the pair is not stabilisable /
    /// detectable).
    DoublingNotConverged,
    /// The closed loop `A - B K` of a DARE candidate is not Schur stable.
    NotSchurStable {
        /// Its spectral radius (largest eigenvalue modulus).
        spectral_radius: f64,
    },
    /// imm-core's fixed-size DARE solver refused.
    DareCore(DareError),
    /// Both DARE paths failed: the fixed-size path's failure (its refusal, or the verdict on
    /// its candidate) and the faer path's.
    DareBothFailed {
        /// The fixed-size path's failure.
        core: Box<Error>,
        /// The faer path's failure.
        faer: Box<Error>,
    },
    /// Both solvers failed: the core's numerical failure and the faer path's verdict.
    BothFailed {
        /// The fixed-size solver's failure.
        core: CoreError,
        /// The faer path's failure.
        faer: Box<Error>,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => f.write_str("a must not be empty"),
            Self::NotSquare { which, rows, cols } => {
                write!(f, "{which} must be square, got shape ({rows}, {cols})")
            }
            Self::ShapeMismatch { which, expected, actual } => write!(
                f,
                "{which} must have shape ({}, {}), got ({}, {})",
                expected.0, expected.1, actual.0, actual.1
            ),
            Self::ColumnsMismatch { which, rows, actual } => {
                let c = which.cols_symbol();
                write!(
                    f,
                    "{which} must have shape ({rows}, {c}) with {c} >= 1, got ({}, {})",
                    actual.0, actual.1
                )
            }
            Self::NonFinite { which } => write!(f, "{which} contains NaN or infinity"),
            Self::MagnitudeOutOfRange { which, max_abs } => write!(
                f,
                "matrix {} has an entry of magnitude {max_abs:e} (limit {MAX_ABS_ENTRY:e})",
                which.symbol()
            ),
            // The asymmetry is in the variant; the message names the argument only.
            Self::NotSymmetric { which, .. } => write!(f, "{which} is not symmetric"),
            Self::SingularR => f.write_str("r is singular (not invertible)"),
            Self::InvalidParameter { which: Parameter::Rtol } => {
                f.write_str("rtol must satisfy 0 < rtol < 1")
            }
            Self::InvalidParameter { which } => {
                write!(f, "{} must be finite and > 0", which.name())
            }
            Self::QuadraticOverflow { which: Quadratic::Lqr } => {
                f.write_str("B R^-1 B^T overflowed")
            }
            Self::QuadraticOverflow { which: Quadratic::Hinf } => {
                f.write_str("the quadratic term S overflowed")
            }
            Self::NotConverged => f.write_str("eigenvalue iteration did not converge"),
            Self::ImaginaryAxisEigenvalue { rel_margin } => write!(
                f,
                "Hamiltonian eigenvalue on or near the imaginary axis (relative margin \
                 {rel_margin:e}): no stabilising solution"
            ),
            Self::WrongStableCount { stable, expected } => {
                write!(f, "Hamiltonian has {stable} stable eigenvalues, expected {expected}")
            }
            Self::X1Singular { rcond } => {
                write!(f, "stable subspace block X1 is singular (rcond {rcond:e})")
            }
            Self::NonFiniteResult => f.write_str("the computed solution is not finite"),
            Self::NotStabilising { max_real } => {
                write!(f, "solution is not stabilising: max Re eig(A - S X) = {max_real:e}")
            }
            Self::ResidualTooLarge { rel_residual } => {
                write!(f, "relative residual {rel_residual:e} too large")
            }
            Self::ResidualAfterRefinement { rel_residual } => {
                write!(f, "relative residual {rel_residual:e} too large (after refinement)")
            }
            Self::NotPositiveSemidefinite { min_eig } => {
                write!(f, "solution is not positive semidefinite (min eigenvalue {min_eig:e})")
            }
            Self::RhoAtOrBelowCritical { min_eig } => write!(
                f,
                "the stabilising X is not positive semidefinite (min eigenvalue {min_eig:e}): rho \
                 is at or below rho*"
            ),
            Self::SingularNewtonLimit { ratios, max_real } => write!(
                f,
                "no stabilising solution at this precision: Newton's corrections shrink only by \
                 half per step (ratios {:.2}, {:.2}, {:.2}), the closed loop's eigenvalues \
                 approach the imaginary axis (max Re {max_real:e})",
                ratios[0], ratios[1], ratios[2]
            ),
            Self::RhoNotBracketed => f.write_str("could not bracket the minimal rho"),
            Self::DoublingSingular => {
                f.write_str("DARE: singular matrix (I + G H in a doubling step, or R + B^T X B)")
            }
            Self::DoublingNotConverged => f.write_str(
                "DARE: doubling did not converge (unit-circle closed-loop modes, or not \
                 stabilisable/detectable): no stabilising solution",
            ),
            Self::NotSchurStable { spectral_radius } => write!(
                f,
                "solution is not stabilising: spectral radius of A - B K = {spectral_radius:e}"
            ),
            Self::DareCore(e) => write!(f, "{e}"),
            Self::DareBothFailed { core, faer } => {
                write!(f, "{core} (fixed-size solver); {faer} (faer solver)")
            }
            Self::Core(e) => write!(f, "{e}"),
            Self::BothFailed { core, faer } => {
                write!(f, "{core} (fixed-size solver); {faer} (faer solver)")
            }
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Core(e) => Some(e),
            // The faer path's verdict is the one that decided; the core's is in the message.
            Self::BothFailed { faer, .. } | Self::DareBothFailed { faer, .. } => {
                Some(faer.as_ref())
            }
            Self::DareCore(e) => Some(e),
            _ => None,
        }
    }
}

impl From<CoreError> for Error {
    fn from(e: CoreError) -> Self {
        Self::Core(e)
    }
}

impl Error {
    /// The operand an input error names, if any.
    pub fn operand(&self) -> Option<Operand> {
        match self {
            Self::NotSquare { which, .. }
            | Self::ShapeMismatch { which, .. }
            | Self::ColumnsMismatch { which, .. }
            | Self::NonFinite { which }
            | Self::MagnitudeOutOfRange { which, .. }
            | Self::NotSymmetric { which, .. } => Some(*which),
            Self::Empty => Some(Operand::A),
            Self::SingularR => Some(Operand::R),
            _ => None,
        }
    }

    /// `true` for errors about the shape or the symmetry of the data (they hold for every
    /// `rho`, so [`min_rho`](crate::min_rho) reports them instead of counting them as
    /// infeasibility).
    pub fn is_about_the_data(&self) -> bool {
        matches!(
            self,
            Self::Empty
                | Self::NotSquare { .. }
                | Self::ShapeMismatch { .. }
                | Self::ColumnsMismatch { .. }
                | Self::NotSymmetric { .. }
                | Self::Core(
                    CoreError::QNotSymmetric | CoreError::SNotSymmetric | CoreError::XNotSymmetric
                )
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn display_is_informative() {
        let e = Error::WrongStableCount { stable: 3, expected: 4 };
        assert!(e.to_string().contains("3 stable"));
        let e = Error::NonFinite { which: Operand::Q };
        assert_eq!(e.to_string(), "q contains NaN or infinity");
        let e = Error::ColumnsMismatch { which: Operand::N, rows: 4, actual: (3, 4) };
        assert_eq!(e.to_string(), "n must have shape (4, l) with l >= 1, got (3, 4)");
    }

    #[test]
    fn wrapped_errors_are_sources() {
        let e = Error::from(CoreError::QNotSymmetric);
        assert_eq!(e.source().map(|s| s.to_string()), Some(CoreError::QNotSymmetric.to_string()));
        let e = Error::BothFailed {
            core: CoreError::SingularX1,
            faer: Box::new(Error::X1Singular { rcond: 1e-20 }),
        };
        assert!(e.to_string().contains("(fixed-size solver)"));
        assert!(e.source().is_some_and(|s| s.to_string().contains("X1 is singular")));
        assert!(Error::RhoNotBracketed.source().is_none());
    }
}
