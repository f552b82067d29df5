"""The scaled QP every backend receives, and the Python backends (any qpsolvers solver).

Each stage's problem (ccik.control.formulation.QP, from the assembled Function) is solved in
scaled variables u = δq / s, with s a fixed per-actuator scale (the rate box half-width): the
boxes become O(1), which is what the solvers' tolerances are relative to. Scaling changes no
solution. A backend never raises on a hard problem; it returns (δq, status, iterations), with
status one of "solved", "inaccurate", "max_iter", "infeasible", "error". An answer counts as
"solved" only when certified (certify: its active set solved exactly, KKT-checked).

Every solve is bounded in time: a qpsolvers backend by the time left in the step (its own limit where it has one, NATIVE_TIME_LIMIT; a Watchdog thread for the
backends outside IN_THREAD); past it the answer is "error". certify costs one solve of the
answer's face (its free coordinates and active rows).
"""

from __future__ import annotations

import math
import threading
import time
import warnings

import numpy as np

from ..inputs import positive_number
from .formulation import QP

KKT_TOL = 1e-8  # relative stationarity and absolute feasibility tolerance on the scaled QP (|u| ≲ 1)
REG = 1e-12      # the relative diagonal term of a normalised QP without damping (formulation docstring)


def scaled_problem(qp: QP, s: np.ndarray):
    """The scaled, normalised problem every backend receives (formulation docstring):
    min ½uᵀPu + cᵀu, lb ≤ u ≤ ub, A u = b, r_lo ≤ G u ≤ r_hi, with u = δq / s.
    Returns (P, c, lb, ub, A, b, G, r_lo, r_hi)."""
    P = qp.H * np.outer(s, s)
    d = float(np.max(np.diag(P)))
    if not (d > 0 and math.isfinite(d)):
        raise FloatingPointError("QP cost is not finite and positive definite")
    P /= d
    if not qp.tikhonov > 0:
        P.ravel()[:: P.shape[0] + 1] += REG
    c = qp.g * s / d

    def rows(M, *rhs):
        M = M * s
        norm = np.linalg.norm(M, axis=1)
        norm = np.where((norm > 0) & np.isfinite(norm), norm, 1.0)
        return (M / norm[:, None],) + tuple(r / norm for r in rhs)

    A, b = rows(qp.S, qp.t) if qp.S.shape[0] else (None, None)
    G, r_lo, r_hi = rows(qp.C, qp.r_lo, qp.r_hi) if qp.C.shape[0] else (None, None, None)
    if A is not None:
        # the rows with equal bounds are equalities: an equality row they imply (a stage's task
        # row at a straight tendon arm, the tip's axial motion) is dropped, not left dependent
        eq = np.flatnonzero((r_lo == r_hi) & np.isfinite(r_lo)) if G is not None else np.zeros(0, int)
        basis = _orthonormal_rows(G[eq], r_lo[eq]) if eq.size else None
        A, b = _orthonormal_rows(A, b, basis)
    return P, c, qp.lo / s, qp.hi / s, A, b, G, r_lo, r_hi


DEP_TOL = 1e-6  # an equality row whose part independent of the rows before it is smaller is dropped


def _orthonormal_rows(A: np.ndarray, b: np.ndarray, basis=None) -> tuple[np.ndarray, np.ndarray]:
    """Equality rows A u = b (each of norm 1) made orthonormal in order, right-hand sides
    alongside (modified Gram–Schmidt, as csrc/ccik_stages.c does): the same solutions while the
    system is consistent; a row left with norm < DEP_TOL is implied by the others and dropped.
    basis: (Q, t), orthonormal rows whose equalities hold anyway (the rows of G with equal bounds),
    projected out of each row first and not returned. The sums have disjoint supports
    (unchanged); a later stage's task rows can be nearly dependent on them (σ_min ~ 2e-9 on a
    tendon arm), which left its optimum 1e-6 m uncertain in the redundant directions."""
    known = list(zip(*basis)) if basis is not None and basis[0] is not None else []
    Q, t = [], []
    for row, rhs in zip(A, b):
        r, v = row.copy(), float(rhs)
        for base, bv in known + list(zip(Q, t)):
            c = float(r @ base)
            r -= c * base
            v -= c * bv
        nrm = float(np.linalg.norm(r))
        if nrm > DEP_TOL and math.isfinite(nrm):
            Q.append(r / nrm)
            t.append(v / nrm)
    if not Q:
        return None, None
    return np.array(Q), np.array(t)


def _kkt_fast(P, c, lb, ub, A, b, G, r_lo, r_hi, u, act) -> float:
    """kkt_residual's quick form: the row multipliers from the free coordinates alone (least
    squares), then the bound multipliers' signs. Exact when those multipliers are unique;
    otherwise it can only overstate the residual (kkt_residual then solves the full problem)."""
    grad = P @ u + c
    lo_act, hi_act = u - lb <= act, ub - u <= act
    hi_act &= ~lo_act
    free = ~(lo_act | hi_act)
    rows, sign = [], []
    if A is not None:
        rows.append(A)
        sign.append(np.zeros(A.shape[0]))
    if G is not None:
        Gu = G @ u
        at_lo, at_hi = Gu - r_lo <= act, r_hi - Gu <= act
        rows += [G[at_lo], G[at_hi & ~at_lo]]
        sign += [-np.ones(int(at_lo.sum())), np.ones(int((at_hi & ~at_lo).sum()))]
    r = grad
    bad = 0.0
    if rows:
        M = np.vstack(rows)
        sg = np.concatenate(sign)
        if M.shape[0]:
            nu = np.linalg.lstsq(M[:, free].T, -grad[free], rcond=None)[0] if free.any() else np.zeros(M.shape[0])
            r = grad + M.T @ nu
            bad = float(np.max(np.maximum(-sg * nu, 0.0) * (sg != 0), initial=0.0))
    res = max(float(np.max(np.abs(r[free]), initial=0.0)), float(np.max(-r[lo_act], initial=0.0)),
              float(np.max(r[hi_act], initial=0.0)), bad)
    return res / max(1.0, float(np.linalg.norm(P @ u)), float(np.linalg.norm(c)))


def _kkt_quick(P, c, lb, ub, A, b, G, r_lo, r_hi, u) -> float:
    """kkt_residual's first test: the primal violation and _kkt_fast (an upper bound: a point it
    passes is certified; one it fails may still be optimal with non-unique multipliers)."""
    viol = max(0.0, float(np.max(lb - u, initial=0.0)), float(np.max(u - ub, initial=0.0)))
    if A is not None:
        viol = max(viol, float(np.max(np.abs(A @ u - b), initial=0.0)))
    if G is not None:
        Gu = G @ u
        viol = max(viol, float(np.max(r_lo - Gu, initial=0.0)), float(np.max(Gu - r_hi, initial=0.0)))
    if viol > KKT_TOL:
        return viol
    return max(viol, _kkt_fast(P, c, lb, ub, A, b, G, r_lo, r_hi, u, 1e-9))


def kkt_residual(P, c, lb, ub, A, b, G, r_lo, r_hi, u) -> float:
    """Largest KKT violation of u for the scaled problem, computed independently of any solver's
    multipliers: the primal infeasibility, and the stationarity residual ‖Pu + c + Nᵀy‖ with
    the best sign-constrained multipliers y on the constraints active at u (a bounded least
    squares, scipy lsq_linear; a quick least-squares form first), relative to max(1, ‖Pu‖, ‖c‖)."""
    from scipy.optimize import lsq_linear

    u = np.asarray(u, dtype=float)
    if not np.all(np.isfinite(u)):
        return math.inf
    quick = _kkt_quick(P, c, lb, ub, A, b, G, r_lo, r_hi, u)
    if quick <= KKT_TOL:
        return quick
    act = 1e-9
    viol = max(0.0, float(np.max(lb - u, initial=0.0)), float(np.max(u - ub, initial=0.0)))
    cols, lo_b = [], []
    n = u.size
    for i in np.flatnonzero(u - lb <= act):
        e = np.zeros(n); e[i] = -1.0; cols.append(e); lo_b.append(0.0)
    for i in np.flatnonzero(ub - u <= act):
        e = np.zeros(n); e[i] = 1.0; cols.append(e); lo_b.append(0.0)
    if A is not None:
        viol = max(viol, float(np.max(np.abs(A @ u - b), initial=0.0)))
        for row in A:
            cols.append(row); lo_b.append(-np.inf)
    if G is not None:
        Gu = G @ u
        viol = max(viol, float(np.max(r_lo - Gu, initial=0.0)), float(np.max(Gu - r_hi, initial=0.0)))
        for j in np.flatnonzero(Gu - r_lo <= act):
            cols.append(-G[j]); lo_b.append(0.0)
        for j in np.flatnonzero(r_hi - Gu <= act):
            cols.append(G[j]); lo_b.append(0.0)
    grad = P @ u + c
    scale = max(1.0, float(np.linalg.norm(P @ u)), float(np.linalg.norm(c)))
    if cols:
        N = np.array(cols).T
        res = lsq_linear(N, -grad, bounds=(np.array(lo_b), np.full(len(lo_b), np.inf)), method="bvls")
        r = float(np.linalg.norm(N @ res.x + grad))
    else:
        r = float(np.linalg.norm(grad))
    return max(viol, r / scale)


ACTIVE_TOLS = (1e-9, 1e-7, 1e-5)  # closeness (|u| ≲ 1) at which u "sits on" a bound or row


def _face_rows(A, b, G, r_lo, r_hi, u, act):
    """The equality rows of u's face: A's rows, then the rows of G that u sits on (at closeness
    act). Returns (M, t, sg, on): M δ = t, sg the sign each row's multiplier must have (0 for A's
    rows; None without active rows of G), on the active rows of G (None without G)."""
    M, t, sg, on = A, b, None, None
    if G is not None:
        Gu = G @ u
        on_lo = Gu - r_lo <= act
        on_hi = r_hi - Gu <= act
        on_hi &= ~on_lo
        on = on_lo | on_hi
        if on.any():
            Ga, ta = G[on], np.where(on_lo, r_lo, r_hi)[on]
            sa = np.where(on_lo, -1.0, 1.0)[on]
            if A is None:
                M, t, sg = Ga, ta, sa
            else:
                M, t = np.vstack((A, Ga)), np.concatenate((b, ta))
                sg = np.concatenate((np.zeros(A.shape[0]), sa))
    return M, t, sg, on


def _face_solve(P, c_eff, z, F, M, t, any_fixed: bool, robust: bool):
    """(x, ν, unique): the face's KKT system [P_FF M_Fᵀ; M_F 0] solved for the free coordinates F
    (None: all) and the row multipliers ν (LU with pivoting: stable for the ill-conditioned P_FF,
    σ_min ~ 1e-9, where a Schur complement loses ~1e-8; least squares when LU misses dependent
    rows, or robust). Raises LinAlgError."""
    nF = z.shape[0] if F is None else F.size
    x, nu, unique = z, None, True
    if nF:
        PFF = P if F is None else P[F][:, F]
        cF = c_eff if F is None else c_eff[F]
        if M is not None:
            MF = M if F is None else M[:, F]
            m = M.shape[0]
            K = np.zeros((nF + m, nF + m))
            K[:nF, :nF] = PFF
            K[:nF, nF:] = MF.T
            K[nF:, :nF] = MF
            rhs = np.concatenate((-cF, t - M @ z if any_fixed else t))
            sol = None
            if not robust:
                try:
                    sol = np.linalg.solve(K, rhs)
                except np.linalg.LinAlgError:
                    sol = None
                # dependent active rows make K singular: LU then fails or misses the rows
                if sol is not None and not float(np.abs(K[nF:] @ sol - rhs[nF:]).max()) <= 0.1 * KKT_TOL:
                    sol = None
            if sol is None:  # the least-squares solution; its multipliers need not be unique
                sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
                unique = False
            xF, nu = sol[:nF], sol[nF:]
        else:
            xF = np.linalg.solve(PFF, -cF)
        if F is None:
            x = xF
        else:
            x = z.copy()
            x[F] = xF
    elif M is not None:
        nu = np.zeros(M.shape[0])
        unique = False
    return x, nu, unique


def _face(P, c, lb, ub, A, b, G, r_lo, r_hi, u, act, robust: bool = False):
    """The exact optimum on the face u exhibits at closeness `act`, with its KKT residual.

    The bounds and rows u sits on are held as equalities (A's rows always), and the KKT system of
    the free coordinates F and the active rows is solved once, x_F and the row multipliers ν
    together: size n_F + m_act, by LU, or by least squares when LU misses the rows (dependent
    rows) or with robust=True.
    Returns (x, r, viol, unique, key): r the stationarity residual with the sign-constrained
    multipliers (a multiplier of wrong sign set to 0; bound multipliers from the gradient), viol
    the primal violation, unique False when the multipliers may not be unique (dependent rows,
    robust; or no free coordinate: kkt_residual then decides), key the face."""
    # (numpy methods, not np.max / np.all: their Python wrappers cost more than the n = 9 work)
    at_lo = u - lb <= act
    at_hi = ub - u <= act
    at_hi &= ~at_lo
    fixed = at_lo | at_hi
    z = np.where(at_lo, lb, np.where(at_hi, ub, 0.0))  # fixed coordinates at their bound, else 0
    M, t, sg, on = _face_rows(A, b, G, r_lo, r_hi, u, act)
    key = (fixed.tobytes(), at_lo.tobytes(), None if on is None else on.tobytes())
    any_fixed = bool(fixed.any())
    c_eff = c + P @ z if any_fixed else c
    F = np.flatnonzero(~fixed) if any_fixed else None
    try:
        x, nu, unique = _face_solve(P, c_eff, z, F, M, t, any_fixed, robust)
    except np.linalg.LinAlgError:
        return None
    grad = P @ x + c
    Px = grad - c
    g = grad
    if M is not None:
        if sg is not None:
            nu = np.where(sg * nu < 0, 0.0, nu)  # a multiplier of wrong sign: the best valid one is 0
        g = grad + M.T @ nu
    r = np.where(at_lo, np.minimum(g, 0.0), np.where(at_hi, np.maximum(g, 0.0), g)) if any_fixed else g
    rr = float(r @ r)
    if not math.isfinite(rr):
        return None
    viol = max(float((lb - x).max()), float((x - ub).max()), 0.0)
    if A is not None:
        viol = max(viol, float(np.abs(A @ x - b).max()))
    if G is not None:
        Gx = G @ x
        viol = max(viol, float((r_lo - Gx).max()), float((Gx - r_hi).max()))
    scale = max(1.0, math.sqrt(float(Px @ Px)), math.sqrt(float(c @ c)))
    return x, math.sqrt(rr), viol, scale, unique, key


def polish(P, c, lb, ub, A, b, G, r_lo, r_hi, u, thorough: bool = False) -> np.ndarray | None:
    """The exact optimum on the active set a solver's answer u exhibits, or None.

    For each closeness in ACTIVE_TOLS the face u sits on is solved exactly (_face); the first
    point whose KKT residual (sign-constrained multipliers) is within KKT_TOL, relative to
    max(1, ‖Pu‖, ‖c‖), with the primal violation within KKT_TOL, is returned: it IS the optimum
    of the convex QP, whoever guessed the active set (certify). thorough: where the multipliers
    are not unique (dependent active rows), kkt_residual's bounded least squares decides."""
    if not np.all(np.isfinite(u)):
        return None
    seen = set()
    for act in ACTIVE_TOLS:
        f = _face(P, c, lb, ub, A, b, G, r_lo, r_hi, u, act)
        if f is None or f[5] in seen:
            continue
        x, rn, viol, scale, unique, key = f
        seen.add(key)
        if viol <= KKT_TOL and rn / scale <= KKT_TOL:
            return x
        if thorough and not unique and viol <= KKT_TOL \
                and kkt_residual(P, c, lb, ub, A, b, G, r_lo, r_hi, x) <= KKT_TOL:
            return x
    return None


# [m]: the certified bound on |δq − δq*| for a step to count as solved. A bound, not the error:
# the polished answers that pass it are exact to ~1e-12 m; it is ~100× the rounding floor of
# the bound itself on tendon arms (σ_min ~ 2e-8, ‖c‖ ~ 40 on a recovering tdcr2 step: 2e-9 m).
GAP_TOL = 1e-8


def certify(P, c, lb, ub, A, b, G, r_lo, r_hi, u, scale=None, answer: bool = True
            ) -> tuple[np.ndarray | None, float]:
    """(x, residual): x a certified optimum of the scaled QP, or None if u cannot be certified.

    Candidates: the face u sits on, solved exactly (_face, at each closeness in ACTIVE_TOLS until
    one passes; one solve of its KKT system each), then, only if none passes, u itself (answer
    False: not u itself, e.g. for a warm-start guess that is no solver's answer).
    A candidate x counts when it is primal feasible within KKT_TOL, its KKT residual r (the
    stationarity residual with sign-constrained multipliers) is within KKT_TOL relative to
    max(1, ‖Px‖, ‖c‖), AND r bounds its distance to the optimum by GAP_TOL in metres: for the
    strongly convex QP ‖x − x*‖ ≤ ‖r‖/σ_min(P), times the largest scale s [m] (δq = s∘u; scale
    None: 1). The residual alone is not enough: with the default damping σ_min(P) ~ 1e-9 (the
    arm's null space), and answers within KKT_TOL were up to 5e-5 m off (OSQP on tendon arms, a
    polished active set with a multiplier of slightly wrong sign). residual: relative, as
    kkt_residual."""
    if not np.isfinite(u).all():
        return None, math.inf
    sigma = float(np.linalg.eigvalsh(P)[0])
    if not sigma > 0:
        return None, math.inf
    s_max = 1.0 if scale is None else float(np.max(scale))
    seen = set()
    best = math.inf
    for act in ACTIVE_TOLS:
        f = _face(P, c, lb, ub, A, b, G, r_lo, r_hi, u, act)
        if f is None or f[5] in seen:
            continue
        x, rn, viol, xscale, unique, key = f
        seen.add(key)
        if viol > KKT_TOL:
            continue
        res = rn / xscale
        best = min(best, res)
        if res <= KKT_TOL and rn / sigma * s_max <= GAP_TOL:
            return x, res
        if not unique:  # dependent active rows: the best sign-constrained multipliers (rare)
            res = kkt_residual(P, c, lb, ub, A, b, G, r_lo, r_hi, x)
            if res <= KKT_TOL and res * xscale / sigma * s_max <= GAP_TOL:
                return x, res
    if not answer:
        return None, best
    res_u = kkt_residual(P, c, lb, ub, A, b, G, r_lo, r_hi, u)
    if res_u <= KKT_TOL:
        gap = res_u * max(1.0, float(np.linalg.norm(P @ u)), float(np.linalg.norm(c))) / sigma * s_max
        if gap <= GAP_TOL:
            return u, res_u
    return None, min(res_u, best)


_SPARSE_SOLVERS = ("osqp", "scs", "highs", "clarabel", "gurobi", "mosek", "piqp", "qpalm")


def _infeasible(lb, ub, A, b, G, h, time_limit: float = math.inf) -> bool:
    """The constraints {lb ≤ x ≤ ub, A x = b, G x ≤ h} are proven empty by an LP (HiGHS, within
    time_limit [s]). Only then may a backend's failure be reported as "infeasible"."""
    from scipy.optimize import linprog

    if not time_limit > 0:
        return False
    n = lb.shape[0]
    bounds = [(None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi) for lo, hi in zip(lb, ub)]
    options = {"time_limit": float(time_limit)} if math.isfinite(time_limit) else {}
    try:
        r = linprog(np.zeros(n), A_ub=G, b_ub=h, A_eq=A, b_eq=b, bounds=bounds, method="highs", options=options)
    except ValueError:
        return False
    return r.status == 2


# The qpsolvers keyword of each backend's own time limit [s] (qpsolvers' per-solver docs).
NATIVE_TIME_LIMIT = {"clarabel": "time_limit", "copt": "TimeLimit", "daqp": "time_limit", "gurobi": "TimeLimit",
                     "highs": "time_limit", "osqp": "time_limit", "qpoases": "time_limit", "scs": "time_limit_secs",
                     "sip": "time_limit"}
# Backends called in the controller's thread: bounded in iterations (daqp's iter_limit, OSQP's
# max_iter) and checking their own time limit inside their loop. Every other backend runs under a
# watchdog thread (Watchdog), whatever its own options.
IN_THREAD = ("daqp", "osqp")
DEFAULT_TIME_LIMIT = 1.0  # [s] per solve (the controller passes its own time_limit)
MAX_ABANDONED = 4  # solves left running past their limit; beyond this a watchdog refuses new ones


class TimeLimitExceeded(Exception):
    """A backend did not return within the step's time limit."""


class Watchdog:
    """Runs calls in one persistent worker thread and waits at most `timeout` for each.

    A call past its timeout cannot be stopped from Python: its worker is abandoned (it finishes
    in the background, its answer discarded) and the next call gets a new worker. With
    MAX_ABANDONED of them still running, calls are refused at once (TimeLimitExceeded). The wait
    needs the backend to release the GIL or to run Python code (a C extension that holds the GIL
    blocks the wait too: only its own time limit stops it, NATIVE_TIME_LIMIT). Each call costs
    two thread switches."""

    def __init__(self):
        self._worker = None
        self._abandoned: list = []

    def run(self, fn, timeout: float):
        """fn()'s result, or TimeLimitExceeded after `timeout` [s]; fn's own exception re-raised."""
        self._abandoned = [w for w in self._abandoned if w.thread.is_alive()]
        if not timeout > 0 or len(self._abandoned) >= MAX_ABANDONED:
            raise TimeLimitExceeded
        w = self._worker
        if w is None or not w.thread.is_alive():
            w = self._worker = _Worker()
        w.submit(fn)
        if not w.done.wait(timeout):
            self._abandoned.append(w)
            self._worker = None
            w.abandon()
            raise TimeLimitExceeded
        if w.error is not None:
            raise w.error
        return w.result


class _Worker:
    def __init__(self):
        self._cv = threading.Condition()
        self._job = None
        self._stop = False
        self.done = threading.Event()
        self.result = self.error = None
        self.thread = threading.Thread(target=self._loop, name="ccik-qp-watchdog", daemon=True)
        self.thread.start()

    def submit(self, fn):
        self.done.clear()
        self.result = self.error = None
        with self._cv:
            self._job = fn
            self._cv.notify()

    def abandon(self):
        with self._cv:
            self._stop = True

    def _loop(self):
        while True:
            with self._cv:
                while self._job is None:
                    if self._stop:
                        return
                    self._cv.wait()
                fn, self._job = self._job, None
            try:
                self.result = fn()
            except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
                self.error = exc
            self.done.set()
            with self._cv:
                if self._stop:
                    return


class QpsolversBackend:
    """Any qpsolvers solver by name ("daqp", "quadprog", "proxqp", "osqp", ...), rebuilt per call,
    on the scaled problem (scaled_problem). Each answer is checked (kkt_residual ≤ KKT_TOL):
    a solution off the optimum is reported "inaccurate", never "solved". Two-sided rows become
    G = [C; −C] with their finite sides only.

    budget [s] (`time_limit`): the default time of one `solve` (its `deadline` argument overrides
    it). The solver gets the time left as its own limit where it has one (NATIVE_TIME_LIMIT, unless
    `options` set that keyword), and the limit is enforced independently of it: backends outside
    IN_THREAD run under a Watchdog; any answer after the deadline is discarded. Over its time a
    solve returns status "error" (`timed_out` True)."""

    def __init__(self, name: str, n: int, scale: np.ndarray, budget: float = DEFAULT_TIME_LIMIT, **options):
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ValueError(f"QP solver {name!r} is not installed; available: ccik (the default, compiled), "
                             f"{', '.join(qpsolvers.available_solvers)}")
        self.name, self.n, self.options = name, n, options
        self.s = np.asarray(scale, dtype=float)
        self._qpsolvers = qpsolvers
        self.last_kkt = math.nan
        self.time_limit = positive_number("time_limit", budget, unit="s")
        self.timed_out = False
        self._native_limit = NATIVE_TIME_LIMIT.get(name) if NATIVE_TIME_LIMIT.get(name) not in options else None
        self._watchdog = None if name in IN_THREAD else Watchdog()
        import scipy.optimize  # noqa: F401 - its import (~0.5 s) at build time, not in a timed step
        # A solver's own refusal of its options (an unknown keyword, a wrong type) here, once:
        # inside the loop every exception becomes a step status, which would hide it. (A probe
        # over the time limit is no refusal.)
        try:
            self._run(qpsolvers.Problem(np.eye(1), np.zeros(1), lb=-np.ones(1), ub=np.ones(1)),
                      time.perf_counter() + self.time_limit)
        except TimeLimitExceeded:
            pass
        except Exception as exc:  # noqa: BLE001 - reported with the solver's own message
            hint = " (OSQP checks its settings: e.g. max_iter must be positive, tolerances non-negative)" \
                if name == "osqp" else ""
            raise ValueError(f"solver_options for {name!r} refused by the solver: {type(exc).__name__}: {exc}{hint}") \
                from None

    def _run(self, problem, deadline: float):
        """qpsolvers.solve_problem within the deadline (perf_counter [s]), or TimeLimitExceeded."""
        left = deadline - time.perf_counter()
        if not left > 0:
            raise TimeLimitExceeded
        options = self.options
        if self._native_limit is not None and math.isfinite(left):
            options = {**options, self._native_limit: left}
        qs, name = self._qpsolvers, self.name

        def call():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a solver's own status warnings: we report a status
                return qs.solve_problem(problem, solver=name, **options)

        sol = call() if self._watchdog is None else self._watchdog.run(call, left)
        if time.perf_counter() > deadline:
            raise TimeLimitExceeded
        return sol

    def _call(self, P, c, G, h, A, b, lb, ub, deadline, any_iterate: bool = False):
        """The solver's solution, or None when it found none (or raised); TimeLimitExceeded.
        any_iterate: also a finite iterate the solver did not call a solution (it is certified
        or reported inaccurate by the caller, never trusted)."""
        qs = self._qpsolvers
        try:
            sol = self._run(qs.Problem(P, c, G, h, A, b, lb, ub), deadline)
        except TimeLimitExceeded:
            raise
        except Exception:  # noqa: BLE001 - never raise inside the control loop
            return None
        if (not sol.found and not any_iterate) or sol.x is None or not np.all(np.isfinite(sol.x)):
            return None
        return sol

    def solve(self, qp: QP, guess: np.ndarray | None = None, deadline: float | None = None
              ) -> tuple[np.ndarray, str, int]:
        """δq [m], status, iterations. guess: a δq [m] whose active set is likely the optimum's
        (the task stage's answer, for the posture stage): that set is solved exactly first
        (polish) and, when the KKT check certifies it, the solver is not called. deadline:
        time.perf_counter() value [s] (default: now + time_limit); past it: status "error"."""
        if deadline is None:
            deadline = time.perf_counter() + self.time_limit
        self.timed_out = False
        try:
            return self._solve(qp, guess, deadline)
        except TimeLimitExceeded:
            self.timed_out = True
            return np.zeros(self.n), "error", 0

    def _solve(self, qp: QP, guess, deadline: float) -> tuple[np.ndarray, str, int]:
        s = self.s
        try:
            P, c, lb, ub, A, b, Gn, r_lo, r_hi = scaled_problem(qp, s)
        except (FloatingPointError, ValueError):
            return np.zeros(self.n), "error", 0
        if not (np.all(np.isfinite(c)) and not np.any(np.isnan(lb)) and not np.any(np.isnan(ub))
                and (b is None or np.all(np.isfinite(b)))):
            return np.zeros(self.n), "error", 0
        if guess is not None:
            x, res = certify(P, c, lb, ub, A, b, Gn, r_lo, r_hi, np.asarray(guess, dtype=float) / s, s, answer=False)
            if x is not None:
                self.last_kkt = res
                return x * s, "solved", 0
        G = h = None
        if Gn is not None:
            up, dn = np.isfinite(r_hi), np.isfinite(r_lo)
            G = np.vstack([Gn[up], -Gn[dn]])
            h = np.concatenate([r_hi[up], -r_lo[dn]])
            if G.shape[0] == 0:
                G = h = None
        Pq, Gq, Aq = P, G, A
        if self.name in _SPARSE_SOLVERS:  # they convert dense input with a warning per call
            import scipy.sparse as sp

            Pq = sp.csc_matrix(P)
            Gq = None if G is None else sp.csc_matrix(G)
            Aq = None if A is None else sp.csc_matrix(A)
        # OSQP's iterate at its iteration limit still names the active set (the controller
        # finishes it exactly); it is certified or reported inaccurate, never trusted
        sol = self._call(Pq, c, Gq, h, Aq, b, lb, ub, deadline, any_iterate=self.name == "osqp")
        if sol is None:
            # A failure is not a proof of infeasibility. The scaled cost can be very ill-conditioned
            # (eigenvalues of P from ~1e-9 to 1 with damping 1e-6: the arm's null space), and daqp's
            # dual active set then gives up on a feasible problem with equality rows (a random
            # 3-section mixed arm: δq = 0 feasible, "infeasible" returned). Retry once with a
            # relative Tikhonov term 1e-7 on the normalised cost; the answer is judged by the KKT
            # check on the original problem below ("solved" only if it is within KKT_TOL).
            Pr = P + 1e-7 * np.eye(P.shape[0])
            if self.name in _SPARSE_SOLVERS:
                import scipy.sparse as sp

                Pr = sp.csc_matrix(Pr)
            sol = self._call(Pr, c, Gq, h, Aq, b, lb, ub, deadline)
        if sol is None:
            left = deadline - time.perf_counter()
            return np.zeros(self.n), ("infeasible" if _infeasible(lb, ub, A, b, G, h, left) else "error"), 0
        iters = 0
        extras = sol.extras or {}
        for key in ("iter", "iterations", "iter_count"):
            if key in extras:
                try:
                    iters = int(extras[key])
                except (TypeError, ValueError):
                    pass
        info = extras.get("info")
        if not iters and info is not None and hasattr(info, "__len__"):
            try:
                iters = int(info[1])  # daqp: (exitflag, iterations, ...) in some versions
            except (TypeError, ValueError, IndexError):
                pass
        x, self.last_kkt = certify(P, c, lb, ub, A, b, Gn, r_lo, r_hi, sol.x, s)
        if x is None:  # the solver's answer, not certified (finite: _call checked)
            return sol.x * s, "inaccurate", iters
        return x * s, "solved", iters
