//! Zero-order-hold discretisation `x[k+1] = Phi x[k] + Gamma u[k]`.

use crate::scalar::{Real, all_finite, c};
use nalgebra::SMatrix;

/// A linear model sampled with a zero-order hold at period `ts`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampled<T, const N: usize, const M: usize> {
    /// State transition `Phi = exp(A ts)`.
    pub phi: SMatrix<T, N, N>,
    /// Input matrix `Gamma = (integral_0^ts exp(A s) ds) B`.
    pub gamma: SMatrix<T, N, M>,
    /// The sampling period \[s\].
    pub ts: T,
}

/// Why a discretisation was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZohError {
    /// `A`, `B` or `ts` contains NaN or Inf.
    NonFinite,
    /// `ts` is not > 0.
    Period,
    /// `||A ts||` is so large (> 2^40) that the exponential over- or underflows.
    TooStiff,
}

impl core::fmt::Display for ZohError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NonFinite => "A, B and ts must be finite",
            Self::Period => "the sampling period ts must be > 0",
            Self::TooStiff => "||A ts|| is too large for the matrix exponential (> 2^40)",
        })
    }
}

impl core::error::Error for ZohError {}

/// Taylor order of the scaled series; with `||A tau||_1 <= 1/2` the truncation error of
/// `Psi(tau)/tau = sum_k (A tau)^k / (k+1)!` is below `0.5^13 / 14! = 1.4e-15`.
const TAYLOR_ORDER: usize = 12;

/// Discretises `dx/dt = A x + B u` with a zero-order hold at period `ts` \[s\].
///
/// Algorithm: scaling and doubling of `Psi(t) = integral_0^t exp(A s) ds`. With `tau = ts/2^s`
/// chosen so that `||A tau||_1 <= 1/2`, `Psi(tau)` is a 12-term Taylor series and
/// `Phi(tau) = I + A Psi(tau)`; then `s` times `Psi(2t) = (I + Phi(t)) Psi(t)`,
/// `Phi(2t) = Phi(t)^2`. Finally `Gamma = Psi(ts) B`. Relative accuracy about
/// `2^s * eps * cond`; measured against scipy's `expm` of the block matrix
/// (`tests/sampled.rs`): 1.4e-16 / 3.9e-16 for the scaled injection axis at 0.5 / 1 ms
/// (`s = 2, 3`), at most 4.3e-14 on random systems.
///
/// # Errors
/// [`ZohError`] for non-finite data, `ts <= 0` or an exponent too large to represent.
pub fn zoh<T: Real, const N: usize, const M: usize>(
    a: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, M>,
    ts: T,
) -> Result<Sampled<T, N, M>, ZohError> {
    if !(all_finite(a) && all_finite(b) && ts.finite()) {
        return Err(ZohError::NonFinite);
    }
    if !(ts > T::zero()) {
        return Err(ZohError::Period);
    }
    let norm1 = (0..N)
        .map(|j| a.column(j).iter().fold(T::zero(), |s, v| s + v.abs()))
        .fold(T::zero(), |m, v| if v > m { v } else { m });
    let half = c::<T>(0.5);
    let mut squarings = 0_u32;
    let mut tau = ts;
    while norm1 * tau > half {
        tau *= half;
        squarings += 1;
        if squarings > 40 {
            return Err(ZohError::TooStiff);
        }
    }
    let at = a * tau;
    let id = SMatrix::<T, N, N>::identity();
    // Horner: Psi/tau = I + At/2! + At^2/3! + ... + At^12/13!
    let mut series = id;
    for k in (1..=TAYLOR_ORDER).rev() {
        series = id + at * series / T::of_f64((k + 1) as f64);
    }
    let mut psi = series * tau;
    let mut phi = id + a * psi;
    for _ in 0..squarings {
        psi = (id + phi) * psi;
        phi = phi * phi;
    }
    let gamma = psi * b;
    if !(all_finite(&phi) && all_finite(&gamma)) {
        return Err(ZohError::NonFinite);
    }
    Ok(Sampled { phi, gamma, ts })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn scalar_zoh_is_exact() {
        let a = SMatrix::<f64, 1, 1>::new(-3.0);
        let b = SMatrix::<f64, 1, 1>::new(2.0);
        let s = zoh(&a, &b, 0.7).unwrap();
        let phi = (-3.0_f64 * 0.7).exp();
        assert!((s.phi[0] - phi).abs() < 1e-15);
        assert!((s.gamma[0] - 2.0 * (1.0 - phi) / 3.0).abs() < 1e-15);
    }

    #[test]
    fn double_integrator_is_exact() {
        // x'' = u: Phi = [[1, T], [0, 1]], Gamma = [T^2/2, T]
        let a = Matrix2::new(0.0, 1.0, 0.0, 0.0);
        let b = Vector2::new(0.0, 1.0);
        let t = 0.37_f64;
        let s = zoh(&a, &b, t).unwrap();
        assert!((s.phi - Matrix2::new(1.0, t, 0.0, 1.0)).abs().max() < 1e-15);
        assert!((s.gamma - Vector2::new(t * t / 2.0, t)).abs().max() < 1e-15);
    }

    #[test]
    fn oscillator_matches_rotation() {
        // x' = [[0, w], [-w, 0]] x: Phi is the rotation by w T; stiff enough to need squarings.
        let w = 275.0_f64;
        let t = 1e-2_f64;
        let a = Matrix2::new(0.0, w, -w, 0.0);
        let s = zoh(&a, &Vector2::new(0.0, 1.0), t).unwrap();
        let (sn, cs) = (w * t).sin_cos();
        assert!((s.phi - Matrix2::new(cs, sn, -sn, cs)).abs().max() < 1e-13);
        // Gamma = A^-1 (Phi - I) B
        let g = a.try_inverse().unwrap() * (s.phi - Matrix2::identity()) * Vector2::new(0.0, 1.0);
        assert!((s.gamma - g).abs().max() < 1e-14);
    }

    #[test]
    fn bad_input_is_named() {
        let a = Matrix2::<f64>::identity();
        let b = Vector2::new(1.0, 0.0);
        assert_eq!(zoh(&a, &b, 0.0).unwrap_err(), ZohError::Period);
        assert_eq!(zoh(&a, &b, f64::NAN).unwrap_err(), ZohError::NonFinite);
        assert_eq!(zoh(&(a * 1e300), &b, 1e300).unwrap_err(), ZohError::TooStiff);
    }
}
