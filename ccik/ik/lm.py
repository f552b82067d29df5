"""The default IK solver: Levenberg–Marquardt with exact Jacobians and a box + equality QP step.

One start, numpy implementation. csrc/ccik_ik.c runs the same algorithm in C (the fast path);
tests check that the two agree. The algorithm, for residual r(q) (see residual.py):

    minimise  ½‖r(q)‖² + ½ρ‖q − q_rest‖²   s.t.  lb ≤ q ≤ ub,  A q = b

- q0 is first projected onto the limits (the nearest feasible point).
- Step: dq = argmin ½‖r + J_r dq‖² + ½ρ‖q + dq − q_rest‖² + ½λ‖dq‖²  s.t. lb ≤ q + dq ≤ ub,
  A dq = b − A q (≈ 0; it removes rounding drift) — a strictly convex QP. Because the step stays inside the limits, every iterate does.
- λ: Nielsen's update on the gain ratio (actual / predicted decrease); rejected steps double ν.
- Redundancy: the small posture term ρ pulls the solution towards q_rest within the solution set
  (for ρ → 0 the step's null-space part is the projection of q_rest − q). When the step falls
  below `step_tol`, the posture term is switched off (ρ = 0) and a few Gauss–Newton-like steps
  remove its O(ρ) bias from the task error; the second time the step falls below `step_tol`,
  the solver stops.
- The posture term never costs accuracy (lexicographic): a run with it that does not converge is
  followed by a task-only run (ρ = 0) from the same start, and the better task cost wins.
- Iterations (one FK + Jacobian evaluation and one QP each) are bounded by `max_iter` per run
  (2·max_iter when the task-only run follows).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .qp import project, repair_equalities, step_qp
from .residual import residual

# Status codes (same values as csrc/ccik_ik.h).
CONVERGED, MAX_ITER, STALLED, SINGULAR_START, INFEASIBLE_LIMITS, QP_FAILED, BAD_INPUT, TIME_LIMIT = range(8)

ACCEPT_RATIO = 1e-4
LAMBDA_DOWN = 1.0 / 3.0
LAMBDA_MIN_REL = 1e-7
LAMBDA_MAX_REL = 1e16


@dataclass(frozen=True)
class LMOptions:
    """Parameters of one LM run (SI units)."""

    max_iter: int = 100
    tol_position: float = 1e-6       # m, success threshold
    tol_orientation: float = 1e-6    # rad
    posture_weight: float = 1e-2     # ρ, dimensionless (residual m, q m)
    step_tol: float = 1e-10          # m, ∞-norm of a step that counts as converged (polish phase)
    posture_tol: float = 1e-8        # m, the same for the posture phase
    polish_tol: float = 1e-3         # polish stops once both errors are below this × tol
    posture_max_iter: int = 15       # the posture phase ends after this many iterations at most
    lambda0: float = 1e-3            # initial λ relative to max diag(J_rᵀJ_r)


@dataclass
class Problem:
    """Everything one solve needs, as plain arrays (SI)."""

    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray          # (m_eq, n)
    b: np.ndarray          # (m_eq,)
    q_rest: np.ndarray
    kind: int
    target_p: np.ndarray
    target_R: np.ndarray   # (3, 3), identity unless a pose target
    target_z: np.ndarray   # (3,), unused unless a pointing target
    weight: float


@dataclass
class RunInfo:
    status: int
    iterations: int
    position_error: float
    orientation_error: float
    cost: float


def solve_one(fkj, pb: Problem, q0: np.ndarray, opt: LMOptions, deadline: float = math.inf, trace=None):
    """One LM run from q0. fkj(q) → (T (4,4), J (6,n)) or None where the model is singular.
    Returns (q, RunInfo); q is always within the limits (q0's projection if nothing better).

    Lexicographic: the posture term only chooses among solutions. When the run with the posture
    phase does not converge, a task-only run (ρ = 0) from the same start follows and the run with
    the smaller task cost is returned (a converged one first): a start that the task-only solver
    solves is solved with the posture term too."""
    q, info = _run(fkj, pb, q0, opt, opt.posture_weight, deadline, trace)
    if opt.posture_weight > 0 and info.status in (MAX_ITER, STALLED, QP_FAILED):
        q2, info2 = _run(fkj, pb, q0, opt, 0.0, deadline, trace)
        info2.iterations += info.iterations
        if info2.status == CONVERGED or info2.cost < info.cost:
            return q2, info2
        info.iterations = info2.iterations
    return q, info


def _run(fkj, pb: Problem, q0: np.ndarray, opt: LMOptions, rho: float, deadline: float, trace):
    q = project(q0, pb.lb, pb.ub, pb.A, pb.b)
    if q is None:
        return np.clip(q0, pb.lb, pb.ub), RunInfo(INFEASIBLE_LIMITS, 0, math.nan, math.nan, math.nan)
    q = repair_equalities(q, pb.lb, pb.ub, pb.A, pb.b)
    out = fkj(q)
    if out is None:
        return q, RunInfo(SINGULAR_START, 0, math.nan, math.nan, math.nan)
    T, J = out
    args = (pb.kind, pb.target_p, pb.target_R, pb.target_z, pb.weight)
    r, Jr, pe, oe = residual(*args, T, J)
    phase = 0 if rho > 0 else 1
    if phase == 1:
        rho = 0.0
    dr = q - pb.q_rest
    cost = 0.5 * float(r @ r) + 0.5 * rho * float(dr @ dr)
    JtJ = Jr.T @ Jr
    scale = max(float(np.max(np.diag(JtJ))), 1e-12)
    lam, nu = opt.lambda0 * scale, 2.0
    lam_min, lam_max = LAMBDA_MIN_REL * scale, LAMBDA_MAX_REL * scale
    n = q.size
    eye = np.eye(n)
    status, it = MAX_ITER, 0
    while it < opt.max_iter:
        if time.perf_counter() > deadline:
            status = TIME_LIMIT
            break
        it += 1
        H = JtJ + (lam + rho) * eye
        g = Jr.T @ r + rho * dr
        dq, ok = step_qp(H, g, pb.lb - q, pb.ub - q, pb.A, pb.b - pb.A @ q)
        if not ok:
            status = QP_FAILED
            break
        if float(np.max(np.abs(dq))) <= (opt.posture_tol if phase == 0 else opt.step_tol) or (
                phase == 0 and it > opt.posture_max_iter):
            if phase == 0:
                phase, rho = 1, 0.0
                cost = 0.5 * float(r @ r)
                continue
            status = STALLED
            break
        Jdq = Jr @ dq
        pred = -(float(g @ dq) + 0.5 * float(Jdq @ Jdq) + 0.5 * rho * float(dq @ dq))
        q_new = repair_equalities(np.minimum(np.maximum(q + dq, pb.lb), pb.ub), pb.lb, pb.ub, pb.A, pb.b)
        out = fkj(q_new)
        accepted = False
        ratio = math.nan
        if out is not None:
            T_new, J_new = out
            r_new, Jr_new, pe_new, oe_new = residual(*args, T_new, J_new)
            dr_new = q_new - pb.q_rest
            cost_new = 0.5 * float(r_new @ r_new) + 0.5 * rho * float(dr_new @ dr_new)
            if pred > 0.0:
                ratio = (cost - cost_new) / pred
                if ratio > ACCEPT_RATIO:
                    accepted = True
                    q, r, Jr, pe, oe, dr, cost = q_new, r_new, Jr_new, pe_new, oe_new, dr_new, cost_new
                    JtJ = Jr.T @ Jr
                    lam *= max(LAMBDA_DOWN, 1.0 - (2.0 * ratio - 1.0) ** 3)
                    lam = max(lam, lam_min)
                    nu = 2.0
                    if phase == 1 and pe <= opt.polish_tol * opt.tol_position and not (
                            oe > opt.polish_tol * opt.tol_orientation):
                        status = CONVERGED
                        break
        if trace is not None:
            trace.append((it, phase, lam, ratio, pe, float(np.max(np.abs(dq))), accepted))
        if not accepted:
            lam *= nu
            nu *= 2.0
            if lam > lam_max:
                status = STALLED
                break
    ok = pe <= opt.tol_position and (math.isnan(oe) or oe <= opt.tol_orientation)
    if ok:
        status = CONVERGED
    return q, RunInfo(status, it, pe, oe, 0.5 * float(r @ r))
