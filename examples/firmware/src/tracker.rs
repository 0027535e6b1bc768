//! The real controllers (`imm_core::RobustTracker`, `EstimatingTracker`, `ConstrainedTracker20`)
//! behind the closed loop's [`TickController`],
//! generic over `T: Real` so that the firmware (f32) and the host reference (f64, f32) share it.
//! Firmware: cargo feature `tracker`. Host (`examples/firmware_reference.rs`): included with
//! `#[path = "firmware/src/tracker.rs"] mod tracker;` once `imm_core::control` is final.

use crate::machine::Machine;
use crate::scenario::{TickController, TickOutput};
use imm_core::control::{ConstrainedCache, DEFAULT_HORIZON, Saturation, Solve};
use imm_core::{
    ConstrainedTracker20, DesignError, EstimatingTracker, FlatReference, FlatSample, GainPolicy,
    ImmServo, Real, RobustTracker, VelocityProfile,
};
use nalgebra::{SMatrix, SVector};

impl<T: Real> TickController<T> for RobustTracker<T> {
    #[inline]
    fn update(
        &mut self,
        _t: T,
        x: &SVector<T, 4>,
        _s: &FlatSample<T>,
        r: &FlatReference<T>,
    ) -> TickOutput<T> {
        let o = RobustTracker::update(self, x, r);
        TickOutput { u: o.u, saturated: o.status.saturated(), failed: o.status.riccati_failed() }
    }
}

/// The estimating tracker (Kalman filter of state and load, ZOH gain): one RK4 step of the
/// 5-state model, the filter correction, a flat reference with the load estimate and the
/// feedback per tick; all four states measured.
impl<T: Real> TickController<T> for EstimatingTracker<T> {
    #[inline]
    fn update(
        &mut self,
        _t: T,
        x: &SVector<T, 4>,
        s: &FlatSample<T>,
        _r: &FlatReference<T>,
    ) -> TickOutput<T> {
        let o = EstimatingTracker::update(self, x, s).tick;
        TickOutput { u: o.u, saturated: o.status.saturated(), failed: !o.status.measurement_ok }
    }
}

/// The estimating design of machine `m` (`Machine::estimating_design`), designed in f64 on
/// the machine's f64 axis (on the host, as build.rs designs the firmware's constants; the
/// firmware uses the same design from constants, see [`estimating_stored`]) and run on `plant`.
///
/// # Errors
/// [`DesignError`] if the design is rejected.
#[allow(dead_code)] // the firmware builds from the stored gains instead
pub fn estimating<T: Real>(
    plant: &ImmServo<T>,
    m: &Machine,
) -> Result<EstimatingTracker<T>, DesignError> {
    let d = estimating_f64(m)?;
    let gain = d.gain().map(T::of_f64);
    let kalman = d.observer().gain().map(T::of_f64);
    EstimatingTracker::with_gains(*plant, m.estimating_design::<T>(), gain, kalman)
}

/// The estimating tracker of machine `m` designed in f64 (the source of the stored gains).
///
/// # Errors
/// [`DesignError`] if the design is rejected (`DesignError::DesignPoint` for the axis).
#[allow(dead_code)] // the firmware builds from the stored gains instead
pub fn estimating_f64(m: &Machine) -> Result<EstimatingTracker<f64>, DesignError> {
    let model = ImmServo::new(m.plant).map_err(|_| DesignError::DesignPoint)?;
    EstimatingTracker::new(model, m.estimating_design::<f64>())
}

/// The estimating tracker from gains designed offline (`GAIN`, `KALMAN_GAIN` in f32, written
/// by the firmware's build.rs from the f64 design): no Riccati equation is solved on the target.
///
/// # Errors
/// [`DesignError`] if the stored gains are rejected.
#[allow(dead_code)] // the host reference designs with `estimating` instead
pub fn estimating_stored<T: Real>(
    plant: &ImmServo<T>,
    m: &Machine,
    gain: &[f32; 4],
    kalman: &[[f32; 4]; 5],
) -> Result<EstimatingTracker<T>, DesignError> {
    let c = |v: f32| T::of_f64(f64::from(v));
    let gain = nalgebra::SMatrix::<T, 1, 4>::from_fn(|_, j| c(gain[j]));
    let kalman = nalgebra::SMatrix::<T, 5, 4>::from_fn(|i, j| c(kalman[i][j]));
    EstimatingTracker::with_gains(*plant, m.estimating_design::<T>(), gain, kalman)
}

/// The controller with machine `m`'s paper design (`Machine::paper_design`; the default
/// machine: docs/model.md section 6) and gain `policy`, on the same model as the simulated
/// plant (no model mismatch in this scenario).
///
/// # Errors
/// [`DesignError`] if the design is rejected.
pub fn tracker<T: Real>(
    plant: &ImmServo<T>,
    m: &Machine,
    policy: GainPolicy,
) -> Result<RobustTracker<T>, DesignError> {
    RobustTracker::new(*plant, m.paper_design::<T>(policy))
}

/// The constrained tracker (`ConstrainedTracker20`: model-predictive control over 20 ticks,
/// ADMM with the cached Riccati recursion, the extended observer: the estimating tracker's
/// Kalman filter of state and load with the equilibrium start and the mass estimate) with the
/// profile it previews: each tick samples the reference itself at `t, t + ts, ..., t + 20 ts`.
pub struct Constrained<'a, T: Real> {
    /// The controller.
    pub tracker: ConstrainedTracker20<T>,
    /// The reference it previews (the scenario's vd1).
    pub profile: &'a VelocityProfile<T>,
    /// Ticks that needed the ADMM (a constraint active on the unconstrained plan).
    #[allow(dead_code)] // the counters are reported by the firmware, not the host reference
    pub admm_ticks: u32,
    /// ADMM iterations summed over the run.
    #[allow(dead_code)]
    pub iterations: u32,
    /// Ticks that stopped at the iteration limit (a feasible, not optimal, command).
    #[allow(dead_code)]
    pub iteration_limit: u32,
}

impl<'a, T: Real> Constrained<'a, T> {
    /// Wraps `tracker` to preview `profile`.
    pub fn new(tracker: ConstrainedTracker20<T>, profile: &'a VelocityProfile<T>) -> Self {
        Self { tracker, profile, admm_ticks: 0, iterations: 0, iteration_limit: 0 }
    }
}

/// `saturated`: the applied command is at a drive limit (the plan itself respects the limits,
/// so there is no unsaturated command to clip); `failed`: a fallback command (non-finite
/// estimate, reference or ADMM iterate) or a non-finite measurement.
impl<T: Real> TickController<T> for Constrained<'_, T> {
    fn update(
        &mut self,
        t: T,
        x: &SVector<T, 4>,
        _s: &FlatSample<T>,
        _r: &FlatReference<T>,
    ) -> TickOutput<T> {
        let o = self.tracker.update(x, self.profile, t);
        let st = o.status;
        if !matches!(st.solve, Solve::Unconstrained | Solve::Fallback(_)) {
            self.admm_ticks += 1;
            self.iterations += st.iterations;
        }
        self.iteration_limit += u32::from(st.solve == Solve::IterationLimit);
        TickOutput {
            u: o.u,
            saturated: !matches!(st.saturation, Saturation::None),
            failed: !st.measurement_ok || matches!(st.solve, Solve::Fallback(_)),
        }
    }
}

/// The constrained tracker of machine `m` (`Machine::constrained_design`), designed in f64
/// on the machine's f64 axis (the LQR terminal cost, the ADMM cache and the Kalman filter,
/// on the host) and converted to `T` (`ConstrainedCache::convert`) as the firmware's build.rs
/// does for its constants, run on `plant`. The design is made on the machine's f64
/// parameters, not on `plant`'s: an f32 plant's parameters are rounded to f32, and a design
/// on them differs in the last digits from the firmware's.
///
/// # Errors
/// [`DesignError`] if the design is rejected.
#[allow(dead_code)] // the firmware builds from the stored constants instead
pub fn constrained<T: Real>(
    plant: &ImmServo<T>,
    m: &Machine,
) -> Result<ConstrainedTracker20<T>, DesignError> {
    let d = constrained_f64(m)?;
    let kalman = d.observer().load_observer().gain().map(T::of_f64);
    let transition = d.observer().transition().map(|p| p.map(T::of_f64));
    ConstrainedTracker20::with_cache(
        *plant,
        m.constrained_design::<T>(),
        d.cache().convert::<T>(),
        kalman,
        transition,
    )
}

/// The constrained tracker of machine `m` designed in f64 (the source of the stored
/// constants).
///
/// # Errors
/// [`DesignError`] if the design is rejected (`DesignError::DesignPoint` for the axis).
#[allow(dead_code)] // the firmware builds from the stored constants instead
pub fn constrained_f64(m: &Machine) -> Result<ConstrainedTracker20<f64>, DesignError> {
    let model = ImmServo::new(m.plant).map_err(|_| DesignError::DesignPoint)?;
    ConstrainedTracker20::new(model, m.constrained_design::<f64>())
}

/// The constants of the constrained design in f32, as the firmware stores them (written by
/// its build.rs from the f64 design through `ConstrainedCache::convert`): the fields of
/// `ConstrainedCache` (row-major) and the Kalman gain.
#[allow(dead_code)] // the host reference designs with `constrained` instead
pub struct ConstrainedConstants {
    /// ZOH transition of the scaled model, row-major.
    pub phi: [[f32; 4]; 4],
    /// ZOH input column of the scaled model \[scaled units per V\].
    pub gamma: [f32; 4],
    /// Stationary LQR gain \[V per scaled unit\].
    pub k_inf: [f32; 4],
    /// Time-varying ADMM gains `K_j`, `j = 0..N-1` \[V per scaled unit\].
    pub k: [[f32; 4]; DEFAULT_HORIZON],
    /// `1 / Quu_j` \[1 / cost units per V^2\].
    pub inv_quu: [f32; DEFAULT_HORIZON],
    /// Kalman filter gain, row-major 5 x 4 (rows x1..x4, d; columns the sensors).
    pub kalman: [[f32; 4]; 5],
    /// The extended observer's scaled ZOH transition of the load-augmented model, row-major
    /// (`ExtendedObserver::transition`; what the mass estimate propagates with; `None`
    /// without the mass estimate).
    pub transition: Option<[[f32; 5]; 5]>,
}

/// The stored constants as the tracker's parts: ADMM cache, Kalman gain and (with the mass
/// estimate) the observer's transition, in `T` (f32 -> f64 -> T, exact for f32 and f64).
pub type ConstrainedParts<T> =
    (ConstrainedCache<T, DEFAULT_HORIZON>, SMatrix<T, 5, 4>, Option<SMatrix<T, 5, 5>>);

impl ConstrainedConstants {
    /// The constants in `T`, for `ConstrainedTracker::with_cache` (and the cycle's
    /// `from_parts`).
    pub fn parts<T: Real>(&self) -> ConstrainedParts<T> {
        let k = self;
        let c = |v: f32| T::of_f64(f64::from(v));
        let cache = ConstrainedCache {
            phi: SMatrix::<T, 4, 4>::from_fn(|i, j| c(k.phi[i][j])),
            gamma: SVector::<T, 4>::from_fn(|i, _| c(k.gamma[i])),
            k_inf: SMatrix::<T, 1, 4>::from_fn(|_, j| c(k.k_inf[j])),
            k: k.k.map(|row| SMatrix::<T, 1, 4>::from_fn(|_, j| c(row[j]))),
            inv_quu: k.inv_quu.map(c),
        };
        let kalman = SMatrix::<T, 5, 4>::from_fn(|i, j| c(k.kalman[i][j]));
        let transition = k.transition.map(|p| SMatrix::<T, 5, 5>::from_fn(|i, j| c(p[i][j])));
        (cache, kalman, transition)
    }
}

/// The constrained tracker from constants designed offline ([`ConstrainedConstants`]):
/// nothing is solved on the target.
///
/// # Errors
/// [`DesignError`] if the stored constants are rejected.
#[allow(dead_code)] // the host reference designs with `constrained` instead
pub fn constrained_stored<T: Real>(
    plant: &ImmServo<T>,
    m: &Machine,
    k: &ConstrainedConstants,
) -> Result<ConstrainedTracker20<T>, DesignError> {
    let (cache, kalman, transition) = k.parts();
    ConstrainedTracker20::with_cache(*plant, m.constrained_design::<T>(), cache, kalman, transition)
}
