"""Chargers over a usage schedule: a charge-controller stack and what it does at a plug-in.

A charger under test (:class:`SessionCharger`) is a :class:`~cosim.control.ChargeController`
stack (standard ports: ``I``, ``V_t``, ``T`` in; ``I_cmd``, ``T_inf_cmd`` out; its
estimator, fault observer, decision maker and Mode 2 unchanged) plus the session logic a
real charger has: when the car is plugged in it learns the departure time, the SOC
wanted then, the charger's power limit, the chiller's floor and the ambient forecast
(:class:`ChargeSession`), and arms its Mode 1 at once, later, or by a plan. The bench
(:mod:`cosim.scenarios.bench`) calls ``plug_in``, ``wake`` (at the times the charger
asked for), ``set_ambient`` and ``depart`` between its runs; any plant and aging truth
can be driven that way.

Mode 1 of every stack here is the LQ charger of Sec. 3.3 (:class:`~cosim.control.LQCharger`,
which the C kernel runs): for the CC-CV baselines with weights designed for the cell's
largest charging current and no aging terms (K2 = 0), so that its feedback saturates at
the constant current ``I_star`` the session sets (CC), its limiter tapers it at V_max
(CV) and it stops at the target SOC or the C/20 cut-off: constant current, constant
voltage. Measured against :class:`~cosim.control.CCCVCharger` on the plant FMU (0.5C to
3C, SOC 0.6 -> 0.98): the same 0.65 -> 0.9 times to the second
(``tests/test_usage.py``). For the paper's LQ the identified aging coefficients and the
default 1.45C design.

Between runs the stack's components are read and changed through its properties only
(``ctrl.mode1``, ``ctrl.decision``): that brings the C kernel's state back first.
Units SI; I > 0 discharges.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from cosim.cell import AgingCoefficients
from cosim.control.cellmodel import CellModel
from cosim.control.charge_model import predict_charge
from cosim.control.decision import MODE_CHARGE
from cosim.control.lq import GainTable, LQDesign, LQWeights

__all__ = [
    "BmsSeed",
    "ChargeSession",
    "ImmediateCharger",
    "ScheduledCharger",
    "SessionCharger",
    "arm",
    "cccv_stack",
    "disarm",
    "lq_stack",
]


@dataclass(frozen=True)
class ChargeSession:
    """What a charger learns when the car is plugged in (times absolute, s)."""

    t_plug_s: float
    t_depart_s: float | None  # None: departure as soon as charged (continuous cycling)
    soc_target: float
    power_limit_W: float
    coolant_min_K: float  # lowest coolant it may command while charging (= ambient: no chiller)
    ambient_K: Callable[[float], float]  # ambient forecast [K] at absolute time t [s]
    T_cell_K: float  # measured cell temperature at plug-in
    dod: float = 0.5  # depth of the drives (design input of the LQ charger)
    max_charge_s: float | None = None  # continuous: the longest charge the user accepts
    next_drive_s: float = 0.0  # continuous: expected length of the drive that follows [s]


@dataclass(frozen=True)
class BmsSeed:
    """The BMS memory a new stack starts from: SOC, V_c [V], theta [1/C], R [Ohm]."""

    soc: float
    v_c: float
    theta: float
    R: float
    sigma_soc: float = 0.02  # remembered SOC: good to 2 %
    sigma_theta_rel: float = 0.05

    def estimator_kwargs(self) -> dict:
        return {"soc0": self.soc, "v_c0": self.v_c, "theta0": self.theta, "R0": self.R,
                    "sigma_soc0": self.sigma_soc, "sigma_theta0_rel": self.sigma_theta_rel}


_TABLES: dict = {}


def _model_key(model: CellModel) -> tuple:
    """What a gain table depends on (tables take ~1 s to build: one per cell per process)."""
    c = model.cell
    return (c.name, c.capacity_C, c.R0_ohm, c.tau_RC_s, c.C1_F, c.T_ambient_K, c.I_charge_max_A, c.V_max_V)


def _cc_table(model: CellModel) -> GainTable:
    key = ("cc", _model_key(model))
    if key not in _TABLES:
        # weights for the largest charging current, no aging terms: the LQ current
        # saturates at the session's I_star outside the last 0.1 % of SOC (lq.py)
        w = LQWeights.for_model(model, I_design_c_rate=model.I_charge_max / model.one_C)
        _TABLES[key] = (model, GainTable(LQDesign(model, AgingCoefficients(), w)))
    return _TABLES[key][1]


def _lq_table(model: CellModel) -> GainTable:
    from cosim.aging.coefficients import IDENTIFIED

    key = ("lq", _model_key(model))
    if key not in _TABLES:
        _TABLES[key] = (model, GainTable(LQDesign(model, IDENTIFIED)))
    return _TABLES[key][1]


def cccv_stack(model: CellModel, seed: BmsSeed, name: str = "charger"):
    """The stack with the CC-CV Mode 1 (module docstring); armed by :func:`arm`."""
    from cosim.control.stack import ChargeController

    # soc_r = 0: Mode 1 is done at its first tick (idle until armed; a start resets it)
    return ChargeController(name, model=model, mode1="lq", table=_cc_table(model), soc_r=0.0,
                            estimator=seed.estimator_kwargs(), lq={"theta_reslice": 1e9, "soc_tol": 0.0})


def lq_stack(model: CellModel, seed: BmsSeed, name: str = "charger"):
    """The stack with the paper's LQ Mode 1 (identified aging coefficients, 1.45C design;
    the gain slice taken at the estimated theta when armed)."""
    from cosim.aging.coefficients import IDENTIFIED
    from cosim.control.stack import ChargeController

    return ChargeController(name, model=model, mode1="lq", table=_lq_table(model), aging=IDENTIFIED, soc_r=0.0,
                            estimator=seed.estimator_kwargs(), lq={"theta_reslice": 1e9})


def arm(ctrl, *, soc_target: float, dod: float, I_A: float, coolant_K: float) -> bool:
    """Start a charge: Mode 1 to ``soc_target`` at most ``I_A`` [A], coolant ``coolant_K``.

    Returns False if the decision maker had latched Mode 2 since the last charge (a
    false alarm without a fault: counted by the caller; the latch is cleared, as a
    service visit would)."""
    dec = ctrl.decision
    clear = dec.mode != MODE_CHARGE
    if clear:
        dec.reset()
        ctrl.mode2.reset()
    m1 = ctrl.mode1
    m1.set_target(soc_target, dod)
    m1.I_star = I_A
    ctrl.T_inf_nominal = coolant_K
    return not clear


def disarm(ctrl, coolant_K: float) -> None:
    """End a charge (Mode 1 idle) and give the coolant back to the ambient."""
    ctrl.mode1.done = True
    ctrl.T_inf_nominal = coolant_K


def power_limited_current(model: CellModel, I_A: float, power_limit_W: float) -> float:
    """The largest constant charging current [A] within ``power_limit_W`` up to V_max."""
    return min(I_A, power_limit_W / model.V_max, model.I_charge_max)


class SessionCharger:
    """A charger under test over a usage schedule (module docstring).

    Subclasses implement :meth:`make_stack` and :meth:`plug_in`; ``wake`` is called at
    each time a previous call returned (None: no further call this session).
    """

    #: human name (legends, tables)
    label = "charger"

    def __init__(self, model: CellModel, key: str):
        self.model = model
        self.key = key
        self.session: ChargeSession | None = None
        self.log: list[dict] = []
        self.false_alarms = 0
        self.cooling = False

    def make_stack(self, seed: BmsSeed, name: str = "charger"):
        raise NotImplementedError

    def plug_in(self, t: float, session: ChargeSession, ctrl) -> float | None:
        raise NotImplementedError

    def wake(self, t: float, ctrl) -> float | None:
        return None

    def depart(self, t: float, ctrl) -> None:
        self.cooling = False
        amb = self.session.ambient_K(t) if self.session is not None else ctrl.T_inf_nominal
        disarm(ctrl, amb)
        self.session = None

    def set_ambient(self, t: float, T_K: float, ctrl) -> None:
        """The ambient changed to ``T_K``: the coolant follows unless this charger cools."""
        if not self.cooling:
            ctrl.T_inf_nominal = T_K

    def end_cycle(self, t_s, I_A, T_K, soc0: float, copies: float = 1.0) -> None:
        """A cycle has ended (measured current and temperature samples, the SOC estimate
        at its start); ``copies`` > 1 in a study with representative cycles."""

    def _arm(self, ctrl, session: ChargeSession, I_A: float, coolant_K: float) -> None:
        ok = arm(ctrl, soc_target=session.soc_target, dod=session.dod,
                 I_A=power_limited_current(self.model, I_A, session.power_limit_W), coolant_K=coolant_K)
        self.false_alarms += 0 if ok else 1


class ImmediateCharger(SessionCharger):
    """Charges at once at plug-in: CC-CV at ``c_rate`` or the paper's LQ (``lq=True``)."""

    def __init__(self, model: CellModel, c_rate: float | None = None, *, lq: bool = False):
        if lq == (c_rate is not None):
            raise ValueError("give either c_rate (CC-CV) or lq=True")
        super().__init__(model, "optimal" if lq else f"cccv_{c_rate:g}C")
        self.lq = lq
        self.c_rate = c_rate
        self.label = "LQ optimal" if lq else f"CC-CV {c_rate:g}C"

    def make_stack(self, seed: BmsSeed, name: str = "charger"):
        return (lq_stack if self.lq else cccv_stack)(self.model, seed, name)

    def plug_in(self, t, session, ctrl):
        self.session = session
        I = ctrl.mode1.table.design.w.design_current if self.lq else self.c_rate * self.model.one_C
        self._arm(ctrl, session, I, session.ambient_K(t))
        self.log.append({"t_plug_s": t, "t_start_s": t, "I_A": I})


class ScheduledCharger(SessionCharger):
    """CC-CV at ``c_rate``, started so that it ends ``margin_s`` + ``margin_rel`` of the
    predicted charge before the departure (a "ready by" timer). The charge is predicted
    with the charger's model (:func:`~cosim.control.charge_model.predict_charge`) from
    the estimator's SOC, theta and R at plug-in; it re-checks at its start time."""

    def __init__(self, model: CellModel, c_rate: float = 1.0, margin_s: float = 900.0, margin_rel: float = 0.1):
        super().__init__(model, f"cccv_{c_rate:g}C_departure")
        self.c_rate = c_rate
        self.margin_s, self.margin_rel = margin_s, margin_rel
        self.label = f"CC-CV {c_rate:g}C at departure"
        self._start = None

    def make_stack(self, seed: BmsSeed, name: str = "charger"):
        return cccv_stack(self.model, seed, name)

    def _latest_start(self, t, ctrl, T_cell) -> tuple[float, float]:
        s = self.session
        soc, v_c, theta, R = ctrl.estimates
        I = power_limited_current(self.model, self.c_rate * self.model.one_C, s.power_limit_W)
        pred = predict_charge(self.model, soc0=soc, soc_target=s.soc_target, I_A=I, T0_K=T_cell,
                              coolant_K=s.ambient_K(t), theta=theta, R=R, v_c0=v_c,
                              power_limit_W=s.power_limit_W)
        D = pred.duration_s
        return s.t_depart_s - D * (1.0 + self.margin_rel) - self.margin_s, D

    def plug_in(self, t, session, ctrl):
        self.session = session
        if session.t_depart_s is None:  # departure when charged: at once
            self._arm(ctrl, session, self.c_rate * self.model.one_C, session.ambient_K(t))
            self.log.append({"t_plug_s": t, "t_start_s": t})
            return None
        start, D = self._latest_start(t, ctrl, session.T_cell_K)
        self.log.append({"t_plug_s": t, "t_start_s": max(t, start), "predicted_s": D})
        if start <= t:
            self._arm(ctrl, session, self.c_rate * self.model.one_C, session.ambient_K(t))
            return None
        self._start = start
        return start

    def wake(self, t, ctrl):
        s = self.session
        self._arm(ctrl, s, self.c_rate * self.model.one_C, s.ambient_K(t))
