"""`cosim run aging-pybamm`: every charger in the loop with a physics-based aging truth.

The plant is the PyBaMM cell of :mod:`cosim.aging.pybamm_truth` (OKane2022 LG M50 5 Ah,
SPM with solvent-diffusion-limited SEI, partially reversible lithium plating and a
lumped thermal model), stepped in-process by the master at 1 s. Each charger is
designed from the cell file ``cosim/data/okane2022_lgm50_5ah.toml`` (characterised from
the PyBaMM cell by :mod:`cosim.aging.pybamm_cellfile`; the charger never reads PyBaMM's
parameters) and drives the cell for ``CYCLES`` fast-charge cycles, continuously:

    charge SOC 0.1 -> 0.8 with the charger under test (the test bench ends the charge at
    the bench's SOC 0.8 or when the charger goes idle), then the drive-cycle discharge
    of :mod:`cosim.scenarios.cycling` (scaled to this cell's 1C) back to SOC 0.1, at once
    again; ambient and coolant at 25 degC, free convection (the parameter set's h).

The chargers (:data:`PROTOCOLS`, data: add one with one line): CC-CV 0.5C / 1C / 2C
(``ChargeController(mode1="cccv")``), the paper's LQ (``mode1="lq"``, the default 1.45C
design for this cell, no aging terms: none are identified for this cell, and the
issue measured that they change the gains by < 1e-3). Both have the whole stack:
estimator (seeded each cycle with its estimates at the end of the last one), fault
observer, decision maker, Mode 2 and every limit (V, I, T on the measured signals).
A "session" charger (a class with ``make_stack``/``plug_in``/``wake``/``depart``/
``end_cycle``, like the health-aware charger of branch ``health``) is driven through
the same cycle: plugged in at each charge start with "departure when charged".

Two truths, the same histories. After each cycle the blast-lite truth
(:class:`cosim.aging.truth.TrueAging`, NREL's LFP|graphite model) is updated with that
cycle's SOC and temperature samples of the PyBaMM cell: the two truths see exactly the
same usage, and their rankings of the chargers are compared. They model different
chemistries and mechanisms (blast-lite: empirical calendar + cycling laws of an LFP
cell; PyBaMM: SEI growth and plating of an NMC811 cell), so only the rankings and the
direction of the effects compare, not the numbers.

Sweep: one run per protocol (:func:`protocol_run`, :mod:`cosim.sweep`; local processes,
or a Dask scheduler given by ``$COSIM_DASK_SCHEDULER``); each finished run is persisted
at once by the sweep, and inside a run a checkpoint after every cycle (cell state, BMS
memory, blast-lite state, the rows so far) lets a rerun resume where a crash stopped it.

Outputs (``results/aging-pybamm/``): ``summary.json``, ``report.md``, ``cycles_<protocol>.csv``
(one row per cycle), ``ranking.csv``, figures (capacity vs cycle, plating vs SEI, the
charge currents). Units SI inside (A, V, K, s); charges in Ah where named so.
"""
from __future__ import annotations

import dataclasses
import functools
import importlib
import json
import math
import os
import pickle
import shutil
import time
from pathlib import Path

import numpy as np

from .. import plots
from ..cell import AgingCoefficients
from .common import charge_time
from .cycling import PHASE_CHARGE, PHASE_DONE, Cycler
from .report import markdown_table, write_report, write_summary, write_table

SOC_LO, SOC_HI = 0.1, 0.8
AMBIENT_K = 298.15
CYCLES, QUICK_CYCLES = 100, 3
#: a cycle that has not ended after this long is an error [s]
CYCLE_MAX_S = 10 * 3600.0
CELL_FILE_NAME = "okane2022_lgm50_5ah.toml"
#: sampling of the charge profiles kept for the figures [s]
PROFILE_EVERY_S = 5

#: the chargers under test: key -> label (legends) and how to build it. "mode1"/"c_rate":
#: a ChargeController stack; "session": "module:Class" of a session charger built as
#: Class(model) (interface of cosim.control.session on branch health).
PROTOCOLS: dict[str, dict] = {
    "cccv_0.5C": {"label": "CC-CV 0.5C", "mode1": "cccv", "c_rate": 0.5},
    "cccv_1C": {"label": "CC-CV 1C", "mode1": "cccv", "c_rate": 1.0},
    "cccv_2C": {"label": "CC-CV 2C", "mode1": "cccv", "c_rate": 2.0},
    "lq": {"label": "LQ optimal", "mode1": "lq"},
    # "health_aware": {"label": "health-aware", "session": "cosim.control.health_aware:HealthAwareCharger"},
}
COLORS = {"cccv_0.5C": "tab:blue", "cccv_1C": "tab:green", "cccv_2C": "tab:red", "lq": "black",
          "health_aware": "tab:purple"}

ROW_HEADER = ["cycle", "t_start_h", "charge_s", "charge_time_soc_lo_hi_s", "cycle_s", "soc_start",
              "soc_charged", "charge_Ah", "discharge_Ah", "T_max_K", "T_mean_K", "V_max_V",
              "I_charge_max_A", "capacity_Ah", "Q_SEI_Ah", "Q_plating_Ah", "Q_dead_Ah", "LLI_Ah",
              "plated_peak_Ah", "blast_q", "blast_r", "mode2_ticks", "soc_hat_end", "theta_hat",
              "R_hat"]


def cell_file() -> Path:
    from ..cell import cell_file_path

    return cell_file_path(CELL_FILE_NAME)


@functools.cache
def controller_model():
    """The chargers' model of the cell: the cell file, coolant at the study's ambient."""
    from ..cell import load_cell
    from ..control.cellmodel import CellModel

    return CellModel(dataclasses.replace(load_cell(cell_file()), T_ambient_K=AMBIENT_K))


@functools.cache
def _lq_table():
    # one table per process (about 1 s): LQ with the default weights for this cell
    from ..control import GainTable, LQDesign

    return GainTable(LQDesign(controller_model(), AgingCoefficients()))


# ---- BMS memory and session plumbing -------------------------------------------------------
@dataclasses.dataclass
class BmsMemory:
    """What the BMS remembers between cycles: the estimator's last estimates."""

    soc: float
    v_c: float
    theta: float
    R: float
    sigma_soc: float = 0.02
    sigma_theta_rel: float = 0.05

    def estimator_kwargs(self) -> dict:
        return {"soc0": self.soc, "v_c0": self.v_c, "theta0": self.theta, "R0": self.R}


@dataclasses.dataclass(frozen=True)
class ContinuousSession:
    """A plug-in of continuous cycling ("departure when charged"), for session chargers
    (the fields of ``cosim.control.session.ChargeSession``)."""

    t_plug_s: float
    t_depart_s: float | None
    soc_target: float
    power_limit_W: float
    coolant_min_K: float
    ambient_K: object
    T_cell_K: float
    dod: float = SOC_HI - SOC_LO
    max_charge_s: float | None = None
    next_drive_s: float = 0.0


def _constant(value: float):
    def f(t: float) -> float:
        return value

    return f


def _load(path: str):
    mod, _, name = path.partition(":")
    return getattr(importlib.import_module(mod), name)


class _Charger:
    """Builds each cycle's charger for a protocol (a stack, or a session charger's stack)."""

    def __init__(self, key: str):
        if key not in PROTOCOLS:
            raise ValueError(f"unknown protocol {key!r}; known: {', '.join(PROTOCOLS)}")
        self.key = key
        self.spec = PROTOCOLS[key]
        self.model = controller_model()
        self.session = _load(self.spec["session"])(self.model) if "session" in self.spec else None

    def stack(self, bms: BmsMemory):
        from ..control import ChargeController

        if self.session is not None:
            return self.session.make_stack(bms, "charger")
        s = self.spec
        lq = s["mode1"] == "lq"
        return ChargeController("charger", model=self.model, mode1=s["mode1"], c_rate=s.get("c_rate", 1.0),
                                soc_r=SOC_HI, dod=SOC_HI - SOC_LO, table=_lq_table() if lq else None,
                                estimator=bms.estimator_kwargs(),
                                lq={"theta_reslice": 1e9} if lq else None)


# ---- one cycle ---------------------------------------------------------------------------------
def simulate_cycle(charger: _Charger, cell, bms: BmsMemory, t0_s: float, *, lookahead: int = 64) -> dict:
    """Co-simulate one cycle (charge with the charger, drive discharge) on ``cell``; returns
    the sampled signals and the charger's estimates at the end. ``cell`` keeps its state."""
    from ..aging.pybamm_truth import PybammCellBlock
    from ..master import System

    m = charger.model
    system = System(1.0)
    system.add(PybammCellBlock("plant", cell, lookahead=lookahead))
    ctrl = system.add(charger.stack(bms))
    system.add(Cycler("cycler", soc_r=SOC_HI, soc_min=SOC_LO, one_C_A=m.one_C))
    system.connect("plant.V_t", "charger.V_t")
    system.connect("plant.T", "charger.T")
    system.connect("cycler.I", "charger.I")  # the current V_t is measured with
    system.connect("charger.I_cmd", "cycler.I_cmd")
    system.connect("plant.SOC", "cycler.SOC")
    system.connect("cycler.I", "plant.I")
    system.connect("charger.T_inf_cmd", "plant.T_inf")
    system.record(["plant.SOC", "plant.T", "plant.V_t", "cycler.I", "cycler.phase", "charger.mode",
                   "plant.Q_SEI_Ah", "plant.Q_plating_Ah", "plant.LLI_Ah"])
    system.stop_when("cycler.phase", ">=", PHASE_DONE)
    # the bench also ends a discharge at the cell's lower voltage limit (an aged cell)
    system.stop_when("plant.V_t", "<=", m.V_min, name="V_min")
    session = charger.session
    t_wake = None
    if session is not None:
        T_cell = cell.T_K
        t_wake = session.plug_in(t0_s, ContinuousSession(
            t_plug_s=t0_s, t_depart_s=None, soc_target=SOC_HI, power_limit_W=math.inf,
            coolant_min_K=AMBIENT_K, ambient_K=_constant(AMBIENT_K), T_cell_K=T_cell), ctrl)
    if t_wake is None:
        r = system.run(CYCLE_MAX_S)
    else:  # a session charger that starts later: run to each wake-up time it asks for
        while t_wake is not None and t_wake - t0_s < CYCLE_MAX_S:
            r = system.run(max(1.0, math.ceil(t_wake - t0_s)), finish=False)
            if r.stop is not None:
                break
            t_wake = session.wake(t0_s + r.time[-1], ctrl)
        if r.stop is None:
            r = system.run(CYCLE_MAX_S)
    if r.stop is None:
        raise RuntimeError(f"{charger.key}: the cycle did not end within {CYCLE_MAX_S:.0f} s "
                           f"(SOC {r.final('plant.SOC'):.3f})")
    out = {k: np.asarray(r[k], dtype=float) for k in r.names}
    out["t"] = np.asarray(r.time, dtype=float)
    out["estimates"] = tuple(float(v) for v in ctrl.estimates)
    if session is not None:
        phase = out["cycler.phase"]
        t_end_charge = out["t"][phase == PHASE_CHARGE][-1] if (phase == PHASE_CHARGE).any() else 0.0
        session.depart(t0_s + t_end_charge, ctrl)
        session.end_cycle(t0_s + out["t"], out["cycler.I"], out["plant.T"], bms.soc)
    return out


def cycle_row(k: int, t0_s: float, sig: dict, cell, blast, q_plating0: float) -> list[float]:
    """The per-cycle row (:data:`ROW_HEADER`) of one simulated cycle."""
    t, soc, T, I = sig["t"], sig["plant.SOC"], sig["plant.T"], sig["cycler.I"]
    phase = sig["cycler.phase"]
    charging = phase == PHASE_CHARGE
    dt = np.diff(t, append=t[-1] + 1.0)  # each sample's current acts over [t, t + 1 s)
    charge_Ah = float(-np.sum(np.minimum(I, 0.0) * dt)) / 3600.0
    discharge_Ah = float(np.sum(np.maximum(I, 0.0) * dt)) / 3600.0
    v = cell.values()
    est = sig["estimates"]
    ch_t = charge_time(t[charging], soc[charging], SOC_LO + 0.005, SOC_HI - 0.005) if charging.any() else math.nan
    return [k, t0_s / 3600.0, float(t[charging][-1]) if charging.any() else 0.0, ch_t, float(t[-1]),
            float(soc[0]), float(soc[charging].max()) if charging.any() else math.nan, charge_Ah, discharge_Ah,
            float(T.max()), float(np.mean(T)), float(sig["plant.V_t"][charging].max()) if charging.any() else math.nan,
            float(-np.min(I)), v["capacity_Ah"], v["Q_SEI_Ah"], v["Q_plating_Ah"], v["Q_dead_Ah"], v["LLI_Ah"],
            float(sig["plant.Q_plating_Ah"].max() - q_plating0), blast.q, blast.r,
            int(np.sum(sig["charger.mode"] == 2.0)), est[0], est[2], est[3]]


# ---- checkpoints ---------------------------------------------------------------------------------
def _blast_snapshot(blast) -> dict:
    return {"model": pickle.dumps(blast.model.__dict__), "hist": list(blast._hist), "last": blast._last,
            "n_updates": blast.n_updates, "n_skipped": blast.n_skipped}


def _blast_restore(snap: dict):
    from ..aging.truth import TrueAging

    blast = TrueAging()
    blast.model.__dict__.update(pickle.loads(snap["model"]))
    blast._hist, blast._last = list(snap["hist"]), snap["last"]
    blast.n_updates, blast.n_skipped = snap["n_updates"], snap["n_skipped"]
    return blast


def _atomic_pickle(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


# ---- one protocol: the sweep's run function --------------------------------------------------------
RUN_DEFAULTS = {"protocol": "cccv_1C", "cycles": CYCLES, "keep_profiles": "", "checkpoint_dir": "",
                "lookahead": 64}


def protocol_run(params: dict, ctx=None) -> dict:
    """``cycles`` cycles of one protocol on a fresh PyBaMM cell (a sweep run function).

    Parameters: ``protocol`` (a key of :data:`PROTOCOLS`), ``cycles``, ``keep_profiles``
    (comma-separated cycle numbers whose charge profiles are returned), ``checkpoint_dir``
    (a folder for the per-cycle checkpoint; "" none), ``lookahead`` (the plant block's
    constant-input lookahead, 1 = plain 1 s steps).

    Returns scalars (final capacity loss, lithium lost to SEI / plating, mean charge
    time, blast-lite fade, wall time) and, as JSON strings, ``rows_json`` (one row per
    cycle, :data:`ROW_HEADER`) and ``profiles_json``.
    """
    from ..aging.pybamm_truth import PybammAgingCell
    from ..aging.truth import TrueAging

    unknown = sorted(set(params) - set(RUN_DEFAULTS))
    if unknown:
        raise ValueError(f"protocol_run: unknown parameters {unknown}; allowed: {', '.join(RUN_DEFAULTS)}")
    p = {**RUN_DEFAULTS, **params}
    key, n_cycles = str(p["protocol"]), int(p["cycles"])
    if n_cycles < 1:
        raise ValueError(f"protocol_run: cycles must be >= 1, got {n_cycles}")
    keep = {int(s) for s in str(p["keep_profiles"]).split(",") if s.strip()}
    wall0 = time.perf_counter()
    charger = _Charger(key)
    m = charger.model
    ckpt = Path(p["checkpoint_dir"]) / f"{key}.pkl" if p["checkpoint_dir"] else None
    settings = {"protocol": key, "soc": (SOC_LO, SOC_HI), "ambient_K": AMBIENT_K, "lookahead": int(p["lookahead"]),
                "spec": PROTOCOLS[key], "cell_file": cell_file().read_text()}
    cell = PybammAgingCell(SOC_LO, AMBIENT_K)
    state = None
    if ckpt is not None and ckpt.is_file():
        with open(ckpt, "rb") as fh:
            state = pickle.load(fh)
        if state.get("settings") != settings or state["cycle"] > n_cycles or charger.session is not None:
            state = None  # another study's checkpoint (or a session charger's memory): start again
    if state is None:
        blast = TrueAging()
        bms = BmsMemory(soc=SOC_LO, v_c=0.0, theta=m.theta0, R=m.R0)
        rows, profiles, done, t_s, wall_before = [], {}, 0, 0.0, 0.0
    else:
        blast = _blast_restore(state["blast"])
        bms = BmsMemory(**state["bms"])
        rows, profiles, done, t_s = state["rows"], state["profiles"], state["cycle"], state["t_s"]
        wall_before = state["wall_s"]
        cell.set_state(np.asarray(state["x"]), np.asarray(state["y"]), state["cell_t_s"])
        cell.n_steps = state["n_steps"]
    for k in range(done + 1, n_cycles + 1):
        q_pl0 = cell.values()["Q_plating_Ah"]
        sig = simulate_cycle(charger, cell, bms, t_s, lookahead=int(p["lookahead"]))
        blast.update(sig["t"], sig["plant.SOC"], sig["plant.T"])  # the same histories
        rows.append(cycle_row(k, t_s, sig, cell, blast, q_pl0))
        if k in keep:  # the charge, every PROFILE_EVERY_S seconds (figures only)
            ch = np.nonzero(sig["cycler.phase"] == PHASE_CHARGE)[0][::PROFILE_EVERY_S]
            profiles[str(k)] = {name: np.round(sig[sk][ch], 6).tolist() for name, sk in
                                (("t_s", "t"), ("I_A", "cycler.I"), ("soc", "plant.SOC"),
                                 ("T_K", "plant.T"), ("V_t", "plant.V_t"))}
        est = sig["estimates"]
        bms = BmsMemory(soc=est[0], v_c=est[1], theta=est[2], R=est[3])
        t_s += float(sig["t"][-1])
        if ckpt is not None:
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            _atomic_pickle(ckpt, {"settings": settings, "cycle": k, "x": cell.x.tolist(),
                                  "y": cell.y.tolist(), "cell_t_s": cell.t_s, "n_steps": cell.n_steps,
                                  "bms": dataclasses.asdict(bms), "blast": _blast_snapshot(blast),
                                  "rows": rows, "profiles": profiles, "t_s": t_s,
                                  "wall_s": wall_before + time.perf_counter() - wall0})
    table = np.asarray(rows, dtype=float)
    col = {h: table[:, i] for i, h in enumerate(ROW_HEADER)}
    cap0 = cell.capacity0_Ah
    v = cell.values()
    return {
        "protocol": key,
        "label": PROTOCOLS[key]["label"],
        "cycles": n_cycles,
        "capacity0_Ah": cap0,
        "capacity_Ah": v["capacity_Ah"],
        "capacity_loss_pct": 100.0 * (1.0 - v["capacity_Ah"] / cap0),
        "Q_SEI_Ah": v["Q_SEI_Ah"],
        "Q_plating_Ah": v["Q_plating_Ah"],
        "Q_dead_Ah": v["Q_dead_Ah"],
        "LLI_Ah": v["LLI_Ah"],
        "charge_time_mean_s": float(np.nanmean(col["charge_time_soc_lo_hi_s"])),
        "plated_peak_mean_Ah": float(np.mean(col["plated_peak_Ah"])),
        "capacity_loss_per_100h_pct": 100.0 * (1.0 - v["capacity_Ah"] / cap0) * 100.0 / (t_s / 3600.0),
        "charge_s_mean": float(np.mean(col["charge_s"])),
        "cycle_s_mean": float(np.mean(col["cycle_s"])),
        "test_time_h": t_s / 3600.0,
        "charge_Ah_total": float(np.sum(col["charge_Ah"])),
        "T_max_K": float(np.max(col["T_max_K"])),
        "V_max_V": float(np.nanmax(col["V_max_V"])),
        "mode2_ticks": int(np.sum(col["mode2_ticks"])),
        "blast_fade_pct": 100.0 * (1.0 - blast.q),
        "blast_resistance_rise_pct": 100.0 * (blast.r - 1.0),
        "pybamm_steps": int(cell.n_steps),
        "wall_s": wall_before + time.perf_counter() - wall0,
        "rows_json": json.dumps(rows),
        "profiles_json": json.dumps(profiles),
    }


protocol_run.parameters = frozenset(RUN_DEFAULTS)


# ---- the study ----------------------------------------------------------------------------------
def run(out: Path, quick: bool = False, cycles: int | None = None, protocols=None,
        workers: int | None = None, executor=None) -> dict:
    """Run the study into ``out`` (see the module docstring); ``quick``: a few cycles."""
    from ..sweep import Sweep

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = cycles if cycles is not None else (QUICK_CYCLES if quick else CYCLES)
    keys = list(protocols or PROTOCOLS)
    keep = ",".join(str(k) for k in sorted({1, max(1, n // 2), n}))
    sweep = Sweep(protocol_run, {"protocol": keys, "cycles": n, "keep_profiles": keep,
                                 "checkpoint_dir": str(out / "sweep" / "checkpoints")},
                  name="aging-pybamm", fmus={})
    if executor is None:
        executor = os.environ.get("COSIM_DASK_SCHEDULER") or None
    if executor is None and workers is None:
        workers = min(len(keys), os.cpu_count() or 1)
    t0 = time.perf_counter()
    res = sweep.run(out / "sweep", executor, workers=workers, plots=False, progress=False)
    wall = time.perf_counter() - t0
    if res.failed:
        errs = "; ".join(f"{r['params']['protocol']}: {r['error']}" for r in res.failed)
        raise RuntimeError(f"aging-pybamm: {len(res.failed)} run(s) failed ({errs}); the finished runs "
                           f"are kept in {out / 'sweep' / 'runs'}")
    by_key = {r["params"]["protocol"]: r for r in res.ok}
    results = {k: by_key[k]["result"] for k in keys}
    rows = {k: np.asarray(json.loads(results[k]["rows_json"]), dtype=float) for k in keys}
    profiles = {k: json.loads(results[k]["profiles_json"]) for k in keys}
    for k in keys:
        write_table(out / f"cycles_{k}.csv", ROW_HEADER, rows[k].tolist())
    summary = {k: {kk: vv for kk, vv in results[k].items() if not kk.endswith("_json")} for k in keys}
    for k in keys:
        summary[k]["run_wall_s"] = by_key[k]["wall_time_s"]
    ranking = rank(summary, keys)
    summary["ranking"] = ranking
    summary["settings"] = {
        "cycles": n, "soc_lo": SOC_LO, "soc_hi": SOC_HI, "ambient_K": AMBIENT_K,
        "cell_file": f"cosim/data/{CELL_FILE_NAME}",
        "truth": "PyBaMM SPM, OKane2022 (LG M50), SEI solvent-diffusion limited, plating partially "
                 "reversible, lumped thermal",
        "second_truth": "blast-lite Lfp_Gr_SonyMurata3Ah_Battery (break-in kept), same SOC/T histories",
        "executor": res.executor, "workers": workers,
    }
    summary["aging_pybamm_study_s"] = wall
    write_table(out / "ranking.csv", RANK_HEADER, [[r[h] for h in RANK_HEADER] for r in ranking["table"]])
    _figures(out, keys, rows, profiles)
    write_summary(out, summary)
    _report(out, summary, keys)
    # the checkpoints only serve a rerun after a crash; the run records stay
    shutil.rmtree(out / "sweep" / "checkpoints", ignore_errors=True)
    return summary


RANK_HEADER = ["protocol", "label", "capacity_loss_pct", "Q_SEI_Ah", "Q_plating_Ah", "Q_dead_Ah", "LLI_Ah",
               "plated_peak_mean_Ah", "charge_time_mean_s", "T_max_K", "test_time_h",
               "capacity_loss_per_100h_pct", "rank_pybamm", "blast_fade_pct", "rank_blast", "agree"]


def _ranks(values: list[float]) -> list[int]:
    order = np.argsort(values, kind="stable")
    r = np.empty(len(values), dtype=int)
    r[order] = np.arange(1, len(values) + 1)
    return r.tolist()


def rank(summary: dict, keys: list[str]) -> dict:
    """Rank the chargers by capacity loss under each truth (1 = least loss) and compare the
    two rankings: per charger, and per pair (which of two chargers ages the cell less)."""
    loss = [summary[k]["capacity_loss_pct"] for k in keys]
    fade = [summary[k]["blast_fade_pct"] for k in keys]
    rp, rb = _ranks(loss), _ranks(fade)
    table = []
    for i, k in enumerate(keys):
        s = summary[k]
        row = {h: s[h] for h in RANK_HEADER[1:-4]}
        table.append({"protocol": k, **row, "rank_pybamm": rp[i], "blast_fade_pct": s["blast_fade_pct"],
                      "rank_blast": rb[i], "agree": rp[i] == rb[i]})
    pairs = []
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            pb = loss[i] < loss[j]
            bl = fade[i] < fade[j]
            pairs.append({"a": keys[i], "b": keys[j], "pybamm_prefers": keys[i] if pb else keys[j],
                          "blast_prefers": keys[i] if bl else keys[j], "agree": pb == bl,
                          "pybamm_difference_pp": loss[i] - loss[j], "blast_difference_pp": fade[i] - fade[j]})
    n_agree = sum(p["agree"] for p in pairs)
    # Kendall's tau between the two rankings: (agreeing - disagreeing pairs) / pairs
    tau = (2 * n_agree - len(pairs)) / len(pairs) if pairs else math.nan
    return {"table": table, "pairs": pairs, "pairs_agreeing": n_agree, "pairs_total": len(pairs),
            "kendall_tau": tau,
            "order_pybamm": [keys[i] for i in np.argsort(loss, kind="stable")],
            "order_blast": [keys[i] for i in np.argsort(fade, kind="stable")]}


def _label(k: str) -> str:
    return PROTOCOLS.get(k, {}).get("label", k)


def _figures(out: Path, keys, rows: dict, profiles: dict) -> None:
    ix = {h: i for i, h in enumerate(ROW_HEADER)}
    fig, ax = plots.panels(2, title="PyBaMM truth: capacity over the cycles (blast-lite on the same histories)")
    for k in keys:
        r = rows[k]
        kw = {"color": COLORS.get(k), "label": _label(k)}
        cyc = np.r_[0, r[:, ix["cycle"]]]
        cap = np.r_[_capacity0(), r[:, ix["capacity_Ah"]]]
        ax[0].plot(cyc, 100.0 * (1.0 - cap / cap[0]), **kw)
        ax[1].plot(cyc, 100.0 * (1.0 - np.r_[1.0, r[:, ix["blast_q"]]]), **kw)
    ax[0].set_ylabel("capacity loss,\nPyBaMM [%]")
    ax[0].legend(fontsize=8)
    ax[1].set_ylabel("capacity fade,\nblast-lite [%]")
    ax[1].set_xlabel("cycle (charge SOC 0.1 -> 0.8 + drive discharge)")
    plots.save(fig, out / "capacity_vs_cycle.png")

    fig, ax = plots.plt.subplots(1, 2, figsize=(10.0, 4.2))
    for k in keys:
        r = rows[k]
        kw = {"color": COLORS.get(k), "label": _label(k)}
        ax[0].plot(r[:, ix["Q_SEI_Ah"]] * 1e3, r[:, ix["Q_plating_Ah"]] * 1e3, marker=".", ms=3, **kw)
        ax[1].plot(r[:, ix["cycle"]], r[:, ix["Q_SEI_Ah"]] * 1e3, ls="-", **kw)
        ax[1].plot(r[:, ix["cycle"]], r[:, ix["Q_plating_Ah"]] * 1e3, ls="--", color=kw["color"])
    ax[0].set_xlabel("lithium lost to SEI [mAh]")
    ax[0].set_ylabel("lithium lost to plating [mAh]")
    ax[0].set_title("plating vs SEI (after each cycle)")
    ax[0].legend(fontsize=8)
    ax[1].set_xlabel("cycle")
    ax[1].set_ylabel("lithium lost [mAh]")
    ax[1].set_title("SEI (solid) and plating (dashed)")
    plots.save(fig, out / "plating_vs_sei.png")

    fig, ax = plots.panels(3, title="Charge profiles (first and last cycle)", sharex=False)
    one_C = controller_model().one_C
    for k in keys:
        prof = profiles[k]
        if not prof:
            continue
        first, last = min(prof, key=int), max(prof, key=int)
        for c, ls in ((first, "-"), (last, ":")):
            pr = prof[c]
            soc = np.asarray(pr["soc"])
            kw = {"color": COLORS.get(k), "ls": ls, "label": f"{_label(k)}, cycle {c}"}
            ax[0].plot(soc, -np.asarray(pr["I_A"]) / one_C, **kw)
            ax[1].plot(soc, np.asarray(pr["V_t"]), **kw)
            ax[2].plot(soc, plots.degc(np.asarray(pr["T_K"])), **kw)
    ax[0].set_ylabel("charge rate [C]")
    ax[0].legend(fontsize=7, ncol=2)
    ax[1].set_ylabel("V_t [V]")
    ax[2].set_ylabel("T [degC]")
    ax[2].set_xlabel("SOC [1]")
    plots.save(fig, out / "charge_profiles.png")


@functools.cache
def _capacity0() -> float:
    from ..aging.pybamm_truth import compiled

    c = compiled()
    return c.capacity(c.Q_Li0_Ah)


def _report(out: Path, summary: dict, keys) -> None:
    rk = summary["ranking"]
    st = summary["settings"]
    rows, mech = [], []
    for r in rk["table"]:
        rows.append([r["label"], f"{r['capacity_loss_pct']:.4f}", r["Q_SEI_Ah"] * 1e3, r["Q_plating_Ah"] * 1e3,
                     r["LLI_Ah"] * 1e3, r["charge_time_mean_s"] / 60.0, r["T_max_K"] - 273.15, r["rank_pybamm"],
                     f"{r['blast_fade_pct']:.4f}", r["rank_blast"], "yes" if r["agree"] else "no"])
        mech.append([r["label"], 100.0 * r["Q_SEI_Ah"] / r["LLI_Ah"], 100.0 * r["Q_plating_Ah"] / r["LLI_Ah"],
                     r["Q_dead_Ah"] * 1e3, r["plated_peak_mean_Ah"] * 1e3, r["test_time_h"],
                     f"{r['capacity_loss_per_100h_pct']:.4f}"])
    table = markdown_table(["charger", "capacity loss [%]", "Li to SEI [mAh]", "Li to plating [mAh]",
                            "LLI [mAh]", "charge 0.1->0.8 [min]", "T max [C]", "rank PyBaMM",
                            "blast-lite fade [%]", "rank blast-lite", "ranks agree"], rows)
    mech_table = markdown_table(["charger", "SEI share of LLI [%]", "plating share of LLI [%]",
                                 "dead lithium at the end [mAh]", "reversible plating per charge, peak [mAh]",
                                 "test time [h]", "capacity loss per 100 h [%]"], mech)
    pair_rows = [[_label(p["a"]), _label(p["b"]), _label(p["pybamm_prefers"]), _label(p["blast_prefers"]),
                  "agree" if p["agree"] else "DISAGREE", p["pybamm_difference_pp"], p["blast_difference_pp"]]
                 for p in rk["pairs"]]
    pairs = markdown_table(["charger A", "charger B", "PyBaMM: less aging", "blast-lite: less aging",
                            "", "A - B, PyBaMM [pp]", "A - B, blast-lite [pp]"], pair_rows)
    per = []
    for k in keys:
        s = summary[k]
        per.append([s["label"], s["cycles"], s["test_time_h"], s["charge_Ah_total"], s["cycle_s_mean"] / 60.0,
                    s["V_max_V"], s["mode2_ticks"], s["pybamm_steps"], s["run_wall_s"]])
    runs = markdown_table(["charger", "cycles", "test time [h]", "charged [Ah]", "cycle [min]", "V_t max [V]",
                           "Mode 2 ticks", "PyBaMM steps", "run wall [s]"], per)
    text = [
        (f"{st['cycles']} cycles per charger: charge SOC {st['soc_lo']} -> {st['soc_hi']} with the charger "
        f"under test, then the drive-cycle discharge back to {st['soc_lo']}, continuously, at "
        f"{st['ambient_K'] - 273.15:.0f} C ambient. Truth: {st['truth']}. Chargers designed from "
        f"`{st['cell_file']}`. Second truth: {st['second_truth']}."),
        "", "Ranking by capacity loss after the last cycle (1 = least loss):", "", table, "",
        "Mechanisms and time (continuous cycling: a slower charger spends more hours per cycle):", "",
        mech_table, "",
        (f"Pairs of chargers: the two truths agree on {rk['pairs_agreeing']} of {rk['pairs_total']} "
        f"(Kendall tau {rk['kendall_tau']:.2f}). PyBaMM order: "
        f"{', '.join(_label(k) for k in rk['order_pybamm'])}; blast-lite order: "
        f"{', '.join(_label(k) for k in rk['order_blast'])}."), "", pairs, "",
        "Runs:", "", runs, "",
        (f"Study wall time {summary['aging_pybamm_study_s']:.0f} s ({st['executor']} executor, "
        f"{st['workers']} workers)."),
        "", "![capacity](capacity_vs_cycle.png)", "", "![plating vs SEI](plating_vs_sei.png)", "",
        "![charge profiles](charge_profiles.png)",
    ]
    write_report(out, "Chargers under a physics-based aging truth (PyBaMM) and blast-lite",
                 [("Result", "\n".join(text))])
