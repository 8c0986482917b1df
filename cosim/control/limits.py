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
Current limit
    -I_charge_max <= I <= I_discharge_max.
Temperature limit (charging only)
    |I| derated linearly from I_charge_max at T_max - band to 0 at T_max.
"""
from __future__ import annotations

from cosim.control.cellmodel import CellModel, DEFAULT_MODEL


class CurrentLimiter:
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
        self.v_hi = (model.V_max if V_max is None else V_max) - v_margin
        self.v_lo = (model.V_min if V_min is None else V_min) + v_margin
        self.I_charge_max = model.I_charge_max if I_charge_max is None else I_charge_max
        self.I_discharge_max = 4.0 * model.one_C if I_discharge_max is None else I_discharge_max
        self.T_max = model.T_charge_max if T_max is None else T_max
        self.t_band = t_band

    def charge_bound(self, I_meas: float, V_t: float, T: float, soc: float, v_c: float,
                     theta: float, R: float) -> float:
        """Most negative allowed current I_lo [A] (charging side) for the next step."""
        # voltage bound (Eq. (1)-(3) one step ahead)
        E = V_t + I_meas * R
        g = self.m.slope(soc)
        den = g * theta * self.dt + self.b_rc + R
        i_v = (E + (1.0 - self.a_rc) * v_c - self.v_hi) / den
        # temperature derating
        frac = (self.T_max - T) / self.t_band
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        i_t = -self.I_charge_max * frac
        lo = i_v if i_v > i_t else i_t
        return lo if lo < 0.0 else 0.0

    def discharge_bound(self, I_meas: float, V_t: float, soc: float, v_c: float,
                        theta: float, R: float) -> float:
        """Largest allowed current I_hi [A] (discharging side) for the next step."""
        E = V_t + I_meas * R
        g = self.m.slope(soc)
        den = g * theta * self.dt + self.b_rc + R
        i_v = (E + (1.0 - self.a_rc) * v_c - self.v_lo) / den
        hi = i_v if i_v < self.I_discharge_max else self.I_discharge_max
        return hi if hi > 0.0 else 0.0
