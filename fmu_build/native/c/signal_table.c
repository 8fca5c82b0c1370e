/* Signal table of the native SignalTable FMUs: Real outputs played from tables, one
 * table per output (column), each with its own breakpoints and interpolation:
 *
 *   TABLE_LINEAR    numpy.interp(t, time, value): linear between breakpoints, the end
 *                   values held before the first and after the last one;
 *   TABLE_PREVIOUS  sample and hold: the value of the last breakpoint at or before
 *                   t + TABLE_TIME_SLACK (the first one before it), as
 *                   numpy.searchsorted(time, t + slack, side="right") - 1.
 *
 * These are the two interpolations of cosim/signals.py (TableSignal); the tables are
 * generated into model_data.h (fmu_build/native/generate.py), and
 * tests/test_ssp_native.py holds this file to numpy at and between the breakpoints and
 * outside their range. The outputs are the tables at the FMU's time: the start time in
 * initialization mode, the end of the last step after it. C99, libc/libm only. */
#include <math.h>
#include <string.h>

#define MODEL_DATA_TABLE
#include "model.h"

typedef struct {
    double t; /* the time the outputs belong to */
} Table;

size_t model_state_size(void) { return sizeof(Table); }

/* The number of breakpoints x[0..n) that are <= v (x strictly increasing). */
static int count_at_or_before(const double *x, int n, double v)
{
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = lo + (hi - lo) / 2;
        if (x[mid] <= v) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

/* numpy.interp(t, x, y) for finite t, x strictly increasing, n >= 1. */
static double interp_linear(const double *x, const double *y, int n, double t)
{
    int j;
    if (t < x[0]) return y[0];
    if (t >= x[n - 1]) return y[n - 1];
    j = count_at_or_before(x, n, t) - 1; /* x[j] <= t < x[j + 1] */
    if (x[j] == t) return y[j];
    {
        const double slope = (y[j + 1] - y[j]) / (x[j + 1] - x[j]);
        return slope * (t - x[j]) + y[j];
    }
}

static double column_value(int col, double t)
{
    const int first = TABLE_START[col], n = TABLE_START[col + 1] - first;
    const double *x = TABLE_TIME + first, *y = TABLE_VALUE + first;
    if (TABLE_MODE[col] == TABLE_LINEAR) return interp_linear(x, y, n, t);
    {
        int i = count_at_or_before(x, n, t + TABLE_TIME_SLACK) - 1;
        return y[i < 0 ? 0 : i];
    }
}

void model_reset(Instance *inst, double *values, void *state)
{
    (void)inst; (void)values;
    ((Table *)state)->t = 0.0;
}

fmi2Status model_initialize(Instance *inst, double *values, void *state)
{
    (void)values;
    ((Table *)state)->t = fmu_start_time(inst);
    return fmi2OK;
}

fmi2Status model_do_step(Instance *inst, double *values, void *state, double t, double h)
{
    (void)inst; (void)values;
    ((Table *)state)->t = t + h;
    return fmi2OK;
}

void model_outputs(Instance *inst, double *values, const void *state, int initialized)
{
    const double t = initialized ? ((const Table *)state)->t : fmu_start_time(inst);
    for (int col = 0; col < TABLE_N_COLUMNS; col++) values[TABLE_VR[col]] = column_value(col, t);
}

int model_state_valid(const double *values, const void *state)
{
    (void)values;
    return isfinite(((const Table *)state)->t);
}
