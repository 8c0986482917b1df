"""``cosim run STUDY`` and ``cosim simulate SCENARIO``: the paper's studies and one
closed-loop run from a scenario file."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import build
from ..extras import EXTRAS, STUDY_EXTRAS, MissingExtra, require, study_extras
from .common import UsageError, output_folder

__all__ = ["STUDY_HELP", "configure"]

#: one line per study for ``cosim run --help`` (the keys are cosim.scenarios.STUDIES)
STUDY_HELP = {
    "charge": "one charge 0.6 -> 0.98: LQ vs CC-CV 0.5/1/2C",
    "aging-fit": "least-squares identification of Eqs. (5)-(6) from blast-lite",
    "year": "Figs. 5 and 7: one year of continuous cycling: CC-CV 0.25-3C, LQ, health-aware",
    "year-check": "representative cycles vs every cycle co-simulated over one month",
    "usage": "a year of daily driving at 25 C and 35 C: CC-CV, scheduled CC-CV, LQ, health-aware",
    "uncertainty": "Fig. 6: month-six optimal current with R1*C1 and theta errors",
    "observer": "Fig. 8: state and fault estimates from wrong initial values",
    "fault-case-1": "Fig. 9: a 5 W fault at t = 10 min",
    "fault-case-2": "Fig. 10: a 3 W fault at t = 10 min",
    "entropy": "Fig. 11: keep charging / zero current / discharge after detection",
    "threshold": "f_th from 200 Monte-Carlo no-fault charges; detection delays",
    "foreign-plants": "identify five foreign plant FMUs, then charges, a 5 W fault, false alarms",
    "aging-pybamm": "every charger 100 fast-charge cycles on a PyBaMM cell with SEI and plating",
    "pack": "1p12s and 4p24s packs: pack CC-CV with balancing, 5 W faults located per cell",
    "all": "every study above into OUT/<study>, and one OUT/report.md",
}


def _needs(study: str) -> str:
    """`` [needs aging]`` for ``cosim run --help`` (cosim.extras.STUDY_EXTRAS)."""
    if study == "all":
        names = study_extras("all", studies=STUDY_HELP)
        return f" [needs {', '.join(names)}]" if names else ""
    names = STUDY_EXTRAS.get(study, ())
    if not names:
        return ""
    note = " (pybamm not with --quick)" if study == "foreign-plants" else ""
    return f" [needs {', '.join(names)}{note}]"



def _use_cell(args, command: str) -> bool:
    """``--cell PATH``: the controller's cell model for this command (and its workers)."""
    if not getattr(args, "cell", None):
        return True
    from ..control.cellmodel import use_cell

    cell = Path(args.cell)
    if not cell.is_file():
        why = "is a folder, not a cell file" if cell.is_dir() else "no cell file there"
        print(f"cosim {command}: --cell {cell}: {why}", file=sys.stderr)
        return False
    try:
        use_cell(args.cell)
    except (OSError, ValueError) as exc:
        msg = str(exc)
        print(f"cosim {command}: " + (msg if str(cell) in msg else f"--cell {cell}: {msg}"),
              file=sys.stderr)
        return False
    return True


def _cmd_run(args) -> int:
    if not _use_cell(args, "run"):
        return 2
    from ..scenarios import STUDIES

    if args.study not in STUDIES:
        raise UsageError(f"unknown study {args.study!r}; choose from: {', '.join(STUDIES)}")
    try:
        for extra in study_extras(args.study, quick=args.quick, studies=STUDIES):
            require(extra)
    except MissingExtra as exc:  # one line naming the study and the extra, before any work
        print(f"cosim run {args.study}: {exc}", file=sys.stderr)
        return 2
    options = {}
    if args.full_resolution:
        if args.study != "year":
            raise UsageError(f"--full-resolution is an option of the year study, not of {args.study!r}")
        options["full_resolution"] = True
    out = output_folder(args.out or Path("out") / args.study)
    build.ensure_fmus()
    import time

    from ..scenarios import run_all
    from ..scenarios.key_numbers import key_lines

    t0 = time.perf_counter()
    if args.study == "all":
        run_all(out, quick=args.quick, progress=lambda line: print(line, flush=True))
        print(f"all: results in {out} ({time.perf_counter() - t0:.0f} s); report {out / 'report.md'}")
        return 0
    print(f"{args.study}: running into {out} ...", flush=True)
    summary = STUDIES[args.study](out, quick=args.quick, **options)
    print(f"{args.study}: results in {out} ({time.perf_counter() - t0:.1f} s); key numbers "
          f"(all in summary.json, the paper's beside them in report.md):")
    for line in key_lines(args.study, summary):
        print(f"  {line}")
    return 0


def _cmd_simulate(args) -> int:
    """One closed-loop run from a scenario file (cosim/config.py): 0 ran (to the end or a stop
    condition), 1 the simulation failed (partial results written), 2 invalid file."""
    if not _use_cell(args, "simulate"):
        return 2
    from ..config import ConfigError
    from ..scenario_file import load_scenario, run_scenario

    try:
        scn = load_scenario(args.scenario)
        if args.isolate:
            scn.data["plant"]["isolate"] = True
        out = output_folder(args.out or Path("out") / scn.name)
        summary = run_scenario(scn, out)
    except ConfigError as exc:
        print(f"cosim simulate: {exc}", file=sys.stderr)
        return 2
    print(f"{scn.name}: {summary['status']}"
          + (f" ({summary['stop']})" if summary.get("stop") else "")
          + f", t = {summary.get('t_end_s', 0):g} s, {summary.get('samples', 0)} samples; results in {out}")
    if summary["status"] == "error":
        print(f"cosim simulate: {summary['error']['message']}", file=sys.stderr)
        return 1
    return 0



def configure(sub: argparse._SubParsersAction) -> None:
    """Add ``run`` and ``simulate`` to the ``cosim`` sub-commands ``sub``."""
    from ..scenarios import STUDIES

    studies = "\n".join(f"  {name:<16}{STUDY_HELP.get(name, '')}{_needs(name)}" for name in STUDIES)
    extras = "\n".join(f"  {e.name:<16}{e.what}: {e.install}" for e in EXTRAS.values()
                       if any(e.name in x for x in STUDY_EXTRAS.values()))
    p = sub.add_parser("run", help="run a study of the paper: cosim run STUDY --out DIR",
                       description="Run a study of the paper: CSV results, PNG figures, "
                                   "summary.json and report.md in the output folder.",
                       epilog="studies:\n" + studies + "\n\noptional extras the studies marked [...] "
                              "need (all of them: pip install 'battery-cosim[all]'):\n" + extras)
    p.add_argument("study", metavar="STUDY", help="study name (listed below)")
    p.add_argument("--out", help="output folder, created if missing (default out/STUDY)")
    p.add_argument("--quick", action="store_true", help="short horizon, for smoke runs and tests")
    p.add_argument("--full-resolution", action="store_true",
                   help="year: also co-simulate every cycle of the paper's four protocols and compare")
    p.add_argument("--cell", help="cell file the controllers are designed from (default: the project's cell)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("simulate", help="one closed-loop run from a TOML scenario: cosim simulate SCENARIO --out DIR")
    p.add_argument("scenario", help="scenario file (TOML; format in cosim/scenario_file.py)")
    p.add_argument("--out", help="output folder, created if missing (default out/NAME, NAME from "
                                 "the scenario)")
    p.add_argument("--isolate", action="store_true", help="run the plant FMU in a worker process")
    p.add_argument("--cell", help="cell file the controller is designed from (default: the project's cell)")
    p.set_defaults(func=_cmd_simulate)
