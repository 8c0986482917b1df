"""The FMU layer on FMUs from other tools (the shared corpus) and on the project's own
conformance FMUs (models/testfmus; both found through tests/corpus/shared.py): each test
is one defect of issue 12 that such FMUs showed, checked against fmpy, a closed form or
the FMU's own parameters."""
from __future__ import annotations

import logging
import math
import shutil
import zipfile

import fmpy
import numpy as np
import pytest

from cosim import archive
from cosim.blocks import Block, Constant
from cosim.fmu import FmuBlock, ModelExchangeIntegrator
from cosim.master import FmuError, System
from tests.corpus.shared import corpus, own

OWN2 = ("fmi2",)  # the own test FMUs of each FMI version
OWN3 = ("fmi3",)


class Hold(Block):
    """Records what it receives (a Python block with Real inputs)."""

    feedthrough = True

    def __init__(self, name, inputs):
        super().__init__(name)
        self.inputs = tuple(inputs)
        self.outputs = ()
        self.seen = []

    def step(self, t, dt, u):
        self.seen.append(list(u))
        return ()


def fmpy_cs(path, t_end, h, **kw):
    return fmpy.simulate_fmu(str(path), validate=False, fmi_type="CoSimulation", stop_time=t_end,
                             output_interval=h, logger=lambda *a: None, **kw)


# ---- 1. ME events of an FMU without continuous states -------------------------------------------
def test_me_state_events_without_continuous_states_switch_the_pulse():
    path = own("fmi2", "Pulse.fmu")
    blk = FmuBlock("p", path, interface="me")
    assert blk.n_states == 0 and blk.n_event_indicators > 0
    s = System(0.01)
    s.add(blk)
    r = s.run(2.0)
    # high on [k period, (k + duty) period): switches at 0.5, 1.0, 1.5, 2.0 s
    period, duty = (float(blk.variables[n].start) for n in ("period", "duty"))
    assert (period, duty) == (1.0, 0.5)
    expected = [0.5, 1.0, 1.5, 2.0]
    assert blk.n_state_events == len(expected)
    # each a state event 1e-9 period before its instant (y is right-continuous there)
    assert np.allclose(blk.event_times, expected, rtol=0, atol=2e-9 * period)
    t = r.time
    away = np.min(np.abs(t[:, None] - np.array(expected)[None, :]), axis=1) > 1e-6
    high = np.mod(t, period) < duty * period
    assert np.array_equal(r["p.y"][away], np.where(high, 1.0, 0.0)[away])
    ref = fmpy.simulate_fmu(str(path), validate=False, fmi_type="ModelExchange", stop_time=2.0,
                            output_interval=0.01, relative_tolerance=1e-9, record_events=False)
    assert np.array_equal(r["p.y"], ref["y"])  # at the switching instants too
    assert [r["p.y"][k] for k in (50, 100, 150, 200)] == [0.0, 1.0, 0.0, 1.0]  # the new value there


# ---- 2. ME discrete inputs only in event mode --------------------------------------------------------
@pytest.mark.parametrize("where", [OWN2, OWN3])
def test_me_discrete_inputs_are_set_in_event_mode(where):
    path = own(*where, "Feedthrough.fmu")
    s = System(0.1)
    s.add(FmuBlock("fb", path, interface="me"))
    s.at(0.5, "fb.Float64_discrete_input", 3.0)
    s.at(0.5, "fb.Int32_input", 7)
    s.at(0.7, "fb.Boolean_input", True)
    s.at(0.3, "fb.Float64_continuous_input", 2.5)
    r = s.run(1.0)
    t = r.time
    # a state block: the output at tick t is the one after the step that started at t - h
    assert np.array_equal(r["fb.Float64_discrete_output"], np.where(t > 0.55, 3.0, 0.0))
    assert np.array_equal(r["fb.Int32_output"], np.where(t > 0.55, 7, 0))
    assert np.array_equal(r["fb.Boolean_output"], t > 0.75)
    assert np.array_equal(r["fb.Float64_continuous_output"], np.where(t > 0.35, 2.5, 0.0))
    assert r["fb.Int32_output"].dtype == np.int64 and r["fb.Boolean_output"].dtype == np.bool_


# ---- 3, 4. termination: a stop at the end of the step, its outputs kept -----------------------------------
@pytest.mark.parametrize("where", [OWN2, OWN3])
@pytest.mark.parametrize("interface", ["cs", "me"])
def test_stair_terminates_at_the_end_of_the_step_like_fmpy(where, interface):
    path = own(*where, "Stair.fmu")
    h = 0.2
    s = System(h)
    s.add(FmuBlock("st", path, interface=interface))
    r = s.run(10.0)
    # the reference: fmpy's CS run (fmpy's ME run records the last row before the
    # terminating event's iteration, i.e. counter 9 at 9 s instead of 10)
    ref = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=10.0, output_interval=h)
    assert r.stop is not None and r.stop.name == "st.terminateSimulation"
    assert r.stop.time == pytest.approx(ref["time"][-1], abs=1e-12) == pytest.approx(9.0)
    assert np.allclose(r.time, ref["time"], rtol=0, atol=1e-9)
    assert np.array_equal(r["st.counter"], ref["counter"])  # the last interval's output included


# ---- 5. ports of every type --------------------------------------------------------------------------------
def test_fmi3_ports_of_every_numeric_type_connect_and_record_typed():
    path = own(*OWN3, "Feedthrough.fmu")
    s = System(0.1)
    a = s.add(FmuBlock("a", path))
    s.add(FmuBlock("b", path))
    assert {a.port_kinds[n] for n in a.inputs} == {"real", "integer", "boolean"}
    assert "String_input" not in a.inputs and "Binary_input" not in a.inputs
    values = {"Int8": -100, "UInt8": 200, "Int16": -30000, "UInt16": 60000, "Int32": -2_000_000_000,
              "UInt32": 4_000_000_000, "Int64": -(2 ** 52), "UInt64": 2 ** 52, "Enumeration": 2}
    for typ, x in values.items():
        s.at(0.0, f"a.{typ}_input", x)
        s.connect(f"a.{typ}_output", f"b.{typ}_input")
    s.at(0.0, "a.Boolean_input", True)
    s.connect("a.Boolean_output", "b.Boolean_input")
    s.at(0.0, "a.Float32_continuous_input", 0.1)
    s.connect("a.Float32_continuous_output", "b.Float32_continuous_input")
    r = s.run(0.5)
    for typ, x in values.items():
        col = r[f"b.{typ}_output"]
        assert col.dtype == np.int64 and col[-1] == x, typ
    assert r["b.Boolean_output"][-1] and r["b.Boolean_output"].dtype == np.bool_
    assert r["b.Float32_continuous_output"][-1] == pytest.approx(0.1, rel=1e-7)  # Float32 precision


def test_integer_output_converts_to_a_real_input_and_real_to_integer_needs_a_mapping():
    path = own(*OWN2, "Feedthrough.fmu")
    s = System(0.1)
    s.add(FmuBlock("fb", path))
    hold = s.add(Hold("hold", ["i", "b"]))
    s.at(0.0, "fb.Int32_input", 42)
    s.at(0.0, "fb.Boolean_input", True)
    s.connect("fb.Int32_output", "hold.i")
    s.connect("fb.Boolean_output", "hold.b")
    s.run(0.3)
    assert hold.seen[-1] == [42.0, 1.0]

    s2 = System(0.1)
    s2.add(FmuBlock("fb", path))
    s2.add(Constant("c", y=2.6))
    with pytest.raises(TypeError, match=r"c\.y -> fb\.Int32_input: a Real output cannot drive the "
                                        r"Integer input"):
        s2.connect("c.y", "fb.Int32_input")  # refused when the connection is made
    s3 = System(0.1)
    s3.add(FmuBlock("fb", path))
    s3.add(Constant("c", y=2.6))
    s3.connect("c.y", "fb.Int32_input", gain=1.0)  # explicit: the FMU block rounds
    r = s3.run(0.3)
    assert list(r["fb.Int32_output"][1:]) == [3, 3, 3]


def test_simulink_fmu_with_enumeration_inputs_runs_like_fmpy():
    path = corpus("tools", "embrace__0002_ECS_SW.fmu")
    blk = FmuBlock("ecs", path)
    assert blk.port_kinds["Input.Aircraft_State"] == "integer"
    s = System(0.1)
    s.add(blk)
    s.at(2.0, "ecs.Input.Aircraft_State", 1)
    s.at(1.0, "ecs.Input.TLiquid", 300.0)
    r = s.run(5.0)
    inp = np.array([(0.0, 0.0, 0), (1.0, 300.0, 0), (2.0, 300.0, 1), (5.0, 300.0, 1)],
                   dtype=[("time", float), ("Input.TLiquid", float), ("Input.Aircraft_State", np.int32)])
    ref = fmpy_cs(path, 5.0, 0.1, input=inp)
    assert np.isfinite(r["ecs.TCoolingPack"]).all()
    # fmpy sets inputs from its table at the start of each step, like the master's events
    assert np.allclose(r["ecs.TCoolingPack"], ref["TCoolingPack"], rtol=1e-9, atol=0)


# ---- 6. FMI 3 arrays ------------------------------------------------------------------------------------
def _state_space_exact(md, u, t):
    """y(t) of x' = A x + B u, y = C x + D u with u constant, from the model description's
    start values (row-major arrays): x = e^{At} x0 + A^-1 (e^{At} - I) B u."""
    from scipy.linalg import expm

    var = {v.name: v for v in md.modelVariables}
    nx, nu, ny = (int(var[k].start) for k in ("nx", "nu", "ny"))
    mat = {k: np.array([float(x) for x in var[k].start.split()]) for k in ("A", "B", "C", "D", "x")}
    A, B = mat["A"].reshape(nx, nx), mat["B"].reshape(nx, nu)
    C, D = mat["C"].reshape(ny, nx), mat["D"].reshape(ny, nu)
    x = np.array([expm(A * tk) @ mat["x"] + np.linalg.solve(A, (expm(A * tk) - np.eye(len(A))) @ B @ u)
                  for tk in t])
    return x @ C.T + D @ u


def test_fmi3_array_ports_carry_the_shape_of_their_dimensions():
    path = own(*OWN3, "StateSpace.fmu")
    blk = FmuBlock("ss", path)
    assert blk.port_shapes == {"u": (3,), "y": (3,)}
    s = System(0.02)
    s.add(blk)
    u = np.array([1.0, -2.0, 0.5])
    s.at(0.0, "ss.u", list(u))
    r = s.run(10.0)
    ref = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", output_interval=0.02, stop_time=10.0,
                            start_values={"u": list(u)})
    ys = np.column_stack([r[f"ss.y[{i}]"] for i in range(3)])
    assert np.allclose(ys, ref["y"], rtol=1e-12, atol=0)
    # the matrices are read row-major, as FMI 3 stores arrays: the closed form, within the
    # FMU's fixed-step Heun (h = 1 ms: global error O(h^2))
    exact = _state_space_exact(archive.read_model_description(path), u, r.time)
    assert np.max(np.abs(ys - exact)) < 1e-5 and np.ptp(exact, axis=0).min() > 0.5
    me = System(0.02)
    me.add(FmuBlock("ss", path, interface="me", rtol=1e-10, atol=1e-12))
    me.at(0.0, "ss.u", list(u))
    rm = me.run(10.0)
    assert np.max(np.abs(np.column_stack([rm[f"ss.y[{i}]"] for i in range(3)]) - exact)) < 1e-8

    s2 = System(0.02)
    s2.add(FmuBlock("ss", path))
    s2.add(Hold("hold", ["x"]))
    with pytest.raises(ValueError, match=r"ss\.y -> hold\.x: shapes differ \(ss\.y: \(3,\), hold\.x: scalar\)"):
        s2.connect("ss.y", "hold.x")
    s3 = System(0.02)  # blocks added after the connection: refused when the system is built
    s3.connect("ss.y", "hold.x")
    s3.add(FmuBlock("ss", path))
    s3.add(Hold("hold", ["x"]))
    with pytest.raises(ValueError, match=r"ss\.y -> hold\.x: shapes differ"):
        s3.run(1.0)


def test_array_ports_of_an_isolated_fmu_equal_the_in_process_ones():
    # the worker's shared memory holds one double per element of an array port
    runs = []
    for isolate in (False, True):
        s = System(0.1)
        s.add(FmuBlock("ss", own(*OWN3, "StateSpace.fmu"), isolate=isolate))
        r = s.run(1.0)
        names = list(r.names)
        runs.append(np.column_stack([r[n] for n in names]))
    y = [j for j, n in enumerate(names) if n.startswith("ss.y[")]
    assert len(names) == 1 + 3 + 3 and len(y) == 3  # time, u[0..2], y[0..2]
    assert np.ptp(runs[0][:, y], axis=0).max() > 1.0  # the state moves the outputs
    assert np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize("where", [OWN2, OWN3])
def test_isolated_fmu_stops_at_the_end_of_the_terminating_step(where):
    s = System(0.2)
    s.add(FmuBlock("st", own(*where, "Stair.fmu"), isolate=True))
    r = s.run(10.0)
    assert r.stop.name == "st.terminateSimulation" and r.stop.time == pytest.approx(9.0)
    assert r["st.counter"][-1] == 10  # the output of the last step, fetched from the worker


def test_fmi3_array_connection_moves_every_element():
    # StateSpace with C = 0 is the static y = D u: a scales, b permutes
    path = own(*OWN3, "StateSpace.fmu")
    s = System(0.1)
    a = s.add(FmuBlock("a", path, start={"C": [0.0] * 6, "D": [2.0, 0, 0, 0, 3.0, 0, 0, 0, 4.0]}))
    s.add(FmuBlock("b", path, start={"C": [[0.0, 0.0]] * 3, "D": [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]}))
    s.at(0.0, "a.u", [1.0, 2.0, 3.0])
    s.connect("a.y", "b.u")
    r = s.run(0.5)
    assert a.port_shapes["y"] == (3,)
    # swap01(diag(2, 3, 4) @ (1, 2, 3))
    assert (r["b.y[0]"][-1], r["b.y[1]"][-1], r["b.y[2]"][-1]) == (6.0, 2.0, 12.0)


# ---- 7. DefaultExperiment tolerance ------------------------------------------------------------------------
def test_default_experiment_tolerance_is_passed_unless_given():
    path = corpus("tools", "dcmotor__emachine_model.fmu")
    assert FmuBlock("m", path).tolerance == 1e-4  # <DefaultExperiment tolerance="0.0001">
    assert FmuBlock("m", path, tolerance=1e-7).tolerance == 1e-7
    s = System(0.002)
    s.add(FmuBlock("m", path))
    s.at(0.0, "m.U", 10.0)
    s.at(0.0, "m.w", 5.0)
    r = s.run(1.0)
    inp = np.array([(0.0, 10.0, 5.0), (1.0, 10.0, 5.0)], dtype=[("time", float), ("U", float), ("w", float)])
    ref = fmpy_cs(path, 1.0, 0.002, input=inp)  # fmpy passes the DefaultExperiment tolerance too
    scale = np.max(np.abs(ref["I"]))
    assert scale > 0 and np.max(np.abs(r["m.I"] - ref["I"])) / scale < 1e-9


# ---- 8. a stop time off the grid ---------------------------------------------------------------------------
def test_stop_time_off_the_grid_shortens_the_last_step():
    path = own(*OWN2, "Dahlquist.fmu")
    s = System(0.3)
    s.add(FmuBlock("d", path))
    r = s.run(1.0, finish=False)
    ref = fmpy_cs(path, 1.0, 0.3)  # fmpy shortens its last step too
    assert r.t_end == 1.0 and np.allclose(r.time, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-12)
    assert np.allclose(r["d.x"], ref["x"], rtol=1e-14)
    # the FMU's explicit Euler (k = 1, fixed internal step 0.1 s): x(t) = 0.9^(t/0.1); the
    # shortened last step takes one internal step (a full 0.3 s step would give 0.9^12)
    assert r["d.x"][-1] == pytest.approx(0.9 ** 10, rel=1e-14)
    with pytest.raises(RuntimeError, match="ended off the time grid"):
        s.run(2.0)
    s.close()

    me = System(0.3)
    me.add(FmuBlock("d", path, interface="me", rtol=1e-10, atol=1e-12))
    assert me.run(1.0)["d.x"][-1] == pytest.approx(math.exp(-1.0), rel=1e-8)

    st = System(0.3)  # the case: Stair with h = 0.3 to 10 s terminates at 9 s
    st.add(FmuBlock("st", own(*OWN2, "Stair.fmu")))
    assert st.run(10.0).stop.time == pytest.approx(9.0)


def test_stop_time_off_the_grid_with_a_slower_block_is_refused():
    s = System(0.1)
    s.add(Constant("c", y=1.0), period=0.2)
    with pytest.raises(ValueError, match="period 0.2 s: a shortened last step needs every block"):
        s.run(0.25)


# ---- 9, 10. archive checks ---------------------------------------------------------------------------------
def test_byte_identical_duplicate_entries_are_accepted(tmp_path):
    path = own(*OWN3, "Roberts.fmu")  # built with its model description written twice
    with zipfile.ZipFile(path) as z:
        names = [i.filename for i in z.infolist()]
    assert len(names) > len(set(names))  # the archive repeats entries
    info = archive.check_fmu(path)
    assert info.interfaces == ("cs", "me")
    s = System(1e-3, start_time=1e-5)  # a short horizon: the problem is stiff
    s.add(FmuBlock("rob", path))
    r = s.run(1e-5 + 0.01)
    ref = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", start_time=1e-5, stop_time=1e-5 + 0.01,
                            output_interval=1e-3)
    assert np.allclose(r["rob.y1"], ref["y1"], rtol=1e-12)

    differing = tmp_path / "differing.fmu"
    shutil.copy(path, differing)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with zipfile.ZipFile(differing, "a") as z:
            z.writestr("modelDescription.xml", b"<other/>")
    with pytest.raises(archive.FmuArchiveError, match="'modelDescription.xml' appears twice in the "
                                                      "archive with different contents"):
        archive.check_archive(differing)


def test_missing_binary_hint_names_the_fmpy_function_that_exists(tmp_path):
    from cosim.exchange.testfmus import TESTFMUS_DIR

    src = own(*OWN2, "Dahlquist.fmu")
    stripped = tmp_path / "sources_only.fmu"  # the binary replaced by the model's C source
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(stripped, "w") as zo:
        for item in zi.infolist():
            if not item.filename.startswith("binaries/"):
                zo.writestr(item, zi.read(item))
        zo.write(TESTFMUS_DIR / "dahlquist" / "model.c", "sources/model.c")
    with zipfile.ZipFile(stripped) as z:
        assert any(n.startswith("sources/") for n in z.namelist())
    with pytest.raises(archive.FmuArchiveError, match=r"fmpy\.build\.build_platform_binary") as ei:
        archive.check_fmu(stripped)
    import fmpy.build
    assert callable(fmpy.build.build_platform_binary)  # the hint names a function that exists
    assert "compile_platform_binary" not in str(ei.value)


def test_scheduled_execution_only_fmu_is_reported_as_such():
    path = own(*OWN3, "Ticker.fmu")
    with pytest.raises(ValueError, match="Scheduled Execution FMU only"):
        FmuBlock("clk", path)
    with pytest.raises(archive.FmuArchiveError, match="declares only <ScheduledExecution>"):
        archive.check_fmu(path)


# ---- issue 11: a failing set names what was set ----------------------------------------------------------
def test_failing_set_names_the_variables_and_values(battery_fmu, caplog):
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu, outputs=["SOC"]))
    s.at(2.0, "plant.C1", 1000.0)  # a fixed parameter: the plant refuses it after initialization
    with caplog.at_level(logging.CRITICAL, logger="cosim.fmu"), pytest.raises(FmuError) as ei:
        s.run(5.0)
    e = ei.value
    assert e.function == "fmi2SetReal" and e.time == pytest.approx(2.0)
    assert "while setting C1 = 1000.0" in str(e) and "C1 cannot be set" in str(e)
    assert list(e.result.time) == [0.0, 1.0]  # the ticks before the failing event, kept

    # the fast path: all inputs of the block and their values
    s = System(1.0, check_finite=False)
    s.add(FmuBlock("plant", battery_fmu, inputs=["I", "T_inf"], outputs=["SOC"]))
    s.at(0.0, "plant.T_inf", 298.15)
    s.at(3.0, "plant.I", math.nan)
    with caplog.at_level(logging.CRITICAL, logger="cosim.fmu"), pytest.raises(FmuError) as ei:
        s.run(5.0)
    assert ei.value.function == "fmi2SetReal" and ei.value.time == pytest.approx(3.0)
    assert "while setting I = nan, T_inf = 298.15" in str(ei.value)


# ---- the ME integrator on its own ---------------------------------------------------------------------
def test_model_exchange_integrator_runs_without_the_master():
    from fmpy.fmi2 import FMU2Model
    from fmpy import extract, read_model_description

    path = own(*OWN2, "BouncingBall.fmu")
    md = read_model_description(str(path))
    h0, g = (float(next(v.start for v in md.modelVariables if v.name == n)) for n in ("h", "g"))
    d = extract(str(path))
    try:
        fmu = FMU2Model(guid=md.guid, unzipDirectory=d, modelIdentifier=md.modelExchange.modelIdentifier,
                        instanceName="bb")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        me = ModelExchangeIntegrator.for_fmpy(fmu, md, rtol=1e-10, atol=1e-12)
        me.initialize(0.0)
        for k in range(100):
            me.advance(k * 0.01, 0.01)
        # first bounce of h'' = g from h0, v = 0: t = sqrt(2 h0 / |g|)
        assert me.event_times[0] == pytest.approx(math.sqrt(2 * h0 / abs(g)), abs=1e-9)
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)
