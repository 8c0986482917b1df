"""`cosim run foreign-plants`: the controller against five plant FMUs this project did not
write, each with the cell file ``cosim identify`` wrote for it (issue 11, acceptance).

Plants (``models/foreign/``, built with pythonfmu - or, for the C plant, the system C
compiler - into the output folder):

* ``ecm2rc``: the issue's two-RC LFP ECM (``ThermalEcm2RCVariant``: capacity -8 %, heat
  capacity +10 %, hA -10 %, Arrhenius R0, Prada2013 OCV; current positive on charge, degC);
* ``pybamm_lfp``: PyBaMM SPMe + lumped thermal, Prada2013 LFP at 1.1 Ah;
* ``nmc811``: NMC811|graphite-SiOx 5 Ah 21700 two-RC ECM (Chen2020 OCV, ORegan2022
  entropic coefficients; mA positive on discharge, mV, K);
* ``lfp_hyst``: an LFP two-RC ECM with OCV hysteresis (``LfpHysteresisEcm``: Plett's
  one-state model, M = 15 mV, gamma = 120; Prada2013 OCV, capacity +3 %; starts on its
  discharge branch; current positive on charge, degC, percent);
* ``lco_pouch``: a LiCoO2|graphite 2.28 Ah pouch cell (Ai2020 OCV, 3.0-4.2 V) written in C
  as an FMI 2.0 Model Exchange FMU only (``LcoPouchEcm.c``: the master integrates it), two
  RC pairs, steep ends beyond the window (80 / 60 V per unit of SOC); mA positive on
  charge, degC, coolant in degF, fault heat in mW, percent (issue 20, item 6).

Per plant: identification against the true parameters (the ``*_truth.toml`` sidecars,
never read by the controller); LQ and CC-CV charges from SOC 0.2 and 0.6 to 0.98 (end
SOC in the plant's true SOC, measured V_t max, reversals of the current's direction of
change); a 5 W fault at 10 min in LQ charges from SOC 0.2, 0.3 and 0.6 (detection delay,
T max, measured V_t min in Mode 2); the largest excursion of any identification
experiment's measured voltage beyond the window; fault-free noisy charges through
:mod:`cosim.sweep` (false alarms).
The controller is :class:`cosim.control.ChargeController` designed from the identified
cell file only (``CellModel(load_cell(path))``).

PyBaMM runs happen in a subprocess that leaves with ``os._exit`` (a crash at interpreter
exit was seen with PyBaMM inside an FMU).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from cosim.resources import models_dir
from cosim.testing.assertions import (
    DETECT_WITHIN_S,
    MAX_REVERSALS,
    SOC_TOLERANCE,
    V_MARGIN_MV,
    Figures,
    Limits,
    assert_fault_detected,
    assert_soc_reached,
    assert_temperature_below,
    assert_voltage_within,
    holds,
    reversal_indices,
)

#: the folder holding the ``cosim`` package (PYTHONPATH of the PyBaMM worker process)
ROOT = Path(__file__).resolve().parents[2]
FOREIGN = models_dir() / "foreign"

#: name -> (slave script, project files, port map, truth sidecar)
PLANTS = {
    "ecm2rc": (FOREIGN / "ecm2rc" / "ThermalEcm2RCVariant.py", (FOREIGN / "ecm2rc" / "ThermalEcm2RC.py",),
               FOREIGN / "ecm2rc" / "ThermalEcm2RCVariant.toml",
               FOREIGN / "ecm2rc" / "ThermalEcm2RCVariant_truth.toml"),
    "pybamm_lfp": (FOREIGN / "pybamm_lfp" / "PybammSPMeLFP.py", (),
                   FOREIGN / "pybamm_lfp" / "PybammSPMeLFP.toml",
                   FOREIGN / "pybamm_lfp" / "PybammSPMeLFP_truth.toml"),
    "nmc811": (FOREIGN / "nmc811" / "Nmc811Ecm.py", (), FOREIGN / "nmc811" / "Nmc811Ecm.toml",
               FOREIGN / "nmc811" / "Nmc811Ecm_truth.toml"),
    "lfp_hyst": (FOREIGN / "lfp_hyst" / "LfpHysteresisEcm.py", (),
                 FOREIGN / "lfp_hyst" / "LfpHysteresisEcm.toml",
                 FOREIGN / "lfp_hyst" / "LfpHysteresisEcm_truth.toml"),
    "lco_pouch": (FOREIGN / "lco_pouch" / "LcoPouchEcm.c", (),
                  FOREIGN / "lco_pouch" / "LcoPouchEcm.toml",
                  FOREIGN / "lco_pouch" / "LcoPouchEcm_truth.toml"),
}
#: acceptance bounds of issues 11 and 20 (those of the runs: cosim.testing's assertions;
#: reversals, and V_window_mV: no sample of any identification experiment beyond the
#: voltage window by more than this)
BOUNDS = {"capacity_rel": 0.01, "R0_rel": 0.05, "mCp_rel": 0.05, "hA_rel": 0.05, "ocv_rms_mV": 5.0,
          "soc_end_abs": SOC_TOLERANCE, "V_over_mV": V_MARGIN_MV, "detect_s": DETECT_WITHIN_S, "T_max_K": 323.15,
          "V_under_mV": V_MARGIN_MV, "reversals": MAX_REVERSALS, "V_window_mV": V_MARGIN_MV}
SOC_R = 0.98
T_FAULT, F_FAULT = 600.0, 5.0


def build_plant(name: str, dest: Path) -> Path:
    """The FMU of plant ``name`` built into folder ``dest`` (reused when present)."""
    from cosim.exchange.pfmu import build_fmu

    script, extra, _, _ = PLANTS[name]
    path = Path(dest) / f"{script.stem}.fmu"
    if not path.exists():
        build_fmu(script, path, project_files=list(extra))
    return path


def load_truth(name: str) -> dict:
    return tomllib.loads(PLANTS[name][3].read_text())["truth"]


def compare_to_truth(cell_path: str | os.PathLike, truth: dict) -> dict:
    """Identified cell file vs the plant's true parameters: relative errors of capacity,
    R0 (1 s resistance), m*cp, h*A; RMS error of the OCV [mV] on the identified SOC grid
    (SOC = 0..1 over the voltage window for both) and of dOCV/dT [mV/K]."""
    from cosim.cell import load_cell

    c = load_cell(cell_path)
    s = c.soc_table
    ocv_err = c.ocv_table_V - np.interp(s, truth["soc"], truth["ocv_V"])
    mu_err = c.mu_table_V_per_K * 1e3 - np.interp(s, truth["soc"], truth["dOCV_dT_mV_per_K"])
    return {
        "capacity_rel": c.capacity_C / truth["capacity_C"] - 1.0,
        "R0_rel": c.R0_ohm / truth["R0_ohm"] - 1.0,
        "mCp_rel": c.mCp_J_per_K / truth["mCp_J_per_K"] - 1.0,
        "hA_rel": c.hA_W_per_K / truth["hA_W_per_K"] - 1.0,
        "ocv_rms_mV": float(np.sqrt(np.mean(ocv_err ** 2)) * 1e3),
        "ocv_max_mV": float(np.abs(ocv_err).max() * 1e3),
        "mu_rms_mV_per_K": float(np.sqrt(np.mean(mu_err ** 2))),
    }


# ---- closed-loop runs ------------------------------------------------------------------------
_TABLES: dict = {}


def controller_for(cell_path, mode1: str, soc_r: float = SOC_R, **kw):
    """The charge controller designed from the cell file only (LQ table cached per file)."""
    from cosim.cell import load_cell
    from cosim.control import CellModel, ChargeController, GainTable, LQDesign

    key = str(Path(cell_path).resolve())
    if key not in _TABLES:
        model = CellModel(load_cell(cell_path))
        _TABLES[key] = (model, GainTable(LQDesign(model)))
    model, table = _TABLES[key]
    return ChargeController("charger", model=model, mode1=mode1, table=table if mode1 == "lq" else None,
                            soc_r=soc_r, c_rate=1.0, **kw), model


def _reversals(I: np.ndarray, resolution: float) -> int:
    """Reversals of the direction of change of the current (chatter) whose swing exceeds
    ``resolution`` [A] (:func:`cosim.testing.assertions.reversal_indices`)."""
    return len(reversal_indices(I, resolution))


def closed_loop(name: str, fmu, cell_path, mode1: str, soc0: float, t_end_s: float, *,
                fault_W: float = 0.0, fault_time_s: float = T_FAULT, sigma_V: float = 0.0,
                sigma_T: float = 0.0, noise_seed: int = 0, pmap=None) -> dict:
    """One run of plant ``name`` (port map ``pmap``, default the registry's) under the
    controller designed from ``cell_path``: a charge to SOC_R (stops when the charger is
    idle) or, with ``fault_W``, a fault run to ``t_end_s``. Measurements through
    :class:`cosim.sweep.runs.NoisySensor` when a sigma is given. Returns the figures (true
    SOC from the plant's SOC output; a charge's ``t_end_s`` is its charge time)."""
    from cosim.exchange.portmap import PlantMap, rest_start
    from cosim.master import System
    from cosim.sweep.runs import NoisySensor

    pm = PlantMap.load(PLANTS[name][2] if pmap is None else pmap)
    ctrl, model = controller_for(cell_path, mode1)
    s = System(1.0)
    mp = pm.instantiate(fmu, soc0=soc0, T0=model.T_ambient if pm.has("initial", "T") else None)
    s.add(mp.block)
    s.add(ctrl)
    noisy = sigma_V > 0 or sigma_T > 0
    if noisy:
        s.add(NoisySensor("sensor", noise_seed, sigma_V, sigma_T, int(t_end_s) + 2))
        mp.connect_output(s, "V_t", "sensor.V_t")
        mp.connect_output(s, "T", "sensor.T")
        s.connect("sensor.V_meas", "charger.V_t")
        s.connect("sensor.T_meas", "charger.T")
        mp.connect_input(s, "charger.I_cmd", "I")
        mp.connect_input(s, "charger.T_inf_cmd", "T_inf")
        s.connect("charger.I_cmd", "charger.I")
        rest_start(s, "charger")  # one rest step first, as connect_charger does
    else:
        mp.connect_charger(s)
    if fault_W:
        mp.at(s, fault_time_s, "f", fault_W)
    else:
        s.stop_when(lambda t, v: t > 10.0 and v["charger.I_cmd"] == 0.0 and v["charger.mode"] == 1.0,
                    name="charged")
    w0 = time.perf_counter()
    r = s.run(t_end_s, progress=False)
    wall = time.perf_counter() - w0
    t = r.time
    V, T, soc = (np.asarray(mp.signal(r, x)) for x in ("V_t", "T", "SOC"))
    V_meas = np.asarray(r["charger.V_t"])
    I = np.asarray(r["charger.I_cmd"])
    mode = np.asarray(r["charger.mode"])
    k2 = np.flatnonzero(mode == 2.0)
    t_det = float(t[k2[0]]) if k2.size else math.nan
    out = {"soc0": float(soc[0]), "soc_end": float(soc[-1]), "t_end_s": float(t[-1]),
           "stop": r.stop.name if r.stop else "t_end", "V_meas_max_V": float(V_meas.max()),
           "V_meas_min_V": float(V_meas.min()), "V_max_V": float(V.max()), "T_max_K": float(T.max()),
           "I_charge_max_A": float(-I.min()), "reversals": _reversals(I[mode == 1.0], 0.01 * model.one_C),
           "mode_max": float(mode.max()), "t_detect_s": t_det, "wall_s": wall,
           "V_limit_max_V": model.V_max, "V_limit_min_V": model.V_min,
           "f_hat_abs_max_W": float(np.abs(r["charger.f_hat"]).max())}
    if fault_W:
        out["detect_delay_s"] = t_det - fault_time_s if t_det >= fault_time_s else math.nan
        out["false_alarm"] = bool(k2.size) and t_det < fault_time_s
        after = t >= (t_det if k2.size else math.inf)
        out["V_meas_min_mode2_V"] = float(V_meas[after].min()) if after.any() else math.nan
    else:
        out["false_alarm"] = bool(k2.size)
    return out


def noisy_charge_run(params: dict, ctx) -> dict:
    """Sweep run function: a short fault-free noisy charge of plant ``params['plant']``
    (cell file ``params['cell']``, controller ``params['controller']``, from
    ``params['soc0']`` for ``params['t_end_s']``); returns ``false_alarm`` and figures."""
    name = str(params["plant"])
    r = closed_loop(name, ctx.fmu_path(name), params["cell"], str(params["controller"]),
                    float(params["soc0"]), float(params["t_end_s"]), sigma_V=float(params["sigma_V"]),
                    sigma_T=float(params["sigma_T"]), noise_seed=ctx.seed_int(0),
                    pmap=params.get("map") or None)
    return {"false_alarm": r["false_alarm"], "f_hat_abs_max_W": r["f_hat_abs_max_W"],
            "soc_end": r["soc_end"], "V_meas_max_V": r["V_meas_max_V"], "stop": r["stop"]}


def false_alarm_sweep(name: str, fmu: Path, cell_path: Path, out: Path, n: int = 100, *,
                      executor=None, workers: int | None = None, t_end_s: float = 300.0,
                      sigma_V: float = 1e-3, sigma_T: float = 0.1, pmap=None) -> dict:
    """``n`` noisy fault-free charges (random SOC0 in [0.2, 0.7], LQ or CC-CV) through
    :class:`cosim.sweep.Sweep`: count of false alarms and the largest |f_hat|."""
    from cosim.sweep import Sweep
    from cosim.sweep.space import Choice, Uniform

    space = {"plant": name, "cell": str(Path(cell_path).resolve()), "controller": Choice(["lq", "cccv"]),
             "soc0": Uniform(0.2, 0.7), "t_end_s": t_end_s, "sigma_V": sigma_V, "sigma_T": sigma_T,
             "map": "" if pmap is None else str(Path(pmap).resolve())}
    sw = Sweep("cosim.scenarios.foreign_plants:noisy_charge_run", space, n=n, seed=11,
               name=f"false-alarms-{name}", fmus={name: fmu})
    res = sw.run(out, executor=executor, workers=workers, progress=False, plots=False)
    ok = res.ok
    fa = [bool(r["result"]["false_alarm"]) for r in ok]
    return {"runs": len(res.records), "ok": len(ok), "failed": len(res.failed), "false_alarms": int(sum(fa)),
            "f_hat_abs_max_W": float(max(r["result"]["f_hat_abs_max_W"] for r in ok)) if ok else math.nan,
            "t_end_s": t_end_s, "sigma_V": sigma_V, "sigma_T": sigma_T}


# ---- the study ---------------------------------------------------------------------------------
CHARGES = [(m, s) for m in ("lq", "cccv") for s in (0.2, 0.6)]
#: start SOCs of the fault runs of issue 20 (the issue-11 run from 0.2 is kept as "fault")
FAULT_SOCS = (0.3, 0.6)


def plant_study(name: str, out: Path, *, n_false: int = 100, executor="serial",
                fault_end_s: float = T_FAULT + 1800.0, fmu: Path | None = None, pmap=None,
                truth: dict | None = None) -> dict:
    """Everything of the study for one plant; writes ``out/<name>/plant.json`` and returns it.
    A plant outside the registry (a test's) comes with its ``fmu``, port map ``pmap`` and
    ``truth`` (the format of the ``*_truth.toml`` sidecars)."""
    import warnings

    from cosim.exchange.identify import identify

    out = Path(out)
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    if fmu is None:
        fmu = build_plant(name, out / "fmus")
    fmu = Path(fmu)
    map_path = PLANTS[name][2] if pmap is None else pmap
    res: dict = {"plant": name, "fmu": fmu.name}
    w0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ident = identify(fmu, map_path, d / "cell.toml")
    res["identify"] = ident.summary()
    res["identify"]["warnings"] = list(ident.warnings)
    res["identification_error"] = compare_to_truth(ident.cell_path, load_truth(name) if truth is None else truth)
    res["charges"] = {f"{m}_{s}": closed_loop(name, fmu, ident.cell_path, m, s, 4 * 3600.0, pmap=pmap)
                      for m, s in CHARGES}
    res["fault"] = closed_loop(name, fmu, ident.cell_path, "lq", 0.2, fault_end_s, fault_W=F_FAULT, pmap=pmap)
    res["faults"] = {f"{s}": closed_loop(name, fmu, ident.cell_path, "lq", s, fault_end_s, fault_W=F_FAULT,
                                         pmap=pmap) for s in FAULT_SOCS}
    res["false_alarms"] = false_alarm_sweep(name, fmu, ident.cell_path, d / "false_alarms", n=n_false,
                                            executor=executor, pmap=pmap)
    res["checks"] = acceptance(res)
    res["wall_s"] = time.perf_counter() - w0
    (d / "plant.json").write_text(json.dumps(_json(res), indent=2) + "\n")
    return res


def _json(x):
    from .report import _jsonable
    return _jsonable(x)


def _figures(name: str, r: dict, fault_W: float | None = None) -> tuple[Figures, Limits]:
    """A run's figures (:func:`closed_loop`) for cosim.testing's assertions: the measured
    V_t extremes, with the controller's voltage window and the study's T bound."""
    t_det = r["t_detect_s"]  # NaN (in JSON: null) when never in Mode 2
    fig = Figures(plant=name, t_end_s=r["t_end_s"], soc_end=r["soc_end"], stop=r["stop"],
                  V_t_max_V=r["V_meas_max_V"], V_t_min_V=r["V_meas_min_V"], T_max_K=r["T_max_K"],
                  t_detect_s=None if t_det is None or math.isnan(t_det) else t_det,
                  fault_time_s=T_FAULT if fault_W else None, fault_W=fault_W)
    return fig, Limits(r["V_limit_min_V"], r["V_limit_max_V"], T_safe_max_K=BOUNDS["T_max_K"])


def _fault_checks(c: dict, res: dict, f: dict, label: str) -> None:
    b = BOUNDS
    fig, lim = _figures(res["plant"], f, F_FAULT)
    c[f"fault{label} detected within 60 s"] = holds(assert_fault_detected, fig, within_s=b["detect_s"])
    c[f"fault{label} T < 50 degC"] = holds(assert_temperature_below, fig, lim)
    c[f"fault{label} V_t >= V_min - {b['V_under_mV']:g} mV"] = holds(
        assert_voltage_within, fig, lim, margin_mV=b["V_under_mV"], upper=False)


def acceptance(res: dict) -> dict:
    """The acceptance checks of one plant's results (issues 11 and 20): name -> bool (the
    bounds of the runs: cosim.testing's assertions)."""
    b = BOUNDS
    e = res["identification_error"]
    c = {f"identification {k}": abs(e[k]) <= b[k] for k in ("capacity_rel", "R0_rel", "mCp_rel", "hA_rel")}
    c["identification ocv_rms_mV"] = e["ocv_rms_mV"] <= b["ocv_rms_mV"]
    idn = res["identify"]
    if "V_over_max_mV" in idn:
        c[f"identification V_t within the window +- {b['V_window_mV']:g} mV"] = (
            idn["V_over_max_mV"] <= b["V_window_mV"] and idn["V_under_min_mV"] <= b["V_window_mV"])
    for k, r in res["charges"].items():
        fig, lim = _figures(res["plant"], r)
        c[f"charge {k} ends within {b['soc_end_abs']} of {SOC_R}"] = holds(
            assert_soc_reached, fig, target=SOC_R, tol=b["soc_end_abs"])
        c[f"charge {k} V_t <= V_max + {b['V_over_mV']:g} mV"] = holds(
            assert_voltage_within, fig, lim, margin_mV=b["V_over_mV"], lower=False)
        c[f"charge {k} at most {b['reversals']} reversals"] = r["reversals"] <= b["reversals"]
    _fault_checks(c, res, res["fault"], "")
    for s0, f in res.get("faults", {}).items():
        _fault_checks(c, res, f, f" from {s0}")
    fa = res["false_alarms"]
    c[f"no false alarm in {fa['runs']} noisy charges"] = fa["ok"] == fa["runs"] and fa["false_alarms"] == 0
    return c


def _pybamm_subprocess(out: Path, n_false: int) -> dict:
    """plant_study("pybamm_lfp") in a fresh interpreter that leaves with os._exit."""
    env = dict(os.environ, PYBAMM_DISABLE_TELEMETRY="true")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    path = Path(out) / "pybamm_lfp" / "plant.json"
    if path.exists():
        path.unlink()  # a worker that fails must not leave an earlier run's results in place
    proc = subprocess.run([sys.executable, "-m", "cosim.scenarios.foreign_plants", "--worker", "pybamm_lfp",
                           str(Path(out).resolve()), str(n_false)], check=False, capture_output=True,
                          text=True, env=env)
    if not path.exists():
        raise RuntimeError(f"the PyBaMM study worker wrote no results (exit {proc.returncode}):\n"
                           f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(path.read_text())


TABLE_HEADER = ["plant", "Q err [%]", "R0 err [%]", "mCp err [%]", "hA err [%]", "OCV RMS [mV]",
                "identify V_t beyond window [mV]",
                "LQ 0.2", "LQ 0.6", "CCCV 0.2", "CCCV 0.6", "V_t max - V_max [mV]", "reversals (max)", "detect [s]",
                "T max [degC]", "V_t min - V_min [mV]", "Mode 2 V_t min - V_min from 0.3 [mV]",
                "Mode 2 V_t min - V_min from 0.6 [mV]", "false alarms", "identify [s]", "pass"]


def _mode2_margin_mV(f: dict | None) -> float:
    """Measured V_t min in Mode 2 minus V_min [mV] of a fault run (nan if absent)."""
    if f is None or not math.isfinite(f.get("V_meas_min_mode2_V", math.nan)):
        return math.nan
    return (f["V_meas_min_mode2_V"] - f["V_limit_min_V"]) * 1e3


def table_rows(plants: dict) -> list[list]:
    rows = []
    for name, r in plants.items():
        e, ch, f, fa = r["identification_error"], r["charges"], r["fault"], r["false_alarms"]
        fs = [f] + list(r.get("faults", {}).values())
        idn = r["identify"]
        beyond = (max(idn["V_over_max_mV"], idn["V_under_min_mV"]) if "V_over_max_mV" in idn else math.nan)
        rows.append([name, e["capacity_rel"] * 100, e["R0_rel"] * 100, e["mCp_rel"] * 100, e["hA_rel"] * 100,
                     e["ocv_rms_mV"], beyond] + [round(ch[f"{m}_{s}"]["soc_end"], 4) for m, s in CHARGES] +
                    [max((c["V_meas_max_V"] - c["V_limit_max_V"]) * 1e3 for c in ch.values()),
                     max(c["reversals"] for c in ch.values()), max(x["detect_delay_s"] for x in fs),
                     max(x["T_max_K"] for x in fs) - 273.15,
                     min((x["V_meas_min_V"] - x["V_limit_min_V"]) * 1e3 for x in fs)] +
                    [_mode2_margin_mV(r.get("faults", {}).get(f"{s}")) for s in FAULT_SOCS] +
                    [f"{fa['false_alarms']}/{fa['runs']}", r["identify"]["wall_s"],
                     "yes" if all(r["checks"].values()) else "NO"])
    return rows


def run(out: Path, quick: bool = False) -> dict:
    """The study into ``out``; ``quick`` leaves out the PyBaMM plant (minutes of runs)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plants = {}
    for name in PLANTS:
        if name == "pybamm_lfp":
            if quick:
                continue
            plants[name] = _pybamm_subprocess(out, 100)
        else:
            plants[name] = plant_study(name, out)
    return write_study(out, plants, quick)


def write_study(out: Path, plants: dict, quick: bool) -> dict:
    """summary.json, foreign_plants.csv and report.md of the per-plant results ``plants``
    (name -> :func:`plant_study` result) into ``out``; returns the summary."""
    from .report import markdown_table, write_report, write_summary, write_table

    out = Path(out)
    failed = {n: [k for k, ok in r["checks"].items() if not ok] for n, r in plants.items()}
    summary = {"plants": plants, "bounds": BOUNDS, "soc_target": SOC_R, "fault_W": F_FAULT,
               "fault_time_s": T_FAULT, "failed_checks": failed,
               "all_pass": not any(failed.values()), "quick": quick}
    write_summary(out, summary)
    rows = table_rows(plants)
    write_table(out / "foreign_plants.csv", TABLE_HEADER, rows)
    body = markdown_table(TABLE_HEADER, rows)
    fails = "\n".join(f"* {n}: {', '.join(v)}" for n, v in failed.items() if v) or "none"
    count = {2: "two", 3: "three", 4: "four", 5: "five"}.get(len(plants), str(len(plants)))
    write_report(out, f"The controller against {count} foreign plants, each with its identified cell file", [
        ("Result", body),
        ("What is measured", (
            "Per plant: `cosim identify` (C/20 capacity and pseudo-OCV, 1C pulses, heater and coolant "
            "steps, rest voltages at two temperatures, OCV hysteresis from rest voltages after a charge "
            "and after a discharge) against the plant's true parameters "
            "(`models/foreign/*/*_truth.toml`; the controller never reads them); LQ and CC-CV (1C) "
            f"charges from SOC 0.2 and 0.6 to {SOC_R} with the controller designed from the identified "
            "cell file only (end SOC is the plant's true SOC; V_t max is the measured terminal voltage "
            "over the four charges; reversals: of the current's direction of change in Mode 1, swings "
            "above 1 % of 1C, the most of the four charges); "
            f"LQ charges from 0.2, 0.3 and 0.6 with a {F_FAULT:g} W fault at "
            f"{T_FAULT / 60:.0f} min (detection delay, T max and V_t min - V_min: the worst of the three; "
            "the measured V_t min in Mode 2 from 0.3 and 0.6 on their own); "
            "identify V_t beyond window: the largest distance of any measured voltage of any "
            "identification experiment outside [V_min, V_max] (negative: inside); "
            "fault-free charges with sensor noise (1 mV, 0.1 K), 300 s each from a random SOC in "
            "[0.2, 0.7], LQ or CC-CV, through `cosim.sweep` (false alarms = Mode 2 entered).")),
        ("Bounds (issues 11 and 20)", ", ".join(f"{k} {v}" for k, v in BOUNDS.items())),
        ("Failed checks", fails),
    ])
    return summary


if __name__ == "__main__" and len(sys.argv) == 5 and sys.argv[1] == "--worker":
    try:
        plant_study(sys.argv[2], Path(sys.argv[3]), n_false=int(sys.argv[4]))
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
