"""Constant-current constant-voltage charging, the baseline of Sec. 4.2.

Constant current at ``c_rate`` times 1C until the terminal voltage reaches V_max, then
constant voltage (the current tapers so that V_t stays at V_max), until the current
falls below a cut-off or the target SOC is reached; then the current is 0 for good.

The constant-voltage phase uses the one-step voltage bound of
:class:`cosim.control.limits.CurrentLimiter` (a model-based, dead-beat CV regulator with
integral action on the measured terminal voltage); the same limiter also derates the
current near T_max on the measured temperature.

Notation

==========  ===============================================  ====
symbol      meaning                                          unit
==========  ===============================================  ====
I           current, > 0 discharge, < 0 charge               A
V_t         terminal voltage                                 V
SOC_hat     state of charge (estimate, or ideal measurement) 1
C-rate      current / (capacity [Ah] / 1 h)                  1/h
==========  ===============================================  ====
"""
from __future__ import annotations

from typing import Sequence

from cosim.blocks import Block
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.control.limits import CurrentLimiter

#: phase codes of the ``phase`` output
PHASE_CC, PHASE_CV, PHASE_DONE = 0.0, 1.0, 2.0


class CCCVCharger(Block):
    """CCCV charger block.

    Inputs: ``I`` [A] applied current (the one V_t was measured with), ``V_t`` [V],
    ``T`` [K], ``SOC_hat`` [1] (from the state estimator, or the plant's SOC for an
    ideal-measurement baseline). Outputs: ``I_cmd`` [A] (< 0 charging, held over the
    next step), ``T_inf_cmd`` [K] (nominal coolant temperature), ``phase`` (0 CC, 1 CV,
    2 done).

    Parameters
    ----------
    c_rate : float
        Constant-current rate in C (0.5, 1, 2 in the studies).
    soc_target : float
        Stop when SOC_hat >= soc_target.
    cutoff_c_rate : float
        Stop in the CV phase when |I| < cutoff_c_rate * 1C (default C/20).
    theta, R : float or None
        Inverse capacity [1/C] and series resistance [Ohm] the CV regulator uses;
        default the cell's nominal values.
    """

    inputs = ("I", "V_t", "T", "SOC_hat")
    outputs = ("I_cmd", "T_inf_cmd", "phase")
    units = {"I": "A", "V_t": "V", "T": "K", "SOC_hat": "1", "I_cmd": "A", "T_inf_cmd": "K",
             "phase": "1"}
    #: every input but I acts at the same tick (I: the previous tick's command)
    feedthrough = ("V_t", "T", "SOC_hat")

    def __init__(self, name: str = "cccv", c_rate: float = 1.0, soc_target: float = 0.98,
                 cutoff_c_rate: float = 0.05, model: CellModel = DEFAULT_MODEL,
                 period: float = 1.0, T_inf_nominal: float | None = None,
                 theta: float | None = None, R: float | None = None,
                 limiter: CurrentLimiter | None = None):
        super().__init__(name, period)
        if c_rate <= 0.0:
            raise ValueError(f"c_rate must be positive, got {c_rate}")
        self.m = model
        self.c_rate = c_rate
        self.I_cc = -c_rate * model.one_C  # A, charging
        self.I_cut = cutoff_c_rate * model.one_C
        self.soc_target = soc_target
        self.T_inf_nominal = model.T_ambient if T_inf_nominal is None else T_inf_nominal
        self.theta = model.theta0 if theta is None else theta
        self.R = model.R0 if R is None else R
        self.limiter = limiter or CurrentLimiter(model, dt=1.0 if period is None else period)
        self.phase = PHASE_CC
        self.initial_outputs = (0.0, self.T_inf_nominal, PHASE_CC)

    def start(self, t0: float, u: Sequence[float]):
        self.phase = PHASE_CC
        self.limiter.reset()
        return self.initial_outputs

    def step(self, t, dt, u):
        I, V_t, T, soc = u[0], u[1], u[2], u[3]
        if self.phase == PHASE_DONE:
            return (0.0, self.T_inf_nominal, PHASE_DONE)
        if soc >= self.soc_target:
            self.phase = PHASE_DONE
            return (0.0, self.T_inf_nominal, PHASE_DONE)
        # V_c is not estimated by the baseline: the voltage bound uses V_c ~ 0 in its
        # one-step relaxation term ((1-a) V_c is < 0.1 mV per step for this cell).
        lo = self.limiter.charge_bound(I, V_t, T, soc, 0.0, self.theta, self.R)
        cmd = self.I_cc if self.I_cc > lo else lo
        if self.phase == PHASE_CC and lo > self.I_cc:
            self.phase = PHASE_CV
        hold = self.limiter.i_hold  # the bound without its trend part (noise can dip that)
        if self.phase == PHASE_CV and -(hold if hold > self.I_cc else self.I_cc) < self.I_cut:
            self.phase = PHASE_DONE
            return (0.0, self.T_inf_nominal, PHASE_DONE)
        return (cmd, self.T_inf_nominal, self.phase)
