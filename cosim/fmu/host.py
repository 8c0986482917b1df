"""The project's own C host, ``cosim-host`` (sources in ``models/host/``): a small FMI 2.0 /
3.0 importer written from the standards, Co-Simulation and Model Exchange (explicit Euler
or Dormand-Prince 5(4), time, state and step events), with an input CSV and an output
CSV. No Python runs in its process: it is the independent, non-Python importer the tests
run the FMUs of this project in (``models/host/README.md`` has its options).

* :func:`build_host` compiles it with the system C compiler (``CC``, default ``cc``)
  against the FMI headers fmpy ships, into the user's build cache
  (:func:`cosim.ccache.cache_dir`), named by a hash of its sources, the headers and the
  compile command: an edited source is rebuilt, concurrent builds are safe.
* :func:`built_host` is that executable if it is already built (``cosim conformance``
  uses it by default); :func:`host_command` the command line for an extracted FMU;
  :func:`run_host` extracts an FMU, runs it and reads the results (:func:`read_output`).
"""
from __future__ import annotations

import csv
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import build, ccache

__all__ = ["HOST_SOURCES", "HostRun", "build_host", "built_host", "extract", "host_command", "host_path",
           "read_output", "run_host"]

HOST_SOURCES = build.MODELS_DIR / "host"
_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Werror"]
_LIBS = ["-ldl", "-lm"] if sys.platform.startswith("linux") else ["-lm"]


def _sources() -> list[Path]:
    return sorted(HOST_SOURCES.glob("*.[ch]"))


def host_path(out_dir: Path | None = None) -> Path:
    """Where the host built from the current sources is (or will be)."""
    h = hashlib.sha256(" ".join([os.environ.get("CC", "cc"), *_FLAGS, *_LIBS, sys.platform]).encode())
    for f in _sources():
        h.update(f.name.encode())
        h.update(f.read_bytes())
    build.hash_fmi_headers(h)
    return Path(out_dir or ccache.cache_dir()) / f"cosim-host-{h.hexdigest()[:16]}"


def built_host(out_dir: Path | None = None) -> Path | None:
    """The host of the current sources if it is built, else None."""
    try:
        p = host_path(out_dir)
    except build.BuildError:  # no fmpy headers: nothing can be built
        return None
    return p if p.is_file() and os.access(p, os.X_OK) else None


def build_host(out_dir: Path | None = None, force: bool = False) -> Path:
    """Compile ``models/host`` (unless built from the same sources); returns the executable.
    Raises :class:`cosim.build.BuildError` if it cannot be built."""
    target = host_path(out_dir)
    if target.is_file() and not force:
        return target
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise build.BuildError(f"cosim-host needs a C compiler: {cc!r} not found (set CC or install gcc)")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError:
        target = ccache.private_temp() / target.name
        if target.is_file() and not force:
            return target
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        sources = [str(s) for s in _sources() if s.suffix == ".c"]
        cmd = [cc, *_FLAGS, f"-I{build.fmi_include_dir()}", *sources, "-o", tmp, *_LIBS]
        proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
        if proc.returncode != 0:
            raise build.BuildError("building cosim-host failed:\n" + " ".join(cmd) + "\n" + proc.stdout + proc.stderr)
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)  # atomic: a concurrent user runs a complete file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def extract(fmu: str | os.PathLike, dest: str | os.PathLike) -> Path:
    """Extract ``fmu`` into the folder ``dest`` (created) with the archive checks of
    :func:`cosim.fmu.archive.safe_extract`; returns ``dest``."""
    from . import archive

    d = Path(dest)
    d.mkdir(parents=True, exist_ok=True)
    archive.safe_extract(fmu, d)
    return d


def host_command(exe: str | os.PathLike, fmu_dir: str | os.PathLike, *, interface: str | None = None,
                 start_time: float | None = None, stop_time: float | None = None,
                 step: float | None = None, solver: str | None = None, tolerance: float | None = None,
                 euler_step: float | None = None, start: Mapping[str, Any] | None = None,
                 input_file: str | os.PathLike | None = None, interpolation: str | None = None,
                 output_file: str | os.PathLike | None = None,
                 output_variables: Sequence[str] | None = None, log_level: str | None = None) -> list[str]:
    """The command line of ``cosim-host`` (options as in ``models/host/README.md``; a start
    value of an array is a sequence)."""
    cmd = [str(exe)]
    for flag, value in (("--interface", interface), ("--start-time", start_time),
                        ("--stop-time", stop_time), ("--step", step), ("--solver", solver),
                        ("--tolerance", tolerance), ("--euler-step", euler_step),
                        ("--input-file", input_file), ("--interpolation", interpolation),
                        ("--output-file", output_file), ("--log-level", log_level)):
        if value is not None:
            cmd += [flag, repr(value) if isinstance(value, float) else str(value)]
    for name, value in (start or {}).items():
        if isinstance(value, (list, tuple, np.ndarray)):
            text = " ".join(repr(float(x)) if isinstance(x, float) else str(x) for x in np.ravel(value))
        elif isinstance(value, bool):
            text = "true" if value else "false"
        else:
            text = repr(value) if isinstance(value, float) else str(value)
        cmd += ["--start", f"{name}={text}"]
    if output_variables:
        cmd += ["--output-variables", ",".join(output_variables)]
    cmd.append(str(fmu_dir))
    return cmd


def read_output(path: str | os.PathLike) -> np.ndarray:
    """The host's output CSV as a structured array: float64 columns for numbers, object
    columns for Strings and Binary (hexadecimal); first column ``time``."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty (no header)")
    header, body = rows[0], rows[1:]
    cols = []
    for j, name in enumerate(header):
        raw = [r[j] for r in body]
        try:
            cols.append((name, np.array([float(x) for x in raw], dtype=float)))
        except ValueError:
            cols.append((name, np.array(raw, dtype=object)))
    out = np.zeros(len(body), dtype=[(n, c.dtype) for n, c in cols])
    for n, c in cols:
        out[n] = c
    return out


@dataclass
class HostRun:
    """One run: exit status, the host's and the FMU's messages (stderr), the results
    (None if no output file was written) and the wall time [s]."""

    returncode: int
    log: str
    result: np.ndarray | None
    wall_s: float


def run_host(fmu: str | os.PathLike, *, exe: str | os.PathLike | None = None,
             inputs: np.ndarray | str | os.PathLike | None = None, timeout: float | None = 600.0,
             env: Mapping[str, str] | None = None, **options: Any) -> HostRun:
    """Extract ``fmu`` into a temporary folder and run it in the host (built if needed);
    ``inputs``: a CSV file or a structured array with a ``time`` field; ``options``: those
    of :func:`host_command`."""
    exe = exe or build_host()
    with tempfile.TemporaryDirectory(prefix="cosim-host-") as tmp:
        d = extract(fmu, Path(tmp) / "fmu")
        out = Path(tmp) / "out.csv"
        if inputs is not None and not isinstance(inputs, (str, os.PathLike)):
            path = Path(tmp) / "in.csv"
            names = inputs.dtype.names
            with open(path, "w") as f:
                f.write(",".join(names) + "\n")
                f.writelines(",".join(repr(float(x)) for x in row) + "\n" for row in inputs)
            inputs = path
        cmd = host_command(exe, d, input_file=inputs, output_file=out, **options)
        w = time.perf_counter()
        p = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=timeout,
                           env=None if env is None else dict(env))
        wall = time.perf_counter() - w
        result = read_output(out) if out.exists() and out.stat().st_size else None
    return HostRun(p.returncode, p.stderr, result, wall)
