//! Monte Carlo sweeps over uniform parameter ranges, in parallel (rayon), reproducible.

use crate::closed_loop::{SimConfig, SimError, simulate};
use crate::metrics::Metrics;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// One varied parameter: `name` (a plant parameter such as `mt`, or `model.mt` for the
/// controller's model) drawn uniformly from `[lo, hi]`.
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
    /// The parameter name is not a plant (or `model.`) parameter.
    UnknownParameter(String),
    /// `samples` is 0.
    NoSamples,
    /// A sample's configuration was rejected (sample index and error).
    Sample(usize, SimError),
}

impl std::fmt::Display for SweepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::BadRange(s) => {
                write!(f, "--vary {s:?}: expected name=lo:hi with finite lo <= hi")
            }
            Self::UnknownParameter(s) => write!(
                f,
                "--vary: unknown parameter `{s}` (plant: kv td beta_e vg a1 dp ct bp k mt fl u_min u_max; prefix model. for the controller's model)"
            ),
            Self::NoSamples => write!(f, "--samples must be >= 1"),
            Self::Sample(i, e) => write!(f, "sample {i}: {e}"),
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
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(SweepError::BadRange(s.into()));
        }
        let v = Vary { name: name.trim().to_string(), lo, hi };
        let mut probe = SimConfig::nominal("probe", imm_core::reference::vd1());
        if !v.apply(&mut probe, lo) {
            return Err(SweepError::UnknownParameter(v.name));
        }
        Ok(v)
    }

    /// Sets the parameter in `cfg`; `false` if the name is unknown.
    pub fn apply(&self, cfg: &mut SimConfig, value: f64) -> bool {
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

/// Mean, 95th percentile and worst value of one metric over the samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Largest value.
    pub worst: f64,
}

fn stat(mut v: Vec<f64>) -> Stat {
    let n = v.len().max(1);
    let mean = v.iter().sum::<f64>() / n as f64;
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1;
    Stat {
        mean,
        p95: v.get(rank).copied().unwrap_or(f64::NAN),
        worst: v.last().copied().unwrap_or(f64::NAN),
    }
}

/// Summary of a sweep: statistics of every metric (per state where the metric has four).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepSummary {
    /// Number of samples.
    pub samples: usize,
    /// Seed of the sampler.
    pub seed: u64,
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
    /// The metrics of every sample, in sample order.
    pub runs: Vec<Metrics>,
}

/// Draws `samples` parameter sets (ChaCha8 seeded with `seed`, drawn in sample order, so the
/// same seed gives the same sets whatever the thread count) and runs them in parallel.
/// `progress` is called once per finished sample (from worker threads).
///
/// # Errors
/// [`SweepError`] for no samples or a rejected sample configuration.
pub fn sweep(
    base: &SimConfig,
    vary: &[Vary],
    samples: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<SweepSummary, SweepError> {
    if samples == 0 {
        return Err(SweepError::NoSamples);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let values: Vec<Vec<f64>> = (0..samples)
        .map(|_| {
            vary.iter()
                .map(|v| if v.hi > v.lo { rng.random_range(v.lo..=v.hi) } else { v.lo })
                .collect()
        })
        .collect();
    let runs: Vec<Result<Metrics, SweepError>> = values
        .par_iter()
        .enumerate()
        .map(|(i, vals)| {
            let mut cfg = base.clone();
            for (v, &x) in vary.iter().zip(vals) {
                v.apply(&mut cfg, x);
            }
            let r = simulate(cfg).map(|r| r.metrics).map_err(|e| SweepError::Sample(i, e));
            progress();
            r
        })
        .collect();
    let runs: Vec<Metrics> = runs.into_iter().collect::<Result<_, _>>()?;
    let per = |f: &dyn Fn(&Metrics) -> f64| stat(runs.iter().map(f).collect());
    let per4 = |f: &dyn Fn(&Metrics) -> [f64; 4]| {
        [0, 1, 2, 3].map(|i| stat(runs.iter().map(|m| f(m)[i]).collect()))
    };
    Ok(SweepSummary {
        samples,
        seed,
        rmse: per4(&|m| m.rmse),
        max_abs_error: per4(&|m| m.max_abs_error),
        iae: per4(&|m| m.iae),
        control_energy: per(&|m| m.control_energy),
        saturated_time: per(&|m| m.saturated_time),
        riccati_failures: per(&|m| m.riccati_failures as f64),
        values,
        runs,
    })
}
