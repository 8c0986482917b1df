"""The pack charger (cosim/pack/charger.py) in closed loop with the pack plant FMU:
per-cell laws identical to the single-cell ones, the pack current from the weakest
cell through the exact split, limits on every cell's measured V_t and T, balancing,
fault location; and the committed results of ``cosim run pack``."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.control.limits import CurrentLimiter
from cosim.estimation.ekf import StateEstimator
from cosim.pack.charger import PackCharger
from cosim.scenarios import pack as study

RESULTS = Path(__file__).resolve().parent.parent / "results" / "pack"


def _arrays(r, *names):
    return [np.asarray(r[n]) for n in names]


def test_per_cell_laws_and_pack_current_are_the_single_cell_laws():
    """2p3s pack with spread and bleeding: every cell's SOC_hat is, bit for bit, that of
    a stand-alone single-cell StateEstimator fed the cell's recorded branch current and
    voltage, and the pack current is, bit for bit, the CC-CV law over the stand-alone
    single-cell CurrentLimiters' bounds mapped through the split (numpy here)."""
    s, ch, arr = study.build_system("2p3s", seed=4, record=None,
                                    charger_kw={"c_rate": 2.0, "soc_target": 0.6})
    r = s.run(900.0)
    V, T, Ic, I_in, I_cmd, soc_hat, bleed, phase = _arrays(
        r, "charger.V_t", "charger.T", "charger.I_cell", "charger.I", "charger.I_cmd",
        "charger.SOC_hat", "charger.bleed", "charger.phase")
    N, Np = arr.n_cells, arr.n_parallel
    assert bleed.max() == 1.0 and np.ptp(Ic[-1]) > 0.01  # bleeding and an uneven split
    ests = [StateEstimator(model=ch.m, period=1.0) for _ in range(N)]
    lims = [CurrentLimiter(ch.m, dt=1.0, sigma_V=ch.sigma_V_trend) for _ in range(N)]
    for e in ests:
        e.start(0.0, None)
    checked = 0
    for i in range(len(V) - 1):
        x = np.empty((N, 4))
        for k in range(N):
            ests[k].update(1.0, Ic[i, k], V[i, k])
            x[k] = ests[k].soc, ests[k].v_c, ests[k].theta, ests[k].R
        assert np.array_equal(x[:, 0], soc_hat[i]), i
        lo = np.array([lims[k].charge_bound(Ic[i, k], V[i, k], T[i, k], *x[k]) for k in range(N)])
        G = 1.0 / x[:, 3]
        b_prev = bleed[i - 1] if i > 0 else np.zeros(N)
        Gs = G.reshape(-1, Np).sum(axis=1).repeat(Np)
        gb = (b_prev / 33.0).reshape(-1, Np).sum(axis=1).repeat(Np)
        slope = G / (Gs + gb)
        bound = I_in[i] + (lo - Ic[i]) / slope
        expected = max(ch.I_cc, min(bound.max(), 0.0))
        if phase[i] != 2.0:
            assert I_cmd[i] == expected, (i, I_cmd[i], expected)
            checked += 1
    assert checked > 100 and phase[-1] == 2.0


@pytest.fixture(scope="module")
def cv_charge():
    """1p12s at 2C to a mean SOC of 0.99: the CV phase on the highest cell."""
    s, ch, _ = study.build_system("1p12s", seed=5, charger_kw={"c_rate": 2.0,
                                                                "soc_target": 0.99})
    return s.run(3 * 3600.0, stop=[("charger.phase", ">=", 2.0)]), ch


def test_pack_cccv_holds_every_cells_voltage(cv_charge):
    """Every cell's true V_t within V_max + 2 mV (the measured one carries 1 mV noise)."""
    r, ch = cv_charge
    V, phase, I = _arrays(r, "pack.V_t", "charger.phase", "charger.I_cmd")
    v_max = ch.limiters[0].v_limit
    assert (phase == 1.0).sum() > 30  # a real CV phase
    assert V.max() <= v_max + 2e-3, V.max() - v_max
    # the CV phase brings the highest cell to V_max (within 3 mV) and the pack current
    # tapers below half the CC current: regulated on the highest cell, not the mean
    cv = phase == 1.0
    assert V[cv].max() > v_max - 3e-3
    assert (I[cv] > 0.5 * ch.I_cc).any()
    assert V[cv].mean(axis=1).max() < V[cv].max()


def test_pack_charge_derates_on_the_hottest_cell():
    """Cells started at 43.5 C (limit 45 C, derating band 3 K): the pack current follows
    the hottest cell's derating and no cell's T reaches T_max (exact sensors: the
    derating acts on the measured T, compared here with the plant's)."""
    T0 = np.full(12, 273.15 + 43.5)
    T0[7] += 0.8
    s, ch, _ = study.build_system("1p12s", seed=6, balance=False, plant_start={"T": T0},
                                  charger_kw={"c_rate": 2.0}, noise=False)
    r = s.run(600.0)
    T, I = _arrays(r, "pack.T", "charger.I_cmd")
    T_max = ch.limiters[0].T_max
    assert T.max() < T_max
    frac = np.clip((T_max - T[1:].max(axis=1)) / 3.0, 0.0, 1.0)
    assert np.all(-I[1:] <= frac * ch.m.I_charge_max + 1e-12)
    assert I[1:].max() < 0.0 and ch.fault_cell == -1  # charging, no false alarm


def test_balancing_cuts_the_final_soc_spread_to_a_third():
    """1p12s from SOC 0.2 to 0.95 (the study's case): the final SOC spread with
    balancing is at most a third of the spread without it."""
    a, _ = study.charge_case("1p12s", balance=False)
    b, _ = study.charge_case("1p12s", balance=True)
    assert a["done"] and b["done"] and a["soc_spread_final"] > 0.005
    assert b["soc_spread_final"] <= a["soc_spread_final"] / 3.0
    for c in (a, b):
        assert c["V_t_max_over_limit_mV"] <= 2.0 and c["T_max_K"] < c["T_limit_K"]
        assert not c["false_alarm"]


@pytest.mark.parametrize("seed,cell,t_fault", study.placements(3))
def test_a_5W_fault_is_located_in_its_cell(seed, cell, t_fault):
    """Random cell, random onset, sensor noise (the study's placements)."""
    f = study.fault_case(seed, cell, t_fault_s=t_fault)
    assert f["correct"] and not f["false_alarm"], f
    assert f["delay_s"] <= study.LOCATE_WITHIN_S


def test_a_5W_fault_in_a_parallel_group_is_located_in_its_cell():
    f = study.fault_case(7, 41, arrangement="4p24s")
    assert f["correct"] and not f["false_alarm"], f


def test_no_false_alarm_over_a_full_charge():
    f = study.fault_case(2100, None)
    assert f["located_cell"] == -1 and not f["false_alarm"] and f["mode_final"] == 1.0


def test_non_finite_measurement_is_refused_naming_the_time():
    ch = PackCharger("pc", "1p3s")
    u = [0.0] + [3.3] * 3 + [298.15] * 3 + [0.0] * 3
    ch.start(0.0, u)
    u[5] = math.nan
    with pytest.raises(ValueError, match=r"non-finite measurement at t = 4.0 s"):
        ch.step(4.0, 1.0, u)


def test_committed_results_meet_the_acceptance():
    """results/pack/summary.json of the full ``cosim run pack``."""
    s = json.loads((RESULTS / "summary.json").read_text())
    assert not s["quick"]
    for name in study.ARRANGEMENTS:
        fl = s["fault_location"][name]
        assert fl["n_placements"] == 20 and fl["n_located"] == 20, name
        assert fl["delay_max_s"] <= 60.0
        assert fl["n_no_fault_packs"] == 20 and fl["n_false_alarms"] == 0
        assert s["charges"][f"{name}_full"]["cv_phase_s"] > 0  # a CV phase, V_max reached
    for c in s["charges"].values():
        assert c["done"] and c["V_t_max_over_limit_mV"] <= 2.0 and c["T_max_K"] < c["T_limit_K"]
        assert not c["false_alarm"]
    # balancing: the series pack to 0.95, and both packs' series positions (what passive
    # balancing acts on) on the charge to full; the 4p24s pack to 0.95 is bounded by the
    # SOC estimates' errors on the LFP plateau (README, results/pack/report.md)
    ch = s["charges"]
    assert ch["1p12s_balanced"]["soc_spread_ratio"] <= 1 / 3
    assert ch["1p12s_full"]["soc_spread_ratio"] <= 1 / 3
    assert ch["4p24s_full"]["group_soc_spread_ratio"] <= 1 / 3
    assert ch["4p24s_balanced"]["group_soc_spread_ratio"] < 1.0
    m2 = s["mode2"]
    assert m2["located_cell"] == m2["fault_cell"] and m2["mode_final"] == 2.0


def _charger_ticks(n: int) -> tuple:
    """A 2p3s charger with coupling over n ticks of synthetic measurements (a charge, a
    hot cell that trips Mode 2); its outputs and whether it ran compiled."""
    ch = PackCharger("pc", "2p3s", G_neighbour=0.05)
    N = ch.n
    rng = np.random.default_rng(11)
    ch.start(0.0, None)
    I, rows = 0.0, []
    for i in range(n):
        T = 298.15 + 0.1 * max(i - 100, 0) * (np.arange(N) == 4) + 0.05 * rng.standard_normal(N)
        V = 3.30 + 2e-5 * i + 1e-3 * rng.standard_normal(N)
        u = [I, *V.tolist(), *T.tolist(), *([I / 2] * N)]
        out = ch.step(float(i), 1.0, u)
        I = out[0]
        rows.append(out)
    return np.array(rows), ch.compiled


def test_compiled_and_python_charger_give_the_same_doubles(pure_python):
    from cosim import compiled

    if not compiled.available():
        pytest.skip(f"the compiled stack is unavailable: {compiled.unavailable_reason()}")
    here, was = _charger_ticks(400)
    there, now = pure_python.call(_charger_ticks, 400)
    assert was is True and now is False
    assert (here[:, 2] == 2.0).any() and here[-1, 4] == 4.0  # Mode 2, hot cell 4 located
    assert here.tobytes() == there.tobytes()
