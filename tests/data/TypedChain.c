/* A test FMU with a port of every scalar type (tests only), FMI 2.0 (-DFMI_VERSION=2) or 3.0
 * (-DFMI_VERSION=3).  Its modelName (Tests.TypedChain) is not its identifier.  Each step of h:
 *   steps += 1;   count = n_in + steps                 (Integer / Int32)
 *   y = gain * u                                        (Real / Float64, direct feedthrough)
 *   flag = b_in XOR (count is odd)                      (Boolean)
 *   label = s_in + ":" + count                          (String)
 *   big = big_in + 1, small = (uint8)(count)            (FMI 3.0: Int64, UInt8)
 *   f32 = (float) y                                     (FMI 3.0: Float32)
 * and where t_end > 0 the step that reaches t_end ends the simulation (FMI 2.0: fmi2Discard
 * with fmi2Terminated set and fmi2LastSuccessfulTime = t_end; FMI 3.0: terminateSimulation).
 * The outputs are also computed in Initialization Mode (steps = 0).  Value references:
 * u 1, y 2, n_in 3, count 4, b_in 5, flag 6, s_in 7, label 8, t_end 9, gain 10, big_in 11,
 * big 12, small 13, f32 14. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FMI_VERSION == 3
#include "fmi3_abi.h"
#define EXPORT FMI3_EXPORT
typedef fmi3Status Status;
#define OK fmi3OK
#define DISCARD fmi3Discard
#define ERROR fmi3Error
#else
#include "fmi2_abi.h"
#define EXPORT FMI2_EXPORT
typedef fmi2Status Status;
#define OK fmi2OK
#define DISCARD fmi2Discard
#define ERROR fmi2Error
#endif

typedef struct {
    double u, y, t_end, time;
    int32_t n_in, count, gain, steps;
    int b_in, flag, terminated;
    char s_in[64], label[96];
    int64_t big_in, big;
} Model;

static void outputs(Model *m)
{
    m->count = m->n_in + m->steps;
    m->y = m->gain * m->u;
    m->flag = (m->b_in != 0) ^ (m->count & 1);
    snprintf(m->label, sizeof m->label, "%s:%d", m->s_in, (int)m->count);
    m->big = m->big_in + 1;
}

static Model *create(void)
{
    Model *m = calloc(1, sizeof *m);
    if (m) {
        m->gain = 2;
        strcpy(m->s_in, "start");
        outputs(m);
    }
    return m;
}

static Status step(Model *m, double t, double h, int *ended)
{
    *ended = 0;
    if (m->terminated)
        return ERROR;
    m->time = t + h;
    m->steps++;
    outputs(m);
    if (m->t_end > 0 && m->time >= m->t_end - 1e-9 * (1 + fabs(m->t_end))) {
        m->terminated = *ended = 1;
        m->time = m->t_end;
    }
    return OK;
}

static Status get_double(Model *m, unsigned vr, double *v)
{
    switch (vr) {
    case 1: *v = m->u; return OK;
    case 2: *v = m->y; return OK;
    case 9: *v = m->t_end; return OK;
    case 14: *v = (float)m->y; return OK;
    default: return ERROR;
    }
}

static Status set_double(Model *m, unsigned vr, double v)
{
    switch (vr) {
    case 1: m->u = v; break;
    case 9: m->t_end = v; break;
    default: return ERROR;
    }
    outputs(m);
    return OK;
}

static Status get_int(Model *m, unsigned vr, long long *v)
{
    switch (vr) {
    case 3: *v = m->n_in; return OK;
    case 4: *v = m->count; return OK;
    case 10: *v = m->gain; return OK;
    case 11: *v = m->big_in; return OK;
    case 12: *v = m->big; return OK;
    case 13: *v = (uint8_t)m->count; return OK;
    default: return ERROR;
    }
}

static Status set_int(Model *m, unsigned vr, long long v)
{
    switch (vr) {
    case 3: m->n_in = (int32_t)v; break;
    case 10: m->gain = (int32_t)v; break;
    case 11: m->big_in = v; break;
    default: return ERROR;
    }
    outputs(m);
    return OK;
}

static Status get_bool(Model *m, unsigned vr, int *v)
{
    if (vr == 5) *v = m->b_in;
    else if (vr == 6) *v = m->flag;
    else return ERROR;
    return OK;
}

static Status set_bool(Model *m, unsigned vr, int v)
{
    if (vr != 5)
        return ERROR;
    m->b_in = v != 0;
    outputs(m);
    return OK;
}

static Status get_string(Model *m, unsigned vr, const char **v)
{
    if (vr == 7) *v = m->s_in;
    else if (vr == 8) *v = m->label;
    else return ERROR;
    return OK;
}

static Status set_string(Model *m, unsigned vr, const char *v)
{
    if (vr != 7 || !v)
        return ERROR;
    snprintf(m->s_in, sizeof m->s_in, "%s", v);
    outputs(m);
    return OK;
}

#define EACH(call) \
    for (size_t i = 0; i < nvr; i++) { Status s_ = call; if (s_ != OK) return s_; } \
    return OK

#if FMI_VERSION == 3
/* ------------------------------------------------------------------------ FMI 3.0 */
EXPORT const char *fmi3GetVersion(void) { return TMR_FMI3_VERSION; }
EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n,
                                      const fmi3String cat[])
{ (void)c; (void)on; (void)n; (void)cat; return fmi3OK; }
EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String a, fmi3String b, fmi3String c,
    fmi3Boolean d, fmi3Boolean e, fmi3InstanceEnvironment f, fmi3LogMessageCallback g)
{ (void)a; (void)b; (void)c; (void)d; (void)e; (void)f; (void)g; return NULL; }
EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token,
    fmi3String resources, fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean event_mode,
    fmi3Boolean early, const fmi3ValueReference req[], size_t n_req,
    fmi3InstanceEnvironment env, fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback iu)
{
    (void)name; (void)token; (void)resources; (void)visible; (void)logging; (void)early;
    (void)req; (void)n_req; (void)env; (void)log; (void)iu;
    return event_mode ? NULL : create();
}
EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String a, fmi3String b, fmi3String c,
    fmi3Boolean d, fmi3Boolean e, fmi3InstanceEnvironment f, fmi3LogMessageCallback g,
    fmi3ClockUpdateCallback h, fmi3LockPreemptionCallback i, fmi3UnlockPreemptionCallback j)
{ (void)a; (void)b; (void)c; (void)d; (void)e; (void)f; (void)g; (void)h; (void)i; (void)j;
  return NULL; }
EXPORT void fmi3FreeInstance(fmi3Instance c) { free(c); }
EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean td, fmi3Float64 tol,
    fmi3Float64 t0, fmi3Boolean sd, fmi3Float64 t1)
{ (void)td; (void)tol; (void)sd; (void)t1; ((Model *)c)->time = t0; return fmi3OK; }
EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { (void)c; return fmi3OK; }
EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance c) { (void)c; return fmi3Error; }
EXPORT fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
EXPORT fmi3Status fmi3Reset(fmi3Instance c)
{ Model *m = create(); if (!m) return fmi3Error; *(Model *)c = *m; free(m); return fmi3OK; }

/* each value reference's FMI 3.0 type, and each getter's and setter's */
enum { T_NONE, T_F64, T_F32, T_I32, T_I64, T_U8, T_BOOL, T_STR };
static const int VR_TYPE[] = {T_NONE, T_F64, T_F64, T_I32, T_I32, T_BOOL, T_BOOL, T_STR,
                              T_STR, T_F64, T_I32, T_I64, T_I64, T_U8, T_F32};
static int vr_is(unsigned vr, int tag)
{ return vr < sizeof VR_TYPE / sizeof *VR_TYPE && VR_TYPE[vr] == tag; }
#define TAG_Float32 T_F32
#define TAG_Float64 T_F64
#define TAG_Int8 T_NONE
#define TAG_UInt8 T_U8
#define TAG_Int16 T_NONE
#define TAG_UInt16 T_NONE
#define TAG_Int32 T_I32
#define TAG_UInt32 T_NONE
#define TAG_Int64 T_I64
#define TAG_UInt64 T_NONE
#define TAG_Boolean T_BOOL

static Status get_tagged(Model *m, unsigned vr, int tag, double *d, long long *x)
{
    int b = 0;
    Status s = tag == T_F64 || tag == T_F32 ? get_double(m, vr, d)
             : tag == T_BOOL ? get_bool(m, vr, &b) : get_int(m, vr, x);
    if (tag == T_BOOL)
        *x = b;
    return s;
}

#define GETSET(T, C) \
EXPORT fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                             C v[], size_t nv) \
{ \
    (void)nv; \
    for (size_t i = 0; i < nvr; i++) { \
        double d = 0; long long x = 0; \
        if (!vr_is(vr[i], TAG_##T) || get_tagged(c, vr[i], TAG_##T, &d, &x) != OK) \
            return fmi3Error; \
        v[i] = TAG_##T == T_F64 || TAG_##T == T_F32 ? (C)d : (C)x; \
    } \
    return fmi3OK; \
} \
EXPORT fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                             const C v[], size_t nv) \
{ \
    (void)nv; \
    for (size_t i = 0; i < nvr; i++) { \
        Status s = !vr_is(vr[i], TAG_##T) ? ERROR \
                 : TAG_##T == T_F64 ? set_double(c, vr[i], (double)v[i]) \
                 : TAG_##T == T_BOOL ? set_bool(c, vr[i], v[i] != 0) \
                 : set_int(c, vr[i], (long long)v[i]); \
        if (s != OK) \
            return fmi3Error; \
    } \
    return fmi3OK; \
}
FMI3_NUMERIC_TYPES(GETSET)

EXPORT fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3String v[], size_t nv)
{ (void)nv; Model *m = c; EACH(get_string(m, vr[i], &v[i])); }
EXPORT fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3String v[], size_t nv)
{ (void)nv; Model *m = c; EACH(set_string(m, vr[i], v[i])); }

#define NO(name, ...) EXPORT fmi3Status name(fmi3Instance c, __VA_ARGS__) \
    { (void)c; return fmi3Error; }
#define NO0(name) EXPORT fmi3Status name(fmi3Instance c) { (void)c; return fmi3Error; }
NO(fmi3GetBinary, const fmi3ValueReference vr[], size_t nvr, size_t sz[], fmi3Binary v[],
   size_t nv)
NO(fmi3SetBinary, const fmi3ValueReference vr[], size_t nvr, const size_t sz[],
   const fmi3Binary v[], size_t nv)
NO(fmi3GetClock, const fmi3ValueReference vr[], size_t nvr, fmi3Clock v[])
NO(fmi3SetClock, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock v[])
NO(fmi3GetNumberOfVariableDependencies, fmi3ValueReference vr, size_t *n)
NO(fmi3GetVariableDependencies, fmi3ValueReference d, size_t e[], fmi3ValueReference i[],
   size_t ei[], fmi3DependencyKind k[], size_t n)
NO(fmi3GetFMUState, fmi3FMUState *s)
NO(fmi3SetFMUState, fmi3FMUState s)
NO(fmi3FreeFMUState, fmi3FMUState *s)
NO(fmi3SerializedFMUStateSize, fmi3FMUState s, size_t *n)
NO(fmi3SerializeFMUState, fmi3FMUState s, fmi3Byte b[], size_t n)
NO(fmi3DeserializeFMUState, const fmi3Byte b[], size_t n, fmi3FMUState *s)
NO(fmi3GetDirectionalDerivative, const fmi3ValueReference u[], size_t nu,
   const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns, fmi3Float64 o[],
   size_t no)
NO(fmi3GetAdjointDerivative, const fmi3ValueReference u[], size_t nu,
   const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns, fmi3Float64 o[],
   size_t no)
NO0(fmi3EnterConfigurationMode)
NO0(fmi3ExitConfigurationMode)
NO(fmi3GetIntervalDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 iv[],
   fmi3IntervalQualifier q[])
NO(fmi3GetIntervalFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c1[],
   fmi3UInt64 r[], fmi3IntervalQualifier q[])
NO(fmi3GetShiftDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[])
NO(fmi3GetShiftFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c1[],
   fmi3UInt64 r[])
NO(fmi3SetIntervalDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 iv[])
NO(fmi3SetIntervalFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c1[],
   const fmi3UInt64 r[])
NO(fmi3SetShiftDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[])
NO(fmi3SetShiftFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c1[],
   const fmi3UInt64 r[])
NO0(fmi3EvaluateDiscreteStates)
NO(fmi3UpdateDiscreteStates, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *d, fmi3Boolean *e,
   fmi3Boolean *f, fmi3Float64 *g)
NO0(fmi3EnterContinuousTimeMode)
NO(fmi3CompletedIntegratorStep, fmi3Boolean a, fmi3Boolean *b, fmi3Boolean *d)
NO(fmi3SetTime, fmi3Float64 t)
NO(fmi3SetContinuousStates, const fmi3Float64 x[], size_t n)
NO(fmi3GetContinuousStateDerivatives, fmi3Float64 x[], size_t n)
NO(fmi3GetEventIndicators, fmi3Float64 x[], size_t n)
NO(fmi3GetContinuousStates, fmi3Float64 x[], size_t n)
NO(fmi3GetNominalsOfContinuousStates, fmi3Float64 x[], size_t n)
NO(fmi3GetNumberOfEventIndicators, size_t *n)
NO(fmi3GetNumberOfContinuousStates, size_t *n)
NO0(fmi3EnterStepMode)
NO(fmi3GetOutputDerivatives, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 o[],
   fmi3Float64 v[], size_t nv)
NO(fmi3ActivateModelPartition, fmi3ValueReference c1, fmi3Float64 t)

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set,
                             fmi3Boolean *event, fmi3Boolean *terminate, fmi3Boolean *early,
                             fmi3Float64 *last)
{
    (void)no_set;
    int ended;
    Model *m = c;
    Status s = step(m, t, h, &ended);
    *event = false;
    *early = false;
    *terminate = ended != 0;
    *last = m->time;
    return s;
}
#else
/* ------------------------------------------------------------------------ FMI 2.0 */
EXPORT const char *fmi2GetTypesPlatform(void) { return TMR_FMI2_TYPES_PLATFORM; }
EXPORT const char *fmi2GetVersion(void) { return TMR_FMI2_VERSION; }
EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String location, const fmi2CallbackFunctions *f,
                                     fmi2Boolean visible, fmi2Boolean logging)
{
    (void)name; (void)guid; (void)location; (void)f; (void)visible; (void)logging;
    return type == fmi2CoSimulation ? create() : NULL;
}
EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String cat[])
{ (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol,
                                      fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{ (void)td; (void)tol; (void)sd; (void)t1; ((Model *)c)->time = t0; return fmi2OK; }
#define OK2(name) EXPORT fmi2Status name(fmi2Component c) { (void)c; return fmi2OK; }
#define NO2(name, ...) EXPORT fmi2Status name(fmi2Component c, __VA_ARGS__) \
    { (void)c; return fmi2Error; }
OK2(fmi2EnterInitializationMode)
OK2(fmi2ExitInitializationMode)
OK2(fmi2Terminate)
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{ Model *m = create(); if (!m) return fmi2Error; *(Model *)c = *m; free(m); return fmi2OK; }
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              fmi2Real v[])
{ Model *m = c; EACH(get_double(m, vr[i], &v[i])); }
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Real v[])
{ Model *m = c; EACH(set_double(m, vr[i], v[i])); }
static Status get_int32(Model *m, unsigned vr, fmi2Integer *v)
{ long long x = 0; Status s = vr > 10 ? ERROR : get_int(m, vr, &x); *v = (fmi2Integer)x; return s; }
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Integer v[])
{ Model *m = c; EACH(get_int32(m, vr[i], &v[i])); }
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer v[])
{ Model *m = c; EACH(vr[i] > 10 ? ERROR : set_int(m, vr[i], v[i])); }
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Boolean v[])
{ Model *m = c; EACH(get_bool(m, vr[i], &v[i])); }
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean v[])
{ Model *m = c; EACH(set_bool(m, vr[i], v[i])); }
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                fmi2String v[])
{ Model *m = c; EACH(get_string(m, vr[i], &v[i])); }
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                const fmi2String v[])
{ Model *m = c; EACH(set_string(m, vr[i], v[i])); }
NO2(fmi2GetFMUstate, fmi2FMUstate *s)
NO2(fmi2SetFMUstate, fmi2FMUstate s)
NO2(fmi2FreeFMUstate, fmi2FMUstate *s)
NO2(fmi2SerializedFMUstateSize, fmi2FMUstate s, size_t *n)
NO2(fmi2SerializeFMUstate, fmi2FMUstate s, fmi2Byte b[], size_t n)
NO2(fmi2DeSerializeFMUstate, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
NO2(fmi2GetDirectionalDerivative, const fmi2ValueReference u[], size_t nu,
    const fmi2ValueReference k[], size_t nk, const fmi2Real dv[], fmi2Real du[])
NO2(fmi2SetRealInputDerivatives, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
    const fmi2Real v[])
NO2(fmi2GetRealOutputDerivatives, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer o[], fmi2Real v[])
OK2(fmi2CancelStep)
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set)
{
    (void)no_set;
    int ended;
    Status s = step(c, t, h, &ended);
    return s == OK && ended ? DISCARD : s;
}
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v)
{ (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v)
{ if (s != fmi2LastSuccessfulTime) return fmi2Discard; *v = ((Model *)c)->time; return fmi2OK; }
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v)
{ (void)c; (void)s; (void)v; return fmi2Discard; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v)
{ if (s != fmi2Terminated) return fmi2Discard; *v = ((Model *)c)->terminated; return fmi2OK; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v)
{ (void)c; (void)s; (void)v; return fmi2Discard; }
#endif
