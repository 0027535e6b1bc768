//! Flatness-based reference states and feedforward of the injection axis (eqs. 11-14).
//!
//! With the flat output `y = x3` and its derivatives `y^(k)` from a [`FlatSample`], the state
//! and input that make `y` an exact trajectory of model (7) are, with `Vd = Vg + A1*y`:
//!
//! ```text
//! x3d = y;  x4d = y'
//! x2d  = (mt y'' + Bp y' + K y + FL)/A1
//! x2d' = (mt y''' + Bp y'' + K y')/A1,        x2d'' = (mt y'''' + Bp y''' + K y'')/A1
//! Nn   = Vd x2d'/beta_e + Ct x2d + A1 y',     Dd = Dp (1 - x2d/beta_e),      x1d = Nn/Dd
//! Nn'  = (A1 y' x2d' + Vd x2d'')/beta_e + Ct x2d' + A1 y'',   Dd' = -Dp x2d'/beta_e
//! x1d' = (Nn' Dd - Nn Dd')/Dd^2,              u_d = (Td x1d' + x1d)/Kv
//! ```
//!
//! so that `f(x_d, u_d) - dx_d/dt = 0` identically (checked to 1e-9 relative in the tests).

use crate::plant::ImmServo;
use crate::reference::FlatSample;
use crate::scalar::Real;
use nalgebra::SVector;

/// Reference state, its time derivative and the feedforward input at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatReference<T> {
    /// Reference state x_d (SI: rad/s, Pa, m, m/s).
    pub x: SVector<T, 4>,
    /// Its time derivative dx_d/dt (SI units per second).
    pub dx: SVector<T, 4>,
    /// Feedforward drive command u_d \[V\] (not saturated).
    pub u: T,
}

impl<T: Real> ImmServo<T> {
    /// The flat inverse of model (7): `x_d`, `dx_d/dt` and `u_d` from the flat output's
    /// derivatives (eqs. 11-14, docs/model.md section 4). Exact; no iteration.
    pub fn flat_reference(&self, r: &FlatSample<T>) -> FlatReference<T> {
        let z = T::zero();
        self.flat_reference_loaded(r, [z, z, z])
    }

    /// The flat inverse with a time-varying extra load `d(t)` \[N\] on top of `FL`, given as
    /// `[d, d', d'']` (N, N/s, N/s^2): `x2d` gains `d/A1`, and its derivatives `d'/A1` and
    /// `d''/A1`, so that `x1d` and `u_d` include the flow that compresses the oil while the
    /// load changes. Exact for model (7) with load `FL + d(t)`.
    pub fn flat_reference_loaded(&self, r: &FlatSample<T>, load: [T; 3]) -> FlatReference<T> {
        let p = self.params();
        let [y, y1, y2, y3, y4] = r.y;
        let one = T::one();
        let vd = p.vg + p.a1 * y;
        let x2 = (p.mt * y2 + p.bp * y1 + p.k * y + p.fl + load[0]) / p.a1;
        let x2d1 = (p.mt * y3 + p.bp * y2 + p.k * y1 + load[1]) / p.a1;
        let x2d2 = (p.mt * y4 + p.bp * y3 + p.k * y2 + load[2]) / p.a1;
        let nn = vd * x2d1 / p.beta_e + p.ct * x2 + p.a1 * y1;
        let dd = p.dp * (one - x2 / p.beta_e);
        let x1 = nn / dd;
        let nn1 = (p.a1 * y1 * x2d1 + vd * x2d2) / p.beta_e + p.ct * x2d1 + p.a1 * y2;
        let dd1 = -p.dp * x2d1 / p.beta_e;
        let x1d1 = (nn1 * dd - nn * dd1) / (dd * dd);
        FlatReference {
            x: SVector::<T, 4>::new(x1, x2, y, y1),
            dx: SVector::<T, 4>::new(x1d1, x2d1, y1, y2),
            u: (p.td * x1d1 + x1) / p.kv,
        }
    }
}
