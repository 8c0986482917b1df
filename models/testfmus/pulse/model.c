/* Pulse: y = amplitude on [k period, (k + duty) period), else 0 (from t = 0, high
 * first): an event FMU without continuous states. Each switch is a state event: the
 * indicator time - (t_switch - eps) enters z > 0 at the next switching instant t_switch
 * (n-th switch: (n div 2) period + (n odd ? duty period : 0), n = 1, 2, ...), eps = 1e-9
 * period before it, so that y is right-continuous (a sample exactly at the instant has
 * the new value; FMI: an event is a change of domain z > 0 / z <= 0); after the switch
 * t_switch moves on and z is negative again. */
#include <math.h>
#include <stddef.h>

#include "testmodel.h"

enum { VR_TIME, VR_PERIOD, VR_DUTY, VR_AMPLITUDE, VR_Y };

struct ModelData {
    double period, duty, amplitude, y;
    int64_t next; /* index n of the next switch */
};

#define F64(n, vr, c, va, f) { n, vr, TY_FLOAT64, c, va, offsetof(ModelData, f), 1 }
static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    F64("period", VR_PERIOD, CA_PARAMETER, VA_FIXED, period),
    F64("duty", VR_DUTY, CA_PARAMETER, VA_FIXED, duty),
    F64("amplitude", VR_AMPLITUDE, CA_PARAMETER, VA_FIXED, amplitude),
    F64("y", VR_Y, CA_OUTPUT, VA_DISCRETE, y),
};

static double switch_time(const ModelData *d, int64_t n) {
    return (double)(n / 2) * d->period + ((n % 2) ? d->duty * d->period : 0.0);
}

static void start(ModelData *d) {
    d->period = 1.0;
    d->duty = 0.5;
    d->amplitude = 1.0;
}

static Status initialize(Instance *m) {
    ModelData *d = m->d;
    if (!(d->period > 0.0) || !(d->duty > 0.0 && d->duty < 1.0)) {
        log_message(m, ST_ERROR, "Pulse: needs period > 0 and 0 < duty < 1 (got period = %g s, duty = %g)",
                    d->period, d->duty);
        return ST_ERROR;
    }
    /* the switches before the start time have happened */
    d->next = 1;
    while (switch_time(d, d->next) <= m->time) d->next++;
    d->y = (d->next % 2) ? d->amplitude : 0.0;
    return ST_OK;
}

#define EPS(d) (1e-9 * (d)->period) /* [s] */

static void event_indicators(Instance *m, double z[]) {
    z[0] = m->time - (switch_time(m->d, m->d->next) - EPS(m->d));
}

static void event(Instance *m) {
    ModelData *d = m->d;
    /* an importer's root finder may stop a hair before the indicator's zero */
    while (m->time >= switch_time(d, d->next) - 2.0 * EPS(d)) {
        d->y = (d->next % 2) ? 0.0 : d->amplitude;
        log_message(m, ST_OK, "Pulse: switch %lld (y = %g) at t = %.17g s", (long long)d->next, d->y, m->time);
        d->next++;
    }
}

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = 0, .n_event_indicators = 1, .cs_method = CS_EULER, .cs_step = 1.0,
    .start = start, .initialize = initialize, .event_indicators = event_indicators, .event = event,
};
