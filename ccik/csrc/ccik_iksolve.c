/*
 * ccik_iksolve.c -- a CPython extension for solve_ik on position targets: one C call from Python
 * runs the whole restart loop (ccik_batch_ik_solve of ccik_batch.c over one target, each run the
 * same ccik_ik_solve that every other path calls, through pointers handed in at set-up), the
 * clip of q to the limits and the affine pressures.  Built at first use (ccik/ik/compiled.py, bound_solver);
 * without Python headers or a compiler solve_ik keeps its Python loop.
 *
 * Only the common case is handled: the target a float64 (3,) array (any stride) of finite entries well inside
 * solve_ik's far-target distance, q0 None or a float64 (n,) finite array within rounding
 * (Q0_TOL) of the limits, and no sum rows when q0 is given.  For anything else solve() returns
 * None and the caller takes its Python path, which validates the input, writes the notes of its
 * status and raises its errors.  Options are validated once by the caller and frozen in a Plan
 * (options, restart starts drawn from numpy.random.default_rng(seed), time limit).
 *
 * Thread safety: a Solver's buffers are written on every call.  ccik keeps one Solver per model
 * and thread (ccik/ik/context.py); a call copies its inputs into the Solver before it releases
 * the GIL for the solve, and builds its outputs after taking it back.  A Plan is read only.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "ccik_batch.h"

typedef long (*batch_fn)(ccik_ik_solve_fn, const ccik_ik_problem *, const ccik_batch_targets *,
                         const ccik_ik_options *, long, long, const ccik_batch_results *, double *, int *,
                         double *);

/* ------------------------------------------------------------------------------------------ */

typedef struct {
    PyObject_HEAD
    ccik_ik_options opt;
    PyObject *starts;        /* float64 (n_starts - 1, n) array kept alive */
    PyObject *weights;       /* float64 (n_starts,) zeros: position targets have no weight */
    int n_starts;
    double time_limit;       /* s */
} Plan;

static void plan_dealloc(Plan *self) {
    Py_XDECREF(self->starts);
    Py_XDECREF(self->weights);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyTypeObject PlanType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "ccik_iksolve.Plan",
    .tp_basicsize = sizeof(Plan),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_dealloc = (destructor)plan_dealloc,
    .tp_doc = "validated solve_ik options, frozen for ccik_iksolve.Solver.solve",
};

/* Copy a float64 1-D array of n finite entries (any stride) into dst; 0 if it is not one. */
static int read_finite(PyObject *o, npy_intp n, double *dst) {
    PyArrayObject *a;
    const char *src;
    npy_intp i, stride;
    if (!PyArray_CheckExact(o)) return 0;
    a = (PyArrayObject *)o;
    if (PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != n ||
        !PyArray_ISALIGNED(a) || PyArray_ISBYTESWAPPED(a)) return 0;
    src = (const char *)PyArray_DATA(a);
    stride = PyArray_STRIDE(a, 0);
    for (i = 0; i < n; ++i) {
        double x = *(const double *)(src + i * stride);
        if (x - x != 0.0) return 0;
        dst[i] = x;
    }
    return 1;
}

static int c_float64(PyObject *o, int ndim, npy_intp size) {
    PyArrayObject *a;
    if (!PyArray_CheckExact(o)) return 0;
    a = (PyArrayObject *)o;
    return PyArray_TYPE(a) == NPY_DOUBLE && PyArray_NDIM(a) == ndim && PyArray_SIZE(a) == size &&
           PyArray_ISCARRAY_RO(a) && !PyArray_ISBYTESWAPPED(a);
}

/* plan(max_iter, tol_position, tol_orientation, posture_weight, step_tol, posture_tol, polish_tol,
 *      lambda0, posture_max_iter, starts (restarts, n) float64, time_limit) */
static PyObject *make_plan(PyObject *mod, PyObject *args) {
    ccik_ik_options o;
    PyObject *starts;
    double time_limit;
    Plan *self;
    npy_intp dims[1];
    (void)mod;
    if (!PyArg_ParseTuple(args, "idddddddiO!d", &o.max_iter, &o.tol_position, &o.tol_orientation,
                          &o.posture_weight, &o.step_tol, &o.posture_tol, &o.polish_tol, &o.lambda0,
                          &o.posture_max_iter, &PyArray_Type, &starts, &time_limit)) return NULL;
    if (PyArray_TYPE((PyArrayObject *)starts) != NPY_DOUBLE || PyArray_NDIM((PyArrayObject *)starts) != 2 ||
        !PyArray_ISCARRAY_RO((PyArrayObject *)starts) || PyArray_DIM((PyArrayObject *)starts, 0) > 1000000) {
        PyErr_SetString(PyExc_ValueError, "starts must be a contiguous float64 (restarts, n) array");
        return NULL;
    }
    self = PyObject_New(Plan, &PlanType);
    if (!self) return NULL;
    self->opt = o;
    self->n_starts = 1 + (int)PyArray_DIM((PyArrayObject *)starts, 0);
    self->time_limit = time_limit;
    Py_INCREF(starts);
    self->starts = starts;
    dims[0] = self->n_starts;
    self->weights = PyArray_ZEROS(1, dims, NPY_DOUBLE, 0);
    if (!self->weights) { Py_DECREF(self); return NULL; }
    return (PyObject *)self;
}

/* ------------------------------------------------------------------------------------------ */

typedef struct {
    PyObject_HEAD
    ccik_ik_solve_fn solve;
    batch_fn batch;
    ccik_ik_problem pb;      /* fkj: the position-target FK + Jacobian */
    PyObject *keep;          /* the Python objects that own every array below */
    npy_intp n;
    const double *q_rest;    /* default posture and first start [m] */
    double *work, *qstart, *qrun, *qbest;
    int *iwork;
    int affine;              /* pressures p = ref + (q - L0) / gain, clipped to [p_lo, p_hi] */
    const double *L0, *gain, *pref, *p_lo, *p_hi;
    double near_sq;          /* |p|^2 below which a target is certainly not a far one [m^2] */
    double q0_tol;           /* m: a q0 moved by more than this by the clip takes the Python path */
} Solver;

static void solver_dealloc(Solver *self) {
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* solve(target, q0, plan) -> (q, pressures or None, status, iterations, attempts, singular,
 * time_limited, position_error), or None when the call is not the common case above. */
static PyObject *solver_solve(Solver *self, PyObject *const *args, Py_ssize_t nargs) {
    const double *start;
    double pd[3];
    Plan *plan;
    ccik_batch_targets tg;
    ccik_batch_results res;
    int status = 0, iterations = 0, attempts = 0, singular = 0, limited = 0;
    double pe = NAN, oe = NAN;
    npy_intp i, n = self->n, dims[1];
    PyObject *q, *pr = NULL, *out;
    if (nargs != 3 || Py_TYPE(args[2]) != &PlanType) {
        PyErr_SetString(PyExc_TypeError, "solve(target, q0, plan)");
        return NULL;
    }
    plan = (Plan *)args[2];
    if (!read_finite(args[0], 3, pd)) Py_RETURN_NONE;
    if (!(pd[0] * pd[0] + pd[1] * pd[1] + pd[2] * pd[2] < self->near_sq)) Py_RETURN_NONE;
    start = self->q_rest;
    if (args[1] != Py_None) {
        if (self->pb.m_eq > 0 || !read_finite(args[1], n, self->qstart)) Py_RETURN_NONE;
        for (i = 0; i < n; ++i) {
            double c = clip(self->qstart[i], self->pb.lb[i], self->pb.ub[i]);
            if (!(fabs(c - self->qstart[i]) <= self->q0_tol)) Py_RETURN_NONE;
            self->qstart[i] = c;
        }
        start = self->qstart;
    }
    dims[0] = n;
    q = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    if (!q) return NULL;
    if (self->affine) {
        pr = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
        if (!pr) { Py_DECREF(q); return NULL; }
    }
    memset(&tg, 0, sizeof tg);
    tg.n_targets = 1;
    tg.kind = CCIK_IK_POSITION;
    tg.p = pd;
    tg.q0 = start;
    tg.q_rest = self->q_rest;
    tg.n_starts = plan->n_starts;
    tg.starts = plan->n_starts > 1 ? (const double *)PyArray_DATA((PyArrayObject *)plan->starts) : NULL;
    tg.weights = (const double *)PyArray_DATA((PyArrayObject *)plan->weights);
    tg.nominal_weight = 0.0;
    tg.time_limit = plan->time_limit;
    res.q = self->qbest;
    res.status = &status;
    res.iterations = &iterations;
    res.attempts = &attempts;
    res.singular = &singular;
    res.time_limited = &limited;
    res.position_error = &pe;
    res.orientation_error = &oe;
    Py_BEGIN_ALLOW_THREADS
    self->batch(self->solve, &self->pb, &tg, &plan->opt, 0, 1, &res, self->work, self->iwork, self->qrun);
    Py_END_ALLOW_THREADS
    {
        double *qo = (double *)PyArray_DATA((PyArrayObject *)q);
        for (i = 0; i < n; ++i) { /* as np.minimum(np.maximum(q, lb), ub) for finite q */
            double v = self->qbest[i];
            v = v < self->pb.lb[i] ? self->pb.lb[i] : v;
            qo[i] = v > self->pb.ub[i] ? self->pb.ub[i] : v;
        }
        if (pr) { /* as ccik.ik.context.pressures: np.minimum(np.maximum(ref + (q - L0) / gain, lo), hi) */
            double *po = (double *)PyArray_DATA((PyArrayObject *)pr);
            for (i = 0; i < n; ++i) {
                double v = self->pref[i] + (qo[i] - self->L0[i]) / self->gain[i];
                v = v < self->p_lo[i] ? self->p_lo[i] : v;
                po[i] = v > self->p_hi[i] ? self->p_hi[i] : v;
            }
        }
    }
    if (!pr) { Py_INCREF(Py_None); pr = Py_None; }
    out = Py_BuildValue("(NNiiiiid)", q, pr, status, iterations, attempts, singular, limited, pe);
    return out;
}

static PyMethodDef solver_methods[] = {
    {"solve", (PyCFunction)(void (*)(void))solver_solve, METH_FASTCALL,
     "solve(target (3,) [m], q0 (n,) [m] or None, plan) -> result tuple, or None: take the Python path"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject SolverType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "ccik_iksolve.Solver",
    .tp_basicsize = sizeof(Solver),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_dealloc = (destructor)solver_dealloc,
    .tp_methods = solver_methods,
    .tp_doc = "solve_ik's restart loop for position targets of one model, one C call from Python",
};

static const double *array_data(PyObject *o, npy_intp size, const char *what) {
    if (!c_float64(o, 1, size)) {
        PyErr_Format(PyExc_ValueError, "%s must be a contiguous float64 array of %zd entries", what, (Py_ssize_t)size);
        return NULL;
    }
    return (const double *)PyArray_DATA((PyArrayObject *)o);
}

/* solver(solve_address, batch_address, fkj_address, geometry, lb, ub, A (m*n,), b (m,), q_rest,
 *        work, iwork (int32), scratch (3n), affine (L0, gain, ref, p_lo, p_hi) or None, near_sq,
 *        q0_tol, keep) */
static PyObject *make_solver(PyObject *mod, PyObject *args) {
    unsigned long long solve_addr, batch_addr, fkj_addr;
    PyObject *geometry, *lb, *ub, *A, *b, *q_rest, *work, *iwork, *scratch, *affine, *keep;
    double near_sq, q0_tol;
    Solver *self;
    npy_intp n, m, i;
    const double *d[5];
    (void)mod;
    if (!PyArg_ParseTuple(args, "KKKOOOOOOOOOOddO", &solve_addr, &batch_addr, &fkj_addr, &geometry, &lb, &ub, &A,
                          &b, &q_rest, &work, &iwork, &scratch, &affine, &near_sq, &q0_tol, &keep)) return NULL;
    if (!PyArray_CheckExact(lb) || PyArray_NDIM((PyArrayObject *)lb) != 1) {
        PyErr_SetString(PyExc_ValueError, "lb must be a float64 (n,) array");
        return NULL;
    }
    n = PyArray_DIM((PyArrayObject *)lb, 0);
    if (!PyArray_CheckExact(b) || PyArray_NDIM((PyArrayObject *)b) != 1) {
        PyErr_SetString(PyExc_ValueError, "b must be a float64 (m,) array");
        return NULL;
    }
    m = PyArray_DIM((PyArrayObject *)b, 0);
    if (!array_data(lb, n, "lb") || !array_data(ub, n, "ub") || !array_data(q_rest, n, "q_rest") ||
        !array_data(scratch, 3 * n, "scratch") || (m && (!array_data(A, m * n, "A") || !array_data(b, m, "b"))))
        return NULL;
    if (!PyArray_CheckExact(geometry) || PyArray_TYPE((PyArrayObject *)geometry) != NPY_DOUBLE ||
        !PyArray_ISCARRAY_RO((PyArrayObject *)geometry) || !PyArray_CheckExact(work) ||
        PyArray_TYPE((PyArrayObject *)work) != NPY_DOUBLE || !PyArray_ISCARRAY((PyArrayObject *)work) ||
        !PyArray_CheckExact(iwork) || PyArray_TYPE((PyArrayObject *)iwork) != NPY_INT32 ||
        !PyArray_ISCARRAY((PyArrayObject *)iwork)) {
        PyErr_SetString(PyExc_ValueError, "geometry, work (float64) and iwork (int32) must be contiguous arrays");
        return NULL;
    }
    if (affine != Py_None) {
        if (!PyTuple_Check(affine) || PyTuple_GET_SIZE(affine) != 5) {
            PyErr_SetString(PyExc_ValueError, "affine must be None or (L0, gain, ref, p_lo, p_hi)");
            return NULL;
        }
        for (i = 0; i < 5; ++i)
            if (!(d[i] = array_data(PyTuple_GET_ITEM(affine, i), n, "an affine pressure array"))) return NULL;
    }
    self = PyObject_New(Solver, &SolverType);
    if (!self) return NULL;
    self->solve = (ccik_ik_solve_fn)(uintptr_t)solve_addr;
    self->batch = (batch_fn)(uintptr_t)batch_addr;
    self->pb.n = (int)n;
    self->pb.m_eq = (int)m;
    self->pb.lb = (const double *)PyArray_DATA((PyArrayObject *)lb);
    self->pb.ub = (const double *)PyArray_DATA((PyArrayObject *)ub);
    self->pb.A_eq = m ? (const double *)PyArray_DATA((PyArrayObject *)A) : NULL;
    self->pb.b_eq = m ? (const double *)PyArray_DATA((PyArrayObject *)b) : NULL;
    self->pb.q_rest = NULL; /* set per target by the batch loop */
    self->pb.geometry = (const double *)PyArray_DATA((PyArrayObject *)geometry);
    self->pb.fkj = (ccik_fkj_fn)(uintptr_t)fkj_addr;
    self->n = n;
    self->q_rest = (const double *)PyArray_DATA((PyArrayObject *)q_rest);
    self->work = (double *)PyArray_DATA((PyArrayObject *)work);
    self->iwork = (int *)PyArray_DATA((PyArrayObject *)iwork);
    self->qstart = (double *)PyArray_DATA((PyArrayObject *)scratch);
    self->qrun = self->qstart + n;
    self->qbest = self->qrun + n;
    self->affine = affine != Py_None;
    if (self->affine) {
        self->L0 = d[0]; self->gain = d[1]; self->pref = d[2]; self->p_lo = d[3]; self->p_hi = d[4];
    } else {
        self->L0 = self->gain = self->pref = self->p_lo = self->p_hi = NULL;
    }
    self->near_sq = near_sq;
    self->q0_tol = q0_tol;
    Py_INCREF(keep);
    self->keep = keep;
    return (PyObject *)self;
}

static PyMethodDef module_methods[] = {
    {"solver", make_solver, METH_VARARGS, "a Solver bound to one model's limits and compiled kernels"},
    {"plan", make_plan, METH_VARARGS, "validated options (and restart starts) for Solver.solve"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "ccik_iksolve", NULL, -1, module_methods};

PyMODINIT_FUNC PyInit_ccik_iksolve(void) {
    import_array();
    if (PyType_Ready(&PlanType) < 0 || PyType_Ready(&SolverType) < 0) return NULL;
    return PyModule_Create(&moduledef);
}
