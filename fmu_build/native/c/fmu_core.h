/* The version-neutral core of the eha-cosim native FMUs, as the FMI adapters
 * (fmi2_layer.c, fmi3_layer.c) see it. C99, libc/libm only.
 *
 * The core holds the instance (name, host callbacks, log categories, call state,
 * times, the value of every variable by value reference, the model's plain-data
 * state) and does everything the two standards share: the call-state machine, the
 * checks of value references, types, causality, variability, NaN/inf and declared
 * bounds on every get and set, logging, the calling of the model hooks (model.h), and
 * the FMU state with its checked serialization. An adapter maps its standard's
 * functions and types onto these calls; every function takes the name of the FMI
 * function it serves (fn), which the log lines carry. */
#ifndef EHA_NATIVE_FMU_CORE_H
#define EHA_NATIVE_FMU_CORE_H

#include <stddef.h>
#include "model.h"

#ifdef FMU_SYMBOL_PREFIX
#define core_instantiate FMU_SYMBOL(core_instantiate)
#define core_free FMU_SYMBOL(core_free)
#define core_check FMU_SYMBOL(core_check)
#define core_null_arrays FMU_SYMBOL(core_null_arrays)
#define core_set_debug_logging FMU_SYMBOL(core_set_debug_logging)
#define core_setup_experiment FMU_SYMBOL(core_setup_experiment)
#define core_enter_initialization FMU_SYMBOL(core_enter_initialization)
#define core_exit_initialization FMU_SYMBOL(core_exit_initialization)
#define core_terminate FMU_SYMBOL(core_terminate)
#define core_reset FMU_SYMBOL(core_reset)
#define core_get_values FMU_SYMBOL(core_get_values)
#define core_settable FMU_SYMBOL(core_settable)
#define core_store FMU_SYMBOL(core_store)
#define core_no_variables FMU_SYMBOL(core_no_variables)
#define core_do_step FMU_SYMBOL(core_do_step)
#define core_last_time FMU_SYMBOL(core_last_time)
#define core_terminate_requested FMU_SYMBOL(core_terminate_requested)
#define core_get_state FMU_SYMBOL(core_get_state)
#define core_set_state FMU_SYMBOL(core_set_state)
#define core_free_state FMU_SYMBOL(core_free_state)
#define core_serialized_size FMU_SYMBOL(core_serialized_size)
#define core_serialize FMU_SYMBOL(core_serialize)
#define core_deserialize FMU_SYMBOL(core_deserialize)
#define core_unsupported FMU_SYMBOL(core_unsupported)
#define core_me_enter_event_mode FMU_SYMBOL(core_me_enter_event_mode)
#define core_me_update FMU_SYMBOL(core_me_update)
#define core_me_enter_continuous_time FMU_SYMBOL(core_me_enter_continuous_time)
#define core_me_completed_step FMU_SYMBOL(core_me_completed_step)
#define core_me_set_time FMU_SYMBOL(core_me_set_time)
#define core_me_set_states FMU_SYMBOL(core_me_set_states)
#define core_me_vector FMU_SYMBOL(core_me_vector)
#define core_me_directional FMU_SYMBOL(core_me_directional)
#endif

/* What the host gave at instantiation, in the adapter's terms. */
typedef struct HostCallbacks HostCallbacks;
struct HostCallbacks {
    /* The adapter's sender of one finished log line (plain text, not a format). */
    void (*log)(const HostCallbacks *cb, const char *instance_name, fmi2Status status,
                const char *category, const char *message);
    void (*host_logger)(void);                  /* the host's logger, called by log (cast back) */
    void *env;                                  /* the host's environment pointer */
    void *(*allocate)(size_t nobj, size_t size); /* NULL: calloc */
    void (*release)(void *obj);                 /* NULL: free */
};

/* The call states of the FMI function families (ST_* bit sets). */
#define ME_STATES (ST_EVENT_MODE | ST_CONTINUOUS_TIME)
#define ALL_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | \
                    ME_STATES)
#define GET_STATES (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ME_STATES)
#define SET_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ME_STATES)
#define STATUS_STATES (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)

/* A new instance in state Instantiated, or NULL with a log line (through cb) when the
 * name is empty, the token is not this build's GUID, Model Exchange is asked of a model
 * without states, or memory runs out. fmi_version (2 or 3) selects the type names of
 * log lines; model_exchange the interface type. */
Instance *core_instantiate(const char *fn, const char *name, const char *token, const HostCallbacks *cb,
                           int logging_on, int fmi_version, int model_exchange);
void core_free(Instance *inst);

/* inst is a live instance in one of the expected states (ST_* bits); otherwise a log
 * line (when inst is an instance) and 0. Remembers fn for fmu_call. */
int core_check(Instance *inst, const char *fn, int expected);

/* nvr > 0 with a NULL array: log and 1. */
int core_null_arrays(Instance *inst, const char *fn, size_t nvr, const void *vr, const void *value);

fmi2Status core_set_debug_logging(Instance *inst, const char *fn, int on, size_t n, const char *const names[]);
fmi2Status core_setup_experiment(Instance *inst, const char *fn, double start, int stop_defined, double stop);
fmi2Status core_enter_initialization(Instance *inst, const char *fn);
fmi2Status core_exit_initialization(Instance *inst, const char *fn);
fmi2Status core_terminate(Instance *inst, const char *fn);
fmi2Status core_reset(Instance *inst, const char *fn);

/* The values array for a get of nvr variables of the given type (VT_*), after the
 * state, array, reference and type checks and with the outputs brought up to date;
 * NULL (and a log line) when a check fails. extra_vr: one more value reference the
 * adapter serves itself (FMI 3.0's time), or -1. */
const double *core_get_values(Instance *inst, const char *fn, int type, size_t nvr, const unsigned vr[],
                              const void *value, long extra_vr);

/* Variable vr of the given type may take value now (reference, type, causality and
 * variability against the call state, finite, within min/max); otherwise a log line. */
int core_settable(Instance *inst, const char *fn, int type, unsigned vr, double value);
/* Write a checked value. */
void core_store(Instance *inst, unsigned vr, double value);

/* A get or set of a type this FMU has no variable of: fmi2OK for nvr == 0, else
 * fmi2Error naming the first value reference. */
fmi2Status core_no_variables(Instance *inst, const char *fn, const char *type_name, size_t nvr,
                             const unsigned vr[], const void *value, int states);

/* One communication step from t (which must be the last communication point) of length h. */
fmi2Status core_do_step(Instance *inst, const char *fn, double t, double h);
double core_last_time(const Instance *inst);
int core_terminate_requested(const Instance *inst);

/* FMU state (FMI 2.0 section 2.1.8, FMI 3.0 section 2.2.6.4). */
fmi2Status core_get_state(Instance *inst, const char *fn, void **state);
fmi2Status core_set_state(Instance *inst, const char *fn, const void *state);
fmi2Status core_free_state(Instance *inst, const char *fn, void **state);
fmi2Status core_serialized_size(Instance *inst, const char *fn, const void *state, size_t *size);
fmi2Status core_serialize(Instance *inst, const char *fn, const void *state, unsigned char *bytes, size_t size);
fmi2Status core_deserialize(Instance *inst, const char *fn, const unsigned char *bytes, size_t size,
                            void **state);

/* --- Model Exchange (FMI 2.0 section 3.2.3) ----------------------------------------- */
fmi2Status core_me_enter_event_mode(Instance *inst, const char *fn);
/* Event iteration (the model's modes): *states_changed when a continuous state moved. */
fmi2Status core_me_update(Instance *inst, const char *fn, int *states_changed);
fmi2Status core_me_enter_continuous_time(Instance *inst, const char *fn);
fmi2Status core_me_completed_step(Instance *inst, const char *fn);
fmi2Status core_me_set_time(Instance *inst, const char *fn, double t);
fmi2Status core_me_set_states(Instance *inst, const char *fn, const double x[], size_t n);
/* The vectors a host reads: what = ME_STATES_VECTOR, ME_DERIVATIVES, ME_EVENT_INDICATORS
 * or ME_NOMINALS, n their length (N_STATES or N_EVENT_INDICATORS). */
enum { ME_STATES_VECTOR, ME_DERIVATIVES, ME_EVENT_INDICATORS, ME_NOMINALS };
fmi2Status core_me_vector(Instance *inst, const char *fn, int what, double out[], size_t n);
/* Directional derivatives of a Model Exchange instance (model_me_directional); a
 * co-simulation instance does not provide them. */
fmi2Status core_me_directional(Instance *inst, const char *fn, const unsigned unknown[], size_t n_unknown,
                               const unsigned known[], size_t n_known, const double seed[], double out[]);

/* A function this FMU does not provide: fmi2Error with a log line giving why. */
fmi2Status core_unsupported(Instance *inst, const char *fn, int states, const char *why);

#endif
