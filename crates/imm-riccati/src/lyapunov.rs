//! The Lyapunov equation `F^T D + D F = C` by Bartels-Stewart on a real Schur form.

use faer::{Mat, MatRef};
// The one import of the core's 1x1 / 2x2 Sylvester kernel in this crate.
use imm_core::linalg::block_sylvester;

use crate::dense::{all_finite, symmetrise};
use crate::schur::{RealSchur, real_schur_balanced};

/// Solves the Lyapunov equation `F^T D + D F = C` (`C` symmetric) for symmetric `D`, given the
/// real Schur form `F = Z T Z^T` (Bartels-Stewart), or that of the balanced `T_b^-1 F T_b` from
/// [`real_schur_balanced`] (then `C` is mapped to `T_b C T_b` and the solution back by
/// `T_b^-1 D_b T_b^-1`, exactly: powers of two).
///
/// With `Y = Z^T D Z` and `G = Z^T C Z` the equation becomes `T^T Y + Y T = G`, solved block by
/// block in increasing block order: for diagonal blocks `T_kk` (`p x p`) and `T_ll` (`q x q`),
/// `p, q in {1, 2}`,
///
/// ```text
/// T_kk^T Y_kl + Y_kl T_ll = G_kl - sum_{i<k} T_ik^T Y_il - sum_{j<l} Y_kj T_jl,
/// ```
///
/// a `pq x pq` system solved by Gaussian elimination with complete pivoting; only `l >= k` is
/// solved and `Y_lk = Y_kl^T` mirrored. Then `D = Z Y Z^T`, symmetrised. `O(n^3)` flops
/// (`n^3` for the substitution, `8 n^3` for the two transformations). The solve is backward
/// stable in the sense of Bartels-Stewart (residual `O(n eps ||F|| ||D||)`); the forward error
/// grows with `1 / sep(F^T, -F)`, as for any method.
///
/// Returns `None` if a small system is exactly singular (`lambda_i + lambda_j = 0` to working
/// precision) or the result is not finite.
pub fn lyapunov_schur(schur: &RealSchur, c: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let (t, z) = (&schur.t, &schur.z);
    let n = t.nrows();
    // A balanced form (`F = T Fb T^-1`): `Fb^T Db + Db Fb = T C T` with `D = T^-1 Db T^-1`.
    let scale = |i: usize| if schur.scale.is_empty() { 1.0 } else { schur.scale[i] };
    let cb = Mat::from_fn(n, n, |i, j| scale(i) * c[(i, j)] * scale(j));
    let g = z.transpose() * (&cb * z);
    let mut y = Mat::<f64>::zeros(n, n);
    let nb = schur.blocks.len();
    for bk in 0..nb {
        let (k0, p) = (schur.blocks[bk], schur.block_len(bk));
        for bl in bk..nb {
            let (l0, q) = (schur.blocks[bl], schur.block_len(bl));
            // Right-hand side, column-major p x q.
            let mut rhs = [0.0_f64; 4];
            for jj in 0..q {
                let cidx = l0 + jj;
                for ii in 0..p {
                    let r = k0 + ii;
                    let mut v = g[(r, cidx)];
                    for i in 0..k0 {
                        v -= t[(i, r)] * y[(i, cidx)];
                    }
                    for j in 0..l0 {
                        v -= y[(r, j)] * t[(j, cidx)];
                    }
                    rhs[ii + p * jj] = v;
                }
            }
            // T_kk^T Y_kl + Y_kl T_ll = rhs, the core's smallest Sylvester solve.
            let block = |k0: usize, p: usize| {
                let mut b = [[0.0_f64; 2]; 2];
                for (a, row) in b.iter_mut().enumerate().take(p) {
                    for (c, v) in row.iter_mut().enumerate().take(p) {
                        *v = t[(k0 + a, k0 + c)];
                    }
                }
                b
            };
            let mut cb = [[0.0_f64; 2]; 2];
            for jj in 0..q {
                for ii in 0..p {
                    cb[ii][jj] = rhs[ii + p * jj];
                }
            }
            let sol = block_sylvester(&block(k0, p), p, &block(l0, q), q, &cb)?;
            for jj in 0..q {
                for ii in 0..p {
                    let v = sol[ii][jj];
                    y[(k0 + ii, l0 + jj)] = v;
                    y[(l0 + jj, k0 + ii)] = v;
                }
            }
        }
    }
    let db = z * (&y * z.transpose());
    let mut d = Mat::from_fn(n, n, |i, j| db[(i, j)] / (scale(i) * scale(j)));
    symmetrise(&mut d);
    all_finite(d.as_ref()).then_some(d)
}

/// Solves the Lyapunov equation `F^T D + D F = C` (`C` symmetric) for symmetric `D` by
/// [`real_schur_balanced`] and [`lyapunov_schur`] (Bartels-Stewart, `O(n^3)`). Returns `None`
/// if the Schur iteration fails, `F^T` and `-F` share an eigenvalue (to working precision), or
/// the result is not finite.
pub fn solve_lyapunov_dyn(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Option<Mat<f64>> {
    lyapunov_schur(&real_schur_balanced(f)?, c)
}

/// Test oracle: solves `F^T D + D F = C` exactly by the symmetric Kronecker (vech) system
/// (`n(n+1)/2` unknowns, faer's partially pivoted LU, `O(n^6)`).
#[cfg(test)]
fn lyapunov_kron(f: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::solvers::Solve;
    let n = f.nrows();
    let m = n * (n + 1) / 2;
    let mut k = Mat::<f64>::zeros(m, m);
    let mut rhs = Mat::<f64>::zeros(m, 1);
    for i in 0..n {
        for j in i..n {
            let row = vech_index(i, j, n);
            rhs[(row, 0)] = c[(i, j)];
            for l in 0..n {
                // (F^T D)_ij = sum_l F_li D_lj ; (D F)_ij = sum_l D_il F_lj
                k[(row, vech_index(l, j, n))] += f[(l, i)];
                k[(row, vech_index(i, l, n))] += f[(l, j)];
            }
        }
    }
    let sol = k.partial_piv_lu().solve(rhs.as_ref());
    Mat::from_fn(n, n, |i, j| sol[(vech_index(i, j, n), 0)])
}

#[cfg(test)]
#[inline]
fn vech_index(i: usize, j: usize, n: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    // Upper triangle packed by rows: row i starts at sum_{k<i} (n - k) = i n - i (i - 1) / 2.
    i * n - i * i.saturating_sub(1) / 2 + j - i
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schur::real_schur;
    use crate::schur::tests::{random_stable, random_symmetric};
    use faer::mat;

    /// Lyapunov solves of a well-conditioned 3x3 problem agree to near round-off.
    const LYAP_TOL: f64 = 1e-12;

    /// Bartels-Stewart agrees with the exact Kronecker oracle to `LYAP_RANDOM_TOL` (relative,
    /// Frobenius) on random stable matrices with `sep` bounded away from zero: both solve the
    /// same equation backward stably, so they differ by about `n eps / sep`.
    const LYAP_RANDOM_TOL: f64 = 1e-11;

    #[test]
    fn vech_index_is_a_bijection() {
        for n in 1..7 {
            let mut seen = vec![false; n * (n + 1) / 2];
            for i in 0..n {
                for j in i..n {
                    let k = vech_index(i, j, n);
                    assert!(!seen[k]);
                    seen[k] = true;
                    assert_eq!(k, vech_index(j, i, n));
                }
            }
            assert!(seen.iter().all(|&b| b));
        }
    }

    #[test]
    fn lyapunov_schur_agrees_with_kronecker_oracle() {
        let f = mat![[-1.0, 2.0, 0.0], [0.0, -3.0, 1.0], [0.5, 0.0, -2.0]];
        let c = mat![[1.0, 0.2, 0.0], [0.2, 2.0, 0.3], [0.0, 0.3, 1.5]];
        let dk = lyapunov_kron(f.as_ref(), c.as_ref());
        let ds = solve_lyapunov_dyn(f.as_ref(), c.as_ref()).expect("finite");
        let res = f.transpose() * &ds + &ds * &f - &c;
        assert!(res.norm_l2() < LYAP_TOL * c.norm_l2());
        assert!((&dk - &ds).norm_l2() < LYAP_TOL * dk.norm_l2());
        let mut pairs = 0;
        for n in [1, 2, 3, 5, 8, 12, 16, 20] {
            for seed in 1..6_u64 {
                let f = random_stable(n, seed * 31 + n as u64, 0.1);
                let c = random_symmetric(n, seed * 57 + n as u64);
                let sch = real_schur(f.as_ref()).expect("schur");
                pairs +=
                    sch.blocks.iter().enumerate().filter(|(b, _)| sch.block_len(*b) == 2).count();
                let ds = lyapunov_schur(&sch, c.as_ref()).expect("finite");
                let dk = lyapunov_kron(f.as_ref(), c.as_ref());
                let err = (&ds - &dk).norm_l2() / dk.norm_l2();
                assert!(err <= LYAP_RANDOM_TOL, "n = {n}, seed {seed}: {err:e}");
                let res = f.transpose() * &ds + &ds * &f - &c;
                let scale = 2.0 * f.norm_l2() * ds.norm_l2() + c.norm_l2();
                assert!(res.norm_l2() <= LYAP_RANDOM_TOL * scale, "n = {n}: residual");
                assert_eq!(ds, ds.transpose().to_owned());
            }
        }
        assert!(pairs > 20, "the random set must exercise 2 x 2 blocks ({pairs})");
    }

    #[test]
    fn lyapunov_schur_refuses_singular_equation() {
        // F = diag(1, -1): lambda_1 + lambda_2 = 0, so F^T D + D F = C has no unique solution.
        let f = mat![[1.0, 0.0], [0.0, -1.0]];
        let c = mat![[1.0, 1.0], [1.0, 1.0]];
        assert!(solve_lyapunov_dyn(f.as_ref(), c.as_ref()).is_none());
    }
}
