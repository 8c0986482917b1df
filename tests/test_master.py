"""The co-simulation master with Python blocks: coupling accuracy, ordering, loops,
multi-rate, events, stop conditions, recording, errors."""
import io
import math
import tracemalloc

import numpy as np
import pytest
from scipy.linalg import expm

from cosim.blocks import Block, Constant, Function, Gain, Integrator, Lookup, Signal
from cosim.master import AlgebraicLoopError, CosimError, StopCondition, System
from cosim.recorder import Observer, Progress, read_csv


class FirstOrder(Block):
    """dx/dt = a*x + b*u, stepped exactly for an input held over the step."""

    inputs = ("u",)
    outputs = ("x",)

    def __init__(self, name, a, b, x0, period=None):
        super().__init__(name, period)
        self.a, self.b, self.x = a, b, x0

    def start(self, t0, u):
        return (self.x,)

    def step(self, t, dt, u):
        ea = math.exp(self.a * dt)
        self.x = ea * self.x + (ea - 1.0) / self.a * self.b * u[0]
        return (self.x,)


M = np.array([[-1.0, 1.0], [-1.0, -2.0]])
X0 = np.array([1.0, 0.0])


def coupled(h, method, order=("A", "B")):
    s = System(h, method=method)
    blocks = {"A": FirstOrder("A", M[0, 0], M[0, 1], X0[0]), "B": FirstOrder("B", M[1, 1], M[1, 0], X0[1])}
    for n in order:
        s.add(blocks[n])
    s.connect("B.x", "A.u")
    s.connect("A.x", "B.u")
    return s.run(2.0)


def max_error(r):
    step = expm(M * (r.time[1] - r.time[0]))  # exact propagator over one base step
    exact = np.empty((len(r), 2))
    exact[0] = X0
    for k in range(1, len(r)):
        exact[k] = step @ exact[k - 1]
    return max(np.max(np.abs(r["A.x"] - exact[:, 0])), np.max(np.abs(r["B.x"] - exact[:, 1])))


def test_coupled_first_order_converge_at_first_order():
    """x' = M x split into two blocks coupled through held inputs: both schemes converge
    at order 1 in h (zero-order hold), Gauss-Seidel with the smaller error."""
    hs = [0.1, 0.05, 0.025, 0.0125]
    err = {m: [max_error(coupled(h, m)) for h in hs] for m in ("gauss-seidel", "jacobi")}
    for m, e in err.items():
        orders = [math.log2(e[i] / e[i + 1]) for i in range(len(hs) - 1)]
        assert all(0.95 < p < 1.1 for p in orders), (m, orders)
        assert e[-1] < 2.5e-3
    for e_gs, e_j in zip(err["gauss-seidel"], err["jacobi"]):
        assert e_gs < 0.8 * e_j


def test_jacobi_is_order_independent_gauss_seidel_is_not():
    j1, j2 = coupled(0.1, "jacobi", ("A", "B")), coupled(0.1, "jacobi", ("B", "A"))
    assert np.array_equal(j1["A.x"], j2["A.x"]) and np.array_equal(j1["B.x"], j2["B.x"])
    g1, g2 = coupled(0.1, "gauss-seidel", ("A", "B")), coupled(0.1, "gauss-seidel", ("B", "A"))
    assert np.max(np.abs(g1["A.x"] - g2["A.x"])) > 1e-3


def test_feedthrough_controller_and_state_plant_form_no_loop():
    """P controller u = -x on x' = u: the controller reads x(t_k), its command is held over
    [t_k, t_k + h): x_{k+1} = (1 - h) x_k exactly, and the row at t_k shows u_k = -x_k."""
    h = 0.1
    s = System(h)
    s.add(Integrator("plant", x0=1.0))
    s.add(Gain("ctrl", -1.0))
    s.connect("plant.x", "ctrl.x")
    s.connect("ctrl.y", "plant.u")
    r = s.run(1.0)
    k = np.arange(11)
    assert np.allclose(r["plant.x"], (1 - h) ** k, rtol=1e-14, atol=0)
    assert np.allclose(r["ctrl.y"], -r["plant.x"], rtol=1e-14)
    assert np.allclose(r["plant.u"], r["ctrl.y"], rtol=0, atol=0)
    assert "feedthrough blocks (in order): ctrl" in s.schedule()


def test_algebraic_loop_is_detected_and_named():
    s = System(1.0)
    s.add(Gain("g1", 0.5))
    s.add(Gain("g2", 2.0))
    s.add(Constant("c", y=1.0))
    s.connect("g1.y", "g2.x")
    s.connect("g2.y", "g1.x")
    with pytest.raises(AlgebraicLoopError) as ei:
        s.run(1.0)
    e = ei.value
    assert set(e.blocks) == {"g1", "g2"}
    assert set(e.connections) == {("g1.y", "g2.x"), ("g2.y", "g1.x")}
    assert "g1.y -> g2.x" in str(e) and "g2.y -> g1.x" in str(e)

    s = System(1.0)  # a direct self-loop is a loop too
    s.add(Gain("g", 0.5))
    s.connect("g.y", "g.x")
    with pytest.raises(AlgebraicLoopError, match="g.y -> g.x"):
        s.run(1.0)


class Accumulate(Block):
    """y = x + fb with only x direct: fb is a feedback of the block's own output."""

    inputs = ("x", "fb")
    outputs = ("y",)
    feedthrough = ("x",)

    def step(self, t, dt, u):
        return (u[0] + u[1],)


def test_cycle_through_a_non_direct_input_is_cut_with_a_one_tick_delay():
    s = System(1.0)
    s.add(Constant("c", y=2.0))
    s.add(Accumulate("acc"))
    s.connect("c.y", "acc.x")
    s.connect("acc.y", "acc.fb")
    r = s.run(4.0)
    # fb sees the previous tick's y: y_k = 2 + y_{k-1}, y_{-1} = 0
    assert r["acc.y"].tolist() == [2.0, 4.0, 6.0, 8.0, 10.0]
    assert "cut (one-tick delay, not a direct input): acc.y -> acc.fb" in s.schedule()


class CallLog(Block):
    """Feedthrough pass-through that records the times it is called at."""

    inputs = ("x",)
    outputs = ("y",)
    feedthrough = True

    def __init__(self, name, period=None):
        super().__init__(name, period)
        self.calls = []

    def step(self, t, dt, u):
        self.calls.append((t, dt))
        return (u[0],)


def test_multirate_slow_block_called_at_its_ticks_fast_block_sees_held_value():
    h = 0.1
    s = System(h)
    s.add(Signal("src", lambda t: t))
    slow = s.add(CallLog("slow", period=0.5))
    fast = s.add(CallLog("fast"))
    s.connect("src.y", "slow.x")
    s.connect("slow.y", "fast.x")
    r = s.run(2.0)
    ts = [t for t, _ in slow.calls]
    assert ts == pytest.approx([0.5 * i for i in range(5)], abs=1e-12)
    assert all(dt == pytest.approx(0.5) for _, dt in slow.calls)
    assert len(fast.calls) == 21
    held = np.floor(np.round(r.time / h, 9) / 5) * 0.5  # value of src at the last slow tick
    assert np.allclose(r["fast.y"], held, atol=1e-12)


def test_slow_state_block_publishes_at_its_next_tick():
    """An hourly-style slow integrator: its output changes only at its own ticks, to the
    value integrated over the period just finished (never earlier)."""
    s = System(0.25)
    s.add(Constant("one", y=1.0))
    s.add(Integrator("slow", k=2.0, period=1.0))
    s.connect("one.y", "slow.u")
    r = s.run(3.0)
    assert np.allclose(r["slow.x"], 2.0 * np.floor(r.time + 1e-12), atol=1e-12)


def test_events_fire_at_the_exact_tick():
    h = 0.1
    s = System(h)
    s.add(Constant("c", y=1.0))
    g = s.add(Gain("g", 1.0))
    s.add(Function("sum", lambda t, a, b: a + b, inputs=("a", "b")))
    s.connect("c.y", "g.x")
    s.connect("g.y", "sum.a")           # sum.b is left unconnected
    s.at(0.7, "c.y", 3.0)               # a Python block parameter
    s.at(1.2, "g.k", -2.0)              # a Python block attribute
    s.at(0.3, "sum.b", 10.0)            # an unconnected input
    r = s.run(1.5)
    k = np.round(r.time / h).astype(int)
    assert np.array_equal(r["c.y"], np.where(k >= 7, 3.0, 1.0))
    assert np.array_equal(r["g.y"], np.where(k >= 12, -2.0, 1.0) * r["c.y"])
    assert np.array_equal(r["sum.b"], np.where(k >= 3, 10.0, 0.0))
    assert np.array_equal(r["sum.y"], r["g.y"] + r["sum.b"])
    assert [(round(e.time, 12), e.target) for e in r.events] == [(0.3, "sum.b"), (0.7, "c.y"), (1.2, "g.k")]
    assert g.k == -2.0

    s2 = System(h)
    s2.add(Constant("c", y=1.0))
    with pytest.raises(ValueError, match="not on the time grid"):
        s2.at(0.75, "c.y", 2.0)
    s2.add(Gain("g", 1.0))
    s2.connect("c.y", "g.x")
    s2.at(0.5, "g.x", 2.0)
    with pytest.raises(ValueError, match="connected"):
        s2.run(1.0)


def test_stop_condition_stops_at_the_right_tick():
    s = System(0.1)
    s.add(Constant("one", y=1.0))
    s.add(Integrator("ramp"))
    s.connect("one.y", "ramp.u")
    r = s.run(5.0, stop=[("ramp.x", ">=", 0.55)])
    assert r.stop.name == "ramp.x >= 0.55"
    assert r.stop.time == pytest.approx(0.6) and r.stop.tick == 6
    assert r.time[-1] == pytest.approx(0.6) and r.final("ramp.x") == pytest.approx(0.6)
    assert np.all(r["ramp.x"][:-1] < 0.55)

    s = System(0.1)
    s.add(Constant("one", y=1.0))
    s.add(Integrator("ramp"))
    s.connect("one.y", "ramp.u")
    s.stop_when(lambda t, sig: sig["ramp.x"] > 0.3 and t > 0.85, name="late")
    s.stop_when("ramp.x", ">", 2.0)
    s.record(["ramp.x"], every=4)
    r = s.run(5.0)
    assert r.stop.name == "late" and r.stop.time == pytest.approx(0.9)
    # the stop row is recorded even off the decimation grid
    assert r.time == pytest.approx([0.0, 0.4, 0.8, 0.9])


def test_resume_after_stop_equals_an_uninterrupted_run():
    def build():
        s = System(0.1)
        s.add(FirstOrder("A", M[0, 0], M[0, 1], X0[0]))
        s.add(FirstOrder("B", M[1, 1], M[1, 0], X0[1]))
        s.connect("B.x", "A.u")
        s.connect("A.x", "B.u")
        return s

    full = build().run(2.0)
    s = build()
    r1 = s.run(2.0, stop=[("A.x", "<=", 0.5)], finish=False)
    assert r1.stop is not None and 0 < r1.stop.time < 2.0
    with pytest.raises(ValueError, match="in the past"):
        s.at(r1.stop.time - 0.1, "A.a", -3.0)
    r2 = s.run(2.0)
    both = np.concatenate([r1.signals, r2.signals])
    assert np.array_equal(both["time"], full.time)
    assert np.array_equal(both["A.x"], full["A.x"]) and np.array_equal(both["B.x"], full["B.x"])
    with pytest.raises(RuntimeError, match="finished"):
        s.run(3.0)


def test_recorder_decimation_selection_and_csv(tmp_path):
    s = System(0.5)
    s.add(Signal("src", lambda t: t * t, unit="V"))
    s.add(Gain("g", 3.0))
    s.connect("src.y", "g.x")
    s.record(["g.y", "src.y"], interval=2.0)
    out = tmp_path / "run.csv"
    r = s.run(5.0, output=out)
    assert r.names == ["time", "g.y", "src.y"]
    assert r.time == pytest.approx([0.0, 2.0, 4.0, 5.0])
    assert r["g.y"] == pytest.approx(3 * r.time ** 2)
    lines = out.read_text().splitlines()
    assert lines[0] == '"time","g.y","src.y"' and len(lines) == 5
    back = read_csv(out)
    assert back.dtype.names == ("time", "g.y", "src.y")
    assert np.array_equal(back["g.y"], r["g.y"]) and np.array_equal(back["time"], r.time)
    with pytest.raises(KeyError, match="not recorded"):
        r["g.x"]


def test_recorder_memory_grows_linearly_with_samples_only():
    def retained(n_ticks):
        s = System(1.0)
        s.add(Signal("src", lambda t: 0.5 * t))
        s.add(Gain("g", 2.0))
        s.add(Gain("g2", 2.0))
        s.connect("src.y", "g.x")
        s.connect("g.y", "g2.x")
        s.record(["g.y", "g2.y"])
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        r = s.run(float(n_ticks - 1))
        sig = r.signals
        now = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        assert len(sig) == n_ticks and sig["g2.y"][-1] == 2.0 * (n_ticks - 1)
        return now - base, r

    m1, r1 = retained(20000)
    m2, r2 = retained(60000)
    per_sample = 3 * 8  # time + 2 signals, float64
    assert r2._recorder.nbytes() == 60000 * per_sample
    # extra retained memory for 40000 more samples: the samples (stored twice at most:
    # the column block and the structured view) and nothing per step besides
    assert 40000 * per_sample * 0.9 < m2 - m1 < 40000 * per_sample * 2.2


class Bad(Block):
    inputs = ("x",)
    outputs = ("y",)

    def __init__(self, name, fail_at, feedthrough):
        super().__init__(name)
        self.fail_at = fail_at
        self.feedthrough = feedthrough

    def step(self, t, dt, u):
        if t >= self.fail_at - 1e-9:
            raise ZeroDivisionError("boom")
        return (u[0] + 1.0,)


@pytest.mark.parametrize("feedthrough,last_row", [(True, 0.4), (False, 0.5)])
def test_python_block_error_names_block_and_returns_the_record(tmp_path, feedthrough, last_row):
    s = System(0.1)
    s.add(Constant("c", y=1.0))
    s.add(Bad("bad", 0.5, feedthrough))
    s.connect("c.y", "bad.x")
    out = tmp_path / "partial.csv"
    with pytest.raises(CosimError) as ei:
        s.run(1.0, output=out)
    e = ei.value
    assert e.block == "bad" and e.function == "step" and e.time == pytest.approx(0.5)
    assert "ZeroDivisionError: boom" in str(e) and isinstance(e.__cause__, ZeroDivisionError)
    # a feedthrough block fails before the row at 0.5 is complete; a state block after it
    assert e.result.time[-1] == pytest.approx(last_row)
    assert len(e.result) == round(last_row / 0.1) + 1
    assert read_csv(out)["time"][-1] == pytest.approx(last_row)


def test_wrong_number_of_outputs_is_reported_with_the_block():
    s = System(1.0)
    s.add(Function("f", lambda t: (1.0, 2.0), outputs=("a", "b", "c")))
    with pytest.raises(CosimError, match="block 'f': start returned 2 values"):
        s.run(2.0)

    class Short(Block):
        outputs = ("a", "b")

        def step(self, t, dt, u):
            return (1.0,)

    s = System(1.0)
    s.add(Short("short"))
    with pytest.raises(CosimError, match="block 'short': step raised ValueError") as ei:
        s.run(2.0)
    assert ei.value.time == 0.0 and len(ei.value.result) == 1


def test_build_errors_name_what_is_wrong():
    s = System(0.1)
    s.add(Gain("g", 1.0, period=0.25))
    with pytest.raises(ValueError, match="period 0.25 s is not a positive integer multiple"):
        s.run(1.0)
    s = System(0.1)
    s.add(Constant("c", y=1.0))
    s.add(Gain("g", 1.0))
    s.connect("c.y", "g.x")
    s.connect("c.y", "g.x")
    with pytest.raises(ValueError, match="input g.x is connected twice"):
        s.run(1.0)
    s = System(0.1)
    s.add(Constant("c", y=1.0))
    s.add(Gain("g", 1.0))
    s.connect("c.z", "g.x")
    with pytest.raises(ValueError, match="'c' has no output 'z'"):
        s.run(1.0)
    s = System(0.1)
    s.add(Constant("c", y=1.0))
    with pytest.raises(ValueError, match="unknown signal 'c.q'"):
        s.run(1.0, stop=[("c.q", ">", 1.0)])


class Counter(Observer):
    every = 3

    def __init__(self):
        self.times, self.values, self.finished = [], [], False

    def step(self, t, signals):
        self.times.append(t)
        self.values.append(signals["lut.y"])

    def finish(self):
        self.finished = True


def test_observer_sees_finished_ticks_and_lookup_block():
    s = System(1.0)
    s.add(Signal("t", lambda t: t))
    s.add(Lookup("lut", [0.0, 4.0, 8.0], [0.0, 1.0, 0.0]))
    s.connect("t.y", "lut.x")
    ob = s.observe(Counter())
    s.run(10.0)
    assert ob.times == [0.0, 3.0, 6.0, 9.0]
    assert ob.values == pytest.approx([0.0, 0.75, 0.5, 0.0])
    assert ob.finished


def test_progress_bar_only_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet = Progress(0.0, 100.0, stream=io.StringIO())
    quiet.update(50.0)
    assert quiet._bar is None and not quiet.enabled
    tty = Tty()
    bar = Progress(0.0, 100.0, min_seconds=0.0, stream=tty)
    bar.update(50.0)
    assert bar._bar is not None and bar._bar.n == pytest.approx(50.0)
    bar.close()
    assert "100" in tty.getvalue()
    # expected to be short: no bar even on a terminal
    short = Progress(0.0, 100.0, min_seconds=1e9, stream=Tty())
    short.update(50.0)
    assert short._bar is None


def test_stop_condition_validation():
    with pytest.raises(ValueError, match="op in"):
        StopCondition("a.b", "=>", 1.0)
    sc = StopCondition.make(("plant.SOC", ">=", 0.98))
    assert sc.name == "plant.SOC >= 0.98"


# ---- issue 12: stop time off the grid, typed ports, the fast-block interface -------------------------
def test_stop_time_off_the_grid_shortens_the_last_step_of_python_blocks():
    s = System(0.1)
    s.add(Constant("c", y=2.0))
    s.add(Integrator("i", k=1.0))
    s.add(Gain("g", 3.0))
    s.connect("c.y", "i.u")
    s.connect("i.x", "g.x")
    r = s.run(1.05)
    assert r.t_end == 1.05 and r.time[-1] == pytest.approx(1.05, abs=1e-15)
    assert np.allclose(np.diff(r.time), [0.1] * 10 + [0.05])
    # x(t) = 2 t exactly, also after the 0.05 s step; the feedthrough Gain sees it at t_end
    assert np.allclose(r["i.x"], 2.0 * r.time, rtol=0, atol=1e-14)
    assert r["g.y"][-1] == pytest.approx(6.0 * 1.05, abs=1e-13)


def test_stop_condition_at_the_off_grid_end_is_reported_there():
    s = System(0.1)
    s.add(Constant("c", y=1.0))
    s.add(Integrator("i"))
    s.connect("c.y", "i.u")
    s.stop_when("i.x", ">=", 1.02)
    r = s.run(1.05)
    assert r.stop.name == "i.x >= 1.02" and r.stop.time == 1.05


def test_port_kinds_of_python_blocks_are_checked_in_connections():
    class Counter(Block):
        inputs = ("n",)
        outputs = ("m",)
        port_kinds = {"n": "integer", "m": "integer"}
        feedthrough = True

        def step(self, t, dt, u):
            return (u[0] + 1,)

    s = System(1.0)
    s.add(Constant("c", y=1.5))
    s.connect("c.y", "k.n")  # before the blocks exist: checked when the system is built
    s.add(Counter("k"))
    with pytest.raises(TypeError, match=r"c\.y -> k\.n: a Real output cannot drive the Integer input"):
        s.run(2.0)

    s = System(1.0)  # integer -> real converts; recorded as int64
    s.add(Counter("k"))
    s.add(Gain("g", 0.5))
    s.connect("k.m", "g.x")
    s.at(0.0, "k.n", 4)
    r = s.run(2.0)
    assert r["k.m"].dtype == np.int64 and list(r["k.m"]) == [5, 5, 5]
    assert r["g.y"].dtype == np.float64 and r["g.y"][-1] == 2.5


def test_fast_block_interface_is_what_the_master_uses():
    from cosim.fastblock import FastOps, is_fast_block

    class Ramp(Block):
        """A minimal fast block: y = t written by inlined lines (no Python call per tick)."""

        outputs = ("y",)
        inputs = ()
        direct_feedthrough = False
        input_start = []
        initial_outputs = [0.0]
        variables = {}

        def step(self, t, dt, u):  # not used by the master for a fast block
            raise AssertionError("the master must use fast_ops")

        def start(self, t0, u):
            return (t0,)

        def set_period(self, dt):
            self.dt = dt

        def fast_ops(self, V, in_off, out_off, time_cell, prefix):
            return FastOps(namespace={prefix + "dt": self}, advance_lines=[],
                           get_lines=[f"V[{out_off}] = t + {prefix}dt.dt"],
                           terminated="t >= 0.45")

    assert is_fast_block(Ramp("r")) and not is_fast_block(Constant("c", y=1.0))
    s = System(0.1)
    s.add(Ramp("r"))
    r = s.run(1.0)
    assert np.allclose(r["r.y"][1:], r.time[1:])  # the output after the step from t - h
    assert r.stop.name == "r.terminateSimulation" and r.stop.time == pytest.approx(0.5)


class _Rotate(Block):
    """A state block with array ports: y(t + dt) = the input vector rotated by one place
    plus ``bias`` (shape (3,)), and a scalar output s = the sum of the inputs."""

    inputs = ("u", "bias")
    outputs = ("y", "s")
    port_shapes = {"u": (3,), "bias": (3,), "y": (3,), "s": ()}
    port_sizes = {"u": 3, "bias": 3, "y": 3, "s": 1}
    input_start = [0.0, 0.0, 0.0, 10.0, 20.0, 30.0]  # an unconnected bias keeps these

    def start(self, t0, u):
        return (0.0, 0.0, 0.0, 0.0)

    def step(self, t, dt, u):
        assert len(u) == 6
        return (u[2] + u[3], u[0] + u[4], u[1] + u[5], u[0] + u[1] + u[2])


def test_python_blocks_with_array_ports():
    """A Python block's array ports: one value per slot in u and in the returned outputs,
    array connections element by element, an event on an array input, input_start."""
    s = System(1.0)
    s.add(_Rotate("a"))
    s.add(_Rotate("b"))
    s.connect("a.y", "b.u")
    s.at(0.0, "a.u", [1.0, 2.0, 3.0])
    s.at(2.0, "b.bias", [0.0, 0.0, 0.0])
    r = s.run(3.0)
    assert r["a.y"].shape == (4, 3)
    assert list(r["a.y"][1]) == [13.0, 21.0, 32.0] and r["a.s"][1] == 6.0
    assert list(r["b.y"][2]) == [42.0, 33.0, 51.0]  # rotate(13, 21, 32) + (10, 20, 30)
    assert list(r["b.y"][3]) == [32.0, 13.0, 21.0]  # the bias event at t = 2 s
    assert r["b.s"][2] == 66.0
