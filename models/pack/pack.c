/* Pack plant: N_PARALLEL cells in parallel per group, N_GROUPS groups in series
 * (models/pack/README.md). Every cell follows the Battery plant's equations,
 * Sattarzadeh et al., Eqs. (1)-(7) (cell_equations.h, shared with models/battery).
 *
 * Cell k (0-based) belongs to group k / N_PARALLEL. The cells of a group share their
 * terminals: with the equivalent circuit, branch j of a group obeys
 *     V_group = a_j - R_j I_j,   a_j = OCV(SOC_j) - V_c,j           (Eq. (3))
 * and the branch currents add up to the group current, the pack current I plus the
 * currents of the group's closed bleed resistors (bleed_j V_group / R_bleed). The
 * split is solved in closed form at every evaluation (group_currents).
 *
 * Heat: Eq. (7) of each cell plus G_neighbour*(T_n - T_k) from each thermal neighbour n
 * (the cells beside it in its group and at the same position in the groups before and
 * after, cosim/pack/arrangement.py).
 *
 * Co-Simulation integration (model_integrate): without thermal coupling the groups are
 * independent, and each is integrated on its own by the glue's Dormand-Prince 5(4)
 * (models/fmi/solver.c) with its own step control and carried step: a 1pNs pack thus
 * integrates every cell exactly as Battery.fmu does. With G_neighbour > 0 the whole
 * pack is one system. In both cases the error norm is the largest per-cell RMS norm
 * (each cell meets the single cell's tolerance). States x of a part: cell-major
 * [SOC, V_c, T, theta, R] of each cell. */
#include <math.h>
#include <stdlib.h>

#include "model_api.h"
#include "cell_equations.h"

#define S(name) (m->s.v[VR_##name])            /* a scalar variable */
#define A(name, k) (m->s.v[VR_##name + (k)])   /* element k (0-based) of an array */
#define NAME(name, k) (VAR_NAME[VR_##name + (k)])

#define N_CELL_STATES 5

/* The state arrays in the cell's state order [SOC, V_c, T, theta, R]. */
static const unsigned CELL_STATE_VR[N_CELL_STATES] = {VR_SOC, VR_V_c, VR_T, VR_theta, VR_R};
static const unsigned CELL_DER_VR[N_CELL_STATES] = {VR_der_SOC, VR_der_V_c, VR_der_T,
                                                    VR_der_theta, VR_der_R};

/* theta and R start from the nominal cell times the cell's spread (initial = calculated):
 * computed while the FMU is initialized, before any check or output reads them. */
static void initial_states(ModelInstance *m) {
    int k;
    if (m->s.phase != PHASE_INSTANTIATED && m->s.phase != PHASE_INIT) return;
    for (k = 0; k < N_CELLS; ++k) {
        A(theta, k) = S(theta_nominal) / A(capacity_scale, k);
        A(R, k) = S(R0_nominal) * A(R0_scale, k);
    }
}

/* The parameters every cell shares (the heat capacity is set per cell, cell_mcp). */
static void cell_parameters(const ModelInstance *m, CellParameters *p) {
    p->tau_RC = S(tau_RC);
    p->C1 = S(C1);
    p->mcp = NAN;
    p->hA = S(h) * S(A_surface);
    p->K_theta[0] = S(K_theta1);
    p->K_theta[1] = S(K_theta2);
    p->K_theta[2] = S(K_theta3);
    p->K_theta[3] = S(K_theta4);
    p->K_theta[4] = S(K_theta5);
    p->K_R[0] = S(K_R1);
    p->K_R[1] = S(K_R2);
    p->K_R[2] = S(K_R3);
    p->K_R[3] = S(K_R4);
    p->K_R[4] = S(K_R5);
    p->aging = 1;
}

/* Heat capacity of cell k [J/K]: m*(c_p*heat_capacity_scale), so that a Battery.fmu with
 * c_p' = c_p*heat_capacity_scale has the same m*c_p'. */
static double cell_mcp(const ModelInstance *m, int k) {
    return S(m) * (S(c_p) * A(heat_capacity_scale, k));
}

/* Heat conducted into cell k from its thermal neighbours [W]. */
static double conduction(const ModelInstance *m, int k) {
    const int j = k % N_PARALLEL, g = k / N_PARALLEL;
    const double T = A(T, k);
    double q = 0.0;
    if (g > 0) q += A(T, k - N_PARALLEL) - T;
    if (j > 0) q += A(T, k - 1) - T;
    if (j < N_PARALLEL - 1) q += A(T, k + 1) - T;
    if (g < N_GROUPS - 1) q += A(T, k + N_PARALLEL) - T;
    return S(G_neighbour) * q;
}

/* Checks of the states and inputs of cell k that every evaluation needs. */
static Status check_cell(ModelInstance *m, int k) {
    if (!isfinite(A(SOC, k))) {
        log_error(m, "%s = %g at t = %g s is not a finite number", NAME(SOC, k), A(SOC, k),
                  m->s.time);
        return ST_ERROR;
    }
    if (!(A(theta, k) > 0.0)) {
        log_error(m, "%s = %g 1/C at t = %g s: the capacity 1/theta must be positive",
                  NAME(theta, k), A(theta, k), m->s.time);
        return ST_ERROR;
    }
    if (N_PARALLEL > 1 ? !(A(R, k) > 0.0) : A(R, k) < 0.0) {
        log_error(m, "%s = %g Ohm at t = %g s: the series resistance must %s", NAME(R, k), A(R, k),
                  m->s.time,
                  N_PARALLEL > 1 ? "be positive (the current split of a parallel group needs it)"
                                 : "not be negative");
        return ST_ERROR;
    }
    if (!(A(bleed, k) >= 0.0 && A(bleed, k) <= 1.0)) {
        log_error(m, "%s = %g at t = %g s: the bleed switch must be in [0, 1]", NAME(bleed, k),
                  A(bleed, k), m->s.time);
        return ST_ERROR;
    }
    return ST_OK;
}

/* Outputs and derivatives of the cells of group g; with coupled = 0 the conduction
 * between cells is left out (G_neighbour = 0). */
static Status evaluate_group(ModelInstance *m, int g, int coupled) {
    const int k0 = g * N_PARALLEL;
    const double I = S(I), rb = S(R_bleed);
    double a[N_PARALLEL], ocv[N_PARALLEL], mu[N_PARALLEL], I_cell[N_PARALLEL];
    double gb = 0.0, v_group = 0.0;
    int j, v_from_cell = 0;
    CellParameters p;
    Status status;

    for (j = 0; j < N_PARALLEL; ++j) {
        const int k = k0 + j;
        if ((status = check_cell(m, k)) != ST_OK) return status;
        cell_ocv(A(SOC, k), &ocv[j], &mu[j]);
        a[j] = ocv[j] - A(V_c, k);
        if (A(bleed, k) != 0.0) gb += A(bleed, k) / rb; /* the group's bleed conductance [S] */
    }

    /* the exact split of the group current between the branches */
    if (N_PARALLEL == 1) {
        if (gb == 0.0) {
            I_cell[0] = I; /* a series cell carries the pack current */
            v_from_cell = 1; /* the group voltage is the cell's Eq. (3), below */
        } else {
            const double R = A(R, k0);
            v_group = (a[0] - I * R) / (1.0 + gb * R);
            I_cell[0] = I + gb * v_group;
        }
    } else {
        /* V = a_j - R_j I_j, sum_j I_j = I + gb V: with G_j = 1/R_j, Gs = sum G_j and the
         * conductance-weighted mean abar = sum G_j a_j / Gs, V = abar - dv with
         * dv = (I + gb abar)/(Gs + gb), I_j = G_j ((a_j - abar) + dv). The differences
         * are taken from the first branch, d_j = a_j - a_0 (exact: the a_j are close),
         * and dbar = abar - a_0, so that sum_j G_j (d_j - dbar) vanishes to the
         * rounding of millivolts, not volts: the branch currents add up to the group
         * current to a few ulps whatever the number of branches. */
        double G[N_PARALLEL], gs = 0.0, dbar = 0.0, abar, dv;
        for (j = 0; j < N_PARALLEL; ++j) {
            G[j] = 1.0 / A(R, k0 + j);
            gs += G[j];
            dbar += G[j] * (a[j] - a[0]);
        }
        dbar /= gs;
        abar = a[0] + dbar;
        dv = (I + gb * abar) / (gs + gb);
        v_group = abar - dv;
        for (j = 0; j < N_PARALLEL; ++j) I_cell[j] = G[j] * (((a[j] - a[0]) - dbar) + dv);
    }

    cell_parameters(m, &p);
    for (j = 0; j < N_PARALLEL; ++j) {
        const int k = k0 + j;
        CellState x;
        CellInputs u;
        CellOutputs y;
        p.mcp = cell_mcp(m, k);
        x.soc = A(SOC, k);
        x.v_c = A(V_c, k);
        x.T = A(T, k);
        x.theta = A(theta, k);
        x.R = A(R, k);
        u.I = I_cell[j];
        u.T_inf = S(T_inf);
        u.f = A(f, k);
        u.q_in = coupled ? conduction(m, k) : 0.0;
        u.dod = A(DOD, k);
        cell_equations(&p, &x, &u, ocv[j], mu[j], &y);
        A(OCV, k) = y.ocv;
        A(V_t, k) = y.v_t;
        A(I_cell, k) = I_cell[j];
        A(der_SOC, k) = y.der_soc;
        A(der_V_c, k) = y.der_v_c;
        A(der_T, k) = y.der_T;
        A(der_theta, k) = y.der_theta;
        A(der_R, k) = y.der_R;
        if (v_from_cell) v_group = y.v_t;
    }
    A(V_group, g) = v_group;
    for (j = 0; j < N_PARALLEL; ++j)
        A(I_bleed, k0 + j) = A(bleed, k0 + j) != 0.0 ? A(bleed, k0 + j) * v_group / rb : 0.0;
    return ST_OK;
}

Status model_evaluate(ModelInstance *m) {
    const int coupled = S(G_neighbour) > 0.0;
    double v_pack = 0.0;
    int g;
    Status status;
    initial_states(m);
    for (g = 0; g < N_GROUPS; ++g) {
        if ((status = evaluate_group(m, g, coupled)) != ST_OK) return status;
        v_pack += A(V_group, g);
    }
    S(V_pack) = v_pack;
    return ST_OK;
}

/* ---- Co-Simulation: the groups one by one, or the coupled pack ----------------------- */

typedef struct {
    int first_group, n_groups; /* the part being integrated */
    int coupled;
} Part;

/* x (cell-major) <-> the state arrays */
static void load_states(ModelInstance *m, const Part *part, const double *x) {
    const int k0 = part->first_group * N_PARALLEL, nk = part->n_groups * N_PARALLEL;
    int c, i;
    for (c = 0; c < nk; ++c)
        for (i = 0; i < N_CELL_STATES; ++i) m->s.v[CELL_STATE_VR[i] + k0 + c] = x[c * N_CELL_STATES + i];
}

static Status part_rhs(ModelInstance *m, void *context, const double *x, double *dxdt) {
    const Part *part = (const Part *)context;
    const int k0 = part->first_group * N_PARALLEL, nk = part->n_groups * N_PARALLEL;
    int g, c, i;
    Status status;
    load_states(m, part, x);
    for (g = part->first_group; g < part->first_group + part->n_groups; ++g)
        if ((status = evaluate_group(m, g, part->coupled)) != ST_OK) return status;
    for (c = 0; c < nk; ++c)
        for (i = 0; i < N_CELL_STATES; ++i) dxdt[c * N_CELL_STATES + i] = m->s.v[CELL_DER_VR[i] + k0 + c];
    return ST_OK;
}

Status model_integrate(ModelInstance *m, double h) {
    const int coupled = S(G_neighbour) > 0.0;
    const int n_parts = coupled ? 1 : N_GROUPS, groups_per_part = coupled ? N_GROUPS : 1;
    const int nk = groups_per_part * N_PARALLEL, n = nk * N_CELL_STATES;
    double *buffer = (double *)malloc(sizeof(double) * (size_t)n * (SOLVER_WORK_PER_STATE + 2));
    double *x, *nominal;
    SolverProblem problem;
    Part part;
    Status status = ST_OK;
    int q, c, i;

    if (!buffer) {
        log_error(m, "doStep: out of memory for the integrator of %d states", n);
        return ST_ERROR;
    }
    x = buffer + (size_t)n * SOLVER_WORK_PER_STATE;
    nominal = x + n;
    for (c = 0; c < nk; ++c)
        for (i = 0; i < N_CELL_STATES; ++i) nominal[c * N_CELL_STATES + i] = STATE_NOMINAL[i * N_CELLS];
    problem.n = n;
    problem.norm_block = N_CELL_STATES;
    problem.nominal = nominal;
    problem.rhs = part_rhs;
    problem.context = &part;
    problem.work = buffer;
    part.n_groups = groups_per_part;
    part.coupled = coupled;
    for (q = 0; q < n_parts && status == ST_OK; ++q) {
        const int k0 = q * nk;
        part.first_group = q * groups_per_part;
        for (c = 0; c < nk; ++c)
            for (i = 0; i < N_CELL_STATES; ++i) x[c * N_CELL_STATES + i] = m->s.v[CELL_STATE_VR[i] + k0 + c];
        status = solver_integrate(m, &problem, x, &m->s.solver_h[q], h);
        if (status == ST_OK) load_states(m, &part, x);
    }
    free(buffer);
    if (status != ST_OK) {
        m->s.dirty = 1;
        return status;
    }
    /* the last evaluation of every part was at its final state (the accepted step's
     * FSAL stage): the outputs are current but for their sum */
    {
        double v_pack = 0.0;
        int g;
        for (g = 0; g < N_GROUPS; ++g) v_pack += A(V_group, g);
        S(V_pack) = v_pack;
    }
    m->s.dirty = 0;
    return ST_OK;
}

/* ---- checks ------------------------------------------------------------------------------ */

Status model_check_parameters(ModelInstance *m) {
    int k;
    initial_states(m);
    if (!(S(tau_RC) > 0.0) || !(S(C1) > 0.0)) {
        log_error(m, "tau_RC = %g s and C1 = %g F must be positive", S(tau_RC), S(C1));
        return ST_ERROR;
    }
    if (S(h) < 0.0 || S(A_surface) < 0.0) {
        log_error(m, "h = %g W/(m2.K) and A_surface = %g m2 must not be negative", S(h),
                  S(A_surface));
        return ST_ERROR;
    }
    if (!(S(G_neighbour) >= 0.0)) {
        log_error(m, "G_neighbour = %g W/K must not be negative", S(G_neighbour));
        return ST_ERROR;
    }
    if (!(S(R_bleed) > 0.0)) {
        log_error(m, "R_bleed = %g Ohm must be positive", S(R_bleed));
        return ST_ERROR;
    }
    if (!(S(theta_nominal) > 0.0) || S(R0_nominal) < 0.0) {
        log_error(m, "theta_nominal = %g 1/C must be positive and R0_nominal = %g Ohm not negative",
                  S(theta_nominal), S(R0_nominal));
        return ST_ERROR;
    }
    if (!(S(T_inf) > 0.0)) {
        log_error(m, "temperatures must be positive in K: T_inf = %g K", S(T_inf));
        return ST_ERROR;
    }
    for (k = 0; k < N_CELLS; ++k) {
        const double mcp = cell_mcp(m, k);
        if (!(mcp > 0.0)) {
            log_error(m, "heat capacity of cell %d: m*(c_p*%s) = %g*(%g*%g) J/K must be positive",
                      k + 1, NAME(heat_capacity_scale, k), S(m), S(c_p), A(heat_capacity_scale, k));
            return ST_ERROR;
        }
        if (!(A(capacity_scale, k) > 0.0) || !(A(R0_scale, k) >= 0.0)) {
            log_error(m, "%s = %g must be positive and %s = %g not negative", NAME(capacity_scale, k),
                      A(capacity_scale, k), NAME(R0_scale, k), A(R0_scale, k));
            return ST_ERROR;
        }
        if (!(A(T, k) > 0.0)) {
            log_error(m, "temperatures must be positive in K: %s = %g K", NAME(T, k), A(T, k));
            return ST_ERROR;
        }
    }
    return model_check_state(m);
}

Status model_check_state(ModelInstance *m) {
    const double tol = S(SOC_tolerance);
    int k;
    for (k = 0; k < N_CELLS; ++k) {
        const double soc = A(SOC, k);
        if (soc < -tol || soc > 1.0 + tol) {
            log_error(m, "%s = %.6f at t = %g s left [0, 1] by more than SOC_tolerance = %g: cell %d "
                      "(group %d) is %s", NAME(SOC, k), soc, m->s.time, tol, k + 1, k / N_PARALLEL + 1,
                      soc < 0.0 ? "over-discharged" : "over-charged");
            return ST_ERROR;
        }
        if (!(A(theta, k) > 0.0)) {
            log_error(m, "%s = %g 1/C at t = %g s: the capacity 1/theta must be positive",
                      NAME(theta, k), A(theta, k), m->s.time);
            return ST_ERROR;
        }
    }
    return ST_OK;
}
