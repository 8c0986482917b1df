"""``cosim conformance DIR``: do the FMUs a tool exports run here, and do they give the
results other importers give?

Every ``*.fmu`` below DIR is run with each interface it has (Co-Simulation, and Model
Exchange where present) over its ``<DefaultExperiment>`` (start, stop, step; without a
step: 500 output intervals) in

* this project's master (:class:`cosim.fmu.FmuBlock` in a :class:`cosim.master.System`),
* fmpy (``simulate_fmu``; ME with CVode at ``rtol`` 1e-9), the reference,
* this project's C host ``cosim-host`` (:mod:`cosim.fmu.host`, ``models/host``; ME with
  its Dormand-Prince 5(4) at ``rtol`` 1e-9), by default when it is built (``cosim build``),
* optionally the Reference FMUs' C importer ``fmusim`` (``--fmusim PATH``; ME with its
  CVode at the same tolerance),

and the outputs are compared at the common output times. The *max relative difference*
is, over all outputs, ``max_t |ours - ref| / max_t max(|ours|, |ref|)`` (0 when both are
identically zero). For ME, where the difference is more than the master's tolerance
explains (above ``min(limit_me, 10 me_rtol)``), fmpy's result may be the less accurate
one: a reference known to be tighter is tried, and if it is closer it is used and named
in the ``reference`` column: the closed form for ``Dahlquist`` (x = exp(-k t)), else
fmpy's CVode at rtol 1e-12.

Each run is a job in a separate worker process with a budget of ``budget`` seconds of
CPU time (and 20 times that plus 10 s of wall time): an FMU that hangs, crashes its process or is
too stiff to finish in time gives a row saying so and the next FMU runs. The master is run with its defaults except
``rtol`` (ME) = ``me_rtol``.

Columns: ``fmu`` (path below DIR), ``tool`` (generationTool), ``fmi``, ``interface``,
``ran`` ("yes", "stopped at T s" for a termination requested by the FMU, "refused: ...",
"error: ...", "timeout"), ``fmpy`` (the same for fmpy), ``max_rel_diff``, ``reference``,
``events`` (ME: events the master handled), ``fmusim_max_rel_diff``, ``wall_s`` (the
master's run), ``fmpy_wall_s``, ``host`` (the C host's run, like ``ran``),
``host_max_rel_diff`` (the master against the C host), ``host_wall_s``, ``notes`` (e.g.
"compiled from its sources"). Every status that is not "yes" says why, in full in the CSV
and the Markdown table; the text table (120 columns, :data:`TEXT_COLUMNS`) gives its first
word and a number, the reasons are listed below it.

An FMU without a binary for this platform but with C sources is compiled first (fmpy's
``build_platform_binary``, cached by content as ``cosim run-ssp`` does:
:mod:`cosim.exchange.ssp.binaries`); one that does not compile is a row saying why. What
an FMU or fmpy's solver prints (CVode's messages, written from C to the process's
stderr) is captured in the worker per run and reported with the FMU's name (the
``messages`` callback; a failing run's status ends with its last lines).
"""
from __future__ import annotations

import csv
import math
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from cosim.cli.common import UsageError, number, output_file

__all__ = ["ConformanceRow", "run_conformance", "write_csv", "format_table", "experiment_of",
           "main"]

COLUMNS = ("fmu", "tool", "fmi", "interface", "ran", "fmpy", "max_rel_diff", "reference",
           "events", "fmusim_max_rel_diff", "wall_s", "fmpy_wall_s", "host", "host_max_rel_diff",
           "host_wall_s", "notes")
#: the text table (fits 120 columns; the full reasons are numbered notes below it):
#: (header, row attribute, width)
TEXT_COLUMNS = (("fmu", "fmu", 48), ("tool", "tool", 22), ("fmi", "fmi", 3), ("if", "interface", 2),
                ("ran", "ran", 12), ("fmpy", "fmpy", 12), ("host", "host", 12),
                ("diff", "max_rel_diff", 7), ("host_diff", "host_max_rel_diff", 9),
                ("events", "events", 7), ("wall_s", "wall_s", 6))


@dataclass
class ConformanceRow:
    fmu: str
    tool: str
    fmi: str
    interface: str
    ran: str = ""
    fmpy: str = ""
    max_rel_diff: float | None = None
    reference: str = ""
    events: str = ""
    fmusim_max_rel_diff: float | None = None
    wall_s: float | None = None
    fmpy_wall_s: float | None = None
    host: str = ""
    host_max_rel_diff: float | None = None
    host_wall_s: float | None = None
    notes: str = ""
    #: not in the table: what the FMU (or fmpy's solver) printed, per run ("master", "fmpy",
    #: "host"), captured in the worker process: event times [s] (ME), the last time reached [s], per-output diffs
    event_times: list[float] = field(default_factory=list)
    t_end: float | None = None
    diffs: dict[str, float] = field(default_factory=dict)
    messages: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {c: getattr(self, c) for c in COLUMNS}


# ---- experiment ---------------------------------------------------------------------------------
def experiment_of(md) -> tuple[float, float, float]:
    """(start, stop, output interval) [s] from the DefaultExperiment (stop 1 s and 500
    intervals where missing)."""
    de = md.defaultExperiment

    def num(x, default):
        try:
            return float(x) if x not in (None, "") else default
        except ValueError:
            return default
    t0 = num(de.startTime if de else None, 0.0)
    t1 = num(de.stopTime if de else None, t0 + 1.0)
    h = num(de.stepSize if de else None, (t1 - t0) / 500)
    if not (h > 0) or t1 <= t0:
        h = (t1 - t0) / 500 if t1 > t0 else 1e-3
    return t0, t1, h


# ---- jobs (run in the worker process) ----------------------------------------------------------------
def _job_master(path: str, interface: str, t0: float, t1: float, h: float, me_rtol: float):
    from cosim.fmu import archive
    from cosim.fmu import FmuBlock
    from cosim.master import System

    try:
        archive.check_fmu(path, interface=interface)
    except Exception as e:  # noqa: BLE001 - a refusal is a result (the path is the row's)
        return {"status": f"refused: {str(e).replace(str(path) + ': ', '').replace(str(path), 'the FMU')}"}
    kw = {"rtol": me_rtol} if interface == "me" else {}
    try:
        blk = FmuBlock("fmu", path, interface=interface, **kw)
    except Exception as e:  # noqa: BLE001
        return {"status": f"refused: {type(e).__name__}: {e}"}
    s = System(h, start_time=t0)
    s.add(blk)
    n = int(math.floor((t1 - t0) / h + 1e-9))
    t_end = t1 if abs((t1 - t0) / h - round((t1 - t0) / h)) <= 1e-9 * max(1.0, t1 / h) else t0 + n * h
    w = time.perf_counter()
    try:
        r = s.run(t_end)
        status = "yes" if r.stop is None else f"stopped at {r.stop.time:.9g} s"
    except Exception as e:  # noqa: BLE001
        r = getattr(e, "result", None)
        status = f"error: {type(e).__name__}: {e}"
    wall = time.perf_counter() - w
    out = {"status": status, "wall": wall, "event_times": list(blk.event_times),
           "n_state": blk.n_state_events, "n_time": blk.n_time_events, "n_step": blk.n_step_events}
    if r is not None and len(r):
        sig = r.signals
        out["time"] = np.asarray(sig["time"], dtype=float)
        out["values"] = {n[len("fmu."):]: np.asarray(sig[n], dtype=float)
                         for n in sig.dtype.names if n.startswith("fmu.") and n[4:].split("[")[0] in blk.outputs}
        out["t_end"] = float(r.t_end)
    return out


def _job_fmpy(path: str, interface: str, t0: float, t1: float, h: float, rtol: float | None):
    import fmpy

    w = time.perf_counter()
    try:
        res = fmpy.simulate_fmu(path, validate=False, start_time=t0, stop_time=t1, output_interval=h,
                                fmi_type="CoSimulation" if interface == "cs" else "ModelExchange",
                                relative_tolerance=rtol if interface == "me" else None,
                                record_events=False, logger=lambda *a: None)
    except Exception as e:  # noqa: BLE001
        return {"status": f"error: {type(e).__name__}: {e}", "wall": time.perf_counter() - w}
    wall = time.perf_counter() - w
    values = {}
    for name in res.dtype.names[1:]:
        col = np.asarray(res[name], dtype=float)
        if col.ndim == 1:
            values[name] = col
        else:  # an FMI 3 array: one column per element, named like the master's slots
            for ix in np.ndindex(*col.shape[1:]):
                values[f"{name}[{','.join(map(str, ix))}]"] = col[(slice(None),) + ix]
    return {"status": "yes", "wall": wall, "time": np.asarray(res["time"], dtype=float),
            "values": values}


def _die_with_parent():
    """In the fmusim child, before exec: SIGKILL when the job's worker process ends (the
    worker is killed when a job runs over its budget; fmusim must not run on orphaned)."""
    if sys.platform.startswith("linux"):
        import ctypes
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _job_fmusim(exe: str, path: str, interface: str, t0: float, t1: float, h: float, rtol: float):
    with tempfile.TemporaryDirectory(prefix="cosim_fmusim_") as d:
        out = os.path.join(d, "out.csv")
        cmd = [exe, "--interface-type", interface, "--start-time", repr(t0), "--stop-time", repr(t1),
               "--output-interval", repr(h), "--output-file", out]
        if interface == "me":
            cmd += ["--solver", "cvode", "--tolerance", repr(rtol)]
        w = time.perf_counter()
        p = subprocess.run(cmd + [path], capture_output=True, text=True, preexec_fn=_die_with_parent)
        wall = time.perf_counter() - w
        if p.returncode != 0 or not os.path.exists(out):
            return {"status": f"error: exit {p.returncode}: {(p.stderr or p.stdout).strip()[-300:]}",
                    "wall": wall}
        from cosim.fmu import archive
        from cosim.fmu.variables import FmuVariable

        md = archive.read_model_description(path)
        shapes = {v.name: FmuVariable(v).shape for v in md.modelVariables}
        return dict(read_fmusim_csv(out, shapes), status="yes", wall=wall)


def _job_host(exe: str, path: str, interface: str, t0: float, t1: float, h: float, rtol: float,
              budget: float):
    """The FMU in the C host (its own process, CPU-limited to ``budget`` like the others)."""
    from cosim.fmu import host

    def limits():
        _die_with_parent()
        try:
            import resource
            hard = resource.getrlimit(resource.RLIMIT_CPU)[1]  # cannot be raised again
            soft = math.ceil(budget) if hard == resource.RLIM_INFINITY else min(math.ceil(budget), hard)
            resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))
        except (ImportError, ValueError, OSError):
            pass  # the worker's wall-time limit still holds

    with tempfile.TemporaryDirectory(prefix="cosim_host_") as d:
        out = os.path.join(d, "out.csv")
        try:
            folder = host.extract(path, os.path.join(d, "fmu"))
        except Exception as e:  # noqa: BLE001 - a refusal is a result
            return {"status": f"refused: {e}"}
        cmd = host.host_command(exe, folder, interface=interface, start_time=t0, stop_time=t1, step=h,
                                tolerance=rtol if interface == "me" else None, output_file=out)
        w = time.perf_counter()
        p = subprocess.run(cmd, check=False, capture_output=True, text=True, preexec_fn=limits)
        wall = time.perf_counter() - w
        if p.returncode == -getattr(signal, "SIGXCPU", 24):
            return {"status": f"timeout (more than {budget:g} s of CPU time)", "wall": wall}
        if p.returncode != 0 or not os.path.exists(out):
            return {"status": f"error: exit {p.returncode}: {p.stderr.strip()[-300:]}", "wall": wall}
        res = host.read_output(out)
        status = "yes"
        marker = "the FMU ended the simulation at t = "
        if marker in p.stderr:
            status = f"stopped at {float(p.stderr.split(marker)[-1].split()[0]):.9g} s"
        values = {n: np.asarray(res[n], dtype=float) for n in res.dtype.names[1:] if res[n].dtype != object}
        return {"status": status, "wall": wall, "time": np.asarray(res["time"], dtype=float), "values": values}


def read_fmusim_csv(path, shapes: dict[str, tuple] | None = None) -> dict:
    """fmusim's CSV: a header of quoted names, first column time; an FMI 3 array is one
    cell of space-separated values (row-major; ``shapes`` names its dimensions), a
    String a quoted cell (left out)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {"time": np.empty(0), "values": {}}
    header, body = rows[0], rows[1:]
    time_ = np.array([float(r[0]) for r in body])
    values = {}
    for j, name in enumerate(header[1:], start=1):
        try:
            cols = np.array([[float(x) for x in r[j].split()] for r in body])
        except (ValueError, IndexError):
            continue  # a String (or a ragged column): not compared
        if cols.ndim != 2 or not cols.size:
            continue
        if cols.shape[1] == 1:
            values[name] = cols[:, 0]
            continue
        shape = (shapes or {}).get(name) or (cols.shape[1],)
        for k in range(cols.shape[1]):
            ix = np.unravel_index(k, shape)
            values[f"{name}[{','.join(map(str, ix))}]"] = cols[:, k]
    return {"time": time_, "values": values}


def _worker_loop(conn):
    # FMU messages are not what the table reports
    import logging
    logging.getLogger("cosim.fmu").setLevel(logging.CRITICAL)
    jobs = {"master": _job_master, "fmpy": _job_fmpy, "fmusim": _job_fmusim, "host": _job_host}
    try:
        import resource
    except ImportError:  # not POSIX: the parent's wall-time limit alone
        resource = None
    while True:
        try:
            kind, args, budget = conn.recv()
        except EOFError:
            return
        if resource is not None:
            # a CPU-time budget is independent of how loaded the machine is; the kernel
            # ends the process (SIGXCPU) when the job uses it up
            # (the soft limit only: an unprivileged process cannot raise a hard limit again)
            used = resource.getrusage(resource.RUSAGE_SELF)
            limit = int(math.ceil(used.ru_utime + used.ru_stime + budget))
            hard = resource.getrlimit(resource.RLIMIT_CPU)[1]
            if hard != resource.RLIM_INFINITY:
                limit = min(limit, hard)
            try:
                resource.setrlimit(resource.RLIMIT_CPU, (limit, hard))
            except (ValueError, OSError):
                pass  # the parent's wall-time limit still holds
        try:
            conn.send(_captured(jobs[kind], args))
        except BaseException as e:  # noqa: BLE001 - report anything
            conn.send({"status": f"error: {type(e).__name__}: {e}"})


def _captured(job, args) -> dict:
    """Run ``job(*args)`` with the process's stdout and stderr (file descriptors 1 and 2:
    what an FMU or fmpy's CVode prints from C) in a temporary file; the text is the
    result's "messages", so that it reaches the user with the FMU's name."""
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = [os.dup(1), os.dup(2)]
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            res = job(*args)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, old in zip((1, 2), saved):
                os.dup2(old, fd)
                os.close(old)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace").strip()
    if text:
        res["messages"] = text
    return res


class _Worker:
    """One worker process for jobs with a wall-time budget; replaced after a timeout or
    a crash."""

    def __init__(self):
        self.proc = None
        self.conn = None

    def _spawn(self):
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_loop, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent

    def run(self, kind: str, args: tuple, budget: float) -> dict:
        """Run a job with ``budget`` seconds of CPU time (and 20 times that plus 10 s of
        wall time, for a job that sleeps or waits, or a machine that is very busy)."""
        if self.proc is None or not self.proc.is_alive():
            self._spawn()
        self.conn.send((kind, args, budget))
        wall = 20 * budget + 10
        if self.conn.poll(wall):
            try:
                return self.conn.recv()
            except EOFError:
                pass
            self.proc.join(5)
            code = self.proc.exitcode
            self.close()
            if code is not None and code < 0 and -code == getattr(signal, "SIGXCPU", -1):
                return {"status": f"timeout (more than {budget:g} s of CPU time)"}
            return {"status": f"error: the process running the FMU died (exit code {code})"}
        self.close()
        return {"status": f"timeout (more than {wall:g} s)"}

    def close(self):
        if self.proc is not None:
            if self.proc.is_alive():
                self.proc.kill()
            self.proc.join(5)
        self.proc = self.conn = None


# ---- comparison -----------------------------------------------------------------------------------------
def compare(ours: dict, ref: dict, h: float) -> tuple[float | None, dict[str, float]]:
    """Max relative difference of the outputs both have, at the output times both have
    (a time matches within 1e-6 of the output interval; of several rows at one time, the
    last one)."""
    if "time" not in ours or "time" not in ref or not len(ours["time"]) or not len(ref["time"]):
        return None, {}
    ta, tb = ours["time"], ref["time"]
    # the last row at each time (after events)
    ib = np.searchsorted(tb, ta, side="right") - 1
    ok = (ib >= 0) & (np.abs(tb[np.clip(ib, 0, len(tb) - 1)] - ta) <= 1e-6 * h)
    ia = np.nonzero(ok)[0]
    ib = ib[ok]
    if not len(ia):
        return None, {}
    diffs = {}
    for name, a in ours["values"].items():
        b = ref["values"].get(name)
        if b is None:
            continue
        x, y = a[ia], np.asarray(b, dtype=float)[ib]
        scale = max(float(np.max(np.abs(x))), float(np.max(np.abs(y))))
        d = float(np.max(np.abs(x - y)))
        diffs[name] = 0.0 if scale == 0.0 else (math.inf if not math.isfinite(d) else d / scale)
    return (max(diffs.values()) if diffs else None), diffs


def _dahlquist_reference(ours: dict, md) -> dict | None:
    """x(t) = x0 exp(-k t) for a model named Dahlquist (x0 = the start of x, k; e.g.
    models/testfmus/dahlquist)."""
    if md.modelName != "Dahlquist":
        return None
    starts = {v.name: v.start for v in md.modelVariables}
    try:
        k, x0 = float(starts["k"]), float(starts["x"])
    except (KeyError, TypeError, ValueError):
        return None
    t = ours["time"]
    return {"time": t, "values": {"x": x0 * np.exp(-k * (t - t[0]))}}


# ---- the runner ---------------------------------------------------------------------------------------
def _with_messages(status: str, res: dict) -> str:
    """A failing run's status with the last lines the FMU or fmpy printed (the reason
    is often there, e.g. CVode's)."""
    msgs = res.get("messages")
    if not msgs or status in ("yes",) or status.startswith("stopped at"):
        return status
    lines = [x.strip() for x in msgs.splitlines() if x.strip()]
    return f"{status} [printed: {' / '.join(lines[-3:])}]"


def _binary_for_this_platform(path: Path, md, rel: str, note: Callable[[str], None]) -> tuple[Path, str]:
    """(the FMU to run, a note): ``path`` itself when it has a binary for this platform
    for each interface, else a copy compiled from its C sources (cached, as ``cosim
    run-ssp`` does: :mod:`cosim.exchange.ssp.binaries`). Raises ``FmuArchiveError`` /
    ``SspError`` with the reason when neither is possible."""
    import zipfile

    from cosim.fmu import archive
    from cosim.exchange.ssp.binaries import cache_dir, ensure_binary

    idents = [i.modelIdentifier for i in (md.coSimulation, md.modelExchange) if i is not None]
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    major = int(md.fmiVersion.split(".")[0])
    try:
        for ident in dict.fromkeys(idents):
            archive.check_binary(path, major, ident, names)
        return path, ""
    except archive.FmuArchiveError:
        if not any(n.startswith("sources/") and n.endswith((".c", ".cpp")) for n in names):
            raise
    compiled = ensure_binary(path, list(dict.fromkeys(idents)), md.fmiVersion, archive=path,
                             component=rel, report=note)
    return compiled, f"no binary for this platform: compiled from its sources (cached in {cache_dir()})"


def run_conformance(folder, *, fmusim: str | None = None, host: str | None = None, budget: float = 30.0,
                    me_rtol: float = 1e-8, ref_rtol: float = 1e-9, limit_me: float = 1e-4,
                    progress=None, messages: Callable[[str], None] | None = None) -> list[ConformanceRow]:
    """Run every FMU below ``folder`` (see the module docstring); returns the rows.
    ``host``: the C host's executable (:func:`cosim.fmu.host.build_host`), or None.
    An FMU without a binary for this platform but with C sources is compiled first
    (cached). ``messages``: receives what the FMUs and fmpy's solvers printed, a line at a
    time prefixed with the FMU and the run (default: kept in ``row.messages`` only)."""
    from cosim.fmu import archive

    root = Path(folder)
    if not root.is_dir():
        raise NotADirectoryError(f"{root} is not a folder")
    if not budget > 0:
        raise ValueError(f"budget must be > 0 s of CPU time, got {budget!r}")
    files = sorted(root.rglob("*.fmu"))
    rows: list[ConformanceRow] = []
    worker = _Worker()

    def job(row, kind, args, label=None) -> dict:
        res = worker.run(kind, args, budget)
        text = res.get("messages")
        if text:
            who = label or kind
            row.messages[who] = (row.messages.get(who, "") + "\n" + text).strip()
            if messages is not None:
                lines = text.splitlines()
                for line in lines[:5]:
                    messages(f"{row.fmu} ({row.interface}, {who}): {line}")
                if len(lines) > 5:
                    messages(f"{row.fmu} ({row.interface}, {who}): ... {len(lines) - 5} more lines")
        return res

    try:
        for path in files:
            rel = str(path.relative_to(root))
            try:
                md = archive.read_model_description(path)
            except Exception as e:  # noqa: BLE001
                row = ConformanceRow(rel, "?", "?", "-", ran=f"refused: {e}")
                res = job(row, "fmpy", (str(path), "cs", 0.0, 1.0, 0.01, None))
                row.fmpy = _with_messages(res["status"], res)
                row.host = "not run: the model description cannot be read (see ran)" if host else ""
                rows.append(row)
                continue
            t0, t1, h = experiment_of(md)
            ifaces = [k for k, impl in (("cs", md.coSimulation), ("me", md.modelExchange)) if impl]
            if not ifaces:
                row = ConformanceRow(rel, md.generationTool or "", md.fmiVersion, "-")
                res = job(row, "master", (str(path), "cs", t0, t1, h, me_rtol))
                row.ran = res["status"]
                row.fmpy = "not run: no Co-Simulation or Model Exchange interface"
                row.host = row.fmpy if host else ""
                rows.append(row)
                continue
            try:
                run_path, note = _binary_for_this_platform(
                    path, md, rel, messages or (lambda line: None))
            except Exception as e:  # noqa: BLE001 - no binary and no (compilable) sources: a row
                for iface in ifaces:
                    why = f"refused: {' '.join(str(e).split())}".replace(str(path) + ": ", "")
                    rows.append(ConformanceRow(rel, md.generationTool or "", md.fmiVersion, iface,
                                               ran=why, fmpy="not run: no binary (see ran)",
                                               host="not run: no binary (see ran)" if host else ""))
                continue
            for iface in ifaces:
                row = ConformanceRow(rel, md.generationTool or "", md.fmiVersion, iface, notes=note)
                fmu = str(run_path)
                ours = job(row, "master", (fmu, iface, t0, t1, h, me_rtol))
                ref = job(row, "fmpy", (fmu, iface, t0, t1, h, ref_rtol))
                row.ran, row.wall_s = _with_messages(ours["status"], ours), ours.get("wall")
                row.fmpy, row.fmpy_wall_s = _with_messages(ref["status"], ref), ref.get("wall")
                row.t_end = ours.get("t_end")
                if iface == "me" and "event_times" in ours:
                    row.event_times = ours["event_times"]
                    parts = [f"{ours[k]} {n}" for k, n in (("n_state", "state"), ("n_time", "time"),
                                                            ("n_step", "step")) if ours.get(k)]
                    row.events = str(len(row.event_times)) + (f" ({', '.join(parts)})" if parts else "")
                row.max_rel_diff, row.diffs = compare(ours, ref, h)
                row.reference = f"fmpy {'CVode rtol ' + format(ref_rtol, 'g') if iface == 'me' else 'CS'}"
                if iface == "me" and (row.max_rel_diff is None or row.max_rel_diff > min(limit_me, 10 * me_rtol)) \
                        and "time" in ours:
                    tight = _dahlquist_reference(ours, md)
                    label = "closed form"
                    if tight is None:
                        tight = job(row, "fmpy", (fmu, iface, t0, t1, h, 1e-12), "fmpy rtol 1e-12")
                        label = "fmpy CVode rtol 1e-12"
                    d, diffs = compare(ours, tight, h)
                    if d is not None and (row.max_rel_diff is None or d < row.max_rel_diff):
                        row.max_rel_diff, row.diffs, row.reference = d, diffs, label
                if fmusim:
                    fs = job(row, "fmusim", (fmusim, fmu, iface, t0, t1, h, ref_rtol))
                    if fs["status"] == "yes":
                        row.fmusim_max_rel_diff = compare(ours, fs, h)[0]
                if host:
                    # also when the master and fmpy failed: its status says whether the FMU
                    # runs at all in a C host
                    hs = job(row, "host", (host, fmu, iface, t0, t1, h, ref_rtol, budget))
                    row.host, row.host_wall_s = _with_messages(hs["status"], hs), hs.get("wall")
                    if "time" in hs:
                        row.host_max_rel_diff = compare(ours, hs, h)[0]
                rows.append(row)
                if progress is not None:
                    progress(row)
    finally:
        worker.close()
    return rows


# ---- output -------------------------------------------------------------------------------------------
def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.2g}" if value != 0 else "0"
    return str(value)


def _short(text: str, n: int = 60) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


def _middle(text: str, n: int) -> str:
    """``text`` shortened in the middle to ``n`` characters (file names keep both ends)."""
    return text if len(text) <= n else text[: n - 3 - (n - 3) // 2] + "..." + text[-((n - 3) // 2):]


_OK = ("yes", "-", "")


def _status_cell(text: str, ref: str, width: int) -> str:
    """A status for the text table: short as it is, else its first word and a note number."""
    text = " ".join(str(text).split())
    if text in _OK:
        return text or "-"
    if text.startswith("stopped at ") and len(text) <= width:
        return text
    if text.startswith("stopped at "):
        return _short("stop " + text[len("stopped at "):], width)
    head = text.split(":")[0].split(" (")[0]
    return _short(head, width - len(ref) - 1) + " " + ref


def format_table(rows: Sequence[ConformanceRow], markdown: bool = False, width: int = 120) -> str:
    """The table as text: the columns of :data:`TEXT_COLUMNS` in ``width`` characters, each
    failing or noted cell with a number referring to the full reason below the table; or,
    with ``markdown``, every column of :data:`COLUMNS` with the full reasons in the cells."""
    if markdown:
        cells = [[_fmt(getattr(r, c)) for c in COLUMNS] for r in rows]
        for row in cells:  # times with 3 digits
            for j, c in enumerate(COLUMNS):
                if c.endswith("wall_s") and row[j] != "-":
                    row[j] = f"{float(row[j]):.3f}"
        out = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
        out += ["| " + " | ".join(" ".join(x.split()).replace("|", "/") for x in row) + " |"
                for row in cells]
        return "\n".join(out)
    import textwrap

    notes: list[str] = []

    def note(text: str) -> str:  # the reference "[n]" of a note (one number per text)
        if text not in notes:
            notes.append(text)
        return f"[{notes.index(text) + 1}]"

    table = []
    for r in rows:
        cells = []
        for head, attr, w in TEXT_COLUMNS:
            v = getattr(r, attr)
            if attr in ("ran", "fmpy", "host"):
                text = " ".join(str(v).split())
                if text not in _OK and not text.startswith("stopped at "):  # "stop 9 s" says it all
                    cells.append(_status_cell(text, note(f"{r.fmu} ({r.interface}) {head}: {text}"), w))
                else:
                    cells.append(_status_cell(text, "", w))
            elif attr in ("fmu", "tool"):
                cells.append(" ".join(str(v).split()) or "-")  # shortened below, to fit
            elif attr == "wall_s":
                cells.append("-" if v is None else f"{v:.3f}")
            elif attr == "events":
                cells.append(str(v).split(" ")[0] if v else "-")
            else:
                cells.append(_fmt(v))
        if r.notes:
            cells[0] += " " + note(f"{r.fmu}: {r.notes}")
        table.append(cells)
    widths = [min(w, max(len(h), *(len(c[j]) for c in table))) if table else len(h)
              for j, (h, _, w) in enumerate(TEXT_COLUMNS)]
    # the tool and file names give way (file names keep both ends) until the table fits
    over = sum(widths) + 2 * (len(widths) - 1) - width
    for j, floor in ((1, 8), (0, 16)):
        cut = max(0, min(over, widths[j] - max(floor, len(TEXT_COLUMNS[j][0]))))
        widths[j] -= cut
        over -= cut
    for c in table:
        ref = c[0][c[0].rfind(" ["):] if c[0].endswith("]") and " [" in c[0] else ""
        c[0] = _middle(c[0][: len(c[0]) - len(ref)], widths[0] - len(ref)) + ref
        c[1] = _short(c[1], widths[1])
    out = ["  ".join(h.ljust(w) for (h, _, _), w in zip(TEXT_COLUMNS, widths)).rstrip()]
    out += ["  ".join(x.ljust(w) for x, w in zip(c, widths)).rstrip() for c in table]
    out.append("diff: max relative difference of the master's outputs against fmpy (or the "
               "tighter reference of the CSV's reference column), host_diff: against the C host; "
               "events: ME events the master handled; --csv or --markdown for every column")
    out = [textwrap.fill(line, width, subsequent_indent="  ") if len(line) > width else line
           for line in out]
    for i, text in enumerate(notes, start=1):
        out.append(textwrap.fill(f"[{i}] {text}", width, subsequent_indent="    "))
    return "\n".join(out)


def write_csv(rows: Sequence[ConformanceRow], path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.as_dict().items()})


def configure(sub) -> None:
    """Register ``cosim conformance`` on an argparse sub-parser collection."""

    p = sub.add_parser("conformance", help="run every FMU in a folder in the master, fmpy and the C "
                                           "host (and fmusim) and compare: cosim conformance DIR")
    p.add_argument("dir", help="folder with .fmu files (searched recursively); an FMU without a "
                               "binary for this platform is compiled from its C sources (cached)")
    p.add_argument("--fmusim", help="path of the Reference FMUs' fmusim executable (default: not run in fmusim)")
    p.add_argument("--host", help="the C host to run every FMU in as well (default: this project's "
                                  "cosim-host if built, see cosim build)")
    p.add_argument("--no-host", action="store_true", help="do not run the FMUs in the C host")
    p.add_argument("--csv", help="write the table (every column, full reasons) as CSV here "
                                 "(default: print only)")
    p.add_argument("--budget", type=number(gt=0, unit="s"), default=30.0,
                   help="CPU-time limit per run [s], > 0 (default 30)")
    p.add_argument("--markdown", action="store_true",
                   help="print every column as a Markdown table, full reasons in the cells "
                        "(default: plain text in 120 columns, reasons as notes below)")
    p.set_defaults(func=main)


def _executable(path: str, option: str) -> str:

    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise UsageError(f"{option} {path}: no executable there")
    return path


def main(args) -> int:

    folder = Path(args.dir)
    if not folder.is_dir():
        raise UsageError(f"DIR {folder}: " + ("is a file, not a folder (give the folder that holds "
                                               "the .fmu files)" if folder.exists() else "no such folder"))
    fmusim = _executable(args.fmusim, "--fmusim") if args.fmusim else None
    host = None
    if args.host and not args.no_host:
        host = _executable(args.host, "--host")
    elif not args.no_host:
        from cosim.fmu.host import built_host
        host = built_host()
        host = str(host) if host else None
    csv_path = output_file(args.csv, "--csv", example="conformance.csv") if args.csv else None

    def say(line):
        print(f"cosim conformance: {line}", file=sys.stderr, flush=True)

    rows = run_conformance(folder, fmusim=fmusim, host=host, budget=args.budget, messages=say)
    print(format_table(rows, markdown=args.markdown))
    if csv_path is not None:
        write_csv(rows, csv_path)
    return 0
