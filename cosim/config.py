"""Typed schema checks for hand-written TOML files (scenario, port-map, sweep files).

A file is checked against a schema made of small spec objects; the first problem
raises :class:`ConfigError`, whose message names the **file**, the **key** (a dotted
path such as ``plant.soc0`` or ``events[2].time_s``), what was **expected** and the
**allowed range**::

    scenario.toml: plant.soc0 = 1.5 is out of range; allowed: 0 <= soc0 <= 1
    scenario.toml: unknown key 'plant.socc'; allowed keys in [plant]: fmu, soc0, T0_K (did you mean 'soc0'?)
    scenario.toml: system.step_s must be a number, got the string '1 s'
    scenario.toml: line 4, column 9: not valid TOML (Invalid value)

Usage::

    from cosim.config import Table, Number, Integer, String, Boolean, Array, Map, load_toml

    SCHEMA = Table({
        "system": Table({"step_s": Number(gt=0, unit="s", required=True),
                         "method": String(choices=("gauss-seidel", "jacobi"), default="gauss-seidel")}),
        "plant": Table({"soc0": Number(min=0, max=1, default=0.5)}),
        "events": Array(Table({"time_s": Number(min=0, required=True),
                               "target": String(pattern=r"[^.]+\\..+", required=True),
                               "value": Number(required=True)})),
        "start": Map(Number()),             # free keys, typed values
    })
    data = load_toml("scenario.toml", SCHEMA)   # a plain dict, defaults filled in

``check(data, SCHEMA, file=...)`` does the same on a dict already parsed (e.g. a table
of a bigger file; ``key=`` then gives the prefix of the key paths). A spec's
``default`` is filled in when the key is absent; ``required=True`` makes absence an
error; ``None`` is never a TOML value, so an absent optional key without default is
simply left out of the result. Numbers are never booleans (TOML ``true`` is not 1),
integers are not silently taken from floats, every number must be finite.

For checks that involve several keys (e.g. ``t_end_s`` a multiple of ``step_s``) raise
``ConfigError.at(file, key, message, allowed=...)`` from the caller: the same message
format.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import difflib
import math
import os
import re
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["ConfigError", "Spec", "Number", "Integer", "Boolean", "String", "Array", "Table",
           "Map", "AnyOf", "check", "load_toml", "suggest", "MISSING"]


def suggest(name: str, candidates, n: int = 1) -> list[str]:
    """Close matches of ``name`` among ``candidates`` (case-insensitive first), for
    "did you mean ...?" hints."""
    cands = list(candidates)
    exact = [c for c in cands if c.lower() == name.lower() and c != name]
    if exact:
        return exact[:n]
    low = {c.lower(): c for c in cands}
    return [low[m] for m in difflib.get_close_matches(name.lower(), list(low), n=n, cutoff=0.6)]


class _Missing:
    def __repr__(self):
        return "MISSING"


MISSING: Any = _Missing()


class ConfigError(ValueError):
    """A configuration value that cannot be used.

    Attributes: ``file`` (path or label), ``key`` (dotted key path, "" for the whole
    file), ``expected`` (what the value must be, e.g. "a number"), ``allowed`` (the
    allowed range or choices as text, or None), ``line`` (TOML syntax errors).
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None,
                 expected: str | None = None, allowed: str | None = None,
                 line: int | None = None):
        super().__init__(message)
        self.file = file
        self.key = key
        self.expected = expected
        self.allowed = allowed
        self.line = line

    @classmethod
    def at(cls, file, key: str, message: str, *, expected: str | None = None,
           allowed: str | None = None) -> "ConfigError":
        """An error about ``key`` of ``file``: "FILE: KEY MESSAGE[; allowed: ALLOWED]"."""
        where = f"{file}: " if file else ""
        text = f"{where}{key} {message}" if key else f"{where}{message}"
        if allowed:
            text += f"; allowed: {allowed}"
        return cls(text, file=None if file is None else str(file), key=key, expected=expected,
                   allowed=allowed)


def _describe(value) -> str:
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, int):
        return f"the integer {value}"
    if isinstance(value, float):
        return f"the number {value!r}"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "an array"
    return f"{type(value).__name__} {value!r}"


def _fmt(x) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x) if isinstance(x, float) else str(x)


class _Ctx:
    __slots__ = ("file",)

    def __init__(self, file):
        self.file = None if file is None else str(file)

    def error(self, key, message, *, expected=None, allowed=None):
        return ConfigError.at(self.file, key, message, expected=expected, allowed=allowed)


def _join(key: str, sub: str) -> str:
    return f"{key}.{sub}" if key else sub


def _leaf(key: str) -> str:
    return key.rsplit(".", 1)[-1] if key else "value"


class Spec(ABC):
    """Base of the value specs. ``default``: filled in when absent; ``required``:
    absence is an error; ``doc``: a description (for generated documentation)."""

    expected = "a value"

    def __init__(self, *, default: Any = MISSING, required: bool = False, doc: str = "",
                 check: Callable[[Any], str | None] | None = None):
        self.default = default
        self.required = required
        self.doc = doc
        self.extra_check = check

    def allowed(self, key: str) -> str | None:
        return None

    @abstractmethod
    def convert(self, value, key: str, ctx: _Ctx):
        """Checked and converted ``value`` of ``key`` (raises ConfigError)."""

    def __call__(self, value, key: str, ctx: _Ctx):
        out = self.convert(value, key, ctx)
        if self.extra_check is not None:
            problem = self.extra_check(out)
            if problem:
                raise ctx.error(key, f"= {_show(value)} {problem}", expected=self.expected,
                                allowed=self.allowed(key))
        return out

    def type_error(self, value, key, ctx):
        return ctx.error(key, f"must be {self.expected}, got {_describe(value)}",
                         expected=self.expected, allowed=self.allowed(key))


def _show(value) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return _fmt(value)
    if isinstance(value, (Mapping, list, tuple)):
        return _describe(value)
    return str(value)


class Number(Spec):
    """A finite real number (TOML integer or float; not a boolean), returned as float.

    ``min``/``max``: inclusive bounds; ``gt``/``lt``: exclusive bounds; ``unit``: shown
    in messages ("[s]").
    """

    expected = "a number"

    def __init__(self, *, min: float | None = None, max: float | None = None,
                 gt: float | None = None, lt: float | None = None, unit: str | None = None,
                 **kw):
        super().__init__(**kw)
        self.min, self.max, self.gt, self.lt, self.unit = min, max, gt, lt, unit

    def allowed(self, key: str) -> str | None:
        name = _leaf(key)
        lo = f"{_fmt(self.min)} <= " if self.min is not None else (
            f"{_fmt(self.gt)} < " if self.gt is not None else "")
        hi = f" <= {_fmt(self.max)}" if self.max is not None else (
            f" < {_fmt(self.lt)}" if self.lt is not None else "")
        if not lo and not hi:
            return f"any finite {self.expected[2:]}" + (f" [{self.unit}]" if self.unit else "")
        return f"{lo}{name}{hi}" + (f" [{self.unit}]" if self.unit else "")

    def _accept(self, value):
        return isinstance(value, (int, float)) and not isinstance(value, bool)

    def convert(self, value, key, ctx):
        if not self._accept(value):
            raise self.type_error(value, key, ctx)
        x = float(value) if not isinstance(self, Integer) else value
        if isinstance(x, float) and not math.isfinite(x):
            raise ctx.error(key, f"= {_show(value)} is not a finite number",
                            expected=self.expected, allowed=self.allowed(key))
        if ((self.min is not None and x < self.min) or (self.max is not None and x > self.max)
                or (self.gt is not None and not x > self.gt) or (self.lt is not None and not x < self.lt)):
            raise ctx.error(key, f"= {_show(value)} is out of range", expected=self.expected,
                            allowed=self.allowed(key))
        return x


class Integer(Number):
    """A TOML integer (a float such as ``1.0`` is refused), with optional bounds."""

    expected = "an integer"

    def _accept(self, value):
        return isinstance(value, int) and not isinstance(value, bool)


class Boolean(Spec):
    expected = "true or false"

    def allowed(self, key):
        return "true, false"

    def convert(self, value, key, ctx):
        if not isinstance(value, bool):
            raise self.type_error(value, key, ctx)
        return value


class String(Spec):
    """A string; ``choices``: the allowed values; ``pattern``: a regular expression the
    whole string must match (``pattern_doc`` describes it in messages)."""

    expected = "a string"

    def __init__(self, *, choices: Sequence[str] | None = None, pattern: str | None = None,
                 pattern_doc: str | None = None, nonempty: bool = True, **kw):
        super().__init__(**kw)
        self.choices = None if choices is None else tuple(choices)
        self.pattern = None if pattern is None else re.compile(pattern)
        self.pattern_doc = pattern_doc
        self.nonempty = nonempty

    def allowed(self, key):
        if self.choices is not None:
            return ", ".join(repr(c) for c in self.choices)
        if self.pattern is not None:
            return self.pattern_doc or f"a string matching {self.pattern.pattern!r}"
        return "a non-empty string" if self.nonempty else None

    def convert(self, value, key, ctx):
        if not isinstance(value, str):
            raise self.type_error(value, key, ctx)
        if self.choices is not None and value not in self.choices:
            close = suggest(value, self.choices)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ctx.error(key, f"= {value!r} is not one of the choices{hint}",
                            expected=self.expected, allowed=self.allowed(key))
        if self.nonempty and not value:
            raise ctx.error(key, "must not be empty", expected=self.expected, allowed=self.allowed(key))
        if self.pattern is not None and not self.pattern.fullmatch(value):
            raise ctx.error(key, f"= {value!r} has not the expected form", expected=self.expected,
                            allowed=self.allowed(key))
        return value


class Array(Spec):
    """A TOML array (or array of tables) whose items all follow ``item``."""

    def __init__(self, item: Spec, *, min_len: int = 0, max_len: int | None = None, **kw):
        kw.setdefault("default", [])
        super().__init__(**kw)
        self.item, self.min_len, self.max_len = item, min_len, max_len

    @property
    def expected(self):
        return "an array of tables" if isinstance(self.item, Table) else f"an array of {self.item.expected[2:] if self.item.expected.startswith(('a ', 'an ')) else self.item.expected}s"

    def allowed(self, key):
        if self.max_len is not None:
            return f"{self.min_len} to {self.max_len} items"
        return f"at least {self.min_len} item(s)" if self.min_len else None

    def convert(self, value, key, ctx):
        if not isinstance(value, (list, tuple)):
            raise self.type_error(value, key, ctx)
        n = len(value)
        if n < self.min_len or (self.max_len is not None and n > self.max_len):
            raise ctx.error(key, f"has {n} item(s)", expected=self.expected, allowed=self.allowed(key))
        return [self.item(v, f"{key}[{i}]", ctx) for i, v in enumerate(value)]


class Table(Spec):
    """A TOML table with known keys (``fields``: key -> spec). Unknown keys are an error
    unless ``extra`` is a spec for their values. ``Table`` defaults to an empty table."""

    expected = "a table"

    def __init__(self, fields: Mapping[str, Spec], *, extra: Spec | None = None, **kw):
        kw.setdefault("default", {})
        super().__init__(**kw)
        self.fields = dict(fields)
        self.extra = extra

    def convert(self, value, key, ctx):
        if not isinstance(value, Mapping):
            raise self.type_error(value, key, ctx)
        out: dict[str, Any] = {}
        for k, v in value.items():
            spec = self.fields.get(k)
            if spec is None:
                if self.extra is None:
                    raise _unknown(ctx, key, k, self.fields)
                out[k] = self.extra(v, _join(key, k), ctx)
            else:
                out[k] = spec(v, _join(key, k), ctx)
        for k, spec in self.fields.items():
            if k in out:
                continue
            if spec.required:
                raise ctx.error(_join(key, k), f"is required{(' (' + spec.doc + ')') if spec.doc else ''}",
                                expected=spec.expected, allowed=spec.allowed(_join(key, k)))
            if spec.default is not MISSING:
                d = spec.default
                out[k] = (_fill_defaults(spec, _join(key, k), ctx) if isinstance(spec, Table)
                          else (list(d) if isinstance(d, list) else d))
        return out


def _fill_defaults(spec: "Table", key, ctx):
    return spec.convert(spec.default if isinstance(spec.default, Mapping) else {}, key, ctx)


def _unknown(ctx, key, k, fields):
    where = f"[{key}]" if key else "the top level"
    close = suggest(k, fields)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    allowed = ", ".join(fields) if fields else "none"
    return ConfigError(f"{ctx.file + ': ' if ctx.file else ''}unknown key {_join(key, k)!r}{hint}; "
                       f"allowed keys in {where}: {allowed}",
                       file=ctx.file, key=_join(key, k), expected="a known key", allowed=allowed)


class Map(Spec):
    """A table with free keys (names chosen by the user) and typed values; ``key_pattern``
    restricts the keys."""

    expected = "a table"

    def __init__(self, value: Spec, *, key_pattern: str | None = None,
                 key_doc: str | None = None, **kw):
        kw.setdefault("default", {})
        super().__init__(**kw)
        self.value = value
        self.key_pattern = None if key_pattern is None else re.compile(key_pattern)
        self.key_doc = key_doc

    def convert(self, value, key, ctx):
        if not isinstance(value, Mapping):
            raise self.type_error(value, key, ctx)
        out = {}
        for k, v in value.items():
            if self.key_pattern is not None and not self.key_pattern.fullmatch(k):
                raise ctx.error(_join(key, k), "is not an allowed key name", expected="a key name",
                                allowed=self.key_doc or f"names matching {self.key_pattern.pattern!r}")
            out[k] = self.value(v, _join(key, k), ctx)
        return out


class AnyOf(Spec):
    """The first of ``specs`` that accepts the value (e.g. a number or a boolean)."""

    def __init__(self, *specs: Spec, **kw):
        super().__init__(**kw)
        self.specs = specs

    @property
    def expected(self):
        return " or ".join(s.expected for s in self.specs)

    def allowed(self, key):
        parts = [a for a in (s.allowed(key) for s in self.specs) if a]
        return "; or ".join(parts) if parts else None

    def convert(self, value, key, ctx):
        errors = []
        for s in self.specs:
            try:
                return s(value, key, ctx)
            except ConfigError as e:
                errors.append(e)
        # a value of the right type but out of range: report that spec's error
        for s, e in zip(self.specs, errors):
            if e.expected == s.expected and "must be" not in str(e):
                raise e
        raise self.type_error(value, key, ctx)


def check(data: Mapping[str, Any], schema: Spec, *, file: str | os.PathLike | None = None,
          key: str = "") -> Any:
    """Check ``data`` against ``schema``; returns the checked data with defaults filled.
    Raises :class:`ConfigError` naming ``file`` and the key."""
    return schema(data, key, _Ctx(file))


def load_toml(path: str | os.PathLike, schema: Spec | None = None) -> Any:
    """Read a TOML file (UTF-8) and check it against ``schema`` (if given). A missing
    file, undecodable bytes and TOML syntax errors are :class:`ConfigError` naming the
    file (and the line/column for syntax errors)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file", file=str(p), key="") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a folder, not a TOML file", file=str(p), key="") from None
    except UnicodeDecodeError as e:
        line = p.read_bytes()[: e.start].count(b"\n") + 1
        raise ConfigError(f"{p}: line {line}: not UTF-8 text ({e.reason})", file=str(p), key="",
                          line=line) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line = int(m.group(1)) if m else None
        reason = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg)
        where = f"line {m.group(1)}, column {m.group(2)}: " if m else ""
        raise ConfigError(f"{p}: {where}not valid TOML ({reason})", file=str(p), key="",
                          line=line) from None
    return data if schema is None else check(data, schema, file=p)
