/* BouncingBall: a ball dropped from height h falls under gravity g (h'' = g) and
 * rebounds from the ground with restitution e (v+ = -e v-). Once the rebound speed
 * e |v-| would fall below v_min the ball rests on the ground. Impact k happens where
 * the parabola of flight k - 1 reaches h = 0: the bounce times follow in closed form
 * from h, g, e and v_min (tests/test_conformance_corpus.py computes them).
 *
 * States h [m], v [m/s]; one event indicator: the height while the ball falls. While
 * it rises (v > 0) or rests, the indicator is held at +1 m so that leaving the ground
 * after an impact is not a crossing (FMI: an event is a change of domain z > 0 / z <= 0). */
#include <math.h>
#include <stddef.h>

#include "testmodel.h"

enum { VR_TIME, VR_H, VR_DER_H, VR_V, VR_DER_V, VR_G, VR_E, VR_V_MIN, VR_BOUNCES, VR_Z };

struct ModelData {
    double h, der_h, v, der_v, g, e, v_min, z;
    int32_t bounces;
    bool resting;
};

#define F64(n, vr, c, va, f) { n, vr, TY_FLOAT64, c, va, offsetof(ModelData, f), 1 }
static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    F64("h", VR_H, CA_OUTPUT, VA_CONTINUOUS, h),
    F64("der(h)", VR_DER_H, CA_LOCAL, VA_CONTINUOUS, der_h),
    F64("v", VR_V, CA_OUTPUT, VA_CONTINUOUS, v),
    F64("der(v)", VR_DER_V, CA_LOCAL, VA_CONTINUOUS, der_v),
    F64("g", VR_G, CA_PARAMETER, VA_FIXED, g),
    F64("e", VR_E, CA_PARAMETER, VA_FIXED, e),
    F64("v_min", VR_V_MIN, CA_PARAMETER, VA_FIXED, v_min),
    { "bounces", VR_BOUNCES, TY_INT32, CA_OUTPUT, VA_DISCRETE, offsetof(ModelData, bounces), 1 },
    F64("z_ground", VR_Z, CA_LOCAL, VA_CONTINUOUS, z),
};

/* at an event the importer has located the impact to its time resolution; 1 nm of
 * height is far more than that covers at these speeds (|v| < 10 m/s) */
#define AT_GROUND 1e-9

static void start(ModelData *d) {
    d->h = 1.0;
    d->v = 0.0;
    d->g = -9.81;
    d->e = 0.8;
    d->v_min = 0.5;
}

static Status initialize(Instance *m) {
    ModelData *d = m->d;
    if (!(d->g < 0.0) || !(d->e >= 0.0 && d->e <= 1.0) || !(d->v_min >= 0.0) || !(d->h >= 0.0)) {
        log_message(m, ST_ERROR, "BouncingBall: needs g < 0, 0 <= e <= 1, v_min >= 0, h >= 0 "
                    "(got g = %g, e = %g, v_min = %g, h = %g)", d->g, d->e, d->v_min, d->h);
        return ST_ERROR;
    }
    d->bounces = 0;
    d->resting = d->h <= 0.0 && d->v <= 0.0; /* started on the ground, not thrown up */
    if (d->resting) d->h = d->v = 0.0;
    return ST_OK;
}

static void evaluate(Instance *m) {
    ModelData *d = m->d;
    d->der_h = d->v;
    d->der_v = d->resting ? 0.0 : d->g;
    d->z = (d->resting || d->v > 0.0) ? 1.0 : d->h;
}

static void get_states(const ModelData *d, double x[]) { x[0] = d->h; x[1] = d->v; }
static void set_states(ModelData *d, const double x[]) { d->h = x[0]; d->v = x[1]; }
static void get_derivatives(const ModelData *d, double dx[]) { dx[0] = d->der_h; dx[1] = d->der_v; }
static void event_indicators(Instance *m, double z[]) { z[0] = m->d->z; }

static void event(Instance *m) {
    ModelData *d = m->d;
    if (d->resting || d->v > 0.0 || d->h > AT_GROUND) return; /* no impact now */
    d->bounces++;
    d->h = 0.0;
    if (-d->e * d->v < d->v_min) {
        d->v = 0.0;
        d->resting = true;
        log_message(m, ST_OK, "BouncingBall: at rest after impact %d at t = %.17g s", d->bounces, m->time);
    } else {
        d->v = -d->e * d->v;
    }
    m->ev.states_changed = true;
}

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = 2, .n_event_indicators = 1,
    .cs_method = CS_HEUN, .cs_step = 1e-3,
    .start = start, .initialize = initialize, .evaluate = evaluate,
    .get_states = get_states, .set_states = set_states, .get_derivatives = get_derivatives,
    .event_indicators = event_indicators, .event = event,
};
