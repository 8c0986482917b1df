/* FMI 2.0 Model Exchange and Co-Simulation API of a test model (see testmodel.h).
 * Headers: fmi2Functions.h as fmpy ships it. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "glue.h"

#define INST ((Instance *)c)

static void fmi2_log(Instance *m, Status status, const char *category, const char *message) {
    const fmi2CallbackFunctions *cb = m->callback;
    char buf[2048];
    size_t k = 0;
    if (!cb || !cb->logger) return;
    /* the FMI 2 logger takes a printf format: a literal '%' is written twice */
    for (const char *p = message; *p && k + 2 < sizeof buf; p++) {
        if (*p == '%') buf[k++] = '%';
        buf[k++] = *p;
    }
    buf[k] = '\0';
    cb->logger(cb->componentEnvironment, m->name, (fmi2Status)status, category, buf);
}

/* a null instance, or a call in a phase that does not allow it (bit mask of phases) */
#define P(x) (1u << (x))
static int refused(fmi2Component c, const char *function, unsigned phases) {
    if (!c) return 1;
    if (!(phases & P(INST->phase))) {
        log_message(INST, ST_ERROR, "%s must not be called in the current state of the FMU", function);
        return 1;
    }
    return 0;
}
#define ANY 0xffffu
#define ME_ONLY(fn) \
    if (INST->mode != MODE_ME) { \
        log_message(INST, ST_ERROR, "%s: a Model Exchange function, this is a Co-Simulation instance", fn); \
        return fmi2Error; \
    }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    INST->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance *m;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    m = instance_new(instanceName, fmuType == fmi2CoSimulation ? MODE_CS : MODE_ME, loggingOn != fmi2False);
    if (!m) return NULL;
    m->callback = malloc(sizeof(fmi2CallbackFunctions)); /* the importer's may not outlive this call */
    if (!m->callback) {
        instance_free(m);
        return NULL;
    }
    memcpy(m->callback, functions, sizeof(fmi2CallbackFunctions));
    m->log = fmi2_log;
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        log_message(m, ST_ERROR, "fmi2Instantiate: GUID %s is not this binary's %s",
                    fmuGUID ? fmuGUID : "(null)", INSTANTIATION_TOKEN);
        instance_free(m);
        return NULL;
    }
    return m;
}

void fmi2FreeInstance(fmi2Component c) { instance_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (refused(c, "fmi2SetupExperiment", P(PHASE_INSTANTIATED))) return fmi2Error;
    INST->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (refused(c, "fmi2EnterInitializationMode", P(PHASE_INSTANTIATED))) return fmi2Error;
    INST->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    if (refused(c, "fmi2ExitInitializationMode", P(PHASE_INIT))) return fmi2Error;
    return (fmi2Status)exit_initialization(INST);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    if (refused(c, "fmi2Terminate", P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_STEP))) return fmi2Error;
    INST->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) return fmi2Error;
    instance_reset(INST);
    return fmi2OK;
}

/* ---- getters and setters ------------------------------------------------------------------ */
static const VarInfo *typed(fmi2Component c, fmi2ValueReference vr, VarType a, VarType b,
                            const char *function) {
    const VarInfo *v = find_var(INST, vr, function);
    if (v && v->type != a && v->type != b) {
        log_message(INST, ST_ERROR, "%s: '%s' (value reference %u) has another type", function, v->name, vr);
        return NULL;
    }
    return v;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    if (refused(c, "fmi2GetReal", ANY)) return fmi2Error;
    evaluate(INST);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_FLOAT64, TY_FLOAT64, "fmi2GetReal");
        if (!v) return fmi2Error;
        value[i] = v->causality == CA_INDEPENDENT ? INST->time : *(const double *)var_data(INST, v);
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    if (refused(c, "fmi2GetInteger", ANY)) return fmi2Error;
    evaluate(INST);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_INT32, TY_ENUMERATION, "fmi2GetInteger");
        if (!v) return fmi2Error;
        value[i] = v->type == TY_INT32 ? *(const int32_t *)var_data(INST, v)
                                       : (fmi2Integer) * (const int64_t *)var_data(INST, v);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    if (refused(c, "fmi2GetBoolean", ANY)) return fmi2Error;
    evaluate(INST);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_BOOLEAN, TY_BOOLEAN, "fmi2GetBoolean");
        if (!v) return fmi2Error;
        value[i] = *(const bool *)var_data(INST, v) ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    if (refused(c, "fmi2GetString", ANY)) return fmi2Error;
    evaluate(INST);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_STRING, TY_STRING, "fmi2GetString");
        if (!v) return fmi2Error;
        value[i] = ((const StringValue *)var_data(INST, v))->text;
    }
    return fmi2OK;
}

#define SETTABLE (P(PHASE_INSTANTIATED) | P(PHASE_INIT) | P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_STEP))

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    if (refused(c, "fmi2SetReal", SETTABLE)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_FLOAT64, TY_FLOAT64, "fmi2SetReal");
        if (!v || !settable(INST, v, "fmi2SetReal")) return fmi2Error;
        *(double *)var_data(INST, v) = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    if (refused(c, "fmi2SetInteger", SETTABLE)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_INT32, TY_ENUMERATION, "fmi2SetInteger");
        if (!v || !settable(INST, v, "fmi2SetInteger")) return fmi2Error;
        if (v->type == TY_INT32) *(int32_t *)var_data(INST, v) = value[i];
        else *(int64_t *)var_data(INST, v) = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    if (refused(c, "fmi2SetBoolean", SETTABLE)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_BOOLEAN, TY_BOOLEAN, "fmi2SetBoolean");
        if (!v || !settable(INST, v, "fmi2SetBoolean")) return fmi2Error;
        *(bool *)var_data(INST, v) = value[i] != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    if (refused(c, "fmi2SetString", SETTABLE)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(c, vr[i], TY_STRING, TY_STRING, "fmi2SetString");
        if (!v || !settable(INST, v, "fmi2SetString")) return fmi2Error;
        if (!value[i] || strlen(value[i]) >= STRING_CAPACITY) {
            log_message(INST, ST_ERROR, "fmi2SetString: '%s' takes a string of at most %d bytes",
                        v->name, STRING_CAPACITY - 1);
            return fmi2Error;
        }
        strcpy(((StringValue *)var_data(INST, v))->text, value[i]);
    }
    return fmi2OK;
}

/* ---- not provided (canGetAndSetFMUstate, canSerializeFMUstate, canInterpolateInputs are false) */
static fmi2Status unsupported(fmi2Component c, const char *function) {
    if (c) log_message(INST, ST_ERROR, "%s is not provided by this FMU", function);
    return fmi2Error;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)s; (void)b; (void)n; return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    if (refused(c, "fmi2GetDirectionalDerivative", P(PHASE_INIT) | P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_STEP)))
        return fmi2Error;
    return (fmi2Status)directional_derivative(INST, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                              dvUnknown, "fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange ------------------------------------------------------------------------- */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    if (refused(c, "fmi2EnterEventMode", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi2Error;
    ME_ONLY("fmi2EnterEventMode");
    INST->phase = PHASE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    if (refused(c, "fmi2NewDiscreteStates", P(PHASE_EVENT))) return fmi2Error;
    ME_ONLY("fmi2NewDiscreteStates");
    event_update(INST);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = INST->ev.terminate ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = INST->ev.states_changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = INST->ev.next_time_defined ? fmi2True : fmi2False;
    info->nextEventTime = INST->ev.next_time_defined ? INST->ev.next_time : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    if (refused(c, "fmi2EnterContinuousTimeMode", P(PHASE_EVENT))) return fmi2Error;
    ME_ONLY("fmi2EnterContinuousTimeMode");
    INST->phase = PHASE_CONT_TIME;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (refused(c, "fmi2CompletedIntegratorStep", P(PHASE_CONT_TIME))) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    if (refused(c, "fmi2SetTime", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi2Error;
    INST->time = time;
    return fmi2OK;
}

static int wrong_size(fmi2Component c, const char *function, size_t n, size_t expected) {
    if (n == expected) return 0;
    log_message(INST, ST_ERROR, "%s: %zu values given, the model has %zu", function, n, expected);
    return 1;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    if (refused(c, "fmi2SetContinuousStates", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi2Error;
    if (wrong_size(c, "fmi2SetContinuousStates", nx, MODEL.n_states)) return fmi2Error;
    if (nx) MODEL.set_states(INST->d, x);
    return fmi2OK;
}

#define EVALUATED (P(PHASE_INIT) | P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_TERMINATED) | P(PHASE_STEP))

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    if (refused(c, "fmi2GetDerivatives", EVALUATED)) return fmi2Error;
    if (wrong_size(c, "fmi2GetDerivatives", nx, MODEL.n_states)) return fmi2Error;
    evaluate(INST);
    if (nx) MODEL.get_derivatives(INST->d, dx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    if (refused(c, "fmi2GetEventIndicators", EVALUATED)) return fmi2Error;
    if (wrong_size(c, "fmi2GetEventIndicators", nz, MODEL.n_event_indicators)) return fmi2Error;
    evaluate(INST);
    if (nz) MODEL.event_indicators(INST, z);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    if (refused(c, "fmi2GetContinuousStates", EVALUATED)) return fmi2Error;
    if (wrong_size(c, "fmi2GetContinuousStates", nx, MODEL.n_states)) return fmi2Error;
    if (nx) MODEL.get_states(INST->d, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    if (refused(c, "fmi2GetNominalsOfContinuousStates", ANY)) return fmi2Error;
    if (wrong_size(c, "fmi2GetNominalsOfContinuousStates", nx, MODEL.n_states)) return fmi2Error;
    if (MODEL.get_nominals) MODEL.get_nominals(INST->d, x_nominal);
    else for (size_t i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ---- Co-Simulation -------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    bool terminated;
    Status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (refused(c, "fmi2DoStep", P(PHASE_STEP))) return fmi2Error;
    s = do_step(INST, currentCommunicationPoint, communicationStepSize, &terminated);
    if (s >= ST_ERROR) return (fmi2Status)s;
    /* FMI 2.0 sec. 4.2.2: a slave that ends the simulation returns Discard, and
     * fmi2GetBooleanStatus(fmi2Terminated) is true */
    return terminated ? fmi2Discard : fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    if (refused(c, "fmi2GetStatus", ANY)) return fmi2Error;
    if (s != fmi2DoStepStatus) return unsupported(c, "fmi2GetStatus for this status kind");
    *value = fmi2OK; /* doStep never runs asynchronously */
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (refused(c, "fmi2GetRealStatus", ANY)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return unsupported(c, "fmi2GetRealStatus for this status kind");
    *value = INST->last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (refused(c, "fmi2GetBooleanStatus", ANY)) return fmi2Error;
    if (s != fmi2Terminated) return unsupported(c, "fmi2GetBooleanStatus for this status kind");
    *value = INST->terminated_by_model ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
