"""State estimator of Fig. 3: SOC and V_c (fast) and theta, R (slow) from I and V_t only.

The paper assumes the estimates are available (Remark 3); this block builds them from
the measurements a charger has, designed from the controller's cell model
(:mod:`cosim.cell` tables and nominal parameters), never from the plant FMU.

Structure (joint and dual estimation on two time scales)

1. **Kalman filter on x = [SOC, V_c, theta]** (joint for theta) - Eqs. (1)-(3) with the
   exact zero-order-hold discretisation SOC+ = SOC - theta I dt, V_c+ = a V_c + R1(1-a) I
   (a = exp(-dt/(R1 C1))), theta+ = theta + slow random walk, and the measurement
   V_t = OCV(SOC) - V_c - I R_hat. The full 3x3 covariance carries the correlation between
   a SOC error and a capacity error (an offset stays constant, a theta error grows with the
   charge passed), so theta is learned on its own slow time scale - set by its small
   process noise - from "SOC versus charge": in practice when the SOC passes the steep
   parts of the OCV curve (above 0.95, below 0.15).
2. **Statistical linearisation of the OCV.** The OCV table of this LFP cell is piecewise
   linear and very flat between SOC 0.3 and 0.95 (20-200 mV per unit SOC) with kinks and
   a steep end (6.5 V per unit SOC above 0.95). An EKF (local or +-sigma secant slope,
   linearisation error ignored) overshoots and then trusts itself far too early: in our
   trials from an error of 0.2 some starts still had errors of 0.1-0.4 after 15 min of
   charge. The measurement update
   therefore uses a 3-point Gauss-Hermite (unscented) regression of OCV over
   SOC_hat +- sqrt(3) sigma_SOC: its mean, its regression slope, and its linearisation
   error added to the measurement noise. Far from converged it sees the average slope of
   the table with a large uncertainty and moves gradually; close to convergence it is the
   EKF. Coulomb counting dominates in the flat part, the voltage corrects where it can.
3. **Series resistance R (dual, slow)** - recursive least squares on the voltage jumps at
   current steps: V_t(k) - V_t(k-1) = -(I_k - I_{k-1}) R + [OCV - V_c change predicted by
   the filter] + noise, used when |I_k - I_{k-1}| >= ``dI_min``. Differencing cancels
   the SOC/OCV uncertainty, so R is learned from every current step with precision
   ~ sqrt(2) sigma_V / |dI| per step, and follows slow changes through a random walk.

4. **A wrong model (foreign plants): ``ocv_error_V`` = sigma_b > 0** (default the cell
   file's ``[tables].ocv_error_mV``; 0 for the project's own plant, whose tables are the
   model's, and then nothing below is computed). A plant whose OCV curve or polarisation
   differs from the model's shows a *bias* of V_t that persists while the SOC moves, not
   white noise; a white-noise filter reads a 17 mV bias on the LFP plateau (20-200 mV
   per unit SOC) as an SOC error of 0.1-0.8 and its joint theta state absorbs it as a
   capacity error (the issue saw Q_hat/Q = 2.17). Three changes, all derived from the
   bound sigma_b and the cell's table:

   * a bias state b in the measurement, V_t = OCV(SOC) + b - V_c - I R, prior N(0,
     sigma_b^2), random walk of variance sigma_b^2 per ``BIAS_SOC_SPAN`` = 0.25 of SOC
     moved (the width of a staging plateau: the error of another curve changes on that
     scale). Where the OCV is flat, |dOCV/dSOC| sigma_SOC << sigma_b, an offset is taken
     up by b and the SOC follows coulomb counting; where it is steep it is taken by the
     SOC (17 mV is < 0.003 SOC on the 6.5 V/SOC top of the LFP curve);
   * the curve's position in SOC is uncertain by half a table spacing (``SHIFT_FRACTION``
     x 0.05): (h1 x 0.025)^2 is added to the measurement noise, so that on a steep end
     the SOC is not believed to 1e-4 (which would hand every model error to theta);
   * innovations are clipped at ``GATE`` = 3 sigmas (Huber-type): a stretch where the
     model cannot explain the voltage moves the states by at most 3 sigmas a step.

5. **SOC and capacity from the voltage only where it can tell them (model-error mode).**
   The capacity changes over months (aging), not within a charge, and coulomb counting
   with the cell file's capacity is exact to the current sensor: a voltage residual the
   model cannot explain - the diffusion polarisation of a particle model on the flat LFP
   plateau, ~9 mV that a 1-RC model does not have - must be read neither as a slower SOC
   nor as a capacity change (before: SOC_hat rose at half the true rate and theta ran to
   its clamp, the issue's Q_hat/Q = 2.17). With the model error bound sigma_b the voltage
   fixes the SOC only to sigma_b/|h1| (h1 the regression slope of the OCV, point 2). The
   voltage updates the SOC only where that resolution is at least ``SOC_RESOLUTION``
   = 0.01 (the end-of-charge tolerance), i.e. |h1| >= sigma_b / 0.01 (1.3 V per unit SOC
   for a 13 mV bound: the steep ends of an LFP curve, parts of an NMC curve), and theta
   only where it is at least ``THETA_SOC_RESOLUTION`` = 0.001: an identified cell file
   knows its capacity to 0.1 %, and a SOC error delta read over a charge Delta_SOC <= 1
   is a theta error delta/Delta_SOC, so only a SOC resolved to 0.001 can improve on it
   (|h1| >= 13 V per unit SOC: the last percent of an LFP curve). Elsewhere they are
   *consider* states
   (Schmidt-Kalman): gain 0, covariance updated with the Joseph form for that gain, so
   the filter stays consistent, V_c and b take the residual, the SOC follows coulomb
   counting, and a steep segment, when reached, corrects SOC and theta in proportion to
   their uncertainties.

6. **OCV hysteresis (cell file ``[tables].hysteresis_mV`` = M, ``hysteresis_gamma`` =
   gamma; absent: none, and nothing of this point is computed).** An LFP cell's rest
   voltage lies on a charge or a discharge branch, OCV(SOC) + M h with h in [-1, 1]
   (G. L. Plett, Battery Management Systems Vol. I, Sec. 2.7: h' = -|gamma theta I| (h +
   sgn I)); M = 15 mV is 0.1-0.7 of SOC on the plateau, so read as an OCV bias it breaks
   both the initial SOC and the end of charge. The estimator carries h as a known-input
   state with the same closed form over a step (h+ = a h + (1 - a)(-sgn I), a =
   exp(-gamma theta |I| dt)) and its variance var_h (a^2 var_h: the dynamics forget the
   start branch after a few 1/gamma of charge); the voltage model is OCV + M h_hat, and
   the part it cannot know, M^2 var_h, is added to the measurement noise and to the model
   error of the point-5 tests (the SOC is not read from the voltage while the branch is
   unknown). Start: branch unknown, h_hat = 0, var_h = 1/3 (uniform on [-1, 1]).

Observability, honestly: in the flat middle of the LFP curve the SOC can only be
corrected slowly (5 mV there is 0.05 SOC). Tested: from an initial error of 0.2 at SOC
0.2-0.6 the estimate is within 2 % after 10 minutes of a 1.45C charge (1 mV noise);
theta and R of a cell with capacity and resistance changed by 10 % are found within 3 %
over a charge to 0.98 and a pulsed discharge (most of the capacity information comes
from the steep top of the curve).

Notation

===========  ===============================================  ==========
symbol       meaning                                          unit
===========  ===============================================  ==========
SOC, V_c     fast states                                      1, V
theta        inverse capacity 1/C_bat                         1/C
R            series resistance                                Ohm
p11..p33     covariance of [SOC, V_c, theta]                  (SI)
P_R          variance of R                                    Ohm^2
omega        OCV linearisation error variance                 V^2
===========  ===============================================  ==========
"""
from __future__ import annotations

import math

from cosim.blocks import Block
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.typed import Typed

_SQRT3 = math.sqrt(3.0)
#: SOC span over which the OCV model error decorrelates (point 4 of the docstring): a
#: quarter of the window, the width of a staging plateau of a graphite or LFP curve
BIAS_SOC_SPAN = 0.25
#: SOC-axis uncertainty of a foreign cell's OCV curve, in table spacings (point 4)
SHIFT_FRACTION = 0.5
#: innovation clip [sigmas] of the model-error mode (ocv_error_V > 0)
GATE = 3.0
#: SOC resolution [1] the voltage must give (against the model-error bound) before it may
#: move the SOC in the model-error mode (point 5 of the docstring): the end-of-charge
#: tolerance of the charge target
SOC_RESOLUTION = 0.01
#: ... and before it may move theta: theta is known to the identification accuracy
#: (0.1 %), and a SOC error delta read over a charge of Delta_SOC <= 1 is a theta error
#: delta/Delta_SOC, so only an SOC resolved to 0.001 can improve on the cell file
THETA_SOC_RESOLUTION = 0.001
_W0, _W1 = 2.0 / 3.0, 1.0 / 6.0  # 3-point Gauss-Hermite weights
_NAN = float("nan")  # compiled, ``math`` is C's libm (ekf.pxd), which has no math.nan


class StateEstimator(Typed, Block):
    """SOC, V_c, theta and R from measured current and terminal voltage.

    Inputs: ``I`` [A] (applied over the interval ending at this tick, > 0 discharge),
    ``V_t`` [V]. Outputs: ``SOC_hat`` [1], ``V_c_hat`` [V], ``theta_hat`` [1/C],
    ``R_hat`` [Ohm].

    Parameters
    ----------
    soc0 : initial SOC estimate; None = invert the OCV table at the first measurement
        (valid after a rest).
    sigma_soc0 : initial standard deviation of the SOC estimate [1].
    theta0, R0 : initial theta [1/C] and R [Ohm] estimates (default: the cell's nominal).
    sigma_theta0_rel, sigma_R0_rel : their initial relative standard deviations.
    sigma_vc0 : initial standard deviation of V_c [V] (a rested cell: V_c ~ 0).
    sigma_V_sensor : voltage sensor noise [V] (R least squares on differences).
    sigma_V_model : model error of V_t [V] added to the sensor noise in the fast filter.
    sigma_I : current sensor noise [A] (SOC process noise); default 1 % of 1C.
    ocv_error_V : bound on the OCV model's error against the plant [V] (point 4 of the
        module docstring); default the cell file's ``ocv_error_mV``.
    q_theta_rel, q_R_rel : relative random-walk rates of theta and R [1/sqrt(s)].
    dI_min : current step [A] above which a voltage jump updates R; default 0.1C.
    sigma_vc_proc : V_c process noise per step [V].
    """

    inputs = ("I", "V_t")
    outputs = ("SOC_hat", "V_c_hat", "theta_hat", "R_hat")
    units = {"I": "A", "V_t": "V", "SOC_hat": "1", "V_c_hat": "V", "theta_hat": "1/C",
             "R_hat": "Ohm"}
    #: V_t acts at the same tick; I is the current V_t was measured with (applied over the
    #: interval ending at this tick): in a System connect the controller's I_cmd, the
    #: master cuts that non-direct feedback edge and delivers the previous tick's command.
    feedthrough = ("V_t",)

    def __init__(self, name: str = "estimator", model: CellModel = DEFAULT_MODEL,
                 period: float = 1.0, soc0: float | None = None, sigma_soc0: float = 0.25,
                 v_c0: float = 0.0, sigma_vc0: float = 2e-3,
                 theta0: float | None = None, R0: float | None = None,
                 sigma_theta0_rel: float = 0.15, sigma_R0_rel: float = 0.3,
                 sigma_V_sensor: float = 1e-3, sigma_V_model: float = 2e-3,
                 sigma_I: float | None = None, q_theta_rel: float = 2e-5, q_R_rel: float = 2e-5,
                 dI_min: float | None = None, sigma_vc_proc: float = 2e-5,
                 ocv_error_V: float | None = None):
        super().__init__(name, period)
        self.m = model
        self.soc_init = soc0
        self.sigma_soc0 = sigma_soc0
        self.v_c0, self.sigma_vc0 = v_c0, sigma_vc0
        self.theta_init = model.theta0 if theta0 is None else theta0
        self.R_init = model.R0 if R0 is None else R0
        self.p_R0 = (sigma_R0_rel * self.R_init) ** 2
        self.r_fast = sigma_V_sensor ** 2 + sigma_V_model ** 2
        self.r_diff = 2.0 * sigma_V_sensor ** 2
        self.sigma_I = 0.01 * model.one_C if sigma_I is None else sigma_I
        self.q_theta = (q_theta_rel * model.theta0) ** 2
        self.q_R = (q_R_rel * model.R0) ** 2
        self.q_vc = sigma_vc_proc ** 2
        self.dI_min = 0.1 * model.one_C if dI_min is None else dI_min
        # OCV bias as white-noise equivalent: N sigma_ocv^2 with N = Delta_s/(theta |I| dt)
        self.ocv_error = model.ocv_error if ocv_error_V is None else ocv_error_V
        if not (self.ocv_error >= 0.0 and math.isfinite(self.ocv_error)):
            raise ValueError(f"ocv_error_V = {ocv_error_V!r} must be >= 0")
        self.var_ocv = self.ocv_error ** 2
        self.p_theta0 = (sigma_theta0_rel * self.theta_init) ** 2
        # random walk of b per unit of SOC moved: decorrelates over BIAS_SOC_SPAN
        self.q_b_per_soc = self.var_ocv / BIAS_SOC_SPAN
        self.var_shift = (SHIFT_FRACTION * model.soc_step) ** 2 if self.var_ocv else 0.0
        self.theta_soc_res2 = THETA_SOC_RESOLUTION ** 2
        self.soc_res2 = SOC_RESOLUTION ** 2
        # point 6: OCV hysteresis (M [V], gamma [1]); 0: none
        self.hyst_M = model.hyst_M
        self.hyst_gamma = model.hyst_gamma
        self.theta_lo, self.theta_hi = 0.5 * model.theta0, 2.0 * model.theta0
        self.R_lo, self.R_hi = 0.2 * model.R0, 5.0 * model.R0
        self._dt_cached = _NAN  # the step of the cached prediction constants
        self.reset()

    # --- state --------------------------------------------------------------------------
    def reset(self):
        self.soc = self.soc_init if self.soc_init is not None else _NAN
        self.v_c = self.v_c0
        # covariance of [SOC, V_c, theta]: (p11, p12, p13, p22, p23, p33)
        self.P = (self.sigma_soc0 ** 2, 0.0, 0.0, self.sigma_vc0 ** 2, 0.0, self.p_theta0)
        self.theta = self.theta_init
        self.R, self.p_R = self.R_init, self.p_R0
        # OCV bias b (point 4): estimate and its covariance row (p14, p24, p34, p44)
        self.bias = 0.0
        self.Pb = (0.0, 0.0, 0.0, self.var_ocv)
        self.I_prev = None
        self.V_prev = 0.0
        self.innovation = 0.0
        self.n_R_updates = 0
        # hysteresis state (point 6): branch unknown at the start
        self.h = 0.0
        self.var_h = 1.0 / 3.0 if self.hyst_M > 0.0 else 0.0

    def start(self, t0, u):
        """Reset; with ``soc0=None`` the SOC is initialised from the first measurement in
        :meth:`update` (at t0 the master may not yet know V_t: the plant is started after
        the blocks that feed it). The outputs returned here are only a placeholder."""
        self.reset()
        soc = self.soc
        if soc != soc:
            V = u[1] if u is not None and len(u) >= 2 else 0.0
            soc = self.m.soc_from_ocv(V) if self.m.V_min < V < self.m.V_max else 0.5
        return (soc, self.v_c, self.theta, self.R)

    def _rc(self, dt: float):
        """Cache the prediction constants for step dt: (a, b, sigma_I, q_vc, q_theta)."""
        self._dt_cached = dt
        a, b = self.m.rc_factors(dt)
        self._pred = (a, b, self.sigma_I, self.q_vc, self.q_theta)

    # --- one step -----------------------------------------------------------------------
    def update(self, dt: float, I: float, V_t: float):
        """Advance the estimates to this tick with (I, V_t) measured at it.

        (Written with local variables only: it runs every second for hours.)
        """
        m = self.m
        soc, v_c, theta, R = self.soc, self.v_c, self.theta, self.R
        if soc != soc:  # first sample, no prior: OCV inversion (rest assumed)
            soc = m.soc_from_ocv(V_t + I * R)
            # its uncertainty: 3 voltage sigmas over the local (+-0.05) slope of the table
            g = m.secant_slope(soc, 0.05)
            var_v = self.r_fast + self.var_ocv + self.hyst_M * self.hyst_M * self.var_h
            sig = (3.0 * math.sqrt(var_v) / g if g > 0.0 else self.sigma_soc0)
            sig = min(self.sigma_soc0, max(0.02, sig))
            self.P = (sig * sig,) + self.P[1:]
        p11, p12, p13, p22, p23, p33 = self.P
        I_prev = self.I_prev
        M = self.hyst_M
        hy_prev = hy = self.h
        if I_prev is not None and M > 0.0 and I != 0.0:
            # point 6: hysteresis over the step, closed form for the held current
            a_h = math.exp(-self.hyst_gamma * theta * abs(I) * dt)
            hy = a_h * hy + (1.0 - a_h) * (-1.0 if I > 0.0 else 1.0)
            self.var_h *= a_h * a_h
            self.h = hy
        var_hv = M * M * self.var_h  # voltage variance of the unknown part of M h [V^2]
        if I_prev is not None:
            if dt != self._dt_cached:
                self._rc(dt)
            a, b, sigma_I, q_vc, q_theta = self._pred
            # --- prediction, Eqs. (1)-(2) with zero-order hold -------------------------
            # x = [SOC, V_c, theta], F = [[1, 0, -I dt], [0, a, 0], [0, 0, 1]]
            c = I * dt
            soc_prev, v_prev = soc, v_c
            soc -= theta * c  # Eq. (1)
            v_c = a * v_c + b * I  # Eq. (2)
            q_s = theta * dt * sigma_I
            p11 = p11 - 2.0 * c * p13 + c * c * p33 + q_s * q_s
            p12 = a * (p12 - c * p23)
            p13 = p13 - c * p33
            p22 = a * a * p22 + q_vc
            p23 = a * p23
            p33 = p33 + q_theta * dt
            self.p_R += self.q_R * dt
            # --- R from the voltage jump at a current step ----------------------------
            dI = I - I_prev
            if dI >= self.dI_min or dI <= -self.dI_min:
                # model change of OCV - V_c over the step (no R), from the previous posterior
                dE = (m.ocv(soc) - v_c) - (m.ocv(soc_prev) - v_prev) + M * (hy - hy_prev)
                y_R = (V_t - self.V_prev) - dE  # = -dI R + noise
                h = -dI
                p_R = self.p_R
                k_R = p_R * h / (h * h * p_R + self.r_diff)
                R += k_R * (y_R - h * R)
                R = self.R_lo if R < self.R_lo else (self.R_hi if R > self.R_hi else R)
                self.p_R = p_R - k_R * h * p_R
                self.n_R_updates += 1
        # --- measurement update, Eq. (3) ---------------------------------------------------
        # statistical linear regression of OCV(SOC) over 3 Gauss-Hermite points
        # SOC_hat, SOC_hat +- sqrt(3) sigma (the SOC part of an unscented update; V_c and
        # I R enter linearly): mean g, slope h1 = cov(SOC, OCV)/p11 and linearisation
        # error omega = var(OCV) - h1^2 p11, added to the measurement noise.
        var = p11 if p11 > 1e-8 else 1e-8
        dsp = _SQRT3 * math.sqrt(var)
        gm, g0, gp = m.ocv3(soc, dsp)
        gbar = (gm + gp) * _W1 + g0 * _W0
        h1 = (gp - gm) * dsp * _W1 / var
        em, ep, e0 = gm - gbar, gp - gbar, g0 - gbar
        omega = _W1 * (em * em + ep * ep) + _W0 * e0 * e0 - h1 * h1 * var
        if omega < 0.0:
            omega = 0.0
        y = V_t - (gbar + M * hy - v_c - I * R)
        r = self.r_fast + omega + var_hv
        if self.var_ocv:
            # the curve's position in SOC is uncertain too (point 4): its slope times
            # that uncertainty is voltage error where the OCV is steep
            r += h1 * h1 * self.var_shift
            # with the OCV bias state b (point 4): x = [SOC, V_c, theta, b], H = [h1, -1, 0, 1]
            p14, p24, p34, p44 = self.Pb
            if I_prev is not None:
                c = I * dt
                p14 = p14 - c * p34  # F row 1 = [1, 0, -c, 0]
                p24 = self._pred[0] * p24
                p44 += self.q_b_per_soc * theta * (c if c > 0.0 else -c)
            y -= self.bias
            ph1 = h1 * p11 - p12 + p14
            ph2 = h1 * p12 - p22 + p24
            ph3 = h1 * p13 - p23 + p34
            ph4 = h1 * p14 - p24 + p44
            s = h1 * ph1 - ph2 + ph4 + r
            if not s > 0.0:
                self._refuse_innovation_variance(s)
            # a model that may be wrong: innovations beyond GATE sigmas (where the model
            # cannot explain the voltage, e.g. its made-up steep ends) are clipped, so
            # that one stretch of wrong model moves the states by at most GATE sigmas a
            # step instead of dragging theta to its clamp (Huber-type update)
            lim = GATE * math.sqrt(s)
            y = lim if y > lim else (-lim if y < -lim else y)
            # point 5: where the voltage cannot resolve the SOC to THETA_SOC_RESOLUTION
            # against the model-error bound, SOC and theta are consider states (gain 0)
            k1, k2, k3, k4 = ph1 / s, ph2 / s, ph3 / s, ph4 / s
            h2 = h1 * h1
            var_model = self.var_ocv + var_hv
            if h2 * self.theta_soc_res2 < var_model:
                k3 = 0.0
                if h2 * self.soc_res2 < var_model:
                    k1 = 0.0
            self.bias += k4 * y
            # covariance for any gain K: P - K (HP) - (HP)' K' + K S K' (Joseph, no R term
            # needed: it is inside S)
            self.Pb = (p14 - k1 * ph4 - ph1 * k4 + k1 * k4 * s,
                       p24 - k2 * ph4 - ph2 * k4 + k2 * k4 * s,
                       p34 - k3 * ph4 - ph3 * k4 + k3 * k4 * s,
                       p44 - k4 * ph4)
            self.P = (p11 - 2.0 * k1 * ph1 + k1 * k1 * s,
                      p12 - k1 * ph2 - ph1 * k2 + k1 * k2 * s,
                      p13 - k1 * ph3 - ph1 * k3 + k1 * k3 * s,
                      p22 - k2 * ph2,
                      p23 - k2 * ph3 - ph2 * k3 + k2 * k3 * s,
                      p33 - 2.0 * k3 * ph3 + k3 * k3 * s)
        else:
            # H = [h1, -1, 0]
            ph1 = h1 * p11 - p12
            ph2 = h1 * p12 - p22
            ph3 = h1 * p13 - p23
            s = h1 * ph1 - ph2 + r
            if not s > 0.0:
                self._refuse_innovation_variance(s)
            k1, k2, k3 = ph1 / s, ph2 / s, ph3 / s
            self.P = (p11 - k1 * ph1, p12 - k1 * ph2, p13 - k1 * ph3, p22 - k2 * ph2,
                      p23 - k2 * ph3, p33 - k3 * ph3)
        soc += k1 * y
        v_c += k2 * y
        theta += k3 * y
        theta = self.theta_lo if theta < self.theta_lo else (
            self.theta_hi if theta > self.theta_hi else theta)
        self.soc = -0.05 if soc < -0.05 else (1.05 if soc > 1.05 else soc)
        self.v_c, self.theta, self.R = v_c, theta, R
        self.innovation = y
        self.I_prev = I
        self.V_prev = V_t

    def _refuse_innovation_variance(self, s: float):
        # s = H P H' + r > 0 for a positive definite P; anything else (a NaN included)
        # would corrupt every estimate for good (and math.sqrt(s) raises or is nan)
        raise FloatingPointError(f"estimator {self.name!r}: innovation variance s = {s!r} "
                                 f"is not positive (covariance P = {self.P!r})")

    def step(self, t, dt, u):
        self.update(dt, u[0], u[1])
        return (self.soc, self.v_c, self.theta, self.R)

    @property
    def soc_std(self) -> float:
        """Standard deviation of the SOC estimate [1]."""
        return math.sqrt(max(self.P[0], 0.0))
