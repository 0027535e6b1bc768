//! Scenario files: every shipped one loads, and every kind of bad field is named.

use imm_sim::scenario::parse;
use imm_sim::shipped::{SHIPPED, shipped};

fn err(text: &str) -> String {
    match parse(text, "test.toml", "test") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

const REF: &str = "[reference]\nstages = [[0.04, 0.01], [0.1, 0.04]]\n";

#[test]
fn every_shipped_scenario_loads_from_disk_and_embedded() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios");
    let mut on_disk = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            imm_sim::scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            on_disk += 1;
        }
    }
    assert_eq!(on_disk, SHIPPED.len(), "every file in scenarios/ is shipped in the binary");
    for (name, _) in SHIPPED {
        let s = shipped(name).unwrap().unwrap();
        assert_eq!(&s.config.name, name);
    }
}

#[test]
fn unknown_fields_are_named() {
    let e = err(&format!("{REF}[plant]\nkvv = 3.0\n"));
    assert!(e.contains("kvv"), "{e}");
    let e = err(&format!("{REF}[controler]\nr = 0.1\n"));
    assert!(e.contains("controler"), "{e}");
    let e = err(&format!("{REF}[[load_step]]\nt = 0.9\ndf = 3e3\nforce = 1.0\n"));
    assert!(e.contains("force"), "{e}");
}

#[test]
fn ill_typed_fields_are_named() {
    let e = err(&format!("{REF}[plant]\nkv = \"fast\"\n"));
    assert!(e.contains("kv"), "{e}");
    let e = err(&format!("{REF}[controller]\nq = [1.0, 2.0]\n"));
    assert!(e.contains("q"), "{e}");
    let e = err(&format!("{REF}[controller]\npolicy = \"sometimes\"\n"));
    assert!(e.contains("policy") || e.contains("sometimes"), "{e}");
    let e = err(&format!("{REF}[timing]\nts = true\n"));
    assert!(e.contains("ts"), "{e}");
}

#[test]
fn invalid_values_are_named() {
    let cases = [
        (format!("{REF}[plant]\nkv = -1.0\n"), "plant.kv"),
        (format!("{REF}[plant]\nbeta_e = nan\n"), "plant.beta_e"),
        (format!("{REF}[plant]\nmt = 0.0\n"), "plant.mt"),
        (format!("{REF}[model]\nmt = inf\n"), "model.mt"),
        (format!("{REF}[plant]\ny_min = -2.0\n"), "plant.vg + a1*y"),
        (format!("{REF}[controller]\nr = 0.0\n"), "controller.r"),
        (format!("{REF}[controller]\nq = [0.01, -0.1, 1.0, 100.0]\n"), "controller.q"),
        (format!("{REF}[controller]\nrho = 5.0\n"), "controller.rho"),
        (format!("{REF}[controller]\nscale = [60.0, 0.0, 0.1, 0.1]\n"), "controller.scale"),
        (format!("{REF}[controller]\npolicy = \"every_k\"\nk = 0\n"), "controller.k"),
        (format!("{REF}[controller]\nk = 5\n"), "controller.k"),
        (format!("{REF}[timing]\nts = 3.3e-4\n"), "timing.ts"),
        (format!("{REF}[timing]\nh = -1e-4\n"), "timing.h"),
        (format!("{REF}[noise]\nstd = [0.0, -1.0, 0.0, 0.0]\n"), "noise.std[1]"),
        ("[reference]\nstages = [[0.04, 0.01], [0.1, 0.001]]\n".to_string(), "reference.stages[1]"),
        ("[reference]\nsetpoint = 0.05\nduration = 0.01\n".to_string(), "reference.duration"),
        ("[reference]\nstages = [[0.04, 0.01]]\nblend = 0.0\n".to_string(), "reference.blend"),
        ("[reference]\n".to_string(), "reference"),
    ];
    for (text, field) in cases {
        let e =
            parse(&text, "test.toml", "test").err().unwrap_or_else(|| panic!("accepted:\n{text}"));
        assert_eq!(e.field(), Some(field), "{e}");
        assert!(e.to_string().contains(field), "{e}");
    }
}

#[test]
fn rho_below_critical_reports_rho_star() {
    let e = err(&format!("{REF}[controller]\nrho = 9.0\n"));
    // rho* of the default design is 10.0 (docs/model.md section 6)
    assert!(e.contains("rho*"), "{e}");
}
