"""Computational cost of the models through the compiled path (model.fk, model.fk_jacobian).

Times are wall-clock nanoseconds per evaluation: from Python (one ctypes call plus two small
copies, what a Python controller pays) and, for FK, inside C over a batch (fk_batch, the
kernel alone). The machine is shared and timings are noisy: medians and p5/p95 are reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..bench import per_call_times, summary
from ..model import Model


@dataclass
class ModelCost:
    """ns per evaluation; each field is a bench.summary dict (median, p5, p95, p99, n) in ns."""

    fk: dict
    fk_jacobian: dict
    fk_batch: dict  # ns per configuration inside one fk_batch call (no Python overhead)


def _ns(stats: dict) -> dict:
    return {k: (v * 1e9 if k != "n" else v) for k, v in stats.items()}


def model_cost(model: Model, q: np.ndarray, calls: int = 20000, batch_size: int = 20000) -> ModelCost:
    """Time fk and fk_jacobian at lengths q [m], and fk_batch on batch_size copies of q."""
    q = np.ascontiguousarray(q, dtype=float)
    model.fk_jacobian(q)  # raises here, not inside the timing loop, if q is singular for this model
    fk = _ns(summary(per_call_times(lambda: model.fk(q), calls=calls)))
    fkj = _ns(summary(per_call_times(lambda: model.fk_jacobian(q), calls=calls)))
    Q = np.tile(q, (batch_size, 1))
    model.fk_batch(Q[:10])
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        model.fk_batch(Q)
        runs.append((time.perf_counter() - t0) / batch_size)
    return ModelCost(fk=fk, fk_jacobian=fkj, fk_batch=_ns(summary(runs)))
