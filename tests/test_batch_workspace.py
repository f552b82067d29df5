"""ccik.batch.workspace: sampling within every limit, voxel volume, figure, dexterity."""

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch.workspace import explore_actuator_space, sample_actuator_space, voxel_volume


def test_voxel_volume_of_a_filled_cube_and_a_point():
    rng = np.random.default_rng(0)
    P = rng.random((200_000, 3)) * 0.5  # a 0.5 m cube, every 0.05 m voxel hit
    vol, count = voxel_volume(P, 0.05)
    assert count == 1000 and vol == pytest.approx(0.125, rel=1e-12)
    assert voxel_volume(np.array([[0.3, -2.0, 7.0]]), 0.1) == pytest.approx((1e-3, 1))
    assert voxel_volume(np.zeros((0, 3)), 0.1) == (0.0, 0)


@pytest.mark.parametrize("method", ["uniform", "sobol"])
def test_samples_within_limits_and_on_the_sum_planes(tdcr2, octarm, method):
    for robot in (tdcr2, octarm):
        Q = sample_actuator_space(robot, 5000, seed=1, method=method)
        b = robot.feasible_length_bounds
        assert Q.shape == (5000, robot.n_actuators)
        assert np.all((Q >= b[:, 0] - 1e-15) & (Q <= b[:, 1] + 1e-15))
        A, s = robot.sum_constraints()
        if A.shape[0]:
            assert np.abs(Q @ A.T - s).max() < 1e-12
    # uniform in the box: each extensible actuator's mean is mid-range (4 sigma of the sample mean)
    Q = sample_actuator_space(octarm, 20000, seed=2, method=method)
    b = octarm.feasible_length_bounds
    mid, half = b.mean(axis=1), (b[:, 1] - b[:, 0]) / 2
    assert np.all(np.abs(Q.mean(axis=0) - mid) < 4 * half / np.sqrt(3 * 20000))


def test_bad_arguments(octarm):
    model = ccik.make_model(octarm, "allen")
    with pytest.raises(ValueError, match="n_samples"):
        batch.workspace(model, 0)
    with pytest.raises(ValueError, match="method"):
        batch.workspace(model, 10, method="grid")
    with pytest.raises(ValueError, match="resolution"):
        batch.workspace(model, 10, resolution=-1.0)


def test_explore_stays_within_limits_and_reaches_further(tdcr2, octarm):
    for robot in (tdcr2, octarm):
        model = ccik.make_model(robot, "allen")
        Q, P, Z = explore_actuator_space(model, 4000, 0.02, seed=3)
        b = robot.feasible_length_bounds
        assert np.all((Q >= b[:, 0]) & (Q <= b[:, 1]))
        A, s = robot.sum_constraints()
        if A.shape[0]:
            assert np.abs(Q @ A.T - s).max() < 1e-12
        T = model.fk_batch(Q)
        assert np.array_equal(P, T[:, :3, 3]) and np.array_equal(Z, T[:, :3, 2])
    # a chord is never longer than its arc: |p| <= sum of the sections' longest lengths
    reach = sum(b[3 * i:3 * i + 3, 1].max() for i in range(octarm.n_sections))
    assert np.linalg.norm(P, axis=1).max() <= reach
    model = ccik.make_model(octarm, "allen")
    h = 0.08
    v_explore = batch.workspace(model, 20000, method="explore", resolution=h).volume
    v_sobol = batch.workspace(model, 20000, method="sobol", resolution=h).volume
    assert v_explore > v_sobol  # the voxel count only grows with coverage


def test_workspace_convergence_plot_and_dexterity(octarm, tmp_path):
    model = ccik.make_model(octarm, "allen")
    ws = batch.workspace(model, 20000, seed=4)
    assert [m for m, _ in ws.convergence] == [200, 2000, 20000]
    assert ws.convergence[-1][1] == ws.volume and ws.volume == ws.voxels * ws.resolution ** 3
    assert ws.resolution == pytest.approx(sum(s.rest_length for s in octarm.sections) / 10)
    assert np.allclose(np.linalg.norm(ws.directions, axis=1), 1.0)
    path = ws.plot(tmp_path / "ws.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    centres, frac = ws.dexterity()
    assert len(centres) == ws.voxels and np.all((frac > 0) & (frac <= 1))
    assert np.all(centres >= ws.bounds[:, 0] - ws.resolution) and np.all(centres <= ws.bounds[:, 1] + ws.resolution)
    s = ws.summary()
    assert s["samples"] == 20000 and s["relative_change_last_decade"] == ws.relative_change


def test_dexterity_equals_a_brute_force_count(octarm):
    ws = batch.workspace(ccik.make_model(octarm, "allen"), 3000, method="uniform", resolution=0.1)
    bins = 4
    cells: dict = {}
    for p, z in zip(ws.points, ws.directions):
        voxel = tuple(int(v) for v in np.floor(p / 0.1))
        theta_band = min(int((z[2] + 1) / 2 * bins), bins - 1)
        phi_band = min(int((np.arctan2(z[1], z[0]) + np.pi) / (2 * np.pi) * 2 * bins), 2 * bins - 1)
        cells.setdefault(voxel, set()).add((theta_band, phi_band))
    centres, frac = ws.dexterity(bins=bins)
    got = {tuple(int(v) for v in np.floor(c / 0.1)): f for c, f in zip(centres, frac)}
    assert got.keys() == cells.keys()
    assert all(got[k] == len(v) / (2 * bins * bins) for k, v in cells.items())
    with pytest.raises(ValueError, match="bins"):
        ws.dexterity(bins=0)
