//! The plant abstraction and the injection axis.
//!
//! A [`Plant`] is a time-invariant ODE `dx/dt = f(x, u)` over a fixed-size state (`N`) and input
//! (`M`). Its right-hand side is written once, generically over a [`PlantScalar`], so that the same
//! code evaluates in `f32`, in `f64`, and in [`Dual`] numbers for the automatic Jacobian.

mod imm_servo;
mod params;

pub use imm_servo::ImmServo;
pub use params::{ImmParams, ParameterError};

use crate::dual::Dual;
use crate::jacobian::{Linearization, auto_jacobian};
use crate::scalar::Real;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};
use nalgebra::SVector;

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
    /// cheaper analytic Jacobian override it (see [`ImmServo`]).
    #[inline]
    fn linearize(&self, x: &SVector<T, N>, u: &SVector<T, M>) -> Linearization<T, N, M> {
        auto_jacobian(self, x, u)
    }
}
