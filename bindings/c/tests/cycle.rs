//! The injection cycle through the C API (`imm_init_cycle`, `imm_init_cycle_stored`,
//! `imm_tick`, `imm_injection_plant_rest_state` / `_step`) against the Rust f64 path of the
//! Rust firmware's cycle scenario (`examples/firmware/src/cycle.rs`, rebuilt here from
//! imm-core: the plate cycle of `imm_cycle_config_default`, the default axis with `FL = 0`,
//! `ConstrainedDesign::with_period(0.5 ms)` with `reanchor_position = false` for the fill,
//! `CycleController20::new`, `InjectionPlant` from rest at `y = 0` stepped by
//! `rk4_substeps(plant, x, u, ts, 5)`, the axis states measured exactly, until `Phase::Done`).
//! The metric is cycle.rs's fill velocity RMSE over stroke (`v - v_profile(y)`).

mod common;

use imm_control_c::*;
use imm_core::control::{
    ConstrainedDesign, ConstrainedTracker20, CycleController20, CycleDesign, DEFAULT_HOLD_Q,
    DEFAULT_HOLD_R, DEFAULT_STROKE_DELTA, HoldDesign, Phase, PressureLoop, SwitchoverDesign,
};
use imm_core::{
    ImmParams, ImmServo, InjectionPlant, MeltModel, ProcessParams, Stage, VelocityProfile,
    rk4_substeps,
};
use nalgebra::{SVector, Vector1};
use std::ffi::c_void;
use std::ptr;

/// Relative agreement of the C API's fill RMSE with the Rust f64 path: both run the same f64
/// operations (the C API's controller is imm-core's), so they agree to rounding of the
/// summation at most (issue 22 asks for 1e-9).
const RMSE_REL_TOL: f64 = 1e-9;
/// Longest run \[ticks\] (3 s at 0.5 ms, the firmware's `CYCLE_TIME`).
const MAX_TICKS: u32 = 6000;
const TS: f64 = 5e-4;

fn axis() -> ImmServo<f64> {
    ImmServo::new(ImmParams { fl: 0.0, ..ImmParams::default() }).unwrap()
}

fn fill_design() -> ConstrainedDesign<f64> {
    ConstrainedDesign { reanchor_position: false, ..ConstrainedDesign::with_period(TS) }
}

fn profile() -> VelocityProfile<f64> {
    let st = [Stage { velocity: 0.06, stroke: 0.040 }, Stage { velocity: 0.03, stroke: 0.025 }];
    VelocityProfile::multi_stage(&st, 0.03, false).unwrap()
}

/// The Rust firmware's cycle in f64, designed by `CycleController20::new`.
fn rust_cycle() -> CycleController20<f64> {
    let design = CycleDesign {
        fill: fill_design(),
        process: ProcessParams::default(),
        switchover: SwitchoverDesign { stroke: Some(0.062), pressure: None, time: None },
        hold: HoldDesign::new(&[(3.0e6, 0.5)], 0.03).unwrap(),
        stroke_delta: DEFAULT_STROKE_DELTA,
    };
    CycleController20::new(axis(), profile(), design).unwrap()
}

fn plant() -> InjectionPlant<f64> {
    InjectionPlant::new(axis(), MeltModel::new(ProcessParams::default(), 0.084).unwrap())
}

/// One run: the commands and phases of every tick and the fill RMSE over stroke.
#[derive(Debug, PartialEq)]
struct Run {
    u: Vec<u64>,
    phase: Vec<u32>,
    rmse_v: f64,
    switchover_tick: Option<usize>,
}

fn metrics(u: Vec<u64>, phase: Vec<u32>, ev: &[f64]) -> Run {
    let switchover_tick = phase.iter().position(|&p| p != IMM_PHASE_FILL);
    let rmse_v = (ev.iter().map(|e| e * e).sum::<f64>() / ev.len() as f64).sqrt();
    Run { u, phase, rmse_v, switchover_tick }
}

fn run_rust(mut c: CycleController20<f64>) -> Run {
    let plant = plant();
    let prof = profile();
    let mut x = plant.rest_state(0.0);
    let (mut u, mut phase, mut ev) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..MAX_TICKS {
        let t = TS * f64::from(k as f32);
        let o = c.update(&SVector::<f64, 4>::new(x[0], x[1], x[2], x[3]), t);
        u.push(o.u.to_bits());
        let p = match o.phase {
            Phase::Fill => IMM_PHASE_FILL,
            Phase::Hold => IMM_PHASE_HOLD,
            Phase::Done => IMM_PHASE_DONE,
        };
        phase.push(p);
        if p == IMM_PHASE_FILL {
            ev.push(x[3] - prof.sample(prof.time_at_stroke(x[2])).y[1]);
        }
        if p == IMM_PHASE_DONE {
            break;
        }
        x = rk4_substeps(&plant, &x, &Vector1::new(o.u), TS, 5);
    }
    metrics(u, phase, &ev)
}

struct Mem(Vec<u128>);

impl Mem {
    fn new() -> Self {
        Self(vec![0; imm_controller_size().div_ceil(16)])
    }
    fn ptr(&mut self) -> *mut c_void {
        self.0.as_mut_ptr().cast()
    }
}

fn configs() -> (ImmConfig, ImmCycleConfig) {
    let mut cfg = std::mem::MaybeUninit::uninit();
    let mut cc = std::mem::MaybeUninit::uninit();
    // SAFETY: valid pointers; IMM_OK means they were written.
    unsafe {
        assert_eq!(imm_config_default(cfg.as_mut_ptr()), ImmStatus::IMM_OK);
        assert_eq!(imm_cycle_config_default(cc.as_mut_ptr()), ImmStatus::IMM_OK);
        let mut cfg = cfg.assume_init();
        cfg.design = IMM_DESIGN_CYCLE;
        cfg.plant.fl = 0.0;
        (cfg, cc.assume_init())
    }
}

/// The cycle through the C API from the initialised `mem`.
fn run_c(mem: *mut c_void, cfg: &ImmConfig, cc: &ImmCycleConfig) -> Run {
    let prof = profile();
    let mut x = [0.0; 6];
    assert_eq!(imm_injection_plant_state_len(), 6);
    // SAFETY: valid pointers, 6 states.
    let s = unsafe { imm_injection_plant_rest_state(cfg, cc, 0.0, x.as_mut_ptr(), 6) };
    assert_eq!(s, ImmStatus::IMM_OK);
    let (mut u, mut phase, mut ev) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..MAX_TICKS {
        let t = cfg.ts * f64::from(k as f32);
        let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
        // SAFETY: `mem` initialised by the caller; `x` has at least 4 values.
        let o = unsafe {
            assert_eq!(imm_tick(mem, x.as_ptr(), t, out.as_mut_ptr()), ImmStatus::IMM_OK);
            out.assume_init()
        };
        u.push(o.u.to_bits());
        phase.push(o.phase);
        if o.phase == IMM_PHASE_FILL {
            ev.push(x[3] - prof.sample(prof.time_at_stroke(x[2])).y[1]);
        }
        if o.phase == IMM_PHASE_DONE {
            break;
        }
        // SAFETY: valid pointers, 6 states.
        let s =
            unsafe { imm_injection_plant_step(cfg, cc, x.as_mut_ptr(), 6, o.u, cfg.ts / 5.0, 5) };
        assert_eq!(s, ImmStatus::IMM_OK);
    }
    metrics(u, phase, &ev)
}

/// The stored form of the firmware's cycle design (build.rs's `cycle::design_f64`: the fill
/// tracker and `PressureLoop::new` with the default hold weights), in f64.
fn stored_cycle() -> ImmCycleDesign {
    let fill = ConstrainedTracker20::new(axis(), fill_design()).unwrap();
    let base = fill_design().estimating.base;
    let hold =
        PressureLoop::new(axis(), DEFAULT_HOLD_Q, DEFAULT_HOLD_R, TS, base.u_min, base.u_max)
            .unwrap();
    ImmCycleDesign { fill: common::stored(&fill), hold_gain: hold.gain() }
}

#[test]
fn c_api_cycle_matches_the_rust_f64_cycle() {
    let rust = run_rust(rust_cycle());
    let (cfg, cc) = configs();
    let mut mem = Mem::new();
    let mut bad = -1;
    // SAFETY: `mem` has imm_controller_size() bytes aligned to 16; valid pointers.
    let s = unsafe { imm_init_cycle(mem.ptr(), imm_controller_size(), &cfg, &cc, &mut bad) };
    assert_eq!((s, bad), (ImmStatus::IMM_OK, 0));
    let on_target = run_c(mem.ptr(), &cfg, &cc);
    let d = stored_cycle();
    // SAFETY: as above.
    let s =
        unsafe { imm_init_cycle_stored(mem.ptr(), imm_controller_size(), &cfg, &cc, &d, &mut bad) };
    assert_eq!((s, bad), (ImmStatus::IMM_OK, 0));
    let stored = run_c(mem.ptr(), &cfg, &cc);
    let sw = rust.switchover_tick.expect("switchover");
    println!(
        "cycle: Rust f64 rmse_v {:e} over {} ticks (switchover at tick {sw}), C API on-target \
         design {:e}, stored {:e}",
        rust.rmse_v,
        rust.u.len(),
        on_target.rmse_v,
        stored.rmse_v
    );
    assert_eq!(*rust.phase.last().unwrap(), IMM_PHASE_DONE);
    for (name, c) in [("on-target design", &on_target), ("stored design", &stored)] {
        assert_eq!(c.phase, rust.phase, "{name}");
        let rel = (c.rmse_v - rust.rmse_v).abs() / rust.rmse_v;
        assert!(rel <= RMSE_REL_TOL, "{name}: {:e} vs {:e}", c.rmse_v, rust.rmse_v);
        let differ = c.u.iter().zip(&rust.u).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "{name}: commands differing in any bit");
    }
    // reset: the same cycle again
    // SAFETY: initialised above.
    assert_eq!(unsafe { imm_reset(mem.ptr()) }, ImmStatus::IMM_OK);
    assert_eq!(run_c(mem.ptr(), &cfg, &cc), stored);
}

/// A bad cycle field or stored cycle constant is named.
#[test]
fn cycle_fields_are_named() {
    type Edit = fn(&mut ImmConfig, &mut ImmCycleConfig, &mut ImmCycleDesign);
    let cases: [(Edit, ImmField); 11] = [
        (|_, c, _| c.process.beta_m = f64::NAN, ImmField::IMM_FIELD_CYCLE_BETA_M),
        (|_, c, _| c.process.knee = 1.5, ImmField::IMM_FIELD_CYCLE_KNEE),
        (|_, c, _| c.n_stages = 0, ImmField::IMM_FIELD_CYCLE_N_STAGES),
        (|_, c, _| c.stages[1].velocity = -1.0, ImmField::IMM_FIELD_CYCLE_STAGES),
        (|_, c, _| c.switchover_stroke = 0.0, ImmField::IMM_FIELD_CYCLE_SWITCHOVER),
        (|_, c, _| c.switchover_time = f64::NAN, ImmField::IMM_FIELD_CYCLE_SWITCHOVER),
        (|_, c, _| c.n_hold = 9, ImmField::IMM_FIELD_CYCLE_N_HOLD),
        (|_, c, _| c.hold_blend = 0.0, ImmField::IMM_FIELD_CYCLE_HOLD_BLEND),
        (|_, c, _| c.stroke_delta = -1.0, ImmField::IMM_FIELD_CYCLE_STROKE_DELTA),
        (|_, _, d| d.hold_gain[1] = f64::INFINITY, ImmField::IMM_FIELD_CYCLE_HOLD_GAIN),
        (|_, _, d| d.fill.k[0][0] = f64::NAN, ImmField::IMM_FIELD_ROBUST_K),
    ];
    let mut mem = Mem::new();
    for (edit, field) in cases {
        let (mut cfg, mut cc) = configs();
        let mut d = stored_cycle();
        edit(&mut cfg, &mut cc, &mut d);
        let mut bad = -1;
        let n = imm_controller_size();
        // SAFETY: valid pointers and memory.
        let s = unsafe { imm_init_cycle_stored(mem.ptr(), n, &cfg, &cc, &d, &mut bad) };
        assert_eq!((s, bad), (ImmStatus::IMM_INVALID_FIELD, field as i32), "{field:?}");
        if field != ImmField::IMM_FIELD_CYCLE_HOLD_GAIN && field != ImmField::IMM_FIELD_ROBUST_K {
            // SAFETY: as above.
            let s = unsafe { imm_init_cycle(mem.ptr(), n, &cfg, &cc, &mut bad) };
            assert_eq!((s, bad), (ImmStatus::IMM_INVALID_FIELD, field as i32), "{field:?}");
        }
    }
    // imm_init does not make a cycle; the cycle initialisers need IMM_DESIGN_CYCLE
    let (mut cfg, cc) = configs();
    let mut bad = -1;
    // SAFETY: as above.
    unsafe {
        let s = imm_init(mem.ptr(), imm_controller_size(), &cfg, &mut bad);
        assert_eq!((s, bad), (ImmStatus::IMM_INVALID_FIELD, ImmField::IMM_FIELD_DESIGN as i32));
        cfg.design = IMM_DESIGN_ROBUST;
        let s = imm_init_cycle(mem.ptr(), imm_controller_size(), &cfg, &cc, &mut bad);
        assert_eq!((s, bad), (ImmStatus::IMM_INVALID_FIELD, ImmField::IMM_FIELD_DESIGN as i32));
        assert_eq!(
            imm_init_cycle(mem.ptr(), imm_controller_size(), &cfg, ptr::null(), &mut bad),
            ImmStatus::IMM_NULL_POINTER
        );
    }
}
