"""The first base of the controller stack's classes, compiled or not (:mod:`cosim.compiled`).

The stack's classes are plain Python. Where a C compiler exists, Cython compiles them
from the same source, with the C types of their attributes declared in a ``.pxd`` file
next to each module. A compiled class is an extension type, and one that also derives
from a Python class (:class:`cosim.blocks.Block`) needs an extension type as its first
base: this one (``class StateEstimator(Typed, Block)``). It also makes a pickle the same
in both forms, a dict of the attribute values, so that a controller pickled where the
stack is compiled loads where it is not, and back.
"""
from __future__ import annotations

import copyreg

from cosim import compiled


class Typed:
    """Base of a class whose attributes may be C fields (declared in the module's .pxd)."""

    def __reduce_ex__(self, protocol):
        return copyreg.__newobj__, (type(self),), self.__getstate__()

    def __getstate__(self) -> dict:
        """Every attribute: the declared C fields and the instance dict."""
        return compiled.attributes(self)

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            setattr(self, name, value)
