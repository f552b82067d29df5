"""The two small QPs of the IK step, in numpy (the fallback when no C compiler is present; the
compiled path solves the same problems with csrc/ccik_qp.c, or, without sum rows, with the
structured direct solve in csrc/ccik_ik.c). Both are strictly convex, so their solution is unique
and the implementations agree to rounding.

- `step_qp`: min ½ xᵀHx + gᵀx s.t. lo ≤ x ≤ hi, A x = c, with lo ≤ 0 ≤ hi and c ≈ 0:
  a primal active-set method started at x = 0.
- `project`: the nearest point (Euclidean) to x0 in {lb ≤ x ≤ ub, A x = b}, for A made of
  rows with equal coefficients on disjoint supports (Robot.sum_constraints): per row, the
  solution is clip(x0 − τ, lb, ub) with τ the root of a monotone piecewise-linear function.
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


def project(x0, lb, ub, A, b) -> np.ndarray | None:
    """Nearest point to x0 in {lb ≤ x ≤ ub, A x = b}; None if that set is empty."""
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
    rows with disjoint supports, such as Robot.sum_constraints). Mirrors csrc/ccik_ik.c."""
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
