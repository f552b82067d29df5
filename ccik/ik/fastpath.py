"""solve_ik's one-C-call path for position targets: csrc/ccik_iksolve.c, a CPython extension
built at first use beside the kernels, bound per model and thread to the compiled LM and the
batch restart loop (the same C functions that every other path calls).

`solver(model, ctx)` gives the bound Solver (or None: no compiler, no Python or numpy headers,
CCIK_NO_IK_FASTPATH=1, or a model without compiled kernels), and `plan(ctx, key, ...)` the
validated options frozen for it, cached per context by the exact option values and types.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..compiled import load_extension
from .compiled import load_batch_library, load_library
from .targets import KIND_POSITION

MAX_PLANS = 64          # option sets cached per model and thread (oldest dropped beyond)
MAX_PLAN_RESTARTS = 1000  # more restarts than this are drawn lazily by the Python loop instead


def load_module():
    """The ccik_iksolve extension module, or None where it cannot be built."""
    return load_extension("ccik_iksolve", "ccik_iksolve.c", ("ccik_real.h", "ccik_qp.h", "ccik_ik.h", "ccik_batch.h"),
                          disable="CCIK_NO_IK_FASTPATH")


def solver(model, ctx, far: float, q0_tol: float):
    """A Solver for `model` with the buffers of one thread (ctx is per model and thread), or None."""
    if ctx.compiled is None or not np.all(ctx.lb <= ctx.ub):
        return None
    mod = load_module()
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



def plan(ctx, key, opt, restarts: int, seed: int, time_limit: float):
    """(Plan, time_limit) for validated options (cached in ctx.plans under `key`), or None when
    there are too many restarts to draw up front."""
    if restarts > MAX_PLAN_RESTARTS:
        return None
    mod = load_module()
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
