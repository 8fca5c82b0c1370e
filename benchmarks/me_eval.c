/* One evaluation of the Model Exchange plant's derivatives and event indicators in C
 * alone: the FMU's binary loaded with dlopen, instantiated for Model Exchange, in
 * continuous-time mode at the equilibrium start with u = 1 V; then N evaluations of
 * fmi2GetDerivatives + fmi2GetEventIndicators, the first state nudged each time (so
 * no call sees the same input twice). Prints the thread CPU time per evaluation [ns].
 *
 *   me_eval BINARY GUID VR_U N
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void quiet(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e; (void)n; (void)s; (void)c; (void)m;
}

#define SYM(T, name) T name = (T)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 1; }

int main(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {quiet, calloc, free, NULL, NULL};
    fmi2EventInfo info;
    double x[5], dx[5], z[4], u = 1.0, acc = 0.0;
    struct timespec t0, t1;
    void *lib;
    fmi2Component c;
    fmi2ValueReference vu;
    long n;
    if (argc != 5) return 2;
    lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) return 1;
    vu = (fmi2ValueReference)atoi(argv[3]);
    n = atol(argv[4]);
    {
        SYM(fmi2InstantiateTYPE *, fmi2Instantiate)
        SYM(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)
        SYM(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)
        SYM(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)
        SYM(fmi2SetRealTYPE *, fmi2SetReal)
        SYM(fmi2NewDiscreteStatesTYPE *, fmi2NewDiscreteStates)
        SYM(fmi2EnterContinuousTimeModeTYPE *, fmi2EnterContinuousTimeMode)
        SYM(fmi2GetContinuousStatesTYPE *, fmi2GetContinuousStates)
        SYM(fmi2SetContinuousStatesTYPE *, fmi2SetContinuousStates)
        SYM(fmi2GetDerivativesTYPE *, fmi2GetDerivatives)
        SYM(fmi2GetEventIndicatorsTYPE *, fmi2GetEventIndicators)
        SYM(fmi2FreeInstanceTYPE *, fmi2FreeInstance)
        c = fmi2Instantiate("me", fmi2ModelExchange, argv[2], "", &cb, fmi2False, fmi2False);
        if (!c || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) ||
            fmi2EnterInitializationMode(c) || fmi2SetReal(c, &vu, 1, &u) || fmi2ExitInitializationMode(c) ||
            fmi2NewDiscreteStates(c, &info) || fmi2EnterContinuousTimeMode(c) || fmi2GetContinuousStates(c, x, 5))
            return 1;
        fmi2SetContinuousStates(c, x, 5);
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
        for (long i = 0; i < n; i++) {
            x[0] += 1e-12;
            fmi2SetContinuousStates(c, x, 5);
            fmi2GetDerivatives(c, dx, 5);
            fmi2GetEventIndicators(c, z, 4);
            acc += dx[1] + z[0];
        }
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
        fmi2FreeInstance(c);
    }
    printf("%.3f %.17g\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double)n, acc);
    return 0;
}
