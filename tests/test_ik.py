"""Tests of ccik.solve_ik: success on reachable targets, limits, the C/numpy agreement,
exact residual Jacobians (finite differences), input errors, unreachable targets."""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ccik
from ccik.ik import PointingTarget, PoseTarget, solve_ik
from ccik.ik.qp import project, step_qp
from ccik.ik.residual import inv_left_jacobian, log_so3, residual
from ccik.ik.targets import KIND_POINTING, KIND_POSE

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def allen_octarm(octarm):
    return ccik.make_model(octarm, "allen")


@pytest.fixture(scope="module")
def allen_tdcr2(tdcr2):
    return ccik.make_model(tdcr2, "allen")


def feasible(robot, rng, N):
    b = robot.feasible_length_bounds
    A, rhs = robot.sum_constraints()
    Q = b[:, 0] + rng.random((N, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    return np.array([project(q, b[:, 0], b[:, 1], A, rhs) for q in Q])


def violation(robot, q):
    b = robot.feasible_length_bounds
    v = max(np.max(b[:, 0] - q), np.max(q - b[:, 1]), 0.0)
    A, rhs = robot.sum_constraints()
    if A.shape[0]:
        v = max(v, np.max(np.abs(A @ q - rhs)))
    return v


def geodesic(Ra, Rb):
    return Rotation.from_matrix(Ra @ Rb.T).magnitude()


@pytest.mark.parametrize("backend", ["c", "numpy"])
@pytest.mark.parametrize("case", ["octarm_position", "octarm_pose", "tdcr2_pose", "octarm_pointing"])
def test_reachable_targets_succeed_within_limits(case, backend, allen_octarm, allen_tdcr2):
    model = allen_tdcr2 if case.startswith("tdcr2") else allen_octarm
    robot = model.robot
    rng = np.random.default_rng(zlib.crc32(case.encode()))  # stable across processes (not hash())
    N = 25 if backend == "c" else 8
    for q_true in feasible(robot, rng, N):
        T = model.fk(q_true)
        tgt = {"octarm_position": T[:3, 3], "octarm_pose": T, "tdcr2_pose": T,
               "octarm_pointing": PointingTarget(T[:3, 3], T[:3, 2])}[case]
        r = solve_ik(model, tgt, backend=backend)
        assert r.success, r.status
        assert violation(robot, r.q) <= 1e-12
        # errors re-measured independently of the solver
        Tq = model.fk(r.q)
        pe = np.linalg.norm(Tq[:3, 3] - T[:3, 3])
        assert pe <= 1e-6 and abs(pe - r.position_error) <= 1e-12
        if case.endswith("pose"):
            assert geodesic(Tq[:3, :3], T[:3, :3]) <= 1e-6
            assert abs(r.orientation_error - geodesic(Tq[:3, :3], T[:3, :3])) <= 1e-9
        elif case.endswith("pointing"):
            assert math.acos(min(1.0, Tq[:3, 2] @ T[:3, 2])) <= 1e-6 + 1e-8
        else:
            assert r.orientation_error is None
        if robot.has_pressure.all():
            p = robot.pressures_from_lengths(r.q)
            np.testing.assert_allclose(r.pressures, p, rtol=0, atol=1e-6)
            lim = robot.pressure_limits
            assert np.all(r.pressures >= lim[:, 0]) and np.all(r.pressures <= lim[:, 1])


@pytest.mark.slow
def test_c_and_numpy_agree(allen_octarm, allen_tdcr2):
    rng = np.random.default_rng(7)
    worst = 0.0
    for model in (allen_octarm, allen_tdcr2):
        for q_true in feasible(model.robot, rng, 10):
            T = model.fk(q_true)
            for tgt in (T[:3, 3], T, PointingTarget(T[:3, 3], T[:3, 2])):
                rc = solve_ik(model, tgt, backend="c")
                rn = solve_ik(model, tgt, backend="numpy")
                assert rc.success == rn.success and rc.iterations == rn.iterations
                worst = max(worst, np.max(np.abs(rc.q - rn.q)))
    assert worst <= 1e-8


def test_unreachable_returns_closest_point_within_limits(allen_octarm, octarm):
    b = octarm.feasible_length_bounds
    reach = sum(b[3 * i:3 * i + 3, 1].max() for i in range(3))
    rng = np.random.default_rng(3)
    for _ in range(4):
        u = rng.normal(size=3)
        target = 1.3 * reach * u / np.linalg.norm(u)
        r = solve_ik(allen_octarm, target, restarts=2)
        assert not r.success
        assert "unreachable" in r.status and f"{r.position_error:.3g}" in r.status
        assert violation(octarm, r.q) <= 1e-12
        assert r.position_error >= np.linalg.norm(target) - reach
        # closest point: no random in-limit configuration is closer
        P = allen_octarm.fk_batch(feasible(octarm, rng, 2000))[:, :3, 3]
        assert r.position_error <= np.min(np.linalg.norm(P - target, axis=1)) + 1e-9


def test_log_so3_and_inverse_left_jacobian_against_scipy_and_fd():
    rng = np.random.default_rng(0)
    angles = list(rng.uniform(0, math.pi, 50)) + [0.0, 1e-9, 1e-5, math.pi - 1e-7, math.pi - 1e-4, math.pi]
    for th in angles:
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        R = Rotation.from_rotvec(th * a).as_matrix()
        phi, theta = log_so3(R)
        assert abs(theta - th) <= 1e-9
        np.testing.assert_allclose(Rotation.from_rotvec(phi).as_matrix(), R, atol=1e-9)
    # d log(exp(ε w) R) / dε = J_l⁻¹(φ) w
    for _ in range(20):
        phi0 = rng.normal(size=3) * rng.uniform(0.1, 2.5)
        R = Rotation.from_rotvec(phi0).as_matrix()
        w = rng.normal(size=3)
        h = 1e-6
        fd = (log_so3(Rotation.from_rotvec(h * w).as_matrix() @ R)[0]
              - log_so3(Rotation.from_rotvec(-h * w).as_matrix() @ R)[0]) / (2 * h)
        np.testing.assert_allclose(inv_left_jacobian(*log_so3(R)) @ w, fd, atol=1e-7)


@pytest.mark.parametrize("kind", [KIND_POSE, KIND_POINTING])
def test_residual_jacobian_matches_finite_differences(kind, allen_octarm, octarm):
    rng = np.random.default_rng(kind)
    Q = feasible(octarm, rng, 6)
    for q, q_t in zip(Q[:3], Q[3:]):
        Tt = allen_octarm.fk(q_t)
        args = (kind, Tt[:3, 3], Tt[:3, :3], Tt[:3, 2], 0.7)
        T, J = allen_octarm.fk_jacobian(q)
        _, Jr, _, _ = residual(*args, T, J)
        h = 1e-7
        fd = np.zeros_like(Jr)
        for j in range(q.size):
            e = np.zeros(q.size)
            e[j] = h
            rp = residual(*args, allen_octarm.fk(q + e), J, jacobian=False)[0]
            rm = residual(*args, allen_octarm.fk(q - e), J, jacobian=False)[0]
            fd[:, j] = (rp - rm) / (2 * h)
        np.testing.assert_allclose(Jr, fd, atol=2e-6 * max(1.0, np.abs(fd).max()))


def test_numpy_qp_against_qpsolvers():
    qpsolvers = pytest.importorskip("qpsolvers")
    rng = np.random.default_rng(1)
    for _ in range(30):
        n = 6
        Jm = rng.normal(size=(6, n))
        H = Jm.T @ Jm + 1e-3 * np.eye(n)
        g = rng.normal(size=n)
        lo, hi = -rng.uniform(0, 0.5, n), rng.uniform(0, 0.5, n)
        A = np.zeros((2, n))
        A[0, :3] = A[1, 3:] = 1.0
        x, ok = step_qp(H, g, lo, hi, A)
        ref = qpsolvers.solve_qp(H, g, A=A, b=np.zeros(2), lb=lo, ub=hi, solver="daqp")
        assert ok
        np.testing.assert_allclose(x, ref, atol=1e-9)
        x0 = rng.normal(size=n) * 0.5
        lb, ub = -np.ones(n) * 0.3, np.ones(n) * 0.4
        b = np.array([0.2, -0.1])
        p = project(x0, lb, ub, A, b)
        refp = qpsolvers.solve_qp(np.eye(n), -x0, A=A, b=b, lb=lb, ub=ub, solver="daqp")
        np.testing.assert_allclose(p, refp, atol=1e-9)


@pytest.mark.parametrize("bad, match", [
    (np.array([0.1, np.nan, 0.5]), "finite"),
    (np.zeros(4), "shape"),
    (np.diag([1.0, 1.0, 2.0, 1.0]), "orthonormal"),
    (np.diag([1.0, 1.0, -1.0, 1.0]), "reflection"),
    ("abc", "target"),
])
def test_malformed_targets_raise(bad, match, allen_octarm):
    with pytest.raises(ValueError, match=match):
        solve_ik(allen_octarm, bad)


def test_malformed_options_raise(allen_octarm, octarm):
    p = allen_octarm.fk(octarm.rest_lengths + 0.01)[:3, 3]
    q_out = octarm.rest_lengths.copy()
    q_out[4] -= 0.01
    # a start outside the limits is a guess, projected, not an error
    r = solve_ik(allen_octarm, p, q0=q_out)
    assert r.success and r"q0[4]" in r.status and "projected" in r.status
    for kwargs, match in [({"q0": np.ones(3)}, "q0"), ({"solver": "x"}, "solver"),
                          ({"restarts": -1}, "restarts"), ({"max_iter": 0}, "max_iter"),
                          ({"q0": np.full(9, np.nan)}, "q0"), ({"time_limit": np.inf}, "time_limit"),
                          ({"orientation_weight": 1.0}, "orientation_weight")]:
        with pytest.raises(ValueError, match=match):
            solve_ik(allen_octarm, p, **kwargs)
    with pytest.raises(ValueError, match="orientation_weight"):
        PoseTarget(np.eye(4), orientation_weight=-1.0)


def test_q0_off_the_sum_constraint_is_projected(allen_tdcr2, tdcr2):
    q0 = tdcr2.rest_lengths.copy()
    q0[0] += 1e-4
    r = solve_ik(allen_tdcr2, allen_tdcr2.fk(tdcr2.rest_lengths), q0=q0)
    assert "q0 projected" in r.status and "sum" in r.status
    A, b = tdcr2.sum_constraints()
    assert np.max(np.abs(A @ r.q - b)) < 1e-12


def test_jones_straight_start_is_reported_not_raised(octarm):
    model = ccik.make_model(octarm, "jones")
    T = model.fk(octarm.rest_lengths + np.array([0.01, 0.02, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.005]))
    r = solve_ik(model, T[:3, 3], restarts=0)  # starts at q_rest: straight, Jacobian undefined
    assert not r.success and "singular" in r.status
    assert violation(octarm, r.q) <= 1e-12
    r = solve_ik(model, T[:3, 3], restarts=3)
    assert r.success and "singular" in r.status, r.status


@pytest.mark.parametrize("name", ["godage", "walker_frazelle"])
def test_other_models(name, octarm):
    model = ccik.make_model(octarm, name)
    q_t = octarm.rest_lengths + np.array([0.02, 0.05, 0.01, 0.03, 0.0, 0.04, 0.01, 0.03, 0.0])
    r = solve_ik(model, model.fk(q_t)[:3, 3])
    assert r.success, r.status


def test_ipopt_reference_agrees_on_success(allen_octarm, allen_tdcr2):
    """IPOPT is a local method: position targets from q_rest, pose targets from a start near
    the generating configuration (from q_rest it can stop in a local minimum of the pose cost)."""
    rng = np.random.default_rng(11)
    for model in (allen_octarm, allen_tdcr2):
        q_t = feasible(model.robot, rng, 1)[0]
        T = model.fk(q_t)
        r = solve_ik(model, T[:3, 3], solver="ipopt", restarts=0)
        assert r.success and r.solver == "ipopt", r.status
        assert violation(model.robot, r.q) <= 1e-12
        q0 = project(0.9 * q_t + 0.1 * model.robot.rest_lengths, *model.robot.feasible_length_bounds.T,
                     *model.robot.sum_constraints())
        r = solve_ik(model, T, q0=q0, solver="ipopt", restarts=0)
        assert r.success, r.status
        assert violation(model.robot, r.q) <= 1e-12


def test_redundancy_follows_q_rest(allen_octarm, octarm):
    """Two different rest postures give two different solutions, each nearer its own."""
    rng = np.random.default_rng(5)
    q_t = feasible(octarm, rng, 1)[0]
    p = allen_octarm.fk(q_t)[:3, 3]
    qa, qb = feasible(octarm, rng, 2)
    ra = solve_ik(allen_octarm, p, q_rest=qa)
    rb = solve_ik(allen_octarm, p, q_rest=qb)
    assert ra.success and rb.success
    assert np.linalg.norm(ra.q - qa) < np.linalg.norm(rb.q - qa)
    assert np.linalg.norm(rb.q - qb) < np.linalg.norm(ra.q - qb)


def test_restarts_deterministic(allen_octarm):
    target = np.array([1.5, 0.0, 0.2])
    r1 = solve_ik(allen_octarm, target, seed=4, restarts=2)
    r2 = solve_ik(allen_octarm, target, seed=4, restarts=2)
    np.testing.assert_array_equal(r1.q, r2.q)
    assert r1.restarts == 2


def test_committed_problem_sets_match_generator(allen_octarm):
    from ccik.bench.ik_sets import SETS, generate, to_json

    for name in ("octarm_position", "tdcr2_pose", "octarm_unreachable", "crvis_2seg_inext"):
        data = json.loads((ROOT / "problems" / "ik" / f"{name}.json").read_text())
        regen = to_json(generate(name, data["n"]))
        np.testing.assert_array_equal(np.array(regen["targets"]), np.array(data["targets"]))
    data = json.loads((ROOT / "problems" / "ik" / "octarm_position.json").read_text())
    P = allen_octarm.fk_batch(np.array(data["q_true"]))[:, :3, 3]
    np.testing.assert_allclose(P, np.array(data["targets"]), atol=1e-15)
    assert set(SETS) == {p.stem for p in (ROOT / "problems" / "ik").glob("*.json")}


@pytest.mark.parametrize("kind", ["position", "pose"])
def test_solution_is_nearest_to_rest_against_ipopt(kind, allen_octarm, octarm):
    """Redundancy resolution, checked against an independent solver: IPOPT's exact
    min |q − q_rest| s.t. task = 0, limits, started at the LM solution, may not find a point
    more than 1 % nearer to q_rest (the LM's posture phase is bounded, so it is close, not exact)."""
    rng = np.random.default_rng(21)
    for q_t in feasible(octarm, rng, 4):
        T = allen_octarm.fk(q_t)
        tgt = T[:3, 3] if kind == "position" else T
        r = solve_ik(allen_octarm, tgt)
        ref = solve_ik(allen_octarm, tgt, q0=r.q, solver="ipopt", restarts=0)
        assert r.success and ref.success
        d_lm, d_ref = (np.linalg.norm(x - octarm.rest_lengths) for x in (r.q, ref.q))
        assert d_lm <= 1.01 * d_ref
        assert d_ref <= d_lm + 1e-9


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_time_limit_bounds_the_call(backend, allen_octarm, octarm):
    r = solve_ik(allen_octarm, np.array([2.0, 0.0, 0.0]), restarts=50, time_limit=1e-9, backend=backend)
    assert not r.success and "time limit" in r.status
    assert r.restarts == 0
    assert violation(octarm, r.q) <= 1e-12


def test_pointing_target_validation():
    with pytest.raises(ValueError, match="direction"):
        PointingTarget([0, 0, 0.5], [0, 0, 0])
    t = PointingTarget([0, 0, 0.5], [0, 0, 2.0])
    np.testing.assert_array_equal(t.direction, [0, 0, 1.0])


def test_solve_ik_from_threads_sharing_a_model_matches_serial_results():
    import threading

    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    rng = np.random.default_rng(7)
    lo, hi = model.robot.length_limits.T
    targets = [model.fk(lo + (hi - lo) * rng.random(lo.size))[:3, 3] for _ in range(40)]
    serial = [ccik.solve_ik(model, p, restarts=2).q for p in targets]
    results = {}

    def work(k):
        for rep in range(3):
            for i, p in enumerate(targets):
                results[(k, rep, i)] = ccik.solve_ik(model, p, restarts=2).q

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(np.array_equal(q, serial[i]) for (_, _, i), q in results.items())
