"""Port-map files and ``cosim check-plant``: good maps pass, each kind of mistake is a
FAIL (or an error) that names the file, the key and the variable, with a hint."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.exchange.check_plant import check_plant
from cosim.exchange.pfmu import build_fmu
from cosim.exchange.portmap import PlantMap, PortMapError

ROOT = Path(__file__).resolve().parents[1]
ECM = ROOT / "models" / "foreign" / "ecm2rc"
GOOD = (ECM / "ThermalEcm2RC.toml").read_text()

#: this project's plant needs no conversion: an identity map
OWN_MAP = """
[plant]
name = "Battery"
[outputs.V_t]
variable = "V_t"
[outputs.T]
variable = "T"
[outputs.SOC]
variable = "SOC"
[inputs.I]
variable = "I"
[inputs.T_inf]
variable = "T_inf"
[inputs.f]
variable = "f"
[initial.SOC]
variable = "SOC"
"""


@pytest.fixture(scope="module")
def ecm_fmu(tmp_path_factory):
    return build_fmu(ECM / "ThermalEcm2RC.py", tmp_path_factory.mktemp("ecmcheck") / "ThermalEcm2RC.fmu")


def _map(tmp_path, text, name="map.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _status(rep, name):
    return [c.status for c in rep.checks if c.name == name]


# ---- the map file ------------------------------------------------------------------------
def test_conversions_follow_canonical_equals_sign_times_convert():
    pm = PlantMap.load(ECM / "ThermalEcm2RC.toml")
    T = pm.spec("outputs", "T").to_canonical()
    assert T.apply(25.0) == pytest.approx(298.15)
    I_in = pm.spec("inputs", "I").from_canonical()  # canonical -> FMU
    assert I_in.apply(-1.5) == pytest.approx(1.5)  # charging 1.5 A = +1.5 A for this plant
    soc = pm.spec("initial", "SOC").from_canonical()
    assert soc.apply(0.6) == pytest.approx(60.0)
    assert pm.fmu_path() == (ECM / "../../../fmus/ThermalEcm2RC.fmu").resolve()


@pytest.mark.parametrize("edit, pattern", [
    (lambda t: t + "\n[bogus]\nx = 1\n", r"unknown section.*bogus"),
    (lambda t: t.replace("[outputs.V_t]\nvariable = \"u_term\"\nunit = \"V\"\n", ""),
     r"\[outputs\.V_t\].*required"),
    (lambda t: t.replace("sign = -1", "sign = 2"), r"\[inputs\.I\]: sign must be 1 or -1"),
    (lambda t: t.replace('unit = "degC"', 'unit = "Celsius"', 1), r"\[outputs\.T\]: unit 'Celsius' of variable 't_cell'"),
    (lambda t: t.replace('unit = "%"', 'unit = "A"', 1), r"\[outputs\.SOC\]: unit 'A'.*dimension"),
    (lambda t: t.replace("[outputs.SOC]", "[outputs.soc]"), r"\[outputs\.soc\].*not a canonical"),
    (lambda t: t.replace('unit = "degC"', 'unit = "degC"\nscale = 2.0', 1), r"either unit"),
])
def test_bad_map_files_name_file_and_key(tmp_path, edit, pattern):
    p = _map(tmp_path, edit(GOOD))
    with pytest.raises(PortMapError, match=pattern) as e:
        PlantMap.load(p)
    assert str(p) in str(e.value)


# ---- check-plant -------------------------------------------------------------------------
def test_foreign_ecm_passes_every_check(ecm_fmu):
    rep = check_plant(ecm_fmu, ECM / "ThermalEcm2RC.toml")
    assert rep.ok, rep.text()
    names = {c.name for c in rep.checks if c.status == "PASS"}
    assert {"fmu", "map", "initial SOC", "rest voltage", "rest temperature", "charging raises SOC",
            "charging raises voltage", "fault heat raises temperature",
            "warmer coolant raises temperature"} <= names
    v = rep.values
    assert v["dSOC_charge"] == pytest.approx(v["dSOC_expected"], rel=0.01)  # same capacity
    assert v["dT_fault"] == pytest.approx(v["dT_fault_expected"], rel=0.01)  # same thermal data
    assert 3.25 < v["V_rest"] < 3.30


def test_own_plant_passes_with_an_identity_map(battery_fmu, tmp_path):
    rep = check_plant(battery_fmu, _map(tmp_path, OWN_MAP))
    assert rep.ok, rep.text()
    assert rep.values["dSOC_charge"] == pytest.approx(rep.values["dSOC_expected"], rel=1e-6)


def test_reversed_current_sign_fails_with_a_hint(ecm_fmu, tmp_path):
    rep = check_plant(ecm_fmu, _map(tmp_path, GOOD.replace("sign = -1", "sign = 1")))
    assert not rep.ok
    assert _status(rep, "charging raises SOC") == ["FAIL"]
    assert _status(rep, "charging raises voltage") == ["FAIL"]
    msg = next(c.message for c in rep.checks if c.name == "charging raises SOC")
    assert "[inputs.I]" in msg and "i_chg" in msg and rep.values["dSOC_charge"] < 0


def test_degC_read_as_kelvin_fails_the_rest_temperature(ecm_fmu, tmp_path):
    # an explicit identity conversion: the degC values are taken as K
    text = GOOD.replace('[outputs.T]\nvariable = "t_cell"\nunit = "degC"',
                        '[outputs.T]\nvariable = "t_cell"\nscale = 1.0')
    rep = check_plant(ecm_fmu, _map(tmp_path, text))
    assert _status(rep, "rest temperature") == ["FAIL"]
    msg = next(c.message for c in rep.checks if c.name == "rest temperature")
    assert "degC read as K" in msg


def test_static_errors_name_key_variable_and_close_matches(ecm_fmu, tmp_path):
    text = (GOOD.replace('variable = "u_term"', 'variable = "u_trem"')
                .replace('[outputs.T]\nvariable = "t_cell"\nunit = "degC"',
                         '[outputs.T]\nvariable = "t_cell"\nunit = "K"')
                .replace('[inputs.f]\nvariable = "q_fault"', '[inputs.f]\nvariable = "capacity_Ah"'))
    rep = check_plant(ecm_fmu, _map(tmp_path, text))
    fails: dict[str, str] = {}
    for c in rep.checks:
        if c.status == "FAIL":
            fails[c.name] = fails.get(c.name, "") + " | " + c.message
    assert "no variable 'u_trem'" in fails["map [outputs.V_t]"] and "u_term" in fails["map [outputs.V_t]"]
    assert "'K'" in fails["map [outputs.T]"] and "'degC'" in fails["map [outputs.T]"]
    assert "causality parameter" in fails["map [inputs.f]"]
    assert _status(rep, "open-loop test") == ["SKIP"]


def test_cli_exit_codes_and_report(ecm_fmu, tmp_path, capsys):
    assert main(["check-plant", str(ecm_fmu), "--map", str(ECM / "ThermalEcm2RC.toml")]) == 0
    out = capsys.readouterr().out
    assert "result: OK" in out and re.search(r"PASS\s+rest voltage: V_t = 3\.2\d+ V", out)
    bad = _map(tmp_path, GOOD.replace("sign = -1", "sign = 1"))
    assert main(["check-plant", str(ecm_fmu), "--map", str(bad)]) == 1
    assert "FAILED" in capsys.readouterr().out
    broken = _map(tmp_path, "[outputs.V_t]\nvariable = 3\n", "broken.toml")
    assert main(["check-plant", str(ecm_fmu), "--map", str(broken)]) == 1
    assert "'variable'" in capsys.readouterr().out
