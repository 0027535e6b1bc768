//! Stability margins of a state-feedback gain applied through a zero-order hold.

use super::dare::spectral_radius;
use super::zoh::zoh;
use crate::scalar::{Real, c};
use nalgebra::SMatrix;

/// Margins of `u = -K x` applied through a ZOH at period `ts` to `dx/dt = A x + B u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZohMargins<T> {
    /// The sampling period \[s\].
    pub ts: T,
    /// Spectral radius of `Phi - Gamma K` (< 1: stable; its distance to 1 is the margin).
    pub spectral_radius: T,
    /// Smallest gain factor `alpha` (<= 1) for which `Phi - alpha Gamma K` is still stable.
    pub gain_low: T,
    /// Largest gain factor `alpha` (>= 1) for which `Phi - alpha Gamma K` is still stable
    /// (capped at [`GAIN_SEARCH_MAX`]).
    pub gain_high: T,
}

/// Upper end of the gain-margin search.
pub const GAIN_SEARCH_MAX: f64 = 100.0;

/// Bisection steps of the margin searches: the bracket shrinks to `2^-40` of its width.
const BISECTION_STEPS: u32 = 40;

fn stable<T: Real, const N: usize, const M: usize>(
    phi: &SMatrix<T, N, N>,
    gamma: &SMatrix<T, N, M>,
    k: &SMatrix<T, M, N>,
    alpha: T,
) -> bool {
    // A margin of a few ulps keeps a pure integrator (eigenvalue exactly 1, estimated as
    // 1 - eps by rounding) on the unstable side.
    spectral_radius(&(phi - gamma * k * alpha)) < T::one() - T::EPSILON * c::<T>(16.0)
}

fn bisect<T: Real>(mut good: T, mut bad: T, is_good: impl Fn(T) -> bool) -> T {
    let h = c::<T>(0.5);
    for _ in 0..BISECTION_STEPS {
        let mid = (good + bad) * h;
        if is_good(mid) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    good
}

/// The ZOH margins of gain `k` at period `ts`: spectral radius and the gain-factor interval of
/// stability, found by bisection on the [`spectral_radius`] estimate (its bias, `kappa^(2^-40)`,
/// bounds the accuracy of the interval's ends). `None` if the discretisation fails or the loop is
/// unstable at `alpha = 1`.
pub fn zoh_margins<T: Real, const N: usize, const M: usize>(
    a: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, M>,
    k: &SMatrix<T, M, N>,
    ts: T,
) -> Option<ZohMargins<T>> {
    let s = zoh(a, b, ts).ok()?;
    let rho = spectral_radius(&(s.phi - s.gamma * k));
    if !(rho < T::one()) {
        return None;
    }
    let test = |alpha: T| stable(&s.phi, &s.gamma, k, alpha);
    let max = c::<T>(GAIN_SEARCH_MAX);
    let gain_high = if test(max) { max } else { bisect(T::one(), max, test) };
    let gain_low = if test(T::zero()) { T::zero() } else { bisect(T::one(), T::zero(), test) };
    Some(ZohMargins { ts, spectral_radius: rho, gain_low, gain_high })
}

/// The largest ZOH period \[s\] in `(0, ts_max]` up to which gain `k` keeps the sampled loop
/// stable, by bisection from `ts_min` (where it must be stable); `None` if it is not stable at
/// `ts_min`. Assumes one stability interval starting at 0 (true for a continuous design
/// whose continuous closed loop is stable: the sampled loop loses stability as the period grows).
pub fn max_stable_period<T: Real, const N: usize, const M: usize>(
    a: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, M>,
    k: &SMatrix<T, M, N>,
    ts_min: T,
    ts_max: T,
) -> Option<T> {
    let ok = |ts: T| zoh(a, b, ts).is_ok_and(|s| stable(&s.phi, &s.gamma, k, T::one()));
    if !ok(ts_min) {
        return None;
    }
    if ok(ts_max) {
        return Some(ts_max);
    }
    Some(bisect(ts_min, ts_max, ok))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix2, Vector2};

    #[test]
    fn scalar_margins_are_exact() {
        // dx = u, u = -k x: phi - gamma alpha k = 1 - alpha k ts, stable for 0 < alpha < 2/(k ts)
        let (k, ts) = (100.0_f64, 5e-3);
        let m = zoh_margins(&Matrix1::new(0.0), &Matrix1::new(1.0), &Matrix1::new(k), ts).unwrap();
        assert!((m.spectral_radius - 0.5).abs() < 1e-12);
        assert!((m.gain_high - 4.0).abs() < 1e-6, "{}", m.gain_high);
        assert!(m.gain_low.abs() < 1e-6);
        let t =
            max_stable_period(&Matrix1::new(0.0), &Matrix1::new(1.0), &Matrix1::new(k), 1e-6, 1.0);
        assert!((t.unwrap() - 0.02).abs() < 1e-8);
    }

    #[test]
    fn unstable_gain_has_no_margins() {
        let a = Matrix2::new(0.0, 1.0, 0.0, 0.0);
        let b = Vector2::new(0.0, 1.0);
        let k = nalgebra::RowVector2::new(-1.0, 1.0);
        assert!(zoh_margins(&a, &b, &k, 1e-2).is_none());
    }
}
