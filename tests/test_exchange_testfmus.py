"""The project's own conformance FMUs (models/testfmus, cosim/exchange/testfmus.py): what
the builder guarantees (valid model descriptions, the archive variant, the cache) and what
each model claims that the master's tests do not reach (every FMI 3 type through fmpy,
Scheduled Execution, the Jacobian, the bounces in Co-Simulation, the glue's refusals)."""
from __future__ import annotations

import math
import os
import shutil
import zipfile
from ctypes import c_double

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from cosim.exchange import testfmus
from tests.test_conformance_corpus import bouncing_ball_times


def test_every_model_description_passes_fmpy_validation(own_fmus):
    fmus = sorted(own_fmus.rglob("*.fmu"))
    # every model folder, in each FMI version it has a model description for
    expected = {f"fmi{x.stem[-1]}/{read_model_description(str(x)).modelName}.fmu"
                for f in testfmus.model_folders() for x in f.glob("fmi[23].xml")}
    assert {str(p.relative_to(own_fmus)) for p in fmus} == expected and len(expected) >= 14
    for p in fmus:
        assert validate_fmu(str(p)) == [], p.name


def test_only_roberts_repeats_an_entry_byte_for_byte(own_fmus):
    for p in own_fmus.rglob("*.fmu"):
        with zipfile.ZipFile(p) as z:
            names = [i.filename for i in z.infolist()]
            repeated = {n for n in names if names.count(n) > 1}
            assert repeated == ({"modelDescription.xml"} if p.name == "Roberts.fmu" else set()), p
            if repeated:
                copies = [z.open(i).read() for i in z.infolist() if i.filename == "modelDescription.xml"]
                assert len(copies) == 2 and copies[0] == copies[1]


def test_a_second_build_reuses_the_compiled_libraries(own_fmus, tmp_path):
    again = testfmus.build_test_fmus(tmp_path)
    for rel, p in again.items():
        with zipfile.ZipFile(p) as a, zipfile.ZipFile(own_fmus / rel) as b:
            lib = next(n for n in a.namelist() if n.startswith("binaries/"))
            assert a.read(lib) == b.read(lib) and a.comment == b.comment  # the same digest, the same binary
    # an edited model is a new digest (the cache cannot serve a stale binary)
    src = tmp_path / "models"
    shutil.copytree(testfmus.TESTFMUS_DIR / "dahlquist", src / "dahlquist")
    before = testfmus._digest(src / "dahlquist", "2")
    with open(src / "dahlquist" / "model.c", "a") as f:
        f.write("/* edited */\n")
    assert testfmus._digest(src / "dahlquist", "2") != before


def _fmi3(path, kind="cs"):
    from fmpy.fmi3 import FMU3Model, FMU3ScheduledExecution, FMU3Slave

    md = read_model_description(str(path))
    d = extract(str(path))
    cls = {"cs": FMU3Slave, "me": FMU3Model, "se": FMU3ScheduledExecution}[kind]
    iface = {"cs": md.coSimulation, "me": md.modelExchange, "se": md.scheduledExecution}[kind]
    fmu = cls(guid=md.guid, unzipDirectory=d, modelIdentifier=iface.modelIdentifier, instanceName="t")
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, d


def test_fmi3_feedthrough_carries_every_type_and_width(own_fmus):
    """Extreme values of every integer width, Float32 rounding, Boolean, String, Binary and
    Enumeration, set and read back through fmpy (the master has no String/Binary ports)."""
    fmu, vr, d = _fmi3(own_fmus / "fmi3" / "Feedthrough.fmu")
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        values = {"Int8": -128, "UInt8": 255, "Int16": -32768, "UInt16": 65535, "Int32": -2 ** 31,
                  "UInt32": 2 ** 32 - 1, "Int64": -2 ** 63, "UInt64": 2 ** 64 - 1}
        for typ, x in values.items():
            getattr(fmu, f"set{typ}")([vr[f"{typ}_input"]], [x])
        fmu.setFloat32([vr["Float32_continuous_input"]], [0.1])
        fmu.setFloat64([vr["Float64_discrete_input"]], [math.pi])
        fmu.setBoolean([vr["Boolean_input"]], [True])
        fmu.setString([vr["String_input"]], ["héllo, wörld"])
        fmu.setBinary([vr["Binary_input"]], [bytes([0, 1, 254, 255])])
        fmu.setInt64([vr["Enumeration_input"]], [3])
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
        for typ, x in values.items():
            assert getattr(fmu, f"get{typ}")([vr[f"{typ}_output"]]) == [x], typ
        assert fmu.getFloat32([vr["Float32_continuous_output"]])[0] == np.float32(0.1)
        assert fmu.getFloat64([vr["Float64_discrete_output"]]) == [math.pi]
        assert fmu.getBoolean([vr["Boolean_output"]]) == [True]
        assert fmu.getString([vr["String_output"]]) == ["héllo, wörld"]
        assert fmu.getBinary([vr["Binary_output"]]) == [bytes([0, 1, 254, 255])]
        assert fmu.getInt64([vr["Enumeration_output"]]) == [3]
        with pytest.raises(FMICallException):  # an output cannot be set
            fmu.setInt8([vr["Int8_output"]], [1])
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)


def test_a_discrete_input_is_refused_in_continuous_time_mode(own_fmus):
    """FMI 2.0 sec. 3.2.3: discrete inputs change at events only; a continuous one may be
    set in Continuous-Time Mode."""
    from fmpy.fmi2 import FMU2Model

    path = own_fmus / "fmi2" / "Feedthrough.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(str(path))
    try:
        fmu = FMU2Model(guid=md.guid, unzipDirectory=d, modelIdentifier="Feedthrough", instanceName="t")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.newDiscreteStates()
        fmu.enterContinuousTimeMode()
        fmu.setReal([vr["Float64_continuous_input"]], [1.5])
        with pytest.raises(FMICallException):
            fmu.setReal([vr["Float64_discrete_input"]], [2.5])
        fmu.enterEventMode()
        fmu.setReal([vr["Float64_discrete_input"]], [2.5])  # at an event it may
        assert fmu.getReal([vr["Float64_discrete_output"], vr["Float64_continuous_output"]]) == [2.5, 1.5]
        fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)


def test_scheduled_execution_counts_the_clock_activations(own_fmus):
    fmu, vr, d = _fmi3(own_fmus / "fmi3" / "Ticker.fmu", "se")
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        for t in (0.5, 1.0, 1.5, 2.0):
            fmu.activateModelPartition(vr["tick"], t)
        assert fmu.getInt32([vr["count"]]) == [4] and fmu.getFloat64([vr["last_tick"]]) == [2.0]
        with pytest.raises(FMICallException):  # time does not run backwards
            fmu.activateModelPartition(vr["tick"], 1.0)
        fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)


def test_roberts_directional_derivatives_are_its_jacobian(own_fmus):
    """fmi3GetDirectionalDerivative with unit seeds: the columns of Robertson's Jacobian
    at a state, computed here from the FMU's parameters."""
    fmu, vr, d = _fmi3(own_fmus / "fmi3" / "Roberts.fmu", "me")
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.updateDiscreteStates()
        fmu.enterContinuousTimeMode()
        y = np.array([0.7, 2.5e-5, 0.3 - 2.5e-5])

        def derivatives(x):
            fmu.setContinuousStates((c_double * 3)(*x), 3)
            out = (c_double * 3)()
            fmu.getContinuousStateDerivatives(out, 3)
            return np.array(out)
        f0 = derivatives(y)
        k1, k2, k3 = fmu.getFloat64([vr["k1"], vr["k2"], vr["k3"]])
        J = np.array([[-k1, k3 * y[2], k3 * y[1]],
                      [k1, -k3 * y[2] - 2 * k2 * y[1], -k3 * y[1]],
                      [0.0, 2 * k2 * y[1], 0.0]])
        ders = [vr["der(y1)"], vr["der(y2)"], vr["der(y3)"]]
        states = [vr["y1"], vr["y2"], vr["y3"]]
        for j in range(3):
            seed = np.eye(3)[j]
            col = fmu.getDirectionalDerivative(ders, states, list(seed))
            assert np.allclose(col, J[:, j], rtol=1e-15, atol=0), j
        # and against differences of the derivatives themselves
        for j in range(3):
            e = 1e-7 * max(abs(y[j]), 1e-6)
            fd = (derivatives(y + e * np.eye(3)[j]) - f0) / e
            assert np.allclose(fd, J[:, j], rtol=1e-5, atol=1e-6 * np.max(np.abs(J))), j
        fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_bouncing_ball_in_co_simulation_bounces_at_the_analytic_times(own_fmus, fmi):
    """The FMU's own integrator (Heun, exact on a parabola) with state events inside a
    step: the height at every communication point is the closed-form flight."""
    path = own_fmus / fmi / "BouncingBall.fmu"
    md = read_model_description(str(path))
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    g = start["g"]
    times = bouncing_ball_times(md, 4.0)
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=4.0, output_interval=0.01)
    t = res["time"]
    # the analytic height: flight k from impact k (speed v_k up) to impact k + 1
    h = np.empty_like(t)
    k = np.searchsorted(times, t, side="right")  # impacts so far
    v_up = [abs(g) * times[0] * start["e"] ** (j + 1) for j in range(len(times))]
    for i, (ti, ki) in enumerate(zip(t, k)):
        if ki == 0:
            h[i] = start["h"] + 0.5 * g * ti ** 2
        elif ki == len(times):
            h[i] = 0.0  # at rest after the last impact
        else:
            dt = ti - times[ki - 1]
            h[i] = v_up[ki - 1] * dt + 0.5 * g * dt ** 2
    assert np.max(np.abs(res["h"] - h)) < 1e-10
    assert np.array_equal(res["bounces"], k)


def test_the_builder_refuses_a_model_description_fmpy_rejects(tmp_path):
    src = tmp_path / "broken"
    shutil.copytree(testfmus.TESTFMUS_DIR / "dahlquist", src)
    xml = (src / "fmi2.xml").read_text().replace('<Unknown index="2" dependencies="1"/>\n    </Derivatives>',
                                                 '</Derivatives>')
    (src / "fmi2.xml").write_text(xml)
    from cosim.build import BuildError

    with pytest.raises(BuildError, match=r"fmi2\.xml: fmpy\.validate_fmu reports"):
        testfmus.build_test_fmu(src, "2", tmp_path / "out")
    assert not list((tmp_path / "out").rglob("*.fmu"))  # nothing half-written
    assert os.path.isdir(tmp_path / "out")
