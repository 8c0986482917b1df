"""Per-step cost of the controller FMU (native binary + Python worker) beside the Python block.

All figures on the same sequence of measurements (I, V_t, T of a 600 s closed-loop LQ
charge of the plant FMU by the Python block, repeated ``REPEAT`` times one after the
other: 12000 samples), best of several rounds (the machine is shared):

* ``controller_block_us_per_step``: :class:`cosim.control.ChargeController`'s ``step``
  called directly - the Python stack's own cost;
* ``controller_fmu_us_per_step_master``: the controller FMU in this project's master
  (``controller_block``, fed by a source block replaying the measurements), minus the
  same System without a controller; ``controller_block_us_per_step_master``: the same
  with the Python block; ``controller_fmu_overhead_us_master``: their difference (the
  C glue, two shared-memory round trips per step - SAMPLE at the output read and STEP -
  and the worker's marshalling); ``controller_fmu_roundtrip_us``: one shared-memory round
  trip alone (SAMPLE of an already sampled point: two semaphore hand-overs, the worker's
  copying in and out);
* ``controller_fmu_us_per_step_fmusim``: the FMU in a C host - since the Reference FMUs'
  fmusim left the shared folder, this project's own ``cosim-host`` (models/host, under
  ``env -i``; the figure keeps its name) - from the wall time of a long and a short run
  (the difference removes the start); it includes the host's own work per step (finding
  the input row in the CSV, interpolating, writing the output CSV);
  ``controller_fmu_start_s_fmusim``: the short run (starting the worker, importing numpy,
  scipy and the stack, building the LQ gain table, 10 steps).

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
N_MEAS = 600
REPEAT = 20


def _record(table):
    from cosim.build import ensure_fmus
    from cosim.control import ChargeController
    from cosim.fmu import FmuBlock
    from cosim.master import System

    class Recording(ChargeController):
        def step(self, t, dt, u):
            seen.append((t, *u))
            return super().step(t, dt, u)

    seen = []
    s = System(1.0)
    s.add(FmuBlock("plant", str(ensure_fmus()["2.0"]), inputs=["I", "T_inf"], outputs=["V_t", "T"],
                   start={"SOC": 0.6}))
    s.add(Recording("charger", table=table))
    for a, b in [("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"), ("charger.I_cmd", "charger.I"),
                 ("charger.I_cmd", "plant.I"), ("charger.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    s.run(float(N_MEAS - 1))
    rows = np.tile(np.array(seen), (REPEAT, 1))
    rows[:, 0] = np.arange(len(rows), dtype=float)
    return rows


def _block_us(rows, table, rounds=3):
    from cosim.control import ChargeController

    data = [(float(r[0]), (float(r[1]), float(r[2]), float(r[3]))) for r in rows]  # as the master passes them
    best = np.inf
    for _ in range(rounds):
        c = ChargeController("charger", table=table)
        c.start(data[0][0], data[0][1])
        t0 = time.perf_counter()
        for t, u in data:
            c.step(t, 1.0, u)
        best = min(best, (time.perf_counter() - t0) / len(data))
    return best * 1e6


def _roundtrip_us(fmu, n=20000, rounds=3):
    """One SAMPLE round trip between the binary and the worker: fmi2SetReal of a changed
    input + fmi2GetReal of the outputs at a communication point already sampled (the
    stack returns at once), minus the same calls with an unchanged input (answered from
    the binary's copy, no round trip)."""
    import ctypes

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.setReal([vr["I"], vr["V_t"], vr["T"]], [-1.0, 3.3, 298.15])
    s.getReal([vr["I_cmd"]])
    set_real, get_real, comp = s.dll.fmi2SetReal, s.dll.fmi2GetReal, s.component
    vin = (ctypes.c_uint * 1)(vr["I"])
    vout = (ctypes.c_uint * 4)(*(vr[k] for k in ("I_cmd", "T_inf_cmd", "mode", "f_hat")))
    one, four = ctypes.c_size_t(1), ctypes.c_size_t(4)
    x, y = (ctypes.c_double * 1)(-1.0), (ctypes.c_double * 4)()
    best = {True: np.inf, False: np.inf}
    try:
        for _ in range(rounds):
            for changed in (True, False):
                t0 = time.perf_counter()
                for k in range(n):
                    x[0] = -1.0 - 1e-9 * (k & 1) if changed else -1.0
                    set_real(comp, vin, one, x)
                    get_real(comp, vout, four, y)
                best[changed] = min(best[changed], (time.perf_counter() - t0) / n)
    finally:
        s.terminate()
        s.freeInstance()
    return (best[True] - best[False]) * 1e6


class _Replay:
    """A System: a source replaying the measurements, and optionally a controller;
    started (the worker, the gain table) outside the timing."""

    def __init__(self, rows, controller):
        from cosim.blocks import Function
        from cosim.master import System

        n = len(rows)
        data = [tuple(float(x) for x in r[1:]) for r in rows]
        s = System(1.0)
        s.add(Function("meas", lambda t: data[min(int(t), n - 1)], outputs=("I", "V_t", "T")))
        if controller is not None:
            s.add(controller)
            for v in ("I", "V_t", "T"):
                s.connect(f"meas.{v}", f"charger.{v}")
        self.n = n
        s.run(1.0, finish=False)
        self.system = s

    def __call__(self):
        """Wall time per step [s] of the rest of the sequence."""
        t0 = time.perf_counter()
        self.system.run(float(self.n - 1), finish=False)
        return (time.perf_counter() - t0) / (self.n - 2)

    def close(self):
        self.system.close()


def _master_us(rows, table, fmu, rounds=3):
    from cosim.control import ChargeController
    from cosim.exchange.controller_fmu import controller_block

    make = {"none": lambda: None, "block": lambda: ChargeController("charger", table=table),
            "fmu": lambda: controller_block(fmu)}
    best = dict.fromkeys(make, np.inf)
    for _ in range(rounds):  # the loops take turns in every round
        for k, controller in make.items():
            loop = _Replay(rows, controller())
            try:
                best[k] = min(best[k], loop())
            finally:
                loop.close()
    return {k: v * 1e6 for k, v in best.items()}


def _host_tool() -> Path | None:
    """The project's C host (built now if needed; None without a C compiler)."""
    from cosim.build import BuildError
    from cosim.fmu.host import build_host

    try:
        return build_host()
    except BuildError:
        return None


def _host_s(tool, fmu_dir, inputs, stop, out):
    """Wall time [s] of one Co-Simulation run of the extracted FMU in the C host."""
    from cosim.fmu.host import host_command

    cmd = ["env", "-i", "PATH=/usr/local/bin:/usr/bin:/bin",
           *host_command(tool, fmu_dir, interface="cs", stop_time=float(stop), step=1.0, input_file=inputs,
                         output_file=out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"cosim-host exit {proc.returncode}: {proc.stdout}{proc.stderr}")
    return wall


def run(print_fn=print, rounds: int = 3) -> dict:
    """Run the benchmark; print ``name: value unit`` lines; return the figures."""
    from cosim.control import DEFAULT_MODEL, GainTable, LQDesign
    from cosim.exchange.controller_fmu import export_controller

    table = GainTable(LQDesign(DEFAULT_MODEL))
    rows = _record(table)
    out, units = {}, {}

    def emit(name, value, unit):
        out[name], units[name] = value, unit
        print_fn(f"{name}: {value:.4g} {unit}")

    emit("controller_block_us_per_step", _block_us(rows, table), "us")
    with tempfile.TemporaryDirectory(prefix="bench_ctrlfmu_") as tmp:
        tmp = Path(tmp)
        fmu = export_controller(tmp / "ChargeController.fmu", 2)
        m = _master_us(rows, table, fmu)
        emit("controller_fmu_us_per_step_master", m["fmu"] - m["none"], "us")
        emit("controller_block_us_per_step_master", m["block"] - m["none"], "us")
        emit("controller_fmu_overhead_us_master", m["fmu"] - m["block"], "us")
        emit("controller_fmu_roundtrip_us", _roundtrip_us(fmu), "us")
        tool = _host_tool()
        if tool is None:
            print_fn("controller_fmu_us_per_step_fmusim: unavailable (cosim-host cannot be built: no C compiler)")
            return out
        from cosim.fmu.host import extract

        fmu_dir = extract(fmu, tmp / "fmu")
        inputs = tmp / "in.csv"
        with open(inputs, "w") as f:
            f.write("time,I,V_t,T\n")
            for r in rows:
                f.write(",".join(repr(float(x)) for x in r) + "\n")
        short, long_ = 10, len(rows) - 1
        best_short = best_long = np.inf
        for _ in range(rounds):
            best_short = min(best_short, _host_s(tool, fmu_dir, inputs, short, tmp / "o.csv"))
            best_long = min(best_long, _host_s(tool, fmu_dir, inputs, long_, tmp / "o.csv"))
        emit("controller_fmu_us_per_step_fmusim", (best_long - best_short) / (long_ - short) * 1e6, "us")
        emit("controller_fmu_start_s_fmusim", best_short, "s")
    return out


if __name__ == "__main__":
    run()
