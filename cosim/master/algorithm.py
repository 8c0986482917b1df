"""The algorithm of a tick: the order of the feedthrough blocks (with the cuts), the
step-6 order of the state blocks, the Gauss-Seidel look-ahead (:class:`Schedule`), and
from them the tick specification that :mod:`cosim.master.tickloop` turns into code
(module docstring of :mod:`cosim.master`: "One tick k")."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from ..fastblock import FastOps
from . import tickloop
from .events import StopCondition, never
from .graph import check_loops, step_order, toposort
from .observers import Observer, Recorder, SignalView
from .structure import BlockInfo, Conn, Structure
from .tickloop import BlockTick, Gather, StopTest, TickSpec

__all__ = ["Schedule", "plan_schedule", "bind_tick"]


@dataclass
class Schedule:
    """``feedthrough_order``: step 3, in topological order; ``cut``: non-direct
    connections that would close a cycle (their inputs see the previous tick's value);
    ``step6_order``: the blocks that step in step 6; ``lookahead``: indices of the
    connections whose destination steps with its source's new output (Gauss-Seidel)."""

    feedthrough_order: list[BlockInfo]
    cut: list[Conn]
    step6_order: list[BlockInfo]
    lookahead: set[int]


def plan_schedule(st: Structure, method: str) -> Schedule:
    """The schedule of ``st`` under ``method`` ("gauss-seidel" or "jacobi"); raises
    :class:`~cosim.errors.AlgebraicLoopError` for a loop of direct edges."""
    bl, conns = st.blocks, st.conns
    # order of feedthrough blocks (phase A) and loop detection
    ft = [b for b in bl if b.is_feedthrough]
    hard: dict[int, list[Conn]] = {b.idx: [] for b in ft}
    soft: dict[int, list[Conn]] = {b.idx: [] for b in ft}
    for c in conns:
        sb, db = bl[c.src_b], bl[c.dst_b]
        if sb.is_feedthrough and db.is_feedthrough:
            (hard if c.dst_port in db.direct else soft)[c.src_b].append(c)
    check_loops(bl, ft, hard)
    feedthrough_order, cut = toposort(bl, ft, hard, soft)
    step6 = step_order([b for b in bl if not b.is_feedthrough or b.is_fast], conns)
    # GS look-ahead: state source earlier in phase B with the same period
    lookahead: set[int] = set()
    if method == "gauss-seidel":
        pos = {b.idx: i for i, b in enumerate(step6) if not b.is_feedthrough}
        for ci, c in enumerate(conns):
            sb, db = bl[c.src_b], bl[c.dst_b]
            if (not sb.is_feedthrough and not db.is_feedthrough
                    and sb.idx in pos and db.idx in pos and pos[sb.idx] < pos[db.idx]
                    and sb.period_ticks == db.period_ticks):
                lookahead.add(ci)
    return Schedule(feedthrough_order, cut, step6, lookahead)


def bind_tick(st: Structure, sched: Schedule, V, Vn, time_cell, python_inputs: dict[int, list[float]],
              view: SignalView, t0: float, h: float, recorder: Recorder, observers: Sequence[Observer],
              stops: list[StopCondition], n_user_stops: int) -> tickloop.TickLoop:
    """Describe this run's tick as a :class:`cosim.master.tickloop.TickSpec` and bind its
    generated functions to this run's objects (compiled once per wiring): the signal
    vector ``V`` (``Vn`` its numpy view), the time cell the fast blocks read, the Python
    blocks' input lists. ``stops[n_user_stops:]`` is replaced by the blocks' termination
    requests (checked first)."""
    bl = st.blocks
    ns: dict[str, Any] = {"V": V, "Vn": Vn[: st.n_main], "t0": t0,
                          "h": h, "rows": recorder.raw, "view": view}
    into: dict[int, list[tuple[int, Conn]]] = {b.idx: [] for b in bl}
    for ci, c in enumerate(st.conns):
        into[c.dst_b].append((ci, c))

    def gathers(b: BlockInfo, lookahead: set[int] | None = None) -> list[Gather]:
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
            ops: FastOps = b.block.fast_ops(V, b.in_slot, target, time_cell,
                                            f"fmu{b.idx}_")
            b.block.set_period(b.dt)
            ns.update(ops.namespace)
            bt.fast = ops
            if ops.terminated:  # the block asked to end the run: a stop at this tick
                terminations.append((ops.terminated, f"{b.name}.terminateSimulation"))
        else:
            ns[f"step_{b.idx}"] = b.block.step
            ns[f"u_{b.idx}"] = python_inputs[b.idx] if b.inputs else ()
            ns[f"dt_{b.idx}"] = b.dt
            bt.step_slot = b.pending_slot if b.pending_slot >= 0 else b.out_slot
        if not b.is_feedthrough:
            la = {ci for ci, c in into[b.idx] if ci in sched.lookahead}
            if la:
                bt.lookahead = gathers(b, la)
    for j, ob in enumerate(observers):
        ns[f"observe_{j}"] = ob.step
    # a block's termination request first (the run ends there whatever else holds)
    tests: list[StopTest] = []
    del stops[n_user_stops:]
    for expr, name in terminations:
        stops.append(StopCondition(func=never, name=name))
        tests.append(StopTest(len(stops) - 1, expr=expr))
    for j, sc in enumerate(stops[: n_user_stops]):
        if sc.func is None:
            tests.append(StopTest(j, slot=st.index[sc.signal], op=sc.op,
                                  value=float(sc.value)))
        else:
            ns[f"stop_{j}"] = sc.func
            tests.append(StopTest(j))
    spec = TickSpec(
        publish=[BlockTick(b.idx, b.period_ticks, n_outputs=b.n_out,
                           pending_slot=b.pending_slot, published_slot=b.out_slot)
                 for b in sched.step6_order if b.pending_slot >= 0],
        feedthrough=[ticks[b.idx] for b in sched.feedthrough_order],
        state=[ticks[b.idx] for b in sched.step6_order],
        feedthrough_state=frozenset(b.idx for b in sched.step6_order if b.is_feedthrough),
        record_every=recorder.every,
        observer_every=[int(getattr(ob, "every", 1)) for ob in observers],
        stops=tests)
    return tickloop.bind(spec, ns)
