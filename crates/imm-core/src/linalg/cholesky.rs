//! Symmetric factorisation `X - shift I = L D L^T` (`L` unit lower triangular, `D` diagonal),
//! without pivoting: the one kernel behind the positive-definiteness test of the Lyapunov
//! and Rayleigh-quotient certificates ([`positive_definite`]) and the inverse-iteration step
//! of `symeig::inverse_step` (a shifted, possibly indefinite matrix, with a pivot floor).
//!
//! Algorithm: the left-looking (column by column) `L D L^T` factorisation, which for a
//! positive definite matrix is the Cholesky factorisation `R^T R` with `R = D^(1/2) L^T` and no
//! square roots. Only the lower triangle is read. Accuracy: for a symmetric positive definite
//! matrix the computed factors satisfy `L D L^T = X - shift I + E` with
//! `|E| <= (N+1) eps / (1 - (N+1) eps) |L| D |L^T|`, the bound of Cholesky (Demmel; Higham,
//! thm. 10.3, as `|L| D^(1/2)` is the Cholesky factor's magnitude), so a margin `delta` of at
//! least `2 N (N+1) eps max_i X_ii` proves `X > 0` itself, not just a perturbation of it. For
//! an indefinite matrix no stability is claimed (no pivoting): the inverse-iteration step
//! only uses it where it is at most slightly indefinite (see there). Cost: about `N^3 / 6`
//! terms `l_ik l_jk d_k` (two products and a subtraction each) and `N` divisions.

use crate::scalar::Real;
use nalgebra::SMatrix;

/// The factors of `X - shift I = L D L^T`: `l[i][j]` (`j < i`) the unit lower factor, `d` the
/// pivots and `inv_d` their reciprocals.
pub(crate) struct Ldl<T, const N: usize> {
    pub l: [[T; N]; N],
    pub d: [T; N],
    pub inv_d: [T; N],
}

/// `L D L^T` of `x - shift I` (only the lower triangle of `x` is read). With `floor =
/// Some(tiny)`, a pivot of magnitude at most `tiny` is replaced by `tiny` (inverse iteration:
/// a singular `X - shift I` only means that `shift` is an eigenvalue); with `None`, `None` is
/// returned at the first pivot that is not positive and finite (the matrix is then not proven
/// positive definite).
// Inlined on hosts (the tick's speed), shared on bare-metal targets (flash), as `frobenius`.
#[cfg_attr(not(target_os = "none"), inline(always))]
pub(crate) fn ldlt<T: Real, const N: usize>(
    x: &SMatrix<T, N, N>,
    shift: T,
    floor: Option<T>,
) -> Option<Ldl<T, N>> {
    let mut f = Ldl { l: [[T::zero(); N]; N], d: [T::zero(); N], inv_d: [T::zero(); N] };
    let Ldl { l, d, inv_d } = &mut f;
    for j in 0..N {
        let mut dj = x[(j, j)] - shift;
        for k in 0..j {
            dj -= l[j][k] * l[j][k] * d[k];
        }
        match floor {
            Some(tiny) => {
                if !(dj.abs() > tiny) {
                    dj = tiny;
                }
            }
            None => {
                if !(dj > T::zero() && dj.finite()) {
                    return None;
                }
            }
        }
        d[j] = dj;
        let inv = T::one() / dj;
        inv_d[j] = inv;
        for i in j + 1..N {
            let mut w = x[(i, j)];
            for k in 0..j {
                w -= l[i][k] * l[j][k] * d[k];
            }
            l[i][j] = w * inv;
        }
    }
    Some(f)
}

/// `true` if `P - delta I` (symmetric `P`; only its lower triangle is read) has an `L D L^T`
/// factorisation with positive, finite pivots, i.e. is proven positive definite when `delta`
/// covers the factorisation's backward error (see the module documentation).
pub(crate) fn positive_definite<T: Real, const N: usize>(p: &SMatrix<T, N, N>, delta: T) -> bool {
    ldlt(p, delta, None).is_some()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn definite_semidefinite_and_indefinite() {
        // Eigenvalues 3 - sqrt(3), 3, 3 + sqrt(3): definite, still so after a shift of 1, not
        // after one of 3 (then singular).
        let pd = Matrix3::new(4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0);
        assert!(positive_definite(&pd, 0.0));
        assert!(positive_definite(&pd, 1.0));
        assert!(!positive_definite(&pd, 3.0));
        let semi = Matrix3::new(1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(!positive_definite(&semi, 0.0));
        let nan = Matrix3::new(f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(!positive_definite(&nan, 0.0));
        // The factors reproduce the matrix; the floor replaces the zero pivot of `semi`.
        let f = ldlt(&pd, 0.0, None).unwrap();
        let l = Matrix3::from_fn(|i, j| if i == j { 1.0 } else { f.l[i][j] });
        let back = l * Matrix3::from_diagonal(&f.d.into()) * l.transpose();
        assert!((back - pd).abs().max() < 1e-15);
        let g = ldlt(&semi, 0.0, Some(1e-12)).unwrap();
        assert_eq!(g.d[1], 1e-12);
    }
}
