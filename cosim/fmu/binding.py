"""The raw ctypes binding of one FMU instance: bound FMI functions called without
argument conversion, status checks, and typed value transfers on preallocated buffers.

fmpy loads the library and instantiates; this module binds the functions the hot path
needs as plain ctypes function pointers (no ``argtypes``: the callers pass ctypes
objects), so a call costs one foreign call and nothing else.
"""
from __future__ import annotations

import ctypes
import logging
from ctypes import (c_bool, c_double, c_float, c_int, c_int8, c_int16, c_int32, c_int64, c_size_t,
                    c_uint, c_uint8, c_uint16, c_uint32, c_uint64, c_void_p)
from typing import Callable, Sequence

from .variables import FmuVariable

log = logging.getLogger("cosim.fmu")

__all__ = ["FmiBinding", "TypedValues"]

# FMI type -> (function suffix, C type of one value) per FMI version
_FMI2_TYPES = {"Real": ("Real", c_double), "Integer": ("Integer", c_int),
               "Enumeration": ("Integer", c_int), "Boolean": ("Boolean", c_int)}
_FMI3_TYPES = {"Float64": ("Float64", c_double), "Float32": ("Float32", c_float),
               "Int8": ("Int8", c_int8), "UInt8": ("UInt8", c_uint8),
               "Int16": ("Int16", c_int16), "UInt16": ("UInt16", c_uint16),
               "Int32": ("Int32", c_int32), "UInt32": ("UInt32", c_uint32),
               "Int64": ("Int64", c_int64), "UInt64": ("UInt64", c_uint64),
               "Enumeration": ("Int64", c_int64), "Boolean": ("Boolean", c_bool)}


def fmi_type_suffix(version: int, fmi_type: str) -> str:
    """"Real", "Float64", ...: the suffix of fmiXSet<suffix>/fmiXGet<suffix>."""
    table = _FMI2_TYPES if version == 2 else _FMI3_TYPES
    if fmi_type not in table:
        raise TypeError(f"FMI {version} type {fmi_type} has no numeric get/set functions")
    return table[fmi_type][0]


class FmiBinding:
    """Bound FMI functions of one instance (``fmu``: an instantiated fmpy FMU object).

    ``error(function, status, time, extra)`` makes the exception raised for a failing
    status (the owner knows the block name, the time and the FMU's log); ``name``
    labels warnings. ``raw[name]`` is the bound function; ``comp`` the instance pointer.
    """

    def __init__(self, fmu, version: int, name: str, error: Callable, now: Callable[[], float]):
        self.fmu = fmu
        self.version = version
        self.name = name
        self.error = error
        self.now = now
        self.comp = c_void_p(fmu.component)
        self.raw: dict[str, Callable] = {}
        self._dll = fmu.dll

    def bind(self, names: Sequence[str]) -> dict:
        """Bind ``names`` (restype int, no argtypes); returns ``raw``."""
        FP = self._dll._FuncPtr  # noqa: SLF001 - ctypes' function-pointer type of this library
        for n in names:
            if n not in self.raw:
                f = FP((n, self._dll))
                f.restype = c_int
                self.raw[n] = f
        return self.raw

    def chk(self, function: str, st: int, time: float | None = None, extra: str = "") -> None:
        """Raise for Discard/Error/Fatal; log a Warning."""
        if st:
            if st == 1:
                log.warning("%s: %s returned Warning at t = %.9g s", self.name, function,
                            self.now() if time is None else time)
                return
            raise self.error(function, st, time, extra)

    def call(self, function: str, *args, time: float | None = None, extra: str = "") -> None:
        """Call the bound ``function`` with ctypes arguments and check its status."""
        st = self.raw[function](self.comp, *args)
        if st:
            self.chk(function, st, time, extra)


class TypedValues:
    """Moves the values of a list of variables (any numeric FMI type, scalars or FMI 3
    arrays) between a flat list of doubles and the FMU: one set/get call per FMI type,
    on buffers allocated once. Integer kinds are rounded to the nearest integer when set,
    Booleans are ``value != 0``; values read come back as doubles."""

    def __init__(self, binding: FmiBinding, variables: Sequence[FmuVariable]):
        self.binding = binding
        self.variables = tuple(variables)
        v = binding.version
        table = _FMI2_TYPES if v == 2 else _FMI3_TYPES
        VR = c_uint if v == 2 else c_uint32
        groups: dict[str, list[tuple[int, FmuVariable]]] = {}
        pos = 0
        self.size = 0
        for var in self.variables:
            if var.type not in table:
                raise TypeError(f"{binding.name!r}: {var.name!r} is {var.type}, not a numeric FMI "
                                f"{v} type")
            groups.setdefault(var.type if var.type != "Enumeration" else table[var.type][0],
                              []).append((pos, var))
            pos += var.size
        self.size = pos
        self.groups = []
        for typ, members in groups.items():
            suffix, ctype = table[typ]
            idx = [p + j for p, var in members for j in range(var.size)]
            n_vals = len(idx)
            vrs = (VR * len(members))(*[var.vr for _, var in members])
            buf = (ctype * max(1, n_vals))()
            binding.bind([f"fmi{v}Set{suffix}", f"fmi{v}Get{suffix}"])
            conv = float if ctype in (c_double, c_float) else (bool if ctype is c_bool else
                                                               (lambda x: int(round(x))))
            self.groups.append((suffix, vrs, c_size_t(len(members)), c_size_t(n_vals), buf, idx,
                                conv, members))
        self.names = [var.name for var in self.variables]

    def describe(self, values: Sequence[float]) -> str:
        """"a = 1, b = 2" for an error message (at most 8 variables)."""
        return describe_values(self.variables, values)

    def set(self, values: Sequence[float], time: float | None = None) -> None:
        b = self.binding
        v = b.version
        for suffix, vrs, nvr, nval, buf, idx, conv, members in self.groups:
            for k, i in enumerate(idx):
                buf[k] = conv(values[i])
            fn = f"fmi{v}Set{suffix}"
            st = (b.raw[fn](b.comp, vrs, nvr, buf) if v == 2 else
                  b.raw[fn](b.comp, vrs, nvr, buf, nval))
            if st:
                b.chk(fn, st, time, extra="while setting " + describe_values(
                    [var for _, var in members], [values[i] for i in idx]))

    def get(self, out: list | None = None, time: float | None = None) -> list:
        b = self.binding
        v = b.version
        out = [0.0] * self.size if out is None else out
        for suffix, vrs, nvr, nval, buf, idx, conv, members in self.groups:
            fn = f"fmi{v}Get{suffix}"
            st = (b.raw[fn](b.comp, vrs, nvr, buf) if v == 2 else
                  b.raw[fn](b.comp, vrs, nvr, buf, nval))
            if st:
                b.chk(fn, st, time, extra="while getting " + ", ".join(var.name for _, var in members))
            for k, i in enumerate(idx):
                out[i] = float(buf[k])
        return out

    def set_from(self, V, off: int, time: float | None = None) -> None:
        """Set from the master's signal vector ``V[off:off + size]``."""
        self.set(V[off:off + self.size], time)

    def get_into(self, V, off: int, time: float | None = None) -> None:
        """Get into ``V[off:off + size]``."""
        V[off:off + self.size] = self.get(time=time)


def describe_values(variables: Sequence[FmuVariable], values: Sequence[float]) -> str:
    """"a = 1, b = 2" for an error message (at most 8 variables; ``values`` flat)."""
    parts = []
    pos = 0
    for var in variables:
        chunk = list(values[pos:pos + var.size])
        pos += var.size
        val = chunk[0] if var.size == 1 and chunk else chunk
        parts.append(f"{var.name} = {val!r}")
    if len(parts) > 8:
        parts = parts[:8] + [f"... ({len(parts) - 8} more)"]
    return ", ".join(parts)


def pointer_pair(ctype=c_bool):
    """(value, pointer) of a fresh ctypes scalar."""
    x = ctype()
    return x, ctypes.pointer(x)
