"""The unchanged controller against a higher-fidelity foreign plant: PyBaMM's SPMe with a
lumped thermal model (Prada2013 LFP scaled to 1.1 Ah), exported with pythonfmu
(models/foreign/pybamm_lfp), current positive on charge, degC, a fault-heat input.

The runs happen in one subprocess (this file with ``--worker``): PyBaMM/casadi loaded
into a process through an FMU were seen to crash at interpreter exit, so the worker
writes its results as JSON and leaves with ``os._exit(0)``; the tests assert on the JSON.
The FMU is built once per session. The controller is designed from its model of this
cell (``PybammSPMeLFP_cell.toml``: OCV of the Prada2013 electrodes, capacity, R0) - the
model a user would identify for a foreign cell; the controller code is unchanged.

Claims: LQ and CCCV charge 0.6 -> target within the V, I, T limits; a 5 W fault is
detected within 60 s and Mode 2 keeps T below 50 degC; no false alarm without a fault;
``check-plant`` passes; the cell file matches the running FMU.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "models" / "foreign" / "pybamm_lfp"
SOURCE = HERE / "PybammSPMeLFP.py"
MAP = HERE / "PybammSPMeLFP.toml"
CELL = HERE / "PybammSPMeLFP_cell.toml"
SOC0, SOC_R = 0.6, 0.98
T_FAULT, F_FAULT = 300.0, 5.0
ESTIMATOR = {"sigma_theta0_rel": 0.02, "sigma_V_model": 0.02}


def _worker(fmu: str, out: str) -> None:
    """Runs in the subprocess: check-plant, LQ and CCCV charges, a fault run -> JSON."""
    import time

    import numpy as np

    sys.path.insert(0, str(ROOT))
    from cosim.cell import load_cell
    from cosim.control import CellModel, ChargeController, GainTable, LQDesign
    from cosim.exchange.check_plant import check_plant
    from cosim.exchange.portmap import PlantMap
    from cosim.master import System

    model = CellModel(load_cell(CELL))
    pm = PlantMap.load(MAP)
    res: dict = {}
    t0 = time.perf_counter()
    rep = check_plant(fmu, pm, soc0=0.5, model=model)
    res["check"] = {"ok": rep.ok, "text": rep.text(), "values": rep.values,
                    "wall_s": time.perf_counter() - t0}
    table = GainTable(LQDesign(model))

    def run(mode1, fault, t_end, c_rate=1.0):
        s = System(1.0)
        mp = pm.instantiate(fmu, soc0=SOC0, T0=model.T_ambient)
        s.add(mp.block)
        s.add(ChargeController("charger", model=model, mode1=mode1, table=table, soc_r=SOC_R,
                               c_rate=c_rate, estimator=ESTIMATOR))
        mp.connect_charger(s)
        if fault:
            mp.at(s, T_FAULT, "f", F_FAULT)
        else:
            s.stop_when(lambda t, v: t > 10.0 and v["charger.I_cmd"] == 0.0, name="charged")
        w0 = time.perf_counter()
        r = s.run(t_end)
        wall = time.perf_counter() - w0
        V, T, soc = (mp.signal(r, x) for x in ("V_t", "T", "SOC"))
        mode = r["charger.mode"]
        return {
            "wall_s": wall, "steps": len(r) - 1, "t_end": float(r.t_end),
            "stop": r.stop.name if r.stop else None,
            "soc0": float(soc[0]), "soc_end": float(soc[-1]), "V_max": float(V.max()),
            "T_max": float(T.max()), "I_min": float(r["charger.I_cmd"].min()),
            "I_max": float(r["charger.I_cmd"].max()),
            "mode_before_fault": float(mode[r.time < T_FAULT].max()),
            "mode_max": float(mode.max()),
            "t_detect": float(r.time[np.argmax(mode == 2.0)]) if mode.max() == 2.0 else None,
            "f_hat_abs_max_before": float(np.abs(r["charger.f_hat"][r.time < T_FAULT]).max()),
            "T_inf_min": float(r["charger.T_inf_cmd"].min()),
        }

    res["lq"] = run("lq", False, 1600.0)
    res["cccv"] = run("cccv", False, 1600.0, c_rate=1.0)
    res["fault"] = run("lq", True, 700.0)
    Path(out).write_text(json.dumps(res))


@pytest.fixture(scope="session")
def pybamm_fmu(tmp_path_factory):
    pytest.importorskip("pybamm")
    from cosim.exchange.pfmu import build_fmu

    return build_fmu(SOURCE, tmp_path_factory.mktemp("pybamm") / "PybammSPMeLFP.fmu")


@pytest.fixture(scope="module")
def results(pybamm_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("pybamm_runs") / "results.json"
    env = dict(os.environ, PYBAMM_DISABLE_TELEMETRY="true")
    proc = subprocess.run([sys.executable, __file__, "--worker", str(pybamm_fmu), str(out)],
                          capture_output=True, text=True, timeout=900, env=env, cwd=str(ROOT))
    if not out.exists():
        pytest.fail(f"PyBaMM worker wrote no results (exit {proc.returncode}):\n"
                    f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(out.read_text())


def test_check_plant_passes(results):
    c = results["check"]
    assert c["ok"], c["text"]
    v = c["values"]
    # the cell file the controller is designed from matches the running plant: rest OCV
    from cosim.cell import load_cell

    cell = load_cell(CELL)
    assert v["V_rest"] == pytest.approx(float(cell.ocv(0.5)), abs=2e-3)
    assert v["dSOC_charge"] == pytest.approx(v["dSOC_expected"], rel=0.01)
    assert v["dT_fault"] == pytest.approx(v["dT_fault_expected"], rel=0.05)


@pytest.mark.parametrize("which", ["lq", "cccv"])
def test_charges_to_the_target_within_limits(results, which):
    r = results[which]
    assert r["stop"] == "charged"
    assert r["soc0"] == pytest.approx(SOC0, abs=1e-3)
    # the estimator's SOC (one-RC model on an SPMe plant) decides the stop: +-0.025
    assert r["soc_end"] == pytest.approx(SOC_R, abs=0.025)
    assert r["V_max"] <= 3.6 + 5e-3
    assert r["I_max"] <= 0.0 and r["I_min"] >= -4.356 - 1e-12
    assert r["T_max"] <= 318.15
    assert r["mode_max"] == 1.0  # no false alarm
    assert r["f_hat_abs_max_before"] < 1.0


def test_fault_detected_within_60_s_and_temperature_below_50_degC(results):
    r = results["fault"]
    assert r["mode_before_fault"] == 1.0
    assert r["t_detect"] is not None and T_FAULT < r["t_detect"] <= T_FAULT + 60.0
    assert r["T_max"] < 323.15
    assert r["T_inf_min"] < 298.15 - 10.0  # Mode 2 commanded cold coolant


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "--worker":
    try:
        _worker(sys.argv[2], sys.argv[3])
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
