//! One scenario run with its MCAP log and plot, and the paper's three tables.

use crate::closed_loop::{ClosedLoop, SimError, SimResult};
use crate::log::{LogError, LogOptions, McapLogger};
use crate::metadata::run_metadata;
use crate::metrics::Metrics;
use crate::plot::{PlotError, RunSeries, plot_series};
use crate::record::TickRecord;
use crate::scenario::{Scenario, ScenarioError};
use crate::shipped::{PAPER_TABLES, shipped};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Why a run (or the paper run) failed.
#[derive(Debug)]
#[non_exhaustive]
pub enum RunError {
    /// The scenario could not be loaded.
    Scenario(ScenarioError),
    /// The configuration was rejected.
    Sim(SimError),
    /// The MCAP log could not be written.
    Log(LogError),
    /// The plot could not be written.
    Plot(PlotError),
    /// The output directory could not be created.
    OutputDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Scenario(e) => write!(f, "{e}"),
            Self::Sim(e) => write!(f, "{e}"),
            Self::Log(e) => write!(f, "MCAP log: {e}"),
            Self::Plot(e) => write!(f, "plot: {e}"),
            Self::OutputDir { path, source } => {
                write!(f, "cannot create output directory {}: {source}", path.display())
            }
        }
    }
}

impl std::error::Error for RunError {}

/// Runs a scenario; with `mcap`, logs every tick there (finalised only if the run completes).
/// Returns the result and the tick records.
///
/// # Errors
/// [`RunError`] for an invalid configuration or a log that cannot be written.
pub fn run_scenario(
    scn: &Scenario,
    mcap: Option<&Path>,
    log_opts: &LogOptions,
) -> Result<(SimResult, Vec<TickRecord>), RunError> {
    let mut cl = ClosedLoop::new(scn.config.clone()).map_err(RunError::Sim)?;
    let mut recs = Vec::with_capacity(cl.ticks() as usize);
    let mut logger = match mcap {
        Some(p) => {
            let meta = run_metadata(&scn.config, Some(&scn.text));
            Some(McapLogger::create(p, &meta, log_opts).map_err(RunError::Log)?)
        }
        None => None,
    };
    let res = cl
        .run(|r| {
            recs.push(*r);
            match logger.as_mut() {
                Some(l) => l.log(r),
                None => Ok(()),
            }
        })
        .map_err(RunError::Log)?;
    if let Some(l) = logger {
        l.finish().map_err(RunError::Log)?;
    }
    Ok((res, recs))
}

/// One row of a paper table.
#[derive(Clone, Debug, Serialize)]
pub struct PaperRow {
    /// Scenario name.
    pub scenario: String,
    /// RMSE of x1..x4 (rad/s, Pa, m, m/s).
    pub rmse: [f64; 4],
    /// All metrics of the run.
    pub metrics: Metrics,
}

/// The paper's Tables 2 (vd1, vd2), 3 (setpoints 1-6) and 4 (mass perturbation 0-50 %).
#[derive(Clone, Debug, Serialize)]
pub struct PaperReport {
    /// Table 2: tracking of the velocity profiles.
    pub table2: Vec<PaperRow>,
    /// Table 3: setpoints.
    pub table3: Vec<PaperRow>,
    /// Table 4: mass perturbation.
    pub table4: Vec<PaperRow>,
}

/// Runs every scenario of the three tables (in parallel); with `out`, writes
/// `out/<scenario>.mcap` and `out/<scenario>.png` for each.
///
/// # Errors
/// The first [`RunError`].
pub fn run_paper(out: Option<&Path>) -> Result<PaperReport, RunError> {
    if let Some(dir) = out {
        std::fs::create_dir_all(dir)
            .map_err(|source| RunError::OutputDir { path: dir.to_path_buf(), source })?;
    }
    let mut tables: Vec<Vec<PaperRow>> = Vec::new();
    for (_, names) in PAPER_TABLES {
        let rows: Result<Vec<PaperRow>, RunError> = names
            .par_iter()
            .map(|name| {
                let scn = match shipped(name) {
                    Some(s) => s.map_err(RunError::Scenario)?,
                    None => unreachable_scenario(name)?,
                };
                let mcap = out.map(|d| d.join(format!("{name}.mcap")));
                let (res, recs) = run_scenario(&scn, mcap.as_deref(), &LogOptions::default())?;
                if let Some(d) = out {
                    let title = format!("{name}: {}", scn.description);
                    let title: String = title.chars().take(110).collect();
                    plot_series(
                        &RunSeries::from_records(&recs),
                        &title,
                        &d.join(format!("{name}.png")),
                    )
                    .map_err(RunError::Plot)?;
                }
                Ok(PaperRow {
                    scenario: name.to_string(),
                    rmse: res.metrics.rmse,
                    metrics: res.metrics,
                })
            })
            .collect();
        tables.push(rows?);
    }
    let mut it = tables.into_iter();
    Ok(PaperReport {
        table2: it.next().unwrap_or_default(),
        table3: it.next().unwrap_or_default(),
        table4: it.next().unwrap_or_default(),
    })
}

fn unreachable_scenario(name: &str) -> Result<Scenario, RunError> {
    Err(RunError::Scenario(ScenarioError::Invalid {
        path: format!("scenarios/{name}.toml"),
        field: "name".into(),
        message: "not a shipped scenario".into(),
    }))
}

/// The report as three text tables in the layout of the paper's Tables 2-4.
pub fn format_paper(report: &PaperReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let tables = [
        ("Table 2: velocity profiles (RMSE)", &report.table2),
        ("Table 3: setpoints (RMSE)", &report.table3),
        ("Table 4: moving-mass perturbation of the plant, vd1 (RMSE)", &report.table4),
    ];
    for (title, rows) in tables {
        let _ = writeln!(s, "{title}");
        let _ = writeln!(
            s,
            "  {:<12} {:>13} {:>13} {:>13} {:>13}",
            "scenario", "x1 [rad/s]", "x2 [Pa]", "x3 [m]", "x4 [m/s]"
        );
        for r in rows.iter() {
            let _ = writeln!(
                s,
                "  {:<12} {:>13.4e} {:>13.4e} {:>13.4e} {:>13.4e}",
                r.scenario, r.rmse[0], r.rmse[1], r.rmse[2], r.rmse[3]
            );
        }
        let _ = writeln!(s);
    }
    s
}
