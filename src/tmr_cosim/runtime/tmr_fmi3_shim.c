/* tmr-fmi3's shim: the library an FMI 3.0 host loads (binaries/x86_64-linux/<id>.so).
 *
 * tmr_fmi2_shim.c without its exports (the same start-up: find or start the process's CPython,
 * load the core tmr_fmi2_core.so beside this library), and every FMI 3.0 function, translated
 * into the core's (tmr_core_api.h, tmr_fmi3_core.c):
 *
 * - fmi3InstantiateCoSimulation makes an FMI 3.0 instance (its messages to logMessage, its
 *   slave able to ask intermediateUpdate for the required inputs inside a step); Scheduled
 *   Execution and Co-Simulation's Event Mode are refused (the model description declares
 *   neither), as is earlyReturn (never used: a step ends when it is done);
 * - fmi3InstantiateModelExchange and the Model Exchange functions are in tmr_fmi3_me.c
 *   (included below);
 * - fmi3EnterInitializationMode is fmi2SetupExperiment and fmi2EnterInitializationMode;
 *   fmi3ExitInitializationMode enters Step Mode;
 * - Float64, Int32, Boolean and String values are the core's Real, Integer, Boolean and
 *   String (fmi3Boolean, a C bool, converted per call); nValues must equal nValueReferences
 *   (the FMUs have no arrays); the other types have no variables, so a call with any value
 *   reference is refused, with the type named;
 * - fmi3DoStep is fmi2DoStep; it never asks for event handling, never ends the simulation and
 *   never returns early; lastSuccessfulTime is the step's end, or its start when discarded. */
#define TMR_SHIM_FMI3
#include "tmr_fmi2_shim.c"

#include <stdbool.h>

#define MAX_BOOLEANS ((size_t)1 << 24) /* as the core's MAX_NVR */

/* an error of this shim's own, to the instance's logger */
static fmi3Status refuse(fmi3Instance c, const char *fn, const char *why)
{
    if (c && g_core) {
        Text line = {0};
        text_add(&line, "%s: %s", fn, why);
        g_core->Log(c, fmi3Error, line.s ? line.s : fn);
        free(line.s);
    }
    return fmi3Error;
}

static void say(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *fn,
                const char *text)
{
    if (!log)
        return;
    Text line = {0};
    text_add(&line, "%s: %s", fn, text);
    log(env, fmi3Error, "logStatusError", line.s ? line.s : fn);
    free(line.s);
}

#define LIVE(c) ((c) && g_core)

/* The process's Python and the core, started where they are not yet (fn, the instantiating
 * function, names the failure said to log); 0 on failure. */
static int started(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *fn)
{
    Text msg = {0};
    pthread_mutex_lock(&g_lock);
    int ok = ensure_core(&msg);
    pthread_mutex_unlock(&g_lock);
    if (!ok)
        say(env, log, fn, msg.s ? msg.s : "tmr-fmi3 cannot start");
    free(msg.s);
    return ok;
}

FMI3_EXPORT const char *fmi3GetVersion(void) { return TMR_FMI3_VERSION; }

FMI3_EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn,
                                           size_t nCategories, const fmi3String categories[])
{
    return LIVE(c) ? (fmi3Status)g_core->SetDebugLogging(c, loggingOn, nCategories, categories)
                   : fmi3Error;
}

FMI3_EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)earlyReturnAllowed;
    static const char *fn = "fmi3InstantiateCoSimulation";
    if (eventModeUsed) {
        say(instanceEnvironment, logMessage, fn, "this FMU has no Event Mode (its model "
            "description says hasEventMode=\"false\"): instantiate it with eventModeUsed = "
            "false");
        return NULL;
    }
    if (!started(instanceEnvironment, logMessage, fn))
        return NULL;
    return g_core->Instantiate3(instanceName, instantiationToken, resourcePath, visible,
                                loggingOn, instanceEnvironment, logMessage, intermediateUpdate,
                                requiredIntermediateVariables, nRequiredIntermediateVariables,
                                0);
}

FMI3_EXPORT fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible;
    (void)loggingOn, (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    say(instanceEnvironment, logMessage, "fmi3InstantiateScheduledExecution",
        "this FMU supports Co-Simulation and Model Exchange only");
    return NULL;
}

FMI3_EXPORT void fmi3FreeInstance(fmi3Instance c)
{
    if (LIVE(c))
        g_core->FreeInstance(c);
}

FMI3_EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                                   fmi3Float64 tolerance, fmi3Float64 startTime,
                                                   fmi3Boolean stopTimeDefined,
                                                   fmi3Float64 stopTime)
{
    if (!LIVE(c))
        return fmi3Error;
    int rc = g_core->SetupExperiment(c, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                     stopTime);
    return rc > fmi2Warning ? (fmi3Status)rc : (fmi3Status)g_core->EnterInitializationMode(c);
}

#define SIMPLE(name, core)                                                                  \
    FMI3_EXPORT fmi3Status name(fmi3Instance c)                                             \
    {                                                                                       \
        return LIVE(c) ? (fmi3Status)g_core->core(c) : fmi3Error;                          \
    }
SIMPLE(fmi3ExitInitializationMode, ExitInitializationMode)
SIMPLE(fmi3Terminate, Terminate)
SIMPLE(fmi3Reset, Reset)

/* nValues must be nValueReferences: no variable of these FMUs is an array */
static int scalars(fmi3Instance c, const char *fn, size_t nvr, size_t nValues)
{
    if (nvr == nValues)
        return 1;
    Text why = {0};
    text_add(&why, "nValues = %zu differs from nValueReferences = %zu (this FMU has no array "
             "variables)", nValues, nvr);
    refuse(c, fn, why.s ? why.s : "nValues");
    free(why.s);
    return 0;
}

#define SCALAR_GETSET(Type, ctype, Core)                                                   \
    FMI3_EXPORT fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[],     \
                                         size_t nvr, ctype values[], size_t nValues)        \
    {                                                                                       \
        if (!LIVE(c) || !scalars(c, "fmi3Get" #Type, nvr, nValues))                         \
            return fmi3Error;                                                               \
        return (fmi3Status)g_core->Get##Core(c, vr, nvr, values);                           \
    }                                                                                       \
    FMI3_EXPORT fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[],     \
                                         size_t nvr, const ctype values[], size_t nValues)  \
    {                                                                                       \
        if (!LIVE(c) || !scalars(c, "fmi3Set" #Type, nvr, nValues))                         \
            return fmi3Error;                                                               \
        return (fmi3Status)g_core->Set##Core(c, vr, nvr, values);                           \
    }
SCALAR_GETSET(Float64, fmi3Float64, Real)
SCALAR_GETSET(Int32, fmi3Int32, Integer)
SCALAR_GETSET(String, fmi3String, String)
#undef SCALAR_GETSET

/* fmi3Boolean is a C bool, fmi2Boolean an int: converted through a buffer of the call's size */
FMI3_EXPORT fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Boolean values[], size_t nValues)
{
    if (!LIVE(c) || !scalars(c, "fmi3GetBoolean", nvr, nValues))
        return fmi3Error;
    if (nvr == 0 || !values)
        return (fmi3Status)g_core->GetBoolean(c, vr, nvr, NULL);
    fmi2Boolean *buf = nvr <= MAX_BOOLEANS ? calloc(nvr, sizeof *buf) : NULL;
    if (!buf)
        return refuse(c, "fmi3GetBoolean", "too many value references for one call");
    int rc = g_core->GetBoolean(c, vr, nvr, buf);
    if (rc <= fmi2Warning)
        for (size_t i = 0; i < nvr; i++)
            values[i] = buf[i] != 0;
    free(buf);
    return (fmi3Status)rc;
}

FMI3_EXPORT fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Boolean values[], size_t nValues)
{
    if (!LIVE(c) || !scalars(c, "fmi3SetBoolean", nvr, nValues))
        return fmi3Error;
    if (nvr == 0 || !values)
        return (fmi3Status)g_core->SetBoolean(c, vr, nvr, NULL);
    fmi2Boolean *buf = nvr <= MAX_BOOLEANS ? calloc(nvr, sizeof *buf) : NULL;
    if (!buf)
        return refuse(c, "fmi3SetBoolean", "too many value references for one call");
    for (size_t i = 0; i < nvr; i++)
        buf[i] = values[i] ? fmi2True : fmi2False;
    int rc = g_core->SetBoolean(c, vr, nvr, buf);
    free(buf);
    return (fmi3Status)rc;
}

/* the types these FMUs have no variables of: any value reference is unknown */
static fmi3Status no_such_type(fmi3Instance c, const char *fn, const char *type, size_t nvr)
{
    if (!LIVE(c))
        return fmi3Error;
    if (nvr == 0)
        return fmi3OK;
    Text why = {0};
    text_add(&why, "this FMU has no variables of type %s", type);
    refuse(c, fn, why.s ? why.s : type);
    free(why.s);
    return fmi3Error;
}

#define NO_TYPE(Type, ctype)                                                               \
    FMI3_EXPORT fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[],     \
                                         size_t nvr, ctype values[], size_t nValues)        \
    {                                                                                       \
        (void)vr, (void)values, (void)nValues;                                              \
        return no_such_type(c, "fmi3Get" #Type, #Type, nvr);                                \
    }                                                                                       \
    FMI3_EXPORT fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[],     \
                                         size_t nvr, const ctype values[], size_t nValues)  \
    {                                                                                       \
        (void)vr, (void)values, (void)nValues;                                              \
        return no_such_type(c, "fmi3Set" #Type, #Type, nvr);                                \
    }
NO_TYPE(Float32, fmi3Float32)
NO_TYPE(Int8, fmi3Int8)
NO_TYPE(UInt8, fmi3UInt8)
NO_TYPE(Int16, fmi3Int16)
NO_TYPE(UInt16, fmi3UInt16)
NO_TYPE(UInt32, fmi3UInt32)
NO_TYPE(Int64, fmi3Int64)
NO_TYPE(UInt64, fmi3UInt64)
#undef NO_TYPE

FMI3_EXPORT fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                     size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)vr, (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(c, "fmi3GetBinary", "Binary", nvr);
}

FMI3_EXPORT fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                     const size_t valueSizes[], const fmi3Binary values[],
                                     size_t nValues)
{
    (void)vr, (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(c, "fmi3SetBinary", "Binary", nvr);
}

FMI3_EXPORT fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    fmi3Clock values[])
{
    (void)vr, (void)values;
    return no_such_type(c, "fmi3GetClock", "Clock", nvr);
}

FMI3_EXPORT fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Clock values[])
{
    (void)vr, (void)values;
    return no_such_type(c, "fmi3SetClock", "Clock", nvr);
}

/* ------------------------------------------------------------------ FMU states */
FMI3_EXPORT fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    return LIVE(c) ? (fmi3Status)g_core->GetFMUstate(c, FMUState) : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState)
{
    return LIVE(c) ? (fmi3Status)g_core->SetFMUstate(c, FMUState) : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    return LIVE(c) ? (fmi3Status)g_core->FreeFMUstate(c, FMUState) : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState,
                                                  size_t *size)
{
    return LIVE(c) ? (fmi3Status)g_core->SerializedFMUstateSize(c, FMUState, size) : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState,
                                             fmi3Byte serializedState[], size_t size)
{
    return LIVE(c) ? (fmi3Status)g_core->SerializeFMUstate(c, FMUState, (fmi2Byte *)serializedState,
                                                          size)
                   : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[],
                                               size_t size, fmi3FMUState *FMUState)
{
    return LIVE(c) ? (fmi3Status)g_core->DeSerializeFMUstate(
                         c, (const fmi2Byte *)serializedState, size, FMUState)
                   : fmi3Error;
}

/* ------------------------------------------------------------------ derivatives */
FMI3_EXPORT fmi3Status fmi3GetDirectionalDerivative(
    fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    if (!LIVE(c) || !scalars(c, "fmi3GetDirectionalDerivative", nKnowns, nSeed) ||
        !scalars(c, "fmi3GetDirectionalDerivative", nUnknowns, nSensitivity))
        return fmi3Error;
    return (fmi3Status)g_core->GetDirectionalDerivative(c, unknowns, nUnknowns, knowns, nKnowns,
                                                        seed, sensitivity);
}

FMI3_EXPORT fmi3Status fmi3GetAdjointDerivative(
    fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns,
    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return refuse(c, "fmi3GetAdjointDerivative", "not provided by this FMU "
                  "(providesAdjointDerivatives is false)");
}

FMI3_EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[],
                                                size_t nvr, const fmi3Int32 orders[],
                                                fmi3Float64 values[], size_t nValues)
{
    if (!LIVE(c) || !scalars(c, "fmi3GetOutputDerivatives", nvr, nValues))
        return fmi3Error;
    return (fmi3Status)g_core->GetRealOutputDerivatives(c, vr, nvr, orders, values);
}

/* ------------------------------------------------------------------ stepping */
FMI3_EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                                  fmi3Float64 communicationStepSize,
                                  fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                  fmi3Boolean *eventHandlingNeeded,
                                  fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                                  fmi3Float64 *lastSuccessfulTime)
{
    if (!LIVE(c))
        return fmi3Error;
    int rc = g_core->DoStep(c, currentCommunicationPoint, communicationStepSize,
                            noSetFMUStatePriorToCurrentPoint);
    if (eventHandlingNeeded)
        *eventHandlingNeeded = fmi3False;
    if (terminateSimulation)
        *terminateSimulation = fmi3False;
    if (earlyReturn)
        *earlyReturn = fmi3False;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = rc <= fmi2Warning
                                  ? currentCommunicationPoint + communicationStepSize
                                  : currentCommunicationPoint;
    return (fmi3Status)rc;
}

/* ------------------------------------------------------------------ what these FMUs lack */
/* (the standard's signatures, most of whose parameters a refusal does not read) */
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define REFUSED0(name, why)                                                                \
    FMI3_EXPORT fmi3Status name(fmi3Instance c) { return refuse(c, #name, why); }
#define NO_EVENTS "this FMU has no Event Mode (hasEventMode is false)"
#define NO_CLOCKS "this FMU has no clocks"
REFUSED0(fmi3EnterStepMode, "not needed: a Co-Simulation instance of this FMU (it has no Event "
         "Mode) is in Step Mode after fmi3ExitInitializationMode; a Model Exchange one has no "
         "Step Mode")
REFUSED0(fmi3EnterConfigurationMode, "this FMU has no structural parameters")
REFUSED0(fmi3ExitConfigurationMode, "this FMU has no structural parameters")
#undef REFUSED0

FMI3_EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c,
                                                           fmi3ValueReference valueReference,
                                                           size_t *nDependencies)
{
    (void)valueReference, (void)nDependencies;
    return refuse(c, "fmi3GetNumberOfVariableDependencies", "not provided by this FMU (its "
                  "model description's ModelStructure lists every output's dependencies)");
}

FMI3_EXPORT fmi3Status fmi3GetVariableDependencies(
    fmi3Instance c, fmi3ValueReference dependent, size_t elementIndicesOfDependent[],
    fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
    fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return refuse(c, "fmi3GetVariableDependencies", "not provided by this FMU (its model "
                  "description's ModelStructure lists every output's dependencies)");
}

#define CLOCK_FN(name, ...)                                                                \
    FMI3_EXPORT fmi3Status name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,  \
                                __VA_ARGS__)                                                \
    {                                                                                       \
        (void)vr;                                                                           \
        return nvr ? refuse(c, #name, NO_CLOCKS) : (LIVE(c) ? fmi3OK : fmi3Error);         \
    }
CLOCK_FN(fmi3GetIntervalDecimal, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
CLOCK_FN(fmi3GetIntervalFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
         fmi3IntervalQualifier qualifiers[])
CLOCK_FN(fmi3GetShiftDecimal, fmi3Float64 shifts[])
CLOCK_FN(fmi3GetShiftFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
CLOCK_FN(fmi3SetIntervalDecimal, const fmi3Float64 intervals[])
CLOCK_FN(fmi3SetIntervalFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
CLOCK_FN(fmi3SetShiftDecimal, const fmi3Float64 shifts[])
CLOCK_FN(fmi3SetShiftFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
#undef CLOCK_FN

#include "tmr_fmi3_me.c" /* Model Exchange */
#undef SIMPLE

FMI3_EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance c,
                                                  fmi3ValueReference clockReference,
                                                  fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return refuse(c, "fmi3ActivateModelPartition", "this FMU has no Scheduled Execution");
}
