"""Huge finite references: the step is the saturated step (the tip task's commanded rate clipped
in the assembled Function, ccik.control.assemble), with status solved, on every backend."""

import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

import ccik
from ccik.control import ResolvedRateController


def _backends():
    out = ["ccik", "osqp"]
    try:
        import daqp  # noqa: F401

        out.append("daqp")
    except ImportError:
        pass
    return out


@pytest.mark.parametrize("solver", _backends())
def test_huge_reference_gives_the_saturated_step(allen, octarm, solver):
    lo, hi = octarm.length_limits.T
    q = lo + (hi - lo) * np.array([0.4, 0.6, 0.5, 0.3, 0.55, 0.7, 0.45, 0.5, 0.62])
    T, J = allen.fk_jacobian(q)
    d = np.array([0.3, 0.5, -0.2]) / np.linalg.norm([0.3, 0.5, -0.2])
    c = ResolvedRateController(allen, 0.01, solver=solver)
    rate = np.minimum(octarm.length_rate_limits, octarm.pressure_rate_limits *
                      np.repeat([sec.actuator.gain for sec in octarm.sections], 3)) * 0.01
    box = np.vstack([np.clip(lo - q, -rate, rate), np.clip(hi - q, -rate, rate)])  # from the robot data
    # independent reference: the (damped) box-constrained least squares for a target 100 m away
    a = 0.01 * (0.5 / 0.01) * 100.0 * d
    lam = c.tuning.damping
    A = np.vstack([J[:3], math.sqrt(lam) * np.eye(9)])
    ref = lsq_linear(A, np.concatenate([a, np.zeros(9)]), bounds=(box[0], box[1]), tol=1e-12).x
    move_ref = J[:3] @ ref
    for dist in (1e20, 1e50, 1e300):
        c.reset()
        s = c.step(q, T[:3, 3] + dist * d)
        assert s.ok, (dist, s.status)
        move = J[:3] @ s.dq
        assert move @ d >= 0.95 * (move_ref @ d) > 0
        cos = move @ move_ref / (np.linalg.norm(move) * np.linalg.norm(move_ref))
        assert cos > 0.99, (dist, cos)
        assert np.all(s.dq >= box[0] - 1e-12) and np.all(s.dq <= box[1] + 1e-12)


def test_measured_tip_far_away_gives_the_same_saturated_step_on_every_backend(allen, octarm):
    """A measured tip pose 1e6 .. 1e300 m away (the reference at the model's tip): the error is
    huge and finite, the step saturated; every backend takes the same step (the Python backends
    lost it to rounding, T_p + f·e = T_p, before the task was posed at the measured tip)."""
    q = octarm.rest_lengths * 1.05
    T = allen.fk(q)
    J = allen.jacobian(q)[:3]
    for x in (1e6, 1e15, 1e300):
        Tm = T.copy()
        Tm[0, 3] = x
        moves = {}
        for solver in _backends():
            st = ResolvedRateController(allen, 0.01, solver=solver).step(q, T[:3, 3], tip_pose=Tm)
            assert st.status == "solved", (x, solver, st.status)
            moves[solver] = J @ st.dq
        ref = moves["ccik"]
        assert ref[0] < -1e-2  # towards -x at the saturated rate
        for solver, m in moves.items():
            np.testing.assert_allclose(m, ref, rtol=0, atol=1e-9, err_msg=f"{solver} at x = {x:g}")


@pytest.mark.parametrize("solver", _backends())
def test_huge_pose_reference_is_solved(allen, octarm, solver):
    lo, hi = octarm.length_limits.T
    q = lo + (hi - lo) * np.array([0.4, 0.6, 0.5, 0.3, 0.55, 0.7, 0.45, 0.5, 0.62])
    T = allen.fk(q)
    far = T.copy()
    far[:3, 3] += [1e60, -2e60, 0.5e60]
    c = ResolvedRateController(allen, 0.01, solver=solver)
    s = c.step(q, far)
    assert s.ok and np.all(np.isfinite(s.q_next)) and s.position_error > 1e59


@pytest.mark.parametrize("solver", [b for b in _backends() if b != "osqp"])
def test_huge_reference_on_tendon_arm_with_sums(tdcr2, solver):
    """tdcr2 (inextensible: sum rows): a 1e50 m reference moves the tip as a 10 m one does
    (both saturate the rate limits), not sideways."""
    m = ccik.make_model(tdcr2, "allen")
    q = tdcr2.rest_lengths + np.r_[1e-3, -1e-3, 0, 5e-4, 0, -5e-4]
    T, J = m.fk_jacobian(q)
    d = np.array([0.3, 0.5, -0.2]) / np.linalg.norm([0.3, 0.5, -0.2])
    c = ResolvedRateController(m, 0.01, solver=solver)
    near = c.step(q, T[:3, 3] + 10.0 * d)
    mv0 = J[:3] @ near.dq
    for dist in (1e50, 1e150, 1e300):
        c.reset()
        s = c.step(q, T[:3, 3] + dist * d)
        assert s.status == "solved"
        mv = J[:3] @ s.dq
        assert mv @ d == pytest.approx(mv0 @ d, rel=1e-3) and mv @ d > 0
        lateral = np.linalg.norm(mv - (mv @ d) * d)
        assert lateral <= np.linalg.norm(mv0 - (mv0 @ d) * d) * 1.001 + 1e-12
