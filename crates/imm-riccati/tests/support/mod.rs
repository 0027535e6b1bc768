//! Helpers shared by the integration tests: fixture files, a deterministic generator, and the
//! IMM design of docs/model.md section 6. Each test binary uses a part of them.
#![allow(dead_code)]

use faer::Mat;
use faer::mat;
use serde_json::Value;

/// The JSON file at `path` (relative to this crate's directory), parsed.
pub fn read_json(path: &str) -> Value {
    let path = format!("{}/{path}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {path}: {e}"))
}

/// A matrix stored as a JSON array of rows.
pub fn matrix(v: &Value) -> Mat<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .expect("matrix is an array of rows")
        .iter()
        .map(|row| {
            row.as_array()
                .expect("row is an array")
                .iter()
                .map(|x| x.as_f64().expect("entry is a number"))
                .collect()
        })
        .collect();
    let nc = rows.first().map_or(0, Vec::len);
    Mat::from_fn(rows.len(), nc, |i, j| rows[i][j])
}

/// Uniform numbers in [-1, 1) from the xorshift64 generator with this seed (deterministic).
pub fn xorshift(mut state: u64) -> impl FnMut() -> f64 {
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1_u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// The IMM scaled design of docs/model.md section 6: `(A, B, Q)` with `r = 0.1`, `N = I`
/// (`rho* = 10.0`).
pub fn imm_design() -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let a = mat![
        [-200.0, 0.0, 0.0, 0.0],
        [28.35, -0.158, 0.0, -24.46],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 3100.0, 0.0, -60.0],
    ];
    let b = mat![[333.3], [0.0], [0.0], [0.0]];
    let q = Mat::from_fn(4, 4, |i, j| if i == j { [0.01, 0.1, 1.0, 100.0][i] } else { 0.0 });
    (a, b, q)
}
