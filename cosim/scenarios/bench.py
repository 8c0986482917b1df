"""The usage bench: a charger, a plant and an aging truth over a usage schedule.

:func:`run_usage` drives any :class:`~cosim.control.session.SessionCharger` (a
ChargeController stack with the standard ports I, V_t, T -> I_cmd, T_inf_cmd) through a
:class:`~cosim.scenarios.schedule.Usage` for a horizon, on the plant of an
:class:`AgingTruth` (:class:`BlastTruth`: the plant FMU with blast-lite's capacity and
resistance fed back; a second truth implements the same four methods), and returns one
summary row per cycle (:class:`UsageResult`).

One :class:`~cosim.master.System` at 1 s steps holds the plant, the stack and the
:class:`UsageDriver` (the bench: it applies the drive's current, or the charger's
command within the power limit while plugged in). The bench runs from one schedule event
to the next (departures, arrivals, plug-ins, the charger's wake-up times, ambient
changes, and in continuous cycling the end of each drive as a stop condition) and calls
the charger between runs. The recorder keeps the samples of one cycle only: at the end
of each cycle (a departure in a periodic schedule, the end of a drive in continuous
cycling) they are reduced to a :data:`ROW_FIELDS` row, given to the truth (one
blast-lite update per cycle) and dropped; a year keeps ~10^4 rows, not 3 10^7 samples.

Multiple time scales (``rep_days``):

* ``rep_days=None`` (full resolution): every cycle co-simulated, the truth updated and
  fed back after each one.
* ``rep_days=r``: one schedule period (a cycle in continuous cycling, a day or a week
  otherwise) co-simulated every r days in a fresh System started from the previous
  one's state (plant SOC, V_c, T; the stack seeded with its estimates, the "BMS
  memory"); the truth and the charger's own aging counter carried over the periods in
  between (``TrueAging.repeat``). Each row then counts ``copies`` cycles.

Chunks for the truth share their boundary sample (their durations add up to the
elapsed time); samples at rest (I = 0 over a whole minute) are thinned to one a minute
before they reach blast-lite (its stressors are time integrals: same result to 1e-5 of
the fade, ``tests/test_usage.py``).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..blocks import Block
from ..cell import NOMINAL, Cell
from ..control.cellmodel import CellModel
from ..control.session import BmsSeed, ChargeSession, SessionCharger
from ..master import System
from .common import charge_time
from .schedule import Usage

DAY = 86400.0
PARKED, DRIVING, PLUGGED = 0, 1, 2
#: SOC at or above which time counts as "at high SOC" in the rows
HIGH_SOC = 0.8
#: a drive is cut short (the car is stranded) when the bench's SOC falls to this
SOC_STRANDED = 0.02
RECORDED = ("plant.SOC", "plant.T", "plant.V_t", "bench.I", "charger.mode", "plant.V_c")


# --- the bench block -------------------------------------------------------------------------
class UsageDriver(Block):
    """The bench between plant and charger: the current the cell sees.

    Inputs: ``I_cmd`` [A] (the charger's command), ``SOC`` [1] (the bench's own
    measurement, the plant's SOC), ``V_t`` [V] (for power profiles and the power limit).
    Outputs: ``I`` [A] applied to the cell (> 0 discharge), ``cycle_end`` (1 from the
    tick a continuous-cycling drive reaches its end SOC until :meth:`plug` re-arms it).

    Modes, set by the bench between runs: parked (I = 0), driving (the drive profile from
    ``t0``; a continuous drive ends itself at ``soc_end`` and plugs in), plugged (the
    charger's command, at most ``power_limit_W``; in continuous cycling the charge ends
    when the SOC reaches the target, or the charger has gone idle, and the next drive
    starts at that tick, ``t_charge_end``).
    """

    inputs = ("I_cmd", "SOC", "V_t")
    outputs = ("I", "cycle_end")
    units: ClassVar[dict[str, str]] = {"I_cmd": "A", "SOC": "1", "V_t": "V", "I": "A", "cycle_end": "1"}
    feedthrough = True
    initial_outputs = (0.0, 0.0)

    def __init__(self, name: str = "bench", *, power_limit_W: float = math.inf, step_s: float = 1.0,
                 min_charge_s: float = 30.0):
        super().__init__(name, None)
        self.power_limit_W = power_limit_W
        self.step_s = step_s
        self.min_charge_s = min_charge_s
        self.mode = PARKED
        self.cycle_end = 0.0
        self.continuous = False
        self.stranded = 0
        self.t_charge_end = None
        self._drive_next = None

    # --- set by the bench between runs ---------------------------------------------------------
    def park(self) -> None:
        self.mode = PARKED

    def drive(self, t0: float, drive, *, continuous: bool = False) -> None:
        """Start ``drive`` (a :class:`~cosim.scenarios.schedule.Drive`) at ``t0``."""
        p = drive.profile
        self.mode = DRIVING
        self.t0 = t0
        self.power = p.kind == "power"
        self.profile = p
        self.table = p.table(self.step_s)
        self.soc_end = drive.soc_end if drive.soc_end is not None else SOC_STRANDED
        self.continuous = continuous
        self._drive_next = drive

    def plug(self, t: float, soc_target: float, *, continuous: bool = False, next_drive=None) -> None:
        """Plugged in at ``t``; continuous cycling drives ``next_drive`` once charged."""
        self.mode = PLUGGED
        self.t_plug = t
        self.soc_target = soc_target
        self.continuous = continuous
        self._drive_next = next_drive
        self.cycle_end = 0.0
        self.t_charge_end = None

    # --- Block ------------------------------------------------------------------------------------
    def step(self, t, dt, u):
        mode = self.mode
        if mode == PLUGGED:
            I = u[0]
            P = self.power_limit_W
            if I < 0.0 and -I * u[2] > P:
                I = -P / u[2]
            if self.continuous and t - self.t_plug >= self.min_charge_s and (u[0] == 0.0 or u[1] >= self.soc_target):
                self.t_charge_end = t
                self.drive(t, self._drive_next, continuous=True)
                mode = DRIVING
            else:
                return (I, 0.0)
        if mode == DRIVING:
            if u[1] <= self.soc_end:
                if self.continuous:
                    self.mode = PLUGGED
                    self.cycle_end = 1.0
                else:
                    self.mode = PARKED
                    self.stranded += 1
                return (0.0, self.cycle_end)
            tau = t - self.t0
            tab = self.table
            x = tab[int(tau / self.step_s + 0.5) % len(tab)] if tab is not None else self.profile.value(tau)
            if self.power:
                x = x / u[2]
            return (x, 0.0)
        return (0.0, self.cycle_end)


# --- the aging truth -------------------------------------------------------------------------------
@dataclass
class Chunk:
    """One cycle's samples as the truth gets them: t [s], SOC, T [K], I [A]."""

    t: np.ndarray
    soc: np.ndarray
    T: np.ndarray
    I: np.ndarray


class AgingTruth(ABC):
    """What the bench needs of a degradation truth (blast-lite here; a physics-based one
    implements the same)."""

    label = "truth"

    @abstractmethod
    def plant(self, *, soc: float, T_K: float, v_c: float, T_inf_K: float, name: str = "plant") -> Block:
        """The plant block (inputs ``I``, ``T_inf``; outputs ``V_t``, ``T``, ``SOC``,
        ``V_c``) in the truth's current aging state."""

    @abstractmethod
    def end_cycle(self, system: System, t: float, chunk: Chunk) -> None:
        """Age over one finished cycle and give the plant its new state from tick ``t`` on."""

    @abstractmethod
    def skip(self, chunks: list[Chunk], copies: int) -> None:
        """Age over ``copies`` more repetitions of the cycles ``chunks`` (representative
        periods; a truth that cannot raises NotImplementedError)."""

    @abstractmethod
    def state(self) -> dict:
        """q, r, efc, t_s and the parts: fade_calendar, fade_cycle, fade_break_in,
        rise_calendar, rise_cycle (fractions)."""


class BlastTruth(AgingTruth):
    """blast-lite's LFP model (:class:`~cosim.aging.truth.TrueAging`) behind the plant FMU
    (external aging: theta = 1/(q Q0), R = r R0, set after every cycle)."""

    label = "blast-lite Lfp_Gr_SonyMurata3Ah_Battery (break-in kept)"

    def __init__(self, cell: Cell = NOMINAL, fmu=None, rel_step: float | None = 0.02, refresh_every: int = 3):
        from ..aging.truth import TrueAging

        self.truth = TrueAging(cell=cell, keep_history=False)
        self.cell = cell
        self.fmu = fmu
        self.rel_step, self.refresh_every = rel_step, refresh_every

    def plant(self, *, soc, T_K, v_c, T_inf_K, name="plant"):
        from .common import plant_block

        tr = self.truth
        return plant_block(soc, T0=T_K, theta=tr.theta, R=tr.R, external_aging=True, fmu=self.fmu, name=name,
                           extra_start={"V_c": v_c, "T_inf": T_inf_K})

    def end_cycle(self, system, t, chunk):
        self.truth.update(*thin_rest(chunk))
        system.at(t, "plant.theta_ext", self.truth.theta)
        system.at(t, "plant.R_ext", self.truth.R)

    def skip(self, chunks, copies):
        if copies <= 0:
            return
        tr = self.truth
        if len(chunks) == 1:  # the last update's chunk, repeated (TrueAging.repeat)
            tr.repeat(copies, rel_step=self.rel_step, refresh_every=self.refresh_every)
            return
        for _ in range(copies):
            for c in chunks:
                tr.update(*thin_rest(c))

    def state(self):
        tr = self.truth
        c = tr.components
        return {"q": tr.q, "r": tr.r, "efc": tr.efc, "t_s": tr.t_s,
                "fade_calendar": c["qLoss_LLI_t"], "fade_cycle": c["qLoss_LLI_EFC"],
                "fade_break_in": c["qLoss_BreakIn_EFC"] - 1e-10,  # blast-lite starts it at 1e-10
                "rise_calendar": c["rGain_LLI_t"], "rise_cycle": c["rGain_LLI_EFC"]}


def thin_rest(chunk: Chunk, every_s: float = 60.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, SOC, T) with samples inside rests (I = 0 on both sides) kept once per
    ``every_s``; every sample where the current is not zero, or changes, is kept."""
    t, I = chunk.t, chunk.I
    n = len(t)
    if n < 3:
        return t, chunk.soc, chunk.T
    rest = I == 0.0
    inner = np.zeros(n, dtype=bool)
    inner[1:-1] = rest[1:-1] & rest[:-2] & rest[2:]
    grid = np.floor((t - t[0]) / every_s)
    first_of_minute = np.concatenate(([True], grid[1:] != grid[:-1]))
    keep = ~inner | first_of_minute
    keep[-1] = True
    return t[keep], chunk.soc[keep], chunk.T[keep]


# --- per-cycle rows --------------------------------------------------------------------------------
ROW_FIELDS = (
    "t_start_s", "t_end_s", "copies", "q", "r", "efc", "fade_calendar", "fade_cycle", "fade_break_in",
    "rise_calendar", "rise_cycle", "Ah_driven", "Ah_charged", "Wh_driven", "t_plug_s", "t_charge_start_s",
    "t_charge_end_s", "charge_s", "charge_065_090_s", "T_max_charge_K", "V_max_charge_V", "T_max_K", "T_mean_K",
    "high_soc_s", "soc_departure", "soc_hat_departure", "soc_target", "soc_min", "soc_max",
    "theta_hat", "R_hat", "mode2_s", "stranded",
)


@dataclass
class _Cycle:
    """What the bench knows of the open cycle besides its samples."""

    t_start: float
    soc_hat_start: float = math.nan
    t_plug: float = math.nan
    t_depart: float = math.nan
    soc_target: float = math.nan
    soc_departure: float = math.nan
    soc_hat_departure: float = math.nan
    estimates: tuple = (math.nan,) * 4


def _row(chunk: Chunk, V: np.ndarray, mode: np.ndarray, cyc: _Cycle, truth: dict, copies: float,
         stranded: int) -> list[float]:
    t, soc, T, I = chunk.t, chunk.soc, chunk.T, chunk.I
    dt = np.diff(t)
    I0, V0 = I[:-1], V[:-1]
    plugged = (t[:-1] >= cyc.t_plug) if math.isfinite(cyc.t_plug) else np.zeros(len(dt), dtype=bool)
    if math.isfinite(cyc.t_depart):
        plugged &= t[:-1] < cyc.t_depart
    charging = plugged & (I0 < 0.0)
    drive = ~plugged
    Ah_dr = float(np.sum((I0 * dt)[drive])) / 3600.0
    Wh_dr = float(np.sum((I0 * V0 * dt)[drive])) / 3600.0
    Ah_ch = float(-np.sum((I0 * dt)[charging])) / 3600.0
    if charging.any():
        idx = np.flatnonzero(charging)
        t_cs, t_ce = float(t[idx[0]]), float(t[idx[-1] + 1])
        sel = slice(idx[0], idx[-1] + 2)
        t065 = charge_time(t[sel], soc[sel], 0.65, 0.90)
        T_max, V_max = float(T[sel].max()), float(V[sel].max())
    else:
        t_cs = t_ce = t065 = T_max = V_max = math.nan
    mid = 0.5 * (soc[1:] + soc[:-1])
    soc_dep = cyc.soc_departure
    if not math.isfinite(soc_dep) and math.isfinite(cyc.t_depart):
        soc_dep = float(np.interp(cyc.t_depart, t, soc))
    return [float(t[0]), float(t[-1]), copies, truth["q"], truth["r"], truth["efc"], truth["fade_calendar"],
            truth["fade_cycle"], truth["fade_break_in"], truth["rise_calendar"], truth["rise_cycle"],
            Ah_dr, Ah_ch, Wh_dr, cyc.t_plug, t_cs, t_ce, float(dt[charging].sum()), t065, T_max, V_max,
            float(T.max()), float(np.sum(0.5 * (T[1:] + T[:-1]) * dt) / (t[-1] - t[0])), float(dt[mid >= HIGH_SOC].sum()),
            soc_dep, cyc.soc_hat_departure, cyc.soc_target, float(soc.min()), float(soc.max()),
            cyc.estimates[2], cyc.estimates[3], float(dt[mode[:-1] == 2.0].sum()), float(stranded)]


@dataclass
class UsageResult:
    """Per-cycle rows (:data:`ROW_FIELDS`) of one charger over a schedule, and its log."""

    usage: Usage
    charger: SessionCharger
    rows: np.ndarray  # (n_cycles_simulated, len(ROW_FIELDS))
    final: dict  # the truth's final state
    wall_s: float
    mode: str  # "full" or "representative"
    profiles: dict = field(default_factory=dict)  # kept charge profiles, by cycle index
    chunks: dict = field(default_factory=dict)  # kept whole cycles (rest thinned), by cycle index

    def col(self, name: str) -> np.ndarray:
        return self.rows[:, ROW_FIELDS.index(name)]

    @property
    def cycles(self) -> float:
        return float(self.col("copies").sum())


# --- the bench ---------------------------------------------------------------------------------------
@dataclass
class BenchState:
    """Where a bench starts: time [s], plant SOC, V_c [V], T [K], and the BMS memory."""

    t: float
    soc: float
    v_c: float
    T: float
    seed: BmsSeed


class Bench:
    """One System: plant, the charger's stack, the bench block (see the module docstring)."""

    def __init__(self, usage: Usage, charger: SessionCharger, truth: AgingTruth, start: BenchState,
                 step_s: float = 1.0):
        self.usage, self.charger, self.truth = usage, charger, truth
        s = self.system = System(step_s, start_time=start.t)
        s.add(truth.plant(soc=start.soc, T_K=start.T, v_c=start.v_c, T_inf_K=usage.ambient(start.t)))
        self.ctrl = s.add(charger.make_stack(start.seed, "charger"))
        amb = usage.ambient(start.t)
        self.ctrl.T_inf_nominal = amb
        self.ctrl.initial_outputs = (0.0, amb) + tuple(self.ctrl.initial_outputs[2:])
        self.driver = s.add(UsageDriver("bench", power_limit_W=usage.power_limit_W, step_s=step_s))
        for src, dst in (("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"), ("bench.I", "charger.I"),
                         ("charger.I_cmd", "bench.I_cmd"), ("plant.SOC", "bench.SOC"), ("plant.V_t", "bench.V_t"),
                         ("bench.I", "plant.I"), ("charger.T_inf_cmd", "plant.T_inf")):
            s.connect(src, dst)
        s.record(list(RECORDED))
        self.t = start.t
        self.last = None  # the last recorded sample (t, SOC, T, V, I, mode)
        self._buf: list[np.ndarray] = []

    # --- running ------------------------------------------------------------------------------
    def run_to(self, t_end: float, stop=None) -> bool:
        """Run to ``t_end`` (or a stop condition); True if a stop condition fired."""
        if t_end <= self.t + 1e-9 and stop is None:
            return False
        r = self.system.run(t_end, stop=stop, finish=False)
        a = np.column_stack([r[n] for n in ("time",) + RECORDED])
        if len(a):
            self._buf.append(a)
            self.last = a[-1]
            self.t = float(a[-1, 0])
        return r.stop is not None

    def take_chunk(self) -> tuple[Chunk, np.ndarray, np.ndarray]:
        """The samples since the last chunk (with its last sample first): chunk, V_t, mode."""
        a = np.concatenate(self._buf, axis=0) if len(self._buf) > 1 else self._buf[0]
        self._buf = [a[-1:]]
        ch = Chunk(a[:, 0], a[:, 1], a[:, 2], a[:, 4])
        return ch, a[:, 3], a[:, 5]

    def state(self) -> BenchState:
        soc, v_c, theta, R = self.ctrl.estimates
        last = self.last
        return BenchState(self.t, float(last[1]), float(last[6]), float(last[2]), BmsSeed(soc, v_c, theta, R))

    def close(self) -> None:
        self.system.close()


def _mean_current(profile) -> float:
    """Mean discharge current of a drive profile [A] (power profiles: at the nominal cell's
    OCV at SOC 0.5, the charger's estimate)."""
    m = profile.mean_value
    return m if profile.kind != "power" else m / float(NOMINAL.ocv(0.5))


def _session(usage: Usage, charger, t_plug: float, t_depart: float | None, target: float, T_cell: float,
             dod: float) -> ChargeSession:
    drive = usage.drives[0]
    nxt = 0.0
    if usage.continuous:
        nxt = (target - drive.soc_end) * NOMINAL.capacity_C / max(_mean_current(drive.profile), 1e-9)
    return ChargeSession(t_plug_s=t_plug, t_depart_s=t_depart, soc_target=target,
                         power_limit_W=usage.power_limit_W, coolant_min_K=usage.coolant_floor(t_plug),
                         ambient_K=usage.ambient, T_cell_K=T_cell, dod=dod, max_charge_s=usage.max_charge_s,
                         next_drive_s=nxt)


def _drive_dod(usage: Usage) -> float:
    d = usage.drives[0]
    if usage.continuous:
        return usage.soc_departure - d.soc_end
    p = d.profile
    Ah = _mean_current(p) * d.duration_s / 3600.0
    return min(1.0, Ah / NOMINAL.capacity_Ah)


class _Runner:
    """Runs periods of a schedule on a bench, turning each finished cycle into a row."""

    def __init__(self, usage: Usage, charger: SessionCharger, truth: AgingTruth, keep_profiles=(), keep_chunks=()):
        self.usage, self.charger, self.truth = usage, charger, truth
        self.rows: list[list[float]] = []
        self.dod = _drive_dod(usage)
        self.keep_profiles = set(keep_profiles)
        self.keep_chunks = set(keep_chunks)
        self.profiles: dict = {}
        self.chunks: dict = {}

    def _finish_cycle(self, bench: Bench, cyc: _Cycle, copies: float = 1.0) -> Chunk:
        chunk, V, mode = bench.take_chunk()
        self.truth.end_cycle(bench.system, bench.t, chunk)
        self.charger.end_cycle(chunk.t, chunk.I, chunk.T, cyc.soc_hat_start if math.isfinite(cyc.soc_hat_start)
                               else float(chunk.soc[0]), 1.0)
        k = len(self.rows)
        self.rows.append(_row(chunk, V, mode, cyc, self.truth.state(), copies, bench.driver.stranded))
        bench.driver.stranded = 0
        if k in self.keep_chunks:
            t_, s_, T_ = thin_rest(chunk)
            keep = np.isin(chunk.t, t_)
            self.chunks[k] = {"t": t_, "soc": s_, "T": T_, "I": chunk.I[keep], "t_plug": cyc.t_plug,
                              "t_depart": cyc.t_depart}
        if k in self.keep_profiles:
            sel = chunk.I < 0.0
            if math.isfinite(cyc.t_plug):
                sel &= chunk.t >= cyc.t_plug
            if sel.any():
                i0, i1 = np.flatnonzero(sel)[[0, -1]]
                sl = slice(i0, i1 + 2)
                self.profiles[k] = {"t": chunk.t[sl] - chunk.t[i0], "I": chunk.I[sl], "soc": chunk.soc[sl],
                                    "T": chunk.T[sl], "day": chunk.t[0] / DAY}
        return chunk

    def _run_plugged(self, bench: Bench, t_until: float, wake: float | None, stop=None):
        """Run to ``t_until`` calling the charger at its wake times and at ambient changes.
        Returns (a stop condition fired, the charger's pending wake time)."""
        u = self.usage
        while True:
            t_amb = u.next_ambient_change(bench.t)
            t_next = min([t_until, t_amb] + ([wake] if wake is not None else []))
            t_next = max(t_next, bench.t + bench.system.h)
            if bench.run_to(t_next, stop=stop):
                return True, wake
            if wake is not None and bench.t >= wake - 1e-9:
                wake = self.charger.wake(bench.t, bench.ctrl)
            if bench.t >= t_amb - 1e-9:
                self.charger.set_ambient(bench.t, u.ambient(bench.t), bench.ctrl)
            if bench.t >= t_until - 1e-9:
                return False, wake

    # --- one period ---------------------------------------------------------------------------------
    def period_continuous(self, bench: Bench, copies: float = 1.0) -> list[Chunk]:
        """One cycle: plugged in at bench.t, charge, drive to soc_end (the stop)."""
        u, ch = self.usage, self.charger
        t = bench.t
        est = bench.ctrl.estimates
        cyc = _Cycle(t_start=t, soc_hat_start=est[0], t_plug=t, soc_target=u.soc_departure, estimates=est)
        T_cell = float(bench.last[2]) if bench.last is not None else u.ambient(t)
        bench.driver.plug(t, u.soc_departure, continuous=True, next_drive=u.drives[0])
        wake = ch.plug_in(t, _session(u, ch, t, None, u.soc_departure, T_cell, self.dod), bench.ctrl)
        stop = [("bench.cycle_end", ">=", 1.0)]
        horizon = t + 5 * DAY
        if not self._run_plugged(bench, horizon, wake, stop=stop)[0]:
            raise RuntimeError(f"{ch.label}: the cycle from t = {t:.0f} s did not end within 5 days")
        t_ce = bench.driver.t_charge_end
        cyc.t_depart = t_ce if t_ce is not None else math.nan
        ch.depart(bench.t, bench.ctrl)
        return [self._finish_cycle(bench, cyc, copies)]

    def period_periodic(self, bench: Bench, t_period: float, copies: float = 1.0) -> list[Chunk]:
        """One period from the departure of drive 0 at ``t_period``; a cycle ends at each
        departure (the last at t_period + period) or a day after its start."""
        u, ch = self.usage, self.charger
        chunks = []
        n = len(u.drives)
        cyc = _Cycle(t_start=bench.t, soc_hat_start=bench.ctrl.estimates[0])
        for k, d in enumerate(u.drives):
            t_dep = t_period + d.start_s - u.drives[0].start_s
            t_next = t_period + (u.drives[k + 1].start_s - u.drives[0].start_s if k + 1 < n else u.period_s)
            bench.run_to(t_dep)
            bench.driver.drive(bench.t, d)
            self._run_plugged(bench, t_dep + d.duration_s, None)
            bench.driver.park()
            wake = None
            if d.plug_in:
                t_plug = t_dep + d.duration_s + d.plug_in_delay_s
                self._run_plugged(bench, t_plug, None)
                target = u.departure_target(k + 1)
                cyc.t_plug, cyc.t_depart, cyc.soc_target = t_plug, t_next, target
                bench.driver.plug(t_plug, target)
                session = _session(u, ch, t_plug, t_next, target, float(bench.last[2]), self.dod)
                wake = ch.plug_in(t_plug, session, bench.ctrl)
                cyc.estimates = bench.ctrl.estimates
            # to the next departure; a cycle is closed a day after its start without one
            while True:
                t_cut = t_next if t_next - cyc.t_start <= DAY + 1.0 else cyc.t_start + DAY
                _, wake = self._run_plugged(bench, t_cut, wake)
                if bench.t >= t_next - 1e-9:
                    break
                chunks.append(self._finish_cycle(bench, cyc, copies))
                cyc = _Cycle(t_start=bench.t, soc_hat_start=bench.ctrl.estimates[0], t_plug=cyc.t_plug,
                             t_depart=cyc.t_depart, soc_target=cyc.soc_target, estimates=cyc.estimates)
            if d.plug_in:
                ch.depart(bench.t, bench.ctrl)
                bench.driver.park()
            cyc.soc_departure = float(bench.last[1])
            cyc.soc_hat_departure = bench.ctrl.estimates[0]
            chunks.append(self._finish_cycle(bench, cyc, copies))
            cyc = _Cycle(t_start=bench.t, soc_hat_start=bench.ctrl.estimates[0])
        return chunks


def run_usage(usage: Usage, charger: SessionCharger, truth: AgingTruth, days: float, *,
              rep_days: float | None = None, step_s: float = 1.0, keep_profiles=(), keep_chunks=(),
              progress: Callable[[float], None] | None = None) -> UsageResult:
    """``charger`` over ``days`` of ``usage`` under ``truth`` (module docstring)."""
    import time

    t_wall = time.perf_counter()
    runner = _Runner(usage, charger, truth, keep_profiles, keep_chunks)
    model: CellModel = charger.model
    t0 = 0.0 if usage.continuous else usage.drives[0].start_s
    end = t0 + days * DAY
    seed = BmsSeed(usage.soc_initial, 0.0, model.theta0, model.R0, sigma_soc=0.02, sigma_theta_rel=0.05)
    start = BenchState(t0, usage.soc_initial, 0.0, usage.ambient(t0), seed)
    span = None if usage.continuous else usage.period_s
    if rep_days is None:
        bench = Bench(usage, charger, truth, start, step_s)
        try:
            t_period = t0
            while bench.t < end - 1.0:
                if usage.continuous:
                    runner.period_continuous(bench)
                else:
                    runner.period_periodic(bench, t_period)
                    t_period += span
                if progress is not None:
                    progress(bench.t)
        finally:
            bench.close()
        mode = "full"
    else:
        t_period = t0
        state = start
        while t_period < end - 1.0:
            bench = Bench(usage, charger, truth, state, step_s)
            try:
                n_rows = len(runner.rows)
                if usage.continuous:
                    chunks = runner.period_continuous(bench)
                else:
                    chunks = runner.period_periodic(bench, t_period)
                state = bench.state()
            finally:
                bench.close()
            dur = bench.t - t_period
            remaining = end - bench.t
            n_rep = 1 + max(0, round(min(rep_days * DAY - dur, remaining) / dur))
            if n_rep > 1:
                truth.skip(chunks, n_rep - 1)
                for c in chunks:
                    charger.end_cycle(c.t, c.I, c.T, float(c.soc[0]), n_rep - 1)
                st = truth.state()
                for row in runner.rows[n_rows:]:
                    row[ROW_FIELDS.index("copies")] = float(n_rep)
                last = runner.rows[-1]
                for key in ("q", "r", "efc", "fade_calendar", "fade_cycle", "fade_break_in", "rise_calendar",
                            "rise_cycle"):
                    last[ROW_FIELDS.index(key)] = st[key]
            t_period = bench.t + (n_rep - 1) * dur
            state = BenchState(t_period, state.soc, state.v_c, state.T, state.seed)
            if progress is not None:
                progress(t_period)
        mode = "representative"
    return UsageResult(usage, charger, np.array(runner.rows, dtype=float), truth.state(),
                       time.perf_counter() - t_wall, mode, runner.profiles, runner.chunks)
