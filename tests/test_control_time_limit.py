"""The step's time limit: a qpsolvers backend that hangs gives status "error" and the fallback
step at the limit, through the watchdog or the check after the call; solvers get their own limit."""

import threading
import time

import numpy as np
import pytest
import qpsolvers
from qpsolvers.solvers import solve_function as SOLVE_FUNCTION

import ccik
from ccik.control import ResolvedRateController
from ccik.control import qp as qpmod

from test_control import TOL, independent_violation


@pytest.fixture(scope="module")
def model(octarm):
    return ccik.make_model(octarm, "allen")


@pytest.fixture
def sleepy(monkeypatch):
    """A backend 'sleepy' registered where qpsolvers keeps its solvers: sleeps, then solves as daqp."""
    release = threading.Event()
    calls = []

    def solve(problem, initvals=None, verbose=False, **kwargs):
        calls.append(kwargs)
        release.wait(5.0)  # "hangs" until the test ends (or 5 s)
        return SOLVE_FUNCTION["daqp"](problem, initvals=initvals, verbose=verbose)

    monkeypatch.setitem(SOLVE_FUNCTION, "sleepy", solve)
    monkeypatch.setattr(qpsolvers, "available_solvers", qpsolvers.available_solvers + ["sleepy"])
    yield calls
    release.set()


def _state(model, seed=0):
    rng = np.random.default_rng(seed)
    b = model.robot.feasible_length_bounds
    q = b.mean(axis=1) + 0.3 * (b[:, 1] - b[:, 0]) * rng.uniform(-0.5, 0.5, model.n_actuators)
    return q, model.fk(q)[:3, 3] + np.array([0.01, -0.005, 0.003])


def test_hanging_backend_returns_error_at_the_limit(model, sleepy):
    ctrl = ResolvedRateController(model, 0.01, solver="sleepy", time_limit=0.05)
    q, p = _state(model)
    t0 = time.perf_counter()
    step = ctrl.step(q, p)
    wall = time.perf_counter() - t0
    assert wall < 1.0  # the backend sleeps 5 s
    assert step.status == "error" and not step.ok
    assert np.array_equal(step.dq, np.zeros(model.n_actuators))  # q inside the limits: hold
    assert independent_violation(model.robot, q, step.q_next, 0.01) <= TOL
    # the watchdog refuses new solves while MAX_ABANDONED are still running, at once
    for _ in range(qpmod.MAX_ABANDONED + 1):
        step = ctrl.step(q, p)
        assert step.status == "error"
    t0 = time.perf_counter()
    assert ctrl.step(q, p).status == "error"
    assert time.perf_counter() - t0 < 0.04


def test_in_thread_backend_over_its_limit_is_an_error(model, monkeypatch):
    """daqp runs in the controller's thread (bounded in iterations): an answer past the limit is
    discarded all the same."""
    real = SOLVE_FUNCTION["daqp"]

    def slow(problem, **kwargs):
        time.sleep(0.12)
        return real(problem, **kwargs)

    ctrl = ResolvedRateController(model, 0.01, solver="daqp", time_limit=0.05)
    q, p = _state(model, 1)
    assert ctrl.step(q, p).status == "solved"
    monkeypatch.setitem(SOLVE_FUNCTION, "daqp", slow)
    step = ctrl.step(q, p)
    assert step.status == "error" and np.array_equal(step.dq, np.zeros(model.n_actuators))
    assert independent_violation(model.robot, q, step.q_next, 0.01) <= TOL


def test_backends_get_the_time_left_as_their_own_limit(model, monkeypatch):
    real = SOLVE_FUNCTION["daqp"]
    seen = []

    def spy(problem, **kwargs):
        seen.append(kwargs.get("time_limit"))
        return real(problem, **kwargs)

    monkeypatch.setitem(SOLVE_FUNCTION, "daqp", spy)
    ctrl = ResolvedRateController(model, 0.01, solver="daqp", time_limit=0.3, rest_weight=0.0)
    q, p = _state(model, 2)
    assert ctrl.step(q, p).status == "solved"
    assert seen and all(t is not None and 0 < t <= 0.3 for t in seen)
    assert ResolvedRateController(model, 0.01).time_limit == 1.0  # max(dt, 1 s)
    assert ResolvedRateController(model, 2.0, gain=0.1, posture_gain=0.1).time_limit == 2.0


def test_time_limit_option_is_checked(model):
    for bad in (0, -1, float("nan"), "fast"):
        with pytest.raises(ValueError, match="time_limit"):
            ResolvedRateController(model, 0.01, solver="daqp", time_limit=bad)


def test_osqp_over_its_limit_is_an_error(model):
    """solver="osqp": OSQP gets the time left as its own limit, and a step past the budget is
    "error" with the fallback step."""
    ctrl = ResolvedRateController(model, 0.01, solver="osqp", time_limit=1e-7)
    q, p = _state(model, 3)
    step = ctrl.step(q, p)
    assert step.status == "error" and np.array_equal(step.dq, np.zeros(model.n_actuators))
    assert independent_violation(model.robot, q, step.q_next, 0.01) <= TOL
    assert ResolvedRateController(model, 0.01, solver="osqp").step(q, p).status == "solved"


def test_a_solver_option_time_limit_is_the_solvers_own(model, monkeypatch):
    """solver_options={"time_limit": ...} goes to the solver as given; the step's budget stays."""
    real = SOLVE_FUNCTION["daqp"]
    seen = []

    def spy(problem, **kwargs):
        seen.append(kwargs.get("time_limit"))
        return real(problem, **kwargs)

    monkeypatch.setitem(SOLVE_FUNCTION, "daqp", spy)
    ctrl = ResolvedRateController(model, 0.01, solver="daqp", time_limit=0.5, solver_options={"time_limit": 0.25})
    q, p = _state(model, 4)
    assert ctrl.step(q, p).status == "solved"
    assert seen and set(seen) == {0.25} and ctrl.time_limit == 0.5
