/* tmr-fmi3's shim, Model Exchange (FMI 3.0, section 3; included by tmr_fmi3_shim.c).
 *
 * fmi3InstantiateModelExchange makes an FMI 3.0 instance for Model Exchange (Instantiate3 with
 * its last argument 1); every other function forwards to the core's FMI 2.0 Model Exchange
 * function of the same meaning, whose state machine, refusals and messages (with the FMI 3.0
 * names) serve both standards (tmr_fmi2_me.c, mask3 in tmr_fmi2_core.c):
 *
 * - fmi3EnterEventMode, fmi3EnterContinuousTimeMode, fmi3SetTime, fmi3SetContinuousStates,
 *   fmi3GetContinuousStates, fmi3GetContinuousStateDerivatives (fmi2GetDerivatives),
 *   fmi3GetEventIndicators and fmi3GetNominalsOfContinuousStates as they are;
 * - fmi3UpdateDiscreteStates is fmi2NewDiscreteStates, its fmi2EventInfo given back through
 *   the six pointers; fmi3CompletedIntegratorStep converts its two flags (fmi3Boolean is a C
 *   bool, fmi2Boolean an int);
 * - fmi3GetNumberOfContinuousStates and fmi3GetNumberOfEventIndicators are the core's Count3,
 *   fmi3EvaluateDiscreteStates its EvaluateDiscreteStates3 (nothing to evaluate).
 *
 * A Co-Simulation instance refuses each of these by name (the core's rule). */

FMI3_EXPORT fmi3Instance fmi3InstantiateModelExchange(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage)
{
    if (!started(instanceEnvironment, logMessage, "fmi3InstantiateModelExchange"))
        return NULL;
    return g_core->Instantiate3(instanceName, instantiationToken, resourcePath, visible,
                                loggingOn, instanceEnvironment, logMessage, NULL, NULL, 0, 1);
}

/* the shim's SIMPLE: the core's function of the instance alone */
SIMPLE(fmi3EnterEventMode, EnterEventMode)
SIMPLE(fmi3EnterContinuousTimeMode, EnterContinuousTimeMode)
SIMPLE(fmi3EvaluateDiscreteStates, EvaluateDiscreteStates3)

#define FORWARD_ARRAY(name, ctype, core)                                                    \
    FMI3_EXPORT fmi3Status name(fmi3Instance c, ctype values[], size_t n)                   \
    {                                                                                       \
        return LIVE(c) ? (fmi3Status)g_core->core(c, values, n) : fmi3Error;               \
    }
FORWARD_ARRAY(fmi3SetContinuousStates, const fmi3Float64, SetContinuousStates)
FORWARD_ARRAY(fmi3GetContinuousStateDerivatives, fmi3Float64, GetDerivatives)
FORWARD_ARRAY(fmi3GetEventIndicators, fmi3Float64, GetEventIndicators)
FORWARD_ARRAY(fmi3GetContinuousStates, fmi3Float64, GetContinuousStates)
FORWARD_ARRAY(fmi3GetNominalsOfContinuousStates, fmi3Float64, GetNominalsOfContinuousStates)
#undef FORWARD_ARRAY

FMI3_EXPORT fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    return LIVE(c) ? (fmi3Status)g_core->SetTime(c, time) : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n)
{
    return LIVE(c) ? (fmi3Status)g_core->Count3(c, 0, n) : fmi3Error;
}

FMI3_EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n)
{
    return LIVE(c) ? (fmi3Status)g_core->Count3(c, 1, n) : fmi3Error;
}

/* a pointer argument the standard requires */
static int given(fmi3Instance c, const char *fn, const void *p, const char *what)
{
    if (p)
        return 1;
    Text why = {0};
    text_add(&why, "%s is NULL", what);
    refuse(c, fn, why.s ? why.s : what);
    free(why.s);
    return 0;
}

FMI3_EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c,
                                                fmi3Boolean *discreteStatesNeedUpdate,
                                                fmi3Boolean *terminateSimulation,
                                                fmi3Boolean *nominalsOfContinuousStatesChanged,
                                                fmi3Boolean *valuesOfContinuousStatesChanged,
                                                fmi3Boolean *nextEventTimeDefined,
                                                fmi3Float64 *nextEventTime)
{
    static const char *fn = "fmi3UpdateDiscreteStates";
    if (!LIVE(c) ||
        !given(c, fn, discreteStatesNeedUpdate, "discreteStatesNeedUpdate") ||
        !given(c, fn, terminateSimulation, "terminateSimulation") ||
        !given(c, fn, nominalsOfContinuousStatesChanged, "nominalsOfContinuousStatesChanged") ||
        !given(c, fn, valuesOfContinuousStatesChanged, "valuesOfContinuousStatesChanged") ||
        !given(c, fn, nextEventTimeDefined, "nextEventTimeDefined") ||
        !given(c, fn, nextEventTime, "nextEventTime"))
        return fmi3Error;
    fmi2EventInfo info = {0};
    int rc = g_core->NewDiscreteStates(c, &info);
    if (rc <= fmi2Warning) {
        *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded != fmi2False;
        *terminateSimulation = info.terminateSimulation != fmi2False;
        *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged != fmi2False;
        *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged != fmi2False;
        *nextEventTimeDefined = info.nextEventTimeDefined != fmi2False;
        *nextEventTime = info.nextEventTime;
    }
    return (fmi3Status)rc;
}

FMI3_EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c,
                                                   fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi3Boolean *enterEventMode,
                                                   fmi3Boolean *terminateSimulation)
{
    static const char *fn = "fmi3CompletedIntegratorStep";
    if (!LIVE(c) || !given(c, fn, enterEventMode, "enterEventMode") ||
        !given(c, fn, terminateSimulation, "terminateSimulation"))
        return fmi3Error;
    fmi2Boolean event = fmi2False, terminate = fmi2False;
    int rc = g_core->CompletedIntegratorStep(
        c, noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False, &event, &terminate);
    if (rc <= fmi2Warning) {
        *enterEventMode = event != fmi2False;
        *terminateSimulation = terminate != fmi2False;
    }
    return (fmi3Status)rc;
}
