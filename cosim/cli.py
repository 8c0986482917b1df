"""The cosim command: build the FMUs, run the paper's studies, run the benchmarks, exchange
FMUs and SSPs with other tools.

Exit status: 0 success; 1 a simulation, check or build failed (partial results are
written where the command says so); 2 invalid input - a bad argument or option value, an
input file (scenario, sweep spec, port map, cell file, FMU, SSP) that is missing or
invalid, an output path that cannot be created or written - reported in one line naming
what and where, before any work is done and without leaving an output folder behind.
"""
from __future__ import annotations

import argparse
import errno
import importlib.util
import logging
import math
import os
import sys
from pathlib import Path

from . import build
from .extras import EXTRAS, STUDY_EXTRAS, MissingExtra, require, study_extras
from .resources import ResourceError

BENCHMARKS = ("bench_plant", "bench_master", "bench_control", "bench_studies", "bench_sweep", "bench_isolation",
              "bench_controller_fmu", "bench_identify", "bench_stiff", "bench_pack")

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
    "foreign-plants": "identify five foreign plant FMUs, then charges, a 5 W fault, false alarms",
    "aging-pybamm": "every charger 100 fast-charge cycles on a PyBaMM cell with SEI and plating",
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


#: folders output_folder() created in this process (removed again while empty when the
#: command fails: a failed command leaves no empty output folder behind)
_CREATED: list[Path] = []


def _make_folders(p: Path) -> list[Path]:
    """mkdir -p ``p``; returns the folders it created, outermost first."""
    missing = [d for d in (p, *p.parents) if not d.exists()][::-1]
    p.mkdir(parents=True, exist_ok=True)
    return missing


def remove_created_folders() -> None:
    """Remove the folders :func:`output_folder` created that are still empty (innermost
    first); called when a command fails."""
    while _CREATED:
        d = _CREATED.pop()
        try:
            d.rmdir()  # only if empty
        except OSError:
            pass


def output_folder(path, option: str = "--out") -> Path:
    """Create the output folder ``path`` (with parents) before any work is done, or raise
    :class:`UsageError` saying which path and why (an existing file, a parent that is a
    file, no permission, a file system that does not allow it). Folders it creates are
    removed again if the command then fails before writing into them."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {p}: exists and is not a folder")
    try:
        _CREATED.extend(_make_folders(p))
    except OSError as exc:
        raise UsageError(f"{option} {p}: cannot create this folder: {_why(exc, p)}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {p}: the folder is not writable")
    return p


def output_file(path, option: str = "--out", *, example: str | None = None) -> Path:
    """Check before any work that the file ``path`` can be written (created, with its
    missing parent folders, or replaced) by trying it: a probe file is created beside it
    and removed, and so are the folders made for it. Raises :class:`UsageError` naming
    the option, the path and why (a folder, a parent that is a file, no permission).
    ``example``: a file name suggested when ``path`` is a folder."""
    p = Path(path)
    if p.is_dir():
        hint = f" (e.g. {p / example})" if example else ""
        raise UsageError(f"{option} {p}: is a folder; give a file name{hint}")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{option} {p}: the file exists and is not writable")
    made: list[Path] = []
    try:
        made = _make_folders(p.parent)
        import tempfile

        fd, probe = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".probe")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UsageError(f"{option} {p}: cannot write this file: {_why(exc, p)}") from None
    finally:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass
    return p


def input_file(path, option: str, what: str = "file") -> Path:
    """An input file that must exist: ``UsageError`` ``OPTION PATH: no WHAT there``."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {p}: is a folder, not a {what}")
    if not p.is_file():
        raise UsageError(f"{option} {p}: no {what} there")
    return p


def number(*, gt: float | None = None, ge: float | None = None, lt: float | None = None,
           le: float | None = None, unit: str = "", integer: bool = False):
    """An argparse ``type=`` for a finite number in a range; a value outside it is the
    one-line usage error ``argument --step: -1 is out of range: must be > 0 s``."""
    parts = [f"{op} {b:g}" for op, b in ((">", gt), (">=", ge), ("<", lt), ("<=", le)) if b is not None]
    rng = " and ".join(parts) + (f" {unit}" if unit and parts else "")

    def parse(text: str):
        try:
            x = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if ((gt is not None and not x > gt) or (ge is not None and not x >= ge)
                or (lt is not None and not x < lt) or (le is not None and not x <= le)):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {rng}")
        return x

    parse.__name__ = "integer" if integer else "number"
    return parse


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors in one line: ``cosim run-ssp: argument --step: ...
    (cosim run-ssp --help)``, exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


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
    from .pack.arrangement import PackArrangement

    for text in args.pack or ():  # every option before the first compiler run
        try:
            PackArrangement.parse(text)
        except ValueError as exc:
            raise UsageError(f"--pack: {exc}") from None
    out = output_folder(args.out) if args.out else None
    packs = tuple(build.PACK_ARRANGEMENTS) + tuple(args.pack or ())
    for path in build.build_all(force=args.force, out_dir=out, packs=packs):
        print(path)
    # the C host the tests and `cosim conformance` run FMUs in
    from .fmu.host import build_host

    print(build_host(force=args.force))
    if args.reference:
        print(build.write_reference())
    return 0


def _use_cell(args, command: str) -> bool:
    """``--cell PATH``: the controller's cell model for this command (and its workers)."""
    if not getattr(args, "cell", None):
        return True
    from .control.cellmodel import use_cell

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
    from .scenarios import STUDIES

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

    from .scenarios import run_all
    from .scenarios.key_numbers import key_lines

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


def _benchmarks_dir() -> Path:
    from .resources import benchmarks_dir

    folder = benchmarks_dir()
    if folder is None:
        raise UsageError("the benchmarks run from a source checkout of battery-cosim "
                         "(benchmarks/ is not installed with the package): run cosim bench there")
    return folder


def _load_benchmark(name: str):
    path = _benchmarks_dir() / f"{name}.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location(f"benchmarks.{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cmd_bench(args) -> int:
    folder = _benchmarks_dir()
    selected = args.only or BENCHMARKS
    for name in args.only or ():  # every name before the first build or benchmark
        if not (folder / f"{name}.py").is_file():
            from .config import suggest

            close = suggest(name, BENCHMARKS)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UsageError(f"--only {name}: no such benchmark{hint}; the benchmarks: "
                             f"{', '.join(BENCHMARKS)}")
    build.ensure_fmus()
    for name in selected:
        module = _load_benchmark(name)
        if module is None:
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


def _one_line_warnings(where: str) -> None:
    """Python warnings as one line ``cosim COMMAND: warning: ...`` (not the source line)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{where}: warning: {' '.join(str(message).split())}", file=file or sys.stderr)

    warnings.showwarning = show


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean invalid input: one line, exit status 2."""
    from .fmu.archive import FmuArchiveError
    from .config import ConfigError
    from .exchange.portmap import PortMapError
    from .exchange.ssp.schema import SspError
    from .sweep.spec import SpecError

    return (UsageError, ConfigError, SpecError, MissingExtra, ResourceError, PortMapError,
            SspError, FmuArchiveError)


def _dispatch(args) -> int:
    """Run the sub-command; user errors become one line and exit status 2; folders the
    command created and left empty are removed when it fails."""
    where = f"cosim {args.command}"
    _one_line_warnings(where)
    _CREATED.clear()  # only this command's folders (main() may run several in one process)
    rc = 1
    try:
        rc = args.func(args)
        return rc
    except _user_errors() as exc:
        print(f"{where}: {_one_line(exc)}", file=sys.stderr)
        rc = 2
        return rc
    except build.BuildError as exc:
        print(f"{where}: {_one_line(exc)}", file=sys.stderr)
        return rc
    except OSError as exc:
        if exc.filename is None:  # not about a path the user gave: a genuine failure
            raise
        print(f"{where}: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        rc = 2
        return rc
    finally:
        if rc != 0:
            remove_created_folders()


def _one_line(exc: BaseException) -> str:
    """An error message in one line (multi-line messages joined with '; ')."""
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    return "; ".join(lines) if lines else type(exc).__name__


def build_parser() -> argparse.ArgumentParser:
    """The ``cosim`` argument parser (every option shows its help and default)."""
    from .scenarios import STUDIES

    parser = _Parser(prog="cosim", description=__doc__, formatter_class=_HelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="log FMU messages and progress details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build", help="compile models/* into fmus/*.fmu (FMI 2.0 and 3.0) and the C "
                                     "host cosim-host (into the build cache)")
    p.add_argument("--out", help="output folder, created if missing (default: fmus/ of a source "
                                 "checkout, else the per-user cache $XDG_CACHE_HOME/cosim/fmus)")
    p.add_argument("--force", action="store_true", help="rebuild even if nothing changed")
    p.add_argument("--reference", action="store_true",
                   help="also rewrite the reference result CSV (models/battery/<Id>_ref.csv) "
                        "from the freshly built FMU")
    p.add_argument("--pack", action="append", metavar="NpNs",
                   help="also build the pack plant in this arrangement, e.g. 2p6s: Np cells in "
                        "parallel per group, Ns groups in series -> fmus/Pack-2p6s.fmu, "
                        "Pack-2p6s-fmi3.fmu; may be repeated (default: only "
                        f"{', '.join(build.PACK_ARRANGEMENTS)}, which are always built)")
    p.set_defaults(func=_cmd_build)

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

    p = sub.add_parser("bench", help="run the benchmarks; prints 'name: value unit' lines")
    p.add_argument("--only", nargs="*", help=f"benchmarks to run (default all of {', '.join(BENCHMARKS)})")
    p.set_defaults(func=_cmd_bench)

    # many runs (parameter sweeps): options and command live in cosim/sweep/cli.py
    from .sweep.cli import configure as _configure_sweep
    _configure_sweep(sub.add_parser(
        "sweep", help="many runs from a TOML spec: cosim sweep SPEC [--workers N | --scheduler ADDR]"))

    # exchange with other tools (Dymola, OpenModelica, Simulink, FMPy): check-plant, export-controller, export-ssp, ...
    from .exchange.cli import configure as _configure_exchange
    _configure_exchange(sub)
    # conformance of FMUs from other tools: cosim/exchange/conformance.py
    from .exchange.conformance import configure as _configure_conformance
    _configure_conformance(sub)

    for p in sub.choices.values():
        p.formatter_class = _HelpFormatter
    return parser


if __name__ == "__main__":
    # `python -m cosim.cli`: run the imported module, so that its exception classes are
    # the ones the other modules import (cosim.cli.UsageError, not __main__.UsageError)
    from cosim.cli import main as _main  # noqa: PLW0406 - the importable module, see above

    sys.exit(_main())
