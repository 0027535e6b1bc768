//! Forward-error tests against the fixtures of `tests/data/riccati/gen_fixtures.py`
//! (mpmath references) and the CAREX examples 1.3 and 1.4.
//!
//! Run with `--nocapture` to see the table of forward errors.

use imm_control::core::riccati::{
    Options, RiccatiError, hinf_quadratic, lqr_quadratic, min_rho, refine_care, solve_care,
};
use nalgebra::SMatrix;

type DMatrix<T> = Vec<Vec<T>>;
use serde_json::Value;

const FIXTURES: &str =
    include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/riccati/fixtures.json"));
const CAREX: &str =
    include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/riccati/carex.json"));

fn mat(v: &Value) -> DMatrix<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect()
}

fn fixed<const R: usize, const C: usize>(m: &DMatrix<f64>) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|i, j| m[i][j])
}

fn rel_diff(x: &DMatrix<f64>, r: &DMatrix<f64>) -> f64 {
    let mut num = 0.0;
    let mut den = 0.0;
    for (xr, rr) in x.iter().zip(r) {
        for (a, b) in xr.iter().zip(rr) {
            num += (a - b) * (a - b);
            den += b * b;
        }
    }
    (num / den).sqrt()
}

fn norm(r: &DMatrix<f64>) -> f64 {
    r.iter().flatten().map(|v| v * v).sum::<f64>().sqrt()
}

struct Errs {
    f64_cold: f64,
    f64_warm: f64,
    f32_cold: Option<f64>,
}

/// Condition number above which `f32` (eps 1.2e-7) cannot resolve `X` at all: `cond * eps >= 1`.
const F32_HOPELESS_COND: f64 = 1.0 / f32::EPSILON as f64;

fn run<const N: usize>(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    q: &DMatrix<f64>,
    xr: &DMatrix<f64>,
    f32_too: bool,
    cond: f64,
) -> Result<Errs, String> {
    let (a, s, q, xr) = (fixed::<N, N>(a), fixed::<N, N>(s), fixed::<N, N>(q), fixed::<N, N>(xr));
    let o = Options::default();
    let sol = solve_care(&a, &s, &q, &o).map_err(|e| format!("f64: {e}"))?;
    let f64_cold = (sol.x - xr).norm() / xr.norm();
    let warm = refine_care(&a, &s, &q, &(xr * 1.001), &o).map_err(|e| format!("warm: {e}"))?;
    let f64_warm = (warm.x - xr).norm() / xr.norm();
    let f32_cold = if f32_too {
        match solve_care(&a.cast::<f32>(), &s.cast::<f32>(), &q.cast::<f32>(), &Options::default())
        {
            Ok(s32) => Some((s32.x.cast::<f64>() - xr).norm() / xr.norm()),
            // Beyond 1 / eps_f32 the f32 problem carries no correct digit: refusing it is the
            // right answer (NaN in the table), returning an X would not be.
            Err(RiccatiError::ResidualTooLarge) if cond > F32_HOPELESS_COND => Some(f64::NAN),
            Err(e) => return Err(format!("f32: {e}")),
        }
    } else {
        None
    };
    Ok(Errs { f64_cold, f64_warm, f32_cold })
}

fn dispatch(
    n: usize,
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
    f32_too: bool,
    cond: f64,
) -> Result<Errs, String> {
    match n {
        1 => run::<1>(a, s, q, x, f32_too, cond),
        2 => run::<2>(a, s, q, x, f32_too, cond),
        3 => run::<3>(a, s, q, x, f32_too, cond),
        4 => run::<4>(a, s, q, x, f32_too, cond),
        5 => run::<5>(a, s, q, x, f32_too, cond),
        6 => run::<6>(a, s, q, x, f32_too, cond),
        7 => run::<7>(a, s, q, x, f32_too, cond),
        8 => run::<8>(a, s, q, x, f32_too, cond),
        _ => Err("bad n".into()),
    }
}

#[test]
fn fixtures_forward_error() {
    let v: Value = serde_json::from_str(FIXTURES).unwrap();
    let mut failures = Vec::new();
    eprintln!(
        "{:<26} {:>9} {:>10} {:>10} {:>10} {:>10}",
        "case", "cond", "f64", "f64 warm", "scipy", "f32"
    );
    for c in v["cases"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let group = c["group"].as_str().unwrap();
        let n = c["n"].as_u64().unwrap() as usize;
        let (a, s, q, xr) = (mat(&c["a"]), mat(&c["s"]), mat(&c["q"]), mat(&c["x_ref"]));
        let cond = c["cond"].as_f64().unwrap();
        let scipy =
            if c["x_scipy"].is_null() { f64::NAN } else { rel_diff(&mat(&c["x_scipy"]), &xr) };
        let f32_too = group == "imm_scaled" || group == "random";
        match dispatch(n, &a, &s, &q, &xr, f32_too, cond) {
            Ok(e) => {
                eprintln!(
                    "{name:<26} {cond:>9.1e} {:>10.2e} {:>10.2e} {scipy:>10.2e} {:>10.2e}",
                    e.f64_cold,
                    e.f64_warm,
                    e.f32_cold.unwrap_or(f64::NAN)
                );
                // Well-conditioned: 1e-10. Otherwise ~eps * cond (cond is a norm-wise upper bound).
                let tol64 = if group == "imm_si" || group == "imm_si_hard" {
                    1e-6
                } else {
                    (1e-15 * cond).max(1e-10)
                };
                if !(e.f64_cold <= tol64 && e.f64_warm <= tol64) {
                    failures.push(format!(
                        "{name}: f64 {:.2e}/{:.2e} > {tol64:.1e}",
                        e.f64_cold, e.f64_warm
                    ));
                }
                if group == "imm_scaled" {
                    let e32 = e.f32_cold.unwrap_or(f64::NAN);
                    if !(e32 <= 1e-4) {
                        failures.push(format!("{name}: f32 {e32:.2e} > 1e-4"));
                    }
                }
            }
            Err(msg) => {
                eprintln!("{name:<26} {cond:>9.1e} ERROR {msg}");
                failures.push(format!("{name}: {msg}"));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn carex_1_3_and_1_4() {
    let v: Value = serde_json::from_str(CAREX).unwrap();
    let mut seen = 0;
    for e in v.as_array().unwrap() {
        let name = e["name"].as_str().unwrap();
        let n = e["n"].as_u64().unwrap() as usize;
        let (a, g, q, xr) = (mat(&e["A"]), mat(&e["G"]), mat(&e["Q"]), mat(&e["X_ref"]));
        // cond 0: an f32 refusal is a failure here (CAREX 1.3 and 1.4 are well conditioned).
        let errs =
            dispatch(n, &a, &g, &q, &xr, true, 0.0).unwrap_or_else(|m| panic!("{name}: {m}"));
        eprintln!(
            "{name}: f64 {:.2e}, warm {:.2e}, f32 {:.2e}",
            errs.f64_cold,
            errs.f64_warm,
            errs.f32_cold.unwrap()
        );
        assert!(errs.f64_cold <= 1e-10 && errs.f64_warm <= 1e-10, "{name}");
        // Through the LQR constructor (B, R) as well.
        if n == 4 {
            let s = lqr_quadratic(&fixed::<4, 2>(&mat(&e["B"])), &fixed::<2, 2>(&mat(&e["R"])))
                .unwrap();
            let sol = solve_care(&fixed::<4, 4>(&a), &s, &fixed::<4, 4>(&q), &Options::default())
                .unwrap();
            assert!((sol.x - fixed::<4, 4>(&xr)).norm() / norm(&xr) <= 1e-10);
        }
        seen += 1;
    }
    assert_eq!(seen, 2);
}

#[test]
fn min_rho_against_scipy_and_bound() {
    let v: Value = serde_json::from_str(FIXTURES).unwrap();
    for c in v["min_rho"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let r = c["r"].as_f64().unwrap();
        let (a, b, q, nm) = (mat(&c["a"]), mat(&c["b"]), mat(&c["q"]), mat(&c["nmat"]));
        let o = Options::default();
        let br = match (a.len(), nm[0].len()) {
            (4, 4) => min_rho(
                &fixed::<4, 4>(&a),
                &fixed::<4, 1>(&b),
                &fixed::<4, 4>(&q),
                r,
                &fixed::<4, 4>(&nm),
                1e-7,
                &o,
            ),
            (3, 2) => min_rho(
                &fixed::<3, 3>(&a),
                &fixed::<3, 1>(&b),
                &fixed::<3, 3>(&q),
                r,
                &fixed::<3, 2>(&nm),
                1e-7,
                &o,
            ),
            _ => panic!("shape"),
        }
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        eprintln!(
            "{name}: rho* in [{}, {}], scipy {}, bound {}",
            br.lo, br.hi, c["rho_star"], c["bound"]
        );
        assert!(br.lo < br.hi && br.hi - br.lo <= 1e-7 * br.hi);
        if let Some(rs) = c["rho_star"].as_f64() {
            assert!((br.hi - rs).abs() <= 1e-5 * rs, "{name}: {} vs scipy {rs}", br.hi);
        }
        if let Some(bound) = c["bound"].as_f64() {
            assert!(br.hi >= bound * (1.0 - 1e-9), "{name}: {} below the bound {bound}", br.hi);
        }
    }
}

/// The paper's default design sits above rho* = 10.0 (docs/model.md section 6), and just above the
/// solve succeeds with X > 0 while just below it fails.
#[test]
fn paper_form_around_rho_star() {
    let v: Value = serde_json::from_str(FIXTURES).unwrap();
    let c = &v["min_rho"][0];
    let (a, b, q) =
        (fixed::<4, 4>(&mat(&c["a"])), fixed::<4, 1>(&mat(&c["b"])), fixed::<4, 4>(&mat(&c["q"])));
    let n = SMatrix::<f64, 4, 4>::identity();
    let br = min_rho(&a, &b, &q, 0.1, &n, 1e-6, &Options::default()).unwrap();
    assert!((br.hi - 10.0).abs() < 0.01, "{}", br.hi);
    let pd = Options { require_positive_definite: true, ..Options::default() };
    assert!(solve_care(&a, &hinf_quadratic(&b, 0.1, br.hi * 1.001, &n).unwrap(), &q, &pd).is_ok());
    assert!(solve_care(&a, &hinf_quadratic(&b, 0.1, br.lo * 0.999, &n).unwrap(), &q, &pd).is_err());
}
