"""Reference solver: the same problem through CasADi `nlpsol` with IPOPT.

    minimise ½|r(q)|² + ½ρ|q − q_rest|²  s.t.  lb ≤ q ≤ ub,  A q = b

with r as in residual.py except the pose's orientation rows, which are (w/√2)·vec(R − R*):
smooth everywhere, zero only at θ = 0, and equal to w·θ to first order. Then, started at that
point, the exact problem: minimise ½|q − q_rest|² s.t. task = 0, limits (the nearest solution
to the rest posture, locally) for redundant tasks, kept when IPOPT reports success; else a
second least-squares solve with ρ = 0. Each answer is moved onto the box and the sum
constraints (IPOPT meets equalities only at convergence), and a start where the model is
singular is reported as such, as with the LM solver. Slow (milliseconds); for general
constraints and for checking the default solver.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import replace

import casadi as ca
import numpy as np

from . import lm
from .context import context
from .residual import angle_between, log_so3
from .targets import KIND_POINTING, KIND_POSE

_cache: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # model → {key: solvers}


def _solver(model, pb: lm.Problem, max_iter: int):
    key = (pb.kind, pb.A.shape[0], max_iter)
    per_model = _cache.setdefault(model, {})
    if key in per_model:
        return per_model[key]
    n = pb.lb.size
    q = ca.MX.sym("q", n)
    par = ca.MX.sym("par", 3 + 9 + 3 + 1 + n + 1)  # p*, R* (row-major), z*, w, q_rest, ρ
    normals = ca.MX.sym("normals", 6)  # u, v: two unit vectors normal to z* (pointing targets)
    T = model.symbolic.fk(q, model.geometry)
    p, R = T[:3, 3], T[:3, :3]
    pt, Rt, zt, w, qr, rho = par[0:3], ca.reshape(par[3:12], 3, 3).T, par[12:15], par[15], par[16:16 + n], par[16 + n]
    res = [p - pt]
    if pb.kind == KIND_POSE:
        # |R − R*|_F² = 4(1 − cos θ): smooth, and zero only at θ = 0 (unlike sin θ).
        res.append(w / math.sqrt(2.0) * ca.vec(R - Rt))
    elif pb.kind == KIND_POINTING:
        res.append(w * (R[:, 2] - zt))
    r = ca.vertcat(*res)
    f = 0.5 * ca.dot(r, r) + 0.5 * rho * ca.dot(q - qr, q - qr)
    # Task as independent equality rows (for the exact nearest-to-rest solve): position; pose:
    # the skew part of R·R*ᵀ (sin θ·axis); pointing: z against two directions normal to z*.
    task = [p - pt]
    if pb.kind == KIND_POSE:
        Re = R @ Rt.T
        task.append(0.5 * ca.vertcat(Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]))
    elif pb.kind == KIND_POINTING:
        u, v = normals[0:3], normals[3:6]
        task += [ca.dot(u, R[:, 2]), ca.dot(v, R[:, 2])]
    task = ca.vertcat(*task)
    lin = [ca.mtimes(ca.DM(pb.A), q)] if pb.A.shape[0] else []
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-14, "ipopt.acceptable_tol": 1e-12, "ipopt.bound_relax_factor": 0.0,
            "ipopt.honor_original_bounds": "yes"}
    par_full = ca.vertcat(par, normals)
    nlp = {"x": q, "p": par_full, "f": f}
    if lin:
        nlp["g"] = lin[0]
    least_squares = ca.nlpsol("ccik_ik_ipopt_ls", "ipopt", nlp, opts)
    nearest = None
    if int(task.numel()) + pb.A.shape[0] < n:  # a redundant task: the nearest solution is a question
        nearest = ca.nlpsol("ccik_ik_ipopt_nearest", "ipopt",
                            {"x": q, "p": par_full, "f": 0.5 * ca.dot(q - qr, q - qr), "g": ca.vertcat(task, *lin)},
                            opts)
    per_model[key] = (least_squares, nearest, int(task.numel()))
    return per_model[key]


def _feasible(x, previous: np.ndarray, pb: lm.Problem) -> np.ndarray:
    """IPOPT's answer moved onto {lb ≤ q ≤ ub, A q = b}: the nearest such point. IPOPT keeps
    the bounds at every iterate but meets the equalities only at convergence, so a run that
    stops early (iteration limit, NaN of a singular model such as Jones's or Walker–Frazelle's
    near straight) can return q off an inextensible section's sum; clipping alone would keep
    that. Non-finite answers keep `previous` (a feasible point)."""
    x = np.array(x, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        return previous
    q = lm.project(x, pb.lb, pb.ub, pb.A, pb.b)
    return previous if q is None else lm.repair_equalities(q, pb.lb, pb.ub, pb.A, pb.b)


def solve_one_ipopt(model, pb: lm.Problem, q0, opt: lm.LMOptions, deadline: float = math.inf):
    """One IPOPT run (posture solve, then ρ = 0 polish); same return convention as lm.solve_one,
    and lexicographic like it: when the run with the posture term does not converge, a task-only
    run (ρ = 0) from the same start follows, and the smaller task cost wins."""
    q, info = _run_ipopt(model, pb, q0, opt, deadline)
    if opt.posture_weight > 0 and info.status == lm.STALLED and time.perf_counter() < deadline:
        q2, info2 = _run_ipopt(model, pb, q0, replace(opt, posture_weight=0.0), deadline)
        info2.iterations += info.iterations
        if info2.status == lm.CONVERGED or info2.cost < info.cost:
            return q2, info2
        info.iterations = info2.iterations
    return q, info


def _run_ipopt(model, pb: lm.Problem, q0, opt: lm.LMOptions, deadline: float):
    least_squares, nearest, m_task = _solver(model, pb, opt.max_iter)
    qs = lm.project(q0, pb.lb, pb.ub, pb.A, pb.b)
    if qs is None:
        return np.clip(q0, pb.lb, pb.ub), lm.RunInfo(lm.INFEASIBLE_LIMITS, 0, math.nan, math.nan, math.nan)
    qs = lm.repair_equalities(qs, pb.lb, pb.ub, pb.A, pb.b)
    if context(model).fkj(model)(qs) is None:  # NaN gradient at the start: IPOPT cannot begin
        return qs, lm.RunInfo(lm.SINGULAR_START, 0, math.nan, math.nan, math.nan)
    z = pb.target_z
    u = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= max(np.linalg.norm(u), 1e-300)
    v = np.cross(z, u)
    par = np.concatenate([pb.target_p, pb.target_R.ravel(), z, [pb.weight], pb.q_rest, [opt.posture_weight], u, v])
    kw = {"lbx": pb.lb, "ubx": pb.ub}
    if pb.A.shape[0]:
        kw.update(lbg=pb.b, ubg=pb.b)
    # 1: least squares with the posture term (always well posed, also for unreachable targets).
    sol = least_squares(x0=qs, p=par, **kw)
    iterations = int(least_squares.stats().get("iter_count", 0))
    q = _feasible(sol["x"], qs, pb)
    # 2: the exact nearest-to-q_rest solution (task as equalities), started there, for a
    # redundant task; kept only if it solved (an unreachable target has no feasible point).
    # Otherwise 2': least squares without the posture term, which removes its bias.
    done = False
    n = pb.lb.size
    if opt.posture_weight > 0 and nearest is not None and time.perf_counter() < deadline:
        g0 = np.zeros(m_task)
        kw2 = {"lbx": pb.lb, "ubx": pb.ub, "lbg": np.concatenate([g0, pb.b]), "ubg": np.concatenate([g0, pb.b])}
        sol2 = nearest(x0=q, p=par, **kw2)
        iterations += int(nearest.stats().get("iter_count", 0))
        if nearest.stats().get("success", False):
            q = _feasible(sol2["x"], q, pb)
            done = True
    if not done and opt.posture_weight > 0 and time.perf_counter() < deadline:
        par[16 + n] = 0.0
        sol = least_squares(x0=q, p=par, **kw)
        iterations += int(least_squares.stats().get("iter_count", 0))
        q = _feasible(sol["x"], q, pb)
    try:
        T = model.fk(q)
    except Exception:
        return q, lm.RunInfo(lm.SINGULAR_START, iterations, math.nan, math.nan, math.nan)
    pe = float(np.linalg.norm(T[:3, 3] - pb.target_p))
    oe = math.nan
    if pb.kind == KIND_POSE:
        oe = log_so3(T[:3, :3] @ pb.target_R.T)[1]
    elif pb.kind == KIND_POINTING:
        oe = angle_between(T[:3, 2], pb.target_z)
    ok = pe <= opt.tol_position and not (oe > opt.tol_orientation)
    cost = 0.5 * pe * pe + (0.0 if math.isnan(oe) else 0.5 * (pb.weight * oe) ** 2)
    return q, lm.RunInfo(lm.CONVERGED if ok else lm.STALLED, iterations, pe, oe, cost)
