"""Prediction of a constant-current charge with the charger's own model, for planning.

A charger that plans when and how fast to charge (:mod:`cosim.control.session`,
:mod:`cosim.control.health_aware`) needs the charge's duration and its SOC and
temperature history before it starts. This module simulates the charge the stack would
run: constant current ``I_A`` (at most the power limit over V_max), tapered by the
**same** :class:`~cosim.control.limits.CurrentLimiter` the stack's Mode 1 uses (its
public :meth:`~cosim.control.limits.CurrentLimiter.charge_bound`: voltage, current and
temperature limits, whatever they are), until the target SOC or the CV cut-off, on the
controller's cell model (Eqs. (1)-(3), (7); :class:`~cosim.control.cellmodel.CellModel`)
with the estimated theta and R and a given coolant temperature.

Explicit Euler at ``dt`` (default 20 s: 1/130 of R1 C1, 1/22 of m Cp / hA; the limiter is
built for that step, its one-step voltage prediction then looks 20 s ahead).
Units SI; I > 0 discharges.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.control.cellmodel import CellModel
from cosim.control.limits import CurrentLimiter

#: CV cut-off of the stack's Mode 1 (LQCharger's default) [C]
CUTOFF_C_RATE = 0.05


@dataclass
class PredictedCharge:
    """A predicted charge: samples every ``dt`` s from its start."""

    t_s: np.ndarray  # from the start of the charge
    soc: np.ndarray
    T_K: np.ndarray
    I_A: np.ndarray  # applied over [t, t + dt) (< 0 charging); last entry 0
    reached: bool  # the target SOC (or the CV cut-off) was reached within t_max

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def T_max_K(self) -> float:
        return float(self.T_K.max())

    def time_between(self, soc_lo: float, soc_hi: float) -> float:
        s = np.maximum.accumulate(self.soc)
        if s[-1] < soc_hi or s[0] > soc_lo:
            return math.nan
        return float(np.interp(soc_hi, s, self.t_s) - np.interp(soc_lo, s, self.t_s))


def predict_charge(model: CellModel, *, soc0: float, soc_target: float, I_A: float, T0_K: float,
                   coolant_K: float, theta: float, R: float, v_c0: float = 0.0,
                   power_limit_W: float = math.inf, dt: float = 20.0, t_max_s: float = 12 * 3600.0,
                   limiter: CurrentLimiter | None = None) -> PredictedCharge:
    """The charge from ``soc0`` to ``soc_target`` at ``I_A`` [A, > 0 = magnitude of the
    charging current], coolant at ``coolant_K`` (see the module docstring)."""
    m = model
    lim = limiter if limiter is not None else CurrentLimiter(m, dt=dt)
    lim.reset()
    a_rc, b_rc = m.rc_factors(dt)
    hA, mCp = m.hA, m.mCp
    I_cut = CUTOFF_C_RATE * m.one_C
    soc, v_c, T = soc0, v_c0, T0_K
    I_prev = 0.0
    ts, socs, Ts, Is = [], [], [], []
    t = 0.0
    reached = False
    while t <= t_max_s:
        V_t = m.ocv(soc) - v_c - I_prev * R
        ts.append(t)
        socs.append(soc)
        Ts.append(T)
        if soc >= soc_target:
            reached = True
            Is.append(0.0)
            break
        I = -I_A
        if power_limit_W < math.inf and V_t > 0.0:
            I = max(I, -power_limit_W / max(V_t, m.V_max))
        lo = lim.charge_bound(I_prev, V_t, T, soc, v_c, theta, R)
        if lo > I:
            I = lo
            if lim.cv and -I < I_cut:
                reached = True
                Is.append(0.0)
                break
        I = min(0.0, I)  # the limiter may allow no charge (derated to 0 at T_max): wait
        I = max(I, -(soc_target - soc) / (theta * dt))  # land on the target
        Is.append(I)
        q_heat = I * v_c + I * I * R - I * T * m.mu(soc)  # Eq. (7) heat terms
        T += dt * (-hA * (T - coolant_K) + q_heat) / mCp
        soc += -dt * theta * I  # Eq. (1)
        v_c = a_rc * v_c + b_rc * I  # Eq. (2)
        I_prev = I
        t += dt
    return PredictedCharge(np.array(ts), np.array(socs), np.array(Ts), np.array(Is), reached)


def relax_temperature(T0_K: float, ambient_K: float, duration_s: float, model: CellModel) -> float:
    """Cell temperature after ``duration_s`` at rest in ``ambient_K`` (Eq. (7), I = 0)."""
    return ambient_K + (T0_K - ambient_K) * math.exp(-duration_s * model.hA / model.mCp)
