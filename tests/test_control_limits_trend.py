"""The voltage limit holds on the measured signal whatever the model believes
(cosim/control/limits.py, "A model-free bound from the measured trend")."""
import math

import pytest

from cosim.control.cellmodel import DEFAULT_MODEL as M
from cosim.control.limits import LOOKAHEAD_PERIODS, CurrentLimiter


def _charge_into_a_steep_top(n_steps: float, use_trend: bool) -> float:
    """Charge at I_charge_max a plant whose OCV has an exponential top (3.32 V + 1 mV x
    exp(q / q_s), q_s the charge of ``n_steps`` steps at I_charge_max: the rise grows
    e-fold every n_steps, as on the steep end of an LFP curve) while the controller's SOC
    estimate stays on the flat plateau (SOC_hat = 0.5). Returns the max of V_t [V]."""
    lim = CurrentLimiter(M, dt=1.0, lookahead=LOOKAHEAD_PERIODS if use_trend else 0)
    R = M.R0
    q, I, v_max = 0.0, 0.0, -math.inf
    q_s = M.I_charge_max * n_steps
    for _ in range(600):
        q -= I  # charge passed [C] (I < 0 charges)
        V = 3.32 + 1e-3 * math.exp(min(q / q_s, 50.0)) - I * R
        v_max = max(v_max, V)
        lo = lim.charge_bound(I, V, 298.15, 0.5, 0.0, M.theta0, R)
        I = max(-M.I_charge_max, lo)
    return v_max


@pytest.mark.parametrize("n_steps", [10.0, 20.0, 40.0])
def test_measured_trend_holds_v_max_where_the_model_believes_flat(n_steps):
    assert _charge_into_a_steep_top(n_steps, True) <= M.V_max + 2e-3


def test_the_model_bound_alone_lags_a_fast_rise():
    """Why the trend bound is there: the bias (tau = 5 steps) lags a rise e-folding in
    10 steps by more than the 2 mV tolerance."""
    assert _charge_into_a_steep_top(10.0, False) > M.V_max + 2e-3


# ---- the trend bound alone (no model): knees it covers, and what happens beyond ---------
R_S = 0.03  # series resistance of the synthetic cell [Ohm]
D0 = 3.0  # full drive [A]


def _drive_into_a_knee(upper: bool, approach, periods: int = 4, sigma: float = 0.0,
                       steps: int = 3000, seed: int = 0):
    """Drive a cell at up to D0 toward the limit (V_max = 0 V if ``upper``, else
    V_min = 0 V) under :class:`TrendBound` alone. ``approach(q)``: how far the voltage
    behind R_S has moved toward the limit after the charge q [C] (the knee). Returns (the
    largest distance beyond the limit the true voltage reached [V], the charge moved [C],
    the drives applied [A])."""
    import random

    from cosim.control.limits import TrendBound

    rnd = random.Random(seed)
    sg = 1.0 if upper else -1.0
    tb = TrendBound(0.0, upper, periods, sigma_V=max(sigma, 1e-12))
    q, d, beyond, drives = 0.0, D0, -math.inf, []
    for _ in range(steps):
        v_true = sg * (approach(q) + R_S * d)  # toward the limit: +sg
        beyond = max(beyond, sg * v_true)
        x = tb.bound(-sg * d, v_true + rnd.gauss(0.0, sigma) if sigma else v_true, R_S, 0.0)
        d = min(D0, x)
        drives.append(d)
        q += d
        if d < 1e-6 and len(drives) > 10:
            break
    return beyond, q, drives


def _exp_knee(n_periods: float, start: float = 0.3):
    """An approach growing e-fold every ``n_periods`` periods at the full drive: from
    ``start`` + R_S D0 [V] away from the limit (1 mV above its asymptote)."""
    q_s = D0 * n_periods
    return lambda q: -start - R_S * D0 + 1e-3 * math.exp(min(q / q_s, 60.0))


@pytest.mark.parametrize("upper", [True, False])
@pytest.mark.parametrize("n", [0.5, 1.0, 2.0, 5.0, 20.0])
def test_trend_bound_holds_exponential_knees(upper, n):
    """Module docstring: knees whose approach e-folds in down to 0.5 periods at the full
    current, unknown to any model, stay within 0.3 mV of the limit (both sides)."""
    beyond, q, _ = _drive_into_a_knee(upper, _exp_knee(n))
    assert beyond <= 0.3e-3, (n, beyond)
    # and it did not stop short: the drive ended with the rest voltage within 5 mV of it
    assert _exp_knee(n)(q) > -5e-3, (n, q)


def test_trend_bound_covers_the_issue_kink_and_one_period_beyond():
    """A kink (5 -> 70 mV per period at the full drive, issue 20's NMC knee) 280 mV
    from the limit is held; one that jumps by more than the distance left overshoots for
    one period only, then the bound is 0."""
    s1, s2 = 5e-3 / D0, 70e-3 / D0  # V per C before / after the kink
    q_k = (0.5 - 0.28) / s1

    def kink(q, s2=s2, q_k=q_k):
        return -0.5 - R_S * D0 + (s1 * q if q < q_k else s1 * q_k + s2 * (q - q_k))

    for upper in (True, False):
        beyond, _, _ = _drive_into_a_knee(upper, kink)
        assert beyond <= 0.3e-3
    # beyond coverage: 30x at 50 mV from the limit (150 mV in the period after the kink)
    q_k2 = (0.5 - 0.05) / s1
    beyond, _, drives = _drive_into_a_knee(True, lambda q: kink(q, 30 * s1, q_k2))
    assert beyond > 2e-3  # the unseen jump overshoots...
    k = next(i for i, x in enumerate(drives) if x < D0)
    assert drives[k] == 0.0  # ...and the very next bound stops the drive


def test_trend_bound_is_quiet_far_from_the_limit_under_noise():
    """With the 1 mV sensor, a steady approach of 1 mV per period 60 mV from the limit
    never makes the bound bind (noise is not taken for a knee)."""
    beyond, _, drives = _drive_into_a_knee(True, lambda q: -0.2 - R_S * D0 + 1e-3 * q / D0,
                                           sigma=1e-3, steps=140, seed=3)
    assert min(drives) == D0 and beyond < -0.05
