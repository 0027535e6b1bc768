"""The DAREX collection (SLICOT BB02AD, Benner, Laub & Mehrmann 1995) through solve_discrete_are.

The instances, their float64 data and 50-digit references are written by
``tests/data/riccati/gen_darex_bb02ad.py`` into ``tests/data/riccati/darex_bb02ad.json``: the
examples 1.1-1.10, 2.1-2.5 and 4.1 with parameter and size variants (1.11-1.13 exist only in
BB02AD's data files, see the generator). The contract is the package's: a returned ``X`` is
within the forward-error tolerance of its condition number or within 10x of scipy's forward
error, a problem it cannot solve raises a :class:`imm_control.RiccatiError` (only where listed
in ``MAY_RAISE``, with the reason), and it never returns a wrong ``X``.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List, Optional

import numpy as np
import pytest

import imm_control as ic
from conftest import ROOT

DATA = ROOT / "tests" / "data" / "riccati" / "darex_bb02ad.json"
RAW: List[Dict[str, Any]] = json.loads(DATA.read_text())

#: Instances where raising is an acceptable answer, with the reason.
MAY_RAISE: Dict[str, str] = {
    # R singular: the solver forms B R^-1 B^T (the doubling's G0); scipy's extended pencil
    # never inverts R.
    "darex1.1": "R = 0 singular",
    "darex1.2": "R = [[9, 3], [3, 1]] singular",
    "darex1.4": "R = diag(0, 1) singular",
}

#: Forward-error multiple of scipy's error that counts as "as good as scipy": the first-order
#: condition number in the data is a lower bound (with respect to Q only), so where it
#: underestimates, scipy's measured error is the yardstick, with the issue's factor 10.
SCIPY_FACTOR = 10.0


def forward_tol(cond: float) -> float:
    """100 cond eps, floored at 1e-12 (the rounding of the data and of X_ref) and capped at
    1e-6 (beyond that an X is not an answer), as for CAREX (test_carex_collection.py)."""
    return float(min(1e-6, max(1e-12, 100.0 * cond * np.finfo(float).eps)))


def _instance(ex: Dict[str, Any]) -> Dict[str, Any]:
    item: Dict[str, Any] = {k: np.array(ex[k], dtype=np.float64) for k in ("A", "B", "Q", "R", "X_ref")}
    item["S"] = None if ex["S"] is None else np.array(ex["S"], dtype=np.float64)
    item["name"] = ex["name"]
    item["cond"] = float(ex["cond"])
    item["scipy"] = ex["scipy_relerr"]
    return item


INSTANCES = [_instance(ex) for ex in RAW]


def _forward_error(ex: Dict[str, Any]) -> Optional[float]:
    """The forward error of the package's X, or None if it raised a RiccatiError."""
    try:
        x = ic.solve_discrete_are(ex["A"], ex["B"], ex["Q"], ex["R"], s=ex["S"])
    except ic.RiccatiError:
        return None
    return float(np.linalg.norm(x - ex["X_ref"]) / np.linalg.norm(ex["X_ref"]))


ERRORS = {ex["name"]: _forward_error(ex) for ex in INSTANCES}


def tolerance(ex: Dict[str, Any]) -> float:
    tol = forward_tol(ex["cond"])
    if isinstance(ex["scipy"], float):
        tol = max(tol, SCIPY_FACTOR * ex["scipy"])
    return tol


@pytest.mark.parametrize("ex", INSTANCES, ids=[c["name"] for c in INSTANCES])
def test_right_or_raises(ex: Dict[str, Any]) -> None:
    err = ERRORS[ex["name"]]
    print(f"{ex['name']}: cond {ex['cond']:.1e}, forward error {err}, scipy {ex['scipy']}")
    if err is None:
        assert ex["name"] in MAY_RAISE, "raised on an instance it should solve"
    else:
        assert err <= tolerance(ex), "returned a wrong X"


def test_summary_against_scipy() -> None:
    ours = sum(1 for ex in INSTANCES if ERRORS[ex["name"]] is not None)
    theirs = sum(1 for ex in INSTANCES if isinstance(ex["scipy"], float) and ex["scipy"] <= tolerance(ex))
    print(f"DAREX collection: {ours} of {len(INSTANCES)} solved, scipy {theirs}")
    assert ours == len(INSTANCES) - len(MAY_RAISE)


def test_collection_is_complete() -> None:
    ids = {ex["darex_id"] for ex in RAW}
    assert ids == {f"1.{i}" for i in range(1, 11)} | {f"2.{i}" for i in range(1, 6)} | {"4.1"}
    assert len(RAW) == 29 and set(MAY_RAISE) <= set(ERRORS)
    for ex in RAW:
        assert ex["hp_residual"] < 1e-40 and ex["closed_loop_max_abs"] < 1.0
