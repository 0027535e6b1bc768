//! C ABI of imm-control: the injection-axis controllers of `imm-core` behind `extern "C"`
//! functions, for drive firmware written in C.
//!
//! - Memory: the caller provides the controller's memory ([`imm_controller_size`],
//!   [`imm_controller_align`]); nothing allocates.
//! - Scalar [`imm_real`]: `f32` on bare-metal targets (`target_os = "none"`, the Cortex-M4F's
//!   single-precision FPU), `f64` on the host.
//! - Every function checks its pointers (null, alignment) and its numbers and returns an
//!   [`ImmStatus`]; no input makes a function panic or read outside the memory it was given
//!   (the property test `tests/fuzz.rs` drives them with random bytes, NaNs and bad buffers).
//!   What the functions cannot check is the caller's promise that a pointer points to as many
//!   bytes as the function documents (a `len` argument where there is one).
//! - The header `include/imm_control.h` is generated from this file by cbindgen
//!   (`scripts/c_header_check.sh` checks that it matches).
//!
//! Panics: on `target_os = "none"` with the default feature `panic-handler` this crate defines
//! the `#[panic_handler]` (a C firmware has none, and the final link needs exactly one). The
//! controller code has no panicking path on any input (imm-core's rule, checked here by the
//! property test); the handler parks the core in a loop, so a watchdog resets the drive.
//! On the host, std's handler is used and a panic cannot unwind out of an `extern "C"`
//! function (Rust aborts the process there).
#![cfg_attr(target_os = "none", no_std)]
#![allow(non_camel_case_types)]
// A build without some of the designs (cargo features `paper`, `robust`, `robust-design`,
// `cycle`) leaves their helpers and imports unused; the full build (the default) is linted
// without this.
#![cfg_attr(
    not(all(feature = "paper", feature = "robust-design", feature = "cycle")),
    allow(dead_code, unused_imports, unused_variables)
)]

use core::ffi::{c_char, c_void};
use core::mem::{align_of, size_of};
use imm_core::control::{
    ConstrainedCache, ConstrainedDesign, ConstrainedStatus, ConstrainedTracker20,
    CycleController20, CycleDesign, CycleError, DEFAULT_HORIZON, DEFAULT_STROKE_DELTA, Design,
    DesignError, Engagement, Fallback, GainPolicy, GainSource, HoldDesign, Phase, PressureLoop,
    RobustTracker, Saturation, Solve, SwitchoverDesign,
};
use imm_core::estimate::{KalmanDesign, MassDesign};
use imm_core::plant::{ImmParams, ImmServo, ParameterError};
use imm_core::process::{InjectionPlant, MeltModel, ProcessError, ProcessParams};
use imm_core::reference::{self, MAX_STAGES, ProfileError, Stage, VelocityProfile};
use imm_core::reference::{HoldError, MAX_HOLD_STAGES};
#[cfg(feature = "paper")]
use imm_core::riccati::Options;
use imm_core::{Real, rk4_step};
use nalgebra::{SMatrix, SVector, Vector1};

/// The scalar of the C API: `float` on bare-metal targets, `double` on the host.
#[cfg(target_os = "none")]
pub type imm_real = f32;
/// The scalar of the C API: `float` on bare-metal targets, `double` on the host.
#[cfg(not(target_os = "none"))]
pub type imm_real = f64;

/// Largest number of stages of a stage-table reference (`imm_core::reference::MAX_STAGES`).
pub const IMM_MAX_STAGES: u32 = 8;
const _: () = assert!(IMM_MAX_STAGES as usize == MAX_STAGES);

/// Design `ImmConfig::design`: `RobustTracker`, eq. (25) re-solved every tick (the paper).
pub const IMM_DESIGN_PAPER_EVERY_TICK: u32 = 0;
/// Design: `RobustTracker`, Newton-Kleinman refinement of the last tick's solution.
pub const IMM_DESIGN_PAPER_WARM: u32 = 1;
/// Design: `RobustTracker`, the gain of the design point, never re-solved.
pub const IMM_DESIGN_PAPER_FROZEN: u32 = 2;
/// Design: `ConstrainedTracker20` (Kalman filter of state and load, 20-tick plan with the
/// drive limits and the pressure limit `p_max`, ADMM).
pub const IMM_DESIGN_ROBUST: u32 = 3;
/// Design: the fixed-gain law `u = sat(u_d - K (x - x_d))` with `K = ImmConfig::gain` and the
/// flat feedforward `u_d`, reference state `x_d` of the nominal plant (docs/model.md section
/// 4); nothing is designed or solved. All four states measured.
pub const IMM_DESIGN_GAIN: u32 = 4;
/// Design: the injection cycle (`CycleController20`: filling over stroke with the robust
/// design's tracker, switchover, holding pressure; `ImmCycleConfig`), set up by
/// `imm_init_cycle` or `imm_init_cycle_stored`.
pub const IMM_DESIGN_CYCLE: u32 = 5;

/// Largest number of holding-pressure stages (`imm_core::reference::MAX_HOLD_STAGES`).
pub const IMM_MAX_HOLD_STAGES: u32 = 8;
const _: () = assert!(IMM_MAX_HOLD_STAGES as usize == MAX_HOLD_STAGES);
/// States of the injection plant (`imm_injection_plant_step`): x1..x4 of the axis (rad/s, Pa,
/// m, m/s), the melt pressure p_m \[Pa\] and the volume in the cavity v_f \[m^3\].
pub const IMM_INJECTION_PLANT_STATES: u32 = 6;

/// Horizon of the robust design's plan \[ticks\] (`ImmRobustDesign::k`, `inv_quu`).
pub const IMM_ROBUST_HORIZON: u32 = 20;
const _: () = assert!(IMM_ROBUST_HORIZON as usize == DEFAULT_HORIZON);

/// `ImmRobustDesign::engagement`: the plan is solved when the LQR move would be clipped
/// (`imm_core::control::Engagement::WhenClipped`, the default).
pub const IMM_ENGAGEMENT_WHEN_CLIPPED: u32 = 0;
/// `ImmRobustDesign::engagement`: the plan is solved whenever it violates a bound on the
/// horizon (`Engagement::WhenPredicted`).
pub const IMM_ENGAGEMENT_WHEN_PREDICTED: u32 = 1;

/// Reference `ImmConfig::reference`: profile vd1 (docs/model.md section 8).
pub const IMM_REFERENCE_VD1: u32 = 0;
/// Reference: profile vd2 (docs/model.md section 8).
pub const IMM_REFERENCE_VD2: u32 = 1;
/// Reference: the stage table `ImmConfig::stages[0..n_stages]`.
pub const IMM_REFERENCE_STAGES: u32 = 2;

/// Sensor mask bit: motor speed x1 is measured.
pub const IMM_SENSOR_SPEED: u32 = 1;
/// Sensor mask bit: pressure x2 is measured.
pub const IMM_SENSOR_PRESSURE: u32 = 2;
/// Sensor mask bit: piston position x3 is measured.
pub const IMM_SENSOR_POSITION: u32 = 4;
/// Sensor mask bit: piston velocity x4 is measured.
pub const IMM_SENSOR_VELOCITY: u32 = 8;
/// All four states measured (required by the paper designs).
pub const IMM_SENSOR_ALL: u32 = 15;

/// Status word bit: the command was clipped at `u_min`.
pub const IMM_STATUS_SATURATED_LOW: u32 = 1 << 0;
/// Status word bit: the command was clipped at `u_max`.
pub const IMM_STATUS_SATURATED_HIGH: u32 = 1 << 1;
/// Status word bit: a measured entry of `y` was not finite (the tick did not use it).
pub const IMM_STATUS_MEASUREMENT_FAULT: u32 = 1 << 2;
/// Status word bit (paper designs): the Riccati solve failed, the last good gain was kept.
pub const IMM_STATUS_RICCATI_FALLBACK: u32 = 1 << 3;
/// Status word bit (robust design): the pressure limit is active in the plan.
pub const IMM_STATUS_PRESSURE_LIMITED: u32 = 1 << 4;
/// Status word bit (robust design): ADMM stopped at its iteration limit.
pub const IMM_STATUS_ITERATION_LIMIT: u32 = 1 << 5;
/// Status word bit (robust design): a fallback was applied (clipped LQR move or the last
/// command held).
pub const IMM_STATUS_SOLVER_FALLBACK: u32 = 1 << 6;

/// `ImmOutput::phase` of the axis designs, which have no phases.
pub const IMM_PHASE_NONE: u32 = 0;
/// `ImmOutput::phase` of the cycle: filling (velocity stages over stroke).
pub const IMM_PHASE_FILL: u32 = 1;
/// `ImmOutput::phase` of the cycle: holding pressure after the switchover.
pub const IMM_PHASE_HOLD: u32 = 2;
/// `ImmOutput::phase` of the cycle: the holding profile is over (the last pressure is held).
pub const IMM_PHASE_DONE: u32 = 3;

/// The result of every function that can fail.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImmStatus {
    /// Success.
    IMM_OK = 0,
    /// A pointer argument was null.
    IMM_NULL_POINTER = 1,
    /// A pointer argument is not aligned for its type (`mem`: [`imm_controller_align`]).
    IMM_BAD_ALIGNMENT = 2,
    /// `len` is below [`imm_controller_size`].
    IMM_TOO_SMALL = 3,
    /// A configuration field is invalid; `bad_field` names it.
    IMM_INVALID_FIELD = 4,
    /// The fields are valid but the design failed (eq. (25) has no stabilising `H > 0` at
    /// the design point, or the estimator's DARE failed); `bad_field` names the closest field.
    IMM_DESIGN_FAILED = 5,
    /// `mem` does not hold a controller initialised by `imm_init` at this address.
    IMM_NOT_INITIALIZED = 6,
    /// A scalar argument (time, step size, substeps) is invalid.
    IMM_INVALID_ARGUMENT = 7,
}

/// The configuration field `imm_init` rejected (written to `*bad_field`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImmField {
    /// No field (success, or an error that is not about a field).
    IMM_FIELD_NONE = 0,
    /// `plant.kv`.
    IMM_FIELD_KV,
    /// `plant.td`.
    IMM_FIELD_TD,
    /// `plant.beta_e`.
    IMM_FIELD_BETA_E,
    /// `plant.vg`.
    IMM_FIELD_VG,
    /// `plant.a1`.
    IMM_FIELD_A1,
    /// `plant.dp`.
    IMM_FIELD_DP,
    /// `plant.ct`.
    IMM_FIELD_CT,
    /// `plant.bp`.
    IMM_FIELD_BP,
    /// `plant.k`.
    IMM_FIELD_K,
    /// `plant.mt`.
    IMM_FIELD_MT,
    /// `plant.fl`.
    IMM_FIELD_FL,
    /// `plant.y_min`.
    IMM_FIELD_Y_MIN,
    /// `plant.y_max`.
    IMM_FIELD_Y_MAX,
    /// `plant.vg` and `plant.a1`: the chamber volume is not > 0 over the stroke.
    IMM_FIELD_CHAMBER_VOLUME,
    /// `design` (unknown value, or the design failed for a reason no other field names).
    IMM_FIELD_DESIGN,
    /// `ts`.
    IMM_FIELD_TS,
    /// `sensor_mask`.
    IMM_FIELD_SENSOR_MASK,
    /// `u_min`.
    IMM_FIELD_U_MIN,
    /// `u_max`.
    IMM_FIELD_U_MAX,
    /// `p_max`.
    IMM_FIELD_P_MAX,
    /// `reference`.
    IMM_FIELD_REFERENCE,
    /// `n_stages`.
    IMM_FIELD_N_STAGES,
    /// `stages` (a velocity or stroke).
    IMM_FIELD_STAGES,
    /// `blend`.
    IMM_FIELD_BLEND,
    /// `gain` (not finite).
    IMM_FIELD_GAIN,
    /// `ImmRobustDesign::ts` (not finite and > 0, or not equal to `ImmConfig::ts`).
    IMM_FIELD_ROBUST_TS,
    /// `ImmRobustDesign::sensor_mask` (not equal to `ImmConfig::sensor_mask`).
    IMM_FIELD_ROBUST_SENSOR_MASK,
    /// `ImmRobustDesign::has_p_max` (not 0 or 1, or not whether `ImmConfig::p_max` is finite).
    IMM_FIELD_ROBUST_HAS_P_MAX,
    /// `ImmRobustDesign::feedforward` (not 0 or 1).
    IMM_FIELD_ROBUST_FEEDFORWARD,
    /// `ImmRobustDesign::scale` (not finite and > 0).
    IMM_FIELD_ROBUST_SCALE,
    /// `ImmRobustDesign::rho_u` (not finite and > 0).
    IMM_FIELD_ROBUST_RHO_U,
    /// `ImmRobustDesign::rho_p` (not finite and > 0).
    IMM_FIELD_ROBUST_RHO_P,
    /// `ImmRobustDesign::lambda` (not finite and > 0).
    IMM_FIELD_ROBUST_LAMBDA,
    /// `ImmRobustDesign::max_iterations` (0).
    IMM_FIELD_ROBUST_MAX_ITERATIONS,
    /// `ImmRobustDesign::eps_primal` (not finite and > 0).
    IMM_FIELD_ROBUST_EPS_PRIMAL,
    /// `ImmRobustDesign::eps_dual` (not finite and > 0).
    IMM_FIELD_ROBUST_EPS_DUAL,
    /// `ImmRobustDesign::engagement` (not an `IMM_ENGAGEMENT_*`).
    IMM_FIELD_ROBUST_ENGAGEMENT,
    /// `ImmRobustDesign::equilibrium_start` (not 0 or 1).
    IMM_FIELD_ROBUST_EQUILIBRIUM_START,
    /// `ImmRobustDesign::load_bandwidth` (not finite and >= 0).
    IMM_FIELD_ROBUST_LOAD_BANDWIDTH,
    /// `ImmRobustDesign::meas_std` (not finite and > 0 for a measured state).
    IMM_FIELD_ROBUST_MEAS_STD,
    /// `ImmRobustDesign::process_std` (not finite and >= 0).
    IMM_FIELD_ROBUST_PROCESS_STD,
    /// `ImmRobustDesign::load_rate_std` (not finite and > 0).
    IMM_FIELD_ROBUST_LOAD_RATE_STD,
    /// `ImmRobustDesign::load_scale` (not finite and > 0).
    IMM_FIELD_ROBUST_LOAD_SCALE,
    /// `ImmRobustDesign::has_mass` (not 0 or 1).
    IMM_FIELD_ROBUST_HAS_MASS,
    /// `ImmRobustDesign::mass_prior_std` (not finite and > 0).
    IMM_FIELD_ROBUST_MASS_PRIOR_STD,
    /// `ImmRobustDesign::mass_rate_std` (not finite and >= 0).
    IMM_FIELD_ROBUST_MASS_RATE_STD,
    /// `ImmRobustDesign::mass_min_ratio` / `mass_max_ratio` (not finite with
    /// `0 < min < max`).
    IMM_FIELD_ROBUST_MASS_RATIO,
    /// `ImmRobustDesign::phi` (not finite).
    IMM_FIELD_ROBUST_PHI,
    /// `ImmRobustDesign::gamma` (not finite).
    IMM_FIELD_ROBUST_GAMMA,
    /// `ImmRobustDesign::k_inf` (not finite).
    IMM_FIELD_ROBUST_K_INF,
    /// `ImmRobustDesign::k` (not finite).
    IMM_FIELD_ROBUST_K,
    /// `ImmRobustDesign::inv_quu` (not finite).
    IMM_FIELD_ROBUST_INV_QUU,
    /// `ImmRobustDesign::kalman` (not finite, or rejected by the filter).
    IMM_FIELD_ROBUST_KALMAN,
    /// `ImmRobustDesign::transition` (not finite with the mass estimate).
    IMM_FIELD_ROBUST_TRANSITION,
    /// `ImmCycleConfig::process.a_s`.
    IMM_FIELD_CYCLE_A_S,
    /// `ImmCycleConfig::process.v_s0`.
    IMM_FIELD_CYCLE_V_S0,
    /// `ImmCycleConfig::process.beta_m`.
    IMM_FIELD_CYCLE_BETA_M,
    /// `ImmCycleConfig::process.v_c`.
    IMM_FIELD_CYCLE_V_C,
    /// `ImmCycleConfig::process.r0`.
    IMM_FIELD_CYCLE_R0,
    /// `ImmCycleConfig::process.r1`.
    IMM_FIELD_CYCLE_R1,
    /// `ImmCycleConfig::process.knee`.
    IMM_FIELD_CYCLE_KNEE,
    /// `ImmCycleConfig::process.v_s0` / `a_s`: no melt left before the switchover stroke (or
    /// `plant_y_max` for the plant functions).
    IMM_FIELD_CYCLE_ANTECHAMBER,
    /// `ImmCycleConfig::n_stages`.
    IMM_FIELD_CYCLE_N_STAGES,
    /// `ImmCycleConfig::stages`.
    IMM_FIELD_CYCLE_STAGES,
    /// `ImmCycleConfig::blend`.
    IMM_FIELD_CYCLE_BLEND,
    /// `ImmCycleConfig::switchover_*` (none set, or one not finite and > 0).
    IMM_FIELD_CYCLE_SWITCHOVER,
    /// `ImmCycleConfig::n_hold`.
    IMM_FIELD_CYCLE_N_HOLD,
    /// `ImmCycleConfig::hold` (a pressure or duration).
    IMM_FIELD_CYCLE_HOLD,
    /// `ImmCycleConfig::hold_blend`.
    IMM_FIELD_CYCLE_HOLD_BLEND,
    /// `ImmCycleConfig::stroke_delta`.
    IMM_FIELD_CYCLE_STROKE_DELTA,
    /// `ImmCycleConfig::plant_y_max` (plant functions).
    IMM_FIELD_CYCLE_PLANT_Y_MAX,
    /// `ImmCycleDesign::hold_gain` (not finite, or not stabilising the pressure loop's model).
    IMM_FIELD_CYCLE_HOLD_GAIN,
    /// `ImmPaperDesign::q` (an entry not finite and >= 0).
    IMM_FIELD_PAPER_Q,
    /// `ImmPaperDesign::r` (not finite and > 0).
    IMM_FIELD_PAPER_R,
    /// `ImmPaperDesign::rho` (not finite and > 0; with `IMM_DESIGN_FAILED`: not above the
    /// critical rho* of the design point, no stabilising H > 0).
    IMM_FIELD_PAPER_RHO,
    /// `ImmPaperDesign::n` (an entry not finite).
    IMM_FIELD_PAPER_N,
    /// `ImmPaperDesign::scale` (an entry not finite and > 0).
    IMM_FIELD_PAPER_SCALE,
    /// `ImmPaperDesign::design_velocity` (not finite).
    IMM_FIELD_PAPER_DESIGN_VELOCITY,
    /// `ImmPaperDesign::feedforward` (not 0 or 1).
    IMM_FIELD_PAPER_FEEDFORWARD,
    /// `ImmPaperDesign::refinement_steps` (above 255).
    IMM_FIELD_PAPER_REFINEMENT_STEPS,
}

/// The plant parameters (`imm_core::plant::ImmParams` without the command limits, which are
/// `ImmConfig::u_min` / `u_max`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmPlant {
    /// Motor speed gain Kv \[(rad/s)/V\] (> 0).
    pub kv: imm_real,
    /// Servo drive time constant Td \[s\] (> 0).
    pub td: imm_real,
    /// Effective bulk modulus beta_e \[Pa\] (> 0).
    pub beta_e: imm_real,
    /// Dead volume Vg \[m^3\] (> 0).
    pub vg: imm_real,
    /// Piston area A1 \[m^2\] (> 0).
    pub a1: imm_real,
    /// Pump displacement Dp \[m^3/rad\] (> 0).
    pub dp: imm_real,
    /// Lumped leakage coefficient Ct \[m^3/(s Pa)\] (> 0).
    pub ct: imm_real,
    /// Viscous friction Bp \[N s/m\] (> 0).
    pub bp: imm_real,
    /// Spring stiffness K \[N/m\] (>= 0).
    pub k: imm_real,
    /// Moving mass mt \[kg\] (> 0).
    pub mt: imm_real,
    /// Load force FL \[N\] (finite).
    pub fl: imm_real,
    /// Lower end of the stroke \[m\].
    pub y_min: imm_real,
    /// Upper end of the stroke \[m\] (> y_min).
    pub y_max: imm_real,
}

/// One stage of a stage-table reference: a constant velocity over a stroke.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmStage {
    /// Plateau velocity \[m/s\] (finite, >= 0).
    pub velocity: imm_real,
    /// Distance covered by the stage, its entry blend included \[m\].
    pub stroke: imm_real,
}

/// The settings of the paper designs (`IMM_DESIGN_PAPER_EVERY_TICK`, `_WARM`, `_FROZEN`;
/// imm-core's `Design`, eq. 25, docs/model.md section 5): the fields a machine file's
/// `[controller]` sets (`imm-sim design MACHINE --emit c` writes them as `IMM_PAPER_DESIGN`);
/// the rest of the design (design position 0.05 m, the Riccati solver's tolerances) is
/// `Design::paper_default()`'s, the drive limits are `ImmConfig::u_min` / `u_max`.
/// `imm_config_default` sets `Design::paper_default()`'s values. Validated only for a paper
/// design, each field by its own `IMM_FIELD_PAPER_*`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmPaperDesign {
    /// Diagonal of the state weight Qs (scaled units; finite, >= 0).
    pub q: [imm_real; 4],
    /// Input weight r of eq. (25) (finite, > 0).
    pub r: imm_real,
    /// Robustness level rho of eq. (25) (finite, above rho* of the design point).
    pub rho: imm_real,
    /// Diagonal of the disturbance input matrix N (scaled units; finite).
    pub n: [imm_real; 4],
    /// State scaling T \[rad/s, Pa, m, m/s per scaled unit\] (finite, > 0).
    pub scale: [imm_real; 4],
    /// Piston velocity of the design point \[m/s\] (finite).
    pub design_velocity: imm_real,
    /// 1: `u = sat(u_d - K E)` (the default); 0: the paper's pure `u = sat(-K E)`.
    pub feedforward: u32,
    /// Newton-Kleinman refinement steps of each Riccati solve (0..=255; default 1).
    pub refinement_steps: u32,
}

/// Everything `imm_init` needs. Every bit pattern is a valid `ImmConfig` (integers, no C
/// enums or bools), so a configuration read from flash or a bus cannot be undefined
/// behaviour; `imm_init` validates every field. Start from `imm_config_default`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmConfig {
    /// Plant (and controller model) parameters.
    pub plant: ImmPlant,
    /// One of `IMM_DESIGN_*`.
    pub design: u32,
    /// Sensors (`IMM_SENSOR_*` bits); the paper designs need `IMM_SENSOR_ALL`.
    pub sensor_mask: u32,
    /// Control period ts \[s\] (finite, > 0): the spacing of the `imm_tick` calls.
    pub ts: imm_real,
    /// Lower drive command limit \[V\] (eq. 3).
    pub u_min: imm_real,
    /// Upper drive command limit \[V\] (> u_min).
    pub u_max: imm_real,
    /// Pressure limit \[Pa\] of the robust design (> 0; `INFINITY`: none); unused otherwise.
    pub p_max: imm_real,
    /// One of `IMM_REFERENCE_*`.
    pub reference: u32,
    /// Stages in use of `stages` (`IMM_REFERENCE_STAGES`: 1..=`IMM_MAX_STAGES`).
    pub n_stages: u32,
    /// Blend duration between stages \[s\] (`IMM_REFERENCE_STAGES`; finite, > 0).
    pub blend: imm_real,
    /// Non-zero: a last blend brings the axis to rest (`IMM_REFERENCE_STAGES`).
    pub stop: u32,
    /// The stage table (`IMM_REFERENCE_STAGES`).
    pub stages: [ImmStage; 8],
    /// Feedback gain K of `IMM_DESIGN_GAIN` \[V/(rad/s), V/Pa, V/m, V/(m/s)\] (finite);
    /// unused otherwise.
    pub gain: [imm_real; 4],
    /// The paper designs' settings; unused by the other designs.
    pub paper: ImmPaperDesign,
}

/// The robust design (`IMM_DESIGN_ROBUST`, `ConstrainedTracker20`) as constants designed
/// offline (`imm-sim design MACHINE --emit c` writes `IMM_ROBUST_DESIGN`), for
/// [`imm_init_robust_stored`]: the ADMM cache, the Kalman gain, the mass estimate's transition
/// and the design's solver and filter settings; nothing is solved on the target. Everything
/// else comes from the `ImmConfig` (plant, drive limits, pressure limit, reference), which must
/// be the configuration the constants were designed for: the constants cannot be checked
/// against the plant, only `ts`, the sensors and whether there is a pressure limit are.
/// Scaled units: a scaled state is the state divided by `scale`; matrices are row-major. Every
/// bit pattern is a valid `ImmRobustDesign` (floats and `uint32_t`); every field is validated.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmRobustDesign {
    /// Control period the constants were designed for \[s\] (equal to `ImmConfig::ts`).
    pub ts: imm_real,
    /// Sensors of the Kalman gain (`IMM_SENSOR_*` bits, equal to `ImmConfig::sensor_mask`).
    pub sensor_mask: u32,
    /// 1: designed with a pressure limit (`ImmConfig::p_max` finite; the cache includes
    /// `rho_p`), 0: without (`p_max = INFINITY`).
    pub has_p_max: u32,
    /// 1: `u = sat(u_d - K e)` (the default), 0: the paper's pure `u = sat(-K e)`.
    pub feedforward: u32,
    /// State scaling T (rad/s, Pa, m, m/s per scaled unit; > 0).
    pub scale: [imm_real; 4],
    /// ADMM penalty of the input split \[cost units per V^2\] (> 0).
    pub rho_u: imm_real,
    /// ADMM penalty of the pressure split \[cost units per scaled pressure^2\] (> 0).
    pub rho_p: imm_real,
    /// Exact-penalty weight of the pressure excess \[cost units per scaled pressure\] (> 0).
    pub lambda: imm_real,
    /// ADMM iterations per tick at most (>= 1).
    pub max_iterations: u32,
    /// ADMM primal tolerance \[V; scaled pressure\] (> 0).
    pub eps_primal: imm_real,
    /// ADMM dual tolerance \[cost units\] (> 0).
    pub eps_dual: imm_real,
    /// `IMM_ENGAGEMENT_*`.
    pub engagement: u32,
    /// 1: the load estimate starts from the static force balance (needs the pressure sensor).
    pub equilibrium_start: u32,
    /// Bandwidth of the load estimate's reference filter \[rad/s\] (>= 0; 0: unfiltered).
    pub load_bandwidth: imm_real,
    /// Sensor noise std (rad/s, Pa, m, m/s; > 0 where measured).
    pub meas_std: [imm_real; 4],
    /// Process noise intensity on dx1..dx4 (per sqrt(s); >= 0).
    pub process_std: [imm_real; 4],
    /// Load random-walk intensity \[N/sqrt(s)\] (> 0).
    pub load_rate_std: imm_real,
    /// Scale of the load state in the filter \[N\] (> 0).
    pub load_scale: imm_real,
    /// 1: the moving mass is estimated on line (needs `transition`), 0: the model's mass.
    pub has_mass: u32,
    /// Prior std of the mass error \[kg\] (> 0; with `has_mass`).
    pub mass_prior_std: imm_real,
    /// Random-walk intensity of the mass error \[kg/sqrt(s)\] (>= 0; with `has_mass`).
    pub mass_rate_std: imm_real,
    /// Lower bound of the mass estimate, a multiple of `plant.mt` (> 0; with `has_mass`).
    pub mass_min_ratio: imm_real,
    /// Upper bound of the mass estimate, a multiple of `plant.mt` (> `mass_min_ratio`).
    pub mass_max_ratio: imm_real,
    /// ZOH transition of the scaled model.
    pub phi: [[imm_real; 4]; 4],
    /// ZOH input column of the scaled model \[scaled units per V\].
    pub gamma: [imm_real; 4],
    /// Stationary LQR gain \[V per scaled unit\].
    pub k_inf: [imm_real; 4],
    /// Time-varying ADMM gains `K_j`, `j = 0..IMM_ROBUST_HORIZON-1` \[V per scaled unit\].
    pub k: [[imm_real; 4]; 20],
    /// `1 / Quu_j` \[1 / (cost units per V^2)\].
    pub inv_quu: [imm_real; 20],
    /// Kalman gain of the load observer, 5 x 4 (rows x1..x4 and the load \[N\]; columns the
    /// sensors; physical units per physical unit).
    pub kalman: [[imm_real; 4]; 5],
    /// The mass estimate's scaled ZOH transition of the load-augmented model, 5 x 5 (used with
    /// `has_mass`; otherwise ignored).
    pub transition: [[imm_real; 5]; 5],
}

/// The melt and cavity model of the injection cycle (`imm_core::process::ProcessParams`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmProcess {
    /// Screw cross-section A_s \[m^2\] (> 0).
    pub a_s: imm_real,
    /// Antechamber volume at y = 0, V_s0 \[m^3\] (> 0).
    pub v_s0: imm_real,
    /// Bulk modulus of the melt beta_m \[Pa\] (> 0).
    pub beta_m: imm_real,
    /// Cavity volume V_c \[m^3\] (> 0).
    pub v_c: imm_real,
    /// Flow resistance of nozzle, sprue and gate R0 \[Pa s/m^3\] (> 0).
    pub r0: imm_real,
    /// Flow resistance of the full cavity R1 \[Pa s/m^3\] (>= 0).
    pub r1: imm_real,
    /// Half-width of the full-cavity knee, a fraction of `v_c` (in (0, 1)).
    pub knee: imm_real,
}

/// One holding-pressure stage.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmHoldStage {
    /// Hydraulic pressure \[Pa\] (finite, >= 0).
    pub pressure: imm_real,
    /// Duration \[s\] (finite, >= `hold_blend`).
    pub duration: imm_real,
}

/// The injection cycle (`IMM_DESIGN_CYCLE`): the process model, the filling velocity stages
/// over stroke, the switchover and the holding-pressure profile (the `[process]` and `[cycle]`
/// of a scenario). The axis, its drive limits, `ts`, the sensors and the fill's pressure limit
/// are the `ImmConfig`'s (cycles run with `plant.fl = 0`: the melt is the load). Every bit
/// pattern is valid; `imm_cycle_config_default` gives the plate cycle of the Rust firmware.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmCycleConfig {
    /// The controller's process model (and the simulated one of the plant functions).
    pub process: ImmProcess,
    /// Filling stages in use (1..=`IMM_MAX_STAGES`).
    pub n_stages: u32,
    /// Blend between filling stages \[s\] (> 0).
    pub blend: imm_real,
    /// Filling velocity stages (the profile over its own time, not brought to rest).
    pub stages: [ImmStage; 8],
    /// Switchover at this stroke \[m\] (0: not used).
    pub switchover_stroke: imm_real,
    /// Switchover at this hydraulic pressure \[Pa\] (0: not used).
    pub switchover_pressure: imm_real,
    /// Switchover at this time since the start \[s\] (0: not used).
    pub switchover_time: imm_real,
    /// Holding stages in use (1..=`IMM_MAX_HOLD_STAGES`).
    pub n_hold: u32,
    /// Blend between holding stages \[s\] (> 0).
    pub hold_blend: imm_real,
    /// Holding-pressure stages over the time since the switchover.
    pub hold: [ImmHoldStage; 8],
    /// Half-width of the stroke clock's window \[m\] (> 0).
    pub stroke_delta: imm_real,
    /// Stroke up to which the simulated melt model is valid \[m\] (plant functions only).
    pub plant_y_max: imm_real,
}

/// The cycle's constants designed offline (`imm-sim design MACHINE --emit c` writes
/// `IMM_CYCLE_DESIGN`), for [`imm_init_cycle_stored`]: the filling tracker's (designed on the
/// axis with `FL = 0`) and the holding-pressure loop's gain.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmCycleDesign {
    /// The filling tracker (the robust design of the axis with `FL = 0`).
    pub fill: ImmRobustDesign,
    /// The pressure loop's gain \[V/(rad/s), V/Pa, V/(Pa s)\] (`PressureLoop::gain`).
    pub hold_gain: [imm_real; 3],
}

/// What one `imm_tick` returns.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmOutput {
    /// The command to apply \[V\], within `[u_min, u_max]`.
    pub u: imm_real,
    /// The feedforward u_d of this tick \[V\].
    pub u_ff: imm_real,
    /// The command before saturation \[V\] (robust design: the clipped LQR move).
    pub u_unsat: imm_real,
    /// The reference state x_d at this tick (rad/s, Pa, m, m/s). The cycle: `{0, p_hold, 0, 0}`
    /// with `p_hold` the holding-pressure reference \[Pa\] while holding (0 while filling);
    /// its `u_ff` is 0 and `u_unsat` is `u`.
    pub x_ref: [imm_real; 4],
    /// `IMM_STATUS_*` bits.
    pub status: u32,
    /// `IMM_PHASE_*` (`IMM_PHASE_NONE` for the axis designs; the cycle: `IMM_PHASE_FILL`,
    /// `IMM_PHASE_HOLD`, `IMM_PHASE_DONE`).
    pub phase: u32,
}

const MAGIC: u32 = 0x494D_4D43; // "IMMC"

/// The fixed-gain law of `IMM_DESIGN_GAIN`: `u = sat(u_d - K (x - x_d))`, the flat reference
/// `(x_d, u_d)` of the nominal plant at the tick's profile sample. The operations and their
/// order are those of `examples/firmware/src/scenario.rs` `FrozenGain` (`r.u - (K (x -
/// r.x))[0]`, then the saturation), so the command is bit-identical to the Rust firmware's
/// in the same scalar (the unit test `gain_law_is_the_firmware_frozen_gain` checks f32 and
/// f64). A non-finite measurement or an overflowing product applies the feedforward alone
/// (saturated; a non-finite feedforward: `u_min`) and reports `IMM_STATUS_MEASUREMENT_FAULT`.
#[derive(Clone, Copy, Debug)]
struct GainLaw<T: Real> {
    plant: ImmServo<T>,
    k: SMatrix<T, 1, 4>,
    u_min: T,
    u_max: T,
}

/// What the gain law returns for one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
struct GainTick<T> {
    u: T,
    u_ff: T,
    u_unsat: T,
    x_ref: SVector<T, 4>,
    status: u32,
}

impl<T: Real> GainLaw<T> {
    fn update(&self, y: &SVector<T, 4>, sample: &reference::FlatSample<T>) -> GainTick<T> {
        let r = self.plant.flat_reference(sample);
        let measured = y.iter().all(|v| v.finite());
        let v = if measured { r.u - (self.k * (y - r.x))[0] } else { T::NAN };
        let (v, status) = if v.finite() {
            (v, 0)
        } else {
            (if r.u.finite() { r.u } else { self.u_min }, IMM_STATUS_MEASUREMENT_FAULT)
        };
        let (u, sat) = if v < self.u_min {
            (self.u_min, IMM_STATUS_SATURATED_LOW)
        } else if v > self.u_max {
            (self.u_max, IMM_STATUS_SATURATED_HIGH)
        } else {
            (v, 0)
        };
        GainTick { u, u_ff: r.u, u_unsat: v, x_ref: r.x, status: status | sat }
    }
}

#[derive(Clone, Copy)]
#[repr(C)]
union Body {
    #[cfg(feature = "paper")]
    paper: RobustTracker<imm_real>,
    #[cfg(feature = "robust")]
    robust: ConstrainedTracker20<imm_real>,
    gain: GainLaw<imm_real>,
    #[cfg(feature = "cycle")]
    cycle: CycleController20<imm_real>,
}

const KIND_PAPER: u32 = 1;
const KIND_ROBUST: u32 = 2;
const KIND_GAIN: u32 = 3;
const KIND_CYCLE: u32 = 4;

/// The controller as it lies in the caller's memory. `magic` is `MAGIC` xor the low 32 bits
/// of the address, so a copied or never-initialised buffer is rejected; `kind` selects the
/// field of `body`.
#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct Slot {
    magic: u32,
    kind: u32,
    profile: VelocityProfile<imm_real>,
    body: Body,
}

/// The caller's memory for one controller, as [`init`] checked it: non-null, aligned for
/// `Slot`, at least `size_of::<Slot>()` writable bytes (`len`, the caller's promise). Only
/// [`init`] makes one. The initialisers build every fallible part first (each in a frame of
/// its own, `#[inline(never)]`, so the temporaries of one part do not share a frame with
/// another's) and write into the place only when nothing can fail any more, so an error
/// leaves the memory untouched; the controller goes in directly as the body's field (the
/// `put_*` methods), then the profile, the kind and the magic (last), never as a whole
/// `Slot` assembled on the stack first.
#[derive(Clone, Copy)]
struct Place(*mut Slot);

impl Place {
    /// Writes the profile, the kind and the magic of this address (last).
    ///
    /// # Safety
    /// The field of `body` that `kind` selects has been written with a valid value.
    #[inline(always)]
    unsafe fn finish(self, kind: u32, profile: &VelocityProfile<imm_real>) {
        let s = self.0;
        // SAFETY: `s` is valid for writes of a Slot (the invariant of Place); the raw field
        // pointers create no reference to the old, possibly uninitialised, contents and
        // `write` neither reads nor drops them.
        unsafe {
            (&raw mut (*s).profile).write(*profile);
            (&raw mut (*s).kind).write(kind);
            (&raw mut (*s).magic).write(MAGIC ^ (s as usize as u32));
        }
    }

    /// Places a copy of the paper design's tracker `t` (`KIND_PAPER`).
    #[cfg(feature = "paper")]
    #[inline(always)]
    fn put_paper(self, t: &RobustTracker<imm_real>, profile: &VelocityProfile<imm_real>) {
        // SAFETY: the invariant of Place (writable, aligned Slot; `body` is a repr(C) union,
        // its fields at offset 0, so the field pointer is aligned and in bounds, and it does
        // not overlap `t`, which is the caller's); the field written is the one KIND_PAPER
        // selects. A byte copy of a Copy type (no intermediate copy on the stack).
        unsafe {
            core::ptr::copy_nonoverlapping(t, &raw mut (*self.0).body.paper, 1);
            self.finish(KIND_PAPER, profile);
        }
    }

    /// Places a copy of the constrained tracker `t` (`KIND_ROBUST`).
    #[cfg(feature = "robust")]
    #[inline(always)]
    fn put_robust(self, t: &ConstrainedTracker20<imm_real>, profile: &VelocityProfile<imm_real>) {
        // SAFETY: as in `put_paper`; the field written is the one KIND_ROBUST selects.
        unsafe {
            core::ptr::copy_nonoverlapping(t, &raw mut (*self.0).body.robust, 1);
            self.finish(KIND_ROBUST, profile);
        }
    }

    /// Places the fixed-gain law (`KIND_GAIN`).
    #[inline(always)]
    fn put_gain(self, law: &GainLaw<imm_real>, profile: &VelocityProfile<imm_real>) {
        // SAFETY: as in `put_paper`; the field written is the one KIND_GAIN selects.
        unsafe {
            core::ptr::copy_nonoverlapping(law, &raw mut (*self.0).body.gain, 1);
            self.finish(KIND_GAIN, profile);
        }
    }

    /// Places a copy of the cycle controller `c` (`KIND_CYCLE`; the profile is its filling
    /// profile).
    #[cfg(feature = "cycle")]
    #[inline(always)]
    fn put_cycle(self, c: &CycleController20<imm_real>) {
        // SAFETY: as in `put_paper`; the field written is the one KIND_CYCLE selects.
        unsafe {
            core::ptr::copy_nonoverlapping(c, &raw mut (*self.0).body.cycle, 1);
            self.finish(KIND_CYCLE, c.profile());
        }
    }
}

/// Bytes of controller memory `imm_init` needs (the same for every design).
#[unsafe(no_mangle)]
pub extern "C" fn imm_controller_size() -> usize {
    size_of::<Slot>()
}

/// Alignment \[bytes\] the controller memory must have.
#[unsafe(no_mangle)]
pub extern "C" fn imm_controller_align() -> usize {
    align_of::<Slot>()
}

/// The library version, a static NUL-terminated string.
#[unsafe(no_mangle)]
pub extern "C" fn imm_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The default configuration: `ImmParams::default()`, the paper's every-tick design, ts =
/// 0.5 ms, all sensors, u in [0, 3.14] V, no pressure limit, profile vd1, [`DEFAULT_GAIN`].
fn config_default() -> ImmConfig {
    let p = ImmParams::<imm_real>::default();
    ImmConfig {
        plant: ImmPlant {
            kv: p.kv,
            td: p.td,
            beta_e: p.beta_e,
            vg: p.vg,
            a1: p.a1,
            dp: p.dp,
            ct: p.ct,
            bp: p.bp,
            k: p.k,
            mt: p.mt,
            fl: p.fl,
            y_min: p.y_min,
            y_max: p.y_max,
        },
        design: IMM_DESIGN_PAPER_EVERY_TICK,
        sensor_mask: IMM_SENSOR_ALL,
        ts: 5e-4,
        u_min: p.u_min,
        u_max: p.u_max,
        p_max: imm_real::INFINITY,
        reference: IMM_REFERENCE_VD1,
        n_stages: 0,
        blend: 0.01,
        stop: 1,
        stages: [ImmStage { velocity: 0.0, stroke: 0.0 }; MAX_STAGES],
        gain: DEFAULT_GAIN.map(|g| g as imm_real),
        paper: paper_design_default(),
    }
}

/// `Design::paper_default()`'s values of the fields of [`ImmPaperDesign`].
fn paper_design_default() -> ImmPaperDesign {
    let d = Design::<imm_real>::paper_default();
    ImmPaperDesign {
        q: d.q.into(),
        r: d.r,
        rho: d.rho,
        n: d.n.into(),
        scale: d.scale.into(),
        design_velocity: d.design_velocity,
        feedforward: u32::from(d.feedforward),
        refinement_steps: u32::from(d.riccati.max_refinement_steps),
    }
}

/// The paper design with gain `policy` for `cfg` (`cfg.paper`, the drive limits, the rest of
/// `Design::paper_default()`), or the field of `cfg.paper` that cannot be one.
#[cfg(feature = "paper")]
fn paper_design_of(cfg: &ImmConfig, policy: GainPolicy) -> Result<Design<imm_real>, Bad> {
    let p = &cfg.paper;
    if p.feedforward > 1 {
        return Err(invalid(ImmField::IMM_FIELD_PAPER_FEEDFORWARD));
    }
    let steps = u8::try_from(p.refinement_steps)
        .map_err(|_| invalid(ImmField::IMM_FIELD_PAPER_REFINEMENT_STEPS))?;
    let d = Design::<imm_real>::paper_default();
    let design = Design {
        q: SVector::from(p.q),
        r: p.r,
        rho: p.rho,
        n: SVector::from(p.n),
        scale: SVector::from(p.scale),
        u_min: cfg.u_min,
        u_max: cfg.u_max,
        policy,
        feedforward: p.feedforward == 1,
        design_velocity: p.design_velocity,
        riccati: Options { max_refinement_steps: steps, ..d.riccati },
        ..d
    };
    design.validate().map_err(paper_error)?;
    Ok(design)
}

/// The status and field of a paper design's error (`Design::validate`, `RobustTracker::new`).
#[cfg(feature = "paper")]
fn paper_error(e: DesignError) -> Bad {
    use ImmField::*;
    let field = match e {
        DesignError::Q { .. } => IMM_FIELD_PAPER_Q,
        DesignError::R => IMM_FIELD_PAPER_R,
        DesignError::Rho | DesignError::RhoBelowCritical { .. } => IMM_FIELD_PAPER_RHO,
        DesignError::N { .. } => IMM_FIELD_PAPER_N,
        DesignError::Scale { .. } => IMM_FIELD_PAPER_SCALE,
        DesignError::DesignPoint => IMM_FIELD_PAPER_DESIGN_VELOCITY,
        e => return design_error(e),
    };
    match e {
        DesignError::RhoBelowCritical { .. } => (ImmStatus::IMM_DESIGN_FAILED, field),
        _ => invalid(field),
    }
}

/// Default `ImmConfig::gain` \[V/(rad/s), V/Pa, V/m, V/(m/s)\]: the SI gain of the paper's
/// default design at 100 mm/s to three digits (docs/model.md section 6), the constant
/// `FROZEN_GAIN_SI` of the Rust firmware's frozen-gain baseline (`examples/firmware/src/scenario.rs`).
const DEFAULT_GAIN: [f64; 4] = [0.0475, 2.30e-5, 30.0, 174.0];

/// Fills `*cfg` with the default configuration (`ImmParams::default()`, the paper's
/// every-tick design, ts = 0.5 ms, all sensors, u in \[0, 3.14\] V, no pressure limit,
/// profile vd1, a 10 ms blend for a stage table, the gain of `IMM_DESIGN_GAIN`
/// {0.0475, 2.30e-5, 30.0, 174.0}: the paper's design-point gain to three digits,
/// docs/model.md section 6).
///
/// # Safety
/// `cfg` is null or points to writable memory for one `ImmConfig`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_config_default(cfg: *mut ImmConfig) -> ImmStatus {
    if let Err(s) = check_ptr(cfg) {
        return s;
    }
    // SAFETY: non-null and aligned (checked), writable for one ImmConfig (the caller's
    // promise); `write` does not read the old, possibly uninitialised, contents.
    unsafe { cfg.write(config_default()) };
    ImmStatus::IMM_OK
}

fn check_ptr<T>(p: *const T) -> Result<(), ImmStatus> {
    if p.is_null() {
        Err(ImmStatus::IMM_NULL_POINTER)
    } else if !(p as usize).is_multiple_of(align_of::<T>()) {
        Err(ImmStatus::IMM_BAD_ALIGNMENT)
    } else {
        Ok(())
    }
}

type Bad = (ImmStatus, ImmField);

fn invalid(f: ImmField) -> Bad {
    (ImmStatus::IMM_INVALID_FIELD, f)
}

fn plant_field(e: ParameterError) -> ImmField {
    use ImmField::*;
    match e {
        ParameterError::Kv => IMM_FIELD_KV,
        ParameterError::Td => IMM_FIELD_TD,
        ParameterError::BetaE => IMM_FIELD_BETA_E,
        ParameterError::Vg => IMM_FIELD_VG,
        ParameterError::A1 => IMM_FIELD_A1,
        ParameterError::Dp => IMM_FIELD_DP,
        ParameterError::Ct => IMM_FIELD_CT,
        ParameterError::Bp => IMM_FIELD_BP,
        ParameterError::K => IMM_FIELD_K,
        ParameterError::Mt => IMM_FIELD_MT,
        ParameterError::Fl => IMM_FIELD_FL,
        ParameterError::UMin => IMM_FIELD_U_MIN,
        ParameterError::UMax => IMM_FIELD_U_MAX,
        ParameterError::YMin => IMM_FIELD_Y_MIN,
        ParameterError::YMax => IMM_FIELD_Y_MAX,
        ParameterError::ChamberVolume => IMM_FIELD_CHAMBER_VOLUME,
        _ => IMM_FIELD_DESIGN,
    }
}

/// The plant of `cfg` (its parameters and the command limits), validated.
fn plant_of(cfg: &ImmConfig) -> Result<ImmServo<imm_real>, Bad> {
    let p = &cfg.plant;
    let params = ImmParams {
        kv: p.kv,
        td: p.td,
        beta_e: p.beta_e,
        vg: p.vg,
        a1: p.a1,
        dp: p.dp,
        ct: p.ct,
        bp: p.bp,
        k: p.k,
        mt: p.mt,
        fl: p.fl,
        u_min: cfg.u_min,
        u_max: cfg.u_max,
        y_min: p.y_min,
        y_max: p.y_max,
    };
    ImmServo::new(params).map_err(|e| invalid(plant_field(e)))
}

/// The reference profile of `cfg`, validated.
fn profile_of(cfg: &ImmConfig) -> Result<VelocityProfile<imm_real>, Bad> {
    match cfg.reference {
        IMM_REFERENCE_VD1 => Ok(reference::vd1()),
        IMM_REFERENCE_VD2 => Ok(reference::vd2()),
        IMM_REFERENCE_STAGES => {
            let n = cfg.n_stages as usize;
            if !(1..=MAX_STAGES).contains(&n) {
                return Err(invalid(ImmField::IMM_FIELD_N_STAGES));
            }
            let mut st = [Stage { velocity: 0.0, stroke: 0.0 }; MAX_STAGES];
            for (d, s) in st.iter_mut().zip(cfg.stages.iter()) {
                *d = Stage { velocity: s.velocity, stroke: s.stroke };
            }
            VelocityProfile::multi_stage(&st[..n], cfg.blend, cfg.stop != 0).map_err(|e| {
                invalid(match e {
                    ProfileError::Empty | ProfileError::TooManyStages => {
                        ImmField::IMM_FIELD_N_STAGES
                    }
                    ProfileError::Blend | ProfileError::Duration => ImmField::IMM_FIELD_BLEND,
                    _ => ImmField::IMM_FIELD_STAGES,
                })
            })
        }
        _ => Err(invalid(ImmField::IMM_FIELD_REFERENCE)),
    }
}

/// The status (an invalid field, or a failed design) and the field a design error is about.
fn design_error(e: DesignError) -> Bad {
    use ImmField::*;
    let field = match e {
        DesignError::InputLimits => IMM_FIELD_U_MAX,
        DesignError::ControlPeriod => IMM_FIELD_TS,
        DesignError::PressureLimit => IMM_FIELD_P_MAX,
        DesignError::Estimator(_) | DesignError::Observer(_) => IMM_FIELD_SENSOR_MASK,
        _ => IMM_FIELD_DESIGN,
    };
    match e {
        DesignError::InputLimits | DesignError::ControlPeriod | DesignError::PressureLimit => {
            invalid(field)
        }
        _ => (ImmStatus::IMM_DESIGN_FAILED, field),
    }
}

/// The checks of [`imm_init_robust_stored`] on `d` for `cfg` (see [`ImmRobustDesign`]).
fn check_robust_design(cfg: &ImmConfig, d: &ImmRobustDesign) -> Result<(), Bad> {
    use ImmField::*;
    let fin = |v: &[imm_real]| v.iter().all(|x| x.is_finite());
    let pos = |v: imm_real| v.is_finite() && v > 0.0;
    let nonneg = |v: imm_real| v.is_finite() && v >= 0.0;
    let flag = |v: u32| v <= 1;
    let m = cfg.sensor_mask;
    let sensors = [m & 1 != 0, m & 2 != 0, m & 4 != 0, m & 8 != 0];
    let meas_ok = (0..4).all(|i| !sensors[i] || pos(d.meas_std[i]));
    let mass_ok = |ok: bool| d.has_mass == 0 || ok;
    let ratio = d.mass_min_ratio > 0.0 && d.mass_min_ratio < d.mass_max_ratio;
    let checks = [
        (pos(d.ts) && d.ts == cfg.ts, IMM_FIELD_ROBUST_TS),
        (d.sensor_mask == cfg.sensor_mask, IMM_FIELD_ROBUST_SENSOR_MASK),
        (
            flag(d.has_p_max) && (d.has_p_max == 1) == cfg.p_max.is_finite(),
            IMM_FIELD_ROBUST_HAS_P_MAX,
        ),
        (flag(d.feedforward), IMM_FIELD_ROBUST_FEEDFORWARD),
        (d.scale.iter().all(|&v| pos(v)), IMM_FIELD_ROBUST_SCALE),
        (pos(d.rho_u), IMM_FIELD_ROBUST_RHO_U),
        (pos(d.rho_p), IMM_FIELD_ROBUST_RHO_P),
        (pos(d.lambda), IMM_FIELD_ROBUST_LAMBDA),
        (d.max_iterations >= 1, IMM_FIELD_ROBUST_MAX_ITERATIONS),
        (pos(d.eps_primal), IMM_FIELD_ROBUST_EPS_PRIMAL),
        (pos(d.eps_dual), IMM_FIELD_ROBUST_EPS_DUAL),
        (d.engagement <= IMM_ENGAGEMENT_WHEN_PREDICTED, IMM_FIELD_ROBUST_ENGAGEMENT),
        (flag(d.equilibrium_start), IMM_FIELD_ROBUST_EQUILIBRIUM_START),
        (nonneg(d.load_bandwidth), IMM_FIELD_ROBUST_LOAD_BANDWIDTH),
        (meas_ok, IMM_FIELD_ROBUST_MEAS_STD),
        (d.process_std.iter().all(|&v| nonneg(v)), IMM_FIELD_ROBUST_PROCESS_STD),
        (pos(d.load_rate_std), IMM_FIELD_ROBUST_LOAD_RATE_STD),
        (pos(d.load_scale), IMM_FIELD_ROBUST_LOAD_SCALE),
        (flag(d.has_mass), IMM_FIELD_ROBUST_HAS_MASS),
        (mass_ok(pos(d.mass_prior_std)), IMM_FIELD_ROBUST_MASS_PRIOR_STD),
        (mass_ok(nonneg(d.mass_rate_std)), IMM_FIELD_ROBUST_MASS_RATE_STD),
        (mass_ok(fin(&[d.mass_min_ratio, d.mass_max_ratio]) && ratio), IMM_FIELD_ROBUST_MASS_RATIO),
        (fin(d.phi.as_flattened()), IMM_FIELD_ROBUST_PHI),
        (fin(&d.gamma), IMM_FIELD_ROBUST_GAMMA),
        (fin(&d.k_inf), IMM_FIELD_ROBUST_K_INF),
        (fin(d.k.as_flattened()), IMM_FIELD_ROBUST_K),
        (fin(&d.inv_quu), IMM_FIELD_ROBUST_INV_QUU),
        (fin(d.kalman.as_flattened()), IMM_FIELD_ROBUST_KALMAN),
        (mass_ok(fin(d.transition.as_flattened())), IMM_FIELD_ROBUST_TRANSITION),
    ];
    match checks.iter().find(|(ok, _)| !ok) {
        Some(&(_, f)) => Err(invalid(f)),
        None => Ok(()),
    }
}

/// The constrained tracker's design from `cfg` and the stored `d` (checked): the defaults of
/// `ConstrainedDesign::with_period(cfg.ts)` for what the target does not use (the weights,
/// which enter only through the cache and the penalties), everything else from `d` and `cfg`.
#[cfg(any(feature = "robust", feature = "cycle"))]
fn robust_design_of(cfg: &ImmConfig, d: &ImmRobustDesign) -> ConstrainedDesign<imm_real> {
    let m = cfg.sensor_mask;
    let sensors = [m & 1 != 0, m & 2 != 0, m & 4 != 0, m & 8 != 0];
    let mut c = ConstrainedDesign::<imm_real>::with_period(cfg.ts);
    let e = &mut c.estimating;
    e.base.u_min = cfg.u_min;
    e.base.u_max = cfg.u_max;
    e.base.scale = SVector::from(d.scale);
    e.base.feedforward = d.feedforward == 1;
    e.load_bandwidth = d.load_bandwidth;
    e.estimator = KalmanDesign {
        sensors,
        meas_std: SVector::from(d.meas_std),
        process_std: SVector::from(d.process_std),
        load_rate_std: d.load_rate_std,
        load_scale: d.load_scale,
    };
    c.p_max = cfg.p_max;
    c.rho_u = d.rho_u;
    c.rho_p = d.rho_p;
    c.lambda = d.lambda;
    c.max_iterations = d.max_iterations;
    c.eps_primal = d.eps_primal;
    c.eps_dual = d.eps_dual;
    c.engagement = if d.engagement == IMM_ENGAGEMENT_WHEN_PREDICTED {
        Engagement::WhenPredicted
    } else {
        Engagement::WhenClipped
    };
    c.equilibrium_start = d.equilibrium_start == 1;
    c.mass = (d.has_mass == 1).then_some(MassDesign {
        prior_std: d.mass_prior_std,
        rate_std: d.mass_rate_std,
        min_ratio: d.mass_min_ratio,
        max_ratio: d.mass_max_ratio,
    });
    c
}

/// The constrained tracker from the stored `d`, which [`check_robust_design`] has accepted
/// (see [`imm_init_robust_stored`]; the errors: [`stored_error`]); a frame of its own (the
/// cache and design temporaries are gone when the caller goes on), returning
/// `with_cache`'s result as it is (no copy of the tracker into another `Result`).
#[cfg(any(feature = "robust", feature = "cycle"))]
#[inline(never)]
fn robust_stored(
    cfg: &ImmConfig,
    plant: ImmServo<imm_real>,
    d: &ImmRobustDesign,
    reanchor_position: bool,
) -> Result<ConstrainedTracker20<imm_real>, DesignError> {
    let mut design = robust_design_of(cfg, d);
    design.reanchor_position = reanchor_position;
    let row = |r: &[imm_real; 4]| SMatrix::<imm_real, 1, 4>::from_fn(|_, j| r[j]);
    let cache = ConstrainedCache {
        phi: SMatrix::<imm_real, 4, 4>::from_fn(|i, j| d.phi[i][j]),
        gamma: SVector::from(d.gamma),
        k_inf: row(&d.k_inf),
        k: d.k.map(|r| row(&r)),
        inv_quu: d.inv_quu,
    };
    let kalman = SMatrix::<imm_real, 5, 4>::from_fn(|i, j| d.kalman[i][j]);
    let transition =
        (d.has_mass == 1).then(|| SMatrix::<imm_real, 5, 5>::from_fn(|i, j| d.transition[i][j]));
    ConstrainedTracker20::with_cache(plant, design, cache, kalman, transition)
}

/// The status and field of an error of [`robust_stored`].
#[cfg(any(feature = "robust", feature = "cycle"))]
fn stored_error(e: DesignError) -> Bad {
    match e {
        DesignError::Estimator(_) | DesignError::Observer(_) => {
            invalid(ImmField::IMM_FIELD_ROBUST_KALMAN)
        }
        e => design_error(e),
    }
}

/// The checks common to every design: the plant, `ts`, the sensor mask and the reference.
fn common(cfg: &ImmConfig) -> Result<(ImmServo<imm_real>, VelocityProfile<imm_real>), Bad> {
    let plant = plant_of(cfg)?;
    if !(cfg.ts.is_finite() && cfg.ts > 0.0) {
        return Err(invalid(ImmField::IMM_FIELD_TS));
    }
    if cfg.sensor_mask & !IMM_SENSOR_ALL != 0 || cfg.sensor_mask == 0 {
        return Err(invalid(ImmField::IMM_FIELD_SENSOR_MASK));
    }
    Ok((plant, profile_of(cfg)?))
}

/// The robust design's pressure limit check (`> 0`, `INFINITY`: none).
fn check_p_max(cfg: &ImmConfig) -> Result<(), Bad> {
    if cfg.p_max > 0.0 { Ok(()) } else { Err(invalid(ImmField::IMM_FIELD_P_MAX)) }
}

#[cfg(not(feature = "robust"))]
fn build_robust_stored(_: &ImmConfig, _: &ImmRobustDesign, _: Place) -> Result<(), Bad> {
    Err(invalid(ImmField::IMM_FIELD_DESIGN))
}

#[cfg(feature = "robust")]
#[inline(never)]
fn build_robust_stored(cfg: &ImmConfig, d: &ImmRobustDesign, place: Place) -> Result<(), Bad> {
    // matched by reference: the profile is not moved out of the result (one copy)
    let parts = common(cfg);
    let (plant, profile) = match &parts {
        Ok((plant, profile)) => (*plant, profile),
        Err(b) => return Err(*b),
    };
    if cfg.design != IMM_DESIGN_ROBUST {
        return Err(invalid(ImmField::IMM_FIELD_DESIGN));
    }
    check_p_max(cfg)?;
    check_robust_design(cfg, d)?;
    // matched by reference: the tracker is copied once, from the result into `place`
    match &robust_stored(cfg, plant, d, true) {
        Ok(t) => {
            place.put_robust(t, profile);
            Ok(())
        }
        Err(e) => Err(stored_error(*e)),
    }
}

/// The plate cycle of the Rust firmware (`examples/firmware/src/cycle.rs`): the default
/// process, 60 mm/s over 40 mm then 30 mm/s over 25 mm with 30 ms blends, switchover at
/// 62 mm, 3 MPa held for 0.5 s (30 ms blend), the default stroke window, the simulated melt
/// valid up to 84 mm.
fn cycle_config_default() -> ImmCycleConfig {
    let p = ProcessParams::<imm_real>::default();
    let c = |v: f64| v as imm_real;
    let mut stages = [ImmStage { velocity: 0.0, stroke: 0.0 }; MAX_STAGES];
    stages[0] = ImmStage { velocity: c(0.06), stroke: c(0.040) };
    stages[1] = ImmStage { velocity: c(0.03), stroke: c(0.025) };
    let mut hold = [ImmHoldStage { pressure: 0.0, duration: 0.0 }; MAX_HOLD_STAGES];
    hold[0] = ImmHoldStage { pressure: c(3.0e6), duration: c(0.5) };
    ImmCycleConfig {
        process: ImmProcess {
            a_s: p.a_s,
            v_s0: p.v_s0,
            beta_m: p.beta_m,
            v_c: p.v_c,
            r0: p.r0,
            r1: p.r1,
            knee: p.knee,
        },
        n_stages: 2,
        blend: c(0.03),
        stages,
        switchover_stroke: c(0.062),
        switchover_pressure: 0.0,
        switchover_time: 0.0,
        n_hold: 1,
        hold_blend: c(0.03),
        hold,
        stroke_delta: c(DEFAULT_STROKE_DELTA),
        plant_y_max: c(0.084),
    }
}

/// Fills `*cycle_cfg` with the Rust firmware's plate cycle (see `ImmCycleConfig`): the default
/// process model (`ProcessParams::default`), filling 60 mm/s over 40 mm then 30 mm/s over
/// 25 mm (30 ms blends), switchover at 62 mm stroke, 3 MPa held for 0.5 s (30 ms blend), the
/// stroke window 0.05 mm, the simulated melt valid up to 84 mm.
///
/// # Safety
/// `cycle_cfg` is null or points to writable memory for one `ImmCycleConfig`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_cycle_config_default(cycle_cfg: *mut ImmCycleConfig) -> ImmStatus {
    if let Err(s) = check_ptr(cycle_cfg) {
        return s;
    }
    // SAFETY: non-null and aligned (checked), writable (the caller's promise).
    unsafe { cycle_cfg.write(cycle_config_default()) };
    ImmStatus::IMM_OK
}

fn process_field(e: ProcessError) -> ImmField {
    use ImmField::*;
    match e {
        ProcessError::AS => IMM_FIELD_CYCLE_A_S,
        ProcessError::VS0 => IMM_FIELD_CYCLE_V_S0,
        ProcessError::BetaM => IMM_FIELD_CYCLE_BETA_M,
        ProcessError::VC => IMM_FIELD_CYCLE_V_C,
        ProcessError::R0 => IMM_FIELD_CYCLE_R0,
        ProcessError::R1 => IMM_FIELD_CYCLE_R1,
        ProcessError::Knee => IMM_FIELD_CYCLE_KNEE,
        _ => IMM_FIELD_CYCLE_ANTECHAMBER,
    }
}

fn process_of(c: &ImmCycleConfig) -> ProcessParams<imm_real> {
    let p = &c.process;
    ProcessParams {
        a_s: p.a_s,
        v_s0: p.v_s0,
        beta_m: p.beta_m,
        v_c: p.v_c,
        r0: p.r0,
        r1: p.r1,
        knee: p.knee,
    }
}

/// The cycle's filling profile and design (the fill's tracker design `fill`), validated.
#[cfg(feature = "cycle")]
#[inline(never)]
fn cycle_parts(
    c: &ImmCycleConfig,
    fill: ConstrainedDesign<imm_real>,
) -> Result<(VelocityProfile<imm_real>, CycleDesign<imm_real>), Bad> {
    use ImmField::*;
    let n = c.n_stages as usize;
    if !(1..=MAX_STAGES).contains(&n) {
        return Err(invalid(IMM_FIELD_CYCLE_N_STAGES));
    }
    let st = c.stages.map(|s| Stage { velocity: s.velocity, stroke: s.stroke });
    let profile = VelocityProfile::multi_stage(&st[..n], c.blend, false).map_err(|e| {
        invalid(match e {
            ProfileError::Empty | ProfileError::TooManyStages => IMM_FIELD_CYCLE_N_STAGES,
            ProfileError::Blend | ProfileError::Duration => IMM_FIELD_CYCLE_BLEND,
            _ => IMM_FIELD_CYCLE_STAGES,
        })
    })?;
    let criterion = |v: imm_real| (v != 0.0).then_some(v);
    let switchover = SwitchoverDesign {
        stroke: criterion(c.switchover_stroke),
        pressure: criterion(c.switchover_pressure),
        time: criterion(c.switchover_time),
    };
    if !switchover.is_valid() {
        return Err(invalid(IMM_FIELD_CYCLE_SWITCHOVER));
    }
    let nh = c.n_hold as usize;
    if !(1..=MAX_HOLD_STAGES).contains(&nh) {
        return Err(invalid(IMM_FIELD_CYCLE_N_HOLD));
    }
    let hs = c.hold.map(|h| (h.pressure, h.duration));
    let hold = HoldDesign::new(&hs[..nh], c.hold_blend).map_err(|e| {
        invalid(match e {
            CycleError::Hold(HoldError::Blend) => IMM_FIELD_CYCLE_HOLD_BLEND,
            CycleError::Hold(HoldError::Empty | HoldError::TooMany) => IMM_FIELD_CYCLE_N_HOLD,
            _ => IMM_FIELD_CYCLE_HOLD,
        })
    })?;
    if !(c.stroke_delta.is_finite() && c.stroke_delta > 0.0) {
        return Err(invalid(IMM_FIELD_CYCLE_STROKE_DELTA));
    }
    let process = process_of(c);
    let y_max = switchover.stroke.unwrap_or_else(|| profile.stroke());
    process.validate(y_max).map_err(|e| invalid(process_field(e)))?;
    let design = CycleDesign { fill, process, switchover, hold, stroke_delta: c.stroke_delta };
    Ok((profile, design))
}

/// The errors of `CycleController::new` / `from_parts` (after [`cycle_parts`]'s checks).
#[cfg(feature = "cycle")]
fn cycle_error(e: CycleError) -> Bad {
    use ImmField::*;
    match e {
        CycleError::Fill(d) => design_error(d),
        CycleError::Process(p) => invalid(process_field(p)),
        CycleError::Hold(_) => invalid(IMM_FIELD_CYCLE_HOLD),
        CycleError::Switchover => invalid(IMM_FIELD_CYCLE_SWITCHOVER),
        CycleError::StrokeDelta => invalid(IMM_FIELD_CYCLE_STROKE_DELTA),
        CycleError::PressureLoop(_) => (ImmStatus::IMM_DESIGN_FAILED, IMM_FIELD_DESIGN),
    }
}

/// The configuration checks of the cycle: the plant, `ts`, the sensors, `design` and `p_max`
/// (the reference fields are not used).
fn cycle_common(cfg: &ImmConfig) -> Result<ImmServo<imm_real>, Bad> {
    let plant = plant_of(cfg)?;
    if !(cfg.ts.is_finite() && cfg.ts > 0.0) {
        return Err(invalid(ImmField::IMM_FIELD_TS));
    }
    if cfg.sensor_mask & !IMM_SENSOR_ALL != 0 || cfg.sensor_mask == 0 {
        return Err(invalid(ImmField::IMM_FIELD_SENSOR_MASK));
    }
    if cfg.design != IMM_DESIGN_CYCLE {
        return Err(invalid(ImmField::IMM_FIELD_DESIGN));
    }
    check_p_max(cfg)?;
    Ok(plant)
}

/// The cycle designed on target (see [`imm_init_cycle`]).
#[cfg(not(feature = "cycle"))]
fn build_cycle(_: &ImmConfig, _: &ImmCycleConfig, _: Place) -> Result<(), Bad> {
    Err(invalid(ImmField::IMM_FIELD_DESIGN))
}

#[cfg(not(feature = "cycle"))]
fn build_cycle_stored(
    _: &ImmConfig,
    _: &ImmCycleConfig,
    _: &ImmCycleDesign,
    _: Place,
) -> Result<(), Bad> {
    Err(invalid(ImmField::IMM_FIELD_DESIGN))
}

#[cfg(not(feature = "cycle"))]
fn injection_plant(_: &ImmConfig, _: &ImmCycleConfig) -> Result<InjectionPlant<imm_real>, Bad> {
    Err(invalid(ImmField::IMM_FIELD_DESIGN))
}

#[cfg(feature = "cycle")]
#[inline(never)]
fn build_cycle(cfg: &ImmConfig, c: &ImmCycleConfig, place: Place) -> Result<(), Bad> {
    let plant = cycle_common(cfg)?;
    let m = cfg.sensor_mask;
    let sensors = [m & 1 != 0, m & 2 != 0, m & 4 != 0, m & 8 != 0];
    let mut fill = ConstrainedDesign::<imm_real>::with_period(cfg.ts);
    fill.estimating.estimator = KalmanDesign::for_sensors(sensors);
    fill.estimating.base.u_min = cfg.u_min;
    fill.estimating.base.u_max = cfg.u_max;
    fill.p_max = cfg.p_max;
    fill.equilibrium_start = sensors[1];
    fill.reanchor_position = false;
    let (profile, design) = cycle_parts(c, fill)?;
    place_cycle(CycleController20::new(plant, profile, design), place)
}

/// Places the cycle controller of `r` (matched by reference: the controller is copied once,
/// from the result into `place`) or returns its error.
#[cfg(feature = "cycle")]
fn place_cycle(
    r: Result<CycleController20<imm_real>, CycleError>,
    place: Place,
) -> Result<(), Bad> {
    match &r {
        Ok(c) => {
            place.put_cycle(c);
            Ok(())
        }
        Err(e) => Err(cycle_error(*e)),
    }
}

/// The cycle from stored constants (see [`imm_init_cycle_stored`]).
#[cfg(feature = "cycle")]
#[inline(never)]
fn build_cycle_stored(
    cfg: &ImmConfig,
    c: &ImmCycleConfig,
    d: &ImmCycleDesign,
    place: Place,
) -> Result<(), Bad> {
    let plant = cycle_common(cfg)?;
    check_robust_design(cfg, &d.fill)?;
    // The filling tracker is built in this frame (robust_stored's own temporaries in its
    // frame, gone after it returns), the rest in `cycle_stored_from`'s: the two large
    // frames do not add up.
    match robust_stored(cfg, plant, &d.fill, false) {
        Ok(fill) => cycle_stored_from(cfg, c, d, plant, fill, place),
        Err(e) => Err(stored_error(e)),
    }
}

/// The second half of [`build_cycle_stored`]: the cycle from the filling tracker `fill`.
#[cfg(feature = "cycle")]
#[inline(never)]
fn cycle_stored_from(
    cfg: &ImmConfig,
    c: &ImmCycleConfig,
    d: &ImmCycleDesign,
    plant: ImmServo<imm_real>,
    fill: ConstrainedTracker20<imm_real>,
    place: Place,
) -> Result<(), Bad> {
    let (profile, design) = cycle_parts(c, *fill.design())?;
    let hold = PressureLoop::with_gains(plant, d.hold_gain, cfg.ts, cfg.u_min, cfg.u_max)
        .map_err(|_| invalid(ImmField::IMM_FIELD_CYCLE_HOLD_GAIN))?;
    place_cycle(CycleController20::from_parts(fill, hold, profile, design), place)
}

/// Validates `*cfg` (`design = IMM_DESIGN_CYCLE`; the axis, drive limits, `ts`, sensors and
/// the fill's pressure limit `p_max`) and `*cycle_cfg`, designs the injection cycle on the
/// target (`CycleController20::new`: the filling tracker as the robust design of `imm_init`
/// with `reanchor_position = false`, the holding-pressure loop's DARE with the default
/// weights) and places it in `mem`. `bad_field`, the status and `mem` as for `imm_init`.
///
/// # Safety
/// As `imm_init`; `cycle_cfg` is null or points to one readable `ImmCycleConfig`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_init_cycle(
    mem: *mut c_void,
    len: usize,
    cfg: *const ImmConfig,
    cycle_cfg: *const ImmCycleConfig,
    bad_field: *mut i32,
) -> ImmStatus {
    // SAFETY: the caller's promise on `cycle_cfg`; every bit pattern is valid.
    let (status, field) = match unsafe { read_checked(cycle_cfg) } {
        Ok(c) => init(mem, len, cfg, |cf, at| build_cycle(cf, &c, at)),
        Err(b) => b,
    };
    report(bad_field, field);
    status
}

/// As [`imm_init_cycle`], from constants designed offline (`IMM_CYCLE_DESIGN` of `imm-sim
/// design MACHINE --emit c`): the filling tracker from `design->fill` (checked as by
/// `imm_init_robust_stored`) and the pressure loop from `design->hold_gain`
/// (`PressureLoop::with_gains`: the gain must make the loop's design model stable, else
/// `IMM_FIELD_CYCLE_HOLD_GAIN`). No Riccati equation is solved.
///
/// # Safety
/// As `imm_init_cycle`; `design` is null or points to one readable `ImmCycleDesign`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_init_cycle_stored(
    mem: *mut c_void,
    len: usize,
    cfg: *const ImmConfig,
    cycle_cfg: *const ImmCycleConfig,
    design: *const ImmCycleDesign,
    bad_field: *mut i32,
) -> ImmStatus {
    // SAFETY: the caller's promises on `cycle_cfg` and `design`; every bit pattern is valid.
    let read = unsafe { read_checked(cycle_cfg).and_then(|c| Ok((c, ref_checked(design)?))) };
    let (status, field) = match read {
        Ok((c, d)) => init(mem, len, cfg, |cf, at| build_cycle_stored(cf, &c, d, at)),
        Err(b) => b,
    };
    report(bad_field, field);
    status
}

/// The simulated injection plant of `cfg` (axis, limits unused) and `cycle_cfg` (melt model up
/// to `plant_y_max`), or the status and field.
#[cfg(feature = "cycle")]
fn injection_plant(cfg: &ImmConfig, c: &ImmCycleConfig) -> Result<InjectionPlant<imm_real>, Bad> {
    let axis = plant_of(cfg)?;
    if !(c.plant_y_max.is_finite()) {
        return Err(invalid(ImmField::IMM_FIELD_CYCLE_PLANT_Y_MAX));
    }
    let melt = MeltModel::new(process_of(c), c.plant_y_max).map_err(|e| {
        invalid(match e {
            ProcessError::Antechamber => ImmField::IMM_FIELD_CYCLE_PLANT_Y_MAX,
            e => process_field(e),
        })
    })?;
    Ok(InjectionPlant::new(axis, melt))
}

/// Reads both configurations.
///
/// # Safety
/// Each pointer is null or points to one readable struct of its type.
unsafe fn read_both(
    cfg: *const ImmConfig,
    c: *const ImmCycleConfig,
) -> Result<(ImmConfig, ImmCycleConfig), ImmStatus> {
    // SAFETY: the caller's promises; every bit pattern of either struct is valid.
    unsafe { read_checked(cfg).and_then(|a| Ok((a, read_checked(c)?))).map_err(|(s, _)| s) }
}

/// The number of states of the injection plant: `IMM_INJECTION_PLANT_STATES` (6).
#[unsafe(no_mangle)]
pub extern "C" fn imm_injection_plant_state_len() -> usize {
    IMM_INJECTION_PLANT_STATES as usize
}

/// The injection plant at rest at the screw position `y` \[m\] with an empty cavity and no
/// melt pressure (`InjectionPlant::rest_state`: x2 = FL/A1, the pump speed that replaces the
/// leakage): writes `state[0..6]`. `n_state` must be `imm_injection_plant_state_len()`.
///
/// # Errors
/// `IMM_INVALID_FIELD` for an invalid plant or process (the field is not reported),
/// `IMM_INVALID_ARGUMENT` for a non-finite `y` or a wrong `n_state`.
///
/// # Safety
/// `cfg`, `cycle_cfg` are null or point to one readable struct each; `state` is null or
/// points to `n_state` writable `imm_real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_injection_plant_rest_state(
    cfg: *const ImmConfig,
    cycle_cfg: *const ImmCycleConfig,
    y: imm_real,
    state: *mut imm_real,
    n_state: usize,
) -> ImmStatus {
    let state = state.cast::<[imm_real; 6]>();
    if let Err(s) = check_ptr(state) {
        return s;
    }
    // SAFETY: the caller's promises.
    let (cfg, c) = match unsafe { read_both(cfg, cycle_cfg) } {
        Ok(v) => v,
        Err(s) => return s,
    };
    let plant = match injection_plant(&cfg, &c) {
        Ok(p) => p,
        Err((s, _)) => return s,
    };
    if n_state != 6 || !y.is_finite() {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    let x = plant.rest_state(y);
    // SAFETY: non-null and aligned (checked), 6 writable values (the caller's promise,
    // n_state = 6 checked).
    unsafe { state.write(core::array::from_fn(|i| x[i])) };
    ImmStatus::IMM_OK
}

/// Advances the injection plant of `cfg` (axis, model eq. 7) and `cycle_cfg` (melt and
/// cavity, `imm_core::process::InjectionPlant`) from `state[0..6]` (x1..x4, p_m, v_f; updated
/// in place) by `substeps` classical RK4 steps of `h` \[s\] with the command `u` \[V\] held:
/// the library's own integrator (`imm_core::rk4_step`, 4th order). The Rust firmware's cycle
/// steps `rk4_substeps(plant, x, u, ts, 5)`, i.e. `h = ts / 5` computed in `imm_real`.
///
/// # Errors
/// As `imm_plant_step`; `IMM_INVALID_ARGUMENT` also for `n_state` other than 6. `state` is
/// unchanged on error.
///
/// # Safety
/// `cfg`, `cycle_cfg` are null or point to one readable struct each; `state` is null or
/// points to `n_state` readable and writable `imm_real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_injection_plant_step(
    cfg: *const ImmConfig,
    cycle_cfg: *const ImmCycleConfig,
    state: *mut imm_real,
    n_state: usize,
    u: imm_real,
    h: imm_real,
    substeps: u32,
) -> ImmStatus {
    let state = state.cast::<[imm_real; 6]>();
    if let Err(s) = check_ptr(state) {
        return s;
    }
    // SAFETY: the caller's promises.
    let (cfg, c) = match unsafe { read_both(cfg, cycle_cfg) } {
        Ok(v) => v,
        Err(s) => return s,
    };
    let plant = match injection_plant(&cfg, &c) {
        Ok(p) => p,
        Err((s, _)) => return s,
    };
    if n_state != 6 {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    // SAFETY: non-null and aligned (checked), 6 readable values (the caller's promise).
    let x0 = unsafe { state.read() };
    let finite_x = x0.iter().all(|v| v.is_finite());
    if !(h.is_finite() && h > 0.0 && substeps >= 1 && u.is_finite() && finite_x) {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    let mut xs = SVector::<imm_real, 6>::from(x0);
    let uv = Vector1::new(u);
    for _ in 0..substeps {
        xs = rk4_step(&plant, &xs, &uv, h);
    }
    // SAFETY: as the read above, writable (the caller's promise).
    unsafe { state.write(core::array::from_fn(|i| xs[i])) };
    ImmStatus::IMM_OK
}

/// The paper design `policy` (see [`imm_init`]): designed in a frame of its own, then placed.
#[cfg(feature = "paper")]
#[inline(never)]
fn build_paper(
    cfg: &ImmConfig,
    plant: ImmServo<imm_real>,
    profile: &VelocityProfile<imm_real>,
    policy: GainPolicy,
    place: Place,
) -> Result<(), Bad> {
    if cfg.sensor_mask != IMM_SENSOR_ALL {
        return Err(invalid(ImmField::IMM_FIELD_SENSOR_MASK));
    }
    let design = paper_design_of(cfg, policy)?;
    // matched by reference: the tracker is copied once, from the result into `place`
    match &RobustTracker::new(plant, design) {
        Ok(t) => {
            place.put_paper(t, profile);
            Ok(())
        }
        Err(e) => Err(paper_error(*e)),
    }
}

/// The robust design designed on the target (see [`imm_init`]; the stored constants:
/// [`imm_init_robust_stored`]).
#[cfg(feature = "robust-design")]
#[inline(never)]
fn build_robust(
    cfg: &ImmConfig,
    plant: ImmServo<imm_real>,
    profile: &VelocityProfile<imm_real>,
    place: Place,
) -> Result<(), Bad> {
    check_p_max(cfg)?;
    let m = cfg.sensor_mask;
    let sensors = [m & 1 != 0, m & 2 != 0, m & 4 != 0, m & 8 != 0];
    let mut d = ConstrainedDesign::<imm_real>::with_period(cfg.ts);
    d.estimating.estimator = KalmanDesign::for_sensors(sensors);
    d.estimating.base.u_min = cfg.u_min;
    d.estimating.base.u_max = cfg.u_max;
    d.p_max = cfg.p_max;
    // the equilibrium start needs the pressure sensor
    d.equilibrium_start = sensors[1];
    match &ConstrainedTracker20::new(plant, d) {
        Ok(t) => {
            place.put_robust(t, profile);
            Ok(())
        }
        Err(e) => Err(design_error(*e)),
    }
}

#[inline(never)]
fn build(cfg: &ImmConfig, place: Place) -> Result<(), Bad> {
    let (plant, profile) = common(cfg)?;
    match cfg.design {
        #[cfg(feature = "paper")]
        IMM_DESIGN_PAPER_EVERY_TICK => {
            build_paper(cfg, plant, &profile, GainPolicy::EveryTick, place)
        }
        #[cfg(feature = "paper")]
        IMM_DESIGN_PAPER_WARM => build_paper(cfg, plant, &profile, GainPolicy::Warm, place),
        #[cfg(feature = "paper")]
        IMM_DESIGN_PAPER_FROZEN => build_paper(cfg, plant, &profile, GainPolicy::Frozen, place),
        #[cfg(feature = "robust-design")]
        IMM_DESIGN_ROBUST => build_robust(cfg, plant, &profile, place),
        // the cycle has its own initialisers (it needs an ImmCycleConfig)
        IMM_DESIGN_CYCLE => Err(invalid(ImmField::IMM_FIELD_DESIGN)),
        IMM_DESIGN_GAIN => {
            if cfg.sensor_mask != IMM_SENSOR_ALL {
                return Err(invalid(ImmField::IMM_FIELD_SENSOR_MASK));
            }
            if !cfg.gain.iter().all(|g| g.is_finite()) {
                return Err(invalid(ImmField::IMM_FIELD_GAIN));
            }
            let g = &cfg.gain;
            let law = GainLaw {
                plant,
                k: SMatrix::<imm_real, 1, 4>::new(g[0], g[1], g[2], g[3]),
                u_min: cfg.u_min,
                u_max: cfg.u_max,
            };
            place.put_gain(&law, &profile);
            Ok(())
        }
        _ => Err(invalid(ImmField::IMM_FIELD_DESIGN)),
    }
}

/// Validates `*cfg`, designs the controller and places it in `mem` (`len` bytes, aligned to
/// `imm_controller_align()`). On `IMM_INVALID_FIELD` or `IMM_DESIGN_FAILED`, `*bad_field`
/// (if `bad_field` is not null) names the field (an `ImmField`); otherwise it is
/// `IMM_FIELD_NONE`. `mem` is not touched unless the result is `IMM_OK`.
///
/// Designs: `IMM_DESIGN_GAIN` always, the paper designs with the library's cargo feature
/// `paper`, `IMM_DESIGN_ROBUST` with `robust-design` (with `robust` alone the robust design is
/// loaded from constants by `imm_init_robust_stored` only); a design not compiled in, and
/// `IMM_DESIGN_CYCLE` (`imm_init_cycle`), is `IMM_INVALID_FIELD` with `IMM_FIELD_DESIGN`.
///
/// Cost: one Riccati solve at the design point (paper designs) or the DARE of the filter and
/// the gain (robust); the controller is built on the stack (one copy of the design's
/// controller, at most `imm_controller_size()` bytes, besides the design's own temporaries)
/// and then written into `mem`. Call it outside interrupt context.
///
/// # Safety
/// `mem` is null or points to `len` writable bytes; `cfg` is null or points to one readable
/// `ImmConfig`; `bad_field` is null or points to one writable, aligned `int32_t`. The
/// controller stays at this address: do not copy the buffer (a copy is rejected with
/// `IMM_NOT_INITIALIZED`).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_init(
    mem: *mut c_void,
    len: usize,
    cfg: *const ImmConfig,
    bad_field: *mut i32,
) -> ImmStatus {
    let (status, field) = init(mem, len, cfg, build);
    report(bad_field, field);
    status
}

/// Writes `field` to `*bad_field` if the pointer is usable.
fn report(bad_field: *mut i32, field: ImmField) {
    if check_ptr(bad_field).is_ok() {
        // SAFETY: non-null, aligned (checked), writable (the caller's promise).
        unsafe { bad_field.write(field as i32) };
    }
}

/// Reads `*p` after the pointer checks.
///
/// # Safety
/// `p` is null or points to one readable `T`, for which every bit pattern is valid.
unsafe fn read_checked<T>(p: *const T) -> Result<T, Bad> {
    check_ptr(p).map_err(|s| (s, ImmField::IMM_FIELD_NONE))?;
    // SAFETY: non-null and aligned (checked), readable (the caller's promise); every bit
    // pattern is a valid T (the caller's promise: the C structs hold floats and u32 only).
    Ok(unsafe { p.read() })
}

/// `*p` borrowed after the pointer checks (a large stored design is not copied to the stack).
///
/// # Safety
/// `p` is null or points to one readable, initialised `T`, for which every bit pattern is
/// valid, and which nothing writes while the returned reference lives (the call).
unsafe fn ref_checked<'a, T>(p: *const T) -> Result<&'a T, Bad> {
    check_ptr(p).map_err(|s| (s, ImmField::IMM_FIELD_NONE))?;
    // SAFETY: non-null and aligned (checked), readable and initialised, not written during
    // the call (the caller's promise); every bit pattern is a valid T (floats and u32 only).
    Ok(unsafe { &*p })
}

/// Validates `*cfg` and the stored robust design `*design` (see [`ImmRobustDesign`]) and
/// places the robust controller (`IMM_DESIGN_ROBUST`, `ConstrainedTracker20`) built from the
/// constants in `mem`: nothing is solved (no Riccati equation, no DARE), so this is the path for
/// firmware that ships a design exported by `imm-sim design MACHINE --emit c`
/// (`IMM_ROBUST_DESIGN`). `cfg->design` must be `IMM_DESIGN_ROBUST`. `bad_field`, the status
/// and `mem` as for `imm_init`; a bad constant is named by an `IMM_FIELD_ROBUST_*`.
///
/// # Safety
/// As `imm_init`; `design` is null or points to one readable `ImmRobustDesign`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_init_robust_stored(
    mem: *mut c_void,
    len: usize,
    cfg: *const ImmConfig,
    design: *const ImmRobustDesign,
    bad_field: *mut i32,
) -> ImmStatus {
    // SAFETY: the caller's promise on `design`; every bit pattern is a valid ImmRobustDesign.
    let (status, field) = match unsafe { ref_checked(design) } {
        Ok(d) => init(mem, len, cfg, |c, at| build_robust_stored(c, d, at)),
        Err(b) => b,
    };
    report(bad_field, field);
    status
}

fn init(
    mem: *mut c_void,
    len: usize,
    cfg: *const ImmConfig,
    build: impl FnOnce(&ImmConfig, Place) -> Result<(), Bad>,
) -> Bad {
    let none = ImmField::IMM_FIELD_NONE;
    if let Err(s) = check_ptr(cfg) {
        return (s, none);
    }
    let slot = mem.cast::<Slot>();
    if let Err(s) = check_ptr(slot) {
        return (s, none);
    }
    if len < size_of::<Slot>() {
        return (ImmStatus::IMM_TOO_SMALL, none);
    }
    // SAFETY: `cfg` is non-null and aligned (checked) and points to a readable ImmConfig
    // (the caller's promise); every bit pattern is a valid ImmConfig (integers and floats).
    let cfg = unsafe { cfg.read() };
    // `slot` is non-null, aligned for Slot (checked) and has at least size_of::<Slot>()
    // writable bytes (checked against `len`, the caller's promise): the invariant of Place.
    match build(&cfg, Place(slot)) {
        Ok(()) => (ImmStatus::IMM_OK, none),
        Err(b) => b,
    }
}

/// The initialised controller at `mem`, or why not.
///
/// # Safety
/// `mem` is null or points to at least `imm_controller_size()` bytes, which `imm_init` has
/// initialised if they carry the magic of this address.
unsafe fn slot_mut<'a>(mem: *mut c_void) -> Result<&'a mut Slot, ImmStatus> {
    let slot = mem.cast::<Slot>();
    check_ptr(slot)?;
    // SAFETY: non-null and aligned (checked); the caller promises the bytes are readable.
    // `magic` and `kind` are u32 (valid for any bit pattern).
    let (magic, kind) = unsafe { ((*slot).magic, (*slot).kind) };
    let known = kind == KIND_GAIN
        || (cfg!(feature = "paper") && kind == KIND_PAPER)
        || (cfg!(feature = "robust") && kind == KIND_ROBUST)
        || (cfg!(feature = "cycle") && kind == KIND_CYCLE);
    if magic != MAGIC ^ (slot as usize as u32) || !known {
        return Err(ImmStatus::IMM_NOT_INITIALIZED);
    }
    // SAFETY: the magic of this address and a valid kind mean `imm_init` wrote a Slot here
    // (the caller's promise that the bytes were not modified since).
    Ok(unsafe { &mut *slot })
}

fn status_bits_saturation(s: Saturation) -> u32 {
    match s {
        Saturation::None => 0,
        Saturation::Low => IMM_STATUS_SATURATED_LOW,
        Saturation::High => IMM_STATUS_SATURATED_HIGH,
    }
}

/// The pressure-limit and solver bits of a constrained tracker's status.
#[cfg(any(feature = "robust", feature = "cycle"))]
fn solver_bits(s: &ConstrainedStatus<imm_real>) -> u32 {
    let mut status = 0;
    if s.pressure_limited {
        status |= IMM_STATUS_PRESSURE_LIMITED;
    }
    match s.solve {
        Solve::IterationLimit => status |= IMM_STATUS_ITERATION_LIMIT,
        Solve::Fallback(Fallback::ClippedLqr | Fallback::HoldLast) => {
            status |= IMM_STATUS_SOLVER_FALLBACK
        }
        _ => {}
    }
    status
}

fn tick(slot: &mut Slot, y: &[imm_real; 4], t: imm_real) -> ImmOutput {
    let y = SVector::<imm_real, 4>::from(*y);
    let sample = slot.profile.sample(t);
    match slot.kind {
        #[cfg(feature = "paper")]
        KIND_PAPER => tick_paper(slot, &y, &sample),
        #[cfg(feature = "cycle")]
        KIND_CYCLE => tick_cycle(slot, &y, t),
        #[cfg(feature = "robust")]
        KIND_ROBUST => tick_robust(slot, &y, t),
        _ => tick_gain(slot, &y, &sample),
    }
}

#[cfg(feature = "paper")]
fn tick_paper(
    slot: &mut Slot,
    y: &SVector<imm_real, 4>,
    sample: &reference::FlatSample<imm_real>,
) -> ImmOutput {
    let y = *y;
    let sample = *sample;
    {
        // SAFETY: kind KIND_PAPER is only written with the `paper` field (`Place::put_paper`); the caller
        // dispatched on it.
        let c = unsafe { &mut slot.body.paper };
        let r = c.reference(&sample);
        let o = c.update(&y, &r);
        let mut status = status_bits_saturation(o.status.saturation);
        if !o.status.measurement_ok {
            status |= IMM_STATUS_MEASUREMENT_FAULT;
        }
        if matches!(o.status.gain, GainSource::Fallback(_)) {
            status |= IMM_STATUS_RICCATI_FALLBACK;
        }
        ImmOutput {
            u: o.u,
            u_ff: o.u_ff,
            u_unsat: o.u_unsat,
            x_ref: [r.x[0], r.x[1], r.x[2], r.x[3]],
            status,
            phase: IMM_PHASE_NONE,
        }
    }
}

fn tick_gain(
    slot: &mut Slot,
    y: &SVector<imm_real, 4>,
    sample: &reference::FlatSample<imm_real>,
) -> ImmOutput {
    let (y, sample) = (*y, *sample);
    {
        // SAFETY: the caller dispatched every other compiled kind; the remaining accepted
        // kind (`slot_mut`) is KIND_GAIN, only written with the `gain` field (`Place::put_gain`).
        let c = unsafe { &slot.body.gain };
        let o = c.update(&y, &sample);
        let x = o.x_ref;
        ImmOutput {
            u: o.u,
            u_ff: o.u_ff,
            u_unsat: o.u_unsat,
            x_ref: [x[0], x[1], x[2], x[3]],
            status: o.status,
            phase: IMM_PHASE_NONE,
        }
    }
}

#[cfg(feature = "cycle")]
fn tick_cycle(slot: &mut Slot, y: &SVector<imm_real, 4>, t: imm_real) -> ImmOutput {
    let y = *y;
    {
        // SAFETY: kind KIND_CYCLE is only written with the `cycle` field (`Place::put_cycle`); the
        // caller dispatched on it.
        let c = unsafe { &mut slot.body.cycle };
        let o = c.update(&y, t);
        let mut status = status_bits_saturation(o.saturation);
        if !o.measurement_ok {
            status |= IMM_STATUS_MEASUREMENT_FAULT;
        }
        if let Some(f) = &o.fill {
            status |= solver_bits(f);
        }
        let (phase, p_hold) = match o.phase {
            Phase::Fill => (IMM_PHASE_FILL, 0.0),
            Phase::Hold => (IMM_PHASE_HOLD, o.hold_reference),
            Phase::Done => (IMM_PHASE_DONE, o.hold_reference),
        };
        ImmOutput { u: o.u, u_ff: 0.0, u_unsat: o.u, x_ref: [0.0, p_hold, 0.0, 0.0], status, phase }
    }
}

#[cfg(feature = "robust")]
fn tick_robust(slot: &mut Slot, y: &SVector<imm_real, 4>, t: imm_real) -> ImmOutput {
    let y = *y;
    {
        // SAFETY: kind KIND_ROBUST is only written with the `robust` field (`Place::put_robust`); the
        // caller dispatched on it.
        let c = unsafe { &mut slot.body.robust };
        let o = c.update(&y, &slot.profile, t);
        let s = o.status;
        let mut status = status_bits_saturation(s.saturation);
        if !s.measurement_ok {
            status |= IMM_STATUS_MEASUREMENT_FAULT;
        }
        status |= solver_bits(&s);
        let x = o.reference.x;
        ImmOutput {
            u: o.u,
            u_ff: o.u_ff,
            u_unsat: o.u_lqr,
            x_ref: [x[0], x[1], x[2], x[3]],
            status,
            phase: IMM_PHASE_NONE,
        }
    }
}

/// One control tick at time `t` \[s\] (finite) with the measurement `y` (x1..x4: rad/s, Pa,
/// m, m/s; a non-finite entry is treated as missing): fills `*out`. `out` is written only
/// when the result is `IMM_OK`.
///
/// Interrupt context: no allocation, no lock, no system call, bounded time (one Riccati
/// solve or refinement for the paper designs, at most the design's ADMM iterations for the
/// robust one and the cycle's fill, one matrix-vector product for the gain law).
///
/// # Safety
/// `mem` was initialised by `imm_init`, `imm_init_robust_stored`, `imm_init_cycle` or
/// `imm_init_cycle_stored` at this address (or is null / any buffer of at least
/// `imm_controller_size()` readable bytes, which is rejected unless it carries the magic);
/// `y` is null or points to 4 readable `imm_real`; `out` is null or points to one writable
/// `ImmOutput`. The controller is not used by another call at the same time.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_tick(
    mem: *mut c_void,
    y: *const imm_real,
    t: imm_real,
    out: *mut ImmOutput,
) -> ImmStatus {
    let y = y.cast::<[imm_real; 4]>();
    if let Err(s) = check_ptr(y).and(check_ptr(out)) {
        return s;
    }
    // SAFETY: the caller's promise on `mem` (see the function's contract).
    let slot = match unsafe { slot_mut(mem) } {
        Ok(s) => s,
        Err(s) => return s,
    };
    if !t.is_finite() {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    // SAFETY: non-null and aligned (checked), 4 readable values (the caller's promise);
    // every bit pattern is a valid float.
    let yv = unsafe { y.read() };
    let o = tick(slot, &yv, t);
    // SAFETY: non-null and aligned (checked), writable (the caller's promise).
    unsafe { out.write(o) };
    ImmStatus::IMM_OK
}

/// Returns the controller to its state right after `imm_init` (gains of the design point,
/// estimator and warm starts cleared). Call it before a new cycle.
///
/// # Safety
/// As `mem` of `imm_tick`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_reset(mem: *mut c_void) -> ImmStatus {
    // SAFETY: the caller's promise on `mem`.
    let slot = match unsafe { slot_mut(mem) } {
        Ok(s) => s,
        Err(s) => return s,
    };
    match slot.kind {
        // SAFETY: kind KIND_PAPER is only written with the `paper` field.
        #[cfg(feature = "paper")]
        KIND_PAPER => unsafe { slot.body.paper.reset() },
        // SAFETY: kind KIND_CYCLE is only written with the `cycle` field.
        #[cfg(feature = "cycle")]
        KIND_CYCLE => unsafe { slot.body.cycle.reset() },
        // SAFETY: kind KIND_ROBUST is only written with the `robust` field.
        #[cfg(feature = "robust")]
        KIND_ROBUST => unsafe { slot.body.robust.reset() },
        // the gain law (the remaining accepted kind) has no state
        _ => {}
    }
    ImmStatus::IMM_OK
}

/// Reads a config and its plant, or why not.
///
/// # Safety
/// `cfg` is null or points to one readable `ImmConfig`.
unsafe fn read_cfg(cfg: *const ImmConfig) -> Result<ImmConfig, ImmStatus> {
    check_ptr(cfg)?;
    // SAFETY: non-null and aligned (checked), readable (the caller's promise); any bit
    // pattern is a valid ImmConfig.
    Ok(unsafe { cfg.read() })
}

/// Advances the plant of `*cfg` (model eq. 7, parameters `cfg->plant`, limits unused) from
/// the state `x` (rad/s, Pa, m, m/s, updated in place) by `substeps` classical RK4 steps of
/// `h` \[s\] with the command `u` \[V\] held: the library's own integrator
/// (`imm_core::rk4_step`, 4th order, local error O(h^5)), for simulation.
///
/// # Errors
/// `IMM_INVALID_FIELD` for an invalid plant (the field is not reported: use `imm_init`),
/// `IMM_INVALID_ARGUMENT` for a non-finite or non-positive `h`, `substeps = 0` or a
/// non-finite `u` or `x`. `x` is left unchanged on error.
///
/// # Safety
/// `cfg` is null or points to one readable `ImmConfig`; `x` is null or points to 4 readable
/// and writable `imm_real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_plant_step(
    cfg: *const ImmConfig,
    x: *mut imm_real,
    u: imm_real,
    h: imm_real,
    substeps: u32,
) -> ImmStatus {
    let x = x.cast::<[imm_real; 4]>();
    if let Err(s) = check_ptr(x) {
        return s;
    }
    // SAFETY: the caller's promise on `cfg`.
    let cfg = match unsafe { read_cfg(cfg) } {
        Ok(c) => c,
        Err(s) => return s,
    };
    let plant = match plant_of(&cfg) {
        Ok(p) => p,
        Err((s, _)) => return s,
    };
    // SAFETY: non-null and aligned (checked), 4 readable floats (the caller's promise).
    let x0 = unsafe { x.read() };
    let finite_x = x0.iter().all(|v| v.is_finite());
    if !(h.is_finite() && h > 0.0 && substeps >= 1 && u.is_finite() && finite_x) {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    let mut xs = SVector::<imm_real, 4>::from(x0);
    let uv = Vector1::new(u);
    for _ in 0..substeps {
        xs = rk4_step(&plant, &xs, &uv, h);
    }
    // SAFETY: as the read above, writable (the caller's promise).
    unsafe { x.write([xs[0], xs[1], xs[2], xs[3]]) };
    ImmStatus::IMM_OK
}

/// The flat reference state x_d (rad/s, Pa, m, m/s) of `*cfg`'s reference at time `t` \[s\]
/// (docs/model.md section 4, eqs. 11-14, the nominal plant): the state a simulation starts
/// from at `t = 0`. Writes `x_out[0..4]`.
///
/// # Safety
/// `cfg` is null or points to one readable `ImmConfig`; `x_out` is null or points to 4
/// writable `imm_real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_reference_state(
    cfg: *const ImmConfig,
    t: imm_real,
    x_out: *mut imm_real,
) -> ImmStatus {
    let x_out = x_out.cast::<[imm_real; 4]>();
    if let Err(s) = check_ptr(x_out) {
        return s;
    }
    // SAFETY: the caller's promise on `cfg`.
    let cfg = match unsafe { read_cfg(cfg) } {
        Ok(c) => c,
        Err(s) => return s,
    };
    let (plant, profile) = match plant_of(&cfg).and_then(|p| Ok((p, profile_of(&cfg)?))) {
        Ok(v) => v,
        Err((s, _)) => return s,
    };
    if !t.is_finite() {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    let x = plant.flat_reference(&profile.sample(t)).x;
    // SAFETY: non-null and aligned (checked), writable (the caller's promise).
    unsafe { x_out.write([x[0], x[1], x[2], x[3]]) };
    ImmStatus::IMM_OK
}

/// The duration \[s\] of `*cfg`'s reference profile, written to `*duration`.
///
/// # Safety
/// `cfg` is null or points to one readable `ImmConfig`; `duration` is null or points to one
/// writable `imm_real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_reference_duration(
    cfg: *const ImmConfig,
    duration: *mut imm_real,
) -> ImmStatus {
    if let Err(s) = check_ptr(duration) {
        return s;
    }
    // SAFETY: the caller's promise on `cfg`.
    let cfg = match unsafe { read_cfg(cfg) } {
        Ok(c) => c,
        Err(s) => return s,
    };
    match profile_of(&cfg) {
        Ok(p) => {
            // SAFETY: non-null and aligned (checked), writable (the caller's promise).
            unsafe { duration.write(p.duration()) };
            ImmStatus::IMM_OK
        }
        Err((s, _)) => s,
    }
}

/// The profile time \[s\] at which `*cfg`'s reference position reaches the stroke `y` \[m\],
/// written to `*t` (`imm_core::reference::VelocityProfile::time_at_stroke`, the inverse of the
/// position over time, which is non-decreasing): where the position rests at `y` over an
/// interval, the first instant; `y <= 0` gives 0; beyond the stroke a profile built with
/// `stop = 0` continues at its last velocity (`duration + (y - stroke) / v_last`), one at rest
/// gives its duration. The reference state there (`imm_reference_state` at `*t`) has
/// `x_d[3]`, the profile's velocity at that stroke: the velocity error over stroke of the
/// injection cycle (the Rust firmware's `profile.sample(profile.time_at_stroke(y)).y[1]`,
/// `examples/firmware/src/cycle.rs`), with the cycle's profile as `IMM_REFERENCE_STAGES`
/// (`ImmCycleConfig::stages`, `n_stages`, `blend`, `stop = 0`).
///
/// Algorithm (imm-core's): a linear scan for the segment, the exact `t0 + (y - y0) / v` on a
/// plateau, safeguarded Newton on the blend's position polynomial (at most 100 iterations;
/// on a 1 um grid of vd1 and vd2 at most 10 position evaluations in f32, 11 in f64).
/// Accuracy: the position at `*t` is within a few eps of `y` (imm-core's tests: <= 1e-12 m in
/// f64 on vd1, vd2 and a five-stage profile). The plant fields of `cfg` are not used.
///
/// # Errors
/// `IMM_INVALID_FIELD` for an invalid reference (the field is not reported: use `imm_init`),
/// `IMM_INVALID_ARGUMENT` for a non-finite `y`. `*t` is written only on `IMM_OK`.
///
/// # Safety
/// `cfg` is null or points to one readable `ImmConfig`; `t` is null or points to one writable
/// `imm_real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn imm_reference_time_at_stroke(
    cfg: *const ImmConfig,
    y: imm_real,
    t: *mut imm_real,
) -> ImmStatus {
    if let Err(s) = check_ptr(t) {
        return s;
    }
    // SAFETY: the caller's promise on `cfg`.
    let cfg = match unsafe { read_cfg(cfg) } {
        Ok(c) => c,
        Err(s) => return s,
    };
    let profile = match profile_of(&cfg) {
        Ok(p) => p,
        Err((s, _)) => return s,
    };
    if !y.is_finite() {
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    let time = profile.time_at_stroke(y);
    if !time.is_finite() {
        // beyond the stroke of a profile that keeps moving, an overflow of the division
        return ImmStatus::IMM_INVALID_ARGUMENT;
    }
    // SAFETY: non-null and aligned (checked), writable (the caller's promise).
    unsafe { t.write(time) };
    ImmStatus::IMM_OK
}

#[cfg(all(target_os = "none", feature = "panic-handler"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    // Unreachable on any input (see the crate documentation); park the core so that the
    // drive's watchdog resets it.
    loop {
        core::hint::spin_loop();
    }
}

/// The Rust firmware's frozen-gain law (`FrozenGain`), for the unit test of the gain law.
#[cfg(test)]
// The firmware crate lints its own file.
#[allow(clippy::all)]
#[path = "../../../examples/firmware/src/scenario.rs"]
mod firmware_scenario;

#[cfg(test)]
mod tests {
    use super::firmware_scenario::{FROZEN_GAIN_SI, FrozenGain, TickController};
    use super::*;

    /// vd1 ticks of the firmware's run (0 .. 1.82 s at 0.5 ms).
    const TICKS: u32 = 3640;

    /// The firmware's vd1 loop (flat start, a tick every 0.5 ms, 5 RK4 steps of 0.1 ms,
    /// `t = ts * k` with `k` converted through f32) driven by the firmware's `FrozenGain`, with
    /// [`GainLaw`] evaluated on the same states: the ticks whose command, feedforward or
    /// saturation differ in any bit, and the saturated ticks.
    fn side_by_side<T: Real>() -> (u32, u32) {
        let plant = ImmServo::new(ImmParams::<T>::default()).expect("default plant");
        let profile = reference::vd1::<T>();
        let k = SMatrix::<T, 1, 4>::from_fn(|_, j| T::of_f64(DEFAULT_GAIN[j]));
        let p = plant.params();
        let law = GainLaw { plant, k, u_min: p.u_min, u_max: p.u_max };
        let mut frozen = FrozenGain::baseline(&plant);
        let (ts, h) = (T::of_f64(5e-4), T::of_f64(1e-4));
        let mut x = plant.flat_reference(&profile.sample(T::zero())).x;
        let (mut differ, mut saturated) = (0, 0);
        for i in 0..TICKS {
            let t = ts * nalgebra::convert::<f32, T>(i as f32);
            let s = profile.sample(t);
            let r = plant.flat_reference(&s);
            let a = frozen.update(t, &x, &s, &r);
            let b = law.update(&x, &s);
            let same = a.u.as_f64().to_bits() == b.u.as_f64().to_bits()
                && a.saturated == (b.status & 3 != 0)
                && b.u_ff.as_f64().to_bits() == r.u.as_f64().to_bits();
            differ += u32::from(!same);
            saturated += u32::from(a.saturated);
            let u = Vector1::new(a.u);
            for _ in 0..5 {
                x = rk4_step(&plant, &x, &u, h);
            }
        }
        (differ, saturated)
    }

    #[test]
    fn gain_law_is_the_firmware_frozen_gain() {
        assert_eq!(DEFAULT_GAIN, FROZEN_GAIN_SI);
        for (differ, saturated) in [side_by_side::<f32>(), side_by_side::<f64>()] {
            assert_eq!(differ, 0);
            assert!(saturated > 0, "the saturation path is compared too");
        }
    }
}
