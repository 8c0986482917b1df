/* The model-independent part of the test FMUs: instances, logging, the rules for
 * setting variables (FMI 2.0 sec. 3.2.3 / 4.2.4, FMI 3.0 sec. 2.3), event updates and
 * the fixed-step Co-Simulation integrator with time and state events. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "glue.h"

void log_message(Instance *m, Status status, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!m || !m->log) return;
    /* errors and warnings always; information only with logging on */
    if (status == ST_OK && !m->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->log(m, status, status >= ST_ERROR ? "logStatusError" : "logEvents", buf);
}

/* scratch: x_a, x_b, f, k, z_a, z_b, J (n x n), pivots as doubles */
static size_t work_size(void) {
    size_t n = MODEL.n_states, nz = MODEL.n_event_indicators;
    return 4 * n + 2 * nz + n * n + 1;
}

Instance *instance_new(const char *name, Mode mode, bool logging_on) {
    Instance *m = calloc(1, sizeof(Instance));
    if (!m) return NULL;
    m->d = calloc(1, MODEL.data_size);
    m->work = calloc(work_size(), sizeof(double));
    if (!m->d || !m->work) {
        instance_free(m);
        return NULL;
    }
    snprintf(m->name, sizeof m->name, "%s", name ? name : "");
    m->mode = mode;
    m->logging_on = logging_on;
    instance_reset(m);
    return m;
}

void instance_free(Instance *m) {
    if (!m) return;
    free(m->d);
    free(m->work);
    free(m->callback);
    free(m);
}

void instance_reset(Instance *m) {
    memset(m->d, 0, MODEL.data_size);
    if (MODEL.start) MODEL.start(m->d);
    m->time = 0.0;
    memset(&m->ev, 0, sizeof m->ev);
    m->phase = PHASE_INSTANTIATED;
    m->terminated_by_model = false;
    m->last_successful_time = 0.0;
}

const VarInfo *find_var(Instance *m, unsigned vr, const char *function) {
    for (size_t i = 0; i < MODEL.n_vars; i++)
        if (MODEL.vars[i].vr == vr) return &MODEL.vars[i];
    log_message(m, ST_ERROR, "%s: unknown value reference %u", function, vr);
    return NULL;
}

void *var_data(Instance *m, const VarInfo *v) { return (char *)m->d + v->offset; }

static const char *phase_name(Phase p) {
    switch (p) {
    case PHASE_INSTANTIATED: return "Instantiated";
    case PHASE_INIT: return "Initialization Mode";
    case PHASE_EVENT: return "Event Mode";
    case PHASE_CONT_TIME: return "Continuous-Time Mode";
    case PHASE_STEP: return "Step Mode";
    case PHASE_TERMINATED: return "Terminated";
    default: return "the error state";
    }
}

bool settable(Instance *m, const VarInfo *v, const char *function) {
    Phase p = m->phase;
    bool ok;
    switch (v->causality) {
    case CA_PARAMETER:
        if (v->variability == VA_TUNABLE)
            ok = p == PHASE_INSTANTIATED || p == PHASE_INIT || p == PHASE_EVENT || p == PHASE_STEP;
        else
            ok = p == PHASE_INSTANTIATED || p == PHASE_INIT;
        break;
    case CA_STRUCTURAL: ok = p == PHASE_INSTANTIATED; break;
    case CA_INPUT:
        if (v->variability == VA_CONTINUOUS)
            ok = p != PHASE_TERMINATED && p != PHASE_FAILED;
        else /* discrete inputs change only at events (Model Exchange) or between steps */
            ok = p == PHASE_INSTANTIATED || p == PHASE_INIT || p == PHASE_EVENT || p == PHASE_STEP;
        break;
    default:
        log_message(m, ST_ERROR, "%s: '%s' is not a parameter or input and cannot be set",
                    function, v->name);
        return false;
    }
    if (!ok)
        log_message(m, ST_ERROR, "%s: '%s' (%s %s) cannot be set in %s", function, v->name,
                    v->variability == VA_CONTINUOUS ? "continuous" : "discrete",
                    v->causality == CA_INPUT ? "input" : "parameter", phase_name(p));
    return ok;
}

void evaluate(Instance *m) {
    if (MODEL.evaluate) MODEL.evaluate(m);
}

Status exit_initialization(Instance *m) {
    Status s = MODEL.initialize ? MODEL.initialize(m) : ST_OK;
    if (s >= ST_ERROR) return s;
    evaluate(m);
    m->phase = m->mode == MODE_ME ? PHASE_EVENT : PHASE_STEP;
    m->last_successful_time = m->time;
    return s;
}

void event_update(Instance *m) {
    m->ev.terminate = false;
    m->ev.states_changed = false;
    if (MODEL.event) MODEL.event(m);
    evaluate(m);
}

/* ---- the Co-Simulation integrator ---------------------------------------------------------- */
static void derivatives_at(Instance *m, double t, const double x[], double f[]) {
    m->time = t;
    MODEL.set_states(m->d, x);
    evaluate(m);
    MODEL.get_derivatives(m->d, f);
}

/* Solve (I - h J) y = b in place (b becomes y) by Gaussian elimination with partial
 * pivoting; A (n x n) is overwritten. Returns 0, or -1 for a singular matrix. */
static int solve_shifted(size_t n, double *A, double *b) {
    for (size_t k = 0; k < n; k++) {
        size_t p = k;
        for (size_t i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > fabs(A[p * n + k])) p = i;
        if (A[p * n + k] == 0.0) return -1;
        if (p != k) {
            for (size_t j = 0; j < n; j++) {
                double t = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = t;
            }
            double t = b[k];
            b[k] = b[p];
            b[p] = t;
        }
        for (size_t i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            for (size_t j = k; j < n; j++) A[i * n + j] -= l * A[k * n + j];
            b[i] -= l * b[k];
        }
    }
    for (size_t k = n; k-- > 0;) {
        for (size_t j = k + 1; j < n; j++) b[k] -= A[k * n + j] * b[j];
        b[k] /= A[k * n + k];
    }
    return 0;
}

/* One step of the model's method from (t, x) over h; leaves the model at (t + h, x_new),
 * evaluated. Returns ST_ERROR (logged) if the step cannot be taken. */
static Status advance(Instance *m, double t, const double x[], double h, double x_new[]) {
    size_t n = MODEL.n_states;
    double *f = m->work + 2 * n, *k = m->work + 3 * n, *J = m->work + 4 * n + 2 * MODEL.n_event_indicators;
    if (n == 0) {
        m->time = t + h;
        evaluate(m);
        return ST_OK;
    }
    derivatives_at(m, t, x, f);
    switch (MODEL.cs_method) {
    case CS_EULER:
        for (size_t i = 0; i < n; i++) x_new[i] = x[i] + h * f[i];
        break;
    case CS_HEUN:
        for (size_t i = 0; i < n; i++) k[i] = x[i] + h * f[i];
        derivatives_at(m, t + h, k, k);
        for (size_t i = 0; i < n; i++) x_new[i] = x[i] + 0.5 * h * (f[i] + k[i]);
        break;
    case CS_LINEARLY_IMPLICIT_EULER:
        MODEL.jacobian(m, J);
        for (size_t i = 0; i < n; i++) {
            for (size_t j = 0; j < n; j++) J[i * n + j] = (i == j ? 1.0 : 0.0) - h * J[i * n + j];
            k[i] = h * f[i];
        }
        if (solve_shifted(n, J, k) != 0) {
            log_message(m, ST_ERROR, "doStep: I - h J is singular at t = %.17g s (h = %g s)", t, h);
            return ST_ERROR;
        }
        for (size_t i = 0; i < n; i++) x_new[i] = x[i] + k[i];
        break;
    }
    m->time = t + h;
    MODEL.set_states(m->d, x_new);
    evaluate(m);
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(x_new[i])) {
            log_message(m, ST_ERROR, "doStep: state %zu is %g at t = %.17g s (step %g s too large "
                        "for the fixed-step integrator?)", i, x_new[i], t + h, h);
            return ST_ERROR;
        }
    }
    return ST_OK;
}

static void indicators(Instance *m, double z[]) {
    if (MODEL.n_event_indicators) MODEL.event_indicators(m, z);
}

/* FMI: a state event is a change of an indicator's domain, z > 0 or z <= 0 */
static bool crossed(const double za[], const double zb[]) {
    for (size_t i = 0; i < MODEL.n_event_indicators; i++)
        if ((za[i] > 0) != (zb[i] > 0)) return true;
    return false;
}

Status do_step(Instance *m, double t, double h, bool *terminated) {
    size_t n = MODEL.n_states, nz = MODEL.n_event_indicators;
    double *xa = m->work, *xb = m->work + n, *za = m->work + 4 * n, *zb = za + nz;
    *terminated = false;
    if (m->terminated_by_model) {
        log_message(m, ST_ERROR, "doStep: the model ended the simulation at t = %.17g s",
                    m->last_successful_time);
        return ST_ERROR;
    }
    if (!(h > 0.0) || !isfinite(t)) {
        log_message(m, ST_ERROR, "doStep: communication step %g s from t = %g s is not valid", h, t);
        return ST_ERROR;
    }
    if (fabs(t - m->time) > 1e-9 * fmax(1.0, fabs(t))) {
        log_message(m, ST_ERROR, "doStep from t = %.17g s, but the FMU is at t = %.17g s", t, m->time);
        return ST_ERROR;
    }
    const double t_end = t + h, eps = 1e-10 * fmax(1.0, fabs(t_end));
    m->time = t;
    /* internal steps end on the grid t + j cs_step (an event inside a step shortens it),
     * the last one at t_end unless the grid reaches t_end within rounding: the result does
     * not depend on how an importer rounds its step sizes */
    size_t j = 1;
    while (m->time < t_end - eps) {
        double ta = m->time, tb = t_end;
        bool event = false;
        if (n) {
            while (t + (double)j * MODEL.cs_step <= ta + eps) j++;
            tb = t + (double)j * MODEL.cs_step;
            if (tb > t_end + eps) tb = t_end;
        }
        if (m->ev.next_time_defined && m->ev.next_time <= tb + eps) { /* a time event first */
            tb = fmax(m->ev.next_time, ta);
            event = true;
        }
        if (n) MODEL.get_states(m->d, xa);
        evaluate(m);
        indicators(m, za);
        if (tb > ta) {
            if (advance(m, ta, xa, tb - ta, xb) != ST_OK) return ST_ERROR;
            indicators(m, zb);
            if (nz && crossed(za, zb)) {
                /* the earliest crossing by bisection on steps of the method from ta: the
                 * first instant after it within 1e-13 relative */
                double lo = ta, hi = tb;
                while (hi - lo > 1e-13 * fmax(1.0, fabs(hi))) {
                    double mid = 0.5 * (lo + hi);
                    if (advance(m, ta, xa, mid - ta, xb) != ST_OK) return ST_ERROR;
                    indicators(m, zb);
                    if (crossed(za, zb)) hi = mid; else lo = mid;
                }
                if (advance(m, ta, xa, hi - ta, xb) != ST_OK) return ST_ERROR;
                event = true;
            }
        }
        if (t_end - m->time < eps) m->time = t_end;
        if (event) {
            event_update(m);
            if (m->ev.terminate) {
                m->terminated_by_model = true;
                m->last_successful_time = m->time;
                *terminated = true;
                log_message(m, ST_OK, "the model ends the simulation at t = %.17g s", m->time);
                return ST_OK;
            }
        }
    }
    m->time = t_end;
    m->last_successful_time = t_end;
    evaluate(m);
    return ST_OK;
}

/* ---- directional derivatives from the model's Jacobian --------------------------------------- */
static int index_of(const unsigned *vrs, unsigned vr) {
    for (size_t i = 0; vrs && i < MODEL.n_states; i++)
        if (vrs[i] == vr) return (int)i;
    return -1;
}

Status directional_derivative(Instance *m, const unsigned unknowns[], size_t n_unknowns,
                              const unsigned knowns[], size_t n_knowns, const double seed[],
                              double sensitivity[], const char *function) {
    size_t n = MODEL.n_states;
    double *J = m->work + 4 * n + 2 * MODEL.n_event_indicators;
    if (!MODEL.jacobian) {
        log_message(m, ST_ERROR, "%s: this model provides no directional derivatives", function);
        return ST_ERROR;
    }
    evaluate(m);
    MODEL.jacobian(m, J);
    for (size_t k = 0; k < n_unknowns; k++) {
        int i = index_of(MODEL.derivative_vrs, unknowns[k]), s = index_of(MODEL.state_vrs, unknowns[k]);
        if (i < 0 && s < 0) {
            log_message(m, ST_ERROR, "%s: unknown %u is not a state derivative or a state", function,
                        unknowns[k]);
            return ST_ERROR;
        }
        double sum = 0.0;
        for (size_t l = 0; l < n_knowns; l++) {
            int j = index_of(MODEL.state_vrs, knowns[l]);
            if (j < 0) {
                log_message(m, ST_ERROR, "%s: known %u is not a continuous state", function, knowns[l]);
                return ST_ERROR;
            }
            sum += (i >= 0 ? J[(size_t)i * n + (size_t)j] : (s == j ? 1.0 : 0.0)) * seed[l];
        }
        sensitivity[k] = sum;
    }
    return ST_OK;
}
