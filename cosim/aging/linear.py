"""The linear aging model of the paper, Eqs. (5)-(6), as identified in this project.

    d(theta)/dt = K_theta1*theta + K_theta2*SOC + K_theta3*T + K_theta4*I + K_theta5*DOD   # Eq. (5)
    d(R)/dt     = K_R1*R         + K_R2*SOC     + K_R3*T     + K_R4*I     + K_R5*DOD       # Eq. (6)

Notation (SI)

==========  ==========================================================  ==========
symbol      meaning here                                                unit
==========  ==========================================================  ==========
theta       inverse capacity 1/C_bat (= 1/(q Q0))                        1/C
R           series resistance (= r R0)                                   Ohm
SOC         mean SOC over the cycle (time average)                       1
T           mean cell temperature over the cycle (time average)          K
I           mean current while charging (I < 0), see below               A
DOD         depth of discharge of the cycle, max(SOC) - min(SOC)         1
==========  ==========================================================  ==========

How the regressors are defined (a decision of this project; the paper does not say):
the "true" model (blast-lite) ages a cell per cycle, from cycle-level stressors, so
Eqs. (5)-(6) are identified as **cycle-averaged rate laws**: the rate over a cycle (or a
stretch of identical cycles) as a function of that cycle's stress. The current
regressor is the mean charging current ``I_charge`` (< 0), because

* the signed mean current over a closed cycle is zero (charge in = charge out), so a
  signed cycle-mean current carries no information and K_theta4, K_R4 would not be
  identifiable;
* the controller manipulates only the charging current (the paper's input u = I in
  Control Mode 1), so K_theta4 is the sensitivity of the aging rate to it.

Used this way, ``AgingCoefficients.rates(theta, R, soc, T, I, dod)`` (cosim.cell) gives
the aging rate of a cycle with ``soc = soc_mean``, ``T = T_mean_K``, ``I = I_charge_A``,
``dod = dod``. Integrating ``rates`` with the instantaneous signed current over a whole
cycle is *not* what was identified (the discharge would then count as rejuvenation).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

import numpy as np

from ..cell import NOMINAL, AgingCoefficients, Cell
from .cycleblock import CycleBlock


@dataclass(frozen=True)
class CycleStress:
    """Cycle-level regressors of Eqs. (5)-(6) (see the module docstring)."""

    duration_s: float  # cycle duration [s]
    soc_mean: float  # time-mean SOC [1]
    T_mean_K: float  # time-mean cell temperature [K]
    I_charge_A: float  # mean current over the charging samples [A] (< 0; 0 if none)
    dod: float  # max(SOC) - min(SOC) [1]

    @classmethod
    def from_series(cls, t, soc, T, I) -> "CycleStress":
        """Stress of one cycle from sampled t [s], SOC, T [K], I [A] (zero-order hold of I).

        Time means use the trapezoid rule for SOC and T; the charging-current mean is
        the charge passed while I < 0 divided by the time charging, with each sample's
        current held over the interval that follows it.
        """
        t = np.asarray(t, dtype=float)
        soc = np.asarray(soc, dtype=float)
        T = np.asarray(T, dtype=float)
        I = np.asarray(I, dtype=float)
        if len(t) < 2 or not t[-1] > t[0]:
            raise ValueError("a cycle needs at least two samples and a positive duration")
        dur = float(t[-1] - t[0])
        dt = np.diff(t)
        ch = I[:-1] < 0.0
        t_ch = float(dt[ch].sum())
        i_ch = float((I[:-1][ch] * dt[ch]).sum() / t_ch) if t_ch > 0 else 0.0
        return cls(
            duration_s=dur,
            soc_mean=float(np.trapezoid(soc, t) / dur),
            T_mean_K=float(np.trapezoid(T, t) / dur),
            I_charge_A=i_ch,
            dod=float(soc.max() - soc.min()),
        )

    def as_dict(self) -> dict:
        return asdict(self)

    def vector(self) -> np.ndarray:
        """(SOC, T, I, DOD): the stress regressors of Eqs. (5)-(6) in order 2..5."""
        return np.array([self.soc_mean, self.T_mean_K, self.I_charge_A, self.dod])


def _phi1(x: float) -> float:
    """(exp(x) - 1)/x, = 1 at x = 0."""
    return math.expm1(x) / x if x != 0.0 else 1.0


class LinearAging:
    """Eqs. (5)-(6) with given coefficients: rates and exact steps at constant stress.

    theta and R are the model's states (1/C, Ohm); ``q = theta0/theta`` and ``r = R/R0``
    with the nominal ``cell``.
    """

    def __init__(self, coeffs: AgingCoefficients, cell: Cell = NOMINAL):
        self.coeffs = coeffs
        self.cell = cell

    def rates(self, theta: float, R: float, stress: CycleStress) -> tuple[float, float]:
        """(d theta/dt [1/(C s)], dR/dt [Ohm/s]) of Eqs. (5)-(6) for a cycle's stress."""
        return self.coeffs.rates(theta, R, stress.soc_mean, stress.T_mean_K, stress.I_charge_A, stress.dod)

    def step(self, theta: float, R: float, stress: CycleStress, dt: float) -> tuple[float, float]:
        """Exact solution of Eqs. (5)-(6) over dt [s] at constant stress.

        x(t+dt) = x e^{K1 dt} + b dt (e^{K1 dt} - 1)/(K1 dt), b = K2 SOC + K3 T + K4 I + K5 DOD.
        """
        kt, kr = self.coeffs.K_theta, self.coeffs.K_R
        u = stress.vector()
        b_t = float(np.dot(kt[1:], u))
        b_r = float(np.dot(kr[1:], u))
        theta_new = theta * math.exp(kt[0] * dt) + b_t * dt * _phi1(kt[0] * dt)  # Eq. (5)
        R_new = R * math.exp(kr[0] * dt) + b_r * dt * _phi1(kr[0] * dt)  # Eq. (6)
        return theta_new, R_new

    def predict(self, stresses: Sequence[CycleStress], durations: Iterable[float],
                theta0: float | None = None, R0: float | None = None) -> dict[str, np.ndarray]:
        """States after each stretch k of duration ``durations[k]`` at ``stresses[k]``.

        Returns arrays t_s, theta, R, q, r with the initial state first.
        """
        theta = self.cell.theta0 if theta0 is None else theta0
        R = self.cell.R0_ohm if R0 is None else R0
        ts, ths, Rs = [0.0], [theta], [R]
        t = 0.0
        for st, d in zip(stresses, durations):
            theta, R = self.step(theta, R, st, float(d))
            t += float(d)
            ts.append(t)
            ths.append(theta)
            Rs.append(R)
        th = np.array(ths)
        Rr = np.array(Rs)
        return {"t_s": np.array(ts), "theta": th, "R": Rr,
                "q": self.cell.theta0 / th, "r": Rr / self.cell.R0_ohm}


class LinearAgingBlock(CycleBlock):
    """Master block: Eqs. (5)-(6) as identified, stepped once per cycle.

    Same inputs, outputs and cycle detection as :class:`cosim.aging.truth.TrueAgingBlock`
    (see :mod:`cosim.aging.cycleblock`): at each cycle end the cycle's
    :class:`CycleStress` is computed from the buffered (t, SOC, T, I) and theta, R are
    advanced exactly over the cycle's duration (:meth:`LinearAging.step`). Outputs
    ``theta_ext`` [1/C] and ``R_ext`` [Ohm]: the model's prediction, which can feed the
    plant instead of the truth, or a controller's health estimate.
    """

    def __init__(self, name: str = "linear_aging", coeffs: AgingCoefficients | None = None, *,
                 theta0: float | None = None, R0: float | None = None, cell: Cell | None = None, **kw):
        cell = cell or NOMINAL
        if coeffs is None:
            from .coefficients import IDENTIFIED

            coeffs = IDENTIFIED
        self.model = LinearAging(coeffs, cell)
        self.theta = cell.theta0 if theta0 is None else float(theta0)
        self.R = cell.R0_ohm if R0 is None else float(R0)
        self.stresses: list[CycleStress] = []
        super().__init__(name, cell=cell, **kw)

    def _age(self, t, soc, T, I) -> None:
        st = CycleStress.from_series(t, soc, T, I)
        self.theta, self.R = self.model.step(self.theta, self.R, st, st.duration_s)
        self.stresses.append(st)

    def _outputs(self) -> tuple[float, float]:
        return (self.theta, self.R)
