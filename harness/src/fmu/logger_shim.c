/* FMI 2.0 logger callback (fmi2CallbackLogger is printf-style variadic).
 * Formats into a stack buffer (no allocation; long messages are truncated) and passes the
 * finished text to the Rust sink, which never panics across this boundary. */
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>

extern void harness_fmu_log_sink(void *env, const char *instance, int status,
                                 const char *category, const char *message);

void harness_fmu_logger(void *env, const char *instance, int status,
                        const char *category, const char *message, ...) {
  char buffer[4096];
  if (message == NULL) {
    harness_fmu_log_sink(env, instance, status, category, "(null message)");
    return;
  }
  va_list args;
  va_start(args, message);
  int n = vsnprintf(buffer, sizeof buffer, message, args);
  va_end(args);
  /* An encoding error leaves no usable text: pass the raw format string instead. */
  harness_fmu_log_sink(env, instance, status, category, n < 0 ? message : buffer);
}
