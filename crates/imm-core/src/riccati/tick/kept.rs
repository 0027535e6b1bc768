//! The Lyapunov operator kept between the solves of a control-tick sequence, shared by
//! [`Refiner`](super::Refiner) and [`solve_care_hinted`](super::solve_care_hinted): its
//! balancing, the inverse of its packed operator and its Lyapunov certificate; chord
//! (simplified Newton) steps with it.

use crate::linalg::LyapunovSize;
use crate::riccati::certificate::{Certificate, hurwitz_certificate};
use crate::riccati::hamiltonian::Balanced;
use crate::riccati::newton::{Residual, guarded_step};
use crate::scalar::{Real, frobenius};
use nalgebra::{Const, SMatrix, SVector};

/// When [`KeptOperator::chord`] stops: after `max_steps`, at a residual `<= target`, or at a
/// correction `<= refine_tol ||X||_F`; a residual ratio above `refresh_ratio` (if any) asks
/// for a refresh.
pub(crate) struct ChordStop<T> {
    pub max_steps: u8,
    pub target: T,
    pub refresh_ratio: Option<T>,
    pub refine_tol: T,
}

/// A Lyapunov operator kept between solves: the balancing `D` it belongs to, the inverse of
/// the packed operator `Y -> Ac0^T Y + Y Ac0` (from its LU, one solve per column: a chord step
/// is one product) and its Lyapunov matrix `P` (a proven `P > 0`). Shared by [`Refiner`](super::Refiner)
/// and [`solve_care_hinted`](super::solve_care_hinted).
/// The inverse's storage is [`LyapunovSize::Inverse`] (`N(N+1)/2`-square); `Clone`, `Copy`
/// and `Debug` by [`kept_impls`].
pub(crate) struct KeptOperator<T, const N: usize>
where
    Const<N>: LyapunovSize,
{
    d: SVector<T, N>,
    linv: Inverse<T, N>,
    cert: Certificate<T, N>,
}

/// The kept operator's inverse at `N`.
pub(crate) type Inverse<T, const N: usize> = <Const<N> as LyapunovSize>::Inverse<T>;

/// `Clone`, `Copy` and `Debug` for a type `$name<T, N>` that holds a kept operator (whose
/// [`Inverse`] storage a derive cannot bound), given all its fields: whenever `T` and that
/// storage are (at a concrete `N`, whenever `T` is).
macro_rules! kept_impls {
    ($name:ident { $($field:ident),* $(,)? }) => {
        impl<T: Clone, const N: usize> Clone for $name<T, N>
        where
            Const<N>: LyapunovSize,
            Inverse<T, N>: Clone,
        {
            fn clone(&self) -> Self {
                Self { $($field: self.$field.clone()),* }
            }
        }

        impl<T: Copy, const N: usize> Copy for $name<T, N>
        where
            Const<N>: LyapunovSize,
            Inverse<T, N>: Copy,
        {
        }

        impl<T: core::fmt::Debug, const N: usize> core::fmt::Debug for $name<T, N>
        where
            Const<N>: LyapunovSize,
            Inverse<T, N>: core::fmt::Debug,
        {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.debug_struct(stringify!($name))$(.field(stringify!($field), &self.$field))*.finish()
            }
        }
    };
}
pub(crate) use kept_impls;

kept_impls!(KeptOperator { d, linv, cert });

impl<T: Real, const N: usize> KeptOperator<T, N>
where
    Const<N>: LyapunovSize,
{
    /// The operator of `Ac = Ab - Sb Xb` (balanced data `bal`): factorised, certified and
    /// inverted; with `res` (the residual of `xb`), the Newton step the factorisation gives is
    /// taken too (guarded; `kept` counts it). `None` if the factorisation or the certificate
    /// fails.
    pub(crate) fn factorise(
        bal: &Balanced<T, N>,
        xb: &mut SMatrix<T, N, N>,
        res: Option<&mut Residual<T, N>>,
        kept: &mut u8,
    ) -> Option<Self> {
        let ac = bal.a - bal.s * *xb;
        let neg_eye = -SMatrix::<T, N, N>::identity();
        let rhs = match &res {
            Some(r) => -r.r,
            None => SMatrix::zeros(),
        };
        let ([dx, p], linv) =
            <Const<N> as LyapunovSize>::factor_invert(&ac, [&rhs, &neg_eye], |[_, p]| {
                hurwitz_certificate(&ac, p).is_some()
            })?;
        if let Some(res) = res
            && step(bal, xb, &dx, res)
        {
            *kept += 1;
        }
        Some(Self { d: bal.d, linv, cert: Certificate { p } })
    }

    /// `(A, S, Q)` scaled with the kept balancing (an exact similarity, whatever data it was
    /// chosen for). `None` if not finite.
    pub(crate) fn balanced(
        &self,
        a: &SMatrix<T, N, N>,
        s: &SMatrix<T, N, N>,
        q: &SMatrix<T, N, N>,
    ) -> Option<Balanced<T, N>> {
        Balanced::with_diagonal(self.d, a, s, q)
    }

    /// Guarded chord steps on `xb` until `stop` says so (a loop of its own beside
    /// `newton::refine`, which names the reason: the same guarded step, the kept inverse as
    /// the operator, a residual target as the stop). Returns `true` if the operator should
    /// be refreshed: a step was rejected, or a step's residual ratio exceeded
    /// `stop.refresh_ratio`.
    pub(crate) fn chord(
        &self,
        bal: &Balanced<T, N>,
        xb: &mut SMatrix<T, N, N>,
        res: &mut Residual<T, N>,
        kept: &mut u8,
        stop: &ChordStop<T>,
    ) -> bool {
        for _ in 0..stop.max_steps {
            if res.rel <= stop.target {
                return false;
            }
            let Some(dx) = <Const<N> as LyapunovSize>::apply(&self.linv, &(-res.r)) else {
                return true;
            };
            let before = res.rel;
            if !step(bal, xb, &dx, res) {
                return true;
            }
            let ratio = res.rel / before;
            *kept += 1;
            if frobenius(&dx) <= stop.refine_tol * frobenius(xb) {
                return false;
            }
            if stop.refresh_ratio.is_some_and(|r| !(ratio <= r)) {
                return true;
            }
        }
        false
    }

    /// The certified bound on `max Re eig(ac)` by the kept `P`, if it holds.
    pub(crate) fn bound(&self, ac: &SMatrix<T, N, N>) -> Option<T> {
        self.cert.max_re_bound(ac)
    }
}

/// The guarded step of `xb` by `dx` on the balanced data.
pub(crate) fn step<T: Real, const N: usize>(
    bal: &Balanced<T, N>,
    xb: &mut SMatrix<T, N, N>,
    dx: &SMatrix<T, N, N>,
    res: &mut Residual<T, N>,
) -> bool {
    guarded_step(&bal.a, &bal.s, &bal.q, xb, dx, res)
}
