"""Command/acknowledge handshake between two processes over shared memory.

Used by :mod:`cosim.fmu.isolation` (an FMU in a worker process): the parent posts a command
word, the worker runs it and posts the same word back as its acknowledgement. The words
are the first two cache lines of the shared block (:data:`CHANNEL_BYTES`), one line per
side, each written only by its owner:

====  ==========================================================================
word  parent line (0-7) / worker line (8-15)
====  ==========================================================================
0/8   command (parent) / acknowledged command (worker): sequence << 4 | code
1/9   ``sleeping``: this side waits on the other side's word
2/10  maximum spin before sleeping [ns]
3/11  current spin [ns] (adaptive: halved while sleeps come often)
4/12  own word at the last sleep
5/13  waits that did not end within the spin ("sleeps")
6/14  of them: blocked in FUTEX_WAIT and woken by the other side
7/15  (worker) status of the acknowledged command
====  ==========================================================================

Why a wake-up cannot be lost (the C source, ``handshake.c``, says it in full): a waiter
sets its ``sleeping`` flag (sequentially consistent) before its last load of the word,
the poster stores the word (sequentially consistent) before it loads the flag, so one of
them sees the other's store; ``FUTEX_WAIT`` compares the word and sleeps atomically with
respect to ``FUTEX_WAKE``. Everything written before a post (inputs, outputs, status) is
visible after the wait (release store, acquire load). Both sides spin first (most
commands of a running simulation are answered within microseconds) and the spin is done
in C, with ``pause`` between loads, holding the GIL; the futex sleep releases it. The
command word's sequence number is advanced in C (one store posts number and code), so a
round trip is one foreign call from Python: the functions are called through
``ctypes.PyDLL`` with the channel address as a ready ``c_void_p`` and small ints only
(no per-call argument conversion, no GIL hand-over while spinning).

The helper is compiled on first use with the system C compiler into the cache of
:mod:`cosim.ccache`. Linux only (futex).
"""
from __future__ import annotations

import ctypes
import sys
from pathlib import Path

from .. import ccache

CHANNEL_BYTES = 128  # two cache lines
PARENT, WORKER = 0, 8  # first int64 word of each side's line
WORD, SLEEPING, SPIN_MAX_NS, SPIN_NS, LAST_SLEEP, N_SLEEPS, N_BLOCKED, STATUS = range(8)

#: results of wait_ack (and call: OK_STATUS / ERROR_STATUS instead of the last two)
TIMED_OUT, WITHIN_SPIN, AFTER_SLEEP, ERROR_STATUS = 0, 1, 2, 3
OK_STATUS = 1

_SOURCE = Path(__file__).with_name("handshake.c")
_LIB = None


class HandshakeUnavailable(RuntimeError):
    """The futex helper cannot be built or loaded here (not Linux, no C compiler)."""


_FLAGS = ["-std=c11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra",
          "-Werror"]


def library_path() -> Path:
    """Where the compiled helper for this source and platform lives (or will)."""
    return ccache.library_path(_SOURCE, "handshake", _FLAGS)


def library() -> ctypes.PyDLL:
    """The helper (built if needed), loaded with ``PyDLL``: called with the GIL held,
    it releases the GIL itself while it sleeps."""
    global _LIB
    if _LIB is None:
        if not sys.platform.startswith("linux"):
            raise HandshakeUnavailable(f"isolated FMUs need Linux futexes; this is {sys.platform}")
        try:
            path = ccache.build(_SOURCE, "handshake", _FLAGS, "the isolated FMUs' handshake helper")
        except ccache.BuildUnavailable as e:
            raise HandshakeUnavailable(str(e)) from None
        lib = ctypes.PyDLL(str(path))
        # arguments: the channel as a c_void_p, then C ints; int64 results declared
        for name in ("cosim_hs_post", "cosim_hs_next", "cosim_hs_ack_next"):
            getattr(lib, name).restype = ctypes.c_int64
        lib.cosim_hs_ack.restype = None
        _LIB = lib
    return _LIB


class Channel:
    """One side's view of the handshake words at address ``addr`` of a shared block
    (``words``: an int64 ctypes array over the same block, for reading the counters).
    ``spin_ns``: this side's spin before it sleeps. ``timeout_ms`` < 0 waits without a
    bound; codes are 0..15.

    Parent: :meth:`post` (returns the command word), :meth:`call` (post and wait:
    OK_STATUS, ERROR_STATUS or TIMED_OUT), :meth:`wait_ack` (AFTER_SLEEP or TIMED_OUT).
    Worker: :meth:`next` (the new command word, or the acknowledged one on a timeout),
    :meth:`ack`, :meth:`ack_next`. The ``c_*`` attributes are the raw functions (first
    argument :attr:`ptr`) for inlined hot paths."""

    def __init__(self, addr: int, words, spin_ns: int, side: int):
        lib = library()
        self.addr = addr
        self.ptr = ctypes.c_void_p(addr)
        self.words = words
        words[side + SPIN_MAX_NS] = words[side + SPIN_NS] = max(0, int(spin_ns))
        self.c_post, self.c_call, self.c_wait_ack = lib.cosim_hs_post, lib.cosim_hs_call, lib.cosim_hs_wait_ack
        self.c_next, self.c_ack, self.c_ack_next = lib.cosim_hs_next, lib.cosim_hs_ack, lib.cosim_hs_ack_next

    def post(self, code: int) -> int:
        return self.c_post(self.ptr, code)

    def call(self, code: int, timeout_ms: int) -> int:
        return self.c_call(self.ptr, code, timeout_ms)

    def wait_ack(self, timeout_ms: int) -> int:
        return self.c_wait_ack(self.ptr, timeout_ms)

    def next(self, timeout_ms: int) -> int:
        return self.c_next(self.ptr, timeout_ms)

    def ack(self, status: int = 0) -> None:
        self.c_ack(self.ptr, status)

    def ack_next(self, status: int, timeout_ms: int) -> int:
        return self.c_ack_next(self.ptr, status, timeout_ms)

    def counter(self, side: int, field: int) -> int:
        return self.words[side + field]

    def close(self) -> None:
        """Drop the view of the shared block (the memory is unmapped with its last view)."""
        self.words = None
