//! Steady-state Kalman filter of the load-augmented axis, gain from the filter DARE.

use super::augmented::LoadAugmented;
use crate::integrate::rk4_step;
use crate::plant::{ImmServo, Plant};
use crate::sampled::{DareError, DareOptions, ZohError, solve_dare, spectral_radius, zoh};
use crate::scalar::{Real, all_finite, c};
use nalgebra::{SMatrix, SVector, Vector1};

/// The four sensors of the axis, in state order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sensor {
    /// Motor speed x1 \[rad/s\] (drive encoder).
    Speed = 0,
    /// Pressure x2 \[Pa\].
    Pressure = 1,
    /// Piston position x3 \[m\].
    Position = 2,
    /// Piston velocity x4 \[m/s\].
    Velocity = 3,
}

impl Sensor {
    /// The scenario-file name (`speed`, `pressure`, `position`, `velocity`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Speed => "speed",
            Self::Pressure => "pressure",
            Self::Position => "position",
            Self::Velocity => "velocity",
        }
    }

    /// The sensor of a scenario-file name.
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Speed, Self::Pressure, Self::Position, Self::Velocity]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// The noise model the Kalman gain is designed for (SI units).
///
/// Defaults: all four sensors; sensor noise std `(0.5 rad/s, 20 kPa, 10 um, 0.1 mm/s)`;
/// process noise intensities `(0.2 rad/s, 2e4 Pa, 1e-6 m, 5e-4 m/s)` per sqrt(s) on the rates
/// of `x1..x4` (model error other than the load); the load as a random walk of
/// `2e5 N/sqrt(s)` (see [`KalmanDesign::for_sensors`] for other sensor sets); the load scaled
/// by `1e4 N` inside the filter equation. With these the
/// filter trusts the velocity sensor most and the load estimate follows a step within a tick
/// or two (velocity RMSE results in the robustness report).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanDesign<T> {
    /// Which of x1..x4 are measured.
    pub sensors: [bool; 4],
    /// Standard deviation of each sensor's noise (rad/s, Pa, m, m/s; > 0 where measured).
    pub meas_std: SVector<T, 4>,
    /// Process noise intensity on dx1..dx4 (rad/s, Pa, m, m/s per sqrt(s); >= 0).
    pub process_std: SVector<T, 4>,
    /// Random-walk intensity of the load deviation \[N/sqrt(s)\] (> 0).
    pub load_rate_std: T,
    /// Scale of the load state inside the filter Riccati equation \[N\] (> 0).
    pub load_scale: T,
}

/// Default load random-walk intensity \[N/sqrt(s)\] when velocity is measured: the load then
/// follows from the velocity's rate of change, and a fast load estimate costs little noise.
pub const LOAD_RATE_STD_WITH_VELOCITY: f64 = 2e5;

/// Default load random-walk intensity \[N/sqrt(s)\] without a velocity sensor: the load is
/// inferred from the second difference of the position (and the pressure), which sensor noise
/// dominates (10 um at 0.5 ms is 40 m/s^2 of apparent acceleration), so the estimate must
/// average over tens of milliseconds. vd1 with pressure and position measured (20 kPa, 10 um
/// noise): velocity RMSE 0.55 mm/s at 1e2, 2.1 at 1e3, 93 at 2e5.
pub const LOAD_RATE_STD_WITHOUT_VELOCITY: f64 = 1e2;

impl<T: Real> KalmanDesign<T> {
    /// The default design for a sensor set: [`KalmanDesign::default`] with the load intensity
    /// chosen by whether velocity is measured ([`LOAD_RATE_STD_WITH_VELOCITY`] or
    /// [`LOAD_RATE_STD_WITHOUT_VELOCITY`]).
    pub fn for_sensors(sensors: [bool; 4]) -> Self {
        let lr =
            if sensors[3] { LOAD_RATE_STD_WITH_VELOCITY } else { LOAD_RATE_STD_WITHOUT_VELOCITY };
        Self { sensors, load_rate_std: c(lr), ..Self::default() }
    }
}

impl<T: Real> Default for KalmanDesign<T> {
    fn default() -> Self {
        Self {
            sensors: [true; 4],
            meas_std: SVector::<T, 4>::new(c(0.5), c(2e4), c(1e-5), c(1e-4)),
            process_std: SVector::<T, 4>::new(c(0.2), c(2e4), c(1e-6), c(5e-4)),
            load_rate_std: c(LOAD_RATE_STD_WITH_VELOCITY),
            load_scale: c(1e4),
        }
    }
}

/// Why an estimator design was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum EstimatorError {
    /// No sensor measures pressure, position or velocity: the load is unobservable.
    Sensors,
    /// `meas_std[index]` is not finite and > 0 for a measured state.
    MeasStd {
        /// State index.
        index: u8,
    },
    /// `process_std[index]` is not finite and >= 0.
    ProcessStd {
        /// State index.
        index: u8,
    },
    /// `load_rate_std` is not finite and > 0.
    LoadRateStd,
    /// `load_scale` is not finite and > 0.
    LoadScale,
    /// The scaling or the design point is not finite and > 0 (scales).
    DesignPoint,
    /// The ZOH discretisation failed (bad sampling period).
    Zoh(ZohError),
    /// The filter Riccati equation has no stabilising solution.
    Dare(DareError),
}

impl EstimatorError {
    /// The `[estimator]` field at fault; `None` when no single field explains it.
    pub const fn field(&self) -> Option<&'static str> {
        match self {
            Self::Sensors => Some("sensors"),
            Self::MeasStd { .. } => Some("meas_std"),
            Self::ProcessStd { .. } => Some("process_std"),
            Self::LoadRateStd => Some("load_rate_std"),
            Self::LoadScale => Some("load_scale"),
            Self::DesignPoint | Self::Zoh(_) | Self::Dare(_) => None,
        }
    }
}

impl core::fmt::Display for EstimatorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Sensors => f.write_str(
                "sensors: at least one of pressure, position, velocity must be measured \
                 (the load is unobservable from motor speed alone)",
            ),
            Self::MeasStd { index } => {
                write!(f, "meas_std[{index}] must be finite and > 0 for a measured state")
            }
            Self::ProcessStd { index } => write!(f, "process_std[{index}] must be finite and >= 0"),
            Self::LoadRateStd => f.write_str("load_rate_std must be finite and > 0"),
            Self::LoadScale => f.write_str("load_scale must be finite and > 0"),
            Self::DesignPoint => f.write_str("the estimator's design point or scaling is invalid"),
            Self::Zoh(e) => write!(f, "estimator discretisation: {e}"),
            Self::Dare(e) => write!(f, "filter Riccati equation: {e}"),
        }
    }
}

impl core::error::Error for EstimatorError {}

impl<T: Real> KalmanDesign<T> {
    /// Checks every field; the first invalid one is reported by its own variant.
    ///
    /// # Errors
    /// [`EstimatorError`] naming the field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        if !(self.sensors[1] || self.sensors[2] || self.sensors[3]) {
            return Err(EstimatorError::Sensors);
        }
        for i in 0..4 {
            let s = self.meas_std[i];
            if self.sensors[i] && !(s.finite() && s > T::zero()) {
                return Err(EstimatorError::MeasStd { index: i as u8 });
            }
            let w = self.process_std[i];
            if !(w.finite() && w >= T::zero()) {
                return Err(EstimatorError::ProcessStd { index: i as u8 });
            }
        }
        if !(self.load_rate_std.finite() && self.load_rate_std > T::zero()) {
            return Err(EstimatorError::LoadRateStd);
        }
        if !(self.load_scale.finite() && self.load_scale > T::zero()) {
            return Err(EstimatorError::LoadScale);
        }
        Ok(())
    }
}

/// A steady-state (constant-gain) Kalman filter of the load-augmented axis.
///
/// Design ([`LoadObserver::new`]): linearise [`LoadAugmented`] at the design point, scale
/// (`x = T xs`, the load by `load_scale`), discretise with a ZOH at the control period, and
/// solve the filter DARE `P = Phi P Phi^T - Phi P C^T (C P C^T + V)^-1 C P Phi^T + W` (the dual
/// of the control DARE, [`solve_dare`]`(Phi^T, C^T, W, V)`), with `V` the sensor variances and
/// `W = diag(process_std^2, load_rate_std^2) ts`. The filter gain is
/// `L = P C^T (C P C^T + V)^-1`.
///
/// Per tick: predict with one RK4 step of the nonlinear augmented model over `ts` at the
/// applied input, then correct with the measured sensors, `z += L (y - C z)`. The gain is
/// constant (the linearisation changes little over the stroke, docs/model.md section 6); the
/// prediction is nonlinear, so the estimate is exact for a noise-free, exact model.
#[derive(Clone, Copy, Debug)]
pub struct LoadObserver<T> {
    plant: LoadAugmented<T>,
    sensors: [bool; 4],
    gain: SMatrix<T, 5, 4>,
    z: SVector<T, 5>,
    ts: T,
    error_radius: T,
    dare_iterations: u32,
    dare_residual: T,
}

impl<T: Real> LoadObserver<T> {
    /// Designs the filter for `model` at the design state `x0` (SI) with the state scaling
    /// `scale` (rad/s, Pa, m, m/s per unit) and control period `ts` \[s\].
    ///
    /// # Errors
    /// [`EstimatorError`] naming the invalid field, or the failed discretisation / Riccati
    /// solve.
    pub fn new(
        model: ImmServo<T>,
        design: &KalmanDesign<T>,
        scale: &SVector<T, 4>,
        x0: &SVector<T, 4>,
        ts: T,
    ) -> Result<Self, EstimatorError> {
        design.validate()?;
        if !(all_finite(scale) && scale.iter().all(|s| *s > T::zero()) && all_finite(x0)) {
            return Err(EstimatorError::DesignPoint);
        }
        let plant = LoadAugmented { axis: model };
        let z0 = SVector::<T, 5>::new(x0[0], x0[1], x0[2], x0[3], T::zero());
        let lin = plant.linearize(&z0, &Vector1::new(T::zero()));
        let t5 = SVector::<T, 5>::new(scale[0], scale[1], scale[2], scale[3], design.load_scale);
        let a_s = SMatrix::<T, 5, 5>::from_fn(|i, j| lin.a[(i, j)] * t5[j] / t5[i]);
        let b_s = SMatrix::<T, 5, 1>::from_fn(|i, j| lin.b[(i, j)] / t5[i]);
        let sampled = zoh(&a_s, &b_s, ts).map_err(EstimatorError::Zoh)?;
        // Scaled outputs ys_i = y_i / T_i: C selects the measured states.
        let mut cm = SMatrix::<T, 4, 5>::zeros();
        let mut v = SMatrix::<T, 4, 4>::identity();
        for i in 0..4 {
            if design.sensors[i] {
                cm[(i, i)] = T::one();
                let s = design.meas_std[i] / scale[i];
                v[(i, i)] = s * s;
            }
        }
        let mut w = SMatrix::<T, 5, 5>::zeros();
        for i in 0..4 {
            let s = design.process_std[i] / scale[i];
            w[(i, i)] = s * s * ts;
        }
        let sl = design.load_rate_std / design.load_scale;
        w[(4, 4)] = sl * sl * ts;
        let sol =
            solve_dare(&sampled.phi.transpose(), &cm.transpose(), &w, &v, &DareOptions::default())
                .map_err(EstimatorError::Dare)?;
        let p = sol.x;
        let pct = p * cm.transpose();
        let innov = cm * pct + v;
        let l_s = crate::linalg::lu::solve(&innov, &pct.transpose())
            .map(|m| m.transpose())
            .ok_or(EstimatorError::Dare(DareError::Singular))?;
        // Physical gain: z = T5 zs, ys = y / T  =>  L = T5 L_s T^-1 (unmeasured columns zero).
        let mut gain = SMatrix::<T, 5, 4>::zeros();
        for i in 0..5 {
            for j in 0..4 {
                if design.sensors[j] {
                    gain[(i, j)] = t5[i] * l_s[(i, j)] / scale[j];
                }
            }
        }
        let error_map = (SMatrix::<T, 5, 5>::identity() - l_s * cm) * sampled.phi;
        let error_radius = spectral_radius(&error_map);
        if !(all_finite(&gain) && error_radius < T::one()) {
            return Err(EstimatorError::Dare(DareError::NotStabilising {
                spectral_radius: error_radius.as_f64(),
            }));
        }
        Ok(Self {
            plant,
            sensors: design.sensors,
            gain,
            z: z0,
            ts,
            error_radius,
            dare_iterations: sol.iterations,
            dare_residual: sol.rel_residual,
        })
    }

    /// A filter with a gain designed elsewhere (for example by [`LoadObserver::new`] on a
    /// host, stored as constants in firmware), so that the design code need not be linked.
    /// `error_spectral_radius` and the DARE diagnostics are then NaN / 0.
    ///
    /// # Errors
    /// [`EstimatorError::Sensors`] if no sensor observes the load; [`EstimatorError::DesignPoint`]
    /// for a non-finite gain or `ts` not finite and > 0.
    pub fn with_gain(
        model: ImmServo<T>,
        sensors: [bool; 4],
        gain: SMatrix<T, 5, 4>,
        ts: T,
    ) -> Result<Self, EstimatorError> {
        if !(sensors[1] || sensors[2] || sensors[3]) {
            return Err(EstimatorError::Sensors);
        }
        if !(all_finite(&gain) && ts.finite() && ts > T::zero()) {
            return Err(EstimatorError::DesignPoint);
        }
        let mut gain = gain;
        for (j, measured) in sensors.iter().enumerate() {
            if !measured {
                gain.column_mut(j).fill(T::zero());
            }
        }
        Ok(Self {
            plant: LoadAugmented { axis: model },
            sensors,
            gain,
            z: SVector::zeros(),
            ts,
            error_radius: T::NAN,
            dare_iterations: 0,
            dare_residual: T::NAN,
        })
    }

    /// Restarts from the state `x` (SI) with zero load deviation.
    pub fn reset(&mut self, x: &SVector<T, 4>) {
        self.z = SVector::<T, 5>::new(x[0], x[1], x[2], x[3], T::zero());
    }

    /// Time update: one RK4 step of the augmented model over the control period at the
    /// applied input `u` \[V\]. A non-finite result leaves the estimate unchanged.
    pub fn predict(&mut self, u: T) {
        let z = rk4_step(&self.plant, &self.z, &Vector1::new(u), self.ts);
        if all_finite(&z) {
            self.z = z;
        }
    }

    /// Measurement update with `y` (SI; entries of unmeasured states are ignored). Returns
    /// `false`, and leaves the estimate unchanged, if a measured entry is not finite.
    pub fn correct(&mut self, y: &SVector<T, 4>) -> bool {
        let mut innov = SVector::<T, 4>::zeros();
        for i in 0..4 {
            if self.sensors[i] {
                if !y[i].finite() {
                    return false;
                }
                innov[i] = y[i] - self.z[i];
            }
        }
        let z = self.z + self.gain * innov;
        if !all_finite(&z) {
            return false;
        }
        self.z = z;
        true
    }

    /// The current estimate `(x1..x4, d)` (SI; `d` \[N\] the load beyond the model's `FL`).
    pub fn estimate(&self) -> &SVector<T, 5> {
        &self.z
    }

    /// The state estimate x1..x4 (SI).
    pub fn state(&self) -> SVector<T, 4> {
        SVector::<T, 4>::new(self.z[0], self.z[1], self.z[2], self.z[3])
    }

    /// The load deviation estimate \[N\].
    pub fn load(&self) -> T {
        self.z[4]
    }

    /// The filter gain `L` (physical units: columns per sensor unit; zero for unmeasured).
    pub fn gain(&self) -> &SMatrix<T, 5, 4> {
        &self.gain
    }

    /// Spectral radius of the estimation-error map `(I - L C) Phi` at the design point (< 1).
    pub fn error_spectral_radius(&self) -> T {
        self.error_radius
    }

    /// Doubling steps of the filter DARE.
    pub fn dare_iterations(&self) -> u32 {
        self.dare_iterations
    }

    /// Relative residual of the filter DARE's solution.
    pub fn dare_residual(&self) -> T {
        self.dare_residual
    }

    /// The augmented model used for prediction.
    pub fn plant(&self) -> &LoadAugmented<T> {
        &self.plant
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::ImmParams;

    fn observer(sensors: [bool; 4]) -> Result<LoadObserver<f64>, EstimatorError> {
        let model = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let x0 = SVector::<f64, 4>::new(51.87, 3.097e6, 0.05, 0.1);
        let design = KalmanDesign { sensors, ..KalmanDesign::default() };
        let scale = SVector::<f64, 4>::new(60.0, 5e6, 0.1, 0.1);
        LoadObserver::new(model, &design, &scale, &x0, 5e-4)
    }

    #[test]
    fn converges_to_an_unknown_constant_load() {
        let mut obs = observer([false, true, true, false]).unwrap();
        assert!(obs.error_spectral_radius() < 1.0);
        let full = observer([true; 4]).unwrap();
        std::println!(
            "filter DARE: residual {:.1e} ({} doublings); pressure+position {:.1e}",
            full.dare_residual(),
            full.dare_iterations(),
            obs.dare_residual()
        );
        // The true axis carries 2 kN more than the model; start the estimate at the truth's
        // state but with d = 0.
        let truth = LoadAugmented {
            axis: ImmServo::new(ImmParams::<f64>::default()).unwrap().with_extra_load(2000.0),
        };
        let mut x = SVector::<f64, 5>::new(0.0, 9.3e3 / 3.1e-3 + 2000.0 / 3.1e-3, 0.0, 0.0, 0.0);
        let u0 = truth.axis.flat_reference(&crate::reference::FlatSample { y: [0.0; 5] }).u;
        obs.reset(&SVector::<f64, 4>::new(x[0], x[1], x[2], x[3]));
        for _ in 0..4000 {
            obs.predict(u0);
            x = rk4_step(&truth, &x, &Vector1::new(u0), 5e-4);
            assert!(obs.correct(&SVector::<f64, 4>::new(x[0], x[1], x[2], x[3])));
        }
        assert!((obs.load() - 2000.0).abs() < 1.0, "load estimate {}", obs.load());
    }

    #[test]
    fn bad_designs_are_named() {
        assert_eq!(observer([true, false, false, false]).unwrap_err(), EstimatorError::Sensors);
        let model = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let x0 = SVector::<f64, 4>::new(51.87, 3.097e6, 0.05, 0.1);
        let scale = SVector::<f64, 4>::new(60.0, 5e6, 0.1, 0.1);
        let mut d = KalmanDesign::<f64>::default();
        d.meas_std[1] = 0.0;
        let e = LoadObserver::new(model, &d, &scale, &x0, 5e-4).unwrap_err();
        assert_eq!(e, EstimatorError::MeasStd { index: 1 });
        assert_eq!(e.field(), Some("meas_std"));
        let d = KalmanDesign::<f64> { load_rate_std: f64::NAN, ..KalmanDesign::default() };
        let e = LoadObserver::new(model, &d, &scale, &x0, 5e-4).unwrap_err();
        assert_eq!(e, EstimatorError::LoadRateStd);
        let e = LoadObserver::new(model, &KalmanDesign::default(), &scale, &x0, -1.0);
        assert_eq!(e.unwrap_err(), EstimatorError::Zoh(ZohError::Period));
    }

    #[test]
    fn non_finite_measurement_is_refused() {
        let mut obs = observer([true; 4]).unwrap();
        let before = *obs.estimate();
        assert!(!obs.correct(&SVector::<f64, 4>::new(1.0, f64::NAN, 0.0, 0.0)));
        assert_eq!(*obs.estimate(), before);
        // an unmeasured NaN is ignored
        let mut obs = observer([false, true, true, false]).unwrap();
        assert!(obs.correct(&SVector::<f64, 4>::new(f64::NAN, 3.0e6, 0.0, f64::NAN)));
    }
}
