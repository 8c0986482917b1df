"""Per-step cost of the co-simulation master against a hand-written fmpy loop.

All figures are measured in one run on the same machine (best of several repeats):

* ``fmpy_loop_us``: fmpy ``FMU2Slave`` loop on the plant FMU doing set 3 inputs
  (setReal), doStep(1 s), get 4 outputs (getReal) -- the baseline;
* ``ctypes_floor_us``: the same three FMI calls through raw ctypes on preallocated
  buffers (the floor any Python master pays);
* ``master_plant_us``: ``System`` with the plant FMU alone (the same 3 inputs and 4
  outputs as ports), recording all 7 port signals and time at every step;
* ``master_plant_norec_us``: the same with recording decimated away (one row per 1e6);
* ``master_vs_fmpy_ratio``: master_plant_us / fmpy_loop_us (target <= 0.35);
* ``extra_block_us``: added cost per step of each trivial Python block (a feedthrough
  pass-through chained to the plant output), from plant + 10 blocks vs plant alone;
* ``recorder_bytes_per_sample`` and ``recorder_growth``: recorder memory per recorded
  sample (3 signals and time), and the peak memory that more recorded samples add to a
  run and the first read of its result, per byte of those samples (1 = the samples are
  held once and reading them copies nothing; target 1);
* ``me_plant_us``: the plant as Model Exchange FMU integrated by the block (for scale).

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import ctypes
import shutil
import time

from cosim.blocks import Block

INPUTS = ("I", "T_inf", "f")
OUTPUTS = ("V_t", "T", "SOC", "V_c")


def _plant_path():
    from cosim.build import build_fmu

    return str(build_fmu("battery", "2.0"))


class _FmpyLoops:
    """The baseline loops on two plant instances: fmpy's FMU2Slave wrapper and raw ctypes."""

    def __init__(self, path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.vin = [vr[n_] for n_ in INPUTS]
        self.vout = [vr[n_] for n_ in OUTPUTS]
        self.values = [0.0, 298.15, 0.0]  # rest: the cell never leaves its SOC window
        self.unzip = extract(path)
        self.slaves = []
        for i in range(2):
            s = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"bench{i}")
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            self.slaves.append(s)
        self.t_fmpy = 0.0
        r = self.slaves[1]
        lib = r.dll
        self.set_real = lib._FuncPtr(("fmi2SetReal", lib))
        self.do_step = lib._FuncPtr(("fmi2DoStep", lib))
        self.get_real = lib._FuncPtr(("fmi2GetReal", lib))
        self.comp = ctypes.c_void_p(r.component)
        self.vri = (ctypes.c_uint * 3)(*self.vin)
        self.vro = (ctypes.c_uint * 4)(*self.vout)
        self.bi = (ctypes.c_double * 3)(*self.values)
        self.bo = (ctypes.c_double * 4)()
        self.t_raw = 0.0

    def fmpy(self, m):
        s, vin, vout, values = self.slaves[0], self.vin, self.vout, self.values
        t = self.t_fmpy
        for _ in range(m):
            s.setReal(vin, values)
            s.doStep(t, 1.0)
            s.getReal(vout)
            t += 1.0
        self.t_fmpy = t

    def raw(self, m):
        set_real, do_step, get_real = self.set_real, self.do_step, self.get_real
        comp, vri, vro, bi, bo = self.comp, self.vri, self.vro, self.bi, self.bo
        n3, n4, hh, tt = ctypes.c_size_t(3), ctypes.c_size_t(4), ctypes.c_double(1.0), ctypes.c_double(0.0)
        t = self.t_raw
        for _ in range(m):
            if set_real(comp, vri, n3, bi):
                raise RuntimeError("fmi2SetReal failed")
            tt.value = t
            if do_step(comp, tt, hh, 1):
                raise RuntimeError("fmi2DoStep failed")
            if get_real(comp, vro, n4, bo):
                raise RuntimeError("fmi2GetReal failed")
            t += 1.0
        self.t_raw = t

    def close(self):
        for s_ in self.slaves:
            s_.terminate()
            s_.freeInstance()
        shutil.rmtree(self.unzip, ignore_errors=True)


class _Pass(Block):
    """Trivial feedthrough Python block: y = x."""

    inputs = ("x",)
    outputs = ("y",)
    feedthrough = True

    def step(self, t, dt, u):
        return (u[0],)


class _MasterLoop:
    """A System with the plant (+ ``n_extra`` pass blocks) that runs ``m`` more steps per call."""

    def __init__(self, path, n_extra=0, record=None, every=1, interface="cs"):
        from cosim.fmu import FmuBlock
        from cosim.master import System

        s = System(1.0)
        s.add(FmuBlock("plant", path, inputs=INPUTS, outputs=OUTPUTS, interface=interface,
                       start={"I": 0.0, "T_inf": 298.15, "f": 0.0}))
        prev = "plant.V_t"
        for i in range(n_extra):
            s.add(_Pass(f"p{i}"))
            s.connect(prev, f"p{i}.x")
            prev = f"p{i}.y"
        if record is not None:
            s.record(record, every=every)
        self.t = 10.0
        s.run(self.t, finish=False)  # initialization outside the timing
        self.system = s

    def __call__(self, m):
        self.t += m
        self.system.run(self.t, finish=False)

    def close(self):
        self.system.close()


def _interleaved(loops: dict, n: int, rounds: int) -> dict:
    """Best mean seconds per step of each loop; the loops take turns in every round, so a
    burst of load on a shared machine hits all of them alike."""
    best = dict.fromkeys(loops, float("inf"))
    for fn in loops.values():
        fn(min(n, 1000))  # warm up
    for _ in range(rounds):
        for name, fn in loops.items():
            t0 = time.perf_counter()
            fn(n)
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
    return best


def _recorder_memory(path, n, record):
    """A run of ``n`` ticks of the plant alone recording ``record`` (None: every signal),
    then the first reads of its result (one signal, then the structured array): the peak
    memory traced meanwhile [B] (tracemalloc: Python objects and numpy data), the bytes
    the recorder holds afterwards, and the number of samples."""
    import gc
    import tracemalloc

    from cosim.fmu import FmuBlock
    from cosim.master import System

    s = System(1.0)
    s.add(FmuBlock("plant", path, inputs=INPUTS, outputs=OUTPUTS))
    if record is not None:
        s.record(record)
    gc.collect()
    gc.disable()  # no collection of earlier garbage inside the measurement
    tracemalloc.start()
    try:
        r = s.run(float(n - 1))
        col = r["plant.SOC"]
        assert col[-1] == col[-1]  # read
        assert len(r.signals) == n
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        gc.enable()
    return peak, r._recorder.nbytes(), len(r)


def _recorder_figures(path, n=20000):
    """``recorder_bytes_per_sample`` (a selection of 3 signals) and ``recorder_growth``:
    the peak memory that n more recorded ticks add to a run and the first read of its
    result, per byte of the samples they add (1: one copy, never more; the old chunked
    recorder, which concatenated on the first read, gave 2). The worse of every signal
    recorded and a selection (whose fixed row buffer cancels out)."""
    growth = []
    for record in (None, ["plant.V_t", "plant.T", "plant.SOC"]):
        _recorder_memory(path, 1000, record)  # warm up: the tick loop's code is compiled
        p1, b1, _ = _recorder_memory(path, n, record)
        p2, b2, n2 = _recorder_memory(path, 2 * n, record)
        growth.append((p2 - p1) / (b2 - b1))
    return b2 / n2, max(growth)


def run(print_fn=print, n_steps: int = 40000, rounds: int = 7) -> dict:
    """Run the master benchmarks; print ``name: value unit`` lines; return the figures."""
    path = _plant_path()
    sel = [f"plant.{o}" for o in OUTPUTS]
    base = _FmpyLoops(path)
    loops = {
        "fmpy": base.fmpy, "raw": base.raw,
        "master": _MasterLoop(path),
        "norec": _MasterLoop(path, record=["plant.SOC"], every=10**6),
        "base": _MasterLoop(path, record=sel),
        "extra": _MasterLoop(path, n_extra=10, record=sel),
    }
    try:
        best = _interleaved(loops, n_steps, rounds)
        me = _MasterLoop(path, interface="me")
        me_s = _interleaved({"me": me}, max(200, n_steps // 50), 2)["me"]
        me.close()
    finally:
        base.close()
        for k in ("master", "norec", "base", "extra"):
            loops[k].close()
    fmpy_s, raw_s, master_s = best["fmpy"], best["raw"], best["master"]
    master_norec_s, base_s, extra_s = best["norec"], best["base"], best["extra"]
    per_sample, growth = _recorder_figures(path)
    out = {
        "fmpy_loop_us": fmpy_s * 1e6,
        "ctypes_floor_us": raw_s * 1e6,
        "master_plant_us": master_s * 1e6,
        "master_plant_norec_us": master_norec_s * 1e6,
        "master_vs_fmpy_ratio": master_s / fmpy_s,
        "master_vs_ctypes_ratio": master_s / raw_s,
        "extra_block_us": (extra_s - base_s) / 10 * 1e6,
        "recorder_bytes_per_sample": per_sample,
        "recorder_growth": growth,
        "me_plant_us": me_s * 1e6,
    }
    units = {"fmpy_loop_us": "us", "ctypes_floor_us": "us", "master_plant_us": "us",
             "master_plant_norec_us": "us", "master_vs_fmpy_ratio": "", "master_vs_ctypes_ratio": "",
             "extra_block_us": "us", "recorder_bytes_per_sample": "B", "recorder_growth": "",
             "me_plant_us": "us"}
    for k, v in out.items():
        print_fn(f"{k}: {v:.4g} {units[k]}".rstrip())
    return out


if __name__ == "__main__":
    run()
