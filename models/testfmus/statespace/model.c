/* StateSpace: the linear system x' = A x + B u, y = C x + D u with nx = 2 states,
 * nu = 3 inputs and ny = 3 outputs, every matrix a parameter array whose dimensions are
 * the structural parameters nx, nu, ny (FMI 3 <Dimension valueReference=...>). Arrays
 * are row-major, as FMI 3 stores them. The sizes are compiled in: the structural
 * parameters accept only their own values. */
#include <stddef.h>
#include <string.h>

#include "testmodel.h"

#define NX 2
#define NU 3
#define NY 3

enum { VR_TIME, VR_NX, VR_NU, VR_NY, VR_A, VR_B, VR_C, VR_D, VR_U, VR_Y, VR_X, VR_DER_X };

struct ModelData {
    uint64_t nx, nu, ny;
    double A[NX][NX], B[NX][NU], C[NY][NX], D[NY][NU];
    double u[NU], y[NY], x[NX], der_x[NX];
};

#define ARR(n, vr, c, va, f, cnt) { n, vr, TY_FLOAT64, c, va, offsetof(ModelData, f), cnt }
static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    { "nx", VR_NX, TY_UINT64, CA_STRUCTURAL, VA_FIXED, offsetof(ModelData, nx), 1 },
    { "nu", VR_NU, TY_UINT64, CA_STRUCTURAL, VA_FIXED, offsetof(ModelData, nu), 1 },
    { "ny", VR_NY, TY_UINT64, CA_STRUCTURAL, VA_FIXED, offsetof(ModelData, ny), 1 },
    ARR("A", VR_A, CA_PARAMETER, VA_FIXED, A, NX * NX),
    ARR("B", VR_B, CA_PARAMETER, VA_FIXED, B, NX * NU),
    ARR("C", VR_C, CA_PARAMETER, VA_FIXED, C, NY * NX),
    ARR("D", VR_D, CA_PARAMETER, VA_FIXED, D, NY * NU),
    ARR("u", VR_U, CA_INPUT, VA_CONTINUOUS, u, NU),
    ARR("y", VR_Y, CA_OUTPUT, VA_CONTINUOUS, y, NY),
    ARR("x", VR_X, CA_LOCAL, VA_CONTINUOUS, x, NX),
    ARR("der(x)", VR_DER_X, CA_LOCAL, VA_CONTINUOUS, der_x, NX),
};

static void start(ModelData *d) {
    static const double A[NX][NX] = { { -0.5, 2.0 }, { -2.0, -0.5 } }; /* a damped rotation */
    static const double B[NX][NU] = { { 1.0, 0.0, 0.5 }, { 0.0, 1.0, -1.0 } };
    static const double C[NY][NX] = { { 1.0, 0.0 }, { 0.0, 1.0 }, { 1.0, -1.0 } };
    static const double D[NY][NU] = { { 0.0, 0.0, 0.0 }, { 0.0, 0.0, 0.0 }, { 0.0, 0.0, 1.0 } };
    d->nx = NX;
    d->nu = NU;
    d->ny = NY;
    memcpy(d->A, A, sizeof A);
    memcpy(d->B, B, sizeof B);
    memcpy(d->C, C, sizeof C);
    memcpy(d->D, D, sizeof D);
    d->x[0] = 1.0;
}

static void evaluate(Instance *m) {
    ModelData *d = m->d;
    for (int i = 0; i < NX; i++) {
        double s = 0.0;
        for (int j = 0; j < NX; j++) s += d->A[i][j] * d->x[j];
        for (int j = 0; j < NU; j++) s += d->B[i][j] * d->u[j];
        d->der_x[i] = s;
    }
    for (int i = 0; i < NY; i++) {
        double s = 0.0;
        for (int j = 0; j < NX; j++) s += d->C[i][j] * d->x[j];
        for (int j = 0; j < NU; j++) s += d->D[i][j] * d->u[j];
        d->y[i] = s;
    }
}

static void get_states(const ModelData *d, double x[]) { memcpy(x, d->x, sizeof d->x); }
static void set_states(ModelData *d, const double x[]) { memcpy(d->x, x, sizeof d->x); }
static void get_derivatives(const ModelData *d, double dx[]) { memcpy(dx, d->der_x, sizeof d->der_x); }

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = NX, .cs_method = CS_HEUN, .cs_step = 1e-3,
    .start = start, .evaluate = evaluate,
    .get_states = get_states, .set_states = set_states, .get_derivatives = get_derivatives,
};
