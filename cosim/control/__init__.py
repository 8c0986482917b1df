"""Charging control blocks (Sec. 3 of Sattarzadeh et al.).

* :class:`CCCVCharger` - constant-current constant-voltage baseline (Sec. 4.2).
* :class:`LQCharger`, :class:`LQDesign`, :class:`GainTable`, :class:`LQWeights` -
  Control Mode 1, LQ optimal fast charging (Sec. 3.3, Eqs. (10)-(18)).
* :class:`FaultTolerantController` - Control Mode 2 (Algorithm 1, Appendix B).
* :class:`DecisionMaker` - mode selection (Sec. 3.2).
* :class:`ChargeController` - the whole stack of Fig. 3 as one block.
* :class:`CurrentLimiter` - V/I/T limits of a real charger.
"""
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.control.limits import CurrentLimiter
from cosim.control.cccv import CCCVCharger
from cosim.control.lq import (DEFAULT_WEIGHTS, GainSlice, GainTable, LQCharger, LQDesign,
                              LQWeights, solve_lq_backward)
from cosim.control.fault_tolerant import (DEFAULT_BETAS, PAPER_BETAS, FaultTolerantController,
                                          gain_kf1, gain_kf2, linearised_thermal)
from cosim.control.decision import DecisionMaker, MODE_CHARGE, MODE_FAULT


def __getattr__(name):
    # The stack imports cosim.estimation, which itself uses cosim.control.cellmodel:
    # loading it lazily keeps the package import acyclic (control.cellmodel <- estimation
    # <- control.stack).
    if name == "ChargeController":
        from cosim.control.stack import ChargeController
        return ChargeController
    raise AttributeError(f"module 'cosim.control' has no attribute {name!r}")


__all__ = [
    "CellModel", "DEFAULT_MODEL", "CurrentLimiter", "CCCVCharger", "DEFAULT_WEIGHTS",
    "GainSlice", "GainTable", "LQCharger", "LQDesign", "LQWeights", "solve_lq_backward",
    "DEFAULT_BETAS", "PAPER_BETAS", "FaultTolerantController", "gain_kf1", "gain_kf2",
    "linearised_thermal", "DecisionMaker", "MODE_CHARGE", "MODE_FAULT", "ChargeController",
]
