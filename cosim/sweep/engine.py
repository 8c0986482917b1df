"""Running a sweep: executors, worker-side context, per-run result files, resume.

Executors (``Sweep.run(executor=...)``):

* ``None`` / ``"local"``: local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`,
  ``workers`` = usable cores by default, ``spawn`` start method so that workers start
  clean: no FMU library, thread or open file of the parent is inherited);
* ``"serial"``: in the calling process, one run after the other (debugging, profiling);
* a ``dask.distributed.Client``, or a scheduler address (``"tcp://host:8786"``; the
  client is opened and closed by the sweep): tasks go through
  ``Client.get_executor()``; the FMU bytes are scattered to the workers once
  (broadcast) and every task refers to them;
* any other :class:`concurrent.futures.Executor` (the FMU bytes then travel with every
  task).

FMUs travel by content: the parent reads the files given to the sweep, each worker
process writes them once to a private temporary folder (``RunContext.fmu_path``), so no
path of the submitting machine has to exist on a worker.

Records. Each finished run is written by the submitting process, as soon as it is
known, to ``out_dir/runs/<run_id>.json`` (write to a temporary file, then rename: a
killed sweep leaves complete files only). A run that raises is recorded with
``status = "failed"``, the error (``"Type: message"``) and the traceback; a worker
process that dies (a crash inside an FMU) breaks a local pool: the runs that were in
the pool are then retried one by one in a fresh process, and the one that kills its
process again is recorded as failed; the sweep goes on in both cases. ``summary.csv``
and the figure cover the runs of this sweep (in run order); records of other sweeps or of
earlier parameter values in the same folder are left alone and left out.

Resume. A run whose record exists with ``status = "ok"`` and the same FMU content (a
digest of the FMU archive's members, insensitive to zip timestamps) is skipped; failed
runs are run again unless ``retry_failed=False``; ``rerun=True`` runs everything.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import ast
import atexit
import concurrent.futures as cf
import difflib
import datetime as _dt
import hashlib
import importlib
import json
import logging
import math
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .space import RunSpec, Space

__all__ = ["Sweep", "SweepResult", "RunContext", "SweepError", "project_fmus",
           "fmu_digest", "load_records"]

#: columns of the aggregate table that are not parameters or results
RESERVED = ("run_id", "index", "sample", "status", "wall_time_s", "error")


class SweepError(RuntimeError):
    """A sweep that cannot start (bad function, space, executor or output folder)."""


class UnknownParameterError(SweepError):
    """Parameters the run function does not declare (``names``)."""

    def __init__(self, message: str, names: Sequence[str]):
        super().__init__(message)
        self.names = list(names)


# ---- FMU bundle (parent side) ----------------------------------------------------------
def fmu_digest(data: bytes) -> str:
    """SHA-256 of an FMU's content: the sorted member names and bytes of the archive, so
    that rebuilding an FMU from the same sources (new zip timestamps) keeps the digest.
    Not a zip: the SHA-256 of the bytes."""
    import io

    h = hashlib.sha256()
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            for name in sorted(z.namelist()):
                h.update(name.encode() + b"\0")
                h.update(hashlib.sha256(z.read(name)).digest())
    except zipfile.BadZipFile:
        return hashlib.sha256(data).hexdigest()
    return h.hexdigest()


def project_fmus() -> dict[str, Path]:
    """The project's plant FMUs, built if missing or stale: {file name: path}
    (``Battery.fmu`` (FMI 2.0), ``Battery-fmi3.fmu`` (FMI 3.0))."""
    from cosim import build

    return {p.name: p for p in build.ensure_fmus().values()}


def _default_fmus() -> dict[str, Path]:
    """The project's plant FMUs for a sweep given no ``fmus``; none (with a warning) where
    they cannot be built (no source tree or compiler): runs that need no FMU still run,
    one that asks for an FMU fails with the names it was given."""
    from cosim import build

    try:
        return project_fmus()
    except (build.BuildError, OSError) as e:
        logging.getLogger("cosim.sweep").warning(
            "the sweep gets no FMUs: the project's plant FMUs cannot be built here (%s)", e)
        return {}


def _read_fmus(fmus) -> dict[str, tuple[str, bytes]]:
    """{name: (digest, bytes)} from {name: path or bytes} or a sequence of paths."""
    if fmus is None:
        return {}
    if not isinstance(fmus, Mapping):
        if isinstance(fmus, (str, os.PathLike, bytes)):
            raise TypeError("fmus must be a mapping {name: path or bytes} or a list of paths")
        fmus = {Path(p).name: p for p in fmus}
    out = {}
    for name, src in fmus.items():
        if not isinstance(name, str) or not name or "/" in name or "\\" in name or name in (".", ".."):
            raise SweepError(f"FMU name {name!r} must be a plain file name (e.g. 'Battery.fmu')")
        if isinstance(src, (bytes, bytearray, memoryview)):
            data = bytes(src)
        else:
            p = Path(src)
            if not p.is_file():
                raise SweepError(f"FMU {name!r}: no file at {p}")
            data = p.read_bytes()
        out[name] = (fmu_digest(data), data)
    return out


# ---- worker side -----------------------------------------------------------------------
class _FmuStore:
    """Worker-process store of FMU files, materialised once per process and content.

    A task sees the FMUs of its own sweep only (the bundle it carries, or for local pool
    workers the bundle the pool was started with, ``default``)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.default: dict[str, tuple[str, bytes]] = {}
        self.files: dict[tuple[str, str], str] = {}
        self.dir: str | None = None

    def path(self, name: str, bundle) -> str:
        entry = bundle.get(name)
        if entry is None:
            known = ", ".join(sorted(bundle)) or "none"
            raise KeyError(f"no FMU {name!r} was given to the sweep (given: {known}); pass "
                           f"fmus={{{name!r}: path}} (or fmus=cosim.sweep.project_fmus()) to "
                           f"Sweep, or list it in the spec's [fmus]")
        digest, data = entry
        key = (name, digest)
        with self.lock:
            p = self.files.get(key)
            if p is not None and os.path.isfile(p):
                return p
            if self.dir is None:
                self.dir = tempfile.mkdtemp(prefix=f"cosim-sweep-{os.getpid()}-")
                atexit.register(shutil.rmtree, self.dir, True)
            sub = os.path.join(self.dir, digest[:16])
            os.makedirs(sub, exist_ok=True)
            p = os.path.join(sub, name)
            tmp = p + ".part"
            with open(tmp, "wb") as f:
                f.write(data)
            os.replace(tmp, p)
            self.files[key] = p
            return p


_STORE = _FmuStore()


class RunContext:
    """What a run function gets besides its parameters.

    ``run_id``, ``index``, ``sample``; ``seed``: the run's own
    :class:`numpy.random.SeedSequence` (from the sweep seed and the run id, so a run's
    noise does not depend on the worker count or the order of completion);
    :meth:`rng` a generator from it; :meth:`fmu_path` the worker-local file of an FMU
    given to the sweep (written once per worker process).
    """

    __slots__ = ("run_id", "index", "sample", "seed", "sweep_seed", "_fmus")

    def __init__(self, run_id: str, index: int, sample: int, sweep_seed: int, fmus=None):
        self._fmus = fmus or {}
        self.run_id = run_id
        self.index = index
        self.sample = sample
        self.sweep_seed = sweep_seed
        self.seed = np.random.SeedSequence(int(sweep_seed), spawn_key=(int(run_id, 16),))

    def rng(self, *key: int) -> np.random.Generator:
        """A generator from the run's seed; ``key`` integers give independent streams
        (``ctx.rng(0)`` for the voltage noise, ``ctx.rng(1)`` for the temperature...)."""
        ss = self.seed if not key else np.random.SeedSequence(
            self.seed.entropy, spawn_key=tuple(self.seed.spawn_key) + tuple(int(k) for k in key))
        return np.random.default_rng(ss)

    def seed_int(self, *key: int) -> int:
        """A 31-bit integer seed from the run's seed (for code that wants an int)."""
        ss = np.random.SeedSequence(self.seed.entropy,
                                    spawn_key=tuple(self.seed.spawn_key) + tuple(int(k) for k in key))
        return int(ss.generate_state(1)[0] & 0x7FFFFFFF)

    def fmu_path(self, name: str) -> str:
        """Path of the FMU ``name`` (e.g. ``"Battery.fmu"``) on this worker."""
        return _STORE.path(name, self._fmus)

    @property
    def fmu_names(self) -> list[str]:
        """Names of the FMUs given to the sweep."""
        return sorted(self._fmus)

    def __repr__(self):
        return f"RunContext(run_id={self.run_id!r}, index={self.index}, sample={self.sample})"


def _clean_value(key: str, v: Any):
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, int):
        return v
    if isinstance(v, float):
        return v
    raise TypeError(f"result {key!r} is {type(v).__name__} {v!r}; a run function returns "
                    f"numbers, strings, booleans or None")


def _clean_result(res: Any) -> dict:
    if not isinstance(res, Mapping):
        raise TypeError(f"the run function returned {type(res).__name__}; it must return a "
                        f"dict {{name: number or string}}")
    out = {}
    for k, v in res.items():
        if not isinstance(k, str) or not k:
            raise TypeError(f"result keys must be non-empty strings, got {k!r}")
        out[k] = _clean_value(k, v)
    return out


def _init_local_worker(bundle):
    """Initializer of local pool workers: FMU bytes in, Ctrl-C left to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STORE.default = bundle


class _LogCapture(logging.Handler):
    """Warnings and errors logged by this thread during one run (FMU messages...)."""

    MAX = 50

    def __init__(self):
        super().__init__(logging.WARNING)
        self.thread = threading.get_ident()
        self.lines: list[str] = []

    def emit(self, record):
        if record.thread == self.thread and len(self.lines) < self.MAX:
            try:
                self.lines.append(f"{record.levelname} {record.name}: {record.getMessage()}")
            except Exception:  # noqa: BLE001 - a bad log call must not fail the run
                pass


def _execute(fn: Callable, task: tuple, bundle=None) -> dict:
    """Run one task on a worker; never raises for an error of the run function."""
    run_id, index, sample, params, sweep_seed = task
    if bundle is None:
        bundle = _STORE.default
    t0 = time.perf_counter()
    c0 = time.thread_time()
    rec = {"run_id": run_id, "status": "ok", "result": None, "error": None, "traceback": None}
    cap = _LogCapture()
    root = logging.getLogger()
    root.addHandler(cap)
    try:
        ctx = RunContext(run_id, index, sample, sweep_seed, bundle)
        rec["result"] = _clean_result(fn(dict(params), ctx))
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        rec["status"] = "failed"
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc()
    finally:
        root.removeHandler(cap)
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["cpu_time_s"] = time.thread_time() - c0
    rec["log"] = cap.lines
    rec["host"] = socket.gethostname()
    rec["pid"] = os.getpid()
    return rec


# ---- functions ---------------------------------------------------------------------------
def _resolve_function(fn) -> tuple[Callable, str]:
    """(callable, "module:qualname") from a callable or a "module:qualname" string."""
    if isinstance(fn, str):
        mod, sep, qual = fn.partition(":")
        if not sep or not mod or not qual:
            raise SweepError(f"function {fn!r} must be written 'package.module:function'")
        try:
            obj = importlib.import_module(mod)
        except ImportError as e:
            raise SweepError(f"function {fn!r}: cannot import module {mod!r}: {e}") from e
        for part in qual.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise SweepError(f"function {fn!r}: module {mod!r} has no {qual!r}") from None
        if not callable(obj):
            raise SweepError(f"function {fn!r} is not callable")
        return obj, fn
    if not callable(fn):
        raise SweepError(f"run_fn must be a callable or a 'module:function' string, got {fn!r}")
    mod = getattr(fn, "__module__", None)
    qual = getattr(fn, "__qualname__", None)
    if mod is None or qual is None or "<locals>" in qual or "<lambda>" in qual:
        raise SweepError(f"run_fn {fn!r} must be a top-level function of an importable module "
                         f"(worker processes import it by name); lambdas and nested functions "
                         f"cannot be sent")
    obj = sys.modules.get(mod)
    for part in qual.split("."):
        obj = getattr(obj, part, None)
    if obj is not fn:
        raise SweepError(f"run_fn {mod}.{qual} is not reachable by its name in its module")
    return fn, f"{mod}:{qual}"


def declared_parameters(fn) -> frozenset[str] | None:
    """The parameter names a run function accepts (its ``parameters`` attribute, e.g.
    ``charge_run.parameters``), or None when it declares none (then unchecked)."""
    names = getattr(fn, "parameters", None)
    if names is None:
        return None
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise SweepError(f"{fn!r}.parameters must be a collection of parameter names")
    return frozenset(names)


def check_parameters(fn, function: str, names) -> None:
    """Refuse parameters the run function does not declare, with "did you mean"."""
    allowed = declared_parameters(fn)
    if allowed is None:
        return
    unknown = [n for n in names if n not in allowed]
    if not unknown:
        return
    parts = []
    for n in unknown:
        close = difflib.get_close_matches(n, sorted(allowed), n=1, cutoff=0.6)
        parts.append(f"{n!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise UnknownParameterError(f"{function} has no parameter {', '.join(parts)}; its "
                                f"parameters: {', '.join(sorted(allowed))}", unknown)


def _is_main_test(expr) -> bool:
    """``expr`` compares ``__name__`` with ``"__main__"`` (possibly inside and/or)."""
    for t in ast.walk(expr):
        if isinstance(t, ast.Compare) and len(t.ops) == 1 and isinstance(t.ops[0], ast.Eq):
            sides = [t.left, *t.comparators]
            if (any(isinstance(x, ast.Name) and x.id == "__name__" for x in sides)
                    and any(isinstance(x, ast.Constant) and x.value == "__main__" for x in sides)):
                return True
    return False


def _guarded(tree: ast.Module, line: int) -> bool:
    """``line`` of the module lies in the body of a top-level ``if __name__ ==
    "__main__":`` block."""
    for node in tree.body:
        if (isinstance(node, ast.If) and node.body and _is_main_test(node.test)
                and node.body[0].lineno <= line <= (node.body[-1].end_lineno or 0)):
            return True
    return False


def unguarded_main_call() -> tuple[str, int] | None:
    """(file, line) of the main script's top-level statement now running, when it is not
    under ``if __name__ == "__main__":``. Local workers are started with "spawn": each
    imports the main script again, so such a statement would run the sweep again in
    every worker (multiprocessing then refuses to start processes during the import)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path or getattr(main, "__name__", None) not in ("__main__", "__mp_main__"):
        return None
    f = sys._getframe(1)
    while f is not None and not (f.f_code.co_name == "<module>" and f.f_globals is vars(main)):
        f = f.f_back
    if f is None:
        return None
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"), path)
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return None
    return None if _guarded(tree, f.f_lineno) else (path, f.f_lineno)


# ---- records on disk -----------------------------------------------------------------
def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # also Ctrl-C: leave no half-written file behind
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {o!r}")


def load_records(out_dir) -> dict[str, dict]:
    """All run records in ``out_dir/runs`` by run id (unreadable files are left out)."""
    out = {}
    runs = Path(out_dir) / "runs"
    if not runs.is_dir():
        return out
    for p in runs.glob("*.json"):
        try:
            rec = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(rec, dict) and rec.get("run_id") == p.stem:
            out[p.stem] = rec
    return out


# ---- results ---------------------------------------------------------------------------
class SweepResult:
    """Outcome of :meth:`Sweep.run`.

    ``records``: the run records of the sweep in run order (the contents of
    ``runs/<run_id>.json``: ``run_id, index, sample, params, status, result, error,
    traceback, wall_time_s, host, pid, ...``); ``table``: one flat dict per run (the rows
    of ``summary.csv``: run_id, index, sample, status, the parameters, the results (a
    result named like a parameter or a reserved column is prefixed ``result.``),
    wall_time_s, error); ``failed``: records of the failed runs; ``n_executed`` /
    ``n_skipped``: runs executed by this call / found finished on disk; paths
    ``out_dir``, ``summary_csv``, ``plot``.
    """

    def __init__(self, sweep: "Sweep", out_dir: Path, records: list[dict], n_executed: int,
                 n_skipped: int, wall_time_s: float, summary_csv: Path | None,
                 plot: Path | None, executor: str):
        self.sweep = sweep
        self.out_dir = out_dir
        self.records = records
        self.n_executed = n_executed
        self.n_skipped = n_skipped
        self.wall_time_s = wall_time_s
        self.summary_csv = summary_csv
        self.plot = plot
        self.executor = executor
        self.param_names = list(sweep.space.fixed) + list(sweep.space.grid) + list(sweep.space.random)
        self.result_names = _result_names(records)
        self.table = [_flat_row(r, self.param_names, self.result_names) for r in records]

    @property
    def ok(self) -> list[dict]:
        return [r for r in self.records if r["status"] == "ok"]

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.records if r["status"] != "ok"]

    @property
    def complete(self) -> bool:
        """All runs of the sweep have a record (ok or failed)."""
        return len(self.records) == len(self.sweep.runs)

    def column(self, name: str, ok_only: bool = True) -> np.ndarray:
        """A column of the table as an array (float if all values are numbers or None)."""
        rows = [r for r in self.table if r["status"] == "ok"] if ok_only else self.table
        if rows and name not in rows[0]:
            raise KeyError(f"no column {name!r}; columns: {', '.join(rows[0])}")
        vals = [r.get(name) for r in rows]
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            return np.array([math.nan if v is None else float(v) for v in vals], float)
        return np.array(vals, dtype=object)

    def results(self) -> dict[str, dict]:
        """{run_id: result dict} of the finished runs."""
        return {r["run_id"]: r["result"] for r in self.records if r["status"] == "ok"}

    def __repr__(self):
        return (f"<SweepResult {self.sweep.name!r}: {len(self.ok)} ok, {len(self.failed)} failed "
                f"of {len(self.sweep.runs)}; executed {self.n_executed}, skipped {self.n_skipped}>")


def _result_names(records) -> list[str]:
    names: list[str] = []
    seen = set()
    for r in records:
        for k in (r.get("result") or {}):
            if k not in seen:
                seen.add(k)
                names.append(k)
    return names


def _col_name(k: str, params: Sequence[str]) -> str:
    return f"result.{k}" if (k in params or k in RESERVED) else k


def _flat_row(rec: dict, params: Sequence[str], results: Sequence[str]) -> dict:
    row = {"run_id": rec["run_id"], "index": rec["index"], "sample": rec["sample"],
           "status": rec["status"]}
    p = rec.get("params") or {}
    for k in params:
        row[k] = p.get(k)
    res = rec.get("result") or {}
    for k in results:
        row[_col_name(k, params)] = res.get(k)
    row["wall_time_s"] = rec.get("wall_time_s")
    row["error"] = rec.get("error")
    return row


# ---- executors -------------------------------------------------------------------------
def _usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _is_dask_client(obj) -> bool:
    return type(obj).__name__ == "Client" and type(obj).__module__.startswith("distributed")


def _dask():
    from cosim.extras import MissingExtra, require

    try:
        require("dask")
        import distributed
    except (ImportError, MissingExtra) as e:
        raise SweepError(str(e) if isinstance(e, MissingExtra) else
                         f"needs dask.distributed: pip install 'battery-cosim[dask]' ({e})") from e
    return distributed


class _Backend(ABC):
    kind = "?"
    window = 1
    bundle_arg = None

    @abstractmethod
    def submit(self, fn, task) -> cf.Future:
        """Start ``fn(task)``; returns its future."""

    def broken(self, exc) -> bool:
        return False

    def close(self, interrupted=False):
        pass


class _SerialBackend(_Backend):
    kind = "serial"

    def __init__(self, bundle):
        self.bundle = bundle
        self.window = 1

    def submit(self, fn, task):
        f = cf.Future()
        f.set_result(_execute(fn, task, self.bundle))
        return f


class _LocalBackend(_Backend):
    kind = "local"

    def __init__(self, bundle, workers, mp_context):
        self.bundle = bundle
        self.workers = workers
        self.ctx = multiprocessing.get_context(mp_context)
        self.window = max(2 * workers, workers + 2)
        self.pool = self._new_pool(workers)

    def _new_pool(self, n):
        return cf.ProcessPoolExecutor(max_workers=n, mp_context=self.ctx,
                                      initializer=_init_local_worker, initargs=(self.bundle,))

    def submit(self, fn, task):
        return self.pool.submit(_execute, fn, task)

    def broken(self, exc):
        return isinstance(exc, cf.process.BrokenProcessPool)

    def restart(self):
        # a broken pool's surviving workers are of no use, and waiting for them can hang
        # (a worker idle in its call queue while the pool's manager has already given up)
        self.close(interrupted=True)
        self.pool = self._new_pool(self.workers)

    def isolated(self, fn, task) -> dict | BaseException:
        """Run one task alone in a fresh process: its record, or the pool error."""
        pool = self._new_pool(1)
        try:
            return pool.submit(_execute, fn, task).result()
        except cf.process.BrokenProcessPool as e:
            return e
        finally:
            pool.shutdown(wait=True)

    def close(self, interrupted=False):
        if interrupted:
            # the pool's own processes, by pid (a long run must not hold up a Ctrl-C)
            for p in list(getattr(self.pool, "_processes", {}).values()):
                try:
                    p.terminate()
                except Exception:  # noqa: BLE001
                    pass
        self.pool.shutdown(wait=True, cancel_futures=True)


class _DaskBackend(_Backend):
    kind = "dask"

    def __init__(self, bundle, client, own: bool):
        self.client = client
        self.own = own
        self.executor = client.get_executor(pure=False)
        n = sum(client.nthreads().values()) or 1
        self.window = max(64, 4 * n)
        # scattered once, resolved on each worker from its memory for every task
        self.bundle_arg = client.scatter([bundle], broadcast=True)[0] if bundle else {}

    def submit(self, fn, task):
        return self.executor.submit(_execute, fn, task, self.bundle_arg)

    def close(self, interrupted=False):
        try:
            self.executor.shutdown(wait=not interrupted)
        finally:
            if not isinstance(self.bundle_arg, dict):  # a scattered future
                try:
                    self.bundle_arg.release()
                except Exception:  # noqa: BLE001 - the client may already be closed
                    pass
            if self.own:
                self.client.close()


class _ExecutorBackend(_Backend):
    kind = "executor"

    def __init__(self, bundle, executor):
        self.executor = executor
        self.bundle_arg = bundle
        self.window = max(64, 4 * (getattr(executor, "_max_workers", None) or _usable_cores()))

    def submit(self, fn, task):
        return self.executor.submit(_execute, fn, task, self.bundle_arg)


def _open_backend(executor, workers, mp_context, bundle) -> _Backend:
    if executor is None or (isinstance(executor, str) and executor in ("local", "processes")):
        n = _usable_cores() if workers is None else int(workers)
        if n < 1:
            raise SweepError(f"workers must be >= 1, got {workers!r}")
        return _LocalBackend(bundle, n, mp_context)
    if workers is not None:
        raise SweepError("workers applies to local processes (executor 'local'); a Dask cluster "
                         "or an executor you pass has its own workers")
    if isinstance(executor, str) and executor == "serial":
        return _SerialBackend(bundle)
    if isinstance(executor, str):
        if "://" not in executor and ":" not in executor:
            raise SweepError(f"executor {executor!r}: use 'local', 'serial', a Dask scheduler "
                             f"address (tcp://host:8786), a dask.distributed.Client or a "
                             f"concurrent.futures.Executor")
        distributed = _dask()
        try:
            client = distributed.Client(executor, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise SweepError(f"cannot reach the Dask scheduler at {executor}: {e}") from e
        return _DaskBackend(bundle, client, own=True)
    if _is_dask_client(executor):
        return _DaskBackend(bundle, executor, own=False)
    inner = getattr(executor, "_client", None)
    if type(executor).__name__ == "ClientExecutor" and _is_dask_client(inner):
        return _DaskBackend(bundle, inner, own=False)
    if isinstance(executor, cf.Executor):
        return _ExecutorBackend(bundle, executor)
    raise SweepError(f"unknown executor {executor!r}")


# ---- the sweep -------------------------------------------------------------------------
class Sweep:
    """Many independent runs of one function over a parameter space.

    Parameters
    ----------
    run_fn : a top-level function ``run_fn(params: dict, ctx: RunContext) -> dict`` of
        an importable module (or its name ``"package.module:function"``), returning
        numbers, strings, booleans or None by name. It must be deterministic for its
        parameters and ``ctx.seed``.
    space : a :class:`~cosim.sweep.space.Space` or a mapping ``name -> list`` (grid axis)
        / :class:`~cosim.sweep.space.Distribution` (random) / scalar (constant).
    seed : the sweep seed (random draws and the runs' seeds).
    n : samples per grid point (required with random parameters; default 1).
    name : label (default: the function's name).
    fmus : FMUs the runs need, ``{name: path or bytes}`` or a list of paths; the bytes are
        read when the sweep runs and reach the workers by content
        (``ctx.fmu_path(name)``). Default (None): the project's plant FMUs
        (:func:`project_fmus`, built if missing, as ``cosim sweep`` does); ``{}`` for none.

    A run function that declares its parameters (a ``parameters`` attribute, as
    :func:`~cosim.sweep.runs.charge_run` does) gets them checked here, before anything
    runs: a misspelt name is an error with a "did you mean".
    """

    def __init__(self, run_fn, space, *, seed: int = 0, n: int | None = None,
                 name: str | None = None, fmus=None):
        self.fn, self.function = _resolve_function(run_fn)
        self.space = space if isinstance(space, Space) else Space(space, n)
        if isinstance(space, Space) and n is not None and n != space.n:
            raise SweepError(f"n = {n} given with a Space of n = {space.n}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise SweepError(f"seed must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        self.name = name or self.function.rpartition(":")[2]
        self.fmus = fmus
        self._runs: list[RunSpec] | None = None
        check_parameters(self.fn, self.function, [*self.space.fixed, *self.space.grid,
                                                  *self.space.random])

    @property
    def runs(self) -> list[RunSpec]:
        if self._runs is None:
            self._runs = self.space.runs(self.function, self.seed)
            ids = {}
            for r in self._runs:
                if r.run_id in ids:  # pragma: no cover - needs a 64-bit hash collision
                    raise SweepError(f"runs {ids[r.run_id]} and {r.index} have the same id")
                ids[r.run_id] = r.index
        return self._runs

    def __len__(self):
        return len(self.space)

    def manifest(self, fmu_digests: Mapping[str, str]) -> dict:
        from cosim import __version__

        return {"name": self.name, "function": self.function, "seed": self.seed,
                "n_runs": len(self), "space": self.space.describe(),
                "fmus": dict(fmu_digests), "cosim_version": __version__}

    def run(self, out_dir, executor=None, *, workers: int | None = None,
            progress: bool | None = None, retry_failed: bool = True, rerun: bool = False,
            plots: bool = True, mp_context: str = "spawn") -> SweepResult:
        """Run the sweep, writing ``out_dir/runs/<run_id>.json`` as runs finish, then
        ``out_dir/summary.csv`` and ``out_dir/distributions.png``.

        ``executor``: None/"local" (processes, ``workers`` = usable cores by default),
        "serial", a Dask ``Client`` or scheduler address, or a concurrent.futures
        executor (see the module docstring). ``progress``: None = a tqdm bar when stderr
        is a terminal, True/False to force. ``retry_failed``: run failed runs again;
        ``rerun``: ignore all existing records. ``mp_context``: start method of local
        workers ("spawn", "forkserver", "fork").
        """
        wall0 = time.perf_counter()
        local = executor is None or executor in ("local", "processes")
        if local and mp_context != "fork":
            where = unguarded_main_call()
            if where is not None:
                raise SweepError(
                    f"{where[0]}, line {where[1]}: the sweep runs at the top level of the main "
                    f"script; local worker processes import that script again, so put the "
                    f"code that runs it under 'if __name__ == \"__main__\":' (or use "
                    f"executor='serial')")
        out = Path(out_dir)
        runs_dir = out / "runs"
        try:
            runs_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"cannot create the output folder {runs_dir}: {e}") from e
        bundle = _read_fmus(_default_fmus() if self.fmus is None else self.fmus)
        digests = {k: d for k, (d, _) in bundle.items()}
        _atomic_write(out / "sweep.json", json.dumps(self.manifest(digests), indent=2) + "\n")

        existing = {} if rerun else load_records(out)
        done: dict[str, dict] = {}
        todo: list[RunSpec] = []
        for spec in self.runs:
            rec = existing.get(spec.run_id)
            if rec is not None and rec.get("params") == spec.params and rec.get("fmus", {}) == digests \
                    and (rec.get("status") == "ok" or not retry_failed):
                done[spec.run_id] = rec
            else:
                todo.append(spec)
        n_skipped = len(done)

        bar = None
        show = sys.stderr.isatty() if progress is None else bool(progress)
        if show and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc=self.name, unit="run", file=sys.stderr,
                       dynamic_ncols=True)
            if n_skipped:
                bar.set_postfix_str(f"skipped {n_skipped} finished")
        n_failed = [0]

        def finish(spec: RunSpec, rec: dict):
            rec = {"run_id": spec.run_id, "index": spec.index, "sample": spec.sample,
                   "params": spec.params, **{k: v for k, v in rec.items() if k != "run_id"},
                   "sweep": self.name, "function": self.function, "seed": self.seed,
                   "fmus": digests,
                   "finished_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
            _atomic_write(runs_dir / f"{spec.run_id}.json",
                          json.dumps(rec, indent=1, default=_json_default) + "\n")
            done[spec.run_id] = rec
            if rec["status"] != "ok":
                n_failed[0] += 1
            if bar is not None:
                bar.update(1)
                if n_failed[0]:
                    bar.set_postfix_str(f"failed {n_failed[0]}" +
                                        (f", skipped {n_skipped}" if n_skipped else ""))

        backend = None
        kind = "none"
        interrupted = False
        try:
            if todo:
                backend = _open_backend(executor, workers, mp_context, bundle)
                kind = backend.kind
                self._drive(backend, todo, finish)
        except BaseException:
            interrupted = True
            raise
        finally:
            if backend is not None:
                backend.close(interrupted=interrupted)
            if bar is not None:
                bar.close()
            records = [done[s.run_id] for s in self.runs if s.run_id in done]
            csv_path = write_summary(out / "summary.csv", records, self)
        plot = None
        if plots:
            from .report import plot_distributions

            plot = plot_distributions(out / "distributions.png", records, self)
        return SweepResult(self, out, records, len(todo), n_skipped,
                           time.perf_counter() - wall0, csv_path, plot, kind)

    def _drive(self, backend: _Backend, todo: list[RunSpec], finish) -> None:
        fn, seed = self.fn, self.seed

        def task(spec):
            return (spec.run_id, spec.index, spec.sample, spec.params, seed)

        def failure(exc):
            return {"status": "failed", "result": None, "error": f"{type(exc).__name__}: {exc}",
                    "traceback": "".join(traceback.format_exception(exc)),
                    "wall_time_s": None, "host": None, "pid": None}

        queue = list(reversed(todo))
        pending: dict[cf.Future, RunSpec] = {}
        while queue or pending:
            broken = False
            while queue and len(pending) < backend.window:
                try:
                    fut = backend.submit(fn, task(queue[-1]))
                except Exception as exc:  # noqa: BLE001
                    if not backend.broken(exc):
                        raise
                    broken = True
                    break
                pending[fut] = queue.pop()
            if not broken:
                finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for f in finished:
                    exc = f.exception()
                    if exc is not None and backend.broken(exc):
                        broken = True
                        continue
                    finish(pending.pop(f), f.result() if exc is None else failure(exc))
            if broken:
                self._isolate(backend, pending, task, finish)

    def _isolate(self, backend, pending, task, finish):
        """A local worker process died: keep what finished, run every other run that was
        in the pool alone in a fresh process (the one that dies again is recorded as
        failed), then go on with a new pool."""
        suspects = []
        for f, spec in pending.items():
            if f.done() and not f.cancelled() and f.exception() is None:
                finish(spec, f.result())
            else:
                suspects.append(spec)
        pending.clear()
        backend.restart()
        for spec in sorted(suspects, key=lambda s: s.index):
            rec = backend.isolated(self.fn, task(spec))
            if isinstance(rec, BaseException):
                rec = {"status": "failed", "result": None,
                       "error": f"WorkerDied: the worker process died during this run ({rec})",
                       "traceback": None, "wall_time_s": None, "host": None, "pid": None}
            finish(spec, rec)


# ---- aggregate table -------------------------------------------------------------------
def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return str(v)


def write_summary(path: Path, records: list[dict], sweep: Sweep) -> Path:
    """``summary.csv``: one row per run of the sweep (in run order), columns as
    :attr:`SweepResult.table`; floats written exactly (shortest repr)."""
    import csv
    import io

    params = list(sweep.space.fixed) + list(sweep.space.grid) + list(sweep.space.random)
    results = _result_names(records)
    cols = ["run_id", "index", "sample", "status", *params,
            *(_col_name(k, params) for k in results), "wall_time_s", "error"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for rec in records:
        row = _flat_row(rec, params, results)
        w.writerow([_csv_cell(row.get(c)) for c in cols])
    _atomic_write(path, buf.getvalue())
    return path
