"""TOML sweep specs for ``cosim sweep SPEC``.

Example, a spec in ``examples/`` of a checkout (every table but ``[sweep]`` is optional;
``examples/charge_mc.toml`` is a smaller one, run by the README)::

    [sweep]
    function = "cosim.sweep.runs:charge_run"   # package.module:function (required)
    name = "charge-mc"                         # label, default the function's name
    seed = 1                                   # sweep seed (default 0)
    samples = 100                              # samples per grid point (needed with [random])
    out = "../out/sweeps/charge-mc"            # output folder (default out/sweeps/NAME)
    workers = 2                                # local worker processes (default: cores)
    # scheduler = "tcp://10.0.0.5:8786"        # or a Dask scheduler (not with workers)
    retry_failed = true                        # rerun failed runs on a rerun (default true)

    [fmus]                                     # FMUs sent to the workers, name = path
    "Battery.fmu" = "../fmus/Battery.fmu"      # default: the project's plant FMUs

    [fixed]                                    # constants
    soc0 = 0.6

    [grid]                                     # axes: every combination is run
    c_rate = [1.0, 2.0]

    [random]                                   # drawn `samples` times per grid point
    R0_scale = {dist = "uniform", low = 0.9, high = 1.1}
    capacity_scale = {dist = "normal", mean = 1.0, std = 0.03, low = 0.9, high = 1.1}
    T_ambient_K = {dist = "choice", values = [288.15, 298.15, 308.15]}
    noise_seed = {dist = "seed"}

Relative paths (``out``, ``[fmus]``) are relative to the spec file's folder. Command-line
options override ``out``, ``workers`` and ``scheduler``. Errors name the file, the key
and what is allowed (:class:`SpecError`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .space import DISTRIBUTIONS, Space

__all__ = ["SpecError", "SweepSpec", "load_spec", "parse_spec"]


class SpecError(ValueError):
    """An invalid sweep spec; the message names the file and the key."""


_SWEEP_KEYS = {"function": str, "name": str, "seed": int, "samples": int, "out": str,
               "workers": int, "scheduler": str, "retry_failed": bool}
_TABLES = ("sweep", "fmus", "fixed", "grid", "random")
_SCALAR = (bool, int, float, str)


@dataclass
class SweepSpec:
    """A loaded spec: the :class:`~cosim.sweep.Sweep` and how to run it."""

    sweep: Any
    out: Path | None
    workers: int | None
    scheduler: str | None
    retry_failed: bool
    path: Path | None


def _toml():
    try:
        import tomllib
    except ImportError:  # Python 3.10
        try:
            import tomli as tomllib
        except ImportError as e:
            raise SpecError("reading TOML on Python 3.10 needs the 'tomli' package "
                            "(pip install tomli)") from e
    return tomllib


def _type_name(t) -> str:
    return {str: "a string", int: "an integer", bool: "true or false", float: "a number"}[t]


def load_spec(path) -> SweepSpec:
    """Read and validate a TOML sweep spec."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SpecError(f"{path}: cannot read the sweep spec: {e}") from e
    try:
        data = _toml().loads(text)
    except ValueError as e:  # tomllib.TOMLDecodeError is a ValueError
        raise SpecError(f"{path}: not valid TOML: {e}") from e
    return parse_spec(data, path)


def parse_spec(data: dict, path: Path | None = None) -> SweepSpec:
    """Validate a parsed spec (``path`` names the file in errors and anchors paths)."""
    from .engine import Sweep, SweepError, UnknownParameterError, project_fmus

    where = str(path) if path is not None else "<spec>"
    base = path.parent if path is not None else Path.cwd()

    def err(msg):
        return SpecError(f"{where}: {msg}")

    bad = sorted(set(data) - set(_TABLES))
    if bad:
        raise err(f"unknown table(s) {bad}; allowed: {', '.join('[' + t + ']' for t in _TABLES)}")
    for t in _TABLES:
        if t in data and not isinstance(data[t], dict):
            raise err(f"{t!r} must be a table [{t}], got {type(data[t]).__name__}")
    sw = data.get("sweep")
    if sw is None:
        raise err("missing table [sweep] (with at least function = \"package.module:function\")")
    bad = sorted(set(sw) - set(_SWEEP_KEYS))
    if bad:
        raise err(f"[sweep] unknown key(s) {bad}; allowed: {', '.join(_SWEEP_KEYS)}")
    for k, t in _SWEEP_KEYS.items():
        if k in sw:
            v = sw[k]
            ok = isinstance(v, t) and not (t is int and isinstance(v, bool))
            if not ok:
                raise err(f"[sweep] {k} must be {_type_name(t)}, got {v!r}")
    if "function" not in sw:
        raise err("[sweep] function is required (\"package.module:function\")")
    for k in ("samples", "workers"):
        if k in sw and sw[k] < 1:
            raise err(f"[sweep] {k} must be >= 1, got {sw[k]}")
    if sw.get("seed", 0) < 0:
        raise err(f"[sweep] seed must be >= 0, got {sw['seed']}")
    if "workers" in sw and "scheduler" in sw:
        raise err("[sweep] give workers (local processes) or scheduler (Dask), not both")

    space: dict[str, Any] = {}
    owner: dict[str, str] = {}

    def claim(name, table):
        if name in owner:
            raise err(f"parameter {name!r} is in both [{owner[name]}] and [{table}]")
        owner[name] = table

    for name, v in data.get("fixed", {}).items():
        claim(name, "fixed")
        if not isinstance(v, _SCALAR):
            raise err(f"[fixed] {name} must be a number, string or boolean, got {v!r}")
        space[name] = v
    for name, v in data.get("grid", {}).items():
        claim(name, "grid")
        if not isinstance(v, list) or not v:
            raise err(f"[grid] {name} must be a non-empty array of values, e.g. [1.0, 2.0], got {v!r}")
        if not all(isinstance(x, _SCALAR) for x in v):
            raise err(f"[grid] {name}: values must be numbers, strings or booleans, got {v!r}")
        space[name] = v
    for name, v in data.get("random", {}).items():
        claim(name, "random")
        if not isinstance(v, dict) or "dist" not in v:
            raise err(f"[random] {name} must be a table with dist = one of "
                      f"{', '.join(DISTRIBUTIONS)}, e.g. {{dist = \"uniform\", low = 0.9, high = 1.1}}")
        kind = v["dist"]
        cls = DISTRIBUTIONS.get(kind)
        if cls is None:
            raise err(f"[random] {name}: unknown dist {kind!r}; allowed: {', '.join(DISTRIBUTIONS)}")
        args = {k: x for k, x in v.items() if k != "dist"}
        bad = sorted(set(args) - set(cls.keys))
        missing = sorted(k for k, req in cls.keys.items() if req and k not in args)
        if bad or missing:
            allowed = ", ".join(cls.keys) or "none"
            raise err(f"[random] {name}: dist {kind!r} " +
                      (f"does not take {bad}" if bad else f"needs {missing}") +
                      f"; its keys: {allowed}")
        try:
            space[name] = cls(**args)
        except (TypeError, ValueError) as e:
            raise err(f"[random] {name}: {e}") from None

    if data.get("random") and "samples" not in sw:
        raise err("[sweep] samples is required with [random] (samples per grid point)")
    if not space:
        raise err("no parameters: give a [grid], [random] or [fixed] table")
    try:
        sp = Space(space, sw.get("samples"))
    except (TypeError, ValueError) as e:
        raise err(str(e)) from None

    fm = data.get("fmus")
    if fm is None:
        fmus = project_fmus()
    else:
        fmus = {}
        for name, p in fm.items():
            if not isinstance(p, str):
                raise err(f"[fmus] {name!r} must be a path string, got {p!r}")
            q = Path(p) if Path(p).is_absolute() else base / p
            if not q.is_file():
                raise err(f"[fmus] {name!r}: no file at {q}")
            fmus[name] = q
    try:
        sweep = Sweep(sw["function"], sp, seed=sw.get("seed", 0), name=sw.get("name"), fmus=fmus)
    except UnknownParameterError as e:
        raise err(f"[{owner[e.names[0]]}] {e}") from None
    except SweepError as e:
        raise err(f"[sweep] function: {e}") from None
    out = None
    if "out" in sw:
        out = Path(sw["out"]) if Path(sw["out"]).is_absolute() else base / sw["out"]
    return SweepSpec(sweep, out, sw.get("workers"), sw.get("scheduler"),
                     sw.get("retry_failed", True), path)
