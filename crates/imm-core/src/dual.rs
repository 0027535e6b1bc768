//! Forward-mode dual numbers `a + b*eps` with `eps^2 = 0`, for exact automatic derivatives.
//!
//! Why dual numbers and not the complex step: both give derivatives exact to rounding without a
//! step size, but the complex step needs every function of the model to be analytic and breaks on
//! `abs`, comparisons and `min`/`max`; and for our plants (rational functions of the state)
//! a dual number costs one extra multiply-add per operation instead of a complex product. They
//! also work unchanged in `f32`, where no finite-difference step is accurate.

use crate::scalar::Real;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A dual number `re + eps * du` carrying one directional derivative.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Dual<T> {
    /// The value.
    pub re: T,
    /// The derivative along the seeded direction.
    pub du: T,
}

impl<T: Real> Dual<T> {
    /// A constant (zero derivative).
    #[inline(always)]
    pub fn constant(re: T) -> Self {
        Self { re, du: T::zero() }
    }
    /// A variable seeded with derivative 1.
    #[inline(always)]
    pub fn variable(re: T) -> Self {
        Self { re, du: T::one() }
    }
}

impl<T: Real> Add for Dual<T> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self { re: self.re + o.re, du: self.du + o.du }
    }
}
impl<T: Real> Sub for Dual<T> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Self { re: self.re - o.re, du: self.du - o.du }
    }
}
impl<T: Real> Mul for Dual<T> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Self { re: self.re * o.re, du: self.du * o.re + self.re * o.du }
    }
}
impl<T: Real> Div for Dual<T> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = T::one() / o.re;
        Self { re: self.re * inv, du: (self.du - self.re * inv * o.du) * inv }
    }
}
impl<T: Real> Neg for Dual<T> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self { re: -self.re, du: -self.du }
    }
}
macro_rules! assign_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<T: Real> $tr for Dual<T> {
            #[inline(always)]
            fn $f(&mut self, o: Self) {
                *self = *self $op o;
            }
        }
    };
}
assign_op!(AddAssign, add_assign, +);
assign_op!(SubAssign, sub_assign, -);
assign_op!(MulAssign, mul_assign, *);
assign_op!(DivAssign, div_assign, /);

impl<T: Real> num_traits::Zero for Dual<T> {
    #[inline(always)]
    fn zero() -> Self {
        Self::constant(T::zero())
    }
    #[inline(always)]
    fn is_zero(&self) -> bool {
        self.re == T::zero() && self.du == T::zero()
    }
}
impl<T: Real> num_traits::One for Dual<T> {
    #[inline(always)]
    fn one() -> Self {
        Self::constant(T::one())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quotient_rule() {
        // d/dx (x^2 / (1 + x)) at x = 2: (2x(1+x) - x^2)/(1+x)^2 = 8/9
        let x = Dual::variable(2.0f64);
        let one = Dual::constant(1.0);
        let y = x * x / (one + x);
        assert!((y.re - 4.0 / 3.0).abs() < 1e-15);
        assert!((y.du - 8.0 / 9.0).abs() < 1e-15);
    }
}
