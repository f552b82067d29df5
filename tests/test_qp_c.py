"""Tests of the embedded C QP solver ccik/csrc/ccik_qp.c (Goldfarb-Idnani dual active set).

The solver is compiled here (double, float, and an ASan/UBSan build) into a temporary
directory and called through ctypes.  Skipped when there is no C compiler.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CSRC = ROOT / "ccik" / "csrc"
SRC = CSRC / "ccik_qp.c"
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]

SOLVED, MAX_ITER, INFEASIBLE, NOT_CONVEX, BAD_INPUT = range(5)
AT_LOWER, INACTIVE, AT_UPPER, FIXED = -1, 0, 1, 2
INF = np.inf


def _cc() -> str | None:
    return shutil.which("cc") or shutil.which("gcc")


CC = _cc()
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc) on PATH")


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


class Info(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("iter", ctypes.c_int),
                ("n_active", ctypes.c_int), ("n_dep_eq", ctypes.c_int)]


class Solver:
    """ctypes binding of ccik_qp_solve_ex for one precision."""

    def __init__(self, path: Path, real=np.float64):
        self.lib = ctypes.CDLL(str(path))
        self.real = np.dtype(real)
        cr = ctypes.c_double if self.real == np.float64 else ctypes.c_float
        P = ctypes.POINTER(cr)
        IP = ctypes.POINTER(ctypes.c_int)
        i = ctypes.c_int
        f = self.lib.ccik_qp_solve_ex
        f.restype = ctypes.c_int
        f.argtypes = [i, i, i, P, P, P, P, P, P, P, P, P, P, ctypes.POINTER(Info), P, IP, i, P, IP, i]
        self.lib.ccik_qp_work_size.restype = ctypes.c_size_t
        self.lib.ccik_qp_work_size.argtypes = [i, i, i]
        self.lib.ccik_qp_iwork_size.restype = ctypes.c_size_t
        self.lib.ccik_qp_iwork_size.argtypes = [i, i, i]
        self.P = P

    def _p(self, a):
        if a is None:
            return None, None
        a = np.ascontiguousarray(a, dtype=self.real)
        return a, a.ctypes.data_as(self.P)

    def solve(self, H, g=None, lb=None, ub=None, A=None, b=None, C=None, clo=None, chi=None,
              max_iter=0, active=None, warm=False):
        n = H.shape[0]
        meq = 0 if A is None else A.shape[0]
        mi = 0 if C is None else C.shape[0]
        keep = [self._p(v) for v in (H, g, lb, ub, A, b, C, clo, chi)]
        x = np.zeros(n, self.real)
        y = np.zeros(n + meq + mi, self.real)
        act = np.zeros(n + mi, np.int32) if active is None else np.array(active, np.int32)
        w = np.full(self.lib.ccik_qp_work_size(n, meq, mi), np.nan, self.real)
        iw = np.full(self.lib.ccik_qp_iwork_size(n, meq, mi), -7, np.int32)
        info = Info()
        IP = ctypes.POINTER(ctypes.c_int)
        st = self.lib.ccik_qp_solve_ex(
            n, meq, mi, *[k[1] for k in keep], x.ctypes.data_as(self.P), ctypes.byref(info),
            w.ctypes.data_as(self.P), iw.ctypes.data_as(IP), int(max_iter),
            y.ctypes.data_as(self.P), act.ctypes.data_as(IP), int(bool(warm)))
        assert st == info.status
        return st, x.astype(np.float64), y.astype(np.float64), act, info


def _build(tmp: Path, name: str, flags: list[str]) -> Path:
    out = tmp / name
    r = _run([CC, *STRICT, "-fPIC", "-shared", *flags, str(SRC), "-o", str(out), "-lm"])
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("ccik_qp")


@pytest.fixture(scope="module")
def qp(build_dir):
    return Solver(_build(build_dir, "libqp.so", []))


@pytest.fixture(scope="module")
def qpf(build_dir):
    return Solver(_build(build_dir, "libqpf.so", ["-DCCIK_REAL=float"]), np.float32)


# ---------------------------------------------------------------- problem generation


def random_problem(rng, n=None, meq=None, mi=None):
    """Random strictly convex QP that is feasible by construction (x_f satisfies it)."""
    n = int(rng.integers(2, 21)) if n is None else n
    kind = rng.integers(3)
    if kind == 0:  # generic SPD, condition up to ~1e6
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        ev = 10.0 ** rng.uniform(-3, 3, n)
        H = (Q * ev) @ Q.T
    elif kind == 1:  # Levenberg-Marquardt like: J'J + lambda I, J 6 x n
        Jm = rng.standard_normal((min(6, n), n))
        H = Jm.T @ Jm + 10.0 ** rng.uniform(-4, 0) * np.eye(n)
    else:
        M = rng.standard_normal((n, n))
        H = M @ M.T / n + 0.1 * np.eye(n)
    H = 0.5 * (H + H.T)
    g = rng.standard_normal(n) * 10.0 ** rng.uniform(-1, 1.5)
    xf = rng.uniform(-1, 1, n)
    lb = np.full(n, -INF)
    ub = np.full(n, INF)
    for i in range(n):
        k = rng.integers(6)
        if k in (1, 2):
            lb[i] = xf[i] - rng.uniform(0, 1)
            ub[i] = xf[i] + rng.uniform(0, 1)
        elif k == 3:
            lb[i] = xf[i] - rng.uniform(0, 1)
        elif k == 4:
            ub[i] = xf[i] + rng.uniform(0, 1)
        elif k == 5 and rng.random() < 0.3:
            lb[i] = ub[i] = xf[i]
    nfix = int(np.sum(lb == ub))
    meq = int(rng.integers(0, 4)) if meq is None else meq
    meq = max(0, min(meq, n - nfix - 1))
    A = rng.standard_normal((meq, n)) if meq else None
    b = A @ xf if meq else None
    mi = int(rng.integers(0, 5)) if mi is None else mi
    if mi:
        C = rng.standard_normal((mi, n))
        cx = C @ xf
        clo = cx - rng.uniform(0, 1, mi)
        chi = cx + rng.uniform(0, 1, mi)
        for j in range(mi):
            k = rng.integers(5)
            if k == 1:
                clo[j] = -INF
            elif k == 2:
                chi[j] = INF
            elif k == 3 and nfix + meq + 1 < n:
                clo[j] = chi[j] = cx[j]
                nfix += 1
    else:
        C = clo = chi = None
    return dict(H=H, g=g, lb=lb, ub=ub, A=A, b=b, C=C, clo=clo, chi=chi)


def kkt_residuals(p, x, y, act):
    """Scaled KKT residuals from x and the multipliers y (qpsolvers sign convention)."""
    H, g, lb, ub, A, b, C, clo, chi = (p[k] for k in ("H", "g", "lb", "ub", "A", "b", "C", "clo", "chi"))
    n = len(x)
    meq = 0 if A is None else A.shape[0]
    yb, ye, yi = y[:n], y[n:n + meq], y[n + meq:]
    r = H @ x + g + yb
    if meq:
        r += A.T @ ye
    if C is not None:
        r += C.T @ yi
    # scale: magnitude of the terms that cancel in each row (backward-error style)
    terms = np.abs(H) @ np.abs(x) + np.abs(g) + np.abs(yb)
    if meq:
        terms += np.abs(A.T) @ np.abs(ye)
    if C is not None:
        terms += np.abs(C.T) @ np.abs(yi)
    stat = np.max(np.abs(r) / (1 + terms))
    # primal feasibility, scaled by 1 + |bound|
    def over(v, lo, hi):
        with np.errstate(invalid="ignore"):
            e_lo = np.where(np.isfinite(lo), (lo - v) / (1 + np.abs(lo)), 0.0)
            e_hi = np.where(np.isfinite(hi), (v - hi) / (1 + np.abs(hi)), 0.0)
        return max(0.0, float(np.max(e_lo, initial=0)), float(np.max(e_hi, initial=0)))

    prim = over(x, lb, ub)
    if meq:
        prim = max(prim, float(np.max(np.abs(A @ x - b) / (1 + np.abs(b)))))
    if C is not None:
        prim = max(prim, over(C @ x, clo, chi))
    # dual sign and complementarity: y_i <= 0 only at a lower side, >= 0 only at an upper side
    ymax = 1 + np.abs(y).max()
    comp = dual = 0.0
    groups = [(x, lb, ub, yb)]
    if C is not None:
        groups.append((C @ x, clo, chi, yi))
    for vals, lo, hi, yy in groups:
        for v, l, h, yv in zip(vals, lo, hi, yy):
            if l == h:  # equality: free sign
                continue
            if yv < 0:
                comp = max(comp, abs(yv) * abs(v - l) / ymax if np.isfinite(l) else np.inf)
            elif yv > 0:
                comp = max(comp, abs(yv) * abs(v - h) / ymax if np.isfinite(h) else np.inf)
    dual = 0.0 if np.isfinite(comp) else 1.0
    return stat, prim, comp, dual


# ---------------------------------------------------------------- reference solver


def _reference():
    try:
        import qpsolvers
    except ImportError:  # pragma: no cover
        qpsolvers = None
    if qpsolvers is not None and "quadprog" in qpsolvers.available_solvers:
        return "quadprog"
    try:
        import daqp  # noqa: F401
        return "daqp"
    except ImportError:
        pass
    if qpsolvers is not None and "osqp" in qpsolvers.available_solvers:
        return "osqp"
    return None


REF = _reference()


def reference_solve(p):
    """Independent solution of the same QP (quadprog via qpsolvers, else DAQP, else OSQP)."""
    H, g, lb, ub, A, b, C, clo, chi = (p[k] for k in ("H", "g", "lb", "ub", "A", "b", "C", "clo", "chi"))
    n = len(g)
    eqA, eqb, G, h = [], [], [], []
    fixed = lb == ub
    for i in np.flatnonzero(fixed):
        e = np.zeros(n)
        e[i] = 1
        eqA.append(e)
        eqb.append(lb[i])
    if A is not None:
        eqA += list(A)
        eqb += list(b)
    if C is not None:
        for row, lo, hi in zip(C, clo, chi):
            if lo == hi:
                eqA.append(row)
                eqb.append(lo)
                continue
            if np.isfinite(hi):
                G.append(row)
                h.append(hi)
            if np.isfinite(lo):
                G.append(-row)
                h.append(-lo)
    lbr = np.where(fixed, -INF, lb)
    ubr = np.where(fixed, INF, ub)
    if REF == "daqp":
        import daqp
        rows = [*eqA, *G]
        Am = np.array(rows, dtype=np.float64).reshape(len(rows), n)
        bu = np.concatenate([np.minimum(ubr, 1e30), eqb, h])
        bl = np.concatenate([np.maximum(lbr, -1e30), eqb, np.full(len(h), -1e30)])
        sense = np.concatenate([np.zeros(n), np.full(len(eqb), 5), np.zeros(len(h))]).astype(np.int32)
        xr, _, flag, _ = daqp.solve(H, g, Am, bu, bl, sense, primal_tol=1e-12, dual_tol=1e-12)
        return np.asarray(xr) if flag == 1 else None
    import qpsolvers
    kw = dict(eps_abs=1e-12, eps_rel=1e-12, polish=True, max_iter=100000) if REF == "osqp" else {}
    return qpsolvers.solve_qp(
        H, g, np.array(G).reshape(-1, n) if G else None, np.array(h) if h else None,
        np.array(eqA).reshape(-1, n) if eqA else None, np.array(eqb) if eqb else None,
        lbr, ubr, solver=REF, **kw)


# ---------------------------------------------------------------- tests


@pytest.mark.slow
def test_compiles_strict_both_precisions_and_no_heap_or_globals(build_dir):
    for tag, flags in (("d", []), ("f", ["-DCCIK_REAL=float"])):
        obj = build_dir / f"qp_{tag}.o"
        r = _run([CC, *STRICT, *flags, "-c", str(SRC), "-o", str(obj)])
        assert r.returncode == 0, r.stderr
        nm = shutil.which("nm")
        if nm is None:
            continue
        und = _run([nm, "-u", str(obj)]).stdout.split()
        for bad in ("malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign"):
            assert bad not in und, f"{bad} referenced: {und}"
        # no writable static data: reentrant, no global mutable state
        syms = _run([nm, str(obj)]).stdout.splitlines()
        writable = [s for s in syms if len(s.split()) >= 2 and s.split()[-2] in "BbDdCGgSs"]
        assert not writable, writable
    # the header is valid C++ / C on its own
    r = _run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only", "-x", "c",
              str(CSRC / "ccik_qp.h")])
    assert r.returncode == 0, r.stderr


def test_workspace_sizes(qp):
    assert qp.lib.ccik_qp_work_size(9, 1, 0) == 2 * 81 + 9 * 9 + 1
    assert qp.lib.ccik_qp_iwork_size(9, 1, 3) == 2 * 9 + 2 * (1 + 3) + 1


def test_unconstrained_and_simple_box(qp):
    H = np.diag([2.0, 4.0])
    g = np.array([-2.0, -8.0])
    st, x, y, act, info = qp.solve(H, g)
    assert st == SOLVED and np.allclose(x, [1, 2], atol=1e-15) and info.n_active == 0
    st, x, y, act, info = qp.solve(H, g, lb=np.array([-INF, 0.0]), ub=np.array([0.5, 1.0]))
    assert st == SOLVED
    assert np.allclose(x, [0.5, 1.0], atol=1e-15)
    assert list(act) == [AT_UPPER, AT_UPPER]
    assert np.allclose(y, -(H @ x + g), atol=1e-14) and np.all(y > 0)


@pytest.mark.skipif(REF is None, reason="no reference QP solver (qpsolvers/daqp) installed")
@pytest.mark.slow
def test_random_against_reference_and_kkt(qp):
    rng = np.random.default_rng(20240611)
    worst = dict(dx=0.0, stat=0.0, prim=0.0, comp=0.0, dual=0.0)
    n_ref = 0
    N = 1200
    for trial in range(N):
        p = random_problem(rng)
        st, x, y, act, info = qp.solve(**p)
        assert st == SOLVED, (trial, st)
        stat, prim, comp, dual = kkt_residuals(p, x, y, act)
        assert stat <= 1e-12 and prim <= 1e-10 and comp <= 1e-10 and dual == 0, (trial, stat, prim, comp, dual)
        for k, v in zip(("stat", "prim", "comp", "dual"), (stat, prim, comp, dual)):
            worst[k] = max(worst[k], v)
        xr = reference_solve(p)
        if xr is None:
            continue
        n_ref += 1
        dx = np.abs(x - xr).max() / max(1.0, np.abs(xr).max())
        worst["dx"] = max(worst["dx"], dx)
        assert dx <= 1e-8, (trial, dx)
    assert n_ref >= 0.98 * N
    print(f"\nreference={REF}  compared {n_ref}/{N}  worst: {worst}")


def test_multiplier_and_active_set_consistency(qp):
    rng = np.random.default_rng(7)
    for _ in range(200):
        p = random_problem(rng)
        st, x, y, act, info = qp.solve(**p)
        assert st == SOLVED
        n = len(x)
        meq = 0 if p["A"] is None else p["A"].shape[0]
        lb, ub = p["lb"], p["ub"]
        for i in range(n):
            if lb[i] == ub[i]:
                assert act[i] == FIXED
            elif act[i] == AT_LOWER:
                assert x[i] == pytest.approx(lb[i], abs=1e-12) and y[i] <= 0
            elif act[i] == AT_UPPER:
                assert x[i] == pytest.approx(ub[i], abs=1e-12) and y[i] >= 0
            else:
                assert act[i] == INACTIVE and y[i] == 0
        if p["C"] is not None:
            for j in range(p["C"].shape[0]):
                a = act[n + j]
                yj = y[n + meq + j]
                if a == INACTIVE:
                    assert yj == 0
                elif a == AT_LOWER:
                    assert yj <= 0
                elif a == AT_UPPER:
                    assert yj >= 0
        nact = np.sum(np.isin(act, (AT_LOWER, AT_UPPER))) + np.sum(act == FIXED) + meq - info.n_dep_eq
        assert info.n_active == nact


def test_infeasible_detected(qp):
    H = np.eye(3)
    g = np.zeros(3)
    # lb > ub, +inf lower bound, -inf upper bound
    assert qp.solve(H, g, lb=np.array([0, 1.0, 0]), ub=np.array([1, 0.5, 1.0]))[0] == INFEASIBLE
    assert qp.solve(H, g, lb=np.array([0, INF, 0]), ub=np.array([1, INF, 1.0]))[0] == INFEASIBLE
    assert qp.solve(H, g, ub=np.array([1, -INF, 1.0]))[0] == INFEASIBLE
    # c_lo > c_hi
    C = np.ones((1, 3))
    assert qp.solve(H, g, C=C, clo=np.array([1.0]), chi=np.array([0.0]))[0] == INFEASIBLE
    # equality incompatible with bounds
    box = dict(lb=np.zeros(3), ub=np.ones(3))
    assert qp.solve(H, g, A=C, b=np.array([3.5]), **box)[0] == INFEASIBLE
    assert qp.solve(H, g, A=C, b=np.array([3.0]), **box)[0] == SOLVED
    # two inconsistent equalities; dependent but consistent ones are fine
    A2 = np.array([[1.0, 1, 0], [2.0, 2, 0]])
    assert qp.solve(H, g, A=A2, b=np.array([1.0, 3.0]))[0] == INFEASIBLE
    st, x, y, act, info = qp.solve(H, g, A=A2, b=np.array([1.0, 2.0]))
    assert st == SOLVED and info.n_dep_eq == 1 and np.allclose(x, [0.5, 0.5, 0], atol=1e-14)
    # general rows contradicting each other / the box
    C2 = np.array([[1.0, 1, 0], [1.0, 1, 0]])
    assert qp.solve(H, g, C=C2, clo=np.array([1.0, -INF]), chi=np.array([INF, 0.0]))[0] == INFEASIBLE
    assert qp.solve(H, g, C=C, clo=np.array([3.1]), chi=np.array([INF]), **box)[0] == INFEASIBLE
    # fixed variable (lb == ub) contradicting an equality
    assert qp.solve(H, g, lb=np.array([1.0, 1, -INF]), ub=np.array([1.0, 1, INF]),
                    A=np.array([[1.0, 1, 0]]), b=np.array([1.0]))[0] == INFEASIBLE
    # zero constraint row: infeasible iff 0 outside [lo, hi]
    Z = np.zeros((1, 3))
    assert qp.solve(H, g, C=Z, clo=np.array([0.1]), chi=np.array([1.0]))[0] == INFEASIBLE
    assert qp.solve(H, g, C=Z, clo=np.array([-0.1]), chi=np.array([1.0]))[0] == SOLVED
    assert qp.solve(H, g, A=Z, b=np.array([1e-3]))[0] == INFEASIBLE


def test_random_infeasible_never_solved(qp):
    """A row a'x = b or a'x >= b pushed just outside the box (b above max a'x) is always
    INFEASIBLE; pulled just inside (b in [min a'x, max a'x]) it is SOLVED, KKT-exact."""
    rng = np.random.default_rng(99)
    for trial in range(600):
        p = random_problem(rng, mi=0, meq=0)
        n = len(p["g"])
        lb = np.where(np.isfinite(p["lb"]), p["lb"], -1.0)
        ub = np.where(np.isfinite(p["ub"]), p["ub"], 1.0)
        a = rng.standard_normal(n)
        hi = np.sum(np.where(a > 0, a * ub, a * lb))  # max of a'x over the box
        lo = np.sum(np.where(a > 0, a * lb, a * ub))  # min
        gap = 10.0 ** rng.uniform(-6, 0) * (1 + abs(hi))
        inner = hi - 10.0 ** rng.uniform(-6, 0) * (hi - lo)
        prob = dict(p, lb=lb, ub=ub)
        if trial % 2:
            out = dict(prob, A=a[None], b=np.array([hi + gap]))
            inside = dict(prob, A=a[None], b=np.array([inner]))
        else:
            out = dict(prob, C=a[None], clo=np.array([hi + gap]), chi=np.array([INF]))
            inside = dict(prob, C=a[None], clo=np.array([inner]), chi=np.array([INF]))
        assert qp.solve(**out)[0] == INFEASIBLE, trial
        st, x, y, act, info = qp.solve(**inside)
        assert st == SOLVED, (trial, st)
        stat, prim, comp, dual = kkt_residuals(inside, x, y, act)
        assert stat <= 1e-12 and prim <= 1e-10 and comp <= 1e-10 and dual == 0, (trial, stat, prim, comp)


def test_bad_input_and_not_convex(qp):
    H = np.eye(3)
    g = np.ones(3)
    for key, val in (("H", None), ("g", None), ("lb", None), ("ub", None), ("A", None),
                     ("b", None), ("C", None), ("clo", None), ("chi", None)):
        args = dict(H=H.copy(), g=g.copy(), lb=-np.ones(3), ub=np.ones(3), A=np.ones((1, 3)),
                    b=np.zeros(1), C=np.ones((2, 3)), clo=-np.ones(2), chi=np.ones(2))
        arr = args[key]
        arr.flat[arr.size // 2] = np.nan
        st, x, *_ = qp.solve(**args)
        assert st == BAD_INPUT, key
        assert np.all(x == 0)
    args = dict(H=H.copy(), g=g.copy())
    args["H"][1, 0] = INF
    assert qp.solve(**args)[0] == BAD_INPUT
    assert qp.solve(H, np.array([1.0, INF, 0]))[0] == BAD_INPUT
    assert qp.solve(H, g, C=np.array([[1.0, -INF, 0]]), clo=np.zeros(1))[0] == BAD_INPUT
    # the strict upper triangle is never read
    Hu = H.copy()
    Hu[0, 2] = np.nan
    assert qp.solve(Hu, g)[0] == SOLVED
    # indefinite / singular H
    assert qp.solve(np.diag([1.0, -1.0, 1.0]), g)[0] == NOT_CONVEX
    assert qp.solve(np.zeros((3, 3)), g)[0] == NOT_CONVEX
    v = np.array([1.0, 2.0, 3.0])
    assert qp.solve(np.outer(v, v), g)[0] == NOT_CONVEX


def test_max_iter_honoured(qp):
    rng = np.random.default_rng(3)
    n = 12
    H = np.eye(n) + 0.1 * np.ones((n, n))
    g = -10 * rng.uniform(1, 2, n)
    lb, ub = -np.ones(n), np.ones(n)
    st, x, y, act, info = qp.solve(H, g, lb=lb, ub=ub)
    assert st == SOLVED and info.iter >= 5
    full = info.iter
    for m in (1, 2, full - 1):
        st, x, y, act, info = qp.solve(H, g, lb=lb, ub=ub, max_iter=m)
        assert st == MAX_ITER and info.iter == m
        assert np.all(np.isfinite(x))
        # the MAX_ITER iterate is dual feasible with consistent multipliers
        assert np.abs(H @ x + g + y).max() < 1e-10
    assert qp.solve(H, g, lb=lb, ub=ub, max_iter=full)[0] == SOLVED


def test_warm_start(qp):
    """A sequence of nearly identical QPs (as in resolved-rate control): warm-started solves give
    the cold solution, mostly through the direct working-set solve (info.iter == 0), and take
    fewer steps; arbitrary warm-start content is harmless."""
    rng = np.random.default_rng(11)
    cold_it = warm_it = direct = total = 0
    for seq in range(30):
        p = random_problem(rng, n=9, meq=1, mi=2)
        act = None
        for step in range(10):
            q = dict(p, g=p["g"] + 1e-3 * rng.standard_normal(9), H=p["H"] + 1e-4 * np.eye(9))
            st, xc, yc, ac, ic = qp.solve(**q)
            assert st == SOLVED
            if act is not None:
                st, xw, yw, aw, iw = qp.solve(**q, active=act, warm=True)
                assert st == SOLVED
                assert np.abs(xw - xc).max() <= 1e-10 * (1 + np.abs(xc).max())
                assert np.abs(yw - yc).max() <= 1e-8 * (1 + np.abs(yc).max())
                stat, prim, comp, dual = kkt_residuals(q, xw, yw, aw)
                assert stat <= 1e-12 and prim <= 1e-10 and comp <= 1e-10 and dual == 0
                assert np.array_equal(aw, ac) or iw.iter > 0  # same optimal active set
                cold_it += ic.iter
                warm_it += iw.iter
                direct += iw.iter == 0
                total += 1
                ac = aw
            act = ac
        # garbage warm start
        junk = rng.integers(-3, 4, 9 + 2)
        st, xj, *_ = qp.solve(**p, active=junk, warm=True)
        st0, x0, *_ = qp.solve(**p)
        assert st == st0 == SOLVED and np.abs(xj - x0).max() <= 1e-10 * (1 + np.abs(x0).max())
    assert warm_it < cold_it / 3 and direct >= 0.7 * total
    print(f"\nGI steps over the sequences: cold {cold_it}, warm {warm_it}; direct {direct}/{total}")


def test_warm_start_exact_active_set_random(qp):
    """Warm start from the optimal active set of the same problem: the direct solve must
    reproduce the cold solution (KKT-exact), and a perturbed active set must still be safe."""
    rng = np.random.default_rng(12)
    direct = 0
    N = 400
    for trial in range(N):
        p = random_problem(rng)
        st, x, y, act, info = qp.solve(**p)
        assert st == SOLVED
        for k in range(2):
            a0 = act.copy()
            if k:
                flip = rng.random(len(a0)) < 0.3
                a0[flip] = rng.integers(-1, 3, int(flip.sum()))
            st2, x2, y2, act2, info2 = qp.solve(**p, active=a0, warm=True)
            assert st2 == SOLVED, (trial, k)
            assert np.abs(x2 - x).max() <= 1e-9 * (1 + np.abs(x).max()), (trial, k)
            stat, prim, comp, dual = kkt_residuals(p, x2, y2, act2)
            assert stat <= 1e-12 and prim <= 1e-10 and comp <= 1e-10 and dual == 0, (trial, k, stat, prim)
            direct += k == 0 and info2.iter == 0
    assert direct >= 0.9 * N


def test_degenerate_and_redundant(qp):
    """Duplicate constraints, constraints active with zero multiplier, fully fixed x."""
    rng = np.random.default_rng(5)
    n = 6
    H = np.eye(n)
    g = -np.arange(1.0, n + 1)
    lb, ub = np.zeros(n), np.full(n, 2.0)
    # general rows duplicating bounds and each other
    C = np.vstack([np.eye(n)[:3], np.eye(n)[:3], np.ones((2, n))])
    clo = np.full(8, -INF)
    chi = np.array([2.0, 2, 2, 2, 2, 2, 6, 6])
    st, x, y, act, info = qp.solve(H, g, lb=lb, ub=ub, C=C, clo=clo, chi=chi)
    assert st == SOLVED
    p = dict(H=H, g=g, lb=lb, ub=ub, A=None, b=None, C=C, clo=clo, chi=chi)
    assert max(kkt_residuals(p, x, y, act)[:3]) < 1e-12
    xr = reference_solve(p) if REF else None
    if xr is not None:
        assert np.allclose(x, xr, atol=1e-8)
    # weakly active: unconstrained optimum exactly on the bound
    st, x, y, act, info = qp.solve(H, -np.ones(n), lb=lb, ub=np.ones(n))
    assert st == SOLVED and np.allclose(x, 1, atol=1e-15) and np.all(np.abs(y) < 1e-14)
    # every variable fixed, plus redundant equalities
    xf = rng.standard_normal(n)
    A = rng.standard_normal((2, n))
    st, x, y, act, info = qp.solve(H, g, lb=xf, ub=xf, A=A, b=A @ xf)
    assert st == SOLVED and np.array_equal(x, xf) and info.n_dep_eq == 2
    # m_eq = n equalities determine x
    A = rng.standard_normal((n, n))
    st, x, *_ = qp.solve(H, g, A=A, b=A @ xf)
    assert st == SOLVED and np.allclose(x, xf, atol=1e-10)


def degenerate_problem(rng):
    """Feasible QP whose optimum is a highly degenerate point: many bounds and rows active at
    x_f with zero or positive multipliers, duplicated / scaled rows, rows equal to unit
    vectors (duplicating bounds), dependent equalities, and condition numbers up to ~1e8."""
    n = int(rng.integers(2, 16))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    H = (Q * 10.0 ** rng.uniform(-4, 4, n)) @ Q.T
    H = 0.5 * (H + H.T)
    xf = rng.uniform(-1, 1, n)
    lb, ub, yb = np.full(n, -INF), np.full(n, INF), np.zeros(n)
    for i in range(n):
        k = rng.integers(5)
        if k == 0:
            lb[i], ub[i], yb[i] = xf[i], xf[i] + rng.uniform(0, 1), -rng.uniform(0, 1) * rng.integers(2)
        elif k == 1:
            ub[i], yb[i] = xf[i], rng.uniform(0, 1) * rng.integers(2)
        elif k == 2:
            lb[i], ub[i] = xf[i] - rng.uniform(0, 1), xf[i] + rng.uniform(0, 1)
        elif k == 3 and rng.random() < 0.2:
            lb[i] = ub[i] = xf[i]
            yb[i] = rng.standard_normal()
    mi = int(rng.integers(0, 2 * n))
    C = rng.standard_normal((mi, n))
    for j in range(mi):
        if rng.random() < 0.3:
            C[j] = C[rng.integers(mi)] * rng.uniform(0.5, 2)
        if rng.random() < 0.1:
            C[j] = 0
            C[j, rng.integers(n)] = 1
    yi, clo, chi = np.zeros(mi), np.full(mi, -INF), np.full(mi, INF)
    for j in range(mi):
        k, cx = rng.integers(4), C[j] @ xf
        if k == 0:
            clo[j], yi[j] = cx, -rng.uniform(0, 1) * rng.integers(2)
        elif k == 1:
            chi[j], yi[j] = cx, rng.uniform(0, 1) * rng.integers(2)
        elif k == 2:
            clo[j], chi[j] = cx - rng.uniform(0, 1), cx + rng.uniform(0, 1)
    meq = int(min(rng.integers(0, 4), n))
    A = rng.standard_normal((meq, n))
    if meq > 1 and rng.random() < 0.3:
        A[1] = 2 * A[0]
    ye = rng.standard_normal(meq)
    g = -(H @ xf + yb + A.T @ ye + C.T @ yi)
    if rng.random() < 0.5:
        g = g + rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 1)
    return dict(H=H, g=g, lb=lb, ub=ub, A=A if meq else None, b=A @ xf if meq else None,
                C=C if mi else None, clo=clo if mi else None, chi=chi if mi else None)


def test_degenerate_random(qp):
    """Degenerate and redundant random problems: SOLVED, KKT at rounding level (primal
    residuals scaled by |x|), cold and warm-started alike, never cycling into MAX_ITER."""
    rng = np.random.default_rng(2718)
    max_steps = 0
    for trial in range(400):
        p = degenerate_problem(rng)
        st, x, y, act, info = qp.solve(**p)
        assert st == SOLVED, (trial, st, info.iter)
        max_steps = max(max_steps, info.iter)
        xs = 1 + np.abs(x).max() * np.sqrt(len(x))
        stat, prim, comp, dual = kkt_residuals(p, x, y, act)
        assert stat <= 1e-12 and prim / xs <= 1e-10 and comp / xs <= 1e-10 and dual == 0, \
            (trial, stat, prim, comp)
        st2, x2, y2, act2, info2 = qp.solve(**p, active=act, warm=True)
        assert st2 == SOLVED
        stat, prim, comp, dual = kkt_residuals(p, x2, y2, act2)
        assert stat <= 1e-12 and prim / xs <= 1e-10 and comp / xs <= 1e-10 and dual == 0
        if np.linalg.cond(p["H"]) < 1e6:
            assert np.abs(x2 - x).max() <= 1e-8 * xs
    print(f"\nmost steps in a degenerate solve: {max_steps}")


def test_ill_conditioned_lm(qp):
    """J'J + lambda I with tiny lambda (the LM loop near convergence)."""
    rng = np.random.default_rng(21)
    for lam in (1e-6, 1e-8, 1e-10):
        for _ in range(20):
            Jm = rng.standard_normal((6, 9))
            H = Jm.T @ Jm + lam * np.eye(9)
            g = -Jm.T @ rng.standard_normal(6)
            lb, ub = np.full(9, -0.1), np.full(9, 0.1)
            A = rng.standard_normal((1, 9))
            p = dict(H=H, g=g, lb=lb, ub=ub, A=A, b=np.zeros(1), C=None, clo=None, chi=None)
            st, x, y, act, info = qp.solve(**p)
            assert st == SOLVED
            stat, prim, comp, dual = kkt_residuals(p, x, y, act)
            assert stat < 1e-12 and prim < 1e-10 and comp < 1e-10 and dual == 0


def test_float_build_agrees(qp, qpf):
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(300):
        n = int(rng.integers(2, 15))
        M = rng.standard_normal((n, n))
        H = M @ M.T / n + np.eye(n)  # well conditioned
        p = random_problem(rng, n=n)
        p["H"] = H
        st, x, *_ = qp.solve(**p)
        stf, xf, *_ = qpf.solve(**{k: (None if v is None else np.asarray(v, np.float32)) for k, v in p.items()})
        assert st == SOLVED and stf == SOLVED
        err = np.abs(xf - x).max() / max(1.0, np.abs(x).max())
        worst = max(worst, err)
        assert err < 1e-4
    print(f"\nfloat vs double worst relative difference {worst:.2e}")


def test_two_workspaces_interleaved(qp):
    """Reentrancy: two problems solved with separate workspaces give the isolated results."""
    rng = np.random.default_rng(8)
    p1, p2 = random_problem(rng, n=10), random_problem(rng, n=10)
    r1, r2 = qp.solve(**p1), qp.solve(**p2)
    for _ in range(3):
        assert np.array_equal(qp.solve(**p1)[1], r1[1]) and np.array_equal(qp.solve(**p2)[1], r2[1])


DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include "ccik_qp.h"
/* Reads problems from argv[1] and writes status, iter, x, y for each to argv[2].
 * Every buffer is malloc'ed at its exact size so ASan sees any out-of-bounds access. */
static double *rd(FILE *f, int m, int present) {
  double *a;
  if (!present) return NULL;
  a = malloc(sizeof(double) * (size_t)(m > 0 ? m : 1));
  if (m > 0 && fread(a, sizeof(double), (size_t)m, f) != (size_t)m) exit(3);
  return a;
}
int main(int argc, char **argv) {
  FILE *f = fopen(argv[1], "rb"), *o = fopen(argv[2], "wb");
  int hdr[5];
  if (!f || !o || argc < 3) return 2;
  while (fread(hdr, sizeof(int), 5, f) == 5) {
    int n = hdr[0], me = hdr[1], mi = hdr[2], mask = hdr[3], warm = hdr[4], st;
    double *H = rd(f, n * n, 1), *g = rd(f, n, mask & 1), *lb = rd(f, n, mask & 2), *ub = rd(f, n, mask & 4);
    double *A = rd(f, me * n, me > 0), *b = rd(f, me, me > 0), *C = rd(f, mi * n, mi > 0);
    double *lo = rd(f, mi, mi > 0), *hi = rd(f, mi, mi > 0);
    double *x = malloc(sizeof(double) * (size_t)n), *y = malloc(sizeof(double) * (size_t)(n + me + mi));
    int *act = malloc(sizeof(int) * (size_t)(n + mi));
    double *w = malloc(sizeof(double) * ccik_qp_work_size(n, me, mi));
    int *iw = malloc(sizeof(int) * ccik_qp_iwork_size(n, me, mi));
    ccik_qp_info info;
    if (fread(act, sizeof(int), (size_t)(n + mi), f) != (size_t)(n + mi)) return 4;
    st = ccik_qp_solve_ex(n, me, mi, H, g, lb, ub, A, b, C, lo, hi, x, &info, w, iw, 0, y, act, warm);
    fwrite(&st, sizeof(int), 1, o);
    fwrite(&info.iter, sizeof(int), 1, o);
    fwrite(x, sizeof(double), (size_t)n, o);
    fwrite(y, sizeof(double), (size_t)(n + me + mi), o);
    free(H); free(g); free(lb); free(ub); free(A); free(b); free(C); free(lo); free(hi);
    free(x); free(y); free(act); free(w); free(iw);
  }
  fclose(f);
  fclose(o);
  return 0;
}
"""


@pytest.mark.slow
def test_sanitizers(build_dir, qp):
    san = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all", "-g", "-O1"]
    probe = build_dir / "probe.c"
    probe.write_text("int main(void){return 0;}\n")
    exe = build_dir / "probe"
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0", UBSAN_OPTIONS="print_stacktrace=1")
    if _run([CC, *san, str(probe), "-o", str(exe)]).returncode != 0 or _run([str(exe)], env=env).returncode != 0:
        pytest.skip("address/undefined sanitizer runtime not available")
    drv = build_dir / "driver.c"
    drv.write_text(DRIVER)
    exe = build_dir / "driver_san"
    r = _run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", *san, f"-I{CSRC}", str(drv), str(SRC),
              "-o", str(exe), "-lm"])
    assert r.returncode == 0, r.stderr
    rng = np.random.default_rng(1234)
    blob = bytearray()
    expect = []
    for t in range(300):
        p = random_problem(rng)
        if t % 10 == 0:  # also exercise NULL bounds/gradient, infeasible and bad input paths
            p["lb"] = None if t % 20 == 0 else p["lb"]
            p["g"] = None if t % 30 == 0 else p["g"]
        if t % 17 == 0:  # lb > ub (or ub = -inf)
            p["ub"] = p["ub"].copy()
            lb0 = p["lb"][0] if p["lb"] is not None else -INF
            p["ub"][0] = lb0 - 5.0 if np.isfinite(lb0) else -INF
        if t % 23 == 0:
            p["H"] = p["H"].copy()
            p["H"][-1, 0] = np.nan
        warm = t % 3 == 0
        n = p["H"].shape[0]
        me = 0 if p["A"] is None else p["A"].shape[0]
        mi = 0 if p["C"] is None else p["C"].shape[0]
        mask = (p["g"] is not None) | (p["lb"] is not None) << 1 | (p["ub"] is not None) << 2
        if t % 3 == 1:  # the optimal active set: exercises the direct warm-start solve
            act0 = qp.solve(**p)[3].astype(np.int32)
            warm = True
        else:  # an arbitrary one (used when warm)
            act0 = np.array([(k * 7 + 3) % 3 - 1 for k in range(n + mi)], np.int32)
        blob += struct.pack("5i", n, me, mi, mask, int(warm))
        for key in ("H", "g", "lb", "ub", "A", "b", "C", "clo", "chi"):
            if p[key] is not None:
                blob += np.ascontiguousarray(p[key], np.float64).tobytes()
        blob += act0.tobytes()
        expect.append((n + me + mi, qp.solve(**p, active=act0, warm=warm)))
    fin, fout = build_dir / "san_in.bin", build_dir / "san_out.bin"
    fin.write_bytes(bytes(blob))
    r = _run([str(exe), str(fin), str(fout)], env=env, timeout=120)
    assert r.returncode == 0, r.stderr[-4000:]
    assert "runtime error" not in r.stderr and "ERROR: AddressSanitizer" not in r.stderr, r.stderr[-4000:]
    out = fout.read_bytes()
    pos = 0
    statuses = set()
    for ny, (st, x, y, act, info) in expect:
        n = len(x)
        s, it = struct.unpack_from("2i", out, pos)
        pos += 8
        xs = np.frombuffer(out, np.float64, n, pos)
        pos += 8 * n
        ys = np.frombuffer(out, np.float64, ny, pos)
        pos += 8 * ny
        assert s == st
        statuses.add(s)
        assert np.allclose(xs, x, rtol=1e-9, atol=1e-9)
        assert np.allclose(ys, y, rtol=1e-7, atol=1e-7)
    assert pos == len(out)
    assert {SOLVED, INFEASIBLE, BAD_INPUT} <= statuses


@pytest.mark.slow
def test_no_uninitialized_reads_valgrind(build_dir, qp):
    """The workspace is never read before written (memcheck sees heap buffers left
    uninitialized by the driver), so results cannot depend on its previous content."""
    vg = shutil.which("valgrind")
    if vg is None:
        pytest.skip("valgrind not installed")
    drv = build_dir / "driver.c"
    drv.write_text(DRIVER)
    exe = build_dir / "driver_plain"
    r = _run([CC, "-std=c99", "-O2", "-g", f"-I{CSRC}", str(drv), str(SRC), "-o", str(exe), "-lm"])
    assert r.returncode == 0, r.stderr
    rng = np.random.default_rng(4321)
    blob = bytearray()
    for t in range(150):
        p = random_problem(rng)
        n, me = p["H"].shape[0], 0 if p["A"] is None else p["A"].shape[0]
        mi = 0 if p["C"] is None else p["C"].shape[0]
        act0 = qp.solve(**p)[3].astype(np.int32) if t % 2 else np.zeros(n + mi, np.int32)
        blob += struct.pack("5i", n, me, mi, 7, t % 2)
        for key in ("H", "g", "lb", "ub", "A", "b", "C", "clo", "chi"):
            if p[key] is not None:
                blob += np.ascontiguousarray(p[key], np.float64).tobytes()
        blob += act0.tobytes()
    fin, fout = build_dir / "vg_in.bin", build_dir / "vg_out.bin"
    fin.write_bytes(bytes(blob))
    r = _run([vg, "--error-exitcode=3", "--quiet", str(exe), str(fin), str(fout)], timeout=120)
    if r.returncode != 0 and "valgrind" in r.stderr and "ERROR SUMMARY" not in r.stderr and \
            "uninitialised" not in r.stderr and "Invalid" not in r.stderr:
        pytest.skip(f"valgrind does not run here: {r.stderr[-300:]}")
    assert r.returncode == 0, r.stderr[-4000:]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v", "-s"]))


@pytest.mark.slow
@pytest.mark.skipif(_cc() is None, reason="no C compiler")
def test_bench_qp_converts_matrices_for_osqp(capsys):
    """`ccik bench qp` hands OSQP sparse matrices: no qpsolvers SparseConversionWarning."""
    import warnings

    from qpsolvers.warnings import SparseConversionWarning

    from ccik.bench.qp import main

    with warnings.catch_warnings():
        warnings.simplefilter("error", SparseConversionWarning)
        assert main(["--problems", "20", "--reps", "1", "--runs", "1", "--py-problems", "5"]) == 0
    out = capsys.readouterr().out
    assert "qpsolvers osqp" in out and "Warning" not in out
