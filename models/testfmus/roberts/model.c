/* Roberts: Robertson's chemical kinetics (a stiff problem), all three concentrations
 * as states:
 *   y1' = -k1 y1 + k3 y2 y3
 *   y2' =  k1 y1 - k3 y2 y3 - k2 y2^2
 *   y3' =  k2 y2^2
 * (y1 + y2 + y3 is conserved). The Jacobian (directional derivatives) is
 *   [ -k1,  k3 y3,               k3 y2 ]
 *   [  k1, -k3 y3 - 2 k2 y2,    -k3 y2 ]
 *   [  0,   2 k2 y2,             0     ].
 * Two event indicators: y1 falling through y1_mark and y3 rising through y3_mark; each
 * crossing adds one to the output 'marks'. Co-Simulation: linearly implicit Euler on a
 * fixed step of 1e-4 s (stable at any step; over the 1e8 s horizon that is 1e12 steps). */
#include <math.h>
#include <stddef.h>

#include "testmodel.h"

enum { VR_TIME, VR_Y1, VR_DER_Y1, VR_Y2, VR_DER_Y2, VR_Y3, VR_DER_Y3, VR_K1, VR_K2, VR_K3,
       VR_Y1_MARK, VR_Y3_MARK, VR_MARKS, VR_Z1, VR_Z3 };

struct ModelData {
    double y[3], der_y[3], k1, k2, k3, y1_mark, y3_mark, z1, z3;
    int32_t marks;
    bool y1_above, y3_above; /* the domains of the indicators at the last event */
};

#define F64(n, vr, c, va, f) { n, vr, TY_FLOAT64, c, va, offsetof(ModelData, f), 1 }
static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    F64("y1", VR_Y1, CA_OUTPUT, VA_CONTINUOUS, y[0]),
    F64("der(y1)", VR_DER_Y1, CA_LOCAL, VA_CONTINUOUS, der_y[0]),
    F64("y2", VR_Y2, CA_OUTPUT, VA_CONTINUOUS, y[1]),
    F64("der(y2)", VR_DER_Y2, CA_LOCAL, VA_CONTINUOUS, der_y[1]),
    F64("y3", VR_Y3, CA_OUTPUT, VA_CONTINUOUS, y[2]),
    F64("der(y3)", VR_DER_Y3, CA_LOCAL, VA_CONTINUOUS, der_y[2]),
    F64("k1", VR_K1, CA_PARAMETER, VA_FIXED, k1),
    F64("k2", VR_K2, CA_PARAMETER, VA_FIXED, k2),
    F64("k3", VR_K3, CA_PARAMETER, VA_FIXED, k3),
    F64("y1_mark", VR_Y1_MARK, CA_PARAMETER, VA_FIXED, y1_mark),
    F64("y3_mark", VR_Y3_MARK, CA_PARAMETER, VA_FIXED, y3_mark),
    { "marks", VR_MARKS, TY_INT32, CA_OUTPUT, VA_DISCRETE, offsetof(ModelData, marks), 1 },
    F64("z_y1", VR_Z1, CA_LOCAL, VA_CONTINUOUS, z1),
    F64("z_y3", VR_Z3, CA_LOCAL, VA_CONTINUOUS, z3),
};
static const unsigned state_vrs[] = { VR_Y1, VR_Y2, VR_Y3 };
static const unsigned derivative_vrs[] = { VR_DER_Y1, VR_DER_Y2, VR_DER_Y3 };

static void start(ModelData *d) {
    d->y[0] = 1.0;
    d->k1 = 0.04;
    d->k2 = 3e7;
    d->k3 = 1e4;
    d->y1_mark = 0.5;
    d->y3_mark = 0.99;
}

static Status initialize(Instance *m) {
    ModelData *d = m->d;
    d->marks = 0;
    d->y1_above = d->y[0] > d->y1_mark;
    d->y3_above = d->y[2] > d->y3_mark;
    return ST_OK;
}

static void evaluate(Instance *m) {
    ModelData *d = m->d;
    const double *y = d->y;
    d->der_y[0] = -d->k1 * y[0] + d->k3 * y[1] * y[2];
    d->der_y[2] = d->k2 * y[1] * y[1];
    d->der_y[1] = -d->der_y[0] - d->der_y[2];
    d->z1 = y[0] - d->y1_mark;
    d->z3 = y[2] - d->y3_mark;
}

static void jacobian(Instance *m, double J[]) {
    const ModelData *d = m->d;
    const double *y = d->y;
    J[0] = -d->k1;  J[1] = d->k3 * y[2];                         J[2] = d->k3 * y[1];
    J[3] = d->k1;   J[4] = -d->k3 * y[2] - 2.0 * d->k2 * y[1];   J[5] = -d->k3 * y[1];
    J[6] = 0.0;     J[7] = 2.0 * d->k2 * y[1];                   J[8] = 0.0;
}

static void event(Instance *m) {
    ModelData *d = m->d;
    bool a1 = d->y[0] > d->y1_mark, a3 = d->y[2] > d->y3_mark;
    if (a1 != d->y1_above) d->marks++;
    if (a3 != d->y3_above) d->marks++;
    if (a1 != d->y1_above || a3 != d->y3_above)
        log_message(m, ST_OK, "Roberts: mark %d passed at t = %.17g s", d->marks, m->time);
    d->y1_above = a1;
    d->y3_above = a3;
}

static void get_states(const ModelData *d, double x[]) { for (int i = 0; i < 3; i++) x[i] = d->y[i]; }
static void set_states(ModelData *d, const double x[]) { for (int i = 0; i < 3; i++) d->y[i] = x[i]; }
static void get_derivatives(const ModelData *d, double dx[]) { for (int i = 0; i < 3; i++) dx[i] = d->der_y[i]; }
static void event_indicators(Instance *m, double z[]) { z[0] = m->d->z1; z[1] = m->d->z3; }

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = 3, .n_event_indicators = 2, .cs_method = CS_LINEARLY_IMPLICIT_EULER, .cs_step = 1e-4,
    .state_vrs = state_vrs, .derivative_vrs = derivative_vrs,
    .start = start, .initialize = initialize, .evaluate = evaluate, .jacobian = jacobian, .event = event,
    .get_states = get_states, .set_states = set_states, .get_derivatives = get_derivatives,
    .event_indicators = event_indicators,
};
