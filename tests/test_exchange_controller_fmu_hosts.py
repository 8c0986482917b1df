"""The controller FMU in a C host (the project's ``cosim-host``, models/host: no Python in
the process) and its failure paths.

* the C host with a clean environment (``env -i PATH=...``): the measurements (I, V_t, T)
  of a Python-block closed-loop run, replayed from a CSV, give the outputs of the Python
  block replayed on the same measurements with the host's schedule, to 1e-12, FMI 2.0
  and 3.0; 10 consecutive runs all exit 0.
* a worker killed mid-run, a missing interpreter, an interpreter without numpy: an FMU
  error with a message in the host, never a hang or a crash of the host;
* fmpy's ``simulate_fmu`` (the same schedule) gives the same outputs;
* parameters set by the C host (``--start-value``) reach the stack;
* in fmpy: a worker that hangs (timeout), NaN inputs, reset (live and after a dead
  worker), freeInstance reaps the worker.

The host's Co-Simulation loop applies the inputs of t_k, calls doStep(t_k) and then reads
the outputs at t_{k+1} before it applies the inputs of t_{k+1} (a Jacobi schedule): the
controller samples at t_{k+1} the measurements of t_k, and at t_0 those of t_0. The
reference replays that schedule on :class:`cosim.control.ChargeController`.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.control import ChargeController, DEFAULT_MODEL, GainTable, LQDesign
from cosim.exchange.controller_fmu import export_controller
from cosim.fmu import FmuBlock
from cosim.fmu.host import extract, host_command, read_output
from cosim.master import System
from tests.corpus.shared import host

TOL = 1e-12
OUT = ("I_cmd", "T_inf_cmd", "mode", "f_hat")
CLEAN_PATH = "/usr/local/bin:/usr/bin:/bin"
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("ctrlhost")
    return {2: export_controller(d / "ChargeController.fmu", 2),
            3: export_controller(d / "ChargeController-fmi3.fmu", 3)}


class _Recording(ChargeController):
    """The Python block, recording the measurements it is given at each tick."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.seen = []

    def step(self, t, dt, u):
        self.seen.append((t, *u))
        return super().step(t, dt, u)


@pytest.fixture(scope="module")
def measurements(battery_fmu):
    """(time, I, V_t, T) rows seen by the Python block in a 300 s closed loop with a 5 W
    fault at 150 s (Mode 2 from about 173 s)."""
    table = GainTable(LQDesign(DEFAULT_MODEL))
    ctrl = _Recording("charger", table=table)
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu, inputs=["I", "T_inf", "f"], outputs=["V_t", "T", "SOC"],
                   start={"SOC": 0.6}))
    s.add(ctrl)
    for a, b in [("plant.V_t", "charger.V_t"), ("plant.T", "charger.T"),
                 ("charger.I_cmd", "charger.I"), ("charger.I_cmd", "plant.I"),
                 ("charger.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    s.at(150.0, "plant.f", 5.0)
    s.run(300.0)
    return np.array(ctrl.seen), table


def _reference(rows: np.ndarray, table, **parameters) -> np.ndarray:
    """The Python block on the host's schedule: outputs at t_k from the measurements of
    t_{k-1} (of t_0 at t_0)."""
    ctrl = ChargeController("charger", table=table, **parameters)
    t, u = rows[:, 0], rows[:, 1:]
    ctrl.start(t[0], u[0])
    out = [ctrl.step(t[0], 1.0, u[0])]
    for k in range(1, len(t)):
        out.append(ctrl.step(t[k], 1.0, u[k - 1]))
    return np.array(out, dtype=float)


def _write_inputs(path: Path, rows: np.ndarray) -> None:
    with open(path, "w") as f:
        f.write("time,I,V_t,T\n")
        for r in rows:
            f.write(",".join(repr(float(x)) for x in r) + "\n")


def _run_host(fmu, inputs, out_csv, stop_time, start_values=None, **popen):
    """The FMU (extracted beside the output) in the C host under ``env -i``: a
    Co-Simulation run with a 1 s step; stdout and stderr together."""
    folder = extract(fmu, Path(out_csv).parent / f"{Path(out_csv).stem}_fmu")
    cmd = host_command(host(), folder, interface="cs", stop_time=float(stop_time), step=1.0,
                       input_file=inputs, output_file=out_csv, start=start_values)
    return subprocess.Popen(["env", "-i", f"PATH={CLEAN_PATH}", *cmd],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen)


def _read_outputs(path: Path) -> np.ndarray:
    return read_output(path)


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def _worker_pids(pid: int) -> list[int]:
    """Controller workers among the descendants of ``pid`` (env -i execs into the host)."""
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in _children(p):
            try:
                cmd = Path(f"/proc/{c}/cmdline").read_bytes()
            except OSError:
                continue
            if b"controller_worker" in cmd:
                found.append(c)
            todo.append(c)
    return found


@pytest.mark.parametrize("version", [2, 3])
def test_c_host_clean_environment_reproduces_the_python_block(fmus, measurements, tmp_path, version):
    rows, table = measurements
    ref = _reference(rows, table)
    assert ref[:, 2].max() == 2.0  # the replay is a real run: the fault is detected
    inputs = tmp_path / "in.csv"
    _write_inputs(inputs, rows)
    stop = rows[-1, 0]
    for run in range(5):  # 5 runs per FMI version: 10 consecutive runs in all
        out = tmp_path / f"out{run}.csv"
        proc = _run_host(fmus[version], inputs, out, stop)
        log, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, f"run {run}: exit {proc.returncode}\n{log}"
        got = _read_outputs(out)
        assert np.array_equal(got["time"], rows[:, 0])
        for j, name in enumerate(OUT):
            assert np.abs(got[name] - ref[:, j]).max() <= TOL, (run, name)


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_simulate_fmu_reproduces_the_python_block(fmus, measurements, version):
    """fmpy's own Co-Simulation loop (simulate_fmu, the same Jacobi schedule as the host)."""
    from fmpy import simulate_fmu

    rows, table = measurements
    rows = rows[:200]
    ref = _reference(rows, table)
    signals = np.zeros(len(rows), dtype=[("time", float), ("I", float), ("V_t", float), ("T", float)])
    for j, name in enumerate(signals.dtype.names):
        signals[name] = rows[:, j]
    got = simulate_fmu(str(fmus[version]), stop_time=rows[-1, 0], output_interval=1.0,
                       input=signals, output=list(OUT))
    assert np.array_equal(got["time"], rows[:, 0])
    for j, name in enumerate(OUT):
        assert np.abs(got[name] - ref[:, j]).max() <= TOL, name


@pytest.mark.parametrize("version", [2, 3])
def test_c_host_parameters_reach_the_stack(fmus, measurements, tmp_path, version):
    """mode1 (Integer / Int32) and c_rate (Real / Float64) set by the C host: the CCCV
    baseline at 2C on the same measurements."""
    rows, table = measurements
    rows = rows[:120]
    ref = _reference(rows, table, mode1="cccv", c_rate=2.0)
    inputs = tmp_path / "in.csv"
    _write_inputs(inputs, rows)
    proc = _run_host(fmus[version], inputs, tmp_path / "out.csv", rows[-1, 0],
                       start_values={"mode1": 2, "c_rate": 2.0})
    log, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, log
    got = _read_outputs(tmp_path / "out.csv")
    assert np.abs(got["I_cmd"] - ref[:, 0]).max() <= TOL
    assert got["I_cmd"][5] == pytest.approx(-2.0 * DEFAULT_MODEL.one_C)


def test_c_host_nan_input_is_an_error_with_a_message(fmus, tmp_path):
    inputs = tmp_path / "in.csv"
    inputs.write_text("time,I,V_t,T\n0,0,3.3,298.15\n3,-1,nan,298.3\n10,-1,3.36,298.4\n")
    proc = _run_host(fmus[3], inputs, tmp_path / "out.csv", 10)
    log, _ = proc.communicate(timeout=60)
    assert proc.returncode > 0, log
    assert "V_t = nan" in log and "not a finite number" in log
    assert "fmi3SetFloat64 returned Error at t = " in log  # the host names the call and the time


@pytest.mark.parametrize("version", [2, 3])
def test_c_host_worker_killed_mid_run_is_an_error_not_a_hang(fmus, tmp_path, version):
    inputs = tmp_path / "in.csv"
    _write_inputs(inputs, np.array([[0.0, 0.0, 3.3, 298.15], [10.0, -1.0, 3.35, 298.3]]))
    proc = _run_host(fmus[version], inputs, tmp_path / "out.csv", 1e7)  # hours of steps
    try:
        deadline = time.monotonic() + 60
        workers = []
        while not workers and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            workers = _worker_pids(proc.pid)
        assert workers, "no worker process appeared"
        time.sleep(2.0)  # well into the stepping
        assert proc.poll() is None
        os.kill(workers[0], signal.SIGKILL)
        log, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode > 0, f"host exit {proc.returncode}\n{log}"  # an error, not a crash
    assert f"worker (pid {workers[0]}) was killed by signal 9" in log


@pytest.mark.parametrize("version", [2, 3])
def test_c_host_missing_interpreter_is_an_error_with_a_message(tmp_path, version):
    fmu = export_controller(tmp_path / "c.fmu", version, interpreter="/nonexistent/bin/python3")
    inputs = tmp_path / "in.csv"
    _write_inputs(inputs, np.array([[0.0, 0.0, 3.3, 298.15], [10.0, -1.0, 3.35, 298.3]]))
    proc = _run_host(fmu, inputs, tmp_path / "out.csv", 10)
    log, _ = proc.communicate(timeout=60)
    assert proc.returncode > 0, log
    assert "/nonexistent/bin/python3" in log and "does not exist" in log


def test_c_host_interpreter_without_numpy_is_an_error_naming_it(tmp_path):
    venv = tmp_path / "bare"
    subprocess.run([sys.base_prefix + "/bin/python3", "-m", "venv", "--without-pip", str(venv)],
                   check=True, capture_output=True)
    py = venv / "bin" / "python3"
    assert subprocess.run([py, "-c", "import numpy"], capture_output=True).returncode != 0
    fmu = export_controller(tmp_path / "c.fmu", 2, interpreter=str(py))
    inputs = tmp_path / "in.csv"
    _write_inputs(inputs, np.array([[0.0, 0.0, 3.3, 298.15], [10.0, -1.0, 3.35, 298.3]]))
    proc = _run_host(fmu, inputs, tmp_path / "out.csv", 10)
    log, _ = proc.communicate(timeout=60)
    assert proc.returncode > 0, log
    assert "numpy" in log and str(py) in log


# --------------------------------------------------------------------------- fmpy (in this process)
def _slave(path, version):
    from fmpy import extract, read_model_description

    md = read_model_description(str(path))
    unzip = extract(str(path))
    if version == 2:
        from fmpy.fmi2 import FMU2Slave
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
        s.instantiate(loggingOn=True)
    else:
        from fmpy.fmi3 import FMU3Slave
        s = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
        s.instantiate(loggingOn=True)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return s, vr


def _set(s, version, vrs, values):
    (s.setReal if version == 2 else s.setFloat64)(vrs, values)


def _get(s, version, vrs):
    return (s.getReal if version == 2 else s.getFloat64)(vrs)


def _init(s, version):
    if version == 2:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
    else:
        s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()


def _step(s, t):
    s.doStep(currentCommunicationPoint=t, communicationStepSize=1.0)


def _run_steps(s, version, vr, n):
    u = [vr["I"], vr["V_t"], vr["T"]]
    out = []
    for k in range(n):
        _set(s, version, u, [-1.0, 3.3 + 1e-3 * k, 298.15])
        out.append(_get(s, version, [vr["I_cmd"], vr["f_hat"]]))
        _step(s, float(k))
    return np.array(out)


def _alive(pid: int) -> bool:
    """True while the process exists (a zombie, not yet reaped, counts)."""
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_kill_reset_free(fmus, version, capsys, monkeypatch):
    from fmpy.fmi1 import FMICallException

    monkeypatch.chdir(REPO)  # a cosim package in the working directory must not be the one used
    s, vr = _slave(fmus[version], version)
    (pid,) = _worker_pids(os.getpid())
    hello = capsys.readouterr().out
    assert f"controller worker pid {pid}" in hello and "resources/cosim" in hello
    _init(s, version)
    first = _run_steps(s, version, vr, 5)
    s.reset()  # the same worker, a fresh stack: the same run again
    _init(s, version)
    assert np.array_equal(_run_steps(s, version, vr, 5), first)
    assert _worker_pids(os.getpid()) == [pid]
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    with pytest.raises(FMICallException):
        _run_steps(s, version, vr, 5)
    assert time.monotonic() - t0 < 5.0
    assert f"worker (pid {pid}) was killed by signal 9" in capsys.readouterr().out
    assert not _alive(pid)  # reaped
    s.reset()  # a new worker, a fresh stack: the same run again
    (pid2,) = _worker_pids(os.getpid())
    assert pid2 != pid
    _init(s, version)
    assert np.array_equal(_run_steps(s, version, vr, 5), first)
    s.terminate()
    s.freeInstance()
    assert not _alive(pid2) and _worker_pids(os.getpid()) == []


def test_fmpy_hung_worker_times_out(fmus, capsys):
    from fmpy.fmi1 import FMICallException

    s, vr = _slave(fmus[2], 2)
    (pid,) = _worker_pids(os.getpid())
    _init(s, 2)  # the default timeout (60 s) while the gain table is built
    _run_steps(s, 2, vr, 2)
    s.setReal([vr["worker_timeout"]], [1.0])  # tunable
    os.kill(pid, signal.SIGSTOP)
    t0 = time.monotonic()
    with pytest.raises(FMICallException):
        _run_steps(s, 2, vr, 2)
    assert 1.0 <= time.monotonic() - t0 < 5.0
    assert "did not answer within 1 s" in capsys.readouterr().out
    assert not _alive(pid)
    s.freeInstance()


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_fmpy_non_finite_input_is_refused(fmus, capsys, bad):
    from fmpy.fmi1 import FMICallException

    s, vr = _slave(fmus[2], 2)
    _init(s, 2)
    _run_steps(s, 2, vr, 2)
    with pytest.raises(FMICallException):
        s.setReal([vr["V_t"]], [bad])
    assert f"V_t = {bad:g} at t = 2 s is not a finite number" in capsys.readouterr().out
    # the instance goes on with the last valid value
    _step(s, 2.0)
    assert np.isfinite(s.getReal([vr["I_cmd"]])[0])
    s.freeInstance()
