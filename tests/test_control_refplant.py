"""A Python reference plant for closed-loop tests of the control and estimation blocks.

It integrates ``Cell.derivatives`` (Eqs. (1), (2), (5)-(7)), the Python side of the
plant equations, with classical RK4 substeps under a zero-order-hold input, and
measures V_t by Eq. (3) - independently of the blocks' own discretisations. The
tests here check the reference itself against scipy's ``solve_ivp``.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from cosim.cell import NOMINAL, AgingCoefficients


class RefPlant:
    """Cell plant x = [SOC, V_c, T, theta, R] with ZOH inputs (I, T_inf, f).

    ``theta`` and ``R`` override the nominal initial values (an aged / different cell);
    ``noise_T`` [K] and ``noise_V`` [V] are standard deviations of white sensor noise.
    """

    def __init__(self, soc0=0.6, T0=None, theta=None, R=None, cell=NOMINAL,
                 aging: AgingCoefficients | None = None, noise_T=0.0, noise_V=0.0,
                 n_sub=2, seed=0, dod=0.0):
        self.cell = cell
        self.x = cell.initial_state(soc0, T0)
        if theta is not None:
            self.x[3] = theta
        if R is not None:
            self.x[4] = R
        self.aging = aging
        self.noise_T, self.noise_V = noise_T, noise_V
        self.rng = np.random.default_rng(seed)
        self.n_sub = n_sub
        self.dod = dod
        self.I = 0.0

    def f_rhs(self, x, I, T_inf, f):
        return self.cell.derivatives(x, I, T_inf, f, self.dod, self.aging)

    def step(self, dt, I, T_inf, f=0.0):
        """Advance by dt [s] with the inputs held."""
        self.I = I
        h = dt / self.n_sub
        x = self.x
        for _ in range(self.n_sub):
            k1 = self.f_rhs(x, I, T_inf, f)
            k2 = self.f_rhs(x + 0.5 * h * k1, I, T_inf, f)
            k3 = self.f_rhs(x + 0.5 * h * k2, I, T_inf, f)
            k4 = self.f_rhs(x + h * k3, I, T_inf, f)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x

    @property
    def soc(self):
        return float(self.x[0])

    @property
    def T_true(self):
        return float(self.x[2])

    def V_t_true(self):
        soc, v_c, _, _, R = self.x
        return float(self.cell.terminal_voltage(soc, v_c, self.I, R))

    def measure(self):
        """(I, V_t, T) as a charger measures them (with sensor noise)."""
        v = self.V_t_true()
        T = self.T_true
        if self.noise_V:
            v += self.noise_V * self.rng.standard_normal()
        if self.noise_T:
            T += self.noise_T * self.rng.standard_normal()
        return self.I, v, T


def run_closed_loop(plant, controller, n_steps, dt=1.0, fault=None, T_inf=None, log=True,
                    stop=None):
    """Step ``controller`` (a Block with inputs I, V_t, T [+ more via ``extra``]) and ``plant``.

    ``fault(t)`` gives f [W]; ``T_inf`` the coolant temperature if the controller does not
    command one. Returns a dict of arrays: t, I, V_t, T, SOC and each controller output.
    """
    hist = {k: [] for k in ("t", "I", "V_t", "T", "SOC")}
    outs = {name: [] for name in controller.outputs}
    u = plant.measure()
    y = controller.start(0.0, u)
    for k in range(n_steps):
        t = k * dt
        u = plant.measure()
        y = controller.step(t, dt, u)
        if log:
            hist["t"].append(t)
            hist["I"].append(u[0])
            hist["V_t"].append(plant.V_t_true())
            hist["T"].append(plant.T_true)
            hist["SOC"].append(plant.soc)
            for name, val in zip(controller.outputs, y):
                outs[name].append(val)
        I_cmd = y[0]
        T_inf_k = y[1] if T_inf is None and "T_inf_cmd" in controller.outputs else (
            plant.cell.T_ambient_K if T_inf is None else T_inf)
        f = fault(t) if fault else 0.0
        plant.step(dt, I_cmd, T_inf_k, f)
        if stop is not None and stop(plant, y):
            break
    res = {k: np.asarray(v) for k, v in hist.items()}
    res.update({k: np.asarray(v) for k, v in outs.items()})
    return res


def crossing_time(t, soc, level):
    """First time [s] SOC reaches ``level`` (linear interpolation)."""
    idx = np.nonzero(soc >= level)[0]
    if len(idx) == 0:
        return np.inf
    k = idx[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - soc[k - 1]) / (soc[k] - soc[k - 1]) * (t[k] - t[k - 1]))


# --- tests of the reference itself ------------------------------------------------------
def test_refplant_matches_solve_ivp_under_zoh_current_profile():
    """RK4 with ZOH inputs agrees with scipy's adaptive solver (rtol 1e-10) on each hold interval."""
    cell = NOMINAL
    plant = RefPlant(soc0=0.5)
    x = plant.x.copy()
    profile = [(-1.5, 300.0, 0.0), (0.0, 200.0, 2.0), (1.0, 300.0, 0.0)]  # (I, seconds, f)
    for I, dur, f in profile:
        for _ in range(int(dur)):
            plant.step(1.0, I, cell.T_ambient_K, f)
        sol = solve_ivp(lambda t, z: cell.derivatives(z, I, cell.T_ambient_K, f), (0, dur), x,
                        rtol=1e-10, atol=1e-12, method="DOP853")
        x = sol.y[:, -1]
        err = np.abs(plant.x - x)
        assert np.all(err <= np.array([1e-9, 1e-9, 1e-6, 1e-15, 1e-15])), err


def test_refplant_charge_conservation():
    """Eq. (1): SOC change equals -theta * integral of I exactly."""
    plant = RefPlant(soc0=0.3)
    for _ in range(600):
        plant.step(1.0, -2.0, NOMINAL.T_ambient_K)
    assert abs(plant.soc - (0.3 + 2.0 * 600 * NOMINAL.theta0)) < 1e-12
