//! Machine files and exported designs (`imm-sim design MACHINE --emit c|rust|json`).
//!
//! A machine file is a TOML file with a scenario's `[plant]`, `[controller]` and
//! `[estimator]` tables (the fields and defaults of [`crate::scenario`]) and the control period
//! `[timing] ts` \[s\] (default 0.5 ms); a reference, load steps, noise, `[model]` or an
//! injection cycle are rejected (a machine is not a run), and so are the fields no exported
//! design uses: `[estimator]` unless `controller.design = "robust"`, and the simulated plant's
//! flow resistance `plant.flow_c`, `plant.flow_n`. `machines/default.toml` is the
//! shipped default machine.
//!
//! [`design`] validates the machine with the scenario checks (an error names the field, as a
//! scenario error does) and designs, in f64 on the host:
//! - always the paper's design ([`RobustTracker`], eq. 25 at the design point, docs/model.md
//!   section 5) on the machine's plant with the `[controller]` weights (its `r` defaults to the
//!   paper's 0.1, the robust design's fields are not used);
//! - with `controller.design = "robust"` also the constrained tracker
//!   ([`ConstrainedTracker20`]): its LQR gain, its ADMM cache ([`ConstrainedCache`]), the
//!   Kalman gain of its load observer and the transition of its mass estimate.
//!
//! The margins of both are those of [`zoh_margins`] at `ts`: the spectral radius of
//! `Phi - Gamma K` of the scaled ZOH model linearised at the design point (docs/model.md
//! section 6) and the range of gain factors that keeps it stable.
//!
//! [`emit`] writes the constants as a C header (`static const float` arrays and `#define`s),
//! a Rust module (`pub const`, f64) or a JSON object (f64, shortest round-trip form: the values
//! are the design's to the last bit). The header comment names the machine file and an FNV-1a
//! 64-bit hash of its bytes; there is no timestamp, so the output is reproducible.

use crate::scenario::{ControllerFile, DesignName, EstimatorFile, ParamsFile, ScenarioError};
use crate::scenario::{ReferenceFile, ScenarioFile, TimingFile};
use crate::{SimConfig, Timing};
use imm_core::Real;
use imm_core::control::{
    ConstrainedCache, ConstrainedDesign, ConstrainedTracker20, DEFAULT_HOLD_Q, DEFAULT_HOLD_R,
    DEFAULT_LAMBDA_OVER_RHO_P, DEFAULT_RHO_P_OVER_Q4TS, DEFAULT_RHO_U_OVER_R, Design, Engagement,
    PressureLoop, RobustTracker,
};
use imm_core::sampled::zoh_margins;
use imm_core::{ImmParams, ImmServo};

macro_rules! plant_export {
    ($($f:ident),*) => {
        /// The plant parameters the designs were made for (the fields of [`ImmParams`], SI units).
        #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
        #[allow(missing_docs)]
        pub struct PlantExport { $(pub $f: f64,)* }
        impl From<&ImmParams<f64>> for PlantExport {
            fn from(p: &ImmParams<f64>) -> Self { Self { $($f: p.$f,)* } }
        }
    };
}
plant_export!(kv, td, beta_e, vg, a1, dp, ct, bp, k, mt, fl, u_min, u_max, y_min, y_max);
use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Horizon of the constrained tracker ([`ConstrainedTracker20`]) \[ticks\].
pub const HORIZON: usize = 20;

/// The raw machine file: every field optional, unknown fields rejected.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MachineFile {
    /// Name of the machine (default: the file stem).
    pub name: Option<String>,
    /// Free text.
    pub description: Option<String>,
    /// The axis (scenario `[plant]`).
    #[serde(default)]
    pub plant: ParamsFile,
    /// The controller design (scenario `[controller]`).
    #[serde(default)]
    pub controller: ControllerFile,
    /// The Kalman filter of the robust design (scenario `[estimator]`).
    pub estimator: Option<EstimatorFile>,
    /// The control period.
    #[serde(default)]
    pub timing: MachineTiming,
}

/// `[timing]` of a machine file: the control period only.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MachineTiming {
    /// Control period \[s\] (default 5e-4).
    pub ts: Option<f64>,
}

/// A validated machine: its configurations for both designs and where it came from.
#[derive(Clone, Debug)]
pub struct Machine {
    /// Name (the file's `name` or its stem).
    pub name: String,
    /// Where it came from (the path, or the origin given to [`parse`]).
    pub origin: String,
    /// FNV-1a 64-bit hash of the file's bytes.
    pub hash: u64,
    /// The paper design's configuration.
    pub paper: SimConfig,
    /// The robust design's configuration (`controller.design = "robust"`).
    pub robust: Option<SimConfig>,
}

/// FNV-1a, 64 bit (offset basis 0xcbf29ce484222325, prime 0x100000001b3): identifies the
/// machine file's contents in the output (not a cryptographic hash).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Reads and validates a machine file.
///
/// # Errors
/// [`ScenarioError`] naming the file and the field.
pub fn load(path: &Path) -> Result<Machine, ScenarioError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ScenarioError::Io { path: path.display().to_string(), source })?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    parse(&text, &path.display().to_string(), &stem)
}

/// Parses and validates machine text; `origin` names it in errors and in the output,
/// `default_name` is used when the file has no `name`.
///
/// # Errors
/// [`ScenarioError`] naming the field: unknown fields and tables (`reference`, `timing.h`,
/// ...) as parse errors, invalid values as [`ScenarioError::Invalid`] with the scenario's
/// field names; `controller.design = "robust_lqr"` is not exported (invalid
/// `controller.design`); `[estimator]` without `controller.design = "robust"` (invalid
/// `estimator`) and `plant.flow_c` / `plant.flow_n` (no design uses them) are rejected.
pub fn parse(text: &str, origin: &str, default_name: &str) -> Result<Machine, ScenarioError> {
    let file: MachineFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
        path: origin.to_string(),
        message: e.to_string().trim_end().to_string(),
    })?;
    let invalid = |(field, message): (String, String)| ScenarioError::Invalid {
        path: origin.to_string(),
        field,
        message,
    };
    if file.controller.design == Some(DesignName::RobustLqr) {
        return Err(invalid((
            "controller.design".into(),
            "a machine exports the paper design and the robust (constrained) design; \
             \"robust_lqr\" is not exported"
                .into(),
        )));
    }
    if file.estimator.is_some() && file.controller.design != Some(DesignName::Robust) {
        return Err(invalid((
            "estimator".into(),
            "only used by controller.design = \"robust\" (the paper design measures every \
             state)"
                .into(),
        )));
    }
    for (field, v) in [("plant.flow_c", file.plant.flow_c), ("plant.flow_n", file.plant.flow_n)] {
        if v.is_some() {
            return Err(invalid((
                field.into(),
                "a machine's designs have no flow-resistance term (it belongs to a simulated \
                 plant: set it in a scenario)"
                    .into(),
            )));
        }
    }
    let name = file.name.clone().unwrap_or_else(|| default_name.to_string());
    // A placeholder reference, only for the scenario checks: no exported constant depends on it.
    let reference =
        ReferenceFile { setpoint: Some(0.01), duration: Some(0.1), ..Default::default() };
    let timing = TimingFile { ts: file.timing.ts, h: None, t_end: None };
    let scenario = ScenarioFile {
        name: Some(name.clone()),
        plant: file.plant.clone(),
        controller: file.controller.clone(),
        estimator: file.estimator.clone(),
        reference: reference.clone(),
        timing: timing.clone(),
        ..Default::default()
    };
    let robust = match file.controller.design {
        Some(DesignName::Robust) => {
            Some(crate::scenario::build(&scenario, &name).map_err(invalid)?)
        }
        _ => None,
    };
    // The paper design on the same machine: the robust design's own fields dropped.
    let controller = ControllerFile {
        design: None,
        sampling: None,
        p_max: None,
        admm_iterations: None,
        engagement: None,
        ..file.controller.clone()
    };
    let paper_file = ScenarioFile { controller, estimator: None, ..scenario };
    let paper = crate::scenario::build(&paper_file, &name).map_err(invalid)?;
    Ok(Machine { name, origin: origin.to_string(), hash: fnv1a64(text.as_bytes()), paper, robust })
}

/// ZOH margins of a design (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Margins {
    /// Spectral radius of `Phi - Gamma K` at `ts` (< 1: stable).
    pub spectral_radius: f64,
    /// Smallest stable gain factor (<= 1).
    pub gain_low: f64,
    /// Largest stable gain factor (>= 1, capped at `imm_core::sampled::GAIN_SEARCH_MAX`).
    pub gain_high: f64,
}

/// The paper design's constants.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperExport {
    /// Design-point gain K of eq. (25) \[V/(rad/s), V/Pa, V/m, V/(m/s)\].
    pub gain: [f64; 4],
    /// Diagonal of the state weight Qs (scaled units).
    pub q: [f64; 4],
    /// Input weight r of eq. (25).
    pub r: f64,
    /// Diagonal of the disturbance input matrix N (scaled units).
    pub n: [f64; 4],
    /// `u = sat(u_d - K E)` (`true`) or the paper's pure `u = sat(-K E)`.
    pub feedforward: bool,
    /// Newton-Kleinman refinement steps of each Riccati solve.
    pub refinement_steps: u8,
    /// State scaling T (rad/s, Pa, m, m/s per scaled unit).
    pub scale: [f64; 4],
    /// Drive limits \[V\].
    pub u_min: f64,
    /// Drive limits \[V\].
    pub u_max: f64,
    /// Robustness level rho of eq. (25) \[-\].
    pub rho: f64,
    /// Design-point velocity \[m/s\].
    pub design_velocity: f64,
    /// Design-point position \[m\].
    pub design_position: f64,
    /// ZOH margins at `ts` (`None`: the closed loop is unstable at `ts`).
    pub margins: Option<Margins>,
}

/// The robust (constrained) design's constants.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustExport {
    /// The LQR gain \[V/(rad/s), V/Pa, V/m, V/(m/s)\].
    pub gain: [f64; 4],
    /// State scaling T (rad/s, Pa, m, m/s per scaled unit).
    pub scale: [f64; 4],
    /// Drive limits \[V\].
    pub u_min: f64,
    /// Drive limits \[V\].
    pub u_max: f64,
    /// Pressure limit \[Pa\] (`None`: no limit).
    pub p_max: Option<f64>,
    /// Horizon of the plan \[ticks\].
    pub horizon: usize,
    /// ADMM penalty on the input bound.
    pub rho_u: f64,
    /// ADMM penalty on the pressure bound.
    pub rho_p: f64,
    /// ADMM step.
    pub lambda: f64,
    /// ADMM iterations per tick.
    pub max_iterations: u32,
    /// ZOH transition of the scaled model, row-major.
    pub phi: [[f64; 4]; 4],
    /// ZOH input matrix of the scaled model \[scaled units per V\].
    pub gamma: [f64; 4],
    /// Stationary LQR gain \[V per scaled unit\].
    pub k_inf: [f64; 4],
    /// ADMM gains `K_j`, `j = 0..N-1` \[V per scaled unit\].
    pub k: Vec<[f64; 4]>,
    /// `1 / Quu_j`, `j = 0..N-1`.
    pub inv_quu: Vec<f64>,
    /// Kalman gain of the load observer, row-major 5 x 4 (rows x1..x4, load; columns the
    /// sensors).
    pub kalman: [[f64; 4]; 5],
    /// Transition of the mass estimate, row-major 5 x 5 (`None`: no mass estimate).
    pub transition: Option<[[f64; 5]; 5]>,
    /// ZOH margins of `k_inf` at `ts` (`None`: unstable at `ts`).
    pub margins: Option<Margins>,
    /// The settings the target needs besides the matrices (the fields of the C API's
    /// `ImmRobustDesign`).
    pub settings: RobustSettings,
}

/// The constrained design's settings a target needs to run the stored constants
/// (`ImmRobustDesign` of the C API, `bindings/c`): the solver's, the filter's and the mass
/// estimate's, as `ConstrainedDesign` holds them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustSettings {
    /// Sensors of the Kalman gain (bit i: state x(i+1) measured).
    pub sensor_mask: u32,
    /// `u = sat(u_d - K e)` (`true`) or the pure `u = sat(-K e)`.
    pub feedforward: bool,
    /// The input weight r of the design (the penalties are derived from it).
    pub r: f64,
    /// The velocity weight q4 (scaled units; `rho_p` is derived from it).
    pub q4: f64,
    /// ADMM primal tolerance.
    pub eps_primal: f64,
    /// ADMM dual tolerance.
    pub eps_dual: f64,
    /// 0: the plan is solved when the LQR move would be clipped, 1: whenever predicted.
    pub engagement: u32,
    /// The load estimate starts from the static force balance.
    pub equilibrium_start: bool,
    /// Bandwidth of the load estimate's reference filter \[rad/s\].
    pub load_bandwidth: f64,
    /// Sensor noise std (rad/s, Pa, m, m/s).
    pub meas_std: [f64; 4],
    /// Process noise intensity on dx1..dx4 (per sqrt(s)).
    pub process_std: [f64; 4],
    /// Load random-walk intensity \[N/sqrt(s)\].
    pub load_rate_std: f64,
    /// Scale of the load state \[N\].
    pub load_scale: f64,
    /// The mass estimate: prior std \[kg\], rate std \[kg/sqrt(s)\], min and max ratio
    /// (`None`: the model's mass).
    pub mass: Option<[f64; 4]>,
}

/// The solver penalties `[rho_u, rho_p, lambda]` of a constrained design from its weights,
/// as `ConstrainedDesign::with_period` and [`crate::closed_loop`] compute them (`R = r ts /
/// 2`, `rho_u = 10 R`, `rho_p = 1000 q4 ts`, `lambda = rho_p`), in `T` and in the same order
/// of operations: in f32 these are the values a target that designs in f32 computes, to the
/// last bit (the Rust firmware's `ConstrainedDesign::<f32>::with_period`), which the f64
/// values rounded to f32 are not (0.5 ms is not exact in binary).
pub fn penalties<T: Real>(r: T, q4: T, ts: T) -> [T; 3] {
    let rr = r * T::of_f64(0.5) * ts;
    let rho_p = T::of_f64(DEFAULT_RHO_P_OVER_Q4TS) * q4 * ts;
    [T::of_f64(DEFAULT_RHO_U_OVER_R) * rr, rho_p, T::of_f64(DEFAULT_LAMBDA_OVER_RHO_P) * rho_p]
}

/// Everything [`emit`] writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DesignExport {
    /// Machine name.
    pub machine: String,
    /// The machine file.
    pub source: String,
    /// FNV-1a 64-bit hash of the machine file, 16 hex digits.
    pub source_fnv1a64: String,
    /// Control period \[s\].
    pub ts: f64,
    /// The plant parameters the designs were made for (SI units, `ImmParams`).
    pub plant: PlantExport,
    /// The paper design.
    pub paper: PaperExport,
    /// The robust design (`controller.design = "robust"`).
    pub robust: Option<RobustExport>,
    /// The injection cycle's constants (with the robust design).
    pub cycle: Option<CycleExport>,
}

/// The injection cycle's constants (`CycleController::from_parts`; the C API's
/// `ImmCycleDesign`), as the Rust firmware's build.rs designs them: the filling tracker is the
/// machine's robust design on its axis with `FL = 0` (in a cycle the melt is the load), the
/// holding-pressure loop `PressureLoop::new` on that axis with the default hold weights
/// (`DEFAULT_HOLD_Q`, `DEFAULT_HOLD_R`) at `ts`, within the drive limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleExport {
    /// The filling tracker (the axis with `FL = 0`).
    pub fill: RobustExport,
    /// The pressure loop's gain \[V/(rad/s), V/Pa, V/(Pa s)\].
    pub hold_gain: [f64; 3],
    /// Spectral radius of the pressure loop's closed design model at `ts` (< 1).
    pub hold_spectral_radius: f64,
}

/// Why a design could not be made or written.
#[derive(Debug)]
#[non_exhaustive]
pub enum ExportError {
    /// The design was refused (its message names the field).
    Design(crate::SimError),
    /// The configuration has no constrained design (`controller.design` is not `"robust"`).
    NotConstrained,
    /// A constant is not finite (cannot be written as a literal).
    NotFinite {
        /// The constant, e.g. `robust.k[3]`.
        name: String,
    },
    /// The design's solver penalties are not those of [`penalties`] (the f32 values a target
    /// would compute cannot be derived).
    Penalties,
}

impl std::fmt::Display for ExportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Design(e) => write!(f, "design refused: {e}"),
            Self::NotConstrained => write!(f, "controller.design is not \"robust\""),
            Self::NotFinite { name } => write!(f, "constant `{name}` is not finite"),
            Self::Penalties => write!(f, "the solver penalties are not the default formula's"),
        }
    }
}

impl std::error::Error for ExportError {}

fn row<const N: usize>(m: &SMatrix<f64, 1, N>) -> [f64; N] {
    core::array::from_fn(|j| m[j])
}

/// The ZOH margins of the physical gain `k_phys` (or the scaled `ks`) at the design point.
fn margins(
    model: &ImmServo<f64>,
    design: &Design<f64>,
    ks: &SMatrix<f64, 1, 4>,
    ts: f64,
) -> Option<Margins> {
    let (a, b) = crate::robustness::scaled_linearization(model, design)?;
    zoh_margins(&a, &b, ks, ts).map(|m| Margins {
        spectral_radius: m.spectral_radius,
        gain_low: m.gain_low,
        gain_high: m.gain_high,
    })
}

/// Designs both controllers of `m` (see the module doc).
///
/// # Errors
/// [`ExportError::Design`] if a design is refused.
pub fn design(m: &Machine) -> Result<DesignExport, ExportError> {
    let cfg = &m.paper;
    let ts = cfg.timing.ts;
    let model =
        ImmServo::new(cfg.model).map_err(|e| ExportError::Design(crate::SimError::Model(e)))?;
    let d = cfg.design;
    let t = RobustTracker::new(model, d)
        .map_err(|e| ExportError::Design(crate::SimError::Design(e)))?;
    let kp = *t.design_gain();
    let ks = SMatrix::<f64, 1, 4>::from_fn(|_, j| kp[j] * d.scale[j]);
    let paper = PaperExport {
        gain: row(&kp),
        q: d.q.into(),
        r: d.r,
        n: d.n.into(),
        feedforward: d.feedforward,
        refinement_steps: d.riccati.max_refinement_steps,
        scale: d.scale.into(),
        u_min: d.u_min,
        u_max: d.u_max,
        rho: d.rho,
        design_velocity: d.design_velocity,
        design_position: d.design_position,
        margins: margins(&model, &d, &ks, ts),
    };
    let robust = match &m.robust {
        None => None,
        Some(rc) => Some(robust_export(rc)?),
    };
    let cycle = match &m.robust {
        None => None,
        Some(rc) => Some(cycle_export(rc)?),
    };
    Ok(DesignExport {
        machine: m.name.clone(),
        source: m.origin.clone(),
        source_fnv1a64: format!("{:016x}", m.hash),
        ts,
        plant: PlantExport::from(&cfg.plant),
        paper,
        robust,
        cycle,
    })
}

/// The cycle's constants of a robust configuration (see [`CycleExport`]).
fn cycle_export(cfg: &SimConfig) -> Result<CycleExport, ExportError> {
    let mut c0 = cfg.clone();
    c0.model.fl = 0.0;
    c0.plant.fl = 0.0;
    let fill_tracker = constrained_tracker(&c0)?;
    let fill = constrained_export(&fill_tracker, &c0)?;
    let axis = *fill_tracker.model();
    let d = c0.design;
    let hold =
        PressureLoop::new(axis, DEFAULT_HOLD_Q, DEFAULT_HOLD_R, c0.timing.ts, d.u_min, d.u_max)
            .map_err(|e| {
                ExportError::Design(crate::SimError::Design(
                    imm_core::control::DesignError::Sampled(e),
                ))
            })?;
    Ok(CycleExport { fill, hold_gain: hold.gain(), hold_spectral_radius: hold.spectral_radius() })
}

/// The constrained tracker of a robust configuration, as [`crate::ClosedLoop`] builds it.
///
/// # Errors
/// [`ExportError::Design`] if the design is refused.
pub fn constrained_tracker(cfg: &SimConfig) -> Result<ConstrainedTracker20<f64>, ExportError> {
    let de = |e| ExportError::Design(crate::SimError::Design(e));
    let model =
        ImmServo::new(cfg.model).map_err(|e| ExportError::Design(crate::SimError::Model(e)))?;
    let Timing { ts, .. } = cfg.timing;
    let Some((rc, cc)) = cfg.robust.and_then(|rc| rc.constrained.map(|cc| (rc, cc))) else {
        return Err(ExportError::NotConstrained);
    };
    let ed = imm_core::control::EstimatingDesign {
        base: cfg.design,
        sampling: rc.sampling,
        ts,
        estimator: rc.estimator,
        load_bandwidth: rc.load_bandwidth,
    };
    ConstrainedTracker20::new(model, cc.design(ed)).map_err(de)
}

fn settings(cd: &ConstrainedDesign<f64>) -> Result<RobustSettings, ExportError> {
    let e = &cd.estimating;
    let (r, q4) = (e.base.r, e.base.q[3]);
    if penalties(r, q4, e.ts) != [cd.rho_u, cd.rho_p, cd.lambda] {
        return Err(ExportError::Penalties);
    }
    let k = &e.estimator;
    let sensor_mask = (0..4).filter(|&i| k.sensors[i]).map(|i| 1u32 << i).sum();
    Ok(RobustSettings {
        sensor_mask,
        feedforward: e.base.feedforward,
        r,
        q4,
        eps_primal: cd.eps_primal,
        eps_dual: cd.eps_dual,
        engagement: u32::from(cd.engagement == Engagement::WhenPredicted),
        equilibrium_start: cd.equilibrium_start,
        load_bandwidth: e.load_bandwidth,
        meas_std: k.meas_std.into(),
        process_std: k.process_std.into(),
        load_rate_std: k.load_rate_std,
        load_scale: k.load_scale,
        mass: cd.mass.map(|m| [m.prior_std, m.rate_std, m.min_ratio, m.max_ratio]),
    })
}

fn robust_export(cfg: &SimConfig) -> Result<RobustExport, ExportError> {
    let c = constrained_tracker(cfg)?;
    constrained_export(&c, cfg)
}

fn constrained_export(
    c: &ConstrainedTracker20<f64>,
    cfg: &SimConfig,
) -> Result<RobustExport, ExportError> {
    let k: &ConstrainedCache<f64, HORIZON> = c.cache();
    let cd = c.design();
    let d = cfg.design;
    let l = c.observer().load_observer().gain();
    let model = *c.model();
    Ok(RobustExport {
        gain: row(c.gain()),
        scale: d.scale.into(),
        u_min: d.u_min,
        u_max: d.u_max,
        p_max: cd.p_max.is_finite().then_some(cd.p_max),
        horizon: HORIZON,
        rho_u: cd.rho_u,
        rho_p: cd.rho_p,
        lambda: cd.lambda,
        max_iterations: cd.max_iterations,
        phi: core::array::from_fn(|i| core::array::from_fn(|j| k.phi[(i, j)])),
        gamma: core::array::from_fn(|i| k.gamma[i]),
        k_inf: row(&k.k_inf),
        k: k.k.iter().map(row).collect(),
        inv_quu: k.inv_quu.to_vec(),
        kalman: core::array::from_fn(|i| core::array::from_fn(|j| l[(i, j)])),
        transition: c
            .observer()
            .transition()
            .map(|p| core::array::from_fn(|i| core::array::from_fn(|j| p[(i, j)]))),
        margins: margins(&model, &d, &k.k_inf, cfg.timing.ts),
        settings: settings(cd)?,
    })
}

/// Output format of [`emit`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Emit {
    /// C99 header: `#define`s and `static const float` arrays.
    C,
    /// Rust module: `pub const` f64 items.
    Rust,
    /// JSON object ([`DesignExport`]).
    Json,
}

/// Every named constant of `e` (name, values), for the C and Rust writers.
fn constants(
    e: &DesignExport,
    settings: &mut Vec<(String, Vec<f64>, Vec<usize>)>,
) -> Vec<(String, Vec<f64>, Vec<usize>)> {
    let mut v: Vec<(String, Vec<f64>, Vec<usize>)> = Vec::new();
    let mut scalar = |n: &str, x: f64| v.push((n.to_string(), vec![x], vec![]));
    scalar("TS", e.ts);
    let p = &e.paper;
    scalar("PAPER_U_MIN", p.u_min);
    scalar("PAPER_U_MAX", p.u_max);
    scalar("PAPER_RHO", p.rho);
    scalar("PAPER_DESIGN_VELOCITY", p.design_velocity);
    scalar("PAPER_DESIGN_POSITION", p.design_position);
    if let Some(m) = &p.margins {
        scalar("PAPER_SPECTRAL_RADIUS", m.spectral_radius);
        scalar("PAPER_GAIN_LOW", m.gain_low);
        scalar("PAPER_GAIN_HIGH", m.gain_high);
    }
    if let Some(r) = &e.robust {
        scalar("ROBUST_U_MIN", r.u_min);
        scalar("ROBUST_U_MAX", r.u_max);
        if let Some(pm) = r.p_max {
            scalar("ROBUST_P_MAX", pm);
        }
        scalar("ROBUST_RHO_U", r.rho_u);
        scalar("ROBUST_RHO_P", r.rho_p);
        scalar("ROBUST_LAMBDA", r.lambda);
        if let Some(m) = &r.margins {
            scalar("ROBUST_SPECTRAL_RADIUS", m.spectral_radius);
            scalar("ROBUST_GAIN_LOW", m.gain_low);
            scalar("ROBUST_GAIN_HIGH", m.gain_high);
        }
    }
    let mut arr = |n: &str, x: Vec<f64>, dims: Vec<usize>| v.push((n.to_string(), x, dims));
    arr("PAPER_GAIN", p.gain.to_vec(), vec![4]);
    arr("PAPER_SCALE", p.scale.to_vec(), vec![4]);
    if let Some(r) = &e.robust {
        arr("ROBUST_GAIN", r.gain.to_vec(), vec![4]);
        arr("ROBUST_SCALE", r.scale.to_vec(), vec![4]);
        arr("ROBUST_PHI", r.phi.concat(), vec![4, 4]);
        arr("ROBUST_GAMMA", r.gamma.to_vec(), vec![4]);
        arr("ROBUST_K_INF", r.k_inf.to_vec(), vec![4]);
        arr("ROBUST_K", r.k.concat(), vec![r.k.len(), 4]);
        arr("ROBUST_INV_QUU", r.inv_quu.clone(), vec![r.inv_quu.len()]);
        arr("ROBUST_KALMAN", r.kalman.concat(), vec![5, 4]);
        if let Some(t) = &r.transition {
            arr("ROBUST_TRANSITION", t.concat(), vec![5, 5]);
        }
    }
    if let Some(c) = &e.cycle {
        let f = &c.fill;
        arr("CYCLE_HOLD_GAIN", c.hold_gain.to_vec(), vec![3]);
        arr("CYCLE_FILL_GAIN", f.gain.to_vec(), vec![4]);
        arr("CYCLE_FILL_PHI", f.phi.concat(), vec![4, 4]);
        arr("CYCLE_FILL_GAMMA", f.gamma.to_vec(), vec![4]);
        arr("CYCLE_FILL_K_INF", f.k_inf.to_vec(), vec![4]);
        arr("CYCLE_FILL_K", f.k.concat(), vec![f.k.len(), 4]);
        arr("CYCLE_FILL_INV_QUU", f.inv_quu.clone(), vec![f.inv_quu.len()]);
        arr("CYCLE_FILL_KALMAN", f.kalman.concat(), vec![5, 4]);
        if let Some(t) = &f.transition {
            arr("CYCLE_FILL_TRANSITION", t.concat(), vec![5, 5]);
        }
    }
    // the settings the structs carry (not written as constants of their own)
    for (pre, r) in
        [("ROBUST", e.robust.as_ref()), ("CYCLE_FILL", e.cycle.as_ref().map(|c| &c.fill))]
    {
        if let Some(r) = r {
            let st = &r.settings;
            let mut x = vec![st.r, st.q4, st.eps_primal, st.eps_dual, st.load_bandwidth];
            x.extend(st.meas_std.iter().chain(&st.process_std).chain(st.mass.iter().flatten()));
            x.extend([st.load_rate_std, st.load_scale]);
            settings.push((format!("{pre}_SETTINGS"), x, vec![]));
        }
    }
    v
}

fn check_finite(c: &[(String, Vec<f64>, Vec<usize>)]) -> Result<(), ExportError> {
    for (n, x, _) in c {
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(ExportError::NotFinite { name: format!("{n}[{i}]") });
        }
    }
    Ok(())
}

/// Nested initialiser `{...}` / `[...]` of `x` with dimensions `dims`.
fn nested(
    x: &[f64],
    dims: &[usize],
    open: char,
    close: char,
    lit: &dyn Fn(f64) -> String,
) -> String {
    match dims {
        [] | [_] => {
            let items: Vec<String> = x.iter().map(|&v| lit(v)).collect();
            format!("{open}{}{close}", items.join(", "))
        }
        [n, rest @ ..] => {
            let stride = x.len() / n;
            let rows: Vec<String> =
                x.chunks(stride).map(|c| nested(c, rest, open, close, lit)).collect();
            format!("{open}{}{close}", rows.join(", "))
        }
    }
}

/// Writes `e` in format `fmt` (see the module doc).
///
/// # Errors
/// [`ExportError::NotFinite`] if a constant is not finite (C and Rust have no literal for it).
pub fn emit(e: &DesignExport, fmt: Emit) -> Result<String, ExportError> {
    let mut settings = Vec::new();
    let consts = constants(e, &mut settings);
    check_finite(&consts)?;
    check_finite(&settings)?;
    let mut s = String::new();
    let header = [
        format!("Design constants of machine `{}`, exported by `imm-sim design`.", e.machine),
        format!("Machine file: {} (FNV-1a 64: {}).", e.source, e.source_fnv1a64),
        "Units: SI (s, V, Pa, m, m/s, rad/s); gains in V per physical unit (GAIN) or per scaled"
            .to_string(),
        "unit (K_INF, K; scaled state = state / SCALE); matrices row-major.".to_string(),
    ];
    match fmt {
        Emit::Json => {
            // serde_json writes f64 in shortest round-trip form
            return serde_json::to_string_pretty(e)
                .map(|mut t| {
                    t.push('\n');
                    t
                })
                .map_err(|_| ExportError::NotFinite { name: "json".into() });
        }
        Emit::C => {
            for h in &header {
                writeln!(s, "/* {} */", h.replace("*/", "* /")).unwrap();
            }
            writeln!(s, "#ifndef IMM_DESIGN_H\n#define IMM_DESIGN_H\n").unwrap();
            writeln!(s, "#define IMM_HAS_ROBUST {}", u8::from(e.robust.is_some())).unwrap();
            writeln!(s, "#define IMM_HAS_CYCLE {}", u8::from(e.cycle.is_some())).unwrap();
            if let Some(r) = &e.robust {
                writeln!(s, "#define IMM_ROBUST_HORIZON {}", r.horizon).unwrap();
                writeln!(s, "#define IMM_ROBUST_MAX_ITERATIONS {}u", r.max_iterations).unwrap();
                writeln!(s, "#define IMM_ROBUST_HAS_P_MAX {}", u8::from(r.p_max.is_some()))
                    .unwrap();
                writeln!(
                    s,
                    "#define IMM_ROBUST_HAS_TRANSITION {}",
                    u8::from(r.transition.is_some())
                )
                .unwrap();
            }
            let lit = |v: f64| format!("{:?}f", v as f32);
            for (n, x, dims) in &consts {
                if dims.is_empty() {
                    writeln!(s, "#define IMM_{n} ({})", lit(x[0])).unwrap();
                } else {
                    let d: String = dims.iter().map(|d| format!("[{d}]")).collect();
                    let init = nested(x, dims, '{', '}', &lit);
                    writeln!(s, "static const float IMM_{n}{d} = {init};").unwrap();
                }
            }
            if let Some(r) = &e.robust {
                s += &c_structs(e.ts, r, e.cycle.as_ref());
            }
            s += &c_plant(e);
            writeln!(s, "\n#endif /* IMM_DESIGN_H */").unwrap();
        }
        Emit::Rust => {
            for h in &header {
                writeln!(s, "// {h}").unwrap();
            }
            writeln!(s, "/// `true`: the robust design's constants are present.").unwrap();
            writeln!(s, "pub const HAS_ROBUST: bool = {};", e.robust.is_some()).unwrap();
            writeln!(s, "/// `true`: the injection cycle's constants are present.").unwrap();
            writeln!(s, "pub const HAS_CYCLE: bool = {};", e.cycle.is_some()).unwrap();
            if let Some(r) = &e.robust {
                writeln!(s, "pub const ROBUST_HORIZON: usize = {};", r.horizon).unwrap();
                writeln!(s, "pub const ROBUST_MAX_ITERATIONS: u32 = {};", r.max_iterations)
                    .unwrap();
                writeln!(s, "pub const ROBUST_HAS_P_MAX: bool = {};", r.p_max.is_some()).unwrap();
                writeln!(s, "pub const ROBUST_HAS_TRANSITION: bool = {};", r.transition.is_some())
                    .unwrap();
            }
            let lit = |v: f64| format!("{v:?}");
            for (n, x, dims) in &consts {
                if dims.is_empty() {
                    writeln!(s, "pub const {n}: f64 = {};", lit(x[0])).unwrap();
                } else {
                    let ty =
                        dims.iter().rev().fold("f64".to_string(), |t, d| format!("[{t}; {d}]"));
                    let init = nested(x, dims, '[', ']', &lit);
                    writeln!(s, "pub const {n}: {ty} = {init};").unwrap();
                }
            }
        }
    }
    Ok(s)
}

/// `static const ImmPlant IMM_PLANT` and `static const imm_real IMM_PLANT_U_MIN`,
/// `IMM_PLANT_U_MAX`, `IMM_PLANT_TS`: the machine's axis, drive limits \[V\] and control period
/// \[s\] for the C API's `ImmConfig` (`plant`, `u_min`, `u_max`, `ts`), for code that includes
/// `imm_control.h` first (guarded by `IMM_CONTROL_H`); the f32 values under `IMM_TARGET_NONE`
/// (each rounded from f64 as `T::of_f64` does), the f64 values otherwise. Also, unguarded,
/// `#define IMM_TS_F64`, the period as a double literal (for tick counts computed at compile
/// time as the Rust firmware computes them in f64). Under the same guards `static const
/// ImmPaperDesign IMM_PAPER_DESIGN`: the paper design's `[controller]` settings for
/// `ImmConfig::paper` (q, r, rho, n, scale, design velocity, feedforward, refinement steps;
/// the f32 values rounded from f64 as the Rust firmware's `T::of_f64`).
fn c_plant(e: &DesignExport) -> String {
    let p = &e.plant;
    let mut s = String::new();
    writeln!(
        s,
        "\n/* The machine's axis, drive limits [V], control period [s] and paper design: ImmConfig's plant,"
    )
    .unwrap();
    writeln!(
        s,
        " * u_min, u_max, ts, paper (bindings/c, imm_control.h); IMM_TS_F64 the period in double, for"
    )
    .unwrap();
    writeln!(s, " * compile-time tick counts. */").unwrap();
    writeln!(s, "#define IMM_TS_F64 ({:?})", e.ts).unwrap();
    writeln!(s, "#ifdef IMM_CONTROL_H").unwrap();
    for target in [true, false] {
        writeln!(s, "{}", if target { "#ifdef IMM_TARGET_NONE" } else { "#else" }).unwrap();
        let lit = |v: f64| if target { format!("{:?}f", v as f32) } else { format!("{v:?}") };
        let fields = [
            ("kv", p.kv),
            ("td", p.td),
            ("beta_e", p.beta_e),
            ("vg", p.vg),
            ("a1", p.a1),
            ("dp", p.dp),
            ("ct", p.ct),
            ("bp", p.bp),
            ("k", p.k),
            ("mt", p.mt),
            ("fl", p.fl),
            ("y_min", p.y_min),
            ("y_max", p.y_max),
        ];
        let body: Vec<String> =
            fields.iter().map(|(n, v)| format!("    .{n} = {}", lit(*v))).collect();
        writeln!(s, "static const ImmPlant IMM_PLANT = {{\n{}\n}};", body.join(",\n")).unwrap();
        for (n, v) in [("U_MIN", p.u_min), ("U_MAX", p.u_max), ("TS", e.ts)] {
            writeln!(s, "static const imm_real IMM_PLANT_{n} = {};", lit(v)).unwrap();
        }
        let d = &e.paper;
        let arr = |v: &[f64; 4]| {
            let x: Vec<String> = v.iter().map(|&x| lit(x)).collect();
            format!("{{{}}}", x.join(", "))
        };
        let paper = [
            format!("    .q = {}", arr(&d.q)),
            format!("    .r = {}", lit(d.r)),
            format!("    .rho = {}", lit(d.rho)),
            format!("    .n = {}", arr(&d.n)),
            format!("    .scale = {}", arr(&d.scale)),
            format!("    .design_velocity = {}", lit(d.design_velocity)),
            format!("    .feedforward = {}u", u8::from(d.feedforward)),
            format!("    .refinement_steps = {}u", d.refinement_steps),
        ];
        writeln!(
            s,
            "static const ImmPaperDesign IMM_PAPER_DESIGN = {{\n{}\n}};",
            paper.join(",\n")
        )
        .unwrap();
    }
    writeln!(s, "#endif /* IMM_TARGET_NONE */").unwrap();
    writeln!(s, "#endif /* IMM_CONTROL_H */").unwrap();
    s
}

/// The designated initialiser of the C API's `ImmRobustDesign` (bindings/c) for `r` at `ts`:
/// with `target` the values an f32 target uses (every constant rounded to f32 from the f64
/// design, as `ConstrainedCache::convert` and `T::of_f64` do; the penalties computed in f32 by
/// [`penalties`]), else the f64 design.
fn robust_initializer(ts: f64, r: &RobustExport, target: bool, indent: &str) -> String {
    let lit = |v: f64| if target { format!("{:?}f", v as f32) } else { format!("{v:?}") };
    let arr = |x: &[f64], dims: &[usize]| nested(x, dims, '{', '}', &lit);
    let st = &r.settings;
    let [rho_u, rho_p, lambda] = if target {
        penalties(st.r as f32, st.q4 as f32, ts as f32).map(f64::from)
    } else {
        [r.rho_u, r.rho_p, r.lambda]
    };
    let mass = st.mass.unwrap_or([0.0; 4]);
    let transition = r.transition.map(|t| t.concat()).unwrap_or_else(|| vec![0.0; 25]);
    let fields: Vec<(&str, String)> = vec![
        ("ts", lit(ts)),
        ("sensor_mask", format!("{}u", st.sensor_mask)),
        ("has_p_max", format!("{}u", u8::from(r.p_max.is_some()))),
        ("feedforward", format!("{}u", u8::from(st.feedforward))),
        ("scale", arr(&r.scale, &[4])),
        ("rho_u", lit(rho_u)),
        ("rho_p", lit(rho_p)),
        ("lambda", lit(lambda)),
        ("max_iterations", format!("{}u", r.max_iterations)),
        ("eps_primal", lit(st.eps_primal)),
        ("eps_dual", lit(st.eps_dual)),
        ("engagement", format!("{}u", st.engagement)),
        ("equilibrium_start", format!("{}u", u8::from(st.equilibrium_start))),
        ("load_bandwidth", lit(st.load_bandwidth)),
        ("meas_std", arr(&st.meas_std, &[4])),
        ("process_std", arr(&st.process_std, &[4])),
        ("load_rate_std", lit(st.load_rate_std)),
        ("load_scale", lit(st.load_scale)),
        ("has_mass", format!("{}u", u8::from(st.mass.is_some()))),
        ("mass_prior_std", lit(mass[0])),
        ("mass_rate_std", lit(mass[1])),
        ("mass_min_ratio", lit(mass[2])),
        ("mass_max_ratio", lit(mass[3])),
        ("phi", arr(&r.phi.concat(), &[4, 4])),
        ("gamma", arr(&r.gamma, &[4])),
        ("k_inf", arr(&r.k_inf, &[4])),
        ("k", arr(&r.k.concat(), &[r.k.len(), 4])),
        ("inv_quu", arr(&r.inv_quu, &[r.inv_quu.len()])),
        ("kalman", arr(&r.kalman.concat(), &[5, 4])),
        ("transition", arr(&transition, &[5, 5])),
    ];
    let body: Vec<String> = fields.iter().map(|(n, v)| format!("{indent}    .{n} = {v}")).collect();
    format!("{{\n{}\n{indent}}}", body.join(",\n"))
}

/// `static const ImmRobustDesign IMM_ROBUST_DESIGN` and (with `cycle`) `static const
/// ImmCycleDesign IMM_CYCLE_DESIGN`, for code that includes the C API's header
/// `imm_control.h` first (guarded by its include guard `IMM_CONTROL_H`): the f32 values under
/// `IMM_TARGET_NONE`, the f64 design otherwise (see [`robust_initializer`]).
fn c_structs(ts: f64, r: &RobustExport, cycle: Option<&CycleExport>) -> String {
    let mut s = String::new();
    writeln!(s, "\n/* The stored designs for imm_init_robust_stored and imm_init_cycle_stored")
        .unwrap();
    writeln!(s, " * (bindings/c, imm_control.h). */").unwrap();
    writeln!(s, "#ifdef IMM_CONTROL_H").unwrap();
    for target in [true, false] {
        writeln!(s, "{}", if target { "#ifdef IMM_TARGET_NONE" } else { "#else" }).unwrap();
        let t = robust_initializer(ts, r, target, "");
        writeln!(s, "static const ImmRobustDesign IMM_ROBUST_DESIGN = {t};").unwrap();
        if let Some(c) = cycle {
            let lit = |v: f64| if target { format!("{:?}f", v as f32) } else { format!("{v:?}") };
            let fill = robust_initializer(ts, &c.fill, target, "    ");
            let g = nested(&c.hold_gain, &[3], '{', '}', &lit);
            writeln!(
                s,
                "static const ImmCycleDesign IMM_CYCLE_DESIGN = {{\n    .fill = {fill},\n    \
                 .hold_gain = {g}\n}};"
            )
            .unwrap();
        }
    }
    writeln!(s, "#endif /* IMM_TARGET_NONE */").unwrap();
    writeln!(s, "#endif /* IMM_CONTROL_H */").unwrap();
    s
}
