"""Hand-written files (issue 8): the typed schema check (cosim.config) and scenario files
(`cosim simulate SCENARIO --out DIR`). Unknown keys, wrong types and out-of-range
values give an error naming the file, the key and the allowed range; a failing
simulation still writes what it recorded."""
import json
import math

import numpy as np
import pytest

import corpus
from cosim import cli
from cosim.cell import cell_file_path, load_cell
from cosim.config import (AnyOf, Array, Boolean, ConfigError, Integer, Map, Number, String,
                          Table, check, load_toml)
from cosim.recorder import read_csv
from cosim.scenario_file import build_system, parse_scenario

SCHEMA = Table({
    "system": Table({"step_s": Number(gt=0, unit="s", required=True),
                     "method": String(choices=("gauss-seidel", "jacobi"), default="gauss-seidel")},
                    required=True),
    "plant": Table({"soc0": Number(min=0, max=1, default=0.5), "n": Integer(min=1, default=1),
                    "start": Map(AnyOf(Number(), Boolean()))}),
    "events": Array(Table({"time_s": Number(min=0, required=True)})),
})


# ---- cosim.config ----------------------------------------------------------------------------
def test_config_defaults_and_types():
    d = check({"system": {"step_s": 2}}, SCHEMA, file="s.toml")
    assert d == {"system": {"step_s": 2.0, "method": "gauss-seidel"},
                 "plant": {"soc0": 0.5, "n": 1, "start": {}}, "events": []}
    assert isinstance(d["system"]["step_s"], float)


@pytest.mark.parametrize("data,key,text,allowed", [
    ({"system": {"step_s": 0}}, "system.step_s", "system.step_s = 0 is out of range", "0 < step_s [s]"),
    ({"system": {"step_s": -1.5}}, "system.step_s", "= -1.5 is out of range", "0 < step_s [s]"),
    ({"system": {"step_s": "1 s"}}, "system.step_s", "must be a number, got the string '1 s'", "0 < step_s [s]"),
    ({"system": {"step_s": True}}, "system.step_s", "must be a number, got the boolean true", "0 < step_s [s]"),
    ({"system": {}}, "system.step_s", "system.step_s is required", "0 < step_s [s]"),
    ({"system": {"step_s": 1}, "plant": {"soc0": 1.5}}, "plant.soc0", "= 1.5 is out of range", "0 <= soc0 <= 1"),
    ({"system": {"step_s": 1}, "plant": {"socc": 1}}, "plant.socc", "did you mean 'soc0'?", "soc0, n, start"),
    ({"system": {"step_s": 1}, "plant": {"n": 2.0}}, "plant.n", "must be an integer, got the number 2.0", "1 <= n"),
    ({"system": {"step_s": 1, "method": "jacoby"}}, "system.method", "(did you mean 'jacobi'?)", "'gauss-seidel', 'jacobi'"),
    ({"system": {"step_s": 1}, "events": [{"time_s": 1}, {"time_s": -2}]}, "events[1].time_s", "= -2 is out of range", "0 <= time_s"),
    ({"system": {"step_s": 1}, "plant": {"start": {"h": "x"}}}, "plant.start.h", "must be a number or true or false", None),
    ({"system": {"step_s": math.inf}}, "system.step_s", "is not a finite number", "0 < step_s [s]"),
])
def test_config_errors_name_file_key_and_range(data, key, text, allowed):
    with pytest.raises(ConfigError) as ei:
        check(data, SCHEMA, file="scenario.toml")
    e = ei.value
    assert e.key == key and e.file == "scenario.toml" and str(e).startswith("scenario.toml: ")
    assert text in str(e)
    if allowed:
        assert e.allowed == allowed
        assert str(e).endswith(f"allowed: {allowed}") or f"allowed keys in [plant]: {allowed}" in str(e)


def test_toml_syntax_errors_name_the_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[system]\nstep_s = 1.0\nt_end_s = = 5\n")
    with pytest.raises(ConfigError) as ei:
        load_toml(p, SCHEMA)
    assert ei.value.line == 3 and f"{p}: line 3, column" in str(ei.value)
    with pytest.raises(ConfigError, match="no such file"):
        load_toml(tmp_path / "missing.toml")


def test_cell_file_values_are_checked(tmp_path):
    """cosim.cell.load_cell (unchanged API) names the file and the key."""
    src = cell_file_path().read_text()
    p = tmp_path / "cell.toml"
    p.write_text(src.replace("capacity_C = 3921.0", "capacity_C = -3921.0"))
    with pytest.raises(ValueError) as ei:
        load_cell(p)
    assert str(p) in str(ei.value) and "[electrical].capacity_C" in str(ei.value)


# ---- scenario files ----------------------------------------------------------------------------
def scenario(**over):
    d = {"scenario": {"name": "cc"}, "system": {"step_s": 1.0, "t_end_s": 600.0},
         "plant": {"soc0": 0.3}, "controller": {"kind": "constant", "current_A": -1.0},
         "events": [{"time_s": 100.0, "target": "plant.f", "value": 2.0}],
         "stop": [{"signal": "plant.SOC", "op": ">=", "value": 0.4}],
         "record": {"signals": ["plant.SOC", "plant.T", "plant.I", "plant.Q_fault"]}}
    for path, value in over.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node.setdefault(k, {}) if not k.isdigit() else node[int(k)]
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    return d


def write(tmp_path, data, name="s.toml"):
    p = tmp_path / name
    p.write_text(corpus.toml_dumps(data))
    return p


def test_simulate_runs_a_scenario(tmp_path, capsys, battery_fmu):
    p = write(tmp_path, scenario())
    out = tmp_path / "out"
    assert cli.main(["simulate", str(p), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "stopped" and summary["stop"] == "plant.SOC >= 0.4"
    r = read_csv(out / "result.csv")
    assert list(r.dtype.names) == ["time", "plant.SOC", "plant.T", "plant.I", "plant.Q_fault"]
    # constant 1 A charge: SOC rises by theta * 1 A * t; the 2 W fault from t = 100 s
    assert r["plant.SOC"][-1] >= 0.4 > r["plant.SOC"][-2]
    assert r["plant.Q_fault"][101] == 2.0 and r["plant.Q_fault"][100] == 0.0
    assert summary["final"]["plant.SOC"] == r["plant.SOC"][-1]
    assert (out / "scenario.toml").read_text() == p.read_text()
    assert "cc: stopped (plant.SOC >= 0.4)" in capsys.readouterr().out


@pytest.mark.parametrize("over,key,allowed", [
    ({"plant__capacity_Ah": -1.1}, "plant.capacity_Ah", "0 < capacity_Ah <= 10000 [Ah]"),
    ({"plant__soc0": 1.2}, "plant.soc0", "0 <= soc0 <= 1"),
    ({"plant__soc0": -0.1}, "plant.soc0", "0 <= soc0 <= 1"),
    ({"system__step_s": 0.0}, "system.step_s", "0 < step_s <= 3600 [s]"),
    ({"system__step_s": -1.0}, "system.step_s", "0 < step_s <= 3600 [s]"),
    ({"system__t_end_s": 600.5}, "system.t_end_s", "k * 1 s for an integer k >= 1"),
    ({"plant__soc": 0.3}, "plant.soc", None),
    ({"controller__c_rate": "fast"}, "controller.c_rate", "0 < c_rate <= 10 [C]"),
    ({"controller__kind": "pid"}, "controller.kind", "'lq', 'cccv', 'constant', 'none'"),
    ({"record__every": 0}, "record.every", "1 <= every <= 1000000000"),
    ({"plant__T0_K": 25.0}, "plant.T0_K", "233.15 <= T0_K <= 373.15 [K]"),
    ({"plant__solver": "cvode"}, "plant.solver", "'auto', 'dopri5', 'rosenbrock'"),
])
def test_simulate_rejects_bad_values_naming_file_key_range(tmp_path, capsys, over, key, allowed):
    p = write(tmp_path, scenario(**over))
    assert cli.main(["simulate", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{p}: " in err and key in err
    if allowed:
        assert f"allowed: {allowed}" in err
    assert not (tmp_path / "out").exists()  # nothing written for an invalid file


def test_scenario_solver_reaches_the_model_exchange_plant(tmp_path, battery_fmu):
    """plant.solver selects the ME integrator; both give the same charge to the ME
    tolerance (the plant is not stiff)."""
    runs = {}
    for solver in ("dopri5", "rosenbrock"):
        system = build_system(parse_scenario(scenario(plant__interface="me",
                                                      plant__solver=solver),
                                             file=tmp_path / "s.toml"))
        assert system.blocks["plant"].solver == solver
        runs[solver] = system.run(120.0)["plant.SOC"]
    assert np.allclose(runs["dopri5"], runs["rosenbrock"], rtol=0, atol=1e-6)


def test_scenario_checks_against_the_fmu(tmp_path, battery_fmu):
    def err(**over):
        with pytest.raises(ConfigError) as ei:
            build_system(parse_scenario(scenario(**over), file=tmp_path / "s.toml"))
        return ei.value

    e = err(events=[{"time_s": 60.0, "target": "plant.fault", "value": 1.0}])
    assert e.key == "events[0].target" and "no variable 'fault'" in str(e)
    e = err(stop=[{"signal": "plant.soc", "op": ">=", "value": 0.9}])
    assert e.key == "stop[0].signal" and "did you mean 'plant.SOC'" in str(e)
    e = err(plant__start={"tau": 10.0})
    assert e.key == "plant.start.tau" and "did you mean 'tau_RC'" in str(e)
    e = err(events=[{"time_s": 60.5, "target": "plant.f", "value": 1.0}])
    assert e.key == "events[0].time_s" and "not on the step grid" in str(e)
    with pytest.raises(ConfigError) as ei:
        parse_scenario(scenario(plant__fmu="nowhere.fmu"), file=tmp_path / "s.toml")
    assert ei.value.key == "plant.fmu" and str(tmp_path / "nowhere.fmu") in str(ei.value)


def test_simulate_a_crashing_foreign_fmu_keeps_the_record(tmp_path, capsys):
    corpus.crashy_fmu(tmp_path / "fmu")
    d = {"scenario": {"name": "crash"}, "system": {"step_s": 1.0, "t_end_s": 50.0},
         "plant": {"fmu": "fmu/Crashy.fmu", "isolate": True, "soc0": 0.5,
                   "start": {"mode": float(corpus.SEGFAULT), "fail_step": 10.0, "u": 1.0}},
         "controller": {"kind": "none"}}
    # soc0 needs an FMU variable SOC, which the Crashy FMU does not have: named before the run
    p = write(tmp_path, d)
    assert cli.main(["simulate", str(p), "--out", str(tmp_path / "out")]) == 2
    assert "plant.soc0 needs the FMU variable 'SOC'" in capsys.readouterr().err
    del d["plant"]["soc0"]
    p = write(tmp_path, d)
    out = tmp_path / "out"
    assert cli.main(["simulate", str(p), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "block 'plant'" in err and "SIGSEGV" in err and "fmi2DoStep at t = 10 s" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and summary["samples"] == 11
    e = summary["error"]
    assert (e["block"], e["function"], e["status"], e["time_s"]) == \
        ("plant", "fmi2DoStep", "crashed (SIGSEGV)", 10.0)
    r = read_csv(out / "result.csv")  # x = integral of u = 1: the rows up to t = 10 s
    assert list(r["plant.x"]) == [float(k) for k in range(11)]
