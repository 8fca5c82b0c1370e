/* The stepping kernel: executes a run plan (cosim/plan.py) for a chunk of
 * communication steps, calling the FMUs through the function pointers of their
 * loaded libraries: per unit an FMI 2.0 or an FMI 3.0 call table.
 *
 * cosim/kernel/__init__.py builds the structs below from a Plan and calls
 * cosim_kernel_run for steps n0 .. n1 - 1. Per step n (t = t0 + n h) with
 * Gauss-Seidel every unit due (step_multiple M: every M-th point, over M h; its
 * last step, from point last_from, over last_step: what is left to the stop time,
 * cosim.plan.final_step) sets its inputs, steps and gets its outputs in turn; with
 * Jacobi all due units set, then all step, then all get. A slow unit (M > 1) gets
 * its outputs only when the step reaches one of its communication points, after
 * every unit stepped: between its points its outputs are those of its last point.
 * An input is a plain copy of a value slot (factor 1, offset 0: no arithmetic, so
 * -0.0 stays -0.0), factor * slot + offset (compiled with -ffp-contract=off:
 * rounded as Python rounds it), or the signal buffer's value at point n (one
 * column per signal). After step n a row of the recorded slots is written when
 * (n + 1) is a multiple of `every`.
 *
 * String values live in heap copies: the slots (p->strs, copied from the pointers an
 * FMU's fmi2GetString returns, which are valid only until its next call), the
 * recorded rows and snapshots (copies the caller frees with cosim_kernel_free_strings).
 *
 * An FMI 3.0 unit is called through fmi3DoStep (its out-arguments: a
 * terminateSimulation ends the chunk with status TERMINATED and the unit's
 * lastSuccessfulTime kept in the unit), fmi3Set/GetFloat64, Int32, Boolean and
 * String; fmi3Boolean is a C bool, so Boolean values pass through a bool buffer of
 * the call (`bools`) to and from the int slots.
 *
 * A Model Exchange unit with a fixed-step solver (cosim/me.py) has a kme (`me`): its
 * steps go through me_step below, which integrates it in C and calls back into
 * Python only for a step with an event.
 *
 * The run returns at n1 or at the first call whose status is above fmi2Warning
 * (a Warning continues, as in every FMI master), or whose FMU left a Python error
 * set in this interpreter (pythonfmu FMUs; the kernel is then called with the GIL
 * held and `py_err_occurred` is CPython's PyErr_Occurred): the chunk then names the
 * step, the unit, the call, the type and the status (-1 for a Python error), and
 * holds the recorded slots at the point the failed step started from.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#define KERNEL_API __attribute__((visibility("default")))
/* The per-call helpers are inlined into the step loop: a call less per FMI call
 * (benchmarks/cosim_speed.py, a'/L). */
#define HOT static inline __attribute__((always_inline))

enum { T_REAL = 0, T_INTEGER = 1, T_BOOLEAN = 2, T_STRING = 3 };
enum { CALL_SET = 0, CALL_DO_STEP = 1, CALL_GET = 2 };
#define PYTHON_ERROR (-1)
/* the status of a step after which an FMI 3.0 unit asked to end the run (terminateSimulation) */
#define TERMINATED (-2)

/* One batched fmi2Set<type> of a unit's inputs of one type. */
typedef struct {
    int type;
    int n;
    const fmi2ValueReference *vr;
    const int *source;    /* per input: slot index (>= 0) or -1 - signal column */
    const int *plain;     /* per input: 1 for a copy, 0 for factor * value + offset */
    const double *factor; /* per input */
    const double *offset; /* per input */
    void *buf;            /* n values of the type (double or int) */
    fmi3Boolean *bools;   /* FMI 3.0 Boolean: the n values as fmi3Boolean */
} kset;

/* One batched fmi2Get<type> into the slots first .. first + n - 1. */
typedef struct {
    int type;
    int n;
    const fmi2ValueReference *vr;
    int first;
    fmi2String *scratch; /* String: n pointers the FMU returns, copied into the slots */
    fmi3Boolean *bools;  /* FMI 3.0 Boolean: the n values as the FMU returns them */
} kget;

/* The call table of one instance (FMI 2.0, or FMI 3.0 when fmi3 is 1) and its calls per step.
 * What every step of an FMI 2.0 unit reads comes first, in two cache lines (an FMU's
 * step evicts them from L1: benchmarks/cosim_speed.py, a'/L). */
typedef struct {
    fmi2Component comp;
    fmi2DoStepTYPE *do_step;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    int step_multiple;
    int embeds_python;
    int n_sets;
    int n_gets;
    int fmi3;
    const kset *sets;
    const kget *gets;
    long long last_from; /* the point the last step starts from */
    double last_step;    /* its size: what is left to the stop time */
    void *me; /* a Model Exchange unit's kme (steps through cosim_me_step), or NULL */
    fmi2SetStringTYPE *set_string;
    fmi2GetStringTYPE *get_string;
    fmi3DoStepTYPE *do_step3;
    fmi3SetFloat64TYPE *set_float64;
    fmi3SetInt32TYPE *set_int32;
    fmi3SetBooleanTYPE *set_boolean3;
    fmi3SetStringTYPE *set_string3;
    fmi3GetFloat64TYPE *get_float64;
    fmi3GetInt32TYPE *get_int32;
    fmi3GetBooleanTYPE *get_boolean3;
    fmi3GetStringTYPE *get_string3;
    double last_successful; /* out: fmi3DoStep's lastSuccessfulTime of a TERMINATED step */
} kunit;

typedef struct {
    int n_units;
    kunit *units; /* stepping order (do_step writes an FMI 3.0 unit's last_successful) */
    int jacobi;
    double t0;
    double h;
    long long n_steps;
    double *real; /* value slots */
    int *ints;
    int n_signals;
    long long every;
    int n_rec_real;
    int n_rec_int;
    const int *rec_real; /* recorded slots */
    const int *rec_int;
    void *(*py_err_occurred)(void); /* NULL when no FMU runs Python */
    char **strs; /* String value slots: copies on the C heap (NULL reads as "") */
    int n_str;
    int n_rec_str;
    const int *rec_str;
    int n_slow; /* units with step_multiple > 1 */
    int direct; /* 1: plans direct_ok allows are stepped by direct_step; 0: by step */
} kplan;

typedef struct {
    long long n0;            /* in: first step */
    long long n1;            /* in: end (exclusive) */
    const double *signals;   /* in: column j of signal j: signals[j * signal_stride + n - n0] at point n */
    long long signal_stride;
    double *rows_real;       /* out: recorded rows, capacity max_rows */
    int *rows_int;
    long long max_rows;
    double *snap_real;       /* out: recorded slots at the start of the failed step */
    int *snap_int;
    long long n_rows;        /* out */
    long long reached;       /* out: the point reached (steps completed) */
    int unit;                /* out, on failure: unit index, call, type, status, time */
    int call;
    int type;
    int status;
    double time;
    char **rows_str;         /* out: recorded String rows, copies the caller frees */
    char **snap_str;         /* out: recorded String slots at the start of the failed step */
} kchunk;

HOT int failed(const kplan *p, const kunit *u, int status)
{
    if (u->embeds_python && p->py_err_occurred && p->py_err_occurred())
        return PYTHON_ERROR;
    return status > fmi2Warning ? status : 0;
}

HOT int stop(kchunk *c, int unit, int call, int type, int status, double t)
{
    c->unit = unit;
    c->call = call;
    c->type = type;
    c->status = status;
    c->time = t;
    return 1;
}

/* Copy n strings into slots (the FMU's pointers are valid only until its next call).
 * Returns 1 when out of memory. */
static int copy_strings(char **slots, const fmi2String *from, int n)
{
    for (int i = 0; i < n; i++) {
        const char *v = from[i] ? from[i] : "";
        size_t len = strlen(v) + 1;
        char *dst = realloc(slots[i], len);
        if (!dst)
            return 1;
        memcpy(dst, v, len);
        slots[i] = dst;
    }
    return 0;
}

/* A heap copy of a slot's string ("" for NULL); NULL when out of memory. */
static char *dup_slot(const char *v)
{
    v = v ? v : "";
    size_t len = strlen(v) + 1;
    char *out = malloc(len);
    if (out)
        memcpy(out, v, len);
    return out;
}

static void copy_recorded_strings(const kplan *p, char **to)
{
    for (int i = 0; i < p->n_rec_str; i++) {
        free(to[i]);
        to[i] = dup_slot(p->strs[p->rec_str[i]]);
    }
}

/* One batched set of a unit's inputs of one type, the values in op->buf (double,
 * int or string pointers); FMI 3.0 Boolean values are handed over as fmi3Boolean. */
HOT int set_call(const kunit *u, const kset *op)
{
    size_t n = (size_t)op->n;
    if (!u->fmi3) {
        switch (op->type) {
        case T_REAL: return u->set_real(u->comp, op->vr, n, op->buf);
        case T_INTEGER: return u->set_integer(u->comp, op->vr, n, op->buf);
        case T_BOOLEAN: return u->set_boolean(u->comp, op->vr, n, op->buf);
        default: return u->set_string(u->comp, op->vr, n, op->buf);
        }
    }
    const fmi3ValueReference *vr = (const fmi3ValueReference *)op->vr;
    switch (op->type) {
    case T_REAL: return u->set_float64(u->comp, vr, n, op->buf, n);
    case T_INTEGER: return u->set_int32(u->comp, vr, n, op->buf, n);
    case T_BOOLEAN: {
        const int *v = op->buf;
        for (int i = 0; i < op->n; i++)
            op->bools[i] = v[i] != 0;
        return u->set_boolean3(u->comp, vr, n, op->bools, n);
    }
    default: return u->set_string3(u->comp, vr, n, op->buf, n);
    }
}

/* sig points at the signals of the point stepped from, signal j at sig[j * stride]. */
HOT int set_inputs(const kplan *p, int k, const double *sig, long long stride, kchunk *c, double t)
{
    const kunit *u = &p->units[k];
    for (int s = 0; s < u->n_sets; s++) {
        const kset *op = &u->sets[s];
        if (op->type == T_REAL) {
            double *buf = op->buf;
            for (int i = 0; i < op->n; i++) {
                int src = op->source[i];
                if (src < 0)
                    buf[i] = sig[(long long)(-1 - src) * stride];
                else if (op->plain[i])
                    buf[i] = p->real[src];
                else
                    buf[i] = op->factor[i] * p->real[src] + op->offset[i];
            }
        } else if (op->type != T_STRING) {
            int *buf = op->buf;
            for (int i = 0; i < op->n; i++)
                buf[i] = p->ints[op->source[i]];
        } else {
            fmi2String *buf = op->buf;
            for (int i = 0; i < op->n; i++)
                buf[i] = p->strs[op->source[i]] ? p->strs[op->source[i]] : "";
        }
        int bad = failed(p, u, set_call(u, op));
        if (bad)
            return stop(c, k, CALL_SET, op->type, bad, t);
    }
    return 0;
}

/* One batched get of a unit's outputs of one type into the slots (String: the FMU's
 * pointers into op->scratch); FMI 3.0 Boolean values come as fmi3Boolean. */
HOT int get_call(const kplan *p, const kunit *u, const kget *op)
{
    size_t n = (size_t)op->n;
    if (!u->fmi3) {
        switch (op->type) {
        case T_REAL: return u->get_real(u->comp, op->vr, n, p->real + op->first);
        case T_INTEGER: return u->get_integer(u->comp, op->vr, n, p->ints + op->first);
        case T_BOOLEAN: return u->get_boolean(u->comp, op->vr, n, p->ints + op->first);
        default: return u->get_string(u->comp, op->vr, n, op->scratch);
        }
    }
    const fmi3ValueReference *vr = (const fmi3ValueReference *)op->vr;
    switch (op->type) {
    case T_REAL: return u->get_float64(u->comp, vr, n, p->real + op->first, n);
    case T_INTEGER: return u->get_int32(u->comp, vr, n, p->ints + op->first, n);
    case T_BOOLEAN: {
        int st = u->get_boolean3(u->comp, vr, n, op->bools, n);
        for (int i = 0; i < op->n; i++)
            p->ints[op->first + i] = op->bools[i] ? 1 : 0;
        return st;
    }
    default: return u->get_string3(u->comp, vr, n, op->scratch, n);
    }
}

HOT int get_outputs(const kplan *p, int k, kchunk *c, double t)
{
    const kunit *u = &p->units[k];
    for (int g = 0; g < u->n_gets; g++) {
        const kget *op = &u->gets[g];
        int st = get_call(p, u, op);
        if (op->type == T_STRING && st <= fmi2Warning && copy_strings(p->strs + op->first, op->scratch, op->n))
            return stop(c, k, CALL_GET, op->type, fmi2Fatal, t); /* out of memory */
        int bad = failed(p, u, st);
        if (bad)
            return stop(c, k, CALL_GET, op->type, bad, t);
    }
    return 0;
}

/* fmi3DoStep; a terminateSimulation (with a status up to Discard) is TERMINATED, its
 * lastSuccessfulTime kept in the unit. */
HOT int do_step3(kunit *u, double t, double h)
{
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t + h;
    int st = u->do_step3(u->comp, t, h, fmi3True, &event, &terminate, &early, &last);
    if (terminate && st <= fmi2Discard) {
        u->last_successful = last;
        return TERMINATED;
    }
    return st;
}

/* A Model Exchange unit's communication step with fixed RK4 or Euler sub-steps,
 * through the FMU's own Model Exchange functions: the same calls, in the same
 * order and with the same arithmetic as cosim/me.py's FixedStep and
 * ModelExchange._integrate (compiled with -ffp-contract=off), so the results are
 * bit-identical. A step is handed to the Python integrator (`fallback`, which
 * handles it exactly as it handles every step) before any state is changed when a
 * time event is due at or before t + h, when the inputs set at t moved an event
 * indicator across zero, when an indicator changes sign over a sub-step (the FMU's
 * time and states are set back to t first), or when a call returns above Warning;
 * after a completed step whose fmi2/fmi3CompletedIntegratorStep asks for Event
 * Mode or the end of the run, `after` does what the Python integrator does then. */
typedef int me_fallback_t(double t, double h);
typedef int me_after_t(double t, int status, int enter, int terminate);
typedef int me_set_time_t(void *comp, double t);
typedef int me_vector_t(void *comp, double *v, size_t n);
typedef int me_completed2_t(void *comp, int no_prior, int *enter, int *terminate);
typedef int me_completed3_t(void *comp, bool no_prior, bool *enter, bool *terminate);

typedef struct {
    void *comp;
    int fmi3;
    int rk4;         /* 1: classical RK4, 0: explicit Euler */
    double step;     /* the longest sub-step [s] */
    int nx;
    int nz;
    double next_time; /* the next time event [s], +inf for none */
    double ended;     /* out: the time the FMU ended the run (fallback's TERMINATED) */
    double *work;     /* 7 nx + 2 nz doubles: x0, x, xt, k1 .. k4, z, z1 */
    double *z;        /* in/out: the indicators after the last step (nz) */
    me_set_time_t *set_time;
    me_vector_t *set_x; /* SetContinuousStates (const input) */
    me_vector_t *get_x;
    me_vector_t *get_dx;
    me_vector_t *get_z;
    void *completed;
    me_fallback_t *fallback;
    me_after_t *after;
    long long c_steps;  /* out: steps made here */
    long long py_steps; /* out: steps handed to fallback */
} kme;

#define ME_BAD(st) ((st) > fmi2Warning)

static int me_crossed(const double *z0, const double *z1, int n)
{
    for (int i = 0; i < n; i++)
        if ((z0[i] > 0.0) != (z1[i] > 0.0))
            return 1;
    return 0;
}

/* SetTime(t), SetContinuousStates(x) (when there are states), GetDerivatives(dx). */
static int me_derivatives(const kme *m, double t, double *x, double *dx)
{
    if (ME_BAD(m->set_time(m->comp, t)) || (m->nx && ME_BAD(m->set_x(m->comp, x, (size_t)m->nx))))
        return 1;
    return ME_BAD(m->get_dx(m->comp, dx, (size_t)m->nx));
}

/* One sub-step of h from (t, x) into out; the FMU's states are left as the last
 * derivative evaluation set them. */
static int me_advance(const kme *m, double t, const double *x, double h, double *out)
{
    int nx = m->nx;
    double *xt = m->work + 2 * nx, *k1 = xt + nx, *k2 = k1 + nx, *k3 = k2 + nx, *k4 = k3 + nx;
    memcpy(xt, x, sizeof(double) * (size_t)nx);
    if (me_derivatives(m, t, xt, k1))
        return 1;
    if (!m->rk4) {
        for (int i = 0; i < nx; i++)
            out[i] = x[i] + h * k1[i];
        return 0;
    }
    for (int i = 0; i < nx; i++)
        xt[i] = x[i] + 0.5 * h * k1[i];
    if (me_derivatives(m, t + 0.5 * h, xt, k2))
        return 1;
    for (int i = 0; i < nx; i++)
        xt[i] = x[i] + 0.5 * h * k2[i];
    if (me_derivatives(m, t + 0.5 * h, xt, k3))
        return 1;
    for (int i = 0; i < nx; i++)
        xt[i] = x[i] + h * k3[i];
    if (me_derivatives(m, t + h, xt, k4))
        return 1;
    for (int i = 0; i < nx; i++)
        out[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    return 0;
}

/* SetTime(t), SetContinuousStates(x), GetEventIndicators(z): the point of a sub-step's end. */
static int me_at(const kme *m, double t, double *x, double *z)
{
    if (ME_BAD(m->set_time(m->comp, t)) || (m->nx && ME_BAD(m->set_x(m->comp, x, (size_t)m->nx))))
        return 1;
    return m->nz && ME_BAD(m->get_z(m->comp, z, (size_t)m->nz));
}

/* The sub-steps from t to t_stop. Returns 0 when done, 1 at an indicator's change
 * of sign or a failed call (the FMU then set back to t and the states x0). */
static int me_substeps(kme *m, double t, double t_stop)
{
    int nx = m->nx;
    double *x0 = m->work, *x = x0 + nx, *z0 = m->work + 7 * nx, *z1 = z0 + m->nz;
    double t_start = t;
    memcpy(x, x0, sizeof(double) * (size_t)nx);
    memcpy(z0, m->z, sizeof(double) * (size_t)m->nz);
    double c = ceil((t_stop - t) / m->step - 1e-9);
    long long n = c < 1.0 ? 1 : (long long)c;
    for (long long i = 0; i < n; i++) {
        double t1 = i == n - 1 ? t_stop : t + (t_stop - t) / (double)(n - i);
        if (me_advance(m, t, x, t1 - t, x) || me_at(m, t1, x, z1) || me_crossed(z0, z1, m->nz)) {
            m->set_time(m->comp, t_start);
            if (nx)
                m->set_x(m->comp, x0, (size_t)nx);
            return 1;
        }
        memcpy(z0, z1, sizeof(double) * (size_t)m->nz);
        t = t1;
    }
    return 0;
}

static int me_completed(const kme *m, int *enter, int *terminate)
{
    if (!m->fmi3)
        return ((me_completed2_t *)m->completed)(m->comp, 1, enter, terminate);
    bool e = false, s = false;
    int st = ((me_completed3_t *)m->completed)(m->comp, true, &e, &s);
    *enter = e, *terminate = s;
    return st;
}

static int me_fallback(kme *m, double t, double h)
{
    m->py_steps++;
    return m->fallback(t, h);
}

/* The unit's step from t over h: the status the kernel sees (TERMINATED with
 * me->ended when an FMI 3.0 unit ended the run). */
static int me_step(kme *m, double t, double h)
{
    double t_end = t + h;
    double *z1 = m->work + 7 * m->nx + m->nz;
    if (m->next_time <= t_end || ME_BAD(m->set_time(m->comp, t)) ||
        (m->nz && ME_BAD(m->get_z(m->comp, z1, (size_t)m->nz))) || me_crossed(m->z, z1, m->nz))
        return me_fallback(m, t, h);
    memcpy(m->z, z1, sizeof(double) * (size_t)m->nz);
    if (ME_BAD(m->get_x(m->comp, m->work, (size_t)m->nx)) || me_substeps(m, t, t_end))
        return me_fallback(m, t, h);
    m->c_steps++;
    int enter = 0, terminate = 0;
    int st = me_completed(m, &enter, &terminate);
    if (ME_BAD(st) || enter || terminate)
        return m->after(t_end, st, enter, terminate);
    if (m->nz && ME_BAD(m->get_z(m->comp, m->z, (size_t)m->nz)))
        return m->after(t_end, fmi2OK, 0, 0);
    return fmi2OK;
}

HOT int me_do_step(kunit *u, double t, double h)
{
    kme *m = u->me;
    int st = me_step(m, t, h);
    if (st == TERMINATED)
        u->last_successful = m->ended;
    return st;
}

HOT int do_step(const kplan *p, int k, long long n, kchunk *c, double t)
{
    kunit *u = &p->units[k];
    double h = n >= u->last_from ? u->last_step : u->step_multiple == 1 ? p->h : (double)u->step_multiple * p->h;
    int st = u->me ? me_do_step(u, t, h) : u->fmi3 ? do_step3(u, t, h) : u->do_step(u->comp, t, h, fmi2True);
    int bad = st == TERMINATED ? TERMINATED : failed(p, u, st);
    return bad ? stop(c, k, CALL_DO_STEP, 0, bad, t) : 0;
}

HOT int due(const kunit *u, long long n)
{
    return u->step_multiple == 1 || n % u->step_multiple == 0;
}

HOT void copy_recorded(const kplan *p, double *real, int *ints)
{
    for (int i = 0; i < p->n_rec_real; i++)
        real[i] = p->real[p->rec_real[i]];
    for (int i = 0; i < p->n_rec_int; i++)
        ints[i] = p->ints[p->rec_int[i]];
}

/* A slow unit (step_multiple M > 1) reaches one of its communication points at point
 * n + 1 (a multiple of M, or the end of the run). */
HOT int reaches(const kplan *p, const kunit *u, long long n)
{
    return u->step_multiple != 1 && ((n + 1) % u->step_multiple == 0 || n + 1 == p->n_steps);
}

HOT int step(const kplan *p, long long n, kchunk *c)
{
    const double *sig = c->signals + (n - c->n0);
    long long stride = c->signal_stride;
    double t = p->t0 + (double)n * p->h;
    if (!p->jacobi) {
        for (int k = 0; k < p->n_units; k++) {
            const kunit *u = &p->units[k];
            if (!due(u, n))
                continue;
            if (set_inputs(p, k, sig, stride, c, t) || do_step(p, k, n, c, t) ||
                (u->step_multiple == 1 && get_outputs(p, k, c, t)))
                return 1;
        }
    } else {
        for (int k = 0; k < p->n_units; k++)
            if (due(&p->units[k], n) && set_inputs(p, k, sig, stride, c, t))
                return 1;
        for (int k = 0; k < p->n_units; k++)
            if (due(&p->units[k], n) && do_step(p, k, n, c, t))
                return 1;
        for (int k = 0; k < p->n_units; k++)
            if (p->units[k].step_multiple == 1 && get_outputs(p, k, c, t))
                return 1;
    }
    /* a slow unit's outputs are got at its own communication points only, after the
     * step that reaches one: in between, its connected and recorded outputs are those
     * of its last point at or before t (causal multi-rate) */
    if (!p->n_slow)
        return 0;
    double t1 = p->t0 + (double)(n + 1) * p->h;
    for (int k = 0; k < p->n_units; k++)
        if (reaches(p, &p->units[k], n) && get_outputs(p, k, c, t1))
            return 1;
    return 0;
}

/* The direct path. A plan of FMI 2.0 co-simulation units only, none embedding Python
 * or integrated by the kernel (Model Exchange), all stepping at every point,
 * Gauss-Seidel, no String slots, each unit setting at most one batch of Real inputs
 * and getting at most DIRECT_GETS batches of Real, Integer or Boolean outputs, is
 * stepped by direct_step from a table built for the chunk on the stack: per unit its
 * component and functions, and per input the address it reads (a value slot, or the
 * signal column shifted so that point n reads element n) with 0 or 1 as the factor of
 * n. The calls, their order, their arguments and the handling of every status are
 * those of step (the tests compare the two paths, bit for bit, by plan.direct = 0).
 * step resolves an input's source, the unit's FMI version and kind, and the Python
 * error check at every call, through pointers into the plan that an FMU's step
 * evicts from the caches: the table costs benchmarks/cosim_speed.py's a'/L some 0.15
 * (1.33-1.41 -> 1.18-1.24, old and new in alternating processes). */
#define DIRECT_UNITS 8
#define DIRECT_INPUTS 8
#define DIRECT_GETS 4

typedef struct {
    int type;
    size_t n;
    const fmi2ValueReference *vr;
    void *to; /* the first slot (double or int) */
} kdget;

typedef struct {
    fmi2Component comp;
    fmi2SetRealTYPE *set_real;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    int n_inputs; /* of the unit's Real batch (0: no inputs) */
    int n_gets;
    const fmi2ValueReference *vr; /* of the inputs */
    double *buf; /* the inputs' values */
    long long last_from;
    double last_step;
    const double *from[DIRECT_INPUTS]; /* input i reads from[i][moves[i] * n] */
    long long moves[DIRECT_INPUTS];
    int plain[DIRECT_INPUTS]; /* 1: a copy; 0: factor * value + offset */
    double factor[DIRECT_INPUTS];
    double offset[DIRECT_INPUTS];
    kdget gets[DIRECT_GETS];
} kdirect;

/* 1 when step's work for the plan can be done by direct_step. */
static int direct_ok(const kplan *p)
{
    if (!p->direct || p->jacobi || p->n_slow || p->n_str || p->n_units > DIRECT_UNITS)
        return 0;
    for (int k = 0; k < p->n_units; k++) {
        const kunit *u = &p->units[k];
        if (u->fmi3 || u->me || u->embeds_python || u->step_multiple != 1 || u->n_sets > 1 ||
            u->n_gets > DIRECT_GETS)
            return 0;
        if (u->n_sets && (u->sets[0].type != T_REAL || u->sets[0].n > DIRECT_INPUTS))
            return 0;
        for (int g = 0; g < u->n_gets; g++)
            if (u->gets[g].type == T_STRING)
                return 0;
    }
    return 1;
}

static void direct_table(const kplan *p, const kchunk *c, kdirect *d)
{
    for (int k = 0; k < p->n_units; k++) {
        const kunit *u = &p->units[k];
        kdirect *x = &d[k];
        x->comp = u->comp;
        x->set_real = u->set_real;
        x->do_step = u->do_step;
        x->get_real = u->get_real;
        x->get_integer = u->get_integer;
        x->get_boolean = u->get_boolean;
        x->last_from = u->last_from;
        x->last_step = u->last_step;
        const kset *op = u->n_sets ? &u->sets[0] : NULL;
        x->n_inputs = op ? op->n : 0;
        x->vr = op ? op->vr : NULL;
        x->buf = op ? op->buf : NULL;
        for (int i = 0; i < x->n_inputs; i++) {
            int src = op->source[i];
            x->moves[i] = src < 0;
            x->from[i] = src < 0 ? c->signals + (long long)(-1 - src) * c->signal_stride - c->n0 : p->real + src;
            x->plain[i] = op->plain[i];
            x->factor[i] = op->factor[i];
            x->offset[i] = op->offset[i];
        }
        x->n_gets = u->n_gets;
        for (int g = 0; g < u->n_gets; g++) {
            const kget *op = &u->gets[g];
            x->gets[g] = (kdget){op->type, (size_t)op->n, op->vr,
                                 op->type == T_REAL ? (void *)(p->real + op->first) : (void *)(p->ints + op->first)};
        }
    }
}

HOT int direct_get(const kdirect *x, const kdget *g)
{
    switch (g->type) {
    case T_REAL: return x->get_real(x->comp, g->vr, g->n, g->to);
    case T_INTEGER: return x->get_integer(x->comp, g->vr, g->n, g->to);
    default: return x->get_boolean(x->comp, g->vr, g->n, g->to);
    }
}

/* step for a plan of direct_ok, from the chunk's table d. */
HOT int direct_step(const kplan *p, const kdirect *d, long long n, kchunk *c)
{
    double t = p->t0 + (double)n * p->h;
    for (int k = 0; k < p->n_units; k++) {
        const kdirect *x = &d[k];
        int st;
        if (x->n_inputs) {
            for (int i = 0; i < x->n_inputs; i++) {
                double v = x->from[i][x->moves[i] * n];
                x->buf[i] = x->plain[i] ? v : x->factor[i] * v + x->offset[i];
            }
            if ((st = x->set_real(x->comp, x->vr, (size_t)x->n_inputs, x->buf)) > fmi2Warning)
                return stop(c, k, CALL_SET, T_REAL, st, t);
        }
        if ((st = x->do_step(x->comp, t, n >= x->last_from ? x->last_step : p->h, fmi2True)) > fmi2Warning)
            return stop(c, k, CALL_DO_STEP, 0, st, t);
        for (int g = 0; g < x->n_gets; g++)
            if ((st = direct_get(x, &x->gets[g])) > fmi2Warning)
                return stop(c, k, CALL_GET, x->gets[g].type, st, t);
    }
    return 0;
}

/* 1 when the plan's chunks are stepped by direct_step. */
KERNEL_API int cosim_kernel_direct(const kplan *p)
{
    return direct_ok(p);
}

/* Steps c->n0 .. c->n1 - 1. Returns 0 when all are done, 1 at a failed call. */
KERNEL_API int cosim_kernel_run(const kplan *p, kchunk *c)
{
    /* left: steps before the next one that ends on a recorded point ((n + 1) a multiple
     * of every), counted down rather than a division per step */
    long long every = p->every, left = (every - (c->n0 + 1) % every) % every;
    c->n_rows = 0;
    c->status = 0;
    kdirect d[DIRECT_UNITS];
    int direct = direct_ok(p);
    if (direct)
        direct_table(p, c, d);
    for (long long n = c->n0; n < c->n1; n++) {
        c->reached = n;
        if (every > 1 && left != every - 1) { /* n is not a recorded point */
            copy_recorded(p, c->snap_real, c->snap_int);
            if (p->n_rec_str)
                copy_recorded_strings(p, c->snap_str);
        }
        if (direct ? direct_step(p, d, n, c) : step(p, n, c))
            return 1;
        if (left == 0) {
            if (c->n_rows < c->max_rows) {
                copy_recorded(p, c->rows_real + c->n_rows * p->n_rec_real, c->rows_int + c->n_rows * p->n_rec_int);
                if (p->n_rec_str)
                    copy_recorded_strings(p, c->rows_str + c->n_rows * p->n_rec_str);
                c->n_rows++;
            }
            left = every - 1;
        } else {
            left--;
        }
    }
    c->reached = c->n1;
    return 0;
}

/* Every unit (stepping order) sets its inputs at point c->n0, the signals there. */
KERNEL_API int cosim_kernel_set_all(const kplan *p, kchunk *c)
{
    double t = p->t0 + (double)c->n0 * p->h;
    for (int k = 0; k < p->n_units; k++)
        if (set_inputs(p, k, c->signals, c->signal_stride, c, t))
            return 1;
    return 0;
}

/* Every unit (stepping order) gets its outputs into the value slots. */
KERNEL_API int cosim_kernel_get_all(const kplan *p, kchunk *c)
{
    double t = p->t0 + (double)c->n0 * p->h;
    for (int k = 0; k < p->n_units; k++)
        if (get_outputs(p, k, c, t))
            return 1;
    return 0;
}

/* Free n heap strings the kernel made (recorded rows, snapshots, slots), set them NULL. */
KERNEL_API void cosim_kernel_free_strings(char **strings, long long n)
{
    for (long long i = 0; i < n; i++) {
        free(strings[i]);
        strings[i] = NULL;
    }
}
