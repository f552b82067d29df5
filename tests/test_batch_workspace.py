"""ccik.batch.workspace: sampling within every limit, voxel volume, figure, dexterity."""

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch.workspace import (CENTRE_TOL, NEIGHBOURS, explore_actuator_space, reachable_centres,
                                  sample_actuator_space, voxel_volume)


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


@pytest.mark.slow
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


@pytest.mark.slow
def test_workspace_convergence_plot_and_dexterity(octarm, tmp_path):
    model = ccik.make_model(octarm, "allen")
    ws = batch.workspace(model, 20000, seed=4)
    assert [m for m, _ in ws.convergence] == [2000, 6666, 20000]
    assert [m for m, _ in ws.sampled_convergence] == [2000, 6666, 20000]
    assert ws.convergence[-1][1] == ws.volume and ws.volume == pytest.approx(ws.voxels * ws.resolution ** 3, rel=1e-12)
    assert ws.sampled_volume == voxel_volume(ws.points, ws.resolution)[0]
    assert ws.resolution == pytest.approx(sum(s.rest_length for s in octarm.sections) / 10)
    assert np.allclose(np.linalg.norm(ws.directions, axis=1), 1.0)
    path = ws.plot(tmp_path / "ws.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    centres, frac = ws.dexterity()
    assert len(centres) == ws.sampled_voxels and np.all((frac > 0) & (frac <= 1))
    assert np.all(centres >= ws.bounds[:, 0] - ws.resolution) and np.all(centres <= ws.bounds[:, 1] + ws.resolution)
    s = ws.summary()
    assert s["samples"] == 20000 and s["relative_change_last_decade"] == ws.relative_change
    assert ws.relative_change == abs(ws.convergence[-1][1] - ws.convergence[0][1]) / ws.volume


def _four_section_tendon_arm():
    sec = dict(rest_length=0.05, radius=0.006, length_limits=(0.046, 0.054), extensible=False)
    return ccik.Robot(name="tendon4", sections=tuple(ccik.Section(**sec) for _ in range(4)))


@pytest.mark.parametrize("robot_name", ["tdcr2", "octarm", "tendon4"])
@pytest.mark.slow
def test_reached_centres_are_certified_and_converge_in_the_sample_count(robot_name, request):
    """Every counted centre is reached: FK (the per-call model, not the batch path) of its actuator
    lengths lies within CENTRE_TOL of it, within every limit. And the volume from 10x fewer
    samples is within 1 % (the sampled-voxel count is not: it keeps growing on octarm)."""
    robot = _four_section_tendon_arm() if robot_name == "tendon4" else request.getfixturevalue(robot_name)
    model = ccik.make_model(robot, "allen")
    h = 0.2 if robot_name == "octarm" else None  # coarse voxels keep the test fast; default elsewhere
    n = 5000 if robot_name == "tendon4" else 20000
    ws = batch.workspace(model, n, seed=7, resolution=h)
    centres, q, tried = reachable_centres(model, ws.actuator_lengths, ws.points, ws.resolution)
    assert np.array_equal(centres, ws.centres) and tried == ws.centres_tried and len(centres) > 20
    b = robot.feasible_length_bounds
    assert np.all((q >= b[:, 0] - 1e-12) & (q <= b[:, 1] + 1e-12))
    A, sums = robot.sum_constraints()
    if A.shape[0]:
        assert np.abs(q @ A.T - sums).max() < 1e-9
    tips = np.array([model.fk(qi)[:3, 3] for qi in q[:: max(1, len(q) // 300)]])
    assert np.linalg.norm(tips - centres[:: max(1, len(q) // 300)], axis=1).max() <= CENTRE_TOL * (1 + 1e-9)
    # centres lie on the voxel lattice, at distinct voxels
    idx = centres / ws.resolution - 0.5
    assert np.allclose(idx, np.round(idx), atol=1e-9) and len(np.unique(np.round(idx), axis=0)) == len(idx)
    (m0, v0), (m1, v1) = ws.convergence[0], ws.convergence[-1]
    assert (m0, m1) == (n // 10, n) and abs(v1 - v0) / v1 < 0.01


@pytest.mark.slow
def test_unreached_neighbours_are_unreachable(tdcr2):
    """The flood tried every neighbour of a reached centre; those it did not reach are checked
    with the per-target solver and many more restarts: (almost) none of them is reachable."""
    model = ccik.make_model(tdcr2, "allen")
    ws = batch.workspace(model, 5000, seed=2, convergence=False)
    h = ws.resolution
    lattice = {tuple(v) for v in np.round(ws.centres / h - 0.5).astype(int).tolist()}
    rim = {tuple(np.add(v, o)) for v in lattice for o in NEIGHBOURS.tolist()} - lattice
    rim = np.array(sorted(rim))
    rng = np.random.default_rng(0)
    pick = rim[rng.choice(len(rim), size=min(40, len(rim)), replace=False)]
    found = sum(ccik.solve_ik(model, (p + 0.5) * h, restarts=30, seed=1).success for p in pick)
    assert found <= 2, f"{found} of {len(pick)} unreached neighbours are reachable"


@pytest.mark.slow
def test_volume_of_a_single_section_against_dense_sampling():
    """One extensible section: 3 actuators map onto a 3-D workspace. Brute force: the voxels whose
    centre lies within h/10 of one of 2·10⁶ uniform samples' tips. Nearly all of them are
    counted, and those that are not are found unreachable by the per-target solver with 30
    restarts (they lie just outside the workspace)."""
    robot = ccik.Robot(name="one", sections=(ccik.Section(rest_length=0.2, radius=0.02,
                                                          length_limits=(0.16, 0.26)),))
    model = ccik.make_model(robot, "allen")
    h = 0.01
    ws = batch.workspace(model, 3000, seed=1, resolution=h, convergence=False)
    Q = sample_actuator_space(robot, 2_000_000, seed=5, method="uniform")
    P = model.fk_batch(Q)[:, :3, 3]
    near = np.abs(P / h - 0.5 - np.round(P / h - 0.5)).max(axis=1) <= 0.1
    dense = {tuple(v) for v in np.round(P[near] / h - 0.5).astype(int).tolist()}
    got = {tuple(v) for v in np.round(ws.centres / h - 0.5).astype(int).tolist()}
    assert len(dense) > 200 and len(dense - got) <= 0.1 * len(dense)
    missed = np.array(sorted(dense - got))
    pick = missed[np.random.default_rng(0).choice(len(missed), size=min(30, len(missed)), replace=False)]
    found = sum(ccik.solve_ik(model, (v + 0.5) * h, restarts=30, seed=1).success for v in pick)
    assert found <= 1, f"{found} of {len(pick)} missed centres are reachable"


@pytest.mark.slow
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


def test_too_fine_a_resolution_is_refused_before_the_ik(octarm):
    with pytest.raises(ValueError, match="resolution .* too fine"):
        batch.workspace(ccik.make_model(octarm, "allen"), 200_000, resolution=0.002)
