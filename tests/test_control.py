"""ResolvedRateController: the QP's optimality, the limits (to 1e-9), fallbacks, bad input."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import ccik
from ccik.actuators import PolynomialActuator
from ccik.control import LinearConstraint, Reference, ResolvedRateController
from ccik.control.limits import LimitSet, project, robot_limits
from ccik.control.reference import orientation_error, so3_exp, so3_log

TOL = 1e-9  # [m] lengths, [Pa] pressures


@pytest.fixture(scope="module")
def controllers(allen):
    return {s: ResolvedRateController(allen, 0.01, solver=s, secondary="weighted") for s in ("osqp", "daqp", "ccik")}


def independent_violation(robot, q, q_next, dt):
    """Largest violation of every limit, from the robot description only."""
    b = robot.length_limits
    v = [np.max(b[:, 0] - q_next), np.max(q_next - b[:, 1]),
         np.max(np.abs(q_next - q) - robot.length_rate_limits * dt)]
    if robot.has_pressure.all():
        L0 = robot.rest_lengths
        p_of = lambda x: np.concatenate([s.actuator.pressure(x[3 * i:3 * i + 3] - L0[3 * i])  # noqa: E731
                                         for i, s in enumerate(robot.sections)])
        p, pn = p_of(q), p_of(q_next)
        pl = robot.pressure_limits
        v += [np.max(pl[:, 0] - pn), np.max(pn - pl[:, 1]),
              np.max(np.abs(pn - p) - robot.pressure_rate_limits * dt)]
    S, rhs = robot.sum_constraints()
    if S.shape[0]:
        v.append(np.max(np.abs(S @ q_next - rhs)))
    return max(0.0, max(v))


# --- SO(3) helpers against scipy ------------------------------------------------------------
def test_so3_log_exp_against_scipy():
    rng = np.random.default_rng(1)
    for _ in range(200):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = axis * rng.uniform(0, math.pi - 1e-6)
        R = Rotation.from_rotvec(w).as_matrix()
        assert np.allclose(so3_exp(w), R, atol=1e-14)
        assert np.allclose(so3_log(R), w, atol=1e-9)
    # near π the axis comes from the symmetric part
    w = np.array([0.0, math.pi - 1e-9, 0.0])
    assert np.allclose(so3_log(Rotation.from_rotvec(w).as_matrix()), w, atol=1e-6)
    Ra, Rb = Rotation.random(2, random_state=3).as_matrix()
    e = orientation_error(Ra, Rb)
    assert np.allclose(so3_exp(e) @ Rb, Ra, atol=1e-12)


# --- QP optimality, checked independently ------------------------------------------------------
def _cost_gradient(model, q, ref, dq, w, dt):
    """∇ of ½‖J dq − dt v*‖² + ½λ‖dq‖² + ½μ‖q + dq − q_rest‖² written from the issue's formula."""
    T, J = model.fk(q), model.jacobian(q)
    e = ref.position - T[:3, 3]
    v = ref.velocity + w.gain * e
    Jt = J[:3]
    return w.position_weight * Jt.T @ (Jt @ dq - dt * v) + w.damping * dq + w.rest_weight * (q + dq - w.q_rest)


@pytest.mark.parametrize("solver", ["daqp", "osqp", "ccik"])
def test_step_satisfies_kkt(octarm, allen, controllers, solver):
    """The single weighted QP (secondary="weighted"), box only (octarm): at the optimum each gradient entry is ≥ 0 at a lower bound, ≤ 0 at an
    upper bound and 0 when free. Bounds rebuilt from the robot data. OSQP's answer is certified
    (its active set solved exactly) before it counts as solved."""
    ctrl = controllers[solver]
    rng = np.random.default_rng(2)
    b = octarm.feasible_length_bounds
    dt = ctrl.dt
    rate = np.minimum(octarm.length_rate_limits, octarm.pressure_rate_limits *
                      np.repeat([s.actuator.gain for s in octarm.sections], 3)) * dt
    for _ in range(30):
        q = b[:, 0] + rng.random(9) * (b[:, 1] - b[:, 0])
        ref = Reference(allen.fk(q)[:3, 3] + rng.normal(scale=0.01, size=3), velocity=rng.normal(scale=0.05, size=3))
        step = ctrl.step(q, ref)
        assert step.status == "solved"
        lo = np.maximum(b[:, 0] - q, -rate)
        hi = np.minimum(b[:, 1] - q, rate)
        g = _cost_gradient(allen, q, ref, step.dq, ctrl.tuning, dt)
        scale = np.abs(g).max() + 1e-12
        at_lo, at_hi = step.dq <= lo + 1e-12, step.dq >= hi - 1e-12
        free = ~(at_lo | at_hi)
        assert np.all(g[at_lo] >= -1e-7 * scale)
        assert np.all(g[at_hi] <= 1e-7 * scale)
        assert np.all(np.abs(g[free]) <= 1e-7 * scale)


def test_osqp_equals_exact(octarm, allen, controllers):
    """The OSQP step, certified, is the exact QP optimum: equal to daqp's to rounding, over
    states, references and velocities that make length, pressure and rate bounds active (and
    starts just outside the limits)."""
    ctrl = controllers["osqp"]
    rng = np.random.default_rng(8)
    b = octarm.feasible_length_bounds
    rate = np.minimum(octarm.length_rate_limits, octarm.pressure_rate_limits *
                      np.repeat([s.actuator.gain for s in octarm.sections], 3)) * ctrl.dt
    active = 0
    for k in range(60):
        q = b[:, 0] - 0.001 + rng.random(9) * (b[:, 1] - b[:, 0] + 0.002)
        T = allen.fk(q, allow_outside_limits=True)  # some states slightly outside on purpose
        R = Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix() @ T[:3, :3] if k % 3 == 0 else None
        ref = Reference(T[:3, 3] + rng.normal(scale=[2e-4, 2e-3, 2e-2][k % 3], size=3), R,
                        rng.normal(scale=0.05, size=3))
        a, e = ctrl.step(q, ref), controllers["daqp"].step(q, ref)
        assert a.status == e.status and a.ok
        lo = np.clip(b[:, 0] - q, -rate, rate)  # the box, from the robot data
        hi = np.clip(b[:, 1] - q, -rate, rate)
        active += np.any((e.dq <= lo + 1e-15) | (e.dq >= hi - 1e-15))
        assert np.abs(a.dq - e.dq).max() <= 1e-12  # [m]
    assert active >= 20  # the bounds do matter in these steps


def test_qp_matches_formula(octarm, allen, controllers):
    """H and g equal the issue's cost written out with numpy (pose reference)."""
    ctrl = controllers["daqp"]
    q = octarm.rest_lengths + np.array([0.03, 0.01, 0, 0.02, 0, 0.01, 0, 0.01, 0])
    T, J = allen.fk(q), allen.jacobian(q)
    R_ref = Rotation.from_rotvec([0.01, -0.02, 0.005]).as_matrix() @ T[:3, :3]
    ref = Reference(T[:3, 3] + [0.001, 0, 0], R_ref, [0.01, 0, 0], [0, 0.1, 0])
    qp = ctrl.qp(q, ref)  # secondary="weighted": the posture term is in this QP
    w = ctrl.tuning
    W = np.diag([w.position_weight] * 3 + [w.orientation_weight] * 3)
    eo = Rotation.from_matrix(R_ref @ T[:3, :3].T).as_rotvec()
    v = np.r_[ref.velocity + w.gain * (ref.position - T[:3, 3]), ref.angular_velocity + w.orientation_gain * eo]
    H = J.T @ W @ J + (w.damping + w.rest_weight) * np.eye(9)
    g = -ctrl.dt * J.T @ W @ v + w.rest_weight * (q - w.q_rest)
    assert np.allclose(qp.H, H, rtol=1e-13, atol=1e-12)
    assert np.allclose(qp.g, g, rtol=1e-12, atol=1e-18)


# --- limits with hypothesis --------------------------------------------------------------------
def _robot_variant(robot, length_scale, rate_scale, prate_scale):
    import dataclasses

    sections = []
    for s in robot.sections:
        lo, hi = np.array(s.length_limits)[0]
        kw = dict(length_limits=(lo, lo + (hi - lo) * length_scale), length_rate_limit=s.length_rate_limit * rate_scale)
        if s.actuator is not None:
            kw["actuator"] = dataclasses.replace(s.actuator, pressure_rate_limit=s.actuator.pressure_rate_limit * prate_scale)
        sections.append(dataclasses.replace(s, **kw))
    return dataclasses.replace(robot, sections=sections)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), length_scale=st.floats(0.3, 1.0), rate_scale=st.floats(0.05, 3.0),
       prate_scale=st.floats(0.05, 3.0), outside=st.floats(0.0, 0.02), solver=st.sampled_from(["osqp", "daqp"]),
       pose=st.booleans())
@pytest.mark.slow
def test_limits_hold_for_random_states_references_limits(octarm, seed, length_scale, rate_scale, prate_scale,
                                                          outside, solver, pose):
    robot = _robot_variant(octarm, length_scale, rate_scale, prate_scale)
    model = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(model, 0.01, solver=solver)
    rng = np.random.default_rng(seed)
    b = robot.feasible_length_bounds
    q = b[:, 0] - outside + rng.random(9) * (b[:, 1] - b[:, 0] + 2 * outside)  # some starts outside
    T = model.fk(q, allow_outside_limits=True)
    R = Rotation.from_rotvec(rng.normal(scale=0.3, size=3)).as_matrix() @ T[:3, :3] if pose else None
    ref = Reference(T[:3, 3] + rng.normal(scale=0.05, size=3), R, rng.normal(scale=0.1, size=3))
    for _ in range(3):
        step = ctrl.step(q, ref)
        inside_before = np.all((q >= b[:, 0]) & (q <= b[:, 1]))
        viol_before = np.maximum(b[:, 0] - q, q - b[:, 1]).clip(min=0)
        viol_after = np.maximum(b[:, 0] - step.q_next, step.q_next - b[:, 1]).clip(min=0)
        # rates always hold; bounds hold when starting inside, otherwise never further out
        assert np.all(np.abs(step.dq) <= robot.length_rate_limits * 0.01 + TOL)
        if inside_before:
            assert independent_violation(robot, q, step.q_next, 0.01) <= TOL
        else:
            assert np.all(viol_after <= viol_before + TOL)
        q = step.q_next


@pytest.mark.slow
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), solver=st.sampled_from(["osqp", "daqp"]))
def test_inextensible_sums_hold(tdcr2, seed, solver):
    model = ccik.make_model(tdcr2, "allen")
    ctrl = ResolvedRateController(model, 0.01, solver=solver)
    rng = np.random.default_rng(seed)
    L0 = tdcr2.rest_lengths
    # bent configurations with exact sums (l_k = s − θ d cos(ψ_k − β))
    q = np.concatenate([L0[3 * i] - rng.uniform(0, 0.6) * s.radius * np.cos(s.actuator_angles - rng.uniform(0, 6.3))
                        for i, s in enumerate(tdcr2.sections)])
    ref = Reference(model.fk(q)[:3, 3] + rng.normal(scale=0.002, size=3))
    for _ in range(5):
        step = ctrl.step(q, ref)
        assert independent_violation(tdcr2, q, step.q_next, 0.01) <= TOL
        q = step.q_next


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["daqp", "osqp", "ccik"])
def test_polynomial_actuator_pressure_rate_is_exact(solver):
    """Nonlinear actuators: the pressure-rate box depends on q (dynamic limits)."""
    act = PolynomialActuator((1.5e-7, 2e-13), pressure_limits=(0, 6e5), pressure_rate_limit=2e5)
    sec = lambda L: ccik.Section(rest_length=L, radius=0.03, actuator=act, length_rate_limit=1.0)  # noqa: E731
    robot = ccik.Robot([sec(0.3), sec(0.28)], name="poly")
    model = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(model, 0.01, solver=solver)
    rng = np.random.default_rng(5)
    b = robot.feasible_length_bounds
    for _ in range(30):
        q = b[:, 0] + rng.random(6) * (b[:, 1] - b[:, 0])
        ref = Reference(model.fk(q)[:3, 3] + rng.normal(scale=0.05, size=3))
        step = ctrl.step(q, ref)
        assert independent_violation(robot, q, step.q_next, 0.01) <= TOL
        if step.pressures is not None:  # the nonlinear map at q_next
            assert np.allclose(step.pressures, robot.pressures_from_lengths(step.q_next), rtol=1e-12, atol=1e-6)


# --- fallbacks, outside-limit starts, bad input ------------------------------------------------
def test_infeasible_user_rows_are_refused(octarm, allen):
    """Rows no lengths within the limits can meet are refused at construction (the controller
    would drive the arm to its limits for ever); rows that can be met are accepted, even at the
    boundary of what the limits allow."""
    C = np.ones((1, 9))
    top = float(octarm.feasible_length_bounds[:, 1].sum())
    for solver in ("ccik", "osqp", "daqp"):
        with pytest.raises(ValueError, match="no actuator lengths within the length limits"):
            ResolvedRateController(allen, 0.01, solver=solver, constraints=[LinearConstraint(C, [100.0], [np.inf])])
        with pytest.raises(ValueError, match="no actuator lengths"):
            ResolvedRateController(allen, 0.01, solver=solver, constraints=[LinearConstraint(C, [top + 1e-6], [np.inf])])
        ResolvedRateController(allen, 0.01, solver=solver, constraints=[LinearConstraint(C, [top - 1e-6], [np.inf])])


def test_user_rows_are_respected(octarm, allen):
    C = np.zeros((1, 9))
    C[0, 0] = 1.0  # q⁺_0 ≤ q_0 + 0.2 mm
    q = octarm.rest_lengths + 0.02
    ctrl = ResolvedRateController(allen, 0.01, solver="daqp", constraints=[LinearConstraint(C, [-np.inf], [q[0] + 2e-4])])
    step = ctrl.step(q, allen.fk(q + 0.005)[:3, 3])
    assert step.status == "solved" and step.q_next[0] <= q[0] + 2e-4 + 1e-12


def test_outside_limit_start_moves_back(octarm, allen, controllers):
    b = octarm.feasible_length_bounds
    q = octarm.rest_lengths + 0.02
    q[0] = b[0, 0] - 0.005  # 5 mm below its lower limit (0 psi)
    q[4] = b[4, 1] + 0.0005  # 0.5 mm above its upper limit
    rate = octarm.length_rate_limits * 0.01
    for solver, ctrl in controllers.items():
        x = q.copy()
        for k in range(10):
            step = ctrl.step(x, allen.fk(q, allow_outside_limits=True)[:3, 3])  # q outside on purpose
            assert step.status in ("recovering", "solved", "inaccurate", "max_iter")
            if x[0] < b[0, 0] - rate[0]:  # far out: back at exactly the full rate
                assert step.q_next[0] == x[0] + rate[0]
            else:  # within one step: back inside
                assert b[0, 0] <= step.q_next[0] <= x[0] + rate[0]
            assert step.q_next[4] <= b[4, 1] + 1e-15  # within one step (0.5 mm < 1 mm)
            x = step.q_next
        assert independent_violation(octarm, x, x, 0.01) <= TOL


def test_model_failure_is_a_status(octarm):
    jones = ccik.make_model(octarm, "jones")
    ctrl = ResolvedRateController(jones, 0.01)
    step = ctrl.step(octarm.rest_lengths, [0.0, 0.0, 0.8])  # straight: Jones's Jacobian is singular
    assert step.status == "model_error"
    assert np.array_equal(step.q_next, octarm.rest_lengths)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_inf_raise(octarm, controllers, bad):
    ctrl = controllers["osqp"]
    q = octarm.rest_lengths.copy()
    qb = q.copy()
    qb[3] = bad
    with pytest.raises(ValueError, match="q must be"):
        ctrl.step(qb, [0, 0, 0.8])
    with pytest.raises(ValueError, match="reference position"):
        ctrl.step(q, [0, bad, 0.8])
    with pytest.raises(ValueError, match="velocity"):
        ctrl.step(q, Reference([0, 0, 0.8], velocity=[0, 0, bad]))
    T = np.eye(4)
    T[0, 3] = bad
    with pytest.raises(ValueError, match="tip_pose"):
        ctrl.step(q, [0, 0, 0.8], tip_pose=T)


def test_bad_arguments(allen, octarm):
    with pytest.raises(ValueError, match="q must have shape"):
        ResolvedRateController(allen, 0.01).step(np.ones(8), [0, 0, 1])
    with pytest.raises(ValueError, match="dt"):
        ResolvedRateController(allen, 0.0)
    with pytest.raises(ValueError, match="unknown option"):
        ResolvedRateController(allen, 0.01, gian=3)
    with pytest.raises(ValueError, match="overshoot"):
        ResolvedRateController(allen, 0.01, gain=200.0)
    with pytest.raises(ValueError, match="not installed"):
        ResolvedRateController(allen, 0.01, solver="no_such_solver")
    with pytest.raises(ValueError, match="solver_options for 'osqp' refused"):
        ResolvedRateController(allen, 0.01, solver="osqp", solver_options={"eps": 1})


def test_project_against_qp(tdcr2):
    """The exact projection onto box ∩ sums equals the QP min ½‖x − y‖² solved by daqp."""
    import qpsolvers

    rng = np.random.default_rng(6)
    L = LimitSet(robot_limits(tdcr2), 6, 0.01)
    for _ in range(50):
        box = np.sort(rng.normal(scale=1e-4, size=(2, 6)), axis=0)
        y = rng.normal(scale=2e-4, size=6)
        t = np.array([rng.uniform(box[0, :3].sum(), box[1, :3].sum()), rng.uniform(box[0, 3:].sum(), box[1, 3:].sum())])
        x = project(y, box, L.groups, t)
        ref = qpsolvers.solve_qp(np.eye(6), -y, A=L.S, b=t, lb=box[0], ub=box[1], solver="daqp")
        assert np.allclose(x, ref, atol=1e-15)
        assert np.all(x >= box[0]) and np.all(x <= box[1])
        assert np.allclose(L.S @ x, t, atol=1e-18)
