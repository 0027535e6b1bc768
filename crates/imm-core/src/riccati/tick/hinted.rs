//! Cold solves of a sequence of nearby problems (control ticks), made cheaper by what the
//! previous solve left behind.
//!
//! [`solve_care_hinted`] computes what [`solve_care`] computes: the Hamiltonian's real Schur
//! form, the eigenvector basis of its stable subspace and `X = X2 X1^-1`, refined and accepted
//! by the same checks. The hints change what these steps cost:
//! - validation: `S` and `Q` are checked only when they differ from the last solve's (equal
//!   inputs pass equal checks; `A` is checked every time);
//! - balancing: the previous solve's power-of-two `D` (an exact similarity for any data; a cold
//!   solve chooses it afresh);
//! - QR shifts: the first double shift of each deflation window is at the nearest of the
//!   predicted stable eigenvalues `l` and their partners `-l`, with its conjugate, or for a
//!   real `l` with its partner (a real pair deflates in one sweep); the prediction is the
//!   previous solve's eigenvalues (14 -> 7 Francis sweeps on the IMM design, test
//!   `hints_save_sweeps_on_the_imm_design`), or in double precision the quadratic
//!   extrapolation of the last three solves' (7 -> 5 along a stroke, test
//!   `extrapolated_hints_save_sweeps_along_a_stroke`; 3 with exact eigenvalues, the least,
//!   test `exact_hints_deflate_a_pair_per_sweep`). Deflation also accepts a subdiagonal
//!   entry below `2N eps ||H||` (normwise; see `schur::hqr`), the level a sweep at exact
//!   shifts leaves. Shifts change the speed of the QR iteration, not its backward stability;
//! - refinement: the guarded correction steps solve the Lyapunov equation with the operator
//!   kept from an earlier solve (chord steps, see [`super::refiner`]) instead of factorising a
//!   new one; a rejected step refreshes it (a Newton step with a new factorisation);
//! - Hurwitz proof: the kept Lyapunov matrix `P`, tested on this closed loop (else refreshed);
//! - `min_eig_x`: a Rayleigh-quotient step (two if needed) from the previous eigenvector, certified by a
//!   Cholesky test to within `40 N eps ||X||_F`, else the tridiagonal QL iteration.
//!
//! If the hinted attempt fails any check, the plain [`solve_care`] runs and its result (or
//! error) is returned: hints never cost a solution.

use super::kept::{ChordStop, Inverse, KeptOperator, kept_impls};
use crate::linalg::LyapunovSize;
use crate::riccati::error::RiccatiError;
use crate::riccati::hamiltonian;
use crate::riccati::newton::residual;
use crate::riccati::options::{Options, Solution};
use crate::riccati::pipeline::{accept, eigen_solution};
use crate::riccati::solve::solve_care;
use crate::riccati::validate::{ValidWeights, validate_with};
use crate::scalar::Real;
use nalgebra::{Complex, Const, SMatrix, SVector};

/// Whether the QR shifts extrapolate the eigenvalues of the last solves (see
/// [`SolveHints::shifts`]): in double precision, not in single. A shift with relative error
/// `d` shrinks the deflating subdiagonal entry by about `d^2` per sweep: the last tick's
/// eigenvalues (`d` = 1.3e-5 at 100 mm/s, against 2.1e-13 for the extrapolation; test
/// `extrapolated_hints_save_sweeps_along_a_stroke`) deflate within one sweep at `f32`'s
/// `eps` (1.2e-7) but need a second at `f64`'s (2.2e-16). Measured: the `f64` vd1
/// every-tick run takes 14 % fewer instructions (callgrind, `scripts/profile_riccati.sh`);
/// the drive's `f32` tick gains nothing (37,882 instructions with it, 37,745 without,
/// `scripts/firmware.sh`), so its flash is spared the code.
fn extrapolates_eigenvalues<T: Real>() -> bool {
    T::EPSILON < T::of_f64(1e-10)
}

/// What a sequence of cold solves of nearby problems (control ticks) carries from one solve
/// to the next, to make it cheaper, not different: see [`solve_care_hinted`]. `N = 1..=8`:
/// `Const<N>` implements [`LyapunovSize`], whose associated type is the storage of the kept
/// operator.
/// (`Clone`, `Copy` and `Debug` whenever `T` is; at a concrete `N` nothing more is needed.)
pub struct SolveHints<T, const N: usize>
where
    Const<N>: LyapunovSize,
{
    /// Unit eigenvector of the smallest eigenvalue of the last `X`.
    pub v_min: SVector<T, N>,
    /// The last solve's stable eigenvalues (none before the first solve), in the order of
    /// the solve before it (each matched to the nearest of those).
    pub eigenvalues: Option<[Complex<T>; N]>,
    /// The stable eigenvalues of the two solves before the last, newest first, the first
    /// `past_len` valid: with them, the QR shifts are the quadratic extrapolation of the last
    /// three solves' eigenvalues ([`SolveHints::shifts`]).
    past: [[Complex<T>; N]; 2],
    past_len: u8,
    /// The balancing, Lyapunov operator and Lyapunov matrix of an earlier solve.
    kept: Option<KeptOperator<T, N>>,
    /// The last weights that passed validation.
    weights: Option<ValidWeights<T, N>>,
}

kept_impls!(SolveHints { v_min, eigenvalues, past, past_len, kept, weights });

impl<T: Real, const N: usize> SolveHints<T, N>
where
    Const<N>: LyapunovSize,
{
    /// No knowledge yet: the first hinted solve costs what [`solve_care`] does, plus the
    /// inversion of its Lyapunov operator for the next ones.
    pub fn new() -> Self {
        Self {
            v_min: SVector::<T, N>::repeat(T::one()).normalize(),
            eigenvalues: None,
            past: [[Complex::new(T::zero(), T::zero()); N]; 2],
            past_len: 0,
            kept: None,
            weights: None,
        }
    }

    /// The QR shifts for the next solve: the quadratic through the last three solves'
    /// eigenvalues (as functions of the solve count) at the next one, `3 l1 - 3 l2 + l3`, as
    /// a predictor; with fewer, the last eigenvalues. A shift only changes the QR iteration's
    /// speed: an exact one deflates its eigenvalue in one sweep, the last tick's leaves an
    /// error of the tick's change and costs a second.
    fn shifts(&self) -> Option<[Complex<T>; N]> {
        let last = self.eigenvalues?;
        if !extrapolates_eigenvalues::<T>() || self.past_len < 2 {
            return Some(last);
        }
        let three = T::one() + T::one() + T::one();
        let [l2, l3] = &self.past;
        let mut out = last;
        for ((o, b), c) in out.iter_mut().zip(l2.iter()).zip(l3.iter()) {
            let p = (*o - *b) * three + *c;
            // A real eigenvalue stays real; one whose imaginary part would change sign (a
            // collision of eigenvalues) keeps the last value.
            if p.re.finite() && p.im.finite() && (p.im >= T::zero()) == (o.im >= T::zero()) {
                *o = p;
            }
        }
        Some(out)
    }

    /// Records the stable eigenvalues `e` of a successful solve, each matched to the nearest
    /// of the last solve's (greedily), so that the history extrapolates entry by entry.
    fn record(&mut self, e: &[Complex<T>; N], same_weights: bool) {
        if !e.iter().all(|z| z.re.finite() && z.im.finite()) {
            self.eigenvalues = None;
            self.past_len = 0;
            return;
        }
        let Some(last) =
            self.eigenvalues.filter(|_| same_weights && extrapolates_eigenvalues::<T>())
        else {
            self.eigenvalues = Some(*e);
            self.past_len = 0;
            return;
        };
        let mut used = [false; N];
        let mut matched = *e;
        for (m, l) in matched.iter_mut().zip(last.iter()) {
            let mut best = None;
            let mut dmin = T::MAX;
            for (j, z) in e.iter().enumerate() {
                let d = (*z - *l).norm_sqr();
                if !used[j] && d <= dmin {
                    dmin = d;
                    best = Some(j);
                }
            }
            if let Some(j) = best {
                used[j] = true;
                *m = e[j];
            }
        }
        self.past = [last, self.past[0]];
        self.past_len = (self.past_len + 1).min(2);
        self.eigenvalues = Some(matched);
    }

    /// Forgets the kept Lyapunov operator and balancing (the eigenvalues and the eigenvector
    /// stay): for instance after the data changed by much.
    pub fn forget_operator(&mut self) {
        self.kept = None;
    }
}

impl<T: Real, const N: usize> Default for SolveHints<T, N>
where
    Const<N>: LyapunovSize,
{
    fn default() -> Self {
        Self::new()
    }
}

/// [`solve_care`] for a sequence of nearby problems (control ticks): the same cold solve,
/// made cheaper by what the previous solve left in `hints` (see the
/// [module documentation](self)); `hints` is updated.
///
/// # Errors
/// Those of [`solve_care`], which runs when the hinted attempt fails.
pub fn solve_care_hinted<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    hints: &mut SolveHints<T, N>,
    opts: &Options<T>,
) -> Result<Solution<T, N>, RiccatiError>
where
    Const<N>: LyapunovSize,
{
    let (s, q, same_weights) = validate_with(a, s, q, opts, &mut hints.weights)?;
    let sol = match attempt(a, &s, &q, hints, opts) {
        Some(sol) => sol,
        None => {
            hints.kept = None;
            solve_care(a, &s, &q, opts)?
        }
    };
    hints.record(&sol.diagnostics.stable_eigenvalues, same_weights);
    Ok(sol)
}

/// The hinted solve; `None` on any failure (the caller then runs the plain one). `hints` is
/// updated only on success.
fn attempt<T: Real, const N: usize>(
    a: &SMatrix<T, N, N>,
    s: &SMatrix<T, N, N>,
    q: &SMatrix<T, N, N>,
    hints: &mut SolveHints<T, N>,
    opts: &Options<T>,
) -> Option<Solution<T, N>>
where
    Const<N>: LyapunovSize,
{
    let bal = match &hints.kept {
        Some(op) => op.balanced(a, s, q)?,
        None => hamiltonian::balance(a, s, q),
    };
    let e = eigen_solution(&bal, hints.shifts().as_ref(), None, false, opts).ok()?;
    let (mut xb, rcond, eig) = (e.xb, e.rcond, e.eig);
    let mut res = residual(&bal.a, &bal.s, &bal.q, &xb);
    let steps = opts.max_refinement_steps;
    let mut kept = 0u8;
    // A new operator replaces the kept one only if the solve succeeds.
    let mut fresh = None;
    if steps > 0 {
        let stale = match &hints.kept {
            // Chord steps; a rejected one asks for a Newton step with a new factorisation.
            Some(k) => {
                let stop = ChordStop {
                    max_steps: steps,
                    target: T::zero(),
                    refresh_ratio: None,
                    refine_tol: opts.refine_tol,
                };
                k.chord(&bal, &mut xb, &mut res, &mut kept, &stop)
            }
            // First solve: the Newton step's factorisation becomes the kept operator.
            None => true,
        };
        if stale {
            fresh = Some(KeptOperator::factorise(&bal, &mut xb, Some(&mut res), &mut kept)?);
        }
    }
    let mut ac = bal.a - bal.s * xb;
    let mut bound = fresh.as_ref().or(hints.kept.as_ref()).and_then(|k| k.bound(&ac));
    if bound.is_none() && fresh.is_none() && steps > 0 {
        // The kept P does not reach this closed loop: a new factorisation here.
        let op = KeptOperator::factorise(&bal, &mut xb, Some(&mut res), &mut kept)?;
        ac = bal.a - bal.s * xb;
        bound = op.bound(&ac);
        fresh = Some(op);
    }
    let mut v_min = hints.v_min;
    let sol =
        accept(q, &bal, &xb, &res, kept, rcond, Some(eig), bound, &ac, Some(&mut v_min), opts)
            .ok()?;
    hints.v_min = v_min;
    if fresh.is_some() {
        hints.kept = fresh;
    }
    Some(sol)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::hessenberg::{Sq, hessenberg};
    use crate::linalg::schur::{self, Hints};
    use crate::plant::{ImmParams, ImmServo};
    use crate::scaling::StateScaling;
    extern crate std;

    /// Sweeps of the Hamiltonian's Schur form at operating point `x`, with the stable
    /// eigenvalues `hints` as shifts (or none), and those eigenvalues.
    fn sweeps(x: [f64; 4], hints: Option<&[Complex<f64>; 4]>) -> (u16, [Complex<f64>; 4]) {
        let plant = ImmServo::new(ImmParams::<f64>::default()).unwrap();
        let lin = StateScaling::<f64, 4>::imm_default()
            .scale_linearization(&plant.jacobian(&SVector::from(x)));
        let q = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from([0.01, 0.1, 1.0, 100.0]));
        let s = crate::riccati::quadratic::hinf_quadratic(
            &lin.b,
            0.1,
            15.0,
            &SMatrix::<f64, 4, 4>::identity(),
        )
        .unwrap();
        let bal = hamiltonian::balance(&lin.a, &s, &q);
        let mut h: Sq<f64, 8> = [[0.0; 8]; 8];
        let mut z: Sq<f64, 8> = [[0.0; 8]; 8];
        for (i, row) in z.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        hamiltonian::build(&bal, &mut h);
        hessenberg(&mut h, &mut z, true);
        let mut shifts = Hints::<f64, 8>::none();
        for l in hints.into_iter().flatten().filter(|l| l.im >= 0.0) {
            shifts.push_pair(l.re, l.im);
        }
        let e = schur::hqr(&mut h, &mut z, true, true, 480, &mut shifts).ok().unwrap();
        let mut stable = [Complex::new(0.0, 0.0); 4];
        let mut k = 0;
        for i in 0..8 {
            if e.re[i] < 0.0 {
                stable[k] = Complex::new(e.re[i], e.im[i]);
                k += 1;
            }
        }
        (e.sweeps, stable)
    }

    /// The sweep counts the module documentation quotes (printed): the previous tick's
    /// eigenvalues as shifts save sweeps on the IMM design, and the eigenvalues agree.
    #[test]
    fn hints_save_sweeps_on_the_imm_design() {
        let x0 = [51.87, 3.097e6, 0.05, 0.1];
        let x1 = [51.87 * 1.001, 3.097e6 * 1.001, 0.05 * 1.001, 0.1 * 1.001];
        let (_, previous) = sweeps(x0, None);
        let (plain, e_plain) = sweeps(x1, None);
        let (hinted, e_hinted) = sweeps(x1, Some(&previous));
        std::println!("Francis sweeps: plain {plain}, hinted {hinted}");
        assert!(hinted < plain, "{hinted} >= {plain}");
        assert_same_eigenvalues(&e_plain, &e_hinted);
    }

    /// The two sets of stable eigenvalues agree to 1e-10 (relative, or absolute below 1),
    /// compared as sorted `re + im` (the solves may find them in different orders).
    fn assert_same_eigenvalues(e1: &[Complex<f64>; 4], e2: &[Complex<f64>; 4]) {
        let sorted = |e: &[Complex<f64>; 4]| {
            let mut k: std::vec::Vec<f64> = e.iter().map(|z| z.re + z.im).collect();
            k.sort_by(f64::total_cmp);
            k
        };
        for (u, v) in sorted(e1).iter().zip(sorted(e2).iter()) {
            assert!((u - v).abs() <= 1e-10 * u.abs().max(1.0), "{u} {v}");
        }
    }

    /// With the exact eigenvalues as hints, each sweep deflates a pair: 3 sweeps, the least for
    /// the IMM spectrum (the real pairs `+-0.0745` and `+-1081.9` by a shift at the hint and
    /// its partner, two complex pairs `+-540 +- 959 i`, the last one with the one before it).
    #[test]
    fn exact_hints_deflate_a_pair_per_sweep() {
        let x0 = [51.87, 3.097e6, 0.05, 0.1];
        let (plain, exact) = sweeps(x0, None);
        let (hinted, again) = sweeps(x0, Some(&exact));
        std::println!("Francis sweeps: plain {plain}, exact hints {hinted}");
        assert_eq!(hinted, 3);
        assert_same_eigenvalues(&exact, &again);
    }

    /// Along a stroke of control ticks (0.5 ms at 100 mm/s), the quadratic extrapolation of
    /// the last three ticks' eigenvalues saves Francis sweeps over the last tick's (printed,
    /// with the relative change of the eigenvalues per tick and the extrapolation's error).
    #[test]
    fn extrapolated_hints_save_sweeps_along_a_stroke() {
        let at = |k: f64| {
            let (x0, tick) = ([51.87, 3.097e6, 0.05, 0.1], [0.03, 1e3, 5e-5, 1e-4]);
            core::array::from_fn::<f64, 4, _>(|i| x0[i] + k * tick[i])
        };
        let e: std::vec::Vec<_> = (0..4).map(|k| sweeps(at(f64::from(k)), None).1).collect();
        let mut hints = SolveHints::<f64, 4>::new();
        for l in &e[..3] {
            hints.record(l, true);
        }
        let predicted = hints.shifts().unwrap();
        let (last, extrapolated) =
            (sweeps(at(3.0), Some(&e[2])).0, sweeps(at(3.0), Some(&predicted)).0);
        let rel = |u: &[Complex<f64>; 4], v: &[Complex<f64>; 4]| {
            // Both in the matched order of `record` (the eigenvalues move by little).
            u.iter()
                .map(|a| {
                    v.iter()
                        .map(|b| ((a - b).norm_sqr() / b.norm_sqr()).sqrt())
                        .fold(f64::MAX, f64::min)
                })
                .fold(0.0, f64::max)
        };
        std::println!(
            "Francis sweeps along a stroke: last tick's eigenvalues {last}, extrapolated \
             {extrapolated}; change per tick {:.1e}, extrapolation error {:.1e}",
            rel(&e[2], &e[3]),
            rel(&predicted, &e[3])
        );
        assert!(extrapolated < last, "{extrapolated} >= {last}");
    }
}
