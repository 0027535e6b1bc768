//! Property test of the C API: random bytes as configuration, NaN/inf fields, random buffer
//! sizes and alignments, null pointers. Every call must return (no panic: each one runs under
//! `catch_unwind`), with a status from the `ImmStatus` set, and `imm_tick` must return only
//! commands within the configured limits.

mod common;

use imm_control_c::*;
use proptest::prelude::*;
use std::ffi::c_void;
use std::panic::catch_unwind;
use std::ptr;

/// A buffer of `imm_controller_size()` + 64 bytes, aligned to 16, so that any offset below 64
/// gives a pointer of every alignment with at least the controller's size behind it.
struct Buf {
    words: Vec<u128>,
}

impl Buf {
    fn new(fill: u8) -> Self {
        let n = imm_controller_size().div_ceil(16) + 4;
        Self { words: vec![u128::from_ne_bytes([fill; 16]); n] }
    }
    fn at(&mut self, offset: usize) -> *mut c_void {
        assert!(offset < 64);
        self.words.as_mut_ptr().cast::<u8>().wrapping_add(offset).cast()
    }
    fn bytes(&self) -> usize {
        self.words.len() * 16
    }
}

fn config_from_bytes(bytes: &[u8]) -> ImmConfig {
    let mut cfg = ImmConfig { ..unsafe_default() };
    let n = size_of::<ImmConfig>().min(bytes.len());
    // SAFETY: `cfg` is a valid ImmConfig of size_of::<ImmConfig>() bytes and every bit pattern
    // of it is valid (floats and u32 only); `n` does not exceed either length.
    unsafe { ptr::copy_nonoverlapping(bytes.as_ptr(), (&raw mut cfg).cast::<u8>(), n) };
    cfg
}

fn unsafe_default() -> ImmConfig {
    let mut cfg = std::mem::MaybeUninit::<ImmConfig>::uninit();
    // SAFETY: a valid, aligned pointer to one ImmConfig.
    assert_eq!(unsafe { imm_config_default(cfg.as_mut_ptr()) }, ImmStatus::IMM_OK);
    // SAFETY: imm_config_default wrote it.
    unsafe { cfg.assume_init() }
}

/// Values that break naive validation.
fn nasty() -> impl Strategy<Value = imm_real> {
    prop_oneof![
        Just(imm_real::NAN),
        Just(imm_real::INFINITY),
        Just(imm_real::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(imm_real::MAX),
        Just(imm_real::MIN_POSITIVE),
        Just(-1.0),
        any::<imm_real>(),
    ]
}

/// The last `ImmField` value.
const LAST_FIELD: ImmField = ImmField::IMM_FIELD_PAPER_REFINEMENT_STEPS;

/// Ticks after a successful init with a mangled config.
const TICKS: usize = 5;

fn exercise(cfg: &ImmConfig, len: usize, offset: usize, ys: &[[imm_real; 4]], ts: &[imm_real]) {
    let mut buf = Buf::new(0xA5);
    let mem = buf.at(offset);
    let len = len.min(buf.bytes() - offset);
    let mut bad = -1i32;
    // SAFETY: `mem` has `len` writable bytes, `cfg` and `bad` are valid.
    let st = unsafe { imm_init(mem, len, cfg, &mut bad) };
    let ok = st == ImmStatus::IMM_OK;
    assert!(bad >= 0 && bad <= LAST_FIELD as i32, "{bad}");
    assert_eq!(
        bad != 0,
        matches!(st, ImmStatus::IMM_INVALID_FIELD | ImmStatus::IMM_DESIGN_FAILED),
        "{st:?} {bad}"
    );
    if !ok {
        // a failed init leaves the memory unusable
        let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
        let y = [0.0; 4];
        // SAFETY: `mem` has at least imm_controller_size() readable bytes (the buffer's size).
        let s = unsafe { imm_tick(mem, y.as_ptr(), 0.0, out.as_mut_ptr()) };
        assert_ne!(s, ImmStatus::IMM_OK);
        return;
    }
    for (y, t) in ys.iter().zip(ts) {
        let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
        // SAFETY: `mem` initialised above; `y` 4 values; `out` writable.
        let s = unsafe { imm_tick(mem, y.as_ptr(), *t, out.as_mut_ptr()) };
        if t.is_finite() {
            assert_eq!(s, ImmStatus::IMM_OK);
            // SAFETY: IMM_OK means `out` was written.
            let o = unsafe { out.assume_init() };
            assert!(o.u >= cfg.u_min && o.u <= cfg.u_max, "u {} not in limits", o.u);
        } else {
            assert_eq!(s, ImmStatus::IMM_INVALID_ARGUMENT);
        }
    }
    // SAFETY: as above.
    assert_eq!(unsafe { imm_reset(mem) }, ImmStatus::IMM_OK);
}

fn field_index() -> impl Strategy<Value = usize> {
    0..(size_of::<ImmConfig>() / size_of::<imm_real>())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Random bytes as the whole configuration, random sizes and alignments.
    #[test]
    fn random_config_bytes(
        bytes in proptest::collection::vec(any::<u8>(), 0..400),
        len in 0usize..70_000,
        offset in 0usize..64,
    ) {
        let cfg = config_from_bytes(&bytes);
        let r = catch_unwind(|| exercise(&cfg, len, offset, &[[0.0; 4]; TICKS], &[0.0; TICKS]));
        prop_assert!(r.is_ok());
    }

    /// The default configuration with a few float fields (and the design/reference words)
    /// replaced by NaN, inf or extreme values; random measurements and times.
    #[test]
    fn nasty_fields(
        fields in proptest::collection::vec((field_index(), nasty()), 1..4),
        design in 0u32..6,
        reference in 0u32..4,
        ys in proptest::collection::vec(proptest::array::uniform4(nasty()), TICKS),
        ts in proptest::collection::vec(prop_oneof![Just(imm_real::NAN), 0.0 as imm_real..2.0], TICKS),
    ) {
        let mut cfg = unsafe_default();
        cfg.design = design;
        cfg.reference = reference;
        cfg.n_stages = 2;
        cfg.stages[0] = ImmStage { velocity: 0.05, stroke: 0.02 };
        cfg.stages[1] = ImmStage { velocity: 0.02, stroke: 0.02 };
        let words = (&raw mut cfg).cast::<imm_real>();
        for (i, v) in &fields {
            // SAFETY: `i` indexes a whole imm_real inside the ImmConfig; writing a float
            // over any field keeps it a valid ImmConfig (floats and u32 only).
            unsafe { words.add(*i).write_unaligned(*v) };
        }
        let size = imm_controller_size();
        let r = catch_unwind(|| exercise(&cfg, size, 0, &ys, &ts));
        prop_assert!(r.is_ok());
    }

    /// Null and misaligned pointers to every function.
    #[test]
    fn null_and_misaligned(offset in 1usize..16, x in proptest::array::uniform4(nasty()), u in nasty(), h in nasty(), n in 0u32..4) {
        let cfg = unsafe_default();
        let mut buf = Buf::new(0);
        let mem = buf.at(offset);
        let r = catch_unwind(move || {
            let size = imm_controller_size();
            let mut bad = 0i32;
            let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
            let y = [0.0 as imm_real; 4];
            // SAFETY: all pointers are null, or valid for what the function reads/writes.
            unsafe {
                assert_eq!(imm_init(ptr::null_mut(), size, &cfg, &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init(mem, size, ptr::null(), &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init(mem, size, &cfg, ptr::null_mut()), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_tick(ptr::null_mut(), y.as_ptr(), 0.0, out.as_mut_ptr()), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_tick(mem, ptr::null(), 0.0, out.as_mut_ptr()), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_tick(mem, y.as_ptr(), 0.0, ptr::null_mut()), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_tick(mem, y.as_ptr(), 0.0, out.as_mut_ptr()), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_reset(ptr::null_mut()), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_reset(mem), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_config_default(ptr::null_mut()), ImmStatus::IMM_NULL_POINTER);
                let mut xs = x;
                let s = imm_plant_step(&cfg, xs.as_mut_ptr(), u, h, n);
                let valid = x.iter().all(|v| v.is_finite()) && u.is_finite() && h.is_finite() && h > 0.0 && n > 0;
                assert_eq!(s == ImmStatus::IMM_OK, valid, "{s:?}");
                if !valid { assert_eq!(xs.map(f64::to_bits), x.map(f64::to_bits)); }
                assert_eq!(imm_plant_step(ptr::null(), xs.as_mut_ptr(), 1.0, 1e-4, 1), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_plant_step(&cfg, ptr::null_mut(), 1.0, 1e-4, 1), ImmStatus::IMM_NULL_POINTER);
                let mut d = 0.0;
                assert_eq!(imm_reference_duration(ptr::null(), &mut d), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_reference_state(&cfg, imm_real::NAN, xs.as_mut_ptr()), ImmStatus::IMM_INVALID_ARGUMENT);
            }
        });
        prop_assert!(r.is_ok());
    }
}

/// An initialised controller copied elsewhere, and an aligned but never-initialised buffer,
/// are rejected.
#[test]
fn copied_or_uninitialised_memory_is_rejected() {
    let cfg = unsafe_default();
    let mut a = Buf::new(0);
    let mut b = Buf::new(0);
    let (ma, mb) = (a.at(0), b.at(0));
    let size = imm_controller_size();
    let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
    let y = [0.0 as imm_real; 4];
    // SAFETY: both buffers have more than `size` bytes, aligned to 16.
    unsafe {
        assert_eq!(imm_tick(mb, y.as_ptr(), 0.0, out.as_mut_ptr()), ImmStatus::IMM_NOT_INITIALIZED);
        assert_eq!(imm_init(ma, size - 1, &cfg, ptr::null_mut()), ImmStatus::IMM_TOO_SMALL);
        assert_eq!(imm_init(ma, size, &cfg, ptr::null_mut()), ImmStatus::IMM_OK);
        ptr::copy_nonoverlapping(ma.cast::<u8>(), mb.cast::<u8>(), size);
        assert_eq!(imm_tick(mb, y.as_ptr(), 0.0, out.as_mut_ptr()), ImmStatus::IMM_NOT_INITIALIZED);
        assert_eq!(imm_tick(ma, y.as_ptr(), 0.0, out.as_mut_ptr()), ImmStatus::IMM_OK);
    }
}

/// A bad field is named.
#[test]
fn invalid_fields_are_named() {
    let size = imm_controller_size();
    let mut a = Buf::new(0);
    let mem = a.at(0);
    type Edit = fn(&mut ImmConfig);
    let cases: [(Edit, ImmField); 17] = [
        (|c| c.paper.q[1] = -1.0, ImmField::IMM_FIELD_PAPER_Q),
        (|c| c.paper.q[3] = imm_real::NAN, ImmField::IMM_FIELD_PAPER_Q),
        (|c| c.paper.r = 0.0, ImmField::IMM_FIELD_PAPER_R),
        (|c| c.paper.rho = imm_real::NAN, ImmField::IMM_FIELD_PAPER_RHO),
        (|c| c.paper.n[2] = imm_real::INFINITY, ImmField::IMM_FIELD_PAPER_N),
        (|c| c.paper.scale[0] = 0.0, ImmField::IMM_FIELD_PAPER_SCALE),
        (|c| c.paper.design_velocity = imm_real::NAN, ImmField::IMM_FIELD_PAPER_DESIGN_VELOCITY),
        (|c| c.paper.feedforward = 2, ImmField::IMM_FIELD_PAPER_FEEDFORWARD),
        (|c| c.paper.refinement_steps = 256, ImmField::IMM_FIELD_PAPER_REFINEMENT_STEPS),
        (
            |c| {
                c.design = IMM_DESIGN_GAIN;
                c.gain[2] = imm_real::INFINITY
            },
            ImmField::IMM_FIELD_GAIN,
        ),
        (
            |c| {
                c.design = IMM_DESIGN_GAIN;
                c.sensor_mask = IMM_SENSOR_ALL & !IMM_SENSOR_SPEED
            },
            ImmField::IMM_FIELD_SENSOR_MASK,
        ),
        (|c| c.plant.mt = imm_real::NAN, ImmField::IMM_FIELD_MT),
        (|c| c.ts = 0.0, ImmField::IMM_FIELD_TS),
        (|c| c.u_max = -1.0, ImmField::IMM_FIELD_U_MAX),
        (|c| c.design = 99, ImmField::IMM_FIELD_DESIGN),
        (|c| c.sensor_mask = IMM_SENSOR_POSITION, ImmField::IMM_FIELD_SENSOR_MASK),
        (
            |c| {
                c.reference = IMM_REFERENCE_STAGES;
                c.n_stages = 0
            },
            ImmField::IMM_FIELD_N_STAGES,
        ),
    ];
    for (edit, field) in cases {
        let mut cfg = unsafe_default();
        edit(&mut cfg);
        let mut bad = -1;
        // SAFETY: valid pointers; `mem` has more than `size` bytes.
        let s = unsafe { imm_init(mem, size, &cfg, &mut bad) };
        assert_eq!((s, bad), (ImmStatus::IMM_INVALID_FIELD, field as i32), "{field:?}");
    }
}

/// A robustness level below the design point's rho* is a failed design naming `rho`; the
/// paper settings are not checked for the other designs.
#[test]
fn paper_rho_below_critical_and_other_designs() {
    let size = imm_controller_size();
    let mut a = Buf::new(0);
    let mem = a.at(0);
    let mut cfg = unsafe_default();
    cfg.paper.rho = 0.01;
    let mut bad = -1;
    // SAFETY: valid pointers; `mem` has more than `size` bytes.
    let s = unsafe { imm_init(mem, size, &cfg, &mut bad) };
    assert_eq!((s, bad), (ImmStatus::IMM_DESIGN_FAILED, ImmField::IMM_FIELD_PAPER_RHO as i32));
    cfg.paper.r = imm_real::NAN;
    cfg.design = IMM_DESIGN_GAIN;
    // SAFETY: as above.
    let s = unsafe { imm_init(mem, size, &cfg, &mut bad) };
    assert_eq!((s, bad), (ImmStatus::IMM_OK, ImmField::IMM_FIELD_NONE as i32));
}

/// `ImmConfig::paper` is the design: with weights other than the defaults, every command of
/// the C API's paper designs is bit-identical to imm-core's `RobustTracker` with the same
/// `Design` (the rest `Design::paper_default()`), and differs from the default weights'.
#[test]
fn paper_settings_are_the_design() {
    use imm_core::control::{Design, GainPolicy, RobustTracker};
    use nalgebra::SVector;
    let paper = ImmPaperDesign {
        q: [0.02, 0.2, 2.0, 150.0],
        r: 0.2,
        rho: 20.0,
        n: [1.0, 0.8, 1.0, 1.2],
        scale: [50.0, 4.0e6, 0.1, 0.12],
        design_velocity: 0.08,
        feedforward: 1,
        refinement_steps: 2,
    };
    let size = imm_controller_size();
    let (mut a, mut b) = (Buf::new(0), Buf::new(0));
    let (ma, mb) = (a.at(0), b.at(0));
    let profile = imm_core::reference::vd1::<f64>();
    for (design, policy) in [
        (IMM_DESIGN_PAPER_EVERY_TICK, GainPolicy::EveryTick),
        (IMM_DESIGN_PAPER_WARM, GainPolicy::Warm),
        (IMM_DESIGN_PAPER_FROZEN, GainPolicy::Frozen),
    ] {
        let default_cfg = ImmConfig { design, ..unsafe_default() };
        let cfg = ImmConfig { paper, ..default_cfg };
        let d0 = Design::<f64>::paper_default();
        let d = Design {
            q: SVector::from(paper.q),
            r: paper.r,
            rho: paper.rho,
            n: SVector::from(paper.n),
            scale: SVector::from(paper.scale),
            policy,
            design_velocity: paper.design_velocity,
            riccati: imm_core::riccati::Options { max_refinement_steps: 2, ..d0.riccati },
            ..d0
        };
        let plant = imm_core::ImmServo::new(imm_core::ImmParams::<f64>::default()).unwrap();
        let mut t = RobustTracker::new(plant, d).unwrap();
        // SAFETY: valid pointers; both buffers have more than `size` bytes.
        unsafe {
            assert_eq!(imm_init(ma, size, &cfg, ptr::null_mut()), ImmStatus::IMM_OK);
            assert_eq!(imm_init(mb, size, &default_cfg, ptr::null_mut()), ImmStatus::IMM_OK);
        }
        let mut differs = 0;
        for k in 0..400 {
            let time = cfg.ts * k as f64;
            let r = t.reference(&profile.sample(time));
            // off the reference, so that the gain matters
            let y = r.x.map(|v| v * (1.0 + 0.01 * (k as f64 * 0.1).sin()));
            let o = t.update(&y, &r);
            let (mut oa, mut ob) =
                (std::mem::MaybeUninit::uninit(), std::mem::MaybeUninit::uninit());
            let ys: [f64; 4] = y.into();
            // SAFETY: initialised memory, 4 measurements, writable outputs.
            let (ua, ub) = unsafe {
                assert_eq!(imm_tick(ma, ys.as_ptr(), time, oa.as_mut_ptr()), ImmStatus::IMM_OK);
                assert_eq!(imm_tick(mb, ys.as_ptr(), time, ob.as_mut_ptr()), ImmStatus::IMM_OK);
                (oa.assume_init().u, ob.assume_init().u)
            };
            assert_eq!(ua.to_bits(), o.u.to_bits(), "{design} tick {k}");
            differs += usize::from(ua != ub);
        }
        assert!(differs > 100, "{design}: the weights changed {differs} of 400 commands");
    }
}

/// Memory per design (the same buffer for every design): printed for the README.
#[test]
fn memory_footprint() {
    println!(
        "imm_controller_size = {} bytes, align = {}",
        imm_controller_size(),
        imm_controller_align()
    );
    assert!(imm_controller_align() >= 16);
    assert_eq!(imm_controller_size() % imm_controller_align(), 0);
}

/// The robust design `imm_init` makes for the default configuration
/// (`ConstrainedDesign::with_period(ts)`, the filter for all four sensors, the equilibrium
/// start), designed here in f64 and stored as an `ImmRobustDesign`.
fn stored_default() -> ImmRobustDesign {
    use imm_core::control::{ConstrainedDesign, ConstrainedTracker20};
    use imm_core::estimate::KalmanDesign;
    let cfg = unsafe_default();
    let plant = imm_core::ImmServo::new(imm_core::ImmParams::<f64>::default()).unwrap();
    let mut d = ConstrainedDesign::with_period(cfg.ts);
    d.estimating.estimator = KalmanDesign::for_sensors([true; 4]);
    common::stored(&ConstrainedTracker20::new(plant, d).unwrap())
}

fn robust_config() -> ImmConfig {
    ImmConfig { design: IMM_DESIGN_ROBUST, ..unsafe_default() }
}

/// `imm_init_robust_stored` with `design`; on success a few ticks within the limits.
fn exercise_stored(cfg: &ImmConfig, design: &ImmRobustDesign, ys: &[[imm_real; 4]]) {
    let mut buf = Buf::new(0x5A);
    let mem = buf.at(0);
    let mut bad = -1i32;
    // SAFETY: `mem` has more than imm_controller_size() bytes; the other pointers are valid.
    let st = unsafe { imm_init_robust_stored(mem, buf.bytes(), cfg, design, &mut bad) };
    assert!(bad >= 0 && bad <= LAST_FIELD as i32, "{bad}");
    assert_eq!(bad != 0, matches!(st, ImmStatus::IMM_INVALID_FIELD | ImmStatus::IMM_DESIGN_FAILED));
    if st != ImmStatus::IMM_OK {
        return;
    }
    for (k, y) in ys.iter().enumerate() {
        let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
        // SAFETY: initialised above; valid pointers.
        let s = unsafe { imm_tick(mem, y.as_ptr(), k as imm_real * cfg.ts, out.as_mut_ptr()) };
        assert_eq!(s, ImmStatus::IMM_OK);
        // SAFETY: IMM_OK means `out` was written.
        let o = unsafe { out.assume_init() };
        assert!(o.u >= cfg.u_min && o.u <= cfg.u_max, "u {}", o.u);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Random bytes as the stored design (and as the configuration's first bytes).
    #[test]
    fn stored_design_random_bytes(
        bytes in proptest::collection::vec(any::<u8>(), 0..1200),
        valid_config in any::<bool>(),
    ) {
        let mut d = stored_default();
        let n = size_of::<ImmRobustDesign>().min(bytes.len());
        // SAFETY: every bit pattern of ImmRobustDesign is valid (floats and u32); n bytes fit.
        unsafe { ptr::copy_nonoverlapping(bytes.as_ptr(), (&raw mut d).cast::<u8>(), n) };
        let cfg = if valid_config { robust_config() } else { config_from_bytes(&bytes) };
        let r = catch_unwind(|| exercise_stored(&cfg, &d, &[[0.0; 4]; TICKS]));
        prop_assert!(r.is_ok());
    }

    /// The valid stored design with a few words replaced by NaN, inf or extreme values.
    #[test]
    fn stored_design_nasty_fields(
        fields in proptest::collection::vec(
            (0..size_of::<ImmRobustDesign>() / size_of::<imm_real>(), nasty()), 1..4),
        ys in proptest::collection::vec(proptest::array::uniform4(nasty()), TICKS),
    ) {
        let mut d = stored_default();
        let words = (&raw mut d).cast::<imm_real>();
        for (i, v) in &fields {
            // SAFETY: `i` indexes a whole imm_real inside the struct; any bit pattern is valid.
            unsafe { words.add(*i).write_unaligned(*v) };
        }
        let cfg = robust_config();
        let r = catch_unwind(|| exercise_stored(&cfg, &d, &ys));
        prop_assert!(r.is_ok());
    }

    /// Null and misaligned pointers to `imm_init_robust_stored`.
    #[test]
    fn stored_design_null_and_misaligned(offset in 1usize..8) {
        let cfg = robust_config();
        let d = stored_default();
        let mut words = vec![0u64; size_of::<ImmRobustDesign>() / 8 + 2];
        let bytes = words.as_mut_ptr().cast::<u8>();
        // SAFETY: the buffer has room for the struct at `offset` (< 8 bytes of slack + 8).
        unsafe { ptr::copy_nonoverlapping((&raw const d).cast::<u8>(), bytes.add(offset), size_of::<ImmRobustDesign>()) };
        let misaligned = bytes.wrapping_add(offset).cast::<ImmRobustDesign>();
        let mut buf = Buf::new(0);
        let mem = buf.at(0);
        let size = imm_controller_size();
        let r = catch_unwind(move || {
            let mut bad = 0;
            // SAFETY: null, misaligned (rejected before any read) or valid pointers.
            unsafe {
                assert_eq!(imm_init_robust_stored(mem, size, &cfg, ptr::null(), &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init_robust_stored(mem, size, &cfg, misaligned, &mut bad), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_init_robust_stored(ptr::null_mut(), size, &cfg, &d, &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init_robust_stored(buf.at(offset), size, &cfg, &d, &mut bad), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_init_robust_stored(mem, size, ptr::null(), &d, &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init_robust_stored(mem, size - 1, &cfg, &d, &mut bad), ImmStatus::IMM_TOO_SMALL);
                assert_eq!(imm_init_robust_stored(mem, size, &cfg, &d, ptr::null_mut()), ImmStatus::IMM_OK);
            }
        });
        prop_assert!(r.is_ok());
    }
}

/// A bad stored constant or a stored design that does not fit the configuration is named.
#[test]
fn stored_design_fields_are_named() {
    type Edit = fn(&mut ImmConfig, &mut ImmRobustDesign);
    let cases: [(Edit, ImmField); 12] = [
        (|_, d| d.phi[2][1] = imm_real::NAN, ImmField::IMM_FIELD_ROBUST_PHI),
        (|_, d| d.k[19][3] = imm_real::INFINITY, ImmField::IMM_FIELD_ROBUST_K),
        (|_, d| d.kalman[4][0] = imm_real::NAN, ImmField::IMM_FIELD_ROBUST_KALMAN),
        (|_, d| d.transition[0][0] = imm_real::NAN, ImmField::IMM_FIELD_ROBUST_TRANSITION),
        (|c, _| c.ts = 1e-3, ImmField::IMM_FIELD_ROBUST_TS),
        (|c, _| c.sensor_mask = 14, ImmField::IMM_FIELD_ROBUST_SENSOR_MASK),
        (|c, _| c.p_max = 1e7, ImmField::IMM_FIELD_ROBUST_HAS_P_MAX),
        (|_, d| d.rho_u = 0.0, ImmField::IMM_FIELD_ROBUST_RHO_U),
        (|_, d| d.max_iterations = 0, ImmField::IMM_FIELD_ROBUST_MAX_ITERATIONS),
        (|_, d| d.engagement = 2, ImmField::IMM_FIELD_ROBUST_ENGAGEMENT),
        (|_, d| d.mass_min_ratio = 4.0, ImmField::IMM_FIELD_ROBUST_MASS_RATIO),
        (|c, _| c.design = IMM_DESIGN_PAPER_FROZEN, ImmField::IMM_FIELD_DESIGN),
    ];
    let mut a = Buf::new(0);
    let mem = a.at(0);
    for (edit, field) in cases {
        let (mut cfg, mut d) = (robust_config(), stored_default());
        edit(&mut cfg, &mut d);
        let mut bad = -1;
        // SAFETY: valid pointers; `mem` has more than imm_controller_size() bytes.
        let s = unsafe { imm_init_robust_stored(mem, a.bytes(), &cfg, &d, &mut bad) };
        assert_eq!((s, bad), (ImmStatus::IMM_INVALID_FIELD, field as i32), "{field:?}");
    }
    // without the mass estimate the transition is not used
    let mut d = stored_default();
    d.has_mass = 0;
    d.transition[0][0] = imm_real::NAN;
    // SAFETY: as above.
    let s =
        unsafe { imm_init_robust_stored(mem, a.bytes(), &robust_config(), &d, ptr::null_mut()) };
    assert_eq!(s, ImmStatus::IMM_OK);
}

/// The stored default design gives the controller `imm_init` designs on target: over vd1
/// (3642 ticks, the plant stepped by `imm_plant_step` from the flat reference) every output of
/// the stored controller, fed the on-target controller's states, is bit-identical.
#[test]
fn stored_design_equals_the_on_target_design() {
    let cfg = robust_config();
    let (mut a, mut b) = (Buf::new(0), Buf::new(0));
    let (ma, mb) = (a.at(0), b.at(0));
    let size = imm_controller_size();
    let d = stored_default();
    let mut x = [0.0 as imm_real; 4];
    let mut duration = 0.0;
    // SAFETY: valid pointers and buffers of more than `size` bytes.
    unsafe {
        assert_eq!(imm_init(ma, size, &cfg, ptr::null_mut()), ImmStatus::IMM_OK);
        assert_eq!(imm_init_robust_stored(mb, size, &cfg, &d, ptr::null_mut()), ImmStatus::IMM_OK);
        assert_eq!(imm_reference_state(&cfg, 0.0, x.as_mut_ptr()), ImmStatus::IMM_OK);
        assert_eq!(imm_reference_duration(&cfg, &mut duration), ImmStatus::IMM_OK);
    }
    let ticks = (duration / cfg.ts - 1e-9).ceil() as u32;
    let mut saturated = 0;
    for k in 0..ticks {
        let t = k as imm_real * cfg.ts;
        let (mut oa, mut ob) = (std::mem::MaybeUninit::uninit(), std::mem::MaybeUninit::uninit());
        // SAFETY: both initialised; valid pointers; IMM_OK means the outputs were written.
        let (oa, ob): (ImmOutput, ImmOutput) = unsafe {
            assert_eq!(imm_tick(ma, x.as_ptr(), t, oa.as_mut_ptr()), ImmStatus::IMM_OK);
            assert_eq!(imm_tick(mb, x.as_ptr(), t, ob.as_mut_ptr()), ImmStatus::IMM_OK);
            (oa.assume_init(), ob.assume_init())
        };
        assert_eq!(oa.u.to_bits(), ob.u.to_bits(), "tick {k}");
        assert_eq!((oa.u_ff.to_bits(), oa.status), (ob.u_ff.to_bits(), ob.status), "tick {k}");
        saturated += u32::from(oa.status & 3 != 0);
        // SAFETY: valid pointers.
        let s = unsafe { imm_plant_step(&cfg, x.as_mut_ptr(), oa.u, cfg.ts / 5.0, 5) };
        assert_eq!(s, ImmStatus::IMM_OK);
    }
    assert_eq!(ticks, 3642);
    assert!(saturated > 0, "the drive limits bind, the plan is engaged");
}

fn cycle_configs() -> (ImmConfig, ImmCycleConfig) {
    let mut cc = std::mem::MaybeUninit::<ImmCycleConfig>::uninit();
    // SAFETY: a valid pointer; IMM_OK means it was written.
    let cc = unsafe {
        assert_eq!(imm_cycle_config_default(cc.as_mut_ptr()), ImmStatus::IMM_OK);
        cc.assume_init()
    };
    let mut cfg = unsafe_default();
    cfg.design = IMM_DESIGN_CYCLE;
    cfg.plant.fl = 0.0;
    (cfg, cc)
}

/// The stored cycle design of the default configuration (f64).
fn stored_cycle_default() -> ImmCycleDesign {
    use imm_core::control::{
        ConstrainedDesign, ConstrainedTracker20, DEFAULT_HOLD_Q, DEFAULT_HOLD_R, PressureLoop,
    };
    let (cfg, _) = cycle_configs();
    let axis =
        imm_core::ImmServo::new(imm_core::ImmParams { fl: 0.0, ..Default::default() }).unwrap();
    let d =
        ConstrainedDesign { reanchor_position: false, ..ConstrainedDesign::with_period(cfg.ts) };
    let fill = ConstrainedTracker20::new(axis, d).unwrap();
    let hold =
        PressureLoop::new(axis, DEFAULT_HOLD_Q, DEFAULT_HOLD_R, cfg.ts, cfg.u_min, cfg.u_max)
            .unwrap();
    ImmCycleDesign { fill: common::stored(&fill), hold_gain: hold.gain() }
}

/// Overwrites words of `v` (indices modulo its size in `imm_real`s) with `vals`.
fn mangle<T>(v: &mut T, fields: &[(usize, imm_real)]) {
    let n = size_of::<T>() / size_of::<imm_real>();
    let words = (v as *mut T).cast::<imm_real>();
    for (i, x) in fields {
        // SAFETY: `i % n` indexes a whole imm_real inside `T`, a C struct of floats and u32
        // (every bit pattern valid).
        unsafe { words.add(i % n).write_unaligned(*x) };
    }
}

/// Both cycle initialisers and the plant functions with `cfg`, `cc`, `d`; a few ticks.
fn exercise_cycle(cfg: &ImmConfig, cc: &ImmCycleConfig, d: &ImmCycleDesign, stored: bool) {
    let mut buf = Buf::new(0x33);
    let mem = buf.at(0);
    let mut bad = -1i32;
    // SAFETY: `mem` has more than imm_controller_size() bytes; valid pointers.
    let st = unsafe {
        if stored {
            imm_init_cycle_stored(mem, buf.bytes(), cfg, cc, d, &mut bad)
        } else {
            imm_init_cycle(mem, buf.bytes(), cfg, cc, &mut bad)
        }
    };
    assert!(bad >= 0 && bad <= LAST_FIELD as i32, "{bad}");
    assert_eq!(bad != 0, matches!(st, ImmStatus::IMM_INVALID_FIELD | ImmStatus::IMM_DESIGN_FAILED));
    let mut x = [0.0 as imm_real; 6];
    // SAFETY: valid pointers, 6 states.
    let rest = unsafe { imm_injection_plant_rest_state(cfg, cc, 0.0, x.as_mut_ptr(), 6) };
    for k in 0..TICKS {
        if st == ImmStatus::IMM_OK {
            let mut out = std::mem::MaybeUninit::<ImmOutput>::uninit();
            // SAFETY: initialised; valid pointers.
            let s = unsafe { imm_tick(mem, x.as_ptr(), k as imm_real * 5e-4, out.as_mut_ptr()) };
            assert_eq!(s, ImmStatus::IMM_OK);
            // SAFETY: IMM_OK means `out` was written.
            let o = unsafe { out.assume_init() };
            assert!(o.u >= cfg.u_min && o.u <= cfg.u_max, "u {}", o.u);
            assert!((IMM_PHASE_FILL..=IMM_PHASE_DONE).contains(&o.phase));
        }
        if rest == ImmStatus::IMM_OK {
            let before = x;
            // SAFETY: valid pointers, 6 states.
            let s = unsafe { imm_injection_plant_step(cfg, cc, x.as_mut_ptr(), 6, 1.0, 1e-4, 5) };
            if s != ImmStatus::IMM_OK {
                assert_eq!(x.map(imm_real::to_bits), before.map(imm_real::to_bits));
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The cycle's configurations and stored design with words replaced by NaN, inf or
    /// extreme values, through both initialisers and the plant functions.
    #[test]
    fn cycle_nasty_fields(
        cfg_f in proptest::collection::vec((0usize..1000, nasty()), 0..2),
        cc_f in proptest::collection::vec((0usize..1000, nasty()), 0..3),
        d_f in proptest::collection::vec((0usize..1000, nasty()), 0..3),
        stored in any::<bool>(),
    ) {
        let (mut cfg, mut cc) = cycle_configs();
        let mut d = stored_cycle_default();
        mangle(&mut cfg, &cfg_f);
        cfg.design = IMM_DESIGN_CYCLE;
        mangle(&mut cc, &cc_f);
        mangle(&mut d, &d_f);
        let r = catch_unwind(|| exercise_cycle(&cfg, &cc, &d, stored));
        prop_assert!(r.is_ok());
    }

    /// Random bytes as the cycle configuration and the stored cycle design.
    #[test]
    fn cycle_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..1500), stored in any::<bool>()) {
        let (cfg, mut cc) = cycle_configs();
        let mut d = stored_cycle_default();
        let n = size_of::<ImmCycleConfig>().min(bytes.len());
        // SAFETY: every bit pattern of both structs is valid; the lengths fit.
        unsafe {
            ptr::copy_nonoverlapping(bytes.as_ptr(), (&raw mut cc).cast::<u8>(), n);
            let m = size_of::<ImmCycleDesign>().min(bytes.len());
            ptr::copy_nonoverlapping(bytes.as_ptr(), (&raw mut d).cast::<u8>(), m);
        }
        let r = catch_unwind(|| exercise_cycle(&cfg, &cc, &d, stored));
        prop_assert!(r.is_ok());
    }

    /// Null, misaligned and short pointers to the cycle functions.
    #[test]
    fn cycle_null_and_misaligned(offset in 1usize..8, n_state in 0usize..8) {
        let (cfg, cc) = cycle_configs();
        let d = stored_cycle_default();
        let mut buf = Buf::new(0);
        let mem = buf.at(0);
        let bad_mem = buf.at(offset);
        let size = imm_controller_size();
        // misaligned copies of the cycle configuration and the stored cycle design
        let mut words = vec![0u64; (size_of::<ImmCycleConfig>() + size_of::<ImmCycleDesign>()) / 8 + 4];
        let base = words.as_mut_ptr().cast::<u8>();
        let cc_at = base.wrapping_add(offset);
        let d_at = base.wrapping_add(8 + offset + size_of::<ImmCycleConfig>());
        // SAFETY: both copies fit in `words` (8 bytes of slack each).
        unsafe {
            ptr::copy_nonoverlapping((&raw const cc).cast::<u8>(), cc_at, size_of::<ImmCycleConfig>());
            ptr::copy_nonoverlapping((&raw const d).cast::<u8>(), d_at, size_of::<ImmCycleDesign>());
        }
        let (cc_mis, d_mis) = (cc_at.cast::<ImmCycleConfig>(), d_at.cast::<ImmCycleDesign>());
        let d_is_misaligned = d_mis.align_offset(align_of::<ImmCycleDesign>()) != 0;
        let r = catch_unwind(move || {
            let mut bad = 0;
            let mut x = [0.0 as imm_real; 8];
            // SAFETY: misaligned pointers are rejected before any read.
            unsafe {
                assert_eq!(imm_init_cycle(mem, size, &cfg, cc_mis, &mut bad), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_injection_plant_rest_state(&cfg, cc_mis, 0.0, x.as_mut_ptr(), 6), ImmStatus::IMM_BAD_ALIGNMENT);
                if d_is_misaligned {
                    assert_eq!(imm_init_cycle_stored(mem, size, &cfg, &cc, d_mis, &mut bad), ImmStatus::IMM_BAD_ALIGNMENT);
                }
            }
            let xm = x.as_mut_ptr().cast::<u8>().wrapping_add(offset).cast::<imm_real>();
            // SAFETY: null, misaligned (rejected before any access) or valid pointers; `x`
            // has room for 8 values.
            unsafe {
                assert_eq!(imm_init_cycle(mem, size, &cfg, ptr::null(), &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init_cycle(bad_mem, size, &cfg, &cc, &mut bad), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_init_cycle(mem, size - 1, &cfg, &cc, &mut bad), ImmStatus::IMM_TOO_SMALL);
                assert_eq!(imm_init_cycle_stored(mem, size, &cfg, &cc, ptr::null(), &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_init_cycle_stored(mem, size, ptr::null(), &cc, &d, &mut bad), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_cycle_config_default(ptr::null_mut()), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_injection_plant_step(&cfg, &cc, ptr::null_mut(), 6, 1.0, 1e-4, 1), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_injection_plant_step(&cfg, ptr::null(), x.as_mut_ptr(), 6, 1.0, 1e-4, 1), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_injection_plant_step(&cfg, &cc, xm, 6, 1.0, 1e-4, 1), ImmStatus::IMM_BAD_ALIGNMENT);
                assert_eq!(imm_injection_plant_rest_state(ptr::null(), &cc, 0.0, x.as_mut_ptr(), 6), ImmStatus::IMM_NULL_POINTER);
                assert_eq!(imm_injection_plant_rest_state(&cfg, &cc, 0.0, xm, 6), ImmStatus::IMM_BAD_ALIGNMENT);
                let want = if n_state == 6 { ImmStatus::IMM_OK } else { ImmStatus::IMM_INVALID_ARGUMENT };
                assert_eq!(imm_injection_plant_rest_state(&cfg, &cc, 0.0, x.as_mut_ptr(), n_state), want);
                assert_eq!(imm_injection_plant_step(&cfg, &cc, x.as_mut_ptr(), n_state, 1.0, 1e-4, 1), want);
                assert_eq!(imm_init_cycle_stored(mem, size, &cfg, &cc, &d, ptr::null_mut()), ImmStatus::IMM_OK);
            }
        });
        prop_assert!(r.is_ok());
    }
}

/// The cycle's filling profile as a stage-table reference of `cfg` (as the C firmware
/// evaluates the velocity error over stroke).
fn cycle_reference() -> ImmConfig {
    let (mut cfg, cc) = cycle_configs();
    cfg.reference = IMM_REFERENCE_STAGES;
    cfg.n_stages = cc.n_stages;
    cfg.stages = cc.stages;
    cfg.blend = cc.blend;
    cfg.stop = 0;
    cfg
}

/// `imm_reference_time_at_stroke` is imm-core's `VelocityProfile::time_at_stroke` of the same
/// profile, bit for bit, over the plate cycle's stroke and beyond (a 10 um grid and the
/// special values), and the reference state there has the profile's velocity.
#[test]
fn time_at_stroke_is_the_profiles() {
    use imm_core::reference::{Stage, VelocityProfile};
    let cfg = cycle_reference();
    let st = cfg.stages.map(|s| Stage { velocity: s.velocity, stroke: s.stroke });
    let p = VelocityProfile::multi_stage(&st[..cfg.n_stages as usize], cfg.blend, false).unwrap();
    let ys = (0..8000).map(|i| f64::from(i) * 1e-5).chain([-1.0, 0.0, -0.0, 1e-300, 5.0]);
    let mut n = 0;
    for y in ys {
        let mut t = imm_real::NAN;
        // SAFETY: valid pointers.
        assert_eq!(
            unsafe { imm_reference_time_at_stroke(&cfg, y, &mut t) },
            ImmStatus::IMM_OK,
            "{y}"
        );
        let want = p.time_at_stroke(y);
        assert_eq!(t.to_bits(), want.to_bits(), "y {y}: {t} vs {want}");
        let mut x = [0.0; 4];
        // SAFETY: valid pointers.
        assert_eq!(unsafe { imm_reference_state(&cfg, t, x.as_mut_ptr()) }, ImmStatus::IMM_OK);
        assert_eq!(x[3].to_bits(), p.sample(want).y[1].to_bits());
        n += 1;
    }
    assert_eq!(n, 8005);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// `imm_reference_time_at_stroke` on random configuration bytes, nasty strokes, null and
    /// misaligned pointers: a status from the set, `*t` finite and written only on `IMM_OK`.
    #[test]
    fn time_at_stroke_any_input(
        bytes in proptest::collection::vec(any::<u8>(), 0..400),
        y in nasty(),
        reference in 0u32..4,
        offset in 0usize..8,
    ) {
        let r = catch_unwind(move || {
            let mut cfg = if bytes.is_empty() { cycle_reference() } else { config_from_bytes(&bytes) };
            if bytes.len() % 2 == 0 {
                cfg.reference = reference;
            }
            let mut words = [0u64; 3];
            let tp = words.as_mut_ptr().cast::<u8>().wrapping_add(offset).cast::<imm_real>();
            // SAFETY: null, misaligned (rejected before any access) or valid pointers; `tp`
            // has 8 writable bytes behind it.
            unsafe {
                assert_eq!(imm_reference_time_at_stroke(ptr::null(), y, tp), if offset == 0 { ImmStatus::IMM_NULL_POINTER } else { ImmStatus::IMM_BAD_ALIGNMENT });
                assert_eq!(imm_reference_time_at_stroke(&cfg, y, ptr::null_mut()), ImmStatus::IMM_NULL_POINTER);
                let before = words;
                let s = imm_reference_time_at_stroke(&cfg, y, tp);
                if offset != 0 {
                    assert_eq!(s, ImmStatus::IMM_BAD_ALIGNMENT);
                    assert_eq!(words, before);
                    return;
                }
                match s {
                    ImmStatus::IMM_OK => {
                        let t = tp.read();
                        assert!(t.is_finite() && t >= 0.0, "{t}");
                        assert!(y.is_finite());
                    }
                    ImmStatus::IMM_INVALID_FIELD | ImmStatus::IMM_INVALID_ARGUMENT => assert_eq!(words, before),
                    s => panic!("{s:?}"),
                }
                if !y.is_finite() {
                    assert_ne!(s, ImmStatus::IMM_OK);
                }
            }
        });
        prop_assert!(r.is_ok());
    }
}
