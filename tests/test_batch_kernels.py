"""The partial compiled kernels (ccik.compiled.load_partial_kernels, load_baked_position_kernel):
entries equal to fk_jacobian's bit for bit, ccik.batch.jacobian on the Jacobian-only kernel, and
large position batches on the baked kernel giving the rows of the generic one."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.batch import ik as batch_ik
from ccik.batch import jacobian, solve_ik as batch_solve_ik
from ccik.errors import SingularConfigurationError
from ccik.compiled import load_baked_position_kernel, load_partial_kernels
from ccik.ik.context import baked_position_fkj, context

from conftest import random_lengths


def compiled_model(robot_name, model_name="allen"):
    m = ccik.make_model(ccik.load_robot(robot_name), model_name)
    if m._kernels is None or load_partial_kernels(m.symbolic) is None:
        pytest.skip("no compiled kernels (no C compiler)")
    return m


def position_kernel(fn, m, Q):
    """(tip positions (N, 3), Jacobian rows 0-2 (N, 3, n), return codes) of a position kernel."""
    n = m.n_actuators
    g = np.ascontiguousarray(m.geometry, dtype=float)
    P, J, rc = np.zeros((len(Q), 3)), np.zeros((len(Q), 3, n)), np.zeros(len(Q), int)
    T, Jk = np.zeros(16), np.zeros(6 * n)
    for k, q in enumerate(Q):
        q = np.ascontiguousarray(q)
        rc[k] = fn(q.ctypes.data, g.ctypes.data, T.ctypes.data, Jk.ctypes.data)
        P[k], J[k] = T[[3, 7, 11]], Jk[:3 * n].reshape(3, n)
    return P, J, rc


@pytest.mark.parametrize("robot_name,model_name", [("octarm", "allen"), ("octarm", "jones"), ("tdcr2", "allen")])
def test_partial_and_baked_kernels_equal_fk_jacobian_bit_for_bit(robot_name, model_name):
    m = compiled_model(robot_name, model_name)
    Q = random_lengths(m.robot, 300, np.random.default_rng(21))
    T, J = m.fk_jacobian_batch(Q, allow_outside_limits=True)
    partial = load_partial_kernels(m.symbolic)
    P1, J1, rc1 = position_kernel(partial.fk_position_jacobian, m, Q)
    assert not rc1.any()
    assert np.array_equal(P1, T[:, :3, 3]) and np.array_equal(J1, J[:, :3])
    baked = load_baked_position_kernel(m.symbolic, m.geometry)
    P2, J2, rc2 = position_kernel(baked, m, Q)
    assert not rc2.any()
    assert np.array_equal(P2, P1) and np.array_equal(J2, J1)
    if not m.robot.sum_constraints()[0].shape[0]:  # (random lengths are off inextensible sums)
        assert np.array_equal(jacobian(m, Q, workers=1), J)


def test_position_kernel_refuses_bad_lengths_as_fk_jacobian():
    m = compiled_model("octarm")
    partial = load_partial_kernels(m.symbolic)
    q = m.robot.rest_lengths.copy()
    for bad in (0.0, -0.1, np.nan, np.inf):
        q[4] = bad
        _, _, rc = position_kernel(partial.fk_position_jacobian, m, [q])
        assert rc[0] == 5  # 1 + index of the bad length, as ccik_fk_jacobian
        _, _, rc = position_kernel(load_baked_position_kernel(m.symbolic, m.geometry), m, [q])
        assert rc[0] == 5


def test_batch_jacobian_threads_chunks_and_errors():
    m = compiled_model("octarm")
    Q = random_lengths(m.robot, 1000, np.random.default_rng(22))
    J = m.fk_jacobian_batch(Q)[1]
    out = jacobian(m, Q, workers=2, chunk_size=97)
    assert out.shape == (1000, 6, m.n_actuators) and np.array_equal(out, J)
    T2, J2 = jacobian(m, Q, workers=2, chunk_size=97, with_pose=True)
    assert np.array_equal(J2, J) and np.array_equal(T2, m.fk_jacobian_batch(Q)[0])
    assert jacobian(m, np.zeros((0, m.n_actuators))).shape == (0, 6, m.n_actuators)
    bad = Q.copy()
    bad[7, 2] = -1.0
    with pytest.raises(ValueError, match=r"actuator_lengths\[7, 2\]"):
        jacobian(m, bad)


def test_jones_straight_row_raises_the_model_error():
    m = compiled_model("octarm", "jones")
    Q = random_lengths(m.robot, 5, np.random.default_rng(23))
    Q[3] = m.robot.rest_lengths  # straight: the Jones formula is singular
    with pytest.raises(SingularConfigurationError) as single:
        m.fk_jacobian(Q[3])
    with pytest.raises(SingularConfigurationError) as batch:
        jacobian(m, Q)
    assert str(batch.value) == str(single.value)


def test_large_position_batch_on_the_baked_kernel_equals_generic_rows(monkeypatch):
    m = compiled_model("octarm")
    assert baked_position_fkj(m, context(m)) is not None  # the check passed: the batch will use it
    Q = random_lengths(m.robot, 300, np.random.default_rng(24))
    P = m.fk_batch(Q)[:, :3, 3].copy()
    P[::5] *= 1.5  # some out of reach: restarts, stalls
    generic = batch_solve_ik(m, P, workers=1, progress=False)
    monkeypatch.setattr(batch_ik, "BAKE_MIN_TARGETS", 1)
    job = batch_ik.make_job(m, P, None, {})
    assert job.bake and job.rows(0, 10).bake
    baked = batch_solve_ik(m, P, workers=2, progress=False)
    for f in ("q", "status", "iterations", "attempts", "position_error"):
        assert np.array_equal(getattr(baked, f), getattr(generic, f)), f
