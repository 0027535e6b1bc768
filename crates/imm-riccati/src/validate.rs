//! Input validation: shapes, finiteness, magnitude and symmetry, with the one symmetry
//! tolerance of the crate.

use faer::{Mat, MatRef};

use crate::dense::max_abs;
use crate::error::{Error, Operand};

/// Relative symmetry tolerance for `S`, `Q` and `R`: a matrix passes if
/// `max |M_ij - M_ji| <= SYMMETRY_RTOL * max |M|`.
///
/// `100 eps` (`2.2e-14`): scipy's `solve_continuous_are` refuses an asymmetry above
/// `100 * spacing(||M||_1)`, the same order, so data scipy accepts is accepted here, and
/// matrices formed in floating point (`B R^-1 B^T`, `C^T C`) are symmetric to a few ulps,
/// far inside it. An asymmetry beyond a hundred rounding errors is a modelling mistake, not
/// round-off.
pub const SYMMETRY_RTOL: f64 = 100.0 * f64::EPSILON;

/// Entries with magnitude above this bound are refused: the residual contains the triple product
/// `X S X`, which overflows `f64` (max `1.8e308`) long before the entries reach `1e308`.
pub const MAX_ABS_ENTRY: f64 = 1e100;

/// `m` is `rows x cols`.
pub(crate) fn check_shape(
    m: MatRef<'_, f64>,
    which: Operand,
    rows: usize,
    cols: usize,
) -> Result<(), Error> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(Error::ShapeMismatch {
            which,
            expected: (rows, cols),
            actual: (m.nrows(), m.ncols()),
        });
    }
    Ok(())
}

/// `a` is square and not empty; returns `n`.
pub(crate) fn check_square_a(a: MatRef<'_, f64>) -> Result<usize, Error> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(Error::NotSquare { which: Operand::A, rows: a.nrows(), cols: a.ncols() });
    }
    if n == 0 {
        return Err(Error::Empty);
    }
    Ok(n)
}

/// `m` has `rows` rows and at least one column (an input matrix `B` or `N`).
pub(crate) fn check_columns(m: MatRef<'_, f64>, which: Operand, rows: usize) -> Result<(), Error> {
    if m.nrows() != rows || m.ncols() == 0 {
        return Err(Error::ColumnsMismatch { which, rows, actual: (m.nrows(), m.ncols()) });
    }
    Ok(())
}

/// Every entry of `m` is finite.
pub(crate) fn check_finite(m: MatRef<'_, f64>, which: Operand) -> Result<(), Error> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(Error::NonFinite { which });
            }
        }
    }
    Ok(())
}

/// Finite entries of magnitude at most [`MAX_ABS_ENTRY`].
pub(crate) fn check_entries(m: MatRef<'_, f64>, which: Operand) -> Result<(), Error> {
    check_finite(m, which)?;
    let ma = max_abs(m);
    if ma > MAX_ABS_ENTRY {
        return Err(Error::MagnitudeOutOfRange { which, max_abs: ma });
    }
    Ok(())
}

/// Symmetric within [`SYMMETRY_RTOL`] (NaN fails).
pub(crate) fn check_symmetric(m: MatRef<'_, f64>, which: Operand) -> Result<(), Error> {
    let n = m.nrows();
    let scale = max_abs(m);
    let mut asym = 0.0_f64;
    for j in 0..n {
        for i in 0..j {
            let d = (m[(i, j)] - m[(j, i)]).abs();
            if !(d <= asym) {
                asym = d;
            }
        }
    }
    if !(asym <= SYMMETRY_RTOL * scale) {
        return Err(Error::NotSymmetric { which, rel_asymmetry: asym / scale });
    }
    Ok(())
}

/// Checks symmetry ([`check_symmetric`]) and returns the symmetric part `(M + M^T) / 2`.
pub(crate) fn symmetric_part(m: MatRef<'_, f64>, which: Operand) -> Result<Mat<f64>, Error> {
    check_symmetric(m, which)?;
    let n = m.nrows();
    Ok(Mat::from_fn(n, n, |i, j| 0.5 * (m[(i, j)] + m[(j, i)])))
}

/// The checks of an LQR-type call: `a` square and not empty, `b` with `n` rows and at least
/// one column (`which_b`: `B`, or `S` for the general form), `q` `n x n`, all finite, `q`
/// symmetric. Returns `n`.
pub(crate) fn check_abq(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    which_b: Operand,
    q: MatRef<'_, f64>,
) -> Result<usize, Error> {
    let n = check_square_a(a)?;
    check_columns(b, which_b, n)?;
    check_shape(q, Operand::Q, n, n)?;
    check_finite(a, Operand::A)?;
    check_finite(b, which_b)?;
    check_finite(q, Operand::Q)?;
    check_symmetric(q, Operand::Q)?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn symmetry_tolerance_is_relative_and_refuses_nan() {
        let scale = 1e6;
        let ok = mat![[scale, 1.0], [1.0 + 10.0 * f64::EPSILON * scale, 1.0]];
        assert!(check_symmetric(ok.as_ref(), Operand::Q).is_ok());
        let bad = mat![[scale, 1.0], [1.0 + 1e3 * f64::EPSILON * scale, 1.0]];
        assert!(matches!(
            check_symmetric(bad.as_ref(), Operand::Q),
            Err(Error::NotSymmetric { which: Operand::Q, .. })
        ));
        let nan = mat![[1.0, f64::NAN], [0.0, 1.0]];
        assert!(check_symmetric(nan.as_ref(), Operand::S).is_err());
    }

    #[test]
    fn shapes_are_named() {
        let a = mat![[1.0, 2.0]];
        assert_eq!(
            check_square_a(a.as_ref()).unwrap_err().to_string(),
            "a must be square, got shape (1, 2)"
        );
        let b = Mat::<f64>::zeros(2, 0);
        assert_eq!(
            check_columns(b.as_ref(), Operand::B, 2).unwrap_err().to_string(),
            "b must have shape (2, m) with m >= 1, got (2, 0)"
        );
    }
}
