"""Tracking against a plant whose tip "rotation" is not a rotation (a truncated Godage series):
position runs feed back the position only, pose runs the nearest rotation, reported in the summary."""

import numpy as np
import pytest
from scipy.linalg import polar

import ccik
from ccik.control import ResolvedRateController, Trajectory, track
from ccik.control.plant import parse_plant
from ccik.control.reference import so3_log
from ccik.control.tracking import plant_feedback


@pytest.fixture(scope="module")
def octarm_allen():
    robot = ccik.load_robot("octarm")
    return robot, ccik.make_model(robot, "allen")


def _deviation(R):
    return float(np.abs(R.T @ R - np.eye(3)).max())


def test_plant_feedback_position_only_and_nearest_rotation():
    rng = np.random.default_rng(3)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    T = np.eye(4)
    T[:3, :3] = R @ (np.eye(3) + 0.04 * rng.normal(size=(3, 3)))  # off a rotation by a few %
    T[:3, 3] = rng.normal(size=3)
    M, dev = plant_feedback(T, pose=False)
    assert np.array_equal(M[:3, :3], np.eye(3)) and np.array_equal(M[:3, 3], T[:3, 3])
    assert dev == pytest.approx(_deviation(T[:3, :3]), rel=0, abs=0) and dev > 0.01
    M, dev = plant_feedback(T, pose=True)
    U, _ = polar(T[:3, :3])  # independent polar factor
    assert np.allclose(M[:3, :3], U, atol=1e-14) and np.array_equal(M[:3, 3], T[:3, 3])
    assert _deviation(M[:3, :3]) < 1e-14
    bad = T.copy()
    bad[:3, :3] = -np.eye(3)
    with pytest.raises(ValueError, match="not near a rotation"):
        plant_feedback(bad, pose=True)


def _random_trajectory(model, rng, pose: bool, k: int) -> Trajectory:
    b = model.robot.feasible_length_bounds
    q = b.mean(axis=1) + 0.6 * 0.5 * (b[:, 1] - b[:, 0]) * rng.uniform(-1, 1, model.n_actuators)
    T = model.fk(q)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    start = np.cross(axis, rng.normal(size=3))
    start /= np.linalg.norm(start)
    orientation = None
    if pose:
        w = rng.normal(size=3)
        orientation = dict(rotation_vector=so3_log(T[:3, :3]).tolist(), axis=(w / np.linalg.norm(w)).tolist(),
                           amplitude=0.05, frequency=0.3)
    return Trajectory(f"random{k}", "circle", 1.2,
                      dict(center=T[:3, 3].tolist(), radius=float(rng.uniform(0.005, 0.02)), axis=axis.tolist(),
                           start_direction=start.tolist(), speed=float(rng.uniform(0.01, 0.03))),
                      ramp=0.3, dt=0.01, orientation=orientation)


@pytest.mark.slow
def test_random_runs_on_truncated_godage_plants(octarm_allen):
    robot, model = octarm_allen
    rng = np.random.default_rng(7)
    plants = {order: parse_plant(f"godage:order={order}", robot) for order in (2, 3)}
    worst_seen = 0.0
    for k in range(40):
        pose = k % 2 == 1
        plant = plants[2 + (k // 2) % 2]
        tr = _random_trajectory(model, rng, pose, k)
        ctrl = ResolvedRateController(model, 0.01)
        res = track(model, tr, ctrl, plant, check_reachable=False, settle_steps=200, transient=0.5)
        s = res.summary(0.5)
        # independent: the deviation of the plant's own rotation at every recorded state
        dev = max(_deviation(plant.fk(q)[:3, :3]) for q in res.q[:-1])
        assert s["plant_rotation_deviation"] == pytest.approx(dev, rel=1e-12, abs=1e-15)
        assert s["plant_rotation_reorthonormalised"] == (pose and dev > 0)
        assert not any(st in ("error", "model_error") for st in res.statuses)
        worst_seen = max(worst_seen, dev)
    assert worst_seen > 0.05  # the runs did reach rotations the controller's 0.05 check refuses


def test_position_run_ignores_the_plant_rotation(octarm_allen):
    """Scaling the plant's rotation part (not a rotation any more) changes nothing in a position run."""
    robot, model = octarm_allen
    plant = parse_plant("godage:order=3", robot)

    class Skewed:
        name = "skewed"

        def fk(self, q):  # a plant of the user's: fk(q) alone
            T = plant.fk(q, allow_outside_limits=True).copy()
            T[:3, :3] *= 1.3
            return T

    tr = _random_trajectory(model, np.random.default_rng(1), False, 0)
    runs = [track(model, tr, ResolvedRateController(model, 0.01), p, check_reachable=False, settle_steps=100,
                  transient=0.5) for p in (plant, Skewed())]
    assert np.array_equal(runs[0].q, runs[1].q)
