/* The limit of co-simulating the Fig 10 loop: the native QFT_FTC controller and EHA
 * plant stepped by a minimal C program, the connections hard-wired (plant.x_p ->
 * ctrl.y, ctrl.u -> plant.u) and the reference and leakage precomputed by the caller.
 * It makes the FMI calls the master makes for the scenario's recorded variables (the
 * same batches: ctrl fmi2GetReal [u, e]; plant fmi2GetReal [x_p, Q_l_lpm, p_L] and
 * fmi2GetInteger [quadrant]) and keeps only x_p.
 *
 * Built as a shared library (fmu_build.native.builder.compile_library) and called by
 * benchmarks/cosim_speed.py through ctypes:
 *
 *   limit_run(argc, argv, &cpu_seconds), argv = {"limit", CTRL.so, CTRL_GUID,
 *       CTRL_RESOURCES, PLANT.so, PLANT_GUID, PLANT_RESOURCES, SIGNALS, N, H, TS, M_L, K,
 *       VR_TS, VR_Y, VR_R, VR_U, VR_E, VR_ML, VR_K, VR_PU, VR_KI, VR_XP, VR_Q, VR_PL,
 *       VR_QUADRANT, OUT}
 *
 * SIGNALS holds N pairs of doubles (r, K_i at point n); OUT receives the N + 1 values
 * of x_p; cpu_seconds the CPU time of the stepping loop (thread CPU clock). Returns 0,
 * 2 on bad arguments or a library that does not load, 3 on a failed call, 4 when OUT
 * cannot be written.
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2Component c;
} fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String cat,
                   fmi2String msg, ...)
{
    (void)env; (void)name; (void)st; (void)cat; (void)msg;
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int load(fmu *f, const char *so, const char *name, const char *guid, const char *res)
{
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    f->instantiate = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    f->setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    f->enter = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    f->set_real = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    f->get_real = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    f->get_integer = (fmi2GetIntegerTYPE *)dlsym(lib, "fmi2GetInteger");
    f->do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    f->terminate = (fmi2TerminateTYPE *)dlsym(lib, "fmi2Terminate");
    f->free_instance = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    if (!f->instantiate || !f->setup || !f->enter || !f->exit_init || !f->set_real || !f->get_real || !f->get_integer ||
        !f->do_step || !f->terminate || !f->free_instance) {
        fprintf(stderr, "%s: an FMI function is missing\n", so);
        return 1;
    }
    f->c = f->instantiate(name, fmi2CoSimulation, guid, res, &callbacks, fmi2False, fmi2False);
    if (!f->c) {
        fprintf(stderr, "%s: fmi2Instantiate failed\n", name);
        return 1;
    }
    return 0;
}

#define CHECK(x) do { if ((x) > fmi2Warning) { fprintf(stderr, "%s failed\n", #x); return 3; } } while (0)

__attribute__((visibility("default"))) int limit_run(int argc, char **argv, double *cpu_seconds)
{
    if (argc != 27) {
        fprintf(stderr, "limit_run: 27 arguments expected\n");
        return 2;
    }
    fmu ctrl, plant;
    if (load(&ctrl, argv[1], "ctrl", argv[2], argv[3]) || load(&plant, argv[4], "plant", argv[5], argv[6]))
        return 2;
    long n_steps = atol(argv[8]);
    double h = atof(argv[9]), ts = atof(argv[10]), m_l = atof(argv[11]), k = atof(argv[12]);
    fmi2ValueReference vr_ts = atoi(argv[13]), vr_y = atoi(argv[14]), vr_r = atoi(argv[15]);
    fmi2ValueReference cout_vr[2] = {atoi(argv[16]), atoi(argv[17])};
    fmi2ValueReference vr_ml = atoi(argv[18]), vr_k = atoi(argv[19]), vr_pu = atoi(argv[20]),
                       vr_ki = atoi(argv[21]);
    fmi2ValueReference pout_vr[3] = {atoi(argv[22]), atoi(argv[23]), atoi(argv[24])};
    fmi2ValueReference vr_quadrant = atoi(argv[25]);
    double *sig = malloc(sizeof(double) * 2 * (size_t)n_steps), *xs = malloc(sizeof(double) * (size_t)(n_steps + 1));
    FILE *in = fopen(argv[7], "rb");
    if (!in || fread(sig, sizeof(double) * 2, (size_t)n_steps, in) != (size_t)n_steps) {
        fprintf(stderr, "cannot read %s\n", argv[7]);
        return 2;
    }
    fclose(in);
    double stop = (double)n_steps * h;
    CHECK(ctrl.setup(ctrl.c, fmi2False, 0.0, 0.0, fmi2True, stop));
    CHECK(plant.setup(plant.c, fmi2False, 0.0, 0.0, fmi2True, stop));
    CHECK(ctrl.set_real(ctrl.c, &vr_ts, 1, &ts));
    fmi2ValueReference pvr[2] = {vr_ml, vr_k};
    double pv[2] = {m_l, k};
    CHECK(plant.set_real(plant.c, pvr, 2, pv));
    CHECK(ctrl.enter(ctrl.c));
    CHECK(plant.enter(plant.c));
    CHECK(ctrl.exit_init(ctrl.c));
    CHECK(plant.exit_init(plant.c));
    fmi2ValueReference cin[2] = {vr_y, vr_r}, pin[2] = {vr_pu, vr_ki};
    double cv[2], pvals[2], cout[2], pout[3];
    fmi2Integer quadrant;
    CHECK(ctrl.get_real(ctrl.c, cout_vr, 2, cout));
    CHECK(plant.get_real(plant.c, pout_vr, 3, pout));
    xs[0] = pout[0];
    struct timespec a, b;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
    for (long n = 0; n < n_steps; n++) {
        double t = (double)n * h;
        cv[0] = pout[0];
        cv[1] = sig[2 * n];
        CHECK(ctrl.set_real(ctrl.c, cin, 2, cv));
        CHECK(ctrl.do_step(ctrl.c, t, h, fmi2True));
        CHECK(ctrl.get_real(ctrl.c, cout_vr, 2, cout));
        pvals[0] = cout[0];
        pvals[1] = sig[2 * n + 1];
        CHECK(plant.set_real(plant.c, pin, 2, pvals));
        CHECK(plant.do_step(plant.c, t, h, fmi2True));
        CHECK(plant.get_real(plant.c, pout_vr, 3, pout));
        CHECK(plant.get_integer(plant.c, &vr_quadrant, 1, &quadrant));
        xs[n + 1] = pout[0];
    }
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
    *cpu_seconds = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
    FILE *out = fopen(argv[26], "wb");
    if (!out || fwrite(xs, sizeof(double), (size_t)(n_steps + 1), out) != (size_t)(n_steps + 1))
        return 4;
    fclose(out);
    ctrl.terminate(ctrl.c);
    plant.terminate(plant.c);
    ctrl.free_instance(ctrl.c);
    plant.free_instance(plant.c);
    free(sig);
    free(xs);
    return 0;
}
