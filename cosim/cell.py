"""Cell parameters and tables, and the Python side of the plant equations.

The values live in ``cosim/data/lfp_1p1ah.toml``: the one source of truth, also read
by :mod:`cosim.build` to generate the C plant's start values and tables. Controllers
and estimators are designed from this module (their own model of the cell), never
from the plant FMU's parameters.

Notation (paper, Sec. 2)

=============  ==========================================  ==========
symbol         meaning                                     unit
=============  ==========================================  ==========
SOC            state of charge                             1
V_c            voltage across the RC pair (R1, C1)         V
T              average cell temperature                    K
theta          1/C_bat, inverse charge capacity            1/C
R              series resistance                           Ohm
I              current, > 0 discharge, < 0 charge          A
T_inf          cooling (coolant / ambient) temperature     K
f              abnormal heat of a thermal fault            W
mu(SOC)        entropic coefficient dOCV/dT                V/K
=============  ==========================================  ==========
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

DEFAULT_CELL_FILE = "lfp_1p1ah.toml"


@dataclass(frozen=True)
class AgingCoefficients:
    """Coefficients of the linear aging laws, Eqs. (5)-(6).

    d(theta)/dt = K_theta[0]*theta + K_theta[1]*SOC + K_theta[2]*T + K_theta[3]*I + K_theta[4]*DOD
    d(R)/dt     = K_R[0]*R         + K_R[1]*SOC     + K_R[2]*T     + K_R[3]*I     + K_R[4]*DOD
    (SI units: theta in 1/C, R in Ohm, T in K, I in A, time in s). All zero: no aging.
    """

    K_theta: tuple[float, float, float, float, float] = (0.0,) * 5
    K_R: tuple[float, float, float, float, float] = (0.0,) * 5

    def rates(self, theta: float, R: float, soc: float, T: float, I: float, dod: float):
        """(d theta/dt [1/(C s)], dR/dt [Ohm/s]) of Eqs. (5)-(6)."""
        kt, kr = self.K_theta, self.K_R
        dtheta = kt[0] * theta + kt[1] * soc + kt[2] * T + kt[3] * I + kt[4] * dod  # Eq. (5)
        dR = kr[0] * R + kr[1] * soc + kr[2] * T + kr[3] * I + kr[4] * dod  # Eq. (6)
        return dtheta, dR


@dataclass(frozen=True)
class Cell:
    """Nominal cell parameters (SI units) and OCV / entropic tables."""

    name: str
    capacity_C: float  # Q [C]
    tau_RC_s: float  # R1*C1 [s]
    C1_F: float  # [F]
    R0_ohm: float  # series resistance, beginning of life [Ohm]
    mass_kg: float
    cp_J_per_kgK: float
    h_W_per_m2K: float
    area_m2: float
    T_ambient_K: float
    V_min_V: float
    V_max_V: float
    I_charge_max_A: float
    T_charge_max_K: float
    T_safe_max_K: float
    soc_table: np.ndarray = field(repr=False)
    ocv_table_V: np.ndarray = field(repr=False)
    mu_table_V_per_K: np.ndarray = field(repr=False)
    #: bound on the OCV table's error against the real cell [V] (optional key
    #: [tables].ocv_error_mV, e.g. the RMS residual of an identified pseudo-OCV; 0 for a
    #: plant built from this very table). The state estimator treats it as a slowly
    #: varying bias of the rest voltage (cosim.estimation.ekf).
    ocv_error_V: float = 0.0
    #: OCV hysteresis (optional keys [tables].hysteresis_mV, hysteresis_gamma; 0: none):
    #: the rest voltage is OCV(SOC) + M h, h in [-1, 1] moving towards -sign(I) at the rate
    #: gamma |I| / Q (Plett's one-state model; ``cosim identify`` measures both). M [V].
    hysteresis_V: float = 0.0
    hysteresis_gamma: float = 0.0

    # --- derived quantities -------------------------------------------------------
    @property
    def theta0(self) -> float:
        """Inverse nominal capacity [1/C]."""
        return 1.0 / self.capacity_C

    @property
    def capacity_Ah(self) -> float:
        return self.capacity_C / 3600.0

    @property
    def one_C_A(self) -> float:
        """Current of a 1C rate [A] (capacity in Ah per hour)."""
        return self.capacity_C / 3600.0

    @property
    def R1_ohm(self) -> float:
        return self.tau_RC_s / self.C1_F

    @property
    def hA_W_per_K(self) -> float:
        return self.h_W_per_m2K * self.area_m2

    @property
    def mCp_J_per_K(self) -> float:
        return self.mass_kg * self.cp_J_per_kgK

    @property
    def soc_entropy_positive(self) -> float:
        """Lowest SOC above which mu(SOC) > 0 for good (linear interpolation of the table).

        This is SOC_low of Algorithm 1: discharging above it cools the cell entropically
        (reversible heat -I T mu < 0 for I > 0, mu > 0). The last sign change from - to +
        is taken; a table positive everywhere gives 0.0 (discharging always cools), one
        never positive at the top (no entropic cooling there, or no entropic data: all
        zeros) gives 1.0 (the small-fault branch then does not discharge).
        """
        mu, soc = self.mu_table_V_per_K, self.soc_table
        if mu[-1] <= 0.0:
            return 1.0
        for k in range(len(mu) - 2, -1, -1):
            if mu[k] <= 0.0 < mu[k + 1]:
                return float(soc[k] + (soc[k + 1] - soc[k]) * (-mu[k]) / (mu[k + 1] - mu[k]))
        return 0.0

    # --- tables ---------------------------------------------------------------------
    def ocv(self, soc):
        """Open-circuit voltage [V]; SOC clamped to [0, 1] (table range)."""
        return np.interp(soc, self.soc_table, self.ocv_table_V)

    def mu(self, soc):
        """Entropic coefficient dOCV/dT [V/K]; SOC clamped to [0, 1]."""
        return np.interp(soc, self.soc_table, self.mu_table_V_per_K)

    def docv_dsoc(self, soc: float) -> float:
        """Slope of the OCV table [V] at SOC (slope of the segment containing SOC)."""
        s = min(max(soc, 0.0), 1.0)
        k = min(int(s / (self.soc_table[1] - self.soc_table[0])), len(self.soc_table) - 2)
        return float((self.ocv_table_V[k + 1] - self.ocv_table_V[k])
                     / (self.soc_table[k + 1] - self.soc_table[k]))

    # --- plant equations (Python reference of the C model) ----------------------------
    def terminal_voltage(self, soc, v_c, I, R):
        """Eq. (3): V_t = OCV(SOC) - V_c - I R [V]."""
        return self.ocv(soc) - v_c - I * R

    def heat_terms(self, soc, v_c, T, I, R, f=0.0):
        """Heat terms [W] of Eq. (7): (irreversible, reversible/entropic, fault).

        Q_irr = I (OCV - V_t) = I V_c + I^2 R; Q_rev = -I T mu(SOC); Q_fault = f.
        """
        return I * v_c + I * I * R, -I * T * self.mu(soc), f

    def derivatives(self, x, I, T_inf, f=0.0, dod=0.0,
                    aging: AgingCoefficients | None = None):
        """Right-hand side of Eqs. (1), (2), (7), (5), (6) for x = [SOC, V_c, T, theta, R]."""
        soc, v_c, T, theta, R = x
        q_irr, q_rev, q_f = self.heat_terms(soc, v_c, T, I, R, f)
        dsoc = -theta * I  # Eq. (1)
        dv_c = -v_c / self.tau_RC_s + I / self.C1_F  # Eq. (2)
        dT = (-self.hA_W_per_K * (T - T_inf) + q_irr + q_rev + q_f) / self.mCp_J_per_K  # Eq. (7)
        if aging is None:
            dtheta = dR = 0.0
        else:
            dtheta, dR = aging.rates(theta, R, soc, T, I, dod)
        return np.array([dsoc, dv_c, dT, dtheta, dR])

    def initial_state(self, soc: float, T: float | None = None) -> np.ndarray:
        """[SOC, V_c = 0, T, theta0, R0] of a rested, new cell."""
        return np.array([soc, 0.0, self.T_ambient_K if T is None else T, self.theta0, self.R0_ohm])


def cell_file_path(name: str = DEFAULT_CELL_FILE) -> Path:
    """Path of a cell file shipped in ``cosim/data``."""
    return Path(str(resources.files("cosim") / "data" / name))


def load_raw(path: str | Path | None = None) -> dict:
    """The cell TOML as a dict (used by the FMU build to generate C sources)."""
    p = Path(path) if path is not None else cell_file_path()
    try:
        import tomllib
    except ImportError:  # Python 3.10: the controller FMU's worker (cosim.tomlsubset)
        from cosim.tomlsubset import loads

        return loads(p.read_text(encoding="utf-8"), source=str(p))
    with open(p, "rb") as fh:
        return tomllib.load(fh)


def load_cell(path: str | Path | None = None) -> Cell:
    """Load and check a cell file; errors name the file and the key."""
    p = Path(path) if path is not None else cell_file_path()
    raw = load_raw(p)

    def get(section: str, key: str, positive: bool = True) -> float:
        try:
            value = float(raw[section][key])
        except KeyError:
            raise ValueError(f"{p}: missing key [{section}].{key}") from None
        if not math.isfinite(value) or (positive and value <= 0.0):
            raise ValueError(f"{p}: [{section}].{key} = {value!r} must be a positive finite number")
        return value

    tables = raw.get("tables", {})
    soc = np.asarray(tables.get("soc", []), dtype=float)
    ocv = np.asarray(tables.get("ocv_V", []), dtype=float)
    mu = np.asarray(tables.get("dOCV_dT_mV_per_K", []), dtype=float) * 1e-3
    if not (len(soc) == len(ocv) == len(mu) >= 2):
        raise ValueError(f"{p}: [tables] soc, ocv_V and dOCV_dT_mV_per_K must have the same length >= 2")
    if soc[0] != 0.0 or soc[-1] != 1.0 or np.any(np.diff(soc) <= 0):
        raise ValueError(f"{p}: [tables].soc must increase strictly from 0 to 1")
    if not np.allclose(np.diff(soc), soc[1] - soc[0]):
        raise ValueError(f"{p}: [tables].soc must be evenly spaced (the C table lookup relies on it)")
    if not np.all(np.isfinite(ocv)) or np.any(np.diff(ocv) <= 0.0):
        raise ValueError(f"{p}: [tables].ocv_V must be finite and increase strictly with SOC "
                         "(the estimator inverts it)")
    if not np.all(np.isfinite(mu)):
        raise ValueError(f"{p}: [tables].dOCV_dT_mV_per_K must be finite")
    def optional_nonnegative(key: str) -> float:
        """[tables].key (0 when absent), a finite number >= 0."""
        v = tables.get(key, 0.0)
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{p}: [tables].{key} = {v!r} must be a number") from None
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"{p}: [tables].{key} = {v!r} must be >= 0")
        return v

    ocv_err = optional_nonnegative("ocv_error_mV")
    hyst = {key: optional_nonnegative(key) for key in ("hysteresis_mV", "hysteresis_gamma")}
    if hyst["hysteresis_mV"] > 0.0 and not hyst["hysteresis_gamma"] > 0.0:
        raise ValueError(f"{p}: [tables].hysteresis_mV = {hyst['hysteresis_mV']!r} needs a rate "
                         f"[tables].hysteresis_gamma > 0")
    cell = Cell(
        name=str(raw.get("cell", {}).get("name", p.stem)),
        capacity_C=get("electrical", "capacity_C"),
        tau_RC_s=get("electrical", "tau_RC_s"),
        C1_F=get("electrical", "C1_F"),
        R0_ohm=get("electrical", "R0_ohm"),
        mass_kg=get("thermal", "mass_kg"),
        cp_J_per_kgK=get("thermal", "cp_J_per_kgK"),
        h_W_per_m2K=get("thermal", "h_W_per_m2K"),
        area_m2=get("thermal", "area_m2"),
        T_ambient_K=get("thermal", "T_ambient_K"),
        V_min_V=get("limits", "V_min_V"),
        V_max_V=get("limits", "V_max_V"),
        I_charge_max_A=get("limits", "I_charge_max_A"),
        T_charge_max_K=get("limits", "T_charge_max_K"),
        T_safe_max_K=get("limits", "T_safe_max_K"),
        soc_table=soc, ocv_table_V=ocv, mu_table_V_per_K=mu, ocv_error_V=1e-3 * ocv_err,
        hysteresis_V=1e-3 * hyst["hysteresis_mV"], hysteresis_gamma=hyst["hysteresis_gamma"],
    )
    if not cell.V_min_V < cell.V_max_V:
        raise ValueError(f"{p}: [limits] V_min_V = {cell.V_min_V} must be below V_max_V = {cell.V_max_V}")
    if not cell.T_charge_max_K <= cell.T_safe_max_K:
        raise ValueError(f"{p}: [limits] T_charge_max_K = {cell.T_charge_max_K} must not exceed "
                         f"T_safe_max_K = {cell.T_safe_max_K}")
    return cell


NOMINAL = load_cell()
"""The default cell of all studies."""
