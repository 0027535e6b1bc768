//! The smallest Sylvester equations: one pair of diagonal blocks (`1 x 1` or `2 x 2`) of a
//! quasi-triangular or block-diagonal matrix, as the Lyapunov solvers meet them block by
//! block (Bartels-Stewart on a real Schur form in the `imm-riccati` crate's `lyapunov`
//! module, the eigenvector basis of the cold solve in the private module
//! `riccati::eigenbasis`).
//!
//! Algorithm: the Kronecker form, of runtime size `p q <= 4`, by Gaussian elimination with
//! complete pivoting (not [`super::lu`]'s partial pivoting on compile-time sizes: the size here
//! is known only at run time, and the block systems are the nearly singular ones when two
//! eigenvalues nearly cancel, `l_i + m_j ~ 0`). Accuracy: backward stable; the forward error
//! grows with `1 / min |l_i + m_j|` over the blocks' eigenvalues. Cost: at most 30
//! multiply-adds and 8 divisions for a `4 x 4` system.

use crate::scalar::Real;

/// Solves `Lp^T F + F Lq = C` for the `p x q` matrix `F` (`p, q` in `{1, 2}`; the blocks and
/// `C` in the leading entries of their arrays, `a[row][col]`), through its Kronecker form
/// `(I_q (x) Lp^T + Lq^T (x) I_p) vec(F) = vec(C)` (at most `4 x 4`) by Gaussian elimination
/// with complete pivoting: backward stable for these sizes, the forward error growing with
/// the reciprocal of the smallest `|l_i + m_j|` over the blocks' eigenvalues. `None` if `p` or
/// `q` is not 1 or 2, a pivot is exactly zero, or `F` is not finite.
#[inline]
pub fn block_sylvester<T: Real>(
    lp: &[[T; 2]; 2],
    p: usize,
    lq: &[[T; 2]; 2],
    q: usize,
    c: &[[T; 2]; 2],
) -> Option<[[T; 2]; 2]> {
    if !(1..=2).contains(&p) || !(1..=2).contains(&q) {
        return None;
    }
    let dim = p * q;
    // Unknown u = i + p j for F[i][j].
    let mut m = [[T::zero(); 4]; 4];
    let mut rhs = [T::zero(); 4];
    for j in 0..q {
        for i in 0..p {
            let u = i + p * j;
            rhs[u] = c[i][j];
            // (Lp^T F)[i][j] = sum_k Lp[k][i] F[k][j].
            for (k, row) in lp.iter().enumerate().take(p) {
                m[u][k + p * j] += row[i];
            }
            // (F Lq)[i][j] = sum_l F[i][l] Lq[l][j].
            for (l, row) in lq.iter().enumerate().take(q) {
                m[u][i + p * l] += row[j];
            }
        }
    }
    let x = solve_complete_pivoting(&mut m, &mut rhs, dim)?;
    let mut f = [[T::zero(); 2]; 2];
    for j in 0..q {
        for i in 0..p {
            f[i][j] = x[i + p * j];
        }
    }
    Some(f)
}

/// Solves the leading `dim x dim` (`dim <= 4`) system `m x = rhs` by Gaussian elimination with
/// complete pivoting; `None` if a pivot is exactly zero or the solution is not finite.
#[inline]
fn solve_complete_pivoting<T: Real>(
    m: &mut [[T; 4]; 4],
    rhs: &mut [T; 4],
    dim: usize,
) -> Option<[T; 4]> {
    let mut perm = [0_usize, 1, 2, 3];
    for k in 0..dim {
        let (mut pi, mut pj, mut best) = (k, k, -T::one());
        #[allow(clippy::needless_range_loop)]
        for i in k..dim {
            for j in k..dim {
                let v = m[i][j].abs();
                if v > best {
                    (best, pi, pj) = (v, i, j);
                }
            }
        }
        if !(best > T::zero()) {
            return None;
        }
        m.swap(k, pi);
        rhs.swap(k, pi);
        if pj != k {
            for row in m.iter_mut() {
                row.swap(k, pj);
            }
            perm.swap(k, pj);
        }
        let inv = T::one() / m[k][k];
        for i in k + 1..dim {
            let f = m[i][k] * inv;
            for j in k..dim {
                let v = m[k][j];
                m[i][j] -= f * v;
            }
            let v = rhs[k];
            rhs[i] -= f * v;
        }
    }
    let mut x = [T::zero(); 4];
    for i in (0..dim).rev() {
        let mut v = rhs[i];
        for j in i + 1..dim {
            v -= m[i][j] * x[j];
        }
        x[i] = v / m[i][i];
    }
    let mut out = [T::zero(); 4];
    for k in 0..dim {
        out[perm[k]] = x[k];
    }
    out[..dim].iter().all(|v| v.finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every size pair: the residual of the solution is at rounding level, and a singular
    /// pair of blocks (`l + m = 0`) is refused.
    #[test]
    fn solves_every_size_pair_and_refuses_singular_ones() {
        let lp = [[-1.0, 2.0], [-3.0, -1.0]];
        let lq = [[-2.0, 0.5], [-4.0, -2.0]];
        let c = [[1.0, -2.0], [0.5, 3.0]];
        for p in 1..=2 {
            for q in 1..=2 {
                let f = block_sylvester(&lp, p, &lq, q, &c).unwrap();
                for i in 0..p {
                    for j in 0..q {
                        let mut r: f64 = -c[i][j];
                        for k in 0..p {
                            r += lp[k][i] * f[k][j];
                        }
                        for l in 0..q {
                            r += f[i][l] * lq[l][j];
                        }
                        assert!(r.abs() <= 1e-14, "p {p} q {q}: residual {r}");
                    }
                }
            }
        }
        let one = [[1.0, 0.0], [0.0, 0.0]];
        let minus = [[-1.0, 0.0], [0.0, 0.0]];
        assert!(block_sylvester(&one, 1, &minus, 1, &c).is_none());
        assert!(block_sylvester(&one, 3, &minus, 1, &c).is_none());
    }
}
