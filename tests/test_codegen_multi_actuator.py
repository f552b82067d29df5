"""Generated C for robots with m ≥ 3 actuators per section and tendons routed from the base
(tdcr4, and a three-section arm with six uneven tendons): FK and Jacobian against the Python
model, the C controller on the tdcr4 circle against the Python controller step by step (1e-9 m)
and tracking it on its own (≤ 10 µm RMS, every step solved, the rows held to 1e-12), and the C
IK's answers checked by the Python FK."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.bench.ik_sets import generate as problem_set
from ccik.compiled import compiler
from ccik.control import ResolvedRateController, load_trajectory
from ccik.control.tracking import track
from ccik.robot import Robot, Section

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH: codegen needs one")

SIX = [0.1, 1.0, 2.2, 3.0, 4.1, 5.3]  # uneven angles [rad]


def six_routed() -> Robot:
    """Three sections of six tendons at uneven angles and radii, the last two routed from the base."""
    radii = [[0.004, 0.005, 0.006, 0.0045, 0.0055, 0.005], [0.006, 0.005, 0.004, 0.005, 0.0045, 0.0052],
             [0.005] * 6]
    sections = []
    for i, (offset, routed) in enumerate(((0.3, False), (-0.2, True), (1.0, True))):
        rest = (i + 1) * 0.05 if routed else 0.05
        margin = (i + 1 if routed else 1) * 0.008
        sections.append(Section(rest_length=0.05, radius=radii[i], offset=offset, relative_angles=SIX,
                                length_limits=(rest - margin, rest + margin), name=f"s{i}",
                                tendon_routing="base" if routed else "local"))
    return Robot(sections, name="six_routed")


@pytest.fixture(scope="module")
def tdcr4(tmp_path_factory):
    robot = ccik.load_robot("tdcr4")
    model = ccik.make_model(robot, "allen")
    folder = tmp_path_factory.mktemp("tdcr4")
    codegen.generate(model, folder, what="fk,jacobian,ik,controller")
    return robot, model, codegen.load(folder)


@pytest.mark.slow
@pytest.mark.parametrize("robot_of", [lambda: ccik.load_robot("tdcr4"), six_routed], ids=["tdcr4", "six_routed"])
def test_fk_and_jacobian_equal_the_python_model(robot_of, tmp_path):
    robot = robot_of()
    model = ccik.make_model(robot, "allen")
    codegen.generate(model, tmp_path / "c")
    lib = codegen.load(tmp_path / "c")
    rng = np.random.default_rng(4)
    for _ in range(200):
        q = robot.random_arc_lengths(rng)
        T, J = model.fk_jacobian(q, allow_outside_limits=True)  # an arc; the limits are not the subject
        assert np.abs(lib.fk(q) - T).max() <= 1e-12
        assert np.abs(lib.jacobian(q) - J).max() <= 1e-9 * np.abs(J).max()


@pytest.mark.slow
def test_header_declares_the_equality_rows(tdcr4, tmp_path):
    robot, model, lib = tdcr4
    header = (lib.folder / "ccik.h").read_text()
    A, b = robot.sum_constraints()
    assert f"#define CCIK_N_EQ_ROWS {len(b)}" in header and "#define CCIK_N_SUM_GROUPS 0" in header
    assert "extern const ccik_real ccik_eq_rows[CCIK_N_EQ_ROWS * CCIK_NQ];" in header
    import ctypes

    raw = getattr(lib.lib, "_lib", lib.lib)
    rows = np.array((ctypes.c_double * A.size).in_dll(raw, "ccik_eq_rows")).reshape(A.shape)
    rhs = np.array((ctypes.c_double * b.size).in_dll(raw, "ccik_eq_rhs"))
    assert np.array_equal(rows, A) and np.array_equal(rhs, b)  # the literals read back exactly


@pytest.mark.slow
def test_controller_on_the_tdcr4_circle_matches_python_and_tracks(tdcr4):
    robot, model, lib = tdcr4
    tr = load_trajectory("tdcr4_circle")
    py = ResolvedRateController(model, tr.dt)
    run = track(model, tr, py)
    c = lib.controller(tr.dt)  # the generated defaults, not copied from the Python controller
    A, b = robot.sum_constraints()
    worst = 0.0
    for k, t in enumerate(run.t):  # step by step from the Python run's states
        ref = tr.reference(t)
        a = py.step(run.q[k], ref)
        s = c.step(run.q[k], ref.position, velocity=ref.velocity)
        assert s.status == a.status == "solved"
        worst = max(worst, float(np.abs(a.q_next - s.q_next).max()))
    assert worst <= 1e-9, worst
    # the C controller alone, closed loop from the same start; the error measured by the Python FK
    q, Q = run.q[0].copy(), []
    for t in run.t:
        ref = tr.reference(t)
        s = c.step(q, ref.position, velocity=ref.velocity)
        assert s.status == "solved"
        q = s.q_next
        Q.append(q)
    Q = np.array(Q)
    tips = np.array([model.fk(q)[:3, 3] for q in Q])
    ref = np.array([tr.reference(t + tr.dt).position for t in run.t])
    after = run.t >= 1.0
    assert math.sqrt(np.mean(np.sum((tips - ref)[after] ** 2, axis=1))) <= 10e-6
    assert np.abs(Q @ A.T - b).max() <= 1e-12
    lb, ub = robot.feasible_length_bounds.T
    assert np.all(Q >= lb - 1e-12) and np.all(Q <= ub + 1e-12)


@pytest.mark.slow
def test_ik_answers_reach_the_targets_with_the_rows_held(tdcr4):
    robot, model, lib = tdcr4
    ik = lib.ik()
    A, b = robot.sum_constraints()
    lb, ub = robot.feasible_length_bounds.T
    targets = problem_set("tdcr4_position", 300).targets
    converged = 0
    for p in targets:
        r = ik.solve(p)  # one run from the rest lengths (no restarts in C)
        assert np.abs(A @ r.q - b).max() <= 1e-12
        assert np.all(r.q >= lb - 1e-12) and np.all(r.q <= ub + 1e-12)
        if r.status == "converged":
            converged += 1
            assert np.linalg.norm(model.fk(r.q)[:3, 3] - p) <= 1e-6  # by the Python FK, not the C report
    assert converged >= 0.95 * len(targets)


@pytest.mark.slow
def test_start_off_the_rows_is_projected_onto_them(tdcr4):
    robot, model, lib = tdcr4
    q0 = robot.random_arc_lengths(np.random.default_rng(1)) + 1e-4 * np.array([1, 0, 0, 0, 0, 1, 0, 0])
    r = lib.ik().solve(model.fk(robot.random_arc_lengths(np.random.default_rng(2)))[:3, 3], q0=q0)
    A, b = robot.sum_constraints()
    assert np.abs(A @ r.q - b).max() <= 1e-12


@pytest.mark.slow
def test_default_weight_is_the_arm_length(tdcr4):
    robot, model, lib = tdcr4
    assert lib.ik().default_weight == pytest.approx(sum(s.rest_length for s in robot.sections), rel=1e-15)


@pytest.mark.slow
def test_generate_takes_a_robot_with_routed_tendons_and_bakes_its_rows(tmp_path):
    robot = ccik.load_robot("tdcr4")
    g = codegen.generate(ccik.make_model(robot, "allen"), tmp_path / "c", what="fk,jacobian,ik,controller")
    header = (g.out_dir / "ccik.h").read_text()
    assert "#define CCIK_NQ 8" in header and "#define CCIK_N_EQ 4 " in header
    model_c = (g.out_dir / "ccik_model.c").read_text()
    assert "const ccik_real ccik_eq_rows[CCIK_N_EQ_ROWS * CCIK_NQ]" in model_c
    start = np.array(g.manifest()["bent_start"])  # the example's and the singular models' start
    A, b = robot.sum_constraints()
    assert np.abs(A @ start - b).max() <= 1e-12
    lb, ub = robot.feasible_length_bounds.T
    assert np.all(start >= lb) and np.all(start <= ub)
