"""Write the true parameters of the foreign test plants into ``<plant>_truth.toml``
sidecars, which the identification tests and the ``foreign-plants`` study compare
``cosim identify`` against. The controller never reads them.

Definitions (what a cell lab would call the parameter, computed here from the plant's
own model, by running the slave class directly - not through the master):

* ``capacity_C``: charge between the OCV limits (SOC 0 at OCV = V_min, 1 at V_max).
* ``R0_ohm``: the resistance seen one controller period after a current step,
  (V(1 s) - V(0)) / dI for a 1C charge step from rest at SOC 0.5, 25 degC, minus the OCV
  change over that second: the instantaneous resistance as a controller sampling at 1 s
  sees it (for the ECMs: R_series + sum R_k (1 - exp(-1 s / tau_k))).
* ``R_series_ohm``: the ECMs' series resistance at 25 degC (information).
* ``mCp_J_per_K``, ``hA_W_per_K``: lumped heat capacity and cooling conductance.
* ``soc``, ``ocv_V``: the OCV curve at 25 degC; ``dOCV_dT_mV_per_K``: the temperature
  coefficient of the rest voltage (zero where the plant's OCV does not depend on T).

The C plant ``lco_pouch`` (``LcoPouchEcm.c``) is not run here: its parameters are the
start values of its ``modelDescription.xml``, its tables those of ``LcoPouchEcm_tables.h``,
and its 1 s resistance the ECM's closed form (T held: the 1 s of Joule heat changes R0
by less than 1e-5 of itself).

Run: ``python models/foreign/truth.py [ecm2rc_variant|nmc811|pybamm_lfp|lfp_hyst|lco_pouch ...]``.
"""
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
T25 = 298.15


def _arr(v, fmt="%.6g"):
    items = [fmt % x for x in v]
    return "[" + ",\n    ".join(", ".join(items[i:i + 10]) for i in range(0, len(items), 10)) + "]"


def _write(path: Path, name: str, d: dict, source: str, extra: str = "") -> Path:
    text = f"""# True parameters of the foreign test plant {name} (written by models/foreign/truth.py).
# For tests and studies only: the controller never reads this file.
# {source}

[truth]
capacity_C = {d['capacity_C']:.8g}
R0_ohm = {d['R0_ohm']:.8g}
R_series_ohm = {d['R_series_ohm']:.8g}
mCp_J_per_K = {d['mCp_J_per_K']:.8g}
hA_W_per_K = {d['hA_W_per_K']:.8g}
V_min_V = {d['V_min_V']}
V_max_V = {d['V_max_V']}
soc = {_arr(d['soc'], '%.4f')}
ocv_V = {_arr(d['ocv_V'], '%.6f')}
dOCV_dT_mV_per_K = {_arr(d['mu_mV'], '%.6f')}
{extra}"""
    path.write_text(text)
    return path


def ecm2rc_variant():
    sys.path.insert(0, str(HERE / "ecm2rc"))
    from ThermalEcm2RC import _table
    from ThermalEcm2RCVariant import ThermalEcm2RCVariant as Cls

    s = Cls(instance_name="truth")
    s.soc_init_pct, s.t_init_degC, s.t_coolant = 50.0, 25.0, 25.0
    s.exit_initialization_mode()
    Q = s.capacity_Ah * 3600.0
    v0 = s._u_term()
    soc0 = s.soc
    s.i_chg = Q / 3600.0  # 1C charge (positive on charge in this FMU)
    s.do_step(0.0, 1.0)
    docv = _table(s.OCV_TABLE, s.soc) - _table(s.OCV_TABLE, soc0)
    r0 = (s._u_term() - v0 - docv) / s.i_chg
    n = len(s.OCV_TABLE) - 1
    soc = [k / n for k in range(n + 1)]
    d = dict(capacity_C=Q, R0_ohm=r0, R_series_ohm=s.R0_ref, mCp_J_per_K=s.m_cp, hA_W_per_K=s.hA,
             V_min_V=2.0, V_max_V=3.6, soc=soc, ocv_V=list(s.OCV_TABLE), mu_mV=[0.0] * len(soc))
    return _write(HERE / "ecm2rc" / "ThermalEcm2RCVariant_truth.toml", "ThermalEcm2RCVariant", d,
                  "The OCV table spans 2.0-3.6 V, so the window capacity is the model's capacity.")


def nmc811():
    sys.path.insert(0, str(HERE / "nmc811"))
    import Nmc811Ecm as mod

    s = mod.Nmc811Ecm(instance_name="truth")
    s.SoC_0, s.T_amb = 0.5, T25
    s.exit_initialization_mode()
    Q = s.Capacity * 3600.0
    v0 = s._v_cell() * 1e-3
    soc0 = s.soc
    s.I_batt = -1e3 * Q / 3600.0  # 1C charge, mA, positive on discharge
    s.do_step(0.0, 1.0)
    docv = s._ocv(s.soc, s.T) - s._ocv(soc0, T25)
    r0 = (s._v_cell() * 1e-3 - v0 - docv) / (Q / 3600.0)
    n = len(mod._OCV_V) - 1
    soc = [k / n for k in range(n + 1)]
    d = dict(capacity_C=Q, R0_ohm=r0, R_series_ohm=s.R0_25, mCp_J_per_K=s.Cth, hA_W_per_K=s.Gth,
             V_min_V=2.5, V_max_V=4.2, soc=soc, ocv_V=list(mod._OCV_V),
             mu_mV=list(mod._DOCV_DT_MV_PER_K))
    return _write(HERE / "nmc811" / "Nmc811Ecm_truth.toml", "Nmc811Ecm", d,
                  "The OCV table spans 2.5-4.2 V at 25 degC, so the window capacity is the model's capacity.")


def pybamm_lfp():
    """From the PyBaMM cell file (make_cell_file.py computed OCV, window capacity and the
    1 s resistance from the same parameter set) and the FMU's thermal parameters."""
    import tomllib

    sys.path.insert(0, str(HERE / "pybamm_lfp"))
    from PybammSPMeLFP import PybammSPMeLFP

    c = tomllib.loads((HERE / "pybamm_lfp" / "PybammSPMeLFP_cell.toml").read_text())
    s = PybammSPMeLFP(instance_name="truth")
    s.InitialSoC = 0.5
    s.exit_initialization_mode()
    v0 = s.Voltage
    s.Current = s.CapacityWindow  # 1C charge, positive on charge in this FMU
    s.do_step(0.0, 1.0)
    ocv = c["tables"]["ocv_V"]
    soc = c["tables"]["soc"]
    import numpy as np
    docv = float(np.interp(0.5 + 1.0 / 3600.0 * s.CapacityWindow / s.CapacityWindow, soc, ocv)
                 - np.interp(0.5, soc, ocv))
    r0 = (s.Voltage - v0 - docv) / s.Current
    d = dict(capacity_C=s.CapacityWindow * 3600.0, R0_ohm=r0, R_series_ohm=float("nan"),
             mCp_J_per_K=s.HeatCapacity, hA_W_per_K=s.HeatTransferCoefficient * s.CoolingArea,
             V_min_V=2.0, V_max_V=3.6, soc=soc, ocv_V=ocv, mu_mV=[0.0] * len(soc))
    d["R_series_ohm"] = 0.0  # an SPMe has no lumped series resistance
    return _write(HERE / "pybamm_lfp" / "PybammSPMeLFP_truth.toml", "PybammSPMeLFP", d,
                  "OCV and window capacity of the Prada2013 electrodes (PyBaMM); the OCP has no "
                  "temperature dependence in Prada2013; R_series_ohm = 0: not a lumped parameter.")


def lfp_hyst():
    """OCV = OCV0, the mean of the two hysteresis branches (what a pseudo-OCV from a slow
    charge and discharge estimates); the capacity between the OCV0 limits; R0 from a 1C
    charge step of a cell at rest on its discharge branch (the plant's start state)."""
    sys.path.insert(0, str(HERE / "lfp_hyst"))
    import LfpHysteresisEcm as mod

    s = mod.LfpHysteresisEcm(instance_name="truth")
    s.initial_soc, s.initial_temp, s.ambient_temp = 50.0, 25.0, 25.0
    s.exit_initialization_mode()
    Q = s.capacity_Ah * 3600.0
    v0 = s._v_t()
    soc0 = s.soc
    s.cell_current = Q / 3600.0  # 1C charge (positive on charge in this FMU)
    s.do_step(0.0, 1.0)
    docv = s._ocv(s.soc, s.T) - s._ocv(soc0, T25)
    r0 = (s._v_t() - v0 - docv) / s.cell_current
    n = len(mod._OCV0_V) - 1
    soc = [k / n for k in range(n + 1)]
    d = dict(capacity_C=Q, R0_ohm=r0, R_series_ohm=s.R0_25, mCp_J_per_K=s.m_cp, hA_W_per_K=s.hA,
             V_min_V=2.0, V_max_V=3.6, soc=soc, ocv_V=list(mod._OCV0_V),
             mu_mV=[mod.mu(x) * 1e3 for x in soc])
    return _write(HERE / "lfp_hyst" / "LfpHysteresisEcm_truth.toml", "LfpHysteresisEcm", d,
                  f"OCV = OCV0, the mean of the hysteresis branches (+-{s.M_hyst * 1e3:g} mV); it spans "
                  "2.0-3.6 V, so the window capacity is the model's capacity\n# (the branches "
                  "reach the limits within 0.1 % of it); R0 includes the hysteresis state's 1 s move.",
                  f"# OCV hysteresis (Plett one-state): M [mV], rate gamma [1]\nhysteresis_mV = "
                  f"{s.M_hyst * 1e3:.8g}\nhysteresis_gamma = {s.gamma_hyst:.8g}\n")


def c_tables(header: Path) -> dict[str, list[float]]:
    """The ``static const double NAME[...] = {...};`` arrays of a C header."""
    import re

    text = header.read_text()
    return {m.group(1): [float(x) for x in m.group(2).replace("\n", " ").split(",") if x.strip()]
            for m in re.finditer(r"static const double (\w+)\[\w+\] = \{(.*?)\};", text, re.DOTALL)}


def lco_pouch():
    """LcoPouchEcm (C, Model Exchange): parameters from its model description, tables
    from its header; R0 = R_series + R_F (1 - exp(-1 s / tau_F)) + R_S (1 - exp(-1 s / tau_S))
    at 25 degC (the 1 s resistance of a two-RC ECM from rest)."""
    import math

    from fmpy import read_model_description

    d = HERE / "lco_pouch"
    md = read_model_description(str(d / "modelDescription.xml"))
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    tab = c_tables(d / "LcoPouchEcm_tables.h")
    ocv, mu = tab["OCV_V"], tab["DOCV_DT_V_PER_K"]
    n = len(ocv) - 1
    r0 = (start["seriesResistance"]
          + start["fastResistance"] * (1.0 - math.exp(-1.0 / start["fastTimeConstant"]))
          + start["slowResistance"] * (1.0 - math.exp(-1.0 / start["slowTimeConstant"])))
    d_ = {"capacity_C": start["nominalCapacity"] * 3.6, "R0_ohm": r0,
          "R_series_ohm": start["seriesResistance"], "mCp_J_per_K": start["heatCapacity"],
          "hA_W_per_K": start["coolingConductance"], "V_min_V": 3.0, "V_max_V": 4.2,
          "soc": [k / n for k in range(n + 1)], "ocv_V": ocv, "mu_mV": [x * 1e3 for x in mu]}
    return _write(d / "LcoPouchEcm_truth.toml", "LcoPouchEcm", d_,
                  "The OCV table spans 3.0-4.2 V at 25 degC (Ai2020 electrodes), so the window capacity is "
                  "the model's capacity;\n# beyond the window the OCV falls by 80 V and rises by 60 V per "
                  "unit of SOC (LcoPouchEcm.c).")


PLANTS = {"ecm2rc_variant": ecm2rc_variant, "nmc811": nmc811, "pybamm_lfp": pybamm_lfp,
          "lfp_hyst": lfp_hyst, "lco_pouch": lco_pouch}

if __name__ == "__main__":
    os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
    for name in sys.argv[1:] or list(PLANTS):
        print(PLANTS[name]())
    sys.stdout.flush()
    os._exit(0)  # PyBaMM/casadi can crash at interpreter exit
