"""Co-simulation master: blocks, connections, schedule, stepping, events, stop rules.

Semantics
=========

Time grid. The system has a base step ``h`` [s] and start time ``t0``; time is an
integer tick count ``k`` with ``t_k = t0 + k*h`` (never accumulated). Every block has a
period that is an integer multiple ``p`` of ``h`` and is called at the ticks with
``k % p == 0`` (with ``dt = p*h``); between its ticks its outputs are held.

Two kinds of blocks, by how their outputs relate to their inputs at the same tick:

* *feedthrough* blocks (Python blocks with ``feedthrough`` true or a set of inputs,
  FMU blocks with ``direct_feedthrough=True``): ``step(t, dt, u(t))`` returns the
  outputs at t, held over [t, t + dt). A controller is one.
* *state* blocks (everything else, including every FMU block by default):
  ``step(t, dt, u(t))`` advances from t to t + dt with the inputs held and returns the
  outputs at t + dt, which other blocks see from the block's next tick on. A
  Co-Simulation FMU is stepped as set inputs / doStep(t, dt) / get outputs, so its
  outputs at tick t are those at communication point t computed with the inputs held
  over the previous interval; a Model Exchange FMU is integrated the same way.

One tick k, in this order:

1. scheduled events of tick k are applied;
2. state blocks with ``p > 1`` due at k publish the outputs of their previous step;
3. feedthrough blocks due at k run in topological order of the direct-feedthrough
   graph: gather inputs (current values, through the port mappings), step, publish;
4. the inputs of the state blocks due at k are gathered (values at t_k);
5. observers see the tick: the recorder row at t_k holds the state outputs at t_k,
   the feedthrough outputs at t_k and the inputs at t_k; stop conditions are evaluated
   on these values (a stop ends the run at t_k, before step 6, so no block has stepped
   past the stop);
6. state blocks due at k step from t_k to t_k + dt, in the order they were added,
   except within a loop of FMU state blocks: there the FMUs without continuous states
   (sampled controllers) step before those with states, so that the order of addition
   does not change the result of a plant FMU <-> controller FMU loop.
   Gauss-Seidel (default): a state block that comes after the state block feeding it,
   with the same period, is stepped with that block's new output (at t_k + dt);
   Jacobi (``method="jacobi"``): every state block is stepped with the inputs of
   step 4, so the order of state blocks does not matter.

The closed loop "charger controller (feedthrough) <-> plant CS FMU" therefore runs as:
the controller reads V_t, T at t_k (plant outputs after its previous doStep), its
command is applied to the plant over [t_k, t_k + h). A run to ``t_end`` executes ticks
up to ``K = (t_end - t0)/h`` with step 6 of tick K left out; a later ``run`` continues
with step 6 of tick K (``run(..., finish=False)`` keeps the blocks alive for that).

Feedthrough and algebraic loops. The ordering graph has an edge ``a -> b`` for every
connection from a feedthrough block a to a feedthrough block b; the edge is *direct*
when the input of b acts directly on b's outputs (all inputs of a Python block with
``feedthrough=True``; the listed ones for a collection; for an FMU block in
direct-feedthrough mode the inputs its outputs depend on per ``<ModelStructure>``).
A cycle of direct edges is an algebraic loop: :class:`AlgebraicLoopError` names the
blocks and the connections. A cycle closed by a non-direct edge is cut there (that
input sees the source's value of the previous tick); ``System.schedule()`` lists it.
State blocks never take part in a loop: they break every cycle through them.

ModelStructure of FMUs. The dependencies of the FMU outputs on its inputs during a
run (``<Outputs>``) define the block's direct edges with ``direct_feedthrough=True``
(above) and are not used in the default (sampled) mode; those at the start time
(``<InitialUnknowns>``) order the start-up (below).

Initialization. Every block starts once, at t0 (``start(t0, u)``; an FMU: instantiate,
start values, initialization mode, inputs ``u``, exit), in this order:

* a block starts when every block feeding it has started, with their outputs at t0;
* a connection whose source has not computed its outputs yet leaves the destination's
  input at its own start value (an FMU's from its model description); the source
  holds no value before that: an FMU output's ``start`` attribute is none, a Python
  block has values only if it declares ``initial_outputs``. So no FMU input is ever
  set from an output that has not been computed;
* in a cycle, a block whose missing inputs its outputs at t0 do not depend on starts
  first: a Python block's ``init_feedthrough`` (default ``feedthrough``) names the
  inputs they depend on; an FMU's are read from ``<ModelStructure><InitialUnknowns>``
  (FMI 3: ``<InitialUnknown>``; an output listed without ``dependencies`` depends on
  every input, an output not listed is ``initial="exact"`` and depends on none). An
  input fed by a Python block declaring ``initial_outputs`` does not hold its block
  back either (it is given those): the charger <-> plant loop starts the plant with the
  charger's initial outputs, then the charger with the plant's outputs at t0;
* when every remaining block waits for an input its outputs at t0 depend on, the FMUs
  of a loop that no other waiting block feeds (the strongly connected component of
  those connections; the first such in the order of addition) are settled together:
  all enter initialization mode, then, in rounds, every one gets the inputs computed
  in the previous round (its start values in the first, for sources not computed yet)
  and returns its outputs, until no exchanged value changes by more than
  ``INIT_RTOL`` * max(|value|, 1) in a round; then each exits initialization mode with
  the settled inputs (gathered before the first exit). The rounds are Jacobi
  iterations, so the result does not depend on the order the blocks were added in.
  A loop that does not settle in ``INIT_MAX_ROUNDS`` rounds, or whose values become
  non-finite, raises :class:`InitializationLoopError` naming its blocks and
  connections. A loop with one FMU is cut there, a loop without FMUs at its first
  block in the order of addition (the FMU, or that block, starts with the inputs known
  so far); a Python block in a loop starts once, after the loop's FMUs.

The closed loop "plant FMU <-> controller FMU" (both sampled) is therefore one settled
loop: the plant is initialized with its own coolant start value, not with the
controller's output slot, whatever the order of addition. The ticks after t0 still
follow step 6 above: with Gauss-Seidel the controller FMU (no continuous states) steps
first and the plant integrates with its new command, in either order of addition (two
FMUs with states in a loop step in the order of addition; Jacobi does not depend on it).

Stop time. ``run(t_end)`` with ``t_end`` off the grid runs the ticks up to the last
one before it and then one shortened step of every block to ``t_end`` (all blocks at
the base step, FMUs that can take a variable step); the run then cannot be continued.
A block that asks to end the simulation (an FMU's ``terminateSimulation``, Discard +
fmi2Terminated) stops the run at the end of the step in which it asked: that tick is
recorded with the block's outputs of that step, and ``result.stop`` names
"block.terminateSimulation".

Ports. A port holds one double per element; ``port_kinds`` of a block ("real",
"integer", "boolean") are checked in connections (:func:`cosim.ports.check_kinds`:
an Integer or Boolean output drives a Real input; a Real output drives an Integer or
Boolean input only through a mapping) and recorded with their numpy type. An FMI 3
array port of shape s takes prod(s) slots, recorded as ``block.port[i,j]``; its
connections must join ports of the same shape. A Python block declares array ports with
``port_sizes`` / ``port_shapes`` (port -> slots / shape); its ``u`` holds one value per
slot and ``step`` returns one per output slot, elements flat in port order.

Fast blocks (:mod:`cosim.fastblock`, every FMU block) give the master source lines
that the generated loop inlines instead of a ``step`` call.

Events are data: ``at(t, "block.var", x)`` sets, at the start of tick t, an
unconnected input port (FMU or Python), any other FMU variable (tunable parameter, an
input that is not a port) or an attribute of a Python block (restricted to its
``parameters`` if it declares them). Stop conditions are ``(signal, op, value)`` tuples
or callables ``fn(t, signals) -> bool``; the result says which fired and when.

Errors. A failing FMU call raises :class:`FmuError` (block, FMI function, status,
time, FMU message); an exception in a Python block becomes :class:`CosimError` naming
the block. ``error.result`` holds what was recorded up to the failing tick, and the
output file, if requested, is written before raising. Blocks are always finished (also
on KeyboardInterrupt).

Non-finite signals. A NaN or an infinity in any signal stops the run with
:class:`NonFiniteError` naming the block, the port (output, or an input set by an
event or a connection mapping) and the time of the first tick where it appears; the
result holds the rows up to and including that tick. The check costs nothing per tick:
the rows recorded are scanned with numpy after each chunk of ticks (at most
``Recorder.chunk_rows`` rows, 4096; so the run may have gone on some ticks before it
stops; those rows are dropped). When a later error
(an FMU rejecting the NaN input, a Python block raising on it) comes first, the NaN is
still reported as the cause if it appeared at an earlier tick; at the same tick the
original error is kept and the NaN is added to its message. Only recorded ticks are
scanned: with decimation (``record(every=N)``) a value that is non-finite only between
recorded ticks is not seen. ``System(..., check_finite=False)`` turns the check off;
a block may list ports whose non-finite values are intended in ``allow_nonfinite``
(a collection of port names, or True for all).

Speed. The tick loop is generated Python source (:mod:`cosim.tickloop`; this module
describes the tick as a ``TickSpec`` in ``System._codegen``): all signal values live in
one ctypes double array, per-block index lists are unrolled into the code, FMUs are
called through bound ctypes functions on that array, the recorder copies the array into
one numpy array preallocated for the run (:class:`~cosim.recorder.Recorder`: sized from
the ticks the run can record, trimmed at its end, read as views). The compiled code is
cached on the wiring, so a further run, or another system wired the same way, only
binds it to its objects. The master
allocates nothing per tick besides the floats Python creates anyway (Python blocks
return their own tuples).
"""
from __future__ import annotations

import ctypes
import math
import operator
import sys
import time as _time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .blocks import Block
from .errors import (AlgebraicLoopError, CosimError, FmuError, FmuTerminate,
                     InitializationLoopError, NonFiniteError)
from .fastblock import FastOps, is_fast_block
from .ports import PortMap, check_connection, check_kinds
from .recorder import Observer, Progress, Recorder, SignalView, write_csv
from . import tickloop
from .tickloop import OBSERVER, STOP, BlockTick, Gather, StopTest, TickSpec

__all__ = [
    "System", "Result", "Event", "StopCondition", "StopInfo", "FiredEvent",
    "CosimError", "FmuError", "AlgebraicLoopError", "InitializationLoopError", "FmuTerminate",
    "NonFiniteError",
]


# ---- data ------------------------------------------------------------------------------------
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


class Result:
    """Outcome of :meth:`System.run`.

    ``signals``: structured numpy array, field ``time`` [s] and one field per recorded
    signal ("plant.SOC"), a view of the recorded 2-D array (one copy of the samples:
    8 bytes per signal and row, time included); ``result[name]`` is one column of it,
    a view too (``.copy()`` it to keep it apart), and for a whole array port ``b.y``
    (recorded as ``b.y[0]``, ``b.y[1]``, ...) an array (samples, *shape); ``stop``: :class:`StopInfo` or None (ran to the end time);
    ``events``: fired events; ``t_end``: last time reached [s]; ``error``: the
    CosimError if the run failed.
    """

    def __init__(self, recorder: Recorder, stop, events, t_end, n_ticks, wall_time, error=None):
        self._recorder = recorder
        self._signals = None
        self.stop: StopInfo | None = stop
        self.events: list[FiredEvent] = list(events)
        self.t_end = t_end
        self.n_ticks = n_ticks
        self.wall_time = wall_time
        self.error = error

    @property
    def signals(self) -> np.ndarray:
        if self._signals is None:
            self._signals = self._recorder.structured()
        return self._signals

    @property
    def names(self) -> list[str]:
        return self._recorder.names

    @property
    def time(self) -> np.ndarray:
        return self.signals["time"]

    def __getitem__(self, name: str) -> np.ndarray:
        sig = self.signals
        if name in sig.dtype.names:
            return sig[name]
        whole = self._array_port(name)
        if whole is None:
            raise KeyError(f"signal {name!r} was not recorded; recorded: {', '.join(self.names)}")
        return whole

    def _array_port(self, name: str) -> np.ndarray | None:
        """A whole array port ``b.y`` recorded as ``b.y[0]``, ``b.y[1]``, ... (or
        ``b.y[i,j]``): shape (samples, *port shape); a view of the recorded samples when
        they are real and recorded side by side, else a copy. None if none was recorded."""
        prefix = name + "["
        names = self.names
        cols = [n for n in names if n.startswith(prefix) and n.endswith("]")]
        if not cols:
            return None
        try:
            idx = [tuple(int(i) for i in n[len(prefix):-1].split(",")) for n in cols]
        except ValueError:
            return None
        shape = tuple(max(ix[d] for ix in idx) + 1 for d in range(len(idx[0])))
        if math.prod(shape) != len(cols) or len({len(ix) for ix in idx}) != 1:
            raise KeyError(f"array port {name!r} was recorded only in part ({', '.join(cols)}); "
                           f"read its elements by name")
        order = sorted(range(len(cols)), key=lambda j: idx[j])  # row-major element order
        cols = [cols[j] for j in order]
        sig = self.signals
        j0 = names.index(cols[0])
        if names[j0:j0 + len(cols)] == cols and all(sig.dtype[c] == np.float64 for c in cols):
            a = self._recorder.array()  # the 2-D storage (columns in ``names`` order)
            return a[:, j0:j0 + len(cols)].reshape((len(a),) + shape)
        return np.column_stack([sig[c] for c in cols]).reshape((len(sig),) + shape)

    def final(self, name: str):
        """Last recorded value of ``name`` (a float; an array for a whole array port)."""
        v = self[name][-1]
        return float(v) if np.ndim(v) == 0 else np.array(v)

    def to_csv(self, path) -> None:
        """Write the signals as CSV (FMI cross-check format, first column ``time``); a
        missing parent folder is created."""
        from pathlib import Path

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_csv(path, self.signals)

    def __len__(self):
        return len(self.signals)

    def __repr__(self):
        s = f"stopped by {self.stop.name!r} at t={self.stop.time}" if self.stop else f"ran to t={self.t_end}"
        return f"<Result {len(self)} samples x {len(self.names)} signals, {s}>"


# ---- internal structures ------------------------------------------------------------------------
def _never(t, signals) -> bool:
    """Placeholder condition of a stop the generated loop checks itself."""
    return False


class _BlockInfo:
    """What the build knows of one block.

    ``idx``: position in the system; ``is_fast``: implements :mod:`cosim.fastblock` (FMU
    blocks); ``is_feedthrough``: its outputs at t depend on its inputs at t (step 3 of a
    tick), else a state block (step 6); ``period_ticks``: it runs at ticks k with
    k % period_ticks == 0, ``dt`` = period_ticks * h [s]; ``out_slot``/``in_slot``: first
    slot of its outputs/inputs in the signal vector V; ``pending_slot``: for a state block
    with period_ticks > 1, first slot where its step-6 outputs wait until its next tick
    publishes them (-1 otherwise).
    """

    def __init__(self, idx, block):
        self.idx = idx
        self.block = block
        self.name = block.name
        self.inputs = tuple(block.inputs)
        self.outputs = tuple(block.outputs)
        self.is_fast = is_fast_block(block)  # the fast-block interface (cosim.fastblock)
        sizes = getattr(block, "port_sizes", None) or {}
        kinds = getattr(block, "port_kinds", None) or {}
        #: port -> (first slot relative to out_slot/in_slot, number of slots);
        #: kinds: port -> "real"/"integer"/"boolean"
        self.out_at, self.in_at = {}, {}
        pos = 0
        for port in self.outputs:
            self.out_at[port] = (pos, int(sizes.get(port, 1)))
            pos += self.out_at[port][1]
        self.n_out = pos
        pos = 0
        for port in self.inputs:
            self.in_at[port] = (pos, int(sizes.get(port, 1)))
            pos += self.in_at[port][1]
        self.n_in = pos
        self.kinds = {port: kinds.get(port) or "real" for port in self.inputs + self.outputs}
        self.shapes = dict(getattr(block, "port_shapes", None) or {})
        ft = getattr(block, "feedthrough", False)
        self.direct = self._inputs_of(ft)
        self.is_feedthrough = (ft is True or (bool(ft) and len(self.direct) > 0)
                               or (self.is_fast and bool(block.direct_feedthrough)))
        init_ft = getattr(block, "init_feedthrough", ft)
        self.init_direct = self._inputs_of(init_ft)
        self.period_ticks = 1
        self.dt = 0.0
        self.out_slot = self.in_slot = self.pending_slot = -1

    def _inputs_of(self, ft):
        if ft is True:
            return frozenset(self.inputs)
        if not ft:
            return frozenset()
        names = frozenset(ft)
        bad = names - set(self.inputs)
        if bad:
            raise ValueError(f"block {self.name!r}: feedthrough names unknown inputs {sorted(bad)}")
        return names


@dataclass
class _Conn:
    src_b: int
    src_port: str
    src_slot: int
    dst_b: int
    dst_port: str
    dst_slot: int
    mapping: PortMap
    src: str
    dst: str


# ---- start-up order (module docstring, "Initialization") ---------------------------------
#: most rounds of the iteration of a loop at t0 in initialization mode
INIT_MAX_ROUNDS = 1000
#: a loop at t0 has settled when no exchanged value changes in a round by more than this
#: times max(|value|, 1) (SI units): far above double round-off, far below any resolution
#: of a physical quantity
INIT_RTOL = 1e-12


@dataclass
class _InitStep:
    """One step of the start-up: start the blocks in ``blocks`` one after the other
    (``loop`` False: one block), or settle the FMUs of a loop at t0 in initialization
    mode first (``loop`` True; ``conns``: the connections among them)."""

    blocks: list
    loop: bool = False
    conns: list | None = None


def _can_iterate(b: _BlockInfo) -> bool:
    """A block the master can evaluate repeatedly at t0: an FMU in initialization mode."""
    return (b.is_fast and callable(getattr(b.block, "enter_initialization", None))
            and callable(getattr(b.block, "initialization_outputs", None)))


def _strong_components(nodes: list[int], succ: dict[int, list[int]]) -> list[list[int]]:
    """Strongly connected components of the graph ``succ`` on ``nodes`` (Tarjan,
    iterative), in reverse topological order."""
    index, low, on, stack, comps = {}, {}, set(), [], []
    for root in nodes:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = len(index)
                stack.append(v)
                on.add(v)
            nxt = succ.get(v, [])
            if i < len(nxt):
                work.append((v, i + 1))
                w = nxt[i]
                if w not in index:
                    work.append((w, 0))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                comps.append(comp)
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
    return comps


def _is_sampled_fmu(b: _BlockInfo) -> bool:
    """An FMU state block without continuous states (a sampled controller, a discrete
    block): its outputs after a step are what it computed from the inputs it was given."""
    return (b.is_fast and not b.is_feedthrough
            and getattr(b.block, "n_states", None) == 0 and hasattr(b.block, "model_description"))


def _step_order(order: list[_BlockInfo], conns: list[_Conn]) -> list[_BlockInfo]:
    """Step-6 order: the order of addition, except that within a loop of FMU state blocks
    (a strongly connected component of their connections) the FMUs without continuous
    states step first (module docstring, step 6): a plant FMU then integrates over
    [t, t + h) with the command a controller FMU computed from the measurement at t,
    whatever the order the two were added in."""
    pos = {b.idx: i for i, b in enumerate(order)}
    fmus = [b.idx for b in order if b.is_fast and not b.is_feedthrough]
    succ: dict[int, list[int]] = {i: [] for i in fmus}
    for c in conns:
        if c.src_b in succ and c.dst_b in succ and c.dst_b not in succ[c.src_b]:
            succ[c.src_b].append(c.dst_b)
    key = {b.idx: (pos[b.idx], 1, pos[b.idx]) for b in order}
    by_idx = {b.idx: b for b in order}
    for comp in _strong_components(fmus, succ):
        if len(comp) < 2:
            continue
        first = min(pos[i] for i in comp)
        for i in comp:
            key[i] = (first, 0 if _is_sampled_fmu(by_idx[i]) else 1, pos[i])
    return sorted(order, key=lambda b: key[b.idx])


def _init_schedule(bl: list[_BlockInfo], conns: list[_Conn]) -> list[_InitStep]:
    """The start-up order (module docstring, "Initialization"): a block starts once every
    block feeding it has; in a cycle, a block whose missing inputs its outputs at t0 do
    not depend on (or that come from Python blocks declaring ``initial_outputs``) starts
    first; when every remaining block waits for such an input, the FMUs of a loop that
    no other waiting block feeds are settled together in initialization mode (one FMU
    alone, or a loop without FMUs, is cut at its first block)."""
    inc: dict[int, list[_Conn]] = {b.idx: [] for b in bl}
    for c in conns:
        if c.src_b != c.dst_b:
            inc[c.dst_b].append(c)
    given = {b.idx for b in bl
             if not b.is_fast and getattr(b.block, "initial_outputs", None) is not None}

    def needed(c):  # the destination's outputs at t0 need this value; nothing stands in
        return c.dst_port in bl[c.dst_b].init_direct and c.src_b not in given

    done: set[int] = set()
    remaining = [b.idx for b in bl]
    steps = []
    while remaining:
        pick = next((i for i in remaining if all(c.src_b in done for c in inc[i])), None)
        if pick is None:
            pick = next((i for i in remaining
                         if all(c.src_b in done or not needed(c) for c in inc[i])), None)
        if pick is not None:
            group, loop = [pick], False
        else:
            group, loop = _init_loop(bl, inc, remaining, needed)
        ids = set(group)
        inner = [c for c in conns if c.src_b in ids and c.dst_b in ids] if loop else None
        steps.append(_InitStep([bl[i] for i in group], loop, inner))
        for i in group:
            remaining.remove(i)
            done.add(i)
    return steps


def _init_loop(bl, inc, remaining, needed) -> tuple[list[int], bool]:
    """Every remaining block waits for a needed input from another one: the loop that no
    other waiting block feeds (the first such, in the order of addition). Returns its
    FMUs to settle together (True), or the one block to start first (False)."""
    rem = set(remaining)
    succ: dict[int, list[int]] = {i: [] for i in remaining}
    for i in remaining:
        for c in inc[i]:
            if c.src_b in rem and needed(c):
                succ[c.src_b].append(i)
    comps = _strong_components(remaining, succ)
    comp_of = {i: k for k, comp in enumerate(comps) for i in comp}
    fed = {comp_of[j] for i in remaining for j in succ[i] if comp_of[j] != comp_of[i]}
    sources = [comp for k, comp in enumerate(comps) if k not in fed]
    comp = sorted(min(sources, key=min))
    fmus = [i for i in comp if _can_iterate(bl[i])]
    if len(fmus) >= 2:
        return fmus, True
    if fmus:
        return fmus, False
    return [next((i for i in comp if bl[i].is_fast), comp[0])], False


def _settled(prev: list[float], cur: list[float]) -> bool:
    """True when no value of ``cur`` differs from ``prev`` by more than INIT_RTOL
    times max(|value|, 1)."""
    return all(a == b or abs(a - b) <= INIT_RTOL * max(abs(a), abs(b), 1.0)
               for a, b in zip(prev, cur))


def _init_loop_error(step: _InitStep, what: str, t0: float) -> InitializationLoopError:
    names = [b.name for b in step.blocks]
    pairs = [(c.src, c.dst) for c in step.conns]
    seen = []
    for p in pairs:  # array connections: one entry per element
        if p not in seen:
            seen.append(p)
    return InitializationLoopError(
        f"the loop at t = {t0:.9g} s through blocks {', '.join(names)} "
        f"({', '.join(f'{a} -> {b}' for a, b in seen)}) {what}: the outputs of each of these "
        f"FMUs at the start time depend on inputs fed by the others (their model "
        f"descriptions' InitialUnknowns); give the loop a consistent start (start values, "
        f"a block with initial_outputs in the loop) or break it", names, seen, time=t0)


class System:
    """A co-simulation: blocks, connections, events, stop conditions, recorder.

    ``step``: base step h [s]; ``start_time``: t0 [s]; ``method``: "gauss-seidel"
    (default) or "jacobi" (see the module docstring for the exact semantics);
    ``check_finite``: stop with :class:`NonFiniteError` when a signal becomes NaN/Inf.
    """

    def __init__(self, step: float, *, start_time: float = 0.0, method: str = "gauss-seidel",
                 check_finite: bool = True):
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"the base step must be positive and finite, got {step!r}")
        m = method.lower().replace("_", "-")
        if m in ("gs", "gauss-seidel", "gaussseidel"):
            m = "gauss-seidel"
        elif m not in ("jacobi",):
            raise ValueError(f"method must be 'gauss-seidel' or 'jacobi', got {method!r}")
        self.h = float(step)
        self.t0 = float(start_time)
        self.method = m
        self.blocks: dict[str, Block] = {}
        self._conn_specs: list[tuple[str, str, PortMap | None, bool]] = []
        self._events: list[Event] = []
        self._stops: list[StopCondition] = []
        self.recorder = Recorder()
        self.observers: list[Observer] = []
        self._built = False
        self._started = False
        self._closed = False
        self._k = 0  # next tick whose steps 1-5 are to run
        self._pending_advance = False  # step 6 of tick self._k - 1 still to run
        self._fired: list[FiredEvent] = []
        self._line_info: dict[str, dict[int, tuple[int, str]]] = {}
        self._tick: tickloop.TickLoop | None = None  # this run's generated tick functions
        self.check_finite = bool(check_finite)
        self._scan_r = 0  # rows of the recorder's row buffer scanned for non-finite values

    # ---- building ------------------------------------------------------------------------------
    def add(self, block: Block, *, period: float | None = None) -> Block:
        """Add a block (optionally overriding its period [s]); returns it."""
        self._check_mutable()
        if not isinstance(getattr(block, "name", None), str) or not block.name:
            raise TypeError(f"{block!r} has no name")
        if "." in block.name:
            raise ValueError(f"block name {block.name!r} must not contain '.'")
        if block.name in self.blocks:
            raise ValueError(f"a block named {block.name!r} is already in the system")
        if not callable(getattr(block, "step", None)):
            raise TypeError(f"{block!r} has no step(t, dt, u) method")
        if period is not None:
            block.period = period
        self.blocks[block.name] = block
        return block

    def __getitem__(self, name: str) -> Block:
        return self.blocks[name]

    def connect(self, src: str, dst: str, mapping: PortMap | None = None, *,
                gain: float | None = None, offset: float | None = None,
                convert_units: bool = False) -> None:
        """Connect output ``src`` ("block.port") to input ``dst`` with an optional
        :class:`~cosim.ports.PortMap` (``dst = gain*src + offset``; ``gain``/``offset``
        build a raw one). Differing declared units without a mapping are an error,
        unless ``convert_units`` derives the conversion."""
        self._check_mutable()
        if gain is not None or offset is not None:
            if mapping is not None:
                raise ValueError("give either mapping or gain/offset, not both")
            mapping = PortMap(1.0 if gain is None else float(gain), 0.0 if offset is None else float(offset))
        if mapping is not None and not isinstance(mapping, PortMap):
            raise TypeError(f"mapping must be a PortMap, got {mapping!r}")
        self._check_kinds_now(src, dst, mapping)
        self._conn_specs.append((src, dst, mapping, convert_units))

    def _check_kinds_now(self, src: str, dst: str, mapping) -> None:
        """Value kinds and array shapes of a connection whose blocks are already added
        (checked again, with everything else, when the system is built)."""
        ends = []
        for ref, attr in ((src, "outputs"), (dst, "inputs")):
            bn, _, port = ref.partition(".") if isinstance(ref, str) else ("", "", "")
            blk = self.blocks.get(bn)
            if blk is None or port not in tuple(getattr(blk, attr, ())):
                return
            kinds = getattr(blk, "port_kinds", None) or {}
            shapes = getattr(blk, "port_shapes", None) or {}
            ends.append((kinds.get(port) or "real", shapes.get(port) or ()))
        (sk, ss), (dk, ds) = ends
        check_kinds(src, sk, dst, dk, mapping)
        if ss != ds:
            raise ValueError(f"connection {src} -> {dst}: shapes differ ({src}: {ss or 'scalar'}, "
                             f"{dst}: {ds or 'scalar'})")

    def at(self, time: float, target: str, value: Any) -> Event:
        """Schedule: at ``time`` [s] set ``target`` ("block.var") to ``value``."""
        ev = Event(float(time), target, value)
        self._check_event(ev)
        if self._started:
            kev = int(round((ev.time - self.t0) / self.h))
            k_now = self._k - (1 if self._pending_advance else 0)
            if kev < k_now:
                raise ValueError(f"event at t = {ev.time} s ({target}) is in the past (the "
                                 f"system is at t = {self.t0 + k_now * self.h} s)")
            self._events_sorted = sorted(self._events_sorted[self._ev_pos:] + [ev],
                                         key=lambda e: e.time)
            self._ev_pos = 0
        self._events.append(ev)
        return ev

    def add_event(self, event) -> Event:
        """Add an :class:`Event` or a ``(time, target, value)`` tuple."""
        if isinstance(event, Event):
            return self.at(event.time, event.target, event.value)
        t, target, value = event
        return self.at(t, target, value)

    def set(self, target: str, value: Any) -> Event:
        """Set ``target`` before the start (an event at the start time)."""
        if self._started:
            raise RuntimeError("System.set is for initial values; use at(t, ...) during a run")
        return self.at(self.t0, target, value)

    def stop_when(self, signal, op: str | None = None, value: float | None = None, *,
                  name: str | None = None) -> StopCondition:
        """Add a stop condition for all runs: ``("plant.SOC", ">=", 0.98)`` or a callable."""
        if callable(signal) and op is None:
            sc = StopCondition(func=signal, name=name)
        else:
            sc = StopCondition(signal, op, None if value is None else float(value), name=name)
        self._stops.append(sc)
        return sc

    def record(self, signals: Iterable[str] | None = None, every: int = 1,
               interval: float | None = None) -> Recorder:
        """Choose the recorded signals (None: all) and the decimation (``every`` ticks or
        ``interval`` seconds)."""
        if self._started:
            raise RuntimeError("choose the recorded signals before the first run")
        self.recorder = Recorder(signals, every, interval)
        return self.recorder

    def observe(self, observer: Observer) -> Observer:
        """Attach an observer (``step(t, signals)`` every ``observer.every`` ticks)."""
        if int(getattr(observer, "every", 1)) < 1:
            raise ValueError("observer.every must be >= 1")
        self.observers.append(observer)
        if self._started:
            observer.start(list(self.signal_names[: self._n_main]), self.t0 + self._k * self.h)
        return observer

    def _check_mutable(self):
        if self._built:
            raise RuntimeError("the system is built (it has run); blocks and connections are fixed")

    # ---- build ---------------------------------------------------------------------------------
    def _build(self):
        if not self.blocks:
            raise ValueError("the system has no blocks")
        h = self.h
        bl = [_BlockInfo(i, b) for i, b in enumerate(self.blocks.values())]
        self._bl = bl
        byname = {b.name: b for b in bl}
        for b in bl:
            if len(set(b.inputs)) != len(b.inputs) or len(set(b.outputs)) != len(b.outputs):
                raise ValueError(f"block {b.name!r}: duplicate port names")
            both = set(b.inputs) & set(b.outputs)
            if both:
                raise ValueError(f"block {b.name!r}: {sorted(both)} are both inputs and outputs")
            per = b.block.period
            if per is None:
                b.period_ticks = 1
            else:
                r = float(per) / h
                if not (r >= 1 - 1e-9) or abs(r - round(r)) > 1e-9 * max(1.0, r):
                    raise ValueError(f"block {b.name!r}: period {per} s is not a positive integer "
                                     f"multiple of the base step {h} s")
                b.period_ticks = int(round(r))
            b.dt = b.period_ticks * h

        # slots: 0 = time; per block outputs then inputs; pending slots at the end
        names = ["time"]
        kinds = {}

        def slot_names(b, ports):
            out = []
            for port in ports:
                shape = b.shapes.get(port) or ()
                if not shape:
                    out.append(f"{b.name}.{port}")
                else:  # an array port: one slot per element, row-major
                    out += [f"{b.name}.{port}[{','.join(map(str, ix))}]" for ix in np.ndindex(*shape)]
                for nm in out[len(out) - (int(np.prod(shape)) if shape else 1):]:
                    kinds[nm] = b.kinds[port]
            return out

        for b in bl:
            b.out_slot = len(names)
            names += slot_names(b, b.outputs)
            b.in_slot = len(names)
            names += slot_names(b, b.inputs)
        self._n_main = len(names)
        self._slot_kinds = {nm: k for nm, k in kinds.items() if k != "real"}
        n = self._n_main
        for b in bl:
            if not b.is_feedthrough and b.period_ticks > 1 and b.outputs:
                b.pending_slot = n
                n += b.n_out
        self._n_slots = n
        self.signal_names = names
        self._index = {nm: i for i, nm in enumerate(names)}

        # connections
        conns: list[_Conn] = []
        driven: dict[tuple[int, str], _Conn] = {}
        for src, dst, mapping, conv in self._conn_specs:
            sb, sp = self._split(src, byname)
            db, dp = self._split(dst, byname)
            if sp not in sb.outputs:
                raise ValueError(f"connection {src} -> {dst}: {sb.name!r} has no output {sp!r} "
                                 f"(outputs: {', '.join(sb.outputs) or 'none'})")
            if dp not in db.inputs:
                raise ValueError(f"connection {src} -> {dst}: {db.name!r} has no input {dp!r} "
                                 f"(inputs: {', '.join(db.inputs) or 'none'})")
            if (db.idx, dp) in driven:
                raise ValueError(f"input {dst} is connected twice (from {driven[(db.idx, dp)].src} "
                                 f"and {src})")
            su = (getattr(sb.block, "units", None) or {}).get(sp)
            du = (getattr(db.block, "units", None) or {}).get(dp)
            m = check_connection(src, su, dst, du, mapping, conv)
            check_kinds(src, sb.kinds[sp], dst, db.kinds[dp], mapping)
            (so, sn), (do, dn) = sb.out_at[sp], db.in_at[dp]
            if sn != dn or (sb.shapes.get(sp) or ()) != (db.shapes.get(dp) or ()):
                raise ValueError(f"connection {src} -> {dst}: shapes differ ({src}: "
                                 f"{sb.shapes.get(sp) or 'scalar'}, {dst}: {db.shapes.get(dp) or 'scalar'})")
            for j in range(sn):  # an array connection moves every element
                c = _Conn(sb.idx, sp, sb.out_slot + so + j, db.idx, dp, db.in_slot + do + j,
                          m, src, dst)
                conns.append(c)
                driven.setdefault((db.idx, dp), c)
        self._conns = conns
        self._driven = driven
        for ev in self._events:
            self._check_event(ev)
        for sc in self._stops:
            self._check_stop(sc)

        # order of feedthrough blocks (phase A) and loop detection
        ft = [b for b in bl if b.is_feedthrough]
        hard: dict[int, list[_Conn]] = {b.idx: [] for b in ft}
        soft: dict[int, list[_Conn]] = {b.idx: [] for b in ft}
        for c in conns:
            sb, db = bl[c.src_b], bl[c.dst_b]
            if sb.is_feedthrough and db.is_feedthrough:
                (hard if c.dst_port in db.direct else soft)[c.src_b].append(c)
        self._check_loops(ft, hard)
        self._feedthrough_order, self._cut = self._toposort(ft, hard, soft)
        self._step6_order = _step_order([b for b in bl if not b.is_feedthrough or b.is_fast], conns)
        # GS look-ahead: state source earlier in phase B with the same period
        self._lookahead = set()
        if self.method == "gauss-seidel":
            pos = {b.idx: i for i, b in enumerate(self._step6_order) if not b.is_feedthrough}
            for ci, c in enumerate(conns):
                sb, db = bl[c.src_b], bl[c.dst_b]
                if (not sb.is_feedthrough and not db.is_feedthrough
                        and sb.idx in pos and db.idx in pos and pos[sb.idx] < pos[db.idx]
                        and sb.period_ticks == db.period_ticks):
                    self._lookahead.add(ci)
        self._build_finite_check()
        self._built = True

    def _build_finite_check(self):
        """Slots to scan for non-finite values, in the order a tick computes them: state
        block outputs (phase B order), each feedthrough block's inputs then outputs
        (topological order), the state blocks' inputs; ports a block lists in
        ``allow_nonfinite`` are left out."""
        order: list[int] = []
        info: dict[int, tuple[str, str, str]] = {}

        def allowed(b):
            a = getattr(b.block, "allow_nonfinite", ())
            return set(b.inputs) | set(b.outputs) if a is True else set(a or ())

        def add(b, ports, slot0, kind):
            ok = allowed(b)
            at = b.out_at if kind == "output" else b.in_at
            for port in ports:
                if port not in ok:
                    off, size = at[port]
                    for j in range(size):
                        order.append(slot0 + off + j)
                        info[slot0 + off + j] = (b.name, port, kind)

        for b in self._step6_order:  # outputs at t_k of the state blocks' previous step
            if not b.is_feedthrough:
                add(b, b.outputs, b.out_slot, "output")
        for b in self._feedthrough_order:  # feedthrough blocks: gather inputs, then step
            add(b, b.inputs, b.in_slot, "input")
            add(b, b.outputs, b.out_slot, "output")
        for b in self._bl:  # inputs of the state blocks, gathered last
            if not b.is_feedthrough:
                add(b, b.inputs, b.in_slot, "input")
        self._nf_order = order
        self._nf_info = info
        n_all = self._n_main - 1
        self._nf_cols = None if len(order) == n_all else np.array(sorted(order), dtype=np.intp)

    def _find_nonfinite(self, r0: int, r1: int):
        """First non-finite value in rows [r0, r1) of the row buffer:
        (row, slot, value) or None."""
        if r1 <= r0 or not self._nf_order:
            return None
        raw = self.recorder.raw
        blk = raw[r0:r1] if self._nf_cols is None else raw[r0:r1, self._nf_cols]
        fin = np.isfinite(blk)
        if fin.all():
            return None
        row = r0 + int(np.flatnonzero(~fin.all(axis=1))[0])
        vals = raw[row]
        for slot in self._nf_order:
            x = vals[slot]
            if not math.isfinite(x):
                return row, slot, float(x)
        return None  # pragma: no cover - the time column is always finite

    def _nonfinite_error(self, row: int, slot: int, value: float) -> NonFiniteError:
        bname, port, kind = self._nf_info[slot]
        t = float(self.recorder.raw[row, 0])
        what = "NaN" if value != value else ("+Inf" if value > 0 else "-Inf")
        text = f"block {bname!r}: {kind} {port!r} is {what} at t = {t:.9g} s"
        if kind == "input":
            b = next(x for x in self._bl if x.name == bname)
            c = self._driven.get((b.idx, port))
            if c is not None:
                text += (f" (from the connection {c.src} -> {c.dst}; {c.src} = "
                         f"{float(self.recorder.raw[row, c.src_slot])!r})")
            else:
                text += " (set by an event or a start value)"
        text += "; a non-finite signal stops the run"
        return NonFiniteError(text, block=bname, variable=port, kind=kind, value=value, time=t)

    def _scan(self) -> None:
        """Scan the rows recorded since the last scan; raise NonFiniteError (with the row
        count cut after the offending row) when a value is NaN/Inf."""
        rec = self.recorder
        r0 = self._scan_r if self._scan_r <= rec.rows else 0
        self._scan_r = rec.rows
        if not self.check_finite:
            return
        hit = self._find_nonfinite(r0, rec.rows)
        if hit is not None:
            raise self._stop_nonfinite(*hit)

    def _stop_nonfinite(self, row, slot, value) -> NonFiniteError:
        err = self._nonfinite_error(row, slot, value)
        self.recorder.rows = row + 1
        self._scan_r = row + 1
        # events fired after the offending tick belong to ticks whose rows are dropped
        keep = [f for f in self._fired if f.time <= err.time]
        self._fired[:] = keep
        return err

    @staticmethod
    def _split(ref: str, byname):
        if not isinstance(ref, str) or "." not in ref:
            raise ValueError(f"{ref!r} is not of the form 'block.port'")
        bn, port = ref.split(".", 1)
        if bn not in byname:
            raise ValueError(f"{ref!r}: no block named {bn!r} (blocks: {', '.join(byname)})")
        return byname[bn], port

    def _check_loops(self, ft, hard):
        """Tarjan SCC on the direct edges; raise AlgebraicLoopError for a cycle."""
        idx_of, low, on, stack, counter = {}, {}, set(), [], [0]
        sccs = []
        adj = {i: [c.dst_b for c in cs] for i, cs in hard.items()}
        sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(ft) + 100))

        def strong(v):
            idx_of[v] = low[v] = counter[0]
            counter[0] += 1
            stack.append(v)
            on.add(v)
            for w in adj[v]:
                if w not in idx_of:
                    strong(w)
                    low[v] = min(low[v], low[w])
                elif w in on:
                    low[v] = min(low[v], idx_of[w])
            if low[v] == idx_of[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                sccs.append(comp)

        for b in ft:
            if b.idx not in idx_of:
                strong(b.idx)
        for comp in sccs:
            cs = set(comp)
            if len(comp) == 1 and comp[0] not in adj[comp[0]]:
                continue
            # an explicit cycle inside the component
            start = min(comp)
            path, conn_path, seen = [start], [], {start}

            def dfs(v):
                for c in hard[v]:
                    w = c.dst_b
                    if w not in cs:
                        continue
                    if w == start:
                        conn_path.append(c)
                        return True
                    if w not in seen:
                        seen.add(w)
                        path.append(w)
                        conn_path.append(c)
                        if dfs(w):
                            return True
                        path.pop()
                        conn_path.pop()
                return False

            dfs(start)
            names = [self._bl[i].name for i in path]
            text = ", ".join(f"{c.src} -> {c.dst}" for c in conn_path)
            raise AlgebraicLoopError(
                f"algebraic loop through blocks {', '.join(names)}: {text} (each of these inputs "
                f"acts directly on its block's outputs at the same tick; break the loop with a "
                f"block without feedthrough, e.g. a unit delay, or declare fewer direct inputs)",
                names, [(c.src, c.dst) for c in conn_path])

    def _toposort(self, ft, hard, soft):
        """Topological order of phase A; soft edges that would close a cycle are cut."""
        ids = [b.idx for b in ft]
        edges = {i: set() for i in ids}
        for i in ids:
            for c in hard[i]:
                edges[i].add(c.dst_b)
        cut = []
        # add soft edges one by one if they keep the graph acyclic
        for i in ids:
            for c in soft[i]:
                if c.dst_b == i or self._reaches(edges, c.dst_b, i):
                    cut.append(c)
                else:
                    edges[i].add(c.dst_b)
        indeg = {i: 0 for i in ids}
        for i in ids:
            for j in edges[i]:
                indeg[j] += 1
        ready = [i for i in ids if indeg[i] == 0]
        order = []
        while ready:
            ready.sort()
            i = ready.pop(0)
            order.append(self._bl[i])
            for j in edges[i]:
                indeg[j] -= 1
                if indeg[j] == 0:
                    ready.append(j)
        assert len(order) == len(ids), "internal: cycle left after loop check"
        return order, cut

    @staticmethod
    def _reaches(edges, a, b):
        seen, todo = set(), [a]
        while todo:
            v = todo.pop()
            if v == b:
                return True
            if v in seen:
                continue
            seen.add(v)
            todo.extend(edges[v])
        return False

    def _check_event(self, ev: Event):
        r = (ev.time - self.t0) / self.h
        if r < -1e-9 or abs(r - round(r)) > 1e-9 * max(1.0, abs(r)):
            raise ValueError(f"event at t = {ev.time} s ({ev.target}): not on the time grid "
                             f"t0 + k*{self.h} s with k >= 0")
        if not isinstance(ev.target, str) or "." not in ev.target:
            raise ValueError(f"event target {ev.target!r} is not of the form 'block.var'")
        bn, var = ev.target.split(".", 1)
        blk = self.blocks.get(bn)
        if blk is None:
            raise ValueError(f"event target {ev.target!r}: no block named {bn!r}")
        if getattr(self, "_driven", None) is None:  # checked again when the system is built
            return
        b = next(x for x in self._bl if x.name == bn)
        params = getattr(blk, "parameters", None)
        if not b.is_fast and params is not None and var in params and var not in b.inputs:
            return  # a declared parameter (e.g. the value of a Constant)
        if var in b.outputs:
            raise ValueError(f"event target {ev.target!r} is an output; set an input or parameter")
        if var in b.inputs:
            if (b.idx, var) in self._driven:
                raise ValueError(f"event target {ev.target!r} is connected (from "
                                 f"{self._driven[(b.idx, var)].src}); the connection would overwrite it")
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

    def _check_stop(self, sc: StopCondition):
        if sc.func is None and sc.signal not in self._index:
            raise ValueError(f"stop condition {sc.name!r}: unknown signal {sc.signal!r}; known: "
                             f"{', '.join(self.signal_names[1:])}")

    def schedule(self) -> str:
        """Human-readable description of the schedule the master will run."""
        if not self._built:
            self._build()
        lines = [f"base step {self.h} s, method {self.method}"]
        lines.append("feedthrough blocks (in order): " +
                     (", ".join(f"{b.name}[p={b.period_ticks}]" for b in self._feedthrough_order)
                      or "none"))
        lines.append("state blocks (in order): " +
                     (", ".join(f"{b.name}[p={b.period_ticks}]" for b in self._step6_order
                                if not b.is_feedthrough) or "none"))
        for ci in sorted(self._lookahead):
            c = self._conns[ci]
            lines.append(f"Gauss-Seidel look-ahead: {c.src} -> {c.dst}")
        for c in self._cut:
            lines.append(f"cut (one-tick delay, not a direct input): {c.src} -> {c.dst}")
        return "\n".join(lines)

    # ---- runtime ----------------------------------------------------------------------------------
    def _init(self):
        """Allocate the signal vector, apply t0 events, start blocks in init order."""
        bl = self._bl
        self.V = V = (ctypes.c_double * self._n_slots)()
        self.Vn = np.ctypeslib.as_array(V)
        self._time_cell = ctypes.c_double.from_buffer(V, 0)
        V[0] = self.t0
        self._python_inputs = {}
        # blocks whose output slots hold computed values: Python blocks declaring
        # initial_outputs, then every block once started (or, in a loop at t0, once its
        # FMU has computed its outputs in initialization mode); a connection from any other
        # block leaves its destination's own start value in place at initialization (an FMU
        # output's start attribute is no value of it before the FMU computed it)
        self._valued = set()
        for b in bl:
            blk = b.block
            if not b.is_fast and getattr(blk, "initial_outputs", None) is not None:
                self._valued.add(b.idx)
            if b.is_fast:
                for j, x in enumerate(blk.input_start):
                    V[b.in_slot + j] = x
                for j, x in enumerate(blk.initial_outputs):
                    V[b.out_slot + j] = x
            else:
                io = getattr(blk, "initial_outputs", None)
                if io is not None:
                    if len(io) != b.n_out:
                        raise ValueError(f"block {b.name!r}: initial_outputs has {len(io)} values "
                                         f"for {b.n_out} output slots {b.outputs}")
                    for j, x in enumerate(io):
                        V[b.out_slot + j] = float(x)
                # one value per input slot (an array port: its elements, flat); an
                # unconnected input keeps the block's input_start (default 0)
                ist = getattr(blk, "input_start", None)
                u0 = [0.0] * b.n_in if ist is None else [float(x) for x in ist]
                if len(u0) != b.n_in:
                    raise ValueError(f"block {b.name!r}: input_start has {len(u0)} values for "
                                     f"{b.n_in} input slots {b.inputs}")
                for j, x in enumerate(u0):
                    V[b.in_slot + j] = x
                self._python_inputs[b.idx] = u0
        # events at t0 before starting
        self._events_sorted = sorted(self._events, key=lambda e: e.time)
        self._ev_pos = 0
        self._apply_events(0)

        # start-up order (module docstring, "Initialization")
        steps = _init_schedule(bl, self._conns)
        self._init_order = [b for st in steps for b in st.blocks]
        for st in steps:
            if st.loop:
                # exit initialization mode with the settled inputs, all gathered before
                # the first exit (an FMU's outputs may change when it exits)
                for b, u in zip(st.blocks, self._settle_loop(st)):
                    self._start_block(b, u)
            else:
                for b in st.blocks:
                    self._start_block(b, self._gather_slow(b))
        for b in bl:
            if b.pending_slot >= 0:
                for j in range(b.n_out):
                    V[b.pending_slot + j] = V[b.out_slot + j]
        self._current = None

    def _start_block(self, b: _BlockInfo, u: list[float]) -> None:
        """Start block ``b`` at t0 with inputs ``u``; publish its outputs."""
        t0 = self.t0
        self._current = b
        try:
            y = b.block.start(t0, u)
        except CosimError:
            raise
        except Exception as e:
            raise CosimError(f"block {b.name!r}: start raised {type(e).__name__}: {e}",
                             block=b.name, function="start", time=t0) from e
        y = tuple(y) if y is not None else ()
        if len(y) != b.n_out:
            raise CosimError(f"block {b.name!r}: start returned {len(y)} values for "
                             f"{b.n_out} output slots {b.outputs}", block=b.name,
                             function="start", time=t0)
        V = self.V
        for j, x in enumerate(y):
            V[b.out_slot + j] = x
        self._valued.add(b.idx)

    def _settle_loop(self, step: _InitStep) -> list[list[float]]:
        """Iterate the FMUs of a loop at t0 in initialization mode until the values they
        exchange settle (Jacobi: every round gathers all inputs from the previous round's
        outputs, so the result does not depend on the order the blocks were added in);
        returns the settled inputs of each block, with which the caller starts it (exits
        its initialization mode). Raises :class:`InitializationLoopError` when the values
        do not settle within ``INIT_MAX_ROUNDS`` rounds or become non-finite."""
        t0, V = self.t0, self.V
        members = step.blocks
        for b in members:
            self._current = b
            try:
                b.block.enter_initialization(t0)
            except CosimError:
                raise
            except Exception as e:
                raise CosimError(f"block {b.name!r}: enter_initialization raised "
                                 f"{type(e).__name__}: {e}", block=b.name,
                                 function="enter_initialization", time=t0) from e
        prev = None
        for rnd in range(INIT_MAX_ROUNDS + 1):
            us = [self._gather_slow(b) for b in members]
            cur = [V[c.dst_slot] for c in step.conns]
            bad = next((j for j, x in enumerate(cur) if not math.isfinite(x)), None)
            if bad is not None:
                c = step.conns[bad]
                raise _init_loop_error(step, f"diverges ({c.src} -> {c.dst} is {cur[bad]!r} "
                                             f"after {rnd} rounds in initialization mode)", t0)
            if prev is not None and _settled(prev, cur):
                return us
            if rnd == INIT_MAX_ROUNDS:
                j = max(range(len(cur)), key=lambda i: abs(cur[i] - prev[i])
                        / max(abs(cur[i]), abs(prev[i]), 1.0))
                c = step.conns[j]
                raise _init_loop_error(step, f"does not settle in {INIT_MAX_ROUNDS} rounds in "
                                             f"initialization mode (last change of {c.src} -> "
                                             f"{c.dst}: {prev[j]!r} -> {cur[j]!r})", t0)
            for b, u in zip(members, us):
                self._current = b
                y = tuple(b.block.initialization_outputs(u))
                if len(y) != b.n_out:
                    raise CosimError(f"block {b.name!r}: initialization_outputs returned {len(y)} "
                                     f"values for {b.n_out} output slots", block=b.name,
                                     function="initialization_outputs", time=t0)
                for j, x in enumerate(y):
                    V[b.out_slot + j] = x
                self._valued.add(b.idx)
            prev = cur

    def _gather_slow(self, b: _BlockInfo) -> list[float]:
        V = self.V
        valued = self._valued
        for c in self._conns:
            if c.dst_b == b.idx and c.src_b in valued:
                V[c.dst_slot] = c.mapping.apply(V[c.src_slot])
        u = [V[b.in_slot + j] for j in range(b.n_in)]
        if b.idx in self._python_inputs:
            self._python_inputs[b.idx][:] = u
            return self._python_inputs[b.idx]
        return u

    def _apply_events(self, k: int) -> None:
        """Apply all events with tick <= k not applied yet."""
        evs = self._events_sorted
        while self._ev_pos < len(evs):
            ev = evs[self._ev_pos]
            kev = int(round((ev.time - self.t0) / self.h))
            if kev > k:
                break
            self._ev_pos += 1
            self.V[0] = self.t0 + kev * self.h  # the time blocks see while the event applies
            self._apply_event(ev)
            self._fired.append(FiredEvent(self.t0 + kev * self.h, ev.target, ev.value))

    def _apply_event(self, ev: Event):
        bn, var = ev.target.split(".", 1)
        b = next(x for x in self._bl if x.name == bn)
        blk = b.block
        if var in b.inputs:
            off, size = b.in_at[var]
            if size > 1:  # an array port: a sequence of size values (or one for all)
                vals = np.broadcast_to(np.asarray(ev.value, dtype=float).ravel(), (size,))
                for j, x in enumerate(vals):
                    self.V[b.in_slot + off + j] = float(x)
                    if b.idx in self._python_inputs:
                        self._python_inputs[b.idx][off + j] = float(x)
                return
            self.V[b.in_slot + off] = float(ev.value)
            if b.idx in self._python_inputs:
                self._python_inputs[b.idx][off] = float(ev.value)
            return
        if b.is_fast:
            blk.set(var, ev.value)
        else:
            setattr(blk, var, ev.value)

    def _next_event_tick(self) -> int | None:
        if self._ev_pos < len(self._events_sorted):
            return int(round((self._events_sorted[self._ev_pos].time - self.t0) / self.h))
        return None

    # ---- code generation ------------------------------------------------------------------------------
    def _codegen(self, stops: list[StopCondition]):
        """Describe this run's tick as a :class:`cosim.tickloop.TickSpec` and bind its
        generated functions to this run's objects (compiled once per wiring)."""
        bl = self._bl
        V = self.V
        ns: dict[str, Any] = {"V": V, "Vn": self.Vn[: self._n_main], "t0": self.t0,
                              "h": self.h, "rows": self.recorder.raw, "view": self._view}
        into: dict[int, list[tuple[int, _Conn]]] = {b.idx: [] for b in bl}
        for ci, c in enumerate(self._conns):
            into[c.dst_b].append((ci, c))

        def gathers(b: _BlockInfo, lookahead: set[int] | None = None) -> list[Gather]:
            """The block's input copies; with ``lookahead`` only those connections, read
            from their source's pending outputs (Gauss-Seidel, step 6)."""
            out = []
            python_inputs = not b.is_fast and b.inputs
            for ci, c in into[b.idx]:
                slot = c.src_slot
                if lookahead is not None:
                    if ci not in lookahead:
                        continue
                    sb = bl[c.src_b]
                    if sb.pending_slot >= 0:
                        slot = sb.pending_slot + (c.src_slot - sb.out_slot)
                out.append(Gather(c.dst_slot, c.mapping.expr(f"V[{slot}]"),
                                  c.dst_slot - b.in_slot if python_inputs else None))
            return out

        ticks: dict[int, BlockTick] = {}
        terminations: list[tuple[str, str]] = []
        for b in bl:
            bt = ticks[b.idx] = BlockTick(b.idx, b.period_ticks, gathers=gathers(b),
                                          n_outputs=b.n_out, out_slot=b.out_slot)
            if b.is_fast:
                target = (b.out_slot if (b.is_feedthrough or b.pending_slot < 0)
                          else b.pending_slot)
                ops: FastOps = b.block.fast_ops(V, b.in_slot, target, self._time_cell,
                                                f"fmu{b.idx}_")
                b.block.set_period(b.dt)
                ns.update(ops.namespace)
                bt.fast = ops
                if ops.terminated:  # the block asked to end the run: a stop at this tick
                    terminations.append((ops.terminated, f"{b.name}.terminateSimulation"))
            else:
                ns[f"step_{b.idx}"] = b.block.step
                ns[f"u_{b.idx}"] = self._python_inputs[b.idx] if b.inputs else ()
                ns[f"dt_{b.idx}"] = b.dt
                bt.step_slot = b.pending_slot if b.pending_slot >= 0 else b.out_slot
            if not b.is_feedthrough:
                la = {ci for ci, c in into[b.idx] if ci in self._lookahead}
                if la:
                    bt.lookahead = gathers(b, la)
        for j, ob in enumerate(self.observers):
            ns[f"observe_{j}"] = ob.step
        # a block's termination request first (the run ends there whatever else holds)
        tests: list[StopTest] = []
        del stops[self._n_user_stops:]
        for expr, name in terminations:
            stops.append(StopCondition(func=_never, name=name))
            tests.append(StopTest(len(stops) - 1, expr=expr))
        for j, sc in enumerate(stops[: self._n_user_stops]):
            if sc.func is None:
                tests.append(StopTest(j, slot=self._index[sc.signal], op=sc.op,
                                      value=float(sc.value)))
            else:
                ns[f"stop_{j}"] = sc.func
                tests.append(StopTest(j))
        spec = TickSpec(
            publish=[BlockTick(b.idx, b.period_ticks, n_outputs=b.n_out,
                               pending_slot=b.pending_slot, published_slot=b.out_slot)
                     for b in self._step6_order if b.pending_slot >= 0],
            feedthrough=[ticks[b.idx] for b in self._feedthrough_order],
            state=[ticks[b.idx] for b in self._step6_order],
            feedthrough_state=frozenset(b.idx for b in self._step6_order if b.is_feedthrough),
            record_every=self.recorder.every,
            observer_every=[int(getattr(ob, "every", 1)) for ob in self.observers],
            stops=tests)
        self._tick = tickloop.bind(spec, ns)
        self._line_info = dict(self._tick.line_info)

    def _check_short_step(self, t_end: float) -> None:
        """A stop time off the grid shortens the last step of every block: possible
        when every block runs at the base step and can take a step of another size."""
        if not self._built:
            self._build()
        for b in self._bl:
            if b.period_ticks != 1:
                raise ValueError(f"t_end = {t_end} s is not on the time grid t0 + k*{self.h} s, and "
                                 f"block {b.name!r} has period {b.dt} s: a shortened last step "
                                 f"needs every block at the base step")
            if b.is_fast and not getattr(b.block, "variable_step", True):
                raise ValueError(f"t_end = {t_end} s is not on the time grid t0 + k*{self.h} s, and "
                                 f"block {b.name!r} cannot take a shortened last step (its FMU "
                                 f"declares canHandleVariableCommunicationStepSize = false)")

    def _short_step(self, k: int, t_end: float, stops) -> StopInfo | None:
        """Step 6 of tick k with every block advancing only to ``t_end`` [s] (a stop
        time off the grid), then steps 1-5 at t_end."""
        rest = t_end - (self.t0 + k * self.h)
        short_dt = {}
        for b in self._bl:
            if b.is_fast:
                b.block.set_period(rest)
            else:
                short_dt[f"dt_{b.idx}"] = rest
        advance_short = self._tick.advance_with(**short_dt)
        rec = self.recorder
        self._phase = ("advance", k, rec.rows)
        advance_short(k)
        self._pending_advance = False
        if rec.room() <= 0:
            rec.make_room()
            self._scan_r = min(self._scan_r, rec.rows)
        # the final tick at t_end: k as a float puts t = t0 + k*h on t_end
        kf = (t_end - self.t0) / self.h
        self._phase = ("final", k + 1, rec.rows)
        ks, j, r = self._tick.final(kf, rec.rows)
        rec.rows = r
        self._scan()
        self._off_grid_end = t_end
        if ks >= 0:
            sc = stops[j]
            return StopInfo(sc.name, t_end, k + 1, sc)
        return None

    # ---- run -------------------------------------------------------------------------------------------
    def run(self, t_end: float, *, stop: Sequence | None = None, output=None,
            progress: bool | None = None, finish: bool = True) -> Result:
        """Simulate up to ``t_end`` [s] (on the time grid) and return the :class:`Result`.

        ``stop``: extra stop conditions for this run (tuples or callables); ``output``:
        CSV path written at the end (also on error); ``progress``: None = tqdm bar if
        stderr is a terminal and the run takes more than ~2 s, True/False to force;
        ``finish``: finish all blocks at the end (False keeps them for a further run).
        """
        if self._closed:
            raise RuntimeError("the system is finished (closed); build a new System to run again")
        if not self._built:
            self._build()
        stops = list(self._stops) + [StopCondition.make(s) for s in (stop or [])]
        for sc in stops:
            self._check_stop(sc)
        if getattr(self, "_off_grid_end", None) is not None:
            raise RuntimeError(f"the previous run ended off the time grid at t = "
                               f"{self._off_grid_end} s; a run cannot continue from there")
        r = (float(t_end) - self.t0) / self.h
        off_grid = abs(r - round(r)) > 1e-9 * max(1.0, abs(r))
        K = int(math.floor(r)) if off_grid else int(round(r))
        if off_grid:
            self._check_short_step(float(t_end))
        if K < self._k:
            raise ValueError(f"t_end = {t_end} s is not after the current time "
                             f"{self.t0 + (self._k - 1) * self.h} s" if self._started else
                             f"t_end = {t_end} s is before the start time {self.t0} s")
        wall0 = _time.perf_counter()
        rec = self.recorder
        stop_info = None
        error = None
        n_fired0 = len(self._fired)
        prog = None
        first = not self._started
        if first:
            rec.bind(self.signal_names[: self._n_main], self._n_main, self.h)
            rec.kinds = self._slot_kinds
        rec.begin(self._rows_bound(K, off_grid))
        try:
            if first:
                self._started = True
                self._phase = ("init", 0, 0)
                self._init()
                self._view = SignalView(self.V, self._index)
                for ob in self.observers:
                    ob.start(list(self.signal_names[: self._n_main]), self.t0)
            self._n_user_stops = len(stops)
            self._codegen(stops)
            if progress is not False:
                prog = Progress(self.t0 + self._k * self.h, self.t0 + K * self.h, force=bool(progress))
            stop_info = self._drive(K, stops, prog)
            if off_grid and stop_info is None:
                stop_info = self._short_step(K, float(t_end), stops)
        except FmuTerminate as e:
            out = self._wrap_exception(e)  # fixes the recorded row count
            if isinstance(out, NonFiniteError):
                error = out
            else:
                t_tick = self.V[0]
                stop_info = StopInfo(f"{e.block}.terminateSimulation", t_tick,
                                     int(round((t_tick - self.t0) / self.h)))
                finish = True
        except Exception as e:  # noqa: BLE001 - FMU errors, and Python blocks raising in the loop
            error = self._wrap_exception(e)
        except BaseException:  # KeyboardInterrupt, SystemExit: finish the blocks first
            self.close()
            raise
        finally:
            if prog is not None:
                prog.close()
        wall = _time.perf_counter() - wall0
        t_reached = self.t0 + (self._k - 1) * self.h if self._k > 0 else self.t0
        if getattr(self, "_off_grid_end", None) is not None:
            t_reached = self._off_grid_end
        if stop_info is not None:
            t_reached = stop_info.time
        if error is not None and error.time is not None:
            t_reached = error.time
        res = Result(self._take_recorder(), stop_info, self._fired[n_fired0:], t_reached,
                     self._k, wall, error)
        if error is not None or finish:
            self.close()
        if output is not None:
            res.to_csv(output)
        if error is not None:
            error.result = res
            raise error
        return res

    def _take_recorder(self) -> Recorder:
        """Hand the recorded samples of this run to the result (trimmed to the rows
        recorded); the system's recorder starts the next run with a new record."""
        return self.recorder.detach()

    def _rows_bound(self, K: int, off_grid: bool) -> int:
        """Most rows a run from tick ``self._k`` to ``K`` records: the ticks in [k, K)
        on the decimation grid, the final tick K, and the tick at an off-grid stop time
        (a stop condition ends it earlier: its tick off the grid replaces later rows)."""
        dec = self.recorder.every
        n_loop = max(0, (K - 1) // dec - (self._k - 1) // dec)
        return n_loop + 1 + (1 if off_grid else 0)

    def _drive(self, K: int, stops, prog) -> StopInfo | None:
        rec = self.recorder
        scan_rows = rec.chunk_rows
        dec = rec.every
        tick = self._tick
        loop, final, advance = tick.loop, tick.final, tick.advance
        Vn = self.Vn[: self._n_main]
        if self._pending_advance:  # continue a previous run: step 6 of the last tick
            k = self._k - 1
            self._apply_events(k)
            self._phase = ("advance", k, rec.rows)
            advance(k)
            self._pending_advance = False
        self._scan_r = min(self._scan_r, rec.rows)
        k = self._k
        while k < K:
            # a chunk of full ticks: up to the next event, bounded so that the recorder's
            # rows cannot overflow inside it ([k, k + free*dec) holds `free` rows) and
            # that the non-finite scan sees at most scan_rows new rows
            self._apply_events(k)
            kb = K
            ne = self._next_event_tick()
            if ne is not None and ne < kb:
                kb = ne
            if rec.room() <= 0:
                rec.make_room()
                self._scan_r = min(self._scan_r, rec.rows)
            free = min(rec.room(), scan_rows)
            kb = min(kb, k + min(free * dec, 65536))
            self._phase = ("loop", k, rec.rows)
            ks, j, r = loop(k, kb, rec.rows)
            rec.rows = r
            if ks >= 0 and ks % dec != 0:  # the stop tick is recorded off the grid
                if rec.room() <= 0:
                    self._scan()  # before a selection's row buffer moves on
                    rec.make_room()
                    self._scan_r = min(self._scan_r, rec.rows)
                rec.append_row(Vn)
            self._scan()
            if ks >= 0:
                self._k = ks + 1
                self._pending_advance = True
                sc = stops[j]
                return StopInfo(sc.name, self.t0 + ks * self.h, ks, sc)
            k = kb
            self._k = k
            if prog is not None:
                prog.update(self.t0 + k * self.h)
        # final tick K: steps 1-5 only
        if k == K:
            self._apply_events(K)
            if rec.room() <= 0:
                rec.make_room()
                self._scan_r = min(self._scan_r, rec.rows)
            self._phase = ("final", K, rec.rows)
            ks, j, r = final(K, rec.rows)
            rec.rows = r
            self._scan()
            self._k = K + 1
            self._pending_advance = True
            if ks >= 0:
                sc = stops[j]
                return StopInfo(sc.name, self.t0 + ks * self.h, ks, sc)
        return None

    def _wrap_exception(self, e: BaseException) -> CosimError:
        """Turn an exception from the generated loop into a CosimError naming the block,
        and fix the recorder's row count to the rows completed before it."""
        if isinstance(e, NonFiniteError):
            return e  # raised by _scan, rows already cut
        tb = e.__traceback__
        where = None
        while tb is not None:
            fname = tb.tb_frame.f_code.co_filename
            if fname in self._line_info:
                where = (fname, tb.tb_lineno)
            tb = tb.tb_next
        kind, k0, r0 = getattr(self, "_phase", ("?", self._k, self.recorder.rows))
        t = self.V[0] if hasattr(self, "V") else self.t0
        k_err = int(round((t - self.t0) / self.h))
        bname, phase = None, "pre"
        if where is not None:
            bidx, phase = self._line_info[where[0]].get(where[1], (-1, "pre"))
            if bidx >= 0:
                bname = self._bl[bidx].name
            elif bidx == OBSERVER:
                bname, phase = "observer", "obs"
            elif bidx == STOP:
                bname, phase = "stop condition", "stop"
        rec = self.recorder
        dec = rec.every
        if kind == "loop":
            n = ((k_err - 1) // dec) - ((k0 - 1) // dec)  # rows at ticks in [k0, k_err)
            if phase in ("post", "obs", "stop") and k_err % dec == 0:
                n += 1
            rec.rows = r0 + n
        elif kind == "final":
            rec.rows = r0 + (1 if phase in ("post", "obs", "stop") else 0)
        else:
            rec.rows = r0
        if isinstance(e, (CosimError, FmuTerminate)):
            err = e
        else:
            what = "step" if bname not in ("observer", "stop condition") else "call"
            err = CosimError(f"block {bname!r}: {what} raised {type(e).__name__}: {e} at t = {t:.9g} s"
                             if bname else f"{type(e).__name__}: {e} at t = {t:.9g} s",
                             block=bname, function=what, time=t)
            err.__cause__ = e
        return self._nonfinite_before(err, k_err)

    def _nonfinite_before(self, err, k_err: int):
        """A NaN/Inf in the rows not scanned yet is the root cause of a later failure:
        report it instead (a NaN at the failing tick itself is added to the message)."""
        if not self.check_finite:
            return err
        rec = self.recorder
        r0 = self._scan_r if self._scan_r <= rec.rows else 0
        hit = self._find_nonfinite(r0, rec.rows)
        if hit is None:
            return err
        row, slot, value = hit
        t_nf = float(rec.raw[row, 0])
        k_nf = int(round((t_nf - self.t0) / self.h))
        if isinstance(err, FmuTerminate) or k_nf < k_err:
            nf = self._stop_nonfinite(row, slot, value)
            if not isinstance(err, FmuTerminate):
                when = f" to t = {err.time:.9g} s" if err.time is not None else ""
                nf.args = (f"{nf.args[0]} (the run went on{when}, where: {err})",)
                nf.__cause__ = err
            return nf
        note = self._nonfinite_error(row, slot, value)
        if isinstance(err, CosimError) and err.args:
            err.args = (f"{err.args[0]} [the tick also has a non-finite signal: {note.args[0]}]",)
        err.nonfinite = note
        return err

    def close(self) -> None:
        """Finish all blocks (terminate/free FMUs). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._tick = None  # the generated loop holds views of blocks' buffers (shared memory)
        errors = []
        for b in self.blocks.values():
            try:
                b.finish()
            except Exception as e:  # noqa: BLE001 - finish every block
                errors.append(f"{b.name}: {e}")
        for ob in self.observers:
            try:
                ob.finish()
            except Exception as e:  # noqa: BLE001
                errors.append(f"observer {ob!r}: {e}")
        if errors:
            import logging
            logging.getLogger("cosim.master").warning("finish failed: %s", "; ".join(errors))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
