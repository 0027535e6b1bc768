//! The vd1 closed loop shared by the firmware (f32, on the target) and the host reference
//! program `examples/firmware_reference.rs` (f64 and f32, included there with `#[path]`), so that
//! both run the same plant, law, timing and metrics, generically over `T: Real`.
//!
//! Scenario: plant `ImmServo` with the machine's parameters (`src/machine.rs`; the default
//! machine: docs/model.md section 2), integrated by RK4 at `H` = 0.1 ms; the machine's
//! controller period `ts` ([`Timing`]: 0.5 ms for the default machine, 5 RK4 steps per tick,
//! zero-order hold) for the ticks of 0 .. [`RUN_TIME`] = 1.82 s of vd1 (3640 at
//! 0.5 ms). The plant starts on the reference at rest,
//! `x(0) = x_d(0)`. At tick k (t = k ts) the controller sees the exact state (no noise) and the
//! flat reference of vd1 at t; the velocity error `x4 - x4_d` is sampled there, before the update.
//!
//! This file is `no_std`-clean (only `core`, `nalgebra`, `imm_core`) and must stay so.

// Each of the two programs uses a subset (the host has no meter, the target no `NoMeter`).
#![allow(dead_code)]

use core::hint::black_box;
use imm_core::{
    FlatReference, FlatSample, ImmServo, Real, VelocityProfile, auto_jacobian, rk4_step,
};
use nalgebra::{SMatrix, SVector};

/// RK4 step of the plant \[s\].
pub const H: f64 = 1e-4;
/// Length of the vd1 run \[s\] (vd1 lasts 1.8207 s).
pub const RUN_TIME: f64 = 1.82;
/// Longest run of the injection cycle \[s\] (`src/cycle.rs`; the plate cycle is done after
/// about 1.6 s).
pub const CYCLE_TIME: f64 = 3.0;
/// Relative tolerance of "the control period is a whole number of RK4 steps `H`": decimal
/// periods such as 5e-4 are not exact binary multiples of 1e-4; 1e-9 is far above that
/// rounding (1e-16) and far below any period a machine file would mean.
pub const PERIOD_TOL: f64 = 1e-9;

/// The timing of the closed loops at one control period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Controller period \[s\] (`substeps * H`).
    pub ts: f64,
    /// RK4 steps of `H` per controller period.
    pub substeps: u32,
    /// Controller ticks of the vd1 run (0 .. [`RUN_TIME`], rounded to the nearest tick).
    pub ticks: u32,
    /// Controller ticks of the injection cycle at most ([`CYCLE_TIME`], rounded likewise).
    pub cycle_ticks: u32,
}

impl Timing {
    /// The timing at the control period `ts` \[s\]; `None` unless `ts` is finite and a whole
    /// number (1 ..= 1000) of RK4 steps `H` to [`PERIOD_TOL`] relative.
    pub fn for_period(ts: f64) -> Option<Self> {
        if !(0.5 * H..=1000.5 * H).contains(&ts) {
            return None;
        }
        // ts / H in [0.5, 1000.5]: `as` truncates, + 0.5 rounds (no f64::round in no_std).
        let substeps = (ts / H + 0.5) as u32;
        let err = ts - substeps as f64 * H;
        if !(err <= PERIOD_TOL * ts && -err <= PERIOD_TOL * ts) {
            return None;
        }
        let ticks = (RUN_TIME / ts + 0.5) as u32;
        let cycle_ticks = (CYCLE_TIME / ts + 0.5) as u32;
        Some(Self { ts, substeps, ticks, cycle_ticks })
    }
}

/// FROZEN-GAIN BASELINE (stand-in until `imm_core::control::RobustTracker` exists): the SI gain
/// of the default design at 100 mm/s, docs/model.md section 6 (`Qs = diag(0.01, 0.1, 1, 100)`,
/// `r = 0.1`, `rho = 15`): `[V/(rad/s), V/Pa, V/m, V/(m/s)]`. Constant over the whole run and
/// the same for every machine (the baseline of the instruction counts; it is not redesigned
/// for a machine's parameters, the real controllers are).
pub const FROZEN_GAIN_SI: [f64; 4] = [0.0475, 2.30e-5, 30.0, 174.0];

/// What one controller tick returns: the command applied to the plant and its status.
#[derive(Clone, Copy, Debug)]
pub struct TickOutput<T> {
    /// Saturated drive command applied to the plant \[V\].
    pub u: T,
    /// The unsaturated command was outside `[u_min, u_max]`.
    pub saturated: bool,
    /// The controller could not compute its law this tick (for the real controller: the
    /// Riccati re-solve failed and a fallback gain was used).
    pub failed: bool,
}

/// A controller as the closed loop sees it: one infallible update per tick.
///
/// Object safe: the firmware runs every policy through one `&mut dyn TickController<f32>`
/// closed loop, so that the loop, the plant's RK4, the reference and the metrics are linked
/// once instead of once per controller type (the cost is one indirect call per tick).
pub trait TickController<T: Real> {
    /// One tick at time `t` \[s\]: measured state `x` (SI), the flat-output sample `s` of the
    /// reference at `t` and the reference state and feedforward `r` computed from it with the
    /// nominal model (a controller with a load estimate recomputes its own from `s`; one that
    /// previews the reference samples its profile from `t` on).
    fn update(
        &mut self,
        t: T,
        x: &SVector<T, 4>,
        s: &FlatSample<T>,
        r: &FlatReference<T>,
    ) -> TickOutput<T>;
}

/// The frozen-gain baseline `u = sat(u_d - K (x - x_d))` with the constant [`FROZEN_GAIN_SI`].
#[derive(Clone, Copy, Debug)]
pub struct FrozenGain<T> {
    k: SMatrix<T, 1, 4>,
    u_min: T,
    u_max: T,
}

impl<T: Real> FrozenGain<T> {
    /// The baseline with the drive limits of the plant.
    pub fn baseline(plant: &ImmServo<T>) -> Self {
        let g = FROZEN_GAIN_SI;
        let k = SMatrix::<T, 1, 4>::new(
            T::of_f64(g[0]),
            T::of_f64(g[1]),
            T::of_f64(g[2]),
            T::of_f64(g[3]),
        );
        Self { k, u_min: plant.params().u_min, u_max: plant.params().u_max }
    }
}

impl<T: Real> TickController<T> for FrozenGain<T> {
    #[inline]
    fn update(
        &mut self,
        _t: T,
        x: &SVector<T, 4>,
        _s: &FlatSample<T>,
        r: &FlatReference<T>,
    ) -> TickOutput<T> {
        let v = r.u - (self.k * (x - r.x))[0];
        if !v.finite() {
            // Cannot happen with finite inputs; hold the feedforward (saturated) and report it.
            return TickOutput {
                u: sat(r.u, self.u_min, self.u_max),
                saturated: false,
                failed: true,
            };
        }
        let u = sat(v, self.u_min, self.u_max);
        TickOutput { u, saturated: u != v, failed: false }
    }
}

/// `min(max(v, lo), hi)` without the panicking `clamp`.
#[inline(always)]
fn sat<T: Real>(v: T, lo: T, hi: T) -> T {
    if v < lo {
        lo
    } else if v > hi {
        hi
    } else {
        v
    }
}

/// The pieces of a tick whose cost is measured separately.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    /// `VelocityProfile::sample` at the tick time.
    Sample = 0,
    /// `ImmServo::flat_reference`.
    FlatRef = 1,
    /// Analytic Jacobian `ImmServo::jacobian` (what `Plant::linearize` uses).
    Jacobian = 2,
    /// Dual-number Jacobian `auto_jacobian` (for comparison).
    AutoJacobian = 3,
    /// The controller update alone.
    Controller = 4,
    /// One RK4 step of the plant.
    Rk4 = 5,
}

/// Number of [`Slot`]s.
pub const SLOTS: usize = 6;

/// Runs (and on the target, times) one piece of a tick. The closure's result is returned.
pub trait Meter {
    /// `false`: measurement-only work (the Jacobians) is skipped.
    const ACTIVE: bool;
    /// Runs `f`, attributing its cost to `slot`.
    fn measure<R>(&mut self, slot: Slot, f: impl FnOnce() -> R) -> R;
}

/// A meter that measures nothing (host).
pub struct NoMeter;

impl Meter for NoMeter {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn measure<R>(&mut self, _slot: Slot, f: impl FnOnce() -> R) -> R {
        f()
    }
}

/// Compensated (Kahan) sum: 3640 squared errors summed in f32 without losing digits.
#[derive(Clone, Copy, Debug, Default)]
pub struct Kahan<T> {
    sum: T,
    comp: T,
}

impl<T: Real> Kahan<T> {
    /// Adds `v`.
    #[inline]
    pub fn add(&mut self, v: T) {
        let y = v - self.comp;
        let t = self.sum + y;
        self.comp = (t - self.sum) - y;
        self.sum = t;
    }
    /// The sum.
    pub fn value(&self) -> T {
        self.sum
    }
}

/// Metrics of one closed-loop run.
#[derive(Clone, Copy, Debug)]
pub struct RunStats<T> {
    /// Controller ticks.
    pub ticks: u32,
    /// Velocity RMSE over the ticks \[m/s\].
    pub rmse_v: T,
    /// Position RMSE \[m\].
    pub rmse_y: T,
    /// Pressure RMSE \[Pa\].
    pub rmse_p: T,
    /// Largest |velocity error| \[m/s\].
    pub max_ev: T,
    /// Ticks whose unsaturated command was outside the drive limits.
    pub sat: u32,
    /// Ticks the controller reported as failed.
    pub fail: u32,
    /// Ticks with a non-finite state, reference or command.
    pub nonfinite: u32,
    /// State at the end of the run.
    pub x_end: SVector<T, 4>,
    /// Reference state at the end of the run.
    pub xd_end: SVector<T, 4>,
}

/// The vd1 closed loop: `timing.ticks` controller ticks, `timing.substeps` RK4 steps of `H`
/// each per tick.
pub fn run<T: Real, C: TickController<T> + ?Sized, M: Meter>(
    plant: &ImmServo<T>,
    profile: &VelocityProfile<T>,
    ctrl: &mut C,
    timing: &Timing,
    meter: &mut M,
) -> RunStats<T> {
    let h = T::of_f64(H);
    let ts = T::of_f64(timing.ts);
    let mut x = plant.flat_reference(&profile.sample(T::zero())).x;
    let mut u_prev = SVector::<T, 1>::zeros();
    let (mut sv, mut sy, mut sp) = (Kahan::default(), Kahan::default(), Kahan::default());
    let mut max_ev = T::zero();
    let (mut sat, mut fail, mut nonfinite) = (0u32, 0u32, 0u32);
    let mut xd = x;
    for k in 0..timing.ticks {
        // k < 2^24: exact in f32, so this is one int-to-float conversion, no f64 on the target.
        let t = ts * nalgebra::convert::<f32, T>(k as f32);
        let s = meter.measure(Slot::Sample, || profile.sample(black_box(t)));
        let r = meter.measure(Slot::FlatRef, || plant.flat_reference(&black_box(s)));
        if M::ACTIVE {
            // Cost of the linearisation a re-solving controller needs each tick, measured at
            // the real closed-loop states (not at x = 0).
            meter.measure(Slot::Jacobian, || plant.jacobian(&black_box(x)));
            meter.measure(Slot::AutoJacobian, || auto_jacobian(plant, &black_box(x), &u_prev));
        }
        let out = meter.measure(Slot::Controller, || {
            black_box(&mut *ctrl).update(black_box(t), &black_box(x), &black_box(s), &black_box(r))
        });
        let e = x - r.x;
        if !(e.iter().all(|v| v.finite()) && out.u.finite() && r.u.finite()) {
            nonfinite += 1;
        }
        sv.add(e[3] * e[3]);
        sy.add(e[2] * e[2]);
        sp.add(e[1] * e[1]);
        let ev = e[3].abs();
        if !(ev <= max_ev) {
            max_ev = ev;
        }
        sat += u32::from(out.saturated);
        fail += u32::from(out.failed);
        xd = r.x;
        let u = SVector::<T, 1>::new(out.u);
        for _ in 0..timing.substeps {
            x = meter.measure(Slot::Rk4, || rk4_step(plant, &black_box(x), &u, h));
        }
        u_prev = u;
    }
    let n = nalgebra::convert::<f32, T>(timing.ticks as f32);
    RunStats {
        ticks: timing.ticks,
        rmse_v: (sv.value() / n).sqrt(),
        rmse_y: (sy.value() / n).sqrt(),
        rmse_p: (sp.value() / n).sqrt(),
        max_ev,
        sat,
        fail,
        nonfinite,
        x_end: x,
        xd_end: xd,
    }
}
