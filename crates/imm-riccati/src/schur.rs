//! Real Schur decomposition of any square matrix: Householder Hessenberg reduction and the
//! Francis implicit double-shift QR iteration (faer 0.24 exposes no public real Schur form).
//!
//! The fixed-size core has its own Hessenberg reduction and Francis iteration (imm-core's
//! `riccati/schur.rs`): that one works on stack matrices of the compile-time size `2N <= 16`,
//! without allocation, generic over `f32`/`f64` for the firmware; this one serves any `n` on
//! the heap in `f64`, with the balanced variant the Lyapunov solves of the refinement need.

use faer::{Mat, MatRef, c64};

use crate::balance::balancing_diagonal;
use crate::dense::all_finite;

/// Largest number of Francis double-shift iterations per eigenvalue in [`real_schur`]
/// (LAPACK's `dlahqr` allows 30 per eigenvalue; EISPACK's `hqr2` 30 in total per eigenvalue,
/// with exceptional shifts at iterations 10 and 30).
const SCHUR_ITERS_PER_EIGENVALUE: usize = 40;

/// A real Schur decomposition `F = Z T Z^T`: `Z` orthogonal, `T` upper quasi-triangular with
/// `1 x 1` blocks (real eigenvalues) and `2 x 2` blocks (complex-conjugate pairs) on its
/// diagonal; the entries below the block diagonal are exactly zero.
#[derive(Clone, Debug)]
pub struct RealSchur {
    /// The quasi-triangular factor `T`.
    pub t: Mat<f64>,
    /// The orthogonal factor `Z`.
    pub z: Mat<f64>,
    /// Start indices of the diagonal blocks, in increasing order (a block ends where the next
    /// starts, the last one at `n`).
    pub blocks: Vec<usize>,
    /// The balancing diagonal `t` of [`real_schur_balanced`] (empty for [`real_schur`]): then
    /// `Z T Z^T = diag(t)^-1 F diag(t)`, which has the eigenvalues of `F`, and
    /// [`lyapunov_schur`](crate::lyapunov_schur) maps its equation accordingly.
    pub scale: Vec<f64>,
}

impl RealSchur {
    /// Size of the diagonal block starting at `blocks[b]`.
    pub fn block_len(&self, b: usize) -> usize {
        self.blocks.get(b + 1).copied().unwrap_or(self.t.nrows()) - self.blocks[b]
    }

    /// The eigenvalues, read off the diagonal blocks (a `2 x 2` block `[[a, b], [c, d]]` gives
    /// `(a + d)/2 +- sqrt(((a - d)/2)^2 + b c)`).
    pub fn eigenvalues(&self) -> Vec<c64> {
        let t = &self.t;
        let mut out = Vec::with_capacity(t.nrows());
        for b in 0..self.blocks.len() {
            let k = self.blocks[b];
            if self.block_len(b) == 1 {
                out.push(c64::new(t[(k, k)], 0.0));
                continue;
            }
            let (a11, a12, a21, a22) = (t[(k, k)], t[(k, k + 1)], t[(k + 1, k)], t[(k + 1, k + 1)]);
            let mean = 0.5 * (a11 + a22);
            let p = 0.5 * (a11 - a22);
            let disc = p * p + a12 * a21;
            if disc < 0.0 {
                let im = (-disc).sqrt();
                out.push(c64::new(mean, im));
                out.push(c64::new(mean, -im));
            } else {
                let r = disc.sqrt();
                out.push(c64::new(mean + r, 0.0));
                out.push(c64::new(mean - r, 0.0));
            }
        }
        out
    }
}

/// Column-major dense square work matrix for the unblocked kernels below.
struct Work {
    n: usize,
    d: Vec<f64>,
}

impl Work {
    #[inline]
    fn get(&self, i: usize, j: usize) -> f64 {
        self.d[i + j * self.n]
    }
    #[inline]
    fn set(&mut self, i: usize, j: usize, v: f64) {
        self.d[i + j * self.n] = v;
    }
    fn to_mat(&self) -> Mat<f64> {
        Mat::from_fn(self.n, self.n, |i, j| self.get(i, j))
    }
}

/// Real Schur decomposition `F = Z T Z^T` of a square matrix (faer 0.24 has no public real
/// Schur form, so it is computed here).
///
/// Algorithm: Householder reduction to upper Hessenberg form with the transformations
/// accumulated in `Z` (EISPACK `orthes`/`ortran`), then the Francis implicit double-shift QR
/// iteration with Wilkinson's and MATLAB's exceptional shifts (EISPACK `hqr2`, as in JAMA),
/// deflating on negligible subdiagonal entries (`|h_{l,l-1}| < eps (|h_{l-1,l-1}| + |h_ll|)`),
/// with `2 x 2` blocks of real eigenvalues split by a rotation. Both phases apply only
/// orthogonal transformations, so the computed factors are backward stable:
/// `Z T Z^T = F + E` with `||E|| = O(n eps ||F||)` and `Z^T Z = I + O(n eps)`. Cost about
/// `25 n^3` flops.
///
/// imm-core has the fixed-size copy of both phases (`riccati/schur.rs`: stack matrices of
/// size `2N <= 16`, no allocation, `f32`/`f64`, for the firmware); this one is for any `n`.
///
/// Returns `None` if `F` is not square, contains NaN or infinities, or the iteration did not
/// converge within `SCHUR_ITERS_PER_EIGENVALUE` iterations per eigenvalue.
pub fn real_schur(f: MatRef<'_, f64>) -> Option<RealSchur> {
    let nn = f.nrows();
    if f.ncols() != nn || !all_finite(f) {
        return None;
    }
    let mut h = work_copy(f);
    let mut v = Work { n: nn, d: vec![0.0; nn * nn] };
    for i in 0..nn {
        v.set(i, i, 1.0);
    }
    if nn == 0 {
        return Some(RealSchur {
            t: Mat::zeros(0, 0),
            z: Mat::zeros(0, 0),
            blocks: Vec::new(),
            scale: Vec::new(),
        });
    }
    hessenberg(&mut h, &mut v);
    let mut is_block = vec![false; nn];
    francis_qr(&mut h, &mut v, &mut is_block)?;
    // Clean T: zero below the block diagonal.
    for j in 0..nn {
        for i in j + 1..nn {
            if !(i == j + 1 && is_block[j]) {
                h.set(i, j, 0.0);
            }
        }
    }
    let mut blocks = Vec::with_capacity(nn);
    let mut k = 0;
    while k < nn {
        blocks.push(k);
        k += if is_block[k] { 2 } else { 1 };
    }
    let (t, z) = (h.to_mat(), v.to_mat());
    (all_finite(t.as_ref()) && all_finite(z.as_ref())).then_some(RealSchur {
        t,
        z,
        blocks,
        scale: Vec::new(),
    })
}

/// [`real_schur`] of the balanced `T^-1 F T` (`T = diag(t)`, powers of two from a
/// Parlett-Reinsch balancing of `F`, kept in [`RealSchur::scale`]), for Lyapunov equations
/// with [`lyapunov_schur`](crate::lyapunov_schur). A closed loop `A - S X` can be far from normal in the caller's
/// coordinates (CAREX 4.4: `||A - S X||_F = 3e11` with eigenvalues of modulus below 100):
/// the Schur form's backward error `eps ||F||` then swamps `sep(F^T, -F)` and the
/// Bartels-Stewart solution is meaningless, while the balanced one is accurate.
pub fn real_schur_balanced(f: MatRef<'_, f64>) -> Option<RealSchur> {
    if f.ncols() != f.nrows() || !all_finite(f) {
        return None;
    }
    let t = balancing_diagonal(f);
    let fb = Mat::from_fn(f.nrows(), f.nrows(), |i, j| f[(i, j)] * t[j] / t[i]);
    let mut sch = real_schur(fb.as_ref())?;
    sch.scale = t;
    Some(sch)
}

fn work_copy(f: MatRef<'_, f64>) -> Work {
    let nn = f.nrows();
    let mut h = Work { n: nn, d: vec![0.0; nn * nn] };
    for j in 0..nn {
        for i in 0..nn {
            h.set(i, j, f[(i, j)]);
        }
    }
    h
}

/// The eigenvalues of a square matrix by the same Hessenberg reduction and Francis iteration as
/// [`real_schur`], without accumulating Schur vectors and with the QR sweeps restricted to the
/// active diagonal window (EISPACK `hqr`): about a third of the work of [`real_schur`]. The
/// eigenvalues come in the same order as [`RealSchur::eigenvalues`] (complex pairs as
/// `re + i im`, `re - i im`).
///
/// Returns `None` for a non-square or non-finite `F` or if the iteration does not converge.
pub fn real_eigenvalues(f: MatRef<'_, f64>) -> Option<Vec<c64>> {
    let nn = f.nrows();
    if f.ncols() != nn || !all_finite(f) {
        return None;
    }
    let mut h = work_copy(f);
    let mut v = Work { n: 0, d: Vec::new() };
    hessenberg(&mut h, &mut v);
    let mut is_block = vec![false; nn];
    francis_qr(&mut h, &mut v, &mut is_block)?;
    let mut blocks = Vec::with_capacity(nn);
    let mut k = 0;
    while k < nn {
        blocks.push(k);
        k += if is_block[k] { 2 } else { 1 };
    }
    // Only the diagonal blocks of T are read.
    let sch = RealSchur { t: h.to_mat(), z: Mat::zeros(0, 0), blocks, scale: Vec::new() };
    let ev = sch.eigenvalues();
    ev.iter().all(|z| z.re.is_finite() && z.im.is_finite()).then_some(ev)
}

/// Householder reduction of `h` to upper Hessenberg form, `v <- v Q` (EISPACK `orthes` and
/// `ortran`); the entries below the subdiagonal are set to zero.
fn hessenberg(h: &mut Work, v: &mut Work) {
    let n = h.n;
    if n < 3 {
        return;
    }
    let high = n - 1;
    let mut ort = vec![0.0; n];
    let mut gbuf = vec![0.0; n];
    for m in 1..high {
        let scale: f64 = (m..=high).map(|i| h.get(i, m - 1).abs()).sum();
        if scale == 0.0 {
            continue;
        }
        let mut hh = 0.0;
        for i in (m..=high).rev() {
            ort[i] = h.get(i, m - 1) / scale;
            hh += ort[i] * ort[i];
        }
        let mut g = hh.sqrt();
        if ort[m] > 0.0 {
            g = -g;
        }
        hh -= ort[m] * g;
        ort[m] -= g;
        // H = (I - u u^T / hh) H (I - u u^T / hh), on contiguous column slices.
        let u = &ort[m..=high];
        for j in m..n {
            let col = &mut h.d[j * n + m..=j * n + high];
            let mut f = 0.0;
            for (&o, &c) in u.iter().zip(col.iter()).rev() {
                f += o * c;
            }
            f /= hh;
            for (c, &o) in col.iter_mut().zip(u) {
                *c -= f * o;
            }
        }
        // Row sums g_i = sum_j u_j h_ij (accumulated in the same order, j descending).
        let rows = &mut gbuf[..=high];
        rows.fill(0.0);
        for j in (m..=high).rev() {
            let o = ort[j];
            for (gi, &c) in rows.iter_mut().zip(&h.d[j * n..=j * n + high]) {
                *gi += o * c;
            }
        }
        for gi in rows.iter_mut() {
            *gi /= hh;
        }
        for j in m..=high {
            let o = ort[j];
            for (c, &gi) in h.d[j * n..=j * n + high].iter_mut().zip(rows.iter()) {
                *c -= gi * o;
            }
        }
        // Column m - 1 is not touched by the two updates: below the subdiagonal it keeps the
        // unscaled Householder vector, used by the accumulation below.
        ort[m] *= scale;
        h.set(m, m - 1, scale * g);
    }
    // Accumulate V = Q (EISPACK ortran), backwards; skipped without Schur vectors (`v.n == 0`).
    let accumulate = v.n > 0;
    for m in (1..high).rev().filter(|_| accumulate) {
        let hm = h.get(m, m - 1);
        if hm == 0.0 {
            continue;
        }
        // u = (ort[m], h(m+1, m-1), .., h(high, m-1)) and u^T u / 2 = -ort[m] h(m, m-1).
        for i in m + 1..=high {
            ort[i] = h.get(i, m - 1);
        }
        let u = &ort[m..=high];
        for j in m..=high {
            let col = &mut v.d[j * n + m..=j * n + high];
            let mut g = 0.0;
            for (&o, &c) in u.iter().zip(col.iter()) {
                g += o * c;
            }
            // Double division avoids a possible underflow.
            g = (g / ort[m]) / hm;
            for (c, &o) in col.iter_mut().zip(u) {
                *c += g * o;
            }
        }
    }
    for j in 0..n {
        for i in j + 2..n {
            h.set(i, j, 0.0);
        }
    }
}

/// Francis double-shift QR iteration on the upper Hessenberg `h` (EISPACK `hqr2`, Schur part),
/// accumulating into `v`; marks in `is_block` the first index of each `2 x 2` block of a
/// complex-conjugate pair. Returns `None` if the iteration does not converge.
fn francis_qr(h: &mut Work, v: &mut Work, is_block: &mut [bool]) -> Option<()> {
    let nn = h.n;
    let eps = f64::EPSILON;
    let mut exshift = 0.0;
    let mut norm = 0.0;
    for i in 0..nn {
        for j in i.saturating_sub(1)..nn {
            norm += h.get(i, j).abs();
        }
    }
    if norm == 0.0 {
        return Some(());
    }
    let max_iter = SCHUR_ITERS_PER_EIGENVALUE * nn;
    let mut total_iter = 0;
    let mut iter = 0;
    // `n` is the last unconverged row, signed so that deflating the top 2 x 2 ends the loop.
    let mut n = nn as isize - 1;
    while n >= 0 {
        let nu = n as usize;
        // Look for a single small subdiagonal element.
        let mut l = nu;
        while l > 0 {
            let mut s = h.get(l - 1, l - 1).abs() + h.get(l, l).abs();
            if s == 0.0 {
                s = norm;
            }
            if h.get(l, l - 1).abs() <= eps * s {
                break;
            }
            l -= 1;
        }
        if l == nu {
            // One root.
            h.set(nu, nu, h.get(nu, nu) + exshift);
            if nu > 0 {
                h.set(nu, nu - 1, 0.0);
            }
            n -= 1;
            iter = 0;
        } else if l + 1 == nu {
            // Two roots.
            let w = h.get(nu, nu - 1) * h.get(nu - 1, nu);
            let p = (h.get(nu - 1, nu - 1) - h.get(nu, nu)) / 2.0;
            let q = p * p + w;
            let mut z = q.abs().sqrt();
            h.set(nu, nu, h.get(nu, nu) + exshift);
            h.set(nu - 1, nu - 1, h.get(nu - 1, nu - 1) + exshift);
            if nu >= 2 {
                h.set(nu - 1, nu - 2, 0.0);
            }
            if q >= 0.0 {
                // Real pair: split the block by a rotation.
                z = if p >= 0.0 { p + z } else { p - z };
                let x = h.get(nu, nu - 1);
                let s = x.abs() + z.abs();
                let (mut p, mut q) = (x / s, z / s);
                let r = (p * p + q * q).sqrt();
                p /= r;
                q /= r;
                // Without Schur vectors only the 2 x 2 block itself is needed.
                let (jend, ilo) = if v.n > 0 { (nn, 0) } else { (nu + 1, nu - 1) };
                for j in nu - 1..jend {
                    let z = h.get(nu - 1, j);
                    h.set(nu - 1, j, q * z + p * h.get(nu, j));
                    h.set(nu, j, q * h.get(nu, j) - p * z);
                }
                for i in ilo..=nu {
                    let z = h.get(i, nu - 1);
                    h.set(i, nu - 1, q * z + p * h.get(i, nu));
                    h.set(i, nu, q * h.get(i, nu) - p * z);
                }
                for i in 0..v.n {
                    let z = v.get(i, nu - 1);
                    v.set(i, nu - 1, q * z + p * v.get(i, nu));
                    v.set(i, nu, q * v.get(i, nu) - p * z);
                }
                h.set(nu, nu - 1, 0.0);
            } else {
                is_block[nu - 1] = true;
            }
            n -= 2;
            iter = 0;
        } else {
            // No convergence yet: a double-shift QR step on rows and columns l..=n.
            let mut x = h.get(nu, nu);
            let mut y = h.get(nu - 1, nu - 1);
            let mut w = h.get(nu, nu - 1) * h.get(nu - 1, nu);
            if iter == 10 {
                // Wilkinson's original ad hoc shift.
                exshift += x;
                for i in 0..=nu {
                    h.set(i, i, h.get(i, i) - x);
                }
                let s = h.get(nu, nu - 1).abs() + h.get(nu - 1, nu - 2).abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            if iter == 30 {
                // MATLAB's ad hoc shift.
                let mut s = (y - x) / 2.0;
                s = s * s + w;
                if s > 0.0 {
                    s = s.sqrt();
                    if y < x {
                        s = -s;
                    }
                    s = x - w / ((y - x) / 2.0 + s);
                    for i in 0..=nu {
                        h.set(i, i, h.get(i, i) - s);
                    }
                    exshift += s;
                    x = 0.964;
                    y = x;
                    w = x;
                }
            }
            iter += 1;
            total_iter += 1;
            if total_iter > max_iter {
                return None;
            }
            // Look for two consecutive small subdiagonal elements.
            let mut m = nu - 2;
            let (mut p, mut q, mut r);
            loop {
                let z = h.get(m, m);
                let rr = x - z;
                let ss = y - z;
                p = (rr * ss - w) / h.get(m + 1, m) + h.get(m, m + 1);
                q = h.get(m + 1, m + 1) - z - rr - ss;
                r = h.get(m + 2, m + 1);
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let lhs = h.get(m, m - 1).abs() * (q.abs() + r.abs());
                let rhs = eps
                    * (p.abs() * (h.get(m - 1, m - 1).abs() + z.abs() + h.get(m + 1, m + 1).abs()));
                if lhs < rhs {
                    break;
                }
                m -= 1;
            }
            for i in m + 2..=nu {
                h.set(i, i - 2, 0.0);
                if i > m + 2 {
                    h.set(i, i - 3, 0.0);
                }
            }
            for k in m..nu {
                let notlast = k != nu - 1;
                if k != m {
                    p = h.get(k, k - 1);
                    q = h.get(k + 1, k - 1);
                    r = if notlast { h.get(k + 2, k - 1) } else { 0.0 };
                    x = p.abs() + q.abs() + r.abs();
                    if x == 0.0 {
                        continue;
                    }
                    p /= x;
                    q /= x;
                    r /= x;
                }
                let mut s = (p * p + q * q + r * r).sqrt();
                if p < 0.0 {
                    s = -s;
                }
                if s == 0.0 {
                    continue;
                }
                if k != m {
                    h.set(k, k - 1, -s * x);
                } else if l != m {
                    h.set(k, k - 1, -h.get(k, k - 1));
                }
                p += s;
                x = p / s;
                y = q / s;
                let z = r / s;
                q /= p;
                r /= p;
                // Row modification (without Schur vectors only the active window l..=nu).
                let (jend, ilo) = if v.n > 0 { (nn, 0) } else { (nu + 1, l) };
                let width = if notlast { 3 } else { 2 };
                for j in k..jend {
                    let c = &mut h.d[j * nn + k..j * nn + k + width];
                    let mut p = c[0] + q * c[1];
                    if notlast {
                        p += r * c[2];
                        c[2] -= p * z;
                    }
                    c[0] -= p * x;
                    c[1] -= p * y;
                }
                // Column modification, then the accumulation, on contiguous column slices.
                let reflect = |cols: &mut [f64], n: usize, rows: core::ops::Range<usize>| {
                    let (c0, rest) = cols.split_at_mut(n);
                    let (c1, c2) = rest.split_at_mut(n);
                    let (c0, c1) = (&mut c0[rows.clone()], &mut c1[rows.clone()]);
                    if notlast {
                        let c2 = &mut c2[rows];
                        for ((a0, a1), a2) in c0.iter_mut().zip(c1.iter_mut()).zip(c2.iter_mut()) {
                            let p = x * *a0 + y * *a1 + z * *a2;
                            *a2 -= p * r;
                            *a0 -= p;
                            *a1 -= p * q;
                        }
                    } else {
                        for (a0, a1) in c0.iter_mut().zip(c1.iter_mut()) {
                            let p = x * *a0 + y * *a1;
                            *a0 -= p;
                            *a1 -= p * q;
                        }
                    }
                };
                reflect(&mut h.d[k * nn..(k + width) * nn], nn, ilo..nu.min(k + 3) + 1);
                if v.n > 0 {
                    reflect(&mut v.d[k * nn..(k + width) * nn], nn, 0..nn);
                }
            }
        }
    }
    Some(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use faer::mat;

    /// `||Z T Z^T - F|| <= SCHUR_TOL ||F||` and `||Z^T Z - I|| <= SCHUR_TOL`: backward stability
    /// of the Schur form (`O(n eps)`, `n <= 40` here).
    const SCHUR_TOL: f64 = 1e-13;

    /// Simple eigenvalues of two backward-stable Schur forms agree to `cond(lambda) * n eps`;
    /// `1e-8` (relative to `||F||`) allows condition numbers up to about `1e6`.
    const EIG_SIMPLE_TOL: f64 = 1e-8;

    /// A triple (defective) eigenvalue moves by about `eps^(1/3) = 6e-6` under rounding.
    const EIG_TRIPLE_TOL: f64 = 1e-4;

    /// Deterministic xorshift generator of uniform numbers in `[-1, 1)`.
    pub(crate) fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed | 1;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1_u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    /// A random matrix shifted to be stable (`max Re lambda <= -margin`), with complex pairs.
    pub(crate) fn random_stable(n: usize, seed: u64, margin: f64) -> Mat<f64> {
        let mut next = uniform(seed);
        let mut f = Mat::from_fn(n, n, |_, _| 2.0 * next());
        let max_re = f.eigenvalues().expect("eig").iter().map(|z| z.re).fold(f64::MIN, f64::max);
        for i in 0..n {
            f[(i, i)] -= max_re + margin;
        }
        f
    }

    pub(crate) fn random_symmetric(n: usize, seed: u64) -> Mat<f64> {
        let mut next = uniform(seed);
        let c = Mat::from_fn(n, n, |_, _| next());
        &c + c.transpose()
    }

    fn check_schur(f: MatRef<'_, f64>, eig_tol: f64) -> RealSchur {
        let n = f.nrows();
        let sch = real_schur(f).expect("schur converges");
        let back = &sch.z * &sch.t * sch.z.transpose();
        let scale = f.norm_l2().max(f64::MIN_POSITIVE);
        assert!((&back - f).norm_l2() <= SCHUR_TOL * scale, "backward error");
        let ortho = sch.z.transpose() * &sch.z - Mat::<f64>::identity(n, n);
        assert!(ortho.norm_l2() <= SCHUR_TOL, "Z orthogonal");
        // Quasi-triangular: zero below the block diagonal, 2 x 2 blocks only for complex pairs.
        let mut k = 0;
        for (b, &start) in sch.blocks.iter().enumerate() {
            assert_eq!(start, k);
            let len = sch.block_len(b);
            assert!(len == 1 || len == 2);
            k += len;
        }
        assert_eq!(k, n);
        for j in 0..n {
            for i in j + 1..n {
                let in_block = i == j + 1
                    && sch.blocks.contains(&j)
                    && sch.block_len(sch.blocks.iter().position(|&b| b == j).expect("block")) == 2;
                if !in_block {
                    assert_eq!(sch.t[(i, j)], 0.0);
                }
            }
        }
        // Eigenvalues agree with faer's (as sorted multisets).
        let key = |z: &c64| (z.re, z.im);
        let mut ours: Vec<(f64, f64)> = sch.eigenvalues().iter().map(key).collect();
        let mut theirs: Vec<(f64, f64)> = f.eigenvalues().expect("eig").iter().map(key).collect();
        let cmp = |a: &(f64, f64), b: &(f64, f64)| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1));
        ours.sort_by(cmp);
        theirs.sort_by(cmp);
        for (u, v) in ours.iter().zip(&theirs) {
            let d = ((u.0 - v.0).powi(2) + (u.1 - v.1).powi(2)).sqrt();
            assert!(d <= eig_tol * scale, "eigenvalues {u:?} vs {v:?}");
        }
        sch
    }

    #[test]
    fn real_schur_is_a_backward_stable_quasi_triangular_form() {
        let mut pairs = 0;
        for n in [1, 2, 3, 4, 5, 8, 13, 16, 25, 40] {
            for seed in 1..4_u64 {
                let mut next = uniform(seed * 977 + n as u64);
                let f = Mat::from_fn(n, n, |_, _| next());
                let sch = check_schur(f.as_ref(), EIG_SIMPLE_TOL);
                pairs += n - sch.blocks.len();
            }
        }
        // Random real matrices have about sqrt(n) complex pairs each.
        assert!(pairs > 20, "the random set must exercise 2 x 2 blocks ({pairs})");
        // Special structure: zero, diagonal, a rotation (pure imaginary pair), a Jordan block,
        // a companion matrix with a repeated root, and badly scaled entries.
        check_schur(Mat::<f64>::zeros(3, 3).as_ref(), EIG_SIMPLE_TOL);
        check_schur(
            mat![[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 3.0]].as_ref(),
            EIG_SIMPLE_TOL,
        );
        let rot = check_schur(mat![[0.0, 1.0], [-1.0, 0.0]].as_ref(), EIG_SIMPLE_TOL);
        assert_eq!(rot.blocks, vec![0]);
        check_schur(
            mat![[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]].as_ref(),
            EIG_TRIPLE_TOL,
        );
        check_schur(
            mat![[0.0, 0.0, -1.0], [1.0, 0.0, -3.0], [0.0, 1.0, -3.0]].as_ref(),
            EIG_TRIPLE_TOL,
        );
        check_schur(
            mat![[1e6, 1e-3, 2.0], [1e3, -1e-2, 5e4], [0.0, 1e-6, 7.0]].as_ref(),
            EIG_SIMPLE_TOL,
        );
    }

    #[test]
    fn real_schur_refuses_non_finite() {
        assert!(real_schur(mat![[1.0, f64::NAN], [0.0, 1.0]].as_ref()).is_none());
        assert!(real_schur(mat![[f64::INFINITY]].as_ref()).is_none());
    }
}
