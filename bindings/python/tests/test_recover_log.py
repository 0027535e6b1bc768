"""imm_control.recover_log: a finished MCAP log from a damaged or unfinished one."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import imm_control as ic
from conftest import SCENARIOS


def _count(path: Path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def test_recovers_a_cut_log(tmp_path: Path) -> None:
    full = tmp_path / "run.mcap"
    ic.simulate(SCENARIOS / "setpoint_1.toml", write_mcap=full)
    total = _count(full)

    # A complete log passes through whole.
    whole = ic.recover_log(full, tmp_path / "copy.mcap")
    assert whole["stop"]["kind"] == "finished"
    assert whole["messages"] == total == _count(tmp_path / "copy.mcap")

    # Cut inside a record: everything before the damage survives, the rest is dropped.
    partial = tmp_path / "cut.mcap.partial"
    data = full.read_bytes()
    partial.write_bytes(data[: len(data) * 3 // 5])
    r = ic.recover_log(partial)
    out = tmp_path / "cut.mcap"
    assert out.exists()
    assert 0 < r["messages"] < total
    assert r["stop"]["kind"] == "truncated_record"
    assert r["output_bytes"] == out.stat().st_size
    assert r["last_log_time_ns"] > r["first_log_time_ns"] >= 0
    assert _count(out) == r["messages"]


def test_recover_errors(tmp_path: Path) -> None:
    full = tmp_path / "run.mcap"
    ic.simulate(SCENARIOS / "setpoint_1.toml", write_mcap=full)
    with pytest.raises(ValueError, match="partial"):
        ic.recover_log(full)
    junk = tmp_path / "junk.mcap.partial"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(ic.McapError):
        ic.recover_log(junk)
    shutil.copy(full, tmp_path / "same.mcap")
    with pytest.raises(ic.McapError):
        ic.recover_log(tmp_path / "same.mcap", tmp_path / "same.mcap")
