/* Two native FMUs linked statically into one program through their function prefixes:
 * EHA (FMI 2.0, -DFMI2_FUNCTION_PREFIX=EHA_) and a controller (FMI 3.0,
 * -DFMI3_FUNCTION_PREFIX=CTRL_). The plant is driven open loop with u = 1 V for 1 s in
 * 1 ms steps; the controller takes one step with r = 0.1 m, y = 0.
 *
 *   static_host EHA_GUID VR_U VR_X_P CTRL_TOKEN VR_R VR_Y VR_CTRL_U
 *
 * prints "x_p <value>" and "u <value>" (%.17g); exits 1 on any failed call. */
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#define FMI3_FUNCTION_PREFIX CTRL_
#include "fmi3Functions.h"

/* fmpy's fmi2Functions.h declares the unprefixed names only: the prefixed ones. */
fmi2InstantiateTYPE EHA_fmi2Instantiate;
fmi2SetupExperimentTYPE EHA_fmi2SetupExperiment;
fmi2EnterInitializationModeTYPE EHA_fmi2EnterInitializationMode;
fmi2ExitInitializationModeTYPE EHA_fmi2ExitInitializationMode;
fmi2SetRealTYPE EHA_fmi2SetReal;
fmi2GetRealTYPE EHA_fmi2GetReal;
fmi2DoStepTYPE EHA_fmi2DoStep;
fmi2TerminateTYPE EHA_fmi2Terminate;
fmi2FreeInstanceTYPE EHA_fmi2FreeInstance;

static void log_fmi2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat,
                 fmi2String msg, ...)
{
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)status, cat, msg);
}

static void log_fmi3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String cat, fmi3String msg)
{
    (void)env;
    fprintf(stderr, "[ctrl %d %s] %s\n", (int)status, cat, msg);
}

#define OK(x) do { if ((x) != 0) { fprintf(stderr, "failed: %s\n", #x); return 1; } } while (0)

int main(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {log_fmi2, calloc, free, NULL, NULL};
    fmi2ValueReference vu, vx;
    fmi3ValueReference vr3[3];
    fmi2Real u = 1.0, x = 0.0;
    fmi3Float64 in[2] = {0.1, 0.0}, out = 0.0;
    fmi2Component p;
    fmi3Instance c;
    if (argc != 8) return 2;
    vu = (fmi2ValueReference)atoi(argv[2]);
    vx = (fmi2ValueReference)atoi(argv[3]);
    vr3[0] = (fmi3ValueReference)atoi(argv[5]);
    vr3[1] = (fmi3ValueReference)atoi(argv[6]);
    vr3[2] = (fmi3ValueReference)atoi(argv[7]);
    p = EHA_fmi2Instantiate("plant", fmi2CoSimulation, argv[1], "", &cb, fmi2False, fmi2False);
    c = CTRL_fmi3InstantiateCoSimulation("ctrl", argv[4], "", fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                                         NULL, log_fmi3, NULL);
    if (!p || !c) return 1;
    OK(EHA_fmi2SetupExperiment(p, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    OK(EHA_fmi2EnterInitializationMode(p));
    OK(EHA_fmi2SetReal(p, &vu, 1, &u));
    OK(EHA_fmi2ExitInitializationMode(p));
    for (int i = 0; i < 1000; i++) OK(EHA_fmi2DoStep(p, i * 1e-3, 1e-3, fmi2True));
    OK(EHA_fmi2GetReal(p, &vx, 1, &x));
    OK(CTRL_fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    OK(CTRL_fmi3ExitInitializationMode(c));
    OK(CTRL_fmi3SetFloat64(c, vr3, 2, in, 2));
    {
        fmi3Boolean ev, term, early;
        fmi3Float64 last;
        OK(CTRL_fmi3DoStep(c, 0.0, 1e-3, fmi3True, &ev, &term, &early, &last));
    }
    OK(CTRL_fmi3GetFloat64(c, &vr3[2], 1, &out, 1));
    printf("x_p %.17g\nu %.17g\n", x, out);
    EHA_fmi2Terminate(p);
    EHA_fmi2FreeInstance(p);
    CTRL_fmi3Terminate(c);
    CTRL_fmi3FreeInstance(c);
    return 0;
}
