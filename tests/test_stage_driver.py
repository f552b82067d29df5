"""The compiled stage driver (csrc/ccik_stages.c, one C call per step) against the Python reference
driver over the same assembled Function (StageController.step_reference): obstacle rows with
re-solves and shortened steps, inextensible sums (the exact projection), failed stages."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.compiled import compiler
from ccik.control import ResolvedRateController
from ccik.control.obstacles import ObstacleAvoidance
from ccik.control.tasks import BackbonePoint, Posture, TipPosition

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: no compiled stage driver")
DT = 0.01


def same_step(s, r, tol=1e-12):
    assert s.status == r.status
    assert s.stages_solved == r.stages_solved and s.resolves == r.resolves and s.shortened == r.shortened
    assert np.abs(s.q_next - r.q_next).max() <= tol
    assert (s.margin is None) == (r.margin is None)
    if s.margin is not None:
        assert abs(s.margin - r.margin) <= tol
    for a, b in zip(s.task_errors, r.task_errors):
        assert np.array_equal(a, b)  # the same generated function at the same q


@needs_cc
@pytest.mark.slow
def test_compiled_driver_equals_the_reference_with_obstacles():
    """Random states with spheres just outside min_distance, full gain (so that curvature makes
    the first solve overshoot and rows are tightened and re-solved on some steps)."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    rng = np.random.default_rng(5)
    limit = ObstacleAvoidance(spheres=[((0.0, 0.0, 2.0), 0.01)] * 3, min_distance=0.01, gain=1.0)
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[limit])
    st = ctrl._stages
    lo, hi = robot.length_limits.T
    resolves = limited = 0
    for _ in range(150):
        q = lo + (hi - lo) * rng.uniform(0, 1, 9)
        P = model.backbone(q, 20)
        spheres = []
        for _ in range(3):
            x = P[rng.integers(5, len(P))]
            r = rng.uniform(0.005, 0.05)
            u = rng.normal(size=3)
            spheres.append((x + u / np.linalg.norm(u) * (r + 0.01 + rng.uniform(0.0, 0.012)), r))
        limit.set_obstacles(spheres=spheres)
        ref = model.fk(q)[:3, 3] + rng.normal(size=3) * 0.02
        s = ctrl.step(q, ref)
        r = st.step_reference(q)
        same_step(s, r)
        resolves += s.resolves
        limited += any(lab.startswith("obstacle") for _, labels in s.limited for lab in labels)
    assert resolves > 0 and limited > 20  # the paths that differ from a plain solve were taken


@needs_cc
def test_compiled_driver_equals_the_reference_with_sum_rows():
    """tdcr2: sum rows in every stage and the exact projection onto the box and the sums; a
    backbone point as a third stage."""
    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    bp = BackbonePoint(0, 1.0)
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture(), bp])
    q = robot.rest_lengths.copy()
    p = model.fk(q)[:3, 3]
    bp.set_target(model.backbone(q, 4)[4] + np.array([0.003, 0.0, 0.0]))
    S, b = robot.sum_constraints()
    for k in range(100):
        ref = p + 0.01 * np.array([np.cos(k / 20) - 1.0, np.sin(k / 20), -0.2])
        s = ctrl.step(q, ref)
        same_step(s, ctrl._stages.step_reference(q))
        assert s.status == "solved"
        assert np.abs(S @ s.q_next - b).max() < 1e-12
        q = s.q_next


class TipFloor(ccik.control.ConfigurationLimit):
    """h = z_tip − floor ≥ 0 (no inflation)."""

    n_parameters = 1

    def margins(self, chain, p):
        import casadi as ca

        return chain.tip_pose()[2, 3] - p[0], ca.SX.zeros(1), ["tip floor"]


class TipBand(ccik.control.ConfigurationLimit):
    """floor ≤ z_tip ≤ ceiling, as two rows h = z − floor and h = ceiling − z (no inflation)."""

    n_parameters = 2

    def margins(self, chain, p):
        import casadi as ca

        z = chain.tip_pose()[2, 3]
        return ca.vertcat(z - p[0], p[1] - z), ca.SX.zeros(2), ["tip floor", "tip ceiling"]


@needs_cc
def test_compiled_driver_holds_like_the_reference_when_stage_zero_fails():
    """A floor 1 m above the tip and a ceiling 1 m below it: each row asks for its reach over the
    box, together they cannot both be met: stage 0 infeasible; both drivers hold (the projection
    of δq = 0) and certify the same margin at the hold."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    band = TipBand()
    q = robot.rest_lengths + 0.02
    z = model.fk(q)[2, 3]
    band.parameters = np.array([z + 1.0, z - 1.0])
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[band])
    s = ctrl.step(q, [0.0, 0.0, 0.8])
    same_step(s, ctrl._stages.step_reference(q))
    assert s.status == "infeasible" and s.stages_solved == 0 and np.array_equal(s.q_next, q)
    assert abs(s.margin - (-1.0)) < 1e-12


@needs_cc
def test_a_row_beyond_its_reach_moves_out_as_fast_as_the_box_allows():
    """A floor 1 m above the tip (a start deep inside the margin): the row asks for its reach
    over the box instead of being infeasible; the tip rises by the most one step can give, and
    both drivers agree."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    band = TipBand()
    q = robot.rest_lengths + 0.02
    z = model.fk(q)[2, 3]
    band.parameters = np.array([z + 1.0, z + 10.0])
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[band])
    s = ctrl.step(q, model.fk(q)[:3, 3])  # the tip task asks to stay
    same_step(s, ctrl._stages.step_reference(q))
    assert s.status == "solved" and s.stages_solved >= 1
    J = model.jacobian(q)[2]
    L = ctrl.limits
    lo, hi = np.clip(L.pos_lo - q, L.rate_lo, L.rate_hi), np.clip(L.pos_hi - q, L.rate_lo, L.rate_hi)
    reach = np.maximum(J * lo, J * hi).sum()  # the largest first-order rise over the box
    assert J @ s.dq >= reach * (1 - 1e-9) > 0


@pytest.mark.slow
def test_assembled_obstacle_rows_equal_direct_differentiation():
    """The assembled Function's obstacle rows (one row function per obstacle kind, gradients by the
    chain rule through the backbone points) against h and ∂d/∂q formed directly: the limit's
    margins on the plain symbolic chain, differentiated by CasADi in q, at random states."""
    import casadi as ca

    from ccik.control.assemble import assemble
    from ccik.control.tasks import Chain

    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    limit = ObstacleAvoidance(spheres=[((0.05, 0.0, 0.3), 0.02), ((-0.03, 0.04, 0.5), 0.01)],
                              capsules=[((0.1, 0.1, 0.1), (0.1, -0.1, 0.4), 0.01)],
                              planes=[((0.0, 0.0, -0.05), (0.0, 0.3, 1.0))], min_distance=0.005)
    ctrl = ResolvedRateController(model, DT)
    a = assemble(model, [TipPosition(), Posture()], ctrl.limits, [limit], 1e-6, 50.0)
    qs = ca.SX.sym("q", 9)
    d, infl, labels = limit.margins(Chain(model, qs), ca.DM(limit.parameters))
    direct = ca.Function("direct", [qs], [d - infl - limit.min_distance, ca.jacobian(d, qs)])
    assert labels == a.row_labels
    rng = np.random.default_rng(3)
    lo, hi = robot.length_limits.T
    ns = len(a.stages)
    for _ in range(20):
        q = lo + (hi - lo) * rng.uniform(0, 1, 9)
        p_lim = np.zeros(a.n_limit_params)
        p_lim[a.limit_param_layout[0]] = limit.parameters
        p_lim[a.limit_param_layout["geometry"]] = model.geometry
        out = a.function(q, np.zeros(a.n_task_params), p_lim, DT)
        h_ref, C_ref = (np.array(x) for x in direct(q))
        C = np.array(out[3 * ns + 4]).T  # the Function writes Cᵀ
        h = np.array(out[3 * ns + 7]).ravel()
        assert np.abs(h - h_ref.ravel()).max() < 1e-14
        assert np.abs(C - C_ref).max() < 1e-12
        assert np.abs(np.array(a.margin(q, p_lim)).ravel() - h).max() < 1e-14


@needs_cc
@pytest.mark.slow
def test_obstacle_limit_without_obstacles_adds_no_rows():
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[ObstacleAvoidance()])
    q = robot.rest_lengths.copy()
    s = ctrl.step(q, model.fk(q)[:3, 3] + 0.01)
    assert ctrl._stages.assembly.row_labels == [] and s.margin is None and s.status == "solved"
    same_step(s, ctrl._stages.step_reference(q))


def _two_section_arm(L0, d, name):
    return ccik.Robot(sections=tuple(
        ccik.Section(rest_length=L0[i], radius=d[i], offset=0.3 * i, extensible=False,
                     length_limits=(0.9 * L0[i], 1.1 * L0[i]), length_rate_limit=0.2 * L0[i]) for i in range(2)),
        name=name)


@needs_cc
def test_robots_of_one_structure_share_one_driver_and_each_steps_on_its_own_geometry():
    """The geometry is a runtime input of the assembled Function: two arms of one structure
    (lengths, radii and limits differ) load the same compiled library, and each step's task error
    is the reference minus that arm's own FK, and equals the Python reference driver's step."""
    arms = [_two_section_arm((0.05, 0.04), (0.006, 0.005), "arm_a"),
            _two_section_arm((0.09, 0.03), (0.011, 0.004), "arm_b")]
    ctrls = [ResolvedRateController(ccik.make_model(r, "allen"), DT) for r in arms]
    assert ctrls[0]._stages.lib.path == ctrls[1]._stages.lib.path
    rng = np.random.default_rng(11)
    for robot, ctrl in zip(arms, ctrls):
        model = ctrl.model
        for _ in range(10):
            q = robot.rest_lengths.copy()
            for i in range(2):
                g = slice(3 * i, 3 * i + 3)
                q[g] += 0.03 * robot.sections[i].rest_length * rng.uniform(-1, 1, 3)
                q[g] += robot.sections[i].rest_length - q[g].mean()  # the sum stays 3 L0
            ref = model.fk(q)[:3, 3] + rng.normal(scale=0.002, size=3)
            s = ctrl.step(q, ref)
            assert s.status == "solved"
            assert np.abs(s.error - (ref - model.fk(q)[:3, 3])).max() < 1e-12
            r = ctrl._stages.step_reference(q)
            assert r.status == s.status and np.abs(r.q_next - s.q_next).max() <= 1e-12


def _has_call(f) -> bool:
    import casadi as ca

    return any(f.instruction_id(k) == ca.OP_CALL for k in range(f.n_instructions()))


@needs_cc
def test_a_rod_model_controller_calls_the_rods_functions_instead_of_inlining_them():
    """The rod model's FK is an MX graph of small Functions: the assembled SX Function calls it
    (inlined, the driver's C was ~19 MB and took minutes to compile); a constant-curvature
    model's closed form is inlined."""
    from ccik.control.plant import parse_plant

    robot = ccik.load_robot("octarm")
    rod = parse_plant("cosserat:bending_stiffness=8/4/2,linear_weight=14/9/5", robot)
    ctrl = ResolvedRateController(rod, DT)
    assert _has_call(ctrl._stages.assembly.function)
    assert not _has_call(ResolvedRateController(ccik.make_model(robot, "allen"), DT)._stages.assembly.function)
    q = robot.rest_lengths.copy()
    q[:3] += np.array([0.006, 0.002, 0.004])
    ref = rod.fk(q)[:3, 3] + np.array([0.002, 0.0, 0.001])
    s = ctrl.step(q, ref)
    assert s.status == "solved"
    assert np.abs(s.error - (ref - rod.fk(q)[:3, 3])).max() < 1e-9
    r = ctrl._stages.step_reference(q)
    assert r.status == s.status and np.abs(r.q_next - s.q_next).max() <= 1e-12


def _tdcr4_variant(scale_len, offset):
    """tdcr4 (four tendons per section, routed from the base) with its lengths scaled and its
    tendons turned by `offset` [rad]."""
    secs = []
    for s in ccik.load_robot("tdcr4").sections:
        secs.append(ccik.Section(
            rest_length=s.rest_length * scale_len, radius=s.radius, offset=s.offset + offset, extensible=s.extensible,
            length_rate_limit=s.length_rate_limit, n_disks=s.n_disks, relative_angles=s.relative_angles,
            n_actuators=s.n_actuators, tendon_routing=s.tendon_routing, actuator_radii=s.actuator_radii,
            length_limits=tuple((lo * scale_len, hi * scale_len) for lo, hi in s.length_limits)))
    return ccik.Robot(sections=secs, name="tdcr4_variant")


@needs_cc
@pytest.mark.parametrize("scale_len, offset", [(0.8, 0.0), (1.0, -0.7), (0.8, -0.7)])
def test_a_later_stage_on_a_straight_tendon_arm_is_solved_like_daqp(scale_len, offset):
    """At a straight tendon arm the tip's axial motion is implied by the consistency rows (rows
    with equal bounds): the tip task's rows that the next stage keeps are then dependent on them.
    Every backend solves both stages (a backbone point moving sideways while the tip holds) and
    the exact driver equals daqp."""
    robot = _tdcr4_variant(scale_len, offset)
    model = ccik.make_model(robot, "allen")
    q = robot.rest_lengths.astype(float)
    L = sum(s.rest_length for s in robot.sections)
    mid = model.backbone(q, 40)[20]
    steps = {}
    for solver in ("ccik", "daqp", "osqp"):
        bp = BackbonePoint(0, 0.5, priority=1)
        bp.set_target(mid + np.array([0.02 * L, 0.0, 0.0]))
        ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(model.fk(q)[:3, 3]), bp, Posture()],
                                      solver=solver)
        s = steps[solver] = ctrl.step(q)
        n_stages = len(ctrl._stages.assembly.stages)
        assert n_stages == 2  # the tip, then the backbone point with the posture
        assert s.status == "solved" and s.stages_solved == n_stages, (solver, s.status, s.stages_solved)
        assert np.abs(s.q_next - q).max() > 1e-5  # the backbone point moves
    assert np.abs(steps["ccik"].q_next - steps["daqp"].q_next).max() <= 1e-12
    assert np.abs(steps["osqp"].q_next - steps["daqp"].q_next).max() <= 1e-9
