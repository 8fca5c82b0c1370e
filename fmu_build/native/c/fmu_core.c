/* The version-neutral core of the eha-cosim native FMUs (fmu_core.h). C99, libc/libm only.
 *
 * Strict like the Modelica Reference-FMUs: every call is checked against the state
 * machine of the co-simulation interface and answered with Error and a log line when
 * it comes out of order; a set with an unknown value reference, a variable of another
 * type, a variable that cannot be set in the current state (an output, a fixed
 * parameter after initialization), a NaN/inf or a value outside the declared min/max
 * is refused with Error and changes nothing. Parameters the declared bounds cannot
 * express (C > 0, say) are checked by the model at ExitInitializationMode (Error, a log
 * line naming them). Discard comes only from DoStep when the model cannot complete the
 * step (the state is left at the last communication point) and from status queries
 * the FMU cannot answer.
 *
 * Logging goes through the host's logger. Categories: logStatusError (on from
 * instantiation), logStatusDiscard, logStatusWarning, logAll (on when instantiated
 * with loggingOn); SetDebugLogging switches the named ones, or all when none is named.
 *
 * FMU state: the whole instance (call state, times, every variable, the model's
 * plain-data state). Serialized bytes carry a magic, a format version, the model
 * identifier, the GUID, the sizes and a checksum; anything else is refused with Error. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MODEL_DATA_VARIABLES
#include "fmu_core.h"

#define INSTANCE_MAGIC 0x45484131u /* "EHA1" */
#define STATE_MAGIC "EHAFMUS"
#define SERIAL_MAGIC "EHAFMU2S"
#define SERIAL_VERSION 1u
/* How far a doStep's currentCommunicationPoint may lie from the expected one (the last
 * point plus the last step): TIME_TOL_REL of the time, some 4500 ulps, far above the
 * rounding of t0 + n h or of a running sum (a few ulps each), plus TIME_TOL_STEP of the
 * step, for masters that round their time grid (to whole nanoseconds, say). */
#define TIME_TOL_REL 1e-12
#define TIME_TOL_STEP 1e-6

enum { CAT_ERROR = 1, CAT_DISCARD = 2, CAT_WARNING = 4, CAT_ALL = 8 };
static const char *const CATEGORY_NAMES[] = {"logStatusError", "logStatusDiscard",
                                             "logStatusWarning", "logAll"};

/* The part of the instance an FMU state holds besides the model's own data. */
typedef struct {
    int state;          /* ST_* */
    int terminate_requested;
    double t_start;
    double t_last;      /* the next expected communication point: the master's last
                         * point plus its step (never a running sum of the FMU's own) */
    double values[N_VARS];
} Core;

struct Instance {
    unsigned magic;
    char *name;
    HostCallbacks cb;
    int fmi_version;    /* 2 or 3: the type names of log lines */
    int me;             /* instantiated for Model Exchange */
    const char *call;   /* the FMI function being served */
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

/* ------------------------------------------------------------------------------------ */
/* memory and logging */

static void *mem_alloc(const HostCallbacks *cb, size_t n)
{
    void *p = cb->allocate ? cb->allocate(n, 1) : calloc(n, 1);
    if (p) memset(p, 0, n);
    return p;
}

static void mem_free(const Instance *inst, void *p)
{
    if (!p) return;
    if (inst->cb.release) inst->cb.release(p);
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

void fmu_log(Instance *inst, fmi2Status status, const char *fmt, ...)
{
    unsigned cat = category_of(status);
    char text[1024];
    va_list ap;
    if (!inst || !inst->cb.log) return;
    if (!(inst->categories & cat) && !(inst->categories & CAT_ALL)) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    inst->cb.log(&inst->cb, inst->name, status, category_name(cat), text);
}

double fmu_start_time(const Instance *inst) { return inst->core.t_start; }

const char *fmu_call(const Instance *inst) { return inst->call ? inst->call : "?"; }

static const char *state_name(int state)
{
    switch (state) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step mode";
    case ST_STEP_FAILED: return "step failed (the last doStep returned Discard)";
    case ST_TERMINATED: return "terminated";
    case ST_EVENT_MODE: return "event mode";
    case ST_CONTINUOUS_TIME: return "continuous-time mode";
    default: return "unknown";
    }
}

int core_check(Instance *inst, const char *fn, int expected)
{
    if (!inst || inst->magic != INSTANCE_MAGIC) return 0;
    inst->call = fn;
    if (!(inst->core.state & expected)) {
        fmu_log(inst, fmi2Error, "%s: illegal call sequence: not allowed in state '%s'", fn,
                state_name(inst->core.state));
        return 0;
    }
    return 1;
}

int core_null_arrays(Instance *inst, const char *fn, size_t nvr, const void *vr, const void *value)
{
    if (nvr > 0 && (!vr || !value)) {
        fmu_log(inst, fmi2Error, "%s: vr or value is NULL with nvr = %lu", fn, (unsigned long)nvr);
        return 1;
    }
    return 0;
}

static const char *type_name(const Instance *inst, int type)
{
    if (inst->fmi_version >= 3) return type == VT_REAL ? "Float64" : type == VT_INTEGER ? "Int32" : "Boolean";
    return type == VT_REAL ? "Real" : type == VT_INTEGER ? "Integer" : "Boolean";
}

static const char *causality_name(int c)
{
    static const char *const n[] = {"parameter", "calculatedParameter", "input", "output",
                                    "local", "independent"};
    return (c >= 0 && c <= CA_INDEPENDENT) ? n[c] : "?";
}

fmi2Status core_unsupported(Instance *inst, const char *fn, int states, const char *why)
{
    if (!core_check(inst, fn, states)) return fmi2Error;
    fmu_log(inst, fmi2Error, "%s: %s", fn, why);
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------ */
/* life cycle */

fmi2Status core_set_debug_logging(Instance *inst, const char *fn, int on, size_t n, const char *const names[])
{
    unsigned bits = 0;
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (n == 0) {
        bits = CAT_ERROR | CAT_DISCARD | CAT_WARNING | CAT_ALL;
    } else {
        if (!names) {
            fmu_log(inst, fmi2Error, "%s: categories is NULL with nCategories = %lu", fn, (unsigned long)n);
            return fmi2Error;
        }
        for (size_t i = 0; i < n; i++) {
            unsigned b = 0;
            for (unsigned k = 0; k < 4; k++)
                if (names[i] && strcmp(names[i], CATEGORY_NAMES[k]) == 0) b = 1u << k;
            if (!b) {
                fmu_log(inst, fmi2Error, "%s: unknown log category '%s' (known: logStatusError, "
                        "logStatusDiscard, logStatusWarning, logAll)", fn, names[i] ? names[i] : "(null)");
                return fmi2Error;
            }
            bits |= b;
        }
    }
    if (on) inst->categories |= bits;
    else inst->categories &= ~bits;
    return fmi2OK;
}

static void set_start_values(Instance *inst)
{
    for (int i = 0; i < N_VARS; i++) inst->core.values[i] = VARS[i].start;
}

static void instantiate_error(const HostCallbacks *cb, const char *who, const char *fmt, ...)
{
    char text[512];
    va_list ap;
    if (!cb->log) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    cb->log(cb, who, fmi2Error, "logStatusError", text);
}

Instance *core_instantiate(const char *fn, const char *name, const char *token, const HostCallbacks *cb,
                           int logging_on, int fmi_version, int model_exchange)
{
    Instance *inst;
    const char *who = name ? name : "(null)";
    if (!name || !name[0]) {
        instantiate_error(cb, who, "%s: instanceName must be a non-empty string", fn);
        return NULL;
    }
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        instantiate_error(cb, who, "%s: %s '%s' does not match this FMU's '%s'", fn,
                          fmi_version >= 3 ? "instantiationToken" : "GUID", token ? token : "(null)", MODEL_GUID);
        return NULL;
    }
    if (model_exchange && N_STATES == 0) {
        instantiate_error(cb, who, "%s: %s supports co-simulation only", fn, MODEL_IDENTIFIER_STRING);
        return NULL;
    }
    inst = (Instance *)mem_alloc(cb, sizeof(Instance));
    if (!inst) {
        instantiate_error(cb, who, "%s: out of memory", fn);
        return NULL;
    }
    inst->cb = *cb;
    inst->name = (char *)mem_alloc(cb, strlen(name) + 1);
    inst->model = mem_alloc(cb, model_state_size());
    if (!inst->name || !inst->model) {
        if (inst->name) mem_free(inst, inst->name);
        if (inst->model) mem_free(inst, inst->model);
        mem_free(inst, inst);
        instantiate_error(cb, who, "%s: out of memory", fn);
        return NULL;
    }
    strcpy(inst->name, name);
    inst->magic = INSTANCE_MAGIC;
    inst->fmi_version = fmi_version;
    inst->me = model_exchange;
    inst->call = fn;
    inst->categories = CAT_ERROR | (logging_on ? (CAT_DISCARD | CAT_WARNING | CAT_ALL) : 0u);
    inst->core.state = ST_INSTANTIATED;
    set_start_values(inst);
    model_reset(inst, inst->core.values, inst->model);
    return inst;
}

void core_free(Instance *inst)
{
    if (!inst || inst->magic != INSTANCE_MAGIC) return;
    inst->magic = 0;
    mem_free(inst, inst->model);
    mem_free(inst, inst->name);
    mem_free(inst, inst);
}

fmi2Status core_setup_experiment(Instance *inst, const char *fn, double start, int stop_defined, double stop)
{
    if (!core_check(inst, fn, ST_INSTANTIATED)) return fmi2Error;
    if (!isfinite(start)) {
        fmu_log(inst, fmi2Error, "%s: startTime = %g is not finite", fn, start);
        return fmi2Error;
    }
    if (stop_defined && !(stop >= start)) {
        fmu_log(inst, fmi2Error, "%s: stopTime = %g is before startTime = %g", fn, stop, start);
        return fmi2Error;
    }
    inst->core.t_start = start;
    return fmi2OK;
}

fmi2Status core_enter_initialization(Instance *inst, const char *fn)
{
    if (!core_check(inst, fn, ST_INSTANTIATED)) return fmi2Error;
    inst->core.state = ST_INITIALIZATION;
    return fmi2OK;
}

fmi2Status core_exit_initialization(Instance *inst, const char *fn)
{
    fmi2Status status;
    if (!core_check(inst, fn, ST_INITIALIZATION)) return fmi2Error;
    status = model_initialize(inst, inst->core.values, inst->model);
    if (status > fmi2Warning) return fmi2Error; /* stays in initialization mode */
    inst->core.state = inst->me ? ST_EVENT_MODE : ST_STEP_COMPLETE;
    inst->core.t_last = inst->core.t_start;
    inst->core.terminate_requested = 0;
    model_outputs(inst, inst->core.values, inst->model, 1);
    return status;
}

fmi2Status core_terminate(Instance *inst, const char *fn)
{
    if (!core_check(inst, fn, ST_STEP_COMPLETE | ST_STEP_FAILED | ME_STATES)) return fmi2Error;
    inst->core.state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status core_reset(Instance *inst, const char *fn)
{
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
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

const double *core_get_values(Instance *inst, const char *fn, int type, size_t nvr, const unsigned vr[],
                              const void *value, long extra_vr)
{
    if (!core_check(inst, fn, GET_STATES)) return NULL;
    if (core_null_arrays(inst, fn, nvr, vr, value)) return NULL;
    for (size_t i = 0; i < nvr; i++) {
        if (extra_vr >= 0 && vr[i] == (unsigned long)extra_vr) continue;
        if (vr[i] >= N_VARS) {
            fmu_log(inst, fmi2Error, "%s: unknown value reference %u", fn, (unsigned)vr[i]);
            return NULL;
        }
        if (VARS[vr[i]].type != type) {
            fmu_log(inst, fmi2Error, "%s: value reference %u (%s) is a %s variable, not %s", fn,
                    (unsigned)vr[i], VARS[vr[i]].name, type_name(inst, VARS[vr[i]].type), type_name(inst, type));
            return NULL;
        }
    }
    refresh_outputs(inst);
    return inst->core.values;
}

fmi2Status core_no_variables(Instance *inst, const char *fn, const char *name, size_t nvr,
                             const unsigned vr[], const void *value, int states)
{
    if (!core_check(inst, fn, states)) return fmi2Error;
    if (core_null_arrays(inst, fn, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        fmu_log(inst, fmi2Error, "%s: %s has no %s variables (value reference %u)", fn,
                MODEL_IDENTIFIER_STRING, name, (unsigned)vr[0]);
        return fmi2Error;
    }
    return fmi2OK;
}

int core_settable(Instance *inst, const char *fn, int type, unsigned vr, double value)
{
    const VarInfo *v;
    int allowed;
    if (vr >= N_VARS) {
        fmu_log(inst, fmi2Error, "%s: unknown value reference %u", fn, vr);
        return 0;
    }
    v = &VARS[vr];
    if (v->type != type) {
        fmu_log(inst, fmi2Error, "%s: value reference %u (%s) is a %s variable, not %s", fn, vr, v->name,
                type_name(inst, v->type), type_name(inst, type));
        return 0;
    }
    if (v->causality == CA_INPUT) allowed = SET_STATES;
    else if (v->causality == CA_PARAMETER && v->variability == VA_TUNABLE)
        allowed = ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT_MODE;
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
        fmu_log(inst, fmi2Error, "%s: %s %s = %g is not finite", fn, causality_name(v->causality), v->name, value);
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

void core_store(Instance *inst, unsigned vr, double value)
{
    inst->core.values[vr] = value;
    if (inst->core.state & (ST_STEP_COMPLETE | ME_STATES)) inst->outputs_stale = 1;
}

/* ------------------------------------------------------------------------------------ */
/* stepping */

/* Whether currentCommunicationPoint t is the expected point tl, to within TIME_TOL_REL
 * of the time and TIME_TOL_STEP of the step h. */
static int is_expected_time(double t, double tl, double h)
{
    double scale = fabs(t) > fabs(tl) ? fabs(t) : fabs(tl);
    return isfinite(t) && fabs(t - tl) <= TIME_TOL_REL * scale + TIME_TOL_STEP * h;
}

fmi2Status core_do_step(Instance *inst, const char *fn, double t, double h)
{
    double tl;
    fmi2Status status;
    if (inst && inst->magic == INSTANCE_MAGIC && inst->me) {
        fmu_log(inst, fmi2Error, "%s: the instance is a Model Exchange one", fn);
        return fmi2Error;
    }
    if (!core_check(inst, fn, ST_STEP_COMPLETE)) return fmi2Error;
    if (!(h > 0.0) || !isfinite(h)) {
        fmu_log(inst, fmi2Error, "%s: communicationStepSize = %g must be > 0 and finite", fn, h);
        return fmi2Error;
    }
    tl = inst->core.t_last;
    if (!is_expected_time(t, tl, h)) {
        fmu_log(inst, fmi2Error, "%s: currentCommunicationPoint = %.17g is not the last "
                "communication point %.17g", fn, t, tl);
        return fmi2Error;
    }
    /* The step runs from the master's t: a master stepping t0 + n h and one summing its
     * steps are both followed exactly, at any step count. */
    status = model_do_step(inst, inst->core.values, inst->model, t, h);
    if (status == fmi2OK) {
        inst->core.t_last = t + h;
        model_outputs(inst, inst->core.values, inst->model, 1);
        inst->outputs_stale = 0;
        return fmi2OK;
    }
    /* A refused step is no ending: fmi2Terminated and fmi3DoStep's terminateSimulation
     * stay false, so a host reports the failure instead of ending the run as if the
     * model had finished. */
    inst->core.state = ST_STEP_FAILED;
    return fmi2Discard;
}

double core_last_time(const Instance *inst)
{
    return inst->core.state == ST_INSTANTIATED || inst->core.state == ST_INITIALIZATION ? inst->core.t_start
                                                                                        : inst->core.t_last;
}

int core_terminate_requested(const Instance *inst) { return inst->core.terminate_requested; }

/* ------------------------------------------------------------------------------------ */
/* FMU state */

static size_t state_object_size(void) { return sizeof(StateObject) + model_state_size(); }

static int is_state_object(const StateObject *s)
{
    return s && memcmp(s->magic, STATE_MAGIC, sizeof s->magic) == 0 && strcmp(s->guid, MODEL_GUID) == 0;
}

static StateObject *new_state_object(Instance *inst)
{
    StateObject *s = (StateObject *)mem_alloc(&inst->cb, state_object_size());
    if (!s) return NULL;
    memcpy(s->magic, STATE_MAGIC, sizeof s->magic);
    strcpy(s->guid, MODEL_GUID);
    return s;
}

fmi2Status core_get_state(Instance *inst, const char *fn, void **state)
{
    StateObject *s;
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!state) {
        fmu_log(inst, fmi2Error, "%s: FMUstate is NULL", fn);
        return fmi2Error;
    }
    s = (StateObject *)*state;
    if (s && !is_state_object(s)) {
        fmu_log(inst, fmi2Error, "%s: *FMUstate is not NULL and not a %s FMU state", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    if (!s && !(s = new_state_object(inst))) {
        fmu_log(inst, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    s->core = inst->core;
    memcpy(s + 1, inst->model, model_state_size());
    *state = s;
    return fmi2OK;
}

static int core_valid(const Core *core)
{
    int st = core->state;
    if (st != ST_INSTANTIATED && st != ST_INITIALIZATION && st != ST_STEP_COMPLETE &&
        st != ST_STEP_FAILED && st != ST_TERMINATED && st != ST_EVENT_MODE && st != ST_CONTINUOUS_TIME)
        return 0;
    if (!isfinite(core->t_start) || !isfinite(core->t_last)) return 0;
    if (core->terminate_requested != 0 && core->terminate_requested != 1) return 0;
    for (int i = 0; i < N_VARS; i++)
        if (!isfinite(core->values[i])) return 0;
    return 1;
}

fmi2Status core_set_state(Instance *inst, const char *fn, const void *state)
{
    const StateObject *s = (const StateObject *)state;
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!is_state_object(s)) {
        fmu_log(inst, fmi2Error, "%s: not a %s FMU state (NULL or foreign)", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    inst->core = s->core;
    memcpy(inst->model, s + 1, model_state_size());
    inst->outputs_stale = 0;
    return fmi2OK;
}

fmi2Status core_free_state(Instance *inst, const char *fn, void **state)
{
    StateObject *s;
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!state || !*state) return fmi2OK;
    s = (StateObject *)*state;
    if (!is_state_object(s)) {
        fmu_log(inst, fmi2Error, "%s: not a %s FMU state", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    memset(s->magic, 0, sizeof s->magic);
    mem_free(inst, s);
    *state = NULL;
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

fmi2Status core_serialized_size(Instance *inst, const char *fn, const void *state, size_t *size)
{
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!is_state_object((const StateObject *)state) || !size) {
        fmu_log(inst, fmi2Error, "%s: not a %s FMU state, or size is NULL", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    *size = serialized_size();
    return fmi2OK;
}

fmi2Status core_serialize(Instance *inst, const char *fn, const void *state, unsigned char *bytes, size_t size)
{
    const StateObject *s = (const StateObject *)state;
    unsigned char *p = bytes;
    uint32_t u;
    uint64_t h;
    char field[ID_LEN];
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!is_state_object(s)) {
        fmu_log(inst, fmi2Error, "%s: not a %s FMU state", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    if (!bytes || size < serialized_size()) {
        fmu_log(inst, fmi2Error, "%s: buffer of %lu bytes, %lu needed", fn, (unsigned long)size,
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
    h = fnv1a(bytes, (size_t)(p - bytes));
    memcpy(p, &h, 8);
    return fmi2OK;
}

/* The header of serialized bytes belongs to this build; otherwise a log line and 0. */
static int header_valid(Instance *inst, const char *fn, const unsigned char *p, size_t size)
{
    uint32_t version, core_size, model_size;
    uint64_t h;
    char field[ID_LEN];
    if (size < HEADER_SIZE || memcmp(p, SERIAL_MAGIC, 8) != 0) {
        fmu_log(inst, fmi2Error, "%s: %lu bytes are not a serialized eha-cosim FMU state", fn, (unsigned long)size);
        return 0;
    }
    memcpy(&version, p + 8, 4);
    if (version != SERIAL_VERSION) {
        fmu_log(inst, fmi2Error, "%s: serialized state format version %u, this FMU reads %u", fn,
                (unsigned)version, SERIAL_VERSION);
        return 0;
    }
    memcpy(field, p + 12, ID_LEN); field[ID_LEN - 1] = '\0';
    if (strcmp(field, MODEL_IDENTIFIER_STRING) != 0) {
        printable(field);
        fmu_log(inst, fmi2Error, "%s: the state belongs to model '%s', not %s", fn, field, MODEL_IDENTIFIER_STRING);
        return 0;
    }
    memcpy(field, p + 12 + ID_LEN, ID_LEN); field[ID_LEN - 1] = '\0';
    if (strcmp(field, MODEL_GUID) != 0) {
        printable(field);
        fmu_log(inst, fmi2Error, "%s: the state comes from another build of %s (GUID %s, this one %s)", fn,
                MODEL_IDENTIFIER_STRING, field, MODEL_GUID);
        return 0;
    }
    memcpy(&core_size, p + 12 + 2 * ID_LEN, 4);
    memcpy(&model_size, p + 16 + 2 * ID_LEN, 4);
    if (core_size != sizeof(Core) || model_size != model_state_size() || size != serialized_size()) {
        fmu_log(inst, fmi2Error, "%s: %lu bytes with sizes %u/%u, expected %lu bytes", fn, (unsigned long)size,
                (unsigned)core_size, (unsigned)model_size, (unsigned long)serialized_size());
        return 0;
    }
    memcpy(&h, p + size - 8, 8);
    if (h != fnv1a(p, size - 8)) {
        fmu_log(inst, fmi2Error, "%s: checksum mismatch: the serialized state is corrupt", fn);
        return 0;
    }
    return 1;
}

fmi2Status core_deserialize(Instance *inst, const char *fn, const unsigned char *p, size_t size, void **state)
{
    StateObject *s, *copy;
    if (!core_check(inst, fn, ALL_STATES)) return fmi2Error;
    if (!state || (!p && size > 0)) {
        fmu_log(inst, fmi2Error, "%s: serializedState or FMUstate is NULL", fn);
        return fmi2Error;
    }
    if (!header_valid(inst, fn, p, size)) return fmi2Error;
    s = (StateObject *)*state;
    if (s && !is_state_object(s)) {
        fmu_log(inst, fmi2Error, "%s: *FMUstate is not NULL and not a %s FMU state", fn, MODEL_IDENTIFIER_STRING);
        return fmi2Error;
    }
    /* Check the contents on an aligned copy, before anything is overwritten. */
    if (!(copy = new_state_object(inst))) {
        fmu_log(inst, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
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
    *state = s;
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------ */
/* Model Exchange */

/* A live Model Exchange instance in one of the expected states. */
static int me_check(Instance *inst, const char *fn, int expected)
{
    if (!core_check(inst, fn, expected)) return 0;
    if (!inst->me) {
        fmu_log(inst, fmi2Error, "%s: the instance is a co-simulation one", fn);
        return 0;
    }
    return 1;
}

fmi2Status core_me_enter_event_mode(Instance *inst, const char *fn)
{
    if (!me_check(inst, fn, ME_STATES)) return fmi2Error;
    inst->core.state = ST_EVENT_MODE;
    return fmi2OK;
}

fmi2Status core_me_enter_continuous_time(Instance *inst, const char *fn)
{
    if (!me_check(inst, fn, ST_EVENT_MODE)) return fmi2Error;
    inst->core.state = ST_CONTINUOUS_TIME;
    return fmi2OK;
}

fmi2Status core_me_completed_step(Instance *inst, const char *fn)
{
    return me_check(inst, fn, ST_CONTINUOUS_TIME) ? fmi2OK : fmi2Error;
}

#if N_STATES > 0
fmi2Status core_me_update(Instance *inst, const char *fn, int *states_changed)
{
    fmi2Status status;
    *states_changed = 0;
    if (!me_check(inst, fn, ST_EVENT_MODE)) return fmi2Error;
    status = model_me_update(inst, inst->core.values, inst->model, states_changed);
    inst->outputs_stale = 1;
    return status;
}

fmi2Status core_me_set_time(Instance *inst, const char *fn, double t)
{
    if (!me_check(inst, fn, ME_STATES)) return fmi2Error;
    if (!isfinite(t)) {
        fmu_log(inst, fmi2Error, "%s: time = %g is not finite", fn, t);
        return fmi2Error;
    }
    inst->core.t_last = t;
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status core_me_set_states(Instance *inst, const char *fn, const double x[], size_t n)
{
    if (!me_check(inst, fn, ST_CONTINUOUS_TIME)) return fmi2Error;
    if (!x || n != N_STATES) {
        fmu_log(inst, fmi2Error, "%s: %lu states given (x %s), %s has %d", fn, (unsigned long)n,
                x ? "set" : "NULL", MODEL_IDENTIFIER_STRING, N_STATES);
        return fmi2Error;
    }
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            fmu_log(inst, fmi2Error, "%s: state %s = %g is not finite", fn, VARS[STATE_VR[i]].name, x[i]);
            return fmi2Error;
        }
    }
    model_me_set_states(inst->model, x);
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status core_me_vector(Instance *inst, const char *fn, int what, double out[], size_t n)
{
    size_t expected = what == ME_EVENT_INDICATORS ? N_EVENT_INDICATORS : N_STATES;
    if (!me_check(inst, fn, GET_STATES & ~ST_INITIALIZATION)) return fmi2Error;
    if ((!out && n > 0) || n != expected) {
        fmu_log(inst, fmi2Error, "%s: a vector of %lu (%s) asked, %s has %lu", fn, (unsigned long)n,
                out ? "set" : "NULL", MODEL_IDENTIFIER_STRING, (unsigned long)expected);
        return fmi2Error;
    }
    switch (what) {
    case ME_STATES_VECTOR: model_me_get_states(inst->model, out); break;
    case ME_DERIVATIVES: model_me_derivatives(inst->core.values, inst->model, out); break;
    case ME_EVENT_INDICATORS: model_me_event_indicators(inst->core.values, inst->model, out); break;
    default: memcpy(out, STATE_NOMINAL, sizeof STATE_NOMINAL); break; /* model.interface's */
    }
    return fmi2OK;
}
fmi2Status core_me_directional(Instance *inst, const char *fn, const unsigned unknown[], size_t n_unknown,
                               const unsigned known[], size_t n_known, const double seed[], double out[])
{
    if (!core_check(inst, fn, GET_STATES & ~ST_INITIALIZATION)) return fmi2Error;
    if (!inst->me) {
        fmu_log(inst, fmi2Error, "%s: not provided for co-simulation (providesDirectionalDerivative=false "
                "in <CoSimulation>)", fn);
        return fmi2Error;
    }
    if ((n_unknown > 0 && (!unknown || !out)) || (n_known > 0 && (!known || !seed))) {
        fmu_log(inst, fmi2Error, "%s: an array is NULL with nUnknown = %lu, nKnown = %lu", fn,
                (unsigned long)n_unknown, (unsigned long)n_known);
        return fmi2Error;
    }
    for (size_t j = 0; j < n_known; j++) {
        if (!isfinite(seed[j])) {
            fmu_log(inst, fmi2Error, "%s: seed %g for value reference %u is not finite", fn, seed[j], known[j]);
            return fmi2Error;
        }
    }
    return model_me_directional(inst, inst->core.values, inst->model, unknown, n_unknown, known, n_known, seed,
                                out);
}
#else
/* A model without states never has a Model Exchange instance: me_check logs why. */
fmi2Status core_me_update(Instance *inst, const char *fn, int *states_changed)
{
    *states_changed = 0;
    (void)me_check(inst, fn, ST_EVENT_MODE);
    return fmi2Error;
}

fmi2Status core_me_set_time(Instance *inst, const char *fn, double t)
{
    (void)t;
    (void)me_check(inst, fn, ME_STATES);
    return fmi2Error;
}

fmi2Status core_me_set_states(Instance *inst, const char *fn, const double x[], size_t n)
{
    (void)x; (void)n;
    (void)me_check(inst, fn, ST_CONTINUOUS_TIME);
    return fmi2Error;
}

fmi2Status core_me_vector(Instance *inst, const char *fn, int what, double out[], size_t n)
{
    (void)what; (void)out; (void)n;
    (void)me_check(inst, fn, GET_STATES);
    return fmi2Error;
}

fmi2Status core_me_directional(Instance *inst, const char *fn, const unsigned unknown[], size_t n_unknown,
                               const unsigned known[], size_t n_known, const double seed[], double out[])
{
    (void)unknown; (void)n_unknown; (void)known; (void)n_known; (void)seed; (void)out;
    if (core_check(inst, fn, ALL_STATES))
        fmu_log(inst, fmi2Error, "%s: not provided (providesDirectionalDerivative=false)", fn);
    return fmi2Error;
}
#endif
