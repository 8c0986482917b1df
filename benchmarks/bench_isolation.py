"""Per-step cost of an isolated FMU (``FmuBlock(..., isolate=True)``, a worker process).

The same loop as ``master_plant_us`` in bench_master (the plant FMU alone in a
``System``, 3 inputs and 4 outputs as ports, every step recorded), once in-process and
once with the FMU in a worker process; the loops take turns in every round and the best
round counts (the machine is shared).

* ``isolated_us_per_step``: wall time per master step with the isolated plant
  (goal <= 10 us);
* ``inprocess_us_per_step``: the same loop with the plant in-process;
* ``isolation_overhead_us``: the difference (shared-memory copies, the command/ack
  handshake and the wake-ups between the two processes);
* ``isolated_start_s``: starting the worker, loading and initializing the FMU in it.

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import time

INPUTS = ("I", "T_inf", "f")
OUTPUTS = ("V_t", "T", "SOC", "V_c")


def _plant_path():
    from cosim.build import build_fmu

    return str(build_fmu("battery", "2.0"))


class _Loop:
    """A System with the plant FMU that runs ``m`` more steps per call."""

    def __init__(self, path, isolate):
        from cosim.fmu import FmuBlock
        from cosim.master import System

        s = System(1.0)
        s.add(FmuBlock("plant", path, inputs=INPUTS, outputs=OUTPUTS, isolate=isolate,
                       start={"I": 0.0, "T_inf": 298.15, "f": 0.0}))
        self.t = 10.0
        t0 = time.perf_counter()
        s.run(self.t, finish=False)  # start (and the worker) outside the timing
        self.start_s = time.perf_counter() - t0
        self.system = s

    def __call__(self, m):
        self.t += m
        self.system.run(self.t, finish=False)

    def close(self):
        self.system.close()


def run(print_fn=print, n_steps: int = 20000, rounds: int = 7) -> dict:
    """Run the isolation benchmark; print ``name: value unit`` lines; return the figures."""
    path = _plant_path()
    loops = {"inprocess": _Loop(path, False), "isolated": _Loop(path, True)}
    best = dict.fromkeys(loops, float("inf"))
    try:
        for fn in loops.values():
            fn(1000)  # warm up
        for _ in range(rounds):
            for name, fn in loops.items():
                t0 = time.perf_counter()
                fn(n_steps)
                best[name] = min(best[name], (time.perf_counter() - t0) / n_steps)
        start_s = loops["isolated"].start_s
    finally:
        for lp in loops.values():
            lp.close()
    out = {
        "isolated_us_per_step": best["isolated"] * 1e6,
        "inprocess_us_per_step": best["inprocess"] * 1e6,
        "isolation_overhead_us": (best["isolated"] - best["inprocess"]) * 1e6,
        "isolated_start_s": start_s,
    }
    units = {"isolated_us_per_step": "us", "inprocess_us_per_step": "us",
             "isolation_overhead_us": "us", "isolated_start_s": "s"}
    for k, v in out.items():
        print_fn(f"{k}: {v:.4g} {units[k]}")
    return out


if __name__ == "__main__":
    run()
