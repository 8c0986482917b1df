/* Battery plant: Sattarzadeh et al., "Feedback-based Fault-tolerant and Health-adaptive
 * Optimal Charging of Batteries", Eqs. (1)-(7).
 *
 * States x = [SOC, V_c, T, theta, R]; inputs I (> 0 discharge), T_inf, f, DOD,
 * theta_ext, R_ext. The equations are in cell_equations.h (shared with the pack plant,
 * models/pack); this file maps the FMU variables onto them and checks them. Value
 * references VR_<name> and the OCV / entropy tables come from model_config.h,
 * generated from model.toml and the cell file by cosim/build.py. */
#include <math.h>

#include "model_api.h"
#include "cell_equations.h"

#define V(name) (m->s.v[VR_##name])

Status model_evaluate(ModelInstance *m) {
    const int external = V(use_external_aging) != 0.0;
    CellParameters p;
    CellState x;
    CellInputs u;
    CellOutputs y;
    double ocv, mu;

    if (!isfinite(V(SOC))) {
        log_error(m, "SOC = %g at t = %g s is not a finite number", V(SOC), m->s.time);
        return ST_ERROR;
    }
    if (external) {
        /* a co-simulated aging model drives theta and R (states follow the inputs) */
        V(theta) = V(theta_ext);
        V(R) = V(R_ext);
    }
    if (!(V(theta) > 0.0)) {
        log_error(m, "theta = %g 1/C at t = %g s: the capacity 1/theta must be positive%s", V(theta),
                  m->s.time, external ? " (input theta_ext)" : "");
        return ST_ERROR;
    }
    if (V(R) < 0.0) {
        log_error(m, "R = %g Ohm at t = %g s: the series resistance must not be negative%s", V(R),
                  m->s.time, external ? " (input R_ext)" : "");
        return ST_ERROR;
    }

    p.tau_RC = V(tau_RC);
    p.C1 = V(C1);
    p.mcp = V(m) * V(c_p);
    p.hA = V(h) * V(A_surface);
    p.K_theta[0] = V(K_theta1);
    p.K_theta[1] = V(K_theta2);
    p.K_theta[2] = V(K_theta3);
    p.K_theta[3] = V(K_theta4);
    p.K_theta[4] = V(K_theta5);
    p.K_R[0] = V(K_R1);
    p.K_R[1] = V(K_R2);
    p.K_R[2] = V(K_R3);
    p.K_R[3] = V(K_R4);
    p.K_R[4] = V(K_R5);
    p.aging = !external;
    x.soc = V(SOC);
    x.v_c = V(V_c);
    x.T = V(T);
    x.theta = V(theta);
    x.R = V(R);
    u.I = V(I);
    u.T_inf = V(T_inf);
    u.f = V(f);
    u.q_in = 0.0;
    u.dod = V(DOD);

    cell_ocv(x.soc, &ocv, &mu);
    cell_equations(&p, &x, &u, ocv, mu, &y);

    V(OCV) = y.ocv;
    V(mu) = y.mu;
    V(V_t) = y.v_t;
    V(capacity_Ah) = 1.0 / (3600.0 * x.theta);
    V(Q_irreversible) = y.q_irr;
    V(Q_reversible) = y.q_rev;
    V(Q_fault) = V(f);
    V(Q_cooling) = y.q_cool;
    V(der_SOC) = y.der_soc;
    V(der_V_c) = y.der_v_c;
    V(der_T) = y.der_T;
    V(der_theta) = y.der_theta;
    V(der_R) = y.der_R;
    return ST_OK;
}

Status model_check_parameters(ModelInstance *m) {
    if (!(V(m) * V(c_p) > 0.0)) {
        log_error(m, "heat capacity m*c_p = %g*%g J/K must be positive (parameters m, c_p)", V(m),
                  V(c_p));
        return ST_ERROR;
    }
    if (!(V(tau_RC) > 0.0) || !(V(C1) > 0.0)) {
        log_error(m, "tau_RC = %g s and C1 = %g F must be positive", V(tau_RC), V(C1));
        return ST_ERROR;
    }
    if (V(h) < 0.0 || V(A_surface) < 0.0) {
        log_error(m, "h = %g W/(m2.K) and A_surface = %g m2 must not be negative", V(h),
                  V(A_surface));
        return ST_ERROR;
    }
    if (!(V(T) > 0.0) || !(V(T_inf) > 0.0)) {
        log_error(m, "temperatures must be positive in K: T = %g K, T_inf = %g K", V(T), V(T_inf));
        return ST_ERROR;
    }
    return model_check_state(m);
}

Status model_check_state(ModelInstance *m) {
    const double soc = V(SOC), tol = V(SOC_tolerance);
    if (soc < -tol || soc > 1.0 + tol) {
        log_error(m, "SOC = %.6f at t = %g s left [0, 1] by more than SOC_tolerance = %g: the cell is %s",
                  soc, m->s.time, tol, soc < 0.0 ? "over-discharged" : "over-charged");
        return ST_ERROR;
    }
    if (!(V(theta) > 0.0)) {
        log_error(m, "theta = %g 1/C at t = %g s: the capacity 1/theta must be positive", V(theta),
                  m->s.time);
        return ST_ERROR;
    }
    return ST_OK;
}
