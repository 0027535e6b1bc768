//! Warm-started refinement with memory: the control-tick form of [`refine_care`](crate::riccati::refine_care).
//!
//! Consecutive control ticks solve nearly the same Riccati equation. [`refine_care`](crate::riccati::refine_care) starts
//! from the previous tick's `X` but still factorises a new Lyapunov operator (the Newton step,
//! `N(N+1)/2`-square LU) and certifies the closed loop from scratch. A [`Refiner`] also keeps
//! what that work produced: the balancing, the inverse of the last Lyapunov operator (from its
//! LU factorisation) and its Lyapunov matrix `P`. A call then costs matrix-vector products and
//! residuals only, as long as the operating point stays near the one of the stored
//! factorisation.
//!
//! # Algorithm ([`Refiner::refine`])
//! 1. Validate the data as [`solve_care`] does (`S` and `Q` only when they differ from the
//!    last call's: equal inputs pass equal checks); scale it with the stored power-of-two
//!    balancing `D` (an exact similarity, whatever data it was chosen for).
//! 2. The start (continuation's predictor-corrector): the prediction is the quadratic through
//!    the last three *corrected* solutions (those a step was taken for), as functions of the
//!    call count, extrapolated to this call; the alternative is the last solution, whose
//!    residual is the stored one moved by the change of `A`, `R + dA^T X + X dA` (one product
//!    instead of three; rounding as a fresh evaluation's), when the weights are the last
//!    call's. The first of the two at the chord target is the start, else the one with the
//!    smaller residual. The one used last is tried first, so a call usually evaluates one; a
//!    prediction that lost is not tried for 1, 3, 7, then 15 calls ([`PREDICTOR_MAX_BACKOFF`];
//!    noisy operating points). A prediction at the target is returned without a step: along a
//!    smooth trajectory most calls cost one residual.
//! 3. Chord (simplified Newton) steps from the start: solve
//!    `Ac0^T D + D Ac0 = -R(X)` with the stored inverse operator (`Ac0` the closed loop at the
//!    last factorisation), `X <- X + D`, each kept only if the relative residual falls. The chord
//!    iteration converges linearly with a factor `theta` about `||Ac - Ac0||` times the
//!    conditioning of the Lyapunov operator; it stops once the residual is at most
//!    `residual_tol / 64` ([`CHORD_TARGET_FRACTION`]), the correction is below
//!    `refine_tol ||X||`, or after [`MAX_CHORD_STEPS`].
//! 4. Refresh: if the target was not reached or the measured contraction (ratio of successive
//!    residuals) exceeds [`CHORD_REFRESH`], the operator is factorised again at the current `X`
//!    and a full (guarded) Newton step taken with it; the new factorisation, with a new `P`
//!    (the same `newton::hurwitz_certificate` test as the warm start), replaces the
//!    stored one.
//! 5. Acceptance as in [`solve_care`]: residual `<= residual_tol`, and `A - S X` Hurwitz,
//!    proven by the stored `P` (`(A - S X)^T P + P (A - S X) = -(I - E)` with
//!    `||E||_F <= 1/2`, computed exactly rather than bounded; after a failed check the
//!    refresh of step 4 is tried once). The closed-loop eigenvalues are computed only with
//!    `Options::closed_loop_eigenvalues` (else the certified bound is reported). `min_eig_x`
//!    comes from a Rayleigh-quotient step (two if needed) from the stored eigenvector, certified by a
//!    Cholesky test (within `40 N eps ||X||_F`; `symeig::min_eigenvalue_near`), else from the
//!    tridiagonal QL iteration of a cold solve.
//! 6. Anything else, or no stored state (first call, after [`Refiner::reset`]), runs
//!    [`solve_care`] and builds a new state at its solution (one factorisation).
//!
//! # Accuracy
//! Every returned `X` passed the same residual and Hurwitz checks as a cold solve's. Its
//! relative residual (of the balanced data) is at most `residual_tol / 64` (2.3e-10 in `f64`),
//! whether it is a prediction or came from chord steps, or it met the Newton stopping
//! criterion, so `X` is as accurate as the problem's conditioning allows at that residual; a
//! cold solve goes further, to the round-off floor. Only corrected solutions enter the
//! predictor's history: an accepted prediction carries the extrapolation's error, which the
//! next extrapolations would amplify (three times for equal spacing). `tests/riccati_basic.rs`
//! prints the worst forward error against cold solves along a stroke, its reversal and noisy
//! operating points.

use super::kept::{ChordStop, Inverse, KeptOperator, kept_impls};
use crate::linalg::LyapunovSize;
use crate::riccati::error::RiccatiError;
use crate::riccati::hamiltonian::{self, Balanced};
use crate::riccati::newton::{Residual, residual};
use crate::riccati::options::{Options, Solution};
use crate::riccati::pipeline::accept;
use crate::riccati::solve::solve_care;
use crate::riccati::validate::{ValidWeights, validate_with};
use crate::scalar::{Real, c, sym};
use nalgebra::{Const, SMatrix, SVector};

/// Chord steps end once the relative residual is at most this fraction of `residual_tol`.
pub const CHORD_TARGET_FRACTION: f64 = 1.0 / 64.0;
/// After `k` consecutive predictions worse than the last solution, the next
/// `2^min(k, PREDICTOR_MAX_BACKOFF) - 1` calls skip the prediction: on noisy operating points
/// the extrapolation amplifies the noise, and its residual would be evaluated in vain.
pub const PREDICTOR_MAX_BACKOFF: u8 = 4;
/// Largest number of chord steps per call before the operator is refreshed.
pub const MAX_CHORD_STEPS: u8 = 4;
/// A chord step whose residual ratio exceeds this refreshes the factorisation (the linear
/// rate is then too slow to be cheaper than a Newton step).
pub const CHORD_REFRESH: f64 = 0.1;

/// What a [`Refiner`] call did (besides the solution's [`Diagnostics`](crate::riccati::Diagnostics)).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefineKind {
    /// Chord steps with the stored factorisation only.
    Chord,
    /// Chord steps, then a new factorisation and a Newton step (the stored one is replaced).
    Refreshed,
    /// A cold solve ([`solve_care`]): first call, after a reset, or the warm path failed.
    Cold,
}

/// The stored state of a [`Refiner`]: the kept operator, the balanced `X` and the
/// eigenvector of its smallest eigenvalue.
struct State<T, const N: usize>
where
    Const<N>: LyapunovSize,
{
    op: KeptOperator<T, N>,
    xb: SMatrix<T, N, N>,
    /// Unit eigenvector of the smallest eigenvalue of the last `X` (for `min_eig_x`).
    v_min: SVector<T, N>,
    /// The balanced `A` of the last call and the residual of `xb` on it (if `has_res`): with
    /// the same weights, the next call's first residual is this one moved by the change of `A`.
    ab: SMatrix<T, N, N>,
    res: Residual<T, N>,
    has_res: bool,
    /// Calls since the state was built (wrapping): the predictor's clock.
    tick: u32,
    /// The predictor's history: the last three corrected solutions (see [`State::predict`]),
    /// newest first, with the ticks they were computed at; the first `past_len` valid.
    past: [SMatrix<T, N, N>; 3],
    past_at: [u32; 3],
    past_len: u8,
    /// Whether [`State::start`] tries the prediction before the last solution.
    predict_first: bool,
    /// Calls left before a prediction is tried again, and the consecutive predictions that
    /// were worse than the last solution ([`PREDICTOR_MAX_BACKOFF`]).
    pause: u8,
    misses: u8,
}

kept_impls!(State {
    op,
    xb,
    v_min,
    ab,
    res,
    has_res,
    tick,
    past,
    past_at,
    past_len,
    predict_first,
    pause,
    misses
});

/// Warm-started Riccati refinement that keeps its factorisation between calls (see the
/// [module documentation](self)). `N = 1..=8`: `Const<N>` implements [`LyapunovSize`], whose
/// associated type is the storage of the kept operator.
///
/// Memory: one `N(N+1)/2`-square array and about a dozen `N x N` ones (2,336 bytes for `f64`
/// at `N = 4`, 16,192 at `N = 8`; `size_of` is printed by the tracker's `memory_footprint`
/// test). No allocation; a refresh uses an LU factorisation on the stack.
/// (`Clone`, `Copy` and `Debug` whenever `T` is; at a concrete `N` nothing more is needed.)
pub struct Refiner<T, const N: usize>
where
    Const<N>: LyapunovSize,
{
    state: Option<State<T, N>>,
    last: RefineKind,
    weights: Option<ValidWeights<T, N>>,
}

kept_impls!(Refiner { state, last, weights });

impl<T: Real, const N: usize> Default for Refiner<T, N>
where
    Const<N>: LyapunovSize,
{
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real, const N: usize> Refiner<T, N>
where
    Const<N>: LyapunovSize,
{
    /// An empty refiner: its first [`Self::refine`] is a cold solve.
    pub const fn new() -> Self {
        Self { state: None, last: RefineKind::Cold, weights: None }
    }

    /// Forgets the stored state: the next call is a cold solve.
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// `true` if a state is stored (the next call starts warm).
    pub fn is_warm(&self) -> bool {
        self.state.is_some()
    }

    /// What the last successful [`Self::refine`] did.
    pub fn last_kind(&self) -> RefineKind {
        self.last
    }

    /// The stabilising `X` of `A^T X + X A - X S X + Q = 0`, refined from the stored state
    /// (see the [module documentation](self)); the state moves to the new solution.
    ///
    /// `opts.max_refinement_steps` limits the Newton steps of a cold solve, as there; the
    /// chord steps are limited by [`MAX_CHORD_STEPS`].
    ///
    /// # Errors
    /// Validation errors of the data; the errors of [`solve_care`] when the warm path fails and the cold one does too
    /// (the stored state is then dropped).
    pub fn refine(
        &mut self,
        a: &SMatrix<T, N, N>,
        s: &SMatrix<T, N, N>,
        q: &SMatrix<T, N, N>,
        opts: &Options<T>,
    ) -> Result<Solution<T, N>, RiccatiError> {
        let (s, q, same_weights) = validate_with(a, s, q, opts, &mut self.weights)?;
        if let Some(state) = self.state.as_mut()
            && let Some((sol, kind)) = state.chord(a, &s, &q, same_weights, opts)
        {
            self.last = kind;
            return Ok(sol);
        }
        self.state = None;
        let sol = solve_care(a, &s, &q, opts)?;
        self.state = State::at(a, &s, &q, &sol.x);
        self.last = RefineKind::Cold;
        Ok(sol)
    }
}

impl<T: Real, const N: usize> State<T, N>
where
    Const<N>: LyapunovSize,
{
    /// A state at the solution `x` of `(a, s, q)`: its balancing, and the factorisation and
    /// Lyapunov certificate of its closed loop. `None` if the certificate fails.
    fn at(
        a: &SMatrix<T, N, N>,
        s: &SMatrix<T, N, N>,
        q: &SMatrix<T, N, N>,
        x: &SMatrix<T, N, N>,
    ) -> Option<Self> {
        let bal = hamiltonian::balance(a, s, q);
        let mut xb = sym(&bal.balance_x(x));
        let op = KeptOperator::factorise(&bal, &mut xb, None, &mut 0)?;
        let v_min = SVector::<T, N>::repeat(T::one()).normalize();
        // The residual of `xb` on this call's data: the next call with the same weights moves it.
        let res = residual(&bal.a, &bal.s, &bal.q, &xb);
        let past = [xb, SMatrix::zeros(), SMatrix::zeros()];
        Some(Self {
            op,
            xb,
            v_min,
            ab: bal.a,
            res,
            has_res: true,
            tick: 0,
            past,
            past_at: [0; 3],
            past_len: 1,
            predict_first: true,
            pause: 0,
            misses: 0,
        })
    }

    /// The predictor of continuation methods: the quadratic through the last three corrected
    /// solutions, as functions of the tick, extrapolated to tick `now` (Lagrange form). `None`
    /// with fewer than three. Exactly symmetric (the same operations on equal entries).
    ///
    /// Only solutions that took a step are kept: a prediction accepted as it is carries the
    /// extrapolation's error, which the next extrapolations would amplify (three times, for
    /// equally spaced ticks). Corrected solutions are at the chord steps' accuracy, so the
    /// prediction's error is the path's third derivative times the product of the distances.
    fn predict(&self, now: u32) -> Option<SMatrix<T, N, N>> {
        if self.past_len < 3 {
            return None;
        }
        let dist = |k: usize| T::of_f64(f64::from(now.wrapping_sub(self.past_at[k])));
        let (a, b, cc) = (dist(0), dist(1), dist(2));
        let (ba, ca, cb) = (b - a, cc - a, cc - b);
        let w = [b * cc / (ba * ca), -(a * cc) / (ba * cb), a * b / (ca * cb)];
        if !w.iter().all(|v| v.finite()) {
            return None;
        }
        let [x1, x2, x3] = &self.past;
        Some(x1 * w[0] + x2 * w[1] + x3 * w[2])
    }

    /// Chooses the chord steps' start and its residual (in `xb`, `res`): the first of the
    /// prediction and the last solution that is at the target, else the better of the two.
    /// The last solution's residual is the stored one moved when the weights are the same;
    /// the one that was used last is tried first (nearly still operating points: the last
    /// solution; moving ones: the prediction), so a call usually evaluates one of them.
    fn start(&mut self, bal: &Balanced<T, N>, same_weights: bool, now: u32, target: T) {
        let last_first = !self.predict_first;
        if last_first {
            self.last_residual(bal, same_weights);
            if self.res.rel <= target {
                return;
            }
            if self.pause > 0 {
                self.pause -= 1;
                return;
            }
        }
        let Some(xp) = self.predict(now) else {
            if !last_first {
                self.last_residual(bal, same_weights);
            }
            return;
        };
        let rp = residual(&bal.a, &bal.s, &bal.q, &xp);
        if !(rp.rel <= target) && !last_first {
            self.last_residual(bal, same_weights);
            if self.res.rel <= target {
                self.predict_first = false;
                return;
            }
        }
        self.predict_first = rp.rel <= target || rp.rel < self.res.rel;
        if self.predict_first {
            (self.xb, self.res) = (xp, rp);
            self.misses = 0;
        } else {
            // Backing off: 1, 3, 7, 15 calls after consecutive misses (a turn of the
            // trajectory costs one or two; noise keeps it at the longest pause).
            self.misses = (self.misses + 1).min(PREDICTOR_MAX_BACKOFF);
            self.pause = (1u8 << self.misses) - 1;
        }
    }

    /// The residual of the last solution on this call's data: the stored one moved by the
    /// change of `A` when the weights are the same, else evaluated afresh.
    #[cfg_attr(target_os = "none", inline(never))]
    fn last_residual(&mut self, bal: &Balanced<T, N>, same_weights: bool) {
        if self.has_res && same_weights {
            self.res.move_by(&(bal.a - self.ab), &self.xb);
        } else {
            self.res = residual(&bal.a, &bal.s, &bal.q, &self.xb);
        }
    }

    /// Makes `xb` (at tick `now`, corrected by a step) the newest point of the history.
    fn remember(&mut self, now: u32) {
        self.past = [self.xb, self.past[0], self.past[1]];
        self.past_at = [now, self.past_at[0], self.past_at[1]];
        self.past_len = (self.past_len + 1).min(3);
    }

    /// Steps 1-4 of the module documentation, in place; `None` sends the caller to the cold
    /// solve, which replaces the state (it is then left half-updated).
    fn chord(
        &mut self,
        a: &SMatrix<T, N, N>,
        s: &SMatrix<T, N, N>,
        q: &SMatrix<T, N, N>,
        same_weights: bool,
        opts: &Options<T>,
    ) -> Option<(Solution<T, N>, RefineKind)> {
        let bal = self.op.balanced(a, s, q)?;
        let target = opts.residual_tol * c::<T>(CHORD_TARGET_FRACTION);
        if !same_weights {
            // Another problem family: the history does not extrapolate to it.
            self.past_len = 0;
        }
        let now = self.tick.wrapping_add(1);
        self.start(&bal, same_weights, now, target);
        self.has_res = false;
        let (xb, res) = (&mut self.xb, &mut self.res);
        let stop = ChordStop {
            max_steps: MAX_CHORD_STEPS,
            target,
            refresh_ratio: Some(c::<T>(CHORD_REFRESH)),
            refine_tol: opts.refine_tol,
        };
        let mut kept = 0u8;
        let slow = self.op.chord(&bal, xb, res, &mut kept, &stop);
        // A refreshed operator replaces the kept one only if the call succeeds.
        let mut fresh = None;
        if slow || res.rel > target {
            fresh = Some(KeptOperator::factorise(&bal, xb, Some(res), &mut kept)?);
        }
        let mut ac = bal.a - bal.s * *xb;
        let mut bound = fresh.as_ref().unwrap_or(&self.op).bound(&ac);
        if bound.is_none() && fresh.is_none() {
            // The kept P does not reach this closed loop: a new factorisation here.
            let op = KeptOperator::factorise(&bal, xb, Some(res), &mut kept)?;
            ac = bal.a - bal.s * *xb;
            bound = op.bound(&ac);
            fresh = Some(op);
        }
        bound?;
        let sol =
            accept(q, &bal, xb, res, kept, T::one(), None, bound, &ac, Some(&mut self.v_min), opts)
                .ok()?;
        self.ab = bal.a;
        self.has_res = true;
        self.tick = now;
        if kept > 0 {
            self.remember(now);
        }
        let kind = match fresh {
            Some(op) => {
                self.op = op;
                RefineKind::Refreshed
            }
            None => RefineKind::Chord,
        };
        Some((sol, kind))
    }
}
