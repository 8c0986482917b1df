"""Fault detector and estimator, Eqs. (8)-(9) and Appendix A, in closed loop on the reference plant."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.control import DEFAULT_MODEL, ChargeController
from cosim.estimation import SlidingModeFaultObserver

sys.path.insert(0, str(Path(__file__).parent))
from test_control_refplant import RefPlant, run_closed_loop  # noqa: E402

M = DEFAULT_MODEL
T_ON = 600.0


@pytest.fixture(scope="module")
def table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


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
    observer.start(0.0, plant.measure() + (298.15, 0.6))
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


# --- model mismatch: the observer's model is the nominal cell, the plant is not ---------------
def _cell(name):
    """The plant's cell for a mismatch case (the observer keeps the nominal model)."""
    import dataclasses

    from cosim.cell import NOMINAL as C

    cases = {
        "perfect": {},
        "hA+20%": dict(h_W_per_m2K=1.2 * C.h_W_per_m2K),
        "hA-20%": dict(h_W_per_m2K=0.8 * C.h_W_per_m2K),
        "mCp+15%": dict(mass_kg=1.15 * C.mass_kg),
        "mCp-15%": dict(mass_kg=0.85 * C.mass_kg),
        "R+30%": dict(R0_ohm=1.3 * C.R0_ohm),
        "OCV+10mV": dict(ocv_table_V=C.ocv_table_V + 0.010),
        "OCV-10mV": dict(ocv_table_V=C.ocv_table_V - 0.010),
    }
    return dataclasses.replace(C, **cases[name])


MISMATCH = ["hA+20%", "hA-20%", "mCp+15%", "mCp-15%", "R+30%", "OCV+10mV", "OCV-10mV"]


def _open_loop(cell, f=0.0, n=1500, I=-1.5, T_inf=298.15):
    """The observer (nominal model, true SOC as SOC_hat) on a plant with ``cell``; returns
    arrays t, T (true), I, f_hat."""
    plant = RefPlant(soc0=0.6, cell=cell)
    obs = SlidingModeFaultObserver()
    obs.start(0.0, plant.measure() + (T_inf, 0.6))
    T, fh = [], []
    for k in range(n):
        _, V, Tm = plant.measure()
        T.append(plant.T_true)
        obs.step(float(k), 1.0, (I, V, Tm, T_inf, plant.soc))
        plant.step(1.0, I, T_inf, f)
        fh.append(obs.f_hat)
    return np.arange(n, dtype=float), np.array(T), I, np.array(fh)


def _mismatch_bound(cell, t, T, I, T_inf=298.15):
    """Largest no-fault f_hat a model mismatch can cause, from the plant's trajectory.

    Under sliding the observer's temperature follows T, so its injection v is what Eq. (8)
    with the model's hA_m, mCp_m and heat q_m needs to reproduce the plant's
    mCp dT/dt = -hA (T - T_inf) + Q + f, i.e. v = mCp_m dT/dt + hA_m (T - T_inf) - q_m:
        v = f + (hA_m - hA)(T - T_inf) + (mCp_m - mCp) dT/dt + (Q - q_m).
    The heat is computed from the measured V_t, so a resistance error does not enter;
    with the true SOC, Q - q_m = -I (OCV_m - OCV) (the OCV offset). f_hat is a unit-gain
    first-order filter of v, so |f_hat| <= max |v| (f = 0). Returns (bound [W], v(t) [W])."""
    m = M
    dTdt = np.gradient(T, t)
    v = ((m.hA - cell.hA_W_per_K) * (T - T_inf) + (m.mCp - cell.mCp_J_per_K) * dTdt
         - I * (m.cell.ocv_table_V[0] - cell.ocv_table_V[0]))
    return float(np.abs(v).max()), v


@pytest.mark.parametrize("case", MISMATCH)
def test_mismatched_model_no_fault_f_hat_follows_the_derived_bias(case):
    """Open loop, 1.5 A charge, no fault, no noise: the no-fault f_hat of the nominal
    observer on a mismatched plant stays within the bound of _mismatch_bound (plus the
    perfect model's own residual), is far below f_th, and once the temperature has
    settled equals the predicted bias v within 10 % (or 0.01 W)."""
    cell = _cell(case)
    t, T, I, fh = _open_loop(_cell("perfect"))
    residual = np.abs(fh[t >= 60.0]).max()         # discretisation, boundary layer
    t, T, I, fh = _open_loop(cell)
    bound, v = _mismatch_bound(cell, t, T, I)
    after = t >= 60.0                               # the observer's start transient
    assert np.abs(fh[after]).max() <= 1.1 * bound + residual + 1e-3
    assert bound + residual < 0.1 * 2.0             # such errors cannot raise an alarm
    late = t >= 1200.0                              # dT/dt small: f_hat ~ v
    assert np.abs(fh[late] - v[late]).max() <= max(0.1 * np.abs(v[late]).max(), 0.01)


@pytest.mark.parametrize("case", MISMATCH)
def test_mismatched_model_closed_loop_no_false_alarm_and_5W_detected(table, case):
    """Closed loop (estimator, LQ charge, 0.1 K / 1 mV noise) on the mismatched plant: no
    alarm and f_hat below the derived bias bound + the noise allowance without a fault;
    a 5 W fault at 10 min is detected within 60 s, and the estimate settles where the
    derivation of _mismatch_bound puts it: 5 W plus the bias, within 5 % of 5 W."""
    cell = _cell(case)

    def run(f):
        plant = RefPlant(soc0=0.6, cell=cell, noise_T=0.1, noise_V=1e-3, seed=21)
        ctrl = ChargeController(table=table, observer={})
        return run_closed_loop(plant, ctrl, 1500 if f == 0.0 else 900,
                               fault=lambda t: f if t >= T_ON else 0.0)

    def bias(r):
        # v of _mismatch_bound on the closed-loop trajectory (commanded current and coolant)
        dTdt = np.gradient(r["T"], r["t"])
        return ((M.hA - cell.hA_W_per_K) * (r["T"] - r["T_inf_cmd"]) + (M.mCp - cell.mCp_J_per_K) * dTdt
                - r["I"] * (M.cell.ocv_table_V[0] - cell.ocv_table_V[0]))

    r = run(0.0)
    after = r["t"] > 60.0
    assert np.all(r["mode"] == 1)
    # noise allowance 0.5 W: the perfect model's criterion (test above, 0.25 f_th)
    assert np.abs(r["f_hat"][after]).max() < 0.25 * 2.0 + np.abs(bias(r)[after]).max()
    r = run(5.0)
    k2 = np.nonzero(r["mode"] == 2)[0]
    assert len(k2) and 0.0 < r["t"][k2[0]] - T_ON <= 60.0
    # after detection the coolant goes to -20 C: an hA error then biases the estimate
    # by (hA_m - hA)(T - T_inf), about 0.9 W at hA + 20 %, as the derivation says
    w = (r["t"] >= T_ON + 200.0) & (r["t"] < T_ON + 300.0)
    expected = 5.0 + bias(r)[w]
    assert abs(r["f_hat"][w].mean() - expected.mean()) <= 0.05 * 5.0
    assert expected.min() > 2.0  # still a detectable fault
