/* The core's life-cycle room: making and freeing an instance, fmi2Instantiate,
 * fmi2FreeInstance, fmi2SetDebugLogging, the initialization, fmi2Terminate and fmi2Reset.
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance and helpers). */

/* ------------------------------------------------------------------ FMI: common */
static void free_snapshot(Snapshot *snap)
{
    Py_CLEAR(snap->snapshot);
    free(snap);
}

static void free_instance_memory(Instance *s)
{
    live_remove(s);
    for (size_t i = 0; i < s->n_categories; i++)
        free(s->categories[i]);
    free(s->categories);
    deliver(s);
    free(s->pending);
    clear_frozen(s);
    free(s->required);
    free(s->name);
    free(s->location);
    free(s->guid);
    free(s);
}

/* The new instance with its strings, or NULL (out of memory). */
static Instance *new_instance(const char *name, const char *location, const char *guid,
                              int visible, int logging_on)
{
    /* on cache lines of its own: instances stepped on different threads share none */
    void *memory = NULL;
    size_t size = (sizeof(Instance) + 63) / 64 * 64;
    if (posix_memalign(&memory, 64, size) != 0)
        return NULL;
    Instance *s = memset(memory, 0, size);
    s->logging_on = logging_on;
    s->visible = visible;
    s->name = strdup(name ? name : "");
    s->location = strdup(location ? location : "");
    s->guid = strdup(guid ? guid : "");
    if (!s->name || !s->location || !s->guid || !live_add(s)) {
        free_instance_memory(s);
        return NULL;
    }
    return s;
}

/* Starts the slave of a new instance (fn: the instantiating function's name, for messages);
 * frees it and returns NULL on failure, said to the logger. */
static Instance *start_instance(Instance *s, const char *fn)
{
    if (!s->name[0]) {
        logf_(s, fmi2Error, "%s: the instance name is empty", fn);
    } else if (!Py_IsInitialized()) {
        logf_(s, fmi2Error, "%s: the process's Python is not running", fn);
    } else {
        PyGILState_STATE g = py_enter(s);
        int ok = load_loader() && attach_new_slave(s) && (!s->me || me_start(s));
        if (!ok) {
            char *text = take_exception();
            logf_(s, fmi2Error, "%s: %s", fn, text);
            free(text);
        }
        py_leave(s, g);
        if (ok) {
            s->state = S_INSTANTIATED;
            return s;
        }
    }
    free_instance_memory(s);
    return NULL;
}

static fmi2Component Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                 fmi2String fmuResourceLocation,
                                 const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                 fmi2Boolean loggingOn)
{
    Instance *s = new_instance(instanceName, fmuResourceLocation, fmuGUID, visible, loggingOn);
    if (!s)
        return NULL;
    s->logger = functions ? functions->logger : NULL;
    s->env = functions ? functions->componentEnvironment : NULL;
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        logf_(s, fmi2Error, "fmi2Instantiate: fmuType = %d is neither fmi2ModelExchange (0) nor "
              "fmi2CoSimulation (1)", (int)fmuType);
        free_instance_memory(s);
        return NULL;
    }
    s->me = fmuType == fmi2ModelExchange;
    return start_instance(s, "fmi2Instantiate");
}

static void FreeInstance(fmi2Component c)
{
    Instance *s = c;
    if (!s)
        return;
    if (!live(s)) { /* freed twice, or not ours: nothing of it is touched */
        not_live(c, "fmi2FreeInstance", "fmi3FreeInstance");
        return;
    }
    if (Py_IsInitialized()) {
        PyGILState_STATE g = py_enter(s);
        if (s->slave)
            flush(s);
        while (s->snapshots) {
            Snapshot *next = s->snapshots->next;
            free_snapshot(s->snapshots);
            s->snapshots = next;
        }
        detach(s);
        Py_CLEAR(s->strings);
        py_leave(s, g);
    }
    free_instance_memory(s);
}

static fmi2Status SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                  const fmi2String categories[])
{
    Instance *s = c;
    if (!allowed(s, F_SetDebugLogging))
        return fmi2Error;
    if (nCategories > 0 && (!nonnull(s, F_SetDebugLogging, categories, "categories[]") ||
                            !nvr_ok(s, F_SetDebugLogging, nCategories)))
        return fmi2Error;
    char **copy = nCategories ? calloc(nCategories, sizeof *copy) : NULL;
    if (nCategories && !copy)
        return fmi2Error;
    size_t n = 0;
    for (size_t i = 0; i < nCategories; i++)
        if (categories[i] && (copy[n] = strdup(categories[i])))
            n++;
    for (size_t i = 0; i < s->n_categories; i++)
        free(s->categories[i]);
    free(s->categories);
    s->categories = copy;
    s->n_categories = n;
    s->logging_on = loggingOn;
    return fmi2OK;
}

static fmi2Status SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                  fmi2Real tolerance, fmi2Real startTime,
                                  fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *s = c;
    if (!allowed(s, F_SetupExperiment))
        return fmi2Error;
    PyGILState_STATE g = py_enter(s);
    PyObject *start = PyFloat_FromDouble(startTime);
    PyObject *stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : Py_NewRef(Py_None);
    PyObject *tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : Py_NewRef(Py_None);
    PyObject *args = start && stop && tol ? PyTuple_Pack(3, start, stop, tol) : NULL;
    Py_XDECREF(start);
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    fmi2Status status = args ? invoke(s, F_SetupExperiment, M_setup_experiment, args, 0)
                             : python_failed(s, F_SetupExperiment,
                                             METHODS[M_setup_experiment].name);
    Py_XDECREF(args);
    py_leave(s, g);
    return status;
}

static fmi2Status EnterInitializationMode(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_EnterInitializationMode))
        return fmi2Error;
    return call_method(s, F_EnterInitializationMode, M_enter_initialization_mode, S_INIT);
}

static void me_attach_kernel(Instance *s); /* tmr_fmi2_me.c */

static fmi2Status ExitInitializationMode(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_ExitInitializationMode))
        return fmi2Error;
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = invoke(s, F_ExitInitializationMode, M_exit_initialization_mode, NULL,
                               s->me ? S_EVENT : S_STEP_COMPLETE);
    if (status == fmi2OK) /* from now on the slave's C kernel steps it (Model Exchange: serves
                             its outputs and derivatives), where it has one */
        attach_kernel(s);
    if (status == fmi2OK && s->me && s->kernel)
        me_attach_kernel(s);
    py_leave(s, g);
    return status;
}

static fmi2Status Terminate(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_Terminate))
        return fmi2Error;
    return call_method(s, F_Terminate, M_terminate, S_TERMINATED);
}

static fmi2Status Reset(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_Reset))
        return fmi2Error;
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = fmi2OK;
    if (s->slave)
        flush(s);
    if (!attach_new_slave(s) || (s->me && !me_start(s))) { /* the old slave stays attached,
                                                               for fmi2FreeInstance */
        status = python_failed(s, F_Reset, "the slave class");
    } else {
        s->state = S_INSTANTIATED;
        s->last_successful_time = 0.0;
    }
    py_leave(s, g);
    return status;
}
