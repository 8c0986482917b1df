"""cosim.tickloop: the generated tick functions, their contract and their cache."""
from __future__ import annotations

import ctypes

import numpy as np

from cosim import tickloop
from cosim.blocks import Block
from cosim.master import System
from cosim.tickloop import BlockTick, Gather, StopTest, TickSpec


class _Integrator(Block):
    """State block: x(t + dt) = x(t) + dt u (forward Euler), output x."""

    inputs = ("u",)
    outputs = ("x",)
    feedthrough = False
    initial_outputs = (0.0,)

    def __init__(self, name, gain=1.0):
        super().__init__(name)
        self.gain = gain
        self.x = 0.0

    def start(self, t0, u):
        self.x = 0.0
        return (0.0,)

    def step(self, t, dt, u):
        self.x += dt * self.gain * u[0]
        return (self.x,)


class _Source(Block):
    """Feedthrough block: y = 2 t + 1."""

    inputs = ()
    outputs = ("y",)
    feedthrough = True

    def step(self, t, dt, u):
        return (2.0 * t + 1.0,)


def _spec_and_namespace(n_rows=8):
    """A hand-written spec: slot 1 = source y (feedthrough, block 0), slot 2 = the
    integrator's input, slot 3 = its output x (state, block 1); stop when x >= 9."""
    V = (ctypes.c_double * 4)()
    rows = np.zeros((n_rows, 4))
    src, integ = _Source("src"), _Integrator("int")
    u1 = [0.0]
    ns = {"V": V, "Vn": np.ctypeslib.as_array(V), "t0": 0.0, "h": 1.0, "rows": rows,
          "view": None, "step_0": src.step, "u_0": (), "dt_0": 1.0,
          "step_1": integ.step, "u_1": u1, "dt_1": 1.0}
    spec = TickSpec(
        feedthrough=[BlockTick(0, n_outputs=1, out_slot=1)],
        state=[BlockTick(1, gathers=[Gather(2, "V[1]", 0)], n_outputs=1, step_slot=3)],
        stops=[StopTest(0, slot=3, op=">=", value=9.0)])
    return spec, ns, rows


def test_generated_loop_follows_the_tick_order_and_stops_after_recording():
    spec, ns, rows = _spec_and_namespace()
    tl = tickloop.bind(spec, ns)
    k_stop, j, row = tl.loop(0, 100, 0)
    # x(k) = sum_{i<k} (2 i + 1) = k^2: the recorded row of tick k holds x = k^2 and the
    # input 2k + 1 gathered at k; x >= 9 first at k = 3, before step 6 of tick 3
    assert (k_stop, j, row) == (3, 0, 4)
    np.testing.assert_array_equal(rows[:4, 0], [0, 1, 2, 3])
    np.testing.assert_array_equal(rows[:4, 2], [1, 3, 5, 7])
    np.testing.assert_array_equal(rows[:4, 3], [0, 1, 4, 9])
    assert "V[2] = V[1]" in tl.source and "step_1(t, dt_1, u_1)" in tl.source
    # the line info names the block and the step of every line
    phases = {v for v in tl.line_info["<cosim-loop>"].values()}
    assert (1, "post") in phases and (0, "pre") in phases and (tickloop.STOP, "stop") in phases


def test_the_compiled_code_is_shared_by_every_binding_of_the_same_wiring():
    spec_a, ns_a, rows_a = _spec_and_namespace()
    spec_b, ns_b, rows_b = _spec_and_namespace()
    a, b = tickloop.bind(spec_a, ns_a), tickloop.bind(spec_b, ns_b)
    assert a.loop.__code__ is b.loop.__code__
    assert a.loop is not b.loop
    # ... each bound to its own objects
    a.loop(0, 2, 0)
    assert rows_a[1, 3] == 1.0 and not rows_b.any()
    spec_c, ns_c, _ = _spec_and_namespace()
    spec_c.stops = [StopTest(0, slot=3, op=">=", value=16.0)]  # another wiring
    assert tickloop.bind(spec_c, ns_c).loop.__code__ is not a.loop.__code__


def test_advance_with_rebinds_a_shortened_step():
    spec, ns, rows = _spec_and_namespace()
    tl = tickloop.bind(spec, ns)
    tl.final(0, 0)  # steps 2-5 of tick 0: the integrator's input is 1
    half = tl.advance_with(dt_1=0.5)
    half(0)
    assert ns["V"][3] == 0.5  # x = 0.5 * 1
    assert half.__code__ is tl.advance.__code__


def _code(system):
    """The code object of the system's bound tick loop (None when it has none)."""
    tick = system._run.tick if system._run is not None else None
    return None if tick is None else tick.loop.__code__


def _system(gain):
    s = System(1.0)
    s.add(_Source("src"))
    s.add(_Integrator("int", gain))
    s.connect("src.y", "int.u")
    return s


def test_systems_of_the_same_wiring_reuse_the_loop_and_give_the_closed_form():
    r1, r2 = _system(1.0), _system(0.5)  # same wiring, another parameter
    res1, res2 = r1.run(20.0, finish=False), r2.run(20.0, finish=False)
    assert _code(r1) is _code(r2)  # same code, bound to other objects
    k = np.arange(21.0)
    np.testing.assert_array_equal(res1["int.x"], k ** 2)
    np.testing.assert_array_equal(res2["int.x"], 0.5 * k ** 2)
    other = System(1.0)
    other.add(_Source("src"))
    other.add(_Integrator("int"))
    other.add(_Integrator("int2"))
    other.connect("src.y", "int.u")
    other.connect("int.x", "int2.u")
    res3 = other.run(5.0, finish=False)
    assert _code(other) is not _code(r1)
    for s in (r1, r2, other):
        s.close()
    # int2 steps with int's new output x(k + 1) (Gauss-Seidel): x2(k) = sum_{i=1..k} i^2
    np.testing.assert_array_equal(res3["int.x"], k[:6] ** 2)
    np.testing.assert_array_equal(res3["int2.x"], np.concatenate([[0.0], np.cumsum(k[1:6] ** 2)]))


def test_a_further_run_of_a_system_reuses_its_compiled_loop():
    s = _system(1.0)
    s.run(5.0, finish=False)
    code = _code(s)
    res = s.run(10.0, finish=False)
    assert code is not None and _code(s) is code
    s.close()
    assert _code(s) is None  # closed: the loop and the objects it holds are released
    np.testing.assert_array_equal(res["int.x"], np.arange(6.0, 11.0) ** 2)  # t = 6 .. 10
