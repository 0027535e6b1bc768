//! The Riccati functions: `solve_lqr` (scipy's `solve_continuous_are` without `e`/`s`),
//! `solve_hinf` (the paper's eq. (25)) and `min_rho`.
//!
//! Dispatch: `n <= 8` goes to the fixed-size core solver (`imm_core::riccati::solve_care`,
//! monomorphised for `N = 1..=8`); if that one reports a numerical failure, the dynamic faer
//! solver (`imm_sim::riccati_dyn::solve_care_dyn`) is tried, and only if both fail is the
//! error raised. `n > 8` goes to the faer solver directly. Both solvers verify what they return
//! (residual, closed-loop stability), so no unverified `X` ever reaches Python.

use crate::errors::{Fail, IntoPy, Res, is_input_error, riccati, riccati_dyn};
use faer::Mat;
use imm_core::riccati::{MAX_N, Options, RiccatiError, solve_care};
use imm_sim::riccati_dyn::{DynOptions, solve_care_dyn};
use nalgebra::SMatrix;
use numpy::ndarray::Array2;
use numpy::{PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Largest accepted relative residual of a returned `X`, evaluated in double-double (so it is
/// the true residual of the returned `f64` matrix, not its rounding floor).
pub const RESIDUAL_TOL: f64 = 1e-10;

/// Residual threshold of the candidate from either solver (their own `f64` residual): a
/// candidate above [`RESIDUAL_TOL`] but below this is polished and then judged by
/// [`RESIDUAL_TOL`].
pub const CANDIDATE_TOL: f64 = 1e-8;

/// Candidates with a relative residual above this are polished.
pub const POLISH_RESIDUAL: f64 = 1e-13;

/// Relative symmetry tolerance for `q` and `r`: `max|M - M^T| <= tol * max|M|` (scipy uses
/// `100 * spacing(||M||_1)` on the 1-norm of the difference, the same order).
pub const SYMMETRY_TOL: f64 = 100.0 * f64::EPSILON;

/// `X` counts as positive semidefinite for the H-infinity equation if its smallest eigenvalue
/// is `>= -PSD_TOL * max|X|` (the feasibility test of the core's `min_rho`).
pub const PSD_TOL: f64 = 1000.0 * f64::EPSILON;

/// A solution matrix and, if asked for, its diagnostics dict.
pub type XOut<'py> = (Bound<'py, PyArray2<f64>>, Option<Bound<'py, PyDict>>);

/// A dense row-major matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct RowMat {
    /// Rows.
    pub r: usize,
    /// Columns.
    pub c: usize,
    /// Entries, row by row.
    pub d: Vec<f64>,
}

impl RowMat {
    /// A zero matrix.
    pub fn zeros(r: usize, c: usize) -> Self {
        Self { r, c, d: vec![0.0; r * c] }
    }
    /// Entry `(i, j)`.
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.d[i * self.c + j]
    }
    /// Mutable entry `(i, j)`.
    #[inline]
    pub fn at_mut(&mut self, i: usize, j: usize) -> &mut f64 {
        &mut self.d[i * self.c + j]
    }
    fn max_abs(&self) -> f64 {
        self.d.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
    fn to_faer(&self) -> Mat<f64> {
        Mat::from_fn(self.r, self.c, |i, j| self.at(i, j))
    }
    fn from_faer(m: &Mat<f64>) -> Self {
        let mut out = Self::zeros(m.nrows(), m.ncols());
        for i in 0..m.nrows() {
            for j in 0..m.ncols() {
                *out.at_mut(i, j) = m[(i, j)];
            }
        }
        out
    }
    /// Copies a (possibly strided) numpy array.
    pub fn from_py(a: &PyReadonlyArray2<'_, f64>) -> Self {
        let v = a.as_array();
        let (r, c) = v.dim();
        let mut d = Vec::with_capacity(r * c);
        for i in 0..r {
            for j in 0..c {
                d.push(v[(i, j)]);
            }
        }
        Self { r, c, d }
    }
    /// A new numpy array with the entries.
    pub fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let arr = Array2::from_shape_vec((self.r, self.c), self.d.clone())
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
        Ok(PyArray2::from_owned_array(py, arr))
    }
}

/// A verified solution and what was measured about it.
#[derive(Clone, Debug)]
pub struct Sol {
    /// The stabilising solution.
    pub x: RowMat,
    /// `"fixed"` (core, n <= 8) or `"faer"`.
    pub solver: &'static str,
    /// Relative residual.
    pub residual: f64,
    /// Smallest eigenvalue of X.
    pub min_eig_x: f64,
    /// Largest real part of the closed-loop eigenvalues.
    pub max_re_closed_loop: f64,
    /// Reciprocal condition number of the basis block X1.
    pub rcond_x1: f64,
    /// Newton steps kept.
    pub refinement_steps: usize,
    /// Closed-loop eigenvalues `(re, im)`.
    pub eigenvalues: Vec<(f64, f64)>,
    /// Why the fixed-size path was not used, when it failed and faer succeeded.
    pub fallback_reason: Option<String>,
}

impl Sol {
    /// The diagnostics as a dict (eigenvalues as an `(n, 2)` array of real and imaginary parts).
    pub fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("solver", self.solver)?;
        d.set_item("residual", self.residual)?;
        d.set_item("min_eig_x", self.min_eig_x)?;
        d.set_item("max_re_closed_loop", self.max_re_closed_loop)?;
        d.set_item("rcond_x1", self.rcond_x1)?;
        d.set_item("refinement_steps", self.refinement_steps)?;
        let mut e = RowMat::zeros(self.eigenvalues.len(), 2);
        for (k, (re, im)) in self.eigenvalues.iter().enumerate() {
            *e.at_mut(k, 0) = *re;
            *e.at_mut(k, 1) = *im;
        }
        d.set_item("eigenvalues", e.to_py(py)?)?;
        d.set_item("fallback_reason", self.fallback_reason.clone())?;
        Ok(d)
    }
}

fn fixed_opts() -> Options<f64> {
    Options { residual_tol: CANDIDATE_TOL, ..Options::default() }
}

fn fixed_n<const N: usize>(
    a: &RowMat,
    s: &RowMat,
    q: &RowMat,
    o: &Options<f64>,
) -> Result<Sol, RiccatiError> {
    let a = SMatrix::<f64, N, N>::from_row_slice(&a.d);
    let s = SMatrix::<f64, N, N>::from_row_slice(&s.d);
    let q = SMatrix::<f64, N, N>::from_row_slice(&q.d);
    let sol = solve_care(&a, &s, &q, o)?;
    let dg = sol.diagnostics;
    let mut x = RowMat::zeros(N, N);
    for i in 0..N {
        for j in 0..N {
            *x.at_mut(i, j) = sol.x[(i, j)];
        }
    }
    Ok(Sol {
        x,
        solver: "fixed",
        residual: dg.residual,
        min_eig_x: dg.min_eig_x,
        max_re_closed_loop: dg.max_re_closed_loop,
        rcond_x1: dg.rcond_x1,
        refinement_steps: usize::from(dg.refinement_steps),
        eigenvalues: dg.stable_eigenvalues.iter().map(|z| (z.re, z.im)).collect(),
        fallback_reason: None,
    })
}

fn fixed(a: &RowMat, s: &RowMat, q: &RowMat) -> Result<Sol, RiccatiError> {
    let o = fixed_opts();
    match a.r {
        1 => fixed_n::<1>(a, s, q, &o),
        2 => fixed_n::<2>(a, s, q, &o),
        3 => fixed_n::<3>(a, s, q, &o),
        4 => fixed_n::<4>(a, s, q, &o),
        5 => fixed_n::<5>(a, s, q, &o),
        6 => fixed_n::<6>(a, s, q, &o),
        7 => fixed_n::<7>(a, s, q, &o),
        8 => fixed_n::<8>(a, s, q, &o),
        _ => Err(RiccatiError::UnsupportedDimension),
    }
}

fn dynamic(a: &RowMat, s: &RowMat, q: &RowMat, require_psd: bool) -> Res<Sol> {
    let opts = DynOptions { require_psd, residual_tol: CANDIDATE_TOL, ..DynOptions::default() };
    let sol =
        solve_care_dyn(a.to_faer().as_ref(), s.to_faer().as_ref(), q.to_faer().as_ref(), &opts)
            .map_err(|e| riccati_dyn(&e))?;
    let dg = sol.diagnostics;
    Ok(Sol {
        x: RowMat::from_faer(&sol.x),
        solver: "faer",
        residual: dg.rel_residual,
        min_eig_x: dg.min_eig_x,
        max_re_closed_loop: dg.max_closed_loop_real,
        rcond_x1: dg.rcond_x1,
        refinement_steps: dg.refinement_steps,
        eigenvalues: dg.closed_loop_eigenvalues.iter().map(|z| (z.re, z.im)).collect(),
        fallback_reason: None,
    })
}

/// Polishing is tried when the basis block `X1` was this ill-conditioned (`rcond_x1` below;
/// fixed-size path, whose basis columns are eigenvectors normalised to unit length): the
/// eigenvector solution then carries an error of about `eps / rcond`, and the solvers'
/// residual-guarded Newton steps cannot see it once the residual is at its rounding floor.
pub const POLISH_RCOND: f64 = 1e-5;

/// The same threshold for the faer path, whose `rcond_x1` is that of an orthonormal basis
/// (smaller for the same accuracy: 1e-4..1e-6 is common on benign n = 16 problems).
pub const POLISH_RCOND_FAER: f64 = 1e-7;

/// Largest `n` polished (the symmetric Kronecker system has `n(n+1)/2` unknowns).
pub const POLISH_MAX_N: usize = 32;

/// A double-double number `hi + lo` (|lo| <= ulp(hi)/2), for the compensated residual.
#[derive(Clone, Copy, Default)]
struct Dd {
    hi: f64,
    lo: f64,
}

impl Dd {
    #[inline]
    fn two_sum(a: f64, b: f64) -> Dd {
        let s = a + b;
        let bb = s - a;
        let e = (a - (s - bb)) + (b - bb);
        Dd { hi: s, lo: e }
    }
    /// `self + a * b` with the product exact (FMA) and the sum compensated.
    #[inline]
    fn add_prod(self, a: f64, b: f64) -> Dd {
        let p = a * b;
        let pe = a.mul_add(b, -p);
        let s = Self::two_sum(self.hi, p);
        let lo = s.lo + self.lo + pe;
        Self::two_sum(s.hi, lo)
    }
    /// `self + a * d` for a double-double `d`.
    #[inline]
    fn add_prod_dd(self, a: f64, d: Dd) -> Dd {
        self.add_prod(a, d.hi).add_prod(a, d.lo)
    }
    #[inline]
    fn add(self, a: Dd) -> Dd {
        let s = Self::two_sum(self.hi, a.hi);
        Self::two_sum(s.hi, s.lo + self.lo + a.lo)
    }
    #[inline]
    fn neg(self) -> Dd {
        Dd { hi: -self.hi, lo: -self.lo }
    }
    #[inline]
    fn value(self) -> f64 {
        self.hi + self.lo
    }
}

/// The Riccati residual `R(X) = A^T X + X A - X S X + Q`, evaluated in double-double so that
/// it is accurate even when it is many orders of magnitude below its terms (the data and `X`
/// are taken as exact), and the relative residual of [`Diagnostics`](imm_core::Diagnostics).
fn residual(a: &RowMat, s: &RowMat, q: &RowMat, x: &RowMat) -> (f64, RowMat) {
    let n = a.r;
    let mut sx = vec![Dd::default(); n * n];
    for i in 0..n {
        for j in 0..n {
            let mut v = Dd::default();
            for k in 0..n {
                v = v.add_prod(s.at(i, k), x.at(k, j));
            }
            sx[i * n + j] = v;
        }
    }
    let mut r = RowMat::zeros(n, n);
    let (mut nr, mut nq, mut na, mut nx) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        for j in 0..n {
            let mut atx = Dd::default();
            let mut xa = Dd::default();
            let mut xsx = Dd::default();
            for k in 0..n {
                atx = atx.add_prod(a.at(k, i), x.at(k, j));
                xa = xa.add_prod(x.at(i, k), a.at(k, j));
                xsx = xsx.add_prod_dd(x.at(i, k), sx[k * n + j]);
            }
            let v = atx.add(xa).add(xsx.neg()).add(Dd { hi: q.at(i, j), lo: 0.0 }).value();
            *r.at_mut(i, j) = v;
            nr += v * v;
            nq += q.at(i, j) * q.at(i, j);
            na += atx.value() * atx.value();
            nx += xsx.value() * xsx.value();
        }
    }
    let den = nq.sqrt() + 2.0 * na.sqrt() + nx.sqrt();
    (if den > 0.0 { nr.sqrt() / den } else { nr.sqrt() }, r)
}

/// Solves `F^T D + D F = C` (C symmetric) by the symmetric Kronecker (vech) system with LU.
fn lyapunov(f: &RowMat, c: &RowMat) -> Option<RowMat> {
    let n = f.r;
    let idx = |i: usize, j: usize| {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        i * n - i * (i + 1) / 2 + j
    };
    let p = n * (n + 1) / 2;
    let mut k = RowMat::zeros(p, p);
    let mut rhs = vec![0.0; p];
    for i in 0..n {
        for j in i..n {
            let row = idx(i, j);
            rhs[row] = c.at(i, j);
            for t in 0..n {
                *k.at_mut(row, idx(t, j)) += f.at(t, i);
                *k.at_mut(row, idx(i, t)) += f.at(t, j);
            }
        }
    }
    // LU with partial pivoting.
    for col in 0..p {
        let piv = (col..p).max_by(|&x, &y| k.at(x, col).abs().total_cmp(&k.at(y, col).abs()))?;
        if !(k.at(piv, col).abs() > 0.0) {
            return None;
        }
        if piv != col {
            for j in 0..p {
                k.d.swap(col * p + j, piv * p + j);
            }
            rhs.swap(col, piv);
        }
        let d = k.at(col, col);
        for i in col + 1..p {
            let m = k.at(i, col) / d;
            if m != 0.0 {
                for j in col + 1..p {
                    let v = k.at(col, j);
                    *k.at_mut(i, j) -= m * v;
                }
                rhs[i] -= m * rhs[col];
            }
        }
    }
    for i in (0..p).rev() {
        let mut v = rhs[i];
        for j in i + 1..p {
            v -= k.at(i, j) * rhs[j];
        }
        rhs[i] = v / k.at(i, i);
    }
    let mut out = RowMat::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            *out.at_mut(i, j) = rhs[idx(i, j)];
        }
    }
    if out.d.iter().all(|v| v.is_finite()) { Some(out) } else { None }
}

fn fro(m: &RowMat) -> f64 {
    m.d.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Newton-Kleinman polishing of a verified solution whose `X1` was ill-conditioned: steps are
/// taken while the correction shrinks (quadratic convergence), not while the rounding-level
/// residual happens to fall. The result replaces `sol.x` only if the total change is small
/// (`<= 1e-4` relative), its residual is within [`RESIDUAL_TOL`] and `A - S X` is still
/// Hurwitz (by the eigenvalues, computed with faer).
fn polish(a: &RowMat, s: &RowMat, q: &RowMat, sol: &mut Sol) {
    let n = a.r;
    if n > POLISH_MAX_N {
        return;
    }
    let mut x = sol.x.clone();
    let mut prev = f64::INFINITY;
    let mut steps = 0;
    for _ in 0..6 {
        let (_, r) = residual(a, s, q, &x);
        let mut ac = a.clone();
        for i in 0..n {
            for j in 0..n {
                let mut v = 0.0;
                for k in 0..n {
                    v += s.at(i, k) * x.at(k, j);
                }
                *ac.at_mut(i, j) -= v;
            }
        }
        let neg = RowMat { r: n, c: n, d: r.d.iter().map(|v| -v).collect() };
        let Some(d) = lyapunov(&ac, &neg) else { break };
        let dn = fro(&d) / fro(&x).max(f64::MIN_POSITIVE);
        if !dn.is_finite() || (steps > 0 && dn > 0.5 * prev) {
            break;
        }
        for i in 0..n {
            for j in 0..n {
                *x.at_mut(i, j) += 0.5 * (d.at(i, j) + d.at(j, i));
            }
        }
        steps += 1;
        prev = dn;
        if dn <= 4.0 * f64::EPSILON {
            break;
        }
    }
    if steps == 0 {
        return;
    }
    let change: f64 = {
        let mut dx = x.clone();
        for (v, w) in dx.d.iter_mut().zip(&sol.x.d) {
            *v -= w;
        }
        fro(&dx) / fro(&sol.x).max(f64::MIN_POSITIVE)
    };
    if !(change <= 1e-4) {
        return;
    }
    let (res, _) = residual(a, s, q, &x);
    if !(res <= RESIDUAL_TOL) {
        return;
    }
    let ac = Mat::from_fn(n, n, |i, j| {
        let mut v = a.at(i, j);
        for k in 0..n {
            v -= s.at(i, k) * x.at(k, j);
        }
        v
    });
    let Ok(ev) = ac.eigenvalues() else { return };
    let max_re = ev.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    if !(max_re < 0.0) {
        return;
    }
    sol.x = x;
    sol.residual = res;
    sol.refinement_steps += steps;
    sol.max_re_closed_loop = max_re;
    sol.eigenvalues = ev.iter().map(|z| (z.re, z.im)).collect();
}

/// Solves `A^T X + X A - X S X + Q = 0` for the verified stabilising `X`: the fixed-size core
/// for `n <= 8` (faer if the core reports a numerical failure), faer for `n > 8`.
/// `require_psd` is passed to the faer path (the core never checks the sign of `X`).
pub fn solve(a: &RowMat, s: &RowMat, q: &RowMat, require_psd: bool) -> Res<Sol> {
    let mut sol = solve_unpolished(a, s, q, require_psd)?;
    if a.r <= POLISH_MAX_N {
        let rc = if sol.solver == "fixed" { POLISH_RCOND } else { POLISH_RCOND_FAER };
        if sol.rcond_x1 < rc || !(sol.residual <= POLISH_RESIDUAL) {
            polish(a, s, q, &mut sol);
            sol.residual = residual(a, s, q, &sol.x).0;
        }
    }
    if !(sol.residual <= RESIDUAL_TOL) {
        return Err(Fail::new(
            "ResidualTooLargeError",
            format!("relative residual {:e} too large (after refinement)", sol.residual),
        )
        .with("kind", "ResidualTooLarge"));
    }
    Ok(sol)
}

fn solve_unpolished(a: &RowMat, s: &RowMat, q: &RowMat, require_psd: bool) -> Res<Sol> {
    if a.r <= MAX_N {
        match fixed(a, s, q) {
            Ok(sol) => return Ok(sol),
            Err(e) if is_input_error(&e) => return Err(riccati(&e)),
            Err(e) => {
                return match dynamic(a, s, q, require_psd) {
                    Ok(mut sol) => {
                        sol.fallback_reason = Some(format!("fixed-size solver: {e}"));
                        Ok(sol)
                    }
                    Err(de) => {
                        let mut f = riccati(&e);
                        f.message =
                            format!("{e} (fixed-size solver); {} (faer solver)", de.message);
                        Err(f)
                    }
                };
            }
        }
    }
    dynamic(a, s, q, require_psd)
}

fn check_finite(m: &RowMat, name: &str) -> Res<()> {
    if m.d.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Fail::new("NonFiniteError", format!("{name} contains NaN or infinity"))
            .with("kind", "NonFinite")
            .with("field", name))
    }
}

fn check_symmetric(m: &RowMat, name: &str) -> Res<()> {
    let scale = m.max_abs();
    for i in 0..m.r {
        for j in i + 1..m.c {
            if !((m.at(i, j) - m.at(j, i)).abs() <= SYMMETRY_TOL * scale) {
                return Err(Fail::new("NotSymmetricError", format!("{name} is not symmetric"))
                    .with("kind", "NotSymmetric")
                    .with("field", name));
            }
        }
    }
    Ok(())
}

fn check_shape(m: &RowMat, name: &str, r: usize, c: usize) -> Res<()> {
    if m.r == r && m.c == c {
        Ok(())
    } else {
        Err(Fail::value(format!("{name} must have shape ({r}, {c}), got ({}, {})", m.r, m.c)))
    }
}

/// Checks `a` (square, non-empty), `b` (n rows), `q` (n x n); returns `(n, m)`.
fn check_abq(a: &RowMat, b: &RowMat, q: &RowMat) -> Res<(usize, usize)> {
    let n = a.r;
    if a.c != n {
        return Err(Fail::value(format!("a must be square, got shape ({}, {})", a.r, a.c)));
    }
    if n == 0 {
        return Err(Fail::value("a must not be empty"));
    }
    if b.r != n || b.c == 0 {
        return Err(Fail::value(format!(
            "b must have shape ({n}, m) with m >= 1, got ({}, {})",
            b.r, b.c
        )));
    }
    check_shape(q, "q", n, n)?;
    check_finite(a, "a")?;
    check_finite(b, "b")?;
    check_finite(q, "q")?;
    check_symmetric(q, "q")?;
    Ok((n, b.c))
}

/// `S = B R^-1 B^T` (and whether `R` was positive definite). Cholesky first (`S = W^T W`,
/// `W = L^-1 B^T`, symmetric `>= 0` by construction); an indefinite but invertible `R` (scipy
/// allows it) goes through LU with partial pivoting and a symmetrised `S`.
fn lqr_s(b: &RowMat, r: &RowMat) -> Res<(RowMat, bool)> {
    let (n, m) = (b.r, b.c);
    check_shape(r, "r", m, m)?;
    check_finite(r, "r")?;
    check_symmetric(r, "r")?;
    // Cholesky R = L L^T.
    let mut l = RowMat::zeros(m, m);
    let mut pd = true;
    'chol: for j in 0..m {
        let mut d = r.at(j, j);
        for k in 0..j {
            d -= l.at(j, k) * l.at(j, k);
        }
        if !(d > 0.0) {
            pd = false;
            break 'chol;
        }
        let dj = d.sqrt();
        *l.at_mut(j, j) = dj;
        for i in j + 1..m {
            let mut v = r.at(i, j);
            for k in 0..j {
                v -= l.at(i, k) * l.at(j, k);
            }
            *l.at_mut(i, j) = v / dj;
        }
    }
    let mut s = RowMat::zeros(n, n);
    if pd {
        // W = L^-1 B^T (m x n) by forward substitution.
        let mut w = RowMat::zeros(m, n);
        for col in 0..n {
            for i in 0..m {
                let mut v = b.at(col, i);
                for k in 0..i {
                    v -= l.at(i, k) * w.at(k, col);
                }
                *w.at_mut(i, col) = v / l.at(i, i);
            }
        }
        for i in 0..n {
            for j in i..n {
                let mut v = 0.0;
                for k in 0..m {
                    v += w.at(k, i) * w.at(k, j);
                }
                *s.at_mut(i, j) = v;
                *s.at_mut(j, i) = v;
            }
        }
    } else {
        // LU with partial pivoting of R, then Z = R^-1 B^T, S = B Z.
        let mut lu = r.clone();
        let mut piv: Vec<usize> = (0..m).collect();
        let scale = r.max_abs();
        for k in 0..m {
            let p = (k..m)
                .max_by(|&i, &j| lu.at(i, k).abs().total_cmp(&lu.at(j, k).abs()))
                .unwrap_or(k);
            if !(lu.at(p, k).abs() > f64::EPSILON * scale * m as f64) {
                return Err(Fail::new("SingularRError", "r is singular (not invertible)")
                    .with("kind", "SingularR")
                    .with("field", "r"));
            }
            if p != k {
                for j in 0..m {
                    lu.d.swap(k * m + j, p * m + j);
                }
                piv.swap(k, p);
            }
            for i in k + 1..m {
                let f = lu.at(i, k) / lu.at(k, k);
                *lu.at_mut(i, k) = f;
                for j in k + 1..m {
                    let v = lu.at(k, j);
                    *lu.at_mut(i, j) -= f * v;
                }
            }
        }
        let mut z = RowMat::zeros(m, n);
        for col in 0..n {
            let mut y: Vec<f64> = (0..m).map(|i| b.at(col, piv[i])).collect();
            for i in 0..m {
                for k in 0..i {
                    y[i] -= lu.at(i, k) * y[k];
                }
            }
            for i in (0..m).rev() {
                for k in i + 1..m {
                    y[i] -= lu.at(i, k) * y[k];
                }
                y[i] /= lu.at(i, i);
            }
            for i in 0..m {
                *z.at_mut(i, col) = y[i];
            }
        }
        for i in 0..n {
            for j in 0..n {
                let mut v = 0.0;
                for k in 0..m {
                    v += b.at(i, k) * z.at(k, j);
                }
                *s.at_mut(i, j) = v;
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                let v = 0.5 * (s.at(i, j) + s.at(j, i));
                *s.at_mut(i, j) = v;
                *s.at_mut(j, i) = v;
            }
        }
    }
    if !s.d.iter().all(|v| v.is_finite()) {
        return Err(Fail::new("NonFiniteError", "B R^-1 B^T overflowed").with("kind", "NonFinite"));
    }
    Ok((s, pd))
}

/// `S = (2/r) B B^T - rho^-2 N N^T`, eq. (25).
fn hinf_s(b: &RowMat, r: f64, rho: f64, nm: &RowMat) -> Res<RowMat> {
    let n = b.r;
    if !(r.is_finite() && r > 0.0) {
        return Err(Fail::new("RNotPositiveDefiniteError", "r must be finite and > 0")
            .with("kind", "RNotPositiveDefinite")
            .with("field", "r"));
    }
    if !(rho.is_finite() && rho > 0.0) {
        return Err(Fail::new("InvalidRhoError", "rho must be finite and > 0")
            .with("kind", "InvalidRho")
            .with("field", "rho"));
    }
    if nm.r != n || nm.c == 0 {
        return Err(Fail::value(format!(
            "n must have shape ({n}, l) with l >= 1, got ({}, {})",
            nm.r, nm.c
        )));
    }
    check_finite(nm, "n")?;
    let c1 = 2.0 / r;
    let c2 = 1.0 / (rho * rho);
    let mut s = RowMat::zeros(n, n);
    for i in 0..n {
        for j in i..n {
            let mut bb = 0.0;
            for k in 0..b.c {
                bb += b.at(i, k) * b.at(j, k);
            }
            let mut nn = 0.0;
            for k in 0..nm.c {
                nn += nm.at(i, k) * nm.at(j, k);
            }
            let v = c1 * bb - c2 * nn;
            *s.at_mut(i, j) = v;
            *s.at_mut(j, i) = v;
        }
    }
    if !s.d.iter().all(|v| v.is_finite()) {
        return Err(Fail::new("NonFiniteError", "the quadratic term S overflowed")
            .with("kind", "NonFinite"));
    }
    Ok(s)
}

fn hinf_solve(a: &RowMat, b: &RowMat, q: &RowMat, r: f64, rho: f64, nm: &RowMat) -> Res<Sol> {
    let s = hinf_s(b, r, rho, nm)?;
    let sol = solve(a, &s, q, false)?;
    if !(sol.min_eig_x >= -PSD_TOL * sol.x.max_abs()) {
        return Err(Fail::new(
            "NotPositiveDefiniteError",
            format!(
                "the stabilising X is not positive semidefinite (min eigenvalue {:e}): rho is at \
                 or below rho*",
                sol.min_eig_x
            ),
        )
        .with("kind", "NotPositiveSemidefinite"));
    }
    Ok(sol)
}

fn output<'py>(py: Python<'py>, sol: &Sol, diagnostics: bool) -> PyResult<XOut<'py>> {
    let x = sol.x.to_py(py)?;
    let d = if diagnostics { Some(sol.diagnostics(py)?) } else { None };
    Ok((x, d))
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
    let (a, b, q, r) =
        (RowMat::from_py(&a), RowMat::from_py(&b), RowMat::from_py(&q), RowMat::from_py(&r));
    let run = || -> Res<Sol> {
        check_abq(&a, &b, &q)?;
        let (s, pd) = lqr_s(&b, &r)?;
        solve(&a, &s, &q, pd)
    };
    let sol = if a.r > MAX_N { py.detach(run) } else { run() }.py_err(py)?;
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
    let (a, s, q) = (RowMat::from_py(&a), RowMat::from_py(&s), RowMat::from_py(&q));
    let run = || -> Res<Sol> {
        check_abq(&a, &s, &q)?;
        check_shape(&s, "s", a.r, a.r)?;
        check_symmetric(&s, "s")?;
        solve(&a, &s, &q, false)
    };
    let sol = if a.r > MAX_N { py.detach(run) } else { run() }.py_err(py)?;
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
    let (a, b, q, nm) =
        (RowMat::from_py(&a), RowMat::from_py(&b), RowMat::from_py(&q), RowMat::from_py(&n));
    let run = || -> Res<Sol> {
        check_abq(&a, &b, &q)?;
        hinf_solve(&a, &b, &q, r, rho, &nm)
    };
    let sol = if a.r > MAX_N { py.detach(run) } else { run() }.py_err(py)?;
    output(py, &sol, diagnostics)
}

/// The bracket `(lo, hi)` of the minimal attenuation level `rho*` of eq. (25): `lo` infeasible,
/// `hi` feasible (a stabilising `X >= 0` exists), `hi - lo <= rtol * hi`. Same search as the
/// core's `min_rho` (doubling or halving from 1, at most 120 times, then bisection), with the
/// feasibility test of [`solve_hinf`], so `solve_hinf(.., rho = hi)` succeeds.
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
    let (a, b, q, nm) =
        (RowMat::from_py(&a), RowMat::from_py(&b), RowMat::from_py(&q), RowMat::from_py(&n));
    let run = || -> Res<(f64, f64)> {
        check_abq(&a, &b, &q)?;
        if !(rtol.is_finite() && rtol > 0.0 && rtol < 1.0) {
            return Err(Fail::new("InvalidRhoError", "rtol must satisfy 0 < rtol < 1")
                .with("kind", "InvalidRho")
                .with("field", "rtol"));
        }
        hinf_s(&b, r, 1.0, &nm)?;
        let feasible = |rho: f64| -> Res<bool> {
            match hinf_solve(&a, &b, &q, r, rho, &nm) {
                Ok(_) => Ok(true),
                Err(f) if f.class == "NonFiniteError" && f.message.contains("overflowed") => {
                    Ok(false)
                }
                Err(f) if f.class == "ValueError" || f.class == "NotSymmetricError" => Err(f),
                Err(_) => Ok(false),
            }
        };
        let not_bracketed = || {
            Fail::new("RhoNotBracketedError", "could not bracket the minimal rho")
                .with("kind", "RhoNotBracketed")
        };
        let (mut lo, mut hi);
        if feasible(1.0)? {
            hi = 1.0;
            lo = 0.5;
            let mut k = 0;
            while feasible(lo)? {
                hi = lo;
                lo /= 2.0;
                k += 1;
                if k > 120 || !(lo > 0.0) {
                    return Err(not_bracketed());
                }
            }
        } else {
            lo = 1.0;
            hi = 2.0;
            let mut k = 0;
            while !feasible(hi)? {
                lo = hi;
                hi *= 2.0;
                k += 1;
                if k > 120 || !hi.is_finite() {
                    return Err(not_bracketed());
                }
            }
        }
        let mut k = 0;
        while hi - lo > rtol * hi && k < 200 {
            let mid = 0.5 * (lo + hi);
            if !(mid > lo && mid < hi) {
                break;
            }
            if feasible(mid)? {
                hi = mid;
            } else {
                lo = mid;
            }
            k += 1;
        }
        Ok((lo, hi))
    };
    py.detach(run).py_err(py)
}
