"""The compiled LM loop: csrc/ccik_qp.c + csrc/ccik_ik.c built once (cached like the model
kernels) and called once per start through ctypes. The model's own compiled FK + Jacobian
kernel is passed in as a function pointer, so one library serves every model.

Also the restart loop over a chunk of targets (csrc/ccik_batch.c, used by ccik.batch and the
one-C-call path): each run is a call through a pointer to the very ccik_ik_solve that single
solve_ik calls use, so a batch is bit for bit the same.

And solve_ik's one-C-call path for position targets: csrc/ccik_iksolve.c, a CPython extension
built at first use beside the kernels, bound per model and thread to the compiled LM and the
batch restart loop. `bound_solver(model, ctx, ...)` gives the bound Solver (or None: no
compiler, no Python or numpy headers, CCIK_NO_IK_EXTENSION=1, or a model without compiled
kernels), and `solver_plan(ctx, key, ...)` the validated options frozen for it, cached per
context by the exact option values and types.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..compiled import csrc_source, load_c_library, load_extension
from .targets import KIND_POSITION

vp = ctypes.c_void_p
c_double_p = ctypes.POINTER(ctypes.c_double)


class CProblem(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("m_eq", ctypes.c_int), ("lb", ctypes.c_void_p), ("ub", ctypes.c_void_p),
                ("A_eq", ctypes.c_void_p), ("b_eq", ctypes.c_void_p), ("q_rest", ctypes.c_void_p),
                ("geometry", ctypes.c_void_p), ("fkj", ctypes.c_void_p)]


class CTarget(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int), ("p", ctypes.c_double * 3), ("R", ctypes.c_double * 9),
                ("z", ctypes.c_double * 3), ("weight", ctypes.c_double)]


class COptions(ctypes.Structure):
    _fields_ = [("max_iter", ctypes.c_int), ("tol_position", ctypes.c_double), ("tol_orientation", ctypes.c_double),
                ("posture_weight", ctypes.c_double), ("step_tol", ctypes.c_double), ("posture_tol", ctypes.c_double),
                ("polish_tol", ctypes.c_double), ("lambda0", ctypes.c_double), ("posture_max_iter", ctypes.c_int)]


class CInfo(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("iterations", ctypes.c_int), ("position_error", ctypes.c_double),
                ("orientation_error", ctypes.c_double), ("cost", ctypes.c_double)]


def library_source() -> tuple[str, tuple[str, ...]]:
    return csrc_source(("ccik_qp.c", "ccik_ik.c"), ("ccik_qp.h", "ccik_ik.h", "ccik_so3.h"))


def _declare(lib) -> None:
    lib.ccik_ik_solve.restype = ctypes.c_int
    lib.ccik_ik_solve.argtypes = [ctypes.c_void_p] * 8
    for f in (lib.ccik_ik_work_size, lib.ccik_ik_iwork_size):
        f.restype, f.argtypes = ctypes.c_size_t, [ctypes.c_int, ctypes.c_int]


def load_library():
    """The compiled IK library, or None without a C compiler (or with CCIK_NO_COMPILE set)."""
    return load_c_library("ccik_ik", library_source, _declare)


class CBatchTargets(ctypes.Structure):
    _fields_ = [("n_targets", ctypes.c_long), ("kind", ctypes.c_int), ("p", vp), ("R", vp), ("z", vp),
                ("q0", vp), ("q0_stride", ctypes.c_long), ("q_rest", vp), ("q_rest_stride", ctypes.c_long),
                ("n_starts", ctypes.c_int), ("starts", vp), ("weights", vp), ("nominal_weight", ctypes.c_double),
                ("time_limit", ctypes.c_double)]


class CBatchResults(ctypes.Structure):
    _fields_ = [("q", vp), ("status", vp), ("iterations", vp), ("attempts", vp), ("singular", vp),
                ("time_limited", vp), ("position_error", vp), ("orientation_error", vp)]


def _batch_source() -> tuple[str, tuple[str, ...]]:
    return csrc_source(("ccik_batch.c",), ("ccik_qp.h", "ccik_ik.h", "ccik_batch.h"))


def _declare_batch(lib) -> None:
    fn = lib.ccik_batch_ik_solve
    fn.restype = ctypes.c_long
    fn.argtypes = [vp, vp, vp, vp, ctypes.c_long, ctypes.c_long, vp, vp, vp, vp]


def load_batch_library():
    """The compiled restart loop over targets, or None without a C compiler (or with
    CCIK_NO_COMPILE set)."""
    return load_c_library("ccik_batch", _batch_source, _declare_batch)


class CompiledLM:
    """One robot + model bound to the C solver, with its buffers preallocated (not thread-safe;
    make one per thread)."""

    def __init__(self, lib, fkj_pointer: int, geometry, lb, ub, A, b, position_pointer: int | None = None):
        self.lib = lib
        # position targets use the position-only kernel when there is one
        self._fkj = {KIND_POSITION: position_pointer or fkj_pointer}
        self._fkj_full = fkj_pointer
        n, m = lb.size, A.shape[0]
        keep = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        self._geometry, self._lb, self._ub = keep(geometry), keep(lb), keep(ub)
        self._A, self._b = keep(A.reshape(m, n)), keep(b.reshape(m))
        self._q_rest = np.zeros(n)
        self._q0 = np.zeros(n)
        self._q = np.zeros(n)
        self._work = np.zeros(lib.ccik_ik_work_size(n, m))
        self._iwork = np.zeros(lib.ccik_ik_iwork_size(n, m), dtype=np.int32)
        self.problem = CProblem(n, m, self._lb.ctypes.data, self._ub.ctypes.data,
                                self._A.ctypes.data if m else None, self._b.ctypes.data if m else None,
                                self._q_rest.ctypes.data, self._geometry.ctypes.data, fkj_pointer)
        self.target = CTarget()
        self.options = COptions()
        self.info = CInfo()
        self._args = [ctypes.byref(self.problem), ctypes.byref(self.target), ctypes.byref(self.options),
                      self._q0.ctypes.data, self._q.ctypes.data, ctypes.byref(self.info),
                      self._work.ctypes.data, self._iwork.ctypes.data]
        self._fn = lib.ccik_ik_solve

    def set_target(self, kind: int, p, R, z, weight: float):
        t = self.target
        t.kind = kind
        self.problem.fkj = self.fkj_for(kind)
        t.p[:] = p
        t.R[:] = np.ravel(R)
        t.z[:] = z
        t.weight = weight

    def fkj_for(self, kind: int) -> int:
        """Address of the FK + Jacobian kernel that targets of `kind` need."""
        return self._fkj.get(kind, self._fkj_full)

    def set_options(self, opt, q_rest):
        o = self.options
        o.max_iter, o.tol_position, o.tol_orientation = opt.max_iter, opt.tol_position, opt.tol_orientation
        o.posture_weight, o.step_tol, o.posture_tol = opt.posture_weight, opt.step_tol, opt.posture_tol
        o.polish_tol, o.lambda0, o.posture_max_iter = opt.polish_tol, opt.lambda0, opt.posture_max_iter
        self._q_rest[:] = q_rest

    def solve(self, q0) -> tuple[np.ndarray, CInfo]:
        self._q0[:] = q0
        self._fn(*self._args)
        return self._q.copy(), self.info


MAX_PLANS = 64          # option sets cached per model and thread (oldest dropped beyond)
MAX_PLAN_RESTARTS = 1000  # more restarts than this are drawn lazily by the Python loop instead


def load_solver_module():
    """The ccik_iksolve extension module, or None where it cannot be built."""
    return load_extension("ccik_iksolve", "ccik_iksolve.c", ("ccik_real.h", "ccik_qp.h", "ccik_ik.h", "ccik_batch.h"),
                          disable="CCIK_NO_IK_EXTENSION")


def bound_solver(model, ctx, far: float, q0_tol: float):
    """A Solver for `model` with the buffers of one thread (ctx is per model and thread), or None."""
    if ctx.compiled is None or not np.all(ctx.lb <= ctx.ub):
        return None
    mod = load_solver_module()
    if mod is None:
        return None
    ik, batch = load_library(), load_batch_library()
    if ik is None or batch is None:
        return None
    n, m = ctx.lb.size, ctx.A.shape[0]
    c = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    lb, ub, A, b = c(ctx.lb), c(ctx.ub), c(ctx.A.reshape(m * n)), c(ctx.b.reshape(m))
    q_rest = c(model.robot.rest_lengths).copy()
    geometry = c(model.geometry)
    work = np.zeros(ik.ccik_ik_work_size(n, m))
    iwork = np.zeros(ik.ccik_ik_iwork_size(n, m), dtype=np.int32)
    scratch = np.zeros(3 * n)
    affine = None
    if ctx.pressure_affine is not None:
        affine = tuple(c(a).copy() for a in ctx.pressure_affine)
    keep = (lb, ub, A, b, q_rest, geometry, work, iwork, scratch, affine, ik, batch)
    address = lambda f: ctypes.cast(f, ctypes.c_void_p).value  # noqa: E731
    # (far / 2)²: targets from there on take the Python path, which applies the far-target rule
    # (far.py) exactly
    fkj = ctx.compiled.fkj_for(KIND_POSITION)  # the position-only kernel where there is one
    return mod.solver(address(ik.ccik_ik_solve), address(batch.ccik_batch_ik_solve), fkj, geometry,
                      lb, ub, A, b, q_rest, work, iwork, scratch, affine, (0.5 * far) ** 2, q0_tol, keep)


def solver_plan(ctx, key, opt, restarts: int, seed: int, time_limit: float):
    """(Plan, time_limit) for validated options (cached in ctx.plans under `key`), or None when
    there are too many restarts to draw up front."""
    if restarts > MAX_PLAN_RESTARTS:
        return None
    mod = load_solver_module()
    # The stream of solve_ik's rng.random(n) calls as one (restarts, n) draw: the same doubles,
    # row by row, and the same elementwise arithmetic (as ccik.batch draws them).
    rng = np.random.default_rng(seed)
    starts = np.ascontiguousarray(ctx.lb + rng.random((restarts, ctx.lb.size)) * (ctx.ub - ctx.lb))
    p = mod.plan(opt.max_iter, opt.tol_position, opt.tol_orientation, opt.posture_weight, opt.step_tol,
                 opt.posture_tol, opt.polish_tol, opt.lambda0, opt.posture_max_iter, starts, time_limit)
    if len(ctx.plans) >= MAX_PLANS:
        ctx.plans.pop(next(iter(ctx.plans)))
    ctx.plans[key] = entry = (p, time_limit)
    return entry
