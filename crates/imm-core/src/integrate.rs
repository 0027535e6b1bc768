//! Fixed-step classical Runge-Kutta integration (RK4) for any [`Plant`].

use crate::plant::Plant;
use crate::scalar::{Real, c};
use nalgebra::SVector;

/// One classical RK4 step of length `h` \[s\] with the input held constant (zero-order hold).
///
/// Local error O(h^5), global error O(h^4). For the injection axis the largest stable step is
/// about 10.7 ms open loop (docs/model.md section 7); the simulator uses 0.1 ms for accuracy.
/// Non-finite inputs propagate as NaN/Inf; nothing here panics.
///
/// ```
/// use imm_core::plant::{ImmParams, ImmServo};
/// use imm_core::rk4_step;
/// use nalgebra::{Vector1, Vector4};
///
/// let plant = ImmServo::new(ImmParams::<f64>::default())?;
/// let x = Vector4::new(0.0, 3.0e6, 0.0, 0.0); // at rest, 3 MPa
/// let x1 = rk4_step(&plant, &x, &Vector1::new(0.5), 1e-4);
/// assert!(x1[0] > 0.0); // the motor accelerates
/// # Ok::<(), imm_core::ParameterError>(())
/// ```
#[must_use]
#[inline]
pub fn rk4_step<T: Real, P: Plant<T, N, M> + ?Sized, const N: usize, const M: usize>(
    plant: &P,
    x: &SVector<T, N>,
    u: &SVector<T, M>,
    h: T,
) -> SVector<T, N> {
    let half = h * c::<T>(0.5);
    let k1 = plant.derivative(x, u);
    let k2 = plant.derivative(&(x + k1 * half), u);
    let k3 = plant.derivative(&(x + k2 * half), u);
    let k4 = plant.derivative(&(x + k3 * h), u);
    x + (k1 + (k2 + k3) * c::<T>(2.0) + k4) * (h / c::<T>(6.0))
}

/// Integrates over one control `period` \[s\] in `substeps` equal RK4 steps with `u` held
/// constant. `substeps = 0` is treated as 1.
#[must_use]
pub fn rk4_substeps<T: Real, P: Plant<T, N, M> + ?Sized, const N: usize, const M: usize>(
    plant: &P,
    x: &SVector<T, N>,
    u: &SVector<T, M>,
    period: T,
    substeps: u32,
) -> SVector<T, N> {
    let n = substeps.max(1);
    let h = period / T::of_f64(n as f64);
    let mut x = *x;
    for _ in 0..n {
        x = rk4_step(plant, &x, u, h);
    }
    x
}
