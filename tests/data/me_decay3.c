/* The tests' small Model Exchange FMU (me_decay.c) as an FMI 3.0 FMU: the same model, its FMI
 * 2.0 functions made static and called by the FMI 3.0 ones of the same meaning (written from
 * the FMI 3.0 standard, section 3).  The same value references; `mode` is an Int32. */
#define EXPORT static __attribute__((unused))
#include "me_decay.c"
#undef EXPORT

#include <stdbool.h>

#define EXPORT3 __attribute__((visibility("default")))
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef unsigned int fmi3ValueReference;
typedef int fmi3Status;
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, const char *,
                                       const char *);

EXPORT3 const char *fmi3GetVersion(void) { return "3.0"; }
EXPORT3 fmi3Instance fmi3InstantiateModelExchange(const char *name, const char *token,
                                                  const char *resources, bool visible,
                                                  bool logging, fmi3InstanceEnvironment env,
                                                  fmi3LogMessageCallback log)
{
    (void)env; (void)log;
    return fmi2Instantiate(name, 0, token, resources, NULL, visible, logging);
}
EXPORT3 void fmi3FreeInstance(fmi3Instance c) { fmi2FreeInstance(c); }
EXPORT3 fmi3Status fmi3SetDebugLogging(fmi3Instance c, bool on, size_t n,
                                       const char *const cat[])
{ (void)c; (void)on; (void)n; (void)cat; return 0; }
EXPORT3 fmi3Status fmi3EnterInitializationMode(fmi3Instance c, bool td, double tol, double t0,
                                               bool sd, double t1)
{
    fmi2SetupExperiment(c, td, tol, t0, sd, t1);
    return fmi2EnterInitializationMode(c);
}
EXPORT3 fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{ return fmi2ExitInitializationMode(c); }
EXPORT3 fmi3Status fmi3Terminate(fmi3Instance c) { return fmi2Terminate(c); }
EXPORT3 fmi3Status fmi3Reset(fmi3Instance c) { return fmi2Reset(c); }
EXPORT3 fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  double v[], size_t nv)
{ return n == nv ? fmi2GetReal(c, vr, n, v) : 3; }
EXPORT3 fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                  const double v[], size_t nv)
{ return n == nv ? fmi2SetReal(c, vr, n, v) : 3; }
EXPORT3 fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                int v[], size_t nv)
{ return n == nv ? fmi2GetInteger(c, vr, n, v) : 3; }
EXPORT3 fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                const int v[], size_t nv)
{ return n == nv ? fmi2SetInteger(c, vr, n, v) : 3; }
EXPORT3 fmi3Status fmi3EnterEventMode(fmi3Instance c) { return fmi2EnterEventMode(c); }
EXPORT3 fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, bool *needed, bool *terminate,
                                            bool *nominals, bool *values, bool *defined,
                                            double *next)
{
    fmi2EventInfo e;
    fmi3Status s = fmi2NewDiscreteStates(c, &e);
    *needed = e.newDiscreteStatesNeeded, *terminate = e.terminateSimulation;
    *nominals = e.nominalsOfContinuousStatesChanged;
    *values = e.valuesOfContinuousStatesChanged;
    *defined = e.nextEventTimeDefined, *next = e.nextEventTime;
    return s;
}
EXPORT3 fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c)
{ return fmi2EnterContinuousTimeMode(c); }
EXPORT3 fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, bool ns, bool *event,
                                               bool *terminate)
{ (void)c; (void)ns; *event = false; *terminate = false; return 0; }
EXPORT3 fmi3Status fmi3SetTime(fmi3Instance c, double t) { return fmi2SetTime(c, t); }
EXPORT3 fmi3Status fmi3SetContinuousStates(fmi3Instance c, const double x[], size_t n)
{ return fmi2SetContinuousStates(c, x, n); }
EXPORT3 fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, double dx[], size_t n)
{ return fmi2GetDerivatives(c, dx, n); }
EXPORT3 fmi3Status fmi3GetEventIndicators(fmi3Instance c, double z[], size_t n)
{ return fmi2GetEventIndicators(c, z, n); }
EXPORT3 fmi3Status fmi3GetContinuousStates(fmi3Instance c, double x[], size_t n)
{ return fmi2GetContinuousStates(c, x, n); }
EXPORT3 fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, double x[], size_t n)
{ return fmi2GetNominalsOfContinuousStates(c, x, n); }
EXPORT3 fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n)
{ (void)c; *n = 1; return 0; }
EXPORT3 fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n)
{ (void)c; *n = 1; return 0; }

/* what fmpy binds of every FMI 3.0 FMU and this one does not have: each returns fmi3Error
 * (none is called: the model description declares none of what they serve) */
#define NOT_HERE(name) EXPORT3 fmi3Status name(void) { return 3; }
NOT_HERE(fmi3InstantiateCoSimulation) NOT_HERE(fmi3InstantiateScheduledExecution)
NOT_HERE(fmi3DoStep) NOT_HERE(fmi3EnterStepMode) NOT_HERE(fmi3ActivateModelPartition)
NOT_HERE(fmi3EnterConfigurationMode) NOT_HERE(fmi3ExitConfigurationMode)
NOT_HERE(fmi3EvaluateDiscreteStates)
NOT_HERE(fmi3GetFMUState) NOT_HERE(fmi3SetFMUState) NOT_HERE(fmi3FreeFMUState)
NOT_HERE(fmi3SerializedFMUStateSize) NOT_HERE(fmi3SerializeFMUState)
NOT_HERE(fmi3DeserializeFMUState)
NOT_HERE(fmi3GetDirectionalDerivative) NOT_HERE(fmi3GetAdjointDerivative)
NOT_HERE(fmi3GetOutputDerivatives)
NOT_HERE(fmi3GetNumberOfVariableDependencies) NOT_HERE(fmi3GetVariableDependencies)
NOT_HERE(fmi3GetFloat32) NOT_HERE(fmi3SetFloat32) NOT_HERE(fmi3GetInt8) NOT_HERE(fmi3SetInt8)
NOT_HERE(fmi3GetUInt8) NOT_HERE(fmi3SetUInt8) NOT_HERE(fmi3GetInt16) NOT_HERE(fmi3SetInt16)
NOT_HERE(fmi3GetUInt16) NOT_HERE(fmi3SetUInt16) NOT_HERE(fmi3GetUInt32)
NOT_HERE(fmi3SetUInt32) NOT_HERE(fmi3GetInt64) NOT_HERE(fmi3SetInt64) NOT_HERE(fmi3GetUInt64)
NOT_HERE(fmi3SetUInt64) NOT_HERE(fmi3GetBoolean) NOT_HERE(fmi3SetBoolean)
NOT_HERE(fmi3GetString) NOT_HERE(fmi3SetString) NOT_HERE(fmi3GetBinary) NOT_HERE(fmi3SetBinary)
NOT_HERE(fmi3GetClock) NOT_HERE(fmi3SetClock) NOT_HERE(fmi3GetIntervalDecimal)
NOT_HERE(fmi3SetIntervalDecimal) NOT_HERE(fmi3GetIntervalFraction)
NOT_HERE(fmi3SetIntervalFraction) NOT_HERE(fmi3GetShiftDecimal) NOT_HERE(fmi3SetShiftDecimal)
NOT_HERE(fmi3GetShiftFraction) NOT_HERE(fmi3SetShiftFraction)
