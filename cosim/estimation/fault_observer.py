"""Fault detector and estimator, Sec. 3.1, Eqs. (8)-(9) and Appendix A.

Sliding-mode observer on the cell temperature and a low-pass filter that extracts the
average of the switching injection, which equals the fault heat f under sliding::

    mCp dT_hat/dt = -hA (T_hat - T_inf) + I (OCV(SOC_hat) - V_t - T mu(SOC_hat))
                    + L_T sgn(T - T_hat)                                        Eq. (8)
    tau df_hat/dt = -f_hat + L_T sgn(T - T_hat)                                 Eq. (9)

Detection: fault when f_hat > f_th. Appendix A: with L_T > |f| the error
T~ = T - T_hat reaches 0 in finite time (reaching time <= mCp |T~(0)|/(L_T - |f|)) and
the average of L_T sgn(T~) is then f.

Discrete time
    A sign that switches at the 1 s sample rate is a poor sliding mode: T_hat jumps by
    L_T dt/mCp per sample (0.25 K with L_T = 10 W) and f_hat carries a ripple of order
    L_T dt/tau. Two implementations keep the average behaviour of the continuous
    sliding mode (``method``):

    * ``"boundary_layer"`` (default): sgn replaced by sat(T~/phi). Inside the layer the
      injection is (L_T/phi) T~ and the discrete error dynamics are
      T~+ = (1 - dt (hA + L_T/phi)/mCp) T~ + dt f/mCp, a pole at 0.49 for the defaults
      (no limit cycle: chatter amplitude 0 without noise). In steady state the injection
      equals f (L_T/phi)/(L_T/phi + hA) = 0.9956 f (a -0.44 % bias). phi = 0.5 K is 5x the
      0.1 K sensor noise, so the noise stays in the linear part of the layer.
    * ``"sign"``: the true sign law run at its own internal rate, ``n_sub`` substeps per
      sample (measurement held), exact filter per substep. T_hat chatters by
      L_T dt/(n_sub mCp) = 0.013 K (n_sub = 20) and the f_hat ripple shrinks by n_sub;
      it costs n_sub times the arithmetic. ``n_sub = 1`` is the naive implementation,
      kept for comparison (see the tests and ``benchmarks/bench_control.py``).

    Measured (``benchmarks/bench_control.py``, 3 W fault, 1.5 A charge, no noise):
    half peak-to-peak chatter of T_hat - T / of f_hat: 0.25 K / 0.25 W for the 1 Hz sign
    law, 0.008 K / 0.003 W with 20 substeps, 2e-5 K / 4e-4 W for the boundary layer; the
    mean of f_hat is within 0.5 % of 3 W for all three.

    The block has no direct feedthrough: at tick t it forms T~(t) = T(t) - T_hat(t),
    integrates Eqs. (8)-(9) over [t, t+dt) with the inputs held (forward Euler for T_hat,
    the exact exponential for the filter) and returns T_hat, f_hat at t + dt.

Design values (defaults)
    L_T = 10 W: > 5 W (the largest fault studied), > f_lim = 4 W, with 5 W margin for
    model error; reaching time for a 1 K initial error <= 39.4/(10-5) = 8 s.
    tau = 40 s: detection of a step fault f needs f(1 - exp(-t/tau)) > f_th, i.e.
    t = tau ln(f/(f - f_th)) = 44 s for 3 W, 20 s for 5 W (< 60 s). With sensor noise
    sigma_T the filtered estimate has a standard deviation ~ mCp sigma_T / tau
    (~0.1 W at 0.1 K), 20x below f_th = 2 W.

Notation

=======  ===========================================  ====
symbol   meaning                                      unit
=======  ===========================================  ====
T_hat    observer temperature                         K
f_hat    estimated fault heat                         W
L_T      sliding-mode gain                            W
tau      filter time constant                         s
phi      boundary-layer width                         K
f_th     detection threshold                          W
=======  ===========================================  ====
"""
from __future__ import annotations

import math

from cosim.blocks import Block
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.typed import Typed

#: boundary-layer width for the project's 0.1 K temperature sensor: 5 sigma [K]
PHI_NOISE_K = 0.5


def boundary_layer_width(model: CellModel, L_T: float, dt: float) -> float:
    """Default phi [K]: 5x the 0.1 K sensor noise, and wide enough for the cell's heat
    capacity that the discrete error pole 1 - dt (hA + L_T/phi)/mCp stays >= 1/3 (no
    alternating error; phi = 1.5 phi_0, phi_0 = L_T dt/(mCp - hA dt) the width at which
    the pole reaches 0). 0.5 K for the project's cell (pole 0.49)."""
    spare = model.mCp - model.hA * dt
    if spare <= 0.0:
        raise ValueError(f"control period {dt} s too long for the cell's thermal time "
                         f"constant mCp/hA = {model.mCp / model.hA:.1f} s")
    return max(PHI_NOISE_K, 1.5 * L_T * dt / spare)


class SlidingModeFaultObserver(Typed, Block):
    """Eqs. (8)-(9): thermal fault detection and estimation.

    Inputs: ``I`` [A] (current over the coming step, > 0 discharge), ``V_t`` [V],
    ``T`` [K] (measured), ``T_inf`` [K] (coolant over the coming step), ``SOC_hat`` [1].
    Outputs: ``f_hat`` [W], ``T_hat`` [K], ``fault`` (1 when f_hat > f_th, else 0).

    Parameters
    ----------
    L_T : sliding gain [W].   tau : filter time constant [s].   f_th : threshold [W].
    method : "boundary_layer" or "sign" (see the module docstring).
    phi : boundary-layer width [K]; default :func:`boundary_layer_width` (0.5 K here).   n_sub : substeps per sample for "sign".
    T_hat_offset : initial T_hat - T [K] (to show convergence from a wrong start).
    """

    inputs = ("I", "V_t", "T", "T_inf", "SOC_hat")
    outputs = ("f_hat", "T_hat", "fault")
    units = {"I": "A", "V_t": "V", "T": "K", "T_inf": "K", "SOC_hat": "1", "f_hat": "W",
             "T_hat": "K", "fault": "1"}
    feedthrough = False

    def __init__(self, name: str = "fault_observer", model: CellModel = DEFAULT_MODEL,
                 period: float = 1.0, L_T: float = 10.0, tau: float = 40.0, f_th: float = 2.0,
                 method: str = "boundary_layer", phi: float | None = None, n_sub: int = 20,
                 T_hat_offset: float = 0.0):
        super().__init__(name, period)
        if method not in ("boundary_layer", "sign"):
            raise ValueError(f"method must be 'boundary_layer' or 'sign', got {method!r}")
        if phi is None:
            phi = boundary_layer_width(model, L_T, 1.0 if period is None else period)
        if L_T <= 0.0 or tau <= 0.0 or phi <= 0.0 or n_sub < 1:
            raise ValueError("L_T, tau, phi must be positive and n_sub >= 1")
        self.m = model
        self.L_T, self.tau, self.f_th = L_T, tau, f_th
        self.method, self.phi = method, phi
        self.n_sub = 1 if method == "boundary_layer" else int(n_sub)
        self.L_over_phi = L_T / phi
        self.T_hat_offset = T_hat_offset
        self.inv_mCp = 1.0 / model.mCp
        self.hA = model.hA
        self._dt = math.nan  # the step of the cached coefficients
        self.T_hat = math.nan
        self.f_hat = 0.0
        self.injection = 0.0

    def _coeffs(self, dt: float):
        if dt != self._dt:
            self._dt = dt
            self.h = dt / self.n_sub
            self.g_f = -math.expm1(-self.h / self.tau)  # exact first-order filter, Eq. (9)
            self.h_mcp = self.h * self.inv_mCp
            # what advance() needs, unpacked once per step
            self._step_k = (self.hA, self.h_mcp, self.g_f, self.method == "boundary_layer",
                            self.L_over_phi, self.L_T, self.n_sub)

    def start(self, t0, u):
        T = u[2] if u is not None and len(u) > 2 else self.m.T_ambient
        self.T_hat = T + self.T_hat_offset
        self.f_hat = 0.0
        self.injection = 0.0
        return (0.0, self.T_hat, 0.0)

    def advance(self, dt: float, I: float, V_t: float, T: float, T_inf: float, soc: float,
                dI_R: float = 0.0, q_ext: float = 0.0):
        """Integrate Eqs. (8)-(9) over [t, t+dt) from the measurement T at t.

        ``dI_R`` [V] corrects the measured overpotential OCV - V_t when the current over
        the coming step differs from the one V_t was measured with: (I_new - I_meas) R_hat.
        ``q_ext`` [W]: known heat into the cell besides Eq. (8)'s, e.g. the conduction from
        its neighbours in a pack computed from their measured temperatures (0: the single
        cell; the doubles are then those without the term).
        """
        T_hat = self.T_hat
        if T_hat != T_hat:
            T_hat = self.T_hat = T + self.T_hat_offset
        if dt != self._dt:
            self._coeffs(dt)
        hA, h_mcp, g_f, boundary_layer, L_over_phi, L, n_sub = self._step_k
        # heat of Eq. (8) from measurements: I (OCV(SOC_hat) - V_t) - I T mu(SOC_hat)
        ocv, mu = self.m.ocv_mu(soc)
        q = I * (ocv - V_t + dI_R) - I * T * mu + q_ext
        f_hat = self.f_hat
        if boundary_layer:
            e = (T - T_hat) * L_over_phi
            v = L if e > L else (-L if e < -L else e)  # L_T sat(T~/phi)
            T_hat += h_mcp * (-hA * (T_hat - T_inf) + q + v)  # Eq. (8)
            f_hat += g_f * (v - f_hat)  # Eq. (9)
        else:
            v = 0.0
            for _ in range(n_sub):
                e = T - T_hat
                v = L if e > 0.0 else (-L if e < 0.0 else 0.0)  # L_T sgn(T~)
                T_hat += h_mcp * (-hA * (T_hat - T_inf) + q + v)  # Eq. (8)
                f_hat += g_f * (v - f_hat)  # Eq. (9)
        self.T_hat, self.f_hat, self.injection = T_hat, f_hat, v
        return f_hat

    def step(self, t, dt, u):
        self.advance(dt, u[0], u[1], u[2], u[3], u[4])
        return (self.f_hat, self.T_hat, 1.0 if self.f_hat > self.f_th else 0.0)
