"""Fault studies of Sec. 4.3 (``observer``, ``fault-case-1``, ``fault-case-2``, ``entropy``)
on short horizons: the physical claims of the paper and the files each study writes.

The claims are checked on the recorded signals (CSV) where possible, not only on the
summary the study computed from them.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.cell import NOMINAL
from cosim.cli import main
from cosim.control import DEFAULT_MODEL, FaultTolerantController
from cosim.recorder import read_csv
from cosim.scenarios import STUDIES, faults

T_SAFE = NOMINAL.T_safe_max_K  # 50 C
FTC = FaultTolerantController()


def _files(out, *names):
    for n in names:
        p = out / n
        assert p.exists() and p.stat().st_size > 0, n


@pytest.fixture(scope="module")
def observer_study(tmp_path_factory, battery_fmu):
    out = tmp_path_factory.mktemp("observer")
    return out, STUDIES["observer"](out, quick=True)


@pytest.fixture(scope="module")
def case1(tmp_path_factory, battery_fmu):
    out = tmp_path_factory.mktemp("case1")
    assert main(["run", "fault-case-1", "--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def case2(tmp_path_factory, battery_fmu):
    out = tmp_path_factory.mktemp("case2")
    return out, STUDIES["fault-case-2"](out, quick=True)


@pytest.fixture(scope="module")
def entropy(tmp_path_factory, battery_fmu):
    out = tmp_path_factory.mktemp("entropy")
    return out, STUDIES["entropy"](out, quick=True)


# --- blocks ------------------------------------------------------------------------------
def test_sensor_noise_block_is_seeded_white_noise_of_the_given_sigma():
    def draw(seed, n=20000):
        b = faults.SensorNoise("s", sigma_V=1e-3, sigma_T=0.1, seed=seed)
        b.start(0.0, (3.3, 300.0))
        return np.array([b.step(float(k), 1.0, (3.3, 300.0)) for k in range(n)])

    a, b, c = draw(1), draw(1), draw(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    eV, eT = a[:, 0] - 3.3, a[:, 1] - 300.0
    assert abs(eV.mean()) < 3e-5 and eV.std() == pytest.approx(1e-3, rel=0.03)
    assert abs(eT.mean()) < 3e-3 and eT.std() == pytest.approx(0.1, rel=0.03)
    assert abs(np.corrcoef(eT[:-1], eT[1:])[0, 1]) < 0.03  # white
    assert abs(np.corrcoef(eV, eT)[0, 1]) < 0.03  # independent channels


# --- observer (Fig. 8) -------------------------------------------------------------------
def test_observer_estimates_converge_from_wrong_initial_values(observer_study):
    out, s = observer_study
    _files(out, "summary.json", "report.md", "fig8_observer.png", "fig8_states.png",
           "observer_no_fault.csv", "observer_small_fault.csv")
    nf, sf = s["no_fault"], s["small_fault"]
    assert s["initial_estimates"]["soc0_true"] - s["initial_estimates"]["soc_hat0"] == pytest.approx(0.2)
    assert nf["T_hat_error0_K"] == pytest.approx(2.0) and sf["T_hat_error0_K"] == pytest.approx(-1.0)
    # reaching phase of the sliding mode: <= mCp |T~(0)| / (L_T - |f|) = 8 s for 2 K
    bound = DEFAULT_MODEL.mCp * 2.0 / faults.OBSERVER.L_T
    assert nf["T_hat_settle_s"] <= bound + 2.0
    assert nf["T_hat_rms_error_after_settle_K"] < faults.SIGMA_T_K
    # no fault: f_hat from 1 W back to ~0, far below f_th, no false alarm
    assert not nf["false_alarm"] and not sf["false_alarm"]
    assert nf["f_hat_settle_no_fault_s"] < 300.0
    assert nf["f_hat_max_no_fault_after_60s_W"] < 0.25 * faults.F_TH_W
    # SOC from an error of 0.2, theta/R from +10 %/+30 %
    for r in (nf, sf):
        assert r["soc_hat_settle_s"] < 600.0 and abs(r["soc_hat_error_end"]) < 0.01
        assert abs(r["R_hat_rel_error_end"]) < 0.05 and abs(r["theta_hat_rel_error_end"]) < 0.05


def test_observer_small_fault_estimate_and_boundary_layer_lag(observer_study):
    out, s = observer_study
    sf = s["small_fault"]
    assert 0.0 < sf["detect_delay_s"] <= 60.0
    assert sf["detect_delay_s"] == pytest.approx(sf["detect_delay_first_order_s"], abs=6.0)
    assert sf["f_hat_mean_after_5tau_W"] == pytest.approx(faults.F_CASE_2_W, rel=0.02)
    assert sf["f_hat_fraction_within_5pct_after_5tau"] > 0.95
    # inside the boundary layer T_hat lags T by f phi / L_T (-0.15 K for 3 W)
    assert sf["T_hat_bias_after_5tau_K"] == pytest.approx(sf["T_hat_bias_boundary_layer_K"], abs=0.02)
    d = read_csv(out / "observer_small_fault.csv")
    t, f_hat = d["time"], d["charger.f_hat"]
    assert np.all(d["plant.f"][t >= faults.T_FAULT_S] == faults.F_CASE_2_W)
    assert np.all(d["plant.f"][t < faults.T_FAULT_S] == 0.0)
    k = np.nonzero(d["charger.mode"] >= 2)[0][0]
    assert f_hat[k] > faults.F_TH_W >= f_hat[k - 1]  # the decision fires at the crossing


# --- Case I (Fig. 9) ---------------------------------------------------------------------
def test_case_1_detected_within_60s_and_kept_below_50C_while_uncontrolled_exceeds(case1):
    out, s = case1
    _files(out, "summary.json", "report.md", "fig9_case1.png", "case1_ftc.csv",
           "case1_uncontrolled.csv", "case1_ftc_paper_betas.csv")
    for key in ("detect_delay_s", "T_max_ftc_K", "T_max_uncontrolled_K", "soc_end"):
        assert key in s
    assert 0.0 < s["detect_delay_s"] <= 60.0
    ftc = read_csv(out / "case1_ftc.csv")
    unc = read_csv(out / "case1_uncontrolled.csv")
    assert ftc["plant.T"].max() == pytest.approx(s["T_max_ftc_K"])
    assert ftc["plant.T"].max() < T_SAFE < unc["plant.T"].max()
    assert unc["plant.T"].max() == pytest.approx(s["T_max_uncontrolled_K"])
    # the paper's weights cool less than the default ones
    assert s["T_max_ftc_K"] < s["T_max_ftc_paper_betas_K"]
    # no control: never in Mode 2, nominal coolant, never discharges
    assert np.all(unc["charger.mode"] == 1) and np.all(unc["plant.T_inf"] == NOMINAL.T_ambient_K)
    assert np.all(unc["plant.I"] <= 0.0)


def test_case_1_current_and_coolant_follow_algorithm_1(case1):
    out, s = case1
    d = read_csv(out / "case1_ftc.csv")
    t, I, f_hat, mode = d["time"], d["charger.I_cmd"], d["charger.f_hat"], d["charger.mode"]
    k_det = np.nonzero(mode >= 2)[0][0]
    k_large = np.nonzero((f_hat > faults.F_LIM_W) & (t >= faults.T_FAULT_S))[0][0]
    assert k_large >= k_det
    # small-fault branch (I_L) until f_hat > f_lim, then I_H = 1C (latched)
    # (the recorded f_hat is the one the decision at that tick used)
    assert np.allclose(I[k_det:k_large], FTC.I_L)
    assert np.allclose(I[k_large:], FTC.I_H)
    assert s["I_H_A"] == pytest.approx(NOMINAL.one_C_A)
    assert np.all(np.diff(d["plant.SOC"][k_large + 1:]) < 0.0)  # discharging
    assert np.all(I[:k_det] <= 0.0)  # charging before the detection
    # coolant within the chiller's range, at its -20 C floor soon after detection
    T_inf = d["plant.T_inf"]
    assert np.all((T_inf >= FTC.T_inf_min - 1e-9) & (T_inf <= FTC.T_inf_max + 1e-9))
    assert np.all(T_inf[k_det + 60:] == pytest.approx(FTC.T_inf_min))
    report = (out / "report.md").read_text()
    assert f"{s['T_max_ftc_K'] - 273.15:.1f}" in report and "below 50 C" in report


# --- Case II (Fig. 10) -------------------------------------------------------------------
def test_case_2_detected_and_current_switches_with_soc_as_algorithm_1(case2):
    out, s = case2
    _files(out, "summary.json", "report.md", "fig10_case2.png", "case2_ftc.csv")
    assert 0.0 < s["detect_delay_s"] <= 60.0
    assert s["soc_low"] == pytest.approx(NOMINAL.soc_entropy_positive)
    assert s["soc_at_detection"] > s["soc_low"]  # fault found in the mu > 0 region
    d = read_csv(out / "case2_ftc.csv")
    t, I, soc_hat = d["time"], d["charger.I_cmd"], d["charger.SOC_hat"]
    k_det = np.nonzero(d["charger.mode"] >= 2)[0][0]
    assert np.all(d["charger.f_hat"][k_det:] <= faults.F_LIM_W)  # stays a small fault
    after_I, after_soc = I[k_det:], soc_hat[k_det:]
    below = np.nonzero(after_soc < s["soc_low"])[0]
    assert len(below), "the horizon must reach SOC_low"
    k_sw = below[0]
    # Algorithm 1: I = I_L while SOC_hat >= SOC_low, then I = 0 from the first sample below
    assert np.allclose(after_I[:k_sw], FTC.I_L)
    assert np.all(after_I[k_sw:] == 0.0)
    assert t[k_det + k_sw] == pytest.approx(s["t_switch_to_zero_s"])
    assert abs(d["plant.SOC"][-1] - s["soc_low"]) < 0.01
    # entropic cooling during the I_L discharge (mu > 0 above SOC_low)
    dis = slice(k_det + 5, k_det + k_sw - 5)
    assert np.all(d["plant.Q_reversible"][dis] < 0.0)
    assert s["T_max_ftc_K"] < s["T_max_ftc_paper_betas_K"] < s["T_max_uncontrolled_K"]
    T_inf = d["plant.T_inf"]
    assert np.all((T_inf >= FTC.T_inf_min - 1e-9) & (T_inf <= FTC.T_inf_max + 1e-9))


# --- entropy (Fig. 11) -------------------------------------------------------------------
def test_entropy_scenarios_heat_signs_and_ordering(entropy):
    out, s = entropy
    _files(out, "summary.json", "report.md", "fig11_entropy.png", "fig11_difference.png",
           "entropy_default_discharge_I_L.csv")
    assert set(s["T_max_K"]) == {"keep_current", "zero_current", "discharge_I_L"}
    assert s["soc_at_detection"] > s["soc_low"]
    for v in ("default", "paper_betas"):
        runs = s["variants"][v]["runs"]
        # the discharge stays in the mu > 0 region over the window
        assert runs["discharge_I_L"]["soc_end"] > s["soc_low"]
        # Q_rev = -I T mu: cooling for the discharge, heating for the charge, ~0 at I = 0
        assert runs["discharge_I_L"]["Q_reversible_after_detection_J"] < -1.0
        assert runs["keep_current"]["Q_reversible_after_detection_J"] > 1.0
        assert abs(runs["zero_current"]["Q_reversible_after_detection_J"]) < 0.1
        # keeping the charge on (Joule + entropic heat) is the hottest
        assert runs["keep_current"]["T_max_K"] > runs["zero_current"]["T_max_K"]
        assert runs["keep_current"]["T_max_K"] > runs["discharge_I_L"]["T_max_K"]
    # with the paper's weights T rises for long enough after the detection for the
    # current choice to show: the paper's ordering (tenths of a kelvin)
    pb = s["variants"]["paper_betas"]["runs"]
    assert (pb["discharge_I_L"]["T_max_K"] < pb["zero_current"]["T_max_K"]
            < pb["keep_current"]["T_max_K"] - 0.1)
    csv = read_csv(out / "entropy_default_zero_current.csv")
    k = np.nonzero(csv["charger.mode"] >= 2)[0][0]
    assert np.all(csv["plant.I"][k + 1:] == 0.0)
    assert s["ordering_T_max"] in (out / "report.md").read_text()


def test_scenario_policies_pick_the_current():
    """Mode 2 current branch per policy; the coolant law is Algorithm 1's in all."""
    charger = faults.StudyCharger(table=faults.gain_table())
    out = {}
    for p in ("algorithm1", "zero_current", "discharge_I_L"):
        m2 = faults.ScenarioMode2(p, charger)
        out[p] = m2.command(0.0, 3.3, 310.0, 0.8, 0.0, DEFAULT_MODEL.theta0, DEFAULT_MODEL.R0, 3.0)
    assert out["algorithm1"][0] == pytest.approx(FTC.I_L)  # small fault above SOC_low
    assert out["zero_current"][0] == 0.0
    assert out["discharge_I_L"][0] == pytest.approx(FTC.I_L)
    for I, T_inf in out.values():
        assert FTC.T_inf_min <= T_inf <= FTC.T_inf_max
    with pytest.raises(ValueError):
        faults.ScenarioMode2("bogus", charger)
    assert math.isfinite(out["zero_current"][1])
