/* Interface between the version-neutral core (fmu_core.c) and one model file
 * (eha_plant.c, qft_controller.c or signal_table.c). Part of the eha-cosim native FMUs; C99, libc/libm only.
 * The FMI 2.0 and FMI 3.0 adapters (fmi2_layer.c, fmi3_layer.c) sit on the core; a model
 * file knows neither.
 *
 * The core owns the instance: the call-state machine, the value of every variable
 * (indexed by value reference, Integer and Boolean held as doubles), argument checks,
 * logging and the FMU state. A model keeps its own plain-data state (no pointers, so
 * the layer can copy and serialize it byte for byte) and implements the hooks below.
 * model_data.h is generated at build time (fmu_build/native/generate.py): the variable
 * table, the GUID and the model's constants. */
#ifndef EHA_NATIVE_MODEL_H
#define EHA_NATIVE_MODEL_H

#include <stddef.h>
/* The hooks answer with fmi2Status (its enumeration only; no FMI 2.0 function is
 * declared here). FMI 3.0 numbers its statuses alike (OK 0, Warning 1, Discard 2,
 * Error 3, Fatal 4), so the FMI 3.0 adapter passes them on unchanged. */
#include "fmi2FunctionTypes.h"

/* Static linking beside other FMUs: with FMI2_FUNCTION_PREFIX or FMI3_FUNCTION_PREFIX
 * defined (say -DFMI2_FUNCTION_PREFIX=EHA_), every external symbol of the core and the
 * model file carries the prefix too, as the FMI functions do, so two of these FMUs
 * link into one program. */
#if defined(FMI3_FUNCTION_PREFIX)
#define FMU_SYMBOL_PREFIX FMI3_FUNCTION_PREFIX
#elif defined(FMI2_FUNCTION_PREFIX)
#define FMU_SYMBOL_PREFIX FMI2_FUNCTION_PREFIX
#endif
#ifdef FMU_SYMBOL_PREFIX
#define FMU_PASTE_(a, b) a##b
#define FMU_PASTE(a, b) FMU_PASTE_(a, b)
#define FMU_SYMBOL(name) FMU_PASTE(FMU_SYMBOL_PREFIX, name)
#define fmu_log FMU_SYMBOL(fmu_log)
#define fmu_start_time FMU_SYMBOL(fmu_start_time)
#define fmu_call FMU_SYMBOL(fmu_call)
#define model_state_size FMU_SYMBOL(model_state_size)
#define model_reset FMU_SYMBOL(model_reset)
#define model_initialize FMU_SYMBOL(model_initialize)
#define model_do_step FMU_SYMBOL(model_do_step)
#define model_outputs FMU_SYMBOL(model_outputs)
#define model_state_valid FMU_SYMBOL(model_state_valid)
#endif

enum { VT_REAL = 0, VT_INTEGER = 1, VT_BOOLEAN = 2 };
enum { CA_PARAMETER = 0, CA_CALCULATED_PARAMETER, CA_INPUT, CA_OUTPUT, CA_LOCAL, CA_INDEPENDENT };
enum { VA_CONSTANT = 0, VA_FIXED, VA_TUNABLE, VA_DISCRETE, VA_CONTINUOUS };

typedef struct {
    const char *name;
    int type;        /* VT_* */
    int causality;   /* CA_* */
    int variability; /* VA_* */
    double start;    /* 0 where the variable has no start value */
    int has_min, has_max;
    double min, max; /* declared bounds (checked on every set) */
} VarInfo;

#include "model_data.h"

/* Call states of the co-simulation state machine (FMI 2.0 section 4.2.4; FMI 3.0
 * section 4.2.2 names them Instantiated, Initialization Mode, Step Mode, Terminated). */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_FAILED = 1 << 3,   /* the last doStep returned Discard */
    ST_TERMINATED = 1 << 4,
    ST_EVENT_MODE = 1 << 5,    /* Model Exchange (FMI 2.0 section 3.2.3) */
    ST_CONTINUOUS_TIME = 1 << 6
};

typedef struct Instance Instance;

/* Log through the host's logger, honouring the categories set by SetDebugLogging.
 * status selects the category: fmi2Error logStatusError, fmi2Discard logStatusDiscard,
 * fmi2Warning logStatusWarning, anything else logAll. */
void fmu_log(Instance *inst, fmi2Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* The start time of the experiment (0 before initialization sets it). */
double fmu_start_time(const Instance *inst);

/* The FMI function being served, e.g. "fmi2DoStep" or "fmi3DoStep", for log lines. */
const char *fmu_call(const Instance *inst);

/* --- hooks every model implements -------------------------------------------------- */

/* Size in bytes of the model's plain-data state. */
size_t model_state_size(void);

/* Back to the state after instantiation (values[] already hold the start values). */
void model_reset(Instance *inst, double *values, void *state);

/* ExitInitializationMode: check every parameter (log a line naming the first bad
 * one and return fmi2Error), then set the initial state. */
fmi2Status model_initialize(Instance *inst, double *values, void *state);

/* One communication step [t, t + h) with the inputs held: fmi2OK, or fmi2Discard (and the
 * state left as it was, with a log line) when the step cannot be completed. */
fmi2Status model_do_step(Instance *inst, double *values, void *state, double t, double h);

/* Write the outputs into values[]. In initialization mode (initialized == 0) from the
 * parameters and inputs set so far, after it from the model state. */
void model_outputs(Instance *inst, double *values, const void *state, int initialized);

/* A restored FMU state is plausible (enumerations in range, numbers finite). */
int model_state_valid(const double *values, const void *state);

/* --- Model Exchange hooks: a model whose model_data.h has N_STATES > 0 ------------- */
#if N_STATES > 0
#ifdef FMU_SYMBOL_PREFIX
#define model_me_get_states FMU_SYMBOL(model_me_get_states)
#define model_me_set_states FMU_SYMBOL(model_me_set_states)
#define model_me_derivatives FMU_SYMBOL(model_me_derivatives)
#define model_me_event_indicators FMU_SYMBOL(model_me_event_indicators)
#define model_me_update FMU_SYMBOL(model_me_update)
#define model_me_directional FMU_SYMBOL(model_me_directional)
#endif

/* The continuous states x[N_STATES], and writing them (finite, checked by the core). */
void model_me_get_states(const void *state, double x[]);
void model_me_set_states(void *state, const double x[]);
/* Their time derivatives at the current state, time and inputs (values[]). */
void model_me_derivatives(const double *values, void *state, double dx[]);
/* The event indicators z[N_EVENT_INDICATORS]: a mode changes where one changes sign. */
void model_me_event_indicators(const double *values, const void *state, double z[]);
/* Event iteration: bring the discrete state (modes) in line with the continuous one;
 * *states_changed = 1 when that moved a continuous state. fmi2Error (with a log line)
 * when the modes do not settle. */
fmi2Status model_me_update(Instance *inst, const double *values, void *state, int *states_changed);
/* Directional derivative of the unknowns (derivatives or states) with respect to the
 * knowns (states or inputs): out[i] = sum_j d unknown[i] / d known[j] seed[j], from the
 * analytic Jacobian. fmi2Error (with a log line) for a reference it does not cover. */
fmi2Status model_me_directional(Instance *inst, const double *values, void *state, const unsigned unknown[],
                                size_t n_unknown, const unsigned known[], size_t n_known, const double seed[],
                                double out[]);
#endif

#endif
