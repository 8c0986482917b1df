"""Closed loop on the plant FMU through the master: LQ (Mode 1) and CCCV charges.

The controllers see only what a charger measures (I, V_t, T); the plant's SOC output is
used by the tests to check the claims, never by the controllers.
"""
from __future__ import annotations

import numpy as np
import pytest

from cosim.cell import NOMINAL
from cosim.control import (DEFAULT_MODEL, ChargeController, DecisionMaker, LQCharger)
from cosim.control.stack import SEPARATE_BLOCKS_WIRING
from cosim.estimation import SlidingModeFaultObserver, StateEstimator
from cosim.fmu import FmuBlock
from cosim.master import System

M = DEFAULT_MODEL
SOC0, SOC_R = 0.6, 0.98


@pytest.fixture(scope="module")
def table(lq_table):
    return lq_table  # tests/conftest.py: built once per session


def _plant(path, soc0=SOC0):
    return FmuBlock("plant", path, inputs=["I", "T_inf", "f", "DOD"],
                    outputs=["V_t", "T", "SOC"], start={"SOC": soc0})


def _stack_system(path, ctrl):
    s = System(1.0)
    s.add(_plant(path))
    s.add(ctrl)
    n = ctrl.name
    s.connect("plant.V_t", f"{n}.V_t")
    s.connect("plant.T", f"{n}.T")
    s.connect(f"{n}.I_cmd", f"{n}.I")  # measured current = previous command (cut self-loop)
    s.connect(f"{n}.I_cmd", "plant.I")
    s.connect(f"{n}.T_inf_cmd", "plant.T_inf")
    return s


def _crossing(t, soc, level):
    k = int(np.nonzero(soc >= level)[0][0])
    return t[k - 1] + (level - soc[k - 1]) / (soc[k] - soc[k - 1]) * (t[k] - t[k - 1])


def _check_limits(r, n):
    assert r["plant.V_t"].max() <= NOMINAL.V_max_V + 5e-3
    assert np.abs(r[f"{n}.I_cmd"]).max() <= NOMINAL.I_charge_max_A + 1e-12
    assert r["plant.T"].max() <= NOMINAL.T_charge_max_K
    assert np.all(r[f"{n}.I_cmd"] <= 0.0)  # a charge never discharges


@pytest.fixture(scope="module")
def lq_run(battery_fmu, table):
    ctrl = ChargeController("charger", table=table, soc_r=SOC_R)
    return _stack_system(battery_fmu, ctrl).run(2000.0)


@pytest.fixture(scope="module")
def cccv_runs(battery_fmu):
    out = {}
    for c in (0.5, 1.0, 2.0):
        ctrl = ChargeController("charger", mode1="cccv", c_rate=c, soc_r=SOC_R)
        out[c] = _stack_system(battery_fmu, ctrl).run(4000.0)
    return out


def test_lq_charge_reaches_target_within_limits(lq_run):
    r = lq_run
    assert r.final("plant.SOC") == pytest.approx(SOC_R, rel=5e-3)
    assert r.final("charger.I_cmd") == 0.0  # stopped at SOC_r
    _check_limits(r, "charger")
    # the V_max bound was active near the top (CV-like taper): V_t sat at the limit
    assert r["plant.V_t"].max() > NOMINAL.V_max_V - 5e-3


@pytest.mark.parametrize("c_rate", [0.5, 1.0, 2.0])
def test_cccv_reaches_the_same_end_point(cccv_runs, c_rate):
    r = cccv_runs[c_rate]
    assert r.final("plant.SOC") == pytest.approx(SOC_R, rel=5e-3)
    assert r.final("charger.I_cmd") == 0.0
    _check_limits(r, "charger")
    cc = r["charger.I_cmd"][5:50]
    assert np.all(cc == pytest.approx(-c_rate * M.one_C))  # constant-current phase


def test_charge_time_ordering_2c_lq_1c(lq_run, cccv_runs):
    """Sec. 4.2 / Fig. 7a: the LQ charge 0.65 -> 0.9 lies between the 2C and 1C CC times."""
    def dt(r):
        t, soc = r.time, r["plant.SOC"]
        return _crossing(t, soc, 0.9) - _crossing(t, soc, 0.65)

    t2, t1, tlq = dt(cccv_runs[2.0]), dt(cccv_runs[1.0]), dt(lq_run)
    assert t2 < tlq < t1
    # CC times follow from the charge: 0.25 Q / I
    assert t1 == pytest.approx(0.25 * NOMINAL.capacity_C / M.one_C, rel=0.02)
    assert t2 == pytest.approx(0.25 * NOMINAL.capacity_C / (2 * M.one_C), rel=0.02)


def test_separate_blocks_compose_like_the_stack(battery_fmu, table, lq_run):
    """Estimator, observer, decision maker and LQ as separate blocks wired by the master
    give the same charge as the stack (same SOC trajectory within 1e-3)."""
    s = System(1.0)
    s.add(_plant(battery_fmu))
    s.add(StateEstimator("est"))
    s.add(SlidingModeFaultObserver("obs"))
    s.add(DecisionMaker("dec"))
    s.add(LQCharger("lq", table=table, soc_r=SOC_R))
    for a, b in SEPARATE_BLOCKS_WIRING:
        s.connect(a, b)
    assert "cut (one-tick delay, not a direct input): lq.I_cmd -> est.I" in s.schedule()
    r = s.run(2000.0)
    assert np.abs(r["plant.SOC"] - lq_run["plant.SOC"]).max() < 1e-3
    assert np.all(r["dec.mode"] == 1.0)
    assert np.abs(r["obs.f_hat"][60:]).max() < 0.5
