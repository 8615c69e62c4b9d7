/* A minimal FMI 2.0 Co-Simulation host in C (tests only): loads an extracted FMU's binary,
 * steps it and prints one output.  Usage: c_host UNZIPPED_DIR MODEL_IDENTIFIER VR STEPS */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void *stepFinished;
    void *componentEnvironment;
} fmi2CallbackFunctions;

static void logger(void *env, const char *name, int status, const char *cat, const char *msg, ...)
{
    (void)env; (void)cat;
    fprintf(stderr, "[%s %d] %s\n", name, status, msg);
}

#define LOAD(name) name##_t name = (name##_t)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

typedef fmi2Component (*fmi2Instantiate_t)(const char *, int, const char *, const char *,
                                           const fmi2CallbackFunctions *, int, int);
typedef int (*fmi2SetupExperiment_t)(fmi2Component, int, double, double, int, double);
typedef int (*fmi2EnterInitializationMode_t)(fmi2Component);
typedef int (*fmi2ExitInitializationMode_t)(fmi2Component);
typedef int (*fmi2DoStep_t)(fmi2Component, double, double, int);
typedef int (*fmi2GetReal_t)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef void (*fmi2FreeInstance_t)(fmi2Component);

int main(int argc, char **argv)
{
    if (argc != 5) { fprintf(stderr, "usage: c_host DIR MODEL VR STEPS\n"); return 2; }
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2FreeInstance)
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", 1, "", uri, &cb, 0, 0);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    if (fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) > 1 || fmi2EnterInitializationMode(c) > 1
        || fmi2ExitInitializationMode(c) > 1) { fprintf(stderr, "init failed\n"); return 5; }
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[3]);
    int n = atoi(argv[4]);
    double h = 0.01, value = 0.0;
    for (int k = 0; k < n; k++)
        if (fmi2DoStep(c, k * h, h, 1) > 1) { fprintf(stderr, "doStep failed\n"); return 6; }
    if (fmi2GetReal(c, &vr, 1, &value) > 1) { fprintf(stderr, "getReal failed\n"); return 7; }
    printf("%.17g\n", value);
    fmi2FreeInstance(c);
    return 0;
}
