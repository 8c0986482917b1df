"""Base class of the aging blocks: buffer a cycle's samples, age once per cycle.

Aging models here (blast-lite's, and Eqs. (5)-(6) as identified in cosim.aging.linear)
are cycle-level models: they are updated once per cycle from the cycle's history, not
at every tick. :class:`CycleBlock` collects (t, SOC, T, I) at each of its ticks in
preallocated arrays and calls ``_age(t, soc, T, I)`` with the samples of one cycle when
a cycle ends. A cycle ends at the end of a discharge, detected by ``detect``:

* ``"soc"`` (default): turning points of SOC with a hysteresis ``soc_hysteresis``:
  once SOC has risen by more than the hysteresis above its lowest value of the current
  discharge, the cycle ends at that minimum (its last sample, so a rest at the minimum
  belongs to the ending cycle); a new discharge starts when SOC falls by more than the
  hysteresis below its highest value. Regenerative pulses inside a dynamic discharge,
  and steps in a CV taper, move SOC far less than the hysteresis and do not end a cycle.
* ``"current"``: the first charging sample (I < -i_eps) after discharging samples
  (I > i_eps); zero-current rests in between belong to the ending cycle.
* ``"manual"``: only :meth:`CycleBlock.end_cycle`.

:meth:`CycleBlock.end_cycle` ends the cycle explicitly in any mode (e.g. at a stop
condition). A stretch of ``max_chunk_s`` without a cycle end (storage) and a full
buffer are flushed as a chunk. Consecutive chunks share their boundary sample, so
chunk durations add up to the elapsed time.

The outputs are the block's state (no feedthrough): they change at cycle ends only.
Current sign: I > 0 discharge, I < 0 charge.
"""
from __future__ import annotations

from abc import abstractmethod

from typing import Sequence

import numpy as np

from ..blocks import Block
from ..cell import NOMINAL, Cell


class CycleBlock(Block):
    """Buffers (t, SOC, T, I) and calls ``_age`` once per cycle (see the module docstring).

    Subclasses implement ``_age(t, soc, T, I)`` (arrays of one cycle) and
    ``_outputs()`` (the outputs of the current state).
    """

    inputs = ("soc", "T", "I")
    outputs = ("theta_ext", "R_ext")
    units = {"soc": "1", "T": "K", "I": "A", "theta_ext": "1/C", "R_ext": "Ohm"}
    feedthrough = False

    def __init__(self, name: str, *, period: float | None = None, detect: str = "soc",
                 soc_hysteresis: float = 0.02, i_eps: float | None = None, max_chunk_s: float = 86400.0,
                 buffer_len: int = 200_000, cell: Cell | None = None):
        super().__init__(name, period)
        if detect not in ("soc", "current", "manual"):
            raise ValueError(f"detect must be 'soc', 'current' or 'manual', not {detect!r}")
        if buffer_len < 2:
            raise ValueError("buffer_len must be at least 2")
        self.cell = cell or NOMINAL
        self.detect = detect
        self.soc_hysteresis = float(soc_hysteresis)
        self.i_eps = float(i_eps) if i_eps is not None else 1e-3 * self.cell.one_C_A
        self.max_chunk_s = float(max_chunk_s)
        self._buf = np.empty((4, buffer_len))  # rows: t, SOC, T, I
        self._n = 0
        self._i_min = 0  # "soc" mode: index of the (latest) lowest SOC while falling
        self._falling = True  # "soc" mode: SOC falling (discharge) or rising (charge)
        self._soc_max = -np.inf  # "soc" mode: highest SOC while rising
        self._discharged = False  # "current" mode: discharge seen in this cycle
        self.cycle_end_times: list[float] = []
        self._out = self._outputs()

    # --- to implement ---------------------------------------------------------------------
    @abstractmethod
    def _age(self, t: np.ndarray, soc: np.ndarray, T: np.ndarray, I: np.ndarray) -> None:
        """Age the model over one cycle's samples."""

    @abstractmethod
    def _outputs(self) -> tuple[float, ...]:
        """The block's outputs for the current aging state."""

    # --- Block interface ------------------------------------------------------------------
    def start(self, t0: float, u: Sequence[float]) -> Sequence[float]:
        self._out = self._outputs()
        return self._out

    def step(self, t: float, dt: float, u: Sequence[float]) -> Sequence[float]:
        soc, T, I = float(u[0]), float(u[1]), float(u[2])
        b = self._buf
        if self._n == b.shape[1]:  # buffer full: flush
            self._close(self._n - 1)
        n = self._n
        b[0, n], b[1, n], b[2, n], b[3, n] = t, soc, T, I
        self._n = n + 1
        if t - b[0, 0] >= self.max_chunk_s:  # long stretch without a cycle end
            self._close(n)
        elif self.detect == "soc":
            # turning points with hysteresis: falling -> track the minimum, a rise of more
            # than the hysteresis above it ends the cycle there; rising -> track the
            # maximum, a fall of more than the hysteresis below it starts a discharge
            if self._falling:
                if n == 0 or soc <= b[1, self._i_min]:
                    self._i_min = n
                elif soc - b[1, self._i_min] > self.soc_hysteresis:
                    self._close(self._i_min)
                    self._falling, self._soc_max = False, soc
            elif soc > self._soc_max:
                self._soc_max = soc
            elif self._soc_max - soc > self.soc_hysteresis:
                self._falling, self._i_min = True, self._n - 1
        elif self.detect == "current":
            if I > self.i_eps:
                self._discharged = True
            elif I < -self.i_eps and self._discharged:
                self._close(n)
                self._discharged = False
        return self._out

    # --- cycle control -------------------------------------------------------------------
    def end_cycle(self) -> Sequence[float]:
        """End the current cycle now (age over the buffered samples); returns the outputs."""
        if self._n > 0:
            self._close(self._n - 1)
        return self._out

    @property
    def buffered(self) -> int:
        """Number of samples in the open cycle's buffer."""
        return self._n

    # --- internals -----------------------------------------------------------------------
    def _close(self, k: int) -> None:
        """Chunk = samples 0..k; samples k..n-1 start the next cycle."""
        b = self._buf
        if k >= 1:
            self._age(b[0, :k + 1], b[1, :k + 1], b[2, :k + 1], b[3, :k + 1])
            self.cycle_end_times.append(float(b[0, k]))
        rest = self._n - k
        b[:, :rest] = b[:, k:self._n]
        self._n = rest
        self._i_min = 0
        self._out = self._outputs()
