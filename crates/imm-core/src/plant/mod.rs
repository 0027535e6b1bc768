//! The plant abstraction and the injection axis.
//!
//! A [`Plant`] is a time-invariant ODE `dx/dt = f(x, u)` over a fixed-size state (`N`) and input
//! (`M`). Its right-hand side is written once, generically over a [`PlantScalar`], so that the same
//! code evaluates in `f32`, in `f64`, and in [`Dual`](crate::Dual) numbers for the automatic Jacobian.

mod imm_servo;
mod ode;
mod params;

pub use imm_servo::ImmServo;
pub use ode::{Linearization, Plant, PlantScalar, auto_jacobian};
pub use params::{ImmParams, ParameterError};
