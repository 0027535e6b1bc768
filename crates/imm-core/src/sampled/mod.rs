//! Sampled-data design: the zero-order-hold discretisation of a linearisation and the
//! discrete-time algebraic Riccati equation (DARE) of the sampled plant.
//!
//! The paper designs in continuous time and applies the gain through a zero-order hold (ZOH).
//! That is sound only while the control period is small against the closed-loop time
//! constants: the default design sits at 70 % of its ZOH stability limit at `ts = 1 ms`
//! (docs/model.md section 6). A design on the ZOH-discretised model ([`zoh`], then [`solve_dare`])
//! is exact for the sampled loop at any period, and [`spectral_radius`] reports the margin of
//! any gain applied through a ZOH.
//!
//! Everything is fixed-size and allocation-free, generic over `f32`/`f64`.

mod dare;
mod margins;
mod zoh;

pub use dare::{DareError, DareOptions, DareSolution, solve_dare, spectral_radius};
pub use margins::{GAIN_SEARCH_MAX, ZohMargins, max_stable_period, zoh_margins};
pub use zoh::{Sampled, ZohError, zoh};
