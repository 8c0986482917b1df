"""Build a C source of this package once into a per-user cache and return its path.

Used by the futex handshake (:mod:`cosim.fmu.handshake`, a plain shared library) and the
compiled controller stack (:mod:`cosim.compiled`, CPython extensions). The
library is compiled with the system C compiler (``CC``, default ``cc``) into
``COSIM_CACHE_DIR`` (default ``$XDG_CACHE_HOME/cosim`` or ``~/.cache/cosim``), named by a
hash of its source, the compile command and the platform, and written atomically, so
that concurrent first uses are safe and an edited source is rebuilt. Where the cache
cannot be written, a private temporary folder of this user is used instead (a folder
others can write to could hold a library we would load).
"""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


class BuildUnavailable(RuntimeError):
    """The C source cannot be built here (no compiler, or the compiler failed)."""


def cache_dir() -> Path:
    env = os.environ.get("COSIM_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cosim"


def private_temp() -> Path:
    """``$TMPDIR/cosim-<uid>``, ours alone."""
    d = Path(tempfile.gettempdir()) / f"cosim-{os.getuid()}"
    d.mkdir(mode=0o700, exist_ok=True)
    st = d.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise BuildUnavailable(f"{d} is not a private folder of this user; set COSIM_CACHE_DIR")
    return d


def library_path(source: Path, stem: str, flags: list[str], suffix: str = ".so") -> Path:
    """Where the library built from ``source`` with ``flags`` lives (or will)."""
    h = hashlib.sha256(source.read_bytes())
    h.update(f"{sys.platform}|{platform.machine()}|{sys.version}|{' '.join(flags)}".encode())
    return cache_dir() / f"{stem}-{h.hexdigest()[:16]}{suffix}"


def _compile(source: Path, flags: list[str], out: Path, what: str) -> None:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildUnavailable(f"{what} needs a C compiler to be built once: {cc!r} not "
                               f"found (set CC or install gcc)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.stem + ".", suffix=".tmp")
    os.close(fd)
    try:
        cmd = [cc, *flags, str(source), "-o", tmp]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildUnavailable(f"building {what} failed:\n" + " ".join(cmd) + "\n"
                                   + proc.stdout + proc.stderr)
        os.replace(tmp, out)  # atomic: a concurrent first use loads a complete file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def build(source: Path, stem: str, flags: list[str], what: str, suffix: str = ".so") -> Path:
    """Path of the library built from ``source`` (compiled now if not yet cached).
    Raises :class:`BuildUnavailable` naming ``what`` if it cannot be built."""
    path = library_path(source, stem, flags, suffix)
    if path.exists():
        return path
    try:
        _compile(source, flags, path, what)
    except OSError:  # cache folder not writable: a private temporary one
        path = private_temp() / path.name
        if not path.exists():
            _compile(source, flags, path, what)
    return path
