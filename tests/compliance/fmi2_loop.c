/* The article's Fig 10 loop in C, for hosts that run no Python (tests/compliance/test_platform_hosts.py):
 * a controller FMU and the plant FMU coupled as scenarios/fig10_ftc_leak.toml couples them,
 * the controller stepping first (u = ctrl(r, y = x_p)), then the plant (u, K_i).
 *
 * Usage: fmi2_loop CTRL_BINARY CTRL_GUID PLANT_BINARY PLANT_GUID
 *                  VR_R VR_Y VR_U  VR_PLANT_U VR_PLANT_KI VR_PLANT_XP
 *                  STEP N EVERY  R_AMPLITUDE R_PERIOD  K_END K_T_END  [c:VR=VALUE | p:VR=VALUE ...]
 * r is a square wave (R_AMPLITUDE on the first half of each R_PERIOD, 0 on the second),
 * K_i a ramp from 0 at t = 0 to K_END at K_T_END, held after; c:/p: set controller/plant
 * Real parameters in initialization mode. Prints "t x_p u" (%.17g) after every EVERY-th
 * step and "x_p=<value>" at the end. Exit code 0 only if every call returned fmi2OK.
 * The FMI 2.0 types come from the standard's headers (fmpy's c-code folder, -I).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#ifdef _WIN32
#include <windows.h>
static void *lib_open(const char *path) { return (void *)LoadLibraryA(path); }
static void *lib_sym(void *lib, const char *name) { return (void *)GetProcAddress((HMODULE)lib, name); }
#else
#include <dlfcn.h>
static void *lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *lib_sym(void *lib, const char *name) { return dlsym(lib, name); }
#endif

typedef struct {
    void *lib;
    fmi2Component c;
    fmi2SetRealTYPE *set;
    fmi2GetRealTYPE *get;
    fmi2DoStepTYPE *step;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)status, category, message);
}

static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

#define CHECK(call)                                              \
    do {                                                         \
        fmi2Status s_ = (call);                                  \
        if (s_ != fmi2OK) {                                      \
            fprintf(stderr, "%s returned %d\n", #call, (int)s_); \
            exit(4);                                             \
        }                                                        \
    } while (0)

static void *sym(void *lib, const char *name) {
    void *f = lib_sym(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(3);
    }
    return f;
}

static Fmu load(const char *binary, const char *guid, const char *name) {
    Fmu f;
    f.lib = lib_open(binary);
    if (!f.lib) {
        fprintf(stderr, "cannot load %s\n", binary);
        exit(3);
    }
    f.set = (fmi2SetRealTYPE *)sym(f.lib, "fmi2SetReal");
    f.get = (fmi2GetRealTYPE *)sym(f.lib, "fmi2GetReal");
    f.step = (fmi2DoStepTYPE *)sym(f.lib, "fmi2DoStep");
    f.c = ((fmi2InstantiateTYPE *)sym(f.lib, "fmi2Instantiate"))(name, fmi2CoSimulation, guid, "", &cb, 0, 0);
    if (!f.c) {
        fprintf(stderr, "fmi2Instantiate of %s failed\n", name);
        exit(4);
    }
    CHECK(((fmi2SetupExperimentTYPE *)sym(f.lib, "fmi2SetupExperiment"))(f.c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(((fmi2EnterInitializationModeTYPE *)sym(f.lib, "fmi2EnterInitializationMode"))(f.c));
    return f;
}

static void set1(Fmu *f, fmi2ValueReference vr, fmi2Real v) { CHECK(f->set(f->c, &vr, 1, &v)); }

static fmi2Real get1(Fmu *f, fmi2ValueReference vr) {
    fmi2Real v = 0.0;
    CHECK(f->get(f->c, &vr, 1, &v));
    return v;
}

static void finish(Fmu *f) {
    CHECK(((fmi2TerminateTYPE *)sym(f->lib, "fmi2Terminate"))(f->c));
    ((fmi2FreeInstanceTYPE *)sym(f->lib, "fmi2FreeInstance"))(f->c);
}

int main(int argc, char **argv) {
    if (argc < 18) {
        fprintf(stderr, "usage: %s CTRL_BINARY CTRL_GUID PLANT_BINARY PLANT_GUID VR_R VR_Y VR_U VR_PLANT_U "
                        "VR_PLANT_KI VR_PLANT_XP STEP N EVERY R_AMPLITUDE R_PERIOD K_END K_T_END [c:VR=V|p:VR=V...]\n",
                argv[0]);
        return 2;
    }
    fmi2ValueReference vr_r = (fmi2ValueReference)atoi(argv[5]), vr_y = (fmi2ValueReference)atoi(argv[6]);
    fmi2ValueReference vr_u = (fmi2ValueReference)atoi(argv[7]), vr_pu = (fmi2ValueReference)atoi(argv[8]);
    fmi2ValueReference vr_pk = (fmi2ValueReference)atoi(argv[9]), vr_px = (fmi2ValueReference)atoi(argv[10]);
    double h = atof(argv[11]), r_amp = atof(argv[14]), r_period = atof(argv[15]);
    double k_end = atof(argv[16]), k_t_end = atof(argv[17]);
    long n = atol(argv[12]), every = atol(argv[13]);
    Fmu ctrl = load(argv[1], argv[2], "ctrl"), plant = load(argv[3], argv[4], "plant");
    for (int i = 18; i < argc; i++) {
        unsigned vr;
        double v;
        char which;
        if (sscanf(argv[i], "%c:%u=%lf", &which, &vr, &v) != 3 || (which != 'c' && which != 'p')) {
            fprintf(stderr, "bad parameter %s (c:VR=VALUE or p:VR=VALUE)\n", argv[i]);
            return 2;
        }
        set1(which == 'c' ? &ctrl : &plant, (fmi2ValueReference)vr, v);
    }
    CHECK(((fmi2ExitInitializationModeTYPE *)sym(ctrl.lib, "fmi2ExitInitializationMode"))(ctrl.c));
    CHECK(((fmi2ExitInitializationModeTYPE *)sym(plant.lib, "fmi2ExitInitializationMode"))(plant.c));
    fmi2Real x = get1(&plant, vr_px), u = 0.0;
    for (long k = 0; k < n; k++) {
        double t = (double)k * h;
        double r = fmod(t, r_period) < 0.5 * r_period ? r_amp : 0.0;
        double K = t >= k_t_end ? k_end : k_end * (t / k_t_end);
        set1(&ctrl, vr_r, r);
        set1(&ctrl, vr_y, x);
        CHECK(ctrl.step(ctrl.c, t, h, 1));
        u = get1(&ctrl, vr_u);
        set1(&plant, vr_pu, u);
        set1(&plant, vr_pk, K);
        CHECK(plant.step(plant.c, t, h, 1));
        x = get1(&plant, vr_px);
        if ((k + 1) % every == 0) {
            printf("%.17g %.17g %.17g\n", (double)(k + 1) * h, x, u);
        }
    }
    finish(&ctrl);
    finish(&plant);
    printf("x_p=%.17g\n", x);
    return 0;
}
