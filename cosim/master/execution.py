"""The execution of a built system: the signal vector, the start-up at t0, the events,
the chunks of generated ticks, the shortened last step, and the error attribution
(module docstring of :mod:`cosim.master`: "One tick k", "Initialization", "Stop time",
"Errors"). :class:`Execution` holds the state of the runs of one :class:`System`."""
from __future__ import annotations

import ctypes
import math

import numpy as np

from ..errors import CosimError, FmuTerminate, NonFiniteError
from . import tickloop
from .algorithm import Schedule, bind_tick
from .events import Event, FiredEvent, StopCondition, StopInfo
from .graph import INIT_MAX_ROUNDS, InitStep, init_loop_error, init_schedule, settled
from .nonfinite import NonFiniteMonitor
from .observers import Observer, Progress, Recorder, SignalView
from .structure import BlockInfo, Structure
from .tickloop import OBSERVER, STOP

__all__ = ["Execution", "check_short_step"]


def check_short_step(st: Structure, t_end: float, h: float) -> None:
    """A stop time off the grid shortens the last step of every block: possible
    when every block runs at the base step and can take a step of another size."""
    for b in st.blocks:
        if b.period_ticks != 1:
            raise ValueError(f"t_end = {t_end} s is not on the time grid t0 + k*{h} s, and "
                             f"block {b.name!r} has period {b.dt} s: a shortened last step "
                             f"needs every block at the base step")
        if b.is_fast and not getattr(b.block, "variable_step", True):
            raise ValueError(f"t_end = {t_end} s is not on the time grid t0 + k*{h} s, and "
                             f"block {b.name!r} cannot take a shortened last step (its FMU "
                             f"declares canHandleVariableCommunicationStepSize = false)")


class Execution:
    """The runtime state of a built system across its runs.

    ``V``: the signal vector (ctypes doubles; ``Vn`` its numpy view, ``time_cell`` its
    slot 0 as seen by the fast blocks); ``k``: the next tick whose steps 1-5 are to run,
    ``pending_advance``: step 6 of tick ``k - 1`` still to run; ``phase``: (what runs,
    its first tick, the recorder's rows then) for the error attribution; ``fired``: the
    events applied; ``off_grid_end``: the stop time [s] of a run that ended off the grid
    (no run continues from there)."""

    def __init__(self, st: Structure, sched: Schedule, monitor: NonFiniteMonitor,
                 recorder: Recorder, observers: list[Observer], t0: float, h: float):
        self.st, self.sched, self.monitor = st, sched, monitor
        self.recorder = recorder
        self.observers = observers
        self.t0, self.h = t0, h
        self.V = V = (ctypes.c_double * st.n_slots)()
        self.Vn = np.ctypeslib.as_array(V)
        self.time_cell = ctypes.c_double.from_buffer(V, 0)
        self.view = SignalView(V, st.index)
        self.python_inputs: dict[int, list[float]] = {}
        #: blocks whose output slots hold computed values (see init)
        self.valued: set[int] = set()
        self.events_sorted: list[Event] = []
        self.ev_pos = 0
        self.fired: list[FiredEvent] = []
        self.k = 0
        self.pending_advance = False
        self.phase: tuple[str, int, int] = ("init", 0, 0)
        self.tick: tickloop.TickLoop | None = None
        self.line_info: dict[str, dict[int, tuple[int, str]]] = {}
        self.off_grid_end: float | None = None
        self.init_order: list[BlockInfo] = []
        self.current: BlockInfo | None = None
        self.n_user_stops = 0

    # ---- start-up ------------------------------------------------------------------------------
    def init(self, events: list[Event]) -> None:
        """Apply the events at t0 and start the blocks in the start-up order."""
        bl = self.st.blocks
        V = self.V
        V[0] = self.t0
        # blocks whose output slots hold computed values: Python blocks declaring
        # initial_outputs, then every block once started (or, in a loop at t0, once its
        # FMU has computed its outputs in initialization mode); a connection from any other
        # block leaves its destination's own start value in place at initialization (an FMU
        # output's start attribute is no value of it before the FMU computed it)
        for b in bl:
            blk = b.block
            if not b.is_fast and getattr(blk, "initial_outputs", None) is not None:
                self.valued.add(b.idx)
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
                self.python_inputs[b.idx] = u0
        # events at t0 before starting
        self.events_sorted = sorted(events, key=lambda e: e.time)
        self.ev_pos = 0
        self.apply_events(0)

        # start-up order (module docstring, "Initialization")
        steps = init_schedule(bl, self.st.conns)
        self.init_order = [b for st in steps for b in st.blocks]
        for st in steps:
            if st.loop:
                # exit initialization mode with the settled inputs, all gathered before
                # the first exit (an FMU's outputs may change when it exits)
                for b, u in zip(st.blocks, self.settle_loop(st)):
                    self.start_block(b, u)
            else:
                for b in st.blocks:
                    self.start_block(b, self.gather_slow(b))
        for b in bl:
            if b.pending_slot >= 0:
                for j in range(b.n_out):
                    V[b.pending_slot + j] = V[b.out_slot + j]
        self.current = None

    def start_block(self, b: BlockInfo, u: list[float]) -> None:
        """Start block ``b`` at t0 with inputs ``u``; publish its outputs."""
        t0 = self.t0
        self.current = b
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
        self.valued.add(b.idx)

    def settle_loop(self, step: InitStep) -> list[list[float]]:
        """Iterate the FMUs of a loop at t0 in initialization mode until the values they
        exchange settle (Jacobi: every round gathers all inputs from the previous round's
        outputs, so the result does not depend on the order the blocks were added in);
        returns the settled inputs of each block, with which the caller starts it (exits
        its initialization mode). Raises :class:`InitializationLoopError` when the values
        do not settle within ``INIT_MAX_ROUNDS`` rounds or become non-finite."""
        t0, V = self.t0, self.V
        members = step.blocks
        for b in members:
            self.current = b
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
            us = [self.gather_slow(b) for b in members]
            cur = [V[c.dst_slot] for c in step.conns]
            bad = next((j for j, x in enumerate(cur) if not math.isfinite(x)), None)
            if bad is not None:
                c = step.conns[bad]
                raise init_loop_error(step, f"diverges ({c.src} -> {c.dst} is {cur[bad]!r} "
                                             f"after {rnd} rounds in initialization mode)", t0)
            if prev is not None and settled(prev, cur):
                return us
            if rnd == INIT_MAX_ROUNDS:
                j = max(range(len(cur)), key=lambda i: abs(cur[i] - prev[i])
                        / max(abs(cur[i]), abs(prev[i]), 1.0))
                c = step.conns[j]
                raise init_loop_error(step, f"does not settle in {INIT_MAX_ROUNDS} rounds in "
                                             f"initialization mode (last change of {c.src} -> "
                                             f"{c.dst}: {prev[j]!r} -> {cur[j]!r})", t0)
            for b, u in zip(members, us):
                self.current = b
                y = tuple(b.block.initialization_outputs(u))
                if len(y) != b.n_out:
                    raise CosimError(f"block {b.name!r}: initialization_outputs returned {len(y)} "
                                     f"values for {b.n_out} output slots", block=b.name,
                                     function="initialization_outputs", time=t0)
                for j, x in enumerate(y):
                    V[b.out_slot + j] = x
                self.valued.add(b.idx)
            prev = cur

    def gather_slow(self, b: BlockInfo) -> list[float]:
        V = self.V
        valued = self.valued
        for c in self.st.conns:
            if c.dst_b == b.idx and c.src_b in valued:
                V[c.dst_slot] = c.mapping.apply(V[c.src_slot])
        u = [V[b.in_slot + j] for j in range(b.n_in)]
        if b.idx in self.python_inputs:
            self.python_inputs[b.idx][:] = u
            return self.python_inputs[b.idx]
        return u

    # ---- events ------------------------------------------------------------------------------
    def apply_events(self, k: int) -> None:
        """Apply all events with tick <= k not applied yet."""
        evs = self.events_sorted
        while self.ev_pos < len(evs):
            ev = evs[self.ev_pos]
            kev = int(round((ev.time - self.t0) / self.h))
            if kev > k:
                break
            self.ev_pos += 1
            self.V[0] = self.t0 + kev * self.h  # the time blocks see while the event applies
            self.apply_event(ev)
            self.fired.append(FiredEvent(self.t0 + kev * self.h, ev.target, ev.value))

    def apply_event(self, ev: Event):
        bn, var = ev.target.split(".", 1)
        b = self.st.by_name[bn]
        blk = b.block
        if var in b.inputs:
            off, size = b.in_at[var]
            if size > 1:  # an array port: a sequence of size values (or one for all)
                vals = np.broadcast_to(np.asarray(ev.value, dtype=float).ravel(), (size,))
                for j, x in enumerate(vals):
                    self.V[b.in_slot + off + j] = float(x)
                    if b.idx in self.python_inputs:
                        self.python_inputs[b.idx][off + j] = float(x)
                return
            self.V[b.in_slot + off] = float(ev.value)
            if b.idx in self.python_inputs:
                self.python_inputs[b.idx][off] = float(ev.value)
            return
        if b.is_fast:
            blk.set(var, ev.value)
        else:
            setattr(blk, var, ev.value)

    def next_event_tick(self) -> int | None:
        if self.ev_pos < len(self.events_sorted):
            return int(round((self.events_sorted[self.ev_pos].time - self.t0) / self.h))
        return None


    def add_event(self, ev: Event) -> None:
        """An event added during the runs: not before the current tick."""
        kev = int(round((ev.time - self.t0) / self.h))
        k_now = self.k - (1 if self.pending_advance else 0)
        if kev < k_now:
            raise ValueError(f"event at t = {ev.time} s ({ev.target}) is in the past (the "
                             f"system is at t = {self.t0 + k_now * self.h} s)")
        self.events_sorted = sorted(self.events_sorted[self.ev_pos:] + [ev], key=lambda e: e.time)
        self.ev_pos = 0

    # ---- ticks ---------------------------------------------------------------------------------
    def bind(self, stops: list[StopCondition], n_user_stops: int) -> None:
        """Generate (or take from the cache) and bind this run's tick functions."""
        self.n_user_stops = n_user_stops
        self.tick = bind_tick(self.st, self.sched, self.V, self.Vn, self.time_cell, self.python_inputs,
                              self.view, self.t0, self.h, self.recorder, self.observers, stops,
                              n_user_stops)
        self.line_info = dict(self.tick.line_info)

    def short_step(self, k: int, t_end: float, stops) -> StopInfo | None:
        """Step 6 of tick k with every block advancing only to ``t_end`` [s] (a stop
        time off the grid), then steps 1-5 at t_end."""
        rest = t_end - (self.t0 + k * self.h)
        short_dt = {}
        for b in self.st.blocks:
            if b.is_fast:
                b.block.set_period(rest)
            else:
                short_dt[f"dt_{b.idx}"] = rest
        advance_short = self.tick.advance_with(**short_dt)
        rec = self.recorder
        self.phase = ("advance", k, rec.rows)
        advance_short(k)
        self.pending_advance = False
        if rec.room() <= 0:
            rec.make_room()
            self.monitor.rewind(rec.rows)
        # the final tick at t_end: k as a float puts t = t0 + k*h on t_end
        kf = (t_end - self.t0) / self.h
        self.phase = ("final", k + 1, rec.rows)
        ks, j, r = self.tick.final(kf, rec.rows)
        rec.rows = r
        self.monitor.scan(rec, self.fired)
        self.off_grid_end = t_end
        if ks >= 0:
            sc = stops[j]
            return StopInfo(sc.name, t_end, k + 1, sc)
        return None


    def rows_bound(self, K: int, off_grid: bool) -> int:
        """Most rows a run from tick ``self.k`` to ``K`` records: the ticks in [k, K)
        on the decimation grid, the final tick K, and the tick at an off-grid stop time
        (a stop condition ends it earlier: its tick off the grid replaces later rows)."""
        dec = self.recorder.every
        n_loop = max(0, (K - 1) // dec - (self.k - 1) // dec)
        return n_loop + 1 + (1 if off_grid else 0)

    def drive(self, K: int, stops: list[StopCondition], prog: Progress | None) -> StopInfo | None:
        """Ticks up to ``K`` (steps 1-5 of tick K last), in chunks between events."""
        rec = self.recorder
        scan_rows = rec.chunk_rows
        dec = rec.every
        tick = self.tick
        loop, final, advance = tick.loop, tick.final, tick.advance
        Vn = self.Vn[: self.st.n_main]
        if self.pending_advance:  # continue a previous run: step 6 of the last tick
            k = self.k - 1
            self.apply_events(k)
            self.phase = ("advance", k, rec.rows)
            advance(k)
            self.pending_advance = False
        self.monitor.rewind(rec.rows)
        k = self.k
        while k < K:
            # a chunk of full ticks: up to the next event, bounded so that the recorder's
            # rows cannot overflow inside it ([k, k + free*dec) holds `free` rows) and
            # that the non-finite scan sees at most scan_rows new rows
            self.apply_events(k)
            kb = K
            ne = self.next_event_tick()
            if ne is not None and ne < kb:
                kb = ne
            if rec.room() <= 0:
                rec.make_room()
                self.monitor.rewind(rec.rows)
            free = min(rec.room(), scan_rows)
            kb = min(kb, k + min(free * dec, 65536))
            self.phase = ("loop", k, rec.rows)
            ks, j, r = loop(k, kb, rec.rows)
            rec.rows = r
            if ks >= 0 and ks % dec != 0:  # the stop tick is recorded off the grid
                if rec.room() <= 0:
                    self.monitor.scan(rec, self.fired)  # before a selection's row buffer moves on
                    rec.make_room()
                    self.monitor.rewind(rec.rows)
                rec.append_row(Vn)
            self.monitor.scan(rec, self.fired)
            if ks >= 0:
                self.k = ks + 1
                self.pending_advance = True
                sc = stops[j]
                return StopInfo(sc.name, self.t0 + ks * self.h, ks, sc)
            k = kb
            self.k = k
            if prog is not None:
                prog.update(self.t0 + k * self.h)
        # final tick K: steps 1-5 only
        if k == K:
            self.apply_events(K)
            if rec.room() <= 0:
                rec.make_room()
                self.monitor.rewind(rec.rows)
            self.phase = ("final", K, rec.rows)
            ks, j, r = final(K, rec.rows)
            rec.rows = r
            self.monitor.scan(rec, self.fired)
            self.k = K + 1
            self.pending_advance = True
            if ks >= 0:
                sc = stops[j]
                return StopInfo(sc.name, self.t0 + ks * self.h, ks, sc)
        return None

    def wrap_exception(self, e: BaseException) -> CosimError:
        """Turn an exception from the generated loop into a CosimError naming the block,
        and fix the recorder's row count to the rows completed before it."""
        if isinstance(e, NonFiniteError):
            return e  # raised by the monitor's scan, rows already cut
        tb = e.__traceback__
        where = None
        while tb is not None:
            fname = tb.tb_frame.f_code.co_filename
            if fname in self.line_info:
                where = (fname, tb.tb_lineno)
            tb = tb.tb_next
        kind, k0, r0 = self.phase
        t = self.V[0]
        k_err = int(round((t - self.t0) / self.h))
        bname, phase = None, "pre"
        if where is not None:
            bidx, phase = self.line_info[where[0]].get(where[1], (-1, "pre"))
            if bidx >= 0:
                bname = self.st.blocks[bidx].name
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
        return self.monitor.before(err, k_err, self.recorder, self.fired, self.t0, self.h)
