"""Mode 2 (Algorithm 1, Appendix B): gains (B.8)-(B.9), coolant range, Case I and II."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from cosim.cell import NOMINAL
from cosim.control import (DEFAULT_MODEL, PAPER_BETAS, ChargeController, FaultTolerantController,
                           gain_kf1, gain_kf2, linearised_thermal)

sys.path.insert(0, str(Path(__file__).parent))
from test_control_refplant import RefPlant, run_closed_loop  # noqa: E402

M = DEFAULT_MODEL


@pytest.mark.parametrize("beta2,beta3", [PAPER_BETAS, (10.0, 1.0), (3.0, 0.2)])
@pytest.mark.parametrize("I,soc", [(M.one_C, 0.8), (0.5 * M.one_C, 0.3), (0.0, 0.5)])
def test_gains_equal_closed_forms_and_the_ARE(beta2, beta3, I, soc):
    """(B.8)-(B.9) closed forms == the steady state of the sweep (B.4)-(B.6) for the cost
    (B.3) computed independently: S from scipy's ARE, M from the steady state of
    -M' = a M - S b^2 M/beta3 - S (c f + d2) (B.5 with the sign of the derivation)."""
    f, eta = 3.0, 0.05
    a, b, c, d2 = linearised_thermal(M, I, soc, eta, M.T_ambient)
    # ARE for V = S X^2/2, cost (1/2)(beta2 X^2 + beta3 U^2): -> scipy with q = beta2, r = beta3
    S = solve_continuous_are(np.array([[a]]), np.array([[b]]), np.array([[beta2]]),
                             np.array([[beta3]]))[0, 0]
    w = c * f + d2
    Mss = S * w / (a - S * b * b / beta3)  # 0 = a M - S b^2 M/beta3 - S w
    K1_ref, U0_ref = -b * S / beta3, b * Mss / beta3  # (B.6)
    # (B.7) is the exact ARE root only for a = -b (entropic term I mu = 0 in a); otherwise
    # it is first-order accurate in the relative size of I mu against hA
    rel = 1e-9 if I == 0.0 else 2.0 * abs(I * M.mu(soc)) / M.hA
    assert gain_kf1(a, b, beta2, beta3) == pytest.approx(K1_ref, rel=rel)
    assert gain_kf2(b, c, f, d2, beta2, beta3) == pytest.approx(U0_ref, rel=rel)
    # the block uses the same closed forms
    ftc = FaultTolerantController(beta2=beta2, beta3=beta3)
    V_t = M.ocv(soc) - eta
    I_cmd, _ = ftc.command(I, V_t, 320.0, soc, 0.0, M.theta0, M.R0, f)
    if I_cmd == I:  # the branch picked the same current: gains must match exactly
        assert ftc.K_f1 == pytest.approx(K1_ref, rel=1e-9)


def test_gain_values_paper_and_default_weights():
    a, b, c, d2 = linearised_thermal(M, 0.0, 0.7, 0.0, M.T_ambient)
    assert gain_kf1(a, b, *PAPER_BETAS) == pytest.approx(1 - math.sqrt(1.2), rel=1e-12)
    assert gain_kf1(a, b, 10.0, 1.0) == pytest.approx(1 - math.sqrt(11.0), rel=1e-12)
    # fault part [K] for 5 W: paper weights ~ -5 K, defaults ~ -40 K (saturates at -20 C)
    assert gain_kf2(b, c, 5.0, 0.0, *PAPER_BETAS) == pytest.approx(-4.95, abs=0.05)
    assert gain_kf2(b, c, 5.0, 0.0, 10.0, 1.0) == pytest.approx(-39.7, abs=0.2)


def test_soc_low_from_the_entropy_table():
    ftc = FaultTolerantController()
    assert ftc.soc_low == pytest.approx(NOMINAL.soc_entropy_positive)
    assert M.mu(ftc.soc_low - 0.01) < 0.0 < M.mu(ftc.soc_low + 0.01)


def _case(table, f, betas=None, t_on=600.0, n=4500, noise=True):
    plant = RefPlant(soc0=0.6, noise_T=0.1 if noise else 0.0, noise_V=1e-3 if noise else 0.0,
                     seed=11)
    mode2 = {} if betas is None else dict(beta2=betas[0], beta3=betas[1])
    ctrl = ChargeController(table=table, mode2=mode2)
    return run_closed_loop(plant, ctrl, n, fault=lambda t: f if t >= t_on else 0.0), ctrl


@pytest.fixture(scope="module")
def table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


def test_case_I_large_fault_kept_below_50C_coolant_in_range(table):
    """Case I (Sec. 4.3): 5 W at t = 10 min during the LQ charge: detected, discharged at
    I_H = 1C, coolant within [-20 C, 25 C], T below 50 C; the paper's beta weights and no
    control leave it far hotter (lumped estimates ~74 C and ~82 C)."""
    r, ctrl = _case(table, 5.0)
    k = np.nonzero(r["mode"] == 2)[0][0]
    assert 0.0 < r["t"][k] - 600.0 <= 60.0
    assert r["T"].max() < NOMINAL.T_safe_max_K
    assert np.all((r["T_inf_cmd"] >= 253.15 - 1e-12) & (r["T_inf_cmd"] <= 298.15 + 1e-12))
    assert r["T_inf_cmd"][k + 30:].min() == pytest.approx(253.15)  # saturated chiller
    # Algorithm 1: small-fault branch (I_L) while f_th < f_hat <= f_lim, then I_H, latched
    k_large = np.nonzero(r["f_hat"] > 4.0)[0][0]
    assert np.all(r["I_cmd"][k:k_large] == pytest.approx(0.5 * M.one_C))
    assert np.all(r["I_cmd"][k_large:k_large + 300] == pytest.approx(M.one_C))
    assert r["SOC"][-1] < 0.02  # discharged to empty (SOC = 0 up to the V_min taper)
    r_paper, _ = _case(table, 5.0, betas=PAPER_BETAS)
    assert r_paper["T"].max() > NOMINAL.T_safe_max_K
    assert np.all(r_paper["T_inf_cmd"] >= 253.15)
    # uncontrolled: keep charging then rest at 25 C coolant with the fault on
    plant = RefPlant(soc0=0.6)
    Tmax = 0.0
    for k in range(4500):
        plant.step(1.0, -1.58 if plant.soc < 0.98 else 0.0, 298.15, 5.0 if k >= 600 else 0.0)
        Tmax = max(Tmax, plant.T_true)
    assert Tmax > r_paper["T"].max() > r["T"].max()


def test_case_II_small_fault_discharges_at_I_L_then_stops_at_soc_low(table):
    """Case II: 3 W: small-fault branch: I_L = 0.5C discharge while SOC >= SOC_low (entropic
    cooling, mu > 0), then I = 0; the coolant stays in range."""
    r, ctrl = _case(table, 3.0, n=6000)
    k = np.nonzero(r["mode"] == 2)[0][0]
    soc_low = ctrl.mode2.soc_low
    I = r["I_cmd"][k:]
    soc_hat_ok = r["SOC"][k:] > soc_low + 0.01
    assert np.all(I[soc_hat_ok] == pytest.approx(0.5 * M.one_C))
    assert np.all(I[r["SOC"][k:] < soc_low - 0.01] == 0.0)
    assert abs(r["SOC"][-1] - soc_low) < 0.01
    assert np.all((r["T_inf_cmd"] >= 253.15) & (r["T_inf_cmd"] <= 298.15))
    # entropic heat during the I_L discharge is cooling (-I T mu < 0)
    socs = r["SOC"][k:][soc_hat_ok]
    assert np.all(-0.5 * M.one_C * 300.0 * np.array([M.mu(s) for s in socs]) < 0.0)


def test_mode2_coolant_saturation_bounds():
    ftc = FaultTolerantController()
    for f in (0.0, 2.5, 5.0, 50.0):
        for T in (260.0, 298.15, 330.0, 400.0):
            _, T_inf = ftc.command(0.0, 3.3, T, 0.8, 0.0, M.theta0, M.R0, f)
            assert 253.15 <= T_inf <= 298.15
