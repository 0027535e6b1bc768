//! Rough timing (`cargo test --profile bench --test riccati_timing -- --ignored --nocapture`);
//! the criterion benches are the reference numbers.

use imm_control::core::riccati::{Options, hinf_quadratic, refine_care, solve_care};
use imm_control::core::{ImmParams, ImmServo, StateScaling};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;
use std::time::Instant;

#[test]
#[ignore = "timing only"]
fn timing() {
    let plant = ImmServo::new(ImmParams::<f64>::default()).unwrap();
    let sc = StateScaling::<f64, 4>::imm_default();
    let l1 = sc.scale_linearization(&plant.jacobian(&SVector::from([51.87, 3.097e6, 0.05, 0.1])));
    let l2 =
        sc.scale_linearization(&plant.jacobian(&SVector::from([51.9, 3.098e6, 0.05005, 0.1001])));
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
    let s = hinf_quadratic(&l1.b, 0.1, 15.0, &SMatrix::<f64, 4, 4>::identity()).unwrap();
    for steps in [0u8, 1, 2] {
        let o = Options { max_refinement_steps: steps, ..Options::default() };
        let t = Instant::now();
        for _ in 0..20000 {
            black_box(solve_care(black_box(&l1.a), &s, &q, &o).unwrap());
        }
        let sol = solve_care(&l1.a, &s, &q, &o).unwrap();
        eprintln!(
            "cold steps<={steps}: {:.3} us, kept {}",
            t.elapsed().as_secs_f64() / 20000.0 * 1e6,
            sol.diagnostics.refinement_steps
        );
        let t = Instant::now();
        for _ in 0..20000 {
            black_box(refine_care(black_box(&l2.a), &s, &q, &sol.x, &o).unwrap());
        }
        let w = refine_care(&l2.a, &s, &q, &sol.x, &o).unwrap();
        eprintln!(
            "warm steps<={steps}: {:.3} us, kept {} rcond {}",
            t.elapsed().as_secs_f64() / 20000.0 * 1e6,
            w.diagnostics.refinement_steps,
            w.diagnostics.rcond_x1
        );
    }
}
