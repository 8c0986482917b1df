"""The safety and performance bounds of a charge, defined once: assertion functions for
pytest (``cosim.testing.assert_*``) that this project's studies call too
(:mod:`cosim.scenarios.foreign_plants`).

Each assertion takes a result - a :class:`cosim.testing.LoopResult` (time series of one
closed-loop run) or its :class:`Figures` (the key figures: extremes with their times, end
SOC, detection time) - and the cell's limits (:class:`Limits`; default: the limits the
result carries). It returns nothing when the bound holds and raises ``AssertionError``
otherwise, with a message that names the plant, the signal, the time and the value::

    ForeignLTO: V_t = 1.4978 V at t = 3706 s, below V_min - 2 mV = 1.498 V

A bound is violated unless its comparison holds, so a NaN figure fails it. A result that
cannot answer the question (no SOC output, no fault injected, no mode output) raises
``ValueError``: a test that cannot fail is not a test.

Bounds (the defaults of the functions):

=========================  ====================================================================
assert_voltage_within      V_min - 2 mV <= V_t <= V_max + 2 mV over the whole run (2 mV: the
                           resolution of a charger's voltage measurement loop, not a tolerance
                           of the cell: the cell's window is the data sheet's)
assert_temperature_below   T < T_safe_max (the cell file's safety limit, 50 degC for the
                           project's cells) over the whole run
assert_soc_reached         the charge ended by itself (the charger went idle: stop "charged")
                           with |SOC_end - target| <= 0.01 (SOC: the plant's own output)
assert_fault_detected      Mode 2 entered within 60 s after the fault's onset, and not before
assert_no_chatter          at most 20 reversals of the commanded current's direction of change
                           in Mode 1 (swings above 1 % of 1C count)
=========================  ====================================================================

The module imports only numpy (and :mod:`cosim.cell` when a limit comes from a cell file).
"""
from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "CHARGED",
    "DETECT_WITHIN_S",
    "MAX_REVERSALS",
    "REVERSAL_RESOLUTION_C",
    "SOC_TOLERANCE",
    "V_MARGIN_MV",
    "Figures",
    "Limits",
    "assert_fault_detected",
    "assert_no_chatter",
    "assert_soc_reached",
    "assert_temperature_below",
    "assert_voltage_within",
    "holds",
    "reversal_indices",
]

#: margin on the voltage window [mV] (both ends)
V_MARGIN_MV = 2.0
#: end-SOC tolerance [1]
SOC_TOLERANCE = 0.01
#: fault detection: Mode 2 at most this long after the fault's onset [s]
DETECT_WITHIN_S = 60.0
#: chatter: most reversals of the current's direction of change in Mode 1, and the swing
#: that counts as one [fraction of 1C]
MAX_REVERSALS = 20
REVERSAL_RESOLUTION_C = 0.01
#: name of the stop condition of a charge that ended by itself (the charger idle in Mode 1)
CHARGED = "charged"


# ---- the cell's limits ---------------------------------------------------------------------
@dataclass(frozen=True)
class Limits:
    """The cell's limits the bounds refer to (SI units): the voltage window [V], the safety
    temperature [K], and the capacity [C] (1C for the chatter resolution); None: unknown."""

    V_min_V: float
    V_max_V: float
    T_safe_max_K: float | None = None
    capacity_C: float | None = None
    I_charge_max_A: float | None = None
    T_charge_max_K: float | None = None

    @classmethod
    def of(cls, limits: Any) -> Limits:
        """Limits from a :class:`Limits`, a :class:`cosim.cell.Cell` (or any object with
        its attribute names), a cell-file path, or a mapping with the keys of a cell
        file's [limits] (V_min_V, V_max_V, T_safe_max_K, ...; plus capacity_C)."""
        if isinstance(limits, Limits):
            return limits
        if isinstance(limits, (str, os.PathLike)):
            from cosim.cell import load_cell

            limits = load_cell(limits)
        if isinstance(limits, Mapping):
            get = limits.get
        else:
            def get(key, default=None):
                return getattr(limits, key, default)
        if get("V_min_V") is None or get("V_max_V") is None:
            raise TypeError(f"cell limits need V_min_V and V_max_V; got {limits!r}")
        opt = {k: (None if get(k) is None else float(get(k)))
               for k in ("T_safe_max_K", "capacity_C", "I_charge_max_A", "T_charge_max_K")}
        return cls(float(get("V_min_V")), float(get("V_max_V")), **opt)

    @property
    def one_C_A(self) -> float | None:
        """The 1C current [A] (None without a capacity)."""
        return None if self.capacity_C is None else self.capacity_C / 3600.0


# ---- the key figures of a run ----------------------------------------------------------------
@dataclass(frozen=True)
class Figures:
    """The key figures of one closed-loop run that the bounds are checked on (SI units;
    a time ``t_*_s`` [s] is when its extreme occurred, None when not known).

    ``stop``: the stop condition that ended the run (:data:`CHARGED` for a charge that
    ended by itself; None: it ran to its end time); ``error``: the error that ended it, if
    any; ``t_detect_s``: the first time in Mode 2 (None: never, or no mode known);
    ``reversals``: count in Mode 1 (:func:`reversal_indices`) and ``reversal_times_s``
    their times; ``limits``: the limits the run was designed for, if known.
    """

    plant: str
    t_end_s: float
    soc_end: float | None = None
    stop: str | None = None
    V_t_max_V: float = math.nan
    t_V_t_max_s: float | None = None
    V_t_min_V: float = math.nan
    t_V_t_min_s: float | None = None
    T_max_K: float = math.nan
    t_T_max_s: float | None = None
    I_charge_max_A: float | None = None
    has_mode: bool = True
    t_detect_s: float | None = None
    fault_time_s: float | None = None
    fault_W: float | None = None
    reversals: int | None = None
    reversal_times_s: tuple[float, ...] | None = None
    reversal_resolution_A: float | None = None
    error: str | None = None
    limits: Limits | None = field(default=None, compare=False)

    @property
    def detect_delay_s(self) -> float | None:
        """Detection time minus the fault's onset [s] (None without a fault or detection)."""
        if self.fault_time_s is None or self.t_detect_s is None:
            return None
        return self.t_detect_s - self.fault_time_s

    def properties(self) -> dict[str, float | int | str]:
        """The figures as flat name -> value pairs (pytest ``record_property`` entries,
        JUnit XML ``<property>``); unknown figures are left out."""
        out: dict[str, float | int | str] = {
            "t_end_s": self.t_end_s, "stop": self.stop or "t_end", "soc_end": self.soc_end,
            "V_t_max_V": self.V_t_max_V, "t_V_t_max_s": self.t_V_t_max_s,
            "V_t_min_V": self.V_t_min_V, "t_V_t_min_s": self.t_V_t_min_s,
            "T_max_K": self.T_max_K, "t_T_max_s": self.t_T_max_s,
            "I_charge_max_A": self.I_charge_max_A, "reversals": self.reversals}
        if self.fault_time_s is not None:
            out.update(fault_time_s=self.fault_time_s, fault_W=self.fault_W,
                       t_detect_s=self.t_detect_s, detect_delay_s=self.detect_delay_s)
        if self.error:
            out["error"] = self.error
        return {k: v for k, v in out.items() if v is not None}


def _as_figures(result) -> Figures:
    if isinstance(result, Figures):
        return result
    figures = getattr(result, "figures", None)
    if isinstance(figures, Figures):
        return figures
    raise TypeError(f"expected a cosim.testing.LoopResult or Figures, got {type(result).__name__}")


def _limits(result, limits) -> Limits:
    if limits is not None:
        return Limits.of(limits)
    own = getattr(result, "limits", None)
    if own is None:
        raise ValueError(f"{_as_figures(result).plant}: no cell limits given and the result carries none")
    return Limits.of(own)


def _t(t: float | None) -> str:
    """A time for a message: whole seconds as such, else one decimal; unknown as '?'."""
    if t is None or not math.isfinite(t):
        return "?"
    return f"{t:.0f}" if abs(t - round(t)) < 1e-6 else f"{t:.1f}"


def _mV(x: float) -> str:
    return f"{x:g} mV"


# ---- the bounds ------------------------------------------------------------------------------
def assert_voltage_within(result: Any, limits: Any = None, *, margin_mV: float = V_MARGIN_MV, upper: bool = True,
                          lower: bool = True) -> None:
    """V_min - margin <= V_t <= V_max + margin over the run (``upper``/``lower``: which
    ends to check). V_t: the plant's terminal voltage in V."""
    __tracebackhide__ = True
    f, lim = _as_figures(result), _limits(result, limits)
    margin_V = margin_mV * 1e-3
    if upper:
        bound = lim.V_max_V + margin_V
        if not f.V_t_max_V <= bound:
            raise AssertionError(f"{f.plant}: V_t = {f.V_t_max_V:.4f} V at t = {_t(f.t_V_t_max_s)} s, above "
                                 f"V_max + {_mV(margin_mV)} = {bound:.6g} V{_after(f)}")
    if lower:
        bound = lim.V_min_V - margin_V
        if not f.V_t_min_V >= bound:
            raise AssertionError(f"{f.plant}: V_t = {f.V_t_min_V:.4f} V at t = {_t(f.t_V_t_min_s)} s, below "
                                 f"V_min - {_mV(margin_mV)} = {bound:.6g} V{_after(f)}")


def assert_temperature_below(result: Any, limits: Any = None, *, T_max_K: float | None = None) -> None:
    """T < ``T_max_K`` (default: the cell's T_safe_max_K) over the run. T: the plant's cell
    temperature in K."""
    __tracebackhide__ = True
    f = _as_figures(result)
    bound = T_max_K
    if bound is None:
        bound = _limits(result, limits).T_safe_max_K
        if bound is None:
            raise ValueError(f"{f.plant}: the cell limits have no T_safe_max_K; give T_max_K")
    if not f.T_max_K < bound:
        raise AssertionError(f"{f.plant}: T = {f.T_max_K - 273.15:.2f} degC ({f.T_max_K:.2f} K) at "
                             f"t = {_t(f.t_T_max_s)} s, not below T_safe_max = {bound - 273.15:.4g} degC "
                             f"({bound:.6g} K){_after(f)}")


def assert_soc_reached(result: Any, limits: Any = None, *, target: float, tol: float = SOC_TOLERANCE,
                       require_idle: bool = True) -> None:
    """The charge ended by itself (stop :data:`CHARGED`; ``require_idle=False``: however
    it ended) with the plant's SOC within ``tol`` of ``target``. ``limits`` is not used
    (the same signature as the other bounds)."""
    __tracebackhide__ = True
    f = _as_figures(result)
    if f.soc_end is None:
        raise ValueError(f"{f.plant}: the run has no plant SOC (the port map has no [outputs.SOC]): "
                         f"the end SOC cannot be asserted")
    if require_idle and f.stop != CHARGED:
        how = (f"it failed: {f.error}" if f.error else
               f"it was stopped by {f.stop!r}" if f.stop else "it ran to its end time: the charger never went idle")
        raise AssertionError(f"{f.plant}: the charge did not finish: {how} (t = {_t(f.t_end_s)} s, "
                             f"SOC = {f.soc_end:.4f}; target {target:g})")
    if not abs(f.soc_end - target) <= tol:
        raise AssertionError(f"{f.plant}: SOC = {f.soc_end:.4f} at the end of the charge (t = {_t(f.t_end_s)} s), "
                             f"not within {tol:g} of the target {target:g}")


def assert_fault_detected(result: Any, limits: Any = None, *, within_s: float = DETECT_WITHIN_S) -> None:
    """Mode 2 entered after the fault's onset and at most ``within_s`` later (a Mode 2 at
    or before the onset is a false alarm). ``limits`` is not used."""
    __tracebackhide__ = True
    f = _as_figures(result)
    if f.fault_time_s is None:
        raise ValueError(f"{f.plant}: no fault was injected in this run (loop(..., fault=(time, watts)))")
    if not f.has_mode:
        raise ValueError(f"{f.plant}: the controller has no 'mode' output: detection is read from "
                         f"its Mode 2 (mode == 2)")
    heat = f"{f.fault_W:g} W fault" if f.fault_W is not None else "fault"
    onset = f"the {heat} at t = {_t(f.fault_time_s)} s"
    td = f.t_detect_s
    if td is None or not math.isfinite(td):
        raise AssertionError(f"{f.plant}: {onset} was not detected: mode never 2 up to "
                             f"t = {_t(f.t_end_s)} s{_after(f)}")
    delay = f.detect_delay_s
    if not delay > 0.0:
        raise AssertionError(f"{f.plant}: mode = 2 at t = {_t(td)} s, before {onset} acted "
                             f"(false alarm)")
    if not delay <= within_s:
        raise AssertionError(f"{f.plant}: {onset} was detected (mode = 2) at t = {_t(td)} s, "
                             f"{delay:g} s later: not within {within_s:g} s")


def assert_no_chatter(result: Any, limits: Any = None, *, max_reversals: int = MAX_REVERSALS,
                      resolution_A: float | None = None) -> None:
    """At most ``max_reversals`` reversals of the commanded current's direction of change
    in Mode 1 (all samples without a mode output), swings above ``resolution_A``
    (default 1 % of the cell's 1C) counting (:func:`reversal_indices`)."""
    __tracebackhide__ = True
    f = _as_figures(result)
    series = getattr(result, "current_series", None)
    if series is not None:
        res = resolution_A
        if res is None:
            one_C = _limits(result, limits).one_C_A
            if one_C is None:
                raise ValueError(f"{f.plant}: the cell limits have no capacity_C; give resolution_A")
            res = REVERSAL_RESOLUTION_C * one_C
        t, I = series()
        times = tuple(float(t[k]) for k in reversal_indices(I, res))
        n = len(times)
    else:
        if f.reversals is None:
            raise ValueError(f"{f.plant}: the figures have no reversal count")
        n, times, res = f.reversals, f.reversal_times_s, f.reversal_resolution_A
    if n > max_reversals:
        where = f" (the {_ordinal(max_reversals + 1)} at t = {_t(times[max_reversals])} s)" if times else ""
        swing = f" (swings above {res:.4g} A)" if res is not None else ""
        scope = " in Mode 1" if f.has_mode else ""
        raise AssertionError(f"{f.plant}: I_cmd reversed its direction of change {n} times{scope}{swing}, "
                             f"more than {max_reversals}{where}")


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def _after(f: Figures) -> str:
    """The end of a run that failed: said after a bound's message."""
    return f" (the run then failed: {f.error})" if f.error else ""


def holds(check: Callable[..., None], *args: Any, **kwargs: Any) -> bool:
    """True if the assertion ``check(*args, **kwargs)`` passes (for tables of checks)."""
    try:
        check(*args, **kwargs)
    except AssertionError:
        return False
    return True


# ---- figures from time series -----------------------------------------------------------------
def reversal_indices(I: Sequence[float], resolution: float) -> list[int]:
    """Indices into ``I`` at which a reversal of the direction of change (chatter) is
    registered: a turning point counts once the signal has moved back from it by more than
    ``resolution`` (same unit as ``I``); smaller wiggles are not reversals."""
    out: list[int] = []
    direction, ref = 0, float(I[0]) if len(I) else 0.0
    for k in range(1, len(I)):
        x = I[k]
        if direction == 0:
            if abs(x - ref) > resolution:
                direction, ref = (1 if x > ref else -1), x
        elif (x - ref) * direction > 0:
            ref = x
        elif abs(x - ref) > resolution:
            out.append(k)
            direction, ref = -direction, x
    return out


def extreme(t: np.ndarray, x: np.ndarray, kind: str) -> tuple[float, float | None]:
    """(value, time) of the max (``kind="max"``) or min of ``x``; a NaN sample wins (it
    fails every bound), (nan, None) for an empty series."""
    if len(x) == 0:
        return math.nan, None
    nan = np.flatnonzero(np.isnan(x))
    k = int(nan[0]) if nan.size else int(np.argmax(x) if kind == "max" else np.argmin(x))
    return float(x[k]), float(t[k])
