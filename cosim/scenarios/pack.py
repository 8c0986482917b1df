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
#: what the study records of the closed loop
RECORDED = ("pack.SOC", "pack.V_t", "pack.T", "charger.I_cmd", "charger.phase",
            "charger.mode", "charger.fault_cell", "charger.SOC_hat", "charger.bleed",
            "charger.f_hat")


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
                 G_neighbour: float = G_NEIGHBOUR, charger_kw: dict | None = None,
                 plant_start: dict | None = None, record: tuple[str, ...] | None = RECORDED):
    """The closed loop: pack FMU + :class:`PackCharger`; returns (system, charger, arr).
    ``plant_start``: further start values of the pack FMU (e.g. ``T`` per cell);
    ``record``: the signals recorded (None: every port)."""
    from ..build import build_pack_fmu
    from ..fmu import FmuBlock
    from ..master import System
    from ..pack.charger import PackCharger

    arr = PackArrangement.parse(arrangement)
    sp = spread(arr, seed)
    s = System(1.0)
    plant = FmuBlock("pack", build_pack_fmu(arr.name, "3.0"),
                     start={**sp, "SOC": soc0, "G_neighbour": G_neighbour, **(plant_start or {})},
                     outputs=("V_t", "T", "SOC", "I_cell", "V_pack"))
    kw = {"soc_target": SOC_TARGET, **(charger_kw or {})}
    charger = PackCharger("charger", arr, balance=balance, G_neighbour=G_neighbour, **kw)
    s.add(charger)
    s.add(plant)
    for a, b in (("charger.I_cmd", "pack.I"), ("charger.I_cmd", "charger.I"),
                 ("charger.T_inf_cmd", "pack.T_inf"), ("charger.bleed", "pack.bleed"),
                 ("pack.V_t", "charger.V_t"), ("pack.T", "charger.T"),
                 ("pack.I_cell", "charger.I_cell")):
        s.connect(a, b)
    if record is not None:
        per_cell = {"pack.SOC", "pack.V_t", "pack.T", "charger.SOC_hat", "charger.bleed",
                    "charger.f_hat"}
        s.record([x for name in record for x in (
            [f"{name}[{k}]" for k in range(arr.n_cells)] if name in per_cell else [name])])
    if fault_cell is not None:
        f = np.zeros(arr.n_cells)
        f[fault_cell] = fault_W
        s.at(t_fault_s, "pack.f", f)
    return s, charger, arr


def charge_case(arrangement: str, *, balance: bool, seed: int = 0,
                t_max_s: float = T_MAX_S) -> tuple[dict, dict]:
    """One CC-CV charge from SOC_0; (figures, time series of the cells)."""
    s, charger, arr = build_system(arrangement, seed=seed, balance=balance)
    r = s.run(t_max_s, stop=[("charger.phase", ">=", 2.0)])
    t = np.asarray(r["time"])
    soc, V, T = (np.asarray(r[f"pack.{x}"]) for x in ("SOC", "V_t", "T"))
    Np = arr.n_parallel
    group_soc = soc.reshape(len(t), arr.n_series, Np).mean(axis=2)
    lim = charger.limiters[0]
    out = {
        "arrangement": arr.name, "balance": balance, "seed": seed, "n_cells": arr.n_cells,
        "charge_time_s": float(t[-1]), "done": bool(charger.phase == 2.0),
        "V_t_max_V": float(V.max()), "V_max_V": float(lim.v_limit),
        "V_t_max_over_limit_mV": float((V.max() - lim.v_limit) * 1e3),
        "T_max_K": float(T.max()), "T_limit_K": float(lim.T_max),
        "soc_final_mean": float(soc[-1].mean()),
        "soc_spread_final": float(np.ptp(soc[-1])),
        "group_soc_spread_final": float(np.ptp(group_soc[-1])),
        "soc_spread_within_groups_final": float(np.ptp(soc[-1].reshape(-1, Np), axis=1).max()),
        "soc_hat_error_max_final": float(np.abs(np.asarray(r["charger.SOC_hat"])[-1] - soc[-1]).max()),
        "bleed_duty_mean": float(np.asarray(r["charger.bleed"]).mean()),
        "f_hat_max_W": float(np.asarray(r["charger.f_hat"]).max()),
        "false_alarm": bool(charger.fault_cell >= 0),
    }
    series = {"t": t, "SOC": soc, "V_t": V, "T": T, "I": np.asarray(r["charger.I_cmd"])}
    return out, series


def fault_case(seed: int, fault_cell: int | None, arrangement: str = "1p12s",
               t_end_s: float | None = None) -> dict:
    """A charge with a FAULT_W fault in ``fault_cell`` from T_FAULT_S (None: no fault;
    then the whole charge); where and when the charger located a fault."""
    s, charger, _ = build_system(arrangement, seed=seed, fault_cell=fault_cell)
    if t_end_s is None:
        t_end_s = _FAULT_RUN_S if fault_cell is not None else T_MAX_S
    stop = [("charger.phase", ">=", 2.0)] if fault_cell is None else None
    r = s.run(t_end_s, stop=stop)
    T = np.asarray(r["pack.T"])
    located = charger.fault_cell
    delay = charger.t_located - T_FAULT_S if located >= 0 else float("nan")
    return {"seed": seed, "fault_cell": -1 if fault_cell is None else int(fault_cell),
            "located_cell": int(located), "delay_s": float(delay),
            "correct": bool(fault_cell is not None and located == fault_cell
                            and 0.0 <= delay <= LOCATE_WITHIN_S),
            "false_alarm": bool(located >= 0 and (fault_cell is None or located != fault_cell
                                                  or delay < 0.0)),
            "T_max_K": float(T.max()), "t_end_s": float(np.asarray(r["time"])[-1]),
            "I_final_A": float(np.asarray(r["charger.I_cmd"])[-1]),
            "mode_final": float(np.asarray(r["charger.mode"])[-1])}


def placements(n: int, arrangement: str = "1p12s", seed: int = 2025) -> list[tuple[int, int]]:
    """(spread seed, faulty cell) of ``n`` random placements."""
    rng = np.random.default_rng(seed)
    n_cells = PackArrangement.parse(arrangement).n_cells
    return [(1000 + i, int(rng.integers(n_cells))) for i in range(n)]


def _figure(series: dict, title: str, path: Path) -> None:
    """Pack current and the cell spread: SOC and V_t of each cell about the pack mean
    (the spread is a few per cent of the level), T of each cell."""
    from .. import plots

    fig, axes = plots.panels(4, title=title)
    t = series["t"] / 60.0
    soc, V, T = series["SOC"], series["V_t"], series["T"]
    axes[0].plot(t, series["I"], lw=0.8)
    axes[0].set_ylabel("I pack [A]", fontsize=8)
    axes[1].plot(t, 100.0 * (soc - soc.mean(axis=1, keepdims=True)), lw=0.5)
    axes[1].set_ylabel("SOC - mean [%]", fontsize=8)
    axes[2].plot(t, 1e3 * (V - V.mean(axis=1, keepdims=True)), lw=0.5)
    axes[2].set_ylabel("V_t - mean [mV]", fontsize=8)
    axes[3].plot(t, T - 273.15, lw=0.5)
    axes[3].set_ylabel("T per cell [C]", fontsize=8)
    axes[-1].set_xlabel("t [min]")
    plots.save(fig, path)


def _csv(series: dict, path: Path, every: int = 10) -> None:
    from .report import write_table

    n = series["SOC"].shape[1]
    header = ["t_s", "I_A"] + [f"{x}[{k}]" for x in ("SOC", "V_t", "T") for k in range(n)]
    rows = []
    for i in range(0, len(series["t"]), every):
        rows.append([float(series["t"][i]), float(series["I"][i])]
                    + [float(v) for x in ("SOC", "V_t", "T") for v in series[x][i]])
    write_table(path, header, rows)


def run(out: Path, quick: bool = False) -> dict:
    """The pack study (module docstring) into ``out``."""
    from .report import markdown_table, write_report, write_summary

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    n_place = 4 if quick else N_PLACEMENTS
    charges = {}
    for name in ARRANGEMENTS:
        for balance in (False, True):
            case = f"{name}_{'balanced' if balance else 'unbalanced'}"
            fig, series = charge_case(name, balance=balance)
            charges[case] = fig
            _figure(series, f"{name}, CC-CV 1C {SOC_0} -> {SOC_TARGET}, "
                    f"{'with' if balance else 'without'} balancing", out / f"pack_spread_{case}.png")
            _csv(series, out / f"pack_{case}.csv", every=10 if series["SOC"].shape[1] <= 12 else 60)
            write_summary(out, {"charges": charges})  # keep what is done
    for name in ARRANGEMENTS:
        a, b = charges[f"{name}_unbalanced"], charges[f"{name}_balanced"]
        for key in ("soc_spread_final", "group_soc_spread_final"):
            charges[f"{name}_balanced"][key.replace("_final", "_ratio")] = b[key] / a[key]
    faults = [fault_case(seed, cell) for seed, cell in placements(n_place)]
    clean = [fault_case(2000 + i, None) for i in range(n_place)]
    # Mode 2 at pack level: one fault run continued until the charger has made the pack safe
    seed, cell = placements(1)[0]
    mode2 = fault_case(seed, cell, t_end_s=T_FAULT_S + 3600.0)
    summary = {
        "charges": charges,
        "fault_location": {
            "fault_W": FAULT_W, "t_fault_s": T_FAULT_S, "within_s": LOCATE_WITHIN_S,
            "n_placements": len(faults), "n_located": sum(f["correct"] for f in faults),
            "delay_max_s": max(f["delay_s"] for f in faults),
            "delay_mean_s": float(np.mean([f["delay_s"] for f in faults])),
            "n_no_fault_packs": len(clean),
            "n_false_alarms": sum(f["false_alarm"] for f in faults + clean),
            "runs": faults, "no_fault_runs": clean},
        "mode2": mode2,
        "G_neighbour_W_per_K": G_NEIGHBOUR, "quick": quick,
        "wall_s": time.perf_counter() - t0,
    }
    write_summary(out, summary)
    rows = [[c["arrangement"], "yes" if c["balance"] else "no", c["charge_time_s"],
             c["V_t_max_over_limit_mV"], c["T_max_K"] - 273.15, c["soc_final_mean"],
             c["soc_spread_final"], c["group_soc_spread_final"]] for c in charges.values()]
    fl = summary["fault_location"]
    text_charge = markdown_table(
        ["pack", "balancing", "charge time [s]", "max V_t - V_max [mV]", "max T [C]",
         "final mean SOC", "final SOC spread (cells)", "final SOC spread (groups)"], rows,
        [None, None, ".0f", ".1f", ".2f", ".4f", ".4f", ".4f"])
    figs = "\n".join(f"![{c}](pack_spread_{c}.png)" for c in charges)
    ratios = ", ".join(f"{n}: {charges[n + '_balanced']['soc_spread_ratio']:.3f} (cells), "
                       f"{charges[n + '_balanced']['group_soc_spread_ratio']:.3f} (groups)"
                       for n in ARRANGEMENTS)
    write_report(out, "Packs: pack CC-CV charging, balancing and fault location", [
        ("Charges", f"Cells spread: capacity normal sigma {CAPACITY_SIGMA:.0%} clipped to "
         f"+-{CAPACITY_CLIP:.0%}, R0 normal sigma {R0_SIGMA:.1%} clipped to +-{R0_CLIP:.0%} "
         f"(seed 0); neighbour conductance {G_NEIGHBOUR} W/K; 1C per cell, SOC {SOC_0} -> mean "
         f"SOC estimate {SOC_TARGET}.\n\n{text_charge}\n\nSpread with / without balancing: "
         f"{ratios}. The cells of a parallel group share their terminals: balancing acts on "
         f"the groups (series positions) only; the spread within a group is the parallel "
         f"cells' own (their OCV is nearly flat, so equal voltage leaves SOC differences).\n\n"
         f"{figs}"),
        ("Fault location", f"{FAULT_W} W in one random cell of a 1p12s pack at t = "
         f"{T_FAULT_S:.0f} s: located in the right cell within {LOCATE_WITHIN_S:.0f} s in "
         f"{fl['n_located']} of {fl['n_placements']} placements (delay mean "
         f"{fl['delay_mean_s']:.0f} s, max {fl['delay_max_s']:.0f} s); false alarms: "
         f"{fl['n_false_alarms']} (also over {fl['n_no_fault_packs']} full charges of "
         f"packs without a fault)."),
        ("Mode 2 at pack level", f"Fault in cell {mode2['fault_cell']} located as cell "
         f"{mode2['located_cell']} after {mode2['delay_s']:.0f} s; hottest cell "
         f"{mode2['T_max_K'] - 273.15:.1f} C over the hour after the fault; final pack "
         f"current {mode2['I_final_A']:.3f} A in mode {mode2['mode_final']:.0f}."),
    ])
    return summary
