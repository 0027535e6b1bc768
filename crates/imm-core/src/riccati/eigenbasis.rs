//! The cold solve's Lyapunov equations, solved in the stable eigenvector basis.
//!
//! The cold solve has the closed loop's eigendecomposition at hand. Let `[X1; X2]` be the
//! stable basis with `H [X1; X2] = [X1; X2] L`, where `L` is block diagonal with `1 x 1` and
//! `2 x 2` blocks (see `eigvec::StableBasis::lam`). Its first block row gives
//! `A X1 - S X2 = X1 L`, so with `X = X2 X1^-1`:
//!
//! ```text
//! Ac = A - S X = X1 L X1^-1.
//! ```
//!
//! A Lyapunov equation `Ac^T D + D Ac = G` then becomes `L^T F + F L = X1^T G X1` for
//! `F = X1^T D X1`. That is one small Sylvester equation per pair of diagonal blocks, at most
//! `4 x 4` each, and `D = X1^-T F X1^-1`.
//!
//! Cost: four `N x N` products and at most `N(N+1)/2` tiny block solves, against the `N(N+1)/2`-square LU of
//! the packed Lyapunov operator that `linalg::lyapunov::LyapLu` factorises. At `N = 4` that is about
//! 1.6k instructions per equation instead of 4.7k for the factorisation and two solves
//! (callgrind). Measured agreement with the factorised solve on 200 random cold solves:
//! within `1e3 eps / rcond(X1)^2`, at worst 1.9e-12 (test
//! `lyapunov_agrees_with_the_factorised_operator`).
//!
//! Accuracy: the transformation by `X1` costs a factor of about `cond(X1)` over a backward
//! stable solve. The error in `D` relative to `||D||` is about `cond(X1)^2 eps`. A Newton step
//! with a relative error `d` in its correction still contracts the error of `X` by a factor
//! of about `d`, so the step is used only when the correction is small, `||D|| <= sqrt(eps)
//! ||X||`: the eigenvector `X` was already accurate, and the step removes the rest. Otherwise
//! the caller takes the factorised Newton step.
//!
//! The symmetrised `X` the solve returns differs from `X2 X1^-1` by rounding, so `Ac` above is
//! the closed loop up to that rounding; the guarded step (the residual must fall) and the
//! Lyapunov certificate (computed on the true `Ac`) check the result.

use super::certificate::{Certificate, hurwitz_certificate};
use super::newton::{Residual, guarded_step};
use crate::linalg::block_sylvester;
use crate::scalar::{Real, frobenius};
use nalgebra::{Complex, SMatrix};

/// Whether cold solves refine in the eigenvector basis: in double precision only. Single
/// precision is not measured with it, and the drive (`f32`) keeps its flash budget (1.2 KiB
/// left) for the per-tick code; its every-tick solves refine with the kept operator anyway.
pub(crate) fn applies<T: Real>() -> bool {
    T::EPSILON < crate::scalar::c::<T>(1e-10)
}

/// The closed loop `Ac = X1 L X1^-1` of a cold solve's eigenvector basis.
pub(crate) struct EigenBasis<T, const N: usize> {
    /// `X1`.
    pub v: SMatrix<T, N, N>,
    /// `X1^-1`.
    pub w: SMatrix<T, N, N>,
    /// `L`, block diagonal.
    pub lam: SMatrix<T, N, N>,
    /// `pair[c]`: a `2 x 2` block of `L` starts at column `c`.
    pub pair: [bool; N],
}

impl<T: Real, const N: usize> EigenBasis<T, N> {
    /// The basis of the stable eigenvalues `eig` (a complex pair as two consecutive entries,
    /// `Im > 0` first), its `X1`, `X1^-1` and block-diagonal `L`.
    pub(crate) fn new(
        v: SMatrix<T, N, N>,
        w: SMatrix<T, N, N>,
        lam: SMatrix<T, N, N>,
        eig: &[Complex<T>; N],
    ) -> Self {
        let pair = core::array::from_fn(|c| eig[c].im > T::zero() && c + 1 < N);
        Self { v, w, lam, pair }
    }

    /// `D` with `Ac^T D + D Ac = G` (`G` symmetric), symmetric; `None` if a block equation
    /// is singular or the result is not finite.
    pub(crate) fn lyapunov(&self, g: &SMatrix<T, N, N>) -> Option<SMatrix<T, N, N>> {
        let c = self.v.tr_mul(&(g * self.v));
        let f = block_diagonal_lyapunov(&self.lam, &self.pair, &c)?;
        let d = self.w.tr_mul(&(f * self.w));
        let half = T::one() / (T::one() + T::one());
        let d = (d + d.transpose()) * half;
        if d.iter().all(|v| v.finite()) { Some(d) } else { None }
    }
}

/// Solves `L^T F + F L = C` for block-diagonal `L` (`pair[c]`: a `2 x 2` block starts at
/// `c`, otherwise `1 x 1`) and symmetric `C`, block by block, `F_qp = F_pq^T`:
/// `L_p^T F_pq + F_pq L_q = C_pq` is a division for two `1 x 1` blocks, a `2 x 2` system in
/// closed form for a `2 x 2` and a `1 x 1` block (its determinant is `(a + l)^2 + b^2` for
/// the pair `a +- i b` and the real `l`, never small next to the pivot sizes), the same for a
/// pair's own block (symmetric `F`: three unknowns, determinant `4 |l|^2`), and
/// [`block_sylvester`] for two different `2 x 2` blocks.
fn block_diagonal_lyapunov<T: Real, const N: usize>(
    lam: &SMatrix<T, N, N>,
    pair: &[bool; N],
    c: &SMatrix<T, N, N>,
) -> Option<SMatrix<T, N, N>> {
    let mut f = SMatrix::<T, N, N>::zeros();
    let mut i0 = 0;
    while i0 < N {
        let two_p = pair[i0];
        let mut j0 = i0;
        while j0 < N {
            let two_q = pair[j0];
            match (two_p, two_q) {
                (false, false) => {
                    f[(i0, j0)] = c[(i0, j0)] / (lam[(i0, i0)] + lam[(j0, j0)]);
                }
                (true, false) | (false, true) => {
                    // The pair's block [[a, u], [w, a]] and the real l: (L_p^T + l) F = C
                    // (F a column) or F (l + L_q) = C (F a row); the same 2 x 2 matrix up to
                    // transposition, [[a + l, w], [u, a + l]] for the column case.
                    let (k, r) = if two_p { (i0, j0) } else { (j0, i0) };
                    let (d, u, w) = (lam[(k, k)] + lam[(r, r)], lam[(k, k + 1)], lam[(k + 1, k)]);
                    let det = d * d - u * w;
                    let (c0, c1) = (c[(k, r)], c[(k + 1, r)]);
                    // Column case: [[d, w], [u, d]]^-1 = [[d, -w], [-u, d]] / det. The row
                    // case F [[d, u], [w, d]] = C^T is its transpose: the same solution.
                    let (f0, f1) = ((d * c0 - w * c1) / det, (d * c1 - u * c0) / det);
                    // Both triangles: the copy below reads the upper one.
                    f[(k, r)] = f0;
                    f[(k + 1, r)] = f1;
                    f[(r, k)] = f0;
                    f[(r, k + 1)] = f1;
                }
                (true, true) if i0 == j0 => {
                    // A pair's own block, [[a, u], [w, a]] with u w = -b^2: F symmetric, three
                    // unknowns, in closed form (the determinant 4 (a^2 + b^2) = 4 |l|^2).
                    let (a, u, w) = (lam[(i0, i0)], lam[(i0, i0 + 1)], lam[(i0 + 1, i0)]);
                    let (c0, c1, c2) = (c[(i0, i0)], c[(i0, i0 + 1)], c[(i0 + 1, i0 + 1)]);
                    let two = T::one() + T::one();
                    let f1 = (two * a * c1 - u * c0 - w * c2) / (two * two * (a * a - u * w));
                    let inv_2a = T::one() / (two * a);
                    f[(i0, i0)] = (c0 - two * w * f1) * inv_2a;
                    f[(i0, i0 + 1)] = f1;
                    f[(i0 + 1, i0 + 1)] = (c2 - two * u * f1) * inv_2a;
                }
                (true, true) => {
                    let block = |k0: usize| {
                        [
                            [lam[(k0, k0)], lam[(k0, k0 + 1)]],
                            [lam[(k0 + 1, k0)], lam[(k0 + 1, k0 + 1)]],
                        ]
                    };
                    let cb =
                        [[c[(i0, j0)], c[(i0, j0 + 1)]], [c[(i0 + 1, j0)], c[(i0 + 1, j0 + 1)]]];
                    let fb = block_sylvester(&block(i0), 2, &block(j0), 2, &cb)?;
                    for (i, row) in fb.iter().enumerate() {
                        for (j, v) in row.iter().enumerate() {
                            f[(i0 + i, j0 + j)] = *v;
                        }
                    }
                }
            }
            j0 += if two_q { 2 } else { 1 };
        }
        i0 += if two_p { 2 } else { 1 };
    }
    // The lower blocks from the upper ones (a diagonal 2 x 2 block's own lower entry too).
    for j in 0..N {
        for i in j + 1..N {
            f[(i, j)] = f[(j, i)];
        }
    }
    Some(f)
}

/// Guarded refinement steps with the eigenbasis operator of the initial `x` (its closed
/// loop): the first is Newton's step, later ones chord steps on the same operator. A step is
/// taken only when the eigenbasis solve is accurate enough for it (see the module
/// documentation): the first if its correction is at most `sqrt(eps) ||X||_F`, a later one if
/// the error it leaves, about `||D||^2 / ||D_prev||`, is within `tol ||X||_F` (the rule of
/// `newton::refine`'s chord steps); and, as every step, only if the residual falls. Returns
/// the number of kept steps and whether refinement is done: the last correction was at most
/// `tol ||X||_F`, or an accurate step did not lower the residual (refinement stops at the
/// first rejected step, as in `newton::refine`). Not done means that the eigenbasis solve
/// was not accurate enough for the next step: the factorised Newton step takes over.
///
/// A loop of its own beside `newton::refine` (which names the reason): the same guarded step,
/// another operator and another acceptance rule for the first step.
#[allow(clippy::too_many_arguments)]
pub(crate) fn refine<T: Real, const N: usize>(
    eb: &EigenBasis<T, N>,
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    x: &mut SMatrix<T, N, N>,
    res: &mut Residual<T, N>,
    steps: u8,
    tol: T,
) -> (u8, bool) {
    let mut kept = 0u8;
    let mut dprev = T::zero();
    let small = T::EPSILON.sqrt();
    for _ in 0..steps {
        if res.rel == T::zero() {
            return (kept, true);
        }
        let Some(d) = eb.lyapunov(&-res.r) else {
            break;
        };
        let (dn, xn) = (frobenius(&d), frobenius(x));
        let accurate = if kept == 0 { dn <= small * xn } else { dn * dn <= tol * xn * dprev };
        if !accurate {
            break;
        }
        if !guarded_step(a, s, q, x, &d, res) {
            // An accurate step that does not lower the residual: `X` is at the residual's
            // rounding floor, where a factorised step would not help either.
            return (kept, true);
        }
        kept += 1;
        if dn <= tol * xn {
            return (kept, true);
        }
        dprev = dn;
    }
    (kept, false)
}

/// The Lyapunov certificate of `ac` (the closed loop of the basis's `X`) from the eigenbasis
/// solve of `Ac^T P + P Ac = -I`, if `certificate::hurwitz_certificate` accepts it.
pub(crate) fn certificate<T: Real, const N: usize>(
    eb: &EigenBasis<T, N>,
    ac: &SMatrix<T, N, N>,
) -> Option<Certificate<T, N>> {
    let p = eb.lyapunov(&-SMatrix::<T, N, N>::identity())?;
    hurwitz_certificate(ac, &p).map(|_| Certificate { p })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::frobenius;
    use crate::testing::rnd_matrix;
    extern crate std;

    /// Every block layout: `L^T F + F L = C` holds to rounding, and `F` is symmetric.
    #[test]
    fn block_diagonal_lyapunov_solves_every_layout() {
        let mut seed = 3u64;
        // Blocks of sizes 2-1-2 and 1-2-2-1 (pairs a +- i b with unequal scalings).
        for layout in [&[2usize, 1, 2][..], &[1, 2, 2, 1][..]] {
            let n: usize = layout.iter().sum();
            assert!(n <= 6);
            let mut lam = SMatrix::<f64, 6, 6>::zeros();
            let mut pair = [false; 6];
            let mut c0 = 0;
            for (k, &w) in layout.iter().enumerate() {
                let a = -1.0 - k as f64;
                if w == 1 {
                    lam[(c0, c0)] = a;
                } else {
                    let (b, r) = (2.0 + k as f64, 0.5 + 0.3 * k as f64);
                    lam[(c0, c0)] = a;
                    lam[(c0 + 1, c0 + 1)] = a;
                    lam[(c0, c0 + 1)] = b * r;
                    lam[(c0 + 1, c0)] = -b / r;
                    pair[c0] = true;
                }
                c0 += w;
            }
            // Pad to 6 with real blocks.
            for c in c0..6 {
                lam[(c, c)] = -0.5 - c as f64;
            }
            let m = rnd_matrix::<6, 6>(&mut seed);
            let c = m + m.transpose();
            let f = block_diagonal_lyapunov(&lam, &pair, &c).unwrap();
            let res = lam.transpose() * f + f * lam - c;
            assert!(frobenius(&res) <= 1e-14 * frobenius(&c), "{layout:?}: {}", frobenius(&res));
            assert!(frobenius(&(f - f.transpose())) <= 1e-15 * frobenius(&f));
        }
    }
}
