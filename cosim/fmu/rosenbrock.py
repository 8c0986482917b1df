"""A linearly implicit (Rosenbrock) step for stiff Model Exchange FMUs: RODAS3.

RODAS3 (Sandu, Verwer, Blom, Spee, Carmichael, Potra, "Benchmarking stiff ODE solvers
for atmospheric chemistry problems II: Rosenbrock solvers", Atmos. Environ. 31 (1997)
3459-3472, the method RODAS3 there) is a 4-stage Rosenbrock method of order 3 with an embedded method of order 2,
L-stable (R(inf) = 0) and stiffly accurate. It is written in the transformed form of
Hairer & Wanner, *Solving Ordinary Differential Equations II*, Sec. IV.7, Eq. (7.4'):
with W = I / (h gamma) - J,

    W k_i = f(t + alpha_i h, x + sum_j a_ij k_j) + sum_j (c_ij / h) k_j + h gamma_i df/dt,
    x_new = x + sum_i m_i k_i,    error estimate = sum_i e_i k_i.

The order conditions hold only for the exact Jacobian J = df/dx at the step's start
(a Rosenbrock method is not a W-method): the Jacobian is evaluated once per start
point, by forward differences of the FMU derivatives (one column per state), and kept
across rejected attempts from the same point, where it is still exact. The
perturbation of state j is the increment of SUNDIALS CVODE's difference-quotient
Jacobian (Hindmarsh et al., CVODE documentation, "difference quotient Jacobian
approximation"): max(sqrt(eps) |x_j|, min_inc * s_j), with s_j = rtol |x_j| + atol
nominal_j the state's error scale and min_inc = 1000 |h| eps n ||f||_s: relative to
the state, and, for a state near zero, just large enough that the rounding error of
f makes a Jacobian error far below 1 / h, the scale W is sensitive to. A perturbation
scaled by the nominal alone is not enough: Robertson's y2 falls to 1e-10 against its
nominal 1e-2, the perturbation would exceed the state, and the O(delta) error of the
quadratic term would shift the slow eigenvalue (a near-cancellation in det J) by
100 %; df/dt likewise (non-autonomous FMUs: inputs held,
time-dependent sources). tests/test_fmu_stiff.py checks the coefficients: order 3,
R(-inf) = 0, |R(z)| <= 1 on the left half-plane. Linear algebra: LAPACK getrf/getrs through scipy.
"""
from __future__ import annotations

import math

import logging

import numpy as np
from scipy.linalg import lapack

log = logging.getLogger("cosim.fmu")

__all__ = ["RosenbrockStep", "ERROR_EXPONENT", "column_groups"]

# RODAS3, transformed coefficients (Sandu et al. 1997): a_21 = alpha_2 = 0, so
# stage 2 reuses f(t, x); m = (a_41, a_42, a_43, 1) (stiffly accurate); e = (0, 0, 0, 1).
_GAMMA = 0.5
_A31, _A41, _A43 = 2.0, 2.0, 1.0  # a_32 = a_42 = 0
_C21, _C31, _C32, _C41, _C42, _C43 = 4.0, 1.0, -1.0, 1.0, -1.0, -8.0 / 3.0
_GAMMA_T = (0.5, 1.5)  # gamma_1, gamma_2 (gamma_3 = gamma_4 = 0); alpha_3 = alpha_4 = 1
#: the error estimate is O(h^3): step size factor (1 / err) ** (1/3)
ERROR_EXPONENT = 1.0 / 3.0

_EPS = float(np.finfo(float).eps)
_SQRT_EPS = math.sqrt(_EPS)


#: a directional derivative agrees with the finite-difference column when their
#: difference is below this fraction of the column's largest entry: far above the
#: difference error (~ sqrt(eps) relative, 1.5e-8, up to the curvature term), far below
#: what a wrong derivative (a missing term, a sign) gives
JVP_AGREEMENT = 1e-3


def _columns_agree(J: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per column: |J - ref| <= JVP_AGREEMENT * max |ref| of the column (a zero column
    must be matched to 1e-300)."""
    scale = np.max(np.abs(ref), axis=0)
    diff = np.max(np.abs(J - ref), axis=0)
    return diff <= JVP_AGREEMENT * np.maximum(scale, 1e-300)


def column_groups(pattern: np.ndarray) -> list[np.ndarray]:
    """Greedy grouping of the Jacobian's columns so that no two columns of a group have
    a non-zero in the same row (Curtis, Powell & Reid, J. Inst. Maths Applics 13 (1974)
    117-119): each group is one finite-difference derivative call. ``pattern``: (n, n)
    bool, pattern[i, j] = derivative i depends on state j. A tridiagonal pattern gives 3
    groups whatever n."""
    n = pattern.shape[1]
    groups: list[list[int]] = []
    covered: list[np.ndarray] = []  # rows already touched by each group
    for j in range(n):
        rows = pattern[:, j]
        for g, cov in zip(groups, covered):
            if not np.any(cov & rows):
                g.append(j)
                cov |= rows
                break
        else:
            groups.append([j])
            covered.append(rows.copy())
    return [np.array(g, dtype=np.intp) for g in groups]


class RosenbrockStep:
    """RODAS3 steps of x' = f(t, x) for ``n`` states.

    ``rhs(t, x, out)`` writes f(t, x) [state units per second] into ``out``;
    ``sparsity`` (optional, (n, n) bool): which states each derivative depends on (the
    FMU's ModelStructure); columns are then perturbed in groups (:func:`column_groups`);
    ``jvp`` (optional): the FMU's directional derivatives, used for J while they agree
    with finite differences (checked at the 1st, 2nd, 4th, ... Jacobian, see
    :meth:`_check_exact`); ``name`` labels the log line;
    ``rtol``, ``atol`` and ``nominal`` (array of n, read at each Jacobian: atol times
    nominal is each state's absolute tolerance) scale the Jacobian's perturbations
    (see the module docstring). Call
    :meth:`new_point` whenever the start point (t, x) changes (accepted step, event):
    the Jacobian is then evaluated on the next :meth:`step`.
    """

    def __init__(self, rhs, n: int, nominal: np.ndarray, rtol: float, atol: float,
                 sparsity: np.ndarray | None = None, jvp=None, name: str = "fmu"):
        self.rhs = rhs
        self.n = n
        self.name = name
        #: jvp(t, x, seed, out): the FMU's directional derivative J seed, or None;
        #: jvp_checked: None until compared with finite differences, then True/False
        self.jvp = jvp
        self.jvp_checked: bool | None = None
        self._n_exact = 0
        # columns perturbed together (Curtis, Powell & Reid 1974): states no derivative
        # depends on jointly share one derivative call; None = one call per state
        self.groups = column_groups(sparsity) if sparsity is not None else None
        if self.groups is not None and len(self.groups) >= n:
            self.groups = None  # no saving: the dense loop
        self._rows = (None if self.groups is None
                      else [np.flatnonzero(sparsity[:, j]) for j in range(n)])
        self.nominal = nominal
        self.rtol, self.atol = rtol, atol
        self.n_jac = 0  # Jacobian evaluations (each n + 1, or groups + 1, derivative calls)
        self._J = np.zeros((n, n))
        self._ft = np.zeros(n)
        self._fp = np.zeros(n)
        self._f3 = np.zeros(n)
        self._f4 = np.zeros(n)
        self._fresh = False

    def new_point(self) -> None:
        self._fresh = False

    def _jacobian(self, t: float, x: np.ndarray, f0: np.ndarray, h: float) -> None:
        """J = df/dx (the FMU's directional derivatives, or forward differences:
        increments in the module docstring), df/dt by a forward difference with the
        step sqrt(eps) * max(|t|, 1 s)."""
        J, fp = self._J, self._fp
        if self.jvp is not None and self.jvp_checked is not False:
            self._exact_columns(t, x, J)
            self._n_exact += 1
            # checked against differences at the 1st, 2nd, 4th, 8th, ... Jacobian: one
            # point can hide a wrong derivative (a missing term that vanishes there)
            if (self._n_exact & (self._n_exact - 1)) == 0:  # a power of two
                self.jvp_checked = self._check_exact(t, x, f0, h, J)
        else:
            self._difference_columns(t, x, f0, h, J)
        dt = _SQRT_EPS * max(abs(t), 1.0)
        dt = (t + dt) - t
        self.rhs(t + dt, x, fp)
        self._ft[:] = (fp - f0) / dt
        self.n_jac += 1
        self._fresh = True

    def _exact_columns(self, t, x, J) -> None:
        """J from jvp: one call per group of independent columns (or per column)."""
        n, seed, out = self.n, np.zeros(self.n), self._fp
        if self.groups is None:
            for j in range(n):
                seed[j] = 1.0
                self.jvp(t, x, seed, out)
                J[:, j] = out
                seed[j] = 0.0
            return
        J.fill(0.0)
        for cols in self.groups:
            seed[cols] = 1.0
            self.jvp(t, x, seed, out)
            for j in cols:
                rows = self._rows[j]
                J[rows, j] = out[rows]
            seed[cols] = 0.0

    def _increments(self, x, f0, h) -> np.ndarray:
        """Forward-difference increments of the states (module docstring)."""
        scale = self.rtol * np.abs(x) + self.atol * self.nominal
        fnorm = math.sqrt(float(np.mean((f0 / scale) ** 2))) if np.all(scale > 0) else 0.0
        min_inc = 1000.0 * abs(h) * _EPS * self.n * fnorm if fnorm > 0 else 1.0
        d = np.maximum(_SQRT_EPS * np.abs(x), min_inc * scale)
        return np.where(d > 0.0, d, _SQRT_EPS * self.nominal)

    def _difference_columns(self, t, x, f0, h, J, d=None) -> None:
        """J by forward differences with increments ``d`` (default :meth:`_increments`)."""
        fp = self._fp
        if d is None:
            d = self._increments(x, f0, h)
        xp = x.copy()
        if self.groups is None:
            for j in range(self.n):
                xp[j] = x[j] + d[j]
                dj = xp[j] - x[j]  # the perturbation actually represented
                self.rhs(t, xp, fp)
                J[:, j] = (fp - f0) / dj
                xp[j] = x[j]
            return
        J.fill(0.0)  # entries outside the declared pattern are structural zeros
        for cols in self.groups:
            xp[cols] = x[cols] + d[cols]
            dc = xp[cols] - x[cols]
            self.rhs(t, xp, fp)
            df = fp - f0
            for j, dj in zip(cols, dc):
                rows = self._rows[j]
                J[rows, j] = df[rows] / dj
            xp[cols] = x[cols]

    def _check_exact(self, t, x, f0, h, J) -> bool:
        """The FMU's Jacobian ``J`` against finite differences, column by column: with
        the step's increments and with sqrt(eps) max(|x|, nominal) (where one of them
        is spoilt by rounding, a tiny state or curvature, the other is not); a column
        agrees with either (:func:`_columns_agree`). False: ``J`` is replaced by the first."""
        fd1, fd2 = np.empty_like(J), np.empty_like(J)
        self._difference_columns(t, x, f0, h, fd1)
        self._difference_columns(t, x, f0, h, fd2,
                                 d=_SQRT_EPS * np.maximum(np.abs(x), self.nominal))
        ok = _columns_agree(J, fd1) | _columns_agree(J, fd2)
        if np.all(ok) and np.all(np.isfinite(J)):
            return True
        j = int(np.argmin(ok)) if not np.all(ok) else 0
        log.warning("%s: the FMU's directional derivatives disagree with finite differences "
                    "at t = %.9g s (state %d: %s against %s); the Jacobian is taken by finite "
                    "differences from here on", self.name, t, j, np.array2string(J[:, j], precision=4),
                    np.array2string(fd1[:, j], precision=4))
        J[:] = fd1
        return False

    def step(self, t: float, x: np.ndarray, h: float, f0: np.ndarray):
        """One RODAS3 step of h [s] from (t, x) with f0 = f(t, x); returns (x_new,
        error vector). Non-finite values (a singular W, an overflow) come back as
        non-finite x_new / error, for the caller to reject the step."""
        if not self._fresh:
            self._jacobian(t, x, f0, h)
        W = -self._J
        W.flat[:: self.n + 1] += 1.0 / (h * _GAMMA)  # the diagonal
        lu, piv, info = lapack.dgetrf(W, overwrite_a=True)
        if info != 0:  # exactly singular; non-finite entries show up in x_new
            bad = np.full(self.n, math.nan)
            return bad, bad
        ft = self._ft

        def solve(b):
            return lapack.dgetrs(lu, piv, b)[0]

        k1 = solve(f0 + (h * _GAMMA_T[0]) * ft)
        k2 = solve(f0 + (_C21 / h) * k1 + (h * _GAMMA_T[1]) * ft)
        x3 = x + _A31 * k1
        self.rhs(t + h, x3, self._f3)
        k3 = solve(self._f3 + (_C31 * k1 + _C32 * k2) / h)
        x4 = x + _A41 * k1 + _A43 * k3
        self.rhs(t + h, x4, self._f4)
        k4 = solve(self._f4 + (_C41 * k1 + _C42 * k2 + _C43 * k3) / h)
        return x4 + k4, k4
