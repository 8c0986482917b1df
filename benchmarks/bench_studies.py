"""Wall time of the one-year study on this machine.

Prints ``year_study_s: <x> s`` (representative cycles, the paper's four protocols: the
figure's goal <= 60 s on 2 cores was set for them), ``year_study_all_protocols_s`` (every
protocol of the study: the CC-CV family, LQ and the health-aware chargers), and
``year_full_resolution_s: <x> s``: the paper's four protocols with every cycle of the
year co-simulated at 1 s steps, in two processes (goal <= 600 s on 2 cores), with the
co-simulated ticks per wall second."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path


def run(print_fn=print) -> dict:
    from cosim.scenarios import year

    with tempfile.TemporaryDirectory(prefix="cosim-bench-year-") as tmp:
        t0 = time.perf_counter()
        summary = year.run(Path(tmp) / "paper", quick=False, protocols=list(year.PROTOCOLS))
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        year.run(Path(tmp) / "all", quick=False)
        wall_all = time.perf_counter() - t0
    protocols = summary["settings"]["protocols"]
    cycles = sum(summary[p]["cycles"] for p in protocols)
    simulated = sum(summary[p]["cycles_simulated"] for p in protocols)
    figures = {"year_study_s": wall, "year_study_all_protocols_s": wall_all, "year_cycles_represented": cycles,
               "year_cycles_cosimulated": simulated}
    print_fn(f"year_study_s: {wall:.1f} s (the paper's four protocols)")
    print_fn(f"year_study_all_protocols_s: {wall_all:.1f} s ({len(year.compared_protocols(False))} protocols)")
    print_fn(f"year_cycles_represented: {cycles} cycles")
    print_fn(f"year_cycles_cosimulated: {simulated} cycles")

    full = year.run_full_resolution(year.YEAR_DAYS, None, workers=year.FULL_RESOLUTION_WORKERS)
    ticks = 4 * year.YEAR_DAYS * year.DAY_S  # 1 s steps, four protocols
    figures["year_full_resolution_s"] = full["wall_s"]
    figures["year_full_resolution_ticks_per_s"] = ticks / full["wall_s"]
    print_fn(f"year_full_resolution_s: {full['wall_s']:.1f} s")
    print_fn(f"year_full_resolution_ticks_per_s: {ticks / full['wall_s']:.0f} ticks/s")
    return figures


if __name__ == "__main__":
    run()
