"""`cosim run aging-fit`: identify K_theta1..5 and K_R1..5 of Eqs. (5)-(6) by linear least
squares from the "true" blast-lite degradation (Sec. 4.1); report fit quality and the
error on held-out profiles (:func:`cosim.aging.identify.run_aging_fit`)."""
from __future__ import annotations

from pathlib import Path

from ..aging.coefficients import IDENTIFIED
from ..aging import identify
from .report import markdown_table, write_report, write_summary


def run(out: Path, quick: bool = False) -> dict:
    out = Path(out)
    summary = identify.run_aging_fit(out, days=60.0, n_train=8) if quick else identify.run_aging_fit(out)
    tr, ho = summary["train"], summary["heldout"]
    rows = [["theta rate R^2", tr["r2_theta_rate"], ho["r2_theta_rate"]],
            ["R rate R^2", tr["r2_R_rate"], ho["r2_R_rate"]]]
    fit = markdown_table(["quality", "training", "held-out"], rows)
    coeffs = summary["coefficients"]
    ctab = markdown_table(["i", "K_theta_i", "K_R_i", "stored K_theta_i", "stored K_R_i"],
                          [[i + 1, coeffs["K_theta"][i], coeffs["K_R"][i], IDENTIFIED.K_theta[i],
                            IDENTIFIED.K_R[i]] for i in range(5)])
    write_summary(out, summary)
    write_report(out, "Aging model identification (Eqs. (5)-(6))", [
        ("Fit", fit + f"\n\nHeld-out one-year fade error: at most {ho['q_final_abs_err_pp_max']:.2f} "
                      f"percentage points (largest during the year {ho['q_max_abs_err_pp_max']:.2f}); "
                      f"resistance-rise error at most {ho['r_final_abs_err_pp_max']:.2f} points."),
        ("Coefficients (SI: theta in 1/C, R in Ohm, T in K, I in A, s)", ctab +
         "\n\nThe controllers use the stored coefficients (cosim/aging/coefficients.py)."),
        ("Figure", "![held-out](heldout.png)"),
        ("Paper", "Sec. 4.1: K_theta_i and K_R_i identified by linear least squares from NREL's model as "
                  "'true' degradation; the paper gives neither the coefficients nor the fit quality."),
    ])
    return summary
