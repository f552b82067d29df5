"""The resolved-rate controller on tdcr4 (four routed tendons per section): a circle tracked to
≤ 10 µm RMS with every step solved and the consistency rows and arc lengths held to 1e-12."""

import math

import numpy as np

from ccik.control import ResolvedRateController, load_trajectory
from ccik.control.limits import LinearConstraint, robot_limits
from ccik.control.tracking import track
from ccik.model import make_model
from ccik.robot_file import load_robot


def test_tdcr4_limits_carry_the_rows_as_equalities():
    robot = load_robot("tdcr4")
    A, b = robot.sum_constraints()
    rows = [lim for lim in robot_limits(robot) if isinstance(lim, LinearConstraint)]
    assert len(rows) == 1
    C, lo, hi = rows[0].rows()
    assert np.array_equal(C, A) and np.array_equal(lo, b) and np.array_equal(hi, b)


def test_tdcr4_circle_is_tracked_with_the_rows_held():
    robot = load_robot("tdcr4")
    model = make_model(robot, "allen")
    tr = load_trajectory("tdcr4_circle")
    assert tr.robot == "tdcr4"
    res = track(model, tr, ResolvedRateController(model, tr.dt))
    assert res.ok, res.verdict
    assert set(res.statuses) == {"solved"}
    after = res.t >= 1.0
    # the error measured independently: FK of the commanded lengths against the reference
    tips = np.array([model.fk(q)[:3, 3] for q in res.q[1:]])
    ref = np.array([tr.reference(t + tr.dt).position for t in res.t])
    rms = math.sqrt(np.mean(np.sum((tips - ref)[after] ** 2, axis=1)))
    assert rms <= 10e-6
    A, b = robot.sum_constraints()
    assert np.abs(res.q @ A.T - b).max() <= 1e-12
    lb, ub = robot.feasible_length_bounds.T
    assert np.all(res.q >= lb - 1e-12) and np.all(res.q <= ub + 1e-12)
