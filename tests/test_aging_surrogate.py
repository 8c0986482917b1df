"""The charger's aging surrogate (cosim.aging.surrogate): stressors, the least-squares
machinery, and the committed coefficients against blast-lite on held-out usage."""
import math

import numpy as np
import pytest

from cosim.aging import surrogate as S
from cosim.aging.truth import TrueAging

DAY = 86400.0


def test_cycle_stressors_of_a_triangle():
    t = np.array([0.0, 1800.0, 3600.0, 5400.0, 7200.0])
    soc = np.array([0.9, 0.7, 0.5, 0.7, 0.9])
    st = S.CycleStressors.of(t, soc)
    assert st.dod == pytest.approx(0.4) and st.efc == pytest.approx(0.4)
    assert st.c_rate == pytest.approx(0.4)  # |dSOC/dt| = 0.4 per hour throughout
    assert st.soc_mean == pytest.approx(0.7)
    assert st.efc_per_day == pytest.approx(0.4 * 12.0)
    # a rest lowers the mean rate, not the throughput; rates below the floor are storage
    t2 = np.append(t, 7200.0 + 7200.0)
    st2 = S.CycleStressors.of(t2, np.append(soc, 0.9 - 0.005))
    assert st2.c_rate == pytest.approx(0.4 * 7200.0 / 14400.0, rel=1e-9)


def _synthetic_storage(coeffs, socs, temps, days=400.0):
    """Storage tests produced by the surrogate's own laws (exact daily steps)."""
    sur = S.AgingSurrogate(coeffs)
    out = []
    for T in temps:
        for s in socs:
            Q, r = 0.0, 0.0
            ts, qs, rs = [0.0], [1.0], [1.0]
            for k in range(int(days)):
                Q = float((max(Q, 0.0) ** (1.0 + sur.calendar_law(s, T)[1]) + (1.0 + sur.calendar_law(s, T)[1])
                           * sur.calendar_law(s, T)[0] * DAY) ** (1.0 / (1.0 + sur.calendar_law(s, T)[1])))
                r += float(sur.resistance_calendar_rate(s, T)) * DAY
                if (k + 1) % 5 == 0:
                    ts.append((k + 1) * DAY)
                    qs.append(1.0 - Q)
                    rs.append(1.0 + r)
            out.append(S.StorageTest(s, T, np.array(ts), np.array(qs), np.array(rs)))
    return out


def test_least_squares_recovers_known_calendar_laws():
    """Data made by known laws: the fitted laws give the same rates (the regression
    reads ln(dQ/dt) at the window midpoints: O(window^2) error, 5-day windows)."""
    true = S.identified().coeffs
    tests = _synthetic_storage(true, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), (283.15, 298.15, 313.15, 323.15))
    b, m, d, r2q, r2r, _n = S.fit_calendar(tests)
    assert r2q > 0.999 and r2r > 0.999999
    fitted = S.AgingSurrogate(S.SurrogateCoefficients(tuple(b), tuple(m), true.beta, true.N_b, true.n_b, true.a,
                                                      tuple(d), true.e))
    ref = S.AgingSurrogate(true)
    for s in (0.2, 0.6, 0.95):
        for T in (290.0, 305.0, 318.0):
            for Q in (0.005, 0.02, 0.05):
                A1, m1 = fitted.calendar_law(s, T)
                A0, m0 = ref.calendar_law(s, T)
                assert A1 * Q ** -m1 == pytest.approx(A0 * Q ** -m0, rel=0.02)
            assert fitted.resistance_calendar_rate(s, T) == pytest.approx(ref.resistance_calendar_rate(s, T), rel=1e-6)


def test_calendar_law_rises_with_soc_and_temperature():
    """blast-lite's storage fade rises with SOC (through the anode potential) and with T;
    the identified law must too, over the tested range, at any accumulated loss."""
    sur = S.identified()
    socs = np.linspace(0.05, 1.0, 20)
    for Q in (0.005, 0.03, 0.08):
        for T in (288.15, 298.15, 308.15, 318.15):
            A, m = sur.calendar_law(socs, T)
            rate = A * Q ** -m
            assert np.all(np.diff(rate) > 0), (Q, T)
        A, m = sur.calendar_law(0.7, np.linspace(283.15, 323.15, 9))
        assert np.all(np.diff(A * Q ** -m) > 0)


def _daily(jit: bool, T_K: float):
    """One day from plug-in (SOC 0.5) to the end of the next 1 h drive, charge 0.4 in 24 min."""
    t = np.arange(0.0, DAY + 1.0, 60.0)
    if jit:
        knots = ([0.0, 23 * 3600.0 - 1440.0, 23 * 3600.0, DAY], [0.5, 0.5, 0.9, 0.5])
    else:
        knots = ([0.0, 1440.0, 23 * 3600.0, DAY], [0.5, 0.9, 0.9, 0.5])
    return t, np.interp(t, *knots), np.full_like(t, T_K)


@pytest.mark.parametrize("T_K", [298.15, 308.15])
def test_committed_surrogate_on_held_out_daily_usage(T_K):
    """A year of the issue's daily usage (never in the training data): the surrogate's
    fade within 0.5 points of blast-lite's, and it ranks just-in-time below plug-in."""
    sur = S.identified()
    fade = {}
    for jit in (False, True):
        t, soc, T = _daily(jit, T_K)
        tr = TrueAging(keep_history=False)
        tr.update(t, soc, T)
        tr.repeat(364)
        state = S.HealthState()
        for _ in range(52):
            state = sur.cycle_prediction(state, t, soc, T, copies=7.0)
        state = sur.cycle_prediction(state, t, soc, T, copies=1.0)
        fade[jit] = (100.0 * (1.0 - tr.q), 100.0 * state.capacity_fade)
        assert fade[jit][1] == pytest.approx(fade[jit][0], abs=0.5), fade
    assert fade[True][1] < 0.8 * fade[False][1] and fade[True][0] < 0.8 * fade[False][0]


def test_committed_surrogate_on_the_papers_cycling():
    """The paper's continuous cycling (0.6 -> 0.98, dynamic discharge, 35 C, CC-CV 1C),
    held out: the surrogate's one-year fade within 1 point of blast-lite's."""
    from cosim.aging.profiles import CyclingProtocol

    p = CyclingProtocol(soc_min=0.6, soc_max=0.98, charge_c=1.0, discharge_c=1.0, dynamic=True, T_ambient_K=308.15)
    test = S.cycling_test("paper_1C", p, days=365.0)
    q, _ = S.predict_test(S.identified(), test)
    assert 100.0 * (1.0 - q[-1]) == pytest.approx(100.0 * (1.0 - test.q[-1]), abs=1.0)


def test_fresh_quick_identification_agrees_with_the_committed_laws():
    """A fresh, shorter identification (fewer tests) predicts a year of storage within
    15 % of the committed laws at the studies' operating points: the committed numbers
    are what the fit gives, not tuned by hand (regenerate: python -m cosim.aging.surrogate
    --write-coefficients)."""
    report, _, _ = S.identify(quick=True)
    quick, ref = S.AgingSurrogate(report.coeffs), S.identified()
    t = np.array([0.0, 365.0 * DAY])
    for s in (0.5, 0.9):
        for T in (298.15, 308.15):
            soc, TT = np.full(2, s), np.full(2, T)
            a = quick.cycle_prediction(S.HealthState(), t, soc, TT).Q_cal
            b = ref.cycle_prediction(S.HealthState(), t, soc, TT).Q_cal
            assert a == pytest.approx(b, rel=0.15), (s, T, a, b)
    assert report.r2["calendar_q_log_rate"] > 0.9 and report.r2["cycle_q_level"] > 0.8
    assert math.isfinite(report.coeffs.N_b) and report.coeffs.n_b > 0
