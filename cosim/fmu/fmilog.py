"""FMU log messages: the FMI 2 logger callback and the mapping of FMI statuses to
Python log levels (logger ``cosim.fmu``).

fmpy's native logger proxy (which formats the variadic FMI 2 message) calls one global
Python function; it is ours, and it dispatches on the ``componentEnvironment`` to the
object that instantiated the FMU (anything with ``_on_log(status, category, message)``).
FMI 3 passes a per-instance callback, so it needs no dispatch.
"""
from __future__ import annotations

import logging
import weakref
from ctypes import byref

from .variables import status_name

log = logging.getLogger("cosim.fmu")

#: FMI status -> Python log level (OK -> DEBUG, Warning/Discard -> WARNING, ...)
LEVEL = {0: logging.DEBUG, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR,
         4: logging.CRITICAL, 5: logging.INFO}

_SINKS: "weakref.WeakValueDictionary[int, object]" = weakref.WeakValueDictionary()
_NEXT_ID = [1]
_C_CALLBACKS: list = []  # [logger, allocate, free] ctypes callbacks, created once


def _fmi2_log(env, instance_name, status, category, message):
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink._on_log(status, category, message)  # noqa: SLF001 - the sink registered itself here
    else:  # an fmpy user outside this package: keep fmpy's behaviour
        label = status_name(2, status).upper()
        print(f"[{label}] {message.decode('utf-8', 'replace') if message else ''}")


def register(sink) -> int:
    """A new componentEnvironment id whose FMI 2 messages reach ``sink._on_log``."""
    env_id = _NEXT_ID[0]
    _NEXT_ID[0] += 1
    _SINKS[env_id] = sink
    return env_id


def unregister(env_id: int) -> None:
    _SINKS.pop(env_id, None)


def fmi2_callbacks(env_id: int):
    """A fmi2CallbackFunctions struct whose logger reaches the sink ``env_id``."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy

    if not _C_CALLBACKS:
        _C_CALLBACKS.extend([fmi2CallbackLoggerTYPE(_fmi2_log),
                             fmi2CallbackAllocateMemoryTYPE(calloc),
                             fmi2CallbackFreeMemoryTYPE(free)])
    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _C_CALLBACKS
    cb.componentEnvironment = env_id
    # replaces cb.logger by fmpy's native proxy, which formats the variadic message and
    # calls one global Python function: (re)make it ours before every instantiation
    addLoggerProxy(byref(cb))
    return cb
