/* The FMI 2.0 co-simulation adapter of the eha-cosim native FMUs. C99, libc/libm only.
 *
 * Every fmi2 function maps onto the version-neutral core (fmu_core.h), which holds the
 * instance and does the checks, the state machine, logging and the FMU state; this
 * file adds what is FMI 2.0's own: its types (Integer and Boolean as int), the callback
 * structure (the host's allocator, a logger whose message is a printf format),
 * fmi2SetupExperiment apart from initialization, the status queries and the Model
 * Exchange functions (FMUs whose model has continuous states offer both). With
 * FMI2_FUNCTION_PREFIX defined the functions (and the core's symbols) carry the prefix
 * (fmi2Functions.h). */
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

/* fmpy's copy of fmi2Functions.h ignores FMI2_FUNCTION_PREFIX (its fmi2FullName adds
 * none): the standard's definition, so the functions defined below carry the prefix. */
#ifdef FMI2_FUNCTION_PREFIX
#undef fmi2FullName
#define fmi2FullName(name) FMU_PASTE(FMI2_FUNCTION_PREFIX, name)
#endif


/* The host's logger takes a printf format: escape '%'. */
static void fmi2_send(const HostCallbacks *cb, const char *name, fmi2Status status, const char *category,
                      const char *text)
{
    fmi2CallbackLogger logger = (fmi2CallbackLogger)cb->host_logger;
    char buf[2048];
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof buf; i++) {
        if (text[i] == '%') buf[j++] = '%';
        buf[j++] = text[i];
    }
    buf[j] = '\0';
    logger((fmi2ComponentEnvironment)cb->env, name, status, category, buf);
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    return core_set_debug_logging((Instance *)c, "fmi2SetDebugLogging", loggingOn, nCategories, categories);
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    HostCallbacks cb;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    memset(&cb, 0, sizeof cb);
    if (functions->logger) {
        cb.log = fmi2_send;
        cb.host_logger = (void (*)(void))functions->logger;
    }
    cb.env = functions->componentEnvironment;
    cb.allocate = functions->allocateMemory;
    cb.release = functions->freeMemory;
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        if (cb.log) {
            char text[256];
            snprintf(text, sizeof text, "fmi2Instantiate: fmuType %d is neither fmi2ModelExchange nor "
                     "fmi2CoSimulation", (int)fmuType);
            cb.log(&cb, instanceName ? instanceName : "(null)", fmi2Error, "logStatusError", text);
        }
        return NULL;
    }
    return core_instantiate("fmi2Instantiate", instanceName, fmuGUID, &cb, loggingOn, 2,
                            fmuType == fmi2ModelExchange);
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) { core_free((Instance *)c); }

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    return core_setup_experiment((Instance *)c, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime);
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return core_enter_initialization((Instance *)c, "fmi2EnterInitializationMode");
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return core_exit_initialization((Instance *)c, "fmi2ExitInitializationMode");
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { return core_terminate((Instance *)c, "fmi2Terminate"); }

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) { return core_reset((Instance *)c, "fmi2Reset"); }

/* ------------------------------------------------------------------------------------ */
/* get / set */

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    const double *v = core_get_values((Instance *)c, "fmi2GetReal", VT_REAL, nvr, vr, value, -1);
    if (!v) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = v[vr[i]];
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[])
{
    const double *v = core_get_values((Instance *)c, "fmi2GetInteger", VT_INTEGER, nvr, vr, value, -1);
    if (!v) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = (fmi2Integer)v[vr[i]];
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[])
{
    const double *v = core_get_values((Instance *)c, "fmi2GetBoolean", VT_BOOLEAN, nvr, vr, value, -1);
    if (!v) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = v[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[])
{
    return core_no_variables((Instance *)c, "fmi2GetString", "String", nvr, vr, value, GET_STATES);
}

/* All or nothing: a refused value leaves every variable as it was. */
#define SET_BODY(FN, TYPE)                                                                   \
    Instance *inst = (Instance *)c;                                                          \
    int ok = 1;                                                                              \
    if (!core_check(inst, FN, SET_STATES)) return fmi2Error;                                 \
    if (core_null_arrays(inst, FN, nvr, vr, value)) return fmi2Error;                        \
    for (size_t i = 0; i < nvr; i++)                                                         \
        if (!core_settable(inst, FN, TYPE, vr[i], (double)value[i])) ok = 0;                 \
    if (!ok) return fmi2Error;                                                               \
    for (size_t i = 0; i < nvr; i++) core_store(inst, vr[i], (double)value[i]);              \
    return fmi2OK;

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[])
{
    SET_BODY("fmi2SetReal", VT_REAL)
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[])
{
    SET_BODY("fmi2SetInteger", VT_INTEGER)
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[])
{
    Instance *inst = (Instance *)c;
    if (!core_check(inst, "fmi2SetBoolean", SET_STATES)) return fmi2Error;
    if (core_null_arrays(inst, "fmi2SetBoolean", nvr, vr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (value[i] != fmi2True && value[i] != fmi2False) {
            fmu_log(inst, fmi2Error, "fmi2SetBoolean: value %d for value reference %u is neither "
                    "fmi2True nor fmi2False", (int)value[i], (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    {
        SET_BODY("fmi2SetBoolean", VT_BOOLEAN)
    }
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[])
{
    return core_no_variables((Instance *)c, "fmi2SetString", "String", nvr, vr, value, SET_STATES);
}

/* ------------------------------------------------------------------------------------ */
/* FMU state */

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return core_get_state((Instance *)c, "fmi2GetFMUstate", FMUstate);
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    return core_set_state((Instance *)c, "fmi2SetFMUstate", FMUstate);
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return core_free_state((Instance *)c, "fmi2FreeFMUstate", FMUstate);
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    return core_serialized_size((Instance *)c, "fmi2SerializedFMUstateSize", FMUstate, size);
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size)
{
    return core_serialize((Instance *)c, "fmi2SerializeFMUstate", FMUstate, (unsigned char *)serializedState, size);
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate)
{
    return core_deserialize((Instance *)c, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState, size,
                            FMUstate);
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    return core_me_directional((Instance *)c, "fmi2GetDirectionalDerivative", vUnknown_ref, nUnknown, vKnown_ref,
                               nKnown, dvKnown, dvUnknown);
}

/* ------------------------------------------------------------------------------------ */
/* co-simulation */

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return core_unsupported((Instance *)c, "fmi2SetRealInputDerivatives", SET_STATES,
                            "not supported (canInterpolateInputs=false)");
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return core_unsupported((Instance *)c, "fmi2GetRealOutputDerivatives", GET_STATES,
                            "not supported (maxOutputDerivativeOrder=0)");
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    return core_do_step((Instance *)c, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    return core_unsupported((Instance *)c, "fmi2CancelStep", ALL_STATES,
                            "no step is pending (fmi2DoStep never returns fmi2Pending)");
}

static fmi2Status no_status(Instance *inst, const char *fn, int kind)
{
    fmu_log(inst, fmi2Discard, "%s: status kind %d is not provided by this FMU", fn, kind);
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *inst = (Instance *)c;
    (void)value;
    if (!core_check(inst, "fmi2GetStatus", STATUS_STATES)) return fmi2Error;
    return no_status(inst, "fmi2GetStatus", (int)s);
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *inst = (Instance *)c;
    if (!core_check(inst, "fmi2GetRealStatus", STATUS_STATES)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return no_status(inst, "fmi2GetRealStatus", (int)s);
    if (!value) {
        fmu_log(inst, fmi2Error, "fmi2GetRealStatus: value is NULL");
        return fmi2Error;
    }
    *value = core_last_time(inst);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    Instance *inst = (Instance *)c;
    (void)value;
    if (!core_check(inst, "fmi2GetIntegerStatus", STATUS_STATES)) return fmi2Error;
    return no_status(inst, "fmi2GetIntegerStatus", (int)s);
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *inst = (Instance *)c;
    if (!core_check(inst, "fmi2GetBooleanStatus", STATUS_STATES)) return fmi2Error;
    if (s != fmi2Terminated) return no_status(inst, "fmi2GetBooleanStatus", (int)s);
    if (!value) {
        fmu_log(inst, fmi2Error, "fmi2GetBooleanStatus: value is NULL");
        return fmi2Error;
    }
    *value = core_terminate_requested(inst) ? fmi2True : fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Instance *inst = (Instance *)c;
    (void)value;
    if (!core_check(inst, "fmi2GetStringStatus", STATUS_STATES)) return fmi2Error;
    return no_status(inst, "fmi2GetStringStatus", (int)s);
}

/* ------------------------------------------------------------------------------------ */
/* Model Exchange */

FMI2_Export fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    return core_me_enter_event_mode((Instance *)c, "fmi2EnterEventMode");
}

FMI2_Export fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    Instance *inst = (Instance *)c;
    int changed = 0;
    fmi2Status status;
    if (!eventInfo) {
        if (core_check(inst, "fmi2NewDiscreteStates", ALL_STATES))
            fmu_log(inst, fmi2Error, "fmi2NewDiscreteStates: eventInfo is NULL");
        return fmi2Error;
    }
    status = core_me_update(inst, "fmi2NewDiscreteStates", &changed);
    /* The modes settle within one call: no further iteration, no time event. */
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = status > fmi2Warning ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return status;
}

FMI2_Export fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    return core_me_enter_continuous_time((Instance *)c, "fmi2EnterContinuousTimeMode");
}

FMI2_Export fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    fmi2Status status = core_me_completed_step((Instance *)c, "fmi2CompletedIntegratorStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return status;
}

FMI2_Export fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    return core_me_set_time((Instance *)c, "fmi2SetTime", time);
}

FMI2_Export fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    return core_me_set_states((Instance *)c, "fmi2SetContinuousStates", x, nx);
}

FMI2_Export fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    return core_me_vector((Instance *)c, "fmi2GetDerivatives", ME_DERIVATIVES, derivatives, nx);
}

FMI2_Export fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    return core_me_vector((Instance *)c, "fmi2GetEventIndicators", ME_EVENT_INDICATORS, eventIndicators, ni);
}

FMI2_Export fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    return core_me_vector((Instance *)c, "fmi2GetContinuousStates", ME_STATES_VECTOR, x, nx);
}

FMI2_Export fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    return core_me_vector((Instance *)c, "fmi2GetNominalsOfContinuousStates", ME_NOMINALS, x_nominal, nx);
}
