//! The injection cycle (issue 21, `imm_control::core::control::CycleController`) in closed loop on the
//! injection plant with the melt and cavity (`imm_control::core::process::InjectionPlant`; RK4, five
//! substeps of 0.1 ms per 0.5 ms tick, all four axis states measured, no noise): the plate
//! two-stage cycle of the design note against the targets, switchover by
//! pressure and by time, the bumpless first holding command, the phase sequence and
//! non-finite measurements.

use imm_control::core::control::{
    ConstrainedDesign, CycleController20, CycleDesign, CycleOutput, DEFAULT_STROKE_DELTA,
    HoldDesign, Phase, SwitchoverDesign, SwitchoverMode,
};
use imm_control::core::estimate::KalmanDesign;
use imm_control::core::plant::{ImmParams, ImmServo};
use imm_control::core::process::{InjectionPlant, MeltModel, ProcessParams};
use imm_control::core::reference::{HoldProfile, Stage, VelocityProfile};
use imm_control::core::{Real, rk4_substeps};
use nalgebra::{SVector, Vector1, Vector4};

#[path = "support/noise.rs"]
mod noise;
use noise::Noise;

const TS: f64 = 5e-4;
const SUBSTEPS: u32 = 5;
const U_MIN: f64 = 0.0;
const U_MAX: f64 = 3.14;
/// Sensor noise standard deviations (rad/s, Pa, m, m/s): the filter's design values
/// ([`KalmanDesign::default`]).
const MEAS_STD: [f64; 4] = [0.5, 2e4, 1e-5, 1e-4];
/// Blend of the velocity and holding profiles \[s\].
const HOLD_BLEND: f64 = 0.03;
/// Longest cycle simulated \[s\] (the plate cycle ends after 1.6 s).
const T_MAX: f64 = 3.0;

/// The targets (issue 21, "Targets on the shipped cycles").
const FILL_RMSE_TARGET: f64 = 1e-3; // m/s
const STAGE_TARGET: f64 = 1e-4; // m
const SWITCHOVER_STROKE_TARGET: f64 = 1e-4; // m
const SWITCHOVER_PRESSURE_TARGET: f64 = 0.01; // of the set pressure
const PRESSURE_LIMIT_TARGET: f64 = 0.02; // above p_max
const HOLD_OVERSHOOT_TARGET: f64 = 0.03; // of the setpoint
const HOLD_RMSE_TARGET: f64 = 0.01; // of the setpoint, from 50 ms into each stage
/// Rounding of the bumpless hand-over: `z0` is solved from the command and the loop's terms
/// (of order 1 V) and multiplied back, a few ulps of 1 V.
const BUMPLESS_TOL: f64 = 1e-12;
/// A documented figure is asserted within this factor (the run is deterministic; the factor
/// leaves room for rounding changes, not for a regression of the design).
const DOC_FACTOR: f64 = 3.0;

#[derive(Clone)]
struct Cycle {
    stages: Vec<(f64, f64)>,
    switchover: SwitchoverDesign<f64>,
    hold: Vec<(f64, f64)>,
    /// The plant's process (the controller's is the default).
    plant_process: ProcessParams<f64>,
    /// Ticks whose measurement is replaced by NaN.
    nan_ticks: Vec<u64>,
    /// The fill's pressure limit \[Pa\].
    p_max: Option<f64>,
    /// The velocity is not measured (the filter's design for position, pressure and speed).
    no_velocity: bool,
    /// Seed of the sensor noise (the filter's design noise, [`MEAS_STD`]); `None`: exact.
    noise: Option<u64>,
}

impl Cycle {
    /// The plate two-stage cycle of the design note: 60 mm/s x 40 mm, 30 mm/s x 25 mm,
    /// switchover at 62 mm, hold 3 MPa for 0.5 s.
    fn plate() -> Self {
        Self {
            stages: vec![(0.06, 0.040), (0.03, 0.025)],
            switchover: SwitchoverDesign { stroke: Some(0.062), pressure: None, time: None },
            hold: vec![(3.0e6, 0.5)],
            plant_process: ProcessParams::default(),
            nan_ticks: Vec::new(),
            p_max: None,
            no_velocity: false,
            noise: None,
        }
    }
}

/// The switchover in f64.
#[derive(Clone, Copy, Debug)]
struct Event {
    mode: SwitchoverMode,
    t: f64,
    y: f64,
    p: f64,
}

/// What the tests read from a tick's output, in f64 whatever the controller's scalar.
#[derive(Clone, Copy, Debug)]
struct Out {
    u: f64,
    phase: Phase,
    stage: u8,
    tau: f64,
    event: Option<Event>,
    fill_ran: bool,
    /// The pressure limit bound the fill's plan.
    pressure_limited: bool,
    hold_reference: f64,
    measurement_ok: bool,
    clock_clamped: bool,
}

impl Out {
    fn of<T: Real>(o: &CycleOutput<T>) -> Self {
        Self {
            u: o.u.as_f64(),
            phase: o.phase,
            stage: o.stage,
            tau: o.tau.as_f64(),
            event: o.switchover.map(|e| Event {
                mode: e.mode,
                t: e.t.as_f64(),
                y: e.y.as_f64(),
                p: e.p.as_f64(),
            }),
            fill_ran: o.fill.is_some(),
            pressure_limited: o.fill.is_some_and(|f| f.pressure_limited),
            hold_reference: o.hold_reference.as_f64(),
            measurement_ok: o.measurement_ok,
            clock_clamped: o.clock_clamped,
        }
    }
}

struct Tick {
    t: f64,
    /// True plant state before the tick's command is applied.
    x: SVector<f64, 6>,
    out: Out,
}

struct Trace {
    ticks: Vec<Tick>,
    /// The filling profile (f64, for the metrics).
    profile: VelocityProfile<f64>,
    /// The switchover.
    event: Option<Event>,
}

fn axis<T: Real>() -> ImmServo<T> {
    ImmServo::new(ImmParams { fl: T::zero(), ..ImmParams::default() }).expect("axis")
}

fn profile<T: Real>(c: &Cycle) -> VelocityProfile<T> {
    let st: Vec<Stage<T>> = c
        .stages
        .iter()
        .map(|&(v, s)| Stage { velocity: T::of_f64(v), stroke: T::of_f64(s) })
        .collect();
    VelocityProfile::multi_stage(&st, T::of_f64(0.03), false).expect("profile")
}

/// The cycle in closed loop with the controller in scalar `T` (the plant in f64).
fn run<T: Real>(c: &Cycle) -> Trace {
    let of = |v: f64| T::of_f64(v);
    let hold: Vec<(T, T)> = c.hold.iter().map(|&(p, d)| (of(p), of(d))).collect();
    let hold = HoldProfile::new(&hold, of(HOLD_BLEND)).expect("hold profile");
    let sw = c.switchover;
    let mut fill = ConstrainedDesign::with_period(of(TS));
    if c.no_velocity {
        fill.estimating.estimator = KalmanDesign::for_sensors([true, true, true, false]);
    }
    if let Some(p) = c.p_max {
        fill.p_max = of(p);
    }
    let design = CycleDesign {
        fill,
        process: ProcessParams::default(),
        switchover: SwitchoverDesign {
            stroke: sw.stroke.map(of),
            pressure: sw.pressure.map(of),
            time: sw.time.map(of),
        },
        hold: HoldDesign::with_profile(hold),
        stroke_delta: of(DEFAULT_STROKE_DELTA),
    };
    let mut ctrl = CycleController20::<T>::new(axis(), profile(c), design).expect("cycle design");
    // The plant's melt model up to the shot's end (the stroke never gets there).
    let melt = MeltModel::new(c.plant_process, 0.084).expect("process");
    let plant = InjectionPlant::new(axis::<f64>(), melt);
    let mut x = plant.rest_state(0.0);
    let mut ticks = Vec::new();
    let mut noise = c.noise.map(Noise);
    let mut k = 0_u64;
    loop {
        let t = k as f64 * TS;
        if t > T_MAX {
            break;
        }
        let mut n = |i: usize| noise.as_mut().map_or(0.0, |g| MEAS_STD[i] * g.normal());
        let mut y =
            Vector4::new(of(x[0] + n(0)), of(x[1] + n(1)), of(x[2] + n(2)), of(x[3] + n(3)));
        if c.nan_ticks.contains(&k) {
            y[1] = T::NAN;
        }
        let out = Out::of(&ctrl.update(&y, of(t)));
        ticks.push(Tick { t, x, out });
        if out.phase == Phase::Done {
            break;
        }
        x = rk4_substeps(&plant, &x, &Vector1::new(out.u), TS, SUBSTEPS);
        k += 1;
    }
    let event = ctrl.switchover_event().map(|e| Event {
        mode: e.mode,
        t: e.t.as_f64(),
        y: e.y.as_f64(),
        p: e.p.as_f64(),
    });
    Trace { ticks, profile: profile(c), event }
}

/// The metrics on a trace (the design note's definitions, section 4).
struct Metrics {
    /// RMSE over the fill ticks of `v - v_profile(y)` (true states; the profile's velocity at
    /// the profile time where its position is the true stroke), excluding the ticks on which
    /// the pressure limit bound the plan \[m/s\].
    fill_velocity_rmse: f64,
    /// True stroke minus the stage's stroke where the clock enters each stage 1.. \[m\].
    stage_errors: Vec<f64>,
    /// Largest `(x2 - p_i)/p_i` over the hold (rising stages only here).
    hold_overshoot: f64,
    /// RMSE of `(x2 - p_i)/p_i` over hold ticks at least 50 ms into their stage.
    hold_rmse_rel: f64,
    /// Largest hydraulic pressure of the fill \[Pa\].
    peak_fill_pressure: f64,
}

fn metrics(tr: &Trace, c: &Cycle) -> Metrics {
    let p = &tr.profile;
    let (strokes, n) = p.stage_strokes();
    let (mut se, mut nf) = (0.0, 0);
    let mut stage_errors = vec![f64::NAN; n.saturating_sub(1)];
    let (mut over, mut hse, mut nh) = (f64::NEG_INFINITY, 0.0, 0);
    let t_sw = tr.event.map(|e| e.t);
    let p_sw = tr.event.map_or(f64::NAN, |e| e.p);
    let mut peak_fill = f64::NEG_INFINITY;
    for tk in &tr.ticks {
        match tk.out.phase {
            Phase::Fill => {
                peak_fill = peak_fill.max(tk.x[1]);
                if !tk.out.pressure_limited {
                    let vp = p.sample(p.time_at_stroke(tk.x[2])).y[1];
                    se += (tk.x[3] - vp).powi(2);
                    nf += 1;
                }
                let s = tk.out.stage as usize;
                if s >= 1 && stage_errors[s - 1].is_nan() {
                    stage_errors[s - 1] = tk.x[2] - strokes[s];
                }
            }
            Phase::Hold => {
                let th = tk.t - t_sw.expect("hold after a switchover");
                let (mut tb, mut i) = (0.0, 0);
                while i + 1 < c.hold.len() && th >= tb + c.hold[i].1 {
                    tb += c.hold[i].1;
                    i += 1;
                }
                let ps = c.hold[i].0;
                let e = (tk.x[1] - ps) / ps;
                // A stage stepping down counts its overshoot once its blend is over.
                let before = if i == 0 { p_sw } else { c.hold[i - 1].0 };
                if ps >= before || th >= tb + HOLD_BLEND {
                    over = over.max(e);
                }
                if th >= tb + 0.05 {
                    hse += e * e;
                    nh += 1;
                }
            }
            Phase::Done => {}
        }
    }
    Metrics {
        fill_velocity_rmse: (se / nf.max(1) as f64).sqrt(),
        stage_errors,
        hold_overshoot: over,
        hold_rmse_rel: (hse / nh.max(1) as f64).sqrt(),
        peak_fill_pressure: peak_fill,
    }
}

/// Every command within the drive limits; phases in the order fill, hold, done, each once.
fn check_sequence(tr: &Trace) {
    let mut last = Phase::Fill;
    let order = |p: Phase| match p {
        Phase::Fill => 0,
        Phase::Hold => 1,
        Phase::Done => 2,
    };
    for tk in &tr.ticks {
        assert!((U_MIN..=U_MAX).contains(&tk.out.u), "t {}: u {}", tk.t, tk.out.u);
        assert!(
            order(tk.out.phase) >= order(last),
            "t {}: {:?} after {:?}",
            tk.t,
            tk.out.phase,
            last
        );
        assert!(order(tk.out.phase) <= order(last) + 1, "t {}: skipped a phase", tk.t);
        last = tk.out.phase;
    }
    assert_eq!(last, Phase::Done, "the cycle did not finish within {T_MAX} s");
}

#[test]
fn plate_two_stage_cycle_meets_the_targets() {
    let c = Cycle::plate();
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    let m = metrics(&tr, &c);
    let ev = tr.event.expect("switchover");
    let fill: Vec<&Tick> = tr.ticks.iter().filter(|tk| tk.out.phase == Phase::Fill).collect();
    let nclamp = fill.iter().filter(|tk| tk.out.clock_clamped).count();
    let maxdy = fill
        .iter()
        .map(|tk| (tk.x[2] - tr.profile.sample(tk.out.tau).y[0]).abs())
        .fold(0.0, f64::max);
    println!(
        "fill ticks {} clamped {} max |y - y_d(tau)| {:.4} mm",
        fill.len(),
        nclamp,
        maxdy * 1e3
    );
    // Nominally the stroke clock runs with time: the axis stays inside the window.
    assert_eq!(nclamp, 0, "clock clamped on {nclamp} fill ticks");
    assert!(maxdy < DEFAULT_STROKE_DELTA, "|y - y_d(tau)| up to {maxdy} m");
    println!(
        "plate: fill_velocity_rmse {:.4} mm/s, stage errors {:?} mm, switchover {} at {:.4} mm \
         (t {:.4} s, p {:.4} MPa), hold overshoot {:.3} %, hold RMSE {:.4} %",
        m.fill_velocity_rmse * 1e3,
        m.stage_errors.iter().map(|e| e * 1e3).collect::<Vec<_>>(),
        ev.mode.as_str(),
        ev.y * 1e3,
        ev.t,
        ev.p / 1e6,
        m.hold_overshoot * 100.0,
        m.hold_rmse_rel * 100.0
    );
    assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{}", m.fill_velocity_rmse);
    assert_eq!(m.stage_errors.len(), 1);
    for e in &m.stage_errors {
        assert!(e.abs() <= STAGE_TARGET, "stage error {e}");
    }
    assert_eq!(ev.mode, SwitchoverMode::Stroke);
    assert!((ev.y - 0.062).abs() <= SWITCHOVER_STROKE_TARGET, "{}", ev.y);
    assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{}", m.hold_overshoot);
    assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{}", m.hold_rmse_rel);
    // The figures the CycleController docs and docs/model.md section 15 state, within
    // DOC_FACTOR (the targets above are 4-65x looser than the measured figures).
    let doc = [
        ("fill velocity RMSE", m.fill_velocity_rmse, 0.1585e-3),
        ("hold overshoot", m.hold_overshoot, 0.273e-2),
        ("hold RMSE", m.hold_rmse_rel, 0.0154e-2),
        ("switchover stroke error", (ev.y - 0.062).abs(), 0.0082e-3),
    ];
    for (what, got, stated) in doc {
        assert!(got <= DOC_FACTOR * stated, "{what}: {got:e} against the stated {stated:e}");
    }
    // The hold stage index and reference during the hold.
    for tk in tr.ticks.iter().filter(|tk| tk.out.phase == Phase::Hold) {
        assert_eq!(tk.out.stage, 0);
        assert!(tk.out.hold_reference.is_finite());
        assert!(tk.out.event.is_some());
    }
    for tk in tr.ticks.iter().filter(|tk| tk.out.phase == Phase::Fill) {
        assert!(tk.out.hold_reference.is_nan() && tk.out.event.is_none());
        assert!(tk.out.fill_ran && tk.out.measurement_ok);
    }
}

#[test]
fn first_hold_command_equals_the_last_fill_command() {
    let tr = run::<f64>(&Cycle::plate());
    let i = tr.ticks.iter().position(|tk| tk.out.phase != Phase::Fill).expect("switchover");
    assert!(i > 0);
    let (last_fill, first_hold) = (tr.ticks[i - 1].out.u, tr.ticks[i].out.u);
    assert!(
        (first_hold - last_fill).abs() <= BUMPLESS_TOL,
        "last fill {last_fill} V, first hold {first_hold} V"
    );
    // The switchover tick carries the event; the tick before does not.
    assert!(tr.ticks[i].out.event.is_some() && tr.ticks[i - 1].out.event.is_none());
}

#[test]
fn switchover_by_pressure() {
    let c = pressure_cycle();
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    let ev = tr.event.expect("switchover");
    println!(
        "pressure switchover: p {:.4} MPa at {:.4} mm, t {:.4} s",
        ev.p / 1e6,
        ev.y * 1e3,
        ev.t
    );
    assert_eq!(ev.mode, SwitchoverMode::Pressure);
    assert!((ev.p / 2.5e6 - 1.0).abs() <= SWITCHOVER_PRESSURE_TARGET, "{}", ev.p);
    assert!(ev.y < 0.068);
    let m = metrics(&tr, &c);
    assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{}", m.fill_velocity_rmse);
    assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{}", m.hold_overshoot);
    assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{}", m.hold_rmse_rel);
}

#[test]
fn switchover_by_time() {
    // At 0.8 s the plate cycle is in its 30 mm/s stage near 44 mm, far from the 62 mm stroke.
    let c = Cycle {
        switchover: SwitchoverDesign { stroke: Some(0.062), pressure: None, time: Some(0.8) },
        hold: vec![(3.0e6, 0.3)],
        ..Cycle::plate()
    };
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    let ev = tr.event.expect("switchover");
    assert_eq!(ev.mode, SwitchoverMode::Time);
    // The first tick at or after 0.8 s (ticks at k ts: 1600 ts = 0.8 s up to rounding).
    assert!(ev.t >= 0.8 && ev.t < 0.8 + TS, "{}", ev.t);
    assert!(ev.y < 0.05, "{}", ev.y);
}

#[test]
fn non_finite_measurement_holds_the_last_command() {
    let mut c = Cycle::plate();
    // Three fill ticks (one alone, two in a row) and two hold ticks lose the pressure reading.
    c.nan_ticks = vec![200, 900, 901, 3000, 3001];
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    for &k in &c.nan_ticks {
        let k = k as usize;
        let (prev, now) = (&tr.ticks[k - 1].out, &tr.ticks[k].out);
        assert!(!now.measurement_ok, "tick {k}");
        assert_eq!(now.u, prev.u, "tick {k}: the last command is held");
        assert!(!now.fill_ran);
    }
    assert_eq!(tr.ticks[3000].out.phase, Phase::Hold, "tick 3000 is a hold tick");
    // The cycle still meets its targets around the lost readings.
    let m = metrics(&tr, &c);
    assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{}", m.fill_velocity_rmse);
    let ev = tr.event.expect("switchover");
    assert!((ev.y - 0.062).abs() <= SWITCHOVER_STROKE_TARGET, "{}", ev.y);
    assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{}", m.hold_rmse_rel);
}

/// The controller in single precision (as on the Cortex-M4F) on the plate cycle: the same
/// targets.
#[test]
fn plate_cycle_in_f32_meets_the_targets() {
    let c = Cycle::plate();
    let tr = run::<f32>(&c);
    check_sequence(&tr);
    let m = metrics(&tr, &c);
    let ev = tr.event.expect("switchover");
    println!(
        "plate f32: fill_velocity_rmse {:.4} mm/s, stage errors {:?} mm, switchover at {:.4} mm, \
         hold overshoot {:.3} %, hold RMSE {:.4} %",
        m.fill_velocity_rmse * 1e3,
        m.stage_errors.iter().map(|e| e * 1e3).collect::<Vec<_>>(),
        ev.y * 1e3,
        m.hold_overshoot * 100.0,
        m.hold_rmse_rel * 100.0
    );
    assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{}", m.fill_velocity_rmse);
    for e in &m.stage_errors {
        assert!(e.abs() <= STAGE_TARGET, "stage error {e}");
    }
    assert_eq!(ev.mode, SwitchoverMode::Stroke);
    assert!((ev.y - 0.062).abs() <= SWITCHOVER_STROKE_TARGET, "{}", ev.y);
    assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{}", m.hold_overshoot);
    assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{}", m.hold_rmse_rel);
}

/// The design note's eight process cases: the plant's melt bulk modulus and flow resistances
/// 30 % off the controller's model, each sign and both at once.
fn mismatch_cases() -> Vec<(&'static str, ProcessParams<f64>)> {
    let d = ProcessParams::<f64>::default();
    let case = |fb: f64, fr: f64| ProcessParams {
        beta_m: d.beta_m * fb,
        r0: d.r0 * fr,
        r1: d.r1 * fr,
        ..d
    };
    vec![
        ("nominal", case(1.0, 1.0)),
        ("beta-30", case(0.7, 1.0)),
        ("beta+30", case(1.3, 1.0)),
        ("R-30", case(1.0, 0.7)),
        ("R+30", case(1.0, 1.3)),
        ("beta-30,R+30", case(0.7, 1.3)),
        ("beta+30,R-30", case(1.3, 0.7)),
        ("beta+30,R+30", case(1.3, 1.3)),
    ]
}

/// Runs `c` on every process case and checks every issue target that applies; the fill
/// velocity RMSE against `fill_target(case)` \[m/s\].
fn check_targets_under_mismatch(cycle: &str, c: &Cycle, fill_target: impl Fn(&str) -> f64) {
    for (name, process) in mismatch_cases() {
        let c = Cycle { plant_process: process, nan_ticks: Vec::new(), ..c.clone() };
        let tr = run::<f64>(&c);
        check_sequence(&tr);
        let m = metrics(&tr, &c);
        let ev = tr.event.expect("switchover");
        let sw_err = match ev.mode {
            SwitchoverMode::Stroke => (ev.y - c.switchover.stroke.expect("stroke")) / STAGE_TARGET,
            SwitchoverMode::Pressure => {
                (ev.p / c.switchover.pressure.expect("pressure") - 1.0) / SWITCHOVER_PRESSURE_TARGET
            }
            SwitchoverMode::Time => 0.0,
        };
        let stage_max = m.stage_errors.iter().fold(0.0_f64, |a, e| a.max(e.abs()));
        let limited = tr.ticks.iter().filter(|tk| tk.out.pressure_limited).count();
        println!(
            "{cycle} {name:13}: fill_velocity_rmse {:.4} mm/s ({limited} limited ticks), \
             max stage error {:.4} mm, \
             switchover {} at {:.4} mm / {:.4} MPa, hold overshoot {:.3} %, hold RMSE {:.4} %, \
             peak fill {:.4} MPa",
            m.fill_velocity_rmse * 1e3,
            stage_max * 1e3,
            ev.mode.as_str(),
            ev.y * 1e3,
            ev.p / 1e6,
            m.hold_overshoot * 100.0,
            m.hold_rmse_rel * 100.0,
            m.peak_fill_pressure / 1e6
        );
        let target = fill_target(name);
        assert!(m.fill_velocity_rmse <= target, "{name}: {}", m.fill_velocity_rmse);
        for e in &m.stage_errors {
            assert!(e.abs() <= STAGE_TARGET, "{name}: stage errors {:?}", m.stage_errors);
        }
        // In units of its target: within 1.
        assert!(sw_err.abs() <= 1.0, "{name}: switchover {ev:?}");
        assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{name}: {}", m.hold_overshoot);
        assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{name}: {}", m.hold_rmse_rel);
        if let Some(p) = c.p_max {
            assert!(
                m.peak_fill_pressure <= p * (1.0 + PRESSURE_LIMIT_TARGET),
                "{name}: peak {}",
                m.peak_fill_pressure
            );
        }
    }
}

/// The robustness requirement on the plate cycle.
#[test]
fn plate_cycle_with_the_process_30_percent_off() {
    check_targets_under_mismatch("plate", &Cycle::plate(), |_| FILL_RMSE_TARGET);
}

/// The five-stage, pressure-limited cycle under the process cases: every target, the fill
/// velocity included (with the flow resistance 30 % above the model's the limit binds on
/// about twice as many ticks as nominally).
#[test]
fn five_stage_cycle_with_the_process_30_percent_off() {
    check_targets_under_mismatch("five", &five_stage(), |_| FILL_RMSE_TARGET);
}

/// The pressure switchover under the process cases.
#[test]
fn pressure_switchover_with_the_process_30_percent_off() {
    check_targets_under_mismatch("pressure", &pressure_cycle(), |_| FILL_RMSE_TARGET);
}

/// The design note's pressure switchover cycle: 60 x 40, 30 x 30 mm; 2.5 MPa with a stroke
/// backstop at 68 mm; hold 3 MPa for 0.4 s.
fn pressure_cycle() -> Cycle {
    Cycle {
        stages: vec![(0.06, 0.040), (0.03, 0.030)],
        switchover: SwitchoverDesign { stroke: Some(0.068), pressure: Some(2.5e6), time: None },
        hold: vec![(3.0e6, 0.4)],
        ..Cycle::plate()
    }
}

/// The design note's five-stage cycle with a pressure-limited stage: 30 x 5, 60 x 15,
/// 100 x 25, 50 x 12, 25 x 8 mm; p_max 2.6 MPa (the 100 mm/s stage would need more),
/// switchover at 62 mm, hold 2.5 MPa for 0.4 s.
fn five_stage() -> Cycle {
    Cycle {
        stages: vec![(0.03, 0.005), (0.06, 0.015), (0.10, 0.025), (0.05, 0.012), (0.025, 0.008)],
        hold: vec![(2.5e6, 0.4)],
        p_max: Some(2.6e6),
        ..Cycle::plate()
    }
}

/// The five-stage cycle, nominal: the pressure limit binds on the 100 mm/s stage.
#[test]
fn five_stage_cycle_with_a_pressure_limit() {
    let c = five_stage();
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    let m = metrics(&tr, &c);
    let ev = tr.event.expect("switchover");
    let limited = tr.ticks.iter().filter(|tk| tk.out.pressure_limited).count();
    println!(
        "five stages: fill_velocity_rmse {:.4} mm/s outside the limit ({limited} limited ticks), \
         stage errors {:?} mm, peak fill {:+.3} % of p_max, switchover {:+.4} mm, \
         hold overshoot {:.3} %, hold RMSE {:.4} %",
        m.fill_velocity_rmse * 1e3,
        m.stage_errors.iter().map(|e| e * 1e3).collect::<Vec<_>>(),
        (m.peak_fill_pressure / 2.6e6 - 1.0) * 100.0,
        (ev.y - 0.062) * 1e3,
        m.hold_overshoot * 100.0,
        m.hold_rmse_rel * 100.0
    );
    assert!(limited > 0, "the limit must bind on the 100 mm/s stage");
    assert!(
        m.peak_fill_pressure <= 2.6e6 * (1.0 + PRESSURE_LIMIT_TARGET),
        "{}",
        m.peak_fill_pressure
    );
    assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{}", m.fill_velocity_rmse);
    assert_eq!(m.stage_errors.len(), 4);
    for e in &m.stage_errors {
        assert!(e.abs() <= STAGE_TARGET, "stage errors {:?}", m.stage_errors);
    }
    assert!((ev.y - 0.062).abs() <= SWITCHOVER_STROKE_TARGET, "{}", ev.y);
    assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{}", m.hold_overshoot);
    assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{}", m.hold_rmse_rel);
}

/// The design note's rising holding profile 2.5 / 3.0 / 3.5 MPa x 0.2 s on the plate fill.
#[test]
fn rising_hold_profile() {
    let c = Cycle { hold: vec![(2.5e6, 0.2), (3.0e6, 0.2), (3.5e6, 0.2)], ..Cycle::plate() };
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    let m = metrics(&tr, &c);
    println!(
        "hold profile: hold overshoot {:.3} %, hold RMSE {:.4} %",
        m.hold_overshoot * 100.0,
        m.hold_rmse_rel * 100.0
    );
    let stages: Vec<u8> =
        tr.ticks.iter().filter(|tk| tk.out.phase == Phase::Hold).map(|tk| tk.out.stage).collect();
    assert_eq!(stages.first(), Some(&0));
    assert_eq!(stages.last(), Some(&2));
    assert!(stages.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1));
    assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{}", m.hold_overshoot);
    assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{}", m.hold_rmse_rel);
}

/// Without a velocity sensor (the filter infers it from position and pressure): the plate and
/// the five-stage cycles meet the targets.
#[test]
fn cycles_without_a_velocity_sensor() {
    for (name, c) in [("plate", Cycle::plate()), ("five", five_stage())] {
        let c = Cycle { no_velocity: true, ..c };
        let tr = run::<f64>(&c);
        check_sequence(&tr);
        let m = metrics(&tr, &c);
        let ev = tr.event.expect("switchover");
        println!(
            "{name} without velocity: fill_velocity_rmse {:.4} mm/s, stage errors {:?} mm, \
             switchover {:+.4} mm, peak fill {:.4} MPa, hold overshoot {:.3} %, RMSE {:.4} %",
            m.fill_velocity_rmse * 1e3,
            m.stage_errors.iter().map(|e| e * 1e3).collect::<Vec<_>>(),
            (ev.y - 0.062) * 1e3,
            m.peak_fill_pressure / 1e6,
            m.hold_overshoot * 100.0,
            m.hold_rmse_rel * 100.0
        );
        assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{name}: {}", m.fill_velocity_rmse);
        for e in &m.stage_errors {
            assert!(e.abs() <= STAGE_TARGET, "{name}: {:?}", m.stage_errors);
        }
        assert!((ev.y - 0.062).abs() <= SWITCHOVER_STROKE_TARGET, "{name}: {}", ev.y);
        assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{name}: {}", m.hold_overshoot);
        assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{name}: {}", m.hold_rmse_rel);
        if let Some(p) = c.p_max {
            assert!(m.peak_fill_pressure <= p * (1.0 + PRESSURE_LIMIT_TARGET), "{name}");
        }
    }
}

/// With sensor noise of the filter's design levels ([`MEAS_STD`], seed 1) on all four
/// sensors: the plate, five-stage and pressure-switchover cycles meet the targets (the
/// switchover criteria see the noisy measurements; the metrics are on the true states).
#[test]
fn cycles_with_sensor_noise() {
    for (name, c) in
        [("plate", Cycle::plate()), ("five", five_stage()), ("pressure", pressure_cycle())]
    {
        let c = Cycle { noise: Some(1), ..c };
        let tr = run::<f64>(&c);
        check_sequence(&tr);
        let m = metrics(&tr, &c);
        let ev = tr.event.expect("switchover");
        // The true pressure at the switchover tick.
        let p_true =
            tr.ticks.iter().find(|tk| tk.out.event.is_some()).expect("switchover tick").x[1];
        println!(
            "{name} with noise: fill_velocity_rmse {:.4} mm/s, max stage error {:.4} mm, \
             switchover {} at {:.4} mm (true p {:.4} MPa), peak fill {:.4} MPa, \
             hold overshoot {:.3} %, RMSE {:.4} %",
            m.fill_velocity_rmse * 1e3,
            m.stage_errors.iter().fold(0.0_f64, |a, e| a.max(e.abs())) * 1e3,
            ev.mode.as_str(),
            ev.y * 1e3,
            p_true / 1e6,
            m.peak_fill_pressure / 1e6,
            m.hold_overshoot * 100.0,
            m.hold_rmse_rel * 100.0
        );
        assert!(m.fill_velocity_rmse <= FILL_RMSE_TARGET, "{name}: {}", m.fill_velocity_rmse);
        for e in &m.stage_errors {
            assert!(e.abs() <= STAGE_TARGET, "{name}: {:?}", m.stage_errors);
        }
        match ev.mode {
            SwitchoverMode::Stroke => {
                let s = c.switchover.stroke.expect("stroke");
                assert!((ev.y - s).abs() <= SWITCHOVER_STROKE_TARGET, "{name}: {}", ev.y);
            }
            SwitchoverMode::Pressure => {
                let p = c.switchover.pressure.expect("pressure");
                assert!((p_true / p - 1.0).abs() <= SWITCHOVER_PRESSURE_TARGET, "{name}: {p_true}");
            }
            SwitchoverMode::Time => panic!("{name}: no time criterion set"),
        }
        assert!(m.hold_overshoot <= HOLD_OVERSHOOT_TARGET, "{name}: {}", m.hold_overshoot);
        assert!(m.hold_rmse_rel <= HOLD_RMSE_TARGET, "{name}: {}", m.hold_rmse_rel);
        if let Some(p) = c.p_max {
            assert!(m.peak_fill_pressure <= p * (1.0 + PRESSURE_LIMIT_TARGET), "{name}");
        }
    }
}

/// A fast last filling stage (issue 21: "faster ones: report it, and the physical floor"): 60
/// mm/s over 30 mm, then 100 mm/s to the switchover at 62 mm, hold 3 MPa. The melt's viscous
/// pressure at 100 mm/s already exceeds the holding setpoint at the switchover, and the pump
/// cannot take oil back: the hold's overshoot counted from the switchover has that floor,
/// `x2(switchover)/p_set - 1`. Measured: 3.53 MPa at the switchover, overshoot 17.9 %.
#[test]
fn fast_last_stage_reports_its_pressure_floor() {
    let c = Cycle { stages: vec![(0.06, 0.030), (0.10, 0.035)], ..Cycle::plate() };
    let tr = run::<f64>(&c);
    check_sequence(&tr);
    let ev = tr.event.expect("switchover");
    let peak_hold = tr
        .ticks
        .iter()
        .filter(|tk| tk.out.phase != Phase::Fill)
        .map(|tk| tk.x[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let floor = ev.p / 3.0e6 - 1.0;
    let overshoot = peak_hold / 3.0e6 - 1.0;
    println!(
        "fast last stage: x2 at switchover {:.3} MPa (floor {:.1} %), hold peak {:.3} MPa ({:.1} %)",
        ev.p / 1e6,
        floor * 100.0,
        peak_hold / 1e6,
        overshoot * 100.0
    );
    // the floor exists (the case is the one the issue describes) and the loop adds little
    // to it: the peak is within 2 points of the floor
    assert!(floor > HOLD_OVERSHOOT_TARGET, "{floor}");
    assert!(overshoot <= floor + 0.02, "{overshoot} against the floor {floor}");
}
