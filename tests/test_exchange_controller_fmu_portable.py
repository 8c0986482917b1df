"""The controller FMU away from the checkout that made it (issue 19, item 1).

Each FMU is exported here, copied into a temporary folder and run by a host process
under ``env -i`` (only ``PATH`` and what a case sets), with the worker started by an
interpreter from a fresh virtual environment that holds numpy and scipy and nothing
else: the FMU must bring every ``cosim`` module and data file its worker needs. The
outputs must equal those of the Python block (:class:`cosim.control.ChargeController`)
on the host's schedule within 1e-12, FMI 2.0 and 3.0, and the FMU's log must say which
interpreter ran the worker and why.

Hosts are a parameter (:data:`HOSTS`): ``fmpy`` (``tests/_fmpy_host.py``: fmpy's
``simulate_fmu`` in a Python process that only hosts the FMU) and ``c``, the project's C
host ``cosim-host`` (:func:`c_host`: no Python in the host process), with the same call
and the same schedule.

The fresh environments need pip to reach a package index (or its cache); without one
these tests are skipped, saying so.
"""
from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.control import DEFAULT_MODEL, ChargeController, GainTable, LQDesign
from cosim.exchange.bundle import unresolved_imports
from cosim.exchange.controller_fmu import export_controller, worker_bundle
from cosim.fmu import FmuBlock
from cosim.master import System

TOL = 1e-12
OUT = ("I_cmd", "T_inf_cmd", "mode", "f_hat")
HERE = Path(__file__).resolve().parent
SYSTEM_PATH = "/usr/local/bin:/usr/bin:/bin"


# --------------------------------------------------------------------------- hosts
def fmpy_host(fmu: Path, inputs: Path, outputs: Path, env: dict, cwd: Path) -> subprocess.CompletedProcess:
    """tests/_fmpy_host.py in this test's Python (it has fmpy), under ``env -i``."""
    return subprocess.run(["env", "-i", *[f"{k}={v}" for k, v in env.items()], sys.executable,
                           str(HERE / "_fmpy_host.py"), str(fmu), str(inputs), str(outputs)],
                          cwd=cwd, capture_output=True, text=True, timeout=300, check=False)


def c_host(fmu: Path, inputs: Path, outputs: Path, env: dict, cwd: Path) -> subprocess.CompletedProcess:
    """The project's C host ``cosim-host`` (models/host) under ``env -i``, on the FMU
    extracted next to it: inputs of t_k held over [t_k, t_k+1), outputs at every 1 s
    communication point (the schedule of fmpy_host)."""
    from cosim.fmu.host import build_host, extract, host_command

    exe = build_host()
    folder = extract(fmu, cwd / (fmu.stem + "_extracted"))
    stop = float(np.genfromtxt(inputs, delimiter=",", names=True)["time"][-1])
    cmd = host_command(exe, folder, stop_time=stop, step=1.0, input_file=inputs, interpolation="hold",
                       output_file=outputs, output_variables=list(OUT), log_level="info")
    return subprocess.run(["env", "-i", *[f"{k}={v}" for k, v in env.items()], *cmd],
                          cwd=cwd, capture_output=True, text=True, timeout=300, check=False)


#: host name -> runner(fmu, inputs.csv, outputs.csv, environment, working folder)
HOSTS = {"fmpy": fmpy_host, "c": c_host}


# --------------------------------------------------------------------------- fresh interpreters
def _fresh_venv(base_python: str, folder: Path, pins: list[str]) -> Path:
    """A virtual environment of ``base_python`` with numpy and scipy only (``pins`` first,
    unpinned if those versions are not to be had); skips when pip cannot install them."""
    clean = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}  # no PYTHONPATH
    proc = subprocess.run([base_python, "-m", "venv", str(folder)], capture_output=True, text=True, env=clean, check=False)
    if proc.returncode != 0:
        pytest.skip(f"{base_python} cannot make a virtual environment: {proc.stderr.strip()[-300:]}")
    py = folder / "bin" / "python"
    for spec in (pins, ["numpy", "scipy"]):
        proc = subprocess.run([str(py), "-m", "pip", "install", "--quiet", *spec],
                              capture_output=True, text=True, timeout=600, env=clean, check=False)
        if proc.returncode == 0:
            break
    else:
        pytest.skip("cannot install numpy and scipy into a fresh virtual environment (no package "
                    f"index or pip cache reachable?): {proc.stderr.strip()[-300:]}")
    listed = subprocess.run([str(py), "-m", "pip", "list", "--format=freeze"], capture_output=True,
                            text=True, check=True, env=clean).stdout.lower()
    assert "battery-cosim" not in listed and "fmpy" not in listed
    return py


def _python310() -> str | None:
    """A Python 3.10 on this machine, if any (COSIM_TEST_PYTHON310, PATH, pyenv)."""
    candidates = [os.environ.get("COSIM_TEST_PYTHON310", ""), "python3.10"]
    candidates += sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.10*/bin/python3.10")))
    for c in filter(None, candidates):
        try:
            out = subprocess.run([c, "-c", "import sys; print(sys.version_info[:2] == (3, 10))"],
                                 capture_output=True, text=True, timeout=30, check=False)
        except OSError:
            continue
        if out.returncode == 0 and out.stdout.strip() == "True":
            return c
    return None


@pytest.fixture(scope="module")
def bare_python(tmp_path_factory) -> Path:
    """Python of this test's version with numpy and scipy (the versions of this process)."""
    import scipy

    base = str(Path(sys.base_prefix) / "bin" / "python3")
    return _fresh_venv(base, tmp_path_factory.mktemp("bare-venv") / "venv",
                       [f"numpy=={np.__version__}", f"scipy=={scipy.__version__}"])


@pytest.fixture(scope="module")
def bare_python310(tmp_path_factory) -> Path:
    base = _python310()
    if base is None:
        pytest.skip("no Python 3.10 on this machine (set COSIM_TEST_PYTHON310)")
    return _fresh_venv(base, tmp_path_factory.mktemp("bare-venv310") / "venv", ["numpy", "scipy"])


# --------------------------------------------------------------------------- the reference
class _Recording(ChargeController):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.seen = []

    def step(self, t, dt, u):
        self.seen.append((t, *u))
        return super().step(t, dt, u)


@pytest.fixture(scope="module")
def measurements(battery_fmu):
    """(time, I, V_t, T) seen by the Python block in a 240 s closed loop with a 5 W fault
    at 120 s (Mode 2 from about 143 s)."""
    table = GainTable(LQDesign(DEFAULT_MODEL))
    ctrl = _Recording("charger", table=table)
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu, inputs=["I", "T_inf", "f"], outputs=["V_t", "T", "SOC"],
                   start={"SOC": 0.6}))
    s.add(ctrl)
    for a, b in [("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"), ("charger.I_cmd", "charger.I"),
                 ("charger.I_cmd", "plant.I"), ("charger.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    s.at(120.0, "plant.f", 5.0)
    s.run(240.0)
    rows = np.array(ctrl.seen)
    ref = ChargeController("charger", table=table)  # on the host's schedule: u of t_{k-1} at t_k
    ref.start(rows[0, 0], rows[0, 1:])
    out = [ref.step(rows[0, 0], 1.0, rows[0, 1:])]
    out += [ref.step(rows[k, 0], 1.0, rows[k - 1, 1:]) for k in range(1, len(rows))]
    out = np.array(out, dtype=float)
    assert out[:, 2].max() == 2.0  # a real run: the fault is detected
    return rows, out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Both FMUs, exported naming an interpreter that does not exist on the 'target'."""
    d = tmp_path_factory.mktemp("exported")
    return {v: export_controller(d / f"ctrl{v}.fmu", v, interpreter="/nonexistent/venv/bin/python3")
            for v in (2, 3)}


def _run(host: str, fmu: Path, rows: np.ndarray, tmp: Path, env: dict):
    """Copy the FMU into a fresh folder, run it there; (process, outputs or None)."""
    site = tmp / "target"
    site.mkdir()
    local = Path(shutil.copy2(fmu, site / fmu.name))
    inputs, outputs = site / "in.csv", site / "out.csv"
    with open(inputs, "w") as f:
        f.write("time,I,V_t,T\n")
        f.writelines(",".join(repr(float(x)) for x in r) + "\n" for r in rows)
    proc = HOSTS[host](local, inputs, outputs, env, site)
    got = np.genfromtxt(outputs, delimiter=",", names=True) if outputs.exists() else None
    return proc, got


def _assert_equal_to_block(got, rows, ref):
    assert np.array_equal(got["time"], rows[:, 0])
    for j, name in enumerate(OUT):
        assert np.abs(got[name] - ref[:, j]).max() <= TOL, name


# --------------------------------------------------------------------------- the tests
def test_bundle_is_closed_and_derived_from_the_code(tmp_path):
    """Every cosim import of every bundled module resolves inside the bundle, and the
    bundle holds the data its modules read (C sources, cell files)."""
    b = worker_bundle()
    b.copy_to(tmp_path)
    assert unresolved_imports(tmp_path) == {}
    names = {p.as_posix() for p in b.files}
    assert {"cosim/exchange/controller_worker.py", "cosim/control/stack.py", "cosim/cell.py",
            "cosim/data/lfp_1p1ah.toml", "cosim/tomlsubset.py"} <= names
    assert any(n.startswith("cosim/_compiled/") and n.endswith(".c") for n in names)  # the compiled stack
    assert not any(n.endswith((".pyc", ".so")) or "/_models/" in n for n in names)
    # the compiled stack is all of its modules or none: every one travels, and the copy's
    # sources give the digest its C files were made from (else the worker runs Python)
    from cosim.compiled import MODULES

    assert set(MODULES) <= set(b.modules)
    stale = subprocess.run([sys.executable, "-B", "-I", "-c", "import sys; sys.path.insert(0, sys.argv[1]); "
                            "import cosim.compiled as c; print(c.stale())", str(tmp_path)],
                           capture_output=True, text=True, cwd=tmp_path, check=False)
    assert (stale.returncode, stale.stdout.strip()) == (0, "[]"), stale.stderr
    # what the worker really imports is inside the bundle (checked in a clean interpreter)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import runpy; "
            "from cosim.exchange.controller_core import ControllerCore; c = ControllerCore(); "
            "c.initialize(0.0); import cosim.exchange.controller_worker; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('cosim'))))")
    proc = subprocess.run([sys.executable, "-B", "-I", "-c", code, str(tmp_path)], capture_output=True,
                          text=True, cwd=tmp_path, check=False)
    assert proc.returncode == 0, proc.stderr
    assert set(proc.stdout.split()) <= set(b.modules)


def test_an_open_bundle_is_reported(tmp_path):
    worker_bundle().copy_to(tmp_path)
    (tmp_path / "cosim" / "ccache.py").unlink()
    assert unresolved_imports(tmp_path) == {"cosim.compiled": {"cosim.ccache"},
                                            "cosim.fmu.handshake": {"cosim.ccache"}}


@pytest.mark.parametrize("host", sorted(HOSTS))
@pytest.mark.parametrize("version", [2, 3])
def test_bare_interpreter_named_by_the_environment(host, version, exported, measurements, bare_python, tmp_path):
    rows, ref = measurements
    env = {"PATH": SYSTEM_PATH, "COSIM_CONTROLLER_PYTHON": str(bare_python)}
    proc, got = _run(host, exported[version], rows, tmp_path, env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    _assert_equal_to_block(got, rows, ref)
    log = proc.stdout + proc.stderr
    assert f"interpreter {bare_python} (from the environment variable COSIM_CONTROLLER_PYTHON)" in log
    assert "/resources/cosim" in log  # the bundled modules ran, not an installed package


@pytest.mark.parametrize("host", sorted(HOSTS))
@pytest.mark.parametrize("version", [2, 3])
def test_python3_on_path_when_the_exported_interpreter_is_not_there(host, version, exported, measurements,
                                                                     bare_python, tmp_path):
    rows, ref = measurements
    env = {"PATH": f"{bare_python.parent}:{SYSTEM_PATH}"}
    proc, got = _run(host, exported[version], rows, tmp_path, env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    _assert_equal_to_block(got, rows, ref)
    log = proc.stdout + proc.stderr
    assert (f"interpreter {bare_python.parent / 'python3'} (python3 on PATH: COSIM_CONTROLLER_PYTHON is "
            "not set and '/nonexistent/venv/bin/python3' named in resources/interpreter.txt does not "
            "exist here)") in log


@pytest.mark.parametrize("host", sorted(HOSTS))
def test_interpreter_txt_is_used_where_it_exists(host, measurements, bare_python, tmp_path):
    rows, ref = measurements
    fmu = export_controller(tmp_path / "c.fmu", 2, interpreter=str(bare_python))
    proc, got = _run(host, fmu, rows[:30], tmp_path, {"PATH": SYSTEM_PATH})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    _assert_equal_to_block(got, rows[:30], ref[:30])
    assert f"interpreter {bare_python} (named in resources/interpreter.txt" in proc.stdout + proc.stderr


@pytest.mark.parametrize("host", sorted(HOSTS))
def test_no_interpreter_at_all_is_an_error_naming_the_three_places(host, exported, measurements, tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    (empty / "env").symlink_to(shutil.which("env"))
    proc, _ = _run(host, exported[2], measurements[0][:5], tmp_path, {"PATH": str(empty)})
    assert proc.returncode != 0
    log = proc.stdout + proc.stderr
    assert "COSIM_CONTROLLER_PYTHON is not set" in log and "interpreter.txt" in log
    assert "no python3 on PATH" in log


@pytest.mark.parametrize("host", sorted(HOSTS))
@pytest.mark.parametrize("version", [2, 3])
def test_without_a_c_compiler_the_python_stack_runs_and_the_log_says_so_once(host, version, exported,
                                                                              measurements, bare_python,
                                                                              tmp_path):
    rows, ref = measurements
    cache = tmp_path / "empty-cache"  # nothing compiled before
    env = {"PATH": SYSTEM_PATH, "COSIM_CONTROLLER_PYTHON": str(bare_python), "CC": "/nonexistent/cc",
           "COSIM_CACHE_DIR": str(cache)}
    proc, got = _run(host, exported[version], rows[:60], tmp_path, env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    _assert_equal_to_block(got, rows[:60], ref[:60])
    log = proc.stdout + proc.stderr
    assert log.count("the Python controller stack runs instead") == 1, log
    assert "'/nonexistent/cc' not found" in log
    assert not list(cache.rglob("*.so"))


@pytest.mark.parametrize("host", sorted(HOSTS))
def test_python310_worker(host, exported, measurements, bare_python310, tmp_path):
    """The worker on Python 3.10 (no tomllib: the cell file is read by cosim.tomlsubset)."""
    rows, ref = measurements
    env = {"PATH": SYSTEM_PATH, "COSIM_CONTROLLER_PYTHON": str(bare_python310)}
    proc, got = _run(host, exported[2], rows, tmp_path, env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Python 3.10" in proc.stdout + proc.stderr
    _assert_equal_to_block(got, rows, ref)


def test_the_fmu_carries_the_bundle_and_the_launcher(exported):
    names = set(zipfile.ZipFile(exported[2]).namelist())
    assert {f"resources/{p.as_posix()}" for p in worker_bundle().files} <= names
    assert "resources/controller_worker_main.py" in names
