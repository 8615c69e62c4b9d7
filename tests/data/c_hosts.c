/* FMI 2.0 Co-Simulation hosts in C for the tests (not part of the product).  They load an
 * extracted FMU's binary the way C hosts do (dlopen, RTLD_LOCAL) and do one thing each:
 *
 *   run DIR MODEL VR STEPS           step 0.01 s STEPS times, print output VR (%.17g), and on
 *                                    stderr each loaded libpython ("libpython PATH")
 *   threads DIR MODEL [DIR MODEL...] one thread per FMU, all instantiating at the same moment,
 *                                    then 100 steps each; prints "ok N"
 *   states DIR MODEL DIR2 MODEL2     a freed FMU state and another FMU's state given back
 *   nvr DIR MODEL                    fmi2SetReal/GetReal with an nvr whose byte size overflows
 *   omsim VR DIR MODEL [DIR MODEL...]  what OMSimulator does when the first FMU's parameter VR
 *                                    (set to -1) is refused at fmi2ExitInitializationMode:
 *                                    terminate the others in Initialization Mode, free all
 *   threadstorm DIR MODEL N          N short-lived threads, one fmi2GetReal each; prints the
 *                                    resident memory (kB) after N/10 and after N threads
 *   reload DIR MODEL N               N cycles of dlopen, instantiate, step, free, dlclose;
 *                                    prints the resident memory after N/10 and after N cycles
 *   gil DIR MODEL VR                 a refused parameter VR = -1: is the logger ever called
 *                                    with the GIL held?  prints "held H messages M"
 *   fixed DIR MODEL VR               fmi2SetReal of parameter VR after initialization; prints
 *                                    the status and the value read back
 *   bigstep DIR MODEL H              one fmi2DoStep of H seconds; prints its status
 *   pairs RDIR ODIR OBS STEPS THREADS VR*11   two robot + observer pairs stepped in one thread
 *                                    or two (cmd_pairs); prints the time and the end values
 *
 * Every message of the FMU goes to stderr as "[instance status] message".  Exit status 0 when
 * the host did what it set out to do (the checks are the tests'). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef void *fmi2Component;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void *stepFinished;
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    void *lib;
    fmi2Component (*Instantiate)(const char *, int, const char *, const char *,
                                 const fmi2CallbackFunctions *, int, int);
    int (*SetupExperiment)(fmi2Component, int, double, double, int, double);
    int (*EnterInitializationMode)(fmi2Component);
    int (*ExitInitializationMode)(fmi2Component);
    int (*Terminate)(fmi2Component);
    int (*DoStep)(fmi2Component, double, double, int);
    int (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, double *);
    int (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
    int (*GetFMUstate)(fmi2Component, fmi2FMUstate *);
    int (*SetFMUstate)(fmi2Component, fmi2FMUstate);
    int (*FreeFMUstate)(fmi2Component, fmi2FMUstate *);
    void (*FreeInstance)(fmi2Component);
    char uri[4200];
} Fmu;

static int (*gil_check)(void); /* PyGILState_Check, once Python is in the process */
static volatile int g_held, g_messages;

static void logger(void *env, const char *name, int status, const char *cat, const char *msg,
                   ...)
{
    (void)env;
    (void)cat;
    if (!gil_check)
        *(void **)&gil_check = dlsym(RTLD_DEFAULT, "PyGILState_Check");
    if (gil_check && gil_check())
        g_held++;
    g_messages++;
    char text[65536];
    va_list ap;
    va_start(ap, msg);
    vsnprintf(text, sizeof text, msg, ap);
    va_end(ap);
    fprintf(stderr, "[%s %d] %s\n", name, status, text);
}

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};

#define SYM(f, name)                                                                           \
    do {                                                                                       \
        *(void **)&f->name = dlsym(f->lib, "fmi2" #name);                                     \
        if (!f->name) {                                                                        \
            fprintf(stderr, "missing fmi2%s\n", #name);                                        \
            exit(2);                                                                           \
        }                                                                                      \
    } while (0)

static void load(Fmu *f, const char *dir, const char *model)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        exit(3);
    }
    SYM(f, Instantiate);
    SYM(f, SetupExperiment);
    SYM(f, EnterInitializationMode);
    SYM(f, ExitInitializationMode);
    SYM(f, Terminate);
    SYM(f, DoStep);
    SYM(f, GetReal);
    SYM(f, SetReal);
    SYM(f, GetFMUstate);
    SYM(f, SetFMUstate);
    SYM(f, FreeFMUstate);
    SYM(f, FreeInstance);
    snprintf(f->uri, sizeof f->uri, "file://%s/resources", dir);
}

static fmi2Component start(Fmu *f, const char *name)
{
    fmi2Component c = f->Instantiate(name, 1, "", f->uri, &CALLBACKS, 0, 0);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        exit(4);
    }
    return c;
}

static void init(Fmu *f, fmi2Component c)
{
    if (f->SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) > 1 || f->EnterInitializationMode(c) > 1 ||
        f->ExitInitializationMode(c) > 1) {
        fprintf(stderr, "initialization failed\n");
        exit(5);
    }
}

static long rss_kb(void)
{
    long pages = 0, resident = 0;
    FILE *fp = fopen("/proc/self/statm", "r");
    if (fp) {
        if (fscanf(fp, "%ld %ld", &pages, &resident) != 2)
            resident = 0;
        fclose(fp);
    }
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static int print_libpython(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size;
    (void)data;
    if (info->dlpi_name && strstr(info->dlpi_name, "libpython"))
        fprintf(stderr, "libpython %s\n", info->dlpi_name);
    return 0;
}

/* ------------------------------------------------------------------ run */
static int cmd_run(char **a)
{
    Fmu f;
    load(&f, a[0], a[1]);
    fmi2Component c = start(&f, "c_host");
    init(&f, c);
    fmi2ValueReference vr = (fmi2ValueReference)atoi(a[2]);
    int n = atoi(a[3]);
    double h = 0.01, value = 0.0;
    for (int k = 0; k < n; k++)
        if (f.DoStep(c, k * h, h, 1) > 1) {
            fprintf(stderr, "doStep failed\n");
            return 6;
        }
    if (f.GetReal(c, &vr, 1, &value) > 1)
        return 7;
    printf("%.17g\n", value);
    f.FreeInstance(c);
    dl_iterate_phdr(print_libpython, NULL);
    return 0;
}

/* ------------------------------------------------------------------ threads */
typedef struct {
    Fmu fmu;
    pthread_barrier_t *barrier;
    int ok;
} Job;

static void *job(void *p)
{
    Job *j = p;
    pthread_barrier_wait(j->barrier);
    fmi2Component c = j->fmu.Instantiate("thread", 1, "", j->fmu.uri, &CALLBACKS, 0, 0);
    if (!c)
        return NULL;
    int ok = j->fmu.SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) <= 1 &&
             j->fmu.EnterInitializationMode(c) <= 1 && j->fmu.ExitInitializationMode(c) <= 1;
    for (int k = 0; ok && k < 100; k++)
        ok = j->fmu.DoStep(c, k * 1e-3, 1e-3, 1) <= 1;
    j->fmu.FreeInstance(c);
    j->ok = ok;
    return NULL;
}

static int cmd_threads(int argc, char **a)
{
    int n = argc / 2;
    Job *jobs = calloc((size_t)n, sizeof *jobs);
    pthread_t *threads = calloc((size_t)n, sizeof *threads);
    pthread_barrier_t barrier;
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (int i = 0; i < n; i++) {
        load(&jobs[i].fmu, a[2 * i], a[2 * i + 1]);
        jobs[i].barrier = &barrier;
    }
    for (int i = 0; i < n; i++)
        pthread_create(&threads[i], NULL, job, &jobs[i]);
    int ok = 0;
    for (int i = 0; i < n; i++) {
        pthread_join(threads[i], NULL);
        ok += jobs[i].ok;
    }
    printf("ok %d of %d\n", ok, n);
    return 0;
}

/* ------------------------------------------------------------------ pairs */
/* Two robot + observer pairs, coupled as the paper's loop couples them (the robot's pose into
 * the observer, constant torques into both), each stepped STEPS times of 0.1 ms: both in one
 * thread one after the other, or each in a thread of its own (THREADS = 1 or 2).  Prints
 * "seconds S x X0 X1 v V0 V1" (the stepping's wall time; each pair's final robot x and
 * observer v_hat, %.17g). */
typedef struct {
    Fmu *robot, *obs;
    fmi2Component r, o;
    const fmi2ValueReference *vr; /* r_tau_l r_tau_r r_x r_y r_theta o_x o_y o_theta o_tau_l
                                     o_tau_r o_v_hat */
    long steps;
    double torque, x, v_hat;
    int ok;
} __attribute__((aligned(128))) Pair;

static void *run_pair(void *p)
{
    Pair *q = p;
    const fmi2ValueReference *vr = q->vr;
    /* everything the loop writes is on this thread's stack: the pairs share no cache line */
    double tau[2] = {q->torque, 0.8 * q->torque}, pose[3] = {0}, in[5], out = 0.0;
    Fmu *robot = q->robot, *obs = q->obs;
    fmi2Component r = q->r, o = q->o;
    long steps = q->steps;
    int ok = robot->SetReal(r, vr, 2, tau) <= 1;
    for (long k = 0; ok && k < steps; k++) {
        double t = k * 1e-4;
        ok = robot->DoStep(r, t, 1e-4, 1) <= 1 && robot->GetReal(r, vr + 2, 3, pose) <= 1;
        memcpy(in, pose, sizeof pose);
        in[3] = tau[0];
        in[4] = tau[1];
        ok = ok && obs->SetReal(o, vr + 5, 5, in) <= 1 && obs->DoStep(o, t, 1e-4, 1) <= 1 &&
             obs->GetReal(o, vr + 10, 1, &out) <= 1;
    }
    q->ok = ok;
    q->x = pose[0];
    q->v_hat = out;
    return NULL;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmd_pairs(char **a)
{
    static Fmu robot, obs;
    load(&robot, a[0], "TrackedRobot");
    load(&obs, a[1], a[2]);
    long steps = atol(a[3]);
    int threads = atoi(a[4]);
    fmi2ValueReference vr[11];
    for (int i = 0; i < 11; i++)
        vr[i] = (fmi2ValueReference)atol(a[5 + i]);
    Pair pairs[2];
    for (int i = 0; i < 2; i++) {
        Pair *q = &pairs[i];
        memset(q, 0, sizeof *q);
        q->robot = &robot;
        q->obs = &obs;
        q->vr = vr;
        q->steps = steps;
        q->torque = 3.0 + i;
        q->r = start(&robot, i ? "robot1" : "robot0");
        q->o = start(&obs, i ? "observer1" : "observer0");
        init(&robot, q->r);
        init(&obs, q->o);
    }
    double t0 = now_s();
    if (threads == 2) {
        pthread_t th[2];
        for (int i = 0; i < 2; i++)
            pthread_create(&th[i], NULL, run_pair, &pairs[i]);
        for (int i = 0; i < 2; i++)
            pthread_join(th[i], NULL);
    } else {
        run_pair(&pairs[0]);
        run_pair(&pairs[1]);
    }
    double seconds = now_s() - t0;
    if (!pairs[0].ok || !pairs[1].ok) {
        fprintf(stderr, "a step failed\n");
        return 6;
    }
    printf("seconds %.6f x %.17g %.17g v %.17g %.17g\n", seconds, pairs[0].x, pairs[1].x,
           pairs[0].v_hat, pairs[1].v_hat);
    for (int i = 0; i < 2; i++) {
        robot.FreeInstance(pairs[i].r);
        obs.FreeInstance(pairs[i].o);
    }
    return 0;
}

/* ------------------------------------------------------------------ states */
static int cmd_states(char **a)
{
    Fmu f, g;
    load(&f, a[0], a[1]);
    load(&g, a[2], a[3]);
    fmi2Component c = start(&f, "first"), d = start(&g, "second");
    init(&f, c);
    init(&g, d);
    fmi2FMUstate s = NULL, other = NULL;
    int got = f.GetFMUstate(c, &s);
    fmi2FMUstate freed = s;
    int freed_status = f.FreeFMUstate(c, &s);
    int set_freed = f.SetFMUstate(c, freed);
    int got_other = g.GetFMUstate(d, &other);
    int set_other = f.SetFMUstate(c, other);
    int step = f.DoStep(c, 0.0, 0.01, 1);
    g.FreeFMUstate(d, &other);
    printf("get %d free %d set-freed %d get-other %d set-other %d step %d\n", got, freed_status,
           set_freed, got_other, set_other, step);
    f.FreeInstance(c);
    g.FreeInstance(d);
    return 0;
}

/* ------------------------------------------------------------------ nvr */
static int cmd_nvr(char **a)
{
    Fmu f;
    load(&f, a[0], a[1]);
    fmi2Component c = start(&f, "nvr");
    init(&f, c);
    fmi2ValueReference vr[4] = {0, 1, 2, 3};
    double v[4] = {0};
    size_t huge = SIZE_MAX / sizeof(fmi2ValueReference) + 2;
    int set = f.SetReal(c, vr, huge, v);
    int get = f.GetReal(c, vr, huge, v);
    int step = f.DoStep(c, 0.0, 0.01, 1);
    printf("set %d get %d step %d\n", set, get, step);
    f.FreeInstance(c);
    return 0;
}

/* ------------------------------------------------------------------ omsim */
static int cmd_omsim(int argc, char **a)
{
    fmi2ValueReference vr = (fmi2ValueReference)atoi(a[0]);
    int n = (argc - 1) / 2;
    Fmu *f = calloc((size_t)n, sizeof *f);
    fmi2Component *c = calloc((size_t)n, sizeof *c);
    for (int i = 0; i < n; i++) {
        load(&f[i], a[1 + 2 * i], a[2 + 2 * i]);
        char name[32];
        snprintf(name, sizeof name, "fmu%d", i);
        c[i] = start(&f[i], name);
    }
    double bad = -1.0;
    f[0].SetReal(c[0], &vr, 1, &bad);
    for (int i = 0; i < n; i++) {
        f[i].SetupExperiment(c[i], 0, 0.0, 0.0, 0, 0.0);
        f[i].EnterInitializationMode(c[i]);
    }
    int exit0 = f[0].ExitInitializationMode(c[0]);
    int terminated = 0;
    for (int i = 0; i < n; i++) /* the others are still in Initialization Mode */
        terminated += f[i].Terminate(c[i]) <= 1;
    for (int i = 0; i < n; i++)
        f[i].FreeInstance(c[i]);
    printf("exit %d terminated %d of %d\n", exit0, terminated, n);
    return 0;
}

/* ------------------------------------------------------------------ threadstorm */
typedef struct {
    Fmu *fmu;
    fmi2Component c;
} Call;

static void *one_call(void *p)
{
    Call *call = p;
    fmi2ValueReference vr = 0;
    double v;
    call->fmu->GetReal(call->c, &vr, 1, &v);
    return NULL;
}

static int cmd_threadstorm(char **a)
{
    Fmu f;
    load(&f, a[0], a[1]);
    fmi2Component c = start(&f, "storm");
    init(&f, c);
    int n = atoi(a[2]);
    long before = 0;
    Call call = {&f, c};
    for (int i = 0; i < n; i++) {
        pthread_t t;
        pthread_create(&t, NULL, one_call, &call);
        pthread_join(t, NULL);
        if (i + 1 == n / 10)
            before = rss_kb();
    }
    printf("%ld %ld\n", before, rss_kb());
    f.FreeInstance(c);
    return 0;
}

/* ------------------------------------------------------------------ reload */
static int cmd_reload(char **a)
{
    int n = atoi(a[2]);
    long before = 0;
    for (int i = 0; i < n; i++) {
        Fmu f;
        load(&f, a[0], a[1]);
        fmi2Component c = start(&f, "reload");
        init(&f, c);
        f.DoStep(c, 0.0, 0.01, 1);
        f.FreeInstance(c);
        dlclose(f.lib);
        if (i + 1 == n / 10)
            before = rss_kb();
    }
    printf("%ld %ld\n", before, rss_kb());
    return 0;
}

/* ------------------------------------------------------------------ gil, fixed, bigstep */
static int cmd_gil(char **a)
{
    Fmu f;
    load(&f, a[0], a[1]);
    fmi2Component c = start(&f, "gil");
    fmi2ValueReference vr = (fmi2ValueReference)atoi(a[2]);
    double bad = -1.0;
    f.SetReal(c, &vr, 1, &bad);
    f.SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
    f.EnterInitializationMode(c);
    int status = f.ExitInitializationMode(c);
    f.FreeInstance(c);
    printf("exit %d held %d messages %d\n", status, g_held, g_messages);
    return 0;
}

static int cmd_fixed(char **a)
{
    Fmu f;
    load(&f, a[0], a[1]);
    fmi2Component c = start(&f, "fixed");
    init(&f, c);
    fmi2ValueReference vr = (fmi2ValueReference)atoi(a[2]);
    double v = -5.0, back = 0.0;
    int set = f.SetReal(c, &vr, 1, &v);
    int get = f.GetReal(c, &vr, 1, &back);
    int step = f.DoStep(c, 0.0, 0.01, 1);
    printf("set %d get %d value %.17g step %d\n", set, get, back, step);
    f.FreeInstance(c);
    return 0;
}

static int cmd_bigstep(char **a)
{
    Fmu f;
    load(&f, a[0], a[1]);
    fmi2Component c = start(&f, "bigstep");
    init(&f, c);
    int status = f.DoStep(c, 0.0, atof(a[2]), 1);
    printf("step %d\n", status);
    f.FreeInstance(c);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 2)
        return 2;
    const char *cmd = argv[1];
    char **a = argv + 2;
    int n = argc - 2;
    if (!strcmp(cmd, "run") && n == 4)
        return cmd_run(a);
    if (!strcmp(cmd, "threads") && n >= 2 && n % 2 == 0)
        return cmd_threads(n, a);
    if (!strcmp(cmd, "pairs") && n == 16)
        return cmd_pairs(a);
    if (!strcmp(cmd, "states") && n == 4)
        return cmd_states(a);
    if (!strcmp(cmd, "nvr") && n == 2)
        return cmd_nvr(a);
    if (!strcmp(cmd, "omsim") && n >= 3 && n % 2 == 1)
        return cmd_omsim(n, a);
    if (!strcmp(cmd, "threadstorm") && n == 3)
        return cmd_threadstorm(a);
    if (!strcmp(cmd, "reload") && n == 3)
        return cmd_reload(a);
    if (!strcmp(cmd, "gil") && n == 3)
        return cmd_gil(a);
    if (!strcmp(cmd, "fixed") && n == 3)
        return cmd_fixed(a);
    if (!strcmp(cmd, "bigstep") && n == 3)
        return cmd_bigstep(a);
    fprintf(stderr, "usage: see the top of c_hosts.c\n");
    return 2;
}
