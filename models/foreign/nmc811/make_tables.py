"""Print the OCV and entropic tables of ``Nmc811Ecm.py`` (run once; the tables are
committed in the slave script, which then needs no PyBaMM).

* OCV(SOC) = U_p(y) - U_n(x) of the LG M50 NMC811|graphite-SiOx cell, electrode OCPs of
  Chen et al., "Development of Experimental Techniques for Parameterization of
  Multi-scale Lithium-ion Battery Models", J. Electrochem. Soc. 167 (2020) 080534, as
  published in PyBaMM's ``Chen2020`` parameter set, at the stoichiometries of SOC over
  the 2.5-4.2 V window (``pybamm.lithium_ion.get_min_max_stoichiometries``).
* dOCV/dT(SOC) = dU_p/dT(y) - dU_n/dT(x): entropic coefficients of the same cell measured
  by O'Regan et al., "Thermal-electrochemical parameters of a high energy lithium-ion
  cylindrical battery", Electrochim. Acta 425 (2022) 140700, as published in PyBaMM's
  ``ORegan2022`` parameter set, at the same stoichiometries.

Run: ``python models/foreign/nmc811/make_tables.py`` (needs pybamm).
"""
import os
import sys

import numpy as np


def main():
    os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
    import pybamm

    p = pybamm.ParameterValues("Chen2020")
    e = pybamm.ParameterValues("ORegan2022")
    x0, x100, y100, y0 = pybamm.lithium_ion.get_min_max_stoichiometries(p)
    soc = np.linspace(0.0, 1.0, 51)
    un, up = p["Negative electrode OCP [V]"], p["Positive electrode OCP [V]"]
    dun, dup = (e["Negative electrode OCP entropic change [V.K-1]"],
                e["Positive electrode OCP entropic change [V.K-1]"])
    ocv, mu = [], []
    for z in soc:
        x = pybamm.Scalar(x0 + z * (x100 - x0))
        y = pybamm.Scalar(y0 + z * (y100 - y0))
        ocv.append(float(p.evaluate(up(y))) - float(p.evaluate(un(x))))
        mu.append(float(e.evaluate(dup(y))) - float(e.evaluate(dun(x))))
    print(f"# x0 = {x0:.6f}, x100 = {x100:.6f}, y0 = {y0:.6f}, y100 = {y100:.6f}")
    print("_OCV_V = [" + ", ".join(f"{v:.5f}" for v in ocv) + "]")
    print("_DOCV_DT_MV_PER_K = [" + ", ".join(f"{v * 1e3:.5f}" for v in mu) + "]")


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)
