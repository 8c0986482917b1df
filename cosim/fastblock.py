"""The interface between the master's generated tick loop and *fast* blocks.

A Python block is called by the master as ``outputs = block.step(t, dt, u)``. A fast
block (every :class:`cosim.fmu.FmuBlock`) instead gives the master lines of Python
source that the master inlines into its generated loop, so that a tick costs a few
foreign calls and no Python call per block. A block is fast when it has a callable
``fast_ops``; it then implements:

``fast_ops(V, in_off, out_off, time_cell, prefix) -> FastOps``
    Called once per run before the loop is generated. ``V`` is the master's ctypes
    double array (the signal vector); the block's inputs are at
    ``V[in_off : in_off + n_in]`` and its outputs go to ``V[out_off : out_off + n_out]``
    (``n_in``/``n_out``: the number of slots of its ports, see ``port_sizes``).
    ``time_cell`` is a ``c_double`` sharing ``V[0]``, the current time t [s]. Every name
    the returned lines use, other than ``t``, ``k``, ``V`` and ``st`` (a scratch local),
    starts with ``prefix`` and is defined in ``FastOps.namespace``.
``set_period(dt)``
    The communication step [s] the advance lines take (called before the loop runs).
``start(t0, u)``, ``finish()``, ``set(name, value)``
    As for every block; ``set`` is how scheduled events reach a variable that is not
    an input port.
``enter_initialization(t0)``, ``initialization_outputs(u)`` (optional)
    A block that has them can be evaluated more than once at t0: the master settles a
    loop of such blocks at the start time (:mod:`cosim.master`, "Initialization") by
    calling ``enter_initialization`` on each, then ``initialization_outputs(u)`` (set
    the inputs, return the outputs) in rounds, then ``start(t0, u)``, which ends the
    initialization.
attributes
    ``inputs``, ``outputs``, ``units``, ``direct_feedthrough`` (bool),
    ``feedthrough``/``init_feedthrough`` (inputs that act directly on the outputs),
    ``input_start`` and ``initial_outputs`` (flat lists of doubles for the slots),
    ``variables`` (names that events may set), and optionally ``port_kinds``
    (port -> "real"/"integer"/"boolean"), ``port_sizes`` (port -> number of slots),
    ``port_shapes`` (port -> array shape, () for scalars) and ``variable_step``
    (False if the block cannot take a step shorter than its period: a run whose
    stop time is off the grid then fails with a clear error).

The lines of :class:`FastOps` (each a statement at the loop's indentation):

* ``set_lines`` copy the inputs from V into the block;
* ``advance_lines`` advance the block from t to t + dt (a state block), or do its
  per-tick work after the set/get (a direct-feedthrough block);
* ``get_lines`` write the outputs into V;
* ``terminated``: None, or an expression that is true at a tick at or after the time
  the block asked to end the simulation (the master then stops there, after recording
  the tick: the block's outputs of its last step are kept).

A state block runs ``set + advance + get`` in step 6 of a tick; a direct-feedthrough
block ``set + get`` in step 3 and ``advance`` in step 6 (see :mod:`cosim.master`).
Errors are raised from the lines (``FmuError``); the master turns them into a failed
run naming the block.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["FastOps", "is_fast_block"]


@dataclass
class FastOps:
    namespace: dict[str, Any] = field(default_factory=dict)
    set_lines: list[str] = field(default_factory=list)
    advance_lines: list[str] = field(default_factory=list)
    get_lines: list[str] = field(default_factory=list)
    terminated: str | None = None


def is_fast_block(block) -> bool:
    """True if ``block`` implements the fast-block interface (see the module docstring)."""
    return callable(getattr(block, "fast_ops", None))
