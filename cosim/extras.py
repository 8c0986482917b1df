"""The optional extras of pyproject.toml: which command needs which, and the one-line refusal.

``pip install battery-cosim`` (or ``-e .``) runs the plant, the master, the controllers,
``cosim run charge`` and the fault studies. Some commands need a heavy optional
package; without it they stop before any work with one line naming the extra, and exit
status 2 (:class:`MissingExtra`, reported by :mod:`cosim.cli`)::

    cosim run year: needs NREL's blast-lite: pip install 'battery-cosim[aging]'

The check looks the module up (:func:`importlib.util.find_spec`) without importing it,
so it costs nothing where the package is there.
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass

__all__ = ["EXTRAS", "STUDY_EXTRAS", "MissingExtra", "available", "require", "study_extras"]


@dataclass(frozen=True)
class Extra:
    """One optional extra: its pyproject name, what it brings, the modules to look for."""

    name: str
    what: str
    modules: tuple[str, ...]

    @property
    def install(self) -> str:
        return f"pip install 'battery-cosim[{self.name}]'"


#: the extras that commands need (pyproject.toml [project.optional-dependencies])
EXTRAS = {
    "aging": Extra("aging", "NREL's blast-lite", ("blast",)),
    "export": Extra("export", "pythonfmu (FMU export of Python plants)", ("pythonfmu",)),
    "pybamm": Extra("pybamm", "PyBaMM", ("pybamm",)),
    "dask": Extra("dask", "dask.distributed", ("distributed",)),
}

#: study -> extras it needs; ``quick`` leaves out the PyBaMM plant of foreign-plants
STUDY_EXTRAS = {
    "aging-fit": ("aging",),
    "year": ("aging",),
    "year-check": ("aging",),
    "uncertainty": ("aging",),
    "usage": ("aging",),
    "foreign-plants": ("export", "pybamm"),
    "aging-pybamm": ("pybamm", "aging"),
}
_QUICK_SKIPS = {"foreign-plants": ("pybamm",)}


class MissingExtra(RuntimeError):
    """An optional package a command needs is not installed (one-line message, exit 2)."""


def _found(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a blocked or half-installed package
        return False


def available(extra: str) -> bool:
    """True if every module of ``extra`` can be found (nothing is imported)."""
    return all(_found(m) for m in EXTRAS[extra].modules)


def require(extra: str) -> None:
    """Raise :class:`MissingExtra` ``needs WHAT: pip install 'battery-cosim[EXTRA]'``
    unless ``extra`` is installed."""
    e = EXTRAS[extra]
    if not available(extra):
        raise MissingExtra(f"needs {e.what}: {e.install}")


def study_extras(study: str, quick: bool = False, studies=None) -> tuple[str, ...]:
    """The extras ``cosim run STUDY`` needs (``all``: those of every study in ``studies``)."""
    names = [s for s in (studies or STUDY_EXTRAS) if s != "all"] if study == "all" else [study]
    out: list[str] = []
    for s in names:
        for x in STUDY_EXTRAS.get(s, ()):
            if quick and x in _QUICK_SKIPS.get(s, ()):
                continue
            if x not in out:
                out.append(x)
    return tuple(out)
