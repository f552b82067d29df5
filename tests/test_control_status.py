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


def _random_mixed_arm(seed):
    """The random mixed (extensible + inextensible) arm of the issue-11 review (seed 4: daqp
    said "infeasible" at state 16, where δq = 0 is feasible)."""
    rng = np.random.default_rng(seed)
    secs = []
    for _ in range(rng.integers(2, 4)):
        L0 = rng.uniform(0.03, 0.2)
        ext = bool(rng.random() < 0.5)
        secs.append(ccik.Section(rest_length=L0, radius=L0 * rng.uniform(0.05, 0.15), offset=rng.uniform(0, 2),
                                 extensible=ext, length_limits=(L0 * 0.85, L0 * (1.3 if ext else 1.15)),
                                 length_rate_limit=L0 * rng.uniform(0.1, 0.5)))
    return ccik.Robot(sections=secs), rng


def test_daqp_never_reports_infeasible_when_zero_is_feasible():
    pytest.importorskip("daqp")
    robot, rng = _random_mixed_arm(4)
    m = ccik.make_model(robot, "allen")
    rw, pg = rng.choice([1e-4, 1.0]), rng.choice([0.1, 50.0])
    a = ResolvedRateController(m, 0.01, rest_weight=rw, posture_gain=pg)
    b = ResolvedRateController(m, 0.01, solver="daqp", rest_weight=rw, posture_gain=pg)
    L = a.limits
    checked = 0
    for k in range(60):
        q = L.pos_lo + rng.random(a.n) * (L.pos_hi - L.pos_lo)
        if k % 2:
            q = np.where(rng.random(a.n) < 0.3, L.pos_hi, q)
        if L.S.shape[0]:
            q = q - np.linalg.pinv(L.S) @ (L.S @ q - L.b)
            if np.any(q < L.pos_lo - 1e-12) or np.any(q > L.pos_hi + 1e-12):
                continue
        ref = m.fk(q)[:3, 3] + rng.normal(size=3) * 10 ** rng.uniform(-5, -1)
        x, y = a.step(q, ref), b.step(q, ref)
        assert y.status != "infeasible", k  # δq = 0 is feasible here (q inside, on its sums)
        assert y.ok
        if x.ok:
            np.testing.assert_allclose(y.q_next, x.q_next, atol=1e-8)
        checked += 1
    assert checked > 10


def test_backend_reports_infeasible_only_when_proven():
    from ccik.control.formulation import QP
    from ccik.control.qp import QpsolversBackend

    pytest.importorskip("daqp")
    n = 3
    be = QpsolversBackend("daqp", n, np.ones(n))
    box = np.vstack([-np.ones(n), np.ones(n)])
    S = np.ones((1, n))
    empty = np.zeros((0, n))
    bad = QP(np.eye(n), np.zeros(n), box, S, np.array([5.0]), empty, np.zeros(0), np.zeros(0), np.zeros(3))
    assert be.solve(bad)[1] == "infeasible"  # Σ δq = 5 with |δq_i| ≤ 1: empty
    good = QP(np.eye(n), np.ones(n), box, S, np.array([0.5]), empty, np.zeros(0), np.zeros(0), np.zeros(3))
    dq, st, _ = be.solve(good)
    assert st == "solved" and abs(dq.sum() - 0.5) < 1e-9


@pytest.mark.parametrize("robot_name", ["octarm", "tdcr2"])
def test_osqp_applies_the_posture_stage_and_matches_the_exact_step(robot_name):
    robot = ccik.load_robot(robot_name)
    m = ccik.make_model(robot, "allen")
    c = ResolvedRateController(m, 0.01, solver="osqp")
    exact = ResolvedRateController(m, 0.01)  # compiled exact two-stage step
    L = c.limits
    rng = np.random.default_rng(3)
    for _ in range(15):
        q = L.pos_lo + (0.2 + 0.6 * rng.random(c.n)) * (L.pos_hi - L.pos_lo)
        if L.S.shape[0]:
            q = q - np.linalg.pinv(L.S) @ (L.S @ q - L.b)
        ref = m.fk(q)[:3, 3] + rng.normal(size=3) * 1e-3
        a, b = c.step(q, ref), exact.step(q, ref)
        assert a.status == "solved" and not a.posture_skipped
        np.testing.assert_allclose(a.q_next, b.q_next, atol=1e-9)


def test_posture_skipped_is_flagged_and_counted(octarm):
    from ccik.control import Trajectory, track

    m = ccik.make_model(octarm, "allen")
    c = ResolvedRateController(m, 0.01, solver="osqp")
    solve = c.backend.solve

    def failing_posture(qp, guess=None, deadline=None):  # the posture stage (the tip's rows among its equalities) fails
        if qp.S.shape[0] > c.limits.S.shape[0]:
            return np.zeros(c.n), "error", 0
        return solve(qp, guess, deadline)

    c.backend.solve = failing_posture
    q = octarm.rest_lengths * 1.05
    s = c.step(q, m.fk(q)[:3, 3] + 1e-3)
    assert s.status == "solved" and s.posture_skipped
    p = m.fk(q)[:3, 3]
    tr = Trajectory(name="short", kind="line", duration=1.0, ramp=0.3, params=dict(start=list(p), end=list(p + 1e-3)))
    res = track(m, tr, c, q0=q, check_reachable=False, transient=0.5)
    summ = res.summary(0.5)
    assert summ["posture_skipped_steps"] == len(res.statuses)
    assert "posture stage skipped" in res.verdict


def test_settings_are_fixed_once_built(octarm):
    """dt, weights, limits and their arrays cannot be changed under a built controller (the
    compiled step baked them in), and it is not copied; bad backend settings are refused when
    it is built, not step after step; a damping too small for 1e-9 m is warned about."""
    import copy
    import warnings

    m = ccik.make_model(octarm, "allen")
    c = ResolvedRateController(m, 0.01)
    with pytest.raises(AttributeError, match="fixed when the controller is built"):
        c.dt = 0.02
    for a in (c.tuning.q_rest, c.limits.pos_hi, c.limits.rate_hi, c.scale):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
    with pytest.raises(TypeError, match="build a new one"):
        copy.deepcopy(c)
    assert c.step(octarm.rest_lengths, [0, 0, 0.8]).status == "solved"  # still usable
    for solver, opts, msg in (("osqp", {"max_iter": 0}, "max_iter must be positive"),
                              ("osqp", {"eps_abs": -1.0}, "tolerances non-negative"),
                              ("daqp", {"foo": 1}, "refused by the solver"),
                              ("ccik", {"max_iter": -5}, "max_iter"),
                              ("ccik", {"max_iter": 2.5}, "max_iter")):
        with pytest.raises(ValueError, match=msg):
            ResolvedRateController(m, 0.01, solver=solver, solver_options=opts)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ResolvedRateController(m, 0.01, damping=1e-10)
    assert any("ill-conditioned" in str(x.message) for x in w)
