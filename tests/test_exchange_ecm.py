"""The unchanged controller against a foreign plant: a two-RC thermal ECM exported with
pythonfmu (models/foreign/ecm2rc), with its own names, current positive on charge,
degC and percent, wired through its port map (ThermalEcm2RC.toml) by the master.

Claims (issue 6): the LQ and the CCCV charger charge it from 0.6 to the target without
exceeding the voltage, current and temperature limits; the fault observer detects a 5 W
fault within 60 s and Mode 2 keeps the temperature below 50 degC; no false alarm
without a fault.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.cell import NOMINAL
from cosim.control import ChargeController
from cosim.exchange.pfmu import build_fmu
from cosim.exchange.portmap import PlantMap
from cosim.master import System

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "models" / "foreign" / "ecm2rc" / "ThermalEcm2RC.py"
MAP = ROOT / "models" / "foreign" / "ecm2rc" / "ThermalEcm2RC.toml"
SOC0, SOC_R = 0.6, 0.98
T_FAULT, F_FAULT = 300.0, 5.0
#: the foreign-plant estimator setting (the plant's polarisation dynamics differ from the
#: controller's one-RC model): capacity known within 2 %, 20 mV model error
ESTIMATOR = {"sigma_theta0_rel": 0.02, "sigma_V_model": 0.02}


@pytest.fixture(scope="module")
def ecm_fmu(tmp_path_factory):
    return build_fmu(SOURCE, tmp_path_factory.mktemp("ecm") / "ThermalEcm2RC.fmu")


@pytest.fixture(scope="module")
def table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


def run(fmu, mode1, table=None, fault=False, t_end=1600.0, c_rate=1.0):
    pm = PlantMap.load(MAP)
    s = System(1.0)
    mp = pm.instantiate(fmu, soc0=SOC0, T0=NOMINAL.T_ambient_K)
    s.add(mp.block)
    s.add(ChargeController("charger", mode1=mode1, table=table, soc_r=SOC_R, c_rate=c_rate,
                           estimator=ESTIMATOR))
    mp.connect_charger(s)
    if fault:
        mp.at(s, T_FAULT, "f", F_FAULT)
    else:
        s.stop_when(lambda t, v: t > 10.0 and v["charger.I_cmd"] == 0.0, name="charged")
    r = s.run(t_end)
    return r, {sig: mp.signal(r, sig) for sig in ("V_t", "T", "SOC")}, mp


@pytest.fixture(scope="module")
def lq_run(ecm_fmu, table):
    return run(ecm_fmu, "lq", table)


@pytest.fixture(scope="module")
def cccv_run(ecm_fmu):
    return run(ecm_fmu, "cccv")


@pytest.fixture(scope="module")
def fault_run(ecm_fmu, table):
    return run(ecm_fmu, "lq", table, fault=True, t_end=900.0)


def _limits(r, sig):
    assert sig["V_t"].max() <= NOMINAL.V_max_V + 5e-3
    assert np.abs(r["charger.I_cmd"]).max() <= NOMINAL.I_charge_max_A + 1e-12
    assert sig["T"].max() <= NOMINAL.T_charge_max_K


def test_the_map_is_applied_on_the_connections(lq_run):
    """The FMU sees its own units: current positive on charge, coolant in degC."""
    r, sig, mp = lq_run
    i_fmu = r["plant.i_chg"]
    assert np.allclose(i_fmu, -r["charger.I_cmd"])
    assert np.all(i_fmu[1:100] > 0.5)  # charging = positive for this plant
    assert np.allclose(r["plant.t_coolant"], r["charger.T_inf_cmd"] - 273.15)
    # the controller's inputs are the canonical values
    assert np.allclose(r["charger.T"], r["plant.t_cell"] + 273.15)
    assert sig["SOC"][0] == pytest.approx(SOC0)


@pytest.mark.parametrize("which", ["lq", "cccv"])
def test_charges_to_the_target_within_limits(which, lq_run, cccv_run):
    r, sig, _ = lq_run if which == "lq" else cccv_run
    assert r.stop is not None and r.stop.name == "charged"
    assert sig["SOC"][-1] == pytest.approx(SOC_R, abs=0.01)
    assert np.all(r["charger.I_cmd"] <= 0.0)
    _limits(r, sig)
    assert np.all(r["charger.mode"] == 1.0)  # no false alarm
    assert np.abs(r["charger.f_hat"]).max() < 0.5 * 2.0


def test_lq_is_faster_than_1c_cccv(lq_run, cccv_run):
    assert lq_run[0].stop.time < 0.85 * cccv_run[0].stop.time


def test_fault_detected_within_60_s_and_temperature_kept_below_50_degC(fault_run):
    r, sig, _ = fault_run
    mode = r["charger.mode"]
    assert np.all(mode[r.time < T_FAULT] == 1.0)
    t_det = r.time[np.argmax(mode == 2.0)]
    assert mode.max() == 2.0 and T_FAULT < t_det <= T_FAULT + 60.0
    assert sig["T"].max() < NOMINAL.T_safe_max_K
    # the estimate converges to the injected heat
    late = r.time > T_FAULT + 200.0
    assert np.mean(r["charger.f_hat"][late]) == pytest.approx(F_FAULT, rel=0.1)
    # Mode 2 cools and discharges (large fault: f > f_lim)
    after = r.time > t_det + 1.0
    assert np.all(r["charger.I_cmd"][after] >= 0.0)
    assert r["charger.T_inf_cmd"][after].min() < NOMINAL.T_ambient_K - 10.0
