"""The master's fast path: one tick of a :class:`cosim.master.System` as generated Python.

:mod:`cosim.master` decides *what* a tick does (the six steps of its module docstring,
the block order, which connection feeds which slot); this module turns that into three
Python functions without a loop over blocks, a dictionary or an attribute lookup per
tick: every slot index is a literal in the source, every object the tick uses is a
local variable (a default argument), so a tick costs the block calls and the slot
copies, nothing else.

Contract
========

The caller describes the wiring as a :class:`TickSpec` (plain data: slot numbers,
expressions, source lines of fast blocks) and binds it to the objects of one run with a
namespace, a dict ``name -> object`` that must define every name the spec uses:

* ``V`` - the signal vector (ctypes double array; ``V[0]`` is the time t [s]),
  ``Vn`` - a numpy view of its recorded part, ``t0`` [s] and ``h`` [s] - the time grid,
  ``rows`` - the recorder's preallocated rows (numpy, one whole signal vector ``Vn`` per
  recorded tick: the run's record itself, or a selection's row buffer),
  ``view`` - the signal view given to observers and callable stop conditions;
* per Python block with index i: ``step_i`` (its bound ``step``), ``u_i`` (its input
  list, filled in place; ``()`` without inputs) and ``dt_i`` (its period [s]);
* ``observe_j`` and ``stop_j``: observer ``step`` functions and callable stop
  conditions;
* everything a fast block's lines use (``FastOps.namespace``, names with the block's
  prefix, see :mod:`cosim.fastblock`).

:func:`bind` returns a :class:`TickLoop` with

``loop(k_first, k_end, row) -> (k_stop, j_stop, row)``
    full ticks k_first .. k_end - 1 (steps 2-6; events, step 1, are the caller's, between
    chunks). ``row`` is the next free recorder row; it returns the row after the last
    one written and, if stop condition ``j_stop`` held at tick ``k_stop``, returns right
    after step 5 of that tick (k_stop = j_stop = -1 otherwise);
``final(k, row) -> (k_stop, j_stop, row)``
    steps 2-5 of tick k (the last tick of a run: nothing steps past the end time);
``advance(k) -> None``
    step 6 of tick k (a further run continues with it);

and ``line_info``: for each generated file name (``<cosim-loop>``, ``<cosim-final>``,
``<cosim-advance>``) the map line -> (block index, phase), with the pseudo-blocks
:data:`RECORDER`, :data:`OBSERVER` and :data:`STOP` and the phases ``"pre"`` (steps 2-4),
``"rec"``, ``"obs"``, ``"stop"`` and ``"post"`` (step 6), so that an exception raised
in the loop can name the block and the step it came from.

Caching
=======

The source is a pure function of the spec (the wiring), never of the objects of a run:
those are bound as default arguments each time. The compiled code is therefore cached
on the source text: a further run of the same system, or another system with the same
wiring (a sweep, a benchmark building a fresh system per round), pays only for writing
the source and one ``exec`` of the cached code, not for ``compile``: 0.13 instead of
0.6 ms per run for a plant FMU and a controller, 2.4 instead of 16 ms for 64 FMUs
(idle machine).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import CodeType
from typing import Any

__all__ = ["Gather", "BlockTick", "StopTest", "TickSpec", "TickLoop", "bind",
           "RECORDER", "OBSERVER", "STOP"]

#: pseudo-block indices of ``line_info`` for lines that are not a block's
RECORDER, OBSERVER, STOP = -1, -2, -3

_IND = "        "  # statements of a tick (inside the function and its for/if)
_CACHE_SIZE = 256  # compiled sources kept (one entry per wiring and kind)
_compiled: dict[tuple[str, str], CodeType] = {}


@dataclass(frozen=True)
class Gather:
    """One input slot filled from a source expression at a tick.

    ``expr`` reads V (e.g. ``"V[8]"`` or ``"V[8] * 0.001"``); ``input_index`` is the
    position in a Python block's input list ``u_i`` (None for a fast block, which reads
    V itself)."""

    slot: int
    expr: str
    input_index: int | None = None


@dataclass
class BlockTick:
    """What one block does in a tick.

    index : block index (``step_<index>`` etc. in the namespace).
    period_ticks : the block runs at ticks k with k % period_ticks == 0.
    gathers : its inputs, copied before it runs (step 3 for a feedthrough block, step 4
        for a state block).
    lookahead : inputs gathered again just before its step 6 from the *pending* outputs
        of a state block that stepped earlier in the same tick (Gauss-Seidel).
    n_outputs : number of output slots (Python blocks: values returned by ``step``).
    out_slot : first output slot a feedthrough Python block writes in step 3.
    step_slot : first slot the block's step-6 outputs go to (a Python state block).
    pending_slot, published_slot : a state block with period_ticks > 1 writes its step-6
        outputs to n_outputs slots from ``pending_slot``; step 2 of its next tick copies
        them to the visible slots from ``published_slot`` (-1: not such a block).
    fast : the lines of a fast block (:class:`cosim.fastblock.FastOps`), None for a
        Python block.
    """

    index: int
    period_ticks: int = 1
    gathers: list[Gather] = field(default_factory=list)
    lookahead: list[Gather] = field(default_factory=list)
    n_outputs: int = 0
    out_slot: int = -1
    step_slot: int = -1
    pending_slot: int = -1
    published_slot: int = -1
    fast: Any = None


@dataclass(frozen=True)
class StopTest:
    """A stop condition checked in step 5: ``V[slot] <op> value``, or (``slot`` None) the
    callable ``stop_<number>(t, view)``, or (``expr`` given) a Python expression."""

    number: int
    slot: int | None = None
    op: str = ""
    value: float = 0.0
    expr: str | None = None


@dataclass
class TickSpec:
    """A tick of one system: see the module docstring.

    publish : state blocks with period_ticks > 1, in step order (step 2).
    feedthrough : feedthrough blocks in topological order (step 3).
    state : blocks that advance in step 6, in their order (fast feedthrough blocks
        included: their ``advance_lines`` run there).
    feedthrough_state : indices of the blocks in ``state`` that are feedthrough blocks
        (their inputs were gathered in step 3; step 6 only advances them).
    record_every : the recorder keeps ticks with k % record_every == 0.
    observer_every : per observer j, it sees ticks with k % every == 0.
    stops : the tests of step 5, in order (the first that holds ends the run).
    """

    publish: list[BlockTick] = field(default_factory=list)
    feedthrough: list[BlockTick] = field(default_factory=list)
    state: list[BlockTick] = field(default_factory=list)
    feedthrough_state: frozenset = frozenset()
    record_every: int = 1
    observer_every: list[int] = field(default_factory=list)
    stops: list[StopTest] = field(default_factory=list)


@dataclass
class TickLoop:
    """The generated functions of one run (see the module docstring)."""

    loop: Any
    final: Any
    advance: Any
    line_info: dict[str, dict[int, tuple[int, str]]]
    source: str  # of ``loop``, for reading and debugging
    spec: TickSpec
    namespace: dict[str, Any]

    def advance_with(self, **overrides) -> Any:
        """``advance`` bound with some namespace entries replaced (e.g. ``dt_<i>`` for a
        shortened last step)."""
        return _function(self.spec, "advance", dict(self.namespace, **overrides))[0]


# --- source writing ----------------------------------------------------------------------
def _guard(b: BlockTick, ind: str) -> tuple[str, list[str]]:
    """Indentation and the ``if k % p == 0:`` line of a block that is not due every tick."""
    if b.period_ticks == 1:
        return ind, []
    return ind + "    ", [f"{ind}if k % {b.period_ticks} == 0:"]


def _gather_lines(b: BlockTick, gathers: list[Gather], ind: str) -> list[str]:
    out = []
    for g in gathers:
        if g.input_index is None:
            out.append(f"{ind}V[{g.slot}] = {g.expr}")
        else:
            out.append(f"{ind}u_{b.index}[{g.input_index}] = V[{g.slot}] = {g.expr}")
    return out


def _python_step(b: BlockTick, ind: str, first_slot: int) -> list[str]:
    call = f"step_{b.index}(t, dt_{b.index}, u_{b.index})"
    if not b.n_outputs:
        return [f"{ind}{call}"]
    outs = ", ".join(f"V[{first_slot + j}]" for j in range(b.n_outputs))
    return [f"{ind}{outs}, = {call}" if b.n_outputs == 1 else f"{ind}{outs} = {call}"]


def _steps_before_record(spec: TickSpec) -> list[tuple[str, int, str]]:
    """Steps 2-4 as (line, block index, "pre")."""
    body: list[tuple[str, int, str]] = []

    def emit(lines, b):
        body.extend((ln, b.index, "pre") for ln in lines)

    for b in spec.publish:  # 2. slow state blocks publish their previous step
        ind, g = _guard(b, _IND)
        emit(g, b)
        emit([f"{ind}V[{b.published_slot + j}] = V[{b.pending_slot + j}]"
              for j in range(b.n_outputs)], b)
    for b in spec.feedthrough:  # 3. feedthrough blocks in topological order
        ind, g = _guard(b, _IND)
        emit(g, b)
        emit(_gather_lines(b, b.gathers, ind), b)
        if b.fast is not None:
            emit([ind + x for x in b.fast.set_lines + b.fast.get_lines] or [ind + "pass"], b)
        else:
            emit(_python_step(b, ind, b.out_slot), b)
    for b in spec.state:  # 4. inputs of the state blocks
        if b.index in spec.feedthrough_state:
            continue
        lines = _gather_lines(b, b.gathers, "")
        if lines:
            ind, g = _guard(b, _IND)
            emit(g, b)
            emit([ind + x for x in lines], b)
    return body


def _step_advance(spec: TickSpec) -> list[tuple[str, int, str]]:
    """Step 6 as (line, block index, "post")."""
    body: list[tuple[str, int, str]] = []
    for b in spec.state:
        ind, g = _guard(b, _IND)
        lines = []
        is_ft = b.index in spec.feedthrough_state
        if not is_ft and b.lookahead:
            lines += _gather_lines(b, b.lookahead, "")
        if b.fast is not None:
            f = b.fast
            lines += f.advance_lines if is_ft else f.set_lines + f.advance_lines + f.get_lines
        else:
            lines += _python_step(b, "", b.step_slot)
        if lines:
            body.extend((ln, b.index, "post") for ln in g)
            body.extend((ind + ln, b.index, "post") for ln in lines)
    return body


def _record_observe_stop(spec: TickSpec, every_tick: bool) -> list[tuple[str, int, str]]:
    """Step 5: the recorder row, the observers, the stop tests."""
    body = []
    if every_tick or spec.record_every == 1:
        body += [(f"{_IND}rows[row] = Vn", RECORDER, "rec"), (f"{_IND}row += 1", RECORDER, "rec")]
    else:
        body += [(f"{_IND}if k % {spec.record_every} == 0:", RECORDER, "rec"),
                 (f"{_IND}    rows[row] = Vn", RECORDER, "rec"),
                 (f"{_IND}    row += 1", RECORDER, "rec")]
    for j, every in enumerate(spec.observer_every):
        if every == 1:
            body.append((f"{_IND}observe_{j}(t, view)", OBSERVER, "obs"))
        else:
            body += [(f"{_IND}if k % {every} == 0:", OBSERVER, "obs"),
                     (f"{_IND}    observe_{j}(t, view)", OBSERVER, "obs")]
    for s in spec.stops:
        if s.expr is not None:
            test = s.expr
        elif s.slot is None:
            test = f"stop_{s.number}(t, view)"
        else:
            test = f"V[{s.slot}] {s.op} {float(s.value)!r}"
        body += [(f"{_IND}if {test}:", STOP, "stop"),
                 (f"{_IND}    return k, {s.number}, row", STOP, "stop")]
    return body


def _source(spec: TickSpec, kind: str, names: list[str]) -> tuple[str, dict[int, tuple[int, str]]]:
    """Source of one function ("loop", "final" or "advance") and its line info."""
    src: list[str] = []
    info: dict[int, tuple[int, str]] = {}

    def add(code, bidx=-1, phase=""):
        src.append(code)
        info[len(src)] = (bidx, phase)

    params = ", ".join(f"{n}={n}" for n in names)
    if kind == "loop":
        add(f"def tick_loop(k_first, k_end, row, {params}):")
        add("    for k in range(k_first, k_end):")
    elif kind == "final":
        add(f"def tick_final(k, row, {params}):")
        add("    if True:")
    else:
        add(f"def tick_advance(k, {params}):")
        add("    if True:")
    add(f"{_IND}t = t0 + k * h")
    add(f"{_IND}V[0] = t")
    if kind != "advance":
        for line in _steps_before_record(spec) + _record_observe_stop(spec, kind == "final"):
            add(*line)
    if kind != "final":
        for line in _step_advance(spec):
            add(*line)
    add("    return None" if kind == "advance" else "    return -1, -1, row")
    return "\n".join(src) + "\n", info


def _function(spec: TickSpec, kind: str, namespace: dict[str, Any]):
    names = sorted(namespace)
    src, info = _source(spec, kind, names)
    fname = f"<cosim-{kind}>"
    code = _compiled.get((fname, src))
    if code is None:
        if len(_compiled) >= _CACHE_SIZE:
            _compiled.pop(next(iter(_compiled)))  # oldest first
        code = _compiled[(fname, src)] = compile(src, fname, "exec")
    scope: dict[str, Any] = {"__builtins__": __builtins__, **namespace}
    exec(code, scope)  # defines the function; its defaults are this run's objects
    return scope[f"tick_{kind}"], fname, info, src


def bind(spec: TickSpec, namespace: dict[str, Any]) -> TickLoop:
    """The three tick functions of ``spec`` bound to the objects of ``namespace``."""
    fns, line_info = {}, {}
    source = ""
    for kind in ("loop", "final", "advance"):
        fn, fname, info, src = _function(spec, kind, namespace)
        fns[kind] = fn
        line_info[fname] = info
        if kind == "loop":
            source = src
    return TickLoop(fns["loop"], fns["final"], fns["advance"], line_info, source, spec,
                    namespace)
