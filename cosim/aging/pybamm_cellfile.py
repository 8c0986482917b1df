"""The controller's cell file for the PyBaMM aging truth (OKane2022 LG M50 cell).

A charger is designed from its own model of the cell (:mod:`cosim.cell`), never from the
plant's parameters. This module derives that model once, from the PyBaMM cell of
:mod:`cosim.aging.pybamm_truth` as a cell lab would characterise it, and writes
``cosim/data/okane2022_lgm50_5ah.toml`` (committed; the chargers of the
``aging-pybamm`` study read only that file; ``tests/test_aging_pybamm.py`` checks it
against the running cell).

Why not ``cosim/data/nmc811_lgm50_5ah.toml``: that file was written by hand from Chen
et al. (2020) windows; against OKane2022's own OCV (its window at 2.5 / 4.2 V, x =
0.0302 -> 0.9071, y = 0.8514 -> 0.2662) it is off by up to 56 mV (SOC 0.05-0.55), its
charge-current rating (0.7C, the data sheet's) would clamp every fast-charge protocol
to 0.7C, and its thermal data are not OKane2022's.

What is taken how
* OCV(SOC): U_p(y) - U_n(x) of the parameter set's electrode OCP functions at the
  stoichiometries of SOC on the fresh cell's window (what a pseudo-OCV test converges
  to), on a 0.0025 SOC grid (a 0.01 grid misses the curve between its nodes by up to
  5.5 mV). The set's graphite OCP (a cubic interpolant of measured data) wiggles: its
  OCV falls by up to 1 mV in places (SOC 0.70, 0.89, 0.90); the estimator needs a
  strictly increasing table, so the table is the least-squares monotone fit (pool
  adjacent violators) with 0.01 mV steps where it is flat.
* ocv_error_mV (the estimator's bound on its model's rest-voltage error; the rule of
  ``cosim identify``): the one-RC model's RMS residual on the 1C pulse (the SPM's
  particle-diffusion polarisation that one RC pair does not describe reads as an OCV
  bias) and the table's own error (the monotone fit's largest deviation), in quadrature.
  Without it (0.57 mV, the table alone) the estimator reads that polarisation as SOC and
  capacity errors: measured, its capacity estimate ran to its clamp (2x) within two
  study cycles.
  dOCV/dT: the set's entropic coefficients (zero in OKane2022).
* capacity: the window's charge, Q_n (x_100 - x_0).
* R0: (V(1 s) - V(0)) / I for a 1C charge step from rest at SOC 0.5, 25 degC (the
  controller's period is 1 s).
* RC pair: least-squares fit of V = OCV(SOC) - I R0 - V_c, V_c' = -V_c/tau + I/C1, on a
  1C charge pulse of 900 s and 1800 s of rest at SOC 0.3 (tau on a log grid, R1 linear).
* thermal: m c_p and h A by linear regression of dT/dt = (Q - hA (T - T_amb)) / (m c_p)
  on a charge-neutral +-1C square wave (60 s period, 3 h): Q is the cell's heat output.
  The cell file splits m c_p as the data sheet's mass (69 g) times c_p, and h A as the
  parameter set's cooling area times h.
* limits: V 2.5 / 4.2 V (the set's cut-offs); charging current 3C: the data sheet allows
  0.7C, but this file serves a fast-charge aging study whose fastest protocol is 2C
  (the plating that results is what the truth measures); 45 degC charge limit, 50 degC
  safety limit (LG M50 data sheet: charge 0-45 degC).

Run: ``python -m cosim.aging.pybamm_cellfile [OUT.toml]`` (needs pybamm).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .pybamm_truth import PybammAgingCell, compiled

#: where the committed cell file lives (package data)
CELL_FILE = Path(__file__).resolve().parents[1] / "data" / "okane2022_lgm50_5ah.toml"
DATASHEET_MASS_KG = 0.069
CHARGE_C_RATE_MAX = 3.0
T_CHARGE_MAX_K = 318.15
T_SAFE_MAX_K = 323.15
T_REF_K = 298.15


def ocv_table(soc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(OCV [V], dOCV/dT [V/K]) of the fresh cell at ``soc`` from the electrode OCPs."""
    import pybamm

    c = compiled()
    p = c.published
    un, up = p["Negative electrode OCP [V]"], p["Positive electrode OCP [V]"]
    dun = p["Negative electrode OCP entropic change [V.K-1]"]
    dup = p["Positive electrode OCP entropic change [V.K-1]"]

    def ev(f, sto):
        if not callable(f):
            return float(f)
        try:
            e = f(pybamm.Scalar(sto))
        except TypeError:  # entropic functions of (sto, c_max)
            e = f(pybamm.Scalar(sto), pybamm.Scalar(1.0))
        return float(np.asarray(p.evaluate(e)).ravel()[0])

    ocv, mu = [], []
    for z in soc:
        x = c.x0 + z * (c.x100 - c.x0)
        y = c.y0 + z * (c.y100 - c.y0)
        ocv.append(ev(up, y) - ev(un, x))
        mu.append(ev(dup, y) - ev(dun, x))
    return np.asarray(ocv), np.asarray(mu)


def monotone_fit(v: np.ndarray, step: float = 1e-5) -> np.ndarray:
    """Least-squares non-decreasing fit of ``v`` (pool adjacent violators), then made
    strictly increasing by ``step`` [V] where it is flat."""
    blocks: list[list[float]] = []  # [mean, weight]
    for x in v:
        blocks.append([float(x), 1.0])
        while len(blocks) > 1 and blocks[-2][0] >= blocks[-1][0]:
            (m2, w2), (m1, w1) = blocks.pop(), blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2])
    out = np.concatenate([np.full(int(w), m) for m, w in blocks])
    for k in range(1, len(out)):
        out[k] = max(out[k], out[k - 1] + step)
    return out


def measure_R0(soc: float = 0.5) -> float:
    """Instantaneous resistance [Ohm]: 1 s after a 1C charge step from rest."""
    cell = PybammAgingCell(soc, T_REF_K)
    v0 = cell.V_t
    I = -cell.c.Q_window_Ah  # 1C charge
    cell.step(I, T_REF_K, 1.0)
    return -(cell.V_t - v0) / I  # Eq. (3): V_t = OCV - V_c - I R0, I < 0 charging


def fit_rc(R0: float, ocv_of_soc, soc0: float = 0.3) -> tuple[float, float, float]:
    """(tau_RC [s], C1 [F], RMS residual [V]) of one RC pair on a 1C charge pulse + rest."""
    cell = PybammAgingCell(soc0, T_REF_K)
    I1 = -cell.c.Q_window_Ah
    _, Y1 = cell.hold(I1, T_REF_K, 900)
    _, Y2 = cell.hold(0.0, T_REF_K, 1800)
    I = np.r_[np.full(900, I1), np.zeros(1800)]
    V = np.r_[Y1[:, 0], Y2[:, 0]]
    soc = np.array([cell.soc_of(y) for y in np.vstack([Y1, Y2])])
    # Eq. (3): V_t = OCV - V_c - I R0, so V_c = OCV - I R0 - V_t
    target = ocv_of_soc(soc) - I * R0 - V
    best = None
    for tau in np.geomspace(20.0, 5000.0, 200):
        a = np.exp(-1.0 / tau)
        unit = np.empty_like(I)  # V_c for R1 = 1 Ohm (exact discretisation, 1 s steps)
        v = 0.0
        for k, i in enumerate(I):
            v = a * v + (1.0 - a) * i
            unit[k] = v
        R1 = float(unit @ target / (unit @ unit))
        res = float(np.sqrt(np.mean((target - R1 * unit) ** 2)))
        if R1 > 0 and (best is None or res < best[2]):
            best = (float(tau), R1, res)
    tau, R1, res = best
    return tau, tau / R1, res


def fit_thermal(soc0: float = 0.5) -> tuple[float, float]:
    """(m c_p [J/K], h A [W/K]) from a charge-neutral +-1C square wave."""
    from .pybamm_truth import OUTPUTS

    cell = PybammAgingCell(soc0, T_REF_K)
    I1 = cell.c.Q_window_Ah
    rows = []
    for _ in range(180):
        rows.append(cell.hold(-I1, T_REF_K, 30, full=True)[1])
        rows.append(cell.hold(I1, T_REF_K, 30, full=True)[1])
    Y = np.vstack(rows)
    T, Q = Y[:, OUTPUTS.index("T")], Y[:, OUTPUTS.index("heat_W")]
    dT = np.diff(T)  # 1 s steps
    Tm, Qm = 0.5 * (T[1:] + T[:-1]), 0.5 * (Q[1:] + Q[:-1])
    A = np.c_[Qm, -(Tm - T_REF_K)]
    a, b = np.linalg.lstsq(A, dT, rcond=None)[0]
    return 1.0 / a, b / a


def _arr(v, fmt):
    items = [fmt % x for x in v]
    return "[" + ",\n    ".join(", ".join(items[i:i + 10]) for i in range(0, len(items), 10)) + "]"


def derive(out: Path = CELL_FILE) -> Path:
    """Characterise the PyBaMM cell and write the cell file ``out``."""
    c = compiled()
    soc = np.round(np.linspace(0.0, 1.0, 401), 10)
    ocv_exact, mu = ocv_table(soc)
    ocv = monotone_fit(ocv_exact)
    table_error_mV = float(np.max(np.abs(ocv - ocv_exact))) * 1e3
    R0 = measure_R0()
    tau, C1, rc_res = fit_rc(R0, lambda s: np.interp(s, soc, ocv))
    ocv_error_mV = float(np.hypot(rc_res * 1e3, table_error_mV))
    mcp, hA = fit_thermal()
    area = float(c.published["Cell cooling surface area [m2]"])
    cap_C = c.Q_window_Ah * 3600.0
    text = f"""# The controller's model of the PyBaMM aging truth's cell (OKane2022 LG M50, SPM with
# SEI and plating), written by `python -m cosim.aging.pybamm_cellfile` (see that module for
# how each number is measured). Format of lfp_1p1ah.toml; SI units, unit in each key.

[cell]
name = "LG M50 NMC811|graphite-SiOx 5 Ah (PyBaMM OKane2022), characterised from the PyBaMM cell"

[electrical]
# capacity of the fresh window (OCV 2.5 .. 4.2 V) [C] = {c.Q_window_Ah:.5f} Ah
capacity_C = {cap_C:.6g}
# one RC pair fitted on a 1C charge pulse (900 s) and rest (1800 s) at SOC 0.3, 25 degC
# (RMS residual {rc_res * 1e3:.2f} mV) [s], [F]
tau_RC_s = {tau:.5g}
C1_F = {C1:.5g}
# 1 s after a 1C charge step from rest at SOC 0.5, 25 degC [Ohm]
R0_ohm = {R0:.6g}

[thermal]
# m c_p = {mcp:.4g} J/K and h A = {hA:.5g} W/K regressed on a +-1C square wave;
# mass: LG INR21700-M50 data sheet; area: the parameter set's cooling surface
mass_kg = {DATASHEET_MASS_KG}
cp_J_per_kgK = {mcp / DATASHEET_MASS_KG:.5g}
h_W_per_m2K = {hA / area:.5g}
area_m2 = {area}
T_ambient_K = {T_REF_K}

[limits]
V_min_V = {c.V_min}
V_max_V = {c.V_max}
# 3C: a fast-charge study's rating (the data sheet's is 0.7C; see the module docstring)
I_charge_max_A = {CHARGE_C_RATE_MAX * c.Q_window_Ah:.5g}
T_charge_max_K = {T_CHARGE_MAX_K}
T_safe_max_K = {T_SAFE_MAX_K}

[tables]
# OCV = U_p(y) - U_n(x) of the OKane2022 electrodes at the window's stoichiometries
# (x0 = {c.x0:.6f}, x100 = {c.x100:.6f}, y0 = {c.y0:.6f}, y100 = {c.y100:.6f});
# (monotone fit, largest deviation {table_error_mV:.3f} mV); dOCV/dT: the set's entropic
# coefficients.
# ocv_error_mV: the one-RC model's residual on the 1C pulse ({rc_res * 1e3:.3f} mV RMS) and the
# table's error ({table_error_mV:.3f} mV), in quadrature (as cosim identify writes it)
ocv_error_mV = {ocv_error_mV:.4f}
soc = {_arr(soc, '%.4f')}
ocv_V = {_arr(ocv, '%.6f')}
dOCV_dT_mV_per_K = {_arr(mu * 1e3, '%.5f')}
"""
    out = Path(out)
    out.write_text(text)
    from ..cell import load_cell

    load_cell(out)
    return out


if __name__ == "__main__":
    print(derive(Path(sys.argv[1]) if len(sys.argv) > 1 else CELL_FILE))
