/* The FMI 2.0 logger of the dlopen tests: printf-style, formatting with vsnprintf as an importer would.
 * Self-contained (no Rust symbol): each instance's componentEnvironment points at its own fmi_test_log,
 * so parallel tests share nothing. */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

typedef struct {
    char text[16384]; /* every message, one per line: "status|category|message" */
    size_t len;
    int count;
} fmi_test_log;

void fmi_test_logger(void *env, const char *instance, int status, const char *category, const char *format, ...) {
    fmi_test_log *log = (fmi_test_log *)env;
    char msg[4096];
    va_list ap;
    (void)instance;
    if (!log) return;
    va_start(ap, format);
    vsnprintf(msg, sizeof msg, format ? format : "(null format)", ap);
    va_end(ap);
    if (log->len < sizeof log->text) {
        int n = snprintf(log->text + log->len, sizeof log->text - log->len, "%d|%s|%s\n", status,
                         category ? category : "(null category)", msg);
        if (n > 0) log->len += (size_t)n;
        if (log->len > sizeof log->text - 1) log->len = sizeof log->text - 1;
    }
    log->count++;
}
