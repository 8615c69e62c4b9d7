/* _tmr_stepper: the master's stepping kernel, one communication step of every block in C.
 *
 * The master (tmr_cosim.plan) plans a run: a tmr_plan record (tmr_plan.h, the one declaration
 * of the plan, which the master's Python loop reads too) with the blocks in stepping order, for
 * each its FMI functions (fmi2SetReal, fmi2DoStep, fmi2GetReal, fmi2SetRealInputDerivatives of
 * the library the FMU was loaded from), its component, its preallocated value-reference and
 * value arrays, where each of its inputs comes from (runs of consecutive outputs of a source
 * block) and its interpolated inputs.  Kernel(address, sizes, owner) checks the record (every
 * pointer a count needs, every copy and ramp within its arrays, the record's layout against
 * the one cffi computed) and keeps `owner` (the memory) alive; step(t, h) then does for every
 * block:
 *
 *   Gauss-Seidel: copy its inputs from the sources' latest outputs, fmi2SetReal, fmi2DoStep,
 *                 fmi2GetReal, check the outputs are finite (their sum); an FMI 3.0 block
 *                 the same with fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64, and where its
 *                 fmi3DoStep says terminateSimulation, the step ends after its outputs are
 *                 read (TMR_FAIL_TERMINATED, the time in last_time)
 *   Jacobi:       first copy every block's inputs (all sources' outputs at t_k), then the rest
 *
 * Input interpolation (input_interpolation = "linear", for inputs of FMUs that declare
 * canInterpolateInputs, or FMI 3.0 inputs with intermediateUpdate): at the start of each step every block's outputs that a ramp reads are
 * kept as "snap" (their values at t_k; the previous snap becomes "prev", the values at
 * t_(k-1)).  An interpolated input is then set to its source's snap value and, with
 * fmi2SetRealInputDerivatives, the slope (cur - snap) / h where the ramp interpolates (cur is
 * the source's value at t_(k+1)), else (snap - prev) / h (0 in the first step).  An FMI 3.0
 * block gets the same lines inside its fmi3DoStep: tmr_intermediate_update below.
 *
 * step returns None, or (block index, what failed, status) with `what` an enum
 * tmr_step_failure.  The GIL stays held through the FMI calls, so a Python FMU's runtime finds
 * it taken by its own thread (the cheap path of PyGILState_Ensure); only another tool's FMU
 * (release_gil) steps with the GIL released, so that a DoStep of it that never returns leaves
 * the master's watchdog thread able to end the run.  The plan's at_block, at_call and at_t say
 * which call is running (for that watchdog's record).  Numbers are untouched
 * (copies only), so a run gives the same bits as the Python loop.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "tmr_plan.h"

typedef struct {
    PyObject_HEAD
    tmr_plan *plan;
    PyObject *owner;         /* keeps the plan's memory alive */
    int interpolate;         /* some block has ramps: keep the snapshots */
} Kernel;

static void kernel_dealloc(Kernel *self)
{
    Py_CLEAR(self->owner);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int bad(Py_ssize_t i, const char *what)
{
    PyErr_Format(PyExc_ValueError, "step plan, block %zd: %s", i, what);
    return -1;
}

/* every pointer a count needs, every copy and ramp within its arrays */
static int check_plan(const tmr_plan *plan, int *interpolate)
{
    if (!plan->blocks && plan->n_blocks)
        return bad(0, "no block table");
    *interpolate = 0;
    for (size_t i = 0; i < plan->n_blocks; i++) {
        const tmr_block *b = &plan->blocks[i];
        if (b->fmi3 ? !b->do_step3 : !b->do_step)
            return bad((Py_ssize_t)i, "no DoStep function");
        if (b->n_in && ((b->fmi3 ? !b->set_f64 : !b->set_real) || !b->in_vrs || !b->in_vals))
            return bad((Py_ssize_t)i, "inputs without their setter or their arrays");
        if (b->n_link && ((b->fmi3 ? !b->get_f64 : !b->get_real) || !b->link_vrs ||
                          !b->link_vals))
            return bad((Py_ssize_t)i, "outputs without their getter or their arrays");
        if (b->fmi3 && b->n_ramps && (!b->iu_vals || !b->ramps || !b->deriv_vrs ||
                                      !b->derivs))
            return bad((Py_ssize_t)i, "an FMI 3.0 block's ramps need iu_vals, ramps, deriv_vrs "
                       "and derivs");
        if (!b->snap != !b->prev || (b->snap && !b->n_link))
            return bad((Py_ssize_t)i, "snap and prev go together, with outputs");
        if (b->n_copies && !b->copies)
            return bad((Py_ssize_t)i, "copies without their table");
        for (size_t j = 0; j < b->n_copies; j++) {
            const tmr_copy *c = &b->copies[j];
            if (c->src_block >= plan->n_blocks || c->dst > b->n_in ||
                c->count > b->n_in - c->dst ||
                c->src_off > plan->blocks[c->src_block].n_link ||
                c->count > plan->blocks[c->src_block].n_link - c->src_off)
                return bad((Py_ssize_t)i, "a copy is out of range");
        }
        if (!b->fmi3 && b->n_ramps && (!b->ramps || !b->set_derivs || !b->deriv_vrs ||
                                       !b->orders || !b->derivs))
            return bad((Py_ssize_t)i, "ramps without fmi2SetRealInputDerivatives or their "
                       "arrays");
        for (size_t j = 0; j < b->n_ramps; j++) {
            const tmr_ramp *r = &b->ramps[j];
            if (r->input >= b->n_in || r->src_block >= plan->n_blocks ||
                r->src_off >= plan->blocks[r->src_block].n_link ||
                !plan->blocks[r->src_block].snap)
                return bad((Py_ssize_t)i, "a ramp is out of range");
            *interpolate = 1;
        }
    }
    return 0;
}

/* Kernel(address, sizes, owner): address of a tmr_plan; sizes: (sizeof tmr_plan, tmr_block,
 * tmr_copy, tmr_ramp) as the caller laid them out; owner: kept alive with the kernel. */
static int kernel_init(Kernel *self, PyObject *args, PyObject *kwds)
{
    PyObject *address, *owner;
    Py_ssize_t sizes[4];
    static char *kwlist[] = {"address", "sizes", "owner", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O(nnnn)O", kwlist, &address, &sizes[0],
                                     &sizes[1], &sizes[2], &sizes[3], &owner))
        return -1;
    const size_t ours[4] = {sizeof(tmr_plan), sizeof(tmr_block), sizeof(tmr_copy),
                            sizeof(tmr_ramp)};
    for (int i = 0; i < 4; i++)
        if ((size_t)sizes[i] != ours[i]) {
            PyErr_Format(PyExc_ValueError, "step plan: the caller's layout differs from the "
                         "kernel's (record %d: %zd bytes, here %zu): rebuild the kernel", i,
                         sizes[i], ours[i]);
            return -1;
        }
    tmr_plan *plan = PyLong_AsVoidPtr(address);
    if (!plan) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "step plan: a null address");
        return -1;
    }
    int interpolate;
    if (check_plan(plan, &interpolate) < 0)
        return -1;
    Py_INCREF(owner);
    Py_XSETREF(self->owner, owner);  /* a second __init__ releases the first plan's owner */
    self->plan = plan;
    self->interpolate = interpolate;
    return 0;
}

static inline void gather(const tmr_plan *plan, const tmr_block *b)
{
    for (size_t j = 0; j < b->n_copies; j++) {
        const tmr_copy *c = &b->copies[j];
        memcpy(b->in_vals + c->dst, plan->blocks[c->src_block].link_vals + c->src_off,
               c->count * sizeof(double));
    }
}

/* where a step failed: block -1 for none */
typedef struct {
    long block;
    int what, status;
} Failed;

static PyObject *failure(const Failed *f)
{
    if (f->block < 0)
        Py_RETURN_NONE;
    return Py_BuildValue("(nii)", (Py_ssize_t)f->block, f->what, f->status);
}

/* where the step is, for the master's watchdog thread (plain stores: it reads them only when
 * a call has not returned for seconds) */
#define AT(plan, i, call) ((plan)->at_block = (long)(i), (plan)->at_call = (call))
#define FAIL(i, w, rc) (f->block = (long)(i), f->what = (w), f->status = (rc), 1)

/* Block i's inputs: gathered from their sources (Gauss-Seidel), the interpolated ones set to
 * their sources' values at t_k with their slopes, then set (fmi2SetReal and
 * fmi2SetRealInputDerivatives, or fmi3SetFloat64: its ramps answered inside its step); 0, or 1
 * with *f filled. */
static inline int set_block_inputs(tmr_plan *plan, size_t i, tmr_block *b, double t, double h,
                                   int have_prev, Failed *f)
{
    if (!plan->jacobi)
        gather(plan, b);
    for (size_t j = 0; j < b->n_ramps; j++) {
        const tmr_ramp *r = &b->ramps[j];
        const tmr_block *src = &plan->blocks[r->src_block];
        double snap = src->snap[r->src_off];
        b->in_vals[r->input] = snap;
        b->derivs[j] = !r->extrapolate ? (src->link_vals[r->src_off] - snap) / h
                       : have_prev    ? (snap - src->prev[r->src_off]) / h
                                      : 0.0;
    }
    AT(plan, i, TMR_FAIL_SET_REAL);
    int rc = b->fmi3 ? b->set_f64(b->component, b->in_vrs, b->n_in, b->in_vals, b->n_in)
                     : b->set_real(b->component, b->in_vrs, b->n_in, b->in_vals);
    if (rc > 1)
        return FAIL(i, TMR_FAIL_SET_REAL, rc);
    if (b->fmi3) {
        b->step_t = t;   /* its ramps start here (tmr_intermediate_update) */
        b->iu_status = 0;
    } else if (b->n_ramps && (AT(plan, i, TMR_FAIL_SET_DERIVATIVES), 1) &&
               (rc = b->set_derivs(b->component, b->deriv_vrs, b->n_ramps, b->orders,
                                   b->derivs)) > 1)
        return FAIL(i, TMR_FAIL_SET_DERIVATIVES, rc);
    return 0;
}

/* Block i's step, then its outputs read and checked finite (their sum); an FMI 3.0 block that
 * ended the simulation or returned early ends the step after its outputs are read.  With
 * `gil_held`, another tool's DoStep (release_gil) runs with the GIL released.  0, or 1 with
 * *f filled. */
static inline int step_block(tmr_plan *plan, size_t i, tmr_block *b, double t, double h,
                             int gil_held, Failed *f)
{
    int rc;
    enum tmr_step_failure ended = TMR_FAIL_DO_STEP;  /* DO_STEP: no, it did not end */
    AT(plan, i, TMR_FAIL_DO_STEP);
    PyThreadState *released = gil_held && b->release_gil ? PyEval_SaveThread() : NULL;
    _Bool event = 0, terminate = 0, early = 0;
    if (!b->fmi3)
        rc = b->do_step(b->component, t, h, 1);
    else {
        b->last_time = t + h;
        rc = b->do_step3(b->component, t, h, 1, &event, &terminate, &early, &b->last_time);
    }
    if (released)
        PyEval_RestoreThread(released);
    if (b->fmi3 && rc <= 1 && (terminate || early))
        ended = terminate ? TMR_FAIL_TERMINATED : TMR_FAIL_EARLY_RETURN;
    if (rc > 1)
        return FAIL(i, TMR_FAIL_DO_STEP, rc);
    if (b->fmi3 && b->iu_status > 1)
        return FAIL(i, TMR_FAIL_SET_REAL, b->iu_status);
    if (b->n_link) {
        AT(plan, i, TMR_FAIL_GET_REAL);
        rc = b->fmi3 ? b->get_f64(b->component, b->link_vrs, b->n_link, b->link_vals, b->n_link)
                     : b->get_real(b->component, b->link_vrs, b->n_link, b->link_vals);
        if (rc > 1)
            return FAIL(i, TMR_FAIL_GET_REAL, rc);
        double sum = 0.0;
        for (size_t j = 0; j < b->n_link; j++)
            sum += b->link_vals[j];
        if (!isfinite(sum))
            return FAIL(i, TMR_FAIL_NON_FINITE, 0);
    }
    if (ended != TMR_FAIL_DO_STEP)   /* its outputs read: the row at last_time has them */
        return FAIL(i, ended, rc);
    return 0;
}

/* One communication step of every block from t (see the top); 0, or 1 with *f filled.  With
 * `gil_held`, another tool's DoStep (release_gil) runs with the GIL released. */
static int step_blocks(tmr_plan *plan, int interpolate, double t, double h, int gil_held,
                       Failed *f)
{
    int have_prev = plan->steps > 0;
    plan->steps++;
    plan->at_t = t;
    if (interpolate)
        for (size_t i = 0; i < plan->n_blocks; i++) {
            const tmr_block *b = &plan->blocks[i];
            if (b->snap) {
                memcpy(b->prev, b->snap, b->n_link * sizeof(double));
                memcpy(b->snap, b->link_vals, b->n_link * sizeof(double));
            }
        }
    if (plan->jacobi)
        for (size_t i = 0; i < plan->n_blocks; i++)
            gather(plan, &plan->blocks[i]);
    for (size_t i = 0; i < plan->n_blocks; i++) {
        tmr_block *b = &plan->blocks[i];
        if ((b->n_in && set_block_inputs(plan, i, b, t, h, have_prev, f)) ||
            step_block(plan, i, b, t, h, gil_held, f))
            return 1;
    }
    return 0;
}

static inline double term(const tmr_plan *plan, size_t block, size_t off)
{
    return plan->blocks[block].link_vals[off];
}

/* The metrics after a step to t: the operations of tmr_cosim.observers' _Integral.add and
 * _Peak.add, in their order (the same bits). */
static void add_metrics(tmr_plan *plan, double t)
{
    for (size_t i = 0; i < plan->n_integrals; i++) {
        tmr_integral *a = &plan->integrals[i];
        double e = term(plan, a->a_block, a->a_off);
        if (a->b_block >= 0)
            e -= term(plan, (size_t)a->b_block, a->b_off);
        e = fabs(e);
        double dt = t - a->t_prev;
        a->iae += 0.5 * dt * (a->prev + e);
        a->itae += 0.5 * dt * (a->t_prev * a->prev + t * e);
        if (e >= plan->threshold) {
            a->last_above = t;
            a->above = 1;
        }
        a->t_prev = t;
        a->prev = e;
    }
    for (size_t i = 0; i < plan->n_peaks; i++) {
        tmr_peak *p = &plan->peaks[i];
        double v;
        if (p->hypot) {
            double dx = term(plan, p->block[0], p->off[0]) - term(plan, p->block[1], p->off[1]);
            double dy = term(plan, p->block[2], p->off[2]) - term(plan, p->block[3], p->off[3]);
            v = sqrt(dx * dx + dy * dy);
        } else {
            v = fabs(term(plan, p->block[0], p->off[0]));
        }
        p->final = v;
        if (v > p->max) {
            p->max = v;
            p->t_max = t;
        }
    }
}

static PyObject *kernel_step_blocks(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(t, h)");
        return NULL;
    }
    tmr_plan *plan = self->plan;
    if (!plan) {
        PyErr_SetString(PyExc_RuntimeError, "the kernel has no plan");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), h = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred())
        return NULL;
    Failed f = {-1, 0, 0};
    step_blocks(plan, self->interpolate, t, h, 1, &f);
    return failure(&f);
}

static PyObject *kernel_step(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    PyObject *result = kernel_step_blocks(self, args, nargs);
    if (self->plan)
        self->plan->at_block = -1;  /* between steps: no block in a call */
    return result;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* run(t, t0, h, k, k_end, seconds): the steps k .. k_end - 1 from t (the next ones from
 * t0 + k h, as the master's Python loop computes them), with the GIL released, the metrics
 * added after each, until k_end, a failure, or `seconds` of wall time (checked every 32
 * steps); returns (steps done, None or (block, what, status)). */
static PyObject *kernel_run(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "run(t, t0, h, k, k_end, seconds)");
        return NULL;
    }
    tmr_plan *plan = self->plan;
    if (!plan) {
        PyErr_SetString(PyExc_RuntimeError, "the kernel has no plan");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), t0 = PyFloat_AsDouble(args[1]);
    double h = PyFloat_AsDouble(args[2]), seconds = PyFloat_AsDouble(args[5]);
    long k = PyLong_AsLong(args[3]), k_end = PyLong_AsLong(args[4]);
    if (PyErr_Occurred())
        return NULL;
    Failed f = {-1, 0, 0};
    int metrics = plan->n_integrals || plan->n_peaks;
    PyThreadState *ts = PyEval_SaveThread();
    double deadline = now() + seconds;
    while (k < k_end) {
        if (step_blocks(plan, self->interpolate, t, h, 0, &f))
            break;
        k++;
        t = t0 + (double)k * h;
        if (metrics)
            add_metrics(plan, t);
        if (!(k & 31) && now() > deadline)
            break;
    }
    PyEval_RestoreThread(ts);
    plan->at_block = -1;
    PyObject *failed = failure(&f);
    return failed ? Py_BuildValue("(lN)", k, failed) : NULL;
}

/* An FMI 3.0 instance's intermediateUpdate (its instanceEnvironment a tmr_iu_env): the inputs
 * the block ramps, at `time`, on the lines the step set up (the FMI 2.0 slave computes the
 * same u + du (t' - t) from fmi2SetRealInputDerivatives), set with fmi3SetFloat64. */
static void tmr_intermediate_update(void *env, double time, bool set_requested,
                                    bool get_allowed, bool step_finished,
                                    bool can_return_early, bool *early_return_requested,
                                    double *early_return_time)
{
    (void)get_allowed, (void)step_finished, (void)can_return_early, (void)early_return_time;
    if (early_return_requested)
        *early_return_requested = false;
    const tmr_iu_env *e = env;
    tmr_block *b = e ? e->block : NULL;
    if (!b || !set_requested || !b->n_ramps || !b->iu_vals)
        return;
    for (size_t j = 0; j < b->n_ramps; j++)
        b->iu_vals[j] = b->in_vals[b->ramps[j].input] + b->derivs[j] * (time - b->step_t);
    int rc = b->set_f64(b->component, b->deriv_vrs, b->n_ramps, b->iu_vals, b->n_ramps);
    if (rc > b->iu_status)
        b->iu_status = rc;
}

#include "tmr_row.c" /* row(t): the recorded values as results.csv's row */

static PyMethodDef kernel_methods[] = {
    {"row", (PyCFunction)(void (*)(void))kernel_row, METH_FASTCALL,
     "row(t): the recorded values now, as results.csv's row; None: read them in Python"},
    {"step", (PyCFunction)(void (*)(void))kernel_step, METH_FASTCALL,
     "step(t, h): one communication step of every block; None or (block, what, status)"},
    {"run", (PyCFunction)(void (*)(void))kernel_run, METH_FASTCALL,
     "run(t, t0, h, k, k_end, seconds): the steps k .. k_end - 1, the metrics added; "
     "(steps done, None or (block, what, status))"},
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

#include "tmr_ode.c" /* the one ODE's evaluation: ode_evaluate, module_methods */

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_tmr_stepper",
    "The master's stepping kernel: one communication step of every block in C.", -1,
    module_methods, NULL, NULL, NULL, NULL,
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
    /* the address of tmr_intermediate_update, for FMI 3.0 instantiations */
    if (PyModule_AddObject(m, "intermediate_update",
                           PyLong_FromVoidPtr((void *)(uintptr_t)&tmr_intermediate_update)) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
