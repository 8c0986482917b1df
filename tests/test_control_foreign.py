"""The controller against plants its model does not describe, and designed for another
chemistry (issue 11, items 2-4).

Test plants (pythonfmu, built from ``models/foreign/ecm2rc/ThermalEcm2RC.py`` with its
cell data replaced; two RC pairs, Arrhenius R0, current positive on charge, degC):

* ``deviated``: the LFP cell of the issue - capacity -8 %, heat capacity +10 %, hA -10 %,
  another OCV curve (+17 mV at SOC 0.6, sin-shaped, the ends unchanged) - while the
  controller uses the project's nominal LFP cell file;
* ``nmc``: a 5 Ah NMC811 cell (window 2.5-4.2 V) with the tables of
  ``cosim/data/nmc811_lgm50_5ah.toml``, the controller designed from that file.

The estimator is told the model-error bound ``ocv_error_V`` = 20 mV (what check-plant's
rest-voltage comparison gives for the deviated plant: 17 mV at SOC 0.6); nothing else is
set for the plants. Claims (noise-free, so that reversals are the controller's own):
measured V_t <= V_max + 2 mV while charging; the charge ends (I = 0 for good, no
trickle); at most 20 reversals of the current's direction of change (counted at the
resolution of 1 % of 1C); no estimator clamp is hit; Mode 2 after a 5 W fault detects
within 60 s, keeps T < 50 C and stops every discharge at the measured V_min (>= V_min -
2 mV). The SOC error bounds asserted are the ones measured here (stated in the report).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from cosim.cell import NOMINAL, cell_file_path, load_cell
from cosim.control import (DEFAULT_MODEL, CellModel, ChargeController, GainTable, LQDesign,
                           LQWeights)
from cosim.exchange.pfmu import build_fmu
from cosim.exchange.portmap import PlantMap
from cosim.master import System

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "models" / "foreign" / "ecm2rc" / "ThermalEcm2RC.py"
MAP = ROOT / "models" / "foreign" / "ecm2rc" / "ThermalEcm2RC.toml"
NMC_FILE = cell_file_path("nmc811_lgm50_5ah.toml")
ESTIMATOR = {"ocv_error_V": 0.02}
SOC_R = 0.98
T_FAULT, F_FAULT = 600.0, 5.0
#: reversal resolution: 1 % of 1C (a charger's current resolution; ignores uA wiggles of
#: the gain interpolation, counts the issue's -1.6 <-> -4.36 A chatter)
REV_RES_C = 0.01


# --------------------------------------------------------------------------------------
# plants
# --------------------------------------------------------------------------------------
def _table_line(name: str, values) -> str:
    return f"{name} = [" + ", ".join(f"{v:.6g}" for v in values) + "]\n"


def plant_source(dst: Path, name: str, ocv, docv_dT_V_per_K, params: dict[str, str]) -> Path:
    """ThermalEcm2RC.py as class ``name`` (pythonfmu FMUs of one process share a module
    namespace: each plant needs its own name) with other tables and parameter values."""
    txt = SOURCE.read_text().replace("class ThermalEcm2RC(", f"class {name}(")
    txt = re.sub(r"_OCV = \[.*?\]\n", _table_line("_OCV", ocv), txt, count=1, flags=re.S)
    txt = re.sub(r"_DOCV_DT = \[x \* 1e-3 for x in \(.*?\)\]\n",
                 _table_line("_DOCV_DT", docv_dT_V_per_K), txt, count=1, flags=re.S)
    for key, value in params.items():
        txt, n = re.subn(rf"self\.{key} = [^\n]+\n", f"self.{key} = {value}\n", txt, count=1)
        assert n == 1, key
    dst.mkdir(parents=True, exist_ok=True)
    out = dst / f"{name}.py"
    out.write_text(txt)
    return out


def plant_map(dst: Path, capacity_Ah: float) -> Path:
    txt = re.sub(r"capacity_Ah = [0-9.]+", f"capacity_Ah = {capacity_Ah!r}", MAP.read_text())
    out = dst / "map.toml"
    out.write_text(txt)
    return out


DEV_CAPACITY_AH = 0.92 * NOMINAL.capacity_Ah
#: another OCV curve: the model's curve on a SOC axis stretched by 3 % and shifted, 17 mV
#: higher inside the window (16.7 mV at SOC 0.6), the end points unchanged; monotone
DEV_OCV = np.interp(0.97 * NOMINAL.soc_table + 0.015, NOMINAL.soc_table, NOMINAL.ocv_table_V) + 0.017
DEV_OCV[0], DEV_OCV[-1] = NOMINAL.ocv_table_V[0], NOMINAL.ocv_table_V[-1]


@pytest.fixture(scope="module")
def deviated(tmp_path_factory):
    d = tmp_path_factory.mktemp("deviated")
    src = plant_source(d / "src", "DeviatedLfpEcm", DEV_OCV, NOMINAL.mu_table_V_per_K, {
        "capacity_Ah": repr(DEV_CAPACITY_AH),
        "m_cp": repr(1.10 * NOMINAL.mCp_J_per_K), "hA": repr(0.90 * NOMINAL.hA_W_per_K)})
    return build_fmu(src, d / "Deviated.fmu"), plant_map(d, DEV_CAPACITY_AH)


NMC = load_cell(NMC_FILE)


@pytest.fixture(scope="module")
def nmc(tmp_path_factory):
    d = tmp_path_factory.mktemp("nmc")
    c = NMC
    src = plant_source(d / "src", "NmcEcm", c.ocv_table_V, c.mu_table_V_per_K, {
        "capacity_Ah": repr(c.capacity_Ah), "R0_ref": "0.016", "R_a": "0.004",
        "tau_a": "30.0", "R_b": repr(c.R1_ohm), "tau_b": repr(c.tau_RC_s),
        "m_cp": repr(c.mCp_J_per_K), "hA": repr(c.hA_W_per_K)})
    return build_fmu(src, d / "Nmc.fmu"), plant_map(d, c.capacity_Ah)


@pytest.fixture(scope="module")
def lfp_table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


@pytest.fixture(scope="module")
def nmc_model():
    return CellModel(NMC_FILE)


@pytest.fixture(scope="module")
def nmc_table(nmc_model):
    return GainTable(LQDesign(nmc_model))


# --------------------------------------------------------------------------------------
# closed loop with the estimator's internals recorded
# --------------------------------------------------------------------------------------
class RecordingController(ChargeController):
    """The stack with its estimates as extra outputs (for the claims only)."""

    outputs = ChargeController.outputs + ("SOC_hat", "theta_hat", "R_hat")
    units = dict(ChargeController.units, SOC_hat="1", theta_hat="1/C", R_hat="Ohm")

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.initial_outputs = self.initial_outputs + (math.nan, self.m.theta0, self.m.R0)

    def step(self, t, dt, u):
        e = self.estimator
        return super().step(t, dt, u) + (e.soc, e.theta, e.R)


def run(plant, model, table, mode1, soc0, fault=False, t_end=6000.0, c_rate=1.0):
    fmu, mapfile = plant
    s = System(1.0)
    mp = PlantMap.load(mapfile).instantiate(fmu, soc0=soc0, T0=model.T_ambient)
    s.add(mp.block)
    ctrl = RecordingController("charger", model=model, mode1=mode1, table=table, soc_r=SOC_R,
                               c_rate=c_rate, estimator=ESTIMATOR)
    s.add(ctrl)
    mp.connect_charger(s)
    if fault:
        mp.at(s, T_FAULT, "f", F_FAULT)
    else:
        s.stop_when(lambda t, v: t > 10.0 and v["charger.I_cmd"] == 0.0, name="charged")
    r = s.run(t_end)
    sig = {k: mp.signal(r, k) for k in ("V_t", "T", "SOC")}
    return r, sig, ctrl


def reversals(I, resolution: float) -> int:
    """Reversals of the direction of change of I whose swing exceeds ``resolution`` [A]."""
    n, direction, ref = 0, 0, I[0]  # ref: extreme value since the last turning point
    for x in I[1:]:
        if direction == 0:
            if x > ref + resolution:
                direction, ref = 1, x
            elif x < ref - resolution:
                direction, ref = -1, x
        elif direction == 1:
            if x > ref:
                ref = x
            elif x < ref - resolution:
                n, direction, ref = n + 1, -1, x
        else:
            if x < ref:
                ref = x
            elif x > ref + resolution:
                n, direction, ref = n + 1, 1, x
    return n


def test_reversal_counter():
    t = np.arange(200.0)
    assert reversals(-1.0 + 1e-4 * np.sin(t), 1e-2) == 0  # below the resolution
    chatter = np.where(t % 2 == 0, -1.6, -4.36)
    assert reversals(chatter, 1e-2) == len(t) - 2
    assert reversals(np.concatenate([np.linspace(0, 1, 50), np.linspace(1, 0, 50)]), 0.1) == 1


CHARGES = {}


def _charge(name, plant, model, table, mode1, soc0):
    key = (name, mode1, soc0)
    if key not in CHARGES:
        CHARGES[key] = run(plant, model, table, mode1, soc0)
    return CHARGES[key]


def _assert_charge(r, sig, ctrl, V_max, one_C, soc_err_bound):
    I = r["charger.I_cmd"]
    assert r.stop is not None and r.stop.name == "charged"  # ended: no endless trickle
    assert np.all(I <= 0.0)
    assert sig["V_t"].max() <= V_max + 2e-3
    assert reversals(I, REV_RES_C * one_C) <= 20
    est = ctrl.estimator
    th, R = r["charger.theta_hat"][1:], r["charger.R_hat"][1:]
    assert est.theta_lo < th.min() and th.max() < est.theta_hi  # no clamp hit
    assert est.R_lo < R.min() and R.max() < est.R_hi
    err = np.abs(r["charger.SOC_hat"][1:] - sig["SOC"][1:])
    print(f"max|SOC_hat - SOC| = {err.max():.4f}, end SOC {sig['SOC'][-1]:.4f}, "
          f"Q_hat/Q_model in [{th.max() ** -1 / ctrl.m.Q_C:.3f}, {th.min() ** -1 / ctrl.m.Q_C:.3f}], "
          f"V_max {sig['V_t'].max():.4f} V, reversals {reversals(I, REV_RES_C * one_C)}")
    assert err.max() < soc_err_bound
    return err.max()


@pytest.mark.parametrize("mode1", ["lq", "cccv"])
@pytest.mark.parametrize("soc0", [0.2, 0.6])
def test_deviated_lfp_plant_limits_and_estimator(deviated, lfp_table, mode1, soc0):
    """Nominal LFP controller on the deviated plant (a cell file NOT identified from it:
    capacity 8 % off, OCV 17 mV off on the plateau); the SOC error bound asserted (0.10)
    is the one measured here (see the report). Within a charge the estimator trusts the
    cell file's capacity and, on the plateau, coulomb counting (ekf.py point 5): the
    charge ends where SOC_hat reaches the target, so the true end is off by the
    estimator's error at that moment - not within 0.01 (that needs `cosim identify`,
    whose cell files meet it: tests/test_study_foreign_plants.py)."""
    r, sig, ctrl = _charge("dev", deviated, DEFAULT_MODEL, lfp_table, mode1, soc0)
    err = _assert_charge(r, sig, ctrl, NOMINAL.V_max_V, NOMINAL.one_C_A, 0.10)
    end_err = abs(r["charger.SOC_hat"][-1] - sig["SOC"][-1])
    assert abs(sig["SOC"][-1] - SOC_R) <= end_err + 0.005 and end_err <= err


@pytest.mark.parametrize("mode1", ["lq", "cccv"])
@pytest.mark.parametrize("soc0", [0.2, 0.6])
def test_nmc_cell_end_to_end(nmc, nmc_model, nmc_table, mode1, soc0):
    """Stack designed from the NMC cell file on the NMC plant: 4.2 V limit held, charge
    ends near the target."""
    r, sig, ctrl = _charge("nmc", nmc, nmc_model, nmc_table, mode1, soc0)
    _assert_charge(r, sig, ctrl, NMC.V_max_V, NMC.one_C_A, 0.05)
    assert sig["SOC"][-1] == pytest.approx(SOC_R, abs=0.01)
    assert -r["charger.I_cmd"].min() <= NMC.I_charge_max_A + 1e-12


@pytest.mark.parametrize("which", ["deviated", "nmc"])
def test_mode2_detects_cools_and_stops_at_measured_v_min(request, lfp_table, nmc_model,
                                                          nmc_table, which):
    """5 W fault at 10 min during an LQ charge from 0.6, run until Mode 2 has emptied the
    cell: detected within 60 s, T < 50 C, measured V_t >= V_min - 2 mV, and the
    discharge ends for good (I = 0) once V_min is reached."""
    plant = request.getfixturevalue(which)
    model, table = (DEFAULT_MODEL, lfp_table) if which == "deviated" else (nmc_model, nmc_table)
    cell = model.cell
    r, sig, ctrl = run(plant, model, table, "lq", 0.6, fault=True, t_end=5500.0)
    mode = r["charger.mode"]
    assert np.all(mode[r.time < T_FAULT] == 1.0)
    t_det = r.time[np.argmax(mode == 2.0)]
    assert mode.max() == 2.0 and T_FAULT < t_det <= T_FAULT + 60.0
    assert sig["T"].max() < cell.T_safe_max_K
    assert sig["V_t"].min() >= cell.V_min_V - 2e-3
    I = r["charger.I_cmd"]
    after = r.time > t_det + 1.0
    assert np.all(I[after] >= 0.0)
    assert I[-1] == 0.0 and sig["SOC"][-1] < 0.05  # emptied, then stopped
    k_stop = np.nonzero(I > 0.0)[0][-1]
    assert np.all(I[k_stop + 1:] == 0.0)
    th = r["charger.theta_hat"][1:]
    assert ctrl.estimator.theta_lo < th.min() and th.max() < ctrl.estimator.theta_hi


# --------------------------------------------------------------------------------------
# design from the cell file
# --------------------------------------------------------------------------------------
def test_stack_is_designed_from_the_cell_file(nmc_model):
    """ChargeController(cell=PATH): every limit, rate and gain from the file."""
    c = ChargeController("charger", cell=NMC_FILE, mode1="lq", table=None)
    m = c.m
    assert m.V_max == 4.2 and m.V_min == 2.5 and m.Q_C == 18000.0
    lim = c.mode1.limiter
    assert lim.v_hi == pytest.approx(4.2 - 1e-3) and lim.I_charge_max == 3.5
    # design current: 1.45C capped at the cell's 0.7C charge limit
    assert c.mode1.I_star == pytest.approx(3.5)
    assert c.mode1.table.theta[0] == pytest.approx(0.95 / 18000.0)
    assert c.mode2.I_H == pytest.approx(5.0) and c.mode2.I_L == pytest.approx(2.5)
    assert c.mode2.soc_low == pytest.approx(NMC.soc_entropy_positive)
    assert 0.43 < c.mode2.soc_low < 0.45  # the NMC table's - -> + sign change
    assert c.mode2.limiter.v_lo == pytest.approx(2.5 + 1e-3)
    assert c.estimator.sigma_I == pytest.approx(0.05) and c.estimator.dI_min == pytest.approx(0.5)
    # the observer's boundary layer keeps its discrete pole in [1/3, 1) for this mCp
    obs = c.observer
    pole = 1.0 - (m.hA + obs.L_T / obs.phi) / m.mCp
    assert 1.0 / 3.0 - 1e-12 <= pole < 1.0
    w = LQWeights.for_model(nmc_model)
    assert w.design_current == pytest.approx(3.5)


def test_soc_low_without_a_sign_change():
    import dataclasses

    zeros = dataclasses.replace(NOMINAL, mu_table_V_per_K=np.zeros(21))
    assert zeros.soc_entropy_positive == 1.0  # no entropic cooling: no I_L discharge
    pos = dataclasses.replace(NOMINAL, mu_table_V_per_K=np.full(21, 1e-4))
    assert pos.soc_entropy_positive == 0.0
    assert NOMINAL.soc_entropy_positive == pytest.approx(0.6542, abs=1e-4)


def test_bad_cell_file_names_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    txt = NMC_FILE.read_text().replace("V_min_V = 2.5", "V_min_V = 4.5")
    bad.write_text(txt)
    with pytest.raises(ValueError, match=r"bad\.toml.*V_min_V"):
        load_cell(bad)
    bad.write_text(NMC_FILE.read_text().replace("3.0728", "2.0"))
    with pytest.raises(ValueError, match=r"bad\.toml.*ocv_V"):
        load_cell(bad)


def test_use_cell_switches_the_default_model_and_back():
    from cosim.control.cellmodel import CELL_ENV, use_cell
    import os

    try:
        use_cell(NMC_FILE)
        assert DEFAULT_MODEL.V_max == 4.2 and os.environ[CELL_ENV] == str(NMC_FILE.resolve())
        c = ChargeController("charger", mode1="cccv")
        assert c.m.Q_C == 18000.0 and c.mode1.I_cc == pytest.approx(-5.0)
    finally:
        use_cell(None)
    assert DEFAULT_MODEL.V_max == NOMINAL.V_max_V and CELL_ENV not in os.environ


def test_cli_cell_flag_refuses_a_bad_file(tmp_path, capsys):
    from cosim.cli import main

    assert main(["simulate", str(tmp_path / "none.toml"), "--cell", str(tmp_path / "x.toml")]) == 2
    assert "x.toml" in capsys.readouterr().err
