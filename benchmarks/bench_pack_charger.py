"""Closed-loop speed of a pack: the 4p24s pack plant FMU (96 cells, FMI 3 arrays,
Co-Simulation) and the pack charger (cosim/pack/charger.py: estimator, limiter and fault
observer per cell, pack CC-CV, balancing) in the master at 1 s steps, against one cell's
closed loop (Battery.fmu and the single-cell stack, ChargeController with the CC-CV
baseline: the same estimator, limiter and observer per tick) in the same run (best of
interleaved rounds, so a burst of load on a shared machine hits both alike):

* ``pack_cell_steps_per_s``: cell-steps per second of the pack's closed loop (wall time);
* ``pack_cell_steps_per_cpu_s``: the same per second of CPU time;
* ``pack_closed_loop_step_us``, ``cell_closed_loop_step_us``: one tick of each loop;
* ``pack_vs_cells_closed_loop_ratio``: the pack's tick / (96 x the single cell's tick);
* ``pack_charger_us_per_cell``: the pack charger's step alone, per cell (fixed inputs);
* ``pack_charger_compiled``: 1 if the charger ran compiled (cosim.compiled), else 0.

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import time

ARRANGEMENT = "4p24s"
SOC_0 = 0.25


class _Loop:
    def __init__(self, system, t0: float = 5.0):
        self.system = system
        self.t = t0
        system.run(self.t, finish=False)  # initialization outside the timing

    def __call__(self, m):
        self.t += m
        self.system.run(self.t, finish=False)

    def close(self):
        self.system.close()


def _pack_loop():
    from cosim.scenarios.pack import build_system

    s, charger, arr = build_system(ARRANGEMENT, soc0=SOC_0, noise=False,
                                   charger_kw={"soc_target": 0.99})
    return _Loop(s), charger, arr


def _cell_loop():
    from cosim.control.stack import ChargeController
    from cosim.master import System
    from cosim.scenarios.common import connect_charger, plant_block

    s = System(1.0)
    s.add(ChargeController("charger", mode1="cccv", soc_r=0.99))
    s.add(plant_block(SOC_0))
    connect_charger(s, "charger")
    return _Loop(s)


def _charger_alone(n_ticks: int) -> float:
    """Seconds per tick of PackCharger.step on fixed, plausible inputs."""
    from cosim.pack.charger import PackCharger

    ch = PackCharger("c", ARRANGEMENT, G_neighbour=0.05)
    N = ch.n
    u = [-4.4] + [3.3] * N + [298.15] * N + [-1.1] * N
    ch.start(0.0, None)
    best = float("inf")
    for r in range(3):
        t0 = time.perf_counter()
        for i in range(n_ticks):
            u[1] = 3.3 + 1e-6 * i
            ch.step(float(r * n_ticks + i), 1.0, u)
        best = min(best, (time.perf_counter() - t0) / n_ticks)
    return best


def run(print_fn=print, n_steps: int = 500, rounds: int = 4) -> dict:
    """Run the benchmark; print ``name: value unit`` lines; return the figures."""
    pack, charger, arr = _pack_loop()
    cell = _cell_loop()
    loops = {"pack": pack, "cell": cell}
    best = dict.fromkeys(loops, float("inf"))
    cpu = dict.fromkeys(loops, float("inf"))
    try:
        for fn in loops.values():
            fn(100)  # warm up
        for _ in range(rounds):
            for name, fn in loops.items():
                t0, c0 = time.perf_counter(), time.process_time()
                fn(n_steps)
                best[name] = min(best[name], (time.perf_counter() - t0) / n_steps)
                cpu[name] = min(cpu[name], (time.process_time() - c0) / n_steps)
    finally:
        for loop in loops.values():
            loop.close()
    n = arr.n_cells
    out = {
        "pack_cell_steps_per_s": n / best["pack"],
        "pack_cell_steps_per_cpu_s": n / cpu["pack"],
        "pack_closed_loop_step_us": best["pack"] * 1e6,
        "cell_closed_loop_step_us": best["cell"] * 1e6,
        "pack_vs_cells_closed_loop_ratio": best["pack"] / (n * best["cell"]),
        "pack_charger_us_per_cell": _charger_alone(n_steps) / n * 1e6,
        "pack_charger_compiled": 1.0 if charger.compiled else 0.0,
    }
    for k, v in out.items():
        unit = "us" if k.endswith("_us") or k.endswith("_us_per_cell") else (
            "1/s" if "_per_" in k and k.endswith("s") else "")
        print_fn(f"{k}: {v:.4g} {unit}".rstrip())
    return out


if __name__ == "__main__":
    run()
