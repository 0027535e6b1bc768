//! Integration tests of the faer path of `imm_riccati` (`solve_care_dyn`): CAREX benchmarks,
//! scipy fixtures, random stabilisable systems (proptest), garbage input, and the IMM
//! H-infinity design.
//!
//! Data: `tests/data/carex_slicot_dat.json` (CAREX examples of the SLICOT BB01AD benchmark
//! collection with high-precision `X_ref`; provenance in `tests/data/README.md`) and
//! `tests/data/riccati_dyn_scipy.json` (written by `tests/data/gen_riccati_dyn.py`, see its
//! header).

use faer::{Mat, MatRef, mat};
use imm_riccati::{
    DynOptions, DynSolution, Error, SubspaceMethod, hinf_quadratic, lqr_quadratic, solve_care_dyn,
    solve_lyapunov_dyn,
};
use proptest::prelude::*;
use support::{imm_design, matrix, read_json, xorshift};

mod support;
use proptest::test_runner::FileFailurePersistence;

/// Loader for the CAREX JSON (serde_json is a dev-dependency, so the helper lives here).
mod carex {
    use super::support::{matrix, read_json};
    use faer::Mat;

    /// One CAREX example: `A^T X + X A - X G X + Q = 0`, `G = B R^-1 B^T`.
    pub struct Example {
        pub name: String,
        pub a: Mat<f64>,
        pub b: Mat<f64>,
        pub r: Mat<f64>,
        pub q: Mat<f64>,
        pub x_ref: Mat<f64>,
        /// Condition number stored with the data set.
        pub cond: f64,
    }

    pub fn load() -> Vec<Example> {
        read_json("tests/data/carex_slicot_dat.json")
            .as_array()
            .expect("top level is a list")
            .iter()
            .map(|e| Example {
                name: e["name"].as_str().expect("name").to_owned(),
                a: matrix(&e["A"]),
                b: matrix(&e["B"]),
                r: matrix(&e["R"]),
                q: matrix(&e["Q"]),
                x_ref: matrix(&e["X_ref"]),
                cond: e["cond"].as_f64().expect("cond"),
            })
            .collect()
    }

    pub fn get(name: &str) -> Example {
        load().into_iter().find(|e| e.name == name).expect("example present")
    }
}

fn rel_err(x: MatRef<'_, f64>, x_ref: MatRef<'_, f64>) -> f64 {
    (x - x_ref).norm_l2() / x_ref.norm_l2()
}

fn run_carex(name: &str, tol: f64) -> DynSolution {
    let e = carex::get(name);
    let s = lqr_quadratic(e.b.as_ref(), e.r.as_ref()).expect("S").s;
    let sol = solve_care_dyn(e.a.as_ref(), s.as_ref(), e.q.as_ref(), &DynOptions::default())
        .unwrap_or_else(|err| panic!("{name}: {err}"));
    let err = rel_err(sol.x.as_ref(), e.x_ref.as_ref());
    let unrefined = DynOptions { max_refinement_steps: 0, ..DynOptions::default() };
    let err0 = solve_care_dyn(e.a.as_ref(), s.as_ref(), e.q.as_ref(), &unrefined)
        .map(|s0| rel_err(s0.x.as_ref(), e.x_ref.as_ref()))
        .unwrap_or(f64::NAN);
    println!(
        "{name}: n={} cond={:.1e} forward error {err:.2e} (unrefined {err0:.2e}), rel residual \
         {:.1e}, steps {}, rcond(X1) {:.1e}, max Re cl {:.3e}",
        e.a.nrows(),
        e.cond,
        sol.diagnostics.rel_residual,
        sol.diagnostics.refinement_steps,
        sol.diagnostics.rcond_x1,
        sol.diagnostics.max_closed_loop_real
    );
    assert!(err <= tol, "{name}: forward error {err:e} > {tol:e}");
    assert!(sol.diagnostics.max_closed_loop_real < 0.0);
    // The default path is the sign function; the eigenvector method (its fallback) must meet
    // the same tolerance on its own.
    assert_eq!(sol.diagnostics.method, SubspaceMethod::SignFunction, "{name}");
    let eig_opts = DynOptions { sign_function: false, ..DynOptions::default() };
    let eig = solve_care_dyn(e.a.as_ref(), s.as_ref(), e.q.as_ref(), &eig_opts)
        .unwrap_or_else(|err| panic!("{name} (eigenvectors): {err}"));
    assert_eq!(eig.diagnostics.method, SubspaceMethod::Eigenvectors);
    let err_eig = rel_err(eig.x.as_ref(), e.x_ref.as_ref());
    println!(
        "{name}: eigenvector method forward error {err_eig:.2e}, steps {}, rcond(X1) {:.1e}",
        eig.diagnostics.refinement_steps, eig.diagnostics.rcond_x1
    );
    assert!(err_eig <= tol, "{name}: eigenvector forward error {err_eig:e} > {tol:e}");
    sol
}

// Tolerances: forward error of a backward-stable solver is about cond * eps; the CAREX `cond`
// field is the exact (Kronecker) condition number for 1.3-1.6 and a power-iteration estimate
// for 2.9. Each constant is the measured error rounded up by about one order of magnitude. The
// numbers are those of the default sign-function path; `run_carex` also checks the eigenvector
// method (its fallback) against the same tolerance (measured values in parentheses as "eig").

/// CAREX 1.3 (L-1011, n = 4, cond 2.0e1): measured 4.8e-16 (eig 1.0e-15; cond * eps = 4e-15).
const TOL_CAREX_1_3: f64 = 1e-14;
/// CAREX 1.4 (distillation column, n = 8, cond 5.2e1, indefinite Q and X): measured 4.9e-16
/// (eig 2.3e-15).
const TOL_CAREX_1_4: f64 = 1e-14;
/// CAREX 1.5 (ammonia reactor, n = 9, cond 9.4e2): measured 1.3e-15 (eig 1.2e-16; cond * eps =
/// 2e-13).
const TOL_CAREX_1_5: f64 = 1e-13;
/// CAREX 1.6 (J-100 jet engine, n = 30): ill-conditioned, cond 3.7e9, so the a-priori bound
/// cond * eps = 8e-7 would allow far more; measured 5.2e-17 after one Newton step (1.4e-14
/// unrefined; eig 3.2e-16; scipy 4.5e-15, SLICOT SB02MD 4.9e-12). The tolerance keeps 2-3 orders
/// of margin.
const TOL_CAREX_1_6: f64 = 1e-13;
/// CAREX 2.9 LQR (B-767 flutter, n = 55, cond ~5.3e12, cond * eps = 1e-3): measured 3.3e-17
/// (1.5e-14 unrefined; eig 2.0e-16; scipy 5.4e-15, SB02MD 3.4e-6).
const TOL_CAREX_2_9_LQR: f64 = 1e-13;
/// CAREX 2.9 Kalman (dual data, n = 55, cond ~2.4e11, cond * eps = 5e-5): measured 3.7e-13
/// (no refinement step accepted; eig 1.4e-12; scipy 1.2e-12, SB02MD 1.8e-7). X_ref itself moved
/// by 1.2e-12 in its last high-precision correction, so errors near 1e-12 are at the level of the
/// reference.
const TOL_CAREX_2_9_KALMAN: f64 = 1e-11;

#[test]
fn carex_1_3_n4() {
    run_carex("carex1.3_n4", TOL_CAREX_1_3);
}

#[test]
fn carex_1_4_n8() {
    run_carex("carex1.4_n8", TOL_CAREX_1_4);
}

#[test]
fn carex_1_5_n9() {
    run_carex("carex1.5_n9", TOL_CAREX_1_5);
}

#[test]
fn carex_1_6_n30() {
    run_carex("carex1.6_n30", TOL_CAREX_1_6);
}

#[test]
fn carex_2_9_lqr_n55() {
    run_carex("carex2.9_lqr_n55", TOL_CAREX_2_9_LQR);
}

#[test]
fn carex_2_9_kalman_n55() {
    run_carex("carex2.9_kalman_n55", TOL_CAREX_2_9_KALMAN);
}

/// Sign-function and eigenvector solutions of the same well-conditioned random problems agree to
/// this (relative, Frobenius; measured up to 4e-13); both are refined to the rounding level, so
/// they differ by about `cond * eps`.
const TOL_METHODS_AGREE: f64 = 1e-11;

#[test]
fn sign_function_and_eigenvectors_agree() {
    let mut next = xorshift(0x9e37_79b9_7f4a_7c15);
    let eig_opts = DynOptions { sign_function: false, ..DynOptions::default() };
    for n in [2, 5, 9, 16, 24, 40] {
        for _ in 0..3 {
            let a = Mat::from_fn(n, n, |_, _| next() / (n as f64).sqrt());
            // Well-conditioned: about n / 4 inputs and Q >= I.
            let m = (n / 4).max(2);
            let b = Mat::from_fn(n, m, |_, _| next());
            let c = Mat::from_fn(n, n, |_, _| next());
            let mut q = &c * c.transpose() / n as f64;
            for i in 0..n {
                q[(i, i)] += 1.0;
            }
            let s = lqr_quadratic(b.as_ref(), Mat::<f64>::identity(m, m).as_ref()).expect("S").s;
            let opts = DynOptions::default();
            let x1 = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &opts).expect("sign");
            let x2 = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &eig_opts).expect("eig");
            assert_eq!(x1.diagnostics.method, SubspaceMethod::SignFunction, "n = {n}");
            let err = rel_err(x1.x.as_ref(), x2.x.as_ref());
            println!("n = {n}: |X_sign - X_eig| / |X_eig| = {err:.1e}");
            assert!(err <= TOL_METHODS_AGREE, "n = {n}: {err:e}");
            let (m1, m2) = (x1.diagnostics.imag_axis_margin, x2.diagnostics.imag_axis_margin);
            assert!((m1 - m2).abs() <= 1e-6 * m2, "n = {n}: margins {m1:e} vs {m2:e}");
        }
    }
}

/// scipy fixtures are random, modestly conditioned problems; scipy's own relative residual
/// reaches 1e-12 on the n = 20 case, so agreement to 1e-9 is the independent check.
const TOL_SCIPY_AGREEMENT: f64 = 1e-9;

#[test]
fn agrees_with_scipy_fixtures() {
    let v = read_json("tests/data/riccati_dyn_scipy.json");
    let cases = v["cases"].as_array().expect("cases");
    assert!(cases.len() >= 10);
    for c in cases {
        let name = c["name"].as_str().expect("name");
        let a = matrix(&c["A"]);
        let s = matrix(&c["S"]);
        let q = matrix(&c["Q"]);
        let x_ref = matrix(&c["X"]);
        let sol = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let err = rel_err(sol.x.as_ref(), x_ref.as_ref());
        println!(
            "{name}: |X - X_scipy|/|X_scipy| = {err:.2e}, rel residual {:.1e}",
            sol.diagnostics.rel_residual
        );
        assert!(err < TOL_SCIPY_AGREEMENT, "{name}: {err:e}");
    }
}

/// Residual bound for random problems, re-checked with an independent (unsymmetrised,
/// differently associated) evaluation. Most draws reach 1e-16 .. 1e-13; ill-conditioned
/// single-input draws (n = 13, m = 1: ||X|| = 3e7, rcond(X1) = 2e-8) converge only linearly under
/// Newton and end near the solver's acceptance bound, where the two evaluations of the same
/// residual can differ by 20 % (8.8e-11 vs 1.05e-10 on one such draw). Twice the solver's own
/// bound covers that evaluation difference and nothing more.
const TOL_RANDOM_RESIDUAL: f64 = 2.0 * imm_riccati::RESIDUAL_TOL;

fn random_problem(n: usize, m: usize, vals: &[f64]) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let mut it = vals.iter().copied().cycle();
    let a = Mat::from_fn(n, n, |_, _| it.next().unwrap_or(0.0));
    let b = Mat::from_fn(n, m, |_, _| it.next().unwrap_or(0.0));
    let c = Mat::from_fn(n.div_ceil(2), n, |_, _| it.next().unwrap_or(0.0));
    let mut q = c.transpose() * &c;
    for i in 0..n {
        q[(i, i)] += 0.1;
    }
    let s = b.as_ref() * b.transpose();
    (a, s, q)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 96,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
            "tests/data/riccati_dyn.proptest-regressions",
        ))),
        ..ProptestConfig::default()
    })]

    /// Random (generically stabilisable) LQR problems, n = 1..20: either a named error or a
    /// verified solution whose residual is small and whose closed loop is stable; the residual
    /// and stability are re-checked here independently of the solver's own diagnostics.
    #[test]
    fn random_lqr_is_solved_or_refused(
        n in 1_usize..=20,
        m in 1_usize..=3,
        vals in proptest::collection::vec(-2.0_f64..2.0, 64..512),
    ) {
        let (a, s, q) = random_problem(n, m, &vals);
        match solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default()) {
            Ok(sol) => {
                let x = &sol.x;
                let r = a.transpose() * x + x * &a - x * &s * x + &q;
                let den = q.norm_l2() + 2.0 * (a.transpose() * x).norm_l2()
                    + (x * &s * x).norm_l2();
                let rel = r.norm_l2() / den;
                prop_assert!(
                    rel < TOL_RANDOM_RESIDUAL,
                    "rel {rel:e} diag {:?} |X| {:e}",
                    sol.diagnostics,
                    x.norm_l2()
                );
                let acl = &a - &s * x;
                let ev = acl.eigenvalues().map_err(|_| TestCaseError::fail("eig"))?;
                prop_assert!(ev.iter().all(|z| z.re < 0.0));
                prop_assert!(sol.diagnostics.min_eig_x > -1e-9 * x.norm_l2());
            }
            Err(e) => {
                // Refusals must be one of the documented numerical verdicts.
                prop_assert!(matches!(
                    e,
                    Error::ImaginaryAxisEigenvalue { .. }
                        | Error::WrongStableCount { .. }
                        | Error::X1Singular { .. }
                        | Error::NotStabilising { .. }
                        | Error::ResidualTooLarge { .. }
                ), "unexpected error {e}");
            }
        }
    }

    /// Arbitrary finite garbage never panics.
    #[test]
    fn arbitrary_input_never_panics(
        n in 1_usize..=6,
        vals in proptest::collection::vec(prop_oneof![
            -1e3_f64..1e3,
            Just(0.0),
            Just(1e300),
            Just(-1e300),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e-300),
        ], 8..128),
    ) {
        let mut it = vals.iter().copied().cycle();
        let a = Mat::from_fn(n, n, |_, _| it.next().unwrap_or(0.0));
        let s0 = Mat::from_fn(n, n, |_, _| it.next().unwrap_or(0.0));
        let s = &s0 + s0.transpose();
        let q0 = Mat::from_fn(n, n, |_, _| it.next().unwrap_or(0.0));
        let q = q0.transpose() * &q0;
        if let Ok(sol) = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default()) {
            prop_assert!(sol.diagnostics.max_closed_loop_real < 0.0);
            prop_assert!(sol.diagnostics.rel_residual <= 1e-10);
        }
    }
}

#[test]
fn garbage_inputs_are_named_errors() {
    let o = DynOptions::default();
    let good_a = mat![[0.0, 1.0], [0.0, 0.0]];
    let good_s = mat![[0.0, 0.0], [0.0, 1.0]];
    let good_q = mat![[1.0, 0.0], [0.0, 1.0]];
    let with = |v: f64| mat![[v, 1.0], [0.0, 0.0]];

    let e = solve_care_dyn(with(f64::NAN).as_ref(), good_s.as_ref(), good_q.as_ref(), &o);
    assert!(matches!(e, Err(Error::NonFinite { .. })), "{e:?}");
    let e = solve_care_dyn(good_a.as_ref(), good_s.as_ref(), with(f64::INFINITY).as_ref(), &o);
    assert!(matches!(e, Err(Error::NonFinite { .. })), "{e:?}");
    let e = solve_care_dyn(with(1e300).as_ref(), good_s.as_ref(), good_q.as_ref(), &o);
    assert!(matches!(e, Err(Error::MagnitudeOutOfRange { .. })), "{e:?}");

    // Zero matrices: every Hamiltonian eigenvalue is zero.
    let z = Mat::<f64>::zeros(3, 3);
    let e = solve_care_dyn(z.as_ref(), z.as_ref(), z.as_ref(), &o);
    assert!(matches!(e, Err(Error::ImaginaryAxisEigenvalue { .. })), "{e:?}");

    // Shapes.
    let e = solve_care_dyn(mat![[1.0, 2.0]].as_ref(), good_s.as_ref(), good_q.as_ref(), &o);
    assert!(matches!(e, Err(Error::NotSquare { .. })), "{e:?}");
    let e = solve_care_dyn(good_a.as_ref(), mat![[1.0]].as_ref(), good_q.as_ref(), &o);
    assert!(matches!(e, Err(Error::ShapeMismatch { .. })), "{e:?}");
    let e = solve_care_dyn(
        Mat::<f64>::zeros(0, 0).as_ref(),
        Mat::<f64>::zeros(0, 0).as_ref(),
        Mat::<f64>::zeros(0, 0).as_ref(),
        &o,
    );
    assert!(matches!(e, Err(Error::Empty)), "{e:?}");

    // Asymmetry.
    let e =
        solve_care_dyn(good_a.as_ref(), mat![[0.0, 1.0], [0.0, 1.0]].as_ref(), good_q.as_ref(), &o);
    assert!(matches!(e, Err(Error::NotSymmetric { .. })), "{e:?}");
    let e =
        solve_care_dyn(good_a.as_ref(), good_s.as_ref(), mat![[1.0, 0.5], [0.0, 1.0]].as_ref(), &o);
    assert!(matches!(e, Err(Error::NotSymmetric { .. })), "{e:?}");

    // Non-stabilisable: an unstable mode (eigenvalue 1) that B cannot reach.
    let a = mat![[1.0, 0.0], [0.0, -1.0]];
    let s = lqr_quadratic(mat![[0.0], [1.0]].as_ref(), mat![[1.0]].as_ref()).expect("S").s;
    let e = solve_care_dyn(a.as_ref(), s.as_ref(), good_q.as_ref(), &o);
    assert!(
        matches!(
            e,
            Err(Error::ImaginaryAxisEigenvalue { .. }
                | Error::WrongStableCount { .. }
                | Error::X1Singular { .. }
                | Error::NotStabilising { .. })
        ),
        "{e:?}"
    );
    // Uncontrollable and unobservable mode on the axis (A = 0 in that mode, Q = 0 there).
    let a = mat![[0.0, 0.0], [0.0, -1.0]];
    let q = mat![[0.0, 0.0], [0.0, 1.0]];
    let e = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &o);
    assert!(e.is_err(), "{e:?}");

    // Helpers.
    // An indefinite R is accepted (as scipy does), a singular one refused.
    let e = lqr_quadratic(mat![[1.0], [0.0]].as_ref(), mat![[-1.0]].as_ref());
    assert!(e.as_ref().is_ok_and(|t| !t.r_positive_definite), "{e:?}");
    let e = lqr_quadratic(mat![[1.0], [0.0]].as_ref(), mat![[0.0]].as_ref());
    assert!(matches!(e, Err(Error::SingularR)), "{e:?}");
    let e = lqr_quadratic(mat![[1.0], [0.0]].as_ref(), mat![[1.0, 0.0]].as_ref());
    assert!(matches!(e, Err(Error::NotSquare { .. })), "{e:?}");
    let e = lqr_quadratic(mat![[1.0], [0.0]].as_ref(), mat![[f64::NAN]].as_ref());
    assert!(matches!(e, Err(Error::NonFinite { .. })), "{e:?}");
    let e = hinf_quadratic(mat![[1.0], [0.0]].as_ref(), 0.0, 1.0, mat![[1.0]].as_ref());
    assert!(matches!(e, Err(Error::ShapeMismatch { .. } | Error::InvalidParameter { .. })));
    let e = hinf_quadratic(
        mat![[1.0], [0.0]].as_ref(),
        0.1,
        f64::NAN,
        Mat::<f64>::identity(2, 2).as_ref(),
    );
    assert!(matches!(e, Err(Error::InvalidParameter { .. })), "{e:?}");
}

/// The IMM design with `S` of eq. (25) at `rho`.
fn imm_problem(rho: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>, Mat<f64>) {
    let (a, b, q) = imm_design();
    let s = hinf_quadratic(b.as_ref(), 0.1, rho, Mat::<f64>::identity(4, 4).as_ref()).expect("S");
    (a, b, s, q)
}

/// Pole tolerance: the documented poles are given to three significant digits.
const POLE_RTOL: f64 = 5e-3;
/// The slow pole is documented as "-0.1"; the computed value is -0.133 (one significant digit).
const SLOW_POLE_ABS_TOL: f64 = 0.05;

#[test]
fn imm_design_closed_loop_poles() {
    let (a, b, s, q) = imm_problem(15.0);
    let sol = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default())
        .expect("IMM design solves");
    let d = &sol.diagnostics;
    println!(
        "IMM rho=15: rel residual {:.1e}, min eig X {:.3e}, max Re eig(A - S X) {:.3e}",
        d.rel_residual, d.min_eig_x, d.max_closed_loop_real
    );
    assert!(d.rel_residual < 1e-13);
    assert!(d.min_eig_x > 0.0);
    // Control law u = -K E with K = (1/r) B^T X (r = 0.1): poles of A - B K.
    let k = (1.0 / 0.1) * (b.transpose() * &sol.x);
    let acl = &a - &b * &k;
    let mut ev = acl.eigenvalues().expect("eig");
    ev.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
    println!("IMM poles {ev:?}, K = {k:?}");
    let close = |z: faer::c64, re: f64, im: f64| {
        ((z.re - re).powi(2) + (z.im - im).powi(2)).sqrt() <= POLE_RTOL * (re * re + im * im).sqrt()
    };
    assert!(close(ev[0], -747.0, 0.0), "{:?}", ev[0]);
    assert!(close(ev[1], -232.0, -913.0), "{:?}", ev[1]);
    assert!(close(ev[2], -232.0, 913.0), "{:?}", ev[2]);
    assert!((ev[3].re + 0.1).abs() < SLOW_POLE_ABS_TOL && ev[3].im == 0.0, "{:?}", ev[3]);
}

#[test]
fn imm_hinf_below_critical_rho_is_refused() {
    // rho* = 10.0 (docs/model.md section 6).
    for rho in [9.9, 9.0, 5.0, 1.0, 0.1] {
        let (a, _, s, q) = imm_problem(rho);
        let e = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default());
        assert!(e.is_err(), "rho = {rho}: {:?}", e.map(|s| s.diagnostics));
        println!("rho = {rho}: {}", e.err().map(|e| e.to_string()).unwrap_or_default());
    }
    // Just above the critical value a solution still exists.
    let (a, _, s, q) = imm_problem(10.5);
    assert!(solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default()).is_ok());
}

/// Large `n`: the refinement's Bartels-Stewart Lyapunov solver (used for every `n`) keeps a
/// deterministic, well-conditioned n = 70 problem (stable diagonally dominant A, two inputs)
/// at a round-off-level residual (bound 1e-13), and the public Lyapunov solver has a
/// round-off-level residual on the closed loop (bound `LYAP_RESIDUAL_TOL`).
#[test]
fn large_n_refines_with_bartels_stewart() {
    /// `||F^T D + D F - C|| <= tol (2 ||F|| ||D|| + ||C||)`: backward stability of
    /// Bartels-Stewart, `O(n eps)` with n = 70.
    const LYAP_RESIDUAL_TOL: f64 = 1e-13;
    let n = 70;
    let mut next = xorshift(0x2545_f491_4f6c_dd1d);
    // Diagonal in [-2, -1], off-diagonal noise 0.05: well conditioned (with diagonal entries
    // near zero, ||X|| reached 4e5 and scipy's own relative residual was 7e-11).
    let a = Mat::from_fn(n, n, |i, j| if i == j { -1.5 + 0.5 * next() } else { 0.05 * next() });
    let b = Mat::from_fn(n, 2, |_, _| next());
    let s = lqr_quadratic(b.as_ref(), Mat::<f64>::identity(2, 2).as_ref()).expect("S").s;
    let q = Mat::<f64>::identity(n, n);
    let sol =
        solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default()).expect("solves");
    println!(
        "n = {n}: rel residual {:.1e} (unrefined {:.1e}), steps {}",
        sol.diagnostics.rel_residual,
        sol.diagnostics.rel_residual_unrefined,
        sol.diagnostics.refinement_steps
    );
    assert!(sol.diagnostics.rel_residual < 1e-13);
    assert!(sol.diagnostics.max_closed_loop_real < 0.0);
    let f = &a - &s * &sol.x;
    let c = Mat::from_fn(n, n, |i, j| 1.0 / (1.0 + i as f64 + j as f64));
    let d = solve_lyapunov_dyn(f.as_ref(), c.as_ref()).expect("Lyapunov solves");
    let res = f.transpose() * &d + &d * &f - &c;
    let scale = 2.0 * f.norm_l2() * d.norm_l2() + c.norm_l2();
    assert!(res.norm_l2() <= LYAP_RESIDUAL_TOL * scale, "{:e}", res.norm_l2() / scale);
}

/// Relative error allowed for a Lyapunov solution whose balanced form is well conditioned:
/// `F0` below has `sep(F0^T, -F0)` near 1, so a backward-stable balanced solve is accurate to a
/// few hundred `eps`; the margin covers the `n = 12` accumulation.
const BALANCED_LYAP_TOL: f64 = 1e-11;

#[test]
fn badly_scaled_lyapunov_is_solved_in_balanced_coordinates() {
    // F = T^-1 F0 T with T = diag(2^(-4k)): ||F|| ~ 2^44 ||F0|| with the eigenvalues of F0,
    // the shape of CAREX 4.4's closed loop (||A - S X||_F = 3e11, eigenvalues below 100). The
    // solution of F^T D + D F = C is D = T D0 T, with F0^T D0 + D0 F0 = T^-1 C T^-1. Without
    // the balancing (`lyapunov_schur(&real_schur(F), C)`) the error below is 7e6.
    let n = 12;
    let mut next = xorshift(0x5eed_1234);
    let f0 = Mat::from_fn(n, n, |i, j| if i == j { -2.0 - next().abs() } else { 0.3 * next() });
    let d0 = {
        let g = Mat::from_fn(n, n, |_, _| next());
        &g * g.transpose() + Mat::<f64>::identity(n, n)
    };
    let t: Vec<f64> = (0..n).map(|k| 2.0_f64.powi(-4 * k as i32)).collect();
    let f = Mat::from_fn(n, n, |i, j| f0[(i, j)] * t[j] / t[i]);
    let c0 = f0.transpose() * &d0 + &d0 * &f0;
    let c = Mat::from_fn(n, n, |i, j| t[i] * c0[(i, j)] * t[j]);
    let d = solve_lyapunov_dyn(f.as_ref(), c.as_ref()).expect("Lyapunov solves");
    // Compare in the balanced coordinates, where every entry of D0 counts alike.
    let back = Mat::from_fn(n, n, |i, j| d[(i, j)] / (t[i] * t[j]));
    let err = rel_err(back.as_ref(), d0.as_ref());
    println!("||F||_F = {:.1e}: relative error of T^-1 D T^-1 {err:.1e}", f.norm_l2());
    assert!(err <= BALANCED_LYAP_TOL, "{err:e}");
}

/// CAREX 4.4 (Kenney/Laub/Wette: a chain of masses, springs and dampers; cond 7.5e11 at l = 8,
/// 9.4e12 at l = 16, 2.0e13 at l = 32, cond * eps up to 4e-3): measured forward errors 1.3e-13,
/// 1.1e-13 and 3.0e-13 after 3, 2 and 2 Newton steps from unrefined residuals 1.6e-8, 1.5e-6
/// and 6.4e-7 (scipy's errors 2.0e-7, 5.9e-6, 3.1e-6). Without the balancing of the closed loop
/// for the Lyapunov solves no step is accepted at l = 16 and 32 (`ResidualTooLarge`).
const TOL_CAREX_4_4: f64 = 1e-11;

#[test]
fn carex_4_4_refines_through_its_non_normal_closed_loop() {
    // From the BB01AD collection written by tests/data/riccati/gen_carex_bb01ad.py (the
    // repository's fixture, see its header).
    let all = read_json("../../tests/data/riccati/carex_bb01ad.json");
    let mut seen = 0;
    for e in all.as_array().expect("a list") {
        if e["carex_id"] != "4.4" {
            continue;
        }
        let name = e["name"].as_str().expect("name");
        let (a, b, r, q) = (matrix(&e["A"]), matrix(&e["B"]), matrix(&e["R"]), matrix(&e["Q"]));
        let x_ref = matrix(&e["X_ref"]);
        let s = lqr_quadratic(b.as_ref(), r.as_ref()).expect("S").s;
        let sol = solve_care_dyn(a.as_ref(), s.as_ref(), q.as_ref(), &DynOptions::default())
            .unwrap_or_else(|err| panic!("{name}: {err}"));
        let err = rel_err(sol.x.as_ref(), x_ref.as_ref());
        println!(
            "{name}: forward error {err:.2e}, residual {:.1e} (unrefined {:.1e}), steps {}",
            sol.diagnostics.rel_residual,
            sol.diagnostics.rel_residual_unrefined,
            sol.diagnostics.refinement_steps
        );
        assert!(err <= TOL_CAREX_4_4, "{name}: forward error {err:e}");
        seen += 1;
    }
    assert_eq!(seen, 3);
}
