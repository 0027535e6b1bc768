//! Fixed-size real Schur form of an upper Hessenberg matrix by the implicit Francis
//! double-shift QR iteration with deflation (EISPACK `hqr`/`hqr2`, each double-shift step
//! started at the top of its window), and the eigenvalues of a small square matrix
//! ([`eigenvalues`]: [`super::hessenberg`] reduction, then QR), on exactly-sized
//! `[[T; K]; K]` arrays (compile-time loop bounds).
//!
//! Accuracy: backward stable, the computed quasi-triangular `T` and orthogonal `Z` satisfy
//! `Z T Z^T = H + E` with `||E|| ~ eps ||H||`; an eigenvalue's error is that times its
//! condition number. Complex pairs are left as (unstandardised) `2 x 2` blocks; real pairs
//! found together are split by a plane rotation. Cost: about two sweeps per eigenvalue without
//! hints (fewer with [`Hints`]), `~25 K^3` flops for `T` and `Z`, `~10 K^3` for the
//! eigenvalues alone (Golub and Van Loan, sec. 7.5).

use super::hessenberg::{Sq, hessenberg, sign};
use crate::scalar::{Real, c};

/// The eigenvalues of a Schur form: real and imaginary parts. A complex pair occupies two
/// consecutive slots, positive imaginary part first.
pub(crate) struct Eigs<T, const K: usize> {
    pub re: [T; K],
    pub im: [T; K],
    /// QR sweeps taken.
    pub sweeps: u16,
}

/// Approximate eigenvalues used as shifts by [`hqr`], pushed as Hamiltonian pairs `l, -l`
/// (complex pairs stored once, by the member with `im >= 0`): up to `K / 2` pairs.
pub(crate) struct Hints<T, const K: usize> {
    /// Slot `2j` holds the pair's `l`, slot `2j + 1` its partner `-l`.
    re: [T; K],
    im: [T; K],
    /// Slots filled.
    len: usize,
    /// Bit `k`: slot `k` is still unused.
    unused: u32,
}

impl<T: Real, const K: usize> Hints<T, K> {
    /// No hints: the standard shifts.
    pub(crate) fn none() -> Self {
        Self { re: [T::zero(); K], im: [T::zero(); K], len: 0, unused: 0 }
    }

    /// Adds the hint pair `+-re + i im` (`im >= 0`; each member's conjugate is implied) into
    /// the next two slots. Ignored if full or not finite.
    pub(crate) fn push_pair(&mut self, re: T, im: T) {
        let k = self.len;
        if k + 1 < K && re.finite() && im.finite() {
            (self.re[k], self.re[k + 1]) = (re, -re);
            (self.im[k], self.im[k + 1]) = (im.abs(), im.abs());
            self.unused |= 3 << k;
            self.len += 2;
        }
    }

    /// Removes and returns the unused hint nearest to the real value `x` (distance in the
    /// complex plane), with the second shift of its double step: the conjugate if complex;
    /// if real, its partner `-l` if unused (a real pair `+-l` deflates in one sweep; the
    /// partner is then used up too), else itself again.
    fn take_nearest(&mut self, x: T) -> Option<(T, T, T)> {
        if self.unused == 0 {
            return None;
        }
        let mut best = None;
        let mut dmin = T::MAX;
        for k in 0..K {
            let dr = self.re[k] - x;
            let d = dr * dr + self.im[k] * self.im[k];
            if self.unused & (1 << k) != 0 && d < dmin {
                dmin = d;
                best = Some(k);
            }
        }
        let k = best?;
        self.unused &= !(1 << k);
        let (re, im) = (self.re[k], self.im[k]);
        if im == T::zero() && self.unused & (1 << (k ^ 1)) != 0 {
            self.unused &= !(1 << (k ^ 1));
            return Some((re, -re, im));
        }
        Some((re, re, im))
    }

    /// Removes the hint matching the deflated eigenvalue `re + i |im|`, if one lies within
    /// `1e-3 (|l| + norm eps)` of it (a later shift at it would be wasted).
    fn consume(&mut self, re: T, im: T, norm: T) {
        if self.unused == 0 {
            return;
        }
        let im = im.abs();
        let tol = c::<T>(1e-3) * ((re * re + im * im).sqrt() + norm * T::EPSILON);
        for k in 0..K {
            if self.unused & (1 << k) != 0
                && (self.re[k] - re).abs() <= tol
                && (self.im[k] - im).abs() <= tol
            {
                self.unused &= !(1 << k);
                return;
            }
        }
    }
}

/// The QR iteration did not converge within its budget.
pub(crate) struct NoConvergence;

/// Francis double-shift QR on the upper Hessenberg `h` (active size `K`, the array size).
///
/// With `full`, the quasi-triangular Schur form is built in `h` and the transformations are
/// accumulated into `z` (stored transposed, `z[j][r] = Z[r][j]`), but only as far as the
/// stable eigenvectors need it: once the trailing deflated eigenvalues all have `Re >= 0`
/// (or are NaN), the row updates stop short of their columns, so those columns of `h` (and
/// nothing else) are left incomplete. Columns up to the last eigenvalue with `Re < 0` are the
/// exact Schur form. Otherwise only the eigenvalues are computed (transformations restricted to
/// the active window, `z` untouched).
///
/// With `paired` (a Hamiltonian: real eigenvalues in pairs `+-l`), a trailing `2 x 2` with real
/// eigenvalues gives the double shift at the one closer to its last diagonal entry, twice (as
/// LAPACK `xLAHQR` does), instead of at both: the shifts `(l, -l)` make
/// `(H - l)(H + l) = H^2 - l^2`, which cannot tell `l` from `-l`. Measured on the IMM
/// Hamiltonian: 16 -> 14 sweeps. Without it (the closed-loop matrices), both eigenvalues
/// of the `2 x 2` are used, which there deflates real pairs together and is cheaper.
///
/// `hints` (approximate eigenvalues, e.g. of the previous control tick's Hamiltonian, see
/// [`Hints`]) replace the first shift of each deflation window: the double shift is at the
/// unused hint nearest to the window's last diagonal entry and at its conjugate (complex) or
/// its Hamiltonian partner `-l` (real: a real pair `+-l` then deflates in one sweep, and the
/// window's later sweeps take both eigenvalues of the trailing `2 x 2` as shifts, not the
/// `paired` rule, which would split the pair just found). A deflated eigenvalue uses up the
/// hint it matches. Shifts change only the speed of the iteration, not its backward stability.
///
/// With hints, a subdiagonal entry is also negligible below `K eps ||H||` (`||H||` the sum of
/// the Hessenberg entries' magnitudes), a normwise test beside EISPACK's local
/// `eps (|h[l-1][l-1]| + |h[l][l]|)`. Why: a sweep at exact shifts leaves the deflating entry
/// at the rounding level of the whole matrix, a few `eps ||H||`, which the local test rejects
/// when the window's diagonal entries are much smaller than `||H||` (as on the IMM
/// Hamiltonian, whose `||H||` sums all its entries), costing one more sweep per window that
/// changes nothing but that entry. Zeroing it is a backward error of `K eps ||H||`, within the iteration's own
/// `O(K^2 eps ||H||)`; eigenvalues small against `||H||` lose the relative accuracy that the
/// local test protects, which hinted solves do not need: their `X` is refined and accepted by
/// the same residual checks. The `f64` cold solve is hinted too, by the characteristic
/// polynomial's eigenvalues (module `charpoly`); without hints (`f32` cold solves, or shifts
/// that could not be formed) the local test alone applies. Both changes together,
/// on the IMM Hamiltonian: with its own eigenvalues as hints, 3 Francis sweeps, the least for
/// its spectrum (two real pairs, two complex pairs, the last found with the one before it;
/// test `exact_hints_deflate_a_pair_per_sweep`); with the previous tick's, 9 -> 7
/// (`hints_save_sweeps_on_the_imm_design`).
pub(crate) fn hqr<T: Real, const K: usize>(
    h: &mut Sq<T, K>,
    z: &mut Sq<T, K>,
    full: bool,
    paired: bool,
    max_iter: u16,
    hints: &mut Hints<T, K>,
) -> Result<Eigs<T, K>, NoConvergence> {
    let n = K;
    let mut eig = Eigs { re: [T::zero(); K], im: [T::zero(); K], sweeps: 0 };
    let zero = T::zero();
    let eps = T::EPSILON;
    let mut norm = zero;
    for (i, row) in h.iter().enumerate() {
        for v in row[i.saturating_sub(1)..].iter() {
            norm += v.abs();
        }
    }
    if !norm.finite() {
        return Err(NoConvergence);
    }
    // Deflation: `h[l][l-1]` is negligible below `eps s`, with `s` the two diagonal entries'
    // magnitudes (EISPACK's local test), raised to `K ||H||` in hinted solves (see above);
    // `s = 0` falls back to `||H||`.
    let (floor, floor_s) = if hints.unused != 0 {
        let f = norm * T::of_f64(K as f64);
        (f, f)
    } else {
        (zero, norm)
    };
    let mut itn = max_iter;
    let mut t = zero;
    // Range of `|p| + |q| + |r|` in which `p^2 + q^2 + r^2` neither overflows nor loses
    // accuracy to underflow.
    let safe_lo = (T::MIN_POSITIVE / eps).sqrt();
    let safe_hi = T::MAX.sqrt() * c::<T>(0.5);
    // `full`: columns `cols..` belong to trailing eigenvalues with `Re >= 0` only; they are
    // never read by the stable eigenvector back-substitution, so row updates skip them.
    let mut cols = n;
    let mut en = n as isize - 1;
    while en >= 0 {
        let e = en as usize;
        let mut its = 0u16;
        let mut pair_shifted = false;
        loop {
            // Look for a single small sub-diagonal element.
            let mut l = e;
            while l > 0 {
                let mut s = h[l - 1][l - 1].abs() + h[l][l].abs();
                if s <= floor {
                    s = floor_s;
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
                hints.consume(eig.re[e], zero, norm);
                if cols == e + 1 && !(eig.re[e] < zero) {
                    cols = e;
                }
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
                        let jend = if full { cols } else { e + 1 };
                        if let [rna, re_, ..] = &mut h[na..] {
                            for (a, b) in rna[na..jend].iter_mut().zip(re_[na..jend].iter_mut()) {
                                let v = *a;
                                *a = q * v + p * *b;
                                *b = q * *b - p * v;
                            }
                        }
                        let i0 = if full { 0 } else { l };
                        for row in h[i0..=e].iter_mut() {
                            let a = row[na];
                            row[na] = q * a + p * row[e];
                            row[e] = q * row[e] - p * a;
                        }
                        if full && let [zna, ze, ..] = &mut z[na..] {
                            for (a, b) in zna.iter_mut().zip(ze.iter_mut()) {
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
                hints.consume(eig.re[na], eig.im[na], norm);
                if eig.im[na] == zero {
                    hints.consume(eig.re[e], zero, norm);
                }
                if cols == e + 1 && !(eig.re[na] < zero) && !(eig.re[e] < zero) {
                    cols = na;
                }
                en -= 2;
                break;
            }
            if itn == 0 {
                return Err(NoConvergence);
            }
            let hinted = if its == 0 { hints.take_nearest(x + t) } else { None };
            if let Some((re, re2, im)) = hinted {
                // A double shift at the hint and its second shift (`take_nearest`): the
                // shifts are the eigenvalues of `[[x, .], [., y]]` with off-diagonal product `w`.
                x = re - t;
                y = re2 - t;
                w = -(im * im);
                pair_shifted = re2 != re;
            } else if paired && !pair_shifted && its != 10 && its != 20 {
                // Real eigenvalues of the trailing 2 x 2: both shifts at the one closer to
                // `h[e][e]` (see `paired` above).
                let p = (y - x) * c::<T>(0.5);
                let disc = p * p + w;
                if disc >= zero {
                    let den = p + sign(disc.sqrt(), p);
                    let rt = if den != zero { x - w / den } else { x };
                    x = rt;
                    y = rt;
                    w = zero;
                }
            }
            if its == 10 || its == 20 {
                // Exceptional shift.
                t += x;
                for (i, row) in h[..=e].iter_mut().enumerate() {
                    row[i] -= x;
                }
                let s = h[e][na].abs() + h[na][e - 2].abs();
                x = c::<T>(0.75) * s;
                y = x;
                w = c::<T>(-0.4375) * s * s;
            }
            its += 1;
            itn -= 1;
            // The first column of the double-shift polynomial, at the top of the window.
            // EISPACK first searches down from `e - 2` for two consecutive small subdiagonal
            // entries to start the bulge lower; at these sizes that search (a division per
            // row, every sweep) costs more than the rows it saves: starting at `l` took the
            // IMM cold solve from 53.0k to 50.6k instructions and the vd1 every-tick run from
            // 120.1 M to 114.7 M (`scripts/profile_riccati.sh`), with the same sweep counts.
            // Starting at `l` is the plain implicit double-shift step, backward stable as
            // before.
            let m = l;
            let (mut p, mut q, mut r);
            {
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
            }
            for i in m + 2..=e {
                h[i][i - 2] = zero;
                if i != m + 2 {
                    h[i][i - 3] = zero;
                }
            }
            let jend = if full { cols } else { e + 1 };
            let i0 = if full { 0 } else { l };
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
                    // The reflector is invariant under scaling `(p, q, r)`; scaling only
                    // guards `p^2 + q^2 + r^2` against overflow and underflow, and costs a
                    // division on the sweep's critical path, so it is skipped in the safe range.
                    if x > safe_lo && x < safe_hi {
                        x = T::one();
                    } else {
                        p /= x;
                        q /= x;
                        r /= x;
                    }
                }
                let s = sign((p * p + q * q + r * r).sqrt(), p);
                if k != m {
                    h[k][k - 1] = -s * x;
                }
                p += s;
                x = p / s;
                y = q / s;
                let zz = r / s;
                q /= p;
                r /= p;
                let iend = if e < k + 3 { e } else { k + 3 };
                if notlas {
                    if let [r0, r1, r2, ..] = &mut h[k..] {
                        let it = r0[k..jend].iter_mut().zip(r1[k..jend].iter_mut());
                        for ((a, b), cc) in it.zip(r2[k..jend].iter_mut()) {
                            let pp = *a + q * *b + r * *cc;
                            *a -= pp * x;
                            *b -= pp * y;
                            *cc -= pp * zz;
                        }
                    }
                    for row in h[i0..=iend].iter_mut() {
                        if let [a, b, cc, ..] = &mut row[k..] {
                            let pp = x * *a + y * *b + zz * *cc;
                            *a -= pp;
                            *b -= pp * q;
                            *cc -= pp * r;
                        }
                    }
                    if full && let [z0, z1, z2, ..] = &mut z[k..] {
                        let it = z0.iter_mut().zip(z1.iter_mut()).zip(z2.iter_mut());
                        for ((a, b), cc) in it {
                            let pp = x * *a + y * *b + zz * *cc;
                            *a -= pp;
                            *b -= pp * q;
                            *cc -= pp * r;
                        }
                    }
                } else {
                    if let [r0, r1, ..] = &mut h[k..] {
                        for (a, b) in r0[k..jend].iter_mut().zip(r1[k..jend].iter_mut()) {
                            let pp = *a + q * *b;
                            *a -= pp * x;
                            *b -= pp * y;
                        }
                    }
                    for row in h[i0..=iend].iter_mut() {
                        if let [a, b, ..] = &mut row[k..] {
                            let pp = x * *a + y * *b;
                            *a -= pp;
                            *b -= pp * q;
                        }
                    }
                    if full && let [z0, z1, ..] = &mut z[k..] {
                        for (a, b) in z0.iter_mut().zip(z1.iter_mut()) {
                            let pp = x * *a + y * *b;
                            *a -= pp;
                            *b -= pp * q;
                        }
                    }
                }
            }
            if !h[e][e].finite() {
                return Err(NoConvergence);
            }
        }
    }
    eig.sweeps = max_iter - itn;
    Ok(eig)
}

/// Eigenvalues of a small `N x N` matrix: Hessenberg reduction and Francis QR on exactly-sized
/// arrays, eigenvalues only (no transformations accumulated). Backward stable, as above.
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
    hessenberg(&mut h, &mut z, false);
    hqr(&mut h, &mut z, false, false, max_iter, &mut Hints::none())
}
