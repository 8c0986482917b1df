"""SSP archives from OMSimulator's test suite (``<shared>/corpus/ssp``) run by this
project's master, and the SSP features they and small derived archives exercise.

Claims:
* every corpus archive runs, and equals exactly a hand-wired :class:`~cosim.master.System`
  of the same FMUs with the parameters written out by hand from the SSD (same master, same
  step): the SSP layer adds nothing but the wiring and the values;
* LinearTransformation: ``Gain1.y = 0``, ``Add1.u1 = 2 * 0 + 3 = 3`` (factor 2, offset 3);
* dcmotor (SSP 2.0, nested, 3 Dymola FMUs, step 1e-3 s): the motor speed at 10 s is the
  published 90.474 rad/s (fmpy on a flattened copy) and the analytic steady state of the
  bound parameters, ``w = (k U / R - M_load) / (k^2 / R + d)``;
* toplevelparameter2: the system-level bindings (k1 = -200, k2 = -400) win over the
  component's own (10, 20), as the SSP standard orders them;
* import_export_parameters1: the .ssv values reach the FMUs through the system's parameter
  connectors (addP.k1 = k_cref = 30, addI.k2 = T_cref = 20, addP.u1 = Input_cref = -20),
  so ``addP.y = 30 * (-20) + (-1) * 0 = -600`` (OMSimulator's rule, see flatten.py);
* pwmtest: its FMUs (win64 binaries + sources) are compiled on demand, with a message; the
  RL circuit's current follows the exact solution of L di/dt = u - R i for the recorded
  (piecewise constant) input;
* ``cosim run-ssp X.ssp --csv`` writes columns named by the hierarchy;
* what is not supported is refused naming the file, the line and the element.

The corpus is found at ``$COSIM_SHARED/corpus`` (default ``<repo>/../shared``).
"""
from __future__ import annotations

import io
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.exchange.ssp import SspError, read_ssp, run_ssp
from cosim.exchange.ssp.binaries import ensure_binary
from cosim.fmu import FmuBlock
from cosim.master import System
from cosim.ports import PortMap
from cosim.recorder import read_csv
from tests.corpus.shared import corpus


def ssp(name: str) -> Path:
    """An SSP archive of the shared corpus (the test skips when it is not there)."""
    return corpus("ssp", f"{name}.ssp")


def _extract(archive: Path, member: str, dest: Path) -> Path:
    with zipfile.ZipFile(archive) as z:
        return Path(z.extract(member, dest))


def _same(r, ref, prefix: str):
    """Every signal of the hand-wired run ``ref`` equals the SSP run's (exactly)."""
    names = [n for n in ref.names if n != "time"]
    assert names
    assert np.array_equal(r["time"], ref["time"])
    for n in names:
        assert np.array_equal(r[f"{prefix}.{n}"], ref[n]), n


def _derived(tmp_path: Path, source: Path, name: str, edit, extra: dict | None = None) -> Path:
    """A copy of ``source`` with its SSD text changed by ``edit`` and files added."""
    out = tmp_path / f"{name}.ssp"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
        for n, data in (extra or {}).items():
            zout.writestr(n, data)
    return out


# ---- the corpus ---------------------------------------------------------------------------
def test_linear_transformation(tmp_path):
    arc = ssp("LinearTransformation")
    s = read_ssp(arc)
    assert s.version == "2.0" and s.stop_time == 1.0
    r = run_ssp(arc)
    assert r.final("default.Gain1.y") == 0.0
    assert r.final("default.Add1.u1") == 3.0
    assert r.final("Add1.u1") == 3.0  # names relative to the root system are accepted
    ref_sys = System(1.0)  # no step in the SSD: the default 1 s
    ref_sys.add(FmuBlock("Add1", _extract(arc, "resources/Add.fmu", tmp_path), inputs=["u1", "u2"],
                         outputs=["y"]))
    ref_sys.add(FmuBlock("Gain1", _extract(arc, "resources/Gain.fmu", tmp_path), inputs=["u"],
                         outputs=["y"]))
    ref_sys.connect("Gain1.y", "Add1.u1", PortMap(2.0, 3.0))
    _same(r, ref_sys.run(1.0), "default")


@pytest.fixture(scope="module")
def dcmotor():
    return run_ssp(ssp("dcmotor"), t_end=10.0, step=1e-3)


def test_dcmotor_speed(dcmotor):
    r = dcmotor
    assert r.time[-1] == pytest.approx(10.0) and len(r) == 10001
    wA = r.final("DC-Motor.SuT.edrive_mass.wA")
    assert wA == pytest.approx(90.474, abs=0.05)  # fmpy, flattened copy, 1e-3 s
    # steady state of the bound parameters: k I = M_load + d w, U = R I + k w
    k, R, U, M_load, d = 0.1, 0.5, 12.0, 0.5, 0.001
    assert wA == pytest.approx((k * U / R - M_load) / (k * k / R + d), abs=1e-3)
    # system connectors carry the signals they are connected to
    assert np.array_equal(r["DC-Motor.wB"], r["DC-Motor.SuT.edrive_mass.wB"])
    assert r.final("DC-Motor.U") == 12.0 and r.final("DC-Motor.M_load") == -0.5


def test_dcmotor_equals_the_hand_wired_system(dcmotor, tmp_path):
    arc = ssp("dcmotor")
    s = System(1e-3)
    s.add(FmuBlock("edrive_mass", _extract(arc, "resources/edrive_mass.fmu", tmp_path), interface="me",
                   inputs=["M_A", "M_B"], outputs=["phiB", "wB", "wA", "phiA"],
                   start={"inertia.J": 0.002, "damper.d": 0.001}))
    s.add(FmuBlock("emachine_model", _extract(arc, "resources/emachine_model.fmu", tmp_path),
                   interface="me", inputs=["U", "w", "phi"], outputs=["M", "I"],
                   start={"resistor.T_ref": 300.15, "resistor.T": 300.15, "resistor.alpha": 0.0,
                          "inductor.L": 0.001, "emf.k": 0.1, "resistor.R": 0.5}))
    s.add(FmuBlock("stimuli_model", _extract(arc, "resources/stimuli_model.fmu", tmp_path),
                   interface="me", inputs=[], outputs=["U", "M_load"],
                   start={"Voltage_step.offset": 0.0, "Voltage_step.startTime": 0.0,
                          "Voltage_step.height": 12.0, "MLoad.k": -0.5}))
    for a, b in [("stimuli_model.M_load", "edrive_mass.M_B"), ("stimuli_model.U", "emachine_model.U"),
                 ("emachine_model.M", "edrive_mass.M_A"), ("edrive_mass.wA", "emachine_model.w"),
                 ("edrive_mass.phiA", "emachine_model.phi")]:
        s.connect(a, b)
    ref = s.run(10.0)
    for n in ref.names[1:]:
        block, _, var = n.partition(".")
        full = f"DC-Motor.{'SuT.' if block != 'stimuli_model' else ''}{n}"
        assert np.array_equal(dcmotor[full], ref[n]), n


def test_toplevelparameter2_system_bindings_win(tmp_path):
    arc = ssp("toplevelparameter2")
    # the component binds k1 = 10, k2 = 20; its system binds addP.k1 = -200, addP.k2 = -400
    assert read_ssp(arc).component("addP").parameters == {"k1": -200.0, "k2": -400.0}
    ev = [(0.5, "root.addP.u1", 1.0), (0.5, "root.addP.u2", 1.0)]
    r = run_ssp(arc, events=ev, record=["root.addP.k1", "root.addP.k2"])
    assert run_ssp(arc).flat.step == 1e-3  # OMSimulator's FixedStepMaster annotation
    assert r.final("root.addP.k1") == -200.0 and r.final("root.addP.k2") == -400.0  # read back
    y = r["root.addP.y"]
    assert np.all(y[r.time < 0.5] == 0.0)
    assert r.final("root.addP.y") == -200.0 * 1.0 + -400.0 * 1.0
    s = System(1e-3)
    s.add(FmuBlock("addP", _extract(arc, "resources/0001_addP.fmu", tmp_path), inputs=["u1", "u2"],
                   outputs=["y", "k1", "k2"], start={"k1": -200.0, "k2": -400.0}))
    s.at(0.5, "addP.u1", 1.0)
    s.at(0.5, "addP.u2", 1.0)
    _same(r, s.run(1.0), "root")


def test_import_export_parameters1_applies_the_ssv(tmp_path):
    arc = ssp("import_export_parameters1")
    s = read_ssp(arc)
    assert s.component("addP").parameters == {"k1": 30.0, "k2": -1.0, "u1": -20.0}
    assert s.component("addI").parameters == {"k2": 20.0}
    assert any("addP.k1" in n and "10.0 not used" in n for n in s.notes)
    r = run_ssp(arc, record=["co_sim.addP.k1", "co_sim.addP.k2", "co_sim.addI.k2"])
    assert r.final("co_sim.addP.k1") == 30.0 and r.final("co_sim.addI.k2") == 20.0
    assert r.final("co_sim.addP.y") == 30.0 * -20.0 + -1.0 * 0.0
    assert r.final("co_sim.Output_cref") == -600.0 and r.final("co_sim.foo.F_cref") == 40.0
    ref = System(1e-3)
    ref.add(FmuBlock("addP", _extract(arc, "resources/0001_addP.fmu", tmp_path), inputs=["u1", "u2"],
                     outputs=["y", "k1", "k2"], start={"k1": 30.0, "k2": -1.0, "u1": -20.0}))
    ref.add(FmuBlock("addI", _extract(arc, "resources/0003_addI.fmu", tmp_path),
                     inputs=["u1", "u2", "u3"], outputs=["y", "k2"], start={"k2": 20.0}))
    ref.add(FmuBlock("P", _extract(arc, "resources/0002_P.fmu", tmp_path), inputs=["u"], outputs=["y"]))
    _same(r, ref.run(4.0), "co_sim")


@pytest.fixture(scope="module")
def pwm():
    msgs: list[str] = []
    r = run_ssp(ssp("pwmtest"), report=msgs.append, record=["Root.SCSystem.circuit.inductor.i"])
    return r, msgs


def test_pwmtest_compiles_its_fmus_and_runs(pwm):
    r, msgs = pwm
    for fmu in ("0004_circuit.fmu", "0001_replacepulse.fmu"):
        assert any(fmu in m and "no binary for this platform" in m and "win64" in m
                   and ("compil" in m) for m in msgs), msgs
    u, i, t = r["Root.SCSystem.circuit.u"], r["Root.SCSystem.circuit.inductor.i"], r.time
    assert np.array_equal(u, r["Root.pulse.y"]) and np.array_equal(u, r["Root.SCSystem.u"])
    assert set(np.unique(u)) == {0.0, 220.0}  # amplitude 220, offset 0 (bindings)
    # period 20 ms, width 50 %: high inside the first half of each period, low inside the
    # second (a sample within one step of an edge may show either side: the FMU handles
    # its time events inside its own steps)
    ms = np.round(t * 1e3).astype(int) % 20
    assert np.all(u[(ms > 1) & (ms < 10)] == 220.0) and np.all(u[ms > 11] == 0.0)
    # L di/dt = u - R i with u constant over each step: the exact solution step by step
    R, L, h = 100.0, 0.3183098861837907, 1e-3  # the FMU's start values
    a = math.exp(-R * h / L)
    i_ref = np.empty_like(i)
    i_ref[0] = i[0]
    for k in range(len(t) - 1):
        i_ref[k + 1] = u[k] / R + (i_ref[k] - u[k] / R) * a
    # the model counts the inductor's current against the loop's direction (i = -i_loop);
    # tolerance: the master's Model Exchange solver (rtol 1e-6) on a 2.2 A peak (220 V / R)
    assert np.abs(i + i_ref).max() < 1e-5 * 2.2
    assert np.abs(i).max() > 0.5 * 2.2


def test_pwmtest_equals_the_hand_wired_system(pwm, tmp_path):
    r, _ = pwm
    arc = ssp("pwmtest")
    # the compiled copies run_ssp used (cached by content): same FMUs, same binaries
    from fmpy import read_model_description
    fmus = {}
    for n, interface in (("0001_replacepulse", "coSimulation"), ("0004_circuit", "modelExchange")):
        f = _extract(arc, f"resources/{n}.fmu", tmp_path)
        md = read_model_description(str(f))
        fmus[n] = ensure_binary(f, [getattr(md, interface).modelIdentifier], md.fmiVersion,
                                archive=arc, component=n, report=lambda m: None)
    # blocks in the SSD's element order (depth first: SCSystem.circuit, then pulse), which
    # is the order of the master's Gauss-Seidel sweep over state blocks
    s = System(1e-3)
    s.add(FmuBlock("circuit", fmus["0004_circuit"], interface="me", inputs=["u"],
                   outputs=["inductor.i"]))
    s.add(FmuBlock("pulse", fmus["0001_replacepulse"], inputs=[], outputs=["y"],
                   start={"width": 50.0, "startTime": 0.0, "period": 0.02, "offset": 0.0,
                          "amplitude": 220.0, "nperiod": -1}))
    s.connect("pulse.y", "circuit.u")
    ref = s.run(1.0)
    assert np.array_equal(r["Root.pulse.y"], ref["pulse.y"])
    assert np.array_equal(r["Root.SCSystem.circuit.u"], ref["circuit.u"])
    assert np.array_equal(r["Root.SCSystem.circuit.inductor.i"], ref["circuit.inductor.i"])


def test_cli_run_ssp_csv_has_hierarchical_columns(pwm, tmp_path, capsys):
    out = tmp_path / "pwm.csv"
    rc = main(["run-ssp", str(ssp("pwmtest")), "--csv", str(out),
               "--record", "Root.SCSystem.circuit.inductor.i"])
    assert rc == 0
    csv = read_csv(out)
    r, _ = pwm
    assert list(csv.dtype.names) == r.names
    assert {"Root.SCSystem.circuit.u", "Root.pulse.y", "Root.SCSystem.u",
            "Root.SCSystem.circuit.inductor.i"} <= set(csv.dtype.names)
    for n in r.names:
        assert np.array_equal(csv[n], r[n]), n  # '%.17g' round-trips doubles
    err = capsys.readouterr().err
    assert "no binary for this platform" in err


def test_cli_run_ssp_step_and_stop_time(tmp_path):
    out = tmp_path / "dc.csv"
    assert main(["run-ssp", str(ssp("dcmotor")), "--step", "0.01", "--stop-time", "2",
                 "--csv", str(out)]) == 0
    csv = read_csv(out)
    assert len(csv) == 201 and csv["time"][-1] == pytest.approx(2.0)
    assert "DC-Motor.SuT.edrive_mass.wA" in csv.dtype.names


# ---- features on derived archives ---------------------------------------------------------
def test_unit_conversion_then_linear_transformation(tmp_path):
    """A connection from a mV connector to a V connector: converted, then factor/offset;
    with suppressUnitConversion only factor/offset (SSP: conversion before transformation)."""
    def edit(suppress):
        def f(x):
            x = x.replace('<ssd:Connector name="y" kind="output" description="Output signal connector">\n'
                          '            <ssc:Real/>',
                          '<ssd:Connector name="y" kind="output" description="Output signal connector">\n'
                          '            <ssc:Real unit="mV"/>')
            x = x.replace('<ssd:Connector name="u1" kind="input" description="Connector of Real input signal 1">\n'
                          '            <ssc:Real/>',
                          '<ssd:Connector name="u1" kind="input" description="Connector of Real input signal 1">\n'
                          '            <ssc:Real unit="V"/>')
            x = x.replace('endConnector="u1">', f'endConnector="u1" suppressUnitConversion="{suppress}">')
            binding = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                       '<ssv:ParameterSet version="2.0" name="p"><ssv:Parameters>'
                       '<ssv:Parameter name="u"><ssv:Real value="1000"/></ssv:Parameter>'
                       '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
                       '</ssd:ParameterBinding></ssd:ParameterBindings>\n      </ssd:Component>\n    </ssd:Elements>')
            x = x.replace('</ssd:Component>\n    </ssd:Elements>', binding)
            assert 'unit="mV"' in x and 'unit="V"' in x and 'value="1000"' in x
            return x
        return f

    conv = _derived(tmp_path, ssp("LinearTransformation"), "conv", edit("false"))
    (_, _, pm), = read_ssp(conv).connections
    assert pm.gain == pytest.approx(2e-3) and pm.offset == 3.0
    r = run_ssp(conv)
    assert r.final("default.Gain1.y") == 1000.0  # k = 1
    assert r.final("default.Add1.u1") == pytest.approx(2.0 * 1.0 + 3.0)
    raw = run_ssp(_derived(tmp_path, ssp("LinearTransformation"), "raw", edit("true")))
    assert raw.final("default.Add1.u1") == 2.0 * 1000.0 + 3.0


def _addp_system(bindings: str, component_binding: str = "", connectors: str = "",
                 connections: str = "", sub_connectors: str = "", sub_connections: str = "") -> str:
    def wrap(tag, content):  # the schema allows no empty wrappers
        return f"<ssd:{tag}>{content}</ssd:{tag}>" if content else ""

    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
  xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" name="m" version="2.0">
  <ssd:System name="root">
    {wrap("Connectors", connectors)}
    {wrap("ParameterBindings", bindings)}
    <ssd:Elements>
      <ssd:System name="sub">
        {wrap("Connectors", sub_connectors)}
        <ssd:Elements>
          <ssd:Component name="addP" source="resources/0001_addP.fmu">
            <ssd:Connectors>
              <ssd:Connector name="u1" kind="input"><ssc:Real/></ssd:Connector>
              <ssd:Connector name="u2" kind="input"><ssc:Real/></ssd:Connector>
              <ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>
            </ssd:Connectors>
            {wrap("ParameterBindings", component_binding)}
          </ssd:Component>
        </ssd:Elements>
        {wrap("Connections", sub_connections)}
      </ssd:System>
    </ssd:Elements>
    {wrap("Connections", connections)}
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="0.01"/>
</ssd:SystemStructureDescription>"""


def _inline(params: str, prefix: str = "") -> str:
    p = f' prefix="{prefix}"' if prefix else ""
    return (f'<ssd:ParameterBinding{p}><ssd:ParameterValues><ssv:ParameterSet version="2.0" name="p">'
            f'<ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
            f'</ssd:ParameterBinding>')


def _real(name, value, unit=None):
    u = f' unit="{unit}"' if unit else ""
    return f'<ssv:Parameter name="{name}"><ssv:Real value="{value}"{u}/></ssv:Parameter>'


def _with_addp(tmp_path, name, ssd: str, extra: dict | None = None) -> Path:
    out = tmp_path / f"{name}.ssp"
    with zipfile.ZipFile(ssp("toplevelparameter2")) as zin, zipfile.ZipFile(out, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("resources/0001_addP.fmu", zin.read("resources/0001_addP.fmu"))
        for n, data in (extra or {}).items():
            z.writestr(n, data)
    return out


def test_parameter_precedence_files_mappings_prefix_units(tmp_path):
    ssv = ('<?xml version="1.0"?><ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
           'SystemStructureParameterValues" version="1.0" name="file"><ssv:Parameters>'
           + _real("gain_one", 5) + _real("sub.addP.k2", 7) + '</ssv:Parameters></ssv:ParameterSet>')
    ssm = ('<?xml version="1.0"?><ssm:ParameterMapping xmlns:ssm="http://ssp-standard.org/SSP1/'
           'SystemStructureParameterMapping" xmlns:ssc="http://ssp-standard.org/SSP1/'
           'SystemStructureCommon" version="1.0"><ssm:MappingEntry source="gain_one" '
           'target="sub.addP.k1"><ssc:LinearTransformation factor="2" offset="1"/></ssm:MappingEntry>'
           '</ssm:ParameterMapping>')
    bindings = (_inline(_real("sub.addP.k1", 1) + _real("nope", 9))
                + '<ssd:ParameterBinding source="resources/p.ssv"><ssd:ParameterMapping '
                  'source="resources/p.ssm"/></ssd:ParameterBinding>'
                + _inline(_real("k2", 3), prefix="sub.addP.")
                + _inline(_real("volt", 2000, "mV")))
    # volt reaches addP.u2 through the sub-system's connector v
    ssd = _addp_system(
        bindings, component_binding=_inline(_real("k1", 100) + _real("k2", 200)),
        connectors='<ssd:Connector name="volt" kind="parameter"><ssc:Real unit="V"/></ssd:Connector>',
        connections='<ssd:Connection startElement="" startConnector="volt" endElement="sub" '
                    'endConnector="v"/>',
        sub_connectors='<ssd:Connector name="v" kind="input"><ssc:Real unit="V"/></ssd:Connector>',
        sub_connections='<ssd:Connection startElement="" startConnector="v" endElement="addP" '
                        'endConnector="u2"/>')
    arc = _with_addp(tmp_path, "prec", ssd, {"resources/p.ssv": ssv, "resources/p.ssm": ssm})
    s = read_ssp(arc)
    addp = s.component("sub.addP")
    # k1: inline 1, then the file's gain_one mapped (2*5+1 = 11): the later binding wins;
    # the component's own k1 = 100 is a lower level and loses
    assert addp.parameters["k1"] == 11.0
    # k2: the file's 7, then the prefixed binding's 3 (later); the component's 200 loses
    assert addp.parameters["k2"] == 3.0
    # volt = 2000 mV -> 2 V, through root.volt -> sub.v -> addP.u2
    assert addp.parameters["u2"] == pytest.approx(2.0)
    assert any("'nope'" in n and "ignored" in n for n in s.notes)
    r = run_ssp(arc, step=0.01)
    assert r.final("root.sub.addP.y") == pytest.approx(11.0 * 0.0 + 3.0 * 2.0)
    assert r.final("root.sub.v") == pytest.approx(2.0)


def test_typed_connectors(tmp_path, own_fmus):
    """Integer, Boolean and Enumeration connectors (the project's FMI 2 Feedthrough test
    FMU, models/testfmus/feedthrough): values by binding (an Enumeration by item name) and
    across connections, dtypes kept."""
    ft = own_fmus / "fmi2" / "Feedthrough.fmu"
    conns = "".join(f'<ssd:Connector name="{n}_{k}" kind="{k}"><ssc:{t}{a}/></ssd:Connector>'
                    for n, t, a in [("Int32", "Integer", ""), ("Boolean", "Boolean", ""),
                                    ("Enumeration", "Enumeration", ' name="Choice"')]
                    for k in ("input", "output"))
    binding = _inline('<ssv:Parameter name="Int32_input"><ssv:Integer value="7"/></ssv:Parameter>'
                      '<ssv:Parameter name="Boolean_input"><ssv:Boolean value="true"/></ssv:Parameter>'
                      '<ssv:Parameter name="Enumeration_input"><ssv:Enumeration value="second"/>'
                      '</ssv:Parameter>')
    links = "".join(f'<ssd:Connection startElement="a" startConnector="{n}_output" endElement="b" '
                    f'endConnector="{n}_input"/>' for n in ("Int32", "Boolean", "Enumeration"))
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" name="typed" version="2.0">
  <ssd:System name="Top"><ssd:Elements>
    <ssd:Component name="a" source="resources/Feedthrough.fmu"><ssd:Connectors>{conns}</ssd:Connectors>
      <ssd:ParameterBindings>{binding}</ssd:ParameterBindings></ssd:Component>
    <ssd:Component name="b" source="resources/Feedthrough.fmu"><ssd:Connectors>{conns}</ssd:Connectors>
    </ssd:Component></ssd:Elements>
    <ssd:Connections>{links}</ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="1"/>
</ssd:SystemStructureDescription>"""
    arc = tmp_path / "typed.ssp"
    with zipfile.ZipFile(arc, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(ft, "resources/Feedthrough.fmu")
    assert read_ssp(arc).component("a").parameters == {"Int32_input": 7, "Boolean_input": True,
                                                       "Enumeration_input": 2}
    r = run_ssp(arc, step=0.5)
    assert r["Top.b.Int32_output"].dtype == np.int64 and r["Top.b.Boolean_output"].dtype == np.bool_
    assert list(r["Top.b.Int32_output"]) == [7, 7, 7]
    assert bool(r.final("Top.b.Boolean_output")) is True
    assert r.final("Top.b.Enumeration_output") == 2  # "second"
    # a String connection cannot be a port: refused with the connector's line
    bad = ssd.replace('</ssd:Connectors>\n    </ssd:Component>',
                      '<ssd:Connector name="String_input" kind="input"><ssc:String/></ssd:Connector>'
                      '</ssd:Connectors>\n    </ssd:Component>', 1)
    bad = bad.replace(f'<ssd:Connectors>{conns}</ssd:Connectors>\n      <ssd:ParameterBindings>',
                      f'<ssd:Connectors>{conns}<ssd:Connector name="String_output" kind="output">'
                      f'<ssc:String/></ssd:Connector></ssd:Connectors>\n      <ssd:ParameterBindings>')
    bad = bad.replace(links, links + '<ssd:Connection startElement="a" startConnector="String_output" '
                                     'endElement="b" endConnector="String_input"/>')
    arc2 = tmp_path / "string.ssp"
    with zipfile.ZipFile(arc2, "w") as z:
        z.writestr("SystemStructure.ssd", bad)
        z.write(ft, "resources/Feedthrough.fmu")
    with pytest.raises(SspError, match=r"SystemStructure\.ssd:\d+: <ssd:Connector>: connector "
                                       r"'Top\.[ab]\.String_(in|out)put': String connectors cannot "
                                       r"be connected"):
        read_ssp(arc2)


# ---- refusals -----------------------------------------------------------------------------
def _line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


@pytest.mark.parametrize("what, edit, message", [
    ("version", lambda x: x.replace('version="2.0"', 'version="1.1"', 1),
     r"SSP version '1\.1' is not supported"),
    ("schema", lambda x: x.replace(' endConnector="u1"', ""), r"not valid SSP 2\.0"),
    ("component type", lambda x: x.replace('type="application/x-fmu-sharedlibrary" source="resources/Gain.fmu"',
                                           'type="application/x-ssp-definition" source="resources/Gain.fmu"'),
     r"<ssd:Component>: component 'Gain1' is of type 'application/x-ssp-definition'"),
    ("transformation", lambda x: x.replace('<ssc:LinearTransformation factor="2.0" offset="3.0"/>',
                                           '<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" '
                                           'target="false"/></ssc:BooleanMappingTransformation>'),
     r"<ssc:BooleanMappingTransformation>: connection transformation"),
    ("missing variable", lambda x: x.replace('<ssd:Connector name="k2" kind="parameter"',
                                             '<ssd:Connector name="k9" kind="parameter"'),
     r"<ssd:Connector>: component 'default\.Add1': the FMU resources/Add\.fmu has no variable 'k9'"),
])
def test_unsupported_is_refused_with_file_line_element(tmp_path, what, edit, message):
    arc = _derived(tmp_path, ssp("LinearTransformation"), what.replace(" ", "_"), edit)
    with pytest.raises(SspError, match=message) as e:
        read_ssp(arc)
    assert re.search(r"\.ssp!SystemStructure\.ssd:\d+: ", str(e.value)), str(e.value)
    with zipfile.ZipFile(arc) as z:
        text = z.read("SystemStructure.ssd").decode()
    if what == "component type":
        assert e.value.line == _line_of(text, '<ssd:Component name="Gain1"')


def test_fmu_without_binary_or_sources_is_refused(tmp_path):
    arc = ssp("LinearTransformation")
    with zipfile.ZipFile(arc) as z:
        gain = z.read("resources/Gain.fmu")
    stripped = tmp_path / "Gain.fmu"
    with zipfile.ZipFile(io.BytesIO(gain)) as zin, zipfile.ZipFile(stripped, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/linux64/"):
                zout.writestr(item, zin.read(item.filename))
    out = tmp_path / "nobin.ssp"
    with zipfile.ZipFile(arc) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = stripped.read_bytes() if item.filename == "resources/Gain.fmu" else zin.read(item.filename)
            zout.writestr(item.filename, data)
    with pytest.raises(SspError, match=r"'default\.Gain1': Gain\.fmu has no binary for this platform "
                                       r"\(binaries/linux64/\w+\.so; it has: win64\) and no C sources"):
        run_ssp(out)


def test_fmu_whose_sources_do_not_compile_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))
    arc = ssp("pwmtest")
    with zipfile.ZipFile(arc) as z:
        circuit = z.read("resources/0004_circuit.fmu")
    broken = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(circuit)) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "sources/PWMTestSC.c":
                data = b"#error this source is broken on purpose\n" + data
            zout.writestr(item, data)
    out = tmp_path / "broken.ssp"
    with zipfile.ZipFile(arc) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = broken.getvalue() if item.filename == "resources/0004_circuit.fmu" else zin.read(item.filename)
            zout.writestr(item.filename, data)
    with pytest.raises(SspError, match=r"(?s)'Root\.SCSystem\.circuit': 0004_circuit\.fmu has no binary "
                                       r"for this platform and its sources do not compile.*broken on purpose"):
        run_ssp(out, report=lambda m: None)


def test_binding_of_a_variable_that_cannot_be_set_is_refused(tmp_path):
    ssd = _addp_system("", component_binding=_inline(_real("k1", 1) + _real("y", 5)))
    arc = _with_addp(tmp_path, "calc", ssd)
    with pytest.raises(SspError, match=r"SystemStructure\.ssd:\d+: <ssv:Parameter>: parameter 'y': "
                                       r"root\.sub\.addP\.y cannot be set before initialization "
                                       r"\(causality output") as e:
        read_ssp(arc)
    assert e.value.line == _line_of(ssd, '<ssv:Parameter name="y">')


def test_each_version_is_validated_with_its_own_schema():
    from lxml import etree

    from cosim.exchange.ssp import schema

    def ssd_of(version):
        src = ssp("LinearTransformation")
        with zipfile.ZipFile(src) as z:
            root = etree.fromstring(z.read("SystemStructure.ssd"))
        root.set("version", version)
        return root

    # the same document is valid SSP 2.0 and, with version 1.0, valid SSP 1.0; the 1.0
    # schema refuses a 2.0 document (the 2.0 schema also accepts 1.0: backward compatible)
    assert schema.validate(ssd_of("2.0"), archive="x", file="f") == "2.0"
    assert schema.validate(ssd_of("1.0"), archive="x", file="f") == "1.0"
    assert not schema._schema("1.0", "SystemStructureDescription").validate(ssd_of("2.0"))


def test_a_system_connector_without_unit_carries_the_unit_of_its_source(tmp_path):
    """root.volt [V] -> sub.v [no unit] -> addP.u2 [mV]: converted V -> mV end to end."""
    ssd = _addp_system(
        _inline(_real("volt", 2.5)),
        connectors='<ssd:Connector name="volt" kind="parameter"><ssc:Real unit="V"/></ssd:Connector>',
        connections='<ssd:Connection startElement="" startConnector="volt" endElement="sub" '
                    'endConnector="v"/>',
        sub_connectors='<ssd:Connector name="v" kind="input"><ssc:Real/></ssd:Connector>',
        sub_connections='<ssd:Connection startElement="" startConnector="v" endElement="addP" '
                        'endConnector="u2"/>')
    ssd = ssd.replace('<ssd:Connector name="u2" kind="input"><ssc:Real/>',
                      '<ssd:Connector name="u2" kind="input"><ssc:Real unit="mV"/>')
    s = read_ssp(_with_addp(tmp_path, "units", ssd))
    assert s.component("sub.addP").parameters["u2"] == pytest.approx(2500.0)
    assert s.aliases["root.sub.v"] == ("value", 2.5)


def test_an_invalid_parameter_file_is_refused_with_its_line(tmp_path):
    src = ssp("import_export_parameters1")
    name = "resources/import_export_parameters.ssv"
    out = tmp_path / "badssv.ssp"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == name:
                text = data.decode().replace('<ssv:Real value="20" />', '<ssv:Real valu="20" />')
                line = _line_of(text, 'valu="20"')
                data = text.encode()
            zout.writestr(item, data)
    with pytest.raises(SspError, match=rf"badssv\.ssp!{name}:{line}: not valid SSP 1\.0"):
        read_ssp(out)
