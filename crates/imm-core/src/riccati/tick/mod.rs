//! The per-tick solve paths: consecutive control ticks solve nearly the same equation, and
//! both entry points here reuse what the previous tick's solve left, to make a tick cheaper,
//! not different (every returned `X` passes the checks of a cold solve):
//! - [`Refiner`] (module [`refiner`]): the warm start with memory, chord steps on the
//!   Lyapunov operator kept from an earlier tick (its inverse), refreshed by a Newton step
//!   when they converge too slowly, the closed loop certified by the kept Lyapunov matrix
//!   (the controller's warm policy);
//! - [`solve_care_hinted`] (module [`hinted`]): the cold solve with the previous ticks'
//!   eigenvalues as QR shifts, the kept operator for its refinement and the previous
//!   eigenvector for `min_eig_x` (the controller's every-tick policies).
//!
//! Both keep a Lyapunov operator (module `kept`) whose size `N(N+1)/2` is tied to `N` by
//! [`LyapunovSize`](crate::linalg::LyapunovSize).

pub mod hinted;
mod kept;
pub mod refiner;

pub use hinted::{SolveHints, solve_care_hinted};
pub use refiner::{
    CHORD_REFRESH, CHORD_TARGET_FRACTION, MAX_CHORD_STEPS, PREDICTOR_MAX_BACKOFF, RefineKind,
    Refiner,
};
