"""Limits a real charger must respect, as bounds on the next current command.

The paper's control laws leave them out; every charging law here (CCCV baseline,
Mode 1 LQ, Mode 2 fault-tolerant discharge) passes its raw current through
:class:`CurrentLimiter`, which turns the voltage, current and temperature limits into
an interval [I_lo, I_hi] for the current applied over the next step [t, t + dt).

Sign convention (paper): I > 0 discharges, I < 0 charges.

Voltage limit ("CV-like")
    V_t(t+dt) = OCV(SOC(t+dt)) - V_c(t+dt) - I R  (Eq. (3)). With the measured
    E(t) = V_t(t) + I_meas R_hat = OCV - V_c (no bias from a wrong SOC estimate) and the
    one-step model  SOC+ = SOC - theta I dt (Eq. (1)),  V_c+ = a V_c + R1 (1-a) I (Eq. (2)),

        V_t(t+dt) ~= E + (1-a) V_c_hat - I (g theta dt + R1 (1-a) + R_hat),

    g = dOCV/dSOC at SOC_hat. Requiring V_t(t+dt) <= V_max - margin gives a lower bound
    on I (charging); V_t(t+dt) >= V_min + margin an upper bound (discharging). Near the
    top this is constant-voltage charging: the bound tapers the current so that V_t
    settles at V_max - margin. At a fixed point the bound gives exactly V_max - margin
    whatever the error of R_hat (it cancels with E), so R_hat only sets the speed.
    The model alone does not hold the limit on a plant it does not describe (another OCV
    curve, a second, fast RC pair, a wrong SOC estimate where the OCV is steep): its
    one-step prediction is then off by a few mV per step, and V_t overshoots.

Closing the loop on the measured voltage (integral action)
    Each call first compares the measured V_t(t) with the prediction made one step
    earlier for the current that was applied, e = V_t(t) - V_pred(t), and updates a bias

        b <- b + lambda (e - b),   lambda = dt / tau_b,  tau_b = 5 dt,

    then bounds V_pred(t+dt) + b. In a CV phase the bound puts V_pred + b at the target,
    so the mean of V_t - (V_max - margin) is driven to 0: an integral controller on the
    measured voltage error, with the model as its feed-forward. It also learns the
    prediction error during the CC phase, before the limit is reached, so the CV phase
    starts on a corrected prediction. tau_b = 5 steps: fast against the slowest error
    that matters (an unmodelled RC pair of tens of seconds; a steep OCV segment reached
    from a flat one changes the error once, at the kink), and with voltage noise sigma_V
    the bias has a standard deviation ~ sqrt(2 lambda/(2 - lambda)) sigma_V = 0.47 sigma_V,
    half the 1 mV margin for the project's 1 mV sensor. |b| is clamped to 5 % of the
    voltage window (a sanity bound, not reached by a plant the loop can hold).
A model-free bound from the measured trend
    The bias follows a ramp of the prediction error with a lag of rate x tau_b: where
    the model believes the OCV flat but the cell is full, V_t rises by several mV per
    step and the biased prediction lags it by ~25 mV. So the voltage bound also
    extrapolates the measured voltage itself one step,

        V_trend(t+dt) = V_t(t) + r - (I - I_meas) den,
        r = V_t(t) - V_t(t-dt) + R_hat (I_meas - I_meas(t-dt)),

    r the measured rise over the last step at the current then applied (the jump of the
    last current change removed), den the same sensitivity to the current as the model
    bound (OCV slope, RC pair and R_hat). It must hold V_trend <= V_max (the hard
    limit, 1 mV above the model's target, so that it binds only where the model lags);
    the more conservative of it and the model's bound is taken. Its one-step error is
    the growth of the rise within the step, V_t(t+dt) - V_trend = r(t+dt) - r(t) at the
    same current: the limit holds to V_max + 2 mV while the rise per step grows by less
    than 2 mV per step. For an exponential top (rise e-folding every n steps, the rise
    at V_max is (V_max - V_plateau)/n at most) that is n >~ 10 steps: the LFP top
    (3.35 -> 3.43 -> 3.6 V per 0.01 SOC) e-folds in ~25 s at 1.45C, faster at 2C only
    above 3.5C (tests/test_control_limits_trend.py: n = 10, 20, 40 held; the model bound
    alone exceeds V_max + 2 mV at n = 10). The bound only tightens (never more charging
    than the model bound), and it binds only while V_t rises.
Current limit
    -I_charge_max <= I <= I_discharge_max.
Temperature limit (charging only)
    |I| derated linearly from I_charge_max at T_max - band to 0 at T_max, on the
    measured temperature.
"""
from __future__ import annotations

import math

from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.typed import Typed

#: time constant of the measured-voltage bias, in control periods (module docstring)
BIAS_PERIODS = 5.0


class CurrentLimiter(Typed):
    """Bounds on the next current command from V, I and T limits.

    Parameters
    ----------
    model : CellModel
        The controller's cell model (tables, R1, tau_RC, limits).
    dt : float
        Control period [s] (the step over which the command is held).
    v_margin : float
        Margin [V] kept below V_max (and above V_min) by the voltage bound.
    t_band : float
        Width [K] of the linear current derating below T_max.
    I_charge_max, I_discharge_max : float
        Current magnitudes [A]; defaults from the cell file (charge) and 4C (discharge).
    T_max : float
        Charging temperature limit [K]; default the cell's T_charge_max_K (45 C).
    """

    def __init__(self, model: CellModel = DEFAULT_MODEL, dt: float = 1.0, v_margin: float = 1e-3,
                 t_band: float = 3.0, I_charge_max: float | None = None,
                 I_discharge_max: float | None = None, T_max: float | None = None,
                 V_max: float | None = None, V_min: float | None = None):
        self.m = model
        self.dt = dt
        self.a_rc, self.b_rc = model.rc_factors(dt)
        self.v_limit = model.V_max if V_max is None else V_max
        self.v_hi = self.v_limit - v_margin
        self.v_lo = (model.V_min if V_min is None else V_min) + v_margin
        self.I_charge_max = model.I_charge_max if I_charge_max is None else I_charge_max
        self.I_discharge_max = 4.0 * model.one_C if I_discharge_max is None else I_discharge_max
        self.T_max = model.T_charge_max if T_max is None else T_max
        self.t_band = t_band
        self.lam = 1.0 / BIAS_PERIODS
        self.bias_max = 0.05 * (model.V_max - model.V_min)
        self.reset()

    def reset(self):
        """Forget the measured-voltage bias and the pending prediction (new charge)."""
        self.bias = 0.0
        self._s = math.nan  # V_pred(t+dt) = _s - I _den of the last call
        self._den = 0.0
        self._v_last = math.nan  # measured V_t and I_meas of the last call (trend bound)
        self._i_last = 0.0
        self.trend = False  # True while the measured-trend bound is the binding one
        self.cv = False  # True while the voltage bound is the binding one (charging)

    def _predict(self, I_meas, V_t, soc, v_c, theta, R):
        """(bias-corrected V_pred(t+dt) at I = 0, dV_pred/d(-I)) [V, Ohm]; updates the bias
        from the error of the previous prediction (module docstring)."""
        s_prev = self._s
        if s_prev == s_prev:
            b = self.bias
            b += self.lam * (V_t - (s_prev - I_meas * self._den) - b)
            bm = self.bias_max
            self.bias = bm if b > bm else (-bm if b < -bm else b)
        g = self.m.slope(soc)
        den = g * theta * self.dt + self.b_rc + R
        s = V_t + I_meas * R + (1.0 - self.a_rc) * v_c  # E + (1 - a) V_c
        self._s, self._den = s, den
        return s + self.bias, den

    def charge_bound(self, I_meas: float, V_t: float, T: float, soc: float, v_c: float,
                     theta: float, R: float) -> float:
        """Most negative allowed current I_lo [A] (charging side) for the next step."""
        # voltage bound (Eqs. (1)-(3) one step ahead, closed on the measured V_t)
        s, den = self._predict(I_meas, V_t, soc, v_c, theta, R)
        i_v = (s - self.v_hi) / den
        # model-free bound from the measured trend (module docstring)
        v_last = self._v_last
        self._v_last, self._i_last, i_last = V_t, I_meas, self._i_last
        self.trend = False
        if v_last == v_last:
            rise = V_t - v_last + R * (I_meas - i_last)
            if rise > 0.0:
                i_tr = I_meas + (V_t + rise - self.v_limit) / den
                if i_tr > i_v:
                    i_v = i_tr
                    self.trend = True
        # temperature derating on the measured T
        frac = (self.T_max - T) / self.t_band
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        i_t = -self.I_charge_max * frac
        if i_v > i_t:
            self.cv = True
            lo = i_v
        else:
            self.cv = False
            lo = i_t
        return lo if lo < 0.0 else 0.0

    def discharge_bound(self, I_meas: float, V_t: float, soc: float, v_c: float,
                        theta: float, R: float) -> float:
        """Largest allowed current I_hi [A] (discharging side) for the next step."""
        s, den = self._predict(I_meas, V_t, soc, v_c, theta, R)
        i_v = (s - self.v_lo) / den
        hi = i_v if i_v < self.I_discharge_max else self.I_discharge_max
        return hi if hi > 0.0 else 0.0
