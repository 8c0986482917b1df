"""`cosim run uncertainty`: the optimal charging current in month six under parameter
uncertainty (paper Fig. 6): (a) R1*C1 of the controller's model off by up to +-20 %
(the A matrix of Eq. (15)), (b) its theta = 1/capacity off by up to +-10 % (B_i).

The plant is the month-six cell of the year study's optimal protocol (capacity and
resistance from blast-lite after 182 days of cycling, re-computed here with the same
representative-cycle method). Each controller is designed from its perturbed model:
(a) a gain table from a cell model with the perturbed tau_RC (also used by its state
estimator), (b) the gain slice and the estimator's initial theta at the perturbed
value, with re-slicing off so that the error persists over the charge.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .. import plots
from ..aging.coefficients import IDENTIFIED
from ..cell import NOMINAL
from ..control import ChargeController, GainTable, LQDesign
from ..control.cellmodel import CellModel
from ..master import System
from .common import charge_time, connect_charger, plant_block
from .report import markdown_table, write_report, write_summary, write_table
from .year import AMBIENT_K, DOD, SOC_0, SOC_R, run_protocol

RC_SCALES = (0.8, 0.9, 1.0, 1.1, 1.2)
THETA_SCALES = (0.9, 0.95, 1.0, 1.05, 1.1)


def month_six_cell(quick: bool) -> tuple[float, float]:
    """(theta [1/C], R [Ohm]) of the plant after six months of optimal charging."""
    days = 14.0 if quick else 182.0
    res = run_protocol("optimal", days=days, rep_days=7.0)
    last = res["rows"][-1]
    return float(last[11]), float(last[12])


def _charge(theta_true, R_true, model: CellModel, table: GainTable, theta_ctrl: float):
    system = System(1.0)
    system.add(plant_block(SOC_0, T0=AMBIENT_K, theta=theta_true, R=R_true,
                           extra_start={"T_inf": AMBIENT_K}))
    system.add(ChargeController("charger", model=model, soc_r=SOC_R, dod=DOD, aging=IDENTIFIED, table=table,
                                estimator=dict(soc0=SOC_0, theta0=theta_ctrl, R0=R_true),
                                lq=dict(theta_reslice=1e9)))
    connect_charger(system, "charger")
    system.record(["plant.I", "plant.SOC", "plant.V_t", "plant.T"])
    system.stop_when("plant.SOC", ">=", SOC_R)
    return system.run(3 * 3600.0)


def run(out: Path, quick: bool = False) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    theta6, R6 = month_six_cell(quick)
    base = dataclasses.replace(NOMINAL, T_ambient_K=AMBIENT_K)
    rc_scales = (0.8, 1.0, 1.2) if quick else RC_SCALES
    th_scales = (0.9, 1.0, 1.1) if quick else THETA_SCALES

    runs = {}
    for s in rc_scales:  # (a) R1*C1: a gain table designed from the perturbed A matrix
        model = CellModel(dataclasses.replace(base, tau_RC_s=base.tau_RC_s * s))
        table = GainTable(LQDesign(model, IDENTIFIED))
        runs[("R1C1", s)] = _charge(theta6, R6, model, table, theta6)
    model = CellModel(base)
    table = GainTable(LQDesign(model, IDENTIFIED))
    for s in th_scales:  # (b) theta: the slice (B_i) at a wrong theta
        runs[("theta", s)] = _charge(theta6, R6, model, table, theta6 * s)

    # the charge takes the first quarter hour; each parameter gets its profile and, as
    # the profiles lie within a fraction of a percent, its difference from the nominal one
    fig, ax = plots.panels(4, title="Optimal current in month six under parameter uncertainty (Fig. 6)",
                           height_per=1.75)
    rows, summary = [], {"month_six_capacity_Ah": 1.0 / (3600.0 * theta6), "month_six_R_ohm": R6}
    t_charge = max(float(r.time[np.nonzero(r["plant.I"] < 0)[0][-1]]) for r in runs.values())
    names = {"R1C1": "R1*C1", "theta": "theta"}
    for k, (param, scales) in enumerate((("R1C1", rc_scales), ("theta", th_scales))):
        times, currents = [], []
        nominal = runs[(param, 1.0)]
        for s in scales:
            r = runs[(param, s)]
            # the true value black, too small blue, too large red (darker further off)
            if s == 1.0:
                c = "k"
            elif s < 1.0:
                c = plots.plt.cm.Blues(0.45 + 0.55 * (1.0 - s) / (1.0 - min(scales)))
            else:
                c = plots.plt.cm.Reds(0.45 + 0.55 * (s - 1.0) / (max(scales) - 1.0))
            rate = -r["plant.I"] / NOMINAL.one_C_A
            label = f"{names[param]} x {s:g}" + (" (true value)" if s == 1.0 else "")
            ax[2 * k].plot(r.time / 60.0, rate, color=c, lw=1.0, label=label)
            n = min(len(r.time), len(nominal.time))
            diff = (nominal["plant.I"][:n] - r["plant.I"][:n]) / NOMINAL.one_C_A * 100.0
            ax[2 * k + 1].plot(r.time[:n] / 60.0, diff, color=c, lw=1.0, label=label)
            t_c = charge_time(r.time, r["plant.SOC"], 0.65, 0.90)
            cc = -r["plant.I"][(r["plant.SOC"] > 0.65) & (r["plant.SOC"] < 0.9)]
            times.append(t_c)
            currents.append(float(cc.mean()))
            rows.append([param, s, t_c, float(cc.mean()), float(r["plant.V_t"].max()), float(r["plant.T"].max())])
        summary[param] = {"scales": list(scales), "charge_time_065_090_s": times,
                          "mean_current_A": currents,
                          "charge_time_spread_pct": 100.0 * (max(times) - min(times)) / np.median(times),
                          "current_spread_pct": 100.0 * (max(currents) - min(currents)) / np.median(currents)}
        ax[2 * k].set_ylabel(f"({'ac'[k]}) charge\nrate [C]")
        ax[2 * k + 1].set_ylabel(f"({'bd'[k]}) minus the true\nmodel's [% of 1C]")
        plots.legend_above(ax[2 * k], ncol=len(scales), fontsize=7)
    ax[-1].set_xlabel("time [min]")
    ax[-1].set_xlim(-0.2, 1.05 * t_charge / 60.0)
    plots.save(fig, out / "fig6_uncertainty.png")
    header = ["parameter", "scale", "t(0.65->0.9) [s]", "mean current 0.65-0.9 [A]", "V_t max [V]", "T max [K]"]
    write_table(out / "uncertainty.csv", header, rows)
    write_summary(out, summary)
    write_report(out, "Optimal charging under parameter uncertainty (month six)", [
        ("Result", markdown_table(header, rows) +
         f"\n\nSpread of the 0.65->0.9 charge time: {summary['R1C1']['charge_time_spread_pct']:.2f} % over "
         f"R1*C1 x {min(rc_scales)}..{max(rc_scales)}, {summary['theta']['charge_time_spread_pct']:.2f} % over "
         f"theta x {min(th_scales)}..{max(th_scales)}.\n\n![fig6](fig6_uncertainty.png)"),
        ("Paper", "Fig. 6: the optimal profile is robust to uncertainty in R1*C1 (A matrix); uncertainty in "
                  "theta (B_i) changes the gains and the profile more."),
    ])
    return summary
