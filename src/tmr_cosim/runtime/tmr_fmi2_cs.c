/* The core's Co-Simulation room (fmi2DoStep and its relatives, the status queries).
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance, state machine and helpers). */

/* ------------------------------------------------------------------ FMI: co-simulation */
/* The orders and values of fmi2SetRealInputDerivatives as two tuples (new references, NULL
 * where they could not be made); 0 where they could not. */
static int derivative_tuples(const fmi2Integer order[], const fmi2Real value[], size_t nvr,
                             PyObject **orders, PyObject **values)
{
    *orders = PyTuple_New((Py_ssize_t)nvr);
    *values = *orders ? PyTuple_New((Py_ssize_t)nvr) : NULL;
    int ok = *values != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *o = PyLong_FromLong(order[i]), *v = PyFloat_FromDouble(value[i]);
        ok = o && v;
        if (ok) {
            PyTuple_SetItem(*orders, (Py_ssize_t)i, o);
            PyTuple_SetItem(*values, (Py_ssize_t)i, v);
        } else {
            Py_XDECREF(o);
            Py_XDECREF(v);
        }
    }
    return ok;
}

static fmi2Status SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                          size_t nvr, const fmi2Integer order[],
                                          const fmi2Real value[])
{
    Instance *s = c;
    if (!allowed(s, F_SetRealInputDerivatives))
        return fmi2Error;
    if (!s->can_interpolate)
        return unsupported(s, F_SetRealInputDerivatives, "canInterpolateInputs = false");
    if (nvr == 0)
        return fmi2OK;
    if (!nvr_ok(s, F_SetRealInputDerivatives, nvr) ||
        !nonnull(s, F_SetRealInputDerivatives, vr, "vr[]") ||
        !nonnull(s, F_SetRealInputDerivatives, order, "order[]") ||
        !nonnull(s, F_SetRealInputDerivatives, value, "value[]"))
        return fmi2Error;
    if (s->kernel && s->state == S_STEP_COMPLETE &&
        kernel_set_slopes(s->kernel, vr, nvr, order, value))
        return fmi2OK; /* served by the C kernel, with no Python */
    PyGILState_STATE g = py_enter(s);
    fmi2Status status;
    VrEntry *e = vr_entry(s, vr, nvr);
    PyObject *orders = NULL, *values = NULL;
    int ok = e && derivative_tuples(order, value, nvr, &orders, &values);
    const char *method = METHODS[M_set_real_input_derivatives].name;
    if (ok && s->m[M_tmr_derivative_setter]) { /* the slave's compiled setter for these */
        if (!e->dsetter)
            e->dsetter = call1(s->m[M_tmr_derivative_setter], e->tuple);
        PyObject *result = e->dsetter ? call2(e->dsetter, orders, values) : NULL;
        if (!result) {
            status = python_failed(s, F_SetRealInputDerivatives, method);
        } else {
            Py_DECREF(result);
            flush(s);
            status = fmi2OK;
        }
    } else if (ok) {
        PyObject *args = PyTuple_Pack(3, e->tuple, orders, values);
        status = args ? invoke(s, F_SetRealInputDerivatives, M_set_real_input_derivatives,
                               args, 0)
                      : python_failed(s, F_SetRealInputDerivatives, method);
        Py_XDECREF(args);
    } else {
        status = python_failed(s, F_SetRealInputDerivatives, method);
    }
    Py_XDECREF(orders);
    Py_XDECREF(values);
    py_leave(s, g);
    return status;
}

static fmi2Status GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                           size_t nvr, const fmi2Integer order[],
                                           fmi2Real value[])
{
    Instance *s = c;
    if (!allowed(s, F_GetRealOutputDerivatives))
        return fmi2Error;
    if (nvr == 0)
        return fmi2OK;
    if (!nvr_ok(s, F_GetRealOutputDerivatives, nvr) ||
        !nonnull(s, F_GetRealOutputDerivatives, vr, "vr[]") ||
        !nonnull(s, F_GetRealOutputDerivatives, order, "order[]") ||
        !nonnull(s, F_GetRealOutputDerivatives, value, "value[]"))
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (order[i] < 1 || order[i] > s->max_output_order)
            return unsupported(s, F_GetRealOutputDerivatives,
                               s->max_output_order ? "an order above maxOutputDerivativeOrder"
                                                   : "maxOutputDerivativeOrder = 0");
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = fmi2OK;
    VrEntry *e = vr_entry(s, vr, nvr);
    PyObject *orders = e ? PyTuple_New((Py_ssize_t)nvr) : NULL;
    PyObject *result = NULL;
    int ok = orders != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *o = PyLong_FromLong(order[i]);
        ok = o && PyTuple_SetItem(orders, (Py_ssize_t)i, o) == 0;
    }
    if (ok)
        result = call2(s->m[M_get_real_output_derivatives], e->tuple, orders);
    Py_XDECREF(orders);
    if (!result) {
        status = python_failed(s, F_GetRealOutputDerivatives,
                               METHODS[M_get_real_output_derivatives].name);
    } else {
        PyObject *seq = PySequence_Fast(result, "");
        char why[256];
        if (!seq || (size_t)PySequence_Size(seq) != nvr) {
            status = slave_failed(s, F_GetRealOutputDerivatives,
                                  "get_real_output_derivatives did not return %zu values", nvr);
        } else {
            for (size_t i = 0; i < nvr && status == fmi2OK; i++)
                if (!from_python(K_REAL, item_of(seq, i), value, i, NULL, why, sizeof why))
                    status = slave_failed(s, F_GetRealOutputDerivatives, "%s", why);
        }
        Py_XDECREF(seq);
        Py_DECREF(result);
        if (status == fmi2OK)
            flush(s);
    }
    py_leave(s, g);
    return status;
}

static fmi2Status DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                         fmi2Real communicationStepSize,
                         fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *s = c;
    if (!allowed(s, F_DoStep))
        return fmi2Error;
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) ||
        !(communicationStepSize > 0.0)) {
        logf_(s, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %g and "
              "communicationStepSize = %g: both must be finite and the step > 0 (FMI 2.0, "
              "section 4.2.2)", currentCommunicationPoint, communicationStepSize);
        return fmi2Error;
    }
    if (s->kernel) /* the step in C, with no Python */
        return kernel_step(s, currentCommunicationPoint, communicationStepSize);
    PyGILState_STATE g = py_enter(s);
    fmi2Status status;
    /* the arguments' tuple made directly: Py_BuildValue parses its format at every step */
    PyObject *args = PyTuple_New(2);
    PyObject *t = PyFloat_FromDouble(currentCommunicationPoint);
    PyObject *h = PyFloat_FromDouble(communicationStepSize);
    if (args && t && h) {
        PyTuple_SetItem(args, 0, t); /* steals t and h */
        PyTuple_SetItem(args, 1, h);
    } else {
        Py_XDECREF(t);
        Py_XDECREF(h);
        Py_CLEAR(args);
    }
    PyObject *result = args ? PyObject_Call(s->m[M_do_step], args, NULL) : NULL;
    Py_XDECREF(args);
    int done = result ? PyObject_IsTrue(result) : -1;
    Py_XDECREF(result);
    if (done < 0) {
        status = python_failed(s, F_DoStep, METHODS[M_do_step].name);
    } else if (done) {
        status = fmi2OK;
        s->last_successful_time = currentCommunicationPoint + communicationStepSize;
        flush(s);
    } else {
        status = fmi2Discard;
        s->state = S_STEP_FAILED;
        if (flush(s) == 0)
            logf_(s, fmi2Discard, "fmi2DoStep: the slave's do_step returned False for the step "
                  "from t = %.17g s (step %g s) and said nothing more",
                  currentCommunicationPoint, communicationStepSize);
    }
    py_leave(s, g);
    return status;
}

static fmi2Status CancelStep(fmi2Component c)
{
    Instance *s = c;
    allowed(s, F_CancelStep);
    return fmi2Error;
}

static fmi2Status GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value)
{
    (void)kind;
    (void)value;
    Instance *s = c;
    if (!allowed(s, F_GetStatus))
        return fmi2Error;
    return fmi2Discard; /* no asynchronous step: no pending status to report */
}

static fmi2Status GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value)
{
    Instance *s = c;
    if (!allowed(s, F_GetRealStatus) || !nonnull(s, F_GetRealStatus, value, "value"))
        return fmi2Error;
    if (kind != fmi2LastSuccessfulTime)
        return fmi2Discard;
    *value = s->last_successful_time;
    return fmi2OK;
}

static fmi2Status GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind,
                                   fmi2Integer *value)
{
    (void)kind;
    (void)value;
    Instance *s = c;
    if (!allowed(s, F_GetIntegerStatus))
        return fmi2Error;
    return fmi2Discard;
}

static fmi2Status GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind,
                                   fmi2Boolean *value)
{
    Instance *s = c;
    if (!allowed(s, F_GetBooleanStatus) || !nonnull(s, F_GetBooleanStatus, value, "value"))
        return fmi2Error;
    if (kind != fmi2Terminated)
        return fmi2Discard;
    *value = fmi2False; /* a slave never asks to end the simulation */
    return fmi2OK;
}

static fmi2Status GetStringStatus(fmi2Component c, const fmi2StatusKind kind,
                                  fmi2String *value)
{
    (void)kind;
    (void)value;
    Instance *s = c;
    if (!allowed(s, F_GetStringStatus))
        return fmi2Error;
    return fmi2Discard;
}
