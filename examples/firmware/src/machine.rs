//! The machine the firmware runs: the axis and the settings of its designs, as plain f64 data
//! (SI units), shared by the firmware (its constant `gains::MACHINE`, written by `build.rs` from
//! the machine file named by `IMM_MACHINE`), by `build.rs` (which designs the stored constants
//! from it) and by the host reference `examples/firmware_reference.rs` (which reads the same
//! machine file with imm-sim's machine parser at run time and fills this struct from it).
//!
//! Every design of the firmware is built from a [`Machine`] by the functions below, in the
//! precision `T` of the program: each value is converted with `T::of_f64`, which is how
//! imm-core's own defaults (`ImmParams::default`, `Design::paper_default`,
//! `ConstrainedDesign::with_period`, ...) are written, so the default machine gives exactly
//! the default designs, to the last bit, in f64 and in f32.
//!
//! This file is `no_std`-clean (only `core`, `nalgebra`, `imm_core`) and must stay so.

// Each of the three programs uses a subset.
#![allow(dead_code)]

use imm_core::control::{
    ConstrainedDesign, DEFAULT_LAMBDA_OVER_RHO_P, DEFAULT_RHO_P_OVER_Q4TS, DEFAULT_RHO_U_OVER_R,
    Design, Engagement, EstimatingDesign, GainPolicy, Sampling,
};
use imm_core::estimate::{KalmanDesign, MassDesign};
use imm_core::riccati::Options;
use imm_core::{ImmParams, Real};
use nalgebra::SVector;

/// The `[controller]` settings of one design (the fields of `imm_core::control::Design` a
/// machine file sets; the rest keep `Design::paper_default`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// Diagonal of the state weight Qs (scaled units).
    pub q: [f64; 4],
    /// Input weight r (the paper design's default 0.1, the robust designs' 0.5).
    pub r: f64,
    /// Robustness level rho of eq. (25).
    pub rho: f64,
    /// Diagonal of the disturbance matrix N (scaled units).
    pub n: [f64; 4],
    /// State scaling T (rad/s, Pa, m, m/s per scaled unit).
    pub scale: [f64; 4],
    /// Piston velocity of the design point \[m/s\].
    pub design_velocity: f64,
    /// `u = sat(u_d - K E)` (`true`) or the paper's pure `u = sat(-K E)`.
    pub feedforward: bool,
    /// Newton-Kleinman refinement steps of each Riccati solve.
    pub refinement_steps: u8,
}

impl Weights {
    /// The design with these settings on the axis `plant` (its drive limits) and gain
    /// `policy`, in `T`: `Design::paper_default` with the machine's values (the fields a
    /// machine file does not set keep the defaults).
    pub fn design<T: Real>(&self, plant: &ImmParams<f64>, policy: GainPolicy) -> Design<T> {
        let d = Design::<T>::paper_default();
        // In the field order of `paper_default`, the policy set last: with the default
        // machine (a constant in the firmware) this folds to the code of `paper_default`
        // followed by the policy, as the firmware had it. That keeps its instruction counts:
        // they are averages of SysTick samples (40 instructions each), whose phase against the
        // measured calls moves with any instruction executed before a run, and with it the
        // last digits of `insn_per_tick`.
        let mut d = Design {
            q: SVector::from(self.q.map(T::of_f64)),
            r: T::of_f64(self.r),
            rho: T::of_f64(self.rho),
            n: SVector::from(self.n.map(T::of_f64)),
            scale: SVector::from(self.scale.map(T::of_f64)),
            u_min: T::of_f64(plant.u_min),
            u_max: T::of_f64(plant.u_max),
            policy: d.policy,
            feedforward: self.feedforward,
            design_velocity: T::of_f64(self.design_velocity),
            riccati: Options { max_refinement_steps: self.refinement_steps, ..d.riccati },
            ..d
        };
        d.policy = policy;
        d
    }
}

/// The Kalman filter of the estimating designs (`[estimator]`, the fields of
/// `imm_core::estimate::KalmanDesign`) and the load filter's bandwidth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimator {
    /// Which of x1..x4 are measured.
    pub sensors: [bool; 4],
    /// Sensor noise std: rad/s, Pa, m, m/s.
    pub meas_std: [f64; 4],
    /// Process noise intensity on dx1..dx4 per sqrt(s).
    pub process_std: [f64; 4],
    /// Load random-walk intensity \[N/sqrt(s)\].
    pub load_rate_std: f64,
    /// Scale of the load state \[N\].
    pub load_scale: f64,
    /// Bandwidth of the load estimate's reference filter \[rad/s\] (0: unfiltered).
    pub load_bandwidth: f64,
}

/// The constrained tracker's own settings (`[controller] p_max, admm_iterations, engagement`,
/// `[estimator] equilibrium_start, mass_*`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constrained {
    /// Pressure limit \[Pa\] (`+inf`: none).
    pub p_max: f64,
    /// ADMM iterations per tick at most.
    pub max_iterations: u32,
    /// When the plan is solved instead of applying the LQR move.
    pub engagement: Engagement,
    /// Start the load estimate from the static force balance.
    pub equilibrium_start: bool,
    /// On-line estimate of the moving mass (`None`: the model's mass).
    pub mass: Option<MassDesign<f64>>,
}

/// One machine: the axis and its designs' settings (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Machine {
    /// The axis: the simulated plant and the model of every design (SI units).
    pub plant: ImmParams<f64>,
    /// Control period \[s\].
    pub ts: f64,
    /// The paper design's settings (policies every_tick and warm: `RobustTracker`).
    pub paper: Weights,
    /// The robust designs' settings (policies estimating, constrained and cycle).
    pub robust: Weights,
    /// Their Kalman filter.
    pub estimator: Estimator,
    /// The constrained tracker's own settings (policies constrained and cycle).
    pub constrained: Constrained,
}

impl Machine {
    /// The axis parameters in `T`.
    pub fn params<T: Real>(&self) -> ImmParams<T> {
        self.plant.cast::<T>()
    }

    /// The paper design (eq. 25; `RobustTracker`) with gain `policy`.
    pub fn paper_design<T: Real>(&self, policy: GainPolicy) -> Design<T> {
        self.paper.design(&self.plant, policy)
    }

    /// The estimating design (`EstimatingTracker`: Kalman filter of state and load, ZOH gain)
    /// at the control period; as `EstimatingDesign::with_period` with the machine's settings.
    pub fn estimating_design<T: Real>(&self) -> EstimatingDesign<T> {
        let e = &self.estimator;
        EstimatingDesign {
            base: self.robust.design(&self.plant, GainPolicy::EveryTick),
            sampling: Sampling::Zoh,
            ts: T::of_f64(self.ts),
            estimator: KalmanDesign {
                sensors: e.sensors,
                meas_std: SVector::from(e.meas_std.map(T::of_f64)),
                process_std: SVector::from(e.process_std.map(T::of_f64)),
                load_rate_std: T::of_f64(e.load_rate_std),
                load_scale: T::of_f64(e.load_scale),
            },
            load_bandwidth: T::of_f64(e.load_bandwidth),
        }
    }

    /// The constrained design (`ConstrainedTracker20`) on [`Self::estimating_design`]: the
    /// solver's penalties follow its weights as in `ConstrainedDesign::with_period` (`rho_u =
    /// 10 R`, `rho_p = 1000 q4 ts`, `lambda = rho_p`, `R = r ts / 2`, computed in `T` in the same
    /// order), its tolerances and `reanchor_position` are the defaults.
    pub fn constrained_design<T: Real>(&self) -> ConstrainedDesign<T> {
        let estimating = self.estimating_design::<T>();
        let ts = estimating.ts;
        let r = estimating.base.r * T::of_f64(0.5) * ts;
        let rho_p = T::of_f64(DEFAULT_RHO_P_OVER_Q4TS) * estimating.base.q[3] * ts;
        let c = &self.constrained;
        ConstrainedDesign {
            estimating,
            p_max: T::of_f64(c.p_max),
            rho_u: T::of_f64(DEFAULT_RHO_U_OVER_R) * r,
            rho_p,
            lambda: T::of_f64(DEFAULT_LAMBDA_OVER_RHO_P) * rho_p,
            max_iterations: c.max_iterations,
            engagement: c.engagement,
            equilibrium_start: c.equilibrium_start,
            mass: c.mass.map(|m| MassDesign {
                prior_std: T::of_f64(m.prior_std),
                rate_std: T::of_f64(m.rate_std),
                min_ratio: T::of_f64(m.min_ratio),
                max_ratio: T::of_f64(m.max_ratio),
            }),
            ..ConstrainedDesign::with_period(ts)
        }
    }
}
