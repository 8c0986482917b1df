"""`cosim run charge`: one charge from SOC 0.6 to 0.98 of the plant FMU, LQ optimal
charger (Mode 1 of the ChargeController stack) versus CC-CV at 0.5C, 1C and 2C.

The main job of the README: a short closed-loop co-simulation that writes
``charge.png`` (current, terminal voltage, SOC, temperature), ``charge_<protocol>.csv``
(FMI cross-check layout), ``summary.json`` and ``report.md``.
"""
from __future__ import annotations

from pathlib import Path

from ..cell import NOMINAL
from ..control import ChargeController, GainTable, LQDesign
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


def run(out: Path, quick: bool = False) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = GainTable(LQDesign(DEFAULT_MODEL))
    protocols = ["optimal", "cccv_1C"] if quick else list(PROTOCOLS)
    results = {p: charge_once(p, table, out) for p in protocols}

    fig, ax = plots.panels(4, title=f"Charge from SOC {SOC_0} to {SOC_R} (plant FMU, 1 s steps)")
    for p, r in results.items():
        t_min = r.time / 60.0
        kw = dict(color=plots.COLORS.get(p), label=p)
        ax[0].plot(t_min, -r["plant.I"] / NOMINAL.one_C_A, **kw)
        ax[1].plot(t_min, r["plant.V_t"], **kw)
        ax[2].plot(t_min, r["plant.SOC"], **kw)
        ax[3].plot(t_min, plots.degc(r["plant.T"]), **kw)
    ax[0].set_ylabel("charge rate [C]")
    ax[1].set_ylabel("V_t [V]")
    ax[1].axhline(NOMINAL.V_max_V, color="grey", ls=":", lw=1)
    ax[2].set_ylabel("SOC [1]")
    ax[3].set_ylabel("T [degC]")
    ax[3].set_xlabel("time [min]")
    ax[0].legend(loc="upper right", fontsize=8)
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
    rows = [[p, s["charge_time_065_090_s"], s["charge_time_s"], s["soc_end"], s["V_t_max_V"],
             s["T_max_K"] - 273.15] for p, s in summary.items()]
    body = markdown_table(["protocol", "t(0.65->0.9) [s]", "t(0.6->end) [s]", "SOC end", "V_t max [V]",
                           "T max [degC]"], rows)
    write_report(out, "Charge from SOC 0.6 to 0.98", [
        ("Result", body + "\n\n![charge](charge.png)"),
        ("Paper", "Sec. 4.2 / Fig. 7a: the optimal charger's time from SOC 0.65 to 0.9 lies near the "
                  "2C time early in life and between the 1C and 2C times later."),
    ])
    return summary
