"""Fault detector and estimator, Eqs. (8)-(9) and Appendix A, in closed loop on the reference plant."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.control import DEFAULT_MODEL, ChargeController, GainTable, LQDesign
from cosim.estimation import SlidingModeFaultObserver

sys.path.insert(0, str(Path(__file__).parent))
from test_control_refplant import RefPlant, run_closed_loop  # noqa: E402

M = DEFAULT_MODEL
T_ON = 600.0


@pytest.fixture(scope="module")
def table():
    return GainTable(LQDesign(M))


def _run(table, f, noise, n, observer=None, soc0=0.6):
    plant = RefPlant(soc0=soc0, noise_T=0.1 if noise else 0.0, noise_V=1e-3 if noise else 0.0,
                     seed=21)
    ctrl = ChargeController(table=table, observer=observer or {})
    return run_closed_loop(plant, ctrl, n, fault=lambda t: f if t >= T_ON else 0.0)


def test_no_fault_full_charge_with_sensor_noise_stays_below_threshold(table):
    """No fault, 0.1 K / 1 mV noise, observer started 1 K off: after the initial transient
    f_hat stays far below f_th over a full LQ charge 0.6 -> 0.98 (and the rest after it)."""
    r = _run(table, 0.0, True, 1500, observer=dict(T_hat_offset=1.0))
    assert r["SOC"].max() > 0.975  # a full charge happened
    after = r["t"] > 60.0
    assert np.all(r["mode"] == 1)
    assert np.abs(r["f_hat"][after]).max() < 0.25 * 2.0


@pytest.mark.parametrize("f", [3.0, 5.0])
def test_step_fault_estimate_and_detection_time(table, f):
    """Step fault at 10 min. Noise-free: f_hat within 5 % of f from 5 tau after onset on;
    with noise: detection within 60 s and the mean within 5 %, 95 % of samples within 5 %."""
    tau = 40.0
    for noise in (False, True):
        r = _run(table, f, noise, 2400)
        k_det = np.nonzero(r["mode"] == 2)[0][0]
        delay = r["t"][k_det] - T_ON
        assert 0.0 < delay <= 60.0
        # first-order filter of a step plus the reaching phase: delay ~ tau ln(f/(f - f_th))
        assert delay == pytest.approx(tau * np.log(f / (f - 2.0)), abs=6.0)
        settled = r["f_hat"][r["t"] >= T_ON + 5 * tau]
        if not noise:
            assert np.all(np.abs(settled - f) <= 0.05 * f)
        else:
            assert abs(settled.mean() - f) <= 0.05 * f
            assert np.mean(np.abs(settled - f) <= 0.05 * f) >= 0.95


def _open_loop_observer(observer, f, n=1500, noise_T=0.0, I=-1.5):
    """Observer on the reference plant under a fixed current; returns (T_hat - T, f_hat)."""
    plant = RefPlant(soc0=0.6, noise_T=noise_T, seed=3)
    y = observer.start(0.0, plant.measure() + (298.15, 0.6))
    eT, fh = [], []
    for k in range(n):
        Im, V, T = plant.measure()
        soc = plant.soc
        observer.step(float(k), 1.0, (I, V, T, 298.15, soc))
        plant.step(1.0, I, 298.15, f)
        eT.append(observer.T_hat - plant.T_true)
        fh.append(observer.f_hat)
    return np.array(eT), np.array(fh)


def test_discrete_sliding_mode_chatter_sign_vs_substeps_vs_boundary_layer():
    """The naive sign law at the 1 s sample rate chatters: T_hat jumps by ~L_T dt/mCp and
    f_hat ripples; running the sign law at 20 internal substeps or using the boundary
    layer keeps the average (f_hat -> f) with the chatter cut accordingly."""
    L_T, f = 10.0, 3.0
    res = {}
    for name, kw in (("sign1", dict(method="sign", n_sub=1)),
                     ("sign20", dict(method="sign", n_sub=20)),
                     ("layer", dict(method="boundary_layer"))):
        eT, fh = _open_loop_observer(SlidingModeFaultObserver(L_T=L_T, **kw), f)
        tail = slice(600, None)
        res[name] = (np.ptp(eT[tail]), np.ptp(fh[tail]), fh[tail].mean())
    step = L_T * 1.0 / M.mCp  # 0.254 K per sample
    assert res["sign1"][0] > 0.5 * step  # chatter of order one switching step
    assert res["sign20"][0] < 0.15 * step
    assert res["layer"][0] < 0.05 * step
    assert res["sign1"][1] > 3.0 * res["sign20"][1]
    assert res["sign1"][1] > 3.0 * res["layer"][1]
    for name, (_, ripple, mean) in res.items():
        assert mean == pytest.approx(f, rel=0.02), name  # the average is right in all three


def test_reaching_from_wrong_initial_temperature():
    """Appendix A: with L_T > |f| the error reaches the layer in <= mCp |e0|/(L_T - |f|)."""
    obs = SlidingModeFaultObserver(L_T=10.0, T_hat_offset=-2.0)
    eT, _ = _open_loop_observer(obs, 3.0, n=120)
    t_reach = M.mCp * 2.0 / (10.0 - 3.0)
    k = int(np.ceil(t_reach)) + 5
    assert np.abs(eT[k:]).max() < 0.5  # inside the 0.5 K boundary layer
    assert np.abs(eT[0]) > 1.5
