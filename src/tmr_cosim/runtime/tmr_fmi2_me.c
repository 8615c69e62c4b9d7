/* tmr-fmi2's Model Exchange room (FMI 2.0, section 3; included by tmr_fmi2_core.c).
 *
 * An instance made with fmuType = fmi2ModelExchange asks its slave, at fmi2Instantiate and at
 * fmi2Reset, for `_tmr_me_start()`: the number of continuous states (a slave without it, or
 * that refuses, makes fmi2Instantiate fail with its reason).  After fmi2ExitInitializationMode
 * the instance is in Event Mode; fmi2EnterContinuousTimeMode and fmi2EnterEventMode move it
 * between the two modes, with the same "illegal call sequence" refusals as the Co-Simulation
 * state machine.  The host sets the time (`_tmr_me_set_time(t)`) and the states
 * (`_tmr_me_set_states(tuple)`), and reads the states (`_tmr_me_get_states()`) and their
 * derivatives (`_tmr_me_derivatives()`): sequences of nx floats, checked for their length
 * and type.  The blocks have no event indicators and no discrete states: fmi2NewDiscreteStates
 * says nothing is needed and no time event is pending, fmi2CompletedIntegratorStep asks for no
 * event, fmi2GetEventIndicators serves nz = 0, and the nominal of every state is 1.
 *
 * Where the slave has a C kernel (tmr_kernel.h, "Model Exchange"), the time, the states, the
 * inputs, the outputs and the derivatives are served from it, with no Python and without the
 * GIL: fmi2SetTime and fmi2SetContinuousStates write its record, fmi2GetReal computes the
 * outputs once after a change (me_fresh), fmi2GetDerivatives calls its right-hand side.  A
 * derivative that is not finite, and everything else, goes to the slave's Python, which
 * reads the kernel first and words the message.  Without a kernel every function runs the
 * slave's Python with the GIL held; a Python exception is fmi2Error with its text, as
 * elsewhere. */

/* after fmi2ExitInitializationMode: the kernel serves Model Exchange where it has its entries
 * and the states the slave said; else its Python does (and the slave drops the kernel) */
static void me_attach_kernel(Instance *s)
{
    tmr_kernel *k = s->kernel;
    if (k->derivatives && k->outputs && k->n_state == s->nx && (k->state || !s->nx)) {
        s->me_fresh = 0;
        return;
    }
    logf_(s, fmi2Warning, "%s: the slave's C kernel cannot serve Model Exchange; its Python "
          "does", FN_NAME(s, F_ExitInitializationMode));
    detach_kernel(s);
    if (PyObject_SetAttrString(s->slave, "_kernel", Py_None) != 0)
        PyErr_Clear();
}

/* with the GIL held: the slave's number of continuous states into s->nx; 0 with a Python
 * exception set where it has none or refuses */
static int me_start(Instance *s)
{
    if (!s->m[M_tmr_me_start] || !s->m[M_tmr_me_set_time] || !s->m[M_tmr_me_get_states] ||
        !s->m[M_tmr_me_set_states] || !s->m[M_tmr_me_derivatives]) {
        PyErr_SetString(PyExc_TypeError, "this FMU supports Co-Simulation only: its slave has "
                        "no Model Exchange methods (_tmr_me_start, ...)");
        return 0;
    }
    PyObject *n = PyObject_CallNoArgs(s->m[M_tmr_me_start]);
    if (!n)
        return 0;
    Py_ssize_t nx = PyLong_Check(n) ? PyLong_AsSsize_t(n) : -1;
    Py_DECREF(n);
    if (nx < 0) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "_tmr_me_start did not return a number of states");
        return 0;
    }
    s->nx = (size_t)nx;
    return 1;
}

/* n (nx or nz, named by `arg`) against what the FMU has */
static int me_n_ok(Instance *s, Fn fn, const char *arg, size_t n, size_t want,
                   const char *what)
{
    if (n == want)
        return 1;
    logf_(s, fmi2Error, "%s: %s = %zu, but this FMU has %zu %s", FN_NAME(s, fn), arg, n, want,
          what);
    return 0;
}

/* a method of no arguments returning n floats, into out[] (with the GIL held) */
static fmi2Status me_read(Instance *s, Fn fn, Method method, fmi2Real out[], size_t n)
{
    PyObject *result = PyObject_CallNoArgs(s->m[method]);
    if (!result)
        return python_failed(s, fn, METHODS[method].name);
    fmi2Status status = fmi2OK;
    char tn[128];
    PyObject *seq = PySequence_Fast(result, "");
    if (!seq) {
        status = slave_failed(s, fn, "%s returned a %s, not a sequence of floats",
                              METHODS[method].name, type_name(result, tn, sizeof tn));
    } else if ((size_t)PySequence_Size(seq) != n) {
        status = slave_failed(s, fn, "%s returned %zd values for %zu states",
                              METHODS[method].name, PySequence_Size(seq), n);
    } else {
        for (size_t i = 0; i < n; i++) {
            double v = PyFloat_AsDouble(item_of(seq, i));
            if (v == -1.0 && PyErr_Occurred()) {
                status = slave_failed(s, fn, "%s: state %zu is not a float",
                                      METHODS[method].name, i);
                break;
            }
            out[i] = v;
        }
    }
    Py_XDECREF(seq);
    Py_DECREF(result);
    flush(s);
    return status;
}

static fmi2Status EnterEventMode(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_EnterEventMode))
        return fmi2Error;
    s->state = S_EVENT;
    return fmi2OK;
}

static fmi2Status NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    Instance *s = c;
    if (!allowed(s, F_NewDiscreteStates) || !nonnull(s, F_NewDiscreteStates, info, "eventInfo"))
        return fmi2Error;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

static fmi2Status EnterContinuousTimeMode(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_EnterContinuousTimeMode))
        return fmi2Error;
    s->state = S_CONTINUOUS;
    return fmi2OK;
}

static fmi2Status CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorTo,
                                          fmi2Boolean *enterEventMode,
                                          fmi2Boolean *terminateSimulation)
{
    Instance *s = c;
    (void)noSetFMUStatePriorTo;
    if (!allowed(s, F_CompletedIntegratorStep) ||
        !nonnull(s, F_CompletedIntegratorStep, enterEventMode, "enterEventMode") ||
        !nonnull(s, F_CompletedIntegratorStep, terminateSimulation, "terminateSimulation"))
        return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

static fmi2Status SetTime(fmi2Component c, fmi2Real time)
{
    Instance *s = c;
    if (!allowed(s, F_SetTime))
        return fmi2Error;
    if (!isfinite(time)) {
        logf_(s, fmi2Error, "%s: time = %g is not finite", FN_NAME(s, F_SetTime), time);
        return fmi2Error;
    }
    if (s->kernel) {
        s->kernel->values[s->kernel->time_vr] = time;
        s->me_fresh = 0;
        return fmi2OK;
    }
    PyGILState_STATE g = py_enter(s);
    PyObject *t = PyFloat_FromDouble(time);
    PyObject *args = t ? PyTuple_Pack(1, t) : NULL;
    Py_XDECREF(t);
    fmi2Status status = args ? invoke(s, F_SetTime, M_tmr_me_set_time, args, 0)
                             : python_failed(s, F_SetTime, METHODS[M_tmr_me_set_time].name);
    Py_XDECREF(args);
    py_leave(s, g);
    return status;
}

static fmi2Status SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    Instance *s = c;
    if (!allowed(s, F_SetContinuousStates) ||
        !me_n_ok(s, F_SetContinuousStates, "nx", nx, s->nx, "continuous states"))
        return fmi2Error;
    if (nx == 0)
        return fmi2OK;
    if (!nonnull(s, F_SetContinuousStates, x, "x[]"))
        return fmi2Error;
    if (s->kernel) {
        memcpy(s->kernel->state, x, nx * sizeof *x);
        s->me_fresh = 0;
        return fmi2OK;
    }
    PyGILState_STATE g = py_enter(s);
    PyObject *values = PyTuple_New((Py_ssize_t)nx);
    int ok = values != NULL;
    for (size_t i = 0; ok && i < nx; i++) {
        PyObject *v = PyFloat_FromDouble(x[i]);
        ok = v && PyTuple_SetItem(values, (Py_ssize_t)i, v) == 0;
    }
    PyObject *args = ok ? PyTuple_Pack(1, values) : NULL;
    Py_XDECREF(values);
    fmi2Status status = args ? invoke(s, F_SetContinuousStates, M_tmr_me_set_states, args, 0)
                             : python_failed(s, F_SetContinuousStates,
                                             METHODS[M_tmr_me_set_states].name);
    Py_XDECREF(args);
    py_leave(s, g);
    return status;
}

/* fmi2GetDerivatives (derivatives) or fmi2GetContinuousStates from the kernel: 1 where it
 * served them (a derivative that is not finite: 0, for the slave's Python to say) */
static int kernel_me_read(tmr_kernel *k, int derivatives, fmi2Real out[], size_t nx)
{
    if (!derivatives) {
        memcpy(out, k->state, nx * sizeof *out);
        return 1;
    }
    k->derivatives(k, out);
    double sum = 0.0;
    for (size_t i = 0; i < nx; i++)
        sum += out[i];
    return isfinite(sum);
}

/* fmi2GetDerivatives and fmi2GetContinuousStates: nx floats from the slave */
static fmi2Status me_states_out(fmi2Component c, Fn fn, Method method, fmi2Real out[],
                                size_t nx)
{
    Instance *s = c;
    if (!allowed(s, fn) || !me_n_ok(s, fn, "nx", nx, s->nx, "continuous states"))
        return fmi2Error;
    if (nx == 0)
        return fmi2OK;
    if (!nonnull(s, fn, out, fn == F_GetDerivatives ? "derivatives[]" : "x[]"))
        return fmi2Error;
    if (s->kernel && kernel_me_read(s->kernel, fn == F_GetDerivatives, out, nx))
        return fmi2OK;
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = me_read(s, fn, method, out, nx);
    py_leave(s, g);
    return status;
}

static fmi2Status GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    return me_states_out(c, F_GetDerivatives, M_tmr_me_derivatives, derivatives, nx);
}

static fmi2Status GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    return me_states_out(c, F_GetContinuousStates, M_tmr_me_get_states, x, nx);
}

static fmi2Status GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz)
{
    Instance *s = c;
    (void)z;
    if (!allowed(s, F_GetEventIndicators) ||
        !me_n_ok(s, F_GetEventIndicators, "nz", nz, 0, "event indicators"))
        return fmi2Error;
    return fmi2OK;
}

static fmi2Status GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[],
                                                size_t nx)
{
    Instance *s = c;
    if (!allowed(s, F_GetNominalsOfContinuousStates) ||
        !me_n_ok(s, F_GetNominalsOfContinuousStates, "nx", nx, s->nx,
                 "continuous states"))
        return fmi2Error;
    if (nx && !nonnull(s, F_GetNominalsOfContinuousStates, x_nominal, "x_nominal[]"))
        return fmi2Error;
    for (size_t i = 0; i < nx; i++)
        x_nominal[i] = 1.0;
    return fmi2OK;
}
