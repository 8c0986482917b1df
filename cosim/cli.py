"""The ``cosim`` command: build the FMUs, run the paper's studies, run the benchmarks.

Exit status: 0 success; 1 a simulation, check or build failed (partial results are
written where the command says so); 2 a usage error (bad argument, invalid input file,
output path that cannot be created or written), reported in one line naming what and
where.
"""
from __future__ import annotations

import argparse
import errno
import importlib.util
import logging
import os
import sys
from pathlib import Path

from . import build

BENCHMARKS = ("bench_plant", "bench_master", "bench_control", "bench_studies", "bench_sweep", "bench_isolation",
              "bench_controller_fmu", "bench_identify", "bench_stiff")

#: one line per study for ``cosim run --help`` (the keys are cosim.scenarios.STUDIES)
STUDY_HELP = {
    "charge": "one charge 0.6 -> 0.98: LQ vs CC-CV 0.5/1/2C",
    "aging-fit": "least-squares identification of Eqs. (5)-(6) from blast-lite",
    "year": "Figs. 5 and 7: one year of continuous cycling, 4 protocols",
    "year-check": "representative cycles vs every cycle co-simulated over one month",
    "usage": "a year of daily driving at 25 C and 35 C: CC-CV, scheduled CC-CV, LQ, health-aware",
    "uncertainty": "Fig. 6: month-six optimal current with R1*C1 and theta errors",
    "observer": "Fig. 8: state and fault estimates from wrong initial values",
    "fault-case-1": "Fig. 9: a 5 W fault at t = 10 min",
    "fault-case-2": "Fig. 10: a 3 W fault at t = 10 min",
    "entropy": "Fig. 11: keep charging / zero current / discharge after detection",
    "threshold": "f_th from 200 Monte-Carlo no-fault charges; detection delays",
    "foreign-plants": "identify four foreign plant FMUs, then charges, a 5 W fault, false alarms",
    "all": "every study above into OUT/<study>, and one OUT/report.md",
}


class UsageError(Exception):
    """A user error: printed as one line ``cosim COMMAND: message``, exit status 2."""


def _why(exc: OSError, path: Path) -> str:
    """The reason an output path cannot be made, naming the offending part."""
    if exc.errno == errno.ENOTDIR:
        for parent in path.parents:
            if parent.exists() and not parent.is_dir():
                return f"{parent} is not a folder"
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"no permission to write in {_existing_parent(path)}"
    return f"{exc.strerror or exc} (in {_existing_parent(path)})"


def _existing_parent(path: Path) -> Path:
    for parent in path.parents:
        if parent.exists():
            return parent
    return Path(".")


def output_folder(path, option: str = "--out") -> Path:
    """Create the output folder ``path`` (with parents) before any work is done, or raise
    :class:`UsageError` saying which path and why (an existing file, a parent that is a
    file, no permission, a file system that does not allow it)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {p}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{option} {p}: cannot create this folder: {_why(exc, p)}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {p}: the folder is not writable")
    return p


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default: the value, ``off`` for a flag, or the
    help's own wording when it says what happens by default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (not action.option_strings or action.default is argparse.SUPPRESS
                or "default" in text.lower()):
            return text
        if action.nargs == 0:  # store_true / store_false
            return f"{text} (default: {'on' if action.default else 'off'})"
        if action.default is None:
            return text
        return text + " (default: %(default)s)"


def _cmd_build(args) -> int:
    for path in build.build_all(force=args.force):
        print(path)
    if args.reference:
        print(build.write_reference())
    return 0


def _use_cell(args, command: str) -> bool:
    """``--cell PATH``: the controller's cell model for this command (and its workers)."""
    if not getattr(args, "cell", None):
        return True
    from .control.cellmodel import use_cell

    try:
        use_cell(args.cell)
    except (OSError, ValueError) as exc:
        print(f"cosim {command}: --cell {args.cell}: {exc}", file=sys.stderr)
        return False
    return True


def _cmd_run(args) -> int:
    if not _use_cell(args, "run"):
        return 2
    from .scenarios import STUDIES

    if args.study not in STUDIES:
        raise UsageError(f"unknown study {args.study!r}; choose from: {', '.join(STUDIES)}")
    options = {}
    if args.full_resolution:
        if args.study != "year":
            raise UsageError(f"--full-resolution is an option of the year study, not of {args.study!r}")
        options["full_resolution"] = True
    out = output_folder(args.out or Path("out") / args.study)
    build.ensure_fmus()
    summary = STUDIES[args.study](out, quick=args.quick, **options)
    print(f"{args.study}: results in {out}")
    for key, value in (summary or {}).items():
        if isinstance(value, (int, float)) or (isinstance(value, str) and len(value) < 80):
            print(f"  {key}: {value}")
    return 0


def _cmd_simulate(args) -> int:
    """One closed-loop run from a scenario file (issue 8): 0 ran (to the end or a stop
    condition), 1 the simulation failed (partial results written), 2 invalid file."""
    if not _use_cell(args, "simulate"):
        return 2
    from .config import ConfigError
    from .scenario_file import load_scenario, run_scenario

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


def _load_benchmark(name: str):
    path = build.REPO_ROOT / "benchmarks" / f"{name}.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location(f"benchmarks.{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cmd_bench(args) -> int:
    build.ensure_fmus()
    selected = args.only or BENCHMARKS
    for name in selected:
        module = _load_benchmark(name)
        if module is None:
            if args.only:
                print(f"cosim bench: no benchmark {name!r} in {build.REPO_ROOT / 'benchmarks'}", file=sys.stderr)
                return 2
            continue
        print(f"# {name}", flush=True)
        module.run(print_fn=lambda line: print(line, flush=True))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    return _dispatch(args)


def _dispatch(args) -> int:
    """Run the sub-command; user errors become one line and exit status 2."""
    from .config import ConfigError
    from .sweep.spec import SpecError

    where = f"cosim {args.command}"
    try:
        return args.func(args)
    except (UsageError, ConfigError, SpecError) as exc:
        print(f"{where}: {exc}", file=sys.stderr)
        return 2
    except build.BuildError as exc:
        print(f"{where}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        if exc.filename is None:  # not about a path the user gave: a genuine failure
            raise
        print(f"{where}: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    """The ``cosim`` argument parser (every option shows its help and default)."""
    from .scenarios import STUDIES

    parser = argparse.ArgumentParser(prog="cosim", description=__doc__, formatter_class=_HelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="log FMU messages and progress details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build", help="compile models/* into fmus/*.fmu (FMI 2.0 and 3.0)")
    p.add_argument("--force", action="store_true", help="rebuild even if nothing changed")
    p.add_argument("--reference", action="store_true",
                   help="also rewrite the reference result CSV (models/battery/<Id>_ref.csv) "
                        "from the freshly built FMU")
    p.set_defaults(func=_cmd_build)

    studies = "\n".join(f"  {name:<16}{STUDY_HELP.get(name, '')}" for name in STUDIES)
    p = sub.add_parser("run", help="run a study of the paper: cosim run STUDY --out DIR",
                       description="Run a study of the paper: CSV results, PNG figures, "
                                   "summary.json and report.md in the output folder.",
                       epilog="studies:\n" + studies)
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

    p = sub.add_parser("bench", help="run the benchmarks; prints 'name: value unit' lines")
    p.add_argument("--only", nargs="*", help=f"benchmarks to run (default all of {', '.join(BENCHMARKS)})")
    p.set_defaults(func=_cmd_bench)

    # many runs (issue 7): options and command live in cosim/sweep/cli.py
    from .sweep.cli import configure as _configure_sweep
    _configure_sweep(sub.add_parser(
        "sweep", help="many runs from a TOML spec: cosim sweep SPEC [--workers N | --scheduler ADDR]"))

    # exchange with other tools (issue 6): check-plant, export-controller, export-ssp, ...
    from .exchange.cli import configure as _configure_exchange
    _configure_exchange(sub)
    # conformance of FMUs from other tools (issue 12): cosim/exchange/conformance.py
    from .exchange.conformance import configure as _configure_conformance
    _configure_conformance(sub)

    for p in sub.choices.values():
        p.formatter_class = _HelpFormatter
    return parser


if __name__ == "__main__":
    sys.exit(main())
