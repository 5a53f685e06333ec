/* _bound.c: a step function with every argument bound, called from Python at the cost of one vectorcall.
 *
 * This is the fast path of drsc_rt.controller.Controller.bind (docs/benchmarks.md, figure 2). A
 * numba dispatcher types each of the kernel's 7 array arguments on every call (about 0.8 us); cffi
 * converts 12 arguments per call (about 0.5 us before the step itself). Here the 12 arguments are
 * converted once, when the object is made, and a call is one C function call through a pointer.
 *
 *     BoundStep(address, args, keepalive)
 *         address    int: a C function with the signature of drsc_step (drsc_rt/export/drsc_step.c;
 *                    the numba @cfunc of drsc_rt/_cfunc.py has the same one)
 *         args       tuple of the 12 ints it takes: pointers as integers, and lengths
 *         keepalive  any object, referenced while the BoundStep lives (the arrays behind the pointers)
 *
 *     step()              -> int   f(*args): the latched fault bits
 *     step(x_1, ..., x_N) -> int   first writes the N positions into x_meas (args[8], length args[9]),
 *                                  then as above. A position is what PyFloat_AsDouble takes (a float,
 *                                  an int, anything with __float__ or __index__). Every one is
 *                                  converted before anything is written: on an error x is unchanged.
 *                                  A TypeError names the position; any other error (OverflowError,
 *                                  KeyboardInterrupt in a __float__, ...) passes through as raised.
 *
 * The call allocates nothing (a fault word below 257 is a cached small int) and holds the GIL: the
 * step takes 60-80 ns, less than releasing and taking back the GIL would. A call made from inside
 * its own argument conversion (a __float__ that calls the step) is refused: the positions would mix.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef int64_t (*drsc_step_fn)(void *, void *, int64_t, void *, int64_t, void *, void *, int64_t, double *,
                                int64_t, double *, int64_t);

enum { N_ARGS = 12, ARG_X = 8, ARG_NX = 9 };

/* which of the 12 arguments are lengths (the others are pointers) */
static const int IS_LENGTH[N_ARGS] = {0, 0, 1, 0, 1, 0, 0, 1, 0, 1, 0, 1};

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    drsc_step_fn fn;
    int64_t a[N_ARGS];
    double *scratch; /* n_x doubles: the converted positions before they are written */
    int busy;        /* converting positions: a reentrant call is refused */
    PyObject *keepalive;
} BoundStep;

static PyObject *bound_call(PyObject *callable, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    BoundStep *self = (BoundStep *)callable;
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    int64_t *a = self->a;
    if (self->keepalive == NULL) { /* cleared by the garbage collector: the pointers may be gone */
        PyErr_SetString(PyExc_RuntimeError, "bound step(): called after it was cleared");
        return NULL;
    }
    if (self->busy) {
        PyErr_SetString(PyExc_RuntimeError, "bound step(): called again while converting its positions");
        return NULL;
    }
    if (nargs != 0 || kwnames != NULL) {
        int64_t n_x = a[ARG_NX];
        if (kwnames != NULL || nargs != n_x) {
            PyErr_Format(PyExc_TypeError,
                         "bound step() takes no arguments or the %lld positions (mm) as floats; got %zd%s",
                         (long long)n_x, nargs, kwnames != NULL ? " and keywords" : "");
            return NULL;
        }
        self->busy = 1;
        for (Py_ssize_t i = 0; i < nargs; i++) {
            PyObject *v = args[i];
            double d = PyFloat_CheckExact(v) ? PyFloat_AS_DOUBLE(v) : PyFloat_AsDouble(v);
            if (d == -1.0 && PyErr_Occurred()) {
                self->busy = 0;
                if (PyErr_ExceptionMatches(PyExc_TypeError)) {
                    PyErr_Clear();
                    PyErr_Format(PyExc_TypeError, "bound step(): position %zd must be a real number, got %.50s",
                                 i, Py_TYPE(v)->tp_name);
                }
                return NULL;
            }
            self->scratch[i] = d;
        }
        self->busy = 0;
        memcpy((double *)(intptr_t)a[ARG_X], self->scratch, (size_t)n_x * sizeof(double));
    }
    int64_t status = self->fn((void *)(intptr_t)a[0], (void *)(intptr_t)a[1], a[2], (void *)(intptr_t)a[3], a[4],
                              (void *)(intptr_t)a[5], (void *)(intptr_t)a[6], a[7], (double *)(intptr_t)a[8], a[9],
                              (double *)(intptr_t)a[10], a[11]);
    return PyLong_FromLongLong(status);
}

static PyObject *bound_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"address", "args", "keepalive", NULL};
    PyObject *address, *fargs, *keepalive;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO!O:BoundStep", kwlist, &address, &PyTuple_Type, &fargs,
                                     &keepalive))
        return NULL;
    uintptr_t fn = (uintptr_t)PyLong_AsVoidPtr(address);
    if (fn == 0) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "BoundStep: address must be a non-zero function address");
        return NULL;
    }
    if (PyTuple_GET_SIZE(fargs) != N_ARGS) {
        PyErr_Format(PyExc_ValueError, "BoundStep: args must be a tuple of %d ints, got %zd", N_ARGS,
                     PyTuple_GET_SIZE(fargs));
        return NULL;
    }
    int64_t a[N_ARGS];
    for (int i = 0; i < N_ARGS; i++) {
        PyObject *item = PyTuple_GET_ITEM(fargs, i);
        int64_t v;
        if (IS_LENGTH[i])
            v = (int64_t)PyLong_AsLongLong(item);
        else
            v = (int64_t)(intptr_t)PyLong_AsVoidPtr(item); /* takes the unsigned range of addresses too */
        if (PyErr_Occurred()) {
            PyErr_Format(PyExc_ValueError, "BoundStep: args[%d] must be an int (%s)", i,
                         IS_LENGTH[i] ? "a length >= 1" : "a non-null address");
            return NULL;
        }
        if (IS_LENGTH[i] ? v < 1 : v == 0) {
            PyErr_Format(PyExc_ValueError, "BoundStep: args[%d] = %lld must be %s", i, (long long)v,
                         IS_LENGTH[i] ? "a length >= 1" : "a non-null address");
            return NULL;
        }
        a[i] = v;
    }
    BoundStep *self = (BoundStep *)type->tp_alloc(type, 0);
    if (self == NULL)
        return NULL;
    self->scratch = PyMem_Malloc((size_t)a[ARG_NX] * sizeof(double));
    if (self->scratch == NULL) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    self->vectorcall = bound_call;
    self->busy = 0;
    self->fn = (drsc_step_fn)fn; /* an integer to a function pointer: what C99 allows, unlike void* */
    memcpy(self->a, a, sizeof a);
    Py_INCREF(keepalive);
    self->keepalive = keepalive;
    return (PyObject *)self;
}

static int bound_traverse(BoundStep *self, visitproc visit, void *arg)
{
    Py_VISIT(self->keepalive);
    return 0;
}

static int bound_clear(BoundStep *self)
{
    Py_CLEAR(self->keepalive);
    return 0;
}

static void bound_dealloc(BoundStep *self)
{
    PyObject_GC_UnTrack(self);
    bound_clear(self);
    PyMem_Free(self->scratch);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *bound_get_keepalive(BoundStep *self, void *closure)
{
    (void)closure;
    if (self->keepalive == NULL) {
        PyErr_SetString(PyExc_AttributeError, "keepalive: cleared");
        return NULL;
    }
    return Py_NewRef(self->keepalive);
}

static PyGetSetDef bound_getset[] = {
    {"keepalive", (getter)bound_get_keepalive, NULL, "the objects the bound pointers point into (read-only)", NULL},
    {NULL},
};

static PyTypeObject BoundStepType = {
    PyVarObject_HEAD_INIT(NULL, 0) /* the macro ends with a comma */
    .tp_name = "drsc_rt._bound.BoundStep",
    .tp_basicsize = sizeof(BoundStep),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "A drsc_step-like C function with its 12 arguments bound; see drsc_rt/_bound.c.",
    .tp_new = bound_new,
    .tp_dealloc = (destructor)bound_dealloc,
    .tp_traverse = (traverseproc)bound_traverse,
    .tp_clear = (inquiry)bound_clear,
    .tp_call = PyVectorcall_Call,
    .tp_vectorcall_offset = offsetof(BoundStep, vectorcall),
    .tp_getset = bound_getset,
};

static struct PyModuleDef bound_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "drsc_rt._bound",
    .m_doc = "Controller.bind's fast call path (see drsc_rt/_bound.c).",
    .m_size = -1,
};

PyMODINIT_FUNC PyInit__bound(void)
{
    if (PyType_Ready(&BoundStepType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&bound_module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "BoundStep", (PyObject *)&BoundStepType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
