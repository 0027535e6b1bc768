//! The cargo features `paper`, `robust`, `robust-design`, `cycle` select the designs: a design
//! compiled in initialises, one left out is `IMM_INVALID_FIELD` with `IMM_FIELD_DESIGN`; the
//! gain law is always there; `robust` alone loads the robust design from constants
//! (`imm_init_robust_stored`) and `imm_init` does not design it. Run with the feature sets of
//! the README's size table, e.g.
//! `cargo test -p imm-control-c --no-default-features --features robust --test features`.

mod common;

use imm_control_c::*;
use std::ptr;

fn expect(compiled: bool, st: ImmStatus, bad: i32, what: &str) {
    if compiled {
        assert_eq!((st, bad), (ImmStatus::IMM_OK, 0), "{what}");
    } else {
        let want = (ImmStatus::IMM_INVALID_FIELD, ImmField::IMM_FIELD_DESIGN as i32);
        assert_eq!((st, bad), want, "{what}");
    }
}

#[test]
fn designs_follow_the_features() {
    let mut mem = vec![0u128; imm_controller_size().div_ceil(16)];
    let m = mem.as_mut_ptr().cast();
    let n = imm_controller_size();
    let mut cfg = std::mem::MaybeUninit::uninit();
    let mut cc = std::mem::MaybeUninit::uninit();
    // SAFETY: valid pointers; IMM_OK means they were written.
    let (mut cfg, cc): (ImmConfig, ImmCycleConfig) = unsafe {
        assert_eq!(imm_config_default(cfg.as_mut_ptr()), ImmStatus::IMM_OK);
        assert_eq!(imm_cycle_config_default(cc.as_mut_ptr()), ImmStatus::IMM_OK);
        (cfg.assume_init(), cc.assume_init())
    };
    let mut bad = -1;
    for (design, compiled) in [
        (IMM_DESIGN_GAIN, true),
        (IMM_DESIGN_PAPER_EVERY_TICK, cfg!(feature = "paper")),
        (IMM_DESIGN_PAPER_WARM, cfg!(feature = "paper")),
        (IMM_DESIGN_PAPER_FROZEN, cfg!(feature = "paper")),
        (IMM_DESIGN_ROBUST, cfg!(feature = "robust-design")),
    ] {
        cfg.design = design;
        // SAFETY: `m` has `n` bytes aligned to 16; valid pointers.
        let st = unsafe { imm_init(m, n, &cfg, &mut bad) };
        expect(compiled, st, bad, &format!("design {design}"));
    }
    cfg.design = IMM_DESIGN_CYCLE;
    cfg.plant.fl = 0.0;
    // SAFETY: as above.
    let st = unsafe { imm_init_cycle(m, n, &cfg, &cc, &mut bad) };
    expect(cfg!(feature = "cycle"), st, bad, "cycle");
    let mut x = [0.0 as imm_real; 6];
    // SAFETY: valid pointers, 6 states.
    let st = unsafe { imm_injection_plant_rest_state(&cfg, &cc, 0.0, x.as_mut_ptr(), 6) };
    let want =
        if cfg!(feature = "cycle") { ImmStatus::IMM_OK } else { ImmStatus::IMM_INVALID_FIELD };
    assert_eq!(st, want);
    // SAFETY: a null design is rejected before anything else is read.
    let st = unsafe { imm_init_robust_stored(m, n, &cfg, ptr::null(), &mut bad) };
    assert_eq!(st, ImmStatus::IMM_NULL_POINTER);
    // the robust design from stored constants (designed here in f64 by imm-core)
    let plant = imm_core::ImmServo::new(imm_core::ImmParams::<f64>::default()).unwrap();
    let mut design = imm_core::control::ConstrainedDesign::with_period(5e-4);
    design.estimating.estimator = imm_core::estimate::KalmanDesign::for_sensors([true; 4]);
    let tracker = imm_core::control::ConstrainedTracker20::new(plant, design).unwrap();
    let stored = common::stored(&tracker);
    cfg.design = IMM_DESIGN_ROBUST;
    cfg.plant.fl = plant.params().fl;
    // SAFETY: as above; `stored` is one readable ImmRobustDesign.
    let st = unsafe { imm_init_robust_stored(m, n, &cfg, &stored, &mut bad) };
    expect(cfg!(feature = "robust"), st, bad, "robust stored");
    println!(
        "features paper={} robust={} robust-design={} cycle={}: imm_controller_size = {} bytes",
        cfg!(feature = "paper"),
        cfg!(feature = "robust"),
        cfg!(feature = "robust-design"),
        cfg!(feature = "cycle"),
        imm_controller_size()
    );
}
