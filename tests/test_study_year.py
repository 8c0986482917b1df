"""The year, year-check, uncertainty and aging-fit studies on short horizons."""
import json

import numpy as np
import pytest

from cosim.cell import NOMINAL
from cosim.scenarios import STUDIES
from cosim.scenarios.cycling import Cycler, drive_current
from cosim.aging.profiles import DYNAMIC_PATTERN


def test_drive_cycle_mean_and_regen():
    t = np.arange(0.0, 300.0 * 4, 0.5)
    I = np.array([drive_current(x, NOMINAL.one_C_A) for x in t])
    mean = sum(m * d for m, d in DYNAMIC_PATTERN) / sum(d for _, d in DYNAMIC_PATTERN)
    assert np.isfinite(I).all()
    assert abs(np.mean(I) / NOMINAL.one_C_A - mean) < 1e-9
    assert I.min() < 0.0 < I.max()  # regenerative pulses charge the cell


def test_cycler_phases():
    c = Cycler(soc_r=0.98, soc_min=0.6)
    c.start(0.0, (0.0, 0.6))
    assert c.step(0.0, 1.0, (-1.0, 0.7)) == (-1.0, 0.0)
    I, phase = c.step(100.0, 1.0, (-1.0, 0.98))
    assert phase == 1.0 and I == drive_current(0.0, NOMINAL.one_C_A)
    assert c.step(200.0, 1.0, (0.0, 0.59)) == (0.0, 2.0)


def _direct_blast_fade(cycles) -> float:
    """Capacity fade [%] of blast-lite's LFP model driven directly, without
    cosim.aging.TrueAging: one update_battery_state per cycle, every copy of a
    representative cycle a full update of its own (no rel_step/refresh shortcuts), each
    cycle's time from zero (blast-lite integrates over durations), T in degC."""
    from cosim.aging.truth import guarded_model_class  # blast-lite + its two NaN guards

    model = guarded_model_class()()
    for t, soc, T_K, copies in cycles:
        for _ in range(copies):
            model.update_battery_state(t - t[0], np.clip(soc, 0.0, 1.0), T_K - 273.15)
    return (1.0 - float(model.outputs["q"][-1])) * 100.0


@pytest.fixture(scope="module")
def year_quick(tmp_path_factory, battery_fmu):
    """The quick year study (two weeks) in this process, recording every cycle the
    truth model was given and how often it was repeated."""
    from cosim.aging import truth
    from cosim.scenarios import year

    models = []  # the TrueAging instances in order of first use (kept alive), each with
    update, repeat = truth.TrueAging.update, truth.TrueAging.repeat  # its [t, soc, T, copies]

    def rec_update(self, t_s, soc, T_K):
        if not hasattr(self, "_seen"):
            self._seen = []
            models.append(self)
        self._seen.append([np.array(t_s), np.array(soc), np.array(T_K), 1])
        return update(self, t_s, soc, T_K)

    def rec_repeat(self, n, **kw):
        self._seen[-1][3] += n
        return repeat(self, n, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(truth.TrueAging, "update", rec_update)
    mp.setattr(truth.TrueAging, "repeat", rec_repeat)
    try:
        out = tmp_path_factory.mktemp("year")
        summary = year.run(out, quick=True, workers=1)  # in-process: the protocols in order
    finally:
        mp.undo()
    protocols = year.compared_protocols(quick=True)
    assert len(models) == len(protocols)
    histories = dict(zip(protocols, (m._seen for m in models)))
    return out, summary, histories


def test_year_study_short_horizon(year_quick):
    tmp_path, summary, histories = year_quick
    disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(disk) >= {"cccv_0.5C", "cccv_1C", "cccv_2C", "optimal", "health_aware", "pareto"}
    for p in ("cccv_0.5C", "cccv_1C", "cccv_2C", "optimal"):
        s = summary[p]
        assert s["false_alarms"] == 0
        assert s["T_max_K"] < NOMINAL.T_charge_max_K
        assert all(np.isfinite(s["charge_time_065_090_s"]))
        # the cycles the study simulated, counted as often as the study repeated them
        assert sum(c[3] for c in histories[p]) == s["cycles"]
    t = {p: summary[p]["charge_time_065_090_s"][0] for p in ("cccv_0.5C", "cccv_1C", "cccv_2C", "optimal")}
    # the optimal charger's 0.65 -> 0.9 time lies between the 2C and 1C ones (README, paper)
    assert t["cccv_2C"] < t["optimal"] < t["cccv_1C"] < t["cccv_0.5C"]
    # CC-CV: charge time about inversely proportional to the rate in the CC phase
    assert t["cccv_0.5C"] / t["cccv_1C"] == pytest.approx(2.0, rel=0.05)
    assert t["cccv_1C"] / t["cccv_2C"] == pytest.approx(2.0, rel=0.05)
    # more cycles in the same two weeks with faster charging
    assert summary["cccv_2C"]["cycles"] > summary["cccv_1C"]["cycles"] > summary["cccv_0.5C"]["cycles"]
    for f in ("fig7_year.png", "fig5_optimal_current.png", "fig_pareto.png", "report.md", "year_optimal.csv"):
        assert (tmp_path / f).stat().st_size > 0


def test_year_fade_is_blast_lite_driven_with_the_same_cycles(year_quick):
    """The study's fade equals blast-lite driven directly with the co-simulated cycles,
    each repeated as often as the study counts it. Tolerance 0.02 percentage points:
    the only difference is TrueAging.repeat's rel_step=0.02/refresh_every=3 shortcut,
    measured at 0.01 points over 30 days (tests/test_aging_truth.py), with a margin of 2."""
    _, summary, histories = year_quick
    fade = {}
    for p, cycles in histories.items():
        fade[p] = _direct_blast_fade(cycles)
        assert summary[p]["capacity_fade_pct"] == pytest.approx(fade[p], abs=0.02), p
    # fade grows with the CC-CV charge rate (README, paper Fig. 7)
    assert fade["cccv_0.5C"] < fade["cccv_1C"] < fade["cccv_2C"]
    assert summary["cccv_0.5C"]["capacity_fade_pct"] < summary["cccv_1C"]["capacity_fade_pct"] \
        < summary["cccv_2C"]["capacity_fade_pct"]


def test_representative_cycles_match_every_cycle(tmp_path, battery_fmu):
    s = STUDIES["year-check"](tmp_path, quick=True)
    for p in ("cccv_1C", "optimal"):
        assert abs(s[p]["fade_difference_pp"]) < 0.05
        assert s[p]["every_cycle"]["cycles_simulated"] > 10 * s[p]["representative"]["cycles_simulated"]


def test_uncertainty_study(tmp_path, battery_fmu):
    s = STUDIES["uncertainty"](tmp_path, quick=True)
    # the optimal profile is robust to R1*C1 (paper Fig. 6a): charge times within 5 %
    assert s["R1C1"]["charge_time_spread_pct"] < 5.0
    assert all(np.isfinite(s["theta"]["charge_time_065_090_s"]))
    assert (tmp_path / "fig6_uncertainty.png").stat().st_size > 0


def test_aging_fit_study(tmp_path):
    s = STUDIES["aging-fit"](tmp_path, quick=True)
    assert s["train"]["r2_theta_rate"] > 0.3 and s["train"]["r2_R_rate"] > 0.3
    assert "Held-out" in (tmp_path / "report.md").read_text()
