//! The injection cycle (issue 21) in closed loop, shared by the firmware (f32, image `cycle`),
//! the host reference `examples/firmware_reference.rs` (f64 and f32) and `build.rs` (the f64
//! design of the stored constants), generically over `T: Real`.
//!
//! Cycle: the plate two-stage cycle of `tests/cycle.rs` (60 mm/s over 40 mm, then 30 mm/s over
//! 25 mm, blends of 30 ms, the profile built with `stop = false`; switchover by stroke at
//! 62 mm; hold 3 MPa for 0.5 s with a 30 ms blend), the default process model
//! (`ProcessParams::default`) in controller and plant, the machine's axis (`src/machine.rs`)
//! with `FL = 0`.
//! Controller: `imm_core::control::CycleController20` assembled by `from_parts` from a
//! `ConstrainedTracker20` (`with_cache`, [`fill_design`]: the machine's constrained design) and
//! a `PressureLoop` (`with_gains`, the default hold weights), whose constants are designed in
//! f64 ([`design_f64`]).
//! Plant: `InjectionPlant` (axis, melt and cavity, 6 states), from rest at `y = 0`, stepped by
//! `rk4_substeps` (`Timing::substeps` RK4 steps of 0.1 ms per tick of the machine's period,
//! zero-order hold). At tick k (`t = k ts`) the controller measures the four axis states
//! exactly (no noise); the run ends on the first tick the controller reports `Phase::Done` (at
//! most `Timing::cycle_ticks`, 3 s).
//!
//! Metrics (the definitions of `tests/cycle.rs`, on the true states before the tick's
//! command): fill velocity RMSE against the profile over stroke, `v - v_profile(y)` with
//! `v_profile(y)` the profile's velocity at the profile time where its position is the true
//! stroke (`VelocityProfile::time_at_stroke`), over the fill ticks on which the pressure limit
//! did not bind the plan (here none: no `p_max`); the holding pressure's RMSE relative to the
//! setpoint from 50 ms into each stage and its largest overshoot.
//!
//! This file is `no_std`-clean (only `core`, `nalgebra`, `imm_core`) and must stay so.

// Each of the three programs uses a subset.
#![allow(dead_code)]

use crate::machine::Machine;
use crate::scenario::{Kahan, Meter, Slot, Timing};
use crate::tracker::ConstrainedConstants;
use core::hint::black_box;
use imm_core::control::{
    ConstrainedCache, ConstrainedDesign, ConstrainedTracker20, CycleController20, CycleDesign,
    CycleError, DEFAULT_HOLD_Q, DEFAULT_HOLD_R, DEFAULT_HORIZON, DEFAULT_STROKE_DELTA, HoldDesign,
    Phase, PressureLoop, Saturation, Solve, SwitchoverDesign,
};
use imm_core::{
    DesignError, ImmParams, ImmServo, InjectionPlant, MeltModel, ProcessParams, Real, Stage,
    VelocityProfile, rk4_substeps,
};
use nalgebra::{SMatrix, SVector};

/// Filling stages `(velocity m/s, stroke m)` (the plate cycle of `tests/cycle.rs`).
pub const STAGES: [(f64, f64); 2] = [(0.06, 0.040), (0.03, 0.025)];
/// Blend of the velocity and the holding profile \[s\].
pub const BLEND: f64 = 0.03;
/// Switchover stroke \[m\].
pub const SWITCHOVER_STROKE: f64 = 0.062;
/// Holding profile `(pressure Pa, duration s)`.
pub const HOLD: [(f64, f64); 1] = [(3.0e6, 0.5)];
/// Stroke up to which the plant's melt model is valid \[m\] (the shot's end; the screw never
/// gets there).
pub const PLANT_Y_MAX: f64 = 0.084;
/// Hold ticks this long into their stage count for the hold RMSE \[s\] (`tests/cycle.rs`).
pub const HOLD_SETTLE: f64 = 0.05;

/// The machine's injection axis with `FL = 0` (the melt is the load).
pub fn axis<T: Real>(m: &Machine) -> Option<ImmServo<T>> {
    ImmServo::new(ImmParams { fl: T::zero(), ..m.params() }).ok()
}

/// The filling velocity profile over its own time (`stop = false`).
pub fn profile<T: Real>() -> Option<VelocityProfile<T>> {
    let st = STAGES.map(|(v, s)| Stage { velocity: T::of_f64(v), stroke: T::of_f64(s) });
    VelocityProfile::multi_stage(&st, T::of_f64(BLEND), false).ok()
}

/// The filling tracker's design: the machine's constrained design
/// (`Machine::constrained_design`; the default machine: `ConstrainedDesign::with_period`, no
/// pressure limit) with `reanchor_position = false` (the cycle's stroke clock re-anchors the
/// reference).
pub fn fill_design<T: Real>(m: &Machine) -> ConstrainedDesign<T> {
    ConstrainedDesign { reanchor_position: false, ..m.constrained_design() }
}

/// The cycle's design on machine `m`.
///
/// # Errors
/// [`CycleError::Hold`] for the holding profile.
pub fn cycle_design<T: Real>(m: &Machine) -> Result<CycleDesign<T>, CycleError> {
    let hold = HOLD.map(|(p, d)| (T::of_f64(p), T::of_f64(d)));
    Ok(CycleDesign {
        fill: fill_design(m),
        process: ProcessParams::default(),
        switchover: SwitchoverDesign {
            stroke: Some(T::of_f64(SWITCHOVER_STROKE)),
            pressure: None,
            time: None,
        },
        hold: HoldDesign::new(&hold, T::of_f64(BLEND))?,
        stroke_delta: T::of_f64(DEFAULT_STROKE_DELTA),
    })
}

/// The simulated plant: the machine's axis with the melt and cavity of the default process.
pub fn plant<T: Real>(m: &Machine) -> Option<InjectionPlant<T>> {
    let melt = MeltModel::new(ProcessParams::default(), T::of_f64(PLANT_Y_MAX)).ok()?;
    Some(InjectionPlant::new(axis(m)?, melt))
}

/// Why the cycle could not be set up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SetupError {
    /// The axis parameters or the profile were rejected.
    Model,
    /// The filling tracker ([`ConstrainedTracker20::new`] / `with_cache`).
    Fill(DesignError),
    /// The pressure loop (`PressureLoop::new` / `with_gains`).
    PressureLoop,
    /// The cycle (`CycleController::from_parts`).
    Cycle(CycleError),
}

/// The f64 design of the stored constants (host, build.rs): the filling tracker designed by
/// `ConstrainedTracker20::new` on the f64 axis with [`fill_design`] and the pressure loop by
/// `PressureLoop::new` (DARE) with the default hold weights.
///
/// # Errors
/// [`SetupError`] naming the part.
pub fn design_f64(
    m: &Machine,
) -> Result<(ConstrainedTracker20<f64>, PressureLoop<f64>), SetupError> {
    let ts = m.ts;
    let a = axis::<f64>(m).ok_or(SetupError::Model)?;
    let fill = ConstrainedTracker20::new(a, fill_design(m)).map_err(SetupError::Fill)?;
    let base = fill_design::<f64>(m).estimating.base;
    let hold = PressureLoop::new(a, DEFAULT_HOLD_Q, DEFAULT_HOLD_R, ts, base.u_min, base.u_max)
        .map_err(|_| SetupError::PressureLoop)?;
    Ok((fill, hold))
}

/// The cycle in `T` from its parts: the filling tracker from the solver `cache`, Kalman gain
/// and transition (`ConstrainedTracker::with_cache`), the pressure loop from `hold_gain`
/// (`PressureLoop::with_gains`, `[V/(rad/s), V/Pa, V/(Pa s)]`). Nothing is solved.
///
/// # Errors
/// [`SetupError`] naming the part.
pub fn from_parts<T: Real>(
    m: &Machine,
    cache: ConstrainedCache<T, DEFAULT_HORIZON>,
    kalman: SMatrix<T, 5, 4>,
    transition: Option<SMatrix<T, 5, 5>>,
    hold_gain: [T; 3],
) -> Result<CycleController20<T>, SetupError> {
    let ts = T::of_f64(m.ts);
    let a = axis::<T>(m).ok_or(SetupError::Model)?;
    let design = fill_design(m);
    let fill = ConstrainedTracker20::with_cache(a, design, cache, kalman, transition)
        .map_err(SetupError::Fill)?;
    let base = design.estimating.base;
    let hold = PressureLoop::with_gains(a, hold_gain, ts, base.u_min, base.u_max)
        .map_err(|_| SetupError::PressureLoop)?;
    let profile = profile::<T>().ok_or(SetupError::Model)?;
    let design = cycle_design(m).map_err(SetupError::Cycle)?;
    CycleController20::from_parts(fill, hold, profile, design).map_err(SetupError::Cycle)
}

/// The cycle on the host in `T`: [`design_f64`], its constants converted to `T` (as build.rs
/// stores them in f32), then [`from_parts`].
///
/// # Errors
/// [`SetupError`] naming the part.
pub fn host<T: Real>(m: &Machine) -> Result<CycleController20<T>, SetupError> {
    let (fill, hold) = design_f64(m)?;
    let kalman = fill.observer().load_observer().gain().map(T::of_f64);
    let transition = fill.observer().transition().map(|p| p.map(T::of_f64));
    let g = hold.gain().map(T::of_f64);
    from_parts(m, fill.cache().convert::<T>(), kalman, transition, g)
}

/// The cycle in `T` from the constants build.rs stored in f32 (the filling tracker's in
/// [`ConstrainedConstants`], the pressure loop's gain).
///
/// # Errors
/// [`SetupError`] naming the part.
// Not inlined: a function of its own (`imm_firmware::cycle::stored`), the constructor's code
// (the stored-constant checks, the pressure loop's ZOH for its stability check) is counted as
// controller code by the flash split of scripts/firmware.sh instead of as part of `main`.
#[inline(never)]
pub fn stored<T: Real>(
    m: &Machine,
    k: &ConstrainedConstants,
    hold_gain: &[f32; 3],
) -> Result<CycleController20<T>, SetupError> {
    let c = |v: f32| T::of_f64(f64::from(v));
    let (cache, kalman, transition) = k.parts();
    from_parts(m, cache, kalman, transition, hold_gain.map(c))
}

/// Metrics of one cycle.
#[derive(Clone, Copy, Debug)]
pub struct CycleStats<T> {
    /// Controller ticks (the `Done` tick included).
    pub ticks: u32,
    /// Fill ticks (the switchover tick is the first hold tick).
    pub fill_ticks: u32,
    /// Fill velocity RMSE against the profile over stroke \[m/s\] (see the module docs).
    pub rmse_v: T,
    /// Largest |fill velocity error| over stroke \[m/s\].
    pub max_ev: T,
    /// Fill ticks excluded from `rmse_v` because the pressure limit bound the plan.
    pub limited: u32,
    /// Stroke the controller switched over at (its seen stroke) \[m\]; NaN without a switchover.
    pub switchover_y: T,
    /// Time of the switchover \[s\]; NaN without one.
    pub switchover_t: T,
    /// Largest hydraulic pressure of the fill \[Pa\].
    pub peak_fill_pressure: T,
    /// Hold pressure RMSE relative to the setpoint, from [`HOLD_SETTLE`] into each stage.
    pub hold_rmse_rel: T,
    /// Largest hold pressure overshoot relative to the setpoint (rising stages; a falling
    /// stage once its blend is over).
    pub hold_overshoot: T,
    /// Ticks whose command is at a drive limit.
    pub sat: u32,
    /// Ticks with a non-finite measurement or a fallback command of the filling tracker.
    pub fail: u32,
    /// Ticks with a non-finite state or command.
    pub nonfinite: u32,
    /// The controller reported `Phase::Done` within `Timing::cycle_ticks`.
    pub done: bool,
}

/// The cycle in closed loop until the controller reports `Phase::Done` (see the module docs).
pub fn run<T: Real, M: Meter>(
    ctrl: &mut CycleController20<T>,
    plant: &InjectionPlant<T>,
    timing: &Timing,
    meter: &mut M,
) -> CycleStats<T> {
    let ts = T::of_f64(timing.ts);
    let profile = *ctrl.profile();
    let mut x = plant.rest_state(T::zero());
    let (mut sv, mut sh) = (Kahan::default(), Kahan::default());
    let (mut nf, mut nh, mut limited) = (0u32, 0u32, 0u32);
    let (mut sat, mut fail, mut nonfinite) = (0u32, 0u32, 0u32);
    let z = T::zero();
    let (mut max_ev, mut peak, mut over) = (z, T::NAN, T::NAN);
    let (mut ticks, mut done) = (0u32, false);
    let (mut sw_y, mut sw_t, mut p_sw) = (T::NAN, T::NAN, T::NAN);
    let settle = T::of_f64(HOLD_SETTLE);
    let blend = T::of_f64(BLEND);
    let hold = HOLD.map(|(p, d)| (T::of_f64(p), T::of_f64(d)));
    for k in 0..timing.cycle_ticks {
        // k < 2^24: exact in f32, one int-to-float conversion.
        let t = ts * nalgebra::convert::<f32, T>(k as f32);
        let y = SVector::<T, 4>::new(x[0], x[1], x[2], x[3]);
        let out = meter.measure(Slot::Controller, || {
            black_box(&mut *ctrl).update(&black_box(y), black_box(t))
        });
        ticks += 1;
        if !(x.iter().all(|v| v.finite()) && out.u.finite()) {
            nonfinite += 1;
        }
        sat += u32::from(!matches!(out.saturation, Saturation::None));
        let fallback = out.fill.is_some_and(|f| matches!(f.solve, Solve::Fallback(_)));
        fail += u32::from(!out.measurement_ok || fallback);
        if let Some(ev) = out.switchover {
            sw_y = ev.y;
            sw_t = ev.t;
            p_sw = ev.p;
        }
        match out.phase {
            Phase::Fill => {
                if !(x[1] <= peak) {
                    peak = x[1];
                }
                if out.fill.is_some_and(|f| f.pressure_limited) {
                    limited += 1;
                } else {
                    let e = x[3] - profile.sample(profile.time_at_stroke(x[2])).y[1];
                    sv.add(e * e);
                    nf += 1;
                    if !(e.abs() <= max_ev) {
                        max_ev = e.abs();
                    }
                }
            }
            Phase::Hold => {
                let th = t - sw_t;
                let (mut tb, mut i) = (z, 0);
                while i + 1 < hold.len() && th >= tb + hold[i].1 {
                    tb += hold[i].1;
                    i += 1;
                }
                let ps = hold[i].0;
                let e = (x[1] - ps) / ps;
                let before = if i == 0 { p_sw } else { hold[i - 1].0 };
                if (ps >= before || th >= tb + blend) && !(e <= over) {
                    over = e;
                }
                if th >= tb + settle {
                    sh.add(e * e);
                    nh += 1;
                }
            }
            Phase::Done => {
                done = true;
                break;
            }
        }
        let u = SVector::<T, 1>::new(out.u);
        x = rk4_substeps(plant, &x, &u, ts, timing.substeps);
    }
    let rms = |s: Kahan<T>, n: u32| {
        if n == 0 { T::NAN } else { (s.value() / nalgebra::convert::<f32, T>(n as f32)).sqrt() }
    };
    CycleStats {
        ticks,
        fill_ticks: nf + limited,
        rmse_v: rms(sv, nf),
        max_ev,
        limited,
        switchover_y: sw_y,
        switchover_t: sw_t,
        peak_fill_pressure: peak,
        hold_rmse_rel: rms(sh, nh),
        hold_overshoot: over,
        sat,
        fail,
        nonfinite,
        done,
    }
}
