"""imm_control: optimal robust tracking control of the injection axis of an injection molding machine.

Riccati solvers with scipy's and python-control's conventions (``solve_continuous_are``,
``solve_discrete_are``, ``care``, ``lqr``, ``dare``, ``dlqr``), backed by verified Rust solvers
(CARE: a fixed-size Hamiltonian-Schur solver for n <= 8, a faer eigenvector solver beyond; DARE:
structure-preserving doubling with Newton refinement), the
injection-axis plant, the controller of the paper and the estimating tracker (Kalman estimate of
state and load, ZOH gain), closed-loop simulation, MCAP logs and Monte
Carlo sweeps.

>>> import numpy as np, imm_control as ic
>>> x = ic.solve_continuous_are(np.array([[0.0, 1.0], [0.0, 0.0]]), [[0.0], [1.0]], np.eye(2), 1.0)
>>> bool(np.allclose(x, [[np.sqrt(3), 1.0], [1.0, np.sqrt(3)]]))
True

Every solver returns only a solution whose residual and closed-loop stability were checked;
otherwise it raises a :class:`RiccatiError` subclass (see :mod:`imm_control._errors`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Literal, Mapping, Optional, Tuple, Union, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _native
from ._errors import (
    DesignError,
    ImaginaryAxisError,
    ImmError,
    InvalidRhoError,
    MagnitudeError,
    McapError,
    NonFiniteError,
    NotConvergedError,
    NotPositiveDefiniteError,
    NotStabilizingError,
    NotSymmetricError,
    ParameterError,
    ResidualTooLargeError,
    RhoNotBracketedError,
    RiccatiError,
    RNotPositiveDefiniteError,
    ScenarioError,
    SimulationError,
    SingularRError,
    SingularX1Error,
    StableCountError,
    SweepError,
)
from ._native import ConstrainedTracker, EstimatingTracker, ImmServo, RobustTracker, VelocityProfile

__version__ = "0.1.0"

__all__ = [
    "solve_continuous_are",
    "solve_discrete_are",
    "care",
    "lqr",
    "dare",
    "dlqr",
    "solve_hinf_are",
    "min_rho",
    "ImmServo",
    "RobustTracker",
    "EstimatingTracker",
    "ConstrainedTracker",
    "VelocityProfile",
    "load_scenario",
    "simulate",
    "sweep",
    "robustness_report",
    "recover_log",
    "RobustnessReport",
    "SimulationResult",
    "SweepResult",
    "METRIC_KEYS",
    "ImmError",
    "RiccatiError",
    "ImaginaryAxisError",
    "StableCountError",
    "SingularX1Error",
    "NotConvergedError",
    "NotStabilizingError",
    "NotPositiveDefiniteError",
    "ResidualTooLargeError",
    "RhoNotBracketedError",
    "NonFiniteError",
    "MagnitudeError",
    "NotSymmetricError",
    "RNotPositiveDefiniteError",
    "SingularRError",
    "InvalidRhoError",
    "ParameterError",
    "DesignError",
    "ScenarioError",
    "SweepError",
    "SimulationError",
    "McapError",
]

FloatArray = NDArray[np.float64]
Diagnostics = Dict[str, Any]
ScenarioLike = Union[str, "os.PathLike[str]", Mapping[str, Any]]

#: The keys of the metrics dict: the metrics printed by ``imm-sim run --json`` (whose document
#: also has ``schema_version``, ``scenario``, ``status`` and ``degradations``).
METRIC_KEYS = (
    "rmse",
    "max_abs_error",
    "iae",
    "control_energy",
    "saturated_time",
    "ticks",
    "riccati_failures",
    "u_applied_min",
    "u_applied_max",
)

_F64 = np.dtype(np.float64)


def _mat(x: ArrayLike, name: str) -> FloatArray:
    """``x`` as a 2-D float64 array (scipy's conversion: ``np.atleast_2d``), or
    ``TypeError``/``ValueError`` naming the argument."""
    if type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 2:
        return x
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array-like of real numbers: {exc}") from None
    kind = arr.dtype.kind
    if kind == "c":
        raise TypeError(f"{name} must be real, got complex dtype {arr.dtype}")
    if kind not in "biuf":
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    if arr.ndim > 2:
        raise ValueError(f"{name} must be at most 2-D, got shape {arr.shape}")
    return np.atleast_2d(arr.astype(np.float64, copy=False))


def _scalar(x: ArrayLike, name: str) -> float:
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a real number, got dtype {arr.dtype}")
    if arr.size != 1:
        raise ValueError(f"{name} must be a scalar (or a 1x1 array), got shape {arr.shape}")
    return float(arr.reshape(-1)[0])


def _diag(d: Optional[Diagnostics]) -> Diagnostics:
    out = dict(d or {})
    e = out.get("eigenvalues")
    if isinstance(e, np.ndarray) and e.ndim == 2:
        out["eigenvalues"] = e[:, 0] + 1j * e[:, 1]
    return out


@overload
def solve_continuous_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    e: Optional[ArrayLike] = ...,
    s: Optional[ArrayLike] = ...,
    balanced: bool = ...,
    *,
    return_diagnostics: Literal[False] = ...,
) -> FloatArray: ...


@overload
def solve_continuous_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    e: Optional[ArrayLike] = ...,
    s: Optional[ArrayLike] = ...,
    balanced: bool = ...,
    *,
    return_diagnostics: Literal[True],
) -> Tuple[FloatArray, Diagnostics]: ...


def solve_continuous_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    e: Optional[ArrayLike] = None,
    s: Optional[ArrayLike] = None,
    balanced: bool = True,
    *,
    return_diagnostics: bool = False,
) -> Union[FloatArray, Tuple[FloatArray, Diagnostics]]:
    """Solves the continuous-time algebraic Riccati equation, with scipy's signature and meaning:

    ``A^T X + X A - (X B + S) R^-1 (B^T X + S^T) + Q = 0`` (``E^T X A + A^T X E - (E^T X B + S)
    R^-1 (B^T X E + S^T) + Q = 0`` with ``e``) for the stabilising ``X``.

    ``n <= 8`` uses the fixed-size Rust core solver (falling back to the faer solver if the core
    reports a numerical failure), larger ``n`` the faer solver. The returned ``X`` always has a
    relative residual ``<= 1e-10`` and a Hurwitz closed loop; otherwise a :class:`RiccatiError`
    subclass is raised (never a wrong ``X``). ``e`` and ``s`` are reduced to the standard form
    in numpy (``A <- E^-1 A``, ``B <- E^-1 B``; ``A <- A - B R^-1 S^T``, ``Q <- Q - S R^-1 S^T``).
    ``e`` must have a condition number at most 1e8 (else :class:`RiccatiError`, ``kind ==
    "EIllConditioned"``). ``balanced`` is accepted for compatibility: the solvers always balance
    (symplectically).
    With ``return_diagnostics=True`` also returns a dict (``solver``, ``residual``,
    ``min_eig_x``, ``max_re_closed_loop``, ``rcond_x1``, ``refinement_steps``, ``eigenvalues``
    of the closed loop, ``fallback_reason``).
    """
    del balanced
    am, bm, qm, rm = _mat(a, "a"), _mat(b, "b"), _mat(q, "q"), _mat(r, "r")
    em = None if e is None else _mat(e, "e")
    sm = None if s is None else _mat(s, "s")
    if em is not None or sm is not None:
        am, bm, qm, unscale = _reduce(am, bm, qm, rm, em, sm)
    x, d = _native.solve_lqr(am, bm, qm, rm, return_diagnostics)
    if em is not None or sm is not None:
        x = unscale(x)
    if return_diagnostics:
        return x, _diag(d)
    return x


#: Largest 2-norm condition number of ``E`` that is reduced to the standard form (``A <- E^-1 A``,
#: ``B <- E^-1 B``, ``X = E^-T Y E^-1``). The reduction perturbs the data by up to
#: ``cond(E) eps`` relative; at this limit that is 2e-8, the accuracy a returned ``X`` must at
#: least have, so a worse-conditioned ``E`` is refused (``RiccatiError``, ``kind``
#: ``"EIllConditioned"``) instead of being solved inaccurately.
_E_MAX_COND = 1e8


def _e_error(message: str) -> RiccatiError:
    err = RiccatiError(message)
    err.kind = "EIllConditioned"
    err.field = "e"
    return err


def _reduce(
    a: FloatArray,
    b: FloatArray,
    q: FloatArray,
    r: FloatArray,
    e: Optional[FloatArray],
    s: Optional[FloatArray],
) -> Tuple[FloatArray, FloatArray, FloatArray, Any]:
    """The standard form of a Riccati equation with a descriptor ``e`` and a cross term ``s``
    (the same reduction for the CARE and the DARE): ``A <- E^-1 A``, ``B <- E^-1 B``, then
    ``A <- A - B R^-1 S^T``, ``Q <- Q - S R^-1 S^T``; returns those and the map from the
    standard solution ``Y`` to ``X = E^-T Y E^-1``."""
    n = a.shape[0]
    if a.shape != (n, n):
        raise ValueError(f"a must be square, got shape {a.shape}")
    if b.shape[0] != n:
        raise ValueError(f"b must have shape ({n}, m), got {b.shape}")
    m = b.shape[1]
    if r.shape != (m, m):
        raise ValueError(f"r must have shape ({m}, {m}), got {r.shape}")
    einv: Optional[FloatArray] = None
    if e is not None:
        if e.shape != (n, n):
            raise ValueError(f"e must have shape ({n}, {n}), got {e.shape}")
        if not np.all(np.isfinite(e)):
            raise NonFiniteError("e contains NaN or infinity")
        cond = float(np.linalg.cond(e))
        if not cond <= _E_MAX_COND:
            raise _e_error(
                f"e is singular or ill-conditioned (condition number {cond:.3e} > "
                f"{_E_MAX_COND:.0e}): the reduction to the standard form would not be accurate"
            )
        einv = np.linalg.inv(e)
        a = einv @ a
        b = einv @ b
    if s is not None:
        if s.shape != (n, m):
            raise ValueError(f"s must have shape ({n}, {m}), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise NonFiniteError("s contains NaN or infinity")
        if not np.all(np.isfinite(r)):
            raise NonFiniteError("r contains NaN or infinity")
        try:
            rinv_st = np.linalg.solve(r, s.T)
        except np.linalg.LinAlgError:
            err = SingularRError("r is singular (not invertible)")
            err.kind = "SingularR"
            err.field = "r"
            raise err from None
        a = a - b @ rinv_st
        q = q - s @ rinv_st
        q = 0.5 * (q + q.T)

    def unscale(x: FloatArray) -> FloatArray:
        if einv is None:
            return x
        y: FloatArray = einv.T @ x @ einv
        return 0.5 * (y + y.T)

    return a, b, q, unscale


def _control_args(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: Optional[ArrayLike],
    s: Optional[ArrayLike],
    e: Optional[ArrayLike],
) -> Tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, Optional[FloatArray], Optional[FloatArray]
]:
    am, bm, qm = _mat(a, "a"), _mat(b, "b"), _mat(q, "q")
    rm = np.eye(bm.shape[1]) if r is None else _mat(r, "r")
    sm = None if s is None else _mat(s, "s")
    em = None if e is None else _mat(e, "e")
    return am, bm, qm, rm, sm, em


def _closed_loop(acl: FloatArray, e: Optional[FloatArray]) -> NDArray[np.complex128]:
    """The eigenvalues of ``acl`` (of the pencil ``(acl, E)``: those of ``E^-1 acl``, ``E``
    being well-conditioned, see ``_E_MAX_COND``)."""
    m = acl if e is None else np.linalg.solve(e, acl)
    ev: NDArray[np.complex128] = np.linalg.eigvals(m).astype(np.complex128)
    return ev


def care(
    A: ArrayLike,
    B: ArrayLike,
    Q: ArrayLike,
    R: Optional[ArrayLike] = None,
    S: Optional[ArrayLike] = None,
    E: Optional[ArrayLike] = None,
    stabilizing: bool = True,
) -> Tuple[FloatArray, NDArray[np.complex128], FloatArray]:
    """The continuous-time algebraic Riccati equation with python-control's signature and result:
    ``X, L, G = care(A, B, Q, R=None, S=None, E=None, stabilizing=True)`` solves

    ``A^T X E + E^T X A - (E^T X B + S) R^-1 (B^T X E + S^T) + Q = 0``

    (``E = I``, ``S = 0``, ``R = I`` by default) and returns the solution ``X``, the closed-loop
    eigenvalues ``L`` (of ``A - B G``; with ``E``, the generalised eigenvalues of the pencil
    ``(A - B G, E)``) and the gain ``G = R^-1 (B^T X E + S^T)`` (``u = -G x``).

    ``stabilizing=True`` returns the stabilising ``X`` (``L`` in the open left half plane), as
    :func:`solve_continuous_are` computes and verifies it. ``stabilizing=False`` returns the
    anti-stabilising ``X`` (``L`` in the open right half plane; what python-control returns
    with slycot): ``X = -Y`` with ``Y`` the verified stabilising solution of the standard-form
    equation with ``-A``, which exists when ``(-A, B)`` is stabilisable. ``E`` is reduced to
    the standard form when its condition number is at most 1e8; a worse ``E`` raises
    :class:`RiccatiError` (``kind == "EIllConditioned"``). Unlike python-control, no ``method``
    argument: there is one solver.

    >>> import numpy as np, imm_control as ic
    >>> X, L, G = ic.care([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2))
    >>> bool(np.allclose(G, [[1.0, np.sqrt(3)]]))
    True
    >>> bool(np.all(L.real < 0))
    True
    """
    am, bm, qm, rm, sm, em = _control_args(A, B, Q, R, S, E)
    if stabilizing:
        x = solve_continuous_are(am, bm, qm, rm, e=em, s=sm)
    else:
        ar, br, qr, unscale = _reduce(am, bm, qm, rm, em, sm)
        x = unscale(-_native.solve_lqr(-ar, br, qr, rm, False)[0])
    ex = x if em is None else x @ em
    g: FloatArray = np.linalg.solve(rm, bm.T @ ex + (0.0 if sm is None else sm.T))
    return x, _closed_loop(am - bm @ g, em), g


def lqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: Optional[ArrayLike] = None
) -> Tuple[FloatArray, FloatArray, NDArray[np.complex128]]:
    """The continuous-time LQR with python-control's convention: ``K, S, E = lqr(A, B, Q, R,
    N=None)`` minimises ``int x^T Q x + u^T R u + 2 x^T N u dt`` for ``dx/dt = A x + B u``
    and returns the gain ``K`` (``u = -K x``), the stabilising Riccati solution ``S`` and the
    closed-loop eigenvalues ``E`` of ``A - B K`` (:func:`care` with ``S = N``; state-space
    system objects are not accepted, pass the matrices).

    >>> import numpy as np, imm_control as ic
    >>> K, S, E = ic.lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), 1.0)
    >>> bool(np.allclose(K, [[1.0, np.sqrt(3)]]))
    True
    """
    x, ev, k = care(A, B, Q, R, S=N)
    return k, x, ev


def _dare_solution(
    a: FloatArray,
    b: FloatArray,
    q: FloatArray,
    r: FloatArray,
    e: Optional[FloatArray],
    s: Optional[FloatArray],
    return_diagnostics: bool,
) -> Tuple[FloatArray, Diagnostics]:
    if e is not None or s is not None:
        ar, br, qr, unscale = _reduce(a, b, q, r, e, s)
        x, d = _native.solve_dare(ar, br, qr, r, return_diagnostics)
        x = unscale(x)
    else:
        x, d = _native.solve_dare(a, b, q, r, return_diagnostics)
    return x, _diag(d)


@overload
def solve_discrete_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    e: Optional[ArrayLike] = ...,
    s: Optional[ArrayLike] = ...,
    balanced: bool = ...,
    *,
    return_diagnostics: Literal[False] = ...,
) -> FloatArray: ...


@overload
def solve_discrete_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    e: Optional[ArrayLike] = ...,
    s: Optional[ArrayLike] = ...,
    balanced: bool = ...,
    *,
    return_diagnostics: Literal[True],
) -> Tuple[FloatArray, Diagnostics]: ...


def solve_discrete_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    e: Optional[ArrayLike] = None,
    s: Optional[ArrayLike] = None,
    balanced: bool = True,
    *,
    return_diagnostics: bool = False,
) -> Union[FloatArray, Tuple[FloatArray, Diagnostics]]:
    """Solves the discrete-time algebraic Riccati equation, with scipy's signature and meaning:

    ``A^T X A - X - (A^T X B + S) (R + B^T X B)^-1 (B^T X A + S^T) + Q = 0`` (``E^T X E`` in
    place of ``X`` with ``e``) for the stabilising ``X`` (all eigenvalues of the closed loop
    ``A - B K``, ``K = (R + B^T X B)^-1 (B^T X A + S^T)``, inside the unit circle).

    The Rust solver (``imm_riccati::solve_dare``): for ``n <= 8`` the fixed-size doubling solver
    of the core, falling back to the faer doubling solver on a refusal or a failed
    verification, larger ``n`` the faer one; both candidates are refined by Newton (Hewer)
    steps. The returned ``X`` always has a relative residual ``<= 1e-10`` and a closed-loop
    spectral radius ``< 1``; otherwise a :class:`RiccatiError` subclass is raised (never a wrong
    ``X``). ``R`` must be invertible (:class:`SingularRError` otherwise; scipy's extended pencil
    also handles a singular ``R``). ``e`` (condition number at most 1e8, else
    :class:`RiccatiError` with ``kind == "EIllConditioned"``) and ``s`` are reduced to the
    standard form in numpy as for :func:`solve_continuous_are`. ``balanced`` is accepted for
    compatibility and ignored: the doubling iterates on the matrices themselves (no pencil to
    balance), and the Newton refinement and the residual check decide the accuracy. With
    ``return_diagnostics=True`` also returns a dict (``solver``, ``residual``,
    ``spectral_radius``, ``refinement_steps``, ``eigenvalues`` of the closed loop,
    ``fallback_reason``).

    >>> import numpy as np, imm_control as ic
    >>> x = ic.solve_discrete_are([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 2.0], [2.0, 4.0]], 1.0)
    >>> bool(np.allclose(x, [[1.0, 2.0], [2.0, 2.0 + np.sqrt(5)]]))
    True
    """
    del balanced
    am, bm, qm, rm = _mat(a, "a"), _mat(b, "b"), _mat(q, "q"), _mat(r, "r")
    em = None if e is None else _mat(e, "e")
    sm = None if s is None else _mat(s, "s")
    x, d = _dare_solution(am, bm, qm, rm, em, sm, return_diagnostics)
    if return_diagnostics:
        return x, d
    return x


def dare(
    A: ArrayLike,
    B: ArrayLike,
    Q: ArrayLike,
    R: Optional[ArrayLike] = None,
    S: Optional[ArrayLike] = None,
    E: Optional[ArrayLike] = None,
    stabilizing: bool = True,
) -> Tuple[FloatArray, NDArray[np.complex128], FloatArray]:
    """The discrete-time algebraic Riccati equation with python-control's signature and result:
    ``X, L, G = dare(A, B, Q, R=None, S=None, E=None, stabilizing=True)`` solves

    ``A^T X A - E^T X E - (A^T X B + S) (B^T X B + R)^-1 (B^T X A + S^T) + Q = 0``

    (``E = I``, ``S = 0``, ``R = I`` by default) with :func:`solve_discrete_are` and returns
    the stabilising ``X``, the closed-loop eigenvalues ``L`` (of ``A - B G``; with ``E``, of the
    pencil ``(A - B G, E)``) and the gain ``G = (B^T X B + R)^-1 (B^T X A + S^T)``.
    ``stabilizing=False`` (python-control returns the anti-stabilising solution with slycot)
    raises ``NotImplementedError``: no solver for it here.

    >>> import numpy as np, imm_control as ic
    >>> X, L, G = ic.dare([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 2.0], [2.0, 4.0]])
    >>> bool(np.all(np.abs(L) < 1))
    True
    """
    if not stabilizing:
        raise NotImplementedError(
            "dare(stabilizing=False): the anti-stabilising DARE solution is not implemented "
            "(only the stabilising one is computed and verified)"
        )
    am, bm, qm, rm, sm, em = _control_args(A, B, Q, R, S, E)
    x, _ = _dare_solution(am, bm, qm, rm, em, sm, False)
    rhs = bm.T @ x @ am + (0.0 if sm is None else sm.T)
    g: FloatArray = np.linalg.solve(bm.T @ x @ bm + rm, rhs)
    return x, _closed_loop(am - bm @ g, em), g


def dlqr(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: Optional[ArrayLike] = None
) -> Tuple[FloatArray, FloatArray, NDArray[np.complex128]]:
    """The discrete-time LQR with python-control's convention: ``K, S, E = dlqr(A, B, Q, R,
    N=None)`` minimises ``sum x^T Q x + u^T R u + 2 x^T N u`` for ``x[k+1] = A x[k] + B u[k]``
    and returns the gain ``K`` (``u = -K x``), the stabilising DARE solution ``S`` and the
    closed-loop eigenvalues ``E`` of ``A - B K`` (:func:`dare` with ``S = N``; matrices only,
    no system objects).

    >>> import numpy as np, imm_control as ic
    >>> K, S, E = ic.dlqr([[1.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> bool(np.isclose(S[0, 0], (1 + np.sqrt(5)) / 2))
    True
    """
    x, ev, k = dare(A, B, Q, R, S=N)
    return k, x, ev


def _hinf_args(
    a: ArrayLike, b: ArrayLike, q: ArrayLike, n: Optional[ArrayLike]
) -> Tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    am, bm, qm = _mat(a, "a"), _mat(b, "b"), _mat(q, "q")
    nm = np.eye(am.shape[0]) if n is None else _mat(n, "n")
    return am, bm, qm, nm


def solve_hinf_are(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    rho: float,
    n: Optional[ArrayLike] = None,
    return_diagnostics: bool = False,
) -> Union[FloatArray, Tuple[FloatArray, Diagnostics]]:
    """The paper's eq. (25): the stabilising ``X >= 0`` of

    ``A^T X + X A - X ((2/r) B B^T - rho^-2 N N^T) X + Q = 0``

    (``r`` a positive scalar, ``N`` the identity by default). Equivalent to scipy's
    ``solve_continuous_are(A, [B, N], Q, diag(r/2 I, -rho^2 I))``. Raises
    :class:`NotPositiveDefiniteError` (or another :class:`RiccatiError`) when ``rho`` is at or
    below ``rho*``."""
    am, bm, qm, nm = _hinf_args(a, b, q, n)
    x, d = _native.solve_hinf(
        am, bm, qm, _scalar(r, "r"), _scalar(rho, "rho"), nm, return_diagnostics
    )
    if return_diagnostics:
        return x, _diag(d)
    return x


def min_rho(
    a: ArrayLike,
    b: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    n: Optional[ArrayLike] = None,
    rtol: float = 1e-6,
    return_bracket: bool = False,
    return_diagnostics: bool = False,
) -> Any:
    """The minimal attenuation level ``rho*`` of eq. (25), by bracketing and bisection to
    relative width ``rtol``: returns the smallest feasible ``rho`` found (``hi``, for which
    :func:`solve_hinf_are` succeeds). With ``return_bracket`` returns ``(hi, (lo, hi))``; with
    ``return_diagnostics`` a dict (``rho``, ``lo``, ``hi`` and the diagnostics of the solve at
    ``hi``) is appended to the result tuple."""
    am, bm, qm, nm = _hinf_args(a, b, q, n)
    rr = _scalar(r, "r")
    lo, hi = _native.min_rho(am, bm, qm, rr, nm, float(rtol))
    out: List[Any] = [hi]
    if return_bracket:
        out.append((lo, hi))
    if return_diagnostics:
        _, d = _native.solve_hinf(am, bm, qm, rr, hi, nm, True)
        diag = _diag(d)
        diag.update(rho=hi, lo=lo, hi=hi)
        out.append(diag)
    return out[0] if len(out) == 1 else tuple(out)


# --------------------------------------------------------------------------- scenarios


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"scenario value of type {type(o).__name__} is not supported")


def _source(scenario: ScenarioLike) -> Tuple[str, str, str]:
    """``(kind, source, default name)`` for the native functions."""
    if isinstance(scenario, (str, os.PathLike)):
        p = os.fspath(scenario)
        return "path", p, os.path.splitext(os.path.basename(p))[0]
    if isinstance(scenario, Mapping):
        try:
            text = json.dumps(dict(scenario), default=_json_default, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"<dict>: {exc}") from None
        name = scenario.get("name", "scenario")
        return "json", text, name if isinstance(name, str) else "scenario"
    raise TypeError(
        f"scenario must be a path or a dict of scenario-file fields, got {type(scenario).__name__}"
    )


def load_scenario(path: Union[str, "os.PathLike[str]"]) -> Dict[str, Any]:
    """Reads and validates a scenario file (TOML); returns its fields as a dict (the form
    :func:`simulate` and :func:`sweep` also accept). Raises :class:`ScenarioError` naming the
    file and the field."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    out: Dict[str, Any] = json.loads(_native.load_scenario_json(os.fspath(path)))
    return out


@dataclass(frozen=True)
class SimulationResult:
    """One closed-loop run, sampled at the control ticks (SI units: rad/s, Pa, m, m/s, V)."""

    name: str
    description: str
    #: Tick times, shape (T,).
    t: FloatArray
    #: True plant state, shape (T, 4).
    x: FloatArray
    #: Measured state (with sensor noise), shape (T, 4).
    x_meas: FloatArray
    #: Reference state x_d, shape (T, 4).
    x_ref: FloatArray
    #: Applied command, shape (T,).
    u: FloatArray
    #: Feedforward u_d, shape (T,).
    u_ff: FloatArray
    #: Command before saturation, shape (T,).
    u_unsat: FloatArray
    #: Clipped to the drive limits, shape (T,), bool.
    saturated: NDArray[np.bool_]
    #: Feedback gain K (physical units), shape (T, 4).
    gain: FloatArray
    #: Controller status word per tick (``solved``, ``refined``, ...), shape (T,).
    status: NDArray[np.str_]
    #: Relative residual of each tick's Riccati solution (NaN when none ran), shape (T,).
    riccati_residual: FloatArray
    #: Smallest eigenvalue of each tick's solution H (NaN when none ran), shape (T,).
    riccati_min_eig: FloatArray
    #: Plant load force, shape (T,).
    load_force: FloatArray
    #: The estimating design's load estimate beyond its model's FL [N] (NaN for the paper's
    #: design), shape (T,).
    load_estimate: FloatArray
    #: The ``robust`` design's estimate of the moving mass [kg] (NaN for the other designs and
    #: without the mass estimate), shape (T,).
    mass_estimate: FloatArray
    #: Design-point gain, shape (4,).
    design_gain: FloatArray
    #: The metrics, with the keys and values of ``imm-sim run --json``.
    metrics: Dict[str, Any] = field(default_factory=dict)
    #: Injection-cycle phase per tick (``fill``, ``hold``, ``done``; ``none`` without
    #: ``[cycle]``), shape (T,).
    phase: NDArray[np.str_] = field(default_factory=lambda: np.empty(0, dtype=np.str_))
    #: The cycle controller's stage index (velocity stage in fill, pressure stage in hold; 0
    #: without ``[cycle]``), shape (T,).
    stage: NDArray[np.uint8] = field(default_factory=lambda: np.empty(0, dtype=np.uint8))
    #: Stroke clock: the profile's own time [s] (NaN outside the fill), shape (T,).
    tau: FloatArray = field(default_factory=lambda: np.empty(0))
    #: Plant melt pressure ahead of the screw [Pa] (NaN without ``[cycle]``), shape (T,).
    p_m: FloatArray = field(default_factory=lambda: np.empty(0))
    #: Plant melt volume in the cavity [m^3] (NaN without ``[cycle]``), shape (T,).
    v_f: FloatArray = field(default_factory=lambda: np.empty(0))
    #: Plant cavity pressure [Pa] (NaN without ``[cycle]``), shape (T,).
    p_c: FloatArray = field(default_factory=lambda: np.empty(0))
    #: Holding-pressure reference of x2 [Pa] (NaN in the fill), shape (T,).
    hold_reference: FloatArray = field(default_factory=lambda: np.empty(0))
    #: The controller's model of the melt pressure [Pa] (NaN without ``[cycle]``), shape (T,).
    p_m_model: FloatArray = field(default_factory=lambda: np.empty(0))
    #: Fill ticks on which the pressure limit was active, shape (T,), bool.
    pressure_limited: NDArray[np.bool_] = field(default_factory=lambda: np.empty(0, dtype=bool))
    #: The injection-cycle metrics, the cycle keys of ``imm-sim run --json``
    #: (``phase_times``, ``switchover_position``, ``fill_velocity_rmse``, ``peak_pressure``,
    #: ``hold_pressure_rmse``, ``hold_pressure_overshoot``, ...; docs/cli.md); empty without
    #: ``[cycle]``.
    cycle: Dict[str, Any] = field(default_factory=dict)
    #: The MCAP log written, if any.
    mcap_path: Optional[str] = None


def simulate(
    scenario: ScenarioLike, write_mcap: Optional[Union[str, "os.PathLike[str]"]] = None
) -> SimulationResult:
    """Runs a scenario (a TOML file path, or a dict with the scenario-file fields) in the Rust
    closed-loop simulator, with the GIL released. ``write_mcap`` writes the MCAP log there."""
    kind, source, name = _source(scenario)
    mcap = None if write_mcap is None else os.fspath(write_mcap)
    d = _native.simulate(kind, source, name, mcap)
    return SimulationResult(
        name=d["name"],
        description=d["description"],
        t=d["t"],
        x=d["x"],
        x_meas=d["x_meas"],
        x_ref=d["x_ref"],
        u=d["u"],
        u_ff=d["u_ff"],
        u_unsat=d["u_unsat"],
        saturated=np.asarray(d["saturated"], dtype=bool),
        gain=d["gain"],
        status=np.asarray(d["status"], dtype=np.str_),
        riccati_residual=d["riccati_residual"],
        riccati_min_eig=d["riccati_min_eig"],
        load_force=d["load_force"],
        load_estimate=d["load_estimate"],
        mass_estimate=d["mass_estimate"],
        design_gain=d["design_gain"],
        metrics=json.loads(d["metrics_json"]),
        phase=np.asarray(d["phase"], dtype=np.str_),
        stage=np.asarray(d["stage"], dtype=np.uint8),
        tau=d["tau"],
        p_m=d["p_m"],
        v_f=d["v_f"],
        p_c=d["p_c"],
        hold_reference=d["hold_reference"],
        p_m_model=d["p_m_model"],
        pressure_limited=np.asarray(d["pressure_limited"], dtype=bool),
        cycle=json.loads(d["cycle_json"]) or {},
        mcap_path=mcap,
    )


@dataclass(frozen=True)
class SweepResult:
    """A Monte Carlo sweep of samples ``first_index .. first_index + samples``: the drawn
    values and every sample's metrics, and the samples that failed or ran degraded."""

    samples: int
    seed: int
    #: Global index of the first sample (row ``j`` is sample ``first_index + j``).
    first_index: int
    #: The varied parameter names, in order.
    names: Tuple[str, ...]
    #: Drawn values, shape (samples, len(names)).
    values: FloatArray
    #: Per-sample metrics (the keys of :data:`METRIC_KEYS`): ``rmse``, ``max_abs_error``,
    #: ``iae`` of shape (samples, 4), the others of shape (samples,). A failed sample's row is
    #: NaN in the float metrics and -1 in the integer ones (``ticks``, ``riccati_failures``);
    #: :attr:`ok` marks the samples that ran.
    metrics: Dict[str, NDArray[Any]]
    #: ``{"mean", "p95", "worst"}`` per metric over the samples that ran (a list of four for
    #: per-state metrics), as ``imm-sim sweep --json``.
    summary: Dict[str, Any]
    #: True where the sample ran, shape (samples,).
    ok: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    #: The samples whose configuration was rejected: ``{"index", "params": {name: value},
    #: "error"}`` (the sweep went on).
    failed: List[Dict[str, Any]] = field(default_factory=list)
    #: The samples that ran degraded (Riccati fallbacks, a non-finite metric, a command
    #: outside the drive limits): ``{"index", "params", "degradations"}``.
    degraded: List[Dict[str, Any]] = field(default_factory=list)
    #: ``"ok"``, ``"degraded"`` (a sample failed or is degraded) or ``"failed"`` (none ran):
    #: the meaning of ``imm-sim sweep``'s exit code 0, 3 or 4.
    status: str = "ok"
    #: Injection cycles only (``None`` otherwise): every sample's cycle metrics as ``imm-sim
    #: run --json`` writes them (``fill_velocity_rmse`` [m/s], ``switchover_position`` [m],
    #: ``peak_pressure`` [Pa], ``hold_pressure_rmse`` [Pa], ...), ``None`` for a failed sample.
    #: Their statistics are ``summary["cycle"]``.
    cycle_runs: Optional[List[Optional[Dict[str, Any]]]] = None

    @property
    def indices(self) -> NDArray[np.uint64]:
        """Global sample indices, shape (samples,)."""
        return np.arange(self.samples, dtype=np.uint64) + np.uint64(self.first_index)


_INT_METRICS = ("ticks", "riccati_failures")
_U64_MAX = 2**64 - 1


def _int_arg(value: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    v = int(value)
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def sweep(
    scenario: ScenarioLike,
    vary: Mapping[str, Tuple[float, float]],
    samples: int = 100,
    seed: int = 0,
    first_index: int = 0,
    threads: Optional[int] = None,
) -> SweepResult:
    """Monte Carlo over uniform ranges ``vary = {"mt": (40, 80), "model.kv": (90, 110)}`` (plant
    parameters; prefix ``model.`` for the controller's model; on an injection cycle also
    ``process.NAME`` and ``model_process.NAME``, NAME one of ``a_s v_s0 beta_m v_c r0 r1
    knee``, for the simulated and the modelled melt and cavity): samples ``first_index ..
    first_index + samples`` run in parallel in Rust, on a thread pool of their own of
    ``threads`` threads (``None``: every core), with the GIL released.

    Sample ``i`` draws its values from ChaCha8 keyed by ``seed`` on stream ``i``, so its values
    and metrics depend on ``(seed, i)`` only: chunks of one sweep, run with the same ``seed``
    and consecutive ``first_index`` offsets (on any machine, with any ``threads``),
    concatenate to the sweep run in one piece. A sample whose configuration is rejected is
    listed in :attr:`SweepResult.failed` and the sweep goes on."""
    if not isinstance(vary, Mapping) or not vary:
        raise TypeError("vary must be a non-empty dict {name: (lo, hi)}")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)):
        raise TypeError(f"samples must be an int, got {type(samples).__name__}")
    if samples < 1:
        raise SweepError("samples must be >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TypeError("seed must be a non-negative int")
    first = _int_arg(first_index, "first_index", 0, _U64_MAX)
    n_threads = None if threads is None else _int_arg(threads, "threads", 1, 1 << 16)
    names: List[str] = []
    lo: List[float] = []
    hi: List[float] = []
    for k, v in vary.items():
        if not isinstance(k, str):
            raise TypeError(f"vary keys must be parameter names (str), got {k!r}")
        try:
            a, b = v
            lo_v, hi_v = float(a), float(b)
        except (TypeError, ValueError):
            raise TypeError(f"vary[{k!r}] must be a pair (lo, hi) of real numbers") from None
        names.append(k)
        lo.append(lo_v)
        hi.append(hi_v)
    kind, source, name = _source(scenario)
    text = _native.sweep(
        kind, source, name, names, lo, hi, int(samples), int(seed), first, n_threads
    )
    raw = json.loads(text)
    n = int(raw.pop("samples"))
    runs: List[Optional[Dict[str, Any]]] = raw.pop("runs")
    values = np.asarray(raw.pop("values"), dtype=np.float64).reshape(n, len(names))
    ok = np.asarray([r is not None for r in runs], dtype=bool)
    metrics: Dict[str, NDArray[Any]] = {}
    for key in METRIC_KEYS:
        if key in _INT_METRICS:
            metrics[key] = np.asarray([-1 if r is None else r[key] for r in runs], dtype=np.int64)
        else:
            shape = next((np.shape(r[key]) for r in runs if r is not None), ())
            # serde writes NaN and infinity as null, which float64 reads back as NaN
            metrics[key] = np.asarray(
                [np.full(shape, np.nan) if r is None else r[key] for r in runs], dtype=np.float64
            )
    failed = raw.pop("failed")
    degraded = raw.pop("degraded")
    status = str(raw.pop("status"))
    cycle_runs: Optional[List[Optional[Dict[str, Any]]]] = raw.pop("cycle_runs", None)
    for key in ("schema_version", "names", "lo", "hi", "completed"):
        raw.pop(key, None)
    return SweepResult(
        samples=n,
        seed=int(raw.pop("seed")),
        first_index=int(raw.pop("first_index")),
        names=tuple(names),
        values=values,
        metrics=metrics,
        summary=raw,
        ok=ok,
        failed=failed,
        degraded=degraded,
        status=status,
        cycle_runs=cycle_runs,
    )


@dataclass(frozen=True)
class RobustnessReport:
    """The paper's design, the estimating LQR (``robust_lqr``: Kalman filter of state and load,
    ZOH gain) and the constrained tracker (``robust``: MPC at the drive's limits on the
    extended observer) side by side on load and mass mismatch, load steps and ramps, entrained
    air, sensor noise, missing sensors, ts = 1 ms and a pressure limit: the report of
    ``imm-sim robustness``."""

    #: One dict per case: ``case``, ``description``, ``ts`` [s], ``target_velocity_rmse``
    #: [m/s] (or None), ``p_max`` and ``pressure_max``, and ``paper`` / ``robust_lqr`` /
    #: ``robust`` with ``metrics`` (the keys of ``imm-sim run --json``) or ``error``.
    rows: List[Dict[str, Any]]
    #: ZOH margins of both designs at 0.5 ms and 1 ms: spectral radii, gain intervals, the
    #: Kalman filter's error radius.
    margins: List[Dict[str, Any]]
    #: Largest ZOH period [s] at which the paper's design-point gain is stable.
    paper_max_stable_period: Optional[float]
    #: The formatted tables, as ``imm-sim robustness`` prints them.
    text: str

    def velocity_rmse(self, case: str, design: str = "robust") -> float:
        """Velocity RMSE [m/s] of ``design`` (``"robust"``, ``"robust_lqr"`` or ``"paper"``) on ``case``
        (a shipped scenario name such as ``"robust_noise"``)."""
        for row in self.rows:
            if row["case"] == case:
                m = row[design]["metrics"]
                if m is None:
                    raise ImmError(f"{case}: the {design} design was refused: {row[design]['error']}")
                return float(m["rmse"][3])
        raise KeyError(case)


def robustness_report() -> RobustnessReport:
    """Runs the robustness report (the three designs on every case, in parallel, GIL released)."""
    text_json, text = _native.robustness_report()
    d = json.loads(text_json)
    return RobustnessReport(
        rows=d["rows"],
        margins=d["margins"],
        paper_max_stable_period=d["paper_max_stable_period"],
        text=text,
    )


def recover_log(
    path: Union[str, "os.PathLike[str]"], out: Optional[Union[str, "os.PathLike[str]"]] = None
) -> Dict[str, Any]:
    """Rebuilds a finished, indexed MCAP log from the ``<name>.partial`` file a killed run left.

    Keeps the schemas, channels and metadata of the original and every message up to the last
    intact chunk, and writes them with a summary and an index to ``out`` (default: ``path``
    without ``.partial``; a ``ValueError`` if ``path`` does not end in ``.partial`` and ``out``
    is not given). Returns the report as a dict: ``messages``, ``messages_per_channel``,
    ``chunks``, ``first_log_time_ns`` and ``last_log_time_ns`` [ns], ``bytes_kept``,
    ``input_bytes`` and ``output_bytes`` [bytes], and ``stop``: why reading stopped, a dict
    whose ``kind`` is for example ``"no_summary"`` (a killed run's log: everything up to its
    last flush), ``"finished"`` (a complete log) or ``"truncated_record"`` (a file cut inside a
    record, with its ``offset``). Raises :class:`McapError` if the file is not an MCAP log or cannot be
    written. The same as ``imm-sim recover PATH [-o OUT] --json``.
    """
    text = _native.recover_log(os.fspath(path), None if out is None else os.fspath(out))
    report: Dict[str, Any] = json.loads(text)
    return report
