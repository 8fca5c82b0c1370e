/* Test FMU of the co-simulation master tests: a self-contained FMI 2.0 co-simulation
 * slave ("probe") with a variable of every FMI 2.0 type. tests/cosim_fmus/probe.py
 * writes its modelDescription.xml (the same binary serves several capability-flag
 * variants) and builds it with fmu_build.native.builder.compile_library.
 *
 * Value references:
 *   Real     0 u (input), 1 y = k u + c (output, depends on u), 2 k, 3 c (tunable
 *            parameters), 4 t_end (fixed parameter), 5 x (output: the time reached),
 *            6 z (output: the integral of u over time, u extrapolated over each step
 *            with the first derivative fmi2SetRealInputDerivatives last gave it)
 *   Integer  0 i_in (input), 1 i_out = i_in (output), 2 n (output: steps made),
 *            3 e_in (Enumeration input, start 1), 4 e_out = e_in (Enumeration output)
 *   Boolean  0 b_in (input), 1 b_out = b_in (output), 2 strict, 3 terminate (fixed
 *            parameters)
 *   String   0 s_in (input), 1 s_out = s_in (output)
 *
 * A step that would pass t_end ends the model there: fmi2DoStep returns fmi2Discard,
 * fmi2GetBooleanStatus(fmi2Terminated) is then true and
 * fmi2GetRealStatus(fmi2LastSuccessfulTime) is t_end; with terminate false the step is
 * refused (fmi2Discard) and the model stays where it was, not terminated. With strict true, a step that
 * ends after the stop time given to fmi2SetupExperiment returns fmi2Error, and so does
 * a step that does not start where the last one ended (to 1e-12 relative). fmi2GetFMUstate/SetFMUstate
 * save and restore the whole state. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define STR_MAX 256

typedef struct {
    double real[7];
    double du; /* first derivative of u over a step (fmi2SetRealInputDerivatives) */
    int ints[5];
    int bools[4];
    char str[2][STR_MAX];
    double time;
    int terminated;
} State;

typedef struct {
    State s;
    fmi2CallbackFunctions cb;
    char name[128];
    int stop_defined;
    double stop;
    int initialized;
} Probe;

static const double REAL_START[7] = {0.0, 0.0, 1.0, 0.0, 1e300, 0.0, 0.0};

static void say(Probe *p, fmi2Status st, const char *msg)
{
    if (p->cb.logger)
        p->cb.logger(p->cb.componentEnvironment, p->name, st, st == fmi2OK ? "logAll" : "logStatusError", "%s",
                     msg);
}

static void outputs(Probe *p)
{
    State *s = &p->s;
    s->real[1] = s->real[2] * s->real[0] + s->real[3];
    s->ints[1] = s->ints[0];
    s->ints[4] = s->ints[3];
    s->bools[1] = s->bools[0];
    memcpy(s->str[1], s->str[0], STR_MAX);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging)
{
    (void)guid; (void)resources; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || !cb)
        return NULL;
    Probe *p = calloc(1, sizeof(Probe));
    if (!p)
        return NULL;
    p->cb = *cb;
    snprintf(p->name, sizeof p->name, "%s", name ? name : "");
    memcpy(p->s.real, REAL_START, sizeof REAL_START);
    p->s.bools[2] = p->s.bools[3] = 1;
    p->s.ints[3] = 1;
    return p;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop)
{
    Probe *p = c;
    (void)tol_defined; (void)tol;
    p->s.time = start;
    p->s.real[5] = start;
    p->stop_defined = stop_defined;
    p->stop = stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Probe *p = c;
    p->initialized = 1;
    outputs(p);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    say(c, fmi2OK, "fmi2Terminate");
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

static int bad_vr(Probe *p, const fmi2ValueReference vr[], size_t n, unsigned count, const char *fn)
{
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= count) {
            char msg[96];
            snprintf(msg, sizeof msg, "%s: no value reference %u", fn, vr[i]);
            say(p, fmi2Error, msg);
            return 1;
        }
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 7, "fmi2GetReal"))
        return fmi2Error;
    if (!p->initialized)
        outputs(p);
    for (size_t i = 0; i < n; i++)
        v[i] = p->s.real[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 5, "fmi2GetInteger"))
        return fmi2Error;
    outputs(p);
    for (size_t i = 0; i < n; i++)
        v[i] = p->s.ints[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 4, "fmi2GetBoolean"))
        return fmi2Error;
    outputs(p);
    for (size_t i = 0; i < n; i++)
        v[i] = p->s.bools[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 2, "fmi2GetString"))
        return fmi2Error;
    outputs(p);
    for (size_t i = 0; i < n; i++)
        v[i] = p->s.str[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 7, "fmi2SetReal"))
        return fmi2Error;
    for (size_t i = 0; i < n; i++)
        p->s.real[vr[i]] = v[i];
    if (p->initialized)
        outputs(p);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 5, "fmi2SetInteger"))
        return fmi2Error;
    for (size_t i = 0; i < n; i++)
        p->s.ints[vr[i]] = v[i];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 4, "fmi2SetBoolean"))
        return fmi2Error;
    for (size_t i = 0; i < n; i++)
        p->s.bools[vr[i]] = v[i] != 0;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    Probe *p = c;
    if (bad_vr(p, vr, n, 2, "fmi2SetString"))
        return fmi2Error;
    for (size_t i = 0; i < n; i++)
        snprintf(p->s.str[vr[i]], STR_MAX, "%s", v[i] ? v[i] : "");
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Probe *p = c;
    if (!*state)
        *state = malloc(sizeof(State));
    if (!*state)
        return fmi2Error;
    memcpy(*state, &p->s, sizeof(State));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    Probe *p = c;
    memcpy(&p->s, state, sizeof(State));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    (void)c; (void)s; (void)size;
    return fmi2Error;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    (void)c; (void)s; (void)b; (void)n;
    return fmi2Error;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{
    (void)c; (void)b; (void)n; (void)s;
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dz[],
                                        fmi2Real dv[])
{
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dz; (void)dv;
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{
    Probe *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0 || order[i] != 1) {
            char msg[96];
            snprintf(msg, sizeof msg, "fmi2SetRealInputDerivatives: vr %u order %d (u, order 1 only)", vr[i],
                     order[i]);
            say(p, fmi2Error, msg);
            return fmi2Error;
        }
        p->s.du = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[])
{
    (void)c; (void)vr; (void)n; (void)order; (void)v;
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    Probe *p = c;
    State *s = &p->s;
    char msg[160];
    (void)no_prior;
    if (s->terminated) {
        say(p, fmi2Error, "fmi2DoStep after the model terminated");
        return fmi2Error;
    }
    if (s->bools[2] && (t - s->time > 1e-12 * (1.0 + s->time) || s->time - t > 1e-12 * (1.0 + s->time))) {
        snprintf(msg, sizeof msg, "step from %.17g, but the last step ended at %.17g", t, s->time);
        say(p, fmi2Error, msg);
        return fmi2Error;
    }
    if (s->bools[2] && p->stop_defined && t + h > p->stop) {
        snprintf(msg, sizeof msg, "step to %.17g exceeds the stop time %.17g", t + h, p->stop);
        say(p, fmi2Error, msg);
        return fmi2Error;
    }
    if (t + h > s->real[4] && !s->bools[3]) {
        snprintf(msg, sizeof msg, "step to %.17g refused (t_end = %.17g)", t + h, s->real[4]);
        say(p, fmi2Discard, msg);
        return fmi2Discard;
    }
    if (t + h > s->real[4]) {
        s->time = s->real[5] = s->real[4];
        s->terminated = 1;
        snprintf(msg, sizeof msg, "the model ends at t_end = %.17g", s->real[4]);
        say(p, fmi2Discard, msg);
        return fmi2Discard;
    }
    s->time = s->real[5] = t + h;
    s->real[6] += h * (s->real[0] + 0.5 * h * s->du);
    s->ints[2] += 1;
    outputs(p);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    Probe *p = c;
    if (k != fmi2LastSuccessfulTime)
        return fmi2Discard;
    *v = p->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    Probe *p = c;
    if (k != fmi2Terminated)
        return fmi2Discard;
    *v = p->s.terminated;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}
