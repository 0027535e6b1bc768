//! The stroke clock: the velocity profile's own time `tau`, re-anchored every tick on the
//! estimated stroke, so that the filling stages follow the screw position (path following over
//! stroke; issue 21, design note section 3.1).

use crate::scalar::Real;

/// Default half-width of the clock's window \[m\]: the reference position may lead or lag the
/// estimated stroke by at most 0.05 mm (design note section 3.1; on the plate cycle the
/// unclamped clock stays within 0.036 mm, so the window never binds nominally).
pub const DEFAULT_STROKE_DELTA: f64 = 5e-5;

/// The inverse of a profile's position: the profile time \[s\] at which its position reaches
/// `y` \[m\] (monotone non-decreasing in `y`).
pub trait StrokeIndex<T> {
    /// The profile time \[s\] at stroke `y` \[m\].
    fn time_at_stroke(&self, y: T) -> T;
}

/// Any closure `y -> tau` is a stroke index.
impl<T, F: Fn(T) -> T> StrokeIndex<T> for F {
    #[inline]
    fn time_at_stroke(&self, y: T) -> T {
        self(y)
    }
}

/// One step of the [`StrokeClock`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockTick<T> {
    /// The profile time of this tick \[s\].
    pub tau: T,
    /// The window bound: `tau` was moved to keep the reference within `delta` of the stroke.
    pub clamped: bool,
}

/// `tau_k = clamp(tau_{k-1} + ts, tau(y_hat - delta), tau(y_hat + delta))`, `tau_0 = 0`
/// clamped the same way: the reference runs with real time while the axis follows it, waits
/// when the axis is held back and jumps ahead when it runs ahead, so that every stage starts
/// at its stroke (design note section 3.1). Exact (no approximation beyond the stroke index's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrokeClock<T> {
    delta: T,
    tau: T,
    started: bool,
}

impl<T: Real> StrokeClock<T> {
    /// A clock with the window half-width `delta` \[m\]; `None` unless finite and > 0.
    pub fn new(delta: T) -> Option<Self> {
        (delta.finite() && delta > T::zero()).then_some(Self {
            delta,
            tau: T::zero(),
            started: false,
        })
    }

    /// The window half-width \[m\].
    pub fn delta(&self) -> T {
        self.delta
    }

    /// The profile time of the last tick \[s\] (0 before the first).
    pub fn tau(&self) -> T {
        self.tau
    }

    /// Advances by the period `ts` \[s\] and re-anchors on the estimated stroke `y_hat` \[m\].
    /// A non-finite `y_hat` or window bound skips the re-anchoring (the clock runs on).
    pub fn advance<I: StrokeIndex<T> + ?Sized>(
        &mut self,
        index: &I,
        y_hat: T,
        ts: T,
    ) -> ClockTick<T> {
        let free = if self.started { self.tau + ts } else { T::zero() };
        self.started = true;
        let mut tau = free;
        let mut clamped = false;
        if y_hat.finite() {
            let lo = index.time_at_stroke(y_hat - self.delta);
            let hi = index.time_at_stroke(y_hat + self.delta);
            if lo.finite() && hi.finite() && lo <= hi {
                if tau < lo {
                    tau = lo;
                    clamped = true;
                } else if tau > hi {
                    tau = hi;
                    clamped = true;
                }
            }
        }
        if tau.finite() {
            self.tau = tau;
        }
        ClockTick { tau: self.tau, clamped }
    }

    /// Keeps the last tick's `tau` within `[lo, hi]` \[s\] (a gate applied after
    /// [`Self::advance`]: the cycle holds the reference at a stage's entry until the stroke
    /// reaches the stage, and moves it there once it has); returns whether `tau` moved. A
    /// non-finite or empty interval does nothing.
    pub fn constrain(&mut self, lo: T, hi: T) -> bool {
        if !(lo.finite() && hi.finite() && lo <= hi) {
            return false;
        }
        let tau = if self.tau < lo {
            lo
        } else if self.tau > hi {
            hi
        } else {
            return false;
        };
        self.tau = tau;
        true
    }

    /// Back to `tau = 0` before the first tick.
    pub fn reset(&mut self) {
        self.tau = T::zero();
        self.started = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant-velocity profile at 50 mm/s: tau(y) = y / 0.05.
    fn index(y: f64) -> f64 {
        (y / 0.05).max(0.0)
    }

    #[test]
    fn runs_with_time_while_on_the_path() {
        let mut c = StrokeClock::new(5e-5).unwrap();
        let ts = 5e-4;
        for k in 0..100 {
            let t = k as f64 * ts;
            let tick = c.advance(&index, 0.05 * t, ts);
            assert!(!tick.clamped);
            assert!((tick.tau - t).abs() < 1e-12);
        }
    }

    #[test]
    fn waits_when_held_back_and_jumps_when_ahead() {
        let mut c = StrokeClock::new(5e-5).unwrap();
        let ts = 5e-4;
        c.advance(&index, 0.0, ts);
        // Held at 1 mm: the clock stops at tau(1 mm + delta).
        for _ in 0..200 {
            c.advance(&index, 1e-3, ts);
        }
        let tick = c.advance(&index, 1e-3, ts);
        assert!(tick.clamped);
        assert!((tick.tau - (1e-3 + 5e-5) / 0.05).abs() < 1e-12);
        // Far ahead at 5 mm: the clock jumps to tau(5 mm - delta).
        let tick = c.advance(&index, 5e-3, ts);
        assert!(tick.clamped);
        assert!((tick.tau - (5e-3 - 5e-5) / 0.05).abs() < 1e-12);
        // A non-finite stroke: the clock runs on by ts.
        let before = tick.tau;
        let tick = c.advance(&index, f64::NAN, ts);
        assert!(!tick.clamped && (tick.tau - before - ts).abs() < 1e-15);
        assert!(StrokeClock::new(0.0_f64).is_none());
    }

    #[test]
    fn constrain_moves_tau_into_the_interval_only() {
        let mut c = StrokeClock::new(5e-5).unwrap();
        let ts = 5e-4;
        c.advance(&index, 0.0, ts);
        c.advance(&index, 0.05 * ts, ts);
        assert_eq!(c.tau(), ts);
        assert!(!c.constrain(0.0, 1.0));
        assert!(c.constrain(0.0, 2e-4));
        assert_eq!(c.tau(), 2e-4);
        assert!(c.constrain(0.1, 0.2));
        assert_eq!(c.tau(), 0.1);
        for (lo, hi) in [(0.3, 0.2), (f64::NAN, 1.0), (0.0, f64::INFINITY)] {
            assert!(!c.constrain(lo, hi));
            assert_eq!(c.tau(), 0.1);
        }
        // the next tick runs on from the constrained tau
        assert!((c.advance(&index, 0.05 * (0.1 + ts), ts).tau - (0.1 + ts)).abs() < 1e-12);
    }
}
