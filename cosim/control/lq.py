"""Control Mode 1: linear-quadratic optimal fast charging (Sec. 3.3, Eqs. (10)-(18)).

Model (Eqs. (10)-(12), (15)), with x = [SOC - SOC_r, V_c, theta, R], u = I,
d = [SOC_r, T, DOD]::

    x' = A x + B_i u + D d,   B_i = G(x)|theta=theta_i = [-theta_i, 1/C1, K_theta4, K_R4]

Cost (Eqs. (13)-(14)), free final time t_f::

    J = x(t_f)' S_bar x(t_f) + int_0^t_f (alpha4 + x' Q1 x + alpha5 u^2) dt,
    S_bar = diag(alpha1, 0, alpha2, alpha3),  Q1 = 0 in Eq. (13).

Sweep solution (Eqs. (16)-(18)), written in time-to-go tau = t_f - t (so the backward
equations are integrated forward in tau from tau = 0 at t = t_f)::

    dS/dtau   = S A + A'S - S B a5^-1 B' S + Q1,          S(0) = S_bar      Eq. (16)
    dM/dtau   = A'M - S B a5^-1 B' M - S D d,             M(0) = 0          Eq. (17)
    dn/dtau   = alpha4 - a5^-1 (B'M)^2 - 2 M' D d,        n(0) = 0
    u = -K1 x + K2,  K1 = a5^-1 B' S,  K2 = a5^-1 B' M                          Eq. (18)

and the optimal cost from state x with horizon tau is V(x, tau) = x'S x - 2 M'x + n.
(The scalar n is not in the paper; it carries alpha4 and is what makes the final time
choosable.) M is linear in d: M = Phi d with dPhi/dtau = (A - B a5^-1 B'S)' Phi - S D,
Phi(0) = 0, and n = alpha4 tau - d' N d with dN/dtau = Phi'B a5^-1 B'Phi + Phi'D + D'Phi,
N(0) = 0. So K2 is exactly affine in d = [SOC_r, T, DOD]: a gain table needs few grid
points along those axes (multilinear interpolation is exact there) and many along theta
and time-to-go.

Free final time
    t_f is chosen by minimising the optimal cost over the horizon, t_f* = argmin_tau
    V(x0, tau) (a 1-D minimisation over the precomputed tau grid, refined by a parabola in
    log-tau). dV/dtau equals the Hamiltonian of the optimal solution, which is constant
    along it (time-invariant problem), so t_f* is where H(t_f) = 0, the transversality
    condition of a free-final-time problem with a terminal cost that does not depend on t
    (tested). Online, the gains are taken at the current time-to-go tau = t_f* - t (the
    optimal feedback of the free-final-time problem: by the principle of optimality the
    optimal horizon from x(t) is t_f* - t); t_f* is re-planned from the current estimate
    every ``replan_period`` seconds, and at once when the estimator has corrected the SOC
    by more than ``replan_soc`` beyond coulomb counting, so that limits, estimation
    errors and model errors do not leave the schedule behind. ``schedule="frozen"`` instead holds the gains of the
    initial horizon, the literal reading of "K1(theta, DOD, SOC_r, T)" in Sec. 3.3.

Re-plans continue from the command in force
    Between re-plans the law u(x, t_f* - t) follows the plan's deadline: where the SOC
    estimate runs ahead of the plan (the estimator corrects it towards a steepening
    OCV, or the model's capacity is off), the current relaxes by some per cent per
    minute, and a re-plan (a shorter t_f*) would put it back at once: a saw-tooth with
    the re-plan period (22-34 reversals of the current's direction of change in one
    charge on an LTO cell, issue 20). So a re-plan does not jump: the difference
    delta = I_lq(in force) - u(x, tau_new) is added to the new plan's law and ramped
    to zero over one re-plan period, u + delta (1 - (t - t_plan)/replan_period). If the
    law drifts at a rate r, the offset at the next re-plan is r x replan_period, which
    the ramp removes at the same rate: the current stays where the drift took it
    (no reversal), and follows the new plan exactly where the drift stops. The first
    plan of a charge starts from its own law (nothing in force).

What the optimum looks like for this cell
    V_c is not in the cost and does not drive SOC, theta or R, so its gain is 0; with
    realistic aging coefficients (theta and R change by ~1e-12 relative per second) the
    theta and R rows change the gains by far less than 1e-3. The problem is then close
    to the scalar one x1' = -theta u, whose free-final-time optimum is the constant
    current |u*| = sqrt(alpha4/alpha5) until x1 = -sqrt(alpha4 alpha5)/(alpha1 theta), the
    terminal miss. The weights are therefore set from a design current and a terminal
    miss (:meth:`LQWeights.from_targets`). The linear aging laws make the alpha2/alpha3
    terms act as extra cost per unit time (2 alpha2 theta0 dtheta/dt), never as a penalty
    on the current magnitude: K_theta4 I integrates to K_theta4 times the charge, which is
    fixed by the SOC window.

Limits (not in the paper)
    The LQ current is passed through :class:`~cosim.control.limits.CurrentLimiter`
    (|I| <= I_max, one-step V_t <= V_max bound = CV near the top, derating to 0 at
    T_max) and the charge stops (I = 0, latched) when SOC_hat >= SOC_r - soc_tol.

Notation

============  ==========================================================  ==========
symbol        meaning                                                     unit
============  ==========================================================  ==========
x1            SOC - SOC_r                                                 1
x2            V_c                                                         V
x3, x4        theta, R                                                    1/C, Ohm
u             current I (> 0 discharge)                                   A
d             [SOC_r, T, DOD]                                             1, K, 1
alpha1        weight of x1(t_f)^2                                         J_u / 1
alpha2        weight of theta(t_f)^2                                      J_u C^2
alpha3        weight of R(t_f)^2                                          J_u / Ohm^2
alpha4        weight of time                                              J_u / s
alpha5        weight of u^2                                               J_u /(A^2 s)
S, M, n       Riccati matrix, affine vector, scalar of V(x, tau)          J_u-scaled
K1, K2        feedback gain and feedforward current                       A/[x], A
tau           time to go t_f - t                                          s
============  ==========================================================  ==========

J_u is the (arbitrary) unit of the cost; only ratios of weights matter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from cosim.blocks import Block
from cosim.cell import AgingCoefficients
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.control.limits import CurrentLimiter
from cosim.typed import Typed

N_X = 4  # states of Eq. (10)
N_D = 3  # disturbances d = [SOC_r, T, DOD]
#: design charge rate of the default weights [C]: between the 1C and 2C CC-CV baselines
DESIGN_C_RATE = 1.45
# compiled, ``math`` is C's libm (lq.pxd), which has no math.inf or math.nan
_INF, _NAN = float("inf"), float("nan")


# ----------------------------------------------------------------------------------------
# weights
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LQWeights:
    """Weights alpha1..alpha5 of Eq. (13) and the running state weight Q1 of Eq. (14).

    Units as in the module Notation; Q1 is a 4x4 matrix (default 0, as in Eq. (13)).
    """

    alpha1: float
    alpha2: float
    alpha3: float
    alpha4: float
    alpha5: float
    Q1: tuple[tuple[float, ...], ...] = field(default=((0.0,) * 4,) * 4)

    def __post_init__(self):
        for k in ("alpha1", "alpha2", "alpha3", "alpha4", "alpha5"):
            v = getattr(self, k)
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"{k} = {v!r} must be a positive finite number (Eq. (13))")

    @classmethod
    def from_targets(cls, I_design_A: float, soc_miss: float = 1e-3,
                     theta_ref: float | None = None, R_ref: float | None = None,
                     health_time_s: float = 1e5, alpha5: float = 1.0) -> "LQWeights":
        """Weights from physical targets (derivation in the module docstring).

        I_design_A : |u*| = sqrt(alpha4/alpha5), the optimal charge current [A].
        soc_miss   : terminal SOC shortfall of the open-loop optimum,
                     sqrt(alpha4 alpha5)/(alpha1 theta) [1].
        health_time_s : alpha2 = health_time_s * alpha4 / theta_ref^2 (and alpha3 likewise
                     with R_ref): a relative increase eps of theta (R) during the charge
                     costs as much as 2 eps health_time_s seconds of charging.
        """
        theta_ref = DEFAULT_MODEL.theta0 if theta_ref is None else theta_ref
        R_ref = DEFAULT_MODEL.R0 if R_ref is None else R_ref
        alpha4 = alpha5 * I_design_A ** 2
        alpha1 = math.sqrt(alpha4 * alpha5) / (soc_miss * theta_ref)
        alpha2 = health_time_s * alpha4 / theta_ref ** 2
        alpha3 = health_time_s * alpha4 / R_ref ** 2
        return cls(alpha1, alpha2, alpha3, alpha4, alpha5)

    @classmethod
    def for_model(cls, model: CellModel, I_design_c_rate: float = DESIGN_C_RATE,
                  soc_miss: float = 1e-3, health_time_s: float = 1e5) -> "LQWeights":
        """The default weights for ``model``'s cell: design current ``I_design_c_rate`` C
        (never above the cell's charging current limit), theta and R references from the
        cell (so that alpha1..alpha3 scale with its capacity and resistance)."""
        I_design = min(I_design_c_rate * model.one_C, model.I_charge_max)
        return cls.from_targets(I_design, soc_miss=soc_miss, theta_ref=model.theta0,
                                R_ref=model.R0, health_time_s=health_time_s)

    @property
    def S_bar(self) -> np.ndarray:
        """Terminal weight of Eq. (14): diag(alpha1, 0, alpha2, alpha3)."""
        return np.diag([self.alpha1, 0.0, self.alpha2, self.alpha3])

    @property
    def Q1_matrix(self) -> np.ndarray:
        return np.asarray(self.Q1, dtype=float)

    @property
    def design_current(self) -> float:
        """sqrt(alpha4/alpha5) [A], the constant optimal current of the scalar problem."""
        return math.sqrt(self.alpha4 / self.alpha5)


#: Default weights: design current 1.45C (1.58 A), terminal miss 0.1 % SOC, health time
#: 1e5 s: alpha1 = 6.19e6, alpha2 = 3.83e12 C^2, alpha3 = 3.99e8 1/Ohm^2, alpha4 = 2.494,
#: alpha5 = 1 (1/(A^2 s)). On the plant FMU the 0.65 -> 0.9 charge takes 620 s, between
#: 2C (450 s) and 1C (900 s) CC; 0.6 -> 0.98 takes 937 s (tested in closed loop).
DEFAULT_WEIGHTS = LQWeights.for_model(DEFAULT_MODEL)


# ----------------------------------------------------------------------------------------
# the backward sweep
# ----------------------------------------------------------------------------------------
def solve_lq_backward(A, B, D, Q, r, S_f, taus, rtol=1e-10, atol=1e-12, dense=False):
    """Integrate Eqs. (16)-(17) (and n) backward from t_f, i.e. forward in time-to-go.

    A (n,n), B (n,), D (n,m), Q (n,n), r > 0 (the scalar control weight alpha5), S_f (n,n);
    ``taus``: increasing time-to-go values [s] starting at 0. Returns (S, Phi, N) with
    shapes (k,n,n), (k,n,m), (k,m,m) such that M(tau) = Phi(tau) d and
    n(tau) = alpha4 tau - d' N(tau) d. With ``dense=True`` a 4th element is returned:
    a function tau -> (S, Phi, N) from the solver's dense output.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1)
    D = np.asarray(D, float)
    n, m = A.shape[0], D.shape[1]
    BBr = np.outer(B, B) / r
    ns, nphi = n * n, n * m

    def rhs(_tau, z):
        S = z[:ns].reshape(n, n)
        Phi = z[ns:ns + nphi].reshape(n, m)
        SB = S @ BBr
        dS = S @ A + A.T @ S - SB @ S + Q  # Eq. (16)
        dPhi = (A.T - SB) @ Phi - S @ D  # Eq. (17), M = Phi d
        PB = Phi.T @ B
        dN = np.outer(PB, PB) / r + Phi.T @ D + D.T @ Phi
        return np.concatenate([dS.ravel(), dPhi.ravel(), dN.ravel()])

    z0 = np.concatenate([np.asarray(S_f, float).ravel(), np.zeros(nphi), np.zeros(m * m)])
    taus = np.asarray(taus, float)
    # Explicit 8th-order Runge-Kutta: after the first seconds the stiffest mode of the
    # sweep, -2 theta^2 S11/alpha5, decays like 1/tau, so explicit steps grow with tau.
    sol = solve_ivp(rhs, (0.0, float(taus[-1])), z0, t_eval=taus, method="DOP853",
                    rtol=rtol, atol=atol, dense_output=dense)
    if not sol.success:  # pragma: no cover - numerical failure is reported, not hidden
        raise RuntimeError(f"Riccati sweep failed: {sol.message}")
    Z = sol.y.T
    S = Z[:, :ns].reshape(-1, n, n)
    S = 0.5 * (S + np.transpose(S, (0, 2, 1)))
    Phi = Z[:, ns:ns + nphi].reshape(-1, n, m)
    N = Z[:, ns + nphi:].reshape(-1, m, m)
    N = 0.5 * (N + np.transpose(N, (0, 2, 1)))
    if not dense:
        return S, Phi, N

    def at(tau: float):
        z = sol.sol(tau)
        S1 = z[:ns].reshape(n, n)
        return 0.5 * (S1 + S1.T), z[ns:ns + nphi].reshape(n, m), z[ns + nphi:].reshape(m, m)

    return S, Phi, N, at


class LQDesign:
    """Eqs. (10)-(18) for the controller's model and identified aging coefficients.

    All matrices are in SI units; internally the sweep runs on the scaled state
    z = x / [1, 1 V, theta0, R0] for conditioning, results are returned in x units.
    """

    def __init__(self, model: CellModel = DEFAULT_MODEL,
                 aging: AgingCoefficients = AgingCoefficients(),
                 weights: LQWeights | None = None):
        self.m = model
        self.aging = aging
        self.w = LQWeights.for_model(model) if weights is None else weights
        self.scale = np.array([1.0, 1.0, model.theta0, model.R0])

    # --- Eqs. (11), (12), (15) ------------------------------------------------------
    def A(self) -> np.ndarray:
        kt, kr = self.aging.K_theta, self.aging.K_R
        A = np.zeros((N_X, N_X))
        A[1, 1] = -1.0 / self.m.tau_RC  # Eq. (11)
        A[2, 0], A[2, 2] = kt[1], kt[0]
        A[3, 0], A[3, 3] = kr[1], kr[0]
        return A

    def B(self, theta_i: float) -> np.ndarray:
        """B_i = G(x)|theta = theta_i, Eqs. (12), (15)."""
        kt, kr = self.aging.K_theta, self.aging.K_R
        return np.array([-theta_i, 1.0 / self.m.C1, kt[3], kr[3]])

    def D(self) -> np.ndarray:
        """Eq. (12): columns for d = [SOC_r, T, DOD]."""
        kt, kr = self.aging.K_theta, self.aging.K_R
        D = np.zeros((N_X, N_D))
        D[2] = [kt[1], kt[2], kt[4]]
        D[3] = [kr[1], kr[2], kr[4]]
        return D

    @staticmethod
    def d_vector(soc_r: float, T: float, dod: float) -> np.ndarray:
        return np.array([soc_r, T, dod], dtype=float)

    # --- the sweep --------------------------------------------------------------------
    def sweep(self, theta_i: float, taus, dense: bool = False):
        """(S, Phi, N) at time-to-go ``taus`` in x units (see :func:`solve_lq_backward`);
        with ``dense`` also a function tau -> (S, Phi, N)."""
        sc = self.scale
        A_z = self.A() * sc[None, :] / sc[:, None]
        B_z = self.B(theta_i) / sc
        D_z = self.D() / sc[:, None]
        Q_z = self.w.Q1_matrix * np.outer(sc, sc)
        S_fz = self.w.S_bar * np.outer(sc, sc)
        out = solve_lq_backward(A_z, B_z, D_z, Q_z, self.w.alpha5, S_fz, taus, dense=dense)
        S = out[0] / np.outer(sc, sc)[None]
        Phi = out[1] / sc[None, :, None]
        if not dense:
            return S, Phi, out[2]
        at_z = out[3]

        def at(tau: float):
            S1, P1, N1 = at_z(tau)
            return S1 / np.outer(sc, sc), P1 / sc[:, None], N1

        return S, Phi, out[2], at

    def gains(self, theta_i: float, S, Phi, d) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (18): K1 (k,4) [A per unit of x], K2 (k,) [A] from a sweep."""
        B = self.B(theta_i)
        K1 = np.einsum("j,kji->ki", B, S) / self.w.alpha5
        K2 = np.einsum("j,kjm,m->k", B, Phi, np.asarray(d, float)) / self.w.alpha5
        return K1, K2

    def cost_to_go(self, S, Phi, N, taus, x, d) -> np.ndarray:
        """V(x, tau) = x'S x - 2 (Phi d)'x + alpha4 tau - d'N d for each tau."""
        x = np.asarray(x, float)
        d = np.asarray(d, float)
        return (np.einsum("i,kij,j->k", x, S, x) - 2.0 * np.einsum("kim,m,i->k", Phi, d, x)
                + self.w.alpha4 * np.asarray(taus) - np.einsum("m,kmn,n->k", d, N, d))

    def gains_at(self, theta_i: float, d, tau: float):
        """K1 (4,), K2 [A] by a direct sweep to one time-to-go (reference for tables)."""
        taus = np.array([0.0, tau]) if tau > 0.0 else np.array([0.0, 1e-9])
        S, Phi, _ = self.sweep(theta_i, taus)
        K1, K2 = self.gains(theta_i, S[-1:], Phi[-1:], d)
        return K1[0], float(K2[0])

    def optimal_final_time(self, x0, theta_i: float, d, tau_max: float = 2e4):
        """Free final time: t_f* = argmin_tau V(x0, tau) by bounded Brent on a dense sweep.

        Returns (t_f* [s], V* [J_u]). t_f* = 0 when charging is not worth it (|x1| below
        the terminal miss).
        """
        taus = np.concatenate([[0.0], np.geomspace(1e-2, tau_max, 400)])
        S, Phi, N, at = self.sweep(theta_i, taus, dense=True)
        J = self.cost_to_go(S, Phi, N, taus, x0, d)
        k = int(np.argmin(J))
        if k == 0:
            return 0.0, float(J[0])
        lo, hi = taus[max(k - 1, 0)], taus[min(k + 1, len(taus) - 1)]

        def f(tau):
            S1, P1, N1 = at(tau)
            return float(self.cost_to_go(S1[None], P1[None], N1[None], [tau], x0, d)[0])

        r = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4})
        return float(r.x), float(r.fun)

    def hamiltonian(self, theta_i: float, x, u: float, lam, d) -> float:
        """H(x, u, lambda) = alpha4 + x'Q1 x + alpha5 u^2 + lambda'(A x + B_i u + D d) [J_u/s]."""
        x = np.asarray(x, float)
        xdot = self.A() @ x + self.B(theta_i) * u + self.D() @ np.asarray(d, float)
        return float(self.w.alpha4 + x @ self.w.Q1_matrix @ x + self.w.alpha5 * u * u
                     + np.asarray(lam, float) @ xdot)


# ----------------------------------------------------------------------------------------
# gain table (offline) and its cheap online slice
# ----------------------------------------------------------------------------------------
def _uniform_index(x: float, x0: float, inv_h: float, n: int) -> tuple[int, float]:
    """Cell index k and weight w in [0, 1] of x on a uniform grid x0 + k/inv_h (clamped)."""
    s = (x - x0) * inv_h
    if s != s:
        raise ValueError(f"gain table: no index on its uniform grid for {x!r}")
    if s <= 0.0:
        return 0, 0.0
    k = int(s)
    if k >= n - 1:
        return n - 2, 1.0
    return k, s - k


def _axis_weights(grid: np.ndarray, x: float) -> tuple[int, float]:
    """Cell index and weight of x on an increasing (any spacing) grid, clamped."""
    if len(grid) == 1:
        return 0, 0.0
    x = min(max(x, grid[0]), grid[-1])
    k = int(np.searchsorted(grid, x, side="right") - 1)
    k = min(max(k, 0), len(grid) - 2)
    return k, float((x - grid[k]) / (grid[k + 1] - grid[k]))


class GainTable:
    """K1, K2 of Eq. (18) precomputed on a grid over (theta, DOD, SOC_r, T, time-to-go).

    * K1 depends on theta and tau only (Eq. (16) has no d): array (n_theta, n_tau, 4).
    * K2 on all five: array (n_theta, n_dod, n_socr, n_T, n_tau); it is affine in
      (SOC_r, T, DOD) (see the module docstring), so multilinear interpolation along those
      axes is exact and 2-3 points each suffice.
    * theta is on a uniform grid; tau on a log-uniform grid tau_k = tau_c (e^{k h} - 1)
      with tau_c = alpha5/(alpha1 theta0^2), the time scale on which S11 falls from
      alpha1, so that linear interpolation in log(1 + tau/tau_c) is accurate at all tau.
    * For the free-final-time planner the table also keeps S (n_theta, n_tau, 4, 4),
      Phi (n_theta, n_tau, 4, 3) and N (n_theta, n_tau, 3, 3).
    """

    def __init__(self, design: LQDesign, theta_grid=None, dod_grid=(0.0, 0.5, 1.0),
                 soc_r_grid=(0.8, 0.9, 1.0), T_grid=None,
                 n_tau: int = 161, tau_max: float = 2.0e4):
        self.design = design
        th0 = design.m.theta0
        if T_grid is None:
            # K2 is affine in T (exact interpolation): 3 points spanning the cell's
            # ambient +- 35 K cover every temperature a charge can see
            T_a = design.m.T_ambient
            T_grid = (T_a - 35.0, T_a, T_a + 35.0)
        if theta_grid is None:
            theta_grid = np.linspace(0.95 * th0, 1.40 * th0, 10)
        self.theta = np.asarray(theta_grid, float)
        dth = np.diff(self.theta)
        if len(self.theta) < 2 or not np.allclose(dth, dth[0], rtol=1e-9, atol=0.0):
            raise ValueError("theta_grid must be uniform with at least 2 points")
        self.dod = np.asarray(dod_grid, float)
        self.soc_r = np.asarray(soc_r_grid, float)
        self.T = np.asarray(T_grid, float)
        if len(self.T) > 1:
            dT = np.diff(self.T)
            if not np.allclose(dT, dT[0]):
                raise ValueError("T_grid of the gain table must be uniform")
        self._slice_cache: dict = {}
        w = design.w
        self.tau_c = w.alpha5 / (w.alpha1 * th0 ** 2)
        self.h_tau = math.log1p(tau_max / self.tau_c) / (n_tau - 1)
        self.tau = self.tau_c * np.expm1(self.h_tau * np.arange(n_tau))
        self.tau[-1] = tau_max
        nth = len(self.theta)
        self.S = np.empty((nth, n_tau, N_X, N_X))
        self.Phi = np.empty((nth, n_tau, N_X, N_D))
        self.N = np.empty((nth, n_tau, N_D, N_D))
        self.K1 = np.empty((nth, n_tau, N_X))
        self.K2 = np.empty((nth, len(self.dod), len(self.soc_r), len(self.T), n_tau))
        for i, th in enumerate(self.theta):
            S, Phi, N = design.sweep(th, self.tau)
            self.S[i], self.Phi[i], self.N[i] = S, Phi, N
            B = design.B(th)
            self.K1[i] = np.einsum("j,kji->ki", B, S) / w.alpha5  # Eq. (18)
            G = np.einsum("j,kjm->km", B, Phi) / w.alpha5  # K2 = G d
            for a, dod in enumerate(self.dod):
                for b, sr in enumerate(self.soc_r):
                    for c, T in enumerate(self.T):
                        self.K2[i, a, b, c] = G @ np.array([sr, T, dod])

    # --- reference (numpy) interpolation, used by tests and slices ---------------------
    def tau_index(self, tau: float) -> tuple[int, float]:
        s = math.log1p(max(tau, 0.0) / self.tau_c) / self.h_tau
        n = len(self.tau)
        if s >= n - 1:
            return n - 2, 1.0
        k = int(s)
        return k, s - k

    def theta_index(self, theta: float) -> tuple[int, float]:
        return _axis_weights(self.theta, theta)

    def lookup(self, theta: float, dod: float, soc_r: float, T: float, tau: float):
        """Multilinear interpolation of (K1 (4,), K2) at one point."""
        i, wi = self.theta_index(theta)
        k, wk = self.tau_index(tau)
        K1 = 0.0
        for di, wd in ((0, 1 - wi), (1, wi)):
            for dk, wt in ((0, 1 - wk), (1, wk)):
                K1 = K1 + wd * wt * self.K1[i + di, k + dk]
        idx, wts = [(i, wi)], []
        for grid, x in ((self.dod, dod), (self.soc_r, soc_r), (self.T, T)):
            idx.append(_axis_weights(grid, x))
        idx.append((k, wk))
        K2 = 0.0
        for corner in range(32):
            wgt, sel = 1.0, []
            for ax, (c0, w0) in enumerate(idx):
                bit = (corner >> ax) & 1
                n_ax = self.K2.shape[ax]
                if n_ax == 1:
                    if bit:
                        wgt = 0.0
                    sel.append(0)
                    continue
                wgt *= w0 if bit else 1.0 - w0
                sel.append(c0 + bit)
            if wgt:
                K2 += wgt * self.K2[tuple(sel)]
        return np.asarray(K1), float(K2)

    def slice(self, theta: float, dod: float, soc_r: float) -> "GainSlice":
        return GainSlice(self, theta, dod, soc_r)

    def lattice_slice(self, theta: float, spacing: float, dod: float, soc_r: float) -> "GainSlice":
        """The slice at theta rounded to a lattice of ``spacing`` [1/C], cached on the table
        (shared by every charger using it: a jittering estimate builds each slice once)."""
        q = round(theta / spacing)
        key = (q, spacing, dod, soc_r)
        sl = self._slice_cache.get(key)
        if sl is None:
            if len(self._slice_cache) > 4096:
                self._slice_cache.clear()
            sl = self._slice_cache[key] = GainSlice(self, q * spacing, dod, soc_r)
        return sl


class GainSlice(Typed):
    """The gain table at fixed (theta, DOD, SOC_r), as plain lists for the hot path.

    ``gains(T, tau)`` interpolates bilinearly over (T, log-tau) with float arithmetic
    only; ``plan(x)`` is the free-final-time planner argmin_tau V(x, tau) (numpy, called
    at a slow rate).
    """

    def __init__(self, table: GainTable, theta: float, dod: float, soc_r: float):
        self.table = table
        self.theta, self.dod, self.soc_r = theta, dod, soc_r
        i, wi = table.theta_index(theta)
        lerp = lambda arr: (1.0 - wi) * arr[i] + wi * arr[i + 1]  # noqa: E731
        K1 = lerp(table.K1)  # (n_tau, 4)
        K2 = lerp(table.K2)  # (n_dod, n_socr, n_T, n_tau)
        for grid, x in ((table.dod, dod), (table.soc_r, soc_r)):
            if len(grid) > 1:
                c, w = _axis_weights(grid, x)
                K2 = (1.0 - w) * K2[c] + w * K2[c + 1]
            else:
                K2 = K2[0]
        # K2 now (n_T, n_tau); T axis must be uniform for the cheap index
        self.nT = len(table.T)
        if self.nT > 1:  # uniform (checked by the table)
            self.T0, self.inv_hT = float(table.T[0]), 1.0 / float(table.T[1] - table.T[0])
        self.n_tau = len(table.tau)
        self.inv_h_tau = 1.0 / table.h_tau
        self.tau_c = table.tau_c
        self.k1 = [tuple(row) for row in np.asarray(K1, float).tolist()]
        self.k2 = np.asarray(K2, float).tolist()
        self.k2_zero = not np.any(K2)
        # planner arrays: V(x, tau) = x'S x - 2 (Phi d)'x + alpha4 tau - d'N d with
        # d = [SOC_r, T, DOD], split into the parts constant and linear/quadratic in T
        S = lerp(table.S)
        Phi = lerp(table.Phi)
        N = lerp(table.N)
        n = len(table.tau)
        self._S16 = S.reshape(n, N_X * N_X)
        self._Phi0 = Phi[:, :, 0] * soc_r + Phi[:, :, 2] * dod  # (n, 4)
        self._PhiT = Phi[:, :, 1].copy()
        d0 = np.array([soc_r, 0.0, dod])
        e1 = np.array([0.0, 1.0, 0.0])
        self._c0 = table.design.w.alpha4 * table.tau - np.einsum("m,kmn,n->k", d0, N, d0)
        self._c1 = -2.0 * np.einsum("m,kmn,n->k", d0, N, e1)
        self._c2 = -N[:, 1, 1].copy()

    def gains(self, T: float, tau: float):
        """(k1 tuple(4), K2) at temperature T [K] and time-to-go tau [s]."""
        s = math.log1p(tau / self.tau_c) * self.inv_h_tau if tau > 0.0 else 0.0
        n = self.n_tau
        if s >= n - 1:
            k, w = n - 2, 1.0
        else:
            k = int(s)
            w = s - k
        a, b = self.k1[k], self.k1[k + 1]
        w0 = 1.0 - w
        k1 = (w0 * a[0] + w * b[0], w0 * a[1] + w * b[1], w0 * a[2] + w * b[2],
              w0 * a[3] + w * b[3])
        if self.k2_zero:  # no aging coefficients: M = 0, K2 = 0 (Eq. (17))
            K2 = 0.0
        elif self.nT > 1:
            j, v = _uniform_index(T, self.T0, self.inv_hT, self.nT)
            r0, r1 = self.k2[j], self.k2[j + 1]
            c00, c01, c10, c11 = r0[k], r0[k + 1], r1[k], r1[k + 1]  # C doubles (lq.pxd)
            K2 = (1.0 - v) * (w0 * c00 + w * c01) + v * (w0 * c10 + w * c11)
        else:
            r0 = self.k2[0]
            c00, c01 = r0[k], r0[k + 1]
            K2 = w0 * c00 + w * c01
        return k1, K2

    def plan(self, x, T: float) -> float:
        """Free final time from state x: argmin over tau of V(x, tau) [s] (0: stop)."""
        x = np.asarray(x, float)
        tau = self.table.tau
        J = (self._S16 @ np.outer(x, x).ravel() - 2.0 * ((self._Phi0 + T * self._PhiT) @ x)
             + self._c0 + T * (self._c1 + T * self._c2))
        k = int(np.argmin(J))
        if k == 0:
            return 0.0
        if k == len(tau) - 1:
            return float(tau[-1])
        # parabola through (k-1, k, k+1) in the log-tau index
        jm, j0, jp = J[k - 1], J[k], J[k + 1]
        den = jm - 2.0 * j0 + jp
        off = 0.5 * (jm - jp) / den if den > 0.0 else 0.0
        s = (k + off) / self.inv_h_tau
        return float(self.tau_c * math.expm1(s))


# ----------------------------------------------------------------------------------------
# the Mode 1 block
# ----------------------------------------------------------------------------------------
class LQCharger(Typed, Block):
    """Mode 1: health-adaptive LQ fast charging with gain scheduling and charger limits.

    Inputs: ``I`` [A] (applied current, the one V_t was measured with), ``V_t`` [V],
    ``T`` [K], estimates ``SOC_hat`` [1], ``V_c_hat`` [V], ``theta_hat`` [1/C],
    ``R_hat`` [Ohm]. Outputs: ``I_cmd`` [A] (< 0 charging), ``T_inf_cmd`` [K] (nominal
    coolant), ``tau_go`` [s] (time to go used for the gains), ``done`` (1 once SOC_r is
    reached; latched).

    Parameters
    ----------
    soc_r : target SOC [1].   dod : depth of discharge of the usage history [1].
    table : a prebuilt :class:`GainTable` (shared between runs; building one takes ~1 s).
    schedule : "time_to_go" (default; gains at t_f* - t, re-planned every
        ``replan_period`` s) or "frozen" (gains of the initial horizon held).
    soc_tol : stop when SOC_hat >= soc_r - soc_tol.
    cutoff_c_rate : stop when the voltage (CV) bound holds the current below this rate
        [C] (default C/20, the CC-CV baseline's cut-off): the cell is full whatever the
        SOC estimate says, so the charge ends instead of trickling on.
    replan_soc : re-plan t_f* at once when the estimator has corrected SOC_hat (beyond
        coulomb counting) by more than this since the last plan.
    theta_reslice : relative change of theta_hat that triggers a new table slice.
    """

    inputs = ("I", "V_t", "T", "SOC_hat", "V_c_hat", "theta_hat", "R_hat")
    outputs = ("I_cmd", "T_inf_cmd", "tau_go", "done")
    units = {"I": "A", "V_t": "V", "T": "K", "SOC_hat": "1", "V_c_hat": "V",
             "theta_hat": "1/C", "R_hat": "Ohm", "I_cmd": "A", "T_inf_cmd": "K",
             "tau_go": "s", "done": "1"}
    #: every input but I acts at the same tick (I: see :class:`StateEstimator`)
    feedthrough = ("V_t", "T", "SOC_hat", "V_c_hat", "theta_hat", "R_hat")

    def __init__(self, name: str = "lq", soc_r: float = 0.98, dod: float = 0.5,
                 table: GainTable | None = None, design: LQDesign | None = None,
                 model: CellModel = DEFAULT_MODEL, period: float = 1.0,
                 schedule: str = "time_to_go", replan_period: float = 60.0,
                 soc_tol: float = 5e-4, theta_reslice: float = 1e-3, replan_soc: float = 5e-3,
                 T_inf_nominal: float | None = None, limiter: CurrentLimiter | None = None,
                 cutoff_c_rate: float = 0.05):
        super().__init__(name, period)
        if schedule not in ("time_to_go", "frozen"):
            raise ValueError(f"schedule must be 'time_to_go' or 'frozen', got {schedule!r}")
        if table is None:
            table = GainTable(design or LQDesign(model))
        self.table = table
        self.m = model
        self.soc_r, self.dod = soc_r, dod
        self.schedule = schedule
        self.replan_period = replan_period
        self.soc_tol = soc_tol
        self.replan_soc = replan_soc
        self.theta_reslice = theta_reslice * model.theta0
        self.T_inf_nominal = model.T_ambient if T_inf_nominal is None else T_inf_nominal
        self.limiter = limiter or CurrentLimiter(model, dt=1.0 if period is None else period)
        self.I_cut = cutoff_c_rate * model.one_C
        self.I_star = table.design.w.design_current
        th = table.theta
        self.theta_lo, self.theta_hi = float(th[0]), float(th[-1])
        self.initial_outputs = (0.0, self.T_inf_nominal, 0.0, 0.0)
        self.reset()

    def reset(self):
        self.done = False
        self.slice = None  # the GainSlice of the last step
        self.t_plan = -_INF
        self.tf_plan = 0.0
        self.tau_go = 0.0
        self.I_lq = 0.0
        self._offset = 0.0  # in-force minus new-plan current at the last re-plan [A]
        self._planned = False  # a plan of this charge has been made
        self._soc_last = _NAN
        self._drift = 0.0
        self.limiter.reset()

    def start(self, t0, u):
        self.reset()
        return self.initial_outputs

    def set_target(self, soc_r: float, dod: float | None = None):
        """New charge target (and DOD); re-slices and re-plans at the next step."""
        self.soc_r = soc_r
        if dod is not None:
            self.dod = dod
        self.reset()

    def command(self, t, I, V_t, T, soc, v_c, theta, R, dt: float = 1.0) -> float:
        """The limited LQ current [A] for the next step (also used by the stack)."""
        if self.done:
            return 0.0
        x1 = soc - self.soc_r
        if x1 >= -self.soc_tol:
            self.done = True
            self.tau_go = 0.0
            return 0.0
        # SOC corrections by the estimator beyond coulomb counting since the last plan:
        # re-plan when they exceed replan_soc (the schedule assumed the old SOC)
        soc_last = self._soc_last
        if soc_last == soc_last:
            self._drift += soc - (soc_last + (-theta * I * dt))
            if abs(self._drift) > self.replan_soc:
                self.t_plan = -_INF
        self._soc_last = soc
        th = self.theta_lo if theta < self.theta_lo else (
            self.theta_hi if theta > self.theta_hi else theta)
        sl = self.slice
        if sl is None or abs(th - sl.theta) > self.theta_reslice:
            # slices on a theta lattice of spacing theta_reslice, cached on the table
            sl = self.table.lattice_slice(th, self.theta_reslice, self.dod, self.soc_r)
            if self.slice is None:
                self.t_plan = -_INF  # first slice of this charge: plan now
            self.slice = sl
        replanned = False
        if self.schedule == "time_to_go":
            tau = self.tf_plan - (t - self.t_plan)
            if t - self.t_plan >= self.replan_period or tau <= 0.0 < self.tf_plan:
                # re-plan every replan_period, and at once when the plan has run out
                # short of the target (tau = 0 would command the terminal-gain current)
                replanned = self._planned  # a command of this charge is in force
                self._planned = True
                tau = self.tf_plan = sl.plan((x1, v_c, theta, R), T)
                self.t_plan = t
                self._drift = 0.0
            if tau < 0.0:
                tau = 0.0
        else:
            if self.t_plan == -_INF:
                self.tf_plan = sl.plan((x1, v_c, theta, R), T)
                self.t_plan = t
            tau = self.tf_plan
        self.tau_go = tau
        k1, K2 = sl.gains(T, tau)
        i_lq = -(k1[0] * x1 + k1[1] * v_c + k1[2] * theta + k1[3] * R) + K2  # Eq. (18)
        if i_lq < -self.I_star:
            # the optimum is the constant current sqrt(alpha4/alpha5) outside the terminal
            # miss (module docstring); more only comes from gains taken at a time to go
            # that does not match the state (an SOC estimate corrected after the plan):
            # K1 ~ theta alpha1/alpha5 at tau -> 0 amplifies such a mismatch into a
            # current kick, and a re-plan takes it back (chatter on a foreign plant)
            i_lq = -self.I_star
        if replanned:
            # continue from the command in force (module docstring)
            self._offset = self.I_lq - i_lq
        if self._offset != 0.0:
            ramp = 1.0 - (t - self.t_plan) / self.replan_period
            if ramp > 0.0:
                i_lq += self._offset * ramp
                if i_lq < -self.I_star:
                    i_lq = -self.I_star
            else:
                self._offset = 0.0
        self.I_lq = i_lq
        lim = self.limiter
        lo = lim.charge_bound(I, V_t, T, soc, v_c, theta, R)
        if lo > i_lq:
            cmd = lo
            if lim.cv and -lim.i_hold < self.I_cut:
                # CV phase tapered to the cut-off: full (on the measured voltage; the
                # limiter's bound without its trend part, which noise can dip)
                self.done = True
                self.tau_go = 0.0
                return 0.0
        else:
            cmd = i_lq
        return cmd if cmd < 0.0 else 0.0

    def step(self, t, dt, u):
        cmd = self.command(t, u[0], u[1], u[2], u[3], u[4], u[5], u[6], dt)
        return (cmd, self.T_inf_nominal, self.tau_go, 1.0 if self.done else 0.0)
