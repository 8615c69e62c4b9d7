/* tmr-fmi2's shim, its room for the Python (included by tmr_fmi2_shim.c, the same translation
 * unit): the CPython of the process found (step 1 of the shim's comment), or one found and
 * started in a process without one (step 2), under the process-wide lock. */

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
/* Opens the libpython `library` (global symbols) and checks it: a CPython 3.10+ whose standard
 * library lies in a folder above it; its handle, with its probe, its minor version and its
 * home, or NULL with the reason in `why`. */
static void *open_library(const char *library, PyProbe *p, int *actual, char *home, size_t size,
                          Text *why)
{
    int minor = minor_of(library);
    if (minor < MIN_MINOR) {
        text_add(why, "not a libpython3.X with X >= %d", MIN_MINOR);
        return NULL;
    }
    if (strchr(library, '/') && !is_file(library)) {
        text_add(why, "no such file");
        return NULL;
    }
    void *h = dlopen(library, RTLD_NOW | RTLD_GLOBAL);
    if (!h) {
        const char *e = dlerror();
        text_add(why, "cannot be loaded: %s", e ? e : "unknown error");
        return NULL;
    }
    int major;
    if (!probe(h, p) || !version_of(p, &major, actual) || major != 3 || *actual < MIN_MINOR) {
        text_add(why, "not a CPython 3.%d+ library", MIN_MINOR);
        dlclose(h);
        return NULL;
    }
    Dl_info info;
    const char *real = dladdr(*(void **)&p->IsInitialized, &info) && info.dli_fname
                           ? info.dli_fname : library;
    if (!home_of(real, *actual, home, size)) {
        text_add(why, "its standard library (lib/python3.%d/encodings) is not in a folder "
                 "above it", *actual);
        dlclose(h);
        return NULL;
    }
    return h;
}

/* Loads the libpython `library` (open_library) and starts it; 1 on success, else 0 with the
 * reason in `why`. */
static int start_library(const char *library, Text *why)
{
    PyProbe p;
    int actual;
    char home[PATH_MAX];
    void *h = open_library(library, &p, &actual, home, sizeof home, why);
    if (!h)
        return 0;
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
/* The process's own Python (python_in_process): usable as it is, or started where the host
 * loaded libpython but did not start it; 1, else 0 with the reason in `msg`. */
static int use_host_python(PyProbe *p, const char *library, Text *msg)
{
    int major, minor, ok = 0;
    if (!version_of(p, &major, &minor) || major != 3 || minor < MIN_MINOR) {
        text_add(msg, "this FMU runs on CPython 3.%d or later, but the process runs Python "
                 "%s", MIN_MINOR, p->GetVersion());
    } else if (p->IsInitialized()) {
        ok = 1;
    } else { /* a host that loaded libpython but did not start it */
        Text tried = {0};
        ok = try_library(library, library, &tried);
        if (!ok)
            text_add(msg, "the process has %s but it cannot be started: %s", library,
                     tried.s ? tried.s : "");
        free(tried.s);
    }
    return ok;
}

/* A Python for a process without one, started: $TMR_FMI2_PYTHON if set (nothing else then),
 * else the libpython recorded at build, beside a python3.X on PATH, or known to the dynamic
 * linker; 1, else 0 with what was tried in `tried`. */
static int find_python(Text *tried)
{
    const char *given = getenv(OVERRIDE);
    char lib[PATH_MAX];
    int ok = 0;
    if (given && *given) {
        library_of(given, lib, sizeof lib);
        char what[PATH_MAX + 32];
        put(what, sizeof what, OVERRIDE "=%s", given);
        if (!*lib)
            text_add(tried, "%s (%s)", what, is_file(given) || is_dir(given)
                     ? "no libpython3.X.so.1.0 found there" : "no such file");
        else
            ok = try_library(what, lib, tried);
        return ok;
    }
    recorded_library(lib, sizeof lib);
    if (*lib)
        ok = try_library(lib, lib, tried);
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
            ok = try_library(what, lib, tried);
        }
    }
    for (int m = TESTED_MINOR; !ok && m >= MIN_MINOR; m--) {
        put(lib, sizeof lib, "libpython3.%d.so.1.0", m);
        void *h = dlopen(lib, RTLD_LAZY | RTLD_LOCAL);
        if (h) {
            dlclose(h);
            ok = try_library(lib, lib, tried);
        }
    }
    if (!ok && !tried->n)
        text_add(tried, "no libpython3.X.so.1.0 recorded at build, beside a python3.X "
                 "on PATH or known to the dynamic linker");
    return ok;
}

static int ensure_python(Text *msg)
{
    PyProbe p;
    char library[PATH_MAX];
    int lock = process_lock();
    if (python_in_process(&p, library)) {
        int ok = use_host_python(&p, library, msg);
        process_unlock(lock);
        return ok;
    }
    Text tried = {0};
    int ok = find_python(&tried);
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

