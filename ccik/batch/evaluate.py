"""`ccik.batch.fk` and `ccik.batch.jacobian`: many configurations, in chunks, on threads or a cluster.

The single-process core is `Model.fk_batch` / `Model.fk_jacobian_batch` (one C loop per chunk).
"""

from __future__ import annotations

import numpy as np

from ..compiled import load_partial_kernels
from ..errors import SingularConfigurationError
from . import engine
from .spec import ModelSpec


def _fk_chunk(spec: ModelSpec, Q):
    return {"T": spec.model().fk_batch(Q)}


def _fkj_chunk(spec: ModelSpec, Q):
    T, J = spec.model().fk_jacobian_batch(Q)
    return {"T": T, "J": J}


def _run(model, actuator_lengths, task, local, label, workers, client, chunk_size, progress):
    Q = model._batch_lengths(actuator_lengths)  # one check for all rows, before any chunk runs
    model._check_batch_sums(Q, False)  # (inextensible sums, as fk_batch / fk_jacobian_batch)
    n_rows = Q.shape[0]
    if client is not None:
        def failed(b, e, reason):
            raise RuntimeError(f"{label}: rows {b}..{e - 1} failed on the cluster: {reason}")
        outputs = engine.cluster_map(client, n_rows, task, ModelSpec.of(model), lambda b, e: Q[b:e],
                                     chunk_size=chunk_size, progress=progress, label=label, failed=failed)
    else:
        if model._kernels is None:
            workers = 1  # CasADi's virtual machine holds the GIL: threads would only add overhead
        outputs = engine.local_map(n_rows, lambda b, e: local(Q[b:e]), workers=workers, chunk_size=chunk_size,
                                   progress=progress, label=label)
    return engine.concat(outputs)


def fk(model, actuator_lengths, *, workers: int | None = None, client=None, chunk_size: int | None = None,
       progress=False) -> np.ndarray:
    """Tip poses (N, 4, 4) [m] for actuator lengths (N, n) [m], base frame; row k equals
    model.fk(actuator_lengths[k]). workers / client / chunk_size / progress as in ccik.batch.solve_ik."""
    return _run(model, actuator_lengths, _fk_chunk, lambda Q: {"T": model.fk_batch(Q)}, "batch FK",
                workers, client, chunk_size, progress)["T"]


def jacobian(model, actuator_lengths, *, workers: int | None = None, client=None, chunk_size: int | None = None,
             progress=False, with_pose: bool = False):
    """Jacobians (N, 6, n) (rows ∂p/∂q, then ω; base frame) for actuator lengths (N, n) [m]; with
    with_pose=True, (poses (N, 4, 4), Jacobians). Row k equals model.fk_jacobian(actuator_lengths[k])."""
    if with_pose:
        def local(Q):
            T, J = model.fk_jacobian_batch(Q)
            return {"T": T, "J": J}
        out = _run(model, actuator_lengths, _fkj_chunk, local, "batch Jacobian", workers, client, chunk_size,
                   progress)
        return out["T"], out["J"]
    if client is not None:
        return _run(model, actuator_lengths, _jac_chunk, None, "batch Jacobian", workers, client, chunk_size,
                    progress)["J"]
    # On this machine every chunk writes its rows of one preallocated array (no concatenation).
    Q = model._batch_lengths(actuator_lengths)
    model._check_batch_sums(Q, False)
    N = Q.shape[0]
    J = np.empty((N, 6, model.n_actuators))
    if model._kernels is None:
        workers = 1  # CasADi's virtual machine holds the GIL: threads would only add overhead

    def local(b, e):
        jacobians_into(model, Q[b:e], J[b:e])

    engine.local_map(N, local, workers=workers, chunk_size=chunk_size, progress=progress, label="batch Jacobian")
    return J


def _jac_chunk(spec: ModelSpec, Q):
    model = spec.model()
    J = np.empty((Q.shape[0], 6, model.n_actuators))
    jacobians_into(model, np.ascontiguousarray(Q), J)
    return {"J": J}


def jacobians_into(model, Q: np.ndarray, J: np.ndarray) -> None:
    """J[k] = the Jacobian (6, n) at row k of Q (N, n) [m], checked lengths: with the compiled
    Jacobian-only kernel (ccik.compiled.load_partial_kernels), else fk_jacobian_batch. A row where
    the model is not defined raises as model.fk_jacobian would."""
    partial = load_partial_kernels(model.symbolic) if model._kernels is not None else None
    N = Q.shape[0]
    if partial is None:
        J[:] = model.fk_jacobian_batch(Q, allow_outside_limits=True)[1]
        return
    if N == 0:
        return
    rc = np.zeros(N, dtype=np.intc)
    partial.jacobian_batch(N, Q.ctypes.data, model.geometry.ctypes.data, J.ctypes.data, rc.ctypes.data)
    bad = np.flatnonzero(rc)
    if bad.size:
        row = int(bad[0])
        model.fk_jacobian(Q[row], allow_outside_limits=True)  # raises the specific error for that row
        raise SingularConfigurationError(model.name, -1, f"row {row} of the batch")  # pragma: no cover
