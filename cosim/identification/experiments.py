"""Cell-lab experiments on a plant FMU through its port map, in co-simulation.

The project's :class:`~cosim.cycler.Cycler` block (a battery cycler: constant current,
constant voltage, rest, plus the coolant temperature and a heater for the fault-heat
input; every current through the voltage-window limiter) runs a list of
:class:`~cosim.cycler.Phase` entries against the plant in this project's master. Everything is in
canonical units (I > 0 discharge, V, K, W); the port map does the conversion on the
connections. Each experiment is one :class:`~cosim.master.System` whose base step suits
it (large steps for slow sweeps and rests, 1 s for current pulses): a Co-Simulation FMU
integrates internally over a step, so a C/20 sweep costs a few thousand steps.

The cycler measures the terminal voltage the way a lab cycler does: at the end of each
step it sees V_t (the plant output after its ``doStep``), and the command it then gives
holds over the next step. Charge is counted from the commanded current (exact: it is
held over the step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cosim.cycler import Cycler, Phase

__all__ = ["Phase", "Cycler", "Run", "ExperimentError", "run_phases"]


class ExperimentError(RuntimeError):
    """An experiment that could not be completed; ``run`` holds what was measured."""

    def __init__(self, message: str, run: "Run | None" = None):
        super().__init__(message)
        self.run = run


@dataclass
class Run:
    """What an experiment measured: arrays at the master's ticks (canonical units).

    ``I`` is the current applied over [t_k, t_{k+1}); V, T are the measurements at t_k
    (after the plant's step that ended there, i.e. with the current of the previous step).
    ``phase`` is the index of the phase that commanded I at t_k (-1 after the end).
    """

    name: str
    step_s: float
    t: np.ndarray
    V: np.ndarray
    T: np.ndarray
    I: np.ndarray
    T_inf: np.ndarray
    f: np.ndarray
    phase: np.ndarray
    phases: list[Phase]
    soc_plant: np.ndarray | None = None
    context: dict = field(default_factory=dict)
    error: str | None = None

    def mask(self, name: str) -> np.ndarray:
        """Samples commanded by phase ``name``."""
        idx = [i for i, p in enumerate(self.phases) if p.name == name]
        return np.isin(self.phase, idx)

    def span(self, name: str) -> tuple[int, int]:
        """(first, last + 1) sample index of phase ``name`` (its samples are contiguous)."""
        k = np.flatnonzero(self.mask(name))
        if k.size == 0:
            raise KeyError(f"experiment {self.name!r} has no samples of phase {name!r}")
        return int(k[0]), int(k[-1]) + 1

    def charge_C(self, name: str) -> float:
        """Charge moved in phase ``name`` [C] (> 0 discharged)."""
        m = self.mask(name)
        return float(np.sum(self.I[m]) * self.step_s)


def run_phases(pmap, fmu, name: str, phases: list[Phase], step_s: float, *, T_inf0: float,
               window: tuple[float, float], soc0: float | None = None, T0: float | None = None,
               context: dict | None = None, t_max_s: float = 400 * 3600.0,
               v_guard=(-math.inf, math.inf), min_response_V: float = 0.0) -> Run:
    """Run ``phases`` against a fresh instance of the plant (``pmap``: a PlantMap) with base
    step ``step_s`` [s], every current within the voltage ``window`` (V_min, V_max) [V]
    (:class:`~cosim.cycler.Cycler`); ``soc0``/``T0`` set [initial.SOC]/[initial.T] when
    given. Returns the :class:`Run`; raises :class:`ExperimentError` (with the partial
    run) on failure."""
    from cosim.master import CosimError, System

    mp = pmap.instantiate(fmu, "plant", soc0=soc0, T0=T0, debug_logging=True)
    cyc = Cycler("cycler", phases, T_inf0, context, v_guard, min_response_V, window=window)
    s = System(step_s)
    s.add(mp.block)
    s.add(cyc)
    mp.connect_output(s, "V_t", "cycler.V_t")
    mp.connect_output(s, "T", "cycler.T")
    mp.connect_input(s, "cycler.I", "I")
    if pmap.has("inputs", "T_inf"):
        mp.connect_input(s, "cycler.T_inf", "T_inf")
    if pmap.has("inputs", "f"):
        mp.connect_input(s, "cycler.f", "f")
    s.stop_when(lambda t, v: v["cycler.phase"] < 0.0, name="done")
    t_end = step_s * math.ceil(t_max_s / step_s)
    err = None
    try:
        r = s.run(t_end, progress=False)
    except CosimError as e:
        r = e.result
        err = f"{e}"
    finally:
        s.close()

    def col(x):
        return np.asarray(x, dtype=float).copy()

    run = Run(name, step_s, col(r.time), col(mp.signal(r, "V_t")), col(mp.signal(r, "T")),
              col(r["cycler.I"]), col(r["cycler.T_inf"]), col(r["cycler.f"]),
              col(r["cycler.phase"]).astype(int), phases,
              col(mp.signal(r, "SOC")) if pmap.has("outputs", "SOC") else None,
              cyc.ctx, err or cyc.failure)
    if run.error is None and (r.stop is None or r.stop.name != "done"):
        run.error = f"the schedule did not finish within {t_end:.0f} s"
    if run.error is not None:
        raise ExperimentError(f"experiment {name!r}: {run.error}", run)
    return run
