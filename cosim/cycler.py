"""The project's battery cycler: the current source of the cell-lab experiments
(:mod:`cosim.identification.experiments`) and of the year study's test bench
(:mod:`cosim.scenarios.cycling`), one :class:`Cycler` block running a list of
:class:`Phase` entries.

Phase kinds: "rest" (I = 0), "cc" (constant current until ``v_limit`` or the voltage
window's limiter binds), "cv" (hold the window's edge until |I| < ``i_cut``), "charge"
(constant current for a given charge), "square" (charge-neutral square wave), "follow"
(apply the ``I_cmd`` input, e.g. a charger's command, until the ``SOC`` input reaches
``soc_stop`` or the command is 0 after ``min_s``), "profile" (a current profile of the
time in the phase until the ``SOC`` input falls to ``soc_stop``). Canonical units
(I > 0 discharge, V, K, W, s).

The voltage window
    With ``window = (V_min, V_max)`` every current the cycler commands passes through the
    project's measured-trend limiter (:class:`cosim.control.limits.TrendBound`, one per
    side: the voltage trend and its acceleration over the last steps at the current
    applied, the ohmic jump of the last current change removed with the resistance the
    cycler measures at the start of each CC phase, extrapolated over a few steps): a CC
    phase ends when the limiter would reduce its current (the CC-CV transition), a CV
    phase *is* the limiter's bound (it holds the window's edge minus ``margin_V`` on the
    measured voltage, tapering the current - never raising it again - as the cell
    fills: with the look-ahead while
    the voltage still approaches, over the next step alone - a dead-beat CV regulator -
    once it is within SETTLED_V of the edge), and "charge", "square"
    and "follow" currents are clipped by it. Near the ends of the window the bound
    shortens each step's charge so that no measured voltage leaves [V_min - 2 mV,
    V_max + 2 mV] (the bound's derivation: :mod:`cosim.control.limits`). ``v_guard`` is a
    further safety band: a measurement outside it stops the experiment with an error.

The cycler measures the terminal voltage the way a lab cycler does: at the end of each
step it sees V_t (the plant output after its ``doStep``), and the command it then gives
holds over the next step. Charge is counted from the applied current (exact: it is held
over the step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Callable

from cosim.blocks import Block
from cosim.control.limits import LOOKAHEAD_PERIODS, TrendBound

__all__ = ["CV_MARGIN_V", "LAB_SIGMA_V", "SETTLED_V", "Cycler", "Phase"]

#: voltage resolution of a cell-lab channel [V] (~0.1 mV): the limiter's noise level
LAB_SIGMA_V = 1e-4
#: a CV phase holds the window's edge minus this [V]: 0, the edge itself, as a cell lab
#: does (the capacity is the charge between the CV ends at the limits)
CV_MARGIN_V = 0.0
#: a CV phase has reached its edge within this [V] (the 2 mV the limiter holds)
SETTLED_V = 2e-3


@dataclass
class Phase:
    """One step of a cycling schedule (canonical units; I > 0 discharge).

    kind: see the module docstring. ``current`` [A] may be a callable of the cycler's
    context (values measured so far); for "profile" a callable of the time in the phase
    [s]. ``max_s`` [s]: longest duration (a CC/CV phase that does not end in it is an
    error unless ``timeout_ok``); ``min_s``: shortest. ``settle_K``: a rest/heat phase
    ends when T changed by less than this over the last ``settle_window_s``.
    ``T_inf`` [K] (None: keep), ``f`` [W]: coolant temperature and heater power.
    ``soc_stop``: the SOC input that ends a "follow" (>=) or "profile" (<=) phase.
    """

    name: str
    kind: str
    current: float | Callable = 0.0
    v_limit: float | None = None
    i_cut: float | Callable[[dict], float] | None = None
    charge_C: float | Callable[[dict], float] | None = None
    max_s: float = math.inf
    min_s: float = 0.0
    settle_K: float | None = None
    settle_window_s: float = 300.0
    T_inf: float | None = None
    f: float = 0.0
    timeout_ok: bool = False
    half_period_s: float = 10.0
    soc_stop: float | None = None


KINDS = ("rest", "cc", "cv", "charge", "square", "follow", "profile")


class Cycler(Block):
    """A battery cycler as a feedthrough block: inputs ``V_t`` [V], ``T`` [K], ``I_cmd``
    [A] (the command a "follow" phase applies), ``SOC`` [1] (the bench's SOC measurement,
    for "follow"/"profile" phases); outputs ``I`` [A] (> 0 discharge), ``T_inf`` [K],
    ``f`` [W], ``phase`` [1] (index; -1 done, -2 failed). Unconnected inputs are 0.

    ``window``: (V_min, V_max) [V] of the limiter (module docstring; None: no limiter,
    and then no "cv" phase). ``sigma_V`` [V]: the voltage measurement's noise for the
    limiter (default a cell-lab channel's). ``min_response_V``: a current step that moves
    V_t by less than this [V] in its first step is "no response" (an error).
    """

    inputs = ("V_t", "T", "I_cmd", "SOC")
    outputs = ("I", "T_inf", "f", "phase")
    units = {"V_t": "V", "T": "K", "I_cmd": "A", "SOC": "1", "I": "A", "T_inf": "K", "f": "W",
             "phase": "1"}
    feedthrough = True

    def __init__(self, name: str, phases: list[Phase], T_inf0: float, context: dict | None = None,
                 v_guard: tuple[float, float] = (-math.inf, math.inf), min_response_V: float = 0.0,
                 window: tuple[float, float] | None = None, sigma_V: float = LAB_SIGMA_V,
                 margin_V: float = CV_MARGIN_V, lookahead: int = LOOKAHEAD_PERIODS,
                 period: float | None = None):
        super().__init__(name, period)
        for p in phases:
            if p.kind not in KINDS:
                raise ValueError(f"phase {p.name!r}: unknown kind {p.kind!r} (one of {', '.join(KINDS)})")
            if p.kind == "cv" and window is None:
                raise ValueError(f"phase {p.name!r}: a CV phase holds the edge of the voltage window: "
                                 f"give the cycler its window")
            if p.kind == "cv" and p.v_limit is not None and p.v_limit not in window:
                raise ValueError(f"phase {p.name!r}: CV at {p.v_limit} V, but the window is {window} V "
                                 f"(a CV phase holds one of its edges)")
            if p.kind in ("follow", "profile") and p.soc_stop is None:
                raise ValueError(f"phase {p.name!r}: a {p.kind} phase needs soc_stop")
        self.min_response_V = float(min_response_V)
        self.phases = phases
        self.T_inf0 = float(T_inf0)
        self.ctx = context if context is not None else {}
        self.v_guard = v_guard
        self.window = window
        self.failure: str | None = None
        if window is not None:
            lo, hi = window
            if not lo < hi:
                raise ValueError(f"window {window}: V_min must be below V_max")
            self.upper = TrendBound(hi, True, lookahead, sigma_V, margin_V)
            self.lower = TrendBound(lo, False, lookahead, sigma_V, margin_V)
        # what the plant's inputs see at initialization (before the first step): no current,
        # the coolant temperature, no heat - not 0 K
        self.initial_outputs = (0.0, self.T_inf0, 0.0, 0.0)

    # ---- phase bookkeeping --------------------------------------------------------------
    def _value(self, x):
        return x(self.ctx) if callable(x) else x

    def _enter(self, k: int, t: float, V: float, T: float):
        self.I_before = self.I
        self.k = k
        self.t_enter = t
        self.charge = 0.0
        self.V_enter = V
        self.T_hist = [(t, T)]
        if k >= len(self.phases):
            return
        p = self.phases[k]
        if p.T_inf is not None:
            self.T_inf = float(p.T_inf)
        self.f = float(p.f)
        if p.kind == "rest":
            self.I_set = 0.0
        elif p.kind == "square":
            self.amp = float(self._value(p.current))
            self.I_set = self.amp
            self.r_pending = True
        elif p.kind in ("cc", "charge"):
            self.I_set = float(self._value(p.current))
            self.r_pending = True
            self.target = None if p.charge_C is None else abs(float(self._value(p.charge_C)))
        elif p.kind == "cv":
            self.I_set = self.I_last_cc
            self.i_cut = abs(float(self._value(p.i_cut)))
        else:  # follow, profile: set every step
            self.I_set = 0.0

    def start(self, t0, u):
        self.T_inf = self.T_inf0
        self.f = 0.0
        self.I = 0.0
        self.I_set = 0.0
        self.I_last_cc = 0.0
        self.r_step = None
        self.r_pending = False
        self._first = True
        self.x_up = self.x_lo = self.x_up1 = self.x_lo1 = math.inf
        self.V_now = u[0]
        if self.window is not None:
            self.upper.reset()
            self.lower.reset()
        self._enter(0, t0, u[0], u[1])
        return (self.I, self.T_inf, self.f, 0.0 if self.phases else -1.0)

    def _fail(self, msg):
        self.failure = msg
        self.k = len(self.phases)
        self.I, self.f = 0.0, 0.0
        return (0.0, self.T_inf, 0.0, -2.0)

    def _binds(self, I: float) -> bool:
        """True if the limiter would reduce the current I [A]."""
        return (I < 0.0 and -I > self.x_up) or (I > 0.0 and I > self.x_lo)

    def _done(self, p: Phase, t: float, V: float, T: float, dt: float, u) -> bool:
        el = t - self.t_enter
        if p.kind == "follow" and u[3] >= p.soc_stop:
            return True
        if el + 1e-9 < p.min_s:
            return False
        if el >= p.max_s - 1e-9:
            if p.kind in ("cc", "cv") and not p.timeout_ok:
                raise _Timeout(p, el, V)
            return True
        if p.kind in ("rest", "square"):
            return p.settle_K is not None and self._settled(p, t)
        if p.kind == "charge":
            nxt = abs(self._limited(self.I_set)) * dt  # the charge of the coming step
            return self.charge + nxt > self.target + 1e-9 if self.target is not None else False
        if p.kind == "cc":
            charging = self.I_set < 0.0
            if p.v_limit is not None and (V >= p.v_limit if charging else V <= p.v_limit):
                return True
            return self.window is not None and el > 1e-9 and self._binds(self.I_set)
        if p.kind == "cv":
            return abs(self.I) < self.i_cut
        if p.kind == "follow":
            return u[2] == 0.0  # the command has gone idle (after min_s)
        if p.kind == "profile":
            return u[3] <= p.soc_stop
        return False

    def _settled(self, p: Phase, t: float) -> bool:
        hist = self.T_hist
        if t - hist[0][0] < p.settle_window_s:
            return False
        # T at (t - window): the latest sample at or before it
        T_then = next(T for (tt, T) in reversed(hist) if tt <= t - p.settle_window_s + 1e-9)
        return abs(hist[-1][1] - T_then) < p.settle_K

    def _limited(self, I: float, cv: bool = False) -> float:
        """I [A] clipped to the limiter's bounds of this step: over the look-ahead, or in a
        CV phase that has reached its edge (within SETTLED_V) over the next step alone."""
        up, lo = self._cv_bounds() if cv else (self.x_up, self.x_lo)
        if I < 0.0 and -I > up:
            return -up
        if I > 0.0 and I > lo:
            return lo
        return I

    def _cv_bounds(self) -> tuple[float, float]:
        """(charging, discharging) drive bounds of a CV phase [A]: the look-ahead's while
        the voltage approaches the edge, the next step's alone once it is there (the
        phase re-decides every step as the cell fills; the look-ahead, which assumes the
        current held, would taper it to the cut-off short of the edge)."""
        lo, hi = self.window
        up = self.x_up1 if hi - self.V_now <= SETTLED_V else self.x_up
        dn = self.x_lo1 if self.V_now - lo <= SETTLED_V else self.x_lo
        return up, dn

    def step(self, t, dt, u):
        V, T = float(u[0]), float(u[1])
        self.V_now = V
        if self.k >= len(self.phases):
            return (0.0, self.T_inf, 0.0, -1.0 if self.failure is None else -2.0)
        if not (math.isfinite(V) and math.isfinite(T)):
            return self._fail(f"non-finite measurement at t = {t} s: V_t = {V}, T = {T}")
        lo, hi = self.v_guard
        if not (lo <= V <= hi):
            return self._fail(f"V_t = {V:.4f} V at t = {t:.0f} s left the guard band [{lo:.3f}, "
                              f"{hi:.3f}] V in phase {self.phases[self.k].name!r}")
        # the charge of the step that just ended (none before the first step)
        if self._first:
            self._first = False
        else:
            self.charge += abs(self.I) * dt
        self.T_hist.append((t, T))
        if self.r_pending and t - self.t_enter > 1e-9 and self.I != self.I_before:
            # effective resistance over one step, from the first step of a CC (or square)
            # phase: the limiter's R, with which it removes the jump of a current change
            r = (self.V_enter - V) / (self.I - self.I_before)
            if abs(self.V_enter - V) < self.min_response_V:
                return self._fail(f"no voltage response: V_t changed by {abs(self.V_enter - V) * 1e6:.2f} uV "
                                  f"in the first {dt:g} s step of phase {self.phases[self.k].name!r} "
                                  f"(current {self.I_before:+.4g} -> {self.I:+.4g} A)")
            if r > 0 and math.isfinite(r):
                self.r_step = r
                self.ctx.setdefault("r_step", r)
            self.r_pending = False
        if self.window is not None:
            # the limiter's bounds for the next step, from this step's measurement (each
            # side once per step: it keeps the measured history)
            R = self.ctx.get("r_step", 0.0)
            self.x_up = self.upper.bound(self.I, V, R, 0.0)
            self.x_lo = self.lower.bound(self.I, V, R, 0.0)
            self.x_up1, self.x_lo1 = self.upper.x1, self.lower.x1
        try:
            while self.k < len(self.phases) and self._done(self.phases[self.k], t, V, T, dt, u):
                p = self.phases[self.k]
                self.ctx[p.name + ".end_V"] = V
                self.ctx[p.name + ".charge_C"] = self.charge
                if p.kind in ("cc", "charge"):
                    self.I_last_cc = self.I_set
                self._enter(self.k + 1, t, V, T)
        except _Timeout as e:
            return self._fail(str(e))
        if self.k >= len(self.phases):
            self.I = 0.0
            return (0.0, self.T_inf, 0.0, -1.0)
        p = self.phases[self.k]
        if p.kind == "square":
            n_half = math.floor((t - self.t_enter) / p.half_period_s + 1e-9)
            self.I_set = self.amp if n_half % 2 == 0 else -self.amp
        elif p.kind == "cv":
            # the window's edge held on the measured voltage: the limiter's bound, in the
            # direction (and at most the magnitude) of the CC phase before
            # (a CV phase's current only tapers: a rebound of the voltage after a cut is
            # relaxation, not room for more current)
            lim = self.I_last_cc
            up, dn = self._cv_bounds()
            mag = abs(self.I) if self.I * lim > 0.0 else abs(lim)
            self.I_set = -min(up, -lim, mag) if lim < 0.0 else min(dn, lim, mag)
        elif p.kind == "follow":
            self.I_set = float(u[2])
        elif p.kind == "profile":
            self.I_set = float(p.current(t - self.t_enter))
        self.I = self._limited(self.I_set, p.kind == "cv") if self.window is not None else self.I_set
        return (self.I, self.T_inf, self.f, float(self.k))


class _Timeout(Exception):
    def __init__(self, p: Phase, el: float, V: float):
        what = {"cc": f"V_t did not reach {p.v_limit} V", "cv": "|I| did not fall below the cut-off"}
        super().__init__(f"phase {p.name!r} ({p.kind}, I = {p.current if not callable(p.current) else '...'} A): "
                         f"{what.get(p.kind, 'did not end')} within {el:.0f} s (V_t = {V:.4f} V)")
