/* The core's live instances room (the set of instances this core made and has not freed).
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance, state machine and helpers). */

/* ------------------------------------------------------------------ live instances */
/* The instances this core made and has not freed, so that a pointer a host passes after
 * fmi2FreeInstance (or one never made here) is refused with a line on stderr instead of
 * being followed into freed memory: the standard leaves such calls undefined, and hosts do
 * make them (a double fmi2FreeInstance).  An open-addressing set of pointers: looked up with
 * atomic loads and no lock (a step touches no shared line it writes), changed under a
 * mutex; a full table is replaced by one twice its size (the old one is kept, never freed:
 * a reader may still be in it).  A freed instance's memory reused by a new one is live
 * again: the check catches use after free, not every stale pointer. */
typedef struct {
    size_t size; /* a power of two */
    _Atomic(Instance *) *cells;
} LiveTable;

#define LIVE_TOMBSTONE ((Instance *)1)
static _Atomic(LiveTable *) g_live;
static pthread_mutex_t g_live_lock = PTHREAD_MUTEX_INITIALIZER;
static size_t g_live_used; /* cells not empty (live or tombstone), under the lock */
static int g_core_fmi3;    /* this core has made an FMI 3.0 instance (the names it says) */

static inline size_t live_slot(const Instance *s, size_t size)
{
    /* instances are 64-byte aligned and malloc'd apart: the bits above the alignment spread */
    uintptr_t h = (uintptr_t)s >> 6;
    return (size_t)(h ^ (h >> 11)) & (size - 1);
}

static LiveTable *live_table(size_t size)
{
    LiveTable *t = malloc(sizeof *t);
    if (!t)
        return NULL;
    t->size = size;
    t->cells = calloc(size, sizeof *t->cells);
    if (!t->cells) {
        free(t);
        return NULL;
    }
    return t;
}

static void live_put(LiveTable *t, Instance *s)
{
    for (size_t i = live_slot(s, t->size);; i = (i + 1) & (t->size - 1)) {
        Instance *v = atomic_load(&t->cells[i]);
        if (!v || v == LIVE_TOMBSTONE) {
            atomic_store(&t->cells[i], s);
            return;
        }
    }
}

/* 0: out of memory (the instance is then not made) */
static int live_add(Instance *s)
{
    pthread_mutex_lock(&g_live_lock);
    LiveTable *t = atomic_load(&g_live);
    if (!t || 2 * (g_live_used + 1) > t->size) {
        LiveTable *bigger = live_table(t ? 2 * t->size : 64);
        if (!bigger) {
            pthread_mutex_unlock(&g_live_lock);
            return 0;
        }
        g_live_used = 0;
        for (size_t i = 0; t && i < t->size; i++) {
            Instance *v = atomic_load(&t->cells[i]);
            if (v && v != LIVE_TOMBSTONE) {
                live_put(bigger, v);
                g_live_used++;
            }
        }
        atomic_store(&g_live, bigger); /* the old table stays readable */
        t = bigger;
    }
    live_put(t, s);
    g_live_used++;
    pthread_mutex_unlock(&g_live_lock);
    return 1;
}

static void live_remove(Instance *s)
{
    pthread_mutex_lock(&g_live_lock);
    LiveTable *t = atomic_load(&g_live);
    for (size_t i = t ? live_slot(s, t->size) : 0; t; i = (i + 1) & (t->size - 1)) {
        Instance *v = atomic_load(&t->cells[i]);
        if (!v)
            break;
        if (v == s) {
            atomic_store(&t->cells[i], LIVE_TOMBSTONE);
            break;
        }
    }
    pthread_mutex_unlock(&g_live_lock);
}

static inline int live(const Instance *s)
{
    LiveTable *t = atomic_load_explicit(&g_live, memory_order_acquire);
    if (!t)
        return 0;
    size_t mask = t->size - 1;
    for (size_t i = live_slot(s, t->size);; i = (i + 1) & mask) {
        Instance *v = atomic_load_explicit(&t->cells[i], memory_order_relaxed);
        if (v == s)
            return 1;
        if (!v)
            return 0;
    }
}

/* A call on a pointer that is not a live instance: one line on stderr (there is no logger to
 * reach: it lived in the instance). */
static void not_live(const void *c, const char *fn2, const char *fn3)
{
    fprintf(stderr, "%s: %p is not a live instance of this FMU (freed by %s, or never "
            "made by it): the call is refused\n", g_core_fmi3 ? fn3 : fn2, c,
            g_core_fmi3 ? "fmi3FreeInstance" : "fmi2FreeInstance");
    fflush(stderr);
}
