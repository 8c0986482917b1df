"""``cosim run pack``: packs charged by the pack charger (:mod:`cosim.pack.charger`).

Cases (the pack plant FMU, models/pack, FMI 3 arrays, Co-Simulation, 1 s steps; the
charger measures every cell's V_t and T through white sensor noise of 1 mV and 0.1 K):

* 1p12s and 4p24s packs with a seeded spread of the cells (capacity: normal, sigma 1 %,
  clipped to +-2 %; R0: normal, sigma 2.5 %, clipped to +-5 %), all cells at SOC 0.2 and
  25 C, neighbouring cells coupled by ``G_NEIGHBOUR``, CC-CV charged at 1C per cell to a
  mean SOC estimate of 0.95 with and without balancing, and to 0.99 (a CV phase on the
  highest cell) with balancing: the cell spread (SOC, V_t, T per cell over time), the
  largest V_t and T against the limits, the final SOC spread;
* fault location, in both packs: a 5 W fault switched on in a random cell at a random
  time of the charge, ``N_PLACEMENTS`` placements (seeded), and as many full charges of
  packs without a fault (other spreads and noise): the cell located, the time to locate
  it, false alarms;
* Mode 2 at pack level: one 4p24s fault run continued for an hour.

Writes ``summary.json``, ``report.md``, figures ``pack_spread_<case>.png`` and the per-cell
time series ``pack_<case>.csv`` into ``out``.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..blocks import Block
from ..pack import PackArrangement
from .faults import SIGMA_T_K, SIGMA_V_V

ARRANGEMENTS = ("1p12s", "4p24s")
SOC_0 = 0.2
SOC_TARGET = 0.95
#: the charge to full (CV phase on the highest cell)
SOC_FULL = 0.99
CAPACITY_SIGMA, CAPACITY_CLIP = 0.01, 0.02
R0_SIGMA, R0_CLIP = 0.025, 0.05
#: conductance between neighbouring cells [W/K]: a cell holder / busbar path of about
#: the cell's own cooling conductance (hA = 0.088 W/K); known to the charger
G_NEIGHBOUR = 0.05
FAULT_W = 5.0
T_FAULT_S = 600.0  # default onset of build_system's fault [s]
#: a located fault counts within this time of its onset [s] (issue 25)
LOCATE_WITHIN_S = 60.0
N_PLACEMENTS = 20
T_MAX_S = 3.0 * 3600.0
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


class PackSensors(Block):
    """The cell voltages and temperatures as the charger measures them: the plant's plus
    white Gaussian noise (the project's sensors, 1 mV and 0.1 K; seeded). One voltage
    sensor per parallel group (its cells share their terminals: a BMS measures the group
    voltage once, so its cells see the same noise), one temperature sensor per cell.

    Inputs ``V_t`` [V], ``T`` [K] (per cell, true); outputs ``V_t_meas``, ``T_meas``."""

    inputs = ("V_t", "T")
    outputs = ("V_t_meas", "T_meas")
    feedthrough = True

    def __init__(self, name: str, arrangement, sigma_V: float = SIGMA_V_V,
                 sigma_T: float = SIGMA_T_K, seed: int = 0, period: float | None = None):
        super().__init__(name, period)
        if not (sigma_V >= 0.0 and sigma_T >= 0.0):
            raise ValueError(f"{name}: noise standard deviations must be >= 0")
        arr = PackArrangement.parse(arrangement)
        n = arr.n_cells
        self.n, self.n_groups, self.n_parallel = n, arr.n_series, arr.n_parallel
        self.sigma_V, self.sigma_T = float(sigma_V), float(sigma_T)
        self.seed = seed
        self.port_sizes = dict.fromkeys(self.inputs + self.outputs, n)
        self.port_shapes = dict.fromkeys(self.inputs + self.outputs, (n,))
        self.units = {"V_t": "V", "T": "K", "V_t_meas": "V", "T_meas": "K"}
        self._rng = np.random.default_rng(seed)

    def start(self, t0, u):
        self._rng = np.random.default_rng(self.seed)
        return list(u)

    def step(self, t, dt, u):
        z = self._rng.standard_normal(self.n_groups + self.n)
        noise = np.concatenate([self.sigma_V * np.repeat(z[:self.n_groups], self.n_parallel),
                                self.sigma_T * z[self.n_groups:]])
        return (np.asarray(u) + noise).tolist()


def build_system(arrangement: str, *, seed: int = 0, balance: bool = True,
                 fault_cell: int | None = None, fault_W: float = FAULT_W,
                 t_fault_s: float = T_FAULT_S, soc0: float = SOC_0,
                 G_neighbour: float = G_NEIGHBOUR, charger_kw: dict | None = None,
                 plant_start: dict | None = None, record: tuple[str, ...] | None = RECORDED,
                 noise: bool = True):
    """The closed loop: pack FMU + :class:`PackCharger`; returns (system, charger, arr).
    ``plant_start``: further start values of the pack FMU (e.g. ``T`` per cell);
    ``record``: the signals recorded (None: every port); ``noise``: the charger measures
    V_t and T through :class:`PackSensors` (seeded from ``seed``), else exactly."""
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
    if noise:
        s.add(PackSensors("sensors", arr, seed=seed + 7919))
        measured = (("pack.V_t", "sensors.V_t"), ("pack.T", "sensors.T"),
                    ("sensors.V_t_meas", "charger.V_t"), ("sensors.T_meas", "charger.T"))
    else:
        measured = (("pack.V_t", "charger.V_t"), ("pack.T", "charger.T"))
    for a, b in (("charger.I_cmd", "pack.I"), ("charger.I_cmd", "charger.I"),
                 ("charger.T_inf_cmd", "pack.T_inf"), ("charger.bleed", "pack.bleed"),
                 ("pack.I_cell", "charger.I_cell"), *measured):
        s.connect(a, b)
    if record is not None:
        per_cell = {"pack.SOC", "pack.V_t", "pack.T", "charger.SOC_hat", "charger.bleed",
                    "charger.f_hat", "sensors.V_t_meas"}
        if noise:
            record = (*record, "sensors.V_t_meas")
        s.record([x for name in record for x in (
            [f"{name}[{k}]" for k in range(arr.n_cells)] if name in per_cell else [name])])
    if fault_cell is not None:
        f = np.zeros(arr.n_cells)
        f[fault_cell] = fault_W
        s.at(t_fault_s, "pack.f", f)
    return s, charger, arr


def charge_case(arrangement: str, *, balance: bool, seed: int = 0,
                soc_target: float = SOC_TARGET, t_max_s: float = T_MAX_S) -> tuple[dict, dict]:
    """One CC-CV charge from SOC_0 to ``soc_target``; (figures, time series of the cells)."""
    s, charger, arr = build_system(arrangement, seed=seed, balance=balance,
                                   charger_kw={"soc_target": soc_target})
    r = s.run(t_max_s, stop=[("charger.phase", ">=", 2.0)])
    t = np.asarray(r["time"])
    soc, V, T = (np.asarray(r[f"pack.{x}"]) for x in ("SOC", "V_t", "T"))
    V_meas = np.asarray(r["sensors.V_t_meas"])
    soc_hat = np.asarray(r["charger.SOC_hat"])
    phase = np.asarray(r["charger.phase"])
    Np = arr.n_parallel
    group_soc = soc.reshape(len(t), arr.n_series, Np).mean(axis=2)
    lim = charger.limiters[0]
    out = {
        "arrangement": arr.name, "balance": balance, "seed": seed, "n_cells": arr.n_cells,
        "soc_target": soc_target,
        "charge_time_s": float(t[-1]), "done": bool(charger.phase == 2.0),
        "cv_phase_s": float((phase == 1.0).sum()),
        "V_t_max_V": float(V.max()), "V_max_V": float(lim.v_limit),
        "V_t_max_over_limit_mV": float((V.max() - lim.v_limit) * 1e3),
        "V_t_meas_max_over_limit_mV": float((V_meas.max() - lim.v_limit) * 1e3),
        "T_max_K": float(T.max()), "T_limit_K": float(lim.T_max),
        "soc_final_mean": float(soc[-1].mean()),
        "soc_spread_final": float(np.ptp(soc[-1])),
        "group_soc_spread_final": float(np.ptp(group_soc[-1])),
        "soc_spread_within_groups_final": float(np.ptp(soc[-1].reshape(-1, Np), axis=1).max()),
        "soc_hat_error_max_final": float(np.abs(soc_hat[-1] - soc[-1]).max()),
        # range over the groups of the group-mean SOC estimate error, mean over the charge
        "group_soc_hat_error_spread": float(np.ptp(
            soc_hat.reshape(len(t), arr.n_series, Np).mean(axis=2) - group_soc, axis=1).mean()),
        "bleed_duty_mean": float(np.asarray(r["charger.bleed"]).mean()),
        "f_hat_max_W": float(np.asarray(r["charger.f_hat"]).max()),
        "false_alarm": bool(charger.fault_cell >= 0),
    }
    series = {"t": t, "SOC": soc, "V_t": V, "T": T, "I": np.asarray(r["charger.I_cmd"])}
    return out, series


def fault_case(seed: int, fault_cell: int | None, arrangement: str = "1p12s",
               t_fault_s: float = T_FAULT_S, t_end_s: float | None = None) -> dict:
    """A charge with a FAULT_W fault in ``fault_cell`` from ``t_fault_s`` (None: no
    fault; then the whole charge); where and when the charger located a fault."""
    s, charger, _ = build_system(arrangement, seed=seed, fault_cell=fault_cell,
                                 t_fault_s=t_fault_s)
    if t_end_s is None:
        t_end_s = t_fault_s + 2.0 * LOCATE_WITHIN_S if fault_cell is not None else T_MAX_S
    stop = [("charger.phase", ">=", 2.0)] if fault_cell is None else None
    r = s.run(t_end_s, stop=stop)
    T = np.asarray(r["pack.T"])
    located = charger.fault_cell
    delay = charger.t_located - t_fault_s if located >= 0 else float("nan")
    return {"arrangement": arrangement, "seed": seed,
            "fault_cell": -1 if fault_cell is None else int(fault_cell),
            "t_fault_s": float(t_fault_s) if fault_cell is not None else None,
            "located_cell": int(located), "delay_s": float(delay),
            "correct": bool(fault_cell is not None and located == fault_cell
                            and 0.0 <= delay <= LOCATE_WITHIN_S),
            "false_alarm": bool(located >= 0 and (fault_cell is None or located != fault_cell
                                                  or delay < 0.0)),
            "T_max_K": float(T.max()),
            "T_max_faulty_K": float(T[:, fault_cell].max()) if fault_cell is not None else None,
            "t_end_s": float(np.asarray(r["time"])[-1]),
            "I_final_A": float(np.asarray(r["charger.I_cmd"])[-1]),
            "mode_final": float(np.asarray(r["charger.mode"])[-1])}


def placements(n: int, arrangement: str = "1p12s",
               seed: int = 2025) -> list[tuple[int, int, float]]:
    """(spread and noise seed, faulty cell, fault onset [s]) of ``n`` random placements:
    any cell, an onset anywhere in the first 30 minutes of the charge after the
    estimators' first 5 minutes."""
    rng = np.random.default_rng([seed, PackArrangement.parse(arrangement).n_cells])
    n_cells = PackArrangement.parse(arrangement).n_cells
    return [(1000 + i, int(rng.integers(n_cells)), float(rng.integers(300, 2100)))
            for i in range(n)]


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
    cases = [(name, balance, SOC_TARGET, "balanced" if balance else "unbalanced")
             for name in ARRANGEMENTS for balance in (False, True)]
    cases += [(name, balance, SOC_FULL, "full" if balance else "full_unbalanced")
              for name in ARRANGEMENTS for balance in (False, True)]
    for name, balance, target, tag in cases:
        case = f"{name}_{tag}"
        fig, series = charge_case(name, balance=balance, soc_target=target)
        charges[case] = fig
        _figure(series, f"{name}, CC-CV 1C {SOC_0} -> {target}, "
                f"{'with' if balance else 'without'} balancing", out / f"pack_spread_{case}.png")
        _csv(series, out / f"pack_{case}.csv", every=10 if series["SOC"].shape[1] <= 12 else 60)
        write_summary(out, {"charges": charges})  # keep what is done
    for name in ARRANGEMENTS:
        for off, on in (("unbalanced", "balanced"), ("full_unbalanced", "full")):
            a, b = charges[f"{name}_{off}"], charges[f"{name}_{on}"]
            for key in ("soc_spread_final", "group_soc_spread_final"):
                b[key.replace("_final", "_ratio")] = b[key] / a[key]
    location = {}
    for name in ARRANGEMENTS:
        faults = [fault_case(seed, cell, name, t_fault_s=t_f)
                  for seed, cell, t_f in placements(n_place, name)]
        clean = [fault_case(2000 + i, None, name) for i in range(n_place)]
        location[name] = {
            "n_placements": len(faults), "n_located": sum(f["correct"] for f in faults),
            "delay_max_s": max(f["delay_s"] for f in faults),
            "delay_mean_s": float(np.mean([f["delay_s"] for f in faults])),
            "n_no_fault_packs": len(clean),
            "n_false_alarms": sum(f["false_alarm"] for f in faults + clean),
            "runs": faults, "no_fault_runs": clean}
        write_summary(out, {"charges": charges, "fault_location": location})
    # Mode 2 at pack level: a fault run continued for an hour after the fault
    seed, cell, t_f = placements(1, "4p24s")[0]
    mode2 = fault_case(seed, cell, "4p24s", t_fault_s=t_f, t_end_s=t_f + 3600.0)
    summary = {
        "charges": charges,
        "fault_location": {"fault_W": FAULT_W, "within_s": LOCATE_WITHIN_S, **location},
        "mode2": mode2,
        "sensor_noise": {"sigma_V_V": SIGMA_V_V, "sigma_T_K": SIGMA_T_K},
        "G_neighbour_W_per_K": G_NEIGHBOUR, "quick": quick,
        "wall_s": time.perf_counter() - t0,
    }
    write_summary(out, summary)
    rows = [[c["arrangement"], "yes" if c["balance"] else "no", c["soc_target"],
             c["charge_time_s"], c["cv_phase_s"], c["V_t_max_over_limit_mV"],
             c["V_t_meas_max_over_limit_mV"], c["T_max_K"] - 273.15, c["soc_final_mean"],
             c["soc_spread_final"], c["group_soc_spread_final"]] for c in charges.values()]
    est_err = 100.0 * charges["4p24s_balanced"]["group_soc_hat_error_spread"]
    text_charge = markdown_table(
        ["pack", "balancing", "target", "charge time [s]", "CV phase [s]",
         "max V_t - V_max [mV]", "measured [mV]", "max T [C]", "final mean SOC",
         "final SOC spread (cells)", "(groups)"], rows,
        [None, None, ".2f", ".0f", ".0f", ".2f", ".2f", ".2f", ".4f", ".4f", ".4f"])
    figs = "\n".join(f"![{c}](pack_spread_{c}.png)" for c in charges)
    ratios = "; ".join(f"{n} to {target}: {charges[n + tag]['soc_spread_ratio']:.3f} (cells), "
                       f"{charges[n + tag]['group_soc_spread_ratio']:.3f} (groups)"
                       for tag, target in (("_balanced", SOC_TARGET), ("_full", SOC_FULL))
                       for n in ARRANGEMENTS)
    loc_rows = [[n, location[n]["n_located"], location[n]["n_placements"],
                 location[n]["delay_mean_s"], location[n]["delay_max_s"],
                 location[n]["n_no_fault_packs"], location[n]["n_false_alarms"]]
                for n in ARRANGEMENTS]
    text_loc = markdown_table(["pack", "located in the right cell", "of placements",
                               "mean delay [s]", "max delay [s]", "no-fault packs",
                               "false alarms"], loc_rows,
                              [None, None, None, ".1f", ".0f", None, None])
    write_report(out, "Packs: pack CC-CV charging, balancing and fault location", [
        ("Charges", (
            f"Cells spread: capacity normal sigma {CAPACITY_SIGMA:.0%} clipped to "
            f"+-{CAPACITY_CLIP:.0%}, R0 normal sigma {R0_SIGMA:.1%} clipped to "
            f"+-{R0_CLIP:.0%} (seed 0); neighbour conductance {G_NEIGHBOUR} W/K; sensors "
            f"{SIGMA_V_V * 1e3:.0f} mV and {SIGMA_T_K} K (white, per cell); 1C per cell from "
            f"SOC {SOC_0} to a mean SOC estimate of the target. Max V_t: the cells' true "
            f"terminal voltage, and as measured (with the sensor noise).\n\n{text_charge}\n\n"
            f"Final SOC spread with / without balancing: {ratios}. The cells of a parallel "
            f"group share their terminals: balancing acts on the groups (series positions) "
            f"only; the spread within a group is the parallel cells' own (their OCV is "
            f"nearly flat, so one group voltage leaves SOC differences). Balancing follows "
            f"the SOC estimates, whose errors between groups (about {est_err:.2f} % of SOC "
            f"over the 0.2 -> 0.95 charge of the 4p24s pack: on the flat LFP plateau the "
            f"1 mV noise of each group's voltage sensor moves the estimates by as much as "
            f"the spread) bound what it achieves there; near the top of the charge (CV "
            f"phase, steep OCV) the estimates converge and balancing works on the true "
            f"spread.\n\n{figs}")),
        ("Fault location", (
            f"{FAULT_W} W in one random cell at a random time (5 to 35 min into the "
            f"charge); located means the first cell whose f_hat exceeds f_th = 2 W is the "
            f"faulty one, within {LOCATE_WITHIN_S:.0f} s of the onset. No-fault packs: "
            f"full charges, other spreads and noise.\n\n{text_loc}")),
        ("Mode 2 at pack level", (
            f"4p24s, fault in cell {mode2['fault_cell']} at t = {mode2['t_fault_s']:.0f} s, "
            f"located as cell {mode2['located_cell']} after {mode2['delay_s']:.0f} s. "
            f"Algorithm 1 on that cell (f_hat > f_lim = 4 W: discharge at 1C of the cell, "
            f"coolant law (B.8)-(B.9)) within every cell's V_min bound: hottest cell "
            f"{mode2['T_max_faulty_K'] - 273.15:.1f} C over the hour after the fault; final "
            f"pack current {mode2['I_final_A']:.3f} A in mode {mode2['mode_final']:.0f}.")),
    ])
    return summary
