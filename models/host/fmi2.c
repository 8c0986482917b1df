/* The FMI 2.0 binary: function table, calls and their statuses (FMI 2.0 sec. 2.1, 3.2, 4.2). */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host.h"
#include "platform.h"

typedef struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    /* Co-Simulation */
    fmi2DoStepTYPE *DoStep;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    /* Model Exchange */
    fmi2EnterEventModeTYPE *EnterEventMode;
    fmi2NewDiscreteStatesTYPE *NewDiscreteStates;
    fmi2EnterContinuousTimeModeTYPE *EnterContinuousTimeMode;
    fmi2CompletedIntegratorStepTYPE *CompletedIntegratorStep;
    fmi2SetTimeTYPE *SetTime;
    fmi2SetContinuousStatesTYPE *SetContinuousStates;
    fmi2GetContinuousStatesTYPE *GetContinuousStates;
    fmi2GetDerivativesTYPE *GetDerivatives;
    fmi2GetEventIndicatorsTYPE *GetEventIndicators;
    fmi2GetNominalsOfContinuousStatesTYPE *GetNominalsOfContinuousStates;
    fmi2CallbackFunctions cb; /* must outlive the instance */
} Fmi2;

#define F2(f) ((Fmi2 *)(f)->fn)

static HostStatus status(fmi2Status s) { return s <= fmi2Fatal ? (HostStatus)s : HS_ERROR; /* Pending */ }

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String category,
                   fmi2String message, ...) {
    Fmu *f = env;
    char buf[8192];
    va_list ap;
    (void)category;
    if (f && (int)status(st) < f->log_level) return;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message ? message : "", ap);
    va_end(ap);
    fprintf(stderr, "[%s] %s: %s\n", status_name(status(st)), name ? name : "", buf);
}

static int load(Fmu *f, char *err, size_t n) {
    const char *id = f->interface == IF_CS ? f->md->cs_id : f->md->me_id;
    Fmi2 *t = calloc(1, sizeof *t);
    if (!t) return -1;
    f->fn = t;
    if (!(f->lib = load_binary(f->dir, PLATFORM2, id, err, n))) return -1;
#define SYM(name, required) \
    do { \
        *(void **)(&t->name) = dlsym(f->lib, "fmi2" #name); \
        if ((required) && !t->name) { snprintf(err, n, "the binary does not export fmi2" #name); return -1; } \
    } while (0)
    SYM(Instantiate, 1); SYM(FreeInstance, 1); SYM(SetupExperiment, 1);
    SYM(EnterInitializationMode, 1); SYM(ExitInitializationMode, 1); SYM(Terminate, 1);
    SYM(GetReal, 1); SYM(GetInteger, 1); SYM(GetBoolean, 1); SYM(GetString, 1);
    SYM(SetReal, 1); SYM(SetInteger, 1); SYM(SetBoolean, 1); SYM(SetString, 1);
    bool cs = f->interface == IF_CS, me = !cs;
    SYM(DoStep, cs); SYM(GetBooleanStatus, 0); SYM(GetRealStatus, 0);
    SYM(EnterEventMode, me); SYM(NewDiscreteStates, me); SYM(EnterContinuousTimeMode, me);
    SYM(CompletedIntegratorStep, me); SYM(SetTime, me); SYM(SetContinuousStates, me);
    SYM(GetContinuousStates, me); SYM(GetDerivatives, me); SYM(GetEventIndicators, me);
    SYM(GetNominalsOfContinuousStates, me);
#undef SYM
    return 0;
}

static HostStatus instantiate(Fmu *f) {
    Fmi2 *t = F2(f);
    char uri[8192];
    resource_uri(f->dir, uri, sizeof uri);
    t->cb.logger = logger;
    t->cb.allocateMemory = calloc;
    t->cb.freeMemory = free;
    t->cb.stepFinished = NULL;
    t->cb.componentEnvironment = f;
    f->last_function = "fmi2Instantiate";
    f->instance = t->Instantiate(f->interface == IF_CS ? f->md->cs_id : f->md->me_id,
                                 f->interface == IF_CS ? fmi2CoSimulation : fmi2ModelExchange, f->md->token, uri,
                                 &t->cb, fmi2False, f->log_level == 0 ? fmi2True : fmi2False);
    return f->instance ? HS_OK : HS_ERROR;
}

#define CALL(name, ...) (f->last_function = "fmi2" #name, status(F2(f)->name(f->instance, __VA_ARGS__)))
#define CALL0(name) (f->last_function = "fmi2" #name, status(F2(f)->name(f->instance)))

static HostStatus enter_initialization(Fmu *f, double t0, double t1, double tol, bool tol_defined) {
    HostStatus s = CALL(SetupExperiment, tol_defined ? fmi2True : fmi2False, tol, t0, fmi2True, t1);
    return s >= HS_ERROR ? s : CALL0(EnterInitializationMode);
}

static HostStatus exit_initialization(Fmu *f) { return CALL0(ExitInitializationMode); }

static HostStatus set(Fmu *f, const Variable *v, const Cell *c) {
    const fmi2ValueReference vr = v->vr;
    switch (v->type) {
    case VT_FLOAT64: { fmi2Real x = c->f; return CALL(SetReal, &vr, 1, &x); }
    case VT_INT32: case VT_ENUMERATION: { fmi2Integer x = (fmi2Integer)c->i; return CALL(SetInteger, &vr, 1, &x); }
    case VT_BOOLEAN: { fmi2Boolean x = c->b ? fmi2True : fmi2False; return CALL(SetBoolean, &vr, 1, &x); }
    case VT_STRING: { fmi2String x = c->s ? c->s : ""; return CALL(SetString, &vr, 1, &x); }
    default: return HS_ERROR;
    }
}

static HostStatus get(Fmu *f, const Variable *v, Cell *c) {
    const fmi2ValueReference vr = v->vr;
    HostStatus s = HS_ERROR;
    switch (v->type) {
    case VT_FLOAT64: { fmi2Real x = 0; s = CALL(GetReal, &vr, 1, &x); c->f = x; break; }
    case VT_INT32: case VT_ENUMERATION: { fmi2Integer x = 0; s = CALL(GetInteger, &vr, 1, &x); c->i = x; break; }
    case VT_BOOLEAN: { fmi2Boolean x = 0; s = CALL(GetBoolean, &vr, 1, &x); c->b = x != fmi2False; break; }
    case VT_STRING: {
        fmi2String x = NULL;
        s = CALL(GetString, &vr, 1, &x);
        free(c->s);
        c->s = x ? strdup(x) : NULL;
        break;
    }
    default: break;
    }
    return s;
}

static HostStatus do_step(Fmu *f, double t, double h, bool *terminate, double *t_last) {
    Fmi2 *fn = F2(f);
    HostStatus s = CALL(DoStep, t, h, fmi2True);
    *terminate = false;
    *t_last = t + h;
    if (s == HS_DISCARD && fn->GetBooleanStatus) {
        /* FMI 2.0 sec. 4.2.3: Discard with fmi2Terminated = the slave ends the simulation */
        fmi2Boolean terminated = fmi2False;
        if (fn->GetBooleanStatus(f->instance, fmi2Terminated, &terminated) == fmi2OK && terminated) {
            fmi2Real last;
            *terminate = true;
            if (fn->GetRealStatus && fn->GetRealStatus(f->instance, fmi2LastSuccessfulTime, &last) == fmi2OK)
                *t_last = last;
            return HS_OK;
        }
    }
    f->last_function = "fmi2DoStep";
    return s;
}

static HostStatus enter_event_mode(Fmu *f) { return CALL0(EnterEventMode); }

static HostStatus update_discrete_states(Fmu *f, bool *again, EventResult *r) {
    fmi2EventInfo e;
    memset(&e, 0, sizeof e);
    HostStatus s = CALL(NewDiscreteStates, &e);
    *again = e.newDiscreteStatesNeeded != fmi2False;
    r->terminate = e.terminateSimulation != fmi2False;
    r->states_changed = e.valuesOfContinuousStatesChanged != fmi2False;
    r->nominals_changed = e.nominalsOfContinuousStatesChanged != fmi2False;
    r->next_time_defined = e.nextEventTimeDefined != fmi2False;
    r->next_time = e.nextEventTime;
    return s;
}

static HostStatus enter_continuous_time_mode(Fmu *f) { return CALL0(EnterContinuousTimeMode); }

static HostStatus completed_integrator_step(Fmu *f, bool *enter_event, bool *terminate) {
    fmi2Boolean e = fmi2False, t = fmi2False;
    HostStatus s = CALL(CompletedIntegratorStep, fmi2True, &e, &t);
    *enter_event = e != fmi2False;
    *terminate = t != fmi2False;
    return s;
}

static HostStatus set_time(Fmu *f, double t) { return CALL(SetTime, t); }
static HostStatus set_states(Fmu *f, const double *x, size_t n) { return CALL(SetContinuousStates, x, n); }
static HostStatus get_states(Fmu *f, double *x, size_t n) { return CALL(GetContinuousStates, x, n); }
static HostStatus get_derivatives(Fmu *f, double *dx, size_t n) { return CALL(GetDerivatives, dx, n); }
static HostStatus get_event_indicators(Fmu *f, double *z, size_t n) { return CALL(GetEventIndicators, z, n); }
static HostStatus get_nominals(Fmu *f, double *x, size_t n) { return CALL(GetNominalsOfContinuousStates, x, n); }

static HostStatus sizes(Fmu *f, size_t *n_states, size_t *n_event_indicators) {
    *n_states = f->md->n_states_md;
    *n_event_indicators = f->md->n_event_indicators_md;
    return HS_OK;
}

static HostStatus terminate(Fmu *f) { return CALL0(Terminate); }

static void free_instance(Fmu *f) {
    if (f->instance) F2(f)->FreeInstance(f->instance);
    f->instance = NULL;
}

const FmuApi FMI2_API = {
    load, instantiate, enter_initialization, exit_initialization, set, get, do_step,
    enter_event_mode, update_discrete_states, enter_continuous_time_mode, completed_integrator_step,
    set_time, set_states, get_states, get_derivatives, get_event_indicators, get_nominals, sizes,
    terminate, free_instance,
};
