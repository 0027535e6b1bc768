//! The `N x N` eigenvalue routines used on the closed loop `A - S X` and by `symeig`: the
//! same Householder Hessenberg reduction and Francis double-shift QR as [`super::schur`]
//! (EISPACK `orthes`/`hqr2`), in the form with a runtime active size `n <= K`, which compiles
//! to less code on the small `N x N` problems (the exactly-sized variant of `schur` pays off on
//! the `2N x 2N` Hamiltonian). Backward stable, as there.

use super::schur::{Eigs, NoConvergence, Sq};
use crate::scalar::{Real, c};

#[inline(always)]
fn sign<T: Real>(a: T, b: T) -> T {
    if b >= T::zero() { a.abs() } else { -a.abs() }
}

/// Reduces `h[..n][..n]` to upper Hessenberg form by Householder reflections, accumulating
/// them into `z` (which must hold the identity on entry) when `want_z`.
///
/// `z` is stored transposed (`z[j][r] = Z[r][j]`, in [`hqr`] too), so that the accumulation
/// updates contiguous rows and vectorises.
pub(crate) fn hessenberg<T: Real, const K: usize>(
    h: &mut Sq<T, K>,
    z: &mut Sq<T, K>,
    n: usize,
    want_z: bool,
) {
    if n < 3 {
        return;
    }
    let mut v = [T::zero(); K];
    for k in 0..n - 2 {
        let mut scale = T::zero();
        for row in h.iter().take(n).skip(k + 1) {
            scale += row[k].abs();
        }
        if scale == T::zero() {
            continue;
        }
        let mut ss = T::zero();
        for i in k + 1..n {
            v[i] = h[i][k] / scale;
            ss += v[i] * v[i];
        }
        let g = -sign(ss.sqrt(), v[k + 1]);
        let hh = ss - v[k + 1] * g;
        v[k + 1] -= g;
        // From the left: rows k+1..n, columns k+1..n; column k becomes (scale*g, 0, ...).
        for j in k + 1..n {
            let mut f = T::zero();
            for i in k + 1..n {
                f += v[i] * h[i][j];
            }
            f /= hh;
            for i in k + 1..n {
                h[i][j] -= f * v[i];
            }
        }
        h[k + 1][k] = scale * g;
        for row in h.iter_mut().take(n).skip(k + 2) {
            row[k] = T::zero();
        }
        // From the right: all rows, columns k+1..n.
        for row in h.iter_mut().take(n) {
            let mut f = T::zero();
            for j in k + 1..n {
                f += row[j] * v[j];
            }
            f /= hh;
            for j in k + 1..n {
                row[j] -= f * v[j];
            }
        }
        if want_z {
            // `z` holds `Z^T`: `Z^T <- (I - v v^T / hh) Z^T`, contiguous rows (vectorised).
            let mut f = [T::zero(); K];
            for (zr, &vj) in z.iter().take(n).skip(k + 1).zip(v.iter().skip(k + 1)) {
                for (fr, &zv) in f.iter_mut().zip(zr.iter()) {
                    *fr += vj * zv;
                }
            }
            for fr in f.iter_mut() {
                *fr /= hh;
            }
            for (zr, &vj) in z.iter_mut().take(n).skip(k + 1).zip(v.iter().skip(k + 1)) {
                for (zv, &fr) in zr.iter_mut().zip(f.iter()) {
                    *zv -= fr * vj;
                }
            }
        }
    }
}

/// Francis double-shift QR on the upper Hessenberg `h[..n][..n]`.
///
/// With `full`, the complete quasi-triangular Schur form is built in `h` and the
/// transformations are accumulated into `z` (stored transposed, `z[j][r] = Z[r][j]`);
/// otherwise only the eigenvalues are computed
/// (transformations restricted to the active window, `z` untouched).
pub(crate) fn hqr<T: Real, const K: usize>(
    h: &mut Sq<T, K>,
    z: &mut Sq<T, K>,
    n: usize,
    full: bool,
    max_iter: u16,
) -> Result<Eigs<T, K>, NoConvergence> {
    let mut eig = Eigs { re: [T::zero(); K], im: [T::zero(); K] };
    let zero = T::zero();
    let eps = T::EPSILON;
    let mut norm = zero;
    for i in 0..n {
        for j in i.saturating_sub(1)..n {
            norm += h[i][j].abs();
        }
    }
    if !norm.finite() {
        return Err(NoConvergence);
    }
    let mut itn = max_iter;
    let mut t = zero;
    let mut en = n as isize - 1;
    while en >= 0 {
        let e = en as usize;
        let mut its = 0u16;
        loop {
            // Look for a single small sub-diagonal element.
            let mut l = e;
            while l > 0 {
                let mut s = h[l - 1][l - 1].abs() + h[l][l].abs();
                if s == zero {
                    s = norm;
                }
                if h[l][l - 1].abs() <= eps * s {
                    h[l][l - 1] = zero;
                    break;
                }
                l -= 1;
            }
            let mut x = h[e][e];
            if l == e {
                h[e][e] = x + t;
                eig.re[e] = h[e][e];
                eig.im[e] = zero;
                en -= 1;
                break;
            }
            let na = e - 1;
            let mut y = h[na][na];
            let mut w = h[e][na] * h[na][e];
            if l == na {
                let half: T = c(0.5);
                let mut p = (y - x) * half;
                let mut q = p * p + w;
                let mut zz = q.abs().sqrt();
                h[e][e] = x + t;
                x = h[e][e];
                h[na][na] = y + t;
                if q >= zero {
                    zz = p + sign(zz, p);
                    eig.re[na] = x + zz;
                    eig.re[e] = if zz != zero { x - w / zz } else { x + zz };
                    eig.im[na] = zero;
                    eig.im[e] = zero;
                    x = h[e][na];
                    let s = x.abs() + zz.abs();
                    if s != zero {
                        p = x / s;
                        q = zz / s;
                        let r = (p * p + q * q).sqrt();
                        p /= r;
                        q /= r;
                        let (j0, i1) = if full { (na, n) } else { (na, e + 1) };
                        for j in j0..i1 {
                            let a = h[na][j];
                            h[na][j] = q * a + p * h[e][j];
                            h[e][j] = q * h[e][j] - p * a;
                        }
                        let i0 = if full { 0 } else { l };
                        for row in h.iter_mut().take(e + 1).skip(i0) {
                            let a = row[na];
                            row[na] = q * a + p * row[e];
                            row[e] = q * row[e] - p * a;
                        }
                        if full {
                            let (lo, hi) = z.split_at_mut(e);
                            let (zna, ze) = (&mut lo[na], &mut hi[0]);
                            for (a, b) in zna.iter_mut().zip(ze.iter_mut()).take(n) {
                                let v = *a;
                                *a = q * v + p * *b;
                                *b = q * *b - p * v;
                            }
                        }
                        h[e][na] = zero;
                    }
                } else {
                    eig.re[na] = x + p;
                    eig.re[e] = x + p;
                    eig.im[na] = zz;
                    eig.im[e] = -zz;
                }
                en -= 2;
                break;
            }
            if itn == 0 {
                return Err(NoConvergence);
            }
            if its == 10 || its == 20 {
                // Exceptional shift.
                t += x;
                for i in 0..=e {
                    h[i][i] -= x;
                }
                let s = h[e][na].abs() + h[na][e - 2].abs();
                x = c::<T>(0.75) * s;
                y = x;
                w = c::<T>(-0.4375) * s * s;
            }
            its += 1;
            itn -= 1;
            // Look for two consecutive small sub-diagonal elements.
            let mut m = e - 2;
            let (mut p, mut q, mut r);
            loop {
                let zz = h[m][m];
                let rr = x - zz;
                let ss = y - zz;
                p = (rr * ss - w) / h[m + 1][m] + h[m][m + 1];
                q = h[m + 1][m + 1] - zz - rr - ss;
                r = h[m + 2][m + 1];
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let tst1 = p.abs() * (h[m - 1][m - 1].abs() + zz.abs() + h[m + 1][m + 1].abs());
                if h[m][m - 1].abs() * (q.abs() + r.abs()) <= eps * tst1 {
                    break;
                }
                m -= 1;
            }
            for i in m + 2..=e {
                h[i][i - 2] = zero;
                if i != m + 2 {
                    h[i][i - 3] = zero;
                }
            }
            // Double QR step on rows l..=e, columns m..=e.
            for k in m..e {
                let notlas = k != na;
                if k != m {
                    p = h[k][k - 1];
                    q = h[k + 1][k - 1];
                    r = if notlas { h[k + 2][k - 1] } else { zero };
                    x = p.abs() + q.abs() + r.abs();
                    if x == zero {
                        continue;
                    }
                    p /= x;
                    q /= x;
                    r /= x;
                }
                let s = sign((p * p + q * q + r * r).sqrt(), p);
                if k != m {
                    h[k][k - 1] = -s * x;
                } else if l != m {
                    h[k][k - 1] = -h[k][k - 1];
                }
                p += s;
                x = p / s;
                y = q / s;
                let zz = r / s;
                q /= p;
                r /= p;
                let jend = if full { n } else { e + 1 };
                let i0 = if full { 0 } else { l };
                let iend = if e < k + 3 { e } else { k + 3 };
                if notlas {
                    for j in k..jend {
                        let pp = h[k][j] + q * h[k + 1][j] + r * h[k + 2][j];
                        h[k][j] -= pp * x;
                        h[k + 1][j] -= pp * y;
                        h[k + 2][j] -= pp * zz;
                    }
                    for row in h.iter_mut().take(iend + 1).skip(i0) {
                        let pp = x * row[k] + y * row[k + 1] + zz * row[k + 2];
                        row[k] -= pp;
                        row[k + 1] -= pp * q;
                        row[k + 2] -= pp * r;
                    }
                    if full {
                        if let [z0, z1, z2, ..] = &mut z[k..] {
                            let it = z0.iter_mut().zip(z1.iter_mut()).zip(z2.iter_mut());
                            for ((a, b), cc) in it.take(n) {
                                let pp = x * *a + y * *b + zz * *cc;
                                *a -= pp;
                                *b -= pp * q;
                                *cc -= pp * r;
                            }
                        }
                    }
                } else {
                    for j in k..jend {
                        let pp = h[k][j] + q * h[k + 1][j];
                        h[k][j] -= pp * x;
                        h[k + 1][j] -= pp * y;
                    }
                    for row in h.iter_mut().take(iend + 1).skip(i0) {
                        let pp = x * row[k] + y * row[k + 1];
                        row[k] -= pp;
                        row[k + 1] -= pp * q;
                    }
                    if full {
                        if let [z0, z1, ..] = &mut z[k..] {
                            for (a, b) in z0.iter_mut().zip(z1.iter_mut()).take(n) {
                                let pp = x * *a + y * *b;
                                *a -= pp;
                                *b -= pp * q;
                            }
                        }
                    }
                }
            }
            if !h[e][e].finite() {
                return Err(NoConvergence);
            }
        }
    }
    Ok(eig)
}

/// Eigenvalues of a small N x N matrix (Hessenberg + Francis QR, eigenvalues only).
pub(crate) fn eigenvalues<T: Real, const N: usize>(
    a: &nalgebra::SMatrix<T, N, N>,
    max_iter: u16,
) -> Result<Eigs<T, N>, NoConvergence> {
    let mut h: Sq<T, N> = [[T::zero(); N]; N];
    for (i, row) in h.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[(i, j)];
        }
    }
    let mut z: Sq<T, N> = [[T::zero(); N]; N];
    hessenberg(&mut h, &mut z, N, false);
    hqr(&mut h, &mut z, N, false, max_iter)
}
