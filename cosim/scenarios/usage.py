"""`cosim run usage`: chargers over a user's schedule for a year, under blast-lite (issue 24).

The schedules are usage files (:mod:`cosim.scenarios.schedule`); the defaults are the
daily usage of issue 24 at 25 C and 35 C (one 1 h drive from SOC 0.9 to 0.5 at 07:00,
plugged in on arrival, 0.9 wanted at the next departure: ``daily_25C``, ``daily_35C``).
Every charger of :data:`PROTOCOLS` is run over a year on the usage bench
(:mod:`cosim.scenarios.bench`): CC-CV at 0.5C / 1C / 2C started at plug-in, CC-CV 1C
scheduled to finish at departure, the paper's LQ, and the health-aware charger
(:mod:`cosim.control.health_aware`). Reported (:mod:`cosim.scenarios.aging_metrics`):
fade per year and per EFC with its calendar and cycle parts, the resistance rise, the
charge time, the time at high SOC, the limits held, the departures reached; the
health-aware charger's plans over the year and for older cells.

One day is co-simulated every ``REP_DAYS`` days at 1 s steps (a day is 86400 ticks, most
of them at rest) and the truth carried over the days in between; ``--quick``: a few
days, every day co-simulated.
"""
from __future__ import annotations

import dataclasses
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from .. import plots
from ..cell import NOMINAL
from ..control.cellmodel import CellModel
from . import bench
from .aging_metrics import DEPARTURE_TOL, comparison_table, metrics
from .bench import BlastTruth
from .report import write_report, write_summary, write_table
from .schedule import Usage, builtin, load_usage

SCHEDULES = ("daily_25C", "daily_35C")
PROTOCOLS = ("cccv_0.5C", "cccv_1C", "cccv_2C", "cccv_1C_departure", "optimal", "health_aware")
PLUG_IN = ("cccv_0.5C", "cccv_1C", "cccv_2C")
YEAR_DAYS = 365.0
REP_DAYS = 14.0
QUICK_DAYS = 4.0
#: acceptance (issue 24): the health-aware charger fades at least this much less per
#: year than every CC-CV started at plug-in [%]
REDUCTION_GOAL_PCT = 25.0
COLORS = {"cccv_0.5C": "tab:blue", "cccv_1C": "tab:green", "cccv_2C": "tab:red",
          "cccv_1C_departure": "tab:olive", "optimal": "black", "health_aware": "tab:purple"}


def controller_model(usage: Usage) -> CellModel:
    """The chargers' model: the nominal cell, coolant at the schedule's first ambient."""
    return CellModel(dataclasses.replace(NOMINAL, T_ambient_K=usage.ambient(0.0)))


def make_charger(protocol: str, model: CellModel):
    from ..control.health_aware import HealthAwareCharger
    from ..control.session import ImmediateCharger, ScheduledCharger

    if protocol == "optimal":
        return ImmediateCharger(model, lq=True)
    if protocol == "health_aware":
        return HealthAwareCharger(model)
    if protocol.endswith("C_departure"):
        return ScheduledCharger(model, float(protocol[5:-len("C_departure")]))
    if protocol.startswith("cccv_") and protocol.endswith("C"):
        return ImmediateCharger(model, float(protocol[5:-1]))
    raise ValueError(f"unknown protocol {protocol!r}")


def _usage(schedule: str) -> Usage:
    return load_usage(schedule) if str(schedule).endswith(".toml") else builtin(schedule)


def run_one(schedule: str, protocol: str, days: float, rep_days: float | None) -> dict:
    """One charger over one schedule: metrics, rows, the plans, one kept day."""
    usage = _usage(schedule)
    model = controller_model(usage)
    ch = make_charger(protocol, model)
    keep = (1,) if days >= 2 else (0,)
    res = bench.run_usage(usage, ch, BlastTruth(), days, rep_days=rep_days, keep_chunks=keep, keep_profiles=keep)
    m = metrics(res)
    m["protocol"] = protocol
    m["schedule"] = usage.name
    return {"metrics": m, "rows": res.rows, "log": list(ch.log), "day": next(iter(res.chunks.values()), None),
            "health": dataclasses.asdict(ch.health) if hasattr(ch, "health") else None,
            "final_estimates": None}


def _run_job(args):
    return run_one(*args)


def run(out: Path, quick: bool = False, schedules=None, days: float | None = None,
        rep_days: float | None = None, workers: int | None = None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    schedules = tuple(schedules or SCHEDULES)
    days = days if days is not None else (QUICK_DAYS if quick else YEAR_DAYS)
    if rep_days is None:
        rep_days = None if quick else REP_DAYS
    jobs = [(s, p, days, rep_days) for s in schedules for p in PROTOCOLS]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            results = list(pool.map(_run_job, jobs))
    else:
        results = [_run_job(j) for j in jobs]
    wall = time.perf_counter() - t0
    by = {(j[0], j[1]): r for j, r in zip(jobs, results)}
    summary: dict = {"settings": {"schedules": list(schedules), "protocols": list(PROTOCOLS), "days": days,
                                  "rep_days": rep_days, "truth": BlastTruth.label,
                                  "departure_tolerance": DEPARTURE_TOL},
                     "usage_study_s": wall}
    for s in schedules:
        name = _usage(s).name
        block = {p: by[(s, p)]["metrics"] for p in PROTOCOLS}
        block["acceptance"] = _acceptance(block, _usage(s))
        block["health_aware_plans"] = _plan_summary(by[(s, "health_aware")]["log"])
        summary[name] = block
        for p in PROTOCOLS:
            from .bench import ROW_FIELDS

            write_table(out / f"usage_{name}_{p}.csv", list(ROW_FIELDS), by[(s, p)]["rows"].tolist())
    summary["health_adaptation"] = _health_adaptation(schedules[0], by[(schedules[0], "health_aware")])
    _figures(out, schedules, by, summary)
    write_summary(out, summary)
    _report(out, schedules, summary)
    return summary


def _acceptance(block: dict, usage: Usage) -> dict:
    ha = block["health_aware"]
    red = {p: 100.0 * (1.0 - ha["capacity_fade_per_year_pct"] / block[p]["capacity_fade_per_year_pct"])
           for p in PLUG_IN}
    from ..cell import NOMINAL as cell

    ok_T = ha["T_max_charge_K"] <= cell.T_charge_max_K
    ok_V = ha["V_max_charge_V"] <= cell.V_max_V + 2e-3
    return {"fade_reduction_vs_plug_in_pct": red, "fade_reduction_min_pct": min(red.values()),
            "goal_pct": REDUCTION_GOAL_PCT, "departures": ha["departures"], "departures_missed": ha["departures_missed"],
            "soc_departure_min": ha["soc_departure_min"], "soc_target": usage.soc_departure,
            "T_max_charge_K": ha["T_max_charge_K"], "T_limit_K": cell.T_charge_max_K,
            "V_max_charge_V": ha["V_max_charge_V"], "V_limit_V": cell.V_max_V,
            "met": bool(min(red.values()) >= REDUCTION_GOAL_PCT and ha["departures_missed"] == 0 and ok_T and ok_V)}


def _plan_summary(log: list[dict]) -> dict:
    """First and last plug-in's plan of the health-aware charger (plans made at plug-in)."""
    plugs = [e for e in log if e["t_plan_s"] == e["t_plug_s"]]
    if not plugs:
        return {}

    def one(e):
        return {"day": e["t_plug_s"] / 86400.0, "start_before_departure_min": (e["t_depart_s"] - e["t_start_s"]) / 60.0,
                "current_C": e["I_A"] / NOMINAL.one_C_A, "coolant_C": e["coolant_K"] - 273.15,
                "duration_min": e["duration_s"] / 60.0, "theta_hat": e["theta_hat"], "R_hat": e["R_hat"],
                "Q_cal_counter": e["Q_cal"], "predicted_dQ_cal_per_day": e["dQ_cal"]}

    return {"first": one(plugs[0]), "last": one(plugs[-1]), "plans": len(plugs)}


def _health_adaptation(schedule: str, res: dict) -> dict:
    """The plan for the schedule's session at older health states: a cell 1, 3, 6 and 10
    years on, its capacity, resistance and the charger's aging counters predicted by the
    charger's own surrogate over the kept day of health-aware charging, repeated."""
    from ..control.health_aware import HealthAwareCharger
    from ..control.session import ChargeSession

    usage = _usage(schedule)
    model = controller_model(usage)
    ch = HealthAwareCharger(model)
    d0 = usage.drives[0]
    t_plug = d0.start_s + d0.duration_s + d0.plug_in_delay_s
    t_dep = d0.start_s + usage.period_s
    out = []
    day = res["day"]
    state = type(ch.health)()
    age = 0.0
    for years in (0.0, 1.0, 3.0, 6.0, 10.0):
        # the charger's own counters aged with its own laws over the kept day, repeated
        if years > age:
            state = ch.sur.cycle_prediction(state, day["t"], day["soc"], day["T"], copies=365.0 * (years - age))
            age = years
        ch.health = state
        q_hat = 1.0 - state.capacity_fade
        theta = model.theta0 / q_hat
        R = model.R0 * (1.0 + state.resistance_rise)
        soc0 = usage.soc_departure - (usage.soc_departure - float(day["soc"].min())) / q_hat  # same charge, smaller cell
        s = ChargeSession(t_plug, t_dep, usage.soc_departure, usage.power_limit_W, usage.coolant_floor(t_plug),
                          usage.ambient, usage.ambient(t_plug), dod=usage.soc_departure - soc0)
        p = ch.plan(t_plug, s, (soc0, 0.0, theta, R), usage.ambient(t_plug))
        out.append({"years": years, "q_hat": q_hat, "R_hat_rel": R / model.R0, "Q_cal_counter": state.Q_cal,
                    "soc_arrival": soc0, "start_before_departure_min": (t_dep - p.t_start_s) / 60.0,
                    "current_C": p.I_A / model.one_C, "coolant_C": p.coolant_K - 273.15,
                    "duration_min": p.duration_s / 60.0, "T_max_C": p.T_max_K - 273.15,
                    "predicted_fade_per_day_pct": 100.0 * (p.dQ_cal + p.dQ_cyc),
                    "predicted_rise_per_day_pct": 100.0 * p.dr})
    return {"schedule": usage.name, "points": out}


def _figures(out: Path, schedules, by: dict, summary: dict) -> None:
    names = [_usage(s).name for s in schedules]
    # fade over the year
    fig, ax = plots.plt.subplots(1, len(schedules), figsize=(5.2 * len(schedules) + 2.0, 4.0), squeeze=False)
    for k, s in enumerate(schedules):
        a = ax[0, k]
        for p in PROTOCOLS:
            rows = by[(s, p)]["rows"]
            from .bench import ROW_FIELDS as F

            t_end = rows[:, F.index("t_start_s")] + rows[:, F.index("copies")] * (
                rows[:, F.index("t_end_s")] - rows[:, F.index("t_start_s")])
            days = np.concatenate([[0.0], (t_end - rows[0, F.index("t_start_s")]) / 86400.0])
            fade = np.concatenate([[0.0], 100.0 * (1.0 - rows[:, F.index("q")])])
            a.plot(days, fade, color=COLORS[p], label=by[(s, p)]["metrics"]["label"])
        a.set_title(names[k], fontsize=10)
        a.set_xlabel("day")
        a.set_ylabel("capacity fade [%]")
    ax[0, -1].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))
    plots.save(fig, out / "fig_usage_fade.png")

    # calendar / cycle parts
    fig, ax = plots.plt.subplots(figsize=(8.5, 4.2))
    width = 0.8 / len(schedules)
    x = np.arange(len(PROTOCOLS))
    for k, s in enumerate(schedules):
        ms = [by[(s, p)]["metrics"] for p in PROTOCOLS]
        cal = np.array([m["fade_calendar_pct"] for m in ms]) * 365.0 / np.array([m["days"] for m in ms])
        cyc = np.array([m["fade_cycle_pct"] + m["fade_break_in_pct"] for m in ms]) * 365.0 / np.array([m["days"] for m in ms])
        xs = x - 0.4 + width * (k + 0.5)
        ax.bar(xs, cal, width * 0.9, color=["tab:orange", "tab:red"][k % 2], label=f"calendar, {names[k]}")
        ax.bar(xs, cyc, width * 0.9, bottom=cal, color="tab:gray", label="cycle" if k == 0 else None)
    ax.set_xticks(x)
    ax.set_xticklabels([by[(schedules[0], p)]["metrics"]["label"] for p in PROTOCOLS], rotation=20, ha="right",
                       fontsize=8)
    ax.set_ylabel("capacity fade [%/yr]")
    ax.set_title("Calendar and cycle parts of the fade (blast-lite's states)", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    plots.save(fig, out / "fig_usage_parts.png")

    # one day: SOC and cell temperature
    s = schedules[-1]
    fig, ax = plots.panels(2, title=f"One day of {names[-1]} (day 2), hours from the departure", width=9.0)
    for p in PROTOCOLS:
        d = by[(s, p)]["day"]
        if d is None:
            continue
        h = (d["t"] - d["t"][0]) / 3600.0
        kw = {"color": COLORS[p], "label": by[(s, p)]["metrics"]["label"]}
        ax[0].plot(h, d["soc"], **kw)
        ax[1].plot(h, plots.degc(d["T"]), **kw)
    ax[0].axhline(_usage(s).soc_departure, color="k", ls=":", lw=1)
    ax[0].text(12.0, _usage(s).soc_departure + 0.012, "SOC wanted at departure", fontsize=7, ha="center")
    ax[0].set_ylim(top=_usage(s).soc_departure + 0.06)
    ax[0].set_ylabel("SOC [1]")
    ax[1].set_ylabel("cell temperature [C]")
    ax[1].set_xlabel("time since departure [h]")
    ax[0].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    plots.save(fig, out / "fig_usage_day.png")

    # the health-aware plans over the year and for older cells
    fig, ax = plots.plt.subplots(2, 2, figsize=(10.0, 6.4))
    for k, s in enumerate(schedules):
        plugs = [e for e in by[(s, "health_aware")]["log"] if e["t_plan_s"] == e["t_plug_s"]]
        if not plugs:
            continue
        day = np.array([e["t_plug_s"] / 86400.0 for e in plugs])
        kw = {"color": ["tab:purple", "tab:red"][k % 2], "marker": ".", "label": names[k]}
        ax[0, 0].plot(day, [(e["t_depart_s"] - e["t_start_s"]) / 60.0 for e in plugs], **kw)
        ax[0, 1].plot(day, [e["I_A"] / NOMINAL.one_C_A for e in plugs], **kw)
        ax[1, 0].plot(day, [e["duration_s"] / 60.0 for e in plugs], **kw)
    ax[0, 0].set_ylabel("charge starts before departure [min]")
    ax[0, 1].set_ylabel("planned current [C]")
    ax[1, 0].set_ylabel("predicted charge time [min]")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.set_xlabel("day")
    ax[0, 0].legend(fontsize=8)
    pts = summary["health_adaptation"]["points"]
    yrs = [p["years"] for p in pts]
    a = ax[1, 1]
    a.plot(yrs, [p["start_before_departure_min"] for p in pts], "o-", label="start before departure [min]")
    a.plot(yrs, [p["duration_min"] for p in pts], "s-", label="charge time [min]")
    a2 = a.twinx()
    a2.plot(yrs, [p["current_C"] for p in pts], "^--", color="tab:green", label="current [C]")
    a2.set_ylabel("planned current [C]")
    a.set_xlabel(f"cell age [years of {summary['health_adaptation']['schedule']}]")
    a.set_ylabel("minutes")
    a.legend(fontsize=7, loc="upper left")
    a2.legend(fontsize=7, loc="lower right")
    fig.suptitle("Health-aware charger: its plan at every plug-in, and for older cells", fontsize=11)
    plots.save(fig, out / "fig_health_aware_plans.png")


def _report(out: Path, schedules, summary: dict) -> None:
    sections = []
    for s in schedules:
        name = _usage(s).name
        block = summary[name]
        acc = block["acceptance"]
        red = ", ".join(f"{block[p]['label']} {v:.1f} %" for p, v in acc["fade_reduction_vs_plug_in_pct"].items())
        # (t(0.65->0.9) is left out: a charge that stops at the target 0.9 spans it only
        # when the estimate stops it above the plant's 0.9)
        table = comparison_table(block, PROTOCOLS, extra=(("departures missed", "departures_missed", "{:.0f}"),),
                                 skip=("charge_065_090_s_mean",))
        text = [table, "",
                (f"Health-aware charger: fades {red} less per year than CC-CV started at plug-in (goal "
                f">= {acc['goal_pct']:.0f} %); {acc['departures']} departures, {acc['departures_missed']} below "
                f"the wanted SOC {acc['soc_target']} - {DEPARTURE_TOL} (lowest {acc['soc_departure_min']:.4f}); "
                f"T max while charging {acc['T_max_charge_K'] - 273.15:.1f} C (limit {acc['T_limit_K'] - 273.15:.0f} C), "
                f"V_t max {acc['V_max_charge_V']:.3f} V (limit {acc['V_limit_V']:.2f} V): "
                f"{'met' if acc['met'] else 'NOT met'}.")]
        hp = block["health_aware_plans"]
        if hp:
            f, l_ = hp["first"], hp["last"]
            text.append(f"Its plan at the first / last plug-in: start {f['start_before_departure_min']:.0f} / "
                        f"{l_['start_before_departure_min']:.0f} min before departure, {f['current_C']:.2f} / "
                        f"{l_['current_C']:.2f}C, coolant {f['coolant_C']:.0f} / {l_['coolant_C']:.0f} C, charge "
                        f"{f['duration_min']:.1f} / {l_['duration_min']:.1f} min.")
        sections.append((name, "\n".join(text)))
    ha = summary["health_adaptation"]
    rows = [("| cell age [years] | q_hat | R_hat / R0 | arrival SOC | start before departure [min] | current [C] | "
            "coolant [C] | charge [min] | predicted fade [%/day] | predicted R rise [%/day] |"), "|" + "---|" * 10]
    for p in ha["points"]:
        rows.append(f"| {p['years']:g} | {p['q_hat']:.3f} | {p['R_hat_rel']:.3f} | {p['soc_arrival']:.3f} | "
                    f"{p['start_before_departure_min']:.1f} | {p['current_C']:.2f} | {p['coolant_C']:.0f} | "
                    f"{p['duration_min']:.1f} | {p['predicted_fade_per_day_pct']:.4f} | "
                    f"{p['predicted_rise_per_day_pct']:.4f} |")
    sections.append(("Health adaptation of the plan", "\n".join(rows) + "\n\n"
                     "![plans](fig_health_aware_plans.png)"))
    st = summary["settings"]
    sections.append(("Settings", f"{st['days']:g} days; "
                     + (f"one day co-simulated every {st['rep_days']:g} days, the truth carried over the others"
                        if st["rep_days"] else "every day co-simulated")
                     + f"; truth {st['truth']}; wall time {summary['usage_study_s']:.0f} s.\n\n"
                     "![fade](fig_usage_fade.png)\n\n![parts](fig_usage_parts.png)\n\n![day](fig_usage_day.png)"))
    write_report(out, "Charging over a user's schedule: what ages the cell", sections)
