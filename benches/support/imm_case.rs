//! The IMM Riccati case shared by `benches/riccati.rs` and `examples/riccati_profile.rs` (the
//! instruction counts of the profile are of exactly the benchmark's calls): the scaled design of
//! docs/model.md section 6 at the design point, its neighbour one control tick away, and a stroke of
//! such ticks.

use imm_control::core::riccati::hinf_quadratic;
use imm_control::core::{ImmParams, ImmServo, StateScaling};
use nalgebra::{SMatrix, SVector};

/// The design point (motor speed rad/s, pressure Pa, position m, velocity m/s).
pub const X0: [f64; 4] = [51.87, 3.097e6, 0.05, 0.1];
/// One control tick's change of the operating point (0.5 ms at 100 mm/s).
pub const TICK: [f64; 4] = [0.03, 1e3, 5e-5, 1e-4];

/// The scaled linearisation `(A, B)` at `x`.
pub fn imm(x: SVector<f64, 4>) -> (SMatrix<f64, 4, 4>, SMatrix<f64, 4, 1>) {
    let plant = ImmServo::new(ImmParams::<f64>::default()).expect("default parameters are valid");
    let lin = StateScaling::<f64, 4>::imm_default().scale_linearization(&plant.jacobian(&x));
    (lin.a, lin.b)
}

/// `(A, A at the neighbouring tick, S, Q)` of the design: `Qs`, `r = 0.1`, `rho = 15`, `N = I`.
pub fn design() -> (SMatrix<f64, 4, 4>, SMatrix<f64, 4, 4>, SMatrix<f64, 4, 4>, SMatrix<f64, 4, 4>)
{
    let (a, b) = imm(SVector::from(X0));
    let (a2, _) = imm(SVector::from(X0) + SVector::from(TICK));
    let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
    let s =
        hinf_quadratic(&b, 0.1, 15.0, &SMatrix::<f64, 4, 4>::identity()).expect("valid weights");
    (a, a2, s, q)
}

/// The A matrices of 101 operating points one control tick apart along a stroke, from the
/// design point in steps of [`TICK`].
pub fn stroke() -> Vec<SMatrix<f64, 4, 4>> {
    (0..=100).map(|k| imm(SVector::from(X0) + SVector::from(TICK) * f64::from(k)).0).collect()
}

/// An index walking `0..len` there and back (0, 1, .., len-1, len-2, .., 0, 1, ..): every step
/// is to a neighbour.
#[derive(Default)]
pub struct Walk {
    at: usize,
    back: bool,
}

impl Walk {
    /// The next index.
    pub fn next(&mut self, len: usize) -> usize {
        if self.back && self.at == 0 {
            self.back = false;
        } else if !self.back && self.at + 1 == len {
            self.back = true;
        }
        self.at = if self.back { self.at - 1 } else { self.at + 1 };
        self.at
    }
}
