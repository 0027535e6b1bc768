//! Injection cycles (scenario `[cycle]`, issue 21): the scenario tables name their bad fields,
//! and the shipped cycles meet the targets, nominally and with the melt's bulk modulus
//! and the flow resistances 30 % off the controller's model.

use imm_sim::metrics::CycleMetrics;
use imm_sim::scenario::{Scenario, parse};
use imm_sim::shipped::shipped;
use imm_sim::{TickRecord, simulate_recorded};
use rayon::prelude::*;

/// The velocity target: `fill_velocity_rmse` <= 1 mm/s.
const FILL_VELOCITY_RMSE_MAX: f64 = 1e-3;
/// The stage target: each stage change within 0.1 mm of its stroke.
const STAGE_TOL: f64 = 1e-4;
/// The switchover target by stroke: within 0.1 mm of the set stroke.
const SWITCHOVER_STROKE_TOL: f64 = 1e-4;
/// The switchover target by pressure: within 1 % of the set pressure.
const SWITCHOVER_PRESSURE_TOL: f64 = 0.01;
/// The overshoot target (last fill stage at most 30 mm/s in every shipped cycle).
const HOLD_OVERSHOOT_MAX: f64 = 0.03;
/// The hold target: RMSE after 50 ms at most 1 % of the setpoint.
const HOLD_RMSE_FRACTION: f64 = 0.01;
/// The pressure-limit target: never more than 2 % above `p_max`.
const P_MAX_FRACTION: f64 = 1.02;
/// The mismatch of the issue: the plant's bulk modulus and flow resistances 30 % off the
/// model's.
const MISMATCH: f64 = 0.3;

fn err_field(text: &str) -> (Option<String>, String) {
    match parse(text, "test.toml", "test") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => (e.field().map(str::to_owned), e.to_string()),
    }
}

const BASE: &str = "[plant]\nfl = 0.0\n[controller]\ndesign = \"robust\"\n[reference]\n\
                    stages = [[0.06, 0.040], [0.03, 0.025]]\n";
const CYCLE: &str = "[cycle]\nswitchover_stroke = 0.062\nhold = [[3.0e6, 0.5]]\n";

#[test]
fn cycle_tables_parse_and_bad_fields_are_named() {
    let ok = parse(
        &format!("{BASE}[process]\nbeta_m = 1.2e9\n[model_process]\nr0 = 4e11\n{CYCLE}"),
        "t",
        "t",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let c = ok.config.cycle.as_ref().unwrap();
    assert_eq!(c.process.beta_m, 1.2e9);
    assert_eq!(c.model_process.beta_m, 1.2e9, "model_process defaults to [process]");
    assert_eq!(c.model_process.r0, 4e11);
    assert_eq!(c.process.r0, imm_core::process::ProcessParams::<f64>::default().r0);
    assert_eq!(c.hold_blend, 0.03);
    assert_eq!(c.stroke_delta, 5e-5);
    assert_eq!(c.switchover_stroke, Some(0.062));
    // the melt is the load: FL defaults to 0 in a cycle (plant and model), as given otherwise
    let no_fl = parse(&format!("{}{CYCLE}", BASE.replace("fl = 0.0\n", "")), "t", "t").unwrap();
    assert_eq!((no_fl.config.plant.fl, no_fl.config.model.fl), (0.0, 0.0));
    let fl =
        parse(&format!("{}{CYCLE}", BASE.replace("fl = 0.0", "fl = 500.0")), "t", "t").unwrap();
    assert_eq!((fl.config.plant.fl, fl.config.model.fl), (500.0, 500.0));
    // the last stage runs on until the switchover
    assert!(ok.config.profile.sample(10.0).y[1] > 0.0);
    // an explicit stop and a setpoint reference are accepted (read over stroke like stages)
    for r in ["stop = true\n", "stop = false\n"] {
        let text =
            format!("{}{CYCLE}", BASE.replace("[reference]\n", &format!("[reference]\n{r}")));
        let scn = parse(&text, "t", "t").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(scn.config.profile.sample(10.0).y[1] == 0.0, r.contains("true"));
    }
    let text = format!("[controller]\ndesign = \"robust\"\n[reference]\nsetpoint = 0.03\n{CYCLE}");
    parse(&text, "t", "t").unwrap_or_else(|e| panic!("{e}"));

    let cases: &[(&str, &str)] = &[
        ("[reference]\nstages = [[0.06, 0.04]]\n[process]\nbeta_m = 1e9\n", "process"),
        ("[reference]\nstages = [[0.06, 0.04]]\n[model_process]\nr0 = 1e11\n", "model_process"),
        (&format!("{}{CYCLE}", BASE.replace("robust", "robust_lqr")), "controller.design"),
        (&format!("{}{CYCLE}", BASE.replace("design = \"robust\"\n", "")), "controller.design"),
        (&format!("{BASE}[cycle]\nhold = [[3.0e6, 0.5]]\n"), "cycle"),
        (&format!("{BASE}[cycle]\nswitchover_stroke = 0.062\n"), "cycle.hold"),
        (&format!("{BASE}[cycle]\nswitchover_stroke = 0.062\nhold = []\n"), "cycle.hold"),
        (
            &format!(
                "{BASE}[cycle]\nswitchover_stroke = 0.062\nhold = [[3e6, 0.2], [-1.0, 0.2]]\n"
            ),
            "cycle.hold[1]",
        ),
        (
            &format!("{BASE}[cycle]\nswitchover_stroke = -0.06\nhold = [[3e6, 0.5]]\n"),
            "cycle.switchover_stroke",
        ),
        (
            &format!("{BASE}[cycle]\nswitchover_stroke = 0.2\nhold = [[3e6, 0.5]]\n"),
            "cycle.switchover_stroke",
        ),
        (
            &format!("{BASE}[cycle]\nswitchover_pressure = 0.0\nhold = [[3e6, 0.5]]\n"),
            "cycle.switchover_pressure",
        ),
        (
            &format!("{BASE}[cycle]\nswitchover_time = inf\nhold = [[3e6, 0.5]]\n"),
            "cycle.switchover_time",
        ),
        (&format!("{BASE}{CYCLE}hold_blend = 0.0\n"), "cycle.hold_blend"),
        // a stage shorter than its blend (the holding profile's own check)
        (
            &format!(
                "{BASE}[cycle]\nswitchover_stroke = 0.062\nhold = [[3e6, 0.5], [3.5e6, 0.01]]\n"
            ),
            "cycle.hold[1]",
        ),
        (&format!("{BASE}{CYCLE}stroke_delta = -1e-5\n"), "cycle.stroke_delta"),
        (&format!("{BASE}[process]\nbeta_m = -1.0\n{CYCLE}"), "process.beta_m"),
        (&format!("{BASE}[process]\nknee = 1.5\n{CYCLE}"), "process.knee"),
        (&format!("{BASE}[model_process]\nr0 = 0.0\n{CYCLE}"), "model_process.r0"),
        // the antechamber runs out of melt before the switchover stroke
        (&format!("{BASE}[process]\nv_s0 = 1.5e-5\n{CYCLE}"), "process.v_s0"),
        (&format!("{}{CYCLE}", BASE.replace("fl = 0.0", "fl = 0.0\nflow_c = 1e4")), "plant.flow_c"),
    ];
    for (text, field) in cases {
        let (f, msg) = err_field(text);
        assert_eq!(f.as_deref(), Some(*field), "{msg}\n{text}");
    }
    // the MCAP metadata records the process and the cycle
    let m = imm_sim::metadata::run_metadata(&ok.config, None);
    assert_eq!(m["process.beta_m"], "1.2e9");
    assert_eq!(m["model_process.r0"], "4e11");
    assert_eq!(m["cycle.switchover_stroke"], "6.2e-2");
    assert_eq!(m["cycle.switchover_pressure"], "none");
    assert_eq!(m["cycle.hold"], "[[3e6, 5e-1]]");
    assert_eq!(m["controller.design"], "robust");
    let plain =
        imm_sim::metadata::run_metadata(&shipped("robust_vd1").unwrap().unwrap().config, None);
    assert!(!plain.contains_key("process.beta_m") && !plain.contains_key("cycle.hold"));
    // unknown fields of the new tables are named by the parser
    for (text, name) in [
        (format!("{BASE}{CYCLE}switchover = 0.06\n"), "switchover"),
        (format!("{BASE}[process]\nbeta = 1e9\n{CYCLE}"), "beta"),
        (format!("{BASE}[model_process]\nr2 = 1e9\n{CYCLE}"), "r2"),
    ] {
        let (_, msg) = err_field(&text);
        assert!(msg.contains(name), "{msg}");
    }
}

/// Where the 30 % mismatch is put: the model off the nominal plant, or the plant off the
/// nominal model. Either way the plant's `beta_m` and `r0, r1` are the model's times the
/// case's factors.
#[derive(Clone, Copy, Debug)]
enum Side {
    Model,
    Plant,
}

/// `scn` with the plant's `beta_m` and `r0, r1` the model's times `fb`, `fr`.
fn mismatched(mut scn: Scenario, side: Side, fb: f64, fr: f64) -> Scenario {
    let c = scn.config.cycle.as_mut().unwrap();
    let p = match side {
        Side::Model => &mut c.model_process,
        Side::Plant => &mut c.process,
    };
    let (kb, kr) = match side {
        Side::Model => (1.0 / fb, 1.0 / fr),
        Side::Plant => (fb, fr),
    };
    p.beta_m *= kb;
    p.r0 *= kr;
    p.r1 *= kr;
    scn
}

/// Nominal, then the plant's beta_m and R 30 % off the model's, each alone and both together,
/// with the mismatch on either side.
fn cases() -> Vec<(Side, f64, f64)> {
    let (lo, hi) = (1.0 - MISMATCH, 1.0 + MISMATCH);
    let off = [(lo, 1.0), (hi, 1.0), (1.0, lo), (1.0, hi), (lo, lo), (lo, hi), (hi, lo), (hi, hi)];
    let mut v = vec![(Side::Model, 1.0, 1.0)];
    for side in [Side::Model, Side::Plant] {
        v.extend(off.iter().map(|&(fb, fr)| (side, fb, fr)));
    }
    v
}

fn run(scn: &Scenario) -> (CycleMetrics, Vec<TickRecord>, u64, (f64, f64)) {
    let (res, recs) = simulate_recorded(scn.config.clone()).unwrap_or_else(|e| panic!("{e}"));
    let u = (res.metrics.u_applied_min, res.metrics.u_applied_max);
    (res.cycle.expect("a cycle run has cycle metrics"), recs, res.metrics.ticks, u)
}

/// Checks every target of the issue on one run; returns a line of its figures.
fn check(what: &str, scn: &Scenario, velocity_bound: Option<f64>) -> String {
    let (m, recs, ticks, (u_lo, u_hi)) = run(scn);
    let cfg = &scn.config;
    let c = cfg.cycle.as_ref().unwrap();
    // drive limits honoured
    assert!(u_lo >= cfg.design.u_min && u_hi <= cfg.design.u_max, "{what}: u in [{u_lo}, {u_hi}]");
    // the run went through fill and hold to the end of the holding profile
    let hold = m.phase_times.hold.unwrap_or_else(|| panic!("{what}: never switched over"));
    assert!(
        (hold[1] - hold[0] - c.hold_duration()).abs() <= 2.0 * cfg.timing.ts,
        "{what}: hold {hold:?}"
    );
    assert_eq!(recs.last().map(|r| r.phase), Some("done"), "{what}");
    assert_eq!(ticks as usize, recs.len());
    if let Some(bound) = velocity_bound {
        assert!(m.fill_velocity_rmse <= bound, "{what}: {}", m.fill_velocity_rmse);
    }
    // stage changes: one per stage start before the switchover
    let starts: Vec<f64> = {
        let stages = scn_stages(scn);
        let mut y = 0.0;
        let mut v = Vec::new();
        for s in &stages[..stages.len() - 1] {
            y += s;
            v.push(y);
        }
        v.into_iter().filter(|y| *y < m.switchover_position).collect()
    };
    assert_eq!(m.stage_positions.len(), starts.len(), "{what}: {:?}", m.stage_positions);
    let stage_err =
        m.stage_positions.iter().zip(&starts).map(|(y, s)| (y - s).abs()).fold(0.0, f64::max);
    assert!(stage_err <= STAGE_TOL, "{what}: stage error {stage_err}");
    let sw = match m.switchover_mode {
        Some("stroke") => {
            let s = c.switchover_stroke.unwrap();
            let e = m.switchover_position - s;
            assert!(e.abs() <= SWITCHOVER_STROKE_TOL, "{what}: switchover {e} m off");
            format!("{:+.4} mm", e * 1e3)
        }
        Some("pressure") => {
            let p = c.switchover_pressure.unwrap();
            let e = m.switchover_pressure / p - 1.0;
            assert!(e.abs() <= SWITCHOVER_PRESSURE_TOL, "{what}: switchover {e} off");
            format!("{:+.3} %", e * 1e2)
        }
        other => panic!("{what}: switchover by {other:?}"),
    };
    assert!(
        m.hold_pressure_overshoot <= HOLD_OVERSHOOT_MAX,
        "{what}: {}",
        m.hold_pressure_overshoot
    );
    let p_min = c.hold.iter().map(|s| s[0]).fold(f64::INFINITY, f64::min);
    assert!(m.hold_pressure_rmse <= HOLD_RMSE_FRACTION * p_min, "{what}: {}", m.hold_pressure_rmse);
    let p_max = cfg.robust.as_ref().and_then(|r| r.constrained).map_or(f64::INFINITY, |c| c.p_max);
    if p_max.is_finite() {
        assert!(m.peak_pressure <= P_MAX_FRACTION * p_max, "{what}: peak {}", m.peak_pressure);
    }
    format!(
        "{what}: fill {:.4} mm/s, stage {:.4} mm, switchover {sw}, overshoot {:.3} %, hold rmse {:.4} % of {p_min:e}, peak {:.4e} Pa",
        m.fill_velocity_rmse * 1e3,
        stage_err * 1e3,
        m.hold_pressure_overshoot * 1e2,
        m.hold_pressure_rmse / p_min * 1e2,
        m.peak_pressure
    )
}

/// The stage strokes of a scenario's `[reference] stages` \[m\].
fn scn_stages(scn: &Scenario) -> Vec<f64> {
    let v: toml::Value = toml::from_str(&scn.text).unwrap();
    v["reference"]["stages"].as_array().unwrap().iter().map(|s| s[1].as_float().unwrap()).collect()
}

/// Every target on every case of [`cases`], the fill velocity RMSE off nominal bounded by
/// `velocity_off_nominal` (the target [`FILL_VELOCITY_RMSE_MAX`] on the nominal case).
fn targets(name: &str, velocity_off_nominal: f64) {
    targets_of(name, &shipped(name).unwrap().unwrap(), velocity_off_nominal);
}

/// [`targets`] on the scenario `base` (named `name` in the messages).
fn targets_of(name: &str, base: &Scenario, velocity_off_nominal: f64) {
    let lines: Vec<String> = cases()
        .into_par_iter()
        .map(|(side, fb, fr)| {
            let nominal = fb == 1.0 && fr == 1.0;
            let what = format!("{name} plant/model beta_m x{fb} R x{fr} ({side:?} off)");
            let bound = if nominal { FILL_VELOCITY_RMSE_MAX } else { velocity_off_nominal };
            check(&what, &mismatched(base.clone(), side, fb, fr), Some(bound))
        })
        .collect();
    for l in lines {
        println!("{l}");
    }
}

#[test]
fn plate_two_stage_meets_the_targets() {
    targets("cycle_plate_two_stage", FILL_VELOCITY_RMSE_MAX);
}

/// The five-stage cycle with its pressure limit: every target on every case, the fill
/// velocity included. Measured: nominally 0.5643 mm/s outside the limit, at most 0.910 mm/s
/// over the 16 cases (plant/model `beta_m` x0.7 with the plant off the nominal model: the
/// exit from the pressure limit into the 100 -> 50 mm/s deceleration, the pump at `u_min`),
/// stages within 0.043 mm. Without the controller's resistance identification and stage gate
/// the worst case was plant/model `beta_m` x1.3 and `R` x0.7 with the model off the nominal
/// plant, 1.042 mm/s (0.707 with them).
#[test]
fn five_stage_with_pressure_limit_meets_the_targets() {
    targets("cycle_five_stage_plim", FILL_VELOCITY_RMSE_MAX);
}

/// An unshipped cycle into another cavity: a thicker plate (`v_c` 2.4e-5 m^3, full at 76.4 mm;
/// `r1` 3e11 Pa s/m^3), 50 / 90 / 40 mm/s over 20 / 30 / 22 mm with `p_max` 1.9 MPa (the 90
/// mm/s stage is held by it), switchover at 73 mm, a rising hold 1.7 / 1.85 MPa x 0.3 s: every
/// target on every case. Measured: nominally 0.4350 mm/s, at most 0.7327 mm/s over the 16
/// cases, stages within 0.045 mm (without the resistance identification and the stage gate
/// 0.3850, 0.7858 and 0.079 mm).
#[test]
fn unshipped_thick_cavity_with_a_pressure_limit_meets_the_targets() {
    let text = "[plant]\nfl = 0.0\n[controller]\ndesign = \"robust\"\np_max = 1.9e6\n\
                [reference]\nstages = [[0.05, 0.02], [0.09, 0.03], [0.04, 0.022]]\nblend = 0.03\n\
                [process]\nv_c = 2.4e-5\nr1 = 3.0e11\n\
                [cycle]\nswitchover_stroke = 0.073\nhold = [[1.7e6, 0.3], [1.85e6, 0.3]]\n";
    let base = parse(text, "thick.toml", "thick").unwrap_or_else(|e| panic!("{e}"));
    targets_of("thick cavity", &base, FILL_VELOCITY_RMSE_MAX);
}

#[test]
fn pressure_switchover_meets_the_targets() {
    targets("cycle_pressure_switchover", FILL_VELOCITY_RMSE_MAX);
}

#[test]
fn rising_hold_profile_meets_the_targets() {
    targets("cycle_hold_profile", FILL_VELOCITY_RMSE_MAX);
}

#[test]
fn cycle_log_carries_phase_and_process_states_and_plots() {
    let dir = std::env::temp_dir().join(format!("imm-sim-cycle-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scn = shipped("cycle_pressure_switchover").unwrap().unwrap();
    let mcap = dir.join("cycle.mcap");
    let (res, recs) = imm_sim::run::run_scenario(&scn, Some(&mcap), &Default::default()).unwrap();
    let log = imm_sim::log::read_log(&mcap).unwrap();
    let meta = log.metadata_named(imm_sim::log::METADATA_NAME).unwrap();
    assert_eq!(meta["cycle.switchover_pressure"], "2.5e6");
    assert_eq!(meta["process.v_c"], "2e-5");
    let ctl: Vec<_> = log.messages.iter().filter(|m| m.channel == "/controller").collect();
    let state: Vec<_> = log.messages.iter().filter(|m| m.channel == "/state").collect();
    assert_eq!((ctl.len(), state.len()), (recs.len(), recs.len()));
    for (m, r) in ctl.iter().zip(&recs) {
        assert_eq!(m.value["phase"], r.phase);
        assert_eq!(m.value["stage"].as_u64(), Some(u64::from(r.stage)));
        assert_eq!(m.value["pressure_limited"].as_bool(), Some(r.pressure_limited));
    }
    let last = state.last().unwrap();
    assert_eq!(last.value["v_f"].as_f64(), Some(recs.last().unwrap().v_f));
    assert!(last.value["p_c"].as_f64().unwrap() > 0.0, "the cavity is full and compressed");
    // the run ends with the holding profile, one tick reporting done
    let c = res.cycle.unwrap();
    assert_eq!(c.switchover_mode, Some("pressure"));
    assert_eq!(recs.iter().filter(|r| r.phase == "done").count(), 1);
    let png = dir.join("cycle.png");
    assert!(imm_sim::plot::plot_log(&mcap, &png).unwrap().is_none());
    assert!(std::fs::metadata(&png).unwrap().len() > 20_000);
    let svg = dir.join("cycle.svg");
    imm_sim::plot::plot_log(&mcap, &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.contains("set stroke (stage, switchover)") && text.contains("velocity over stroke")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn time_switchover_and_a_fill_that_never_switches() {
    let text = format!("{BASE}[cycle]\nswitchover_time = 0.5\nhold = [[2.0e6, 0.2]]\n");
    let scn = parse(&text, "t", "t").unwrap();
    let (m, recs, _, _) = run(&scn);
    assert_eq!(m.switchover_mode, Some("time"));
    let hold = m.phase_times.hold.unwrap();
    assert!((m.phase_times.fill[1] - 0.5).abs() <= scn.config.timing.ts, "{:?}", m.phase_times);
    assert!((hold[1] - hold[0] - 0.2).abs() <= 2.0 * scn.config.timing.ts, "{hold:?}");
    assert_eq!(recs.last().unwrap().phase, "done");
    // a pressure the capped fill never reaches: the run ends at t_end, still filling
    let text = format!(
        "{}[timing]\nt_end = 0.4\n[cycle]\nswitchover_pressure = 9e6\nhold = [[3.0e6, 0.5]]\n",
        BASE.replace("design = \"robust\"", "design = \"robust\"\np_max = 2.0e6")
    );
    let scn = parse(&text, "t", "t").unwrap();
    let (m, recs, _, _) = run(&scn);
    assert!(m.switchover_mode.is_none() && m.phase_times.hold.is_none());
    assert!(m.hold_pressure_rmse.is_nan() && m.hold_pressure_overshoot.is_nan());
    assert!(recs.iter().all(|r| r.phase == "fill"));
    assert_eq!(recs.len(), 800);
    assert!(m.peak_fill_pressure <= P_MAX_FRACTION * 2.0e6, "{}", m.peak_fill_pressure);
    // the default end: 10 x the profile's duration plus the holding profile
    let c = shipped("cycle_plate_two_stage").unwrap().unwrap().config;
    let t_end = imm_sim::cycle::default_t_end(c.cycle.as_ref().unwrap(), &c.profile);
    assert!((t_end - (10.0 * c.profile.duration() + 0.5)).abs() < 1e-12);
}

/// The plate cycle with `robust_noise`'s sensor noise, without a velocity sensor, and both:
/// every target holds (the metrics are of the true state).
#[test]
fn plate_cycle_with_noise_and_without_velocity_sensor_meets_the_targets() {
    let base = shipped("cycle_plate_two_stage").unwrap().unwrap().text;
    let noise = "[noise]\nseed = 1\nstd = [0.5, 2e4, 1e-5, 1e-4]\n";
    let variants = [
        ("noise", format!("{noise}[estimator]\nmeas_std = [0.5, 2e4, 1e-5, 1e-4]\n")),
        (
            "no velocity sensor",
            "[estimator]\nsensors = [\"speed\", \"pressure\", \"position\"]\n".to_owned(),
        ),
        (
            "noise, no velocity sensor",
            format!(
                "{noise}[estimator]\nsensors = [\"speed\", \"pressure\", \"position\"]\n\
                 meas_std = [0.5, 2e4, 1e-5, 1e-4]\n"
            ),
        ),
    ];
    for (what, extra) in variants {
        let scn = parse(&format!("{base}\n{extra}"), what, "cycle_plate_two_stage").unwrap();
        println!(
            "{}",
            check(&format!("cycle_plate_two_stage, {what}"), &scn, Some(FILL_VELOCITY_RMSE_MAX))
        );
    }
}

#[test]
fn cli_prints_the_cycle_keys_and_names_a_bad_field() {
    let exe = env!("CARGO_BIN_EXE_imm-sim");
    let out = std::process::Command::new(exe)
        .args(["run", "cycle_plate_two_stage", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["schema_version"], 1);
    for k in [
        "phase_times",
        "switchover_position",
        "switchover_mode",
        "fill_velocity_rmse",
        "stage_positions",
        "peak_pressure",
        "hold_pressure_rmse",
        "hold_pressure_overshoot",
    ] {
        assert!(v.get(k).is_some_and(|x| !x.is_null()), "{k}");
    }
    assert!(v["phase_times"]["fill"][1].as_f64() == v["phase_times"]["hold"][0].as_f64());
    assert_eq!(v["switchover_mode"], "stroke");
    let dir = std::env::temp_dir().join(format!("imm-sim-cycle-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, format!("{}{CYCLE}", BASE.replace("robust", "paper"))).unwrap();
    let out = std::process::Command::new(exe).args(["run"]).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.design"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A 100 mm/s last stage arrives above the 3 MPa setpoint (the issue's "faster ones: report
/// it"): 3.5326 MPa at switchover, `hold_pressure_overshoot` 17.91 % (the peak just after
/// the switchover, above the arrival `x2(switchover)/p_1 - 1` = 17.75 %), the settled one the
/// hold loop's own, 0.34 %.
#[test]
fn fast_last_stage_reports_its_arrival_pressure() {
    let text = format!(
        "{}{CYCLE}",
        BASE.replace("[[0.06, 0.040], [0.03, 0.025]]", "[[0.06, 0.030], [0.10, 0.035]]")
    );
    let (m, _, _, _) = run(&parse(&text, "t", "t").unwrap());
    let arrival = m.switchover_pressure / 3.0e6 - 1.0;
    println!(
        "100 mm/s last stage: x2 at switchover {:.4} MPa, overshoot {:.3} %, settled {:.3} %",
        m.switchover_pressure * 1e-6,
        m.hold_pressure_overshoot * 1e2,
        m.hold_pressure_overshoot_settled * 1e2
    );
    assert!(arrival > HOLD_OVERSHOOT_MAX, "{arrival}");
    // the pressure keeps rising just after the switchover (the screw decelerating into the
    // oil column): the overshoot is the cycle's peak, at least the arrival
    assert!(m.hold_pressure_overshoot >= arrival, "{}", m.hold_pressure_overshoot);
    let peak = m.peak_pressure / 3.0e6 - 1.0;
    assert!(
        (m.hold_pressure_overshoot - peak).abs() <= 1e-12,
        "{} {peak}",
        m.hold_pressure_overshoot
    );
    assert!(m.hold_pressure_overshoot_settled <= HOLD_OVERSHOOT_MAX);
}
