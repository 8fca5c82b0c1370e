/* A minimal non-Python FMI 2.0 co-simulation host (tests/compliance/test_importers.py).
 *
 * Usage: fmi2_host BINARY RESOURCE_URI GUID VR_IN VALUE VR_OUT STEP N_STEPS
 * dlopens the FMU binary, instantiates it through the FMI 2.0 C API, holds input
 * VR_IN at VALUE, takes N_STEPS communication steps of STEP seconds and prints the
 * Real output VR_OUT ("x_p=%.17g"). Exit code 0 only if every call returned fmi2OK.
 *
 * Self-contained (the FMI 2.0 types it needs are declared here) so the test needs
 * only the system C compiler: cc -o fmi2_host fmi2_host.c -ldl
 * pythonfmu binaries do not link libpython: run with LD_PRELOAD=<libpython> and
 * PYTHONHOME set (see `python -m fmu_build env`).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*SetupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,
                                      fmi2Boolean, fmi2Real);
typedef fmi2Status (*Simple)(fmi2Component);
typedef fmi2Status (*RealIO)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*FreeInstance)(fmi2Component);

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(3);
    }
    return f;
}

#define CHECK(call)                                              \
    do {                                                         \
        fmi2Status s_ = (call);                                  \
        if (s_ != fmi2OK) {                                      \
            fprintf(stderr, "%s returned %d\n", #call, (int)s_); \
            return 4;                                            \
        }                                                        \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 9) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID VR_IN VALUE VR_OUT STEP N\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 3;
    }
    fmi2ValueReference vr_in = (fmi2ValueReference)atoi(argv[4]);
    fmi2Real value = atof(argv[5]);
    fmi2ValueReference vr_out = (fmi2ValueReference)atoi(argv[6]);
    fmi2Real h = atof(argv[7]);
    long n = atol(argv[8]);

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = ((Instantiate)sym(lib, "fmi2Instantiate"))(
        "c_host", fmi2CoSimulation, argv[3], argv[2], &cb, 0, 1);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 4;
    }
    CHECK(((SetupExperiment)sym(lib, "fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(((Simple)sym(lib, "fmi2EnterInitializationMode"))(c));
    CHECK(((RealIO)sym(lib, "fmi2SetReal"))(c, &vr_in, 1, &value));
    CHECK(((Simple)sym(lib, "fmi2ExitInitializationMode"))(c));
    DoStep doStep = (DoStep)sym(lib, "fmi2DoStep");
    fmi2Real t = 0.0;
    for (long k = 0; k < n; k++) {
        CHECK(doStep(c, t, h, 1));
        t += h;
    }
    fmi2Real x = 0.0;
    CHECK(((RealIO)sym(lib, "fmi2GetReal"))(c, &vr_out, 1, &x));
    printf("x_p=%.17g\n", x);
    fflush(stdout);
    CHECK(((Simple)sym(lib, "fmi2Terminate"))(c));
    ((FreeInstance)sym(lib, "fmi2FreeInstance"))(c);
    return 0;
}
