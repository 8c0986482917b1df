"""Cost of one 1 s doStep of the plant FMU, through raw ctypes and through fmpy.

Prints one figure per line as ``name: value unit``. Both paths are measured in the same
run on the same instance type, so their ratio is meaningful on a shared machine.
"""
from __future__ import annotations

import ctypes
import shutil
import time

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def _best_of(fn, n: int, repeats: int = 5) -> float:
    """Smallest mean time per call [s] over a few repeats (the least disturbed one)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def run(print_fn=print, n_steps: int = 20000) -> dict:
    from cosim.build import build_fmu

    path = build_fmu("battery", "2.0")
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    slaves = []
    try:
        def new_slave():
            s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=f"bench{len(slaves)}")
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            s.setReal([vr["I"]], [0.0])  # rest: the run never leaves the SOC window
            slaves.append(s)
            return s

        fmpy_slave = new_slave()
        clock = {"t": 0.0}

        def fmpy_steps(n):
            t = clock["t"]
            for _ in range(n):
                fmpy_slave.doStep(currentCommunicationPoint=t, communicationStepSize=1.0)
                t += 1.0
            clock["t"] = t

        raw_slave = new_slave()
        do_step = raw_slave.dll.fmi2DoStep
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        do_step.restype = ctypes.c_int
        comp = raw_slave.component
        raw_clock = {"t": 0.0}

        def ctypes_steps(n):
            t = raw_clock["t"]
            for _ in range(n):
                do_step(comp, t, 1.0, 1)
                t += 1.0
            raw_clock["t"] = t

        def empty_loop(n):
            t = 0.0
            for _ in range(n):
                t += 1.0

        loop = _best_of(empty_loop, n_steps)
        raw = _best_of(ctypes_steps, n_steps)
        wrapped = _best_of(fmpy_steps, n_steps)
        figures = {
            "plant_doStep_ctypes_us": (raw - loop) * 1e6,
            "plant_doStep_fmpy_us": (wrapped - loop) * 1e6,
        }
        figures["plant_fmpy_vs_ctypes_ratio"] = figures["plant_doStep_fmpy_us"] / figures["plant_doStep_ctypes_us"]
    finally:
        for s in slaves:
            s.terminate()
            s.fmi2FreeInstance(s.component)
        shutil.rmtree(unzip, ignore_errors=True)
    print_fn(f"plant_doStep_ctypes_us: {figures['plant_doStep_ctypes_us']:.3f} us")
    print_fn(f"plant_doStep_fmpy_us: {figures['plant_doStep_fmpy_us']:.3f} us")
    print_fn(f"plant_fmpy_vs_ctypes_ratio: {figures['plant_fmpy_vs_ctypes_ratio']:.2f}")
    return figures


if __name__ == "__main__":
    run()
