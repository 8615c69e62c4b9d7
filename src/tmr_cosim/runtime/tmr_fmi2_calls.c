/* The core's calls room: the state machine (the states, the FMI functions, the states each is
 * served in and their FMI 3.0 names) and the slave's methods the runtime calls.  Included by
 * tmr_fmi2_core.c first, in one translation unit with the other rooms. */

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
    F_GetNominalsOfContinuousStates,
    /* FMI 3.0's own Model Exchange functions (tmr_fmi3_core.c) */
    F_GetNumberOfContinuousStates, F_GetNumberOfEventIndicators, F_EvaluateDiscreteStates,
    F_COUNT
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
    [F_GetNumberOfContinuousStates] = {"fmi3GetNumberOfContinuousStates", S_LIVE},
    [F_GetNumberOfEventIndicators] = {"fmi3GetNumberOfEventIndicators", S_LIVE},
    [F_EvaluateDiscreteStates] = {"fmi3EvaluateDiscreteStates", S_EVENT},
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
    [F_GetNumberOfContinuousStates] = "fmi3GetNumberOfContinuousStates",
    [F_GetNumberOfEventIndicators] = "fmi3GetNumberOfEventIndicators",
    [F_EvaluateDiscreteStates] = "fmi3EvaluateDiscreteStates",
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
