"""Errors shared by the master (:mod:`cosim.master`) and the FMU layer (:mod:`cosim.fmu`).

They live below both so that neither imports the other for them; :mod:`cosim.master`
re-exports them (``from cosim.master import FmuError`` keeps working).
"""
from __future__ import annotations

__all__ = ["CosimError", "FmuError", "NonFiniteError", "AlgebraicLoopError",
           "InitializationLoopError", "FmuTerminate"]


class CosimError(RuntimeError):
    """A failed co-simulation. Attributes: ``block``, ``function``, ``status``, ``time``
    [s], ``fmu_message`` and ``result`` (a :class:`cosim.master.Result` with what was
    recorded)."""

    def __init__(self, message: str, *, block: str | None = None, function: str | None = None,
                 status: str | None = None, time: float | None = None,
                 fmu_message: str | None = None, result=None):
        super().__init__(message)
        self.block = block
        self.function = function
        self.status = status
        self.time = time
        self.fmu_message = fmu_message
        self.result = result


class FmuError(CosimError):
    """An FMI function returned Discard, Error or Fatal (or could not be called)."""


class NonFiniteError(CosimError):
    """A signal became NaN or infinite. ``block``, ``variable`` (the port), ``kind``
    ("output" or "input"), ``value`` and ``time`` [s] name the first one (in the order
    the master computes a tick); ``function`` is "output" or "input"."""

    def __init__(self, message, *, block, variable, kind, value, time, result=None):
        super().__init__(message, block=block, function=kind, status="non-finite", time=time,
                         result=result)
        self.variable = variable
        self.kind = kind
        self.value = value


class AlgebraicLoopError(CosimError, ValueError):
    """A cycle of direct-feedthrough connections; ``blocks`` and ``connections`` name it."""

    def __init__(self, message, blocks, connections):
        super().__init__(message)
        self.blocks = list(blocks)
        self.connections = list(connections)


class InitializationLoopError(AlgebraicLoopError):
    """A loop of FMUs whose outputs at the start time depend on each other's did not
    settle in initialization mode; ``blocks`` and ``connections`` name it, ``time`` is
    the start time [s]."""

    def __init__(self, message, blocks, connections, time=None):
        super().__init__(message, blocks, connections)
        self.time = time
        self.function = "initialization"


class FmuTerminate(Exception):
    """An FMU asked to terminate the simulation (the master turns it into a stop).

    ``time`` [s] is where the run stops: the end of the communication step in which
    the FMU terminated (its outputs of that step are kept)."""

    def __init__(self, block: str, time: float):
        super().__init__(f"{block} requested terminateSimulation at t = {time} s")
        self.block = block
        self.time = time
