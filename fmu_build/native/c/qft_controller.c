/* Two-degree-of-freedom controller u = sat(G (F r - y)) of the native controller FMUs:
 * a port of controllers/discrete.py (tustin, DifferenceEquation, TwoDofController),
 * operation for operation. C99, libc/libm only; tests/native/test_controller_diff.py
 * holds it to the Python controller.
 *
 * The structure of the design (G0 and its integrators, the direct term, F) is found in
 * Python at build time and written into model_data.h; what depends on the parameter Ts
 * (the Tustin map of continuous designs) is done here at ExitInitializationMode. */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MODEL_DATA_CONTROLLER
#include "model.h"

#define NMAX (CTRL_ORDER_MAX + 1)

typedef struct {
    int n;          /* order: len(den) - 1 */
    double b[NMAX], a[NMAX], z[NMAX];
} DiffEq;

typedef struct {
    double Ts, u_max, d;
    DiffEq F, G0, I[CTRL_N_INT + 1];
    int64_t n_next; /* index of the next sample instant n Ts */
    double u, r_f, e;
} Ctrl;

size_t model_state_size(void) { return sizeof(Ctrl); }

/* DifferenceEquation.__init__ */
static void de_init(DiffEq *de, const double *num, int nnum, const double *den, int nden)
{
    int n = nden - 1, pad = n + 1 - nnum;
    double a0 = den[0];
    memset(de, 0, sizeof *de);
    de->n = n;
    for (int i = 0; i <= n; i++) {
        double v = i < pad ? 0.0 : num[i - pad];
        de->b[i] = v / a0;
        de->a[i] = den[i] / a0;
    }
}

/* DifferenceEquation.output */
static double de_output(const DiffEq *de, double x) { return de->b[0] * x + (de->n ? de->z[0] : 0.0); }

/* DifferenceEquation.update */
static void de_update(DiffEq *de, double x, double y)
{
    int n = de->n;
    for (int i = 0; i < n - 1; i++) de->z[i] = de->b[i + 1] * x - de->a[i + 1] * y + de->z[i + 1];
    if (n) de->z[n - 1] = de->b[n] * x - de->a[n] * y;
}

/* DifferenceEquation.step (y_used = the output) */
static double de_step(DiffEq *de, double x)
{
    double y = de_output(de, x);
    de_update(de, x, y);
    return y;
}

#if !CTRL_DISCRETE
static double comb(int n, int k)
{
    double r = 1.0;
    for (int i = 1; i <= k; i++) r = r * (double)(n - k + i) / (double)i; /* exact for small n */
    return r;
}

/* (z + sign)^n, highest power first: discrete._binomial_poly */
static void binomial_poly(int n, double sign, double *out)
{
    for (int i = 0; i <= n; i++) out[i] = comb(n, i) * pow(sign, (double)i);
}

/* discrete.tustin; 0 on success, 1 when singular. num/den are polynomials in s. */
static int tustin(const double *num, int nnum, const double *den, int nden, double Ts, double *nz, double *dz)
{
    int n = nden - 1;
    double c = 2.0 / Ts, a0;
    while (nnum > 1 && num[0] == 0.0) {
        num++;
        nnum--;
    }
    for (int pass = 0; pass < 2; pass++) {
        const double *p = pass == 0 ? num : den;
        int len = pass == 0 ? nnum : nden, deg = len - 1;
        double *out = pass == 0 ? nz : dz;
        for (int j = 0; j <= n; j++) out[j] = 0.0;
        for (int idx = 0; idx < len; idx++) {
            int i = deg - idx; /* power of s */
            double coef = p[idx], b1[NMAX], b2[NMAX], term[NMAX], scale;
            if (coef == 0.0) continue;
            binomial_poly(i, -1.0, b1);
            binomial_poly(n - i, 1.0, b2);
            for (int j = 0; j <= n; j++) term[j] = 0.0;
            for (int q = 0; q <= i; q++)
                for (int r = 0; r <= n - i; r++) term[q + r] += b1[q] * b2[r];
            scale = coef * pow(c, (double)i);
            for (int j = 0; j <= n; j++) out[j] += scale * term[j];
        }
    }
    a0 = dz[0];
    if (a0 == 0.0) return 1;
    for (int j = 0; j <= n; j++) {
        nz[j] = nz[j] / a0;
        dz[j] = dz[j] / a0;
    }
    return 0;
}
#endif

/* math.fsum: the correctly rounded sum (Shewchuk's partials, as CPython 3.11 does it).
 * Non-finite terms give their IEEE sum (Python raises; preset refuses them before). */
static double fsum(const double *xs, int n)
{
    double partials[4 * NMAX + 4], special = 0.0, hi = 0.0, lo = 0.0;
    int m = 0;
    for (int i = 0; i < n; i++) {
        double x = xs[i];
        int j = 0;
        for (int k = 0; k < m; k++) {
            double y = partials[k], h, l;
            if (fabs(x) < fabs(y)) {
                double t = x;
                x = y;
                y = t;
            }
            h = x + y;
            l = y - (h - x);
            if (l != 0.0) partials[j++] = l;
            x = h;
        }
        m = j;
        if (x != 0.0) {
            if (!isfinite(x)) {
                special += xs[i];
                m = 0;
            } else {
                partials[m++] = x;
            }
        }
    }
    if (special != 0.0 || isnan(special)) return special;
    if (m > 0) {
        hi = partials[--m];
        while (m > 0) {
            double x = hi, y = partials[--m], yr;
            hi = x + y;
            yr = hi - x;
            lo = y - yr;
            if (lo != 0.0) break;
        }
        if (m > 0 && ((lo < 0.0 && partials[m - 1] < 0.0) || (lo > 0.0 && partials[m - 1] > 0.0))) {
            double y = lo * 2.0, x = hi + y, yr = x - hi;
            if (y == yr) hi = x;
        }
    }
    return hi;
}

/* DifferenceEquation.dc_gain */
static double de_dc_gain(const DiffEq *de)
{
    double den = fsum(de->a, de->n + 1);
    return den == 0.0 ? INFINITY : fsum(de->b, de->n + 1) / den;
}

/* DifferenceEquation.reset_to: the steady state with constant input x and output y. */
static void de_reset_to(DiffEq *de, double x, double y)
{
    int n = de->n;
    for (int i = 0; i < n; i++) {
        double terms[2 * NMAX];
        int m = 0;
        for (int j = i + 1; j <= n; j++) {
            terms[m++] = de->b[j] * x;
            terms[m++] = -de->a[j] * y;
        }
        de->z[i] = fsum(terms, m) + 0.0;
    }
}

static double clamp_u(double v, double u_max)
{
    double m = -u_max > v ? -u_max : v; /* Python's max(v, -u_max) */
    return u_max < m ? u_max : m;       /* min(., u_max) */
}

/* TwoDofController.sample */
static void sample(Ctrl *c, double r, double y)
{
    double r_f = de_step(&c->F, r);
    double e = r_f - y;
    double w = de_step(&c->G0, e);
    double u;
    if (CTRL_N_INT == 0) {
        double v = w + c->d * e;
        u = clamp_u(v, c->u_max);
    } else {
        double ins[CTRL_N_INT + 1], x = w, direct, v;
        int saturated, last = CTRL_N_INT - 1;
        for (int i = 0; i < CTRL_N_INT; i++) {
            ins[i] = x;
            x = de_output(&c->I[i], x);
        }
        direct = c->d * e;
        v = x + direct;
        u = clamp_u(v, c->u_max);
        saturated = u != v;
        for (int i = 0; i < CTRL_N_INT; i++) {
            double xin = ins[i];
            if (saturated && i < last && xin * v > 0.0) de_update(&c->I[i], 0.0, de_output(&c->I[i], 0.0));
            else if (saturated && i == last) de_update(&c->I[i], xin, u - direct);
            else de_step(&c->I[i], xin);
        }
    }
    c->r_f = r_f;
    c->e = e;
    c->u = u;
}

/* TwoDofController.advance (its tolerance: 1e-6 Ts, or 64 ulps of the interval's end
 * where those are more) */
static void advance(Ctrl *c, double t, double h, double r, double y)
{
    double end = t + h, tol = 1e-6 * c->Ts, tol_t = 64.0 * DBL_EPSILON * fabs(end);
    if (tol_t > tol) tol = tol_t;
    while ((double)c->n_next * c->Ts < end - tol) {
        if ((double)c->n_next * c->Ts >= t - tol) sample(c, r, y);
        c->n_next += 1;
    }
}

/* TwoDofController.preset: the steady state with r = y = r held and output u. Returns
 * NULL, or the reason it cannot be held (text for the log line). */
static const char *preset(Ctrl *c, double r, double u)
{
    double F_dc, r_f, e, G0_dc, w, u_ss;
    int unit;
    if (!(isfinite(r) && isfinite(u))) return "preset: r_init and u_init must be finite";
    if (fabs(u) > c->u_max) return "preset: u_init is beyond the saturation u_max";
    F_dc = de_dc_gain(&c->F);
    if (!isfinite(F_dc)) return "preset: the prefilter F has no finite DC gain";
    unit = fabs(F_dc - 1.0) <= 1e-6;
    if (CTRL_N_INT > 0 && !unit && r != 0.0)
        return "preset: r = y = r_init is no steady state: G integrates e = F(1) r - y and the "
               "prefilter's F(1) is not 1";
    de_reset_to(&c->F, r, unit ? r : F_dc * r);
    r_f = de_output(&c->F, r);
    e = r_f - r;
    G0_dc = de_dc_gain(&c->G0);
    if (!isfinite(G0_dc)) return "preset: G has no finite DC gain after removing its integrators";
    w = G0_dc * e;
    de_reset_to(&c->G0, e, w);
    if (CTRL_N_INT > 0) {
        double x = de_output(&c->G0, e);
        DiffEq *last = &c->I[CTRL_N_INT - 1];
        for (int i = 0; i < CTRL_N_INT - 1; i++) {
            de_reset_to(&c->I[i], 0.0, 0.0);
            x = de_output(&c->I[i], x);
        }
        de_reset_to(last, 0.0, 0.0);
        if (last->n) last->z[0] = (u - c->d * e) - last->b[0] * x;
        u_ss = u;
    } else {
        double v = de_output(&c->G0, e) + c->d * e, tol;
        u_ss = clamp_u(v, c->u_max);
        tol = fabs(u) > 1.0 ? fabs(u) : 1.0;
        tol = c->u_max > tol ? c->u_max : tol;
        if (fabs(u_ss - u) > 1e-9 * tol)
            return "preset: u_init cannot be held at r = y = r_init: G has no integrator, so its "
                   "steady output there is G(0) e";
    }
    c->r_f = r_f;
    c->e = e;
    c->u = u_ss;
    return NULL;
}

static int de_finite(const DiffEq *de)
{
    for (int i = 0; i < de->n; i++)
        if (!isfinite(de->z[i])) return 0;
    return 1;
}

static int ctrl_finite(const Ctrl *c)
{
    if (!de_finite(&c->F) || !de_finite(&c->G0)) return 0;
    for (int i = 0; i < CTRL_N_INT; i++)
        if (!de_finite(&c->I[i])) return 0;
    return isfinite(c->u) && isfinite(c->r_f) && isfinite(c->e);
}

/* ------------------------------------------------------------------------------------ */
/* hooks */

void model_reset(Instance *inst, double *values, void *state)
{
    (void)inst;
    (void)values;
    memset(state, 0, sizeof(Ctrl));
}

fmi2Status model_initialize(Instance *inst, double *values, void *state)
{
    Ctrl *c = (Ctrl *)state;
    double Ts = values[VR_Ts], u_max = values[VR_u_max];
    if (!(Ts > 0.0) || !isfinite(Ts)) {
        fmu_log(inst, fmi2Error, "%s: parameter Ts must be > 0, got %.17g", fmu_call(inst), Ts);
        return fmi2Error;
    }
    if (CTRL_TS_FIXED && Ts != CTRL_TS) {
        fmu_log(inst, fmi2Error, "%s: parameter Ts = %.17g: this discrete design "
                "holds only for Ts = %.17g", fmu_call(inst), Ts, CTRL_TS);
        return fmi2Error;
    }
    if (!(u_max > 0.0)) {
        fmu_log(inst, fmi2Error, "%s: parameter u_max must be > 0, got %.17g", fmu_call(inst), u_max);
        return fmi2Error;
    }
    memset(c, 0, sizeof *c);
    c->Ts = Ts;
    c->u_max = u_max;
    c->d = CTRL_D;
#if CTRL_DISCRETE
    de_init(&c->F, CTRL_F_NUM, CTRL_F_NUM_LEN, CTRL_F_DEN, CTRL_F_DEN_LEN);
    de_init(&c->G0, CTRL_G0_NUM, CTRL_G0_NUM_LEN, CTRL_G0_DEN, CTRL_G0_DEN_LEN);
    {
        static const double inum[2] = {1.0, 0.0}, iden[2] = {1.0, -1.0};
        for (int i = 0; i < CTRL_N_INT; i++) de_init(&c->I[i], inum, 2, iden, 2);
    }
#else
    {
        double nz[NMAX], dz[NMAX];
        if (tustin(CTRL_F_NUM, CTRL_F_NUM_LEN, CTRL_F_DEN, CTRL_F_DEN_LEN, Ts, nz, dz)) goto singular;
        de_init(&c->F, nz, CTRL_F_DEN_LEN, dz, CTRL_F_DEN_LEN);
        if (tustin(CTRL_G0_NUM, CTRL_G0_NUM_LEN, CTRL_G0_DEN, CTRL_G0_DEN_LEN, Ts, nz, dz)) goto singular;
        de_init(&c->G0, nz, CTRL_G0_DEN_LEN, dz, CTRL_G0_DEN_LEN);
        {
            const double inum[2] = {0.5 * Ts, 0.5 * Ts}, iden[2] = {1.0, -1.0};
            for (int i = 0; i < CTRL_N_INT; i++) de_init(&c->I[i], inum, 2, iden, 2);
        }
    }
#endif
    {
        double r0 = values[VR_r_init], u0 = values[VR_u_init];
        if (r0 != 0.0 || u0 != 0.0) { /* (0, 0) is the fresh controller */
            const char *why = preset(c, r0, u0);
            if (why) {
                fmu_log(inst, fmi2Error, "%s: parameters r_init = %.17g, "
                        "u_init = %.17g: %s", fmu_call(inst), r0, u0, why);
                memset(c, 0, sizeof *c);
                return fmi2Error;
            }
        }
    }
    return fmi2OK;
#if !CTRL_DISCRETE
singular:
    fmu_log(inst, fmi2Error, "%s: cannot discretize at Ts = %.17g: tustin: singular "
            "mapping (pole at s = 2/Ts)", fmu_call(inst), Ts);
    memset(c, 0, sizeof *c);
    return fmi2Error;
#endif
}

fmi2Status model_do_step(Instance *inst, double *values, void *state, double t, double h)
{
    Ctrl *c = (Ctrl *)state;
    Ctrl saved = *c;
    advance(c, t, h, values[VR_r], values[VR_y]);
    if (!ctrl_finite(c)) {
        *c = saved;
        fmu_log(inst, fmi2Discard, "%s: controller state would become non-finite (unstable design?); "
                "the state is kept at t = %.17g", fmu_call(inst), t);
        return fmi2Discard;
    }
    return fmi2OK;
}

void model_outputs(Instance *inst, double *values, const void *state, int initialized)
{
    const Ctrl *c = (const Ctrl *)state;
    (void)inst;
    values[VR_u] = initialized ? c->u : 0.0;
    values[VR_r_f] = initialized ? c->r_f : 0.0;
    values[VR_e] = initialized ? c->e : 0.0;
}

int model_state_valid(const double *values, const void *state)
{
    const Ctrl *c = (const Ctrl *)state;
    (void)values;
    if (c->n_next < 0 || !isfinite(c->Ts) || !isfinite(c->u_max) || !isfinite(c->d)) return 0;
    if (c->F.n != (c->Ts > 0.0 ? CTRL_F_DEN_LEN - 1 : 0)) return 0; /* 0: not initialized */
    if (c->G0.n < 0 || c->G0.n > CTRL_ORDER_MAX) return 0;
    for (int i = 0; i < CTRL_N_INT; i++)
        if (c->I[i].n < 0 || c->I[i].n > 1) return 0;
    return ctrl_finite(c);
}
