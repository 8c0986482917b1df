"""The outcome of a run: :class:`Result` (the recorded signals as views, the stop, the
events fired, the error)."""
from __future__ import annotations

import math

import numpy as np

from .events import FiredEvent, StopInfo
from .observers import Recorder, write_csv

__all__ = ["Result"]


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


