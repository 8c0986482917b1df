"""``cosim build`` (the plant FMUs, the pack plants, the C host) and ``cosim bench`` (the
benchmarks of a source checkout, printing ``name: value unit`` lines)."""
from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from .. import build
from .common import UsageError, output_folder

__all__ = ["BENCHMARKS", "configure_build", "configure_bench"]

BENCHMARKS = ("bench_plant", "bench_master", "bench_control", "bench_studies", "bench_sweep", "bench_isolation",
              "bench_controller_fmu", "bench_identify", "bench_stiff", "bench_pack",
              "bench_pack_charger")


def _cmd_build(args) -> int:
    from ..pack.arrangement import PackArrangement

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
    from ..fmu.host import build_host

    print(build_host(force=args.force))
    if args.reference:
        print(build.write_reference())
    return 0



def _benchmarks_dir() -> Path:
    from ..resources import benchmarks_dir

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
            from ..config import suggest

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



def configure_build(sub: argparse._SubParsersAction) -> None:
    """Add ``build`` to the ``cosim`` sub-commands ``sub``."""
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


def configure_bench(sub: argparse._SubParsersAction) -> None:
    """Add ``bench`` to the ``cosim`` sub-commands ``sub``."""
    p = sub.add_parser("bench", help="run the benchmarks; prints 'name: value unit' lines")
    p.add_argument("--only", nargs="*", help=f"benchmarks to run (default all of {', '.join(BENCHMARKS)})")
    p.set_defaults(func=_cmd_bench)
