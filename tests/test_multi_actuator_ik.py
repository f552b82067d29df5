"""IK on sections with four routed tendons (tdcr4): targets reached to 1e-6 m with every limit and
every equality row (inextensible arc lengths, consistency rows) held to 1e-12."""

import json
from pathlib import Path

import numpy as np
import pytest

from ccik.bench.ik_sets import generate
from ccik.ik.qp import project
from ccik.model import make_model
from ccik.robot_file import load_robot
from ccik.ik.solve import solve_ik

ROOT = Path(__file__).resolve().parents[1]


def check_solutions(model, ps):
    robot = model.robot
    A, b = robot.sum_constraints()
    lb, ub = robot.feasible_length_bounds.T
    for k, target in enumerate(ps.targets):
        r = solve_ik(model, target, seed=k)
        assert r.success, (k, r.status)
        assert np.linalg.norm(model.fk(r.q)[:3, 3] - target) <= 1e-6  # by FK, not the solver's report
        assert np.abs(A @ r.q - b).max() <= 1e-12
        assert np.all(r.q >= lb - 1e-12) and np.all(r.q <= ub + 1e-12)


@pytest.mark.slow
def test_tdcr4_position_targets_are_reached_with_the_rows_held():
    model = make_model(load_robot("tdcr4"), "allen")
    check_solutions(model, generate("tdcr4_position", 200))


@pytest.mark.long  # minutes: the statistical acceptance run (make test-long); the 200-target set above runs in make test
def test_tdcr4_position_set_of_ten_thousand_targets():
    model = make_model(load_robot("tdcr4"), "allen")
    check_solutions(model, generate("tdcr4_position", 10_000))


@pytest.mark.slow
def test_committed_tdcr4_set_matches_generator_and_is_consistent():
    data = json.loads((ROOT / "problems" / "ik" / "tdcr4_position.json").read_text())
    regen = generate("tdcr4_position", data["n"])
    np.testing.assert_array_equal(regen.targets, np.array(data["targets"]))
    robot = load_robot("tdcr4")
    A, b = robot.sum_constraints()
    assert np.abs(np.array(data["q_true"]) @ A.T - b).max() <= 1e-12


@pytest.mark.slow
def test_projection_onto_general_rows_is_the_nearest_feasible_point():
    """The dual-Newton projection against an independent QP solver (OSQP through qpsolvers, a
    core dependency): the same nearest point, to OSQP's accuracy."""
    qpsolvers = pytest.importorskip("qpsolvers")
    robot = load_robot("tdcr4")
    A, b = robot.sum_constraints()
    lb, ub = robot.feasible_length_bounds.T
    rng = np.random.default_rng(4)
    for _ in range(30):
        x0 = lb + rng.random(lb.size) * (ub - lb) + rng.normal(0, 0.003, lb.size)
        x = project(x0, lb, ub, A, b)
        assert x is not None
        assert np.abs(A @ x - b).max() <= 1e-12 and np.all(x >= lb) and np.all(x <= ub)
        ref = qpsolvers.solve_qp(np.eye(lb.size), -x0, A=A, b=b, lb=lb, ub=ub, solver="osqp",
                                 eps_abs=1e-11, eps_rel=1e-11, max_iter=200000, polish=True)
        assert np.linalg.norm(x - ref) <= 1e-7
        assert np.linalg.norm(x - x0) <= np.linalg.norm(ref - x0) + 1e-9


def test_projection_reports_an_empty_set():
    robot = load_robot("tdcr4")
    A, b = robot.sum_constraints()
    lb, ub = robot.feasible_length_bounds.T
    assert project(robot.rest_lengths, lb, ub, A, b + np.array([1.0, 0, 0, 0])) is None


def test_projected_start_note_names_the_general_rows_on_tdcr4():
    import ccik
    from ccik.ik.solve import solve_ik
    model = ccik.make_model(ccik.load_robot("tdcr4"), "allen")
    q = model.robot.lengths_from_arcs([(0.06, 0.3, 0.4), (0.06, 0.5, -1.0)])
    target = model.fk(q)[:3, 3]
    far = solve_ik(model, target, q0=np.array([1.0] * 4 + [2.0] * 4))
    assert far.success and "q0 projected onto the limits" in far.status and "outside the limits" in far.status
    near = q.copy()
    near[0] += 1e-4  # inside the limits, off the rows
    r = solve_ik(model, target, q0=near)
    assert r.success and "q0 projected" in r.status and "equality rows" in r.status
    assert "l1 + l2 + l3" not in r.status
