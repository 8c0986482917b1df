/* LcoPouchEcm: a fourth foreign test plant, written in C as another tool would ship it:
 * an FMI 2.0 Model Exchange FMU only (no Co-Simulation: the importer integrates it).
 *
 * Cell: the Enertech 2.28 Ah LiCoO2|graphite pouch cell of Ai et al., J. Electrochem.
 * Soc. 167 (2020) 013512 (PyBaMM "Ai2020"), window 3.0-4.2 V, as a two-RC equivalent
 * circuit with an Arrhenius series resistance, an entropic OCV and a lumped thermal
 * model with a fault-heat input. The OCV and entropic tables (LcoPouchEcm_tables.h) are
 * Ai2020's electrode OCPs and entropic coefficients over the window (make_tables.py).
 *
 * Steep ends (a modelling choice of this test plant, not from Ai2020, whose fits end at
 * the window): beyond SOC 0 the OCV collapses with 80 V per unit of SOC, beyond SOC 1
 * it rises with 60 V per unit of SOC (a cell whose electrode runs out of lithium or
 * sites: a few tenths of a percent of charge move the voltage by tens of mV).
 *
 * Its own conventions (LcoPouchEcm.toml maps them to the controller's signals):
 *   cellCurrent         mA, POSITIVE ON CHARGE
 *   terminalVoltage     V
 *   cellTemperature     degC, coolantTemperature degF, initialTemperature degC
 *   faultHeat           mW
 *   stateOfCharge       %, initialStateOfCharge %
 *   nominalCapacity     mAh (charge between 3.0 V and 4.2 V at rest, 25 degC)
 *
 * Equations (i = cellCurrent / 1000 [A], > 0 charging; T [K]; SI inside):
 *   d soc/dt   = i / (3.6 nominalCapacity)
 *   d vF/dt    = (RF i - vF) / tauF                      fast RC pair
 *   d vS/dt    = (RS i - vS) / tauS                      slow RC pair
 *   R0(T)      = R0_25 exp(Ta (1/T - 1/298.15))
 *   OCV(soc,T) = OCV25(soc) + (T - 298.15) dOCV/dT(soc)
 *   V          = OCV(soc, T) + vF + vS + i R0(T)         (direct feedthrough from i)
 *   C dT/dt    = i (vF + vS) + i^2 R0(T) + i T dOCV/dT(soc) + q_fault - G (T - T_coolant)
 *
 * Continuous states: soc, vF, vS, T. No event indicators, no time events.
 * The true parameters are in LcoPouchEcm_truth.toml (models/foreign/truth.py).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "LcoPouchEcm_tables.h"

#define GUID "{5f3e9a47-2c1b-4d8e-9f60-7a1c2b3d4e5f}"
#define UNUSED(x) ((void)(x))

#define T_REF_K 298.15
#define SLOPE_BELOW_EMPTY_V 80.0 /* dOCV/dSOC below SOC 0 [V per unit SOC] */
#define SLOPE_ABOVE_FULL_V 60.0  /* dOCV/dSOC above SOC 1 [V per unit SOC] */
#define SOC_RANGE_LO (-0.05)     /* the model's range: beyond it the step fails */
#define SOC_RANGE_HI 1.05

/* value references (modelDescription.xml) */
enum {
    VR_CAPACITY_MAH = 0, VR_SOC0_PCT, VR_T0_DEGC, VR_R0, VR_TA, VR_RF, VR_TAUF, VR_RS, VR_TAUS,
    VR_HEAT_CAPACITY, VR_CONDUCTANCE,
    VR_CURRENT_MA, VR_COOLANT_DEGF, VR_FAULT_MW,
    VR_VOLTAGE, VR_TEMP_DEGC, VR_SOC_PCT,
    VR_X_SOC, VR_DX_SOC, VR_X_VF, VR_DX_VF, VR_X_VS, VR_DX_VS, VR_X_T, VR_DX_T,
    N_VR
};
#define N_PARAMETERS (VR_CONDUCTANCE + 1)
#define NX 4

typedef enum { MODE_INSTANTIATED, MODE_INIT, MODE_EVENT, MODE_CONTINUOUS, MODE_TERMINATED,
               MODE_FAILED } Mode;

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    Mode mode;
    double time;
    double p[N_PARAMETERS];               /* parameters, in the FMU's units */
    double current_mA, coolant_degF, fault_mW; /* inputs, in the FMU's units */
    double x[NX];                         /* soc [1], vF [V], vS [V], T [K] */
} Model;

static const double PARAMETER_START[N_PARAMETERS] = {
    2280.0,   /* nominalCapacity [mAh] (Ai2020 nominal) */
    50.0,     /* initialStateOfCharge [%] */
    25.0,     /* initialTemperature [degC] */
    0.030,    /* seriesResistance [Ohm] at 25 degC */
    2800.0,   /* activationTemperature [K] */
    0.012,    /* fastResistance [Ohm] */
    25.0,     /* fastTimeConstant [s] */
    0.018,    /* slowResistance [Ohm] */
    700.0,    /* slowTimeConstant [s] */
    40.9312,  /* heatCapacity [J/K]: 2470 kg/m3 x 1080.2 J/(kg K) x 1.5341e-5 m3 (Ai2020) */
    0.211694, /* coolingConductance [W/K]: 35 W/(m2 K) x 0.0060484 m2 (Ai2020) */
};
static const char *PARAMETER_NAME[N_PARAMETERS] = {
    "nominalCapacity", "initialStateOfCharge", "initialTemperature", "seriesResistance",
    "activationTemperature", "fastResistance", "fastTimeConstant", "slowResistance",
    "slowTimeConstant", "heatCapacity", "coolingConductance",
};

/* ---- logging ---------------------------------------------------------------------------- */
static void log_msg(Model *m, fmi2Status status, const char *category, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (m == NULL || m->cb.logger == NULL) return;
    if (status == fmi2OK && !m->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->name, status, category, "%s", buf);
}

static fmi2Status fail(Model *m, const char *fmt, const char *what) {
    log_msg(m, fmi2Error, "logStatusError", fmt, what);
    return fmi2Error;
}

/* ---- the model ---------------------------------------------------------------------- */
/* table value at soc on the even grid over [0, 1], clamped */
static double table(const double *tab, double soc) {
    double s = soc < 0.0 ? 0.0 : (soc > 1.0 ? 1.0 : soc);
    double u = s * (TABLE_N - 1);
    int k = (int)u;
    if (k > TABLE_N - 2) k = TABLE_N - 2;
    return tab[k] + (u - k) * (tab[k + 1] - tab[k]);
}

static double ocv25(double soc) {
    if (soc < 0.0) return OCV_V[0] + SLOPE_BELOW_EMPTY_V * soc;
    if (soc > 1.0) return OCV_V[TABLE_N - 1] + SLOPE_ABOVE_FULL_V * (soc - 1.0);
    return table(OCV_V, soc);
}

static double r0(const Model *m, double T) {
    return m->p[VR_R0] * exp(m->p[VR_TA] * (1.0 / T - 1.0 / T_REF_K));
}

static double current_A(const Model *m) { return 1e-3 * m->current_mA; }

static double coolant_K(const Model *m) { return (m->coolant_degF + 459.67) * (5.0 / 9.0); }

static double terminal_voltage(const Model *m) {
    double soc = m->x[0], T = m->x[3], i = current_A(m);
    return ocv25(soc) + (T - T_REF_K) * table(DOCV_DT_V_PER_K, soc) + m->x[1] + m->x[2] +
           i * r0(m, T);
}

static void derivatives(const Model *m, double dx[NX]) {
    double soc = m->x[0], vf = m->x[1], vs = m->x[2], T = m->x[3], i = current_A(m);
    double heat = i * (vf + vs) + i * i * r0(m, T) + i * T * table(DOCV_DT_V_PER_K, soc) +
                  1e-3 * m->fault_mW - m->p[VR_CONDUCTANCE] * (T - coolant_K(m));
    dx[0] = i / (3.6 * m->p[VR_CAPACITY_MAH]);
    dx[1] = (m->p[VR_RF] * i - vf) / m->p[VR_TAUF];
    dx[2] = (m->p[VR_RS] * i - vs) / m->p[VR_TAUS];
    dx[3] = heat / m->p[VR_HEAT_CAPACITY];
}

/* initial state from the start parameters (initial = "calculated" states) */
static void apply_start(Model *m) {
    m->x[0] = 0.01 * m->p[VR_SOC0_PCT];
    m->x[1] = 0.0;
    m->x[2] = 0.0;
    m->x[3] = m->p[VR_T0_DEGC] + 273.15;
}

static fmi2Status check_parameters(Model *m) {
    static const int positive[] = {VR_CAPACITY_MAH, VR_R0, VR_RF, VR_TAUF, VR_RS, VR_TAUS,
                                   VR_HEAT_CAPACITY};
    size_t k;
    for (k = 0; k < N_PARAMETERS; k++)
        if (!isfinite(m->p[k])) return fail(m, "parameter %s is not finite", PARAMETER_NAME[k]);
    for (k = 0; k < sizeof positive / sizeof positive[0]; k++)
        if (!(m->p[positive[k]] > 0.0))
            return fail(m, "parameter %s must be positive", PARAMETER_NAME[positive[k]]);
    if (m->p[VR_CONDUCTANCE] < 0.0) return fail(m, "parameter %s must not be negative", "coolingConductance");
    if (m->p[VR_SOC0_PCT] < 0.0 || m->p[VR_SOC0_PCT] > 100.0)
        return fail(m, "parameter %s must be in [0, 100] %%", "initialStateOfCharge");
    if (m->p[VR_T0_DEGC] < -70.0 || m->p[VR_T0_DEGC] > 150.0)
        return fail(m, "parameter %s must be in [-70, 150] degC", "initialTemperature");
    return fmi2OK;
}

static double get_value(const Model *m, fmi2ValueReference vr) {
    double dx[NX];
    if (vr < N_PARAMETERS) return m->p[vr];
    switch (vr) {
    case VR_CURRENT_MA: return m->current_mA;
    case VR_COOLANT_DEGF: return m->coolant_degF;
    case VR_FAULT_MW: return m->fault_mW;
    case VR_VOLTAGE: return terminal_voltage(m);
    case VR_TEMP_DEGC: return m->x[3] - 273.15;
    case VR_SOC_PCT: return 100.0 * m->x[0];
    case VR_X_SOC: return m->x[0];
    case VR_X_VF: return m->x[1];
    case VR_X_VS: return m->x[2];
    case VR_X_T: return m->x[3];
    default: break;
    }
    derivatives(m, dx);
    switch (vr) {
    case VR_DX_SOC: return dx[0];
    case VR_DX_VF: return dx[1];
    case VR_DX_VS: return dx[2];
    default: return dx[3];
    }
}

/* ---- FMI 2.0: common functions ------------------------------------------------------ */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    UNUSED(n);
    UNUSED(cat);
    if (c == NULL) return fmi2Error;
    ((Model *)c)->logging = on ? 1 : 0;
    return fmi2OK;
}

static void reset(Model *m) {
    memcpy(m->p, PARAMETER_START, sizeof m->p);
    m->current_mA = 0.0;
    m->coolant_degF = 77.0;
    m->fault_mW = 0.0;
    m->time = 0.0;
    m->mode = MODE_INSTANTIATED;
    apply_start(m);
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Model *m;
    UNUSED(resources);
    UNUSED(visible);
    if (cb == NULL || name == NULL) return NULL;
    if (type != fmi2ModelExchange || guid == NULL || strcmp(guid, GUID) != 0) {
        if (cb->logger)
            cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                       type != fmi2ModelExchange ? "LcoPouchEcm has only a Model Exchange interface"
                                                 : "the GUID does not match the model description");
        return NULL;
    }
    m = (Model *)calloc(1, sizeof(Model));
    if (m == NULL) return NULL;
    m->name = (char *)malloc(strlen(name) + 1);
    if (m->name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(m->name, name);
    m->cb = *cb;
    m->logging = logging ? 1 : 0;
    reset(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL) return;
    free(m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Model *m = (Model *)c;
    UNUSED(toleranceDefined);
    UNUSED(tolerance);
    UNUSED(stopTimeDefined);
    UNUSED(stopTime);
    if (m == NULL) return fmi2Error;
    m->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL || m->mode != MODE_INSTANTIATED) return fmi2Error;
    m->mode = MODE_INIT;
    apply_start(m);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL || m->mode != MODE_INIT) return fmi2Error;
    if (check_parameters(m) != fmi2OK) {
        m->mode = MODE_FAILED;
        return fmi2Error;
    }
    apply_start(m);
    m->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL) return fmi2Error;
    m->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL) return fmi2Error;
    reset(m);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Model *m = (Model *)c;
    size_t k;
    if (m == NULL || (n > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    if (m->mode == MODE_INIT) apply_start(m); /* calculated values follow the parameters */
    for (k = 0; k < n; k++) {
        if (vr[k] >= N_VR) {
            log_msg(m, fmi2Error, "logStatusError", "fmi2GetReal: unknown value reference %u",
                    (unsigned)vr[k]);
            return fmi2Error;
        }
        value[k] = get_value(m, vr[k]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = (Model *)c;
    size_t k;
    if (m == NULL || (n > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        double x = value[k];
        if (!isfinite(x)) {
            log_msg(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u set to a "
                    "non-finite value at t = %g s", (unsigned)r, m->time);
            return fmi2Error;
        }
        if (r < N_PARAMETERS) {
            if (m->mode != MODE_INSTANTIATED && m->mode != MODE_INIT) {
                log_msg(m, fmi2Error, "logStatusError", "parameter %s (variability fixed) cannot "
                        "be set after initialization", PARAMETER_NAME[r]);
                return fmi2Error;
            }
            m->p[r] = x;
        } else if (r == VR_CURRENT_MA) {
            m->current_mA = x;
        } else if (r == VR_COOLANT_DEGF) {
            m->coolant_degF = x;
        } else if (r == VR_FAULT_MW) {
            m->fault_mW = x;
        } else {
            log_msg(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u is not a "
                    "parameter or an input", (unsigned)r);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

/* no Integer, Boolean or String variables */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    UNUSED(c); UNUSED(vr); UNUSED(v);
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    UNUSED(c); UNUSED(vr); UNUSED(v);
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    UNUSED(c); UNUSED(vr); UNUSED(v);
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    UNUSED(c); UNUSED(vr); UNUSED(v);
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    UNUSED(c); UNUSED(vr); UNUSED(v);
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    UNUSED(c); UNUSED(vr); UNUSED(v);
    return n ? fmi2Error : fmi2OK;
}

/* no FMU state, no directional derivatives (canGetAndSetFMUstate, providesDirectionalDerivative false) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { UNUSED(c); UNUSED(s); return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { UNUSED(c); UNUSED(s); return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { UNUSED(c); UNUSED(s); return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    UNUSED(c); UNUSED(s); UNUSED(n);
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    UNUSED(c); UNUSED(s); UNUSED(b); UNUSED(n);
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    UNUSED(c); UNUSED(b); UNUSED(n); UNUSED(s);
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    UNUSED(c); UNUSED(u); UNUSED(nu); UNUSED(z); UNUSED(nz); UNUSED(dv); UNUSED(dz);
    return fmi2Error;
}

/* ---- FMI 2.0: Model Exchange -------------------------------------------------------- */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL || (m->mode != MODE_CONTINUOUS && m->mode != MODE_EVENT)) return fmi2Error;
    m->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Model *m = (Model *)c;
    if (m == NULL || info == NULL || m->mode != MODE_EVENT) return fmi2Error;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (m == NULL || m->mode != MODE_EVENT) return fmi2Error;
    m->mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    Model *m = (Model *)c;
    UNUSED(noSetFMUStatePriorToCurrentPoint);
    if (m == NULL || enterEventMode == NULL || terminateSimulation == NULL) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    if (!(m->x[0] >= SOC_RANGE_LO && m->x[0] <= SOC_RANGE_HI) || !(m->x[3] > 200.0 && m->x[3] < 500.0)) {
        log_msg(m, fmi2Error, "logStatusError", "the state left the model's range at t = %g s: "
                "soc = %.4f (range [%g, %g]), T = %.2f degC", m->time, m->x[0], SOC_RANGE_LO,
                SOC_RANGE_HI, m->x[3] - 273.15);
        m->mode = MODE_FAILED;
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    Model *m = (Model *)c;
    if (m == NULL || !isfinite(time)) return fmi2Error;
    m->time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Model *m = (Model *)c;
    size_t k;
    if (m == NULL || x == NULL || nx != NX) return fmi2Error;
    for (k = 0; k < NX; k++) {
        if (!isfinite(x[k])) {
            log_msg(m, fmi2Error, "logStatusError", "fmi2SetContinuousStates: state %u is not "
                    "finite at t = %g s", (unsigned)k, m->time);
            return fmi2Error;
        }
        m->x[k] = x[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Model *m = (Model *)c;
    if (m == NULL || dx == NULL || nx != NX) return fmi2Error;
    if (m->mode == MODE_INIT) apply_start(m);
    derivatives(m, dx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni) {
    UNUSED(z);
    return (c != NULL && ni == 0) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Model *m = (Model *)c;
    if (m == NULL || x == NULL || nx != NX) return fmi2Error;
    if (m->mode == MODE_INIT) apply_start(m);
    memcpy(x, m->x, sizeof m->x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    static const double nominal[NX] = {1.0, 0.01, 0.01, 300.0};
    if (c == NULL || x_nominal == NULL || nx != NX) return fmi2Error;
    memcpy(x_nominal, nominal, sizeof nominal);
    return fmi2OK;
}
