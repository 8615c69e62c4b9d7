/* The core's FMU states room (fmi2GetFMUstate, fmi2SetFMUstate, fmi2FreeFMUstate and the list of an instance's states).
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance, state machine and helpers). */

/* ------------------------------------------------------------------ FMI: FMU states */
/* `state` if it is an FMU state made from this instance and not freed, else NULL (logged). */
static Snapshot *snapshot_of(Instance *s, Fn fn, fmi2FMUstate state)
{
    for (Snapshot *snap = s->snapshots; snap; snap = snap->next)
        if (snap == state)
            return snap;
    logf_(s, fmi2Error, "%s: the FMU state is not one made by fmi2GetFMUstate of this instance "
          "and not yet freed", FN_NAME(s, fn));
    return NULL;
}

static fmi2Status GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *s = c;
    if (!allowed(s, F_GetFMUstate) || !nonnull(s, F_GetFMUstate, FMUstate, "FMUstate"))
        return fmi2Error;
    if (!s->can_get_set_state)
        return unsupported(s, F_GetFMUstate, "canGetAndSetFMUstate = false");
    Snapshot *snap = NULL;
    if (*FMUstate && !(snap = snapshot_of(s, F_GetFMUstate, *FMUstate)))
        return fmi2Error;
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = fmi2OK;
    PyObject *obj = PyObject_CallNoArgs(s->m[M_get_fmu_state]);
    if (!obj) {
        status = python_failed(s, F_GetFMUstate, METHODS[M_get_fmu_state].name);
    } else {
        if (!snap && (snap = calloc(1, sizeof *snap)) != NULL) {
            snap->next = s->snapshots;
            s->snapshots = snap;
            *FMUstate = snap;
        }
        if (snap) {
            Py_XDECREF(snap->snapshot);
            snap->snapshot = obj;
            snap->state = s->state;
            snap->last_successful_time = s->last_successful_time;
            flush(s);
        } else {
            Py_DECREF(obj);
            status = slave_failed(s, F_GetFMUstate, "out of memory");
        }
    }
    py_leave(s, g);
    return status;
}

static fmi2Status SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *s = c;
    if (!allowed(s, F_SetFMUstate))
        return fmi2Error;
    if (!s->can_get_set_state)
        return unsupported(s, F_SetFMUstate, "canGetAndSetFMUstate = false");
    Snapshot *snap = snapshot_of(s, F_SetFMUstate, FMUstate);
    if (!snap)
        return fmi2Error;
    PyGILState_STATE g = py_enter(s);
    PyObject *args = PyTuple_Pack(1, snap->snapshot);
    fmi2Status status = args ? invoke(s, F_SetFMUstate, M_set_fmu_state, args, snap->state)
                             : python_failed(s, F_SetFMUstate, METHODS[M_set_fmu_state].name);
    Py_XDECREF(args);
    py_leave(s, g);
    if (status == fmi2OK)
        s->last_successful_time = snap->last_successful_time;
    s->me_fresh = 0; /* a Model Exchange kernel: its outputs computed again when read */
    return status;
}

static fmi2Status FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *s = c;
    if (!allowed(s, F_FreeFMUstate))
        return fmi2Error;
    if (!FMUstate || !*FMUstate)
        return fmi2OK;
    Snapshot *snap = snapshot_of(s, F_FreeFMUstate, *FMUstate);
    if (!snap)
        return fmi2Error;
    for (Snapshot **p = &s->snapshots; *p; p = &(*p)->next)
        if (*p == snap) {
            *p = snap->next;
            break;
        }
    PyGILState_STATE g = py_enter(s);
    free_snapshot(snap);
    py_leave(s, g);
    *FMUstate = NULL;
    return fmi2OK;
}

static fmi2Status SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    Instance *s = c;
    if (!allowed(s, F_SerializedFMUstateSize))
        return fmi2Error;
    return unsupported(s, F_SerializedFMUstateSize, "canSerializeFMUstate = false");
}

static fmi2Status SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                    fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    Instance *s = c;
    if (!allowed(s, F_SerializeFMUstate))
        return fmi2Error;
    return unsupported(s, F_SerializeFMUstate, "canSerializeFMUstate = false");
}

static fmi2Status DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                      size_t size, fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    Instance *s = c;
    if (!allowed(s, F_DeSerializeFMUstate))
        return fmi2Error;
    return unsupported(s, F_DeSerializeFMUstate, "canSerializeFMUstate = false");
}

static fmi2Status GetDirectionalDerivative(fmi2Component c,
                                           const fmi2ValueReference vUnknown_ref[],
                                           size_t nUnknown,
                                           const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                           const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    Instance *s = c;
    if (!allowed(s, F_GetDirectionalDerivative))
        return fmi2Error;
    return unsupported(s, F_GetDirectionalDerivative, "providesDirectionalDerivative = false");
}
