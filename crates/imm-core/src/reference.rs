//! Multi-stage injection velocity profiles with C^3 blends (docs/model.md sections 4 and 8).
//!
//! The flat output of the injection axis is the piston position `y = x3`, of relative degree 4:
//! the reference pressure needs `y''`, the motor speed `y'''` and the feedforward voltage `y''''`
//! (eqs. 11-14). A velocity profile must therefore be C^3. Stages are joined by the blend
//! `s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7`, whose first three derivatives vanish at
//! both ends, so `v` is C^3 and the feedforward voltage is continuous.
//!
//! A stage `(v_i, stroke_i)` begins where the blend from the previous velocity starts and covers
//! `stroke_i` metres, blend included; a profile that stops ends with a blend to rest. With the
//! default 30 ms blend, vd1 lasts 1.8207 s and strokes 75.2 mm, vd2 1.54 s and 76.2 mm.

use crate::scalar::{Real, c};

/// Most stages a profile can hold (fixed capacity: no allocation).
pub const MAX_STAGES: usize = 8;
const MAX_SEGMENTS: usize = 2 * MAX_STAGES + 1;

/// One stage of an injection profile: a constant `velocity` \[m/s\] over `stroke` \[m\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage<T> {
    /// Plateau velocity \[m/s\].
    pub velocity: T,
    /// Distance covered by the stage, its entry blend included \[m\].
    pub stroke: T,
}

/// A profile that cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ProfileError {
    /// No stage given.
    Empty,
    /// More than [`MAX_STAGES`] stages.
    TooManyStages,
    /// The blend duration is not finite and > 0.
    Blend,
    /// A stage velocity is not finite (or negative: the pump is unidirectional).
    Velocity {
        /// Index of the stage.
        stage: usize,
    },
    /// A stage stroke is not finite and > 0, or shorter than its entry blend.
    Stroke {
        /// Index of the stage.
        stage: usize,
    },
    /// A setpoint duration is not finite or shorter than the blend.
    Duration,
}

impl core::fmt::Display for ProfileError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Empty => write!(f, "a velocity profile needs at least one stage"),
            Self::TooManyStages => {
                write!(f, "a velocity profile holds at most {MAX_STAGES} stages")
            }
            Self::Blend => write!(f, "the blend duration must be finite and > 0"),
            Self::Velocity { stage } => {
                write!(f, "stage {stage}: the velocity must be finite and >= 0")
            }
            Self::Stroke { stage } => write!(
                f,
                "stage {stage}: the stroke must be finite, > 0 and at least the distance of its entry blend"
            ),
            Self::Duration => {
                write!(f, "the setpoint duration must be finite and at least the blend duration")
            }
        }
    }
}
impl core::error::Error for ProfileError {}

/// The flat output and its derivatives at one instant: `y[k] = d^k y_d / dt^k`, k = 0..=4
/// (position \[m\], velocity \[m/s\], acceleration \[m/s^2\], jerk \[m/s^3\], snap \[m/s^4\]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FlatSample<T> {
    /// Derivatives 0..=4 of the reference position.
    pub y: [T; 5],
}

#[derive(Clone, Copy, Debug, PartialEq, Default)]
struct Segment<T> {
    t0: T,
    dur: T,
    y0: T,
    v0: T,
    /// Velocity change over the segment (0 for a plateau).
    dv: T,
}

/// A C^3 velocity profile from rest at `y = 0`: a sequence of blends and plateaus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityProfile<T> {
    seg: [Segment<T>; MAX_SEGMENTS],
    n: usize,
    end: T,
}

/// The blend polynomial and its derivatives with respect to tau: `[S, s, s', s'', s''']`, where
/// `S` is the integral of `s` from 0 (so that `S(1) = 1/2`).
#[inline]
fn blend<T: Real>(tau: T) -> [T; 5] {
    let t2 = tau * tau;
    let t3 = t2 * tau;
    let t4 = t3 * tau;
    let t5 = t4 * tau;
    [
        t5 * (c::<T>(7.0) + tau * (c::<T>(-14.0) + tau * (c::<T>(10.0) + tau * c::<T>(-2.5)))),
        t4 * (c::<T>(35.0) + tau * (c::<T>(-84.0) + tau * (c::<T>(70.0) + tau * c::<T>(-20.0)))),
        t3 * (c::<T>(140.0)
            + tau * (c::<T>(-420.0) + tau * (c::<T>(420.0) + tau * c::<T>(-140.0)))),
        t2 * (c::<T>(420.0)
            + tau * (c::<T>(-1680.0) + tau * (c::<T>(2100.0) + tau * c::<T>(-840.0)))),
        tau * (c::<T>(840.0)
            + tau * (c::<T>(-5040.0) + tau * (c::<T>(8400.0) + tau * c::<T>(-4200.0)))),
    ]
}

impl<T: Real> VelocityProfile<T> {
    /// Stages joined by C^3 blends of `blend` seconds, starting from rest at `y = 0`; with
    /// `stop`, a last blend brings the axis to rest (the velocity-to-pressure switchover).
    ///
    /// # Errors
    /// [`ProfileError`] for an empty or too long stage list, a bad blend duration, a negative or
    /// non-finite velocity, or a stroke shorter than its entry blend.
    pub fn multi_stage(stages: &[Stage<T>], blend: T, stop: bool) -> Result<Self, ProfileError> {
        if stages.is_empty() {
            return Err(ProfileError::Empty);
        }
        if stages.len() > MAX_STAGES {
            return Err(ProfileError::TooManyStages);
        }
        if !(blend.finite() && blend > T::zero()) {
            return Err(ProfileError::Blend);
        }
        let half = c::<T>(0.5);
        let mut p = Self { seg: [Segment::default(); MAX_SEGMENTS], n: 0, end: T::zero() };
        let (mut t, mut y, mut v) = (T::zero(), T::zero(), T::zero());
        for (i, st) in stages.iter().enumerate() {
            if !(st.velocity.finite() && st.velocity >= T::zero()) {
                return Err(ProfileError::Velocity { stage: i });
            }
            let blend_dist = blend * (v + st.velocity) * half;
            let rest = st.stroke - blend_dist;
            if !(st.stroke.finite() && st.stroke > T::zero() && rest >= T::zero()) {
                return Err(ProfileError::Stroke { stage: i });
            }
            p.push(Segment { t0: t, dur: blend, y0: y, v0: v, dv: st.velocity - v });
            t += blend;
            y += blend_dist;
            v = st.velocity;
            if rest > T::zero() {
                if v <= T::zero() {
                    // A plateau at rest can never cover a positive distance.
                    return Err(ProfileError::Stroke { stage: i });
                }
                let dur = rest / v;
                p.push(Segment { t0: t, dur, y0: y, v0: v, dv: T::zero() });
                t += dur;
                y += rest;
            }
        }
        if stop {
            p.push(Segment { t0: t, dur: blend, y0: y, v0: v, dv: -v });
            t += blend;
        }
        p.end = t;
        Ok(p)
    }

    /// A setpoint: a blend from rest to `velocity` \[m/s\], held until `duration` \[s\].
    ///
    /// # Errors
    /// [`ProfileError`] for a bad velocity, blend, or a duration shorter than the blend.
    pub fn setpoint(velocity: T, duration: T, blend: T) -> Result<Self, ProfileError> {
        if !(velocity.finite() && velocity >= T::zero()) {
            return Err(ProfileError::Velocity { stage: 0 });
        }
        if !(blend.finite() && blend > T::zero()) {
            return Err(ProfileError::Blend);
        }
        if !(duration.finite() && duration >= blend) {
            return Err(ProfileError::Duration);
        }
        let mut p = Self { seg: [Segment::default(); MAX_SEGMENTS], n: 0, end: duration };
        p.push(Segment { t0: T::zero(), dur: blend, y0: T::zero(), v0: T::zero(), dv: velocity });
        let y1 = blend * velocity * c::<T>(0.5);
        p.push(Segment { t0: blend, dur: duration - blend, y0: y1, v0: velocity, dv: T::zero() });
        Ok(p)
    }

    fn push(&mut self, s: Segment<T>) {
        // Capacity: at most 2 segments per stage plus the stop blend (checked by the callers).
        if self.n < MAX_SEGMENTS {
            self.seg[self.n] = s;
            self.n += 1;
        }
    }

    /// End time of the profile \[s\].
    pub fn duration(&self) -> T {
        self.end
    }

    /// Total stroke: the position at the end of the profile \[m\].
    pub fn stroke(&self) -> T {
        self.sample(self.end).y[0]
    }

    /// The reference position and its first four derivatives at time `t` \[s\]. Before 0 the
    /// axis is at rest at 0; after the end it continues with the final velocity (0 for a profile
    /// that stops). A non-finite `t` gives the rest state.
    pub fn sample(&self, t: T) -> FlatSample<T> {
        let z = T::zero();
        if !(t.finite() && t > z) || self.n == 0 {
            return FlatSample::default();
        }
        // Last segment whose start is <= t (segments are few: a linear scan is fastest).
        let mut k = 0;
        while k + 1 < self.n && self.seg[k + 1].t0 <= t {
            k += 1;
        }
        let s = self.seg[k];
        let dt = t - s.t0;
        if s.dv == z || dt >= s.dur {
            // Plateau, or past the last blend: uniform motion at the segment's end velocity.
            let (y_end, v_end, dt_end) = if s.dv == z {
                (s.y0, s.v0, dt)
            } else {
                (s.y0 + s.v0 * s.dur + s.dv * s.dur * c::<T>(0.5), s.v0 + s.dv, dt - s.dur)
            };
            return FlatSample { y: [y_end + v_end * dt_end, v_end, z, z, z] };
        }
        let tau = dt / s.dur;
        let b = blend(tau);
        let r = s.dv / s.dur;
        FlatSample {
            y: [
                s.y0 + s.v0 * dt + s.dv * s.dur * b[0],
                s.v0 + s.dv * b[1],
                r * b[2],
                r / s.dur * b[3],
                r / (s.dur * s.dur) * b[4],
            ],
        }
    }

    /// Start times \[s\] of the segments (blends and plateaus): the blend boundaries.
    pub fn boundaries(&self) -> impl Iterator<Item = T> + '_ {
        self.seg[..self.n].iter().map(|s| s.t0).chain(core::iter::once(self.end))
    }
}

/// Velocity profile vd1 of docs/model.md section 8 (40 mm/s x 10 mm, 100 x 40, 30 x 15, 15 x 10,
/// then stop; 30 ms blends): 1.82 s, 75.2 mm.
pub fn vd1<T: Real>() -> VelocityProfile<T> {
    let st = |v: f64, s: f64| Stage { velocity: c(v * 1e-3), stroke: c(s * 1e-3) };
    let stages = [st(40.0, 10.0), st(100.0, 40.0), st(30.0, 15.0), st(15.0, 10.0)];
    match VelocityProfile::multi_stage(&stages, c(0.03), true) {
        Ok(p) => p,
        // The constant stages above are valid; an empty profile is the unreachable fallback.
        Err(_) => VelocityProfile { seg: [Segment::default(); MAX_SEGMENTS], n: 0, end: T::zero() },
    }
}

/// Velocity profile vd2 of docs/model.md section 8 (80 mm/s x 60 mm, 30 x 12, 10 x 4, then stop;
/// 30 ms blends): 1.54 s, 76.2 mm.
pub fn vd2<T: Real>() -> VelocityProfile<T> {
    let st = |v: f64, s: f64| Stage { velocity: c(v * 1e-3), stroke: c(s * 1e-3) };
    let stages = [st(80.0, 60.0), st(30.0, 12.0), st(10.0, 4.0)];
    match VelocityProfile::multi_stage(&stages, c(0.03), true) {
        Ok(p) => p,
        Err(_) => VelocityProfile { seg: [Segment::default(); MAX_SEGMENTS], n: 0, end: T::zero() },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vd1_vd2_duration_and_stroke() {
        let p = vd1::<f64>();
        assert!((p.duration() - 1.820_666_666_666_7).abs() < 1e-9, "{}", p.duration());
        assert!((p.stroke() - 0.075_225).abs() < 1e-12, "{}", p.stroke());
        let p = vd2::<f64>();
        assert!((p.duration() - 1.54).abs() < 1e-9);
        assert!((p.stroke() - 0.07615).abs() < 1e-12);
    }

    #[test]
    fn blend_polynomial_derivatives_vanish_at_ends() {
        let b0 = blend::<f64>(0.0);
        let b1 = blend::<f64>(1.0);
        assert_eq!(b0, [0.0; 5]);
        assert!((b1[0] - 0.5).abs() < 1e-15 && (b1[1] - 1.0).abs() < 1e-15);
        for k in 2..5 {
            assert!(b1[k].abs() < 1e-11, "s^({}) (1) = {}", k - 1, b1[k]);
        }
    }

    #[test]
    fn rejects_bad_profiles() {
        let st = |v: f64, s: f64| Stage { velocity: v, stroke: s };
        assert_eq!(VelocityProfile::<f64>::multi_stage(&[], 0.03, true), Err(ProfileError::Empty));
        assert_eq!(
            VelocityProfile::multi_stage(&[st(0.1, 0.01)], 0.0, true),
            Err(ProfileError::Blend)
        );
        assert_eq!(
            VelocityProfile::multi_stage(&[st(f64::NAN, 0.01)], 0.03, true),
            Err(ProfileError::Velocity { stage: 0 })
        );
        // 100 mm/s needs 1.5 mm for its entry blend.
        assert_eq!(
            VelocityProfile::multi_stage(&[st(0.04, 0.01), st(0.1, 0.001)], 0.03, true),
            Err(ProfileError::Stroke { stage: 1 })
        );
        assert_eq!(VelocityProfile::setpoint(0.05, 0.01, 0.03), Err(ProfileError::Duration));
        let many = [st(0.01, 0.01); MAX_STAGES + 1];
        assert_eq!(
            VelocityProfile::multi_stage(&many, 0.03, true),
            Err(ProfileError::TooManyStages)
        );
    }
}
