"""Hypothesis property tests of solve_ik: limits and result invariants for arbitrary targets
(reachable or not) and arbitrary in-limit starts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import ccik
from ccik.ik import solve_ik
from ccik.ik.qp import project

ROBOTS = {}


def model_for(name):
    if name not in ROBOTS:
        ROBOTS[name] = ccik.make_model(ccik.load_robot(name), "allen")
    return ROBOTS[name]


unit = st.floats(0.0, 1.0, allow_nan=False)
coords = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(robot=st.sampled_from(["octarm", "tdcr2"]), u=st.lists(unit, min_size=9, max_size=9),
       s=st.lists(unit, min_size=9, max_size=9), p=st.tuples(coords, coords, coords),
       mode=st.sampled_from(["position", "pose", "random_position"]), backend=st.sampled_from(["c", "numpy"]))
@pytest.mark.slow
def test_result_invariants(robot, u, s, p, mode, backend):
    model = model_for(robot)
    rb = model.robot
    n = rb.n_actuators
    b = rb.feasible_length_bounds
    A, rhs = rb.sum_constraints()
    q0 = project(b[:, 0] + np.array(u[:n]) * (b[:, 1] - b[:, 0]), b[:, 0], b[:, 1], A, rhs)
    q_t = project(b[:, 0] + np.array(s[:n]) * (b[:, 1] - b[:, 0]), b[:, 0], b[:, 1], A, rhs)
    T = model.fk(q_t)
    scale = sum(sec.rest_length for sec in rb.sections)
    target = {"position": T[:3, 3], "pose": T, "random_position": np.array(p) * scale}[mode]
    r = solve_ik(model, target, q0=q0, restarts=1, max_iter=60, backend=backend)
    # limits, always (success or not)
    assert np.all(r.q >= b[:, 0]) and np.all(r.q <= b[:, 1])
    if A.shape[0]:
        assert np.max(np.abs(A @ r.q - rhs)) <= 1e-12
    # reported errors are the true errors at q, and success is exactly the tolerance rule
    Tq = model.fk(r.q)
    pe = np.linalg.norm(Tq[:3, 3] - (target[:3, 3] if mode == "pose" else target))
    assert abs(pe - r.position_error) <= 1e-12 + 1e-9 * pe
    if mode == "pose":
        c = np.clip((np.trace(Tq[:3, :3] @ T[:3, :3].T) - 1) / 2, -1, 1)
        assert abs(math.acos(c) - r.orientation_error) <= 1e-6
        assert r.success == (r.position_error <= 1e-6 and r.orientation_error <= 1e-6)
    else:
        assert r.orientation_error is None
        assert r.success == (r.position_error <= 1e-6)
    assert r.restarts in (0, 1) and r.iterations >= 0 and r.time_s > 0
    assert isinstance(r.status, str) and r.status
    if not r.success:
        assert "m from the target" in r.status
    if rb.has_pressure.all():
        lim = rb.pressure_limits
        assert np.all(r.pressures >= lim[:, 0]) and np.all(r.pressures <= lim[:, 1])
    else:
        assert r.pressures is None


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(x=st.lists(st.floats(-0.2, 0.2, allow_nan=False), min_size=6, max_size=6))
def test_projection_is_feasible_and_nearest(x):
    rb = model_for("tdcr2").robot
    b = rb.feasible_length_bounds
    A, rhs = rb.sum_constraints()
    x0 = rb.rest_lengths + np.array(x) * 0.05
    p = project(x0, b[:, 0], b[:, 1], A, rhs)
    assert np.all(p >= b[:, 0]) and np.all(p <= b[:, 1])
    assert np.max(np.abs(A @ p - rhs)) <= 1e-15
    # nearest: no feasible point (random ones) is closer
    rng = np.random.default_rng(0)
    for _ in range(50):
        y = project(b[:, 0] + rng.random(6) * (b[:, 1] - b[:, 0]), b[:, 0], b[:, 1], A, rhs)
        assert np.linalg.norm(p - x0) <= np.linalg.norm(y - x0) + 1e-12
