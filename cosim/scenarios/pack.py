"""``cosim run pack``: packs charged by the pack charger (:mod:`cosim.pack.charger`).

Cases (the pack plant FMU, models/pack, FMI 3 arrays, Co-Simulation, 1 s steps):

* 1p12s and 4p24s packs with a seeded spread of the cells (capacity: normal, sigma 1 %,
  clipped to +-2 %; R0: normal, sigma 2.5 %, clipped to +-5 %), all cells at SOC 0.2 and
  25 C, neighbouring cells coupled by ``G_NEIGHBOUR``, CC-CV charged at 1C per cell to a
  mean SOC estimate of 0.95, with and without balancing: the cell spread (SOC, V_t, T per
  cell over time), the largest measured V_t and T against the limits, the final SOC
  spread;
* fault location: a 5 W fault switched on at ``T_FAULT_S`` in a random cell of a 1p12s
  pack during the charge, ``N_PLACEMENTS`` placements (seeded), and as many packs without
  a fault (other spreads): the cell located, the time to locate it, false alarms.

Writes ``summary.json``, ``report.md``, figures ``pack_spread_<case>.png`` and the per-cell
time series ``pack_<case>.csv`` into ``out``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..pack import PackArrangement

ARRANGEMENTS = ("1p12s", "4p24s")
SOC_0 = 0.2
SOC_TARGET = 0.95
CAPACITY_SIGMA, CAPACITY_CLIP = 0.01, 0.02
R0_SIGMA, R0_CLIP = 0.025, 0.05
#: conductance between neighbouring cells [W/K]: a cell holder / busbar path of about
#: the cell's own cooling conductance (hA = 0.088 W/K); known to the charger
G_NEIGHBOUR = 0.05
FAULT_W = 5.0
T_FAULT_S = 600.0
#: a located fault counts within this time of its onset [s] (issue 25)
LOCATE_WITHIN_S = 60.0
N_PLACEMENTS = 20
T_MAX_S = 3.0 * 3600.0
_FAULT_RUN_S = T_FAULT_S + 120.0


def spread(arr: PackArrangement, seed: int) -> dict[str, np.ndarray]:
    """Capacity and R0 scales of the cells: normal distributions clipped at their ranges."""
    rng = np.random.default_rng(seed)
    n = arr.n_cells
    cap = 1.0 + np.clip(rng.normal(0.0, CAPACITY_SIGMA, n), -CAPACITY_CLIP, CAPACITY_CLIP)
    r0 = 1.0 + np.clip(rng.normal(0.0, R0_SIGMA, n), -R0_CLIP, R0_CLIP)
    return {"capacity_scale": cap, "R0_scale": r0}


def build_system(arrangement: str, *, seed: int = 0, balance: bool = True,
                 fault_cell: int | None = None, fault_W: float = FAULT_W,
                 t_fault_s: float = T_FAULT_S, soc0: float = SOC_0,
                 G_neighbour: float = G_NEIGHBOUR, charger_kw: dict | None = None):
    """The closed loop: pack FMU + :class:`PackCharger`; returns (system, charger, arr)."""
    from ..build import build_pack_fmu
    from ..fmu import FmuBlock
    from ..master import System
    from ..pack.charger import PackCharger

    arr = PackArrangement.parse(arrangement)
    sp = spread(arr, seed)
    s = System(1.0)
    plant = FmuBlock("pack", build_pack_fmu(arr.name, "3.0"),
                     start={**sp, "SOC": soc0, "G_neighbour": G_neighbour})
    charger = PackCharger("charger", arr, balance=balance, G_neighbour=G_neighbour,
                          soc_target=SOC_TARGET, **(charger_kw or {}))
    s.add(charger)
    s.add(plant)
    for a, b in (("charger.I_cmd", "pack.I"), ("charger.I_cmd", "charger.I"),
                 ("charger.T_inf_cmd", "pack.T_inf"), ("charger.bleed", "pack.bleed"),
                 ("pack.V_t", "charger.V_t"), ("pack.T", "charger.T"),
                 ("pack.I_cell", "charger.I_cell")):
        s.connect(a, b)
    if fault_cell is not None:
        f = np.zeros(arr.n_cells)
        f[fault_cell] = fault_W
        s.at(t_fault_s, "pack.f", f)
    return s, charger, arr
