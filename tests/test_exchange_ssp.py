"""The closed loop as an SSP archive: written by ``cosim export-ssp`` (SSP 2.0 by default,
1.0 on request), validated against the schema of its version, run by this project's master
and (SSP 1.0, the only version fmpy reads) by fmpy's ``simulate_ssp`` (Jacobi).

Claims: the master running the .ssp reproduces the same loop built by hand (identical);
in Jacobi/sampled mode it reproduces fmpy's simulate_ssp exactly; the Gauss-Seidel run
with the controller's direct feedthrough differs from the Jacobi one by the one-sample
measurement delay only (final SOC within 0.005, both charge to the target); a foreign
plant's port map becomes ssc:LinearTransformation elements that the master applies.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from cosim.cli import main
from cosim.exchange.controller_fmu import controller_block, export_controller
from cosim.exchange.pfmu import build_fmu
from cosim.exchange.portmap import PlantMap
from cosim.exchange.ssp import read_ssp, run_ssp, simulate_with_fmpy, write_ssp
from cosim.fmu import FmuBlock
from cosim.master import System

ROOT = Path(__file__).resolve().parents[1]
ECM = ROOT / "models" / "foreign" / "ecm2rc"


@pytest.fixture(scope="module")
def ctrl_fmu(tmp_path_factory):
    return export_controller(tmp_path_factory.mktemp("sspctrl") / "ChargeController.fmu")


@pytest.fixture(scope="module")
def archive(battery_fmu, ctrl_fmu, tmp_path_factory):
    # coolant unconnected so that fmpy's simulate_ssp (all connectors 0.0 before the
    # first step) does not hand the plant T_inf = 0 K
    return write_ssp(tmp_path_factory.mktemp("ssp") / "loop.ssp", battery_fmu, ctrl_fmu,
                     soc0=0.6, stop_time=1200.0, coolant=False, ssp_version="1.0")


@pytest.fixture(scope="module")
def archive2(battery_fmu, ctrl_fmu, tmp_path_factory):
    """The same loop as SSP 2.0 (the default version)."""
    return write_ssp(tmp_path_factory.mktemp("ssp2") / "loop.ssp", battery_fmu, ctrl_fmu,
                     soc0=0.6, stop_time=1200.0, coolant=False)


@pytest.fixture(scope="module")
def runs(archive):
    return {"gs": run_ssp(archive), "jacobi": run_ssp(archive, method="jacobi", sampled=True),
            "fmpy": simulate_with_fmpy(archive)}


def test_archive_is_valid_ssp(archive, battery_fmu, ctrl_fmu):
    ssd = read_ssd(str(archive), validate=True)
    names = [e.name for e in ssd.system.elements]
    assert names == ["plant", "controller"]
    with zipfile.ZipFile(archive) as z:
        assert {"SystemStructure.ssd", "resources/Battery.fmu",
                "resources/ChargeController.fmu"} <= set(z.namelist())
    s = read_ssp(archive)
    assert s.version == "1.0"
    conns = {(a, b) for a, b, _ in s.connections}
    assert ("ChargingLoop.plant.V_t", "ChargingLoop.controller.V_t") in conns
    assert ("ChargingLoop.controller.I_cmd", "ChargingLoop.plant.I") in conns
    plant = s.component("plant")
    ctrl = s.component("controller")
    assert plant.parameters == {"SOC": 0.6}
    assert ctrl.hints == {"directFeedthrough": True, "initFirst": True}
    assert s.stop_time == 1200.0 and s.step == 1.0


def test_master_runs_the_archive_like_the_hand_built_loop(runs, battery_fmu, ctrl_fmu):
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu, inputs=["I"], outputs=["V_t", "T", "SOC"],
                   start={"SOC": 0.6}))
    s.add(controller_block(ctrl_fmu, name="controller"))
    for a, b in [("plant.V_t", "controller.V_t"), ("plant.T", "controller.T"),
                 ("controller.I_cmd", "controller.I"), ("controller.I_cmd", "plant.I")]:
        s.connect(a, b)
    ref = s.run(1200.0)
    r = runs["gs"]
    for n in ("plant.SOC", "plant.T", "plant.V_t", "controller.I_cmd"):
        assert np.array_equal(r[n], ref[n]), n
    assert r.final("plant.SOC") == pytest.approx(0.98, abs=5e-3)


def test_ssp_2_archive_runs_like_the_1_0_one(archive2, runs):
    s = read_ssp(archive2)
    assert s.version == "2.0"
    with zipfile.ZipFile(archive2) as z:
        assert b'version="2.0"' in z.read("SystemStructure.ssd")[:400]
    r, ref = run_ssp(archive2), runs["gs"]
    assert r.names == ref.names
    for n in r.names:
        assert np.array_equal(r[n], ref[n]), n


def test_jacobi_master_reproduces_fmpy_simulate_ssp(runs):
    jac, f = runs["jacobi"], runs["fmpy"]
    n = len(f)  # fmpy records t0 .. t_end - h, the master t0 .. t_end
    assert len(jac) == n + 1
    common = [x for x in f.dtype.names if x != "time" and f"ChargingLoop.{x}" in jac.names]
    assert len(common) >= 10
    for x in common:
        assert np.abs(jac[x][:n] - f[x]).max() <= 1e-12, x
    assert f["plant.SOC"][-1] == pytest.approx(0.98, abs=5e-3)


def test_gauss_seidel_differs_from_jacobi_by_the_sample_delay(runs):
    gs, f = runs["gs"], runs["fmpy"]
    n = len(f)
    d_soc = np.abs(gs["plant.SOC"][:n] - f["plant.SOC"]).max()
    # not the same run (the Jacobi controller acts on the previous sample) ...
    assert d_soc > 1e-4
    # ... but the same charge: both end at the target, peak temperatures close
    assert abs(gs.final("plant.SOC") - f["plant.SOC"][-1]) < 5e-3
    assert abs(gs["plant.T"].max() - f["plant.T"].max()) < 0.5


def test_foreign_plant_archive_applies_the_map(ctrl_fmu, tmp_path):
    fmu = build_fmu(ECM / "ThermalEcm2RC.py", tmp_path / "ThermalEcm2RC.fmu")
    pm = PlantMap.load(ECM / "ThermalEcm2RC.toml")
    path = write_ssp(tmp_path / "ecm.ssp", fmu, ctrl_fmu, plant_map=pm, soc0=0.6, T0=298.15,
                     stop_time=1500.0, controller_parameters={"mode1": 2, "c_rate": 1.0})
    s = read_ssp(path)
    lt = {(a, b): pm_ for a, b, pm_ in s.connections}
    assert lt[("ChargingLoop.plant.t_cell", "ChargingLoop.controller.T")].offset == pytest.approx(273.15)
    assert lt[("ChargingLoop.controller.I_cmd", "ChargingLoop.plant.i_chg")].gain == -1.0
    assert s.component("plant").parameters["soc_init_pct"] == pytest.approx(60.0)
    r = run_ssp(path)
    assert np.all(r["plant.i_chg"][1:200] > 0.5)  # charging, in the plant's own sign
    assert r["plant.soc_pct"][-1] == pytest.approx(98.0, abs=1.0)
    assert r["plant.u_term"].max() <= 3.6 + 5e-3


def test_cli_export_ssp(battery_fmu, ctrl_fmu, tmp_path, capsys):
    out = tmp_path / "cli.ssp"
    rc = main(["export-ssp", "--plant", str(battery_fmu), "--controller", str(ctrl_fmu),
               "--out", str(out), "--mode1", "cccv", "--c-rate", "2", "--stop-time", "300"])
    assert rc == 0 and out.is_file()
    s = read_ssp(out)  # validated against the SSP 2.0 schema
    assert s.version == "2.0"
    ctrl = s.component("controller")
    assert ctrl.parameters["mode1"] == 2 and ctrl.parameters["c_rate"] == 2.0
    r = run_ssp(out)
    assert r["controller.I_cmd"][10] == pytest.approx(-2.0 * 3921.0 / 3600.0)


def test_cli_export_ssp_with_a_mapped_plant_says_when_the_nominal_cell_is_used(ctrl_fmu, tmp_path,
                                                                                capsys):
    """A foreign plant is another cell: without --cell the controller FMU runs the nominal
    cell, and export-ssp says so in one line on stderr; with --cell it says nothing."""
    fmu = build_fmu(ECM / "ThermalEcm2RCVariant.py", tmp_path / "Variant.fmu",
                    project_files=[ECM / "ThermalEcm2RC.py"])
    mapfile = ECM / "ThermalEcm2RCVariant.toml"
    base = ["export-ssp", "--map", str(mapfile), "--plant", str(fmu), "--controller", str(ctrl_fmu)]
    assert main(base + ["--out", str(tmp_path / "nominal.ssp")]) == 0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "warning" in lines[0] and "without --cell" in lines[0] and "nominal cell" in lines[0]
    assert str(mapfile) in lines[0] and "2.0-3.6 V" in lines[0]
    assert "cell_file" not in read_ssp(tmp_path / "nominal.ssp").component("controller").parameters
    cell = ROOT / "results" / "foreign-plants" / "ecm2rc" / "cell.toml"
    assert main(base + ["--cell", str(cell), "--out", str(tmp_path / "cell.ssp")]) == 0
    assert capsys.readouterr().err == ""
    params = read_ssp(tmp_path / "cell.ssp").component("controller").parameters
    assert params["cell_file"] == str(cell.resolve())


def test_the_exchange_readme_table_is_what_the_runs_give(runs):
    """cosim/exchange/README.md, "Our loop, our master and fmpy": the final SOCs and the
    largest differences as the table shows them (issue 22: it said 0.98227)."""
    import re

    text = (ROOT / "cosim" / "exchange" / "README.md").read_text()
    gs, jac, f = runs["gs"], runs["jacobi"], runs["fmpy"]
    n = len(f)
    rows = {
        r"\| fmpy `simulate_ssp` \(Jacobi\) \| ([\d.]+) \| - \|": [f"{f['plant.SOC'][-1]:.5f}"],
        r"\| this master, `--jacobi` \| ([\d.]+) \| ([\d.]+) \(all common signals": [
            f"{jac.final('plant.SOC'):.5f}",
            f"{max(np.abs(jac[x][:n] - f[x]).max() for x in ('plant.SOC', 'plant.T', 'plant.V_t')):.1f}"],
        (r"\| this master, Gauss-Seidel \+ direct feedthrough \| ([\d.]+) \| SOC ([\d.]+), T ([\d.]+) K, "
         r"V_t ([\d.]+) V, I_cmd ([\d.]+) A"): [
            f"{gs.final('plant.SOC'):.5f}", f"{np.abs(gs['plant.SOC'][:n] - f['plant.SOC']).max():.4f}",
            f"{np.abs(gs['plant.T'][:n] - f['plant.T']).max():.3f}",
            f"{np.abs(gs['plant.V_t'][:n] - f['plant.V_t']).max():.3f}",
            f"{np.abs(gs['controller.I_cmd'][:n] - f['controller.I_cmd']).max():.2f}"],
    }
    for phrase, measured in rows.items():
        m = re.search(phrase, text)
        assert m, phrase
        assert list(m.groups()) == measured, (m.group(0), measured)
