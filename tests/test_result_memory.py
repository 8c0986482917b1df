"""One copy of the recorded samples: ``Result.signals`` and ``result[name]`` are views
of the recorder's one array per run, so reading them does not grow memory; the array
is preallocated from the ticks a run can record, grows in place beyond its reserve and
is trimmed to the rows recorded (cosim.recorder.Recorder)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.master import observers as recorder_module
from cosim.blocks import Block, Gain, Signal
from cosim.master import System


def run(n=2000):
    s = System(1.0)
    for k in range(4):
        s.add(Signal(f"s{k}", lambda t, k=k: t * (k + 1), unit="1"))
    return s.run(float(n - 1))


def test_signals_and_columns_are_views_of_the_recorded_array():
    r = run()
    a = r._recorder.array()
    rows, cols = a.shape
    assert cols == 5 and rows == 2000                   # time + 4 signals
    assert r._recorder.nbytes() == 8 * cols * rows      # 40 B per row
    sig = r.signals
    col = r["s2.y"]
    # no second copy: both share the recorded block, which is still the only one
    assert np.shares_memory(sig, a) and np.shares_memory(col, a)
    assert sig.base is not None and col.base is not None
    assert r._recorder.nbytes() == 8 * cols * rows
    # and the values are those of the columns
    np.testing.assert_array_equal(col, 3.0 * r.time)
    np.testing.assert_array_equal(r.time, np.arange(rows, dtype=float))
    assert sig.dtype.names == ("time", "s0.y", "s1.y", "s2.y", "s3.y")


def test_csv_of_a_view_round_trips(tmp_path):
    from cosim.recorder import read_csv

    r = run(50)
    r.to_csv(tmp_path / "r.csv")
    back = read_csv(tmp_path / "r.csv")
    for n in r.names:
        np.testing.assert_array_equal(back[n], r[n])


# ---- one preallocated record: never a second copy ------------------------------------------
ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import gc, json, resource, sys, tracemalloc
from cosim.fmu import FmuBlock
from cosim.master import System

def rss_peak_kib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux

s = System(1.0)
s.add(FmuBlock("plant", sys.argv[1]))   # 6 inputs + 13 outputs + time: 20 columns
t_end, stop_at = float(sys.argv[2]), float(sys.argv[3])
if stop_at > 0:
    s.stop_when(lambda t, v: t >= stop_at, name="early")
before_run = rss_peak_kib()
r = s.run(t_end)
gc.collect()
before_read = rss_peak_kib()
tracemalloc.start()
col = r["plant.SOC"]
total = float(col.sum())            # touch every value of the column
traced_peak = tracemalloc.get_traced_memory()[1]
tracemalloc.stop()
after_read = rss_peak_kib()
print(json.dumps({"rows": len(r), "cols": len(r.names), "nbytes": r._recorder.nbytes(),
                  "run_kib": before_read - before_run, "read_kib": after_read - before_read,
                  "read_traced": traced_peak, "soc": total / len(col)}))
"""


def _child(battery_fmu, t_end, stop_at=0.0):
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    out = subprocess.run([sys.executable, "-c", _CHILD, battery_fmu, repr(t_end), repr(stop_at)],
                         capture_output=True, text=True, env=env, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_reading_one_signal_of_a_200k_row_result_adds_no_copy(battery_fmu):
    """200 001 rows x 20 columns = 30.5 MiB of samples. Reading one signal is a view of
    the record: the peak RSS rises by less than 4 MiB (the chunked recorder it replaces
    concatenated its chunks on the first read: +30.6 MiB), and tracemalloc sees less
    than one column allocated while reading."""
    m = _child(battery_fmu, 200000.0)
    assert m["rows"] == 200001 and m["cols"] == 20
    assert m["nbytes"] == 200001 * 20 * 8  # exactly the samples, once
    assert m["read_kib"] < 4 * 1024, m
    assert m["read_traced"] < 200001 * 8, m
    # the run itself held the samples once (the record), not twice
    assert m["run_kib"] < (m["nbytes"] + 8 * 2**20) / 1024, m


def test_a_stop_long_before_a_huge_end_time_costs_only_the_rows_recorded(battery_fmu):
    """t_end = 1e9 s (a bound of 1e9 rows, 149 GiB of record) with a stop at 2000 s: the
    record reserves RESERVE_BYTES (64 MiB of address space, committed only where
    written) and is trimmed to the 2001 rows recorded."""
    m = _child(battery_fmu, 1e9, 2000.0)
    assert m["rows"] == 2001 and m["nbytes"] == 2001 * 20 * 8
    assert m["run_kib"] < 24 * 1024, m  # the reserve is not committed


class _FailAt(Block):
    """y = u; raises at t >= t_fail (a block failing in the middle of a run)."""

    inputs, outputs, feedthrough = ("u",), ("y",), True

    def __init__(self, name, t_fail):
        super().__init__(name)
        self.t_fail = t_fail

    def step(self, t, dt, u):
        if t >= self.t_fail:
            raise RuntimeError("boom")
        return (u[0],)


def _system(select, t_fail=None, every=1):
    s = System(1.0)
    s.add(Signal("src", lambda t: 0.5 * t))
    s.add(Gain("g", 2.0))
    s.connect("src.y", "g.x")
    if t_fail is not None:
        s.add(_FailAt("f", t_fail))
        s.connect("g.y", "f.u")
    if select:
        s.record(["g.y"], every=every)
    elif every != 1:
        s.record(None, every=every)
    return s


@pytest.mark.parametrize("select", [False, True], ids=["all-signals", "selection"])
def test_a_record_beyond_its_reserve_grows_in_place_and_is_trimmed(monkeypatch, select):
    """With a reserve of a few hundred rows the record grows (ndarray.resize) many times;
    the samples are those of a run with the whole record preallocated, in a run to the
    end, one stopped early, a continuation, a decimated run and one that fails (the rows
    before the failure kept), and the record holds exactly the samples."""
    ref = {}
    for reserve in (recorder_module.RESERVE_BYTES, 4096 * 3 * 8 + 8):
        monkeypatch.setattr(recorder_module, "RESERVE_BYTES", reserve)
        out = {}
        out["full"] = _system(select).run(30000.0)
        out["stop"] = _system(select).run(1e9, stop=[("g.y", ">=", 20000.5)])
        s = _system(select)
        out["cont1"] = s.run(9000.0, finish=False)
        out["cont2"] = s.run(30000.0)
        out["every"] = _system(select, every=7).run(30000.0, stop=[("src.y", ">=", 10000.0)])
        with pytest.raises(Exception) as ei:
            _system(select, t_fail=25000.0).run(30000.0)
        out["fail"] = ei.value.result
        ref[reserve] = out
    big, small = ref.values()
    for k in big:
        a, b = big[k], small[k]
        assert a.names == b.names and len(a) == len(b), k
        for n in a.names:
            assert np.array_equal(a[n], b[n]), (k, n)
        assert b._recorder.nbytes() == 8 * len(b) * len(b.names), k
    assert len(big["full"]) == 30001 and big["full"]["g.y"][-1] == 30000.0
    assert len(big["stop"]) == 20002 and big["stop"].time[-1] == 20001.0
    assert big["cont1"].time[-1] == 9000.0 and big["cont2"].time[0] == 9001.0
    assert len(big["cont2"]) == 21000
    assert big["every"].time[-1] == 20000.0 and np.all(np.diff(big["every"].time[:-1]) == 7.0)
    assert len(big["fail"]) == 25000 and big["fail"].time[-1] == 24999.0
