"""FmuBlock against the plant FMU (FMI 2.0 and 3.0, CS and ME) and a small test FMU
with a state event; closed loops, port mapping, events, and FMU errors."""
import logging
import math
import os

import numpy as np
import pytest

from cosim.blocks import Block, Constant, Signal
from cosim.cell import NOMINAL as CELL
from cosim.fmu import FmuBlock, extracted
from cosim.master import AlgebraicLoopError, FmuError, System
from cosim.ports import PortMap, UnitError
from cosim.recorder import Observer, read_csv
from tests.corpus import c_fmu

ONE_C = CELL.one_C_A  # [A]
THETA = CELL.theta0  # [1/C]
PORTS_OUT = ["SOC", "V_c", "T", "R", "V_t", "OCV", "Q_fault", "Q_cooling"]


def plant(path, interface="cs", **start):
    return FmuBlock("plant", path, interface=interface, outputs=PORTS_OUT, start=start)


class TempDirs(Observer):
    """Remembers the FMU's extraction directory seen during the run."""

    def __init__(self, block):
        self.block, self.dirs = block, set()

    def step(self, t, signals):
        self.dirs.add(self.block._unzipdir)


# ---- the plant alone ----------------------------------------------------------------------
@pytest.mark.parametrize("which", ["fmi2", "fmi3"])
def test_constant_current_charge_matches_coulomb_counting(battery_fmu, battery_fmu3, which):
    path = battery_fmu if which == "fmi2" else battery_fmu3
    s = System(1.0)
    p = s.add(plant(path, SOC=0.2))
    dirs = s.observe(TempDirs(p))
    s.set("plant.I", -ONE_C)  # 1C charge (I < 0)
    r = s.run(1800.0)
    # Eq. (1) with theta constant: SOC(t) = SOC0 + theta * 1C * t, exactly
    assert np.allclose(r["plant.SOC"], 0.2 + THETA * ONE_C * r.time, rtol=0, atol=1e-12)
    assert r.final("plant.SOC") == pytest.approx(0.7, abs=1e-12)
    assert r["plant.I"] == pytest.approx(np.full(len(r), -ONE_C))
    assert r.final("plant.T") > CELL.T_ambient_K + 0.5  # net heating over the charge
    # the input set before the start is applied at initialization: V_t(t0) by Eq. (3)
    # with V_c = 0 and I = -1C; after that V_t(t_k) is measured with I over [t_k-1, t_k)
    assert r["plant.V_t"][0] == pytest.approx(float(CELL.ocv(0.2)) + ONE_C * CELL.R0_ohm, abs=1e-12)
    # terminated, freed and cleaned up (the folder in the background: wait for it)
    (d,) = dirs.dirs
    extracted.wait()
    assert d is not None and not os.path.exists(d) and p._unzipdir is None and p._fmu is None


def varying_current_run(path, interface):
    s = System(1.0)
    s.add(plant(path, interface, SOC=0.3))
    s.add(Signal("load", lambda t: -ONE_C * (1.0 + 0.5 * math.sin(2 * math.pi * t / 300.0)), unit="A"))
    s.connect("load.y", "plant.I")
    s.at(400.0, "plant.f", 1.5)
    return s.run(1200.0)


def test_model_exchange_and_co_simulation_agree(battery_fmu, battery_fmu3):
    """Stated tolerance: ME (embedded Dormand-Prince, rtol 1e-6) and CS (the FMU's own
    integrator) agree to 1e-7 in SOC and 1e-5 in V_t [V] and T [K]; FMI 2 and 3 builds
    of the same interface agree to 1e-12."""
    runs = {(v, i): varying_current_run(p, i) for v, p in (("2", battery_fmu), ("3", battery_fmu3))
            for i in ("cs", "me")}
    ref = runs[("2", "cs")]
    for key, r in runs.items():
        assert np.array_equal(r.time, ref.time)
        tol = {"plant.SOC": 1e-7, "plant.V_t": 1e-5, "plant.T": 1e-5}
        if key[1] == "cs":
            tol = dict.fromkeys(tol, 1e-12)
        for n, a in tol.items():
            assert np.max(np.abs(r[n] - ref[n])) < a, (key, n)
    me2 = runs[("2", "me")]
    assert np.max(np.abs(me2["plant.T"] - runs[("3", "me")]["plant.T"])) < 1e-12
    assert ref.final("plant.T") - ref["plant.T"][400] > 1.0  # the fault heat acts


# ---- FMU errors ---------------------------------------------------------------------------
def test_fmu_error_mid_run_names_block_function_time_message(battery_fmu, tmp_path, caplog):
    """Discharging an almost empty cell at 3 A: SOC leaves [0, 1] by more than the FMU's
    tolerance (0.01) during the step from t = 39 s to 40 s."""
    s = System(1.0)
    p = s.add(plant(battery_fmu, SOC=0.02))
    dirs = s.observe(TempDirs(p))
    s.set("plant.I", 3.0)
    t_out = 0.03 / (3.0 * THETA)  # SOC = -0.01 at 39.21 s
    out = tmp_path / "partial.csv"
    with caplog.at_level(logging.ERROR, logger="cosim.fmu"), pytest.raises(FmuError) as ei:
        s.run(100.0, output=out)
    e = ei.value
    assert (e.block, e.function, e.status) == ("plant", "fmi2DoStep", "Error")
    assert e.time == math.floor(t_out) == 39.0
    assert e.fmu_message and "SOC" in e.fmu_message
    assert "block 'plant'" in str(e) and "fmi2DoStep" in str(e) and "t = 39 s" in str(e)
    assert e.fmu_message in str(e) and any(e.fmu_message in m for m in caplog.messages)
    # what was recorded up to the failing step is returned, and written to the file
    r = e.result
    assert r.time[-1] == 39.0 and len(r) == 40
    assert np.allclose(r["plant.SOC"], 0.02 - THETA * 3.0 * r.time, atol=1e-12)
    assert np.array_equal(read_csv(out)["plant.SOC"], r["plant.SOC"])
    (d,) = dirs.dirs
    extracted.wait()
    assert not os.path.exists(d) and p._fmu is None


def test_nan_input_is_reported_by_set_real(battery_fmu3):
    s = System(1.0)
    s.add(plant(battery_fmu3, "cs", SOC=0.5))
    s.add(Signal("load", lambda t: math.nan if t >= 5.0 else -1.0))
    s.connect("load.y", "plant.I")
    with pytest.raises(FmuError) as ei:
        s.run(10.0)
    e = ei.value
    assert (e.block, e.function, e.time) == ("plant", "fmi3SetFloat64", 5.0)
    assert "not a finite number" in e.fmu_message
    # the row at t = 5 s is complete (the NaN command is in it); the plant failed after it
    assert len(e.result) == 6 and math.isnan(e.result["plant.I"][-1])
    assert np.all(e.result["plant.I"][:-1] == -1.0)


def test_unknown_names_and_interfaces_are_clear(battery_fmu):
    with pytest.raises(KeyError, match="no variable 'Vt'"):
        FmuBlock("plant", battery_fmu, outputs=["Vt"])
    with pytest.raises(KeyError, match="start value for unknown variable 'soc'"):
        FmuBlock("plant", battery_fmu, start={"soc": 0.5})
    with pytest.raises(FileNotFoundError):
        FmuBlock("plant", "/nonexistent/Battery.fmu")


# ---- closed loops --------------------------------------------------------------------------
class CCCV(Block):
    """CC-CV charger: constant current I_cc [A] until V_t >= V_cv [V], then a PI loop
    on V_t (bumpless start). Outputs the command (I < 0 charges) and the phase flag."""

    inputs = ("V_t",)
    outputs = ("I_cmd", "cv")
    units = {"V_t": "V", "I_cmd": "A"}
    feedthrough = True

    def __init__(self, name, I_cc, V_cv, Kp=2.0, Ki=20.0):
        super().__init__(name)
        self.I_cc, self.V_cv, self.Kp, self.Ki = I_cc, V_cv, Kp, Ki
        self.cv, self.acc = False, 0.0

    def step(self, t, dt, u):
        v = u[0]
        if not self.cv and v >= self.V_cv:
            self.cv, self.acc = True, self.I_cc
        if not self.cv:
            return (-self.I_cc, 0.0)
        e = self.V_cv - v
        self.acc = min(max(self.acc + self.Ki * e * dt, 0.0), self.I_cc)
        return (-min(max(self.acc + self.Kp * e, 0.0), self.I_cc), 1.0)


def reference_cccv(soc0, V_cv, i_cut):
    """The same loop without the master: the paper's equations (cosim.cell) integrated
    with scipy over each 1 s interval; V_t measured with the previous interval's current."""
    from scipy.integrate import solve_ivp

    ctrl = CCCV("c", ONE_C, V_cv)
    x, t, I_prev = CELL.initial_state(soc0), 0.0, 0.0
    while True:
        V = float(CELL.terminal_voltage(x[0], x[1], I_prev, x[4]))
        I, cv = ctrl.step(t, 1.0, [V])
        if cv > 0.5 and I > -i_cut:
            return t, x
        x = solve_ivp(lambda _, y: CELL.derivatives(y, I, CELL.T_ambient_K), (t, t + 1.0), x,
                      rtol=1e-10, atol=1e-12).y[:, -1]
        t, I_prev = t + 1.0, I


def test_closed_loop_cccv_charge_ends_at_the_expected_soc(battery_fmu):
    soc0, V_cv, i_cut = 0.8, 3.6, ONE_C / 20
    s = System(1.0)
    s.add(plant(battery_fmu, SOC=soc0))
    s.add(CCCV("ctrl", ONE_C, V_cv))
    s.connect("plant.V_t", "ctrl.V_t")   # runs without an algebraic loop by default
    s.connect("ctrl.I_cmd", "plant.I")
    s.stop_when(lambda t, sig: sig["ctrl.cv"] > 0.5 and sig["ctrl.I_cmd"] > -i_cut, name="taper")
    r = s.run(4 * 3600.0)
    t_ref, x_ref = reference_cccv(soc0, V_cv, i_cut)
    assert r.stop.name == "taper" and r.stop.time == t_ref
    assert r.final("plant.SOC") == pytest.approx(x_ref[0], abs=1e-9)
    assert r.final("plant.T") == pytest.approx(x_ref[2], abs=1e-8)
    assert 0.98 < r.final("plant.SOC") < 0.995
    # coulomb counting over the applied (held) currents
    I = r["plant.I"]
    assert r.final("plant.SOC") == pytest.approx(soc0 - THETA * np.sum(I[:-1]) * 1.0, abs=1e-12)
    # CV phase holds V_t at the set point within the PI's overshoot
    cv = r["ctrl.cv"] > 0.5
    assert r["plant.V_t"].max() < V_cv + 5e-3 and abs(r["plant.V_t"][-1] - V_cv) < 1e-3
    # Eq. (3) at each tick, with the current of the interval that ended there
    v = CELL.ocv(r["plant.SOC"][1:]) - r["plant.V_c"][1:] - I[:-1] * r["plant.R"][1:]
    assert np.max(np.abs(v - r["plant.V_t"][1:])) < 1e-9
    assert cv.sum() > 10


class Derating(Block):
    """Charge current derated linearly from 1C at T_lim to 0 at T_stop (native units)."""

    inputs = ("T",)
    outputs = ("I",)
    units = {"T": "K", "I": "A"}
    feedthrough = True

    def __init__(self, name, T_lim, T_stop):
        super().__init__(name)
        self.T_lim, self.T_stop = T_lim, T_stop

    def step(self, t, dt, u):
        frac = min(max((self.T_stop - u[0]) / (self.T_stop - self.T_lim), 0.0), 1.0)
        return (-ONE_C * frac,)  # I < 0 charges


class ForeignDerating(Block):
    """The same controller as another tool writes it: T in degC, current in mA and
    positive on charge."""

    inputs = ("T_degC",)
    outputs = ("I_charge_mA",)
    units = {"T_degC": "degC", "I_charge_mA": "mA"}
    feedthrough = True

    def __init__(self, name, T_lim_degC, T_stop_degC):
        super().__init__(name)
        self.T_lim, self.T_stop = T_lim_degC, T_stop_degC

    def step(self, t, dt, u):
        frac = min(max((self.T_stop - u[0]) / (self.T_stop - self.T_lim), 0.0), 1.0)
        return (1000.0 * ONE_C * frac,)


def test_port_mapping_gives_the_native_trajectory(battery_fmu):
    def run(foreign, mapped=True):
        s = System(1.0)
        s.add(plant(battery_fmu, SOC=0.3))
        s.at(100.0, "plant.f", 3.0)  # fault heat drives T into the derating band
        if foreign:
            s.add(ForeignDerating("ctrl", 25.5, 28.0))
            if mapped:
                s.connect("plant.T", "ctrl.T_degC", PortMap.convert("K", "degC"))
                s.connect("ctrl.I_charge_mA", "plant.I", PortMap.convert("mA", "A", sign=-1))
            else:
                s.connect("plant.T", "ctrl.T_degC")
                s.connect("ctrl.I_charge_mA", "plant.I")
        else:
            s.add(Derating("ctrl", 298.65, 301.15))
            s.connect("plant.T", "ctrl.T")
            s.connect("ctrl.I", "plant.I")
        return s.run(1500.0)

    native, foreign = run(False), run(True)
    for n in ("plant.SOC", "plant.T", "plant.V_t", "plant.I"):
        assert np.max(np.abs(native[n] - foreign[n])) < 1e-9, n
    I = native["plant.I"]
    assert I[0] == pytest.approx(-ONE_C) and I.max() > -0.9 * ONE_C  # derating was active
    assert np.allclose(foreign["ctrl.T_degC"], native["plant.T"] - 273.15, atol=1e-12)
    with pytest.raises(UnitError) as ei:
        run(True, mapped=False)
    assert "plant.T [K]" in str(ei.value) and "ctrl.T_degC [degC]" in str(ei.value)


# ---- events, feedthrough, initialization, multi-rate -----------------------------------------
def test_fault_and_parameter_events_on_the_plant(battery_fmu):
    def run(with_events):
        s = System(1.0)
        s.add(plant(battery_fmu, SOC=0.5))
        s.set("plant.I", -ONE_C)
        if with_events:
            s.at(600.0, "plant.f", 5.0)     # an input port: thermal fault heat [W]
            s.at(300.0, "plant.h", 42.08)   # a tunable parameter: double the cooling
        return s.run(900.0)

    base, ev = run(False), run(True)
    t = ev.time
    assert np.array_equal(ev["plant.f"], np.where(t >= 600, 5.0, 0.0))
    # sampled outputs: the heat applied over [600, 601) shows from t = 601 on
    assert np.array_equal(ev["plant.Q_fault"], np.where(t >= 601, 5.0, 0.0))
    assert np.array_equal(ev["plant.T"][:301], base["plant.T"][:301])
    assert np.all(ev["plant.T"][302:600] < base["plant.T"][302:600])     # better cooled
    assert ev.final("plant.T") > base.final("plant.T") + 5.0              # 5 W of fault heat
    q_ratio = ev["plant.Q_cooling"][310] / base["plant.Q_cooling"][310]
    assert 1.5 < q_ratio < 2.5
    assert [(e.time, e.target) for e in ev.events] == [(0.0, "plant.I"), (300.0, "plant.h"),
                                                       (600.0, "plant.f")]


def test_direct_feedthrough_mode_uses_the_model_structure(battery_fmu):
    def run(direct):
        s = System(1.0)
        s.add(FmuBlock("plant", battery_fmu, start={"SOC": 0.5}, direct_feedthrough=direct,
                       outputs=["V_t", "R", "SOC"]))
        s.add(Signal("load", lambda t: -ONE_C if t >= 10.0 else 0.0))
        s.connect("load.y", "plant.I")
        return s.run(20.0)

    sampled, direct = run(False), run(True)
    R = sampled["plant.R"][0]
    # the current step at t = 10 s shows in V_t at 10 s with direct feedthrough, at 11 s
    # without (outputs at a communication point come from the previous interval)
    assert direct["plant.V_t"][10] - sampled["plant.V_t"][10] == pytest.approx(ONE_C * R, rel=1e-9)
    assert np.allclose(direct["plant.V_t"][:10], sampled["plant.V_t"][:10], atol=1e-12)
    assert np.allclose(direct["plant.SOC"], sampled["plant.SOC"], atol=1e-15)

    # with direct feedthrough, a voltage controller on the current is an algebraic loop
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu, direct_feedthrough=True, outputs=["V_t"]))
    s.add(CCCV("ctrl", ONE_C, 3.6))
    s.connect("plant.V_t", "ctrl.V_t")
    s.connect("ctrl.I_cmd", "plant.I")
    with pytest.raises(AlgebraicLoopError) as ei:
        s.run(10.0)
    assert set(ei.value.blocks) == {"plant", "ctrl"}
    assert set(ei.value.connections) == {("plant.V_t", "ctrl.V_t"), ("ctrl.I_cmd", "plant.I")}


def test_initialization_follows_model_structure(battery_fmu):
    # a source feeding I starts first: V_t(t0) is consistent with I(t0), Eq. (3)
    s = System(1.0)
    s.add(plant(battery_fmu, SOC=0.5))
    s.add(Constant("load", I=-2.0, units={"I": "A"}))
    s.connect("load.I", "plant.I")
    r = s.run(2.0)
    assert r["plant.V_t"][0] == pytest.approx(float(CELL.ocv(0.5)) + 2.0 * CELL.R0_ohm, abs=1e-12)
    # in the controller <-> plant cycle the plant starts first (I at its start value 0)
    s = System(1.0)
    s.add(plant(battery_fmu, SOC=0.5))
    s.add(CCCV("ctrl", ONE_C, 3.6))
    s.connect("plant.V_t", "ctrl.V_t")
    s.connect("ctrl.I_cmd", "plant.I")
    r = s.run(2.0)
    assert [b.name for b in s._run.init_order] == ["plant", "ctrl"]
    assert r["plant.V_t"][0] == pytest.approx(float(CELL.ocv(0.5)), abs=1e-12)


def test_multirate_plant_period(battery_fmu):
    s = System(1.0)
    s.add(plant(battery_fmu, SOC=0.5), period=5.0)
    s.set("plant.I", -ONE_C)
    r = s.run(20.0)
    soc = r["plant.SOC"]
    # SOC changes only at the plant's ticks (every 5 s), to the exact coulomb count
    assert np.allclose(soc, 0.5 + THETA * ONE_C * 5.0 * np.floor(r.time / 5.0), atol=1e-12)


# ---- a test FMU with a state event (compiled here) ---------------------------------------------
TANK_C = r"""/* Tiny FMI 2.0 test model "Tank" (CS + ME): dx/dt = -a*x + u, y = x + k*u,
 * state event when x falls below `threshold`: x += jump, count += 1.
 * fmi2Error (with a formatted log message) when time >= fail_time or u is NaN. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

enum { VR_A = 0, VR_K, VR_X0, VR_THR, VR_JUMP, VR_FAIL, VR_U, VR_X, VR_Y, VR_COUNT, VR_DX, NVR };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    int me;
    double v[NVR];
    double time;
    int pre_above; /* sign of the event indicator before the current step */
} Inst;

static void logmsg(Inst *s, fmi2Status st, const char *cat, const char *fmt, double a) {
    if (s->cb.logger) s->cb.logger(s->cb.componentEnvironment, s->name, st, cat, fmt, a);
}

static int check(Inst *s) {
    if (isnan(s->v[VR_U])) {
        logmsg(s, fmi2Error, "logStatusError", "input u is NaN at t=%g", s->time);
        return 1;
    }
    if (s->time >= s->v[VR_FAIL]) {
        logmsg(s, fmi2Error, "logStatusError", "tank failure at t=%g", s->time);
        return 1;
    }
    return 0;
}

static void outputs(Inst *s) {
    s->v[VR_Y] = s->v[VR_X] + s->v[VR_K] * s->v[VR_U];
    s->v[VR_DX] = -s->v[VR_A] * s->v[VR_X] + s->v[VR_U];
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Inst *s = calloc(1, sizeof(Inst));
    s->cb = *cb;
    strncpy(s->name, name, 63);
    s->me = type == fmi2ModelExchange;
    s->v[VR_A] = 0.5; s->v[VR_K] = 2.0; s->v[VR_X0] = 1.0; s->v[VR_THR] = -1e300;
    s->v[VR_JUMP] = 0.0; s->v[VR_FAIL] = 1e300; s->v[VR_U] = 0.0;
    logmsg(s, fmi2OK, "logEvents", "instantiated (a=%g)", s->v[VR_A]);
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) {
    ((Inst *)c)->time = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *s = c;
    s->v[VR_X] = s->v[VR_X0];
    s->v[VR_COUNT] = 0;
    s->pre_above = s->v[VR_X] > s->v[VR_THR];
    outputs(s);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c;
    outputs(s);
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || vr[i] == VR_Y || vr[i] == VR_COUNT) {
            logmsg(s, fmi2Error, "logStatusError", "cannot set value reference %g", (double)vr[i]);
            return fmi2Error;
        }
        s->v[vr[i]] = value[i];
    }
    return fmi2OK;
}
#include "fmi2_unsupported.inc"

/* ---- Model Exchange ---- */
fmi2Status fmi2EnterEventMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) {
    Inst *s = c;
    int above = s->v[VR_X] > s->v[VR_THR];
    e->newDiscreteStatesNeeded = fmi2False; e->terminateSimulation = fmi2False;
    e->nominalsOfContinuousStatesChanged = fmi2False; e->valuesOfContinuousStatesChanged = fmi2False;
    e->nextEventTimeDefined = fmi2False; e->nextEventTime = 0;
    if (s->pre_above && !above) {
        s->v[VR_X] += s->v[VR_JUMP];
        s->v[VR_COUNT] += 1;
        e->valuesOfContinuousStatesChanged = fmi2True;
        logmsg(s, fmi2OK, "logEvents", "state event at t=%.6f", s->time);
    }
    s->pre_above = s->v[VR_X] > s->v[VR_THR];
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean nosp, fmi2Boolean *enter, fmi2Boolean *term) {
    *enter = fmi2False; *term = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Inst *)c)->time = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) { ((Inst *)c)->v[VR_X] = x[0]; return fmi2OK; }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Inst *s = c;
    if (check(s)) return fmi2Error;
    outputs(s); dx[0] = s->v[VR_DX]; return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    Inst *s = c; z[0] = s->v[VR_X] - s->v[VR_THR]; return fmi2OK;
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { x[0] = ((Inst *)c)->v[VR_X]; return fmi2OK; }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { x[0] = 1.0; return fmi2OK; }

/* ---- Co-Simulation: exact solution over substeps of 1 ms, events at substep ends ---- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean nosp) {
    Inst *s = c;
    double a = s->v[VR_A], u = s->v[VR_U];
    int n = (int)ceil(h / 1e-3 - 1e-9), i;
    double dt = h / n;
    s->time = t;
    if (check(s)) return fmi2Error;
    for (i = 0; i < n; i++) {
        double x = s->v[VR_X];
        s->v[VR_X] = a != 0 ? u / a + (x - u / a) * exp(-a * dt) : x + u * dt;
        s->time = t + (i + 1) * dt;
        if (s->pre_above && !(s->v[VR_X] > s->v[VR_THR])) {
            s->v[VR_X] += s->v[VR_JUMP]; s->v[VR_COUNT] += 1;
        }
        s->pre_above = s->v[VR_X] > s->v[VR_THR];
    }
    s->time = t + h;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return fmi2Error; }
"""

TANK_MD = r"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Tank" guid="{tank-test-0001}" numberOfEventIndicators="1" variableNamingConvention="flat">
  <ModelExchange modelIdentifier="Tank"/>
  <CoSimulation modelIdentifier="Tank" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="m"><BaseUnit m="1"/></Unit><Unit name="s"><BaseUnit s="1"/></Unit><Unit name="1/s"><BaseUnit s="-1"/></Unit><Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit></UnitDefinitions>
  <LogCategories><Category name="logEvents"/><Category name="logStatusError"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="a" valueReference="0" causality="parameter" variability="tunable"><Real start="0.5" unit="1/s"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="1" causality="parameter" variability="tunable"><Real start="2.0"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="2" causality="parameter" variability="fixed"><Real start="1.0" unit="m"/></ScalarVariable>
    <ScalarVariable name="threshold" valueReference="3" causality="parameter" variability="fixed"><Real start="-1e300" unit="m"/></ScalarVariable>
    <ScalarVariable name="jump" valueReference="4" causality="parameter" variability="fixed"><Real start="0" unit="m"/></ScalarVariable>
    <ScalarVariable name="fail_time" valueReference="5" causality="parameter" variability="fixed"><Real start="1e300" unit="s"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="6" causality="input" variability="continuous"><Real start="0" unit="m/s"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="7" causality="output" variability="continuous" initial="calculated"><Real unit="m"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="8" causality="output" variability="continuous" initial="calculated"><Real unit="m"/></ScalarVariable>
    <ScalarVariable name="count" valueReference="9" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="10" causality="local" variability="continuous" initial="calculated"><Real derivative="8" unit="m/s"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies="7 8" dependenciesKind="dependent dependent"/>
      <Unknown index="10" dependencies=""/>
    </Outputs>
    <Derivatives><Unknown index="11" dependencies="7 8"/></Derivatives>
    <InitialUnknowns>
      <Unknown index="8"/>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def tank_fmu(tmp_path_factory):
    """FMI 2.0 CS+ME FMU: dx/dt = -a x + u, y = x + k u; when x falls below `threshold`,
    x jumps by `jump` (a state event); fmi2Error at t >= fail_time."""
    return str(c_fmu(tmp_path_factory.mktemp("tank"), "Tank", TANK_C, TANK_MD))


def test_model_exchange_state_event_is_located_and_handled(tank_fmu, caplog):
    a, thr, jump = 0.5, 0.6, 0.5
    s = System(0.1)
    tank = s.add(FmuBlock("tank", tank_fmu, interface="me",
                          start={"threshold": thr, "jump": jump}, rtol=1e-9, atol=1e-12))
    with caplog.at_level(logging.DEBUG, logger="cosim.fmu"):
        r = s.run(3.0)
    # x = exp(-a t) reaches the threshold at te1, jumps to thr + jump, decays again
    te1 = math.log(1.0 / thr) / a
    te2 = te1 + math.log((thr + jump) / thr) / a
    assert tank.n_state_events == 2
    assert tank.event_times == pytest.approx([te1, te2], abs=1e-9)
    t = r.time
    exact = np.where(t < te1, np.exp(-a * t), (thr + jump) * np.exp(-a * (t - te1)))
    exact = np.where(t < te2, exact, (thr + jump) * np.exp(-a * (t - te2)))
    assert np.max(np.abs(r["tank.x"] - exact)) < 1e-8
    assert np.array_equal(r["tank.count"], (t > te1) * 1.0 + (t > te2) * 1.0)
    # the FMU's own (formatted) log message reached Python logging
    assert any("state event at t=1.0216" in m for m in caplog.messages)


def test_tank_feedthrough_dependencies_and_cs_error(tank_fmu):
    blk = FmuBlock("tank", tank_fmu)
    assert blk.dependencies == {"x": (), "y": ("u",), "count": ()}
    assert blk.direct_inputs == ("u",) and blk.feedthrough is False
    s = System(0.1)
    s.add(blk)
    s.add(Constant("u", u=1.0))
    s.connect("u.u", "tank.u")
    s.set("tank.fail_time", 0.5)
    with pytest.raises(FmuError) as ei:
        s.run(1.0)
    e = ei.value
    assert (e.function, e.time, e.fmu_message) == ("fmi2DoStep", 0.5, "tank failure at t=0.5")
    assert e.result.time[-1] == pytest.approx(0.5)
    # x' = -a x + u with u = 1 held: exact values up to the failure
    t = e.result.time
    assert np.allclose(e.result["tank.x"], 2.0 + (1.0 - 2.0) * np.exp(-0.5 * t), atol=1e-12)


def test_initialization_error_is_reported_and_cleaned_up(battery_fmu):
    s = System(1.0)
    p = s.add(FmuBlock("plant", battery_fmu, start={"m": -1.0}))
    with pytest.raises(FmuError) as ei:
        s.run(10.0)
    e = ei.value
    assert e.block == "plant" and e.function == "fmi2ExitInitializationMode" and e.time == 0.0
    assert e.fmu_message and "m" in e.fmu_message and len(e.result) == 0
    assert p._fmu is None and p._unzipdir is None


class _Coolant(Block):
    """A feedthrough controller without initial_outputs: T_inf from the measured T."""

    inputs, outputs, feedthrough = ("T",), ("T_inf",), True

    def step(self, t, dt, u):
        return (u[0] - 5.0,)


def test_an_fmu_in_a_loop_is_initialized_with_its_start_values_not_zeros(battery_fmu):
    """The loop plant.T -> coolant -> plant.T_inf is cut at the plant (its T does not
    depend on T_inf at t0): the plant is initialized before the controller has a value,
    and its input then keeps its start value (master docstring). Before, the controller's
    empty output slot was fed: the plant refused to initialize with T_inf = 0 K."""
    from cosim.recorder import Observer

    plant = FmuBlock("plant", battery_fmu, inputs=["T_inf"], outputs=["T"])
    seen = {}

    class AtInit(Observer):
        def start(self, names, t0):
            seen["T_inf"] = plant.get("T_inf")  # what the FMU was initialized with

        def step(self, t, values):
            pass

    s = System(1.0)
    s.add(plant)
    s.add(_Coolant("cool"))
    s.connect("plant.T", "cool.T")
    s.connect("cool.T_inf", "plant.T_inf")
    s.observers.append(AtInit())
    r = s.run(2.0)
    assert seen["T_inf"] == pytest.approx(CELL.T_ambient_K)
    assert r["plant.T_inf"][0] == pytest.approx(r["plant.T"][0] - 5.0)  # then the loop


def test_a_whole_array_port_reads_as_one_array_view(own_fmus):
    """result["b.y"] of an FMI 3 array port: (samples, 3), the recorded columns without a
    copy, equal to its elements (the own StateSpace test FMU with C = 0: y = D u)."""
    path = own_fmus / "fmi3" / "StateSpace.fmu"
    s = System(0.1)
    s.add(FmuBlock("a", path, start={"C": [0.0] * 6, "D": [2.0, 0, 0, 0, 3.0, 0, 0, 0, 4.0]}))
    s.add(FmuBlock("b", path, start={"C": [0.0] * 6, "D": [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]}))
    s.at(0.0, "a.u", [1.0, 2.0, 3.0])
    s.connect("a.y", "b.u")
    r = s.run(0.5)
    y = r["b.y"]
    assert y.shape == (len(r), 3)
    assert all(np.array_equal(y[:, i], r[f"b.y[{i}]"]) for i in range(3))
    assert np.shares_memory(y, r["b.y[0]"])  # one copy of the samples
    assert list(r.final("b.y")) == [6.0, 2.0, 12.0]  # swap01(diag(2, 3, 4) @ (1, 2, 3))
    with pytest.raises(KeyError, match="'b.z' was not recorded"):
        r["b.z"]
