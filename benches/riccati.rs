//! Criterion benchmarks of the fixed-size Riccati solver.
//!
//! - `riccati/n4_f64`: cold, one refinement step (the configuration issue 3 sets the target for);
//!   `riccati/n4_f64_default`: cold, default options (up to 2 guarded Newton steps);
//!   `riccati/n4_f32`, `riccati/n8_f64` (a random stabilisable LQR problem).
//! - `riccati/n4_f64_warm`: the warm start the controller's warm policy runs, a `Refiner`
//!   (refinement from the previous call's X with the kept Lyapunov operator: chord steps, a
//!   refresh when they slow down), walking a stroke there and back in steps of one control
//!   tick (101 operating points 0.5 ms apart at 100 mm/s), so that every call refines the
//!   previous tick's X for a changed problem; the controller's warm options (the closed loop
//!   proven Hurwitz by the Lyapunov certificate, its eigenvalues not computed).
//! - `riccati/n4_f64_warm_newton`: the stateless `refine_care` from the solution at the
//!   neighbouring operating point with the same options (one Newton step: a new Lyapunov
//!   factorisation per call); `riccati/n4_f64_warm_default`: the same with default options (up
//!   to two Newton steps and the closed-loop eigenvalues).
//! - `riccati/min_rho_n4`: bisection to rtol 1e-3.
//!
//! All on the scaled IMM design of docs/model.md section 6 except n8.

use criterion::{Criterion, criterion_group, criterion_main};
use imm_control::core::riccati::{Options, Refiner, min_rho, refine_care, solve_care};
use nalgebra::SMatrix;
use std::hint::black_box;

#[path = "support/imm_case.rs"]
mod imm_case;
use imm_case::{Walk, design, imm, stroke};
#[path = "support/n8_case.rs"]
mod n8_case;
use n8_case::n8_problem;

fn bench(c: &mut Criterion) {
    let (a, a2, s, q) = design();
    let (_, b) = imm(imm_case::X0.into());
    let n = SMatrix::<f64, 4, 4>::identity();
    let o = Options::default();
    let one_step = Options { max_refinement_steps: 1, ..Options::default() };
    let mut g = c.benchmark_group("riccati");
    g.bench_function("n4_f64", |bch| {
        bch.iter(|| solve_care(black_box(&a), black_box(&s), black_box(&q), &one_step))
    });
    g.bench_function("n4_f64_default", |bch| {
        bch.iter(|| solve_care(black_box(&a), black_box(&s), black_box(&q), &o))
    });
    let (a32, s32, q32) = (a.cast::<f32>(), s.cast::<f32>(), q.cast::<f32>());
    let o32 = Options::<f32>::default();
    g.bench_function("n4_f32", |bch| {
        bch.iter(|| solve_care(black_box(&a32), black_box(&s32), black_box(&q32), &o32))
    });
    let (a8, s8, q8) = n8_problem();
    assert!(solve_care(&a8, &s8, &q8, &o).is_ok());
    g.bench_function("n8_f64", |bch| {
        bch.iter(|| solve_care(black_box(&a8), black_box(&s8), black_box(&q8), &o))
    });
    let x_prev = solve_care(&a, &s, &q, &o).unwrap().x;
    assert!(refine_care(&a2, &s, &q, &x_prev, &o).is_ok());
    let warm = Options { closed_loop_eigenvalues: false, ..one_step };
    let sol = refine_care(&a2, &s, &q, &x_prev, &warm).unwrap();
    assert_eq!(sol.diagnostics.rcond_x1, 1.0, "the warm start fell back to a cold solve");
    g.bench_function("n4_f64_warm_newton", |bch| {
        bch.iter(|| {
            refine_care(black_box(&a2), black_box(&s), black_box(&q), black_box(&x_prev), &warm)
        })
    });
    g.bench_function("n4_f64_warm_default", |bch| {
        bch.iter(|| {
            refine_care(black_box(&a2), black_box(&s), black_box(&q), black_box(&x_prev), &o)
        })
    });
    let stroke = stroke();
    let mut refiner = Refiner::<f64, 4>::new();
    refiner.refine(&stroke[0], &s, &q, &warm).unwrap();
    let mut walk = Walk::default();
    g.bench_function("n4_f64_warm", |bch| {
        bch.iter(|| {
            let a = &stroke[walk.next(stroke.len())];
            refiner.refine(black_box(a), black_box(&s), black_box(&q), &warm)
        })
    });
    g.bench_function("min_rho_n4", |bch| {
        bch.iter(|| min_rho(black_box(&a), black_box(&b), black_box(&q), 0.1, &n, 1e-3, &o))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
