"""SSPs of FMUs that fail fmpy's semantic checks (issue 22): the SSP path reads model
descriptions as leniently as ``FmuBlock`` does (the FMI schema decides; fmpy's checks
are a warning naming the component), ``--strict`` refuses them. The FMUs are the
OMSimulator test suite's Simulink ``embrace`` (an Enumeration input declared continuous)
and Hopsan ``acvs_compositeModel`` exports, each wrapped here in an SSD of its own."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.exchange.ssp import SspError, read_ssp, run_ssp
from tests.corpus.shared import corpus

ROOT = Path(__file__).resolve().parents[1]


def wrap(fmu: Path, dest: Path, connectors: list[tuple[str, str]], stop: float, version: str) -> Path:
    """An SSP archive of one component holding ``fmu`` (connectors: (name, kind))."""
    c = "".join(f'<ssd:Connector name="{n}" kind="{k}"><ssc:Real/></ssd:Connector>' for n, k in connectors)
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" name="w" version="{version}">
  <ssd:System name="root">
    <ssd:Elements>
      <ssd:Component name="fmu" source="resources/{fmu.name}">
        <ssd:Connectors>{c}</ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{stop:g}"/>
</ssd:SystemStructureDescription>"""
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu, f"resources/{fmu.name}")
    return dest


@pytest.fixture(scope="module")
def embrace(tmp_path_factory):
    fmu = corpus("tools", "embrace__0002_ECS_SW.fmu")
    return wrap(fmu, tmp_path_factory.mktemp("embrace") / "embrace.ssp",
                [("Input.TLiquid", "input"), ("TCoolingPack", "output")], 10.0, "1.0")


@pytest.fixture(scope="module")
def acvs(tmp_path_factory):
    fmu = corpus("tools", "acvs_compositeModel__FMU_16_aero_interface.fmu")
    return wrap(fmu, tmp_path_factory.mktemp("acvs") / "acvs.ssp",
                [("u.out.y", "input"), ("qTA.out.y", "input"), ("p_P.in.y", "output"),
                 ("uA.in.y", "output")], 1.0, "2.0")


def test_embrace_runs_to_its_stop_time_with_a_warning(embrace):
    """The Simulink FMU's model description fails fmpy's check (Enumeration input with
    variability continuous); it runs as FmuBlock runs it, at its own fixed step."""
    flat = read_ssp(embrace)
    warn = [n for n in flat.notes if n.startswith("warning: ")]
    assert len(warn) == 1 and "'root.fmu'" in warn[0] and "Input.Aircraft_State" in warn[0]
    assert "--strict" in warn[0]
    step = 1.0 / 30.0  # the FMU's FixedStepDiscrete step (its DefaultExperiment stepSize)
    r = run_ssp(embrace, step=step, flat=flat)
    assert r.error is None and r.stop is None
    assert r.t_end == pytest.approx(10.0, abs=1e-9)
    assert len(r) == round(10.0 / step) + 1
    # the same FMU alone in fmpy (its own reader, validation off) gives the same output
    import fmpy

    ref = fmpy.simulate_fmu(str(corpus("tools", "embrace__0002_ECS_SW.fmu")), validate=False,
                            stop_time=10.0, output_interval=step, output=["TCoolingPack"])
    T = r["root.fmu.TCoolingPack"]
    assert len(T) == len(ref) and np.all(np.isfinite(T))
    assert np.array_equal(T, ref["TCoolingPack"])


def test_embrace_is_refused_with_strict(embrace):
    with pytest.raises(SspError, match=r"component 'root\.fmu'.*Input\.Aircraft_State.*--strict"):
        read_ssp(embrace, strict=True)


def test_acvs_composite_model_runs_to_its_stop_time(acvs):
    """Hopsan's FMU (SSP 2.0 around it): no stop time in its own DefaultExperiment, the
    SSD gives 1 s; inputs at 0 keep the outputs at their start values."""
    r = run_ssp(acvs, step=1e-3)
    assert r.error is None and r.t_end == pytest.approx(1.0, abs=1e-12)
    for n in ("root.fmu.p_P.in.y", "root.fmu.uA.in.y"):
        assert np.all(np.isfinite(r[n])), n


def _cosim(*argv):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, argv)], env=env,
                          capture_output=True, text=True, timeout=300, check=False)


def test_run_ssp_warns_in_one_line_and_strict_refuses_in_one(embrace, tmp_path):
    out = tmp_path / "embrace.csv"
    p = _cosim("run-ssp", embrace, "--step", 1.0 / 30.0, "--csv", out)
    assert p.returncode == 0, p.stderr
    warn = [x for x in p.stderr.splitlines() if "warning" in x]
    assert len(warn) == 1 and warn[0].startswith("cosim run-ssp: warning: component 'root.fmu'")
    assert "Traceback" not in p.stderr and out.is_file()
    assert "root.fmu.TCoolingPack: final 313" in p.stdout
    p = _cosim("run-ssp", embrace, "--strict", "--csv", tmp_path / "new" / "x.csv")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "refused: --strict" in p.stderr and not (tmp_path / "new").exists()
