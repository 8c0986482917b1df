"""The ``cosim`` command: build the FMUs, run the paper's studies, run the benchmarks."""
from __future__ import annotations

import argparse
import importlib.util
import logging
import sys
from pathlib import Path

from . import build

BENCHMARKS = ("bench_plant", "bench_master", "bench_control", "bench_studies", "bench_sweep")


def _cmd_build(args) -> int:
    for path in build.build_all(force=args.force):
        print(path)
    if args.reference:
        print(build.write_reference())
    return 0


def _cmd_run(args) -> int:
    from .scenarios import STUDIES

    if args.study not in STUDIES:
        print(f"cosim run: unknown study {args.study!r}; choose from: {', '.join(STUDIES)}", file=sys.stderr)
        return 2
    build.ensure_fmus()
    out = Path(args.out or Path("out") / args.study)
    summary = STUDIES[args.study](out, quick=args.quick)
    print(f"{args.study}: results in {out}")
    for key, value in (summary or {}).items():
        if isinstance(value, (int, float)) or (isinstance(value, str) and len(value) < 80):
            print(f"  {key}: {value}")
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
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log FMU messages and progress details")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="compile models/* into fmus/*.fmu (FMI 2.0 and 3.0)")
    p.add_argument("--force", action="store_true", help="rebuild even if nothing changed")
    p.add_argument("--reference", action="store_true", help="also rewrite the reference result CSV")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("run", help="run a study of the paper: cosim run STUDY --out DIR")
    p.add_argument("study", help="study name (e.g. charge, year, fault-case-1, all)")
    p.add_argument("--out", help="output folder (default out/STUDY)")
    p.add_argument("--quick", action="store_true", help="short horizon, for smoke runs and tests")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("bench", help="run the benchmarks; prints 'name: value unit' lines")
    p.add_argument("--only", nargs="*", help=f"benchmarks to run (default all of {', '.join(BENCHMARKS)})")
    p.set_defaults(func=_cmd_bench)

    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except build.BuildError as exc:
        print(f"cosim {args.command}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
