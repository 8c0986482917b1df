"""A health-aware charger: plans when, how fast and how cool to charge from an aging model
it has identified, and re-plans at every plug-in from its estimates.

Why. Under a calendar-dominated truth (blast-lite's LFP cell, and most Li-ion cells in
an EV that is parked most of the day) the capacity a car loses depends far more on how
long the cell sits at high SOC, and how warm, than on the shape of the charging current.
The paper's LQ charger (Sec. 3.3) only shortens the charge. This one minimises the
predicted capacity fade and resistance rise of the whole plug-in window.

The plan (:meth:`HealthAwareCharger.plan`), at every plug-in and every ``replan_s`` until
the charge starts:

1. Candidates: a constant charging current ``I`` from ``c_rates`` (at most the power
   limit over V_max and the cell's I_charge_max) and a start time ``t_s`` on a
   ``start_step_s`` grid from now to the latest start that still ends ``margin_s`` +
   ``margin_rel`` of the charge before departure (in continuous cycling, now: the
   departure is the end of the charge); then, for the chosen current, a coolant
   set-point ``T_c`` from the ambient down to the chiller's floor in ``coolant_steps_K``
   (applied while charging only; chosen after the current, so that cooling never makes
   a charge longer: the model prices capacity and resistance, not the chiller's energy).
2. Each (I, T_c) charge is predicted by :func:`~cosim.control.charge_model.predict_charge`:
   the controller's cell model with the estimator's SOC, V_c, theta and R, through the
   same :class:`~cosim.control.limits.CurrentLimiter` as the stack (every V, I, T limit;
   its CV taper and derating lengthen the charge as the cell ages).
3. Cost of a candidate: the surrogate's predicted capacity loss plus ``w_resistance``
   times its predicted relative resistance rise over the window (plug-in to departure;
   in continuous cycling to the end of the next drive), integrated from the charger's
   own aging counters (:class:`~cosim.aging.surrogate.HealthState`): the calendar law
   over the SOC and temperature history (idle at the arrival SOC, the predicted charge,
   idle at the target), the break-in and cycle laws with the window's stressors; in
   continuous cycling per EFC of the cycle. The cheapest feasible candidate wins; if
   none reaches the target in time, the fastest, at once.

The interim SOC is the arrival SOC, held until the start: the plan has one charge per
plug-in (under the fitted calendar law the rate rises with SOC at every temperature,
``tests/test_aging_surrogate.py``, so with one departure per plug-in a charge split in
two, early to an interim SOC and the rest later, costs more than the later one alone).

Execution: the stack (:func:`~cosim.control.session.cccv_stack`: estimator, fault
observer, decision maker, Mode 2, and the CC-CV Mode 1 with its CurrentLimiter) is armed
at ``t_s`` with ``I_star = I`` and ``T_inf_nominal = T_c``; every ``replan_s`` while
charging the remaining charge is predicted again from the estimator's SOC, and the
current raised to the next level if the departure would be missed. The coolant goes
back to the ambient when Mode 1 is done.

Health adaptation: the estimated theta (capacity) and R (heat, earlier CV) change the
predicted charge; the aging counters change the marginal rates (the calendar law
decelerates with the loss accumulated, the resistance laws do not), so the balance of
capacity and resistance in the cost moves with age. Every plan is logged
(:attr:`SessionCharger.log`); ``cosim run usage`` shows them over the year.

The aging model is :mod:`cosim.aging.surrogate` (fitted by least squares to storage
and cycling tests), never the truth. Units SI; I > 0 discharges.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from cosim.aging.surrogate import (
    AgingSurrogate,
    CycleStressors,
    HealthState,
    identified,
)
from cosim.control.cellmodel import CellModel
from cosim.control.charge_model import predict_charge, relax_temperature
from cosim.control.limits import CurrentLimiter
from cosim.control.session import (
    BmsSeed,
    ChargeSession,
    SessionCharger,
    cccv_stack,
    power_limited_current,
)

__all__ = ["ChargePlan", "HealthAwareCharger"]

DAY = 86400.0
#: length of the pieces a predicted charge is cut into for the calendar law [s]
CHARGE_PIECE_S = 120.0
#: polling period after the predicted end of a charge [s]
POLL_S = 30.0


@dataclass(frozen=True)
class ChargePlan:
    """The chosen candidate (times absolute [s])."""

    t_plan_s: float
    t_start_s: float
    I_A: float
    coolant_K: float
    duration_s: float
    T_max_K: float
    dQ_cal: float
    dQ_cyc: float
    dr: float
    cost: float
    feasible: bool
    n_candidates: int


class HealthAwareCharger(SessionCharger):
    """The health-aware charger (module docstring)."""

    label = "health-aware"

    def __init__(self, model: CellModel, surrogate: AgingSurrogate | None = None, *,
                 w_resistance: float = 1.0, c_rates=(0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0),
                 coolant_steps_K=(0.0, 5.0, 10.0), start_step_s: float = 900.0, margin_s: float = 600.0,
                 margin_rel: float = 0.1, replan_s: float = 900.0, dt_s: float = 20.0, cooling: bool = True,
                 key: str = "health_aware"):
        super().__init__(model, key)
        self.sur = surrogate if surrogate is not None else identified()
        self.health = HealthState()
        self.w_r = w_resistance
        self.c_rates = tuple(c_rates)
        self.coolant_steps = tuple(coolant_steps_K) if cooling else (0.0,)
        self.start_step_s = start_step_s
        self.margin_s, self.margin_rel = margin_s, margin_rel
        self.replan_s = replan_s
        self.dt = dt_s
        self.limiter = CurrentLimiter(model, dt=dt_s)
        if not cooling:
            self.label = "health-aware (no coolant)"
        self.plan_now: ChargePlan | None = None
        self.charging = False
        self.t_end_pred = math.inf

    def make_stack(self, seed: BmsSeed, name: str = "charger"):
        return cccv_stack(self.model, seed, name)

    # --- the plan ------------------------------------------------------------------------------
    def _levels(self, s: ChargeSession) -> list[float]:
        m = self.model
        out = []
        for c in self.c_rates:
            I = power_limited_current(m, c * m.one_C, s.power_limit_W)
            if all(abs(I - x) > 1e-9 for x in out):
                out.append(I)
        return out

    def _coolants(self, s: ChargeSession, t: float) -> list[float]:
        amb = s.ambient_K(t)
        return [amb - d for d in self.coolant_steps if amb - d >= s.coolant_min_K - 1e-9]

    def _window_cycle(self, s: ChargeSession, soc0: float, pred, t_s: float, t_end: float):
        """Cycle stressors of the window: the arrival SOC, the predicted charge, the target
        until the end, and in continuous cycling the next drive back to the arrival SOC."""
        t0 = s.t_plug_s
        ts = np.concatenate([[t0, t_s], t_s + pred.t_s, [t_end]])
        socs = np.concatenate([[soc0, soc0], pred.soc, [pred.soc[-1]]])
        if s.t_depart_s is None:
            ts = np.append(ts, t_end + s.next_drive_s)
            socs = np.append(socs, soc0)
        keep = np.concatenate([[True], np.diff(ts) > 0])
        return CycleStressors.of(ts[keep], socs[keep])

    def _calendar(self, Q0: np.ndarray, soc, T, dt) -> tuple[np.ndarray, np.ndarray]:
        """(Q after, resistance rise) over pieces (soc, T, dt) from states Q0 (vector)."""
        Q = Q0.copy()
        dr = np.zeros_like(Q0)
        sur = self.sur
        for s_k, T_k, d_k in zip(soc, T, dt):
            d_k = np.maximum(np.asarray(d_k, dtype=float), 0.0)
            if not np.any(d_k > 0):
                continue
            A, m = sur.calendar_law(s_k, T_k)
            p = m + 1.0
            Q = (np.maximum(Q, 1e-6) ** p + p * A * d_k) ** (1.0 / p)
            dr = dr + sur.resistance_calendar_rate(s_k, T_k) * d_k
        return Q, dr

    def _evaluate(self, t: float, s: ChargeSession, estimates, T_cell: float, I: float, Tc: float,
                  starts: np.ndarray | None = None):
        """(best plan of this (I, T_c) over the start times or None if none is feasible,
        the predicted charge, the number of start times tried); ``starts`` [s] instead of
        the start-time grid, to price given starts."""
        soc0, v_c, theta, R = estimates
        m, h = self.model, self.health
        amb = s.ambient_K(t)
        pred = predict_charge(m, soc0=soc0, soc_target=s.soc_target, I_A=I, T0_K=T_cell, coolant_K=Tc,
                              theta=theta, R=R, v_c0=v_c, power_limit_W=s.power_limit_W, dt=self.dt,
                              limiter=self.limiter)
        D = pred.duration_s
        if s.t_depart_s is None:
            grid = np.array([t])
            feasible = s.max_charge_s is None or D <= s.max_charge_s
            t_end = t + D
        else:
            latest = s.t_depart_s - D * (1.0 + self.margin_rel) - self.margin_s
            feasible = latest >= t
            grid = np.append(np.arange(t, latest, self.start_step_s), latest) if feasible else np.array([t])
            t_end = s.t_depart_s
        starts = grid if starts is None else np.asarray(starts, dtype=float)
        if not feasible:
            return None, pred, 0
        # calendar: idle at soc0 (ambient) until t_s, the charge, idle at the target
        Q = np.full(len(starts), h.Q_cal)
        Q, dr1 = self._calendar(Q, [soc0], [amb], [starts - t])
        # the charge, in pieces of about CHARGE_PIECE_S (the rates change slowly along it);
        # its start temperature relaxes from the plug-in value towards the ambient
        T0 = np.array([relax_temperature(T_cell, amb, x - t, m) for x in starts])
        every = max(1, round(CHARGE_PIECE_S / self.dt))
        idx = np.unique(np.append(np.arange(0, len(pred.t_s), every), len(pred.t_s) - 1))
        tk, sk, Tk = pred.t_s[idx], pred.soc[idx], pred.T_K[idx] - pred.T_K[0]
        dr2 = np.zeros(len(starts))
        for s_k, dT_k, d_k in zip(0.5 * (sk[1:] + sk[:-1]), 0.5 * (Tk[1:] + Tk[:-1]), np.diff(tk)):
            Q, dr_k = self._calendar(Q, [s_k], [T0 + dT_k], [d_k])
            dr2 = dr2 + dr_k
        after = np.maximum(t_end - (starts + D), 0.0)
        T_after = pred.T_K[-1] if s.t_depart_s is None else amb
        Q, dr3 = self._calendar(Q, [pred.soc[-1]], [T_after], [after])
        dQ_cal = Q - h.Q_cal
        dr_cal = dr1 + dr2 + dr3
        # cycle laws with the window's stressors (the latest start's; they hardly depend on it)
        st = self._window_cycle(s, soc0, pred, float(starts[-1]), t_end)
        dQ_b, dQ_s, dr_cyc = self.sur.cycle_increments(h, st)
        cost = dQ_cal + dQ_b + dQ_s + self.w_r * (dr_cal + dr_cyc)
        if s.t_depart_s is None:
            cost = cost / max(st.efc, 1e-9)  # the drive starts when charged: per EFC
        k = int(np.argmin(cost))
        plan = ChargePlan(t, float(starts[k]), I, Tc, D, pred.T_max_K, float(dQ_cal[k]), dQ_b + dQ_s,
                          float(dr_cal[k] + dr_cyc), float(cost[k]), True, 0)
        return plan, pred, len(starts)

    def plan(self, t: float, s: ChargeSession, estimates, T_cell: float) -> ChargePlan:
        """The cheapest candidate from now (module docstring, steps 1-3).

        Two passes: the current and the start time with the coolant at the ambient, then
        the coolant set-point for that current (its start time again the cheapest): the
        chiller costs energy this model does not price, so it may make a charge cooler
        but never longer (a slower charge would otherwise win only by running the
        chiller longer)."""
        amb = s.ambient_K(t)
        best, fastest, n = None, None, 0
        for I in self._levels(s):
            plan, pred, k = self._evaluate(t, s, estimates, T_cell, I, amb)
            n += k
            if fastest is None or pred.duration_s < fastest[0].duration_s:
                fastest = (pred, I)
            if plan is not None and (best is None or plan.cost < best.cost - 1e-15):
                best = plan
        if best is None:  # nothing reaches the target in time: the fastest charge, now
            pred, I = fastest
            return ChargePlan(t, t, I, amb, pred.duration_s, pred.T_max_K, math.nan, math.nan, math.nan, math.nan,
                              False, n)
        for Tc in self._coolants(s, t):
            if Tc >= amb - 1e-9:
                continue
            plan, _, k = self._evaluate(t, s, estimates, T_cell, best.I_A, Tc)
            n += k
            if plan is not None and plan.cost < best.cost - 1e-15:
                best = plan
        return dataclasses.replace(best, n_candidates=n)

    # --- the session -----------------------------------------------------------------------------
    def plug_in(self, t, session, ctrl):
        self.session = session
        self.charging = False
        return self._plan_and_maybe_start(t, ctrl, session.T_cell_K)

    def _plan_and_maybe_start(self, t, ctrl, T_cell):
        s = self.session
        est = ctrl.estimates
        p = self.plan(t, s, est, T_cell)
        self.plan_now = p
        self.log.append({"t_plan_s": t, "t_plug_s": s.t_plug_s, "t_start_s": p.t_start_s, "I_A": p.I_A,
                         "coolant_K": p.coolant_K, "duration_s": p.duration_s, "T_max_K": p.T_max_K,
                         "dQ_cal": p.dQ_cal, "dQ_cyc": p.dQ_cyc, "dr": p.dr, "feasible": p.feasible,
                         "soc_hat": est[0], "theta_hat": est[2], "R_hat": est[3], "Q_cal": self.health.Q_cal,
                         "Q_cyc": self.health.Q_cyc, "r_counter": self.health.resistance_rise,
                         "ambient_K": s.ambient_K(t), "t_depart_s": s.t_depart_s})
        if p.t_start_s <= t + 1e-9:
            self._start(t, ctrl, p.I_A, p.coolant_K, p.duration_s)
            return self._next_check(t)
        # wait: plan again once, replan_s before the start, from the state then
        pre = p.t_start_s - self.replan_s
        return pre if pre > t + self.replan_s else p.t_start_s

    def _start(self, t, ctrl, I, coolant, duration_s):
        self.charging = True
        self.cooling = coolant < self.session.ambient_K(t) - 1e-9
        self.I_now = I
        self.t_end_pred = t + duration_s
        self._arm(ctrl, self.session, I, coolant)

    def _next_check(self, t: float) -> float:
        """The next wake-up while charging: every replan_s, and from the predicted end of
        the charge every POLL_S (the coolant goes back to the ambient once it is done)."""
        if t >= self.t_end_pred:
            return t + POLL_S
        return min(t + self.replan_s, self.t_end_pred + POLL_S)

    def wake(self, t, ctrl):
        s = self.session
        if s is None:
            return None
        if not self.charging:
            p = self.plan_now
            if p is not None and t >= p.t_start_s - 1.0:  # the planned start: go
                self._start(t, ctrl, p.I_A, p.coolant_K, p.duration_s)
                return self._next_check(t)
            return self._plan_and_maybe_start(t, ctrl, ctrl.observer.T_hat)
        m1 = ctrl.mode1
        if m1.done:  # charged: the coolant back to the ambient
            self.cooling = False
            ctrl.T_inf_nominal = s.ambient_K(t)
            return None
        if s.t_depart_s is None or t >= self.t_end_pred:
            return self._next_check(t)
        soc, v_c, theta, R = ctrl.estimates
        left = s.t_depart_s - t - self.margin_s / 2.0
        for I in [x for x in self._levels(s) if x >= self.I_now - 1e-9]:
            pred = predict_charge(self.model, soc0=soc, soc_target=s.soc_target, I_A=I, T0_K=ctrl.observer.T_hat,
                                  coolant_K=ctrl.T_inf_nominal, theta=theta, R=R, v_c0=v_c,
                                  power_limit_W=s.power_limit_W, dt=self.dt, limiter=self.limiter)
            if pred.duration_s <= left:
                break
        if I > self.I_now + 1e-9:  # behind the plan: faster from now on
            self.I_now = I
            m1.I_star = power_limited_current(self.model, I, s.power_limit_W)
            self.log[-1]["raised_to_A"] = I
            self.t_end_pred = t + pred.duration_s
        return self._next_check(t)

    def depart(self, t, ctrl):
        self.charging = False
        super().depart(t, ctrl)

    def end_cycle(self, t_s, I_A, T_K, soc0, copies=1.0):
        """The aging counters over a finished cycle: the BMS's own record (measured current
        and temperature, the SOC by coulomb counting from its estimate at the start)."""
        t = np.asarray(t_s, dtype=float)
        if len(t) < 2 or not t[-1] > t[0]:
            return
        I = np.asarray(I_A, dtype=float)
        theta = self.model.theta0 / max(1.0 - self.health.capacity_fade, 0.5)
        soc = soc0 - theta * np.concatenate([[0.0], np.cumsum(I[:-1] * np.diff(t))])
        keep = np.concatenate([[True], (I[1:] != 0.0) | (I[:-1] != 0.0), [True]])[: len(t)]
        keep |= np.concatenate([[False], np.floor(t[1:] / 60.0) != np.floor(t[:-1] / 60.0)])
        new = self.sur.cycle_prediction(self.health, t[keep], np.clip(soc[keep], 0.0, 1.0), np.asarray(T_K)[keep],
                                        copies=copies)
        self.health = new
