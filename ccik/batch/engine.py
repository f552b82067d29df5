"""Where chunks run: threads on this machine, or the workers of a Dask cluster.

Chunks are pure functions of (model description, rows): Dask may run one twice (a retry after a
worker died) and gets the same rows. Results are put back in input order, so a batch has exactly
N rows whatever happened to the tasks.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor, as_completed

import numpy as np

from .spec import ModelSpec

DEFAULT_THREAD_CHUNK = 2048
DEFAULT_CLUSTER_CHUNK = 20000
RETRIES = 3


def check_progress(progress):
    """progress must be True, False (or None) or a callable(done_rows, total_rows)."""
    if not (progress is None or isinstance(progress, (bool, np.bool_)) or callable(progress)):
        raise ValueError(f"progress must be True, False or a callable(done_rows, total_rows), got {progress!r}")
    return progress


class Progress:
    """progress=True: one updating line on stderr (at most 4 times a second); a callable gets
    (done_rows, total_rows); False: nothing."""

    def __init__(self, progress, total: int, label: str):
        check_progress(progress)
        self.callback = progress if callable(progress) else None
        self.show = progress is True or progress is np.True_
        self.total, self.label, self.done = total, label, 0
        self.t0 = self.last = time.perf_counter()

    def add(self, rows: int):
        self.done += rows
        if self.callback is not None:
            self.callback(self.done, self.total)
        if self.show:
            now = time.perf_counter()
            if now - self.last >= 0.25 or self.done >= self.total:
                self.last = now
                pct = 100.0 * self.done / max(self.total, 1)
                sys.stderr.write(f"\r{self.label}: {self.done}/{self.total} rows ({pct:5.1f} %), "
                                 f"{now - self.t0:.1f} s")
                if self.done >= self.total:
                    sys.stderr.write("\n")
                sys.stderr.flush()


def resolve_workers(workers) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return int(workers)


def resolve_chunk(chunk_size, n_rows: int, workers: int, default: int) -> int:
    if chunk_size is None:
        # Several chunks per worker balance uneven rows; not so small that call overhead shows.
        return max(1, min(default, math.ceil(n_rows / (4 * workers)) if n_rows else 1))
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    return int(chunk_size)


def bounds(n_rows: int, chunk: int) -> list[tuple[int, int]]:
    return [(b, min(b + chunk, n_rows)) for b in range(0, n_rows, chunk)] or [(0, 0)]


def local_map(n_rows: int, local, *, workers, chunk_size, progress, label) -> list:
    """local(begin, end) for every chunk of rows, on `workers` threads (the C loops release the
    GIL); the outputs in row order."""
    n_workers = resolve_workers(workers)
    pieces = bounds(n_rows, resolve_chunk(chunk_size, n_rows, n_workers, DEFAULT_THREAD_CHUNK))
    bar = Progress(progress, n_rows, label)
    outputs = [None] * len(pieces)
    if n_workers == 1 or len(pieces) == 1:
        for i, (b, e) in enumerate(pieces):
            outputs[i] = local(b, e)
            bar.add(e - b)
        return outputs
    pool = ThreadPoolExecutor(max_workers=n_workers)
    try:
        futures = {pool.submit(local, b, e): i for i, (b, e) in enumerate(pieces)}
        for fut in as_completed(futures):
            i = futures[fut]
            outputs[i] = fut.result()
            bar.add(pieces[i][1] - pieces[i][0])
    except BaseException:
        # Ctrl-C (or a failed chunk): the chunks not yet started are dropped, so the wait is
        # for the chunks running now (one chunk per thread; a C loop cannot be stopped midway).
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return outputs


def cluster_map(client, n_rows: int, task, spec: ModelSpec, piece, *, chunk_size, progress, label, failed) -> list:
    """task(spec, piece(begin, end)) for every chunk of rows on the cluster's workers; the outputs
    in row order. Each task carries only its own rows, so a retry (after a worker died) resends one
    chunk. A task that fails for good gives failed(begin, end, reason) for its rows."""
    from distributed import as_completed as cluster_completed

    n_workers = check_client(client)
    pieces = bounds(n_rows, resolve_chunk(chunk_size, n_rows, n_workers, DEFAULT_CLUSTER_CHUNK))
    bar = Progress(progress, n_rows, label)
    batch = uuid.uuid4().hex[:12]
    futures = [client.submit(task, spec, piece(b, e), key=f"ccik-{label.replace(' ', '-')}-{batch}-{i}",
                             retries=RETRIES) for i, (b, e) in enumerate(pieces)]
    index = {f.key: i for i, f in enumerate(futures)}
    outputs = [None] * len(pieces)
    try:
        for fut in cluster_completed(futures, loop=client.loop):  # (not default_client(): any client)
            i = index[fut.key]
            b, e = pieces[i]
            try:
                outputs[i] = fut.result()
            except Exception as exc:  # failed for good after the retries: the rows say so
                outputs[i] = failed(b, e, " ".join(f"{type(exc).__name__}: {exc}".split()))
            bar.add(e - b)
    except BaseException:
        # Ctrl-C: the cluster drops the chunks not yet done instead of computing them for nobody.
        try:
            client.cancel(futures, force=True)
        except Exception:
            pass
        raise
    return outputs


# A cluster without workers would take the chunks and never run them: wait this long [s] for a
# first worker, then refuse.
WORKER_WAIT_S = 30.0


def check_client(client) -> int:
    """The number of workers of a usable `client` (a running dask.distributed Client with at least
    one worker, waited for up to WORKER_WAIT_S), or a ValueError naming the scheduler."""
    if not all(hasattr(client, a) for a in ("submit", "scheduler_info", "wait_for_workers")):
        raise ValueError(f"client must be a dask.distributed Client, got {type(client).__name__}")
    address = getattr(getattr(client, "scheduler", None), "address", None) or "?"
    if getattr(client, "status", "running") != "running":
        raise ValueError(f"client: the Dask client of scheduler {address} is {client.status}, not running")
    workers = len(client.scheduler_info().get("workers", {}))
    if workers == 0:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except Exception:  # TimeoutError (its type differs between versions)
            raise ValueError(f"the Dask scheduler {address} has no workers (waited {WORKER_WAIT_S:g} s for one); "
                             "start workers with `dask worker ADDRESS`") from None
        workers = len(client.scheduler_info().get("workers", {}))
    return max(1, workers)


def concat(outputs: list[dict]) -> dict:
    out = {}
    for k in outputs[0]:
        if k == "error":
            continue
        parts = [o[k] for o in outputs]
        out[k] = None if any(p is None for p in parts) else np.concatenate(parts, axis=0)
    return out


def model_task(solve_rows, spec: ModelSpec, job):
    """A cluster task: this process's model for `spec` (built once per process), then
    solve_rows(model, job)."""
    return solve_rows(spec.model(), job)


def run_rows(model, job, solve_rows, failed_rows, *, threads: bool, workers, client, chunk_size, progress,
             label: str) -> tuple[dict, list[str]]:
    """solve_rows(model, job.rows(begin, end)) -> dict of arrays for every chunk of `job`'s rows,
    on the cluster of `client` or on threads here (one thread unless `threads`: row solvers that
    hold the GIL gain nothing from more); the arrays concatenated in row order, and the chunks'
    error messages. A chunk failed for good on the cluster gives failed_rows(model, rows, reason)."""
    n_rows = job.n_rows
    if client is not None:
        outputs = cluster_map(client, n_rows, functools.partial(model_task, solve_rows), ModelSpec.of(model),
                              job.rows, chunk_size=chunk_size, progress=progress, label=label,
                              failed=lambda b, e, r: failed_rows(model, job.rows(b, e), r))
    else:
        outputs = local_map(n_rows, lambda b, e: solve_rows(model, job.rows(b, e)),
                            workers=workers if threads else 1, chunk_size=chunk_size, progress=progress,
                            label=label)
    errors = [o["error"] for o in outputs if o.get("error")]
    return concat(outputs), errors
