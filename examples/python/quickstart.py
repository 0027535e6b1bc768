"""Quickstart: solve an LQR and the paper's H-infinity Riccati equation, simulate a shipped
scenario, and plot the velocity tracking to a PNG.

Usage: python examples/python/quickstart.py [--scenario scenarios/setpoint_1.toml] [--out quickstart.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import imm_control as ic  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "setpoint_1.toml")
    ap.add_argument("--out", type=Path, default=Path("quickstart.png"))
    args = ap.parse_args()

    # 1. A CARE with scipy's signature: the double integrator.
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    x, e, k = ic.care(a, b, np.eye(2), np.eye(1))  # python-control's order: X, L, G
    print("LQR X =\n", x, "\nK =", k, "\nclosed-loop eigenvalues", e)

    # 2. The injection axis linearised at a moving operating point, and eq. (25).
    servo = ic.ImmServo()
    xop = np.array([150.0, 3.1e6, 0.05, 0.1])
    aa, bb = servo.jacobians(xop, 1.5)
    scale = np.diag([60.0, 5e6, 0.1, 0.1])  # scaled states, as the controller designs
    as_ = np.linalg.solve(scale, aa @ scale)
    bs = np.linalg.solve(scale, bb)
    qs = np.diag([0.01, 0.1, 1.0, 100.0])
    rho_star = ic.min_rho(as_, bs, qs, 0.1)
    h, diag = ic.solve_hinf_are(as_, bs, qs, 0.1, 1.5 * rho_star, return_diagnostics=True)
    print(f"rho* = {rho_star:.4f}; at 1.5 rho*: residual {diag['residual']:.1e}, "
          f"solver {diag['solver']}, min eig H {diag['min_eig_x']:.3e}")

    # 3. A closed-loop run of a scenario, and its plot.
    res = ic.simulate(args.scenario)
    print(f"{res.name}: {res.metrics['ticks']} ticks, RMSE x4 = {res.metrics['rmse'][3]:.3e} m/s")
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax1.plot(res.t, res.x_ref[:, 3] * 1e3, label="reference")
    ax1.plot(res.t, res.x[:, 3] * 1e3, "--", label="piston velocity")
    ax1.set_ylabel("velocity [mm/s]")
    ax1.legend()
    ax2.plot(res.t, res.u, label="u")
    ax2.plot(res.t, res.u_ff, ":", label="u_ff")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("drive command [V]")
    ax2.legend()
    fig.suptitle(f"imm_control quickstart: {res.name}")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
