//! Scenarios, closed-loop simulation and Monte Carlo sweeps.

use crate::errors::{Fail, IntoPy, Res, scenario as scenario_fail};
use imm_sim::TickRecord;
use imm_sim::log::LogOptions;
use imm_sim::run::{CycleKeys, RunError, run_scenario};
use imm_sim::scenario::{self, Scenario};
use imm_sim::sweep::{SweepError, SweepOptions, Vary, sweep as run_sweep};
use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::num::NonZeroUsize;
use std::path::Path;

/// Loads a scenario from a file (`kind = "path"`) or from the JSON text of a dict with the
/// scenario-file fields (`kind = "json"`, converted to TOML text so that the same strict parser
/// names the same fields, and the MCAP metadata holds the same kind of text).
fn load(kind: &str, source: &str, name: &str) -> Res<Scenario> {
    match kind {
        "path" => scenario::load(Path::new(source)).map_err(|e| scenario_fail(&e)),
        _ => {
            let value: serde_json::Value = serde_json::from_str(source).map_err(|e| {
                Fail::new("ScenarioError", format!("<dict>: {e}")).with("field", "")
            })?;
            if !value.is_object() {
                return Err(Fail::new("ScenarioError", "<dict>: a scenario must be a mapping")
                    .with("field", ""));
            }
            let text = toml::to_string(&value).map_err(|e| {
                Fail::new("ScenarioError", format!("<dict>: not representable as a scenario: {e}"))
                    .with("field", "")
            })?;
            scenario::parse(&text, "<dict>", name).map_err(|e| scenario_fail(&e))
        }
    }
}

/// Validates a scenario file and returns its fields as JSON text (the facade's `load_scenario`).
#[pyfunction]
pub fn load_scenario_json(py: Python<'_>, path: &str) -> PyResult<String> {
    let run = || -> Res<String> {
        let scn = load("path", path, "")?;
        let value: serde_json::Value = toml::from_str(&scn.text)
            .map_err(|e| Fail::new("ScenarioError", format!("{path}: {e}")).with("field", ""))?;
        Ok(value.to_string())
    };
    run().py_err(py)
}

/// Validates a scenario (file or dict JSON) and returns the TOML text it runs from.
#[pyfunction]
pub fn scenario_text(py: Python<'_>, kind: &str, source: &str, name: &str) -> PyResult<String> {
    load(kind, source, name).map(|s| s.text).py_err(py)
}

fn col<'py>(
    py: Python<'py>,
    recs: &[TickRecord],
    f: impl Fn(&TickRecord) -> f64,
) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, recs.iter().map(f).collect())
}

fn col4<'py>(
    py: Python<'py>,
    recs: &[TickRecord],
    f: impl Fn(&TickRecord) -> [f64; 4],
) -> Bound<'py, PyArray2<f64>> {
    let a = Array2::from_shape_fn((recs.len(), 4), |(i, j)| f(&recs[i])[j]);
    PyArray2::from_owned_array(py, a)
}

/// Runs a scenario (file or dict JSON), optionally writing an MCAP log, with the GIL released.
/// Returns a dict of per-tick numpy arrays, the metrics as JSON text (`metrics_json`, the
/// serialisation `imm-sim run --json` prints; `cycle_json` its injection-cycle keys, `null`
/// without `[cycle]`), the design gain and the name.
#[pyfunction]
#[pyo3(signature = (kind, source, name, mcap = None))]
pub fn simulate<'py>(
    py: Python<'py>,
    kind: &str,
    source: &str,
    name: &str,
    mcap: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let run = || -> Res<(Scenario, imm_sim::SimResult, Vec<TickRecord>)> {
        let scn = load(kind, source, name)?;
        let (res, recs) =
            run_scenario(&scn, mcap.as_deref().map(Path::new), &LogOptions::default()).map_err(
                |e| match e {
                    RunError::Scenario(e) => scenario_fail(&e),
                    RunError::Log(e) => Fail::new("McapError", e.to_string()),
                    other => Fail::new("SimulationError", other.to_string()),
                },
            )?;
        Ok((scn, res, recs))
    };
    let (scn, res, recs) = py.detach(run).py_err(py)?;
    let d = PyDict::new(py);
    d.set_item("name", scn.config.name.clone())?;
    d.set_item("description", scn.description.clone())?;
    d.set_item("t", col(py, &recs, |r| r.t))?;
    d.set_item("x", col4(py, &recs, |r| r.x))?;
    d.set_item("x_meas", col4(py, &recs, |r| r.x_meas))?;
    d.set_item("x_ref", col4(py, &recs, |r| r.x_ref))?;
    d.set_item("u", col(py, &recs, |r| r.u))?;
    d.set_item("u_ff", col(py, &recs, |r| r.u_ff))?;
    d.set_item("u_unsat", col(py, &recs, |r| r.u_unsat))?;
    d.set_item("saturated", recs.iter().map(|r| r.saturated).collect::<Vec<bool>>())?;
    d.set_item("gain", col4(py, &recs, |r| r.gain))?;
    d.set_item("riccati_residual", col(py, &recs, |r| r.riccati_residual))?;
    d.set_item("riccati_min_eig", col(py, &recs, |r| r.riccati_min_eig))?;
    d.set_item("load_force", col(py, &recs, |r| r.load_force))?;
    d.set_item("load_estimate", col(py, &recs, |r| r.load_estimate))?;
    d.set_item("mass_estimate", col(py, &recs, |r| r.mass_estimate))?;
    d.set_item("status", recs.iter().map(|r| r.status).collect::<Vec<&str>>())?;
    d.set_item("phase", recs.iter().map(|r| r.phase).collect::<Vec<&str>>())?;
    d.set_item("stage", PyArray1::from_vec(py, recs.iter().map(|r| r.stage).collect()))?;
    d.set_item("tau", col(py, &recs, |r| r.tau))?;
    d.set_item("p_m", col(py, &recs, |r| r.p_m))?;
    d.set_item("v_f", col(py, &recs, |r| r.v_f))?;
    d.set_item("p_c", col(py, &recs, |r| r.p_c))?;
    d.set_item("hold_reference", col(py, &recs, |r| r.hold_reference))?;
    d.set_item("p_m_model", col(py, &recs, |r| r.p_m_model))?;
    d.set_item("pressure_limited", recs.iter().map(|r| r.pressure_limited).collect::<Vec<bool>>())?;
    d.set_item("design_gain", PyArray1::from_vec(py, res.design_gain.to_vec()))?;
    let metrics = serde_json::to_string(&res.metrics)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    d.set_item("metrics_json", metrics)?;
    let cycle = serde_json::to_string(&res.cycle.as_ref().map(|m| CycleKeys::new(Some(m))))
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    d.set_item("cycle_json", cycle)?;
    Ok(d)
}

fn varies(names: &[String], lo: &[f64], hi: &[f64]) -> Res<Vec<Vary>> {
    let mut out = Vec::with_capacity(names.len());
    for ((n, &l), &h) in names.iter().zip(lo).zip(hi) {
        let v = Vary::new(n, l, h).map_err(|e| {
            let msg = match e {
                SweepError::BadRange(_) => format!(
                    "vary[{n:?}]: the range must be (lo, hi) with finite lo <= hi, got ({l}, {h})"
                ),
                other => other.to_string().replace("--vary: ", "vary: "),
            };
            Fail::new("SweepError", msg).with("field", n.as_str())
        })?;
        out.push(v);
    }
    Ok(out)
}

/// A Monte Carlo sweep (its own rayon pool of `threads` threads, default every core; GIL
/// released) of samples `first_index .. first_index + samples`: returns the
/// `imm-sim sweep --json` summary text. Sample i's values depend on `(seed, i)` only.
#[pyfunction]
#[pyo3(signature = (kind, source, name, names, lo, hi, samples, seed, first_index = 0, threads = None))]
#[allow(clippy::too_many_arguments)]
pub fn sweep(
    py: Python<'_>,
    kind: &str,
    source: &str,
    name: &str,
    names: Vec<String>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    samples: usize,
    seed: u64,
    first_index: u64,
    threads: Option<usize>,
) -> PyResult<String> {
    if names.len() != lo.len() || names.len() != hi.len() {
        return Err(pyo3::exceptions::PyValueError::new_err("names, lo and hi differ in length"));
    }
    let threads = match threads {
        None => None,
        Some(t) => Some(NonZeroUsize::new(t).ok_or_else(|| {
            pyo3::exceptions::PyValueError::new_err("threads must be >= 1 (or None: every core)")
        })?),
    };
    let run = || -> Res<String> {
        let scn = load(kind, source, name)?;
        let vary = varies(&names, &lo, &hi)?;
        let opts = SweepOptions { samples, seed, first_index, threads };
        let s = run_sweep(&scn.config, &vary, &opts, &|| {}).map_err(|e| match e {
            SweepError::NoSamples => {
                Fail::new("SweepError", "samples must be >= 1").with("field", "samples")
            }
            SweepError::IndexOverflow { .. } => {
                Fail::new("SweepError", e.to_string()).with("field", "first_index")
            }
            SweepError::ThreadPool(_) => Fail::new("SimulationError", e.to_string()),
            SweepError::NotACycle(ref n) => {
                Fail::new("SweepError", e.to_string().replace("--vary: ", "vary: "))
                    .with("field", n.as_str())
            }
            other => Fail::new("SweepError", other.to_string()),
        })?;
        serde_json::to_string(&s).map_err(|e| Fail::new("SweepError", e.to_string()))
    };
    py.detach(run).py_err(py)
}
