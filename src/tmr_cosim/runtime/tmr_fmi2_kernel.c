/* The core's kernels room: a block's step in C (tmr_kernel.h, the contract).  Included by
 * tmr_fmi2_core.c (it uses that file's instance, state machine and messages).
 *
 * After fmi2ExitInitializationMode the slave may hand over its C kernel (attach_kernel); from
 * then on fmi2GetReal, fmi2SetReal, fmi2SetRealInputDerivatives and fmi2DoStep (and their FMI
 * 3.0 twins) are served here, in the common case, with no Python and without the GIL; every
 * other case (an unknown value reference, a parameter set, an order other than 1, a failed
 * step) goes on to the slave's Python, which words the message.  An FMI 3.0 host's
 * intermediate update is asked from C (kernel_ask): inside it the host's fmi3SetFloat64 comes
 * back here and writes the kernel's inputs. */

/* the host's intermediateUpdate at t, as ask_host does it for the Python path; 0: done */
static int kernel_ask(void *ctx, double t)
{
    Instance *s = ctx;
    if (!s || !s->iu || s->in_intermediate)
        return -1;
    fmi3Boolean early = fmi3False;
    fmi3Float64 early_time = t;
    int before = s->state;
    s->in_intermediate = 1;
    s->iu(s->env, t, fmi3True, fmi3False, fmi3False, fmi3False, &early, &early_time);
    s->in_intermediate = 0;
    if (s->state == S_ERROR && before != S_ERROR) {
        s->ask_failed_at = t;
        return -1;
    }
    return 0;
}

/* Takes the slave's kernel, if it has one (GIL held, after a successful
 * fmi2ExitInitializationMode).  A kernel that is not of this contract is not used: the
 * Python path steps then (said once, as a warning). */
static void attach_kernel(Instance *s)
{
    if (!s->m[M_tmr_kernel])
        return;
    PyObject *got = PyObject_CallNoArgs(s->m[M_tmr_kernel]);
    tmr_kernel *k = NULL;
    if (got && got != Py_None && PyTuple_Check(got) && PyTuple_Size(got) == 2)
        k = PyCapsule_GetPointer(PyTuple_GetItem(got, 0), TMR_KERNEL_CAPSULE);
    if (!got || (got != Py_None && (!k || k->abi != TMR_KERNEL_ABI || !k->values ||
                                    !k->slopes || !k->sloped || !k->kind || !k->step ||
                                    k->time_vr >= k->n_vr))) {
        PyErr_Clear();
        logf_(s, fmi2Warning, "%s: the slave's C kernel is not one this runtime can call; "
              "its Python steps it", FN_NAME(s, F_ExitInitializationMode));
        Py_XDECREF(got);
        return;
    }
    if (got == Py_None) {
        Py_DECREF(got);
        return;
    }
    s->kernel = k;
    s->kernel_ref = got; /* keeps the kernel object, which owns the record, alive */
    if (s->iu) {
        k->ask = kernel_ask;
        k->ask_ctx = s;
    }
}

static void detach_kernel(Instance *s)
{
    if (s->kernel) {
        s->kernel->ask = NULL;
        s->kernel->ask_ctx = NULL;
    }
    s->kernel = NULL;
    Py_CLEAR(s->kernel_ref);
}

/* fmi2GetReal from the kernel: 1 where it knows every value reference */
static int kernel_get(const tmr_kernel *k, const fmi2ValueReference vr[], size_t nvr,
                      fmi2Real value[])
{
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= k->n_vr || k->kind[vr[i]] == TMR_KV_NONE)
            return 0;
        value[i] = k->values[vr[i]];
    }
    return 1;
}

/* fmi2SetReal into the kernel: 1 where every value reference is an input */
static int kernel_set(tmr_kernel *k, const fmi2ValueReference vr[], size_t nvr,
                      const fmi2Real value[])
{
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= k->n_vr || k->kind[vr[i]] != TMR_KV_INPUT)
            return 0;
    for (size_t i = 0; i < nvr; i++)
        k->values[vr[i]] = value[i];
    return 1;
}

/* fmi2SetRealInputDerivatives into the kernel: 1 where every value reference is an input,
 * every order 1 and the values' sum finite (the slave's checks, in its order) */
static int kernel_set_slopes(tmr_kernel *k, const fmi2ValueReference vr[], size_t nvr,
                             const fmi2Integer order[], const fmi2Real value[])
{
    double sum = 0.0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= k->n_vr || k->kind[vr[i]] != TMR_KV_INPUT || order[i] != 1)
            return 0;
        sum += value[i];
    }
    if (!isfinite(sum))
        return 0;
    for (size_t i = 0; i < nvr; i++) {
        k->slopes[vr[i]] = value[i];
        k->sloped[vr[i]] = 1;
    }
    k->ramped = 1;
    return 1;
}

/* A kernel's step that failed: the slave says why, in the words of its Python path. */
static fmi2Status kernel_failed(Instance *s, int rc, double t, double h)
{
    if (rc == TMR_KS_ASK_FAILED) {
        logf_(s, fmi2Error, "%s: the host's fmi3SetFloat64 inside the intermediate update at "
              "t = %.17g s failed (see the message before)", FN_NAME(s, F_DoStep),
              s->ask_failed_at);
        s->state = S_ERROR;
        return fmi2Error;
    }
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = fmi2Discard;
    PyObject *result = s->m[M_tmr_kernel_failed]
                           ? PyObject_CallFunction(s->m[M_tmr_kernel_failed], "idd", rc, t, h)
                           : Py_NewRef(Py_None);
    if (!result) {
        status = python_failed(s, F_DoStep, METHODS[M_tmr_kernel_failed].name);
    } else {
        Py_DECREF(result);
        s->state = S_STEP_FAILED;
        if (flush(s) == 0)
            logf_(s, fmi2Discard, "%s: the step from t = %.17g s (step %g s) failed and the "
                  "slave said nothing more", FN_NAME(s, F_DoStep), t, h);
    }
    py_leave(s, g);
    return status;
}

/* fmi2DoStep of a kernel (the arguments checked) */
static fmi2Status kernel_step(Instance *s, double t, double h)
{
    int rc = s->kernel->step(s->kernel, t, h);
    if (rc == TMR_KS_OK) {
        s->last_successful_time = t + h;
        return fmi2OK;
    }
    return kernel_failed(s, rc, t, h);
}
