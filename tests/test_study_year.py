"""The year, year-check, uncertainty and aging-fit studies on short horizons."""
import json

import numpy as np

from cosim.cell import NOMINAL
from cosim.scenarios import STUDIES
from cosim.scenarios.cycling import Cycler, drive_current
from cosim.aging.profiles import DYNAMIC_PATTERN


def test_drive_cycle_mean_and_regen():
    t = np.arange(0.0, 300.0 * 4, 0.5)
    I = np.array([drive_current(x, NOMINAL.one_C_A) for x in t])
    mean = sum(m * d for m, d in DYNAMIC_PATTERN) / sum(d for _, d in DYNAMIC_PATTERN)
    assert np.mean(I) == np.float64(np.mean(I))  # finite
    assert abs(np.mean(I) / NOMINAL.one_C_A - mean) < 1e-9
    assert I.min() < 0.0 < I.max()  # regenerative pulses charge the cell


def test_cycler_phases():
    c = Cycler(soc_r=0.98, soc_min=0.6)
    c.start(0.0, (0.0, 0.6))
    assert c.step(0.0, 1.0, (-1.0, 0.7)) == (-1.0, 0.0)
    I, phase = c.step(100.0, 1.0, (-1.0, 0.98))
    assert phase == 1.0 and I == drive_current(0.0, NOMINAL.one_C_A)
    assert c.step(200.0, 1.0, (0.0, 0.59)) == (0.0, 2.0)


def test_year_study_short_horizon(tmp_path, battery_fmu):
    summary = STUDIES["year"](tmp_path, quick=True)
    disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(disk) >= {"cccv_0.5C", "cccv_1C", "cccv_2C", "optimal"}
    for p in ("cccv_0.5C", "cccv_1C", "cccv_2C", "optimal"):
        s = summary[p]
        assert 0.0 < s["capacity_fade_pct"] < 10.0  # two weeks: break-in fade of a few percent
        assert s["false_alarms"] == 0
        assert s["T_max_K"] < NOMINAL.T_charge_max_K
        assert all(np.isfinite(s["charge_time_065_090_s"]))
    t = {p: summary[p]["charge_time_065_090_s"][0] for p in ("cccv_0.5C", "cccv_1C", "cccv_2C", "optimal")}
    assert t["cccv_2C"] < t["optimal"] < t["cccv_1C"] < t["cccv_0.5C"]
    # more cycles in the same two weeks with faster charging
    assert summary["cccv_2C"]["cycles"] > summary["cccv_1C"]["cycles"] > summary["cccv_0.5C"]["cycles"]
    for f in ("fig7_year.png", "fig5_optimal_current.png", "report.md", "year_optimal.csv"):
        assert (tmp_path / f).stat().st_size > 0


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
