"""Far, huge and tiny targets: every path of IK (ccik.solve_ik's one-call C path and its Python
path, ccik.batch.solve_ik with any threads and chunks, and the baked position kernel of large
batches) applies the same far-target rule, so batch row k is solve_ik's result for target k in
every field; and the far rule itself solves in the target's direction."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch import ik as batch_ik
from ccik.ik.context import baked_position_fkj, context
from ccik.ik.far import FAR_FACTOR, far_distance
from ccik.ik.solve import solve_ik_loop

from ccik.batch.workspace import sample_actuator_space

# ccik.solve_ik's status text (the final run's reason, in parentheses) -> ccik.batch's status name
REASONS = {"iteration limit reached": "max_iter", "stalled at a local minimum": "stalled",
           "model singular at the start point": "singular_start", "a step QP failed": "qp_failed",
           "bad input to the C solver": "bad_input"}


def random_robot(rng):
    """Three sections, the middle one inextensible (sum constraints)."""
    sections = []
    for i in range(3):
        L0 = rng.uniform(0.08, 0.3)
        ext = i != 1
        lo, hi = (0.8 * L0, 1.2 * L0) if ext else (0.9 * L0, 1.1 * L0)
        sections.append(ccik.Section(rest_length=L0, radius=L0 * rng.uniform(0.1, 0.15), extensible=ext,
                                     length_limits=(lo, hi), offset=rng.uniform(0, 1)))
    return ccik.Robot(sections=sections, name="random3")


@pytest.fixture(scope="module", params=["octarm", "tdcr2", "random"])
def model(request):
    robot = random_robot(np.random.default_rng(31)) if request.param == "random" else ccik.load_robot(request.param)
    m = ccik.make_model(robot, "allen")
    if m._kernels is None:
        pytest.skip("no compiled kernels (no C compiler)")
    return m


def far_of(model) -> float:
    """The far distance, from its definition: FAR_FACTOR × (1 + the longest possible robot)."""
    return FAR_FACTOR * (1.0 + float(np.sum(model.robot.feasible_length_bounds[:, 1])))


def positions(model, seed) -> np.ndarray:
    """Normal (reachable and just out of reach), tiny, boundary, huge and beyond-double targets."""
    rng = np.random.default_rng(seed)
    far = far_of(model)
    P = list(model.fk_batch(sample_actuator_space(model.robot, 4, seed=seed, method="uniform"))[:, :3, 3])
    P += [1.5 * P[0], np.zeros(3), np.array([1e-300, 0.0, 0.0]), np.array([0.0, -5e-324, 1e-12])]
    axes = np.vstack([np.eye(3), -np.eye(3)])
    dirs = rng.normal(size=(4, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for scale in (1e6, 1e7, 1e15, 1e150, 1e300):
        P += list(scale * axes) + list(scale * dirs)
    P += [np.array([far, 0.0, 0.0]), np.array([0.0, np.nextafter(far, np.inf), 0.0]),
          far * dirs[0], 0.5 * far * dirs[1], np.array([1.7e308, -1.7e308, 0.0])]
    return np.array(P)


def expected_status(r) -> str:
    if r.success:
        return "converged"
    if "time limit" in r.status:
        return "time_limit"
    if "the limits admit no configuration" in r.status:
        return "infeasible_limits"
    found = re.search(r"after \d+ starts? \(([^)]*)\)", r.status)
    return REASONS[found.group(1)] if found else "singular_start"


def assert_row_is(res, k, r, kind):
    assert np.array_equal(res.q[k], r.q), k
    if r.pressures is None:
        assert res.pressures is None
    else:
        assert np.array_equal(res.pressures[k], r.pressures), k
    assert bool(res.success[k]) == r.success, k
    assert res.status_names[k] == expected_status(r), (k, res.status_names[k], r.status)
    assert bool(res.time_limited[k]) == ("time limit" in r.status)
    pe = res.position_error[k]
    assert pe == r.position_error or (math.isnan(pe) and math.isnan(r.position_error)), (k, pe, r.position_error)
    if kind == "position":
        assert math.isnan(res.orientation_error[k]) and r.orientation_error is None
    else:
        oe = res.orientation_error[k]
        assert oe == r.orientation_error or (math.isnan(oe) and math.isnan(r.orientation_error)), k
    assert res.iterations[k] == r.iterations and res.restarts[k] == r.restarts, k
    assert res.errors == []


def kind_targets(model, P, kind, seed):
    """(batch targets, the single targets) of `kind` at positions P: random reachable rotations."""
    rng = np.random.default_rng(seed)
    T = model.fk_batch(sample_actuator_space(model.robot, len(P), seed=seed, method="uniform"))
    T[:, :3, 3] = P
    if kind == "position":
        return P, list(P)
    if kind == "pose":
        return T, list(T)
    Z = T[:, :3, 2] * rng.uniform(0.5, 2.0, size=(len(P), 1))
    return batch.PointingTargets(P, Z), [ccik.PointingTarget(p, z) for p, z in zip(P, Z)]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["position", "pose", "pointing"])
def test_batch_rows_are_solve_ik_for_far_huge_tiny_and_normal_targets(model, kind):
    P = positions(model, seed=41)
    targets, singles = kind_targets(model, P, kind, seed=42)
    expected = [ccik.solve_ik(model, t) for t in singles]
    for workers, chunk in ((1, None), (2, 7), (2, 1)):
        res = batch.solve_ik(model, targets, workers=workers, chunk_size=chunk, progress=False)
        assert len(res) == len(P)
        for k, r in enumerate(expected):
            assert_row_is(res, k, r, kind)


def test_far_targets_are_solved_in_their_direction(model):
    """Independent of the clamp's code: every target beyond the far distance along one axis gives
    the q of the target at the far distance itself, its error is |tip − target| from FK, and
    the tip is no farther from it than the rest pose's (the closest configuration)."""
    far = far_of(model)
    assert far == far_distance(context(model).ub)
    rest_tip = model.fk(model.robot.rest_lengths)[:3, 3]
    for u in np.vstack([np.eye(3), -np.eye(3)]):
        at_far = ccik.solve_ik(model, far * u)
        for scale in (1.01 * far, 1e15, 1e150, 1e300):
            r = ccik.solve_ik(model, scale * u)
            assert np.array_equal(r.q, at_far.q), (u, scale)
            tip = model.fk(r.q)[:3, 3]
            assert r.position_error == pytest.approx(np.linalg.norm((tip - scale * u) / scale) * scale, rel=1e-12)
            assert tip @ u >= rest_tip @ u - 1e-12
            b = batch.solve_ik(model, (scale * u)[None], progress=False)
            assert np.array_equal(b.q[0], r.q) and b.position_error[0] == r.position_error
    # beyond the largest double |p| overflows: still solved in its direction, not towards the origin
    u = np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0)
    r = ccik.solve_ik(model, np.array([1.7e308, -1.7e308, 0.0]))
    assert np.allclose(r.q, ccik.solve_ik(model, far * u).q, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_one_call_path_equals_python_path_for_far_and_tiny_targets(model):
    for p in positions(model, seed=43):
        fast = ccik.solve_ik(model, p)
        ref = solve_ik_loop(model, p, None, "lm", None, None, "rest", 10, 0, 100, 1.0, 1e-6, 1e-6, 1e-2, 15, "auto", 0.0)
        assert np.array_equal(fast.q, ref.q)
        for f in ("success", "position_error", "iterations", "restarts", "status", "backend"):
            assert getattr(fast, f) == getattr(ref, f), (f, p)


def test_baked_kernel_batch_rows_are_solve_ik_for_far_targets(model, monkeypatch):
    if baked_position_fkj(model, context(model)) is None:
        pytest.skip("no baked position kernel for this robot")
    P = positions(model, seed=44)
    expected = [ccik.solve_ik(model, p) for p in P]
    # the documented size threshold, lowered so that this batch runs on the baked kernel
    monkeypatch.setattr(batch_ik, "BAKE_MIN_TARGETS", 1)
    assert batch_ik.make_job(model, P, None, {}).bake
    for workers, chunk in ((1, None), (2, 5)):
        res = batch.solve_ik(model, P, workers=workers, chunk_size=chunk, progress=False)
        for k, r in enumerate(expected):
            assert_row_is(res, k, r, "position")
