"""ccik.batch: batch IK equals per-target solve_ik bit for bit; FK / Jacobian batches; results I/O."""

import pickle

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch.workspace import sample_actuator_space



def reachable_positions(model, n, seed):
    Q = sample_actuator_space(model.robot, n, seed=seed, method="uniform")
    return model.fk_batch(Q)


def assert_rows_equal(res, singles, kind="position"):
    assert len(res) == len(singles)
    assert np.array_equal(res.q, np.array([s.q for s in singles]))
    assert np.array_equal(res.position_error, np.array([s.position_error for s in singles]), equal_nan=True)
    assert np.array_equal(res.iterations, np.array([s.iterations for s in singles]))
    assert np.array_equal(res.restarts, np.array([s.restarts for s in singles]))
    assert np.array_equal(res.success, np.array([s.success for s in singles]))
    if kind == "position":
        assert np.isnan(res.orientation_error).all() and all(s.orientation_error is None for s in singles)
    else:
        assert np.array_equal(res.orientation_error, np.array([s.orientation_error for s in singles]), equal_nan=True)
    if singles[0].pressures is not None:
        assert np.array_equal(res.pressures, np.array([s.pressures for s in singles]))


@pytest.fixture(scope="module")
def allen(octarm):
    return ccik.make_model(octarm, "allen")


def test_positions_bit_for_bit_whatever_the_chunking(allen):
    T = reachable_positions(allen, 300, seed=3)
    P = T[:, :3, 3].copy()
    P[::25] += [0, 0, 1.5]  # beyond the longest arm: unreachable rows: success False, restarts used
    singles = [ccik.solve_ik(allen, p) for p in P]
    for workers, chunk in ((1, None), (2, 7), (3, 64), (2, 1000)):
        res = batch.solve_ik(allen, P, workers=workers, chunk_size=chunk, progress=False)
        assert_rows_equal(res, singles)
    assert not res.success[::25].any() and res.success.sum() >= 288 - 3
    names = set(res.status_names[::25])
    assert names <= {"stalled", "max_iter"}, names
    b = allen.robot.feasible_length_bounds
    assert np.all((res.q >= b[:, 0]) & (res.q <= b[:, 1]))


def test_poses_and_pointing_bit_for_bit(allen):
    T = reachable_positions(allen, 60, seed=4)
    singles = [ccik.solve_ik(allen, t) for t in T]
    assert_rows_equal(batch.solve_ik(allen, T, workers=2, chunk_size=9, progress=False), singles, "pose")
    Z = T[:, :3, 2] * np.linspace(0.5, 3, len(T))[:, None]  # not unit: normalised like PointingTarget
    pts = batch.PointingTargets(T[:, :3, 3], Z)
    singles = [ccik.solve_ik(allen, ccik.PointingTarget(p, z)) for p, z in zip(T[:, :3, 3], Z)]
    assert_rows_equal(batch.solve_ik(allen, pts, workers=2, chunk_size=11, progress=False), singles, "pointing")
    objs = [ccik.PointingTarget(p, z, 0.3) for p, z in zip(T[:, :3, 3], Z)]
    singles = [ccik.solve_ik(allen, t) for t in objs]
    assert_rows_equal(batch.solve_ik(allen, objs, progress=False), singles, "pointing")


def test_tendon_arm_with_sums_q0_rows_and_options(tdcr2):
    model = ccik.make_model(tdcr2, "jones")
    Q = sample_actuator_space(tdcr2, 80, seed=5, method="uniform")
    A, b = tdcr2.sum_constraints()
    assert np.abs(Q @ A.T - b).max() < 1e-12
    P = model.fk_batch(Q)[:, :3, 3]
    q0 = sample_actuator_space(tdcr2, 80, seed=6, method="uniform")
    opts = dict(restarts=2, seed=7, max_iter=60, posture_weight=0.0, redundancy="q0")
    singles = [ccik.solve_ik(model, p, q, **opts) for p, q in zip(P, q0)]
    res = batch.solve_ik(model, P, q0, workers=2, chunk_size=13, progress=False, **opts)
    assert_rows_equal(res, singles)
    assert res.pressures is None


def test_numpy_backend_rows_equal_per_target(allen):
    P = reachable_positions(allen, 8, seed=8)[:, :3, 3]
    singles = [ccik.solve_ik(allen, p, backend="numpy") for p in P]
    res = batch.solve_ik(allen, P, backend="numpy", progress=False)
    assert np.array_equal(res.q, np.array([s.q for s in singles]))
    assert np.array_equal(res.success, [s.success for s in singles])


@pytest.mark.parametrize("bad, match", [
    (np.array([[0.1, 0, 0.5], [np.nan, 0, 0.5]]), r"targets\[1\]"),
    (np.zeros((4, 2)), "shape"),
    ([["a", "b", "c"]], "numbers"),
    (np.array([[1 + 1j, 0, 0]]), "real"),
])
def test_bad_targets_name_the_problem(allen, bad, match):
    with pytest.raises(ValueError, match=match):
        batch.solve_ik(allen, bad, progress=False)


def test_bad_options_and_q0(allen):
    P = np.array([[0.1, 0.0, 0.7]] * 3)
    with pytest.raises(ValueError, match="unknown IK option"):
        batch.solve_ik(allen, P, max_iterations=5, progress=False)
    with pytest.raises(ValueError, match="max_iter"):
        batch.solve_ik(allen, P, max_iter=0, progress=False)
    q0 = np.tile(allen.robot.rest_lengths, (3, 1))
    q0[2, 4] = np.nan
    with pytest.raises(ValueError, match=r"q0\[2\]"):
        batch.solve_ik(allen, P, q0, progress=False)
    with pytest.raises(ValueError, match="workers"):
        batch.solve_ik(allen, P, workers=0, progress=False)
    with pytest.raises(ValueError, match="chunk_size"):
        batch.solve_ik(allen, P, chunk_size=-1, progress=False)
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, :3, :3] *= 1.2
    with pytest.raises(ValueError, match=r"targets\[1\].*rotation"):
        batch.solve_ik(allen, T, progress=False)


def test_starts_outside_the_limits_and_near_rotations_as_solve_ik(allen, tdcr2):
    # a q0 outside the limits (or off a sum) is projected, a slightly non-orthonormal pose is
    # re-orthonormalised: row by row exactly as solve_ik does
    T = reachable_positions(allen, 6, seed=14)
    T[:, :3, :3] *= 1.001
    q0 = np.tile(allen.robot.rest_lengths, (6, 1))
    q0[::2, 4] = 10.0
    singles = [ccik.solve_ik(allen, t, q) for t, q in zip(T, q0)]
    assert_rows_equal(batch.solve_ik(allen, T, q0, progress=False), singles, "pose")
    model = ccik.make_model(tdcr2, "allen")
    P = reachable_positions(model, 5, seed=15)[:, :3, 3]
    q0 = np.tile(tdcr2.rest_lengths + 0.002, (5, 1))  # off every sum
    singles = [ccik.solve_ik(model, p, q) for p, q in zip(P, q0)]
    assert_rows_equal(batch.solve_ik(model, P, q0, progress=False), singles)


def test_empty_batch_and_progress_callback(allen):
    res = batch.solve_ik(allen, np.zeros((0, 3)), progress=False)
    assert len(res) == 0 and res.q.shape == (0, 9)
    seen = []
    P = reachable_positions(allen, 20, seed=9)[:, :3, 3]
    batch.solve_ik(allen, P, chunk_size=6, workers=1, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(6, 20), (12, 20), (18, 20), (20, 20)]


def test_save_npz_and_refuse_overwrite(allen, tmp_path):
    P = reachable_positions(allen, 10, seed=10)[:, :3, 3]
    res = batch.solve_ik(allen, P, progress=False)
    path = res.save(tmp_path / "r.npz")
    data = np.load(path, allow_pickle=False)
    assert np.array_equal(data["q"], res.q) and list(data["status_name"]) == list(res.status_names)
    with pytest.raises(FileExistsError):
        res.save(path)
    res.save(path, force=True)
    with pytest.raises(ValueError, match="format"):
        res.save(tmp_path / "r.txt")
    s = res.summary()
    assert s["targets"] == 10 and s["solved"] == int(res.success.sum())


def test_save_parquet(allen, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    P = reachable_positions(allen, 5, seed=11)[:, :3, 3]
    res = batch.solve_ik(allen, P, progress=False)
    table = pq.read_table(res.save(tmp_path / "r.parquet"))
    assert table.num_rows == 5 and np.array_equal(table.column("q_3").to_numpy(), res.q[:, 3])


@pytest.mark.parametrize("name", ccik.MODEL_NAMES)
def test_fk_and_jacobian_batches_equal_single_calls(octarm, name):
    model = ccik.make_model(octarm, name)
    Q = sample_actuator_space(octarm, 50, seed=12, method="uniform")
    T = batch.fk(model, Q, workers=2, chunk_size=7)
    T2, J = batch.jacobian(model, Q, workers=3, chunk_size=5, with_pose=True)
    for k in range(len(Q)):
        Tk, Jk = model.fk_jacobian(Q[k])
        assert np.array_equal(T[k], model.fk(Q[k])) and np.array_equal(T2[k], Tk) and np.array_equal(J[k], Jk)
    with pytest.raises(ValueError, match=r"actuator_lengths\[1, 0\]"):
        batch.jacobian(model, np.vstack([Q[:1], -Q[1:2]]))


def test_jacobian_batch_matches_finite_differences(allen):
    Q = sample_actuator_space(allen.robot, 5, seed=13, method="uniform")
    J = batch.jacobian(allen, Q)
    h = 1e-7
    for k, q in enumerate(Q):
        for i in range(9):
            dq = np.zeros(9)
            dq[i] = h
            fd = (allen.fk(q + dq)[:3, 3] - allen.fk(q - dq)[:3, 3]) / (2 * h)
            assert np.allclose(J[k, :3, i], fd, atol=1e-7)


def test_model_pickles_by_description(allen):
    clone = pickle.loads(pickle.dumps(allen))
    q = allen.robot.rest_lengths * 1.05
    assert clone is not allen and clone.name == allen.name and np.array_equal(clone.fk(q), allen.fk(q))
    g = ccik.make_model(allen.robot, "godage", order=5)
    assert pickle.loads(pickle.dumps(g)).options == g.options and g.options["order"] == 5
    spec = batch.ModelSpec.of(g)
    assert spec.model() is spec.model() and spec.key == batch.ModelSpec.of(ccik.make_model(g.robot, "godage", order=5)).key


def test_time_limit_status_is_the_same_on_every_path(octarm):
    model = ccik.make_model(octarm, "allen")
    P = np.array([[0.0, 0.0, 5.0], [0.3, 0.0, 3.0]])  # far out of reach: every start fails
    names = {}
    for backend in ("auto", "numpy"):
        r = batch.solve_ik(model, P, progress=False, workers=1, restarts=3, time_limit=1e-9, backend=backend)
        assert not r.success.any() and r.time_limited.all()
        names[backend] = list(r.status_names)
        single = ccik.solve_ik(model, P[0], restarts=3, time_limit=1e-9)
        assert "time limit" in single.status and not single.success
    assert names["auto"] == names["numpy"] == ["time_limit", "time_limit"]
    # without the limit the restarts run out and the status is the solver's own
    r = batch.solve_ik(model, P, progress=False, workers=1, restarts=1)
    assert not r.time_limited.any() and "time_limit" not in r.status_names


def test_empty_list_and_bad_progress(octarm):
    model = ccik.make_model(octarm, "allen")
    empty = batch.solve_ik(model, [], progress=False)
    assert len(empty) == 0 and empty.q.shape == (0, 9)
    assert len(batch.solve_ik(model, np.zeros((0, 3)), progress=False)) == 0
    for bad in ("yes", 1, 0.5):
        with pytest.raises(ValueError, match="progress"):
            batch.solve_ik(model, np.array([[0.0, 0.0, 1.0]]), progress=bad)
    seen = []
    batch.solve_ik(model, [octarm_tip(model)], progress=lambda d, t: seen.append((d, t)))
    assert seen and seen[-1] == (1, 1)


def octarm_tip(model):
    return model.fk(model.robot.rest_lengths)[:3, 3]


def test_pointing_directions_are_normalised_once_on_every_path(allen):
    # a PointingTarget's unit direction is kept as it is when a weight overrides its own, and
    # the row-by-row path builds its targets from the normalised directions without normalising
    # them again (a second normalisation can move a direction by an ulp, and the solution with it)
    T = reachable_positions(allen, 40, seed=16)
    P, Z = T[:, :3, 3], T[:, :3, 2] * np.linspace(0.7, 1.9, 40)[:, None]
    singles = [ccik.solve_ik(allen, ccik.PointingTarget(p, z), orientation_weight=0.2) for p, z in zip(P, Z)]
    res = batch.solve_ik(allen, batch.PointingTargets(P, Z), orientation_weight=0.2, workers=2, chunk_size=9,
                         progress=False)
    assert_rows_equal(res, singles, "pointing")
    singles = [ccik.solve_ik(allen, ccik.PointingTarget(p, z), backend="numpy", restarts=0)
               for p, z in zip(P[:12], Z[:12])]
    res = batch.solve_ik(allen, batch.PointingTargets(P[:12], Z[:12]), backend="numpy", restarts=0, progress=False)
    assert_rows_equal(res, singles, "pointing")


def test_numpy_backend_projects_each_start_once_on_a_tendon_arm(tdcr2):
    # starts outside the limits and off the sums: the row-by-row path hands solve_ik the q0 as
    # given (projecting the projected start again moves it by an ulp on inextensible sections)
    model = ccik.make_model(tdcr2, "allen")
    P = reachable_positions(model, 12, seed=2)[:, :3, 3].copy()
    P[::3] *= 1.7
    lb, ub = tdcr2.feasible_length_bounds.T
    q0 = lb - 0.05 * (ub - lb) + np.random.default_rng(1).random((12, lb.size)) * 1.1 * (ub - lb)
    opts = dict(backend="numpy", restarts=2, time_limit=60.0)
    singles = [ccik.solve_ik(model, p, q, **opts) for p, q in zip(P, q0)]
    assert_rows_equal(batch.solve_ik(model, P, q0, progress=False, **opts), singles)
