/* A user's own observer written in C against the FMI 2.0 interface (tests only): velocities by
 * finite differences of the measured pose, like tests/data/MyObserver.py, and no disturbance
 * estimate.  Value references: inputs x 0, y 1, theta 2, tau_l 3, tau_r 4; outputs v_hat 5,
 * omega_hat 6, rho3_hat 7, rho4_hat 8, iota_v 9, iota_omega 10.  Its model description declares
 * that no output depends on an input directly (dependencies=""), so it swaps into the paper's
 * loop under Gauss-Seidel with no declaration in the scenario.  -DSLEEP_AFTER=N: the step
 * after N steps never returns (and creates the file named by $COBSERVER_STARTING first);
 * -DEND_AFTER=N: the step after N steps ends the simulation
 * (fmi2Discard, fmi2Terminated true, fmi2LastSuccessfulTime its start); -DFAIL_AFTER=N: the
 * step after N steps fails (fmi2Error); -DSLEEP_IN_INIT: fmi2EnterInitializationMode never
 * returns (and creates the file named by $COBSERVER_STARTING first); -DSLOW_START=S:
 * fmi2Instantiate creates the file named by $COBSERVER_STARTING, then
 * takes S seconds (a start that is slow, not stuck); -DINF_AFTER=N: v_hat is infinite after
 * N steps (an observer that diverges). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2_abi.h"

/* The file named by $COBSERVER_STARTING created: a test waits for it, not for a time. */
static void mark(void)
{
    const char *marker = getenv("COBSERVER_STARTING");
    FILE *m = marker ? fopen(marker, "w") : NULL;
    if (m)
        fclose(m);
}

#define NV 11
typedef struct {
    double v[NV], prev[3];
    int have_prev;
    fmi2CallbackLogger logger;
    void *env;
} Obs;

FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
FMI2_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String location,
                                          const fmi2CallbackFunctions *f, fmi2Boolean visible,
                                          fmi2Boolean logging)
{
    (void)name; (void)guid; (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation)
        return NULL;
#ifdef SLOW_START
    mark();
    sleep(SLOW_START);
#endif
    Obs *o = calloc(1, sizeof *o);
    if (o && f) {
        o->logger = f->logger;
        o->env = f->componentEnvironment;
    }
    return o;
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }

#define OK_FN(name, ...) FMI2_EXPORT fmi2Status name(fmi2Component c, ##__VA_ARGS__) \
    { (void)c; return fmi2OK; }
#define NO_FN(name, ...) FMI2_EXPORT fmi2Status name(fmi2Component c, ##__VA_ARGS__) \
    { (void)c; return fmi2Error; }

FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String cat[])
{ (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }
FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol,
                                           fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{ (void)c; (void)td; (void)tol; (void)t0; (void)sd; (void)t1; return fmi2OK; }
#ifdef SLEEP_IN_INIT
FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    (void)c;
    mark();
    for (;;)
        sleep(1000);
}
#else
OK_FN(fmi2EnterInitializationMode)
#endif
OK_FN(fmi2ExitInitializationMode)
OK_FN(fmi2Terminate)
FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Obs *o = c;
    memset(o->v, 0, sizeof o->v);
    o->have_prev = 0;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real value[])
{
    Obs *o = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NV)
            return fmi2Error;
        value[i] = o->v[vr[i]];
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real value[])
{
    Obs *o = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 4)
            return fmi2Error; /* only the inputs are settable */
        o->v[vr[i]] = value[i];
    }
    return fmi2OK;
}

NO_FN(fmi2GetInteger, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
NO_FN(fmi2GetBoolean, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
NO_FN(fmi2GetString, const fmi2ValueReference vr[], size_t n, fmi2String v[])
NO_FN(fmi2SetInteger, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
NO_FN(fmi2SetBoolean, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
NO_FN(fmi2SetString, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
NO_FN(fmi2GetFMUstate, fmi2FMUstate *s)
NO_FN(fmi2SetFMUstate, fmi2FMUstate s)
NO_FN(fmi2FreeFMUstate, fmi2FMUstate *s)
NO_FN(fmi2SerializedFMUstateSize, fmi2FMUstate s, size_t *n)
NO_FN(fmi2SerializeFMUstate, fmi2FMUstate s, fmi2Byte b[], size_t n)
NO_FN(fmi2DeSerializeFMUstate, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
NO_FN(fmi2GetDirectionalDerivative, const fmi2ValueReference u[], size_t nu,
      const fmi2ValueReference k[], size_t nk, const fmi2Real dk[], fmi2Real du[])
NO_FN(fmi2SetRealInputDerivatives, const fmi2ValueReference vr[], size_t n,
      const fmi2Integer o[], const fmi2Real v[])
NO_FN(fmi2GetRealOutputDerivatives, const fmi2ValueReference vr[], size_t n,
      const fmi2Integer o[], fmi2Real v[])
NO_FN(fmi2CancelStep)
NO_FN(fmi2GetStatus, const fmi2StatusKind k, fmi2Status *v)
NO_FN(fmi2GetIntegerStatus, const fmi2StatusKind k, fmi2Integer *v)

#ifdef END_AFTER  /* the step after END_AFTER steps ends the simulation (fmi2Terminated) */
static double g_ended_at = -1.0;
FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k,
                                            fmi2Boolean *v)
{
    (void)c;
    if (k != fmi2Terminated || !v)
        return fmi2Discard;
    *v = g_ended_at >= 0.0;
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    (void)c;
    if (k != fmi2LastSuccessfulTime || !v || g_ended_at < 0.0)
        return fmi2Discard;
    *v = g_ended_at;
    return fmi2OK;
}
#else
NO_FN(fmi2GetRealStatus, const fmi2StatusKind k, fmi2Real *v)
NO_FN(fmi2GetBooleanStatus, const fmi2StatusKind k, fmi2Boolean *v)
#endif
NO_FN(fmi2GetStringStatus, const fmi2StatusKind k, fmi2String *v)

FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean ns)
{
    (void)t; (void)ns;
    Obs *o = c;
    if (!(h > 0.0))
        return fmi2Error;
#ifdef SLEEP_AFTER  /* a step that never returns (the master's watchdog tests) */
    static long steps;
    if (++steps > SLEEP_AFTER) {
        mark();
        for (;;)
            sleep(1000);
    }
#endif
#ifdef FAIL_AFTER
    static long stepped;
    if (stepped++ >= FAIL_AFTER)
        return fmi2Error;
#endif
#ifdef END_AFTER
    static long done;
    if (done++ >= END_AFTER) {
        g_ended_at = t;
        return fmi2Discard;
    }
#endif
    if (o->have_prev) {
        o->v[5] = hypot(o->v[0] - o->prev[0], o->v[1] - o->prev[1]) / h;
        o->v[6] = (o->v[2] - o->prev[2]) / h;
    }
    memcpy(o->prev, o->v, sizeof o->prev);
    o->have_prev = 1;
#ifdef INF_AFTER  /* an observer that diverges: v_hat infinite after N steps */
    static long until_inf;
    if (until_inf++ >= INF_AFTER)
        o->v[5] = INFINITY;
#endif
    return fmi2OK;
}
