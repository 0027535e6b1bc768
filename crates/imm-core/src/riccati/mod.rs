//! The fixed-size Hamiltonian-eigenvector solver of the continuous algebraic Riccati equation
//!
//! ```text
//! A^T X + X A - X S X + Q = 0,      Q = Q^T >= 0,   S = S^T (possibly indefinite),
//! ```
//!
//! for the stabilising solution `X` (`A - S X` Hurwitz), as needed by eq. (25) of the paper
//! (`S = (2/r) B B^T - rho^-2 N N^T`, see [`hinf_quadratic`]) and by LQR (`S = B R^-1 B^T`, see
//! [`lqr_quadratic`]). `N = 1..=`[`MAX_N`], `f32` or `f64`, no allocation, no panic.
//!
//! # Algorithm ([`solve_care`], cold start)
//! 1. Validate: finite data, `Q` and `S` symmetric within `symmetry_tol` (then symmetrised).
//! 2. Symplectic power-of-two diagonal balancing of `H = [[A, -S], [-Q, -A^T]]`.
//! 3. Real Schur form `H = Z T Z^T`: Householder Hessenberg reduction and implicit Francis
//!    double-shift QR with deflation, on exactly `2N x 2N` arrays (one monomorphised size per
//!    `N`, compile-time loop bounds). A trailing `2 x 2` with real eigenvalues shifts twice at
//!    the one nearer its corner (LAPACK's rule), since the Hamiltonian's `+-l` pairs defeat the
//!    pair of shifts. Columns of `T` that belong only to trailing eigenvalues with `Re >= 0`
//!    are not updated (step 5 never reads them). In `f64` the first shifts of each deflation
//!    window are the Hamiltonian's eigenvalues from its characteristic polynomial `q(x^2)`
//!    (module `charpoly`: La Budde's recurrence, Laguerre's method, the last three roots in
//!    closed form), as for hinted solves: 14 -> 3 Francis sweeps on the scaled IMM design, a
//!    quarter of the sweeps on random problems; a sweep's deflation then also accepts a
//!    subdiagonal entry below `2N eps ||H||` (see `linalg::schur::hqr`). The reduction keeps its
//!    reflectors (`linalg::hessenberg::Reflectors`), and `Z` is formed only for the Francis sweeps.
//! 4. Exactly `N` eigenvalues must have `Re < -imag_axis_tol ||H||_1` (and none may lie within
//!    that distance of the axis).
//! 5. Eigenvectors of the stable eigenvalues by back-substitution on `T`, mapped by `Z`; a
//!    complex pair contributes its real and imaginary parts. This basis `[X1; X2]` spans the
//!    stable invariant subspace. In `f64` (with at least one refinement step) the cold solve
//!    first skips the Francis sweeps of step 3: with the characteristic polynomial's
//!    eigenvalues, the eigenvectors of the Hessenberg form come directly (module `invit`: the
//!    recurrence on its rows, `K^2 / 2` multiply-adds per eigenvalue, whose residual is known
//!    exactly; pivoted inverse iteration where that residual is too large), mapped back by the
//!    reflectors. That basis is on trial: its `X` must pass the first eigenbasis Newton step's
//!    accuracy test (step 7) and every acceptance check (step 8), or the solve starts over
//!    with the Schur form. The solve ends with it on every random and IMM problem of the
//!    tests.
//! 6. `X = X2 X1^-1` by LU with partial pivoting (rcond of `X1` reported), symmetrised.
//!    (`X1^-1` itself is kept for the eigenbasis solves of step 7.)
//! 7. Up to `max_refinement_steps` guarded Newton-Kleinman steps (kept only if the residual
//!    falls); once a correction is below `sqrt(eps) ||X||`, the next step reuses the previous
//!    Lyapunov factorisation (a chord step), but only if its estimated remaining error
//!    `||D||^2 / ||D_prev||` is within `refine_tol ||X||`, else a full Newton step is taken
//!    (see `newton::refine`). The first factorisation also solves `Ac^T P + P Ac = -I` for a
//!    Lyapunov certificate of `Ac = A - S X0` (see below). In `f64` the cold solve first
//!    solves these Lyapunov equations in the eigenvector basis of step 5 instead, where
//!    `Ac = X1 L X1^-1` with `L` block diagonal (module `eigenbasis`: four products and tiny
//!    block solves, no factorisation), as long as the first correction is below
//!    `sqrt(eps) ||X||` (that solve loses `cond(X1)^2` in accuracy); else the factorised
//!    steps take over.
//! 8. Acceptance: relative residual `<= residual_tol` (on the caller's data; derived exactly from
//!    the balanced one, see `newton::Residual::unbalanced_rel`); `A - S X` Hurwitz, proven by the
//!    certificate of step 7 carried over to the final `X` (`certificate::Certificate::max_re_bound`; the
//!    reported closed-loop eigenvalues are then the Hamiltonian's stable ones), or else by
//!    `max Re eig(A - S X) < 0` (the same QR algorithm, eigenvalues only, on exact `N x N`
//!    arrays, `linalg::schur::eigenvalues`); optionally `X > 0`. Anything else is a named
//!    [`RiccatiError`]. `min_eig_x` comes from a symmetric tridiagonal QL iteration (accurate to
//!    about `10 N eps ||X||_2`, see `linalg::symeig`); at `N <= 4`, first from a certified
//!    Rayleigh-quotient step started at `X^-1 1` (within `40 N eps ||X||_F`; it passes where the
//!    smallest eigenvalue stands out, as on the IMM design).
//!
//! [`refine_care`] (warm start) replaces steps 2-6 by a given `X0` (for instance the previous
//! control tick's solution): it checks that `A - S X0` is Hurwitz, runs Newton-Kleinman, applies
//! the same acceptance checks, and falls back to [`solve_care`] if any of this fails. The
//! Hurwitz check of `A - S X0` is a Lyapunov certificate rather than an eigenvalue computation:
//! the first Newton step's Lyapunov operator (`Ac = A - S X0`) is factorised once and also
//! solves `Ac^T P + P Ac = -I`; `Ac` is accepted as Hurwitz only if the computed `P` is
//! positive definite (Cholesky, with a margin covering its rounding) and the computed
//! Lyapunov residual is below 1/2 including its rounding bound, which proves `Re l < 0` for
//! every eigenvalue `l` of `Ac` (Lyapunov's theorem; details at `certificate::hurwitz_certificate`).
//! A Hurwitz `Ac` too ill-conditioned to certify only costs a fallback to the cold solve. The
//! returned `X` still passes the step-8 acceptance either way: the certificate carried over to
//! it, with the eigenvalues of `A - S X` computed for the diagnostics (or, with
//! `Options::closed_loop_eigenvalues = false`, the certified bound on their real parts
//! reported instead), else the eigenvalue test.
//!
//! # Control ticks: the same solves, cheaper
//! Consecutive ticks solve nearly the same equation. Two entry points use that without
//! changing what is computed or checked:
//! - [`solve_care_hinted`] (module [`tick::hinted`]): the cold solve above, with the previous
//!   ticks' eigenvalues `+-l` as the first QR shifts of each deflation window (14 -> 7
//!   Francis sweeps on the IMM design; a real pair `+-l` deflates in one sweep) and
//!   its eigenvector of `min eig X` as the start of a certified Rayleigh-quotient computation
//!   of `min_eig_x` (the every-tick policies of the controller);
//! - [`Refiner`] (module [`tick::refiner`]): the warm start with memory, chord steps on the Lyapunov
//!   operator kept from an earlier tick (its inverse), refreshed by a Newton step when they
//!   converge too slowly, the closed loop certified by the kept Lyapunov matrix (the
//!   controller's warm policy).
//!
//! # Accuracy
//! The Schur form is backward stable; the eigenvector basis loses accuracy in proportion to the
//! conditioning of the stable eigenvalues (close or defective ones), which the Newton steps then
//! recover as far as the Riccati equation's own condition number allows. Measured forward
//! relative errors `||X - X_ref||_F / ||X_ref||_F` against 60-digit mpmath references
//! (`tests/riccati_fixtures.rs`):
//! - `f64`: <= 5.4e-15 on random problems N = 1..8 with condition <= 1.2e4 (2.1e-14 at
//!   1.4e4), 1.3e-11 at condition 3e8, 1.1e-10 at 6e9; <= 3.9e-16 on the scaled IMM design at
//!   four operating points and rho = 12..100; <= 5.1e-16 on the same design in SI units
//!   (condition 2e25, handled by the symplectic balancing), 2.1e-16 with `Q = I` there
//!   (condition 1.1e22); 2.1e-16 and 1.2e-16 on CAREX 1.3 and 1.4. These are the cold solves
//!   that end with the inverse-iteration basis of step 5 (all of them here). (With the Schur
//!   form and the characteristic-polynomial shifts of step 3: <= 7.5e-15, 3.2e-14, 6.5e-12
//!   and 1.6e-10 on the random problems; the figures move with the rounding: one refinement
//!   step at `refine_tol` leaves `eps * cond`-level errors.)
//! - `f32`: <= 2e-7 on the scaled IMM design, 2e-7 on CAREX 1.3 and 1.4, <= 6.1e-6 on random
//!   problems with condition <= 1.4e4 (6.1e-6), 1.3e-3 at condition 3e8 and 1.9e-3 at 6e9
//!   (beyond `1 / eps`: where the residual test refuses, `ResidualTooLarge`, the test accepts
//!   that too): in `f32` expect about `1e-7 * cond` and design in scaled states (docs/model.md
//!   section 6).
//!
//! These figures move by a few times between versions of the rounding details (which shifts
//! and reflector scalings are used): they are `eps * cond`-level errors, printed by
//! `cargo test --release --test riccati_fixtures -- --nocapture`.
//!
//! # Workspace
//! Everything lives on the stack: two `2N x 2N` arrays for the Schur form, `N x N` matrices, and
//! the two `N(N+1)/2`-square LU factors of the Lyapunov operator (10 x 10 at `N = 4`, 36 x 36 at
//! `N = 8`). A [`Refiner`] keeps one `N(N+1)/2`-square array between calls.
//!
//! # Modules
//! The kernels (LU, the packed Lyapunov operator, `L D L^T`, Hessenberg, Schur, symmetric
//! eigenvalues, Sylvester blocks) are in [`crate::linalg`]. Here: `validate` (step 1),
//! `hamiltonian` (step 2 and the Hamiltonian), `charpoly`, `invit` and `eigvec` (the shifts
//! and the stable basis of steps 3-5), `pipeline` (steps 3-8, shared by every path), `newton`
//! (the residual and Newton-Kleinman), `eigenbasis` (step 7 in the eigenvector basis),
//! `certificate` (the Lyapunov certificate), `solve` ([`solve_care`], [`refine_care`]),
//! `quadratic` ([`hinf_quadratic`], [`lqr_quadratic`]), `rho` ([`min_rho`]), `options`,
//! `error`, and [`tick`] (the per-tick paths).

mod certificate;
mod charpoly;
mod eigenbasis;
mod eigvec;
mod error;
mod hamiltonian;
mod invit;
mod newton;
mod options;
mod pipeline;
mod quadratic;
mod rho;
mod solve;
pub mod tick;
mod validate;

pub use crate::linalg::{LyapunovSize, lyapunov_unknowns};
pub use error::RiccatiError;
pub use options::{Diagnostics, Options, RhoBracket, Solution};
pub use quadratic::{hinf_quadratic, lqr_quadratic};
pub use rho::min_rho;
pub use solve::{refine_care, solve_care};
pub use tick::{
    CHORD_REFRESH, CHORD_TARGET_FRACTION, MAX_CHORD_STEPS, PREDICTOR_MAX_BACKOFF, RefineKind,
    Refiner, SolveHints, solve_care_hinted,
};
pub use validate::MAX_N;
