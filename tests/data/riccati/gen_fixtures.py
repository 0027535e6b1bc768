#!/usr/bin/env python3
"""Writes the Riccati fixtures of tests/riccati_fixtures.rs.

Run from the repository root:  python3 tests/data/riccati/gen_fixtures.py
(needs numpy, scipy, mpmath). Deterministic (fixed seed).

Reference solutions X_ref are NOT scipy's: each is the stabilising solution computed from the
eigenvectors of the Hamiltonian in mpmath at 60 digits (X = X2 X1^-1), then polished by two
Newton-Kleinman steps at 60 digits, and rounded to float64. scipy's X is stored alongside for
comparison only. The data (A, S, Q) are the float64 numbers written here: the reference solves
exactly that equation.

Outputs:
  fixtures.json  - cases {name, group, n, a, s, q, x_ref, x_scipy, cond, tol_f64, tol_f32}
                   and min_rho problems {name, a, b, q, r, nmat, rho_star, bound}
  carex.json     - CAREX 1.3 and 1.4 (every example with n <= 8) copied from
                   crates/imm-riccati/tests/data/carex_slicot_dat.json (SLICOT BB01AD
                   benchmark data, CAREX, BSD-3-Clause; that folder's README says where
                   the file came from)
"""
import json
import os

import mpmath as mp
import numpy as np
import scipy.linalg as sl

HERE = os.path.dirname(os.path.abspath(__file__))
mp.mp.dps = 60
rng = np.random.default_rng(20261212)


def mp_care(a, s, q):
    n = a.shape[0]
    A, S, Q = mp.matrix(a.tolist()), mp.matrix(s.tolist()), mp.matrix(q.tolist())
    H = mp.zeros(2 * n, 2 * n)
    for i in range(n):
        for j in range(n):
            H[i, j] = A[i, j]
            H[i, j + n] = -S[i, j]
            H[i + n, j] = -Q[i, j]
            H[i + n, j + n] = -A[j, i]
    E, V = mp.eig(H)
    idx = [k for k in range(2 * n) if mp.re(E[k]) < 0]
    if len(idx) != n:
        raise ValueError("stable count %d" % len(idx))
    X1 = mp.matrix(n, n)
    X2 = mp.matrix(n, n)
    for c, k in enumerate(idx):
        for r in range(n):
            X1[r, c] = V[r, k]
            X2[r, c] = V[r + n, k]
    X = X2 * mp.inverse(X1)
    X = mp.matrix([[mp.re(X[i, j]) for j in range(n)] for i in range(n)])
    X = (X + X.T) / 2
    for _ in range(2):  # Newton-Kleinman polish, Kronecker Lyapunov solve
        R = A.T * X + X * A - X * S * X + Q
        Ac = A - S * X
        M = mp.zeros(n * n, n * n)
        for i in range(n):
            for j in range(n):
                row = i * n + j
                for k in range(n):
                    M[row, k * n + j] += Ac[k, i]
                    M[row, i * n + k] += Ac[k, j]
        rhs = mp.matrix([-R[i, j] for i in range(n) for j in range(n)])
        d = mp.lu_solve(M, rhs)
        D = mp.matrix([[d[i * n + j] for j in range(n)] for i in range(n)])
        X = X + (D + D.T) / 2
    Xf = np.array([[float(X[i, j]) for j in range(n)] for i in range(n)])
    Ac = a - s @ Xf
    if np.max(np.linalg.eigvals(Ac).real) >= 0:
        raise ValueError("reference not stabilising")
    return Xf


def cond_est(a, s, q, x):
    """Relative condition number of X w.r.t. (A, S, Q), Kronecker form (Byers/Kenney-Hewer-like)."""
    n = a.shape[0]
    ac = a - s @ x
    I = np.eye(n)
    L = np.kron(I, ac.T) + np.kron(ac.T, I)
    li = np.linalg.norm(np.linalg.inv(L), 2)
    nx = np.linalg.norm(x, 2)
    return li * (np.linalg.norm(q, 2) + 2 * np.linalg.norm(a, 2) * nx + np.linalg.norm(s, 2) * nx * nx) / nx


def scipy_care(a, s, q):
    n = a.shape[0]
    try:
        # scipy wants B, R: use S = B B^T is not available for indefinite S; solve the Hamiltonian
        # form through its generalised interface with B = I, R = S^-1 when S invertible.
        x = sl.solve_continuous_are(a, np.eye(n), q, np.linalg.inv(s))
        return x.tolist()
    except Exception:
        return None


cases = []


def add(name, group, a, s, q):
    s = (s + s.T) / 2
    q = (q + q.T) / 2
    x = mp_care(a, s, q)
    k = cond_est(a, s, q, x)
    tol64 = max(1e-10, 100 * 2.2e-16 * k)
    tol32 = max(1e-4, 100 * 1.2e-7 * k)
    cases.append(dict(name=name, group=group, n=a.shape[0], a=a.tolist(), s=s.tolist(), q=q.tolist(),
                      x_ref=x.tolist(), x_scipy=scipy_care(a, s, q), cond=k, tol_f64=tol64, tol_f32=tol32))
    print("%-28s n=%d cond=%.2e" % (name, a.shape[0], k))


# 1. random stabilisable systems, LQR form S = B R^-1 B^T, N = 1..8, three per size
for n in range(1, 9):
    for rep in range(3):
        m = 1 + rep % 3
        a = rng.normal(size=(n, n))
        b = rng.normal(size=(n, m))
        c = rng.normal(size=(n, n))
        q = c.T @ c / n + 0.1 * np.eye(n)
        r = np.eye(m) * (0.5 + rep)
        s = b @ np.linalg.inv(r) @ b.T
        add("rand_n%d_%d" % (n, rep), "random", a, s, q)
    # an indefinite S (H-infinity-like) per size
    a = rng.normal(size=(n, n)) - 1.5 * np.eye(n)
    b = rng.normal(size=(n, 1))
    q = np.eye(n)
    s = 2 * b @ b.T - 0.05 * np.eye(n)
    add("rand_hinf_n%d" % n, "random", a, s, q)

# 2. the IMM plant (docs/model.md sections 1-3, 6)
P = dict(kv=100.0, td=0.005, beta=1.6e9, vg=3.9e-3, a1=3.1e-3, dp=6.0e-6, ct=2.07e-13, bp=3.0e3, k=0.0,
         mt=50.0)


def imm_jac(x1, x2, x3, x4):
    p = P
    v = p["vg"] + p["a1"] * x3
    flow = p["dp"] * x1 * (1 - x2 / p["beta"]) - p["ct"] * x2 - p["a1"] * x4
    a = np.array([
        [-1 / p["td"], 0, 0, 0],
        [p["dp"] * (p["beta"] - x2) / v, -(p["dp"] * x1 + p["beta"] * p["ct"]) / v,
         -(p["a1"] * p["beta"] / v ** 2) * flow, -p["a1"] * p["beta"] / v],
        [0, 0, 0, 1],
        [0, p["a1"] / p["mt"], -p["k"] / p["mt"], -p["bp"] / p["mt"]],
    ])
    b = np.array([[p["kv"] / p["td"]], [0], [0], [0]])
    return a, b


T = np.diag([60.0, 5e6, 0.1, 0.1])
Ti = np.linalg.inv(T)
QS = np.diag([0.01, 0.1, 1.0, 100.0])
R_PAPER = 0.1
OPS = [(51.87, 3.097e6, 0.05, 0.1), (0.1, 2.975e6, 0.0, 0.0), (80.0, 1.0e7, 0.1, 0.15), (30.0, 1.0e6, 0.02, 0.05)]
for k, op in enumerate(OPS):
    a, b = imm_jac(*op)
    As, Bs = Ti @ a @ T, Ti @ b
    for rho in ([12.0, 15.0, 30.0, 100.0] if k == 0 else [15.0]):
        Ss = (2 / R_PAPER) * Bs @ Bs.T - np.eye(4) / rho ** 2
        add("imm_scaled_op%d_rho%g" % (k, rho), "imm_scaled", As, Ss, QS)
        if rho == 15.0:
            # the same design in SI units: X_si = T^-1 X_s T^-1
            add("imm_si_op%d_rho%g" % (k, rho), "imm_si", a, T @ Ss @ T, Ti @ QS @ Ti)
    # LQR in scaled states
    add("imm_scaled_op%d_lqr" % k, "imm_scaled", As, (2 / R_PAPER) * Bs @ Bs.T, QS)
# SI with Q = I (the useless but legal design of docs/model.md section 6), rho = 2e6 > rho* ~ 9.7e5
a, b = imm_jac(*OPS[0])
add("imm_si_qI_rho2e6", "imm_si_hard", a, (2 / R_PAPER) * b @ b.T - np.eye(4) / 2e6 ** 2, np.eye(4))


# 3. min_rho references by scipy bisection (feasible: no imaginary-axis eigenvalues, stabilising,
# X >= 0, small residual)
def feasible(a, b, q, r, nm, rho):
    n = a.shape[0]
    s = (2 / r) * b @ b.T - nm @ nm.T / rho ** 2
    h = np.block([[a, -s], [-q, -a.T]])
    ev = np.linalg.eigvals(h)
    if np.min(np.abs(ev.real)) <= 1e-13 * np.linalg.norm(h, 1):
        return False
    try:
        # Hamiltonian form via ordered Schur (scipy)
        tt, zz, sdim = sl.schur(h, sort="lhp")
        if sdim != n:
            return False
        x = zz[n:, :n] @ np.linalg.inv(zz[:n, :n])
    except Exception:
        return False
    x = (x + x.T) / 2
    if np.max(np.linalg.eigvals(a - s @ x).real) >= 0:
        return False
    res = np.linalg.norm(a.T @ x + x @ a - x @ s @ x + q) / (np.linalg.norm(q) + 2 * np.linalg.norm(a.T @ x)
                                                           + np.linalg.norm(x @ s @ x))
    if res > 1e-8:
        return False
    return np.min(np.linalg.eigvalsh(x)) >= -1e-12 * np.max(np.abs(x))


def bisect(a, b, q, r, nm, lo, hi, rtol=1e-9):
    assert not feasible(a, b, q, r, nm, lo) and feasible(a, b, q, r, nm, hi)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if feasible(a, b, q, r, nm, mid):
            hi = mid
        else:
            lo = mid
    return hi


rho_cases = []
a, b = imm_jac(*OPS[0])
As, Bs = Ti @ a @ T, Ti @ b
rs = bisect(As, Bs, QS, R_PAPER, np.eye(4), 1.0, 100.0)
rho_cases.append(dict(name="imm_scaled_default", a=As.tolist(), b=Bs.tolist(), q=QS.tolist(), r=R_PAPER,
                      nmat=np.eye(4).tolist(), rho_star=rs, bound=None))
print("rho* scaled default", rs)
for qd in ([1.0, 1.0, 1.0, 1.0], [1e-4, 1e-12, 1.0, 1e2]):
    q = np.diag(qd)
    bound = np.sqrt(qd[0] * (P["a1"] / P["dp"]) ** 2 + qd[1] * (P["bp"] / P["a1"]) ** 2 + qd[3])
    # scipy cannot decide feasibility here (Hamiltonian eigenvalues within 1e-20 ||H|| of the
    # axis, in SI and in scaled states alike): only the closed-form bound is a reference.
    rs = None
    rho_cases.append(dict(name="imm_si_q%s" % "_".join("%g" % v for v in qd), a=a.tolist(), b=b.tolist(),
                          q=q.tolist(), r=R_PAPER, nmat=np.eye(4).tolist(), rho_star=rs, bound=bound))
    print("rho* SI", qd, rs, "bound", bound)
# a random N = 3 problem with L = 2 disturbance inputs
a = rng.normal(size=(3, 3)) - np.eye(3)
b = rng.normal(size=(3, 1))
nm = rng.normal(size=(3, 2))
q = np.eye(3)
rs = bisect(a, b, q, 1.0, nm, 1e-3, 1e3)
rho_cases.append(dict(name="rand_n3_l2", a=a.tolist(), b=b.tolist(), q=q.tolist(), r=1.0, nmat=nm.tolist(),
                      rho_star=rs, bound=None))
print("rho* rand", rs)

with open(os.path.join(HERE, "fixtures.json"), "w") as f:
    json.dump(dict(cases=cases, min_rho=rho_cases), f, indent=0)

src = os.path.join(HERE, "..", "..", "..", "crates", "imm-riccati", "tests", "data", "carex_slicot_dat.json")
with open(src) as f:
    carex = [e for e in json.load(f) if e["n"] <= 8]
with open(os.path.join(HERE, "carex.json"), "w") as f:
    json.dump(carex, f, indent=0)
print("wrote", len(cases), "cases,", len(rho_cases), "min_rho problems,", len(carex), "CAREX examples")
