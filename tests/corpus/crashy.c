/* "Crashy": a minimal FMI 2.0 Co-Simulation FMU that misbehaves on purpose, for the
 * isolation tests (tests/test_hardening_isolation.py). Built at test time by
 * tests/corpus/__init__.py; never committed as a binary.
 *
 *   input  u [1]        integrated:  x(t + h) = x(t) + u h
 *   output x [1]        the integral
 *   output y [1]        = x, or NaN/Inf (mode 4/5) from step fail_step on
 *   output n [1]        number of completed doStep calls
 *   parameter mode      0 fine, 1 NULL dereference (SIGSEGV), 2 abort() (SIGABRT),
 *                       3 endless loop (hang), 4 y = NaN, 5 y = +Inf, 6 exit(3),
 *                       7 print a message to stderr, then abort(),
 *                       8 NULL dereference in fmi2ExitInitializationMode
 *   parameter fail_step the doStep call (0-based) that misbehaves
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

enum { VR_MODE = 0, VR_FAIL, VR_U, VR_X, VR_Y, VR_N, NVR };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    double v[NVR];
} Inst;

static volatile int forever = 1;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Inst *s = calloc(1, sizeof(Inst));
    if (!s) return NULL;
    s->cb = *cb;
    strncpy(s->name, name, 63);
    s->v[VR_FAIL] = 1e9;
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *s = c;
    if ((int)s->v[VR_MODE] == 8) { volatile double *p = NULL; s->v[VR_X] = *p; }
    s->v[VR_Y] = s->v[VR_X];
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c;
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] >= NVR) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] >= NVR) return fmi2Error; s->v[vr[i]] = value[i]; }
    return fmi2OK;
}
#include "fmi2_unsupported.inc"
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { return fmi2Error; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean nosp) {
    Inst *s = c;
    int mode = (int)s->v[VR_MODE];
    if (s->v[VR_N] >= s->v[VR_FAIL]) {
        switch (mode) {
        case 1: { volatile double *p = NULL; s->v[VR_X] = *p; break; }  /* SIGSEGV */
        case 2: abort();
        case 3: while (forever) { s->v[VR_X] += 0.0; } break;            /* hangs */
        case 6: exit(3);
        case 7:
            fprintf(stderr, "crashy: internal inconsistency at t=%g, giving up\n", t);
            fflush(stderr);
            abort();
        default: break;
        }
    }
    s->v[VR_X] += s->v[VR_U] * h;
    s->v[VR_Y] = s->v[VR_X];
    if (s->v[VR_N] >= s->v[VR_FAIL]) {
        if (mode == 4) s->v[VR_Y] = NAN;
        if (mode == 5) s->v[VR_Y] = INFINITY;
    }
    s->v[VR_N] += 1;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return fmi2Error; }
