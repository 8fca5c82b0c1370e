/* The FMI 3.0 co-simulation adapter of the eha-cosim native FMUs. C99, libc/libm only.
 *
 * Every fmi3 function maps onto the version-neutral core (fmu_core.h), which holds the
 * instance and does the checks, the state machine, logging and the FMU state, exactly
 * as for FMI 2.0 (fmi2_layer.c). What is FMI 3.0's own lives here: Float64, Int32 and
 * Boolean values with the nValues count, the independent variable time (value
 * reference N_VARS, read-only), the start time given to fmi3EnterInitializationMode,
 * the results of fmi3DoStep through its pointers, a plain-text logger and libc memory.
 * Co-simulation (without event mode) for every FMU, Model Exchange for those whose model
 * has continuous states (the plant); no clocks, no configuration mode, no scheduled
 * execution: those functions answer fmi3Error with a log line saying so. With FMI3_FUNCTION_PREFIX
 * defined the functions (and the core's symbols) carry the prefix (fmi3Functions.h). */
#include <stdio.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

#define VR_TIME N_VARS
#define NO_CLOCKS "this FMU has no clocks"

static void fmi3_send(const HostCallbacks *cb, const char *name, fmi2Status status, const char *category,
                      const char *text)
{
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)cb->host_logger;
    (void)name;
    logger((fmi3InstanceEnvironment)cb->env, (fmi3Status)status, category, text);
}

static void host_callbacks(HostCallbacks *cb, fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage)
{
    memset(cb, 0, sizeof *cb);
    if (logMessage) {
        cb->log = fmi3_send;
        cb->host_logger = (void (*)(void))logMessage;
    }
    cb->env = env;
}

static fmi3Instance refuse_type(const char *fn, fmi3String instanceName, fmi3InstanceEnvironment env,
                                fmi3LogMessageCallback logMessage)
{
    HostCallbacks cb;
    char text[256];
    host_callbacks(&cb, env, logMessage);
    if (cb.log) {
        snprintf(text, sizeof text, "%s: %s does not offer scheduled execution", fn, MODEL_IDENTIFIER_STRING);
        cb.log(&cb, instanceName ? instanceName : "(null)", fmi2Error, "logStatusError", text);
    }
    return NULL;
}

/* ------------------------------------------------------------------------------------ */
/* common functions */

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

FMI3_Export fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                           const fmi3String categories[])
{
    return (fmi3Status)core_set_debug_logging((Instance *)instance, "fmi3SetDebugLogging", loggingOn,
                                              nCategories, categories);
}

FMI3_Export fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                                      fmi3LogMessageCallback logMessage)
{
    HostCallbacks cb;
    (void)resourcePath; (void)visible;
    host_callbacks(&cb, env, logMessage);
    return (fmi3Instance)core_instantiate("fmi3InstantiateModelExchange", instanceName, instantiationToken, &cb,
                                          loggingOn, 3, 1);
}

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    HostCallbacks cb;
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    host_callbacks(&cb, env, logMessage);
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        if (cb.log)
            cb.log(&cb, instanceName ? instanceName : "(null)", fmi2Error, "logStatusError",
                   "fmi3InstantiateCoSimulation: this FMU has no event mode and no intermediate variables "
                   "(eventModeUsed and requiredIntermediateVariables must be false and empty)");
        return NULL;
    }
    return (fmi3Instance)core_instantiate("fmi3InstantiateCoSimulation", instanceName, instantiationToken, &cb,
                                          loggingOn, 3, 0);
}

FMI3_Export fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn; (void)clockUpdate;
    (void)lockPreemption; (void)unlockPreemption;
    return refuse_type("fmi3InstantiateScheduledExecution", instanceName, env, logMessage);
}

FMI3_Export void fmi3FreeInstance(fmi3Instance instance) { core_free((Instance *)instance); }

FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                                   fmi3Float64 tolerance, fmi3Float64 startTime,
                                                   fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance *inst = (Instance *)instance;
    const char *fn = "fmi3EnterInitializationMode";
    (void)toleranceDefined; (void)tolerance;
    if (core_setup_experiment(inst, fn, startTime, stopTimeDefined, stopTime) != fmi2OK) return fmi3Error;
    return (fmi3Status)core_enter_initialization(inst, fn);
}

FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return (fmi3Status)core_exit_initialization((Instance *)instance, "fmi3ExitInitializationMode");
}

FMI3_Export fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return (fmi3Status)core_me_enter_event_mode((Instance *)instance, "fmi3EnterEventMode");
}

FMI3_Export fmi3Status fmi3Terminate(fmi3Instance instance)
{
    return (fmi3Status)core_terminate((Instance *)instance, "fmi3Terminate");
}

FMI3_Export fmi3Status fmi3Reset(fmi3Instance instance)
{
    return (fmi3Status)core_reset((Instance *)instance, "fmi3Reset");
}

/* ------------------------------------------------------------------------------------ */
/* get / set */

/* Scalar variables only: one value per value reference. */
static int count_matches(Instance *inst, const char *fn, size_t nvr, size_t nValues)
{
    if (nvr != nValues) {
        if (core_check(inst, fn, ALL_STATES))
            fmu_log(inst, fmi2Error, "%s: nValues = %lu for %lu value references (every variable is a "
                    "scalar)", fn, (unsigned long)nValues, (unsigned long)nvr);
        return 0;
    }
    return 1;
}

FMI3_Export fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 values[], size_t nValues)
{
    Instance *inst = (Instance *)instance;
    const double *v;
    if (!count_matches(inst, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    v = core_get_values(inst, "fmi3GetFloat64", VT_REAL, nvr, vr, values, VR_TIME);
    if (!v) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) values[i] = vr[i] == VR_TIME ? core_last_time(inst) : v[vr[i]];
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    fmi3Int32 values[], size_t nValues)
{
    Instance *inst = (Instance *)instance;
    const double *v;
    if (!count_matches(inst, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    v = core_get_values(inst, "fmi3GetInt32", VT_INTEGER, nvr, vr, values, -1);
    if (!v) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) values[i] = (fmi3Int32)v[vr[i]];
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Boolean values[], size_t nValues)
{
    Instance *inst = (Instance *)instance;
    const double *v;
    if (!count_matches(inst, "fmi3GetBoolean", nvr, nValues)) return fmi3Error;
    v = core_get_values(inst, "fmi3GetBoolean", VT_BOOLEAN, nvr, vr, values, -1);
    if (!v) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) values[i] = v[vr[i]] != 0.0;
    return fmi3OK;
}

/* All or nothing: a refused value leaves every variable as it was. */
#define SET_BODY(FN, TYPE)                                                                   \
    Instance *inst = (Instance *)instance;                                                   \
    int ok = 1;                                                                              \
    if (!count_matches(inst, FN, nvr, nValues)) return fmi3Error;                            \
    if (!core_check(inst, FN, SET_STATES)) return fmi3Error;                                 \
    if (core_null_arrays(inst, FN, nvr, vr, values)) return fmi3Error;                       \
    for (size_t i = 0; i < nvr; i++) {                                                       \
        if (vr[i] == VR_TIME) {                                                              \
            fmu_log(inst, fmi2Error, "%s: time (independent) cannot be set", FN);            \
            ok = 0;                                                                          \
        } else if (!core_settable(inst, FN, TYPE, vr[i], (double)values[i])) {               \
            ok = 0;                                                                          \
        }                                                                                    \
    }                                                                                        \
    if (!ok) return fmi3Error;                                                               \
    for (size_t i = 0; i < nvr; i++) core_store(inst, vr[i], (double)values[i]);            \
    return fmi3OK;

FMI3_Export fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 values[], size_t nValues)
{
    SET_BODY("fmi3SetFloat64", VT_REAL)
}

FMI3_Export fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 values[], size_t nValues)
{
    SET_BODY("fmi3SetInt32", VT_INTEGER)
}

FMI3_Export fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Boolean values[], size_t nValues)
{
    SET_BODY("fmi3SetBoolean", VT_BOOLEAN)
}

/* The types this FMU has no variables of: an empty get or set is fine, any value
 * reference is refused. */
#define NO_GET(NAME, CTYPE)                                                                            \
    FMI3_Export fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                                         CTYPE values[], size_t nValues)                               \
    {                                                                                                  \
        (void)nValues;                                                                                 \
        return (fmi3Status)core_no_variables((Instance *)instance, "fmi3Get" #NAME, #NAME, nvr, vr,    \
                                             values, GET_STATES);                                      \
    }
#define NO_SET(NAME, CTYPE)                                                                            \
    FMI3_Export fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                                         const CTYPE values[], size_t nValues)                         \
    {                                                                                                  \
        (void)nValues;                                                                                 \
        return (fmi3Status)core_no_variables((Instance *)instance, "fmi3Set" #NAME, #NAME, nvr, vr,    \
                                             values, SET_STATES);                                      \
    }

NO_GET(Float32, fmi3Float32)
NO_GET(Int8, fmi3Int8)
NO_GET(UInt8, fmi3UInt8)
NO_GET(Int16, fmi3Int16)
NO_GET(UInt16, fmi3UInt16)
NO_GET(UInt32, fmi3UInt32)
NO_GET(Int64, fmi3Int64)
NO_GET(UInt64, fmi3UInt64)
NO_GET(String, fmi3String)
NO_SET(Float32, fmi3Float32)
NO_SET(Int8, fmi3Int8)
NO_SET(UInt8, fmi3UInt8)
NO_SET(Int16, fmi3Int16)
NO_SET(UInt16, fmi3UInt16)
NO_SET(UInt32, fmi3UInt32)
NO_SET(Int64, fmi3Int64)
NO_SET(UInt64, fmi3UInt64)
NO_SET(String, fmi3String)

FMI3_Export fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                     size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes; (void)nValues;
    return (fmi3Status)core_no_variables((Instance *)instance, "fmi3GetBinary", "Binary", nvr, vr, values,
                                         GET_STATES);
}

FMI3_Export fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                     const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes; (void)nValues;
    return (fmi3Status)core_no_variables((Instance *)instance, "fmi3SetBinary", "Binary", nvr, vr, values,
                                         SET_STATES);
}

FMI3_Export fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    fmi3Clock values[])
{
    return (fmi3Status)core_no_variables((Instance *)instance, "fmi3GetClock", "Clock", nvr, vr, values,
                                         GET_STATES);
}

FMI3_Export fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Clock values[])
{
    return (fmi3Status)core_no_variables((Instance *)instance, "fmi3SetClock", "Clock", nvr, vr, values,
                                         SET_STATES);
}

FMI3_Export fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                                           size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetNumberOfVariableDependencies", GET_STATES,
                                        "not provided: read the dependencies in <ModelStructure>");
}

FMI3_Export fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                                   size_t elementIndicesOfDependent[],
                                                   fmi3ValueReference independents[],
                                                   size_t elementIndicesOfIndependents[],
                                                   fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetVariableDependencies", GET_STATES,
                                        "not provided: read the dependencies in <ModelStructure>");
}

/* ------------------------------------------------------------------------------------ */
/* FMU state */

FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)core_get_state((Instance *)instance, "fmi3GetFMUState", FMUState);
}

FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return (fmi3Status)core_set_state((Instance *)instance, "fmi3SetFMUState", FMUState);
}

FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)core_free_state((Instance *)instance, "fmi3FreeFMUState", FMUState);
}

FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return (fmi3Status)core_serialized_size((Instance *)instance, "fmi3SerializedFMUStateSize", FMUState, size);
}

FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                             fmi3Byte serializedState[], size_t size)
{
    return (fmi3Status)core_serialize((Instance *)instance, "fmi3SerializeFMUState", FMUState, serializedState,
                                      size);
}

FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                               size_t size, fmi3FMUState *FMUState)
{
    return (fmi3Status)core_deserialize((Instance *)instance, "fmi3DeserializeFMUState", serializedState, size,
                                        FMUState);
}

FMI3_Export fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    Instance *inst = (Instance *)instance;
    if (nSeed != nKnowns || nSensitivity != nUnknowns) {
        if (core_check(inst, "fmi3GetDirectionalDerivative", ALL_STATES))
            fmu_log(inst, fmi2Error, "fmi3GetDirectionalDerivative: nSeed = %lu for %lu knowns, nSensitivity = %lu "
                    "for %lu unknowns (every variable is a scalar)", (unsigned long)nSeed, (unsigned long)nKnowns,
                    (unsigned long)nSensitivity, (unsigned long)nUnknowns);
        return fmi3Error;
    }
    return (fmi3Status)core_me_directional(inst, "fmi3GetDirectionalDerivative", unknowns, nUnknowns, knowns,
                                           nKnowns, seed, sensitivity);
}

FMI3_Export fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                                size_t nUnknowns, const fmi3ValueReference knowns[],
                                                size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                                fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetAdjointDerivative", ALL_STATES,
                                        "not provided (providesAdjointDerivatives=false)");
}

/* ------------------------------------------------------------------------------------ */
/* configuration mode, clocks, event mode, model exchange: not offered */

FMI3_Export fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3EnterConfigurationMode", ALL_STATES,
                                        "this FMU has no structural parameters");
}

FMI3_Export fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3ExitConfigurationMode", ALL_STATES,
                                        "this FMU has no structural parameters");
}

/* Two unused arguments. */
#define UNUSED2(a, b) (void)(a); (void)(b)

FMI3_Export fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                              fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    UNUSED2(vr, nvr); UNUSED2(intervals, qualifiers);
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetIntervalDecimal", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                               fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                               fmi3IntervalQualifier qualifiers[])
{
    UNUSED2(vr, nvr); UNUSED2(counters, resolutions); (void)qualifiers;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetIntervalFraction", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                           fmi3Float64 shifts[])
{
    UNUSED2(vr, nvr); (void)shifts;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetShiftDecimal", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                            fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    UNUSED2(vr, nvr); UNUSED2(counters, resolutions);
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetShiftFraction", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                              const fmi3Float64 intervals[])
{
    UNUSED2(vr, nvr); (void)intervals;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3SetIntervalDecimal", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                               const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    UNUSED2(vr, nvr); UNUSED2(counters, resolutions);
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3SetIntervalFraction", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                           const fmi3Float64 shifts[])
{
    UNUSED2(vr, nvr); (void)shifts;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3SetShiftDecimal", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                            const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    UNUSED2(vr, nvr); UNUSED2(counters, resolutions);
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3SetShiftFraction", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3EvaluateDiscreteStates", ALL_STATES, NO_CLOCKS);
}

FMI3_Export fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                                fmi3Boolean *terminateSimulation,
                                                fmi3Boolean *nominalsOfContinuousStatesChanged,
                                                fmi3Boolean *valuesOfContinuousStatesChanged,
                                                fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    int changed = 0;
    fmi2Status status = core_me_update((Instance *)instance, "fmi3UpdateDiscreteStates", &changed);
    /* The modes settle within one call: no further iteration, no time event. */
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = status > fmi2Warning ? fmi3True : fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = changed ? fmi3True : fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return (fmi3Status)status;
}

FMI3_Export fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return (fmi3Status)core_me_enter_continuous_time((Instance *)instance, "fmi3EnterContinuousTimeMode");
}

FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    fmi2Status status = core_me_completed_step((Instance *)instance, "fmi3CompletedIntegratorStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return (fmi3Status)status;
}

FMI3_Export fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    return (fmi3Status)core_me_set_time((Instance *)instance, "fmi3SetTime", time);
}

FMI3_Export fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                               size_t nContinuousStates)
{
    return (fmi3Status)core_me_set_states((Instance *)instance, "fmi3SetContinuousStates", continuousStates,
                                          nContinuousStates);
}

FMI3_Export fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                                         size_t nContinuousStates)
{
    return (fmi3Status)core_me_vector((Instance *)instance, "fmi3GetContinuousStateDerivatives", ME_DERIVATIVES,
                                      derivatives, nContinuousStates);
}

FMI3_Export fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                              size_t nEventIndicators)
{
    return (fmi3Status)core_me_vector((Instance *)instance, "fmi3GetEventIndicators", ME_EVENT_INDICATORS,
                                      eventIndicators, nEventIndicators);
}

FMI3_Export fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                               size_t nContinuousStates)
{
    return (fmi3Status)core_me_vector((Instance *)instance, "fmi3GetContinuousStates", ME_STATES_VECTOR,
                                      continuousStates, nContinuousStates);
}

FMI3_Export fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                                         size_t nContinuousStates)
{
    return (fmi3Status)core_me_vector((Instance *)instance, "fmi3GetNominalsOfContinuousStates", ME_NOMINALS,
                                      nominals, nContinuousStates);
}

FMI3_Export fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    if (!core_check((Instance *)instance, "fmi3GetNumberOfEventIndicators", ALL_STATES)) return fmi3Error;
    if (nEventIndicators) *nEventIndicators = N_EVENT_INDICATORS;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    if (!core_check((Instance *)instance, "fmi3GetNumberOfContinuousStates", ALL_STATES)) return fmi3Error;
    if (nContinuousStates) *nContinuousStates = N_STATES;
    return fmi3OK;
}

/* ------------------------------------------------------------------------------------ */
/* co-simulation */

FMI3_Export fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3EnterStepMode", ALL_STATES,
                                        "this FMU has no event mode: it enters step mode at "
                                        "fmi3ExitInitializationMode");
}

FMI3_Export fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                                const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    UNUSED2(vr, nvr); UNUSED2(orders, values); (void)nValues;
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3GetOutputDerivatives", GET_STATES,
                                        "not supported (maxOutputDerivativeOrder=0)");
}

FMI3_Export fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                                  fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                  fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                                  fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance *inst = (Instance *)instance;
    fmi2Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    status = core_do_step(inst, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (status == fmi2Error) return fmi3Error;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = core_terminate_requested(inst) ? fmi3True : fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = core_last_time(inst);
    return (fmi3Status)status;
}

FMI3_Export fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                                  fmi3Float64 activationTime)
{
    UNUSED2(clockReference, activationTime);
    return (fmi3Status)core_unsupported((Instance *)instance, "fmi3ActivateModelPartition", ALL_STATES,
                                        "this FMU has no scheduled execution");
}
