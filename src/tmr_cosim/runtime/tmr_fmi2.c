/* tmr-fmi2: this project's FMI 2.0 Co-Simulation runtime for Python slaves.
 *
 * One shared library, copied into every FMU as binaries/linux64/<modelIdentifier>.so in place
 * of PythonFMU's stock export library.  The slaves stay PythonFMU slaves (pythonfmu.Fmi2Slave
 * subclasses with the standard Python API: do_step, get_real, set_real, ...); this file is the
 * FMI side.  Design, after the Reference-FMUs' fmi2Functions.c and CPython's C API rules:
 *
 * Shells.  Every exported function checks its call against a mask of the states in which FMI
 *   2.0 allows it (the table CALLS below), logs "illegal call sequence" and returns fmi2Error
 *   otherwise, checks pointer arguments when nvr > 0, and calls the slave.
 * Statuses.  A Python exception raised by a slave method gives fmi2Error, with the exception's
 *   type, message and location sent to the host's logger after the slave's own queued
 *   messages; the instance goes to the error state, from which fmi2Terminate, fmi2Reset and
 *   fmi2FreeInstance (and the getters) are still served.  do_step returning False gives
 *   fmi2Discard (state stepFailed).  fmi2Fatal is reserved for an instance whose Python object
 *   is gone, which this runtime never produces.
 * Lifetimes.  One Instance owns everything it holds: its strings, the slave object, the slave's
 *   bound methods (looked up once), the log queue and a small cache of value-reference tuples;
 *   fmi2FreeInstance releases exactly that, once.  Every Python reference is owned and released
 *   with Py_CLEAR.  No Python object refers to code in this library, so a host may unload it
 *   once its instances are freed.
 * Hot path.  fmi2GetReal/fmi2SetReal reuse one tuple of value references per distinct array
 *   (compared with memcmp, four kept per instance), so a slave sees the same object every
 *   step; a slave that offers _tmr_real_getter(vrs) / _tmr_real_setter(vrs) (tmr_core's
 *   BlockSlave does) is called through the accessors it returns, outside Initialization Mode
 *   (and _tmr_derivative_setter(vrs) for fmi2SetRealInputDerivatives);
 *   calls go through vectorcall; the log queue is drained only when it holds something.
 * Threads.  In a Python host (fmpy, libcosimpy) the calling thread usually has a thread state
 *   already and the call takes the GIL with PyGILState_Ensure.  A host thread without one (a
 *   C or C++ host, or a host's worker thread) gets one thread state, created on its first call
 *   and kept until the process ends: PyGILState_Ensure would otherwise create and destroy one
 *   per call.  In a process with no Python at all, fmi2Instantiate starts an interpreter (no
 *   signal handlers) that lives until the process ends; the host must have loaded libpython
 *   with global symbols (see `tmr-cosim host-env`).
 * Logging.  Messages of status warning or worse always reach the logger; fmi2OK messages only
 *   with logging on (fmi2Instantiate's loggingOn, fmi2SetDebugLogging's categories).  The
 *   logger's message is a printf format, so every '%' of a message is doubled.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_abi.h"
#include "loader_source.h" /* TMR_LOADER_SOURCE: loader.py as a C string, made by the build */

#ifndef TMR_RUNTIME_VERSION
#define TMR_RUNTIME_VERSION "0"
#endif
#define RUNTIME_NAME "tmr-fmi2 " TMR_RUNTIME_VERSION

/* ------------------------------------------------------------------ the state machine */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3,
    S_STEP_CANCELED = 1 << 4,
    S_TERMINATED = 1 << 5,
    S_ERROR = 1 << 6,
    S_FATAL = 1 << 7,
};
#define S_LIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | \
                S_TERMINATED | S_ERROR)
#define S_READABLE (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | \
                    S_ERROR)
#define S_SETTABLE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define S_STATUS (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)

static const char *state_name(int state)
{
    switch (state) {
    case S_INSTANTIATED: return "Instantiated";
    case S_INIT: return "InitializationMode";
    case S_STEP_COMPLETE: return "StepComplete";
    case S_STEP_FAILED: return "StepFailed (the last step was discarded)";
    case S_STEP_CANCELED: return "StepCanceled";
    case S_TERMINATED: return "Terminated";
    case S_ERROR: return "Error (an earlier call returned fmi2Error)";
    default: return "Fatal";
    }
}

typedef enum {
    F_SetDebugLogging, F_SetupExperiment, F_EnterInitializationMode, F_ExitInitializationMode,
    F_Terminate, F_Reset, F_GetReal, F_GetInteger, F_GetBoolean, F_GetString, F_SetReal,
    F_SetInteger, F_SetBoolean, F_SetString, F_GetFMUstate, F_SetFMUstate, F_FreeFMUstate,
    F_SerializedFMUstateSize, F_SerializeFMUstate, F_DeSerializeFMUstate,
    F_GetDirectionalDerivative, F_SetRealInputDerivatives, F_GetRealOutputDerivatives,
    F_DoStep, F_CancelStep, F_GetStatus, F_GetRealStatus, F_GetIntegerStatus,
    F_GetBooleanStatus, F_GetStringStatus, F_COUNT
} Fn;

/* In which states each function may be called (FMI 2.0, section 4.2.4).  fmi2Terminate is also
 * served in the error state, so that a host can end an instance that reported an error the way
 * it ends any other.  fmi2CancelStep never: fmi2DoStep returns only when the step is done. */
static const struct {
    const char *name;
    int mask;
} CALLS[F_COUNT] = {
    [F_SetDebugLogging] = {"fmi2SetDebugLogging", S_LIVE},
    [F_SetupExperiment] = {"fmi2SetupExperiment", S_INSTANTIATED},
    [F_EnterInitializationMode] = {"fmi2EnterInitializationMode", S_INSTANTIATED},
    [F_ExitInitializationMode] = {"fmi2ExitInitializationMode", S_INIT},
    [F_Terminate] = {"fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED | S_ERROR},
    [F_Reset] = {"fmi2Reset", S_LIVE},
    [F_GetReal] = {"fmi2GetReal", S_READABLE},
    [F_GetInteger] = {"fmi2GetInteger", S_READABLE},
    [F_GetBoolean] = {"fmi2GetBoolean", S_READABLE},
    [F_GetString] = {"fmi2GetString", S_READABLE},
    [F_SetReal] = {"fmi2SetReal", S_SETTABLE},
    [F_SetInteger] = {"fmi2SetInteger", S_SETTABLE},
    [F_SetBoolean] = {"fmi2SetBoolean", S_SETTABLE},
    [F_SetString] = {"fmi2SetString", S_SETTABLE},
    [F_GetFMUstate] = {"fmi2GetFMUstate", S_LIVE},
    [F_SetFMUstate] = {"fmi2SetFMUstate", S_LIVE},
    [F_FreeFMUstate] = {"fmi2FreeFMUstate", S_LIVE},
    [F_SerializedFMUstateSize] = {"fmi2SerializedFMUstateSize", S_LIVE},
    [F_SerializeFMUstate] = {"fmi2SerializeFMUstate", S_LIVE},
    [F_DeSerializeFMUstate] = {"fmi2DeSerializeFMUstate", S_LIVE},
    [F_GetDirectionalDerivative] = {"fmi2GetDirectionalDerivative", S_READABLE},
    [F_SetRealInputDerivatives] = {"fmi2SetRealInputDerivatives", S_SETTABLE},
    [F_GetRealOutputDerivatives] = {"fmi2GetRealOutputDerivatives",
                                    S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED |
                                        S_TERMINATED | S_ERROR},
    [F_DoStep] = {"fmi2DoStep", S_STEP_COMPLETE},
    [F_CancelStep] = {"fmi2CancelStep", 0},
    [F_GetStatus] = {"fmi2GetStatus", S_STATUS},
    [F_GetRealStatus] = {"fmi2GetRealStatus", S_STATUS},
    [F_GetIntegerStatus] = {"fmi2GetIntegerStatus", S_STATUS},
    [F_GetBooleanStatus] = {"fmi2GetBooleanStatus", S_STATUS},
    [F_GetStringStatus] = {"fmi2GetStringStatus", S_STATUS},
};

/* ------------------------------------------------------------------ the slave's methods */
typedef enum {
    M_setup_experiment, M_enter_initialization_mode, M_exit_initialization_mode, M_do_step,
    M_terminate, M_get_real, M_set_real, M_get_integer, M_set_integer, M_get_boolean,
    M_set_boolean, M_get_string, M_set_string, M_get_fmu_state, M_set_fmu_state,
    M_set_real_input_derivatives, M_get_real_output_derivatives, M_tmr_real_getter,
    M_tmr_real_setter, M_tmr_derivative_setter, M_COUNT
} Method;

static const struct {
    const char *name;
    int required;
} METHODS[M_COUNT] = {
    [M_setup_experiment] = {"setup_experiment", 1},
    [M_enter_initialization_mode] = {"enter_initialization_mode", 1},
    [M_exit_initialization_mode] = {"exit_initialization_mode", 1},
    [M_do_step] = {"do_step", 1},
    [M_terminate] = {"terminate", 1},
    [M_get_real] = {"get_real", 1},
    [M_set_real] = {"set_real", 1},
    [M_get_integer] = {"get_integer", 1},
    [M_set_integer] = {"set_integer", 1},
    [M_get_boolean] = {"get_boolean", 1},
    [M_set_boolean] = {"set_boolean", 1},
    [M_get_string] = {"get_string", 1},
    [M_set_string] = {"set_string", 1},
    [M_get_fmu_state] = {"_get_fmu_state", 0},
    [M_set_fmu_state] = {"_set_fmu_state", 0},
    [M_set_real_input_derivatives] = {"set_real_input_derivatives", 0},
    [M_get_real_output_derivatives] = {"get_real_output_derivatives", 0},
    [M_tmr_real_getter] = {"_tmr_real_getter", 0},
    [M_tmr_real_setter] = {"_tmr_real_setter", 0},
    [M_tmr_derivative_setter] = {"_tmr_derivative_setter", 0},
};

/* ------------------------------------------------------------------ the instance */
#define VR_CACHE 4

typedef struct {
    size_t n;                 /* 0: unused */
    fmi2ValueReference *vrs;  /* a copy of the host's array */
    PyObject *tuple;          /* the same value references as a tuple of ints */
    PyObject *getter;         /* the slave's accessors for them, made on first use */
    PyObject *setter;
    PyObject *dsetter;        /* ... and of their input derivatives */
} VrEntry;

typedef struct {
    char *name, *location, *guid;
    int visible;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int state;
    int logging_on;
    char **categories; /* enabled by fmi2SetDebugLogging; none: all */
    size_t n_categories;
    double last_successful_time;
    /* what the model description declares (read by the loader) */
    int can_get_set_state, can_interpolate, max_output_order;
    PyObject *slave, *queue;
    PyObject *m[M_COUNT];
    VrEntry cache[VR_CACHE];
    unsigned next_entry;
    PyObject *strings; /* the bytes objects behind the last fmi2GetString's pointers */
} Instance;

typedef struct {
    unsigned magic;
    PyObject *snapshot;
    int state;
    double last_successful_time;
} Snapshot;
#define SNAPSHOT_MAGIC 0x746d7266u

/* the embedded loader's functions, one set per loaded copy of this library */
static PyObject *g_loader, *g_instantiate, *g_describe, *g_drain;
static pthread_mutex_t g_start_lock = PTHREAD_MUTEX_INITIALIZER;

/* ------------------------------------------------------------------ logging */
static const char *category_of(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_on(const Instance *s, const char *category)
{
    if (!s->logging_on)
        return 0;
    if (s->n_categories == 0)
        return 1;
    for (size_t i = 0; i < s->n_categories; i++)
        if (!strcmp(s->categories[i], category) || !strcmp(s->categories[i], "logAll"))
            return 1;
    return 0;
}

static void emit(const Instance *s, fmi2Status status, const char *category, const char *text)
{
    if (!s->logger || (status < fmi2Warning && !category_on(s, category)))
        return;
    size_t n = 0, extra = 0;
    for (const char *p = text; *p; p++, n++)
        extra += (*p == '%');
    char small[1024];
    char *buf = (n + extra + 1 <= sizeof small) ? small : malloc(n + extra + 1);
    if (!buf)
        return;
    char *q = buf;
    for (const char *p = text; *p; p++) {
        *q++ = *p;
        if (*p == '%')
            *q++ = '%';
    }
    *q = '\0';
    s->logger(s->env, s->name, status, category, buf);
    if (buf != small)
        free(buf);
}

static void logf_(const Instance *s, fmi2Status status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static void logf_(const Instance *s, fmi2Status status, const char *fmt, ...)
{
    char buf[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    emit(s, status, category_of(status), buf);
}

/* ------------------------------------------------------------------ Python */
/* Starts an interpreter if the process has none (a non-Python host). */
static int start_python(char *why, size_t size)
{
    int ok = 1;
    pthread_mutex_lock(&g_start_lock);
    if (!Py_IsInitialized()) {
        PyConfig config;
        PyConfig_InitPythonConfig(&config);
        config.install_signal_handlers = 0; /* the host's signals stay the host's */
        PyStatus status = Py_InitializeFromConfig(&config);
        PyConfig_Clear(&config);
        if (PyStatus_Exception(status)) {
            snprintf(why, size, "could not start Python: %s (set PYTHONHOME to the Python "
                     "installation; see 'tmr-cosim host-env')",
                     status.err_msg ? status.err_msg : "unknown error");
            ok = 0;
        } else {
            PyEval_SaveThread(); /* the main thread state stays with this thread */
        }
    }
    pthread_mutex_unlock(&g_start_lock);
    return ok;
}

/* Takes the GIL; a host thread without a thread state gets one that is kept (see the top). */
static PyGILState_STATE py_enter(void)
{
    if (PyGILState_GetThisThreadState() == NULL)
        PyThreadState_New(PyInterpreterState_Main());
    return PyGILState_Ensure();
}

#define py_leave PyGILState_Release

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
        PyObject *d = PyObject_CallOneArg(g_describe, value);
        if (d && PyUnicode_Check(d)) {
            const char *u = PyUnicode_AsUTF8(d);
            if (u)
                text = strdup(u);
        }
        Py_XDECREF(d);
        PyErr_Clear();
    }
    if (!text && value) {
        PyObject *str = PyObject_Str(value);
        const char *u = str ? PyUnicode_AsUTF8(str) : NULL;
        const char *tn = ((PyTypeObject *)type)->tp_name;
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

/* Sends the slave's queued log messages to the host; returns how many there were. */
static Py_ssize_t flush(Instance *s)
{
    if (!s->queue || PyList_GET_SIZE(s->queue) == 0)
        return 0;
    PyObject *items = PyObject_CallOneArg(g_drain, s->queue);
    if (!items) {
        char *text = take_exception();
        logf_(s, fmi2Warning, "log messages of the slave were lost: %s", text);
        free(text);
        return 0;
    }
    Py_ssize_t n = PyList_GET_SIZE(items);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyList_GET_ITEM(items, i);
        long status = PyLong_AsLong(PyTuple_GET_ITEM(item, 0));
        const char *category = PyUnicode_AsUTF8(PyTuple_GET_ITEM(item, 1));
        const char *text = PyUnicode_AsUTF8(PyTuple_GET_ITEM(item, 2));
        if (status < fmi2OK || status > fmi2Pending)
            status = fmi2Error;
        if (!category || !text) {
            PyErr_Clear();
            continue;
        }
        emit(s, (fmi2Status)status, *category ? category : category_of((fmi2Status)status),
             text);
    }
    Py_DECREF(items);
    return n;
}

/* A slave method raised: report it after the slave's own messages; the instance is in error. */
static fmi2Status python_failed(Instance *s, Fn fn, const char *method)
{
    char *text = take_exception();
    flush(s);
    logf_(s, fmi2Error, "%s: %s raised %s", CALLS[fn].name, method, text);
    free(text);
    s->state = S_ERROR;
    return fmi2Error;
}

/* The runtime found the slave's answer unusable. */
static fmi2Status slave_failed(Instance *s, Fn fn, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static fmi2Status slave_failed(Instance *s, Fn fn, const char *fmt, ...)
{
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    PyErr_Clear();
    flush(s);
    logf_(s, fmi2Error, "%s: %s", CALLS[fn].name, buf);
    s->state = S_ERROR;
    return fmi2Error;
}

static int allowed(Instance *s, Fn fn)
{
    if (!s)
        return 0;
    if (s->state & CALLS[fn].mask)
        return 1;
    if (fn == F_CancelStep)
        logf_(s, fmi2Error, "fmi2CancelStep: no step is in progress (fmi2DoStep of this FMU "
              "returns only when its step is done)");
    else
        logf_(s, fmi2Error, "%s: illegal call sequence: not allowed in state %s",
              CALLS[fn].name, state_name(s->state));
    return 0;
}

static int nonnull(Instance *s, Fn fn, const void *p, const char *what)
{
    if (p)
        return 1;
    logf_(s, fmi2Error, "%s: %s is NULL", CALLS[fn].name, what);
    return 0;
}

static fmi2Status unsupported(Instance *s, Fn fn, const char *why)
{
    logf_(s, fmi2Error, "%s: not supported by this FMU (%s)", CALLS[fn].name, why);
    return fmi2Error;
}

/* ------------------------------------------------------------------ loader and slave */
static int load_loader(void)
{
    if (g_instantiate)
        return 1;
    PyObject *module = PyModule_New("_tmr_fmi2_loader");
    if (!module)
        return 0;
    PyObject *dict = PyModule_GetDict(module); /* borrowed */
    PyObject *code = NULL, *result = NULL, *name = NULL;
    int ok = PyDict_SetItemString(dict, "__builtins__", PyEval_GetBuiltins()) == 0;
    if (ok)
        ok = (code = Py_CompileString(TMR_LOADER_SOURCE, "tmr_fmi2/loader.py",
                                      Py_file_input)) != NULL;
    if (ok)
        ok = (result = PyEval_EvalCode(code, dict, dict)) != NULL;
    if (ok)
        ok = (name = PyUnicode_FromString(RUNTIME_NAME)) != NULL &&
             PyDict_SetItemString(dict, "RUNTIME", name) == 0;
    if (ok) {
        g_instantiate = PyDict_GetItemString(dict, "instantiate");
        g_describe = PyDict_GetItemString(dict, "describe");
        g_drain = PyDict_GetItemString(dict, "drain");
        ok = g_instantiate && g_describe && g_drain;
        if (ok) {
            Py_INCREF(g_instantiate);
            Py_INCREF(g_describe);
            Py_INCREF(g_drain);
            g_loader = module; /* kept for the life of this copy of the library */
            module = NULL;
        } else {
            g_instantiate = g_describe = g_drain = NULL;
            PyErr_SetString(PyExc_RuntimeError, "the embedded loader is incomplete");
        }
    }
    Py_XDECREF(name);
    Py_XDECREF(result);
    Py_XDECREF(code);
    Py_XDECREF(module);
    return ok;
}

static void clear_entry(VrEntry *e)
{
    Py_CLEAR(e->tuple);
    Py_CLEAR(e->getter);
    Py_CLEAR(e->setter);
    Py_CLEAR(e->dsetter);
    free(e->vrs);
    e->vrs = NULL;
    e->n = 0;
}

/* Releases the slave and everything bound to it. */
static void detach(Instance *s)
{
    for (int i = 0; i < VR_CACHE; i++)
        clear_entry(&s->cache[i]);
    for (int i = 0; i < M_COUNT; i++)
        Py_CLEAR(s->m[i]);
    Py_CLEAR(s->queue);
    Py_CLEAR(s->slave);
}

/* Creates the slave object with the loader; returns 0 with a Python exception set on failure. */
static int attach_new_slave(Instance *s)
{
    PyObject *args[4] = {
        PyUnicode_DecodeFSDefault(s->location),
        PyUnicode_DecodeUTF8(s->guid, (Py_ssize_t)strlen(s->guid), "replace"),
        PyUnicode_DecodeUTF8(s->name, (Py_ssize_t)strlen(s->name), "replace"),
        PyBool_FromLong(s->visible),
    };
    PyObject *result = NULL;
    if (args[0] && args[1] && args[2] && args[3])
        result = PyObject_Vectorcall(g_instantiate, args, 4, NULL);
    for (int i = 0; i < 4; i++)
        Py_XDECREF(args[i]);
    if (!result)
        return 0;
    PyObject *slave;
    int can_state, can_interpolate, max_order;
    if (!PyArg_ParseTuple(result, "Oppi", &slave, &can_state, &can_interpolate, &max_order)) {
        Py_DECREF(result);
        return 0;
    }
    PyObject *m[M_COUNT] = {NULL};
    PyObject *queue = NULL;
    int ok = 1;
    for (int i = 0; ok && i < M_COUNT; i++) {
        m[i] = PyObject_GetAttrString(slave, METHODS[i].name);
        if (m[i] && !PyCallable_Check(m[i]))
            Py_CLEAR(m[i]);
        if (!m[i]) {
            if (METHODS[i].required) {
                if (!PyErr_Occurred())
                    PyErr_Format(PyExc_TypeError, "the slave's %s is not callable",
                                 METHODS[i].name);
                ok = 0;
            } else {
                PyErr_Clear();
            }
        }
    }
    if (ok) {
        queue = PyObject_GetAttrString(slave, "log_queue");
        if (queue && !PyList_Check(queue)) {
            PyErr_SetString(PyExc_TypeError, "the slave's log_queue is not a list");
            Py_CLEAR(queue);
        }
        ok = queue != NULL;
    }
    if (!ok) {
        for (int i = 0; i < M_COUNT; i++)
            Py_XDECREF(m[i]);
        Py_DECREF(result);
        return 0;
    }
    detach(s);
    Py_INCREF(slave);
    s->slave = slave;
    s->queue = queue;
    memcpy(s->m, m, sizeof m);
    s->can_get_set_state = can_state && s->m[M_get_fmu_state] && s->m[M_set_fmu_state];
    s->can_interpolate = can_interpolate && s->m[M_set_real_input_derivatives];
    s->max_output_order = s->m[M_get_real_output_derivatives] ? max_order : 0;
    Py_DECREF(result);
    return 1;
}

/* The cached tuple for this array of value references (a new one replaces the oldest). */
static VrEntry *vr_entry(Instance *s, const fmi2ValueReference *vr, size_t n)
{
    for (int i = 0; i < VR_CACHE; i++) {
        VrEntry *e = &s->cache[i];
        if (e->n == n && !memcmp(e->vrs, vr, n * sizeof *vr))
            return e;
    }
    VrEntry *e = &s->cache[s->next_entry++ % VR_CACHE];
    clear_entry(e);
    e->vrs = malloc(n * sizeof *vr);
    e->tuple = PyTuple_New((Py_ssize_t)n);
    if (!e->vrs || !e->tuple) {
        clear_entry(e);
        PyErr_NoMemory();
        return NULL;
    }
    memcpy(e->vrs, vr, n * sizeof *vr);
    for (size_t i = 0; i < n; i++) {
        PyObject *v = PyLong_FromUnsignedLong(vr[i]);
        if (!v) {
            clear_entry(e);
            return NULL;
        }
        PyTuple_SET_ITEM(e->tuple, (Py_ssize_t)i, v);
    }
    e->n = n;
    return e;
}

/* ------------------------------------------------------------------ values */
typedef enum { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING } Kind;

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
        return PyUnicode_DecodeUTF8(text, (Py_ssize_t)strlen(text), "strict");
    }
    }
}

/* Copies the slave's answer into the host's array; 0 with a message in why on failure. */
static int from_python(Instance *s, Kind kind, PyObject *item, void *values, size_t i,
                       PyObject *strings, char *why, size_t size)
{
    switch (kind) {
    case K_REAL: {
        double v = PyFloat_CheckExact(item) ? PyFloat_AS_DOUBLE(item) : PyFloat_AsDouble(item);
        if (v == -1.0 && PyErr_Occurred()) {
            snprintf(why, size, "value %zu is not a number (%s)", i, Py_TYPE(item)->tp_name);
            return 0;
        }
        ((fmi2Real *)values)[i] = v;
        return 1;
    }
    case K_INTEGER: {
        long v = PyLong_AsLong(item);
        if ((v == -1 && PyErr_Occurred()) || v < INT_MIN || v > INT_MAX) {
            snprintf(why, size, "value %zu is not an integer in the range of fmi2Integer (%s)",
                     i, Py_TYPE(item)->tp_name);
            return 0;
        }
        ((fmi2Integer *)values)[i] = (fmi2Integer)v;
        return 1;
    }
    case K_BOOLEAN: {
        int v = PyObject_IsTrue(item);
        if (v < 0) {
            snprintf(why, size, "value %zu has no truth value (%s)", i, Py_TYPE(item)->tp_name);
            return 0;
        }
        ((fmi2Boolean *)values)[i] = v ? fmi2True : fmi2False;
        return 1;
    }
    default: {
        PyObject *bytes = PyUnicode_Check(item) ? PyUnicode_AsUTF8String(item) : NULL;
        if (!bytes || PyList_Append(strings, bytes) < 0) {
            Py_XDECREF(bytes);
            snprintf(why, size, "value %zu is not a str (%s)", i, Py_TYPE(item)->tp_name);
            return 0;
        }
        ((fmi2String *)values)[i] = PyBytes_AS_STRING(bytes);
        Py_DECREF(bytes);
        (void)s;
        return 1;
    }
    }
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
        if (kind == K_REAL && s->m[M_tmr_real_getter] && s->state != S_INIT) {
            if (!e->getter)
                e->getter = PyObject_CallOneArg(s->m[M_tmr_real_getter], e->tuple);
            if (e->getter)
                result = PyObject_CallNoArgs(e->getter);
        } else {
            result = PyObject_CallOneArg(s->m[method], e->tuple);
        }
    }
    if (!result)
        return python_failed(s, fn, METHODS[method].name);
    fmi2Status status = fmi2OK;
    PyObject *seq = PySequence_Fast(result, "");
    PyObject *strings = kind == K_STRING ? PyList_New(0) : NULL;
    if (!seq || (kind == K_STRING && !strings)) {
        status = slave_failed(s, fn, "%s returned a %s, not a sequence of values",
                              METHODS[method].name, Py_TYPE(result)->tp_name);
    } else if ((size_t)PySequence_Fast_GET_SIZE(seq) != nvr) {
        status = slave_failed(s, fn, "%s returned %zd values for %zu value references",
                              METHODS[method].name, PySequence_Fast_GET_SIZE(seq), nvr);
    } else {
        PyObject **items = PySequence_Fast_ITEMS(seq);
        char why[256];
        for (size_t i = 0; i < nvr; i++) {
            if (!from_python(s, kind, items[i], values, i, strings, why, sizeof why)) {
                status = slave_failed(s, fn, "%s for value reference %u: %s",
                                      METHODS[method].name, vr[i], why);
                break;
            }
        }
        if (status == fmi2OK && kind == K_STRING) {
            Py_XSETREF(s->strings, strings);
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
    PyObject *tuple = e ? PyTuple_New((Py_ssize_t)nvr) : NULL;
    PyObject *result = NULL;
    int ok = tuple != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *v = to_python(kind, values, i);
        if (v)
            PyTuple_SET_ITEM(tuple, (Py_ssize_t)i, v);
        else
            ok = 0;
    }
    if (ok) {
        if (kind == K_REAL && s->m[M_tmr_real_setter] && s->state == S_STEP_COMPLETE) {
            if (!e->setter)
                e->setter = PyObject_CallOneArg(s->m[M_tmr_real_setter], e->tuple);
            if (e->setter)
                result = PyObject_CallOneArg(e->setter, tuple);
        } else {
            PyObject *args[2] = {e->tuple, tuple};
            result = PyObject_Vectorcall(s->m[method], args, 2, NULL);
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
 * success (0: unchanged). */
static fmi2Status invoke(Instance *s, Fn fn, Method method, PyObject *const *args, size_t nargs,
                         int next)
{
    PyObject *result = PyObject_Vectorcall(s->m[method], args, nargs, NULL);
    if (!result)
        return python_failed(s, fn, METHODS[method].name);
    Py_DECREF(result);
    flush(s);
    if (next)
        s->state = next;
    return fmi2OK;
}

static fmi2Status call_method(Instance *s, Fn fn, Method method, PyObject *const *args,
                              size_t nargs, int next)
{
    PyGILState_STATE g = py_enter();
    fmi2Status status = invoke(s, fn, method, args, nargs, next);
    py_leave(g);
    return status;
}

/* ------------------------------------------------------------------ FMI: common */
FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return TMR_FMI2_TYPES_PLATFORM; }

FMI2_EXPORT const char *fmi2GetVersion(void) { return TMR_FMI2_VERSION; }

static void free_instance_memory(Instance *s)
{
    for (size_t i = 0; i < s->n_categories; i++)
        free(s->categories[i]);
    free(s->categories);
    free(s->name);
    free(s->location);
    free(s->guid);
    free(s);
}

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    s->logger = functions ? functions->logger : NULL;
    s->env = functions ? functions->componentEnvironment : NULL;
    s->logging_on = loggingOn;
    s->visible = visible;
    s->name = strdup(instanceName ? instanceName : "");
    s->location = strdup(fmuResourceLocation ? fmuResourceLocation : "");
    s->guid = strdup(fmuGUID ? fmuGUID : "");
    if (!s->name || !s->location || !s->guid) {
        free_instance_memory(s);
        return NULL;
    }
    char why[512];
    if (!instanceName || !*instanceName) {
        logf_(s, fmi2Error, "fmi2Instantiate: the instance name is empty");
    } else if (fmuType != fmi2CoSimulation) {
        logf_(s, fmi2Error, "fmi2Instantiate: this FMU supports Co-Simulation only "
              "(fmuType = %d)", (int)fmuType);
    } else if (!start_python(why, sizeof why)) {
        logf_(s, fmi2Error, "fmi2Instantiate: %s", why);
    } else {
        int major = 0, minor = 0;
        sscanf(Py_GetVersion(), "%d.%d", &major, &minor);
        if (major != PY_MAJOR_VERSION || minor != PY_MINOR_VERSION) {
            logf_(s, fmi2Error, "fmi2Instantiate: this FMU's runtime (" RUNTIME_NAME ") was "
                  "built for Python %d.%d, but the process runs Python %d.%d; rebuild the FMU "
                  "with that Python", PY_MAJOR_VERSION, PY_MINOR_VERSION, major, minor);
        } else {
            PyGILState_STATE g = py_enter();
            int ok = load_loader() && attach_new_slave(s);
            if (!ok) {
                char *text = take_exception();
                logf_(s, fmi2Error, "fmi2Instantiate: %s", text);
                free(text);
            }
            py_leave(g);
            if (ok) {
                s->state = S_INSTANTIATED;
                return s;
            }
        }
    }
    free_instance_memory(s);
    return NULL;
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *s = c;
    if (!s)
        return;
    if (Py_IsInitialized()) {
        PyGILState_STATE g = py_enter();
        if (s->slave)
            flush(s);
        detach(s);
        Py_CLEAR(s->strings);
        py_leave(g);
    }
    free_instance_memory(s);
}

FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    Instance *s = c;
    if (!allowed(s, F_SetDebugLogging))
        return fmi2Error;
    if (nCategories > 0 && !nonnull(s, F_SetDebugLogging, categories, "categories[]"))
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

FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *s = c;
    if (!allowed(s, F_SetupExperiment))
        return fmi2Error;
    PyGILState_STATE g = py_enter();
    PyObject *args[3] = {PyFloat_FromDouble(startTime),
                         stopTimeDefined ? PyFloat_FromDouble(stopTime) : Py_NewRef(Py_None),
                         toleranceDefined ? PyFloat_FromDouble(tolerance) : Py_NewRef(Py_None)};
    fmi2Status status;
    if (!args[0] || !args[1] || !args[2])
        status = python_failed(s, F_SetupExperiment, METHODS[M_setup_experiment].name);
    else
        status = invoke(s, F_SetupExperiment, M_setup_experiment, args, 3, 0);
    for (int i = 0; i < 3; i++)
        Py_XDECREF(args[i]);
    py_leave(g);
    return status;
}

FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_EnterInitializationMode))
        return fmi2Error;
    return call_method(s, F_EnterInitializationMode, M_enter_initialization_mode, NULL, 0,
                       S_INIT);
}

FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_ExitInitializationMode))
        return fmi2Error;
    return call_method(s, F_ExitInitializationMode, M_exit_initialization_mode, NULL, 0,
                       S_STEP_COMPLETE);
}

FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_Terminate))
        return fmi2Error;
    return call_method(s, F_Terminate, M_terminate, NULL, 0, S_TERMINATED);
}

FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *s = c;
    if (!allowed(s, F_Reset))
        return fmi2Error;
    PyGILState_STATE g = py_enter();
    fmi2Status status = fmi2OK;
    if (s->slave)
        flush(s);
    if (!attach_new_slave(s)) { /* the old slave stays attached, for fmi2FreeInstance */
        status = python_failed(s, F_Reset, "the slave class");
    } else {
        s->state = S_INSTANTIATED;
        s->last_successful_time = 0.0;
    }
    py_leave(g);
    return status;
}

/* ------------------------------------------------------------------ FMI: values */
/* The eight get/set functions: a shell (state, nvr = 0, pointers), then get_values or
 * set_values with the GIL held. */
#define VALUE_FUNCTION(name, fn, kind, ctype, direction)                                   \
    FMI2_EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                ctype value[])                                           \
    {                                                                                    \
        Instance *s = c;                                                                 \
        if (!allowed(s, fn))                                                             \
            return fmi2Error;                                                            \
        if (nvr == 0)                                                                    \
            return fmi2OK;                                                               \
        if (!nonnull(s, fn, vr, "vr[]") || !nonnull(s, fn, value, "value[]"))            \
            return fmi2Error;                                                            \
        PyGILState_STATE g = py_enter();                                                 \
        fmi2Status status = direction##_values(s, fn, kind, vr, nvr, value);             \
        py_leave(g);                                                                     \
        return status;                                                                   \
    }

VALUE_FUNCTION(fmi2GetReal, F_GetReal, K_REAL, fmi2Real, get)
VALUE_FUNCTION(fmi2GetInteger, F_GetInteger, K_INTEGER, fmi2Integer, get)
VALUE_FUNCTION(fmi2GetBoolean, F_GetBoolean, K_BOOLEAN, fmi2Boolean, get)
VALUE_FUNCTION(fmi2GetString, F_GetString, K_STRING, fmi2String, get)
VALUE_FUNCTION(fmi2SetReal, F_SetReal, K_REAL, const fmi2Real, set)
VALUE_FUNCTION(fmi2SetInteger, F_SetInteger, K_INTEGER, const fmi2Integer, set)
VALUE_FUNCTION(fmi2SetBoolean, F_SetBoolean, K_BOOLEAN, const fmi2Boolean, set)
VALUE_FUNCTION(fmi2SetString, F_SetString, K_STRING, const fmi2String, set)

/* ------------------------------------------------------------------ FMI: FMU states */
static Snapshot *snapshot_of(Instance *s, Fn fn, fmi2FMUstate state)
{
    Snapshot *snap = state;
    if (snap && snap->magic == SNAPSHOT_MAGIC)
        return snap;
    logf_(s, fmi2Error, "%s: the FMU state is not one made by fmi2GetFMUstate of this FMU",
          CALLS[fn].name);
    return NULL;
}

FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *s = c;
    if (!allowed(s, F_GetFMUstate) || !nonnull(s, F_GetFMUstate, FMUstate, "FMUstate"))
        return fmi2Error;
    if (!s->can_get_set_state)
        return unsupported(s, F_GetFMUstate, "canGetAndSetFMUstate = false");
    Snapshot *snap = NULL;
    if (*FMUstate && !(snap = snapshot_of(s, F_GetFMUstate, *FMUstate)))
        return fmi2Error;
    PyGILState_STATE g = py_enter();
    fmi2Status status = fmi2OK;
    PyObject *obj = PyObject_CallNoArgs(s->m[M_get_fmu_state]);
    if (!obj) {
        status = python_failed(s, F_GetFMUstate, METHODS[M_get_fmu_state].name);
    } else {
        if (!snap && (snap = calloc(1, sizeof *snap)) != NULL) {
            snap->magic = SNAPSHOT_MAGIC;
            *FMUstate = snap;
        }
        if (snap) {
            Py_XSETREF(snap->snapshot, obj);
            snap->state = s->state;
            snap->last_successful_time = s->last_successful_time;
            flush(s);
        } else {
            Py_DECREF(obj);
            status = slave_failed(s, F_GetFMUstate, "out of memory");
        }
    }
    py_leave(g);
    return status;
}

FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *s = c;
    if (!allowed(s, F_SetFMUstate))
        return fmi2Error;
    if (!s->can_get_set_state)
        return unsupported(s, F_SetFMUstate, "canGetAndSetFMUstate = false");
    Snapshot *snap = snapshot_of(s, F_SetFMUstate, FMUstate);
    if (!snap)
        return fmi2Error;
    PyObject *arg = snap->snapshot;
    fmi2Status status = call_method(s, F_SetFMUstate, M_set_fmu_state, &arg, 1, snap->state);
    if (status == fmi2OK)
        s->last_successful_time = snap->last_successful_time;
    return status;
}

FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *s = c;
    if (!allowed(s, F_FreeFMUstate))
        return fmi2Error;
    if (!FMUstate || !*FMUstate)
        return fmi2OK;
    Snapshot *snap = snapshot_of(s, F_FreeFMUstate, *FMUstate);
    if (!snap)
        return fmi2Error;
    PyGILState_STATE g = py_enter();
    Py_CLEAR(snap->snapshot);
    py_leave(g);
    snap->magic = 0;
    free(snap);
    *FMUstate = NULL;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate,
                                                  size_t *size)
{
    (void)FMUstate;
    (void)size;
    Instance *s = c;
    if (!allowed(s, F_SerializedFMUstateSize))
        return fmi2Error;
    return unsupported(s, F_SerializedFMUstateSize, "canSerializeFMUstate = false");
}

FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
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

FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c,
                                               const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    Instance *s = c;
    if (!allowed(s, F_DeSerializeFMUstate))
        return fmi2Error;
    return unsupported(s, F_DeSerializeFMUstate, "canSerializeFMUstate = false");
}

FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(
    fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
    const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
    fmi2Real dvUnknown[])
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

/* ------------------------------------------------------------------ FMI: co-simulation */
FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c,
                                                   const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[],
                                                   const fmi2Real value[])
{
    Instance *s = c;
    if (!allowed(s, F_SetRealInputDerivatives))
        return fmi2Error;
    if (!s->can_interpolate)
        return unsupported(s, F_SetRealInputDerivatives, "canInterpolateInputs = false");
    if (nvr == 0)
        return fmi2OK;
    if (!nonnull(s, F_SetRealInputDerivatives, vr, "vr[]") ||
        !nonnull(s, F_SetRealInputDerivatives, order, "order[]") ||
        !nonnull(s, F_SetRealInputDerivatives, value, "value[]"))
        return fmi2Error;
    PyGILState_STATE g = py_enter();
    fmi2Status status;
    VrEntry *e = vr_entry(s, vr, nvr);
    PyObject *orders = e ? PyTuple_New((Py_ssize_t)nvr) : NULL;
    PyObject *values = orders ? PyTuple_New((Py_ssize_t)nvr) : NULL;
    int ok = values != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *o = PyLong_FromLong(order[i]), *v = PyFloat_FromDouble(value[i]);
        if (o)
            PyTuple_SET_ITEM(orders, (Py_ssize_t)i, o);
        if (v)
            PyTuple_SET_ITEM(values, (Py_ssize_t)i, v);
        ok = o && v;
    }
    if (ok && s->m[M_tmr_derivative_setter]) {  /* the slave's compiled setter for these */
        if (!e->dsetter)
            e->dsetter = PyObject_CallOneArg(s->m[M_tmr_derivative_setter], e->tuple);
        PyObject *args[2] = {orders, values};
        PyObject *result = e->dsetter ? PyObject_Vectorcall(e->dsetter, args, 2, NULL) : NULL;
        if (!result) {
            status = python_failed(s, F_SetRealInputDerivatives,
                                   METHODS[M_set_real_input_derivatives].name);
        } else {
            Py_DECREF(result);
            flush(s);
            status = fmi2OK;
        }
    } else if (ok) {
        PyObject *args[3] = {e->tuple, orders, values};
        status = invoke(s, F_SetRealInputDerivatives, M_set_real_input_derivatives, args, 3, 0);
    } else {
        status = python_failed(s, F_SetRealInputDerivatives,
                               METHODS[M_set_real_input_derivatives].name);
    }
    Py_XDECREF(orders);
    Py_XDECREF(values);
    py_leave(g);
    return status;
}

FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c,
                                                    const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[],
                                                    fmi2Real value[])
{
    Instance *s = c;
    if (!allowed(s, F_GetRealOutputDerivatives))
        return fmi2Error;
    if (nvr == 0)
        return fmi2OK;
    if (!nonnull(s, F_GetRealOutputDerivatives, vr, "vr[]") ||
        !nonnull(s, F_GetRealOutputDerivatives, order, "order[]") ||
        !nonnull(s, F_GetRealOutputDerivatives, value, "value[]"))
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (order[i] < 1 || order[i] > s->max_output_order)
            return unsupported(s, F_GetRealOutputDerivatives,
                               s->max_output_order ? "an order above maxOutputDerivativeOrder"
                                                   : "maxOutputDerivativeOrder = 0");
    PyGILState_STATE g = py_enter();
    fmi2Status status = fmi2OK;
    VrEntry *e = vr_entry(s, vr, nvr);
    PyObject *orders = e ? PyTuple_New((Py_ssize_t)nvr) : NULL;
    PyObject *result = NULL;
    int ok = orders != NULL;
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *o = PyLong_FromLong(order[i]);
        if (o)
            PyTuple_SET_ITEM(orders, (Py_ssize_t)i, o);
        ok = o != NULL;
    }
    if (ok) {
        PyObject *args[2] = {e->tuple, orders};
        result = PyObject_Vectorcall(s->m[M_get_real_output_derivatives], args, 2, NULL);
    }
    Py_XDECREF(orders);
    if (!result) {
        status = python_failed(s, F_GetRealOutputDerivatives,
                               METHODS[M_get_real_output_derivatives].name);
    } else {
        PyObject *seq = PySequence_Fast(result, "");
        char why[256];
        if (!seq || (size_t)PySequence_Fast_GET_SIZE(seq) != nvr) {
            status = slave_failed(s, F_GetRealOutputDerivatives,
                                  "get_real_output_derivatives did not return %zu values", nvr);
        } else {
            for (size_t i = 0; i < nvr && status == fmi2OK; i++)
                if (!from_python(s, K_REAL, PySequence_Fast_ITEMS(seq)[i], value, i, NULL, why,
                                 sizeof why))
                    status = slave_failed(s, F_GetRealOutputDerivatives, "%s", why);
        }
        Py_XDECREF(seq);
        Py_DECREF(result);
        if (status == fmi2OK)
            flush(s);
    }
    py_leave(g);
    return status;
}

FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *s = c;
    if (!allowed(s, F_DoStep))
        return fmi2Error;
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) ||
        communicationStepSize < 0.0) {
        logf_(s, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %g and "
              "communicationStepSize = %g must be finite and the step >= 0",
              currentCommunicationPoint, communicationStepSize);
        return fmi2Error;
    }
    PyGILState_STATE g = py_enter();
    fmi2Status status;
    PyObject *args[2] = {PyFloat_FromDouble(currentCommunicationPoint),
                         PyFloat_FromDouble(communicationStepSize)};
    PyObject *result = (args[0] && args[1])
                           ? PyObject_Vectorcall(s->m[M_do_step], args, 2, NULL) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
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
    py_leave(g);
    return status;
}

FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *s = c;
    allowed(s, F_CancelStep);
    return fmi2Error;
}

FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind,
                                     fmi2Status *value)
{
    (void)kind;
    (void)value;
    Instance *s = c;
    if (!allowed(s, F_GetStatus))
        return fmi2Error;
    return fmi2Discard; /* no asynchronous step: no pending status to report */
}

FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind,
                                         fmi2Real *value)
{
    Instance *s = c;
    if (!allowed(s, F_GetRealStatus) || !nonnull(s, F_GetRealStatus, value, "value"))
        return fmi2Error;
    if (kind != fmi2LastSuccessfulTime)
        return fmi2Discard;
    *value = s->last_successful_time;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind,
                                            fmi2Integer *value)
{
    (void)kind;
    (void)value;
    Instance *s = c;
    if (!allowed(s, F_GetIntegerStatus))
        return fmi2Error;
    return fmi2Discard;
}

FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind,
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

FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind,
                                           fmi2String *value)
{
    (void)kind;
    (void)value;
    Instance *s = c;
    if (!allowed(s, F_GetStringStatus))
        return fmi2Error;
    return fmi2Discard;
}
