//! Instruction-count profile of the fixed-size Riccati solver (N = 4, the benchmark's IMM case).
//!
//! `scripts/profile_riccati.sh` runs this under callgrind (instructions per solve): `cold` = `riccati/n4_f64`'s call,
//! `warm` = `riccati/n4_f64_warm`'s call, `warm_default` = `riccati/n4_f64_warm_default`'s, `chord` = `riccati/n4_f64_warm_chord`'s, each repeated `reps` times (argument 2, default 1000);
//! `vd1` = one `closed_loop/vd1_every_tick` run.

use imm_control::core::riccati::{
    Options, RefineKind, Refiner, hinf_quadratic, lyapunov_unknowns, refine_care, solve_care,
};
use imm_control::core::{ImmParams, ImmServo, StateScaling};
use nalgebra::{SMatrix, SVector};
use std::hint::black_box;

fn imm(x: SVector<f64, 4>) -> (SMatrix<f64, 4, 4>, SMatrix<f64, 4, 1>) {
    let plant = ImmServo::new(ImmParams::<f64>::default()).expect("default parameters are valid");
    let lin = StateScaling::<f64, 4>::imm_default().scale_linearization(&plant.jacobian(&x));
    (lin.a, lin.b)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("cold");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let (a, b) = imm(SVector::from([51.87, 3.097e6, 0.05, 0.1]));
    let (a2, _) = imm(SVector::from([51.9, 3.098e6, 0.05005, 0.1001]));
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
    let s =
        hinf_quadratic(&b, 0.1, 15.0, &SMatrix::<f64, 4, 4>::identity()).expect("valid weights");
    let o = Options::default();
    // The options of `riccati/n4_f64_warm` (the controller's warm policy).
    let one_step = Options { max_refinement_steps: 1, ..o };
    let warm = Options { closed_loop_eigenvalues: false, ..one_step };
    let x_prev = solve_care(&a, &s, &q, &o).expect("the IMM design point is solvable").x;
    if mode == "vd1" {
        let run = imm_control::sim::simulate(imm_control::sim::SimConfig::nominal(
            "vd1",
            imm_control::core::reference::vd1(),
        ));
        println!("vd1: {:?}", run.map(|r| r.metrics.ticks));
        return;
    }
    let mut steps = 0u32;
    if mode == "chord" {
        // Alternating between the two operating points: every call refines a changed problem.
        let mut refiner = Refiner::<f64, 4, { lyapunov_unknowns(4) }>::new();
        refiner.refine(&a, &s, &q, &warm).expect("solvable");
        let (pts, mut chord) = ([a2, a], 0u32);
        for k in 0..reps {
            let sol = refiner.refine(black_box(&pts[k % 2]), black_box(&s), black_box(&q), &warm);
            steps += u32::from(sol.expect("solvable").diagnostics.refinement_steps);
            chord += u32::from(refiner.last_kind() == RefineKind::Chord);
        }
        println!("{mode}: {reps} solves, {steps} steps kept, {chord} chord-only");
        return;
    }
    for _ in 0..reps {
        let sol = match mode {
            "warm" => refine_care(black_box(&a2), black_box(&s), black_box(&q), &x_prev, &warm),
            "warm_default" => {
                refine_care(black_box(&a2), black_box(&s), black_box(&q), &x_prev, &o)
            }
            _ => solve_care(black_box(&a), black_box(&s), black_box(&q), &one_step),
        };
        steps += u32::from(sol.expect("solvable").diagnostics.refinement_steps);
    }
    println!("{mode}: {reps} solves, {steps} refinement steps kept");
}
