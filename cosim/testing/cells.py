"""The cell file a plant under test is checked against: given, beside the FMU, or
identified by ``cosim identify`` (:func:`cosim.identification.cell.identify`) and cached.

Order: the file given for every plant (``--cosim-cell``), else ``NAME_cell.toml`` beside
``NAME.fmu``, else an identification in co-simulation, cached on disk (pytest's cache
folder) under a key of what decides its outcome: the FMU's bytes, the port map's bytes
(its variables and [limits]), the package version and the source of the identification
code. A session identifies each plant once; a later session with the same key reads the
cached file (delete ``.pytest_cache`` or run ``pytest --cache-clear`` to identify anew).

Concurrent sessions (pytest-xdist workers) may both identify a plant: each writes into a
folder of its own and renames it into place; the first rename wins, the others use it.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["CellFile", "CellFiles", "identification_key"]


@dataclass(frozen=True)
class CellFile:
    """A plant's cell file: ``path``, where it came from (``source``: "--cosim-cell",
    "beside the FMU", "identified", "identified (cached)", "the project's cell data"), and
    the identification's warnings (``notes``)."""

    path: Path
    source: str
    notes: tuple[str, ...] = field(default=())


def _hash_file(h, path: Path) -> None:
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)


def _identification_code() -> list[Path]:
    """The source files the identification's outcome depends on: the package of the
    module that defines ``identify`` (its experiments, fits and cell-file writer live
    there), and the cell-file reader."""
    import inspect

    import cosim.cell
    from cosim.identification.cell import identify

    folder = Path(inspect.getsourcefile(identify)).parent
    return sorted(folder.glob("*.py")) + [Path(inspect.getsourcefile(cosim.cell))]


def identification_key(fmu: str | os.PathLike, pmap: str | os.PathLike) -> str:
    """Hex digest of the FMU file, the port-map file, the package version and the
    identification code: equal keys identify to the same cell file."""
    from cosim import __version__

    h = hashlib.sha256()
    for tag, path in (("fmu", Path(fmu)), ("map", Path(pmap))):
        h.update(f"\0{tag}\0".encode())
        _hash_file(h, path)
    h.update(f"\0cosim {__version__}\0".encode())
    for src in _identification_code():
        h.update(src.name.encode())
        _hash_file(h, src)
    return h.hexdigest()


class CellFiles:
    """The cell files of a session's plants: :meth:`get` resolves each plant's once.

    ``cache_dir``: where identified cell files are kept (None: ``scratch_dir`` only, for
    this session); ``given``: the cell file for every plant (``--cosim-cell``)."""

    def __init__(self, cache_dir: Path | None, scratch_dir: Path, given: Path | None = None):
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.scratch_dir = Path(scratch_dir)
        self.given = None if given is None else Path(given)
        self._done: dict[tuple[str, str], CellFile | BaseException] = {}
        #: (plant, cell file or error, seconds) of each identification or cache read
        self.resolved: list[tuple[str, CellFile | BaseException, float]] = []

    def get(self, name: str, fmu: Path, map_path: Path, beside: Path | None = None) -> CellFile:
        """The cell file of plant ``name`` (``fmu`` with its map ``map_path``; ``beside``:
        its own cell file, if any). An identification that failed fails again at once
        (the same error) for the rest of the session."""
        if self.given is not None:
            return CellFile(self.given, "--cosim-cell")
        if beside is not None:
            return CellFile(Path(beside), "beside the FMU")
        key = (str(Path(fmu).resolve()), str(Path(map_path).resolve()))
        if key not in self._done:
            t0 = time.perf_counter()
            try:
                self._done[key] = self._identified(name, Path(fmu), Path(map_path))
            except Exception as e:  # noqa: BLE001 - kept: every later test of this plant reports it
                self._done[key] = e
            self.resolved.append((name, self._done[key], time.perf_counter() - t0))
        got = self._done[key]
        if isinstance(got, BaseException):
            raise got
        return got

    def _identified(self, name: str, fmu: Path, map_path: Path) -> CellFile:
        digest = identification_key(fmu, map_path)
        root = self.cache_dir if self.cache_dir is not None else self.scratch_dir
        final = root / f"{name}-{digest[:20]}"
        if (final / "cell.toml").is_file():
            return CellFile(final / "cell.toml", "identified (cached)", _notes(final))
        root.mkdir(parents=True, exist_ok=True)
        work = root / f".{final.name}.{os.getpid()}"
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir()
        try:
            notes = _identify(name, fmu, map_path, work, digest)
            try:
                os.replace(work, final)
            except OSError:  # another session renamed its folder into place first
                if not (final / "cell.toml").is_file():
                    raise
        finally:
            shutil.rmtree(work, ignore_errors=True)
        return CellFile(final / "cell.toml", "identified", notes)


def _identify(name: str, fmu: Path, map_path: Path, folder: Path, digest: str) -> tuple[str, ...]:
    from cosim.identification.cell import identify

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ident = identify(fmu, map_path, folder / "cell.toml")
        except Exception as e:  # a bad FMU or map, a plant that does not respond: say which
            raise RuntimeError(f"{name}: cosim identify failed for {fmu} (map {map_path}): "
                               f"{type(e).__name__}: {e}") from e
    notes = tuple(dict.fromkeys([str(w.message) for w in caught] + list(ident.warnings)))
    (folder / "identify.json").write_text(json.dumps(
        {"plant": name, "fmu": str(fmu), "map": str(map_path), "key": digest,
         "summary": ident.summary(), "notes": list(notes)}, indent=2, default=str) + "\n")
    return notes


def _notes(folder: Path) -> tuple[str, ...]:
    try:
        return tuple(json.loads((folder / "identify.json").read_text())["notes"])
    except (OSError, ValueError, KeyError):
        return ()
