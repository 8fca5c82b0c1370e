/* Interface between the shared FMI 2.0 layer (fmi2_layer.c) and one model file
 * (eha_plant.c, qft_controller.c or signal_table.c). Part of the eha-cosim native FMUs; C99, libc/libm only.
 *
 * The layer owns the instance: the call-state machine, the value of every variable
 * (indexed by value reference, Integer and Boolean held as doubles), argument checks,
 * logging and the FMU state. A model keeps its own plain-data state (no pointers, so
 * the layer can copy and serialize it byte for byte) and implements the hooks below.
 * model_data.h is generated at build time (fmu_build/native/generate.py): the variable
 * table, the GUID and the model's constants. */
#ifndef EHA_NATIVE_MODEL_H
#define EHA_NATIVE_MODEL_H

#include <stddef.h>
#include "fmi2Functions.h"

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

/* Call states of the co-simulation state machine (FMI 2.0 section 4.2.4). */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_FAILED = 1 << 3,   /* the last doStep returned fmi2Discard */
    ST_TERMINATED = 1 << 4
};

typedef struct Instance Instance;

/* Log through the host's logger, honouring the categories set by fmi2SetDebugLogging.
 * status selects the category: fmi2Error logStatusError, fmi2Discard logStatusDiscard,
 * fmi2Warning logStatusWarning, anything else logAll. */
void fmu_log(Instance *inst, fmi2Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* The start time set by fmi2SetupExperiment (0 before it). */
double fmu_start_time(const Instance *inst);

/* --- hooks every model implements -------------------------------------------------- */

/* Size in bytes of the model's plain-data state. */
size_t model_state_size(void);

/* Back to the state after instantiation (values[] already hold the start values). */
void model_reset(Instance *inst, double *values, void *state);

/* fmi2ExitInitializationMode: check every parameter (log a line naming the first bad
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

#endif
