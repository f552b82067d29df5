"""The posture objective only chooses among solutions (lexicographic): for every model, robot and
target kind, a target solved without the posture term is solved with it too, and never worse."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

import ccik
from ccik.ik import PointingTarget, solve_ik
from ccik.ik.qp import project


def random_robot(rng):
    sections = []
    for i in range(3):
        L0 = rng.uniform(0.08, 0.3)
        ext = i != 1  # one inextensible (tendon-like) section
        lo, hi = (0.8 * L0, 1.2 * L0) if ext else (0.9 * L0, 1.1 * L0)
        sections.append(ccik.Section(rest_length=L0, radius=L0 * rng.uniform(0.1, 0.15), extensible=ext,
                                     length_limits=(lo, hi), offset=rng.uniform(0, 1)))
    return ccik.Robot(sections=sections, name="random3")


def targets(robot, model, rng, N):
    b = robot.feasible_length_bounds
    A, rhs = robot.sum_constraints()
    out = []
    for _ in range(N):
        q = b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0])
        # half the lengths at a limit: the corners, where solvers (and the posture pull) struggle
        q = np.where(rng.random(q.size) < 0.5, np.where(rng.random(q.size) < 0.5, b[:, 0], b[:, 1]), q)
        q = project(q, b[:, 0], b[:, 1], A, rhs)
        T = model.fk(q)
        out += [T[:3, 3], T, PointingTarget(T[:3, 3], T[:3, 2])]
    return out


@pytest.mark.parametrize("model_name", ["allen", "godage", "walker_frazelle"])
@pytest.mark.parametrize("robot_name", ["octarm", "tdcr2", "random"])
def test_success_with_posture_contains_success_without(robot_name, model_name):
    rng = np.random.default_rng(zlib.crc32(f"{robot_name}-{model_name}".encode()))
    robot = random_robot(rng) if robot_name == "random" else ccik.load_robot(robot_name)
    model = ccik.make_model(robot, model_name)
    for tgt in targets(robot, model, rng, 60):
        plain = solve_ik(model, tgt, posture_weight=0.0, restarts=3)
        posture = solve_ik(model, tgt, restarts=3)
        if plain.success:
            assert posture.success, (posture.status, plain.status)
        # re-measured independently of the solver
        for r in (plain, posture):
            T = model.fk(r.q)
            p = tgt if isinstance(tgt, np.ndarray) and tgt.shape == (3,) else (
                tgt[:3, 3] if isinstance(tgt, np.ndarray) else tgt.position)
            assert abs(np.linalg.norm(T[:3, 3] - p) - r.position_error) <= 1e-9


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_reported_cases_where_the_posture_pull_lost_the_target(backend):
    """The tester's cases: each solved at the first non-singular start without the posture term; with it, the
    posture phase drifted to a local minimum (9.6e-6 m, 6.5 mm) on every start."""
    octarm = ccik.load_robot("octarm")
    godage = ccik.make_model(octarm, "godage")
    T = godage.fk(np.array([0.3, 0.3, 0.3, 0.375, 0.3605, 0.2803, 0.2641, 0.2675, 0.26]))
    wf = ccik.make_model(octarm, "walker_frazelle")
    cases = [(godage, PointingTarget(T[:3, 3], T[:3, 2])),
             (wf, wf.fk(np.array([0.3139, 0.3063, 0.4047, 0.3771, 0.3597, 0.3777, 0.2763, 0.2724, 0.3411])))]
    for model, tgt in cases:
        plain = solve_ik(model, tgt, posture_weight=0.0, backend=backend)
        assert plain.success, plain.status
        r = solve_ik(model, tgt, backend=backend)
        assert r.success and r.restarts <= plain.restarts, r.status
        T = model.fk(r.q)
        p = tgt.position if isinstance(tgt, PointingTarget) else tgt[:3, 3]
        assert np.linalg.norm(T[:3, 3] - p) <= 1e-6
