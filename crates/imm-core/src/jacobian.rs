//! Linearisation `dx/dt ~ f(x0, u0) + A (x - x0) + B (u - u0)` (first-order Taylor, eq. 15-16):
//! the analytic Jacobian of the injection axis (eq. 16, corrected) is
//! [`ImmServo::jacobian`](crate::ImmServo::jacobian); any [`Plant`](crate::Plant) has the
//! automatic one, [`auto_jacobian`] (dual numbers, [`crate::dual`]).
//!
//! The items live with the [`Plant`](crate::Plant) trait, whose default
//! [`linearize`](crate::Plant::linearize) is the automatic Jacobian (module `plant`); this
//! module is their documented path.

pub use crate::plant::{Linearization, auto_jacobian};
