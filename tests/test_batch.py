"""ccik.batch: batch IK equals per-target solve_ik bit for bit; FK / Jacobian batches; results I/O."""

import importlib
import inspect
import json
import pickle
import socket
import threading
import time
import types
import warnings

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch import engine
from ccik.batch import ik as batch_ik
from ccik.batch.workspace import sample_actuator_space
from ccik.cli import common, main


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


@pytest.mark.slow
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


# ==================================================================================================
# Workspaces, the Dask path, Ctrl-C, bounded restarts, chunk failures, figure files, narrow sum
# polygons and the CLI's errors and defaults: each test fails on code without the behaviour.
# ==================================================================================================


ws_mod = importlib.import_module("ccik.batch.workspace")


# workspace resolution -----------------------------------------------------------------------------

@pytest.mark.parametrize("h", [84.0, 2.0, 0.3, 1e-9, 1e-100])
def test_workspace_refuses_meaningless_resolutions(allen, h):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning from internals either
        with pytest.raises(ValueError, match=r"resolution .* outside .*reach 1\.134 m"):
            batch.workspace(allen, 300, resolution=h)


def test_workspace_cli_names_resolution(capsys):
    assert main(["workspace", "--samples", "300", "--no-progress", "--resolution", "84"]) == 1
    err = capsys.readouterr().err.strip()
    assert "--resolution" in err and "reach" in err and len(err.splitlines()) == 1


def test_voxel_keys_never_alias_at_accepted_resolutions(octarm):
    h = ws_mod.MIN_RESOLUTION_PER_REACH * ws_mod.reach(octarm)  # the finest accepted
    rho = ws_mod.reach(octarm)
    pts = np.array([[0.3, -0.2, 0.7], [-rho, rho, -rho], [rho, -rho, rho]])
    idx = np.floor(pts / h).astype(np.int64)
    cand = np.concatenate([idx] + [idx + o for o in ws_mod.NEIGHBOURS])  # with the flood fill's rim
    assert np.array_equal(ws_mod._unkeys(ws_mod._keys(cand)), cand)
    assert len(np.unique(ws_mod._keys(cand))) == len(np.unique(cand, axis=0))
    with pytest.raises(ValueError, match="key range"):  # beyond it: refused, never aliased
        ws_mod._keys(np.array([[1 << 20, 0, 0]]))
    # voxel_volume counts distinct voxels (brute force), also where a packed span would overflow
    P = np.array([[-rho, -rho, -rho], [rho, rho, rho], [rho, rho, rho]])
    assert ws_mod.voxel_volume(P, h)[1] == len({tuple(r) for r in np.floor(P / h).astype(int)}) == 2


# --scheduler / client= ----------------------------------------------------------------------------

@pytest.mark.parametrize("address", ["", "garbage", "tls://x:1", "inproc://x", "tcp://host", "tcp://h:99999"])
def test_scheduler_garbage_addresses_are_refused(tmp_path, capsys, address):
    src = tmp_path / "t.npz"
    np.savez(src, positions=np.zeros((1, 3)) + [0, 0, 0.8])
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress", "--scheduler", address]) == 1
    err = capsys.readouterr().err.strip()
    assert "--scheduler" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r.npz").exists()  # the empty address does not run locally


def _server(reply: bytes | None):
    """A TCP server on a free port that answers each connection with `reply` (None: silence)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns = []

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            conns.append(c)
            if reply is not None:
                try:
                    c.sendall(reply)
                except OSError:
                    pass
    threading.Thread(target=serve, daemon=True).start()
    return srv, conns


@pytest.mark.slow
@pytest.mark.parametrize("reply", [None, b"HTTP/1.0 426 Upgrade Required\r\ncontent-length: 0\r\n\r\n"])
def test_scheduler_that_is_not_dask_fails_in_bounded_time(tmp_path, capsys, monkeypatch, reply):
    monkeypatch.setattr(common, "SCHEDULER_TIMEOUT_S", 1.0)
    srv, conns = _server(reply)
    address = f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    try:
        for argv in (["batch-ik", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "r.npz")],
                     ["workspace", "--samples", "300"]):
            assert main([*argv, "--no-progress", "--scheduler", address]) == 1
            err = capsys.readouterr().err.strip()
            assert f"--scheduler {address}" in err and len(err.splitlines()) == 1
            assert "MemoryError" not in err and ("not a Dask scheduler" in err or "no Dask scheduler" in err)
    finally:
        srv.close()
        for c in conns:
            c.close()


@pytest.fixture(scope="module")
def empty_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=":0", protocol="tcp",
                                       silence_logs=50)
    yield cluster
    cluster.close()


@pytest.mark.slow
def test_scheduler_without_workers_is_an_error_not_a_hang(empty_cluster, allen, tmp_path, capsys, monkeypatch):
    import distributed

    monkeypatch.setattr(engine, "WORKER_WAIT_S", 1.0)
    src = tmp_path / "t.npz"
    np.savez(src, positions=np.zeros((2, 3)) + [0, 0, 0.8])
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress",
                 "--scheduler", empty_cluster.scheduler_address]) == 1
    err = capsys.readouterr().err.strip()
    assert "--scheduler" in err and "no workers" in err and len(err.splitlines()) == 1
    with distributed.Client(empty_cluster, set_as_default=False) as client:  # the Python client= path
        with pytest.raises(ValueError, match="no workers"):
            batch.solve_ik(allen, np.zeros((2, 3)) + [0, 0, 0.8], client=client, progress=False)


# Ctrl-C with threads ------------------------------------------------------------------------------

def test_interrupt_with_threads_drops_the_pending_chunks():
    started = []

    def chunk(b, e):
        started.append(b)
        time.sleep(0.05)
        return {"x": np.arange(b, e)}

    def ctrl_c(done, total):  # the main thread's wait is where SIGINT lands
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        engine.local_map(4000, chunk, workers=2, chunk_size=50, progress=ctrl_c, label="t")
    time.sleep(0.2)  # the threads finish the chunk they were in, then nothing more starts
    assert len(started) < 20  # of 80 chunks (2 running + a few started before the cancel)


# restarts bounded ---------------------------------------------------------------------------------

def test_huge_restarts_refused_at_once(allen, tmp_path, capsys):
    with pytest.raises(ValueError, match=f"restarts must be at most {batch.ik.MAX_RESTARTS}"):
        batch.solve_ik(allen, [[0, 0, 5.0]], restarts=10**7, progress=False)
    src = tmp_path / "t.npz"
    np.savez(src, positions=np.array([[0, 0, 5.0]]))
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--restarts", "100000000"]) == 1
    assert "--restarts must be at most" in capsys.readouterr().err
    # the largest allowed: the per-target time limit stops it, as it stops ccik.solve_ik
    r = batch.solve_ik(allen, [[0, 0, 5.0]], restarts=batch.ik.MAX_RESTARTS, time_limit=0.2, progress=False)
    assert r.status_names[0] == "time_limit" and not r.success[0]


def test_vectorised_starts_equal_solve_ik_rows_with_restarts(allen):
    P = np.array([[0.2, 0.1, 0.6], [0, 0, 3.0]])  # one far: all 7 restarts run
    res = batch.solve_ik(allen, P, restarts=7, seed=5, progress=False)
    for k, p in enumerate(P):
        single = ccik.solve_ik(allen, p, restarts=7, seed=5)
        assert np.array_equal(res.q[k], single.q)


# chunk failures reach the user --------------------------------------------------------------------

@pytest.fixture(scope="module")
def one_worker_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0",
                                       protocol="tcp", silence_logs=50)
    yield cluster
    cluster.close()


def _broken_rows(model, job):
    raise FileNotFoundError("cannot build kernels in /nope")


def test_failed_chunks_give_their_reason_and_exit_1(one_worker_cluster, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(batch_ik, "solve_rows", _broken_rows)  # (the in-process cluster runs it)
    monkeypatch.setattr(engine, "RETRIES", 0)
    src = tmp_path / "t.npz"
    np.savez(src, positions=np.zeros((20, 3)) + [0, 0, 0.8])
    out = tmp_path / "r.npz"
    rc = main(["batch-ik", str(src), "--out", str(out), "--no-progress", "--json", "--chunk-size", "5",
               "--scheduler", one_worker_cluster.scheduler_address])
    cap = capsys.readouterr()
    assert rc == 1  # an error, not "no IK solution" (3)
    reason = "FileNotFoundError: cannot build kernels in /nope"
    lines = [ln for ln in cap.err.splitlines() if "chunk failed" in ln]
    assert len(lines) == 1 and reason in lines[0]  # one line per distinct reason (4 chunks failed)
    s = json.loads(cap.out)
    assert s["errors"] == [reason] and s["failed_chunks"] == 4
    assert np.load(out)["errors"].tolist() == [reason]


# no silent overwrite of figures -------------------------------------------------------------------

@pytest.mark.slow
def test_workspace_plot_refuses_an_existing_file(allen, tmp_path):
    w = batch.workspace(allen, 300, convergence=False)
    f = tmp_path / "fig.png"
    f.write_bytes(b"my figure")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        w.plot(f)
    assert f.read_bytes() == b"my figure"
    w.plot(f, overwrite=True)
    assert f.read_bytes()[:4] == b"\x89PNG"


def test_workspace_cli_refuses_a_folder_named_like_its_output_before_the_run(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    (out / "workspace.png").mkdir(parents=True)
    called = []
    monkeypatch.setattr(batch, "workspace", lambda *a, **k: called.append(1))
    assert main(["workspace", "--samples", "300", "--no-progress", "--out", str(out), "--force"]) == 1
    err = capsys.readouterr().err
    assert "workspace.png" in err and "folder" in err and not called
    assert not (out / "workspace.json").exists()


# narrow sum polygons ------------------------------------------------------------------------------

@pytest.mark.parametrize("limits", [(0.0999, 0.12), (0.1, 0.12)])
def test_workspace_of_narrow_or_pinned_inextensible_sections(limits):
    rob = ccik.Robot(sections=[ccik.Section(rest_length=0.1, radius=0.01, extensible=False, length_limits=limits),
                               ccik.Section(rest_length=0.1, radius=0.01, offset=0.4, length_limits=(0.09, 0.13))])
    Q = batch.sample_actuator_space(rob, 4000, seed=3, method="uniform")
    b = rob.feasible_length_bounds
    assert np.all(Q >= b[:, 0]) and np.all(Q <= b[:, 1]) and np.abs(Q[:, :3].sum(axis=1) - 0.3).max() < 1e-15
    # the feasible set is the triangle l_i >= 0.0999 (or the point 0.1): uniform on it, its mean is
    # its centroid (0.1, 0.1, 0.1); spread over the whole triangle
    assert np.abs(Q[:, :3].mean(axis=0) - 0.1).max() < 3e-6
    if limits[0] < 0.1:
        assert Q[:, 0].max() > 0.1002 - 2e-5 and Q[:, 0].min() < 0.0999 + 1e-5
    model = ccik.make_model(rob, "allen")
    w = batch.workspace(model, 2000, convergence=False)
    assert w.volume > 0 and w.voxels > 10


def test_empty_sum_polygon_is_a_clear_error():
    fake = types.SimpleNamespace(sections=[types.SimpleNamespace(rest_length=0.1, extensible=False)],
                                 feasible_length_bounds=np.array([[0.101, 0.12]] * 3))
    with pytest.raises(ValueError, match="section 1 .*no lengths within the limits"):
        ws_mod.sum_polygon(fake, 0)


# small CLI / API errors ---------------------------------------------------------------------------

def test_negative_seed_is_named(allen, tmp_path, capsys):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        batch.solve_ik(allen, [[0, 0, 0.8]], seed=-1, progress=False)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        batch.workspace(allen, 300, seed=-1)
    for argv in (["workspace"], ["batch-ik", "t.npz", "--out", str(tmp_path / "r.npz")]):
        with pytest.raises(SystemExit):
            main([*argv, "--seed", "-1"])
        assert "--seed" in capsys.readouterr().err


@pytest.mark.parametrize("n", ["1e20", "3e8"])
def test_samples_upper_bound(capsys, n):
    assert main(["workspace", "--samples", n, "--no-progress"]) == 1
    assert "--samples must be at most" in capsys.readouterr().err
    with pytest.raises(ValueError, match="n_samples must be at most"):
        batch.sample_actuator_space(ccik.load_robot("octarm"), int(float(n)))


def test_out_path_that_cannot_be_written_is_refused_before_reading_targets(tmp_path, capsys):
    assert main(["batch-ik", str(tmp_path / "missing.npz"), "--out", "/proc/r.npz"]) == 1
    err = capsys.readouterr().err
    assert "--out /proc/r.npz" in err and "cannot write" in err


def test_csv_with_an_extra_x_column(tmp_path, capsys):
    src = tmp_path / "t.csv"
    src.write_text("x,y,z,x_extra\n0.05,0.02,0.8,hello\n")
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress"]) in (0, 3)
    assert np.load(tmp_path / "r.npz")["q"].shape == (1, 9)
    two = tmp_path / "two.csv"
    two.write_text("x,x_mm,y,z\n1,2,3,4\n")
    assert main(["batch-ik", str(two), "--out", str(tmp_path / "s.npz"), "--no-progress"]) == 1
    assert "2 columns for x" in capsys.readouterr().err


def test_workspace_empty_out_refused(capsys):
    assert main(["workspace", "--samples", "300", "--no-progress", "--out", ""]) == 1
    assert "--out is empty" in capsys.readouterr().err


# CLI defaults equal the API's ---------------------------------------------------------------------

def test_batch_ik_cli_defaults_and_options_are_the_apis(allen, tmp_path, capsys):
    import argparse

    from ccik.cli import batch_ik

    parser = argparse.ArgumentParser()
    batch_ik.register(parser.add_subparsers())
    args = parser.parse_args(["batch-ik", "t.npz", "--out", "r.npz"])
    api = {k: v.default for k, v in inspect.signature(ccik.solve_ik).parameters.items()}
    for name in ("restarts", "seed", "max_iter", "time_limit", "tol_position", "tol_orientation", "posture_weight"):
        assert getattr(args, name) == api[name], name
    P = allen.fk_batch(batch.sample_actuator_space(allen.robot, 4, seed=9, method="uniform"))[:, :3, 3]
    src = tmp_path / "t.npz"
    np.savez(src, positions=P)
    opts = dict(time_limit=0.5, tol_orientation=1e-5, posture_weight=0.0)
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress", "--time-limit", "0.5",
                 "--tol-orientation", "1e-5", "--posture-weight", "0"]) == 0
    got = np.load(tmp_path / "r.npz")["q"]
    assert np.array_equal(got, np.array([ccik.solve_ik(allen, p, **opts).q for p in P]))
    assert not np.array_equal(got, batch.solve_ik(allen, P, progress=False).q)  # the option mattered


# targets that are not real numbers ----------------------------------------------------------------

@pytest.mark.parametrize("targets", [[["0.1", "0", "0.7"]], [[True, 0.0, 0.7]], np.zeros((1, 3), complex)])
def test_batch_refuses_non_real_targets_like_solve_ik(allen, targets):
    with pytest.raises(ValueError, match="real numbers"):
        ccik.solve_ik(allen, targets[0])
    with pytest.raises(ValueError, match="targets must be an array of real numbers"):
        batch.solve_ik(allen, targets, progress=False)


def test_scheduler_pointed_at_a_worker_is_refused(one_worker_cluster, tmp_path, capsys):
    worker = list(one_worker_cluster.scheduler_info["workers"])[0]
    assert main(["batch-ik", str(tmp_path / "t.npz"), "--out", str(tmp_path / "r.npz"), "--scheduler", worker]) == 1
    err = capsys.readouterr().err.strip()
    assert f"--scheduler {worker}" in err and "Worker, not the scheduler" in err and len(err.splitlines()) == 1
