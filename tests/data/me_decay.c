/* A small FMI 2.0 Model Exchange FMU of the tests' own (tests/test_model_exchange.py), written
 * from the standard: x' = -k x from x0, with a time event at t_event where x is set back to
 * x0, and a state event where x crosses `threshold` downward (the output `crossings` counts
 * them).  `mode` makes it misbehave on purpose: 1 its derivative is NaN from t_event on, 2 its
 * event iteration at t_event never settles, 3 it asks to terminate at t_event, 4 its derivative
 * is x^2 (from x0 = 1 the solution 1/(1 - t) blows up at t = 1: a solver must give up).
 * Value references: 0 x (state), 1 der(x), 2 k, 3 x0, 4 t_event, 5 threshold, 6 crossings
 * (Real output), 7 mode (Integer parameter), 8 u (Real input, added to the derivative). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal } fmi2Status;
typedef struct {
    fmi2Boolean newDiscreteStatesNeeded, terminateSimulation, nominalsOfContinuousStatesChanged,
        valuesOfContinuousStatesChanged, nextEventTimeDefined;
    fmi2Real nextEventTime;
} fmi2EventInfo;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status,
                                   fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *allocateMemory, *freeMemory, *stepFinished;
    fmi2ComponentEnvironment env;
} fmi2CallbackFunctions;

#ifndef EXPORT /* me_decay3.c makes these static */
#define EXPORT __attribute__((visibility("default")))
#endif

typedef struct {
    double t, x, k, x0, t_event, threshold, crossings, u;
    int mode, event_done, above;
    const fmi2CallbackFunctions *cb;
} M;

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, int type, fmi2String guid,
                                     fmi2String location, const fmi2CallbackFunctions *cb,
                                     fmi2Boolean visible, fmi2Boolean logging)
{
    (void)name; (void)guid; (void)location; (void)visible; (void)logging;
    if (type != 0)
        return NULL;
    M *m = calloc(1, sizeof *m);
    m->k = 1.0; m->x0 = 1.0; m->t_event = 0.5; m->threshold = 0.7;
    m->cb = cb;
    return m;
}
EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String cat[])
{ (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol,
                                      fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{ (void)td; (void)tol; (void)sd; (void)t1; ((M *)c)->t = t0; return fmi2OK; }
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{ M *m = c; m->x = m->x0; m->above = m->x > m->threshold; return fmi2OK; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

static double deriv(const M *m)
{
    if (m->mode == 1 && m->t >= m->t_event)
        return NAN;
    if (m->mode == 4)
        return m->x * m->x;
    return -m->k * m->x + m->u;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real v[])
{
    M *m = c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
        case 0: v[i] = m->x; break;
        case 1: v[i] = deriv(m); break;
        case 2: v[i] = m->k; break;
        case 3: v[i] = m->x0; break;
        case 4: v[i] = m->t_event; break;
        case 5: v[i] = m->threshold; break;
        case 6: v[i] = m->crossings; break;
        case 8: v[i] = m->u; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real v[])
{
    M *m = c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
        case 2: m->k = v[i]; break;
        case 3: m->x0 = v[i]; break;
        case 4: m->t_event = v[i]; break;
        case 5: m->threshold = v[i]; break;
        case 8: m->u = v[i]; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Integer v[])
{
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 7) return fmi2Error;
        v[i] = ((M *)c)->mode;
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Integer v[])
{
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 7) return fmi2Error;
        ((M *)c)->mode = v[i];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Boolean v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Boolean v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2String v[])
{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }

EXPORT fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e)
{
    M *m = c;
    memset(e, 0, sizeof *e);
    if (!m->event_done && m->t >= m->t_event - 1e-12) {
        if (m->mode == 2) { /* never settles */
            e->newDiscreteStatesNeeded = 1;
            return fmi2OK;
        }
        if (m->mode == 3) {
            e->terminateSimulation = 1;
            return fmi2OK;
        }
        m->x = m->x0;
        m->event_done = 1;
        e->valuesOfContinuousStatesChanged = 1;
    }
    if (m->above && m->x <= m->threshold) { /* the state event: x crossed downward */
        m->crossings += 1.0;
        m->above = 0;
    } else if (!m->above && m->x > m->threshold) {
        m->above = 1;
    }
    if (!m->event_done) {
        e->nextEventTimeDefined = 1;
        e->nextEventTime = m->t_event;
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean ns,
                                              fmi2Boolean *event, fmi2Boolean *terminate)
{ (void)c; (void)ns; *event = 0; *terminate = 0; return fmi2OK; }
EXPORT fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((M *)c)->t = t; return fmi2OK; }
EXPORT fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n)
{ if (n != 1) return fmi2Error; ((M *)c)->x = x[0]; return fmi2OK; }
EXPORT fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n)
{ if (n != 1) return fmi2Error; dx[0] = deriv(c); return fmi2OK; }
EXPORT fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n)
{
    M *m = c;
    if (n != 1) return fmi2Error;
    z[0] = m->x - m->threshold;
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n)
{ if (n != 1) return fmi2Error; x[0] = ((M *)c)->x; return fmi2OK; }
EXPORT fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n)
{ (void)c; if (n != 1) return fmi2Error; x[0] = 1.0; return fmi2OK; }

/* what fmpy binds of every FMI 2.0 FMU: not offered here */
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, void **s) { (void)c; (void)s; return fmi2Error; }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, void *s) { (void)c; (void)s; return fmi2Error; }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, void **s) { (void)c; (void)s; return fmi2Error; }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, void *s, size_t *n)
{ (void)c; (void)s; (void)n; return fmi2Error; }
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, void *s, char b[], size_t n)
{ (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const char b[], size_t n, void **s)
{ (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                               size_t nu, const fmi2ValueReference z[],
                                               size_t nz, const fmi2Real du[], fmi2Real dz[])
{ (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)du; (void)dz; return fmi2Error; }
