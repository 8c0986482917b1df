"""The aging-fit study: identification of Eqs. (5)-(6) from blast-lite (blast-lite required).

One run of ``run_aging_fit`` (about 10 s) is shared by the tests of this module.
"""
import csv
import json

import numpy as np
import pytest

from cosim.aging.coefficients import IDENTIFIED
from cosim.aging.identify import heldout_protocols, run_aging_fit, training_protocols


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("aging-fit")
    return out, run_aging_fit(out)


def test_outputs_written(study):
    out, summary = study
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    assert (out / "heldout.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(out / "fit.csv") as fh:
        rows = list(csv.DictReader(fh))
    n_train = sum(r["set"] == "train" for r in rows)
    assert n_train == summary["train"]["n_rows"]
    assert {r["profile"] for r in rows if r["set"] == "heldout"} == {n for n, _ in heldout_protocols()}
    assert {r["profile"] for r in rows if r["set"] == "train"} == {n for n, _ in training_protocols()}
    # every window row: the true rate is the change over the window
    r0 = rows[0]
    dt = (float(r0["t1_days"]) - float(r0["t0_days"])) * 86400.0
    rate = (float(r0["theta1_per_C"]) - float(r0["theta0_per_C"])) / dt
    assert float(r0["dtheta_dt_true"]) == pytest.approx(rate, rel=1e-4)


def test_fit_quality(study):
    _, s = study
    tr, ho = s["train"], s["heldout"]
    # rate regressions (measured: 0.66 / 0.74 training, 0.69 / 0.74 held-out)
    assert tr["r2_theta_rate"] > 0.6 and tr["r2_R_rate"] > 0.7
    assert ho["r2_theta_rate"] > 0.6 and ho["r2_R_rate"] > 0.7
    # predicted trajectories on held-out protocols (measured: 0.85 / 0.81)
    assert ho["r2_q_trajectory"] > 0.8 and ho["r2_r_trajectory"] > 0.75
    # well-posed least squares on scaled columns
    assert tr["cond_theta"] < 1e3 and tr["cond_R"] < 1e3


def test_heldout_fade_errors(study):
    _, s = study
    prof = s["heldout"]["profiles"]
    # one-year fade on every held-out protocol within 1.5 points (measured max 1.41, at 45 degC)
    for name, e in prof.items():
        assert abs(e["q_final_err_pp"]) < 1.5, name
        assert e["q_max_abs_err_pp"] < 3.0, name
        assert abs(e["r_final_err_pp"]) < 5.0, name
    # the paper's window at 25 degC: within 0.5 points (measured 0.19, 0.04, 0.06)
    paper = [prof[f"paper_{c}"] for c in ("0.5C", "1C", "2C")]
    for e in paper:
        assert abs(e["q_final_err_pp"]) < 0.5
    # truth and model agree on the ranking of the charging rates
    true = [e["fade_true_pct"] for e in paper]
    pred = [e["fade_pred_pct"] for e in paper]
    assert true == sorted(true) and pred == sorted(pred)
    assert true[0] == pytest.approx(11.47, abs=0.1) and true[2] == pytest.approx(13.07, abs=0.1)


def test_coefficients_signs_and_cache(study):
    _, s = study
    kt, kr = s["coefficients"]["K_theta"], s["coefficients"]["K_R"]
    assert kt[3] < 0  # charging (I < 0) faster makes theta grow faster: capacity fade
    assert kt[2] > 0  # warmer: faster capacity fade
    assert kr[2] > 0  # warmer: faster resistance growth
    assert kt[0] < 0  # fade slows down as the cell ages (break-in and calendar saturate)
    # cosim/aging/coefficients.py is this identification (regenerate: python -m cosim.aging.identify)
    assert np.allclose(IDENTIFIED.K_theta, kt, rtol=1e-6, atol=0)
    assert np.allclose(IDENTIFIED.K_R, kr, rtol=1e-6, atol=0)
