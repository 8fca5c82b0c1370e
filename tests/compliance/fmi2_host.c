/* A minimal non-Python FMI 2.0 co-simulation host (tests/compliance/test_importers.py,
 * test_memory_safety.py, test_windows.py).
 *
 * Usage: fmi2_host BINARY RESOURCE_URI GUID VR_IN VALUE VR_OUT STEP N_STEPS [--state]
 * loads the FMU binary, instantiates it through the FMI 2.0 C API, holds input VR_IN
 * at VALUE, takes N_STEPS communication steps of STEP seconds and prints the Real
 * output VR_OUT ("x_p=%.17g"). Exit code 0 only if every call returned fmi2OK.
 *
 * --state (FMUs with canGetAndSetFMUstate and canSerializeFMUstate) goes through the
 * rest of the API as well: the state at N_STEPS/2 is saved and serialized; the run is
 * finished, restored and finished again, then deserialized into a second instance and
 * finished there, then fmi2Reset and run from the start once more. All four results
 * must be bit-identical (exit 5 otherwise). Every state and instance is freed, so a
 * memory checker (valgrind, ASan) sees the whole life cycle. The library stays loaded
 * (as most hosts keep it): pythonfmu binaries must not be unloaded before exit.
 *
 * Self-contained (the FMI 2.0 types it needs are declared here) so the test needs
 * only a C compiler:   cc -o fmi2_host fmi2_host.c -ldl
 * and for Windows:     x86_64-w64-mingw32-gcc -o fmi2_host.exe fmi2_host.c
 * pythonfmu binaries do not link libpython: run with LD_PRELOAD=<libpython> and
 * PYTHONHOME set (see `python -m fmu_build env`). Native binaries need nothing.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library lib_open(const char *path) { return LoadLibraryA(path); }
static void *lib_sym(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
static const char *lib_error(void) {
    static char msg[64];
    snprintf(msg, sizeof msg, "LoadLibrary failed, error %lu", (unsigned long)GetLastError());
    return msg;
}
#else
#include <dlfcn.h>
typedef void *Library;
static Library lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *lib_sym(Library lib, const char *name) { return dlsym(lib, name); }
static const char *lib_error(void) { return dlerror(); }
#endif

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef char fmi2Byte;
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
typedef fmi2Status (*GetState)(fmi2Component, fmi2FMUstate *);
typedef fmi2Status (*SetState)(fmi2Component, fmi2FMUstate);
typedef fmi2Status (*FreeState)(fmi2Component, fmi2FMUstate *);
typedef fmi2Status (*StateSize)(fmi2Component, fmi2FMUstate, size_t *);
typedef fmi2Status (*Serialize)(fmi2Component, fmi2FMUstate, fmi2Byte *, size_t);
typedef fmi2Status (*Deserialize)(fmi2Component, const fmi2Byte *, size_t, fmi2FMUstate *);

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

static Library lib;

static void *sym(const char *name) {
    void *f = lib_sym(lib, name);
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
            exit(4);                                             \
        }                                                        \
    } while (0)

static fmi2CallbackFunctions cb;
static const char *guid, *resources;
static fmi2ValueReference vr_in, vr_out;
static fmi2Real value, h;

static fmi2Component instantiate(const char *name) {
    fmi2Component c = ((Instantiate)sym("fmi2Instantiate"))(name, fmi2CoSimulation, guid,
                                                             resources, &cb, 0, 1);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        exit(4);
    }
    return c;
}

static void initialize(fmi2Component c) {
    CHECK(((SetupExperiment)sym("fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(((Simple)sym("fmi2EnterInitializationMode"))(c));
    CHECK(((RealIO)sym("fmi2SetReal"))(c, &vr_in, 1, &value));
    CHECK(((Simple)sym("fmi2ExitInitializationMode"))(c));
}

/* Steps k0 .. n-1 from communication point *t (advanced by h each step, as hosts
 * usually do); the output at the end. */
static fmi2Real run(fmi2Component c, fmi2Real *t, long k0, long n) {
    DoStep doStep = (DoStep)sym("fmi2DoStep");
    for (long k = k0; k < n; k++) {
        CHECK(doStep(c, *t, h, 1));
        *t += h;
    }
    fmi2Real x = 0.0;
    CHECK(((RealIO)sym("fmi2GetReal"))(c, &vr_out, 1, &x));
    return x;
}

static int same(const char *what, fmi2Real a, fmi2Real b) {
    if (memcmp(&a, &b, sizeof a) != 0) {
        fprintf(stderr, "%s: %.17g differs from %.17g\n", what, b, a);
        return 0;
    }
    return 1;
}

int main(int argc, char **argv) {
    int state = argc == 10 && strcmp(argv[9], "--state") == 0;
    if (argc != 9 && !state) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID VR_IN VALUE VR_OUT STEP N [--state]\n",
                argv[0]);
        return 2;
    }
    lib = lib_open(argv[1]);
    if (!lib) {
        fprintf(stderr, "cannot load %s: %s\n", argv[1], lib_error());
        return 3;
    }
    resources = argv[2];
    guid = argv[3];
    vr_in = (fmi2ValueReference)atoi(argv[4]);
    value = atof(argv[5]);
    vr_out = (fmi2ValueReference)atoi(argv[6]);
    h = atof(argv[7]);
    long n = atol(argv[8]);
    cb.logger = logger;
    cb.allocateMemory = calloc;
    cb.freeMemory = free;

    fmi2Component c = instantiate("c_host");
    initialize(c);
    int ok = 1;
    fmi2Real x, t = 0.0, t_half, t2;
    if (!state) {
        x = run(c, &t, 0, n);
    } else {
        long half = n / 2;
        fmi2FMUstate saved = NULL, restored = NULL;
        size_t size = 0;
        run(c, &t, 0, half);
        t_half = t;
        CHECK(((GetState)sym("fmi2GetFMUstate"))(c, &saved));
        CHECK(((StateSize)sym("fmi2SerializedFMUstateSize"))(c, saved, &size));
        fmi2Byte *bytes = malloc(size ? size : 1);
        CHECK(((Serialize)sym("fmi2SerializeFMUstate"))(c, saved, bytes, size));
        x = run(c, &t, half, n);
        CHECK(((SetState)sym("fmi2SetFMUstate"))(c, saved));
        t2 = t_half;
        ok &= same("after fmi2SetFMUstate", x, run(c, &t2, half, n));
        CHECK(((FreeState)sym("fmi2FreeFMUstate"))(c, &saved));

        fmi2Component c2 = instantiate("c_host_2");
        CHECK(((Deserialize)sym("fmi2DeSerializeFMUstate"))(c2, bytes, size, &restored));
        free(bytes);
        CHECK(((SetState)sym("fmi2SetFMUstate"))(c2, restored));
        CHECK(((FreeState)sym("fmi2FreeFMUstate"))(c2, &restored));
        t2 = t_half;
        ok &= same("deserialized into a second instance", x, run(c2, &t2, half, n));
        CHECK(((Simple)sym("fmi2Terminate"))(c2));
        ((FreeInstance)sym("fmi2FreeInstance"))(c2);

        CHECK(((Simple)sym("fmi2Terminate"))(c));
        CHECK(((Simple)sym("fmi2Reset"))(c));
        initialize(c);
        t2 = 0.0;
        ok &= same("after fmi2Reset", x, run(c, &t2, 0, n));
    }
    printf("x_p=%.17g\n", x);
    fflush(stdout);
    CHECK(((Simple)sym("fmi2Terminate"))(c));
    ((FreeInstance)sym("fmi2FreeInstance"))(c);
    return ok ? 0 : 5;
}
