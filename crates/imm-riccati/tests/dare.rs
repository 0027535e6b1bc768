//! The DARE solver (`solve_dare`): the fixed-size path against the faer path on the DAREX
//! collection and on random systems, the verification of what it returns, and its typed errors.

use faer::{Mat, MatRef, mat};
use imm_riccati::{
    Error, Operand, RESIDUAL_TOL, Solver, dare_residual, solve_dare, solve_dare_dyn,
};
use support::{matrix, read_json, xorshift};

mod support;

fn rel(x: &Mat<f64>, y: &Mat<f64>) -> f64 {
    (x - y).norm_l2() / y.norm_l2()
}

/// The fixed-size path is kept for `n <= 8` only if it is as accurate as the faer path: its
/// forward error at most this multiple of the faer path's, or at the rounding level
/// [`ROUNDING_LEVEL`]` cond eps`. Above the rounding level the measured worst ratio is 3.3
/// (DAREX 2.1 at `r = 1e3`: 4.0e-14 against 1.2e-14; at `r = 1e7` 1.3, 8.2e-12 against
/// 6.4e-12, three orders below scipy's 1.1e-8): both candidates end at the residual's
/// rounding floor, where the Newton steps stop, and the data's `cond` (the sensitivity to `Q`
/// alone) is only a lower bound of the problem's condition, so the ratio there is rounding
/// noise of the core's LU. 4 leaves that room; a real loss of accuracy (an order of
/// magnitude) still fails.
const ACCURACY_FACTOR: f64 = 4.0;

/// Forward errors below `ROUNDING_LEVEL cond eps` are rounding noise of a backward-stable
/// solve (the two paths' errors differ by up to 10x at the 1e-16..2e-15 level on DAREX with
/// `cond <= 13`; neither is systematically ahead there).
const ROUNDING_LEVEL: f64 = 10.0;

/// DAREX instances (`tests/data/riccati/darex_bb02ad.json`, written by
/// `gen_darex_bb02ad.py`) without a cross term and with an invertible `R`: the fixed path,
/// where it serves them, is as accurate as the faer path against the 50-digit reference.
#[test]
fn fixed_path_is_as_accurate_as_faer_on_darex() {
    let raw = read_json("../../tests/data/riccati/darex_bb02ad.json");
    let mut compared = 0;
    for ex in raw.as_array().expect("a list") {
        if !ex["S"].is_null() {
            continue;
        }
        let (a, b, q, r) = (matrix(&ex["A"]), matrix(&ex["B"]), matrix(&ex["Q"]), matrix(&ex["R"]));
        let xr = matrix(&ex["X_ref"]);
        let name = ex["name"].as_str().unwrap_or("?");
        let (Ok(any), Ok(faer)) = (
            solve_dare(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()),
            solve_dare_dyn(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()),
        ) else {
            // singular R: both refuse
            assert!(solve_dare(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).is_err(), "{name}");
            continue;
        };
        let (e_any, e_faer) = (rel(&any.x, &xr), rel(&faer.x, &xr));
        println!("{name}: {} {e_any:.2e}, faer {e_faer:.2e}", any.solver.name());
        if any.solver == Solver::Fixed {
            compared += 1;
            let cond = ex["cond"].as_f64().expect("cond");
            let floor = ROUNDING_LEVEL * cond.max(1.0) * f64::EPSILON;
            assert!(e_any <= (ACCURACY_FACTOR * e_faer).max(floor), "{name}");
        }
    }
    assert!(compared >= 15, "{compared}");
}

#[test]
fn random_systems_both_paths_verified_and_agree() {
    let mut next = xorshift(0x0dd_ba11_cafe_f00d);
    for n in [1, 2, 3, 5, 8, 9, 14, 20] {
        let m = 1 + n % 3;
        let mut a = Mat::from_fn(n, n, |_, _| next());
        // spectral radius at most 1.8 (||A||_F bounds it): unstable modes are possible
        let scale = 1.8 / a.norm_l2();
        a *= faer::Scale(scale);
        let b = Mat::from_fn(n, m, |_, _| next());
        let q = Mat::<f64>::identity(n, n);
        let r = Mat::<f64>::identity(m, m);
        let sol = solve_dare(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).expect("solvable");
        let dy = solve_dare_dyn(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).expect("solvable");
        // the core needs m <= n (B is padded to n columns)
        let fixed = n <= 8 && m <= n;
        assert_eq!(sol.solver, if fixed { Solver::Fixed } else { Solver::Faer }, "n = {n}");
        for s in [&sol, &dy] {
            let (_, _, res) =
                dare_residual(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), s.x.as_ref())
                    .unwrap();
            assert!(res <= RESIDUAL_TOL && s.residual <= RESIDUAL_TOL, "n = {n}: {res:e}");
            assert!(s.spectral_radius < 1.0);
        }
        assert!(rel(&sol.x, &dy.x) <= 1e-12, "n = {n}: {:e}", rel(&sol.x, &dy.x));
    }
}

fn err(a: MatRef<'_, f64>, b: MatRef<'_, f64>, q: MatRef<'_, f64>, r: MatRef<'_, f64>) -> Error {
    solve_dare(a, b, q, r).expect_err("must be refused")
}

#[test]
fn refusals_are_typed() {
    let i2 = Mat::<f64>::identity(2, 2);
    let b = mat![[0.0], [1.0]];
    let r = mat![[1.0]];
    // an unreachable unstable mode: no stabilising solution
    let a = mat![[2.0, 0.0], [0.0, 0.5]];
    let e = err(a.as_ref(), b.as_ref(), i2.as_ref(), r.as_ref());
    assert!(matches!(e, Error::DareBothFailed { .. }), "{e}");
    // an unreachable, unweighted mode on the unit circle
    let a = mat![[1.0, 0.0], [0.0, 0.5]];
    let q = mat![[0.0, 0.0], [0.0, 1.0]];
    let e = err(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref());
    assert!(matches!(e, Error::DareBothFailed { .. }), "{e}");
    // input errors
    let e = err(i2.as_ref(), b.as_ref(), i2.as_ref(), mat![[0.0]].as_ref());
    assert_eq!(e, Error::SingularR);
    let e = err(i2.as_ref(), mat![[1.0], [1.0], [1.0]].as_ref(), i2.as_ref(), r.as_ref());
    assert_eq!(e.operand(), Some(Operand::B));
    let e = err(i2.as_ref(), b.as_ref(), mat![[1.0, 2.0], [0.0, 1.0]].as_ref(), r.as_ref());
    assert!(matches!(e, Error::NotSymmetric { which: Operand::Q, .. }), "{e}");
}
