"""ccik.batch on a dask.distributed LocalCluster with two worker processes."""

import os
import signal

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch import engine
from ccik.batch.workspace import sample_actuator_space

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       silence_logs=40)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.mark.slow
def test_cluster_threads_and_loop_give_identical_q(client, allen):
    Q = sample_actuator_space(allen.robot, 10_000, seed=21, method="uniform")
    P = allen.fk_batch(Q)[:, :3, 3]
    on_cluster = batch.solve_ik(allen, P, client=client, chunk_size=1500, progress=False)
    threads = batch.solve_ik(allen, P, workers=2, progress=False)
    loop = np.array([ccik.solve_ik(allen, p).q for p in P])
    assert len(on_cluster) == len(P) and not on_cluster.errors
    assert np.array_equal(on_cluster.q, threads.q) and np.array_equal(on_cluster.q, loop)
    assert np.array_equal(on_cluster.iterations, threads.iterations)
    assert on_cluster.success.mean() >= 0.999
    # the workers rebuilt the model from its description, in their own processes
    pids = client.run(os.getpid)
    assert os.getpid() not in pids.values() and len(pids) == 2


@pytest.mark.slow
def test_fk_and_jacobian_on_cluster(client, octarm):
    model = ccik.make_model(octarm, "godage", order=6)
    Q = sample_actuator_space(octarm, 3000, seed=22, method="uniform")
    assert np.array_equal(batch.fk(model, Q, client=client, chunk_size=700), model.fk_batch(Q))
    T, J = batch.jacobian(model, Q, client=client, chunk_size=1000, with_pose=True)
    T0, J0 = model.fk_jacobian_batch(Q)
    assert np.array_equal(J, J0) and np.array_equal(T, T0)


@pytest.mark.slow
def test_killed_worker_still_every_row(client, allen):
    rng = np.random.default_rng(23)
    Q = sample_actuator_space(allen.robot, 1200, seed=23, method="uniform")
    P = allen.fk_batch(Q)[:, :3, 3]
    P[rng.random(len(P)) < 0.3] += [0, 0, 1.5]  # unreachable: every restart runs, so chunks take a while
    pids = client.run(os.getpid)
    killed = []

    def kill_one(done, total):
        if not killed:
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    res = batch.solve_ik(allen, P, client=client, chunk_size=30, progress=kill_one)
    assert killed
    ref = batch.solve_ik(allen, P, workers=2, progress=False)
    assert len(res) == len(P)
    ok = res.status != batch.STATUS_NAMES.index("chunk_failed")
    assert np.array_equal(res.q[ok], ref.q[ok]) and np.array_equal(res.success[ok], ref.success[ok])
    # Dask reschedules the dead worker's chunks (pure tasks): none is given up
    assert ok.all() and not res.errors
    client.wait_for_workers(2, timeout=60)


@pytest.mark.slow
def test_chunk_that_fails_for_good_is_rows_with_a_status(client, allen):
    def task(spec, rows):
        if rows[0] >= 10:
            raise RuntimeError("boom")
        return {"x": np.asarray(rows, dtype=float)}

    out = engine.cluster_map(client, 20, task, batch.ModelSpec.of(allen), lambda b, e: list(range(b, e)),
                             chunk_size=10, progress=False, label="test",
                             failed=lambda b, e, r: {"x": np.full(e - b, np.nan), "error": r})
    assert np.array_equal(out[0]["x"], np.arange(10)) and np.isnan(out[1]["x"]).all() and "boom" in out[1]["error"]
    rows = batch.ik.failed_rows(allen, batch.ik.make_job(allen, np.zeros((4, 3)), None, {}), "lost")
    assert rows["q"].shape == (4, 9) and not rows["success"].any()
    assert (rows["status"] == batch.STATUS_NAMES.index("chunk_failed")).all()
