"""Review fixes of batch IK, workspace and the Dask path (items of /tmp/review_ik_report.md):
each test fails on the code before its fix."""

from __future__ import annotations

import importlib
import inspect
import json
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
from ccik.cli import main
from ccik.cli import common

ws_mod = importlib.import_module("ccik.batch.workspace")


@pytest.fixture(scope="module")
def allen(octarm):
    return ccik.make_model(octarm, "allen")


# 1. workspace resolution -------------------------------------------------------------------------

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


# 3. --scheduler / client= ------------------------------------------------------------------------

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


# 4. Ctrl-C with threads ----------------------------------------------------------------------------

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


# 5. restarts bounded -------------------------------------------------------------------------------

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


# 6. chunk failures reach the user ------------------------------------------------------------------

@pytest.fixture(scope="module")
def one_worker_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0",
                                       protocol="tcp", silence_logs=50)
    yield cluster
    cluster.close()


def _broken_chunk(spec, job):
    raise FileNotFoundError("cannot build kernels in /nope")


def test_failed_chunks_give_their_reason_and_exit_1(one_worker_cluster, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(engine, "ik_chunk", _broken_chunk)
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


# 7. no silent overwrite of figures -----------------------------------------------------------------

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


# 8. narrow sum polygons ----------------------------------------------------------------------------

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


# 10. small CLI / API errors -------------------------------------------------------------------------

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


# 12. CLI defaults equal the API's ------------------------------------------------------------------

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


# 13. targets that are not real numbers -------------------------------------------------------------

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
