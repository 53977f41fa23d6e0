/* The engine's per-step helpers in C (docs/native.md): the recorder's row and the finite
 * check of cosim/observers.py, over the slaves' own value lists.  Each does what the Python
 * code beside it in observers.py does (the reference, run with SHIPCOSIM_NATIVE=0).
 * Built on first use by cosim/native.py. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* record(addr, width, k, lists): row k of the recorder's float64 array at addr (width values
 * a row) is the lists' values side by side.  A list whose length changed is an error. */
static PyObject *record(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4 || !PyTuple_CheckExact(args[3])) {
        PyErr_SetString(PyExc_TypeError, "record(addr, width, k, lists)");
        return NULL;
    }
    double *base = (double *)PyLong_AsVoidPtr(args[0]);
    Py_ssize_t width = PyLong_AsSsize_t(args[1]), k = PyLong_AsSsize_t(args[2]);
    if (PyErr_Occurred())
        return NULL;
    double *row = base + k * width;
    Py_ssize_t at = 0, n = PyTuple_GET_SIZE(args[3]);
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *lst = PyTuple_GET_ITEM(args[3], j);
        if (!PyList_CheckExact(lst)) {
            PyErr_SetString(PyExc_TypeError, "record: the values must be lists");
            return NULL;
        }
        Py_ssize_t m = PyList_GET_SIZE(lst);
        if (at + m > width) {
            PyErr_SetString(PyExc_ValueError, "record: the lists outgrew the row");
            return NULL;
        }
        for (Py_ssize_t i = 0; i < m; i++) {
            PyObject *o = PyList_GET_ITEM(lst, i);
            double x = PyFloat_CheckExact(o) ? PyFloat_AS_DOUBLE(o) : PyFloat_AsDouble(o);
            if (x == -1.0 && PyErr_Occurred())
                return NULL;
            row[at + i] = x;
        }
        at += m;
    }
    if (at != width) {
        PyErr_SetString(PyExc_ValueError, "record: the lists no longer fill the row");
        return NULL;
    }
    Py_RETURN_NONE;
}

/* nonfinite(lists) -> the index of the first list holding a NaN or an infinity, or -1. */
static PyObject *nonfinite(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 1 || !PyTuple_CheckExact(args[0])) {
        PyErr_SetString(PyExc_TypeError, "nonfinite(lists)");
        return NULL;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(args[0]);
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *lst = PyTuple_GET_ITEM(args[0], j);
        if (!PyList_CheckExact(lst)) {
            PyErr_SetString(PyExc_TypeError, "nonfinite: the values must be lists");
            return NULL;
        }
        Py_ssize_t m = PyList_GET_SIZE(lst);
        for (Py_ssize_t i = 0; i < m; i++) {
            PyObject *o = PyList_GET_ITEM(lst, i);
            double x = PyFloat_CheckExact(o) ? PyFloat_AS_DOUBLE(o) : PyFloat_AsDouble(o);
            if (x == -1.0 && PyErr_Occurred())
                return NULL;
            if (!isfinite(x))
                return PyLong_FromSsize_t(j);
        }
    }
    return PyLong_FromLong(-1);
}

static PyMethodDef methods[] = {
    {"record", (PyCFunction)(void (*)(void))record, METH_FASTCALL,
     "the recorder's row k from the slaves' lists (cosim/observers.py)"},
    {"nonfinite", (PyCFunction)(void (*)(void))nonfinite, METH_FASTCALL,
     "the first list with a non-finite value, or -1 (cosim/observers.py)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_shipcosim_engine",
                                    "The engine's per-step helpers (docs/native.md)", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__shipcosim_engine(void) { return PyModule_Create(&module); }
