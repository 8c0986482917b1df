"""Write ``LcoPouchEcm_tables.h``, the OCV and entropic tables of the C plant
``LcoPouchEcm.c`` (run once; the header is committed, so building the FMU needs no
PyBaMM).

* OCV(SOC) = U_p(y) - U_n(x) of the Enertech 2.28 Ah LiCoO2|graphite pouch cell, the
  electrode OCPs of Ai, Kraft, Sturm, Jossen and Wu, "Electrochemical Thermal-Mechanical
  Modelling of Stress Inhomogeneity in Lithium-Ion Pouch Cells", J. Electrochem. Soc.
  167 (2020) 013512, as published in PyBaMM's ``Ai2020`` parameter set, at the
  stoichiometries of SOC over the cell's 3.0-4.2 V window
  (``pybamm.lithium_ion.get_min_max_stoichiometries``);
* dOCV/dT(SOC) = dU_p/dT(y) - dU_n/dT(x): the entropic coefficients of the same
  parameter set (Ai2020's fits for both electrodes), at the same stoichiometries.

SOC grid 0, 0.01, ..., 1 (101 points). Run: ``python models/foreign/lco_pouch/make_tables.py``.
"""
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
N = 101


def _eval(p, fn, sto: float) -> float:
    import pybamm

    return float(np.asarray(p.evaluate(fn(pybamm.Scalar(sto)))).ravel()[0])


def tables():
    os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
    import pybamm

    p = pybamm.ParameterValues("Ai2020")
    x0, x100, y100, y0 = pybamm.lithium_ion.get_min_max_stoichiometries(p)
    un, up = p["Negative electrode OCP [V]"], p["Positive electrode OCP [V]"]
    dun = p["Negative electrode OCP entropic change [V.K-1]"]
    dup = p["Positive electrode OCP entropic change [V.K-1]"]
    soc = np.linspace(0.0, 1.0, N)
    ocv, mu = [], []
    for z in soc:
        x, y = x0 + z * (x100 - x0), y0 + z * (y100 - y0)
        ocv.append(_eval(p, up, y) - _eval(p, un, x))
        mu.append(_eval(p, dup, y) - _eval(p, dun, x))
    return (x0, x100, y0, y100), soc, np.array(ocv), np.array(mu)


def _c_array(name: str, values, fmt: str) -> str:
    items = [fmt % v for v in values]
    rows = [", ".join(items[i:i + 8]) for i in range(0, len(items), 8)]
    return f"static const double {name}[TABLE_N] = {{\n    " + ",\n    ".join(rows) + "\n};\n"


def main():
    (x0, x100, y0, y100), _soc, ocv, mu = tables()
    text = (
        "/* OCV and entropic tables of LcoPouchEcm.c, written by make_tables.py (Ai2020\n"
        " * electrode OCPs and entropic coefficients, PyBaMM; see there). SOC grid 0, 0.01, ..., 1.\n"
        f" * Stoichiometries: x0 = {x0:.6f}, x100 = {x100:.6f}, y0 = {y0:.6f}, y100 = {y100:.6f}. */\n"
        "#ifndef LCO_POUCH_ECM_TABLES_H\n#define LCO_POUCH_ECM_TABLES_H\n\n"
        f"#define TABLE_N {N}\n\n"
        "/* open-circuit voltage [V] at 25 degC */\n" + _c_array("OCV_V", ocv, "%.6f") + "\n"
        "/* dOCV/dT [V/K] */\n" + _c_array("DOCV_DT_V_PER_K", mu, "%.6e") + "\n#endif\n")
    out = HERE / "LcoPouchEcm_tables.h"
    out.write_text(text)
    print(out)


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)  # PyBaMM/casadi can crash at interpreter exit
