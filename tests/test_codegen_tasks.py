"""The generated C task controller (ccik.codegen.tasks): the same steps as the Python controller
built with the same tasks and constraints, closed loop; its limit box, sum targets and row bounds
against LimitSet's; refusals by name."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess

import numpy as np
import pytest

import ccik
from ccik.compiled import compiler
from ccik.control import ObstacleAvoidance, ResolvedRateController, load_trajectory
from ccik.control.limits import LinearConstraint, robot_limits
from ccik.control.tasks import BackbonePoint, Posture, TipPosition
from ccik.codegen.conventions import WARN_CFLAGS
from ccik.codegen.tasks import TaskControllerC, build_task_controller

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def generated(ctrl, folder, **options):
    ccik.codegen.generate(ctrl.model, folder, controller=ctrl, **options)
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
    c = generated(ctrl, tmp_path / "tc", prefix="arm")  # a prefixed folder (arm_tasks_step)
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
def test_box_sums_and_row_bounds_of_the_function_equal_the_formulas(tmp_path):
    """tdcr2 (sum rows) with a user row: the assembled Function's box, sum targets and row bounds
    at random q, inside and outside the limits, equal the formulas written out here with numpy
    from the robot's limits; the generated C steps with the same Function as Python."""
    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    n = robot.n_actuators
    C = np.eye(n)[:1] - np.eye(n)[1:2]
    row = LinearConstraint(C, [-0.002], [0.002])
    ctrl = ResolvedRateController(model, 0.01, tasks=[TipPosition(), Posture()], limits=robot_limits(robot) + [row])
    st = ctrl._stages
    c = generated(ctrl, tmp_path / "tc")
    c.limit_params(robot.rest_lengths.ctypes.data, c.p_lim.ctypes.data)
    assert np.array_equal(c.p_lim[:2 * n], np.concatenate([ctrl.limits.rate_lo, ctrl.limits.rate_hi]))
    rng = np.random.default_rng(3)
    lo_q, hi_q = robot.length_limits.T
    rate = robot.length_rate_limits * 0.01
    S, b = robot.sum_constraints()
    ns = len(st.assembly.stages)
    for _ in range(50):
        q = lo_q + (hi_q - lo_q) * rng.uniform(-0.2, 1.2, n)
        out = st.evaluate(q)
        lb, ub, t, _, r_lo, r_hi = (np.ravel(out[3 * ns + k]) for k in range(1, 7))
        lo, hi = np.clip(lo_q - q, -rate, rate), np.clip(hi_q - q, -rate, rate)
        assert np.array_equal(lb, lo) and np.array_equal(ub, hi)
        assert np.allclose(t, np.clip(b - S @ q, S @ lo, S @ hi), rtol=0, atol=1e-15)
        reach_lo = np.maximum(C, 0) @ lo + np.minimum(C, 0) @ hi
        reach_hi = np.maximum(C, 0) @ hi + np.minimum(C, 0) @ lo
        assert np.allclose(r_lo, np.minimum(-0.002 - C @ q, reach_hi), rtol=0, atol=1e-15)
        assert np.allclose(r_hi, np.maximum(0.002 - C @ q, reach_lo), rtol=0, atol=1e-15)
        py = ctrl.step(q, model.fk(robot.rest_lengths)[:3, 3])
        dq, status = c.step(q, st.task_parameters())
        assert status == ("solved", "max_iter", "infeasible", "error", "model_error").index(
            "solved" if py.status == "recovering" else py.status)
        assert np.abs(dq - py.dq).max() <= 1e-12


def test_generate_with_a_default_controller_writes_its_position_stages(tmp_path):
    """The default controller is tasks too: its folder is its position assembly (tip, posture),
    and a controller of another model is refused by name."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    if compiler() is None:
        pytest.skip("no C compiler")
    gen = ccik.codegen.generate(model, tmp_path / "x", controller=ResolvedRateController(model, 0.01))
    assert "TipPosition, Posture" in (gen.out_dir / "ccik_tasks.h").read_text()
    other = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(other, 0.01, tasks=[TipPosition()])
    with pytest.raises(ValueError, match="another model"):
        ccik.codegen.generate(model, tmp_path / "y", controller=ctrl)


def _sphere_controller():
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    sphere = ObstacleAvoidance(spheres=[((0.06, 0.043, 0.451), 0.03)], min_distance=0.02)
    return ResolvedRateController(model, 0.01, tasks=[TipPosition(), Posture()], constraints=[sphere])


def _row_controller():
    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    n = robot.n_actuators
    row = LinearConstraint(np.eye(n)[:1] - np.eye(n)[1:2], [-0.002], [0.002])
    return ResolvedRateController(model, 0.01, tasks=[TipPosition(), Posture()], limits=robot_limits(robot) + [row])


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("make", [_sphere_controller, _row_controller], ids=["sphere", "sum_and_user_rows"])
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_task_controller_folder_is_clean_under_the_strict_warnings(make, cc, tmp_path):
    """Every file of a prefixed task-controller folder compiles under the folder's strict
    warnings with -Werror (gcc also at -O2, where -Warray-bounds looks at the glue's pointers)."""
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    ctrl = make()
    gen = ccik.codegen.generate(ctrl.model, tmp_path / "tc", controller=ctrl, prefix="arm")
    for src in gen.sources:
        proc = subprocess.run([cc, *WARN_CFLAGS.split(), "-O2", "-c", str(gen.out_dir / src), "-o",
                               str(tmp_path / (src + ".o"))], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]


@needs_cc
@pytest.mark.slow
def test_prefixed_task_controller_links_beside_a_default_folder(tmp_path):
    """A task-controller folder prefixed `arm` and a default folder with the QP (controller) link
    into one program whose main includes both headers; every name the task folder exports, and
    every file it holds, carries the prefix."""
    ctrl = _sphere_controller()
    tasks = ccik.codegen.generate(ctrl.model, tmp_path / "tasks", controller=ctrl, prefix="arm")
    main_folder = ccik.codegen.generate(ctrl.model, tmp_path / "main", what="controller")
    assert all(name.startswith("arm-") or name in ("README.md", "ccik_codegen.json") for name in tasks.files)
    assert json.loads((tasks.out_dir / "ccik_codegen.json").read_text())["prefix"] == "arm"
    cc = compiler()
    objs = []
    for gen in (tasks, main_folder):
        for src in gen.sources:
            obj = tmp_path / f"{gen.out_dir.name}_{src}.o"
            proc = subprocess.run([cc, "-std=c99", "-O1", "-c", str(gen.out_dir / src), "-o", str(obj)],
                                  capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr[-2000:]
            objs.append(obj)
    nm = shutil.which("nm")
    if nm is not None:
        for obj in objs[:len(tasks.sources)]:
            out = subprocess.run([nm, "-g", "--defined-only", str(obj)], capture_output=True, text=True).stdout
            names = [line.split()[-1] for line in out.splitlines() if line.strip()]
            assert names and all(n.lstrip("_").startswith("arm_") for n in names), names
    main = tmp_path / "both.c"
    main.write_text('#include <stdio.h>\n#include "ccik.h"\n#include "arm-tasks.h"\n'
                    "int main(void)\n{\n    ccik_real q[CCIK_NQ], T[16];\n    int i;\n"
                    "    for (i = 0; i < CCIK_NQ; ++i) q[i] = ccik_rest_lengths[i];\n"
                    "    printf(\"%d %d %d\\n\", ccik_fk(q, T), ARM_TASKS_N, arm_tasks_work_size() > 0);\n"
                    "    return 0;\n}\n")
    exe = tmp_path / "both"
    proc = subprocess.run([cc, "-std=c99", "-I", str(tasks.out_dir), "-I", str(main_folder.out_dir), str(main),
                           *map(str, objs), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert subprocess.run([str(exe)], capture_output=True, text=True).stdout.split() == ["0", "9", "1"]


@needs_cc
def test_task_controller_header_stops_a_float_build(tmp_path):
    """-DCCIK_REAL=float on the task folder is a compile error (the CasADi code is double)."""
    ctrl = _sphere_controller()
    gen = ccik.codegen.generate(ctrl.model, tmp_path / "tc", controller=ctrl)
    src = tmp_path / "use.c"
    src.write_text('#include "ccik_tasks.h"\nint main(void) { return (int)ccik_tasks_work_size(); }\n')
    proc = subprocess.run([compiler(), "-std=c99", "-DCCIK_REAL=float", "-I", str(gen.out_dir), "-c", str(src),
                           "-o", str(tmp_path / "use.o")], capture_output=True, text=True)
    assert proc.returncode != 0 and "needs_double_precision" in proc.stderr


@needs_cc
def test_task_controller_options_it_cannot_honour_are_refused_by_name(tmp_path):
    ctrl = _sphere_controller()
    with pytest.raises(ValueError, match="precision"):
        ccik.codegen.generate(ctrl.model, tmp_path / "a", controller=ctrl, precision="float")
    with pytest.raises(ValueError, match="what"):
        ccik.codegen.generate(ctrl.model, tmp_path / "b", controller=ctrl, what="fk,ik")
    with pytest.raises(ValueError, match="prefix"):
        ccik.codegen.generate(ctrl.model, tmp_path / "c", controller=ctrl, prefix="Arm")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


@needs_cc
def test_task_controller_folder_can_be_generated_again(tmp_path):
    """A second run into the folder (its manifest) replaces ccik's files without --force."""
    ctrl = _sphere_controller()
    ccik.codegen.generate(ctrl.model, tmp_path / "tc", controller=ctrl)
    build_task_controller(tmp_path / "tc")
    gen = ccik.codegen.generate(ctrl.model, tmp_path / "tc", controller=ctrl, prefix="arm")
    assert "ccik_tasks.c" in gen.removed and (tmp_path / "tc" / "arm-tasks.c").is_file()
