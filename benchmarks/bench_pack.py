"""Per-cell cost of the pack plant FMU (models/pack, 4p24s: 96 cells) stepped at 1 s by
the master, against one Battery.fmu in the same master, measured in one run (best of
several interleaved rounds, so a burst of load on a shared machine hits all alike):

* ``pack_plant_cell_steps_per_s``: cell-steps per second of ``System`` with the 4p24s
  pack FMU (FMI 3 arrays, Co-Simulation, no thermal coupling) and a current source,
  the ports a pack charger uses (inputs I, f, bleed; outputs V_t, T, SOC, V_pack)
  recorded at every step;
* ``pack_plant_cell_steps_per_cpu_s``: the same per second of CPU time (what the loop
  costs when it has a core to itself: a shared machine's load inflates the wall time);
* ``pack_plant_all_ports_cell_steps_per_s``: the same with every port of the FMU
  (all nine per-cell outputs and all inputs) recorded;
* ``pack_plant_coupled_cell_steps_per_s``: the charger's ports, with thermal coupling
  between neighbours (the pack integrated as one system);
* ``pack_doStep_us``: one 1 s doStep of the 96 cells through raw ctypes (the floor);
* ``cell_plant_step_us``: Battery.fmu with a current source in the master (baseline);
* ``pack_plant_vs_cells_ratio``: the pack's step / (96 x the single cell's step).

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import ctypes
import time

ARRANGEMENT = "4p24s"
CHARGER_PORTS = {"inputs": ("I", "f", "bleed"), "outputs": ("V_t", "T", "SOC", "V_pack")}


def _current(n_parallel):
    """About 0.9C per cell, charging and discharging by turns every 600 s (the cells
    stay inside their SOC window however long the run)."""
    return lambda t: (4.0 if (t // 600.0) % 2 else -4.0) * n_parallel / 4.0


class _MasterLoop:
    """A System with the plant and a current source that runs ``m`` more steps per call."""

    def __init__(self, path, block_kwargs=None, n_parallel=4):
        from cosim.blocks import Signal
        from cosim.fmu import FmuBlock
        from cosim.master import System

        s = System(1.0)
        s.add(Signal("load", _current(n_parallel), "I", unit="A"))
        s.add(FmuBlock("plant", path, **(block_kwargs or {})))
        s.connect("load.I", "plant.I")
        self.t = 10.0
        s.run(self.t, finish=False)  # initialization outside the timing
        self.system = s

    def __call__(self, m):
        self.t += m
        self.system.run(self.t, finish=False)

    def close(self):
        self.system.close()


class _RawLoop:
    """The pack FMU through raw ctypes: set I, doStep(1 s), get V_t and T (arrays)."""

    def __init__(self, path):
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Slave

        md = read_model_description(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.n = next(int(v.shape[0]) for v in md.modelVariables if v.name == "V_t")
        self.unzip = extract(str(path))
        self.s = s = FMU3Slave(guid=md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName="raw")
        s.instantiate()
        s.enterInitializationMode()
        s.exitInitializationMode()
        lib = s.dll
        self.set_ = lib._FuncPtr(("fmi3SetFloat64", lib))
        self.step_ = lib._FuncPtr(("fmi3DoStep", lib))
        self.get_ = lib._FuncPtr(("fmi3GetFloat64", lib))
        self.comp = ctypes.c_void_p(s.component)
        self.vri = (ctypes.c_uint32 * 1)(vr["I"])
        self.vro = (ctypes.c_uint32 * 2)(vr["V_t"], vr["T"])
        self.bi = (ctypes.c_double * 1)()
        self.bo = (ctypes.c_double * (2 * self.n))()
        self.flags = [ctypes.c_bool() for _ in range(3)]
        self.last = ctypes.c_double()
        self.t = 0.0
        self.current = _current(4)

    def __call__(self, m):
        set_, step_, get_, comp = self.set_, self.step_, self.get_, self.comp
        one, two, nout = ctypes.c_size_t(1), ctypes.c_size_t(2), ctypes.c_size_t(2 * self.n)
        h, tt, yes = ctypes.c_double(1.0), ctypes.c_double(0.0), ctypes.c_bool(True)
        p = [ctypes.byref(f) for f in self.flags] + [ctypes.byref(self.last)]
        t = self.t
        for _ in range(m):
            self.bi[0] = self.current(t)
            if set_(comp, self.vri, one, self.bi, one):
                raise RuntimeError("fmi3SetFloat64 failed")
            tt.value = t
            if step_(comp, tt, h, yes, *p):
                raise RuntimeError("fmi3DoStep failed")
            if get_(comp, self.vro, two, self.bo, nout):
                raise RuntimeError("fmi3GetFloat64 failed")
            t += 1.0
        self.t = t

    def close(self):
        import shutil

        self.s.terminate()
        self.s.freeInstance()
        shutil.rmtree(self.unzip, ignore_errors=True)


def _interleaved(loops: dict, n: int, rounds: int) -> tuple[dict, dict]:
    """Best mean wall and CPU seconds per step of each loop (they take turns in every
    round). The CPU time leaves out the time the process waited for a core."""
    best = dict.fromkeys(loops, float("inf"))
    best_cpu = dict.fromkeys(loops, float("inf"))
    for fn in loops.values():
        fn(min(n, 200))  # warm up
    for _ in range(rounds):
        for name, fn in loops.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn(n)
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
            best_cpu[name] = min(best_cpu[name], (time.process_time() - c0) / n)
    return best, best_cpu


def run(print_fn=print, n_steps: int = 3000, rounds: int = 5) -> dict:
    """Run the pack plant benchmark; print ``name: value unit`` lines; return the figures."""
    from cosim.build import build_fmu, build_pack_fmu
    from cosim.pack import PackArrangement

    arr = PackArrangement.parse(ARRANGEMENT)
    path = build_pack_fmu(arr.name, "3.0")
    cell = build_fmu("battery", "3.0")
    loops = {
        "pack": _MasterLoop(path, CHARGER_PORTS),
        "all": _MasterLoop(path),
        "coupled": _MasterLoop(path, {**CHARGER_PORTS, "start": {"G_neighbour": 0.5}}),
        "raw": _RawLoop(path),
        "cell": _MasterLoop(cell, {"inputs": ("I", "f"), "outputs": ("V_t", "T", "SOC")}, n_parallel=1),
    }
    try:
        best, cpu = _interleaved(loops, n_steps, rounds)
    finally:
        for loop in loops.values():
            loop.close()
    n = arr.n_cells
    out = {
        "pack_plant_cell_steps_per_s": n / best["pack"],
        "pack_plant_cell_steps_per_cpu_s": n / cpu["pack"],
        "pack_plant_all_ports_cell_steps_per_s": n / best["all"],
        "pack_plant_coupled_cell_steps_per_s": n / best["coupled"],
        "pack_plant_step_us": best["pack"] * 1e6,
        "pack_doStep_us": best["raw"] * 1e6,
        "cell_plant_step_us": best["cell"] * 1e6,
        "pack_plant_vs_cells_ratio": best["pack"] / (n * best["cell"]),
    }
    units = {k: ("us" if k.endswith("_us") else "1/s" if "_per_" in k and k.endswith("s") else "")
             for k in out}
    for k, v in out.items():
        print_fn(f"{k}: {v:.4g} {units[k]}".rstrip())
    return out


if __name__ == "__main__":
    run()
