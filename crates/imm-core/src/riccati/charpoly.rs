//! QR shifts for a cold solve: the Hamiltonian's eigenvalues from its characteristic
//! polynomial.
//!
//! The characteristic polynomial of a Hamiltonian `H` is even, `det(x I - H) = q(x^2)` with
//! `q` of degree `N`, since its eigenvalues come in pairs `+-l`. So the `2N` eigenvalues are
//! the square roots of the `N` roots of `q`. Shifts at them deflate a pair per Francis sweep
//! (see `schur::hqr`'s hints): a cold Schur form of the scaled IMM design takes 3 sweeps
//! instead of 14, random problems `N = 2..8` about a quarter of the plain sweeps (test
//! `charpoly_shifts_save_sweeps`). The shifts cost about 2.4k instructions at `N = 4`, the
//! sweeps they save about 20k (callgrind, `scripts/profile_riccati.sh`). In `f64` the
//! cold solve first uses them for inverse iteration instead (module `invit`), in every `N`.
//!
//! Algorithm:
//! 1. La Budde's recurrence on the upper Hessenberg form `h`, about `K^3 / 6` multiply-adds:
//!    the characteristic polynomials `p_i` of the leading `i x i` blocks.
//! 2. `q` from the even coefficients of `p_K`; the odd ones are rounding errors.
//! 3. The roots of `q` by Laguerre's method from 0 with forward deflation, smallest first
//!    (the stable order), by real factors (a real root's linear factor, a complex pair's
//!    quadratic). The last three roots come in closed form (`cubic_roots`, `quadratic_roots`).
//!    Then each root is polished by a Newton step on `q` itself.
//! 4. `l = -sqrt(y)` for each root `y`.
//!
//! Accuracy: these are shifts, not results. The Schur form that uses them is backward stable
//! whatever they are; wrong shifts cost sweeps, not accuracy. The coefficients of `q` carry
//! errors of about `eps ||H||^(2N - 2j)`, and a root `y` is found to a relative error of
//! about `eps ||H||^2 / |y|` at worst. On the scaled IMM design the shifts agree with the
//! Schur form's eigenvalues to 1e-13 relative or better (test).
//!
//! The polynomial is that of `H / ||H||_1`, whose eigenvalues lie in the unit disc, so its
//! coefficients and values cannot overflow; tiny ones may underflow, which only costs the
//! accuracy of the smallest shifts. Where the shifts cannot be formed anyway (non-finite
//! coefficients or iterates), the solve takes the standard shifts.
//!
//! For `f64` only. The shifts work in `f32` too (12 -> 3 sweeps on the IMM design, measured
//! once), but the `f32` solves run on the drive, whose flash budget has 1.2 KiB left, and
//! whose every-tick policies take the previous tick's eigenvalues as shifts anyway.

use crate::linalg::hessenberg::Sq;
use crate::scalar::Real;
use nalgebra::Complex;

/// Whether cold solves take their shifts from the characteristic polynomial: in double
/// precision only (see the module documentation).
pub(crate) fn applies<T: Real>() -> bool {
    T::EPSILON < crate::scalar::c::<T>(1e-10)
}

/// The coefficients `c[0..K]` of `det(x I - h) = x^K + sum_k c_k x^k` for an upper
/// Hessenberg `h` (monic: the leading 1 is not stored), lowest degree first, by La Budde's
/// recurrence on the characteristic polynomials `p_i` of the leading `i x i` blocks:
///
/// ```text
/// p_i(x) = (x - h_ii) p_{i-1}(x) - sum_{m=1}^{i-1} h_{i-m,i} (h_{i,i-1} ... h_{i-m+1,i-m}) p_{i-m-1}(x)
/// ```
///
/// (1-based; `p_0 = 1`), of `sigma h` (the entries scaled on the fly).
///
/// Each `p_i` (`i < K`) is kept with its leading 1 in a length-`K` row, zero above its
/// degree, so that every term of the recurrence is a full-row update with a compile-time
/// length (unrolled and vectorised; the zeros add exact zeros, so the coefficients are those
/// of the term-by-term recurrence).
fn charpoly_hessenberg<T: Real, const K: usize>(h: &Sq<T, K>, sigma: T) -> [T; K] {
    let zero = T::zero();
    // p[d]: the coefficients of p_d (d < K), leading 1 included.
    let mut p: Sq<T, K> = [[zero; K]; K];
    p[0][0] = T::one();
    let mut out = [zero; K];
    for i in 1..=K {
        let alpha = sigma * h[i - 1][i - 1];
        // (x - alpha) p_{i-1}; for i = K the shifted leading 1 (degree K) is implied.
        let prev = &p[i - 1];
        let mut cur = [zero; K];
        for k in (1..K).rev() {
            cur[k] = prev[k - 1];
        }
        for (c, &o) in cur.iter_mut().zip(prev.iter()) {
            *c -= alpha * o;
        }
        // The terms through the subdiagonal products: w p_{i-m-1}.
        let mut beta = T::one();
        for m in 1..i {
            beta *= sigma * h[i - m][i - m - 1];
            let w = sigma * h[i - m - 1][i - 1] * beta;
            for (c, &o) in cur.iter_mut().zip(p[i - m - 1].iter()) {
                *c -= w * o;
            }
        }
        if i < K {
            p[i] = cur;
        } else {
            out = cur;
        }
    }
    out
}

/// The principal square root of `z` (`Re >= 0`), by the real formula (no polar form: two
/// square roots and a division, instead of `atan2`, `hypot` and `sincos`).
#[inline]
fn csqrt<T: Real>(z: Complex<T>) -> Complex<T> {
    let (a, b) = (z.re, z.im);
    let m = if a.abs() > b.abs() { a.abs() } else { b.abs() };
    if m == T::zero() {
        return Complex::new(T::zero(), T::zero());
    }
    let (sa, sb) = (a / m, b / m);
    let modulus = m * (sa * sa + sb * sb).sqrt();
    let two = T::one() + T::one();
    let t = ((a.abs() + modulus) / two).sqrt();
    if a >= T::zero() {
        Complex::new(t, b / (two * t))
    } else {
        Complex::new(b.abs() / (two * t), if b >= T::zero() { t } else { -t })
    }
}

/// Laguerre iterations per root at most. Near a simple root the method converges cubically
/// (the IMM design's smallest root takes 2; the other three then come in closed form, where
/// Laguerre took 6 for the next one); at a multiple root only linearly, and there the
/// iterate after this many steps is still a usable shift.
const LAGUERRE_MAX_ITER: u32 = 40;

/// `p(z)`, `p'(z)` and `p''(z) / 2` of the monic `z^d + sum_{j<d} a_j z^j` (Horner).
#[inline(always)]
fn horner2<T: Real>(a: &[T], z: Complex<T>) -> (Complex<T>, Complex<T>, Complex<T>) {
    let zero = Complex::new(T::zero(), T::zero());
    let (mut p, mut dp, mut ddp) = (Complex::new(T::one(), T::zero()), zero, zero);
    for v in a.iter().rev() {
        ddp = ddp * z + dp;
        dp = dp * z + p;
        p = p * z + Complex::new(*v, T::zero());
    }
    (p, dp, ddp)
}

/// [`horner2`] at a real `z`.
#[inline(always)]
fn horner2_real<T: Real>(a: &[T], z: T) -> (T, T, T) {
    let (mut p, mut dp, mut ddp) = (T::one(), T::zero(), T::zero());
    for &v in a.iter().rev() {
        ddp = ddp * z + dp;
        dp = dp * z + p;
        p = p * z + v;
    }
    (p, dp, ddp)
}

/// A root of the monic real polynomial `z^d + sum_{j<d} a_j z^j` (`d = a.len() >= 1`) by
/// Laguerre's method from 0, which converges (cubically near a simple root) to a root of
/// smallest or nearly smallest modulus: the order in which forward deflation is stable.
fn laguerre<T: Real>(a: &[T]) -> Option<Complex<T>> {
    let d = T::from_usize(a.len())?;
    let mut z = Complex::new(T::zero(), T::zero());
    for _ in 0..LAGUERRE_MAX_ITER {
        // A real iterate whose step is real (a nonnegative discriminant) in real arithmetic:
        // the same iterate, at a fraction of the complex divisions' latency.
        if z.im == T::zero() {
            let (p, dp, ddp) = horner2_real(a, z.re);
            if p == T::zero() {
                return Some(z);
            }
            let g = dp / p;
            let disc = (g * g * d - (ddp + ddp) / p * d - g * g) * (d - T::one());
            if disc >= T::zero() {
                let r = disc.sqrt();
                let step = d / if g >= T::zero() { g + r } else { g - r };
                if !step.finite() {
                    return None;
                }
                z.re -= step;
                if step * step <= T::EPSILON * T::EPSILON * z.re * z.re {
                    return Some(z);
                }
                continue;
            }
        }
        let (p, dp, ddp) = horner2(a, z);
        if p.re == T::zero() && p.im == T::zero() {
            return Some(z);
        }
        let g = dp / p;
        let hh = g * g - (ddp + ddp) / p;
        let root = csqrt((hh * d - g * g) * (d - T::one()));
        let (plus, minus) = (g + root, g - root);
        let den = if plus.norm_sqr() >= minus.norm_sqr() { plus } else { minus };
        let step = Complex::new(d, T::zero()) / den;
        if !(step.re.finite() && step.im.finite()) {
            return None;
        }
        z -= step;
        if step.norm_sqr() <= T::EPSILON * T::EPSILON * z.norm_sqr() {
            return Some(z);
        }
    }
    // Not converged to full accuracy: still a shift, and polished below.
    Some(z)
}

/// The roots of the monic real polynomial `y^N + sum_{j<N} q_j y^j`, complex ones in
/// conjugate pairs (`Im >= 0` first): Laguerre's method with forward deflation, smallest
/// first (real factors `y - r`, or `y^2 - 2 Re(r) y + |r|^2` for a complex `r`, so that the
/// deflated polynomial stays real), the last three in closed form, then each root
/// polished by one Newton step on `q` itself (which removes the deflation's errors).
fn real_roots<T: Real, const N: usize>(q: &[T; N]) -> Option<[Complex<T>; N]> {
    let zero = Complex::new(T::zero(), T::zero());
    let mut out = [zero; N];
    let mut a = *q;
    let mut d = N;
    let mut k = 0;
    let two = T::one() + T::one();
    // A root counts as real when its imaginary part is at the level of its computed error.
    let real_tol = T::EPSILON.sqrt();
    while d > 3 {
        let r = laguerre(&a[..d])?;
        if r.im.abs() <= real_tol * r.re.abs() {
            // a / (y - r): b_{d-2} = a_{d-1} + r, b_{j-1} = a_j + r b_j.
            let r = r.re;
            let mut b = T::one();
            let mut quotient = [T::zero(); N];
            for j in (1..d).rev() {
                b = a[j] + r * b;
                quotient[j - 1] = b;
            }
            a = quotient;
            out[k] = Complex::new(r, T::zero());
            k += 1;
            d -= 1;
        } else {
            // a / (y^2 + u y + v), u = -2 Re r, v = |r|^2.
            let (u, v) = (-two * r.re, r.norm_sqr());
            let (mut b1, mut b2) = (T::one(), T::zero());
            let mut quotient = [T::zero(); N];
            for j in (2..d).rev() {
                let b = a[j] - u * b1 - v * b2;
                quotient[j - 2] = b;
                (b2, b1) = (b1, b);
            }
            a = quotient;
            out[k] = Complex::new(r.re, r.im.abs());
            out[k + 1] = Complex::new(r.re, -r.im.abs());
            k += 2;
            d -= 2;
        }
    }
    match d {
        1 => out[k] = Complex::new(-a[0], T::zero()),
        2 => {
            let [r0, r1] = quadratic_roots(a[1], a[0]);
            (out[k], out[k + 1]) = (r0, r1);
        }
        3 => {
            let [r0, r1, r2] = cubic_roots(a[2], a[1], a[0]);
            (out[k], out[k + 1], out[k + 2]) = (r0, r1, r2);
        }
        _ => {}
    }
    for y in out.iter_mut() {
        if y.im == T::zero() {
            let (p, dp, _) = horner2_real(q, y.re);
            let step = p / dp;
            if step.finite() {
                y.re -= step;
            }
            continue;
        }
        let (p, dp, _) = horner2(q, *y);
        let step = p / dp;
        if step.re.finite() && step.im.finite() {
            let im0 = y.im;
            *y -= step;
            if im0 == T::zero() {
                y.im = T::zero();
            }
        }
    }
    Some(out)
}

/// The roots of `y^2 + b y + c0`: two real ones (the larger in modulus without cancellation,
/// the smaller from the product) or a conjugate pair, `Im > 0` first.
fn quadratic_roots<T: Real>(b: T, c0: T) -> [Complex<T>; 2] {
    let two = T::one() + T::one();
    let disc = b * b - two * two * c0;
    if disc >= T::zero() {
        let big = -(b + if b >= T::zero() { disc.sqrt() } else { -disc.sqrt() }) / two;
        let small = if big != T::zero() { c0 / big } else { T::zero() };
        [Complex::new(big, T::zero()), Complex::new(small, T::zero())]
    } else {
        let im = (-disc).sqrt() / two;
        [Complex::new(-b / two, im), Complex::new(-b / two, -im)]
    }
}

/// The roots of `y^3 + a2 y^2 + a1 y + a0` in closed form. With `y = t - a2 / 3`, the
/// depressed `t^3 + p t + r` has one real root (Cardano, the cube root taken of the term
/// without cancellation) when its discriminant is positive, else three (the trigonometric
/// form, of which the largest in modulus is taken: the others lose to the shift's
/// cancellation). The other two roots come from the quadratic factor `y^2 + b y + c0` of that
/// real root `y`: by forward deflation (`b = a2 + y`, `c0 = a1 + y b`) when `y` is the smaller
/// in modulus, else from `a0` and `a1` (`c0 = -a0 / y`, `b = (c0 - a1) / y`), so that neither
/// subtracts the large root from the small ones. A complex pair comes as two consecutive
/// entries, `Im > 0` first. Near a multiple root only accurate to about `eps^(1/2)` relative,
/// which the caller's Newton polish on `q` improves as far as the polynomial allows (these
/// are shifts: their accuracy costs sweeps or a fallback, never correctness). Replaces
/// Laguerre's method for the last three roots: 6 iterations on the IMM design's cubic, whose
/// three roots have nearly equal moduli.
fn cubic_roots<T: Real>(a2: T, a1: T, a0: T) -> [Complex<T>; 3] {
    let c = crate::scalar::c::<T>;
    let third = c(1.0 / 3.0);
    let shift = a2 * third;
    let p3 = (a1 - a2 * shift) * third;
    let half_r = ((c(2.0) * shift * shift - a1) * shift + a0) * c(0.5);
    let disc = half_r * half_r + p3 * p3 * p3;
    let y = if disc > T::zero() {
        let sd = disc.sqrt();
        let u = (-half_r - if half_r >= T::zero() { sd } else { -sd }).cbrt();
        (if u != T::zero() { u - p3 / u } else { T::zero() }) - shift
    } else {
        // t_k = 2 m cos(phi - 2 pi k / 3), m = sqrt(-p / 3); the largest |t_k - shift|.
        let m = (-p3).sqrt();
        let arg = if m > T::zero() { -half_r / (m * m * m) } else { T::zero() };
        let arg = if arg > T::one() {
            T::one()
        } else if arg < -T::one() {
            -T::one()
        } else {
            arg
        };
        let phi = arg.acos() * third;
        let step = c(2.0 * core::f64::consts::PI / 3.0);
        let mut best = -shift + (m + m) * phi.cos();
        for k in [1.0, 2.0] {
            let v = (m + m) * (phi - step * c(k)).cos() - shift;
            if v.abs() > best.abs() {
                best = v;
            }
        }
        best
    };
    let c0_back = if y != T::zero() { -a0 / y } else { T::zero() };
    let (b, c0) = if y != T::zero() && y * y > c0_back.abs() {
        ((c0_back - a1) / y, c0_back)
    } else {
        let b = a2 + y;
        (b, a1 + y * b)
    };
    let [z0, z1] = quadratic_roots(b, c0);
    [Complex::new(y, T::zero()), z0, z1]
}

/// The stable eigenvalues `l` (`Re l <= 0`) of a `2N x 2N` Hamiltonian whose upper Hessenberg
/// form is `h` (`K = 2N`, `hnorm` a norm of it), conjugate pairs together, as QR shifts (see the module
/// documentation). `None` if they cannot be formed (non-finite coefficients or iterates).
pub(crate) fn stable_eigenvalues<T: Real, const N: usize, const K: usize>(
    h: &Sq<T, K>,
    hnorm: T,
) -> Option<[Complex<T>; N]> {
    if K != 2 * N || N == 0 || !(hnorm > T::zero() && hnorm.finite()) {
        return None;
    }
    // The eigenvalues of H / ||H|| lie in the unit disc: no overflow in the coefficients or
    // at the roots whatever the scale of H.
    let sigma = T::one() / hnorm;
    let c = charpoly_hessenberg(h, sigma);
    // q_j = c_{2j}, monic of degree N (2j <= K - 2).
    let q: [T; N] = core::array::from_fn(|j| c[2 * j]);
    if !q.iter().all(|v| v.finite()) {
        return None;
    }
    let mut out = real_roots(&q)?;
    for l in out.iter_mut() {
        // l = -sqrt(y), the stable member of +-sqrt(y); the sign of Im is kept, so that
        // conjugate roots y give conjugate l.
        let r = csqrt(*l);
        let im = if l.im < T::zero() { -r.im.abs() } else { r.im.abs() };
        *l = Complex::new(-r.re.abs() * hnorm, im * hnorm);
        if !(l.re.finite() && l.im.finite()) {
            return None;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::hessenberg::hessenberg;
    use crate::linalg::schur::{self, Hints};
    use crate::plant::{ImmParams, ImmServo};
    use crate::riccati::hamiltonian;
    use crate::riccati::quadratic::{hinf_quadratic, lqr_quadratic};
    use crate::scaling::StateScaling;
    use nalgebra::{SMatrix, SVector};
    extern crate std;

    fn norm(z: Complex<f64>) -> f64 {
        z.norm_sqr().sqrt()
    }

    /// Relative distance of `z` to the nearest of `roots`.
    fn nearest(z: Complex<f64>, roots: &[Complex<f64>]) -> f64 {
        roots.iter().map(|r| norm(z - r) / norm(*r).max(1e-300)).fold(f64::MAX, f64::min)
    }

    /// La Budde's coefficients give `det(x I - h)` (nalgebra's LU determinant at a few `x`).
    #[test]
    fn charpoly_of_a_hessenberg_matrix() {
        let mut h: Sq<f64, 6> = [[0.0; 6]; 6];
        let mut seed = 7u64;
        for (i, row) in h.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                if j + 1 >= i {
                    *v = ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0;
                }
            }
        }
        let c = charpoly_hessenberg(&h, 1.0);
        for x in [-1.7, -0.3, 0.0, 0.4, 2.5] {
            let m = SMatrix::<f64, 6, 6>::from_fn(|i, j| if i == j { x } else { 0.0 } - h[i][j]);
            let det = m.determinant();
            let p = c.iter().rev().fold(1.0, |acc, v| acc * x + v);
            assert!((p - det).abs() <= 1e-13 * (1.0 + det.abs()), "x {x}: {p} vs {det}");
        }
        // The scaling: the coefficients of sigma h are sigma^(K - k) c_k.
        let cs = charpoly_hessenberg(&h, 0.5);
        for (k, (u, v)) in c.iter().zip(cs.iter()).enumerate() {
            assert!((u * 0.5f64.powi(6 - k as i32) - v).abs() <= 1e-15 * (1.0 + u.abs()));
        }
    }

    /// Real, complex, widely spread and zero roots are found to about `eps` relative.
    #[test]
    fn real_roots_of_known_polynomials() {
        // Monic coefficients (lowest first) from the roots.
        fn poly<const N: usize>(roots: &[Complex<f64>; N]) -> [f64; N] {
            let mut c = [Complex::new(0.0, 0.0); N];
            for (deg, r) in roots.iter().enumerate() {
                // Multiply the monic (degree deg) polynomial by (y - r).
                let mut next = [Complex::new(0.0, 0.0); N];
                for k in 0..=deg {
                    let ck = if k == deg { Complex::new(1.0, 0.0) } else { c[k] };
                    if k + 1 < N {
                        next[k + 1] += ck;
                    }
                    next[k] -= ck * r;
                }
                c = next;
            }
            core::array::from_fn(|k| c[k].re)
        }
        let r = |re: f64, im: f64| Complex::new(re, im);
        let cases: [[Complex<f64>; 4]; 4] = [
            [r(1.0, 0.0), r(2.0, 0.0), r(3.0, 0.0), r(4.0, 0.0)],
            [r(5.0, 0.0), r(0.0, 1.0), r(0.0, -1.0), r(-1e-3, 0.0)],
            [r(1e-6, 0.0), r(1.0, 0.0), r(1e6, 0.0), r(1e12, 0.0)],
            [r(0.0, 0.0), r(-2.0, 3.0), r(-2.0, -3.0), r(7.0, 0.0)],
        ];
        for roots in &cases {
            let q = poly(roots);
            let found = real_roots(&q).unwrap();
            for z in &found {
                let err = if norm(*z) == 0.0 { 0.0 } else { nearest(*z, roots) };
                let tol = if roots.iter().any(|v| norm(*v) == 0.0) && norm(*z) < 1e-10 {
                    f64::MAX
                } else {
                    1e-12
                };
                assert!(err <= tol, "{roots:?}: {z} off by {err:e}");
            }
            // Conjugate pairs together, Im > 0 first.
            for k in 0..4 {
                if found[k].im > 0.0 {
                    assert_eq!(found[k + 1], found[k].conj());
                }
            }
        }
    }

    /// The closed-form cubic: three real roots (close, spread over 12 decades, with a zero),
    /// one real root below, between and above a complex pair; each root within `1e-12`
    /// relative of the exact ones before any polish (where they are well separated), and a
    /// triple root to `eps^(1/3)`.
    #[test]
    fn cubic_roots_of_known_cubics() {
        let r = |re: f64, im: f64| Complex::new(re, im);
        let cases: [([Complex<f64>; 3], f64); 7] = [
            ([r(1.0, 0.0), r(2.0, 0.0), r(3.0, 0.0)], 1e-12),
            ([r(1.0, 0.0), r(1e6, 0.0), r(1e12, 0.0)], 1e-12),
            ([r(0.0, 0.0), r(-2.0, 0.0), r(5.0, 0.0)], 1e-12),
            ([r(1e-3, 0.0), r(1.0, 2.0), r(1.0, -2.0)], 1e-12),
            ([r(0.2, 0.0), r(-0.1, 0.18), r(-0.1, -0.18)], 1e-12),
            ([r(1e4, 0.0), r(-3.0, 1.0), r(-3.0, -1.0)], 1e-12),
            ([r(2.0, 0.0), r(2.0, 0.0), r(2.0, 0.0)], 1e-4),
        ];
        for (roots, tol) in &cases {
            // y^3 + a2 y^2 + a1 y + a0 from the roots (real coefficients).
            let [u, v, w] = *roots;
            let a2 = -(u + v + w);
            let a1 = u * v + u * w + v * w;
            let a0 = -(u * v * w);
            let found = cubic_roots(a2.re, a1.re, a0.re);
            for z in &found {
                let err = if norm(*z) == 0.0 { 0.0 } else { nearest(*z, roots) };
                assert!(err <= *tol, "{roots:?}: {z} off by {err:e}");
            }
            for k in 0..3 {
                if found[k].im > 0.0 {
                    assert_eq!(found[k + 1], found[k].conj());
                }
            }
        }
    }

    /// The Hessenberg form of the balanced Hamiltonian of `(A, S, Q)`, its transformation and
    /// its norm.
    fn hessenberg_of<const N: usize, const K: usize>(
        a: &SMatrix<f64, N, N>,
        s: &SMatrix<f64, N, N>,
        q: &SMatrix<f64, N, N>,
    ) -> (Sq<f64, K>, Sq<f64, K>, f64) {
        let bal = hamiltonian::balance(a, s, q);
        let mut h: Sq<f64, K> = [[0.0; K]; K];
        let mut z: Sq<f64, K> = [[0.0; K]; K];
        for (i, row) in z.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let hnorm = hamiltonian::build(&bal, &mut h);
        hessenberg(&mut h, &mut z, true);
        (h, z, hnorm)
    }

    /// Francis sweeps of the Schur form without shifts and with the characteristic
    /// polynomial's (`None` if those could not be formed).
    fn sweeps<const N: usize, const K: usize>(
        a: &SMatrix<f64, N, N>,
        s: &SMatrix<f64, N, N>,
        q: &SMatrix<f64, N, N>,
    ) -> (u16, Option<u16>) {
        let (h0, z0, hnorm) = hessenberg_of::<N, K>(a, s, q);
        let (mut h, mut z) = (h0, z0);
        let plain = schur::hqr(&mut h, &mut z, true, true, 4800, &mut Hints::none()).ok().unwrap();
        let Some(e) = stable_eigenvalues::<f64, N, K>(&h0, hnorm) else {
            return (plain.sweeps, None);
        };
        let mut shifts = Hints::<f64, K>::none();
        for l in e.iter().filter(|l| l.im >= 0.0) {
            shifts.push_pair(l.re, l.im);
        }
        let (mut h, mut z) = (h0, z0);
        let hinted = schur::hqr(&mut h, &mut z, true, true, 4800, &mut shifts).ok().unwrap();
        (plain.sweeps, Some(hinted.sweeps))
    }

    /// The figures of the module documentation (printed): 14 -> 3 sweeps on the scaled IMM
    /// design, with shifts that agree with the Schur form's eigenvalues to 1e-13; on random
    /// problems `N = 2..8` never more sweeps than plain, and at most a third of them in all.
    #[test]
    fn charpoly_shifts_save_sweeps() {
        let plant = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let lin = StateScaling::<f64, 4>::imm_default()
            .scale_linearization(&plant.jacobian(&SVector::from([51.87, 3.097e6, 0.05, 0.1])));
        let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
        let s = hinf_quadratic(&lin.b, 0.1, 15.0, &SMatrix::<f64, 4, 4>::identity()).unwrap();
        let (plain, hinted) = sweeps::<4, 8>(&lin.a, &s, &q);
        std::println!("IMM design: Francis sweeps plain {plain}, charpoly shifts {hinted:?}");
        assert_eq!((plain, hinted), (14, Some(3)));
        let (h, mut z, hnorm) = hessenberg_of::<4, 8>(&lin.a, &s, &q);
        let shifts = stable_eigenvalues::<f64, 4, 8>(&h, hnorm).unwrap();
        let mut t = h;
        let e = schur::hqr(&mut t, &mut z, true, true, 480, &mut Hints::none()).ok().unwrap();
        let stable: std::vec::Vec<Complex<f64>> =
            (0..8).filter(|&k| e.re[k] < 0.0).map(|k| Complex::new(e.re[k], e.im[k])).collect();
        for l in &shifts {
            assert!(nearest(*l, &stable) <= 1e-13, "{l} vs {stable:?}");
        }

        fn random<const N: usize, const K: usize>(seed0: u64, scale: f64) -> (u32, u32) {
            let mut seed = seed0;
            let mut rnd = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
            };
            let a = SMatrix::<f64, N, N>::from_fn(|_, _| rnd() * scale);
            let b = SMatrix::<f64, N, N>::from_fn(|_, _| rnd());
            let s = lqr_quadratic(&b, &SMatrix::<f64, N, N>::identity()).unwrap();
            let q = SMatrix::<f64, N, N>::identity();
            let (plain, hinted) = sweeps::<N, K>(&a, &s, &q);
            let hinted = hinted.expect("shifts formed");
            assert!(hinted <= plain, "N = {N}, seed {seed0}: {hinted} > {plain}");
            (u32::from(plain), u32::from(hinted))
        }
        fn total<const N: usize, const K: usize>() {
            let (mut plain, mut hinted) = (0, 0);
            for k in 0..50 {
                for scale in [1.0, 100.0] {
                    let (p, h) = random::<N, K>(k * 7919 + 1, scale);
                    plain += p;
                    hinted += h;
                }
            }
            std::println!("N = {N}: 100 random problems, sweeps plain {plain}, charpoly {hinted}");
            assert!(3 * hinted <= plain, "N = {N}: {hinted} of {plain}");
        }
        total::<2, 4>();
        total::<3, 6>();
        total::<4, 8>();
        total::<6, 12>();
        total::<8, 16>();
    }

    /// Extreme scales do not overflow: the polynomial is that of `H / ||H||`.
    #[test]
    fn shifts_survive_extreme_scales() {
        for scale in [1e-150, 1e150] {
            let a = SMatrix::<f64, 4, 4>::from_fn(|i, j| {
                scale * if i == j { -1.0 - i as f64 } else { 0.1 * (i + 2 * j) as f64 }
            });
            let s = SMatrix::<f64, 4, 4>::identity() * scale;
            let q = SMatrix::<f64, 4, 4>::identity() * scale;
            let (plain, hinted) = sweeps::<4, 8>(&a, &s, &q);
            let hinted = hinted.expect("shifts formed");
            assert!(hinted < plain, "scale {scale:e}: {hinted} >= {plain}");
        }
    }
}
