/* The FMI 2.0 logger of the integration tests: printf-style, so it formats with vsnprintf exactly as an
 * importer would and hands the result to Rust (fmi_test_record, defined in tests/common/mod.rs). A
 * message whose '%' reached the format string would be mangled here. */
#include <stdarg.h>
#include <stdio.h>

void fmi_test_record(void *env, const char *instance, int status, const char *category, const char *format,
                     const char *message);

void fmi_test_logger(void *env, const char *instance, int status, const char *category, const char *format, ...) {
    char buf[16384];
    va_list ap;
    va_start(ap, format);
    vsnprintf(buf, sizeof buf, format ? format : "(null format)", ap);
    va_end(ap);
    fmi_test_record(env, instance, status, category, format, buf);
}
