//! Every parameter of a run as a flat string map (the MCAP Metadata record).

use crate::closed_loop::SimConfig;
use imm_core::control::GainPolicy;
use imm_core::plant::ImmParams;
use std::collections::BTreeMap;

fn params(m: &mut BTreeMap<String, String>, prefix: &str, p: &ImmParams<f64>) {
    let fields = [
        ("kv", p.kv),
        ("td", p.td),
        ("beta_e", p.beta_e),
        ("vg", p.vg),
        ("a1", p.a1),
        ("dp", p.dp),
        ("ct", p.ct),
        ("bp", p.bp),
        ("k", p.k),
        ("mt", p.mt),
        ("fl", p.fl),
        ("u_min", p.u_min),
        ("u_max", p.u_max),
        ("y_min", p.y_min),
        ("y_max", p.y_max),
    ];
    for (k, v) in fields {
        m.insert(format!("{prefix}.{k}"), format!("{v:e}"));
    }
}

/// `plant.*`, `model.*`, `controller.*`, `timing.*`, `load_step.*`, `noise.*`,
/// `scenario_name` and `scenario` (the scenario text, if given).
pub fn run_metadata(cfg: &SimConfig, scenario_text: Option<&str>) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("scenario_name".into(), cfg.name.clone());
    if let Some(t) = scenario_text {
        m.insert("scenario".into(), t.to_string());
    }
    params(&mut m, "plant", &cfg.plant);
    params(&mut m, "model", &cfg.model);
    let d = &cfg.design;
    let v4 =
        |v: &nalgebra::SVector<f64, 4>| format!("[{:e}, {:e}, {:e}, {:e}]", v[0], v[1], v[2], v[3]);
    m.insert("controller.q".into(), v4(&d.q));
    m.insert("controller.r".into(), format!("{:e}", d.r));
    m.insert("controller.rho".into(), format!("{:e}", d.rho));
    m.insert("controller.n".into(), v4(&d.n));
    m.insert("controller.scale".into(), v4(&d.scale));
    let policy = match d.policy {
        GainPolicy::EveryTick => "every_tick".to_string(),
        GainPolicy::EveryK { k } => format!("every_k (k = {k})"),
        GainPolicy::Warm => "warm".into(),
        GainPolicy::Frozen => "frozen".into(),
        GainPolicy::Schedule => "schedule".into(),
    };
    m.insert("controller.policy".into(), policy);
    m.insert("controller.feedforward".into(), d.feedforward.to_string());
    m.insert("controller.u_min".into(), format!("{:e}", d.u_min));
    m.insert("controller.u_max".into(), format!("{:e}", d.u_max));
    m.insert("controller.refinement_steps".into(), d.riccati.max_refinement_steps.to_string());
    m.insert("timing.h".into(), format!("{:e}", cfg.timing.h));
    m.insert("timing.ts".into(), format!("{:e}", cfg.timing.ts));
    m.insert(
        "timing.t_end".into(),
        format!("{:e}", cfg.timing.t_end.unwrap_or(cfg.profile.duration())),
    );
    for (i, s) in cfg.load_steps.iter().enumerate() {
        m.insert(format!("load_step[{i}]"), format!("t = {:e} s, df = {:e} N", s.t, s.df));
    }
    if let Some(n) = &cfg.noise {
        m.insert("noise.seed".into(), n.seed.to_string());
        m.insert(
            "noise.std".into(),
            format!("[{:e}, {:e}, {:e}, {:e}]", n.std[0], n.std[1], n.std[2], n.std[3]),
        );
    }
    m
}
