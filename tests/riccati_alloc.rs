//! Zero allocations per solve (counting global allocator), and the stack use of an N = 4 f32
//! solve (stack-address probing: the deepest address touched below a marker).
//!
//! This file is a separate test binary because of the `#[global_allocator]`; it is the only
//! place with `unsafe` code.

use imm_control::core::riccati::{
    Options, Refiner, hinf_quadratic, min_rho, refine_care, solve_care,
};
use imm_control::core::{ImmParams, ImmServo, StateScaling};
use nalgebra::{SMatrix, SVector};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted: only the solving thread's are, since the
    /// test harness's own threads may allocate at any time (a count of all threads once failed
    /// this test in a full `cargo test --workspace` run). Const-initialised without a
    /// destructor, so reading it never allocates.
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTED.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn imm<T: imm_control::core::Real>() -> (SMatrix<T, 4, 4>, SMatrix<T, 4, 4>, SMatrix<T, 4, 4>) {
    let plant = ImmServo::new(ImmParams::<f64>::default()).unwrap();
    let lin = StateScaling::<f64, 4>::imm_default()
        .scale_linearization(&plant.jacobian(&SVector::from([51.87, 3.097e6, 0.05, 0.1])));
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
    let s = hinf_quadratic(&lin.b, 0.1, 15.0, &SMatrix::<f64, 4, 4>::identity()).unwrap();
    (lin.a.cast(), s.cast(), q.cast())
}

#[test]
fn zero_allocations_and_stack() {
    let (a, s, q) = imm::<f64>();
    let (a32, s32, q32) = imm::<f32>();
    let b = SMatrix::<f64, 4, 1>::new(333.3, 0.0, 0.0, 0.0);
    let n = SMatrix::<f64, 4, 4>::identity();
    let o = Options::default();
    let o32 = Options::<f32>::default();
    let a8 =
        SMatrix::<f64, 8, 8>::from_fn(
            |i, j| if i == j { -1.0 } else { 0.1 * ((i * 8 + j) as f64).sin() },
        );
    let i8 = SMatrix::<f64, 8, 8>::identity();
    // Warm up (first calls of std may allocate for its own reasons, e.g. thread-locals).
    let x = solve_care(&a, &s, &q, &o).unwrap().x;
    let mut refiner = Refiner::<f64, 4>::new();
    COUNTED.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for k in 0..10 {
        // Cold at k = 0, chord steps after (`a` and `a * (1 + 1e-6)` alternate).
        let ak = if k % 2 == 0 { a } else { a * (1.0 + 1e-6) };
        std::hint::black_box(refiner.refine(&ak, &s, &q, &o).unwrap());
        std::hint::black_box(solve_care(&a, &s, &q, &o).unwrap());
        std::hint::black_box(solve_care(&a32, &s32, &q32, &o32).unwrap());
        std::hint::black_box(refine_care(&a, &s, &q, &x, &o).unwrap());
        std::hint::black_box(solve_care(&a8, &i8, &i8, &o).unwrap());
        std::hint::black_box(min_rho(&a, &b, &q, 0.1, &n, 1e-3, &o).unwrap());
        std::hint::black_box(solve_care(&a, &(s * f64::NAN), &q, &o).unwrap_err());
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTED.with(|c| c.set(false));
    assert_eq!(after - before, 0, "allocations during solves");

    // Stack: paint a region below the current frame, solve, find the deepest overwritten byte.
    let used = stack_probe(|| {
        std::hint::black_box(solve_care(std::hint::black_box(&a32), &s32, &q32, &o32).unwrap());
    });
    let used64 = stack_probe(|| {
        std::hint::black_box(solve_care(std::hint::black_box(&a), &s, &q, &o).unwrap());
    });
    eprintln!(
        "stack use of solve_care N=4: f32 {used} bytes, f64 {used64} bytes (this build's profile)"
    );
    assert!(used < 64 * 1024);
}

const PAINT: usize = 128 * 1024;

#[inline(never)]
fn stack_probe(f: impl Fn()) -> usize {
    paint();
    let base = marker();
    f();
    scan(base)
}

#[inline(never)]
fn marker() -> usize {
    let x = 0u8;
    std::hint::black_box(&x) as *const u8 as usize
}

#[inline(never)]
fn paint() {
    let mut buf = [0xA5u8; PAINT];
    std::hint::black_box(&mut buf);
}

#[inline(never)]
fn scan(base: usize) -> usize {
    // Read the painted area below `base` (the stack grows down on every supported host).
    let mut deepest = 0;
    let lo = (base - (PAINT - 8 * 1024)) & !7;
    for addr in (lo..base).step_by(8) {
        // SAFETY: the addresses lie within this thread's stack (painted by `paint` just above
        // the guard page, well inside the 2 MiB test-thread stack); reading stale stack bytes
        // through a volatile read is the measurement.
        let v = unsafe { std::ptr::read_volatile(addr as *const u64) };
        if v != 0xA5A5_A5A5_A5A5_A5A5 {
            deepest = base - addr;
            break;
        }
    }
    deepest
}
