"""The "true" degradation of the simulated cell: NREL's blast-lite LFP model.

``blast.models.Lfp_Gr_SonyMurata3Ah_Battery`` (blast-lite 1.1.0/1.1.1, NREL; Sony-Murata
3 Ah LFP|graphite cell, Naumann et al. data; see the module docstring there) gives the
relative capacity ``q`` and relative resistance ``r`` from a history of
(time [s], SOC [-], temperature [degC]). The plant FMU receives
``theta_ext = 1/(q Q0)`` [1/C] and ``R_ext = r R0`` [Ohm] (paper Sec. 2.2: theta = 1/C_bat).

Two layers:

* :class:`TrueAging`, pure Python, independent of the master: ``update(t_s, soc, T_K)``
  with the arrays of one cycle (one blast-lite update per call), ``repeat(n)`` to carry
  the state across n skipped copies of the last cycle (one-year studies).
* :class:`TrueAgingBlock`, a :class:`cosim.blocks.Block` for the master: buffers
  (t, SOC, T) in preallocated arrays and calls blast-lite once per cycle, at the end
  of each discharge (detected from SOC or from the current sign), or when
  :meth:`TrueAgingBlock.end_cycle` is called.

Why per cycle: blast-lite's stressors are per update chunk (DOD = max-min SOC, mean
SOC, mean |C-rate|, EFC per day for the break-in switch). Fixed one-hour chunks cut a
cycle into pieces with a small DOD and a biased mean SOC and over-count the break-in
(measured in the issue: 12.3-13.2 % instead of 11.3-12.2 % fade in a year; the test
``test_cycle_chunks_differ_from_hourly_chunks`` measures the same effect here).

Guards (blast-lite returns NaN otherwise; both asserted in ``tests/test_aging_truth.py``):

1. Break-in sigmoid: the asymptote ``q7`` depends on the chunk's mean SOC and DOD. When
   the state already is at or above the asymptote of a later chunk, blast-lite takes the
   log of a negative number (NaN). The guarded model then keeps the state (the
   sigmoid's slope at and beyond its asymptote is zero, no recovery). Any other
   non-finite state increment is also replaced by zero.
2. Zero-length chunks (one sample, or t[-1] == t[0]) make blast-lite divide by a zero
   duration (r becomes NaN). Samples with non-increasing time are dropped and a chunk
   without duration is skipped (nothing ages in zero time).

Break-in (decision, see :data:`BREAK_IN_DEFAULT`): blast-lite adds its break-in fade
only for chunks cycled at more than 3 equivalent full cycles (EFC) per day. The studies
keep it (``break_in=True``, the published model unchanged): they simulate continuous,
accelerated cycling like the aging test the term was fitted to (the paper's Sec. 4.2:
"accelerated aging ... by continued charge and discharge"), and every charging
protocol compared there cycles at well above 3 EFC/day, so the term is active for all
of them and not a switch between protocols. ``break_in=False`` is there for
sensitivity studies. Measured (SOC 0.6 -> 0.98, CC-CV, 1C CC discharge, 25 degC, one
year, per-cycle updates): fade 11.36 / 11.97 / 12.81 % at 0.5 / 1 / 2C charge, of which
break-in 5.3 points for all three (it saturates at its asymptote q7 within ~100 days);
without break-in 6.04 / 6.65 / 7.48 %. Full cycles (SOC 0 <-> 1): 8.3 / 11.8 / 21.3 %.

Outside blast-lite's test matrix (its ``experimental_range``: DOD 0.8-1, charge <= 1C,
discharge <= 2C, cycling at 25 and 45 degC) the model extrapolates: the break-in
asymptote grows to 5-12 % at DOD 0.2-0.5, and the cycling resistance term
(A_r_cyc * C-rate + B_r_cyc) turns negative above a mean C-rate of 1.05, so the
resistance *falls* with cycling at fast charge (2C CC-CV in the paper's window: r -1.1 %
in a year). The truth model is used as published; these are properties of it.

Units: SI at the interface (s, K, A, 1/C, Ohm); blast-lite's degC and days only inside.
Current sign: I > 0 discharge, I < 0 charge.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from ..cell import NOMINAL, Cell
from .compat import blast_lfp_class
from .cycleblock import CycleBlock

#: the studies keep blast-lite's break-in term (see the module docstring)
BREAK_IN_DEFAULT = True
_KELVIN = 273.15


@functools.lru_cache(maxsize=None)
def guarded_model_class():
    """Subclass of blast-lite's LFP model with the NaN guards and a break-in switch."""
    Lfp = blast_lfp_class()

    class GuardedLfpSonyMurata3Ah(Lfp):
        """``Lfp_Gr_SonyMurata3Ah_Battery`` with finite state updates (see cosim.aging.truth)."""

        break_in = BREAK_IN_DEFAULT

        @staticmethod
        def _update_sigmoid_state(y0, dx, y_inf, k, p):
            # Guard 1: at/above the asymptote the sigmoid's slope is zero (blast: NaN).
            if dx != 0 and y0 != 0 and not (y0 < y_inf):
                return 0.0
            with np.errstate(all="ignore"):
                dy = Lfp._update_sigmoid_state(y0, dx, y_inf, k, p)  # noqa: SLF001 - blast-lite's own update law
            return dy if np.isfinite(dy) else 0.0

        def update_states(self, stressors):
            before = {k: v[-1] for k, v in self.states.items()}
            with np.errstate(all="ignore"):
                super().update_states(stressors)
            for k, v in self.states.items():
                if not np.isfinite(v[-1]):
                    v[-1] = before[k]
            if not self.break_in:
                self.states["qLoss_BreakIn_EFC"][-1] = before["qLoss_BreakIn_EFC"]

    return GuardedLfpSonyMurata3Ah


def clean_chunk(t_s, soc, T_K):
    """(t [s], SOC, T [degC]) of a chunk: finite samples, strictly increasing time.

    SOC is clipped to [0, 1]. Samples whose time does not increase are dropped.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    s = np.asarray(soc, dtype=float).ravel()
    T = np.asarray(T_K, dtype=float).ravel()
    if not (len(t) == len(s) == len(T)):
        raise ValueError(f"t_s, soc and T_K must have the same length ({len(t)}, {len(s)}, {len(T)})")
    ok = np.isfinite(t) & np.isfinite(s) & np.isfinite(T)
    t, s, T = t[ok], s[ok], T[ok]
    if len(t) > 1:
        keep = t > np.maximum.accumulate(np.concatenate(([-np.inf], t[:-1])))
        t, s, T = t[keep], s[keep], T[keep]
    return t, np.clip(s, 0.0, 1.0), T - _KELVIN


class TrueAging:
    """blast-lite's LFP degradation model, updated chunk by chunk (one chunk = one cycle).

    Parameters
    ----------
    break_in : keep blast-lite's break-in term (default :data:`BREAK_IN_DEFAULT`).
    degradation_scalar : blast-lite's scale of all state changes (1 = as published).
    cell : nominal cell: ``theta = 1/(q * cell.capacity_C)``, ``R = r * cell.R0_ohm``.
    keep_history : record (t_s, q, r, efc) after each update in :attr:`history`.

    Time: only durations matter to blast-lite (it integrates over each chunk), so the
    chunks' time vectors may use any origin; :attr:`t_s` is the aging time accumulated
    over all updates.
    """

    def __init__(self, *, break_in: bool = BREAK_IN_DEFAULT, degradation_scalar: float = 1.0,
                 cell: Cell = NOMINAL, keep_history: bool = True):
        cls = guarded_model_class()
        self.model = cls(degradation_scalar=degradation_scalar)
        self.model.break_in = bool(break_in)
        self.cell = cell
        self.keep_history = keep_history
        self._hist: list[tuple[float, float, float, float]] = [(0.0, 1.0, 1.0, 0.0)]
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.n_updates = 0
        self.n_skipped = 0

    # --- state ---------------------------------------------------------------------
    @property
    def break_in(self) -> bool:
        return self.model.break_in

    @property
    def q(self) -> float:
        """Relative capacity (1 = new)."""
        return float(self.model.outputs["q"][-1])

    @property
    def r(self) -> float:
        """Relative series resistance (1 = new)."""
        return float(self.model.outputs["r"][-1])

    @property
    def theta(self) -> float:
        """theta = 1/(q Q0) [1/C], the plant's inverse capacity."""
        return 1.0 / (self.q * self.cell.capacity_C)

    @property
    def R(self) -> float:
        """R = r R0 [Ohm]."""
        return self.r * self.cell.R0_ohm

    @property
    def t_s(self) -> float:
        """Aging time accumulated over all updates [s]."""
        return float(self.model.stressors["t_days"][-1]) * 86400.0

    @property
    def efc(self) -> float:
        """Equivalent full cycles accumulated (blast-lite: sum |dSOC| / 2, times q)."""
        return float(self.model.stressors["efc"][-1])

    @property
    def components(self) -> dict[str, float]:
        """Capacity-loss and resistance-gain parts (calendar, cycling, break-in)."""
        return {k: float(v[-1]) for k, v in self.model.states.items()}

    @property
    def history(self) -> dict[str, np.ndarray]:
        """Arrays t_s [s], q, r, efc after each update (first row: beginning of life)."""
        h = np.array(self._hist, dtype=float)
        return {"t_s": h[:, 0], "q": h[:, 1], "r": h[:, 2], "efc": h[:, 3]}

    # --- updates ---------------------------------------------------------------------
    def update(self, t_s, soc, T_K) -> tuple[float, float]:
        """Age the cell over one chunk (one cycle): arrays of time [s], SOC, T [K].

        Returns (q, r) after the chunk. A chunk without duration is skipped.
        """
        t, s, T_C = clean_chunk(t_s, soc, T_K)
        if len(t) < 2 or not t[-1] > t[0]:
            self.n_skipped += 1
            return self.q, self.r
        t = t - t[0]
        self.model.update_battery_state(t, s, T_C)
        self._last = (t, s, T_C)
        self.n_updates += 1
        self._after_update()
        return self.q, self.r

    def repeat(self, n: int, *, rel_step: float | None = None, refresh_every: int = 1) -> tuple[float, float]:
        """Age the cell over n more copies of the last chunk (a skipped stretch of cycles).

        With the defaults this is exactly ``n`` calls of :meth:`update` with the last
        chunk's arrays: blast-lite recomputes the stressors and rates each time (the
        capacity-dependent ones, EFC and C-rate, scale with the current q).

        Faster, approximate options (accuracy measured in ``tests/test_aging_truth.py``):

        * ``rel_step=a``: one blast-lite state update advances m copies at once, m as
          large as possible with m * (chunk duration) <= a * (aging time so far), at
          least 1. The per-copy stressors (DOD, mean SOC, C-rate, EFC per day) are
          unchanged; only blast-lite's explicit state-update step grows, relative to the
          state's age (blast-lite's own ``simulate_battery_life`` steps every ~1 EFC or
          every day).
        * ``refresh_every=k``: the stressors and rates are recomputed from the arrays at
          every k-th state update only; in between the last rates are reused and the EFC
          per copy is rescaled by the current q (blast-lite's own
          ``update_battery_state_repeating`` reuses rates the same way).
        """
        if n < 0 or refresh_every < 1 or (rel_step is not None and not rel_step > 0):
            raise ValueError("need n >= 0, refresh_every >= 1, rel_step > 0 or None")
        if n == 0:
            return self.q, self.r
        if self._last is None:
            raise RuntimeError("repeat() needs a previous update() with a chunk of nonzero duration")
        t, s, T_C = self._last
        chunk_s = float(t[-1] - t[0])
        m = self.model
        done = 0
        k = 0
        while done < n:
            step = 1
            if rel_step is not None:
                step = int(min(n - done, max(1.0, rel_step * self.t_s / chunk_s)))
            if step == 1 and k % refresh_every == 0:
                m.update_battery_state(t, s, T_C)  # exactly what update() does
            else:
                if k % refresh_every == 0:
                    # refresh the rates: stressors of one copy at the current q
                    m.update_rates(m._extract_stressors(t, s, T_C))  # noqa: SLF001 - blast-lite's stressors
                self._repeat_states(step)
            done += step
            k += 1
            self.n_updates += 1
            self._after_update(record=done == n)
        return self.q, self.r

    def _repeat_states(self, n_copies: int) -> None:
        """One state update for n_copies of the last chunk, with the last rates."""
        m = self.model
        dt_days = float(m.stressors["delta_t_days"][-1])
        # delta_efc of the last chunk was scaled by q at that time: rescale to the current q
        q_prev = float(m.outputs["q"][-2]) if len(m.outputs["q"]) > 1 else 1.0
        efc_one = float(m.stressors["delta_efc"][-1]) / q_prev * self.q
        st = {"delta_t_days": dt_days * n_copies, "delta_efc": efc_one * n_copies}
        m.update_states(st)
        m.update_outputs(st)
        m.stressors["t_days"] = np.append(m.stressors["t_days"], m.stressors["t_days"][-1] + st["delta_t_days"])
        m.stressors["efc"] = np.append(m.stressors["efc"], m.stressors["efc"][-1] + st["delta_efc"])
        # keep the per-copy values as the "last chunk" stressors for the next repetition
        m.stressors["delta_t_days"] = np.append(m.stressors["delta_t_days"], dt_days)
        m.stressors["delta_efc"] = np.append(m.stressors["delta_efc"], efc_one)

    def _after_update(self, record: bool = True) -> None:
        m = self.model
        # blast-lite appends to its histories at each update and only reads the last
        # values (and, for delta_efc rescaling here, the q before the last update):
        # trim to keep each update O(1) over a year of cycles.
        for d in (m.states, m.rates, m.stressors):
            for key in d:
                d[key] = d[key][-1:]
        for key in m.outputs:
            m.outputs[key] = m.outputs[key][-2:]
        q, r = self.q, self.r
        if not (math.isfinite(q) and math.isfinite(r)):
            raise FloatingPointError(f"blast-lite returned q={q}, r={r} (guards failed)")
        if self.keep_history and record:
            self._hist.append((self.t_s, q, r, self.efc))


class TrueAgingBlock(CycleBlock):
    """Master block: the "true" aging (blast-lite), updated once per cycle.

    Inputs: ``soc`` [1], ``T`` [K], ``I`` [A] (I > 0 discharge, I < 0 charge).
    Outputs: ``theta_ext`` [1/C] = 1/(q Q0) and ``R_ext`` [Ohm] = r R0, to be connected to
    the plant FMU's inputs of the same names (with ``use_external_aging = true``).

    Cycle ends (end of each discharge) are detected as described in
    :class:`cosim.aging.cycleblock.CycleBlock` (default: from SOC, robust to
    regenerative pulses), or given by :meth:`end_cycle`; each cycle is one
    :meth:`TrueAging.update`. Outputs change only at cycle ends.

    ``truth`` may be passed in to carry the aging state across several runs (months of
    a one-year study); :meth:`repeat_last_cycle` ages over skipped copies of the last
    cycle (see :meth:`TrueAging.repeat`).
    """

    def __init__(self, name: str = "true_aging", truth: TrueAging | None = None, *,
                 cell: Cell | None = None, **kw):
        self.truth = truth if truth is not None else TrueAging(cell=cell or NOMINAL)
        super().__init__(name, cell=cell or self.truth.cell, **kw)

    def repeat_last_cycle(self, n: int, **kw) -> tuple[float, float]:
        """Age over n skipped copies of the last cycle (see :meth:`TrueAging.repeat`)."""
        q_r = self.truth.repeat(n, **kw)
        self._out = self._outputs()
        return q_r

    def _age(self, t, soc, T, I) -> None:
        self.truth.update(t, soc, T)

    def _outputs(self) -> tuple[float, float]:
        return (1.0 / (self.truth.q * self.cell.capacity_C), self.truth.r * self.cell.R0_ohm)
