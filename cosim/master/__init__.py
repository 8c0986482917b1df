"""Co-simulation master: blocks, connections, schedule, stepping, events, stop rules.

Rooms: :mod:`.structure` (blocks, connections, checks, slot layout), :mod:`.graph`
(strong components, loop check, topological and start-up order), :mod:`.algorithm` (the
schedule of a tick -> the tick specification), :mod:`.tickloop` (the code generator),
:mod:`.events` (events, stop conditions), :mod:`.observers` (recorder, progress, CSV),
:mod:`.nonfinite` (the non-finite monitor), :mod:`.result`, :mod:`.execution` (start-up,
ticks, short step, error attribution) and :mod:`.system` (the :class:`System` users build
and run). This docstring is the specification of what they do together.

Semantics
=========

Time grid. The system has a base step ``h`` [s] and start time ``t0``; time is an
integer tick count ``k`` with ``t_k = t0 + k*h`` (never accumulated). Every block has a
period that is an integer multiple ``p`` of ``h`` and is called at the ticks with
``k % p == 0`` (with ``dt = p*h``); between its ticks its outputs are held.

Two kinds of blocks, by how their outputs relate to their inputs at the same tick:

* *feedthrough* blocks (Python blocks with ``feedthrough`` true or a set of inputs,
  FMU blocks with ``direct_feedthrough=True``): ``step(t, dt, u(t))`` returns the
  outputs at t, held over [t, t + dt). A controller is one.
* *state* blocks (everything else, including every FMU block by default):
  ``step(t, dt, u(t))`` advances from t to t + dt with the inputs held and returns the
  outputs at t + dt, which other blocks see from the block's next tick on. A
  Co-Simulation FMU is stepped as set inputs / doStep(t, dt) / get outputs, so its
  outputs at tick t are those at communication point t computed with the inputs held
  over the previous interval; a Model Exchange FMU is integrated the same way.

One tick k, in this order:

1. scheduled events of tick k are applied;
2. state blocks with ``p > 1`` due at k publish the outputs of their previous step;
3. feedthrough blocks due at k run in topological order of the direct-feedthrough
   graph: gather inputs (current values, through the port mappings), step, publish;
4. the inputs of the state blocks due at k are gathered (values at t_k);
5. observers see the tick: the recorder row at t_k holds the state outputs at t_k,
   the feedthrough outputs at t_k and the inputs at t_k; stop conditions are evaluated
   on these values (a stop ends the run at t_k, before step 6, so no block has stepped
   past the stop);
6. state blocks due at k step from t_k to t_k + dt, in the order they were added,
   except within a loop of FMU state blocks: there the FMUs without continuous states
   (sampled controllers) step before those with states, so that the order of addition
   does not change the result of a plant FMU <-> controller FMU loop.
   Gauss-Seidel (default): a state block that comes after the state block feeding it,
   with the same period, is stepped with that block's new output (at t_k + dt);
   Jacobi (``method="jacobi"``): every state block is stepped with the inputs of
   step 4, so the order of state blocks does not matter.

The closed loop "charger controller (feedthrough) <-> plant CS FMU" therefore runs as:
the controller reads V_t, T at t_k (plant outputs after its previous doStep), its
command is applied to the plant over [t_k, t_k + h). A run to ``t_end`` executes ticks
up to ``K = (t_end - t0)/h`` with step 6 of tick K left out; a later ``run`` continues
with step 6 of tick K (``run(..., finish=False)`` keeps the blocks alive for that).

Feedthrough and algebraic loops. The ordering graph has an edge ``a -> b`` for every
connection from a feedthrough block a to a feedthrough block b; the edge is *direct*
when the input of b acts directly on b's outputs (all inputs of a Python block with
``feedthrough=True``; the listed ones for a collection; for an FMU block in
direct-feedthrough mode the inputs its outputs depend on per ``<ModelStructure>``).
A cycle of direct edges is an algebraic loop: :class:`AlgebraicLoopError` names the
blocks and the connections. A cycle closed by a non-direct edge is cut there (that
input sees the source's value of the previous tick); ``System.schedule()`` lists it.
State blocks never take part in a loop: they break every cycle through them.

ModelStructure of FMUs. The dependencies of the FMU outputs on its inputs during a
run (``<Outputs>``) define the block's direct edges with ``direct_feedthrough=True``
(above) and are not used in the default (sampled) mode; those at the start time
(``<InitialUnknowns>``) order the start-up (below).

Initialization. Every block starts once, at t0 (``start(t0, u)``; an FMU: instantiate,
start values, initialization mode, inputs ``u``, exit), in this order:

* a block starts when every block feeding it has started, with their outputs at t0;
* a connection whose source has not computed its outputs yet leaves the destination's
  input at its own start value (an FMU's from its model description); the source
  holds no value before that: an FMU output's ``start`` attribute is none, a Python
  block has values only if it declares ``initial_outputs``. So no FMU input is ever
  set from an output that has not been computed;
* in a cycle, a block whose missing inputs its outputs at t0 do not depend on starts
  first: a Python block's ``init_feedthrough`` (default ``feedthrough``) names the
  inputs they depend on; an FMU's are read from ``<ModelStructure><InitialUnknowns>``
  (FMI 3: ``<InitialUnknown>``; an output listed without ``dependencies`` depends on
  every input, an output not listed is ``initial="exact"`` and depends on none). An
  input fed by a Python block declaring ``initial_outputs`` does not hold its block
  back either (it is given those): the charger <-> plant loop starts the plant with the
  charger's initial outputs, then the charger with the plant's outputs at t0;
* when every remaining block waits for an input its outputs at t0 depend on, the FMUs
  of a loop that no other waiting block feeds (the strongly connected component of
  those connections; the first such in the order of addition) are settled together:
  all enter initialization mode, then, in rounds, every one gets the inputs computed
  in the previous round (its start values in the first, for sources not computed yet)
  and returns its outputs, until no exchanged value changes by more than
  ``INIT_RTOL`` * max(|value|, 1) in a round; then each exits initialization mode with
  the settled inputs (gathered before the first exit). The rounds are Jacobi
  iterations, so the result does not depend on the order the blocks were added in.
  A loop that does not settle in ``INIT_MAX_ROUNDS`` rounds, or whose values become
  non-finite, raises :class:`InitializationLoopError` naming its blocks and
  connections. A loop with one FMU is cut there, a loop without FMUs at its first
  block in the order of addition (the FMU, or that block, starts with the inputs known
  so far); a Python block in a loop starts once, after the loop's FMUs.

The closed loop "plant FMU <-> controller FMU" (both sampled) is therefore one settled
loop: the plant is initialized with its own coolant start value, not with the
controller's output slot, whatever the order of addition. The ticks after t0 still
follow step 6 above: with Gauss-Seidel the controller FMU (no continuous states) steps
first and the plant integrates with its new command, in either order of addition (two
FMUs with states in a loop step in the order of addition; Jacobi does not depend on it).

Stop time. ``run(t_end)`` with ``t_end`` off the grid runs the ticks up to the last
one before it and then one shortened step of every block to ``t_end`` (all blocks at
the base step, FMUs that can take a variable step); the run then cannot be continued.
A block that asks to end the simulation (an FMU's ``terminateSimulation``, Discard +
fmi2Terminated) stops the run at the end of the step in which it asked: that tick is
recorded with the block's outputs of that step, and ``result.stop`` names
"block.terminateSimulation".

Ports. A port holds one double per element; ``port_kinds`` of a block ("real",
"integer", "boolean") are checked in connections (:func:`cosim.ports.check_kinds`:
an Integer or Boolean output drives a Real input; a Real output drives an Integer or
Boolean input only through a mapping) and recorded with their numpy type. An FMI 3
array port of shape s takes prod(s) slots, recorded as ``block.port[i,j]``; its
connections must join ports of the same shape. A Python block declares array ports with
``port_sizes`` / ``port_shapes`` (port -> slots / shape); its ``u`` holds one value per
slot and ``step`` returns one per output slot, elements flat in port order.

Fast blocks (:mod:`cosim.fastblock`, every FMU block) give the master source lines
that the generated loop inlines instead of a ``step`` call.

Events are data: ``at(t, "block.var", x)`` sets, at the start of tick t, an
unconnected input port (FMU or Python), any other FMU variable (tunable parameter, an
input that is not a port) or an attribute of a Python block (restricted to its
``parameters`` if it declares them). Stop conditions are ``(signal, op, value)`` tuples
or callables ``fn(t, signals) -> bool``; the result says which fired and when.

Errors. A failing FMU call raises :class:`FmuError` (block, FMI function, status,
time, FMU message); an exception in a Python block becomes :class:`CosimError` naming
the block. ``error.result`` holds what was recorded up to the failing tick, and the
output file, if requested, is written before raising. Blocks are always finished (also
on KeyboardInterrupt).

Non-finite signals. A NaN or an infinity in any signal stops the run with
:class:`NonFiniteError` naming the block, the port (output, or an input set by an
event or a connection mapping) and the time of the first tick where it appears; the
result holds the rows up to and including that tick. The check costs nothing per tick:
the rows recorded are scanned with numpy after each chunk of ticks (at most
``Recorder.chunk_rows`` rows, 4096; so the run may have gone on some ticks before it
stops; those rows are dropped). When a later error
(an FMU rejecting the NaN input, a Python block raising on it) comes first, the NaN is
still reported as the cause if it appeared at an earlier tick; at the same tick the
original error is kept and the NaN is added to its message. Only recorded ticks are
scanned: with decimation (``record(every=N)``) a value that is non-finite only between
recorded ticks is not seen. ``System(..., check_finite=False)`` turns the check off;
a block may list ports whose non-finite values are intended in ``allow_nonfinite``
(a collection of port names, or True for all).

Speed. The tick loop is generated Python source (:mod:`cosim.master.tickloop`;
:func:`cosim.master.algorithm.bind_tick` describes the tick as a ``TickSpec``): all signal values live in
one ctypes double array, per-block index lists are unrolled into the code, FMUs are
called through bound ctypes functions on that array, the recorder copies the array into
one numpy array preallocated for the run (:class:`~cosim.master.observers.Recorder`: sized from
the ticks the run can record, trimmed at its end, read as views). The compiled code is
cached on the wiring, so a further run, or another system wired the same way, only
binds it to its objects. The master
allocates nothing per tick besides the floats Python creates anyway (Python blocks
return their own tuples).
"""
from ..errors import (AlgebraicLoopError, CosimError, FmuError, FmuTerminate,
                      InitializationLoopError, NonFiniteError)
from .events import Event, FiredEvent, StopCondition, StopInfo
from .graph import INIT_MAX_ROUNDS, INIT_RTOL
from .result import Result
from .system import System

__all__ = [
    "System", "Result", "Event", "StopCondition", "StopInfo", "FiredEvent",
    "CosimError", "FmuError", "AlgebraicLoopError", "InitializationLoopError", "FmuTerminate",
    "NonFiniteError", "INIT_MAX_ROUNDS", "INIT_RTOL",
]
