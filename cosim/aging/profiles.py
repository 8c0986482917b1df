"""Cycling profiles for aging studies: one cycle of the cell under a cycling protocol.

A cycle starts at the end of a discharge (SOC = ``soc_min``), charges by CC-CV to
``soc_max``, rests, discharges (constant current, or a dynamic profile with the same
mean current and short regenerative pulses) down to ``soc_min`` and rests. The cell is
the project's equivalent circuit and average thermal model (Eqs. (1)-(3), (7), from
:mod:`cosim.cell`), integrated by explicit Euler with step ``dt`` (much shorter than
R1*C1 = 2631 s and m*Cp/(h*A) = 448 s), with the aged inverse capacity theta and
resistance R held constant over the cycle (aging is slow).

These profiles generate the "true" aging data for the identification of Eqs. (5)-(6)
(:mod:`cosim.aging.identify`) and the representative cycles of long aging runs. They
are not the plant FMU: they only need SOC, T and I trajectories that are plausible for
the cell.

Units: SI (s, A, K, V, C); C-rates as multiples of ``cell.one_C_A``. Current sign:
I > 0 discharge, I < 0 charge.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..cell import NOMINAL, Cell


@dataclass(frozen=True)
class CyclingProtocol:
    """A repeated charge/discharge cycle.

    soc_min, soc_max : SOC window (DOD = soc_max - soc_min, before CV shortfall)
    charge_c, discharge_c : CC charge current and mean discharge current [C-rate, > 0]
    T_ambient_K : cooling temperature T_inf [K]
    cv : hold V_max after the CC phase until SOC = soc_max or |I| < cv_cutoff_c
    dynamic : discharge with a periodic drive-like profile (mean = discharge_c)
    rest_after_charge_s, rest_after_discharge_s : rests [s]
    """

    soc_min: float = 0.6
    soc_max: float = 0.98
    charge_c: float = 1.0
    discharge_c: float = 1.0
    T_ambient_K: float = 298.15
    cv: bool = True
    cv_cutoff_c: float = 0.05
    dynamic: bool = False
    rest_after_charge_s: float = 0.0
    rest_after_discharge_s: float = 0.0

    @property
    def dod(self) -> float:
        return self.soc_max - self.soc_min

    def with_(self, **kw) -> "CyclingProtocol":
        return replace(self, **kw)


#: dynamic discharge: 300 s period of (multiple of the mean current, duration [s]);
#: mean = 1 (time-weighted), with a 20 s regenerative (charging) pulse
DYNAMIC_PATTERN = ((1.6, 90.0), (0.6, 100.0), (2.0, 50.0), (-0.3, 20.0), (0.15, 40.0))


def _dynamic_multiplier(tau: float) -> float:
    total = sum(d for _, d in DYNAMIC_PATTERN)
    k = tau % total
    for m, d in DYNAMIC_PATTERN:
        if k < d:
            return m
        k -= d
    return DYNAMIC_PATTERN[-1][0]


def _pattern_mean() -> float:
    total = sum(d for _, d in DYNAMIC_PATTERN)
    return sum(m * d for m, d in DYNAMIC_PATTERN) / total


def _table_interp(x_tab: np.ndarray, y_tab: np.ndarray):
    """Scalar linear interpolation on an evenly spaced table, clamped (= np.interp there)."""
    x0, h, last = float(x_tab[0]), float(x_tab[1] - x_tab[0]), len(x_tab) - 2
    ys = [float(v) for v in y_tab]

    def f(x: float) -> float:
        u = (x - x0) / h
        if u <= 0.0:
            return ys[0]
        k = int(u)
        if k > last:
            return ys[-1]
        w = u - k
        return ys[k] + w * (ys[k + 1] - ys[k])

    return f


@dataclass
class Cycle:
    """One simulated cycle: arrays of time [s], SOC, T [K], I [A], V_t [V]."""

    t: np.ndarray
    soc: np.ndarray
    T: np.ndarray
    I: np.ndarray
    V: np.ndarray
    end_state: tuple[float, float, float]  # (SOC, V_c, T) at the end

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def simulate_cycle(protocol: CyclingProtocol, *, cell: Cell = NOMINAL, q: float = 1.0, r: float = 1.0,
                   dt: float = 10.0, v_c0: float = 0.0, T0: float | None = None,
                   max_duration_s: float = 20 * 86400.0) -> Cycle:
    """One cycle of ``protocol`` from SOC = soc_min (end of the previous discharge).

    q, r: relative capacity and resistance (theta = 1/(q Q0), R = r R0).
    v_c0, T0: initial RC voltage [V] and temperature [K] (default: rested, T_inf).
    """
    p = protocol
    if not (0.0 <= p.soc_min < p.soc_max <= 1.0):
        raise ValueError(f"need 0 <= soc_min < soc_max <= 1, got {p.soc_min}, {p.soc_max}")
    theta = 1.0 / (q * cell.capacity_C)
    R = r * cell.R0_ohm
    R1 = cell.R1_ohm
    tau = cell.tau_RC_s
    a_rc = np.exp(-dt / tau)  # exact RC update over a step at constant current
    hA, mCp, T_inf = cell.hA_W_per_K, cell.mCp_J_per_K, p.T_ambient_K
    one_c = cell.one_C_A
    ocv = _table_interp(cell.soc_table, cell.ocv_table_V)
    mu = _table_interp(cell.soc_table, cell.mu_table_V_per_K)
    mean_dyn = _pattern_mean()

    soc, v_c, T = p.soc_min, v_c0, (T_inf if T0 is None else T0)
    t = 0.0
    ts, socs, Ts, Is, Vs = [], [], [], [], []

    def record(I: float) -> None:
        ts.append(t)
        socs.append(soc)
        Ts.append(T)
        Is.append(I)
        Vs.append(ocv(soc) - v_c - I * R)

    def advance(I: float) -> None:
        nonlocal soc, v_c, T, t
        q_heat = I * v_c + I * I * R - I * T * mu(soc)  # Eq. (7) heat terms (no fault)
        T += dt * (-hA * (T - T_inf) + q_heat) / mCp  # Eq. (7)
        soc += -dt * theta * I  # Eq. (1)
        v_c = a_rc * v_c + (1.0 - a_rc) * R1 * I  # Eq. (2), exact for constant I
        t += dt

    def rest(duration: float) -> None:
        t_end = t + duration
        while t < t_end - 1e-9:
            record(0.0)
            advance(0.0)

    # CC charge until V_t would exceed V_max or SOC reaches soc_max, then CV
    I_cc = -p.charge_c * one_c
    while soc < p.soc_max and t < max_duration_s:
        I = I_cc
        if p.cv:
            # current that holds V_t = V_max at this step (Eq. (3)), if smaller in magnitude
            I_cv = (ocv(soc) - v_c - cell.V_max_V) / R
            if I_cv > I:
                I = I_cv
                if -I < p.cv_cutoff_c * one_c:
                    break
        I = max(I, -(p.soc_max - soc) / (theta * dt))  # land on soc_max
        record(I)
        advance(I)
    rest(p.rest_after_charge_s)
    # discharge down to soc_min (no voltage cut-off: the window is above V_min here)
    t_dis = t
    while soc > p.soc_min and t < max_duration_s:
        m = _dynamic_multiplier(t - t_dis) / mean_dyn if p.dynamic else 1.0
        I = m * p.discharge_c * one_c
        if I > 0:
            I = min(I, (soc - p.soc_min) / (theta * dt))
        record(I)
        advance(I)
    rest(p.rest_after_discharge_s)
    record(0.0)
    return Cycle(np.array(ts), np.array(socs), np.array(Ts), np.array(Is), np.array(Vs), (soc, v_c, T))


def periodic_cycle(protocol: CyclingProtocol, *, cell: Cell = NOMINAL, q: float = 1.0, r: float = 1.0,
                   dt: float = 10.0, warmup: int = 2, start: tuple[float, float] | None = None) -> Cycle:
    """A cycle in (near) periodic steady state: ``warmup`` cycles first, carrying V_c and T.

    start: (V_c, T) to begin the warm-up from (e.g. the end of a previous cycle).
    """
    v_c, T = start if start is not None else (0.0, protocol.T_ambient_K)
    for _ in range(warmup):
        c = simulate_cycle(protocol, cell=cell, q=q, r=r, dt=dt, v_c0=v_c, T0=T)
        v_c, T = c.end_state[1], c.end_state[2]
    return simulate_cycle(protocol, cell=cell, q=q, r=r, dt=dt, v_c0=v_c, T0=T)
