/* The FMI 2.0 co-simulation layer shared by the eha-cosim native FMUs. C99, libc/libm only.
 *
 * Strict like the Modelica Reference-FMUs: every call is checked against the state
 * machine of FMI 2.0 section 4.2.4 and answered with fmi2Error and a log line when it
 * comes out of order; a set with an unknown value reference, a variable of another type,
 * a variable that cannot be set in the current state (an output, a fixed parameter after
 * initialization), a NaN/inf or a value outside the declared min/max is refused with
 * fmi2Error and changes nothing. Parameters the declared bounds cannot express (C > 0,
 * say) are checked by the model at fmi2ExitInitializationMode (fmi2Error, a log line
 * naming them). fmi2Discard comes only from fmi2DoStep when the model cannot complete
 * the step (the state is left at the last communication point, fmi2LastSuccessfulTime
 * tells where) and from status queries the FMU cannot answer.
 *
 * Logging goes through the host's logger. Categories: logStatusError (on from
 * instantiation), logStatusDiscard, logStatusWarning, logAll (on when instantiated
 * with loggingOn); fmi2SetDebugLogging switches the named ones, or all when none is
 * named.
 *
 * FMU state: the whole instance (call state, times, every variable, the model's
 * plain-data state). Serialized bytes carry a magic, a format version, the model
 * identifier, the GUID, the sizes and a checksum; anything else is refused with
 * fmi2Error. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define MODEL_DATA_VARIABLES
#include "model.h"

#define INSTANCE_MAGIC 0x45484131u /* "EHA1" */
#define STATE_MAGIC "EHAFMUS"
#define SERIAL_MAGIC "EHAFMU2S"
#define SERIAL_VERSION 1u
#define TIME_TOL 1e-9 /* relative to max(1, |t|): masters counting nanoseconds round */

enum { CAT_ERROR = 1, CAT_DISCARD = 2, CAT_WARNING = 4, CAT_ALL = 8 };
static const char *const CATEGORY_NAMES[] = {"logStatusError", "logStatusDiscard",
                                             "logStatusWarning", "logAll"};

/* The part of the instance an FMU state holds besides the model's own data. */
typedef struct {
    int state;          /* ST_* */
    int terminate_requested;
    double t_start;
    double t_last;      /* the last communication point */
    double values[N_VARS];
} Core;

struct Instance {
    unsigned magic;
    char *name;
    fmi2CallbackFunctions cb;
    fmi2ComponentEnvironment env;
    unsigned categories;
    int outputs_stale;  /* an input changed in step mode since the outputs were computed */
    Core core;
    void *model;        /* model_state_size() bytes */
};

typedef struct {
    char magic[8];
    char guid[64];
    Core core;
    /* model state follows */
} StateObject;

#define ALL_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)
#define GET_STATES (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)
#define SET_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE)

/* ------------------------------------------------------------------------------------ */
/* memory and logging */

static void *mem_alloc(const Instance *inst, const fmi2CallbackFunctions *cb, size_t n)
{
    const fmi2CallbackFunctions *f = inst ? &inst->cb : cb;
    void *p = (f && f->allocateMemory) ? f->allocateMemory(n, 1) : calloc(n, 1);
    if (p) memset(p, 0, n);
    return p;
}

static void mem_free(const Instance *inst, void *p)
{
    if (!p) return;
    if (inst->cb.freeMemory) inst->cb.freeMemory(p);
    else free(p);
}

static unsigned category_of(fmi2Status status)
{
    switch (status) {
    case fmi2Error: case fmi2Fatal: return CAT_ERROR;
    case fmi2Discard: return CAT_DISCARD;
    case fmi2Warning: return CAT_WARNING;
    default: return CAT_ALL;
    }
}

static const char *category_name(unsigned cat)
{
    switch (cat) {
    case CAT_ERROR: return CATEGORY_NAMES[0];
    case CAT_DISCARD: return CATEGORY_NAMES[1];
    case CAT_WARNING: return CATEGORY_NAMES[2];
    default: return CATEGORY_NAMES[3];
    }
}

/* The logger's message is a printf format: escape '%'. */
static void emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name,
                 fmi2Status status, const char *category, const char *text)
{
    char buf[2048];
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof buf; i++) {
        if (text[i] == '%') buf[j++] = '%';
        buf[j++] = text[i];
    }
    buf[j] = '\0';
    logger(env, name, status, category, buf);
}

double fmu_start_time(const Instance *inst) { return inst->core.t_start; }

void fmu_log(Instance *inst, fmi2Status status, const char *fmt, ...)
{
    unsigned cat = category_of(status);
    char text[1024];
    va_list ap;
    if (!inst || !inst->cb.logger) return;
    if (!(inst->categories & cat) && !(inst->categories & CAT_ALL)) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(inst->cb.logger, inst->env, inst->name, status, category_name(cat), text);
}

static const char *state_name(int state)
{
    switch (state) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step mode";
    case ST_STEP_FAILED: return "step failed (the last fmi2DoStep returned fmi2Discard)";
    case ST_TERMINATED: return "terminated";
    default: return "unknown";
    }
}

/* A valid instance in one of the expected states; otherwise log and say no. */
static int check(Instance *inst, const char *fn, int expected)
{
    if (!inst || inst->magic != INSTANCE_MAGIC) return 0;
    if (!(inst->core.state & expected)) {
        fmu_log(inst, fmi2Error, "%s: illegal call sequence: not allowed in state '%s'", fn,
                state_name(inst->core.state));
        return 0;
    }
    return 1;
}

static int null_arrays(Instance *inst, const char *fn, size_t nvr, const void *vr, const void *value)
{
    if (nvr > 0 && (!vr || !value)) {
        fmu_log(inst, fmi2Error, "%s: vr or value is NULL with nvr = %lu", fn, (unsigned long)nvr);
        return 1;
    }
    return 0;
}

static const char *type_name(int type)
{
    return type == VT_REAL ? "Real" : type == VT_INTEGER ? "Integer" : "Boolean";
}

static const char *causality_name(int c)
{
    static const char *const n[] = {"parameter", "calculatedParameter", "input", "output",
                                    "local", "independent"};
    return (c >= 0 && c <= CA_INDEPENDENT) ? n[c] : "?";
}

/* ------------------------------------------------------------------------------------ */
/* common functions */

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    Instance *inst = (Instance *)c;
    unsigned bits = 0;
    if (!check(inst, "fmi2SetDebugLogging", ALL_STATES)) return fmi2Error;
    if (nCategories == 0) {
        bits = CAT_ERROR | CAT_DISCARD | CAT_WARNING | CAT_ALL;
    } else {
        if (!categories) {
            fmu_log(inst, fmi2Error, "fmi2SetDebugLogging: categories is NULL with nCategories = %lu",
                    (unsigned long)nCategories);
            return fmi2Error;
        }
        for (size_t i = 0; i < nCategories; i++) {
            unsigned b = 0;
            for (unsigned k = 0; k < 4; k++)
                if (categories[i] && strcmp(categories[i], CATEGORY_NAMES[k]) == 0) b = 1u << k;
            if (!b) {
                fmu_log(inst, fmi2Error, "fmi2SetDebugLogging: unknown log category '%s' (known: "
                        "logStatusError, logStatusDiscard, logStatusWarning, logAll)",
                        categories[i] ? categories[i] : "(null)");
                return fmi2Error;
            }
            bits |= b;
        }
    }
    if (loggingOn) inst->categories |= bits;
    else inst->categories &= ~bits;
    return fmi2OK;
}

static void set_start_values(Instance *inst)
{
    for (int i = 0; i < N_VARS; i++) inst->core.values[i] = VARS[i].start;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *inst;
    const char *who = instanceName ? instanceName : "(null)";
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
#define INST_FAIL(...) do { if (functions->logger) { char t_[512]; snprintf(t_, sizeof t_, __VA_ARGS__); \
        emit(functions->logger, functions->componentEnvironment, who, fmi2Error, "logStatusError", t_); } \
        return NULL; } while (0)
    if (!instanceName || !instanceName[0])
        INST_FAIL("fmi2Instantiate: instanceName must be a non-empty string");
    if (fmuType != fmi2CoSimulation)
        INST_FAIL("fmi2Instantiate: %s supports co-simulation only (fmuType %d)", MODEL_IDENTIFIER_STRING,
                  (int)fmuType);
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0)
        INST_FAIL("fmi2Instantiate: GUID '%s' does not match this FMU's '%s'",
                  fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
    inst = (Instance *)mem_alloc(NULL, functions, sizeof(Instance));
    if (!inst) INST_FAIL("fmi2Instantiate: out of memory");
    inst->cb = *functions;
    inst->env = functions->componentEnvironment;
    inst->name = (char *)mem_alloc(NULL, functions, strlen(instanceName) + 1);
    inst->model = mem_alloc(NULL, functions, model_state_size());
    if (!inst->name || !inst->model) {
        if (inst->name) mem_free(inst, inst->name);
        if (inst->model) mem_free(inst, inst->model);
        mem_free(inst, inst);
        INST_FAIL("fmi2Instantiate: out of memory");
    }
#undef INST_FAIL
    strcpy(inst->name, instanceName);
    inst->magic = INSTANCE_MAGIC;
    inst->categories = CAT_ERROR | (loggingOn ? (CAT_DISCARD | CAT_WARNING | CAT_ALL) : 0u);
    inst->core.state = ST_INSTANTIATED;
    set_start_values(inst);
    model_reset(inst, inst->core.values, inst->model);
    return inst;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (!inst || inst->magic != INSTANCE_MAGIC) return;
    inst->magic = 0;
    mem_free(inst, inst->model);
    mem_free(inst, inst->name);
    mem_free(inst, inst);
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *inst = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    if (!check(inst, "fmi2SetupExperiment", ST_INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime)) {
        fmu_log(inst, fmi2Error, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        fmu_log(inst, fmi2Error, "fmi2SetupExperiment: stopTime = %g is before startTime = %g",
                stopTime, startTime);
        return fmi2Error;
    }
    inst->core.t_start = startTime;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2EnterInitializationMode", ST_INSTANTIATED)) return fmi2Error;
    inst->core.state = ST_INITIALIZATION;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    fmi2Status status;
    if (!check(inst, "fmi2ExitInitializationMode", ST_INITIALIZATION)) return fmi2Error;
    status = model_initialize(inst, inst->core.values, inst->model);
    if (status > fmi2Warning) return fmi2Error; /* stays in initialization mode */
    inst->core.state = ST_STEP_COMPLETE;
    inst->core.t_last = inst->core.t_start;
    inst->core.terminate_requested = 0;
    model_outputs(inst, inst->core.values, inst->model, 1);
    return status;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2Terminate", ST_STEP_COMPLETE | ST_STEP_FAILED)) return fmi2Error;
    inst->core.state = ST_TERMINATED;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2Reset", ALL_STATES)) return fmi2Error;
    memset(&inst->core, 0, sizeof inst->core);
    inst->outputs_stale = 0;
    inst->core.state = ST_INSTANTIATED;
    set_start_values(inst);
    memset(inst->model, 0, model_state_size());
    model_reset(inst, inst->core.values, inst->model);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------ */
/* get / set */

static void refresh_outputs(Instance *inst)
{
    /* Before exitInitializationMode the outputs follow the parameters and inputs set so
     * far; after it the state and the inputs (an output may depend directly on one). */
    if (inst->core.state == ST_INITIALIZATION) {
        model_outputs(inst, inst->core.values, inst->model, 0);
    } else if (inst->outputs_stale) {
        model_outputs(inst, inst->core.values, inst->model, 1);
        inst->outputs_stale = 0;
    }
}

static int get_check(Instance *inst, const char *fn, int type, size_t nvr, const fmi2ValueReference vr[],
                     const void *value)
{
    if (!check(inst, fn, GET_STATES)) return 0;
    if (null_arrays(inst, fn, nvr, vr, value)) return 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARS) {
            fmu_log(inst, fmi2Error, "%s: unknown value reference %u", fn, (unsigned)vr[i]);
            return 0;
        }
        if (VARS[vr[i]].type != type) {
            fmu_log(inst, fmi2Error, "%s: value reference %u (%s) is a %s variable, not %s", fn,
                    (unsigned)vr[i], VARS[vr[i]].name, type_name(VARS[vr[i]].type), type_name(type));
            return 0;
        }
    }
    refresh_outputs(inst);
    return 1;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *inst = (Instance *)c;
    if (!get_check(inst, "fmi2GetReal", VT_REAL, nvr, vr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = inst->core.values[vr[i]];
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[])
{
    Instance *inst = (Instance *)c;
    if (!get_check(inst, "fmi2GetInteger", VT_INTEGER, nvr, vr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = (fmi2Integer)inst->core.values[vr[i]];
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[])
{
    Instance *inst = (Instance *)c;
    if (!get_check(inst, "fmi2GetBoolean", VT_BOOLEAN, nvr, vr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) value[i] = inst->core.values[vr[i]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[])
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2GetString", GET_STATES)) return fmi2Error;
    if (null_arrays(inst, "fmi2GetString", nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        fmu_log(inst, fmi2Error, "fmi2GetString: %s has no String variables (value reference %u)",
                MODEL_IDENTIFIER_STRING, (unsigned)vr[0]);
        return fmi2Error;
    }
    return fmi2OK;
}

/* Whether variable vr of the given type may take value now; logs why not. */
static int settable(Instance *inst, const char *fn, int type, fmi2ValueReference vr, double value)
{
    const VarInfo *v;
    int allowed;
    if (vr >= N_VARS) {
        fmu_log(inst, fmi2Error, "%s: unknown value reference %u", fn, (unsigned)vr);
        return 0;
    }
    v = &VARS[vr];
    if (v->type != type) {
        fmu_log(inst, fmi2Error, "%s: value reference %u (%s) is a %s variable, not %s", fn,
                (unsigned)vr, v->name, type_name(v->type), type_name(type));
        return 0;
    }
    if (v->causality == CA_INPUT) allowed = SET_STATES;
    else if (v->causality == CA_PARAMETER && v->variability == VA_TUNABLE) allowed = SET_STATES;
    else if (v->causality == CA_PARAMETER && v->variability == VA_FIXED)
        allowed = ST_INSTANTIATED | ST_INITIALIZATION;
    else allowed = 0;
    if (!(inst->core.state & allowed)) {
        if (allowed)
            fmu_log(inst, fmi2Error, "%s: %s %s is %s: it cannot be set in state '%s'", fn,
                    causality_name(v->causality), v->name,
                    v->variability == VA_FIXED ? "fixed" : "not settable", state_name(inst->core.state));
        else
            fmu_log(inst, fmi2Error, "%s: %s (%s) cannot be set", fn, v->name, causality_name(v->causality));
        return 0;
    }
    if (!isfinite(value)) {
        fmu_log(inst, fmi2Error, "%s: %s %s = %g is not finite", fn, causality_name(v->causality),
                v->name, value);
        return 0;
    }
    if ((v->has_min && value < v->min) || (v->has_max && value > v->max)) {
        if (v->has_min && v->has_max)
            fmu_log(inst, fmi2Error, "%s: %s %s = %.17g is outside [%.17g, %.17g]", fn,
                    causality_name(v->causality), v->name, value, v->min, v->max);
        else if (v->has_min)
            fmu_log(inst, fmi2Error, "%s: %s %s = %.17g must be >= %.17g", fn,
                    causality_name(v->causality), v->name, value, v->min);
        else
            fmu_log(inst, fmi2Error, "%s: %s %s = %.17g must be <= %.17g", fn,
                    causality_name(v->causality), v->name, value, v->max);
        return 0;
    }
    return 1;
}

/* All or nothing: a refused value leaves every variable as it was. */
#define SET_BODY(FN, TYPE, CONVERT)                                                           \
    Instance *inst = (Instance *)c;                                                          \
    int ok = 1;                                                                              \
    if (!check(inst, FN, SET_STATES)) return fmi2Error;                                      \
    if (null_arrays(inst, FN, nvr, vr, value)) return fmi2Error;                             \
    for (size_t i = 0; i < nvr; i++)                                                         \
        if (!settable(inst, FN, TYPE, vr[i], CONVERT(value[i]))) ok = 0;                     \
    if (!ok) return fmi2Error;                                                               \
    for (size_t i = 0; i < nvr; i++) inst->core.values[vr[i]] = CONVERT(value[i]);           \
    if (nvr > 0 && inst->core.state == ST_STEP_COMPLETE) inst->outputs_stale = 1;            \
    return fmi2OK;

#define AS_DOUBLE(x) ((double)(x))

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[])
{
    SET_BODY("fmi2SetReal", VT_REAL, AS_DOUBLE)
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[])
{
    SET_BODY("fmi2SetInteger", VT_INTEGER, AS_DOUBLE)
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[])
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2SetBoolean", SET_STATES)) return fmi2Error;
    if (null_arrays(inst, "fmi2SetBoolean", nvr, vr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (value[i] != fmi2True && value[i] != fmi2False) {
            fmu_log(inst, fmi2Error, "fmi2SetBoolean: value %d for value reference %u is neither "
                    "fmi2True nor fmi2False", (int)value[i], (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    {
        SET_BODY("fmi2SetBoolean", VT_BOOLEAN, AS_DOUBLE)
    }
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[])
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2SetString", SET_STATES)) return fmi2Error;
    if (null_arrays(inst, "fmi2SetString", nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        fmu_log(inst, fmi2Error, "fmi2SetString: %s has no String variables (value reference %u)",
                MODEL_IDENTIFIER_STRING, (unsigned)vr[0]);
        return fmi2Error;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------ */
/* FMU state */

static size_t state_object_size(void) { return sizeof(StateObject) + model_state_size(); }

static int is_state_object(const StateObject *s)
{
    return s && memcmp(s->magic, STATE_MAGIC, sizeof s->magic) == 0 && strcmp(s->guid, MODEL_GUID) == 0;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *inst = (Instance *)c;
    StateObject *s;
    if (!check(inst, "fmi2GetFMUstate", ALL_STATES)) return fmi2Error;
    if (!FMUstate) {
        fmu_log(inst, fmi2Error, "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    s = (StateObject *)*FMUstate;
    if (s && !is_state_object(s)) {
        fmu_log(inst, fmi2Error, "fmi2GetFMUstate: *FMUstate is not NULL and not a %s FMU state",
                MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    if (!s) {
        s = (StateObject *)mem_alloc(inst, NULL, state_object_size());
        if (!s) {
            fmu_log(inst, fmi2Error, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
        memcpy(s->magic, STATE_MAGIC, sizeof s->magic);
        strcpy(s->guid, MODEL_GUID);
    }
    s->core = inst->core;
    memcpy(s + 1, inst->model, model_state_size());
    *FMUstate = s;
    return fmi2OK;
}

static int core_valid(const Core *core)
{
    int st = core->state;
    if (st != ST_INSTANTIATED && st != ST_INITIALIZATION && st != ST_STEP_COMPLETE &&
        st != ST_STEP_FAILED && st != ST_TERMINATED)
        return 0;
    if (!isfinite(core->t_start) || !isfinite(core->t_last)) return 0;
    if (core->terminate_requested != 0 && core->terminate_requested != 1) return 0;
    for (int i = 0; i < N_VARS; i++)
        if (!isfinite(core->values[i])) return 0;
    return 1;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *inst = (Instance *)c;
    const StateObject *s = (const StateObject *)FMUstate;
    if (!check(inst, "fmi2SetFMUstate", ALL_STATES)) return fmi2Error;
    if (!is_state_object(s)) {
        fmu_log(inst, fmi2Error, "fmi2SetFMUstate: not a %s FMU state (NULL or foreign)", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    inst->core = s->core;
    memcpy(inst->model, s + 1, model_state_size());
    inst->outputs_stale = 0;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *inst = (Instance *)c;
    StateObject *s;
    if (!check(inst, "fmi2FreeFMUstate", ALL_STATES)) return fmi2Error;
    if (!FMUstate || !*FMUstate) return fmi2OK;
    s = (StateObject *)*FMUstate;
    if (!is_state_object(s)) {
        fmu_log(inst, fmi2Error, "fmi2FreeFMUstate: not a %s FMU state", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    memset(s->magic, 0, sizeof s->magic);
    mem_free(inst, s);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialized layout: magic[8] version u32, identifier[64], guid[64], core size u32,
 * model size u32, 4 zero bytes, core, model state, FNV-1a 64 checksum of all that
 * precedes it (native byte order). */
#define ID_LEN 64
#define HEADER_SIZE (8 + 4 + ID_LEN + 64 + 4 + 4 + 4) /* padded to a multiple of 8 */

/* Text from foreign bytes, made printable for a log line. */
static void printable(char *s)
{
    for (; *s; s++)
        if (*s < 32 || *s > 126) *s = '?';
}

static uint64_t fnv1a(const unsigned char *p, size_t n)
{
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}

static size_t serialized_size(void) { return HEADER_SIZE + sizeof(Core) + model_state_size() + 8; }

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2SerializedFMUstateSize", ALL_STATES)) return fmi2Error;
    if (!is_state_object((const StateObject *)FMUstate) || !size) {
        fmu_log(inst, fmi2Error, "fmi2SerializedFMUstateSize: not a %s FMU state, or size is NULL",
                MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    *size = serialized_size();
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size)
{
    Instance *inst = (Instance *)c;
    const StateObject *s = (const StateObject *)FMUstate;
    unsigned char *p = (unsigned char *)serializedState;
    uint32_t u;
    uint64_t h;
    char field[ID_LEN];
    if (!check(inst, "fmi2SerializeFMUstate", ALL_STATES)) return fmi2Error;
    if (!is_state_object(s)) {
        fmu_log(inst, fmi2Error, "fmi2SerializeFMUstate: not a %s FMU state", MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    if (!serializedState || size < serialized_size()) {
        fmu_log(inst, fmi2Error, "fmi2SerializeFMUstate: buffer of %lu bytes, %lu needed", (unsigned long)size,
                (unsigned long)serialized_size());
        return fmi2Error;
    }
    memcpy(p, SERIAL_MAGIC, 8); p += 8;
    u = SERIAL_VERSION; memcpy(p, &u, 4); p += 4;
    memset(field, 0, sizeof field); strncpy(field, MODEL_IDENTIFIER_STRING, ID_LEN - 1);
    memcpy(p, field, ID_LEN); p += ID_LEN;
    memset(field, 0, sizeof field); strncpy(field, MODEL_GUID, ID_LEN - 1);
    memcpy(p, field, ID_LEN); p += ID_LEN;
    u = (uint32_t)sizeof(Core); memcpy(p, &u, 4); p += 4;
    u = (uint32_t)model_state_size(); memcpy(p, &u, 4); p += 4;
    memset(p, 0, 4); p += 4;
    memcpy(p, &s->core, sizeof(Core)); p += sizeof(Core);
    memcpy(p, s + 1, model_state_size()); p += model_state_size();
    h = fnv1a((const unsigned char *)serializedState, (size_t)(p - (unsigned char *)serializedState));
    memcpy(p, &h, 8);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate)
{
    Instance *inst = (Instance *)c;
    const unsigned char *p = (const unsigned char *)serializedState;
    uint32_t version, core_size, model_size;
    uint64_t h;
    char field[ID_LEN];
    StateObject *s, *copy;
    const char *fn = "fmi2DeSerializeFMUstate";
    if (!check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!FMUstate || (!serializedState && size > 0)) {
        fmu_log(inst, fmi2Error, "%s: serializedState or FMUstate is NULL", fn);
        return fmi2Error;
    }
    if (size < HEADER_SIZE || memcmp(p, SERIAL_MAGIC, 8) != 0) {
        fmu_log(inst, fmi2Error, "%s: %lu bytes are not a serialized eha-cosim FMU state", fn, (unsigned long)size);
        return fmi2Error;
    }
    memcpy(&version, p + 8, 4);
    if (version != SERIAL_VERSION) {
        fmu_log(inst, fmi2Error, "%s: serialized state format version %u, this FMU reads %u", fn,
                (unsigned)version, SERIAL_VERSION);
        return fmi2Error;
    }
    memcpy(field, p + 12, ID_LEN); field[ID_LEN - 1] = '\0';
    if (strcmp(field, MODEL_IDENTIFIER_STRING) != 0) {
        printable(field);
        fmu_log(inst, fmi2Error, "%s: the state belongs to model '%s', not %s", fn, field, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    memcpy(field, p + 12 + ID_LEN, ID_LEN); field[ID_LEN - 1] = '\0';
    if (strcmp(field, MODEL_GUID) != 0) {
        printable(field);
        fmu_log(inst, fmi2Error, "%s: the state comes from another build of %s (GUID %s, this one %s)", fn,
                MODEL_IDENTIFIER_STRING, field, MODEL_GUID);
        return fmi2Error;
    }
    memcpy(&core_size, p + 12 + 2 * ID_LEN, 4);
    memcpy(&model_size, p + 16 + 2 * ID_LEN, 4);
    if (core_size != sizeof(Core) || model_size != model_state_size() || size != serialized_size()) {
        fmu_log(inst, fmi2Error, "%s: %lu bytes with sizes %u/%u, expected %lu bytes", fn, (unsigned long)size,
                (unsigned)core_size, (unsigned)model_size, (unsigned long)serialized_size());
        return fmi2Error;
    }
    memcpy(&h, p + size - 8, 8);
    if (h != fnv1a(p, size - 8)) {
        fmu_log(inst, fmi2Error, "%s: checksum mismatch: the serialized state is corrupt", fn);
        return fmi2Error;
    }
    s = (StateObject *)*FMUstate;
    if (s && !is_state_object(s)) {
        fmu_log(inst, fmi2Error, "%s: *FMUstate is not NULL and not a %s FMU state", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    /* Check the contents on an aligned copy, before anything is overwritten. */
    copy = (StateObject *)mem_alloc(inst, NULL, state_object_size());
    if (!copy) {
        fmu_log(inst, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    memcpy(copy->magic, STATE_MAGIC, sizeof copy->magic);
    strcpy(copy->guid, MODEL_GUID);
    memcpy(&copy->core, p + HEADER_SIZE, sizeof(Core));
    memcpy(copy + 1, p + HEADER_SIZE + sizeof(Core), model_state_size());
    if (!core_valid(&copy->core) || !model_state_valid(copy->core.values, copy + 1)) {
        fmu_log(inst, fmi2Error, "%s: the serialized state holds invalid values", fn);
        mem_free(inst, copy);
        return fmi2Error;
    }
    if (s) {
        memcpy(s, copy, state_object_size());
        mem_free(inst, copy);
    } else {
        s = copy;
    }
    *FMUstate = s;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    Instance *inst = (Instance *)c;
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    if (!check(inst, "fmi2GetDirectionalDerivative", ALL_STATES)) return fmi2Error;
    fmu_log(inst, fmi2Error, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false)");
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------ */
/* co-simulation */

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[])
{
    Instance *inst = (Instance *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!check(inst, "fmi2SetRealInputDerivatives", SET_STATES)) return fmi2Error;
    fmu_log(inst, fmi2Error, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[])
{
    Instance *inst = (Instance *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!check(inst, "fmi2GetRealOutputDerivatives", GET_STATES)) return fmi2Error;
    fmu_log(inst, fmi2Error, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *inst = (Instance *)c;
    double t = currentCommunicationPoint, h = communicationStepSize, tl;
    fmi2Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!check(inst, "fmi2DoStep", ST_STEP_COMPLETE)) return fmi2Error;
    if (!(h > 0.0) || !isfinite(h)) {
        fmu_log(inst, fmi2Error, "fmi2DoStep: communicationStepSize = %g must be > 0 and finite", h);
        return fmi2Error;
    }
    tl = inst->core.t_last;
    if (!isfinite(t) || fabs(t - tl) > TIME_TOL * (fabs(t) > 1.0 ? fabs(t) : 1.0)) {
        fmu_log(inst, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g is not the last "
                "communication point %.17g", t, tl);
        return fmi2Error;
    }
    status = model_do_step(inst, inst->core.values, inst->model, tl, h);
    if (status == fmi2OK) {
        inst->core.t_last = tl + h;
        model_outputs(inst, inst->core.values, inst->model, 1);
        inst->outputs_stale = 0;
        return fmi2OK;
    }
    /* A refused step is no ending: fmi2Terminated stays false, so a host reports the
     * failure instead of ending the run as if the model had finished. */
    inst->core.state = ST_STEP_FAILED;
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2CancelStep", ALL_STATES)) return fmi2Error;
    fmu_log(inst, fmi2Error, "fmi2CancelStep: no step is pending (fmi2DoStep never returns fmi2Pending)");
    return fmi2Error;
}

#define STATUS_STATES (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)

static fmi2Status no_status(Instance *inst, const char *fn, int kind)
{
    fmu_log(inst, fmi2Discard, "%s: status kind %d is not provided by this FMU", fn, kind);
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance *inst = (Instance *)c;
    (void)value;
    if (!check(inst, "fmi2GetStatus", STATUS_STATES)) return fmi2Error;
    return no_status(inst, "fmi2GetStatus", (int)s);
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2GetRealStatus", STATUS_STATES)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return no_status(inst, "fmi2GetRealStatus", (int)s);
    if (!value) {
        fmu_log(inst, fmi2Error, "fmi2GetRealStatus: value is NULL");
        return fmi2Error;
    }
    *value = inst->core.t_last;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    Instance *inst = (Instance *)c;
    (void)value;
    if (!check(inst, "fmi2GetIntegerStatus", STATUS_STATES)) return fmi2Error;
    return no_status(inst, "fmi2GetIntegerStatus", (int)s);
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *inst = (Instance *)c;
    if (!check(inst, "fmi2GetBooleanStatus", STATUS_STATES)) return fmi2Error;
    if (s != fmi2Terminated) return no_status(inst, "fmi2GetBooleanStatus", (int)s);
    if (!value) {
        fmu_log(inst, fmi2Error, "fmi2GetBooleanStatus: value is NULL");
        return fmi2Error;
    }
    *value = inst->core.terminate_requested ? fmi2True : fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Instance *inst = (Instance *)c;
    (void)value;
    if (!check(inst, "fmi2GetStringStatus", STATUS_STATES)) return fmi2Error;
    return no_status(inst, "fmi2GetStringStatus", (int)s);
}
