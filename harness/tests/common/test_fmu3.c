/* A minimal third-party-like FMI 3.0 Co-Simulation FMU for the import tests: y integrates the input u,
 * `positive` says y > 0 (written as the byte 2: any non-zero byte is true), and the parameter `behaviour`
 * makes fmi3DoStep raise terminateSimulation (1) or eventHandlingNeeded (2) from t = 0.5 on. */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))
typedef void (*Log)(void *env, int status, const char *category, const char *message);
typedef struct {
    double t, u, y;
    int32_t behaviour;
    void *env;
    Log log;
} Inst;

enum { OK = 0, ERROR = 3 };

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT void *fmi3InstantiateCoSimulation(const char *name, const char *token, const char *resources, bool visible,
                                         bool logging_on, bool event_mode_used, bool early_return_allowed,
                                         const uint32_t *required, size_t n_required, void *env, Log log,
                                         void *intermediate_update) {
    (void)name, (void)resources, (void)visible, (void)logging_on, (void)required, (void)intermediate_update;
    if (token == NULL || strcmp(token, "{harness-test-fmu3}") != 0 || event_mode_used || early_return_allowed ||
        n_required != 0) {
        if (log) log(env, ERROR, "logStatusError", "unexpected instantiation arguments");
        return NULL;
    }
    Inst *i = calloc(1, sizeof *i);
    i->u = 1; /* the declared start */
    i->env = env;
    i->log = log;
    return i;
}

EXPORT void fmi3FreeInstance(void *c) { free(c); }
EXPORT int fmi3EnterInitializationMode(void *c, bool td, double tol, double start, bool sd, double stop) {
    (void)td, (void)tol, (void)sd, (void)stop;
    ((Inst *)c)->t = start;
    return OK;
}
EXPORT int fmi3ExitInitializationMode(void *c) { (void)c; return OK; }
EXPORT int fmi3Terminate(void *c) { (void)c; return OK; }
EXPORT int fmi3Reset(void *c) { (void)c; return OK; }

EXPORT int fmi3GetFloat64(void *c, const uint32_t *vr, size_t n, double *v, size_t nv) {
    Inst *i = c;
    if (n != nv) return ERROR;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] == 0) v[k] = i->t;
        else if (vr[k] == 1) v[k] = i->u;
        else if (vr[k] == 2) v[k] = i->y;
        else return ERROR;
    }
    return OK;
}
EXPORT int fmi3SetFloat64(void *c, const uint32_t *vr, size_t n, const double *v, size_t nv) {
    if (n != nv) return ERROR;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 1) return ERROR;
        ((Inst *)c)->u = v[k];
    }
    return OK;
}
EXPORT int fmi3GetInt32(void *c, const uint32_t *vr, size_t n, int32_t *v, size_t nv) {
    if (n != nv) return ERROR;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 5) return ERROR;
        v[k] = ((Inst *)c)->behaviour;
    }
    return OK;
}
EXPORT int fmi3SetInt32(void *c, const uint32_t *vr, size_t n, const int32_t *v, size_t nv) {
    if (n != nv) return ERROR;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 5) return ERROR;
        ((Inst *)c)->behaviour = v[k];
    }
    return OK;
}
EXPORT int fmi3GetInt64(void *c, const uint32_t *vr, size_t n, int64_t *v, size_t nv) {
    (void)c, (void)vr, (void)v;
    return n == 0 && nv == 0 ? OK : ERROR;
}
EXPORT int fmi3SetInt64(void *c, const uint32_t *vr, size_t n, const int64_t *v, size_t nv) {
    (void)c, (void)vr, (void)v;
    return n == 0 && nv == 0 ? OK : ERROR;
}
EXPORT int fmi3GetBoolean(void *c, const uint32_t *vr, size_t n, unsigned char *v, size_t nv) {
    if (n != nv) return ERROR;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 4) return ERROR;
        v[k] = ((Inst *)c)->y > 0 ? 2 : 0;
    }
    return OK;
}
EXPORT int fmi3SetBoolean(void *c, const uint32_t *vr, size_t n, const unsigned char *v, size_t nv) {
    (void)c, (void)vr, (void)v, (void)nv;
    return n == 0 ? OK : ERROR;
}
EXPORT int fmi3GetFMUState(void *c, void **s) { (void)c, (void)s; return ERROR; }
EXPORT int fmi3SetFMUState(void *c, void *s) { (void)c, (void)s; return ERROR; }
EXPORT int fmi3FreeFMUState(void *c, void **s) { (void)c, (void)s; return ERROR; }

EXPORT int fmi3DoStep(void *c, double t, double h, bool no_set_prior, bool *event_handling_needed,
                      bool *terminate_simulation, bool *early_return, double *last_successful_time) {
    (void)no_set_prior;
    Inst *i = c;
    i->y += i->u * h;
    i->t = t + h;
    *event_handling_needed = i->behaviour == 2 && i->t >= 0.5;
    *terminate_simulation = i->behaviour == 1 && i->t >= 0.5;
    *early_return = false;
    *last_successful_time = i->t;
    if (*terminate_simulation && i->log) i->log(i->env, OK, "logStatusWarning", "done at t >= 0.5");
    return OK;
}
