"""Which files of the ``cosim`` package a module needs elsewhere: its import closure.

The controller FMU carries the Python modules its worker process runs
(:mod:`cosim.exchange.controller_worker`) so that it works where this package is not
installed. The list is derived from the code, never kept by hand:

* modules: every ``cosim`` module reachable from the start module through its
  ``import`` statements (read with :mod:`ast`, anywhere in the file: module level,
  in functions, in ``try``/``if`` blocks, absolute or relative), plus the
  ``__init__.py`` of every package on the way (Python runs them on import);
* package data: the files a bundled module may read next to itself, i.e. every
  file of a bundled package's folder that is not Python source, byte code or a
  compiled extension (a C source such as a kernel the module compiles on first use,
  ``handshake.c``), and every sub-folder of it that holds no Python file at all
  (``cosim/data/*.toml``). A folder with Python files is a package of its own and is
  bundled only if imported.

Compiled extensions (``*.so``, ``*.pyd``) are left out: they belong to the exporting
machine; their C sources travel and are compiled on the target (or the Python code
path runs). Imports built at run time from strings (``importlib.import_module(f"...")``)
are not followed; :func:`unresolved_imports` checks that a bundle is closed.
"""
from __future__ import annotations

import ast
import importlib.machinery
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Bundle", "import_closure", "module_imports", "unresolved_imports"]

PACKAGE = "cosim"
_PKG_DIR = Path(__file__).resolve().parents[1]
#: file kinds that are code or build products, not data a module reads
_NOT_DATA_SUFFIXES = (".py", ".pyc", ".pyo", *importlib.machinery.EXTENSION_SUFFIXES, ".so", ".pyd")
#: ``_models``: the model sources an installed package carries (:mod:`cosim.resources`),
#: inputs of ``cosim build``, not data a module reads next to itself
_NOT_DATA_DIRS = ("__pycache__", "_models")


def _module_file(name: str, root: Path) -> Path | None:
    """``cosim.a.b`` -> ``root/a/b.py`` or ``root/a/b/__init__.py`` (None if neither)."""
    parts = name.split(".")[1:]
    base = root.joinpath(*parts) if parts else root
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if parts and base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _is_package(name: str, root: Path) -> bool:
    f = _module_file(name, root)
    return f is not None and f.name == "__init__.py"


def module_imports(name: str, root: Path = _PKG_DIR, probe: Path | None = None) -> set[str]:
    """Names of the ``cosim`` modules that module ``name`` (a file under ``root``) imports:
    all import statements of its file; ``from X import Y`` gives X, and X.Y where Y is a
    module of the package under ``probe`` (default ``root``)."""
    probe = root if probe is None else probe
    path = _module_file(name, root)
    if path is None:
        raise ModuleNotFoundError(f"{name}: no such module under {root}")
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == PACKAGE)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != PACKAGE:
                continue
            found.add(target)
            for a in node.names:
                sub = f"{target}.{a.name}"
                if _module_file(sub, probe) is not None:
                    found.add(sub)
    return found


def _with_parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts) + 1)]


def import_closure(start: str, root: Path = _PKG_DIR) -> set[str]:
    """Every ``cosim`` module that importing ``start`` may import (see the module doc)."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        name = todo.pop()
        for n in _with_parents(name):
            if n in seen:
                continue
            if _module_file(n, root) is None:
                raise ModuleNotFoundError(f"{n} (imported on the way to {start}): no such module under {root}")
            seen.add(n)
            todo.extend(module_imports(n, root) - seen)
    return seen


def _data_files(folder: Path) -> list[Path]:
    """Data files of one package folder (the rule in the module doc)."""
    out = []
    for p in sorted(folder.iterdir()):
        if p.is_file() and not p.name.endswith(_NOT_DATA_SUFFIXES):
            out.append(p)
        elif p.is_dir() and p.name not in _NOT_DATA_DIRS and not any(p.rglob("*.py")):
            out.extend(f for f in sorted(p.rglob("*"))
                       if f.is_file() and not f.name.endswith(_NOT_DATA_SUFFIXES)
                       and not set(f.relative_to(p).parts) & set(_NOT_DATA_DIRS))
    return out


@dataclass(frozen=True)
class Bundle:
    """The files to ship for ``start``: paths relative to the folder holding ``cosim/``."""

    start: str
    modules: tuple[str, ...]
    files: tuple[Path, ...]   # relative, e.g. cosim/control/stack.py
    root: Path                # the package folder the files were found in

    @classmethod
    def of(cls, start: str, root: Path = _PKG_DIR) -> Bundle:
        root = Path(root)
        closure = import_closure(start, root)
        if "cosim.compiled" in closure:
            # the compiled stack is every module of MODULES or none (one digest covers
            # their sources), so a bundle that can compile it ships all of them
            from cosim.compiled import MODULES

            for m in MODULES:
                closure |= import_closure(m, root)
        modules = sorted(closure)
        files: set[Path] = set()
        for m in modules:
            f = _module_file(m, root)
            files.add(f)
            if f.name == "__init__.py":
                files.update(_data_files(f.parent))
        rel = tuple(sorted(Path(PACKAGE) / f.relative_to(root) for f in files))
        return cls(start, tuple(modules), rel, root)

    def copy_to(self, dest: Path) -> None:
        """Write the bundle under ``dest`` (``dest/cosim/...``)."""
        import shutil

        for rel in self.files:
            target = Path(dest) / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(self.root / rel.relative_to(PACKAGE), target)


def unresolved_imports(folder: Path, source: Path = _PKG_DIR) -> dict[str, set[str]]:
    """For a copied bundle (``folder/cosim/...``): module -> the ``cosim`` modules it
    imports that are not in the folder (``from cosim import x`` is a module import where
    ``x`` is a module of the package at ``source``). Empty when the bundle is closed."""
    root = Path(folder) / PACKAGE
    missing: dict[str, set[str]] = {}
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        name = ".".join([PACKAGE, *parts])
        gaps = {n for n in module_imports(name, root, probe=Path(source))
                for n in _with_parents(n) if _module_file(n, root) is None}
        if gaps:
            missing[name] = gaps
    return missing
