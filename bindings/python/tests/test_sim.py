"""simulate, load_scenario, sweep: agreement with the imm-sim CLI, MCAP, the GIL."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Dict

import numpy as np
import pytest

import imm_control as ic
from conftest import SCENARIOS

#: simulate() runs the same Rust code as the CLI, so the metrics agree to rounding of the JSON
#: text (serde prints shortest round-trip floats): in practice they are identical.
CLI_RTOL = 1e-12


def _close(a: Any, b: Any) -> bool:
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=CLI_RTOL, atol=0.0))


@pytest.mark.parametrize("name", ["setpoint_1", "load_step", "noisy"])
def test_simulate_reproduces_cli_metrics(name: str, imm_sim_bin: Path) -> None:
    path = SCENARIOS / f"{name}.toml"
    out = subprocess.run([str(imm_sim_bin), "run", str(path), "--json"], check=True, capture_output=True, text=True)
    cli: Dict[str, Any] = json.loads(out.stdout)
    res = ic.simulate(path)
    assert set(res.metrics) == set(cli) == set(ic.METRIC_KEYS)
    for k in cli:
        assert _close(res.metrics[k], cli[k]), (k, res.metrics[k], cli[k])
    # the dict form of the same scenario gives the same run
    res2 = ic.simulate(ic.load_scenario(path))
    assert res2.metrics == res.metrics
    n = res.metrics["ticks"]
    assert res.t.shape == (n,) and res.x.shape == (n, 4) and res.x_ref.shape == (n, 4)
    assert res.u.shape == res.u_ff.shape == (n,) and res.gain.shape == (n, 4)
    assert res.status.shape == (n,) and res.x.dtype == np.float64
    assert np.all(np.diff(res.t) > 0)


def test_load_scenario_dict() -> None:
    d = ic.load_scenario(SCENARIOS / "vd1.toml")
    assert d["name"] == "vd1" and len(d["reference"]["stages"]) == 4


def test_simulate_dict_with_numpy_values() -> None:
    scn = {
        "name": "py",
        "plant": {"mt": np.float64(55.0)},
        "controller": {"q": np.array([0.01, 0.1, 1.0, 100.0]), "policy": "warm"},
        "reference": {"setpoint": 0.05, "duration": 0.1},
        "timing": {"ts": 5e-4, "h": 1e-4},
    }
    res = ic.simulate(scn)
    assert res.name == "py" and res.metrics["ticks"] == 200
    assert res.metrics["riccati_failures"] == 0
    assert set(np.unique(res.status)) <= {"refined", "solved"}


def test_write_mcap(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    p = tmp_path / "run.mcap"
    res = ic.simulate(SCENARIOS / "setpoint_1.toml", write_mcap=p)
    assert res.mcap_path == str(p) and p.stat().st_size > 0
    with p.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count >= res.metrics["ticks"]


def test_sweep_reproducible_and_shaped() -> None:
    scn = {"reference": {"setpoint": 0.05, "duration": 0.05}}
    a = ic.sweep(scn, {"mt": (40.0, 60.0), "model.kv": (95.0, 105.0)}, samples=6, seed=3)
    b = ic.sweep(scn, {"mt": (40.0, 60.0), "model.kv": (95.0, 105.0)}, samples=6, seed=3)
    assert a.values.shape == (6, 2) and np.array_equal(a.values, b.values)
    assert np.all((a.values[:, 0] >= 40) & (a.values[:, 0] <= 60))
    assert a.metrics["rmse"].shape == (6, 4) and a.metrics["ticks"].shape == (6,)
    assert np.array_equal(a.metrics["rmse"], b.metrics["rmse"])
    assert set(a.summary) >= {"rmse", "control_energy"} and a.names == ("mt", "model.kv")
    # one sample of the sweep equals a direct simulation with the drawn values
    mt, kv = a.values[0]
    # (a scenario's [model] starts from its [plant]; the sweep varies the plant alone)
    d = ic.simulate(
        {"reference": scn["reference"], "plant": {"mt": mt}, "model": {"kv": kv, "mt": 50.0}}
    )
    assert np.allclose(d.metrics["rmse"], a.metrics["rmse"][0], rtol=1e-12)


def test_sweep_releases_the_gil() -> None:
    """A Python thread keeps running while a long sweep runs in another."""
    counter = [0]
    done = threading.Event()

    def spin() -> None:
        while not done.is_set():
            counter[0] += 1

    scn = {"reference": {"setpoint": 0.05, "duration": 0.5}}
    th = threading.Thread(target=spin)
    th.start()
    try:
        time.sleep(0.05)
        before = counter[0]
        t0 = time.perf_counter()
        # 256 runs: 0.44 s here, so that the check below has margin as the solver gets
        # faster (64 runs took 0.13-0.18 s once the warm path got cheaper).
        ic.sweep(scn, {"mt": (40.0, 60.0)}, samples=256, seed=1)
        elapsed = time.perf_counter() - t0
        during = counter[0] - before
    finally:
        done.set()
        th.join()
    assert elapsed > 0.2, "the sweep should be long enough to measure"
    # with the GIL held the spinning thread would be stuck for the whole call
    assert during > 10_000, during


def test_simulate_releases_the_gil() -> None:
    counter = [0]
    done = threading.Event()

    def spin() -> None:
        while not done.is_set():
            counter[0] += 1

    th = threading.Thread(target=spin)
    th.start()
    try:
        time.sleep(0.05)
        before = counter[0]
        ic.simulate(SCENARIOS / "vd1.toml")
        during = counter[0] - before
    finally:
        done.set()
        th.join()
    assert during > 10_000
