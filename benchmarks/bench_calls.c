/* _bench_calls: one FMI call repeated from C with the GIL held, as the master's stepping
 * kernel makes it (benchmarks/bench_master.py compiles this next to it; not part of the
 * package).  repeat_get(fmi2GetReal address, component, vrs address, values address, n,
 * count): None, or the status of the first call that failed. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);

static PyObject *repeat_get(PyObject *self, PyObject *args)
{
    PyObject *fn, *comp, *vrs, *vals;
    Py_ssize_t n, count;
    if (!PyArg_ParseTuple(args, "OOOOnn", &fn, &comp, &vrs, &vals, &n, &count))
        return NULL;
    get_real_t get = (get_real_t)PyLong_AsVoidPtr(fn);
    void *c = PyLong_AsVoidPtr(comp);
    const unsigned int *v = PyLong_AsVoidPtr(vrs);
    double *x = PyLong_AsVoidPtr(vals);
    if (PyErr_Occurred())
        return NULL;
    if (!get || !v || !x || n < 0) {
        PyErr_SetString(PyExc_ValueError, "repeat_get: a null pointer or a negative count");
        return NULL;
    }
    for (Py_ssize_t r = 0; r < count; r++) {
        int rc = get(c, v, (size_t)n, x);
        if (rc > 1)
            return PyLong_FromLong(rc);
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"repeat_get", repeat_get, METH_VARARGS, "fmi2GetReal count times from C"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_bench_calls", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__bench_calls(void) { return PyModule_Create(&module); }
