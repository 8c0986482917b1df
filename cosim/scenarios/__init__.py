"""The paper's studies, one command each: ``cosim run STUDY --out DIR``.

Each study is a module of this package with ``run(out: Path, quick: bool = False) ->
dict``: it writes CSV results, PNG figures, ``summary.json`` (the returned dict) and
``report.md`` (our numbers beside the paper's) into ``out``. ``quick`` shortens the
horizon for smoke runs and tests.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable

#: study name -> module in this package
_MODULES = {
    "charge": "charge",
    "aging-fit": "aging_fit",
    "year": "year",
    "year-check": "year",
    "usage": "usage",
    "uncertainty": "uncertainty",
    "observer": "faults",
    "fault-case-1": "faults",
    "fault-case-2": "faults",
    "entropy": "faults",
    "threshold": "threshold",
    "foreign-plants": "foreign_plants",
}


def _runner(name: str) -> Callable[..., dict]:
    def run(out: Path, quick: bool = False, **options) -> dict:
        """``options``: the study's own keywords (``full_resolution`` for ``year``)."""
        module = importlib.import_module(f"{__name__}.{_MODULES[name]}")
        fn = getattr(module, "run_" + name.replace("-", "_"), None) or module.run
        return fn(Path(out), quick=quick, **options)

    run.__name__ = f"run_{name}"
    return run


def run_all(out: Path, quick: bool = False) -> dict:
    """Every study into ``out/<study>``, and one ``out/report.md`` linking their reports."""
    from .report import write_report

    out = Path(out)
    summaries, sections = {}, []
    for name in _MODULES:
        summaries[name] = STUDIES[name](out / name, quick=quick)
        sections.append((name, (out / name / "report.md").read_text().split("\n", 2)[-1]))
    write_report(out, "battery-cosim: all studies", sections)
    return summaries


STUDIES: dict[str, Callable[..., dict]] = {name: _runner(name) for name in _MODULES}
STUDIES["all"] = run_all
