//! Linearisation `dx/dt ~ f(x0, u0) + A (x - x0) + B (u - u0)` (first-order Taylor, eq. 15-16).

use crate::dual::Dual;
use crate::plant::Plant;
use crate::scalar::Real;
use nalgebra::{SMatrix, SVector};

/// The Jacobians of a plant at an operating point: `a = df/dx` (N x N), `b = df/du` (N x M).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearization<T, const N: usize, const M: usize> {
    /// State Jacobian df/dx, in the units of the states (`[x_i/s]/[x_j]`).
    pub a: SMatrix<T, N, N>,
    /// Input Jacobian df/du (`[x_i/s]/[u_j]`).
    pub b: SMatrix<T, N, M>,
}

/// The Jacobians of any [`Plant`] by forward-mode automatic differentiation.
///
/// Algorithm: `N + M` evaluations of the plant's right-hand side in [`Dual`] numbers, each
/// seeding one state or input with derivative 1; column `j` of `[A B]` is the derivative part.
/// The result is exact up to the rounding of the right-hand side itself (no truncation error,
/// no step size), in `f32` as in `f64`. See [`crate::dual`] for why dual numbers and not the
/// complex step.
///
/// ```
/// use imm_core::plant::{ImmParams, ImmServo};
/// use imm_core::auto_jacobian;
/// use nalgebra::{Vector1, Vector4};
///
/// let plant = ImmServo::new(ImmParams::<f64>::default())?;
/// let x = Vector4::new(51.87, 3.097e6, 0.05, 0.1);
/// let auto = auto_jacobian(&plant, &x, &Vector1::new(0.519));
/// let analytic = plant.jacobian(&x);
/// assert!((auto.a - analytic.a).norm() <= 1e-12 * analytic.a.norm());
/// # Ok::<(), imm_core::ParameterError>(())
/// ```
#[must_use]
pub fn auto_jacobian<T: Real, P: Plant<T, N, M> + ?Sized, const N: usize, const M: usize>(
    plant: &P,
    x: &SVector<T, N>,
    u: &SVector<T, M>,
) -> Linearization<T, N, M> {
    let xd: SVector<Dual<T>, N> = x.map(Dual::constant);
    let ud: SVector<Dual<T>, M> = u.map(Dual::constant);
    let mut a = SMatrix::<T, N, N>::zeros();
    let mut b = SMatrix::<T, N, M>::zeros();
    for j in 0..N {
        let mut xs = xd;
        xs[j].du = T::one();
        let f = plant.rhs(&xs, &ud);
        for i in 0..N {
            a[(i, j)] = f[i].du;
        }
    }
    for j in 0..M {
        let mut us = ud;
        us[j].du = T::one();
        let f = plant.rhs(&xd, &us);
        for i in 0..N {
            b[(i, j)] = f[i].du;
        }
    }
    Linearization { a, b }
}
