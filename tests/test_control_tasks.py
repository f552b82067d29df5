"""Tasks as CasADi objects and the lexicographic stage driver (ResolvedRateController(tasks=...)):
task errors and Jacobians against the model's own FK, backbone and finite differences; the
generic stages against the default controller's hand-written two-stage QP; the backbone-point
task's contraction; a lower stage never moving a higher one's task value; input errors."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.control import ResolvedRateController, load_trajectory
from ccik.compiled import compiler
from ccik.control.tasks import (ActuatorEffort, BackbonePoint, Chain, Posture, TipPointing, TipPose, TipPosition)

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: no compiled QP")
DT = 0.01


@pytest.fixture(scope="module")
def arm():
    robot = ccik.load_robot("octarm")
    return robot, ccik.make_model(robot, "allen")


def inside(robot, rng, spread=0.6):
    lo, hi = robot.length_limits[:, 0], robot.length_limits[:, 1]
    return lo + (hi - lo) * (0.5 + 0.5 * spread * rng.uniform(-1, 1, robot.n_actuators))


def evaluate(model, task, q):
    import casadi as ca

    qs = ca.SX.sym("q", model.n_actuators)
    chain = Chain(model, qs)
    if hasattr(task, "bind"):
        task.bind(chain)
    e = task.error(chain, ca.DM(task.target))
    f = ca.Function("f", [qs], [e, ca.jacobian(e, qs)])
    E, J = f(q)
    return np.array(E).ravel(), np.array(J)


# --- errors and Jacobians against the model ------------------------------------------------------
def test_tip_position_error_and_jacobian_match_the_model(arm):
    robot, model = arm
    q = inside(robot, np.random.default_rng(1))
    task = TipPosition([0.1, -0.05, 0.7])
    e, J = evaluate(model, task, q)
    T, Jm = model.fk_jacobian(q)
    assert np.allclose(e, task.target - T[:3, 3], atol=1e-14)
    assert np.allclose(J, -Jm[:3], atol=1e-12)


def test_backbone_point_matches_the_backbone_and_finite_differences(arm):
    robot, model = arm
    rng = np.random.default_rng(2)
    q = inside(robot, rng)
    task = BackbonePoint(1, 0.5)
    e, J = evaluate(model, task, q)
    # model.backbone with 2 points per section: index 1 + 2·1 + 0 is fraction 0.5 of section 1
    x = model.backbone(q, 2)[1 + 2 * 1]
    assert np.allclose(-e, x, atol=1e-14)
    h = 1e-6
    fd = np.column_stack([(model.backbone(q + h * np.eye(9)[j], 2, allow_outside_limits=True)[3]
                           - model.backbone(q - h * np.eye(9)[j], 2, allow_outside_limits=True)[3]) / (2 * h)
                          for j in range(9)])
    assert np.allclose(-J, fd, atol=1e-7)
    # the end of the last section is the tip
    e_tip, _ = evaluate(model, BackbonePoint(2, 1.0), q)
    assert np.allclose(-e_tip, model.fk(q)[:3, 3], atol=1e-14)


def test_backbone_tangent_is_the_tip_z_axis_at_the_tip(arm):
    robot, model = arm
    q = inside(robot, np.random.default_rng(3))
    task = BackbonePoint(2, 1.0, with_tangent=True, target=np.zeros(3))
    task.set_target(np.zeros(3), (0.0, 0.0, 1.0))
    e, _ = evaluate(model, task, q)
    assert np.allclose((0, 0, 1) - e[3:], model.fk(q)[:3, 2], atol=1e-12)


def test_tip_pose_orientation_error_is_sin_angle_times_axis(arm):
    robot, model = arm
    q = inside(robot, np.random.default_rng(4))
    T = model.fk(q)
    angle, axis = 0.3, np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    Rd = (np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K) @ T[:3, :3]
    target = T.copy()
    target[:3, :3] = Rd
    e, _ = evaluate(model, TipPose(target), q)
    assert np.allclose(e[:3], 0, atol=1e-14)
    assert np.allclose(e[3:], np.sin(angle) * axis, atol=1e-12)


def test_posture_and_effort_errors(arm):
    robot, model = arm
    q = inside(robot, np.random.default_rng(5))
    e, J = evaluate(model, Posture(), q)
    assert np.allclose(e, robot.rest_lengths - q) and np.allclose(J, -np.eye(9))
    e, _ = evaluate(model, ActuatorEffort("pressures"), q)
    assert np.allclose(-e, robot.pressures_from_lengths(q), rtol=1e-12, atol=1e-9)


# --- input errors ------------------------------------------------------------------------------
@pytest.mark.parametrize("build, field", [
    (lambda: BackbonePoint(-1, 0.5), "BackbonePoint.section"),
    (lambda: BackbonePoint(1.5, 0.5), "BackbonePoint.section"),
    (lambda: BackbonePoint(1, 1.5), "BackbonePoint.fraction"),
    (lambda: BackbonePoint(1, float("nan")), "BackbonePoint.fraction"),
    (lambda: BackbonePoint(1, 0.5, target=[0, 0]), "BackbonePoint.target"),
    (lambda: TipPosition([0, 0, np.inf]), "TipPosition.target"),
    (lambda: TipPosition(weight=-1.0), "TipPosition.weight"),
    (lambda: TipPosition(priority=-1), "TipPosition.priority"),
    (lambda: TipPose(np.zeros((3, 3))), "TipPose.target"),
    (lambda: TipPointing((0, 0, 0)), "TipPointing.direction"),
    (lambda: ActuatorEffort("force"), "ActuatorEffort.mode"),
])
def test_bad_task_input_names_the_field(build, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        build()


@needs_cc
def test_backbone_section_out_of_range_is_refused_when_the_controller_is_built(arm):
    _, model = arm
    with pytest.raises(ValueError, match=r"BackbonePoint\.section = 3 is out of range"):
        ResolvedRateController(model, DT, tasks=[BackbonePoint(3, 0.5)])


# --- the stage driver --------------------------------------------------------------------------
@needs_cc
def test_tip_and_posture_stages_reproduce_the_default_controller(arm):
    """The generic assembler + stage driver with [TipPosition, Posture] is the default
    controller's two-stage QP (the tip, then the posture), stated independently."""
    robot, model = arm
    tr = load_trajectory("circle")
    c0 = ResolvedRateController(model, DT)
    c1 = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()])
    q0 = q1 = robot.rest_lengths.copy()
    worst = 0.0
    for t in tr.times()[:300]:
        ref = tr.reference(t)
        s0, s1 = c0.step(q0, ref), c1.step(q1, ref)
        assert s1.status == s0.status == "solved"
        worst = max(worst, float(np.abs(s0.q_next - s1.q_next).max()))
        q0, q1 = s0.q_next, s1.q_next
    assert worst < 1e-10


@needs_cc
def test_backbone_point_alone_contracts_its_error_by_k_dt(arm):
    robot, model = arm
    rng = np.random.default_rng(7)
    task = BackbonePoint(1, 1.0)
    ctrl = ResolvedRateController(model, DT, tasks=[task])
    for _ in range(5):
        q = inside(robot, rng, 0.5)
        q_goal = q + rng.uniform(-2e-3, 2e-3, 9)  # reachable: a nearby configuration, inside the limits
        target = model.backbone(q_goal, 1)[2]  # end of section 1
        task.set_target(target)
        s = ctrl.step(q)
        assert s.status == "solved" and s.limited == []  # no limit binds
        e0 = target - model.backbone(q, 1)[2]
        e1 = target - model.backbone(s.q_next, 1)[2]
        assert np.allclose(s.task_errors[0], e0, atol=1e-14)
        # K·dt = 0.5: e1 = (1 − 0.5)·e0 to first order (second order: ~|δq|²·curvature ≲ 1e-5 m here)
        assert np.linalg.norm(e1 - 0.5 * e0) <= 0.02 * np.linalg.norm(e0)


@needs_cc
def test_second_stage_backbone_point_never_moves_the_tip_task(arm):
    """Tip first, mid-section point second: from the same q the tip motion J δq is the one of the
    tip-only controller (stage 2 keeps stage 1's optimal task value), the tip tracks the circle
    with an RMS error ≤ 10 µm, and the mid-section point reaches its target."""
    robot, model = arm
    tr = load_trajectory("circle")
    mid = BackbonePoint(1, 0.5, priority=1, target=[-0.08, 0.02, 0.45])
    two = ResolvedRateController(model, DT, tasks=[TipPosition(), mid])
    one = ResolvedRateController(model, DT, tasks=[TipPosition()])
    q = robot.rest_lengths.copy()
    tip_err, mid_err = [], []
    for k, t in enumerate(tr.times()):
        ref = tr.reference(t)
        s2 = two.step(q, ref)
        assert s2.status == "solved" and s2.stages_solved == 2
        if k % 50 == 0:
            s1 = one.step(q, ref)
            J = model.jacobian(q)[:3]
            assert np.linalg.norm(J @ (s2.dq - s1.dq)) < 1e-12
        tip_err.append(s2.position_error)
        mid_err.append(np.linalg.norm(s2.task_errors[1]))
        q = s2.q_next
    tip_err = np.array(tip_err)[int(1.0 / DT):]  # after the trajectory's 1 s ramp
    assert np.sqrt(np.mean(tip_err ** 2)) <= 10e-6
    assert mid_err[0] > 0.05 and mid_err[-1] < 1e-6


@needs_cc
def test_step_without_reference_steps_towards_the_current_targets(arm):
    robot, model = arm
    task = TipPosition()
    ctrl = ResolvedRateController(model, DT, tasks=[task, Posture()])
    q = robot.rest_lengths + 0.02
    p = model.fk(q)[:3, 3]
    task.set_target(p + [0.002, 0.0, 0.0])
    a = ctrl.step(q)
    b = ctrl.step(q, p + [0.002, 0.0, 0.0])
    assert np.array_equal(a.q_next, b.q_next)
    assert np.linalg.norm(model.fk(a.q_next)[:3, 3] - p - [0.001, 0, 0]) < 1e-5


@needs_cc
@needs_cc
def test_default_controller_is_the_tip_and_posture_tasks(arm):
    """Without tasks= the controller is TipPosition then Posture (priority 1) with its weights:
    the same steps as tasks=[TipPosition(), Posture()] built explicitly, as a ControlStep."""
    _, model = arm
    ctrl = ResolvedRateController(model, DT)
    explicit = ResolvedRateController(model, DT, tasks=[TipPosition(gain=0.5 / DT), Posture()])
    rng = np.random.default_rng(4)
    q = model.robot.rest_lengths.copy()
    for _ in range(20):
        p = model.fk(q)[:3, 3] + rng.normal(scale=0.01, size=3)
        a, b = ctrl.step(q, p), explicit.step(q, p)
        assert type(a) is ccik.control.ControlStep and type(b) is ccik.control.TaskStep
        assert a.status == b.status == "solved" and np.array_equal(a.dq, b.dq)
        q = a.q_next


# --- user-defined tasks and limits --------------------------------------------------------------
class TipHeight(ccik.control.Task):
    size, n_parameters = 1, 1

    def set_target(self, z):
        self.target = np.array([float(z)])

    def error(self, chain, p):
        return p - chain.tip_pose()[2, 3]


class TipFloor(ccik.control.ConfigurationLimit):
    """h = z_tip − floor ≥ 0 (no inflation): a user-defined configuration-dependent limit."""

    n_parameters = 1

    def margins(self, chain, p):
        import casadi as ca

        return chain.tip_pose()[2, 3] - p[0], ca.SX.zeros(1), ["tip floor"]


class TipCeiling(ccik.control.ConfigurationLimit):
    """h = ceiling − z_tip ≥ 0 (no inflation)."""

    n_parameters = 1

    def margins(self, chain, p):
        import casadi as ca

        return p[0] - chain.tip_pose()[2, 3], ca.SX.zeros(1), ["tip ceiling"]


@needs_cc
def test_user_task_and_user_limit_run_in_the_controller(arm):
    robot, model = arm
    q = robot.rest_lengths + 0.02
    z = model.fk(q)[2, 3]
    task = TipHeight()
    task.set_target(z - 0.05)  # asks for 5 cm down
    floor = TipFloor()
    floor.parameters = np.array([z - 0.001])  # but the tip may go 1 mm down at most
    ctrl = ResolvedRateController(model, DT, tasks=[task], constraints=[floor])
    for _ in range(20):
        s = ctrl.step(q)
        assert s.status == "solved"
        q = s.q_next
        assert model.fk(q)[2, 3] >= z - 0.001 - 1e-12
    assert any("tip floor" in labels for _, labels in s.limited)
    assert model.fk(q)[2, 3] == pytest.approx(z - 0.001, abs=1e-6)


@needs_cc
def test_task_with_a_misshapen_error_is_refused_by_name(arm):
    class Bad(TipHeight):
        size = 2  # but error returns one row

    with pytest.raises(ValueError, match=r"tasks\[0\] \(Bad\)\.error must return a CasADi \(2, 1\) column"):
        ResolvedRateController(arm[1], DT, tasks=[Bad()])


@needs_cc
def test_non_finite_q_raises_and_failed_stages_hold(arm):
    robot, model = arm
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()])
    q = robot.rest_lengths.copy()
    q[2] = np.nan
    with pytest.raises(ValueError, match="q must be finite"):
        ctrl.step(q, [0.0, 0.0, 0.8])
    with pytest.raises(ValueError, match="reference position must be finite"):
        ctrl.step(robot.rest_lengths, [0.0, np.inf, 0.8])
    # limits no step can meet together (the tip 1 m up and 1 m down within one period): status
    # infeasible, hold
    floor, ceiling = TipFloor(), TipCeiling()
    q = robot.rest_lengths + 0.02
    floor.parameters = np.array([model.fk(q)[2, 3] + 1.0])
    ceiling.parameters = np.array([model.fk(q)[2, 3] - 1.0])
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[floor, ceiling])
    s = ctrl.step(q, [0.0, 0.0, 0.8])
    assert s.status == "infeasible" and not s.ok
    assert np.array_equal(s.q_next, q) and s.stages_solved == 0


@pytest.mark.slow
@needs_cc
def test_tracking_with_a_plant_feeds_the_measured_tip_to_the_tip_task(arm):
    """track() with a plant passes the measured tip pose; the tip task's error is then the
    measured one: a plant that is the same model gives the model-only run's errors."""
    robot, model = arm
    tr = load_trajectory("circle")
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()])
    plain = ccik.track(model, tr, ctrl)
    same = ccik.track(model, tr, ctrl, plant=ccik.control.make_plant(robot, "allen"))
    assert plain.ok and same.ok
    assert np.allclose(plain.error, same.error, atol=1e-9)
    q = robot.rest_lengths + 0.02
    T = model.fk(q)
    shifted = T.copy()
    shifted[:3, 3] += [0.001, 0.0, 0.0]  # measured 1 mm off along x
    s = ctrl.step(q, T[:3, 3], tip_pose=shifted)
    assert np.allclose(s.error, [-0.001, 0.0, 0.0], atol=1e-12)
    assert np.array_equal(ctrl._stages.tip.target, T[:3, 3])  # the user's target is kept


@needs_cc
def test_tip_and_posture_stages_reproduce_the_default_controller_with_sum_rows():
    """tdcr2 (inextensible sections: sum rows in every stage) on a circle below the rest tip."""
    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    c0 = ResolvedRateController(model, DT)
    c1 = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()])
    q0 = q1 = robot.rest_lengths.copy()
    p = model.fk(q0)[:3, 3]
    S, b = robot.sum_constraints()
    for k in range(300):
        ref = p + 0.01 * np.array([np.cos(k / 40) - 1.0, np.sin(k / 40), -0.2])
        a, s = c0.step(q0, ref), c1.step(q1, ref)
        assert a.status == s.status == "solved" and s.stages_solved == 2
        assert np.abs(a.q_next - s.q_next).max() < 1e-12
        assert np.abs(S @ s.q_next - b).max() < 1e-12
        q0, q1 = a.q_next, s.q_next
