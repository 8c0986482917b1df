"""``threshold`` study: f_th from Monte-Carlo no-fault runs through cosim.sweep, its
false-alarm rate and the detection delays, on a few runs (quick mode)."""
from __future__ import annotations

import csv
import json
import math

import pytest

from cosim.scenarios import STUDIES, faults, threshold


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def study(tmp_path_factory, battery_fmu):
    out = tmp_path_factory.mktemp("threshold")
    return out, STUDIES["threshold"](out, quick=True)


def test_threshold_rule_reproduced_from_the_per_run_records(study):
    out, s = study
    for f in ("summary.json", "report.md", "threshold.png", "detection_delays.csv",
              "calibration/summary.csv", "validation/summary.csv", "detection/summary.csv"):
        assert (out / f).stat().st_size > 0, f
    cal = _rows(out / "calibration" / "summary.csv")
    assert len(cal) == threshold.N_CAL_QUICK == s["n_calibration"]
    assert all(r["status"] == "ok" for r in cal)
    assert len(list((out / "calibration" / "runs").glob("*.json"))) == len(cal)
    # every run has its own parameter draw and noise seed
    assert len({r["noise_seed"] for r in cal}) == len(cal)
    assert len({r["R0_scale"] for r in cal}) == len(cal)
    for r in cal:
        assert 0.9 <= float(r["R0_scale"]) <= 1.1 and 0.95 <= float(r["m_scale"]) <= 1.05
    f_max = max(float(r["f_hat_max_W"]) for r in cal)
    assert s["f_hat_max_calibration_W"] == pytest.approx(f_max)
    f_th = math.ceil(threshold.MARGIN * f_max / threshold.ROUND_W - 1e-9) * threshold.ROUND_W
    assert s["f_th_W"] == pytest.approx(f_th)
    assert threshold.MARGIN * f_max <= s["f_th_W"] < threshold.MARGIN * f_max + threshold.ROUND_W
    # noise-dominated no-fault estimate: far below the paper's 2 W
    assert 0.0 < f_max < 0.5 * s["f_th_paper_W"]
    assert s["false_alarms_calibration"] == 0
    val = _rows(out / "validation" / "summary.csv")
    n_fa = sum(float(r["f_hat_max_W"]) > s["f_th_W"] for r in val)
    assert s["false_alarm_rate"] == pytest.approx(n_fa / len(val))
    assert s["false_alarm_rate_paper"] == 0.0
    # validation charges are full charges to 0.98
    assert all(float(r["soc_end"]) > 0.97 for r in val)


def test_detection_delays_at_chosen_and_paper_threshold(study):
    out, s = study
    det = s["detection"]
    tau = faults.OBSERVER.tau
    for f in (3.0, 5.0):
        for key, level in (("f_th", s["f_th_W"]), ("paper", s["f_th_paper_W"])):
            st = det[f"{f:g}W"][key]
            assert st["detected"] == st["n"] == threshold.N_FAULT_QUICK
            assert 0.0 < st["delay_max_s"] <= 60.0  # Sec. 4.3 acceptance: within 60 s
            # filter (9): f (1 - exp(-t/tau)) > f_th, plus a few samples of reaching time
            assert st["delay_median_s"] == pytest.approx(tau * math.log(f / (f - level)), abs=8.0)
    for f in (2.0, 3.0, 5.0):
        # a lower threshold detects earlier
        assert det[f"{f:g}W"]["f_th"]["delay_max_s"] < det[f"{f:g}W"]["paper"]["delay_median_s"]
        assert det[f"{f:g}W"]["f_th"]["false_alarms_before_onset"] == 0
    # f = f_th: the boundary-layer estimate settles just below f, only noise crosses it
    assert det["2W"]["paper"]["delay_median_s"] > 60.0 or det["2W"]["paper"]["detected"] < det["2W"]["paper"]["n"]
    rows = _rows(out / "detection" / "summary.csv")
    assert sorted({float(r["fault_W"]) for r in rows}) == list(threshold.FAULTS_W)
    report = (out / "report.md").read_text()
    assert f"f_th = {s['f_th_W']:.2f} W" in report


def test_threshold_run_is_deterministic_and_validates_parameters(battery_fmu):
    p = {"soc0": 0.6, "t_end_s": 200.0, "noise_seed": 7, "R0_scale": 1.05}
    a, b = threshold.threshold_run(p), threshold.threshold_run(p)
    assert a == b
    c = threshold.threshold_run({**p, "noise_seed": 8})
    assert c["f_hat_max_W"] != a["f_hat_max_W"]
    # without noise and without fault the estimate is much quieter
    q = threshold.threshold_run({**p, "sigma_V": 0.0, "sigma_T": 0.0})
    assert abs(q["f_hat_max_W"]) < 0.5 * a["f_hat_max_W"]
    with pytest.raises(ValueError, match="unknown"):
        threshold.threshold_run({"bogus": 1})
    json.dumps(a)  # plain scalars for the sweep records
