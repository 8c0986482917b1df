"""Test helper: call a test module's function in a process where the controller stack is
not compiled (``COSIM_PURE_PYTHON=1``, see :mod:`cosim.compiled`), to compare it with the
compiled stack of the test process.

``pure_python`` (a session fixture, tests/conftest.py) is a worker process that imports the module of the
function it is given (by name, from the tests folder), calls it with the pickled
arguments and sends back the pickled result; an exception is raised again in the test
process with the worker's traceback. Arguments and results must pickle: module-level
functions, ``functools.partial`` of them, numpy arrays, the project's objects.
"""
from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
import traceback
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _send(f, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(struct.pack("<Q", len(data)) + data)
    f.flush()


def _receive(f):
    head = f.read(8)
    if len(head) < 8:
        raise EOFError("the pure-Python worker ended")
    (n,) = struct.unpack("<Q", head)
    return pickle.loads(f.read(n))


class PurePython:
    """A worker process with the uncompiled stack (started on the first call)."""

    def __init__(self):
        self.proc = None

    def _start(self):
        env = dict(os.environ, COSIM_PURE_PYTHON="1")
        env["PYTHONPATH"] = os.pathsep.join(p for p in (env.get("PYTHONPATH"), str(TESTS)) if p)
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__))], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        status, compiled = _receive(self.proc.stdout)
        assert status == "ready" and compiled is False, "the worker's stack is compiled"

    def call(self, fn, *args, **kwargs):
        """fn(*args, **kwargs) in the worker; fn is a module-level function."""
        if self.proc is None:
            self._start()
        _send(self.proc.stdin, (fn.__module__, fn.__qualname__, args, kwargs))
        status, value = _receive(self.proc.stdout)
        if status == "error":
            raise RuntimeError(f"in the pure-Python worker:\n{value}")
        return value

    def close(self):
        if self.proc is not None:
            self.proc.stdin.close()
            self.proc.wait(timeout=60)
            self.proc = None


def _serve() -> None:
    import importlib

    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # prints of the functions go to stderr, not into the results
    import cosim.control.stack  # noqa: F401 - the stack is imported before the first call
    from cosim.compiled import is_compiled

    _send(out, ("ready", is_compiled("cosim.control.stack")))
    inp = sys.stdin.buffer
    while True:
        try:
            module, name, args, kwargs = _receive(inp)
        except EOFError:
            return
        try:
            fn = importlib.import_module(module)
            for part in name.split("."):
                fn = getattr(fn, part)
            _send(out, ("ok", fn(*args, **kwargs)))
        except Exception:  # noqa: BLE001 - sent back to the test
            _send(out, ("error", traceback.format_exc()))


if __name__ == "__main__":
    _serve()
