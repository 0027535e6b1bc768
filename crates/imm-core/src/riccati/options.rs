//! Options, diagnostics and the solution type of the Riccati solver.

use crate::scalar::{Real, c};
use nalgebra::{Complex, SMatrix};

/// Tuning and acceptance thresholds of [`solve_care`](super::solve_care) and
/// [`refine_care`](super::refine_care).
///
/// The [`Default`] values scale with the machine epsilon `eps` of `T`
/// (`f64`: 2.2e-16, `f32`: 1.19e-7):
///
/// | field | default | meaning |
/// |---|---|---|
/// | `max_refinement_steps` | 2 | guarded Newton-Kleinman steps after the eigenvector solution (and the maximum number of Newton steps of a warm start) |
/// | `require_positive_definite` | false | reject an `X` whose smallest eigenvalue is not > 0 |
/// | `symmetry_tol` | `100 eps` | `max|M - M^T| <= tol * max|M|` for Q, S and X0 |
/// | `imag_axis_tol` | `10 eps` | eigenvalue `l` of the balanced Hamiltonian `H` counts as imaginary when `|Re l| <= tol * ||H||_1` |
/// | `residual_tol` | `sqrt(eps)` (1.5e-8 / 3.5e-4) | largest accepted relative residual (see [`Diagnostics::residual`]) |
/// | `refine_tol` | `100 eps` | Newton stops when `||dX||_F <= tol ||X||_F` |
/// | `max_schur_iterations` | 480 | total budget of QR sweeps per Schur decomposition (30 per eigenvalue at 2N = 16) |
/// | `closed_loop_eigenvalues` | true | compute the eigenvalues of `A - S X` even when a Lyapunov certificate already proves it Hurwitz (warm start; see [`Diagnostics::stable_eigenvalues`]) |
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options<T> {
    /// Maximum number of guarded Newton-Kleinman refinement steps (a step is kept only if it
    /// lowers the residual). For `refine_care` at least one step is always attempted.
    pub max_refinement_steps: u8,
    /// Require `X > 0` (the paper's Assumption 2); otherwise `X` is only required to be the
    /// stabilising solution.
    pub require_positive_definite: bool,
    /// Relative symmetry tolerance for `Q`, `S` and `X0`.
    pub symmetry_tol: T,
    /// Relative distance from the imaginary axis below which a Hamiltonian eigenvalue is
    /// treated as imaginary.
    pub imag_axis_tol: T,
    /// Largest accepted relative residual.
    pub residual_tol: T,
    /// Relative size of a Newton correction below which refinement stops.
    pub refine_tol: T,
    /// Budget of Francis QR sweeps per Schur decomposition.
    pub max_schur_iterations: u16,
    /// With `false`, a warm start ([`refine_care`](super::refine_care)) whose closed loop is
    /// proven Hurwitz by the Lyapunov certificate skips the eigenvalue computation of
    /// `A - S X` (about a quarter of its cost at `N = 4`): the diagnostics then carry the
    /// certified upper bound on the real parts instead (see [`Diagnostics`]). A cold solve
    /// has the Hamiltonian's eigenvalues and is not affected.
    pub closed_loop_eigenvalues: bool,
}

impl<T: Real> Default for Options<T> {
    fn default() -> Self {
        Self {
            max_refinement_steps: 2,
            require_positive_definite: false,
            symmetry_tol: T::EPSILON * c(100.0),
            imag_axis_tol: T::EPSILON * c(10.0),
            residual_tol: T::EPSILON.sqrt(),
            refine_tol: T::EPSILON * c(100.0),
            max_schur_iterations: 480,
            closed_loop_eigenvalues: true,
        }
    }
}

impl<T: Real> Options<T> {
    /// `true` if every tolerance is finite and >= 0 and the Schur budget is > 0.
    pub(crate) fn valid(&self) -> bool {
        // `&` rather than `&&`: checked on every solve, without a branch per field.
        let ok = |v: T| v.finite() & (v >= T::zero());
        ok(self.symmetry_tol)
            & ok(self.imag_axis_tol)
            & ok(self.residual_tol)
            & ok(self.refine_tol)
            & (self.max_schur_iterations > 0)
    }
}

/// What the solver measured about the `X` it returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diagnostics<T, const N: usize> {
    /// Relative residual `||A^T X + X A - X S X + Q||_F / (||Q||_F + 2 ||A^T X||_F + ||X S X||_F)`
    /// of the returned `X`, on the caller's (unbalanced) data. Small residual does not imply small
    /// forward error on ill-conditioned problems.
    pub residual: T,
    /// Smallest eigenvalue of `X`.
    pub min_eig_x: T,
    /// Largest real part of the eigenvalues of `A - S X` (< 0: the closed loop is stable), taken
    /// from [`Self::stable_eigenvalues`]; for a warm start with
    /// `Options::closed_loop_eigenvalues = false` whose Lyapunov certificate holds, an upper
    /// bound on it instead, `-(1 - e) / (2 ||P||_F)` (`P` of the certificate and `e >= ||E||_F`
    /// for `E = (A - S X)^T P + P (A - S X) + I`, see the module documentation), also `< 0`.
    pub max_re_closed_loop: T,
    /// Reciprocal 1-norm condition number of `X1` (columns of the basis normalised to unit
    /// length). `refine_care` without fallback has no `X1` and reports 1.
    pub rcond_x1: T,
    /// Newton-Kleinman steps that were kept.
    pub refinement_steps: u8,
    /// The `N` stable eigenvalues: those of the Hamiltonian for a cold solve whose Hurwitz test
    /// was the Lyapunov certificate, otherwise (and for a warm start) those of `A - S X` (equal
    /// in exact arithmetic). Complex pairs are adjacent, positive imaginary part first. NaN
    /// when not computed (warm start with `Options::closed_loop_eigenvalues = false`).
    pub stable_eigenvalues: [Complex<T>; N],
}

/// A verified stabilising solution `X` with its diagnostics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solution<T, const N: usize> {
    /// The symmetric stabilising solution.
    pub x: SMatrix<T, N, N>,
    /// What was measured about it.
    pub diagnostics: Diagnostics<T, N>,
}

/// A bracket of the minimal attenuation level: `lo` is infeasible, `hi` is feasible.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RhoBracket<T> {
    /// Largest tried `rho` without a stabilising `X >= 0`.
    pub lo: T,
    /// Smallest tried `rho` with a stabilising `X >= 0` (use this one).
    pub hi: T,
}
