"""The "true" aging: blast-lite's LFP model behind cosim.aging.truth (blast-lite required).

blast-lite must be installed (``pip install -e '.[aging]'``): these tests do not skip.
"""
import importlib
import math
import warnings

import numpy as np
import pytest
import scipy.stats

from cosim.aging import compat
from cosim.aging.profiles import CyclingProtocol, periodic_cycle
from cosim.aging.truth import TrueAging, TrueAgingBlock, clean_chunk
from cosim.cell import NOMINAL

LFP = compat.blast_lfp_class()


def _full_cycle(dod=1.0, hi=1.0, c=1.0, dt=60.0):
    """CC discharge hi -> hi-dod then CC charge back at c [C]: (t [s], SOC)."""
    td = dod / c * 3600.0
    t1 = np.arange(0.0, td + 1e-9, dt)
    t2 = np.arange(dt, td + 1e-9, dt)
    return np.concatenate([t1, td + t2]), np.concatenate([hi - c * t1 / 3600.0, hi - dod + c * t2 / 3600.0])


def _repeat_series(t, soc, T, n):
    """n copies of one cycle, end to end (shared boundary samples)."""
    d = t[-1] - t[0]
    tt = np.concatenate([t[:-1] + k * d for k in range(n)] + [t[-1:] + (n - 1) * d])
    return tt, np.concatenate([soc[:-1]] * n + [soc[-1:]]), np.concatenate([T[:-1]] * n + [T[-1:]])


# --- numpy-2 shim ---------------------------------------------------------------------------
def test_trapz_shim_is_np_trapezoid_exactly():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(3, 257))
    x = np.cumsum(rng.uniform(0.1, 2.0, size=257))
    assert np.array_equal(compat.trapz(y, x=x), np.trapezoid(y, x=x))
    assert np.array_equal(compat.trapz(y[0], dx=0.3), np.trapezoid(y[0], dx=0.3))
    assert np.array_equal(compat.trapz(y, x=x[:3], axis=0), np.trapezoid(y, x=x[:3], axis=0))
    # the blast-lite modules see it, numpy itself is untouched
    for name in compat.BLAST_MODULES:
        mod = importlib.import_module(name)
        assert mod.np.trapz is np.trapezoid
        assert mod.np.exp is np.exp and mod.np.ndarray is np.ndarray
    assert getattr(np, "trapz", None) is not np.trapezoid  # nothing aliased into numpy
    assert compat.patch_blast_numpy() == list(compat.BLAST_MODULES)  # idempotent


def test_fast_normal_equals_scipy_stats_exactly():
    x = np.random.default_rng(1).normal(scale=4.0, size=10_000)
    assert np.array_equal(compat.FAST_STATS.norm.pdf(x), scipy.stats.norm.pdf(x))
    assert np.array_equal(compat.FAST_STATS.norm.cdf(x), scipy.stats.norm.cdf(x))
    assert compat.FAST_STATS.norm.pdf(0.37) == scipy.stats.norm.pdf(0.37)


def test_units_celsius_and_seconds_against_closed_form():
    """Storage at SOC 0.5 and 35 degC for 10 days: blast-lite's calendar resistance law.

    r - 1 = k_ref exp(-Ea/Rg (1/T - 1/298.15)) (C (SOC-0.5)^3 + D) * t[s]; no cycling.
    """
    a = TrueAging()
    t = np.linspace(0.0, 10 * 86400.0, 241)
    a.update(t, np.full_like(t, 0.5), np.full_like(t, 308.15))
    p = LFP()._params_life
    k = p["k_ref_r_cal"] * math.exp(-p["Ea_r_cal"] / 8.3144 * (1 / 308.15 - 1 / 298.15)) * p["D_r_cal"]
    assert a.r - 1.0 == pytest.approx(k * 10 * 86400.0, rel=1e-12)
    assert a.t_s == pytest.approx(10 * 86400.0, rel=1e-12)
    assert a.efc == 0.0
    assert float(a.model.stressors["TdegK"][-1]) == pytest.approx(308.15)
    assert a.theta == pytest.approx(1.0 / (a.q * NOMINAL.capacity_C))
    assert a.R == pytest.approx(a.r * NOMINAL.R0_ohm)


# --- NaN guards -------------------------------------------------------------------------------
def _saturate_then_lower_asymptote(model_or_truth, raw):
    t, s = _full_cycle(dod=0.3, hi=0.9, c=2.0)
    T = np.full(len(t), 25.0 if raw else 298.15)
    for k in range(300):
        if raw:
            model_or_truth.update_battery_state(t + k * t[-1], s, T)
        else:
            model_or_truth.update(t + k * t[-1], s, T)
    t2, s2 = _full_cycle(dod=1.0, hi=1.0, c=2.0)
    T2 = np.full(len(t2), 25.0 if raw else 298.15)
    if raw:
        model_or_truth.update_battery_state(t2 + 1e7, s2, T2)
    else:
        model_or_truth.update(t2 + 1e7, s2, T2)


def test_break_in_nan_guard():
    # blast-lite as published: the break-in state (about 0.0054 after 300 cycles at DOD 0.3)
    # is above the asymptote q7 of a full-DOD cycle (0.0044) -> log of a negative number
    raw = LFP()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _saturate_then_lower_asymptote(raw, raw=True)
    assert raw.states["qLoss_BreakIn_EFC"][-2] > raw.rates["q7"][-1]
    assert math.isnan(raw.outputs["q"][-1])
    # guarded: finite, break-in held at its value, other terms keep aging
    a = TrueAging()
    _saturate_then_lower_asymptote(a, raw=False)
    h = a.history
    assert np.all(np.isfinite(h["q"])) and np.all(np.isfinite(h["r"]))
    assert a.components["qLoss_BreakIn_EFC"] == pytest.approx(raw.states["qLoss_BreakIn_EFC"][-2], rel=1e-12)
    assert h["q"][-1] < h["q"][-2] and np.all(np.diff(h["q"]) < 0)


@pytest.mark.parametrize("t, soc", [
    (np.array([100.0]), np.array([0.5])),                # one sample
    (np.array([100.0, 100.0]), np.array([0.5, 0.6])),    # dt = 0
])
def test_zero_length_chunk_guard(t, soc):
    raw = LFP()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw.update_battery_state(t, soc, np.full(len(t), 25.0))
    assert math.isnan(raw.outputs["r"][-1])  # the pitfall
    a = TrueAging()
    tc, sc = _full_cycle()
    a.update(tc, sc, np.full(len(tc), 298.15))
    q, r = a.q, a.r
    assert a.update(t, soc, np.full(len(t), 298.15)) == (q, r)
    assert a.n_skipped == 1 and math.isfinite(a.q) and math.isfinite(a.r)


def test_clean_chunk_drops_non_increasing_time():
    t, s, T = clean_chunk([0, 10, 10, 5, 20, np.nan, 30], [0.5, 0.6, 0.7, 0.1, 0.8, 0.9, 1.2],
                          [300.0] * 7)
    assert list(t) == [0, 10, 20, 30] and list(s) == [0.5, 0.6, 0.8, 1.0]
    assert T[0] == pytest.approx(300.0 - 273.15)


# --- repetition of cycles ----------------------------------------------------------------------
def test_repeat_equals_repeated_updates_exactly():
    t, s = _full_cycle()
    T = np.full(len(t), 303.15)
    a, b = TrueAging(), TrueAging()
    for k in range(40):
        a.update(t + k * t[-1], s, T)
    b.update(t, s, T)
    b.repeat(39)
    assert (a.q, a.r, a.efc) == (b.q, b.r, b.efc)
    assert a.t_s == pytest.approx(b.t_s, rel=1e-14)
    assert a.components == b.components


def test_fast_repeat_accuracy():
    """rel_step/refresh_every (used by the aging-fit study) vs exact per-cycle updates.

    30 days here; measured over a year (cycle re-simulated monthly, paper window):
    0.011 points of capacity at 0.5C and 2C.
    """
    c = periodic_cycle(CyclingProtocol(charge_c=2.0))
    n = int(round(30 * 86400.0 / c.duration_s))
    exact, fast = TrueAging(), TrueAging()
    for a, kw in ((exact, {}), (fast, {"rel_step": 0.02, "refresh_every": 3})):
        a.update(c.t, c.soc, c.T)
        a.repeat(n - 1, **kw)
    assert fast.t_s == pytest.approx(exact.t_s, rel=1e-9)
    assert abs(fast.q - exact.q) < 1e-4  # 0.01 percentage points of capacity
    assert abs(fast.r - exact.r) < 1e-4
    assert fast.n_updates < exact.n_updates / 4


# --- per-cycle versus hourly updates --------------------------------------------------------
def test_cycle_chunks_differ_from_hourly_chunks():
    """Hourly chunks cut cycles: the chunk's mean SOC and so the break-in asymptote q7
    vary from chunk to chunk, and the break-in state climbs to the largest of them.

    Paper window (SOC 0.6 -> 0.98), CC-CV 1C, 1C discharge, 25 degC, 120 days. Measured
    here: 8.94 % fade per cycle vs 9.36 % hourly; break-in 5.31 % (= the cycle's q7)
    vs 5.73 %. Over a year (cycle re-simulated monthly): 11.97 % vs 12.86 % (0.5C:
    11.36 vs 11.46 %, 2C: 12.81 vs 12.95 %), in line with the issue's 11.3-12.2 % vs
    12.3-13.2 %.
    """
    c = periodic_cycle(CyclingProtocol(charge_c=1.0))
    n = int(round(120 * 86400.0 / c.duration_s))
    per_cycle = TrueAging()
    per_cycle.update(c.t, c.soc, c.T)
    q7_cycle = float(per_cycle.model.rates["q7"][-1])
    per_cycle.repeat(n - 1, rel_step=0.02)
    tt, ss, TT = _repeat_series(c.t, c.soc, c.T, n)
    hourly = TrueAging()
    edges = np.searchsorted(tt, np.arange(0.0, tt[-1] + 3600.0, 3600.0))
    q7, soc_mean = [], []
    for i0, i1 in zip(edges[:-1], edges[1:]):
        hourly.update(tt[i0:i1 + 1], ss[i0:i1 + 1], TT[i0:i1 + 1])
        q7.append(float(hourly.model.rates["q7"][-1]))
        soc_mean.append(float(hourly.model.stressors["soc"][-1]))
    assert hourly.t_s == pytest.approx(per_cycle.t_s, rel=1e-6)
    assert np.std(soc_mean) > 0.01 and max(q7) > 1.2 * q7_cycle
    fade_c, fade_h = 1 - per_cycle.q, 1 - hourly.q
    assert fade_c == pytest.approx(0.0894, abs=0.001)
    assert fade_h - fade_c > 0.003
    bi_c = per_cycle.components["qLoss_BreakIn_EFC"]
    bi_h = hourly.components["qLoss_BreakIn_EFC"]
    assert bi_c == pytest.approx(q7_cycle, abs=5e-4)  # saturated at the cycle's asymptote
    assert bi_h - q7_cycle > 0.003
    assert hourly.r == pytest.approx(per_cycle.r, abs=2e-4)  # resistance: hardly affected


# --- break-in ------------------------------------------------------------------------------------
def test_break_in_only_above_three_efc_per_day():
    p = CyclingProtocol(charge_c=1.0)
    fast = periodic_cycle(p)  # about 32 cycles/day * 0.38 = 12 EFC/day
    slow = periodic_cycle(p.with_(rest_after_discharge_s=4 * 3600.0))  # about 1.7 EFC/day
    out = {}
    for name, c, bi in (("fast", fast, True), ("slow", slow, True), ("off", fast, False)):
        a = TrueAging(break_in=bi)
        a.update(c.t, c.soc, c.T)
        a.repeat(int(30 * 86400 / c.duration_s), rel_step=0.02)
        out[name] = a
    efc_per_day = {k: a.efc / (a.t_s / 86400.0) for k, a in out.items()}
    assert efc_per_day["fast"] > 3 > efc_per_day["slow"]
    assert out["fast"].components["qLoss_BreakIn_EFC"] > 0.02
    assert out["slow"].components["qLoss_BreakIn_EFC"] == pytest.approx(1e-10)  # blast-lite's initial value
    assert out["off"].components["qLoss_BreakIn_EFC"] == pytest.approx(1e-10)
    assert out["off"].q > out["fast"].q


# --- the master block ------------------------------------------------------------------------------
def _drive(block, t, soc, T, I):
    block.start(t[0], (soc[0], T[0], I[0]))
    outs = [block.step(t[k], t[k + 1] - t[k] if k + 1 < len(t) else 10.0, (soc[k], T[k], I[k]))
            for k in range(len(t))]
    return np.array(outs)


@pytest.mark.parametrize("dynamic, detect", [(True, "soc"), (False, "current"), (False, "soc")])
def test_block_updates_once_per_cycle_at_the_end_of_discharge(dynamic, detect):
    c = periodic_cycle(CyclingProtocol(charge_c=1.5, dynamic=dynamic))
    n = 12
    # start in the middle of a discharge: the series begins at the first discharge sample
    k0 = int(np.argmax(c.I > 0)) + 20
    tt, ss, TT = _repeat_series(c.t, c.soc, c.T, n)
    II = np.concatenate([c.I[:-1]] * n + [c.I[-1:]])
    tt, ss, TT, II = tt[k0:], ss[k0:], TT[k0:], II[k0:]
    assert (II < 0).any() and (np.diff(ss) > 0).any()
    blk = TrueAgingBlock("aging", detect=detect, period=10.0)
    buf = blk._buf
    outs = _drive(blk, tt, ss, TT, II)
    ends = np.array(blk.cycle_end_times)
    # one update per discharge end: n - 1 complete discharges after the start
    assert len(ends) == n - 1 and blk.truth.n_updates == n - 1
    if detect == "soc":  # the chunk ends exactly at the SOC minimum (end of discharge)
        assert np.all(ss[np.searchsorted(tt, ends)] == pytest.approx(c.soc.min()))
    # regenerative pulses of the dynamic discharge (I < 0, SOC rising) did not end cycles
    if dynamic:
        discharge_to_charge = np.sum((II[:-1] > 0) & (II[1:] < 0))
        assert discharge_to_charge > 3 * len(ends)
    # same result as TrueAging.update on the same chunks
    ref = TrueAging()
    cuts = np.concatenate([[tt[0]], ends])
    for a, b in zip(cuts[:-1], cuts[1:]):
        m = (tt >= a) & (tt <= b)
        ref.update(tt[m], ss[m], TT[m])
    assert (blk.truth.q, blk.truth.r) == (ref.q, ref.r)
    # outputs: theta_ext = 1/(q Q0), R_ext = r R0, changing only at cycle ends
    assert tuple(outs[-1]) == (1.0 / (ref.q * NOMINAL.capacity_C), ref.r * NOMINAL.R0_ohm)
    assert len(np.unique(outs[:, 0])) == n  # initial value + one per cycle end
    assert blk._buf is buf  # preallocated buffer reused
    # explicit end of the open cycle
    left = blk.buffered
    q_before = blk.truth.q
    blk.end_cycle()
    assert left > 1 and blk.truth.q < q_before and blk.buffered == 1


def test_block_manual_mode_storage_flush_and_repeat():
    blk = TrueAgingBlock("aging", detect="manual", max_chunk_s=86400.0)
    t = np.arange(0.0, 3 * 86400.0, 600.0)
    outs = _drive(blk, t, np.full(len(t), 0.8), np.full(len(t), 298.15), np.zeros(len(t)))
    assert blk.truth.n_updates == 2  # flushed after each day without a cycle end
    assert blk.truth.t_s == pytest.approx(2 * 86400.0, rel=1e-9)
    assert outs[-1, 1] > NOMINAL.R0_ohm
    blk.end_cycle()
    assert blk.truth.t_s == pytest.approx(3 * 86400.0 - 600.0, rel=1e-9)
    q, r = blk.repeat_last_cycle(2)
    assert blk.truth.t_s == pytest.approx(3 * 86400.0 - 600.0 + 2 * (86400.0 - 600.0), rel=1e-9)
    assert blk._out == (1.0 / (q * NOMINAL.capacity_C), r * NOMINAL.R0_ohm)
    # the block contract
    assert blk.inputs == ("soc", "T", "I") and blk.outputs == ("theta_ext", "R_ext")
    assert blk.units["theta_ext"] == "1/C" and blk.units["R_ext"] == "Ohm" and not blk.feedthrough


def test_block_shares_truth_across_runs():
    truth = TrueAging()
    c = periodic_cycle(CyclingProtocol())
    for run in range(2):
        blk = TrueAgingBlock(f"aging{run}", truth=truth, detect="manual")
        t0 = run * c.duration_s
        _drive(blk, c.t + t0, c.soc, c.T, c.I)
        blk.end_cycle()
        assert blk.start(0.0, (0.6, 298.15, 0.0))[0] == pytest.approx(truth.theta)
    assert truth.n_updates == 2
    assert truth.t_s == pytest.approx(2 * c.duration_s, rel=1e-12)


def test_rainflow_shim_leaves_the_states_unchanged():
    """blast-lite's rainflow count ("cycles") is read by no model: skipping it (compat)
    gives the same states, bit for bit, on a dynamic 1 s cycle with regenerative pulses."""
    import blast.models.degradation_model as dm
    from blast.utils.rainflow import count_cycles

    cyc = periodic_cycle(CyclingProtocol(soc_min=0.6, soc_max=0.98, dynamic=True, charge_c=2.0), dt=1.0)
    assert dm.count_cycles is compat._no_rainflow_count  # the shim is active
    states = {}
    for label, fn in (("shim", compat._no_rainflow_count), ("rainflow", count_cycles)):
        mp = pytest.MonkeyPatch()
        mp.setattr(dm, "count_cycles", fn)
        try:
            a = TrueAging()
            for _ in range(3):
                a.update(cyc.t, cyc.soc, cyc.T)
            states[label] = dict(a.components, q=a.q, r=a.r, efc=a.efc)
        finally:
            mp.undo()
    assert states["shim"] == states["rainflow"]
    assert sum(n for _, n in count_cycles(cyc.soc)) > 1  # the count it skips is not trivial
