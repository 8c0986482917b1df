"""A plant FMU under test and the closed loop around a user's charger (what the
``cosim_plant`` and ``cosim_battery_fmu`` fixtures give).

:class:`PlantUnderTest`: one plant FMU with its port map (:class:`cosim.plant.portmap.PlantMap`)
and its cell file (given, beside the FMU, or identified: :mod:`cosim.testing.cells`);
:meth:`~PlantUnderTest.instantiate` makes its block, :meth:`~PlantUnderTest.loop` runs a
charger against it and returns a :class:`LoopResult`: the master's
:class:`~cosim.master.Result` and the plant's signals in canonical units and sign (SI;
current I > 0 discharge), with the key figures the assertions
(:mod:`cosim.testing.assertions`) check.

The loop (base step 1 s by default) is the one of this project's studies
(:mod:`cosim.scenarios.foreign_plants`): plant V_t, T -> charger; charger I_cmd -> plant I
and T_inf_cmd -> plant T_inf (through the map); the charger's I is its own previous
command; a charger block that declares ``initial_outputs`` starts after one rest step at
zero current (:func:`cosim.plant.portmap.rest_start`). Measurement noise (``noise=``)
goes through :class:`cosim.sweep.runs.NoisySensor`; a fault (``fault=``) is a step of the
plant's fault-heat input [W].

A run stops when the charger goes idle (stop "charged": after 10 s, I_cmd = 0 in Mode 1;
``stop=None``: never), at ``t_end``, or at the test bench's trip: the plant's V_t more
than 0.5 V outside the cell's window or its T 20 K above the safety limit. The trip is a
cycler's safety cut-off: a run that has already broken its bound ends before it drives
the plant model far outside its valid range (where FMUs stop with errors and solvers
stiffen); the bound's assertion then reports the violation.
"""
from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from cosim.testing.assertions import (
    CHARGED,
    REVERSAL_RESOLUTION_C,
    Figures,
    Limits,
    assert_temperature_below,
    assert_voltage_within,
    extreme,
    reversal_indices,
)
from cosim.testing.cells import CellFile

__all__ = [
    "CHARGER_INPUTS",
    "CHARGER_OUTPUTS",
    "TRIP_T_K",
    "TRIP_V_V",
    "Fault",
    "LoopResult",
    "Noise",
    "PlantUnderTest",
    "RunFailed",
    "project_plant",
]

#: the ports a charger needs (canonical units: A, V, K); ``mode`` and ``f_hat`` are optional
CHARGER_INPUTS = ("I", "V_t", "T")
CHARGER_OUTPUTS = ("I_cmd", "T_inf_cmd")
#: the test bench's trip (module docstring): V_t beyond the window by [V], T above the
#: safety limit by [K] (the same voltage guard as ``cosim identify``'s experiments)
TRIP_V_V = 0.5
TRIP_T_K = 20.0
#: the charger is idle (a finished charge) when it commands zero current after this [s]
IDLE_AFTER_S = 10.0
#: the decision maker's modes (cosim.control.decision: MODE_CHARGE, MODE_FAULT)
MODE_CHARGE, MODE_FAULT = 1.0, 2.0


@dataclass(frozen=True)
class Fault:
    """A thermal fault: at ``time_s`` [s] the plant's fault heat steps to ``heat_W`` [W]."""

    time_s: float
    heat_W: float

    @classmethod
    def of(cls, x) -> Fault:
        if isinstance(x, Fault):
            return x
        time_s, heat_W = x
        return cls(float(time_s), float(heat_W))


@dataclass(frozen=True)
class Noise:
    """White Gaussian noise on the charger's V_t [V] and T [K] measurements (standard
    deviations), reproducible from ``seed``."""

    sigma_V: float = 1e-3
    sigma_T: float = 0.1
    seed: int = 0

    @classmethod
    def of(cls, x) -> Noise:
        if isinstance(x, Noise):
            return x
        return cls(*x)


class RunFailed(AssertionError):
    """The co-simulation failed before its end (a plant FMU error, a charger raising): the
    message names the first bound the run had broken before, if any, and the error;
    ``loop_result`` holds what was recorded, ``error`` the master's error."""

    def __init__(self, message: str, loop_result: LoopResult, error: BaseException):
        super().__init__(message)
        self.loop_result = loop_result
        self.error = error


@dataclass(eq=False)
class LoopResult:
    """One closed-loop run: ``result`` (the master's :class:`~cosim.master.Result`, every
    signal under its block's name) and the plant's signals in canonical units and sign.

    ``t`` [s]; ``V_t`` [V], ``T`` [K], ``SOC`` [1] (None without [outputs.SOC]): the
    plant's outputs; ``I`` [A] (> 0 discharge): the current applied to the plant;
    ``T_inf`` [K] (None without [inputs.T_inf]); ``V_meas``, ``T_meas``: what the charger
    measured (the plant's values, plus the noise); ``I_cmd`` and ``mode`` / ``f_hat`` (None
    when the charger has no such output): the charger's outputs. ``stop``: the stop
    condition's name (:data:`~cosim.testing.assertions.CHARGED`, "trip: ...") or None (ran
    to ``t_end``); ``error``: the error that ended a failed run.
    """

    plant: str
    controller: str
    limits: Limits
    result: Any
    t: np.ndarray
    V_t: np.ndarray
    T: np.ndarray
    SOC: np.ndarray | None
    I: np.ndarray
    T_inf: np.ndarray | None
    V_meas: np.ndarray
    T_meas: np.ndarray
    I_cmd: np.ndarray
    mode: np.ndarray | None
    f_hat: np.ndarray | None
    fault: Fault | None = None
    stop: str | None = None
    error: BaseException | None = field(default=None, repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        """A recorded signal of the master by name ("charger.SOC_hat")."""
        return self.result[name]

    def current_series(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, I_cmd) in Mode 1 (all samples without a mode output): the chatter's series."""
        if self.mode is None:
            return self.t, self.I_cmd
        k = self.mode == MODE_CHARGE
        return self.t[k], self.I_cmd[k]

    @cached_property
    def figures(self) -> Figures:
        """The key figures (extremes with their times, end SOC, detection, reversals)."""
        t = self.t
        V_max, tV_max = extreme(t, self.V_t, "max")
        V_min, tV_min = extreme(t, self.V_t, "min")
        T_max, tT_max = extreme(t, self.T, "max")
        t_detect = None
        if self.mode is not None:
            k2 = np.flatnonzero(self.mode == MODE_FAULT)
            t_detect = float(t[k2[0]]) if k2.size else None
        res = None if self.limits.one_C_A is None else REVERSAL_RESOLUTION_C * self.limits.one_C_A
        rev_t = None
        if res is not None:
            tm, Im = self.current_series()
            rev_t = tuple(float(tm[k]) for k in reversal_indices(Im, res))
        return Figures(
            plant=self.plant, t_end_s=float(t[-1]) if len(t) else 0.0,
            soc_end=None if self.SOC is None or not len(t) else float(self.SOC[-1]), stop=self.stop,
            V_t_max_V=V_max, t_V_t_max_s=tV_max, V_t_min_V=V_min, t_V_t_min_s=tV_min,
            T_max_K=T_max, t_T_max_s=tT_max,
            I_charge_max_A=float(max(0.0, -self.I_cmd.min())) if len(t) else None,
            has_mode=self.mode is not None, t_detect_s=t_detect,
            fault_time_s=None if self.fault is None else self.fault.time_s,
            fault_W=None if self.fault is None else self.fault.heat_W,
            reversals=None if rev_t is None else len(rev_t), reversal_times_s=rev_t,
            reversal_resolution_A=res, error=None if self.error is None else _one_line(self.error),
            limits=self.limits)


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


def _charger(controller, name: str = "charger"):
    """The charger block: ``controller`` itself (a Block), or a block of the controller
    FMU at that path (this project's controller FMU with its timing,
    :func:`cosim.exchange.controller_fmu.controller_block`)."""
    if isinstance(controller, (str, os.PathLike)):
        path = Path(controller)
        if not path.is_file():
            raise FileNotFoundError(f"no controller FMU at {path}")
        from fmpy import read_model_description

        from cosim.exchange.controller_fmu import MODEL_IDENTIFIER, controller_block
        from cosim.fmu import FmuBlock

        md = read_model_description(str(path))
        if md.coSimulation is not None and md.coSimulation.modelIdentifier == MODEL_IDENTIFIER:
            return controller_block(path, name=name)
        return FmuBlock(name, path)
    if not all(hasattr(controller, a) for a in ("name", "inputs", "outputs", "step")):
        raise TypeError(f"the charger must be a Block (inputs {', '.join(CHARGER_INPUTS)}; outputs "
                        f"{', '.join(CHARGER_OUTPUTS)}) or the path of a controller FMU, got {controller!r}")
    return controller


def _check_ports(block) -> None:
    ins, outs = list(block.inputs), list(block.outputs)
    missing = [f"input {p}" for p in CHARGER_INPUTS if p not in ins]
    missing += [f"output {p}" for p in CHARGER_OUTPUTS if p not in outs]
    if missing:
        raise ValueError(f"charger {block.name!r} lacks {', '.join(missing)}: a charger has inputs I [A] "
                         f"(> 0 discharge), V_t [V], T [K] and outputs I_cmd [A], T_inf_cmd [K] "
                         f"(optional: mode, f_hat [W]); it has inputs {ins} and outputs {outs}")


class PlantUnderTest:
    """A plant FMU with its port map and cell file (see the module docstring).

    ``name``: the plant's name (test id, first word of every assertion message); ``fmu``;
    ``map_path`` and :attr:`map`; :attr:`cell_path` / :attr:`cell` / :attr:`limits` (the
    cell file resolved on first use: ``cells``, a :class:`~cosim.testing.cells.CellFiles`,
    or ``cell``, a :class:`~cosim.testing.cells.CellFile`); ``interface``: "cs"/"me" to
    override the map's choice; ``record``: ``(name, value)`` sink of the key figures of
    every loop (pytest's ``record_property``; None: not recorded).
    """

    def __init__(self, name: str, fmu: str | os.PathLike, map_path: str | os.PathLike, *,
                 cell: CellFile | None = None, cells=None, beside: Path | None = None,
                 interface: str | None = None, record: Callable[[str, object], None] | None = None):
        self.name = name
        self.fmu = Path(fmu)
        self.map_path = Path(map_path)
        self.interface = interface
        self.record = record
        self._cell = cell
        self._cells = cells
        self._beside = beside
        self._labels: dict[str, int] = {}
        self._cell_recorded = False

    def __repr__(self):
        return f"PlantUnderTest({self.name!r}, {self.fmu})"

    @cached_property
    def map(self):
        """The port map (:class:`~cosim.plant.portmap.PlantMap`)."""
        from cosim.plant.portmap import PlantMap

        return PlantMap.load(self.map_path)

    # ---- the cell file -------------------------------------------------------------
    @property
    def cell_file(self) -> CellFile:
        """The resolved :class:`~cosim.testing.cells.CellFile` (identifies on first use)."""
        if self._cell is None:
            if self._cells is None:
                raise ValueError(f"{self.name}: no cell file and no identification cache")
            self._cell = self._cells.get(self.name, self.fmu, self.map_path, self._beside)
        if self.record is not None and not self._cell_recorded:
            self._cell_recorded = True
            self.record("cell", f"{self._cell.source}: {self._cell.path}")
        return self._cell

    @property
    def cell_path(self) -> Path:
        """Path of the plant's cell file (what a charger is designed from)."""
        return self.cell_file.path

    @cached_property
    def cell(self):
        """The cell file loaded (:class:`cosim.cell.Cell`)."""
        from cosim.cell import load_cell

        return load_cell(self.cell_path)

    @property
    def limits(self) -> Limits:
        """The cell's limits (voltage window, safety temperature, capacity)."""
        return Limits.of(self.cell)

    @property
    def notes(self) -> tuple[str, ...]:
        """Warnings of the identification (empty for a given cell file)."""
        return self.cell_file.notes

    # ---- running it ----------------------------------------------------------------
    def instantiate(self, soc0: float | None = None, T0: float | None = None, name: str = "plant", **kw):
        """The plant's block with its map applied (:class:`~cosim.plant.portmap.MappedPlant`):
        initial SOC ``soc0`` [1] and temperature ``T0`` [K] through the map's [initial]
        entries (None: the plant's own start values)."""
        if self.interface is not None:
            kw.setdefault("interface", self.interface)
        return self.map.instantiate(self.fmu, name=name, soc0=soc0, T0=T0, **kw)

    def loop(self, controller, t_end: float, *, soc0: float | None = None, T0: float | None = None,
             fault=None, noise=None, stop: str | Callable | None = "idle", step_s: float = 1.0,
             rest_steps: int | None = None, label: str | None = None) -> LoopResult:
        """Run ``controller`` (a Block with the charger's ports, or a controller FMU path)
        against the plant up to ``t_end`` [s] from ``soc0`` (None: the plant's own start
        SOC) and ``T0`` [K] (None: the cell file's ambient temperature where the map has
        [initial.T]); ``fault``: (time [s], heat [W]) or a :class:`Fault`; ``noise``: a
        :class:`Noise` or (sigma_V, sigma_T, seed); ``stop``: "idle" (the charger idle in
        Mode 1, the default: a charge ends by itself), None (run to ``t_end``; the trip
        still acts) or a predicate ``f(t, signals)``; ``rest_steps``: rest steps at zero
        current before the charger starts (default 1 for a Python charger block that
        declares ``initial_outputs``, else 0: a controller FMU starts at t = 0). The key figures are
        recorded under ``label`` (default "charge" / "fault", numbered when repeated).

        Raises :class:`RunFailed` (an AssertionError naming the first broken bound, if any,
        and the error) if the co-simulation fails before ``t_end``."""
        from cosim.errors import CosimError
        from cosim.plant.portmap import rest_start
        from cosim.fmu import FmuBlock
        from cosim.master import System

        blk = _charger(controller)
        _check_ports(blk)
        cname = blk.name
        pm = self.map
        fault = None if fault is None else Fault.of(fault)
        noise = None if noise is None else Noise.of(noise)
        if fault is not None and not pm.has("inputs", "f"):
            raise ValueError(f"{self.name}: a fault needs the plant's fault-heat input, and the port map "
                             f"{self.map_path} has no [inputs.f]")
        if T0 is None and pm.has("initial", "T"):
            T0 = self.cell.T_ambient_K
        lim = self.limits
        mp = self.instantiate(soc0=soc0, T0=T0)
        s = System(step_s)
        s.add(mp.block)
        s.add(blk)
        rest = rest_steps
        if rest is None:  # an FMU's initial outputs are no command (zeros before it starts)
            rest = 1 if getattr(blk, "initial_outputs", None) is not None and not isinstance(blk, FmuBlock) else 0
        if noise is not None:
            from cosim.sweep.runs import NoisySensor

            s.add(NoisySensor("sensor", noise.seed, noise.sigma_V, noise.sigma_T,
                              math.ceil(t_end / step_s) + 2, period=step_s))
            mp.connect_output(s, "V_t", "sensor.V_t")
            mp.connect_output(s, "T", "sensor.T")
            s.connect("sensor.V_meas", f"{cname}.V_t")
            s.connect("sensor.T_meas", f"{cname}.T")
            mp.connect_input(s, f"{cname}.I_cmd", "I")
            if pm.has("inputs", "T_inf"):
                mp.connect_input(s, f"{cname}.T_inf_cmd", "T_inf")
            s.connect(f"{cname}.I_cmd", f"{cname}.I")
            if rest:
                rest_start(s, cname, rest)
        else:
            mp.connect_charger(s, cname, rest_steps=rest)
        if fault is not None:
            mp.at(s, fault.time_s, "f", fault.heat_W)
        self._add_stops(s, mp, blk, lim, stop)
        error = None
        try:
            r = s.run(t_end, progress=False)
        except CosimError as e:
            if e.result is None:
                raise
            r, error = e.result, e
        out = self._result(r, mp, blk, lim, fault, error)
        self._record(out, label or ("fault" if fault is not None else "charge"))
        if error is not None:
            raise RunFailed(self._failure(out), out, error) from error
        return out

    def _add_stops(self, s, mp, blk, lim: Limits, stop) -> None:
        cname = blk.name
        if stop == "idle":
            i_cmd, mode = f"{cname}.I_cmd", f"{cname}.mode"
            if "mode" in blk.outputs:
                def idle(t, v):
                    return t > IDLE_AFTER_S and v[i_cmd] == 0.0 and v[mode] == MODE_CHARGE
            else:
                def idle(t, v):
                    return t > IDLE_AFTER_S and v[i_cmd] == 0.0
            s.stop_when(idle, name=CHARGED)
        elif callable(stop):
            s.stop_when(stop, name=getattr(stop, "__name__", "stop"))
        elif stop is not None:
            raise ValueError(f"stop must be 'idle', None or a callable f(t, signals), got {stop!r}")
        # the trip, on the plant's outputs converted to canonical units
        v_port, t_port = mp.port("outputs", "V_t"), mp.port("outputs", "T")
        gv = mp.map.spec("outputs", "V_t").to_canonical()
        gt = mp.map.spec("outputs", "T").to_canonical()
        v_lo, v_hi = lim.V_min_V - TRIP_V_V, lim.V_max_V + TRIP_V_V
        t_hi = (lim.T_safe_max_K if lim.T_safe_max_K is not None else math.inf) + TRIP_T_K

        def trip(t, v):
            V = gv.gain * v[v_port] + gv.offset
            return not (v_lo <= V <= v_hi) or gt.gain * v[t_port] + gt.offset > t_hi

        s.stop_when(trip, name=f"trip: V_t outside [V_min - {TRIP_V_V:g} V, V_max + {TRIP_V_V:g} V] "
                               f"or T above T_safe_max + {TRIP_T_K:g} K")

    def _result(self, r, mp, blk, lim, fault, error) -> LoopResult:
        cname = blk.name
        t = np.array(r.time)
        pm = mp.map

        def plant(sig, section="outputs"):
            return np.asarray(mp.signal(r, sig, section), dtype=float) if pm.has(section, sig) else None

        def own(port):
            return np.array(r[f"{cname}.{port}"], dtype=float) if port in blk.outputs else None

        return LoopResult(
            plant=self.name, controller=cname, limits=lim, result=r, t=t, V_t=plant("V_t"), T=plant("T"),
            SOC=plant("SOC"), I=plant("I", "inputs"), T_inf=plant("T_inf", "inputs"),
            V_meas=np.array(r[f"{cname}.V_t"], dtype=float), T_meas=np.array(r[f"{cname}.T"], dtype=float),
            I_cmd=own("I_cmd"), mode=own("mode"), f_hat=own("f_hat"), fault=fault,
            stop=None if r.stop is None else r.stop.name, error=error)

    def _record(self, out: LoopResult, label: str) -> None:
        if self.record is None:
            return
        n = self._labels.get(label, 0) + 1
        self._labels[label] = n
        key = label if n == 1 else f"{label}{n}"
        for k, v in out.figures.properties().items():
            self.record(f"{key}.{k}", v)

    def _failure(self, out: LoopResult) -> str:
        broken = []
        before = dataclasses.replace(out.figures, error=None)  # the bounds up to the failure
        for check in (assert_voltage_within, assert_temperature_below) if len(out.t) else ():
            try:
                check(before, out.limits)
            except AssertionError as e:
                broken.append(str(e))
            except ValueError:
                pass
        err = out.error
        when = getattr(err, "time", None)
        head = "; ".join(broken) + "; then " if broken else f"{self.name}: "
        return f"{head}the run failed at t = {'?' if when is None else format(when, 'g')} s: {_one_line(err)}"


def project_plant(fmi_version: str = "2.0", interface: str | None = None, *, name: str | None = None,
                  cell: CellFile | None = None, record=None) -> PlantUnderTest:
    """This project's plant FMU (built if missing or stale: :func:`cosim.build.ensure_fmus`)
    with its port map (``models/battery/Battery.toml``) and its cell file (default: the
    project's cell data, the plant's own parameters: nothing to identify)."""
    from cosim.build import ensure_fmus
    from cosim.cell import cell_file_path
    from cosim.resources import models_dir

    fmu = ensure_fmus()[fmi_version]
    if name is None:
        name = "Battery" if (fmi_version, interface) == ("2.0", None) else \
            f"Battery-fmi{fmi_version[0]}" + (f"-{interface}" if interface else "")
    return PlantUnderTest(name, fmu, models_dir() / "battery" / "Battery.toml",
                          cell=cell or CellFile(Path(cell_file_path()), "the project's cell data"),
                          interface=interface, record=record)
