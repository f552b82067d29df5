"""The two small QPs of the IK step, in numpy (the fallback when no C compiler is present; the
compiled path solves the same problems with csrc/ccik_qp.c, or, without sum rows, with the
structured direct solve in csrc/ccik_ik.c). Both are strictly convex, so their solution is unique
and the implementations agree to rounding.

- `step_qp`: min ½ xᵀHx + gᵀx s.t. lo ≤ x ≤ hi, A x = c, with lo ≤ 0 ≤ hi and c ≈ 0:
  a primal active-set method started at x = 0.
- `project`: the nearest point (Euclidean) to x0 in {lb ≤ x ≤ ub, A x = b}. For A made of
  rows with equal coefficients on disjoint supports (the inextensible sums of a standard robot):
  per row, the solution is clip(x0 − τ, lb, ub) with τ the root of a monotone piecewise-linear
  function. For general rows (the consistency rows of sections with m > 3 actuators, routed
  tendons): x = clip(x0 − Aᵀν, lb, ub) with ν the maximiser of the concave dual, by Newton's
  method on its piecewise-linear gradient A x(ν) − b with backtracking.
"""

from __future__ import annotations

import numpy as np


def step_qp(H, g, lo, hi, A, c=None, max_iter: int | None = None) -> tuple[np.ndarray, bool]:
    """(x, solved) for A x = c (default 0). H symmetric positive definite (n, n); A (m, n) may
    have m = 0. c is a rounding-level correction (it restores A q = b exactly), so x = 0 is
    feasible up to it."""
    c = np.zeros(A.shape[0]) if c is None else c
    n = g.size
    x = np.zeros(n)
    state = np.zeros(n, dtype=int)  # −1 at lo, +1 at hi, 0 free
    fixed = lo >= hi
    state[fixed] = -1
    x[fixed] = lo[fixed]
    max_iter = 10 * n + 10 if max_iter is None else max_iter
    at_optimum = False
    nu = np.zeros(A.shape[0])
    for _ in range(max_iter):
        if not at_optimum:
            F = np.flatnonzero(state == 0)
            Wi = np.flatnonzero(state != 0)
            AF = A[:, F]
            rows = np.flatnonzero(np.any(AF != 0.0, axis=1))
            AF = AF[rows]
            m = rows.size
            K = np.zeros((F.size + m, F.size + m))
            K[: F.size, : F.size] = H[np.ix_(F, F)]
            K[: F.size, F.size:] = AF.T
            K[F.size:, : F.size] = AF
            rhs = np.concatenate([-g[F] - H[np.ix_(F, Wi)] @ x[Wi], c[rows] - A[rows][:, Wi] @ x[Wi]])
            try:
                sol = np.linalg.solve(K, rhs)
            except np.linalg.LinAlgError:
                sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
            target = x.copy()
            target[F] = sol[: F.size]
            nu = np.zeros(A.shape[0])
            nu[rows] = sol[F.size:]
            p = target - x
            alpha, block = 1.0, -1
            for i in F:
                if p[i] < 0.0 and x[i] + p[i] < lo[i]:
                    a = (lo[i] - x[i]) / p[i]
                    if a < alpha:
                        alpha, block = a, i
                elif p[i] > 0.0 and x[i] + p[i] > hi[i]:
                    a = (hi[i] - x[i]) / p[i]
                    if a < alpha:
                        alpha, block = a, i
            if block >= 0:
                x = x + alpha * p
                x[block] = lo[block] if p[block] < 0.0 else hi[block]
                state[block] = -1 if p[block] < 0.0 else 1
                continue
            x = target
            at_optimum = True
        grad = H @ x + g + A.T @ nu
        # KKT sign: at a lower bound grad_i ≥ 0, at an upper bound grad_i ≤ 0.
        viol = np.where(state == -1, -grad, np.where(state == 1, grad, 0.0))
        viol[fixed] = 0.0
        i = int(np.argmax(viol))
        if viol[i] <= 1e-13 * (1.0 + np.max(np.abs(g))):
            return x, True
        state[i] = 0
        at_optimum = False
    return x, False


def disjoint_sums(A) -> bool:
    """True when each row of A has equal coefficients and no two rows share a column."""
    A = np.asarray(A)
    if A.shape[0] == 0:
        return True
    nz = A != 0.0
    if np.any(nz.sum(axis=0) > 1):
        return False
    return all(np.all(row[r] == row[r][0]) for row, r in zip(A, nz) if r.any())


DUAL_MAX_ITER = 200  # Newton steps of the general projection (a handful in practice)


def _project_general(x0, lb, ub, A, b) -> np.ndarray | None:
    """Nearest point to x0 in {lb ≤ x ≤ ub, A x = b} for general rows A (see the module docstring);
    None when the dual does not converge (the set is empty, or as good as: off by > 1e-9 m)."""
    m = A.shape[0]
    nu = np.zeros(m)
    scale = 1.0 + float(np.max(np.abs(b), initial=0.0))

    def x_of(nu):
        return np.minimum(np.maximum(x0 - A.T @ nu, lb), ub)

    def dual(nu):
        x = x_of(nu)
        return 0.5 * float((x - x0) @ (x - x0)) + float(nu @ (A @ x - b))

    value = dual(nu)
    for _ in range(DUAL_MAX_ITER):
        y = x0 - A.T @ nu
        x = np.minimum(np.maximum(y, lb), ub)
        F = A @ x - b  # the dual's gradient
        if float(np.max(np.abs(F))) <= 1e-15 * scale:
            break
        free = (y > lb) & (y < ub)
        H = A[:, free] @ A[:, free].T  # minus the dual's Hessian (semismooth)
        d = np.linalg.lstsq(H + 1e-12 * np.trace(H) / m * np.eye(m) if H.any() else np.eye(m), F, rcond=None)[0]
        t, slope = 1.0, float(F @ d)
        while t > 1e-12:
            trial = dual(nu + t * d)
            if trial >= value + 1e-4 * t * slope:
                break
            t *= 0.5
        else:
            break
        nu, value = nu + t * d, trial
    x = x_of(nu)
    if float(np.max(np.abs(A @ x - b))) > 1e-9:
        return None
    return _repair_general(x, lb, ub, A, b)  # the dual's last rounding-level residual


def project(x0, lb, ub, A, b) -> np.ndarray | None:
    """Nearest point to x0 in {lb ≤ x ≤ ub, A x = b}; None if that set is empty."""
    if not disjoint_sums(A):
        if np.any(lb > ub):
            return None
        return _project_general(np.asarray(x0, dtype=float), lb, ub, A, b)
    x = np.clip(x0, lb, ub)
    for row, rhs in zip(A, b):
        S = np.flatnonzero(row)
        a = row[S[0]]
        if not np.all(row[S] == a):
            raise NotImplementedError("project: rows with unequal coefficients")
        t = rhs / a  # Σ x_S = t
        lo, hi, y = lb[S], ub[S], x0[S]
        if t < lo.sum() - 1e-15 * abs(t) or t > hi.sum() + 1e-15 * abs(t):
            return None
        f = lambda tau: np.clip(y - tau, lo, hi).sum() - t  # noqa: E731, non-increasing in τ
        taus = np.sort(np.concatenate([y - hi, y - lo]))
        vals = np.array([f(tau) for tau in taus])
        # vals is non-increasing: find the segment [taus[k], taus[k+1]] that brackets zero.
        k = int(np.searchsorted(-vals, 0.0, side="left"))
        if k == 0:
            tau = taus[0]
        elif k >= taus.size:
            tau = taus[-1]
        else:
            t0, t1, v0, v1 = taus[k - 1], taus[k], vals[k - 1], vals[k]
            tau = t0 if v0 == v1 else t0 + (t1 - t0) * v0 / (v0 - v1)
        x[S] = np.clip(y - tau, lo, hi)
    return x


def repair_equalities(q, lb, ub, A, b) -> np.ndarray:
    """Remove the rounding-level residual of A q = b left by clipping a step to the bounds: row by
    row, shift the row's variables that are strictly inside their bounds (exact in one pass for
    rows with disjoint supports, such as a standard robot's sums; mirrors csrc/ccik_ik.c). General
    rows (sections with m > 3 actuators, routed tendons): the minimum-norm shift of the free
    variables, repeated while it still reduces the residual."""
    if not disjoint_sums(A):
        return _repair_general(q, lb, ub, A, b)
    for k in range(A.shape[0]):
        a = A[k]
        res = float(a @ q) - b[k]
        if res == 0.0:
            continue
        free = (a != 0.0) & (q - lb > abs(res)) & (ub - q > abs(res))
        aa = float(a[free] @ a[free])
        if aa > 0.0:
            q[free] -= (res / aa) * a[free]
    return q


def _repair_general(q, lb, ub, A, b) -> np.ndarray:
    best = float(np.max(np.abs(A @ q - b), initial=0.0))
    for _ in range(4):
        if best == 0.0:
            break
        free = (q - lb > 10 * best) & (ub - q > 10 * best)
        if not free.any():
            break
        # variables within rounding of a bound go onto it: at a vertex the rows restricted to the
        # free variables can be dependent, and only exact bounds keep the system consistent
        trial = np.where(free, q, np.where(q - lb <= ub - q, lb, ub))
        res = A @ trial - b
        trial[free] -= np.linalg.lstsq(A[:, free], res, rcond=None)[0]
        err = float(np.max(np.abs(A @ trial - b)))
        if not err < best:
            break
        q, best = trial, err
    return q
