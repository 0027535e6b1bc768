"""Monte Carlo robustness sweep spread over a dask.distributed cluster.

Every task runs one chunk of the sweep with `imm_control.sweep` (which itself runs its samples
in parallel in Rust with the GIL released); the client gathers the chunks. By default a
`LocalCluster` is started on this machine; give `--scheduler tcp://host:8786` to use an existing
cluster (start one with `dask scheduler` and `dask worker tcp://host:8786` on each machine, each
with imm_control installed) and go past one machine.

Usage: python examples/python/sweep_dask.py [--samples 64] [--chunks 8] [--workers 2]
                                            [--scheduler ADDRESS] [--duration 0.3]
"""

from __future__ import annotations

import argparse
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
from dask.distributed import Client, LocalCluster

import imm_control as ic

VARY: Dict[str, Tuple[float, float]] = {"mt": (40.0, 80.0), "kv": (90.0, 110.0)}


def chunk(scenario: Dict[str, Any], samples: int, seed: int) -> Dict[str, Any]:
    """One task: a sweep chunk, returned as plain arrays (cheap to ship back)."""
    r = ic.sweep(scenario, VARY, samples=samples, seed=seed)
    return {"values": r.values, "rmse": r.metrics["rmse"], "failures": r.metrics["riccati_failures"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=64, help="total samples")
    ap.add_argument("--chunks", type=int, default=8, help="number of tasks")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster workers")
    ap.add_argument("--scheduler", default=None, help="address of an existing scheduler")
    ap.add_argument("--duration", type=float, default=0.3, help="setpoint duration [s]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    scenario: Dict[str, Any] = {
        "name": "sweep_dask",
        "reference": {"setpoint": 0.05, "duration": args.duration},
    }
    cluster: Optional[LocalCluster] = None
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        cluster = LocalCluster(
            n_workers=args.workers, threads_per_worker=1, dashboard_address=None
        )
        client = Client(cluster)
    try:
        per = [args.samples // args.chunks + (1 if i < args.samples % args.chunks else 0)
               for i in range(args.chunks)]
        futures = [
            client.submit(chunk, scenario, n, args.seed + i, pure=False)
            for i, n in enumerate(per)
            if n > 0
        ]
        parts: List[Dict[str, Any]] = client.gather(futures)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    values = np.vstack([p["values"] for p in parts])
    rmse = np.vstack([p["rmse"] for p in parts])
    failures = np.concatenate([p["failures"] for p in parts])
    worst = int(np.argmax(rmse[:, 3]))
    print(f"{values.shape[0]} samples in {len(parts)} tasks")
    print(f"RMSE x4 [m/s]: mean {rmse[:, 3].mean():.3e}, p95 {np.percentile(rmse[:, 3], 95):.3e}, "
          f"worst {rmse[worst, 3]:.3e} at mt={values[worst, 0]:.1f} kg, kv={values[worst, 1]:.1f}")
    print(f"Riccati failures: {int(failures.sum())}")


if __name__ == "__main__":
    main()
