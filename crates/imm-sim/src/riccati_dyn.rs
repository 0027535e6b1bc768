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
//! # Algorithm (Hamiltonian eigenvector method with refinement)
//! 1. Validate: shapes, finiteness, magnitude, symmetry of `S` and `Q` (then symmetrise them).
//! 2. Form `H = [[A, -S], [-Q, -A^T]]` and balance it with a *symplectic* diagonal similarity
//!    `diag(D, D^-1)`, `D` a diagonal of powers of two (exact in floating point): a
//!    Parlett-Reinsch balancing of `|H|` without its diagonal, projected onto the symplectic
//!    structure as in Benner's method (and scipy's `solve_continuous_are`).
//! 3. Eigen-decompose the balanced `H` with faer (Hessenberg + multishift QR + eigenvectors;
//!    faer 0.24 exposes no public real Schur form). Refuse eigenvalues within
//!    [`DynOptions::imag_axis_rtol`] `* ||H||_F` of the imaginary axis and a stable count `!= n`.
//! 4. Build a real basis of the stable invariant subspace (real eigenvectors, and `Re v`, `Im v`
//!    for each complex pair), orthonormalise it with a QR factorisation to get `[U1; U2]`,
//!    estimate `rcond_1(U1)` from the explicit inverse, and form `X = U2 U1^-1` with a
//!    partially pivoted LU; undo the balancing and symmetrise.
//! 5. Guarded Newton-Kleinman (defect-correction) refinement: with `Ak = A - S Xk` solve the
//!    Lyapunov equation `Ak^T D + D Ak = -R(Xk)`, `R` the Riccati residual, and keep
//!    `X + D` only if the residual falls. The Lyapunov equation is solved exactly by a
//!    symmetric Kronecker (vech) system with faer's LU for `n <= KRON_MAX_N`, and by
//!    diagonalisation of `Ak` for larger `n` (the residual guard then protects the result).
//! 6. Verify: finite `X`, closed-loop eigenvalues of `A - S X` strictly stable, relative residual
//!    below [`DynOptions::residual_tol`], and (by default) `X >= 0` within a tolerance.
//!
//! # Accuracy
//! The relative residual is at round-off level (about `1e-16 .. 1e-14`) on well-scaled problems;
//! the forward error is bounded by roughly `cond(CARE) * eps`. On the CAREX benchmark examples the
//! measured forward errors are below `1e-12` (see the integration tests in
//! `tests/riccati_dyn.rs`), including the `n = 55` examples whose condition numbers are `1e11..1e12`.

use core::fmt;

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, MatRef, Side, c64};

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

/// Largest `n` for which the refinement's Lyapunov equation is solved by the exact symmetric
/// Kronecker system (`n(n+1)/2` unknowns, `O(n^6)` flops: about `6e9` at `n = 64`). Larger
/// problems use diagonalisation of the closed-loop matrix.
pub const KRON_MAX_N: usize = 64;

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
    /// Reciprocal 1-norm condition number of the orthonormal basis block `X1`.
    pub rcond_x1: f64,
    /// `min |Re(lambda)| / ||H||_F` over the balanced Hamiltonian's eigenvalues.
    pub imag_axis_margin: f64,
    /// Number of Newton-Kleinman refinement steps accepted (the residual fell).
    pub refinement_steps: usize,
    /// Relative residual before refinement.
    pub rel_residual_unrefined: f64,
}

/// A stabilising solution with its diagnostics.
#[derive(Clone, Debug)]
pub struct DynSolution {
    /// The symmetric stabilising solution `X`.
    pub x: Mat<f64>,
    /// How good it is.
    pub diagnostics: DynDiagnostics,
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

fn norm1(m: MatRef<'_, f64>) -> f64 {
    (0..m.ncols()).map(|j| (0..m.nrows()).map(|i| m[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max)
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
    // Parlett-Reinsch with radix 2 (EISPACK balanc, 1-norms): W <- T^-1 W T, t = diag(T).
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
    // Project onto diag(D, D^-1): D_i = 2^round((log t_{n+i} - log t_i) / 2).
    (0..n)
        .map(|i| {
            let p = f64::from(log_t[n + i] - log_t[i]) / 2.0;
            2.0_f64.powi(p.round() as i32)
        })
        .collect()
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
    let denom = q.norm_l2() + 2.0 * atx.norm_l2() + xsx.norm_l2();
    (r, denom)
}

fn rel_of(r: &Mat<f64>, denom: f64) -> f64 {
    let nr = r.norm_l2();
    if denom > 0.0 {
        nr / denom
    } else if nr == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

#[inline]
fn vech_index(i: usize, j: usize, n: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    // Upper triangle packed by rows: row i starts at sum_{k<i} (n - k) = i n - i (i - 1) / 2.
    i * n - i * i.saturating_sub(1) / 2 + j - i
}

/// Solves the Lyapunov equation `F^T D + D F = C` (`C` symmetric) for symmetric `D`.
///
/// `n <= KRON_MAX_N`: exact symmetric Kronecker system with partially pivoted LU; otherwise
/// diagonalisation `F = V diag(lambda) V^-1`, accurate when `V` is well conditioned. Returns
/// `None` when the result is not finite.
pub(crate) fn lyapunov_sym(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let n = f.nrows();
    let mut d = if n <= KRON_MAX_N { lyapunov_kron(f, c) } else { lyapunov_eig(f, c)? };
    symmetrise(&mut d);
    all_finite(d.as_ref()).then_some(d)
}

pub(crate) fn lyapunov_kron(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Mat<f64> {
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

fn lyapunov_eig(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let n = f.nrows();
    let eig = f.eigen().ok()?;
    let v = eig.U();
    let lam = eig.S().column_vector();
    let cc = Mat::from_fn(n, n, |i, j| c64::new(c[(i, j)], 0.0));
    // F^T = V^-T L V^T. With D = V^-T Y V^-1:  L Y + Y L = V^T C V.
    let g = v.transpose() * (&cc * v);
    let y = Mat::from_fn(n, n, |i, j| g[(i, j)] / (lam[i] + lam[j]));
    let vinv = v.partial_piv_lu().inverse();
    let d = vinv.transpose() * (&y * &vinv);
    Some(Mat::from_fn(n, n, |i, j| d[(i, j)].re))
}

/// Solves the continuous-time algebraic Riccati equation `A^T X + X A - X S X + Q = 0` for its
/// symmetric stabilising solution, for any dimension `n`.
///
/// `S` may be indefinite (H-infinity). The algorithm is described in the
/// [module documentation](self): balanced Hamiltonian, faer eigendecomposition, orthonormal basis
/// of the stable invariant subspace, `X = X2 X1^-1` by pivoted LU, symmetrisation, and up to
/// [`DynOptions::max_refinement_steps`] guarded Newton-Kleinman steps. A solution is returned only
/// after it has been verified (finite, stabilising, small residual, and `X >= 0` if required).
///
/// # Accuracy
/// Relative residual near round-off; forward error about `cond(CARE) * eps` (measured
/// `<= 1e-12` on the CAREX examples 1.3, 1.4, 1.5, 1.6 and 2.9).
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
    let h_norm = h.norm_l2();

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

    // Guarded Newton-Kleinman refinement.
    let (mut r, denom) = residual(a, s, q, x.as_ref());
    let mut rel = rel_of(&r, denom);
    let rel_unrefined = rel;
    let mut steps = 0_usize;
    for _ in 0..opts.max_refinement_steps {
        if !rel.is_finite() || rel <= REFINED_ENOUGH {
            break;
        }
        let acl = a - s * &x;
        let neg_r = -&r;
        let Some(dx) = lyapunov_sym(acl.as_ref(), neg_r.as_ref()) else {
            break;
        };
        let xn = &x + &dx;
        let (rn, dn) = residual(a, s, q, xn.as_ref());
        let reln = rel_of(&rn, dn);
        if reln.is_finite() && rn.norm_l2() < r.norm_l2() {
            x = xn;
            r = rn;
            rel = reln;
            steps += 1;
        } else {
            break;
        }
    }

    // Verification.
    if !all_finite(x.as_ref()) {
        return Err(DynRiccatiError::NonFiniteResult);
    }
    let acl = a - s * &x;
    let cl = acl.eigenvalues().map_err(|_| DynRiccatiError::NotConverged)?;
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
        },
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

    #[test]
    fn lyapunov_kron_and_eig_agree() {
        let f = mat![[-1.0, 2.0, 0.0], [0.0, -3.0, 1.0], [0.5, 0.0, -2.0]];
        let c = mat![[1.0, 0.2, 0.0], [0.2, 2.0, 0.3], [0.0, 0.3, 1.5]];
        let dk = lyapunov_kron(f.as_ref(), c.as_ref());
        let de = lyapunov_eig(f.as_ref(), c.as_ref()).expect("finite");
        let res = f.transpose() * &dk + &dk * &f - &c;
        assert!(res.norm_l2() < LYAP_TOL * c.norm_l2());
        assert!((&dk - &de).norm_l2() < LYAP_TOL * dk.norm_l2());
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
