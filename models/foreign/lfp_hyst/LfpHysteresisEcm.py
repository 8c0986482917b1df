"""A fourth foreign plant: an LFP cell with open-circuit-voltage HYSTERESIS, as a vendor
would export it (pythonfmu slave). None of the other plants has it, and real LFP cells do:
the rest voltage after a charge lies 10-40 mV above the one after a discharge on the
plateau (Dreyer et al., "The thermodynamic origin of hysteresis in insertion batteries",
Nature Materials 9 (2010) 448: the many-particle system of a two-phase electrode takes a
charge and a discharge branch that do not meet at low currents or after rest).

Its own conventions (``LfpHysteresisEcm.toml`` maps them): current ``cell_current`` in A,
POSITIVE ON CHARGE; temperatures in degC; SOC in percent; the initial hysteresis state
``initial_hyst`` is a parameter the port map does not expose (start value -1: the cell was
last discharged, the usual state of a cell before it is charged).

Model (canonical sign inside: I = -cell_current > 0 discharge, SI, T in K)::

    d soc/dt   = -I / Q                                         (Q = 3600 capacity_Ah)
    d v_k/dt   = -v_k / tau_k + I / C_k                         (k = 1, 2; C_k = tau_k / R_k)
    d h/dt     = -|eta gamma I / Q| (h + sgn(I))                (one-state dynamic hysteresis)
    R0(T)      = R0_25 exp(B (1/T - 1/298.15))
    OCV(soc,T) = OCV0(soc) + (T - 298.15) dOCV/dT(soc)
    V_t        = OCV(soc, T) + M h - v_1 - v_2 - I R0(T)        (direct feedthrough from I)
    m_cp dT/dt = I (v_1 + v_2) + I^2 R0(T) - I M h - I T dOCV/dT(soc) + q_fault - hA (T - T_amb)

The hysteresis is Plett's one-state model (G. L. Plett, "Battery Management Systems,
Vol. I: Battery Modeling", Artech House 2015, Sec. 2.7 "Hysteresis voltages"; first in
G. L. Plett, J. Power Sources 134 (2004) 262, "Extended Kalman filtering for battery
management systems of LiPB-based HEV battery packs, Part 2"): h in [-1, 1] moves towards
-sgn(I) at a rate proportional to the charge passed, h = -1 on the discharge branch,
+1 on the charge branch, and stays where it is at rest; its voltage M h. Its heat
-I M h >= 0 is the area of the hysteresis loop (2 M Q per full cycle, dissipated).
Parameters: M = 15 mV (a 30 mV gap between the branches on the plateau; Dreyer 2010 and
Roscher & Sauer, J. Power Sources 196 (2011) 331, report 20-40 mV for LFP), gamma = 120
(h settles after ~1/gamma = 0.8 % of the capacity has passed; inside the 50-200 range of
hysteresis rates fitted to LFP cells with this model, as the issue states it), eta = 1.
No instantaneous hysteresis term (Plett's M0 s): it is one more step of the terminal
voltage at a current reversal, which the series resistance already has.

Cell data (differing from the project cell ``cosim/data/lfp_1p1ah.toml`` by a few %):
capacity 1.03 x 3921 C; OCV0 = the Prada2013 LFP|graphite curve over 2.0-3.6 V (the table
of ``models/foreign/ecm2rc/ThermalEcm2RCVariant.py``, from PyBaMM's ``Prada2013``),
extended beyond SOC [0, 1] with its end slopes; dOCV/dT = the project cell's entropic
table (so that the plant has an entropic coefficient to identify); R0_25 = 22 mOhm with an
Arrhenius temperature of 2500 K; RC pairs 6 mOhm / 20 s and 0.145 Ohm / 2500 s; m_cp =
0.96 x 39.43 J/K, hA = 1.06 x 0.08795 W/K.

Per step (input held over it) everything is closed form: soc, the RC pairs and h exactly
(h is linear in time for a constant current: an exponential in the charge passed), T
exactly for the linear part -(hA + I mu) T with the other heat terms at their exact
averages over the step.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

T_REF = 298.15
#: OCV0 [V] at SOC = 0, 0.01, ..., 1 (Prada2013 electrodes, 2.0-3.6 V window)
_OCV0_V = [
    2.00000, 2.26547, 2.46002, 2.60276, 2.70773, 2.78532, 2.84325, 2.88737, 2.92225, 2.95152,
    2.97809, 3.00414, 3.03082, 3.05799, 3.08433, 3.10803, 3.12773, 3.14303, 3.15436, 3.16254,
    3.16849, 3.17296, 3.17654, 3.17967, 3.18265, 3.18570, 3.18898, 3.19259, 3.19660, 3.20101,
    3.20582, 3.21095, 3.21630, 3.22175, 3.22715, 3.23236, 3.23727, 3.24178, 3.24583, 3.24940,
    3.25250, 3.25515, 3.25739, 3.25927, 3.26084, 3.26214, 3.26323, 3.26413, 3.26487, 3.26550,
    3.26603, 3.26648, 3.26687, 3.26720, 3.26750, 3.26776, 3.26800, 3.26823, 3.26843, 3.26863,
    3.26882, 3.26901, 3.26921, 3.26942, 3.26967, 3.26996, 3.27033, 3.27083, 3.27153, 3.27255,
    3.27403, 3.27615, 3.27908, 3.28291, 3.28753, 3.29257, 3.29750, 3.30183, 3.30529, 3.30786,
    3.30969, 3.31095, 3.31182, 3.31242, 3.31286, 3.31318, 3.31343, 3.31365, 3.31383, 3.31400,
    3.31417, 3.31433, 3.31452, 3.31479, 3.31527, 3.31639, 3.31931, 3.32738, 3.35017, 3.41502,
    3.60000]
#: dOCV/dT [mV/K] at SOC = 0, 0.05, ..., 1 (the project cell's entropic table)
_DOCV_DT_MV_PER_K = [
    -0.2236, -0.3863, -0.4885, -0.3700, -0.1959, -0.1146, -0.0884, -0.0737, -0.0614, -0.0500,
    -0.0386, -0.0268, -0.0142, -0.0011, 0.0121, 0.0249, 0.0375, 0.0510, 0.0667, 0.0848, 0.1024]
_MU = [x * 1e-3 for x in _DOCV_DT_MV_PER_K]


def _table(tab, soc):
    """Linear interpolation of ``tab`` on an even grid over soc in [0, 1] (clamped)."""
    n = len(tab) - 1
    s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
    k = min(int(s * n), n - 1)
    w = s * n - k
    return tab[k] + w * (tab[k + 1] - tab[k])


def ocv0(soc):
    """OCV0 [V] at 25 degC, the mean of the two hysteresis branches; beyond SOC [0, 1] with
    the end segments' slopes (a clamped table would let a CV phase move charge without end)."""
    n = len(_OCV0_V) - 1
    if soc < 0.0:
        return _OCV0_V[0] + soc * n * (_OCV0_V[1] - _OCV0_V[0])
    if soc > 1.0:
        return _OCV0_V[n] + (soc - 1.0) * n * (_OCV0_V[n] - _OCV0_V[n - 1])
    return _table(_OCV0_V, soc)


def mu(soc):
    """dOCV/dT [V/K]."""
    return _table(_MU, soc)


def _relax(x0, x_inf, a, lam):
    """(end value, mean over the step) of x' = -k (x - x_inf) with a = exp(-k h) and
    lam = k h (the mean is x_inf + (x0 - x_inf)(1 - a)/lam, x0 for lam -> 0)."""
    d = x0 - x_inf
    mean_f = (1.0 - a) / lam if lam > 1e-9 else 1.0 - 0.5 * lam
    return x_inf + d * a, x_inf + d * mean_f


class LfpHysteresisEcm(Fmi2Slave):
    """Two-RC thermal ECM of an LFP cell with one-state OCV hysteresis (current > 0 on
    charge, degC, percent)."""

    author = "battery-cosim (foreign-plant fixture)"
    description = ("LFP 1.12 Ah cell (Prada2013 OCV) with open-circuit-voltage hysteresis "
                   "(Plett one-state model, 15 mV), two-RC equivalent circuit, Arrhenius "
                   "series resistance, entropic OCV, lumped thermal model; current positive "
                   "on charge, temperatures in degC, SOC in percent")

    FMI_UNITS = {
        "cell_current": "A", "ambient_temp": "degC", "fault_heat": "W", "terminal_voltage": "V",
        "cell_temp": "degC", "state_of_charge": "%", "hysteresis_voltage": "V",
        "capacity_Ah": "Ah", "initial_soc": "%", "initial_temp": "degC", "initial_hyst": "1",
        "R0_25": "Ohm", "B_arrhenius": "K", "R_1": "Ohm", "tau_1": "s", "R_2": "Ohm", "tau_2": "s",
        "M_hyst": "V", "gamma_hyst": "1", "eta_coulomb": "1", "m_cp": "J/K", "hA": "W/K",
    }
    FMI_DEPENDENCIES = {"terminal_voltage": ["cell_current"]}
    FMI_RANGES = {"initial_soc": (0.0, 100.0), "initial_hyst": (-1.0, 1.0),
                  "capacity_Ah": (0.01, None), "ambient_temp": (-60.0, 100.0),
                  "fault_heat": (0.0, None), "M_hyst": (0.0, None), "gamma_hyst": (0.0, None)}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.capacity_Ah = 1.03 * 3921.0 / 3600.0
        self.initial_soc = 50.0
        self.initial_temp = 25.0
        self.initial_hyst = -1.0
        self.R0_25 = 0.022
        self.B_arrhenius = 2500.0
        self.R_1 = 0.006
        self.tau_1 = 20.0
        self.R_2 = 0.145
        self.tau_2 = 2500.0
        self.M_hyst = 0.015
        self.gamma_hyst = 120.0
        self.eta_coulomb = 1.0
        self.m_cp = 0.96 * 0.039 * 1011.0
        self.hA = 1.06 * 21.04 * 4.18e-3
        self.cell_current = 0.0
        self.ambient_temp = 25.0
        self.fault_heat = 0.0
        self.soc, self.v1, self.v2, self.h, self.T = 0.5, 0.0, 0.0, -1.0, T_REF
        C = Fmi2Causality
        for name, desc in [
            ("capacity_Ah", "Charge capacity [Ah]"),
            ("initial_soc", "Initial state of charge [%]"),
            ("initial_temp", "Initial cell temperature [degC]"),
            ("initial_hyst", "Initial hysteresis state [1]: -1 discharge branch, +1 charge branch"),
            ("R0_25", "Series resistance at 25 degC [Ohm]"),
            ("B_arrhenius", "Arrhenius temperature of the series resistance [K]"),
            ("R_1", "Resistance of the fast RC pair [Ohm]"),
            ("tau_1", "Time constant of the fast RC pair [s]"),
            ("R_2", "Resistance of the slow RC pair [Ohm]"),
            ("tau_2", "Time constant of the slow RC pair [s]"),
            ("M_hyst", "Hysteresis voltage magnitude [V] (half the charge/discharge gap)"),
            ("gamma_hyst", "Hysteresis rate constant [1] (per unit of charge passed / capacity)"),
            ("eta_coulomb", "Coulombic efficiency in the hysteresis rate [1]"),
            ("m_cp", "Heat capacity of the cell [J/K]"),
            ("hA", "Heat-transfer conductance to the ambient [W/K]"),
        ]:
            self.register_variable(Real(name, causality=C.parameter, variability=Fmi2Variability.fixed,
                                        description=desc))
        self.register_variable(Real("cell_current", causality=C.input,
                                    description="Cell current [A], POSITIVE WHEN CHARGING"))
        self.register_variable(Real("ambient_temp", causality=C.input,
                                    description="Ambient (coolant) temperature [degC]"))
        self.register_variable(Real("fault_heat", causality=C.input,
                                    description="Abnormal heat of a thermal fault [W]"))
        self.register_variable(Real("terminal_voltage", causality=C.output, getter=self._v_t,
                                    description="Terminal voltage [V]"))
        self.register_variable(Real("cell_temp", causality=C.output, getter=lambda: self.T - 273.15,
                                    description="Cell temperature [degC]"))
        self.register_variable(Real("state_of_charge", causality=C.output, getter=lambda: 100.0 * self.soc,
                                    description="State of charge [%]"))
        self.register_variable(Real("hysteresis_voltage", causality=C.output,
                                    getter=lambda: self.M_hyst * self.h,
                                    description="Hysteresis voltage M h [V] (> 0 on the charge branch)"))

    # ---- model ---------------------------------------------------------------------
    def _r0(self, T):
        return self.R0_25 * math.exp(self.B_arrhenius * (1.0 / T - 1.0 / T_REF))

    def _ocv(self, soc, T):
        return ocv0(soc) + (T - T_REF) * mu(soc)

    def _v_t(self):
        i = -self.cell_current  # canonical: > 0 discharge
        return self._ocv(self.soc, self.T) + self.M_hyst * self.h - self.v1 - self.v2 - i * self._r0(self.T)

    def exit_initialization_mode(self):
        self.soc = self.initial_soc / 100.0
        self.T = self.initial_temp + 273.15
        self.h = self.initial_hyst
        self.v1 = self.v2 = 0.0

    def do_step(self, current_time, step_size):
        i = -self.cell_current
        dt = step_size
        Q = 3600.0 * self.capacity_Ah
        soc0, T0 = self.soc, self.T
        # RC pairs, exact for the held current; their step means for the heat
        a1, a2 = math.exp(-dt / self.tau_1), math.exp(-dt / self.tau_2)
        v1, v1m = _relax(self.v1, self.R_1 * i, a1, dt / self.tau_1)
        v2, v2m = _relax(self.v2, self.R_2 * i, a2, dt / self.tau_2)
        # hysteresis (Plett): h' = -|eta gamma i / Q| (h + sgn(i)), exact over the step
        lam = abs(self.eta_coulomb * self.gamma_hyst * i / Q) * dt
        if lam > 0.0:
            h, hm = _relax(self.h, -1.0 if i > 0.0 else 1.0, math.exp(-lam), lam)
        else:
            h = hm = self.h
        soc = soc0 - i * dt / Q
        # heat: q_rest + (-i mu) T, mu at the step's mean SOC; linear in T, exact over the step
        mu_m = mu(0.5 * (soc0 + soc))
        q_rest = i * (v1m + v2m) + i * i * self._r0(T0) - i * self.M_hyst * hm + self.fault_heat
        G = self.hA + i * mu_m
        T_inf = self.ambient_temp + 273.15
        if G > 0.0:
            T_eq = (q_rest + self.hA * T_inf) / G
            T = T_eq + (T0 - T_eq) * math.exp(-G * dt / self.m_cp)
        else:  # no cooling left (not reached by a real cell): explicit
            T = T0 + dt * (q_rest + self.hA * T_inf - G * T0) / self.m_cp
        self.soc, self.v1, self.v2, self.h, self.T = soc, v1, v2, h, T
        if not (-0.02 <= soc <= 1.02) or not (200.0 < T < 500.0):
            self.log(f"state left the model's range at t = {current_time + step_size} s: "
                     f"soc = {soc:.4f}, T = {T - 273.15:.2f} degC", Fmi2Status.error)
            return False
        return True
