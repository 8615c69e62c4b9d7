/* _tmr_stepper: the master's stepping kernel, one communication step of every block in C.
 *
 * The master (tmr_cosim.master) plans a run in Python: the blocks in stepping order, for each
 * its FMI functions (fmi2SetReal, fmi2DoStep, fmi2GetReal of the library the FMU was loaded
 * from), its component, its preallocated value-reference and value arrays, and where each of
 * its inputs comes from (runs of consecutive values copied out of a source's output array).
 * Kernel.step(t, h) then does for every block what the Python loop of the master does:
 *
 *   Gauss-Seidel: copy its inputs from the sources' latest outputs, fmi2SetReal, fmi2DoStep,
 *                 fmi2GetReal, check the outputs are finite (their sum, as the Python loop)
 *   Jacobi:       first copy every block's inputs (all sources' outputs at t_k), then the rest
 *
 * Input interpolation (the master's input_interpolation = "linear", for inputs of FMUs that
 * declare canInterpolateInputs): at the start of each step every block's outputs are kept as
 * "snap" (their values at t_k; the previous snap becomes "prev", the values at t_(k-1)).  An
 * interpolated input is then set to its source's snap value and, with
 * fmi2SetRealInputDerivatives, the slope (cur - snap) / h if the source has already stepped
 * (cur is its value at t_(k+1): the straight line from t_k to t_(k+1)), else the slope
 * (snap - prev) / h (the line through t_(k-1) and t_k, extrapolated; 0 in the first step).
 *
 * Returns None, or (block index, what failed, status): what = 0 fmi2SetReal, 1 fmi2DoStep,
 * 2 fmi2GetReal (status > fmi2Warning), 3 a non-finite output (status 0),
 * 4 fmi2SetRealInputDerivatives.  The master turns that into its usual errors.  The GIL stays held through the FMI calls, so a Python FMU's
 * runtime finds it taken by its own thread (the cheap path of PyGILState_Ensure).
 *
 * The kernel holds raw pointers: the master keeps the arrays, the components and the loaded
 * libraries alive for as long as it keeps the kernel.  Numbers are untouched (copies only), so
 * a run gives the same bits as the Python loop.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

typedef int (*set_real_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_t)(void *, double, double, int);
typedef int (*set_derivs_t)(void *, const unsigned int *, size_t, const int *, const double *);

typedef struct {
    Py_ssize_t dst, src_off, count;
    const double *src;
} Copy;

typedef struct {
    Py_ssize_t input;        /* index into the block's inputs */
    const double *cur;       /* the source's output: now, at t_k (snap) and at t_(k-1) (prev) */
    const double *snap;
    const double *prev;
    int extrapolate;         /* 1: the source steps after this block (or Jacobi) */
} Ramp;

typedef struct {
    set_real_t set_real;
    get_real_t get_real;
    do_step_t do_step;
    void *component;
    const unsigned int *in_vrs;
    double *in_vals;
    size_t n_in;
    const unsigned int *link_vrs;
    double *link_vals;
    size_t n_link;
    Copy *copies;
    size_t n_copies;
    double *snap, *prev;     /* this block's outputs at t_k and t_(k-1) (NULL: none kept) */
    set_derivs_t set_derivs;
    const unsigned int *deriv_vrs;
    const int *orders;
    double *derivs;
    Ramp *ramps;
    size_t n_ramps;
} Block;

typedef struct {
    PyObject_HEAD
    Block *blocks;
    Py_ssize_t n_blocks;
    int jacobi;
    int interpolate;         /* some block has ramps: keep the snapshots */
    long steps;              /* steps done: the first has no t_(k-1) */
} Kernel;

static void kernel_dealloc(Kernel *self)
{
    if (self->blocks)
        for (Py_ssize_t i = 0; i < self->n_blocks; i++) {
            PyMem_Free(self->blocks[i].copies);
            PyMem_Free(self->blocks[i].ramps);
        }
    PyMem_Free(self->blocks);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static void *as_pointer(PyObject *item)
{
    return item == Py_None ? NULL : PyLong_AsVoidPtr(item);
}

/* Kernel(blocks, jacobi): blocks is a list of 17-tuples
 * (set_real, get_real, do_step, component, in_vrs, in_vals, n_in, link_vrs, link_vals, n_link,
 *  copies, snap, prev, set_derivs, deriv_vrs, orders, derivs, ramps) of addresses (ints, or
 *  None) and sizes; copies is a list of (dst, src address, src offset, count), ramps a list of
 *  (input, src block index, src offset, extrapolate).  snap and prev are arrays of n_link
 *  doubles (or None where no ramp reads this block); derivs has one double per ramp. */
static int kernel_init(Kernel *self, PyObject *args, PyObject *kwds)
{
    PyObject *blocks;
    int jacobi;
    static char *kwlist[] = {"blocks", "jacobi", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!p", kwlist, &PyList_Type, &blocks, &jacobi))
        return -1;
    Py_ssize_t n = PyList_GET_SIZE(blocks);
    Block *table = PyMem_Calloc(n ? (size_t)n : 1, sizeof *table);
    if (!table) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *row = PyList_GET_ITEM(blocks, i), *copies;
        Block *b = &table[i];
        PyObject *f[10];
        if (!PyTuple_Check(row) || PyTuple_GET_SIZE(row) != 18) {
            PyErr_Format(PyExc_TypeError, "block %zd: expected an 18-tuple", i);
            goto fail;
        }
        for (int j = 0; j < 10; j++)
            f[j] = PyTuple_GET_ITEM(row, j);
        b->set_real = (set_real_t)as_pointer(f[0]);
        b->get_real = (get_real_t)as_pointer(f[1]);
        b->do_step = (do_step_t)as_pointer(f[2]);
        b->component = as_pointer(f[3]);
        b->in_vrs = as_pointer(f[4]);
        b->in_vals = as_pointer(f[5]);
        b->n_in = PyLong_AsSize_t(f[6]);
        b->link_vrs = as_pointer(f[7]);
        b->link_vals = as_pointer(f[8]);
        b->n_link = PyLong_AsSize_t(f[9]);
        if (PyErr_Occurred())
            goto fail;
        if (!b->do_step || (b->n_in && (!b->set_real || !b->in_vrs || !b->in_vals)) ||
            (b->n_link && (!b->get_real || !b->link_vrs || !b->link_vals))) {
            PyErr_Format(PyExc_ValueError, "block %zd: a needed pointer is missing", i);
            goto fail;
        }
        copies = PyTuple_GET_ITEM(row, 10);
        if (!PyList_Check(copies)) {
            PyErr_Format(PyExc_TypeError, "block %zd: copies must be a list", i);
            goto fail;
        }
        b->n_copies = (size_t)PyList_GET_SIZE(copies);
        b->copies = PyMem_Calloc(b->n_copies ? b->n_copies : 1, sizeof *b->copies);
        if (!b->copies) {
            PyErr_NoMemory();
            goto fail;
        }
        for (size_t j = 0; j < b->n_copies; j++) {
            Copy *c = &b->copies[j];
            PyObject *item = PyList_GET_ITEM(copies, (Py_ssize_t)j);
            PyObject *src;
            if (!PyArg_ParseTuple(item, "nOnn", &c->dst, &src, &c->src_off, &c->count))
                goto fail;
            c->src = as_pointer(src);
            if (PyErr_Occurred())
                goto fail;
            if (!c->src || c->dst < 0 || c->src_off < 0 || c->count < 0 ||
                (size_t)(c->dst + c->count) > b->n_in) {
                PyErr_Format(PyExc_ValueError, "block %zd: copy %zu is out of range", i, j);
                goto fail;
            }
        }
    }
    /* the snapshots, then the ramps, which refer to other blocks' snapshots */
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *row = PyList_GET_ITEM(blocks, i);
        Block *b = &table[i];
        b->snap = as_pointer(PyTuple_GET_ITEM(row, 11));
        b->prev = as_pointer(PyTuple_GET_ITEM(row, 12));
        if (PyErr_Occurred())
            goto fail;
        if (!b->snap != !b->prev || (b->snap && !b->n_link)) {
            PyErr_Format(PyExc_ValueError, "block %zd: snap and prev go together", i);
            goto fail;
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *row = PyList_GET_ITEM(blocks, i), *ramps;
        Block *b = &table[i];
        b->set_derivs = (set_derivs_t)as_pointer(PyTuple_GET_ITEM(row, 13));
        b->deriv_vrs = as_pointer(PyTuple_GET_ITEM(row, 14));
        b->orders = as_pointer(PyTuple_GET_ITEM(row, 15));
        b->derivs = as_pointer(PyTuple_GET_ITEM(row, 16));
        if (PyErr_Occurred())
            goto fail;
        ramps = PyTuple_GET_ITEM(row, 17);
        if (!PyList_Check(ramps)) {
            PyErr_Format(PyExc_TypeError, "block %zd: ramps must be a list", i);
            goto fail;
        }
        b->n_ramps = (size_t)PyList_GET_SIZE(ramps);
        if (b->n_ramps && (!b->set_derivs || !b->deriv_vrs || !b->orders || !b->derivs)) {
            PyErr_Format(PyExc_ValueError, "block %zd: ramps need fmi2SetRealInputDerivatives "
                         "and its arrays", i);
            goto fail;
        }
        b->ramps = PyMem_Calloc(b->n_ramps ? b->n_ramps : 1, sizeof *b->ramps);
        if (!b->ramps) {
            PyErr_NoMemory();
            goto fail;
        }
        for (size_t j = 0; j < b->n_ramps; j++) {
            Ramp *r = &b->ramps[j];
            Py_ssize_t src, off;
            int extrapolate;
            if (!PyArg_ParseTuple(PyList_GET_ITEM(ramps, (Py_ssize_t)j), "nnnp", &r->input,
                                  &src, &off, &extrapolate))
                goto fail;
            if (src < 0 || src >= n || off < 0 || (size_t)off >= table[src].n_link ||
                !table[src].snap || r->input < 0 || (size_t)r->input >= b->n_in) {
                PyErr_Format(PyExc_ValueError, "block %zd: ramp %zu is out of range", i, j);
                goto fail;
            }
            r->cur = table[src].link_vals + off;
            r->snap = table[src].snap + off;
            r->prev = table[src].prev + off;
            r->extrapolate = extrapolate;
            self->interpolate = 1;
        }
    }
    self->blocks = table;
    self->n_blocks = n;
    self->jacobi = jacobi;
    self->steps = 0;
    return 0;
fail:
    for (Py_ssize_t i = 0; i < n; i++) {
        PyMem_Free(table[i].copies);
        PyMem_Free(table[i].ramps);
    }
    PyMem_Free(table);
    return -1;
}

static inline void gather(const Block *b)
{
    for (size_t j = 0; j < b->n_copies; j++) {
        const Copy *c = &b->copies[j];
        memcpy(b->in_vals + c->dst, c->src + c->src_off, (size_t)c->count * sizeof(double));
    }
}

static PyObject *failure(Py_ssize_t block, int what, int status)
{
    return Py_BuildValue("(nii)", block, what, status);
}

static PyObject *kernel_step(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(t, h)");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), h = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred())
        return NULL;
    int have_prev = self->steps > 0;
    self->steps++;
    if (self->interpolate)
        for (Py_ssize_t i = 0; i < self->n_blocks; i++) {
            const Block *b = &self->blocks[i];
            if (b->snap) {
                memcpy(b->prev, b->snap, b->n_link * sizeof(double));
                memcpy(b->snap, b->link_vals, b->n_link * sizeof(double));
            }
        }
    if (self->jacobi)
        for (Py_ssize_t i = 0; i < self->n_blocks; i++)
            gather(&self->blocks[i]);
    for (Py_ssize_t i = 0; i < self->n_blocks; i++) {
        const Block *b = &self->blocks[i];
        int rc;
        if (b->n_in) {
            if (!self->jacobi)
                gather(b);
            for (size_t j = 0; j < b->n_ramps; j++) {
                const Ramp *r = &b->ramps[j];
                double snap = *r->snap;
                b->in_vals[r->input] = snap;
                b->derivs[j] = !r->extrapolate ? (*r->cur - snap) / h
                               : have_prev    ? (snap - *r->prev) / h
                                              : 0.0;
            }
            if ((rc = b->set_real(b->component, b->in_vrs, b->n_in, b->in_vals)) > 1)
                return failure(i, 0, rc);
            if (b->n_ramps &&
                (rc = b->set_derivs(b->component, b->deriv_vrs, b->n_ramps, b->orders,
                                    b->derivs)) > 1)
                return failure(i, 4, rc);
        }
        if ((rc = b->do_step(b->component, t, h, 1)) > 1)
            return failure(i, 1, rc);
        if (b->n_link) {
            if ((rc = b->get_real(b->component, b->link_vrs, b->n_link, b->link_vals)) > 1)
                return failure(i, 2, rc);
            double sum = 0.0;
            for (size_t j = 0; j < b->n_link; j++)
                sum += b->link_vals[j];
            if (!isfinite(sum))
                return failure(i, 3, 0);
        }
    }
    Py_RETURN_NONE;
}

/* For benchmarks: one of a block's three FMI calls, `count` times, with the GIL held as in
 * step(); None or (block, what, status) like step(). */
static PyObject *kernel_repeat(Kernel *self, PyObject *args)
{
    Py_ssize_t i, count;
    int what;
    double t = 0.0, h = 0.0;
    if (!PyArg_ParseTuple(args, "nin|dd", &i, &what, &count, &t, &h))
        return NULL;
    if (i < 0 || i >= self->n_blocks || what < 0 || what > 2) {
        PyErr_SetString(PyExc_IndexError, "no such block or call");
        return NULL;
    }
    const Block *b = &self->blocks[i];
    for (Py_ssize_t r = 0; r < count; r++) {
        int rc = what == 0 ? b->set_real(b->component, b->in_vrs, b->n_in, b->in_vals)
                 : what == 1 ? b->do_step(b->component, t, h, 1)
                             : b->get_real(b->component, b->link_vrs, b->n_link, b->link_vals);
        if (rc > 1)
            return failure(i, what, rc);
    }
    Py_RETURN_NONE;
}

static PyMethodDef kernel_methods[] = {
    {"step", (PyCFunction)(void (*)(void))kernel_step, METH_FASTCALL,
     "step(t, h): one communication step of every block; None or (block, what, status)"},
    {"repeat", (PyCFunction)kernel_repeat, METH_VARARGS,
     "repeat(block, what, count, t=0, h=0): one FMI call count times (for benchmarks)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "_tmr_stepper.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The master's stepping kernel (see the module's source for the protocol).",
    .tp_methods = kernel_methods,
    .tp_init = (initproc)kernel_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_tmr_stepper",
    "The master's stepping kernel: one communication step of every block in C.", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__tmr_stepper(void)
{
    if (PyType_Ready(&KernelType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m)
        return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
