"""`cosim run year`: one year of continuous cycling, CC-CV at 0.5C / 1C / 2C versus the
health-adaptive LQ charger (paper Sec. 4.2, Figs. 5 and 7).

Cycle: charge from SOC 0.6 to SOC_r = 0.98 (the charger under test), then the
drive-cycle-like discharge of :mod:`cosim.scenarios.cycling` back to 0.6, at once
again (continuous cycling). Coolant = ambient = ``AMBIENT_K`` (35 C): aging is
accelerated against 25 C (blast-lite's calendar and cycling rates rise with T), as in
the paper's accelerated one-year study; 35 C keeps the 2C charge below the chargers'
45 C derating.

Multiple time scales. A cycle lasts 40-75 min, i.e. 7000-13000 cycles a year. Every
``rep_days`` days (default 7) one *representative* cycle is co-simulated in full at 1 s
steps: plant FMU (external aging: theta = 1/(q Q0), R = r R0 from the truth) + the
ChargeController stack + the cycler. The "true" aging (blast-lite, :class:`TrueAging`)
is updated with that cycle's SOC and temperature history and carried over the cycles
until the next representative one (``TrueAging.repeat``). The plant's V_c and T at the
end of a cycle start the next one. The ``year-check`` study compares this with a run
that co-simulates every cycle over one month.

Health adaptation (the optimal protocol): the BMS memory of theta and R is the state
estimator's estimate at the end of the last cycle; once a month it re-seeds the
estimator and thus the gain schedule (K1, K2 sliced at the estimated theta). The
charger's linear aging model is :data:`cosim.aging.coefficients.IDENTIFIED`, never the
truth.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from .. import plots
from ..aging.coefficients import IDENTIFIED
from ..aging.truth import TrueAging
from ..cell import NOMINAL
from ..control import ChargeController, GainTable, LQDesign
from ..control.cellmodel import CellModel
from ..master import System
from .common import charge_time, plant_block
from .cycling import Cycler
from .report import PAPER, markdown_table, write_report, write_summary, write_table

AMBIENT_K = 308.15
SOC_0, SOC_R = 0.6, 0.98
DOD = SOC_R - SOC_0
DAY_S = 86400.0
YEAR_DAYS = 365.0
PROTOCOLS = {"cccv_0.5C": dict(mode1="cccv", c_rate=0.5), "cccv_1C": dict(mode1="cccv", c_rate=1.0),
             "cccv_2C": dict(mode1="cccv", c_rate=2.0), "optimal": dict(mode1="lq")}

_TABLES: dict = {}


def controller_model() -> CellModel:
    """The charger's model: nominal cell, coolant at the study's ambient."""
    return CellModel(dataclasses.replace(NOMINAL, T_ambient_K=AMBIENT_K))


def _gain_table(model: CellModel) -> GainTable:
    # one table per process, shared by all cycles (building one takes about 1 s)
    if "lq" not in _TABLES:
        _TABLES["lq"] = GainTable(LQDesign(model, IDENTIFIED))
    return _TABLES["lq"]


@dataclasses.dataclass
class CycleResult:
    t: np.ndarray        # s from the start of the cycle
    soc: np.ndarray
    T: np.ndarray        # K
    I: np.ndarray        # A
    V_t: np.ndarray
    charge_s: float      # duration of the charge phase
    duration_s: float
    end_state: dict      # plant V_c, T at the end
    estimates: tuple     # estimator (SOC, V_c, theta, R) at the end
    false_alarm: bool    # Mode 2 entered during the charge (no fault is injected)


def simulate_cycle(protocol: str, truth: TrueAging, start: dict, health: tuple[float, float],
                   soc_hat0: float, model: CellModel) -> CycleResult:
    """Co-simulate one charge + discharge cycle of ``protocol`` on the plant FMU."""
    theta_bms, R_bms = health
    system = System(1.0)
    system.add(plant_block(SOC_0, T0=start["T"], theta=truth.theta, R=truth.R, external_aging=True,
                           extra_start={"V_c": start["V_c"], "T_inf": AMBIENT_K}))
    kw = dict(PROTOCOLS[protocol])
    table = _gain_table(model) if kw["mode1"] == "lq" else None
    charger = system.add(ChargeController(
        "charger", model=model, soc_r=SOC_R, dod=DOD, aging=IDENTIFIED, table=table,
        estimator=dict(soc0=soc_hat0, theta0=theta_bms, R0=R_bms, v_c0=start["V_c"]),
        lq=dict(theta_reslice=1e9) if kw["mode1"] == "lq" else None,  # re-scheduled monthly only
        **kw))
    system.add(Cycler("cycler", soc_r=SOC_R, soc_min=SOC_0))
    system.connect("plant.V_t", "charger.V_t")
    system.connect("plant.T", "charger.T")
    system.connect("cycler.I", "charger.I")  # the current V_t is measured with
    system.connect("charger.I_cmd", "cycler.I_cmd")
    system.connect("plant.SOC", "cycler.SOC")
    system.connect("cycler.I", "plant.I")
    system.connect("charger.T_inf_cmd", "plant.T_inf")
    system.record(["plant.SOC", "plant.T", "plant.I", "plant.V_t", "plant.V_c", "cycler.phase", "charger.mode"])
    system.stop_when("cycler.phase", ">=", 2.0)
    r = system.run(6 * 3600.0)
    if r.stop is None:
        raise RuntimeError(f"{protocol}: the cycle did not end within 6 h (SOC {r.final('plant.SOC'):.3f})")
    phase = r["cycler.phase"]
    charging = phase == 0.0
    return CycleResult(
        t=r.time, soc=r["plant.SOC"], T=r["plant.T"], I=r["plant.I"], V_t=r["plant.V_t"],
        charge_s=float(r.time[charging][-1]) if charging.any() else 0.0,
        duration_s=float(r.time[-1]),
        end_state={"V_c": float(r["plant.V_c"][-1]), "T": float(r["plant.T"][-1])},
        estimates=tuple(charger.estimates),
        false_alarm=bool((r["charger.mode"][charging] == 2.0).any()),
    )


def run_protocol(protocol: str, days: float = YEAR_DAYS, rep_days: float = 7.0,
                 keep_profiles: tuple[int, ...] = ()) -> dict:
    """Cycle ``protocol`` for ``days``; one co-simulated cycle every ``rep_days`` days."""
    model = controller_model()
    truth = TrueAging()
    start = {"V_c": 0.0, "T": AMBIENT_K}
    health = (NOMINAL.theta0, NOMINAL.R0_ohm)
    soc_hat = SOC_0
    month_len = days / 12.0 if days >= 28.0 else days
    month, last_estimates = 0, None
    rows, profiles, false_alarms, n_cycles = [], {}, 0, 0
    t_wall = time.perf_counter()
    while truth.t_s < days * DAY_S - 1.0:
        day = truth.t_s / DAY_S
        if int(day // month_len) != month:
            # once a month the BMS re-seeds theta and R (and so the gain schedule)
            # from the estimator's latest estimate
            month = int(day // month_len)
            health = last_estimates[2], last_estimates[3]
        cyc = simulate_cycle(protocol, truth, start, health, soc_hat, model)
        q0, r0 = truth.q, truth.r
        truth.update(cyc.t, cyc.soc, cyc.T)
        remaining = days * DAY_S - truth.t_s
        n_rep = 1 + max(0, int(round(min(rep_days * DAY_S - cyc.duration_s, remaining) / cyc.duration_s)))
        if n_rep > 1:
            truth.repeat(n_rep - 1, rel_step=0.02, refresh_every=3)
        n_cycles += n_rep
        false_alarms += int(cyc.false_alarm)
        rows.append([day, month, q0, r0, charge_time(cyc.t, cyc.soc, 0.65, 0.90), cyc.charge_s,
                     cyc.duration_s, float(cyc.T.max()), n_rep, cyc.estimates[2], cyc.estimates[3],
                     1.0 / (q0 * NOMINAL.capacity_C), r0 * NOMINAL.R0_ohm])
        if len(rows) - 1 in keep_profiles:
            charging = cyc.t <= cyc.charge_s
            profiles[f"day_{day:.0f}"] = {"t": cyc.t[charging], "I": cyc.I[charging],
                                          "soc": cyc.soc[charging]}
        start = cyc.end_state
        soc_hat = cyc.estimates[0]
        last_estimates = cyc.estimates
    rows.append([truth.t_s / DAY_S, 12, truth.q, truth.r] + [math.nan] * 5 + [math.nan, math.nan,
                 truth.theta, truth.R])
    table = np.array(rows, dtype=float)
    monthly = []
    for m in range(12 if days >= 28.0 else 1):
        sel = (table[:-1, 1] == m) & np.isfinite(table[:-1, 4])
        monthly.append(float(np.mean(table[:-1][sel, 4])) if sel.any() else math.nan)
    return {
        "protocol": protocol,
        "capacity_fade_pct": (1.0 - truth.q) * 100.0,
        "resistance_rise_pct": (truth.r - 1.0) * 100.0,
        "charge_time_065_090_s": monthly,
        "cycles": n_cycles,
        "capacity_fade_per_1000_cycles_pct": (1.0 - truth.q) * 100.0 * 1000.0 / n_cycles,
        "cycles_simulated": len(rows) - 1,
        "false_alarms": false_alarms,
        "T_max_K": float(np.nanmax(table[:, 7])),
        "wall_s": time.perf_counter() - t_wall,
        "rows": table,
        "profiles": profiles,
    }


ROW_HEADER = ["day", "month", "q", "r", "charge_time_065_090_s", "charge_s", "cycle_s", "T_max_K",
              "cycles_represented", "theta_hat_per_C", "R_hat_ohm", "theta_true_per_C", "R_true_ohm"]


def _run_one(args):
    return run_protocol(*args)


def run(out: Path, quick: bool = False, days: float | None = None, rep_days: float | None = None,
        workers: int | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    days = days if days is not None else (14.0 if quick else YEAR_DAYS)
    rep_days = 7.0 if rep_days is None else rep_days
    n_rep = int(math.ceil(days / rep_days))
    keep = tuple(sorted({0, n_rep // 2, n_rep - 1}))
    workers = workers or min(len(PROTOCOLS), os.cpu_count() or 1)
    t0 = time.perf_counter()
    jobs = [(p, days, rep_days, keep) for p in PROTOCOLS]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            results = dict(zip(PROTOCOLS, pool.map(_run_one, jobs)))
    else:
        results = {p: _run_one(j) for p, j in zip(PROTOCOLS, jobs)}
    wall = time.perf_counter() - t0

    for p, res in results.items():
        write_table(out / f"year_{p}.csv", ROW_HEADER, res["rows"].tolist())
    summary = {p: {k: res[k] for k in ("capacity_fade_pct", "resistance_rise_pct", "charge_time_065_090_s",
                                        "cycles", "capacity_fade_per_1000_cycles_pct", "cycles_simulated",
                                        "false_alarms", "T_max_K")}
               for p, res in results.items()}
    summary["settings"] = {"days": days, "rep_days": rep_days, "ambient_K": AMBIENT_K, "soc_0": SOC_0,
                           "soc_r": SOC_R, "truth": "blast-lite Lfp_Gr_SonyMurata3Ah_Battery (break-in kept)"}
    summary["year_study_s"] = wall
    _figures(out, results)
    check = out.parent / "year-check" / "summary.json"
    write_summary(out, summary)
    _report(out, summary, json.loads(check.read_text()) if check.exists() else None)
    return summary


def _figures(out: Path, results: dict) -> None:
    opt = results["optimal"]
    fig, ax = plots.panels(2, title="Optimal charging over the year (representative cycles)")
    for k, (name, prof) in enumerate(opt["profiles"].items()):
        c = plots.plt.cm.viridis(k / max(1, len(opt["profiles"]) - 1))
        ax[0].plot(prof["t"] / 60.0, -prof["I"] / NOMINAL.one_C_A, color=c, label=plots.label(name))
        ax[1].plot(prof["t"] / 60.0, prof["soc"], color=c)
    ax[0].set_ylabel("charge rate [C]")
    plots.legend_above(ax[0], ncol=3, fontsize=8)
    ax[1].set_ylabel("SOC [1]")
    ax[1].set_xlabel("time into the charge [min]")
    plots.save(fig, out / "fig5_optimal_current.png")

    fig, ax = plots.panels(3, title="CC-CV vs optimal over the year (Fig. 7)", sharex=False)
    for p, res in results.items():
        kw = dict(color=plots.COLORS.get(p), label=plots.label(p))
        months = np.arange(1, len(res["charge_time_065_090_s"]) + 1)
        ax[0].plot(months, np.array(res["charge_time_065_090_s"]) / 60.0, marker="o", **kw)
        rows = res["rows"]
        ax[1].plot(rows[:, 0], (1.0 - rows[:, 2]) * 100.0, **kw)
        ax[2].plot(rows[:, 0], (rows[:, 3] - 1.0) * 100.0, **kw)
    ax[0].set_xlabel("month")
    ax[0].set_ylabel("t(SOC 0.65->0.9) [min]")
    plots.legend_above(ax[0], ncol=4, fontsize=8)  # not over the curves
    ax[1].set_ylabel("capacity fade [%]")
    ax[2].set_ylabel("resistance rise [%]")
    ax[2].set_xlabel("day")
    plots.save(fig, out / "fig7_year.png")


def _report(out: Path, summary: dict, check: dict | None) -> None:
    paper = PAPER["year"]
    rows = []
    for p in PROTOCOLS:
        s = summary[p]
        ct = [c for c in s["charge_time_065_090_s"] if math.isfinite(c)]
        rows.append([p, s["capacity_fade_pct"], paper["capacity_fade_pct"][p], s["resistance_rise_pct"],
                     paper["resistance_rise_pct"][p], ct[0] if ct else math.nan, ct[-1] if ct else math.nan,
                     s["cycles"], s["capacity_fade_per_1000_cycles_pct"], s["false_alarms"]])
    body = markdown_table(["protocol", "fade [%] ours", "fade [%] paper", "R rise [%] ours",
                           "R rise [%] paper", "t(0.65->0.9) first month [s]", "last month [s]",
                           "cycles", "fade per 1000 cycles [%]", "false alarms"], rows)
    st = summary["settings"]
    text = [body, "",
            f"{st['days']:g} days at {st['ambient_K'] - 273.15:.0f} C ambient, SOC {st['soc_0']} -> {st['soc_r']} "
            f"and back with the drive-cycle discharge; one co-simulated cycle every {st['rep_days']:g} days, "
            f"aging carried across the cycles in between. Truth: {st['truth']}. Wall time "
            f"{summary['year_study_s']:.1f} s for the four protocols.",
            "", "![year](fig7_year.png)", "", "![optimal](fig5_optimal_current.png)"]
    sections = [("Result", "\n".join(text))]
    if check:
        sections.append(("Representative cycles vs every cycle (one month)", check["text"]))
    fade = ", ".join(f"{k} {v}" for k, v in paper["capacity_fade_pct"].items())
    rise = ", ".join(f"{k} {v}" for k, v in paper["resistance_rise_pct"].items())
    sections.append(("Paper", f"Capacity fade [%]: {fade}. Resistance rise [%]: {rise}. "
                              f"Charge time: {paper['charge_time']}."))
    write_report(out, "One year of cycling: CC-CV vs optimal charging", sections)


CHECK_PROTOCOLS = ("cccv_1C", "optimal")


def run_year_check(out: Path, quick: bool = False, days: float | None = None) -> dict:
    """Representative cycles (one per week) versus every cycle co-simulated, over one
    month (``quick``: two days), for CC-CV 1C and the optimal charger."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    days = days if days is not None else (2.0 if quick else 30.0)
    rep = 1.0 if quick else 7.0
    jobs = [(p, days, r) for p in CHECK_PROTOCOLS for r in (rep, 0.0)]
    with ProcessPoolExecutor(min(len(jobs), os.cpu_count() or 1)) as pool:
        res = list(pool.map(_run_one, jobs))
    summary, rows = {}, []
    for (p, _, r), result in zip(jobs, res):
        key = "representative" if r > 0 else "every_cycle"
        summary.setdefault(p, {})[key] = {k: result[k] for k in ("capacity_fade_pct", "resistance_rise_pct",
                                                                  "cycles", "cycles_simulated", "wall_s")}
    for p in CHECK_PROTOCOLS:
        a, b = summary[p]["representative"], summary[p]["every_cycle"]
        summary[p]["fade_difference_pp"] = a["capacity_fade_pct"] - b["capacity_fade_pct"]
        summary[p]["resistance_difference_pp"] = a["resistance_rise_pct"] - b["resistance_rise_pct"]
        rows.append([p, a["capacity_fade_pct"], b["capacity_fade_pct"], summary[p]["fade_difference_pp"],
                     a["resistance_rise_pct"], b["resistance_rise_pct"], a["cycles_simulated"],
                     b["cycles_simulated"], a["wall_s"], b["wall_s"]])
    table = markdown_table(["protocol", "fade rep. [%]", "fade every cycle [%]", "difference [pp]",
                            "R rise rep. [%]", "R rise every cycle [%]", "cycles co-simulated (rep.)",
                            "(every)", "wall rep. [s]", "wall every [s]"], rows)
    summary["text"] = (f"{days:g} days; representative: one co-simulated cycle every {rep:g} days, "
                       f"aging carried over the others; every cycle: all cycles co-simulated.\n\n" + table)
    summary["settings"] = {"days": days, "rep_days": rep}
    write_summary(out, summary)
    write_report(out, "Representative cycles vs every cycle", [("Result", summary["text"])])
    return summary
