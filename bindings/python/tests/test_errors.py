"""Every bad input raises, with the argument named; the exception hierarchy."""

from __future__ import annotations

from typing import Any, Callable, Dict, Type

import numpy as np
import pytest

import imm_control as ic

A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])
Q = np.eye(2)
R = np.eye(1)


def test_hierarchy() -> None:
    assert issubclass(ic.RiccatiError, ic.ImmError)
    assert issubclass(ic.RiccatiError, np.linalg.LinAlgError)
    for cls in (
        ic.ImaginaryAxisError,
        ic.StableCountError,
        ic.SingularX1Error,
        ic.NotConvergedError,
        ic.NotStabilizingError,
        ic.NotPositiveDefiniteError,
        ic.ResidualTooLargeError,
        ic.RhoNotBracketedError,
        ic.NonFiniteError,
        ic.MagnitudeError,
        ic.NotSymmetricError,
        ic.RNotPositiveDefiniteError,
        ic.SingularRError,
        ic.InvalidRhoError,
    ):
        assert issubclass(cls, ic.RiccatiError)
    for vcls in (ic.ParameterError, ic.DesignError, ic.ScenarioError, ic.SweepError):
        assert issubclass(vcls, ic.ImmError) and issubclass(vcls, ValueError)


BAD: Dict[str, Any] = {
    "a not square": (dict(a=np.ones((2, 3))), ValueError, "a"),
    "a empty": (dict(a=np.zeros((0, 0))), ValueError, "a"),
    "a 3-D": (dict(a=np.ones((2, 2, 2))), ValueError, "a"),
    "b rows": (dict(b=np.ones((3, 1))), ValueError, "b"),
    "q shape": (dict(q=np.eye(3)), ValueError, "q"),
    "r shape": (dict(r=np.eye(2)), ValueError, "r"),
    "complex a": (dict(a=A.astype(complex)), TypeError, "a"),
    "string q": (dict(q=[["x", "y"], ["z", "w"]]), TypeError, "q"),
    "object b": (dict(b=np.array([[None], [1]], dtype=object)), TypeError, "b"),
    "ragged a": (dict(a=[[1.0, 2.0], [3.0]]), TypeError, "a"),
    "nan a": (dict(a=np.array([[np.nan, 1.0], [0.0, 0.0]])), ic.NonFiniteError, "a"),
    "inf q": (dict(q=np.array([[np.inf, 0.0], [0.0, 1.0]])), ic.NonFiniteError, "q"),
    "nan r": (dict(r=np.array([[np.nan]])), ic.NonFiniteError, "r"),
    "q not symmetric": (dict(q=np.array([[1.0, 0.5], [0.0, 1.0]])), ic.NotSymmetricError, "q"),
    "r not symmetric": (
        dict(b=np.eye(2), r=np.array([[1.0, 0.5], [0.0, 1.0]])),
        ic.NotSymmetricError,
        "r",
    ),
    "r singular": (dict(r=np.zeros((1, 1))), ic.SingularRError, "r"),
    "unstabilisable": (dict(a=np.eye(2), b=np.array([[1.0], [0.0]])), ic.RiccatiError, ""),
    "undetectable imaginary": (
        dict(a=np.array([[0.0, 1.0], [-1.0, 0.0]]), q=np.zeros((2, 2))),
        ic.RiccatiError,
        "",
    ),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_input_raises(case: str) -> None:
    kw, exc, name = BAD[case]
    args: Dict[str, Any] = dict(a=A, b=B, q=Q, r=R)
    args.update(kw)
    with pytest.raises(exc) as ei:
        ic.solve_continuous_are(**args)
    if name:
        assert name in str(ei.value)


def test_riccati_error_kind_attribute() -> None:
    with pytest.raises(ic.RiccatiError) as ei:
        ic.solve_continuous_are(np.eye(2), np.array([[1.0], [0.0]]), Q, R)
    assert isinstance(ei.value.kind, str) and ei.value.kind


def test_large_unstabilisable_raises_on_faer_path() -> None:
    n = 10
    a = np.eye(n)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    with pytest.raises(ic.RiccatiError):
        ic.solve_continuous_are(a, b, np.eye(n), np.eye(1))


HINF_BAD: Dict[str, Any] = {
    "r negative": (dict(r=-1.0), ic.RNotPositiveDefiniteError),
    "r nan": (dict(r=float("nan")), ic.RNotPositiveDefiniteError),
    "rho zero": (dict(rho=0.0), ic.InvalidRhoError),
    "rho inf": (dict(rho=float("inf")), ic.InvalidRhoError),
    "n rows": (dict(n=np.eye(3)), ValueError),
    "r vector": (dict(r=[1.0, 2.0]), ValueError),
    "rho string": (dict(rho="x"), TypeError),
}


@pytest.mark.parametrize("case", list(HINF_BAD), ids=list(HINF_BAD))
def test_hinf_bad_input(case: str) -> None:
    kw, exc = HINF_BAD[case]
    args: Dict[str, Any] = dict(a=A, b=B, q=Q, r=0.1, rho=10.0)
    args.update(kw)
    with pytest.raises(exc):
        ic.solve_hinf_are(**args)


@pytest.mark.parametrize("rtol", [0.0, 1.0, float("nan")])
def test_min_rho_bad_rtol(rtol: float) -> None:
    with pytest.raises(ic.InvalidRhoError):
        ic.min_rho(A, B, Q, 0.1, rtol=rtol)


def test_min_rho_not_bracketed() -> None:
    # disturbance input zero: every rho is feasible
    with pytest.raises(ic.RhoNotBracketedError):
        ic.min_rho(-np.eye(2), B, Q, 0.1, n=np.zeros((2, 1)))


CALLS: Dict[str, Callable[[], Any]] = {
    "param kv": lambda: ic.ImmServo(kv=-1.0),
    "param nan mt": lambda: ic.ImmServo(mt=float("nan")),
    "param u_max": lambda: ic.ImmServo(u_min=1.0, u_max=0.5),
}


@pytest.mark.parametrize("case,field", [("param kv", "kv"), ("param nan mt", "mt"), ("param u_max", "u_max")])
def test_parameter_error_names_field(case: str, field: str) -> None:
    with pytest.raises(ic.ParameterError) as ei:
        CALLS[case]()
    assert ei.value.field == field and field in str(ei.value)
    assert isinstance(ei.value, ValueError)


def test_plant_argument_errors() -> None:
    s = ic.ImmServo()
    with pytest.raises(TypeError):
        ic.ImmServo(bogus=1.0)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        ic.ImmServo(kv="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x"):
        s.derivative([1.0, 2.0], 0.0)
    with pytest.raises(TypeError, match="u"):
        s.derivative([0.0] * 4, "u")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt"):
        s.step([0.0] * 4, 1.0, -1.0)


EXC_DESIGN: Dict[str, Any] = {
    "r": dict(r=-1.0),
    "rho": dict(rho=1.0),
    "q": dict(q=[-1.0, 0.0, 0.0, 0.0]),
    "scale": dict(scale=[0.0, 1.0, 1.0, 1.0]),
}


@pytest.mark.parametrize("field", list(EXC_DESIGN))
def test_design_error_names_field(field: str) -> None:
    with pytest.raises(ic.DesignError) as ei:
        ic.RobustTracker(**EXC_DESIGN[field])
    assert ei.value.field == field


def test_design_policy_errors() -> None:
    with pytest.raises(ValueError):
        ic.RobustTracker(policy="sometimes")
    with pytest.raises(ValueError):
        ic.RobustTracker(k=3)


SCN_BAD: Dict[str, Any] = {
    "unknown field": ({"reference": {"setpoint": 0.05}, "bogus": 1}, "bogus"),
    "bad plant kv": ({"reference": {"setpoint": 0.05}, "plant": {"kv": -1.0}}, "plant.kv"),
    "wrong type": ({"reference": {"setpoint": "fast"}}, "setpoint"),
    "no reference": ({}, "reference"),
    "bad timing": ({"reference": {"setpoint": 0.05}, "timing": {"h": -1.0}}, "timing.h"),
}


@pytest.mark.parametrize("case", list(SCN_BAD), ids=list(SCN_BAD))
def test_scenario_errors(case: str) -> None:
    scn, needle = SCN_BAD[case]
    with pytest.raises(ic.ScenarioError) as ei:
        ic.simulate(scn)
    assert needle in str(ei.value)


def test_scenario_type_and_file_errors(tmp_path: Any) -> None:
    with pytest.raises(TypeError):
        ic.simulate(42)  # type: ignore[arg-type]
    with pytest.raises(ic.ScenarioError):
        ic.load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\nkv = -3.0\n[reference]\nsetpoint = 0.05\n")
    with pytest.raises(ic.ScenarioError) as ei:
        ic.load_scenario(bad)
    assert ei.value.field == "plant.kv"


SWEEP_BAD: Dict[str, Any] = {
    "unknown name": (dict(vary={"nonsense": (1.0, 2.0)}), ic.SweepError),
    "reversed range": (dict(vary={"mt": (80.0, 40.0)}), ic.SweepError),
    "not a pair": (dict(vary={"mt": 3.0}), TypeError),
    "empty": (dict(vary={}), TypeError),
    "zero samples": (dict(vary={"mt": (40.0, 60.0)}, samples=0), ic.SweepError),
    "unknown process name": (dict(vary={"process.nonsense": (1.0, 2.0)}), ic.SweepError),
    "process name without a cycle": (dict(vary={"process.beta_m": (1e9, 2e9)}), ic.SweepError),
}


@pytest.mark.parametrize("case", list(SWEEP_BAD), ids=list(SWEEP_BAD))
def test_sweep_errors(case: str) -> None:
    kw, exc = SWEEP_BAD[case]
    args: Dict[str, Any] = dict(scenario={"reference": {"setpoint": 0.05, "duration": 0.05}}, samples=2)
    args.update(kw)
    with pytest.raises(exc):
        ic.sweep(**args)


def _unused(_: Type[BaseException]) -> None:
    pass
