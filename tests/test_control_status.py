"""Step statuses agree across bindings and backends; q_next stays within the limits even from
a nonsensical state (q = 1e200 m)."""

import numpy as np
import pytest

import ccik
from ccik.control import ResolvedRateController


@pytest.mark.parametrize("robot_name", ["octarm", "tdcr2"])
@pytest.mark.parametrize("solver", ["ccik", "osqp"])
@pytest.mark.parametrize("value", [1e200, 1e-300])
def test_gross_state_gives_error_and_q_next_within_limits(robot_name, solver, value):
    robot = ccik.load_robot(robot_name)
    m = ccik.make_model(robot, "allen")
    c = ResolvedRateController(m, 0.01, solver=solver)
    q = np.full(c.n, value)
    s = c.step(q, m.fk(robot.rest_lengths)[:3, 3])
    assert s.status == "error" and not s.ok
    b = robot.feasible_length_bounds
    assert np.all(s.q_next >= b[:, 0] - 1e-12) and np.all(s.q_next <= b[:, 1] + 1e-12)
    S, rhs = robot.sum_constraints()
    if S.shape[0]:
        assert np.abs(S @ s.q_next - rhs).max() <= 1e-12
