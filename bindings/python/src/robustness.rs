//! The robustness report of `imm-sim robustness` (the paper's design and the estimating design
//! side by side), as JSON text and as the formatted tables.

use crate::errors::{Fail, IntoPy, Res};
use imm_sim::robustness::{format_robustness, run_robustness};
use pyo3::prelude::*;

/// Runs the report (in parallel, GIL released) and returns `(json, text)`.
#[pyfunction]
pub fn robustness_report(py: Python<'_>) -> PyResult<(String, String)> {
    let run = || -> Res<(String, String)> {
        let r = run_robustness().map_err(|e| Fail::new("ImmError", e.to_string()))?;
        let json = serde_json::to_string(&r).map_err(|e| Fail::new("ImmError", e.to_string()))?;
        Ok((json, format_robustness(&r)))
    };
    py.detach(run).py_err(py)
}
