"""The Block interface of the master, and the base class for Python blocks.

A block has named inputs and outputs (SI units, declared per port), a sample period
(an integer multiple of the master's base step) and says whether its outputs depend
directly on its inputs at the same tick (direct feedthrough).

Contract of a Python block (what controllers, observers and aging models implement)::

    class Gain(Block):
        inputs = ("x",)
        outputs = ("y",)
        feedthrough = True

        def __init__(self, name, k, period=1.0):
            super().__init__(name, period)
            self.k = k

        def step(self, t, dt, u):
            return (self.k * u[0],)

* ``start(t0, u)`` is called once before the first step with the inputs known at t0
  and returns the initial outputs (default: ``initial_outputs``).
* ``step(t, dt, u)`` is called at each of the block's ticks, t = t0 + n*period,
  dt = period. ``u`` is a sequence of the input values at t in the order of
  ``inputs``. It returns the outputs (a sequence in the order of ``outputs``), which
  the master holds until the block's next tick. A feedthrough block (a controller)
  returns outputs computed from ``u`` at t, to be applied over [t, t + dt); a block
  without feedthrough returns outputs of its own state.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Sequence


class Block(ABC):
    """Base class of Python blocks (see the module docstring for the contract)."""

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    #: units of ports by name (SI strings as in FMI, e.g. "A", "K"); unset = unitless/unknown
    units: dict[str, str] = {}
    #: True if outputs depend directly on inputs at the same tick
    feedthrough: bool = False
    #: initial outputs, in the order of ``outputs`` (default zeros)
    initial_outputs: tuple[float, ...] | None = None

    def __init__(self, name: str, period: float | None = None):
        self.name = name
        self.period = period  # seconds; None = the master's base step

    def start(self, t0: float, u: Sequence[float]) -> Sequence[float]:
        """Initial outputs at t0 (inputs at t0 given where known)."""
        if self.initial_outputs is not None:
            return self.initial_outputs
        return (0.0,) * len(self.outputs)

    @abstractmethod
    def step(self, t: float, dt: float, u: Sequence[float]) -> Sequence[float]:
        """Advance from t to t + dt with inputs ``u`` at t; return the outputs."""

    def finish(self) -> None:
        """Called once after the run, also after an error (release resources)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"
