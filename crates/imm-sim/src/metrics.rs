//! Tracking metrics of a run, in the layout of the paper's Tables 2-4.

use serde::Serialize;

/// Metrics of one closed-loop run. Errors are `x - x_d` of the true plant state against the
/// controller's reference, sampled at the control ticks; units per state: rad/s, Pa, m, m/s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// Root-mean-square error per state (Tables 2-4).
    pub rmse: [f64; 4],
    /// Largest absolute error per state.
    pub max_abs_error: [f64; 4],
    /// Integral of the absolute error per state (unit of the state times s).
    pub iae: [f64; 4],
    /// Integral of u^2 over the run \[V^2 s\].
    pub control_energy: f64,
    /// Time the command spent clipped at a drive limit \[s\].
    pub saturated_time: f64,
    /// Number of control ticks.
    pub ticks: u64,
    /// Ticks whose Riccati solve failed (the last good gain was kept).
    pub riccati_failures: u64,
}

/// Accumulates [`Metrics`] tick by tick.
#[derive(Clone, Debug, Default)]
pub struct MetricsAccumulator {
    sq: [f64; 4],
    max: [f64; 4],
    abs: [f64; 4],
    u2: f64,
    sat: u64,
    ticks: u64,
    failures: u64,
    ts: f64,
}

impl MetricsAccumulator {
    /// An empty accumulator for control period `ts` \[s\].
    pub fn new(ts: f64) -> Self {
        Self { ts, ..Self::default() }
    }

    /// Adds one tick: tracking error `e` (SI), applied command `u` \[V\], and flags.
    pub fn add(&mut self, e: &[f64; 4], u: f64, saturated: bool, riccati_failed: bool) {
        for i in 0..4 {
            let a = e[i].abs();
            self.sq[i] += e[i] * e[i];
            self.abs[i] += a;
            // NaN-propagating maximum: a NaN error must show in the metrics
            if a > self.max[i] || a.is_nan() {
                self.max[i] = a;
            }
        }
        self.u2 += u * u;
        self.sat += u64::from(saturated);
        self.failures += u64::from(riccati_failed);
        self.ticks += 1;
    }

    /// The metrics so far.
    pub fn finish(&self) -> Metrics {
        let n = self.ticks.max(1) as f64;
        Metrics {
            rmse: self.sq.map(|s| (s / n).sqrt()),
            max_abs_error: self.max,
            iae: self.abs.map(|a| a * self.ts),
            control_energy: self.u2 * self.ts,
            saturated_time: self.sat as f64 * self.ts,
            ticks: self.ticks,
            riccati_failures: self.failures,
        }
    }
}
