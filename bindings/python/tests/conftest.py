"""Shared fixtures: repository paths, random stabilisable systems, the imm-sim binary."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Tuple

import numpy as np
import pytest
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[3]
SCENARIOS = ROOT / "scenarios"

Arr = NDArray[np.float64]


def random_system(
    rng: np.random.Generator, n: int, m: int
) -> Tuple[Arr, Arr, Arr, Arr]:
    """A random stabilisable and detectable LQR problem: generic (A, B) is controllable and
    Q > 0 makes every mode observable; R is symmetric positive definite."""
    a = rng.standard_normal((n, n))
    b = rng.standard_normal((n, m))
    c = rng.standard_normal((n, n))
    q = c @ c.T / n + 0.1 * np.eye(n)
    d = rng.standard_normal((m, m))
    r = d @ d.T / m + 0.5 * np.eye(m)
    return a, b, 0.5 * (q + q.T), 0.5 * (r + r.T)


def care_residual(a: Arr, s: Arr, q: Arr, x: Arr) -> float:
    """Relative residual ||A^T X + X A - X S X + Q||_F / (||Q|| + 2||A^T X|| + ||X S X||)."""
    res = a.T @ x + x @ a - x @ s @ x + q
    den = np.linalg.norm(q) + 2 * np.linalg.norm(a.T @ x) + np.linalg.norm(x @ s @ x)
    return float(np.linalg.norm(res) / den)


@pytest.fixture(scope="session")
def imm_sim_bin() -> Path:
    """The imm-sim CLI (built with cargo if it is not there yet)."""
    env = os.environ.get("IMM_SIM_BIN")
    if env:
        return Path(env)
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    exe = target / "release" / "imm-sim"
    if not exe.exists():
        cargo = shutil.which("cargo")
        assert cargo is not None, "cargo is needed to build imm-sim (or set IMM_SIM_BIN)"
        subprocess.run([cargo, "build", "--release", "-p", "imm-sim"], cwd=ROOT, check=True)
    return exe


def refined_reference(a: Arr, s: Arr, q: Arr, x0: Arr, steps: int = 3) -> Arr:
    """A high-accuracy reference: Newton-Kleinman from ``x0`` with the residual evaluated
    exactly (rational arithmetic on the float64 data), so the iteration converges to the true
    solution of the float64 data instead of stalling at the float64 rounding floor."""
    from fractions import Fraction

    import scipy.linalg as sl

    n = a.shape[0]

    def exact_residual(x: Arr) -> Arr:
        fa = [[Fraction(v) for v in row] for row in a.tolist()]
        fs = [[Fraction(v) for v in row] for row in s.tolist()]
        fx = [[Fraction(v) for v in row] for row in x.tolist()]
        sx = [[sum(fs[i][k] * fx[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
        out = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                atx = sum(fa[k][i] * fx[k][j] for k in range(n))
                xa = sum(fx[i][k] * fa[k][j] for k in range(n))
                xsx = sum(fx[i][k] * sx[k][j] for k in range(n))
                out[i, j] = float(atx + xa - xsx + Fraction(q[i, j]))
        return out

    x = x0.copy()
    for _ in range(steps):
        d = np.asarray(sl.solve_continuous_lyapunov((a - s @ x).T, -exact_residual(x)), dtype=np.float64)
        x = x + 0.5 * (d + d.T)
    return np.asarray(x, dtype=np.float64)
