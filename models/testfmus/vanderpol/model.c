/* VanDerPol: the oscillator x0' = x1, x1' = mu (1 - x0^2) x1 - x0 (a limit cycle), with
 * its Jacobian for directional derivatives:
 *   d der(x0)/d(x0, x1) = (0, 1)
 *   d der(x1)/d(x0, x1) = (-2 mu x0 x1 - 1, mu (1 - x0^2)). */
#include <stddef.h>

#include "testmodel.h"

enum { VR_TIME, VR_X0, VR_DER_X0, VR_X1, VR_DER_X1, VR_MU };

struct ModelData {
    double x0, der_x0, x1, der_x1, mu;
};

#define F64(n, vr, c, va, f) { n, vr, TY_FLOAT64, c, va, offsetof(ModelData, f), 1 }
static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    F64("x0", VR_X0, CA_OUTPUT, VA_CONTINUOUS, x0),
    F64("der(x0)", VR_DER_X0, CA_LOCAL, VA_CONTINUOUS, der_x0),
    F64("x1", VR_X1, CA_OUTPUT, VA_CONTINUOUS, x1),
    F64("der(x1)", VR_DER_X1, CA_LOCAL, VA_CONTINUOUS, der_x1),
    F64("mu", VR_MU, CA_PARAMETER, VA_FIXED, mu),
};
static const unsigned state_vrs[] = { VR_X0, VR_X1 }, derivative_vrs[] = { VR_DER_X0, VR_DER_X1 };

static void start(ModelData *d) {
    d->x0 = 2.0;
    d->x1 = 0.0;
    d->mu = 1.0;
}

static void evaluate(Instance *m) {
    ModelData *d = m->d;
    d->der_x0 = d->x1;
    d->der_x1 = d->mu * (1.0 - d->x0 * d->x0) * d->x1 - d->x0;
}

static void jacobian(Instance *m, double J[]) {
    const ModelData *d = m->d;
    J[0] = 0.0;
    J[1] = 1.0;
    J[2] = -2.0 * d->mu * d->x0 * d->x1 - 1.0;
    J[3] = d->mu * (1.0 - d->x0 * d->x0);
}

static void get_states(const ModelData *d, double x[]) { x[0] = d->x0; x[1] = d->x1; }
static void set_states(ModelData *d, const double x[]) { d->x0 = x[0]; d->x1 = x[1]; }
static void get_derivatives(const ModelData *d, double dx[]) { dx[0] = d->der_x0; dx[1] = d->der_x1; }

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = 2, .cs_method = CS_HEUN, .cs_step = 1e-3,
    .state_vrs = state_vrs, .derivative_vrs = derivative_vrs,
    .start = start, .evaluate = evaluate, .jacobian = jacobian,
    .get_states = get_states, .set_states = set_states, .get_derivatives = get_derivatives,
};
