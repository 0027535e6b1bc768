//! The real controller (`imm_core::RobustTracker`) behind the closed loop's [`TickController`],
//! generic over `T: Real` so that the firmware (f32) and the host reference (f64, f32) share it.
//! Firmware: cargo feature `tracker`. Host (`examples/firmware_reference.rs`): included with
//! `#[path = "firmware/src/tracker.rs"] mod tracker;` once `imm_core::control` is final.

use crate::scenario::{TickController, TickOutput};
use imm_core::{Design, DesignError, FlatReference, GainPolicy, ImmServo, Real, RobustTracker};
use nalgebra::SVector;

impl<T: Real> TickController<T> for RobustTracker<T> {
    #[inline]
    fn update(&mut self, x: &SVector<T, 4>, r: &FlatReference<T>) -> TickOutput<T> {
        let o = RobustTracker::update(self, x, r);
        TickOutput { u: o.u, saturated: o.status.saturated(), failed: o.status.riccati_failed() }
    }
}

/// The controller with the paper's default design (model.md section 6) and gain `policy`,
/// on the same model as the simulated plant (no model mismatch in this scenario).
///
/// # Errors
/// [`DesignError`] if the design is rejected.
pub fn tracker<T: Real>(
    plant: &ImmServo<T>,
    policy: GainPolicy,
) -> Result<RobustTracker<T>, DesignError> {
    let mut design = Design::<T>::paper_default();
    design.policy = policy;
    RobustTracker::new(*plant, design)
}
