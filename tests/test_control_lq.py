"""Mode 1 LQ design (Eqs. (10)-(18)): Riccati sweep, M equation, free final time, gain table."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from cosim.cell import AgingCoefficients
from cosim.control import DEFAULT_MODEL, GainTable, LQDesign, LQWeights, solve_lq_backward

M = DEFAULT_MODEL
TH0 = M.theta0

# "accelerated" aging coefficients (about 1e4 x a 20 %/year capacity fade) so that the
# theta/R rows, M and K2 are numerically significant in the tests
AGING = AgingCoefficients(K_theta=(1e-5, 5e-9, 2e-11, 1e-9, 3e-9),
                          K_R=(1e-5, 1e-7, 3e-10, 2e-8, 5e-8))


def test_riccati_long_horizon_tends_to_care_generic():
    """Eq. (16) integrated backward over a long horizon -> the stabilising ARE solution."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4)) * 0.3
    A[0, 0] = 0.5  # an unstable mode, controllable through B
    B = rng.normal(size=4)
    Q = np.diag([1.0, 0.5, 0.2, 2.0])
    r = 0.7
    S, _, _ = solve_lq_backward(A, B, np.zeros((4, 3)), Q, r, np.zeros((4, 4)),
                                np.array([0.0, 200.0]))
    P = solve_continuous_are(A, B[:, None], Q, np.array([[r]]))
    np.testing.assert_allclose(S[-1], P, rtol=1e-6, atol=1e-9)


def test_riccati_long_horizon_tends_to_care_battery_matrices():
    """The battery's A, B_i (Eqs. (11)-(12)) with a running weight Q1 > 0 (Eq. (14)) and
    an unstable aging mode (K_theta1 > 0) that the current can act on (K_theta4):
    stabilisable, so the long-horizon sweep tends to the ARE solution. The ARE is solved
    in the scaled state z = x / [1, 1 V, theta0, R0] (well conditioned) and mapped back."""
    aging = AgingCoefficients(K_theta=(2e-3, 5e-9, 2e-11, 1e-7, 3e-9),
                              K_R=(-1e-3, 1e-7, 3e-10, 2e-6, 5e-8))
    sc = np.array([1.0, 1.0, TH0, M.R0])
    Q1 = np.diag([1e3, 10.0, 1.0 / TH0 ** 2, 1.0 / M.R0 ** 2])
    w = LQWeights(1e6, 1e10, 1e5, 2.5, 1.0, Q1=tuple(map(tuple, Q1)))
    design = LQDesign(M, aging, w)
    A, B = design.A(), design.B(TH0)
    S, _, _ = design.sweep(TH0, np.array([0.0, 5e4]))
    A_z = A * sc[None, :] / sc[:, None]
    B_z = B / sc
    P_z = solve_continuous_are(A_z, B_z[:, None], Q1 * np.outer(sc, sc), np.array([[1.0]]))
    np.testing.assert_allclose(S[-1] * np.outer(sc, sc), P_z, rtol=1e-6,
                               atol=1e-9 * np.abs(P_z).max())


def test_riccati_scalar_closed_forms():
    """Scalar -S' = 2aS - b^2 S^2/r + q, S(t_f) = s_f: closed forms for q = 0 and q > 0."""
    a, b, r, sf = 0.0, -TH0, 1.0, 6e6
    taus = np.linspace(0.0, 3000.0, 31)
    S, _, _ = solve_lq_backward([[a]], [b], np.zeros((1, 1)), [[0.0]], r, [[sf]], taus)
    np.testing.assert_allclose(S[:, 0, 0], 1.0 / (1.0 / sf + b * b * taus / r), rtol=1e-8)
    # q > 0, a != 0: S(tau) = S+ + (S+ - S-) / (c e^{2 lam tau} - 1) form
    a, b, q, r, sf = -0.01, 0.3, 2.0, 0.5, 4.0
    lam = math.sqrt(a * a + b * b * q / r)
    sp, sm = r * (a + lam) / b ** 2, r * (a - lam) / b ** 2  # roots of 2aS - b^2S^2/r + q
    S, _, _ = solve_lq_backward([[a]], [b], np.zeros((1, 1)), [[q]], r, [[sf]], taus[:11] / 100)
    tt = taus[:11] / 100
    c = (sf - sm) / (sf - sp)
    closed = (sp * c * np.exp(2 * lam * tt) - sm) / (c * np.exp(2 * lam * tt) - 1.0)
    np.testing.assert_allclose(S[:, 0, 0], closed, rtol=1e-8)


def _simulate_cost(design, theta_i, x0, d, tf):
    """Closed-loop trajectory of u = -K1(tf - t) x + K2(tf - t) and its cost (14)."""
    taus = np.linspace(0.0, tf, 401)
    S, Phi, N, at = design.sweep(theta_i, taus, dense=True)
    A, B, D = design.A(), design.B(theta_i), design.D()
    w = design.w
    d = np.asarray(d, float)

    def u_of(t, x):
        S1, P1, _ = at(max(tf - t, 0.0))
        return -(B @ S1 @ x) / w.alpha5 + (B @ P1 @ d) / w.alpha5

    def rhs(t, z):
        x = z[:4]
        u = u_of(t, x)
        return np.concatenate([A @ x + B * u + D @ d, [w.alpha4 + x @ w.Q1_matrix @ x
                                                       + w.alpha5 * u * u]])

    sol = solve_ivp(rhs, (0.0, tf), np.concatenate([x0, [0.0]]), rtol=1e-11, atol=1e-14,
                    method="DOP853")
    xf = sol.y[:4, -1]
    J = xf @ w.S_bar @ xf + sol.y[4, -1]
    return J, xf, u_of(tf, xf)


def test_cost_to_go_equals_simulated_cost_with_aging():
    """V(x0, t_f) = x0'S x0 - 2 M'x0 + n from Eqs. (16)-(17) equals the cost of the
    closed-loop trajectory computed by integration (checks S, M (= Phi d) and n)."""
    w = LQWeights.from_targets(1.6, soc_miss=2e-3, health_time_s=1e3)
    design = LQDesign(M, AGING, w)
    x0 = np.array([0.62 - 0.95, -0.01, 1.05 * TH0, 1.1 * M.R0])
    d = design.d_vector(0.95, 305.0, 0.6)
    tf = 700.0
    S, Phi, N = design.sweep(1.05 * TH0, np.array([0.0, tf]))
    V = design.cost_to_go(S, Phi, N, [0.0, tf], x0, d)[-1]
    J, _, _ = _simulate_cost(design, 1.05 * TH0, x0, d, tf)
    assert abs(Phi[-1] @ d).max() > 0.0  # the affine part is exercised
    assert V == pytest.approx(J, rel=1e-7)


def test_free_final_time_hamiltonian_vanishes():
    """t_f* = argmin V(x0, t_f) satisfies H(t_f*) = 0; H > 0 after it, < 0 before."""
    w = LQWeights.from_targets(1.6, soc_miss=2e-3, health_time_s=1e3)
    design = LQDesign(M, AGING, w)
    th = TH0
    x0 = np.array([0.6 - 0.98, 0.0, th, M.R0])
    d = design.d_vector(0.98, 298.15, 0.5)
    tf, _ = design.optimal_final_time(x0, th, d)

    def H_at(tf_):
        _, xf, uf = _simulate_cost(design, th, x0, d, tf_)
        return design.hamiltonian(th, xf, uf, 2.0 * w.S_bar @ xf, d)

    H = H_at(tf)
    assert abs(H) < 1e-4 * w.alpha4
    assert H_at(1.2 * tf) > 0.05 * w.alpha4
    assert H_at(0.8 * tf) < -0.05 * w.alpha4


def test_free_final_time_scalar_closed_form_and_constant_current():
    """No aging: the problem is x1' = -theta u; t_f* solves 1/a1 + theta^2 t_f/a5 =
    |x1| theta/sqrt(a4 a5) and the optimal current is the constant sqrt(a4/a5)."""
    design = LQDesign(M)
    w = design.w
    x0 = np.array([-0.38, 0.0, TH0, M.R0])
    d = design.d_vector(0.98, 298.15, 0.5)
    tf, _ = design.optimal_final_time(x0, TH0, d)
    tf_closed = (w.alpha5 / TH0 ** 2) * (0.38 * TH0 / math.sqrt(w.alpha4 * w.alpha5) - 1 / w.alpha1)
    assert tf == pytest.approx(tf_closed, rel=1e-5)
    K1, K2 = design.gains_at(TH0, d, tf)
    assert -K1 @ x0 + K2 == pytest.approx(-w.design_current, rel=1e-6)
    assert K1[1] == 0.0 and K2 == 0.0  # V_c is not in the cost; no aging -> no affine part


def test_planner_of_the_table_matches_direct_free_final_time():
    table = GainTable(LQDesign(M))
    design = table.design
    for soc0, th in ((0.6, TH0), (0.3, 1.2 * TH0), (0.9, 1.03 * TH0)):
        x0 = np.array([soc0 - 0.98, 0.0, th, M.R0])
        tf_direct, _ = design.optimal_final_time(x0, th, design.d_vector(0.98, 298.15, 0.5))
        tf_table = table.slice(th, 0.5, 0.98).plan(x0, 298.15)
        assert tf_table == pytest.approx(tf_direct, rel=5e-3)


def test_gain_table_interpolation_within_one_percent():
    """Random off-grid (theta, DOD, SOC_r, T, tau): table values within 1 % of a direct
    solve, for both the reference lookup and the hot-path slice."""
    w = LQWeights.from_targets(1.6, soc_miss=2e-3, health_time_s=1e6)
    design = LQDesign(M, AGING, w)
    table = GainTable(design, n_tau=121, tau_max=1e4)
    rng = np.random.default_rng(42)
    for _ in range(8):
        th = rng.uniform(table.theta[0], table.theta[-1])
        dod, sr, T = rng.uniform(0, 1), rng.uniform(0.8, 1.0), rng.uniform(263.15, 333.15)
        tau = float(np.exp(rng.uniform(0.0, math.log(5e3))))
        K1_ref, K2_ref = design.gains_at(th, design.d_vector(sr, T, dod), tau)
        K1, K2 = table.lookup(th, dod, sr, T, tau)
        k1s, K2s = table.slice(th, dod, sr).gains(T, tau)
        assert abs(K2_ref) > 1e-5  # the affine part is non-trivial with these coefficients
        for got1, got2 in ((K1, K2), (np.array(k1s), K2s)):
            for i in (0, 2, 3):  # K1[1] (V_c) is 0
                assert got1[i] == pytest.approx(K1_ref[i], rel=1e-2)
            assert abs(got1[1]) <= 1e-9 * abs(K1_ref[0])
            assert got2 == pytest.approx(K2_ref, rel=1e-2)


def test_default_weights_design_current_between_1c_and_2c():
    w = LQDesign(M).w
    assert M.one_C < w.design_current < 2 * M.one_C
    assert w.design_current == pytest.approx(1.45 * M.one_C)
    # terminal miss of the open-loop optimum, sqrt(a4 a5)/(a1 theta0) = 0.1 % SOC
    assert math.sqrt(w.alpha4 * w.alpha5) / (w.alpha1 * TH0) == pytest.approx(1e-3)
