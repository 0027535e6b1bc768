//! The Riccati functions: `solve_lqr` (scipy's `solve_continuous_are` without `e`/`s`),
//! `solve_quadratic`, `solve_hinf` (the paper's eq. (25)), `min_rho` and `solve_dare` (scipy's
//! `solve_discrete_are` without `e`/`s`).
//!
//! Glue only: numpy arrays in and out, the GIL released for `n > 8` solves and `min_rho`, and
//! the errors mapped onto the Python classes ([`crate::errors::riccati`]). The solver is
//! [`imm_riccati`]: the fixed-size core for `n <= 8`, the faer path beyond it or when the core
//! refuses numerically, polishing with a compensated residual and a verification of every
//! returned `X`.

use crate::errors::{IntoPy, Res, riccati};
use faer::{Mat, c64};
use imm_core::riccati::MAX_N;
use imm_riccati::{DareSolution, Solution};
use numpy::ndarray::Array2;
use numpy::{PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A solution matrix and, if asked for, its diagnostics dict.
pub type XOut<'py> = (Bound<'py, PyArray2<f64>>, Option<Bound<'py, PyDict>>);

/// Copies a (possibly strided) numpy array.
fn from_py(a: &PyReadonlyArray2<'_, f64>) -> Mat<f64> {
    let v = a.as_array();
    let (r, c) = v.dim();
    Mat::from_fn(r, c, |i, j| v[(i, j)])
}

/// A new numpy array with the entries of `m`.
fn to_py<'py>(py: Python<'py>, m: &Mat<f64>) -> Bound<'py, PyArray2<f64>> {
    let arr = Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]);
    PyArray2::from_owned_array(py, arr)
}

/// The diagnostics as a dict (eigenvalues as an `(n, 2)` array of real and imaginary parts).
fn diagnostics<'py>(py: Python<'py>, sol: &Solution) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("solver", sol.solver.name())?;
    d.set_item("residual", sol.residual)?;
    d.set_item("min_eig_x", sol.min_eig_x)?;
    d.set_item("max_re_closed_loop", sol.max_re_closed_loop)?;
    d.set_item("rcond_x1", sol.rcond_x1)?;
    d.set_item("refinement_steps", sol.refinement_steps)?;
    d.set_item("eigenvalues", eigenvalue_columns(py, &sol.closed_loop_eigenvalues))?;
    d.set_item("fallback_reason", sol.fallback.map(|e| format!("fixed-size solver: {e}")))?;
    Ok(d)
}

/// Closed-loop eigenvalues as an `n x 2` float64 array of real and imaginary parts (the facade
/// joins them into complex numbers).
fn eigenvalue_columns<'py>(py: Python<'py>, ev: &[c64]) -> Bound<'py, PyArray2<f64>> {
    to_py(py, &Mat::from_fn(ev.len(), 2, |k, c| if c == 0 { ev[k].re } else { ev[k].im }))
}

fn output<'py>(py: Python<'py>, sol: &Solution, diagnostics_too: bool) -> PyResult<XOut<'py>> {
    let d = if diagnostics_too { Some(diagnostics(py, sol)?) } else { None };
    Ok((to_py(py, &sol.x), d))
}

/// Runs `f`, without the GIL when the problem is larger than the fixed-size solver's `N`.
fn run<T: Send>(py: Python<'_>, n: usize, f: impl FnOnce() -> Res<T> + Send) -> PyResult<T> {
    let res = if n > MAX_N { py.detach(f) } else { f() };
    res.py_err(py)
}

/// `solve_continuous_are(a, b, q, r)`: the stabilising `X` of
/// `A^T X + X A - X B R^-1 B^T X + Q = 0`, with its diagnostics if asked for.
#[pyfunction]
#[pyo3(signature = (a, b, q, r, diagnostics = false))]
pub fn solve_lqr<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
    diagnostics: bool,
) -> PyResult<XOut<'py>> {
    let (a, b, q, r) = (from_py(&a), from_py(&b), from_py(&q), from_py(&r));
    let sol = run(py, a.nrows(), || {
        imm_riccati::solve_lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref())
            .map_err(|e| riccati(&e))
    })?;
    output(py, &sol, diagnostics)
}

/// The general form: the stabilising `X` of `A^T X + X A - X S X + Q = 0` for a symmetric
/// (possibly indefinite) `S`.
#[pyfunction]
#[pyo3(signature = (a, s, q, diagnostics = false))]
pub fn solve_quadratic<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    s: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    diagnostics: bool,
) -> PyResult<XOut<'py>> {
    let (a, s, q) = (from_py(&a), from_py(&s), from_py(&q));
    let sol = run(py, a.nrows(), || {
        imm_riccati::solve_quadratic(a.as_ref(), s.as_ref(), q.as_ref()).map_err(|e| riccati(&e))
    })?;
    output(py, &sol, diagnostics)
}

/// `solve_hinf_are(a, b, q, r, rho, n)`: the stabilising `X >= 0` of eq. (25),
/// `A^T X + X A - X ((2/r) B B^T - rho^-2 N N^T) X + Q = 0`.
#[pyfunction]
#[pyo3(signature = (a, b, q, r, rho, n, diagnostics = false))]
#[allow(clippy::too_many_arguments)]
pub fn solve_hinf<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: f64,
    rho: f64,
    n: PyReadonlyArray2<'py, f64>,
    diagnostics: bool,
) -> PyResult<XOut<'py>> {
    let (a, b, q, nm) = (from_py(&a), from_py(&b), from_py(&q), from_py(&n));
    let sol = run(py, a.nrows(), || {
        imm_riccati::solve_hinf(a.as_ref(), b.as_ref(), q.as_ref(), r, rho, nm.as_ref())
            .map_err(|e| riccati(&e))
    })?;
    output(py, &sol, diagnostics)
}

/// The bracket `(lo, hi)` of the minimal attenuation level `rho*` of eq. (25): `lo` infeasible,
/// `hi` feasible (a stabilising `X >= 0` exists), `hi - lo <= rtol * hi`
/// ([`imm_riccati::min_rho`]), so `solve_hinf(.., rho = hi)` succeeds.
#[pyfunction]
#[pyo3(signature = (a, b, q, r, n, rtol))]
#[allow(clippy::too_many_arguments)]
pub fn min_rho<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: f64,
    n: PyReadonlyArray2<'py, f64>,
    rtol: f64,
) -> PyResult<(f64, f64)> {
    let (a, b, q, nm) = (from_py(&a), from_py(&b), from_py(&q), from_py(&n));
    let run = || -> Res<(f64, f64)> {
        let br = imm_riccati::min_rho(a.as_ref(), b.as_ref(), q.as_ref(), r, nm.as_ref(), rtol)
            .map_err(|e| riccati(&e))?;
        Ok((br.lo, br.hi))
    };
    py.detach(run).py_err(py)
}

/// The DARE diagnostics as a dict (eigenvalues as an `(n, 2)` array of real and imaginary
/// parts).
fn dare_diagnostics<'py>(py: Python<'py>, sol: &DareSolution) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("solver", sol.solver.name())?;
    d.set_item("residual", sol.residual)?;
    d.set_item("spectral_radius", sol.spectral_radius)?;
    d.set_item("refinement_steps", sol.refinement_steps)?;
    d.set_item("eigenvalues", eigenvalue_columns(py, &sol.closed_loop_eigenvalues))?;
    let fallback = sol.fallback.as_ref().map(|e| format!("fixed-size solver: {e}"));
    d.set_item("fallback_reason", fallback)?;
    Ok(d)
}

/// `solve_discrete_are(a, b, q, r)`: the stabilising `X` of
/// `A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0` ([`imm_riccati::solve_dare`]),
/// with its diagnostics if asked for.
#[pyfunction]
#[pyo3(signature = (a, b, q, r, diagnostics = false))]
pub fn solve_dare<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
    diagnostics: bool,
) -> PyResult<XOut<'py>> {
    let (a, b, q, r) = (from_py(&a), from_py(&b), from_py(&q), from_py(&r));
    let sol = run(py, a.nrows(), || {
        imm_riccati::solve_dare(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref())
            .map_err(|e| riccati(&e))
    })?;
    let d = if diagnostics { Some(dare_diagnostics(py, &sol)?) } else { None };
    Ok((to_py(py, &sol.x), d))
}
