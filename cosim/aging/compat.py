"""Narrow numpy-2 compatibility shim for NREL's ``blast-lite``.

blast-lite (1.1.0, 1.1.1) calls ``np.trapz``, which numpy 2.0 deprecated and numpy 2.4
removed; the project needs numpy 2 (fmpy 0.3.32 requires numpy >= 2.1.3). numpy's
``np.trapezoid`` is the same function under its new name (identical results, bit for
bit; asserted in ``tests/test_aging_truth.py``).

The shim does **not** touch numpy itself: it replaces the module-global name ``np``
inside the blast-lite modules that call ``np.trapz`` by a proxy module that forwards
every attribute to numpy and adds ``trapz = np.trapezoid``. Nothing outside those
modules sees a change.

Installation (see also ``pyproject.toml``, extra ``aging``): blast-lite 1.1.1 declares
``numpy<2.0.0``; 1.1.0 declares plain ``numpy`` and its LFP model
(``blast/models/lfp_gr_SonyMurata3Ah_2018.py``) and base class
(``blast/models/degradation_model.py``) are byte-identical to 1.1.1's, so the extra
pins ``blast-lite==1.1.0`` and pip resolves it together with numpy 2 and fmpy.
"""
from __future__ import annotations

import importlib
import math
import types

import numpy as np
from scipy import special

#: blast-lite modules whose ``np.trapz`` calls matter for the LFP model
BLAST_MODULES = (
    "blast.models.degradation_model",  # Crate = trapz(|dSOC/dt|) in _extract_stressors
    "blast.models.lfp_gr_SonyMurata3Ah_2018",  # time averages of the rates in update_rates
)


class NumpyWithTrapz(types.ModuleType):
    """A stand-in for the numpy module: every attribute is numpy's, plus ``trapz``.

    ``trapz`` is ``np.trapezoid`` where numpy has it (numpy >= 2.0), else numpy's own
    ``np.trapz`` (numpy 1.x, where the two are the same function).
    """

    def __init__(self) -> None:
        super().__init__("numpy")
        self.__dict__["trapz"] = getattr(np, "trapezoid", None) or np.trapz

    def __getattr__(self, name: str):
        return getattr(np, name)


_PROXY = NumpyWithTrapz()


def trapz(y, x=None, dx=1.0, axis=-1):
    """The ``trapz`` that the shim gives blast-lite (``np.trapezoid``)."""
    return _PROXY.trapz(y, x=x, dx=dx, axis=axis)


def patch_blast_numpy(module_names=BLAST_MODULES) -> list[str]:
    """Give the named blast-lite modules a numpy with ``trapz``; idempotent.

    Returns the names of the modules patched. Raises ImportError if blast-lite is
    not installed (``pip install -e '.[aging]'``).
    """
    patched = []
    for name in module_names:
        mod = importlib.import_module(name)
        current = getattr(mod, "np", None)
        if current is _PROXY:
            patched.append(name)
            continue
        if current is not np:
            raise RuntimeError(f"{name}.np is {current!r}, not numpy: blast-lite changed, check the shim")
        mod.np = _PROXY
        patched.append(name)
    return patched


class _StdNormal:
    """``scipy.stats.norm.pdf`` / ``.cdf`` for loc=0, scale=1 without scipy.stats' overhead.

    Same formulas as scipy's (``exp(-x**2/2)/sqrt(2 pi)`` and ``scipy.special.ndtr``),
    hence the same values bit for bit (asserted in the tests); about 0.3 ms faster per
    call, and blast-lite's LFP model makes four calls per update.
    """

    _C = math.sqrt(2 * math.pi)

    @staticmethod
    def pdf(x):
        x = np.asarray(x, dtype=float)
        return np.exp(-x**2 / 2.0) / _StdNormal._C

    @staticmethod
    def cdf(x):
        return special.ndtr(np.asarray(x, dtype=float))


#: stand-in for ``scipy.stats`` inside blast-lite's LFP module (it only uses ``stats.norm``)
FAST_STATS = types.SimpleNamespace(norm=_StdNormal())


def patch_blast_stats() -> None:
    """Give blast-lite's LFP module the fast standard normal (same values); idempotent."""
    mod = importlib.import_module("blast.models.lfp_gr_SonyMurata3Ah_2018")
    if mod.stats is FAST_STATS:
        return
    if getattr(mod.stats, "__name__", "") != "scipy.stats":
        raise RuntimeError(f"blast LFP module's stats is {mod.stats!r}: blast-lite changed, check the shim")
    mod.stats = FAST_STATS


def _no_rainflow_count(series) -> list:
    """Stand-in for blast-lite's ``count_cycles`` in ``_extract_stressors``: no cycles.

    ``_extract_stressors`` returns a rainflow count as the stressor ``"cycles"``, which
    no blast-lite model reads (``update_battery_state`` stores only the stressors its
    model declares, and none declares ``"cycles"``; its rates use DOD, mean SOC, C-rate,
    EFC, T, Ua). The count is a pure-Python loop over the SOC reversals, ~40 % of an
    update on a 1 s cycle of the year study; the states are the same bit for bit without
    it (asserted in ``tests/test_aging_truth.py``).
    """
    return []


def patch_blast_rainflow() -> None:
    """Skip blast-lite's unused rainflow count (see :func:`_no_rainflow_count`); idempotent."""
    mod = importlib.import_module("blast.models.degradation_model")
    if mod.count_cycles is _no_rainflow_count:
        return
    if getattr(mod.count_cycles, "__module__", "") != "blast.utils.rainflow":
        raise RuntimeError(f"blast's count_cycles is {mod.count_cycles!r}: blast-lite changed, check the shim")
    mod.count_cycles = _no_rainflow_count


def blast_lfp_class():
    """blast-lite's ``Lfp_Gr_SonyMurata3Ah_Battery`` class, with the shims applied."""
    patch_blast_numpy()
    patch_blast_stats()
    patch_blast_rainflow()
    from blast.models.lfp_gr_SonyMurata3Ah_2018 import Lfp_Gr_SonyMurata3Ah_Battery

    return Lfp_Gr_SonyMurata3Ah_Battery


def blast_available() -> bool:
    """True if blast-lite can be imported (without importing it twice)."""
    try:
        importlib.import_module("blast.models.lfp_gr_SonyMurata3Ah_2018")
    except ImportError:
        return False
    return True
