"""python-control's care/lqr/dare/dlqr and scipy's solve_discrete_are: results, conventions and
refusals of the imm_control versions, against the originals on seeded random systems."""

from __future__ import annotations

import doctest
from typing import Any, Dict, List, Tuple

import control
import numpy as np
import pytest
import scipy.linalg as sl
from numpy.typing import NDArray

import imm_control as ic
from conftest import random_system

Arr = NDArray[np.float64]

#: Agreement with scipy / python-control on the random problems (relative Frobenius norm): the
#: random DAREs below have a closed-loop spectral radius at most about 0.9 and condition numbers
#: below 1e4, so two backward-stable solvers agree to about 1e-12 (measured worst: 9.4e-12 over
#: n = 1..20); 1e-9 is the CARE tests' figure (test_riccati.SCIPY_RTOL), kept for both.
SCIPY_RTOL = 1e-9

#: Agreement of closed-loop eigenvalues (sorted): they are eigenvalues of A - B G with G known
#: to about SCIPY_RTOL, and a simple eigenvalue moves by at most its condition number times that.
EIG_ATOL = 1e-7

SEEDS_PER_N = 4  # 20 sizes x 4 = 80 random DAREs


def random_dare(rng: np.random.Generator, n: int, m: int) -> Tuple[Arr, Arr, Arr, Arr]:
    """A random stabilisable, detectable DARE: A scaled to a spectral radius in [0.5, 1.3]
    (some unstable modes, none far outside the unit circle), generic B (controllable), Q > 0,
    R > 0."""
    a, b, q, r = random_system(rng, n, m)
    a = a * (0.5 + 0.8 * rng.random()) / np.max(np.abs(np.linalg.eigvals(a)))
    return a, b, q, r


def dare_residual(a: Arr, b: Arr, q: Arr, r: Arr, x: Arr) -> float:
    atxa = a.T @ x @ a
    k = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    res = atxa - x - (a.T @ x @ b) @ k + q
    return float(np.linalg.norm(res) / (np.linalg.norm(q) + np.linalg.norm(x) + np.linalg.norm(atxa)))


def rel(x: Arr, y: Arr) -> float:
    return float(np.linalg.norm(x - y) / np.linalg.norm(y))


def same_eigs(e1: Any, e2: Any) -> bool:
    """The same multiset of eigenvalues within EIG_ATOL (relative to the largest modulus), by
    greedy nearest matching (sorting is unstable for conjugate pairs and near-ties)."""
    a = list(np.asarray(e1, dtype=np.complex128).ravel())
    b = list(np.asarray(e2, dtype=np.complex128).ravel())
    if len(a) != len(b):
        return False
    scale = max(1.0, max(abs(z) for z in a))
    for z in a:
        j = int(np.argmin([abs(z - w) for w in b]))
        if abs(z - b[j]) > EIG_ATOL * scale:
            return False
        b.pop(j)
    return True


def _cases() -> List[Any]:
    return [pytest.param(n, k, id=f"n{n}-{k}") for n in range(1, 21) for k in range(SEEDS_PER_N)]


@pytest.mark.parametrize("n,k", _cases())
def test_solve_discrete_are_agrees_with_scipy(n: int, k: int) -> None:
    rng = np.random.default_rng(5000 + 100 * n + k)
    m = 1 + k % 3
    a, b, q, r = random_dare(rng, n, m)
    x, d = ic.solve_discrete_are(a, b, q, r, return_diagnostics=True)
    xs = sl.solve_discrete_are(a, b, q, r)
    assert x.dtype == np.float64 and x.shape == (n, n)
    assert rel(x, xs) <= SCIPY_RTOL
    assert d["residual"] <= 1e-10 and dare_residual(a, b, q, r, x) <= 1e-10
    assert d["spectral_radius"] < 1.0
    kk = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    assert np.max(np.abs(np.linalg.eigvals(a - b @ kk))) < 1.0
    if n <= 8 and m <= n and d["fallback_reason"] is None:
        assert d["solver"] == "fixed"
    if n > 8:
        assert d["solver"] == "faer"


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 9, 12, 16, 20])
def test_dare_and_dlqr_match_control(n: int) -> None:
    rng = np.random.default_rng(900 + n)
    a, b, q, r = random_dare(rng, n, 2)
    x, ev, g = ic.dare(a, b, q, r)
    xc, evc, gc = control.dare(a, b, q, r)
    assert x.shape == (n, n) and ev.shape == (n,) and g.shape == (2, n)
    assert rel(x, xc) <= SCIPY_RTOL and rel(g, gc) <= SCIPY_RTOL
    assert same_eigs(ev, evc)
    kd, sd, ed = ic.dlqr(a, b, q, r)
    kc, sc, ec = control.dlqr(a, b, q, r)
    assert kd.shape == (2, n) and sd.shape == (n, n)
    assert rel(kd, kc) <= SCIPY_RTOL and rel(sd, sc) <= SCIPY_RTOL and same_eigs(ed, ec)
    # with a cross term
    nn = 0.05 * rng.standard_normal((n, 2))
    kd, sd, ed = ic.dlqr(a, b, q, r, nn)
    kc, sc, ec = control.dlqr(a, b, q, r, nn)
    assert rel(kd, kc) <= SCIPY_RTOL and rel(sd, sc) <= SCIPY_RTOL and same_eigs(ed, ec)


@pytest.mark.parametrize("n", [2, 4, 10])
def test_dare_s_and_e_like_control_and_scipy(n: int) -> None:
    rng = np.random.default_rng(70 + n)
    a, b, q, r = random_dare(rng, n, 2)
    # E near I (E^-1 A keeps A's spectral radius near its range) and a small cross term
    e = np.eye(n) + 0.02 * rng.standard_normal((n, n))
    s = 0.05 * rng.standard_normal((n, 2))
    cases: List[Dict[str, Any]] = [{"e": e}, {"s": s}, {"e": e, "s": s}]
    for kw in cases:
        ee, ss = kw.get("e", np.eye(n)), kw.get("s", np.zeros((n, 2)))

        def resid(x: Arr) -> float:
            t = a.T @ x @ b + ss
            res = a.T @ x @ a - ee.T @ x @ ee - t @ np.linalg.solve(r + b.T @ x @ b, t.T) + q
            return float(np.linalg.norm(res) / (np.linalg.norm(q) + np.linalg.norm(a.T @ x @ a)))

        x = ic.solve_discrete_are(a, b, q, r, **kw)
        xs = sl.solve_discrete_are(a, b, q, r, **kw)
        assert resid(x) <= 1e-12, kw
        if rel(x, xs) > SCIPY_RTOL:
            # scipy's descriptor solve is off on some instances (seed 74, e only: a residual of
            # 3.9e-2); then it must be scipy's residual that is large, not ours.
            assert resid(xs) > 1e4 * resid(x), (kw, rel(x, xs), resid(x), resid(xs))
            continue
        xd, ev, g = ic.dare(a, b, q, r, S=kw.get("s"), E=kw.get("e"))
        xc, evc, gc = control.dare(a, b, q, r, S=kw.get("s"), E=kw.get("e"))
        assert rel(xd, xc) <= SCIPY_RTOL and rel(g, gc) <= SCIPY_RTOL, kw
        assert same_eigs(ev, evc), kw
        assert np.all(np.abs(ev) < 1.0)


@pytest.mark.parametrize("n", [1, 3, 8, 12])
def test_care_and_lqr_match_control(n: int) -> None:
    rng = np.random.default_rng(300 + n)
    a, b, q, r = random_system(rng, n, 2)
    x, ev, g = ic.care(a, b, q, r)
    xc, evc, gc = control.care(a, b, q, r)
    assert x.shape == (n, n) and ev.shape == (n,) and g.shape == (2, n)
    assert rel(x, xc) <= SCIPY_RTOL and rel(g, gc) <= SCIPY_RTOL and same_eigs(ev, evc)
    k, s, e = ic.lqr(a, b, q, r)
    kc, sc, ec = control.lqr(a, b, q, r)
    assert rel(k, kc) <= SCIPY_RTOL and rel(s, sc) <= SCIPY_RTOL and same_eigs(e, ec)
    nn = 0.1 * rng.standard_normal((n, 2))
    k, s, e = ic.lqr(a, b, q, r, nn)
    kc, sc, ec = control.lqr(a, b, q, r, nn)
    assert rel(k, kc) <= SCIPY_RTOL and rel(s, sc) <= SCIPY_RTOL and same_eigs(e, ec)
    # default R = I
    x1, _, g1 = ic.care(a, b, q)
    xc1, _, gc1 = control.care(a, b, q)
    assert rel(x1, xc1) <= SCIPY_RTOL and rel(g1, gc1) <= SCIPY_RTOL


@pytest.mark.parametrize("n", [3, 10])
def test_care_s_and_e_like_control(n: int) -> None:
    rng = np.random.default_rng(40 + n)
    a, b, q, r = random_system(rng, n, 2)
    e = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    s = 0.1 * rng.standard_normal((n, 2))
    cases: List[Dict[str, Any]] = [{"E": e}, {"S": s}, {"E": e, "S": s}]
    for kw in cases:
        x, ev, g = ic.care(a, b, q, r, **kw)
        xc, evc, gc = control.care(a, b, q, r, **kw)
        assert rel(x, xc) <= SCIPY_RTOL and rel(g, gc) <= SCIPY_RTOL, kw
        assert same_eigs(ev, evc), kw
        assert np.all(ev.real < 0)


@pytest.mark.parametrize("n", [2, 5, 10])
def test_care_anti_stabilising(n: int) -> None:
    rng = np.random.default_rng(20 + n)
    a, b, q, r = random_system(rng, n, 2)
    e = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    s = 0.1 * rng.standard_normal((n, 2))
    cases: List[Dict[str, Any]] = [{}, {"S": s, "E": e}]
    for kw in cases:
        x, ev, g = ic.care(a, b, q, r, stabilizing=False, **kw)
        ee = kw.get("E", np.eye(n))
        ss = kw.get("S", np.zeros((n, 2)))
        res = a.T @ x @ ee + ee.T @ x @ a - (ee.T @ x @ b + ss) @ np.linalg.solve(r, b.T @ x @ ee + ss.T) + q
        assert np.linalg.norm(res) <= 1e-9 * (np.linalg.norm(q) + np.linalg.norm(a) * np.linalg.norm(x))
        assert np.all(ev.real > 0)
        assert np.allclose(g, np.linalg.solve(r, b.T @ x @ ee + ss.T))
        # the stabilising one differs
        xs, evs, _ = ic.care(a, b, q, r, **kw)
        assert np.all(evs.real < 0) and not np.allclose(x, xs)


def test_dare_stabilizing_false_is_refused() -> None:
    a, b, q, r = random_dare(np.random.default_rng(1), 3, 1)
    with pytest.raises(NotImplementedError, match="anti-stabilising"):
        ic.dare(a, b, q, r, stabilizing=False)


def test_ill_conditioned_e_is_refused() -> None:
    a, b, q, r = random_dare(np.random.default_rng(2), 3, 1)
    e = np.diag([1.0, 1.0, 1e-10])
    for f in (
        lambda: ic.solve_discrete_are(a, b, q, r, e=e),
        lambda: ic.dare(a, b, q, r, E=e),
        lambda: ic.care(a, b, q, r, E=e),
        lambda: ic.solve_continuous_are(a, b, q, r, e=e),
    ):
        with pytest.raises(ic.RiccatiError, match="ill-conditioned") as info:
            f()
        assert info.value.kind == "EIllConditioned" and info.value.field == "e"


def test_dare_refusals_are_named() -> None:
    # an unstable mode that B cannot reach: no stabilising solution
    a = np.diag([2.0, 0.5])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(ic.RiccatiError):
        ic.solve_discrete_are(a, b, np.eye(2), np.eye(1))
    # singular R
    with pytest.raises(ic.SingularRError):
        ic.solve_discrete_are(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)))
    # shapes
    with pytest.raises(ValueError):
        ic.solve_discrete_are(np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1))
    with pytest.raises(ic.NotSymmetricError):
        ic.solve_discrete_are(np.eye(2) * 0.5, np.ones((2, 1)), np.array([[1.0, 2.0], [0.0, 1.0]]), np.eye(1))
    with pytest.raises(ic.NonFiniteError):
        ic.solve_discrete_are(np.array([[np.nan, 0.0], [0.0, 0.5]]), np.ones((2, 1)), np.eye(2), np.eye(1))


def test_unit_circle_mode_is_refused() -> None:
    # x[k+1] = x[k] with no input effect and no weight: the closed loop keeps the mode at 1
    a = np.diag([1.0, 0.5])
    b = np.array([[0.0], [1.0]])
    q = np.diag([0.0, 1.0])
    with pytest.raises(ic.RiccatiError):
        ic.solve_discrete_are(a, b, q, np.eye(1))


def test_doctests_of_the_package_run() -> None:
    result = doctest.testmod(ic, verbose=False)
    assert result.attempted >= 10 and result.failed == 0
