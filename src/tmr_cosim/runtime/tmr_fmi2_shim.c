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

/* ------------------------------------------------------------------ Python in the process */
typedef struct {
    int (*IsInitialized)(void);
    const char *(*GetVersion)(void);
} PyProbe;

static int probe(void *handle, PyProbe *p)
{
    *(void **)&p->IsInitialized = dlsym(handle, "Py_IsInitialized");
    *(void **)&p->GetVersion = dlsym(handle, "Py_GetVersion");
    return p->IsInitialized && p->GetVersion;
}

static int find_loaded(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size;
    const char *name = info->dlpi_name;
    const char *base = name ? strrchr(name, '/') : NULL;
    base = base ? base + 1 : name;
    if (base && !strncmp(base, "libpython3.", strlen("libpython3."))) {
        put(data, PATH_MAX, "%s", name);
        return 1;
    }
    return 0;
}

/* A CPython already in the process, its symbols made global (a libpython that a host loaded
 * with RTLD_LOCAL is promoted, so that the core can bind to it).  0 if there is none. */
static int python_in_process(PyProbe *p, char *library)
{
    library[0] = '\0';
    if (probe(RTLD_DEFAULT, p)) {
        Dl_info info;
        if (dladdr(*(void **)&p->IsInitialized, &info) && info.dli_fname)
            put(library, PATH_MAX, "%s", info.dli_fname);
        return 1;
    }
    char path[PATH_MAX] = "";
    dl_iterate_phdr(find_loaded, path);
    if (!*path)
        return 0;
    void *h = dlopen(path, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
    if (h && probe(h, p)) {
        put(library, PATH_MAX, "%s", path);
        return 1; /* h stays open: the library must stay for the core */
    }
    return 0;
}

static int version_of(const PyProbe *p, int *major, int *minor)
{
    *major = *minor = 0;
    return sscanf(p->GetVersion(), "%d.%d", major, minor) == 2;
}

/* ------------------------------------------------------------------ the process-wide lock */
/* Serializes starting Python across every tmr-fmi2 library in this process; see the top. */
static int process_lock(void)
{
    int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return -1; /* no sockets here: only this library's own lock holds */
    struct sockaddr_un addr;
    memset(&addr, 0, sizeof addr);
    addr.sun_family = AF_UNIX;
    int n = snprintf(addr.sun_path + 1, sizeof addr.sun_path - 1, "tmr-fmi2-start-%ld",
                     (long)getpid());
    socklen_t len = (socklen_t)(offsetof(struct sockaddr_un, sun_path) + 1 + (size_t)n);
    for (;;) {
        if (bind(fd, (struct sockaddr *)&addr, len) == 0)
            return fd;
        if (errno != EADDRINUSE) {
            close(fd);
            return -1;
        }
        struct timespec pause = {0, 1000000}; /* another library is starting Python */
        nanosleep(&pause, NULL);
    }
}

static void process_unlock(int fd)
{
    if (fd >= 0)
        close(fd);
}

/* ------------------------------------------------------------------ starting Python */
/* Loads the libpython `library` (global symbols) and starts it; 1 on success, else 0 with the
 * reason in `why`. */
static int start_library(const char *library, Text *why)
{
    int minor = minor_of(library);
    if (minor < MIN_MINOR) {
        text_add(why, "not a libpython3.X with X >= %d", MIN_MINOR);
        return 0;
    }
    if (strchr(library, '/') && !is_file(library)) {
        text_add(why, "no such file");
        return 0;
    }
    char home[PATH_MAX];
    void *h = dlopen(library, RTLD_NOW | RTLD_GLOBAL);
    if (!h) {
        const char *e = dlerror();
        text_add(why, "cannot be loaded: %s", e ? e : "unknown error");
        return 0;
    }
    PyProbe p;
    int major, actual;
    if (!probe(h, &p) || !version_of(&p, &major, &actual) || major != 3 || actual < MIN_MINOR) {
        text_add(why, "not a CPython 3.%d+ library", MIN_MINOR);
        dlclose(h);
        return 0;
    }
    Dl_info info;
    const char *real = dladdr(*(void **)&p.IsInitialized, &info) && info.dli_fname
                           ? info.dli_fname : library;
    if (!home_of(real, actual, home, sizeof home)) {
        text_add(why, "its standard library (lib/python3.%d/encodings) is not in a folder "
                 "above it", actual);
        dlclose(h);
        return 0;
    }
    void (*SetPythonHome)(const wchar_t *);
    void (*SetProgramName)(const wchar_t *);
    void (*InitializeEx)(int);
    void *(*SaveThread)(void);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    *(void **)&SetPythonHome = dlsym(h, "Py_SetPythonHome");
    *(void **)&SetProgramName = dlsym(h, "Py_SetProgramName");
    *(void **)&InitializeEx = dlsym(h, "Py_InitializeEx");
    *(void **)&SaveThread = dlsym(h, "PyEval_SaveThread");
    *(void **)&DecodeLocale = dlsym(h, "Py_DecodeLocale");
    if (!SetPythonHome || !InitializeEx || !SaveThread || !DecodeLocale) {
        text_add(why, "lacks Py_SetPythonHome, Py_InitializeEx, PyEval_SaveThread or "
                 "Py_DecodeLocale");
        dlclose(h);
        return 0;
    }
    /* kept for the life of the process, as Py_SetPythonHome requires */
    static wchar_t *home_w, *program_w;
    home_w = DecodeLocale(home, NULL);
    char program[PATH_MAX + 32];
    put(program, sizeof program, "%s/bin/python3.%d", home, actual);
    program_w = is_file(program) ? DecodeLocale(program, NULL) : NULL;
    if (!home_w) {
        text_add(why, "its home %s cannot be decoded", home);
        dlclose(h);
        return 0;
    }
    SetPythonHome(home_w);
    if (program_w && SetProgramName)
        SetProgramName(program_w);
    InitializeEx(0); /* 0: the host's signal handlers stay the host's */
    SaveThread();    /* this thread keeps its thread state; the GIL is free */
    return 1;         /* h stays open for the life of the process */
}

/* What $TMR_FMI2_PYTHON names, as a libpython: the file itself, or the libpython of an
 * installation folder or of a python3.X executable; "" where none is found. */
static void library_of(const char *given, char *out, size_t size)
{
    out[0] = '\0';
    if (minor_of(given) >= 0 && strstr(given, "libpython")) {
        put(out, size, "%s", given);
        return;
    }
    char real[PATH_MAX];
    if (!realpath(given, real))
        return;
    char prefix[PATH_MAX];
    put(prefix, sizeof prefix, "%s", real);
    int minor = -1;
    if (!is_dir(real)) { /* an executable: <prefix>/bin/python3.X */
        minor = minor_of(real);
        for (int up = 0; up < 2; up++) {
            char *slash = strrchr(prefix, '/');
            if (slash)
                *slash = '\0';
        }
    }
    for (int m = TESTED_MINOR + 5; m >= MIN_MINOR; m--) {
        if (minor >= 0 && m != minor)
            continue;
        char probe_path[PATH_MAX + 64];
        put(probe_path, sizeof probe_path, "%s/lib/libpython3.%d.so.1.0", prefix, m);
        if (is_file(probe_path)) {
            put(out, size, "%s", probe_path);
            return;
        }
        if (minor >= 0) { /* Debian-like: the library is where the dynamic linker looks */
            put(out, size, "libpython3.%d.so.1.0", m);
            return;
        }
    }
}

/* The libpython recorded at build time beside this library, or "". */
static void recorded_library(char *out, size_t size)
{
    char dir[PATH_MAX], path[PATH_MAX + 32];
    out[0] = '\0';
    own_dir(dir, sizeof dir);
    put(path, sizeof path, "%s/" RECORD_FILE, dir);
    FILE *f = fopen(path, "r");
    if (!f)
        return;
    char line[PATH_MAX + 16];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        if (!strncmp(line, "library=", 8)) {
            put(out, size, "%s", line + 8);
            break;
        }
    }
    fclose(f);
}

/* The libpython beside a python3.X found on PATH, or "". */
static void library_on_path(const char *exe, char *out, size_t size)
{
    out[0] = '\0';
    const char *path = getenv("PATH");
    if (!path)
        return;
    char *copy = strdup(path), *save = NULL;
    if (!copy)
        return;
    for (char *d = strtok_r(copy, ":", &save); d; d = strtok_r(NULL, ":", &save)) {
        char full[PATH_MAX + 32];
        put(full, sizeof full, "%s/%s", *d ? d : ".", exe);
        if (is_file(full) && access(full, X_OK) == 0) {
            library_of(full, out, size);
            break;
        }
    }
    free(copy);
}

/* Tries one candidate; appends "; what (why)" to `tried` where it fails. */
static int try_library(const char *what, const char *library, Text *tried)
{
    Text why = {0};
    int ok = start_library(library, &why);
    if (!ok)
        text_add(tried, "%s%s (%s)", tried->n ? "; " : "", what, why.s ? why.s : "unusable");
    free(why.s);
    return ok;
}

/* Makes sure the process runs a usable CPython; 0 with one line in `msg` if it cannot. */
static int ensure_python(Text *msg)
{
    PyProbe p;
    char library[PATH_MAX];
    int major, minor;
    int lock = process_lock();
    int ok = 0;
    if (python_in_process(&p, library)) {
        if (!version_of(&p, &major, &minor) || major != 3 || minor < MIN_MINOR) {
            text_add(msg, "this FMU runs on CPython 3.%d or later, but the process runs Python "
                     "%s", MIN_MINOR, p.GetVersion());
        } else if (p.IsInitialized()) {
            ok = 1;
        } else { /* a host that loaded libpython but did not start it */
            Text tried = {0};
            ok = try_library(library, library, &tried);
            if (!ok)
                text_add(msg, "the process has %s but it cannot be started: %s", library,
                         tried.s ? tried.s : "");
            free(tried.s);
        }
        process_unlock(lock);
        return ok;
    }
    Text tried = {0};
    const char *given = getenv(OVERRIDE);
    char lib[PATH_MAX];
    if (given && *given) {
        library_of(given, lib, sizeof lib);
        char what[PATH_MAX + 32];
        put(what, sizeof what, OVERRIDE "=%s", given);
        if (!*lib)
            text_add(&tried, "%s (%s)", what, is_file(given) || is_dir(given)
                     ? "no libpython3.X.so.1.0 found there" : "no such file");
        else
            ok = try_library(what, lib, &tried);
    } else {
        recorded_library(lib, sizeof lib);
        if (*lib)
            ok = try_library(lib, lib, &tried);
        for (int m = TESTED_MINOR; !ok && m >= MIN_MINOR - 1; m--) {
            char exe[32];
            if (m >= MIN_MINOR)
                put(exe, sizeof exe, "python3.%d", m);
            else
                put(exe, sizeof exe, "python3");
            library_on_path(exe, lib, sizeof lib);
            if (*lib) {
                char what[PATH_MAX + 64];
                put(what, sizeof what, "%s beside %s on PATH", lib, exe);
                ok = try_library(what, lib, &tried);
            }
        }
        for (int m = TESTED_MINOR; !ok && m >= MIN_MINOR; m--) {
            put(lib, sizeof lib, "libpython3.%d.so.1.0", m);
            void *h = dlopen(lib, RTLD_LAZY | RTLD_LOCAL);
            if (h) {
                dlclose(h);
                ok = try_library(lib, lib, &tried);
            }
        }
        if (!ok && !tried.n)
            text_add(&tried, "no libpython3.X.so.1.0 recorded at build, beside a python3.X "
                     "on PATH or known to the dynamic linker");
    }
    if (!ok)
        text_add(msg, "no usable Python: this FMU runs its code on CPython 3.%d or later "
                 "(tested with 3.%d to 3.%d) through its shared library libpython3.X.so; "
                 "tried %s; a Python without its shared library cannot run it: install "
                 "that library (Debian, Ubuntu: apt install libpython3.X; pyenv: "
                 "PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install 3.X), or set "
                 OVERRIDE " to a Python's libpython3.X.so.1.0, python3.X executable or "
                 "installation folder",
                 MIN_MINOR, MIN_MINOR, TESTED_MINOR, tried.s ? tried.s : "nothing");
    free(tried.s);
    process_unlock(lock);
    return ok;
}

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
