"""`cosim run charge`: the main job of the README, end to end through the CLI."""
import json

from cosim.cell import NOMINAL
from cosim.cli import main


def test_charge_study_writes_results_and_orders_charge_times(tmp_path, battery_fmu):
    assert main(["run", "charge", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in ("optimal", "cccv_0.5C", "cccv_1C", "cccv_2C"):
        s = summary[name]
        assert abs(s["soc_end"] - 0.98) < 0.005, name
        assert s["V_t_max_V"] <= NOMINAL.V_max_V + 0.005, name
        assert s["T_max_K"] < NOMINAL.T_charge_max_K, name
    t = {k: v["charge_time_065_090_s"] for k, v in summary.items()}
    # CC phases: 0.25*Q/I exactly; the LQ charger lies between 2C and 1C (Sec. 4.2)
    assert abs(t["cccv_1C"] - 0.25 * NOMINAL.capacity_C / NOMINAL.one_C_A) < 2.0
    assert t["cccv_2C"] < t["optimal"] < t["cccv_1C"] < t["cccv_0.5C"]
    for f in ("charge.png", "report.md", "charge_optimal.csv"):
        assert (tmp_path / f).stat().st_size > 0
    header = (tmp_path / "charge_optimal.csv").read_text().splitlines()[0]
    assert header.split(",")[0].strip('"') == "time"


def test_charge_prints_its_key_numbers_and_reports_them_with_their_precision(tmp_path, battery_fmu, capsys):
    """Issue 22: the terminal shows the key numbers, report.md the end SOC as 0.9795 (not
    0.98), T in K as the CSV files and summary.json, and the first-minute dip of the
    optimal current explained with the numbers of this run."""
    import re

    from cosim.recorder import read_csv
    from cosim.scenarios.charge import first_minute_replan

    assert main(["run", "charge", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    soc = summary["optimal"]["soc_end"]
    assert f"end SOC (target 0.98): optimal {soc:.4f}" in out
    assert f"T max [K]: optimal {summary['optimal']['T_max_K']:.2f}" in out
    report = (tmp_path / "report.md").read_text()
    row = next(x for x in report.splitlines() if x.startswith("| LQ optimal |"))
    assert f"| {soc:.4f} |" in row and f"| {summary['optimal']['T_max_K']:.2f} |" in row
    assert "| T max [K] |" in report

    class _R:  # the recorded optimal run, as first_minute_replan reads a Result
        def __init__(self, sig):
            self.sig, self.time = sig, sig["time"]

        def __getitem__(self, name):
            return self.sig[name]

    replan = first_minute_replan(_R(read_csv(tmp_path / "charge_optimal.csv")))
    m = re.search(r"up to ([\d.]+) % below the constant optimum, back at (\d+) s", report)
    if replan is None:
        # no re-plan lifts the current by 0.5 % in the first minutes (a re-plan continues
        # from the command in force): the report has no such paragraph
        assert m is None
    else:
        t_rp, dip = replan
        assert 1.0 < t_rp < 300.0 and 0.0 < dip < 0.1
        assert m and m.groups() == (f"{dip * 100:.1f}", f"{t_rp:.0f}")
