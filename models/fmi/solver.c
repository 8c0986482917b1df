/* Co-Simulation integrator: adaptive Dormand-Prince 5(4) (the RK pair of MATLAB's
 * ode45 / scipy's RK45) with inputs held constant over the communication step.
 *
 * The right-hand side is a callback (SolverProblem.rhs), so that a model can integrate
 * any set of its states: the whole state vector (solver_integrate_model, the default of
 * instance_do_step), or independent parts of it one by one (models/pack integrates each
 * parallel group of cells on its own, with its own step control).
 *
 * Error control per state i: err_i = e_i / (atol_i + rtol*max(|x_i|, |x_new,i|)),
 * atol_i = rtol*nominal_i; the states are taken in consecutive blocks of norm_block
 * states (one cell), the error of a step is the largest RMS of err_i over a block, and
 * the step is accepted when it is <= 1. With norm_block = n this is the plain RMS norm.
 * rtol is CS_RTOL (model_config.h). The internal step is carried over between
 * communication steps, so 1 s steps usually cost a single RK step (6 right-hand side
 * evaluations, FSAL), and steps of hundreds of seconds are split as the error requires. */
#include <math.h>
#include <string.h>

#include "model_api.h"

/* Dormand-Prince coefficients */
/* (the nodes c_i are not needed: with inputs held, f does not depend on t) */
static const double A21 = 1.0 / 5;
static const double A31 = 3.0 / 40, A32 = 9.0 / 40;
static const double A41 = 44.0 / 45, A42 = -56.0 / 15, A43 = 32.0 / 9;
static const double A51 = 19372.0 / 6561, A52 = -25360.0 / 2187, A53 = 64448.0 / 6561,
                    A54 = -212.0 / 729;
static const double A61 = 9017.0 / 3168, A62 = -355.0 / 33, A63 = 46732.0 / 5247,
                    A64 = 49.0 / 176, A65 = -5103.0 / 18656;
static const double B1 = 35.0 / 384, B3 = 500.0 / 1113, B4 = 125.0 / 192, B5 = -2187.0 / 6784,
                    B6 = 11.0 / 84;
/* difference between the 5th and the embedded 4th order weights */
static const double E1 = 71.0 / 57600, E3 = -71.0 / 16695, E4 = 71.0 / 1920,
                    E5 = -17253.0 / 339200, E6 = 22.0 / 525, E7 = -1.0 / 40;

/* the error norm of a step: the largest block RMS (see the header comment) */
static double error_norm(const SolverProblem *p, const double *x, const double *xn,
                         const double *k1, const double *k3, const double *k4,
                         const double *k5, const double *k6, const double *k7, double h,
                         double rtol) {
    const int n = p->n, nb = p->norm_block;
    double worst = 0.0;
    int i0, i;
    for (i0 = 0; i0 < n; i0 += nb) {
        double err = 0.0;
        for (i = i0; i < i0 + nb; ++i) {
            const double e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] +
                                  E6 * k6[i] + E7 * k7[i]);
            const double sc = rtol * p->nominal[i] + rtol * fmax(fabs(x[i]), fabs(xn[i]));
            err += (e / sc) * (e / sc);
        }
        err = sqrt(err / nb);
        if (isnan(err)) return err; /* a non-finite stage: rejected by the caller */
        worst = fmax(worst, err);
    }
    return worst;
}

Status solver_integrate(ModelInstance *m, const SolverProblem *p, double *x, double *h_carry,
                        double h_total) {
    const int n = p->n;
    double *xs = p->work, *xn = xs + n, *k1 = xn + n, *k2 = k1 + n, *k3 = k2 + n,
           *k4 = k3 + n, *k5 = k4 + n, *k6 = k5 + n, *k7 = k6 + n;
    const double rtol = CS_RTOL;
    double t = 0.0, h, hp; /* hp: the step the error controller proposes */
    int i, n_steps = 0, have_k1 = 0;
    Status status;

    if (n <= 0 || p->norm_block <= 0 || n % p->norm_block != 0) {
        log_error(m, "doStep: integrator set up with %d states in blocks of %d", n, p->norm_block);
        return ST_ERROR;
    }
    hp = *h_carry > 0.0 ? *h_carry : CS_FIRST_STEP;

    while (t < h_total) {
        double err, factor;
        int last = 0;
        if (++n_steps > CS_MAX_STEPS) {
            log_error(m, "doStep: integrator needed more than %d steps at t = %g s", CS_MAX_STEPS,
                      m->s.time + t);
            return ST_ERROR;
        }
        h = hp;
        if (t + h >= h_total * (1.0 - 1e-12)) {
            h = h_total - t;
            last = 1;
        }
        if (!have_k1) {
            if ((status = p->rhs(m, p->context, x, k1)) != ST_OK) return status;
            have_k1 = 1;
        }
        for (i = 0; i < n; ++i) xs[i] = x[i] + h * A21 * k1[i];
        if ((status = p->rhs(m, p->context, xs, k2)) != ST_OK) return status;
        for (i = 0; i < n; ++i) xs[i] = x[i] + h * (A31 * k1[i] + A32 * k2[i]);
        if ((status = p->rhs(m, p->context, xs, k3)) != ST_OK) return status;
        for (i = 0; i < n; ++i) xs[i] = x[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        if ((status = p->rhs(m, p->context, xs, k4)) != ST_OK) return status;
        for (i = 0; i < n; ++i)
            xs[i] = x[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        if ((status = p->rhs(m, p->context, xs, k5)) != ST_OK) return status;
        for (i = 0; i < n; ++i)
            xs[i] = x[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] +
                                A65 * k5[i]);
        if ((status = p->rhs(m, p->context, xs, k6)) != ST_OK) return status;
        for (i = 0; i < n; ++i)
            xn[i] = x[i] + h * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
        if ((status = p->rhs(m, p->context, xn, k7)) != ST_OK) return status;

        err = error_norm(p, x, xn, k1, k3, k4, k5, k6, k7, h, rtol);

        if (err <= 1.0) { /* accept; k7 = f(xn) is the next k1 (FSAL) */
            t = last ? h_total : t + h;
            memcpy(x, xn, (size_t)n * sizeof(double));
            memcpy(k1, k7, (size_t)n * sizeof(double));
            factor = err > 0.0 ? fmin(5.0, 0.9 * pow(err, -0.2)) : 5.0;
            /* a step truncated to the communication point does not shrink the proposal */
            if (!last || h * factor > hp) hp = fmin(h * factor, CS_MAX_STEP);
        } else {
            factor = fmax(0.2, 0.9 * pow(err, -0.2));
            hp = h * factor;
            if (hp < 1e-10 * (1.0 + h_total)) {
                log_error(m, "doStep: integrator step size underflow at t = %g s", m->s.time + t);
                return ST_ERROR;
            }
        }
    }
    *h_carry = hp;
    return ST_OK;
}

/* ---- the default: all states of the model at once ------------------------------------ */

/* k = f(x): load x into the states, evaluate the model, read the derivatives */
static Status model_rhs(ModelInstance *m, void *context, const double *x, double *k) {
    int i;
    Status status;
    (void)context;
    for (i = 0; i < N_STATES; ++i) m->s.v[STATE_VR[i]] = x[i];
    m->s.dirty = 1;
    status = instance_evaluate(m);
    if (status != ST_OK) return status;
    for (i = 0; i < N_STATES; ++i) k[i] = m->s.v[DER_VR[i]];
    return ST_OK;
}

Status solver_integrate_model(ModelInstance *m, double h_total) {
    double x[N_STATES], work[SOLVER_WORK_PER_STATE * N_STATES];
    SolverProblem p;
    Status status;
    int i;
    p.n = N_STATES;
    p.norm_block = N_STATES;
    p.nominal = STATE_NOMINAL;
    p.rhs = model_rhs;
    p.context = NULL;
    p.work = work;
    for (i = 0; i < N_STATES; ++i) x[i] = m->s.v[STATE_VR[i]];
    status = solver_integrate(m, &p, x, &m->s.solver_h[0], h_total);
    if (status != ST_OK) return status;
    for (i = 0; i < N_STATES; ++i) m->s.v[STATE_VR[i]] = x[i];
    m->s.dirty = 1;
    return ST_OK;
}
