"""Continuous cycling of the year study: charge with a charger's command, then a
drive-cycle-like discharge back to the start SOC.

The discharge profile (our stand-in for the paper's Fig. 4): a 300 s pattern of
current levels, multiples of 1C = 1.089 A, repeated until SOC 0.6:
1.6C for 90 s, 0.6C for 100 s, 2.0C for 50 s, -0.3C (regenerative braking, a charge
pulse) for 20 s, 0.15C for 40 s; the time-weighted mean is 1.01C. It is the dynamic
profile of :mod:`cosim.aging.profiles` (the identification data use the same one).
"""
from __future__ import annotations

from ..aging.profiles import DYNAMIC_PATTERN
from ..cell import NOMINAL
from ..cycler import Cycler as _Cycler
from ..cycler import Phase

PHASE_CHARGE, PHASE_DISCHARGE, PHASE_DONE = 0.0, 1.0, 2.0


def drive_current(tau_s: float, one_C_A: float) -> float:
    """Discharge current [A] (> 0 discharge) at time ``tau_s`` into the discharge, for a
    cell whose 1C current is ``one_C_A``."""
    period = sum(d for _, d in DYNAMIC_PATTERN)
    k = tau_s % period
    for multiple, duration in DYNAMIC_PATTERN:
        if k < duration:
            return multiple * one_C_A
        k -= duration
    return DYNAMIC_PATTERN[-1][0] * one_C_A


class Cycler(_Cycler):
    """Test-bench cycler: applies the charger's command until the charge ends, then the
    drive-cycle discharge until SOC <= ``soc_min``; then ``phase`` = 2 (stop the run).

    Inputs: ``I_cmd`` [A] (charger command), ``SOC`` [1] (the bench's own SOC
    measurement: the plant's SOC). Outputs: ``I`` [A] applied to the cell (> 0
    discharge), ``phase`` (0 charge, 1 discharge, 2 done).

    The charge ends when SOC >= ``soc_r`` or the charger has gone idle (command 0 after
    ``min_charge_s``). The project's one cycler (:class:`cosim.cycler.Cycler`) with a
    "follow" and a "profile" phase and the bench's ports; no voltage window (the
    charger's command is already limited).
    """

    inputs = ("I_cmd", "SOC")
    outputs = ("I", "phase")
    units = {"I_cmd": "A", "SOC": "1", "I": "A", "phase": "1"}
    feedthrough = True

    def __init__(self, name: str = "cycler", soc_r: float = 0.98, soc_min: float = 0.6,
                 one_C_A: float = NOMINAL.one_C_A, min_charge_s: float = 30.0,
                 period: float | None = None):
        self.soc_r, self.soc_min = soc_r, soc_min
        self.one_C_A = one_C_A
        self.min_charge_s = min_charge_s
        phases = [Phase("charge", "follow", soc_stop=soc_r, min_s=min_charge_s),
                  Phase("discharge", "profile", current=lambda tau: drive_current(tau, one_C_A),
                        soc_stop=soc_min)]
        super().__init__(name, phases, NOMINAL.T_ambient_K, period=period)
        self.initial_outputs = (0.0, PHASE_CHARGE)

    @property
    def phase(self) -> float:
        k = getattr(self, "k", 0)
        return PHASE_DONE if k >= len(self.phases) else float(k)

    @property
    def t_charge_end(self) -> float | None:
        return self.ctx.get("charge.t_end")

    def start(self, t0, u):
        super().start(t0, (0.0, NOMINAL.T_ambient_K, u[0], u[1]))
        return self.initial_outputs

    def step(self, t, dt, u):
        k0 = self.k
        out = super().step(t, dt, (0.0, NOMINAL.T_ambient_K, u[0], u[1]))
        if k0 == 0 and self.k > 0:
            self.ctx["charge.t_end"] = t
        return (out[0], self.phase)
