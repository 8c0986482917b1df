"""`cosim run year`: one year of continuous cycling, CC-CV versus the paper's LQ charger
and the health-aware charger (paper Sec. 4.2, Figs. 5 and 7; issue 24).

Cycle: charge from SOC 0.6 to SOC_r = 0.98 (the charger under test), then the
drive-cycle-like discharge of :mod:`cosim.scenarios.cycling` back to 0.6, at once again
(continuous cycling): the usage schedule ``paper_continuous_35C``
(:mod:`cosim.scenarios.schedule`), run by the usage bench (:mod:`cosim.scenarios.bench`)
like every other schedule. Coolant = ambient = ``AMBIENT_K`` (35 C): aging is
accelerated against 25 C, as in the paper's accelerated one-year study; 35 C keeps the
2C charge below the chargers' 45 C derating.

Chargers (:mod:`cosim.control.session`, :mod:`cosim.control.health_aware`): CC-CV at
0.25C..3C (the Pareto family; 0.5/1/2C are the paper's), the paper's LQ ("optimal", Sec.
3.3, with the identified Eqs. (5)-(6)), and the health-aware charger with and without
the coolant command. A CC-CV "scheduled to finish at departure" is the same as CC-CV
here: the departure is the end of the charge.

Multiple time scales. A cycle lasts 40-75 min, i.e. 7000-17000 cycles a year. By default
one *representative* cycle is co-simulated every ``rep_days`` days (7) at 1 s steps
(plant FMU with blast-lite's capacity and resistance fed back, charger stack, bench)
and blast-lite's state is carried over the cycles in between (``TrueAging.repeat``).
``--full-resolution`` (``full_resolution=True``) also co-simulates every cycle of the
year for the paper's four protocols (two processes) and states the difference; the
representative mode stays the default while they agree within
``FULL_RESOLUTION_TOLERANCE_PP``.

Health adaptation: the stack's estimator carries theta and R from cycle to cycle (the
BMS memory seeds each co-simulated cycle); the LQ gain slice is taken at the estimated
theta at every plug-in. No charger sees the truth.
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
from ..cell import NOMINAL
from ..control.cellmodel import CellModel
from .aging_metrics import comparison_table, metrics
from .bench import BlastTruth, run_usage
from .report import PAPER, markdown_table, write_report, write_summary, write_table
from .schedule import builtin

USAGE = "paper_continuous_35C"
AMBIENT_K = 308.15
SOC_0, SOC_R = 0.6, 0.98
DOD = SOC_R - SOC_0
DAY_S = 86400.0
YEAR_DAYS = 365.0
#: the paper's four protocols (summary keys, figures)
PROTOCOLS = {"cccv_0.5C": {"mode1": "cccv", "c_rate": 0.5}, "cccv_1C": {"mode1": "cccv", "c_rate": 1.0},
             "cccv_2C": {"mode1": "cccv", "c_rate": 2.0}, "optimal": {"mode1": "lq"}}
#: the CC-CV family of the Pareto figure [C]
FAMILY = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
QUICK_FAMILY = (0.5, 1.0, 2.0, 3.0)
HEALTH_AWARE = ("health_aware", "health_aware_no_coolant")
#: representative cycles are kept as the default while they agree with every cycle
#: co-simulated to within this [percentage points of capacity fade]
FULL_RESOLUTION_TOLERANCE_PP = 0.2
FULL_RESOLUTION_WORKERS = 2


def controller_model() -> CellModel:
    """The charger's model: nominal cell, coolant at the study's ambient."""
    return CellModel(dataclasses.replace(NOMINAL, T_ambient_K=AMBIENT_K))


def _family_key(c: float) -> str:
    return f"cccv_{c:g}C"


def compared_protocols(quick: bool) -> list[str]:
    """Every protocol of the study: the CC-CV family, the paper's LQ, the health-aware ones."""
    fam = [_family_key(c) for c in (QUICK_FAMILY if quick else FAMILY)]
    return fam + ["optimal"] + list(HEALTH_AWARE[:1] if quick else HEALTH_AWARE)


def make_charger(protocol: str, model: CellModel):
    """The charger under test for a protocol key."""
    from ..control.health_aware import HealthAwareCharger
    from ..control.session import ImmediateCharger

    if protocol == "optimal":
        return ImmediateCharger(model, lq=True)
    if protocol == "health_aware":
        return HealthAwareCharger(model)
    if protocol == "health_aware_no_coolant":
        return HealthAwareCharger(model, cooling=False, key=protocol)
    if protocol.startswith("cccv_") and protocol.endswith("C"):
        return ImmediateCharger(model, float(protocol[5:-1]))
    raise ValueError(f"unknown protocol {protocol!r}")


ROW_HEADER = ["day", "month", "q", "r", "charge_time_065_090_s", "charge_s", "cycle_s", "T_max_K",
              "cycles_represented", "theta_hat_per_C", "R_hat_ohm", "theta_true_per_C", "R_true_ohm"]


def run_protocol(protocol: str, days: float = YEAR_DAYS, rep_days: float | None = 7.0,
                 keep_profiles: tuple[int, ...] = ()) -> dict:
    """Cycle ``protocol`` for ``days``: one co-simulated cycle every ``rep_days`` days
    (0 or None: every cycle). Rows (:data:`ROW_HEADER`) hold q and r after each
    co-simulated cycle and the stretch it represents."""
    usage = builtin(USAGE)
    model = controller_model()
    charger = make_charger(protocol, model)
    rep = rep_days if rep_days else None
    res = run_usage(usage, charger, BlastTruth(), days, rep_days=rep, keep_profiles=keep_profiles)
    m = metrics(res)
    c = res.col
    day = c("t_start_s") / DAY_S
    month_len = days / 12.0 if days >= 28.0 else days
    month = np.minimum(np.floor(day / month_len), 11 if days >= 28.0 else 0)
    rows = np.column_stack([day, month, c("q"), c("r"), c("charge_065_090_s"), c("charge_s"),
                            c("t_end_s") - c("t_start_s"), c("T_max_K"), c("copies"), c("theta_hat"),
                            c("R_hat"), 1.0 / (c("q") * NOMINAL.capacity_C), c("r") * NOMINAL.R0_ohm])
    f = res.final
    rows = np.vstack([rows, [f["t_s"] / DAY_S, 12, f["q"], f["r"]] + [math.nan] * 7
                      + [1.0 / (f["q"] * NOMINAL.capacity_C), f["r"] * NOMINAL.R0_ohm]])
    monthly = []
    for k in range(12 if days >= 28.0 else 1):
        sel = (rows[:-1, 1] == k) & np.isfinite(rows[:-1, 4])
        monthly.append(float(np.mean(rows[:-1][sel, 4])) if sel.any() else math.nan)
    profiles = {f"day_{p['day']:.0f}": p for p in res.profiles.values()}
    out = dict(m)
    out.update({
        "protocol": protocol,
        "resistance_rise_pct": m["resistance_rise_pct"],
        "charge_time_065_090_s": monthly,
        "capacity_fade_per_1000_cycles_pct": m["capacity_fade_pct"] * 1000.0 / max(m["cycles"], 1),
        "rows": rows,
        "profiles": profiles,
        "plans": list(charger.log) if protocol in HEALTH_AWARE else [],
    })
    return out


def _run_one(args):
    return run_protocol(*args)


SUMMARY_KEYS = ("label", "capacity_fade_pct", "capacity_fade_per_year_pct", "resistance_rise_pct", "charge_time_065_090_s", "cycles",
                "capacity_fade_per_1000_cycles_pct", "cycles_simulated", "false_alarms", "T_max_K",
                "efc", "capacity_fade_per_efc_pct", "capacity_fade_per_1000_efc_pct", "fade_calendar_pct",
                "fade_cycle_pct", "fade_break_in_pct", "rise_calendar_pct", "rise_cycle_pct", "charge_s_mean",
                "charge_065_090_s_mean", "time_soc_above_0.8_h_per_day", "T_max_charge_K", "V_max_charge_V",
                "wall_s")


def _pool_map(jobs, workers: int):
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(min(workers, len(jobs))) as pool:
            return list(pool.map(_run_one, jobs))
    return [_run_one(j) for j in jobs]


def run(out: Path, quick: bool = False, days: float | None = None, rep_days: float | None = None,
        workers: int | None = None, full_resolution: bool = False, protocols: list[str] | None = None) -> dict:
    """The study (module docstring); ``full_resolution`` adds every-cycle runs of the
    paper's four protocols and their comparison with the representative ones;
    ``protocols`` (keys of :func:`compared_protocols`) runs a subset."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    days = days if days is not None else (14.0 if quick else YEAR_DAYS)
    rep_days = 7.0 if rep_days is None else rep_days
    protocols = list(protocols) if protocols else compared_protocols(quick)
    n_rep = math.ceil(days / rep_days)
    keep = tuple(sorted({0, n_rep // 2, n_rep - 1}))
    workers = workers or min(len(protocols), os.cpu_count() or 1)
    t0 = time.perf_counter()
    results = dict(zip(protocols, _pool_map([(p, days, rep_days, keep) for p in protocols], workers)))
    wall = time.perf_counter() - t0

    for p, res in results.items():
        write_table(out / f"year_{p}.csv", ROW_HEADER, res["rows"].tolist())
    summary = {p: {k: res[k] for k in SUMMARY_KEYS} for p, res in results.items()}
    summary["settings"] = {"days": days, "rep_days": rep_days, "ambient_K": AMBIENT_K, "soc_0": SOC_0,
                           "soc_r": SOC_R, "usage": USAGE, "protocols": protocols,
                           "truth": BlastTruth.label}
    summary["year_study_s"] = wall
    summary["pareto"] = _pareto(results, protocols)
    if full_resolution:
        summary["full_resolution"] = run_full_resolution(days, results)
    _figures(out, results, summary)
    check = out.parent / "year-check" / "summary.json"
    write_summary(out, summary)
    _report(out, summary, results, json.loads(check.read_text()) if check.exists() else None)
    return summary


def run_full_resolution(days: float, representative: dict | None = None,
                        workers: int = FULL_RESOLUTION_WORKERS) -> dict:
    """Every cycle co-simulated for the paper's four protocols (``workers`` processes),
    and the difference to the representative results if given."""
    t0 = time.perf_counter()
    jobs = [(p, days, None, ()) for p in ("cccv_2C", "optimal", "cccv_1C", "cccv_0.5C")]
    res = dict(zip((j[0] for j in jobs), _pool_map(jobs, workers)))
    wall = time.perf_counter() - t0
    out = {"wall_s": wall, "workers": workers, "days": days, "tolerance_pp": FULL_RESOLUTION_TOLERANCE_PP}
    worst = 0.0
    for p in PROTOCOLS:
        r = res[p]
        entry = {k: r[k] for k in ("capacity_fade_pct", "resistance_rise_pct", "cycles", "cycles_simulated",
                                   "capacity_fade_per_1000_efc_pct", "efc", "fade_calendar_pct",
                                   "fade_cycle_pct", "fade_break_in_pct", "wall_s", "false_alarms", "T_max_K")}
        if representative is not None and p in representative:
            rp = representative[p]
            entry["fade_difference_pp"] = rp["capacity_fade_pct"] - r["capacity_fade_pct"]
            entry["resistance_difference_pp"] = rp["resistance_rise_pct"] - r["resistance_rise_pct"]
            worst = max(worst, abs(entry["fade_difference_pp"]))
        out[p] = entry
    if representative is not None:
        out["max_abs_fade_difference_pp"] = worst
        out["representative_is_default"] = worst <= FULL_RESOLUTION_TOLERANCE_PP
    return out


def _pareto(results: dict, protocols) -> dict:
    """Fade per 1000 EFC against the mean 0.65 -> 0.9 charge time; the health-aware
    points against the CC-CV curve (linear in charge time between its points)."""
    fam = sorted((p for p in protocols if p.startswith("cccv_")), key=lambda p: results[p]["charge_065_090_s_mean"])
    x = np.array([results[p]["charge_065_090_s_mean"] for p in fam])
    y = np.array([results[p]["capacity_fade_per_1000_efc_pct"] for p in fam])
    out = {"cccv": {p: [float(results[p]["charge_065_090_s_mean"]), float(results[p]["capacity_fade_per_1000_efc_pct"])]
                    for p in fam}}
    for p in [q for q in protocols if q not in fam]:
        xp, yp = results[p]["charge_065_090_s_mean"], results[p]["capacity_fade_per_1000_efc_pct"]
        inside = x[0] <= xp <= x[-1]
        y_curve = float(np.interp(xp, x, y)) if inside else math.nan
        # beyond the curve's fast end: compare with its fastest point (faster and no worse dominates)
        if xp < x[0]:
            y_curve = float(y[0])
        out[p] = {"charge_065_090_s": xp, "fade_per_1000_efc_pct": yp, "curve_fade_per_1000_efc_pct": y_curve,
                  "below_curve_pct": 100.0 * (y_curve - yp) / y_curve if math.isfinite(y_curve) else math.nan,
                  "on_or_beyond_curve": bool(math.isfinite(y_curve) and yp <= y_curve * (1.0 + 0.005))}
    return out


def _color(p: str):
    if p in plots.COLORS:
        return plots.COLORS[p]
    return {"health_aware": "tab:purple", "health_aware_no_coolant": "tab:orange"}.get(p, "tab:gray")


def _label(results, p):
    return results[p]["label"]


def _figures(out: Path, results: dict, summary: dict) -> None:
    opt = results["optimal"]
    fig, ax = plots.panels(2, title="LQ optimal charging over the year (representative cycles)")
    n = max(1, len(opt["profiles"]) - 1)
    for k, (name, prof) in enumerate(opt["profiles"].items()):
        c = plots.plt.cm.viridis(k / n)
        ax[0].plot(prof["t"] / 60.0, -prof["I"] / NOMINAL.one_C_A, color=c, label=plots.label(name))
        ax[1].plot(prof["t"] / 60.0, prof["soc"], color=c)
    ax[0].set_ylabel("charge rate [C]")
    plots.legend_above(ax[0], ncol=3, fontsize=8)
    ax[1].set_ylabel("SOC [1]")
    ax[1].set_xlabel("time into the charge [min]")
    plots.save(fig, out / "fig5_optimal_current.png")

    shown = [p for p in list(PROTOCOLS) + list(HEALTH_AWARE) if p in results]
    fig, ax = plots.panels(3, title="CC-CV vs LQ optimal vs health-aware over the year (Fig. 7)", sharex=False)
    for p in shown:
        res = results[p]
        kw = {"color": _color(p), "label": _label(results, p)}
        months = np.arange(1, len(res["charge_time_065_090_s"]) + 1)
        ax[0].plot(months, np.array(res["charge_time_065_090_s"]) / 60.0, marker="o", **kw)
        rows = res["rows"][:-1]
        # q, r are at the end of the stretch each co-simulated cycle represents
        day_end = np.concatenate([[0.0], rows[:, 0] + rows[:, 8] * rows[:, 6] / DAY_S])
        ax[1].plot(day_end, np.concatenate([[0.0], (1.0 - rows[:, 2]) * 100.0]), **kw)
        ax[2].plot(day_end, np.concatenate([[0.0], (rows[:, 3] - 1.0) * 100.0]), **kw)
    ax[0].set_xlabel("month")
    ax[0].set_ylabel("t(SOC 0.65->0.9) [min]")
    plots.legend_above(ax[0], ncol=4, fontsize=7)  # not over the curves
    ax[1].set_ylabel("capacity fade [%]")
    ax[2].set_ylabel("resistance rise [%]")
    ax[2].set_xlabel("day")
    plots.save(fig, out / "fig7_year.png")

    plans = {p: results[p]["plans"] for p in HEALTH_AWARE if p in results and results[p]["plans"]}
    if plans:
        fig, ax = plots.panels(3, title="Health-aware charger in continuous cycling: its plan at every "
                                        "co-simulated plug-in", sharex=True)
        for p, log in plans.items():
            kw = {"color": _color(p), "marker": ".", "label": _label(results, p)}
            day = np.array([e["t_plug_s"] for e in log]) / DAY_S
            ax[0].plot(day, [e["I_A"] / NOMINAL.one_C_A for e in log], **kw)
            ax[1].plot(day, [e["duration_s"] / 60.0 for e in log], **kw)
            ax[2].plot(day, [100.0 * (1.0 - NOMINAL.theta0 / e["theta_hat"]) for e in log], **kw)
        ax[0].set_ylabel("planned current [C]")
        ax[1].set_ylabel("predicted charge [min]")
        ax[2].set_ylabel("estimated capacity\nloss [%]")
        ax[2].set_xlabel("day")
        ax[0].legend(fontsize=8, loc="lower left")
        plots.save(fig, out / "fig_health_aware_year.png")

    par = summary["pareto"]
    fam = list(par["cccv"])
    xs = np.array([par["cccv"][p][0] / 60.0 for p in fam])
    ys = np.array([par["cccv"][p][1] for p in fam])
    fig, axes = plots.plt.subplots(1, 2, figsize=(11.0, 4.6))
    marks = {"optimal": ("s", 8, 3), "health_aware_no_coolant": ("D", 7, 4), "health_aware": ("*", 13, 5)}
    for k, ax in enumerate(axes):
        ax.plot(xs, ys, "-o", color="tab:blue", label="CC-CV family", zorder=2)
        for p, x_, y_ in zip(fam, xs, ys):
            if k == 0 or x_ < 16.0:
                ax.annotate(_label(results, p).replace("CC-CV ", ""), (x_, y_), textcoords="offset points",
                            xytext=(6, -12 if k else 4), fontsize=8, color="tab:blue")
        for p, (mk, ms, z) in marks.items():
            if p in par:  # the no-coolant one hollow: it may sit on a CC-CV point
                hollow = p == "health_aware_no_coolant"
                ax.plot(par[p]["charge_065_090_s"] / 60.0, par[p]["fade_per_1000_efc_pct"], mk, ms=ms,
                        color=_color(p), label=_label(results, p), linestyle="none", zorder=z,
                        markeredgecolor=_color(p) if hollow else "k", markeredgewidth=1.5 if hollow else 0.5,
                        markerfacecolor="none" if hollow else _color(p))
        ax.set_xlabel("charge time SOC 0.65 -> 0.9 [min] (mean over the year)")
        ax.set_ylabel("capacity fade per 1000 EFC [%]")
    axes[0].set_xscale("log")
    axes[0].set_xticks([5, 10, 20, 50])
    axes[0].xaxis.set_major_formatter(plots.matplotlib.ticker.ScalarFormatter())
    axes[0].xaxis.set_minor_formatter(plots.matplotlib.ticker.NullFormatter())
    axes[0].set_title("CC-CV 0.25C .. 3C, LQ, health-aware", fontsize=10)
    fast = xs < 16.0
    axes[1].set_xlim(0.8 * xs[fast].min() if fast.any() else None, 16.0)
    axes[1].set_ylim(0.97 * min(ys.min(), *(par[p]["fade_per_1000_efc_pct"] for p in marks if p in par)),
                     1.03 * ys[fast].max() if fast.any() else None)
    axes[1].set_title("the fast end (zoom)", fontsize=10)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle("Continuous cycling at 35 C: fade per equivalent full cycle against charge time", fontsize=11)
    plots.save(fig, out / "fig_pareto.png")


def _report(out: Path, summary: dict, results: dict, check: dict | None) -> None:
    paper = PAPER["year"]
    rows = []
    for p in PROTOCOLS:
        s = summary[p]
        ct = [c for c in s["charge_time_065_090_s"] if c is not None and math.isfinite(c)]
        rows.append([s["label"], s["capacity_fade_pct"], paper["capacity_fade_pct"][p], s["resistance_rise_pct"],
                     paper["resistance_rise_pct"][p], ct[0] if ct else math.nan, ct[-1] if ct else math.nan,
                     s["cycles"], s["capacity_fade_per_1000_cycles_pct"], s["false_alarms"]])
    body = markdown_table(["protocol", "fade [%] ours", "fade [%] paper", "R rise [%] ours",
                           "R rise [%] paper", "t(0.65->0.9) first month [s]", "last month [s]",
                           "cycles", "fade per 1000 cycles [%]", "false alarms"], rows)
    st = summary["settings"]
    order = [p for p in st["protocols"]]
    text = [body, "",
            (f"{st['days']:g} days at {st['ambient_K'] - 273.15:.0f} C ambient, SOC {st['soc_0']} -> {st['soc_r']} "
            f"and back with the drive-cycle discharge (usage schedule `{st['usage']}`); one co-simulated cycle "
            f"every {st['rep_days']:g} days, aging carried across the cycles in between. Truth: {st['truth']}. "
            f"Wall time {summary['year_study_s']:.1f} s for {len(order)} protocols."),
            "", "![year](fig7_year.png)", "", "![optimal](fig5_optimal_current.png)"]
    sections = [("Result", "\n".join(text))]
    par = summary["pareto"]
    fair = [comparison_table(summary, order), ""]
    for p in [q for q in order if q in par and q != "cccv"]:
        e = par[p]
        if not e.get("charge_065_090_s"):
            continue
        fair.append(f"- {summary[p]['label']}: {e['fade_per_1000_efc_pct']:.3f} % per 1000 EFC at "
                    f"{e['charge_065_090_s'] / 60:.1f} min; the CC-CV curve there: "
                    f"{e['curve_fade_per_1000_efc_pct']:.3f} % ({e['below_curve_pct']:+.1f} % below it: "
                    f"{'on or beyond' if e['on_or_beyond_curve'] else 'above'} the curve).")
    for p in HEALTH_AWARE:
        log = results.get(p, {}).get("plans") or []
        if log:
            first, last = log[0], log[-1]
            fair.append(f"- {summary[p]['label']} over the year: planned current {first['I_A'] / NOMINAL.one_C_A:.2f}C "
                        f"-> {last['I_A'] / NOMINAL.one_C_A:.2f}C, coolant {first['coolant_K'] - 273.15:.0f} -> "
                        f"{last['coolant_K'] - 273.15:.0f} C, predicted charge {first['duration_s'] / 60:.1f} -> "
                        f"{last['duration_s'] / 60:.1f} min, with its capacity estimate "
                        f"{100 * (1 - NOMINAL.theta0 / first['theta_hat']):.1f} -> "
                        f"{100 * (1 - NOMINAL.theta0 / last['theta_hat']):.1f} % lost and its calendar counter "
                        f"{100 * first['Q_cal']:.2f} -> {100 * last['Q_cal']:.2f} %.")
    fair += ["", "![pareto](fig_pareto.png)", "", "![health-aware](fig_health_aware_year.png)"]
    sections.append(("Fair comparison: per equivalent full cycle, calendar and cycle parts", "\n".join(fair)))
    fr = summary.get("full_resolution")
    if fr:
        frows = [[summary[p]["label"], fr[p]["capacity_fade_pct"], summary[p]["capacity_fade_pct"],
                  fr[p].get("fade_difference_pp", math.nan), fr[p]["resistance_rise_pct"],
                  summary[p]["resistance_rise_pct"], fr[p]["cycles"], fr[p]["wall_s"]] for p in PROTOCOLS]
        t = markdown_table(["protocol", "fade every cycle [%]", "fade representative [%]", "difference [pp]",
                            "R rise every cycle [%]", "R rise representative [%]", "cycles co-simulated",
                            "wall [s]"], frows)
        verdict = ("the representative-cycle mode stays the default" if fr.get("representative_is_default")
                   else "the representative-cycle mode differs by more than the tolerance")
        sections.append(("Every cycle co-simulated (full resolution)", t + "\n\n" +
                         f"Four protocols, every cycle at 1 s steps, {fr['workers']} processes: {fr['wall_s']:.0f} s. "
                         f"Largest difference {fr.get('max_abs_fade_difference_pp', math.nan):.3f} pp "
                         f"(tolerance {fr['tolerance_pp']} pp): {verdict}."))
    if check:
        sections.append(("Representative cycles vs every cycle (one month)", check["text"]))
    fade = ", ".join(f"{k} {v}" for k, v in paper["capacity_fade_pct"].items())
    rise = ", ".join(f"{k} {v}" for k, v in paper["resistance_rise_pct"].items())
    sections.append(("Paper", (f"Capacity fade [%]: {fade}. Resistance rise [%]: {rise}. "
                              f"Charge time: {paper['charge_time']}.")))
    write_report(out, "One year of cycling: CC-CV vs optimal vs health-aware charging", sections)


CHECK_PROTOCOLS = ("cccv_1C", "optimal")


def run_year_check(out: Path, quick: bool = False, days: float | None = None) -> dict:
    """Representative cycles (one per week) versus every cycle co-simulated, over one
    month (``quick``: two days), for CC-CV 1C and the optimal charger."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    days = days if days is not None else (2.0 if quick else 30.0)
    rep = 1.0 if quick else 7.0
    jobs = [(p, days, r, ()) for p in CHECK_PROTOCOLS for r in (rep, 0.0)]
    res = _pool_map(jobs, min(len(jobs), os.cpu_count() or 1))
    summary, rows = {}, []
    for (p, _, r, _), result in zip(jobs, res):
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
