/* Model-independent instance handling shared by the FMI 2.0 and 3.0 entry points:
 * allocation, logging, checked get/set by value reference, initialization, the
 * Co-Simulation step, and state serialization. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model_api.h"

void log_message(ModelInstance *m, Status status, const char *category, const char *fmt, ...) {
    char buffer[sizeof(m->last_error)];
    va_list args;
    char *p;
    va_start(args, fmt);
    vsnprintf(buffer, sizeof(buffer), fmt, args);
    va_end(args);
    /* some importers treat the message as a printf format: keep it free of '%' */
    for (p = buffer; *p; ++p) {
        if (*p == '%') *p = '#';
    }
    if (status >= ST_ERROR) {
        memcpy(m->last_error, buffer, sizeof(buffer));
    }
    /* errors are always reported; other messages only with debug logging on */
    if (m->log && (m->logging_on || status >= ST_WARNING)) {
        m->log(m, status, category, buffer);
    }
}

ModelInstance *instance_new(const char *name, InterfaceType type, int logging_on) {
    ModelInstance *m = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (!m) return NULL;
    snprintf(m->instance_name, sizeof(m->instance_name), "%s", name ? name : "");
    m->type = type;
    m->logging_on = logging_on;
    instance_reset(m);
    return m;
}

void instance_free(ModelInstance *m) { free(m); }

void instance_reset(ModelInstance *m) {
    memcpy(m->s.v, VAR_START, sizeof(m->s.v));
    m->s.time = 0.0;
    memset(m->s.solver_h, 0, sizeof(m->s.solver_h));
    m->s.phase = PHASE_INSTANTIATED;
    m->s.dirty = 1;
    m->last_error[0] = '\0';
}

/* May a variable of this causality/variability be set in the current phase? */
static int settable(const ModelInstance *m, unsigned vr) {
    const int c = VAR_CAUSALITY[vr], var = VAR_VARIABILITY[vr];
    switch (m->s.phase) {
    case PHASE_INSTANTIATED:
        /* start values of parameters, inputs and exact-start states */
        return c == CAUS_PARAMETER || c == CAUS_INPUT || VAR_HAS_START[vr];
    case PHASE_INIT:
        return c == CAUS_PARAMETER || c == CAUS_INPUT || VAR_HAS_START[vr];
    case PHASE_STEP:
    case PHASE_EVENT:
        return c == CAUS_INPUT || (c == CAUS_PARAMETER && var == VARIAB_TUNABLE);
    case PHASE_CONT_TIME:
        return c == CAUS_INPUT;
    default:
        return 0;
    }
}

/* One checked write into a slot (known variable, finite value, settable now). */
static Status set_slot(ModelInstance *m, unsigned r, double value, const char *function) {
    if (r >= N_VR || VAR_NAME[r] == NULL) {
        log_error(m, "%s: unknown value reference %u", function, r);
        return ST_ERROR;
    }
    if (!isfinite(value)) {
        log_error(m, "%s: %s = %g at t = %g s is not a finite number", function, VAR_NAME[r],
                  value, m->s.time);
        return ST_ERROR;
    }
    if (!settable(m, r)) {
        log_error(m, "%s: variable %s cannot be set in this state of the FMU", function,
                  VAR_NAME[r]);
        return ST_ERROR;
    }
    m->s.v[r] = value;
    return ST_OK;
}

Status instance_set(ModelInstance *m, const unsigned vr[], size_t n, const double value[],
                    const char *function) {
    size_t i;
    if (n > 0 && (!vr || !value)) {
        log_error(m, "%s: null value reference or value array", function);
        return ST_ERROR;
    }
    for (i = 0; i < n; ++i) {
        Status status = set_slot(m, vr[i], value[i], function);
        if (status != ST_OK) return status;
    }
    if (n > 0) m->s.dirty = 1;
    return ST_OK;
}

Status instance_set_slots(ModelInstance *m, unsigned first, size_t count, const double value[],
                          const char *function) {
    size_t j;
    for (j = 0; j < count; ++j) {
        Status status = set_slot(m, first + (unsigned)j, value[j], function);
        if (status != ST_OK) return status;
    }
    if (count > 0) m->s.dirty = 1;
    return ST_OK;
}

Status instance_evaluate(ModelInstance *m) {
    Status status;
    if (!m->s.dirty) return ST_OK;
    status = model_evaluate(m);
    if (status == ST_OK) m->s.dirty = 0;
    return status;
}

Status instance_get(ModelInstance *m, const unsigned vr[], size_t n, double value[],
                    const char *function) {
    size_t i;
    if (n > 0 && (!vr || !value)) {
        log_error(m, "%s: null value reference or value array", function);
        return ST_ERROR;
    }
    if (n > 0 && m->s.phase != PHASE_INSTANTIATED) {
        Status status = instance_evaluate(m);
        if (status != ST_OK) return status;
    }
    for (i = 0; i < n; ++i) {
        if (vr[i] >= N_VR || VAR_NAME[vr[i]] == NULL) {
            log_error(m, "%s: unknown value reference %u", function, vr[i]);
            return ST_ERROR;
        }
        value[i] = m->s.v[vr[i]];
    }
    return ST_OK;
}

Status instance_get_slots(ModelInstance *m, unsigned first, size_t count, double value[],
                          const char *function) {
    if (count == 0) return ST_OK;
    if (first >= N_VR || count > (size_t)(N_VR - first)) {
        log_error(m, "%s: unknown value reference %u", function, first);
        return ST_ERROR;
    }
    if (m->s.phase != PHASE_INSTANTIATED) {
        Status status = instance_evaluate(m);
        if (status != ST_OK) return status;
    }
    memcpy(value, &m->s.v[first], count * sizeof(double));
    return ST_OK;
}

Status instance_exit_initialization(ModelInstance *m) {
    Status status = model_check_parameters(m);
    if (status != ST_OK) return status;
    m->s.dirty = 1;
    return instance_evaluate(m);
}

Status instance_do_step(ModelInstance *m, double current_time, double h) {
    Status status;
    if (!(h > 0.0) || !isfinite(h)) {
        log_error(m, "doStep: communication step size %g s must be positive and finite", h);
        return ST_ERROR;
    }
    if (fabs(current_time - m->s.time) > 1e-9 * (1.0 + fabs(current_time))) {
        log_error(m, "doStep: currentCommunicationPoint %.17g s differs from the FMU time %.17g s",
                  current_time, m->s.time);
        return ST_ERROR;
    }
    /* tunable parameters may have changed between steps */
    status = model_check_parameters(m);
    if (status != ST_OK) return status;
#if defined(MODEL_OWN_INTEGRATION) && MODEL_OWN_INTEGRATION
    status = model_integrate(m, h);
#else
    status = solver_integrate_model(m, h);
#endif
    if (status != ST_OK) return status;
    m->s.time = current_time + h;
    /* the integrator leaves dirty = 1 unless its last evaluation was at the final state
     * (outputs current); the model does not depend on time */
    status = instance_evaluate(m);
    if (status != ST_OK) return status;
    return model_check_state(m);
}

/* ---- serialization: header + raw ModelState ------------------------------------------ */
#define SERIAL_MAGIC 0x42415454u /* "BATT" */

typedef struct {
    unsigned magic;
    unsigned n_vr;
    unsigned size;
    unsigned reserved;
    char token[64];
} SerialHeader;

size_t instance_serialized_size(void) { return sizeof(SerialHeader) + sizeof(ModelState); }

void instance_serialize(const ModelState *s, char *buffer) {
    SerialHeader h;
    memset(&h, 0, sizeof(h));
    h.magic = SERIAL_MAGIC;
    h.n_vr = N_VR;
    h.size = (unsigned)sizeof(ModelState);
    snprintf(h.token, sizeof(h.token), "%s", INSTANTIATION_TOKEN);
    memcpy(buffer, &h, sizeof(h));
    memcpy(buffer + sizeof(h), s, sizeof(ModelState));
}

Status instance_deserialize(ModelInstance *m, const char *buffer, size_t size, ModelState *out) {
    SerialHeader h;
    if (!buffer || size != instance_serialized_size()) {
        log_error(m, "DeSerializeFMUstate: expected %u bytes, got %u",
                  (unsigned)instance_serialized_size(), (unsigned)size);
        return ST_ERROR;
    }
    memcpy(&h, buffer, sizeof(h));
    if (h.magic != SERIAL_MAGIC || h.n_vr != N_VR || h.size != sizeof(ModelState) ||
        strncmp(h.token, INSTANTIATION_TOKEN, sizeof(h.token)) != 0) {
        log_error(m, "DeSerializeFMUstate: the data is not a state of this FMU (%s)",
                  INSTANTIATION_TOKEN);
        return ST_ERROR;
    }
    memcpy(out, buffer + sizeof(h), sizeof(ModelState));
    /* the bytes come from outside: a phase outside the enum would index the guards'
     * bit masks out of range, a non-finite time or state poisons every later step */
    for (size_t i = 0; i < N_VR; ++i) {
        if (!isfinite(out->v[i])) {
            log_error(m, "DeSerializeFMUstate: the state is corrupt (%s is not finite)",
                      VAR_NAME[i] ? VAR_NAME[i] : "a variable");
            return ST_ERROR;
        }
    }
    if (out->phase < PHASE_INSTANTIATED || out->phase > PHASE_FAILED || !isfinite(out->time)) {
        log_error(m, "DeSerializeFMUstate: the state is corrupt (phase %d, time %g s)", out->phase,
                  out->time);
        return ST_ERROR;
    }
    for (size_t i = 0; i < SOLVER_STEP_SLOTS; ++i) {
        if (!(out->solver_h[i] >= 0.0) || !isfinite(out->solver_h[i])) {
            log_error(m, "DeSerializeFMUstate: the state is corrupt (integrator step %g s)",
                      out->solver_h[i]);
            return ST_ERROR;
        }
    }
    return ST_OK;
}
