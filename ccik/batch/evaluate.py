"""`ccik.batch.fk` and `ccik.batch.jacobian`: many configurations, in chunks, on threads or a cluster.

The single-process core is `Model.fk_batch` / `Model.fk_jacobian_batch` (one C loop per chunk).
"""

from __future__ import annotations

import numpy as np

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
    def local(Q):
        T, J = model.fk_jacobian_batch(Q)
        return {"T": T, "J": J}
    out = _run(model, actuator_lengths, _fkj_chunk, local, "batch Jacobian", workers, client, chunk_size, progress)
    return (out["T"], out["J"]) if with_pose else out["J"]
