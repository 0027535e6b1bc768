//! The whole injection stroke (issue 21): filling by path following over stroke, the
//! velocity-to-pressure switchover, and holding-pressure control (see [`CycleController`]).

mod clock;
mod hold;
mod status;
mod switchover;

pub use clock::{ClockTick, DEFAULT_STROKE_DELTA, StrokeClock, StrokeIndex};
pub use hold::{
    DEFAULT_HOLD_Q, DEFAULT_HOLD_R, HOLD_DESIGN_POSITION, HOLD_SCALE, HoldTick, PressureLoop,
    hold_design_model,
};
pub use status::{CycleError, CycleOutput, Phase};
pub use switchover::{
    PRESSURE_LEAD, Switchover, SwitchoverDesign, SwitchoverEvent, SwitchoverMode,
};

use super::constrained::{ConstrainedDesign, ConstrainedTracker, DEFAULT_HORIZON, FlatPreview};
use super::status::Saturation;
use crate::estimate::ExtendedObserver;
use crate::plant::ImmServo;
use crate::process::{MeltModel, ProcessParams};
use crate::reference::{FlatSample, HoldProfile, MAX_STAGES, VelocityProfile};
use crate::scalar::{Real, c};
use nalgebra::SVector;

/// The holding phase's design: the pressure profile and the pressure loop's LQR weights
/// (see [`PressureLoop`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoldDesign<T> {
    /// The holding-pressure profile (hydraulic pressure over time since the switchover).
    pub profile: HoldProfile<T>,
    /// State weights of `(x1, x2, z)`, scaled ([`DEFAULT_HOLD_Q`]).
    pub q: [T; 3],
    /// Input weight `r`, `R = (r/2) ts` ([`DEFAULT_HOLD_R`]).
    pub r: T,
}

impl<T: Real> HoldDesign<T> {
    /// `profile` with the default weights [`DEFAULT_HOLD_Q`], [`DEFAULT_HOLD_R`].
    pub fn with_profile(profile: HoldProfile<T>) -> Self {
        Self { profile, q: DEFAULT_HOLD_Q.map(c::<T>), r: c(DEFAULT_HOLD_R) }
    }

    /// The holding profile of `stages` `(pressure Pa, duration s)` with blends of `blend`
    /// seconds ([`HoldProfile::new`]) and the default weights.
    ///
    /// # Errors
    /// [`CycleError::Hold`] naming the profile's field.
    pub fn new(stages: &[(T, T)], blend: T) -> Result<Self, CycleError> {
        HoldProfile::new(stages, blend).map(Self::with_profile).map_err(CycleError::Hold)
    }
}

/// The design of a [`CycleController`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleDesign<T> {
    /// The filling controller's design (its `reanchor_position` is set to `false`: the stroke
    /// clock re-anchors the reference).
    pub fill: ConstrainedDesign<T>,
    /// The controller's process model (nominal parameters).
    pub process: ProcessParams<T>,
    /// When the fill ends.
    pub switchover: SwitchoverDesign<T>,
    /// The holding phase.
    pub hold: HoldDesign<T>,
    /// Half-width of the stroke clock's window \[m\] ([`DEFAULT_STROKE_DELTA`]).
    pub stroke_delta: T,
}

/// A velocity profile previewed from the stroke clock: `sample(t') = profile(t' - t + tau)`.
struct ClockPreview<'a, T> {
    profile: &'a VelocityProfile<T>,
    shift: T,
}

impl<T: Real> FlatPreview<T> for ClockPreview<'_, T> {
    #[inline]
    fn sample(&self, t: T) -> FlatSample<T> {
        self.profile.sample(t + self.shift)
    }
}

impl<T: Real> StrokeIndex<T> for VelocityProfile<T> {
    #[inline]
    fn time_at_stroke(&self, y: T) -> T {
        VelocityProfile::time_at_stroke(self, y)
    }
}

/// Time constant of the online resistance identification \[s\] (see [`CycleController`]):
/// slower than the melt's own time constants (2-14 ms) and the load estimate's, so that a
/// velocity change's transient is not taken for a resistance error; fast enough to settle
/// within the first stage (30 mm/s for 5 mm is 170 ms). 5 ms made the plate cycle with sensor
/// noise and no velocity sensor track at 7.7 mm/s (the load estimate there averages over tens
/// of milliseconds).
const RESISTANCE_ADAPTATION_TIME: f64 = 0.02;

/// Regularisation of the resistance identification \[N\]: below this sensitivity of the
/// melt force (`A_s s`, at rest and in the first millimetres) the step fades out, so that the
/// load estimate's noise is not divided by a vanishing sensitivity.
const RESISTANCE_ADAPTATION_FORCE: f64 = 100.0;

/// Bounds of the identified resistance scale \[-\]: a model more than a factor 2 off is a
/// wrong model, not a mismatch to be learned; the bound keeps a load estimate disturbed by
/// something else (a load step, a mass error) from driving the model to absurd values.
const RESISTANCE_SCALE_BOUNDS: [f64; 2] = [0.5, 2.0];

/// The cycle controller with the default horizon.
pub type CycleController20<T> = CycleController<T, DEFAULT_HORIZON>;

/// The injection cycle of a molding machine: filling over stroke, switchover, holding
/// pressure (issue 21; design note of the issue, section 3).
///
/// # Filling (path following over stroke)
/// 1. Stroke clock ([`StrokeClock`]): the velocity profile (built with `stop = false`, so
///    that its last stage runs on at its velocity until the switchover; a profile that stops
///    ends the fill at rest) is sampled at its own time `tau`,
///    `tau_k = clamp(tau_{k-1} + ts, tau(y - delta), tau(y + delta))`, with `tau(y)` the
///    profile's [`VelocityProfile::time_at_stroke`] and `y` the stroke seen this tick (below);
///    the horizon of the [`ConstrainedTracker`] is the profile at `tau + j ts`.
/// 2. Known load: the controller's [`MeltModel`] (nominal process parameters) is integrated
///    once per tick (RK2, [`MeltModel::step`]) from the filter's `y_hat, v_hat`, open loop;
///    `[F, F', F''] =` [`MeltModel::reference_load`] at the reference velocity and
///    acceleration of `tau` (see below for the pressure limit) enters the tracker's
///    reference load over the horizon as the
///    Taylor polynomial `F_j = F + F' j ts + F'' (j ts)^2/2` (`F'_j = F' + F'' j ts`,
///    `F''_j = F''`), and the filter predicts with `F`
///    ([`ConstrainedTracker::update_with_load`]); the filter's load `d` then carries only the
///    model mismatch. While the pressure limit binds the plan (the last tick's
///    [`ConstrainedStatus::pressure_limited`](crate::control::ConstrainedStatus)) and
///    the estimated velocity `v_hat` is below the profile's, the axis cannot follow the
///    profile: the load is evaluated at `v_hat` with zero acceleration instead, the melt
///    load of the motion the limit allows. Evaluated at the profile's velocity, it would
///    make the plan predict a melt pressure rising faster than it does, and the limited
///    stretch would turn into a limit cycle between `u_min` and a pulse.
///    The known load is the model's at the middle of the coming period (`F_j` at
///    `h = (j + 1/2) ts`): the command is held over the period, and the filter's prediction
///    over it sees the mean melt force, not the force at its start (a load estimate biased
///    by `F' ts / 2`, about 50 N on a deceleration from 100 mm/s, otherwise).
/// 3. Resistance identification: the mismatch of the model's flow resistance is the one
///    that matters along the whole fill (the melt's viscous load, 16-36 times the axis's own
///    damping, scales with it), and the load estimate `d`, a random walk, cannot supply its
///    rate: with `R` 30 % off, every velocity change leaves a velocity error of several mm/s
///    while `d` catches up (+3.1 mm/s after 60 -> 100 mm/s with the model's `R` 1/0.7 of the
///    plant's). The controller therefore scales both resistances of its model by `k`,
///    identified from `d` by a normalised gradient step per filling tick,
///    `k <- k (1 + (ts / T_a) d phi_r / (phi_r^2 + phi_b^2 + F_0^2))`, with
///    `phi = A_s [d p_m / d ln k_r, d p_m / d ln k_b]` the model's sensitivities
///    ([`MeltModel::sensitivity_step`]), `T_a` = 20 ms, `F_0` = 100 N and `k` within
///    `[0.5, 2]`. The bulk modulus's sensitivity `phi_b` is in the norm only: it is nonzero
///    in the transients, where the lagging `d` carries the bulk modulus's error too, and fades
///    the step there; the bulk modulus itself is not identified (only transients excite it,
///    and from the lagging `d` its estimate went the wrong way in a 30 % case). A steady
///    filling flow makes `phi_r = A_s (p_m - p_c)`, so `k` converges to the plant's
///    resistance over the model's within a few `T_a` (0.700 for a model 1/0.7 of the plant's,
///    1.301 for 1.3); with the cavity full `phi_r` vanishes and `k` stays. `k` restarts at 1
///    with [`Self::reset`] ([`Self::resistance_scale`]).
/// 4. Stage: the profile stage the stroke has reached (see "Stages" below).
///
/// # Switchover
/// Checked on every filling tick before the fill command ([`Switchover::check`]), on the
/// stroke and pressure *seen*: the stroke measured where that sensor is declared
/// ([`KalmanDesign::sensors`](crate::estimate::KalmanDesign)) and finite, else the last
/// estimate (extrapolated by `v_hat ts`); the pressure the filter's estimate `x2_hat` of the
/// last tick extrapolated by its change over that tick (on top of the criterion's own half
/// tick, [`PRESSURE_LEAD`]). The raw pressure reading is not used: with the sensor noise of
/// the filter's design (20 kPa, 0.8 % of a 2.5 MPa threshold) it crossed the threshold at a
/// true 2.4684 MPa (-1.26 %) on the pressure-switchover cycle of `tests/cycle.rs`; the
/// estimate at 2.4962 MPa (-0.15 %). The switchover tick is the first holding tick.
///
/// # Stages
/// A stage starts when the stroke seen reaches its stroke ([`VelocityProfile::stage_strokes`]):
/// until then the clock is held at the stage's entry blend (`tau <= t_i`, the reference
/// runs on at the stage before at its plateau), and from then on it is at least there (`tau
/// >= t_i`, [`StrokeClock::constrain`]). Without this gate a stage started where the clock
/// reached it, up to `delta + v ts` from its stroke (0.095 mm at 90 mm/s with the axis
/// leading by `delta` after an acceleration); with it within `v ts` plus the stroke reading.
///
/// # Holding
/// The [`PressureLoop`] along the [`HoldProfile`] started at the switchover pressure, on the
/// estimate of a copy of the tracker's filter ([`ExtendedObserver`]) taken at the
/// switchover, which keeps predicting with the applied command and the known melt force and
/// correcting with the measurements. Bumpless: the loop's integral starts so that the first
/// holding command equals the last filling command ([`PressureLoop::start`]). After the
/// profile's duration the phase is [`Phase::Done`] and the loop keeps holding the last
/// pressure.
///
/// # Every tick
/// Infallible and panic-free; the command is always within `[u_min, u_max]`. A non-finite
/// measured entry or time holds the last command (`measurement_ok = false`) while the filter
/// coasts on its model with that command.
///
/// # Measured (`tests/cycle.rs`)
/// On the injection plant with the melt and cavity ([`InjectionPlant`](crate::process::InjectionPlant);
/// RK4, five substeps of 0.1 ms per 0.5 ms tick, all four axis states measured), the default
/// [`ConstrainedDesign::with_period`] and the default process model:
///
/// | cycle | fill velocity RMSE over stroke | stage error | switchover | hold overshoot | hold RMSE after 50 ms |
/// |---|---|---|---|---|---|
/// | plate, 60 mm/s x 40 mm, 30 x 25, 62 mm, 3 MPa x 0.5 s | 0.1585 mm/s | +0.004 mm | +0.0082 mm | 0.273 % | 0.0154 % |
/// | the same, controller in f32 | 0.1588 mm/s | +0.004 mm | +0.0086 mm | 0.226 % | 0.0337 % |
/// | plate, `beta_m` and `R` of the plant +-30 % (8 cases) | <= 0.488 mm/s | <= 0.029 mm | <= +0.012 mm | <= 1.16 % | <= 0.020 % |
/// | five stages with `p_max` 2.6 MPa (30/60/100/50/25 mm/s) | 0.5643 mm/s outside the limit | <= 0.039 mm | +0.0083 mm | 0.353 % | 0.031 % |
/// | the same, `beta_m` and `R` of the plant +-30 % (8 cases) | <= 0.910 mm/s outside the limit | <= 0.027 mm | <= +0.012 mm | <= 0.90 % | <= 0.034 % |
///
/// The five-stage cycle peaks at +0.006 % of `p_max`, at most +0.15 % over the eight process
/// cases (with the flow resistance 30 % below the model's the limit is not reached). With the
/// mismatch on either side (`crates/imm-sim/tests/cycle.rs`, 16 cases per shipped cycle) the
/// fill tracks to <= 0.910 mm/s (five stages), <= 0.488 mm/s (plate, rising hold profile) and
/// <= 0.564 mm/s (pressure switchover), every stage within 0.043 mm; without the resistance
/// identification and the stage gate the five-stage cycle's worst case was 1.042 mm/s (model
/// `beta_m` 1/1.3 and `R` 1/0.7 of the plant's; 0.707 with them) and its stage error 0.087 mm.
/// The largest remaining errors are where the pump is at `u_min` = 0: leaving the pressure
/// limit into the deceleration to 50 mm/s (the axis, held at 86 mm/s, meets the profile's
/// blend at its steepest), and a deceleration after a stage the melt's resistance makes a
/// high-pressure one.
///
/// Cost per filling tick: the constrained tracker's tick, one [`MeltModel::reference_load`],
/// one RK2 step of the melt model, one [`MeltModel::sensitivity_step`] and the
/// identification step (about 40 operations), two [`VelocityProfile::time_at_stroke`]; per
/// holding tick: the filter's prediction and correction, the pressure loop (about 30
/// operations) and the melt step.
#[derive(Clone, Copy, Debug)]
pub struct CycleController<T, const N: usize> {
    fill: ConstrainedTracker<T, N>,
    melt_model: MeltModel<T>,
    profile: VelocityProfile<T>,
    stage_times: [T; MAX_STAGES],
    stage_strokes: [T; MAX_STAGES],
    n_stages: usize,
    /// The filling stage the stroke has reached.
    fill_stage: usize,
    /// The pressure estimate of the tick before the last \[Pa\].
    p_hat_prev: T,
    clock: StrokeClock<T>,
    switchover: Switchover<T>,
    hold_profile: HoldProfile<T>,
    pressure: PressureLoop<T>,
    observer: ExtendedObserver<T>,
    sensors: [bool; 4],
    ts: T,
    u_min: T,
    u_max: T,
    phase: Phase,
    event: Option<SwitchoverEvent<T>>,
    hold_started: bool,
    melt: [T; 2],
    u_prev: T,
    estimate: SVector<T, 5>,
    /// The last filling tick's plan was bound by the pressure limit.
    limited: bool,
    /// The identified scale of the model's flow resistances (1 = the design's).
    r_scale: T,
    /// Sensitivities of the model's melt pressure to the logs of its resistance and bulk
    /// modulus scales \[Pa\] ([`MeltModel::sensitivity_step`]).
    sens: [T; 2],
}

impl<T: Real, const N: usize> CycleController<T, N> {
    /// Builds the cycle for the controller's model `axis`, the filling velocity `profile`
    /// (over its own time; `stop = false`, see the type's docs) and `design`. The melt model
    /// is validated up to the switchover stroke (or the profile's stroke without one).
    ///
    /// # Errors
    /// [`CycleError`] naming the part at fault.
    pub fn new(
        axis: ImmServo<T>,
        profile: VelocityProfile<T>,
        design: CycleDesign<T>,
    ) -> Result<Self, CycleError> {
        let fill_design = ConstrainedDesign { reanchor_position: false, ..design.fill };
        let fill = ConstrainedTracker::new(axis, fill_design).map_err(CycleError::Fill)?;
        let base = fill_design.estimating.base;
        let ts = fill_design.estimating.ts;
        let pressure =
            PressureLoop::new(axis, design.hold.q, design.hold.r, ts, base.u_min, base.u_max)
                .map_err(CycleError::PressureLoop)?;
        Self::from_parts(fill, pressure, profile, design)
    }

    /// The cycle from parts built elsewhere (firmware: a tracker from
    /// [`ConstrainedTracker::with_cache`] and a pressure loop from
    /// [`PressureLoop::with_gains`]; nothing is solved). The tracker's design should have
    /// `reanchor_position = false`; the pressure loop must use its period and drive limits.
    ///
    /// # Errors
    /// [`CycleError`] for the switchover, the stroke window or the process model.
    pub fn from_parts(
        fill: ConstrainedTracker<T, N>,
        pressure: PressureLoop<T>,
        profile: VelocityProfile<T>,
        design: CycleDesign<T>,
    ) -> Result<Self, CycleError> {
        let switchover = Switchover::new(design.switchover).ok_or(CycleError::Switchover)?;
        let clock = StrokeClock::new(design.stroke_delta).ok_or(CycleError::StrokeDelta)?;
        let y_max = design.switchover.stroke.unwrap_or_else(|| profile.stroke());
        let melt_model = MeltModel::new(design.process, y_max).map_err(CycleError::Process)?;
        Ok(Self::assemble(fill, melt_model, profile, clock, switchover, design.hold, pressure))
    }

    fn assemble(
        fill: ConstrainedTracker<T, N>,
        melt_model: MeltModel<T>,
        profile: VelocityProfile<T>,
        clock: StrokeClock<T>,
        switchover: Switchover<T>,
        hold: HoldDesign<T>,
        pressure: PressureLoop<T>,
    ) -> Self {
        let (stage_times, n) = profile.stage_times();
        let (stage_strokes, _) = profile.stage_strokes();
        let n_stages = n.min(MAX_STAGES);
        let d = fill.design();
        let base = d.estimating.base;
        Self {
            observer: *fill.observer(),
            sensors: d.estimating.estimator.sensors,
            ts: d.estimating.ts,
            u_min: base.u_min,
            u_max: base.u_max,
            fill,
            melt_model,
            profile,
            stage_times,
            stage_strokes,
            n_stages,
            fill_stage: 0,
            p_hat_prev: T::NAN,
            clock,
            switchover,
            hold_profile: hold.profile,
            pressure,
            phase: Phase::Fill,
            event: None,
            hold_started: false,
            melt: [T::zero(); 2],
            u_prev: base.u_min,
            estimate: SVector::zeros(),
            limited: false,
            r_scale: T::one(),
            sens: [T::zero(); 2],
        }
    }

    /// One control tick at time `t` \[s\] (since the start of the cycle) with the measurements
    /// `y` (SI; entries of undeclared sensors are ignored). See the type's docs.
    pub fn update(&mut self, y: &SVector<T, 4>, t: T) -> CycleOutput<T> {
        let measured_ok = t.finite() && (0..4).all(|i| !self.sensors[i] || y[i].finite());
        let melt = self.melt;
        let mut out = CycleOutput {
            u: self.u_prev,
            phase: self.phase,
            stage: 0,
            tau: self.clock.tau(),
            switchover: self.event,
            fill: None,
            hold_reference: T::NAN,
            melt,
            estimate: self.estimate,
            saturation: Saturation::None,
            measurement_ok: measured_ok,
            clock_clamped: false,
        };
        if self.phase == Phase::Fill {
            let (y_seen, p_seen) = self.seen(y);
            if let Some(ev) = self.switchover.check(y_seen, p_seen, t) {
                self.event = Some(ev);
                self.phase = Phase::Hold;
                out.switchover = self.event;
                out.phase = Phase::Hold;
            } else {
                self.fill_tick(y, t, y_seen, measured_ok, &mut out);
            }
        }
        if self.phase != Phase::Fill {
            self.hold_tick(y, t, measured_ok, &mut out);
        }
        let u = clamp(out.u, self.u_min, self.u_max);
        out.u = u;
        out.saturation = if u <= self.u_min {
            Saturation::Low
        } else if u >= self.u_max {
            Saturation::High
        } else {
            Saturation::None
        };
        self.u_prev = u;
        out
    }

    /// The stroke and pressure the switchover and the clock see: the stroke measured where
    /// declared and finite, else the last estimate extrapolated by one period; the pressure
    /// the filter's estimate of the last tick extrapolated by its change over that tick (type
    /// docs, "Switchover").
    fn seen(&self, y: &SVector<T, 4>) -> (T, T) {
        let e = &self.estimate;
        let ys = if self.sensors[2] && y[2].finite() { y[2] } else { e[2] + e[3] * self.ts };
        let ps = if self.p_hat_prev.finite() { e[1] + (e[1] - self.p_hat_prev) } else { e[1] };
        (ys, ps)
    }

    fn fill_tick(
        &mut self,
        y: &SVector<T, 4>,
        t: T,
        y_seen: T,
        ok: bool,
        out: &mut CycleOutput<T>,
    ) {
        let ts = self.ts;
        let tick = self.clock.advance(&self.profile, y_seen, ts);
        // The stage gate: a stage starts when the stroke reaches it; until then the clock
        // waits at its entry blend, and once it has the clock is moved there.
        while self.fill_stage + 1 < self.n_stages
            && y_seen >= self.stage_strokes[self.fill_stage + 1]
        {
            self.fill_stage += 1;
        }
        let stage = self.fill_stage;
        let next = if stage + 1 < self.n_stages { self.stage_times[stage + 1] } else { T::MAX };
        self.clock.constrain(self.stage_times[stage], next);
        let tau = self.clock.tau();
        out.tau = tau;
        out.clock_clamped = tick.clamped;
        out.stage = stage as u8;
        let s0 = self.profile.sample(tau);
        let (v_ref, a_ref) = self.load_velocity(s0.y[1], s0.y[2]);
        let model = self.model();
        let [f0, f1, f2] = model.reference_load(y_seen, v_ref, a_ref, self.melt);
        let half = c::<T>(0.5);
        let known = move |j: usize| {
            let h = (T::of_f64(j as f64) + half) * ts;
            [f0 + (f1 + f2 * h * half) * h, f1 + f2 * h, f2]
        };
        let est = if ok {
            let preview = ClockPreview { profile: &self.profile, shift: tau - t };
            let o = self.fill.update_with_load(y, &preview, t, &known);
            out.u = o.u;
            out.fill = Some(o.status);
            self.limited = o.status.pressure_limited;
            o.estimate
        } else {
            let e = self.fill.observe(y, self.u_prev, f0);
            out.u = self.u_prev;
            SVector::<T, 5>::new(e.x[0], e.x[1], e.x[2], e.x[3], e.load)
        };
        if ok {
            self.identify_resistance(&model, est[4], est[2], est[3]);
        }
        self.set_estimate(est, out);
    }

    /// The controller's process model with the identified resistance.
    fn model(&self) -> MeltModel<T> {
        self.melt_model.with_resistance_scale(self.r_scale)
    }

    /// One step of the resistance identification (type docs) from the load estimate `d` \[N\]
    /// of this tick, then the sensitivities over the period at the stroke `y` \[m\] and the
    /// velocity `v` \[m/s\].
    fn identify_resistance(&mut self, model: &MeltModel<T>, d: T, y: T, v: T) {
        let a_s = model.params().a_s;
        let [phi_r, phi_b] = [a_s * self.sens[0], a_s * self.sens[1]];
        let fm = c::<T>(RESISTANCE_ADAPTATION_FORCE);
        let norm = phi_r * phi_r + phi_b * phi_b + fm * fm;
        let step = d * phi_r * self.ts / (c::<T>(RESISTANCE_ADAPTATION_TIME) * norm);
        let k = self.r_scale * (T::one() + step);
        if k.finite() {
            let [lo, hi] = RESISTANCE_SCALE_BOUNDS;
            self.r_scale = clamp(k, c(lo), c(hi));
        }
        self.sens = model.sensitivity_step(y, v, self.melt, self.sens, self.ts);
    }

    /// The velocity and acceleration the known melt load is evaluated at: the profile's,
    /// unless the pressure limit bound the last plan and the axis runs below the profile's
    /// velocity; then the axis cannot follow the profile, and the melt is loaded by the
    /// velocity it does run at (`v_hat`, acceleration zero).
    fn load_velocity(&self, v_d: T, a_d: T) -> (T, T) {
        let v_hat = self.estimate[3];
        if self.limited && v_hat.finite() && v_hat < v_d { (v_hat, T::zero()) } else { (v_d, a_d) }
    }

    fn hold_tick(&mut self, y: &SVector<T, 4>, t: T, ok: bool, out: &mut CycleOutput<T>) {
        let ev = match self.event {
            Some(ev) => ev,
            None => return,
        };
        if !self.hold_started {
            // The tracker's filter as the last filling tick left it (known force included).
            self.observer = *self.fill.observer();
        }
        self.observer.predict(self.u_prev);
        let z = T::zero();
        let sample = FlatSample { y: [self.estimate[2], z, z, z, z] };
        self.observer.correct(y, &sample);
        let e = self.observer.estimate();
        let x = [e.x[0], e.x[1], e.x[2], e.x[3]];
        // Time since the switchover; a non-finite t keeps the last reference time.
        let th = if t.finite() { t - ev.t } else { z };
        let r = self.hold_profile.sample(ev.p, th);
        out.hold_reference = r[0];
        out.stage = self.hold_profile.stage_at(th) as u8;
        if !self.hold_started {
            self.pressure.start(x, r, self.u_prev);
            self.hold_started = true;
        }
        out.u = if ok { self.pressure.update(x, r).u } else { self.u_prev };
        if th >= self.hold_profile.duration() {
            self.phase = Phase::Done;
        }
        out.phase = self.phase;
        let force = self.melt_model.force(self.melt);
        self.set_estimate(SVector::<T, 5>::new(x[0], x[1], x[2], x[3], e.load), out);
        // The next prediction's known force: the mean of the melt force over the period
        // (trapezoid of the model's states at its ends).
        let next = self.melt_model.force(self.melt);
        self.observer.set_known_force((force + next) * c::<T>(0.5));
    }

    /// Records the estimate and advances the melt model over the period from it.
    fn set_estimate(&mut self, est: SVector<T, 5>, out: &mut CycleOutput<T>) {
        out.estimate = est;
        self.p_hat_prev = self.estimate[1];
        self.estimate = est;
        let model = self.model();
        let next = model.step(est[2], est[3], self.melt, self.ts);
        if next[0].finite() && next[1].finite() {
            self.melt = next;
        }
    }

    /// Back to the start of a cycle: filling, `tau = 0`, melt at rest, filter restarted.
    pub fn reset(&mut self) {
        self.fill.reset();
        self.clock.reset();
        self.fill_stage = 0;
        self.p_hat_prev = T::NAN;
        self.switchover.reset();
        self.pressure.reset();
        self.phase = Phase::Fill;
        self.event = None;
        self.hold_started = false;
        self.melt = [T::zero(); 2];
        self.u_prev = self.u_min;
        self.estimate = SVector::zeros();
        self.limited = false;
        self.r_scale = T::one();
        self.sens = [T::zero(); 2];
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The switchover, once it happened.
    pub fn switchover_event(&self) -> Option<SwitchoverEvent<T>> {
        self.event
    }

    /// The filling controller.
    pub fn tracker(&self) -> &ConstrainedTracker<T, N> {
        &self.fill
    }

    /// The holding-pressure loop.
    pub fn pressure_loop(&self) -> &PressureLoop<T> {
        &self.pressure
    }

    /// The controller's process model.
    pub fn melt_model(&self) -> &MeltModel<T> {
        &self.melt_model
    }

    /// The identified scale of the process model's flow resistances \[-\] (1 at the start of
    /// a cycle; see the type's docs).
    pub fn resistance_scale(&self) -> T {
        self.r_scale
    }

    /// The controller's melt state `[p_m (Pa), v_f (m^3)]`.
    pub fn melt(&self) -> [T; 2] {
        self.melt
    }

    /// The filling profile.
    pub fn profile(&self) -> &VelocityProfile<T> {
        &self.profile
    }

    /// The holding profile.
    pub fn hold_profile(&self) -> &HoldProfile<T> {
        &self.hold_profile
    }

    /// The profile time \[s\] at which each filling stage's entry blend starts, and their
    /// number.
    pub fn stage_times(&self) -> (&[T; MAX_STAGES], usize) {
        (&self.stage_times, self.n_stages)
    }
}

#[inline]
fn clamp<T: Real>(u: T, lo: T, hi: T) -> T {
    // A non-finite command (never produced by the parts) falls to `lo`: the pump stops.
    if !(u > lo) {
        lo
    } else if u > hi {
        hi
    } else {
        u
    }
}
