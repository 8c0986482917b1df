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
    "aging-pybamm": "aging_pybamm",
    "pack": "pack",
}


def _runner(name: str) -> Callable[..., dict]:
    def run(out: Path, quick: bool = False, **options) -> dict:
        """``options``: the study's own keywords (``full_resolution`` for ``year``)."""
        module = importlib.import_module(f"{__name__}.{_MODULES[name]}")
        fn = getattr(module, "run_" + name.replace("-", "_"), None) or module.run
        return fn(Path(out), quick=quick, **options)

    run.__name__ = f"run_{name}"
    return run


def run_all(out: Path, quick: bool = False, progress: Callable[[str], None] | None = None) -> dict:
    """Every study into ``out/<study>``, and one ``out/report.md`` linking their reports.
    ``progress``: receives a line as each study starts and ends (which one of how many,
    how long it took, its key numbers: :mod:`.key_numbers`)."""
    import time

    from .key_numbers import key_lines
    from .report import write_report

    out = Path(out)
    say = progress or (lambda line: None)
    summaries, sections = {}, []
    t0 = time.perf_counter()
    for i, name in enumerate(_MODULES, start=1):
        tag = f"[{i}/{len(_MODULES)}] {name}"
        say(f"{tag}: running into {out / name} ...")
        t = time.perf_counter()
        summaries[name] = STUDIES[name](out / name, quick=quick)
        now = time.perf_counter()
        say(f"{tag}: done in {now - t:.1f} s ({now - t0:.0f} s so far)")
        for line in key_lines(name, summaries[name]):
            say(f"    {line}")
        sections.append((name, (out / name / "report.md").read_text().split("\n", 2)[-1]))
    write_report(out, "battery-cosim: all studies", sections)
    return summaries


STUDIES: dict[str, Callable[..., dict]] = {name: _runner(name) for name in _MODULES}
STUDIES["all"] = run_all
