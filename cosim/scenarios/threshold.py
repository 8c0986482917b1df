"""``cosim run threshold``: the fault threshold f_th from Monte-Carlo no-fault runs
(Sec. 3.1: "f_th can be designed ... from Monte-Carlo simulations"), then its false-alarm
rate and the detection delays of 2, 3 and 5 W faults, against the paper's f_th = 2 W.

Runs go through :class:`cosim.sweep.Sweep` (local worker processes; per-run records in
``out/<sweep>/runs/``, a rerun into the same folder skips finished runs). Each run is
:func:`threshold_run`: one LQ charge of the plant FMU under the full charge-controller
stack with

* **parameter uncertainty** of the plant against the controller's nominal model, uniform:
  series resistance R0 and capacity +-10 %, heat-transfer coefficient h (so hA) +-10 %,
  mass m (so mCp) +-5 %, RC time constant R1 C1 +-10 %; initial SOC drawn too (the
  estimator starts from the OCV of the first sample, as a charger does);
* **sensor noise**: white Gaussian, 0.1 K on T and 1 mV on V_t (own seed per run).

The decision maker is disabled in these runs (f_th = inf): before its first crossing of
a threshold, the closed loop with that threshold is the same run, so the first time
f_hat exceeds a threshold *is* the detection (or false-alarm) time at that threshold, and
one run serves every threshold.

Procedure
---------
1. **Calibration**: ``N_CAL`` (200) no-fault charges SOC ~0.6 -> 0.9 and a short rest.
   Statistic per run: the largest f_hat after the observer's start-up (t >= 60 s).
   **Rule**: f_th = ``MARGIN`` (1.5) x the largest of these maxima over all runs, rounded
   up to 0.05 W. (The 99th percentile of the maxima is reported beside it.)
2. **Validation** (independent seeds, other operating points): ``N_VAL`` full charges
   from SOC 0.3-0.5 to 0.98 (constant-voltage end included) and 10 min rest. False-alarm
   rate = fraction of runs in which f_hat exceeds the threshold after 60 s; also per hour.
3. **Detection**: faults of 2, 3, 5 W (``N_FAULT`` runs each, the same parameter draws
   for the three sizes) starting at a random time during the 0.6 -> 0.9 charge; detection
   delay = first crossing after the onset, within ``WINDOW_S``; at the chosen f_th and at
   2 W. A run whose f_hat crosses before the onset counts as a false alarm, not a delay.
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

from .. import plots
from ..cell import NOMINAL
from ..sweep import Seed, Sweep, Uniform, project_fmus
from . import faults
from .report import PAPER, markdown_table, write_report, write_summary, write_table

N_CAL, N_VAL, N_FAULT = 200, 100, 30
N_CAL_QUICK, N_VAL_QUICK, N_FAULT_QUICK = 8, 4, 3
MARGIN = 1.5  # f_th = MARGIN * max over the calibration runs of max f_hat
ROUND_W = 0.05  # f_th rounded up to this step [W]
SETTLE_S = 60.0  # observer start-up excluded from the statistics [s]
WINDOW_S = 300.0  # detection window after the fault onset [s]
CAL_T_END_S = 1000.0  # calibration charge 0.6 -> 0.9 and rest [s]
VAL_T_END_S = 2400.0  # validation charge 0.3-0.5 -> 0.98 and rest [s]
FAULTS_W = (2.0, 3.0, 5.0)
F_TH_PAPER_W = PAPER["threshold"]["f_th_W"]
SEED_CAL, SEED_VAL, SEED_FAULT = 101, 202, 303
FMU_NAME = "Battery.fmu"

#: parameter uncertainty of the plant (scale factors on the nominal values)
UNCERTAINTY = {
    "R0_scale": Uniform(0.9, 1.1),
    "capacity_scale": Uniform(0.9, 1.1),
    "h_scale": Uniform(0.9, 1.1),
    "m_scale": Uniform(0.95, 1.05),
    "tau_RC_scale": Uniform(0.9, 1.1),
    "noise_seed": Seed(),
}

#: parameters of :func:`threshold_run` and their defaults
RUN_DEFAULTS = {
    "soc0": 0.6, "soc_r": 0.9, "t_end_s": 1000.0, "R0_scale": 1.0, "capacity_scale": 1.0,
    "h_scale": 1.0, "m_scale": 1.0, "tau_RC_scale": 1.0, "noise_seed": 0,
    "sigma_V": faults.SIGMA_V_V, "sigma_T": faults.SIGMA_T_K,
    "fault_W": 0.0, "t_fault_s": 300.0, "window_s": WINDOW_S, "settle_s": SETTLE_S,
    "f_th_W": F_TH_PAPER_W, "f_th_paper_W": F_TH_PAPER_W,
}


def _first_crossing(t: np.ndarray, f_hat: np.ndarray, level: float, t_from: float,
                    t_to: float) -> float | None:
    m = (t >= t_from) & (t <= t_to) & (f_hat > level)
    k = np.nonzero(m)[0]
    return float(t[k[0]]) if len(k) else None


def threshold_run(params: dict, ctx=None) -> dict:
    """One Monte-Carlo charge (see the module docstring); ``params`` as
    :data:`RUN_DEFAULTS`. Returns per-run scalars:

    ``f_hat_max_W``/``f_hat_min_W``: extremes of f_hat from ``settle_s`` to the fault
    onset (the whole run without fault); ``t_f_hat_max_s``; ``soc_end``, ``T_max_K``;
    with a fault: ``delay_f_th_s`` / ``delay_paper_s`` (first crossing of ``f_th_W`` /
    ``f_th_paper_W`` after the onset minus the onset, None if none within
    ``window_s``), ``f_hat_mean_fault_W`` (mean over the last half of the window).
    """
    unknown = sorted(set(params) - set(RUN_DEFAULTS))
    if unknown:
        raise ValueError(f"threshold_run: unknown parameters {unknown}")
    p = {**RUN_DEFAULTS, **params}
    fmu = ctx.fmu_path(FMU_NAME) if ctx is not None and FMU_NAME in ctx.fmu_names else None
    fault = float(p["fault_W"])
    t_on = float(round(p["t_fault_s"]))  # on the 1 s grid
    t_end = float(p["t_end_s"]) if not fault else t_on + float(p["window_s"])
    plant_start = {"h": NOMINAL.h_W_per_m2K * p["h_scale"], "m": NOMINAL.mass_kg * p["m_scale"],
                   "tau_RC": NOMINAL.tau_RC_s * p["tau_RC_scale"]}
    system = faults.build_system(
        soc0=p["soc0"], fault_W=fault, t_fault_s=t_on, seed=int(p["noise_seed"]),
        theta=NOMINAL.theta0 / p["capacity_scale"], R=NOMINAL.R0_ohm * p["R0_scale"],
        plant_start=plant_start, soc_stop=None, fmu=fmu,
        signals=["plant.SOC", "plant.T", "charger.f_hat"], soc_r=p["soc_r"], f_th=math.inf)
    sensor = system["sensor"]
    sensor.sigma_V, sensor.sigma_T = float(p["sigma_V"]), float(p["sigma_T"])
    r = system.run(float(math.floor(t_end)))
    t, f_hat = r.time, r["charger.f_hat"]
    quiet = (t >= p["settle_s"]) & (t < (t_on if fault else math.inf))
    k = int(np.argmax(np.where(quiet, f_hat, -np.inf)))
    out = {
        "f_hat_max_W": float(f_hat[quiet].max()),
        "f_hat_min_W": float(f_hat[quiet].min()),
        "t_f_hat_max_s": float(t[k]),
        "soc_end": r.final("plant.SOC"),
        "T_max_K": float(r["plant.T"].max()),
    }
    if fault:
        t_hi = t_on + float(p["window_s"])
        for key, level in (("delay_f_th_s", p["f_th_W"]), ("delay_paper_s", p["f_th_paper_W"])):
            tc = _first_crossing(t, f_hat, level, t_on, t_hi)
            out[key] = None if tc is None else tc - t_on
        late = (t >= t_on + 0.5 * float(p["window_s"])) & (t <= t_hi)
        out["f_hat_mean_fault_W"] = float(f_hat[late].mean())
    return out


def _sweep(out: Path, name: str, space: dict, seed: int, n: int, executor) -> tuple:
    t0 = time.perf_counter()
    sweep = Sweep(threshold_run, space, seed=seed, n=n, name=name, fmus=project_fmus())
    res = sweep.run(out / name, executor, plots=False, progress=False)
    if res.failed:
        raise RuntimeError(f"threshold study: {len(res.failed)} runs of {name} failed, first: "
                           f"{res.failed[0]['error']}")
    return res, time.perf_counter() - t0


def _fmt(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.0f}"


def _delay_stats(d: np.ndarray) -> dict:
    """{n, detected, rate, median/p90/max delay [s]} of delays (NaN = not detected)."""
    ok = d[np.isfinite(d)]
    return {"n": int(len(d)), "detected": int(len(ok)),
            "detection_rate": float(len(ok) / len(d)) if len(d) else math.nan,
            "delay_median_s": float(np.median(ok)) if len(ok) else math.nan,
            "delay_p90_s": float(np.percentile(ok, 90)) if len(ok) else math.nan,
            "delay_max_s": float(ok.max()) if len(ok) else math.nan}


def _warm_worker() -> None:
    """Pool initializer: build the LQ gain table once per worker process."""
    faults.gain_table()


def run(out: Path, quick: bool = False, workers: int | None = None, executor=None) -> dict:
    """Calibrate f_th, validate it, measure detection delays; see the module docstring.

    The three sweeps share one pool of ``workers`` local processes (default: the usable
    cores), started once with the gain table built in each; ``executor`` overrides it
    (anything :meth:`cosim.sweep.Sweep.run` accepts: "serial", a Dask client...)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pool = None
    if executor is None:
        n = workers or len(os.sched_getaffinity(0))
        pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"),
                                      initializer=_warm_worker)
        executor = pool
    try:
        return _run(out, quick, executor)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _run(out: Path, quick: bool, executor) -> dict:
    n_cal, n_val, n_fault = (N_CAL_QUICK, N_VAL_QUICK, N_FAULT_QUICK) if quick else (N_CAL, N_VAL, N_FAULT)
    wall, executed = {}, {}

    # 1. calibration ------------------------------------------------------------------
    cal_space = {**UNCERTAINTY, "soc0": Uniform(0.55, 0.65), "soc_r": 0.9, "t_end_s": CAL_T_END_S}
    cal, wall["calibration_s"] = _sweep(out, "calibration", cal_space, SEED_CAL, n_cal, executor)
    cal_max = cal.column("f_hat_max_W")
    f_max = float(cal_max.max())
    f_th = round(math.ceil(MARGIN * f_max / ROUND_W - 1e-9) * ROUND_W, 10)

    # 2. validation --------------------------------------------------------------------
    val_space = {**UNCERTAINTY, "soc0": Uniform(0.3, 0.5), "soc_r": 0.98, "t_end_s": VAL_T_END_S}
    val, wall["validation_s"] = _sweep(out, "validation", val_space, SEED_VAL, n_val, executor)
    val_max = val.column("f_hat_max_W")
    hours = (VAL_T_END_S - SETTLE_S) * len(val_max) / 3600.0

    def false_alarms(level):
        return int(np.sum(val_max > level))

    # 3. detection ---------------------------------------------------------------------
    det_space = {**UNCERTAINTY, "soc0": Uniform(0.55, 0.65), "soc_r": 0.9,
                 "fault_W": list(FAULTS_W), "t_fault_s": Uniform(120.0, 480.0),
                 "window_s": WINDOW_S, "f_th_W": f_th, "f_th_paper_W": F_TH_PAPER_W}
    det, wall["detection_s"] = _sweep(out, "detection", det_space, SEED_FAULT, n_fault, executor)
    executed = {k: {"executed": r.n_executed, "skipped": r.n_skipped}
                for k, r in (("calibration", cal), ("validation", val), ("detection", det))}
    fW = det.column("fault_W")
    pre_alarm = det.column("f_hat_max_W")
    delays = {}
    rows = []
    for f in FAULTS_W:
        sel = fW == f
        delays[f"{f:g}W"] = {}
        for key, level, col in (("f_th", f_th, "delay_f_th_s"), ("paper", F_TH_PAPER_W, "delay_paper_s")):
            d = det.column(col)[sel]
            st = _delay_stats(d)
            st["false_alarms_before_onset"] = int(np.sum(pre_alarm[sel] > level))
            st["first_order_delay_s"] = (faults.OBSERVER.tau * math.log(f / (f - level))
                                         if f > level else math.inf)
            delays[f"{f:g}W"][key] = st
            rows.append([f, key, level, st["n"], st["detected"], st["delay_median_s"],
                         st["delay_p90_s"], st["delay_max_s"], st["first_order_delay_s"]])
    write_table(out / "detection_delays.csv",
                ["fault_W", "threshold", "f_th_W", "n", "detected", "delay_median_s",
                 "delay_p90_s", "delay_max_s", "first_order_delay_s"], rows)

    summary = {
        "f_th_W": f_th, "f_th_paper_W": F_TH_PAPER_W,
        "rule": f"f_th = {MARGIN:g} x max over {n_cal} no-fault runs of max f_hat (t >= {SETTLE_S:g} s), "
                f"rounded up to {ROUND_W:g} W",
        "n_calibration": int(len(cal_max)), "n_validation": int(len(val_max)),
        "n_fault_runs_per_size": n_fault,
        "f_hat_max_calibration_W": f_max,
        "f_hat_max_p99_calibration_W": float(np.percentile(cal_max, 99)),
        "f_hat_max_median_calibration_W": float(np.median(cal_max)),
        "f_hat_min_calibration_W": float(cal.column("f_hat_min_W").min()),
        "f_hat_max_validation_W": float(val_max.max()),
        "false_alarm_rate": false_alarms(f_th) / len(val_max),
        "false_alarm_rate_paper": false_alarms(F_TH_PAPER_W) / len(val_max),
        "false_alarms_calibration": int(np.sum(cal_max > f_th)),
        "false_alarms_per_hour": false_alarms(f_th) / hours,
        "validation_hours": hours,
        "detection": delays,
        "detect_delay_s": {k: v["f_th"]["delay_median_s"] for k, v in delays.items()},
        "detect_delay_paper_s": {k: v["paper"]["delay_median_s"] for k, v in delays.items()},
        "uncertainty": {k: v.spec() for k, v in UNCERTAINTY.items() if k != "noise_seed"},
        "sensor_noise": {"sigma_T_K": faults.SIGMA_T_K, "sigma_V_V": faults.SIGMA_V_V},
        "wall_time_s": wall,
        "runs_executed": executed,  # a rerun into the same folder skips finished runs
    }
    write_summary(out, summary)

    # figure ---------------------------------------------------------------------------
    fig, ax = plots.panels(2, title="Fault threshold from Monte-Carlo runs", sharex=False,
                           height_per=2.6)
    bins = np.linspace(0.0, max(F_TH_PAPER_W, f_th, float(val_max.max())) * 1.05, 150)
    ax[0].hist(cal_max, bins=bins, alpha=0.6, label=f"calibration ({len(cal_max)} charges 0.6->0.9)")
    ax[0].hist(val_max, bins=bins, alpha=0.6, label=f"validation ({len(val_max)} charges 0.3-0.5->0.98)")
    ax[0].axvline(f_th, color="tab:green", lw=1.5, label=f"chosen f_th = {f_th:.2f} W")
    ax[0].axvline(F_TH_PAPER_W, color="k", ls="--", lw=1.0, label=f"paper f_th = {F_TH_PAPER_W:g} W")
    ax[0].set_xlabel("max f_hat per no-fault run (t >= 60 s) [W]")
    ax[0].set_ylabel("runs")
    ax[0].legend(fontsize=7)
    # one group per fault size; in it the delays with the chosen threshold (green) and
    # with the paper's (black), each run a dot
    rules = (("f_th", "delay_f_th_s", "tab:green", f"detected with the chosen f_th = {f_th:.2f} W"),
             ("paper", "delay_paper_s", "k", f"detected with the paper's f_th = {F_TH_PAPER_W:g} W"))
    for i, f in enumerate(FAULTS_W):
        for j, (key, col, color, label) in enumerate(rules):
            d = det.column(col)[fW == f]
            x = 3 * i + j
            ok = d[np.isfinite(d)]
            ax[1].scatter(np.full(len(ok), x) + np.linspace(-0.2, 0.2, len(ok)), ok, s=8,
                          color=color, label=label if i == 0 else None)
            n_miss = int(np.sum(~np.isfinite(d)))
            if n_miss:
                ax[1].annotate(f"{n_miss} not\ndetected", (x, WINDOW_S), fontsize=6, ha="center",
                               va="top")
    ax[1].set_xticks([3 * i + 0.5 for i in range(len(FAULTS_W))],
                     [f"{f:g} W fault ({len(det.column('delay_f_th_s')[fW == f])} runs)" for f in FAULTS_W],
                     fontsize=8)
    ax[1].set_xlim(-0.8, 3 * len(FAULTS_W) - 1.2)
    ax[1].set_ylabel("detection delay [s]")
    ax[1].set_ylim(0.0, WINDOW_S * 1.05)
    plots.limit_line(ax[1], 60.0, "60 s: the detection bound the foreign-plants study checks", color="grey")
    ax[1].legend(fontsize=7, loc="upper right")
    plots.save(fig, out / "threshold.png")

    # report ---------------------------------------------------------------------------
    obs = faults.OBSERVER
    d2, d5 = delays["2W"], delays["5W"]
    rows = []
    for f in FAULTS_W:
        for key, level in (("f_th", f_th), ("paper", F_TH_PAPER_W)):
            st = delays[f"{f:g}W"][key]
            rows.append([f"{f:g}", f"{level:.2f}", f"{st['detected']}/{st['n']}",
                         st["delay_median_s"], st["delay_p90_s"], st["delay_max_s"],
                         st["first_order_delay_s"], st["false_alarms_before_onset"]])
    det_table = markdown_table(["fault [W]", "f_th [W]", "detected in 300 s", "median delay [s]",
                                "p90 [s]", "max [s]", "tau ln(f/(f-f_th)) [s]",
                                "alarms before onset"], rows)
    fa = markdown_table(["threshold", "false alarms, validation", "per hour", "calibration"], [
        [f"chosen {f_th:.2f} W", f"{false_alarms(f_th)}/{len(val_max)}",
         summary["false_alarms_per_hour"], f"{summary['false_alarms_calibration']}/{len(cal_max)}"],
        [f"paper {F_TH_PAPER_W:g} W", f"{false_alarms(F_TH_PAPER_W)}/{len(val_max)}",
         false_alarms(F_TH_PAPER_W) / hours, f"{int(np.sum(cal_max > F_TH_PAPER_W))}/{len(cal_max)}"]])
    stats = markdown_table(["no-fault statistic", "value [W]"], [
        ["max f_hat, calibration (max over runs)", f_max],
        ["99th percentile of the per-run maxima", summary["f_hat_max_p99_calibration_W"]],
        ["median of the per-run maxima", summary["f_hat_max_median_calibration_W"]],
        ["min f_hat, calibration", summary["f_hat_min_calibration_W"]],
        ["max f_hat, validation", summary["f_hat_max_validation_W"]]])
    write_report(out, "Fault threshold f_th from Monte-Carlo runs", [
        ("Setup", (
            f"Plant FMU with the whole charge-controller stack. Uncertainty of the plant against "
            f"the controller's nominal model (uniform): R0 and capacity +-10 %, h +-10 %, m +-5 %, "
            f"R1C1 +-10 %; sensor noise {faults.SIGMA_T_K} K on T, {faults.SIGMA_V_V * 1e3:g} mV on V_t. "
            f"Calibration: {len(cal_max)} no-fault LQ charges SOC 0.55-0.65 -> 0.9 ({CAL_T_END_S:g} s). Rule: "
            f"{summary['rule']}. Validation: {len(val_max)} independent full charges SOC 0.3-0.5 "
            f"-> 0.98 and rest ({VAL_T_END_S:g} s). Detection: {n_fault} runs per fault size, onset uniform in "
            f"120-480 s, window {WINDOW_S:g} s. Runs through cosim.sweep (local processes); wall "
            f"times [s]: " + ", ".join(f"{k} {v:.1f}" for k, v in wall.items()) + " (runs executed/"
            "skipped as already finished: " + ", ".join(
                f"{k} {v['executed']}/{v['skipped']}" for k, v in executed.items()) + ").")),
        ("Threshold", f"Chosen **f_th = {f_th:.2f} W** (paper: {F_TH_PAPER_W:g} W).\n\n" + stats
         + "\n\n" + fa),
        ("Detection delays", det_table + "\n\n![threshold](threshold.png)"),
        ("Paper", (
            f"Sec. 3.1 says f_th can be tuned from Monte-Carlo no-fault data; Sec. 4.3 uses "
            f"f_th = {F_TH_PAPER_W:g} W and f_lim = {PAPER['threshold']['f_lim_W']:g} W without "
            f"saying how. With this observer (L_T = {obs.L_T:g} W, tau = {obs.tau:g} s, boundary "
            f"layer {obs.phi:g} K) and {faults.SIGMA_T_K} K noise the no-fault f_hat stays below "
            f"{max(f_max, summary['f_hat_max_validation_W']):.2f} W in all {len(cal_max) + len(val_max)} "
            f"runs, so the data support a threshold of {f_th:.2f} W: detection of a 5 W fault in "
            f"{_fmt(d5['f_th']['delay_median_s'])} s instead of {_fmt(d5['paper']['delay_median_s'])} s "
            f"(median), and a 2 W fault in {_fmt(d2['f_th']['delay_median_s'])} s, which the "
            f"paper's 2 W threshold detects in {d2['paper']['detected']}/{d2['paper']['n']} runs "
            f"within {WINDOW_S:g} s, after a median {_fmt(d2['paper']['delay_median_s'])} s: in the "
            f"boundary layer the estimate settles {100 * obs.hA / (obs.L_over_phi + obs.hA):.1f} % "
            "below f (L_T/phi against hA), so f = f_th is crossed by noise only.")),
        ("Limitations", (
            f"No false alarm in {len(val_max)} validation runs ({hours:.0f} h) bounds the rate by "
            f"about 3/{len(val_max)} per charge (95 %, rule of three), not a measured rate. The plant "
            "and the controller share the OCV and entropy tables and the lumped thermal model, "
            "so the uncertainty here is parametric (R0, capacity, hA, mCp, R1C1) plus white noise: "
            "the no-fault f_hat is dominated by the noise. A real cell adds model-structure error "
            "(core-surface temperature gradient, sensor bias and lag, temperature-dependent R, "
            "table error), which would raise the threshold.")),
    ])
    return summary
