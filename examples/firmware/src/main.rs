//! imm-control drive firmware for a Cortex-M4F (`thumbv7em-none-eabihf`), run under QEMU
//! `mps2-an386` with semihosting and `-icount shift=0`.
//!
//! It runs vd1 entirely on the target in f32: the plant (`ImmServo<f32>`) by RK4 at 0.1 ms, a
//! controller every control period (0.5 ms for the default machine), once per [`Policy`] of
//! the image (cargo features: `tracker`, the
//! default, adds every_tick, warm and estimating; `constrained` adds constrained; the budgets
//! are per image, see `scripts/firmware.sh`). With the feature `cycle` it then runs the
//! injection cycle (`imm_core::control::CycleController20` on `imm_core::process::InjectionPlant`,
//! `src/cycle.rs`) until the controller reports `Phase::Done`, as the policy `cycle`. Per policy it prints the velocity RMSE, the
//! saturation and controller-failure counts and the instructions per controller tick (the
//! update alone), then the cost of one RK4 plant step, one `flat_reference`, one Jacobian, the
//! whole-run peak stack, one `RESULT` line per policy and the `MACHINE` line.
//!
//! Machine: the axis, the control period and the designs' settings come from the machine file
//! named by `IMM_MACHINE` when the firmware is built (default `machines/default.toml`;
//! build.rs writes them as the constants of the module `consts`, `src/machine.rs` builds the
//! designs from them).
//!
//! Cost: under `-icount shift=0` QEMU advances virtual time 1 ns per guest instruction and the
//! SysTick input clock is 25 MHz, so one SysTick tick is exactly 40 instructions. Every measured
//! call is bracketed by two SysTick reads; the averages over thousands of calls (the ticks and
//! RK4 steps of the run itself, i.e. representative states) are exact to about one instruction,
//! and the cost of an empty measurement is subtracted.
//!
//! Exit status (semihosting `SYS_EXIT_EXTENDED`): 0, or a bitmask of failed internal sanity
//! checks (see [`CHECK_NONFINITE`] ...). The comparison with the host f64 run is made by
//! `scripts/firmware.sh`, which has both outputs.
#![no_std]
#![no_main]
// NaN-aware guards are written `!(x <= limit)` on purpose (as in the workspace lints).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(feature = "cycle")]
mod cycle;
mod machine;
mod scenario;
// Each image uses part of the adapters.
#[cfg(any(feature = "tracker", feature = "constrained", feature = "cycle"))]
#[cfg_attr(not(all(feature = "tracker", feature = "constrained")), allow(dead_code))]
mod tracker;

/// The machine (`MACHINE`, `MACHINE_NAME`, `MACHINE_HASH`) and its timing (`TIMING`), written
/// by build.rs from the machine file.
// The machine's values as its file writes them (the drive limit 3.14 V of eq. 3 is not pi).
#[allow(clippy::approx_constant)]
mod consts {
    include!(concat!(env!("OUT_DIR"), "/machine.rs"));
}
use consts::{MACHINE, TIMING};

/// The estimating, the constrained and the cycle design's constants, computed on the host by
/// build.rs (f64 design of the machine, f32 values).
#[cfg(any(feature = "tracker", feature = "constrained", feature = "cycle"))]
mod gains {
    #[cfg(feature = "tracker")]
    include!(concat!(env!("OUT_DIR"), "/estimating_gains.rs"));
    #[cfg(feature = "constrained")]
    include!(concat!(env!("OUT_DIR"), "/constrained_design.rs"));
    #[cfg(feature = "cycle")]
    include!(concat!(env!("OUT_DIR"), "/cycle_design.rs"));
}

use core::hint::black_box;
use cortex_m::peripheral::{SYST, syst::SystClkSource};
use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use imm_core::{ImmServo, reference};
use nalgebra::SVector;
use scenario::{FrozenGain, Meter, RunStats, SLOTS, Slot, TickController};

// ---------------------------------------------------------------------------------------------
// Policies
// ---------------------------------------------------------------------------------------------

/// The controller policies the firmware runs, in order.
///
/// The real controllers are behind cargo features: `tracker` (the default; image main)
/// `imm_core::RobustTracker` with the gain policies every_tick and warm and the
/// `EstimatingTracker`; `constrained` (image constrained, `--no-default-features --features
/// constrained`) the `ConstrainedTracker20`. A new policy also goes into `POLICIES` of
/// `examples/firmware_reference.rs` (the host reference) under the same name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Policy {
    /// Stand-in: constant SI gain of docs/model.md section 6 (see `scenario::FROZEN_GAIN_SI`).
    FrozenGain,
    /// `RobustTracker`, `GainPolicy::EveryTick`: Riccati re-solve every tick (the paper).
    #[cfg(feature = "tracker")]
    EveryTick,
    /// `RobustTracker`, `GainPolicy::Warm`: Newton-Kleinman refinement of the last solution.
    #[cfg(feature = "tracker")]
    Warm,
    /// `EstimatingTracker`: Kalman filter of state and load, ZOH (discrete LQR) gain.
    #[cfg(feature = "tracker")]
    Estimating,
    /// `ConstrainedTracker20`: the extended observer (the estimating tracker's filter with
    /// equilibrium start and mass estimate), a 20-tick plan with the drive limits, ADMM when
    /// the LQR move would be clipped (cache designed in f64 by build.rs). Feature
    /// `constrained` (its own image).
    #[cfg(feature = "constrained")]
    Constrained,
}

impl Policy {
    fn name(self) -> &'static str {
        match self {
            Policy::FrozenGain => "frozen_gain",
            #[cfg(feature = "tracker")]
            Policy::EveryTick => "every_tick",
            #[cfg(feature = "tracker")]
            Policy::Warm => "warm",
            #[cfg(feature = "tracker")]
            Policy::Estimating => "estimating",
            #[cfg(feature = "constrained")]
            Policy::Constrained => "constrained",
        }
    }
}

/// Run in this order (the image `main`, the default features).
#[cfg(all(feature = "tracker", not(feature = "constrained")))]
const POLICIES: &[Policy] =
    &[Policy::FrozenGain, Policy::EveryTick, Policy::Warm, Policy::Estimating];
/// Run in this order (the image `constrained`: `--no-default-features --features constrained`).
#[cfg(all(feature = "constrained", not(feature = "tracker")))]
const POLICIES: &[Policy] = &[Policy::FrozenGain, Policy::Constrained];
/// Run in this order (both features: every policy, over the flash budget; by hand only).
#[cfg(all(feature = "tracker", feature = "constrained"))]
const POLICIES: &[Policy] =
    &[Policy::FrozenGain, Policy::EveryTick, Policy::Warm, Policy::Estimating, Policy::Constrained];
/// Run in this order (no feature: the frozen-gain stand-in alone).
#[cfg(not(any(feature = "tracker", feature = "constrained")))]
const POLICIES: &[Policy] = &[Policy::FrozenGain];

/// The robust tracker with the machine's paper design and gain `policy`
/// (the adapter to the closed loop is in `src/tracker.rs`).
#[cfg(feature = "tracker")]
fn tracker(plant: &ImmServo<f32>, policy: imm_core::GainPolicy) -> imm_core::RobustTracker<f32> {
    match tracker::tracker(plant, &MACHINE, policy) {
        Ok(c) => c,
        Err(_) => {
            hprintln!("RobustTracker::new failed (design rejected)");
            exit_with(CHECK_SETUP)
        }
    }
}

/// One closed-loop run of `policy`.
fn run_policy(
    policy: Policy,
    plant: &ImmServo<f32>,
    profile: &imm_core::VelocityProfile<f32>,
    meter: &mut SysTickMeter,
) -> RunStats<f32> {
    match policy {
        Policy::FrozenGain => {
            let mut c = FrozenGain::baseline(plant);
            run_with(plant, profile, &mut c, meter)
        }
        #[cfg(feature = "tracker")]
        Policy::EveryTick => {
            let mut c = tracker(plant, imm_core::GainPolicy::EveryTick);
            run_with(plant, profile, &mut c, meter)
        }
        #[cfg(feature = "tracker")]
        Policy::Warm => {
            let mut c = tracker(plant, imm_core::GainPolicy::Warm);
            run_with(plant, profile, &mut c, meter)
        }
        #[cfg(feature = "tracker")]
        Policy::Estimating => {
            let stored =
                tracker::estimating_stored(plant, &MACHINE, &gains::GAIN, &gains::KALMAN_GAIN);
            let mut c = match stored {
                Ok(c) => c,
                Err(_) => {
                    hprintln!("EstimatingTracker::new failed (design rejected)");
                    exit_with(CHECK_SETUP)
                }
            };
            run_with(plant, profile, &mut c, meter)
        }
        #[cfg(feature = "constrained")]
        Policy::Constrained => {
            let stored = tracker::constrained_stored(plant, &MACHINE, &gains::CONSTRAINED);
            let mut c = match stored {
                Ok(c) => tracker::Constrained::new(c, profile),
                Err(_) => {
                    hprintln!("ConstrainedTracker::with_cache failed (constants rejected)");
                    exit_with(CHECK_SETUP)
                }
            };
            let s = run_with(plant, profile, &mut c, meter);
            hprintln!(
                "constrained: ADMM ticks {}, iterations {} in all, at the iteration limit {}",
                c.admm_ticks,
                c.iterations,
                c.iteration_limit
            );
            s
        }
    }
}

/// The closed loop of every policy: one non-generic function over `dyn TickController`, so
/// that the loop with the plant's RK4, the reference, the measurement and the metrics is
/// linked once (a generic `run_with::<C>` is inlined by LTO once per controller type, about
/// 18 KiB for four policies). The controller update is one indirect call per tick.
#[inline(never)]
fn run_with(
    plant: &ImmServo<f32>,
    profile: &imm_core::VelocityProfile<f32>,
    ctrl: &mut dyn TickController<f32>,
    meter: &mut SysTickMeter,
) -> RunStats<f32> {
    scenario::run(plant, profile, ctrl, &TIMING, meter)
}

// ---------------------------------------------------------------------------------------------
// Instruction counting with SysTick under -icount
// ---------------------------------------------------------------------------------------------

/// SysTick input clock of mps2-an386.
const SYSCLK_HZ: u64 = 25_000_000;
/// Guest instructions per SysTick tick under `-icount shift=0` (1 ns per instruction).
const INSN_PER_SYSTICK: u64 = 1_000_000_000 / SYSCLK_HZ;

/// SysTick ticks between two reads of the 24-bit down counter.
#[inline(always)]
fn elapsed(t0: u32, t1: u32) -> u32 {
    t0.wrapping_sub(t1) & 0x00FF_FFFF
}

/// Sums SysTick ticks and calls per [`Slot`], and keeps the largest single call.
struct SysTickMeter {
    ticks: [u64; SLOTS],
    calls: [u32; SLOTS],
    max: [u32; SLOTS],
}

impl SysTickMeter {
    fn new() -> Self {
        Self { ticks: [0; SLOTS], calls: [0; SLOTS], max: [0; SLOTS] }
    }
    /// Instructions of the most expensive call of `slot`, minus the empty-measurement overhead
    /// (to the 40 instructions of one SysTick tick).
    fn max_insn(&self, slot: Slot, ovh_milli: u64) -> u64 {
        (self.max[slot as usize] as u64 * INSN_PER_SYSTICK).saturating_sub(ovh_milli / 1000)
    }
    /// Average instructions per call of `slot`, minus the empty-measurement overhead `ovh`
    /// (in instructions times 1000, to keep the fraction of the average).
    fn milli_insn_per_call(&self, slot: Slot, ovh_milli: u64) -> u64 {
        let i = slot as usize;
        if self.calls[i] == 0 {
            return 0;
        }
        (self.ticks[i] * INSN_PER_SYSTICK * 1000 / self.calls[i] as u64).saturating_sub(ovh_milli)
    }
}

impl Meter for SysTickMeter {
    const ACTIVE: bool = true;
    #[inline(always)]
    fn measure<R>(&mut self, slot: Slot, f: impl FnOnce() -> R) -> R {
        // Order: volatile read, black_box'ed inputs (inside f), f, black_box(result), volatile
        // read. black_box is an opaque side effect, so nothing of f moves outside the reads.
        let t0 = SYST::get_current();
        let r = black_box(f());
        let t1 = SYST::get_current();
        let i = slot as usize;
        let e = elapsed(t0, t1);
        self.ticks[i] += e as u64;
        self.calls[i] += 1;
        if e > self.max[i] {
            self.max[i] = e;
        }
        r
    }
}

/// Average cost of an empty measurement (two SysTick reads, a black_box'ed state in and out),
/// in instructions x 1000, over 4096 calls.
#[inline(never)]
fn measurement_overhead_milli() -> u64 {
    let x = SVector::<f32, 4>::new(100.0, 3.0e6, 0.05, 0.1);
    let mut sum = 0u64;
    const N: u32 = 4096;
    for _ in 0..N {
        let t0 = SYST::get_current();
        let r = black_box(black_box(x));
        let t1 = SYST::get_current();
        black_box(r);
        sum += elapsed(t0, t1) as u64;
    }
    sum * INSN_PER_SYSTICK * 1000 / N as u64
}

/// Average cost of one f32 square root as nalgebra/imm-core compute it (`RealField::sqrt`,
/// i.e. `libm::sqrtf`), in instructions x 1000 including the measurement, over 1024 calls.
#[inline(never)]
fn sqrt_cost_milli() -> u64 {
    let mut sum = 0u64;
    const N: u32 = 1024;
    for i in 0..N {
        let v = 1.0e3f32 + i as f32 * 37.0;
        let t0 = SYST::get_current();
        let r = black_box(nalgebra::ComplexField::sqrt(black_box(v)));
        let t1 = SYST::get_current();
        black_box(r);
        sum += elapsed(t0, t1) as u64;
    }
    sum * INSN_PER_SYSTICK * 1000 / N as u64
}

// ---------------------------------------------------------------------------------------------
// Exit, panic, stack
// ---------------------------------------------------------------------------------------------

/// A state, reference or command was not finite.
const CHECK_NONFINITE: u32 = 1 << 0;
/// Velocity RMSE not finite or above [`RMSE_V_SANE`]: the loop diverged.
const CHECK_RMSE: u32 = 1 << 1;
/// End position more than [`END_POS_SANE`] from the reference.
const CHECK_END_POSITION: u32 = 1 << 2;
/// The controller reported failures.
const CHECK_CONTROLLER_FAIL: u32 = 1 << 3;
/// Plant or controller setup failed.
const CHECK_SETUP: u32 = 1 << 4;
/// The injection cycle did not reach `Phase::Done` within `TIMING.cycle_ticks` (3 s).
#[cfg(feature = "cycle")]
const CHECK_CYCLE_DONE: u32 = 1 << 5;

/// The fill velocity target for the cycle (issue 21: `fill_velocity_rmse` <= 1 mm/s).
#[cfg(feature = "cycle")]
const CYCLE_RMSE_V_TARGET: f32 = 1e-3;
/// The switchover target: within 0.1 mm of the set stroke \[m\].
#[cfg(feature = "cycle")]
const CYCLE_SWITCHOVER_TARGET: f32 = 1e-4;

/// A velocity RMSE above 5 mm/s (5 % of the 100 mm/s plateau of vd1; the frozen-gain run
/// measures about 100x less) means the loop diverged, not a precision effect.
const RMSE_V_SANE: f32 = 5e-3;
/// 1 mm of the 75.2 mm stroke.
const END_POS_SANE: f32 = 1e-3;

fn exit_with(code: u32) -> ! {
    // SYS_EXIT_EXTENDED (0x20): [ADP_Stopped_ApplicationExit, status]; QEMU exits with status.
    let block: [usize; 2] = [0x20026, code as usize];
    // SAFETY: semihosting call with a valid parameter block; QEMU terminates here.
    unsafe { cortex_m_semihosting::syscall(0x20, &block) };
    loop {
        cortex_m::asm::bkpt();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("PANIC: {}", info);
    exit_with(101)
}

/// Whole-run peak stack: cortex-m-rt (feature `paint-stack`) fills `_stack_end .. _stack_start`
/// with 0xCCCC_CCCC at reset; the lowest overwritten word marks the peak. Returns
/// (peak bytes, reserved bytes).
fn peak_stack() -> (usize, usize) {
    unsafe extern "C" {
        static _stack_start: u32;
        static _stack_end: u32;
    }
    let (top, bottom) = (&raw const _stack_start as usize, &raw const _stack_end as usize);
    let mut p = (bottom + 3) & !3;
    // SAFETY: every word between _stack_end and _stack_start is RAM reserved for the stack.
    while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == 0xCCCC_CCCC {
        p += 4;
    }
    (top - p, top - bottom)
}

/// `m/1000` with three decimals.
struct Milli(u64);
impl core::fmt::Display for Milli {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}.{:03}", self.0 / 1000, self.0 % 1000)
    }
}

// ---------------------------------------------------------------------------------------------

#[entry]
fn main() -> ! {
    let Some(mut cp) = cortex_m::Peripherals::take() else { exit_with(CHECK_SETUP) };
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(0x00FF_FFFF);
    cp.SYST.clear_current();
    cp.SYST.enable_counter(); // no interrupt: free-running 24-bit down counter

    hprintln!("imm-firmware: vd1 closed loop in f32 on thumbv7em-none-eabihf (mps2-an386)");
    hprintln!(
        "scenario: RK4 h = {} s, controller period {} s ({} substeps), {} ticks",
        scenario::H,
        consts::TS,
        consts::SUBSTEPS,
        consts::TICKS
    );

    // black_box: the parameters and the profile are data read from RAM in the measured code,
    // as in a drive whose parameters are configured at run time, not constants folded into it.
    let plant = match ImmServo::new(black_box(MACHINE.params::<f32>())) {
        Ok(p) => black_box(p),
        Err(_) => exit_with(CHECK_SETUP),
    };
    let profile = black_box(reference::vd1::<f32>());
    let ovh = measurement_overhead_milli();
    hprintln!(
        "[meas] empty measurement: {} insn (subtracted below); {} insn per SysTick tick",
        Milli(ovh),
        INSN_PER_SYSTICK
    );

    let mut fail = 0u32;
    let mut results: [Option<(Policy, RunStats<f32>, u64)>; 5] = [None; 5];
    for (i, &policy) in POLICIES.iter().enumerate() {
        let mut meter = SysTickMeter::new();
        let s = run_policy(policy, &plant, &profile, &mut meter);
        let ctrl = meter.milli_insn_per_call(Slot::Controller, ovh);
        hprintln!("policy {}:", policy.name());
        hprintln!(
            "  velocity RMSE {:.6e} m/s (max |e_v| {:.3e} m/s), position RMSE {:.3e} m, pressure RMSE {:.3e} Pa",
            s.rmse_v,
            s.max_ev,
            s.rmse_y,
            s.rmse_p
        );
        hprintln!(
            "  ticks {}, saturated {}, controller failures {}, non-finite {}",
            s.ticks,
            s.sat,
            s.fail,
            s.nonfinite
        );
        hprintln!(
            "  end: y = {:.6} m (ref {:.6}), v = {:.3e} m/s (ref {:.3e})",
            s.x_end[2],
            s.xd_end[2],
            s.x_end[3],
            s.xd_end[3]
        );
        hprintln!(
            "  [meas] controller update: {} insn/tick ({} calls), worst tick {} insn",
            Milli(ctrl),
            meter.calls[Slot::Controller as usize],
            meter.max_insn(Slot::Controller, ovh)
        );
        if i == 0 {
            // Policy-independent costs, measured on the first run's own states.
            for (slot, what) in [
                (Slot::Rk4, "RK4 plant step (4 rhs evaluations)"),
                (Slot::Sample, "vd1 sample (y .. y'''')"),
                (Slot::FlatRef, "flat_reference (x_d, dx_d, u_d)"),
                (Slot::Jacobian, "Jacobian, analytic (ImmServo::jacobian)"),
                (Slot::AutoJacobian, "Jacobian, dual numbers (auto_jacobian)"),
            ] {
                hprintln!(
                    "[meas] {:<42} {:>10} insn/call ({} calls)",
                    what,
                    Milli(meter.milli_insn_per_call(slot, ovh)),
                    meter.calls[slot as usize]
                );
            }
            hprintln!(
                "[meas] {:<42} {:>10} insn/call (1024 calls)",
                "f32 sqrt (RealField::sqrt = libm::sqrtf)",
                Milli(sqrt_cost_milli().saturating_sub(ovh))
            );
        }
        fail |= check(&s);
        if let Some(slot) = results.get_mut(i) {
            *slot = Some((policy, s, ctrl));
        }
    }

    #[cfg(feature = "cycle")]
    let cycle_result = {
        let (s, ctrl, worst) = run_cycle(ovh);
        fail |= check_cycle(&s);
        (s, ctrl, worst)
    };

    let (peak, reserved) = peak_stack();
    hprintln!("[stack] whole-run peak {} bytes of {} reserved (paint-stack)", peak, reserved);
    for (policy, s, ctrl) in results.iter().flatten() {
        hprintln!(
            "RESULT policy={} rmse_v={:.6e} ticks={} insn_per_tick={} sat={} are_fail={}",
            policy.name(),
            s.rmse_v,
            s.ticks,
            (ctrl + 500) / 1000,
            s.sat,
            s.fail
        );
    }
    #[cfg(feature = "cycle")]
    {
        let (s, ctrl, worst) = cycle_result;
        hprintln!(
            "RESULT policy=cycle rmse_v={:.6e} ticks={} insn_per_tick={} sat={} are_fail={} worst_insn={} switchover_y={:.6e} hold_rmse={:.3e} hold_overshoot={:.3e}",
            s.rmse_v,
            s.ticks,
            (ctrl + 500) / 1000,
            s.sat,
            s.fail,
            worst,
            s.switchover_y,
            s.hold_rmse_rel,
            s.hold_overshoot
        );
    }
    hprintln!("STACK peak_bytes={}", peak);
    print_machine();
    hprintln!("imm-firmware: done, check mask = {:#x}", fail);
    exit_with(fail)
}

/// Prints the machine the firmware was built for: its file and the `MACHINE` line (hash of
/// the file, digest of the values build.rs read from it, control period, name) that
/// scripts/firmware.sh compares with the host reference's. After the runs and not inlined into `main`: an instruction executed before a
/// run shifts the phase of the SysTick samples against the measured calls (see
/// `SysTickMeter`), and with it the last digits of the averaged instruction counts.
#[inline(never)]
fn print_machine() {
    hprintln!("machine: {} ({})", consts::MACHINE_NAME, consts::MACHINE_FILE);
    hprintln!(
        "MACHINE hash={:016x} digest={:016x} ts={} name={}",
        consts::MACHINE_HASH,
        consts::MACHINE_DIGEST,
        TIMING.ts,
        consts::MACHINE_NAME
    );
}

/// Internal sanity checks of one run (the host comparison is the script's).
fn check(s: &RunStats<f32>) -> u32 {
    let mut m = 0;
    if s.nonfinite > 0 {
        m |= CHECK_NONFINITE;
    }
    if !(s.rmse_v <= RMSE_V_SANE) {
        m |= CHECK_RMSE;
    }
    if !((s.x_end[2] - s.xd_end[2]).abs() <= END_POS_SANE) {
        m |= CHECK_END_POSITION;
    }
    if s.fail > 0 {
        m |= CHECK_CONTROLLER_FAIL;
    }
    m
}

/// The injection cycle (image `cycle`): the controller from the constants of build.rs, the
/// closed loop of `src/cycle.rs`, its figures printed. Returns the metrics, the mean
/// instructions per tick x 1000 and the worst tick's instructions.
#[cfg(feature = "cycle")]
fn run_cycle(ovh: u64) -> (cycle::CycleStats<f32>, u64, u64) {
    let stored = cycle::stored::<f32>(&MACHINE, &gains::CYCLE_FILL, &gains::CYCLE_HOLD_GAIN);
    let mut c = match stored {
        Ok(c) => c,
        Err(_) => {
            hprintln!("CycleController::from_parts failed (constants rejected)");
            exit_with(CHECK_SETUP)
        }
    };
    let Some(plant) = cycle::plant::<f32>(&MACHINE) else {
        hprintln!("injection plant rejected");
        exit_with(CHECK_SETUP)
    };
    let plant = black_box(plant);
    let mut meter = SysTickMeter::new();
    let s = cycle_loop(&mut c, &plant, &mut meter);
    let ctrl = meter.milli_insn_per_call(Slot::Controller, ovh);
    let worst = meter.max_insn(Slot::Controller, ovh);
    hprintln!(
        "policy cycle (plate: 60 mm/s x 40 mm, 30 mm/s x 25 mm, switchover at 62 mm, hold 3 MPa x 0.5 s):"
    );
    hprintln!(
        "  fill velocity RMSE over stroke {:.6e} m/s (max |e_v| {:.3e} m/s) over {} fill ticks ({} pressure-limited excluded)",
        s.rmse_v,
        s.max_ev,
        s.fill_ticks,
        s.limited
    );
    hprintln!(
        "  switchover at y = {:.6} m, t = {:.4} s; peak fill pressure {:.4e} Pa; hold RMSE {:.3e} of the setpoint (from 50 ms), overshoot {:.3e}",
        s.switchover_y,
        s.switchover_t,
        s.peak_fill_pressure,
        s.hold_rmse_rel,
        s.hold_overshoot
    );
    hprintln!(
        "  ticks {} (done {}), at a drive limit {}, failures {}, non-finite {}",
        s.ticks,
        s.done,
        s.sat,
        s.fail,
        s.nonfinite
    );
    hprintln!(
        "  [meas] controller update: {} insn/tick ({} calls), worst tick {} insn",
        Milli(ctrl),
        meter.calls[Slot::Controller as usize],
        worst
    );
    (s, ctrl, worst)
}

/// The cycle's closed loop, one function (its share of the flash is counted by the script
/// under `imm_firmware::cycle`).
#[cfg(feature = "cycle")]
#[inline(never)]
fn cycle_loop(
    c: &mut imm_core::control::CycleController20<f32>,
    plant: &imm_core::InjectionPlant<f32>,
    meter: &mut SysTickMeter,
) -> cycle::CycleStats<f32> {
    cycle::run(c, plant, &TIMING, meter)
}

/// Internal sanity checks of the cycle: the fill velocity and switchover targets, the
/// phase sequence's end, finite states and commands, no controller failure.
#[cfg(feature = "cycle")]
fn check_cycle(s: &cycle::CycleStats<f32>) -> u32 {
    let mut m = 0;
    if s.nonfinite > 0 {
        m |= CHECK_NONFINITE;
    }
    if !(s.rmse_v <= CYCLE_RMSE_V_TARGET) {
        m |= CHECK_RMSE;
    }
    if !((s.switchover_y - cycle::SWITCHOVER_STROKE as f32).abs() <= CYCLE_SWITCHOVER_TARGET) {
        m |= CHECK_END_POSITION;
    }
    if s.fail > 0 {
        m |= CHECK_CONTROLLER_FAIL;
    }
    if !s.done {
        m |= CHECK_CYCLE_DONE;
    }
    m
}
