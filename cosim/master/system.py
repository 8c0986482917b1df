"""The :class:`System`: what a user builds (blocks, connections, events, stop conditions,
recorded signals, observers) and runs. Building checks it (:mod:`.structure`,
:mod:`.graph`, :mod:`.algorithm`); running hands it to an :class:`.execution.Execution`."""
from __future__ import annotations

import math
import time as _time
from typing import Any, Iterable, Sequence

from ..blocks import Block
from ..errors import FmuTerminate, NonFiniteError
from ..ports import PortMap
from .algorithm import Schedule, plan_schedule
from .events import Event, StopCondition, StopInfo, check_event
from .execution import Execution, check_short_step
from .nonfinite import NonFiniteMonitor
from .observers import Observer, Progress, Recorder
from .result import Result
from .structure import Structure, build_structure, check_kinds_now

__all__ = ["System"]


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
        self.check_finite = bool(check_finite)
        self._built = False
        self._started = False
        self._closed = False
        #: set by the build: the structure, the schedule of a tick, the non-finite monitor
        self._st: Structure | None = None
        self._sched: Schedule | None = None
        self._monitor: NonFiniteMonitor | None = None
        #: the runtime state, from the first run on
        self._run: Execution | None = None
        #: the names of the recorded slots (time first), known once built
        self.signal_names: list[str] = []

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
        check_kinds_now(self.blocks, src, dst, mapping)
        self._conn_specs.append((src, dst, mapping, convert_units))

    def at(self, time: float, target: str, value: Any) -> Event:
        """Schedule: at ``time`` [s] set ``target`` ("block.var") to ``value``."""
        ev = Event(float(time), target, value)
        check_event(ev, self.t0, self.h, self.blocks, self._st)
        if self._started:
            self._run.add_event(ev)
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
            observer.start(list(self.signal_names), self.t0 + self._run.k * self.h)
        return observer

    def _check_mutable(self):
        if self._built:
            raise RuntimeError("the system is built (it has run); blocks and connections are fixed")


    # ---- build ---------------------------------------------------------------------------------
    def _build(self) -> None:
        """Check everything and fix the structure and the schedule (no block runs)."""
        st = build_structure(self.blocks, self._conn_specs, self.h)
        self._st = st
        self.signal_names = st.names
        for ev in self._events:
            check_event(ev, self.t0, self.h, self.blocks, st)
        for sc in self._stops:
            self._check_stop(sc)
        self._sched = plan_schedule(st, self.method)
        self._monitor = NonFiniteMonitor(st, self._sched, self.check_finite)
        self._built = True

    def _check_stop(self, sc: StopCondition) -> None:
        if sc.func is None and sc.signal not in self._st.index:
            raise ValueError(f"stop condition {sc.name!r}: unknown signal {sc.signal!r}; known: "
                             f"{', '.join(self.signal_names[1:])}")

    def schedule(self) -> str:
        """Human-readable description of the schedule the master will run."""
        if not self._built:
            self._build()
        sched = self._sched
        lines = [f"base step {self.h} s, method {self.method}"]
        lines.append("feedthrough blocks (in order): " +
                     (", ".join(f"{b.name}[p={b.period_ticks}]" for b in sched.feedthrough_order)
                      or "none"))
        lines.append("state blocks (in order): " +
                     (", ".join(f"{b.name}[p={b.period_ticks}]" for b in sched.step6_order
                                if not b.is_feedthrough) or "none"))
        for ci in sorted(sched.lookahead):
            c = self._st.conns[ci]
            lines.append(f"Gauss-Seidel look-ahead: {c.src} -> {c.dst}")
        for c in sched.cut:
            lines.append(f"cut (one-tick delay, not a direct input): {c.src} -> {c.dst}")
        return "\n".join(lines)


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
        ex = self._run
        if ex is not None and ex.off_grid_end is not None:
            raise RuntimeError(f"the previous run ended off the time grid at t = "
                               f"{ex.off_grid_end} s; a run cannot continue from there")
        r = (float(t_end) - self.t0) / self.h
        off_grid = abs(r - round(r)) > 1e-9 * max(1.0, abs(r))
        K = int(math.floor(r)) if off_grid else int(round(r))
        if off_grid:
            check_short_step(self._st, float(t_end), self.h)
        k_now = ex.k if ex is not None else 0
        if K < k_now:
            raise ValueError(f"t_end = {t_end} s is not after the current time "
                             f"{self.t0 + (k_now - 1) * self.h} s" if self._started else
                             f"t_end = {t_end} s is before the start time {self.t0} s")
        wall0 = _time.perf_counter()
        rec = self.recorder
        stop_info = None
        error = None
        prog = None
        first = not self._started
        if first:
            st = self._st
            rec.bind(st.names, st.n_main, self.h)
            rec.kinds = st.kinds
            ex = self._run = Execution(st, self._sched, self._monitor, rec, self.observers,
                                       self.t0, self.h)
        n_fired0 = len(ex.fired)
        rec.begin(ex.rows_bound(K, off_grid))
        try:
            if first:
                self._started = True
                ex.init(self._events)
                for ob in self.observers:
                    ob.start(list(self.signal_names), self.t0)
            ex.bind(stops, len(stops))
            if progress is not False:
                prog = Progress(self.t0 + ex.k * self.h, self.t0 + K * self.h, force=bool(progress))
            stop_info = ex.drive(K, stops, prog)
            if off_grid and stop_info is None:
                stop_info = ex.short_step(K, float(t_end), stops)
        except FmuTerminate as e:
            out = ex.wrap_exception(e)  # fixes the recorded row count
            if isinstance(out, NonFiniteError):
                error = out
            else:
                t_tick = ex.V[0]
                stop_info = StopInfo(f"{e.block}.terminateSimulation", t_tick,
                                     int(round((t_tick - self.t0) / self.h)))
                finish = True
        except Exception as e:  # noqa: BLE001 - FMU errors, and Python blocks raising in the loop
            error = ex.wrap_exception(e)
        except BaseException:  # KeyboardInterrupt, SystemExit: finish the blocks first
            self.close()
            raise
        finally:
            if prog is not None:
                prog.close()
        wall = _time.perf_counter() - wall0
        t_reached = self.t0 + (ex.k - 1) * self.h if ex.k > 0 else self.t0
        if ex.off_grid_end is not None:
            t_reached = ex.off_grid_end
        if stop_info is not None:
            t_reached = stop_info.time
        if error is not None and error.time is not None:
            t_reached = error.time
        res = Result(self._take_recorder(), stop_info, ex.fired[n_fired0:], t_reached,
                     ex.k, wall, error)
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

    def close(self) -> None:
        """Finish all blocks (terminate/free FMUs). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._run is not None:  # the generated loop holds views of blocks' buffers (shared memory)
            self._run.tick = None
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
