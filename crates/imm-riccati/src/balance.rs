//! Balancing by exact power-of-two diagonal similarities: the symplectic balancing of the
//! Hamiltonian and the plain balancing of a closed loop.
//!
//! The fixed-size core has its own copy of the symplectic balancing (imm-core's
//! `riccati/hamiltonian.rs`, `balance`): that one works on stack arrays of the compile-time
//! size `N <= 8`, without allocation, generic over `f32`/`f64` for the firmware; this one
//! serves any `n` on the heap in `f64`.

use faer::{Mat, MatRef};

/// Maximum number of balancing sweeps (Parlett-Reinsch converges in a handful).
const MAX_BALANCE_SWEEPS: usize = 100;

/// Symplectic balancing: returns `d` (powers of two) such that the Hamiltonian of
/// `(D A D^-1, D S D, D^-1 Q D^-1)` is well balanced; the solution maps back as `X = D X' D`.
///
/// Algorithm: a Parlett-Reinsch balancing of `|H|` without its diagonal
/// ([`parlett_reinsch_log2`]), projected onto the symplectic structure `diag(D, D^-1)` as in
/// Benner's method (and scipy's `solve_continuous_are`). Exact in floating point.
/// imm-core's `riccati/hamiltonian.rs` (`balance`) is the fixed-size, allocation-free copy for
/// `N <= 8` (firmware, `f32`/`f64`); this one serves any `n` on the heap.
pub(crate) fn symplectic_scaling(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
) -> Vec<f64> {
    let n = a.nrows();
    let m = 2 * n;
    // |H| without its diagonal.
    let mut w = Mat::from_fn(m, m, |i, j| {
        if i == j {
            return 0.0;
        }
        let v = match (i < n, j < n) {
            (true, true) => a[(i, j)],
            (true, false) => s[(i, j - n)],
            (false, true) => q[(i - n, j)],
            (false, false) => a[(j - n, i - n)],
        };
        v.abs()
    });
    let log_t = parlett_reinsch_log2(&mut w);
    // Project onto diag(D, D^-1): D_i = 2^round((log t_{n+i} - log t_i) / 2).
    (0..n)
        .map(|i| {
            let p = f64::from(log_t[n + i] - log_t[i]) / 2.0;
            2.0_f64.powi(p.round() as i32)
        })
        .collect()
}

/// Parlett-Reinsch balancing with radix 2 (EISPACK `balanc`, 1-norms, no permutations) of a
/// nonnegative matrix `w` without its diagonal: `w <- T^-1 w T` in place, returning
/// `log2 diag(T)` (powers of two, so the scaling is exact).
fn parlett_reinsch_log2(w: &mut Mat<f64>) -> Vec<i32> {
    let m = w.nrows();
    let mut log_t = vec![0_i32; m];
    for _ in 0..MAX_BALANCE_SWEEPS {
        let mut converged = true;
        for (i, log_ti) in log_t.iter_mut().enumerate() {
            let c: f64 = (0..m).map(|k| w[(k, i)]).sum();
            let r: f64 = (0..m).map(|k| w[(i, k)]).sum();
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let s0 = c + r;
            let mut cc = c;
            let mut e = 0_i32;
            let mut g = r / 2.0;
            while cc < g && e < 500 {
                e += 1;
                cc *= 4.0;
            }
            g = r * 2.0;
            while cc >= g && e > -500 {
                e -= 1;
                cc /= 4.0;
            }
            let f = 2.0_f64.powi(e);
            if (c * f + r / f) < 0.95 * s0 && e != 0 {
                converged = false;
                *log_ti += e;
                for k in 0..m {
                    w[(i, k)] /= f;
                    w[(k, i)] *= f;
                }
            }
        }
        if converged {
            break;
        }
    }
    log_t
}

/// The diagonal `t` (powers of two) that balances `F` by `T^-1 F T`, `T = diag(t)`
/// (Parlett-Reinsch on `|F|` without its diagonal).
pub(crate) fn balancing_diagonal(f: MatRef<'_, f64>) -> Vec<f64> {
    let n = f.nrows();
    let mut w = Mat::from_fn(n, n, |i, j| if i == j { 0.0 } else { f[(i, j)].abs() });
    parlett_reinsch_log2(&mut w).into_iter().map(|e| 2.0_f64.powi(e.clamp(-500, 500))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn balancing_is_powers_of_two() {
        let a = mat![[-1.0, 1e6], [1e-6, -2.0]];
        let s = mat![[1e4, 0.0], [0.0, 1e-4]];
        let q = mat![[1e-4, 0.0], [0.0, 1e4]];
        let d = symplectic_scaling(a.as_ref(), s.as_ref(), q.as_ref());
        for &v in &d {
            assert!(v > 0.0 && v.log2().fract() == 0.0);
        }
        // It does balance: the off-diagonal entries of D A D^-1 end within a factor 2^4 of
        // each other (from a ratio of 1e12).
        let ab01 = d[0] * a[(0, 1)] / d[1];
        let ab10 = d[1] * a[(1, 0)] / d[0];
        assert!((ab01 / ab10).abs() < 16.0 && (ab10 / ab01).abs() < 16.0, "{ab01:e} {ab10:e}");
    }
}
