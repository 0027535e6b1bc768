#!/usr/bin/env python3
"""Writes the sampled-data fixtures of tests/sampled.rs.

Run from the repository root:  python3 tests/data/sampled/gen_dare.py   (needs numpy, scipy).
Deterministic (fixed seed).

For each case: continuous (A, B), period ts; the ZOH model (Phi, Gamma) from scipy.linalg.expm
of the block matrix [[A, B], [0, 0]] ts; weights Q, R; the stabilising DARE solution X and gain
K = (R + G^T X G)^-1 G^T X P of scipy.linalg.solve_discrete_are (Schur method, independent of
the doubling algorithm under test). Cases: random stable/unstable systems n = 1..6, m = 1..2,
and the scaled injection axis at the design point (100 mm/s, 50 mm) at ts = 0.5 ms and 1 ms
with the robust design's weights (Qd = Qs ts, Rd = (r/2) ts, r = 0.5).

Output: dare.json - cases {name, n, m, ts, a, b, phi, gamma, q, r, x, k}
"""
import json
import os

import numpy as np
import scipy.linalg as sl

HERE = os.path.dirname(os.path.abspath(__file__))
rng = np.random.default_rng(20261212)


def zoh(a, b, ts):
    n, m = b.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = a
    blk[:n, n:] = b
    e = sl.expm(blk * ts)
    return e[:n, :n], e[:n, n:]


def case(name, a, b, ts, q, r):
    phi, gamma = zoh(a, b, ts)
    x = sl.solve_discrete_are(phi, gamma, q, r)
    x = (x + x.T) / 2
    k = np.linalg.solve(r + gamma.T @ x @ gamma, gamma.T @ x @ phi)
    return {
        "name": name, "n": a.shape[0], "m": b.shape[1], "ts": ts,
        "a": a.tolist(), "b": b.tolist(), "phi": phi.tolist(), "gamma": gamma.tolist(),
        "q": q.tolist(), "r": r.tolist(), "x": x.tolist(), "k": k.tolist(),
    }


def imm_scaled():
    # docs/model.md sections 2-3 at y = 0.05 m, v = 0.1 m/s (steady state), scaled by T
    kv, td, be, vg, a1, dp, ct, bp, kk, mt, fl = 100, 0.005, 1.6e9, 3.9e-3, 3.1e-3, 6e-6, 2.07e-13, 3e3, 0.0, 50.0, 9.3e3
    y, v = 0.05, 0.1
    x2 = (bp * v + kk * y + fl) / a1
    vol = vg + a1 * y
    x1 = (ct * x2 + a1 * v) / (dp * (1 - x2 / be))
    flow = dp * x1 * (1 - x2 / be) - ct * x2 - a1 * v
    a = np.array([
        [-1 / td, 0, 0, 0],
        [dp * (be - x2) / vol, -(dp * x1 + be * ct) / vol, -(a1 * be / vol**2) * flow, -a1 * be / vol],
        [0, 0, 0, 1],
        [0, a1 / mt, -kk / mt, -bp / mt],
    ])
    b = np.array([[kv / td], [0], [0], [0]])
    t = np.diag([60.0, 5e6, 0.1, 0.1])
    ti = np.linalg.inv(t)
    return ti @ a @ t, ti @ b


cases = []
for i in range(24):
    n = int(rng.integers(1, 7))
    m = int(rng.integers(1, 3))
    a = rng.normal(size=(n, n)) * rng.choice([0.5, 2.0, 10.0])
    b = rng.normal(size=(n, m))
    ts = float(rng.choice([1e-3, 1e-2, 0.1]))
    c = rng.normal(size=(n, n))
    q = c.T @ c / n + 0.1 * np.eye(n)
    rr = rng.normal(size=(m, m))
    r = rr.T @ rr + 0.5 * np.eye(m)
    cases.append(case(f"random_{i}_n{n}_m{m}", a, b, ts, q, r))

a_s, b_s = imm_scaled()
qs = np.diag([0.01, 0.1, 1.0, 100.0])
for ts in (5e-4, 1e-3):
    cases.append(case(f"imm_scaled_ts{ts:g}", a_s, b_s, ts, qs * ts, np.array([[0.25 * ts]])))

with open(os.path.join(HERE, "dare.json"), "w") as f:
    json.dump({"generator": "tests/data/sampled/gen_dare.py", "cases": cases}, f, indent=1)
print(f"wrote {len(cases)} cases")
