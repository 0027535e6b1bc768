//! Channel names, JSON Schemas and the hand-written JSON encoders of the MCAP log.
//!
//! Every channel uses `message_encoding = "json"` with a `jsonschema` schema, which Foxglove
//! decodes without custom code. All quantities are SI: time \[s\], motor speed \[rad/s\],
//! pressure \[Pa\], position \[m\], velocity \[m/s\], voltage \[V\], force \[N\]. Non-finite numbers
//! (e.g. the Riccati residual of a tick without a solve) are written as JSON `null`.
//!
//! The encoders write into a reused `String` with `write!` (no map, no allocation per message);
//! floats use Rust's shortest round-trip formatting (always with a `.` or an exponent), so a
//! reader parses back the exact `f64`.

use core::fmt::{self, Write};

use crate::TickRecord;

/// Topic of the reference channel (x_ref \[SI\], u_ff \[V\]).
pub const TOPIC_REFERENCE: &str = "/reference";
/// Topic of the state channel (x, x_meas \[SI\]).
pub const TOPIC_STATE: &str = "/state";
/// Topic of the control channel (u, u_ff, u_unsat \[V\], saturated).
pub const TOPIC_CONTROL: &str = "/control";
/// Topic of the controller channel (gain, Riccati diagnostics, status, load force \[N\]).
pub const TOPIC_CONTROLLER: &str = "/controller";

/// The four topics, in the order the logger writes them for each tick.
pub const TOPICS: [&str; 4] = [TOPIC_REFERENCE, TOPIC_STATE, TOPIC_CONTROL, TOPIC_CONTROLLER];

/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// Schema names, same order as [`TOPICS`].
pub const SCHEMA_NAMES: [&str; 4] =
    ["imm_control.Reference", "imm_control.State", "imm_control.Control", "imm_control.Controller"];

const STATE_ITEMS: &str = r#""minItems": 4, "maxItems": 4, "items": {"type": "number"}"#;

/// JSON Schema of `/reference`.
pub fn reference_schema() -> String {
    format!(
        r#"{{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imm_control.Reference",
  "description": "Flatness-based reference of one control tick (SI units).",
  "type": "object",
  "properties": {{
    "t": {{"type": "number", "description": "Simulation time [s]"}},
    "x_ref": {{"type": "array", {STATE_ITEMS}, "description": "Reference state x_d: [motor speed rad/s, pressure Pa, position m, velocity m/s]"}},
    "u_ff": {{"type": "number", "description": "Flatness feedforward u_d [V]"}}
  }},
  "required": ["t", "x_ref", "u_ff"]
}}"#
    )
}

/// JSON Schema of `/state`.
pub fn state_schema() -> String {
    format!(
        r#"{{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imm_control.State",
  "description": "Plant state of one control tick (SI units).",
  "type": "object",
  "properties": {{
    "t": {{"type": "number", "description": "Simulation time [s]"}},
    "x": {{"type": "array", {STATE_ITEMS}, "description": "True plant state: [motor speed rad/s, pressure Pa, position m, velocity m/s]"}},
    "x_meas": {{"type": "array", {STATE_ITEMS}, "description": "Measured state given to the controller (true state plus sensor noise), same units as x"}}
  }},
  "required": ["t", "x", "x_meas"]
}}"#
    )
}

/// JSON Schema of `/control`.
pub fn control_schema() -> String {
    r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imm_control.Control",
  "description": "Drive command of one control tick.",
  "type": "object",
  "properties": {
    "t": {"type": "number", "description": "Simulation time [s]"},
    "u": {"type": "number", "description": "Applied (saturated) drive command u [V]"},
    "u_ff": {"type": "number", "description": "Flatness feedforward u_d [V]"},
    "u_unsat": {"type": "number", "description": "Command before saturation [V]"},
    "saturated": {"type": "boolean", "description": "true if the command was clipped to [u_min, u_max]"}
  },
  "required": ["t", "u", "u_ff", "u_unsat", "saturated"]
}"#
    .to_owned()
}

/// JSON Schema of `/controller`.
pub fn controller_schema() -> String {
    format!(
        r#"{{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imm_control.Controller",
  "description": "Controller internals of one control tick.",
  "type": "object",
  "properties": {{
    "t": {{"type": "number", "description": "Simulation time [s]"}},
    "gain": {{"type": "array", {STATE_ITEMS}, "description": "Feedback gain K: [V/(rad/s), V/Pa, V/m, V/(m/s)]"}},
    "riccati_residual": {{"type": ["number", "null"], "description": "Relative residual of the Riccati solution used this tick [1]; null when no solve ran"}},
    "riccati_min_eig": {{"type": ["number", "null"], "description": "Smallest eigenvalue of the Riccati solution H (scaled units); null when no solve ran"}},
    "status": {{"type": "string", "description": "Controller status word (solved, refined, reused, frozen, scheduled, fallback_last_gain, measurement_fault, ...)"}},
    "load_force": {{"type": "number", "description": "Plant load force FL [N]"}},
    "load_estimate": {{"type": ["number", "null"], "description": "Controller's estimate of the load beyond its model's FL [N]; null for the paper's design (no estimator)"}}
  }},
  "required": ["t", "gain", "riccati_residual", "riccati_min_eig", "status", "load_force"]
}}"#
    )
}

/// The four schemas, same order as [`TOPICS`].
pub fn schemas() -> [String; 4] {
    [reference_schema(), state_schema(), control_schema(), controller_schema()]
}

/// Writes `v` as a JSON number (`null` if not finite); the text parses back to the same `f64`.
pub fn write_f64(buf: &mut String, v: f64) -> fmt::Result {
    if v.is_finite() {
        // ryu: the shortest text that parses back to the same f64, always with a `.` or an
        // exponent (`2.0`, `1e-7`), ~5x faster than `core::fmt`.
        buf.push_str(ryu::Buffer::new().format_finite(v));
    } else {
        buf.push_str("null");
    }
    Ok(())
}

fn write_array(buf: &mut String, v: &[f64; 4]) -> fmt::Result {
    buf.push('[');
    for (i, &x) in v.iter().enumerate() {
        if i > 0 {
            buf.push(',');
        }
        write_f64(buf, x)?;
    }
    buf.push(']');
    Ok(())
}

fn write_json_str(buf: &mut String, s: &str) -> fmt::Result {
    buf.push('"');
    for c in s.chars() {
        match c {
            '"' => buf.push_str("\\\""),
            '\\' => buf.push_str("\\\\"),
            c if (c as u32) < 0x20 => write!(buf, "\\u{:04x}", c as u32)?,
            c => buf.push(c),
        }
    }
    buf.push('"');
    Ok(())
}

fn key(buf: &mut String, first: bool, name: &str) {
    buf.push_str(if first { "{\"" } else { ",\"" });
    buf.push_str(name);
    buf.push_str("\":");
}

/// Encodes the `/reference` message of `rec` into `buf` (cleared first).
pub fn encode_reference(buf: &mut String, rec: &TickRecord) -> fmt::Result {
    buf.clear();
    key(buf, true, "t");
    write_f64(buf, rec.t)?;
    key(buf, false, "x_ref");
    write_array(buf, &rec.x_ref)?;
    key(buf, false, "u_ff");
    write_f64(buf, rec.u_ff)?;
    buf.push('}');
    Ok(())
}

/// Encodes the `/state` message of `rec` into `buf` (cleared first).
pub fn encode_state(buf: &mut String, rec: &TickRecord) -> fmt::Result {
    buf.clear();
    key(buf, true, "t");
    write_f64(buf, rec.t)?;
    key(buf, false, "x");
    write_array(buf, &rec.x)?;
    key(buf, false, "x_meas");
    write_array(buf, &rec.x_meas)?;
    buf.push('}');
    Ok(())
}

/// Encodes the `/control` message of `rec` into `buf` (cleared first).
pub fn encode_control(buf: &mut String, rec: &TickRecord) -> fmt::Result {
    buf.clear();
    key(buf, true, "t");
    write_f64(buf, rec.t)?;
    key(buf, false, "u");
    write_f64(buf, rec.u)?;
    key(buf, false, "u_ff");
    write_f64(buf, rec.u_ff)?;
    key(buf, false, "u_unsat");
    write_f64(buf, rec.u_unsat)?;
    key(buf, false, "saturated");
    buf.push_str(if rec.saturated { "true" } else { "false" });
    buf.push('}');
    Ok(())
}

/// Encodes the `/controller` message of `rec` into `buf` (cleared first).
pub fn encode_controller(buf: &mut String, rec: &TickRecord) -> fmt::Result {
    buf.clear();
    key(buf, true, "t");
    write_f64(buf, rec.t)?;
    key(buf, false, "gain");
    write_array(buf, &rec.gain)?;
    key(buf, false, "riccati_residual");
    write_f64(buf, rec.riccati_residual)?;
    key(buf, false, "riccati_min_eig");
    write_f64(buf, rec.riccati_min_eig)?;
    key(buf, false, "status");
    write_json_str(buf, rec.status)?;
    key(buf, false, "load_force");
    write_f64(buf, rec.load_force)?;
    key(buf, false, "load_estimate");
    write_f64(buf, rec.load_estimate)?;
    buf.push('}');
    Ok(())
}

/// Encoders, same order as [`TOPICS`].
pub const ENCODERS: [fn(&mut String, &TickRecord) -> fmt::Result; 4] =
    [encode_reference, encode_state, encode_control, encode_controller];

#[cfg(test)]
mod tests {
    use super::*;

    fn rec() -> TickRecord {
        TickRecord {
            t: 0.001,
            x: [1.5, 2.0e7, 0.012, -0.03],
            x_meas: [1.5, 2.0e7, 0.012, -0.03],
            x_ref: [1e-300, 1e20, -0.0, 0.0],
            u: 1.0,
            u_ff: 0.1,
            u_unsat: f64::NAN,
            saturated: true,
            gain: [1e-9, 2e-7, 3.0, 4.0],
            riccati_residual: f64::NAN,
            riccati_min_eig: f64::INFINITY,
            status: "so\"lved\n",
            load_force: 1e4,
            load_estimate: f64::NAN,
        }
    }

    #[test]
    fn encoded_messages_parse_and_round_trip() {
        let r = rec();
        let mut buf = String::new();
        for enc in ENCODERS {
            enc(&mut buf, &r).unwrap();
            let v: serde_json::Value = serde_json::from_str(&buf).unwrap();
            assert_eq!(v["t"].as_f64(), Some(0.001));
        }
        encode_reference(&mut buf, &r).unwrap();
        let v: serde_json::Value = serde_json::from_str(&buf).unwrap();
        let xr: Vec<f64> =
            v["x_ref"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(xr, vec![1e-300, 1e20, 0.0, 0.0]);
        encode_controller(&mut buf, &r).unwrap();
        let v: serde_json::Value = serde_json::from_str(&buf).unwrap();
        assert!(v["riccati_residual"].is_null());
        assert!(v["riccati_min_eig"].is_null());
        assert_eq!(v["status"], "so\"lved\n");
        assert_eq!(v["gain"][0].as_f64(), Some(1e-9));
    }

    #[test]
    fn schemas_are_json() {
        for s in schemas() {
            let v: serde_json::Value = serde_json::from_str(&s).unwrap();
            assert_eq!(v["type"], "object");
        }
    }
}
