//! The one scalar bound of the crate: [`Real`], implemented for `f32` and `f64`.
//!
//! Every numeric type of `imm-core` is generic over `T: Real`, so that the same code runs in
//! double precision on a host and in single precision on a Cortex-M4F (whose FPU is f32 only).

use nalgebra::RealField;

/// A real floating-point scalar: `f32` or `f64`.
///
/// It is nalgebra's [`RealField`] (all the arithmetic and elementary functions, through `libm`
/// in `no_std`) plus the few constants and conversions the numerics of this crate need.
pub trait Real:
    RealField + Copy + Default + core::fmt::Debug + core::fmt::Display + 'static
{
    /// Machine epsilon (`f32::EPSILON` or `f64::EPSILON`).
    const EPSILON: Self;
    /// Largest finite value.
    const MAX: Self;
    /// Smallest positive normal value.
    const MIN_POSITIVE: Self;
    /// Not a number (marks "no value" in diagnostics).
    const NAN: Self;

    /// Converts from `f64`, rounding to nearest for `f32`.
    fn of_f64(v: f64) -> Self;
    /// Converts to `f64` (exact for both implementations).
    fn as_f64(self) -> f64;
    /// `true` if neither infinite nor NaN.
    fn finite(self) -> bool;
}

impl Real for f64 {
    const EPSILON: Self = f64::EPSILON;
    const MAX: Self = f64::MAX;
    const MIN_POSITIVE: Self = f64::MIN_POSITIVE;
    const NAN: Self = f64::NAN;
    #[inline(always)]
    fn of_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn as_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
}

impl Real for f32 {
    const EPSILON: Self = f32::EPSILON;
    const MAX: Self = f32::MAX;
    const MIN_POSITIVE: Self = f32::MIN_POSITIVE;
    const NAN: Self = f32::NAN;
    #[inline(always)]
    fn of_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn as_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
}

/// Shorthand for [`Real::of_f64`], used for literals in generic code.
#[inline(always)]
pub fn c<T: Real>(v: f64) -> T {
    T::of_f64(v)
}

/// The symmetric part `(M + M^T) / 2` (exactly symmetric: equal operations on both
/// triangles; the diagonal unchanged barring overflow).
#[inline]
pub(crate) fn sym<T: Real, const N: usize>(
    m: &nalgebra::SMatrix<T, N, N>,
) -> nalgebra::SMatrix<T, N, N> {
    let half = T::one() / (T::one() + T::one());
    (m + m.transpose()) * half
}

/// `true` if every entry of a matrix is finite.
#[inline]
pub fn all_finite<T: Real, const R: usize, const C: usize>(m: &nalgebra::SMatrix<T, R, C>) -> bool {
    m.iter().all(|v| v.finite())
}

/// The Frobenius norm `||M||_F` of a small matrix (the 2-norm of a vector). The squares are
/// summed with one accumulator per row: `R` independent chains of `C` additions, which the
/// compiler vectorises, instead of one chain of `R C` (nalgebra's `norm` for these sizes); the
/// per-tick solves take a few dozen norms. No scaling: it overflows where `norm` does.
/// Inlined on hosts; a call on bare-metal targets, where the flash it would take at each of
/// its few dozen call sites counts (the drive firmware's budget) more than the call.
#[cfg_attr(not(target_os = "none"), inline)]
#[cfg_attr(target_os = "none", inline(never))]
pub fn frobenius<T: Real, const R: usize, const C: usize>(m: &nalgebra::SMatrix<T, R, C>) -> T {
    let mut acc = [T::zero(); R];
    for j in 0..C {
        for (i, a) in acc.iter_mut().enumerate() {
            let v = m[(i, j)];
            *a += v * v;
        }
    }
    let mut sum = T::zero();
    for a in acc {
        sum += a;
    }
    sum.sqrt()
}
