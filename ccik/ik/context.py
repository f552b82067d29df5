"""Per-model IK data that is worth computing once: limits, sum constraints, the compiled solver."""

from __future__ import annotations

import ctypes
import threading
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..errors import SingularConfigurationError
from ..compiled import load_baked_position_kernel, load_partial_kernels
from .compiled import CompiledLM, load_library
from .qp import disjoint_sums

# One context per model and thread: the compiled solver's buffers are written on every solve, so
# threads sharing a model must not share them.
_per_thread = threading.local()


def _contexts() -> "weakref.WeakKeyDictionary":
    table = getattr(_per_thread, "contexts", None)
    if table is None:
        table = _per_thread.contexts = weakref.WeakKeyDictionary()
    return table


@dataclass
class Context:
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    b: np.ndarray
    weight: float                   # default orientation weight [m/rad]: total rest length
    compiled: CompiledLM | None
    pressure_affine: tuple | None   # (L0, gain, reference, p_lo, p_hi) arrays when all actuators are affine
    has_pressure: bool
    position_fkj: int | None = None  # address of the position-only FK + Jacobian kernel
    fast: object = None              # ccik_iksolve.Solver (compiled.bound_solver), made at first use; False: none
    plans: dict = field(default_factory=dict)  # validated options -> ccik_iksolve.Plan
    baked: object = None             # address of the checked baked position kernel; False: none

    def fkj(self, model):
        """Python FK + Jacobian for the numpy path: None where the model is singular."""
        def f(q):
            try:
                return model.fk_jacobian(q, allow_outside_limits=True)
            except SingularConfigurationError:
                return None
            except ValueError:  # non-finite result far outside any physical range
                return None
        return f


def context(model) -> Context:
    ctx = _contexts().get(model)
    if ctx is not None:
        return ctx
    robot = model.robot
    bounds = robot.feasible_length_bounds
    lb, ub = np.ascontiguousarray(bounds[:, 0]), np.ascontiguousarray(bounds[:, 1])
    A, b = robot.sum_constraints()
    compiled = None
    position = None
    lib = load_library()
    kernels = getattr(model, "_kernels", None)
    # The compiled LM (csrc/ccik_ik.c) takes general equality rows too: its start projection is a
    # QP and its repair sweeps rows that share actuators (m > 3 actuators, routing).
    if lib is not None and kernels is not None:
        pointer = ctypes.cast(kernels.fk_jacobian, ctypes.c_void_p).value
        # Position targets read only the tip position and the Jacobian's position rows: their
        # own kernel, from the same expressions (bit for bit those entries of fk_jacobian).
        partial = load_partial_kernels(model.symbolic)
        if partial is not None:
            position = ctypes.cast(partial.fk_position_jacobian, ctypes.c_void_p).value
        compiled = CompiledLM(lib, pointer, model.geometry, lb, ub, A, b, position)
    affine = None
    has_pressure = bool(np.all(robot.has_pressure))
    if has_pressure and all(a.is_affine for a in robot.actuators):
        affine = (robot.rest_lengths, np.array([a.gain for a in robot.actuators]),
                  np.array([a.reference_pressure for a in robot.actuators]),
                  robot.pressure_limits[:, 0].copy(), robot.pressure_limits[:, 1].copy())
    weight = float(sum(s.rest_length for s in robot.sections))
    ctx = Context(lb, ub, A, b, weight, compiled, affine, has_pressure, position)
    if not robot.standard_layout:
        # the one-call C restart loop (compiled.bound_solver) draws box starts; general rows take
        # solve_ik's loop, whose restarts are random arcs (each start still solved in C)
        ctx.fast = False
    _contexts()[model] = ctx
    return ctx


def pressures(ctx: Context, robot, q: np.ndarray) -> np.ndarray | None:
    """Pressures [Pa] at in-limit lengths q, clipped to the pressure limits (rounding only)."""
    if not ctx.has_pressure:
        return None
    if ctx.pressure_affine is not None:
        L0, gain, ref, lo, hi = ctx.pressure_affine
        p = ref + (q - L0) / gain
    else:
        p = robot.pressures_from_lengths(q)
        lim = robot.pressure_limits
        lo, hi = lim[:, 0], lim[:, 1]
    return np.minimum(np.maximum(p, lo), hi)


BAKE_CHECK_CONFIGS = 256  # configurations on which a baked kernel must equal the generic one


def baked_position_fkj(model, ctx: Context) -> int | None:
    """Address of the position kernel with this robot's geometry folded in (load_baked_position_kernel),
    when it equals the generic position kernel bit for bit on the rest lengths and
    BAKE_CHECK_CONFIGS random in-limit configurations (CasADi folds the geometry by the same
    floating-point operations the generic code runs, so they agree); else None."""
    if ctx.baked is None:
        ctx.baked = _checked_baked(model, ctx) or False
    return ctx.baked or None


def _checked_baked(model, ctx: Context) -> int | None:
    partial = load_partial_kernels(model.symbolic) if ctx.position_fkj is not None else None
    baked = load_baked_position_kernel(model.symbolic, model.geometry) if partial is not None else None
    if baked is None:
        return None
    n = ctx.lb.size
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(ctx.lb, 1e-9), np.maximum(ctx.ub, 1e-9)
    Q = np.vstack([model.robot.rest_lengths, lo + rng.random((BAKE_CHECK_CONFIGS, n)) * (hi - lo)])
    g = np.ascontiguousarray(model.geometry, dtype=float)
    T1, J1, T2, J2 = np.zeros(16), np.zeros(6 * n), np.zeros(16), np.zeros(6 * n)
    for q in Q:
        q = np.ascontiguousarray(q)
        r1 = partial.fk_position_jacobian(q.ctypes.data, g.ctypes.data, T1.ctypes.data, J1.ctypes.data)
        r2 = baked(q.ctypes.data, g.ctypes.data, T2.ctypes.data, J2.ctypes.data)
        if r1 != r2 or (r1 == 0 and not (np.array_equal(T1[[3, 7, 11]], T2[[3, 7, 11]])
                                         and np.array_equal(J1[:3 * n], J2[:3 * n]))):
            return None
    return ctypes.cast(baked, ctypes.c_void_p).value
