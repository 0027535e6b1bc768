//! Small dense-matrix helpers shared by the kernels: norms, finiteness, symmetrisation, and
//! the run-time CPU feature test of the AVX2/FMA builds.

use faer::{Mat, MatRef};

/// Largest absolute entry (`0` for an empty matrix).
pub(crate) fn max_abs(m: MatRef<'_, f64>) -> f64 {
    let mut v = 0.0_f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            v = v.max(m[(i, j)].abs());
        }
    }
    v
}

/// Every entry finite.
pub(crate) fn all_finite(m: MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

/// `M <- (M + M^T) / 2` in place (exactly symmetric afterwards).
pub(crate) fn symmetrise(x: &mut Mat<f64>) {
    let n = x.nrows();
    for j in 0..n {
        for i in 0..j {
            let v = 0.5 * (x[(i, j)] + x[(j, i)]);
            x[(i, j)] = v;
            x[(j, i)] = v;
        }
    }
}

/// The Frobenius norm: the plain sum of squares when it neither overflows nor comes near the
/// subnormal range (then it is accurate to `n^2 eps` relative), faer's scaled `norm_l2`
/// otherwise.
pub(crate) fn fro_norm(m: MatRef<'_, f64>) -> f64 {
    let mut ss = 0.0_f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            ss += m[(i, j)] * m[(i, j)];
        }
    }
    if ss.is_finite() && ss > 1e-250 { ss.sqrt() } else { m.norm_l2() }
}

/// The Frobenius norm summed row by row (the order of the compensated-residual kernels, whose
/// thresholds it is compared with), unscaled.
pub(crate) fn fro_rows(m: MatRef<'_, f64>) -> f64 {
    let mut ss = 0.0_f64;
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            ss += m[(i, j)] * m[(i, j)];
        }
    }
    ss.sqrt()
}

/// `||X - Y||_F` for matrices of equal shape, summed row by row like [`fro_rows`].
pub(crate) fn fro_diff_rows(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> f64 {
    let mut ss = 0.0_f64;
    for i in 0..x.nrows() {
        for j in 0..x.ncols() {
            let d = x[(i, j)] - y[(i, j)];
            ss += d * d;
        }
    }
    ss.sqrt()
}

/// The 1-norm (largest column sum of absolute values).
pub(crate) fn norm1(m: MatRef<'_, f64>) -> f64 {
    (0..m.ncols()).map(|j| (0..m.nrows()).map(|i| m[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// Whether the running CPU has AVX2 and FMA (checked once by `std`, then cached).
#[inline]
pub(crate) fn have_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
