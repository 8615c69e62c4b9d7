/* The core's Python-calls room: the helpers that call the slave's Python and turn its failures
 * into statuses and messages, and the checks every FMI call makes first (allowed, nonnull,
 * nvr_ok).  Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses
 * that file's instance and the messages room). */

/* ------------------------------------------------------------------ Python helpers */
/* The UTF-8 text of a str (borrowed from it), or NULL with the exception cleared. */
static const char *utf8(PyObject *str, Py_ssize_t *size)
{
    Py_ssize_t n = 0;
    const char *u = str ? PyUnicode_AsUTF8AndSize(str, &n) : NULL;
    if (!u)
        PyErr_Clear();
    if (size)
        *size = n;
    return u;
}

/* The name of an object's type, into buf. */
static const char *type_name(PyObject *obj, char *buf, size_t size)
{
    PyObject *name = PyObject_GetAttrString((PyObject *)Py_TYPE(obj), "__name__");
    const char *u = utf8(name, NULL);
    snprintf(buf, size, "%s", u ? u : "?");
    Py_XDECREF(name);
    PyErr_Clear();
    return buf;
}

static PyObject *call1(PyObject *f, PyObject *arg)
{
    return PyObject_CallFunctionObjArgs(f, arg, NULL);
}

static PyObject *call2(PyObject *f, PyObject *a, PyObject *b)
{
    return PyObject_CallFunctionObjArgs(f, a, b, NULL);
}

/* Fetches and clears the pending exception; returns its description (malloc'd, never NULL).
 * It runs before any other Python code, so the exception is the slave's. */
static char *take_exception(void)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    if (!type)
        return strdup("unknown error (no Python exception was set)");
    PyErr_NormalizeException(&type, &value, &tb);
    if (tb && value)
        PyException_SetTraceback(value, tb);
    char *text = NULL;
    if (g_describe && value) {
        PyObject *d = call1(g_describe, value);
        const char *u = d ? utf8(d, NULL) : NULL;
        if (u)
            text = strdup(u);
        Py_XDECREF(d);
        PyErr_Clear();
    }
    if (!text && value) {
        PyObject *str = PyObject_Str(value);
        const char *u = utf8(str, NULL);
        char tn[128];
        type_name(value, tn, sizeof tn);
        if (u) {
            size_t n = strlen(tn) + strlen(u) + 3;
            text = malloc(n);
            if (text)
                snprintf(text, n, "%s: %s", tn, u);
        }
        Py_XDECREF(str);
        PyErr_Clear();
    }
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return text ? text : strdup("unknown error (the exception could not be formatted)");
}

/* Queues the slave's log messages for the host; returns how many there were.  Never leaves an
 * exception set. */
static Py_ssize_t flush(Instance *s)
{
    if (!s->queue || PyList_Size(s->queue) <= 0) {
        PyErr_Clear();
        return 0;
    }
    PyObject *items = call1(g_drain, s->queue);
    if (!items || !PyList_Check(items)) {
        char *text = items ? strdup("the loader's drain returned no list") : take_exception();
        logf_(s, fmi2Warning, "log messages of the slave were lost: %s", text ? text : "");
        free(text);
        Py_XDECREF(items);
        return 0;
    }
    Py_ssize_t n = PyList_Size(items);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyList_GetItem(items, i);
        PyObject *st = item ? PyTuple_GetItem(item, 0) : NULL;
        long status = st ? PyLong_AsLong(st) : -1;
        if (PyErr_Occurred() || status < fmi2OK || status > fmi2Pending) {
            PyErr_Clear();
            status = fmi2Error;
        }
        const char *category = item ? utf8(PyTuple_GetItem(item, 1), NULL) : NULL;
        const char *text = item ? utf8(PyTuple_GetItem(item, 2), NULL) : NULL;
        PyErr_Clear();
        if (!text)
            continue;
        emit(s, (fmi2Status)status,
             category && *category ? category : category_of((fmi2Status)status), text);
    }
    Py_DECREF(items);
    return n;
}

/* A slave method raised: report it after the slave's own messages; the instance is in error. */
static fmi2Status python_failed(Instance *s, Fn fn, const char *method)
{
    char *text = take_exception();
    flush(s);
    logf_(s, fmi2Error, "%s: %s raised %s", FN_NAME(s, fn), method, text);
    free(text);
    s->state = S_ERROR;
    return fmi2Error;
}

/* The runtime found the slave's answer unusable. */
static fmi2Status slave_failed(Instance *s, Fn fn, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static fmi2Status slave_failed(Instance *s, Fn fn, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *text = vformat(fmt, ap);
    va_end(ap);
    PyErr_Clear();
    flush(s);
    logf_(s, fmi2Error, "%s: %s", FN_NAME(s, fn), text ? text : "out of memory");
    free(text);
    s->state = S_ERROR;
    return fmi2Error;
}

/* The states an FMI 3.0 instance serves fn in, where they differ from FMI 2.0's (FMI 3.0,
 * sections 3.2 and 4.3): the getters also in Instantiated; Model Exchange's readers of states,
 * derivatives, event indicators and nominals also in Initialization Mode; fmi3EnterEventMode
 * from Continuous-Time Mode only. */
static int mask3(Fn fn)
{
    switch (fn) {
    case F_GetReal: case F_GetInteger: case F_GetBoolean: case F_GetString:
        return CALLS[fn].mask | S_INSTANTIATED;
    case F_GetDerivatives: case F_GetEventIndicators: case F_GetContinuousStates:
    case F_GetNominalsOfContinuousStates:
        return CALLS[fn].mask | S_INIT;
    case F_EnterEventMode:
        return S_CONTINUOUS;
    default:
        return CALLS[fn].mask;
    }
}

static int allowed(Instance *s, Fn fn)
{
    if (!s)
        return 0;
    if (!live(s)) {
        not_live(s, CALLS[fn].name, NAMES3[fn]);
        return 0;
    }
    int mask = s->fmi3 ? mask3(fn) : CALLS[fn].mask;
    if (s->fmi3 && !s->me && (fn == F_EnterEventMode || fn == F_NewDiscreteStates ||
                              fn == F_EvaluateDiscreteStates)) {
        logf_(s, fmi2Error, "%s: this FMU has no Event Mode in Co-Simulation (hasEventMode is "
              "false)", FN_NAME(s, fn));
        return 0;
    }
    if (s->me ? CS_ONLY(fn) : ME_ONLY(fn)) {
        logf_(s, fmi2Error, "%s: a %s function, and this instance was made for %s",
              FN_NAME(s, fn), s->me ? "Co-Simulation" : "Model Exchange",
              s->me ? "Model Exchange" : "Co-Simulation");
        return 0;
    }
    if (s->state & mask && (!s->in_intermediate || fn == F_SetReal || fn == F_GetReal))
        return 1;
    if (s->in_intermediate)
        logf_(s, fmi2Error, "%s: illegal call sequence: inside an intermediate update only "
              "fmi3SetFloat64 and fmi3GetFloat64 are served", FN_NAME(s, fn));
    else if (fn == F_CancelStep)
        logf_(s, fmi2Error, "fmi2CancelStep: no step is in progress (fmi2DoStep of this FMU "
              "returns only when its step is done)");
    else
        logf_(s, fmi2Error, "%s: illegal call sequence: not allowed in state %s",
              FN_NAME(s, fn), state_name(s->state));
    return 0;
}

static int nonnull(Instance *s, Fn fn, const void *p, const char *what)
{
    if (p)
        return 1;
    logf_(s, fmi2Error, "%s: %s is NULL", FN_NAME(s, fn), what);
    return 0;
}

static int nvr_ok(Instance *s, Fn fn, size_t nvr)
{
    if (nvr <= MAX_NVR)
        return 1;
    logf_(s, fmi2Error, "%s: nvr = %zu is more than one call takes (%zu)", FN_NAME(s, fn), nvr,
          MAX_NVR);
    return 0;
}

static fmi2Status unsupported(Instance *s, Fn fn, const char *why)
{
    logf_(s, fmi2Error, "%s: not supported by this FMU (%s)", FN_NAME(s, fn), why);
    return fmi2Error;
}
