"""`cosim run charge`: one charge from SOC 0.6 to 0.98 of the plant FMU, LQ optimal
charger (Mode 1 of the ChargeController stack) versus CC-CV at 0.5C, 1C and 2C.

The main job of the README: a short closed-loop co-simulation that writes
``charge.png`` (current, terminal voltage, SOC, temperature), ``charge_<protocol>.csv``
(FMI cross-check layout), ``summary.json`` and ``report.md``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..cell import NOMINAL
from ..control import ChargeController, GainTable, LQCharger, LQDesign
from ..control.cellmodel import DEFAULT_MODEL
from ..master import System
from .. import plots
from .common import charge_time, connect_charger, plant_block
from .report import markdown_table, write_report, write_summary

SOC_0, SOC_R, DOD = 0.6, 0.98, 0.38
PROTOCOLS = {"optimal": dict(mode1="lq"), "cccv_2C": dict(mode1="cccv", c_rate=2.0),
             "cccv_1C": dict(mode1="cccv", c_rate=1.0), "cccv_0.5C": dict(mode1="cccv", c_rate=0.5)}
SIGNALS = ["plant.I", "plant.V_t", "plant.SOC", "plant.T", "plant.Q_irreversible", "charger.mode"]


def charge_once(protocol: str, table: GainTable | None = None, out: Path | None = None,
                soc0: float = SOC_0, t_max_s: float = 4 * 3600.0):
    """Co-simulate one charge; returns the master's Result (recorded every 1 s)."""
    system = System(1.0)
    system.add(plant_block(soc0))
    system.add(ChargeController("charger", soc_r=SOC_R, dod=DOD, table=table, **PROTOCOLS[protocol]))
    connect_charger(system, "charger")
    system.record(SIGNALS)
    # the chargers stop themselves at SOC_r (LQ) or at the CV cut-off current (CC-CV);
    # the run ends when the cell has reached the target or the charger went idle
    system.stop_when("plant.SOC", ">=", SOC_R)
    system.stop_when(lambda t, s: t > 60.0 and s["plant.I"] == 0.0, name="charger idle")
    output = None if out is None else out / f"charge_{protocol}.csv"
    return system.run(t_max_s, output=output)


def first_minute_replan(result, window_s: float = 300.0) -> tuple[float, float] | None:
    """(time [s], depth [1]) of the largest step up of the LQ charge current within
    ``window_s`` (a re-plan lifting it back to the optimum) and how far below the current
    just after it the current had dipped before it; None if it never steps up by more
    than 0.5 %."""
    t = np.asarray(result.time)
    i = -np.asarray(result["plant.I"])
    n = min(int(np.searchsorted(t, window_s)), len(i))
    if n < 3:
        return None
    up = i[2:n] - i[1:n - 1]
    k = int(np.argmax(up)) + 2
    if not (i[k - 1] > 0 and i[k] > 1.005 * i[k - 1]):
        return None
    return float(t[k]), float(1.0 - i[1:k].min() / i[k])


def run(out: Path, quick: bool = False) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = GainTable(LQDesign(DEFAULT_MODEL))
    protocols = ["optimal", "cccv_1C"] if quick else list(PROTOCOLS)
    results = {p: charge_once(p, table, out) for p in protocols}

    fig, ax = plots.panels(4, title=f"Charge from SOC {SOC_0} to {SOC_R} (plant FMU, 1 s steps)")
    for p, r in results.items():
        t_min = r.time / 60.0
        kw = dict(color=plots.COLORS.get(p), label=plots.label(p))
        ax[0].plot(t_min, -r["plant.I"] / NOMINAL.one_C_A, **kw)
        ax[1].plot(t_min, r["plant.V_t"], **kw)
        ax[2].plot(t_min, r["plant.SOC"], **kw)
        ax[3].plot(t_min, r["plant.T"], **kw)
    ax[0].set_ylabel("charge rate [C]")
    replan = first_minute_replan(results["optimal"]) if "optimal" in results else None
    if replan is not None:
        t_rp, dip = replan
        r_opt = results["optimal"]
        i_rp = -float(r_opt["plant.I"][int(np.searchsorted(r_opt.time, t_rp))]) / NOMINAL.one_C_A
        ax[0].annotate(f"LQ re-plan at {t_rp:.0f} s: a {dip * 100:.1f} % dip\nwhile the SOC "
                       f"estimate settles\n(explained in report.md)", xy=(t_rp / 60.0, i_rp * 0.99),
                       xytext=(0.55, 0.5), textcoords="axes fraction", fontsize=7.5, va="bottom",
                       arrowprops={"arrowstyle": "->", "lw": 0.8, "color": "0.3"})
    ax[1].set_ylabel("V_t [V]")
    plots.limit_line(ax[1], NOMINAL.V_max_V, f"V_max = {NOMINAL.V_max_V:g} V (CV phase)", va="top",
                     side="left")
    ax[2].set_ylabel("SOC [1]")
    plots.limit_line(ax[2], SOC_R, f"target SOC_r = {SOC_R:g}", va="top", side="left")
    plots.kelvin_axis(ax[3], "T [K]")
    ax[3].set_xlabel("time [min]")
    ax[2].legend(loc="lower right", fontsize=8)  # the empty corner of the figure
    plots.save(fig, out / "charge.png")

    summary = {}
    for p, r in results.items():
        summary[p] = {
            "charge_time_065_090_s": charge_time(r.time, r["plant.SOC"], 0.65, 0.90),
            "charge_time_s": float(r.time[-1]),
            "soc_end": float(r["plant.SOC"][-1]),
            "V_t_max_V": float(r["plant.V_t"].max()),
            "T_max_K": float(r["plant.T"].max()),
            "I_charge_max_A": float(-r["plant.I"].min()),
            "stop": r.stop.name if r.stop else "time limit",
        }
    write_summary(out, summary)
    rows = [[plots.label(p), s["charge_time_065_090_s"], s["charge_time_s"], s["soc_end"],
             s["V_t_max_V"], s["T_max_K"], s["stop"]] for p, s in summary.items()]
    # the precision each number has: SOC to 1e-4 (0.9795 is not 0.98), V_t to 0.1 mV
    body = markdown_table(["protocol", "t(0.65->0.9) [s]", "t(0.6->end) [s]", "SOC end", "V_t max [V]",
                           "T max [K]", "ended by"], rows,
                          formats=[None, ".0f", ".0f", ".4f", ".4f", ".2f", None])
    notch = ""
    if replan is not None:
        t_rp, dip = replan
        lq = LQCharger(table=table)  # its re-plan rules are the ones the charge used
        notch = (f"\n\nThe dip of the optimal current in the first minute (up to {dip * 100:.1f} % "
                 f"below the constant optimum, back at {t_rp:.0f} s): the LQ charger takes its gains "
                 f"at the time to go of its plan, made from the estimator's first SOC estimate (an "
                 f"inversion of the flat LFP OCV at the first measurement). While the estimate "
                 f"settles it rises faster than coulomb counting, so the state is ahead of the plan "
                 f"and the gains give less current; the periodic re-plan (every "
                 f"{lq.replan_period:g} s, or at once when the estimate moved "
                 f"{lq.replan_soc:g} beyond coulomb counting) restores the optimum.")
    write_report(out, "Charge from SOC 0.6 to 0.98", [
        ("Result", (body + "\n\nT in K as in summary.json and the CSV files (298.15 K = 25 degC)."
                    + notch + "\n\n![charge](charge.png)")),
        ("Paper", "Sec. 4.2 / Fig. 7a: the optimal charger's time from SOC 0.65 to 0.9 lies near the "
                  "2C time early in life and between the 1C and 2C times later."),
    ])
    return summary
