/* Text for the host's logger, shared by the shim and the core. */
#ifndef TMR_TEXT_H
#define TMR_TEXT_H

#include <stdlib.h>
#include <string.h>

/* `text` with every '%' doubled (the logger's message is a printf format), malloc'd; NULL if
 * out of memory. */
__attribute__((unused)) static char *tmr_printf_safe(const char *text)
{
    size_t n = strlen(text), extra = 0;
    for (size_t i = 0; i < n; i++)
        extra += text[i] == '%';
    char *buf = malloc(n + extra + 1);
    if (!buf)
        return NULL;
    char *q = buf;
    for (size_t i = 0; i < n; i++) {
        *q++ = text[i];
        if (text[i] == '%')
            *q++ = '%';
    }
    *q = '\0';
    return buf;
}

#endif
