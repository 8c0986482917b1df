"""`cosim run foreign-plants` (issues 11 and 20, acceptance): five foreign plants, each
with the cell file ``cosim identify`` wrote for it, under the unchanged controller stack.

* live: the study in quick mode (the four ECM plants: the issue's LFP variant, the
  NMC811 cell, the LFP cell with OCV hysteresis and the C Model-Exchange LCO pouch cell
  of issue 20) through the CLI, its table asserted against the issues' bounds;
* the committed full run (``results/foreign-plants``, all five plants
  including PyBaMM's SPMe, which takes minutes) asserted the same way, from the raw
  numbers (not from the study's own pass/fail column);
* the same study on two plants with steep ends like those of issue 20's filer, built
  by this test session (``tests/steep_plants.py``: a 3 Ah NMC cell whose voltage
  collapses by up to 80 mV per 1 s step at 1C near empty, a 2.75 Ah LTO cell rated for
  10C), where the limiter of every commanded current matters most.

Bounds a plant does not meet yet are listed in :data:`OPEN` with the issue item that
owns them: left out of the acceptance asserts and asserted in strict-xfail tests, which
fail once the owning change makes them pass (then remove the entry).
"""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main

sys.path.insert(0, str(Path(__file__).parent))

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results" / "foreign-plants"
SOC_R = 0.98
PLANTS_QUICK = ["ecm2rc", "nmc811", "lfp_hyst", "lco_pouch"]
PLANTS_FULL = ["ecm2rc", "pybamm_lfp", "nmc811", "lfp_hyst", "lco_pouch"]
#: plant -> {charge: why}: end-SOC bounds not met yet (see the module docstring)
OPEN = {"lco_pouch": {
    k: "issue 20 item 4: the estimator ends the charge at SOC_hat 0.980 (standard deviation "
       "0.007) at true SOC 0.968 (one-RC fit residual 5.8 mV, OCV slope 1.6 V/SOC near full)"
    for k in ("lq_0.6", "cccv_0.6")}}


def _assert_identification(name: str, r: dict):
    e = r["identification_error"]
    assert abs(e["capacity_rel"]) <= 0.01, (name, e)
    assert abs(e["R0_rel"]) <= 0.05, (name, e)
    assert abs(e["mCp_rel"]) <= 0.05 and abs(e["hA_rel"]) <= 0.05, (name, e)
    assert e["ocv_rms_mV"] <= 5.0, (name, e)
    # issue 20: as accurate as before the limiter (capacity within 0.5 %, R0 within 0.1 %,
    # heat capacity and hA exact, OCV within ~2 mV RMS: the hysteresis cell's CV ends on its
    # branch, 15 mV from the mean OCV), with every sample of every experiment inside
    # [V_min - 2 mV, V_max + 2 mV]
    assert abs(e["capacity_rel"]) <= 0.005 and abs(e["R0_rel"]) <= 0.001, (name, e)
    assert abs(e["mCp_rel"]) <= 1e-4 and abs(e["hA_rel"]) <= 1e-4, (name, e)
    assert e["ocv_rms_mV"] <= 2.0, (name, e)
    idn = r["identify"]
    assert idn["V_over_max_mV"] <= 2.0 and idn["V_under_min_mV"] <= 2.0, (name, idn)


def _assert_charges(name: str, r: dict):
    assert set(r["charges"]) == {"lq_0.2", "lq_0.6", "cccv_0.2", "cccv_0.6"}
    for k, c in r["charges"].items():
        assert c["soc0"] == pytest.approx(float(k.split("_")[1]), abs=1e-6), (name, k)
        assert c["stop"] == "charged", (name, k, c)
        if k not in OPEN.get(name, {}):
            assert abs(c["soc_end"] - SOC_R) <= 0.01, (name, k, c["soc_end"])
        assert c["V_meas_max_V"] <= c["V_limit_max_V"] + 2e-3, (name, k, c["V_meas_max_V"])
        assert c["mode_max"] == 1.0, (name, k)
        # no chatter: reversals of the current's direction of change (swings > 1 % of 1C)
        assert c["reversals"] <= 20, (name, k, c["reversals"])


def _assert_fault_and_false_alarms(name: str, r: dict, n_false: int = 100):
    assert set(r["faults"]) == {"0.3", "0.6"}
    for f in [r["fault"]] + list(r["faults"].values()):
        assert 0.0 < f["detect_delay_s"] <= 60.0, (name, f)
        assert f["T_max_K"] < 323.15, (name, f)
        assert f["V_meas_min_V"] >= f["V_limit_min_V"] - 2e-3, (name, f)
        # Mode 2 holds V_min on the measured voltage until the run ends
        assert f["V_meas_min_mode2_V"] >= f["V_limit_min_V"] - 2e-3, (name, f)
    fa = r["false_alarms"]
    assert fa["runs"] == n_false and fa["ok"] == n_false and fa["false_alarms"] == 0, (name, fa)
    assert fa["f_hat_abs_max_W"] < 2.0


def _assert_plant(name: str, r: dict):
    _assert_identification(name, r)
    _assert_charges(name, r)
    _assert_fault_and_false_alarms(name, r)


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("foreign_plants")
    assert main(["run", "foreign-plants", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


def _open_checks(plants) -> dict:
    return {n: sorted(f"charge {k} ends within 0.01 of {SOC_R}" for k in OPEN.get(n, {}))
            for n in plants}


def test_quick_study_meets_the_acceptance_bounds(quick_study):
    out, s = quick_study
    assert list(s["plants"]) == PLANTS_QUICK
    for name, r in s["plants"].items():
        _assert_plant(name, r)
    assert {n: sorted(v) for n, v in s["failed_checks"].items()} == _open_checks(PLANTS_QUICK)


@pytest.mark.xfail(strict=True, reason="OPEN: end-SOC bounds not met yet (see OPEN)")
@pytest.mark.parametrize("name, charge", [(n, k) for n, v in OPEN.items() for k in v])
def test_open_end_soc_bounds(quick_study, name, charge):
    c = quick_study[1]["plants"][name]["charges"][charge]
    assert abs(c["soc_end"] - SOC_R) <= 0.01, (name, charge, c["soc_end"], OPEN[name][charge])


def test_quick_study_writes_the_table_and_the_cell_files(quick_study):
    from cosim.cell import load_cell

    out, s = quick_study
    rows = list(csv.reader((out / "foreign_plants.csv").open()))
    assert rows[0][0] == "plant" and [r[0] for r in rows[1:]] == PLANTS_QUICK
    # the columns of issue 20, from the summary's numbers
    head = rows[0]
    for row in rows[1:]:
        r = s["plants"][row[0]]
        col = dict(zip(head, row))
        assert int(col["reversals (max)"]) == max(c["reversals"] for c in r["charges"].values())
        idn = r["identify"]
        assert float(col["identify V_t beyond window [mV]"]) == pytest.approx(
            max(idn["V_over_max_mV"], idn["V_under_min_mV"]), abs=0.01)
        for s0 in ("0.3", "0.6"):
            f = r["faults"][s0]
            assert float(col[f"Mode 2 V_t min - V_min from {s0} [mV]"]) == pytest.approx(
                (f["V_meas_min_mode2_V"] - f["V_limit_min_V"]) * 1e3, abs=0.01)
    assert all(r[-1] == ("NO" if r[0] in OPEN else "yes") for r in rows[1:])
    assert "| ecm2rc |" in (out / "report.md").read_text()
    # the NMC cell file has the NMC window: another chemistry, nothing LFP-specific
    nmc = load_cell(out / "nmc811" / "cell.toml")
    assert (nmc.V_min_V, nmc.V_max_V) == (2.5, 4.2)
    assert nmc.capacity_C == pytest.approx(18000.0, rel=0.01)
    # the hysteresis plant's cell file carries the measured hysteresis; the others none
    hy = load_cell(out / "lfp_hyst" / "cell.toml")
    assert hy.hysteresis_V == pytest.approx(0.015, rel=0.02) and hy.hysteresis_gamma > 0
    assert nmc.hysteresis_V == 0.0 and load_cell(out / "ecm2rc" / "cell.toml").hysteresis_V == 0.0
    # the C Model-Exchange plant: its own window, its capacity from the mAh parameter (the
    # charge between the window's edges, where the cycler's CV holds stop short of the
    # plant's SOC 0 and 1 by about 1 mV of OCV: 0.1-0.2 % of Q)
    lco = load_cell(out / "lco_pouch" / "cell.toml")
    assert (lco.V_min_V, lco.V_max_V) == (3.0, 4.2) and lco.capacity_C == pytest.approx(8208.0, rel=0.002)


def _committed():
    return json.loads((COMMITTED / "summary.json").read_text())


def test_committed_full_study_meets_the_acceptance_bounds():
    s = _committed()
    assert list(s["plants"]) == PLANTS_FULL and not s["quick"]
    for name in PLANTS_FULL:
        _assert_plant(name, s["plants"][name])
    assert {n: sorted(v) for n, v in s["failed_checks"].items()} == _open_checks(PLANTS_FULL)
    rows = list(csv.reader((COMMITTED / "foreign_plants.csv").open()))
    assert [r[0] for r in rows[1:]] == PLANTS_FULL
    # the committed cell files load and match the summary's identification
    from cosim.cell import load_cell

    for name, r in s["plants"].items():
        cell = load_cell(COMMITTED / name / "cell.toml")
        assert cell.capacity_C == pytest.approx(r["identify"]["capacity_C"], rel=1e-6)
        assert math.isfinite(cell.R0_ohm) and cell.R0_ohm == pytest.approx(r["identify"]["R0_ohm"], rel=1e-6)


# ---- plants with steep ends like issue 20's filer's (built by this session) ----------------
STEEP = ["nmc_knee", "lto"]


@pytest.fixture(scope="module")
def steep_study(tmp_path_factory):
    """The foreign-plants study of each steep plant (identification, charges, faults,
    100 noisy charges), from its FMU, port map and truth."""
    import steep_plants

    from cosim.scenarios import foreign_plants as fp

    out = tmp_path_factory.mktemp("steep_plants")
    plants = {}
    for name in STEEP:
        fmu, pmap, truth = steep_plants.build(name, out / "fmus")
        plants[name] = fp.plant_study(name, out, fmu=fmu, pmap=pmap, truth=truth)
    return plants


@pytest.mark.parametrize("name", STEEP)
def test_steep_plants_meet_the_acceptance_bounds(steep_study, name):
    _assert_plant(name, steep_study[name])
    assert all(steep_study[name]["checks"].values()), steep_study[name]["checks"]


def test_the_nmc_knee_is_steep_where_mode2_reaches_v_min(steep_study):
    """The premise: where V_t reaches V_min under 1C, the knee falls by tens of mV per
    1 s step (the filer's 70 mV), and Mode 2 reached V_min from SOC 0.3 (the bound
    was needed: within 10 mV of it)."""
    import steep_plants

    p = steep_plants.PLANTS["nmc_knee"]
    I1C = p.capacity_mAh * 3.6 / 3600.0
    s = np.linspace(0.0, 0.01, 10001)
    v_t = p.ocv_at(s) - I1C * p.truth()["R0_ohm"]  # at 1C, 1 s after a step from rest
    k = int(np.argmin(np.abs(v_t - p.V_min)))
    step_V = p.ocv_at(s[k]) - p.ocv_at(s[k] - 1.0 / 3600.0)  # one 1 s step of 1C discharge
    assert step_V > 0.05
    f = steep_study["nmc_knee"]["faults"]["0.3"]
    assert f["V_meas_min_mode2_V"] - f["V_limit_min_V"] < 10e-3
