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
