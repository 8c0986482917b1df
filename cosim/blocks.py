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

How the master (:mod:`cosim.master`) reads these attributes: ``inputs``/``outputs``/
``units``/``period``/``feedthrough`` once, when the system is built; ``feedthrough``
may also be a collection of input names (only those inputs act directly on the
outputs), ``True`` means all inputs. A block without feedthrough returns from
``step(t, dt, u)`` its outputs at ``t + dt``; they become visible to other blocks at
its next tick. Optional ``parameters`` (tuple of attribute names) restricts which
attributes scheduled events may set (``system.at(600, "ctrl.I_max", 0.5)``). The
master passes the same ``u`` list at every tick, refilled in place: copy it to keep it.
Optional ``input_start`` (one value per input slot) is what an unconnected input holds
(default 0). Array ports: ``port_sizes``/``port_shapes`` (see :mod:`cosim.master`).

Small ready-made blocks: :class:`Constant`, :class:`Gain`, :class:`Function`,
:class:`Signal`, :class:`Lookup`, :class:`Integrator`.
"""
from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from typing import Callable, Mapping, Sequence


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


# ---- small utility blocks -------------------------------------------------------------


class Constant(Block):
    """Constant outputs, e.g. ``Constant("coolant", T_inf=298.15, units={"T_inf": "K"})``.

    Feedthrough (no inputs): an event that sets one of the values
    (``system.at(600, "coolant.T_inf", 288.15)``) takes effect at that tick.
    """

    feedthrough = True

    def __init__(self, name: str, period: float | None = None, units: Mapping[str, str] | None = None,
                 **values: float):
        super().__init__(name, period)
        if not values:
            raise ValueError(f"Constant {name!r}: give at least one value, e.g. y=1.0")
        self.outputs = tuple(values)
        self.parameters = self.outputs
        self.units = dict(units or {})
        for k, v in values.items():
            setattr(self, k, float(v))

    def start(self, t0, u):
        return tuple(getattr(self, k) for k in self.outputs)

    def step(self, t, dt, u):
        return tuple(getattr(self, k) for k in self.outputs)


class Gain(Block):
    """``y = k * x`` (feedthrough)."""

    inputs = ("x",)
    outputs = ("y",)
    feedthrough = True
    parameters = ("k",)

    def __init__(self, name: str, k: float, period: float | None = None,
                 unit_in: str | None = None, unit_out: str | None = None):
        super().__init__(name, period)
        self.k = float(k)
        self.units = {p: u for p, u in (("x", unit_in), ("y", unit_out)) if u}

    def start(self, t0, u):
        return (self.k * u[0],)

    def step(self, t, dt, u):
        return (self.k * u[0],)


class Function(Block):
    """Wrap a function ``fn(t, *inputs) -> output or tuple of outputs``.

    ``Function("p", lambda t, v, i: v * i, inputs=("v", "i"), outputs=("P",))``.
    With ``feedthrough=True`` (default) the outputs at t are ``fn(t, u(t))``; with
    ``feedthrough=False`` they are ``fn(t + dt, u(t))`` (a one-step delay).
    """

    def __init__(self, name: str, fn: Callable, inputs: Sequence[str] = (),
                 outputs: Sequence[str] = ("y",), feedthrough: bool = True,
                 period: float | None = None, units: Mapping[str, str] | None = None):
        super().__init__(name, period)
        self.fn = fn
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.feedthrough = bool(feedthrough)
        self.units = dict(units or {})
        self._single = len(self.outputs) == 1

    def _call(self, t, u):
        y = self.fn(t, *u)
        return (y,) if self._single else tuple(y)

    def start(self, t0, u):
        return self._call(t0, u)

    def step(self, t, dt, u):
        return self._call(t if self.feedthrough else t + dt, u)


class Signal(Function):
    """Source ``y = fn(t)`` (no inputs), e.g. a current profile ``Signal("load", f)``."""

    def __init__(self, name: str, fn: Callable[[float], float], output: str = "y",
                 unit: str | None = None, period: float | None = None):
        super().__init__(name, fn, (), (output,), True, period, {output: unit} if unit else None)


class Lookup(Block):
    """Piecewise-linear table ``y = interp(x; xs, ys)``, held constant outside the table
    (feedthrough). ``xs`` must be strictly increasing."""

    feedthrough = True

    def __init__(self, name: str, xs: Sequence[float], ys: Sequence[float], input: str = "x",
                 output: str = "y", period: float | None = None,
                 units: Mapping[str, str] | None = None):
        super().__init__(name, period)
        self.xs = [float(x) for x in xs]
        self.ys = [float(y) for y in ys]
        if len(self.xs) != len(self.ys) or len(self.xs) < 1:
            raise ValueError(f"Lookup {name!r}: xs and ys must have the same, non-zero length")
        if any(b <= a for a, b in zip(self.xs, self.xs[1:])):
            raise ValueError(f"Lookup {name!r}: xs must be strictly increasing")
        self.inputs = (input,)
        self.outputs = (output,)
        self.units = dict(units or {})

    def value(self, x: float) -> float:
        xs, ys = self.xs, self.ys
        if x <= xs[0]:
            return ys[0]
        if x >= xs[-1]:
            return ys[-1]
        i = bisect.bisect_right(xs, x)
        x0, x1 = xs[i - 1], xs[i]
        return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (x1 - x0)

    def start(self, t0, u):
        return (self.value(u[0]),)

    def step(self, t, dt, u):
        return (self.value(u[0]),)


class Integrator(Block):
    """``x(t + dt) = x(t) + k * u(t) * dt`` (exact for an input held over the step; no
    feedthrough). Output ``x`` starts at ``x0``; e.g. a coulomb counter with ``k=-1``."""

    inputs = ("u",)
    outputs = ("x",)
    parameters = ("k", "x")

    def __init__(self, name: str, k: float = 1.0, x0: float = 0.0, period: float | None = None,
                 units: Mapping[str, str] | None = None):
        super().__init__(name, period)
        self.k = float(k)
        self.x = float(x0)
        self.units = dict(units or {})

    def start(self, t0, u):
        return (self.x,)

    def step(self, t, dt, u):
        self.x += self.k * u[0] * dt
        if not math.isfinite(self.x):
            raise FloatingPointError(f"Integrator {self.name!r}: state is {self.x} at t={t + dt} s")
        return (self.x,)
