/* FMI 3.0 Model Exchange, Co-Simulation and Scheduled Execution API of a test model (see
 * testmodel.h). Headers: fmi3Functions.h as fmpy ships it. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "glue.h"

#define INST ((Instance *)instance)

typedef struct {
    fmi3LogMessageCallback log;
} Callbacks;

static void fmi3_log(Instance *m, Status status, const char *category, const char *message) {
    const Callbacks *cb = m->callback;
    if (cb && cb->log) cb->log(m->env, (fmi3Status)status, category, message);
}

#define P(x) (1u << (x))
#define ANY 0xffffu
static int refused(fmi3Instance instance, const char *function, unsigned phases) {
    if (!instance) return 1;
    if (!(phases & P(INST->phase))) {
        log_message(INST, ST_ERROR, "%s must not be called in the current state of the FMU", function);
        return 1;
    }
    return 0;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!instance) return fmi3Error;
    INST->logging_on = loggingOn;
    return fmi3OK;
}

static Instance *instantiate(fmi3String name, fmi3String token, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage, Mode mode) {
    Instance *m = instance_new(name, mode, loggingOn);
    Callbacks *cb;
    if (!m) return NULL;
    cb = malloc(sizeof *cb);
    if (!cb) {
        instance_free(m);
        return NULL;
    }
    cb->log = logMessage;
    m->callback = cb;
    m->env = env;
    m->log = fmi3_log;
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        log_message(m, ST_ERROR, "instantiation token %s is not this binary's %s", token ? token : "(null)",
                    INSTANTIATION_TOKEN);
        instance_free(m);
        return NULL;
    }
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, MODE_ME);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *m;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* never used: a step returns at its end or at a termination */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    m = instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, MODE_CS);
    if (m && eventModeUsed) {
        log_message(m, ST_ERROR, "fmi3InstantiateCoSimulation: this FMU has no Event Mode in "
                    "Co-Simulation (hasEventMode is false)");
        instance_free(m);
        return NULL;
    }
    return m;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)resourcePath;
    (void)visible;
    (void)clockUpdate; /* the model has input clocks only */
    (void)lockPreemption;
    (void)unlockPreemption;
    if (!MODEL.clock_tick) return NULL;
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, MODE_SE);
}

void fmi3FreeInstance(fmi3Instance instance) { instance_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (refused(instance, "fmi3EnterInitializationMode", P(PHASE_INSTANTIATED))) return fmi3Error;
    INST->time = startTime;
    INST->phase = PHASE_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    if (refused(instance, "fmi3ExitInitializationMode", P(PHASE_INIT))) return fmi3Error;
    return (fmi3Status)exit_initialization(INST);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (refused(instance, "fmi3EnterEventMode", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi3Error;
    INST->phase = PHASE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    if (refused(instance, "fmi3Terminate", P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_STEP))) return fmi3Error;
    INST->phase = PHASE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!instance) return fmi3Error;
    instance_reset(INST);
    return fmi3OK;
}

/* ---- getters and setters: every element of every variable, in order ------------------------ */
static size_t type_size(VarType t) {
    switch (t) {
    case TY_FLOAT64: return sizeof(double);
    case TY_FLOAT32: return sizeof(float);
    case TY_INT8: case TY_UINT8: return 1;
    case TY_INT16: case TY_UINT16: return 2;
    case TY_INT32: case TY_UINT32: return 4;
    case TY_INT64: case TY_UINT64: case TY_ENUMERATION: return 8;
    case TY_BOOLEAN: case TY_CLOCK: return sizeof(bool);
    case TY_STRING: return sizeof(StringValue);
    case TY_BINARY: return sizeof(BinaryValue);
    }
    return 0;
}

static const VarInfo *typed(fmi3Instance instance, fmi3ValueReference vr, VarType t, const char *function) {
    const VarInfo *v = find_var(INST, vr, function);
    if (v && v->type != t && !(t == TY_INT64 && v->type == TY_ENUMERATION)) {
        log_message(INST, ST_ERROR, "%s: '%s' (value reference %u) has another type", function, v->name, vr);
        return NULL;
    }
    return v;
}

static int count_ok(fmi3Instance instance, const char *function, size_t given, size_t needed) {
    if (given == needed) return 1;
    log_message(INST, ST_ERROR, "%s: %zu values given for variables of %zu elements", function, given, needed);
    return 0;
}

/* do the next variable's elements fit into the nValues given? */
static int fits(fmi3Instance instance, const char *function, size_t k, size_t count, size_t nValues) {
    if (k + count <= nValues) return 1;
    log_message(INST, ST_ERROR, "%s: %zu values given for variables of at least %zu elements", function,
                nValues, k + count);
    return 0;
}

/* numeric and Boolean values: a copy of the elements (the FMI 3 types are the C types) */
static fmi3Status get_plain(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                            void *values, size_t nValues, VarType t, const char *function) {
    size_t k = 0, es = type_size(t);
    if (refused(instance, function, ANY)) return fmi3Error;
    evaluate(INST);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], t, function);
        if (!v) return fmi3Error;
        if (!fits(instance, function, k, v->count, nValues)) return fmi3Error;
        if (v->causality == CA_INDEPENDENT) ((double *)values)[k] = INST->time;
        else memcpy((char *)values + k * es, var_data(INST, v), v->count * es);
        k += v->count;
    }
    return count_ok(instance, function, nValues, k) ? fmi3OK : fmi3Error;
}

static fmi3Status set_plain(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                            const void *values, size_t nValues, VarType t, const char *function) {
    size_t k = 0, es = type_size(t);
    if (refused(instance, function, ANY & ~(P(PHASE_TERMINATED) | P(PHASE_FAILED)))) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], t, function);
        if (!v) return fmi3Error;
        if (!fits(instance, function, k, v->count, nValues)) return fmi3Error;
        const void *src = (const char *)values + k * es;
        if (v->causality == CA_STRUCTURAL) {
            /* the array sizes are compiled into this build: only their own value is accepted */
            if (memcmp(var_data(INST, v), src, v->count * es) != 0) {
                log_message(INST, ST_ERROR, "%s: structural parameter '%s' is fixed in this build of the "
                            "model", function, v->name);
                return fmi3Error;
            }
        } else {
            if (!settable(INST, v, function)) return fmi3Error;
            memcpy(var_data(INST, v), src, v->count * es);
        }
        k += v->count;
    }
    return count_ok(instance, function, nValues, k) ? fmi3OK : fmi3Error;
}

#define PLAIN(T, CT, TAG) \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CT values[], \
                          size_t nValues) { \
        return get_plain(instance, vr, nvr, values, nValues, TAG, "fmi3Get" #T); \
    } \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                          const CT values[], size_t nValues) { \
        return set_plain(instance, vr, nvr, values, nValues, TAG, "fmi3Set" #T); \
    }
PLAIN(Float32, fmi3Float32, TY_FLOAT32)
PLAIN(Float64, fmi3Float64, TY_FLOAT64)
PLAIN(Int8, fmi3Int8, TY_INT8)
PLAIN(UInt8, fmi3UInt8, TY_UINT8)
PLAIN(Int16, fmi3Int16, TY_INT16)
PLAIN(UInt16, fmi3UInt16, TY_UINT16)
PLAIN(Int32, fmi3Int32, TY_INT32)
PLAIN(UInt32, fmi3UInt32, TY_UINT32)
PLAIN(Int64, fmi3Int64, TY_INT64)
PLAIN(UInt64, fmi3UInt64, TY_UINT64)
PLAIN(Boolean, fmi3Boolean, TY_BOOLEAN)

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         fmi3String values[], size_t nValues) {
    size_t k = 0;
    if (refused(instance, "fmi3GetString", ANY)) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], TY_STRING, "fmi3GetString");
        if (!v || !fits(instance, "fmi3GetString", k, v->count, nValues)) return fmi3Error;
        for (size_t e = 0; e < v->count; e++) values[k++] = ((const StringValue *)var_data(INST, v))[e].text;
    }
    return count_ok(instance, "fmi3GetString", nValues, k) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues) {
    size_t k = 0;
    if (refused(instance, "fmi3SetString", ANY & ~(P(PHASE_TERMINATED) | P(PHASE_FAILED)))) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], TY_STRING, "fmi3SetString");
        if (!v || !settable(INST, v, "fmi3SetString")) return fmi3Error;
        if (!fits(instance, "fmi3SetString", k, v->count, nValues)) return fmi3Error;
        for (size_t e = 0; e < v->count; e++, k++) {
            if (!values[k] || strlen(values[k]) >= STRING_CAPACITY) {
                log_message(INST, ST_ERROR, "fmi3SetString: '%s' takes a string of at most %d bytes", v->name,
                            STRING_CAPACITY - 1);
                return fmi3Error;
            }
            strcpy(((StringValue *)var_data(INST, v))[e].text, values[k]);
        }
    }
    return count_ok(instance, "fmi3SetString", nValues, k) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    size_t k = 0;
    if (refused(instance, "fmi3GetBinary", ANY)) return fmi3Error;
    evaluate(INST);
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], TY_BINARY, "fmi3GetBinary");
        if (!v) return fmi3Error;
        if (!fits(instance, "fmi3GetBinary", k, v->count, nValues)) return fmi3Error;
        for (size_t e = 0; e < v->count; e++, k++) {
            const BinaryValue *b = (const BinaryValue *)var_data(INST, v) + e;
            valueSizes[k] = b->size;
            values[k] = b->data;
        }
    }
    return count_ok(instance, "fmi3GetBinary", nValues, k) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    size_t k = 0;
    if (refused(instance, "fmi3SetBinary", ANY & ~(P(PHASE_TERMINATED) | P(PHASE_FAILED)))) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], TY_BINARY, "fmi3SetBinary");
        if (!v || !settable(INST, v, "fmi3SetBinary")) return fmi3Error;
        if (!fits(instance, "fmi3SetBinary", k, v->count, nValues)) return fmi3Error;
        for (size_t e = 0; e < v->count; e++, k++) {
            BinaryValue *b = (BinaryValue *)var_data(INST, v) + e;
            if (valueSizes[k] > BINARY_CAPACITY || (valueSizes[k] && !values[k])) {
                log_message(INST, ST_ERROR, "fmi3SetBinary: '%s' takes at most %d bytes", v->name, BINARY_CAPACITY);
                return fmi3Error;
            }
            b->size = valueSizes[k];
            if (b->size) memcpy(b->data, values[k], b->size);
        }
    }
    return count_ok(instance, "fmi3SetBinary", nValues, k) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    if (refused(instance, "fmi3GetClock", ANY)) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], TY_CLOCK, "fmi3GetClock");
        if (!v) return fmi3Error;
        values[i] = *(const bool *)var_data(INST, v);
    }
    return fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    if (refused(instance, "fmi3SetClock", ANY)) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        const VarInfo *v = typed(instance, vr[i], TY_CLOCK, "fmi3SetClock");
        if (!v) return fmi3Error;
        *(bool *)var_data(INST, v) = values[i];
    }
    return fmi3OK;
}

/* ---- not provided (see the model description's capability flags) --------------------------- */
static fmi3Status unsupported(fmi3Instance instance, const char *function) {
    if (instance) log_message(INST, ST_ERROR, "%s is not provided by this FMU", function);
    return fmi3Error;
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n; return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *s) { (void)s; return unsupported(instance, "fmi3GetFMUState"); }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState s) { (void)s; return unsupported(instance, "fmi3SetFMUState"); }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *s) { (void)s; return unsupported(instance, "fmi3FreeFMUState"); }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState s, size_t *size) {
    (void)s; (void)size; return unsupported(instance, "fmi3SerializedFMUStateSize");
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState s, fmi3Byte b[], size_t size) {
    (void)s; (void)b; (void)size; return unsupported(instance, "fmi3SerializeFMUState");
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte b[], size_t size, fmi3FMUState *s) {
    (void)s; (void)b; (void)size; return unsupported(instance, "fmi3DeserializeFMUState");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { return unsupported(instance, "fmi3ExitConfigurationMode"); }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal (the clock's interval is constant, see the model description)");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts; return unsupported(instance, "fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; return unsupported(instance, "fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals; return unsupported(instance, "fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; return unsupported(instance, "fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts; return unsupported(instance, "fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; return unsupported(instance, "fmi3SetShiftFraction");
}
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterStepMode (no Event Mode in Co-Simulation)");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity) {
    if (refused(instance, "fmi3GetDirectionalDerivative",
                P(PHASE_INIT) | P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_STEP)))
        return fmi3Error;
    if (nSeed != nKnowns || nSensitivity != nUnknowns) { /* every state is a scalar */
        log_message(INST, ST_ERROR, "fmi3GetDirectionalDerivative: %zu seeds for %zu knowns, %zu sensitivities "
                    "for %zu unknowns", nSeed, nKnowns, nSensitivity, nUnknowns);
        return fmi3Error;
    }
    return (fmi3Status)directional_derivative(INST, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity,
                                              "fmi3GetDirectionalDerivative");
}

/* ---- events (Model Exchange) ---------------------------------------------------------------- */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    if (refused(instance, "fmi3EvaluateDiscreteStates", ANY)) return fmi3Error;
    evaluate(INST);
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    if (refused(instance, "fmi3UpdateDiscreteStates", P(PHASE_EVENT))) return fmi3Error;
    event_update(INST);
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = INST->ev.terminate;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = INST->ev.states_changed;
    *nextEventTimeDefined = INST->ev.next_time_defined;
    *nextEventTime = INST->ev.next_time_defined ? INST->ev.next_time : 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    if (refused(instance, "fmi3EnterContinuousTimeMode", P(PHASE_EVENT))) return fmi3Error;
    INST->phase = PHASE_CONT_TIME;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (refused(instance, "fmi3CompletedIntegratorStep", P(PHASE_CONT_TIME))) return fmi3Error;
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    if (refused(instance, "fmi3SetTime", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi3Error;
    INST->time = time;
    return fmi3OK;
}

static int wrong_size(fmi3Instance instance, const char *function, size_t n, size_t expected) {
    if (n == expected) return 0;
    log_message(INST, ST_ERROR, "%s: %zu values given, the model has %zu", function, n, expected);
    return 1;
}

#define EVALUATED (P(PHASE_INIT) | P(PHASE_EVENT) | P(PHASE_CONT_TIME) | P(PHASE_TERMINATED) | P(PHASE_STEP))

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n) {
    if (refused(instance, "fmi3SetContinuousStates", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi3Error;
    if (wrong_size(instance, "fmi3SetContinuousStates", n, MODEL.n_states)) return fmi3Error;
    if (n) MODEL.set_states(INST->d, x);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t n) {
    if (refused(instance, "fmi3GetContinuousStateDerivatives", EVALUATED)) return fmi3Error;
    if (wrong_size(instance, "fmi3GetContinuousStateDerivatives", n, MODEL.n_states)) return fmi3Error;
    evaluate(INST);
    if (n) MODEL.get_derivatives(INST->d, dx);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t n) {
    if (refused(instance, "fmi3GetEventIndicators", EVALUATED)) return fmi3Error;
    if (wrong_size(instance, "fmi3GetEventIndicators", n, MODEL.n_event_indicators)) return fmi3Error;
    evaluate(INST);
    if (n) MODEL.event_indicators(INST, z);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) {
    if (refused(instance, "fmi3GetContinuousStates", EVALUATED)) return fmi3Error;
    if (wrong_size(instance, "fmi3GetContinuousStates", n, MODEL.n_states)) return fmi3Error;
    if (n) MODEL.get_states(INST->d, x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t n) {
    if (refused(instance, "fmi3GetNominalsOfContinuousStates", ANY)) return fmi3Error;
    if (wrong_size(instance, "fmi3GetNominalsOfContinuousStates", n, MODEL.n_states)) return fmi3Error;
    if (MODEL.get_nominals) MODEL.get_nominals(INST->d, nominals);
    else for (size_t i = 0; i < n; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    if (refused(instance, "fmi3GetNumberOfEventIndicators", ANY)) return fmi3Error;
    *n = MODEL.n_event_indicators;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    if (refused(instance, "fmi3GetNumberOfContinuousStates", ANY)) return fmi3Error;
    *n = MODEL.n_states;
    return fmi3OK;
}

/* ---- Co-Simulation and Scheduled Execution -------------------------------------------------- */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    bool terminated;
    Status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (refused(instance, "fmi3DoStep", P(PHASE_STEP)) ) return fmi3Error;
    if (INST->mode != MODE_CS) return unsupported(instance, "fmi3DoStep outside Co-Simulation");
    s = do_step(INST, currentCommunicationPoint, communicationStepSize, &terminated);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = terminated;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = INST->last_successful_time;
    return (fmi3Status)s;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    const VarInfo *v;
    if (refused(instance, "fmi3ActivateModelPartition", P(PHASE_STEP))) return fmi3Error;
    if (INST->mode != MODE_SE) return unsupported(instance, "fmi3ActivateModelPartition outside Scheduled Execution");
    v = typed(instance, clockReference, TY_CLOCK, "fmi3ActivateModelPartition");
    if (!v) return fmi3Error;
    if (activationTime < INST->time) {
        log_message(INST, ST_ERROR, "fmi3ActivateModelPartition: activation at t = %g s is before the last one "
                    "at %g s", activationTime, INST->time);
        return fmi3Error;
    }
    INST->time = activationTime;
    MODEL.clock_tick(INST, clockReference);
    evaluate(INST);
    return fmi3OK;
}
