"""The Python side of the controller FMU: a worker process driving the controller stack.

The FMU's binary (``models/controller/``, native C, no libpython) starts this module as
``<interpreter> -B resources/controller_worker_main.py FD`` (a launcher that runs this
module with the FMU's ``resources/`` folder, which carries the ``cosim`` modules, first
on ``sys.path``; Python >= 3.10 with numpy and scipy), and talks to it over a shared
memory block inherited as file descriptor ``FD``:

* two process-shared POSIX semaphores in the block: ``req`` (host -> worker, "a command
  is ready") and ``ack`` (worker -> host, "the reply is ready"). A semaphore counts its
  posts, so no wake-up is lost whichever side comes first, and ``sem_post``/``sem_wait``
  order the memory accesses around them (POSIX memory synchronisation): the data written
  before a post is seen after the matching wait. Exactly one command is in flight.
* the command code, its status, the time, the step size, every variable value by value
  reference (``double`` slots; ``mode1`` and ``cell_file`` in their own slots), and a
  message text (the worker's log message or error, forwarded to the host's logger).

The layout (:data:`LAYOUT`) is defined here once; the export writes it into the C
header of the binary. Commands: HELLO (the worker's first reply, after importing numpy,
scipy and the controller stack - compiled on a machine's first start, see
:mod:`cosim.compiled`, within the binary's start timeout - : an interpreter that lacks
them answers an error naming what is missing; a warning when the stack cannot be
compiled there, e.g. without a compiler), INIT (a fresh :class:`~cosim.exchange.controller_core.ControllerCore` with the
parameters, then ``initialize``), SAMPLE (inputs in, outputs out at the present
communication point), STEP (``do_step``), RESET and QUIT. All control logic is the
Python stack's; this module only moves numbers.

When idle the worker checks every 0.5 s that its parent is still alive, so a host that
dies does not leave it behind.
"""
from __future__ import annotations

import ctypes
import mmap
import os
import sys
import time
import traceback

#: byte offsets in the shared block (``SEM_SLOT`` bytes are reserved per semaphore)
LAYOUT = {
    "SEM_SLOT": 64, "OFF_REQ": 0, "OFF_ACK": 64,
    "OFF_MAGIC": 128, "OFF_CMD": 132, "OFF_STATUS": 136, "OFF_MODE1": 140,
    "OFF_T": 152, "OFF_DT": 160,
    "OFF_VALUES": 256, "N_VALUES": 64,
    "OFF_CELL": 768, "CELL_LEN": 4096,
    "OFF_MSG": 4864, "MSG_LEN": 8192,
    "SIZE": 16384,
}
MAGIC = 0x43544C31  # "CTL1": layout version
COMMANDS = {"HELLO": 1, "INIT": 2, "SAMPLE": 3, "STEP": 4, "RESET": 5, "QUIT": 6}
#: reply status, as FMI's: ok, warning (message logged, call succeeds), error
STATUS = {"OK": 0, "WARNING": 1, "ERROR": 3}

_IDLE_CHECK_S = 0.5
#: how long the worker spins on the next command before it sleeps on the semaphore [s]
SPIN_S = 100e-6


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Block:
    """The shared block seen from Python (ctypes views on the mapping)."""

    def __init__(self, fd: int):
        L = LAYOUT
        self.mm = mmap.mmap(fd, L["SIZE"])
        base = ctypes.addressof(ctypes.c_char.from_buffer(self.mm))
        self.req = ctypes.c_void_p(base + L["OFF_REQ"])
        self.ack = ctypes.c_void_p(base + L["OFF_ACK"])
        self.ints = (ctypes.c_int32 * 4).from_buffer(self.mm, L["OFF_CMD"])  # cmd, status, mode1
        self.times = (ctypes.c_double * 2).from_buffer(self.mm, L["OFF_T"])  # t, dt
        self.values = (ctypes.c_double * L["N_VALUES"]).from_buffer(self.mm, L["OFF_VALUES"])
        magic = ctypes.c_uint32.from_buffer(self.mm, L["OFF_MAGIC"]).value
        if magic != MAGIC:
            raise RuntimeError(f"shared block layout {magic:#x} is not {MAGIC:#x}: the FMU's binary "
                               "and its cosim modules are from different exports")
        libc = ctypes.CDLL(None, use_errno=True)
        self._post, self._timedwait = libc.sem_post, libc.sem_timedwait
        self._trywait = libc.sem_trywait
        self._post.argtypes = self._trywait.argtypes = [ctypes.c_void_p]
        self._timedwait.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Timespec)]

    def wait_command(self, timeout_s: float) -> bool:
        """Wait for the host's next command; False after ``timeout_s`` without one.

        Spins on ``sem_trywait`` for up to :data:`SPIN_S` first: in a co-simulation the
        next command usually follows within microseconds, and waking a sleeping process
        costs 50-100 us on an idle machine."""
        spin_end = time.perf_counter() + SPIN_S
        while True:
            if self._trywait(self.req) == 0:
                return True
            if time.perf_counter() > spin_end:
                break
        deadline = time.time() + timeout_s
        ts = _Timespec(int(deadline), int((deadline % 1.0) * 1e9))
        while True:
            if self._timedwait(self.req, ctypes.byref(ts)) == 0:
                return True
            err = ctypes.get_errno()
            if err != 4:  # EINTR: wait again; ETIMEDOUT (110) or anything else: no command
                return False

    def reply(self, status: str, message: str = "") -> None:
        data = message.encode("utf-8", "replace")[: LAYOUT["MSG_LEN"] - 1]
        off = LAYOUT["OFF_MSG"]
        self.mm[off:off + len(data) + 1] = data + b"\0"
        self.ints[1] = STATUS[status]
        self._post(self.ack)

    @property
    def cell_file(self) -> str:
        off = LAYOUT["OFF_CELL"]
        raw = self.mm[off:off + LAYOUT["CELL_LEN"]]
        return raw.split(b"\0", 1)[0].decode("utf-8")


def _versions() -> str:
    import numpy
    import scipy

    import cosim
    from cosim import compiled
    import cosim.control.stack  # noqa: F401 - compiled here on the first start on a machine

    why = compiled.unavailable_reason()
    return (f"Python {sys.version.split()[0]} ({sys.executable}), numpy {numpy.__version__}, "
            f"scipy {scipy.__version__}, cosim from {os.path.dirname(cosim.__file__)}, "
            f"controller stack {'compiled' if why is None else 'not compiled: ' + why}")


class _Worker:
    def __init__(self, block: _Block):
        from cosim.exchange.controller_core import ControllerCore, variable_table

        self.block = block
        self.Core = ControllerCore
        rows = variable_table()
        self.params = [(r["vr"], r["name"]) for r in rows
                       if r["causality"] == "parameter" and r["type"] == "Real" and r["forward"]]
        self.inputs = [(r["vr"], r["name"]) for r in rows if r["causality"] == "input"]
        self.outputs = [(r["vr"], r["name"]) for r in rows if r["causality"] == "output"]
        self.core = None

    def _inputs_in(self) -> None:
        v, core = self.block.values, self.core
        for vr, name in self.inputs:
            setattr(core, name, v[vr])

    def _outputs_out(self) -> None:
        v, core = self.block.values, self.core
        for vr, name in self.outputs:
            v[vr] = float(getattr(core, name))

    def init(self) -> None:
        b = self.block
        core = self.Core()
        core.mode1 = int(b.ints[2])
        for vr, name in self.params:
            setattr(core, name, float(b.values[vr]))
        core.cell_file = b.cell_file
        self.core = core
        self._inputs_in()
        core.t = b.times[0]
        core.initialize(core.t)
        self._outputs_out()

    def sample(self) -> None:
        self._inputs_in()
        self.core.sample()
        self._outputs_out()

    def step(self) -> str | None:
        self._inputs_in()
        msg = self.core.do_step(self.block.times[0], self.block.times[1])
        self._outputs_out()
        return msg

    def serve(self, parent: int) -> int:
        b = self.block
        names = {v: k for k, v in COMMANDS.items()}
        while True:
            if not b.wait_command(_IDLE_CHECK_S):
                if os.getppid() != parent:  # the host has gone: nobody will ask again
                    return 0
                continue
            cmd = b.ints[0]
            try:
                if cmd == COMMANDS["SAMPLE"]:
                    self.sample()
                    b.reply("OK")
                elif cmd == COMMANDS["STEP"]:
                    msg = self.step()
                    if msg is None:
                        b.reply("OK")
                    else:
                        b.reply("ERROR", msg)
                elif cmd == COMMANDS["INIT"]:
                    self.init()
                    b.reply("OK")
                elif cmd == COMMANDS["RESET"]:
                    self.core = None
                    b.reply("OK")
                elif cmd == COMMANDS["QUIT"]:
                    b.reply("OK")
                    return 0
                else:
                    b.reply("ERROR", f"unknown command {cmd}")
            except Exception as e:  # noqa: BLE001 - every failure goes back to the host's log
                where = traceback.extract_tb(e.__traceback__)[-1]
                b.reply("ERROR", f"{names.get(cmd, cmd)}: {type(e).__name__}: {e} "
                                 f"({os.path.basename(where.filename)}:{where.lineno})")


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m cosim.exchange.controller_worker FD (started by the controller FMU)",
              file=sys.stderr)
        return 2
    parent = os.getppid()
    block = _Block(int(argv[1]))
    try:
        hello = _versions()
        worker = _Worker(block)
        status, kernel = _kernel_status()
    except BaseException as e:  # noqa: BLE001 - e.g. numpy missing: tell the host why
        block.reply("ERROR", f"the Python interpreter {sys.executable} cannot run the controller: "
                             f"{type(e).__name__}: {e} (it needs Python >= 3.10, numpy, scipy and "
                             f"the cosim modules in the FMU's resources; sys.path = {sys.path})")
        return 1
    block.reply(status, f"controller worker pid {os.getpid()}: {hello}; {kernel}")
    return worker.serve(parent)


def _kernel_status() -> tuple[str, str]:
    """Whether the controller stack runs compiled here (:mod:`cosim.compiled`: its bundled
    C is compiled on a machine's first start, within the binary's start timeout):
    ("OK", text), or ("WARNING", why not: the Python stack runs, same results, slower),
    said once, in the reply to HELLO."""
    from cosim import compiled
    import cosim.control.stack  # noqa: F401 - compiled here on the first start on a machine

    why = compiled.unavailable_reason()
    if why is None:
        return "OK", "controller stack compiled"
    return "WARNING", (f"the controller stack is not compiled ({why}): "
                       "the Python controller stack runs instead (same results, slower)")


if __name__ == "__main__":
    sys.stdout.flush()
    code = main(sys.argv)
    sys.stderr.flush()
    os._exit(code)  # no interpreter teardown work (the block stays mapped to the end)
