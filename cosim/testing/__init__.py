"""Test a charger with pytest against plant FMUs (the plant and cell are pytest options).

* the pytest plugin (:mod:`cosim.testing.plugin`, loaded when the package is installed):
  ``--cosim-plants DIR``, ``--cosim-cell FILE``, the fixtures ``cosim_plant`` and
  ``cosim_battery_fmu``;
* the bounds as assertion functions (:mod:`cosim.testing.assertions`):
  :func:`assert_voltage_within`, :func:`assert_temperature_below`,
  :func:`assert_soc_reached`, :func:`assert_fault_detected`, :func:`assert_no_chatter`;
* the plant under test and its closed loop (:mod:`cosim.testing.harness`):
  :class:`PlantUnderTest`, :class:`LoopResult`, :class:`Fault`, :class:`Noise`.

The names load on first use (``from cosim.testing import assert_voltage_within``): the
plugin imports this package at every pytest start, and must not pull numpy or the master
in for test sessions that do not use it.
"""
from __future__ import annotations

import importlib

_NAMES = {
    "cosim.testing.assertions": (
        "CHARGED", "DETECT_WITHIN_S", "Figures", "Limits", "MAX_REVERSALS", "REVERSAL_RESOLUTION_C",
        "SOC_TOLERANCE", "V_MARGIN_MV", "assert_fault_detected", "assert_no_chatter", "assert_soc_reached",
        "assert_temperature_below", "assert_voltage_within", "holds", "reversal_indices"),
    "cosim.testing.harness": ("Fault", "LoopResult", "Noise", "PlantUnderTest", "RunFailed", "project_plant"),
    "cosim.testing.cells": ("CellFile", "CellFiles", "identification_key"),
}
_WHERE = {name: module for module, names in _NAMES.items() for name in names}
__all__ = sorted(_WHERE)  # noqa: PLE0605 - the names above, one list


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim.testing' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
