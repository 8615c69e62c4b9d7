/* The interface between tmr-fmi2's libraries (tmr-fmi3's shim uses it too).
 *
 * The host loads the shim (binaries/linux64/<modelIdentifier>.so, tmr_fmi2_shim.c), which
 * refers to no Python symbol.  At the first fmi2Instantiate the shim makes sure the process has
 * a usable CPython (the host's own, or one it finds and starts), then loads the core
 * (binaries/linux64/tmr_fmi2_core.so, tmr_fmi2.c, built on CPython's stable ABI) and forwards
 * every FMI call to the table below.  The core's functions have the FMI 2.0 signatures; an FMI
 * 3.0 FMU's shim (tmr_fmi3_shim.c, binaries/x86_64-linux/<modelIdentifier>.so) makes its
 * instances with Instantiate3 and translates each FMI 3.0 call into these. */
#ifndef TMR_CORE_API_H
#define TMR_CORE_API_H

#include "fmi2_abi.h"
#include "fmi3_abi.h"

/* bumped whenever the table below changes */
#define TMR_CORE_ABI 5
#define TMR_CORE_ENTRY "tmr_fmi2_core"
#define TMR_CORE_FILE "tmr_fmi2_core.so"

/* X(name, return type, parameter list, argument list) for every function the shim forwards:
 * all FMI 2.0 Co-Simulation and Model Exchange functions but fmi2GetTypesPlatform,
 * fmi2GetVersion (the shim answers those), fmi2Instantiate (it has no component yet) and
 * fmi2FreeInstance (it returns nothing); those two are listed separately. */
#define TMR_FORWARDED(X)                                                                      \
    X(SetDebugLogging, fmi2Status,                                                         \
      (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (c, on, n, cat)) \
    X(SetupExperiment, fmi2Status,                                                         \
      (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,          \
       fmi2Real t1),                                                                         \
      (c, td, tol, t0, sd, t1))                                                              \
    X(EnterInitializationMode, fmi2Status, (fmi2Component c), (c))                         \
    X(ExitInitializationMode, fmi2Status, (fmi2Component c), (c))                          \
    X(Terminate, fmi2Status, (fmi2Component c), (c))                                       \
    X(Reset, fmi2Status, (fmi2Component c), (c))                                           \
    X(GetReal, fmi2Status,                                                                 \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v)) \
    X(GetInteger, fmi2Status,                                                              \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),          \
      (c, vr, n, v))                                                                         \
    X(GetBoolean, fmi2Status,                                                              \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),          \
      (c, vr, n, v))                                                                         \
    X(GetString, fmi2Status,                                                               \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),           \
      (c, vr, n, v))                                                                         \
    X(SetReal, fmi2Status,                                                                 \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),       \
      (c, vr, n, v))                                                                         \
    X(SetInteger, fmi2Status,                                                              \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),    \
      (c, vr, n, v))                                                                         \
    X(SetBoolean, fmi2Status,                                                              \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),    \
      (c, vr, n, v))                                                                         \
    X(SetString, fmi2Status,                                                               \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),     \
      (c, vr, n, v))                                                                         \
    X(GetFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate *s), (c, s))                 \
    X(SetFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate s), (c, s))                  \
    X(FreeFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate *s), (c, s))                \
    X(SerializedFMUstateSize, fmi2Status, (fmi2Component c, fmi2FMUstate s, size_t *n),    \
      (c, s, n))                                                                             \
    X(SerializeFMUstate, fmi2Status,                                                       \
      (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n))              \
    X(DeSerializeFMUstate, fmi2Status,                                                     \
      (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s))       \
    X(GetDirectionalDerivative, fmi2Status,                                                \
      (fmi2Component c, const fmi2ValueReference u[], size_t nu,                            \
       const fmi2ValueReference k[], size_t nk, const fmi2Real dk[], fmi2Real du[]),         \
      (c, u, nu, k, nk, dk, du))                                                             \
    X(SetRealInputDerivatives, fmi2Status,                                                 \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],     \
       const fmi2Real v[]),                                                                  \
      (c, vr, n, o, v))                                                                      \
    X(GetRealOutputDerivatives, fmi2Status,                                                \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],     \
       fmi2Real v[]),                                                                        \
      (c, vr, n, o, v))                                                                      \
    X(DoStep, fmi2Status, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean ns),        \
      (c, t, h, ns))                                                                         \
    X(CancelStep, fmi2Status, (fmi2Component c), (c))                                      \
    X(GetStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v),     \
      (c, k, v))                                                                             \
    X(GetRealStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v),   \
      (c, k, v))                                                                             \
    X(GetIntegerStatus, fmi2Status,                                                        \
      (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v))                 \
    X(GetBooleanStatus, fmi2Status,                                                        \
      (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v))                 \
    X(GetStringStatus, fmi2Status,                                                         \
      (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))                  \
    X(EnterEventMode, fmi2Status, (fmi2Component c), (c))                                  \
    X(NewDiscreteStates, fmi2Status, (fmi2Component c, fmi2EventInfo *e), (c, e))          \
    X(EnterContinuousTimeMode, fmi2Status, (fmi2Component c), (c))                         \
    X(CompletedIntegratorStep, fmi2Status,                                                 \
      (fmi2Component c, fmi2Boolean ns, fmi2Boolean *event, fmi2Boolean *terminate),        \
      (c, ns, event, terminate))                                                             \
    X(SetTime, fmi2Status, (fmi2Component c, fmi2Real t), (c, t))                          \
    X(SetContinuousStates, fmi2Status, (fmi2Component c, const fmi2Real x[], size_t n),    \
      (c, x, n))                                                                             \
    X(GetDerivatives, fmi2Status, (fmi2Component c, fmi2Real dx[], size_t n), (c, dx, n))  \
    X(GetEventIndicators, fmi2Status, (fmi2Component c, fmi2Real z[], size_t n), (c, z, n))\
    X(GetContinuousStates, fmi2Status, (fmi2Component c, fmi2Real x[], size_t n), (c, x, n))\
    X(GetNominalsOfContinuousStates, fmi2Status, (fmi2Component c, fmi2Real x[], size_t n),\
      (c, x, n))

typedef fmi2Component (*tmr_instantiate_fn)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                            const fmi2CallbackFunctions *, fmi2Boolean,
                                            fmi2Boolean);

/* fmi3InstantiateCoSimulation's arguments but eventModeUsed and earlyReturnAllowed (the shim
 * answers those): the instance of an FMI 3.0 FMU, whose messages go to logMessage and whose
 * slave may ask intermediateUpdate for the required variables inside a step; the last
 * argument is 1 for fmi3InstantiateModelExchange (intermediateUpdate NULL, no variables) */
typedef fmi2Component (*tmr_instantiate3_fn)(fmi3String, fmi3String, fmi3String, fmi3Boolean,
                                             fmi3Boolean, fmi3InstanceEnvironment,
                                             fmi3LogMessageCallback,
                                             fmi3IntermediateUpdateCallback,
                                             const fmi3ValueReference[], size_t, int);

#define TMR_POINTER(name, ret, params, args) ret(*name) params;
typedef struct {
    int abi;             /* TMR_CORE_ABI */
    const char *version; /* "tmr-fmi2 x.y" */
    tmr_instantiate_fn Instantiate;
    void (*FreeInstance)(fmi2Component);
    tmr_instantiate3_fn Instantiate3;
    /* a message of the given status to the instance's logger (the FMI 3.0 shim's refusals) */
    void (*Log)(fmi2Component, int status, const char *text);
    /* FMI 3.0 Model Exchange's own calls (tmr_fmi3_core.c): fmi3GetNumberOfContinuousStates
     * (indicators 0) and fmi3GetNumberOfEventIndicators (1), fmi3EvaluateDiscreteStates */
    fmi2Status (*Count3)(fmi2Component, int indicators, size_t *n);
    fmi2Status (*EvaluateDiscreteStates3)(fmi2Component);
    TMR_FORWARDED(TMR_POINTER)
} TmrCore;
#undef TMR_POINTER

/* the core's one exported symbol */
typedef const TmrCore *(*tmr_core_entry_fn)(void);

#endif
