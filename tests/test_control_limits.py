"""Charger limits (not in the paper): temperature derating, V_max bound, V_min bound."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from cosim.cell import NOMINAL
from cosim.control import DEFAULT_MODEL, ChargeController, CurrentLimiter, GainTable, LQDesign

sys.path.insert(0, str(Path(__file__).parent))
from test_control_refplant import RefPlant, run_closed_loop  # noqa: E402

M = DEFAULT_MODEL


def test_hot_coolant_temperature_limit_binds_and_holds():
    """Coolant at 44 C: the LQ charge would heat the cell above T_max = 45 C; the derating
    keeps T <= T_max and the charge still completes (slower)."""
    T_hot = 317.15
    plant = RefPlant(soc0=0.6, T0=T_hot)
    ctrl = ChargeController(table=GainTable(LQDesign(M)))
    r = run_closed_loop(plant, ctrl, 4000, T_inf=T_hot)
    assert r["T"].max() <= NOMINAL.T_charge_max_K + 0.01
    assert r["T"].max() > NOMINAL.T_charge_max_K - 0.5  # the limit was reached: it binds
    assert r["SOC"][-1] > 0.975
    derated = np.abs(r["I_cmd"][r["SOC"] < 0.9]).min()
    assert derated < 0.9 * ctrl.mode1.table.design.w.design_current


def test_voltage_bounds_hold_one_step_ahead():
    """From random states, the bounded current keeps V_t(t + dt) within [V_min, V_max]
    on the exact one-step model (Eqs. (1)-(3))."""
    lim = CurrentLimiter(M)
    rng = np.random.default_rng(3)
    a, b = M.rc_factors(1.0)
    for _ in range(500):
        soc = rng.uniform(0.0, 1.0)
        v_c = rng.uniform(-0.1, 0.1)
        I_meas = rng.uniform(-4.0, 4.0)
        V_t = M.ocv(soc) - v_c - I_meas * M.R0
        lo = lim.charge_bound(I_meas, V_t, 298.15, soc, v_c, M.theta0, M.R0)
        hi = lim.discharge_bound(I_meas, V_t, soc, v_c, M.theta0, M.R0)
        for I in (lo, hi):
            soc1 = soc - M.theta0 * I
            V1 = M.ocv(soc1) - (a * v_c + b * I) - I * M.R0
            if I == lo and lo < 0.0 and lo > -lim.I_charge_max:  # the voltage bound is active
                assert V1 <= NOMINAL.V_max_V + 2e-4
            if I == hi and 0.0 < hi < lim.I_discharge_max:
                assert V1 >= NOMINAL.V_min_V - 2e-4
