/*
 * ccik_fastcall.c -- a CPython extension for Model.fk / Model.fk_jacobian: one C call from Python
 * into the compiled kernel, with no ctypes argument conversion.  Built at first use beside the
 * kernels (ccik/compiled.py); without Python headers or a compiler ccik uses ctypes instead.
 *
 * Only the common case is handled here: q a float64 ndarray of shape (n,) whose lengths are
 * finite and positive (checked by the kernel), within their limits [lo - tol, hi + tol] and on
 * every inextensible section's sum l1 + l2 + l3 = 3 L0 to within sum_tol; or any such array with
 * allow_outside_limits=True (positional or keyword), which skips the limits.  Anything else --
 * lists, other dtypes, a violated limit, a non-finite result -- goes to the Python fallback,
 * which validates the input and raises the specific error (or evaluates when its own rules
 * accept the input).
 *
 * Thread safety: the fast path holds the GIL throughout, reads only the caller's array and the
 * immutable geometry, keeps the kernel's work arrays on the C stack and writes into new output
 * arrays, so threads sharing one model never share a buffer here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>
#include <stdint.h>

typedef int (*fk_fn)(const double *q, const double *g, double *T);
typedef int (*fkj_fn)(const double *q, const double *g, double *T, double *J);

typedef struct {
    PyObject_HEAD
    fk_fn fk;
    fkj_fn fkj;
    PyObject *geometry;      /* float64 array kept alive */
    const double *g;
    npy_intp n;
    int n_sums;              /* inextensible sections */
    npy_intp sum_first[64];  /* first actuator index of each */
    double sum_value[64];    /* 3 L0 [m] */
    double sum_tol;          /* m */
    PyObject *bounds;        /* float64 (n, 2) [lo, hi] per length [m], kept alive; or NULL */
    const double *b;
    PyObject *fallback_fk;   /* callables (q) -> result */
    PyObject *fallback_fkj;
} Evaluator;

static int fast_input(Evaluator *self, PyObject *q, const double **data, int check_limits) {
    PyArrayObject *a;
    npy_intp i;
    int k;
    if (!PyArray_CheckExact(q)) return 0;
    a = (PyArrayObject *)q;
    if (PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != self->n ||
        !PyArray_ISCARRAY_RO(a) || PyArray_ISBYTESWAPPED(a)) return 0;
    *data = (const double *)PyArray_DATA(a);
    if (!check_limits) return 1;
    for (k = 0; k < self->n_sums; ++k) {
        const double *l = *data + self->sum_first[k];
        if (!(fabs(l[0] + l[1] + l[2] - self->sum_value[k]) <= self->sum_tol)) return 0;
    }
    if (self->b) {
        const double *l = *data, *b = self->b;
        for (i = 0; i < self->n; ++i)  /* the bounds already carry the tolerance */
            if (!(l[i] >= b[2 * i] && l[i] <= b[2 * i + 1])) return 0;
    }
    return 1;
}

/* The fast cases: (q), (q, flag) or (q, allow_outside_limits=flag) with flag exactly True or
 * False; *check says whether the limits apply.  Any other call goes to the Python fallback
 * unchanged. */
static int ev_simple(PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames, int *check) {
    Py_ssize_t nkw = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
    PyObject *flag;
    *check = 1;
    if (nargs < 1 || nargs + nkw > 2) return 0;
    if (nargs + nkw == 1) return 1;
    if (nkw == 1 && PyUnicode_CompareWithASCIIString(PyTuple_GET_ITEM(kwnames, 0), "allow_outside_limits") != 0)
        return 0;
    flag = args[1];
    if (flag != Py_True && flag != Py_False) return 0;
    *check = flag == Py_False;
    return 1;
}

/* A cleared evaluator (only reachable while the GC breaks a cycle) has no fallbacks. */
static PyObject *ev_cleared(void) {
    PyErr_SetString(PyExc_RuntimeError, "ccik_fastcall: the object this method belongs to was released");
    return NULL;
}

static PyObject *ev_fk(Evaluator *self, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames) {
    const double *data;
    int check;
    if (!self->fallback_fk) return ev_cleared();
    npy_intp dims[2] = {4, 4};
    PyObject *T;
    if (!ev_simple(args, nargs, kwnames, &check) || !fast_input(self, args[0], &data, check))
        return PyObject_Vectorcall(self->fallback_fk, args, nargs, kwnames);
    T = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (!T) return NULL;
    if (self->fk(data, self->g, (double *)PyArray_DATA((PyArrayObject *)T))) {
        Py_DECREF(T);
        return PyObject_Vectorcall(self->fallback_fk, args, nargs, kwnames);
    }
    return T;
}

static PyObject *ev_fkj(Evaluator *self, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames) {
    const double *data;
    int check;
    npy_intp dt[2] = {4, 4}, dj[2];
    PyObject *T, *J;
    if (!self->fallback_fkj) return ev_cleared();
    if (!ev_simple(args, nargs, kwnames, &check) || !fast_input(self, args[0], &data, check))
        return PyObject_Vectorcall(self->fallback_fkj, args, nargs, kwnames);
    dj[0] = 6; dj[1] = self->n;
    T = PyArray_SimpleNew(2, dt, NPY_DOUBLE);
    if (!T) return NULL;
    J = PyArray_SimpleNew(2, dj, NPY_DOUBLE);
    if (!J) { Py_DECREF(T); return NULL; }
    if (self->fkj(data, self->g, (double *)PyArray_DATA((PyArrayObject *)T),
                  (double *)PyArray_DATA((PyArrayObject *)J))) {
        Py_DECREF(T); Py_DECREF(J);
        return PyObject_Vectorcall(self->fallback_fkj, args, nargs, kwnames);
    }
    {
        PyObject *out = PyTuple_New(2);
        if (!out) { Py_DECREF(T); Py_DECREF(J); return NULL; }
        PyTuple_SET_ITEM(out, 0, T);  /* steals the references */
        PyTuple_SET_ITEM(out, 1, J);
        return out;
    }
}

/* The fallbacks are the model's bound methods (strong references: a bound fk outlives a dropped
 * model), and the model holds this evaluator: a reference cycle, so the type takes part in GC. */
static int ev_traverse(Evaluator *self, visitproc visit, void *arg) {
    Py_VISIT(self->geometry);
    Py_VISIT(self->bounds);
    Py_VISIT(self->fallback_fk);
    Py_VISIT(self->fallback_fkj);
    return 0;
}

static int ev_clear(Evaluator *self) {
    Py_CLEAR(self->fallback_fk);
    Py_CLEAR(self->fallback_fkj);
    Py_CLEAR(self->geometry);
    Py_CLEAR(self->bounds);
    self->b = NULL;
    return 0;
}

static void ev_dealloc(Evaluator *self) {
    PyObject_GC_UnTrack((PyObject *)self);
    ev_clear(self);
    PyObject_GC_Del(self);
}

static PyMethodDef ev_methods[] = {
    {"fk", (PyCFunction)(void (*)(void))ev_fk, METH_FASTCALL | METH_KEYWORDS,
     "tip pose (4, 4) for actuator lengths (n,) [m]"},
    {"fk_jacobian", (PyCFunction)(void (*)(void))ev_fkj, METH_FASTCALL | METH_KEYWORDS,
     "(tip pose (4, 4), Jacobian (6, n)) for actuator lengths (n,) [m]"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject EvaluatorType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "ccik_fastcall.Evaluator",
    .tp_basicsize = sizeof(Evaluator),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_dealloc = (destructor)ev_dealloc,
    .tp_traverse = (traverseproc)ev_traverse,
    .tp_clear = (inquiry)ev_clear,
    .tp_methods = ev_methods,
    .tp_doc = "compiled FK / FK + Jacobian of one model, called from Python without ctypes",
};

/* evaluator(fk_address, fkj_address, geometry, n, sum_first, sum_value, sum_tol, fallback_fk, fallback_fkj
 *           [, bounds]): bounds a contiguous float64 (n, 2) array of [lo, hi] per length, or None */
static PyObject *make_evaluator(PyObject *mod, PyObject *args) {
    unsigned long long fk_addr, fkj_addr;
    PyObject *geometry, *first, *value, *fb_fk, *fb_fkj, *bounds = Py_None;
    Py_ssize_t n, k, m;
    double tol;
    Evaluator *self;
    (void)mod;
    if (!PyArg_ParseTuple(args, "KKO!nO!O!dOO|O", &fk_addr, &fkj_addr, &PyArray_Type, &geometry, &n,
                          &PyTuple_Type, &first, &PyTuple_Type, &value, &tol, &fb_fk, &fb_fkj, &bounds)) return NULL;
    if (bounds != Py_None && (!PyArray_CheckExact(bounds) || PyArray_TYPE((PyArrayObject *)bounds) != NPY_DOUBLE ||
                              !PyArray_ISCARRAY_RO((PyArrayObject *)bounds) || PyArray_SIZE((PyArrayObject *)bounds) != 2 * n)) {
        PyErr_SetString(PyExc_ValueError, "bounds must be None or a contiguous float64 (n, 2) array");
        return NULL;
    }
    m = PyTuple_GET_SIZE(first);
    if (m != PyTuple_GET_SIZE(value) || m > 64) {
        PyErr_SetString(PyExc_ValueError, "sum_first and sum_value: same length, at most 64");
        return NULL;
    }
    if (PyArray_TYPE((PyArrayObject *)geometry) != NPY_DOUBLE || !PyArray_ISCARRAY_RO((PyArrayObject *)geometry)) {
        PyErr_SetString(PyExc_ValueError, "geometry must be a contiguous float64 array");
        return NULL;
    }
    self = PyObject_GC_New(Evaluator, &EvaluatorType);
    if (!self) return NULL;
    self->geometry = self->fallback_fk = self->fallback_fkj = self->bounds = NULL;
    self->b = NULL;
    if (bounds != Py_None) {
        Py_INCREF(bounds); self->bounds = bounds;
        self->b = (const double *)PyArray_DATA((PyArrayObject *)bounds);
    }
    self->fk = (fk_fn)(uintptr_t)fk_addr;
    self->fkj = (fkj_fn)(uintptr_t)fkj_addr;
    Py_INCREF(geometry); self->geometry = geometry;
    self->g = (const double *)PyArray_DATA((PyArrayObject *)geometry);
    self->n = n;
    self->n_sums = (int)m;
    for (k = 0; k < m; ++k) {
        self->sum_first[k] = PyLong_AsSsize_t(PyTuple_GET_ITEM(first, k));
        self->sum_value[k] = PyFloat_AsDouble(PyTuple_GET_ITEM(value, k));
    }
    self->sum_tol = tol;
    Py_INCREF(fb_fk); self->fallback_fk = fb_fk;
    Py_INCREF(fb_fkj); self->fallback_fkj = fb_fkj;
    PyObject_GC_Track((PyObject *)self);
    if (PyErr_Occurred()) { Py_DECREF(self); return NULL; }
    return (PyObject *)self;
}

/* ---------------------------------------------------------------------------------------------
 * Stepper: ResolvedRateController.step for the compiled stage driver (ccik/control/stages.py), one
 * C call from Python.  The common case -- q a float64 (n,) array, the reference a float64 (3,)
 * position or a ccik Reference, no measured tip pose -- copies its inputs into the step's own
 * buffers, calls ccik_st_control (csrc/ccik_stages_glue.h) of the assembly for that reference
 * kind (position or pose) and builds the step's result here.  Every other call, and every step
 * whose status is not "solved" from inside the limits (model error, recovery, QP failure,
 * non-finite data), goes to the Python step with its arguments unchanged; that path raises the
 * specific errors.
 *
 * Thread safety: the fast path holds the GIL from the first read of its inputs to the last
 * write of its outputs, so threads sharing one controller never interleave in its buffers.
 * The result type is a slots dataclass: its fields are written at the member offsets read from
 * the class at set-up (checked there), which skips the dataclass __init__.
 * ------------------------------------------------------------------------------------------- */
#include <time.h>
#ifndef Py_T_OBJECT_EX
#include <structmember.h>
#define Py_T_OBJECT_EX T_OBJECT_EX
#endif

typedef int (*st_control_fn)(const void *args, int has_orientation, int use_meas);
#define ST_BASE 11   /* ControlStep's fields */
#define ST_TASK 16   /* TaskStep's: ControlStep's, then task_errors, stages_solved, margin, shortened, resolves */
#define ST_KIND 2    /* position, pose */

typedef struct {
    st_control_fn call;
    const void *args;
    const double *st_info;   /* ccik_st_args.info: status, iterations, solved, has_margin, margin, alpha, resolves */
    const int *hits, *n_hits;
    const double *e, *box;   /* task errors, the step's box (lb, ub) */
    int width, n_stages, has_margin;
    PyObject *slices;        /* tuple of (start, stop) per task, into e */
} StageKind;

typedef struct {
    PyObject_HEAD
    StageKind kind[ST_KIND];
    double *q, *ref, *out;
    const int *info;
    const double *pos;       /* length bounds: lo (n), hi (n) */
    npy_intp n;
    int has_pressure, n_fields;
    PyObject *keep;          /* the Python object that owns the buffers */
    PyObject *step_type;     /* ControlStep or TaskStep */
    PyObject *ref_type;      /* ccik.control.Reference */
    PyObject *fallback;      /* the Python step (q, reference, tip_pose=None) */
    PyObject *labels;        /* tuple: 2 per actuator (length bound, rate limit), then one per row of C */
    PyObject *solved;        /* "solved" */
    Py_ssize_t offset[ST_TASK];
} Stepper;

static PyObject *s_position, *s_orientation, *s_velocity, *s_angular_velocity;

static double now_seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Copy a float64 C-contiguous array of `size` finite entries into dst; 0 if it is not one. */
static int copy_finite(PyObject *o, npy_intp size, int ndim, double *dst) {
    PyArrayObject *a;
    const double *src;
    npy_intp i;
    if (!PyArray_CheckExact(o)) return 0;
    a = (PyArrayObject *)o;
    if (PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != ndim || PyArray_SIZE(a) != size ||
        !PyArray_ISCARRAY_RO(a) || PyArray_ISBYTESWAPPED(a)) return 0;
    src = (const double *)PyArray_DATA(a);
    for (i = 0; i < size; ++i) {
        if (src[i] - src[i] != 0) return 0;
        dst[i] = src[i];
    }
    return 1;
}

/* Reference fields into ref[0:18] (p, v, R row-major, w); returns 1 (position), 2 (pose), 0. */
static int load_reference(Stepper *self, PyObject *r) {
    double *ref = self->ref;
    int kind = 0, i;
    if (PyArray_CheckExact(r)) {
        if (!copy_finite(r, 3, 1, ref)) return 0;
        for (i = 3; i < 6; ++i) ref[i] = 0;
        return 1;
    }
    if ((PyObject *)Py_TYPE(r) != self->ref_type) return 0;
    {
        PyObject *p = PyObject_GetAttr(r, s_position), *v = NULL, *R = NULL, *w = NULL;
        if (!p) goto done;
        v = PyObject_GetAttr(r, s_velocity);
        R = PyObject_GetAttr(r, s_orientation);
        if (!v || !R) goto done;
        if (!copy_finite(p, 3, 1, ref) || !copy_finite(v, 3, 1, ref + 3)) goto done;
        if (R == Py_None) { kind = 1; goto done; }
        w = PyObject_GetAttr(r, s_angular_velocity);
        if (w && copy_finite(R, 9, 2, ref + 6) && copy_finite(w, 3, 1, ref + 15)) kind = 2;
    done:
        Py_XDECREF(p); Py_XDECREF(v); Py_XDECREF(R); Py_XDECREF(w);
        PyErr_Clear();  /* an attribute error goes to the Python step, which reports it */
    }
    return kind;
}

/* |(a, b, c)| scaled by the largest entry, as controller.norm3 (the same operations in the same
 * order: both paths report the same bits; the fast path sees finite entries only). */
static double norm3(double a, double b, double c) {
    double m = fabs(a);
    if (fabs(b) > m) m = fabs(b);
    if (fabs(c) > m) m = fabs(c);
    if (!(m > 0)) return 0;
    a /= m; b /= m; c /= m;
    return m * sqrt(a * a + b * b + c * c);
}

static PyObject *vector_from(const double *src, npy_intp size) {
    PyObject *a = PyArray_SimpleNew(1, &size, NPY_DOUBLE);
    if (a) memcpy(PyArray_DATA((PyArrayObject *)a), src, (size_t)size * sizeof(double));
    return a;
}

/* ControlStep.limited from the driver's hits (2 * flat index + upper side): [(stage, (labels...))],
 * as StageController._labels_of. */
static PyObject *limited_from(Stepper *self, const StageKind *k) {
    const npy_intp n = self->n;
    int i, nh = *k->n_hits, stage_now = -1;
    PyObject *out = PyList_New(0), *cur = NULL;
    if (!out) return NULL;
    for (i = 0; i <= nh; ++i) {
        int stage = -1, j = 0, side = 0;
        PyObject *label;
        if (i < nh) {
            int flat = k->hits[i] >> 1;
            side = k->hits[i] & 1;
            stage = flat / k->width;
            j = flat % k->width;
        }
        if (stage != stage_now && cur) {
            PyObject *t = PyList_AsTuple(cur), *pair;
            Py_DECREF(cur);
            cur = NULL;
            if (!t) goto fail;
            pair = Py_BuildValue("(iN)", stage_now, t);
            if (!pair || PyList_Append(out, pair) < 0) { Py_XDECREF(pair); goto fail; }
            Py_DECREF(pair);
        }
        if (i == nh) break;
        if (!cur) {
            cur = PyList_New(0);
            if (!cur) goto fail;
            stage_now = stage;
        }
        if (j < n) {
            /* a length bound when the box side is the bound's own distance, else the rate limit */
            int is_rate = k->box[side * n + j] != self->pos[side * n + j] - self->q[j];
            label = PyTuple_GET_ITEM(self->labels, 2 * j + is_rate);
        } else {
            label = PyTuple_GET_ITEM(self->labels, 2 * n + (j - n));
        }
        if (PyList_Append(cur, label) < 0) goto fail;
    }
    return out;
fail:
    Py_XDECREF(cur);
    Py_DECREF(out);
    return NULL;
}

static PyObject *st_step(Stepper *self, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames) {
    const npy_intp n = self->n;
    PyObject *v[ST_TASK] = {NULL}, *res;
    const StageKind *k;
    double t0, t1, pe, oe = 0;
    int kind, rc, i, ne, nf = self->n_fields;
    if (!self->fallback) return ev_cleared();
    /* step(q, reference), step(q, reference, None) or step(q, reference, tip_pose=None): no
     * measured pose. (Lengths that are not positive make the call return -1: the Python
     * step raises.) */
    {
        Py_ssize_t nkw = kwnames ? PyTuple_GET_SIZE(kwnames) : 0;
        int plain = nargs == 2 && nkw == 0;
        if (!plain && nargs == 3 && nkw == 0) plain = args[2] == Py_None;
        if (!plain && nargs == 2 && nkw == 1)
            plain = args[2] == Py_None && PyUnicode_CompareWithASCIIString(PyTuple_GET_ITEM(kwnames, 0), "tip_pose") == 0;
        if (!plain) return PyObject_Vectorcall(self->fallback, args, nargs, kwnames);
    }
    if (!copy_finite(args[0], n, 1, self->q) || !(kind = load_reference(self, args[1])) ||
        !self->kind[kind - 1].call)
        return PyObject_Vectorcall(self->fallback, args, nargs, kwnames);
    k = &self->kind[kind - 1];
    t0 = now_seconds();
    rc = k->call(k->args, kind == 2, 0);
    t1 = now_seconds();
    if (rc != 0 || (self->info[1] & 1))
        return PyObject_Vectorcall(self->fallback, args, nargs, kwnames);
    ne = kind == 2 ? 6 : 3;
    v[0] = vector_from(self->out, n);
    v[1] = vector_from(self->out + n, n);
    if (self->has_pressure) v[2] = vector_from(self->out + 2 * n, n);
    else { v[2] = Py_None; Py_INCREF(Py_None); }
    v[3] = vector_from(self->out + 3 * n, ne);
    {
        const double *e = self->out + 3 * n;
        pe = norm3(e[0], e[1], e[2]);
        if (kind == 2) oe = norm3(e[3], e[4], e[5]);
    }
    v[4] = PyFloat_FromDouble(pe);
    if (kind == 2) v[5] = PyFloat_FromDouble(oe);
    else { v[5] = Py_None; Py_INCREF(Py_None); }
    v[6] = self->solved; Py_INCREF(self->solved);
    v[7] = PyLong_FromLong(self->info[2]);
    v[8] = PyFloat_FromDouble(t1 - t0);
    v[9] = (self->info[1] & 2) ? Py_True : Py_False; Py_INCREF(v[9]);
    v[10] = limited_from(self, k);
    if (nf == ST_TASK) {
        Py_ssize_t nt = PyTuple_GET_SIZE(k->slices), t;
        v[11] = PyList_New(nt);
        if (v[11])
            for (t = 0; t < nt; ++t) {
                PyObject *sl = PyTuple_GET_ITEM(k->slices, t);
                Py_ssize_t a = PyLong_AsSsize_t(PyTuple_GET_ITEM(sl, 0)), b = PyLong_AsSsize_t(PyTuple_GET_ITEM(sl, 1));
                PyObject *x = vector_from(k->e + a, b - a);
                if (!x) { Py_CLEAR(v[11]); break; }
                PyList_SET_ITEM(v[11], t, x);
            }
        v[12] = PyLong_FromLong((long)k->st_info[2]);
        if (k->has_margin) v[13] = PyFloat_FromDouble(k->st_info[4]);
        else { v[13] = Py_None; Py_INCREF(Py_None); }
        v[14] = PyFloat_FromDouble(k->st_info[5]);
        v[15] = PyLong_FromLong((long)k->st_info[6]);
    }
    for (i = 0; i < nf; ++i)
        if (!v[i]) goto fail;
    res = ((PyTypeObject *)self->step_type)->tp_alloc((PyTypeObject *)self->step_type, 0);
    if (!res) goto fail;
    for (i = 0; i < nf; ++i) *(PyObject **)((char *)res + self->offset[i]) = v[i];  /* steals */
    return res;
fail:
    for (i = 0; i < nf; ++i) Py_XDECREF(v[i]);
    return NULL;
}

static int st_traverse(Stepper *self, visitproc visit, void *arg) {
    int i;
    Py_VISIT(self->keep);
    Py_VISIT(self->step_type);
    Py_VISIT(self->ref_type);
    Py_VISIT(self->fallback);
    Py_VISIT(self->labels);
    for (i = 0; i < ST_KIND; ++i) Py_VISIT(self->kind[i].slices);
    return 0;
}

static int st_clear(Stepper *self) {
    int i;
    Py_CLEAR(self->keep);
    Py_CLEAR(self->step_type);
    Py_CLEAR(self->ref_type);
    Py_CLEAR(self->fallback);
    Py_CLEAR(self->labels);
    for (i = 0; i < ST_KIND; ++i) {
        Py_CLEAR(self->kind[i].slices);
        self->kind[i].call = NULL;
    }
    return 0;
}

static void st_dealloc(Stepper *self) {
    PyObject_GC_UnTrack((PyObject *)self);
    st_clear(self);
    Py_CLEAR(self->solved);
    PyObject_GC_Del(self);
}

static PyMethodDef st_methods[] = {
    {"step", (PyCFunction)(void (*)(void))st_step, METH_FASTCALL | METH_KEYWORDS,
     "the step from actuator lengths q (n,) [m] towards a reference (ResolvedRateController.step)"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "ccik_fastcall.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_dealloc = (destructor)st_dealloc,
    .tp_traverse = (traverseproc)st_traverse,
    .tp_clear = (inquiry)st_clear,
    .tp_methods = st_methods,
    .tp_doc = "the compiled controller step of one ResolvedRateController, called from Python without ctypes",
};

/* One assembly's binding: (call, args, st_info, hits, n_hits, e, box, width, n_stages, has_margin,
 * slices) with addresses as integers, or None. */
static int parse_kind(PyObject *o, StageKind *k) {
    unsigned long long call, a, info, hits, nh, e, box;
    int width, ns, hm;
    PyObject *slices;
    memset(k, 0, sizeof(*k));
    if (o == Py_None) return 1;
    if (!PyArg_ParseTuple(o, "KKKKKKKiipO!", &call, &a, &info, &hits, &nh, &e, &box, &width, &ns, &hm,
                          &PyTuple_Type, &slices)) return 0;
    k->call = (st_control_fn)(uintptr_t)call;
    k->args = (const void *)(uintptr_t)a;
    k->st_info = (const double *)(uintptr_t)info;
    k->hits = (const int *)(uintptr_t)hits;
    k->n_hits = (const int *)(uintptr_t)nh;
    k->e = (const double *)(uintptr_t)e;
    k->box = (const double *)(uintptr_t)box;
    k->width = width, k->n_stages = ns, k->has_margin = hm;
    Py_INCREF(slices); k->slices = slices;
    return 1;
}

/* stepper(position_kind, pose_kind, q_address, ref_address, out_address, info_address, pos_address, n,
 *         has_pressure, keep, step_type, field_names, ref_type, fallback, labels) */
static PyObject *make_stepper(PyObject *mod, PyObject *args) {
    unsigned long long q, ref, out, info, pos;
    Py_ssize_t n, i, nf;
    int has_p;
    PyObject *kpos, *kpose, *keep, *step_type, *names, *ref_type, *fallback, *labels;
    Stepper *self;
    Py_ssize_t offset[ST_TASK];
    StageKind kinds[ST_KIND];
    (void)mod;
    if (!PyArg_ParseTuple(args, "OOKKKKKnpOO!O!O!OO!", &kpos, &kpose, &q, &ref, &out, &info, &pos, &n, &has_p,
                          &keep, &PyType_Type, &step_type, &PyTuple_Type, &names, &PyType_Type, &ref_type,
                          &fallback, &PyTuple_Type, &labels))
        return NULL;
    nf = PyTuple_GET_SIZE(names);
    if (nf != ST_BASE && nf != ST_TASK) {
        PyErr_Format(PyExc_ValueError, "the step type must have %d or %d fields", ST_BASE, ST_TASK);
        return NULL;
    }
    /* Each field must be a slot (a member descriptor holding an object) inside the instance. */
    for (i = 0; i < nf; ++i) {
        PyObject *d = PyDict_GetItemWithError(((PyTypeObject *)step_type)->tp_dict, PyTuple_GET_ITEM(names, i));
        PyMemberDef *m;
        if (!d) {  /* a field of a base class */
            if (PyErr_Occurred()) return NULL;
            d = PyObject_GetAttr(step_type, PyTuple_GET_ITEM(names, i));
            if (!d) return NULL;
            Py_DECREF(d);  /* the type holds it */
        }
        if (!PyObject_TypeCheck(d, &PyMemberDescr_Type)) {
            PyErr_SetString(PyExc_TypeError, "the step type's fields must be slots");
            return NULL;
        }
        m = ((PyMemberDescrObject *)d)->d_member;
        if (m->type != Py_T_OBJECT_EX || m->offset < (Py_ssize_t)sizeof(PyObject) ||
            m->offset + (Py_ssize_t)sizeof(PyObject *) > ((PyTypeObject *)step_type)->tp_basicsize) {
            PyErr_SetString(PyExc_TypeError, "the step type's fields must be object slots");
            return NULL;
        }
        offset[i] = m->offset;
    }
    if (PyTuple_GET_SIZE(labels) < 2 * n) {
        PyErr_SetString(PyExc_ValueError, "labels: two per actuator, then one per row");
        return NULL;
    }
    if (!parse_kind(kpos, &kinds[0])) return NULL;
    if (!parse_kind(kpose, &kinds[1])) { Py_XDECREF(kinds[0].slices); return NULL; }
    self = PyObject_GC_New(Stepper, &StepperType);
    if (!self) { Py_XDECREF(kinds[0].slices); Py_XDECREF(kinds[1].slices); return NULL; }
    for (i = 0; i < ST_KIND; ++i) self->kind[i] = kinds[i];
    self->q = (double *)(uintptr_t)q;
    self->ref = (double *)(uintptr_t)ref;
    self->out = (double *)(uintptr_t)out;
    self->info = (const int *)(uintptr_t)info;
    self->pos = (const double *)(uintptr_t)pos;
    self->n = n;
    self->has_pressure = has_p;
    self->n_fields = (int)nf;
    for (i = 0; i < nf; ++i) self->offset[i] = offset[i];
    Py_INCREF(keep); self->keep = keep;
    Py_INCREF(step_type); self->step_type = step_type;
    Py_INCREF(ref_type); self->ref_type = ref_type;
    Py_INCREF(fallback); self->fallback = fallback;
    Py_INCREF(labels); self->labels = labels;
    self->solved = PyUnicode_InternFromString("solved");
    PyObject_GC_Track((PyObject *)self);
    if (!self->solved) { Py_DECREF(self); return NULL; }
    return (PyObject *)self;
}

static PyMethodDef module_methods[] = {
    {"evaluator", make_evaluator, METH_VARARGS, "an Evaluator bound to one compiled kernel"},
    {"stepper", make_stepper, METH_VARARGS, "a Stepper bound to one compiled controller step"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "ccik_fastcall", NULL, -1, module_methods};

PyMODINIT_FUNC PyInit_ccik_fastcall(void) {
    import_array();
    if (PyType_Ready(&EvaluatorType) < 0 || PyType_Ready(&StepperType) < 0) return NULL;
    s_position = PyUnicode_InternFromString("position");
    s_orientation = PyUnicode_InternFromString("orientation");
    s_velocity = PyUnicode_InternFromString("velocity");
    s_angular_velocity = PyUnicode_InternFromString("angular_velocity");
    if (!s_position || !s_orientation || !s_velocity || !s_angular_velocity) return NULL;
    return PyModule_Create(&moduledef);
}
