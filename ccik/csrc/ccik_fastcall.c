/*
 * ccik_fastcall.c -- a CPython extension for Model.fk / Model.fk_jacobian: one C call from Python
 * into the compiled kernel, with no ctypes argument conversion.  Built at first use beside the
 * kernels (ccik/compiled.py); without Python headers or a compiler ccik uses ctypes instead.
 *
 * Only the common case is handled here: q a float64 ndarray of shape (n,) whose lengths are
 * finite and positive (checked by the kernel) and that meets every inextensible section's sum
 * l1 + l2 + l3 = 3 L0 to within sum_tol.  Anything else -- lists, other dtypes, a violated sum,
 * a non-finite result -- goes to the Python fallback, which validates the input and raises the
 * specific error (or evaluates when its own rules accept the input).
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
    PyObject *fallback_fk;   /* callables (q) -> result */
    PyObject *fallback_fkj;
} Evaluator;

static int fast_input(Evaluator *self, PyObject *q, const double **data) {
    PyArrayObject *a;
    int k;
    if (!PyArray_CheckExact(q)) return 0;
    a = (PyArrayObject *)q;
    if (PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != self->n ||
        !PyArray_ISCARRAY_RO(a) || PyArray_ISBYTESWAPPED(a)) return 0;
    *data = (const double *)PyArray_DATA(a);
    for (k = 0; k < self->n_sums; ++k) {
        const double *l = *data + self->sum_first[k];
        if (!(fabs(l[0] + l[1] + l[2] - self->sum_value[k]) <= self->sum_tol)) return 0;
    }
    return 1;
}

/* One positional argument and no keywords is the fast case; any other call (extra options such
 * as a validator's flags) goes to the Python fallback unchanged. */
#define EV_SIMPLE(nargs, kwnames) ((nargs) == 1 && (!(kwnames) || PyTuple_GET_SIZE(kwnames) == 0))

/* A cleared evaluator (only reachable while the GC breaks a cycle) has no fallbacks. */
static PyObject *ev_cleared(void) {
    PyErr_SetString(PyExc_RuntimeError, "ccik_fastcall.Evaluator: the model was released");
    return NULL;
}

static PyObject *ev_fk(Evaluator *self, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames) {
    const double *data;
    if (!self->fallback_fk) return ev_cleared();
    npy_intp dims[2] = {4, 4};
    PyObject *T;
    if (!EV_SIMPLE(nargs, kwnames) || !fast_input(self, args[0], &data))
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
    npy_intp dt[2] = {4, 4}, dj[2];
    PyObject *T, *J;
    if (!self->fallback_fkj) return ev_cleared();
    if (!EV_SIMPLE(nargs, kwnames) || !fast_input(self, args[0], &data))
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
    Py_VISIT(self->fallback_fk);
    Py_VISIT(self->fallback_fkj);
    return 0;
}

static int ev_clear(Evaluator *self) {
    Py_CLEAR(self->fallback_fk);
    Py_CLEAR(self->fallback_fkj);
    Py_CLEAR(self->geometry);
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

/* evaluator(fk_address, fkj_address, geometry, n, sum_first, sum_value, sum_tol, fallback_fk, fallback_fkj) */
static PyObject *make_evaluator(PyObject *mod, PyObject *args) {
    unsigned long long fk_addr, fkj_addr;
    PyObject *geometry, *first, *value, *fb_fk, *fb_fkj;
    Py_ssize_t n, k, m;
    double tol;
    Evaluator *self;
    (void)mod;
    if (!PyArg_ParseTuple(args, "KKO!nO!O!dOO", &fk_addr, &fkj_addr, &PyArray_Type, &geometry, &n,
                          &PyTuple_Type, &first, &PyTuple_Type, &value, &tol, &fb_fk, &fb_fkj)) return NULL;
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
    self->geometry = self->fallback_fk = self->fallback_fkj = NULL;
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

static PyMethodDef module_methods[] = {
    {"evaluator", make_evaluator, METH_VARARGS, "an Evaluator bound to one compiled kernel"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "ccik_fastcall", NULL, -1, module_methods};

PyMODINIT_FUNC PyInit_ccik_fastcall(void) {
    import_array();
    if (PyType_Ready(&EvaluatorType) < 0) return NULL;
    return PyModule_Create(&moduledef);
}
