/* One tick of the ChargeController stack (cosim/control/stack.py) in C, for speed.
 *
 * The Python classes are the reference and the only definition of the control laws:
 * this file transcribes, operation by operation and in the same order, the Mode 1 (LQ)
 * tick of
 *   StateEstimator.update        (cosim/estimation/ekf.py)
 *   DecisionMaker.decide         (cosim/control/decision.py)
 *   LQCharger.command            (cosim/control/lq.py; GainSlice.gains inlined)
 *   CurrentLimiter.charge_bound  (cosim/control/limits.py)
 *   SlidingModeFaultObserver.advance (cosim/estimation/fault_observer.py)
 * so that, compiled without floating-point contraction (-ffp-contract=off, no
 * -ffast-math) and with the same libm, every result is the same double as Python's
 * (tests/test_control_stack_kernel.py asserts it bit for bit). The re-plan
 * (GainSlice.plan, numpy, once a minute) and re-slicing of the gain table are calls back
 * into Python; everything else that is not this plain path - the first sample, a changed
 * step, Mode 2, a division by zero or a NaN where Python would raise - is handed to the
 * Python step ("bail"), which then runs the tick from the same state.
 *
 * All or nothing: a tick works on a copy of the state and commits it only at its end, so
 * a bail leaves the state as it was before the tick.
 *
 * State ownership (cosim/control/fastpath.py): while the kernel owns the state, the
 * Python objects are stale; reading them through the controller pulls the state back
 * (owner := Python), and the next kernel tick pushes it (owner := kernel).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* The state and constants, in the order of cosim.control.fastpath.FIELDS (checked when
 * the module is loaded). e_: estimator, d_: decision maker, q: LQ charger, l_: current
 * limiter, o_: fault observer, c_: the stack. */
#define FIELDS                                                                            \
    X(e_soc) X(e_v_c) X(e_theta) X(e_R)                                                   \
    X(e_p11) X(e_p12) X(e_p13) X(e_p22) X(e_p23) X(e_p33)                                 \
    X(e_p_R) X(e_bias) X(e_p14) X(e_p24) X(e_p34) X(e_p44)                                \
    X(e_has_I_prev) X(e_I_prev) X(e_V_prev) X(e_innovation) X(e_n_R_updates)              \
    X(e_dt_cached) X(e_a) X(e_b) X(e_sigma_I) X(e_q_vc) X(e_q_theta)                      \
    X(e_q_R) X(e_dI_min) X(e_r_diff) X(e_r_fast) X(e_var_ocv) X(e_var_shift)              \
    X(e_q_b_per_soc) X(e_theta_soc_res2) X(e_soc_res2) X(e_theta_lo) X(e_theta_hi)        \
    X(e_R_lo) X(e_R_hi)                                                                   \
    X(d_mode) X(d_f_th)                                                                   \
    X(q_done) X(q_soc_r) X(q_dod) X(q_soc_tol) X(q_soc_last) X(q_drift) X(q_replan_soc)   \
    X(q_theta_lo) X(q_theta_hi) X(q_theta_reslice) X(q_time_to_go) X(q_tf_plan)           \
    X(q_t_plan) X(q_replan_period) X(q_tau_go) X(q_I_star) X(q_I_lq) X(q_I_cut)           \
    X(l_bias) X(l_s) X(l_den) X(l_v_last) X(l_i_last) X(l_trend) X(l_cv) X(l_lam)         \
    X(l_bias_max) X(l_dt) X(l_a_rc) X(l_b_rc) X(l_v_hi) X(l_v_limit) X(l_T_max)           \
    X(l_t_band) X(l_I_charge_max)                                                         \
    X(o_T_hat) X(o_f_hat) X(o_injection) X(o_dt) X(o_hA) X(o_h_mcp) X(o_g_f)              \
    X(o_boundary_layer) X(o_L_over_phi) X(o_L) X(o_n_sub) X(o_T_hat_offset)               \
    X(c_T_inf_nominal)                                                                    \
    X(e_h) X(e_var_h) X(e_hyst_M) X(e_hyst_gamma)

enum {
#define X(name) name,
    FIELDS
#undef X
    N_FIELDS
};

static const char *field_names[] = {
#define X(name) #name,
    FIELDS
#undef X
};

#define SQRT3 1.7320508075688772   /* math.sqrt(3.0), correctly rounded */
#define W0 (2.0 / 3.0)             /* 3-point Gauss-Hermite weights (ekf.py) */
#define W1 (1.0 / 6.0)
#define GATE 3.0                   /* ekf.GATE */
#define MODE_CHARGE 1.0

/* the gain table at fixed (theta, DOD, SOC_r): cosim.control.lq.GainSlice */
typedef struct {
    PyObject *slice;   /* the GainSlice (for plan) or NULL */
    PyObject *packed;  /* its k1 (n_tau x 4) then k2 (nT x n_tau) as doubles */
    const double *k1, *k2;
    double theta, T0, inv_hT, inv_h_tau, tau_c;
    Py_ssize_t nT, n_tau;
    int k2_zero;
} Slice;

typedef struct {
    PyObject_HEAD
    double s[N_FIELDS];
    /* cell tables (CellModel.segments): OCV and mu intercepts/slopes per segment */
    double *ao, *so, *am, *sm;
    double inv;
    int n2;
    Slice sl;
    PyObject *owner_obj;   /* the ChargeController: _kernel_push, _kernel_pull, ... */
    int kernel_owns;       /* 1: this struct is the state; the Python objects are stale */
    int python_only;       /* 1: every tick goes to the Python step (Mode 2, ...) */
    int fresh;             /* 1: no tick committed since the last push (Python still valid) */
    long n_fast, n_python; /* ticks done here / handed to Python */
} Kernel;

enum { OK = 0, BAIL = 1 };

/* --- the cell's piecewise-linear tables (CellModel._build_lookups) --------------------- */
static inline int seg(const Kernel *k, double soc, double *s_out, int *k_out) {
    double s = soc < 0.0 ? 0.0 : (soc > 1.0 ? 1.0 : soc);
    if (s != s) return BAIL; /* int(nan) raises in Python */
    int j = (int)(s * k->inv);
    if (j > k->n2) j = k->n2;
    *s_out = s;
    *k_out = j;
    return OK;
}

static inline int ocv(const Kernel *k, double soc, double *v) {
    double s; int j;
    if (seg(k, soc, &s, &j)) return BAIL;
    *v = k->ao[j] + k->so[j] * s;
    return OK;
}

/* --- StateEstimator.update (ekf.py, points 1-6), the path with a prior (not the first
 * sample) ------------------------------------------------------------------------------ */
static int estimator_update(const Kernel *k, double *w, double dt, double I, double V_t) {
    double soc = w[e_soc], v_c = w[e_v_c], theta = w[e_theta], R = w[e_R];
    if (soc != soc) return BAIL; /* first sample: OCV inversion in Python */
    double p11 = w[e_p11], p12 = w[e_p12], p13 = w[e_p13];
    double p22 = w[e_p22], p23 = w[e_p23], p33 = w[e_p33];
    int has_prev = w[e_has_I_prev] != 0.0;
    /* point 6: OCV hysteresis over the step, closed form for the held current */
    double M = w[e_hyst_M];
    double hy_prev = w[e_h], hy = hy_prev;
    if (has_prev && M > 0.0 && I != 0.0) {
        double a_h = exp(-w[e_hyst_gamma] * theta * fabs(I) * dt);
        hy = a_h * hy + (1.0 - a_h) * (I > 0.0 ? -1.0 : 1.0);
        w[e_var_h] *= a_h * a_h;
        w[e_h] = hy;
    }
    double var_hv = M * M * w[e_var_h]; /* voltage variance of the unknown part of M h */
    if (has_prev) {
        if (dt != w[e_dt_cached]) return BAIL; /* new step: _rc(dt) in Python */
        double a = w[e_a], b = w[e_b], sigma_I = w[e_sigma_I], q_vc = w[e_q_vc],
               q_theta = w[e_q_theta];
        /* prediction, Eqs. (1)-(2) with zero-order hold */
        double c = I * dt;
        double soc_prev = soc, v_prev = v_c;
        soc -= theta * c;
        v_c = a * v_c + b * I;
        double q_s = theta * dt * sigma_I;
        p11 = p11 - 2.0 * c * p13 + c * c * p33 + q_s * q_s;
        p12 = a * (p12 - c * p23);
        p13 = p13 - c * p33;
        p22 = a * a * p22 + q_vc;
        p23 = a * p23;
        p33 = p33 + q_theta * dt;
        w[e_p_R] += w[e_q_R] * dt;
        /* R from the voltage jump at a current step */
        double dI = I - w[e_I_prev];
        if (dI >= w[e_dI_min] || dI <= -w[e_dI_min]) {
            double o1, o0;
            if (ocv(k, soc, &o1) || ocv(k, soc_prev, &o0)) return BAIL;
            double dE = (o1 - v_c) - (o0 - v_prev) + M * (hy - hy_prev);
            double y_R = (V_t - w[e_V_prev]) - dE;
            double h = -dI;
            double p_R = w[e_p_R];
            double den = h * h * p_R + w[e_r_diff];
            if (den == 0.0) return BAIL; /* ZeroDivisionError in Python */
            double k_R = p_R * h / den;
            R += k_R * (y_R - h * R);
            R = R < w[e_R_lo] ? w[e_R_lo] : (R > w[e_R_hi] ? w[e_R_hi] : R);
            w[e_p_R] = p_R - k_R * h * p_R;
            w[e_n_R_updates] += 1.0;
        }
    }
    /* measurement update, Eq. (3): 3-point statistical linear regression of OCV */
    double var = p11 > 1e-8 ? p11 : 1e-8;
    double dsp = SQRT3 * sqrt(var);
    double gm, g0, gp;
    if (ocv(k, soc - dsp, &gm) || ocv(k, soc, &g0) || ocv(k, soc + dsp, &gp)) return BAIL;
    double gbar = (gm + gp) * W1 + g0 * W0;
    double h1 = (gp - gm) * dsp * W1 / var;
    double em = gm - gbar, ep = gp - gbar, e0 = g0 - gbar;
    double omega = W1 * (em * em + ep * ep) + W0 * e0 * e0 - h1 * h1 * var;
    if (omega < 0.0) omega = 0.0;
    double y = V_t - (gbar + M * hy - v_c - I * R);
    double r = w[e_r_fast] + omega + var_hv;
    double k1, k2, k3;
    double var_ocv = w[e_var_ocv];
    if (var_ocv != 0.0) {
        /* model-error mode: OCV bias state b, x = [SOC, V_c, theta, b], H = [h1, -1, 0, 1] */
        r += h1 * h1 * w[e_var_shift];
        double p14 = w[e_p14], p24 = w[e_p24], p34 = w[e_p34], p44 = w[e_p44];
        if (has_prev) {
            double c = I * dt;
            p14 = p14 - c * p34;
            p24 = w[e_a] * p24;
            p44 += w[e_q_b_per_soc] * theta * (c > 0.0 ? c : -c);
        }
        y -= w[e_bias];
        double ph1 = h1 * p11 - p12 + p14;
        double ph2 = h1 * p12 - p22 + p24;
        double ph3 = h1 * p13 - p23 + p34;
        double ph4 = h1 * p14 - p24 + p44;
        double s = h1 * ph1 - ph2 + ph4 + r;
        if (s < 0.0 || s == 0.0) return BAIL; /* math.sqrt / division raise in Python */
        double lim = GATE * sqrt(s);
        y = y > lim ? lim : (y < -lim ? -lim : y);
        k1 = ph1 / s; k2 = ph2 / s; k3 = ph3 / s;
        double k4 = ph4 / s;
        double h2 = h1 * h1;
        double var_model = var_ocv + var_hv;
        if (h2 * w[e_theta_soc_res2] < var_model) {
            k3 = 0.0;
            if (h2 * w[e_soc_res2] < var_model) k1 = 0.0;
        }
        w[e_bias] += k4 * y;
        w[e_p14] = p14 - k1 * ph4 - ph1 * k4 + k1 * k4 * s;
        w[e_p24] = p24 - k2 * ph4 - ph2 * k4 + k2 * k4 * s;
        w[e_p34] = p34 - k3 * ph4 - ph3 * k4 + k3 * k4 * s;
        w[e_p44] = p44 - k4 * ph4;
        w[e_p11] = p11 - 2.0 * k1 * ph1 + k1 * k1 * s;
        w[e_p12] = p12 - k1 * ph2 - ph1 * k2 + k1 * k2 * s;
        w[e_p13] = p13 - k1 * ph3 - ph1 * k3 + k1 * k3 * s;
        w[e_p22] = p22 - k2 * ph2;
        w[e_p23] = p23 - k2 * ph3 - ph2 * k3 + k2 * k3 * s;
        w[e_p33] = p33 - 2.0 * k3 * ph3 + k3 * k3 * s;
    } else {
        /* H = [h1, -1, 0] */
        double ph1 = h1 * p11 - p12;
        double ph2 = h1 * p12 - p22;
        double ph3 = h1 * p13 - p23;
        double s = h1 * ph1 - ph2 + r;
        if (s == 0.0) return BAIL;
        k1 = ph1 / s; k2 = ph2 / s; k3 = ph3 / s;
        w[e_p11] = p11 - k1 * ph1;
        w[e_p12] = p12 - k1 * ph2;
        w[e_p13] = p13 - k1 * ph3;
        w[e_p22] = p22 - k2 * ph2;
        w[e_p23] = p23 - k2 * ph3;
        w[e_p33] = p33 - k3 * ph3;
    }
    soc += k1 * y;
    v_c += k2 * y;
    theta += k3 * y;
    theta = theta < w[e_theta_lo] ? w[e_theta_lo] : (theta > w[e_theta_hi] ? w[e_theta_hi] : theta);
    w[e_soc] = soc < -0.05 ? -0.05 : (soc > 1.05 ? 1.05 : soc);
    w[e_v_c] = v_c;
    w[e_theta] = theta;
    w[e_R] = R;
    w[e_innovation] = y;
    w[e_has_I_prev] = 1.0;
    w[e_I_prev] = I;
    w[e_V_prev] = V_t;
    return OK;
}

/* --- CurrentLimiter.charge_bound (limits.py) ------------------------------------------- */
static int charge_bound(const Kernel *k, double *w, double I_meas, double V_t, double T,
                        double soc, double v_c, double theta, double R, double *lo_out) {
    /* _predict: the bias from the error of the previous prediction */
    double s_prev = w[l_s];
    if (s_prev == s_prev) {
        double b = w[l_bias];
        b += w[l_lam] * (V_t - (s_prev - I_meas * w[l_den]) - b);
        double bm = w[l_bias_max];
        w[l_bias] = b > bm ? bm : (b < -bm ? -bm : b);
    }
    double s_; int j;
    if (seg(k, soc, &s_, &j)) return BAIL;
    double g = k->so[j]; /* CellModel.slope */
    double den = g * theta * w[l_dt] + w[l_b_rc] + R;
    double s = V_t + I_meas * R + (1.0 - w[l_a_rc]) * v_c;
    w[l_s] = s;
    w[l_den] = den;
    s = s + w[l_bias];
    if (den == 0.0) return BAIL;
    double i_v = (s - w[l_v_hi]) / den;
    /* model-free bound from the measured trend */
    double v_last = w[l_v_last], i_last = w[l_i_last];
    w[l_v_last] = V_t;
    w[l_i_last] = I_meas;
    w[l_trend] = 0.0;
    if (v_last == v_last) {
        double rise = V_t - v_last + R * (I_meas - i_last);
        if (rise > 0.0) {
            double i_tr = I_meas + (V_t + rise - w[l_v_limit]) / den;
            if (i_tr > i_v) {
                i_v = i_tr;
                w[l_trend] = 1.0;
            }
        }
    }
    /* temperature derating on the measured T */
    if (w[l_t_band] == 0.0) return BAIL;
    double frac = (w[l_T_max] - T) / w[l_t_band];
    frac = frac < 0.0 ? 0.0 : (frac > 1.0 ? 1.0 : frac);
    double i_t = -w[l_I_charge_max] * frac;
    double lo;
    if (i_v > i_t) {
        w[l_cv] = 1.0;
        lo = i_v;
    } else {
        w[l_cv] = 0.0;
        lo = i_t;
    }
    *lo_out = lo < 0.0 ? lo : 0.0;
    return OK;
}

/* the (possibly new) slice of this tick: committed with the state */
static int slice_from_info(PyObject *info, Slice *out);
static void slice_clear(Slice *sl);

static int call_reslice(Kernel *k, double th, Slice *pending) {
    PyObject *info = PyObject_CallMethod(k->owner_obj, "_kernel_slice", "d", th);
    if (info == NULL) { PyErr_Clear(); return BAIL; }
    int rc = slice_from_info(info, pending);
    Py_DECREF(info);
    if (rc) { PyErr_Clear(); return BAIL; }
    return OK;
}

static int call_plan(PyObject *slice, double x1, double v_c, double theta, double R, double T,
                     double *tau) {
    PyObject *x = Py_BuildValue("(dddd)", x1, v_c, theta, R);
    if (x == NULL) { PyErr_Clear(); return BAIL; }
    PyObject *res = PyObject_CallMethod(slice, "plan", "Od", x, T);
    Py_DECREF(x);
    if (res == NULL) { PyErr_Clear(); return BAIL; }
    double v = PyFloat_AsDouble(res);
    Py_DECREF(res);
    if (v == -1.0 && PyErr_Occurred()) { PyErr_Clear(); return BAIL; }
    *tau = v;
    return OK;
}

/* --- LQCharger.command (lq.py) -------------------------------------------------------- */
static int lq_command(Kernel *k, double *w, Slice *pending, double t, double dt, double I,
                      double V_t, double T, double soc, double v_c, double theta, double R,
                      double *cmd_out) {
    if (w[q_done] != 0.0) { *cmd_out = 0.0; return OK; }
    double x1 = soc - w[q_soc_r];
    if (x1 >= -w[q_soc_tol]) {
        w[q_done] = 1.0;
        w[q_tau_go] = 0.0;
        *cmd_out = 0.0;
        return OK;
    }
    /* SOC corrections by the estimator beyond coulomb counting since the last plan */
    double soc_last = w[q_soc_last];
    if (soc_last == soc_last) {
        w[q_drift] += soc - (soc_last + (-theta * I * dt));
        if (fabs(w[q_drift]) > w[q_replan_soc]) w[q_t_plan] = -INFINITY;
    }
    w[q_soc_last] = soc;
    double th = theta < w[q_theta_lo] ? w[q_theta_lo] : (theta > w[q_theta_hi] ? w[q_theta_hi] : theta);
    const Slice *sl = pending->slice ? pending : &k->sl;
    if (sl->slice == NULL || fabs(th - sl->theta) > w[q_theta_reslice]) {
        int first = sl->slice == NULL;
        slice_clear(pending);
        if (call_reslice(k, th, pending)) return BAIL;
        if (first) w[q_t_plan] = -INFINITY;
        sl = pending;
    }
    double tau;
    if (w[q_time_to_go] != 0.0) {
        tau = w[q_tf_plan] - (t - w[q_t_plan]);
        if (t - w[q_t_plan] >= w[q_replan_period] || (tau <= 0.0 && 0.0 < w[q_tf_plan])) {
            if (call_plan(sl->slice, x1, v_c, theta, R, T, &tau)) return BAIL;
            w[q_tf_plan] = tau;
            w[q_t_plan] = t;
            w[q_drift] = 0.0;
        }
        if (tau < 0.0) tau = 0.0;
    } else {
        if (w[q_t_plan] == -INFINITY) {
            if (call_plan(sl->slice, x1, v_c, theta, R, T, &tau)) return BAIL;
            w[q_tf_plan] = tau;
            w[q_t_plan] = t;
        }
        tau = w[q_tf_plan];
    }
    w[q_tau_go] = tau;
    /* GainSlice.gains(T, tau) */
    double s = tau > 0.0 ? log1p(tau / sl->tau_c) * sl->inv_h_tau : 0.0;
    Py_ssize_t n = sl->n_tau, kk;
    double wt;
    if (s >= (double)(n - 1)) {
        kk = n - 2;
        wt = 1.0;
    } else {
        kk = (Py_ssize_t)s;
        wt = s - (double)kk;
    }
    const double *a = sl->k1 + 4 * kk, *b = a + 4;
    double w0 = 1.0 - wt;
    double g0 = w0 * a[0] + wt * b[0], g1 = w0 * a[1] + wt * b[1];
    double g2 = w0 * a[2] + wt * b[2], g3 = w0 * a[3] + wt * b[3];
    double K2;
    if (sl->k2_zero) {
        K2 = 0.0;
    } else if (sl->nT > 1) {
        /* _uniform_index(T, T0, inv_hT, nT) */
        Py_ssize_t j;
        double v;
        double u = (T - sl->T0) * sl->inv_hT;
        if (u <= 0.0) {
            j = 0; v = 0.0;
        } else {
            if (!(u < 1e15)) return BAIL; /* int(nan), int(inf) raise in Python */
            j = (Py_ssize_t)u;
            if (j >= sl->nT - 1) { j = sl->nT - 2; v = 1.0; }
            else v = u - (double)j;
        }
        const double *r0 = sl->k2 + j * n, *r1 = r0 + n;
        K2 = (1.0 - v) * (w0 * r0[kk] + wt * r0[kk + 1]) + v * (w0 * r1[kk] + wt * r1[kk + 1]);
    } else {
        const double *r0 = sl->k2;
        K2 = w0 * r0[kk] + wt * r0[kk + 1];
    }
    double i_lq = -(g0 * x1 + g1 * v_c + g2 * theta + g3 * R) + K2; /* Eq. (18) */
    if (i_lq < -w[q_I_star]) i_lq = -w[q_I_star];
    w[q_I_lq] = i_lq;
    double lo, cmd;
    if (charge_bound(k, w, I, V_t, T, soc, v_c, theta, R, &lo)) return BAIL;
    if (lo > i_lq) {
        cmd = lo;
        if (w[l_cv] != 0.0 && -lo < w[q_I_cut]) {
            w[q_done] = 1.0;
            w[q_tau_go] = 0.0;
            *cmd_out = 0.0;
            return OK;
        }
    } else {
        cmd = i_lq;
    }
    *cmd_out = cmd < 0.0 ? cmd : 0.0;
    return OK;
}

/* --- SlidingModeFaultObserver.advance (fault_observer.py), Eqs. (8)-(9) --------------- */
static int observer_advance(const Kernel *k, double *w, double dt, double I, double V_t,
                            double T, double T_inf, double soc, double dI_R) {
    double T_hat = w[o_T_hat];
    if (T_hat != T_hat) T_hat = w[o_T_hat] = T + w[o_T_hat_offset];
    if (dt != w[o_dt]) return BAIL; /* new step: _coeffs(dt) in Python */
    double hA = w[o_hA], h_mcp = w[o_h_mcp], g_f = w[o_g_f], L = w[o_L];
    double s; int j;
    if (seg(k, soc, &s, &j)) return BAIL;
    double ocv_ = k->ao[j] + k->so[j] * s, mu = k->am[j] + k->sm[j] * s;
    double q = I * (ocv_ - V_t + dI_R) - I * T * mu;
    double f_hat = w[o_f_hat];
    double v;
    if (w[o_boundary_layer] != 0.0) {
        double e = (T - T_hat) * w[o_L_over_phi];
        v = e > L ? L : (e < -L ? -L : e);
        T_hat += h_mcp * (-hA * (T_hat - T_inf) + q + v);
        f_hat += g_f * (v - f_hat);
    } else {
        v = 0.0;
        long n_sub = (long)w[o_n_sub];
        for (long i = 0; i < n_sub; i++) {
            double e = T - T_hat;
            v = e > 0.0 ? L : (e < 0.0 ? -L : 0.0);
            T_hat += h_mcp * (-hA * (T_hat - T_inf) + q + v);
            f_hat += g_f * (v - f_hat);
        }
    }
    w[o_T_hat] = T_hat;
    w[o_f_hat] = f_hat;
    w[o_injection] = v;
    return OK;
}

/* --- ChargeController.step (stack.py), Mode 1 LQ -------------------------------------- */
static int fast_tick(Kernel *k, double t, double dt, double I, double V_t, double T,
                     double out[4]) {
    if (!isfinite(I) || !isfinite(V_t) || !isfinite(T)) return BAIL; /* Python refuses it */
    double w[N_FIELDS];
    memcpy(w, k->s, sizeof w);
    Slice pending = {0};
    if (estimator_update(k, w, dt, I, V_t)) goto bail;
    double soc = w[e_soc], v_c = w[e_v_c], theta = w[e_theta], R = w[e_R];
    double f_hat = w[o_f_hat];
    /* DecisionMaker.decide: a switch to Mode 2 (or Mode 2 itself) is Python's */
    if (w[d_mode] != MODE_CHARGE || f_hat > w[d_f_th]) goto bail;
    double I_cmd;
    if (lq_command(k, w, &pending, t, dt, I, V_t, T, soc, v_c, theta, R, &I_cmd)) goto bail;
    double T_inf = w[c_T_inf_nominal];
    if (observer_advance(k, w, dt, I_cmd, V_t, T, T_inf, soc, (I_cmd - I) * R)) goto bail;
    /* commit */
    memcpy(k->s, w, sizeof w);
    if (pending.slice) {
        slice_clear(&k->sl);
        k->sl = pending; /* takes the references */
    }
    out[0] = I_cmd; out[1] = T_inf; out[2] = MODE_CHARGE; out[3] = f_hat;
    return OK;
bail:
    slice_clear(&pending);
    return BAIL;
}

/* --- slices ----------------------------------------------------------------------------- */
static void slice_clear(Slice *sl) {
    Py_CLEAR(sl->slice);
    Py_CLEAR(sl->packed);
    sl->k1 = sl->k2 = NULL;
}

/* info = (slice, packed, theta, nT, T0, inv_hT, n_tau, inv_h_tau, tau_c, k2_zero), see
 * fastpath.slice_info; packed: bytes of doubles, k1 (n_tau x 4) then k2 (nT x n_tau);
 * bytes are immutable, so the pointer stays valid while the reference is held */
static int slice_from_info(PyObject *info, Slice *out) {
    PyObject *slice, *packed;
    double theta, T0, inv_hT, inv_h_tau, tau_c;
    Py_ssize_t nT, n_tau;
    int k2_zero;
    if (!PyArg_ParseTuple(info, "OSdnddnddp", &slice, &packed, &theta, &nT, &T0, &inv_hT,
                          &n_tau, &inv_h_tau, &tau_c, &k2_zero))
        return -1;
    Py_ssize_t need = (4 * n_tau + (nT > 1 ? nT : 1) * n_tau) * (Py_ssize_t)sizeof(double);
    if (n_tau < 2 || nT < 1 || PyBytes_GET_SIZE(packed) != need) {
        PyErr_SetString(PyExc_ValueError, "slice buffer of the wrong size");
        return -1;
    }
    const double *buf = (const double *)PyBytes_AS_STRING(packed);
    Py_INCREF(slice);
    Py_INCREF(packed);
    out->slice = slice;
    out->packed = packed;
    out->k1 = buf;
    out->k2 = buf + 4 * n_tau;
    out->theta = theta; out->T0 = T0; out->inv_hT = inv_hT; out->inv_h_tau = inv_h_tau;
    out->tau_c = tau_c; out->nT = nT; out->n_tau = n_tau; out->k2_zero = k2_zero;
    return 0;
}

/* --- the Python type ------------------------------------------------------------------ */
static PyObject *as_tuple4(const double o[4]) {
    return Py_BuildValue("(dddd)", o[0], o[1], o[2], o[3]);
}

static int ensure_kernel_owns(Kernel *k) {
    if (k->kernel_owns) return 0;
    PyObject *r = PyObject_CallMethod(k->owner_obj, "_kernel_push", NULL);
    if (r == NULL) return -1;
    Py_DECREF(r);
    k->kernel_owns = 1;
    k->fresh = 1;
    return 0;
}

static PyObject *python_step(Kernel *k, PyObject *const *args) {
    if (k->kernel_owns) {
        if (!k->fresh) {
            PyObject *r = PyObject_CallMethod(k->owner_obj, "_kernel_pull", NULL);
            if (r == NULL) return NULL;
            Py_DECREF(r);
        }
        k->kernel_owns = 0;
    }
    k->n_python++;
    return PyObject_CallMethod(k->owner_obj, "_python_step", "OOO", args[0], args[1], args[2]);
}

/* step(t, dt, u) -> (I_cmd, T_inf_cmd, mode, f_hat): the Block.step of the controller */
static PyObject *Kernel_step(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(t, dt, u) takes 3 arguments");
        return NULL;
    }
    if (k->owner_obj == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "the stack kernel is not bound to a controller");
        return NULL;
    }
    if (k->python_only) return python_step(k, args);
    double t = PyFloat_AsDouble(args[0]);
    double dt = PyFloat_AsDouble(args[1]);
    double u[3];
    PyObject *seq = args[2];
    int ok = !PyErr_Occurred();
    if (ok && PyList_CheckExact(seq) && PyList_GET_SIZE(seq) >= 3) {
        for (int i = 0; i < 3; i++) u[i] = PyFloat_AsDouble(PyList_GET_ITEM(seq, i));
    } else if (ok && PyTuple_CheckExact(seq) && PyTuple_GET_SIZE(seq) >= 3) {
        for (int i = 0; i < 3; i++) u[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(seq, i));
    } else {
        ok = 0;
    }
    if (!ok || PyErr_Occurred()) { /* anything unusual: Python says what is wrong */
        PyErr_Clear();
        return python_step(k, args);
    }
    if (ensure_kernel_owns(k) < 0) return NULL;
    double out[4];
    if (fast_tick(k, t, dt, u[0], u[1], u[2], out) == OK) {
        k->n_fast++;
        k->fresh = 0;
        return as_tuple4(out);
    }
    return python_step(k, args);
}

/* load(values, segments, slice_info or None): the state pushed from the Python objects */
static PyObject *Kernel_load(Kernel *k, PyObject *args) {
    PyObject *values, *segments, *info;
    if (!PyArg_ParseTuple(args, "OOO", &values, &segments, &info)) return NULL;
    PyObject *fast = PySequence_Fast(values, "values must be a sequence");
    if (fast == NULL) return NULL;
    if (PySequence_Fast_GET_SIZE(fast) != N_FIELDS) {
        Py_DECREF(fast);
        return PyErr_Format(PyExc_ValueError, "load: %d values expected", N_FIELDS);
    }
    double s[N_FIELDS];
    for (int i = 0; i < N_FIELDS; i++) {
        s[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (s[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return PyErr_Format(PyExc_TypeError, "load: field %s is not a number", field_names[i]);
        }
    }
    Py_DECREF(fast);
    if (segments != Py_None) {
        PyObject *ao, *so, *am, *sm;
        double inv;
        int n2;
        if (!PyArg_ParseTuple(segments, "OOOOdi", &ao, &so, &am, &sm, &inv, &n2)) return NULL;
        PyObject *lists[4] = {ao, so, am, sm};
        double *arrs[4] = {NULL, NULL, NULL, NULL};
        for (int a = 0; a < 4; a++) {
            PyObject *f = PySequence_Fast(lists[a], "segments must be sequences");
            if (f == NULL || PySequence_Fast_GET_SIZE(f) != n2 + 1 || n2 < 0) {
                Py_XDECREF(f);
                for (int b = 0; b < 4; b++) PyMem_Free(arrs[b]);
                if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "segments of the wrong length");
                return NULL;
            }
            arrs[a] = PyMem_Malloc(sizeof(double) * (size_t)(n2 + 1));
            for (int i = 0; i <= n2; i++) arrs[a][i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(f, i));
            Py_DECREF(f);
            if (PyErr_Occurred()) {
                for (int b = 0; b < 4; b++) PyMem_Free(arrs[b]);
                return NULL;
            }
        }
        PyMem_Free(k->ao); PyMem_Free(k->so); PyMem_Free(k->am); PyMem_Free(k->sm);
        k->ao = arrs[0]; k->so = arrs[1]; k->am = arrs[2]; k->sm = arrs[3];
        k->inv = inv;
        k->n2 = n2;
    }
    if (k->ao == NULL) {
        PyErr_SetString(PyExc_ValueError, "load: the cell's segments were never given");
        return NULL;
    }
    if (info == Py_None) {
        slice_clear(&k->sl);
    } else if (PyTuple_Check(info) && PyTuple_GET_SIZE(info) > 0 &&
               PyTuple_GET_ITEM(info, 0) != k->sl.slice) {
        Slice sl = {0};
        if (slice_from_info(info, &sl) < 0) return NULL;
        slice_clear(&k->sl);
        k->sl = sl;
    }
    memcpy(k->s, s, sizeof s);
    Py_RETURN_NONE;
}

/* dump() -> (values, slice or None): the state, for the Python objects */
static PyObject *Kernel_dump(Kernel *k, PyObject *Py_UNUSED(ignored)) {
    PyObject *vals = PyTuple_New(N_FIELDS);
    if (vals == NULL) return NULL;
    for (int i = 0; i < N_FIELDS; i++) {
        PyObject *x = PyFloat_FromDouble(k->s[i]);
        if (x == NULL) { Py_DECREF(vals); return NULL; }
        PyTuple_SET_ITEM(vals, i, x);
    }
    PyObject *sl = k->sl.slice ? k->sl.slice : Py_None;
    return Py_BuildValue("(NO)", vals, sl);
}

/* get(i) -> float: one field, without a dump (cheap reads of the estimates) */
static PyObject *Kernel_get(Kernel *k, PyObject *arg) {
    long i = PyLong_AsLong(arg);
    if (i == -1 && PyErr_Occurred()) return NULL;
    if (i < 0 || i >= N_FIELDS) return PyErr_Format(PyExc_IndexError, "field %ld", i);
    return PyFloat_FromDouble(k->s[i]);
}

static PyObject *Kernel_bind(Kernel *k, PyObject *owner) {
    Py_XINCREF(owner == Py_None ? NULL : owner);
    Py_CLEAR(k->owner_obj);
    k->owner_obj = owner == Py_None ? NULL : owner;
    k->kernel_owns = 0;
    Py_RETURN_NONE;
}

static PyMethodDef Kernel_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Kernel_step, METH_FASTCALL,
     "step(t, dt, u) -> (I_cmd, T_inf_cmd, mode, f_hat): one controller tick"},
    {"load", (PyCFunction)Kernel_load, METH_VARARGS,
     "load(values, segments or None, slice_info or None): take the state"},
    {"dump", (PyCFunction)Kernel_dump, METH_NOARGS, "dump() -> (values, slice or None)"},
    {"get", (PyCFunction)Kernel_get, METH_O, "get(i) -> value of field i"},
    {"bind", (PyCFunction)Kernel_bind, METH_O,
     "bind(controller or None): the object whose _kernel_push/_kernel_pull/_python_step/"
     "_kernel_slice methods the kernel calls"},
    {NULL, NULL, 0, NULL}};

static PyObject *Kernel_get_owns(Kernel *k, void *Py_UNUSED(c)) { return PyBool_FromLong(k->kernel_owns); }
static int Kernel_set_owns(Kernel *k, PyObject *v, void *Py_UNUSED(c)) {
    int b = v ? PyObject_IsTrue(v) : 0;
    if (b < 0) return -1;
    k->kernel_owns = b;
    k->fresh = 0;
    return 0;
}
static PyObject *Kernel_get_python_only(Kernel *k, void *Py_UNUSED(c)) { return PyBool_FromLong(k->python_only); }
static int Kernel_set_python_only(Kernel *k, PyObject *v, void *Py_UNUSED(c)) {
    int b = v ? PyObject_IsTrue(v) : 0;
    if (b < 0) return -1;
    k->python_only = b;
    return 0;
}
static PyObject *Kernel_get_n_fast(Kernel *k, void *Py_UNUSED(c)) { return PyLong_FromLong(k->n_fast); }
static PyObject *Kernel_get_n_python(Kernel *k, void *Py_UNUSED(c)) { return PyLong_FromLong(k->n_python); }

static PyGetSetDef Kernel_getset[] = {
    {"kernel_owns", (getter)Kernel_get_owns, (setter)Kernel_set_owns,
     "True while the kernel holds the state (the Python objects are stale)", NULL},
    {"python_only", (getter)Kernel_get_python_only, (setter)Kernel_set_python_only,
     "True: every tick is handed to the Python step", NULL},
    {"n_fast", (getter)Kernel_get_n_fast, NULL, "ticks done by the kernel", NULL},
    {"n_python", (getter)Kernel_get_n_python, NULL, "ticks handed to Python", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static int Kernel_traverse(Kernel *k, visitproc visit, void *arg) {
    Py_VISIT(k->owner_obj);
    Py_VISIT(k->sl.slice);
    Py_VISIT(k->sl.packed);
    return 0;
}

static int Kernel_clear(Kernel *k) {
    Py_CLEAR(k->owner_obj);
    slice_clear(&k->sl);
    return 0;
}

static void Kernel_dealloc(Kernel *k) {
    PyObject_GC_UnTrack(k);
    Kernel_clear(k);
    PyMem_Free(k->ao); PyMem_Free(k->so); PyMem_Free(k->am); PyMem_Free(k->sm);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyObject *Kernel_new(PyTypeObject *type, PyObject *Py_UNUSED(a), PyObject *Py_UNUSED(kw)) {
    Kernel *k = (Kernel *)type->tp_alloc(type, 0);
    if (k == NULL) return NULL;
    for (int i = 0; i < N_FIELDS; i++) k->s[i] = NAN;
    return (PyObject *)k;
}

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "cosim_stack_kernel.Kernel",
    .tp_doc = "One Mode 1 (LQ) tick of the ChargeController stack in C (see stack_kernel.c).",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = Kernel_new,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_traverse = (traverseproc)Kernel_traverse,
    .tp_clear = (inquiry)Kernel_clear,
    .tp_methods = Kernel_methods,
    .tp_getset = Kernel_getset,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "cosim_stack_kernel",
                                    "The ChargeController's per-tick kernel.", -1, NULL,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_cosim_stack_kernel(void) {
    if (PyType_Ready(&KernelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    PyObject *names = PyTuple_New(N_FIELDS);
    if (names == NULL) return NULL;
    for (int i = 0; i < N_FIELDS; i++) PyTuple_SET_ITEM(names, i, PyUnicode_FromString(field_names[i]));
    if (PyModule_AddObject(m, "FIELDS", names) < 0) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) return NULL;
    return m;
}
