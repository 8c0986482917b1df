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
    again; free convection (the parameter set's h = 10 W/(m2 K)), ambient and coolant at
    25 degC (the main condition) and at 10 degC (:data:`CONDITIONS`: plating grows as the
    cell gets colder, blast-lite's calendar fade shrinks).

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

Sweep: one run per protocol and condition (:func:`protocol_run`, :mod:`cosim.sweep`; local processes,
or a Dask scheduler given by ``$COSIM_DASK_SCHEDULER``); each finished run is persisted
at once by the sweep, and inside a run a checkpoint after every cycle (cell state, BMS
memory, blast-lite state, the rows so far) lets a rerun resume where a crash stopped it.

Outputs (``results/aging-pybamm/``): ``summary.json`` (the main condition's results per
protocol and ``ranking`` at the top, every condition under ``conditions``, the truths'
agreement under ``agreement``), ``report.md``, ``cycles_<protocol>[_<condition>].csv``
(one row per cycle), ``ranking.csv``, figures (capacity vs cycle under both truths,
plating vs SEI, the charge profiles); ``sweep/`` holds the sweep's run records (not
committed: a rerun into the folder reuses them). Units SI inside (A, V, K, s); charges
in Ah where named so.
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
#: a ChargeController stack; "session": a session charger class (or "module:Class") built
#: as Class(model) with make_stack(seed), plug_in(t, session, ctrl), wake(t, ctrl),
#: depart(t, ctrl), end_cycle(t_s, I_A, T_K, soc0) (cosim.control.session, branch health).
PROTOCOLS: dict[str, dict] = {
    "cccv_0.5C": {"label": "CC-CV 0.5C", "mode1": "cccv", "c_rate": 0.5},
    "cccv_1C": {"label": "CC-CV 1C", "mode1": "cccv", "c_rate": 1.0},
    "cccv_2C": {"label": "CC-CV 2C", "mode1": "cccv", "c_rate": 2.0},
    "lq": {"label": "LQ optimal", "mode1": "lq"},
    # "health_aware": {"label": "health-aware", "session": "cosim.control.health_aware:HealthAwareCharger"},
}
COLORS = {"cccv_0.5C": "tab:blue", "cccv_1C": "tab:green", "cccv_2C": "tab:red", "lq": "black",
          "health_aware": "tab:purple"}

#: blast-lite's capacity-loss parts (TrueAging.components) reported per protocol
BLAST_PARTS = {"calendar": "qLoss_LLI_t", "cycling": "qLoss_LLI_EFC", "break_in": "qLoss_BreakIn_EFC"}

ROW_HEADER = ["cycle", "t_start_h", "charge_s", "charge_time_soc_lo_hi_s", "cycle_s", "soc_start",
              "soc_charged", "charge_Ah", "discharge_Ah", "T_max_K", "T_mean_K", "V_max_V",
              "I_charge_max_A", "capacity_Ah", "Q_SEI_Ah", "Q_plating_Ah", "Q_dead_Ah", "LLI_Ah",
              "plated_peak_Ah", "blast_q", "blast_r", "mode2_ticks", "soc_end", "soc_hat_end",
              "theta_hat", "R_hat"]


def cell_file() -> Path:
    from ..cell import cell_file_path

    return cell_file_path(CELL_FILE_NAME)


@functools.cache
def controller_model(ambient_K: float = AMBIENT_K):
    """The chargers' model of the cell: the cell file, coolant at the study's ambient [K]."""
    from ..cell import load_cell
    from ..control.cellmodel import CellModel

    return CellModel(dataclasses.replace(load_cell(cell_file()), T_ambient_K=float(ambient_K)))


@functools.cache
def _lq_table(ambient_K: float = AMBIENT_K):
    # one table per process and ambient (about 1 s): LQ with the default weights for this cell
    from ..control import GainTable, LQDesign

    return GainTable(LQDesign(controller_model(ambient_K), AgingCoefficients()))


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
        return {"soc0": self.soc, "v_c0": self.v_c, "theta0": self.theta, "R0": self.R,
                "sigma_soc0": self.sigma_soc, "sigma_theta0_rel": self.sigma_theta_rel}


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


def drive_duration_s() -> float:
    """Expected length of the drive discharge SOC_HI -> SOC_LO at the pattern's mean current
    (for session chargers that plan over the next drive) [s]."""
    from ..aging.profiles import DYNAMIC_PATTERN

    mean_C = sum(c * d for c, d in DYNAMIC_PATTERN) / sum(d for _, d in DYNAMIC_PATTERN)
    return (SOC_HI - SOC_LO) * 3600.0 / mean_C


def _constant(value: float):
    def f(t: float) -> float:
        return value

    return f


def _load(path: str):
    mod, _, name = path.partition(":")
    return getattr(importlib.import_module(mod), name)


class _Charger:
    """Builds each cycle's charger for a protocol (a stack, or a session charger's stack)."""

    def __init__(self, key: str, ambient_K: float = AMBIENT_K):
        if key not in PROTOCOLS:
            raise ValueError(f"unknown protocol {key!r}; known: {', '.join(PROTOCOLS)}")
        self.key = key
        self.spec = PROTOCOLS[key]
        self.ambient_K = float(ambient_K)
        self.model = controller_model(self.ambient_K)
        cls = self.spec.get("session")
        self.session = (_load(cls) if isinstance(cls, str) else cls)(self.model) if cls is not None else None

    def stack(self, bms: BmsMemory):
        from ..control import ChargeController

        if self.session is not None:
            return self.session.make_stack(bms, "charger")
        s = self.spec
        lq = s["mode1"] == "lq"
        return ChargeController("charger", model=self.model, mode1=s["mode1"], c_rate=s.get("c_rate", 1.0),
                                soc_r=SOC_HI, dod=SOC_HI - SOC_LO, table=_lq_table(self.ambient_K) if lq else None,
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
        t_wake = session.plug_in(t0_s, ContinuousSession(
            t_plug_s=t0_s, t_depart_s=None, soc_target=SOC_HI, power_limit_W=math.inf,
            coolant_min_K=charger.ambient_K, ambient_K=_constant(charger.ambient_K), T_cell_K=cell.T_K,
            next_drive_s=drive_duration_s()), ctrl)
    parts = []
    try:
        # a session charger is woken at the times it asks for (re-planning while charging)
        while t_wake is not None:
            t_next = max(math.ceil(t_wake - t0_s), float(parts[-1].time[-1]) + 1.0 if parts else 1.0)
            if t_next >= CYCLE_MAX_S:
                break
            parts.append(system.run(t_next, finish=False))
            if parts[-1].stop is not None:
                break
            t_wake = session.wake(t0_s + float(parts[-1].time[-1]), ctrl)
        if not parts or parts[-1].stop is None:
            parts.append(system.run(CYCLE_MAX_S, finish=False))
    finally:
        system.close()
    r = parts[-1]
    if r.stop is None:
        raise RuntimeError(f"{charger.key}: the cycle did not end within {CYCLE_MAX_S:.0f} s "
                           f"(SOC {r.final('plant.SOC'):.3f})")
    out = {k: np.concatenate([np.asarray(q[k], dtype=float) for q in parts]) for k in r.names}
    out["t"] = np.concatenate([np.asarray(q.time, dtype=float) for q in parts])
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
            int(np.sum(sig["charger.mode"] == 2.0)), float(soc[-1]), est[0], est[2], est[3]]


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
RUN_DEFAULTS = {"protocol": "cccv_1C", "cycles": CYCLES, "ambient_K": AMBIENT_K, "keep_profiles": "",
                "checkpoint_dir": "", "lookahead": 64, "fingerprint": ""}

#: bump when a change of this module changes results (part of the fingerprint)
STUDY_VERSION = 2


def fingerprint() -> str:
    """What a finished run's result depends on besides its parameters (the cell file, the
    PyBaMM model and version, the protocol's definition, the cycle): a sweep rerun with a
    different fingerprint runs again instead of reusing the old record."""
    import hashlib

    from ..aging.pybamm_truth import DEFAULT_SPEC, _pybamm

    text = repr((STUDY_VERSION, SOC_LO, SOC_HI, repr(PROTOCOLS), DEFAULT_SPEC, _pybamm().__version__,
                 cell_file().read_text()))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def protocol_run(params: dict, ctx=None) -> dict:
    """``cycles`` cycles of one protocol on a fresh PyBaMM cell (a sweep run function).

    Parameters: ``protocol`` (a key of :data:`PROTOCOLS`), ``cycles``, ``ambient_K``
    (ambient and coolant [K]), ``keep_profiles``
    (comma-separated cycle numbers whose charge profiles are returned), ``checkpoint_dir``
    (a folder for the per-cycle checkpoint; "" none), ``lookahead`` (the plant block's
    constant-input lookahead, 1 = plain 1 s steps), ``fingerprint`` (:func:`fingerprint`,
    recorded only).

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
    ambient = float(p["ambient_K"])
    charger = _Charger(key, ambient)
    m = charger.model
    ckpt = Path(p["checkpoint_dir"]) / f"{key}_{ambient:.2f}K.pkl" if p["checkpoint_dir"] else None
    settings = {"protocol": key, "ambient_K": ambient, "lookahead": int(p["lookahead"]),
                "fingerprint": fingerprint()}
    cell = PybammAgingCell(SOC_LO, ambient)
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
        # the BMS carries SOC and V_c from cycle to cycle; theta and R it re-seeds from its
        # estimator once a month (as the year study does), so within this study (4-9 days)
        # from the cell file. (Carried over every cycle, the estimator's capacity on this
        # cell ran to its 2x clamp within two cycles: the report's BMS section.)
        bms = BmsMemory(soc=est[0], v_c=est[1], theta=m.theta0, R=m.R0)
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
        "soc_hat_error_end_max": float(np.max(np.abs(col["soc_hat_end"] - col["soc_end"]))),
        "capacity_hat_end_Ah_min": float(np.min(1.0 / col["theta_hat"])) / 3600.0,
        "capacity_hat_end_Ah_max": float(np.max(1.0 / col["theta_hat"])) / 3600.0,
        "blast_fade_pct": 100.0 * (1.0 - blast.q),
        **{f"blast_{name}_pct": 100.0 * blast.components[part] for name, part in BLAST_PARTS.items()},
        "blast_resistance_rise_pct": 100.0 * (blast.r - 1.0),
        "pybamm_steps": int(cell.n_steps),
        "wall_s": wall_before + time.perf_counter() - wall0,
        "rows_json": json.dumps(rows),
        "profiles_json": json.dumps(profiles),
    }


protocol_run.parameters = frozenset(RUN_DEFAULTS)


# ---- the study ----------------------------------------------------------------------------------
#: the ambient conditions of the study: name -> ambient and coolant [K]; the first is the main one
CONDITIONS = {"25C": AMBIENT_K, "10C": 283.15}


def run(out: Path, quick: bool = False, cycles: int | None = None, protocols=None,
        workers: int | None = None, executor=None, conditions: dict | None = None) -> dict:
    """Run the study into ``out`` (module docstring): every protocol at every condition;
    ``quick``: a few cycles. A rerun into the same folder reuses the finished runs of the
    same settings (the sweep's records)."""
    from ..sweep import Sweep

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = cycles if cycles is not None else (QUICK_CYCLES if quick else CYCLES)
    keys = list(protocols or PROTOCOLS)
    conds = dict(conditions or CONDITIONS)
    keep = ",".join(str(k) for k in sorted({1, max(1, n // 2), n}))
    sweep = Sweep(protocol_run, {"protocol": keys, "ambient_K": [float(v) for v in conds.values()],
                                 "cycles": n, "keep_profiles": keep, "fingerprint": fingerprint(),
                                 "checkpoint_dir": str(out / "sweep" / "checkpoints")},
                  name="aging-pybamm", fmus={})
    if executor is None:
        executor = os.environ.get("COSIM_DASK_SCHEDULER") or None
    if executor is None and workers is None:
        workers = min(len(sweep), os.cpu_count() or 1)
    t0 = time.perf_counter()
    res = sweep.run(out / "sweep", executor, workers=workers, plots=False, progress=False)
    wall = time.perf_counter() - t0
    if res.failed:
        errs = "; ".join(f"{r['params']['protocol']} at {r['params']['ambient_K']} K: {r['error']}"
                         for r in res.failed)
        raise RuntimeError(f"aging-pybamm: {len(res.failed)} run(s) failed ({errs}); the finished runs "
                           f"are kept in {out / 'sweep' / 'runs'}")
    recs = {(r["params"]["protocol"], float(r["params"]["ambient_K"])): r for r in res.ok}
    summary: dict = {"conditions": {}}
    rows, profiles, rank_rows = {}, {}, []
    for ci, (cname, T_amb) in enumerate(conds.items()):
        cond: dict = {"ambient_K": float(T_amb)}
        suffix = "" if ci == 0 else f"_{cname}"
        for k in keys:
            rec = recs[(k, float(T_amb))]
            result = rec["result"]
            rows[cname, k] = np.asarray(json.loads(result["rows_json"]), dtype=float)
            profiles[cname, k] = json.loads(result["profiles_json"])
            write_table(out / f"cycles_{k}{suffix}.csv", ROW_HEADER, rows[cname, k].tolist())
            cond[k] = {kk: vv for kk, vv in result.items() if not kk.endswith("_json")}
            cond[k]["run_wall_s"] = rec["wall_time_s"]
        cond["ranking"] = rank(cond, keys)
        rank_rows += [[cname] + [r[h] for h in RANK_HEADER] for r in cond["ranking"]["table"]]
        summary["conditions"][cname] = cond
    main = next(iter(conds))
    summary.update({k: summary["conditions"][main][k] for k in keys})
    summary["ranking"] = summary["conditions"][main]["ranking"]
    summary["agreement"] = {c: {x: v["ranking"][x] for x in ("pairs_agreeing", "pairs_total", "kendall_tau")}
                            for c, v in summary["conditions"].items()}
    summary["settings"] = {
        "cycles": n, "soc_lo": SOC_LO, "soc_hi": SOC_HI, "conditions_K": conds, "main_condition": main,
        "cell_file": f"cosim/data/{CELL_FILE_NAME}",
        "truth": "PyBaMM SPM, OKane2022 (LG M50), SEI solvent-diffusion limited, plating partially "
                 "reversible, lumped thermal (the set's free convection, h = 10 W/(m2 K))",
        "second_truth": "blast-lite Lfp_Gr_SonyMurata3Ah_Battery (break-in kept), same SOC/T histories",
        "executor": res.executor, "workers": workers,
    }
    summary["aging_pybamm_study_s"] = wall  # this invocation (runs reused from the records cost nothing)
    summary["runs_executed"], summary["runs_reused"] = res.n_executed, res.n_skipped
    summary["runs_wall_s_total"] = float(sum(r["wall_time_s"] or 0.0 for r in res.ok))
    summary["sweep_elapsed_s"] = _elapsed(res.ok)
    write_table(out / "ranking.csv", ["condition"] + RANK_HEADER, rank_rows)
    _figures(out, keys, conds, rows, profiles)
    write_summary(out, summary)
    _report(out, summary, keys, list(conds))
    # the checkpoints only serve a rerun after a crash; the run records stay
    shutil.rmtree(out / "sweep" / "checkpoints", ignore_errors=True)
    return summary


def _elapsed(records: list[dict]) -> float:
    """Wall time from the first run's start to the last run's finish [s], from the sweep's
    records (``finished_at`` less ``wall_time_s``): the study's cost also when a rerun
    reuses the records."""
    import datetime as dt

    spans = [(dt.datetime.fromisoformat(r["finished_at"]).timestamp(), float(r["wall_time_s"] or 0.0))
             for r in records if r.get("finished_at")]
    if not spans:
        return math.nan
    return max(f for f, _ in spans) - min(f - w for f, w in spans)


RANK_HEADER = ["protocol", "label", "capacity_loss_pct", "Q_SEI_Ah", "Q_plating_Ah", "Q_dead_Ah", "LLI_Ah",
               "plated_peak_mean_Ah", "charge_time_mean_s", "T_max_K", "test_time_h",
               "capacity_loss_per_100h_pct", "rank_pybamm", "blast_fade_pct", "rank_blast", "agree"]


def _ranks(values: list[float]) -> list[int]:
    order = np.argsort(values, kind="stable")
    r = np.empty(len(values), dtype=int)
    r[order] = np.arange(1, len(values) + 1)
    return r.tolist()


def rank(results: dict, keys: list[str]) -> dict:
    """Rank the chargers by capacity loss under each truth (1 = least loss) and compare the
    two rankings: per charger, and per pair (which of two chargers ages the cell less)."""
    loss = [results[k]["capacity_loss_pct"] for k in keys]
    fade = [results[k]["blast_fade_pct"] for k in keys]
    rp, rb = _ranks(loss), _ranks(fade)
    table = []
    for i, k in enumerate(keys):
        s = results[k]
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


def _cond_title(cname: str, T_K: float) -> str:
    return f"{cname}: {T_K - 273.15:.0f} degC ambient"


def _figures(out: Path, keys, conds: dict, rows: dict, profiles: dict) -> None:
    ix = {h: i for i, h in enumerate(ROW_HEADER)}
    cap0 = _capacity0()
    nc = len(conds)
    fig, ax = plots.plt.subplots(2, nc, figsize=(5.2 * nc, 6.4), squeeze=False, sharex=True)
    fig.suptitle("Capacity over the cycles: PyBaMM truth, and blast-lite on the same SOC/T histories")
    for j, cname in enumerate(conds):
        for k in keys:
            r = rows[cname, k]
            kw = {"color": COLORS.get(k), "label": _label(k)}
            cyc = np.r_[0, r[:, ix["cycle"]]]
            ax[0, j].plot(cyc, 100.0 * (1.0 - np.r_[cap0, r[:, ix["capacity_Ah"]]] / cap0), **kw)
            ax[1, j].plot(cyc, 100.0 * (1.0 - np.r_[1.0, r[:, ix["blast_q"]]]), **kw)
        ax[0, j].set_title(_cond_title(cname, conds[cname]))
        ax[1, j].set_xlabel("cycle (charge SOC 0.1 -> 0.8, drive discharge)")
    ax[0, 0].set_ylabel("capacity loss, PyBaMM [%]")
    ax[1, 0].set_ylabel("capacity fade, blast-lite [%]")
    ax[0, 0].legend(fontsize=8)
    plots.save(fig, out / "capacity_vs_cycle.png")

    fig, ax = plots.plt.subplots(1, nc, figsize=(5.2 * nc, 4.4), squeeze=False, sharey=True)
    fig.suptitle("Lithium lost to plating vs to SEI, after each cycle (PyBaMM)")
    for j, cname in enumerate(conds):
        for k in keys:
            r = rows[cname, k]
            ax[0, j].plot(r[:, ix["Q_SEI_Ah"]] * 1e3, r[:, ix["Q_plating_Ah"]] * 1e3, marker=".", ms=3,
                          color=COLORS.get(k), label=_label(k))
        ax[0, j].set_title(_cond_title(cname, conds[cname]))
        ax[0, j].set_xlabel("lithium lost to SEI [mAh]")
    ax[0, 0].set_ylabel("lithium lost to plating (dead lithium) [mAh]")
    ax[0, 0].legend(fontsize=8)
    plots.save(fig, out / "plating_vs_sei.png")

    one_C = controller_model().one_C
    for ci, cname in enumerate(conds):
        fig, ax = plots.panels(3, title=f"Charge profiles, first and last cycle ({_cond_title(cname, conds[cname])})",
                               sharex=False, width=9.5)
        for k in keys:
            prof = profiles[cname, k]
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
        ax[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        ax[1].set_ylabel("V_t [V]")
        ax[2].set_ylabel("T [degC]")
        ax[2].set_xlabel("SOC [1]")
        plots.save(fig, out / ("charge_profiles.png" if ci == 0 else f"charge_profiles_{cname}.png"))


@functools.cache
def _capacity0() -> float:
    from ..aging.pybamm_truth import compiled

    c = compiled()
    return c.capacity(c.Q_Li0_Ah)


def _condition_section(cname: str, cond: dict, keys) -> str:
    rk = cond["ranking"]
    rows, mech = [], []
    for r in rk["table"]:
        rows.append([r["label"], f"{r['capacity_loss_pct']:.4f}", r["Q_SEI_Ah"] * 1e3, r["Q_plating_Ah"] * 1e3,
                     r["LLI_Ah"] * 1e3, r["charge_time_mean_s"] / 60.0, r["T_max_K"] - 273.15, r["rank_pybamm"],
                     f"{r['blast_fade_pct']:.4f}", r["rank_blast"], "yes" if r["agree"] else "no"])
        mech.append([r["label"], 100.0 * r["Q_SEI_Ah"] / r["LLI_Ah"], 100.0 * r["Q_plating_Ah"] / r["LLI_Ah"],
                     r["plated_peak_mean_Ah"] * 1e3, r["test_time_h"], f"{r['capacity_loss_per_100h_pct']:.4f}"])
    table = markdown_table(["charger", "capacity loss [%]", "Li to SEI [mAh]", "Li to plating [mAh]",
                            "LLI [mAh]", "charge 0.1->0.8 [min]", "T max [C]", "rank PyBaMM",
                            "blast-lite fade [%]", "rank blast-lite", "ranks agree"], rows)
    mech_table = markdown_table(["charger", "SEI share of LLI [%]", "plating share of LLI [%]",
                                 "reversible plating per charge, peak [mAh]", "test time [h]",
                                 "capacity loss per 100 h [%]"], mech)
    pair_rows = [[_label(p["a"]), _label(p["b"]), _label(p["pybamm_prefers"]), _label(p["blast_prefers"]),
                  "agree" if p["agree"] else "DISAGREE", f"{p['pybamm_difference_pp']:+.4f}",
                  f"{p['blast_difference_pp']:+.4f}"] for p in rk["pairs"]]
    pairs = markdown_table(["charger A", "charger B", "PyBaMM: less aging", "blast-lite: less aging",
                            "", "A - B, PyBaMM [pp]", "A - B, blast-lite [pp]"], pair_rows)
    per = [[cond[k]["label"], cond[k]["cycles"], cond[k]["charge_Ah_total"], cond[k]["cycle_s_mean"] / 60.0,
            cond[k]["V_max_V"], cond[k]["mode2_ticks"], cond[k]["soc_hat_error_end_max"],
            f"{cond[k]['capacity_hat_end_Ah_min']:.2f}-{cond[k]['capacity_hat_end_Ah_max']:.2f}",
            cond[k]["pybamm_steps"], cond[k]["run_wall_s"]] for k in keys]
    runs = markdown_table(["charger", "cycles", "charged [Ah]", "cycle [min]", "V_t max [V]", "Mode 2 ticks",
                           "BMS SOC error at cycle end, max", "BMS capacity estimate at cycle end [Ah]",
                           "PyBaMM steps", "run wall [s]"], per)
    parts = markdown_table(["charger", "blast-lite fade [%]", "calendar [%]", "cycling [%]", "break-in [%]"],
                           [[cond[k]["label"], f"{cond[k]['blast_fade_pct']:.4f}",
                             *[f"{cond[k][f'blast_{n}_pct']:.4f}" for n in BLAST_PARTS]] for k in keys])
    order = (f"PyBaMM order (least loss first): {', '.join(_label(k) for k in rk['order_pybamm'])}; "
             f"blast-lite: {', '.join(_label(k) for k in rk['order_blast'])}. The truths agree on "
             f"{rk['pairs_agreeing']} of {rk['pairs_total']} pairs (Kendall tau {rk['kendall_tau']:.2f}).")
    runs_title = ("Runs (BMS: the chargers' estimator at the end of each cycle; it is seeded each cycle with "
                  "its last SOC and V_c and the cell file's capacity and R):")
    paragraphs = ["Ranking by capacity loss after the last cycle (1 = least loss):", table, order,
                  "Mechanisms and time (continuous cycling: a slower charger spends more hours per cycle):",
                  mech_table, "blast-lite's parts of the fade (on the same histories):", parts,
                  "Pairs of chargers:", pairs, runs_title, runs]
    return "\n\n".join(paragraphs)


def _report(out: Path, summary: dict, keys, conds: list[str]) -> None:
    st = summary["settings"]
    intro = (f"{st['cycles']} cycles per charger and condition: charge SOC {st['soc_lo']} -> {st['soc_hi']} "
             f"with the charger under test, then the drive-cycle discharge back to {st['soc_lo']}, "
             f"continuously. Truth: {st['truth']}. Chargers designed from `{st['cell_file']}`. Second truth: "
             f"{st['second_truth']}. Wall time of this invocation {summary['aging_pybamm_study_s']:.0f} s "
             f"({summary['runs_executed']} runs executed, {summary['runs_reused']} reused from the sweep's "
             f"records{'' if st['executor'] == 'none' else '; ' + st['executor'] + ' executor'}, "
             f"{st['workers']} workers); the sweep ran {summary['sweep_elapsed_s']:.0f} s from the first "
             f"run's start to the last run's finish, the runs {summary['runs_wall_s_total']:.0f} s together.")
    agree = markdown_table(["condition", "pairs where the truths agree", "Kendall tau"],
                           [[c, f"{a['pairs_agreeing']} of {a['pairs_total']}", f"{a['kendall_tau']:.2f}"]
                            for c, a in summary["agreement"].items()])
    sections = [("Setup", intro), ("Where the two truths agree and disagree", agree)]
    for c in conds:
        cond = summary["conditions"][c]
        sections.append((_cond_title(c, cond["ambient_K"]), _condition_section(c, cond, keys)))
    figs = ["![capacity](capacity_vs_cycle.png)", "", "![plating vs SEI](plating_vs_sei.png)", "",
            "![charge profiles](charge_profiles.png)"]
    figs += ["", *[f"![charge profiles {c}](charge_profiles_{c}.png)" for c in conds[1:]]]
    sections.append(("Figures", "\n".join(figs)))
    write_report(out, "Chargers under a physics-based aging truth (PyBaMM) and blast-lite", sections)
