"""ImmServo, VelocityProfile and RobustTracker."""

from __future__ import annotations

import numpy as np
import pytest

import imm_control as ic


def test_defaults_and_params() -> None:
    s = ic.ImmServo()
    p = s.params
    assert p["kv"] == 100.0 and p["mt"] == 50.0 and len(p) == 15
    s2 = ic.ImmServo(mt=60.0)
    assert s2.params["mt"] == 60.0
    assert "ImmServo(" in repr(s2)


def test_derivative_and_jacobian_match_finite_differences() -> None:
    s = ic.ImmServo()
    x = np.array([100.0, 4e6, 0.02, 0.08])
    u = 1.2
    a, b = s.jacobians(x, u)
    assert a.shape == (4, 4) and b.shape == (4, 1)
    f0 = s.derivative(x, u)
    assert f0.shape == (4,) and f0.dtype == np.float64
    for j in range(4):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(4)
        e[j] = h
        fd = (s.derivative(x + e, u) - s.derivative(x - e, u)) / (2 * h)
        assert np.allclose(a[:, j], fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(a)))
    fdu = (s.derivative(x, u + 1e-6) - s.derivative(x, u - 1e-6)) / 2e-6
    assert np.allclose(b[:, 0], fdu, rtol=1e-7)


def test_step_is_rk4() -> None:
    s = ic.ImmServo()
    x = np.array([100.0, 4e6, 0.02, 0.08])
    u, h = 1.0, 1e-5
    k1 = s.derivative(x, u)
    k2 = s.derivative(x + h / 2 * k1, u)
    k3 = s.derivative(x + h / 2 * k2, u)
    k4 = s.derivative(x + h * k3, u)
    expect = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.allclose(s.step(x, u, h), expect, rtol=1e-12)


def test_profile_and_flat_reference() -> None:
    p = ic.VelocityProfile.vd1()
    assert p.duration > 1.0 and p.stroke > 0.0
    y = p.sample(0.5)
    assert y.shape == (5,)
    s = ic.ImmServo()
    xd, dxd, ud = s.flat_reference(y)
    # the flat inverse is exact: f(x_d, u_d) = dx_d/dt
    assert np.allclose(s.derivative(xd, ud), dxd, rtol=1e-9, atol=1e-6)
    sp = ic.VelocityProfile.setpoint(0.05, 0.3)
    assert sp.duration == pytest.approx(0.3)
    with pytest.raises(ic.ScenarioError):
        ic.VelocityProfile.multi_stage([(-1.0, 0.01)])


@pytest.mark.parametrize("policy", ["every_tick", "warm", "frozen", "every_k", "schedule"])
def test_tracker_closed_loop_tracks(policy: str) -> None:
    plant = ic.ImmServo()
    t = ic.RobustTracker(plant, policy=policy)
    prof = ic.VelocityProfile.setpoint(0.05, 0.2)
    ts, h = 5e-4, 1e-4
    x, _, _ = plant.flat_reference(prof.sample(0.0))
    statuses = set()
    err = 0.0
    for k in range(int(0.2 / ts)):
        y = prof.sample(k * ts)
        out = t.update(x, y)
        statuses.add(out["status"])
        assert 0.0 <= out["u"] <= 3.14 and out["gain"].shape == (4,)
        xr, _, _ = t.reference(y)
        if k * ts > 0.1:
            err = max(err, abs(x[3] - xr[3]))
        for _ in range(5):
            x = plant.step(x, out["u"], h)
    assert err < 2e-3  # m/s, well under 5 % of the 50 mm/s setpoint
    assert t.ticks == int(0.2 / ts) and t.riccati_failures == 0
    assert statuses <= {"solved", "refined", "reused", "frozen", "scheduled"}


def test_tracker_tuple_reference_and_fault() -> None:
    t = ic.RobustTracker()
    prof = ic.VelocityProfile.vd1()
    ref = t.reference(prof.sample(0.1))
    out = t.update(ref[0], ref)
    assert out["measurement_ok"]
    bad = t.update([np.nan, 0.0, 0.0, 0.0], ref)
    assert bad["status"] == "measurement_fault" and not bad["measurement_ok"]
    t.reset()
    assert np.allclose(t.gain, t.design_gain)
