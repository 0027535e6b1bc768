//! Recovery of the MCAP log that a killed run left (`<name>.partial`).

use crate::errors::{Fail, IntoPy, Res};
use imm_sim::log::{recover, recovered_path};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};

/// Rebuilds a finished, indexed MCAP file from `path` (a log a killed run left) and returns
/// the recovery report as JSON text (the facade's `recover_log` turns it into a dict).
/// `out = None` writes next to `path` under its name without `.partial`. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (path, out=None))]
pub fn recover_log(py: Python<'_>, path: &str, out: Option<&str>) -> PyResult<String> {
    let (input, out, name) = (PathBuf::from(path), out.map(PathBuf::from), path.to_owned());
    let run = move || -> Res<String> {
        let output = match out {
            Some(o) => o,
            None => recovered_path(&input).ok_or_else(|| {
                Fail::value(format!(
                    "{name}: the name does not end in `.partial`; give `out` explicitly"
                ))
            })?,
        };
        let report = recover(Path::new(&input), &output)
            .map_err(|e| Fail::new("McapError", e.to_string()))?;
        serde_json::to_string(&report)
            .map_err(|e| Fail::new("McapError", format!("{name}: report not encodable: {e}")))
    };
    py.detach(run).py_err(py)
}
