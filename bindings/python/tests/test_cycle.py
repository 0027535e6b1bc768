"""simulate() of an injection cycle: the per-tick cycle arrays and the cycle metrics, the same
as ``imm-sim run --json`` prints."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any, Dict

import numpy as np

import imm_control as ic
from conftest import SCENARIOS

#: simulate() runs the same Rust code as the CLI: the metrics agree to the rounding of the JSON
#: text (serde prints shortest round-trip floats), in practice exactly.
CLI_RTOL = 1e-12

CYCLE_KEYS = {
    "phase_times",
    "switchover_position",
    "switchover_pressure",
    "switchover_mode",
    "fill_velocity_rmse",
    "pressure_limited_ticks",
    "stage_positions",
    "peak_pressure",
    "peak_fill_pressure",
    "hold_pressure_rmse",
    "hold_pressure_overshoot",
    "hold_pressure_overshoot_settled",
}


def test_cycle_arrays_and_metrics(imm_sim_bin: Path) -> None:
    path = SCENARIOS / "cycle_plate_two_stage.toml"
    res = ic.simulate(path)
    n = res.metrics["ticks"]
    assert res.t.shape == res.phase.shape == res.stage.shape == res.tau.shape == (n,)
    for a in (res.p_m, res.v_f, res.p_c, res.hold_reference, res.p_m_model):
        assert a.shape == (n,) and a.dtype == np.float64
    assert res.pressure_limited.shape == (n,) and res.pressure_limited.dtype == np.bool_
    # fill, then hold, ending at done; the hold reference only in the hold
    phases = list(dict.fromkeys(res.phase.tolist()))
    assert phases == ["fill", "hold", "done"], phases
    fill = res.phase == "fill"
    assert np.all(np.isnan(res.hold_reference[fill]))
    assert np.all(np.isfinite(res.hold_reference[res.phase == "hold"]))
    assert np.all(np.isfinite(res.tau[fill])) and np.all(np.isnan(res.tau[~fill]))
    # the melt and cavity states of the plant
    assert np.all(np.isfinite(res.p_m)) and np.all(np.diff(res.v_f[fill]) >= 0.0)
    assert res.p_c[0] == 0.0 and res.p_c[-1] > 0.0
    # the metrics are the CLI's
    assert set(res.cycle) == CYCLE_KEYS
    out = subprocess.run(
        [str(imm_sim_bin), "run", str(path), "--json"], check=True, capture_output=True, text=True
    )
    cli: Dict[str, Any] = json.loads(out.stdout)
    assert CYCLE_KEYS <= set(cli)
    for k in CYCLE_KEYS:
        if isinstance(cli[k], (int, float)):
            assert np.isclose(res.cycle[k], cli[k], rtol=CLI_RTOL, atol=0.0), (k, res.cycle[k], cli[k])
        else:
            assert res.cycle[k] == cli[k], k
    assert res.cycle["switchover_mode"] == "stroke"
    assert abs(res.cycle["switchover_position"] - 0.062) <= 1e-4
    t_sw = res.cycle["phase_times"]["hold"][0]
    assert res.t[np.argmax(res.phase == "hold")] == t_sw


def test_axis_run_has_no_cycle() -> None:
    res = ic.simulate(SCENARIOS / "robust_vd1.toml")
    assert res.cycle == {}
    assert set(res.phase.tolist()) == {"none"}
    assert np.all(np.isnan(res.p_m)) and not res.pressure_limited.any()


def test_sweep_of_process_parameters(imm_sim_bin: Path) -> None:
    """A sweep over the melt's bulk modulus: every sample's cycle metrics, their statistics in
    the summary, both the CLI's ``sweep --json``."""
    path = SCENARIOS / "cycle_plate_two_stage.toml"
    vary = {"process.beta_m": (1.05e9, 1.95e9), "model_process.r0": (3.36e11, 6.24e11)}
    res = ic.sweep(path, vary, samples=2, seed=7, threads=1)
    assert res.status == "ok" and res.ok.all()
    assert res.cycle_runs is not None and len(res.cycle_runs) == 2
    fills = []
    for run in res.cycle_runs:
        assert run is not None and CYCLE_KEYS <= set(run)
        fills.append(run["fill_velocity_rmse"])
    assert res.summary["cycle"]["fill_velocity_rmse"]["worst"] == max(fills)
    args = [str(imm_sim_bin), "sweep", str(path), "--samples", "2", "--seed", "7", "--json"]
    for k, (lo, hi) in vary.items():
        args += ["--vary", f"{k}={lo!r}:{hi!r}"]
    out = subprocess.run(args, check=True, capture_output=True, text=True)
    cli: Dict[str, Any] = json.loads(out.stdout)
    assert cli["cycle_runs"] == res.cycle_runs
    assert np.array_equal(np.asarray(cli["values"]).reshape(2, 2), res.values)
    # an axis scenario has no cycle runs
    axis = ic.sweep({"reference": {"setpoint": 0.05, "duration": 0.05}}, {"mt": (40.0, 60.0)}, samples=1)
    assert axis.cycle_runs is None and "cycle" not in axis.summary
