"""Estimation blocks of Fig. 3: state estimator and sliding-mode fault observer."""
from cosim.estimation.ekf import StateEstimator
from cosim.estimation.fault_observer import SlidingModeFaultObserver

__all__ = ["StateEstimator", "SlidingModeFaultObserver"]
