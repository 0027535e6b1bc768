"""Benchmark: imm_control.solve_continuous_are vs scipy.linalg.solve_continuous_are vs
python-control (control.care, the slycot SB02MD path when slycot is installed), on random
stabilisable LQR problems of n = 4, 8 and 16 states (m = 2 inputs), in one run.

Usage: python benches/python/bench_care.py [--repeat 200] [--batch 32] [--cold] [--sizes 4 8 16]

Each solver is timed per call (Python call overhead and argument conversion included) after a
warm-up, cycling through a few problems. Rounds interleave the solvers (so that load from other
processes on a shared machine hits all of them alike); in each round every solver makes one
untimed call (its code and data back in the caches after the other solvers ran) and then
`--batch` timed calls in a row, and the round's time per call is recorded: the steady state of
calls in a loop, as `timeit` measures it. The caches and branch predictors refill over several
calls (measured for n = 4: about 10 us per call over a batch of 8, 8.6 us over 32, 7.3 us with
no other solver in between), hence the default of 32. `--cold` times single calls without that warm-up
(each starts with the caches left behind by the other solvers: measured here, a 4-state
imm_control call then takes ~32 us instead of ~8 us, while scipy's ~500 us call hides it).
The medians over `--repeat` rounds and the ratios scipy / imm_control and control /
imm_control are printed. Targets (issue 6): n = 4 at least 50x faster than scipy, n = 16 at
least 5x.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable, List, Tuple

import numpy as np
import scipy.linalg as sl

import imm_control as ic

try:
    import control
except ImportError:  # pragma: no cover
    control = None

Problem = Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def problems(n: int, m: int, count: int, seed: int) -> List[Problem]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        a = rng.standard_normal((n, n)) / np.sqrt(n)
        b = rng.standard_normal((n, m))
        c = rng.standard_normal((n, n))
        q = c @ c.T / n + 0.1 * np.eye(n)
        out.append((a, b, 0.5 * (q + q.T), np.eye(m)))
    return out


def medians_us(
    fs: List[Callable[[Problem], object]],
    probs: List[Problem],
    repeat: int,
    batch: int,
    cold: bool,
) -> List[float]:
    """Median time per call of each solver in microseconds, over `repeat` rounds (see the
    module documentation): per round and solver one untimed call unless `cold`, then `batch`
    timed calls."""
    for f in fs:
        for p in probs:
            f(p)
    times: List[List[float]] = [[] for _ in fs]
    for k in range(repeat):
        batch_probs = [probs[(k * batch + j) % len(probs)] for j in range(batch)]
        for i, f in enumerate(fs):
            if not cold:
                f(probs[(k * batch + batch) % len(probs)])
            t0 = time.perf_counter_ns()
            for p in batch_probs:
                f(p)
            times[i].append((time.perf_counter_ns() - t0) / batch)
    return [statistics.median(t) / 1e3 for t in times]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--batch", type=int, default=32, help="timed calls per solver per round")
    ap.add_argument("--cold", action="store_true", help="no untimed warm-up call per round")
    args = ap.parse_args()
    if args.repeat < 1 or args.batch < 1:
        ap.error("--repeat and --batch must be >= 1")
    warm = "isolated (cold)" if args.cold else "after one untimed warm-up call"
    print(f"medians over {args.repeat} rounds of {args.batch} timed call(s) per solver, {warm}")
    print(f"{'n':>3} {'imm_control [us]':>17} {'scipy [us]':>11} {'control [us]':>13} "
          f"{'scipy/imm':>10} {'control/imm':>12}")
    for n in args.sizes:
        probs = problems(n, 2, 8, 100 + n)
        for a, b, q, r in probs:  # same answers before timing anything
            x = ic.solve_continuous_are(a, b, q, r)
            xs = sl.solve_continuous_are(a, b, q, r)
            assert np.linalg.norm(x - xs) <= 1e-9 * np.linalg.norm(xs)
        fs: List[Callable[[Problem], object]] = [
            lambda p: ic.solve_continuous_are(*p),
            lambda p: sl.solve_continuous_are(*p),
        ]
        if control is not None:
            fs.append(lambda p: control.care(*p))
        t = medians_us(fs, probs, args.repeat, args.batch, args.cold)
        t_imm, t_sp = t[0], t[1]
        if control is not None:
            t_ct = t[2]
            ct, ratio_ct = f"{t_ct:13.1f}", f"{t_ct / t_imm:11.1f}x"
        else:
            ct, ratio_ct = f"{'-':>13}", f"{'-':>12}"
        print(f"{n:3d} {t_imm:17.1f} {t_sp:11.1f} {ct} {t_sp / t_imm:9.1f}x {ratio_ct}")


if __name__ == "__main__":
    main()
