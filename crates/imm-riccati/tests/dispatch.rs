//! The any-size entry points (`solve_lqr`, `solve_hinf`, `min_rho`): which solver serves which
//! size, the verification of what they return, the typed errors, and the H-infinity design of
//! docs/model.md section 6.

use faer::{Mat, MatRef, mat};
use imm_riccati::{
    Error, Operand, Parameter, RESIDUAL_TOL, Solver, min_rho, solve_hinf, solve_lqr,
};
use support::{imm_design, matrix, read_json, xorshift};

mod support;

/// `||A^T X + X A - X B R^-1 B^T X + Q||_F` relative to its terms, evaluated here
/// independently of the solver (`R = I`).
fn lqr_residual(a: MatRef<'_, f64>, b: MatRef<'_, f64>, q: MatRef<'_, f64>, x: &Mat<f64>) -> f64 {
    let s = b * b.transpose();
    let r = a.transpose() * x + x * a - x * &s * x + q;
    r.norm_l2() / (q.norm_l2() + 2.0 * (a.transpose() * x).norm_l2() + (x * &s * x).norm_l2())
}

/// The independent residual evaluation differs from the solver's compensated one by the
/// rounding floor of an `f64` evaluation, far below the acceptance bound.
const INDEPENDENT_RESIDUAL_TOL: f64 = 2.0 * RESIDUAL_TOL;

#[test]
fn fixed_size_up_to_eight_states_faer_beyond() {
    let mut next = xorshift(0x51ed_270b_27c6_f1a3);
    for n in [1, 4, 8, 9, 16, 40] {
        // Well conditioned: spectral radius about 1, about n / 4 inputs, Q = I.
        let m = (n / 4).max(2);
        let a = Mat::from_fn(n, n, |_, _| next() / (n as f64).sqrt());
        let b = Mat::from_fn(n, m, |_, _| next());
        let q = Mat::<f64>::identity(n, n);
        let r = Mat::<f64>::identity(m, m);
        let sol = solve_lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref())
            .unwrap_or_else(|e| panic!("n = {n}: {e}"));
        let want = if n <= 8 { Solver::Fixed } else { Solver::Faer };
        assert_eq!(sol.solver, want, "n = {n}");
        assert!(sol.fallback.is_none(), "n = {n}");
        assert!(sol.residual <= RESIDUAL_TOL, "n = {n}: {:e}", sol.residual);
        assert!(sol.max_re_closed_loop < 0.0 && sol.min_eig_x > 0.0, "n = {n}");
        assert_eq!(sol.closed_loop_eigenvalues.len(), n);
        let res = lqr_residual(a.as_ref(), b.as_ref(), q.as_ref(), &sol.x);
        assert!(res <= INDEPENDENT_RESIDUAL_TOL, "n = {n}: independent residual {res:e}");
    }
}

#[test]
fn bad_input_is_a_named_error() {
    let a = mat![[0.0, 1.0], [0.0, 0.0]];
    let b = mat![[0.0], [1.0]];
    let q = Mat::<f64>::identity(2, 2);
    let r = mat![[1.0]];
    let nan_a = mat![[f64::NAN, 1.0], [0.0, 0.0]];
    let e = solve_lqr(nan_a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).unwrap_err();
    assert_eq!(e, Error::NonFinite { which: Operand::A });
    let asym_q = mat![[1.0, 0.5], [0.0, 1.0]];
    let e = solve_lqr(a.as_ref(), b.as_ref(), asym_q.as_ref(), r.as_ref()).unwrap_err();
    assert!(matches!(e, Error::NotSymmetric { which: Operand::Q, .. }), "{e:?}");
    let e = solve_lqr(a.as_ref(), b.as_ref(), q.as_ref(), mat![[0.0]].as_ref()).unwrap_err();
    assert_eq!(e, Error::SingularR);
    let e = solve_lqr(a.as_ref(), mat![[1.0]].as_ref(), q.as_ref(), r.as_ref()).unwrap_err();
    assert!(matches!(e, Error::ColumnsMismatch { which: Operand::B, rows: 2, .. }), "{e:?}");
    let n = Mat::<f64>::identity(2, 2);
    let e = solve_hinf(a.as_ref(), b.as_ref(), q.as_ref(), 0.1, 0.0, n.as_ref()).unwrap_err();
    assert_eq!(e, Error::InvalidParameter { which: Parameter::Rho });
    let e = min_rho(a.as_ref(), b.as_ref(), q.as_ref(), 0.1, n.as_ref(), 1.0).unwrap_err();
    assert_eq!(e, Error::InvalidParameter { which: Parameter::Rtol });
    // An unstabilisable mode: both solvers refuse, the core's verdict and the faer path's.
    let e = solve_lqr(
        Mat::<f64>::identity(2, 2).as_ref(),
        mat![[1.0], [0.0]].as_ref(),
        q.as_ref(),
        r.as_ref(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::BothFailed { .. }), "{e:?}");
    assert!(std::error::Error::source(&e).is_some());
}

/// CAREX 2.5 at `eps = 0` has Hamiltonian eigenvalues `+-i`, each double: no stabilising
/// solution. The polishing's Newton corrections shrink by half per step and say so.
#[test]
fn double_imaginary_axis_root_is_refused_by_the_polishing() {
    let all = read_json("../../tests/data/riccati/carex_bb01ad.json");
    let e = all
        .as_array()
        .expect("a list")
        .iter()
        .find(|e| e["name"] == "carex2.5_eps0_n2")
        .expect("CAREX 2.5 at eps = 0");
    let (a, b, q, r) = (matrix(&e["A"]), matrix(&e["B"]), matrix(&e["Q"]), matrix(&e["R"]));
    let err = solve_lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).unwrap_err();
    let Error::SingularNewtonLimit { ratios, .. } = err else { panic!("{err:?}") };
    assert!(ratios.iter().all(|q| (q - 0.5).abs() <= 0.1), "{ratios:?}");
}

/// The IMM scaled design of docs/model.md section 6 (`rho* = 10.0`).
#[test]
fn imm_design_min_rho_brackets_the_critical_level() {
    let (a, b, q) = imm_design();
    let n = Mat::<f64>::identity(4, 4);
    let rtol = 1e-4;
    let br = min_rho(a.as_ref(), b.as_ref(), q.as_ref(), 0.1, n.as_ref(), rtol).expect("bracket");
    println!("rho* in ({}, {}]", br.lo, br.hi);
    assert!(9.9 < br.lo && br.lo < br.hi && br.hi < 10.5, "{br:?}");
    assert!(br.hi - br.lo <= rtol * br.hi);
    let sol = solve_hinf(a.as_ref(), b.as_ref(), q.as_ref(), 0.1, br.hi, n.as_ref()).expect("hi");
    assert!(sol.residual <= RESIDUAL_TOL && sol.min_eig_x >= 0.0);
    let e = solve_hinf(a.as_ref(), b.as_ref(), q.as_ref(), 0.1, br.lo, n.as_ref()).unwrap_err();
    println!("rho = lo: {e}");
}
