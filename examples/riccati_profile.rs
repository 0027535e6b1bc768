//! Instruction-count profile of the fixed-size Riccati solver (N = 4, the benchmark's IMM case).
//!
//! `scripts/profile_riccati.sh` runs this under callgrind (instructions per solve), each mode the
//! call of a benchmark id repeated `reps` times (argument 2, default 1000): `cold` =
//! `riccati/n4_f64`, `warm` = `riccati/n4_f64_warm` (the `Refiner` walking the stroke; it also
//! prints how many calls were chord-only, refreshed or cold), `warm_newton` =
//! `riccati/n4_f64_warm_newton`, `warm_default` = `riccati/n4_f64_warm_default`; `tick_every`
//! and `tick_warm` = `tick/every_tick_f64` and `tick/warm_f64` (controller ticks); `n8` =
//! `riccati/n8_f64` (its random `N = 8` LQR problem, default options); `min_rho` =
//! `riccati/min_rho_n4` (the bisection for `rho*` to rtol 1e-3, default options; its infeasible
//! `rho` are the solver's refusal paths, which the other modes do not reach); and `vd1` = one
//! `closed_loop/vd1_every_tick` run.

use imm_control::core::control::GainPolicy;
use imm_control::core::riccati::{Options, RefineKind, Refiner, min_rho, refine_care, solve_care};
use std::hint::black_box;

#[path = "../benches/support/imm_case.rs"]
mod imm_case;
use imm_case::{Walk, design, imm, stroke};
#[path = "../benches/support/n8_case.rs"]
mod n8_case;
#[path = "../benches/support/tick_case.rs"]
mod tick_case;
use n8_case::n8_problem;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("cold");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let (a, a2, s, q) = design();
    let o = Options::default();
    // The options of `riccati/n4_f64_warm` and `_warm_newton` (the controller's warm policy).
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
    if let Some(policy) = match mode {
        "tick_every" => Some(GainPolicy::EveryTick),
        "tick_warm" => Some(GainPolicy::Warm),
        _ => None,
    } {
        // The calls of `tick/every_tick_f64` and `tick/warm_f64`.
        let mut t = tick_case::tracker::<f64>(policy);
        let r = t.reference(&tick_case::sample());
        let mut k = 0u32;
        for _ in 0..reps {
            let x = tick_case::perturbed(&r.x, &mut k);
            black_box(t.update(black_box(&x), black_box(&r)));
        }
        println!("{mode}: {reps} ticks");
        return;
    }
    let mut steps = 0u32;
    if mode == "warm" {
        // The stroke of `riccati/n4_f64_warm`: 101 points one tick apart, walked there and back.
        let stroke = stroke();
        let mut refiner = Refiner::<f64, 4>::new();
        refiner.refine(&stroke[0], &s, &q, &warm).expect("solvable");
        let mut walk = Walk::default();
        let mut kinds = [0u32; 3];
        for _ in 0..reps {
            let at = walk.next(stroke.len());
            let sol = refiner.refine(black_box(&stroke[at]), black_box(&s), black_box(&q), &warm);
            steps += u32::from(sol.expect("solvable").diagnostics.refinement_steps);
            kinds[match refiner.last_kind() {
                RefineKind::Chord => 0,
                RefineKind::Refreshed => 1,
                RefineKind::Cold => 2,
            }] += 1;
        }
        let [chord, refreshed, cold] = kinds;
        println!(
            "{mode}: {reps} solves, {steps} steps kept; {chord} chord-only, {refreshed} refreshed, {cold} cold"
        );
        return;
    }
    if mode == "min_rho" {
        // The call of `riccati/min_rho_n4`: `S = hinf_quadratic(B, 0.1, rho, I)` bisected.
        let (_, b) = imm(imm_case::X0.into());
        let n = nalgebra::SMatrix::<f64, 4, 4>::identity();
        let mut hi = 0.0;
        for _ in 0..reps {
            let bracket = min_rho(black_box(&a), black_box(&b), black_box(&q), 0.1, &n, 1e-3, &o);
            hi = bracket.expect("the IMM design has a rho*").hi;
        }
        println!("{mode}: {reps} bisections, rho* <= {hi}");
        return;
    }
    if mode == "n8" {
        let (a8, s8, q8) = n8_problem();
        for _ in 0..reps {
            let sol = solve_care(black_box(&a8), black_box(&s8), black_box(&q8), &o);
            steps += u32::from(sol.expect("solvable").diagnostics.refinement_steps);
        }
        println!("{mode}: {reps} solves, {steps} refinement steps kept");
        return;
    }
    for _ in 0..reps {
        let sol = match mode {
            "warm_newton" => {
                refine_care(black_box(&a2), black_box(&s), black_box(&q), &x_prev, &warm)
            }
            "warm_default" => {
                refine_care(black_box(&a2), black_box(&s), black_box(&q), &x_prev, &o)
            }
            _ => solve_care(black_box(&a), black_box(&s), black_box(&q), &one_step),
        };
        steps += u32::from(sol.expect("solvable").diagnostics.refinement_steps);
    }
    println!("{mode}: {reps} solves, {steps} refinement steps kept");
}
