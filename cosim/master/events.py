"""Events and stop conditions of a run (module docstring of :mod:`cosim.master`: "Events
are data", "Stop time"): what they are, and the checks that they fit a system's time grid
and blocks."""
from __future__ import annotations

import operator
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from .observers import SignalView

__all__ = ["Event", "FiredEvent", "StopCondition", "StopInfo", "check_event", "never"]


@dataclass(frozen=True)
class Event:
    """At time ``time`` [s] set ``target`` ("block.var") to ``value``."""

    time: float
    target: str
    value: Any


@dataclass(frozen=True)
class FiredEvent:
    time: float
    target: str
    value: Any


_OPS = {">=": operator.ge, ">": operator.gt, "<=": operator.le, "<": operator.lt,
        "==": operator.eq, "!=": operator.ne}


@dataclass(frozen=True)
class StopCondition:
    """Stop when ``signal op value`` holds (e.g. ``("plant.SOC", ">=", 0.98)``) or when
    ``func(t, signals)`` returns true. Evaluated at every tick (after the tick's outputs
    are known); ``name`` labels it in the result."""

    signal: str | None = None
    op: str | None = None
    value: float | None = None
    func: Callable[[float, SignalView], bool] | None = None
    name: str | None = None

    def __post_init__(self):
        if self.func is None:
            if self.signal is None or self.op not in _OPS or self.value is None:
                raise ValueError(f"stop condition needs (signal, op, value) with op in "
                                 f"{list(_OPS)} or a callable; got {self.signal!r} {self.op!r} {self.value!r}")
        if self.name is None:
            object.__setattr__(self, "name", f"{self.signal} {self.op} {self.value!r}"
                               if self.func is None else getattr(self.func, "__name__", "callable"))

    @classmethod
    def make(cls, spec) -> "StopCondition":
        if isinstance(spec, StopCondition):
            return spec
        if callable(spec):
            return cls(func=spec)
        if isinstance(spec, (tuple, list)) and len(spec) in (3, 4):
            return cls(spec[0], spec[1], float(spec[2]), name=spec[3] if len(spec) == 4 else None)
        raise TypeError(f"cannot make a stop condition from {spec!r}")


@dataclass(frozen=True)
class StopInfo:
    """Which stop condition fired (``name``, ``condition``), at time ``time`` [s], tick."""

    name: str
    time: float
    tick: int
    condition: StopCondition | None = None




def never(t, signals) -> bool:
    """Placeholder condition of a stop the generated loop checks itself."""
    return False


def event_tick(time: float, t0: float, h: float) -> int:
    """The tick of an event at ``time`` [s] on the grid t0 + k*h."""
    return int(round((time - t0) / h))


def check_event(ev: Event, t0: float, h: float, blocks: Mapping[str, Any], built=None) -> None:
    """``ev`` is on the time grid and names a settable variable of a block in ``blocks``;
    with the ``built`` structure (:class:`cosim.master.structure.Structure`) also that it
    is neither an output nor a connected input (checked again when the system is built)."""
    r = (ev.time - t0) / h
    if r < -1e-9 or abs(r - round(r)) > 1e-9 * max(1.0, abs(r)):
        raise ValueError(f"event at t = {ev.time} s ({ev.target}): not on the time grid "
                         f"t0 + k*{h} s with k >= 0")
    if not isinstance(ev.target, str) or "." not in ev.target:
        raise ValueError(f"event target {ev.target!r} is not of the form 'block.var'")
    bn, var = ev.target.split(".", 1)
    blk = blocks.get(bn)
    if blk is None:
        raise ValueError(f"event target {ev.target!r}: no block named {bn!r}")
    if built is None:  # checked again when the system is built
        return
    b = built.by_name[bn]
    params = getattr(blk, "parameters", None)
    if not b.is_fast and params is not None and var in params and var not in b.inputs:
        return  # a declared parameter (e.g. the value of a Constant)
    if var in b.outputs:
        raise ValueError(f"event target {ev.target!r} is an output; set an input or parameter")
    if var in b.inputs:
        if (b.idx, var) in built.driven:
            raise ValueError(f"event target {ev.target!r} is connected (from "
                             f"{built.driven[(b.idx, var)].src}); the connection would overwrite it")
        return
    if b.is_fast:
        if var not in blk.variables:
            raise ValueError(f"event target {ev.target!r}: the FMU has no variable {var!r}")
        return
    params = getattr(blk, "parameters", None)
    if params is not None and var not in params:
        raise ValueError(f"event target {ev.target!r}: {bn!r} declares parameters "
                         f"{tuple(params)}, not {var!r}")
    if not hasattr(blk, var) or callable(getattr(blk, var)):
        raise ValueError(f"event target {ev.target!r}: block {bn!r} has no attribute {var!r}")
