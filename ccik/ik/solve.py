"""`solve_ik`: actuator lengths that put the tip at a target, within every limit of the robot."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..inputs import positive_number
from . import lm
from .compiled import bound_solver, solver_plan
from .ipopt import solve_one_ipopt
from .far import FAR_FACTOR, far_distance, solved_position, true_position_error  # noqa: F401 (FAR_FACTOR: API)
from .qp import project
from .context import context, pressures
from .result import IKResult
from .targets import (KIND_POINTING, KIND_POSE, KIND_POSITION, ORTHONORMAL_TOL, PositionTarget, as_target,
                      finite_vector)

SOLVERS = ("lm", "ipopt")
# Further random starts after a failed first one. They cost only when a start fails (unreachable
# targets, local minima). 10 rather than 5: on pose targets of random robots (2-4 sections, some
# inextensible) 5 leave about three times as many targets unsolved as 10, and a few octarm_pose
# targets need more than 5.
DEFAULT_RESTARTS = 10
BACKENDS = ("auto", "c", "numpy")
Q0_TOL = 1e-9  # m: projecting q0 by up to this much is rounding, not worth a note
# Orientation weight of start k, relative to the nominal one, cycled. For a reachable target
# the weight changes only the path, not the solution; varying it across restarts escapes the
# local minima of pose tasks where the orientation matches but the position does not.
# Starts are ranked by the nominal-weight cost.
WEIGHT_SCHEDULE = (1.0, 0.05, 0.3)

STATUS_TEXT = {
    lm.CONVERGED: "converged",
    lm.MAX_ITER: "iteration limit reached",
    lm.STALLED: "stalled at a local minimum",
    lm.SINGULAR_START: "model singular at the start point",
    lm.INFEASIBLE_LIMITS: "the limits admit no configuration",
    lm.QP_FAILED: "a step QP failed",
    lm.BAD_INPUT: "bad input to the C solver",
    lm.TIME_LIMIT: "time limit reached",
}


def project_start(q0: np.ndarray, ctx) -> tuple[np.ndarray, str]:
    """q0 moved onto the feasible set {lb ≤ q ≤ ub, A q = b} (the nearest point), and a note
    for the status when it moved by more than rounding (Q0_TOL). A start is only a guess."""
    q = project(q0, ctx.lb, ctx.ub, ctx.A, ctx.b)
    if q is None:  # the limits admit no configuration: the solver reports it
        return q0, ""
    moved = float(np.max(np.abs(q - q0))) if q0.size else 0.0
    if moved <= Q0_TOL:
        return q, ""
    parts = []
    over = np.maximum(ctx.lb - q0, q0 - ctx.ub)
    if np.max(over) > Q0_TOL:
        i = int(np.argmax(over))
        parts.append(f"{int(np.sum(over > Q0_TOL))} length(s) outside the limits, e.g. q0[{i}] = {q0[i]:.6g} m "
                     f"not in [{ctx.lb[i]:.6g}, {ctx.ub[i]:.6g}] m")
    if ctx.A.shape[0]:
        res = ctx.A @ q0 - ctx.b
        k = int(np.argmax(np.abs(res)))
        if abs(res[k]) > Q0_TOL and np.all((ctx.A == 0) | (ctx.A == 1)):
            parts.append(f"off an inextensible section's sum (l1 + l2 + l3 − 3·L0 = {res[k]:.3g} m)")
        elif abs(res[k]) > Q0_TOL:  # m ≠ 3 actuators or routed tendons: general equality rows
            parts.append(f"off the robot's equality rows (Robot.sum_constraints: inextensible arc lengths and "
                         f"consistency rows; row {k} off by {res[k]:.3g} m)")
    return q, (f"q0 projected onto the limits and sum constraints ({'; '.join(parts) or 'rounding'}; moved by up "
               f"to {moved:.3g} m)")


def _nominal_cost(kind, info, weight) -> float:
    """½|r|² at the nominal orientation weight, from the run's errors (r as in residual.py)."""
    pe, oe = info.position_error, info.orientation_error
    if kind == KIND_POSITION:
        return 0.5 * pe * pe
    rot = oe if kind == KIND_POSE else 2.0 * math.sin(0.5 * oe)  # |log| or |z − z*|
    return 0.5 * (pe * pe + (weight * rot) ** 2)


def solve_ik(model, target, q0=None, *, solver: str = "lm", orientation_weight=None, q_rest=None,
             redundancy: str = "rest", restarts: int = DEFAULT_RESTARTS, seed: int = 0, max_iter: int = 100,
             time_limit: float = 1.0, tol_position: float = 1e-6, tol_orientation: float = 1e-6,
             posture_weight: float = 1e-2, posture_iterations: int = 15, backend: str = "auto") -> IKResult:
    """Actuator lengths q [m] that bring the tip of `model` to `target`, within every limit.

    target: a position (3,) [m], a pose (4, 4), or a PositionTarget / PoseTarget / PointingTarget,
        all in the robot's base frame.
    q0: first start (n,) [m] (default: q_rest). A start outside the limits or off an
        inextensible section's sum constraint is projected onto them (the nearest feasible
        point), and the status says so (beyond 1e-9 m of rounding).
    solver: "lm" (default: Levenberg–Marquardt, exact Jacobian, one box + equality QP per
        iteration, compiled C with a numpy fallback) or "ipopt" (CasADi nlpsol, the reference).
    orientation_weight: [m/rad] for pose and pointing targets (default: the robot's total rest
        length).
    q_rest, redundancy: among the many solutions of a redundant task, return the one nearest
        (locally) to q_rest (default: the robot's rest lengths), or to q0 with redundancy="q0".
    restarts, seed: up to `restarts` further starts, uniform within the limits from
        numpy.random.default_rng(seed); the solver stops at the first success.
    max_iter: iterations per start; time_limit [s]: no new start (and, without C, no new
        iteration) after this much wall time, counted from when the solver is ready (the one-time
        compilation of a model's kernels at first use is not counted; time_s includes it).
    tol_position [m], tol_orientation [rad]: the success rule.
    posture_weight: weight ρ of the posture term ½ρ|q − q_rest|² (0: plain minimum-step LM).
    posture_iterations: at most this many iterations pull towards q_rest before the posture
        term is dropped; more gives a solution nearer q_rest at a higher cost (`ccik bench ik`
        measures it).
    backend: "auto" (C if a compiler is available), "c" or "numpy" (lm only).

    An unreachable target is not an error: the result has success=False, the closest q found,
    and a status giving the remaining distance. Safe to call from several threads with the same
    model: each thread gets its own compiled-solver buffers.
    """
    t_start = time.perf_counter()
    if orientation_weight is None and q_rest is None:
        # Position targets on the compiled path: one C call (compiled.bound_solver) with the options
        # validated once per set of values; any other call, or one it declines, goes on below.
        key = (solver, redundancy, backend, type(restarts), restarts, type(seed), seed, type(max_iter), max_iter,
               type(time_limit), time_limit, type(tol_position), tol_position, type(tol_orientation),
               tol_orientation, type(posture_weight), posture_weight, type(posture_iterations),
               posture_iterations)
        result = _solve_fast(model, target, q0, key, t_start)
        if result is not None:
            return result
    return solve_ik_loop(model, target, q0, solver, orientation_weight, q_rest, redundancy, restarts, seed,
                         max_iter, time_limit, tol_position, tol_orientation, posture_weight, posture_iterations,
                         backend, t_start)


def _solve_fast(model, target, q0, key, t_start) -> IKResult | None:
    """solve_ik through ccik_iksolve, or None where that path does not apply."""
    if type(target) is PositionTarget:
        target = target.position
    if type(target) is not np.ndarray:
        return None
    ctx = context(model)
    fast = ctx.fast
    if fast is None:
        fast = ctx.fast = bound_solver(model, ctx, far_distance(ctx.ub), Q0_TOL) or False
    if fast is False:
        return None
    try:
        entry = ctx.plans.get(key)
    except TypeError:  # an unhashable option value: the full path validates (and names) it
        return None
    if entry is None:
        entry = _fast_plan(model, ctx, key)
        if entry is None:
            return None
    plan, time_limit = entry
    out = fast.solve(target, q0, plan)
    if out is None:
        return None
    q, p, status, iterations, attempts, singular, limited, pe = out
    notes = [f"time limit {time_limit:g} s reached after {attempts} starts"] if limited else []
    if p is None and ctx.has_pressure:
        p = pressures(ctx, model.robot, q)
    return _result(model, q, p, KIND_POSITION, status, pe, math.nan, iterations, attempts, singular, notes,
                   t_start, "lm", "c")


def _fast_plan(model, ctx, key):
    """The Plan for `key`'s options when they are valid and the fast path serves them, else None
    (invalid options raise on the full path, with its messages)."""
    (solver, redundancy, backend, _, restarts, _, seed, _, max_iter, _, time_limit, _, tol_position, _,
     tol_orientation, _, posture_weight, _, posture_iterations) = key
    if solver != "lm" or backend not in ("auto", "c") or redundancy != "rest":
        return None
    try:
        opts = _options(restarts, seed, max_iter, time_limit, tol_position, tol_orientation, posture_weight,
                        posture_iterations)
    except ValueError:
        return None
    restarts, opt, time_limit = opts
    return solver_plan(ctx, key, opt, restarts, seed, time_limit)


def _options(restarts, seed, max_iter, time_limit, tol_position, tol_orientation, posture_weight,
             posture_iterations) -> tuple[int, lm.LMOptions, float]:
    """(restarts, LMOptions, time_limit) validated, or ValueError naming the option."""
    restarts = positive_number("restarts", restarts, integer=True, allow_zero=True)
    max_iter = positive_number("max_iter", max_iter, integer=True)
    time_limit = positive_number("time_limit", time_limit)
    tol_position = positive_number("tol_position", tol_position)
    tol_orientation = positive_number("tol_orientation", tol_orientation)
    posture_weight = positive_number("posture_weight", posture_weight, allow_zero=True)
    posture_iterations = positive_number("posture_iterations", posture_iterations, integer=True, allow_zero=True)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer (numpy.random.default_rng's seeds), got {seed!r}")
    opt = lm.LMOptions(max_iter=max_iter, tol_position=tol_position, tol_orientation=tol_orientation,
                       posture_weight=posture_weight, posture_max_iter=posture_iterations)
    return restarts, opt, time_limit


def solve_ik_loop(model, target, q0, solver, orientation_weight, q_rest, redundancy, restarts, seed, max_iter,
                  time_limit, tol_position, tol_orientation, posture_weight, posture_iterations, backend,
                  t_start) -> IKResult:
    """solve_ik's Python restart loop around one C (or numpy, or IPOPT) call per start: serves every
    input (solve_ik's arguments in order, t_start its perf_counter start [s])."""
    robot = model.robot
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if redundancy not in ("rest", "q0"):
        raise ValueError(f"redundancy must be 'rest' or 'q0', got {redundancy!r}")
    tgt = as_target(target, orientation_weight)
    restarts, opt, time_limit = _options(restarts, seed, max_iter, time_limit, tol_position, tol_orientation,
                                         posture_weight, posture_iterations)
    ctx = context(model)
    notes = []
    deviation = getattr(tgt, "rotation_deviation", 0.0)
    if deviation > ORTHONORMAL_TOL:
        notes.append(f"target rotation re-orthonormalised (max |RᵀR − I| was {deviation:.1e}, as from a "
                     "truncated model)")
    q0, q_rest = _starts(robot, ctx, q0, q_rest, redundancy, notes)
    first = q0 if q0 is not None else q_rest

    kind = tgt.kind
    # A far target is solved in its direction (far.py: the rule every path shares); the error
    # reported is measured to the real target.
    target_p, clamped = solved_position(tgt.position, far_distance(ctx.ub))
    target_R = tgt.rotation if kind == KIND_POSE else np.eye(3)
    target_z = tgt.direction if kind == KIND_POINTING else np.zeros(3)
    weight = 0.0 if kind == KIND_POSITION else (tgt.orientation_weight or ctx.weight)
    problem = lm.Problem(ctx.lb, ctx.ub, ctx.A, ctx.b, q_rest, kind, target_p, target_R, target_z, weight)
    run, used = _runner(model, ctx, solver, backend, problem, opt)

    best_q, best, iterations, attempts, singular = _restart_loop(robot, ctx, run, first, restarts, seed,
                                                                 time_limit, kind, weight, notes)
    q = np.minimum(np.maximum(best_q, ctx.lb), ctx.ub)
    pe, oe = best.position_error, best.orientation_error
    if clamped and not math.isnan(pe):
        pe = true_position_error(model, q, tgt.position)
    return _result(model, q, pressures(ctx, robot, q), kind, best.status, pe, oe, iterations, attempts, singular,
                   notes, t_start, "ipopt" if solver == "ipopt" else "lm", used)


def _starts(robot, ctx, q0, q_rest, redundancy, notes: list[str]) -> tuple[np.ndarray | None, np.ndarray]:
    """(q0 checked and projected onto the limits, or None; q_rest [m]) from the redundancy rule;
    a note for a projected start is appended to `notes`."""
    n = robot.n_actuators
    if q0 is not None:
        q0 = finite_vector("q0", q0, n)
        q0, note = project_start(q0, ctx)
        if note:
            notes.append(note)
    if q_rest is not None:
        if redundancy == "q0":
            raise ValueError("give either q_rest or redundancy='q0', not both")
        q_rest = finite_vector("q_rest", q_rest, n)
    elif redundancy == "q0":
        if q0 is None:
            raise ValueError("redundancy='q0' needs q0")
        q_rest = q0
    else:
        q_rest = robot.rest_lengths
    return q0, q_rest


def _runner(model, ctx, solver, backend, problem, opt):
    """(run(q_start, deadline, weight) -> (q, lm.RunInfo), backend name): one start of the chosen
    solver and backend on `problem`."""
    if solver == "ipopt":
        def run(q_start, deadline, w):
            return solve_one_ipopt(model, replace(problem, weight=w), q_start, opt, deadline)
        return run, "casadi-ipopt"
    if backend == "c" and ctx.compiled is None:
        raise ValueError("backend='c' needs a C compiler and the model's compiled kernels")
    if ctx.compiled is not None and backend != "numpy":
        c = ctx.compiled
        c.set_options(opt, problem.q_rest)
        kind, target_p, target_R, target_z = problem.kind, problem.target_p, problem.target_R, problem.target_z

        def run(q_start, deadline, w):
            c.set_target(kind, target_p, target_R, target_z, w)
            q, info = c.solve(q_start)
            return q, lm.RunInfo(info.status, info.iterations, info.position_error,
                                 info.orientation_error, info.cost)
        return run, "c"
    fkj = ctx.fkj(model)

    def run(q_start, deadline, w):
        return lm.solve_one(fkj, replace(problem, weight=w) if w != problem.weight else problem, q_start, opt,
                            deadline)
    return run, "numpy"


def _restart_loop(robot, ctx, run, first, restarts, seed, time_limit, kind, weight, notes: list[str]):
    """(best q, its RunInfo, iterations, attempts, singular starts): `first`, then up to `restarts`
    random starts until one converges; the best is the lowest nominal-weight cost."""
    # The budget bounds the solve itself: a first call may have spent seconds compiling kernels.
    deadline = time.perf_counter() + time_limit
    rng = None
    best_q, best, iterations, attempts, singular = None, None, 0, 0, 0
    for k in range(restarts + 1):
        if k == 0:
            q_start = first
        else:
            if time.perf_counter() > deadline:
                notes.append(f"time limit {time_limit:g} s reached after {k} starts")
                break
            if rng is None:
                rng = np.random.default_rng(seed)
            q_start = ctx.lb + rng.random(robot.n_actuators) * (ctx.ub - ctx.lb)
            if not robot.standard_layout and k % 2:
                # a box sample projected onto the consistency rows lands near their middle or
                # on a corner; a random arc per section spreads the starts over the shapes
                # (every other start: the corners are where targets at the reach's edge start best)
                q_start = robot.random_arc_lengths(rng)
        q, info = run(q_start, deadline, weight * WEIGHT_SCHEDULE[k % len(WEIGHT_SCHEDULE)])
        info.cost = _nominal_cost(kind, info, weight)
        attempts = k + 1
        iterations += info.iterations
        if info.status == lm.SINGULAR_START:
            singular += 1
        if info.status in (lm.INFEASIBLE_LIMITS, lm.BAD_INPUT):
            return q, info, iterations, attempts, singular
        if best is None or (not math.isnan(info.cost) and (math.isnan(best.cost) or info.cost < best.cost)):
            best_q, best = q, info
        if info.status == lm.CONVERGED:
            return q, info, iterations, attempts, singular
    return best_q, best, iterations, attempts, singular


def _result(model, q, p, kind, code, pe, oe, iterations, attempts, singular, notes, t_start, solver, used) -> IKResult:
    """The IKResult of the best start (status `code`, errors pe [m] and oe [rad]), with the notes."""
    success = code == lm.CONVERGED
    if kind == KIND_POSITION:
        oe_out = None
    else:
        oe_out = float(oe)
    if success:
        status = f"converged: position error {pe:.2e} m"
        if oe_out is not None:
            status += f", orientation error {oe:.2e} rad"
    elif code == lm.INFEASIBLE_LIMITS:
        status = "failed: " + STATUS_TEXT[code]
    elif math.isnan(pe):
        status = (f"failed: {STATUS_TEXT[lm.SINGULAR_START]} for all {attempts} starts "
                  f"(model '{model.name}' has no Jacobian there, for example near straight)")
    else:
        status = (f"unreachable or not found: closest point {pe:.3g} m from the target"
                  + (f", orientation {oe:.3g} rad off" if oe_out is not None else "")
                  + f" after {attempts} start{'s' if attempts > 1 else ''} ({STATUS_TEXT[code]})")
    if singular and not math.isnan(pe):
        notes.append(f"model singular at {singular} start point(s) (near straight)")
    if notes:
        status += "; " + "; ".join(notes)
    return IKResult(q=q, pressures=p, success=success, position_error=float(pe),
                    orientation_error=oe_out, iterations=iterations, restarts=attempts - 1,
                    time_s=time.perf_counter() - t_start, status=status, solver=solver, backend=used)
