//! Dynamic-size continuous-time algebraic Riccati solver (faer, `f64`).
//!
//! Solves, for any state dimension `n`,
//!
//! ```text
//! A^T X + X A - X S X + Q = 0,      S = S^T (possibly indefinite),  Q = Q^T (>= 0 expected)
//! ```
//!
//! for the unique *stabilising* solution `X = X^T` (all eigenvalues of `A - S X` in the open left
//! half plane). With `S = B R^-1 B^T` ([`lqr_quadratic_dyn`]) this is the LQR equation; with the
//! paper's eq. (25), `S = (2/r) B B^T - rho^-2 N N^T` ([`hinf_quadratic_dyn`]), it is the
//! state-feedback H-infinity equation whose quadratic term is indefinite.
//!
//! # Algorithm (Hamiltonian sign function or eigenvectors, with refinement)
//! 1. Validate: shapes, finiteness, magnitude, symmetry of `S` and `Q` (then symmetrise them).
//! 2. Form `H = [[A, -S], [-Q, -A^T]]` and balance it with a *symplectic* diagonal similarity
//!    `diag(D, D^-1)`, `D` a diagonal of powers of two (exact in floating point): a
//!    Parlett-Reinsch balancing of `|H|` without its diagonal, projected onto the symplectic
//!    structure as in Benner's method (and scipy's `solve_continuous_are`).
//! 3. Stable invariant subspace, first by the matrix sign function (default,
//!    [`DynOptions::sign_function`]): scaled Newton iteration `Z <- (c Z + Z^-1 / c) / 2` from
//!    the balanced `H`, `c = |det Z|^(-1/2n)` until the relative change is below `1e-2`, then
//!    unscaled, the inverse by Gauss-Jordan elimination with partial pivoting (AVX2/FMA when the
//!    CPU has them), stopped when `||Z_{k+1} - Z_k||_1 <= 1.5e-8 ||Z_{k+1}||_1` (at most 30
//!    iterations; 7.3 on average on the `n = 16` problems of `benches/python/bench_care.py`).
//!    As `(sign(H) + I) [I; X'] = 0`, `X'` solves `[Z12; Z22 + I] X' = -[Z11 + I; Z21]` in the
//!    least-squares sense (Householder QR); undo
//!    the balancing, symmetrise, and continue with steps 5-6. `rcond_x1` is then that of the
//!    orthonormal basis `[I; X'] R^-1` (`R^T R = I + X'^2`, Cholesky), and the imaginary-axis
//!    margin is read off the closed loop (the Hamiltonian's eigenvalues are those of `A - S X`
//!    and their negatives). If any of this or of steps 5-6 fails (no convergence, a singular
//!    pivot, rank deficiency, `rcond < min_rcond`, margin below
//!    [`DynOptions::imag_axis_rtol`], or any verification), steps 3'-4 below run instead, and
//!    they alone decide the error returned.
//!
//!    3'. Eigen-decompose the balanced `H` with faer (Hessenberg + multishift QR + eigenvectors;
//!    faer 0.24 exposes no public real Schur form). Refuse eigenvalues within
//!    [`DynOptions::imag_axis_rtol`] `* ||H||_F` of the imaginary axis and a stable count `!= n`.
//! 4. (Eigenvector method.) Build a real basis of the stable invariant subspace (real
//!    eigenvectors, and `Re v`, `Im v` for each complex pair), orthonormalise it with a QR
//!    factorisation to get `[U1; U2]`, estimate `rcond_1(U1)` from the explicit inverse, and
//!    form `X = U2 U1^-1` with a partially pivoted LU; undo the balancing and symmetrise.
//! 5. Guarded Newton-Kleinman (defect-correction) refinement: with `Ak = A - S Xk` solve the
//!    Lyapunov equation `Ak^T D + D Ak = -R(Xk)`, `R` the Riccati residual, and keep
//!    `X + D` only if the residual falls. The Lyapunov equation is solved by Bartels-Stewart
//!    ([`lyapunov_schur`]): a real Schur form of the diagonally balanced closed loop
//!    `T^-1 Ak T = Z T' Z^T` ([`real_schur_balanced`]; [`real_schur`]: Householder
//!    Hessenberg reduction and Francis double-shift QR, computed here since faer 0.24 exposes
//!    no public real Schur form), then the quasi-triangular back-substitution with `1 x 1` and
//!    `2 x 2` blocks; `O(n^3)` for every `n`. Without the balancing, a closed loop that is far
//!    from normal in the caller's coordinates gets a meaningless correction and the
//!    refinement stops (CAREX 4.4 with `l = 16`: Lyapunov residual `2.5e7` relative). The
//!    Schur form of the final closed loop also supplies its eigenvalues for step 6.
//! 6. Verify: finite `X`, closed-loop eigenvalues of `A - S X` strictly stable (from its real
//!    Schur form; faer's eigenvalues if that iteration failed), relative residual
//!    below [`DynOptions::residual_tol`], and (by default) `X >= 0` within a tolerance.
//!
//! # Accuracy
//! The relative residual is at round-off level (about `1e-16 .. 1e-14`) on well-scaled problems;
//! the forward error is bounded by roughly `cond(CARE) * eps`. On the CAREX benchmark examples the
//! measured forward errors are below `1e-12` with either subspace method (sign function:
//! `3.3e-17 .. 3.7e-13`; eigenvectors: `1.2e-16 .. 1.4e-12`; see the integration tests in
//! `tests/riccati_dyn.rs`), including the `n = 55` examples whose condition numbers are
//! `1e11..1e12`. On well-conditioned random problems (`n <= 40`) the two methods agree to
//! `4e-13` (test `sign_function_and_eigenvectors_agree`).

use core::fmt;

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, MatRef, Side, c64};
use imm_core::riccati::sylvester::block_sylvester;

/// Relative symmetry tolerance for `S` and `Q`: `max |M - M^T| <= SYMMETRY_RTOL * max |M|`.
/// Data computed as `B R^-1 B^T` in floating point is symmetric to a few ulps; anything beyond
/// `1e-10` is a modelling mistake, not round-off.
pub const SYMMETRY_RTOL: f64 = 1e-10;

/// Eigenvalues of the balanced Hamiltonian with `|Re(lambda)| <= IMAG_AXIS_RTOL * ||H||_F` are
/// treated as lying on the imaginary axis. Rounding moves a simple eigenvalue by about
/// `eps * cond(lambda) * ||H||`, so this admits eigenvalue condition numbers up to about `5e5`;
/// the smallest legitimate margin in the test set is `1.3e-6` (the IMM design at `rho = 10.01`,
/// just above `rho* = 10.0`) and `9.5e-6` (CAREX 2.9).
pub const IMAG_AXIS_RTOL: f64 = 1e-10;

/// Smallest accepted reciprocal 1-norm condition number of the orthonormal `U1`. The forward
/// error of `X = U2 U1^-1` grows like `eps / rcond`, so below `1e-12` the result would carry at
/// most four correct digits; CAREX 2.9 (`n = 55`) needs `5e-5`.
pub const MIN_RCOND_X1: f64 = 1e-12;

/// Largest accepted relative residual (see [`DynDiagnostics::rel_residual`]). A backward-stable
/// solve reaches `1e-15 .. 1e-13` even on ill-conditioned equations; `1e-10` leaves three orders
/// of magnitude for badly scaled data while still rejecting a wrong subspace.
pub const RESIDUAL_TOL: f64 = 1e-10;

/// `X` counts as positive semidefinite if `lambda_min(X) >= -PSD_RTOL * max |lambda(X)|`. Zero
/// eigenvalues of `X` (unobservable stable modes) are perturbed by about `cond * eps * ||X||`.
pub const PSD_RTOL: f64 = 1e-9;

/// Entries with magnitude above this bound are refused: the residual contains the triple product
/// `X S X`, which overflows `f64` (max `1.8e308`) long before the entries reach `1e308`.
pub const MAX_ABS_ENTRY: f64 = 1e100;

/// Default largest number of guarded Newton-Kleinman refinement steps. Well-conditioned
/// problems stop after one step (the residual reaches [`REFINED_ENOUGH`]); nearly
/// unstabilisable ones (`||X|| ~ 1e7`, `rcond(X1) ~ 1e-8`) converge only linearly, by about
/// 20x per step, and need three or four.
pub const DEFAULT_REFINEMENT_STEPS: usize = 4;

/// Refinement stops once the relative residual is below this: a few units of round-off, where
/// a further Newton step cannot reduce the computed residual.
pub const REFINED_ENOUGH: f64 = 16.0 * f64::EPSILON;

/// Maximum number of balancing sweeps (Parlett-Reinsch converges in a handful).
const MAX_BALANCE_SWEEPS: usize = 100;

/// Which matrix argument an error refers to.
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

impl fmt::Display for Operand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            Self::A => "A",
            Self::S => "S",
            Self::Q => "Q",
            Self::B => "B",
            Self::R => "R",
            Self::N => "N",
        };
        f.write_str(s)
    }
}

/// Why the dynamic Riccati solver refused to return a solution.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum DynRiccatiError {
    /// The problem has dimension zero.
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
    /// `S`, `Q` or `R` is not symmetric within [`DynOptions::symmetry_rtol`].
    NotSymmetric {
        /// The offending matrix.
        which: Operand,
        /// `max |M - M^T| / max |M|`.
        rel_asymmetry: f64,
    },
    /// `R` is not symmetric positive definite (Cholesky failed).
    NotPositiveDefinite {
        /// The offending matrix.
        which: Operand,
    },
    /// A scalar parameter (`r`, `rho`) is not finite and strictly positive.
    InvalidParameter,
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
    /// The relative residual exceeds [`DynOptions::residual_tol`].
    ResidualTooLarge {
        /// The relative residual reached.
        rel_residual: f64,
    },
    /// `X` has a clearly negative eigenvalue (checked when [`DynOptions::require_psd`] is set);
    /// for the H-infinity equation this means `rho` is below its critical value.
    NotPositiveSemidefinite {
        /// Smallest eigenvalue of `X`.
        min_eig: f64,
    },
}

impl fmt::Display for DynRiccatiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Empty => write!(f, "Riccati problem of dimension zero"),
            Self::NotSquare { which, rows, cols } => {
                write!(f, "matrix {which} must be square, got {rows}x{cols}")
            }
            Self::ShapeMismatch { which, expected, actual } => write!(
                f,
                "matrix {which} must be {}x{}, got {}x{}",
                expected.0, expected.1, actual.0, actual.1
            ),
            Self::NonFinite { which } => write!(f, "matrix {which} contains NaN or infinity"),
            Self::MagnitudeOutOfRange { which, max_abs } => write!(
                f,
                "matrix {which} has an entry of magnitude {max_abs:e} (limit {MAX_ABS_ENTRY:e})"
            ),
            Self::NotSymmetric { which, rel_asymmetry } => {
                write!(f, "matrix {which} is not symmetric (relative asymmetry {rel_asymmetry:e})")
            }
            Self::NotPositiveDefinite { which } => {
                write!(f, "matrix {which} is not symmetric positive definite")
            }
            Self::InvalidParameter => write!(f, "scalar parameter must be finite and > 0"),
            Self::NotConverged => write!(f, "eigenvalue iteration did not converge"),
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
            Self::NonFiniteResult => write!(f, "the computed solution is not finite"),
            Self::NotStabilising { max_real } => {
                write!(f, "solution is not stabilising: max Re eig(A - S X) = {max_real:e}")
            }
            Self::ResidualTooLarge { rel_residual } => {
                write!(f, "relative residual {rel_residual:e} too large")
            }
            Self::NotPositiveSemidefinite { min_eig } => {
                write!(f, "solution is not positive semidefinite (min eigenvalue {min_eig:e})")
            }
        }
    }
}

impl std::error::Error for DynRiccatiError {}

/// Options of [`solve_care_dyn`]; the defaults are the named constants of this module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynOptions {
    /// Apply symplectic power-of-two balancing to the Hamiltonian (default `true`).
    pub balance: bool,
    /// Maximum number of guarded Newton-Kleinman steps (default [`DEFAULT_REFINEMENT_STEPS`]).
    pub max_refinement_steps: usize,
    /// Symmetry tolerance for `S` and `Q` (default [`SYMMETRY_RTOL`]).
    pub symmetry_rtol: f64,
    /// Imaginary-axis tolerance relative to `||H||_F` (default [`IMAG_AXIS_RTOL`]).
    pub imag_axis_rtol: f64,
    /// Smallest accepted `rcond(X1)` (default [`MIN_RCOND_X1`]).
    pub min_rcond: f64,
    /// Largest accepted relative residual (default [`RESIDUAL_TOL`]).
    pub residual_tol: f64,
    /// If `Q >= 0` (within [`DynOptions::psd_rtol`]), refuse an `X` that is not positive
    /// semidefinite (default `true`). With `Q >= 0` and `S >= 0` (LQR) the stabilising `X` is
    /// always `>= 0`; with an indefinite `S` (H-infinity) an indefinite `X` means `rho <= rho*`.
    /// With an indefinite `Q` (e.g. CAREX 1.4) no sign of `X` is implied and nothing is checked.
    pub require_psd: bool,
    /// Relative tolerance of the semidefiniteness test (default [`PSD_RTOL`]).
    pub psd_rtol: f64,
    /// Try the matrix sign function for the stable subspace first (default `true`); the
    /// eigenvector method runs if it is off or the sign function path fails any check.
    pub sign_function: bool,
}

impl Default for DynOptions {
    fn default() -> Self {
        Self {
            balance: true,
            max_refinement_steps: DEFAULT_REFINEMENT_STEPS,
            symmetry_rtol: SYMMETRY_RTOL,
            imag_axis_rtol: IMAG_AXIS_RTOL,
            min_rcond: MIN_RCOND_X1,
            residual_tol: RESIDUAL_TOL,
            require_psd: true,
            psd_rtol: PSD_RTOL,
            sign_function: true,
        }
    }
}

/// Quality measures of a solution returned by [`solve_care_dyn`].
#[derive(Clone, Debug, PartialEq)]
pub struct DynDiagnostics {
    /// `||R(X)||_F / (||Q||_F + 2 ||A^T X||_F + ||X S X||_F)`, `R(X)` the Riccati residual.
    pub rel_residual: f64,
    /// Smallest eigenvalue of `X`.
    pub min_eig_x: f64,
    /// Largest real part of the eigenvalues of `A - S X` (negative for a stabilising `X`).
    pub max_closed_loop_real: f64,
    /// Eigenvalues of the closed loop `A - S X`.
    pub closed_loop_eigenvalues: Vec<c64>,
    /// Reciprocal 1-norm condition number of the block `U1` of an orthonormal basis `[U1; U2]`
    /// of the (balanced) stable subspace: the orthonormalised eigenvector basis
    /// ([`SubspaceMethod::Eigenvectors`], estimated from the explicit inverse) or `[I; X'] R^-1`,
    /// `R^T R = I + X'^2` ([`SubspaceMethod::SignFunction`], exact). Both are bases of the same
    /// subspace, so the two values agree within a factor `n` (the 1-norm condition number is not
    /// invariant under a change of orthonormal basis).
    pub rcond_x1: f64,
    /// `min |Re(lambda)| / ||H||_F` over the balanced Hamiltonian's eigenvalues (on the sign
    /// function path, from the closed-loop eigenvalues: `-max Re lambda(A - S X) / ||H||_F`).
    pub imag_axis_margin: f64,
    /// Number of Newton-Kleinman refinement steps accepted (the residual fell).
    pub refinement_steps: usize,
    /// Relative residual before refinement.
    pub rel_residual_unrefined: f64,
    /// Which method produced the stable subspace.
    pub method: SubspaceMethod,
}

/// How the stable invariant subspace of the Hamiltonian was computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum SubspaceMethod {
    /// Scaled Newton iteration for the matrix sign function, then least squares.
    SignFunction,
    /// Eigenvectors of the Hamiltonian (faer), orthonormalised.
    Eigenvectors,
}

/// A stabilising solution with its diagnostics.
#[derive(Clone, Debug)]
pub struct DynSolution {
    /// The symmetric stabilising solution `X`.
    pub x: Mat<f64>,
    /// How good it is.
    pub diagnostics: DynDiagnostics,
    /// The real Schur form of the closed loop `A - S X` of the returned `X` (`None` if its QR
    /// iteration failed and the eigenvalues came from faer), for reuse by callers that refine
    /// `X` further.
    pub closed_loop_schur: Option<RealSchur>,
}

fn max_abs(m: MatRef<'_, f64>) -> f64 {
    let mut v = 0.0_f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            v = v.max(m[(i, j)].abs());
        }
    }
    v
}

fn check_entries(m: MatRef<'_, f64>, which: Operand) -> Result<(), DynRiccatiError> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(DynRiccatiError::NonFinite { which });
            }
        }
    }
    let ma = max_abs(m);
    if ma > MAX_ABS_ENTRY {
        return Err(DynRiccatiError::MagnitudeOutOfRange { which, max_abs: ma });
    }
    Ok(())
}

fn check_shape(
    m: MatRef<'_, f64>,
    which: Operand,
    rows: usize,
    cols: usize,
) -> Result<(), DynRiccatiError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(DynRiccatiError::ShapeMismatch {
            which,
            expected: (rows, cols),
            actual: (m.nrows(), m.ncols()),
        });
    }
    Ok(())
}

/// Checks symmetry and returns the symmetric part `(M + M^T) / 2`.
fn symmetric_part(
    m: MatRef<'_, f64>,
    which: Operand,
    rtol: f64,
) -> Result<Mat<f64>, DynRiccatiError> {
    let n = m.nrows();
    let scale = max_abs(m);
    let mut asym = 0.0_f64;
    for j in 0..n {
        for i in 0..j {
            asym = asym.max((m[(i, j)] - m[(j, i)]).abs());
        }
    }
    if asym > rtol * scale {
        return Err(DynRiccatiError::NotSymmetric { which, rel_asymmetry: asym / scale });
    }
    Ok(Mat::from_fn(n, n, |i, j| 0.5 * (m[(i, j)] + m[(j, i)])))
}

fn symmetrise(x: &mut Mat<f64>) {
    let n = x.nrows();
    for j in 0..n {
        for i in 0..j {
            let v = 0.5 * (x[(i, j)] + x[(j, i)]);
            x[(i, j)] = v;
            x[(j, i)] = v;
        }
    }
}

/// `lambda_min(M) >= -rtol * max |lambda(M)|` for symmetric `M`.
fn is_psd(m: MatRef<'_, f64>, rtol: f64) -> Result<bool, DynRiccatiError> {
    let ev = m.self_adjoint_eigenvalues(Side::Lower).map_err(|_| DynRiccatiError::NotConverged)?;
    let min = ev.iter().copied().fold(f64::INFINITY, f64::min);
    let max_abs = ev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    Ok(min >= -rtol * max_abs)
}

fn all_finite(m: MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

/// The Frobenius norm: the plain sum of squares when it neither overflows nor comes near the
/// subnormal range (then it is accurate to `n^2 eps` relative), faer's scaled `norm_l2`
/// otherwise.
fn fro_norm(m: MatRef<'_, f64>) -> f64 {
    let mut ss = 0.0_f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            ss += m[(i, j)] * m[(i, j)];
        }
    }
    if ss.is_finite() && ss > 1e-250 { ss.sqrt() } else { m.norm_l2() }
}

fn norm1(m: MatRef<'_, f64>) -> f64 {
    (0..m.ncols()).map(|j| (0..m.nrows()).map(|i| m[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// `a * b + c`, fused (one rounding) when the caller was compiled with FMA, else two roundings.
#[inline(always)]
fn fmadd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Whether the running CPU has AVX2 and FMA (checked once by `std`, then cached).
#[inline]
fn have_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// In-place inverse of the column-major `m x m` matrix `a` by Gauss-Jordan elimination with
/// partial (row) pivoting, `2 m^3` flops; `perm` and `f` are work vectors of length `m`.
/// Returns `ln |det A|`, or `None` (leaving `a` undefined) if a pivot is zero or not finite.
#[inline(always)]
fn invert_gj<const FMA: bool>(
    a: &mut [f64],
    m: usize,
    perm: &mut [usize],
    f: &mut [f64],
) -> Option<f64> {
    // ln |det A| = sum ln |pivot|, accumulated as a product that is folded into the logarithm
    // before it can over- or underflow.
    let (mut log_det, mut det) = (0.0_f64, 1.0_f64);
    for k in 0..m {
        let mut p = k;
        let mut best = a[k + k * m].abs();
        for i in k + 1..m {
            let v = a[i + k * m].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if !(best > 0.0 && best.is_finite()) {
            return None;
        }
        det *= best;
        if !(1e-100..=1e100).contains(&det) {
            log_det += det.ln();
            det = 1.0;
        }
        perm[k] = p;
        if p != k {
            for j in 0..m {
                a.swap(k + j * m, p + j * m);
            }
        }
        let d = 1.0 / a[k + k * m];
        // The multipliers of column k; column k of the result starts as e_k.
        let colk = &mut a[k * m..(k + 1) * m];
        f.copy_from_slice(colk);
        f[k] = 0.0;
        colk.fill(0.0);
        colk[k] = 1.0;
        // Row k scaled by 1 / pivot; then every column j gets `a_j -= a_kj f` (row k is left
        // alone as f_k = 0), four columns per pass so that each f_i is loaded once per pass.
        for j in 0..m {
            a[k + j * m] *= d;
        }
        let mut blocks = a.chunks_exact_mut(4 * m);
        for blk in &mut blocks {
            let (c0, rest) = blk.split_at_mut(m);
            let (c1, rest) = rest.split_at_mut(m);
            let (c2, c3) = rest.split_at_mut(m);
            let (r0, r1, r2, r3) = (c0[k], c1[k], c2[k], c3[k]);
            for i in 0..m {
                let fi = -f[i];
                c0[i] = fmadd::<FMA>(fi, r0, c0[i]);
                c1[i] = fmadd::<FMA>(fi, r1, c1[i]);
                c2[i] = fmadd::<FMA>(fi, r2, c2[i]);
                c3[i] = fmadd::<FMA>(fi, r3, c3[i]);
            }
        }
        for col in blocks.into_remainder().chunks_exact_mut(m) {
            let r = col[k];
            for (v, &fi) in col.iter_mut().zip(f.iter()) {
                *v = fmadd::<FMA>(-fi, r, *v);
            }
        }
    }
    // The row interchanges of P A become column interchanges of (P A)^-1, in reverse order.
    for k in (0..m).rev() {
        let p = perm[k];
        if p != k {
            for i in 0..m {
                a.swap(i + k * m, i + p * m);
            }
        }
    }
    a.iter().all(|v| v.is_finite()).then_some(log_det + det.ln())
}

/// Largest number of Newton iterations of the matrix sign function (the scaled iteration needs
/// 7.3 on average on the `n = 16` benchmark problems; no convergence within this many means
/// eigenvalues at or very near the imaginary axis, and the eigenvector method decides).
const SIGN_MAX_ITERS: usize = 30;

/// The sign iteration has converged once `||Z_{k+1} - Z_k||_1 <= SIGN_TOL ||Z_{k+1}||_1`: the
/// change measures the error of `Z_k`, and the quadratic convergence leaves `Z_{k+1}` with an
/// error of about its square, `eps` (`SIGN_TOL` is `sqrt(eps)`, rounded).
const SIGN_TOL: f64 = 1.5e-8;

/// After this many sign iterations a relative change that no longer falls means no
/// convergence (eigenvalues at or near the imaginary axis make the iteration wander), so an
/// infeasible problem costs about this many iterations, not [`SIGN_MAX_ITERS`], before the
/// eigenvector method decides.
const SIGN_STALL_AFTER: usize = 8;

/// Norm scaling of the sign iteration is switched off once the relative change is below this
/// (scaling speeds up the initial phase; near convergence it would spoil the quadratic rate).
const SIGN_SCALING_OFF: f64 = 1e-2;

/// The stable invariant subspace of the (balanced) Hamiltonian `h` (`2n x 2n`, column-major)
/// from its matrix sign function: returns `X'` with span `[I; X']` = the stable subspace, or
/// `None` if the iteration or the least-squares problem fails.
///
/// Scaled Newton iteration `Z <- (c Z + Z^-1 / c) / 2` from `Z = H` with determinantal
/// scaling `c = |det Z|^(-1/2n)` (Byers; Higham, *Functions of Matrices*, sec. 5.5; on the
/// `n = 16` benchmark problems it needs 7.3 iterations on average, Frobenius-norm scaling 9.1),
/// switched off near convergence ([`SIGN_SCALING_OFF`]); the inverse (and `det Z` from its
/// pivots) by Gauss-Jordan elimination ([`invert_gj`]). Then, as `(sign(H) + I) [I; X'] = 0`,
/// the overdetermined system `[Z12; Z22 + I] X' = -[Z11 + I; Z21]` by Householder least
/// squares ([`lstsq`]).
fn sign_subspace(h: &[f64], n: usize) -> Option<Mat<f64>> {
    #[cfg(target_arch = "x86_64")]
    if have_avx2_fma() {
        // SAFETY: the CPU supports AVX2 and FMA (checked at run time just above).
        return unsafe { sign_subspace_avx2(h, n) };
    }
    sign_subspace_impl::<false>(h, n)
}

/// [`sign_subspace_impl`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA ([`have_avx2_fma`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sign_subspace_avx2(h: &[f64], n: usize) -> Option<Mat<f64>> {
    sign_subspace_impl::<true>(h, n)
}

/// The work of [`sign_subspace`]; `FMA` selects fused multiply-adds in the elimination.
#[inline(always)]
fn sign_subspace_impl<const FMA: bool>(h: &[f64], n: usize) -> Option<Mat<f64>> {
    let m = 2 * n;
    let mut z = h.to_vec();
    let mut zi = vec![0.0; m * m];
    let mut perm = vec![0_usize; m];
    let mut f = vec![0.0; m];
    let mut scale = true;
    let mut converged = false;
    let mut prev_rel = f64::INFINITY;
    for it in 1..=SIGN_MAX_ITERS {
        zi.copy_from_slice(&z);
        let log_det = invert_gj::<FMA>(&mut zi, m, &mut perm, &mut f)?;
        // Determinantal scaling c = |det Z|^(-1/m) (the pivots of the elimination give det Z).
        let c = if scale { (-log_det / m as f64).exp() } else { 1.0 };
        if !(c.is_finite() && c > 0.0) {
            return None;
        }
        let (a0, a1) = (0.5 * c, 0.5 / c);
        let (mut change, mut norm) = (0.0_f64, 0.0_f64);
        for (zc, zic) in z.chunks_exact_mut(m).zip(zi.chunks_exact(m)) {
            let (mut dc, mut nc) = (0.0, 0.0);
            for (v, &w) in zc.iter_mut().zip(zic) {
                let new = a0 * *v + a1 * w;
                dc += (new - *v).abs();
                nc += new.abs();
                *v = new;
            }
            change = change.max(dc);
            norm = norm.max(nc);
        }
        if !(change.is_finite() && norm.is_finite()) {
            return None;
        }
        if change <= SIGN_TOL * norm {
            converged = true;
            break;
        }
        let rel = change / norm;
        if it >= SIGN_STALL_AFTER && !(rel < prev_rel) {
            return None;
        }
        prev_rel = rel;
        if change <= SIGN_SCALING_OFF * norm {
            scale = false;
        }
    }
    if !converged {
        return None;
    }
    // [Z12; Z22 + I] X' = -[Z11 + I; Z21], column-major m x n each.
    let mut lhs = vec![0.0; m * n];
    let mut rhs = vec![0.0; m * n];
    for j in 0..n {
        for i in 0..m {
            lhs[i + j * m] = z[i + (n + j) * m] + if i == n + j { 1.0 } else { 0.0 };
            rhs[i + j * m] = -(z[i + j * m] + if i == j { 1.0 } else { 0.0 });
        }
    }
    let xb = lstsq(&mut lhs, &mut rhs, m, n)?;
    let mut x = Mat::from_fn(n, n, |i, j| xb[i + j * n]);
    symmetrise(&mut x);
    all_finite(x.as_ref()).then_some(x)
}

/// A column of `R` in [`lstsq`] counts as zero (rank deficient) below this times the largest
/// column norm of the matrix.
const LSTSQ_RANK_RTOL: f64 = 1e3 * f64::EPSILON;

/// Least-squares solution of `A X = B` (`A` column-major `m x n` of full rank, `B` `m x k` with
/// `k = n` here) by Householder QR (LAPACK `dgeqr2`/`dormqr`-style, unblocked); `a` and `b` are
/// overwritten. Returns `X` column-major `n x n`, or `None` if `A` is numerically rank deficient.
#[inline(always)]
fn lstsq(a: &mut [f64], b: &mut [f64], m: usize, n: usize) -> Option<Vec<f64>> {
    let k = b.len() / m;
    let amax = a.chunks_exact(m).map(|c| c.iter().map(|v| v * v).sum::<f64>()).fold(0.0, f64::max);
    let amax = amax.sqrt();
    let mut diag = vec![0.0; n];
    for j in 0..n {
        let (left, right) = a.split_at_mut((j + 1) * m);
        let col = &mut left[j * m..];
        let alpha = col[j];
        let sigma: f64 = col[j + 1..].iter().map(|v| v * v).sum();
        let norm = (alpha * alpha + sigma).sqrt();
        if !(norm > LSTSQ_RANK_RTOL * amax) {
            return None;
        }
        // v = x - beta e_1 with beta = -sign(alpha) ||x||; H = I - v v^T / (beta (beta - alpha))...
        // written as H = I - tau u u^T with u = v / v_0, u_0 = 1.
        let beta = if alpha >= 0.0 { -norm } else { norm };
        let v0 = alpha - beta;
        let tau = -v0 / beta;
        for v in col[j + 1..].iter_mut() {
            *v /= v0;
        }
        col[j] = 1.0;
        diag[j] = beta;
        let u = &col[j..];
        let apply = |c: &mut [f64]| {
            let c = &mut c[j..];
            let s: f64 = u.iter().zip(c.iter()).map(|(x, y)| x * y).sum::<f64>() * tau;
            for (cv, &uv) in c.iter_mut().zip(u) {
                *cv -= s * uv;
            }
        };
        for c in right.chunks_exact_mut(m) {
            apply(c);
        }
        for c in b.chunks_exact_mut(m) {
            apply(c);
        }
    }
    // Back substitution R X = (Q^T B)(0..n, :), R strictly upper part in a, diagonal in diag.
    let mut x = vec![0.0; n * k];
    for c in 0..k {
        let bc = &b[c * m..c * m + n];
        let xc = &mut x[c * n..(c + 1) * n];
        for i in (0..n).rev() {
            let mut v = bc[i];
            for j in i + 1..n {
                v -= a[i + j * m] * xc[j];
            }
            xc[i] = v / diag[i];
        }
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Symplectic balancing: returns `d` (powers of two) such that the Hamiltonian of
/// `(D A D^-1, D S D, D^-1 Q D^-1)` is well balanced; the solution maps back as `X = D X' D`.
fn symplectic_scaling(a: MatRef<'_, f64>, s: MatRef<'_, f64>, q: MatRef<'_, f64>) -> Vec<f64> {
    let n = a.nrows();
    let m = 2 * n;
    // |H| without its diagonal.
    let mut w = Mat::from_fn(m, m, |i, j| {
        if i == j {
            return 0.0;
        }
        let v = match (i < n, j < n) {
            (true, true) => a[(i, j)],
            (true, false) => s[(i, j - n)],
            (false, true) => q[(i - n, j)],
            (false, false) => a[(j - n, i - n)],
        };
        v.abs()
    });
    let log_t = parlett_reinsch_log2(&mut w);
    // Project onto diag(D, D^-1): D_i = 2^round((log t_{n+i} - log t_i) / 2).
    (0..n)
        .map(|i| {
            let p = f64::from(log_t[n + i] - log_t[i]) / 2.0;
            2.0_f64.powi(p.round() as i32)
        })
        .collect()
}

/// Parlett-Reinsch balancing with radix 2 (EISPACK `balanc`, 1-norms, no permutations) of a
/// nonnegative matrix `w` without its diagonal: `w <- T^-1 w T` in place, returning
/// `log2 diag(T)` (powers of two, so the scaling is exact).
fn parlett_reinsch_log2(w: &mut Mat<f64>) -> Vec<i32> {
    let m = w.nrows();
    let mut log_t = vec![0_i32; m];
    for _ in 0..MAX_BALANCE_SWEEPS {
        let mut converged = true;
        for (i, log_ti) in log_t.iter_mut().enumerate() {
            let c: f64 = (0..m).map(|k| w[(k, i)]).sum();
            let r: f64 = (0..m).map(|k| w[(i, k)]).sum();
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let s0 = c + r;
            let mut cc = c;
            let mut e = 0_i32;
            let mut g = r / 2.0;
            while cc < g && e < 500 {
                e += 1;
                cc *= 4.0;
            }
            g = r * 2.0;
            while cc >= g && e > -500 {
                e -= 1;
                cc /= 4.0;
            }
            let f = 2.0_f64.powi(e);
            if (c * f + r / f) < 0.95 * s0 && e != 0 {
                converged = false;
                *log_ti += e;
                for k in 0..m {
                    w[(i, k)] /= f;
                    w[(k, i)] *= f;
                }
            }
        }
        if converged {
            break;
        }
    }
    log_t
}

/// The diagonal `t` (powers of two) that balances `F` by `T^-1 F T`, `T = diag(t)`
/// (Parlett-Reinsch on `|F|` without its diagonal).
fn balancing_diagonal(f: MatRef<'_, f64>) -> Vec<f64> {
    let n = f.nrows();
    let mut w = Mat::from_fn(n, n, |i, j| if i == j { 0.0 } else { f[(i, j)].abs() });
    parlett_reinsch_log2(&mut w).into_iter().map(|e| 2.0_f64.powi(e.clamp(-500, 500))).collect()
}

/// Riccati residual `R(X) = A^T X + X A - X S X + Q` (symmetrised) and its normalisation
/// `||Q||_F + 2 ||A^T X||_F + ||X S X||_F`.
fn residual(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    x: MatRef<'_, f64>,
) -> (Mat<f64>, f64) {
    let atx = a.transpose() * x;
    let xsx = x * (s * x);
    let n = a.nrows();
    let mut r = Mat::from_fn(n, n, |i, j| atx[(i, j)] + atx[(j, i)] - xsx[(i, j)] + q[(i, j)]);
    symmetrise(&mut r);
    let denom = fro_norm(q) + 2.0 * fro_norm(atx.as_ref()) + fro_norm(xsx.as_ref());
    (r, denom)
}

fn rel_of(r: &Mat<f64>, denom: f64) -> f64 {
    let nr = fro_norm(r.as_ref());
    if denom > 0.0 {
        nr / denom
    } else if nr == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

/// Test oracle: solves `F^T D + D F = C` exactly by the symmetric Kronecker (vech) system
/// (`n(n+1)/2` unknowns, faer's partially pivoted LU, `O(n^6)`).
#[cfg(test)]
fn lyapunov_kron(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Mat<f64> {
    let n = f.nrows();
    let m = n * (n + 1) / 2;
    let mut k = Mat::<f64>::zeros(m, m);
    let mut rhs = Mat::<f64>::zeros(m, 1);
    for i in 0..n {
        for j in i..n {
            let row = vech_index(i, j, n);
            rhs[(row, 0)] = c[(i, j)];
            for l in 0..n {
                // (F^T D)_ij = sum_l F_li D_lj ; (D F)_ij = sum_l D_il F_lj
                k[(row, vech_index(l, j, n))] += f[(l, i)];
                k[(row, vech_index(i, l, n))] += f[(l, j)];
            }
        }
    }
    let sol = k.partial_piv_lu().solve(rhs.as_ref());
    Mat::from_fn(n, n, |i, j| sol[(vech_index(i, j, n), 0)])
}

#[cfg(test)]
#[inline]
fn vech_index(i: usize, j: usize, n: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    // Upper triangle packed by rows: row i starts at sum_{k<i} (n - k) = i n - i (i - 1) / 2.
    i * n - i * i.saturating_sub(1) / 2 + j - i
}

/// Largest number of Francis double-shift iterations per eigenvalue in [`real_schur`]
/// (LAPACK's `dlahqr` allows 30 per eigenvalue; EISPACK's `hqr2` 30 in total per eigenvalue,
/// with exceptional shifts at iterations 10 and 30).
const SCHUR_ITERS_PER_EIGENVALUE: usize = 40;

/// A real Schur decomposition `F = Z T Z^T`: `Z` orthogonal, `T` upper quasi-triangular with
/// `1 x 1` blocks (real eigenvalues) and `2 x 2` blocks (complex-conjugate pairs) on its
/// diagonal; the entries below the block diagonal are exactly zero.
#[derive(Clone, Debug)]
pub struct RealSchur {
    /// The quasi-triangular factor `T`.
    pub t: Mat<f64>,
    /// The orthogonal factor `Z`.
    pub z: Mat<f64>,
    /// Start indices of the diagonal blocks, in increasing order (a block ends where the next
    /// starts, the last one at `n`).
    pub blocks: Vec<usize>,
    /// The balancing diagonal `t` of [`real_schur_balanced`] (empty for [`real_schur`]): then
    /// `Z T Z^T = diag(t)^-1 F diag(t)`, which has the eigenvalues of `F`, and
    /// [`lyapunov_schur`] maps its equation accordingly.
    pub scale: Vec<f64>,
}

impl RealSchur {
    /// Size of the diagonal block starting at `blocks[b]`.
    fn block_len(&self, b: usize) -> usize {
        self.blocks.get(b + 1).copied().unwrap_or(self.t.nrows()) - self.blocks[b]
    }

    /// The eigenvalues, read off the diagonal blocks (a `2 x 2` block `[[a, b], [c, d]]` gives
    /// `(a + d)/2 +- sqrt(((a - d)/2)^2 + b c)`).
    pub fn eigenvalues(&self) -> Vec<c64> {
        let t = &self.t;
        let mut out = Vec::with_capacity(t.nrows());
        for b in 0..self.blocks.len() {
            let k = self.blocks[b];
            if self.block_len(b) == 1 {
                out.push(c64::new(t[(k, k)], 0.0));
                continue;
            }
            let (a11, a12, a21, a22) = (t[(k, k)], t[(k, k + 1)], t[(k + 1, k)], t[(k + 1, k + 1)]);
            let mean = 0.5 * (a11 + a22);
            let p = 0.5 * (a11 - a22);
            let disc = p * p + a12 * a21;
            if disc < 0.0 {
                let im = (-disc).sqrt();
                out.push(c64::new(mean, im));
                out.push(c64::new(mean, -im));
            } else {
                let r = disc.sqrt();
                out.push(c64::new(mean + r, 0.0));
                out.push(c64::new(mean - r, 0.0));
            }
        }
        out
    }
}

/// Column-major dense square work matrix for the unblocked kernels below.
struct Work {
    n: usize,
    d: Vec<f64>,
}

impl Work {
    #[inline]
    fn get(&self, i: usize, j: usize) -> f64 {
        self.d[i + j * self.n]
    }
    #[inline]
    fn set(&mut self, i: usize, j: usize, v: f64) {
        self.d[i + j * self.n] = v;
    }
    fn to_mat(&self) -> Mat<f64> {
        Mat::from_fn(self.n, self.n, |i, j| self.get(i, j))
    }
}

/// Real Schur decomposition `F = Z T Z^T` of a square matrix (faer 0.24 has no public real
/// Schur form, so it is computed here).
///
/// Algorithm: Householder reduction to upper Hessenberg form with the transformations
/// accumulated in `Z` (EISPACK `orthes`/`ortran`), then the Francis implicit double-shift QR
/// iteration with Wilkinson's and MATLAB's exceptional shifts (EISPACK `hqr2`, as in JAMA),
/// deflating on negligible subdiagonal entries (`|h_{l,l-1}| < eps (|h_{l-1,l-1}| + |h_ll|)`),
/// with `2 x 2` blocks of real eigenvalues split by a rotation. Both phases apply only
/// orthogonal transformations, so the computed factors are backward stable:
/// `Z T Z^T = F + E` with `||E|| = O(n eps ||F||)` and `Z^T Z = I + O(n eps)`. Cost about
/// `25 n^3` flops.
///
/// Returns `None` if `F` is not square, contains NaN or infinities, or the iteration did not
/// converge within `SCHUR_ITERS_PER_EIGENVALUE` iterations per eigenvalue.
pub fn real_schur(f: MatRef<'_, f64>) -> Option<RealSchur> {
    let nn = f.nrows();
    if f.ncols() != nn || !all_finite(f) {
        return None;
    }
    let mut h = work_copy(f);
    let mut v = Work { n: nn, d: vec![0.0; nn * nn] };
    for i in 0..nn {
        v.set(i, i, 1.0);
    }
    if nn == 0 {
        return Some(RealSchur {
            t: Mat::zeros(0, 0),
            z: Mat::zeros(0, 0),
            blocks: Vec::new(),
            scale: Vec::new(),
        });
    }
    hessenberg(&mut h, &mut v);
    let mut is_block = vec![false; nn];
    francis_qr(&mut h, &mut v, &mut is_block)?;
    // Clean T: zero below the block diagonal.
    for j in 0..nn {
        for i in j + 1..nn {
            if !(i == j + 1 && is_block[j]) {
                h.set(i, j, 0.0);
            }
        }
    }
    let mut blocks = Vec::with_capacity(nn);
    let mut k = 0;
    while k < nn {
        blocks.push(k);
        k += if is_block[k] { 2 } else { 1 };
    }
    let (t, z) = (h.to_mat(), v.to_mat());
    (all_finite(t.as_ref()) && all_finite(z.as_ref())).then_some(RealSchur {
        t,
        z,
        blocks,
        scale: Vec::new(),
    })
}

/// [`real_schur`] of the balanced `T^-1 F T` (`T = diag(t)`, powers of two from a
/// Parlett-Reinsch balancing of `F`, kept in [`RealSchur::scale`]), for Lyapunov equations
/// with [`lyapunov_schur`]. A closed loop `A - S X` can be far from normal in the caller's
/// coordinates (CAREX 4.4: `||A - S X||_F = 3e11` with eigenvalues of modulus below 100):
/// the Schur form's backward error `eps ||F||` then swamps `sep(F^T, -F)` and the
/// Bartels-Stewart solution is meaningless, while the balanced one is accurate.
pub fn real_schur_balanced(f: MatRef<'_, f64>) -> Option<RealSchur> {
    if f.ncols() != f.nrows() || !all_finite(f) {
        return None;
    }
    let t = balancing_diagonal(f);
    let fb = Mat::from_fn(f.nrows(), f.nrows(), |i, j| f[(i, j)] * t[j] / t[i]);
    let mut sch = real_schur(fb.as_ref())?;
    sch.scale = t;
    Some(sch)
}

fn work_copy(f: MatRef<'_, f64>) -> Work {
    let nn = f.nrows();
    let mut h = Work { n: nn, d: vec![0.0; nn * nn] };
    for j in 0..nn {
        for i in 0..nn {
            h.set(i, j, f[(i, j)]);
        }
    }
    h
}

/// The eigenvalues of a square matrix by the same Hessenberg reduction and Francis iteration as
/// [`real_schur`], without accumulating Schur vectors and with the QR sweeps restricted to the
/// active diagonal window (EISPACK `hqr`): about a third of the work of [`real_schur`]. The
/// eigenvalues come in the same order as [`RealSchur::eigenvalues`] (complex pairs as
/// `re + i im`, `re - i im`).
///
/// Returns `None` for a non-square or non-finite `F` or if the iteration does not converge.
pub fn real_eigenvalues(f: MatRef<'_, f64>) -> Option<Vec<c64>> {
    let nn = f.nrows();
    if f.ncols() != nn || !all_finite(f) {
        return None;
    }
    let mut h = work_copy(f);
    let mut v = Work { n: 0, d: Vec::new() };
    hessenberg(&mut h, &mut v);
    let mut is_block = vec![false; nn];
    francis_qr(&mut h, &mut v, &mut is_block)?;
    let mut blocks = Vec::with_capacity(nn);
    let mut k = 0;
    while k < nn {
        blocks.push(k);
        k += if is_block[k] { 2 } else { 1 };
    }
    // Only the diagonal blocks of T are read.
    let sch = RealSchur { t: h.to_mat(), z: Mat::zeros(0, 0), blocks, scale: Vec::new() };
    let ev = sch.eigenvalues();
    ev.iter().all(|z| z.re.is_finite() && z.im.is_finite()).then_some(ev)
}

/// Householder reduction of `h` to upper Hessenberg form, `v <- v Q` (EISPACK `orthes` and
/// `ortran`); the entries below the subdiagonal are set to zero.
fn hessenberg(h: &mut Work, v: &mut Work) {
    let n = h.n;
    if n < 3 {
        return;
    }
    let high = n - 1;
    let mut ort = vec![0.0; n];
    let mut gbuf = vec![0.0; n];
    for m in 1..high {
        let scale: f64 = (m..=high).map(|i| h.get(i, m - 1).abs()).sum();
        if scale == 0.0 {
            continue;
        }
        let mut hh = 0.0;
        for i in (m..=high).rev() {
            ort[i] = h.get(i, m - 1) / scale;
            hh += ort[i] * ort[i];
        }
        let mut g = hh.sqrt();
        if ort[m] > 0.0 {
            g = -g;
        }
        hh -= ort[m] * g;
        ort[m] -= g;
        // H = (I - u u^T / hh) H (I - u u^T / hh), on contiguous column slices.
        let u = &ort[m..=high];
        for j in m..n {
            let col = &mut h.d[j * n + m..=j * n + high];
            let mut f = 0.0;
            for (&o, &c) in u.iter().zip(col.iter()).rev() {
                f += o * c;
            }
            f /= hh;
            for (c, &o) in col.iter_mut().zip(u) {
                *c -= f * o;
            }
        }
        // Row sums g_i = sum_j u_j h_ij (accumulated in the same order, j descending).
        let rows = &mut gbuf[..=high];
        rows.fill(0.0);
        for j in (m..=high).rev() {
            let o = ort[j];
            for (gi, &c) in rows.iter_mut().zip(&h.d[j * n..=j * n + high]) {
                *gi += o * c;
            }
        }
        for gi in rows.iter_mut() {
            *gi /= hh;
        }
        for j in m..=high {
            let o = ort[j];
            for (c, &gi) in h.d[j * n..=j * n + high].iter_mut().zip(rows.iter()) {
                *c -= gi * o;
            }
        }
        // Column m - 1 is not touched by the two updates: below the subdiagonal it keeps the
        // unscaled Householder vector, used by the accumulation below.
        ort[m] *= scale;
        h.set(m, m - 1, scale * g);
    }
    // Accumulate V = Q (EISPACK ortran), backwards; skipped without Schur vectors (`v.n == 0`).
    let accumulate = v.n > 0;
    for m in (1..high).rev().filter(|_| accumulate) {
        let hm = h.get(m, m - 1);
        if hm == 0.0 {
            continue;
        }
        // u = (ort[m], h(m+1, m-1), .., h(high, m-1)) and u^T u / 2 = -ort[m] h(m, m-1).
        for i in m + 1..=high {
            ort[i] = h.get(i, m - 1);
        }
        let u = &ort[m..=high];
        for j in m..=high {
            let col = &mut v.d[j * n + m..=j * n + high];
            let mut g = 0.0;
            for (&o, &c) in u.iter().zip(col.iter()) {
                g += o * c;
            }
            // Double division avoids a possible underflow.
            g = (g / ort[m]) / hm;
            for (c, &o) in col.iter_mut().zip(u) {
                *c += g * o;
            }
        }
    }
    for j in 0..n {
        for i in j + 2..n {
            h.set(i, j, 0.0);
        }
    }
}

/// Francis double-shift QR iteration on the upper Hessenberg `h` (EISPACK `hqr2`, Schur part),
/// accumulating into `v`; marks in `is_block` the first index of each `2 x 2` block of a
/// complex-conjugate pair. Returns `None` if the iteration does not converge.
fn francis_qr(h: &mut Work, v: &mut Work, is_block: &mut [bool]) -> Option<()> {
    let nn = h.n;
    let eps = f64::EPSILON;
    let mut exshift = 0.0;
    let mut norm = 0.0;
    for i in 0..nn {
        for j in i.saturating_sub(1)..nn {
            norm += h.get(i, j).abs();
        }
    }
    if norm == 0.0 {
        return Some(());
    }
    let max_iter = SCHUR_ITERS_PER_EIGENVALUE * nn;
    let mut total_iter = 0;
    let mut iter = 0;
    // `n` is the last unconverged row, signed so that deflating the top 2 x 2 ends the loop.
    let mut n = nn as isize - 1;
    while n >= 0 {
        let nu = n as usize;
        // Look for a single small subdiagonal element.
        let mut l = nu;
        while l > 0 {
            let mut s = h.get(l - 1, l - 1).abs() + h.get(l, l).abs();
            if s == 0.0 {
                s = norm;
            }
            if h.get(l, l - 1).abs() <= eps * s {
                break;
            }
            l -= 1;
        }
        if l == nu {
            // One root.
            h.set(nu, nu, h.get(nu, nu) + exshift);
            if nu > 0 {
                h.set(nu, nu - 1, 0.0);
            }
            n -= 1;
            iter = 0;
        } else if l + 1 == nu {
            // Two roots.
            let w = h.get(nu, nu - 1) * h.get(nu - 1, nu);
            let p = (h.get(nu - 1, nu - 1) - h.get(nu, nu)) / 2.0;
            let q = p * p + w;
            let mut z = q.abs().sqrt();
            h.set(nu, nu, h.get(nu, nu) + exshift);
            h.set(nu - 1, nu - 1, h.get(nu - 1, nu - 1) + exshift);
            if nu >= 2 {
                h.set(nu - 1, nu - 2, 0.0);
            }
            if q >= 0.0 {
                // Real pair: split the block by a rotation.
                z = if p >= 0.0 { p + z } else { p - z };
                let x = h.get(nu, nu - 1);
                let s = x.abs() + z.abs();
                let (mut p, mut q) = (x / s, z / s);
                let r = (p * p + q * q).sqrt();
                p /= r;
                q /= r;
                // Without Schur vectors only the 2 x 2 block itself is needed.
                let (jend, ilo) = if v.n > 0 { (nn, 0) } else { (nu + 1, nu - 1) };
                for j in nu - 1..jend {
                    let z = h.get(nu - 1, j);
                    h.set(nu - 1, j, q * z + p * h.get(nu, j));
                    h.set(nu, j, q * h.get(nu, j) - p * z);
                }
                for i in ilo..=nu {
                    let z = h.get(i, nu - 1);
                    h.set(i, nu - 1, q * z + p * h.get(i, nu));
                    h.set(i, nu, q * h.get(i, nu) - p * z);
                }
                for i in 0..v.n {
                    let z = v.get(i, nu - 1);
                    v.set(i, nu - 1, q * z + p * v.get(i, nu));
                    v.set(i, nu, q * v.get(i, nu) - p * z);
                }
                h.set(nu, nu - 1, 0.0);
            } else {
                is_block[nu - 1] = true;
            }
            n -= 2;
            iter = 0;
        } else {
            // No convergence yet: a double-shift QR step on rows and columns l..=n.
            let mut x = h.get(nu, nu);
            let mut y = h.get(nu - 1, nu - 1);
            let mut w = h.get(nu, nu - 1) * h.get(nu - 1, nu);
            if iter == 10 {
                // Wilkinson's original ad hoc shift.
                exshift += x;
                for i in 0..=nu {
                    h.set(i, i, h.get(i, i) - x);
                }
                let s = h.get(nu, nu - 1).abs() + h.get(nu - 1, nu - 2).abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            if iter == 30 {
                // MATLAB's ad hoc shift.
                let mut s = (y - x) / 2.0;
                s = s * s + w;
                if s > 0.0 {
                    s = s.sqrt();
                    if y < x {
                        s = -s;
                    }
                    s = x - w / ((y - x) / 2.0 + s);
                    for i in 0..=nu {
                        h.set(i, i, h.get(i, i) - s);
                    }
                    exshift += s;
                    x = 0.964;
                    y = x;
                    w = x;
                }
            }
            iter += 1;
            total_iter += 1;
            if total_iter > max_iter {
                return None;
            }
            // Look for two consecutive small subdiagonal elements.
            let mut m = nu - 2;
            let (mut p, mut q, mut r);
            loop {
                let z = h.get(m, m);
                let rr = x - z;
                let ss = y - z;
                p = (rr * ss - w) / h.get(m + 1, m) + h.get(m, m + 1);
                q = h.get(m + 1, m + 1) - z - rr - ss;
                r = h.get(m + 2, m + 1);
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let lhs = h.get(m, m - 1).abs() * (q.abs() + r.abs());
                let rhs = eps
                    * (p.abs() * (h.get(m - 1, m - 1).abs() + z.abs() + h.get(m + 1, m + 1).abs()));
                if lhs < rhs {
                    break;
                }
                m -= 1;
            }
            for i in m + 2..=nu {
                h.set(i, i - 2, 0.0);
                if i > m + 2 {
                    h.set(i, i - 3, 0.0);
                }
            }
            for k in m..nu {
                let notlast = k != nu - 1;
                if k != m {
                    p = h.get(k, k - 1);
                    q = h.get(k + 1, k - 1);
                    r = if notlast { h.get(k + 2, k - 1) } else { 0.0 };
                    x = p.abs() + q.abs() + r.abs();
                    if x == 0.0 {
                        continue;
                    }
                    p /= x;
                    q /= x;
                    r /= x;
                }
                let mut s = (p * p + q * q + r * r).sqrt();
                if p < 0.0 {
                    s = -s;
                }
                if s == 0.0 {
                    continue;
                }
                if k != m {
                    h.set(k, k - 1, -s * x);
                } else if l != m {
                    h.set(k, k - 1, -h.get(k, k - 1));
                }
                p += s;
                x = p / s;
                y = q / s;
                let z = r / s;
                q /= p;
                r /= p;
                // Row modification (without Schur vectors only the active window l..=nu).
                let (jend, ilo) = if v.n > 0 { (nn, 0) } else { (nu + 1, l) };
                let width = if notlast { 3 } else { 2 };
                for j in k..jend {
                    let c = &mut h.d[j * nn + k..j * nn + k + width];
                    let mut p = c[0] + q * c[1];
                    if notlast {
                        p += r * c[2];
                        c[2] -= p * z;
                    }
                    c[0] -= p * x;
                    c[1] -= p * y;
                }
                // Column modification, then the accumulation, on contiguous column slices.
                let reflect = |cols: &mut [f64], n: usize, rows: core::ops::Range<usize>| {
                    let (c0, rest) = cols.split_at_mut(n);
                    let (c1, c2) = rest.split_at_mut(n);
                    let (c0, c1) = (&mut c0[rows.clone()], &mut c1[rows.clone()]);
                    if notlast {
                        let c2 = &mut c2[rows];
                        for ((a0, a1), a2) in c0.iter_mut().zip(c1.iter_mut()).zip(c2.iter_mut()) {
                            let p = x * *a0 + y * *a1 + z * *a2;
                            *a2 -= p * r;
                            *a0 -= p;
                            *a1 -= p * q;
                        }
                    } else {
                        for (a0, a1) in c0.iter_mut().zip(c1.iter_mut()) {
                            let p = x * *a0 + y * *a1;
                            *a0 -= p;
                            *a1 -= p * q;
                        }
                    }
                };
                reflect(&mut h.d[k * nn..(k + width) * nn], nn, ilo..nu.min(k + 3) + 1);
                if v.n > 0 {
                    reflect(&mut v.d[k * nn..(k + width) * nn], nn, 0..nn);
                }
            }
        }
    }
    Some(())
}

/// Solves the Lyapunov equation `F^T D + D F = C` (`C` symmetric) for symmetric `D`, given the
/// real Schur form `F = Z T Z^T` (Bartels-Stewart), or that of the balanced `T_b^-1 F T_b` from
/// [`real_schur_balanced`] (then `C` is mapped to `T_b C T_b` and the solution back by
/// `T_b^-1 D_b T_b^-1`, exactly: powers of two).
///
/// With `Y = Z^T D Z` and `G = Z^T C Z` the equation becomes `T^T Y + Y T = G`, solved block by
/// block in increasing block order: for diagonal blocks `T_kk` (`p x p`) and `T_ll` (`q x q`),
/// `p, q in {1, 2}`,
///
/// ```text
/// T_kk^T Y_kl + Y_kl T_ll = G_kl - sum_{i<k} T_ik^T Y_il - sum_{j<l} Y_kj T_jl,
/// ```
///
/// a `pq x pq` system solved by Gaussian elimination with complete pivoting; only `l >= k` is
/// solved and `Y_lk = Y_kl^T` mirrored. Then `D = Z Y Z^T`, symmetrised. `O(n^3)` flops
/// (`n^3` for the substitution, `8 n^3` for the two transformations). The solve is backward
/// stable in the sense of Bartels-Stewart (residual `O(n eps ||F|| ||D||)`); the forward error
/// grows with `1 / sep(F^T, -F)`, as for any method.
///
/// Returns `None` if a small system is exactly singular (`lambda_i + lambda_j = 0` to working
/// precision) or the result is not finite.
pub fn lyapunov_schur(schur: &RealSchur, c: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let (t, z) = (&schur.t, &schur.z);
    let n = t.nrows();
    // A balanced form (`F = T Fb T^-1`): `Fb^T Db + Db Fb = T C T` with `D = T^-1 Db T^-1`.
    let scale = |i: usize| if schur.scale.is_empty() { 1.0 } else { schur.scale[i] };
    let cb = Mat::from_fn(n, n, |i, j| scale(i) * c[(i, j)] * scale(j));
    let g = z.transpose() * (&cb * z);
    let mut y = Mat::<f64>::zeros(n, n);
    let nb = schur.blocks.len();
    for bk in 0..nb {
        let (k0, p) = (schur.blocks[bk], schur.block_len(bk));
        for bl in bk..nb {
            let (l0, q) = (schur.blocks[bl], schur.block_len(bl));
            // Right-hand side, column-major p x q.
            let mut rhs = [0.0_f64; 4];
            for jj in 0..q {
                let cidx = l0 + jj;
                for ii in 0..p {
                    let r = k0 + ii;
                    let mut v = g[(r, cidx)];
                    for i in 0..k0 {
                        v -= t[(i, r)] * y[(i, cidx)];
                    }
                    for j in 0..l0 {
                        v -= y[(r, j)] * t[(j, cidx)];
                    }
                    rhs[ii + p * jj] = v;
                }
            }
            // T_kk^T Y_kl + Y_kl T_ll = rhs, the core's smallest Sylvester solve.
            let block = |k0: usize, p: usize| {
                let mut b = [[0.0_f64; 2]; 2];
                for (a, row) in b.iter_mut().enumerate().take(p) {
                    for (c, v) in row.iter_mut().enumerate().take(p) {
                        *v = t[(k0 + a, k0 + c)];
                    }
                }
                b
            };
            let mut cb = [[0.0_f64; 2]; 2];
            for jj in 0..q {
                for ii in 0..p {
                    cb[ii][jj] = rhs[ii + p * jj];
                }
            }
            let sol = block_sylvester(&block(k0, p), p, &block(l0, q), q, &cb)?;
            for jj in 0..q {
                for ii in 0..p {
                    let v = sol[ii][jj];
                    y[(k0 + ii, l0 + jj)] = v;
                    y[(l0 + jj, k0 + ii)] = v;
                }
            }
        }
    }
    let db = z * (&y * z.transpose());
    let mut d = Mat::from_fn(n, n, |i, j| db[(i, j)] / (scale(i) * scale(j)));
    symmetrise(&mut d);
    all_finite(d.as_ref()).then_some(d)
}

/// Solves the Lyapunov equation `F^T D + D F = C` (`C` symmetric) for symmetric `D` by
/// [`real_schur_balanced`] and [`lyapunov_schur`] (Bartels-Stewart, `O(n^3)`). Returns `None`
/// if the Schur iteration fails, `F^T` and `-F` share an eigenvalue (to working precision), or
/// the result is not finite.
pub fn solve_lyapunov_dyn(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Option<Mat<f64>> {
    lyapunov_schur(&real_schur_balanced(f)?, c)
}

/// Solves the continuous-time algebraic Riccati equation `A^T X + X A - X S X + Q = 0` for its
/// symmetric stabilising solution, for any dimension `n`.
///
/// `S` may be indefinite (H-infinity). The algorithm is described in the
/// [module documentation](self): balanced Hamiltonian, stable invariant subspace by the matrix
/// sign function and least squares (falling back to faer's eigendecomposition, an orthonormal
/// basis and `X = X2 X1^-1` by pivoted LU), symmetrisation, and up to
/// [`DynOptions::max_refinement_steps`] guarded Newton-Kleinman steps. A solution is returned only
/// after it has been verified (finite, stabilising, small residual, and `X >= 0` if required).
///
/// # Accuracy
/// Relative residual near round-off; forward error about `cond(CARE) * eps` (measured
/// `<= 1e-12` on the CAREX examples 1.3, 1.4, 1.5, 1.6 and 2.9, with both subspace methods).
///
/// # Errors
/// * [`DynRiccatiError::Empty`], [`DynRiccatiError::NotSquare`],
///   [`DynRiccatiError::ShapeMismatch`]: bad shapes.
/// * [`DynRiccatiError::NonFinite`], [`DynRiccatiError::MagnitudeOutOfRange`]: bad entries.
/// * [`DynRiccatiError::NotSymmetric`]: `S` or `Q` not symmetric.
/// * [`DynRiccatiError::NotConverged`]: faer's eigenvalue iteration failed.
/// * [`DynRiccatiError::ImaginaryAxisEigenvalue`], [`DynRiccatiError::WrongStableCount`]:
///   no stabilising solution (e.g. not stabilisable/detectable, or `rho <= rho*`).
/// * [`DynRiccatiError::X1Singular`]: the stable subspace is not a graph subspace.
/// * [`DynRiccatiError::NonFiniteResult`], [`DynRiccatiError::NotStabilising`],
///   [`DynRiccatiError::ResidualTooLarge`], [`DynRiccatiError::NotPositiveSemidefinite`]:
///   the verification of the computed `X` failed.
///
/// # Example
/// ```
/// use faer::mat;
/// use imm_sim::riccati_dyn::{DynOptions, lqr_quadratic_dyn, solve_care_dyn};
/// // Double integrator, B = [0; 1], R = 1, Q = I.
/// let a = mat![[0.0, 1.0], [0.0, 0.0]];
/// let b = mat![[0.0], [1.0]];
/// let s = lqr_quadratic_dyn(b.as_ref(), mat![[1.0]].as_ref())?;
/// let q = mat![[1.0, 0.0], [0.0, 1.0]];
/// let sol = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default())?;
/// let x12 = sol.x[(0, 1)];
/// assert!((x12 - 1.0).abs() < 1e-12);
/// assert!(sol.diagnostics.max_closed_loop_real < 0.0);
/// # Ok::<(), imm_sim::riccati_dyn::DynRiccatiError>(())
/// ```
pub fn solve_care_dyn(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    opts: &DynOptions,
) -> Result<DynSolution, DynRiccatiError> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(DynRiccatiError::NotSquare {
            which: Operand::A,
            rows: a.nrows(),
            cols: a.ncols(),
        });
    }
    if n == 0 {
        return Err(DynRiccatiError::Empty);
    }
    check_shape(s, Operand::S, n, n)?;
    check_shape(q, Operand::Q, n, n)?;
    check_entries(a, Operand::A)?;
    check_entries(s, Operand::S)?;
    check_entries(q, Operand::Q)?;
    let s = symmetric_part(s, Operand::S, opts.symmetry_rtol)?;
    let q = symmetric_part(q, Operand::Q, opts.symmetry_rtol)?;
    let (s, q) = (s.as_ref(), q.as_ref());

    // Balancing D (powers of two, exact) and the balanced data.
    let d = if opts.balance { symplectic_scaling(a, s, q) } else { vec![1.0; n] };
    let ab = Mat::from_fn(n, n, |i, j| d[i] * a[(i, j)] / d[j]);
    let sb = Mat::from_fn(n, n, |i, j| d[i] * s[(i, j)] * d[j]);
    let qb = Mat::from_fn(n, n, |i, j| q[(i, j)] / (d[i] * d[j]));
    let m = 2 * n;
    let h = Mat::from_fn(m, m, |i, j| match (i < n, j < n) {
        (true, true) => ab[(i, j)],
        (true, false) => -sb[(i, j - n)],
        (false, true) => -qb[(i - n, j)],
        (false, false) => -ab[(j - n, i - n)],
    });
    let h_norm = fro_norm(h.as_ref());

    if opts.sign_function {
        if let Some(sol) = solve_by_sign(a, s, q, &d, h.as_ref(), h_norm, opts) {
            return Ok(sol);
        }
    }

    let eig = h.eigen().map_err(|_| DynRiccatiError::NotConverged)?;
    let lam = eig.S().column_vector();
    let vecs = eig.U();
    let mut margin = f64::INFINITY;
    let mut stable = 0_usize;
    for k in 0..m {
        let re = lam[k].re;
        if !re.is_finite() || !lam[k].im.is_finite() {
            return Err(DynRiccatiError::NotConverged);
        }
        margin = margin.min(re.abs());
        if re < 0.0 {
            stable += 1;
        }
    }
    let rel_margin = if h_norm > 0.0 { margin / h_norm } else { 0.0 };
    if margin <= opts.imag_axis_rtol * h_norm {
        return Err(DynRiccatiError::ImaginaryAxisEigenvalue { rel_margin });
    }
    if stable != n {
        return Err(DynRiccatiError::WrongStableCount { stable, expected: n });
    }
    // Real basis of the stable subspace: faer stores a complex pair as u_j = re + i im and
    // u_{j+1} = conj(u_j) with exactly conjugate eigenvalues, so Im > 0 contributes (Re u, Im u),
    // Im == 0 contributes Re u and Im < 0 nothing.
    let mut basis = Mat::<f64>::zeros(m, n);
    let mut col = 0_usize;
    for k in 0..m {
        if lam[k].re >= 0.0 {
            continue;
        }
        let im = lam[k].im;
        if im < 0.0 {
            continue;
        }
        if col + usize::from(im > 0.0) >= n {
            return Err(DynRiccatiError::WrongStableCount { stable, expected: n });
        }
        for i in 0..m {
            basis[(i, col)] = vecs[(i, k)].re;
        }
        col += 1;
        if im > 0.0 {
            for i in 0..m {
                basis[(i, col)] = vecs[(i, k)].im;
            }
            col += 1;
        }
    }
    if col != n || !all_finite(basis.as_ref()) {
        return Err(DynRiccatiError::WrongStableCount { stable: col, expected: n });
    }
    let qf = basis.qr().compute_thin_Q();
    let u1 = qf.as_ref().subrows(0, n);
    let u2 = qf.as_ref().subrows(n, n);
    let lu = u1.partial_piv_lu();
    let u1_inv = lu.inverse();
    let rcond = if all_finite(u1_inv.as_ref()) {
        let p = norm1(u1) * norm1(u1_inv.as_ref());
        if p > 0.0 && p.is_finite() { 1.0 / p } else { 0.0 }
    } else {
        0.0
    };
    if rcond.is_nan() || rcond < opts.min_rcond {
        return Err(DynRiccatiError::X1Singular { rcond });
    }
    // X' = U2 U1^-1  <=>  U1^T X'^T = U2^T.
    let xt = lu.solve_transpose(u2.transpose());
    let mut x = Mat::from_fn(n, n, |i, j| d[i] * xt[(j, i)] * d[j]);
    symmetrise(&mut x);
    if !all_finite(x.as_ref()) {
        return Err(DynRiccatiError::NonFiniteResult);
    }

    refine_and_verify(a, s, q, x, rcond, rel_margin, SubspaceMethod::Eigenvectors, opts)
}

/// `rcond_1(U1)` of the orthonormal basis `[U1; U2] = [I; X'] R^-1` of a graph subspace, `X'`
/// symmetric: `U1 = R^-1` with `R^T R = I + X'^2` (Cholesky), so
/// `rcond_1(U1) = 1 / (||R||_1 ||R^-1||_1)`. `None` if the Cholesky factorisation fails.
fn graph_basis_rcond(xb: MatRef<'_, f64>) -> Option<f64> {
    let n = xb.nrows();
    let mut g = xb.transpose() * xb;
    for i in 0..n {
        g[(i, i)] += 1.0;
    }
    let llt = g.llt(Side::Lower).ok()?;
    let l = llt.L();
    let mut li = Mat::<f64>::identity(n, n);
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, li.as_mut(), faer::Par::Seq);
    // ||R||_1 = ||L^T||_1 = ||L||_inf, and likewise for the inverse.
    let norm_inf = |m: MatRef<'_, f64>| {
        (0..n).map(|i| (0..n).map(|j| m[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max)
    };
    let p = norm_inf(l) * norm_inf(li.as_ref());
    (p.is_finite() && p > 0.0).then(|| 1.0 / p)
}

/// Step 3-4 by the matrix sign function ([`sign_subspace`]) on the balanced Hamiltonian `h`,
/// then the shared refinement and verification. `None` if any of it fails (the caller then runs
/// the eigenvector method, which also classifies the failure), including an imaginary-axis
/// margin below [`DynOptions::imag_axis_rtol`]: the Hamiltonian's eigenvalues are those of the
/// closed loop `A - S X` and their negatives, so the margin is `-max Re lambda(A - S X) / ||H||_F`.
fn solve_by_sign(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    d: &[f64],
    h: MatRef<'_, f64>,
    h_norm: f64,
    opts: &DynOptions,
) -> Option<DynSolution> {
    let n = a.nrows();
    let m = 2 * n;
    let mut hcol = Vec::with_capacity(m * m);
    for j in 0..m {
        for i in 0..m {
            hcol.push(h[(i, j)]);
        }
    }
    let xb = sign_subspace(&hcol, n)?;
    let rcond = graph_basis_rcond(xb.as_ref())?;
    if !(rcond >= opts.min_rcond) {
        return None;
    }
    let x = Mat::from_fn(n, n, |i, j| d[i] * xb[(i, j)] * d[j]);
    if !all_finite(x.as_ref()) {
        return None;
    }
    let mut sol =
        refine_and_verify(a, s, q, x, rcond, 0.0, SubspaceMethod::SignFunction, opts).ok()?;
    let margin = if h_norm > 0.0 { -sol.diagnostics.max_closed_loop_real / h_norm } else { 0.0 };
    if !(margin > opts.imag_axis_rtol) {
        return None;
    }
    sol.diagnostics.imag_axis_margin = margin;
    Some(sol)
}

/// Refinement and verification shared by both subspace methods: guarded Newton-Kleinman steps
/// from `x` (symmetric, unbalanced), then the checks of step 6 of the module documentation.
#[allow(clippy::too_many_arguments)]
fn refine_and_verify(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    mut x: Mat<f64>,
    rcond: f64,
    rel_margin: f64,
    method: SubspaceMethod,
    opts: &DynOptions,
) -> Result<DynSolution, DynRiccatiError> {
    // Guarded Newton-Kleinman refinement. The real Schur form of the closed loop A - S X is
    // computed once per accepted X: it solves the next step's Lyapunov equation and, for the
    // final X, gives the closed-loop eigenvalues for the verification.
    let (mut r, denom) = residual(a, s, q, x.as_ref());
    let mut rel = rel_of(&r, denom);
    let rel_unrefined = rel;
    let mut steps = 0_usize;
    let mut acl = a - s * &x;
    let mut schur = real_schur_balanced(acl.as_ref());
    for _ in 0..opts.max_refinement_steps {
        if !rel.is_finite() || rel <= REFINED_ENOUGH {
            break;
        }
        let Some(sch) = schur.as_ref() else {
            break;
        };
        let neg_r = -&r;
        let Some(dx) = lyapunov_schur(sch, neg_r.as_ref()) else {
            break;
        };
        let xn = &x + &dx;
        let (rn, dn) = residual(a, s, q, xn.as_ref());
        let reln = rel_of(&rn, dn);
        if reln.is_finite() && fro_norm(rn.as_ref()) < fro_norm(r.as_ref()) {
            x = xn;
            r = rn;
            rel = reln;
            steps += 1;
            acl = a - s * &x;
            schur = real_schur_balanced(acl.as_ref());
        } else {
            break;
        }
    }

    // Verification.
    if !all_finite(x.as_ref()) {
        return Err(DynRiccatiError::NonFiniteResult);
    }
    let cl = match &schur {
        Some(sch) => sch.eigenvalues(),
        None => acl.eigenvalues().map_err(|_| DynRiccatiError::NotConverged)?,
    };
    let max_real = cl.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    if max_real.is_nan() || max_real >= 0.0 {
        return Err(DynRiccatiError::NotStabilising { max_real });
    }
    if rel.is_nan() || rel > opts.residual_tol {
        return Err(DynRiccatiError::ResidualTooLarge { rel_residual: rel });
    }
    let ev = x.self_adjoint_eigenvalues(Side::Lower).map_err(|_| DynRiccatiError::NotConverged)?;
    let min_eig = ev.iter().copied().fold(f64::INFINITY, f64::min);
    let max_abs_eig = ev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    if opts.require_psd && min_eig < -opts.psd_rtol * max_abs_eig && is_psd(q, opts.psd_rtol)? {
        return Err(DynRiccatiError::NotPositiveSemidefinite { min_eig });
    }
    Ok(DynSolution {
        x,
        diagnostics: DynDiagnostics {
            rel_residual: rel,
            min_eig_x: min_eig,
            max_closed_loop_real: max_real,
            closed_loop_eigenvalues: cl,
            rcond_x1: rcond,
            imag_axis_margin: rel_margin,
            refinement_steps: steps,
            rel_residual_unrefined: rel_unrefined,
            method,
        },
        closed_loop_schur: schur,
    })
}

/// Forms the LQR quadratic term `S = B R^-1 B^T` (`n x n`, symmetric, `>= 0`).
///
/// `R` (`m x m`) must be symmetric within [`SYMMETRY_RTOL`] and positive definite (checked by a
/// Cholesky factorisation); the result is computed as `W^T W` with `W = L^-1 B^T`, so it is
/// symmetric positive semidefinite to round-off.
///
/// # Errors
/// [`DynRiccatiError::NotSquare`] / [`DynRiccatiError::ShapeMismatch`] for bad shapes,
/// [`DynRiccatiError::NonFinite`] / [`DynRiccatiError::MagnitudeOutOfRange`] for bad entries,
/// [`DynRiccatiError::NotSymmetric`] and [`DynRiccatiError::NotPositiveDefinite`] for a bad `R`.
pub fn lqr_quadratic_dyn(
    b: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
) -> Result<Mat<f64>, DynRiccatiError> {
    let mi = b.ncols();
    if r.nrows() != r.ncols() {
        return Err(DynRiccatiError::NotSquare {
            which: Operand::R,
            rows: r.nrows(),
            cols: r.ncols(),
        });
    }
    check_shape(r, Operand::R, mi, mi)?;
    check_entries(b, Operand::B)?;
    check_entries(r, Operand::R)?;
    let r = symmetric_part(r, Operand::R, SYMMETRY_RTOL)?;
    let llt = r
        .llt(Side::Lower)
        .map_err(|_| DynRiccatiError::NotPositiveDefinite { which: Operand::R })?;
    let mut w = b.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        llt.L(),
        w.as_mut(),
        faer::Par::Seq,
    );
    let mut s = w.transpose() * &w;
    symmetrise(&mut s);
    if !all_finite(s.as_ref()) {
        return Err(DynRiccatiError::NonFinite { which: Operand::R });
    }
    Ok(s)
}

/// Forms the paper's H-infinity quadratic term (eq. 25) `S = (2/r) B B^T - rho^-2 N N^T`.
///
/// `B` is `n x m`, `N` is `n x p`; `r > 0` and `rho > 0` must be finite. `S` is symmetric and in
/// general indefinite.
///
/// # Errors
/// [`DynRiccatiError::InvalidParameter`] for a bad `r` or `rho`,
/// [`DynRiccatiError::ShapeMismatch`] if `N` has a different number of rows than `B`,
/// [`DynRiccatiError::NonFinite`] / [`DynRiccatiError::MagnitudeOutOfRange`] for bad entries.
pub fn hinf_quadratic_dyn(
    b: MatRef<'_, f64>,
    r: f64,
    rho: f64,
    n: MatRef<'_, f64>,
) -> Result<Mat<f64>, DynRiccatiError> {
    if !(r.is_finite() && r > 0.0 && rho.is_finite() && rho > 0.0) {
        return Err(DynRiccatiError::InvalidParameter);
    }
    check_shape(n, Operand::N, b.nrows(), n.ncols())?;
    check_entries(b, Operand::B)?;
    check_entries(n, Operand::N)?;
    let bb = b * b.transpose();
    let nn = n * n.transpose();
    let c1 = 2.0 / r;
    let c2 = 1.0 / (rho * rho);
    let mut s = Mat::from_fn(b.nrows(), b.nrows(), |i, j| c1 * bb[(i, j)] - c2 * nn[(i, j)]);
    symmetrise(&mut s);
    if !all_finite(s.as_ref()) {
        return Err(DynRiccatiError::InvalidParameter);
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    /// Lyapunov solves of a well-conditioned 3x3 problem agree to near round-off.
    const LYAP_TOL: f64 = 1e-12;

    #[test]
    fn vech_index_is_a_bijection() {
        for n in 1..7 {
            let mut seen = vec![false; n * (n + 1) / 2];
            for i in 0..n {
                for j in i..n {
                    let k = vech_index(i, j, n);
                    assert!(!seen[k]);
                    seen[k] = true;
                    assert_eq!(k, vech_index(j, i, n));
                }
            }
            assert!(seen.iter().all(|&b| b));
        }
    }

    /// Bartels-Stewart agrees with the exact Kronecker oracle to `LYAP_RANDOM_TOL` (relative,
    /// Frobenius) on random stable matrices with `sep` bounded away from zero: both solve the
    /// same equation backward stably, so they differ by about `n eps / sep`.
    const LYAP_RANDOM_TOL: f64 = 1e-11;

    /// `||Z T Z^T - F|| <= SCHUR_TOL ||F||` and `||Z^T Z - I|| <= SCHUR_TOL`: backward stability
    /// of the Schur form (`O(n eps)`, `n <= 40` here).
    const SCHUR_TOL: f64 = 1e-13;

    /// Simple eigenvalues of two backward-stable Schur forms agree to `cond(lambda) * n eps`;
    /// `1e-8` (relative to `||F||`) allows condition numbers up to about `1e6`.
    const EIG_SIMPLE_TOL: f64 = 1e-8;

    /// A triple (defective) eigenvalue moves by about `eps^(1/3) = 6e-6` under rounding.
    const EIG_TRIPLE_TOL: f64 = 1e-4;

    /// Deterministic xorshift generator of uniform numbers in `[-1, 1)`.
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed | 1;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1_u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    /// A random matrix shifted to be stable (`max Re lambda <= -margin`), with complex pairs.
    fn random_stable(n: usize, seed: u64, margin: f64) -> Mat<f64> {
        let mut next = uniform(seed);
        let mut f = Mat::from_fn(n, n, |_, _| 2.0 * next());
        let max_re = f.eigenvalues().expect("eig").iter().map(|z| z.re).fold(f64::MIN, f64::max);
        for i in 0..n {
            f[(i, i)] -= max_re + margin;
        }
        f
    }

    fn random_symmetric(n: usize, seed: u64) -> Mat<f64> {
        let mut next = uniform(seed);
        let c = Mat::from_fn(n, n, |_, _| next());
        &c + c.transpose()
    }

    fn check_schur(f: MatRef<'_, f64>, eig_tol: f64) -> RealSchur {
        let n = f.nrows();
        let sch = real_schur(f).expect("schur converges");
        let back = &sch.z * &sch.t * sch.z.transpose();
        let scale = f.norm_l2().max(f64::MIN_POSITIVE);
        assert!((&back - f).norm_l2() <= SCHUR_TOL * scale, "backward error");
        let ortho = sch.z.transpose() * &sch.z - Mat::<f64>::identity(n, n);
        assert!(ortho.norm_l2() <= SCHUR_TOL, "Z orthogonal");
        // Quasi-triangular: zero below the block diagonal, 2 x 2 blocks only for complex pairs.
        let mut k = 0;
        for (b, &start) in sch.blocks.iter().enumerate() {
            assert_eq!(start, k);
            let len = sch.block_len(b);
            assert!(len == 1 || len == 2);
            k += len;
        }
        assert_eq!(k, n);
        for j in 0..n {
            for i in j + 1..n {
                let in_block = i == j + 1
                    && sch.blocks.contains(&j)
                    && sch.block_len(sch.blocks.iter().position(|&b| b == j).expect("block")) == 2;
                if !in_block {
                    assert_eq!(sch.t[(i, j)], 0.0);
                }
            }
        }
        // Eigenvalues agree with faer's (as sorted multisets).
        let key = |z: &c64| (z.re, z.im);
        let mut ours: Vec<(f64, f64)> = sch.eigenvalues().iter().map(key).collect();
        let mut theirs: Vec<(f64, f64)> = f.eigenvalues().expect("eig").iter().map(key).collect();
        let cmp = |a: &(f64, f64), b: &(f64, f64)| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1));
        ours.sort_by(cmp);
        theirs.sort_by(cmp);
        for (u, v) in ours.iter().zip(&theirs) {
            let d = ((u.0 - v.0).powi(2) + (u.1 - v.1).powi(2)).sqrt();
            assert!(d <= eig_tol * scale, "eigenvalues {u:?} vs {v:?}");
        }
        sch
    }

    #[test]
    fn real_schur_is_a_backward_stable_quasi_triangular_form() {
        let mut pairs = 0;
        for n in [1, 2, 3, 4, 5, 8, 13, 16, 25, 40] {
            for seed in 1..4_u64 {
                let mut next = uniform(seed * 977 + n as u64);
                let f = Mat::from_fn(n, n, |_, _| next());
                let sch = check_schur(f.as_ref(), EIG_SIMPLE_TOL);
                pairs += n - sch.blocks.len();
            }
        }
        // Random real matrices have about sqrt(n) complex pairs each.
        assert!(pairs > 20, "the random set must exercise 2 x 2 blocks ({pairs})");
        // Special structure: zero, diagonal, a rotation (pure imaginary pair), a Jordan block,
        // a companion matrix with a repeated root, and badly scaled entries.
        check_schur(Mat::<f64>::zeros(3, 3).as_ref(), EIG_SIMPLE_TOL);
        check_schur(
            mat![[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 3.0]].as_ref(),
            EIG_SIMPLE_TOL,
        );
        let rot = check_schur(mat![[0.0, 1.0], [-1.0, 0.0]].as_ref(), EIG_SIMPLE_TOL);
        assert_eq!(rot.blocks, vec![0]);
        check_schur(
            mat![[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]].as_ref(),
            EIG_TRIPLE_TOL,
        );
        check_schur(
            mat![[0.0, 0.0, -1.0], [1.0, 0.0, -3.0], [0.0, 1.0, -3.0]].as_ref(),
            EIG_TRIPLE_TOL,
        );
        check_schur(
            mat![[1e6, 1e-3, 2.0], [1e3, -1e-2, 5e4], [0.0, 1e-6, 7.0]].as_ref(),
            EIG_SIMPLE_TOL,
        );
    }

    #[test]
    fn real_schur_refuses_non_finite() {
        assert!(real_schur(mat![[1.0, f64::NAN], [0.0, 1.0]].as_ref()).is_none());
        assert!(real_schur(mat![[f64::INFINITY]].as_ref()).is_none());
    }

    #[test]
    fn lyapunov_schur_agrees_with_kronecker_oracle() {
        let f = mat![[-1.0, 2.0, 0.0], [0.0, -3.0, 1.0], [0.5, 0.0, -2.0]];
        let c = mat![[1.0, 0.2, 0.0], [0.2, 2.0, 0.3], [0.0, 0.3, 1.5]];
        let dk = lyapunov_kron(f.as_ref(), c.as_ref());
        let ds = solve_lyapunov_dyn(f.as_ref(), c.as_ref()).expect("finite");
        let res = f.transpose() * &ds + &ds * &f - &c;
        assert!(res.norm_l2() < LYAP_TOL * c.norm_l2());
        assert!((&dk - &ds).norm_l2() < LYAP_TOL * dk.norm_l2());
        let mut pairs = 0;
        for n in [1, 2, 3, 5, 8, 12, 16, 20] {
            for seed in 1..6_u64 {
                let f = random_stable(n, seed * 31 + n as u64, 0.1);
                let c = random_symmetric(n, seed * 57 + n as u64);
                let sch = real_schur(f.as_ref()).expect("schur");
                pairs +=
                    sch.blocks.iter().enumerate().filter(|(b, _)| sch.block_len(*b) == 2).count();
                let ds = lyapunov_schur(&sch, c.as_ref()).expect("finite");
                let dk = lyapunov_kron(f.as_ref(), c.as_ref());
                let err = (&ds - &dk).norm_l2() / dk.norm_l2();
                assert!(err <= LYAP_RANDOM_TOL, "n = {n}, seed {seed}: {err:e}");
                let res = f.transpose() * &ds + &ds * &f - &c;
                let scale = 2.0 * f.norm_l2() * ds.norm_l2() + c.norm_l2();
                assert!(res.norm_l2() <= LYAP_RANDOM_TOL * scale, "n = {n}: residual");
                assert_eq!(ds, ds.transpose().to_owned());
            }
        }
        assert!(pairs > 20, "the random set must exercise 2 x 2 blocks ({pairs})");
    }

    #[test]
    fn lyapunov_schur_refuses_singular_equation() {
        // F = diag(1, -1): lambda_1 + lambda_2 = 0, so F^T D + D F = C has no unique solution.
        let f = mat![[1.0, 0.0], [0.0, -1.0]];
        let c = mat![[1.0, 1.0], [1.0, 1.0]];
        assert!(solve_lyapunov_dyn(f.as_ref(), c.as_ref()).is_none());
    }

    #[test]
    fn scalar_lqr_matches_closed_form() {
        // a x + x a - x^2 b^2/r + q = 0 -> x = r (a + sqrt(a^2 + b^2 q / r)) / b^2
        let (a, b, r, q) = (0.7, 2.0, 3.0, 5.0);
        let s = lqr_quadratic_dyn(mat![[b]].as_ref(), mat![[r]].as_ref()).expect("S");
        let sol = solve_care_dyn(
            mat![[a]].as_ref(),
            s.as_ref(),
            mat![[q]].as_ref(),
            &DynOptions::default(),
        )
        .expect("solution");
        let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
        assert!((sol.x[(0, 0)] - exact).abs() < 1e-14 * exact);
    }

    #[test]
    fn balancing_is_powers_of_two() {
        let a = mat![[-1.0, 1e6], [1e-6, -2.0]];
        let s = mat![[1e4, 0.0], [0.0, 1e-4]];
        let q = mat![[1e-4, 0.0], [0.0, 1e4]];
        for v in symplectic_scaling(a.as_ref(), s.as_ref(), q.as_ref()) {
            assert!(v > 0.0 && v.log2().fract() == 0.0);
        }
    }

    #[test]
    fn error_display_is_informative() {
        let e = DynRiccatiError::WrongStableCount { stable: 3, expected: 4 };
        assert!(e.to_string().contains("3 stable"));
        let e = DynRiccatiError::NonFinite { which: Operand::Q };
        assert!(e.to_string().contains('Q'));
    }
}
