/* The simulation loops.
 *
 * Co-Simulation (FMI 2.0 sec. 4.2.2, FMI 3.0 sec. 4.2): at each communication point
 * t_k = t0 + k h (the last step shortened to end at the stop time) the inputs of t_k are
 * set, doStep(t_k, t_{k+1} - t_k) is called and the outputs are recorded at t_{k+1}.
 *
 * Model Exchange (FMI 2.0 sec. 3.1, FMI 3.0 sec. 3.1): explicit Euler on a fixed step,
 * or Dormand-Prince 5(4) with step-size control (error per state scaled by
 * rtol (|x| + nominal)); the integration stops at output points, time events
 * (nextEventTime), input rows and state events. A state event is a change of an event
 * indicator's domain (z > 0 or z <= 0) over an accepted step; its instant is found by
 * bisection on steps of the method from the step's start, to 1e-13 relative, and the
 * event is handled at the first instant after the change. Outputs are recorded at the
 * output points (after an event at that instant) and where the FMU ends the simulation. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "host.h"

typedef struct {
    Variable *var;
    Cell *value; /* count elements: the start value, then the table's (not owned) */
    int *col;    /* the table column of each element, -1 for none */
} InputVar;

enum { INPUTS_ALL, INPUTS_CONTINUOUS };

typedef struct {
    Fmu *f;
    const Settings *s;
    InputVar *in;
    size_t n_in;
    bool fatal;
    /* Model Exchange */
    size_t nx, nz;
    double *x, *dx, *z, *nominal, *k[7], *xs, *x_new, *z_new, *x_try;
    double h; /* Dormand-Prince step for the next step [s]; 0: estimate */
    bool next_defined;
    double next_time;
    long n_steps, n_rejected, n_events;
} Sim;

static double tol_t(double t) { return 1e-12 * fmax(1.0, fabs(t)); }

/* a failed call: the message, and after Fatal no more calls */
static int failed(Sim *sim, HostStatus st, double t) {
    host_error("%s returned %s at t = %.17g s", sim->f->last_function ? sim->f->last_function : "a call",
               status_name(st), t);
    if (st == HS_FATAL) sim->fatal = true;
    return -1;
}
#define TRY(call, t) \
    do { \
        HostStatus st_ = (call); \
        if (st_ >= HS_DISCARD) return failed(sim, st_, (t)); \
    } while (0)

/* ---- inputs ----------------------------------------------------------------------------- */
static int setup_inputs(Sim *sim) {
    InputTable *t = sim->s->inputs;
    if (!t) return 0;
    sim->in = calloc(t->n_col ? t->n_col : 1, sizeof(InputVar));
    for (size_t j = 0; j < t->n_col; j++) {
        Variable *v = t->col[j].var;
        size_t i;
        for (i = 0; i < sim->n_in && sim->in[i].var != v; i++) {}
        if (i == sim->n_in) {
            InputVar *iv = &sim->in[sim->n_in++];
            char err[512];
            iv->var = v;
            iv->value = calloc(v->count, sizeof(Cell));
            iv->col = malloc(v->count * sizeof(int));
            for (size_t e = 0; e < v->count; e++) iv->col[e] = -1;
            /* the elements without a column keep the start value */
            if (v->start && value_parse(v, v->start, iv->value, err, sizeof err)) {}
        }
        sim->in[i].col[t->col[j].element] = (int)j;
    }
    return 0;
}

static int apply_inputs(Sim *sim, double time, int which) {
    for (size_t i = 0; i < sim->n_in; i++) {
        InputVar *iv = &sim->in[i];
        if (which == INPUTS_CONTINUOUS && !iv->var->continuous) continue;
        for (size_t e = 0; e < iv->var->count; e++)
            if (iv->col[e] >= 0) table_value(sim->s->inputs, (size_t)iv->col[e], time, &iv->value[e]);
        TRY(sim->f->api->set(sim->f, iv->var, iv->value), time);
    }
    return 0;
}

static int record(Sim *sim, double t) {
    TRY(output_row(sim->s->out, sim->f, t), t);
    return 0;
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */
static int run_cs(Sim *sim) {
    const Settings *s = sim->s;
    double t = s->start_time;
    for (long k = 0; t < s->stop_time; k++) {
        double t_next = s->start_time + (double)(k + 1) * s->step, t_last;
        bool terminate;
        if (t_next > s->stop_time || s->stop_time - t_next < 1e-9 * s->step) t_next = s->stop_time;
        if (apply_inputs(sim, t, INPUTS_ALL)) return -1;
        TRY(sim->f->api->do_step(sim->f, t, t_next - t, &terminate, &t_last), t);
        if (terminate) {
            if (record(sim, t_last)) return -1;
            host_note("the FMU ended the simulation at t = %.17g s", t_last);
            return 0;
        }
        t = t_next;
        if (record(sim, t)) return -1;
    }
    return 0;
}

/* ---- Model Exchange ------------------------------------------------------------------- */
static int rhs(Sim *sim, double t, const double *x, double *dx) {
    Fmu *f = sim->f;
    TRY(f->api->set_time(f, t), t);
    if (apply_inputs(sim, t, INPUTS_CONTINUOUS)) return -1;
    if (sim->nx) {
        TRY(f->api->set_states(f, x, sim->nx), t);
        TRY(f->api->get_derivatives(f, dx, sim->nx), t);
    }
    return 0;
}

static int indicators(Sim *sim, double t, const double *x, double *z) {
    Fmu *f = sim->f;
    TRY(f->api->set_time(f, t), t);
    if (apply_inputs(sim, t, INPUTS_CONTINUOUS)) return -1;
    if (sim->nx) TRY(f->api->set_states(f, x, sim->nx), t);
    if (sim->nz) TRY(f->api->get_event_indicators(f, z, sim->nz), t);
    return 0;
}

static bool crossed(const Sim *sim, const double *za, const double *zb) {
    for (size_t i = 0; i < sim->nz; i++)
        if ((za[i] > 0) != (zb[i] > 0)) return true;
    return false;
}

/* Dormand & Prince (1980), RK5(4)7M: the 5th order solution and the embedded error */
static const double C[7] = { 0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1, 1 };
static const double A[7][6] = {
    { 0 },
    { 1.0 / 5 },
    { 3.0 / 40, 9.0 / 40 },
    { 44.0 / 45, -56.0 / 15, 32.0 / 9 },
    { 19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729 },
    { 9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656 },
    { 35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84 },
};
static const double E[7] = { 71.0 / 57600, 0, -71.0 / 16695, 71.0 / 1920, -17253.0 / 339200, 22.0 / 525, -1.0 / 40 };

/* one step of the solver from (t, x) with derivative f0 over h into x_out; with err, the
 * Dormand-Prince error norm (<= 1: accepted), and k[6] = f(t + h, x_out) */
static int step(Sim *sim, double t, const double *x, const double *f0, double h, double *x_out, double *err) {
    size_t n = sim->nx;
    if (sim->s->solver == SOLVER_EULER || n == 0) {
        for (size_t i = 0; i < n; i++) x_out[i] = x[i] + h * f0[i];
        if (err) *err = 0.0;
        return 0;
    }
    memcpy(sim->k[0], f0, n * sizeof(double));
    for (int st = 1; st < 7; st++) {
        for (size_t i = 0; i < n; i++) {
            double acc = 0.0;
            for (int j = 0; j < st; j++) acc += A[st][j] * sim->k[j][i];
            sim->xs[i] = x[i] + h * acc;
        }
        if (rhs(sim, t + C[st] * h, sim->xs, sim->k[st])) return -1;
    }
    memcpy(x_out, sim->xs, n * sizeof(double)); /* stage 7 is at the 5th order solution */
    if (err) {
        double sum = 0.0, rtol = sim->s->tolerance;
        for (size_t i = 0; i < n; i++) {
            double e = 0.0;
            for (int j = 0; j < 7; j++) e += E[j] * sim->k[j][i];
            e *= h;
            double sc = rtol * (fmax(fabs(x[i]), fabs(x_out[i])) + sim->nominal[i]);
            sum += (e / sc) * (e / sc);
        }
        *err = sqrt(sum / (double)n);
    }
    return 0;
}

/* Hairer, Norsett & Wanner, Solving ODEs I, II.4: a starting step */
static double first_step(Sim *sim, double t, double span) {
    size_t n = sim->nx;
    double d0 = 0, d1 = 0, h0;
    if (!n) return span;
    for (size_t i = 0; i < n; i++) {
        double sc = sim->s->tolerance * (fabs(sim->x[i]) + sim->nominal[i]);
        d0 += (sim->x[i] / sc) * (sim->x[i] / sc);
        d1 += (sim->dx[i] / sc) * (sim->dx[i] / sc);
    }
    d0 = sqrt(d0 / (double)n);
    d1 = sqrt(d1 / (double)n);
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    (void)t;
    return fmin(h0, span);
}

/* integrate from the current point towards t_target; stops earlier at a state event or a
 * step event. *event: the FMU needs Event Mode; *terminate: it ends the simulation. */
static int advance_to(Sim *sim, double *t_io, double t_target, bool *event, bool *terminate) {
    Fmu *f = sim->f;
    size_t n = sim->nx;
    double t = *t_io;
    *event = *terminate = false;
    while (t < t_target) {
        double h, err = 0.0;
        bool last = false;
        if (n == 0) h = t_target - t;
        else if (sim->s->solver == SOLVER_EULER) h = sim->s->fixed_step;
        else {
            if (sim->h <= 0.0) sim->h = first_step(sim, t, t_target - t);
            h = sim->h;
        }
        if (t + h >= t_target - tol_t(t_target)) {
            h = t_target - t;
            last = true;
        }
        if (step(sim, t, sim->x, sim->dx, h, sim->x_new, &err)) return -1;
        if (err > 1.0) { /* rejected */
            sim->n_rejected++;
            sim->h = h * fmax(0.2, 0.9 * pow(err, -0.2));
            if (sim->h < 1e-14 * fmax(1.0, fabs(t))) {
                host_error("the step size fell to %g s at t = %.17g s (tolerance %g): cannot integrate on",
                           sim->h, t, sim->s->tolerance);
                return -1;
            }
            continue;
        }
        if (sim->s->solver == SOLVER_RK45 && n) sim->h = h * fmin(5.0, err > 0 ? 0.9 * pow(err, -0.2) : 5.0);
        double t_new = last ? t_target : t + h;
        bool located = false;
        if (indicators(sim, t_new, sim->x_new, sim->z_new)) return -1;
        if (sim->nz && crossed(sim, sim->z, sim->z_new)) {
            double lo = t, hi = t_new;
            while (hi - lo > 1e-13 * fmax(1.0, fabs(hi))) {
                double mid = 0.5 * (lo + hi);
                if (step(sim, t, sim->x, sim->dx, mid - t, sim->x_try, NULL)) return -1;
                if (indicators(sim, mid, sim->x_try, sim->z_new)) return -1;
                if (crossed(sim, sim->z, sim->z_new)) hi = mid; else lo = mid;
            }
            if (hi < t_new) {
                if (step(sim, t, sim->x, sim->dx, hi - t, sim->x_new, NULL)) return -1;
                t_new = hi;
            }
            if (indicators(sim, t_new, sim->x_new, sim->z_new)) return -1;
            located = true;
            *event = true;
        }
        /* accept: the FMU at the new point */
        t = t_new;
        memcpy(sim->x, sim->x_new, n * sizeof(double));
        memcpy(sim->z, sim->z_new, sim->nz * sizeof(double));
        /* the derivative there: the last stage (same point) unless the step was cut; the
         * indicators left the FMU at (t, x) */
        if (sim->s->solver == SOLVER_RK45 && n && !located) memcpy(sim->dx, sim->k[6], n * sizeof(double));
        else if (rhs(sim, t, sim->x, sim->dx)) return -1;
        sim->n_steps++;
        bool enter = false, term = false;
        TRY(f->api->completed_integrator_step(f, &enter, &term), t);
        if (term) *terminate = true;
        if (enter) *event = true;
        if (*event || *terminate) break;
    }
    *t_io = t;
    return 0;
}

/* event iteration in Event Mode (FMI 2 fmi2NewDiscreteStates, FMI 3 fmi3UpdateDiscreteStates) */
static int event_iteration(Sim *sim, double t, bool *terminate, bool *states_changed, bool *nominals_changed) {
    EventResult r;
    bool again;
    int n = 0;
    *terminate = *states_changed = *nominals_changed = false;
    do {
        memset(&r, 0, sizeof r);
        TRY(sim->f->api->update_discrete_states(sim->f, &again, &r), t);
        *states_changed |= r.states_changed;
        *nominals_changed |= r.nominals_changed;
        if (r.terminate) {
            *terminate = true;
            return 0;
        }
        if (++n > 1000) {
            host_error("the event iteration at t = %.17g s did not settle in 1000 updates", t);
            return -1;
        }
    } while (again);
    sim->next_defined = r.next_time_defined;
    sim->next_time = r.next_time;
    return 0;
}

static int run_me(Sim *sim) {
    Fmu *f = sim->f;
    const Settings *s = sim->s;
    double t = s->start_time;
    bool terminate, changed, nominals;
    if (event_iteration(sim, t, &terminate, &changed, &nominals)) return -1;
    if (terminate) {
        host_note("the FMU ended the simulation at t = %.17g s", t);
        return record(sim, t);
    }
    TRY(f->api->enter_continuous_time_mode(f), t);
    TRY(f->api->sizes(f, &sim->nx, &sim->nz), t);
    size_t n = sim->nx ? sim->nx : 1, nz = sim->nz ? sim->nz : 1;
    sim->x = calloc(n, sizeof(double));
    sim->dx = calloc(n, sizeof(double));
    sim->nominal = calloc(n, sizeof(double));
    sim->xs = calloc(n, sizeof(double));
    sim->x_new = calloc(n, sizeof(double));
    sim->x_try = calloc(n, sizeof(double));
    sim->z = calloc(nz, sizeof(double));
    sim->z_new = calloc(nz, sizeof(double));
    for (int j = 0; j < 7; j++) sim->k[j] = calloc(n, sizeof(double));
    if (sim->nx) {
        TRY(f->api->get_states(f, sim->x, sim->nx), t);
        TRY(f->api->get_nominals(f, sim->nominal, sim->nx), t);
        for (size_t i = 0; i < sim->nx; i++)
            if (!(sim->nominal[i] > 0) || !isfinite(sim->nominal[i])) sim->nominal[i] = 1.0;
    }
    if (rhs(sim, t, sim->x, sim->dx) || indicators(sim, t, sim->x, sim->z)) return -1;
    if (record(sim, t)) return -1;
    for (long k = 0; t < s->stop_time;) {
        double t_out = s->start_time + (double)(k + 1) * s->step, target;
        bool event, time_event, input_event = false;
        if (t_out > s->stop_time || s->stop_time - t_out < 1e-9 * s->step) t_out = s->stop_time;
        target = t_out;
        if (sim->next_defined && sim->next_time < target) target = fmax(sim->next_time, t);
        if (s->inputs) target = fmin(target, table_next_time(s->inputs, t));
        if (advance_to(sim, &t, target, &event, &terminate)) return -1;
        if (terminate) {
            host_note("the FMU ended the simulation at t = %.17g s", t);
            return record(sim, t);
        }
        time_event = sim->next_defined && t >= sim->next_time - tol_t(sim->next_time);
        if (s->inputs) input_event = table_discrete_change_at(s->inputs, t);
        if (event || time_event || input_event) {
            sim->n_events++;
            TRY(f->api->enter_event_mode(f), t);
            if (apply_inputs(sim, t, INPUTS_ALL)) return -1;
            if (event_iteration(sim, t, &terminate, &changed, &nominals)) return -1;
            if (terminate) {
                host_note("the FMU ended the simulation at t = %.17g s", t);
                return record(sim, t);
            }
            TRY(f->api->enter_continuous_time_mode(f), t);
            if (changed && sim->nx) TRY(f->api->get_states(f, sim->x, sim->nx), t);
            if (nominals && sim->nx) TRY(f->api->get_nominals(f, sim->nominal, sim->nx), t);
            if (rhs(sim, t, sim->x, sim->dx) || indicators(sim, t, sim->x, sim->z)) return -1;
            sim->h = 0.0; /* a new start */
        }
        if (t >= t_out - tol_t(t_out)) {
            t = t_out;
            if (record(sim, t)) return -1;
            k++;
        }
    }
    if (f->log_level == 0)
        host_note("Model Exchange: %ld steps, %ld rejected, %ld events", sim->n_steps, sim->n_rejected,
                  sim->n_events);
    return 0;
}

/* ---- the run ------------------------------------------------------------------------------ */
int simulate(Fmu *f, const Settings *s) {
    Sim sim;
    int rc = -1;
    memset(&sim, 0, sizeof sim);
    sim.f = f;
    sim.s = s;
    setup_inputs(&sim);
    HostStatus st = f->api->instantiate(f);
    if (st >= HS_ERROR) {
        host_error("%s failed (see the FMU's messages above)", f->last_function);
        return 1;
    }
    for (size_t i = 0; i < s->n_start; i++) {
        st = f->api->set(f, s->start_var[i], s->start_value[i]);
        if (st >= HS_DISCARD) {
            host_error("setting the start value of '%s' failed (%s)", s->start_var[i]->name, status_name(st));
            sim.fatal = st == HS_FATAL;
            goto done;
        }
    }
    st = f->api->enter_initialization(f, s->start_time, s->stop_time, s->tolerance, s->tolerance_defined);
    if (st >= HS_DISCARD) {
        failed(&sim, st, s->start_time);
        goto done;
    }
    if (apply_inputs(&sim, s->start_time, INPUTS_ALL)) goto done;
    st = f->api->exit_initialization(f);
    if (st >= HS_DISCARD) {
        failed(&sim, st, s->start_time);
        goto done;
    }
    if (f->interface == IF_CS) {
        if (record(&sim, s->start_time) || run_cs(&sim)) goto done;
    } else if (run_me(&sim)) {
        goto done;
    }
    st = f->api->terminate(f);
    if (st >= HS_ERROR) {
        failed(&sim, st, s->stop_time);
        goto done;
    }
    rc = 0;
done:
    if (!sim.fatal) f->api->free_instance(f);
    return rc ? 1 : 0;
}

void host_error(const char *fmt, ...) {
    va_list ap;
    fputs("cosim-host: error: ", stderr);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

void host_note(const char *fmt, ...) {
    va_list ap;
    fputs("cosim-host: ", stderr);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

const char *status_name(HostStatus s) {
    static const char *names[] = { "OK", "Warning", "Discard", "Error", "Fatal" };
    return (unsigned)s <= HS_FATAL ? names[s] : "?";
}
