//! The injection axis with the load force as a state.

use crate::plant::{ImmServo, Linearization, Plant, PlantScalar};
use crate::scalar::Real;
use nalgebra::{SMatrix, SVector};

/// Model (7) augmented with the load deviation: `z = (x1, x2, x3, x4, d)`, `d` \[N\] the load
/// force beyond the model's `FL`, modelled as constant (`dd/dt = 0`; the Kalman design treats
/// it as a random walk):
///
/// ```text
/// dz1..dz3 = model (7);   dz4 = (A1 x2 - Bp x4 - K x3 - FL - d)/mt;   dz5 = 0
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadAugmented<T> {
    /// The controller's model of the axis.
    pub axis: ImmServo<T>,
}

impl<T: Real> Plant<T, 5, 1> for LoadAugmented<T> {
    #[inline]
    fn rhs<S: PlantScalar<T>>(&self, z: &SVector<S, 5>, u: &SVector<S, 1>) -> SVector<S, 5> {
        let x = SVector::<S, 4>::new(z[0], z[1], z[2], z[3]);
        let f = self.axis.rhs(&x, u);
        let mt = S::lift(self.axis.params().mt);
        SVector::<S, 5>::new(f[0], f[1], f[2], f[3] - z[4] / mt, S::zero())
    }

    /// Analytic: the corrected eq. (16) of [`ImmServo::jacobian`] bordered by the load column
    /// `-1/mt` in row 4 (at the load `FL + d`, which enters no other entry).
    fn linearize(&self, z: &SVector<T, 5>, _u: &SVector<T, 1>) -> Linearization<T, 5, 1> {
        let lin = self.axis.jacobian(&SVector::<T, 4>::new(z[0], z[1], z[2], z[3]));
        let mut a = SMatrix::<T, 5, 5>::zeros();
        a.fixed_view_mut::<4, 4>(0, 0).copy_from(&lin.a);
        a[(3, 4)] = -T::one() / self.axis.params().mt;
        let mut b = SMatrix::<T, 5, 1>::zeros();
        b.fixed_view_mut::<4, 1>(0, 0).copy_from(&lin.b);
        Linearization { a, b }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::ImmParams;
    use crate::plant::auto_jacobian;
    use nalgebra::Vector1;

    #[test]
    fn analytic_jacobian_matches_dual_numbers() {
        let p = LoadAugmented { axis: ImmServo::new(ImmParams::<f64>::default()).unwrap() };
        let z = SVector::<f64, 5>::new(52.0, 3.1e6, 0.05, 0.1, 1500.0);
        let u = Vector1::new(0.52);
        let an = p.linearize(&z, &u);
        let au = auto_jacobian(&p, &z, &u);
        for i in 0..5 {
            let row = au.a.row(i).abs().max().max(1e-300);
            assert!((an.a.row(i) - au.a.row(i)).abs().max() <= 1e-12 * row, "row {i}");
        }
        assert_eq!(an.b, au.b);
    }

    #[test]
    fn load_state_acts_like_load_force() {
        let axis = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let p = LoadAugmented { axis };
        let x = SVector::<f64, 4>::new(52.0, 3.1e6, 0.05, 0.1);
        let u = Vector1::new(0.52);
        let f_aug = p.derivative(&SVector::<f64, 5>::new(x[0], x[1], x[2], x[3], 700.0), &u);
        let f_ref = axis.with_extra_load(700.0).derivative(&x, &u);
        for i in 0..4 {
            assert!((f_aug[i] - f_ref[i]).abs() <= 1e-12 * f_ref[i].abs().max(1.0));
        }
        assert_eq!(f_aug[4], 0.0);
    }
}
