"""The controller stack as a Co-Simulation FMU (FMI 2.0 and 3.0; native binary + Python
worker): it validates, declares the right feedthrough, carries its C sources, and plant
FMU + controller FMU in the master reproduce the Python-block run (stated tolerance:
1e-12, i.e. identical). C hosts and failure paths: test_exchange_controller_fmu_hosts.py."""
from __future__ import annotations

import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.control import ChargeController, DEFAULT_MODEL
from cosim.exchange.controller_fmu import controller_block, export_controller
from cosim.fmu import FmuBlock
from cosim.master import FmuError, System

TOL = 1e-12
SIGNALS = ("plant.SOC", "plant.T", "plant.V_t", "charger.I_cmd", "charger.T_inf_cmd",
           "charger.mode", "charger.f_hat")


@pytest.fixture(scope="module")
def controller_fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("ctrl")
    return {2: export_controller(d / "ChargeController.fmu", 2),
            3: export_controller(d / "ChargeController-fmi3.fmu", 3)}


@pytest.fixture(scope="module")
def table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


def _loop(plant_path, charger, fault=False, t_end=1100.0):
    s = System(1.0)
    s.add(FmuBlock("plant", plant_path, inputs=["I", "T_inf", "f", "DOD"],
                   outputs=["V_t", "T", "SOC"], start={"SOC": 0.6}))
    s.add(charger)
    for a, b in [("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"),
                 ("charger.I_cmd", "charger.I"), ("charger.I_cmd", "plant.I"),
                 ("charger.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    if fault:
        s.at(300.0, "plant.f", 5.0)
    return s.run(t_end)


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_validates_and_declares_feedthrough(controller_fmus, version):
    path = controller_fmus[version]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion.startswith(str(version))
    v = {x.name: x for x in md.modelVariables}
    for n, u in [("I", "A"), ("V_t", "V"), ("T", "K"), ("I_cmd", "A"), ("T_inf_cmd", "K"),
                 ("f_hat", "W")]:
        assert v[n].unit == u
    assert [v[n].causality for n in ("I", "V_t", "T")] == ["input"] * 3
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["I_cmd"] == ["T", "V_t"] and deps["T_inf_cmd"] == ["T", "V_t"]
    assert deps["mode"] == [] and deps["f_hat"] == []
    # the cosim modules travel with the FMU, and the interpreter that runs them is named
    z = zipfile.ZipFile(path)
    names = z.namelist()
    assert "resources/cosim/control/stack.py" in names
    assert "resources/cosim/data/lfp_1p1ah.toml" in names
    assert "resources/cosim/exchange/controller_worker.py" in names
    assert z.read("resources/interpreter.txt").decode().strip() == sys.executable
    # a native binary with its C sources (FMI 3.0: and a build description)
    binary = [n for n in names if n.startswith("binaries/") and n.endswith("ChargeController.so")]
    assert len(binary) == 1
    for src in ("controller.c", "worker_link.c", "controller_vars.c", "controller_vars.h",
                f"fmi{version}_controller.c"):
        assert f"sources/{src}" in names
    assert ("sources/buildDescription.xml" in names) == (version == 3)
    assert b"libpython" not in z.read(binary[0])  # the host process never links Python


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("fault", [False, True])
def test_fmu_reproduces_the_python_block(battery_fmu, controller_fmus, table, version, fault):
    ref = _loop(battery_fmu, ChargeController("charger", table=table), fault)
    got = _loop(battery_fmu, controller_block(controller_fmus[version]), fault)
    assert len(got) == len(ref)
    for n in SIGNALS:
        assert np.abs(got[n] - ref[n]).max() <= TOL, n
    # and the run is a real one: charged (no fault) or detected the fault (fault)
    if fault:
        assert got["charger.mode"].max() == 2.0
    else:
        assert got.final("plant.SOC") == pytest.approx(0.98, abs=5e-3)


def test_cccv_parameter_reaches_the_stack(battery_fmu, controller_fmus):
    ref = _loop(battery_fmu, ChargeController("charger", mode1="cccv", c_rate=2.0), t_end=600.0)
    got = _loop(battery_fmu, controller_block(controller_fmus[2], mode1=2, c_rate=2.0), t_end=600.0)
    assert np.abs(got["charger.I_cmd"] - ref["charger.I_cmd"]).max() <= TOL
    assert got["charger.I_cmd"][5] == pytest.approx(-2.0 * DEFAULT_MODEL.one_C)


def test_wrong_communication_step_is_an_fmu_error(battery_fmu, controller_fmus):
    s = System(2.0)  # the controller's sample period is 1 s
    s.add(FmuBlock("plant", battery_fmu, inputs=["I", "T_inf"], outputs=["V_t", "T"]))
    s.add(controller_block(controller_fmus[2]))
    for a, b in [("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"),
                 ("charger.I_cmd", "plant.I"), ("charger.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    with pytest.raises(FmuError, match="sample period"):
        s.run(10.0)
