/* tmr-fmi2's shim: the library an FMI host loads (binaries/linux64/<modelIdentifier>.so).
 * tmr-fmi3's shim (tmr_fmi3_shim.c, an FMI 3.0 FMU's binaries/x86_64-linux/<id>.so) is this
 * file with TMR_SHIM_FMI3 defined: the same start-up, other exports.
 *
 * It refers to no Python symbol, so every host can load it, whatever it has loaded before.  At
 * the first fmi2Instantiate it
 *
 * 0. checks that the FMU's code files are whole (tmr_selfcheck.c): the SHA-256 of each against
 *    the record its build wrote, so that a truncated library fails instantiation in one log
 *    line instead of crashing the host;
 * 1. finds the CPython of the process: the host's own (a Python host such as fmpy, or a C host
 *    that loaded libpython), found as global symbols or as a loaded libpython3.*.so; it never
 *    loads a second libpython into a process that has one;
 * 2. in a process without Python, finds one and starts it: $TMR_FMI2_PYTHON if set (a
 *    libpython, a python3.X executable or an installation folder; nothing else is then tried),
 *    else the libpython the FMU was built with (tmr_fmi2_python.txt beside this library), else
 *    python3.13 ... python3.10 and python3 on PATH, else libpython3.13 ... 3.10 as the dynamic
 *    linker finds them.  The interpreter gets its home from where its standard library lies
 *    relative to the library (checked before starting: a wrong home would abort the host), no
 *    signal handlers, and lives until the process ends.  Starting is serialized across every
 *    tmr-fmi2 library of the process (different FMUs carry different copies of this file) by a
 *    lock whose name includes the process id: an abstract Unix socket, which the kernel frees
 *    when it is closed or the process dies;
 * 3. loads the core (tmr_fmi2_core.so beside this library, built on CPython's stable ABI for
 *    3.10 and later), whose undefined Python symbols the interpreter of steps 1-2 resolves, and
 *    forwards every FMI call to it.
 *
 * When no usable Python is found, fmi2Instantiate sends one line to the host's logger (what
 * this FMU runs on, what was tried, how to point it at a Python) and returns NULL. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>

#include "tmr_core_api.h"
#include "tmr_text.h"

#define MIN_MINOR 10    /* the stable ABI the core is built on: CPython 3.10 */
#define TESTED_MINOR 13 /* the newest minor version the FMUs are tested with */
#define OVERRIDE "TMR_FMI2_PYTHON"
#define RECORD_FILE "tmr_fmi2_python.txt"

static const TmrCore *g_core;
static void *g_core_handle;
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;

/* ------------------------------------------------------------------ text */
typedef struct {
    char *s;
    size_t n, cap;
} Text;

static void text_add(Text *t, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static void text_add(Text *t, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(NULL, 0, fmt, ap);
    va_end(ap);
    if (k < 0)
        return;
    if (t->n + (size_t)k + 1 > t->cap) {
        size_t cap = (t->n + (size_t)k + 1) * 2;
        char *s = realloc(t->s, cap);
        if (!s)
            return;
        t->s = s;
        t->cap = cap;
    }
    va_start(ap, fmt);
    vsnprintf(t->s + t->n, t->cap - t->n, fmt, ap);
    va_end(ap);
    t->n += (size_t)k;
}

/* One message to the host's logger; the message is a printf format, so '%' is doubled. */
#ifndef TMR_SHIM_FMI3
static void host_log(const fmi2CallbackFunctions *f, fmi2String name, const char *text)
{
    char *buf = f && f->logger && text ? tmr_printf_safe(text) : NULL;
    if (!buf)
        return;
    f->logger(f->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", buf);
    free(buf);
}
#endif

/* ------------------------------------------------------------------ files */
/* snprintf that says whether all of it fitted (a path that does not fit is not tried). */
static int put(char *out, size_t size, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

static int put(char *out, size_t size, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(out, size, fmt, ap);
    va_end(ap);
    return k >= 0 && (size_t)k < size;
}

static int is_file(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* The folder of this library (no trailing slash), or "" if it cannot be told. */
static void own_dir(char *out, size_t size)
{
    Dl_info info;
    out[0] = '\0';
    if (dladdr((void *)own_dir, &info) && info.dli_fname) {
        put(out, size, "%s", info.dli_fname);
        char *slash = strrchr(out, '/');
        if (slash)
            *slash = '\0';
        else
            out[0] = '\0';
    }
}

/* The minor version in a name like libpython3.12.so.1.0 or python3.12, or -1. */
static int minor_of(const char *name)
{
    const char *base = strrchr(name, '/');
    base = base ? base + 1 : name;
    const char *p = strstr(base, "python3.");
    if (!p)
        return -1;
    p += strlen("python3.");
    char *end;
    long minor = strtol(p, &end, 10);
    return end == p ? -1 : (int)minor;
}

/* The installation folder of a libpython of version 3.<minor>: the first folder above the
 * library that holds lib/python3.<minor>/encodings/ (what starting the interpreter needs). */
static int home_of(const char *library, int minor, char *home, size_t size)
{
    char dir[PATH_MAX];
    if (!realpath(library, dir))
        return 0;
    for (int up = 0; up < 4; up++) {
        char *slash = strrchr(dir, '/');
        if (!slash)
            return 0;
        *slash = '\0';
        char probe[PATH_MAX + 64];
        put(probe, sizeof probe, "%s/lib/python3.%d/encodings/__init__.py",
                 *dir ? dir : "", minor);
        if (is_file(probe)) {
            put(home, size, "%s", *dir ? dir : "/");
            return 1;
        }
    }
    return 0;
}

#include "tmr_fmi2_python.c" /* finding and starting the Python (steps 1-2 above) */

/* ------------------------------------------------------------------ the core */
#include "tmr_selfcheck.c"

static int ensure_core(Text *msg)
{
    static int files_whole; /* the FMU's code checked whole, once */
    if (g_core)
        return 1;
    char dir[PATH_MAX], path[PATH_MAX + 32];
    own_dir(dir, sizeof dir);
    if (!files_whole && !(files_whole = own_files_whole(dir, msg)))
        return 0; /* before anything of the FMU's is loaded, and before Python starts */
    if (!ensure_python(msg))
        return 0;
    put(path, sizeof path, "%s/" TMR_CORE_FILE, dir);
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        const char *e = dlerror();
        text_add(msg, "cannot load tmr-fmi2's core: %s", e ? e : path);
        return 0;
    }
    tmr_core_entry_fn entry;
    *(void **)&entry = dlsym(h, TMR_CORE_ENTRY);
    const TmrCore *core = entry ? entry() : NULL;
    if (!core || core->abi != TMR_CORE_ABI) {
        text_add(msg, "%s is not the core this shim was built with (interface %d, wanted %d)",
                 path, core ? core->abi : -1, TMR_CORE_ABI);
        dlclose(h);
        return 0;
    }
    g_core_handle = h;
    g_core = core;
    return 1;
}

__attribute__((destructor)) static void unload_core(void)
{
    if (g_core_handle)
        dlclose(g_core_handle);
}

/* ------------------------------------------------------------------ FMI */
/* tmr_fmi3_shim.c includes this file for all of the above and exports FMI 3.0's functions */
#ifndef TMR_SHIM_FMI3
FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return TMR_FMI2_TYPES_PLATFORM; }

FMI2_EXPORT const char *fmi2GetVersion(void) { return TMR_FMI2_VERSION; }

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Text msg = {0};
    pthread_mutex_lock(&g_lock);
    int ok = ensure_core(&msg);
    pthread_mutex_unlock(&g_lock);
    if (!ok) {
        Text line = {0};
        text_add(&line, "fmi2Instantiate: %s", msg.s ? msg.s : "tmr-fmi2 cannot start");
        host_log(functions, instanceName, line.s);
        free(line.s);
        free(msg.s);
        return NULL;
    }
    free(msg.s);
    return g_core->Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions,
                               visible, loggingOn);
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (c && g_core)
        g_core->FreeInstance(c);
}

#define TMR_FORWARD(name, ret, params, args)                                                \
    FMI2_EXPORT ret fmi2##name params { return c && g_core ? g_core->name args : fmi2Error; }
TMR_FORWARDED(TMR_FORWARD)
#undef TMR_FORWARD
#endif /* TMR_SHIM_FMI3 */
