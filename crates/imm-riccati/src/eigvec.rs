//! The stable invariant subspace of the Hamiltonian from its eigenvectors (faer), the faer
//! path's fallback when the matrix sign function fails, and the one that classifies a
//! failure.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, MatRef};

use crate::dense::{all_finite, norm1, symmetrise};
use crate::error::Error;

/// The stable solution from the eigenvectors of the balanced Hamiltonian `h` (`2n x 2n`,
/// `||h||_F = h_norm`), unbalanced by `d` (`X = D X' D`) and symmetrised; returns
/// `(X, rcond_1(U1), rel_margin)`.
///
/// Algorithm: faer's eigendecomposition (Hessenberg + multishift QR + eigenvectors; faer 0.24
/// exposes no public real Schur form). Eigenvalues within `imag_axis_rtol * ||H||_F` of the
/// imaginary axis and a stable count `!= n` are refused. A real basis of the stable subspace
/// (real eigenvectors, and `Re v`, `Im v` for each complex pair) is orthonormalised by a thin
/// QR factorisation to `[U1; U2]`, `rcond_1(U1)` is estimated from the explicit inverse, and
/// `X' = U2 U1^-1` comes from faer's partially pivoted LU of `U1`.
///
/// # Errors
/// [`Error::NotConverged`], [`Error::ImaginaryAxisEigenvalue`], [`Error::WrongStableCount`],
/// [`Error::X1Singular`] (`rcond < min_rcond`), [`Error::NonFiniteResult`].
pub(crate) fn eigenvector_solution(
    h: MatRef<'_, f64>,
    d: &[f64],
    h_norm: f64,
    imag_axis_rtol: f64,
    min_rcond: f64,
) -> Result<(Mat<f64>, f64, f64), Error> {
    let m = h.nrows();
    let n = m / 2;
    let eig = h.eigen().map_err(|_| Error::NotConverged)?;
    let lam = eig.S().column_vector();
    let vecs = eig.U();
    let mut margin = f64::INFINITY;
    let mut stable = 0_usize;
    for k in 0..m {
        let re = lam[k].re;
        if !re.is_finite() || !lam[k].im.is_finite() {
            return Err(Error::NotConverged);
        }
        margin = margin.min(re.abs());
        if re < 0.0 {
            stable += 1;
        }
    }
    let rel_margin = if h_norm > 0.0 { margin / h_norm } else { 0.0 };
    if margin <= imag_axis_rtol * h_norm {
        return Err(Error::ImaginaryAxisEigenvalue { rel_margin });
    }
    if stable != n {
        return Err(Error::WrongStableCount { stable, expected: n });
    }
    // Real basis of the stable subspace: faer stores a complex pair as u_j = re + i im and
    // u_{j+1} = conj(u_j) with exactly conjugate eigenvalues, so Im > 0 contributes (Re u, Im u),
    // Im == 0 contributes Re u and Im < 0 nothing.
    let mut basis = Mat::<f64>::zeros(m, n);
    let mut col = 0_usize;
    for k in 0..m {
        if lam[k].re >= 0.0 {
            continue;
        }
        let im = lam[k].im;
        if im < 0.0 {
            continue;
        }
        if col + usize::from(im > 0.0) >= n {
            return Err(Error::WrongStableCount { stable, expected: n });
        }
        for i in 0..m {
            basis[(i, col)] = vecs[(i, k)].re;
        }
        col += 1;
        if im > 0.0 {
            for i in 0..m {
                basis[(i, col)] = vecs[(i, k)].im;
            }
            col += 1;
        }
    }
    if col != n || !all_finite(basis.as_ref()) {
        return Err(Error::WrongStableCount { stable: col, expected: n });
    }
    let qf = basis.qr().compute_thin_Q();
    let u1 = qf.as_ref().subrows(0, n);
    let u2 = qf.as_ref().subrows(n, n);
    let lu = u1.partial_piv_lu();
    let u1_inv = lu.inverse();
    let rcond = if all_finite(u1_inv.as_ref()) {
        let p = norm1(u1) * norm1(u1_inv.as_ref());
        if p > 0.0 && p.is_finite() { 1.0 / p } else { 0.0 }
    } else {
        0.0
    };
    if rcond.is_nan() || rcond < min_rcond {
        return Err(Error::X1Singular { rcond });
    }
    // X' = U2 U1^-1  <=>  U1^T X'^T = U2^T.
    let xt = lu.solve_transpose(u2.transpose());
    let mut x = Mat::from_fn(n, n, |i, j| d[i] * xt[(j, i)] * d[j]);
    symmetrise(&mut x);
    if !all_finite(x.as_ref()) {
        return Err(Error::NonFiniteResult);
    }
    Ok((x, rcond, rel_margin))
}
