/* The FMI 3.0 binary: function table, calls and their statuses (FMI 3.0 sec. 2.3, 3, 4). */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "host.h"
#include "platform.h"

typedef struct {
    fmi3InstantiateModelExchangeTYPE *InstantiateModelExchange;
    fmi3InstantiateCoSimulationTYPE *InstantiateCoSimulation;
    fmi3FreeInstanceTYPE *FreeInstance;
    fmi3EnterInitializationModeTYPE *EnterInitializationMode;
    fmi3ExitInitializationModeTYPE *ExitInitializationMode;
    fmi3TerminateTYPE *Terminate;
    fmi3GetFloat32TYPE *GetFloat32; fmi3GetFloat64TYPE *GetFloat64;
    fmi3GetInt8TYPE *GetInt8; fmi3GetUInt8TYPE *GetUInt8; fmi3GetInt16TYPE *GetInt16; fmi3GetUInt16TYPE *GetUInt16;
    fmi3GetInt32TYPE *GetInt32; fmi3GetUInt32TYPE *GetUInt32; fmi3GetInt64TYPE *GetInt64; fmi3GetUInt64TYPE *GetUInt64;
    fmi3GetBooleanTYPE *GetBoolean; fmi3GetStringTYPE *GetString; fmi3GetBinaryTYPE *GetBinary;
    fmi3SetFloat32TYPE *SetFloat32; fmi3SetFloat64TYPE *SetFloat64;
    fmi3SetInt8TYPE *SetInt8; fmi3SetUInt8TYPE *SetUInt8; fmi3SetInt16TYPE *SetInt16; fmi3SetUInt16TYPE *SetUInt16;
    fmi3SetInt32TYPE *SetInt32; fmi3SetUInt32TYPE *SetUInt32; fmi3SetInt64TYPE *SetInt64; fmi3SetUInt64TYPE *SetUInt64;
    fmi3SetBooleanTYPE *SetBoolean; fmi3SetStringTYPE *SetString; fmi3SetBinaryTYPE *SetBinary;
    /* Co-Simulation */
    fmi3DoStepTYPE *DoStep;
    /* Model Exchange */
    fmi3EnterEventModeTYPE *EnterEventMode;
    fmi3UpdateDiscreteStatesTYPE *UpdateDiscreteStates;
    fmi3EnterContinuousTimeModeTYPE *EnterContinuousTimeMode;
    fmi3CompletedIntegratorStepTYPE *CompletedIntegratorStep;
    fmi3SetTimeTYPE *SetTime;
    fmi3SetContinuousStatesTYPE *SetContinuousStates;
    fmi3GetContinuousStatesTYPE *GetContinuousStates;
    fmi3GetContinuousStateDerivativesTYPE *GetContinuousStateDerivatives;
    fmi3GetEventIndicatorsTYPE *GetEventIndicators;
    fmi3GetNominalsOfContinuousStatesTYPE *GetNominalsOfContinuousStates;
    fmi3GetNumberOfContinuousStatesTYPE *GetNumberOfContinuousStates;
    fmi3GetNumberOfEventIndicatorsTYPE *GetNumberOfEventIndicators;
} Fmi3;

#define F3(f) ((Fmi3 *)(f)->fn)

static HostStatus status(fmi3Status s) { return s <= fmi3Fatal ? (HostStatus)s : HS_ERROR; }

static void logger(fmi3InstanceEnvironment env, fmi3Status st, fmi3String category, fmi3String message) {
    Fmu *f = env;
    (void)category;
    if (f && (int)status(st) < f->log_level) return;
    fprintf(stderr, "[%s] %s: %s\n", status_name(status(st)), f && f->md->model_name ? f->md->model_name : "",
            message ? message : "");
}

static int load(Fmu *f, char *err, size_t n) {
    const char *id = f->interface == IF_CS ? f->md->cs_id : f->md->me_id;
    Fmi3 *t = calloc(1, sizeof *t);
    if (!t) return -1;
    f->fn = t;
    if (!(f->lib = load_binary(f->dir, PLATFORM3, id, err, n))) return -1;
#define SYM(name, required) \
    do { \
        *(void **)(&t->name) = dlsym(f->lib, "fmi3" #name); \
        if ((required) && !t->name) { snprintf(err, n, "the binary does not export fmi3" #name); return -1; } \
    } while (0)
    bool cs = f->interface == IF_CS, me = !cs;
    SYM(InstantiateModelExchange, me); SYM(InstantiateCoSimulation, cs); SYM(FreeInstance, 1);
    SYM(EnterInitializationMode, 1); SYM(ExitInitializationMode, 1); SYM(Terminate, 1);
    SYM(GetFloat32, 1); SYM(GetFloat64, 1); SYM(GetInt8, 1); SYM(GetUInt8, 1); SYM(GetInt16, 1);
    SYM(GetUInt16, 1); SYM(GetInt32, 1); SYM(GetUInt32, 1); SYM(GetInt64, 1); SYM(GetUInt64, 1);
    SYM(GetBoolean, 1); SYM(GetString, 1); SYM(GetBinary, 1);
    SYM(SetFloat32, 1); SYM(SetFloat64, 1); SYM(SetInt8, 1); SYM(SetUInt8, 1); SYM(SetInt16, 1);
    SYM(SetUInt16, 1); SYM(SetInt32, 1); SYM(SetUInt32, 1); SYM(SetInt64, 1); SYM(SetUInt64, 1);
    SYM(SetBoolean, 1); SYM(SetString, 1); SYM(SetBinary, 1);
    SYM(DoStep, cs);
    SYM(EnterEventMode, me); SYM(UpdateDiscreteStates, me); SYM(EnterContinuousTimeMode, me);
    SYM(CompletedIntegratorStep, me); SYM(SetTime, me); SYM(SetContinuousStates, me);
    SYM(GetContinuousStates, me); SYM(GetContinuousStateDerivatives, me); SYM(GetEventIndicators, me);
    SYM(GetNominalsOfContinuousStates, me); SYM(GetNumberOfContinuousStates, me);
    SYM(GetNumberOfEventIndicators, me);
#undef SYM
    return 0;
}

static HostStatus instantiate(Fmu *f) {
    Fmi3 *t = F3(f);
    char path[8192];
    fmi3Boolean log = f->log_level == 0;
    snprintf(path, sizeof path, "%s/resources/", f->dir); /* FMI 3: a path with a trailing separator */
    if (f->interface == IF_CS) {
        f->last_function = "fmi3InstantiateCoSimulation";
        f->instance = t->InstantiateCoSimulation(f->md->cs_id, f->md->token, path, fmi3False, log,
                                                 fmi3False /* no event mode */, fmi3False /* no early return */,
                                                 NULL, 0, f, logger, NULL);
    } else {
        f->last_function = "fmi3InstantiateModelExchange";
        f->instance = t->InstantiateModelExchange(f->md->me_id, f->md->token, path, fmi3False, log, f, logger);
    }
    return f->instance ? HS_OK : HS_ERROR;
}

#define CALL(name, ...) (f->last_function = "fmi3" #name, status(F3(f)->name(f->instance, __VA_ARGS__)))
#define CALL0(name) (f->last_function = "fmi3" #name, status(F3(f)->name(f->instance)))

static HostStatus enter_initialization(Fmu *f, double t0, double t1, double tol, bool tol_defined) {
    return CALL(EnterInitializationMode, tol_defined, tol, t0, fmi3True, t1);
}

static HostStatus exit_initialization(Fmu *f) { return CALL0(ExitInitializationMode); }

/* numeric and Boolean values through a typed buffer of count elements */
#define NUMERIC(T, CT, FIELD, FN) \
    case VT_##T: { \
        CT *b = calloc(n ? n : 1, sizeof(CT)); \
        if (!b) return HS_ERROR; \
        if (setting) { \
            for (size_t k = 0; k < n; k++) b[k] = (CT)c[k].FIELD; \
            s = CALL(Set##FN, &vr, 1, b, n); \
        } else { \
            s = CALL(Get##FN, &vr, 1, b, n); \
            for (size_t k = 0; k < n; k++) c[k].FIELD = b[k]; \
        } \
        free(b); \
        return s; \
    }

static HostStatus transfer(Fmu *f, const Variable *v, Cell *c, bool setting) {
    const fmi3ValueReference vr = v->vr;
    const size_t n = v->count;
    HostStatus s;
    switch (v->type) {
        NUMERIC(FLOAT64, fmi3Float64, f, Float64)
        NUMERIC(FLOAT32, fmi3Float32, f, Float32)
        NUMERIC(INT8, fmi3Int8, i, Int8)
        NUMERIC(UINT8, fmi3UInt8, u, UInt8)
        NUMERIC(INT16, fmi3Int16, i, Int16)
        NUMERIC(UINT16, fmi3UInt16, u, UInt16)
        NUMERIC(INT32, fmi3Int32, i, Int32)
        NUMERIC(UINT32, fmi3UInt32, u, UInt32)
        NUMERIC(INT64, fmi3Int64, i, Int64)
        NUMERIC(UINT64, fmi3UInt64, u, UInt64)
        NUMERIC(ENUMERATION, fmi3Int64, i, Int64)
        NUMERIC(BOOLEAN, fmi3Boolean, b, Boolean)
    case VT_STRING: {
        fmi3String *b = calloc(n ? n : 1, sizeof *b);
        if (!b) return HS_ERROR;
        if (setting) {
            for (size_t k = 0; k < n; k++) b[k] = c[k].s ? c[k].s : "";
            s = CALL(SetString, &vr, 1, b, n);
        } else {
            s = CALL(GetString, &vr, 1, b, n);
            for (size_t k = 0; k < n; k++) {
                free(c[k].s);
                c[k].s = b[k] ? strdup(b[k]) : NULL;
            }
        }
        free(b);
        return s;
    }
    case VT_BINARY: {
        fmi3Binary *b = calloc(n ? n : 1, sizeof *b);
        size_t *size = calloc(n ? n : 1, sizeof *size);
        if (!b || !size) { free(b); free(size); return HS_ERROR; }
        if (setting) {
            for (size_t k = 0; k < n; k++) { b[k] = (const fmi3Byte *)c[k].s; size[k] = c[k].size; }
            s = CALL(SetBinary, &vr, 1, size, b, n);
        } else {
            s = CALL(GetBinary, &vr, 1, size, b, n);
            for (size_t k = 0; k < n && s < HS_ERROR; k++) {
                free(c[k].s);
                c[k].s = malloc(size[k] ? size[k] : 1);
                if (c[k].s && size[k]) memcpy(c[k].s, b[k], size[k]);
                c[k].size = size[k];
            }
        }
        free(b);
        free(size);
        return s;
    }
    default:
        return HS_ERROR; /* a Clock is neither set nor read here */
    }
}

static HostStatus set(Fmu *f, const Variable *v, const Cell *c) { return transfer(f, v, (Cell *)c, true); }
static HostStatus get(Fmu *f, const Variable *v, Cell *c) { return transfer(f, v, c, false); }

static HostStatus do_step(Fmu *f, double t, double h, bool *terminate, double *t_last) {
    fmi3Boolean event = fmi3False, term = fmi3False, early = fmi3False;
    fmi3Float64 last = t + h;
    HostStatus s = CALL(DoStep, t, h, fmi3True, &event, &term, &early, &last);
    *terminate = term;
    *t_last = (term || early) ? last : t + h;
    return s;
}

static HostStatus enter_event_mode(Fmu *f) { return CALL0(EnterEventMode); }

static HostStatus update_discrete_states(Fmu *f, bool *again, EventResult *r) {
    fmi3Boolean a = fmi3False, term = fmi3False, nom = fmi3False, val = fmi3False, def = fmi3False;
    fmi3Float64 next = 0.0;
    HostStatus s = CALL(UpdateDiscreteStates, &a, &term, &nom, &val, &def, &next);
    *again = a;
    r->terminate = term;
    r->nominals_changed = nom;
    r->states_changed = val;
    r->next_time_defined = def;
    r->next_time = next;
    return s;
}

static HostStatus enter_continuous_time_mode(Fmu *f) { return CALL0(EnterContinuousTimeMode); }

static HostStatus completed_integrator_step(Fmu *f, bool *enter_event, bool *terminate) {
    fmi3Boolean e = fmi3False, t = fmi3False;
    HostStatus s = CALL(CompletedIntegratorStep, fmi3True, &e, &t);
    *enter_event = e;
    *terminate = t;
    return s;
}

static HostStatus set_time(Fmu *f, double t) { return CALL(SetTime, t); }
static HostStatus set_states(Fmu *f, const double *x, size_t n) { return CALL(SetContinuousStates, x, n); }
static HostStatus get_states(Fmu *f, double *x, size_t n) { return CALL(GetContinuousStates, x, n); }
static HostStatus get_derivatives(Fmu *f, double *dx, size_t n) { return CALL(GetContinuousStateDerivatives, dx, n); }
static HostStatus get_event_indicators(Fmu *f, double *z, size_t n) { return CALL(GetEventIndicators, z, n); }
static HostStatus get_nominals(Fmu *f, double *x, size_t n) { return CALL(GetNominalsOfContinuousStates, x, n); }

static HostStatus sizes(Fmu *f, size_t *n_states, size_t *n_event_indicators) {
    HostStatus s = CALL(GetNumberOfContinuousStates, n_states);
    return s >= HS_ERROR ? s : CALL(GetNumberOfEventIndicators, n_event_indicators);
}

static HostStatus terminate(Fmu *f) { return CALL0(Terminate); }

static void free_instance(Fmu *f) {
    if (f->instance) F3(f)->FreeInstance(f->instance);
    f->instance = NULL;
}

const FmuApi FMI3_API = {
    load, instantiate, enter_initialization, exit_initialization, set, get, do_step,
    enter_event_mode, update_discrete_states, enter_continuous_time_mode, completed_integrator_step,
    set_time, set_states, get_states, get_derivatives, get_event_indicators, get_nominals, sizes,
    terminate, free_instance,
};
