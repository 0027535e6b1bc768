//! The symmetric Lyapunov equation `Ac^T Y + Y Ac = C` (`C`, `Y` symmetric `N x N`) as a
//! dense linear system on the `MM = N(N+1)/2` packed unknowns of `Y` (its upper triangle, row
//! by row), factorised by the [`super::lu`] kernel, and the explicit inverse of that
//! operator for repeated solves.
//!
//! Algorithm: the operator's matrix is assembled entry by entry (row `packed(i, j)` holds the
//! `(i, j)` entry of `Ac^T Y + Y Ac`, at most `2N` nonzeros), then LU with partial pivoting
//! ([`LyapLu`]); the right-hand sides are eliminated with it. [`inverse_operator`] solves for
//! the `MM` unit right-hand sides, so that a later solve is one `MM x MM` matrix-vector
//! product ([`apply`]). Accuracy: backward stable for the packed system (growth factor tiny
//! at these sizes), so the solution's relative error is about `eps` times the operator's
//! condition number, `~ ||Ac|| / min |l_i + l_j|` over the eigenvalues of `Ac`; a pivot not
//! above `eps max|entry|` is refused as singular. Cost: `2/3 MM^3` flops to factorise (667 at
//! `N = 4`), `2 MM^2` per solve, `2 MM^3` more for the inverse; the operator's size
//! `MM x MM` (10 x 10 at `N = 4`, 36 x 36 at `N = 8`) is a compile-time constant per `N`.
//!
//! [`LyapunovSize`] ties `MM` to `N` for the public types that keep an inverse operator
//! (`riccati::Refiner`, `riccati::SolveHints`), so that they name `N` alone.

use super::lu::Lu;
use crate::scalar::Real;
use nalgebra::{Const, SMatrix};

/// The number of unknowns `N(N+1)/2` of the symmetric Lyapunov equation (the size of its
/// packed operator; [`LyapunovSize`] ties it to `N` for the public types).
pub const fn lyapunov_unknowns(n: usize) -> usize {
    n * (n + 1) / 2
}

#[inline(always)]
fn packed(i: usize, j: usize, n: usize) -> usize {
    // Upper triangle, row by row: row i starts at i*n - i*(i-1)/2.
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    i * n - (i * i.saturating_sub(1)) / 2 + (j - i)
}

/// The LU factorisation of the packed Lyapunov operator `Y -> Ac^T Y + Y Ac` (see the module
/// documentation), kept for further right-hand sides ([`LyapLu::solve`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct LyapLu<T, const MM: usize> {
    lu: Lu<T, MM>,
}

impl<T: Real, const MM: usize> LyapLu<T, MM> {
    pub(crate) fn new() -> Self {
        Self { lu: Lu::new() }
    }

    /// Builds and factorises the operator of `ac` and solves `Ac^T Y_r + Y_r Ac = C_r` on the
    /// way (the right-hand sides eliminated with the matrix). `None` if `N(N+1)/2 != MM`, the
    /// operator is zero or not finite, a pivot is below `eps max|entry|` (numerically
    /// singular) or a solution is not finite.
    pub(crate) fn factor_solve<const N: usize, const R: usize>(
        &mut self,
        ac: &SMatrix<T, N, N>,
        c: [&SMatrix<T, N, N>; R],
    ) -> Option<[SMatrix<T, N, N>; R]> {
        let mut b = pack::<T, N, MM, R>(c)?;
        if !self.factor::<N, R>(ac, &mut b) {
            return None;
        }
        self.lu.back_substitute(&mut b);
        unpack::<T, N, MM, R>(&b)
    }

    fn factor<const N: usize, const R: usize>(
        &mut self,
        ac: &SMatrix<T, N, N>,
        b: &mut [[T; R]; MM],
    ) -> bool {
        if lyapunov_unknowns(N) != MM {
            return false;
        }
        let zero = T::zero();
        let mut idx = [[0usize; N]; N];
        for (i, r) in idx.iter_mut().enumerate() {
            for (j, v) in r.iter_mut().enumerate() {
                *v = packed(i, j, N).min(MM - 1);
            }
        }
        let a = self.lu.matrix_mut();
        for row in a.iter_mut() {
            *row = [zero; MM];
        }
        let mut row = 0usize;
        for i in 0..N {
            for j in i..N {
                // Row `packed(i, j)`: the (i, j) entry of `Ac^T Y + Y Ac`.
                let ar = &mut a[row.min(MM - 1)];
                for k in 0..N {
                    ar[idx[k][j]] += ac[(k, i)];
                    ar[idx[i][k]] += ac[(k, j)];
                }
                row += 1;
            }
        }
        self.lu.factor(b, T::EPSILON)
    }

    /// Solves `Ac^T Y_r + Y_r Ac = C_r` for `R` symmetric right-hand sides with the stored
    /// factorisation (the elimination replayed on them). `None` if a solution is not finite.
    pub(crate) fn solve<const N: usize, const R: usize>(
        &self,
        c: [&SMatrix<T, N, N>; R],
    ) -> Option<[SMatrix<T, N, N>; R]> {
        let mut b = pack::<T, N, MM, R>(c)?;
        self.lu.solve(&mut b);
        unpack::<T, N, MM, R>(&b)
    }
}

/// The packed upper triangles of `R` symmetric matrices, row `packed(i, j)` holding the
/// `(i, j)` entries. `None` if `N(N+1)/2 != MM`.
pub(crate) fn pack<T: Real, const N: usize, const MM: usize, const R: usize>(
    c: [&SMatrix<T, N, N>; R],
) -> Option<[[T; R]; MM]> {
    if lyapunov_unknowns(N) != MM {
        return None;
    }
    let mut b = [[T::zero(); R]; MM];
    let mut row = 0usize;
    for i in 0..N {
        for j in i..N {
            for (br, cr) in b[row.min(MM - 1)].iter_mut().zip(c.iter()) {
                *br = cr[(i, j)];
            }
            row += 1;
        }
    }
    Some(b)
}

/// The symmetric matrices of packed solutions; `None` if one is not finite.
pub(crate) fn unpack<T: Real, const N: usize, const MM: usize, const R: usize>(
    b: &[[T; R]; MM],
) -> Option<[SMatrix<T, N, N>; R]> {
    let mut out = [SMatrix::<T, N, N>::zeros(); R];
    for (r, y) in out.iter_mut().enumerate() {
        let mut row = 0usize;
        for i in 0..N {
            for j in i..N {
                let v = b[row.min(MM - 1)][r];
                y[(i, j)] = v;
                y[(j, i)] = v;
                row += 1;
            }
        }
        if !y.iter().all(|v| v.finite()) {
            return None;
        }
    }
    Some(out)
}

/// The inverse of the packed Lyapunov operator factorised in `lu`: column `k` solves the
/// equation whose right-hand side has packed coordinate `k` equal to 1. Its accuracy is
/// that of the LU solves (a chord step needs no more: it is guarded and iterated). `None`
/// if a solution is not finite.
pub(crate) fn inverse_operator<T: Real, const N: usize, const MM: usize>(
    lu: &LyapLu<T, MM>,
) -> Option<[[T; MM]; MM]> {
    let mut linv = [[T::zero(); MM]; MM];
    for k in 0..MM {
        let mut e = [[T::zero(); 1]; MM];
        e[k][0] = T::one();
        let [ek] = unpack::<T, N, MM, 1>(&e)?;
        let [y] = lu.solve::<N, 1>([&ek])?;
        let col = pack::<T, N, MM, 1>([&y])?;
        for (row, v) in linv.iter_mut().zip(col.iter()) {
            row[k] = v[0];
        }
    }
    Some(linv)
}

/// The solution `D` of `Ac0^T D + D Ac0 = C` by the inverse operator of `Ac0`. `None` if not
/// finite.
pub(crate) fn apply<T: Real, const N: usize, const MM: usize>(
    linv: &[[T; MM]; MM],
    c: &SMatrix<T, N, N>,
) -> Option<SMatrix<T, N, N>> {
    let b = pack::<T, N, MM, 1>([c])?;
    let mut out = [[T::zero(); 1]; MM];
    for (o, row) in out.iter_mut().zip(linv.iter()) {
        let mut acc = T::zero();
        for (&l, v) in row.iter().zip(b.iter()) {
            acc += l * v[0];
        }
        o[0] = acc;
    }
    unpack::<T, N, MM, 1>(&out).map(|[d]| d)
}

mod sealed {
    pub trait Sealed {}
}

/// The state dimensions `N = 1..=8` (as `nalgebra::Const<N>`) whose packed Lyapunov operator
/// a public type may keep: the associated [`LyapunovSize::Inverse`] is its `N(N+1)/2`-square
/// inverse (`[[T; 10]; 10]` at `N = 4`). Sealed: implemented for `Const<1>` to `Const<8>`
/// only ([`crate::riccati::MAX_N`]). Generic code over `N` states the bound
/// `nalgebra::Const<N>: LyapunovSize`; concrete sizes need nothing.
pub trait LyapunovSize: sealed::Sealed {
    /// The inverse of the packed operator: the row-major `N(N+1)/2`-square array `[[T; MM];
    /// MM]` (so `Copy` and `Debug` when `T` is; no bound on `T` here, so that a type holding
    /// one needs none either).
    type Inverse<T>;

    /// Factorises the operator of `ac`, solves it for the two right-hand sides `c`, and, if
    /// `accept` passes their solutions, inverts it. `None` if the factorisation, a solution
    /// or the inverse fails, or `accept` refuses. `N` must be this size's (else `None`).
    #[doc(hidden)]
    #[allow(clippy::type_complexity)]
    fn factor_invert<T: Real, const N: usize>(
        ac: &SMatrix<T, N, N>,
        c: [&SMatrix<T, N, N>; 2],
        accept: impl FnOnce(&[SMatrix<T, N, N>; 2]) -> bool,
    ) -> Option<([SMatrix<T, N, N>; 2], Self::Inverse<T>)>;

    /// The solution of `Ac0^T D + D Ac0 = C` by the inverse of [`Self::factor_invert`].
    #[doc(hidden)]
    fn apply<T: Real, const N: usize>(
        linv: &Self::Inverse<T>,
        c: &SMatrix<T, N, N>,
    ) -> Option<SMatrix<T, N, N>>;
}

macro_rules! lyapunov_size {
    ($($n:literal => $mm:literal),* $(,)?) => {$(
        impl sealed::Sealed for Const<$n> {}
        impl LyapunovSize for Const<$n> {
            type Inverse<T> = [[T; $mm]; $mm];

            #[inline]
            fn factor_invert<T: Real, const N: usize>(
                ac: &SMatrix<T, N, N>,
                c: [&SMatrix<T, N, N>; 2],
                accept: impl FnOnce(&[SMatrix<T, N, N>; 2]) -> bool,
            ) -> Option<([SMatrix<T, N, N>; 2], Self::Inverse<T>)> {
                let mut lu = LyapLu::<T, $mm>::new();
                let y = lu.factor_solve::<N, 2>(ac, c)?;
                if !accept(&y) {
                    return None;
                }
                Some((y, inverse_operator::<T, N, $mm>(&lu)?))
            }

            #[inline]
            fn apply<T: Real, const N: usize>(
                linv: &Self::Inverse<T>,
                c: &SMatrix<T, N, N>,
            ) -> Option<SMatrix<T, N, N>> {
                apply::<T, N, $mm>(linv, c)
            }
        }
        const _: () = assert!(lyapunov_unknowns($n) == $mm);
    )*};
}

lyapunov_size!(1 => 1, 2 => 3, 3 => 6, 4 => 10, 5 => 15, 6 => 21, 7 => 28, 8 => 36);

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// The packed solve, the inverse operator and the solution agree and satisfy the equation.
    #[test]
    fn packed_solve_and_inverse_agree() {
        let ac = Matrix3::new(-2.0, 1.0, 0.3, 0.0, -1.0, 2.0, 0.5, -0.2, -3.0);
        let c = Matrix3::new(1.0, 0.2, -0.1, 0.2, 2.0, 0.4, -0.1, 0.4, 0.5);
        let mut lu = LyapLu::<f64, 6>::new();
        let [y] = lu.factor_solve::<3, 1>(&ac, [&c]).unwrap();
        let r = ac.transpose() * y + y * ac - c;
        assert!(r.abs().max() < 1e-14, "{r}");
        let linv = inverse_operator::<f64, 3, 6>(&lu).unwrap();
        let y2 = apply::<f64, 3, 6>(&linv, &c).unwrap();
        assert!((y - y2).abs().max() < 1e-14);
        let (ys, linv3) =
            <Const<3> as LyapunovSize>::factor_invert(&ac, [&c, &c], |_| true).unwrap();
        assert_eq!(ys[0], y);
        assert_eq!(<Const<3> as LyapunovSize>::apply(&linv3, &c), Some(y2));
        assert!(LyapLu::<f64, 5>::new().factor_solve::<3, 1>(&ac, [&c]).is_none());
    }
}
