"""Port-map files and ``cosim check-plant``: good maps pass, each kind of mistake is a
FAIL (or an error) that names the file, the key and the variable, with a hint."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.exchange.check_plant import check_plant
from cosim.exchange.pfmu import build_fmu
from cosim.exchange.portmap import PlantMap, PortMapError
from _plant import OWN_PORT_MAP

ROOT = Path(__file__).resolve().parents[1]
ECM = ROOT / "models" / "foreign" / "ecm2rc"
GOOD = (ECM / "ThermalEcm2RC.toml").read_text()

OWN_MAP = OWN_PORT_MAP  # this project's plant needs no conversion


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
    # an invalid map is invalid input (issue 22): exit status 2, one line naming file and key
    broken = _map(tmp_path, "[outputs.V_t]\nvariable = 3\n", "broken.toml")
    assert main(["check-plant", str(ecm_fmu), "--map", str(broken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'variable'" in err[0] and "broken.toml" in err[0]


# ---- issue 11: stock exports, model mismatch, no [initial.*], --cell, --strict -------------
VARIANT = ROOT / "models" / "foreign" / "ecm2rc"


@pytest.fixture(scope="module")
def stock_fmu(tmp_path_factory):
    """ThermalEcm2RC exported by stock pythonfmu (no post-processing of its model
    description: empty ModelStructure/InitialUnknowns, no units)."""
    from pythonfmu.builder import FmuBuilder

    d = tmp_path_factory.mktemp("stock")
    return Path(FmuBuilder.build_FMU(ECM / "ThermalEcm2RC.py", dest=d))


@pytest.fixture(scope="module")
def variant_fmu(tmp_path_factory):
    from cosim.scenarios.foreign_plants import build_plant

    return build_plant("ecm2rc", tmp_path_factory.mktemp("variant"))


def test_stock_pythonfmu_export_reaches_the_open_loop_test(stock_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(stock_fmu))  # fmpy does complain about it
    rep = check_plant(stock_fmu, ECM / "ThermalEcm2RC.toml")
    assert rep.ok, rep.text()
    assert set(_status(rep, "fmu")) == {"WARN"}
    assert _status(rep, "charging raises voltage") == ["PASS"]
    strict = check_plant(stock_fmu, ECM / "ThermalEcm2RC.toml", strict=True)
    assert not strict.ok and set(_status(strict, "fmu")) == {"FAIL"}
    assert _status(strict, "open-loop test") == ["SKIP"]


def test_mismatch_with_the_controller_model_is_reported(variant_fmu):
    """The issue's plant against the nominal cell model: capacity -8 %, heat capacity
    +10 %, hA -10 % (the plant's own values), rest-voltage offsets of the other OCV curve."""
    import tomllib

    from cosim.cell import NOMINAL

    rep = check_plant(variant_fmu, VARIANT / "ThermalEcm2RCVariant.toml")
    v = rep.values
    truth = tomllib.loads((VARIANT / "ThermalEcm2RCVariant_truth.toml").read_text())["truth"]
    assert v["mismatch_capacity_rel"] == pytest.approx(truth["capacity_C"] / NOMINAL.capacity_C - 1, abs=2e-3)
    assert v["mismatch_mCp_rel"] == pytest.approx(0.10, abs=0.01)
    assert v["mismatch_hA_rel"] == pytest.approx(-0.10, abs=0.01)
    assert v["mismatch_R0_rel"] == pytest.approx(truth["R0_ohm"] / NOMINAL.R0_ohm - 1, abs=0.01)
    for s in (0.2, 0.5, 0.8):
        expect = (np.interp(s, truth["soc"], truth["ocv_V"]) - NOMINAL.ocv(s)) * 1e3
        assert v[f"V_offset_mV_soc{s:.2f}"] == pytest.approx(expect, abs=0.5)
    assert _status(rep, "model mismatch capacity") == ["WARN"]
    assert _status(rep, "model mismatch rest voltage") == ["WARN"]
    advice = next(c.message for c in rep.checks if c.name == "model mismatch")
    assert "cosim identify" in advice and "--cell" in advice
    assert rep.ok  # a mismatch is a warning: the plant itself is usable


def test_mismatch_thresholds_follow_from_the_controller_tolerances():
    from cosim.control import DEFAULT_MODEL as m
    from cosim.exchange.check_plant import mismatch_thresholds

    t = mismatch_thresholds(m)
    assert t["capacity"][0] == pytest.approx(0.01 / 0.78)
    assert t["R0"][0] * m.R0 * m.I_charge_max == pytest.approx(2e-3)  # 2 mV at the current limit
    assert t["hA"][0] * m.hA * (m.T_safe_max - m.T_ambient) == pytest.approx(1.0)  # f_th / 2
    assert t["V_offset"][0](0.5) == pytest.approx(max(1e-3, 0.01 * m.cell.docv_dsoc(0.5)))


def test_identified_cell_file_clears_the_mismatch(variant_fmu, tmp_path, capsys):
    import warnings

    from cosim.exchange.identify import identify

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ident = identify(variant_fmu, VARIANT / "ThermalEcm2RCVariant.toml", tmp_path / "cell.toml")
    assert main(["check-plant", str(variant_fmu), "--map", str(VARIANT / "ThermalEcm2RCVariant.toml"),
                 "--cell", str(ident.cell_path)]) == 0
    out = capsys.readouterr().out
    assert f"cell file {ident.cell_path}" in out
    lines = [ln for ln in out.splitlines() if "model mismatch" in ln]
    assert len(lines) == 5 and all(ln.strip().startswith("PASS") for ln in lines), out


def test_map_without_initial_entries_uses_and_reports_the_plants_start(variant_fmu, tmp_path):
    text = (VARIANT / "ThermalEcm2RCVariant.toml").read_text()
    text = text.split("[initial.SOC]")[0] + "[limits]" + text.split("[limits]")[1]
    p = _map(tmp_path, text.replace('fmu = "../../../fmus/ThermalEcm2RCVariant.fmu"', ""))
    rep = check_plant(variant_fmu, p, soc0=0.6)
    assert rep.ok, rep.text()
    msg = next(c.message for c in rep.checks if c.name == "rest voltage")
    assert "SOC 0.5000 (the plant's own start value)" in msg  # not the requested 0.6
    assert rep.values["SOC_used"] == pytest.approx(0.5)
    assert "requested 0.6 not applied" in next(c.message for c in rep.checks if c.name == "initial SOC")
    # README section 4: instantiate(..., soc0=0.6, T0=298.15) with a map without [initial.T]
    with_soc = (VARIANT / "ThermalEcm2RCVariant.toml").read_text().replace(
        '[initial.T]\nvariable = "t_init_degC"\n', "")
    pm = PlantMap.load(_map(tmp_path, with_soc, "soc_only.toml"))
    with pytest.warns(UserWarning, match=r"no \[initial\.T\]"):
        mp = pm.instantiate(variant_fmu, soc0=0.6, T0=298.15)
    assert mp.initial_applied == {"SOC": 0.6, "T": None}
    from cosim.master import System

    s = System(1.0)
    s.add(mp.block)
    r = s.run(5.0)
    init = mp.initial_state(r)
    assert init["SOC"] == pytest.approx(0.6) and init["T"] == pytest.approx(298.15)


# ---- issue 20: the map's [limits] with or without --cell; a Model-Exchange-only plant ----------
LCO = ROOT / "models" / "foreign" / "lco_pouch"


@pytest.fixture(scope="module")
def lco_fmu(tmp_path_factory):
    """The C plant (Model Exchange only, window 3.0-4.2 V): its rest voltage at SOC 0.9,
    4.09 V, is outside the nominal cell's 2.0-3.6 V."""
    return build_fmu(LCO / "LcoPouchEcm.c", tmp_path_factory.mktemp("lcocheck") / "LcoPouchEcm.fmu")


@pytest.mark.parametrize("with_cell", [False, True])
def test_rest_voltage_is_checked_against_the_maps_limits(lco_fmu, with_cell, capsys):
    args = ["check-plant", str(lco_fmu), "--map", str(LCO / "LcoPouchEcm.toml"), "--soc0", "0.9"]
    if with_cell:  # a controller cell file of another window does not change the plant's
        args += ["--cell", str(ROOT / "cosim" / "data" / "lfp_1p1ah.toml")]
    assert main(args) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "rest voltage:" in ln)
    assert line.strip().startswith("PASS"), out
    assert re.search(r"V_t = 4\.08\d+ V .* inside \[3\.0, 4\.2\] V \(the map's \[limits\]\)", line), line
    assert "Model Exchange only" in out  # no interface key needed


def test_without_limits_the_controllers_window_is_used(lco_fmu, tmp_path):
    text = (LCO / "LcoPouchEcm.toml").read_text().split("[limits]")[0]
    text = text.replace('fmu = "../../../fmus/LcoPouchEcm.fmu"', "")
    rep = check_plant(lco_fmu, _map(tmp_path, text), soc0=0.9)
    [line] = [c for c in rep.checks if c.name == "rest voltage"]
    assert line.status == "FAIL"
    assert "outside [2.0, 3.6] V (the controller's cell file)" in line.message
