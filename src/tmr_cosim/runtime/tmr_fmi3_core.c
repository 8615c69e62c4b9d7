/* The core's FMI 3.0 part: included by tmr_fmi2_core.c (it uses that file's instance, state
 * machine and helpers); tmr-fmi3's shim (tmr_fmi3_shim.c) calls it through the table.
 *
 * Model Exchange.  fmi3InstantiateModelExchange makes an instance with fmi3 and me set: the
 * FMI 2.0 core's Model Exchange room (tmr_fmi2_me.c) serves it, with the FMI 3.0 names and
 * masks (mask3); the shim translates fmi3UpdateDiscreteStates into fmi2NewDiscreteStates and
 * the Boolean flags.  Count3 answers fmi3GetNumberOfContinuousStates and
 * fmi3GetNumberOfEventIndicators (the blocks have none); EvaluateDiscreteStates3 has nothing to
 * evaluate (no discrete states) and is served in Event Mode.
 *
 * An FMI 3.0 instance is an Instance with fmi3 set: its messages go to the host's logMessage
 * (the text as it is, no printf format), its messages name the FMI 3.0 functions (NAMES3),
 * and its getters are served in Instantiated too.  Everything else is the FMI 2.0 core's: the
 * shim translates each fmi3 call (EnterInitializationMode into SetupExperiment and
 * EnterInitializationMode, the Boolean arrays, DoStep's flags).
 *
 * Intermediate update.  FMI 3.0 Co-Simulation has no input derivatives; an FMU that wants its
 * inputs inside a step asks the host for them with the intermediateUpdate callback.  Where the
 * host gives the callback and requiredIntermediateVariables, the slave gets
 * ``_tmr_intermediate = (ask, required)``: ``ask(t)`` calls intermediateUpdate(t) with
 * intermediateVariableSetRequested, during which the host may call fmi3SetFloat64 (only that,
 * and fmi3GetFloat64, are served inside it); ``required`` is the tuple of the value references
 * the host said it would set.  tmr_core's blocks ask at their RK4 stage times
 * (BlockSlave.stage_inputs).  ``ask`` reaches its instance through a cell that detach() empties,
 * so a slave that outlives its instance gets an exception, never a freed pointer; detach()
 * also deletes the attribute, so that no Python object refers to this library's code once the
 * instance is freed (the host may unload the library then). */

#define CELL_NAME "tmr_fmi3.instance"

static void free_cell(PyObject *capsule)
{
    free(PyCapsule_GetPointer(capsule, CELL_NAME));
}

/* slave._tmr_intermediate[0](t) */
static PyObject *ask_host(PyObject *capsule, PyObject *arg)
{
    void **cell = PyCapsule_GetPointer(capsule, CELL_NAME);
    if (!cell)
        return NULL;
    Instance *s = *cell;
    if (!s || !s->iu) {
        PyErr_SetString(PyExc_RuntimeError, "the FMU instance of this slave was freed");
        return NULL;
    }
    double t = PyFloat_AsDouble(arg);
    if (t == -1.0 && PyErr_Occurred())
        return NULL;
    if (s->in_intermediate) {
        PyErr_SetString(PyExc_RuntimeError, "an intermediate update inside another one");
        return NULL;
    }
    fmi3Boolean early = fmi3False;
    fmi3Float64 early_time = t;
    int before = s->state;
    s->in_intermediate = 1;
    s->iu(s->env, t, fmi3True, fmi3False, fmi3False, fmi3False, &early, &early_time);
    s->in_intermediate = 0;
    if (s->state == S_ERROR && before != S_ERROR) {
        PyErr_Format(PyExc_RuntimeError, "the host's fmi3SetFloat64 inside the intermediate "
                     "update at t = %.17g s failed (see the message before)", t);
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyMethodDef ASK_METHOD = {
    "ask", ask_host, METH_O,
    "ask(t): the host sets the required inputs to their values at t (fmi3 intermediateUpdate)"};

/* Gives the slave its _tmr_intermediate (see the top); 1 where there is none to give. */
static int offer_intermediate(Instance *s)
{
    if (!s->fmi3 || !s->iu || !s->slave)
        return 1;
    void **cell = malloc(sizeof *cell);
    if (!cell) {
        PyErr_NoMemory();
        return 0;
    }
    *cell = s;
    PyObject *capsule = PyCapsule_New(cell, CELL_NAME, free_cell);
    if (!capsule) {
        free(cell);
        return 0;
    }
    PyObject *ask = PyCFunction_New(&ASK_METHOD, capsule);
    Py_DECREF(capsule);
    PyObject *vrs = PyTuple_New((Py_ssize_t)s->n_required);
    int ok = ask && vrs;
    for (size_t i = 0; ok && i < s->n_required; i++) {
        PyObject *v = PyLong_FromUnsignedLong(s->required[i]);
        ok = v && PyTuple_SetItem(vrs, (Py_ssize_t)i, v) == 0;
    }
    PyObject *pair = ok ? PyTuple_Pack(2, ask, vrs) : NULL;
    ok = pair && PyObject_SetAttrString(s->slave, "_tmr_intermediate", pair) == 0;
    Py_XDECREF(pair);
    Py_XDECREF(vrs);
    Py_XDECREF(ask);
    if (ok)
        s->ask_cell = cell; /* the capsule, owned by ask, frees it */
    return ok;
}

static fmi2Component Instantiate3(fmi3String instanceName, fmi3String instantiationToken,
                                  fmi3String resourcePath, fmi3Boolean visible,
                                  fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                  fmi3LogMessageCallback logMessage,
                                  fmi3IntermediateUpdateCallback intermediateUpdate,
                                  const fmi3ValueReference required[], size_t n_required,
                                  int model_exchange)
{
    Instance *s = new_instance(instanceName, resourcePath, instantiationToken, visible,
                               loggingOn);
    if (!s)
        return NULL;
    s->fmi3 = 1;
    g_core_fmi3 = 1;
    s->log3 = logMessage;
    s->env = env;
    if (model_exchange) {
        s->me = 1;
        return start_instance(s, "fmi3InstantiateModelExchange");
    }
    if (intermediateUpdate && n_required) {
        if (n_required > MAX_NVR || !required) {
            logf_(s, fmi2Error, "fmi3InstantiateCoSimulation: %s",
                  required ? "too many requiredIntermediateVariables"
                           : "requiredIntermediateVariables is NULL");
            free_instance_memory(s);
            return NULL;
        }
        s->required = malloc(n_required * sizeof *s->required);
        if (!s->required) {
            free_instance_memory(s);
            return NULL;
        }
        memcpy(s->required, required, n_required * sizeof *s->required);
        s->n_required = n_required;
        s->iu = intermediateUpdate;
    }
    return start_instance(s, "fmi3InstantiateCoSimulation");
}

static void Log(fmi2Component c, int status, const char *text)
{
    Instance *s = c;
    if (s && text)
        emit(s, (fmi2Status)status, category_of((fmi2Status)status), text);
}

static fmi2Status Count3(fmi2Component c, int indicators, size_t *n)
{
    Instance *s = c;
    Fn fn = indicators ? F_GetNumberOfEventIndicators : F_GetNumberOfContinuousStates;
    if (!allowed(s, fn) ||
        !nonnull(s, fn, n, indicators ? "nEventIndicators" : "nContinuousStates"))
        return fmi2Error;
    *n = indicators ? 0 : s->nx;
    return fmi2OK;
}

static fmi2Status EvaluateDiscreteStates3(fmi2Component c)
{
    return allowed(c, F_EvaluateDiscreteStates) ? fmi2OK : fmi2Error;
}
