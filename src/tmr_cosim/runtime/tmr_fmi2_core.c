/* tmr-fmi2's core: the FMI 2.0 Co-Simulation functions for Python slaves.
 *
 * Built once on CPython's stable ABI (Py_LIMITED_API 3.10), so the same file runs in any
 * CPython 3.10 or later.  The host never loads it: the shim (tmr_fmi2_shim.c, the FMU's
 * binaries/linux64/<modelIdentifier>.so) makes sure the process has a started CPython, loads
 * this library and forwards each call through the table of tmr_core_api.h.  The slaves stay
 * PythonFMU slaves (pythonfmu.Fmi2Slave subclasses: do_step, get_real, set_real, ...).  Design,
 * after the Reference-FMUs' fmi2Functions.c and CPython's C API rules:
 *
 * Shells.  Every function checks its call against a mask of the states in which it is served
 *   (the table CALLS), logs "illegal call sequence" and returns fmi2Error otherwise, without
 *   changing state; checks pointer arguments when nvr > 0 and nvr against MAX_NVR; then calls
 *   the slave.
 * Statuses.  A Python exception raised by a slave method gives fmi2Error, with the exception's
 *   type, message and location sent to the logger after the slave's own queued messages; the
 *   instance goes to the error state, from which fmi2Terminate, fmi2Reset, fmi2FreeInstance
 *   and the getters are still served.  do_step returning False gives fmi2Discard (state
 *   stepFailed).  Refused arguments (a fixed parameter set after initialization, a step that is
 *   not positive and finite) give fmi2Error without changing state.  fmi2Fatal is never given.
 * Lifetimes.  One Instance owns its strings, the slave object, its bound methods, the log
 *   queue, a small cache of value-reference tuples and the FMU states made from it (freed with
 *   it); every Python reference is owned and released with Py_CLEAR.  No Python object refers
 *   to code in this library, so the host may unload it once its instances are freed.
 * Code.  The embedded loader (loader.py) is kept once per process and loader version in the
 *   module _tmr_fmi2 of sys.modules, whatever library copy compiled it; it loads each FMU's
 *   Python code from that FMU's resources only (see loader.py).
 * Hot path.  fmi2GetReal/fmi2SetReal reuse one tuple of value references per distinct array
 *   (four kept per instance), so a slave sees the same object every step; a slave that offers
 *   _tmr_real_getter(vrs) / _tmr_real_setter(vrs) (tmr_core's BlockSlave does) is called
 *   through the accessors they return, outside Initialization Mode (and
 *   _tmr_derivative_setter(vrs) for fmi2SetRealInputDerivatives); the log queue is drained only
 *   when it holds something.
 * Threads.  A thread with a Python thread state (a Python host) takes the GIL with
 *   PyGILState_Ensure.  A host thread without one gets one on its first call, kept for its
 *   later calls and deleted when the thread ends (a pthread key's destructor; this library then
 *   stays loaded so that the destructor stays valid).
 * Logging.  Messages of status warning or worse always reach the logger; fmi2OK messages only
 *   with logging on.  Messages are collected while the GIL is held and handed to the logger
 *   after it is released, so a logger that takes a lock of the host cannot deadlock against
 *   another thread waiting for the GIL.  They are never cut.  The logger's message is a printf
 *   format, so every '%' of a message is doubled.
 */
#define Py_LIMITED_API 0x030A0000
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#ifndef _GNU_SOURCE
#define _GNU_SOURCE /* dladdr */
#endif
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "loader_source.h" /* TMR_LOADER_SOURCE, TMR_LOADER_DIGEST: made by the build */
#include "tmr_core_api.h"
#include "tmr_kernel.h"
#include "tmr_text.h"

#ifndef TMR_RUNTIME_VERSION
#define TMR_RUNTIME_VERSION "0"
#endif
#define RUNTIME_NAME "tmr-fmi2 " TMR_RUNTIME_VERSION
/* the most value references one call takes (a bound on what a host can make it allocate) */
#define MAX_NVR ((size_t)1 << 24)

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
    /* Model Exchange (FMI 2.0, section 3.2.3): after initialization an instance is in Event
     * Mode or in Continuous-Time Mode, never in the Co-Simulation states above */
    S_EVENT = 1 << 8,
    S_CONTINUOUS = 1 << 9,
};
#define S_ME (S_EVENT | S_CONTINUOUS)
#define S_LIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | \
                S_TERMINATED | S_ERROR | S_ME)
#define S_READABLE (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | \
                    S_ERROR | S_ME)
#define S_SETTABLE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_ME)
/* after initialization, where the inputs but no fixed parameter may be set */
#define S_RUNNING (S_STEP_COMPLETE | S_ME)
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
    case S_EVENT: return "EventMode";
    case S_CONTINUOUS: return "ContinuousTimeMode";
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
    F_GetBooleanStatus, F_GetStringStatus, F_EnterEventMode, F_NewDiscreteStates,
    F_EnterContinuousTimeMode, F_CompletedIntegratorStep, F_SetTime, F_SetContinuousStates,
    F_GetDerivatives, F_GetEventIndicators, F_GetContinuousStates,
    F_GetNominalsOfContinuousStates, F_COUNT
} Fn;
/* the functions of one interface only: a call of the other's is refused by name */
#define CS_ONLY(fn) ((fn) == F_SetRealInputDerivatives || (fn) == F_GetRealOutputDerivatives || \
                     ((fn) >= F_DoStep && (fn) <= F_GetStringStatus))
#define ME_ONLY(fn) ((fn) >= F_EnterEventMode && (fn) < F_COUNT)

/* In which states each function is served (FMI 2.0.4, section 4.2.4), with two leniencies:
 * fmi2Terminate also in Initialization Mode and in the error state, so that a host can end an
 * instance whose initialization (or another FMU's) failed the way it ends any other (the
 * standard allows it from stepComplete and stepFailed only; OMSimulator's error path calls it
 * in Initialization Mode).  fmi2CancelStep never: fmi2DoStep returns only when it is done. */
static const struct {
    const char *name;
    int mask;
} CALLS[F_COUNT] = {
    [F_SetDebugLogging] = {"fmi2SetDebugLogging", S_LIVE},
    [F_SetupExperiment] = {"fmi2SetupExperiment", S_INSTANTIATED},
    [F_EnterInitializationMode] = {"fmi2EnterInitializationMode", S_INSTANTIATED},
    [F_ExitInitializationMode] = {"fmi2ExitInitializationMode", S_INIT},
    [F_Terminate] = {"fmi2Terminate", S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_ERROR | S_ME},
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
    [F_EnterEventMode] = {"fmi2EnterEventMode", S_ME},
    [F_NewDiscreteStates] = {"fmi2NewDiscreteStates", S_EVENT},
    [F_EnterContinuousTimeMode] = {"fmi2EnterContinuousTimeMode", S_EVENT},
    [F_CompletedIntegratorStep] = {"fmi2CompletedIntegratorStep", S_CONTINUOUS},
    [F_SetTime] = {"fmi2SetTime", S_ME},
    [F_SetContinuousStates] = {"fmi2SetContinuousStates", S_CONTINUOUS},
    [F_GetDerivatives] = {"fmi2GetDerivatives", S_ME | S_TERMINATED | S_ERROR},
    [F_GetEventIndicators] = {"fmi2GetEventIndicators", S_ME | S_TERMINATED | S_ERROR},
    [F_GetContinuousStates] = {"fmi2GetContinuousStates", S_ME | S_TERMINATED | S_ERROR},
    [F_GetNominalsOfContinuousStates] = {"fmi2GetNominalsOfContinuousStates",
                                         S_ME | S_TERMINATED | S_ERROR},
};

/* The same functions' FMI 3.0 names (tmr_fmi3_core.c's shells call them); the FMI 3.0 state
 * machines (FMI 3.0, section 4.3.1, Co-Simulation without Event Mode, and section 3.2, Model
 * Exchange) on the same states: StepComplete is Step Mode, StepFailed is Step Mode after a
 * discarded step, Event and Continuous-Time Modes are FMI 2.0's.  Where they differ from
 * FMI 2.0: mask3() below, and the setters of Float64 also inside an intermediate update
 * (tmr_fmi3_core.c). */
static const char *const NAMES3[F_COUNT] = {
    [F_SetDebugLogging] = "fmi3SetDebugLogging",
    [F_SetupExperiment] = "fmi3EnterInitializationMode",
    [F_EnterInitializationMode] = "fmi3EnterInitializationMode",
    [F_ExitInitializationMode] = "fmi3ExitInitializationMode",
    [F_Terminate] = "fmi3Terminate",
    [F_Reset] = "fmi3Reset",
    [F_GetReal] = "fmi3GetFloat64",
    [F_GetInteger] = "fmi3GetInt32",
    [F_GetBoolean] = "fmi3GetBoolean",
    [F_GetString] = "fmi3GetString",
    [F_SetReal] = "fmi3SetFloat64",
    [F_SetInteger] = "fmi3SetInt32",
    [F_SetBoolean] = "fmi3SetBoolean",
    [F_SetString] = "fmi3SetString",
    [F_GetFMUstate] = "fmi3GetFMUState",
    [F_SetFMUstate] = "fmi3SetFMUState",
    [F_FreeFMUstate] = "fmi3FreeFMUState",
    [F_SerializedFMUstateSize] = "fmi3SerializedFMUStateSize",
    [F_SerializeFMUstate] = "fmi3SerializeFMUState",
    [F_DeSerializeFMUstate] = "fmi3DeserializeFMUState",
    [F_GetDirectionalDerivative] = "fmi3GetDirectionalDerivative",
    [F_SetRealInputDerivatives] = "fmi3SetFloat64 (input derivatives)",
    [F_GetRealOutputDerivatives] = "fmi3GetOutputDerivatives",
    [F_DoStep] = "fmi3DoStep",
    [F_CancelStep] = "fmi3CancelStep",
    [F_GetStatus] = "fmi3GetStatus",
    [F_GetRealStatus] = "fmi3GetRealStatus",
    [F_GetIntegerStatus] = "fmi3GetIntegerStatus",
    [F_GetBooleanStatus] = "fmi3GetBooleanStatus",
    [F_GetStringStatus] = "fmi3GetStringStatus",
    [F_EnterEventMode] = "fmi3EnterEventMode",
    [F_NewDiscreteStates] = "fmi3UpdateDiscreteStates",
    [F_EnterContinuousTimeMode] = "fmi3EnterContinuousTimeMode",
    [F_CompletedIntegratorStep] = "fmi3CompletedIntegratorStep",
    [F_SetTime] = "fmi3SetTime",
    [F_SetContinuousStates] = "fmi3SetContinuousStates",
    [F_GetDerivatives] = "fmi3GetContinuousStateDerivatives",
    [F_GetEventIndicators] = "fmi3GetEventIndicators",
    [F_GetContinuousStates] = "fmi3GetContinuousStates",
    [F_GetNominalsOfContinuousStates] = "fmi3GetNominalsOfContinuousStates",
};

#define FN_NAME(s, fn) ((s)->fmi3 ? NAMES3[fn] : CALLS[fn].name)

/* ------------------------------------------------------------------ the slave's methods */
typedef enum {
    M_setup_experiment, M_enter_initialization_mode, M_exit_initialization_mode, M_do_step,
    M_terminate, M_get_real, M_set_real, M_get_integer, M_set_integer, M_get_boolean,
    M_set_boolean, M_get_string, M_set_string, M_get_fmu_state, M_set_fmu_state,
    M_set_real_input_derivatives, M_get_real_output_derivatives, M_tmr_real_getter,
    M_tmr_real_setter, M_tmr_derivative_setter, M_tmr_kernel, M_tmr_kernel_failed,
    M_tmr_me_start, M_tmr_me_set_time, M_tmr_me_get_states, M_tmr_me_set_states,
    M_tmr_me_derivatives, M_COUNT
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
    [M_tmr_kernel] = {"_tmr_kernel", 0},
    [M_tmr_kernel_failed] = {"_tmr_kernel_failed", 0},
    [M_tmr_me_start] = {"_tmr_me_start", 0},
    [M_tmr_me_set_time] = {"_tmr_me_set_time", 0},
    [M_tmr_me_get_states] = {"_tmr_me_get_states", 0},
    [M_tmr_me_set_states] = {"_tmr_me_set_states", 0},
    [M_tmr_me_derivatives] = {"_tmr_me_derivatives", 0},
};

/* ------------------------------------------------------------------ the instance */
typedef enum { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING, K_COUNT } Kind;
static const char *const KIND_NAME[K_COUNT] = {"Real", "Integer", "Boolean", "String"};

#define VR_CACHE 4
#define UNCHECKED (-2)

typedef struct {
    size_t n;                /* 0: unused */
    fmi2ValueReference *vrs; /* a copy of the host's array */
    PyObject *tuple;         /* the same value references as a tuple of ints */
    PyObject *getter;        /* the slave's accessors for them, made on first use */
    PyObject *setter;
    PyObject *dsetter;       /* ... and of their input derivatives */
    long frozen[K_COUNT];    /* index of the first one that is fixed, -1: none; UNCHECKED */
} VrEntry;

/* Variables that may not be set after fmi2ExitInitializationMode (fixed parameters and
 * constants), per type, sorted by value reference. */
typedef struct {
    size_t n;
    fmi2ValueReference *vrs;
    char **names;
} Frozen;

typedef struct Snapshot {
    struct Snapshot *next;
    PyObject *snapshot;
    int state;
    double last_successful_time;
} Snapshot;

typedef struct {
    int status;
    char *category, *text;
} Message;

typedef struct {
    char *name, *location, *guid;
    int visible;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    /* FMI 3.0 (tmr_fmi3_core.c): the host's logMessage, and its intermediateUpdate as the shim
     * wraps it (NULL: the host answers none, or asked for none of the inputs) */
    int fmi3;
    /* Model Exchange (tmr_fmi2_me.c): an instance made for it, and its continuous states */
    int me;
    size_t nx;
    fmi3LogMessageCallback log3;
    fmi3IntermediateUpdateCallback iu;
    int in_intermediate; /* inside ask: the host may set Float64 inputs */
    unsigned int *required; /* requiredIntermediateVariables, as the host gave them */
    size_t n_required;
    void **ask_cell; /* where the slave's _tmr_intermediate finds this instance (NULL: gone) */
    int state;
    int logging_on;
    char **categories; /* enabled by fmi2SetDebugLogging; none: all */
    size_t n_categories;
    double last_successful_time;
    /* what the model description declares (read by the loader) */
    int can_get_set_state, can_interpolate, max_output_order;
    Frozen frozen[K_COUNT];
    PyObject *slave, *queue;
    PyObject *m[M_COUNT];
    VrEntry cache[VR_CACHE];
    unsigned next_entry;
    PyObject *strings; /* the str objects behind the last fmi2GetString's pointers */
    Snapshot *snapshots; /* the FMU states made from this instance and not freed */
    /* the slave's C kernel after initialization (tmr_kernel.h; NULL: its Python steps it),
     * the Python object that keeps it, and where an intermediate update it asked failed */
    tmr_kernel *kernel;
    PyObject *kernel_ref;
    double ask_failed_at;
    /* Model Exchange with a kernel: its outputs are those of the time, states and inputs set */
    int me_fresh;
    /* messages waiting for the GIL to be released (see Logging at the top); in_python counts
     * nested entries (an fmi3SetFloat64 inside an intermediate update inside fmi3DoStep) */
    int in_python;
    Message *pending;
    size_t n_pending, cap_pending;
} Instance;

/* the loader's functions (owned references to the process-wide loader module's) */
static PyObject *g_instantiate, *g_describe, *g_drain;

#include "tmr_fmi2_live.c" /* live instances */


#include "tmr_fmi2_log.c" /* messages */


/* ------------------------------------------------------------------ threads and the GIL */
static pthread_key_t g_thread_key;
static int g_thread_key_ok;
static pthread_once_t g_thread_once = PTHREAD_ONCE_INIT;

/* A host thread ends: its kept thread state goes (see Threads at the top). */
static void thread_ends(void *tstate)
{
    if (!tstate || !Py_IsInitialized())
        return;
    PyEval_RestoreThread(tstate);
    PyThreadState_Clear(tstate);
    PyEval_SaveThread();
    PyThreadState_Delete(tstate);
}

static void make_thread_key(void)
{
    g_thread_key_ok = pthread_key_create(&g_thread_key, thread_ends) == 0;
    if (g_thread_key_ok) { /* the destructor must outlive any unloading of this library */
        Dl_info info;
        if (dladdr((void *)make_thread_key, &info) && info.dli_fname)
            dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    }
}

/* Takes the GIL; a host thread without a thread state gets one that is kept. */
static PyGILState_STATE py_enter(Instance *s)
{
    if (PyGILState_GetThisThreadState() == NULL) {
        PyGILState_Ensure();                      /* a new thread state, counter 1 */
        PyThreadState *tstate = PyEval_SaveThread(); /* kept at 1: Release never deletes it */
        pthread_once(&g_thread_once, make_thread_key);
        if (g_thread_key_ok)
            pthread_setspecific(g_thread_key, tstate);
    }
    PyGILState_STATE g = PyGILState_Ensure();
    if (s)
        s->in_python++;
    return g;
}

static void py_leave(Instance *s, PyGILState_STATE g)
{
    if (s)
        s->in_python--;
    PyGILState_Release(g);
    if (s && !s->in_python)
        deliver(s);
}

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
static int mask3(Instance *s, Fn fn)
{
    (void)s;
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
    int mask = s->fmi3 ? mask3(s, fn) : CALLS[fn].mask;
    if (s->fmi3 && !s->me && (fn == F_EnterEventMode || fn == F_NewDiscreteStates)) {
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

#include "tmr_fmi2_kernel.c" /* a block's step in C: attach_kernel, kernel_get, ... */

#include "tmr_fmi2_slave.c" /* slave */


#include "tmr_fmi2_values.c" /* values */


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

/* ------------------------------------------------------------------ FMI: values */
/* The Real values of a block stepped by its C kernel (after initialization; a set only of
 * inputs, in StepComplete): 1 where it served them (tmr_fmi2_kernel.c).  The eight functions
 * below pass their `value` of any type: these are called for Real values only. */
static int kernel_values_get(Instance *s, const fmi2ValueReference vr[], size_t nvr,
                             void *value)
{
    if (s->me && !s->me_fresh && s->state & S_ME) { /* Model Exchange: the outputs of now */
        s->kernel->outputs(s->kernel);
        s->me_fresh = 1;
    }
    return kernel_get(s->kernel, vr, nvr, value);
}

static int kernel_values_set(Instance *s, const fmi2ValueReference vr[], size_t nvr,
                             const void *value)
{
    int settable = s->state == S_STEP_COMPLETE || (s->me && s->state & S_ME);
    if (!settable || !kernel_set(s->kernel, vr, nvr, value))
        return 0;
    s->me_fresh = 0;
    return 1;
}

/* The eight get/set functions: a shell (state, nvr, pointers), then get_values or set_values
 * with the GIL held. */
#define VALUE_FUNCTION(name, fn, kind, ctype, direction)                                     \
    static fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,      \
                           ctype value[])                                                  \
    {                                                                                      \
        Instance *s = c;                                                                   \
        if (!allowed(s, fn))                                                               \
            return fmi2Error;                                                              \
        if (nvr == 0)                                                                      \
            return fmi2OK;                                                                 \
        if (!nvr_ok(s, fn, nvr) || !nonnull(s, fn, vr, "vr[]") ||                          \
            !nonnull(s, fn, value, "value[]"))                                             \
            return fmi2Error;                                                              \
        if (kind == K_REAL && s->kernel && kernel_values_##direction(s, vr, nvr, value))   \
            return fmi2OK; /* served by the C kernel, with no Python */                    \
        PyGILState_STATE g = py_enter(s);                                                  \
        fmi2Status status = direction##_values(s, fn, kind, vr, nvr, value);               \
        py_leave(s, g);                                                                    \
        return status;                                                                     \
    }

VALUE_FUNCTION(GetReal, F_GetReal, K_REAL, fmi2Real, get)
VALUE_FUNCTION(GetInteger, F_GetInteger, K_INTEGER, fmi2Integer, get)
VALUE_FUNCTION(GetBoolean, F_GetBoolean, K_BOOLEAN, fmi2Boolean, get)
VALUE_FUNCTION(GetString, F_GetString, K_STRING, fmi2String, get)
VALUE_FUNCTION(SetReal, F_SetReal, K_REAL, const fmi2Real, set)
VALUE_FUNCTION(SetInteger, F_SetInteger, K_INTEGER, const fmi2Integer, set)
VALUE_FUNCTION(SetBoolean, F_SetBoolean, K_BOOLEAN, const fmi2Boolean, set)
VALUE_FUNCTION(SetString, F_SetString, K_STRING, const fmi2String, set)

#include "tmr_fmi2_me.c" /* Model Exchange: event and continuous-time modes, states, derivatives */

#include "tmr_fmi2_states.c" /* FMU states */


#include "tmr_fmi2_cs.c" /* Co-Simulation */


#include "tmr_fmi3_core.c" /* the FMI 3.0 entries of the table: Instantiate3, Log, Count3, ... */

/* ------------------------------------------------------------------ the table */
#define TMR_ENTRY(name, ret, params, args) .name = name,
static const TmrCore CORE = {
    .abi = TMR_CORE_ABI,
    .version = RUNTIME_NAME,
    .Instantiate = Instantiate,
    .FreeInstance = FreeInstance,
    .Instantiate3 = Instantiate3,
    .Log = Log,
    .Count3 = Count3,
    .EvaluateDiscreteStates3 = EvaluateDiscreteStates3,
    TMR_FORWARDED(TMR_ENTRY)
};
#undef TMR_ENTRY

FMI2_EXPORT const TmrCore *tmr_fmi2_core(void) { return &CORE; }
