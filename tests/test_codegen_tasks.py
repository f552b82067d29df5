"""The generated C task controller (ccik.codegen.tasks): the same steps as the Python controller
built with the same tasks and constraints, closed loop; its limit box, sum targets and row bounds
against LimitSet's; refusals by name."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import ccik
from ccik.compiled import compiler
from ccik.control import ObstacleAvoidance, ResolvedRateController, load_trajectory
from ccik.control.limits import LinearConstraint, robot_limits
from ccik.control.tasks import BackbonePoint, Posture, TipPosition
from ccik.codegen.tasks import TaskControllerC, build_task_controller

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def generated(ctrl, folder):
    ccik.codegen.generate(ctrl.model, folder, controller=ctrl)
    build_task_controller(folder)
    a = ctrl._stages.assembly
    return TaskControllerC(folder, ctrl.n, a.n_task_params, a.n_limit_params)


@needs_cc
@pytest.mark.slow
def test_generated_task_controller_steps_as_the_python_one(tmp_path):
    """octarm, tip + posture + a backbone point, one sphere that binds on the circle: 300 steps
    closed loop in Python and in the generated C agree to 1e-9 m (the same Function and driver)."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    tr = load_trajectory("circle")
    sphere = ObstacleAvoidance(spheres=[((0.06, 0.043, 0.451), 0.03)], min_distance=0.02)
    bp = BackbonePoint(1, 1.0, priority=2)
    ctrl = ResolvedRateController(model, tr.dt, tasks=[TipPosition(), Posture(), bp], constraints=[sphere])
    q_py = q_c = robot.rest_lengths.copy()
    bp.set_target(model.backbone(q_py, 1)[2])
    c = generated(ctrl, tmp_path / "tc")
    st = ctrl._stages
    c.p_lim[:] = st.limit_parameters()
    bound = 0
    for t in tr.times()[:300]:
        s = ctrl.step(q_py, tr.reference(t))
        dq, status = c.step(q_c, st.task_parameters())
        assert status == 0 and s.status == "solved"
        q_py, q_c = s.q_next, q_c + dq
        assert np.abs(q_py - q_c).max() <= 1e-9
        bound += any(lab.startswith("obstacle") for _, labels in s.limited for lab in labels)
    assert bound > 10


@needs_cc
def test_generated_limit_parameters_equal_limitset(tmp_path):
    """tdcr2 (sum rows) with a user row: the C box, sum targets and row bounds at random q,
    inside and outside the limits, equal LimitSet.delta_bounds / sum_targets / row_bounds."""
    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    n = robot.n_actuators
    row = LinearConstraint(np.eye(n)[:1] - np.eye(n)[1:2], [-0.002], [0.002])
    ctrl = ResolvedRateController(model, 0.01, tasks=[TipPosition(), Posture()], limits=robot_limits(robot) + [row])
    c = generated(ctrl, tmp_path / "tc")
    L, lay = ctrl.limits, ctrl._stages.assembly.limit_param_layout
    f = c.lib.ccik_tasks_limit_params
    f.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    rng = np.random.default_rng(3)
    lo, hi = robot.length_limits.T
    for _ in range(50):
        q = lo + (hi - lo) * rng.uniform(-0.2, 1.2, n)
        p = np.zeros(c.p_lim.shape[0])
        f(q.ctypes.data, p.ctypes.data)
        box = L.delta_bounds(q).copy()
        r_lo, r_hi = L.row_bounds(q, box)
        assert np.array_equal(p[lay["lo"]], box[0]) and np.array_equal(p[lay["hi"]], box[1])
        assert np.allclose(p[lay["t"]], L.sum_targets(q, box), rtol=0, atol=1e-15)
        assert np.allclose(p[lay["r_lo"]], r_lo, rtol=0, atol=1e-15)
        assert np.allclose(p[lay["r_hi"]], r_hi, rtol=0, atol=1e-15)


def test_generate_with_a_default_controller_is_refused_by_name(tmp_path):
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    with pytest.raises(ValueError, match="controller"):
        ccik.codegen.generate(model, tmp_path / "x", controller=ResolvedRateController(model, 0.01))
    other = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(other, 0.01, tasks=[TipPosition()]) if compiler() else None
    if ctrl is not None:
        with pytest.raises(ValueError, match="another model"):
            ccik.codegen.generate(model, tmp_path / "y", controller=ctrl)
