/* The core's slave room (the loader, and making, attaching and freeing an instance's slave).
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance, state machine and helpers). */

/* ------------------------------------------------------------------ loader and slave */
/* The loader's functions, from the process-wide loader module of this loader version. */
static int load_loader(void)
{
    if (g_instantiate)
        return 1;
    PyObject *registry = PyImport_AddModule("_tmr_fmi2"); /* borrowed; made if missing */
    if (!registry)
        return 0;
    PyObject *loaders = PyObject_GetAttrString(registry, "loaders");
    if (!loaders) {
        PyErr_Clear();
        loaders = PyDict_New();
        if (!loaders || PyObject_SetAttrString(registry, "loaders", loaders) < 0) {
            Py_XDECREF(loaders);
            return 0;
        }
    }
    PyObject *module = PyDict_GetItemString(loaders, TMR_LOADER_DIGEST); /* borrowed */
    if (module) {
        Py_INCREF(module);
    } else {
        module = PyModule_New("_tmr_fmi2_loader");
        PyObject *dict = module ? PyModule_GetDict(module) : NULL; /* borrowed */
        PyObject *code = NULL, *result = NULL, *name = NULL;
        int ok = dict && PyDict_SetItemString(dict, "__builtins__", PyEval_GetBuiltins()) == 0;
        if (ok)
            ok = (name = PyUnicode_FromString(RUNTIME_NAME)) != NULL &&
                 PyDict_SetItemString(dict, "RUNTIME", name) == 0;
        if (ok)
            ok = (code = Py_CompileString(TMR_LOADER_SOURCE, "tmr_fmi2/loader.py",
                                          Py_file_input)) != NULL;
        if (ok)
            ok = (result = PyEval_EvalCode(code, dict, dict)) != NULL;
        if (ok)
            ok = PyDict_SetItemString(loaders, TMR_LOADER_DIGEST, module) == 0;
        Py_XDECREF(name);
        Py_XDECREF(result);
        Py_XDECREF(code);
        if (!ok)
            Py_CLEAR(module);
    }
    Py_DECREF(loaders);
    if (!module)
        return 0;
    g_instantiate = PyObject_GetAttrString(module, "instantiate");
    g_describe = PyObject_GetAttrString(module, "describe");
    g_drain = PyObject_GetAttrString(module, "drain");
    Py_DECREF(module);
    if (!g_instantiate || !g_describe || !g_drain) {
        Py_CLEAR(g_instantiate);
        Py_CLEAR(g_describe);
        Py_CLEAR(g_drain);
        return 0;
    }
    return 1;
}

static void clear_entry(VrEntry *e)
{
    Py_CLEAR(e->tuple);
    Py_CLEAR(e->getter);
    Py_CLEAR(e->setter);
    Py_CLEAR(e->dsetter);
    free(e->vrs);
    e->vrs = NULL;
    e->n = 0;
}

static void clear_frozen(Instance *s)
{
    for (int k = 0; k < K_COUNT; k++) {
        Frozen *f = &s->frozen[k];
        for (size_t i = 0; i < f->n; i++)
            free(f->names[i]);
        free(f->names);
        free(f->vrs);
        memset(f, 0, sizeof *f);
    }
}

/* Releases the slave and everything bound to it. */
static void detach(Instance *s)
{
    detach_kernel(s);
    if (s->ask_cell) { /* the slave's _tmr_intermediate no longer reaches this instance, */
        *s->ask_cell = NULL;
        s->ask_cell = NULL;
        /* and goes now, while this library (its function and method table) is loaded */
        if (s->slave && PyObject_DelAttrString(s->slave, "_tmr_intermediate") < 0)
            PyErr_Clear();
    }
    for (int i = 0; i < VR_CACHE; i++)
        clear_entry(&s->cache[i]);
    for (int i = 0; i < M_COUNT; i++)
        Py_CLEAR(s->m[i]);
    Py_CLEAR(s->queue);
    Py_CLEAR(s->slave);
}

static int cmp_vr(const void *a, const void *b)
{
    fmi2ValueReference x = *(const fmi2ValueReference *)a, y = *(const fmi2ValueReference *)b;
    return (x > y) - (x < y);
}

/* The loader's ((vr, name), ...) per type, sorted by value reference, into s->frozen; 0 with
 * an exception on failure. */
static int read_frozen(Instance *s, PyObject *per_kind)
{
    Frozen fresh[K_COUNT];
    memset(fresh, 0, sizeof fresh);
    int ok = PyTuple_Check(per_kind) && PyTuple_Size(per_kind) == K_COUNT;
    for (int k = 0; ok && k < K_COUNT; k++) {
        PyObject *pairs = PyTuple_GetItem(per_kind, k);
        Py_ssize_t n = pairs && PyTuple_Check(pairs) ? PyTuple_Size(pairs) : -1;
        Frozen *f = &fresh[k];
        ok = n >= 0;
        if (ok && n > 0) {
            f->vrs = calloc((size_t)n, sizeof *f->vrs);
            f->names = calloc((size_t)n, sizeof *f->names);
            ok = f->vrs && f->names;
        }
        for (Py_ssize_t i = 0; ok && i < n; i++) {
            PyObject *pair = PyTuple_GetItem(pairs, i);
            PyObject *vr = pair && PyTuple_Check(pair) ? PyTuple_GetItem(pair, 0) : NULL;
            unsigned long v = vr ? PyLong_AsUnsignedLong(vr) : 0;
            const char *name = vr ? utf8(PyTuple_GetItem(pair, 1), NULL) : NULL;
            ok = !PyErr_Occurred() && name && v <= UINT_MAX &&
                 (i == 0 || f->vrs[i - 1] < (fmi2ValueReference)v) &&
                 (f->names[i] = strdup(name)) != NULL;
            if (ok) {
                f->vrs[i] = (fmi2ValueReference)v;
                f->n = (size_t)i + 1;
            }
        }
    }
    if (!ok) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "the loader's list of fixed variables is malformed");
        for (int k = 0; k < K_COUNT; k++) {
            for (size_t i = 0; i < fresh[k].n; i++)
                free(fresh[k].names[i]);
            free(fresh[k].names);
            free(fresh[k].vrs);
        }
        return 0;
    }
    clear_frozen(s);
    memcpy(s->frozen, fresh, sizeof fresh);
    return 1;
}

static int offer_intermediate(Instance *s); /* tmr_fmi3_core.c */
static int me_start(Instance *s);           /* tmr_fmi2_me.c */

/* Creates the slave object with the loader; returns 0 with a Python exception set on failure. */
/* The slave's methods of METHODS into m[] (new references; an optional one it lacks: NULL);
 * 0 with a Python exception set where a required one is missing or not callable. */
static int bind_methods(PyObject *slave, PyObject *m[M_COUNT])
{
    for (int i = 0; i < M_COUNT; i++) {
        m[i] = PyObject_GetAttrString(slave, METHODS[i].name);
        if (m[i] && !PyCallable_Check(m[i]))
            Py_CLEAR(m[i]);
        if (m[i])
            continue;
        if (METHODS[i].required) {
            if (!PyErr_Occurred())
                PyErr_Format(PyExc_TypeError, "the slave's %s is not callable",
                             METHODS[i].name);
            return 0;
        }
        PyErr_Clear();
    }
    return 1;
}

/* The slave's log_queue (a new reference), or NULL with a Python exception set. */
static PyObject *slave_queue(PyObject *slave)
{
    PyObject *queue = PyObject_GetAttrString(slave, "log_queue");
    if (queue && !PyList_Check(queue)) {
        PyErr_SetString(PyExc_TypeError, "the slave's log_queue is not a list");
        Py_CLEAR(queue);
    }
    return queue;
}

static int attach_new_slave(Instance *s)
{
    PyObject *location = PyUnicode_DecodeFSDefault(s->location);
    PyObject *guid = PyUnicode_DecodeUTF8(s->guid, (Py_ssize_t)strlen(s->guid), "replace");
    PyObject *name = PyUnicode_DecodeUTF8(s->name, (Py_ssize_t)strlen(s->name), "replace");
    PyObject *visible = PyBool_FromLong(s->visible);
    PyObject *result = NULL;
    if (location && guid && name && visible)
        result = PyObject_CallFunctionObjArgs(g_instantiate, location, guid, name, visible,
                                              NULL);
    Py_XDECREF(location);
    Py_XDECREF(guid);
    Py_XDECREF(name);
    Py_XDECREF(visible);
    if (!result)
        return 0;
    PyObject *slave, *frozen;
    int can_state, can_interpolate, max_order;
    if (!PyArg_ParseTuple(result, "OppiO", &slave, &can_state, &can_interpolate, &max_order,
                          &frozen) ||
        !read_frozen(s, frozen)) {
        Py_DECREF(result);
        return 0;
    }
    PyObject *m[M_COUNT] = {NULL};
    PyObject *queue = bind_methods(slave, m) ? slave_queue(slave) : NULL;
    if (!queue) {
        for (int i = 0; i < M_COUNT; i++)
            Py_XDECREF(m[i]);
        Py_DECREF(result);
        return 0;
    }
    detach(s);
    Py_INCREF(slave);
    s->slave = slave;
    s->queue = queue;
    memcpy(s->m, m, sizeof m);
    s->can_get_set_state = can_state && s->m[M_get_fmu_state] && s->m[M_set_fmu_state];
    s->can_interpolate = can_interpolate && s->m[M_set_real_input_derivatives];
    s->max_output_order = s->m[M_get_real_output_derivatives] ? max_order : 0;
    Py_DECREF(result);
    return offer_intermediate(s);
}

/* The cached tuple for this array of value references (a new one replaces the oldest). */
static VrEntry *vr_entry(Instance *s, const fmi2ValueReference *vr, size_t n)
{
    for (int i = 0; i < VR_CACHE; i++) {
        VrEntry *e = &s->cache[i];
        if (e->n == n && !memcmp(e->vrs, vr, n * sizeof *vr))
            return e;
    }
    VrEntry *e = &s->cache[s->next_entry++ % VR_CACHE];
    clear_entry(e);
    e->vrs = malloc(n * sizeof *vr); /* n <= MAX_NVR: no overflow */
    e->tuple = PyTuple_New((Py_ssize_t)n);
    if (!e->vrs || !e->tuple) {
        clear_entry(e);
        PyErr_NoMemory();
        return NULL;
    }
    memcpy(e->vrs, vr, n * sizeof *vr);
    for (size_t i = 0; i < n; i++) {
        PyObject *v = PyLong_FromUnsignedLong(vr[i]);
        if (!v || PyTuple_SetItem(e->tuple, (Py_ssize_t)i, v) < 0) {
            clear_entry(e);
            return NULL;
        }
    }
    for (int k = 0; k < K_COUNT; k++)
        e->frozen[k] = UNCHECKED;
    e->n = n;
    return e;
}

/* The index in e of the first variable of `kind` that is fixed after initialization, or -1. */
static long first_frozen(const Instance *s, VrEntry *e, Kind kind)
{
    if (e->frozen[kind] == UNCHECKED) {
        const Frozen *f = &s->frozen[kind];
        e->frozen[kind] = -1;
        for (size_t i = 0; f->n && i < e->n; i++)
            if (bsearch(&e->vrs[i], f->vrs, f->n, sizeof *f->vrs, cmp_vr)) {
                e->frozen[kind] = (long)i;
                break;
            }
    }
    return e->frozen[kind];
}

static const char *frozen_name(const Instance *s, Kind kind, fmi2ValueReference vr)
{
    const Frozen *f = &s->frozen[kind];
    const fmi2ValueReference *hit = bsearch(&vr, f->vrs, f->n, sizeof *f->vrs, cmp_vr);
    return hit ? f->names[hit - f->vrs] : "?";
}
