//! The injection axis: servo motor, gear pump, hydraulic cylinder (model (7), corrected).

use super::ode::{Linearization, Plant, PlantScalar};
use super::params::{ImmParams, ParameterError};
use crate::scalar::Real;
use nalgebra::{SMatrix, SVector};

/// The injection axis of model (7), with states in SI units:
///
/// ```text
/// x1 motor speed [rad/s], x2 pressure [Pa], x3 piston position [m], x4 piston velocity [m/s]
/// u  servo-drive command [V]
///
/// dx1 = (Kv*u - x1)/Td
/// dx2 = beta_e/(Vg + A1*x3) * ( Dp*x1*(1 - x2/beta_e) - Ct*x2 - A1*x4 )
/// dx3 = x4
/// dx4 = ( A1*x2 - Bp*x4 - K*x3 - FL )/mt
/// ```
///
/// The plant does not saturate `u`: the drive limits of eq. (3) are applied by the controller
/// (and recorded as a status), so that a simulation can see what was commanded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmServo<T> {
    params: ImmParams<T>,
}

impl<T: Real> ImmServo<T> {
    /// A plant with validated parameters.
    ///
    /// # Errors
    /// [`ParameterError`] naming the first invalid parameter.
    pub fn new(params: ImmParams<T>) -> Result<Self, ParameterError> {
        params.validate()?;
        Ok(Self { params })
    }

    /// The parameters (validated).
    pub fn params(&self) -> &ImmParams<T> {
        &self.params
    }

    /// The same axis carrying `extra` \[N\] more load force (`FL + extra`): what a load
    /// estimate does to the controller's model. A non-finite sum leaves the load unchanged
    /// (every other parameter stays validated, and `FL` only has to be finite).
    #[inline]
    pub fn with_extra_load(&self, extra: T) -> Self {
        let fl = self.params.fl + extra;
        if fl.finite() { Self { params: ImmParams { fl, ..self.params } } } else { *self }
    }

    /// Chamber volume `V = Vg + A1*y` \[m^3\] at piston position `y` \[m\].
    #[inline]
    pub fn chamber_volume(&self, y: T) -> T {
        self.params.vg + self.params.a1 * y
    }

    /// The analytic Jacobian of model (7) at `(x, u)` (eq. (16) of the paper, corrected).
    ///
    /// With `V = Vg + A1*x3`:
    /// ```text
    /// A = [ -1/Td,                 0,                         0,                                                        0          ]
    ///     [ Dp*(beta_e - x2)/V,   -(Dp*x1 + beta_e*Ct)/V,   -(A1*beta_e/V^2)*(Dp*x1*(1 - x2/beta_e) - Ct*x2 - A1*x4),  -A1*beta_e/V ]
    ///     [ 0,                     0,                         0,                                                        1          ]
    ///     [ 0,                     A1/mt,                    -K/mt,                                                    -Bp/mt      ]
    /// B = [ Kv/Td, 0, 0, 0 ]^T
    /// ```
    /// The printed eq. (16) has the wrong sign of `Dp*x1` in entry (2,2) and of `Bp/mt` in (4,4),
    /// and writes `B = df2/du` (which is 0). The input does not enter `A`.
    pub fn jacobian(&self, x: &SVector<T, 4>) -> Linearization<T, 4, 1> {
        let p = &self.params;
        let v = self.chamber_volume(x[2]);
        let one = T::one();
        let flow = p.dp * x[0] * (one - x[1] / p.beta_e) - p.ct * x[1] - p.a1 * x[3];
        let z = T::zero();
        #[rustfmt::skip]
        let a = SMatrix::<T, 4, 4>::new(
            -one / p.td, z, z, z,
            p.dp * (p.beta_e - x[1]) / v,
            -(p.dp * x[0] + p.beta_e * p.ct) / v,
            -(p.a1 * p.beta_e / (v * v)) * flow,
            -p.a1 * p.beta_e / v,
            z, z, z, one,
            z, p.a1 / p.mt, -p.k / p.mt, -p.bp / p.mt,
        );
        let b = SMatrix::<T, 4, 1>::new(p.kv / p.td, z, z, z);
        Linearization { a, b }
    }

    /// The steady state reached at a constant input `u` \[V\] with `K = 0`:
    /// `x1 = Kv*u`, `x4` from the flow balance of (7b) with leakage and compressibility, and
    /// `x2 = (Bp*x4 + FL)/A1`. Returns `[x1, x2, x4]` (the position keeps moving at `x4`).
    ///
    /// Derivation: `dx4 = 0` gives `x2 = (Bp v + FL)/A1`; substituted into `dx2 = 0`,
    /// `Dp x1 (1 - x2/beta_e) - Ct x2 - A1 v = 0` is linear in `v`:
    /// `v = (Dp x1 (1 - FL/(A1 beta_e)) - Ct FL/A1) / (A1 + Dp x1 Bp/(A1 beta_e) + Ct Bp/A1)`.
    pub fn steady_state_k0(&self, u: T) -> [T; 3] {
        let p = &self.params;
        let x1 = p.kv * u;
        let one = T::one();
        let num = p.dp * x1 * (one - p.fl / (p.a1 * p.beta_e)) - p.ct * p.fl / p.a1;
        let den = p.a1 + p.dp * x1 * p.bp / (p.a1 * p.beta_e) + p.ct * p.bp / p.a1;
        let v = num / den;
        [x1, (p.bp * v + p.fl) / p.a1, v]
    }
}

impl<T: Real> Plant<T, 4, 1> for ImmServo<T> {
    #[inline]
    fn rhs<S: PlantScalar<T>>(&self, x: &SVector<S, 4>, u: &SVector<S, 1>) -> SVector<S, 4> {
        let p = &self.params;
        let l = S::lift;
        let one = S::one();
        let v = l(p.vg) + l(p.a1) * x[2];
        let flow = l(p.dp) * x[0] * (one - x[1] / l(p.beta_e)) - l(p.ct) * x[1] - l(p.a1) * x[3];
        SVector::<S, 4>::new(
            (l(p.kv) * u[0] - x[0]) / l(p.td),
            l(p.beta_e) / v * flow,
            x[3],
            (l(p.a1) * x[1] - l(p.bp) * x[3] - l(p.k) * x[2] - l(p.fl)) / l(p.mt),
        )
    }

    #[inline]
    fn linearize(&self, x: &SVector<T, 4>, _u: &SVector<T, 1>) -> Linearization<T, 4, 1> {
        self.jacobian(x)
    }
}
