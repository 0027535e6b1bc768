"""Golden data for crates/imm-riccati/tests/riccati_dyn.rs (independent reference: scipy).

Regenerate from the repository root with:

    python3 crates/imm-riccati/tests/data/gen_riccati_dyn.py

It writes crates/imm-riccati/tests/data/riccati_dyn_scipy.json: random stabilisable LQR problems
(numpy default_rng seeds below, n = 1..20) and the IMM H-infinity design of docs/model.md
section 6, each solved by scipy.linalg.solve_continuous_are (balanced, the default). The
H-infinity problem is passed to scipy as an LQR problem with the indefinite weight
R_ext = diag(r/2, -rho^2 I) on [B, N], so that B_ext R_ext^-1 B_ext^T = (2/r) B B^T - rho^-2 N N^T.
Each record stores A, Q, S and X (scipy) plus the normalized residual.
"""

import json
import os

import numpy as np
import scipy
import scipy.linalg as sl

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "riccati_dyn_scipy.json")
SEEDS_AND_N = [(1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (6, 7), (7, 9), (8, 12), (9, 16), (10, 20)]


def residual(a, s, q, x):
    r = a.T @ x + x @ a - x @ s @ x + q
    den = np.linalg.norm(q) + 2 * np.linalg.norm(a.T @ x) + np.linalg.norm(x @ s @ x)
    return float(np.linalg.norm(r) / den)


def record(name, a, b, r, q, s):
    x = sl.solve_continuous_are(a, b, q, r)
    x = 0.5 * (x + x.T)
    ev = np.linalg.eigvals(a - s @ x)
    assert ev.real.max() < 0, name
    return {
        "name": name,
        "n": a.shape[0],
        "A": a.tolist(),
        "Q": q.tolist(),
        "S": s.tolist(),
        "X": x.tolist(),
        "scipy_rel_residual": residual(a, s, q, x),
        "closed_loop_max_real": float(ev.real.max()),
    }


def main():
    out = []
    for seed, n in SEEDS_AND_N:
        rng = np.random.default_rng(seed)
        m = int(rng.integers(1, 4))
        a = rng.standard_normal((n, n))
        b = rng.standard_normal((n, m))
        c = rng.standard_normal((max(1, n // 2), n))
        q = c.T @ c + 0.1 * np.eye(n)
        r = np.diag(rng.uniform(0.5, 2.0, m))
        s = b @ np.linalg.solve(r, b.T)
        s = 0.5 * (s + s.T)
        out.append(record(f"lqr_seed{seed}_n{n}", a, b, r, q, s))
    # IMM scaled design at 100 mm/s (docs/model.md section 6).
    a = np.array([[-200, 0, 0, 0], [28.35, -0.158, 0, -24.46], [0, 0, 0, 1], [0, 3100, 0, -60.0]])
    b = np.array([[333.3], [0], [0], [0]])
    q = np.diag([0.01, 0.1, 1, 100.0])
    r, rho = 0.1, 15.0
    b_ext = np.hstack([b, np.eye(4)])
    r_ext = np.diag([r / 2, -rho**2, -rho**2, -rho**2, -rho**2])
    s = (2 / r) * b @ b.T - np.eye(4) / rho**2
    out.append(record("imm_hinf_rho15", a, b_ext, r_ext, q, s))
    with open(OUT, "w") as f:
        json.dump({"generator": "gen_riccati_dyn.py", "scipy": scipy.__version__, "cases": out}, f)
        f.write("\n")


if __name__ == "__main__":
    main()
