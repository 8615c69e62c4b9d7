/* The core's values room (the four FMI types to and from Python, get_values and set_values, and
 * the calls of the slave's methods).
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance, state machine and helpers). */

/* ------------------------------------------------------------------ values */
static PyObject *to_python(Kind kind, const void *values, size_t i)
{
    switch (kind) {
    case K_REAL: return PyFloat_FromDouble(((const fmi2Real *)values)[i]);
    case K_INTEGER: return PyLong_FromLong(((const fmi2Integer *)values)[i]);
    case K_BOOLEAN: return PyBool_FromLong(((const fmi2Boolean *)values)[i]);
    default: {
        const char *text = ((const fmi2String *)values)[i];
        if (!text) {
            PyErr_Format(PyExc_ValueError, "value[%zu] is NULL", i);
            return NULL;
        }
        PyObject *str = PyUnicode_DecodeUTF8(text, (Py_ssize_t)strlen(text), "strict");
        if (!str) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "value[%zu] is not valid UTF-8 (FMI 2.0 strings "
                         "are UTF-8)", i);
        }
        return str;
    }
    }
}

/* Copies the slave's answer into the host's array; 0 with a message in why on failure. */
/* A str as values[i] of an fmi2String array (its UTF-8, valid while `strings` holds it); 0
 * with why filled where it is none, has no UTF-8 form or holds a NUL. */
static int string_from_python(PyObject *item, void *values, size_t i, PyObject *strings,
                              char *why, size_t size)
{
    char tn[128];
    if (!PyUnicode_Check(item)) {
        snprintf(why, size, "value %zu is not a str (%s)", i, type_name(item, tn, sizeof tn));
        return 0;
    }
    Py_ssize_t n;
    const char *u = utf8(item, &n);
    if (!u) {
        snprintf(why, size, "value %zu is a str that has no UTF-8 form (a lone surrogate)", i);
        return 0;
    }
    if ((size_t)n != strlen(u)) {
        snprintf(why, size, "value %zu holds a NUL character at index %zu, which an FMI "
                 "string cannot carry", i, strlen(u));
        return 0;
    }
    if (PyList_Append(strings, item) < 0) {
        snprintf(why, size, "out of memory");
        return 0;
    }
    ((fmi2String *)values)[i] = u; /* valid while `strings` holds the str */
    return 1;
}

static int from_python(Kind kind, PyObject *item, void *values, size_t i, PyObject *strings,
                       char *why, size_t size)
{
    char tn[128];
    switch (kind) {
    case K_REAL: {
        double v = PyFloat_AsDouble(item);
        if (v == -1.0 && PyErr_Occurred()) {
            snprintf(why, size, "value %zu is not a number (%s)", i,
                     type_name(item, tn, sizeof tn));
            return 0;
        }
        ((fmi2Real *)values)[i] = v;
        return 1;
    }
    case K_INTEGER: {
        long v = PyLong_AsLong(item);
        if ((v == -1 && PyErr_Occurred()) || v < INT_MIN || v > INT_MAX) {
            snprintf(why, size, "value %zu is not an integer in the range of fmi2Integer (%s)",
                     i, type_name(item, tn, sizeof tn));
            return 0;
        }
        ((fmi2Integer *)values)[i] = (fmi2Integer)v;
        return 1;
    }
    case K_BOOLEAN: {
        int v = PyObject_IsTrue(item);
        if (v < 0) {
            snprintf(why, size, "value %zu has no truth value (%s)", i,
                     type_name(item, tn, sizeof tn));
            return 0;
        }
        ((fmi2Boolean *)values)[i] = v ? fmi2True : fmi2False;
        return 1;
    }
    default:
        return string_from_python(item, values, i, strings, why, size);
    }
}

static PyObject *item_of(PyObject *seq, size_t i)
{
    return PyList_Check(seq) ? PyList_GetItem(seq, (Py_ssize_t)i)
                             : PyTuple_GetItem(seq, (Py_ssize_t)i);
}

static const Method GETTER[] = {M_get_real, M_get_integer, M_get_boolean, M_get_string};
static const Method SETTER[] = {M_set_real, M_set_integer, M_set_boolean, M_set_string};

static fmi2Status get_values(Instance *s, Fn fn, Kind kind, const fmi2ValueReference vr[],
                             size_t nvr, void *values)
{
    Method method = GETTER[kind];
    VrEntry *e = vr_entry(s, vr, nvr);
    PyObject *result = NULL;
    if (e) {
        if (kind == K_REAL && s->m[M_tmr_real_getter] && s->state != S_INIT && !s->me) {
            if (!e->getter)
                e->getter = call1(s->m[M_tmr_real_getter], e->tuple);
            if (e->getter)
                result = PyObject_CallNoArgs(e->getter);
        } else {
            result = call1(s->m[method], e->tuple);
        }
    }
    if (!result)
        return python_failed(s, fn, METHODS[method].name);
    fmi2Status status = fmi2OK;
    char tn[128];
    PyObject *seq = PySequence_Fast(result, "");
    PyObject *strings = kind == K_STRING ? PyList_New(0) : NULL;
    if (!seq || (kind == K_STRING && !strings)) {
        status = slave_failed(s, fn, "%s returned a %s, not a sequence of values",
                              METHODS[method].name, type_name(result, tn, sizeof tn));
    } else if ((size_t)PySequence_Size(seq) != nvr) {
        status = slave_failed(s, fn, "%s returned %zd values for %zu value references",
                              METHODS[method].name, PySequence_Size(seq), nvr);
    } else {
        char why[256];
        for (size_t i = 0; i < nvr; i++) {
            if (!from_python(kind, item_of(seq, i), values, i, strings, why, sizeof why)) {
                status = slave_failed(s, fn, "%s for value reference %u: %s",
                                      METHODS[method].name, vr[i], why);
                break;
            }
        }
        if (status == fmi2OK && kind == K_STRING) {
            Py_XDECREF(s->strings);
            s->strings = strings;
            strings = NULL;
        }
    }
    Py_XDECREF(strings);
    Py_XDECREF(seq);
    Py_DECREF(result);
    flush(s);
    return status;
}

static fmi2Status set_values(Instance *s, Fn fn, Kind kind, const fmi2ValueReference vr[],
                             size_t nvr, const void *values)
{
    Method method = SETTER[kind];
    VrEntry *e = vr_entry(s, vr, nvr);
    if (!e)
        return python_failed(s, fn, METHODS[method].name);
    if (s->state & S_RUNNING) {
        long bad = first_frozen(s, e, kind);
        if (bad >= 0) { /* refused; the instance and the value stay as they were */
            logf_(s, fmi2Error, "%s: %s (value reference %u) is a fixed %s variable: it can "
                  "be set only before fmi2ExitInitializationMode", FN_NAME(s, fn),
                  frozen_name(s, kind, vr[bad]), vr[bad], KIND_NAME[kind]);
            return fmi2Error;
        }
    }
    PyObject *tuple = PyTuple_New((Py_ssize_t)nvr);
    PyObject *result = NULL;
    int ok = tuple != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *v = to_python(kind, values, i);
        ok = v && PyTuple_SetItem(tuple, (Py_ssize_t)i, v) == 0;
    }
    if (ok) {
        if (kind == K_REAL && s->m[M_tmr_real_setter] && s->state == S_STEP_COMPLETE &&
            !s->me) {
            if (!e->setter)
                e->setter = call1(s->m[M_tmr_real_setter], e->tuple);
            if (e->setter)
                result = call1(e->setter, tuple);
        } else {
            result = call2(s->m[method], e->tuple, tuple);
        }
    }
    Py_XDECREF(tuple);
    if (!result)
        return python_failed(s, fn, METHODS[method].name);
    Py_DECREF(result);
    flush(s);
    return fmi2OK;
}

/* Calls a method whose result is not used, with the GIL held; `next` is the state after
 * success (0: unchanged).  `args` is a tuple or NULL. */
static fmi2Status invoke(Instance *s, Fn fn, Method method, PyObject *args, int next)
{
    PyObject *result = args ? PyObject_Call(s->m[method], args, NULL)
                            : PyObject_CallNoArgs(s->m[method]);
    if (!result)
        return python_failed(s, fn, METHODS[method].name);
    Py_DECREF(result);
    flush(s);
    if (next)
        s->state = next;
    return fmi2OK;
}

static fmi2Status call_method(Instance *s, Fn fn, Method method, int next)
{
    PyGILState_STATE g = py_enter(s);
    fmi2Status status = invoke(s, fn, method, NULL, next);
    py_leave(s, g);
    return status;
}
