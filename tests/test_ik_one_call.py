"""solve_ik's one-C-call path for position targets (ccik/ik/compiled.py, csrc/ccik_iksolve.c):
the same IKResult as the Python path around one C call per start, checked against FK and the
limits, the same errors, and safe from several threads."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ccik
from ccik.ik.context import context
from ccik.ik.solve import DEFAULT_RESTARTS, Q0_TOL, solve_ik_loop, solve_ik
from ccik.ik.targets import PositionTarget

from conftest import random_lengths, run_in_threads

DEFAULTS = dict(solver="lm", orientation_weight=None, q_rest=None, redundancy="rest", restarts=DEFAULT_RESTARTS,
                seed=0, max_iter=100, time_limit=1.0, tol_position=1e-6, tol_orientation=1e-6, posture_weight=1e-2,
                posture_iterations=15, backend="auto")
FIELDS = ("success", "position_error", "orientation_error", "iterations", "restarts", "status", "solver", "backend")


def python_path(model, target, q0=None, **options):
    """solve_ik's path around one C call per start (every option through the Python checks)."""
    o = {**DEFAULTS, **options}
    return solve_ik_loop(model, target, q0, o["solver"], o["orientation_weight"], o["q_rest"], o["redundancy"],
                  o["restarts"], o["seed"], o["max_iter"], o["time_limit"], o["tol_position"], o["tol_orientation"],
                  o["posture_weight"], o["posture_iterations"], o["backend"], 0.0)


def assert_same(a, b):
    assert np.array_equal(a.q, b.q)
    if a.pressures is None:
        assert b.pressures is None
    else:
        assert np.array_equal(a.pressures, b.pressures)
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), (f, x, y)


@pytest.fixture(scope="module")
def model():
    m = ccik.make_model(ccik.load_robot("octarm"), "allen")
    if m._kernels is None:
        pytest.skip("no compiled kernels (no C compiler)")
    solve_ik(m, m.fk(m.robot.rest_lengths)[:3, 3])
    if not context(m).fast:
        pytest.skip("the one-call extension could not be built here")
    return m


def targets(model, n, seed):
    """Reachable targets (FK of in-limit lengths) and, every fourth, one pushed out of reach."""
    rng = np.random.default_rng(seed)
    Q = random_lengths(model.robot, n, rng)
    P = model.fk_batch(Q)[:, :3, 3].copy()
    P[::4] *= 1.6
    return P


def test_one_call_path_equals_python_path_and_fk(model):
    lb, ub = model.robot.feasible_length_bounds.T
    n_fast = len(context(model).plans)
    for p in targets(model, 160, seed=11):
        fast = solve_ik(model, p)
        assert_same(fast, python_path(model, p))
        # independent of both paths: FK at the returned q, and the limits
        assert abs(np.linalg.norm(model.fk(fast.q)[:3, 3] - p) - fast.position_error) <= 1e-12
        assert np.all(fast.q >= lb - 1e-12) and np.all(fast.q <= ub + 1e-12)
        assert fast.success == (fast.position_error <= 1e-6)
    assert len(context(model).plans) >= max(n_fast, 1)  # the calls went through a cached plan


def test_one_call_path_with_options_q0_and_target_objects(model):
    rng = np.random.default_rng(5)
    lb, ub = model.robot.feasible_length_bounds.T
    P = targets(model, 24, seed=12)
    for k, p in enumerate(P):
        q0 = lb + rng.random(lb.size) * (ub - lb)
        options = [dict(), dict(restarts=np.int64(3), seed=7), dict(max_iter=5, restarts=0),
                   dict(posture_weight=0.0, tol_position=np.float64(1e-9)), dict(posture_iterations=0, seed=2)][k % 5]
        assert_same(solve_ik(model, p, q0, **options), python_path(model, p, q0, **options))
        assert_same(solve_ik(model, PositionTarget(p), **options), python_path(model, p, **options))


def test_q0_outside_limits_is_projected_with_the_same_note(model):
    p = targets(model, 1, seed=13)[0]
    lb = model.robot.feasible_length_bounds[:, 0]
    for shift in (0.5 * Q0_TOL, 1e-3):
        q0 = model.robot.rest_lengths.copy()
        q0[0] = lb[0] - shift
        fast, ref = solve_ik(model, p, q0), python_path(model, p, q0)
        assert_same(fast, ref)
        assert ("q0 projected" in fast.status) == (shift > Q0_TOL)


def test_time_limit_and_far_targets_as_before(model):
    far = np.array([0.3, -0.2, 2.0])  # out of reach: every start fails
    fast = solve_ik(model, far, time_limit=1e-9, restarts=5)
    assert_same(fast, python_path(model, far, time_limit=1e-9, restarts=5))
    assert fast.restarts == 0 and "time limit 1e-09 s reached after 1 starts" in fast.status
    huge = np.array([1e300, 0.0, 0.0])  # solved in its direction, distance to the real target
    fast = solve_ik(model, huge, restarts=1)
    assert_same(fast, python_path(model, huge, restarts=1))
    assert fast.position_error > 1e299


def test_bad_input_errors_unchanged_after_valid_calls(model):
    p = targets(model, 1, seed=14)[0]
    solve_ik(model, p, restarts=1, max_iter=50)  # a cached plan must not let these through
    cases = [
        (dict(restarts=True), "restarts must be a whole number"),
        (dict(restarts=-1), "restarts must be non-negative"),
        (dict(max_iter=1.5), "max_iter must be an integer"),
        (dict(max_iter=0), "max_iter must be positive"),
        (dict(time_limit=math.nan), "time_limit must be positive and finite"),
        (dict(tol_position=0.0), "tol_position must be positive"),
        (dict(seed=-1), "seed must be a non-negative integer"),
        (dict(seed=True), "seed must be a non-negative integer"),
        (dict(solver="newton"), "unknown solver 'newton'"),
        (dict(backend="gpu"), "unknown backend 'gpu'"),
        (dict(redundancy="none"), "redundancy must be 'rest' or 'q0'"),
        (dict(restarts=[1]), "restarts must be a whole number"),
    ]
    for options, message in cases:
        with pytest.raises(ValueError, match=message):
            solve_ik(model, p, **options)
    for target, message in ((np.array([np.nan, 0.0, 0.1]), "must be finite"), (np.zeros(2), "shape"),
                            (["a", 0, 0], "target")):
        with pytest.raises(ValueError, match=message):
            solve_ik(model, target)
    with pytest.raises(ValueError, match=r"q0 must have shape \(9,\)"):
        solve_ik(model, p, np.zeros(8))
    with pytest.raises(ValueError, match="q0 must be finite"):
        solve_ik(model, p, np.full(9, np.inf))


def test_threads_sharing_a_model_get_the_serial_results(model):
    P = targets(model, 64, seed=15)
    serial = [solve_ik(model, p) for p in P]
    threaded = run_in_threads(lambda i: solve_ik(model, P[i]), len(P), n_threads=4)
    for a, b in zip(serial, threaded):
        assert_same(a, b)


def test_sum_constrained_robot_same_as_python_path():
    m = ccik.make_model(ccik.load_robot("tdcr2"), "allen")
    if m._kernels is None:
        pytest.skip("no compiled kernels (no C compiler)")
    Q = random_lengths(m.robot, 12, np.random.default_rng(16))
    A, b = m.robot.sum_constraints()
    assert A.shape[0] > 0  # the case with sum rows: q0 takes the Python path, no q0 the C path
    for q in Q:
        q = q.copy()
        for row, rhs in zip(A, b):  # onto the sums, for a reachable target
            S = np.flatnonzero(row)
            q[S] += (rhs - row @ q) / row[S].sum()
        p = m.fk(q, allow_outside_limits=True)[:3, 3]
        assert_same(solve_ik(m, p), python_path(m, p))
        assert_same(solve_ik(m, p, m.robot.rest_lengths), python_path(m, p, m.robot.rest_lengths))


def test_strided_targets_and_starts_take_the_one_call_path(model, monkeypatch):
    """Rows of a pose stack (T[:, :3, 3]) are strided views: they are served by the C call too."""
    import ccik.ik.solve as solve_module

    rng = np.random.default_rng(17)
    Q = random_lengths(model.robot, 8, rng)
    P = model.fk_batch(Q)[:, :3, 3]  # (N, 3) view, rows not contiguous
    Q0 = np.asfortranarray(random_lengths(model.robot, 8, rng))  # rows strided
    assert not P[0].flags.c_contiguous and not Q0[0].flags.c_contiguous
    expected = [python_path(model, p.copy(), q0.copy()) for p, q0 in zip(P, Q0)]

    def python_loop(*args, **kwargs):
        raise AssertionError("took the Python loop")

    monkeypatch.setattr(solve_module, "solve_ik_loop", python_loop)
    for p, q0, ref in zip(P, Q0, expected):
        assert_same(solve_ik(model, p, q0), ref)
