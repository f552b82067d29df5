"""solve_ik on the paths a new user hits, and the posture term:
Godage poses as targets, IPOPT with pointing targets, IPOPT's answer on inextensible sections,
starts outside the feasible set, and the same success with or without the posture objective."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.optimize import minimize

import ccik
from ccik.cli import main as cli_main
from ccik.ik import PointingTarget, PoseTarget, nearest_rotation, solve_ik
from ccik.bench.ik_sets import generate
from ccik.ik.residual import angle_between, log_so3

MODELS = ("allen", "godage", "jones", "walker_frazelle")


def _bent(robot, u=(0.8, 0.3, 0.4)):
    lo, hi = robot.feasible_length_bounds.T
    return lo + np.tile(u, robot.n_sections) * (hi - lo)


def _sum_violation(robot, q) -> float:
    A, b = robot.sum_constraints()
    return float(np.max(np.abs(A @ q - b))) if A.shape[0] else 0.0


# --- item 10: a Godage pose is a valid PoseTarget --------------------------------------------

def _godage_corner(octarm):
    lo, hi = octarm.feasible_length_bounds.T
    q = lo.copy()
    q[0::3] = hi[0::3]  # every section bent as far as its limits allow: Godage's largest error
    return q


def test_godage_pose_is_accepted_and_reorthonormalised(octarm):
    model = ccik.make_model(octarm, "godage")  # default order 8
    q = _godage_corner(octarm)
    T = model.fk(q)
    R = T[:3, :3]
    dev = np.max(np.abs(R.T @ R - np.eye(3)))
    assert 1e-3 < dev < 0.05  # the truncation error the issue reports, not a rounding error
    tgt = PoseTarget(T)
    U, _ = polar(R)  # scipy's polar decomposition: the independent nearest rotation
    assert np.max(np.abs(tgt.rotation - U)) < 1e-12
    assert np.max(np.abs(tgt.rotation.T @ tgt.rotation - np.eye(3))) < 1e-14
    assert np.linalg.det(tgt.rotation) == pytest.approx(1.0, abs=1e-14)
    assert tgt.rotation_deviation == pytest.approx(dev)
    np.testing.assert_array_equal(tgt.position, T[:3, 3])
    # solve_ik takes it, meets it with the same model, and says it re-orthonormalised it
    r = solve_ik(model, T)
    assert r.success, r.status
    assert "re-orthonormalised" in r.status
    assert np.linalg.norm(model.fk(r.q)[:3, 3] - T[:3, 3]) < 1e-6


def test_rotation_far_from_orthonormal_names_the_truncated_model_fix(octarm):
    model = ccik.make_model(octarm, "godage", order=4)  # a badly truncated series
    T = model.fk(_godage_corner(octarm))
    with pytest.raises(ValueError, match="truncated model.*order"):
        solve_ik(model, T)
    with pytest.raises(ValueError, match="not a rotation"):
        PoseTarget(np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection: det −1, never accepted
    # the suggested fix works: its nearest rotation is accepted as is
    T2 = T.copy()
    T2[:3, :3] = nearest_rotation(T[:3, :3])
    assert PoseTarget(T2).rotation_deviation < 1e-12


def test_exact_rotation_is_used_as_given(octarm):
    T = ccik.make_model(octarm, "allen").fk(_bent(octarm))
    tgt = PoseTarget(T)
    np.testing.assert_array_equal(tgt.pose, T)
    r = solve_ik(ccik.make_model(octarm, "allen"), T)
    assert r.success and "re-orthonormalised" not in r.status


# --- item 11: IPOPT with a pointing target, every model -------------------------------------

@pytest.mark.parametrize("model_name", MODELS)
def test_ipopt_pointing_target_every_model(octarm, model_name):
    model = ccik.make_model(octarm, model_name)
    T = model.fk(_bent(octarm))
    r = solve_ik(model, PointingTarget(T[:3, 3], T[:3, 2]), solver="ipopt", restarts=2)
    assert r.success, r.status
    T_r = model.fk(r.q)
    assert np.linalg.norm(T_r[:3, 3] - T[:3, 3]) < 1e-6
    assert angle_between(T_r[:3, 2], T[:3, 2]) < 1e-6


def test_cli_ik_pointing_ipopt(octarm, capsys):
    T = ccik.make_model(octarm, "allen").fk(_bent(octarm))
    args = ["ik", "--target", *map(str, map(float, T[:3, 3])), "--pointing", *map(str, map(float, T[:3, 2])), "--solver", "ipopt"]
    assert cli_main(args) == 0
    assert "converged" in capsys.readouterr().out


# --- item 12: IPOPT's q meets every inextensible sum ----------------------------------------

@pytest.mark.parametrize("model_name", ("jones", "walker_frazelle", "allen"))
def test_ipopt_result_meets_the_sum_constraints(tdcr2, model_name):
    model = ccik.make_model(tdcr2, model_name)
    q_true = tdcr2.rest_lengths + np.array([0.0, 0.0, 0.0, 0.003, -0.001, -0.002])  # first section straight
    target = ccik.make_model(tdcr2, "allen").fk(q_true)[:3, 3]
    starts = (np.array([0.045, 0.0375, 0.0375, 0.0402, 0.0399, 0.0399]),   # bent
              np.array([0.045, 0.0375, 0.0375, 0.04, 0.04, 0.04]))         # second section pinned straight
    b = tdcr2.feasible_length_bounds
    for q0 in starts:
        for max_iter in (1, 2, 5, 100):  # IPOPT stopped early meets the equalities only approximately
            r = solve_ik(model, target, q0=q0, solver="ipopt", max_iter=max_iter, restarts=0)
            assert _sum_violation(tdcr2, r.q) < 1e-12, (q0, max_iter, r.status)
            assert np.all(r.q >= b[:, 0]) and np.all(r.q <= b[:, 1])
            if r.success:  # and a reported success is true at the returned q
                assert np.linalg.norm(model.fk(r.q)[:3, 3] - target) <= 1e-6


# --- item 13: an infeasible q0 is projected, and the status says so -------------------------

def _nearest_feasible(robot, q0):
    """Independent reference: SLSQP on ½|q − q0|² within the box and the sums."""
    A, b = robot.sum_constraints()
    bounds = robot.feasible_length_bounds
    cons = [{"type": "eq", "fun": lambda q, a=a, r=r: a @ q - r, "jac": lambda q, a=a: a} for a, r in zip(A, b)]
    sol = minimize(lambda q: 0.5 * np.sum((q - q0) ** 2), np.clip(q0, *bounds.T), jac=lambda q: q - q0,
                   bounds=bounds, constraints=cons, method="SLSQP", options={"ftol": 1e-15, "maxiter": 200})
    return sol.x


@pytest.mark.parametrize("solver", ("lm", "ipopt"))
def test_q0_off_the_sum_constraint_is_projected(tdcr2, solver):
    model = ccik.make_model(tdcr2, "allen")
    target = model.fk(tdcr2.rest_lengths + np.array([0.002, -0.001, -0.001, 0.0, 0.001, -0.001]))[:3, 3]
    q0 = np.array([0.045, 0.045, 0.045, 0.04, 0.04, 0.04])  # first section 15 mm off its sum
    r = solve_ik(model, target, q0=q0, solver=solver, restarts=0)
    assert r.success, r.status
    assert "q0 projected" in r.status and "sum" in r.status
    assert _sum_violation(tdcr2, r.q) < 1e-12


def test_q0_outside_the_limits_is_projected_to_the_nearest_feasible_point(tdcr2, octarm):
    from ccik.ik.context import context
    from ccik.ik.solve import project_start

    rng = np.random.default_rng(3)
    for robot in (tdcr2, octarm):
        ctx = context(ccik.make_model(robot, "allen"))
        for _ in range(20):
            lo, hi = robot.feasible_length_bounds.T
            q0 = lo + rng.uniform(-0.5, 1.5, robot.n_actuators) * (hi - lo)
            q, note = project_start(q0, ctx)
            ref = _nearest_feasible(robot, q0)
            assert np.max(np.abs(q - ref)) < 1e-9
            assert np.linalg.norm(q - q0) <= np.linalg.norm(ref - q0) + 1e-12
            assert ("projected" in note) == (np.max(np.abs(q - q0)) > 1e-9)
    model = ccik.make_model(octarm, "allen")
    q0 = octarm.rest_lengths + 0.5  # every length far above its limit
    r = solve_ik(model, model.fk(_bent(octarm))[:3, 3], q0=q0)
    assert r.success and "q0 projected onto the limits" in r.status


def test_rounding_level_q0_needs_no_note(octarm):
    model = ccik.make_model(octarm, "allen")
    q0 = octarm.feasible_length_bounds[:, 1] + 1e-12
    r = solve_ik(model, model.fk(_bent(octarm))[:3, 3], q0=q0)
    assert r.success and "projected" not in r.status


def test_cli_ik_projects_q0(tdcr2, capsys):
    target = ccik.make_model(tdcr2, "allen").fk(tdcr2.rest_lengths + np.array([0.002, -0.001, -0.001, 0, 0, 0]))
    args = ["ik", "--robot", "tdcr2", "--target", *map(str, map(float, target[:3, 3])),
            "--q0", "0.045", "0.045", "0.045", "0.04", "0.04", "0.04"]
    assert cli_main(args) == 0
    assert "q0 projected" in capsys.readouterr().out
    assert cli_main(["ik", "--robot", "tdcr2", "--target", "0", "0", "0.07", "--q0", "0.04"]) != 0
    assert "--q0 needs 6" in capsys.readouterr().err


# --- the posture objective never costs task accuracy -----------------------------------------

@pytest.mark.parametrize("set_name", ("octarm_position", "octarm_pose", "tdcr2_pose"))
def test_same_accuracy_with_and_without_posture_objective(set_name):
    ps = generate(set_name, 400)  # the first 400 of the 10,000-target sets of `ccik bench ik`
    robot = ccik.load_robot(ps.robot)
    model = ccik.make_model(robot, "allen")
    for tgt in ps.targets:
        for posture_weight in (1e-2, 0.0):
            r = solve_ik(model, tgt, posture_weight=posture_weight)
            T = model.fk(r.q)  # independent of the solver's own error report
            target_p = tgt[:3, 3] if np.ndim(tgt) == 2 else tgt
            assert r.success, (posture_weight, r.status)
            assert np.linalg.norm(T[:3, 3] - target_p) <= 1e-6
            if np.ndim(tgt) == 2:
                assert log_so3(T[:3, :3] @ tgt[:3, :3].T)[1] <= 1e-6
