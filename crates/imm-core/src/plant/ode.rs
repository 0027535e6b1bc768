//! The plant abstraction: a [`Plant`] is a time-invariant ODE `dx/dt = f(x, u)` whose
//! right-hand side is written once over a [`PlantScalar`] (its real type, or [`Dual`] numbers
//! for the automatic Jacobian [`auto_jacobian`]), and its [`Linearization`] (first-order
//! Taylor, eq. 15-16). The trait and the automatic Jacobian share this module: the trait's
//! default [`Plant::linearize`] is the automatic Jacobian, which is generic over the trait.

use crate::dual::Dual;
use crate::scalar::Real;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};
use nalgebra::{SMatrix, SVector};

/// A scalar a plant's right-hand side can be evaluated in: the plant's own real type `T`, or a
/// [`Dual<T>`] carrying a derivative. Parameters of type `T` enter through [`PlantScalar::lift`].
pub trait PlantScalar<T: Real>:
    nalgebra::Scalar
    + Copy
    + num_traits::Zero
    + num_traits::One
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    /// Embeds a constant (a parameter) of the plant's real type.
    fn lift(v: T) -> Self;
    /// The real value (drops any derivative part).
    fn value(self) -> T;
}

impl<T: Real> PlantScalar<T> for T {
    #[inline(always)]
    fn lift(v: T) -> Self {
        v
    }
    #[inline(always)]
    fn value(self) -> T {
        self
    }
}

impl<T: Real> PlantScalar<T> for Dual<T> {
    #[inline(always)]
    fn lift(v: T) -> Self {
        Dual::constant(v)
    }
    #[inline(always)]
    fn value(self) -> T {
        self.re
    }
}

/// A time-invariant plant `dx/dt = f(x, u)` with `N` states and `M` inputs.
pub trait Plant<T: Real, const N: usize, const M: usize> {
    /// The right-hand side `f(x, u)`, generic over the scalar so that it can be differentiated
    /// automatically. Must not branch on values in a way that breaks differentiability where
    /// the Jacobian is wanted.
    fn rhs<S: PlantScalar<T>>(&self, x: &SVector<S, N>, u: &SVector<S, M>) -> SVector<S, N>;

    /// `f(x, u)` in the plant's real type.
    #[inline]
    fn derivative(&self, x: &SVector<T, N>, u: &SVector<T, M>) -> SVector<T, N> {
        self.rhs::<T>(x, u)
    }

    /// The first-order Taylor linearisation `(df/dx, df/du)` at `(x, u)`.
    ///
    /// The default is the automatic (dual-number) Jacobian, exact to rounding; plants with a
    /// cheaper analytic Jacobian override it (see [`ImmServo`](crate::ImmServo)).
    #[inline]
    fn linearize(&self, x: &SVector<T, N>, u: &SVector<T, M>) -> Linearization<T, N, M> {
        auto_jacobian(self, x, u)
    }
}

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
