"""Benchmark of the control and estimation blocks (issue 4).

``run(print_fn=print) -> dict`` prints ``name: value unit`` lines and returns the values.
Per-step costs are the best of several repetitions (wall-clock on this machine):

* each block's ``step`` alone, on recorded inputs of a closed-loop LQ charge, and the
  :class:`~cosim.control.ChargeController` stack compiled (``stack_us_per_step``,
  :mod:`cosim.compiled`; ``stack_compiled`` 1 if it is) and its Python source run
  uncompiled (``stack_python_us_per_step``, measured in a process with
  ``COSIM_PURE_PYTHON=1``; ratio ``stack_kernel_speedup``);
* the whole closed loop through the master: plant FMU + estimator + observer + decision
  maker + LQ + recorder, (a) as the one-block :class:`~cosim.control.ChargeController`
  stack (``closed_loop_us_per_step``) and (b) as five separate blocks wired by the
  master (``closed_loop_blocks_us_per_step``), over the charging window 0.6 -> ~0.95;
* the baseline of issue 15, measured in the same rounds (interleaved with the closed
  loop, so that a burst of load on a shared machine hits both): fmpy's ``FMU2Slave``
  loop on the same plant FMU with the same ports (set I, T_inf, f, DOD; doStep 1 s; get
  V_t, T, SOC), plant only (``fmpy_plant_loop_us_per_step``), and
  ``closed_loop_vs_fmpy_ratio`` = closed_loop_us_per_step / fmpy_plant_loop_us_per_step
  (target <= 0.6);
* the limiter's cost per tick (``limiter_us_per_tick``: :class:`~cosim.control.CurrentLimiter`'s
  charge bound, model part and measured-trend look-ahead, on the same inputs);
* the discrete sliding-mode chatter (T_hat ripple, f_hat ripple) of the naive 1 Hz sign
  law, the sign law with 20 internal substeps and the boundary layer;
* the LQ / CCCV charge times 0.65 -> 0.9 on the plant FMU.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cosim.control import (
    DEFAULT_MODEL,
    CCCVCharger,
    ChargeController,
    CurrentLimiter,
    DecisionMaker,
    FaultTolerantController,
    GainTable,
    LQCharger,
    LQDesign,
)
from cosim.control.stack import SEPARATE_BLOCKS_WIRING
from cosim.estimation import SlidingModeFaultObserver, StateEstimator

M = DEFAULT_MODEL
REPEAT = 5


def _fmu_path() -> str:
    p = Path(__file__).resolve().parents[1] / "fmus" / "Battery.fmu"
    if not p.exists():
        from cosim import build
        return str(build.ensure_fmus()["2.0"])
    return str(p)


def _best_us(fn, n, repeat=REPEAT):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def _record_inputs(table, n=900):
    """(I, V_t, T) of a closed-loop LQ charge on a simple exact-discretisation plant."""
    soc, v_c, T = 0.6, 0.0, M.T_ambient
    a, b = M.rc_factors(1.0)
    ctrl = ChargeController(table=table)
    I = 0.0
    rng = np.random.default_rng(0)
    ctrl.start(0.0, (0.0, M.ocv(soc), T))
    us = []
    for k in range(n):
        V = M.ocv(soc) - v_c - I * M.R0 + 1e-3 * rng.standard_normal()
        u = (I, V, T + 0.1 * rng.standard_normal())
        us.append(u)
        I_cmd = ctrl.step(float(k), 1.0, u)[0]
        q = I_cmd * (v_c + I_cmd * M.R0) - I_cmd * T * M.mu(soc)
        T += (-M.hA * (T - M.T_ambient) + q) / M.mCp
        soc -= M.theta0 * I_cmd
        v_c = a * v_c + b * I_cmd
        I = I_cmd
    return us


def _stack_us(table, us) -> float:
    """The stack's cost per step [us] on recorded inputs (construction and start
    included, as for the blocks)."""
    def go():
        b = ChargeController(table=table)
        b.start(0.0, us[0])
        for k in range(len(us)):
            b.step(float(k), 1.0, us[k])
    return _best_us(go, len(us))


def _stack_python_us() -> float:
    """``_stack_us`` of the uncompiled stack: the stack is compiled or not per process
    (:mod:`cosim.compiled`), so it is measured in a process with COSIM_PURE_PYTHON=1."""
    env = dict(os.environ, COSIM_PURE_PYTHON="1")
    out = subprocess.run([sys.executable, __file__, "stack_us_per_step"], env=env,
                         capture_output=True, text=True, timeout=600, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"the uncompiled stack's benchmark failed:\n{out.stderr}")
    return float(out.stdout.split()[-1])


def _system(path, table, separate: bool):
    from cosim.fmu import FmuBlock
    from cosim.master import System

    s = System(1.0)
    s.add(FmuBlock("plant", path, inputs=["I", "T_inf", "f", "DOD"], outputs=["V_t", "T", "SOC"],
                   start={"SOC": 0.6}))
    if not separate:
        s.add(ChargeController("charger", table=table))
        for a, b in [("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"),
                     ("charger.I_cmd", "charger.I"), ("charger.I_cmd", "plant.I"),
                     ("charger.T_inf_cmd", "plant.T_inf")]:
            s.connect(a, b)
        return s
    s.add(StateEstimator("est"))
    s.add(SlidingModeFaultObserver("obs"))
    s.add(DecisionMaker("dec"))
    s.add(LQCharger("lq", table=table))
    for a, b in SEPARATE_BLOCKS_WIRING:
        s.connect(a, b)
    return s


CLOSED_LOOP_T_END = 800.0  # s: the charge 0.6 -> ~0.95 of the closed-loop figures


class _FmpyPlantLoop:
    """The baseline: fmpy's FMU2Slave on the plant FMU with the closed loop's plant ports
    (4 inputs set, one doStep, 3 outputs read per step), at rest (I = 0)."""

    INPUTS = ("I", "T_inf", "f", "DOD")
    OUTPUTS = ("V_t", "T", "SOC")

    def __init__(self, path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.vin = [vr[n_] for n_ in self.INPUTS]
        self.vout = [vr[n_] for n_ in self.OUTPUTS]
        self.values = [0.0, M.T_ambient, 0.0, 0.5]
        self.unzip = extract(path)
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName="fmpy_baseline")
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()
        self.t = 0.0

    def seconds(self, m: int) -> float:
        """Wall time [s] of m steps."""
        s, vin, vout, values = self.slave, self.vin, self.vout, self.values
        t = self.t
        t0 = time.perf_counter()
        for _ in range(m):
            s.setReal(vin, values)
            s.doStep(t, 1.0)
            s.getReal(vout)
            t += 1.0
        dt = time.perf_counter() - t0
        self.t = t
        return dt

    def close(self):
        import shutil

        self.slave.terminate()
        self.slave.freeInstance()
        shutil.rmtree(self.unzip, ignore_errors=True)


def _closed_loop_seconds(path, table, separate, t_end=CLOSED_LOOP_T_END) -> float:
    """Wall time [s] of the closed loop's ticks 1 .. t_end (FMU loading, instantiation
    and tick 0 excluded; the run's own set-up and finish included)."""
    s = _system(path, table, separate)
    s.run(1.0, progress=False, finish=False)  # load, instantiate, initialise, tick 0
    t0 = time.perf_counter()
    r = s.run(t_end, progress=False)
    dt = time.perf_counter() - t0
    assert r.final("plant.SOC") > 0.9  # the loop really charged
    # the FMU's folder is removed in the background after close, the counterpart of its
    # extraction at load (excluded above): wait for it, so that it does not overlap the
    # next measurement
    from cosim.fmu import extracted
    extracted.wait()
    return dt


def _closed_loop_figures(path, table, rounds=2 * REPEAT) -> dict:
    """Best per-step cost [us] of the stack and separate-block closed loops and of the
    fmpy plant-only baseline, measured in interleaved rounds."""
    n = CLOSED_LOOP_T_END - 1.0
    base = _FmpyPlantLoop(path)
    best = {"stack": np.inf, "blocks": np.inf, "fmpy": np.inf}
    try:
        base.seconds(200)  # warm up
        for _ in range(rounds):
            best["stack"] = min(best["stack"], _closed_loop_seconds(path, table, False))
            best["fmpy"] = min(best["fmpy"], base.seconds(int(n)))
            best["blocks"] = min(best["blocks"], _closed_loop_seconds(path, table, True))
    finally:
        base.close()
    return {k: v / n * 1e6 for k, v in best.items()}


def _chatter():
    """Open-loop observer under a 1.5 A charge with a 3 W fault (no noise)."""
    out = {}
    for name, kw in (("sign_1hz", dict(method="sign", n_sub=1)),
                     ("sign_20sub", dict(method="sign", n_sub=20)),
                     ("boundary_layer", dict(method="boundary_layer"))):
        obs = SlidingModeFaultObserver(**kw)
        soc, v_c, T = 0.6, 0.0, M.T_ambient
        a, b = M.rc_factors(1.0)
        obs.start(0.0, (0.0, 0.0, T))
        eT, fh = [], []
        I = -1.5
        for k in range(1500):
            V = M.ocv(soc) - v_c - I * M.R0
            obs.step(float(k), 1.0, (I, V, T, M.T_ambient, soc))
            for _ in range(10):  # plant: Euler substeps of Eq. (7)
                q = I * (v_c + I * M.R0) - I * T * M.mu(soc) + 3.0
                T += 0.1 * (-M.hA * (T - M.T_ambient) + q) / M.mCp
            soc -= M.theta0 * I
            v_c = a * v_c + b * I
            if k >= 600:
                eT.append(obs.T_hat - T)
                fh.append(obs.f_hat)
        out[name] = (float(np.ptp(eT)) / 2.0, float(np.ptp(fh)) / 2.0, float(np.mean(fh)))
    return out


def run(print_fn=print) -> dict:
    res: dict[str, float] = {}

    def emit(name, value, unit):
        res[name] = float(value)
        print_fn(f"{name}: {value:.4g} {unit}")

    t0 = time.perf_counter()
    table = GainTable(LQDesign(M))
    emit("lq_gain_table_build_s", time.perf_counter() - t0, "s")
    sl = table.slice(M.theta0, 0.5, 0.98)
    x = (0.6 - 0.98, 0.0, M.theta0, M.R0)
    emit("lq_plan_us", _best_us(lambda: [sl.plan(x, 298.15) for _ in range(200)], 200), "us")

    us = _record_inputs(table)
    n = len(us)
    soc_seq = [0.6 + 0.0004 * k for k in range(n)]

    def blk(make, args):
        def go():
            b = make()
            b.start(0.0, us[0])
            for k in range(n):
                b.step(float(k), 1.0, args(k))
        return _best_us(go, n)

    emit("estimator_us_per_step", blk(StateEstimator, lambda k: us[k][:2]), "us")
    emit("observer_boundary_layer_us_per_step",
         blk(SlidingModeFaultObserver, lambda k: (us[k][0], us[k][1], us[k][2], 298.15, soc_seq[k])),
         "us")
    emit("observer_sign_20sub_us_per_step",
         blk(lambda: SlidingModeFaultObserver(method="sign", n_sub=20),
             lambda k: (us[k][0], us[k][1], us[k][2], 298.15, soc_seq[k])), "us")
    emit("decision_us_per_step", blk(DecisionMaker, lambda k: (0.1,)), "us")
    emit("lq_us_per_step", blk(lambda: LQCharger(table=table),
                               lambda k: (us[k][0], us[k][1], us[k][2], soc_seq[k], -0.01,
                                          M.theta0, M.R0)), "us")
    emit("cccv_us_per_step", blk(CCCVCharger, lambda k: (us[k][0], us[k][1], us[k][2], soc_seq[k])),
         "us")
    emit("mode2_us_per_step", blk(FaultTolerantController,
                                  lambda k: (us[k][0], us[k][1], us[k][2], 0.8, -0.01, M.theta0,
                                             M.R0, 3.0)), "us")
    # the voltage/current/temperature limiter of every command (cosim/control/limits.py):
    # model bound + measured-trend look-ahead, per tick (compiled where the stack is)
    def limiter_go():
        lim = CurrentLimiter(M)
        for k in range(n):
            I, V, T = us[k]
            lim.charge_bound(I, V, T, soc_seq[k], -0.01, M.theta0, M.R0)
    emit("limiter_us_per_tick", _best_us(limiter_go, n), "us")
    emit("stack_compiled", 1.0 if ChargeController(table=table).compiled else 0.0, "")
    emit("stack_us_per_step", _stack_us(table, us), "us")
    # the same stack's Python source, uncompiled: the reference
    py_us = _stack_python_us()
    emit("stack_python_us_per_step", py_us, "us")
    emit("stack_kernel_speedup", py_us / res["stack_us_per_step"], "")

    try:
        cl = _closed_loop_figures(_fmu_path(), table)
        emit("closed_loop_us_per_step", cl["stack"], "us")
        emit("closed_loop_blocks_us_per_step", cl["blocks"], "us")
        emit("fmpy_plant_loop_us_per_step", cl["fmpy"], "us")
        emit("closed_loop_vs_fmpy_ratio", cl["stack"] / cl["fmpy"], "")
    except Exception as e:  # noqa: BLE001 - the FMU may be unavailable; say so
        print_fn(f"closed_loop_us_per_step: unavailable ({type(e).__name__}: {e})")

    for name, (a_T, a_f, mean) in _chatter().items():
        emit(f"chatter_T_hat_{name}", a_T, "K")
        emit(f"ripple_f_hat_{name}", a_f, "W")
        emit(f"mean_f_hat_{name}", mean, "W")
    return res


if __name__ == "__main__":
    if sys.argv[1:] == ["stack_us_per_step"]:  # one figure, for _stack_python_us
        gains = GainTable(LQDesign(M))
        print(_stack_us(gains, _record_inputs(gains)))
    else:
        run()
