"""FMUs in a worker process (issue 8): ``FmuBlock(..., isolate=True)``.

The isolated plant gives bit-identical results to the in-process one (FMI 2 and 3, CS
and ME, events, feedthrough, FMU errors). A segfaulting FMU, one that calls abort() and
one that hangs in doStep each give an FmuError naming the block, the FMI function and the
simulation time; the master survives, returns (and writes) what it recorded, and the
extraction folders are removed; no worker process or file descriptor is left behind."""
import logging
import math
import os
import tempfile
import time

import numpy as np
import pytest

import corpus
from cosim.blocks import Constant, Signal
from cosim.fmu import FmuBlock, extracted
from cosim.master import FmuError, System
from cosim.recorder import read_csv

OUTS = ["SOC", "V_t", "T", "V_c", "Q_fault"]


@pytest.fixture(scope="module")
def crashy(tmp_path_factory):
    return corpus.crashy_fmu(tmp_path_factory.mktemp("crashy"))


@pytest.fixture()
def tmpdirs(tmp_path, monkeypatch):
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def _left_behind(tmpdirs):
    """The extraction folders still there once the background removals are done."""
    extracted.wait()
    return list(tmpdirs.iterdir())


def open_fds():
    extracted.wait()  # a background removal holds a directory fd while it runs
    return len(os.listdir("/proc/self/fd"))


def plant_run(path, isolate, interface="cs", t_end=600.0, direct=False, **kw):
    s = System(1.0)
    blk = s.add(FmuBlock("plant", path, outputs=OUTS, start={"SOC": 0.3}, isolate=isolate,
                         interface=interface, direct_feedthrough=direct, **kw))
    s.add(Signal("load", lambda t: -1.0 - 0.5 * math.sin(t / 50.0), unit="A"))
    s.connect("load.y", "plant.I")
    s.at(round(t_end / 3), "plant.f", 2.0)    # an input port
    if interface == "cs":  # a tunable parameter: a slow-path set in the worker
        s.at(round(t_end / 2), "plant.h", 30.0)
    s.stop_when("plant.T", ">=", 400.0)
    r = s.run(t_end)
    r.block = blk
    return r


@pytest.mark.parametrize("which,interface,t_end", [("2", "cs", 600.0), ("3", "cs", 600.0),
                                                   ("2", "me", 60.0)])
def test_isolated_plant_is_bit_identical(battery_fmu, battery_fmu3, which, interface, t_end):
    path = battery_fmu if which == "2" else battery_fmu3
    a = plant_run(path, False, interface, t_end)
    b = plant_run(path, True, interface, t_end)
    assert a.names == b.names and len(a) == len(b) == int(t_end) + 1
    for n in a.names:
        assert np.array_equal(a[n], b[n]), n
    assert [e.target for e in b.events] == ["plant.f", "plant.h"][: 2 if interface == "cs" else 1]
    assert b["plant.Q_fault"][-1] == 2.0
    # the worker's counters come back at finish (ME: right-hand-side evaluations)
    assert b.block.n_rhs == a.block.n_rhs and (interface == "cs") == (a.block.n_rhs == 0)


def test_isolated_direct_feedthrough_and_slow_path_access(battery_fmu):
    a = plant_run(battery_fmu, False, direct=True, t_end=50.0)
    b = plant_run(battery_fmu, True, direct=True, t_end=50.0)
    assert np.array_equal(a["plant.V_t"], b["plant.V_t"])
    # get/set through the worker while the system is alive between runs
    s = System(1.0)
    blk = s.add(FmuBlock("plant", battery_fmu, start={"SOC": 0.5}, isolate=True))
    s.run(10.0, finish=False)
    assert blk.get("SOC") == pytest.approx(0.5) and not blk.get("use_external_aging")
    blk.set("h", 25.0)
    assert blk.get("h") == 25.0
    s.close()
    assert blk._proxy is None and blk._unzipdir is None


def test_fmu_error_in_the_worker_is_the_same_error(battery_fmu, tmp_path):
    """The FMU's own error (SOC leaves [0, 1]) comes back with block, function, status,
    time and message as in-process, with the recorded rows."""
    def run(isolate):
        s = System(1.0)
        s.add(FmuBlock("plant", battery_fmu, start={"SOC": 0.02}, isolate=isolate))
        s.set("plant.I", 3.0)
        with pytest.raises(FmuError) as ei:
            s.run(100.0, output=tmp_path / f"{isolate}.csv")
        return ei.value

    a, b = run(False), run(True)
    assert (b.block, b.function, b.status, b.time) == (a.block, a.function, a.status, a.time) \
        == ("plant", "fmi2DoStep", "Error", 39.0)
    assert b.fmu_message == a.fmu_message and "SOC" in b.fmu_message
    assert len(b.result) == len(a.result) == 40
    assert np.array_equal(read_csv(tmp_path / "True.csv")["plant.SOC"], a.result["plant.SOC"])


@pytest.mark.parametrize("mode,status,extra", [
    (corpus.SEGFAULT, "crashed (SIGSEGV)", "segmentation fault"),
    (corpus.ABORT, "crashed (SIGABRT)", "abort"),
    (corpus.ABORT_MSG, "crashed (SIGABRT)", "crashy: internal inconsistency at t=5"),
    (corpus.EXIT3, "exited (code 3)", "exited with code 3"),
])
def test_crashing_fmu_is_reported_and_the_master_survives(crashy, tmpdirs, tmp_path, mode, status,
                                                          extra):
    fds = open_fds()
    s = System(1.0)
    blk = s.add(FmuBlock("crashy", crashy, start={"mode": mode, "fail_step": 5}, isolate=True))
    s.add(Constant("u", u=2.0))
    s.connect("u.u", "crashy.u")
    out = tmp_path / "partial.csv"
    with pytest.raises(FmuError) as ei:
        s.run(20.0, output=out)
    e = ei.value
    assert (e.block, e.function, e.status, e.time) == ("crashy", "fmi2DoStep", status, 5.0)
    assert "block 'crashy'" in str(e) and "fmi2DoStep" in str(e) and "t = 5 s" in str(e)
    assert extra in str(e)
    # the rows up to the failing step: x = 2 t for t = 0..5, in the result and the file
    r = e.result
    assert np.array_equal(r.time, np.arange(6.0)) and np.array_equal(r["crashy.x"], 2.0 * r.time)
    assert np.array_equal(read_csv(out)["crashy.x"], r["crashy.x"])
    # everything released: extraction folder, worker process (reaped), file descriptors
    assert _left_behind(tmpdirs) == [] and blk._proxy is None
    assert open_fds() == fds


def test_crash_during_initialization_names_the_fmi_function(crashy, tmpdirs):
    s = System(1.0)
    s.add(FmuBlock("crashy", crashy, start={"mode": corpus.SEGFAULT_INIT}, isolate=True))
    with pytest.raises(FmuError) as ei:
        s.run(10.0)
    e = ei.value
    assert (e.function, e.status, e.time) == ("fmi2ExitInitializationMode", "crashed (SIGSEGV)", 0.0)
    assert len(e.result) == 0 and _left_behind(tmpdirs) == []


def test_hanging_fmu_times_out(crashy, tmpdirs):
    s = System(1.0)
    # the timeout bounds every FMU call, start-up included (a worker process importing
    # numpy and fmpy): 5 s leaves room for a machine at a load of 10 on 2 cores
    s.add(FmuBlock("crashy", crashy, start={"mode": corpus.HANG, "fail_step": 3}, isolate=True,
                   timeout=5.0))
    t0 = time.perf_counter()
    with pytest.raises(FmuError) as ei:
        s.run(10.0)
    elapsed = time.perf_counter() - t0
    e = ei.value
    assert (e.block, e.function, e.status, e.time) == ("crashy", "fmi2DoStep", "timeout", 3.0)
    assert "did not return within 5 s at t = 3 s" in str(e)
    assert len(e.result) == 4 and elapsed < 30.0
    assert _left_behind(tmpdirs) == []


def test_crash_among_other_blocks_and_a_fresh_run_afterwards(crashy, battery_fmu, tmpdirs):
    """A healthy isolated plant and an in-process block beside the crashing FMU: the error
    names the crashing block; the others are finished; the same FMU runs again."""
    s = System(1.0)
    plant = s.add(FmuBlock("plant", battery_fmu, start={"SOC": 0.5}, isolate=True))
    s.add(FmuBlock("crashy", crashy, start={"mode": corpus.SEGFAULT, "fail_step": 7}, isolate=True))
    s.add(Constant("u", u=1.0))
    s.connect("u.u", "crashy.u")
    s.connect("u.u", "plant.f")
    with pytest.raises(FmuError) as ei:
        s.run(20.0)
    assert ei.value.block == "crashy" and ei.value.time == 7.0
    assert ei.value.result["plant.Q_fault"][-1] == 1.0 and plant._proxy is None
    assert _left_behind(tmpdirs) == []
    s2 = System(1.0)
    s2.add(FmuBlock("crashy", crashy, start={"mode": corpus.FINE}, isolate=True))
    s2.add(Constant("u", u=1.0))
    s2.connect("u.u", "crashy.u")
    assert s2.run(20.0).final("crashy.x") == 20.0


def test_worker_log_messages_reach_the_parent_logger(battery_fmu, caplog):
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu, start={"SOC": 0.02}, isolate=True))
    s.set("plant.I", 3.0)
    with caplog.at_level(logging.ERROR, logger="cosim.fmu"), pytest.raises(FmuError) as ei:
        s.run(100.0)
    assert any("plant: [logStatusError]" in m and "SOC" in m for m in caplog.messages)
    assert ei.value.fmu_message in " ".join(caplog.messages)


def test_timeout_must_be_positive(crashy):
    with pytest.raises(ValueError, match="timeout must be positive"):
        FmuBlock("crashy", crashy, isolate=True, timeout=0.0)


def test_without_spinning_every_step_sleeps_and_wakes(battery_fmu, monkeypatch):
    """COSIM_ISOLATION_SPIN_US=0: both sides go to sleep on the futex as soon as the
    other side's word has not changed (the wake-up handshake alone); results are still
    bit-identical. Nothing re-sends a wake-up: a lost one would hang the run until the
    5 s timeout and fail it."""
    monkeypatch.setenv("COSIM_ISOLATION_SPIN_US", "0")
    a = plant_run(battery_fmu, False, t_end=300.0)
    b = plant_run(battery_fmu, True, t_end=300.0, timeout=5.0)
    for n in a.names:
        assert np.array_equal(a[n], b[n]), n
    # How many of these ~300 commands found the other side's word already changed depends
    # on the scheduler. A master that takes 0.5 ms between commands leaves the worker time
    # to block in FUTEX_WAIT before nearly every one, so it must be woken each time.
    s = System(1.0)
    blk = s.add(FmuBlock("plant", battery_fmu, outputs=OUTS, start={"SOC": 0.3}, isolate=True,
                         timeout=5.0))
    s.add(Signal("slow_load", lambda t: (time.sleep(5e-4), -1.0)[1], unit="A"))
    s.connect("slow_load.y", "plant.I")
    s.run(100.0)
    assert blk.n_worker_blocked >= 50
    assert blk.n_worker_sleeps >= blk.n_worker_blocked


_ECHO_WORKER = """
import sys
from cosim.fmu import handshake as hs
from cosim.fmu.isolation import _Shared
shm = _Shared(1, 1, fd=int(sys.argv[1]))
ch = hs.Channel(shm.addr, shm.C, 0, hs.WORKER)
s = ch.next(10000)
while s & 15 == 1:                                  # echo: output = input + 1
    shm.D[shm.d_out] = shm.D[shm.d_in] + 1.0
    last, s = s, ch.ack_next(0, 10000)
    if s == last:
        sys.exit(1)                                 # a wait timed out
ch.ack(0)                                           # 2: quit
"""


def test_handshake_never_loses_a_wake_up():
    """The bare handshake (cosim.handshake) between two processes, neither spinning:
    20000 round trips, each wait bounded by 10 s; every command is answered (no wait
    times out, which a lost wake-up would cause) with the data written before the post
    (the echo of this round's input, not a stale one)."""
    import subprocess
    import sys

    from cosim.fmu import handshake as hs
    from cosim.fmu.isolation import _Shared

    shm = _Shared(1, 1)
    ch = hs.Channel(shm.addr, shm.C, 0, hs.PARENT)
    proc = subprocess.Popen([sys.executable, "-c", _ECHO_WORKER, str(shm.fd)], pass_fds=(shm.fd,),
                            env={**os.environ, "PYTHONPATH": os.pathsep.join(
                                [os.path.dirname(os.path.dirname(os.path.dirname(hs.__file__)))]
                                + os.environ.get("PYTHONPATH", "").split(os.pathsep))})
    try:
        timeouts = wrong = 0
        for k in range(1, 20001):
            shm.D[shm.d_in] = float(k)
            if ch.call(1, 10000) == hs.TIMED_OUT:
                timeouts += 1
                break
            wrong += shm.D[shm.d_out] != k + 1.0
        ch.call(2, 10000)
        assert proc.wait(10) == 0
        blocked = ch.counter(hs.PARENT, hs.N_BLOCKED)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        shm.close()
    assert timeouts == 0 and wrong == 0
    assert blocked >= 1  # the parent slept in FUTEX_WAIT and was woken, not only spun
