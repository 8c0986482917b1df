"""The non-finite monitor (module docstring of :mod:`cosim.master`: "Non-finite
signals"): which slots a tick computes in which order, the scan of the recorded rows
after each chunk of ticks, and the error that names the block, the port and the time."""
from __future__ import annotations

import math

import numpy as np

from ..errors import CosimError, FmuTerminate, NonFiniteError
from .algorithm import Schedule
from .events import FiredEvent
from .observers import Recorder
from .structure import Conn, Structure

__all__ = ["NonFiniteMonitor"]


class NonFiniteMonitor:
    """Slots to scan for non-finite values, in the order a tick computes them: state
    block outputs (phase B order), each feedthrough block's inputs then outputs
    (topological order), the state blocks' inputs; ports a block lists in
    ``allow_nonfinite`` are left out. ``scan_r``: rows of the recorder's row buffer
    scanned so far; ``enabled`` False (``System(check_finite=False)``) scans nothing."""

    def __init__(self, st: Structure, sched: Schedule, enabled: bool):
        self.enabled = enabled
        self.scan_r = 0
        order: list[int] = []
        #: slot -> (block, port, "input"/"output", the connection feeding an input or None)
        info: dict[int, tuple[str, str, str, Conn | None]] = {}

        def allowed(b):
            a = getattr(b.block, "allow_nonfinite", ())
            return set(b.inputs) | set(b.outputs) if a is True else set(a or ())

        def add(b, ports, slot0, kind):
            ok = allowed(b)
            at = b.out_at if kind == "output" else b.in_at
            for port in ports:
                if port not in ok:
                    off, size = at[port]
                    conn = st.driven.get((b.idx, port)) if kind == "input" else None
                    for j in range(size):
                        order.append(slot0 + off + j)
                        info[slot0 + off + j] = (b.name, port, kind, conn)

        for b in sched.step6_order:  # outputs at t_k of the state blocks' previous step
            if not b.is_feedthrough:
                add(b, b.outputs, b.out_slot, "output")
        for b in sched.feedthrough_order:  # feedthrough blocks: gather inputs, then step
            add(b, b.inputs, b.in_slot, "input")
            add(b, b.outputs, b.out_slot, "output")
        for b in st.blocks:  # inputs of the state blocks, gathered last
            if not b.is_feedthrough:
                add(b, b.inputs, b.in_slot, "input")
        self.order = order
        self.info = info
        n_all = st.n_main - 1
        self.cols = None if len(order) == n_all else np.array(sorted(order), dtype=np.intp)

    def rewind(self, rows: int) -> None:
        """The recorder's row buffer now holds ``rows`` rows (it moved on): scan from there."""
        self.scan_r = min(self.scan_r, rows)

    def find(self, raw: np.ndarray, r0: int, r1: int):
        """First non-finite value in rows [r0, r1) of the row buffer ``raw``:
        (row, slot, value) or None."""
        if r1 <= r0 or not self.order:
            return None
        blk = raw[r0:r1] if self.cols is None else raw[r0:r1, self.cols]
        fin = np.isfinite(blk)
        if fin.all():
            return None
        row = r0 + int(np.flatnonzero(~fin.all(axis=1))[0])
        vals = raw[row]
        for slot in self.order:
            x = vals[slot]
            if not math.isfinite(x):
                return row, slot, float(x)
        return None  # pragma: no cover - the time column is always finite

    def error(self, raw: np.ndarray, row: int, slot: int, value: float) -> NonFiniteError:
        """The error of the non-finite ``value`` at ``raw[row, slot]``."""
        bname, port, kind, c = self.info[slot]
        t = float(raw[row, 0])
        what = "NaN" if value != value else ("+Inf" if value > 0 else "-Inf")
        text = f"block {bname!r}: {kind} {port!r} is {what} at t = {t:.9g} s"
        if kind == "input":
            if c is not None:
                text += (f" (from the connection {c.src} -> {c.dst}; {c.src} = "
                         f"{float(raw[row, c.src_slot])!r})")
            else:
                text += " (set by an event or a start value)"
        text += "; a non-finite signal stops the run"
        return NonFiniteError(text, block=bname, variable=port, kind=kind, value=value, time=t)

    def scan(self, rec: Recorder, fired: list[FiredEvent]) -> None:
        """Scan the rows recorded since the last scan; raise NonFiniteError (with the row
        count cut after the offending row) when a value is NaN/Inf."""
        r0 = self.scan_r if self.scan_r <= rec.rows else 0
        self.scan_r = rec.rows
        if not self.enabled:
            return
        hit = self.find(rec.raw, r0, rec.rows)
        if hit is not None:
            raise self.stop(rec, fired, *hit)

    def stop(self, rec: Recorder, fired: list[FiredEvent], row: int, slot: int,
             value: float) -> NonFiniteError:
        """End the record after ``row`` (the first with a non-finite value); its error."""
        err = self.error(rec.raw, row, slot, value)
        rec.rows = row + 1
        self.scan_r = row + 1
        # events fired after the offending tick belong to ticks whose rows are dropped
        keep = [f for f in fired if f.time <= err.time]
        fired[:] = keep
        return err

    def before(self, err: CosimError | FmuTerminate, k_err: int, rec: Recorder, fired: list[FiredEvent],
               t0: float, h: float):
        """A NaN/Inf in the rows not scanned yet is the root cause of a later failure:
        report it instead (a NaN at the failing tick itself is added to the message)."""
        if not self.enabled:
            return err
        r0 = self.scan_r if self.scan_r <= rec.rows else 0
        hit = self.find(rec.raw, r0, rec.rows)
        if hit is None:
            return err
        row, slot, value = hit
        t_nf = float(rec.raw[row, 0])
        k_nf = int(round((t_nf - t0) / h))
        if isinstance(err, FmuTerminate) or k_nf < k_err:
            nf = self.stop(rec, fired, row, slot, value)
            if not isinstance(err, FmuTerminate):
                when = f" to t = {err.time:.9g} s" if err.time is not None else ""
                nf.args = (f"{nf.args[0]} (the run went on{when}, where: {err})",)
                nf.__cause__ = err
            return nf
        note = self.error(rec.raw, row, slot, value)
        if isinstance(err, CosimError) and err.args:
            err.args = (f"{err.args[0]} [the tick also has a non-finite signal: {note.args[0]}]",)
        err.nonfinite = note
        return err
