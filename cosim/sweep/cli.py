"""``cosim sweep SPEC``: run a sweep from a TOML spec (:mod:`cosim.sweep.spec`).

Exit status: 0 when every run finished, 1 when some failed (they are reported, and
recorded in ``summary.csv``; ``--allow-failures`` gives 0 then), 2 for an invalid spec
or option, 130 when interrupted (Ctrl-C; the finished runs are kept, the same command
resumes).
"""
from __future__ import annotations

import sys
from pathlib import Path


def configure(p) -> None:
    """Add the options of ``cosim sweep`` to the argparse sub-parser ``p``."""
    from cosim.cli.common import number

    p.add_argument("spec", help="TOML sweep spec ([sweep] function, seed, samples; [grid], "
                                "[random], [fixed], [fmus])")
    p.add_argument("--out", help="output folder (default: the spec's out, else out/sweeps/NAME)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=number(ge=1, integer=True),
                       help="local worker processes, >= 1 (default: the usable cores)")
    where.add_argument("--scheduler", metavar="ADDR",
                       help="Dask scheduler address, e.g. tcp://host:8786 (needs the 'dask' "
                            "extra; default: the spec's scheduler, else local processes)")
    where.add_argument("--serial", action="store_true", help="run in this process, one by one")
    p.add_argument("--rerun", action="store_true", help="run all runs again (ignore finished ones)")
    p.add_argument("--no-retry-failed", action="store_true",
                   help="keep the records of failed runs instead of running them again")
    p.add_argument("--no-plots", action="store_true", help="skip distributions.png")
    bar = p.add_mutually_exclusive_group()
    bar.add_argument("--progress", action="store_true",
                     help="show the progress bar also when stderr is not a terminal (default: "
                          "shown only when stderr is a terminal)")
    bar.add_argument("--no-progress", action="store_true",
                     help="no progress bar, also on a terminal (default: shown only when "
                          "stderr is a terminal)")
    p.add_argument("--dry-run", action="store_true",
                   help="validate the spec and list the runs (id and parameters) without running")
    fail = p.add_mutually_exclusive_group()
    fail.add_argument("--allow-failures", action="store_true",
                      help="exit with 0 even if runs failed (they are still reported)")
    fail.add_argument("--strict", action="store_true",
                      help="exit with 1 if any run failed: the default now, kept for old scripts")
    p.set_defaults(func=main)


def main(args) -> int:
    from .engine import SweepError
    from .spec import SpecError, load_spec

    try:
        spec = load_spec(args.spec)
    except SpecError as e:
        print(f"cosim sweep: {e}", file=sys.stderr)
        return 2
    sweep = spec.sweep
    out = Path(args.out) if args.out else (spec.out or Path("out") / "sweeps" / sweep.name)
    runs = sweep.runs
    if args.dry_run:
        print(f"sweep {sweep.name!r}: {len(runs)} runs of {sweep.function}, seed {sweep.seed}, "
              f"out {out}")
        for r in runs:
            print(f"  {r.index:5d} {r.run_id} {r.params}")
        return 0
    from cosim.cli.common import output_folder

    if args.serial:
        executor, workers = "serial", None
    elif args.scheduler or (spec.scheduler and args.workers is None):
        executor, workers = args.scheduler or spec.scheduler, None
        from cosim.extras import require

        require("dask")  # before any work: one line, exit status 2 (cosim.cli)
    else:
        executor, workers = "local", args.workers if args.workers is not None else spec.workers
    output_folder(out)  # an unusable path: one line, exit status 2 (cosim.cli)
    progress = True if args.progress else (False if args.no_progress else None)
    try:
        res = sweep.run(out, executor, workers=workers, progress=progress,
                        retry_failed=spec.retry_failed and not args.no_retry_failed,
                        rerun=args.rerun, plots=not args.no_plots)
    except SweepError as e:
        print(f"cosim sweep: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cosim sweep: interrupted; the finished runs are kept in {out / 'runs'} "
              f"(run the same command again to resume)", file=sys.stderr)
        return 130
    failed = res.failed
    if res.n_executed == 0:
        print(f"sweep {sweep.name!r}: all {len(runs)} runs had finished before (ok "
              f"{len(res.ok)}, failed {len(failed)}), nothing run (--rerun runs them again); "
              f"table and figure rewritten in {res.wall_time_s:.1f} s")
    else:
        print(f"sweep {sweep.name!r}: {len(runs)} runs, executed {res.n_executed}, skipped "
              f"{res.n_skipped} (finished before); ok {len(res.ok)}, failed {len(failed)}; "
              f"{res.wall_time_s:.1f} s on {res.executor}")
    print(f"  runs:    {out / 'runs'}")
    print(f"  table:   {res.summary_csv}")
    if res.plot is not None:
        print(f"  figure:  {res.plot}")
    for r in failed[:10]:
        print(f"  failed {r['run_id']} {r['params']}: {r['error']}", file=sys.stderr)
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more failed runs (see {res.summary_csv})",
              file=sys.stderr)
    return 1 if (failed and not args.allow_failures) else 0
