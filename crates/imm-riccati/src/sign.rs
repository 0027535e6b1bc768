//! The stable invariant subspace of the Hamiltonian from its matrix sign function, with the
//! Gauss-Jordan inverse the Newton iteration needs and the Householder least-squares solve
//! that turns `sign(H)` into `X`.

use faer::{Mat, MatRef, Side};

use crate::dense::{all_finite, have_avx2_fma, symmetrise};

/// `a * b + c`, fused (one rounding) when the caller was compiled with FMA, else two roundings.
#[inline(always)]
fn fmadd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// In-place inverse of the column-major `m x m` matrix `a` by Gauss-Jordan elimination with
/// partial (row) pivoting, `2 m^3` flops; `perm` and `f` are work vectors of length `m`.
/// Returns `ln |det A|`, or `None` (leaving `a` undefined) if a pivot is zero or not finite.
#[inline(always)]
fn invert_gj<const FMA: bool>(
    a: &mut [f64],
    m: usize,
    perm: &mut [usize],
    f: &mut [f64],
) -> Option<f64> {
    // ln |det A| = sum ln |pivot|, accumulated as a product that is folded into the logarithm
    // before it can over- or underflow.
    let (mut log_det, mut det) = (0.0_f64, 1.0_f64);
    for k in 0..m {
        let mut p = k;
        let mut best = a[k + k * m].abs();
        for i in k + 1..m {
            let v = a[i + k * m].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if !(best > 0.0 && best.is_finite()) {
            return None;
        }
        det *= best;
        if !(1e-100..=1e100).contains(&det) {
            log_det += det.ln();
            det = 1.0;
        }
        perm[k] = p;
        if p != k {
            for j in 0..m {
                a.swap(k + j * m, p + j * m);
            }
        }
        let d = 1.0 / a[k + k * m];
        // The multipliers of column k; column k of the result starts as e_k.
        let colk = &mut a[k * m..(k + 1) * m];
        f.copy_from_slice(colk);
        f[k] = 0.0;
        colk.fill(0.0);
        colk[k] = 1.0;
        // Row k scaled by 1 / pivot; then every column j gets `a_j -= a_kj f` (row k is left
        // alone as f_k = 0), four columns per pass so that each f_i is loaded once per pass.
        for j in 0..m {
            a[k + j * m] *= d;
        }
        let mut blocks = a.chunks_exact_mut(4 * m);
        for blk in &mut blocks {
            let (c0, rest) = blk.split_at_mut(m);
            let (c1, rest) = rest.split_at_mut(m);
            let (c2, c3) = rest.split_at_mut(m);
            let (r0, r1, r2, r3) = (c0[k], c1[k], c2[k], c3[k]);
            for i in 0..m {
                let fi = -f[i];
                c0[i] = fmadd::<FMA>(fi, r0, c0[i]);
                c1[i] = fmadd::<FMA>(fi, r1, c1[i]);
                c2[i] = fmadd::<FMA>(fi, r2, c2[i]);
                c3[i] = fmadd::<FMA>(fi, r3, c3[i]);
            }
        }
        for col in blocks.into_remainder().chunks_exact_mut(m) {
            let r = col[k];
            for (v, &fi) in col.iter_mut().zip(f.iter()) {
                *v = fmadd::<FMA>(-fi, r, *v);
            }
        }
    }
    // The row interchanges of P A become column interchanges of (P A)^-1, in reverse order.
    for k in (0..m).rev() {
        let p = perm[k];
        if p != k {
            for i in 0..m {
                a.swap(i + k * m, i + p * m);
            }
        }
    }
    a.iter().all(|v| v.is_finite()).then_some(log_det + det.ln())
}

/// Largest number of Newton iterations of the matrix sign function (the scaled iteration needs
/// 7.3 on average on the `n = 16` benchmark problems; no convergence within this many means
/// eigenvalues at or very near the imaginary axis, and the eigenvector method decides).
const SIGN_MAX_ITERS: usize = 30;

/// The sign iteration has converged once `||Z_{k+1} - Z_k||_1 <= SIGN_TOL ||Z_{k+1}||_1`: the
/// change measures the error of `Z_k`, and the quadratic convergence leaves `Z_{k+1}` with an
/// error of about its square, `eps` (`SIGN_TOL` is `sqrt(eps)`, rounded).
const SIGN_TOL: f64 = 1.5e-8;

/// After this many sign iterations a relative change that no longer falls means no
/// convergence (eigenvalues at or near the imaginary axis make the iteration wander), so an
/// infeasible problem costs about this many iterations, not [`SIGN_MAX_ITERS`], before the
/// eigenvector method decides.
const SIGN_STALL_AFTER: usize = 8;

/// Norm scaling of the sign iteration is switched off once the relative change is below this
/// (scaling speeds up the initial phase; near convergence it would spoil the quadratic rate).
const SIGN_SCALING_OFF: f64 = 1e-2;

/// The stable invariant subspace of the (balanced) Hamiltonian `h` (`2n x 2n`, column-major)
/// from its matrix sign function: returns `X'` with span `[I; X']` = the stable subspace, or
/// `None` if the iteration or the least-squares problem fails.
///
/// Scaled Newton iteration `Z <- (c Z + Z^-1 / c) / 2` from `Z = H` with determinantal
/// scaling `c = |det Z|^(-1/2n)` (Byers; Higham, *Functions of Matrices*, sec. 5.5; on the
/// `n = 16` benchmark problems it needs 7.3 iterations on average, Frobenius-norm scaling 9.1),
/// switched off near convergence ([`SIGN_SCALING_OFF`]); the inverse (and `det Z` from its
/// pivots) by Gauss-Jordan elimination ([`invert_gj`]). Then, as `(sign(H) + I) [I; X'] = 0`,
/// the overdetermined system `[Z12; Z22 + I] X' = -[Z11 + I; Z21]` by Householder least
/// squares ([`lstsq`]).
pub(crate) fn sign_subspace(h: &[f64], n: usize) -> Option<Mat<f64>> {
    #[cfg(target_arch = "x86_64")]
    if have_avx2_fma() {
        // SAFETY: the CPU supports AVX2 and FMA (checked at run time just above).
        return unsafe { sign_subspace_avx2(h, n) };
    }
    sign_subspace_impl::<false>(h, n)
}

/// [`sign_subspace_impl`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA (`have_avx2_fma`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sign_subspace_avx2(h: &[f64], n: usize) -> Option<Mat<f64>> {
    sign_subspace_impl::<true>(h, n)
}

/// The work of [`sign_subspace`]; `FMA` selects fused multiply-adds in the elimination.
#[inline(always)]
fn sign_subspace_impl<const FMA: bool>(h: &[f64], n: usize) -> Option<Mat<f64>> {
    let m = 2 * n;
    let mut z = h.to_vec();
    let mut zi = vec![0.0; m * m];
    let mut perm = vec![0_usize; m];
    let mut f = vec![0.0; m];
    let mut scale = true;
    let mut converged = false;
    let mut prev_rel = f64::INFINITY;
    for it in 1..=SIGN_MAX_ITERS {
        zi.copy_from_slice(&z);
        let log_det = invert_gj::<FMA>(&mut zi, m, &mut perm, &mut f)?;
        // Determinantal scaling c = |det Z|^(-1/m) (the pivots of the elimination give det Z).
        let c = if scale { (-log_det / m as f64).exp() } else { 1.0 };
        if !(c.is_finite() && c > 0.0) {
            return None;
        }
        let (a0, a1) = (0.5 * c, 0.5 / c);
        let (mut change, mut norm) = (0.0_f64, 0.0_f64);
        for (zc, zic) in z.chunks_exact_mut(m).zip(zi.chunks_exact(m)) {
            let (mut dc, mut nc) = (0.0, 0.0);
            for (v, &w) in zc.iter_mut().zip(zic) {
                let new = a0 * *v + a1 * w;
                dc += (new - *v).abs();
                nc += new.abs();
                *v = new;
            }
            change = change.max(dc);
            norm = norm.max(nc);
        }
        if !(change.is_finite() && norm.is_finite()) {
            return None;
        }
        if change <= SIGN_TOL * norm {
            converged = true;
            break;
        }
        let rel = change / norm;
        if it >= SIGN_STALL_AFTER && !(rel < prev_rel) {
            return None;
        }
        prev_rel = rel;
        if change <= SIGN_SCALING_OFF * norm {
            scale = false;
        }
    }
    if !converged {
        return None;
    }
    // [Z12; Z22 + I] X' = -[Z11 + I; Z21], column-major m x n each.
    let mut lhs = vec![0.0; m * n];
    let mut rhs = vec![0.0; m * n];
    for j in 0..n {
        for i in 0..m {
            lhs[i + j * m] = z[i + (n + j) * m] + if i == n + j { 1.0 } else { 0.0 };
            rhs[i + j * m] = -(z[i + j * m] + if i == j { 1.0 } else { 0.0 });
        }
    }
    let xb = lstsq(&mut lhs, &mut rhs, m, n)?;
    let mut x = Mat::from_fn(n, n, |i, j| xb[i + j * n]);
    symmetrise(&mut x);
    all_finite(x.as_ref()).then_some(x)
}

/// A column of `R` in [`lstsq`] counts as zero (rank deficient) below this times the largest
/// column norm of the matrix.
const LSTSQ_RANK_RTOL: f64 = 1e3 * f64::EPSILON;

/// Least-squares solution of `A X = B` (`A` column-major `m x n` of full rank, `B` `m x k` with
/// `k = n` here) by Householder QR (LAPACK `dgeqr2`/`dormqr`-style, unblocked); `a` and `b` are
/// overwritten. Returns `X` column-major `n x n`, or `None` if `A` is numerically rank deficient.
#[inline(always)]
fn lstsq(a: &mut [f64], b: &mut [f64], m: usize, n: usize) -> Option<Vec<f64>> {
    let k = b.len() / m;
    let amax = a.chunks_exact(m).map(|c| c.iter().map(|v| v * v).sum::<f64>()).fold(0.0, f64::max);
    let amax = amax.sqrt();
    let mut diag = vec![0.0; n];
    for j in 0..n {
        let (left, right) = a.split_at_mut((j + 1) * m);
        let col = &mut left[j * m..];
        let alpha = col[j];
        let sigma: f64 = col[j + 1..].iter().map(|v| v * v).sum();
        let norm = (alpha * alpha + sigma).sqrt();
        if !(norm > LSTSQ_RANK_RTOL * amax) {
            return None;
        }
        // v = x - beta e_1 with beta = -sign(alpha) ||x||; H = I - v v^T / (beta (beta - alpha))...
        // written as H = I - tau u u^T with u = v / v_0, u_0 = 1.
        let beta = if alpha >= 0.0 { -norm } else { norm };
        let v0 = alpha - beta;
        let tau = -v0 / beta;
        for v in col[j + 1..].iter_mut() {
            *v /= v0;
        }
        col[j] = 1.0;
        diag[j] = beta;
        let u = &col[j..];
        let apply = |c: &mut [f64]| {
            let c = &mut c[j..];
            let s: f64 = u.iter().zip(c.iter()).map(|(x, y)| x * y).sum::<f64>() * tau;
            for (cv, &uv) in c.iter_mut().zip(u) {
                *cv -= s * uv;
            }
        };
        for c in right.chunks_exact_mut(m) {
            apply(c);
        }
        for c in b.chunks_exact_mut(m) {
            apply(c);
        }
    }
    // Back substitution R X = (Q^T B)(0..n, :), R strictly upper part in a, diagonal in diag.
    let mut x = vec![0.0; n * k];
    for c in 0..k {
        let bc = &b[c * m..c * m + n];
        let xc = &mut x[c * n..(c + 1) * n];
        for i in (0..n).rev() {
            let mut v = bc[i];
            for j in i + 1..n {
                v -= a[i + j * m] * xc[j];
            }
            xc[i] = v / diag[i];
        }
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// `rcond_1(U1)` of the orthonormal basis `[U1; U2] = [I; X'] R^-1` of a graph subspace, `X'`
/// symmetric: `U1 = R^-1` with `R^T R = I + X'^2` (Cholesky), so
/// `rcond_1(U1) = 1 / (||R||_1 ||R^-1||_1)`. `None` if the Cholesky factorisation fails.
pub(crate) fn graph_basis_rcond(xb: MatRef<'_, f64>) -> Option<f64> {
    let n = xb.nrows();
    let mut g = xb.transpose() * xb;
    for i in 0..n {
        g[(i, i)] += 1.0;
    }
    let llt = g.llt(Side::Lower).ok()?;
    let l = llt.L();
    let mut li = Mat::<f64>::identity(n, n);
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, li.as_mut(), faer::Par::Seq);
    // ||R||_1 = ||L^T||_1 = ||L||_inf, and likewise for the inverse.
    let norm_inf = |m: MatRef<'_, f64>| {
        (0..n).map(|i| (0..n).map(|j| m[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max)
    };
    let p = norm_inf(l) * norm_inf(li.as_ref());
    (p.is_finite() && p > 0.0).then(|| 1.0 / p)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Gauss-Jordan inverse of a 2 x 2 matrix with a row interchange, its `ln |det|`, and
    /// the refusal of a singular matrix; the FMA and plain builds agree.
    #[test]
    fn gauss_jordan_inverts_and_reports_log_det() {
        // A = [[4, 3], [6, 3]] (column-major), det A = -6, A^-1 = [[-1/2, 1/2], [1, -2/3]].
        let want = [-0.5, 1.0, 0.5, -2.0 / 3.0];
        let (mut perm, mut f) = (vec![0; 2], vec![0.0; 2]);
        for fma in [false, true] {
            let mut a = vec![4.0, 6.0, 3.0, 3.0];
            let log_det = if fma {
                invert_gj::<true>(&mut a, 2, &mut perm, &mut f)
            } else {
                invert_gj::<false>(&mut a, 2, &mut perm, &mut f)
            }
            .expect("invertible");
            assert!((log_det - 6.0_f64.ln()).abs() <= 4.0 * f64::EPSILON, "{log_det}");
            for (v, w) in a.iter().zip(want) {
                assert!((v - w).abs() <= 4.0 * f64::EPSILON, "{a:?}");
            }
        }
        let mut singular = vec![1.0, 2.0, 2.0, 4.0];
        assert!(invert_gj::<false>(&mut singular, 2, &mut perm, &mut f).is_none());
    }
}
