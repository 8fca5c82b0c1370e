/* EHA plant of the native EHA.fmu: a port of model/plant.py, operation for operation.
 * C99, libc/libm only. The Python plant is the definition; tests/native/test_plant_diff.py
 * runs both on seeded random cases and fails on any drift.
 *
 * States x_p, v_p, p_a, p_b, omega_m; discrete states: the V2 side joined to the
 * auxiliary circuit and, for the ratio makeup law, the motion direction. Classical RK4
 * on sub-steps of at most SUBSTEP_FRACTION / fastest_rate (or h_max); a mode change
 * inside a sub-step is located by regula falsi (Illinois) and the sub-step split there;
 * negative chamber pressures are clamped at 0 and flagged (cavitation). */
#include <math.h>
#include <string.h>

#define MODEL_DATA_PLANT_RULES
#define MODEL_DATA_VARIABLES
#include "model.h"

typedef struct {
    /* parameters, applied at ExitInitializationMode */
    double V_d, tau_m, K_m, A_a, alpha, C, m_rod, m_L, f, k, K_a, K_b, p_c, g, u_max, p_hys, x_p0, h_max;
    int ratio; /* makeup law: 1 ratio (Eq 11), 0 charge */
    int side;  /* EHA_SIDE_A or EHA_SIDE_B */
    int extending;
    int cavitation;          /* a pressure was clamped during the last step (ME: is held) */
    int held_a, held_b;      /* Model Exchange: chamber pressure held at 0 (cavitation mode) */
    double cavitation_count; /* sub-steps clamped since the start */
    double t;
    double y[5];             /* x_p, v_p, p_a, p_b, omega_m */
    /* inputs held over the current step */
    double K_i, F_ext;
} Plant;

size_t model_state_size(void) { return sizeof(Plant); }

static void load_parameters(Plant *p, const double *v)
{
    p->V_d = v[VR_V_d]; p->tau_m = v[VR_tau_m]; p->K_m = v[VR_K_m]; p->A_a = v[VR_A_a];
    p->alpha = v[VR_alpha]; p->C = v[VR_C]; p->m_rod = v[VR_m_rod]; p->m_L = v[VR_m_L];
    p->f = v[VR_f]; p->k = v[VR_k]; p->K_a = v[VR_K_a]; p->K_b = v[VR_K_b]; p->p_c = v[VR_p_c];
    p->g = v[VR_g]; p->u_max = v[VR_u_max]; p->p_hys = v[VR_p_hys]; p->x_p0 = v[VR_x_p0];
    p->h_max = v[VR_h_max];
    p->ratio = (int)v[VR_makeup] == EHA_MAKEUP_RATIO;
}

/* The first parameter that breaks its rule (model.params), or -1. */
static int bad_parameter(const double *v)
{
    for (int i = 0; i < EHA_N_RULES; i++) {
        double x = v[EHA_RULES[i].vr];
        int r = EHA_RULES[i].rule;
        if (!isfinite(x)) return i;
        if (r == EHA_RULE_POSITIVE && !(x > 0.0)) return i;
        if (r == EHA_RULE_NON_NEGATIVE && !(x >= 0.0)) return i;
        if (r == EHA_RULE_UNIT_INTERVAL && !(x > 0.0 && x <= 1.0)) return i;
    }
    return -1;
}

static const char *rule_text(int rule)
{
    switch (rule) {
    case EHA_RULE_POSITIVE: return "must be > 0";
    case EHA_RULE_NON_NEGATIVE: return "must be >= 0";
    case EHA_RULE_UNIT_INTERVAL: return "must be in (0, 1]";
    default: return "must be finite";
    }
}

/* model.plant.equilibrium */
static void equilibrium(Plant *p, double K_i, double F_ext)
{
    double x0 = p->x_p0, M = p->m_rod + p->m_L, pa, pb;
    double p_L = (p->k * x0 - M * p->g - F_ext) / p->A_a;
    if (p_L >= 0.0) {
        p->side = EHA_SIDE_B;
        pb = p->p_c;
        pa = p_L + p->alpha * pb;
    } else {
        p->side = EHA_SIDE_A;
        pa = p->p_c;
        pb = (pa - p_L) / p->alpha;
    }
    p->y[0] = x0;
    p->y[1] = 0.0;
    p->y[2] = pa;
    p->y[3] = pb;
    p->y[4] = K_i * (pa - pb) / p->V_d;
}

/* model.plant.fastest_rate */
static double fastest_rate(const Plant *p, double K_i)
{
    double M = p->m_rod + p->m_L;
    double w_h = sqrt((1.0 + pow(p->alpha, 2.0)) * pow(p->A_a, 2.0) / (M * p->C));
    double relax = ((p->K_a > p->K_b ? p->K_a : p->K_b) + 2.0 * K_i) / p->C;
    return w_h + relax + p->f / M + p->tau_m;
}

/* EHAPlant.substep */
static double substep_length(const Plant *p, double K_i)
{
    double autoh = EHA_SUBSTEP_FRACTION / fastest_rate(p, K_i);
    return p->h_max > 0.0 ? (p->h_max < autoh ? p->h_max : autoh) : autoh;
}

/* The affine right-hand side in one mode: its coefficients, set once per RK4 step (the
 * locals of EHAPlant._rk4) and evaluated per stage; the Model Exchange interface
 * evaluates the same function. */
typedef struct {
    double K_i, V_d, A_a, alpha, Cinv, aA, Minv, f, k, F0, tau, wu, K_low, p_c, beta;
    int mode_ratio, on_b;
} Rhs;

static void rhs_setup(const Plant *p, double u_sat, int side, int extending, Rhs *r)
{
    const double M = p->m_rod + p->m_L;
    r->K_i = p->K_i;
    r->V_d = p->V_d;
    r->A_a = p->A_a;
    r->alpha = p->alpha;
    r->Cinv = 1.0 / p->C;
    r->aA = p->alpha * p->A_a;
    r->Minv = 1.0 / M;
    r->f = p->f;
    r->k = p->k;
    r->F0 = M * p->g + p->F_ext;
    r->tau = p->tau_m;
    r->wu = p->K_m * u_sat;
    r->mode_ratio = p->ratio && extending;
    r->on_b = side == EHA_SIDE_B;
    r->K_low = r->on_b ? p->K_b : p->K_a;
    r->p_c = p->p_c;
    r->beta = 1.0 - p->alpha;
}

/* model.plant.derivatives at state s (with the flow terms of EHAPlant._rk4). */
static void rhs_eval(const Rhs *r, const double s[5], double d[5])
{
    const double x = s[0], v = s[1], pa = s[2], pb = s[3], w = s[4];
    const double Q_p = r->V_d * w;
    const double Q_l = r->K_i * (pa - pb);
    double Q_ac, Q_bc;
    if (r->mode_ratio) {
        if (r->on_b) {
            Q_ac = 0.0;
            Q_bc = r->beta * (Q_p - Q_l);
        } else {
            Q_ac = r->beta * (Q_p - Q_l) / r->alpha;
            Q_bc = 0.0;
        }
    } else if (r->on_b) {
        Q_ac = 0.0;
        Q_bc = r->K_low * (r->p_c - pb);
    } else {
        Q_ac = r->K_low * (r->p_c - pa);
        Q_bc = 0.0;
    }
    d[0] = v;
    d[1] = (r->A_a * pa - r->aA * pb - r->f * v + r->F0 - r->k * x) * r->Minv;
    d[2] = (Q_p + Q_ac - r->A_a * v - Q_l) * r->Cinv;
    d[3] = (-Q_p + Q_bc + r->aA * v + Q_l) * r->Cinv;
    d[4] = r->tau * (r->wu - w);
}

/* EHAPlant._rk4: classical RK4 with the mode fixed. */
static void rk4(const Plant *p, const double y[5], double h, double u_sat, int side, int extending, double out[5])
{
    Rhs r;
    double d[4][5];
    double s[5];
    rhs_setup(p, u_sat, side, extending, &r);
    for (int stage = 0; stage < 4; stage++) {
        if (stage == 0) {
            for (int i = 0; i < 5; i++) s[i] = y[i];
        } else {
            double c = stage == 3 ? h : 0.5 * h;
            for (int i = 0; i < 5; i++) s[i] = y[i] + c * d[stage - 1][i];
        }
        rhs_eval(&r, s, d[stage]);
    }
    {
        const double h6 = h / 6.0;
        for (int i = 0; i < 5; i++)
            out[i] = y[i] + h6 * (d[0][i] + 2.0 * (d[1][i] + d[2][i]) + d[3][i]);
    }
}

/* EHAPlant._event_values: distances to the mode boundaries, > 0 inside the mode. */
static void event_values(const Plant *p, const double y[5], double *gp, double *gv)
{
    double pL = y[2] - p->alpha * y[3];
    double half = 0.5 * p->p_hys;
    double thr = p->side == EHA_SIDE_B ? -half : half;
    *gp = p->side == EHA_SIDE_B ? (pL - thr) : (thr - pL);
    if (!p->ratio) {
        *gv = INFINITY;
        return;
    }
    *gv = p->extending ? y[1] : (1e-300 - y[1]);
}

/* EHAPlant._clamp */
static void clamp(Plant *p, double y[5])
{
    if (y[2] < 0.0 || y[3] < 0.0) {
        p->cavitation = 1;
        p->cavitation_count += 1.0;
        y[2] = 0.0 > y[2] ? 0.0 : y[2]; /* Python's max(pa, 0.0) */
        y[3] = 0.0 > y[3] ? 0.0 : y[3];
    }
}

/* EHAPlant._substep: one RK4 sub-step of length h, split where the mode changes. */
static void substep(Plant *p, double y[5], double h, double u_sat)
{
    double remaining = h;
    for (int it = 0; it < 16; it++) {
        double y1[5], yhi[5], ym[5];
        double gp1, gv1, gp0, gv0, gp, gv, lo, hi, glo, ghi;
        int use_v, side;
        rk4(p, y, remaining, u_sat, p->side, p->extending, y1);
        event_values(p, y1, &gp1, &gv1);
        if (gp1 > 0.0 && gv1 > 0.0) {
            memcpy(y, y1, sizeof y1);
            clamp(p, y);
            return;
        }
        event_values(p, y, &gp0, &gv0);
        use_v = gv1 <= 0.0 && (gp1 > 0.0 || gv1 / gv0 < gp1 / gp0);
        lo = 0.0;
        hi = 1.0;
        glo = use_v ? gv0 : gp0;
        ghi = use_v ? gv1 : gp1;
        memcpy(yhi, y1, sizeof y1);
        side = 0;
        for (int k = 0; k < 60; k++) {
            double theta, gm, a, b;
            if (hi - lo <= 1e-10) break;
            theta = ghi != glo ? (lo * ghi - hi * glo) / (ghi - glo) : 0.5 * (lo + hi);
            if (!(lo < theta && theta < hi)) theta = 0.5 * (lo + hi);
            rk4(p, y, theta * remaining, u_sat, p->side, p->extending, ym);
            event_values(p, ym, &a, &b);
            gm = use_v ? b : a;
            if (gm > 0.0) {
                lo = theta;
                glo = gm;
                if (side == -1) ghi *= 0.5;
                side = -1;
            } else {
                hi = theta;
                ghi = gm;
                memcpy(yhi, ym, sizeof ym);
                if (side == 1) glo *= 0.5;
                side = 1;
            }
            if (fabs(gm) <= 1e-12 * (fabs(glo) + fabs(ghi))) break;
        }
        event_values(p, yhi, &gp, &gv);
        if (gp <= 0.0) p->side = p->side == EHA_SIDE_B ? EHA_SIDE_A : EHA_SIDE_B;
        if (gv <= 0.0) p->extending = !p->extending;
        memcpy(y, yhi, sizeof yhi);
        remaining *= 1.0 - hi;
        if (remaining <= 1e-12 * h) {
            clamp(p, y);
            return;
        }
    }
    /* Chattering: finish the sub-step in the mode reached. */
    {
        double y1[5];
        rk4(p, y, remaining, u_sat, p->side, p->extending, y1);
        memcpy(y, y1, sizeof y1);
        clamp(p, y);
    }
}

/* EHAPlant.advance */
static int advance(Plant *p, double dt, double u)
{
    double q = ceil(dt / substep_length(p, p->K_i) - 1e-9);
    double n = q > 1.0 ? q : 1.0;
    double h, u_sat;
    /* a step the host cannot mean (EHA_MAX_SUBSTEPS, model.plant): refused with fmi2Discard */
    if (!(n <= EHA_MAX_SUBSTEPS)) return 0;
    h = dt / n;
    u_sat = u > -p->u_max ? u : -p->u_max;
    u_sat = u_sat < p->u_max ? u_sat : p->u_max;
    p->cavitation = 0;
    for (long i = 0; i < (long)n; i++) substep(p, p->y, h, u_sat);
    p->t += dt;
    return 1;
}

static double saturate(const Plant *p, double u)
{
    double u_sat = u > -p->u_max ? u : -p->u_max;
    return u_sat < p->u_max ? u_sat : p->u_max;
}

/* The free right-hand side at the current state and the given inputs (no pressure
 * held), in the current mode. */
static void free_derivatives(const Plant *p, double u, double K_i, double F_ext, double dx[5])
{
    Plant q = *p;
    Rhs r;
    q.K_i = K_i;
    q.F_ext = F_ext;
    rhs_setup(&q, saturate(p, u), p->side, p->extending, &r);
    rhs_eval(&r, p->y, dx);
}

/* The Model Exchange right-hand side: the free one with a held chamber pressure's rate
 * set to 0 (docs/model.md, cavitation as a continuous-time mode). */
static void derivatives(const Plant *p, double u, double K_i, double F_ext, double dx[5])
{
    free_derivatives(p, u, K_i, F_ext, dx);
    if (p->held_a) dx[2] = 0.0;
    if (p->held_b) dx[3] = 0.0;
}

/* ------------------------------------------------------------------------------------ */
/* hooks */

void model_reset(Instance *inst, double *values, void *state)
{
    Plant *p = (Plant *)state;
    (void)inst;
    memset(p, 0, sizeof *p);
    load_parameters(p, values);
    p->K_i = values[VR_K_i];
    p->F_ext = values[VR_F_ext];
    equilibrium(p, p->K_i, p->F_ext);
    p->extending = 1;
}

fmi2Status model_initialize(Instance *inst, double *values, void *state)
{
    Plant *p = (Plant *)state;
    int bad = bad_parameter(values);
    if (bad >= 0) {
        int vr = EHA_RULES[bad].vr;
        fmu_log(inst, fmi2Error, "%s: parameter %s %s, got %.17g", fmu_call(inst),
                VARS[vr].name, rule_text(EHA_RULES[bad].rule), values[vr]);
        return fmi2Error;
    }
    model_reset(inst, values, state);
    p->t = 0.0;
    p->cavitation = 0;
    p->cavitation_count = 0.0;
    return fmi2OK;
}

fmi2Status model_do_step(Instance *inst, double *values, void *state, double t, double h)
{
    Plant *p = (Plant *)state;
    Plant saved = *p;
    (void)t;
    p->K_i = values[VR_K_i];
    p->F_ext = values[VR_F_ext];
    if (!advance(p, h, values[VR_u])) {
        *p = saved;
        fmu_log(inst, fmi2Discard, "%s: " EHA_SUBSTEP_LIMIT_MESSAGE, fmu_call(inst), h, EHA_MAX_SUBSTEPS);
        return fmi2Discard;
    }
    for (int i = 0; i < 5; i++) {
        if (!isfinite(p->y[i])) {
            *p = saved;
            fmu_log(inst, fmi2Discard, "%s: the plant state became non-finite in [%.17g, %.17g]; "
                    "the state is kept at %.17g", fmu_call(inst), t, t + h, t);
            return fmi2Discard;
        }
    }
    return fmi2OK;
}

void model_outputs(Instance *inst, double *values, const void *state, int initialized)
{
    const Plant *p = (const Plant *)state;
    Plant tmp;
    double K_i = values[VR_K_i], v, dx[N_STATES], z[N_EVENT_INDICATORS];
    (void)inst;
    if (!initialized) {
        /* The equilibrium the parameters and inputs set so far give (the start values
         * while a parameter is invalid). */
        double start[N_VARS];
        const double *src = values;
        if (bad_parameter(values) >= 0) {
            for (int i = 0; i < N_VARS; i++) start[i] = VARS[i].start;
            src = start;
        }
        memset(&tmp, 0, sizeof tmp);
        load_parameters(&tmp, src);
        equilibrium(&tmp, src[VR_K_i], src[VR_F_ext]);
        tmp.extending = 1;
        K_i = src[VR_K_i];
        p = &tmp;
        derivatives(p, src[VR_u], src[VR_K_i], src[VR_F_ext], dx);
        model_me_event_indicators(src, p, z);
    } else {
        derivatives(p, values[VR_u], values[VR_K_i], values[VR_F_ext], dx);
        model_me_event_indicators(values, p, z);
    }
    for (int i = 0; i < N_STATES; i++) values[DERIVATIVE_VR[i]] = dx[i];
    for (int i = 0; i < N_EVENT_INDICATORS; i++) values[EVENT_VR[i]] = z[i];
    values[VR_x_p] = p->y[0];
    values[VR_v_p] = p->y[1];
    values[VR_p_a] = p->y[2];
    values[VR_p_b] = p->y[3];
    values[VR_omega_m] = p->y[4];
    values[VR_p_L] = p->y[2] - p->alpha * p->y[3];
    values[VR_Q_l] = K_i * (p->y[2] - p->y[3]);
    values[VR_Q_l_lpm] = values[VR_Q_l] * EHA_M3S_TO_LPM;
    v = p->y[1] != 0.0 ? p->y[1] : p->y[4];
    if (p->side == EHA_SIDE_B) values[VR_quadrant] = v >= 0.0 ? 1.0 : 4.0;
    else values[VR_quadrant] = v >= 0.0 ? 2.0 : 3.0;
    values[VR_cavitation] = p->cavitation ? 1.0 : 0.0;
}

int model_state_valid(const double *values, const void *state)
{
    const Plant *p = (const Plant *)state;
    (void)values;
    if (p->side != EHA_SIDE_A && p->side != EHA_SIDE_B) return 0;
    if ((p->extending != 0 && p->extending != 1) || (p->ratio != 0 && p->ratio != 1)) return 0;
    if (p->cavitation != 0 && p->cavitation != 1) return 0;
    if ((p->held_a != 0 && p->held_a != 1) || (p->held_b != 0 && p->held_b != 1)) return 0;
    for (int i = 0; i < 5; i++)
        if (!isfinite(p->y[i])) return 0;
    return isfinite(p->t) && isfinite(p->K_i) && isfinite(p->F_ext) && isfinite(p->cavitation_count);
}

/* ------------------------------------------------------------------------------------ */
/* Model Exchange */

/* A chamber pressure at or below this [Pa] that is still falling enters cavitation: the
 * host's root finder stops within its tolerance of p = 0, on either side. */
#define CAVITATION_ENTRY 1e-3

/* Event iterations before the modes are declared chattering. */
#define MAX_MODE_ITERATIONS 8

void model_me_get_states(const void *state, double x[])
{
    memcpy(x, ((const Plant *)state)->y, 5 * sizeof(double));
}

void model_me_set_states(void *state, const double x[])
{
    memcpy(((Plant *)state)->y, x, 5 * sizeof(double));
}

void model_me_derivatives(const double *values, void *state, double dx[])
{
    derivatives((const Plant *)state, values[VR_u], values[VR_K_i], values[VR_F_ext], dx);
}

void model_me_event_indicators(const double *values, const void *state, double z[])
{
    const Plant *p = (const Plant *)state;
    double gp, gv, d[5];
    free_derivatives(p, values[VR_u], values[VR_K_i], values[VR_F_ext], d);
    event_values(p, p->y, &gp, &gv);
    z[0] = gp;
    z[1] = p->ratio ? (p->extending ? p->y[1] : -p->y[1]) : 1.0;
    z[2] = p->held_a ? d[2] : p->y[2];
    z[3] = p->held_b ? d[3] : p->y[3];
}

/* One pass over the modes; returns how many changed. */
static int update_modes(Plant *p, const double *values, int *states_changed)
{
    double gp, gv, d[5];
    int changed = 0;
    event_values(p, p->y, &gp, &gv);
    if (gp <= 0.0) {
        p->side = p->side == EHA_SIDE_B ? EHA_SIDE_A : EHA_SIDE_B;
        changed++;
    }
    if (p->ratio && ((p->extending && p->y[1] < 0.0) || (!p->extending && p->y[1] > 0.0))) {
        p->extending = !p->extending;
        changed++;
    }
    free_derivatives(p, values[VR_u], values[VR_K_i], values[VR_F_ext], d);
    for (int c = 0; c < 2; c++) {
        int *held = c == 0 ? &p->held_a : &p->held_b;
        double *pr = &p->y[2 + c];
        if (!*held && *pr <= CAVITATION_ENTRY && d[2 + c] < 0.0) {
            *held = 1;
            *pr = 0.0;
            *states_changed = 1;
            changed++;
        } else if (*held && d[2 + c] > 0.0) {
            *held = 0;
            changed++;
        }
    }
    p->cavitation = p->held_a || p->held_b;
    return changed;
}

fmi2Status model_me_update(Instance *inst, const double *values, void *state, int *states_changed)
{
    Plant *p = (Plant *)state;
    *states_changed = 0;
    for (int it = 0; it < MAX_MODE_ITERATIONS; it++)
        if (update_modes(p, values, states_changed) == 0) return fmi2OK;
    fmu_log(inst, fmi2Error, "%s: the modes (V2 side, direction, cavitation) do not settle after %d event "
            "iterations at x_p = %.17g, p_a = %.17g, p_b = %.17g", fmu_call(inst), MAX_MODE_ITERATIONS, p->y[0],
            p->y[2], p->y[3]);
    return fmi2Error;
}

/* Columns of the Jacobian: the 5 states, then the inputs u, K_i, F_ext. */
#define J_COLUMNS 8

/* d(derivatives)/d(states, inputs) in the current mode: the affine right-hand side's
 * coefficients (rhs_eval), a held chamber's row zero, u's column zero when saturated. */
static void jacobian(const Plant *p, const double *values, double J[5][J_COLUMNS])
{
    const double u = values[VR_u], K_i = values[VR_K_i];
    const double M = p->m_rod + p->m_L, Minv = 1.0 / M, Cinv = 1.0 / p->C, aA = p->alpha * p->A_a;
    const double pa = p->y[2], pb = p->y[3];
    const int on_b = p->side == EHA_SIDE_B, ratio = p->ratio && p->extending;
    const double K_low = on_b ? p->K_b : p->K_a, beta = 1.0 - p->alpha;
    /* d(Q_ac), d(Q_bc) by (p_a, p_b, omega_m, K_i) */
    double dac[4] = {0.0, 0.0, 0.0, 0.0}, dbc[4] = {0.0, 0.0, 0.0, 0.0};
    /* d(Q_p - Q_l) by the same */
    const double dG[4] = {-K_i, K_i, p->V_d, -(pa - pb)};
    memset(J, 0, 5 * J_COLUMNS * sizeof(double));
    if (ratio) {
        double c = on_b ? beta : beta / p->alpha;
        double *dq = on_b ? dbc : dac;
        for (int i = 0; i < 4; i++) dq[i] = c * dG[i];
    } else if (on_b) {
        dbc[1] = -K_low;
    } else {
        dac[0] = -K_low;
    }
    J[0][1] = 1.0;
    J[1][0] = -p->k * Minv;
    J[1][1] = -p->f * Minv;
    J[1][2] = p->A_a * Minv;
    J[1][3] = -aA * Minv;
    J[1][7] = Minv;
    /* C p_a' = Q_p + Q_ac - A_a v - Q_l;  C p_b' = -Q_p + Q_bc + aA v + Q_l */
    J[2][1] = -p->A_a * Cinv;
    J[2][2] = (dac[0] - K_i) * Cinv;
    J[2][3] = (dac[1] + K_i) * Cinv;
    J[2][4] = (p->V_d + dac[2]) * Cinv;
    J[2][6] = (dac[3] - (pa - pb)) * Cinv;
    J[3][1] = aA * Cinv;
    J[3][2] = (dbc[0] + K_i) * Cinv;
    J[3][3] = (dbc[1] - K_i) * Cinv;
    J[3][4] = (-p->V_d + dbc[2]) * Cinv;
    J[3][6] = (dbc[3] + (pa - pb)) * Cinv;
    J[4][4] = -p->tau_m;
    J[4][5] = fabs(u) < p->u_max ? p->tau_m * p->K_m : 0.0;
    if (p->held_a) memset(J[2], 0, sizeof J[2]);
    if (p->held_b) memset(J[3], 0, sizeof J[3]);
}

/* The row of an unknown (derivative k: k; state k: 5 + k) and the column of a known. */
static int unknown_row(unsigned vr)
{
    for (int k = 0; k < N_STATES; k++) {
        if ((int)vr == DERIVATIVE_VR[k]) return k;
        if ((int)vr == STATE_VR[k]) return N_STATES + k;
    }
    return -1;
}

static int known_column(unsigned vr)
{
    static const int inputs[3] = {VR_u, VR_K_i, VR_F_ext};
    for (int k = 0; k < N_STATES; k++)
        if ((int)vr == STATE_VR[k]) return k;
    for (int k = 0; k < 3; k++)
        if ((int)vr == inputs[k]) return N_STATES + k;
    return -1;
}

fmi2Status model_me_directional(Instance *inst, const double *values, void *state, const unsigned unknown[],
                                size_t n_unknown, const unsigned known[], size_t n_known, const double seed[],
                                double out[])
{
    double J[5][J_COLUMNS];
    for (size_t j = 0; j < n_known; j++) {
        if (known_column(known[j]) < 0) {
            fmu_log(inst, fmi2Error, "%s: value reference %u is neither a state nor an input", fmu_call(inst),
                    known[j]);
            return fmi2Error;
        }
    }
    jacobian((const Plant *)state, values, J);
    for (size_t i = 0; i < n_unknown; i++) {
        int row = unknown_row(unknown[i]);
        double s = 0.0;
        if (row < 0) {
            fmu_log(inst, fmi2Error, "%s: value reference %u is neither a state derivative nor a state",
                    fmu_call(inst), unknown[i]);
            return fmi2Error;
        }
        for (size_t j = 0; j < n_known; j++) {
            int col = known_column(known[j]);
            if (row < N_STATES) s += J[row][col] * seed[j];
            else if (col == row - N_STATES) s += seed[j]; /* a state by itself */
        }
        out[i] = s;
    }
    return fmi2OK;
}
