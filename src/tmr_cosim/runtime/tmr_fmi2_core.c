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
 * Rooms.  This file holds the instance, threads and the GIL, the values' shells and the table;
 *   the rest is in rooms it includes in place, one translation unit: the state machine
 *   (tmr_fmi2_calls.c), live instances, messages, Python calls and the call checks
 *   (tmr_fmi2_python_calls.c), kernels, the slave, values, the life cycle (tmr_fmi2_life.c),
 *   Model Exchange, FMU states, Co-Simulation and the FMI 3.0 entries.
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

#include "tmr_fmi2_calls.c" /* the state machine: states, functions, masks, names; the slave's methods */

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

#include "tmr_fmi2_python_calls.c" /* Python helpers, failures, the call checks (allowed) */

#include "tmr_fmi2_kernel.c" /* a block's step in C: attach_kernel, kernel_get, ... */

#include "tmr_fmi2_slave.c" /* slave */


#include "tmr_fmi2_values.c" /* values */


#include "tmr_fmi2_life.c" /* instantiation, initialization, termination, reset */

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
