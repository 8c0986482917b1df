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
import logging
import sys

from .. import build
from ..extras import MissingExtra
from ..resources import ResourceError
from .common import (HelpFormatter, Parser, UsageError, forget_created_folders, input_file, number,
                     one_line, one_line_warnings, output_file, output_folder, remove_created_folders)
from . import studies, tools
from .studies import STUDY_HELP
from .tools import BENCHMARKS

__all__ = ["main", "build_parser", "UsageError", "output_folder", "output_file", "input_file", "number",
           "remove_created_folders", "STUDY_HELP", "BENCHMARKS"]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    return _dispatch(args)


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean invalid input: one line, exit status 2."""
    from ..config import ConfigError
    from ..plant.portmap import PortMapError
    from ..exchange.ssp.schema import SspError
    from ..fmu.archive import FmuArchiveError
    from ..sweep.spec import SpecError

    return (UsageError, ConfigError, SpecError, MissingExtra, ResourceError, PortMapError,
            SspError, FmuArchiveError)


def _dispatch(args) -> int:
    """Run the sub-command; user errors become one line and exit status 2; folders the
    command created and left empty are removed when it fails."""
    where = f"cosim {args.command}"
    one_line_warnings(where)
    forget_created_folders()  # only this command's folders (main() may run several in one process)
    rc = 1
    try:
        rc = args.func(args)
        return rc
    except _user_errors() as exc:
        print(f"{where}: {one_line(exc)}", file=sys.stderr)
        rc = 2
        return rc
    except build.BuildError as exc:
        print(f"{where}: {one_line(exc)}", file=sys.stderr)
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


def build_parser() -> argparse.ArgumentParser:
    """The ``cosim`` argument parser (every option shows its help and default)."""
    parser = Parser(prog="cosim", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="log FMU messages and progress details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    tools.configure_build(sub)
    studies.configure(sub)  # run, simulate
    tools.configure_bench(sub)

    # many runs (parameter sweeps): options and command live in cosim/sweep/cli.py
    from ..sweep.cli import configure as _configure_sweep
    _configure_sweep(sub.add_parser(
        "sweep", help="many runs from a TOML spec: cosim sweep SPEC [--workers N | --scheduler ADDR]"))

    # exchange with other tools (Dymola, OpenModelica, Simulink, FMPy): check-plant, export-controller, export-ssp, ...
    from ..exchange.cli import configure as _configure_exchange
    _configure_exchange(sub)
    # conformance of FMUs from other tools: cosim/exchange/conformance.py
    from ..exchange.conformance import configure as _configure_conformance
    _configure_conformance(sub)

    for p in sub.choices.values():
        p.formatter_class = HelpFormatter
    return parser
