"""Bounded Levenberg–Marquardt on an exact Jacobian, with an optional robust loss.

The residuals come in groups (one group per sample: the 3 coordinates of its tip error), and a
robust loss acts on each group's Euclidean norm, so an outlying sample is down-weighted as a
whole rather than per coordinate. Rows after the groups (a prior) use the plain squared loss.
The robust loss is minimised by iteratively reweighted LM steps whose acceptance test uses the
true robust cost. Bounds are kept by projecting each step onto the box.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

LOSSES = ("linear", "huber", "soft_l1")


def robust_rho(squared_norms: np.ndarray, loss: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(ρ(z), ρ'(z)) for z = ‖r_i‖² per group; ρ(z) = z for the linear loss."""
    z = squared_norms
    if loss == "linear":
        return z, np.ones_like(z)
    c2 = scale * scale
    if loss == "huber":
        e = np.sqrt(z)
        inside = e <= scale
        rho = np.where(inside, z, 2.0 * scale * e - c2)
        drho = np.where(inside, 1.0, scale / np.maximum(e, 1e-300))
        return rho, drho
    if loss == "soft_l1":
        t = np.sqrt(1.0 + z / c2)
        return 2.0 * c2 * (t - 1.0), 1.0 / t
    raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")


@dataclass
class SolverResult:
    x: np.ndarray
    cost: float  # ½ Σ ρ(‖r_i‖²) + ½‖prior rows‖²
    iterations: int
    evaluations: int
    converged: bool
    status: str  # "converged", "max_iterations", "time_limit", "not_finite"
    message: str


def levenberg_marquardt(
    fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    group_size: int,
    n_groups: int,
    loss: str = "linear",
    loss_scale: float = 1.0,
    max_iterations: int = 100,
    time_limit: float = 60.0,
    xtol: float = 1e-10,
    ftol: float = 1e-12,
    gtol: float = 1e-10,
    progress: Callable[[int, float], None] | None = None,
) -> SolverResult:
    """Minimise the (robust) sum of squares of fun(x) = (r (m,), J (m, p)) within [lower, upper].

    The first group_size·n_groups rows of r form n_groups groups. x is best scaled so that its
    entries are of order one; the damping uses Marquardt's diagonal, so it is scale-invariant.
    """
    t0 = time.perf_counter()
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    m_groups = group_size * n_groups

    def cost_of(r):
        z = (r[:m_groups].reshape(n_groups, group_size) ** 2).sum(axis=1)
        rho, drho = robust_rho(z, loss, loss_scale)
        return 0.5 * (rho.sum() + r[m_groups:] @ r[m_groups:]), drho

    r, J = fun(x)
    evaluations = 1
    if not (np.isfinite(r).all() and np.isfinite(J).all()):
        return SolverResult(x, np.inf, 0, evaluations, False, "not_finite",
                            "the residual or its Jacobian is not finite at the initial parameters")
    cost, drho = cost_of(r)
    lam, nu = 1e-3, 2.0
    status, message = "max_iterations", f"not converged in {max_iterations} iterations"
    it = 0
    for it in range(1, max_iterations + 1):
        w = np.concatenate([np.repeat(drho, group_size), np.ones(r.size - m_groups)])
        Jw = J * w[:, None]
        H = J.T @ Jw
        g = Jw.T @ r
        # Projected gradient: components pushing out of an active bound do not count.
        free = ~(((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)))
        if np.max(np.abs(g[free]), initial=0.0) <= gtol * max(1.0, cost):
            status, message = "converged", "gradient below tolerance"
            break
        D = np.maximum(np.diag(H), 1e-12 * max(np.max(np.diag(H)), 1e-300))
        Hf, gf, Df = H[np.ix_(free, free)], g[free], D[free]  # active bounds stay put this step
        accepted = False
        while not accepted:
            step = np.zeros_like(x)
            try:
                step[free] = -np.linalg.solve(Hf + lam * np.diag(Df), gf)
            except np.linalg.LinAlgError:
                lam *= nu
                nu *= 2
                continue
            x_new = np.clip(x + step, lower, upper)
            step = x_new - x
            predicted = -(g @ step + 0.5 * step @ H @ step)
            r_new, J_new = fun(x_new)
            evaluations += 1
            ok = np.isfinite(r_new).all() and np.isfinite(J_new).all()
            cost_new, drho_new = cost_of(r_new) if ok else (np.inf, None)
            small = np.linalg.norm(step) <= xtol * (np.linalg.norm(x) + xtol)
            if ok and cost_new <= cost:
                rho = (cost - cost_new) / predicted if predicted > 0 else 0.0
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3) if rho > 0 else 1.0
                nu = 2.0
                reduction = cost - cost_new
                x, r, J, cost, drho = x_new, r_new, J_new, cost_new, drho_new
                accepted = True
                if small or reduction <= ftol * max(cost, 1e-300):
                    status, message = "converged", "step or cost reduction below tolerance"
            else:
                lam *= nu
                nu *= 2.0
                if small or lam > 1e16:
                    status, message = "converged", "no further decrease possible (step below tolerance)"
                    break
            if time.perf_counter() - t0 > time_limit:
                status, message = "time_limit", f"time limit of {time_limit:g} s reached"
                break
        if progress is not None:
            progress(it, cost)
        if status != "max_iterations":
            break
    return SolverResult(x, float(cost), it, evaluations, status == "converged", status, message)
