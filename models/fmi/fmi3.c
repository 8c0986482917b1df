/* FMI 3.0 entry points (Co-Simulation and Model Exchange) over the model-independent
 * instance in instance.c. Headers: fmi3Functions.h from an installed package (fmpy).
 * The model has Float64 and Boolean variables only; the other types, clocks and
 * Scheduled Execution answer with an error that says so. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model_api.h"

#define INST ((ModelInstance *)instance)

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Fmi3Logger;

static void fmi3_log(ModelInstance *m, Status status, const char *category, const char *message) {
    Fmi3Logger *lg = (Fmi3Logger *)m->fmi_logger;
    if (lg && lg->log) lg->log(lg->env, (fmi3Status)status, category, message);
}

#define P(x) (1 << (x))
#define RUNNING (P(PHASE_INSTANTIATED) | P(PHASE_INIT) | P(PHASE_STEP) | P(PHASE_EVENT) | \
                 P(PHASE_CONT_TIME) | P(PHASE_TERMINATED))
/* after an error: values may be read for diagnostics, a saved FMU state restored */
#define READABLE (RUNNING | P(PHASE_FAILED))

/* Error and Fatal put the instance in the error state (FMI 3.0, 3.1 state machine): from
 * there only getters (diagnostics), fmi3SetFMUState, fmi3Reset and fmi3FreeInstance. */
static fmi3Status fail(fmi3Instance instance, Status s) {
    if (instance && s >= ST_ERROR) INST->s.phase = PHASE_FAILED;
    return (fmi3Status)s;
}

static int invalid(fmi3Instance instance, const char *function, int allowed_phases) {
    if (!instance) return 1;
    if (!(allowed_phases & (1 << INST->s.phase))) {
        log_error(INST, "%s must not be called in the current state of the FMU", function);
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
    INST->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

static fmi3Instance instantiate(fmi3String instanceName, InterfaceType type,
                                fmi3String instantiationToken, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage) {
    ModelInstance *m = instance_new(instanceName, type, loggingOn);
    Fmi3Logger *lg;
    if (!m) return NULL;
    lg = (Fmi3Logger *)malloc(sizeof(Fmi3Logger));
    if (!lg) {
        instance_free(m);
        return NULL;
    }
    lg->env = env;
    lg->log = logMessage;
    m->fmi_logger = lg;
    m->log = fmi3_log;
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        log_error(m, "fmi3Instantiate: instantiationToken %s does not match this binary (%s)",
                  instantiationToken ? instantiationToken : "(null)", INSTANTIATION_TOKEN);
        free(lg);
        instance_free(m);
        return NULL;
    }
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
    return instantiate(instanceName, INTERFACE_ME, instantiationToken, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        /* no events: the flag is accepted and the FMU simply never requests event mode */
    }
    return instantiate(instanceName, INTERFACE_CS, instantiationToken, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: Scheduled Execution is not provided");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    free(INST->fmi_logger);
    instance_free(INST);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (invalid(instance, "fmi3EnterInitializationMode", P(PHASE_INSTANTIATED))) return fmi3Error;
    INST->s.time = startTime;
    INST->s.phase = PHASE_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Status s;
    if (invalid(instance, "fmi3ExitInitializationMode", P(PHASE_INIT))) return fmi3Error;
    s = instance_exit_initialization(INST);
    if (s >= ST_ERROR) return fail(instance, s);
    INST->s.phase = INST->type == INTERFACE_CS ? PHASE_STEP : PHASE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (invalid(instance, "fmi3EnterEventMode", P(PHASE_STEP) | P(PHASE_EVENT) | P(PHASE_CONT_TIME)))
        return fmi3Error;
    INST->s.phase = PHASE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    if (invalid(instance, "fmi3Terminate", P(PHASE_STEP) | P(PHASE_EVENT) | P(PHASE_CONT_TIME)))
        return fmi3Error;
    INST->s.phase = PHASE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!instance) return fmi3Error;
    instance_reset(INST);
    return fmi3OK;
}

/* ---- Float64 and Boolean ------------------------------------------------------------ */
/* Checks the value references (known, of this type) and that nValues is the number of
 * values they move (an array moves all its elements, row-major). */
static int check_type(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, int type,
                      size_t n_values, const char *function) {
    size_t i, total = 0;
    if (n > 0 && !vr) {
        log_error(INST, "%s: null value reference array", function);
        return 1;
    }
    for (i = 0; i < n; ++i) {
        if (vr[i] == VR_time && type == TYPE_REAL) {
            ++total;
            continue;
        }
        if (vr[i] >= N_VR || VAR_NAME[vr[i]] == NULL || VAR_VR_SIZE[vr[i]] == 0 ||
            VAR_TYPE[vr[i]] != type) {
            log_error(INST, "%s: value reference %u is not a %s variable", function, vr[i],
                      type == TYPE_REAL ? "Float64" : "Boolean");
            return 1;
        }
        total += VAR_VR_SIZE[vr[i]];
    }
    if (total != n_values) {
        log_error(INST, "%s: %u values for %u value references that hold %u values", function,
                  (unsigned)n_values, (unsigned)n, (unsigned)total);
        return 1;
    }
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    size_t i, pos = 0;
    Status s;
    if (invalid(instance, "fmi3GetFloat64", READABLE)) return fmi3Error;
    if ((nValues > 0 && !values) ||
        check_type(instance, valueReferences, nValueReferences, TYPE_REAL, nValues,
                   "fmi3GetFloat64"))
        return fail(instance, ST_ERROR);
    for (i = 0; i < nValueReferences; ++i) {
        const fmi3ValueReference r = valueReferences[i];
        if (r == VR_time) {
            values[pos++] = INST->s.time;
            continue;
        }
        s = instance_get_slots(INST, r, VAR_VR_SIZE[r], &values[pos], "fmi3GetFloat64");
        if (s != ST_OK) return fail(instance, s);
        pos += VAR_VR_SIZE[r];
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    size_t i, pos = 0;
    if (invalid(instance, "fmi3SetFloat64", RUNNING)) return fmi3Error;
    if (nValues > 0 && (!values || !valueReferences)) {
        log_error(INST, "fmi3SetFloat64: %u values for %u value references, or a null array",
                  (unsigned)nValues, (unsigned)nValueReferences);
        return fail(instance, ST_ERROR);
    }
    for (i = 0; i < nValueReferences; ++i) {
        if (valueReferences[i] == VR_time) {
            log_error(INST, "fmi3SetFloat64: time (value reference 0) cannot be set");
            return fail(instance, ST_ERROR);
        }
    }
    if (check_type(instance, valueReferences, nValueReferences, TYPE_REAL, nValues,
                   "fmi3SetFloat64"))
        return fail(instance, ST_ERROR);
    for (i = 0; i < nValueReferences; ++i) {
        const fmi3ValueReference r = valueReferences[i];
        Status s = instance_set_slots(INST, r, VAR_VR_SIZE[r], &values[pos], "fmi3SetFloat64");
        if (s != ST_OK) return fail(instance, s);
        pos += VAR_VR_SIZE[r];
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    size_t i, j, pos = 0;
    if (invalid(instance, "fmi3GetBoolean", READABLE)) return fmi3Error;
    if ((nValues > 0 && !values) ||
        check_type(instance, valueReferences, nValueReferences, TYPE_BOOLEAN, nValues,
                   "fmi3GetBoolean"))
        return fail(instance, ST_ERROR);
    for (i = 0; i < nValueReferences; ++i) {
        const fmi3ValueReference r = valueReferences[i];
        for (j = 0; j < VAR_VR_SIZE[r]; ++j) values[pos++] = INST->s.v[r + j] != 0.0;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    size_t i, j, pos = 0;
    if (invalid(instance, "fmi3SetBoolean", RUNNING)) return fmi3Error;
    if ((nValues > 0 && !values) ||
        check_type(instance, valueReferences, nValueReferences, TYPE_BOOLEAN, nValues,
                   "fmi3SetBoolean"))
        return fail(instance, ST_ERROR);
    for (i = 0; i < nValueReferences; ++i) {
        const fmi3ValueReference r = valueReferences[i];
        for (j = 0; j < VAR_VR_SIZE[r]; ++j) {
            const double x = values[pos++] ? 1.0 : 0.0;
            Status s = instance_set_slots(INST, r + (unsigned)j, 1, &x, "fmi3SetBoolean");
            if (s != ST_OK) return fail(instance, s);
        }
    }
    return fmi3OK;
}

/* ---- types the model does not have ------------------------------------------------------ */
static fmi3Status no_such_type(fmi3Instance instance, size_t n, const fmi3ValueReference vr[],
                               const char *function) {
    if (!instance) return fmi3Error;
    if (n == 0) return fmi3OK;
    log_error(INST, "%s: value reference %u: the model has no variable of this type", function,
              vr[0]);
    return fmi3Error;
}

#define NO_TYPE_GET(T)                                                                          \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],    \
                          size_t nValueReferences, fmi3##T values[], size_t nValues) {          \
        (void)values;                                                                           \
        (void)nValues;                                                                          \
        return no_such_type(instance, nValueReferences, valueReferences, "fmi3Get" #T);         \
    }                                                                                           \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],    \
                          size_t nValueReferences, const fmi3##T values[], size_t nValues) {    \
        (void)values;                                                                           \
        (void)nValues;                                                                          \
        return no_such_type(instance, nValueReferences, valueReferences, "fmi3Set" #T);         \
    }

NO_TYPE_GET(Float32)
NO_TYPE_GET(Int8)
NO_TYPE_GET(UInt8)
NO_TYPE_GET(Int16)
NO_TYPE_GET(UInt16)
NO_TYPE_GET(Int32)
NO_TYPE_GET(UInt32)
NO_TYPE_GET(Int64)
NO_TYPE_GET(UInt64)
NO_TYPE_GET(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_such_type(instance, nValueReferences, valueReferences, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_such_type(instance, nValueReferences, valueReferences, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, nValueReferences, valueReferences, "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, nValueReferences, valueReferences, "fmi3SetClock");
}

/* ---- dependencies, derivatives, configuration, clocks: not provided ----------------------- */
static fmi3Status not_provided(fmi3Instance instance, const char *function) {
    if (instance) log_error(INST, "%s is not provided by this FMU", function);
    return fmi3Error;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return not_provided(instance, "fmi3GetNumberOfVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return not_provided(instance, "fmi3GetVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return not_provided(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return not_provided(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return not_provided(instance, "fmi3EnterConfigurationMode (no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return not_provided(instance, "fmi3ExitConfigurationMode (no structural parameters)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return not_provided(instance, "fmi3GetIntervalDecimal (no clocks)");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return not_provided(instance, "fmi3GetIntervalFraction (no clocks)");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return not_provided(instance, "fmi3GetShiftDecimal (no clocks)");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return not_provided(instance, "fmi3GetShiftFraction (no clocks)");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return not_provided(instance, "fmi3SetIntervalDecimal (no clocks)");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return not_provided(instance, "fmi3SetIntervalFraction (no clocks)");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return not_provided(instance, "fmi3SetShiftDecimal (no clocks)");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return not_provided(instance, "fmi3SetShiftFraction (no clocks)");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return not_provided(instance, "fmi3ActivateModelPartition (no Scheduled Execution)");
}

/* ---- FMU state ------------------------------------------------------------------------ */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelState *s;
    if (invalid(instance, "fmi3GetFMUState", RUNNING) || !FMUState) return fmi3Error;
    s = (ModelState *)(*FMUState ? *FMUState : malloc(sizeof(ModelState)));
    if (!s) return fmi3Error;
    memcpy(s, &INST->s, sizeof(ModelState));
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    if (invalid(instance, "fmi3SetFMUState", READABLE) || !FMUState) return fmi3Error;
    memcpy(&INST->s, FMUState, sizeof(ModelState));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    if (!instance || !FMUState) return fmi3Error;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    if (!instance || !size) return fmi3Error;
    *size = instance_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    if (!instance || !FMUState || size < instance_serialized_size()) return fmi3Error;
    instance_serialize((const ModelState *)FMUState, (char *)serializedState);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    ModelState *s;
    if (!instance || !FMUState) return fmi3Error;
    s = (ModelState *)(*FMUState ? *FMUState : malloc(sizeof(ModelState)));
    if (!s) return fmi3Error;
    if (instance_deserialize(INST, (const char *)serializedState, size, s) != ST_OK) {
        if (!*FMUState) free(s);
        return fmi3Error;
    }
    *FMUState = s;
    return fmi3OK;
}

/* ---- events (none) and Model Exchange --------------------------------------------------- */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    if (invalid(instance, "fmi3EvaluateDiscreteStates", RUNNING)) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    if (invalid(instance, "fmi3UpdateDiscreteStates", P(PHASE_EVENT))) return fmi3Error;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    if (invalid(instance, "fmi3EnterContinuousTimeMode", P(PHASE_EVENT))) return fmi3Error;
    INST->s.phase = PHASE_CONT_TIME;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    Status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalid(instance, "fmi3CompletedIntegratorStep", P(PHASE_CONT_TIME))) return fmi3Error;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    s = instance_evaluate(INST);
    if (s == ST_OK) s = model_check_state(INST);
    return fail(instance, s);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    if (invalid(instance, "fmi3SetTime", P(PHASE_EVENT) | P(PHASE_CONT_TIME))) return fmi3Error;
    INST->s.time = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    size_t i;
    if (invalid(instance, "fmi3SetContinuousStates", P(PHASE_CONT_TIME))) return fmi3Error;
    if (nContinuousStates != N_STATES || !continuousStates) {
        log_error(INST, "fmi3SetContinuousStates: expected %d states, got %u", N_STATES,
                  (unsigned)nContinuousStates);
        return fmi3Error;
    }
    for (i = 0; i < nContinuousStates; ++i) {
        if (!isfinite(continuousStates[i])) {
            log_error(INST, "fmi3SetContinuousStates: state %s = %g at t = %g s is not finite",
                      VAR_NAME[STATE_VR[i]], continuousStates[i], INST->s.time);
            return fmi3Error;
        }
        INST->s.v[STATE_VR[i]] = continuousStates[i];
    }
    INST->s.dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    size_t i;
    Status s;
    if (invalid(instance, "fmi3GetContinuousStateDerivatives", RUNNING) ||
        nContinuousStates != N_STATES)
        return fmi3Error;
    s = instance_evaluate(INST);
    if (s != ST_OK) return fail(instance, s);
    for (i = 0; i < nContinuousStates; ++i) derivatives[i] = INST->s.v[DER_VR[i]];
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators;
    if (!instance || nEventIndicators != 0) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    size_t i;
    if (invalid(instance, "fmi3GetContinuousStates", RUNNING) || nContinuousStates != N_STATES)
        return fmi3Error;
    if (instance_evaluate(INST) != ST_OK) return fmi3Error;
    for (i = 0; i < nContinuousStates; ++i) continuousStates[i] = INST->s.v[STATE_VR[i]];
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    size_t i;
    if (!instance || nContinuousStates != N_STATES) return fmi3Error;
    for (i = 0; i < nContinuousStates; ++i) nominals[i] = STATE_NOMINAL[i];
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!instance || !nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!instance || !nContinuousStates) return fmi3Error;
    *nContinuousStates = N_STATES;
    return fmi3OK;
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    if (invalid(instance, "fmi3EnterStepMode", P(PHASE_EVENT) | P(PHASE_STEP))) return fmi3Error;
    INST->s.phase = PHASE_STEP;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    if (nValueReferences == 0 && instance) return fmi3OK;
    return not_provided(instance, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalid(instance, "fmi3DoStep", P(PHASE_STEP))) return fmi3Error;
    s = instance_do_step(INST, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = INST->s.time;
    return fail(instance, s);
}
