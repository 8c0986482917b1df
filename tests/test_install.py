"""``pip install .`` works (issue 19, items 4, 5, 7): the wheel, installed into a fresh
virtual environment, runs the commands from a folder far from the checkout.

The wheel is built from a copy of the checkout's files (``git ls-files``), so nothing
stale of an earlier build gets in. It must hold the model sources and the C sources
the package compiles, and no study results; installed, it must build the FMUs, run
``cosim run charge`` to the committed result, every study that needs no optional extra
(``--quick``), ``cosim simulate`` to the in-process result, ``cosim export-controller``,
and refuse the studies and commands whose extra is missing in one line with exit 2.

The fresh environment gets its dependencies from pip's index or cache; without one the
install tests are skipped, saying so. Also here, without a venv: the package list in
pyproject.toml is complete, and the extras' one-line refusals with the module made
unimportable (a meta-path blocker in a subprocess).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from cosim.exchange.controller_fmu import worker_bundle

REPO = Path(__file__).resolve().parents[1]
CLEAN_ENV = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON") and k != "VIRTUAL_ENV"}


def _repo_files() -> list[str]:
    proc = subprocess.run(["git", "-C", str(REPO), "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
                          capture_output=True, check=False)
    if proc.returncode != 0:
        pytest.skip(f"not a git checkout: {proc.stderr.decode()[-200:]}")
    return [f for f in proc.stdout.decode().split("\0") if f and (REPO / f).is_file()]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src") / "battery-cosim"
    for f in _repo_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, src / f)
    dist = src.parent / "dist"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(src)],
                          capture_output=True, text=True, env=CLEAN_ENV, timeout=600, check=False)
    if proc.returncode != 0:
        pytest.skip(f"cannot build the wheel (setuptools >= 77 not reachable?): {proc.stderr.strip()[-400:]}")
    (whl,) = dist.glob("battery_cosim-*.whl")
    return whl


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh virtual environment with the wheel and its dependencies: its bin folder."""
    folder = tmp_path_factory.mktemp("venv") / "venv"
    subprocess.run([str(Path(sys.base_prefix) / "bin" / "python3"), "-m", "venv", str(folder)], check=True,
                   capture_output=True, env=CLEAN_ENV)
    proc = subprocess.run([str(folder / "bin" / "python"), "-m", "pip", "install", "--quiet", str(wheel)],
                          capture_output=True, text=True, env=CLEAN_ENV, timeout=900, check=False)
    if proc.returncode != 0:
        pytest.skip(f"cannot install the wheel's dependencies (no package index or pip cache?): "
                    f"{proc.stderr.strip()[-400:]}")
    return folder / "bin"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The working folder of the installed commands: far from the checkout."""
    return tmp_path_factory.mktemp("elsewhere")


def _cosim(venv: Path, site: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(CLEAN_ENV, PATH=f"{venv}:{os.environ.get('PATH', '/usr/bin:/bin')}",
               XDG_CACHE_HOME=str(site / "cache"), MPLBACKEND="Agg")
    env.pop("COSIM_CACHE_DIR", None)
    return subprocess.run([str(venv / "cosim"), *args], cwd=site, capture_output=True, text=True, env=env,
                          timeout=timeout, check=False)


# --------------------------------------------------------------------------- the wheel itself
def test_wheel_holds_the_sources_and_no_results(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    models = [f for f in _repo_files() if f.startswith("models/")]
    assert models and {"cosim/_models/" + f.removeprefix("models/") for f in models} <= names
    assert not any(n.startswith(("results/", "cosim/scenarios/results/")) or "/results/" in n for n in names)
    assert not any("__pycache__" in n or n.endswith((".pyc", ".so", ".fmu")) for n in names)
    # everything the controller FMU bundles, C sources included, is in the wheel
    assert {p.as_posix() for p in worker_bundle().files} <= names
    assert "cosim/fmu/handshake.c" in names
    assert "cosim/py.typed" in names  # PEP 561: type checkers use the package's hints
    assert not any(n.startswith(("tests/", "benchmarks/", "fmus/")) for n in names)
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    for line in ("License-Expression: MIT", "Author: battery-cosim developers", "Requires-Python: >=3.11",
                 "Classifier: Programming Language :: Python :: 3.11", "Provides-Extra: aging"):
        assert line in meta, line
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)


def test_pyproject_lists_every_package():
    """The explicit package list (needed to map models/ into the package) names every
    folder of cosim/ with an __init__.py, and nothing else but cosim._models."""
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "cosim").rglob("__init__.py")}
    assert listed == found | {"cosim._models"}


# --------------------------------------------------------------------------- installed, elsewhere
def test_installed_charge_matches_the_committed_result(venv, site):
    proc = _cosim(venv, site, "run", "charge", "--out", "X")
    assert proc.returncode == 0, proc.stderr
    got = json.loads((site / "X" / "summary.json").read_text())
    committed = json.loads((REPO / "results" / "charge" / "summary.json").read_text())
    assert got.keys() == committed.keys()
    for protocol, summary in committed.items():
        assert got[protocol]["stop"] == summary["stop"]
        assert got[protocol]["charge_time_s"] == summary["charge_time_s"]
        assert abs(got[protocol]["soc_end"] - summary["soc_end"]) <= 1e-9, protocol
    assert (site / "X" / "charge.png").stat().st_size > 10_000
    # the plant FMUs were built into the per-user cache, not next to the package
    assert {p.name for p in (site / "cache" / "cosim" / "fmus").glob("*.fmu")} == {"Battery.fmu", "Battery-fmi3.fmu"}


def test_installed_build_and_export_controller(venv, site):
    proc = _cosim(venv, site, "build", "--out", "D")
    assert proc.returncode == 0, proc.stderr
    fmus = [line for line in proc.stdout.split() if line.endswith(".fmu")]
    assert fmus == [str(Path("D") / f"{name}{v}.fmu") for name in ("Battery", "Pack-1p12s", "Pack-4p24s")
                    for v in ("", "-fmi3")]
    assert all((site / f).stat().st_size > 10_000 for f in fmus)
    host = [line for line in proc.stdout.split() if not line.endswith(".fmu")]
    assert len(host) == 1 and Path(host[0]).name.startswith("cosim-host")  # the C host, in the cache
    for v, name in (("2", "F.fmu"), ("3", "F3.fmu")):
        proc = _cosim(venv, site, "export-controller", "--fmi", v, "--out", name)
        assert proc.returncode == 0, proc.stderr
        z = zipfile.ZipFile(site / name)
        assert "resources/cosim/exchange/controller_worker.py" in z.namelist()
        assert z.read("resources/interpreter.txt").decode().strip() == str(venv / "python")
    proc = _cosim(venv, site, "build", "--reference")
    assert proc.returncode == 2 and "source checkout" in proc.stderr


def test_installed_simulate_matches_the_checkout(venv, site, tmp_path, battery_fmu):
    from cosim.scenario_file import load_scenario, run_scenario

    scenario = site / "lq.toml"
    scenario.write_text('[scenario]\nname = "lq"\n[system]\nt_end_s = 600.0\n[plant]\nsoc0 = 0.6\n'
                        '[controller]\nkind = "lq"\nsoc_target = 0.98\n'
                        '[[events]]\ntime_s = 300.0\ntarget = "plant.f"\nvalue = 5.0\n')
    proc = _cosim(venv, site, "simulate", "lq.toml", "--out", "S")
    assert proc.returncode == 0, proc.stderr
    got = json.loads((site / "S" / "summary.json").read_text())
    here = run_scenario(load_scenario(scenario), tmp_path / "S")
    assert got["status"] == here["status"] == "completed"
    assert got["t_end_s"] == here["t_end_s"] == 600.0 and got["samples"] == here["samples"]
    assert got["final"]["charger.mode"] == 2.0  # the 5 W fault was detected: a real run
    assert got["final"].keys() == here["final"].keys()
    for key, value in here["final"].items():
        assert abs(got["final"][key] - value) <= 1e-9 * max(1.0, abs(value)), key


def test_installed_studies_without_extras_run(venv, site):
    from cosim.extras import STUDY_EXTRAS
    from cosim.scenarios import STUDIES

    for study in STUDIES:
        if study == "all" or study in STUDY_EXTRAS or study == "charge":
            continue
        proc = _cosim(venv, site, "run", study, "--quick", "--out", f"Q/{study}")
        assert proc.returncode == 0, (study, proc.stderr[-2000:])
        summary = json.loads((site / "Q" / study / "summary.json").read_text())
        assert summary and (site / "Q" / study / "report.md").is_file()


def test_installed_study_modules_find_their_data(venv, site):
    """The studies that need extras import and find every file they read (models/foreign)."""
    code = ("import cosim.scenarios.foreign_plants as f, cosim.scenarios.year, cosim.scenarios.aging_fit, "
            "cosim.scenarios.uncertainty; from cosim.exchange.cli import FOREIGN, _models; "
            "paths = [p for v in f.PLANTS.values() for p in (v[0], *v[1], v[2], v[3])] + "
            "[_models() / s for pair in FOREIGN.values() for s in pair]; "
            "missing = [str(p) for p in paths if not p.is_file()]; "
            "print('site-packages' in str(paths[0]), missing)")
    env = dict(CLEAN_ENV, MPLBACKEND="Agg")
    proc = subprocess.run([str(venv / "python"), "-c", code], cwd=site, capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "True []"


@pytest.mark.parametrize("args, line", [
    (("run", "year", "--quick"), "cosim run year: needs NREL's blast-lite: pip install 'battery-cosim[aging]'"),
    (("run", "foreign-plants", "--quick"),
     "cosim run foreign-plants: needs pythonfmu (FMU export of Python plants): pip install 'battery-cosim[export]'"),
    (("export-foreign",),
     "cosim export-foreign: needs pythonfmu (FMU export of Python plants): pip install 'battery-cosim[export]'"),
    (("bench",), "cosim bench: the benchmarks run from a source checkout of battery-cosim"),
])
def test_installed_missing_extra_is_one_line_exit_2(venv, site, args, line):
    proc = _cosim(venv, site, *args)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(line), proc.stderr


# --------------------------------------------------------------------------- extras, blocked here
_BLOCKER = """
import sys

class _Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked by the test)")
        return None

sys.meta_path.insert(0, _Blocker())
"""


def _cosim_blocking(tmp_path: Path, blocked: set[str], *args: str) -> subprocess.CompletedProcess:
    (tmp_path / "sitecustomize.py").write_text(_BLOCKER.format(blocked=sorted(blocked)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(REPO)]), MPLBACKEND="Agg",
               COSIM_CACHE_DIR=str(tmp_path / "cache"))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=tmp_path, capture_output=True,
                          text=True, env=env, timeout=300, check=False)


@pytest.mark.parametrize("blocked, args, line", [
    ({"blast"}, ("run", "aging-fit", "--quick"), ("cosim run aging-fit: needs NREL's blast-lite: "
                                                 "pip install 'battery-cosim[aging]'")),
    ({"blast"}, ("run", "year"), "cosim run year: needs NREL's blast-lite: pip install 'battery-cosim[aging]'"),
    ({"blast"}, ("run", "year-check", "--quick"), ("cosim run year-check: needs NREL's blast-lite: "
                                                  "pip install 'battery-cosim[aging]'")),
    ({"blast"}, ("run", "uncertainty"), ("cosim run uncertainty: needs NREL's blast-lite: "
                                        "pip install 'battery-cosim[aging]'")),
    ({"blast"}, ("run", "all", "--quick"), "cosim run all: needs NREL's blast-lite: pip install 'battery-cosim[aging]'"),
    ({"pythonfmu"}, ("run", "foreign-plants", "--quick"),
     "cosim run foreign-plants: needs pythonfmu (FMU export of Python plants): pip install 'battery-cosim[export]'"),
    ({"pythonfmu"}, ("export-foreign", "--only", "ecm2rc"),
     "cosim export-foreign: needs pythonfmu (FMU export of Python plants): pip install 'battery-cosim[export]'"),
    ({"pybamm"}, ("run", "foreign-plants"), "cosim run foreign-plants: needs PyBaMM: pip install 'battery-cosim[pybamm]'"),
    ({"distributed", "dask"}, ("sweep", "SPEC", "--scheduler", "tcp://127.0.0.1:1"),
     "cosim sweep: needs dask.distributed: pip install 'battery-cosim[dask]'"),
])
def test_missing_extra_is_one_line_exit_2(tmp_path, blocked, args, line):
    if args[0] == "sweep":
        (tmp_path / "SPEC").write_text('[sweep]\nname = "s"\nfunction = "cosim.sweep.runs:charge_run"\n'
                                       '[fixed]\nsoc0 = 0.6\n')
    proc = _cosim_blocking(tmp_path, blocked, *args)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr == line + "\n"
    assert not (tmp_path / "out").exists()  # refused before any work


def test_quick_foreign_plants_does_not_need_pybamm(tmp_path):
    from cosim.extras import study_extras

    assert study_extras("foreign-plants", quick=True) == ("export",)
    assert study_extras("foreign-plants") == ("export", "pybamm")


def test_run_help_names_the_extras():
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--help"], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(REPO), COLUMNS="200"), check=False)
    assert proc.returncode == 0
    text = proc.stdout
    for study in ("aging-fit", "year", "year-check", "uncertainty", "usage"):
        assert any(line.split()[:1] == [study] and "[needs aging]" in line for line in text.splitlines()), study
    assert "pip install 'battery-cosim[aging]'" in text and "pip install 'battery-cosim[all]'" in text
    charge = next(line for line in text.splitlines() if line.split()[:1] == ["charge"])
    assert "needs" not in charge
