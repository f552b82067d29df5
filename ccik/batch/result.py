"""`BatchIKResult`: N rows of IK results as arrays, in input order."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..outputs import atomic_write_bytes

# Index = status code: 0–7 are ccik_ik_status / ccik.ik.lm codes; 8: the chunk's task failed
# (after the cluster's retries), so the row has no solution.
STATUS_NAMES = ("converged", "max_iter", "stalled", "singular_start", "infeasible_limits", "qp_failed",
                "bad_input", "time_limit", "chunk_failed")


@dataclass
class BatchIKResult:
    """What `ccik.batch.solve_ik` returns; row k belongs to target k.

    q: (N, n) actuator lengths [m], within every limit (NaN only on rows of a failed chunk).
    pressures: (N, n) [Pa], or None for robots without pressure models.
    success: (N,) bool, as IKResult.success.
    position_error: (N,) [m]; orientation_error: (N,) [rad], NaN for position targets.
    iterations: (N,) LM iterations summed over starts; restarts: (N,) starts after the first.
    status: (N,) codes, names in `status_names` (ccik.batch.STATUS_NAMES).
    time_limited: (N,) bool, the per-target time limit stopped the restarts.
    errors: messages of chunks that failed for good (their rows have status "chunk_failed"); saved
    (distinct) as the array `errors` of the .npz, or the `ccik_errors` metadata (JSON) of the .parquet.
    """

    ARRAYS = ("q", "pressures", "success", "position_error", "orientation_error", "iterations", "attempts",
              "status", "time_limited")

    q: np.ndarray
    pressures: np.ndarray | None
    success: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray
    attempts: np.ndarray
    status: np.ndarray
    time_limited: np.ndarray
    model_name: str = ""
    robot_name: str = ""
    kind: int = 0
    tol_position: float = 1e-6
    time_s: float = 0.0
    errors: list = field(default_factory=list)

    def __post_init__(self):
        self.success = np.asarray(self.success, dtype=bool)
        self.time_limited = np.asarray(self.time_limited, dtype=bool)

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def restarts(self) -> np.ndarray:
        return np.maximum(self.attempts - 1, 0)

    @property
    def status_names(self) -> np.ndarray:
        """(N,) status names (str)."""
        return np.array(STATUS_NAMES, dtype=object)[self.status]

    def summary(self) -> dict:
        """Counts per status, success rate, error percentiles [m, rad], wall time [s]."""
        N = len(self)
        counts = np.bincount(self.status, minlength=len(STATUS_NAMES)) if N else np.zeros(len(STATUS_NAMES), int)
        pe = self.position_error[np.isfinite(self.position_error)]
        pct = lambda a, p: float(np.percentile(a, p)) if a.size else None  # noqa: E731
        oe = self.orientation_error[np.isfinite(self.orientation_error)]
        return {
            "targets": N, "solved": int(self.success.sum()),
            "success_rate": float(self.success.mean()) if N else None,
            "status_counts": {name: int(c) for name, c in zip(STATUS_NAMES, counts) if c},
            "position_error_m": {"median": pct(pe, 50), "p99": pct(pe, 99), "max": float(pe.max()) if pe.size else None},
            "orientation_error_rad": ({"median": pct(oe, 50), "p99": pct(oe, 99), "max": float(oe.max())}
                                      if oe.size else None),
            "iterations_median": pct(self.iterations, 50),
            "restarts_mean": float(self.restarts.mean()) if N else None,
            "time_s": self.time_s, "model": self.model_name, "robot": self.robot_name,
            "failed_chunks": len(self.errors),
            "errors": self.distinct_errors(),
        }

    def distinct_errors(self) -> list[str]:
        """The distinct reasons of the chunks that failed for good, in first-seen order."""
        return list(dict.fromkeys(str(e) for e in self.errors))

    def columns(self) -> dict[str, np.ndarray]:
        cols = {k: getattr(self, k) for k in self.ARRAYS if getattr(self, k) is not None}
        cols["restarts"] = self.restarts
        cols["status_name"] = self.status_names.astype(str)
        return cols

    def save(self, path, *, force: bool = False) -> Path:
        """Write to `path`: .npz (numpy), or .parquet (needs pyarrow; one row per target, q and
        pressures as columns q_0.. / pressure_0..). Refuses to replace an existing file unless force."""
        path = Path(path)
        if (path.exists() or path.is_symlink()) and not force:
            raise FileExistsError(f"{path} exists; not overwriting it (use force=True / --force)")
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".parquet"):
            raise ValueError(f"unknown result format {path.suffix!r}: use .npz or .parquet")
        # the reasons of failed chunks travel with the rows they emptied
        errors = np.array(self.distinct_errors(), dtype=str)
        if suffix == ".npz":
            buf = io.BytesIO()
            np.savez(buf, **self.columns(), errors=errors)
            atomic_write_bytes(path, buf.getvalue(), overwrite=force)
        elif suffix == ".parquet":
            try:
                import pyarrow as pa
                import pyarrow.parquet as pq
            except ImportError:
                raise ValueError("writing .parquet needs pyarrow (pip install pyarrow); use .npz") from None
            cols = {}
            for k, v in self.columns().items():
                if v.ndim == 2:
                    prefix = "pressure" if k == "pressures" else k
                    for j in range(v.shape[1]):
                        cols[f"{prefix}_{j}"] = v[:, j]
                else:
                    cols[k] = v

            sink = pa.BufferOutputStream()
            pq.write_table(pa.table(cols, metadata={"ccik_errors": json.dumps(errors.tolist())}), sink)
            atomic_write_bytes(path, sink.getvalue().to_pybytes(), overwrite=force)
        return path
