"""Limits a real charger must respect, as bounds on the next current command.

The paper's control laws leave them out; every current this project commands passes
through the bounds of this module: the charging laws (CCCV baseline, Mode 1 LQ) and
Mode 2's fault-tolerant discharge through :class:`CurrentLimiter`, which turns the
voltage, current and temperature limits into an interval [I_lo, I_hi] for the current
applied over the next step [t, t + dt); the cell-lab cycler of ``cosim identify``
(:mod:`cosim.cycler`), which has no cell model yet, through its model-free part,
:class:`TrendBound`, on each side of the voltage window.

Sign convention (paper): I > 0 discharges, I < 0 charges. Both sides are the same law
mirrored: the *drive* d >= 0 is the current toward the limit (-I for V_max, I for V_min),
the *distance* D = V_max - V_t (V_t - V_min) and the *approach* the change of V_t toward
the limit. The goal: the next measured V_t stays in [V_min - 2 mV, V_max + 2 mV].

Voltage limit, model part ("CV-like")
    V_t(t+dt) = OCV(SOC(t+dt)) - V_c(t+dt) - I R  (Eq. (3)). With the measured
    E(t) = V_t(t) + I_meas R_hat = OCV - V_c (no bias from a wrong SOC estimate) and the
    one-step model  SOC+ = SOC - theta I dt (Eq. (1)),  V_c+ = a V_c + R1 (1-a) I (Eq. (2)),

        V_t(t+dt) ~= E + (1-a) V_c_hat - I (g theta dt + R1 (1-a) + R_hat),

    g = dOCV/dSOC. Requiring V_t(t+dt) <= V_max - margin gives a lower bound on I
    (charging); V_t(t+dt) >= V_min + margin an upper bound (discharging). Near the top
    this is constant-voltage charging: the bound tapers the current so that V_t settles
    at V_max - margin. At a fixed point the bound gives exactly V_max - margin whatever
    the error of R_hat or g (the prediction is closed on the measured V_t, below), so
    they only set the speed.
OCV slope near the ends
    g is the steeper of the cell file's table segment at SOC_hat and of the segment
    the largest current reaches within the look-ahead (LOOKAHEAD_PERIODS periods, below);
    beyond the table's ends its end segments (:meth:`CurrentLimiter.slope_ahead`). A
    steeper g only shrinks the bound (it multiplies the current) and does not move its
    fixed point: it is the conservative extrapolation. Where the cell's OCV collapses
    faster than the table says (a knee between two grid points, an end beyond the
    table), the margin comes from the measured trend (the trend bound).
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
    voltage window (a sanity bound, not reached by a plant the loop can hold). The bias
    lags a ramp of the prediction error by (rate x tau_b): where the model believes the
    OCV flat but the cell is at a knee, V_t approaches by several mV per step and the
    biased prediction lags by tens of mV. Hence the second, model-free part.
The trend bound (:class:`TrendBound`, both sides, from measured signals only)
    Measured trend. U_k = V_k + R I_{k-1}, the voltage behind the series resistance R
    (the estimator's R_hat; the cycler's measured one-step resistance), has no jump when
    the current changes. Its approach over the last period, z_k = +-(U_k - U_{k-1}), is
    the measured trend at the drive d = d_{k-1} applied over it, and

        w_k = z_k - z_{k-1} d_{k-1} / d_{k-2}

    its acceleration [V per period^2], the approach of the period before rescaled to the
    same drive (an approach driven by the current is proportional to it: dOCV/dt =
    g theta I; a knee's acceleration in time, g' (theta I)^2, to its square).
    Extrapolation. Holding a drive x for j periods, the distance becomes

        D_{k+j}(x) = D_k + R (d - x) - j z x/d - j (j+1)/2 w (x/d)^2,

    exact for a knee of constant acceleration in charge (V a parabola in the charge
    moved); R (d - x) is the ohmic recovery of the change. The bound is the largest
    x >= 0 with D_{k+1} >= margin and D_{k+j} >= 0 for j = 2 .. K (a quadratic in x for
    each j, solved in closed form), K = LOOKAHEAD_PERIODS = 4.
    Step. The one-period error of the extrapolation is the change of the acceleration
    w within the period (V per period^3): for a knee of constant acceleration it is 0,
    for an exponential one (approach e-folding every n periods) (1/6n^3) of the
    approach's level. That alone would hold V within 2 mV only while w changes by less
    than 2 mV per period^3 at the limit; the look-ahead makes it hold for far steeper
    knees, because it tapers earlier: once the limit is less than K periods away at the
    present approach, the bound lets the approach be at most D/K (plus the ohmic trade),
    so the drive falls as D/(K z/d) while D shrinks, each period moves less charge, and
    V stays inside even if the approach grows K-fold (4x) within one period unseen.
    Which knee it covers (tests/test_control_limits_trend.py; no model, noise-free):
    exponential knees with an e-folding of the approach down to 0.5 periods at the full
    current (the approach growing 7-fold per period; at 1 s and 1C, a knee over 0.07 %
    of SOC) stay within 0.3 mV of the limit; a kink (a slope discontinuity, which real
    OCV curves do not have) where the approach per period jumps m-fold is covered where
    it lies farther from the limit than one period's approach after the jump (issue
    20's NMC cell: 5 -> 70 mV per 1 s step at 1C, m = 14, at 280 mV). Beyond that, the
    period after an unseen jump overshoots by the unpredicted approach; the next bound
    is then 0 (D < 0): the excursion lasts one period.
    Noise (sigma_V, default SIGMA_V = the project's 1 mV sensor; a cell-lab channel's
    0.1 mV in the cycler). z has the noise sqrt(2) sigma_V, w
    sqrt(1 + (1+r)^2 + r^2) sigma_V (r = d_{k-1}/d_{k-2}; sqrt(6) sigma_V at constant
    drive). (i) w counts beyond its noise standard deviation only (for 1 mV: 2.45 mV per
    period^2; a slower knee is met by the linear term). (ii) z is scaled with the drive
    only where it exceeds SIGNIFICANCE = 2 standard deviations of its noise (2.8 mV per
    period for 1 mV): a smaller one says nothing about the current's effect (z/d would
    amplify the noise at a small drive); the bound is then one period with the measured
    z and, for the drive's effect, the last significant z/d or the model's sensitivity
    (g theta dt + R1 (1-a)), whichever is larger: its error is z's noise. (iii) the path
    never gains from a receding voltage (z < 0): that is relaxation (RC pairs, diffusion
    after a current cut), which turns as soon as the drive rises again. (iv) the
    acceleration is measured between periods at (nearly) the same drive only - where
    the drive changed by more than the noise can hide (|z (1 - r)| above w's noise), the
    change's own transient would pass for a change of acceleration, and the last clean
    estimate, rescaled by r^2, is kept. The 2 mV tolerance is
    on the measured voltage; a noisy measurement's own excursions are the model bound's
    business (its bias filter). The end of a charge (the CV cut-off) is decided on the
    bound without the trend part (``i_hold``): noise can dip the trend bound, not end a
    charge.
    Combined with the model bound the trend bound only tightens (never more current than
    the model allows); the model's CV target is 1 mV inside the limit, the trend's
    hard limit the window's edge itself, so it binds only where the model lags.
    What it costs in charge time (noise-free LQ and CC-CV charges from SOC 0.2 and 0.6
    to 0.98, as in ``cosim run foreign-plants``, each plant with the same identified
    cell file before and after this bound, the look-ahead slope and the LQ re-plan that
    continues from the command in force): CC-CV 0.00 % on the nominal plant, the four
    foreign ECM plants and the two steep test plants of tests/steep_plants.py (1371 s
    from 0.6 on the nominal plant, before and after); LQ +0.00 to +0.12 % on the
    nominal plant, +0.05 to +1.2 % on the others (largest: NMC811 from 0.6, 1986 ->
    2009 s, where the re-plan no longer jumps back up). The CV phases end at the same
    SOC: the model bound holds them, the trend bound binds only on the approach to a
    knee.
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
#: look-ahead of the trend bound [control periods] (module docstring, "Look-ahead")
LOOKAHEAD_PERIODS = 4
#: standard deviation of the voltage measurement [V]: the project's sensor (1 mV)
SIGMA_V = 1e-3
#: a measured approach counts as current-driven above this many standard deviations of
#: its noise (module docstring, "Noise")
SIGNIFICANCE = 2.0
_INF, _NAN = float("inf"), float("nan")


class TrendBound(Typed):
    """One side of the voltage window, from the measured voltage only: the largest drive
    current [A] whose extrapolated path stays inside for the next ``periods`` control
    periods (module docstring, "The trend bound").

    ``upper``: the bound of V_max (charging drives toward it; drive = -I), else of V_min
    (discharging; drive = I). ``v_limit`` [V]: the hard limit. ``margin`` [V]: distance
    from it that the first period's prediction keeps (0 where a model bound regulates
    the voltage, as in :class:`CurrentLimiter`; a cycler without a model regulates its
    CV phase with it). ``sigma_V`` [V]: standard deviation of the voltage measurement.
    ``periods`` = 0 turns the bound off.
    """

    def __init__(self, v_limit: float, upper: bool, periods: int = LOOKAHEAD_PERIODS,
                 sigma_V: float = SIGMA_V, margin: float = 0.0):
        if periods < 0:
            raise ValueError(f"periods must be >= 0, got {periods}")
        if not sigma_V >= 0.0:
            raise ValueError(f"sigma_V must be >= 0 [V], got {sigma_V}")
        self.v_limit = v_limit
        self.sign = 1.0 if upper else -1.0
        self.periods = periods
        self.sigma_V = sigma_V
        self.margin = margin
        self.z_min = SIGNIFICANCE * math.sqrt(2.0) * sigma_V  # noise of one difference
        self.reset()

    def reset(self):
        """Forget the measured history (a new run, or a new phase after a rest)."""
        self._u1 = _NAN  # U = V_t + R I of the last call [V]
        self._z1 = _NAN  # approach over the step before [V per period]
        self._d1 = 0.0  # drive over the step before [A]
        self._w = 0.0  # last acceleration measured at a steady drive [V per period^2]
        self._dw = 0.0  # that drive [A]
        self.zeta = 0.0  # last significant approach per unit drive [V per period per A]
        self.z = 0.0  # approach over the last step [V per period] (for inspection)
        self.w = 0.0  # its acceleration beyond noise [V per period^2]
        self.x1 = _INF  # the last call's bound over the first period alone [A]

    def bound(self, I_meas: float, V_t: float, R: float, g: float) -> float:
        """Largest drive [A] (>= 0; inf: no bound) for the next period, given the current
        ``I_meas`` [A] the voltage ``V_t`` [V] was measured with, the resistance ``R``
        [Ohm] of an instantaneous current change, and ``g`` [Ohm]: the further change of
        V over one period per ampere of drive where the measured trend does not say it
        (the model's OCV slope and RC pair; 0 without a model). ``x1`` keeps the bound
        over the next period alone (a CV regulator's: it re-decides every period)."""
        sg = self.sign
        d = -sg * I_meas  # drive over the period that ended at V_t
        u = V_t + R * I_meas  # the voltage behind R: no jump when the current changes
        u1, z1, d1 = self._u1, self._z1, self._d1
        self._u1, self._d1 = u, d
        if d <= 0.0:
            self.zeta = 0.0  # at rest or driving away: the approach starts anew
        if u1 != u1 or self.periods == 0:
            self._z1 = _NAN
            self.x1 = _INF
            return _INF
        z = sg * (u - u1)  # approach at drive d (the last change's ohmic jump removed)
        w = 0.0
        if z1 == z1 and d > 0.0 and d1 > 0.0:
            r = d / d1  # the approach before, rescaled to drive d (approach ~ drive)
            noise = self.sigma_V * math.sqrt(1.0 + (1.0 + r) * (1.0 + r) + r * r)
            if abs(z) * abs(1.0 - r) <= noise:
                # the drive changed too little for its transient (RC, diffusion) to show
                w = z - z1 * r
                w = w - noise if w > noise else 0.0
                self._w, self._dw = w, d
            elif self._dw > 0.0:
                # a larger change: its transient would pass for (de)acceleration; the last
                # clean estimate, rescaled to this drive (acceleration ~ drive^2)
                w = self._w * (d / self._dw) * (d / self._dw)
        if d <= 0.0:
            self._w, self._dw = 0.0, 0.0
        self._z1 = z
        self.z, self.w = z, w
        D = sg * (self.v_limit - V_t)  # distance to the limit [V]
        if d > 0.0 and z > self.z_min:
            # current-driven approach: it scales with the drive x (z x/d) and its
            # acceleration with x^2; path over j periods j z x/d + j(j+1)/2 w (x/d)^2
            self.zeta = z / d
            x = _INF
            aw = w / (d * d)
            for j in range(1, self.periods + 1):
                c = D + R * d - (self.margin if j == 1 else 0.0)
                if c <= 0.0:
                    xj = 0.0
                else:
                    a = 0.5 * j * (j + 1) * aw
                    bj = R + j * z / d
                    xj = 2.0 * c / (bj + math.sqrt(bj * bj + 4.0 * a * c))
                if j == 1:
                    self.x1 = xj
                if xj < x:
                    x = xj
            return x
        # approach within noise, or no drive before: one period, the drive's effect from
        # the last significant measurement or the model, whichever is larger
        gz = self.zeta if self.zeta > g else g
        zp = z if z > 0.0 else 0.0  # a receding voltage relaxes: it turns when the drive rises
        c = D - self.margin + R * d - zp - w + gz * d
        den = R + gz
        x = 0.0 if c <= 0.0 else (c / den if den > 0.0 else _INF)
        self.x1 = x
        return x


class CurrentLimiter(Typed):
    """Bounds on the next current command from V, I and T limits.

    Parameters
    ----------
    model : CellModel
        The controller's cell model (tables, R1, tau_RC, limits).
    dt : float
        Control period [s] (the step over which the command is held).
    v_margin : float
        Margin [V] kept below V_max (and above V_min) by the model's voltage bound.
    t_band : float
        Width [K] of the linear current derating below T_max.
    I_charge_max, I_discharge_max : float
        Current magnitudes [A]; defaults from the cell file (charge) and 4C (discharge).
    T_max : float
        Charging temperature limit [K]; default the cell's T_charge_max_K (45 C).
    sigma_V : float
        Standard deviation of the voltage measurement [V] (default the project's 1 mV).
    lookahead : int
        Periods of the trend bound's look-ahead (0: no trend bound).
    """

    def __init__(self, model: CellModel = DEFAULT_MODEL, dt: float = 1.0, v_margin: float = 1e-3,
                 t_band: float = 3.0, I_charge_max: float | None = None,
                 I_discharge_max: float | None = None, T_max: float | None = None,
                 V_max: float | None = None, V_min: float | None = None,
                 sigma_V: float = SIGMA_V, lookahead: int = LOOKAHEAD_PERIODS):
        self.m = model
        self.dt = dt
        self.a_rc, self.b_rc = model.rc_factors(dt)
        self.v_limit = model.V_max if V_max is None else V_max
        self.v_floor = model.V_min if V_min is None else V_min
        self.v_hi = self.v_limit - v_margin
        self.v_lo = self.v_floor + v_margin
        self.I_charge_max = model.I_charge_max if I_charge_max is None else I_charge_max
        self.I_discharge_max = 4.0 * model.one_C if I_discharge_max is None else I_discharge_max
        self.T_max = model.T_charge_max if T_max is None else T_max
        self.t_band = t_band
        self.lam = 1.0 / BIAS_PERIODS
        self.bias_max = 0.05 * (model.V_max - model.V_min)
        self.lookahead = lookahead
        self.upper = TrendBound(self.v_limit, True, lookahead, sigma_V)
        self.lower = TrendBound(self.v_floor, False, lookahead, sigma_V)
        self.reset()

    def reset(self):
        """Forget the measured-voltage bias, the pending prediction and the measured
        trend (new charge)."""
        self.bias = 0.0
        self._s = _NAN  # V_pred(t+dt) = _s - I _den of the last call
        self._den = 0.0
        self.upper.reset()
        self.lower.reset()
        self.trend = False  # True while the measured-trend bound is the binding one
        self.cv = False  # True while a voltage bound is the binding one (charging)
        self.i_hold = 0.0  # the bound without the trend part [A] (model and temperature)

    def slope_ahead(self, soc: float, theta: float, direction: float) -> float:
        """dOCV/dSOC [V] for the voltage bound: the steeper of the table segment at SOC
        and of the one the largest current reaches within the look-ahead (``direction``
        +1 charging, -1 discharging): beyond the table's ends its end segments, never a
        flatter one (module docstring, "OCV slope")."""
        m = self.m
        i_max = self.I_charge_max if direction > 0.0 else self.I_discharge_max
        reach = theta * i_max * self.dt * (self.lookahead if self.lookahead > 1 else 1)
        g0 = m.slope(soc)
        g1 = m.slope(soc + direction * reach)
        return g1 if g1 > g0 else g0

    def _predict(self, I_meas, V_t, soc, v_c, theta, R, direction):
        """(bias-corrected V_pred(t+dt) at I = 0, dV_pred/d(-I)) [V, Ohm]; updates the bias
        from the error of the previous prediction (module docstring)."""
        s_prev = self._s
        if s_prev == s_prev:
            b = self.bias
            b += self.lam * (V_t - (s_prev - I_meas * self._den) - b)
            bm = self.bias_max
            self.bias = bm if b > bm else (-bm if b < -bm else b)
        g = self.slope_ahead(soc, theta, direction)
        den = g * theta * self.dt + self.b_rc + R
        s = V_t + I_meas * R + (1.0 - self.a_rc) * v_c  # E + (1 - a) V_c
        self._s, self._den = s, den
        return s + self.bias, den

    def charge_bound(self, I_meas: float, V_t: float, T: float, soc: float, v_c: float,
                     theta: float, R: float) -> float:
        """Most negative allowed current I_lo [A] (charging side) for the next step."""
        # voltage bound (Eqs. (1)-(3) one step ahead, closed on the measured V_t)
        s, den = self._predict(I_meas, V_t, soc, v_c, theta, R, 1.0)
        i_v = (s - self.v_hi) / den
        # temperature derating on the measured T
        frac = (self.T_max - T) / self.t_band
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        i_t = -self.I_charge_max * frac
        hold = i_v if i_v > i_t else i_t
        self.i_hold = hold if hold < 0.0 else 0.0
        # model-free bound from the measured trend (module docstring)
        i_tr = -self.upper.bound(I_meas, V_t, R, den - R)
        self.trend = i_tr > i_v
        if self.trend:
            i_v = i_tr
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
        s, den = self._predict(I_meas, V_t, soc, v_c, theta, R, -1.0)
        i_v = (s - self.v_lo) / den
        hold = i_v if i_v < self.I_discharge_max else self.I_discharge_max
        self.i_hold = hold if hold > 0.0 else 0.0
        i_tr = self.lower.bound(I_meas, V_t, R, den - R)
        self.trend = i_tr < i_v
        if self.trend:
            i_v = i_tr
        hi = i_v if i_v < self.I_discharge_max else self.I_discharge_max
        return hi if hi > 0.0 else 0.0
