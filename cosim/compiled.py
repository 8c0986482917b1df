"""The controller stack compiled from its Python source (Cython's pure-Python mode).

The modules of :data:`MODULES` (the stack of Fig. 3: cell model, estimator, fault
observer, decision maker, LQ charger, current limiter, and the stack itself) are plain
Python and the only definition of the control laws; they run as they are. Next to each,
a ``.pxd`` file declares for Cython the C types of its classes' attributes and of the
per-tick methods' arguments and local variables (an "augmenting .pxd"). Compiled from the
same ``.py`` with these declarations, a Mode 1 tick of the stack costs about a tenth of
the interpreted one and gives the same doubles, bit for bit
(tests/test_control_stack_kernel.py runs every scenario both ways).

Build and load
    ``python -m cosim.compiled generate`` (needs Cython, in the ``test`` extra) writes
    the C source of each module into ``cosim/_compiled/`` (committed, shipped as package
    data: a machine with a C compiler needs neither Cython nor a build step). Each C file
    starts with the SHA-256 of all the stack's ``.py`` and ``.pxd`` files it was made
    from, and of its own C (so that an edit of the generated file is seen). On the first
    import of a stack module, the import hook (:func:`find_spec`, first on
    ``sys.meta_path`` from ``cosim/__init__.py``) checks that digest against the
    sources, compiles the C files with the system C compiler (``CC``) into the cache of
    :mod:`cosim.ccache` (once per machine, Python and source version: about a minute)
    and imports them in place of the ``.py`` files. Where that is not possible - no
    compiler or Python headers, a C file older than its source (then run ``generate``),
    ``COSIM_PURE_PYTHON=1`` in the environment when the stack is first imported - the
    ``.py`` files are imported: the same results, slower; :func:`unavailable_reason`
    says why. All or none: the compiled modules import each other's C types, so either
    every module of :data:`MODULES` is compiled in a process or none is.

Same doubles
    * C compiled with ``-O1 -ffp-contract=off -fno-fast-math -fno-builtin-pow``: no fused
      multiply-add, every operation rounded as Python rounds it, ``x ** 2`` by libm's
      ``pow`` as in CPython; Cython directives :data:`DIRECTIVES`: ``cdivision=False``
      (a division by zero raises ZeroDivisionError, with Cython's message), Python's
      semantics for ``min``/``max``/``abs`` and the comparisons with NaN.
    * ``math`` in a module whose ``.pxd`` says ``from libc cimport math`` is C's libm:
      the functions CPython's ``math`` calls, without its exceptions (``math.sqrt(-1.0)``
      is nan there, not ValueError): such a module tests an argument that can leave the
      domain itself, and has no ``math.inf`` / ``math.nan`` (``float("inf")``).
    * ``int(x)`` of a C double is C's truncation: the code checks for NaN first.
    * Module-level constants declared in a ``.pxd`` are C variables, not module
      attributes: declare only private ones (``_W0``), keep public ones Python.

How a law is changed, and how a state is added: see ``cosim/control/README.md``.
"""
from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import os
import re
import sys
import threading
from pathlib import Path

# hashlib, subprocess, sysconfig, tempfile and concurrent.futures are imported where they
# are used: cosim/__init__.py imports this module on the first import of any submodule

#: the compiled modules, in dependency order (each cimports only modules before it)
MODULES = ("cosim.typed", "cosim.control.cellmodel", "cosim.control.limits",
           "cosim.control.decision", "cosim.control.lq", "cosim.estimation.ekf",
           "cosim.estimation.fault_observer", "cosim.control.stack", "cosim.pack.charger")
#: Cython compiler directives of every module
DIRECTIVES = {"language_level": "3", "cdivision": "False", "boundscheck": "True",
              "wraparound": "True", "annotation_typing": "False", "auto_pickle": "False",
              "binding": "True", "emit_code_comments": "False"}
#: C compiler flags. -O1: half the compile time of -O2 (the first import on a machine
#: compiles ~150k lines of C) for a tick 3 % slower; no -Werror: a warning new in another
#: compiler must not cost the speed
CFLAGS = ("-O1", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-pow", "-fPIC",
          "-shared", "-w")
ENV_PURE = "COSIM_PURE_PYTHON"

_ROOT = Path(__file__).resolve().parent.parent  # the folder that holds the cosim package
C_DIR = _ROOT / "cosim" / "_compiled"
_HEADER = ("/* cosim.compiled: made from sources sha256={digest} by Cython {version}; "
           "the C below sha256={body} */\n")
_HEADER_RE = re.compile(rb"/\* cosim\.compiled: made from sources sha256=([0-9a-f]{64}) "
                        rb"by Cython (\S+); the C below sha256=([0-9a-f]{64}) \*/\n")

_lock = threading.RLock()
_decided = False
_libraries: dict[str, str] | None = None
_reason: str | None = None


# --- the sources ---------------------------------------------------------------------
def source(module: str, suffix: str = ".py") -> Path:
    """The ``.py`` (or ``.pxd``) file of a module of :data:`MODULES`."""
    return _ROOT.joinpath(*module.split(".")).with_suffix(suffix)


def c_source(module: str) -> Path:
    return C_DIR / f"{module}.c"


def sources_digest() -> str:
    """SHA-256 of every ``.py`` and ``.pxd`` of :data:`MODULES` and of the directives."""
    import hashlib

    h = hashlib.sha256(repr(sorted(DIRECTIVES.items())).encode())
    for name in MODULES:
        for suffix in (".py", ".pxd"):
            h.update(f"\0{name}{suffix}\0".encode())
            h.update(source(name, suffix).read_bytes())
    return h.hexdigest()


def recorded(module: str) -> dict | None:
    """What the header of the module's C file says: ``sources`` (digest), ``cython``
    (version) and ``intact`` (the C below the header is what was written). None: no file."""
    import hashlib

    try:
        data = c_source(module).read_bytes()
    except FileNotFoundError:
        return None
    m = _HEADER_RE.match(data)
    if m is None:
        return {"sources": "", "cython": "", "intact": False}
    body = data[m.end():]
    return {"sources": m.group(1).decode(), "cython": m.group(2).decode(),
            "intact": hashlib.sha256(body).hexdigest() == m.group(3).decode()}


def stale() -> list[str]:
    """The modules whose C file is missing, edited, or made from other sources."""
    digest = sources_digest()
    out = []
    for name in MODULES:
        r = recorded(name)
        if r is None or r["sources"] != digest or not r["intact"]:
            out.append(name)
    return out


def generate(modules=MODULES, out_dir: Path | None = None) -> list[Path]:
    """Write the C file of each module from its current sources into ``out_dir``
    (default :data:`C_DIR`); needs Cython."""
    import hashlib
    import subprocess
    import tempfile

    import Cython

    digest = sources_digest()
    directives = ",".join(f"{k}={v}" for k, v in DIRECTIVES.items())
    out_dir = C_DIR if out_dir is None else Path(out_dir)
    out_dir.mkdir(exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in modules:
            out = Path(tmp) / f"{name}.c"
            rel = source(name).relative_to(_ROOT).as_posix()
            # relative paths from the package's root: no path of this machine in the C
            cmd = [sys.executable, "-m", "cython", "-3", "-I", ".", "--directive",
                   directives, "-o", str(out), rel]
            proc = subprocess.run(cmd, cwd=_ROOT, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                raise RuntimeError(f"Cython failed on {rel}:\n{proc.stdout}{proc.stderr}")
            body = out.read_bytes()
            header = _HEADER.format(digest=digest, version=Cython.__version__,
                                    body=hashlib.sha256(body).hexdigest())
            target = out_dir / f"{name}.c"
            target.write_bytes(header.encode() + body)
            written.append(target)
    return written


# --- building and loading ----------------------------------------------------------------
def _cflags() -> list[str]:
    import sysconfig

    flags = [*CFLAGS, f"-I{sysconfig.get_paths()['include']}"]
    if sys.platform == "darwin":
        flags += ["-undefined", "dynamic_lookup"]
    return flags


def _disabled() -> bool:
    return os.environ.get(ENV_PURE, "") not in ("", "0")


def _build_all() -> dict[str, str]:
    import concurrent.futures

    from cosim import ccache

    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    flags = _cflags()

    def build(name):
        return str(ccache.build(c_source(name), name, flags,
                                f"the compiled controller stack ({name})", suffix=suffix))

    workers = max(1, min(len(MODULES), os.cpu_count() or 1))
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:  # cc runs outside the GIL
        return dict(zip(MODULES, pool.map(build, MODULES)))


def _decide() -> None:
    """Build the compiled modules (once per process) or record why not."""
    global _decided, _libraries, _reason
    with _lock:
        if _decided:
            return
        _decided = True
        try:
            if _disabled():
                raise _Unavailable(f"{ENV_PURE} is set")
            early = [n for n in MODULES if n in sys.modules]
            if early:
                raise _Unavailable(f"{', '.join(early)} were imported before the import hook "
                                   f"(cosim.compiled.find_spec)")
            old = stale()
            if old:
                raise _Unavailable(f"the C files of {', '.join(old)} in {C_DIR} are missing or "
                                   f"were made from other sources: run `python -m "
                                   f"cosim.compiled generate`")
            libraries = _build_all()
            _load_first(libraries)
        except _Unavailable as e:
            _reason = str(e)
            return
        except Exception as e:  # noqa: BLE001 - no compiler, no headers, a cache not writable...
            _reason = f"{type(e).__name__}: {e}"
            return
        _libraries = libraries


def _load_first(libraries: dict[str, str]) -> None:
    """Import the first module (every other imports it): if the libraries cannot be
    loaded here, this fails before any compiled module is in use."""
    name = MODULES[0]
    spec = _spec(name, libraries[name])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


def _spec(name: str, path: str):
    loader = importlib.machinery.ExtensionFileLoader(name, path)
    return importlib.util.spec_from_file_location(name, path, loader=loader)


class _Unavailable(Exception):
    pass


def find_spec(fullname: str, path=None, target=None):
    """The import hook (``cosim/__init__.py`` puts it first on ``sys.meta_path``): the
    compiled library of a module of :data:`MODULES`, or None (the ``.py`` file, by the
    next finder)."""
    if fullname not in MODULES:
        return None
    _decide()
    if _libraries is None:
        return None
    return _spec(fullname, _libraries[fullname])


def available() -> bool:
    """True if the stack is (or, imported now, will be) compiled in this process."""
    _decide()
    return _libraries is not None


def unavailable_reason() -> str | None:
    """Why the stack is not compiled in this process (None if it is)."""
    _decide()
    return _reason


def is_compiled(obj) -> bool:
    """True if the module (name, class or function's module) was imported compiled."""
    name = obj if isinstance(obj, str) else obj.__module__
    loader = getattr(sys.modules.get(name), "__loader__", None)
    return isinstance(loader, importlib.machinery.ExtensionFileLoader)


# --- the declarations ------------------------------------------------------------------
_CLASS_RE = re.compile(r"^cdef\s+class\s+(\w+)")
_FIELD_RE = re.compile(r"^\s+cdef\s+(?:(public|readonly)\s+)?(.+?)\s+"
                       r"([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s*(?:#.*)?$")


@functools.cache
def declared_fields(module: str) -> dict[str, dict[str, str]]:
    """{class: {attribute: visibility}} of the C attributes a module's ``.pxd`` declares
    (visibility "public", "readonly" or "" for private; ``__dict__`` left out)."""
    out: dict[str, dict[str, str]] = {}
    cls = None
    for line in source(module, ".pxd").read_text().splitlines():
        m = _CLASS_RE.match(line)
        if m:
            cls = out.setdefault(m.group(1), {})
            continue
        if not line.strip() or not line[0].isspace():
            cls = None if line.strip() and not line.startswith("#") else cls
            continue
        m = _FIELD_RE.match(line)
        if cls is None or m is None or "(self" in line or line.rstrip().endswith(":"):
            continue
        for name in re.split(r"\s*,\s*", m.group(3)):
            if not name.startswith("__"):
                cls[name] = m.group(1) or ""
    return out


@functools.cache
def _fields(cls: type) -> tuple[str, ...]:
    name = cls.__module__
    if name not in MODULES or not is_compiled(name):
        return ()
    return tuple(declared_fields(name).get(cls.__name__, ()))


def attributes(obj) -> dict:
    """Every attribute of ``obj``: its C fields (compiled) and its instance dict."""
    state = {}
    for cls in reversed(type(obj).__mro__):
        for name in _fields(cls):
            state[name] = getattr(obj, name)
    state.update(getattr(obj, "__dict__", None) or {})
    return state


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args == ["generate"]:
        for p in generate():
            print(p)
        return 0
    if args == ["check"]:
        old = stale()
        print("up to date" if not old else "out of date: " + ", ".join(old))
        if not old:
            print("compiled here" if available() else f"not compiled here: {unavailable_reason()}")
        return 1 if old else 0
    print("usage: python -m cosim.compiled generate | check", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
