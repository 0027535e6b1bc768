//! Parameters of the injection axis, in SI units, with validation.

use crate::scalar::{Real, c};

/// Physical parameters of the injection axis (model (7) of the paper, docs/model.md section 2).
///
/// All quantities are SI. Defaults ([`ImmParams::default`]) are Table 1 of the paper where it
/// gives a value and the documented inferences of docs/model.md section 2 where it does not.
///
/// | field | unit | default | source |
/// |---|---|---|---|
/// | `kv` | (rad/s)/V | 100 | Table 1 |
/// | `td` | s | 0.005 | Table 1 |
/// | `beta_e` | Pa | 1.6e9 | Table 1 |
/// | `vg` | m^3 | 3.9e-3 | Table 1 |
/// | `a1` | m^2 | 3.1e-3 | Table 1 |
/// | `dp` | m^3/rad | 6.0e-6 | Table 1 (units: rad/s with m^3/rad is SI-consistent) |
/// | `ct` | m^3/(s Pa) | 2.07e-13 | lumped leakage (Cip + Cep)*eta = 4.5e-11 * 4.6e-3, see below |
/// | `bp` | N s/m | 3.0e3 | inferred: RMSE_x2/RMSE_x4 = 9.68e5 Pa s/m in all rows of Tables 2-3, i.e. A1*e2 = Bp*e4 |
/// | `k` | N/m | 0 | inferred from the same ratio |
/// | `mt` | kg | 50 | screw + piston + rod of a small IMM |
/// | `fl` | N | 9.3e3 | 3 MPa on an identical loading cylinder |
/// | `u_min`, `u_max` | V | 0, 3.14 | unidirectional pump; 3000 rpm motor limit, eq. (3) |
/// | `y_min`, `y_max` | m | 0, 0.1 | stroke |
///
/// Leakage: the paper's eqs. (4)/(5) divide by eta while (7b) multiplies by it; only (7b) gives
/// physical numbers (0.06 L/min at 5 MPa), so the model uses one lumped coefficient
/// `ct = (Cip + Cep) * eta` with Cep = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImmParams<T> {
    /// Motor speed gain of the servo drive Kv \[(rad/s)/V\].
    pub kv: T,
    /// Servo drive time constant Td \[s\].
    pub td: T,
    /// Effective bulk modulus beta_e \[Pa\].
    pub beta_e: T,
    /// Dead volume of the pump, pipe and cylinder Vg \[m^3\].
    pub vg: T,
    /// Piston area A1 \[m^2\].
    pub a1: T,
    /// Pump displacement Dp \[m^3/rad\].
    pub dp: T,
    /// Lumped leakage coefficient Ct = (Cip + Cep)*eta \[m^3/(s Pa)\].
    pub ct: T,
    /// Viscous friction Bp \[N s/m\].
    pub bp: T,
    /// Spring stiffness K \[N/m\] (0 for the injection axis; must be >= 0).
    pub k: T,
    /// Moving mass mt (screw, piston, rod) \[kg\].
    pub mt: T,
    /// Load force FL \[N\] (any finite sign).
    pub fl: T,
    /// Lower drive command limit u_min \[V\].
    pub u_min: T,
    /// Upper drive command limit u_max \[V\] (> u_min).
    pub u_max: T,
    /// Lower end of the stroke y_min \[m\].
    pub y_min: T,
    /// Upper end of the stroke y_max \[m\] (> y_min).
    pub y_max: T,
}

impl<T: Real> Default for ImmParams<T> {
    // 3.14 V is the drive limit of eq. (3) (3000 rpm = 314 rad/s at Kv = 100), not pi.
    #[allow(clippy::approx_constant)]
    fn default() -> Self {
        Self {
            kv: c(100.0),
            td: c(0.005),
            beta_e: c(1.6e9),
            vg: c(3.9e-3),
            a1: c(3.1e-3),
            dp: c(6.0e-6),
            ct: c(2.07e-13),
            bp: c(3.0e3),
            k: c(0.0),
            mt: c(50.0),
            fl: c(9.3e3),
            u_min: c(0.0),
            u_max: c(3.14),
            y_min: c(0.0),
            y_max: c(0.1),
        }
    }
}

/// An invalid parameter, one variant per parameter (and one per cross-condition).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParameterError {
    /// `kv` is not finite and > 0.
    Kv,
    /// `td` is not finite and > 0.
    Td,
    /// `beta_e` is not finite and > 0.
    BetaE,
    /// `vg` is not finite and > 0.
    Vg,
    /// `a1` is not finite and > 0.
    A1,
    /// `dp` is not finite and > 0.
    Dp,
    /// `ct` is not finite and > 0.
    Ct,
    /// `bp` is not finite and > 0.
    Bp,
    /// `k` is not finite and >= 0.
    K,
    /// `mt` is not finite and > 0.
    Mt,
    /// `fl` is not finite.
    Fl,
    /// `u_min` is not finite.
    UMin,
    /// `u_max` is not finite or not > `u_min`.
    UMax,
    /// `y_min` is not finite.
    YMin,
    /// `y_max` is not finite or not > `y_min`.
    YMax,
    /// The chamber volume `vg + a1*y` is not > 0 somewhere in `[y_min, y_max]`.
    ChamberVolume,
}

impl ParameterError {
    /// The name of the offending parameter, as in [`ImmParams`] and the scenario files.
    pub const fn field(self) -> &'static str {
        match self {
            Self::Kv => "kv",
            Self::Td => "td",
            Self::BetaE => "beta_e",
            Self::Vg => "vg",
            Self::A1 => "a1",
            Self::Dp => "dp",
            Self::Ct => "ct",
            Self::Bp => "bp",
            Self::K => "k",
            Self::Mt => "mt",
            Self::Fl => "fl",
            Self::UMin => "u_min",
            Self::UMax => "u_max",
            Self::YMin => "y_min",
            Self::YMax => "y_max",
            Self::ChamberVolume => "vg + a1*y",
        }
    }
}

impl core::fmt::Display for ParameterError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let why = match self {
            Self::K => "must be finite and >= 0",
            Self::Fl | Self::UMin | Self::YMin => "must be finite",
            Self::UMax => "must be finite and > u_min",
            Self::YMax => "must be finite and > y_min",
            Self::ChamberVolume => "must be > 0 over the whole stroke [y_min, y_max]",
            _ => "must be finite and > 0",
        };
        write!(f, "invalid parameter `{}`: {}", self.field(), why)
    }
}

impl core::error::Error for ParameterError {}

impl<T: Real> ImmParams<T> {
    /// Checks every parameter; the first invalid one is reported by its own variant.
    ///
    /// # Errors
    /// [`ParameterError`] naming the parameter (NaN, infinite, zero or negative where a positive
    /// value is required, an empty input or stroke range, or a non-positive chamber volume).
    pub fn validate(&self) -> Result<(), ParameterError> {
        let z = T::zero();
        let pos = |v: T, e: ParameterError| if v.finite() && v > z { Ok(()) } else { Err(e) };
        let fin = |v: T, e: ParameterError| if v.finite() { Ok(()) } else { Err(e) };
        pos(self.kv, ParameterError::Kv)?;
        pos(self.td, ParameterError::Td)?;
        pos(self.beta_e, ParameterError::BetaE)?;
        pos(self.vg, ParameterError::Vg)?;
        pos(self.a1, ParameterError::A1)?;
        pos(self.dp, ParameterError::Dp)?;
        pos(self.ct, ParameterError::Ct)?;
        pos(self.bp, ParameterError::Bp)?;
        if !(self.k.finite() && self.k >= z) {
            return Err(ParameterError::K);
        }
        pos(self.mt, ParameterError::Mt)?;
        fin(self.fl, ParameterError::Fl)?;
        fin(self.u_min, ParameterError::UMin)?;
        if !(self.u_max.finite() && self.u_max > self.u_min) {
            return Err(ParameterError::UMax);
        }
        fin(self.y_min, ParameterError::YMin)?;
        if !(self.y_max.finite() && self.y_max > self.y_min) {
            return Err(ParameterError::YMax);
        }
        // V(y) = vg + a1*y is increasing in y (a1 > 0): its minimum over the stroke is at y_min.
        let v_min = self.vg + self.a1 * self.y_min;
        if !(v_min.finite() && v_min > z) {
            return Err(ParameterError::ChamberVolume);
        }
        Ok(())
    }

    /// Converts every parameter to another precision.
    pub fn cast<U: Real>(&self) -> ImmParams<U> {
        let f = |v: T| U::of_f64(v.as_f64());
        ImmParams {
            kv: f(self.kv),
            td: f(self.td),
            beta_e: f(self.beta_e),
            vg: f(self.vg),
            a1: f(self.a1),
            dp: f(self.dp),
            ct: f(self.ct),
            bp: f(self.bp),
            k: f(self.k),
            mt: f(self.mt),
            fl: f(self.fl),
            u_min: f(self.u_min),
            u_max: f(self.u_max),
            y_min: f(self.y_min),
            y_max: f(self.y_max),
        }
    }
}
