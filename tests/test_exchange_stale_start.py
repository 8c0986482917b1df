"""A plant whose outputs at t = 0 do not reflect its start parameters (issue 20, item 5):
it applies them at its first step, as simple pythonfmu exports do.

Test plant: ``LazyStartLfpEcm``, the issue-11 LFP variant (``ThermalEcm2RCVariant``,
Prada2013 OCV: a flat plateau) whose ``exit_initialization_mode`` leaves the state at the
class defaults (SOC 50 %, 25 degC) and whose first ``do_step`` applies the start values.
The controller is designed from the cell file ``cosim identify`` wrote for the variant
(the committed foreign-plants result), so the plant is the one it was identified on.

Claims: ``cosim check-plant`` says "outputs at t = 0 do not reflect the start parameters"
(detected from the first rest step, no unit hint) and checks the initial SOC after that
step; the loop wired by ``MappedPlant.connect_charger`` starts with one rest step at zero
current, and the LQ and CC-CV charges from SOC 0.2 then end within 0.01 of the target in
the plant's true SOC - without the rest step the estimator starts from the stale
plateau voltage and the charge ends far short of it.
"""
from __future__ import annotations

import math
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cosim.blocks import Block
from cosim.exchange.check_plant import JUMP_RATIO, check_plant, stale_start
from cosim.exchange.pfmu import build_fmu
from cosim.exchange.portmap import PlantMap, RestStart
from cosim.master import System
from cosim.scenarios.foreign_plants import controller_for

ROOT = Path(__file__).resolve().parents[1]
ECM = ROOT / "models" / "foreign" / "ecm2rc"
MAP = ECM / "ThermalEcm2RCVariant.toml"
CELL = ROOT / "results" / "foreign-plants" / "ecm2rc" / "cell.toml"
SOC_R = 0.98

LAZY = textwrap.dedent('''
    """ThermalEcm2RCVariant that applies its start parameters at its first step."""
    from ThermalEcm2RCVariant import ThermalEcm2RCVariant


    class LazyStartLfpEcm(ThermalEcm2RCVariant):
        def exit_initialization_mode(self):
            self._pending_start = True  # the state keeps the class defaults until the first step

        def do_step(self, current_time, step_size):
            if getattr(self, "_pending_start", False):
                ThermalEcm2RCVariant.exit_initialization_mode(self)
                self._pending_start = False
            return super().do_step(current_time, step_size)
''')


@pytest.fixture(scope="module")
def lazy_fmu(tmp_path_factory):
    d = tmp_path_factory.mktemp("lazy")
    extra = [Path(shutil.copy(ECM / n, d / n)) for n in ("ThermalEcm2RC.py", "ThermalEcm2RCVariant.py")]
    src = d / "LazyStartLfpEcm.py"
    src.write_text(LAZY)
    return build_fmu(src, d / "LazyStartLfpEcm.fmu", project_files=extra)


# ---- the diagnosis ------------------------------------------------------------------------
def test_check_plant_says_the_outputs_at_t0_are_stale(lazy_fmu):
    rep = check_plant(lazy_fmu, MAP, soc0=0.3)
    text = rep.text()
    [line] = [c for c in rep.checks if c.name == "initial outputs"]
    assert line.status == "WARN"
    assert "outputs at t = 0 do not reflect the start parameters" in line.message
    assert "SOC 0.5000 -> 0.3000" in line.message
    assert "check the unit" not in text
    [soc] = [c for c in rep.checks if c.name == "initial SOC"]
    assert soc.status == "PASS" and "after the first step" in soc.message
    assert rep.ok and rep.values["stale_start"] == 1.0 and rep.values["SOC_0"] == pytest.approx(0.3)


def test_a_plant_that_starts_right_is_not_flagged(tmp_path):
    fmu = build_fmu(ECM / "ThermalEcm2RCVariant.py", tmp_path / "Variant.fmu",
                    project_files=[ECM / "ThermalEcm2RC.py"])
    rep = check_plant(fmu, MAP, soc0=0.3)
    assert not [c for c in rep.checks if c.name == "initial outputs"]
    assert rep.values["stale_start"] == 0.0


def test_stale_start_tells_a_jump_from_a_relaxation():
    t = np.arange(10.0)
    # relaxation of 20 mV with tau = 2 s (ratio exp(0.5) = 1.6 per step): rest dynamics
    relax = 3.3 + 0.02 * np.exp(-t / 2.0)
    assert stale_start({"V_t": relax}) == {}
    # a 30 mV jump at the first step, then a slow relaxation: not rest dynamics
    jump = np.r_[3.30, 3.27 + 0.001 * np.exp(-t[1:] / 600.0)]
    assert set(stale_start({"V_t": jump})) == {"V_t"}
    # the SOC moved at zero current: never rest dynamics, even slowly
    assert set(stale_start({"SOC": np.r_[0.5, 0.4998, 0.4996]})) == {"SOC"}
    # below the resolutions nothing is reported
    assert stale_start({"V_t": np.r_[3.3, 3.3 + 5e-4, 3.3 + 5e-4], "T": np.r_[298.15, 298.2, 298.2]}) == {}
    # the ratio bound: a relaxation with tau just above h / ln(JUMP_RATIO) is still one
    tau = 1.05 / math.log(JUMP_RATIO)
    assert stale_start({"V_t": 3.3 + 0.05 * np.exp(-t / tau)}) == {}


# ---- the loop starts with a rest step -----------------------------------------------------
def _charge(fmu, mode1, soc0, rest_steps):
    pm = PlantMap.load(MAP)
    ctrl, model = controller_for(CELL, mode1)
    s = System(1.0)
    mp = pm.instantiate(fmu, soc0=soc0, T0=model.T_ambient)
    s.add(mp.block)
    s.add(ctrl)
    mp.connect_charger(s, rest_steps=rest_steps)
    s.stop_when(lambda t, v: t > 10.0 and v["charger.I_cmd"] == 0.0 and v["charger.mode"] == 1.0,
                name="charged")
    r = s.run(4 * 3600.0)
    return r, np.asarray(mp.signal(r, "SOC")), np.asarray(mp.signal(r, "V_t")), s, ctrl


@pytest.mark.parametrize("mode1", ["lq", "cccv"])
def test_charge_of_a_stale_start_plant_ends_on_target(lazy_fmu, mode1):
    r, soc, V, s, ctrl = _charge(lazy_fmu, mode1, 0.2, rest_steps=1)
    assert soc[0] == pytest.approx(0.5) and soc[1] == pytest.approx(0.2)  # stale, then real
    I = r["charger.I_cmd"]
    assert I[0] == 0.0 and I[1] < 0.0  # one rest step, then charging
    assert r.stop is not None and r.stop.name == "charged"
    assert abs(soc[-1] - SOC_R) <= 0.01, soc[-1]
    assert V.max() <= ctrl.m.V_max + 2e-3
    assert isinstance(s["charger"], RestStart) and s["charger"].inner is ctrl


def test_without_the_rest_step_the_stale_voltage_misleads_the_estimator(lazy_fmu):
    """The failure the rest step removes (issue 20: 'ended at true SOC 0.708 for 0.98')."""
    r, soc, _, s, ctrl = _charge(lazy_fmu, "lq", 0.2, rest_steps=0)
    assert r.stop is not None and r.stop.name == "charged"
    assert SOC_R - soc[-1] > 0.1, soc[-1]
    assert s["charger"] is ctrl


class _Probe(Block):
    """A charger stand-in: records its start and steps, exposes a parameter."""

    inputs = ("I", "V_t", "T")
    outputs = ("I_cmd", "T_inf_cmd", "est")
    feedthrough = ("V_t", "T")

    def __init__(self):
        super().__init__("charger")
        self.initial_outputs = (0.0, 298.15, math.nan)
        self.calls, self.gain = [], -1.0

    def start(self, t0, u):
        self.calls.append(("start", t0, u[1]))
        return self.initial_outputs

    def step(self, t, dt, u):
        self.calls.append(("step", t, u[1]))
        return (self.gain, 298.15, u[1])


def test_rest_start_holds_the_charger_for_one_step_then_starts_it_with_a_real_sample(lazy_fmu):
    pm = PlantMap.load(MAP)
    mp = pm.instantiate(lazy_fmu, soc0=0.2, T0=298.15)
    s = System(1.0)
    s.add(mp.block)
    probe = s.add(_Probe())
    mp.connect_charger(s)
    s.at(3.0, "charger.gain", -2.0)  # events reach the charger's attributes
    r = s.run(5.0)
    V = mp.signal(r, "V_t")
    kinds = [c[:2] for c in probe.calls]
    assert kinds[0] == ("start", 1.0) and ("step", 0.0) not in kinds  # never saw t = 0
    assert probe.calls[0][2] == pytest.approx(V[1])  # started with the real rest voltage
    assert list(r["charger.I_cmd"]) == [0.0, -1.0, -1.0, -2.0, -2.0, -2.0]
    assert math.isnan(r["charger.est"][0])  # the declared "no estimate yet" during the rest
    assert V[1] != pytest.approx(V[0], abs=1e-3)  # the plant's stale t = 0 voltage
