//! RK4 is fourth order.

use imm_control::core::plant::{Plant, PlantScalar};
use imm_control::core::{rk4_step, rk4_substeps};
use nalgebra::SVector;

/// A damped rotation `dx/dt = [[-a, -w], [w, -a]] x`, exact solution
/// `x(t) = e^{-a t} R(w t) x(0)`.
struct DampedRotation {
    a: f64,
    w: f64,
}

impl Plant<f64, 2, 1> for DampedRotation {
    fn rhs<S: PlantScalar<f64>>(&self, x: &SVector<S, 2>, _u: &SVector<S, 1>) -> SVector<S, 2> {
        let (a, w) = (S::lift(self.a), S::lift(self.w));
        SVector::<S, 2>::new(-a * x[0] - w * x[1], w * x[0] - a * x[1])
    }
}

fn global_error(h: f64, t_end: f64) -> f64 {
    let p = DampedRotation { a: 0.5, w: 2.0 };
    let x0 = SVector::<f64, 2>::new(1.0, 0.5);
    let n = (t_end / h).round() as usize;
    let mut x = x0;
    for _ in 0..n {
        x = rk4_step(&p, &x, &SVector::zeros(), h);
    }
    let (c, s) = ((p.w * t_end).cos(), (p.w * t_end).sin());
    let e = (-p.a * t_end).exp();
    let exact = SVector::<f64, 2>::new(c * x0[0] - s * x0[1], s * x0[0] + c * x0[1]) * e;
    (x - exact).norm()
}

/// Halving the step divides the global error by 2^4 = 16 (+/- 2, the tolerance).
#[test]
fn rk4_is_fourth_order() {
    let hs = [0.1, 0.05, 0.025, 0.0125];
    let errs: Vec<f64> = hs.iter().map(|&h| global_error(h, 2.0)).collect();
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!((ratio - 16.0).abs() <= 2.0, "error ratio {ratio} (errors {errs:?})");
    }
}

#[test]
fn substeps_equal_repeated_steps() {
    let p = DampedRotation { a: 0.5, w: 2.0 };
    let x0 = SVector::<f64, 2>::new(1.0, 0.5);
    let mut x = x0;
    for _ in 0..5 {
        x = rk4_step(&p, &x, &SVector::zeros(), 1e-3);
    }
    let y = rk4_substeps(&p, &x0, &SVector::zeros(), 5e-3, 5);
    assert!((x - y).norm() < 1e-15);
    // zero substeps is one step, never a division by zero
    let z = rk4_substeps(&p, &x0, &SVector::zeros(), 1e-3, 0);
    assert!((z - rk4_step(&p, &x0, &SVector::zeros(), 1e-3)).norm() < 1e-15);
}
