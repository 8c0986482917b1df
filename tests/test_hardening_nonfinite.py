"""Non-finite signals (issue 8): a NaN or Inf produced by any block stops the run with
an error naming the block, the variable and the time of the first tick where it shows;
the rows up to that tick are kept (and written)."""
import math

import numpy as np
import pytest

import corpus
from cosim.blocks import Block, Constant, Function, Gain, Signal
from cosim.fmu import FmuBlock
from cosim.master import FmuError, NonFiniteError, System
from cosim.recorder import read_csv


@pytest.fixture(scope="module")
def crashy(tmp_path_factory):
    return corpus.crashy_fmu(tmp_path_factory.mktemp("crashy"))


class Delay(Block):
    """Unit delay (a state block): y(t + dt) = u(t)."""

    inputs = ("u",)
    outputs = ("y",)

    def step(self, t, dt, u):
        return (u[0],)


def test_python_block_nan_names_block_variable_time(tmp_path):
    s = System(1.0)
    s.add(Signal("src", lambda t: math.nan if t >= 5000.0 else t))
    s.add(Gain("g", 2.0))
    s.add(Delay("d"))
    s.connect("src.y", "g.x")
    s.connect("g.y", "d.u")
    with pytest.raises(NonFiniteError) as ei:
        s.run(20000.0, output=tmp_path / "r.csv")  # several recorder chunks of 4096 rows
    e = ei.value
    assert (e.block, e.variable, e.kind, e.time) == ("src", "y", "output", 5000.0)
    assert math.isnan(e.value) and "block 'src': output 'y' is NaN at t = 5000 s" in str(e)
    r = e.result
    assert len(r) == 5001 and r.time[-1] == 5000.0 and r.t_end == 5000.0
    assert np.array_equal(r["g.y"][:-1], 2.0 * r.time[:-1]) and math.isnan(r["g.y"][-1])
    assert len(read_csv(tmp_path / "r.csv")) == 5001


def test_fmu_output_inf_is_named(crashy):
    s = System(1.0)
    s.add(FmuBlock("crashy", crashy, start={"mode": corpus.INF_OUT, "fail_step": 3}))
    s.add(Constant("u", u=1.0))
    s.connect("u.u", "crashy.u")
    with pytest.raises(NonFiniteError) as ei:
        s.run(10.0)
    e = ei.value
    # the 4th doStep (from t = 3 to 4) returns y = +Inf: the value at t = 4 s
    assert (e.block, e.variable, e.time, e.value) == ("crashy", "y", 4.0, math.inf)
    assert "output 'y' is +Inf at t = 4 s" in str(e) and len(e.result) == 5


def test_fmu_output_nan_in_an_isolated_fmu(crashy):
    s = System(1.0)
    s.add(FmuBlock("crashy", crashy, start={"mode": corpus.NAN_OUT, "fail_step": 2}, isolate=True))
    with pytest.raises(NonFiniteError) as ei:
        s.run(10.0)
    assert (ei.value.block, ei.value.variable, ei.value.time) == ("crashy", "y", 3.0)


def test_overflow_in_a_connection_mapping_names_the_input():
    s = System(1.0)
    s.add(Signal("src", lambda t: 1e308 if t >= 3.0 else t))
    s.add(Gain("g", 1.0))
    s.connect("src.y", "g.x", gain=10.0)
    with pytest.raises(NonFiniteError) as ei:
        s.run(10.0)
    e = ei.value
    assert (e.block, e.variable, e.kind, e.time) == ("g", "x", "input", 3.0)
    assert "from the connection src.y -> g.x; src.y = 1e+308" in str(e)


def test_nan_before_a_later_failure_is_the_reported_cause():
    """NaN at t = 3 s; a block that chokes on it raises at t = 4 s (it sees it one tick
    later through a delay): the NaN is the error, the later failure is in the message."""
    def choke(t, x):
        return float(int(x))  # ValueError on NaN

    s = System(1.0)
    s.add(Signal("src", lambda t: math.nan if t >= 3.0 else t))
    s.add(Delay("d"))
    s.add(Function("f", choke, inputs=("x",)))
    s.connect("src.y", "d.u")
    s.connect("d.y", "f.x")
    with pytest.raises(NonFiniteError) as ei:
        s.run(10.0)
    e = ei.value
    assert (e.block, e.variable, e.time) == ("src", "y", 3.0) and len(e.result) == 4
    assert "the run went on to t = 4 s" in str(e) and "ValueError" in str(e)


def test_same_tick_fmu_rejection_keeps_the_fmu_error_and_notes_the_nan(battery_fmu3):
    s = System(1.0)
    s.add(FmuBlock("plant", battery_fmu3, start={"SOC": 0.5}))
    s.add(Signal("load", lambda t: math.nan if t >= 5.0 else -1.0))
    s.connect("load.y", "plant.I")
    with pytest.raises(FmuError) as ei:
        s.run(10.0)
    e = ei.value
    assert (e.function, e.time) == ("fmi3SetFloat64", 5.0)
    assert (e.nonfinite.block, e.nonfinite.variable, e.nonfinite.time) == ("load", "y", 5.0)
    assert "block 'load': output 'y' is NaN at t = 5 s" in str(e)


def test_opt_outs():
    class Sparse(Block):
        outputs = ("y", "valid")
        feedthrough = True
        allow_nonfinite = ("y",)  # NaN means "no sample" here

        def step(self, t, dt, u):
            return (math.nan, 0.0) if int(t) % 2 else (t, 1.0)

    s = System(1.0)
    s.add(Sparse("s"))
    r = s.run(6.0)
    assert np.isnan(r["s.y"][1::2]).all() and len(r) == 7
    s = System(1.0, check_finite=False)
    s.add(Signal("src", lambda t: math.inf))
    assert len(s.run(3.0)) == 4


def test_nan_with_a_stop_condition_and_decimated_recording():
    s = System(1.0)
    s.add(Signal("src", lambda t: math.nan if t >= 13.0 else t))
    s.add(Delay("d"))
    s.connect("src.y", "d.u")
    s.record(every=5)
    s.stop_when("src.y", ">=", 100.0)
    with pytest.raises(NonFiniteError) as ei:
        s.run(100.0)
    # recorded ticks 0, 5, 10, 15: the NaN (from t = 13 s) shows at the recorded t = 15 s
    # (between recorded ticks the master does not look: the block named is one of those
    # non-finite at t = 15 s, in computation order the delay's state output)
    assert ei.value.time == 15.0 and ei.value.block in ("src", "d")
    assert list(ei.value.result.time) == [0.0, 5.0, 10.0, 15.0]
