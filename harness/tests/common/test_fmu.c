/* A small third-party-like FMI 2.0 Co-Simulation FMU for the harness's import tests.
 * x' = k*u while enable and mode == 1 (explicit Euler, exact for constant u), y = x (no
 * feedthrough), ku = k*u (feedthrough), count = offset + number of steps, positive = x > 0.
 * Misbehaviour is chosen at compile time (-DCRASH_AT_STEP=n, -DHANG_AT_STEP=n, ...).
 * -DFATAL_AT_STEP=n: the n-th fmi2DoStep returns fmi2Fatal; from then on every call but
 * fmi2FreeInstance that still reaches the instance is counted in `test_calls_after_fatal` (which the
 * test reads) and returns fmi2Error. */
#include <math.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2_min.h"

#ifndef GUID
#define GUID "{harness-test-fmu}"
#endif

typedef struct {
  fmi2CallbackFunctions cb;
  char name[128];
  double u, k, x0, x;
  int count, offset, enable, mode;
  int steps;
  int terminated_by_discard;
  int fatal;
} Comp;

#ifdef FATAL_AT_STEP
int test_calls_after_fatal = 0;
#define AFTER_FATAL(m) do { if ((m)->fatal) { test_calls_after_fatal++; return fmi2Error; } } while (0)
#else
#define AFTER_FATAL(m) do { } while (0)
#endif

#define LOG(c, status, ...) (c)->cb.logger((c)->cb.componentEnvironment, (c)->name, status, "test", __VA_ARGS__)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
  (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}

#ifdef ABORT_IN_CONSTRUCTOR
/* A library that dies while it loads, before any FMI call (dlopen runs its constructors). */
__attribute__((constructor)) static void die_on_load(void) { abort(); }
#endif

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
  (void)vis; (void)log; (void)res;
#ifdef ABORT_IN_INSTANTIATE
  abort();
#endif
  if (!cb || !cb->logger) return NULL;
  if (type != fmi2CoSimulation) return NULL;
  if (!guid || strcmp(guid, GUID) != 0) {
    cb->logger(cb->componentEnvironment, name, fmi2Error, "test", "wrong GUID %s", guid ? guid : "(null)");
    return NULL;
  }
  Comp *c = calloc(1, sizeof(Comp));
  memcpy((void *)&c->cb, cb, sizeof *cb);
  strncpy(c->name, name ? name : "", sizeof c->name - 1);
  c->k = 1.0; c->enable = 1; c->mode = 1;
  return c;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0, fmi2Boolean d, fmi2Real e) {
  AFTER_FATAL((Comp *)c);
  (void)c; (void)a; (void)b; (void)t0; (void)d; (void)e; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { AFTER_FATAL((Comp *)c); return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  Comp *m = c; AFTER_FATAL(m); m->x = m->x0; m->count = m->offset; return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { AFTER_FATAL((Comp *)c); return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
  Comp *m = c; AFTER_FATAL(m); m->u = 0; m->k = 1; m->x0 = 0; m->x = 0; m->count = 0; m->offset = 0;
  m->enable = 1; m->mode = 1; m->steps = 0; return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
  Comp *m = c;
  AFTER_FATAL(m);
  for (size_t i = 0; i < n; i++) {
    switch (vr[i]) {
      case 0: v[i] = m->u; break;
      case 1: v[i] = m->k; break;
      case 2: v[i] = m->x0; break;
      case 3: v[i] = m->x; break;
      case 4: v[i] = m->k * m->u; break;
      default: LOG(m, fmi2Error, "no Real with value reference %u", vr[i]); return fmi2Error;
    }
  }
  return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
  Comp *m = c;
  AFTER_FATAL(m);
  for (size_t i = 0; i < n; i++) {
    switch (vr[i]) {
      case 0: m->u = v[i]; break;
      case 1: m->k = v[i]; break;
      case 2: m->x0 = v[i]; break;
      default: LOG(m, fmi2Error, "cannot set Real %u", vr[i]); return fmi2Error;
    }
  }
  return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
  Comp *m = c;
  AFTER_FATAL(m);
  for (size_t i = 0; i < n; i++) {
    switch (vr[i]) {
      case 5: v[i] = m->count; break;
      case 8: v[i] = m->mode; break;
      case 9: v[i] = m->offset; break;
      default: LOG(m, fmi2Error, "no Integer %u", vr[i]); return fmi2Error;
    }
  }
  return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
  Comp *m = c;
  AFTER_FATAL(m);
  for (size_t i = 0; i < n; i++) {
    switch (vr[i]) {
      case 8: m->mode = v[i]; break;
      case 9: m->offset = v[i]; break;
      default: LOG(m, fmi2Error, "cannot set Integer %u", vr[i]); return fmi2Error;
    }
  }
  return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
  Comp *m = c;
  AFTER_FATAL(m);
  for (size_t i = 0; i < n; i++) {
    switch (vr[i]) {
      case 6: v[i] = m->x > 0; break;
      case 7: v[i] = m->enable; break;
      default: LOG(m, fmi2Error, "no Boolean %u", vr[i]); return fmi2Error;
    }
  }
  return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
  Comp *m = c;
  AFTER_FATAL(m);
  for (size_t i = 0; i < n; i++) {
    if (vr[i] == 7) m->enable = v[i] != 0;
    else { LOG(m, fmi2Error, "cannot set Boolean %u", vr[i]); return fmi2Error; }
  }
  return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
  (void)c; (void)vr; (void)n; (void)v; return fmi2Error;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
  (void)c; (void)vr; (void)n; (void)v; return fmi2Error;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
  AFTER_FATAL((Comp *)c);
  Comp *copy = malloc(sizeof(Comp)); memcpy(copy, c, sizeof(Comp)); *s = copy; return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { AFTER_FATAL((Comp *)c); memcpy(c, s, sizeof(Comp)); return fmi2OK; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { AFTER_FATAL((Comp *)c); free(*s); *s = NULL; return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c; (void)s; (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
                                        const fmi2ValueReference b[], size_t nb, const fmi2Real dv[], fmi2Real du[]) {
  (void)c; (void)a; (void)na; (void)b; (void)nb; (void)dv; (void)du; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) {
  (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) {
  (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean nosave) {
  Comp *m = c;
  (void)nosave; (void)t;
  AFTER_FATAL(m);
  m->steps++;
#ifdef CRASH_AT_STEP
  if (m->steps == CRASH_AT_STEP) { volatile int *p = NULL; *p = 42; }
#endif
#ifdef ABORT_AT_STEP
  if (m->steps == ABORT_AT_STEP) abort();
#endif
#ifdef HANG_AT_STEP
  if (m->steps == HANG_AT_STEP) for (;;) pause();
#endif
#ifdef DISCARD_AT_STEP
  if (m->steps == DISCARD_AT_STEP) {
    m->terminated_by_discard = 1;
    LOG(m, fmi2Discard, "%s at t=%g (100%% sure)", "cannot go on", t);
    return fmi2Discard;
  }
#endif
#ifdef FATAL_AT_STEP
  if (m->steps == FATAL_AT_STEP) {
    m->fatal = 1;
    LOG(m, fmi2Fatal, "internal state corrupt at t=%g", t);
    return fmi2Fatal;
  }
#endif
#ifdef ERROR_AT_STEP
  if (m->steps == ERROR_AT_STEP) { LOG(m, fmi2Error, "model exploded at t=%g", t); return fmi2Error; }
#endif
  double rate = (m->enable && m->mode == 1) ? m->k * m->u : 0.0;
#ifdef FIXED_DT
  /* A fixed internal step: the communication step must be a whole number of them. */
  double n = round(h / FIXED_DT);
  if (n < 1 || fabs(n * FIXED_DT - h) > 1e-9 * h) {
    LOG(m, fmi2Error, "step %g is not a multiple of the internal step %g", h, (double)FIXED_DT);
    return fmi2Error;
  }
  for (int i = 0; i < (int)n; i++) m->x += FIXED_DT * rate;
#else
  m->x += h * rate;
#endif
  m->count++;
  return fmi2OK;
}
#ifndef OMIT_SOME
fmi2Status fmi2CancelStep(fmi2Component c) { AFTER_FATAL((Comp *)c); return fmi2Error; }
#endif
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { AFTER_FATAL((Comp *)c); (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
  Comp *m = c;
  AFTER_FATAL(m);
  if (k == fmi2Terminated) { *v = m->terminated_by_discard; return fmi2OK; }
  return fmi2Discard;
}
#ifndef OMIT_SOME
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)c; (void)k; (void)v; return fmi2Discard; }
#endif
