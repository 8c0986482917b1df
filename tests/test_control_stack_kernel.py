"""The compiled controller stack gives the same results to the last bit as its Python
source run uncompiled (:mod:`cosim.compiled`; "Same results to the last bit").

Every case runs the same thing twice: in this process, where the stack is compiled
(estimator update of both branches, decision, LQ command with its gain lookup and charge
bound, observer advance, Mode 2 and CCCV through the compiled stack), and in a worker
process with ``COSIM_PURE_PYTHON=1`` (``tests/_pure.py``), where the same ``.py`` files
run in the interpreter. It compares the outputs of every tick, the inputs, the error
raised, the values read mid-run and the final internal states bit for bit (``float64``
bytes, NaNs included). The compiled side is skipped, with the reason, only where the
stack cannot be compiled (the last test requires it wherever a C compiler and the
Python headers exist).

The plants are synthetic (the controller model's own equations, exact RC
discretisation, Euler thermal step) except in the closed loop through the master, which
uses the project's plant FMU.
"""
from __future__ import annotations

import functools
import math
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cosim import compiled
from cosim.control import (
    DEFAULT_MODEL,
    CellModel,
    ChargeController,
    GainTable,
    LQDesign,
)

M = DEFAULT_MODEL
OUTPUTS = ChargeController.outputs
DATA = Path(__file__).resolve().parents[1] / "cosim" / "data"
#: shipped cell files (the project's LFP cell, a foreign NMC811 cell)
CELLS = {"nmc811": DATA / "nmc811_lgm50_5ah.toml", "lfp": DATA / "lfp_1p1ah.toml"}
#: synthetic sensors: the project's 1 mV / 0.1 K noise (cosim.scenarios.faults)
SIGMA_V, SIGMA_T = 1e-3, 0.1


def _skip_if_not_compiled():
    """The compiled side needs a stack that can be compiled here; skip (saying why) if not."""
    if not compiled.available():
        pytest.skip(f"the compiled stack is unavailable: {compiled.unavailable_reason()}")


# ---- bit-exact comparison ----------------------------------------------------------------
def _bits(x) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _assert_same_outputs(a: np.ndarray, b: np.ndarray, names=OUTPUTS, what="outputs"):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, f"{what}: {a.shape} ticks x signals (pure) vs {b.shape} (compiled)"
    if a.tobytes() == b.tobytes():
        return
    diff = a.view(np.int64) != b.view(np.int64)
    k, j = (int(i) for i in np.argwhere(diff)[0])
    raise AssertionError(f"{what} differ first at tick {k}, {names[j]}: pure {a[k, j]!r} vs "
                         f"compiled {b[k, j]!r} ({int(diff.sum())} values differ)")


def _state(ctrl: ChargeController) -> dict:
    """Every internal state that decides the next steps, read through the public
    components."""
    e, o, d, m2 = ctrl.estimator, ctrl.observer, ctrl.decision, ctrl.mode2
    s = {f"estimator.{k}": getattr(e, k) for k in (
        "soc", "v_c", "theta", "R", "P", "Pb", "bias", "p_R", "n_R_updates", "innovation",
        "I_prev", "V_prev", "h", "var_h")}
    s.update({f"observer.{k}": getattr(o, k) for k in ("T_hat", "f_hat", "injection")})
    s.update({f"decision.{k}": getattr(d, k) for k in ("mode", "t_switch", "n_switches")})
    s.update({f"mode2.{k}": getattr(m2, k) for k in (
        "large", "below_low", "empty", "v_empty", "K_f1", "K_f2")})
    s.update({f"mode2.limiter.{k}": getattr(m2.limiter, k) for k in ("bias", "cv", "trend")})
    m1 = ctrl.mode1
    if ctrl.mode1_kind == "lq":
        s.update({f"mode1.{k}": getattr(m1, k) for k in (
            "done", "tau_go", "I_lq", "tf_plan", "t_plan", "soc_r", "dod")})
        s["mode1.slice.theta"] = None if m1.slice is None else m1.slice.theta
    else:
        s["mode1.phase"] = m1.phase
    s.update({f"mode1.limiter.{k}": getattr(m1.limiter, k) for k in ("bias", "cv", "trend")})
    return s


def _same_value(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, (bool, np.bool_)) or isinstance(b, (bool, np.bool_)):
        return type(a) is type(b) and bool(a) == bool(b)
    if isinstance(a, tuple) or isinstance(b, tuple):
        return len(a) == len(b) and _bits(a) == _bits(b)
    return _bits(a) == _bits(b)


def _assert_same_state(pure: dict, fast: dict):
    assert pure.keys() == fast.keys()
    bad = [f"{k}: pure {pure[k]!r} vs compiled {fast[k]!r}" for k in pure
           if not _same_value(pure[k], fast[k])]
    assert not bad, "final states differ:\n  " + "\n  ".join(bad)


# ---- a synthetic plant in closed loop ----------------------------------------------------
class Run:
    """Outcome of :func:`_charge`: outputs (n, number of outputs) and their names, the inputs the controller saw (n, 3),
    the error raised (type name, message, tick) or None, the final state, the values read
    by the hook, and whether the controller was compiled."""

    def __init__(self, out, names, inputs, error, state, reads, compiled):
        self.out, self.names, self.inputs, self.error = out, names, inputs, error
        self.state, self.reads, self.compiled = state, reads, compiled


def _zero(k: int) -> float:
    return 0.0


def _one_s(k: int) -> float:
    return 1.0


def _from(k0: int, value: float, before: float, k: int) -> float:
    """``value`` from tick k0 on, ``before`` until then."""
    return value if k >= k0 else before


def _pulse(period: int, width: int, amp_A: float, k: int) -> float:
    return amp_A if (k % period) >= period - width else 0.0


def _pulses(period: int = 200, width: int = 30, amp_A: float = 0.4):
    """A discharging load of amp_A for ``width`` s every ``period`` s (R updates)."""
    return functools.partial(_pulse, period, width, amp_A)


def _charge(ctrl_kw: dict, n: int, *, plant: CellModel = M, soc0: float = 0.6,
            seed: int = 0, dt_of=_one_s, fault_W=_zero, load_A=_zero,
            ocv_offset_V: float = 0.0, corrupt=None, hook=None,
            controller=ChargeController) -> Run:
    """Closed loop of ``controller(**ctrl_kw)`` on a cell model of ``plant``'s parameters:
    exact RC step (Eqs. (1)-(2)), Euler step of the heat balance of Eq. (7) with the
    commanded coolant and fault heat ``fault_W(k)`` [W], terminal voltage with
    ``ocv_offset_V`` on the OCV (a plant that is not the model) and sensor noise. The
    applied current is the command plus ``load_A(k)`` [A] (another consumer on the cell:
    current steps the charger measures). ``corrupt``: {tick: (input index, value)}
    replaces one measured input; ``hook(k, ctrl, reads)`` runs before the step of tick k."""
    ctrl = controller(**ctrl_kw)
    rng = np.random.default_rng(seed)
    soc, v_c, T = soc0, 0.0, plant.T_ambient
    I = 0.0
    ctrl.start(0.0, (0.0, plant.ocv(soc), T))
    out, inputs, reads, error = [], [], [], None
    t = 0.0
    for k in range(n):
        dt = dt_of(k)
        u = [I, plant.ocv(soc) + ocv_offset_V - v_c - I * plant.R0
             + SIGMA_V * rng.standard_normal(), T + SIGMA_T * rng.standard_normal()]
        if corrupt and k in corrupt:
            j, value = corrupt[k]
            u[j] = value
        if hook is not None:
            hook(k, ctrl, reads)
        inputs.append(u)
        try:
            y = ctrl.step(t, dt, tuple(u))
        except Exception as exc:  # noqa: BLE001 - the same failure is what is compared
            error = (type(exc).__name__, str(exc), k)
            inputs.pop()
            break
        out.append(tuple(y))
        I, T_inf = y[0] + load_A(k), y[1]
        a, b = plant.rc_factors(dt)
        q = I * (v_c + I * plant.R0) - I * T * plant.mu(soc) + fault_W(k)
        T += dt * (-plant.hA * (T - T_inf) + q) / plant.mCp
        soc -= plant.theta0 * I * dt
        v_c = a * v_c + b * I
        t += dt
    return Run(np.asarray(out, np.float64).reshape(-1, len(ctrl.outputs)), ctrl.outputs,
               np.asarray(inputs, np.float64).reshape(-1, 3), error, _state(ctrl), reads,
               ctrl.compiled)


def _pair(pure_python, n: int, ctrl_kw: dict, **run_kw) -> tuple[Run, Run]:
    """The same closed loop uncompiled (worker) and compiled (here), compared bit for bit."""
    _skip_if_not_compiled()
    pure = pure_python.call(_charge, ctrl_kw, n, **run_kw)
    fast = _charge(ctrl_kw, n, **run_kw)
    assert pure.compiled is False and fast.compiled is True
    assert pure.names == fast.names
    _assert_same_outputs(pure.out, fast.out, names=fast.names)
    _assert_same_outputs(pure.inputs, fast.inputs, names=ChargeController.inputs,
                         what="measured inputs")
    assert pure.error == fast.error
    _assert_same_state(pure.state, fast.state)
    assert len(pure.reads) == len(fast.reads)
    for ra, rb in zip(pure.reads, fast.reads):
        assert _same_value(ra, rb), f"a value read mid-run differs: pure {ra!r} vs compiled {rb!r}"
    return pure, fast


@pytest.fixture(scope="module")
def table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


@pytest.fixture(scope="module")
def nmc_table():
    return GainTable(LQDesign(CellModel(CELLS["nmc811"])))


# ---- 1. direct step loop, whole charges ----------------------------------------------------
@pytest.mark.parametrize("soc0, n", [(0.2, 2300), (0.6, 1300)])
def test_whole_charge_with_current_steps_is_bit_identical(pure_python, table, soc0, n):
    pure, fast = _pair(pure_python, n, dict(table=table), soc0=soc0, seed=1, load_A=_pulses())
    I_cmd = pure.out[:, 0]
    # the premises: charged to the end (done latched), CV taper, R learned from steps
    assert pure.state["mode1.done"] is True
    k_done = int(np.nonzero(I_cmd == 0.0)[0][-1])
    assert np.all(I_cmd[-50:] == 0.0) and k_done == n - 1
    assert np.any((I_cmd < -0.2) & (I_cmd > -0.9 * table.design.w.design_current))
    assert pure.state["estimator.n_R_updates"] >= 10
    assert np.all(pure.out[:, 2] == 1.0)


def test_default_fast_setting_is_the_compiled_stack_and_bit_identical(pure_python, table):
    """fast=None (the default) runs compiled where the stack can be compiled, as fast=True
    does: same bits as each other and as the Python source."""
    _skip_if_not_compiled()
    ref = _charge(dict(table=table, fast=True), 600, seed=2, load_A=_pulses())
    dflt = _charge(dict(table=table), 600, seed=2, load_A=_pulses())
    pure = pure_python.call(_charge, dict(table=table, fast=False), 600, seed=2,
                            load_A=_pulses())
    assert ref.compiled and dflt.compiled and not pure.compiled
    for run in (dflt, pure):
        _assert_same_outputs(ref.out, run.out)
        _assert_same_state(ref.state, run.state)


# ---- 2. closed loop through the master with the plant FMU ---------------------------------
def _fmu_system(path, ctrl, fault_W: float = 0.0, t_fault: float = 400.0):
    from cosim.fmu import FmuBlock
    from cosim.master import System
    from cosim.scenarios.faults import SensorNoise

    s = System(1.0)
    s.add(FmuBlock("plant", path, inputs=["I", "T_inf", "f", "DOD"],
                   outputs=["V_t", "T", "SOC"], start={"SOC": 0.6}))
    s.add(SensorNoise("sensor", SIGMA_V, SIGMA_T, seed=3))
    s.add(ctrl)
    for a, b in [("plant.V_t", "sensor.V_t"), ("plant.T", "sensor.T"),
                 ("sensor.V_t_meas", "charger.V_t"), ("sensor.T_meas", "charger.T"),
                 ("charger.I_cmd", "charger.I"), ("charger.I_cmd", "plant.I"),
                 ("charger.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    if fault_W:
        s.at(t_fault, "plant.f", fault_W)
    return s


def _fmu_run(path, table, fault_W: float) -> dict:
    """The closed loop of the plant FMU and the stack through the master: every recorded
    signal, the final state and whether the controller was compiled."""
    ctrl = ChargeController(name="charger", table=table)
    with _fmu_system(path, ctrl, fault_W) as s:
        r = s.run(1200.0, progress=False)
    return dict(error=r.error, names=list(r.names),
                signals={name: np.asarray(r[name], np.float64) for name in ["time"] + r.names},
                state=_state(ctrl), compiled=ctrl.compiled)


@pytest.mark.parametrize("fault_W", [0.0, 5.0])
def test_closed_loop_on_the_plant_fmu_records_the_same_bits(pure_python, battery_fmu, table,
                                                            fault_W):
    _skip_if_not_compiled()
    pure = pure_python.call(_fmu_run, battery_fmu, table, fault_W)
    fast = _fmu_run(battery_fmu, table, fault_W)
    assert pure["error"] is None and fast["error"] is None
    assert pure["compiled"] is False and fast["compiled"] is True
    assert pure["names"] == fast["names"] and len(pure["signals"]["time"]) == 1201
    for name, x in pure["signals"].items():
        _assert_same_outputs(x[:, None], fast["signals"][name][:, None], names=(name,),
                             what=f"recorded {name}")
    _assert_same_state(pure["state"], fast["state"])
    rec = pure["signals"]
    if fault_W:
        # the premise: a switch to Mode 2 mid-run (5 W: detected within 20-60 s)
        t_sw = pure["state"]["decision.t_switch"]
        assert 400.0 < t_sw < 460.0
        assert np.all(rec["charger.mode"][rec["time"] > t_sw + 1.0] == 2.0)
    else:
        assert pure["state"]["mode1.done"] is True
        assert rec["plant.SOC"][-1] > 0.97


# ---- 3. thermal fault in the synthetic loop: Mode 2 mid-run ---------------------------------
@pytest.mark.parametrize("fault_W", [3.0, 5.0])  # small (< f_lim = 4 W) and large fault
def test_thermal_fault_switches_on_the_same_tick(pure_python, table, fault_W):
    k_fault = 350
    pure, fast = _pair(pure_python, 900, dict(table=table), seed=4,
                       fault_W=functools.partial(_from, k_fault, fault_W, 0.0))
    t_sw = pure.state["decision.t_switch"]
    assert t_sw is not None and k_fault < t_sw < k_fault + 120
    mode = pure.out[:, 2]
    assert np.all(mode[:int(t_sw)] == 1.0) and np.all(mode[int(t_sw):] == 2.0)
    assert pure.state["mode2.large"] is (fault_W > 4.0)  # f_hat estimated within 1 W
    # Mode 2 discharges (large: I_H = 1C; small: I_L = 0.5C) and cools
    assert np.any(pure.out[int(t_sw):, 0] > 0.0)
    assert np.any(pure.out[int(t_sw):, 1] < M.T_ambient - 1.0)


# ---- 4. a foreign cell: the estimator's bias-state branch ----------------------------------
@pytest.fixture(scope="module")
def cells_with_model_error(tmp_path_factory):
    """The shipped cell files with a model-error bound [tables].ocv_error_mV (as an
    identified cell file has: 6.6 mV for the NMC811 plant, 12.9 mV for the PyBaMM LFP
    plant in the foreign-plants study): 10 mV NMC811, 13 mV LFP."""
    out = {}
    for name, mV in (("nmc811", 10.0), ("lfp", 13.0)):
        text = CELLS[name].read_text()
        assert "ocv_error_mV" not in text and "\n[tables]\n" in text
        p = tmp_path_factory.mktemp("cells") / f"{name}.toml"
        p.write_text(text.replace("\n[tables]\n", f"\n[tables]\nocv_error_mV = {mV}\n", 1))
        out[name] = p
    return out


@pytest.mark.parametrize("name, n", [("nmc811", 2400), ("lfp", 1300)])
def test_foreign_cell_with_ocv_error_bias_branch(pure_python, table, nmc_table,
                                                 cells_with_model_error, name, n):
    path = cells_with_model_error[name]
    plant = CellModel(CELLS[name])  # the plant: the cell's tables, off by 5 mV
    tab = nmc_table if name == "nmc811" else table
    pure, fast = _pair(pure_python, n, dict(cell=path, table=tab), plant=plant, soc0=0.6,
                       seed=5, ocv_offset_V=5e-3, load_A=_pulses(300, 40, 0.2 * plant.one_C))
    # the premises: the model-error bound is on, the bias state moved, a whole charge
    assert CellModel(path).ocv_error > 0.0 and plant.ocv_error == 0.0
    assert pure.state["estimator.Pb"][3] > 0.0 and pure.state["estimator.bias"] != 0.0
    assert pure.state["mode1.done"] is True
    assert pure.state["estimator.n_R_updates"] >= 5


# ---- 5. variants of the components -------------------------------------------------------
@pytest.mark.parametrize("variant, fault_from", [
    (dict(lq={"schedule": "frozen"}), None),
    (dict(observer={"method": "sign"}), 500),
    (dict(observer={"method": "sign", "n_sub": 1}), None),
    (dict(estimator={"soc0": 0.5}), None),
], ids=["frozen", "sign", "sign-1sub", "soc0"])
def test_variants_are_bit_identical(pure_python, table, variant, fault_from):
    fault = functools.partial(_from, fault_from, 5.0, 0.0) if fault_from else _zero
    pure, fast = _pair(pure_python, 1600, dict(table=table, **variant), seed=6,
                       fault_W=fault, load_A=_pulses(250, 20, 0.3))
    if fault_from:
        assert pure.state["decision.t_switch"] is not None
    else:
        assert pure.state["mode1.done"] is True


# ---- 6. reading and writing components mid-run ---------------------------------------------
def _read_and_retarget(k, ctrl, reads):
    if k == 300:
        reads.append(ctrl.estimator.soc)
        reads.append(ctrl.mode1.tau_go)
        ctrl.mode1.set_target(0.9)


def test_reads_and_new_target_mid_run(pure_python, table):
    pure, fast = _pair(pure_python, 900, dict(table=table), seed=7, hook=_read_and_retarget)
    assert pure.state["mode1.soc_r"] == 0.9 and pure.state["mode1.done"] is True
    assert pure.reads[0] < 0.9 - 0.05 and pure.reads[1] > 0.0
    # stopped at the new target: SOC_hat within the tolerance of 0.9, not of 0.98
    assert abs(pure.state["estimator.soc"] - 0.9) < 0.01


def _read_everything(k, ctrl, reads):
    if 100 <= k < 400:
        e, o, d, m1, m2 = ctrl.estimator, ctrl.observer, ctrl.decision, ctrl.mode1, ctrl.mode2
        reads.append((e.soc, e.theta, e.R, o.f_hat, o.T_hat, d.mode, m1.tau_go,
                      m1.I_lq, m1.limiter.bias, m2.K_f1))


def test_reading_every_tick_changes_nothing(pure_python, table):
    """Reading the components between ticks has no effect on the run."""
    pure, fast = _pair(pure_python, 700, dict(table=table), seed=8, hook=_read_everything,
                       load_A=_pulses())
    untouched = _charge(dict(table=table), 700, seed=8, load_A=_pulses())
    _assert_same_outputs(untouched.out, fast.out, what="outputs without / with reads")
    _assert_same_state(untouched.state, fast.state)
    assert len(pure.reads) == 300


def _write(target: str, value: float, k, ctrl, reads):
    if k == 200:
        comp, attr = target.split(".")
        setattr(getattr(ctrl, comp), attr, value)


@pytest.mark.parametrize("target, value", [("observer.f_hat", 2.5), ("estimator.soc", 0.8)])
def test_writes_between_steps_take_effect(pure_python, table, target, value):
    pure, fast = _pair(pure_python, 600, dict(table=table), seed=9,
                       hook=functools.partial(_write, target, value))
    # the premise: the write changed the run (compared with the same run without it)
    plain = _charge(dict(table=table), 600, seed=9)
    assert fast.out[:200].tobytes() == plain.out[:200].tobytes()
    assert fast.out[200:].tobytes() != plain.out[200:].tobytes()
    if target == "observer.f_hat":  # decided at once on the written estimate
        assert pure.state["decision.t_switch"] == 200.0


# ---- 7. bad inputs and a change of the step ------------------------------------------------
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # the planner on inf
@pytest.mark.parametrize("corrupt", [
    {300: (1, math.nan)}, {300: (1, math.inf)}, {300: (2, math.nan)}, {300: (0, math.nan)},
    {0: (1, math.nan)},
], ids=["nan-V_t", "inf-V_t", "nan-T", "nan-I", "nan-first-V_t"])
def test_bad_measurement_gives_the_same_behaviour(pure_python, table, corrupt):
    """Same outputs up to the failure, the same exception type, message and tick (or the
    same outputs after it), and the same states afterwards."""
    pure, fast = _pair(pure_python, 500, dict(table=table), seed=10, corrupt=corrupt)
    k_bad = next(iter(corrupt))
    assert len(pure.out) >= k_bad  # the ticks before the bad sample ran
    assert pure.error is not None and pure.error[0] == "ValueError" and pure.error[2] == k_bad


def _refused_nan_then_fault(table, bad_tick: int):
    """A charge with a 5 W fault from 350 s on; at ``bad_tick`` a NaN temperature is given
    first (it must be refused, naming the input and the time). Returns the switch time and
    whether the controller was compiled."""
    ctrl = ChargeController(table=table)
    T_a = M.T_ambient
    soc, v_c, T, I = 0.6, 0.0, T_a, 0.0
    a, b = M.rc_factors(1.0)
    ctrl.start(0.0, (0.0, M.ocv(soc), T))
    for k in range(700):
        u = (I, M.ocv(soc) - v_c - I * M.R0, T)
        if k == bad_tick:
            with pytest.raises(ValueError, match=r"'charger'.* t = 300.0 s: T = nan"):
                ctrl.step(float(k), 1.0, (I, u[1], math.nan))
        I_cmd, T_inf = ctrl.step(float(k), 1.0, u)[:2]
        q = I_cmd * (v_c + I_cmd * M.R0) - I_cmd * T * M.mu(soc) + (5.0 if k >= 350 else 0.0)
        T += (-M.hA * (T - T_inf) + q) / M.mCp
        soc -= M.theta0 * I_cmd
        v_c = a * v_c + b * I_cmd
        I = I_cmd
    return ctrl.decision.t_switch, ctrl.compiled


@pytest.mark.parametrize("side", ["python", "compiled"])
def test_non_finite_measurement_is_refused_and_changes_nothing(pure_python, table, side):
    """A NaN temperature is refused with an error naming the input and the time, before
    any state changes: the fault observer still detects a later 5 W fault at the tick it
    does without the bad sample (a NaN in f_hat would never exceed f_th)."""
    if side == "compiled":
        _skip_if_not_compiled()
        run = functools.partial(_refused_nan_then_fault, table)
    else:
        run = functools.partial(pure_python.call, _refused_nan_then_fault, table)
    t_clean, was_compiled = run(-1)
    assert was_compiled is (side == "compiled")
    assert t_clean is not None and 350.0 < t_clean < 450.0
    assert run(300) == (t_clean, was_compiled)


def test_change_of_step_is_bit_identical(pure_python, table):
    """Period 1 s, then 2 s (estimator, observer and LQ re-derive their constants)."""
    pure, fast = _pair(pure_python, 800, dict(table=table), seed=11,
                       dt_of=functools.partial(_from, 300, 2.0, 1.0), load_A=_pulses())
    assert pure.error is None and pure.state["mode1.done"] is True


# ---- 8. CCCV, a subclass, the controller FMU's core ----------------------------------------
def test_cccv_gives_the_same_bits(pure_python):
    pure, fast = _pair(pure_python, 1000, dict(mode1="cccv"), seed=12)
    assert np.any(pure.out[:, 0] < 0.0)


def _study_charger(**kw):
    from cosim.scenarios.faults import StudyCharger

    return StudyCharger("charger", **kw)


def test_subclass_overriding_step_is_compiled_and_bit_identical(pure_python, table):
    """A subclass that overrides step (StudyCharger: extra outputs, another Mode 2) runs
    its own step around the compiled one: the same bits as uncompiled."""
    pure, fast = _pair(pure_python, 900, dict(table=table), seed=14, controller=_study_charger,
                       fault_W=functools.partial(_from, 350, 5.0, 0.0))
    assert pure.state["decision.t_switch"] is not None


def _core_reference(inputs, estimator_kw):
    """The pure stack with the controller FMU core's parameters on recorded inputs."""
    ref = ChargeController(name="ref", estimator=estimator_kw)
    ref.start(0.0, inputs[0])
    out = [ref.step(float(k), 1.0, u) for k, u in enumerate(inputs)]
    return np.array(out, np.float64), ref.estimator.soc, ref.compiled


def test_controller_fmu_core_is_unaffected(pure_python):
    """The controller FMU's core (default fast setting) commands exactly what the pure
    Python stack with the core's parameters does on the same measurements."""
    from cosim.exchange.controller_core import ControllerCore

    core = ControllerCore()
    core.initialize(0.0)
    rng = np.random.default_rng(13)
    soc, v_c, T, I = 0.6, 0.0, M.T_ambient, 0.0
    a, b = M.rc_factors(1.0)
    got, inputs = [], []
    for k in range(400):
        u = (I, M.ocv(soc) - v_c - I * M.R0 + SIGMA_V * rng.standard_normal(),
             T + SIGMA_T * rng.standard_normal())
        inputs.append(u)
        core.I, core.V_t, core.T = u
        got.append((core.output("I_cmd"), core.output("T_inf_cmd"), core.output("mode"),
                    core.output("f_hat")))
        assert core.do_step(float(k), 1.0) is None
        I = got[-1][0]
        q = I * (v_c + I * M.R0) - I * T * M.mu(soc)
        T += (-M.hA * (T - M.T_ambient) + q) / M.mCp
        soc -= M.theta0 * I
        v_c = a * v_c + b * I
    want, soc_hat, ref_compiled = pure_python.call(_core_reference, inputs, {
        "sigma_V_model": core.sigma_V_model, "sigma_theta0_rel": core.sigma_theta0_rel})
    assert ref_compiled is False and core.ctrl.compiled is compiled.available()
    _assert_same_outputs(want, np.array(got), what="controller FMU core outputs")
    assert core.SOC_hat == soc_hat
    assert np.all(np.array(got)[5:, 0] < 0.0)  # it charged


# ---- the compiled stack is really used ----------------------------------------------------
def test_stack_is_compiled_when_available(table):
    _skip_if_not_compiled()
    from cosim.control import DecisionMaker, LQCharger
    from cosim.estimation import SlidingModeFaultObserver, StateEstimator

    assert compiled.unavailable_reason() is None
    ctrl = ChargeController(fast=True, table=table)
    assert ctrl.compiled is True and ctrl.kernel_active is True
    for cls in (ChargeController, StateEstimator, SlidingModeFaultObserver, DecisionMaker,
                LQCharger, CellModel):
        assert compiled.is_compiled(cls), cls
    with pytest.raises(RuntimeError, match="COSIM_PURE_PYTHON=1"):
        ChargeController(fast=False, table=table)


def _fast_true_error() -> tuple[str, str]:
    try:
        ChargeController(fast=True)
    except RuntimeError as e:
        return str(e), compiled.unavailable_reason()
    return "", compiled.unavailable_reason()


def test_fast_true_names_why_the_stack_is_not_compiled(pure_python):
    message, reason = pure_python.call(_fast_true_error)
    assert reason == "COSIM_PURE_PYTHON is set"
    assert reason in message and "fast=True" in message


def test_pure_python_environment_disables_the_compiled_stack():
    code = textwrap.dedent("""
        from cosim.control import DEFAULT_MODEL as M, ChargeController
        c = ChargeController()
        c.start(0.0, (0.0, M.ocv(0.6), M.T_ambient))
        c.step(0.0, 1.0, (0.0, M.ocv(0.6), M.T_ambient))
        print(c.compiled, type(c.estimator).update)
    """)
    env = dict(os.environ, COSIM_PURE_PYTHON="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("False <function StateEstimator.update at ")


def test_the_stack_compiles_wherever_a_compiler_and_the_python_headers_exist():
    """A build failure would silently cost the speed (every test above would skip its
    compiled side): where it can be built, it must be."""
    if os.environ.get("COSIM_PURE_PYTHON", "") not in ("", "0"):
        pytest.skip("COSIM_PURE_PYTHON is set")
    cc = os.environ.get("CC", "cc")
    header = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if shutil.which(cc) is None or not header.is_file():
        pytest.skip(f"no C compiler {cc!r} or no {header}")
    assert compiled.available(), compiled.unavailable_reason()
