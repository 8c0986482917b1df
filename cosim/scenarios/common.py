"""Building blocks of the studies: the plant FMU block and the closed charging loop.

Every study co-simulates the plant FMU (``fmus/Battery.fmu``) with Python blocks through
:class:`cosim.master.System`; the controllers see only what a charger measures
(I, V_t, T) and are designed from :mod:`cosim.cell` plus identified aging coefficients.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..build import ensure_fmus
from ..cell import NOMINAL
from ..fmu import FmuBlock
from ..master import System

PLANT_SIGNALS = ("SOC", "V_t", "T", "I", "T_inf", "f", "V_c", "theta", "R", "capacity_Ah",
                 "Q_irreversible", "Q_reversible", "Q_fault", "Q_cooling")


def plant_fmu_path(fmi_version: str = "2.0") -> Path:
    return ensure_fmus()[fmi_version]


def plant_block(soc0: float, *, T0: float | None = None, theta: float | None = None,
                R: float | None = None, external_aging: bool = False, fmu: Path | None = None,
                name: str = "plant", extra_start: dict | None = None) -> FmuBlock:
    """The plant FMU block, started at SOC ``soc0`` [1] and temperature ``T0`` [K]
    (default ambient), with theta [1/C] and R [Ohm] (default nominal)."""
    start = {"SOC": soc0, "T": NOMINAL.T_ambient_K if T0 is None else T0,
             "theta": NOMINAL.theta0 if theta is None else theta,
             "R": NOMINAL.R0_ohm if R is None else R}
    if external_aging:
        start.update(use_external_aging=True, theta_ext=start["theta"], R_ext=start["R"])
    start.update(extra_start or {})
    outputs = ("V_t", "T", "SOC", "V_c", "theta", "R", "capacity_Ah", "Q_irreversible",
               "Q_reversible", "Q_fault", "Q_cooling")
    return FmuBlock(name, fmu or plant_fmu_path(), start=start, outputs=outputs)


def connect_charger(system: System, charger: str, plant: str = "plant") -> None:
    """Wire a charger block (inputs I, V_t, T; outputs I_cmd, T_inf_cmd) to the plant.

    The charger's ``I`` is the current its V_t was measured with, i.e. its own command
    of the previous tick (the master cuts that self-loop with a one-tick delay)."""
    system.connect(f"{plant}.V_t", f"{charger}.V_t")
    system.connect(f"{plant}.T", f"{charger}.T")
    system.connect(f"{charger}.I_cmd", f"{charger}.I")
    system.connect(f"{charger}.I_cmd", f"{plant}.I")
    system.connect(f"{charger}.T_inf_cmd", f"{plant}.T_inf")


@dataclass
class ChargeRun:
    """One charge: time [s], current [A], terminal voltage [V], SOC, T [K]."""

    name: str
    t: np.ndarray
    I: np.ndarray
    V_t: np.ndarray
    soc: np.ndarray
    T: np.ndarray

    def time_between(self, soc_lo: float, soc_hi: float) -> float:
        return charge_time(self.t, self.soc, soc_lo, soc_hi)


def charge_time(t: np.ndarray, soc: np.ndarray, soc_lo: float, soc_hi: float) -> float:
    """Charge time [s] from SOC soc_lo to soc_hi (linear interpolation in SOC); NaN if
    the charge does not span both."""
    s = np.maximum.accumulate(soc)  # SOC rises monotonically while charging
    if s[-1] < soc_hi or s[0] > soc_lo:
        return float("nan")
    return float(np.interp(soc_hi, s, t) - np.interp(soc_lo, s, t))
