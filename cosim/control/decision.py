"""Decision maker, Sec. 3.2: Control Mode 1 while f_hat <= f_th, Mode 2 once f_hat > f_th.

The fault mode is latched: once Mode 2 is entered the block never switches back by
itself (a detected thermal fault is not cleared by a falling estimate - the cell needs
service); :meth:`DecisionMaker.reset` re-arms it.
"""
from __future__ import annotations

from cosim.blocks import Block
from cosim.typed import Typed

MODE_CHARGE, MODE_FAULT = 1.0, 2.0


class DecisionMaker(Typed, Block):
    """Inputs: ``f_hat`` [W]. Outputs: ``mode`` (1 = fast charging, 2 = fault-tolerant).

    Parameters: ``f_th`` detection threshold [W] (Sec. 4.3: 2 W).
    Attributes after a run: ``t_switch`` [s], time of the switch (None if none).
    """

    inputs = ("f_hat",)
    outputs = ("mode",)
    units = {"f_hat": "W", "mode": "1"}
    feedthrough = True
    initial_outputs = (MODE_CHARGE,)

    def __init__(self, name: str = "decision", f_th: float = 2.0, period: float = 1.0):
        super().__init__(name, period)
        self.f_th = f_th
        self.reset()

    def reset(self):
        self.mode = MODE_CHARGE
        self.t_switch = None
        self.n_switches = 0

    def start(self, t0, u):
        self.reset()
        return (self.mode,)

    def decide(self, t: float, f_hat: float) -> float:
        """Mode for the step starting at t (latched Mode 2)."""
        if self.mode == MODE_CHARGE and f_hat > self.f_th:
            self.mode = MODE_FAULT
            self.t_switch = t
            self.n_switches += 1
        return self.mode

    def step(self, t, dt, u):
        return (self.decide(t, u[0]),)
