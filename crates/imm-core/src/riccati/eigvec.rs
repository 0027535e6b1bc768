//! Basis of the stable invariant subspace of the Hamiltonian from its real Schur form.
//!
//! For each stable eigenvalue `l` of the quasi-triangular `T = Z^T H Z`, an eigenvector `y` of
//! `T` is found by back-substitution on `(T - l I) y = 0` (complex arithmetic across 2 x 2
//! blocks, tiny pivots replaced by `eps ||H||` as in LAPACK `xTREVC`), and `v = Z y`. A real
//! eigenvalue gives the column `v`; a complex pair gives the two real columns `Re v`, `Im v`,
//! which span the same 2-dimensional invariant subspace. Columns are normalised to unit length.

use super::error::RiccatiError;
use crate::linalg::hessenberg::Sq;
use crate::linalg::schur::Eigs;
use crate::scalar::Real;
use nalgebra::{Complex, SMatrix};

/// The two `N x N` halves of the stable basis `[X1; X2]` and the stable eigenvalues.
pub(crate) struct StableBasis<T, const N: usize> {
    pub x1: SMatrix<T, N, N>,
    pub x2: SMatrix<T, N, N>,
    /// A complex pair `a +- i b` occupies two consecutive entries, `b > 0` first.
    pub eig: [Complex<T>; N],
    /// The block-diagonal `L` with `H [X1; X2] = [X1; X2] L` (in exact arithmetic): `l` for
    /// a real eigenvalue, and for a pair `a +- i b` with columns `Re v / |Re v|`,
    /// `Im v / |Im v|` the block `[[a, b r], [-b / r, a]]`, `r = |Re v| / |Im v|`.
    pub lam: SMatrix<T, N, N>,
}

/// Classifies the eigenvalues (`n2 = 2N` of them) and computes the stable basis.
pub(crate) fn stable_basis<T: Real, const N: usize, const K: usize>(
    t: &Sq<T, K>,
    z: &Sq<T, K>,
    e: &Eigs<T, K>,
    hnorm: T,
    imag_tol: T,
) -> Result<StableBasis<T, N>, RiccatiError> {
    let n2 = 2 * N;
    let zero = T::zero();
    let axis = imag_tol * hnorm;
    let mut stable = 0usize;
    for k in 0..n2 {
        if !(e.re[k].finite() && e.im[k].finite()) {
            return Err(RiccatiError::NonFinite);
        }
        if e.re[k].abs() <= axis {
            return Err(RiccatiError::ImaginaryAxisEigenvalues);
        }
        if e.re[k] < zero {
            stable += 1;
        }
    }
    if stable != N {
        return Err(RiccatiError::StableCount { stable: stable as u8, expected: N as u8 });
    }
    let mut out = StableBasis::zeros();
    let smin = {
        let v = T::EPSILON * hnorm;
        if v > T::MIN_POSITIVE { v } else { T::MIN_POSITIVE }
    };
    let big = T::one() / (T::EPSILON * T::EPSILON);
    let mut col = 0usize;
    let mut k = 0usize;
    let mut y = [Complex::new(zero, zero); K];
    while k < n2 {
        let pair = e.im[k] > zero && k + 1 < n2;
        let width = if pair { 2 } else { 1 };
        if e.re[k] >= zero {
            k += width;
            continue;
        }
        let lam = Complex::new(e.re[k], e.im[k]);
        for v in y.iter_mut() {
            *v = Complex::new(zero, zero);
        }
        let kend;
        if pair {
            let (a, b) = (t[k][k], t[k][k + 1]);
            let (cc, d) = (t[k + 1][k], t[k + 1][k + 1]);
            if b.abs() >= cc.abs() {
                y[k] = Complex::new(b, zero);
                y[k + 1] = lam - Complex::new(a, zero);
            } else {
                y[k] = lam - Complex::new(d, zero);
                y[k + 1] = Complex::new(cc, zero);
            }
            kend = k + 1;
        } else {
            y[k] = Complex::new(T::one(), zero);
            kend = k;
        }
        // Back-substitution over the blocks above k.
        let mut i = k;
        while i > 0 {
            let top_pair = i >= 2 && e.im[i - 1] < zero;
            if top_pair {
                let (i0, i1) = (i - 2, i - 1);
                let mut r0 = Complex::new(zero, zero);
                let mut r1 = Complex::new(zero, zero);
                for j in i..=kend {
                    r0 += y[j] * t[i0][j];
                    r1 += y[j] * t[i1][j];
                }
                let a = Complex::new(t[i0][i0], zero) - lam;
                let b = Complex::new(t[i0][i1], zero);
                let cc = Complex::new(t[i1][i0], zero);
                let d = Complex::new(t[i1][i1], zero) - lam;
                let mut det = a * d - b * cc;
                if cabs1(det) < smin * smin {
                    det = Complex::new(smin * smin, zero);
                }
                y[i0] = (-(d * r0) + b * r1) / det;
                y[i1] = (cc * r0 - a * r1) / det;
                i -= 2;
            } else {
                let i0 = i - 1;
                let mut r0 = Complex::new(zero, zero);
                for j in i..=kend {
                    r0 += y[j] * t[i0][j];
                }
                let mut den = Complex::new(t[i0][i0], zero) - lam;
                if cabs1(den) < smin {
                    den = Complex::new(smin, zero);
                }
                y[i0] = -r0 / den;
                i -= 1;
            }
            let mut m = zero;
            for v in y.iter().take(kend + 1) {
                let a = cabs1(*v);
                if a > m {
                    m = a;
                }
            }
            if !m.finite() {
                return Err(RiccatiError::NonFinite);
            }
            if m > big {
                let inv = T::one() / m;
                for v in y.iter_mut().take(kend + 1) {
                    *v = v.scale(inv);
                }
            }
        }
        if col + width > N {
            return Err(RiccatiError::StableCount { stable: stable as u8, expected: N as u8 });
        }
        let yre = y.map(|v| v.re);
        let yim = y.map(|v| v.im);
        let (vre, vim) = back_transform(z, &yre, &yim, kend + 1);
        out.put(col, &vre, &vim, lam, pair)?;
        col += width;
        k += width;
    }
    if col != N {
        return Err(RiccatiError::StableCount { stable: col as u8, expected: N as u8 });
    }
    Ok(out)
}

/// `v = Z y` for `y = yre + i yim` with nonzero entries `y[..len]`, as its real and imaginary
/// parts; `z`
/// holds `Z^T` (see `schur::hessenberg`): accumulated row by row (contiguous), each entry
/// summed over `j` in the same order as a dot product would.
pub(crate) fn back_transform<T: Real, const K: usize>(
    z: &Sq<T, K>,
    yre: &[T; K],
    yim: &[T; K],
    len: usize,
) -> ([T; K], [T; K]) {
    let mut vre = [T::zero(); K];
    let mut vim = [T::zero(); K];
    for ((zj, &yr), &yi) in z.iter().zip(yre.iter()).zip(yim.iter()).take(len) {
        for ((vr, vi), &zv) in vre.iter_mut().zip(vim.iter_mut()).zip(zj.iter()) {
            *vr += zv * yr;
            *vi += zv * yi;
        }
    }
    (vre, vim)
}

impl<T: Real, const N: usize> StableBasis<T, N> {
    /// All zero, to be filled by [`Self::put`].
    pub(crate) fn zeros() -> Self {
        let zero = T::zero();
        Self {
            x1: SMatrix::zeros(),
            x2: SMatrix::zeros(),
            eig: [Complex::new(zero, zero); N],
            lam: SMatrix::zeros(),
        }
    }

    /// Writes the eigenvector `v = vre + i vim` (length `2N`) of the stable eigenvalue `lam`
    /// at column `col`: its real part, and for a complex pair (`pair`, `Im lam > 0`, two
    /// columns) also its imaginary part, each normalised to unit length, with the eigenvalues
    /// and `L`'s block. `col + 1 + pair <= N` is the caller's.
    pub(crate) fn put<const K: usize>(
        &mut self,
        col: usize,
        vre: &[T; K],
        vim: &[T; K],
        lam: Complex<T>,
        pair: bool,
    ) -> Result<(), RiccatiError> {
        let zero = T::zero();
        let (mut nre, mut nim) = (zero, zero);
        for (&sr, &si) in vre.iter().zip(vim.iter()).take(2 * N) {
            nre += sr * sr;
            nim += si * si;
        }
        let mut column = |col: usize, v: &[T; K], nrm: T| -> Result<(), RiccatiError> {
            let nrm = nrm.sqrt();
            if !(nrm.finite() && nrm > zero) {
                return Err(RiccatiError::SingularX1);
            }
            let inv = T::one() / nrm;
            for r in 0..N {
                self.x1[(r, col)] = v[r] * inv;
                self.x2[(r, col)] = v[r + N] * inv;
            }
            Ok(())
        };
        column(col, vre, nre)?;
        if pair {
            column(col + 1, vim, nim)?;
        }
        self.eig[col] = lam;
        self.lam[(col, col)] = lam.re;
        if pair {
            let c = col + 1;
            self.eig[c] = lam.conj();
            // H Re v = a Re v - b Im v, H Im v = b Re v + a Im v, in the normalised columns.
            let r = (nre / nim).sqrt();
            self.lam[(c, c)] = lam.re;
            self.lam[(col, c)] = lam.im * r;
            self.lam[(c, col)] = -lam.im / r;
        }
        Ok(())
    }
}

#[inline(always)]
fn cabs1<T: Real>(z: Complex<T>) -> T {
    z.re.abs() + z.im.abs()
}
