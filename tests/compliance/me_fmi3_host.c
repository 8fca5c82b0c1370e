/* A non-Python host for the native plant's other forms (tests/compliance/test_native_hosts.py),
 * built against fmpy's FMI headers:   cc -I <fmpy>/c-code -o me_fmi3_host me_fmi3_host.c -ldl
 *
 *   me_fmi3_host fmi3 BINARY TOKEN VR_U VALUE VR_X STEP N_STEPS
 *       FMI 3.0 co-simulation: u = VALUE held, N_STEPS fmi3DoStep of STEP; the state at
 *       N_STEPS/2 is serialized, the run finished, then deserialized into a second
 *       instance and finished there: both must agree bit for bit (exit 5 otherwise).
 *   me_fmi3_host me BINARY GUID VR_U VALUE VR_X STEP N_STEPS
 *       FMI 2.0 Model Exchange integrated here: classical RK4 on steps of STEP / 100,
 *       the event indicators checked after each, and where one changes sign the FMU's
 *       event iteration (fmi2EnterEventMode, fmi2NewDiscreteStates until settled,
 *       fmi2EnterContinuousTimeMode) with the states read back; N_STEPS such STEPs.
 *
 * Prints (for me, "events=N" and) "x_p=%.17g"; exit 0 only if every call returned OK. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

static void *lib;
#define SYM(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 1; }
#define OK(x) do { if ((x) != 0) { fprintf(stderr, "failed: %s\n", #x); return 1; } } while (0)

static void log_fmi3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String cat, fmi3String msg)
{
    (void)e;
    fprintf(stderr, "[%d %s] %s\n", (int)s, cat, msg);
}

static void log_fmi2(fmi2ComponentEnvironment e, fmi2String name, fmi2Status s, fmi2String cat, fmi2String msg, ...)
{
    (void)e;
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)s, cat, msg);
}

static int run_fmi3(const char *token, fmi3ValueReference vu, double u, fmi3ValueReference vx, double h, long n)
{
    SYM(fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation)
    SYM(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode)
    SYM(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode)
    SYM(fmi3SetFloat64TYPE, fmi3SetFloat64)
    SYM(fmi3GetFloat64TYPE, fmi3GetFloat64)
    SYM(fmi3DoStepTYPE, fmi3DoStep)
    SYM(fmi3GetFMUStateTYPE, fmi3GetFMUState)
    SYM(fmi3SetFMUStateTYPE, fmi3SetFMUState)
    SYM(fmi3FreeFMUStateTYPE, fmi3FreeFMUState)
    SYM(fmi3SerializedFMUStateSizeTYPE, fmi3SerializedFMUStateSize)
    SYM(fmi3SerializeFMUStateTYPE, fmi3SerializeFMUState)
    SYM(fmi3DeserializeFMUStateTYPE, fmi3DeserializeFMUState)
    SYM(fmi3TerminateTYPE, fmi3Terminate)
    SYM(fmi3FreeInstanceTYPE, fmi3FreeInstance)
    fmi3Instance a = fmi3InstantiateCoSimulation("a", token, "", 0, 0, 0, 0, NULL, 0, NULL, log_fmi3, NULL);
    fmi3Instance b = fmi3InstantiateCoSimulation("b", token, "", 0, 0, 0, 0, NULL, 0, NULL, log_fmi3, NULL);
    fmi3FMUState sa = NULL, sb = NULL;
    fmi3Boolean ev, term, early;
    fmi3Float64 last, xa, xb;
    fmi3Byte *bytes;
    size_t size;
    if (!a || !b) return 1;
    OK(fmi3EnterInitializationMode(a, 0, 0.0, 0.0, 0, 0.0));
    OK(fmi3SetFloat64(a, &vu, 1, &u, 1));
    OK(fmi3ExitInitializationMode(a));
    OK(fmi3EnterInitializationMode(b, 0, 0.0, 0.0, 0, 0.0));
    OK(fmi3ExitInitializationMode(b));
    for (long i = 0; i < n; i++) {
        if (i == n / 2) {
            OK(fmi3GetFMUState(a, &sa));
            OK(fmi3SerializedFMUStateSize(a, sa, &size));
            bytes = (fmi3Byte *)malloc(size);
            OK(fmi3SerializeFMUState(a, sa, bytes, size));
            OK(fmi3DeserializeFMUState(b, bytes, size, &sb));
            OK(fmi3SetFMUState(b, sb));
            free(bytes);
        }
        OK(fmi3DoStep(a, i * h, h, 1, &ev, &term, &early, &last));
    }
    for (long i = n / 2; i < n; i++) OK(fmi3DoStep(b, i * h, h, 1, &ev, &term, &early, &last));
    OK(fmi3GetFloat64(a, &vx, 1, &xa, 1));
    OK(fmi3GetFloat64(b, &vx, 1, &xb, 1));
    printf("x_p=%.17g\n", xa);
    OK(fmi3FreeFMUState(a, &sa));
    OK(fmi3FreeFMUState(b, &sb));
    fmi3Terminate(a);
    fmi3Terminate(b);
    fmi3FreeInstance(a);
    fmi3FreeInstance(b);
    return memcmp(&xa, &xb, sizeof xa) == 0 ? 0 : 5;
}

#define NX 5
#define NZ 4

static int run_me(const char *guid, fmi2ValueReference vu, double u, fmi2ValueReference vx, double h, long n)
{
    SYM(fmi2InstantiateTYPE, fmi2Instantiate)
    SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    SYM(fmi2SetRealTYPE, fmi2SetReal)
    SYM(fmi2GetRealTYPE, fmi2GetReal)
    SYM(fmi2EnterEventModeTYPE, fmi2EnterEventMode)
    SYM(fmi2NewDiscreteStatesTYPE, fmi2NewDiscreteStates)
    SYM(fmi2EnterContinuousTimeModeTYPE, fmi2EnterContinuousTimeMode)
    SYM(fmi2SetTimeTYPE, fmi2SetTime)
    SYM(fmi2SetContinuousStatesTYPE, fmi2SetContinuousStates)
    SYM(fmi2GetContinuousStatesTYPE, fmi2GetContinuousStates)
    SYM(fmi2GetDerivativesTYPE, fmi2GetDerivatives)
    SYM(fmi2GetEventIndicatorsTYPE, fmi2GetEventIndicators)
    SYM(fmi2CompletedIntegratorStepTYPE, fmi2CompletedIntegratorStep)
    SYM(fmi2TerminateTYPE, fmi2Terminate)
    SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {log_fmi2, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("me", fmi2ModelExchange, guid, "", &cb, 0, 0);
    fmi2EventInfo info;
    double x[NX], k[4][NX], s[NX], z0[NZ], z[NZ], t = 0.0, dt = h / 100.0, xp;
    long events = 0;
    fmi2Boolean enter, term;
    if (!c) return 1;
    OK(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
    OK(fmi2EnterInitializationMode(c));
    OK(fmi2SetReal(c, &vu, 1, &u));
    OK(fmi2ExitInitializationMode(c));
    do OK(fmi2NewDiscreteStates(c, &info)); while (info.newDiscreteStatesNeeded);
    OK(fmi2EnterContinuousTimeMode(c));
    OK(fmi2GetContinuousStates(c, x, NX));
    OK(fmi2GetEventIndicators(c, z0, NZ));
    for (long step = 0; step < 100 * n; step++) {
        for (int st = 0; st < 4; st++) {
            double cst = st == 0 ? 0.0 : st == 3 ? dt : 0.5 * dt;
            for (int i = 0; i < NX; i++) s[i] = x[i] + (st ? cst * k[st - 1][i] : 0.0);
            OK(fmi2SetTime(c, t + cst));
            OK(fmi2SetContinuousStates(c, s, NX));
            OK(fmi2GetDerivatives(c, k[st], NX));
        }
        for (int i = 0; i < NX; i++) x[i] += dt / 6.0 * (k[0][i] + 2.0 * (k[1][i] + k[2][i]) + k[3][i]);
        t = (step + 1) * dt;
        OK(fmi2SetTime(c, t));
        OK(fmi2SetContinuousStates(c, x, NX));
        OK(fmi2CompletedIntegratorStep(c, 1, &enter, &term));
        OK(fmi2GetEventIndicators(c, z, NZ));
        for (int i = 0; i < NZ; i++) {
            if ((z[i] > 0.0) != (z0[i] > 0.0)) {
                events++;
                OK(fmi2EnterEventMode(c));
                do OK(fmi2NewDiscreteStates(c, &info)); while (info.newDiscreteStatesNeeded);
                OK(fmi2EnterContinuousTimeMode(c));
                OK(fmi2GetContinuousStates(c, x, NX));
                OK(fmi2GetEventIndicators(c, z, NZ));
                break;
            }
        }
        memcpy(z0, z, sizeof z);
    }
    OK(fmi2GetReal(c, &vx, 1, &xp));
    printf("events=%ld\nx_p=%.17g\n", events, xp);
    OK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 9) {
        fprintf(stderr, "usage: me_fmi3_host fmi3|me BINARY TOKEN VR_U VALUE VR_X STEP N_STEPS\n");
        return 2;
    }
    lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    if (strcmp(argv[1], "fmi3") == 0)
        return run_fmi3(argv[3], (unsigned)atoi(argv[4]), atof(argv[5]), (unsigned)atoi(argv[6]), atof(argv[7]),
                        atol(argv[8]));
    return run_me(argv[3], (unsigned)atoi(argv[4]), atof(argv[5]), (unsigned)atoi(argv[6]), atof(argv[7]),
                  atol(argv[8]));
}
