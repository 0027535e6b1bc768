//! Diagonal state scaling `x = T xs` (docs/model.md section 6).
//!
//! In SI units the injection axis' Jacobian spans 6e-5 .. 1.2e9 and its Riccati equation is
//! numerically hopeless in f32 (cond(H) 1e15-1e25). Designing in scaled states
//! `xs = T^-1 x` with `T = diag(60 rad/s, 5e6 Pa, 0.1 m, 0.1 m/s)` brings every entry of the
//! scaled Jacobian within a few decades of 1. The input (volts) is not scaled.

use crate::jacobian::Linearization;
use crate::scalar::{Real, c};
use nalgebra::{SMatrix, SVector};

/// A scale that is not finite and > 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScalingError {
    /// Entry `index` of the scale vector is NaN, infinite, zero or negative.
    NonPositive {
        /// Index of the offending entry.
        index: usize,
    },
}

impl core::fmt::Display for ScalingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonPositive { index } => {
                write!(f, "state scale entry {index} must be finite and > 0")
            }
        }
    }
}
impl core::error::Error for ScalingError {}

/// The diagonal scaling `x = T xs`: `t[i]` is the physical size of one scaled unit of state `i`
/// (for the injection axis: rad/s, Pa, m, m/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateScaling<T, const N: usize> {
    t: SVector<T, N>,
    t_inv: SVector<T, N>,
}

impl<T: Real, const N: usize> StateScaling<T, N> {
    /// A scaling from its diagonal.
    ///
    /// # Errors
    /// [`ScalingError::NonPositive`] if an entry is not finite and > 0.
    pub fn new(t: SVector<T, N>) -> Result<Self, ScalingError> {
        for (index, v) in t.iter().enumerate() {
            if !(v.finite() && *v > T::zero()) {
                return Err(ScalingError::NonPositive { index });
            }
        }
        Ok(Self { t, t_inv: t.map(|v| T::one() / v) })
    }

    /// No scaling (`T = I`): the design is then done in physical units.
    pub fn identity() -> Self {
        Self { t: SVector::repeat(T::one()), t_inv: SVector::repeat(T::one()) }
    }

    /// The diagonal of `T`.
    pub fn diagonal(&self) -> &SVector<T, N> {
        &self.t
    }

    /// `xs = T^-1 x`.
    #[inline]
    pub fn to_scaled(&self, x: &SVector<T, N>) -> SVector<T, N> {
        x.component_mul(&self.t_inv)
    }

    /// `x = T xs`.
    #[inline]
    pub fn to_physical(&self, xs: &SVector<T, N>) -> SVector<T, N> {
        xs.component_mul(&self.t)
    }

    /// The linearisation in scaled states: `As = T^-1 A T`, `Bs = T^-1 B`.
    pub fn scale_linearization<const M: usize>(
        &self,
        lin: &Linearization<T, N, M>,
    ) -> Linearization<T, N, M> {
        let a = SMatrix::<T, N, N>::from_fn(|i, j| lin.a[(i, j)] * self.t_inv[i] * self.t[j]);
        let b = SMatrix::<T, N, M>::from_fn(|i, j| lin.b[(i, j)] * self.t_inv[i]);
        Linearization { a, b }
    }

    /// A scaled-state gain `Ks` (`u = -Ks xs`) as a physical one: `K = Ks T^-1`.
    pub fn gain_to_physical<const M: usize>(&self, ks: &SMatrix<T, M, N>) -> SMatrix<T, M, N> {
        SMatrix::<T, M, N>::from_fn(|i, j| ks[(i, j)] * self.t_inv[j])
    }
}

impl<T: Real> StateScaling<T, 4> {
    /// The injection-axis default `T = diag(60 rad/s, 5e6 Pa, 0.1 m, 0.1 m/s)`.
    pub fn imm_default() -> Self {
        let t = SVector::<T, 4>::new(c(60.0), c(5e6), c(0.1), c(0.1));
        Self { t, t_inv: t.map(|v| T::one() / v) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{ImmParams, ImmServo};

    /// docs/model.md section 6 quotes As and Bs at 100 mm/s (3 significant digits).
    #[test]
    fn scaled_jacobian_matches_model_md() {
        let plant = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let [x1, x2, v] = plant.steady_state_k0(0.519);
        let x = SVector::<f64, 4>::new(x1, x2, 0.05, v);
        let s = StateScaling::imm_default().scale_linearization(&plant.jacobian(&x));
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        assert!(rel(s.a[(0, 0)], -200.0) < 1e-12);
        assert!(rel(s.a[(1, 0)], 28.35) < 2e-3);
        assert!(rel(s.a[(1, 3)], -24.46) < 2e-3);
        assert!(rel(s.a[(3, 1)], 3100.0) < 1e-12);
        assert!(rel(s.a[(3, 3)], -60.0) < 1e-12);
        assert!(rel(s.b[(0, 0)], 333.3) < 1e-3);
    }

    #[test]
    fn rejects_bad_scale() {
        let t = SVector::<f64, 3>::new(1.0, f64::NAN, 1.0);
        assert_eq!(StateScaling::new(t), Err(ScalingError::NonPositive { index: 1 }));
        let t = SVector::<f64, 3>::new(1.0, 1.0, 0.0);
        assert_eq!(StateScaling::new(t), Err(ScalingError::NonPositive { index: 2 }));
    }
}
