//! The mold-filling process: melt compression ahead of the screw and melt flow through nozzle,
//! sprue and gate into the cavity, with a filling-dependent flow resistance and a cavity pressure
//! that rises steeply once the cavity is full.
//!
//! A documented simple model (the anchor, the control-oriented model of Froehlich, Kemmetmueller
//! and Kugi, MCMDS 24 (2018), has the same structure: melt compression plus polymer flow into the
//! mold; its equations are not reproduced here). Two process states, in SI units:
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `p_m` | melt pressure in the screw antechamber (gauge) | Pa |
//! | `v_f` | melt volume that has entered the cavity (at melt density) | m^3 |
//!
//! With the screw position `y` \[m\] and velocity `v` \[m/s\] (the piston's `x3`, `x4`):
//!
//! ```text
//! V_s(y)  = V_s0 - A_s y                          antechamber volume [m^3]
//! phi     = clamp(v_f / V_c, 0, 1)                fill fraction [-]
//! p_c     = (beta_m / V_c) knee(v_f - V_c)        cavity (flow-front) pressure [Pa]
//! R       = R0 + R1 phi                           flow resistance [Pa s/m^3]
//! q       = (p_m - p_c) / R                       flow into the cavity [m^3/s]
//! dp_m/dt = ((beta_m + p_m) A_s v - beta_m q) / V_s(y)   melt compression ahead of the screw
//! dv_f/dt = q
//! ```
//!
//! The compression equation is mass conservation with the linearised density
//! `rho = rho_0 (1 + p/beta_m)` and `v_f` counted at the uncompressed density `rho_0`:
//! `d/dt (p_m V_s / beta_m) = A_s v - q`, so that at all times
//! `v_f = A_s y - p_m V_s / beta_m` (the displaced volume minus the melt compressed in the
//! antechamber). The hydraulic-capacitance form `beta_m / V_s (A_s v - q)` drops the
//! `p_m A_s v` term (relative size `p_m / beta_m`, 1-2 % at 15-30 MPa) and with it loses melt
//! at the rate `A_s v p_m / beta_m`: about 1 % of the cavity volume over a fill and pack.
//!
//! `p_c` is 0 while the cavity fills and `beta_m (v_f - V_c) / V_c` once it is full (the melt
//! compressed in the full cavity), joined by the C^1 quadratic knee of half-width
//! `w = knee V_c` (no transcendental function, so it costs a few flops on a Cortex-M4F):
//!
//! ```text
//! knee(s) = 0                  for s <= -w
//!         = (s + w)^2 / (4 w)  for |s| < w
//!         = s                  for s >= w
//! ```
//!
//! `R1 phi` is the resistance of the filled part of the cavity (an edge-gated plate: the pressure
//! drop grows linearly with the flow length). The flow is Newtonian (a simplification: a power
//! law `q ~ dp^(1/n)` would make the fill pressure depend less on the velocity).
//!
//! The melt acts on the screw with the force `F = A_s p_m` \[N\]: [`InjectionPlant`] is the
//! injection axis of model (7) with `A_s p_m` added to the load of its velocity equation, and
//! [`MeltModel::reference_load`] gives `F` and its first two time derivatives along a reference
//! trajectory for the flatness-based feedforward.

use crate::plant::{ImmServo, Plant, PlantScalar};
use crate::scalar::{Real, c};
use nalgebra::SVector;

/// Parameters of the process model (module docs), SI units.
///
/// Defaults ([`ProcessParams::default`]) are a 100 x 100 x 2 mm plate cavity filled by a 20 mm
/// screw; the two viscosities behind `r0` and `r1` are **assumptions** (Newtonian melt at the
/// flow's shear rate), not values from a source:
///
/// | field | default | unit | source |
/// |---|---|---|---|
/// | `a_s` | 3.1416e-4 | m^2 | 20 mm screw: `A1 / a_s` = 9.87, the typical intensification ratio of 10 (range 7-15: Autodesk Moldflow help; 8:1-15:1: moldinghub glossary; ptonline, "Understanding intensification ratio") |
/// | `v_s0` | 2.663e-5 | m^3 | assumed: 80 mm of shot (`a_s` x 80 mm) plus a 1.5 cm^3 nozzle |
/// | `beta_m` | 1.5e9 | Pa | polymer melts are compressible liquids of bulk modulus ~1e9 Pa (Lenk, "The influence of pressure on the viscosity of polymer melts"); within the 1-2 GPa of the issue |
/// | `v_c` | 2.0e-5 | m^3 | the plate cavity 100 x 100 x 2 mm |
/// | `r0` | 4.8e11 | Pa s/m^3 | Hagen-Poiseuille `8 eta L / (pi r^4)` of a 4 mm x 30 mm nozzle channel with eta = 100 Pa s (**assumed** viscosity at ~3e3 1/s) |
/// | `r1` | 6.0e11 | Pa s/m^3 | slit `12 eta L / (W h^3)` with L = W = 100 mm, h = 2 mm, eta = 400 Pa s (**assumed** viscosity at ~300 1/s) |
/// | `knee` | 0.005 | - | modelling choice: half-width of the full-cavity knee as a fraction of `v_c` |
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessParams<T> {
    /// Screw cross-section A_s \[m^2\] (the area the melt pressure acts on).
    pub a_s: T,
    /// Antechamber volume at `y = 0` V_s0 \[m^3\] (shot volume plus nozzle).
    pub v_s0: T,
    /// Bulk modulus of the melt beta_m \[Pa\].
    pub beta_m: T,
    /// Cavity volume V_c \[m^3\].
    pub v_c: T,
    /// Flow resistance of nozzle, sprue and gate R0 \[Pa s/m^3\].
    pub r0: T,
    /// Flow resistance of the full cavity R1 \[Pa s/m^3\] (scaled by the fill fraction).
    pub r1: T,
    /// Half-width of the full-cavity knee as a fraction of `v_c` \[-\], in (0, 1).
    pub knee: T,
}

impl<T: Real> Default for ProcessParams<T> {
    fn default() -> Self {
        Self {
            a_s: c(3.1416e-4),
            v_s0: c(2.663e-5),
            beta_m: c(1.5e9),
            v_c: c(2.0e-5),
            r0: c(4.8e11),
            r1: c(6.0e11),
            knee: c(0.005),
        }
    }
}

/// An invalid process parameter, one variant per field (and one for the antechamber volume).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
#[allow(clippy::upper_case_acronyms)]
pub enum ProcessError {
    /// `a_s` is not finite and > 0.
    AS,
    /// `v_s0` is not finite and > 0.
    VS0,
    /// `beta_m` is not finite and > 0.
    BetaM,
    /// `v_c` is not finite and > 0.
    VC,
    /// `r0` is not finite and > 0.
    R0,
    /// `r1` is not finite and >= 0.
    R1,
    /// `knee` is not finite and in (0, 1).
    Knee,
    /// The antechamber volume `v_s0 - a_s y_max` is not > 0 (or `y_max` is not finite): the
    /// screw would run out of melt within the stroke the model is used over.
    Antechamber,
}

impl ProcessError {
    /// The name of the offending parameter, as in [`ProcessParams`] and the scenario files.
    pub const fn field(&self) -> &'static str {
        match self {
            Self::AS => "a_s",
            Self::VS0 => "v_s0",
            Self::BetaM => "beta_m",
            Self::VC => "v_c",
            Self::R0 => "r0",
            Self::R1 => "r1",
            Self::Knee => "knee",
            Self::Antechamber => "v_s0 - a_s*y_max",
        }
    }
}

impl core::fmt::Display for ProcessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let why = match self {
            Self::R1 => "must be finite and >= 0",
            Self::Knee => "must be finite and in (0, 1)",
            Self::Antechamber => "must be > 0 over the stroke (a larger v_s0 or a shorter stroke)",
            _ => "must be finite and > 0",
        };
        write!(f, "invalid process parameter `{}`: {}", self.field(), why)
    }
}

impl core::error::Error for ProcessError {}

impl<T: Real> ProcessParams<T> {
    /// Checks every parameter; the first invalid one is reported by its own variant. `y_max`
    /// \[m\] is the largest screw position the model is used at (the switchover stroke or its
    /// backstop): the antechamber `v_s0 - a_s y_max` must stay positive up to there.
    ///
    /// # Errors
    /// [`ProcessError`] naming the parameter.
    pub fn validate(&self, y_max: T) -> Result<(), ProcessError> {
        let z = T::zero();
        let pos = |v: T, e: ProcessError| if v.finite() && v > z { Ok(()) } else { Err(e) };
        pos(self.a_s, ProcessError::AS)?;
        pos(self.v_s0, ProcessError::VS0)?;
        pos(self.beta_m, ProcessError::BetaM)?;
        pos(self.v_c, ProcessError::VC)?;
        pos(self.r0, ProcessError::R0)?;
        if !(self.r1.finite() && self.r1 >= z) {
            return Err(ProcessError::R1);
        }
        if !(self.knee.finite() && self.knee > z && self.knee < T::one()) {
            return Err(ProcessError::Knee);
        }
        // V_s(y) = v_s0 - a_s y decreases in y (a_s > 0): its minimum is at y_max.
        let vs = self.v_s0 - self.a_s * y_max;
        if !(y_max.finite() && vs.finite() && vs > z) {
            return Err(ProcessError::Antechamber);
        }
        Ok(())
    }

    /// Converts every parameter to another precision.
    pub fn cast<U: Real>(&self) -> ProcessParams<U> {
        let f = |v: T| U::of_f64(v.as_f64());
        ProcessParams {
            a_s: f(self.a_s),
            v_s0: f(self.v_s0),
            beta_m: f(self.beta_m),
            v_c: f(self.v_c),
            r0: f(self.r0),
            r1: f(self.r1),
            knee: f(self.knee),
        }
    }
}

/// The melt model of the module docs with validated parameters (`Copy`, no allocation).
///
/// It is used up to the screw position `y_max` given to [`MeltModel::new`]; beyond it the
/// antechamber volume is held at `V_s(y_max)` (a guard that keeps every evaluation finite, not
/// physics: the screw has run out of the shot there).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeltModel<T> {
    p: ProcessParams<T>,
    y_max: T,
    /// Antechamber volume at `y_max` \[m^3\] (> 0).
    vs_min: T,
    /// Half-width of the knee `knee v_c` \[m^3\].
    w: T,
}

impl<T: Real> MeltModel<T> {
    /// A melt model used for screw positions up to `y_max` \[m\] (the switchover stroke or its
    /// backstop; with the default 80 mm shot it must be below `v_s0 / a_s` = 84.8 mm, so not
    /// the axis's 0.1 m stroke end).
    ///
    /// # Errors
    /// [`ProcessError`] naming the first invalid parameter ([`ProcessParams::validate`]).
    pub fn new(p: ProcessParams<T>, y_max: T) -> Result<Self, ProcessError> {
        p.validate(y_max)?;
        Ok(Self { p, y_max, vs_min: p.v_s0 - p.a_s * y_max, w: p.knee * p.v_c })
    }

    /// The parameters (validated).
    pub fn params(&self) -> &ProcessParams<T> {
        &self.p
    }

    /// The largest screw position the model was validated for \[m\].
    pub fn y_max(&self) -> T {
        self.y_max
    }

    /// Antechamber volume `V_s(y) = v_s0 - a_s y` \[m^3\], held at `V_s(y_max)` beyond `y_max`.
    #[inline]
    pub fn antechamber_volume(&self, y: T) -> T {
        self.vs(y)
    }

    /// Fill fraction `phi = clamp(v_f / v_c, 0, 1)` \[-\] at the delivered volume `v_f` \[m^3\].
    #[inline]
    pub fn fill_fraction(&self, v_f: T) -> T {
        self.phi(v_f)
    }

    /// Flow resistance `R = r0 + r1 phi` \[Pa s/m^3\] at the delivered volume `v_f` \[m^3\].
    #[inline]
    pub fn resistance(&self, v_f: T) -> T {
        self.p.r0 + self.p.r1 * self.phi(v_f)
    }

    /// Cavity (flow-front) pressure `p_c = (beta_m / v_c) knee(v_f - v_c)` \[Pa\] at the
    /// delivered volume `v_f` \[m^3\]: 0 while filling, rising steeply once the cavity is full.
    #[inline]
    pub fn cavity_pressure(&self, v_f: T) -> T {
        self.pc(v_f)
    }

    /// Flow into the cavity `q = (p_m - p_c(v_f)) / R(v_f)` \[m^3/s\] at the melt pressure
    /// `p_m` \[Pa\] and the delivered volume `v_f` \[m^3\] (negative: back-flow).
    #[inline]
    pub fn flow(&self, p_m: T, v_f: T) -> T {
        (p_m - self.pc(v_f)) / self.resistance(v_f)
    }

    /// The process right-hand side `[dp_m/dt (Pa/s), dv_f/dt (m^3/s)]` at the screw position
    /// `y` \[m\], velocity `v` \[m/s\] and `melt = [p_m (Pa), v_f (m^3)]` (module docs).
    /// Non-finite inputs propagate as NaN; nothing here panics.
    #[inline]
    pub fn rhs(&self, y: T, v: T, melt: [T; 2]) -> [T; 2] {
        self.rhs_s(y, v, melt[0], melt[1])
    }

    /// One explicit midpoint (RK2) step of the process over `ts` \[s\] with the screw velocity
    /// `v` \[m/s\] held and the position advancing with it (`y + v t`; the controller's model
    /// integrated once per tick from its velocity estimate). Local error O(ts^3); stable while
    /// `ts` is below about twice the fastest process time constant, which is
    /// `R / (beta_m (1/V_s + 1/V_c))` once the cavity is full and `V_s R0 / beta_m` before.
    #[inline]
    pub fn step(&self, y: T, v: T, melt: [T; 2], ts: T) -> [T; 2] {
        let half = ts * c::<T>(0.5);
        let k1 = self.rhs(y, v, melt);
        let mid = [melt[0] + k1[0] * half, melt[1] + k1[1] * half];
        let k2 = self.rhs(y + v * half, v, mid);
        [melt[0] + k2[0] * ts, melt[1] + k2[1] * ts]
    }

    /// The same model with both flow resistances `r0, r1` scaled by `k` \[-\] (the model
    /// unchanged unless `k` is finite and > 0): the controller's model with its resistance
    /// identified online ([`CycleController`](crate::control::CycleController)). Two
    /// multiplications; everything else of the model is kept.
    #[inline]
    pub fn with_resistance_scale(&self, k: T) -> Self {
        let mut m = *self;
        if k.finite() && k > T::zero() {
            m.p.r0 = self.p.r0 * k;
            m.p.r1 = self.p.r1 * k;
        }
        m
    }

    /// The sensitivities of the melt pressure to the logs of a common scale `k_r` of both flow
    /// resistances and a scale `k_b` of the bulk modulus, `s = [d p_m / d ln k_r,
    /// d p_m / d ln k_b]` \[Pa\], advanced over `ts` \[s\] at the screw position `y` \[m\] and
    /// velocity `v` \[m/s\] from the melt state `melt` (module docs):
    ///
    /// ```text
    /// s_r' = -(beta_m / (V_s R)) s_r + (beta_m / V_s) q
    /// s_b' = -(beta_m / (V_s R)) s_b + (beta_m / V_s) (A_s v - q) + (beta_m / V_s) p_c / R
    /// ```
    ///
    /// (the derivatives of the compression equation with respect to `ln k`: its flow term
    /// `-beta_m q / V_s` has `q` proportional to `1/k_r`, the whole right-hand side is
    /// proportional to `beta_m` and so is `p_c`; the `p_m A_s v` term, the antechamber's
    /// shrinking and the delivered volume's dependence on `k` are dropped). Implicit Euler,
    /// `s_next = (s + ts src) / (1 + ts beta_m / (V_s R))`: unconditionally stable. In a
    /// steady flow into the filling cavity `s_r` settles at `R q = p_m - p_c` (the steady
    /// pressure's own sensitivity) and `s_b` at 0: the bulk modulus shows only in transients
    /// (and in the full cavity's `p_c`). A non-finite entry keeps that entry of `s`.
    #[inline]
    pub fn sensitivity_step(&self, y: T, v: T, melt: [T; 2], s: [T; 2], ts: T) -> [T; 2] {
        let (p_m, v_f) = (melt[0], melt[1]);
        let g = self.p.beta_m / self.vs(y);
        let r = self.resistance(v_f);
        let pc = self.pc(v_f);
        let q = (p_m - pc) / r;
        let den = T::one() + ts * g / r;
        let src = [g * q, g * (self.p.a_s * v - q + pc / r)];
        let mut out = s;
        for i in 0..2 {
            let next = (s[i] + ts * src[i]) / den;
            if next.finite() {
                out[i] = next;
            }
        }
        out
    }

    /// The force of the melt on the screw `F = a_s p_m` \[N\], `melt = [p_m, v_f]`.
    #[inline]
    pub fn force(&self, melt: [T; 2]) -> T {
        self.p.a_s * melt[0]
    }

    /// `[F, F', F'']` \[N, N/s, N/s^2\]: the melt force and its first two time derivatives along a
    /// reference with velocity `v_d` \[m/s\] and acceleration `a_d` \[m/s^2\], from the melt state
    /// `melt = [p_m, v_f]` at the screw position `y` \[m\] (the flatness-based feedforward's
    /// known load). Exact differentiation of the model along `y' = v_d`, `y'' = a_d`, the melt
    /// following its own equations:
    ///
    /// ```text
    /// p_m'  = ((beta_m + p_m) A_s v_d - beta_m q) / V_s
    /// q'    = (p_m' - p_c'(v_f) q)/R - q R'/R,   R' = R1 q/V_c while filling (0 < v_f < V_c), else 0
    /// p_m'' = (2 A_s v_d p_m' + (beta_m + p_m) A_s a_d - beta_m q') / V_s
    /// F^(k) = A_s p_m^(k)
    /// ```
    ///
    /// with `p_c'` the slope of the cavity pressure over `v_f` (the knee's derivative times
    /// `beta_m / V_c`); one `A_s v_d p_m' / V_s` of `p_m''` is the antechamber's shrinking
    /// (`d(1/V_s)/dt = A_s v_d / V_s^2`), dropped beyond `y_max` where `V_s` is held. `F''`
    /// jumps where `p_c'` or `R'` do (ends of the knee, the cavity just full).
    pub fn reference_load(&self, y: T, v_d: T, a_d: T, melt: [T; 2]) -> [T; 3] {
        let p = &self.p;
        let (p_m, v_f) = (melt[0], melt[1]);
        let z = T::zero();
        let vs = self.vs(y);
        let r = self.resistance(v_f);
        let q = (p_m - self.pc(v_f)) / r;
        let b = p.beta_m + p_m;
        let dpm = (b * p.a_s * v_d - p.beta_m * q) / vs;
        let dr = if v_f > z && v_f < p.v_c { p.r1 * q / p.v_c } else { z };
        let dq = (dpm - self.pc_slope(v_f) * q) / r - q * dr / r;
        let shrink = if p.v_s0 - p.a_s * y > self.vs_min { p.a_s * v_d * dpm } else { z };
        let d2pm = (p.a_s * v_d * dpm + shrink + b * p.a_s * a_d - p.beta_m * dq) / vs;
        [p.a_s * p_m, p.a_s * dpm, p.a_s * d2pm]
    }

    /// `d p_c / d v_f` \[Pa/m^3\]: `beta_m / v_c` times the knee's slope.
    #[inline]
    pub fn cavity_stiffness(&self, v_f: T) -> T {
        self.pc_slope(v_f)
    }

    #[inline]
    fn vs(&self, y: T) -> T {
        let vs = self.p.v_s0 - self.p.a_s * y;
        if vs < self.vs_min { self.vs_min } else { vs }
    }

    #[inline]
    fn phi(&self, v_f: T) -> T {
        let z = T::zero();
        if v_f <= z {
            z
        } else if v_f >= self.p.v_c {
            T::one()
        } else {
            v_f / self.p.v_c
        }
    }

    #[inline]
    fn pc(&self, v_f: T) -> T {
        self.pc_s(v_f)
    }

    fn pc_slope(&self, v_f: T) -> T {
        let s = v_f - self.p.v_c;
        let w = self.w;
        let slope = if s <= -w {
            T::zero()
        } else if s >= w {
            T::one()
        } else {
            (s + w) / (w + w)
        };
        self.p.beta_m / self.p.v_c * slope
    }

    /// The knee `knee(s)` of the module docs \[m^3\], in any plant scalar (branches on the
    /// value only, so that dual numbers carry its derivative).
    #[inline]
    fn knee_s<S: PlantScalar<T>>(&self, s: S) -> S {
        let sv = s.value();
        let w = self.w;
        if sv <= -w {
            S::zero()
        } else if sv >= w {
            s
        } else {
            let a = s + S::lift(w);
            a * a / S::lift(c::<T>(4.0) * w)
        }
    }

    #[inline]
    fn pc_s<S: PlantScalar<T>>(&self, v_f: S) -> S {
        S::lift(self.p.beta_m / self.p.v_c) * self.knee_s(v_f - S::lift(self.p.v_c))
    }

    /// The process right-hand side in any plant scalar.
    #[inline]
    fn rhs_s<S: PlantScalar<T>>(&self, y: S, v: S, p_m: S, v_f: S) -> [S; 2] {
        let p = &self.p;
        let l = S::lift;
        let vfv = v_f.value();
        let phi = if vfv <= T::zero() {
            S::zero()
        } else if vfv >= p.v_c {
            S::one()
        } else {
            v_f / l(p.v_c)
        };
        let vs = l(p.v_s0) - l(p.a_s) * y;
        let vs = if vs.value() < self.vs_min { l(self.vs_min) } else { vs };
        let q = (p_m - self.pc_s(v_f)) / (l(p.r0) + l(p.r1) * phi);
        let beta = l(p.beta_m);
        [((beta + p_m) * l(p.a_s) * v - beta * q) / vs, q]
    }
}

/// The injection axis of model (7) driving the screw against the melt: state
/// `(x1 rad/s, x2 Pa, y m, v m/s, p_m Pa, v_f m^3)`, input `u` \[V\].
///
/// ```text
/// dx1, dx2, dy       as ImmServo (model (7))
/// dv    = (A1 x2 - Bp v - K y - FL - A_s p_m) / mt
/// dp_m  = ((beta_m + p_m) A_s v - beta_m q) / V_s(y),   dv_f = q     (module docs)
/// ```
///
/// The axis's `FL` stays as a further constant load (cycles run with `FL = 0`). At rest with
/// `p_m = v_f = 0`, `x2 = FL/A1` and a motor speed that replaces the leakage, nothing moves. The
/// Jacobian is the automatic one ([`auto_jacobian`](crate::auto_jacobian), the trait's default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InjectionPlant<T> {
    /// The injection axis (servo motor, gear pump, cylinder).
    pub axis: ImmServo<T>,
    /// The melt ahead of the screw and the cavity.
    pub melt: MeltModel<T>,
}

impl<T: Real> InjectionPlant<T> {
    /// The axis and the melt model together.
    pub fn new(axis: ImmServo<T>, melt: MeltModel<T>) -> Self {
        Self { axis, melt }
    }

    /// The state at rest at the screw position `y` \[m\] with an empty cavity and no melt
    /// pressure: `(x1, x2, y, 0, 0, 0)` with `x2 = FL/A1` (the pressure that balances the
    /// axis's constant load) and `x1 = Ct x2 / (Dp (1 - x2/beta_e))`, the pump speed that
    /// replaces the leakage at that pressure (0 for `FL = 0`).
    pub fn rest_state(&self, y: T) -> SVector<T, 6> {
        let a = self.axis.params();
        let x2 = a.fl / a.a1;
        let x1 = a.ct * x2 / (a.dp * (T::one() - x2 / a.beta_e));
        SVector::<T, 6>::new(x1, x2, y, T::zero(), T::zero(), T::zero())
    }
}

impl<T: Real> Plant<T, 6, 1> for InjectionPlant<T> {
    #[inline]
    fn rhs<S: PlantScalar<T>>(&self, x: &SVector<S, 6>, u: &SVector<S, 1>) -> SVector<S, 6> {
        let xa = SVector::<S, 4>::new(x[0], x[1], x[2], x[3]);
        let d = self.axis.rhs(&xa, u);
        let l = S::lift;
        let melt_force = l(self.melt.p.a_s) * x[4] / l(self.axis.params().mt);
        let m = self.melt.rhs_s(x[2], x[3], x[4], x[5]);
        SVector::<S, 6>::new(d[0], d[1], d[2], d[3] - melt_force, m[0], m[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The knee's pieces meet to rounding: values and slopes are O(w) = 1e-7 m^3 and O(1).
    const KNEE_TOL: f64 = 1e-15;
    /// The slope through `pc_slope(v_c + s)`: `(v_c + s) - v_c` rounds `s` to eps v_c, i.e.
    /// eps v_c / w = 200 eps = 4.4e-14 relative to the knee's width.
    const SLOPE_TOL: f64 = 1e-12;

    fn model() -> MeltModel<f64> {
        MeltModel::new(ProcessParams::default(), 0.07).unwrap()
    }

    #[test]
    fn default_validates_and_errors_name_their_fields() {
        let d = ProcessParams::<f64>::default();
        assert_eq!(d.validate(0.07), Ok(()));
        assert_eq!(ProcessParams::<f32>::default().validate(0.07), Ok(()));
        // 80 mm of shot: the default antechamber runs out at v_s0/a_s = 84.77 mm.
        assert_eq!(d.validate(0.0847), Ok(()));
        assert_eq!(d.validate(0.0848), Err(ProcessError::Antechamber));
        assert_eq!(d.validate(f64::NAN), Err(ProcessError::Antechamber));
        let cases: [(ProcessParams<f64>, ProcessError, &str); 9] = [
            (ProcessParams { a_s: 0.0, ..d }, ProcessError::AS, "a_s"),
            (ProcessParams { v_s0: f64::NAN, ..d }, ProcessError::VS0, "v_s0"),
            (ProcessParams { beta_m: -1.0, ..d }, ProcessError::BetaM, "beta_m"),
            (ProcessParams { v_c: f64::INFINITY, ..d }, ProcessError::VC, "v_c"),
            (ProcessParams { r0: 0.0, ..d }, ProcessError::R0, "r0"),
            (ProcessParams { r1: -1.0, ..d }, ProcessError::R1, "r1"),
            (ProcessParams { knee: 0.0, ..d }, ProcessError::Knee, "knee"),
            (ProcessParams { knee: 1.0, ..d }, ProcessError::Knee, "knee"),
            (ProcessParams { v_s0: 1e-6, ..d }, ProcessError::Antechamber, "v_s0 - a_s*y_max"),
        ];
        for (p, e, name) in cases {
            assert_eq!(p.validate(0.07), Err(e));
            assert_eq!(MeltModel::new(p, 0.07), Err(e));
            assert_eq!(e.field(), name);
            let msg = std::format!("{e}");
            assert!(msg.contains(name), "{msg}");
        }
        // r1 = 0 (no filling-dependent resistance) is a valid model.
        assert_eq!(ProcessParams { r1: 0.0, ..d }.validate(0.07), Ok(()));
    }

    #[test]
    fn knee_is_c1() {
        let m = model();
        let w = m.w;
        let vc = m.p.v_c;
        let k = |s: f64| m.knee_s(s);
        let slope = |s: f64| m.pc_slope(vc + s) * vc / m.p.beta_m;
        // Across each end of the knee, over 2 delta: the value changes by at most its slope
        // (<= 1) times 2 delta, the slope by at most 2 delta / (2 w) (the quadratic's
        // curvature): a jump of either would exceed these bounds by orders of magnitude.
        let delta = 1e-9 * w;
        for edge in [-w, w] {
            let (lo, hi) = (edge - delta, edge + delta);
            assert!((k(hi) - k(lo)).abs() <= 2.0 * delta * (1.0 + 1e-6), "value jump at {edge}");
            assert!((slope(hi) - slope(lo)).abs() <= 2e-9, "slope jump at {edge}");
        }
        // Exact values at the ends and the middle: 0, w, and w/4 at s = 0.
        assert_eq!(k(-w), 0.0);
        assert!((k(w) - w).abs() <= KNEE_TOL * w);
        assert!((k(0.0) - 0.25 * w).abs() <= KNEE_TOL * w);
        assert!((slope(0.0) - 0.5).abs() <= SLOPE_TOL);
        // The slope is the derivative of the value (central differences inside the knee).
        let h = 1e-4 * w;
        for s in [-0.9 * w, -0.3 * w, 0.4 * w, 0.95 * w] {
            let fd = (k(s + h) - k(s - h)) / (2.0 * h);
            assert!((fd - slope(s)).abs() <= 1e-8, "s = {s}: {fd} vs {}", slope(s));
        }
        // Dual numbers carry the same slope.
        let dk = m.knee_s(crate::Dual::variable(0.4 * w));
        assert!((dk.du - slope(0.4 * w)).abs() <= SLOPE_TOL, "{} vs {}", dk.du, slope(0.4 * w));
    }

    #[test]
    fn cavity_pressure_and_flow() {
        let m = model();
        let d = ProcessParams::<f64>::default();
        assert_eq!(m.cavity_pressure(0.5 * d.v_c), 0.0);
        // Full by 1 %: beta_m * 0.01 = 15 MPa (beyond the knee, exact line).
        let pc = m.cavity_pressure(1.01 * d.v_c);
        assert!((pc - 1.5e7).abs() <= 1e-6 * 1.5e7, "{pc}");
        // Half full: R = r0 + r1/2, q = p_m / R.
        let q = m.flow(1.0e7, 0.5 * d.v_c);
        assert!((q - 1.0e7 / (d.r0 + 0.5 * d.r1)).abs() <= 1e-15, "{q}");
        // Antechamber held at V_s(y_max) beyond y_max.
        assert_eq!(m.antechamber_volume(0.08), m.antechamber_volume(0.07));
        assert!((m.antechamber_volume(0.0) - d.v_s0).abs() == 0.0);
    }

    #[test]
    fn step_is_second_order() {
        // One midpoint step has local error O(ts^3): two half steps err ~4x less than one
        // full step against a fine run (1000 steps of 1 us, the position moving with v).
        let m = model();
        let (y, v, x0) = (0.03, 0.06, [8.0e6, 0.6 * 2.0e-5]);
        let mut fine = x0;
        for i in 0..1000 {
            fine = m.step(y + v * (i as f64) * 1e-6, v, fine, 1e-6);
        }
        let e1 = (m.step(y, v, x0, 1e-3)[0] - fine[0]).abs();
        let half = m.step(y + v * 5e-4, v, m.step(y, v, x0, 5e-4), 5e-4);
        let e2 = (half[0] - fine[0]).abs();
        assert!(e2 > 0.0 && e1 / e2 > 3.0 && e1 / e2 < 5.0, "e1 {e1} e2 {e2}");
    }

    /// The sensitivities' approximation (the `p_m A_s v` term, the shrinking antechamber and
    /// the delivered volume's dependence on the scale dropped) against central differences
    /// of the model itself, as a fraction of the largest sensitivity on the run, for
    /// `[s_r, s_b]`: measured 0.82 % and 4.95 % (the dropped terms weigh most in the
    /// compression transients that make `s_b`), about twice that allowed.
    const SENSITIVITY_TOL: [f64; 2] = [0.02, 0.10];
    /// The steady sensitivities against `[p_m, 0]`, as a fraction of `p_m`: measured 0.34 %
    /// and 0.16 % after 0.2 s (the dropped `p_m A_s v` term is `p_m / beta_m` = 0.5 % of the
    /// compression term).
    const STEADY_SENSITIVITY_TOL: f64 = 0.01;

    #[test]
    fn resistance_scale_and_sensitivities() {
        let m = model();
        let d = ProcessParams::<f64>::default();
        let k = m.with_resistance_scale(1.3);
        assert_eq!((k.params().r0, k.params().r1), (1.3 * d.r0, 1.3 * d.r1));
        assert_eq!(k.params().beta_m, d.beta_m);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(m.with_resistance_scale(bad), m);
        }
        // From rest: 30 mm/s for 60 ms, then 60 mm/s for 60 ms (0.5 ms steps, the cavity
        // filling from 0): the sensitivities along the nominal run against central
        // differences of runs with the resistance or the bulk modulus scaled by 1 +- 1e-3.
        let ts = 5e-4;
        let eps: f64 = 1e-3;
        let beta = |f: f64| {
            let mut p = d;
            p.beta_m *= f;
            MeltModel::new(p, 0.07).unwrap()
        };
        let runs = [
            m.with_resistance_scale(1.0 + eps),
            m.with_resistance_scale(1.0 - eps),
            beta(1.0 + eps),
            beta(1.0 - eps),
        ];
        let mut x = [[0.0; 2]; 4];
        let mut nom = [0.0; 2];
        let mut s = [0.0; 2];
        let (mut worst, mut largest) = ([0.0f64; 2], [0.0f64; 2]);
        let mut y = 0.0;
        for i in 0..240 {
            let v = if i < 120 { 0.03 } else { 0.06 };
            s = m.sensitivity_step(y, v, nom, s, ts);
            nom = m.step(y, v, nom, ts);
            for (xr, mr) in x.iter_mut().zip(&runs) {
                *xr = mr.step(y, v, *xr, ts);
            }
            y += v * ts;
            let fd = [
                (x[0][0] - x[1][0]) / (2.0 * eps.ln_1p()),
                (x[2][0] - x[3][0]) / (2.0 * eps.ln_1p()),
            ];
            for j in 0..2 {
                worst[j] = worst[j].max((s[j] - fd[j]).abs());
                largest[j] = largest[j].max(fd[j].abs());
            }
        }
        for j in 0..2 {
            let tol = SENSITIVITY_TOL[j];
            assert!(worst[j] <= tol * largest[j], "{j}: {worst:?} of {largest:?}");
        }
        // steady flow: s_r settles at p_m - p_c (= p_m while filling), s_b at 0
        let (ys, vs) = (0.03, 0.03);
        let mut st = [8.0e6, 0.4 * d.v_c];
        let mut ss = [0.0; 2];
        for _ in 0..400 {
            ss = m.sensitivity_step(ys, vs, st, ss, ts);
            st = m.step(ys, vs, st, ts);
        }
        let pm = st[0];
        assert!((ss[0] - pm).abs() <= STEADY_SENSITIVITY_TOL * pm, "{ss:?} {pm}");
        assert!(ss[1].abs() <= STEADY_SENSITIVITY_TOL * pm, "{ss:?} {pm}");
        // a non-finite input keeps the sensitivity
        assert_eq!(m.sensitivity_step(ys, vs, [f64::NAN, 0.0], [1.0, 2.0], ts), [1.0, 2.0]);
    }
}
