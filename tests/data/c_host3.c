/* A small FMI 3.0 host for tmr-fmi3's tests (run under AddressSanitizer and UBSan by
 * tests/test_fmi3.py): one FMU, from its unzipped folder.
 *
 *   c_host3 DIR IDENTIFIER TOKEN OUT_VR IN_VR...
 *
 * instantiates it with an intermediateUpdate callback that answers the inputs IN_VR... (each
 * on the line 1 + 100 t', counted), steps 1 s at 1 ms, prints OUT_VR's value and the number of
 * intermediate updates answered; then: an FMU state got, set and freed, a Float32 get and a
 * Float64 set whose nValues differs from nValueReferences (both refused), fmi3Terminate,
 * fmi3Reset and fmi3FreeInstance; an instantiation with eventModeUsed (refused). It
 * prints "ok" and the refusals' statuses at the end. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3_abi.h"

typedef fmi3Instance (*Instantiate)(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean,
                                    fmi3Boolean, fmi3Boolean, const fmi3ValueReference[], size_t,
                                    fmi3InstanceEnvironment, fmi3LogMessageCallback,
                                    fmi3IntermediateUpdateCallback);
typedef fmi3Status (*EnterInit)(fmi3Instance, fmi3Boolean, fmi3Float64, fmi3Float64, fmi3Boolean,
                                fmi3Float64);
typedef fmi3Status (*NoArgs)(fmi3Instance);
typedef fmi3Status (*SetF64)(fmi3Instance, const fmi3ValueReference[], size_t,
                             const fmi3Float64[], size_t);
typedef fmi3Status (*GetF64)(fmi3Instance, const fmi3ValueReference[], size_t, fmi3Float64[],
                             size_t);
typedef fmi3Status (*GetF32)(fmi3Instance, const fmi3ValueReference[], size_t, fmi3Float32[],
                             size_t);
typedef fmi3Status (*DoStep)(fmi3Instance, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Boolean *,
                             fmi3Boolean *, fmi3Boolean *, fmi3Float64 *);
typedef fmi3Status (*GetState)(fmi3Instance, fmi3FMUState *);
typedef fmi3Status (*SetState)(fmi3Instance, fmi3FMUState);
typedef void (*FreeInstance)(fmi3Instance);

typedef struct {
    fmi3Instance instance;
    SetF64 set;
    fmi3ValueReference in[16];
    size_t n_in;
    long answered;
} Env;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category ? category : "", message);
}

static void intermediate(fmi3InstanceEnvironment e, fmi3Float64 t, fmi3Boolean set_requested,
                         fmi3Boolean get_allowed, fmi3Boolean finished, fmi3Boolean early_ok,
                         fmi3Boolean *early, fmi3Float64 *early_t)
{
    (void)get_allowed, (void)finished, (void)early_ok, (void)early_t;
    Env *env = e;
    *early = fmi3False;
    if (!set_requested)
        return;
    fmi3Float64 v[16];
    for (size_t i = 0; i < env->n_in; i++)
        v[i] = 1.0 + 100.0 * t;
    if (env->set(env->instance, env->in, env->n_in, v, env->n_in) == fmi3OK)
        env->answered++;
}

static void *fn(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing %s\n", name);
        exit(3);
    }
    return f;
}

int main(int argc, char **argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: see the top of c_host3.c\n");
        return 2;
    }
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "%s/resources/", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 3;
    }
    Instantiate inst = (Instantiate)fn(lib, "fmi3InstantiateCoSimulation");
    EnterInit enter = (EnterInit)fn(lib, "fmi3EnterInitializationMode");
    NoArgs exit_init = (NoArgs)fn(lib, "fmi3ExitInitializationMode");
    NoArgs terminate = (NoArgs)fn(lib, "fmi3Terminate");
    NoArgs reset = (NoArgs)fn(lib, "fmi3Reset");
    GetF64 get = (GetF64)fn(lib, "fmi3GetFloat64");
    GetF32 get32 = (GetF32)fn(lib, "fmi3GetFloat32");
    DoStep step = (DoStep)fn(lib, "fmi3DoStep");
    GetState get_state = (GetState)fn(lib, "fmi3GetFMUState");
    SetState set_state = (SetState)fn(lib, "fmi3SetFMUState");
    GetState free_state = (GetState)fn(lib, "fmi3FreeFMUState");
    FreeInstance free_inst = (FreeInstance)fn(lib, "fmi3FreeInstance");
    Env env = {0};
    env.set = (SetF64)fn(lib, "fmi3SetFloat64");
    fmi3ValueReference out = (fmi3ValueReference)atol(argv[4]);
    for (int i = 5; i < argc && env.n_in < 16; i++)
        env.in[env.n_in++] = (fmi3ValueReference)atol(argv[i]);
    env.instance = inst("host3", argv[3], resources, fmi3False, fmi3True, fmi3False, fmi3False,
                        env.in, env.n_in, &env, logger, intermediate);
    if (!env.instance)
        return 4;
    if (enter(env.instance, fmi3False, 0.0, 0.0, fmi3True, 1.0) > fmi3Warning ||
        exit_init(env.instance) > fmi3Warning)
        return 5;
    fmi3Boolean event, stop, early;
    fmi3Float64 last = 0.0, value = 0.0, h = 1e-3;
    for (int k = 0; k < 1000; k++) {
        fmi3Float64 u[16];
        for (size_t i = 0; i < env.n_in; i++)
            u[i] = 1.0 + 100.0 * (k * h);
        if (env.set(env.instance, env.in, env.n_in, u, env.n_in) > fmi3Warning ||
            step(env.instance, k * h, h, fmi3True, &event, &stop, &early, &last) > fmi3Warning)
            return 6;
    }
    if (get(env.instance, &out, 1, &value, 1) > fmi3Warning)
        return 7;
    printf("%.17g %ld %.17g\n", value, env.answered, last);
    fmi3FMUState state = NULL;
    int st = get_state(env.instance, &state) == fmi3OK && set_state(env.instance, state) == fmi3OK
             && free_state(env.instance, &state) == fmi3OK && state == NULL;
    fmi3Float32 f32;
    int r32 = get32(env.instance, &out, 1, &f32, 1);
    fmi3Float64 two[2] = {0.0, 0.0};
    int rvals = env.set(env.instance, env.in, 1, two, 2);
    int rterm = terminate(env.instance);
    int rreset = reset(env.instance);
    free_inst(env.instance);
    fmi3Instance again = inst("host3b", argv[3], resources, fmi3False, fmi3True, fmi3True,
                              fmi3False, NULL, 0, NULL, logger, NULL);
    printf("ok state %d float32 %d nvalues %d reset %d terminate %d event-mode %s\n", st, r32,
           rvals, rreset, rterm, again ? "instantiated" : "refused");
    return 0;
}
