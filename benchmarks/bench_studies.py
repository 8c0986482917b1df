"""Wall time of the full one-year study (4 protocols, 365 days) on this machine.

Prints ``year_study_s: <x> s`` (goal <= 60 s on 2 cores) and the simulated cycles per
wall second."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path


def run(print_fn=print) -> dict:
    from cosim.scenarios import year

    with tempfile.TemporaryDirectory(prefix="cosim-bench-year-") as tmp:
        t0 = time.perf_counter()
        summary = year.run(Path(tmp), quick=False)
        wall = time.perf_counter() - t0
    cycles = sum(summary[p]["cycles"] for p in year.PROTOCOLS)
    simulated = sum(summary[p]["cycles_simulated"] for p in year.PROTOCOLS)
    figures = {"year_study_s": wall, "year_cycles_represented": cycles, "year_cycles_cosimulated": simulated}
    print_fn(f"year_study_s: {wall:.1f} s")
    print_fn(f"year_cycles_represented: {cycles} cycles")
    print_fn(f"year_cycles_cosimulated: {simulated} cycles")
    return figures


if __name__ == "__main__":
    run()
