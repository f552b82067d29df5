"""`ccik.batch.solve_ik`: inverse kinematics for N targets, one C call per chunk.

Each row is exactly what `ccik.solve_ik(model, targets[k], q0[k], **ik_options)` returns (bit for
bit on the C path), whatever the chunk size, the number of threads, or the Dask cluster: a chunk
runs the same restart loop as solve_ik (ccik/csrc/ccik_batch.c) through the same compiled solver,
with the same restart starts drawn from numpy.random.default_rng(seed).
"""

from __future__ import annotations

import ctypes
import inspect
import math
import time
from dataclasses import dataclass

import numpy as np

from ..ik import lm
from ..ik.compiled import CBatchResults, CBatchTargets, COptions, load_batch_library
from ..ik.compiled import load_library as load_ik_library
from ..ik.context import baked_position_fkj, context, pressures
from ..ik.far import far_distance, solved_positions, true_position_error
from ..ik.solve import BACKENDS, SOLVERS, STATUS_TEXT, WEIGHT_SCHEDULE, project_start
from ..inputs import positive_number, real_array
from ..ik.solve import solve_ik as solve_one_target
from ..ik.targets import (KIND_POINTING, KIND_POSE, KIND_POSITION, ORTHONORMAL_TOL, PointingTarget,
                          PoseTarget, PositionTarget, check_orientation_weight, unit_pointing)
from . import engine
from .result import BatchIKResult

CHUNK_FAILED = 8
# A batch draws every restart start up front (one (restarts, n) array shared by all rows, the C
# loop reads it): more than this many restarts is refused rather than filling memory. (The time
# limit stops a target's restarts long before: 10⁵ LM runs take seconds per target.)
MAX_RESTARTS = 100_000
# From this many position targets on, a batch compiles (once per robot, cached on disk; about a
# second) the position kernel with the robot's geometry folded in, ~30 % fewer instructions than
# the generic one and checked equal to it bit for bit (ccik.ik.context.baked_position_fkj).
BAKE_MIN_TARGETS = 20_000
IK_OPTIONS = tuple(p for p, v in inspect.signature(solve_one_target).parameters.items()
                   if v.kind is inspect.Parameter.KEYWORD_ONLY)


@dataclass(frozen=True)
class PointingTargets:
    """N pointing targets: tip positions (N, 3) [m] and tip z-axis directions (N, 3), base frame."""

    positions: np.ndarray
    directions: np.ndarray
    orientation_weight: float | None = None


@dataclass
class Job:
    """Everything a chunk needs, as plain arrays and numbers (picklable, no pointers)."""

    kind: int
    P: np.ndarray                 # (N, 3)
    R: np.ndarray | None          # (N, 9)
    Z: np.ndarray | None          # (N, 3)
    q0: np.ndarray | None         # (N, n) or (n,)
    q_rest: np.ndarray            # (N, n) or (n,)
    starts: np.ndarray            # (restarts, n)
    weights: np.ndarray           # (restarts + 1,)
    nominal_weight: float
    options: dict                 # solve_ik keyword arguments, resolved
    lm_options: lm.LMOptions
    bake: bool = False            # position targets: use the robot's baked position kernel (if it checks out)
    q0_given: np.ndarray | None = None  # q0 as given, before its projection: the row-by-row path projects it

    @property
    def n_rows(self) -> int:
        return self.P.shape[0]

    def rows(self, begin: int, end: int) -> "Job":
        cut = lambda a: a if a is None or a.ndim == 1 else a[begin:end]  # noqa: E731
        return Job(self.kind, self.P[begin:end], cut(self.R), cut(self.Z), cut(self.q0), cut(self.q_rest),
                   self.starts, self.weights, self.nominal_weight, self.options, self.lm_options, self.bake,
                   cut(self.q0_given))

    def target(self, k: int):
        if self.kind == KIND_POSITION:
            return PositionTarget(self.P[k])
        if self.kind == KIND_POSE:
            T = np.eye(4)
            T[:3, :3] = self.R[k].reshape(3, 3)
            T[:3, 3] = self.P[k]
            return PoseTarget(T, self.options.get("orientation_weight"))
        return unit_pointing(self.P[k], self.Z[k], self.options.get("orientation_weight"))


def _finite_rows(name: str, a: np.ndarray) -> None:
    if a.size == 0:
        return
    bad = ~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{k}] is not finite: {a[k].tolist()}")


def _as_array(name, x) -> np.ndarray:
    """A float64 copy of `x`; strings, booleans, complex and other non-numbers refused as
    ccik.solve_ik refuses them (ccik.inputs.real_array)."""
    return np.array(real_array(x, name), dtype=float)


def parse_targets(targets, orientation_weight=None, _unit_directions=False):
    """(kind, P (N, 3), R (N, 9) | None, Z (N, 3) | None, orientation weight | None) from an
    (N, 3) position array, an (N, 4, 4) pose array, PointingTargets, or a list of target objects."""
    if isinstance(targets, PointingTargets):
        P = _as_array("targets.positions", targets.positions)
        Z = _as_array("targets.directions", targets.directions)
        if P.ndim != 2 or P.shape[1] != 3 or Z.shape != P.shape:
            raise ValueError(f"PointingTargets: positions and directions must both have shape (N, 3), "
                             f"got {P.shape} and {Z.shape}")
        _finite_rows("targets.positions", P)
        _finite_rows("targets.directions", Z)
        w = check_orientation_weight(orientation_weight if orientation_weight is not None else targets.orientation_weight)
        # The same arithmetic as PointingTarget, row by row (np.linalg.norm of a 3-vector).
        Z = Z.copy()
        for k in range(0 if _unit_directions else Z.shape[0]):
            norm = np.linalg.norm(Z[k])
            if not norm > 1e-12:
                raise ValueError(f"targets.directions[{k}] must be a non-zero vector")
            Z[k] = Z[k] / norm
        return KIND_POINTING, np.ascontiguousarray(P), None, Z, w
    if isinstance(targets, (list, tuple)) and targets and isinstance(
            targets[0], (PositionTarget, PoseTarget, PointingTarget)):
        kinds = {type(t) for t in targets}
        if len(kinds) > 1:
            raise ValueError("targets: all target objects of one batch must be of one kind")
        t0 = targets[0]
        if isinstance(t0, PositionTarget):
            return parse_targets(np.array([t.position for t in targets]), orientation_weight)
        if isinstance(t0, PoseTarget):
            weights = {t.orientation_weight for t in targets}
            if len(weights) > 1 and orientation_weight is None:
                raise ValueError("targets: pose targets of one batch must share one orientation_weight")
            return parse_targets(np.array([t.pose for t in targets]),
                                 orientation_weight if orientation_weight is not None else weights.pop())
        weights = {t.orientation_weight for t in targets}
        if len(weights) > 1 and orientation_weight is None:
            raise ValueError("targets: pointing targets of one batch must share one orientation_weight")
        return parse_targets(PointingTargets(np.array([t.position for t in targets]),
                                             np.array([t.direction for t in targets]), weights.pop()),
                             orientation_weight, _unit_directions=True)  # PointingTarget normalised them
    if isinstance(targets, (list, tuple)) and len(targets) == 0:
        targets = np.zeros((0, 3))  # an empty batch, as np.zeros((0, 3))
    a = _as_array("targets", targets)
    if a.ndim == 2 and a.shape[1] == 3:
        if orientation_weight is not None:
            raise ValueError("orientation_weight does not apply to position targets")
        _finite_rows("targets", a)
        return KIND_POSITION, np.ascontiguousarray(a), None, None, None
    if a.ndim == 3 and a.shape[1:] == (4, 4):
        _finite_rows("targets", a)
        last = np.max(np.abs(a[:, 3, :] - [0, 0, 0, 1]), axis=1)
        R = a[:, :3, :3]
        dev = np.max(np.abs(np.einsum("kji,kjl->kil", R, R) - np.eye(3)), axis=(1, 2))
        det = np.linalg.det(R) if len(R) else np.zeros(0)
        bad = (last > ORTHONORMAL_TOL) | (dev > ORTHONORMAL_TOL * 0.999) | ~(det > 0)
        if bad.any():
            a = a.copy()
            for k in np.flatnonzero(bad):
                try:  # the single-target rule decides: an error, or the re-orthonormalised pose
                    a[k] = PoseTarget(a[k]).pose
                except ValueError as exc:
                    raise ValueError(f"targets[{k}]: {exc}") from None
            R = a[:, :3, :3]
        return (KIND_POSE, np.ascontiguousarray(a[:, :3, 3]), np.ascontiguousarray(R.reshape(-1, 9)), None,
                check_orientation_weight(orientation_weight))
    raise ValueError(f"targets must be positions (N, 3), poses (N, 4, 4) or PointingTargets, got shape {a.shape}")


def make_job(model, targets, q0, ik_options: dict) -> Job:
    """Validated inputs of a batch, as solve_ik would validate each row."""
    unknown = set(ik_options) - set(IK_OPTIONS)
    if unknown:
        raise ValueError(f"unknown IK option(s) {', '.join(sorted(unknown))} (allowed: {', '.join(IK_OPTIONS)})")
    defaults = {p: v.default for p, v in inspect.signature(solve_one_target).parameters.items()
                if v.kind is inspect.Parameter.KEYWORD_ONLY}
    o = {**defaults, **ik_options}
    if o["solver"] not in SOLVERS:
        raise ValueError(f"unknown solver {o['solver']!r}; choose one of {', '.join(SOLVERS)}")
    if o["backend"] not in BACKENDS:
        raise ValueError(f"unknown backend {o['backend']!r}; choose one of {', '.join(BACKENDS)}")
    if o["redundancy"] not in ("rest", "q0"):
        raise ValueError(f"redundancy must be 'rest' or 'q0', got {o['redundancy']!r}")
    kind, P, R, Z, w_override = parse_targets(targets, o["orientation_weight"])
    o["orientation_weight"] = w_override
    restarts = positive_number("restarts", o["restarts"], integer=True, allow_zero=True)
    if restarts > MAX_RESTARTS:
        raise ValueError(f"restarts must be at most {MAX_RESTARTS} in a batch (every start is drawn up front, "
                         f"{MAX_RESTARTS} x n floats), got {restarts}")
    for name, integer, zero in (("max_iter", True, False), ("time_limit", False, False),
                                ("tol_position", False, False), ("tol_orientation", False, False),
                                ("posture_weight", False, True), ("posture_iterations", True, True)):
        o[name] = positive_number(name, o[name], integer=integer, allow_zero=zero)
    seed = o["seed"]
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer (numpy.random.default_rng), got {seed!r}")
    robot = model.robot
    n = robot.n_actuators
    ctx = context(model)
    N = P.shape[0]
    q0_given = None
    if q0 is not None:
        q0 = _as_array("q0", q0)
        if q0.shape not in ((n,), (N, n)):
            raise ValueError(f"q0 must have shape ({n},) or ({N}, {n}), got {q0.shape}")
        Q = q0.reshape(-1, n)
        _finite_rows("q0", Q)
        q0_given = q0
        # As solve_ik: each start is projected onto the limits and sum constraints (a start is a
        # guess); without sums the projection is a clip, elementwise and so vectorised.
        if ctx.A.shape[0]:
            Q = np.array([project_start(row, ctx)[0] for row in Q]).reshape(Q.shape)
        else:
            Q = np.clip(Q, ctx.lb, ctx.ub)
        q0 = Q.reshape(q0.shape)
        q0 = np.ascontiguousarray(q0)
    if o["q_rest"] is not None:
        if o["redundancy"] == "q0":
            raise ValueError("give either q_rest or redundancy='q0', not both")
        q_rest = _as_array("q_rest", o["q_rest"])
        if q_rest.shape != (n,):
            raise ValueError(f"q_rest must have shape ({n},), got {q_rest.shape}")
        _finite_rows("q_rest", q_rest.reshape(1, n))
    elif o["redundancy"] == "q0":
        if q0 is None:
            raise ValueError("redundancy='q0' needs q0")
        q_rest = q0
    else:
        q_rest = robot.rest_lengths
    q_rest = np.ascontiguousarray(q_rest, dtype=float)
    rng = np.random.default_rng(seed)
    # The stream of solve_ik's rng.random(n) calls, one (restarts, n) draw (the same doubles, row
    # by row), and the same elementwise arithmetic: bit for bit its starts.
    starts = ctx.lb + rng.random((restarts, n)) * (ctx.ub - ctx.lb)
    if not robot.standard_layout:
        # solve_ik's restart loop on general rows: every other start is a random arc per section
        # (Robot.random_arc_lengths), drawn from the same stream right after that start's box sample
        rng = np.random.default_rng(seed)
        starts = np.empty((restarts, n))
        for k in range(1, restarts + 1):
            starts[k - 1] = ctx.lb + rng.random(n) * (ctx.ub - ctx.lb)
            if k % 2:
                starts[k - 1] = robot.random_arc_lengths(rng)
    weight = 0.0 if kind == KIND_POSITION else (w_override or ctx.weight)
    weights = np.array([weight * WEIGHT_SCHEDULE[k % len(WEIGHT_SCHEDULE)] for k in range(restarts + 1)])
    lm_options = lm.LMOptions(max_iter=o["max_iter"], tol_position=o["tol_position"],
                              tol_orientation=o["tol_orientation"], posture_weight=o["posture_weight"],
                              posture_max_iter=o["posture_iterations"])
    return Job(kind, P, R, Z, q0, q_rest, starts, weights, weight, o, lm_options,
               bake=kind == KIND_POSITION and N >= BAKE_MIN_TARGETS, q0_given=q0_given)


def _c_path(model, job: Job):
    if job.options["solver"] != "lm" or job.options["backend"] == "numpy":
        return None
    ctx = context(model)
    lib = load_batch_library()
    if ctx.compiled is None or lib is None:
        if job.options["backend"] == "c":
            raise ValueError("backend='c' needs a C compiler and the model's compiled kernels")
        return None
    return ctx, lib


def solve_rows(model, job: Job) -> dict:
    """Solve every row of `job` with `model` (one C call on the C path); arrays keyed like
    BatchIKResult's fields. Pure: the same job gives the same arrays."""
    N, n = job.n_rows, model.robot.n_actuators
    out = {"q": np.empty((N, n)), "status": np.empty(N, np.int32), "iterations": np.empty(N, np.int32),
           "attempts": np.empty(N, np.int32), "singular": np.empty(N, np.int32),
           "time_limited": np.empty(N, np.int32), "position_error": np.empty(N), "orientation_error": np.empty(N)}
    if N == 0:
        return _finish(model, job, out)
    c = _c_path(model, job)
    if c is None:
        return _solve_rows_python(model, job, out)
    ctx, lib = c
    opt = job.lm_options
    copt = COptions(opt.max_iter, opt.tol_position, opt.tol_orientation, opt.posture_weight, opt.step_tol,
                    opt.posture_tol, opt.polish_tol, opt.lambda0, opt.posture_max_iter)
    ptr = lambda a: None if a is None else a.ctypes.data  # noqa: E731
    stride = lambda a: 0 if a is None or a.ndim == 1 else n  # noqa: E731
    # solve_ik's far-target rule (ccik.ik.far): far rows are solved in their direction, and their
    # error is measured to the real target below.
    solved_P, far_rows = solved_positions(job.P, far_distance(ctx.ub))
    keep = [np.ascontiguousarray(a, dtype=float) if a is not None else None
            for a in (solved_P, job.R, job.Z, job.q0, job.q_rest, job.starts, job.weights)]
    P, R, Z, q0, q_rest, starts, weights = keep
    tg = CBatchTargets(N, job.kind, ptr(P), ptr(R), ptr(Z), ptr(q0), stride(q0), ptr(q_rest), stride(q_rest),
                       starts.shape[0] + 1, ptr(starts) if starts.size else None, ptr(weights),
                       job.nominal_weight, job.options["time_limit"])
    res = CBatchResults(*(out[k].ctypes.data for k in ("q", "status", "iterations", "attempts", "singular",
                                                       "time_limited", "position_error", "orientation_error")))
    ik = load_ik_library()
    m = ctx.A.shape[0]
    work = np.zeros(ik.ccik_ik_work_size(n, m))
    iwork = np.zeros(ik.ccik_ik_iwork_size(n, m), dtype=np.int32)
    qrun = np.zeros(n)
    solve_ptr = ctypes.cast(ik.ccik_ik_solve, ctypes.c_void_p).value
    # the problem of solve_ik for this kind of target (its arrays are kept by ctx.compiled)
    problem = type(ctx.compiled.problem).from_buffer_copy(ctx.compiled.problem)
    problem.fkj = ctx.compiled.fkj_for(job.kind)
    if job.bake:
        problem.fkj = baked_position_fkj(model, ctx) or problem.fkj
    lib.ccik_batch_ik_solve(solve_ptr, ctypes.byref(problem), ctypes.byref(tg), ctypes.byref(copt),
                            0, N, ctypes.byref(res), work.ctypes.data, iwork.ctypes.data, qrun.ctypes.data)
    out = _finish(model, job, out)
    pe = out["position_error"]
    for k in far_rows:
        if not math.isnan(pe[k]):
            pe[k] = true_position_error(model, out["q"][k], job.P[k])
    return out


def _status_code(result) -> int:
    if result.success:
        return lm.CONVERGED
    for code in (lm.TIME_LIMIT, lm.INFEASIBLE_LIMITS, lm.SINGULAR_START, lm.QP_FAILED, lm.BAD_INPUT,
                 lm.STALLED, lm.MAX_ITER):
        if STATUS_TEXT[code] in result.status:
            return code
    return lm.MAX_ITER


def _solve_rows_python(model, job: Job, out: dict) -> dict:
    """Without the C path (numpy backend, IPOPT, no compiler): solve_ik row by row."""
    opts = dict(job.options)
    for k in range(job.n_rows):
        # the q0 given, which solve_ik projects (projecting the projected start again could
        # move it by an ulp where sections are inextensible)
        q0 = None if job.q0_given is None else (job.q0_given if job.q0_given.ndim == 1 else job.q0_given[k])
        r = solve_one_target(model, job.target(k), q0, **opts)
        out["q"][k] = r.q
        out["status"][k] = _status_code(r)
        out["iterations"][k] = r.iterations
        out["attempts"][k] = r.restarts + 1
        out["singular"][k] = 0
        out["time_limited"][k] = int("time limit" in r.status)
        out["position_error"][k] = r.position_error
        out["orientation_error"][k] = math.nan if r.orientation_error is None else r.orientation_error
    out["clip"] = False
    return _finish(model, job, out)


def _finish(model, job: Job, out: dict) -> dict:
    ctx = context(model)
    # As solve_ik (and the row-by-row path): a target left unsolved because the time limit
    # stopped its restarts has status time_limit, whatever the last start ended with.
    out["status"][(out["status"] != lm.CONVERGED) & (out["time_limited"] != 0)] = lm.TIME_LIMIT
    if out.pop("clip", True):
        out["q"] = np.minimum(np.maximum(out["q"], ctx.lb), ctx.ub)
    if job.kind == KIND_POSITION:
        out["orientation_error"][:] = math.nan
    out["success"] = out["status"] == lm.CONVERGED
    out["pressures"] = row_pressures(ctx, model.robot, out["q"])
    return out


def row_pressures(ctx, robot, Q: np.ndarray) -> np.ndarray | None:
    """pressures() of ccik.ik.context, row by row (vectorised when every actuator is affine)."""
    if not ctx.has_pressure:
        return None
    if ctx.pressure_affine is not None:
        return pressures(ctx, robot, Q)
    return np.array([pressures(ctx, robot, q) for q in Q]).reshape(Q.shape)


def failed_rows(model, job: Job, reason: str) -> dict:
    """Rows of a chunk whose task failed: success False, status chunk_failed, q NaN."""
    N, n = job.n_rows, model.robot.n_actuators
    out = {"q": np.full((N, n), math.nan), "status": np.full(N, CHUNK_FAILED, np.int32),
           "iterations": np.zeros(N, np.int32), "attempts": np.zeros(N, np.int32),
           "singular": np.zeros(N, np.int32), "time_limited": np.zeros(N, np.int32),
           "position_error": np.full(N, math.nan), "orientation_error": np.full(N, math.nan),
           "success": np.zeros(N, bool)}
    out["pressures"] = np.full((N, n), math.nan) if context(model).has_pressure else None
    out["error"] = reason
    return out


def solve_ik(model, targets, q0=None, *, workers: int | None = None, client=None, chunk_size: int | None = None,
             progress=True, **ik_options) -> BatchIKResult:
    """IK for N targets: (N, 3) positions [m], (N, 4, 4) poses, PointingTargets, or a list of
    target objects, base frame. q0: None, (n,) or (N, n) [m]. ik_options: those of ccik.solve_ik
    (solver, restarts, seed, max_iter, tol_position, ...), applied to every row.

    workers: threads on this machine (default: every core); client: a dask.distributed.Client
    (the chunks go to its workers; the model travels as its description). chunk_size: rows per
    task. progress: True (a progress line on stderr), False, or a callable(done_rows, total_rows).

    Returns a BatchIKResult with exactly N rows in input order; row k equals
    ccik.solve_ik(model, targets[k], q0[k], **ik_options) (bit for bit on the C path). Rows that
    fail are rows with success=False and a status, never missing rows.
    """
    engine.check_progress(progress)
    job = make_job(model, targets, q0, ik_options)
    t0 = time.perf_counter()
    # Row-by-row Python solves (no C path) hold the GIL and share the model's buffers: one thread.
    threads = client is None and _c_path(model, job) is not None
    arrays, errors = engine.run_rows(model, job, solve_rows, failed_rows, threads=threads, workers=workers,
                                     client=client, chunk_size=chunk_size, progress=progress, label="batch IK")
    return BatchIKResult(model_name=model.name, robot_name=model.robot.name, kind=job.kind,
                         tol_position=job.options["tol_position"], time_s=time.perf_counter() - t0,
                         errors=errors, **{k: arrays[k] for k in BatchIKResult.ARRAYS})
