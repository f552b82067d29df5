"""The default controller step in compiled C: csrc/ccik_rr.c (the formulation) + csrc/ccik_qp.c
(the exact dense QP), built once per process like the model kernels (ccik.compiled).

One ctypes call per step does FK + Jacobian (the model's own compiled kernel, called through its
function pointer), builds both stages of the QP (ccik.control.formulation), solves them exactly,
projects onto the limits and writes q⁺, δq, pressures (affine maps) and the task error into one
output buffer. The generated C controller (ccik_controller.c) calls the same ccik_rr_step.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
from pathlib import Path

import numpy as np

from ..compiled import load_c_library

CSRC = Path(__file__).resolve().parent.parent / "csrc"

# Glue for Python only: FK + J through the model kernel's function pointer, then ccik_rr_step,
# then q+ = q + dq and the pressures, all on buffers set up once. Nonlinear (polynomial) maps:
# the pressure-rate box at q and the pressures of q+ in C too (ActuatorMaps), as ccik.actuators
# and ccik.control.limits compute them.
GLUE = r"""
#include <math.h>
typedef int (*ccik_fkj_fn)(const double *, const double *, double *, double *);
typedef struct {
    const ccik_rr_problem *pb;
    double *work; int *iwork;
    const double *q, *geometry;
    double *T, *J;
    const double *T_meas;            /* NULL: use the model's T */
    const double *ref;
    double *out;                     /* q_next (n), dq (n), pressures (n), err (6) */
    int *info;                       /* status, flags, iterations, model rc */
    const double *p_ref, *inv_gain, *L0; /* affine pressures: p = (q+ - L0) inv_gain + p_ref */
    ccik_fkj_fn fkj;
    int has_pressure;                /* 1: affine maps (above); 2: per-actuator maps (below) */
    /* per-actuator maps (has_pressure 2), as ccik.actuators: deg 0 no map, -1 affine
     * (coef[0] = gain), K >= 1 a polynomial l - L0 = sum_k coef[k-1] (p - p_ref)^k */
    const int *map_deg;
    const double *map_coef;          /* n x CCIK_MAP_MAX */
    const double *p_lo, *p_hi, *p_step; /* pressure limits [Pa], pdot_max dt [Pa] (inf: none) */
    const double *rate_lo0, *rate_hi0;  /* the static rate box [m] (the other rate limits) */
    double *rate_lo, *rate_hi;          /* the problem's rate box, rewritten here (dyn_rate) */
    int dyn_rate;                       /* 1: the pressure-rate box depends on q (nonlinear maps) */
} ccik_rr_args;

#define CCIK_MAP_MAX 10

/* The maps of ccik.actuators in the same floating-point operations (Horner as numpy's
 * polyval, the safeguarded Newton inverse of PolynomialActuator.pressure): same results. */
static double map_ext(const double *c, int K, double x)
{
    double acc = c[K - 1];
    int k;
    for (k = K - 2; k >= 0; --k) acc = c[k] + acc * x;
    return 0.0 + acc * x;
}

static double map_slope(const double *c, int K, double x)
{
    double acc = (double)K * c[K - 1];
    int k;
    for (k = K - 2; k >= 0; --k) acc = (double)(k + 1) * c[k] + acc * x;
    return acc;
}

static double map_pressure(const double *c, int K, double p0, double lo, double hi, double t)
{
    double e_lo = map_ext(c, K, lo - p0), e_hi = map_ext(c, K, hi - p0), a = lo, b = hi, p, f, p_new;
    int it;
    if (t <= e_lo) return lo + (t - e_lo) / map_slope(c, K, lo - p0);
    if (t >= e_hi) return hi + (t - e_hi) / map_slope(c, K, hi - p0);
    p = lo + (hi - lo) * (t - e_lo) / (e_hi - e_lo);
    for (it = 0; it < 100; ++it) {
        double ap, m;
        f = map_ext(c, K, p - p0) - t;
        if (f > 0) b = p; else a = p;
        p_new = p - f / map_slope(c, K, p - p0);
        if (!(a < p_new && p_new < b)) p_new = 0.5 * (a + b);
        ap = fabs(p);
        m = ap > 1.0 ? ap : 1.0;
        if (fabs(p_new - p) <= 1e-15 * m || b - a <= 1e-15 * m) { p = p_new; break; }
        p = p_new;
    }
    return p;
}

/* limits._extension: the map continued linearly beyond the pressure limits */
static double map_ext_cont(const double *c, int K, double p0, double lo, double hi, double p)
{
    double inside = p < lo ? lo : (p > hi ? hi : p);
    double e = map_ext(c, K, inside - p0);
    double a = p < lo ? (p - lo) * map_slope(c, K, lo - p0) : 0.0;
    double b = p > hi ? (p - hi) * map_slope(c, K, hi - p0) : 0.0;
    return e + a + b;
}

static double actuator_pressure(const ccik_rr_args *a, int j, double x)
{
    const double *c = a->map_coef + CCIK_MAP_MAX * j;
    if (a->map_deg[j] < 0) return a->p_ref[j] + x / c[0];
    return map_pressure(c, a->map_deg[j], a->p_ref[j], a->p_lo[j], a->p_hi[j], x);
}

/* rate box at q: the static one intersected with the pressure-rate box (limits.PressureRateLimit) */
static void pressure_rate_box(const ccik_rr_args *a, int n)
{
    int j;
    for (j = 0; j < n; ++j) {
        double lo = -HUGE_VAL, hi = HUGE_VAL, step = a->p_step[j];
        int K = a->map_deg[j];
        const double *c = a->map_coef + CCIK_MAP_MAX * j;
        if (K != 0 && step - step == 0) {
            if (K < 0) {
                lo = -c[0] * step;
                hi = c[0] * step;
            } else {
                double e = a->q[j] - a->L0[j], p = actuator_pressure(a, j, e), v;
                v = map_ext_cont(c, K, a->p_ref[j], a->p_lo[j], a->p_hi[j], p - step) - e;
                lo = v < 0.0 ? v : 0.0;
                v = map_ext_cont(c, K, a->p_ref[j], a->p_lo[j], a->p_hi[j], p + step) - e;
                hi = v > 0.0 ? v : 0.0;
            }
        }
        a->rate_lo[j] = a->rate_lo0[j] > lo ? a->rate_lo0[j] : lo;
        a->rate_hi[j] = a->rate_hi0[j] < hi ? a->rate_hi0[j] : hi;
    }
}

int ccik_rr_call(const ccik_rr_args *a, int has_orientation, int use_meas)
{
    const int n = a->pb->n;
    double *qn = a->out, *dq = a->out + n, *p = a->out + 2 * n, *err = a->out + 3 * n;
    int i, rc, st;
    for (i = 0; i < n; ++i)
        if (!(a->q[i] > 0) || a->q[i] - a->q[i] != 0) { a->info[0] = -1; return -1; }
    if (a->dyn_rate) pressure_rate_box(a, n);
    rc = a->fkj(a->q, a->geometry, a->T, a->J);
    a->info[3] = rc;
    if (rc) {
        ccik_rr_hold(a->pb, a->work, a->q, dq, a->info + 1);
        for (i = 0; i < 6; ++i) err[i] = 0;
        a->info[2] = 0;
        st = 4;
    } else {
        st = ccik_rr_step(a->pb, a->work, a->iwork, a->q, use_meas ? a->T_meas : a->T, a->J, a->ref,
                          has_orientation, dq, err, a->info + 1, a->info + 2);
    }
    for (i = 0; i < n; ++i) qn[i] = a->q[i] + dq[i];
    if (a->has_pressure == 1)
        for (i = 0; i < n; ++i) p[i] = (qn[i] - a->L0[i]) * a->inv_gain[i] + a->p_ref[i];
    else if (a->has_pressure == 2)  /* robot.pressures_from_lengths(q+, allow_outside_limits=True) */
        for (i = 0; i < n; ++i) p[i] = actuator_pressure(a, i, qn[i] - a->L0[i]);
    a->info[0] = st;
    return st;
}
"""

STATUS = {0: "solved", 1: "max_iter", 2: "infeasible", 3: "error", 4: "model_error", 5: "error"}
SECONDARY = {"lexicographic": 0, "nullspace": 1, "weighted": 2}
OUTSIDE, POSTURE_SKIPPED = 1, 2



def library_source() -> str:
    """One translation unit: ccik_real.h, ccik_qp.h/.c, ccik_rr.h/.c and the glue (the hash of
    the text is the cache key, so any edit rebuilds)."""
    parts = []
    for name in ("ccik_real.h", "ccik_qp.h", "ccik_qp.c", "ccik_rr.h", "ccik_rr.c"):
        text = (CSRC / name).read_text()
        text = "\n".join(line for line in text.splitlines()
                         if not line.strip().startswith(('#include "ccik_real.h"', '#include "ccik_qp.h"',
                                                         '#include "ccik_rr.h"')))
        parts.append(f"/* ---- {name} ---- */\n{text}")
    return "\n".join(parts) + "\n" + GLUE


def _declare(lib) -> None:
    lib.ccik_rr_call.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    lib.ccik_rr_call.restype = ctypes.c_int
    for f in (lib.ccik_rr_work_size, lib.ccik_rr_iwork_size):
        f.argtypes, f.restype = [ctypes.c_int] * 3, ctypes.c_size_t


def load_library():
    """The compiled step library, or None without a C compiler (or with $CCIK_NO_COMPILE), or
    if it does not build (the controller then falls back to OSQP with a warning)."""
    return load_c_library("ccik_rr", lambda: (library_source(), ()), _declare, quiet=True)


def source_digest() -> str:
    return hashlib.sha256(library_source().encode()).hexdigest()[:16]


class _Problem(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("n_groups", ctypes.c_int), ("group_ptr", ctypes.c_void_p),
                ("group_idx", ctypes.c_void_p), ("group_rhs", ctypes.c_void_p), ("m_rows", ctypes.c_int),
                ("C", ctypes.c_void_p), ("c_lo", ctypes.c_void_p), ("c_hi", ctypes.c_void_p)] + \
               [(k, ctypes.c_double) for k in ("dt", "gain", "orientation_gain", "position_weight",
                                               "orientation_weight", "damping", "rest_weight")] + \
               [(k, ctypes.c_void_p) for k in ("q_rest", "q_lo", "q_hi", "rate_lo", "rate_hi", "scale")] + \
               [("max_iter", ctypes.c_int), ("secondary", ctypes.c_int), ("posture_gain", ctypes.c_double)]


class _Args(ctypes.Structure):
    _fields_ = [(k, ctypes.c_void_p) for k in ("pb", "work", "iwork", "q", "geometry", "T", "J", "T_meas", "ref",
                                               "out", "info", "p_ref", "inv_gain", "L0", "fkj")] + \
               [("has_pressure", ctypes.c_int)] + \
               [(k, ctypes.c_void_p) for k in ("map_deg", "map_coef", "p_lo", "p_hi", "p_step", "rate_lo0",
                                               "rate_hi0", "rate_lo", "rate_hi")] + \
               [("dyn_rate", ctypes.c_int)]


MAP_MAX = 10  # CCIK_MAP_MAX: ccik.actuators.MAX_COEFFICIENTS


def compiled_maps(robot, limits, dt: float):
    """The per-actuator map data of the C step (GLUE: has_pressure 2, dyn_rate), or None when the
    step cannot compute the rate box itself: a dynamic limit other than the robot's own
    pressure-rate limit. Returns a dict of arrays, dyn_rate (the rate box
    depends on q) and pressures (every actuator has a map: the step writes the pressures)."""
    from .limits import PressureRateLimit

    maps = robot.actuators
    if any(not isinstance(lim, PressureRateLimit) for lim in limits.dynamic):
        return None
    n = len(maps)
    deg = np.zeros(n, np.intc)
    coef = np.zeros((n, MAP_MAX))
    for j, a in enumerate(maps):
        if a is None:
            continue
        if a.is_affine:
            deg[j], coef[j, 0] = -1, a.gain
        else:
            if len(a.coefficients) > MAP_MAX:
                return None
            deg[j] = len(a.coefficients)
            coef[j, :deg[j]] = a.coefficients
    rate = np.array([math.inf if a is None else a.pressure_rate_limit for a in maps])
    get = lambda f: np.array([0.0 if a is None else f(a) for a in maps])  # noqa: E731
    return dict(deg=deg, coef=coef, p_ref=get(lambda a: a.reference_pressure), p_lo=get(lambda a: a.pressure_limits[0]),
                p_hi=get(lambda a: a.pressure_limits[1]), p_step=rate * dt, dyn_rate=bool(limits.dynamic),
                pressures=all(a is not None for a in maps))


class CompiledStep:
    """Buffers and the prebuilt call of one controller (not shared between threads: the
    controller holds a lock around `run`)."""

    def __init__(self, lib, model, weights, limits, scale, dt: float, secondary: str, max_iter: int = 0,
                 pressure=None, maps=None):
        n = model.n_actuators
        self.n = n
        self._keep = []  # every array the C side points to

        def arr(a, dtype=np.float64):
            a = np.array(a, dtype=dtype, order="C", copy=True)  # the C side's own copy
            self._keep.append(a)
            return a

        def ptr(a):
            return a.ctypes.data

        groups = limits.groups
        gptr = arr(np.cumsum([0] + [len(G) for G in groups]), np.intc)
        gidx = arr(np.concatenate(groups) if groups else np.zeros(0), np.intc)
        grhs = arr(limits.b)
        C, c_lo, c_hi = arr(limits.C), arr(limits.c_lo), arr(limits.c_hi)
        w = weights
        vecs = [arr(v) for v in (w.q_rest, limits.pos_lo, limits.pos_hi, limits.rate_lo, limits.rate_hi, scale)]
        k, m = len(groups), C.shape[0]
        self.problem = _Problem(n, k, ptr(gptr), ptr(gidx), ptr(grhs), m, ptr(C), ptr(c_lo), ptr(c_hi),
                                dt, w.gain, w.orientation_gain, w.position_weight, w.orientation_weight,
                                w.damping, w.rest_weight, *(ptr(v) for v in vecs), int(max_iter),
                                SECONDARY[secondary], w.posture_gain)
        self.rate_lo, self.rate_hi = vecs[3], vecs[4]  # rewritten per step for dynamic limits
        self.work = arr(np.zeros(lib.ccik_rr_work_size(n, k, m)))
        self.iwork = arr(np.zeros(lib.ccik_rr_iwork_size(n, k, m)), np.intc)
        self.q = arr(np.zeros(n))
        self.T, self.J = arr(np.zeros((4, 4))), arr(np.zeros((6, n)))
        self.T_meas = arr(np.zeros((4, 4)))
        self.ref = arr(np.zeros(18))
        self.ref_p, self.ref_v, self.ref_R, self.ref_w = (self.ref[0:3], self.ref[3:6], self.ref[6:15].reshape(3, 3),
                                                          self.ref[15:18])
        self.out = arr(np.zeros(3 * n + 6))
        self.info = arr(np.zeros(4), np.intc)
        # pressure: affine maps (p_ref, inv_gain, L0); maps: compiled_maps(...) (any maps)
        has_p = 1 if pressure is not None else 2 if maps is not None and maps["pressures"] else 0
        if maps is not None:
            p_ref, inv_gain, L0 = arr(maps["p_ref"]), arr(np.zeros(n)), arr(model.robot.rest_lengths)
        else:
            p_ref, inv_gain, L0 = (arr(v) for v in (pressure if has_p else (np.zeros(n),) * 3))
        m = maps or dict(deg=np.zeros(n, np.intc), coef=np.zeros((n, MAP_MAX)), p_lo=np.zeros(n), p_hi=np.zeros(n),
                         p_step=np.zeros(n), dyn_rate=False)
        deg, coef = arr(m["deg"], np.intc), arr(m["coef"])
        p_lo, p_hi, p_step = arr(m["p_lo"]), arr(m["p_hi"]), arr(m["p_step"])
        rate_lo0, rate_hi0 = arr(limits.rate_lo), arr(limits.rate_hi)
        self.dyn_rate = bool(m["dyn_rate"])
        kern = model._kernels
        fkj = ctypes.cast(kern.fk_jacobian, ctypes.c_void_p).value
        self.args = _Args(ctypes.addressof(self.problem), ptr(self.work), ptr(self.iwork), ptr(self.q),
                          ptr(arr(model.geometry)), ptr(self.T), ptr(self.J), ptr(self.T_meas), ptr(self.ref),
                          ptr(self.out), ptr(self.info), ptr(p_ref), ptr(inv_gain), ptr(L0), fkj, has_p,
                          ptr(deg), ptr(coef), ptr(p_lo), ptr(p_hi), ptr(p_step), ptr(rate_lo0), ptr(rate_hi0),
                          ptr(self.rate_lo), ptr(self.rate_hi), int(self.dyn_rate))
        call, ap = lib.ccik_rr_call, ctypes.byref(self.args)
        # Closures on prebuilt arguments: ctypes' fastest call path (as in ccik.model).
        self.run_position = lambda: call(ap, 0, 0)  # noqa: E731
        self.run_pose = lambda: call(ap, 1, 0)  # noqa: E731
        self.run_position_meas = lambda: call(ap, 0, 1)  # noqa: E731
        self.run_pose_meas = lambda: call(ap, 1, 1)  # noqa: E731

    def reset(self):
        """Forget the warm-start active sets."""
        self.iwork[:] = 0
