//! A gain table over piston velocity (the cheap alternative to re-solving every tick).
//!
//! docs/model.md section 6: over y in [0, 0.1] m, v in [0, 0.15] m/s and p in [1, 10] MPa the gain
//! of the default design varies by at most 3 %, so a few velocity breakpoints interpolated
//! linearly reproduce the every-tick gain closely at no per-tick solve.

use crate::scalar::Real;
use nalgebra::SMatrix;

/// Most breakpoints a gain table holds.
pub const MAX_SCHEDULE_POINTS: usize = 8;

/// Gains `K_i` (physical units) at increasing velocities `v_i` \[m/s\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainSchedule<T> {
    v: [T; MAX_SCHEDULE_POINTS],
    k: [SMatrix<T, 1, 4>; MAX_SCHEDULE_POINTS],
    len: usize,
}

impl<T: Real> GainSchedule<T> {
    /// An empty table (interpolation then returns the `fallback` given to [`Self::gain_at`]).
    pub fn empty() -> Self {
        Self {
            v: [T::zero(); MAX_SCHEDULE_POINTS],
            k: [SMatrix::zeros(); MAX_SCHEDULE_POINTS],
            len: 0,
        }
    }

    /// Appends a breakpoint (ignored when full; velocities must be pushed in increasing order,
    /// which [`crate::control::Design::validate`] guarantees).
    pub(crate) fn push(&mut self, v: T, k: SMatrix<T, 1, 4>) {
        if self.len < MAX_SCHEDULE_POINTS {
            self.v[self.len] = v;
            self.k[self.len] = k;
            self.len += 1;
        }
    }

    /// Number of breakpoints.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` if the table has no breakpoint.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The gain at velocity `v` \[m/s\]: linear interpolation between breakpoints, constant
    /// beyond the ends; `fallback` if the table is empty or `v` is not finite.
    pub fn gain_at(&self, v: T, fallback: &SMatrix<T, 1, 4>) -> SMatrix<T, 1, 4> {
        if self.len == 0 || !v.finite() {
            return *fallback;
        }
        if v <= self.v[0] {
            return self.k[0];
        }
        for i in 1..self.len {
            if v <= self.v[i] {
                let w = (v - self.v[i - 1]) / (self.v[i] - self.v[i - 1]);
                return self.k[i - 1] * (T::one() - w) + self.k[i] * w;
            }
        }
        self.k[self.len - 1]
    }
}
