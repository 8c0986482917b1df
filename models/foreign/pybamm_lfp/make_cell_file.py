"""Write ``PybammSPMeLFP_cell.toml``: the controller's model of the PyBaMM cell.

A controller is designed from its own model of the cell (``cosim.cell``), never from the
plant. For a plant of another cell, that model is data the user provides - what a
pseudo-OCV test and a current-step test on the cell (or on its FMU) would give. For the
PyBaMM plant it is computed here from the same parameter set, once; the TOML is committed
and ``tests/test_exchange_pybamm.py`` checks it against the running FMU.

* OCV(SOC): U_p(y(SOC)) - U_n(x(SOC)) at the stoichiometries PyBaMM uses for
  ``initial_soc`` (OCV window 2.0 V .. 3.6 V), on a 0.01 SOC grid (the curve is steep
  and curved near both ends, a 0.05 grid would misplace the top by several % SOC).
* capacity: of that stoichiometry window.
* R0: the instantaneous resistance, (V(1 s) - V(0)) / I for a 1C charge step from rest
  at SOC 0.5, 25 degC.
* RC pair (tau_RC, C1), thermal data, limits: as the nominal cell (the FMU uses the same
  thermal data); entropic coefficients: the nominal cell's measured LFP|graphite table
  (Prada2013 has none, so the plant has no reversible heat: a <= 0.02 W mismatch).

Run: ``python models/foreign/pybamm_lfp/make_cell_file.py`` (needs pybamm).
"""
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[2]))


def main(out: Path = HERE / "PybammSPMeLFP_cell.toml") -> Path:
    os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
    import pybamm
    from PybammSPMeLFP import PybammSPMeLFP
    from cosim.cell import NOMINAL

    s = PybammSPMeLFP(instance_name="cellfile")
    s.InitialSoC = 0.5
    s.exit_initialization_mode()
    p = s._sim.parameter_values
    x0, x100, y100, y0 = pybamm.lithium_ion.get_min_max_stoichiometries(p)
    soc = np.round(np.linspace(0.0, 1.0, 101), 10)
    un, up = p["Negative electrode OCP [V]"], p["Positive electrode OCP [V]"]
    ocv = []
    for z in soc:
        x = x0 + z * (x100 - x0)
        y = y0 + z * (y100 - y0)
        ocv.append(float(p.evaluate(up(pybamm.Scalar(y)))) - float(p.evaluate(un(pybamm.Scalar(x)))))
    # instantaneous resistance from a 1C charge step at SOC 0.5
    v0 = s.Voltage
    s.Current = s.CapacityWindow  # 1C, positive = charging in this FMU
    s.do_step(0.0, 1.0)
    r0 = (s.Voltage - v0) / s.Current
    mu = np.interp(soc, NOMINAL.soc_table, NOMINAL.mu_table_V_per_K * 1e3)
    c = NOMINAL

    def arr(v, fmt):
        items = [fmt % x for x in v]
        return "[" + ",\n    ".join(", ".join(items[i:i + 10]) for i in range(0, len(items), 10)) + "]"

    text = f"""# The controller's model of the PyBaMM plant's cell (written by make_cell_file.py).
# Same format as cosim/data/lfp_1p1ah.toml; load with cosim.cell.load_cell(path).
# SI units inside; the unit is in each key's name.

[cell]
name = "PyBaMM Prada2013 LFP|graphite, electrode area scaled to {s.NominalCapacity} Ah"

[electrical]
# capacity of the stoichiometry window of initial_soc (OCV 2.0 .. 3.6 V) [C]
capacity_C = {s.CapacityWindow * 3600.0:.6g}
# RC pair: as the nominal cell [s], [F]
tau_RC_s = {c.tau_RC_s}
C1_F = {c.C1_F}
# instantaneous resistance, 1C charge step from rest at SOC 0.5, 25 degC [Ohm]
R0_ohm = {r0:.6g}

[thermal]
mass_kg = {c.mass_kg}
cp_J_per_kgK = {c.cp_J_per_kgK}
h_W_per_m2K = {c.h_W_per_m2K}
area_m2 = {c.area_m2}
T_ambient_K = {c.T_ambient_K}

[limits]
V_min_V = {c.V_min_V}
V_max_V = {c.V_max_V}
I_charge_max_A = {c.I_charge_max_A}
T_charge_max_K = {c.T_charge_max_K}
T_safe_max_K = {c.T_safe_max_K}

[tables]
# OCV = U_p(y) - U_n(x) of Prada2013 at the stoichiometries of SOC (x0 = {x0:.6f},
# x100 = {x100:.6f}, y0 = {y0:.6f}, y100 = {y100:.6f}); entropic coefficients: the nominal
# cell's table (Prada2013 has none).
soc = {arr(soc, '%.2f')}
ocv_V = {arr(ocv, '%.5f')}
dOCV_dT_mV_per_K = {arr(mu, '%.5f')}
"""
    out.write_text(text)
    return out


if __name__ == "__main__":
    print(main())
    sys.stdout.flush()
    os._exit(0)  # PyBaMM/casadi can crash at interpreter exit
