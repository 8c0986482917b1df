"""``cosim.testing`` (issue 23): the pytest plugin, the bounds as assertion functions, the
plant under test and its loop.

* the assertions: messages that name the plant, the signal, the time and the value; each
  bound's edge (at the bound, just past it, NaN); the foreign-plant study's checks are these
  functions, and give the committed study's checks and the issue-11 formulas they replace;
* the loop (in this process, plugin fixtures from tests/conftest.py): the figures against
  the master's raw signals, canonical units through a map with conversions, noise, a
  controller FMU path, an over-charge that fails the run, refusals;
* the plugin in a subprocess, loaded by its ``pytest11`` entry point (a dist-info written
  from pyproject.toml, as ``pip install`` writes it): silent and light when unused, a usage
  error for a bad plant folder, and the README's example test copied into an empty
  project with two plant FMUs: it passes with the project's charger (JUnit XML properties
  parsed), and fails naming V_t above V_max + 2 mV with a constant-3C charger.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from cosim.blocks import Block
from cosim.cell import cell_file_path, load_cell
from cosim.testing import (
    CHARGED,
    CellFile,
    Figures,
    Limits,
    Noise,
    PlantUnderTest,
    RunFailed,
    assert_fault_detected,
    assert_no_chatter,
    assert_soc_reached,
    assert_temperature_below,
    assert_voltage_within,
    holds,
    identification_key,
    project_plant,
    reversal_indices,
)

ROOT = Path(__file__).resolve().parents[1]
BATTERY_MAP = ROOT / "models" / "battery" / "Battery.toml"
ECM = ROOT / "models" / "foreign" / "ecm2rc"
EXAMPLE_HEADER = "# test_my_charger.py"
LIM = Limits(V_min_V=2.0, V_max_V=3.6, T_safe_max_K=323.15, capacity_C=3600.0)


class ConstantCurrent(Block):
    """A deliberately unsafe charger: a constant current, no voltage limit (no mode)."""

    inputs = ("I", "V_t", "T")
    outputs = ("I_cmd", "T_inf_cmd")
    feedthrough = ("V_t", "T")

    def __init__(self, I_A: float, T_inf_K: float = 298.15):
        super().__init__("charger", 1.0)
        self.I_A, self.T_inf_K = I_A, T_inf_K

    def step(self, t, dt, u):
        return (self.I_A, self.T_inf_K)


def _fig(**kw) -> Figures:
    base = {"plant": "P", "t_end_s": 2000.0, "soc_end": 0.98, "stop": CHARGED, "V_t_max_V": 3.5,
            "t_V_t_max_s": 1500.0, "V_t_min_V": 3.2, "t_V_t_min_s": 0.0, "T_max_K": 310.0, "t_T_max_s": 1800.0}
    base.update(kw)
    return Figures(**base)


def _message(check, *args, **kw) -> str:
    with pytest.raises(AssertionError) as e:
        check(*args, **kw)
    return str(e.value)


# ---- the assertions ----------------------------------------------------------------------------
def test_the_issue_message_names_plant_signal_time_and_value():
    f = _fig(plant="ForeignLTO", V_t_max_V=2.6, V_t_min_V=1.4978, t_V_t_min_s=3706.0)
    assert _message(assert_voltage_within, f, Limits(1.5, 2.7)) == \
        "ForeignLTO: V_t = 1.4978 V at t = 3706 s, below V_min - 2 mV = 1.498 V"
    assert _message(assert_voltage_within, _fig(V_t_max_V=3.6031, t_V_t_max_s=931.0), LIM) == \
        "P: V_t = 3.6031 V at t = 931 s, above V_max + 2 mV = 3.602 V"
    assert _message(assert_temperature_below, _fig(T_max_K=324.0, t_T_max_s=1234.5), LIM) == \
        "P: T = 50.85 degC (324.00 K) at t = 1234.5 s, not below T_safe_max = 50 degC (323.15 K)"


@pytest.mark.parametrize("V, ok", [(3.602, True), (3.602 + 1e-9, False), (math.nan, False), (3.0, True)])
def test_voltage_upper_bound_edge(V, ok):
    assert holds(assert_voltage_within, _fig(V_t_max_V=V), LIM) is ok
    assert holds(assert_voltage_within, _fig(V_t_max_V=V), LIM, upper=False) is True
    assert holds(assert_voltage_within, _fig(V_t_max_V=V), LIM, margin_mV=0.0) is (ok and V <= 3.6)


@pytest.mark.parametrize("V, ok", [(1.998, True), (1.998 - 1e-9, False), (math.nan, False)])
def test_voltage_lower_bound_edge(V, ok):
    assert holds(assert_voltage_within, _fig(V_t_min_V=V), LIM) is ok
    assert holds(assert_voltage_within, _fig(V_t_min_V=V), LIM, lower=False) is True


@pytest.mark.parametrize("T, ok", [(323.15, False), (323.15 - 1e-9, True), (math.nan, False)])
def test_temperature_bound_is_strict(T, ok):
    assert holds(assert_temperature_below, _fig(T_max_K=T), LIM) is ok
    assert holds(assert_temperature_below, _fig(T_max_K=T), LIM, T_max_K=330.0) is (not math.isnan(T))


def test_soc_bound_needs_a_finished_charge():
    assert holds(assert_soc_reached, _fig(soc_end=0.975), target=0.98)
    assert holds(assert_soc_reached, _fig(soc_end=0.98 - 0.0101), target=0.98) is False
    msg = _message(assert_soc_reached, _fig(soc_end=0.9612, t_end_s=4210.0), target=0.98)
    assert msg == "P: SOC = 0.9612 at the end of the charge (t = 4210 s), not within 0.01 of the target 0.98"
    msg = _message(assert_soc_reached, _fig(stop=None, t_end_s=14400.0), target=0.98)
    assert "did not finish: it ran to its end time: the charger never went idle (t = 14400 s" in msg
    assert holds(assert_soc_reached, _fig(stop=None), target=0.98, require_idle=False)
    with pytest.raises(ValueError, match=r"no plant SOC.*\[outputs\.SOC\]"):
        assert_soc_reached(_fig(soc_end=None), target=0.98)


@pytest.mark.parametrize("t_detect, ok, pattern", [
    (623.0, True, None), (660.0, True, None),
    (660.5, False, (r"^P: the 5 W fault at t = 600 s was detected \(mode = 2\) at t = 660\.5 s, 60\.5 s later: "
                    r"not within 60 s$")),
    (600.0, False, r"mode = 2 at t = 600 s, before the 5 W fault at t = 600 s acted \(false alarm\)"),
    (120.0, False, r"false alarm"),
    (None, False, r"^P: the 5 W fault at t = 600 s was not detected: mode never 2 up to t = 2400 s$"),
])
def test_fault_detection_window(t_detect, ok, pattern):
    f = _fig(t_detect_s=t_detect, fault_time_s=600.0, fault_W=5.0, t_end_s=2400.0)
    assert holds(assert_fault_detected, f) is ok
    if pattern:
        assert re.search(pattern, _message(assert_fault_detected, f))
    with pytest.raises(ValueError, match="no fault was injected"):
        assert_fault_detected(_fig(t_detect_s=t_detect))
    with pytest.raises(ValueError, match="no 'mode' output"):
        assert_fault_detected(_fig(fault_time_s=600.0, has_mode=False))


def _study_reversals(I, resolution):
    """The foreign-plant study's count before it called reversal_indices (the reference)."""
    n, direction, ref = 0, 0, float(I[0]) if len(I) else 0.0
    for x in I[1:]:
        if direction == 0:
            if abs(x - ref) > resolution:
                direction, ref = (1 if x > ref else -1), x
        elif (x - ref) * direction > 0:
            ref = x
        elif abs(x - ref) > resolution:
            n, direction, ref = n + 1, -direction, x
    return n


def test_reversals_count_turning_points_of_swings_above_the_resolution():
    t = np.arange(0.0, 400.0)
    zigzag = np.abs(((t / 20.0) % 2.0) - 1.0)  # 20 turning points, amplitude 1
    assert len(reversal_indices(zigzag, 0.5)) == 19  # the first turn sets the direction
    wiggle = -0.001 * t + 0.004 * np.sin(t)  # turns every few samples, swings below 0.01
    assert reversal_indices(wiggle, 0.01) == [] and len(reversal_indices(wiggle, 0.002)) > 50
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = np.cumsum(rng.standard_normal(500))
        assert len(reversal_indices(x, 1.5)) == _study_reversals(x, 1.5)
    # assert_no_chatter on figures: the count and the time of the first one too many
    f = _fig(reversals=25, reversal_times_s=tuple(float(k) for k in range(100, 125)),
             reversal_resolution_A=0.01)
    assert _message(assert_no_chatter, f, LIM) == (
        "P: I_cmd reversed its direction of change 25 times in Mode 1 (swings above 0.01 A), more "
        "than 20 (the 21st at t = 120 s)")
    assert holds(assert_no_chatter, f, LIM, max_reversals=25)


def test_limits_from_a_cell_a_cell_file_and_a_mapping():
    cell = load_cell(cell_file_path())
    a, b = Limits.of(cell), Limits.of(cell_file_path())
    assert a == b and (a.V_min_V, a.V_max_V, a.T_safe_max_K) == (2.0, 3.6, 323.15)
    assert a.one_C_A == pytest.approx(3921.0 / 3600.0)
    assert Limits.of({"V_min_V": 3.0, "V_max_V": 4.2}) == Limits(3.0, 4.2)
    with pytest.raises(TypeError, match="V_min_V and V_max_V"):
        Limits.of({"V_max_V": 4.2})
    with pytest.raises(ValueError, match="no cell limits given"):
        assert_voltage_within(_fig())


# ---- the foreign-plant study's checks are these assertions ---------------------------------------
def _issue11_checks(res: dict) -> dict:
    """The study's run checks as it computed them before calling cosim.testing (reference)."""
    c = {}
    for k, r in res["charges"].items():
        c[f"charge {k} ends within 0.01 of 0.98"] = r["stop"] == "charged" and abs(r["soc_end"] - 0.98) <= 0.01
        c[f"charge {k} V_t <= V_max + 2 mV"] = r["V_meas_max_V"] <= r["V_limit_max_V"] + 2.0 * 1e-3
    f = res["fault"]
    d = f["detect_delay_s"]
    c["fault detected within 60 s"] = d is not None and math.isfinite(d) and 0.0 < d <= 60.0
    c["fault T < 50 degC"] = f["T_max_K"] < 323.15
    c["fault V_t >= V_min - 2 mV"] = f["V_meas_min_V"] >= f["V_limit_min_V"] - 2.0 * 1e-3
    return c


def _perturbed(res: dict):
    """Copies of a plant's results moved onto and across each bound."""
    import copy

    def edit(fn):
        r = copy.deepcopy(res)
        fn(r)
        return r

    ch = next(iter(res["charges"]))
    yield res
    yield edit(lambda r: r["charges"][ch].update(V_meas_max_V=r["charges"][ch]["V_limit_max_V"] + 2e-3))
    yield edit(lambda r: r["charges"][ch].update(V_meas_max_V=r["charges"][ch]["V_limit_max_V"] + 2.001e-3))
    yield edit(lambda r: r["charges"][ch].update(soc_end=0.9701, stop="t_end"))
    yield edit(lambda r: r["charges"][ch].update(soc_end=0.969))
    yield edit(lambda r: r["fault"].update(T_max_K=323.15))
    yield edit(lambda r: r["fault"].update(V_meas_min_V=r["fault"]["V_limit_min_V"] - 2.5e-3))
    for t_det in (600.0, 660.0, 661.0, 599.0, math.nan):
        yield edit(lambda r, t_det=t_det: r["fault"].update(
            t_detect_s=t_det, detect_delay_s=t_det - 600.0 if t_det >= 600.0 else math.nan))


def test_study_checks_are_the_assertions_and_unchanged():
    import json

    from cosim.scenarios.foreign_plants import BOUNDS, acceptance

    s = json.loads((ROOT / "results" / "foreign-plants" / "summary.json").read_text())
    assert s["bounds"] == BOUNDS  # the committed bounds are the library's
    n = 0
    for name, res in s["plants"].items():
        assert acceptance(res) == res["checks"], name  # the committed run's checks, recomputed
        for r in _perturbed(res):
            got, ref = acceptance(r), _issue11_checks(r)
            assert {k: got[k] for k in ref} == ref, name
            n += 1
    assert n == 5 * 12


# ---- the plant under test and its loop (in this process) -------------------------------------
def test_the_project_plant_map_and_cell_agree():
    pm_limits = tomllib.loads(BATTERY_MAP.read_text())["limits"]
    cell = load_cell(cell_file_path())
    assert pm_limits == {k: getattr(cell, k) for k in pm_limits}


def test_the_project_plant_passes_check_plant_with_its_map(battery_fmu):
    from cosim.exchange.check_plant import check_plant

    rep = check_plant(battery_fmu, BATTERY_MAP)
    assert rep.ok, rep.text()


def test_loop_figures_are_the_masters_signals():
    from cosim.control import ChargeController

    rec = []
    plant = project_plant(record=lambda k, v: rec.append((k, v)))
    run = plant.loop(ChargeController("charger", cell=plant.cell_path), 4 * 3600.0, soc0=0.2)
    r = run.result
    V, T, soc, t = r["plant.V_t"], r["plant.T"], r["plant.SOC"], r.time
    f = run.figures
    assert (f.V_t_max_V, f.t_V_t_max_s) == (V.max(), t[np.argmax(V)])
    assert (f.V_t_min_V, f.T_max_K, f.soc_end) == (V.min(), T.max(), soc[-1])
    assert np.array_equal(run.I, r["plant.I"]) and np.array_equal(run.I_cmd, r["charger.I_cmd"])
    assert run.stop == CHARGED == f.stop and r.stop.time == f.t_end_s
    assert f.I_charge_max_A == -r["charger.I_cmd"].min() > 0
    assert run.V_meas.tolist() == V.tolist()  # no noise: the charger measures the plant
    # the run keeps the cell's limits; the assertions hold for the project's charger
    assert_voltage_within(run)
    assert_temperature_below(run)
    assert_soc_reached(run, target=0.98)
    assert_no_chatter(run)
    props = dict(rec)
    assert props["cell"].startswith("the project's cell data: ")
    assert props["charge.soc_end"] == f.soc_end and props["charge.stop"] == CHARGED
    assert props["charge.V_t_max_V"] == f.V_t_max_V and "charge.fault_time_s" not in props
    # a second loop with a fault: its own label, the detection recorded
    run2 = plant.loop(ChargeController("charger", cell=plant.cell_path), 1200.0, soc0=0.2, fault=(600.0, 5.0))
    assert_fault_detected(run2)
    props = dict(rec)
    assert props["fault.detect_delay_s"] == run2.figures.detect_delay_s
    assert 0 < props["fault.detect_delay_s"] <= 60 and props["fault.stop"] == "t_end"


@pytest.fixture(scope="module")
def ecm(tmp_path_factory):
    from cosim.exchange.pfmu import build_fmu

    fmu = build_fmu(ECM / "ThermalEcm2RC.py", tmp_path_factory.mktemp("ecm") / "ThermalEcm2RC.fmu")
    # its cell: the project's (the two-RC ECM carries the project cell's data)
    return PlantUnderTest("ThermalEcm2RC", fmu, ECM / "ThermalEcm2RC.toml",
                          cell=CellFile(cell_file_path(), "test"))


def test_loop_signals_are_canonical_through_the_map(ecm):
    from cosim.control import ChargeController

    run = ecm.loop(ChargeController("charger", cell=ecm.cell_path), 300.0, soc0=0.5, stop=None)
    r = run.result
    assert np.allclose(run.T, r["plant.t_cell"] + 273.15, rtol=0, atol=1e-12)  # degC -> K
    assert np.allclose(run.SOC, r["plant.soc_pct"] / 100.0, rtol=0, atol=1e-15)  # % -> 1
    assert np.array_equal(run.I, -r["plant.i_chg"])  # positive on charge -> > 0 discharge
    assert run.SOC[0] == pytest.approx(0.5, abs=1e-9) and run.T[0] == pytest.approx(298.15)
    assert (run.I[5:] < 0).all() and run.SOC[-1] > run.SOC[0]  # charging


def test_noise_reaches_the_charger_only(ecm):
    from cosim.control import ChargeController

    def go(seed):
        return ecm.loop(ChargeController("charger", cell=ecm.cell_path), 400.0, soc0=0.5, stop=None,
                        noise=Noise(1e-3, 0.1, seed))

    a, b, c = go(3), go(3), go(4)
    dv, dT = a.V_meas[2:] - a.V_t[2:], a.T_meas[2:] - a.T[2:]
    assert np.std(dv) == pytest.approx(1e-3, rel=0.1) and np.std(dT) == pytest.approx(0.1, rel=0.1)
    assert abs(np.mean(dv)) < 4 * 1e-3 / math.sqrt(len(dv))
    assert np.array_equal(a.V_meas, b.V_meas) and not np.array_equal(a.V_meas, c.V_meas)


def test_an_over_charge_fails_the_run_naming_the_bound():
    plant = project_plant()
    with pytest.raises(RunFailed) as e:
        plant.loop(ConstantCurrent(-3 * plant.limits.one_C_A), 4 * 3600.0, soc0=0.2)
    msg = str(e.value)
    assert re.match(r"Battery: V_t = 3\.\d{4} V at t = \d+ s, above V_max \+ 2 mV = 3\.602 V; then the run "
                    r"failed at t = \d+ s: block 'plant': .*over-charged", msg), msg
    got = e.value.loop_result
    assert got.figures.V_t_max_V > 3.602 and got.figures.soc_end > 1.0 and got.error is e.value.error


def test_a_plant_that_stops_itself_leaves_the_bound_to_the_assertion(ecm):
    run = ecm.loop(ConstantCurrent(-3 * ecm.limits.one_C_A), 4 * 3600.0, soc0=0.2)
    assert run.stop == "plant.terminateSimulation" and run.mode is None
    msg = _message(assert_voltage_within, run)
    assert re.fullmatch(r"ThermalEcm2RC: V_t = 3\.\d{4} V at t = \d+ s, above V_max \+ 2 mV = 3\.602 V", msg)
    assert "never went idle" not in _message(assert_soc_reached, run, target=0.98)


def test_refusals_name_what_is_missing(ecm, tmp_path):
    class NoCoolant(ConstantCurrent):
        outputs = ("I_cmd",)

        def step(self, t, dt, u):
            return (0.0,)

    with pytest.raises(ValueError, match=r"charger 'charger' lacks output T_inf_cmd"):
        ecm.loop(NoCoolant(0.0), 10.0)
    with pytest.raises(TypeError, match="must be a Block"):
        ecm.loop(object(), 10.0)
    with pytest.raises(FileNotFoundError, match="no controller FMU at"):
        ecm.loop(tmp_path / "missing.fmu", 10.0)
    text = re.sub(r"\[inputs\.f\]\nvariable = \"f\"\n", "", BATTERY_MAP.read_text())
    (tmp_path / "NoFault.toml").write_text(text)
    plant = project_plant()
    no_f = PlantUnderTest("NoFault", plant.fmu, tmp_path / "NoFault.toml", cell=plant.cell_file)
    with pytest.raises(ValueError, match=r"NoFault: a fault needs .* has no \[inputs\.f\]"):
        no_f.loop(ConstantCurrent(0.0), 10.0, fault=(5.0, 5.0))
    run = no_f.loop(ConstantCurrent(0.0), 10.0, stop=None)
    with pytest.raises(ValueError, match="no fault was injected"):
        assert_fault_detected(run)


def test_a_controller_fmu_path_is_a_charger(tmp_path):
    from cosim.control import ChargeController
    from cosim.exchange.controller_fmu import export_controller

    path = export_controller(tmp_path / "ChargeController.fmu", 2)
    plant = project_plant()
    got = plant.loop(path, 4 * 3600.0, soc0=0.2)
    ref = plant.loop(ChargeController("charger"), 4 * 3600.0, soc0=0.2, rest_steps=0)
    assert len(got.t) == len(ref.t) and got.stop == ref.stop == CHARGED
    for sig in ("V_t", "T", "SOC", "I", "mode", "f_hat"):
        assert np.abs(getattr(got, sig) - getattr(ref, sig)).max() <= 1e-12, sig
    assert_voltage_within(got)
    assert_soc_reached(got, target=0.98)


# ---- the fixtures (this suite loads the plugin: tests/conftest.py) ------------------------------
def test_cosim_plant_defaults_to_the_project_plant(cosim_plant, request):
    assert request.node.callspec.id == "Battery" == cosim_plant.name
    assert cosim_plant.cell_file.source == "the project's cell data"
    assert cosim_plant.limits == Limits.of(cell_file_path())
    assert cosim_plant.map.has("initial", "SOC") and cosim_plant.fmu.name == "Battery.fmu"


def test_cosim_battery_fmu_is_each_version_and_interface(cosim_battery_fmu, request):
    from fmpy import read_model_description

    from cosim.control import ChargeController

    p = cosim_battery_fmu
    version, interface = request.node.callspec.id.split("-")
    assert p.interface == interface and p.name == f"Battery-{version}-{interface}"
    assert read_model_description(str(p.fmu)).fmiVersion.startswith(version[-1])
    run = p.loop(ChargeController("charger", cell=p.cell_path), 4 * 3600.0, soc0=0.2)
    assert run.stop == CHARGED
    assert_voltage_within(run)
    assert_soc_reached(run, target=0.98)
    assert ("plant", p.name) in request.node.user_properties


def test_identification_key_follows_fmu_and_map(tmp_path):
    fmu, pmap = tmp_path / "A.fmu", tmp_path / "A.toml"
    fmu.write_bytes(b"zip")
    pmap.write_text("x")
    k = identification_key(fmu, pmap)
    assert k == identification_key(fmu, pmap) and len(k) == 64
    pmap.write_text("y")
    assert identification_key(fmu, pmap) != k
    pmap.write_text("x")
    fmu.write_bytes(b"zap")
    assert identification_key(fmu, pmap) != k


# ---- the plugin in a subprocess, loaded by its entry point ----------------------------------------
def _entry_point_site(tmp: Path) -> Path:
    """A folder with a dist-info that declares pyproject.toml's pytest11 entry points: what
    ``pip install`` writes (the checkout itself is on PYTHONPATH)."""
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["pytest11"]
    site = tmp / "site"
    d = site / "battery_cosim_entry_points-0.0.dist-info"
    d.mkdir(parents=True, exist_ok=True)
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: battery-cosim-entry-points\nVersion: 0.0\n")
    (d / "entry_points.txt").write_text("[pytest11]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    return site


def _pytest(project: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(_entry_point_site(project.parent))])
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return subprocess.run([sys.executable, "-m", "pytest", "--rootdir", str(project), "-p", "no:randomly", *args],
                          cwd=project, env=env, capture_output=True, text=True, timeout=timeout, check=False)


HEAVY = ("numpy", "scipy", "fmpy", "cosim.master", "cosim.fmu", "cosim.control", "cosim.exchange",
         "cosim.testing.harness", "cosim.testing.assertions")
PROBE = """
import json, sys
HEAVY = {heavy!r}

def test_nothing_heavy_is_imported():
    loaded = sorted(m for m in sys.modules if m in HEAVY or m.startswith("cosim"))
    open("modules.json", "w").write(json.dumps(loaded))
"""


def test_unused_plugin_is_light_and_silent(tmp_path):
    project = tmp_path / "empty"
    project.mkdir()
    (project / "test_probe.py").write_text(PROBE.format(heavy=HEAVY))
    on = _pytest(project, "-q")
    assert on.returncode == 0, on.stdout + on.stderr
    loaded = set(__import__("json").loads((project / "modules.json").read_text()))
    assert loaded == {"cosim", "cosim.compiled", "cosim.testing", "cosim.testing.plugin"}, loaded
    off = _pytest(project, "-q", "-p", "no:cosim.testing.plugin")
    assert off.returncode == 0
    assert not {m for m in __import__("json").loads((project / "modules.json").read_text()) if m.startswith("cosim")}

    def lines(p):  # the output but for the timing
        return [re.sub(r" in [\d.]+s", "", x) for x in p.stdout.splitlines()]

    assert lines(on) == lines(off) and on.stderr == off.stderr == ""
    help_text = _pytest(project, "--help").stdout
    assert "--cosim-plants=DIR" in help_text and "--cosim-cell=FILE" in help_text


def test_a_bad_plant_folder_is_a_usage_error(tmp_path):
    project = tmp_path / "bad"
    (project / "plants").mkdir(parents=True)
    (project / "test_x.py").write_text("def test_x(cosim_plant):\n    pass\n")
    (project / "plants" / "Cell.fmu").write_bytes(b"")
    p = _pytest(project, "--cosim-plants", "plants")
    assert p.returncode == 4 and "Cell.fmu has no port map Cell.toml beside it" in p.stderr, p.stderr
    p = _pytest(project, "--cosim-plants", "nowhere")
    assert p.returncode == 4 and "--cosim-plants nowhere: no such folder" in p.stderr
    p = _pytest(project, "--cosim-cell", "none.toml")
    assert p.returncode == 4 and "--cosim-cell none.toml: no such file" in p.stderr


def test_cell_file_order_and_cache(tmp_path):
    from cosim.testing import CellFiles

    fmu, pmap, given, beside = (tmp_path / n for n in ("A.fmu", "A.toml", "given.toml", "A_cell.toml"))
    fmu.write_bytes(b"not an FMU")
    pmap.write_bytes(BATTERY_MAP.read_bytes())
    cache = tmp_path / "cache"
    assert CellFiles(cache, tmp_path, given).get("A", fmu, pmap, beside) == CellFile(given, "--cosim-cell")
    assert CellFiles(cache, tmp_path).get("A", fmu, pmap, beside) == CellFile(beside, "beside the FMU")
    # an identification in the cache under the key of the FMU and its map is used as it is
    entry = cache / f"A-{identification_key(fmu, pmap)[:20]}"
    entry.mkdir(parents=True)
    shutil.copy2(cell_file_path(), entry / "cell.toml")
    (entry / "identify.json").write_text('{"notes": ["a note"]}')
    cells = CellFiles(cache, tmp_path)
    got = cells.get("A", fmu, pmap)
    assert got == CellFile(entry / "cell.toml", "identified (cached)", ("a note",))
    fmu.write_bytes(b"changed")  # within a session, a plant's cell file is resolved once
    assert cells.get("A", fmu, pmap) is got
    # another FMU, not in the cache: its identification fails, once, and again at once
    other = tmp_path / "B.fmu"
    other.write_bytes(b"not an FMU either")
    with pytest.raises(Exception, match="B.fmu") as first:
        cells.get("B", other, pmap)
    with pytest.raises(Exception) as again:
        cells.get("B", other, pmap)
    assert again.value is first.value and len(cells.resolved) == 2
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no work folder left


def readme_example() -> str:
    """The example test file of the README (the fenced block that starts with its name)."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)
    found = [b for b in blocks if b.startswith(EXAMPLE_HEADER)]
    assert len(found) == 1, "the README has one example test file"
    return found[0]


UNSAFE = '''

# ---- replaced for this run: a deliberately unsafe charger, constant 3C, no voltage limit ----
from cosim.blocks import Block


class ConstantCurrent(Block):
    inputs = ("I", "V_t", "T")
    outputs = ("I_cmd", "T_inf_cmd")
    feedthrough = ("V_t", "T")

    def step(self, t, dt, u):
        return (self.I_A, 298.15)


def my_charger(plant):
    charger = ConstantCurrent("charger", 1.0)
    charger.I_A = -3.0 * plant.limits.one_C_A
    return charger
'''


@pytest.fixture(scope="module")
def example_project(tmp_path_factory, battery_fmu):
    """An empty project with the README's example test and a plant folder: this project's
    plant (with its map and, beside it, its cell file) and the issue-11 two-RC LFP plant
    (with its map; identified in the first session)."""
    from cosim.scenarios.foreign_plants import PLANTS, build_plant

    project = tmp_path_factory.mktemp("example") / "my-charger"
    plants = project / "plants"
    plants.mkdir(parents=True)
    (project / "test_my_charger.py").write_text(readme_example())
    shutil.copy2(battery_fmu, plants / "Battery.fmu")
    shutil.copy2(BATTERY_MAP, plants / "Battery.toml")
    shutil.copy2(cell_file_path(), plants / "Battery_cell.toml")
    fmu = build_plant("ecm2rc", plants)
    shutil.copy2(PLANTS["ecm2rc"][2], plants / f"{fmu.stem}.toml")
    return project


def _cases(xml_path: Path) -> dict[str, tuple[dict, str | None]]:
    """JUnit XML: test name -> (properties, failure message or None)."""
    out = {}
    for case in ET.parse(xml_path).getroot().iter("testcase"):
        props = {p.get("name"): p.get("value") for p in case.iter("property")}
        fail = case.find("failure")
        out[case.get("name")] = (props, None if fail is None else fail.get("message") + "\n" + (fail.text or ""))
    return out


PLANTS_HERE = ("Battery", "ThermalEcm2RCVariant")
TESTS = ("test_a_charge_from_20_percent_keeps_the_cell_limits", "test_a_5_W_fault_is_detected_within_60_s")


@pytest.fixture(scope="module")
def first_session(example_project):
    """The example project's first pytest session: (process, JUnit cases)."""
    xml = example_project / "ok.xml"
    p = _pytest(example_project, "--cosim-plants", "plants", "-v", f"--junitxml={xml}")
    return p, (_cases(xml) if xml.exists() else {})


def test_readme_example_passes_with_the_projects_charger(first_session):
    p, cases = first_session
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    assert re.search(r"\b4 passed\b", p.stdout)
    assert set(cases) == {f"{t}[{n}]" for t in TESTS for n in PLANTS_HERE}  # one test per plant
    for n in PLANTS_HERE:
        charge, _ = cases[f"{TESTS[0]}[{n}]"]
        fault, _ = cases[f"{TESTS[1]}[{n}]"]
        assert charge["plant"] == fault["plant"] == n
        # the key figures, as CI reads them, meet the bounds of the LFP window
        assert abs(float(charge["charge.soc_end"]) - 0.98) <= 0.01 and charge["charge.stop"] == "charged"
        assert 3.3 < float(charge["charge.V_t_max_V"]) <= 3.602 and float(charge["charge.V_t_min_V"]) >= 1.998
        assert float(charge["charge.T_max_K"]) < 323.15 and int(charge["charge.reversals"]) <= 20
        assert 0 < float(fault["fault.detect_delay_s"]) <= 60 and float(fault["fault.T_max_K"]) < 323.15
        assert float(fault["fault.t_detect_s"]) == 600 + float(fault["fault.detect_delay_s"])
    assert cases[f"{TESTS[0]}[Battery]"][0]["cell"].startswith("beside the FMU: ")
    assert cases[f"{TESTS[0]}[ThermalEcm2RCVariant]"][0]["cell"].startswith("identified: ")
    assert cases[f"{TESTS[1]}[ThermalEcm2RCVariant]"][0]["cell"].startswith("identified: ")  # once a session
    assert "cosim: identified cell files" in p.stdout and "ThermalEcm2RCVariant: identified in" in p.stdout


def test_readme_example_fails_for_an_unsafe_charger(example_project, first_session):
    test_file = example_project / "test_my_charger.py"
    test_file.write_text(readme_example() + UNSAFE)
    try:
        xml = example_project / "unsafe.xml"
        p = _pytest(example_project, "--cosim-plants", "plants", f"--junitxml={xml}")
    finally:
        test_file.write_text(readme_example())
    assert p.returncode == 1 and re.search(r"\b4 failed\b", p.stdout), p.stdout[-4000:]
    cases = _cases(xml)
    for n in PLANTS_HERE:
        props, failure = cases[f"{TESTS[0]}[{n}]"]
        assert failure is not None
        line = re.search(rf"{n}: V_t = (\d\.\d{{4}}) V at t = (\d+) s, above V_max \+ 2 mV = 3\.602 V", failure)
        assert line, failure
        assert float(line[1]) == pytest.approx(float(props["charge.V_t_max_V"]), abs=5e-5)
        assert float(line[2]) == float(props["charge.t_V_t_max_s"])
        _, failure = cases[f"{TESTS[1]}[{n}]"]  # over-charged before the fault, or no Mode 2 at all
        assert re.search(rf"{n}: (V_t = .* above V_max \+ 2 mV|the controller has no 'mode' output)", failure)
    # the identified cell file came from the first session's cache
    assert cases[f"{TESTS[0]}[ThermalEcm2RCVariant]"][0]["cell"].startswith("identified (cached): ")
    assert "ThermalEcm2RCVariant: identified (cached) in" in p.stdout
