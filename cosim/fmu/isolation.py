"""An FMU in a worker process: ``FmuBlock(..., isolate=True)``; this module is the parent's
side (the proxy), :mod:`cosim.fmu.isolation_worker` the worker's.

A foreign FMU is native code of unknown quality: a NULL dereference, an ``abort()`` or
an endless loop in ``doStep`` would take the master (and everything it recorded) down
with it. With ``isolate=True`` the block runs the FMU in a separate Python process (the
*worker*), which loads it with the ordinary in-process :class:`~cosim.fmu.FmuBlock`
machinery; the master keeps a proxy. When the worker dies or hangs, the proxy raises
:class:`~cosim.master.FmuError` naming the block, the FMI function in progress and the
simulation time (``status`` is e.g. ``"crashed (SIGSEGV)"`` or ``"timeout"``), and the
master returns what it recorded (``error.result``, and the output file if requested).

Protocol
========

* The parent extracts the FMU (safely, :mod:`cosim.fmu.archive`) into its own temporary
  folder and removes it in ``finish()`` whatever happened to the worker.
* The worker is ``python -c ...`` started with ``subprocess`` (no fork of the master),
  with core dumps disabled and, on Linux, killed if the parent dies
  (``PR_SET_PDEATHSIG``). Ctrl-C is left to the parent.
* Per step no Python object crosses the process boundary: the time, the inputs and
  the outputs live in a shared memory block (an ``os.memfd_create`` file, a deleted
  temporary file elsewhere, mapped by both with libc ``mmap``) that the worker uses as
  its own signal vector; the parent copies its input slots in and the outputs out with
  one ``memmove`` each. The round trip is inlined into the master's generated loop.
* Synchronisation (:mod:`cosim.fmu.handshake`): a command word (sequence number and
  command code) and an acknowledgement, each in a cache line of its own, posted with
  release/acquire atomics by a small C helper; each side spins for up to ~50 us
  (adaptive: less when spinning keeps failing, e.g. on a busy machine), then sleeps on
  a Linux futex on the other side's word. A wake-up cannot be lost (the handshake
  module says why), so no side relies on polling to recover one.
* Hangs: the parent's wait is bounded by ``timeout`` seconds (checked between futex
  wait slices of at most 20 ms, so the hot path reads no clock); then it kills the
  worker. Crashes: noticed at the end of such a slice (``waitpid``, which gives the
  signal), or at once on the message pipe during a slow command.
  Which FMI function was running: the worker stores a phase code (set, doStep, get,
  or the name of any other FMI call) in the shared block before each call.
* Everything else (start, events that set variables, ``get``, finish with the
  worker's counters) are pickled messages over a second pair of pipes.
* The worker's log records (the FMU's messages) come back over its stderr and are
  logged by the parent under ``cosim.fmu``; any other stderr output of the FMU is
  logged as a warning and its last lines go into crash reports.
"""
from __future__ import annotations

import ctypes
import logging
import math
import mmap
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time as _time
import weakref
from collections import deque

from . import handshake as hs

log = logging.getLogger("cosim.fmu")

_NAME_LEN = 64  # bytes: name of the FMI function in progress (slow path)

CMD_STEP, CMD_SETGET, CMD_ADV, CMD_SLOW = 1, 2, 3, 9
ST_OK, ST_ERROR, ST_TERMINATE = 0, 1, 2
PH_IDLE, PH_SET, PH_DO, PH_GET, PH_NAMED = 0, 1, 2, 3, 4

_LOG_MARK = "\x1e"
_HDR = struct.Struct("<Q")


_FIRST_SLICE_MS, _MAX_SLICE_MS = 2, 20  # parent's futex wait slices (liveness, timeout)
_WORKER_SLICE_MS = 1000  # worker: checks that its parent still exists this often


def _spin_ns() -> int:
    """Spin before sleeping [ns], each side (``COSIM_ISOLATION_SPIN_US``, default 50)."""
    return int(float(os.environ.get("COSIM_ISOLATION_SPIN_US", "50")) * 1000)


def _fn_names(version: int):
    return {PH_SET: "fmi2SetReal" if version == 2 else "fmi3SetFloat64",
            PH_DO: "fmi2DoStep" if version == 2 else "fmi3DoStep",
            PH_GET: "fmi2GetReal" if version == 2 else "fmi3GetFloat64"}


def _fmi_function_name(fmu, method: str) -> str | None:
    """The C function an fmpy FMU method calls ("doStep" -> "fmi2DoStep"), or None
    when ``method`` is no FMI call of this FMU (helpers, functions it does not export)."""
    if method.startswith("_") or not callable(getattr(type(fmu), method, None)):
        return None
    v = 3 if type(fmu).__module__.endswith("fmi3") else 2
    if method == "instantiate" and v == 3:
        kind = "CoSimulation" if type(fmu).__name__.endswith("Slave") else "ModelExchange"
        name = "fmi3Instantiate" + kind
    else:
        name = f"fmi{v}{method[0].upper()}{method[1:]}"
        if v == 2:
            name = name.replace("FMUState", "FMUstate")  # fmi2GetFMUstate, ...
    try:
        return name if hasattr(fmu.dll, name) else None
    except (AttributeError, OSError):
        return None


def _signal_name(sig: int) -> str:
    try:
        name = signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"
    what = {"SIGSEGV": "segmentation fault", "SIGABRT": "abort", "SIGBUS": "bus error",
            "SIGFPE": "floating-point exception", "SIGILL": "illegal instruction",
            "SIGKILL": "killed"}.get(name)
    return f"{name} ({what})" if what else name


_LIBC = None


def _libc():
    global _LIBC
    if _LIBC is None:
        lib = ctypes.CDLL(None, use_errno=True)
        lib.mmap.restype = ctypes.c_void_p
        lib.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int,
                             ctypes.c_int, ctypes.c_long]
        lib.munmap.restype = ctypes.c_int
        lib.munmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t]
        _LIBC = lib
    return _LIBC


def _munmap(addr: int, size: int) -> None:
    _libc().munmap(addr, size)


def _map_shared(fd: int, size: int):
    """A ctypes byte array over a MAP_SHARED mapping of ``fd`` (libc mmap: unlike
    Python's mmap object it keeps no duplicate of the descriptor, so closing ``fd``
    releases it). Views made with ``from_buffer`` keep the array alive; the mapping is
    removed when the array and all views are gone."""
    lib = _libc()
    addr = lib.mmap(None, size, mmap.PROT_READ | mmap.PROT_WRITE, mmap.MAP_SHARED, fd, 0)
    if addr in (None, ctypes.c_void_p(-1).value):
        e = ctypes.get_errno()
        raise OSError(e, f"mmap of the shared block failed: {os.strerror(e)}")
    mem_type = type("SharedBlock", (ctypes.c_char * size,), {})
    base = mem_type.from_address(addr)
    weakref.finalize(base, _munmap, addr, size)
    return base


def _line(nbytes: int) -> int:
    return (nbytes + 63) // 64 * 64


class _Shared:
    """The shared memory block, in cache-line-aligned regions so that each side writes
    its own lines (a line written by one process and polled by the other costs one
    transfer per step, not one per store):

    * the handshake (:mod:`cosim.fmu.handshake`, two lines): the parent's command word
      (``seq`` << 4 | code) and the worker's acknowledgement and status;
    * written by the worker, read by the parent only after a crash: int64 ``phase``
      (FMI function in progress) and the function's name;
    * written by the parent: double ``t`` and the inputs;
    * written by the worker: the outputs.

    ``C`` and ``D`` are int64 and double views of the whole block; the ``i_*``/``d_*``
    attributes are the indices of the fields in them.
    """

    def __init__(self, ni: int, no: int, folder: str | None = None, fd: int | None = None):
        self.layout(ni, no)
        if fd is None:
            if hasattr(os, "memfd_create"):
                fd = os.memfd_create("cosim-fmu-worker", 0)
            else:  # pragma: no cover - non-Linux: a file in the block's own temporary folder
                fd, name = tempfile.mkstemp(dir=folder, prefix="shm_")
                os.unlink(name)
            os.ftruncate(fd, self.size)
        self.fd = fd
        base = _map_shared(fd, self.size)
        self.C = (ctypes.c_int64 * (self.size // 8)).from_buffer(base, 0)
        self.D = (ctypes.c_double * (self.size // 8)).from_buffer(base, 0)
        self.name_area = (ctypes.c_char * _NAME_LEN).from_buffer(base, 8 * self.i_phase + 8)
        self.base = base
        self.addr = ctypes.addressof(base)  # of the handshake words

    def layout(self, ni: int, no: int):
        # polled words get lines of their own (the handshake's two): the other side's
        # stores to neighbouring data would otherwise bounce the line during the spin
        self.i_seq = hs.PARENT + hs.WORD
        self.i_ack, self.i_status = hs.WORKER + hs.WORD, hs.WORKER + hs.STATUS
        self.i_phase = hs.CHANNEL_BYTES // 8
        self.d_time = _line(8 * self.i_phase + 8 + _NAME_LEN) // 8
        self.d_in = self.d_time + 1
        self.d_out = _line(8 * (self.d_in + ni)) // 8
        end = 8 * (self.d_out + no)
        self.size = (end + mmap.PAGESIZE - 1) // mmap.PAGESIZE * mmap.PAGESIZE

    def close_fd(self):
        """Our descriptor of the memory file (the mapping keeps its own)."""
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None

    def close(self):
        """Release our references; the memory is unmapped when the last view is gone
        (the generated loop of a System may still hold some)."""
        for attr in ("C", "name_area", "D", "base"):
            setattr(self, attr, None)
        self.close_fd()


def _send_msg(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    buf = memoryview(_HDR.pack(len(data)) + data)
    while buf:
        n = os.write(fd, buf)
        buf = buf[n:]


class WorkerDied(Exception):
    """Internal: the worker is gone (crashed, killed after a timeout, or exited)."""


class WorkerProxy:
    """Parent side of an isolated FMU block (created by ``FmuBlock.start``).

    ``timeout``: longest wall time [s] of one command (a step, a start, a set/get) before
    the worker counts as hanging and is killed (None: wait forever); ``spin_us``: the
    spin before sleeping on the futex, each side (default 50 us, environment variable
    ``COSIM_ISOLATION_SPIN_US``; 0 always sleeps: no busy waiting at all).
    """

    def __init__(self, block, unzipdir: str, timeout: float | None, spin_us: float | None = None):
        spin_ns = _spin_ns() if spin_us is None else int(spin_us * 1000)
        self.block = block
        self.name = block.name
        self.version = block.fmi_version
        self.timeout = None if timeout is None else float(timeout)
        # one double per signal slot: an array port takes as many as it has elements
        self.ni = sum(block.port_sizes[n] for n in block.inputs)
        self.no = sum(block.port_sizes[n] for n in block.outputs)
        self.fn_names = _fn_names(self.version)
        self.stderr_tail: deque[str] = deque(maxlen=20)
        self.dead: str | None = None  # description of how the worker ended
        self.timed_out = False
        self.returncode: int | None = None
        self.shm = _Shared(self.ni, self.no, folder=unzipdir)  # zero-filled
        self.channel = hs.Channel(self.shm.addr, self.shm.C, spin_ns, hs.PARENT)
        # pipes: messages both ways
        self._fds: list[int] = []
        mc_r, self.msg_c = self._pipe()
        self.msg_p, mp_w = self._pipe()
        child_fds = (mc_r, mp_w, self.shm.fd)
        env = dict(os.environ)
        pkg_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        args = [sys.executable, "-c", "from cosim.fmu.isolation_worker import main; main()",
                *[str(fd) for fd in child_fds], str(self.ni), str(self.no)]
        self.proc = subprocess.Popen(args, pass_fds=child_fds, stdin=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, env=env, close_fds=True)
        for fd in child_fds[:-1]:
            os.close(fd)
            self._fds.remove(fd)
        self.shm.close_fd()  # the worker has its copy, the mapping its own
        self._namespaces: list[dict] = []  # of the round-trip closures, cleared by finish
        self._reader = threading.Thread(target=self._relay_stderr, name=f"cosim-worker-{self.name}",
                                        daemon=True)
        self._reader.start()
        self._poll_msg = select.poll()
        self._poll_msg.register(self.msg_p, select.POLLIN)
        self._finished = False

    def _pipe(self):
        r, w = os.pipe()
        self._fds += [r, w]
        return r, w

    # ---- stderr relay --------------------------------------------------------------------
    def _relay_stderr(self):
        stream = self.proc.stderr
        try:
            for raw in iter(stream.readline, b""):
                line = raw.decode("utf-8", "replace").rstrip("\n")
                if line.startswith(_LOG_MARK):
                    try:
                        level_s, msg = line[1:].split("\x1f", 1)
                        log.log(int(level_s), "%s", msg.replace("\x1d", "\n"))
                    except ValueError:
                        log.warning("%s: worker: %s", self.name, line[1:])
                    continue
                if line:
                    self.stderr_tail.append(line)
                    log.warning("%s: FMU worker stderr: %s", self.name, line)
        except (OSError, ValueError):
            pass

    # ---- waiting ------------------------------------------------------------------------
    def _deadline(self):
        return math.inf if self.timeout is None else _time.monotonic() + self.timeout

    def _check_alive(self, deadline, function):
        """Called while blocked: raise WorkerDied on a timeout or a dead worker."""
        if self.proc.poll() is not None:
            self._died(function)
        if _time.monotonic() > deadline:
            self.timed_out = True
            self._kill()
            self.dead = f"timeout: no return within {self.timeout:g} s (worker killed)"
            raise WorkerDied(self.dead)

    def _kill(self):
        try:
            self.proc.kill()
        except OSError:
            pass
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover
            pass
        self.returncode = self.proc.returncode

    def _died(self, function):
        try:
            rc = self.proc.wait(5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - pipes closed but still alive
            self._kill()
            rc = self.proc.returncode
        self.returncode = rc
        if rc is not None and rc < 0:
            self.dead = f"crashed ({_signal_name(-rc).split(' ')[0]})"
            self._how = f"died from {_signal_name(-rc)}"
        else:
            self.dead = f"exited (code {rc})"
            self._how = f"exited with code {rc}"
        raise WorkerDied(self.dead)

    def _wait_ack(self, function_hint: str | None = None):
        """Wait for the acknowledgement of the posted command after the first futex wait
        slice of the round trip expired: in slices growing to 20 ms, between which the
        worker's life and the timeout are checked."""
        deadline = self._deadline()
        slice_ms = _FIRST_SLICE_MS
        while True:
            self._check_alive(deadline, function_hint)
            slice_ms = min(slice_ms * 2, _MAX_SLICE_MS)
            if self.channel.wait_ack(slice_ms) != hs.TIMED_OUT:
                return

    def _recv(self, function_hint=None):
        """One message from the worker (slow path), bounded by the timeout."""
        deadline = self._deadline()
        p = self._poll_msg
        buf = b""
        need = _HDR.size
        header = True
        while True:
            events = p.poll(100)
            if not events:
                self._check_alive(deadline, function_hint)
                continue
            chunk = os.read(self.msg_p, need - len(buf))
            if not chunk:
                self._died(function_hint)
            buf += chunk
            if len(buf) < need:
                continue
            if header:
                need = _HDR.unpack(buf)[0]
                buf = b""
                header = False
                continue
            return pickle.loads(buf)

    # ---- error reporting ------------------------------------------------------------------
    def _function_in_progress(self) -> str:
        shm = self.shm
        if shm.C[shm.i_ack] == shm.C[shm.i_seq]:
            return "no FMI call (between commands)"
        ph = shm.C[shm.i_phase]
        if ph in self.fn_names:
            return self.fn_names[ph]
        if ph == PH_NAMED:
            return bytes(self.shm.name_area).split(b"\0", 1)[0].decode("ascii", "replace") or "an FMI call"
        return getattr(self, "_current_cmd", None) or "the worker"

    def death_error(self, t: float):
        from ..errors import FmuError

        fn = self._function_in_progress()
        if self.proc.poll() is not None:
            self._reader.join(1.0)  # the FMU's last stderr lines, for the report
        if self.timed_out:
            text = (f"block {self.name!r}: {fn} did not return within {self.timeout:g} s at "
                    f"t = {t:.9g} s (the FMU hangs; its worker process was killed, the master "
                    f"continues)")
            status = "timeout"
        else:
            how = getattr(self, "_how", "ended")
            text = (f"block {self.name!r}: the FMU's worker process {how} during {fn} at "
                    f"t = {t:.9g} s (isolated FMU; the master continues)")
            status = self.dead or "crashed"
        tail = list(self.stderr_tail)[-5:]
        msg = self.block.fmu_message
        if tail:
            text += "; FMU stderr: " + " | ".join(tail)
        if msg:
            text += f"; last FMU message: {msg}"
        return FmuError(text, block=self.name, function=fn, status=status, time=t,
                        fmu_message=msg or (tail[-1] if tail else None))

    def _remote_error(self, payload):
        from ..errors import FmuError, FmuTerminate

        kind = payload.get("kind")
        self._apply_stats(payload.get("stats"))
        if kind == "FmuError":
            return FmuError(payload["message"], block=payload["block"], function=payload["function"],
                            status=payload["status"], time=payload["time"],
                            fmu_message=payload["fmu_message"])
        if kind == "FmuTerminate":
            return FmuTerminate(payload["block"], payload["time"])
        exc_type = {"KeyError": KeyError, "ValueError": ValueError, "TypeError": TypeError,
                    "RuntimeError": RuntimeError, "FileNotFoundError": FileNotFoundError}.get(
            payload.get("type"), RuntimeError)
        e = exc_type(f"{payload['message']} (in the worker of block {self.name!r})")
        e.worker_traceback = payload.get("traceback")
        return e

    def _apply_stats(self, stats):
        if not stats:
            return
        b = self.block
        for k, v in stats.items():
            setattr(b, k, v)

    # ---- commands ---------------------------------------------------------------------------
    def call(self, op: str, *args, time: float | None = None):
        """A slow-path command: returns the worker's result or raises its error."""
        if self.dead is not None:
            raise self.death_error(self.block.time if time is None else time)
        shm = self.shm
        t = self.block.time if time is None else time
        if t is not None and not (isinstance(t, float) and math.isnan(t)):
            shm.D[shm.d_time] = t
        self._current_cmd = op
        shm.C[shm.i_phase] = PH_IDLE
        try:
            self.channel.post(CMD_SLOW)  # the next command word, code in the low 4 bits
            _send_msg(self.msg_c, (op, args))
            reply = self._recv(op)
        except BrokenPipeError:
            try:
                self._died(op)
            except WorkerDied:
                pass
            raise self.death_error(t) from None
        except WorkerDied:
            raise self.death_error(t) from None
        ok, value = reply
        if ok:
            return value
        raise self._remote_error(value)

    def init(self, spec: dict):
        return self.call("init", spec)

    def fast_lines(self, V, in_off: int, out_off: int, prefix: str):
        """Code for the master's generated loop: (namespace, step lines, set+get lines,
        advance lines). Inlined rather than called: the names become fast locals of the
        loop function."""
        shm = self.shm
        ni, no = self.ni, self.no
        p = prefix
        base_v = ctypes.addressof(V)
        base_d = ctypes.addressof(shm.D)
        wait = self._wait_ack

        def wait_or_fail(r):
            # the first wait slice expired (r == TIMED_OUT), or the worker reported an error
            if r == hs.TIMED_OUT:
                try:
                    wait(None)
                except WorkerDied:
                    self.shm.C[self.shm.i_status] = -1
            if self.shm.C[self.shm.i_status]:
                self._fast_fail()

        ns = {p + "C": shm.C, p + "D": shm.D, p + "mm": ctypes.memmove,
              p + "call": self.channel.c_call, p + "hs": self.channel.ptr, p + "wait": wait_or_fail,
              p + "vi": base_v + 8 * in_off, p + "di": base_d + 8 * shm.d_in, p + "ni": 8 * ni,
              p + "do": base_d + 8 * shm.d_out, p + "vo": base_v + 8 * out_off, p + "no": 8 * no}
        self._namespaces.append(ns)

        def rt(code, copy_in, copy_out):
            # post the command and wait for its ack in C (spin, then futex); a wait that
            # outlasts the first slice goes on in _wait_ack (timeout, worker alive?)
            lines = [f"{p}mm({p}di, {p}vi, {p}ni)"] if copy_in else []
            lines += [f"{p}D[{shm.d_time}] = V[0]",
                      f"{p}r = {p}call({p}hs, {code}, {_FIRST_SLICE_MS})",  # post, wait
                      f"if {p}r != 1:",  # hs.OK_STATUS
                      f"    {p}wait({p}r)"]
            if copy_out:
                lines.append(f"{p}mm({p}vo, {p}do, {p}no)")
            return lines

        return (ns, rt(CMD_STEP, ni > 0, no > 0), rt(CMD_SETGET, ni > 0, no > 0),
                rt(CMD_ADV, False, False))

    def _fast_fail(self):
        """After a fast command: the worker reported an error (message follows) or died."""
        shm = self.shm
        st = shm.C[shm.i_status]
        t = shm.D[shm.d_time]
        if st == -1:  # set by _wait_ack's caller when the worker died
            raise self.death_error(t)
        shm.C[shm.i_status] = ST_OK
        try:
            ok, payload = self._recv("step")
        except WorkerDied:
            raise self.death_error(t) from None
        raise self._remote_error(payload)

    # ---- end ------------------------------------------------------------------------------
    def finish(self, t: float | None = None):
        """Finish the FMU in the worker (collecting its counters), end the worker, release
        pipes and shared memory. Never raises."""
        if self._finished:
            return
        self._finished = True
        shm = self.shm
        # diagnostics: commands the parent did not see answered within its spin
        self.block.n_worker_waits = shm.C[hs.PARENT + hs.N_SLEEPS]
        busy = shm.C[shm.i_ack] != shm.C[shm.i_seq]  # a command was interrupted (Ctrl-C)
        try:
            if busy and self.dead is None and self.proc.poll() is None:
                self._kill()  # it may hang in the FMU: do not wait for it
            elif self.dead is None and self.proc.poll() is None:
                try:
                    self._apply_stats(self.call("finish", time=t))
                except Exception as e:  # noqa: BLE001 - keep cleaning up
                    log.warning("%s: finish in the worker failed: %s", self.name, e)
                try:
                    self.proc.wait(5.0)
                except subprocess.TimeoutExpired:
                    self._kill()
            elif self.proc.poll() is None:
                self._kill()
            else:
                self.proc.wait()
        finally:
            for fd in self._fds:
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._fds = []
            self._reader.join(2.0)
            try:
                self.proc.stderr.close()
            except Exception:  # noqa: BLE001
                pass
            for ns in self._namespaces:  # drop the closures' views of the shared block
                ns.clear()
            self.channel.close()
            self.shm.close()
