//! Monte Carlo sweeps over uniform parameter ranges, in parallel (rayon), reproducible.
//!
//! Sample `i` of a sweep (its global index) draws its parameters from its own random stream:
//! ChaCha8 keyed by `seed` ([`SeedableRng::seed_from_u64`]) on stream number `i`
//! ([`ChaCha8Rng::set_stream`]). Its values are therefore a function of `(seed, i)` alone, so
//! a sweep of `n` samples equals the concatenation of sweeps of consecutive chunks run with
//! [`SweepOptions::first_index`] set to each chunk's offset, whatever the chunking, the thread
//! count or the machine. A sample whose configuration the simulator rejects is recorded in
//! [`SweepSummary::failed`] and the sweep goes on.

use crate::closed_loop::{SimConfig, SimError, simulate};
use crate::metrics::{CycleMetrics, Metrics};
use crate::run::{Degradation, JSON_SCHEMA_VERSION, RunStatus, degradations};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use serde::ser::{SerializeMap, Serializer};
use std::num::NonZeroUsize;

/// One varied parameter: `name` (a plant parameter such as `mt`, or `model.mt` for the
/// controller's model; in a scenario with `[cycle]` also a process parameter such as
/// `process.beta_m` for the simulated melt and cavity, or `model_process.beta_m` for the
/// controller's process model) drawn uniformly from `[lo, hi]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    /// Parameter name.
    pub name: String,
    /// Lower bound (SI).
    pub lo: f64,
    /// Upper bound (SI).
    pub hi: f64,
}

/// Why a sweep could not run.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum SweepError {
    /// A `--vary` argument is not `name=lo:hi` with finite `lo <= hi`.
    BadRange(String),
    /// The parameter name is not a plant (or `model.`) parameter, nor a `process.` or
    /// `model_process.` one.
    UnknownParameter(String),
    /// A `process.` or `model_process.` parameter varied on a scenario without `[cycle]`.
    NotACycle(String),
    /// `samples` is 0.
    NoSamples,
    /// The last sample's index `first_index + samples - 1` exceeds `u64::MAX`.
    IndexOverflow {
        /// The requested first index.
        first_index: u64,
        /// The requested number of samples.
        samples: usize,
    },
    /// The sweep's rayon thread pool could not be built (rayon's message).
    ThreadPool(String),
}

impl std::fmt::Display for SweepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::BadRange(s) => {
                write!(f, "--vary {s:?}: expected name=lo:hi with finite lo <= hi")
            }
            Self::UnknownParameter(s) => write!(
                f,
                "--vary: unknown parameter `{s}` (plant: kv td beta_e vg a1 dp ct bp k mt fl u_min u_max flow_c flow_n; prefix model. for the controller's model, which has no flow_c, flow_n; with [cycle]: process.{} for the plant's melt and cavity, model_process.{} for the controller's process model)",
                PROCESS_NAMES.join("|"),
                PROCESS_NAMES.join("|")
            ),
            Self::NotACycle(s) => write!(
                f,
                "--vary: `{s}` is a process parameter, but the scenario has no [cycle] (no melt model)"
            ),
            Self::NoSamples => write!(f, "--samples must be >= 1"),
            Self::IndexOverflow { first_index, samples } => write!(
                f,
                "first index {first_index} with {samples} samples: the last sample index exceeds 2^64 - 1"
            ),
            Self::ThreadPool(m) => write!(f, "cannot start the sweep's thread pool: {m}"),
        }
    }
}
impl std::error::Error for SweepError {}

impl Vary {
    /// Parses `name=lo:hi`.
    ///
    /// # Errors
    /// [`SweepError::BadRange`] or [`SweepError::UnknownParameter`].
    pub fn parse(s: &str) -> Result<Self, SweepError> {
        let (name, range) = s.split_once('=').ok_or_else(|| SweepError::BadRange(s.into()))?;
        let (lo, hi) = range.split_once(':').ok_or_else(|| SweepError::BadRange(s.into()))?;
        let lo: f64 = lo.trim().parse().map_err(|_| SweepError::BadRange(s.into()))?;
        let hi: f64 = hi.trim().parse().map_err(|_| SweepError::BadRange(s.into()))?;
        Self::new(name.trim(), lo, hi).map_err(|e| match e {
            SweepError::BadRange(_) => SweepError::BadRange(s.into()),
            other => other,
        })
    }

    /// The range `[lo, hi]` of parameter `name`, checked as [`Vary::parse`] checks it.
    ///
    /// # Errors
    /// [`SweepError::BadRange`] (not finite `lo <= hi`; it carries `name`) or
    /// [`SweepError::UnknownParameter`].
    pub fn new(name: &str, lo: f64, hi: f64) -> Result<Self, SweepError> {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(SweepError::BadRange(name.into()));
        }
        let v = Vary { name: name.to_string(), lo, hi };
        if v.process_field().is_some() {
            return Ok(v);
        }
        let mut probe = SimConfig::nominal("probe", imm_core::reference::vd1());
        if !v.apply(&mut probe, lo) {
            return Err(SweepError::UnknownParameter(v.name));
        }
        Ok(v)
    }

    /// For a `process.NAME` or `model_process.NAME` parameter: whether it is the controller's
    /// model (`model_process.`) and the field; `None` for any other name.
    fn process_field(&self) -> Option<(bool, &'static str)> {
        let (model, field) = if let Some(f) = self.name.strip_prefix("model_process.") {
            (true, f)
        } else {
            (false, self.name.strip_prefix("process.")?)
        };
        PROCESS_NAMES.iter().find(|n| **n == field).map(|n| (model, *n))
    }

    /// Sets the parameter in `cfg`; `false` if the name is unknown. `flow_c` and `flow_n`
    /// (`plant.` optional) are the plant's flow resistance; the model has none.
    pub fn apply(&self, cfg: &mut SimConfig, value: f64) -> bool {
        if let Some((model, field)) = self.process_field() {
            let Some(c) = cfg.cycle.as_mut() else { return false };
            let p = if model { &mut c.model_process } else { &mut c.process };
            let slot = match field {
                "a_s" => &mut p.a_s,
                "v_s0" => &mut p.v_s0,
                "beta_m" => &mut p.beta_m,
                "v_c" => &mut p.v_c,
                "r0" => &mut p.r0,
                "r1" => &mut p.r1,
                _ => &mut p.knee,
            };
            *slot = value;
            return true;
        }
        match self.name.strip_prefix("plant.").unwrap_or(&self.name) {
            "flow_c" => {
                cfg.flow.c = value;
                return true;
            }
            "flow_n" => {
                cfg.flow.n = value;
                return true;
            }
            _ => {}
        }
        let (target, name) = match self.name.strip_prefix("model.") {
            Some(n) => (&mut cfg.model, n),
            None => (&mut cfg.plant, self.name.strip_prefix("plant.").unwrap_or(&self.name)),
        };
        let slot = match name {
            "kv" => &mut target.kv,
            "td" => &mut target.td,
            "beta_e" => &mut target.beta_e,
            "vg" => &mut target.vg,
            "a1" => &mut target.a1,
            "dp" => &mut target.dp,
            "ct" => &mut target.ct,
            "bp" => &mut target.bp,
            "k" => &mut target.k,
            "mt" => &mut target.mt,
            "fl" => &mut target.fl,
            "u_min" => &mut target.u_min,
            "u_max" => &mut target.u_max,
            _ => return false,
        };
        *slot = value;
        true
    }
}

/// The process parameters a sweep can vary (`process.` for the simulated plant,
/// `model_process.` for the controller's model; [`imm_core::process::ProcessParams`]).
/// Varying `process.NAME` changes the plant only: the controller's model keeps the
/// scenario's `[model_process]` (which defaults to the scenario's `[process]`).
pub const PROCESS_NAMES: [&str; 7] = ["a_s", "v_s0", "beta_m", "v_c", "r0", "r1", "knee"];

/// Mean, 95th percentile and worst value of one metric over the samples that ran.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stat {
    /// Mean (NaN, written `null`, if a value is NaN or no sample ran).
    pub mean: f64,
    /// 95th percentile (nearest rank: the `ceil(0.95 n)`-th smallest of `n` values).
    pub p95: f64,
    /// Largest value (NaN sorts above every number).
    pub worst: f64,
}

fn stat(mut v: Vec<f64>) -> Stat {
    if v.is_empty() {
        return Stat { mean: f64::NAN, p95: f64::NAN, worst: f64::NAN };
    }
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1;
    Stat { mean, p95: v[rank], worst: v[n - 1] }
}

/// The drawn values of one sample, serialised as `{name: value}` in `--vary` order.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamValues(pub Vec<(String, f64)>);

impl Serialize for ParamValues {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

fn display<S: Serializer>(e: &SimError, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(e)
}

/// A sample whose configuration the simulator rejected.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailedSample {
    /// Global sample index.
    pub index: u64,
    /// Its drawn parameter values.
    pub params: ParamValues,
    /// Why it was rejected (written as its message).
    #[serde(serialize_with = "display")]
    pub error: SimError,
}

/// A sample that ran but is degraded (see [`crate::run`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DegradedSample {
    /// Global sample index.
    pub index: u64,
    /// Its drawn parameter values.
    pub params: ParamValues,
    /// Why it is degraded.
    pub degradations: Vec<Degradation>,
}

/// Summary of a sweep (the `imm-sim sweep --json` document): statistics of every metric over
/// the samples that ran (per state where the metric has four), every sample's values and
/// metrics, and the samples that failed or are degraded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepSummary {
    /// [`JSON_SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `Ok`: every sample ran clean; `Degraded`: a sample failed or is degraded; `Failed`: no
    /// sample ran.
    pub status: RunStatus,
    /// The varied parameters' names, in `--vary` order (the columns of `values`).
    pub names: Vec<String>,
    /// Their lower bounds (SI).
    pub lo: Vec<f64>,
    /// Their upper bounds (SI).
    pub hi: Vec<f64>,
    /// Number of samples of this sweep.
    pub samples: usize,
    /// Global index of its first sample (row `j` of `values` is sample `first_index + j`).
    pub first_index: u64,
    /// Seed of the sampler.
    pub seed: u64,
    /// Number of samples that ran (`samples - failed.len()`).
    pub completed: usize,
    /// RMSE per state.
    pub rmse: [Stat; 4],
    /// Max |e| per state.
    pub max_abs_error: [Stat; 4],
    /// IAE per state.
    pub iae: [Stat; 4],
    /// Control energy \[V^2 s\].
    pub control_energy: Stat,
    /// Time in saturation \[s\].
    pub saturated_time: Stat,
    /// Riccati failures per run.
    pub riccati_failures: Stat,
    /// The drawn parameter values, per sample, in `--vary` order.
    pub values: Vec<Vec<f64>>,
    /// The metrics of every sample, in sample order (`None`, written `null`, for a failed one).
    pub runs: Vec<Option<Metrics>>,
    /// The samples whose configuration was rejected, in sample order.
    pub failed: Vec<FailedSample>,
    /// The samples that ran degraded, in sample order.
    pub degraded: Vec<DegradedSample>,
    /// With `[cycle]`: statistics of the cycle metrics over the samples that ran (absent
    /// from the JSON otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cycle: Option<CycleStats>,
    /// With `[cycle]`: the cycle metrics of every sample, in sample order (`None`, written
    /// `null`, for a failed one; absent from the JSON without `[cycle]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cycle_runs: Option<Vec<Option<CycleMetrics>>>,
}

/// Statistics of the cycle metrics (docs/cli.md, "Cycle metrics") over a sweep's samples
/// that ran. A metric that is NaN on a sample (no hold tick, no switchover) makes its mean
/// NaN and sorts above every number ([`Stat`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CycleStats {
    /// Samples that switched over.
    pub switched_over: usize,
    /// `fill_velocity_rmse` \[m/s\].
    pub fill_velocity_rmse: Stat,
    /// `pressure_limited_ticks`.
    pub pressure_limited_ticks: Stat,
    /// `switchover_position` \[m\].
    pub switchover_position: Stat,
    /// `switchover_pressure` \[Pa\].
    pub switchover_pressure: Stat,
    /// `peak_pressure` \[Pa\].
    pub peak_pressure: Stat,
    /// `peak_fill_pressure` \[Pa\].
    pub peak_fill_pressure: Stat,
    /// `hold_pressure_rmse` \[Pa\].
    pub hold_pressure_rmse: Stat,
    /// `hold_pressure_overshoot` \[-\].
    pub hold_pressure_overshoot: Stat,
    /// `hold_pressure_overshoot_settled` \[-\].
    pub hold_pressure_overshoot_settled: Stat,
}

impl CycleStats {
    fn of(ran: &[&CycleMetrics]) -> Self {
        let per = |f: &dyn Fn(&CycleMetrics) -> f64| stat(ran.iter().map(|m| f(m)).collect());
        Self {
            switched_over: ran.iter().filter(|m| m.switchover_mode.is_some()).count(),
            fill_velocity_rmse: per(&|m| m.fill_velocity_rmse),
            pressure_limited_ticks: per(&|m| m.pressure_limited_ticks as f64),
            switchover_position: per(&|m| m.switchover_position),
            switchover_pressure: per(&|m| m.switchover_pressure),
            peak_pressure: per(&|m| m.peak_pressure),
            peak_fill_pressure: per(&|m| m.peak_fill_pressure),
            hold_pressure_rmse: per(&|m| m.hold_pressure_rmse),
            hold_pressure_overshoot: per(&|m| m.hold_pressure_overshoot),
            hold_pressure_overshoot_settled: per(&|m| m.hold_pressure_overshoot_settled),
        }
    }
}

/// How to run a sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SweepOptions {
    /// Number of samples (>= 1).
    pub samples: usize,
    /// Seed of the sampler.
    pub seed: u64,
    /// Global index of the first sample: the sweep runs samples `first_index ..
    /// first_index + samples`. Chunks of one sweep use the same seed and consecutive offsets.
    pub first_index: u64,
    /// Size of the sweep's own rayon pool (`None`: rayon's default, `RAYON_NUM_THREADS` or
    /// the number of logical cores). The global pool is not used.
    pub threads: Option<NonZeroUsize>,
}

impl SweepOptions {
    /// `samples` samples from index 0, with `seed`, on a pool of rayon's default size.
    pub fn new(samples: usize, seed: u64) -> Self {
        Self { samples, seed, first_index: 0, threads: None }
    }
}

/// The parameter values of sample `index` of a sweep seeded with `seed`: one uniform draw in
/// `[lo, hi]` per parameter, in `vary` order, from ChaCha8 keyed by `seed` on stream `index`
/// (a parameter with `lo == hi` takes `lo` without a draw).
pub fn sample_values(vary: &[Vary], seed: u64, index: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    vary.iter().map(|v| if v.hi > v.lo { rng.random_range(v.lo..=v.hi) } else { v.lo }).collect()
}

fn params(vary: &[Vary], vals: &[f64]) -> ParamValues {
    ParamValues(vary.iter().zip(vals).map(|(v, &x)| (v.name.clone(), x)).collect())
}

/// Runs samples `opts.first_index .. opts.first_index + opts.samples` (values from
/// [`sample_values`]) in parallel on a rayon pool of `opts.threads` threads. A sample whose
/// configuration is rejected is recorded in [`SweepSummary::failed`]; the others run.
/// `progress` is called once per finished sample (from worker threads).
///
/// # Errors
/// [`SweepError::NoSamples`], [`SweepError::IndexOverflow`], [`SweepError::NotACycle`] (a
/// process parameter on a scenario without `[cycle]`), or [`SweepError::ThreadPool`] if the
/// pool cannot be built.
pub fn sweep(
    base: &SimConfig,
    vary: &[Vary],
    opts: &SweepOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<SweepSummary, SweepError> {
    let samples = opts.samples;
    if samples == 0 {
        return Err(SweepError::NoSamples);
    }
    if base.cycle.is_none()
        && let Some(v) = vary.iter().find(|v| v.process_field().is_some())
    {
        return Err(SweepError::NotACycle(v.name.clone()));
    }
    let overflow = SweepError::IndexOverflow { first_index: opts.first_index, samples };
    let last = u64::try_from(samples - 1).map_err(|_| overflow.clone())?;
    opts.first_index.checked_add(last).ok_or(overflow)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.map_or(0, NonZeroUsize::get))
        .thread_name(|i| format!("imm-sim-sweep-{i}"))
        .build()
        .map_err(|e| SweepError::ThreadPool(e.to_string()))?;
    let values: Vec<Vec<f64>> =
        (0..samples as u64).map(|j| sample_values(vary, opts.seed, opts.first_index + j)).collect();
    type Outcome = (Result<(Metrics, Option<CycleMetrics>), SimError>, Vec<Degradation>);
    let results: Vec<Outcome> = pool.install(|| {
        values
            .par_iter()
            .map(|vals| {
                let mut cfg = base.clone();
                for (v, &x) in vary.iter().zip(vals) {
                    v.apply(&mut cfg, x);
                }
                let r = simulate(cfg.clone()).map(|r| (r.metrics, r.cycle));
                let d = r.as_ref().map(|(m, _)| degradations(m, &cfg)).unwrap_or_default();
                progress();
                (r, d)
            })
            .collect()
    });
    let mut runs = Vec::with_capacity(samples);
    let mut cycle_runs = Vec::with_capacity(samples);
    let mut failed = Vec::new();
    let mut degraded = Vec::new();
    for (j, ((r, d), vals)) in results.into_iter().zip(&values).enumerate() {
        let index = opts.first_index + j as u64;
        match r {
            Ok((m, c)) => {
                cycle_runs.push(c);
                if !d.is_empty() {
                    degraded.push(DegradedSample {
                        index,
                        params: params(vary, vals),
                        degradations: d,
                    });
                }
                runs.push(Some(m));
            }
            Err(error) => {
                failed.push(FailedSample { index, params: params(vary, vals), error });
                runs.push(None);
                cycle_runs.push(None);
            }
        }
    }
    let ran: Vec<&Metrics> = runs.iter().flatten().collect();
    let per = |f: &dyn Fn(&Metrics) -> f64| stat(ran.iter().map(|m| f(m)).collect());
    let per4 = |f: &dyn Fn(&Metrics) -> [f64; 4]| {
        [0, 1, 2, 3].map(|i| stat(ran.iter().map(|m| f(m)[i]).collect()))
    };
    let status = if ran.is_empty() {
        RunStatus::Failed
    } else {
        RunStatus::from_degraded(!failed.is_empty() || !degraded.is_empty())
    };
    Ok(SweepSummary {
        schema_version: JSON_SCHEMA_VERSION,
        status,
        names: vary.iter().map(|v| v.name.clone()).collect(),
        lo: vary.iter().map(|v| v.lo).collect(),
        hi: vary.iter().map(|v| v.hi).collect(),
        samples,
        first_index: opts.first_index,
        seed: opts.seed,
        completed: ran.len(),
        rmse: per4(&|m| m.rmse),
        max_abs_error: per4(&|m| m.max_abs_error),
        iae: per4(&|m| m.iae),
        control_energy: per(&|m| m.control_energy),
        saturated_time: per(&|m| m.saturated_time),
        riccati_failures: per(&|m| m.riccati_failures as f64),
        values,
        runs,
        failed,
        degraded,
        cycle: base.cycle.as_ref().map(|_| {
            let ran: Vec<&CycleMetrics> = cycle_runs.iter().flatten().collect();
            CycleStats::of(&ran)
        }),
        cycle_runs: base.cycle.as_ref().map(|_| cycle_runs),
    })
}
