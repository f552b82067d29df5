"""The controller's hot path: formulation.build_qp and OSQPWorkspace.load fused into one pass.

`build_qp` is the reference statement of the QP (used by `ResolvedRateController.qp`, the qpsolvers
backends and the ports); `OSQPWorkspace.load` scales it for OSQP. Together they allocate ~15 small
arrays per step, and from Python each numpy call costs ~0.4 µs whatever its size, which is more
than the arithmetic. A *loader* writes the same scaled OSQP data straight into the workspace's
preallocated buffers instead, for controllers without user rows (the common case; with rows the
controller uses build_qp + load):

- `CompiledOSQPLoader`: one C call (C_SOURCE, compiled once like the model kernels), ~1.5 µs
  with its input copies; static limits only (all bundled robots);
- `FusedOSQPLoader`: the same in ~10 numpy calls (~9 µs); without a compiler or with
  dynamic (nonlinear pressure-rate) limits.
`make_loader` picks one. tests/test_control.py checks both against load(build_qp(...)).

Scaled data (s: the per-actuator variable scale, u = δq / s; see ccik.control.qp). With
σ = √(λ + μ), κ = μ / σ and the task rows Js = diag(√w)·J_t·diag(s) (3×n or 6×n):
    A = [Js          a       ]     a = √w∘(−dt·v*)  (3 or 6)
        [σ·diag(s)   κ·(q − q_rest)]
    Mᵀ A = [Mᵀ M | Mᵀ a_col] = [(s sᵀ)∘H | s∘g]    (M = A[:, :n]: ONE matrix product)
since Mᵀ M = Jsᵀ Js + (λ + μ)·diag(s²) and Mᵀ a_col = Jsᵀ a + σκ·s∘(q − q_rest).
Then [P_u | g_u] = c·(triu in CSC order, s∘g) by one take and one multiply, c = 1 / max diag
(as in OSQPWorkspace.load); l, u = box / s and the sum targets t (box = LimitSet.delta_bounds).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from ..compiled import load_c_library
from .formulation import Weights
from .limits import LimitSet
from .qp import OSQPWorkspace
from .reference import Reference, orientation_error


def _load_sum_targets(loader, q: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Write the sum rows' targets t (S·δq = t) into the workspace's bounds; returns t."""
    if not loader._has_sums:
        return loader.limits.b
    t = loader.limits.sum_targets(q, box)
    loader._t_lo[:] = t
    loader._t_hi[:] = t
    return t


class FusedOSQPLoader:
    """Loads one controller step's QP into an OSQPWorkspace without building a formulation.QP.

    Every array is allocated here once; `load` only writes into them (out= ufuncs)."""

    def __init__(self, workspace: OSQPWorkspace, weights: Weights, limits: LimitSet, dt: float):
        if workspace.m_rows:
            raise ValueError("the fused OSQP path does not handle user rows; use build_qp + load")
        n = workspace.n
        s = workspace.s
        self.ws, self.limits, self.n = workspace, limits, n
        sp, so = math.sqrt(weights.position_weight), math.sqrt(weights.orientation_weight)
        sigma = math.sqrt(weights.damping + weights.rest_weight)
        self._kappa = weights.rest_weight / sigma if sigma > 0 else 0.0
        self._q_rest = weights.q_rest
        # Per task size m (3: position, 6: pose): the row weights √w·s, the stacked matrix A with
        # its constant block σ·diag(s), and the views written each step.
        self._blocks = {}
        for m, rw in ((3, [sp] * 3), (6, [sp] * 3 + [so] * 3)):
            A = np.zeros((m + n, n + 1))
            A[m:, :n] = np.diag(sigma * s)
            self._blocks[m] = (np.outer(rw, s), A, A[:m, :n], A[:, :n].T, A[:, n], A[m:, n])
        self._a, self._ao = -dt * sp, -dt * so  # √w·(−dt): times (v_ff + K·e) gives a
        self._kp, self._ko = weights.gain, weights.orientation_gain
        self._R = np.empty((n, n + 1))  # Mᵀ A = [(s sᵀ)∘H | s∘g]
        R = self._R.reshape(-1)
        self._Rdiag = R[:: n + 2][:n]
        self._R_flat = R
        # take() indices into R for the cost buffer [P_u, anchor | g_u, anchor] (anchors reset below)
        row, col = np.divmod(workspace._flat, n)
        self._idx = np.concatenate([row * (n + 1) + col, [0], np.arange(n) * (n + 1) + n, [0]])
        self._cost, nnz = workspace._cost, workspace.nnz
        self._anchor_P, self._anchor_g = nnz, nnz + 1 + n
        self._has_sums = workspace.k > 0
        self._t_lo = workspace._lu[0, n + 1:n + 1 + workspace.k]
        self._t_hi = workspace._lu[1, n + 1:n + 1 + workspace.k]

    def load(self, q: np.ndarray, T: np.ndarray, J: np.ndarray, reference: Reference):
        """Write the QP at q into the workspace. T: tip pose for the error (4, 4), J: (6, n).

        Returns (box, t, error): the δq box [m] (LimitSet.delta_bounds' buffer, valid until its
        next call), the sum targets t, and the task error e (formulation.task_error)."""
        ws = self.ws
        ep = reference.position - T[:3, 3]
        e0, e1, e2 = ep.tolist()
        v0, v1, v2 = reference.velocity.tolist()
        if reference.orientation is None:
            rw, A, Js, MT, a, low = self._blocks[3]
            np.multiply(J[:3], rw, out=Js)
            error = ep
        else:
            rw, A, Js, MT, a, low = self._blocks[6]
            np.multiply(J, rw, out=Js)
            eo = orientation_error(reference.orientation, T[:3, :3])
            o0, o1, o2 = eo.tolist()
            w0, w1, w2 = reference.angular_velocity.tolist()
            ao, ko = self._ao, self._ko
            a[3] = ao * (w0 + ko * o0)
            a[4] = ao * (w1 + ko * o1)
            a[5] = ao * (w2 + ko * o2)
            error = np.array((e0, e1, e2, o0, o1, o2))
        ap, kp = self._a, self._kp
        a[0] = ap * (v0 + kp * e0)
        a[1] = ap * (v1 + kp * e1)
        a[2] = ap * (v2 + kp * e2)
        if self._kappa:  # rest_weight μ = 0 leaves this column 0
            np.subtract(q, self._q_rest, out=low)
            np.multiply(low, self._kappa, out=low)
        np.dot(MT, A, out=self._R)  # np.dot: less dispatch than matmul for tiny operands
        c = 1.0 / max(self._Rdiag.tolist())  # a Python max of n floats beats ndarray.max here
        cost = self._cost
        self._R_flat.take(self._idx, out=cost)
        np.multiply(cost, c, out=cost)
        cost[self._anchor_P] = 1.0  # the anchor's cost ½z² + z stays unnormalised (qp module)
        cost[self._anchor_g] = 1.0
        # Constraints: the box (already the intersection of every limit), then the sums.
        box = self.limits.delta_bounds(q)
        np.multiply(box, ws.inv_s, out=ws._box)
        t = _load_sum_targets(self, q, box)
        if ws._clip:
            ws.clip_infinite()
        return box, t, error


# --- the same loader in C ----------------------------------------------------------------------
# One function over fixed buffers (a struct of pointers built once): ~1.5 µs from Python with the
# input copies, against ~9 µs for the numpy loader above, whose arithmetic it repeats line by line
# (same formulas, same order of the scaled data). Used when a C compiler is available
# (ccik.compiled, as for the model kernels) and the limits are static; otherwise FusedOSQPLoader.
C_SOURCE = r"""
#include <math.h>

typedef struct {
    int n, nnz, clip;
    const int *pi, *pj;          /* CSC order of triu(P_u): row, column of each entry */
    const double *q, *T, *J;     /* inputs: lengths (n), tip pose (4x4 row-major), J (6 x n) */
    const double *ref;           /* p_ref, v_ff, e_o, w_ff (3 each) */
    const double *rw;            /* sqrt(w) * s, (6 x n) */
    const double *prm;           /* sigma*s, q_rest, pos_lo, pos_hi, r_lo, r_hi, inv_s (n each), then
                                    a, a_o, K_p, K_o, kappa, then s (n) */
    double *cost, *l, *u, *box, *err, *Js, *H, *g;
    const double *x, *y;         /* refine: OSQP's primal and dual solution (copied in) */
    double *v, *W, *w, *dq;      /* refine: work (n), (n x n), (n); output dq [m] */
    int *act;                    /* refine: -1 lower bound active, 1 upper, 0 free */
} ccik_rr;

void ccik_rr_load(const ccik_rr *d, int m)
{
    const int n = d->n;
    const double *ss = d->prm, *qr = d->prm + n, *plo = d->prm + 2 * n, *phi = d->prm + 3 * n;
    const double *rlo = d->prm + 4 * n, *rhi = d->prm + 5 * n, *is = d->prm + 6 * n;
    const double *sc = d->prm + 7 * n;
    const double ap = sc[0], ao = sc[1], kp = sc[2], ko = sc[3], kappa = sc[4];
    double a[6], hmax = 0.0;
    int i, j, r, k;
    for (i = 0; i < 3; i++) {          /* e = p_ref - p; a = sqrt(w) (-dt) (v_ff + K e) */
        d->err[i] = d->ref[i] - d->T[4 * i + 3];
        a[i] = ap * (d->ref[3 + i] + kp * d->err[i]);
    }
    for (i = 0; i < 3 && m == 6; i++) {
        d->err[3 + i] = d->ref[6 + i];
        a[3 + i] = ao * (d->ref[9 + i] + ko * d->err[3 + i]);
    }
    for (r = 0; r < m; r++)            /* Js = diag(sqrt w) J_t diag(s) */
        for (j = 0; j < n; j++) d->Js[r * n + j] = d->J[r * n + j] * d->rw[r * n + j];
    for (j = 0; j < n; j++) {          /* (s s^T) o H (upper part) and s o g */
        double gj = ss[j] * kappa * (d->q[j] - qr[j]);
        for (r = 0; r < m; r++) gj += d->Js[r * n + j] * a[r];
        d->g[j] = gj;
        for (i = 0; i <= j; i++) {
            double h = (i == j) ? ss[j] * ss[j] : 0.0;
            for (r = 0; r < m; r++) h += d->Js[r * n + i] * d->Js[r * n + j];
            d->H[i * n + j] = h;
        }
        if (d->H[j * n + j] > hmax) hmax = d->H[j * n + j];
    }
    const double c = 1.0 / hmax;
    for (k = 0; k < d->nnz; k++) d->cost[k] = c * d->H[d->pi[k] * n + d->pj[k]];
    d->cost[d->nnz] = 1.0;             /* the anchor (ccik.control.qp) */
    for (j = 0; j < n; j++) d->cost[d->nnz + 1 + j] = c * d->g[j];
    d->cost[d->nnz + 1 + n] = 1.0;
    for (j = 0; j < n; j++) {          /* box = clip(pos - q, r_lo, r_hi); l, u = box / s */
        double lo = plo[j] - d->q[j], hi = phi[j] - d->q[j];
        lo = lo > rlo[j] ? lo : rlo[j];  lo = lo < rhi[j] ? lo : rhi[j];
        hi = hi > rlo[j] ? hi : rlo[j];  hi = hi < rhi[j] ? hi : rhi[j];
        d->box[j] = lo; d->box[n + j] = hi;
        lo *= is[j]; hi *= is[j];
        if (d->clip) {
            lo = lo > -1e30 ? lo : -1e30;  hi = hi < 1e30 ? hi : 1e30;
        }
        d->l[j] = lo; d->u[j] = hi;
    }
}

/* Exact solution of the box-only QP (after ccik_rr_load): min 1/2 v'Hv + g'v, l <= v <= u in the
   scaled variables, by a primal active-set method started from OSQP's solution: the working set
   from OSQP's polishing rule (lower if x - l < -y, upper if u - x < y), the start point x clipped
   to the box and moved onto the working bounds. Each round solves the equality-constrained QP
   over the free variables exactly (Cholesky) and steps towards it as far as the box allows
   (adding the blocking bound); at a full step, the active bound with the most negative
   multiplier is released, or, if none is below -1e-10 of the gradient's scale, the KKT
   conditions hold: dq = v * s, and the number of rounds is returned. After max_rounds: 0 (keep
   OSQP's iterate). */
int ccik_rr_refine(const ccik_rr *d, int max_rounds)
{
    const int n = d->n;
    const double *H = d->H, *g = d->g, *l = d->l, *u = d->u, *s = d->prm + 7 * n + 5;
    double *v = d->v, *W = d->W, *w = d->w;
    int *act = d->act, i, j, k, it, F[64];
    if (n > 64) return 0;
    for (i = 0; i < n; i++)            /* a failed OSQP solve is not refined */
        if (!isfinite(d->x[i]) || !isfinite(d->y[i])) return 0;
#define HH(i, j) ((i) <= (j) ? H[(i) * n + (j)] : H[(j) * n + (i)])
    for (i = 0; i < n; i++) {
        act[i] = (d->x[i] - l[i] < -d->y[i]) ? -1 : (u[i] - d->x[i] < d->y[i]) ? 1 : 0;
        v[i] = act[i] < 0 ? l[i] : act[i] > 0 ? u[i] : (d->x[i] < l[i] ? l[i] : d->x[i] > u[i] ? u[i] : d->x[i]);
    }
    for (it = 0; it < max_rounds; it++) {
        int nf = 0;
        for (i = 0; i < n; i++) if (!act[i]) F[nf++] = i;
        for (k = 0; k < nf; k++) {     /* W = H_FF, w = -g_F - H_FA v_A */
            double r = -g[F[k]];
            for (j = 0; j < n; j++) if (act[j]) r -= HH(F[k], j) * v[j];
            w[k] = r;
            for (j = 0; j <= k; j++) W[k * n + j] = HH(F[k], F[j]);
        }
        for (k = 0; k < nf; k++) {     /* Cholesky W = L L' (lower part), then two solves */
            double t = W[k * n + k];
            for (j = 0; j < k; j++) t -= W[k * n + j] * W[k * n + j];
            if (!(t > 0.0)) return 0;
            W[k * n + k] = sqrt(t);
            for (i = k + 1; i < nf; i++) {
                double r = W[i * n + k];
                for (j = 0; j < k; j++) r -= W[i * n + j] * W[k * n + j];
                W[i * n + k] = r / W[k * n + k];
            }
        }
        for (k = 0; k < nf; k++) {
            double r = w[k];
            for (j = 0; j < k; j++) r -= W[k * n + j] * w[j];
            w[k] = r / W[k * n + k];
        }
        for (k = nf - 1; k >= 0; k--) {
            double r = w[k];
            for (j = k + 1; j < nf; j++) r -= W[j * n + k] * w[j];
            w[k] = r / W[k * n + k];
        }
        double alpha = 1.0;            /* ratio test along p = w - v_F */
        int block = -1, side = 0;
        for (k = 0; k < nf; k++) {
            const int f = F[k];
            const double p = w[k] - v[f];
            if (p < 0.0 && (l[f] - v[f]) > alpha * p) { alpha = (l[f] - v[f]) / p; block = f; side = -1; }
            else if (p > 0.0 && (u[f] - v[f]) < alpha * p) { alpha = (u[f] - v[f]) / p; block = f; side = 1; }
        }
        if (block >= 0) {              /* blocked: step, then the bound joins the working set */
            for (k = 0; k < nf; k++) {
                const int f = F[k];
                double t = v[f] + alpha * (w[k] - v[f]);
                v[f] = t < l[f] ? l[f] : t > u[f] ? u[f] : t;
            }
            act[block] = side;
            v[block] = side < 0 ? l[block] : u[block];
            continue;
        }
        for (k = 0; k < nf; k++) v[F[k]] = w[k];
        double gscale = 0.0, worst = 0.0;  /* multipliers: lower grad_i >= 0, upper grad_i <= 0 */
        int release = -1;
        for (i = 0; i < n; i++) {
            double hv = 0.0;
            for (j = 0; j < n; j++) hv += HH(i, j) * v[j];
            w[i] = hv + g[i];
            gscale = fabs(hv) > gscale ? fabs(hv) : gscale;
            gscale = fabs(g[i]) > gscale ? fabs(g[i]) : gscale;
        }
        for (i = 0; i < n; i++) {
            const double lambda = act[i] < 0 ? w[i] : act[i] > 0 ? -w[i] : 0.0;
            if (lambda < worst) { worst = lambda; release = i; }
        }
        if (release < 0 || worst >= -1e-10 * gscale) {
            for (i = 0; i < n; i++) d->dq[i] = v[i] * s[i];
            return it + 1;
        }
        act[release] = 0;
    }
    return 0;
#undef HH
}
"""


REFINE_ROUNDS = 20  # bound on the active-set rounds of ccik_rr_refine (1–2 from OSQP's guess)


class _Data(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("nnz", ctypes.c_int), ("clip", ctypes.c_int),
                ("pi", ctypes.c_void_p), ("pj", ctypes.c_void_p)] + \
               [(name, ctypes.c_void_p) for name in ("q", "T", "J", "ref", "rw", "prm", "cost", "l", "u", "box",
                                                     "err", "Js", "H", "g", "x", "y", "v", "W", "w", "dq", "act")]


def _declare(lib) -> None:
    lib.ccik_rr_load.argtypes, lib.ccik_rr_load.restype = [ctypes.c_void_p, ctypes.c_int], None
    lib.ccik_rr_refine.argtypes, lib.ccik_rr_refine.restype = [ctypes.c_void_p, ctypes.c_int], ctypes.c_int


def _kernel():
    """(ccik_rr_load, ccik_rr_refine) compiled, or None without a C compiler (or with $CCIK_NO_COMPILE)."""
    lib = load_c_library("ccik_rr_load", lambda: (C_SOURCE, ()), _declare, quiet=True)
    return None if lib is None else (lib.ccik_rr_load, lib.ccik_rr_refine)


class CompiledOSQPLoader:
    """FusedOSQPLoader's `load` as one C call over fixed buffers (C_SOURCE), for static limits.

    Raises RuntimeError at construction if no compiler is available (use FusedOSQPLoader)."""

    def __init__(self, workspace: OSQPWorkspace, weights: Weights, limits: LimitSet, dt: float):
        kernel = _kernel()
        if kernel is None:
            raise RuntimeError("no C compiler for the compiled controller loader")
        fn, fn_refine = kernel
        if workspace.m_rows or limits.dynamic:
            raise ValueError("the compiled loader needs static limits and no user rows")
        n = workspace.n
        s = workspace.s
        self.ws, self.limits, self.n = workspace, limits, n
        sp, so = math.sqrt(weights.position_weight), math.sqrt(weights.orientation_weight)
        sigma = math.sqrt(weights.damping + weights.rest_weight)
        row, col = np.divmod(workspace._flat, n)
        self._pi, self._pj = row.astype(np.intc), col.astype(np.intc)
        self._q, self._T, self._J = np.zeros(n), np.zeros((4, 4)), np.zeros((6, n))
        self._ref = np.zeros(12)
        self._rp, self._rv, self._reo, self._rwv = (self._ref[i:i + 3] for i in (0, 3, 6, 9))
        self._rw = np.outer([sp] * 3 + [so] * 3, s)
        self._prm = np.concatenate([sigma * s, weights.q_rest, limits.pos_lo, limits.pos_hi, limits.rate_lo,
                                    limits.rate_hi, workspace.inv_s,
                                    [-dt * sp, -dt * so, weights.gain, weights.orientation_gain,
                                     weights.rest_weight / sigma if sigma > 0 else 0.0], s])
        self._box = np.zeros((2, n))
        self._err, self._Js, self._H, self._g = np.zeros(6), np.zeros((6, n)), np.zeros((n, n)), np.zeros(n)
        self._x, self._y = np.zeros(n + 1), np.zeros(workspace.m)
        self._v, self._W, self._w, self._dq = np.zeros(n), np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._act = np.zeros(n, dtype=np.intc)
        ptr = lambda a: a.ctypes.data  # noqa: E731 - setup only
        self._data = _Data(n, workspace.nnz, int(workspace._clip), ptr(self._pi), ptr(self._pj), ptr(self._q),
                           ptr(self._T), ptr(self._J), ptr(self._ref), ptr(self._rw), ptr(self._prm),
                           ptr(workspace._cost), ptr(workspace._l), ptr(workspace._u), ptr(self._box),
                           ptr(self._err), ptr(self._Js), ptr(self._H), ptr(self._g), ptr(self._x), ptr(self._y),
                           ptr(self._v), ptr(self._W), ptr(self._w), ptr(self._dq), ptr(self._act))
        dp = ctypes.byref(self._data)
        # Closures on prebuilt arguments: ctypes' fastest call path (as in ccik.model).
        self._call3 = lambda: fn(dp, 3)  # noqa: E731
        self._call6 = lambda: fn(dp, 6)  # noqa: E731
        self.rounds = REFINE_ROUNDS
        self._call_refine = lambda: fn_refine(dp, self.rounds)  # noqa: E731
        # Refinement needs the box-only QP (no sum rows) and this loader's H, g of the same step.
        self.can_refine = workspace.k == 0
        self._loaded = False
        self._has_sums = workspace.k > 0
        self._t_lo = workspace._lu[0, n + 1:n + 1 + workspace.k]
        self._t_hi = workspace._lu[1, n + 1:n + 1 + workspace.k]

    def load(self, q: np.ndarray, T: np.ndarray, J: np.ndarray, reference: Reference):
        """As FusedOSQPLoader.load; the returned box is this loader's buffer (valid until the next call)."""
        np.copyto(self._q, q)
        np.copyto(self._T, T)
        np.copyto(self._J, J)
        np.copyto(self._rp, reference.position)
        np.copyto(self._rv, reference.velocity)
        self._loaded = True
        if reference.orientation is None:
            self._call3()
            error = self._err[:3].copy()
        else:
            np.copyto(self._reo, orientation_error(reference.orientation, T[:3, :3]))
            np.copyto(self._rwv, reference.angular_velocity)
            self._call6()
            error = self._err.copy()
        box = self._box
        t = _load_sum_targets(self, q, box)
        return box, t, error


    def refine(self, x: np.ndarray, y: np.ndarray) -> np.ndarray | None:
        """δq [m] of the exact optimum of the QP just loaded, from OSQP's solution (x, y), or None
        when the active-set check fails (ccik_rr_refine; then keep OSQP's iterate)."""
        if not self._loaded:  # the workspace was loaded by someone else (OSQPWorkspace.load)
            return None
        self._loaded = False
        np.copyto(self._x, x)
        np.copyto(self._y, y)
        return self._dq.copy() if self._call_refine() else None


def make_loader(workspace: OSQPWorkspace, weights: Weights, limits: LimitSet, dt: float):
    """The fastest loader for this controller: compiled if possible, else numpy; None with user rows."""
    if workspace.m_rows:
        return None
    if not limits.dynamic and _kernel() is not None:
        return CompiledOSQPLoader(workspace, weights, limits, dt)
    return FusedOSQPLoader(workspace, weights, limits, dt)
