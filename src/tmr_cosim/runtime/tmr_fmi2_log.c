/* The core's messages room (the categories, the queue of messages and their delivery to the
 * host's logger, outside the GIL).
 * Included by tmr_fmi2_core.c, in one translation unit with the other rooms (it uses that
 * file's instance, state machine and helpers). */

/* ------------------------------------------------------------------ logging */
static const char *category_of(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_on(const Instance *s, const char *category)
{
    if (!s->logging_on)
        return 0;
    if (s->n_categories == 0)
        return 1;
    for (size_t i = 0; i < s->n_categories; i++)
        if (!strcmp(s->categories[i], category) || !strcmp(s->categories[i], "logAll"))
            return 1;
    return 0;
}

/* Hands one message to the host's logger, '%' doubled. */
static void deliver_one(const Instance *s, int status, const char *category, const char *text)
{
    if (s->log3) { /* FMI 3.0's logMessage takes the text as it is, no format */
        s->log3(s->env, (fmi3Status)status, category, text);
        return;
    }
    char *buf = tmr_printf_safe(text);
    if (!buf)
        return;
    s->logger(s->env, s->name, (fmi2Status)status, category, buf);
    free(buf);
}

/* Delivers the messages collected while the GIL was held; call without the GIL. */
static void deliver(Instance *s)
{
    for (size_t i = 0; i < s->n_pending; i++) {
        Message *m = &s->pending[i];
        deliver_one(s, m->status, m->category, m->text);
        free(m->category);
        free(m->text);
    }
    s->n_pending = 0;
}

static void emit(Instance *s, fmi2Status status, const char *category, const char *text)
{
    if ((!s->logger && !s->log3) || (status < fmi2Warning && !category_on(s, category)))
        return;
    if (!s->in_python) {
        deliver_one(s, status, category, text);
        return;
    }
    if (s->n_pending == s->cap_pending) {
        size_t cap = s->cap_pending ? 2 * s->cap_pending : 8;
        Message *p = realloc(s->pending, cap * sizeof *p);
        if (!p)
            return;
        s->pending = p;
        s->cap_pending = cap;
    }
    Message *m = &s->pending[s->n_pending];
    m->status = status;
    m->category = strdup(category);
    m->text = strdup(text);
    if (m->category && m->text) {
        s->n_pending++;
    } else {
        free(m->category);
        free(m->text);
    }
}

/* printf into a new string (never cut); NULL if out of memory. */
static char *vformat(const char *fmt, va_list ap)
{
    va_list again;
    va_copy(again, ap);
    int n = vsnprintf(NULL, 0, fmt, ap);
    char *buf = n >= 0 ? malloc((size_t)n + 1) : NULL;
    if (buf)
        vsnprintf(buf, (size_t)n + 1, fmt, again);
    va_end(again);
    return buf;
}

static void logf_(Instance *s, fmi2Status status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

static void logf_(Instance *s, fmi2Status status, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *text = vformat(fmt, ap);
    va_end(ap);
    if (text)
        emit(s, status, category_of(status), text);
    free(text);
}
