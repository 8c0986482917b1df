"""Control Mode 2: thermal fault-tolerant control, Algorithm 1 and Appendix B.

Coolant law (Algorithm 1, gains (B.8)-(B.9)), in deviation variables about the operating
point T_op = T_inf,op = T_ref (the nominal coolant temperature, 25 C)::

    X = T - T_ref,  U = T_inf - T_ref
    mCp X' = -(hA + I mu) X + hA U + f + [I (OCV - V_t) - I T_ref mu]        (B.1)-(B.2)
    a = -(hA + I mu(SOC))/mCp,  b = hA/mCp,  c = 1/mCp,
    d2 = (I (OCV(SOC_hat) - V_t) - I T_ref mu(SOC_hat))/mCp
    K_f1 = (-a/b) [1 - sqrt(1 + beta2/beta3)]                                   (B.8)
    K_f2 = (-1/b) [1 - sqrt(beta3/(beta3 + beta2))] (c f_hat + d2)              (B.9)
    U = K_f1 X + K_f2,  T_inf = clip(T_ref + U, T_inf_min, T_inf_max)

K_f2 as printed in (B.9) already contains (c f + d2), so it is a coolant offset [K], not
a gain; Algorithm 1's "K_f2 f_hat" is its fault part, -(1 - sqrt(beta3/(beta3+beta2)))/hA
times f_hat [K/W]. Note on signs: the steady state of (B.5) as printed gives an M_inf of the
opposite sign to (B.7)/(B.9); deriving the sweep for the cost (B.3) (V = S X^2/2 - M X)
gives -dM/dt = a M - S b^2 M/beta3 - S (c f + d2), whose steady state yields (B.9) exactly
as printed, i.e. more fault heat -> colder coolant (tested against scipy's ARE solution).

The closed form (B.7) for S_inf is the positive root of (B.4),
(beta3/b^2)(a + sqrt(a^2 + b^2 beta2/beta3)), only when a = -b, i.e. when the entropic
term I mu is left out of a; with it the closed forms are first-order approximations
(relative error ~ |I mu|/hA, 0.1 % at 1C for this cell; tested against scipy's ARE).
They are used as printed, as Algorithm 1 specifies.

Weights. The paper's beta2 = 1, beta3 = 5 (``PAPER_BETAS``) give K_f1 = -0.095 and a
coolant offset of only -0.087 (f + Q)/hA: about -5 K for a 5 W fault with this cell's
hA = 0.088 W/K, and a lumped estimate of the Case I peak near 74 C (82 C without control).
The defaults beta2 = 10, beta3 = 1 (``DEFAULT_BETAS``) give K_f1 = -2.32 and a fault part
-0.70 f/hA (-40 K at 5 W): the coolant saturates at its lower limit, -20 C, and Case I
stays below 50 C (tested in closed loop).

Coolant range [T_inf_min, T_inf_max] = [T_ref - 45 K, T_ref] (253.15 K, 298.15 K for the
25 C nominal coolant): a chiller that can cool 45 K below the nominal coolant (to -20 C)
and does not heat above it. These are the chiller's limits, not the cell's.

Current (Algorithm 1): large fault (f_hat > f_lim, latched) -> discharge at I_H to
SOC = 0; small fault -> discharge at I_L while SOC_hat >= SOC_low (entropic cooling,
mu > 0), then I = 0 (latched, so that noise on SOC_hat cannot toggle it). The discharge
respects V_min with the voltage bounds of :class:`CurrentLimiter`: the model's one-step
bound closed on the measured voltage (integral action) and the measured-trend bound that
tapers the current before a knee the model does not know (:mod:`cosim.control.limits`;
before it, a 3 Ah NMC cell whose knee falls 70 mV per 1 s step at 1C went 23 mV below
V_min), and every
discharge stops for good (I = 0, latched) once the measured V_t reaches V_min (within
twice the bound's 1 mV margin, i.e. where the bound holds it), whatever
the SOC estimate says: on a plant whose OCV curve differs from the model's, "SOC = 0"
of the model is not where the cell is empty.
Defaults (Sec. 4.3): f_th = 2 W, f_lim = 4 W, I_H = 1C, I_L = 0.5C; SOC_low = the SOC at
which this cell's entropic coefficient table turns positive (0.654; the paper's cell: 0.4).

Notation

==========  ============================================  =====
symbol      meaning                                       unit
==========  ============================================  =====
X, U        T - T_ref, T_inf - T_ref                      K
a, b, c     linearised thermal model (B.2)                1/s, 1/s, 1/J
d2          heat of the current at the op. point / mCp    K/s
beta2,3     weights of X^2 and U^2 in (B.3)               1
K_f1        feedback gain (B.8)                           K/K
K_f2        coolant offset (B.9)                          K
I_H, I_L    discharge currents (large, small fault)       A
SOC_low     lower SOC of the small-fault discharge        1
==========  ============================================  =====
"""
from __future__ import annotations

import math

from cosim.blocks import Block
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.control.limits import CurrentLimiter

PAPER_BETAS = (1.0, 5.0)  # (beta2, beta3) of Sec. 4.3
CHILLER_RANGE_K = 45.0  # coolant can be commanded down to T_ref - 45 K (-20 C for 25 C)
DEFAULT_BETAS = (10.0, 1.0)


def linearised_thermal(model: CellModel, I: float, soc: float, ocv_minus_vt: float,
                       T_ref: float) -> tuple[float, float, float, float]:
    """(a, b, c, d2) of Eq. (B.2) at current I [A] and SOC, about T = T_inf = T_ref."""
    mu = model.mu(soc)
    a = -(model.hA + I * mu) / model.mCp
    b = model.hA / model.mCp
    c = 1.0 / model.mCp
    d2 = (I * ocv_minus_vt - I * T_ref * mu) / model.mCp
    return a, b, c, d2


def gain_kf1(a: float, b: float, beta2: float, beta3: float) -> float:
    """Eq. (B.8): K_f1 = (-a/b) [1 - sqrt(1 + beta2/beta3)] [K/K]."""
    return (-a / b) * (1.0 - math.sqrt(1.0 + beta2 / beta3))


def gain_kf2(b: float, c: float, f: float, d2: float, beta2: float, beta3: float) -> float:
    """Eq. (B.9): K_f2 = (-1/b) [1 - sqrt(beta3/(beta3 + beta2))] (c f + d2) [K]."""
    return (-1.0 / b) * (1.0 - math.sqrt(beta3 / (beta3 + beta2))) * (c * f + d2)


class FaultTolerantController(Block):
    """Mode 2 block (Algorithm 1).

    Inputs: ``I`` [A] (measured), ``V_t`` [V], ``T`` [K], ``SOC_hat`` [1], ``V_c_hat`` [V],
    ``theta_hat`` [1/C], ``R_hat`` [Ohm], ``f_hat`` [W]. Outputs: ``I_cmd`` [A] (> 0
    discharge), ``T_inf_cmd`` [K].

    Parameters
    ----------
    beta2, beta3 : weights of (B.3) (defaults ``DEFAULT_BETAS``; the paper's ``PAPER_BETAS``).
    f_th, f_lim : detection and large-fault thresholds [W].
    I_H_c_rate, I_L_c_rate : discharge currents in C.
    soc_low : SOC_low; default the cell's ``soc_entropy_positive``.
    soc_empty : "SOC = 0" of the large-fault discharge (stop when SOC_hat <= soc_empty).
    T_ref : operating point T_op = T_inf,op [K] (default the nominal coolant, 25 C).
    T_inf_min, T_inf_max : physical coolant range [K].
    """

    inputs = ("I", "V_t", "T", "SOC_hat", "V_c_hat", "theta_hat", "R_hat", "f_hat")
    outputs = ("I_cmd", "T_inf_cmd")
    units = {"I": "A", "V_t": "V", "T": "K", "SOC_hat": "1", "V_c_hat": "V",
             "theta_hat": "1/C", "R_hat": "Ohm", "f_hat": "W", "I_cmd": "A",
             "T_inf_cmd": "K"}
    #: every input but I acts at the same tick (I: the previous tick's command)
    feedthrough = ("V_t", "T", "SOC_hat", "V_c_hat", "theta_hat", "R_hat", "f_hat")

    def __init__(self, name: str = "mode2", model: CellModel = DEFAULT_MODEL,
                 period: float = 1.0, beta2: float = DEFAULT_BETAS[0],
                 beta3: float = DEFAULT_BETAS[1], f_th: float = 2.0, f_lim: float = 4.0,
                 I_H_c_rate: float = 1.0, I_L_c_rate: float = 0.5,
                 soc_low: float | None = None, soc_empty: float = 0.0,
                 T_ref: float | None = None, T_inf_min: float | None = None,
                 T_inf_max: float | None = None, limiter: CurrentLimiter | None = None):
        super().__init__(name, period)
        if beta2 <= 0.0 or beta3 <= 0.0:
            raise ValueError("beta2 and beta3 must be positive (Eq. (B.3))")
        self.m = model
        self.beta2, self.beta3 = beta2, beta3
        self.f_th, self.f_lim = f_th, f_lim
        self.I_H = I_H_c_rate * model.one_C
        self.I_L = I_L_c_rate * model.one_C
        self.soc_low = model.soc_low if soc_low is None else soc_low
        self.soc_empty = soc_empty
        self.empty_current = 0.02 * model.one_C  # A; C/50 taper ends the discharge
        self.T_ref = model.T_ambient if T_ref is None else T_ref
        self.T_inf_min = (round(self.T_ref - CHILLER_RANGE_K, 9) if T_inf_min is None
                          else T_inf_min)
        self.T_inf_max = self.T_ref if T_inf_max is None else T_inf_max
        if not self.T_inf_min < self.T_inf_max:
            raise ValueError("T_inf_min must be below T_inf_max")
        self.limiter = limiter or CurrentLimiter(model, dt=1.0 if period is None else period)
        lim = self.limiter
        self.v_stop = lim.v_lo + (lim.v_lo - model.V_min)  # V_min + 2 x the bound's margin
        self._c1 = 1.0 - math.sqrt(1.0 + beta2 / beta3)  # (B.8) factor
        self._c2 = 1.0 - math.sqrt(beta3 / (beta3 + beta2))  # (B.9) factor
        self.initial_outputs = (0.0, self.T_ref)
        self.reset()

    def reset(self):
        self.large = False
        self.below_low = False
        self.empty = False
        self.v_empty = False  # measured V_t reached V_min: no more discharge
        self.limiter.reset()
        self.K_f1 = 0.0
        self.K_f2 = 0.0

    def start(self, t0, u):
        self.reset()
        return self.initial_outputs

    def current(self, f_hat: float, soc: float) -> float:
        """Algorithm 1, current branch [A] (before the voltage limit)."""
        if self.large or f_hat > self.f_lim:
            self.large = True
            if soc <= self.soc_empty:
                self.empty = True
            return 0.0 if self.empty else self.I_H
        if self.below_low or soc < self.soc_low:
            self.below_low = True
            return 0.0
        return self.I_L

    def command(self, I_meas, V_t, T, soc, v_c, theta, R, f_hat) -> tuple[float, float]:
        """(I_cmd [A], T_inf_cmd [K]) for the next step."""
        m = self.m
        I = self.current(f_hat, soc)
        # called every step so that its measured-voltage bias stays current
        hi = self.limiter.discharge_bound(I_meas, V_t, soc, v_c, theta, R)
        if V_t <= self.v_stop:
            # the measured voltage has reached V_min (within the bound's margin): the
            # V_min bound would otherwise taper on while the polarisation relaxes and
            # drain a cell whose "empty" the model places elsewhere
            self.v_empty = True
        if self.v_empty:
            I = 0.0
        if I > 0.0:
            if I > hi:
                I = hi
            if self.large and I < self.empty_current:
                # the V_min bound has tapered the discharge to a trickle: empty (SOC ~ 0)
                self.empty = True
                I = 0.0
        # overpotential OCV - V_t at the coming current: measured, corrected for the step
        eta = m.ocv(soc) - V_t + (I - I_meas) * R
        mu = m.mu(soc)
        mcp, hA = m.mCp, m.hA
        a = -(hA + I * mu) / mcp  # (B.2)
        b = hA / mcp
        d2 = (I * eta - I * self.T_ref * mu) / mcp
        self.K_f1 = (-a / b) * self._c1  # Eq. (B.8)
        self.K_f2 = (-1.0 / b) * self._c2 * (f_hat / mcp + d2)  # Eq. (B.9)
        T_inf = self.T_ref + self.K_f1 * (T - self.T_ref) + self.K_f2  # Algorithm 1
        if T_inf < self.T_inf_min:
            T_inf = self.T_inf_min
        elif T_inf > self.T_inf_max:
            T_inf = self.T_inf_max
        return I, T_inf

    def step(self, t, dt, u):
        return self.command(u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7])
