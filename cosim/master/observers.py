"""Observers of a co-simulation run: the result recorder, a progress bar, CSV output.

The master keeps every signal of the system in one flat vector of doubles (slot 0 is
time). A :class:`Recorder` copies that vector once per recorded tick (one row copy, no
Python object per sample) into one array per run, preallocated from the number of
ticks the run can record; the result's signals are views of it, so the memory is the
recorded samples times the recorded signals, once, also after reading them.

:class:`Observer` is the protocol for anything else that wants to see finished steps
(called every ``every`` ticks with the time and a read-only view of the signals).
:class:`Progress` is the tqdm progress bar the master shows for runs longer than a
couple of seconds when stderr is a terminal.

CSV output follows the FMI cross-check format: a header of double-quoted names, the
first column ``time``, comma separated, one row per recorded sample.
"""
from __future__ import annotations

import sys
import time as _time
from typing import Iterable, Mapping, Sequence

import numpy as np
from numpy.lib.recfunctions import structured_to_unstructured

__all__ = ["Recorder", "Observer", "Progress", "SignalView", "write_csv", "read_csv"]


class SignalView(Mapping):
    """Read-only mapping ``name -> current value`` over the master's signal vector
    (``view["plant.SOC"]``; ``view.time``). Valid during a run; values are floats."""

    __slots__ = ("_v", "_index")

    def __init__(self, values, index: Mapping[str, int]):
        self._v = values
        self._index = index

    def __getitem__(self, name: str) -> float:
        try:
            return self._v[self._index[name]]
        except KeyError:
            raise KeyError(f"unknown signal {name!r}; known: {', '.join(self._index)}") from None

    def __iter__(self):
        return iter(self._index)

    def __len__(self):
        return len(self._index)

    @property
    def time(self) -> float:
        return self._v[0]


class Observer:
    """Base class of step observers: ``start`` once, ``step`` every ``every`` ticks
    (after the tick's outputs are known, before the state blocks advance), ``finish``
    once (also after an error)."""

    #: call ``step`` every this many ticks (of the base step)
    every: int = 1

    def start(self, names: Sequence[str], t0: float) -> None:
        """Before the first tick; ``names`` are all signal names of the system."""

    def step(self, t: float, signals: SignalView) -> None:
        """A finished tick at time t [s]."""

    def finish(self) -> None:
        """After the last tick (or an error)."""


#: a run whose record fits in this many bytes gets it preallocated whole; a longer one
#: reserves this much and grows (see :class:`Recorder`)
RESERVE_BYTES = 64 * 2**20
#: growth factor of the record beyond its reserve
GROWTH = 1.5


class Recorder:
    """Records chosen signals every ``every`` ticks into one numpy array per run.

    ``signals``: names ("plant.SOC", "ctrl.I", ...) or None for all signals; ``every``:
    decimation in ticks (1 = every base step); ``interval``: alternatively the recording
    interval in seconds (a multiple of the base step). The first tick of a run and the
    last one (end time or the tick a stop condition fired) are always recorded.
    ``chunk_rows``: rows between two scans of the master's non-finite check, and the
    size of the row buffer of a selection (below).

    Storage. The master knows before a run how many rows it can record (ticks, step,
    decimation) and calls :meth:`begin` with that bound; the record is one C-ordered
    float64 array of ``(rows, len(names))``, so that :meth:`array`, :meth:`structured`
    and a column of the result are views of it, and reading the result never copies
    it. How it gets there:

    * every signal recorded (the default: the recorded columns are the master's signal
      vector in slot order): the tick loop writes each row straight into the record
      (``raw`` *is* the record), one row copy per recorded tick and no other buffer;
    * a selection: the tick loop copies the whole signal vector into a fixed row buffer
      of ``chunk_rows`` rows (one row copy per tick, as fast as the above), and every
      full buffer moves the selected columns into the record (``np.take``, no temporary);
      its fixed size does not grow with the run;
    * a run whose bound fits in ``RESERVE_BYTES`` (64 MiB: 200k rows of 40 signals) gets
      its record allocated whole at the start (``np.empty``: the operating system
      commits the pages as rows are written, so a stop that fires early costs only the
      rows written); a longer one (a year at 1 s steps with t_end far beyond a stop
      condition) reserves ``RESERVE_BYTES`` and grows by ``GROWTH`` (1.5) when full, with
      ``ndarray.resize`` (``realloc``: glibc on Linux moves a block that large with
      ``mremap``, so growing copies no data and never holds two copies; the new tail is
      zero-filled, at most half the rows recorded so far; a platform whose ``realloc``
      copies pays one copy per growth, 3x the record in total). A memory map of a
      temporary file was the alternative: it would put study results on disk, and the
      freed file would have to outlive every view of the result;
    * at the end of the run (also on a stop or an error) :meth:`detach` trims the record
      to the rows recorded with ``ndarray.resize`` (``realloc`` shrinking in place: the
      tail is released, nothing is copied) and hands it to the result.

    The record never holds views while it can still be resized (the master's scans use
    temporaries), so the resize is safe; the tick loop holds the array object itself,
    which a resize keeps.
    """

    def __init__(self, signals: Iterable[str] | None = None, every: int = 1,
                 interval: float | None = None, chunk_rows: int = 4096):
        self.signals = None if signals is None else list(signals)
        if interval is not None and every != 1:
            raise ValueError("give either every (ticks) or interval (seconds), not both")
        if int(every) != every or every < 1:
            raise ValueError(f"Recorder every must be a positive integer number of ticks, got {every!r}")
        self.every = int(every)
        self.interval = interval
        self.chunk_rows = int(chunk_rows)
        self._names: list[str] = []
        self._cols: np.ndarray | None = None
        self._width = 0
        #: True when every signal is recorded in slot order: ``raw`` is the record
        self.direct = False
        self._data: np.ndarray | None = None  # the record (capacity rows)
        self._n = 0  # rows of the record filled (a selection: moved from ``raw``)
        self._max_rows = 0  # rows this run can record (begin)
        #: the rows the tick loop writes whole signal vectors into (the record itself,
        #: or a selection's row buffer); ``rows``: rows filled in it
        self.raw: np.ndarray | None = None
        self.rows = 0
        #: signal name -> "integer"/"boolean" (others are real); set by the master
        self.kinds: dict[str, str] = {}

    # ---- used by the master ------------------------------------------------------------
    def bind(self, all_names: Sequence[str], width: int, step: float) -> None:
        """Select columns among ``all_names`` (slot order, slot 0 = "time"); rows of the
        signal vector are ``width`` doubles."""
        index = {n: i for i, n in enumerate(all_names)}
        if self.interval is not None:
            r = self.interval / step
            if r < 1 - 1e-9 or abs(r - round(r)) > 1e-9 * max(1.0, r):
                raise ValueError(f"Recorder interval {self.interval} s is not a multiple of the "
                                 f"base step {step} s")
            self.every = int(round(r))
        if self.signals is None:
            names = [n for n in all_names if n != "time"]
        else:
            names = [n for n in self.signals if n != "time"]
            unknown = [n for n in names if n not in index]
            if unknown:
                raise KeyError(f"Recorder: unknown signal(s) {', '.join(unknown)}; known: "
                               f"{', '.join(n for n in all_names if n != 'time')}")
            if len(set(names)) != len(names):
                raise ValueError("Recorder: a signal is listed twice")
        self._names = ["time"] + names
        self._cols = np.array([index[n] for n in self._names], dtype=np.intp)
        self._width = int(width)
        self.direct = (len(self._cols) == self._width
                       and bool((self._cols == np.arange(self._width)).all()))

    def begin(self, max_rows: int) -> None:
        """A new record for a run that records at most ``max_rows`` rows (more are
        taken too, growing the record)."""
        ncols = len(self._names)
        self._max_rows = max(1, int(max_rows))
        reserve = max(self.chunk_rows, RESERVE_BYTES // (8 * ncols))
        self._data = np.empty((min(self._max_rows, reserve), ncols))
        self._n = 0
        self.rows = 0
        if self.direct:
            self.raw = self._data
        else:
            n_buf = min(self.chunk_rows, self._max_rows)
            if self.raw is None or self.raw.shape[1] != self._width or len(self.raw) < n_buf:
                self.raw = np.empty((n_buf, self._width))

    def room(self) -> int:
        """Rows the tick loop can still write into ``raw``."""
        return len(self.raw) - self.rows

    def make_room(self) -> None:
        """``raw`` is full: grow the record (every signal recorded), or move the row
        buffer into it (a selection; ``rows`` is 0 afterwards)."""
        if self.direct:
            self._grow(self.rows + 1)
        else:
            self.flush()

    def flush(self) -> None:
        """Move the rows of a selection's row buffer into the record (nothing to do when
        the tick loop writes the record itself)."""
        if self.direct or not self.rows or self._data is None:
            return
        n = self.rows
        if self._n + n > len(self._data):
            self._grow(self._n + n)
        np.take(self.raw[:n], self._cols, axis=1, out=self._data[self._n:self._n + n])
        self._n += n
        self.rows = 0

    def _grow(self, min_rows: int) -> None:
        """Grow the record to at least ``min_rows`` rows, by GROWTH, up to the run's bound."""
        target = int(len(self._data) * GROWTH) + 1
        if min_rows <= self._max_rows:
            target = min(target, self._max_rows)
        self._data.resize((max(min_rows, target), self._data.shape[1]), refcheck=False)

    def append_row(self, values) -> None:
        """Record one row from the signal vector ``values`` (slow path, e.g. final rows)."""
        if self.room() <= 0:
            self.make_room()
        self.raw[self.rows, :] = values
        self.rows += 1

    def detach(self) -> Recorder:
        """End the run: trim the record to the rows recorded and hand it over, as a
        Recorder of the same signals holding only it (for the result); this one starts
        the next run (:meth:`begin`) with a new record."""
        self.flush()
        n = self.n_samples
        data = self._data if self._data is not None else np.empty((0, len(self._names)))
        if len(data) != n:
            data.resize((n, data.shape[1]), refcheck=False)
        out = Recorder(self.signals, self.every, None, self.chunk_rows)
        out._names, out._cols, out._width = self._names, self._cols, self._width
        out.kinds = self.kinds
        out._data, out._n = data, n
        self._data, self._n = None, 0
        if self.direct:
            self.raw, self.rows = None, 0
        return out

    # ---- results -------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self._names)

    @property
    def n_samples(self) -> int:
        return self.rows if self.direct else self._n + self.rows

    def nbytes(self) -> int:
        """Bytes held for recorded samples: the record (a selection's fixed row buffer
        excluded); after the run exactly the samples."""
        return 0 if self._data is None else self._data.nbytes

    def array(self) -> np.ndarray:
        """The recorded samples as a 2-D float array (columns in ``names`` order): a
        view of the record."""
        if self._data is None:
            return np.empty((0, len(self._names)))
        self.flush()
        return self._data[: self.n_samples]

    _TYPED = {"integer": np.int64, "boolean": np.bool_}

    def structured(self) -> np.ndarray:
        """The recorded samples as a structured array with fields ``time`` and the names:
        a view of :meth:`array` (no copy: one row of the 2-D array is one record, a field
        is one strided column) when every recorded signal is real; with Integer or
        Boolean signals a typed copy."""
        a = self.array()
        kinds = [self.kinds.get(n) for n in self._names]
        if any(k in self._TYPED for k in kinds):
            # Integer/Boolean ports get their own dtype: a typed copy (the float storage
            # holds them exactly; only a system with such ports pays for the copy)
            dt = np.dtype([(n, self._TYPED.get(k, np.float64)) for n, k in zip(self._names, kinds)])
            out = np.empty(len(a), dtype=dt)
            for j, n in enumerate(self._names):
                out[n] = a[:, j]
            return out
        dt = np.dtype([(n, np.float64) for n in self._names])
        return a.view(dt).reshape(len(a))


class Progress:
    """tqdm progress bar over simulated time, shown only when stderr is a terminal and
    the run is expected to take longer than ``min_seconds`` of wall time (``force=True``
    shows it regardless of both)."""

    def __init__(self, t_start: float, t_end: float, min_seconds: float = 2.0,
                 force: bool = False, stream=None):
        self.t_start, self.t_end = t_start, t_end
        self.min_seconds = min_seconds
        self.stream = stream if stream is not None else sys.stderr
        self.force = force
        self.enabled = force or bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar = None
        self._wall0 = _time.perf_counter()
        self._shown_t = t_start

    def update(self, t: float) -> None:
        """Simulated time reached: t [s]."""
        if not self.enabled:
            return
        if self._bar is None:
            el = _time.perf_counter() - self._wall0
            done = t - self.t_start
            if done <= 0:
                return
            expected = el * (self.t_end - self.t_start) / done
            if not self.force and expected < self.min_seconds:
                return
            from tqdm import tqdm
            self._bar = tqdm(total=self.t_end - self.t_start, unit="s sim", file=self.stream,
                             leave=False, dynamic_ncols=True, initial=0.0)
        self._bar.update(t - self._shown_t)
        self._shown_t = t

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def write_csv(path, signals: np.ndarray) -> None:
    """Write a structured array (first field ``time``) as CSV in the FMI cross-check
    format: header of double-quoted names, comma separated, '%.17g' numbers."""
    names = signals.dtype.names
    if not names or names[0] != "time":
        raise ValueError("write_csv: the first field must be 'time'")
    # a view when the fields are packed doubles (a Result's signals), else one copy
    a = structured_to_unstructured(signals, dtype=np.float64) if len(signals) else np.empty((0, len(names)))
    header = ",".join(f'"{n}"' for n in names)
    with open(path, "w", newline="\n") as f:
        f.write(header + "\n")
        if len(a):
            np.savetxt(f, a, delimiter=",", fmt="%.17g")


def read_csv(path) -> np.ndarray:
    """Read a CSV in the FMI cross-check format into a structured array."""
    with open(path) as f:
        header = f.readline().strip()
    names = [n.strip().strip('"') for n in header.split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    out = np.empty(len(data), dtype=[(n, np.float64) for n in names])
    for j, n in enumerate(names):
        out[n] = data[:, j]
    return out
