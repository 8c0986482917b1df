"""The worker's side of an isolated FMU (:mod:`cosim.fmu.isolation` has the protocol):
started by the proxy as ``python -c "from cosim.fmu.isolation_worker import main; main()"``,
it loads the FMU with the in-process :class:`~cosim.fmu.block.FmuBlock` and serves the
parent's commands over the shared block and the message pipes."""
from __future__ import annotations

import ctypes
import logging
import os
import pickle
import signal
import sys
from typing import Any

from . import handshake as hs
from .block import FmuBlock
from .isolation import (_HDR, _LOG_MARK, _NAME_LEN, _WORKER_SLICE_MS, CMD_ADV, CMD_SETGET, CMD_SLOW,
                        CMD_STEP, PH_DO, PH_GET, PH_IDLE, PH_NAMED, PH_SET, ST_ERROR, ST_OK, _fmi_function_name,
                        _send_msg, _Shared, _spin_ns)

__all__ = ["main"]


class _LogToParent(logging.Handler):
    def emit(self, record):
        try:
            msg = record.getMessage().replace("\n", "\x1d")
            sys.stderr.write(f"{_LOG_MARK}{record.levelno}\x1f{msg}\n")
            sys.stderr.flush()
        except Exception:  # noqa: BLE001
            pass


def _prepare_process():
    try:
        import resource
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core files from a crashing FMU
    except (ImportError, ValueError, OSError):  # pragma: no cover
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's business
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover
            pass


class _Worker:
    def __init__(self, msg_c, msg_p, shm_fd, ni, no):
        self.msg_c, self.msg_p = msg_c, msg_p
        self.shm = shm = _Shared(ni, no, fd=shm_fd)
        self.spin_ns = _spin_ns()
        self.channel = hs.Channel(shm.addr, shm.C, self.spin_ns, hs.WORKER)
        shm.C[hs.WORKER + hs.SPIN_NS] = 0  # no spinning until the FMU is loaded
        self.C, self.D, self.name_area = shm.C, shm.D, shm.name_area
        self.block = None
        self.fast = {}
        self.parent = os.getppid()

    # messages from the parent
    def recv(self):
        def read_exact(n):
            buf = b""
            while len(buf) < n:
                chunk = os.read(self.msg_c, n - len(buf))
                if not chunk:
                    raise SystemExit(0)  # the parent is gone
                buf += chunk
            return buf
        n = _HDR.unpack(read_exact(_HDR.size))[0]
        return pickle.loads(read_exact(n))

    def mark(self, name: str):
        b = name.encode("ascii", "replace")[: _NAME_LEN - 1]
        self.name_area.raw = b + b"\0" * (_NAME_LEN - len(b))
        self.C[self.shm.i_phase] = PH_NAMED

    def track(self, fmu_or_raw):
        """Wrap the FMI functions of an fmpy FMU object (or a dict of raw functions) to
        mark the one in progress. Only fmpy's public API: its methods (``doStep``,
        ``getReal``, ...) and ``dll``; each is named by the C function it calls."""
        mark, C, PH = self.mark, self.C, self.shm.i_phase

        def marked(fn, name):
            def wrapped(*a, **kw):
                mark(name)
                r = fn(*a, **kw)
                C[PH] = PH_IDLE
                return r
            return wrapped

        if isinstance(fmu_or_raw, dict):
            for name, fn in list(fmu_or_raw.items()):
                fmu_or_raw[name] = marked(fn, name)
            return
        fmu = fmu_or_raw
        for method in dir(type(fmu)):
            name = _fmi_function_name(fmu, method)
            if name is not None:
                setattr(fmu, method, marked(getattr(fmu, method), name))

    def stats(self):
        b = self.block
        if b is None:
            return {}
        return {"n_state_events": b.n_state_events, "n_time_events": b.n_time_events,
                "n_step_events": b.n_step_events, "event_times": list(b.event_times),
                "n_rhs": b.n_rhs, "n_steps": b.n_steps, "n_rejected": b.n_rejected,
                "stiff_at": b.stiff_at, "_n_jac": b.n_jac, "jacobian": b.jacobian,
                "last_message": b.last_message,
                "last_error_message": b.last_error_message, "messages": b.messages,
                "n_worker_sleeps": self.C[hs.WORKER + hs.N_SLEEPS],
                "n_worker_blocked": self.C[hs.WORKER + hs.N_BLOCKED]}

    def error_payload(self, e):
        from ..errors import FmuError, FmuTerminate
        import traceback

        if isinstance(e, FmuError):
            return {"kind": "FmuError", "message": str(e), "block": e.block, "function": e.function,
                    "status": e.status, "time": e.time, "fmu_message": e.fmu_message,
                    "stats": self.stats()}
        if isinstance(e, FmuTerminate):
            return {"kind": "FmuTerminate", "block": e.block, "time": e.time, "stats": self.stats()}
        return {"kind": "exception", "type": type(e).__name__, "message": str(e),
                "traceback": traceback.format_exc(), "stats": self.stats()}

    # slow commands
    def op_init(self, spec):

        lvl = spec.pop("log_level")
        logging.getLogger("cosim.fmu").setLevel(lvl)
        unzipdir = spec.pop("unzipdir")
        path = spec.pop("path")
        name = spec.pop("name")
        spec["isolate"] = False
        blk = FmuBlock(name, path, **spec)
        blk._external_unzipdir = unzipdir  # noqa: SLF001 - the worker owns this block
        blk._track = self.track  # noqa: SLF001
        self.block = blk
        return True

    def op_enter_initialization(self, t0, start_values):
        b = self.block
        for n, v in start_values.items():
            b.start_values[n] = v
        b.enter_initialization(t0)
        return True

    def op_initialization_outputs(self, u):
        return tuple(self.block.initialization_outputs(u))

    def op_start(self, t0, u, start_values, dt):
        b = self.block
        for n, v in start_values.items():
            b.start_values[n] = v
        y = b.start(t0, u)
        self.build_fast()
        if dt is not None:
            b.set_period(dt)
        return tuple(y)

    def build_fast(self):
        b = self.block
        shm = self.shm
        # the block's signal vector starts at the time slot (FmuBlock reads t from V[0])
        k0 = shm.d_time
        V = (ctypes.c_double * (shm.size // 8 - k0)).from_buffer(shm.base, 8 * k0)
        tcell = ctypes.c_double.from_buffer(V, 0)
        self._views = (V, tcell)
        ops = b.fast_ops(V, shm.d_in - k0, shm.d_out - k0, tcell, "w_")
        ns, set_l, adv_l, get_l = ops.namespace, ops.set_lines, ops.advance_lines, ops.get_lines
        ns.update(C=self.C, V=V)
        ph = shm.i_phase
        # the phase is stored before each call; no reset after the last one: the parent
        # tells "between commands" from ack == seq
        P = {"set": f"    C[{ph}] = {PH_SET}", "do": f"    C[{ph}] = {PH_DO}",
             "get": f"    C[{ph}] = {PH_GET}"}

        def fn(name, parts):
            body = [ln for _, lines in parts for ln in lines]
            src = [f"def {name}():"] + (["    t = V[0]"] if any("(t)" in ln for ln in body) else [])
            for kind, lines in parts:
                if lines:
                    src.append(P[kind])
                    src += ["    " + x for x in lines]
            if len(src) == 1 or src[-1] == "    t = V[0]":
                src.append("    pass")
            g: dict[str, Any] = {}
            exec(compile("\n".join(src) + "\n", f"<cosim-worker-{name}>", "exec"), ns, g)
            return g[name]

        self.fast = {CMD_STEP: fn("step", [("set", set_l), ("do", adv_l), ("get", get_l)]),
                     CMD_SETGET: fn("setget", [("set", set_l), ("get", get_l)]),
                     CMD_ADV: fn("adv", [("do", adv_l)])}

    def op_set_period(self, dt):
        self.block.set_period(dt)

    def op_set(self, name, value):
        self.block.set(name, value)

    def op_get(self, name):
        return self.block.get(name)

    def op_outputs_now(self):
        return self.block.outputs_now()

    def op_step(self, t, dt, u):
        return tuple(self.block.step(t, dt, u))

    def op_finish(self):
        b = self.block
        if b is not None:
            b.finish()
        return self.stats()

    # main loop
    def run(self):
        C, shm, ch = self.C, self.shm, self.channel
        PH = shm.i_phase
        last = 0  # the parent zeroed the block before starting this process
        nxt, ack, ack_next = ch.c_next, ch.c_ack, ch.c_ack_next
        ptr = ch.ptr
        fast = self.fast
        step = None
        s = nxt(ptr, _WORKER_SLICE_MS)
        while True:
            # spin, then sleep on the futex; the slices only check that the parent lives
            # (on Linux PR_SET_PDEATHSIG ends us anyway)
            if s == last:
                if os.getppid() != self.parent:
                    return
                s = nxt(ptr, _WORKER_SLICE_MS)
                continue
            last = s
            code = s & 15
            if code == CMD_SLOW:
                op, args = self.recv()
                try:
                    value = getattr(self, "op_" + op)(*args)
                    reply = (True, value)
                except BaseException as e:  # noqa: BLE001 - report everything to the parent
                    reply = (False, self.error_payload(e))
                C[PH] = PH_IDLE
                ack(ptr, ST_OK)  # before the reply: once the parent has it, ack == seq holds
                _send_msg(self.msg_p, reply)
                fast = self.fast
                step = fast.get(CMD_STEP)
                if op == "init" and reply[0]:
                    C[hs.WORKER + hs.SPIN_NS] = self.spin_ns
                if op == "finish":
                    return
                s = nxt(ptr, _WORKER_SLICE_MS)
                continue
            try:
                if code == CMD_STEP:
                    step()
                else:
                    fast[code]()
            except BaseException as e:  # noqa: BLE001
                ack(ptr, ST_ERROR)
                _send_msg(self.msg_p, (False, self.error_payload(e)))
                s = nxt(ptr, _WORKER_SLICE_MS)
                continue
            s = ack_next(ptr, ST_OK, _WORKER_SLICE_MS)  # ack this one, wait for the next


def main() -> None:
    """The worker process: serve the parent until it says finish (or dies)."""
    _prepare_process()
    args = [int(x) for x in sys.argv[1:]]
    msg_c, msg_p, shm_fd, ni, no = args
    handler = _LogToParent()
    lg = logging.getLogger("cosim.fmu")
    lg.addHandler(handler)
    lg.propagate = False
    w = _Worker(msg_c, msg_p, shm_fd, ni, no)
    try:
        w.run()
    finally:
        try:
            if w.block is not None:
                w.block.finish()
        except Exception:  # noqa: BLE001
            pass
    os._exit(0)
