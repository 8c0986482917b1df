"""What every ``cosim`` command shares: the one-line user error, checked output folders
and files (created before any work, removed again when the command fails), input files,
ranged numbers for argparse, the parser and help formatter. It imports nothing else of
the package: the command modules of the rooms (``cosim/sweep/cli.py``,
``cosim/exchange/cli.py``) take these from here, and the ``cosim`` command imports them."""
from __future__ import annotations

import argparse
import errno
import math
import os
import sys
from pathlib import Path

__all__ = ["UsageError", "output_folder", "output_file", "input_file", "number", "remove_created_folders",
           "forget_created_folders", "Parser", "HelpFormatter", "one_line", "one_line_warnings"]


class UsageError(Exception):
    """A user error: printed as one line ``cosim COMMAND: message``, exit status 2."""


def _why(exc: OSError, path: Path) -> str:
    """The reason an output path cannot be made, naming the offending part."""
    if exc.errno == errno.ENOTDIR:
        for parent in path.parents:
            if parent.exists() and not parent.is_dir():
                return f"{parent} is not a folder"
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"no permission to write in {_existing_parent(path)}"
    return f"{exc.strerror or exc} (in {_existing_parent(path)})"


def _existing_parent(path: Path) -> Path:
    for parent in path.parents:
        if parent.exists():
            return parent
    return Path(".")


#: folders output_folder() created in this process (removed again while empty when the
#: command fails: a failed command leaves no empty output folder behind)
_CREATED: list[Path] = []


def _make_folders(p: Path) -> list[Path]:
    """mkdir -p ``p``; returns the folders it created, outermost first."""
    missing = [d for d in (p, *p.parents) if not d.exists()][::-1]
    p.mkdir(parents=True, exist_ok=True)
    return missing


def remove_created_folders() -> None:
    """Remove the folders :func:`output_folder` created that are still empty (innermost
    first); called when a command fails."""
    while _CREATED:
        d = _CREATED.pop()
        try:
            d.rmdir()  # only if empty
        except OSError:
            pass


def output_folder(path, option: str = "--out") -> Path:
    """Create the output folder ``path`` (with parents) before any work is done, or raise
    :class:`UsageError` saying which path and why (an existing file, a parent that is a
    file, no permission, a file system that does not allow it). Folders it creates are
    removed again if the command then fails before writing into them."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {p}: exists and is not a folder")
    try:
        _CREATED.extend(_make_folders(p))
    except OSError as exc:
        raise UsageError(f"{option} {p}: cannot create this folder: {_why(exc, p)}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {p}: the folder is not writable")
    return p


def output_file(path, option: str = "--out", *, example: str | None = None) -> Path:
    """Check before any work that the file ``path`` can be written (created, with its
    missing parent folders, or replaced) by trying it: a probe file is created beside it
    and removed, and so are the folders made for it. Raises :class:`UsageError` naming
    the option, the path and why (a folder, a parent that is a file, no permission).
    ``example``: a file name suggested when ``path`` is a folder."""
    p = Path(path)
    if p.is_dir():
        hint = f" (e.g. {p / example})" if example else ""
        raise UsageError(f"{option} {p}: is a folder; give a file name{hint}")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{option} {p}: the file exists and is not writable")
    made: list[Path] = []
    try:
        made = _make_folders(p.parent)
        import tempfile

        fd, probe = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".probe")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UsageError(f"{option} {p}: cannot write this file: {_why(exc, p)}") from None
    finally:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass
    return p


def input_file(path, option: str, what: str = "file") -> Path:
    """An input file that must exist: ``UsageError`` ``OPTION PATH: no WHAT there``."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {p}: is a folder, not a {what}")
    if not p.is_file():
        raise UsageError(f"{option} {p}: no {what} there")
    return p


def number(*, gt: float | None = None, ge: float | None = None, lt: float | None = None,
           le: float | None = None, unit: str = "", integer: bool = False):
    """An argparse ``type=`` for a finite number in a range; a value outside it is the
    one-line usage error ``argument --step: -1 is out of range: must be > 0 s``."""
    parts = [f"{op} {b:g}" for op, b in ((">", gt), (">=", ge), ("<", lt), ("<=", le)) if b is not None]
    rng = " and ".join(parts) + (f" {unit}" if unit and parts else "")

    def parse(text: str):
        try:
            x = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if ((gt is not None and not x > gt) or (ge is not None and not x >= ge)
                or (lt is not None and not x < lt) or (le is not None and not x <= le)):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {rng}")
        return x

    parse.__name__ = "integer" if integer else "number"
    return parse




def forget_created_folders() -> None:
    """Start a command: only its own folders are removed when it fails (``main`` may run
    several commands in one process)."""
    _CREATED.clear()


class Parser(argparse.ArgumentParser):
    """argparse with usage errors in one line: ``cosim run-ssp: argument --step: ...
    (cosim run-ssp --help)``, exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default: the value, ``off`` for a flag, or the
    help's own wording when it says what happens by default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (not action.option_strings or action.default is argparse.SUPPRESS
                or "default" in text.lower()):
            return text
        if action.nargs == 0:  # store_true / store_false
            return f"{text} (default: {'on' if action.default else 'off'})"
        if action.default is None:
            return text
        return text + " (default: %(default)s)"



def one_line_warnings(where: str) -> None:
    """Python warnings as one line ``cosim COMMAND: warning: ...`` (not the source line)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{where}: warning: {' '.join(str(message).split())}", file=file or sys.stderr)

    warnings.showwarning = show



def one_line(exc: BaseException) -> str:
    """An error message in one line (multi-line messages joined with '; ')."""
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    return "; ".join(lines) if lines else type(exc).__name__

