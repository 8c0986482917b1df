/* Dahlquist: the test equation x' = -k x, x(0) = x0, exact solution x0 exp(-k t).
 * Co-Simulation integrates it with explicit Euler on a fixed step of 0.1 s, so a
 * communication step of n * 0.1 s multiplies x by (1 - 0.1 k)^n. */
#include <stddef.h>

#include "testmodel.h"

enum { VR_TIME, VR_X, VR_DER_X, VR_K };

struct ModelData {
    double x, der_x, k;
};

static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    { "x", VR_X, TY_FLOAT64, CA_OUTPUT, VA_CONTINUOUS, offsetof(ModelData, x), 1 },
    { "der(x)", VR_DER_X, TY_FLOAT64, CA_LOCAL, VA_CONTINUOUS, offsetof(ModelData, der_x), 1 },
    { "k", VR_K, TY_FLOAT64, CA_PARAMETER, VA_FIXED, offsetof(ModelData, k), 1 },
};

static void start(ModelData *d) {
    d->x = 1.0;
    d->k = 1.0;
}

static void evaluate(Instance *m) { m->d->der_x = -m->d->k * m->d->x; }
static void get_states(const ModelData *d, double x[]) { x[0] = d->x; }
static void set_states(ModelData *d, const double x[]) { d->x = x[0]; }
static void get_derivatives(const ModelData *d, double dx[]) { dx[0] = d->der_x; }

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = 1, .cs_method = CS_EULER, .cs_step = 0.1,
    .start = start, .evaluate = evaluate,
    .get_states = get_states, .set_states = set_states, .get_derivatives = get_derivatives,
};
