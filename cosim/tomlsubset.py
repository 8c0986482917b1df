"""A reader for the part of TOML that cell files use, for Python 3.10 (no ``tomllib``).

Why: the controller FMU's worker runs in any Python >= 3.10 with numpy and scipy
(the exported controller runs in the importing tool's Python) and reads a cell file at initialisation; ``tomllib`` arrived in 3.11. The
package itself (Python >= 3.11) always uses ``tomllib``; :func:`cosim.cell.load_raw`
falls back to this reader only where ``tomllib`` is missing.

Read: comments, ``[table]`` and ``[dotted.table]`` headers, ``key = value`` with bare
keys, basic strings (``"..."`` with the TOML escapes) and literal strings (``'...'``),
integers and floats (signs, exponents, underscores, ``inf``, ``nan``), booleans and
arrays of these (nested, over several lines, trailing comma, comments inside). Anything
else (inline tables, arrays of tables, dates, multi-line strings, quoted or dotted keys)
is refused with :class:`TomlSubsetError` naming the file and line, never guessed.
"""
from __future__ import annotations

import math
import re

__all__ = ["TomlSubsetError", "loads"]


class TomlSubsetError(ValueError):
    """Not TOML, or TOML outside the subset this reader supports (the message says where)."""


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_NUMBER = re.compile(r"[+-]?(?:inf|nan|[0-9][0-9_]*(?:\.[0-9][0-9_]*)?(?:[eE][+-]?[0-9][0-9_]*)?)")
_ESCAPES = {"b": "\b", "t": "\t", "n": "\n", "f": "\f", "r": "\r", '"': '"', "\\": "\\"}


class _Reader:
    def __init__(self, text: str, source: str):
        self.s, self.i, self.source = text, 0, source

    def fail(self, what: str) -> TomlSubsetError:
        line = self.s.count("\n", 0, self.i) + 1
        return TomlSubsetError(f"{self.source}, line {line}: {what} (this reader takes the TOML "
                               "subset of cell files; Python >= 3.11's tomllib reads all of TOML)")

    def skip(self, newlines: bool) -> None:
        """Blanks and comments (and line breaks if ``newlines``)."""
        while self.i < len(self.s):
            c = self.s[self.i]
            if c in " \t" or (newlines and c in "\r\n"):
                self.i += 1
            elif c == "#":
                end = self.s.find("\n", self.i)
                self.i = len(self.s) if end < 0 else end
            else:
                return

    def end_of_line(self) -> None:
        self.skip(newlines=False)
        if self.i < len(self.s) and self.s[self.i] not in "\r\n":
            raise self.fail(f"unexpected {self.s[self.i]!r} after a value")

    def key(self) -> str:
        m = _BARE_KEY.match(self.s, self.i)
        if not m:
            raise self.fail("expected a bare key")
        self.i = m.end()
        return m.group()

    def value(self):
        s, i = self.s, self.i
        if s.startswith('"""', i) or s.startswith("'''", i):
            raise self.fail("multi-line strings are not supported")
        c = s[i:i + 1]
        if c == '"':
            return self.basic_string()
        if c == "'":
            end = s.find("'", i + 1)
            if end < 0 or "\n" in s[i:end]:
                raise self.fail("unterminated literal string")
            self.i = end + 1
            return s[i + 1:end]
        if c == "[":
            return self.array()
        for word, v in (("true", True), ("false", False)):
            if s.startswith(word, i) and not _BARE_KEY.match(s, i + len(word)):
                self.i = i + len(word)
                return v
        m = _NUMBER.match(s, i)
        if not m or _BARE_KEY.match(s, m.end()) or s[m.end():m.end() + 1] in (":", "-"):
            raise self.fail(f"unsupported value starting {s[i:i + 12]!r}")
        self.i = m.end()
        text = m.group().replace("_", "")
        if text.lstrip("+-") in ("inf", "nan"):
            v = math.inf if "inf" in text else math.nan
            return -v if text.startswith("-") else v
        return float(text) if any(ch in text for ch in ".eE") else int(text)

    def basic_string(self) -> str:
        out, i, s = [], self.i + 1, self.s
        while True:
            if i >= len(s) or s[i] == "\n":
                raise self.fail("unterminated string")
            c = s[i]
            if c == '"':
                self.i = i + 1
                return "".join(out)
            if c == "\\":
                e = s[i + 1:i + 2]
                if e in _ESCAPES:
                    out.append(_ESCAPES[e])
                    i += 2
                    continue
                n = {"u": 4, "U": 8}.get(e)
                if n is None or not re.fullmatch(r"[0-9A-Fa-f]+", s[i + 2:i + 2 + n] or "-"):
                    raise self.fail(f"bad escape \\{e}")
                out.append(chr(int(s[i + 2:i + 2 + n], 16)))
                i += 2 + n
                continue
            out.append(c)
            i += 1

    def array(self) -> list:
        self.i += 1
        items = []
        while True:
            self.skip(newlines=True)
            if self.s[self.i:self.i + 1] == "]":
                self.i += 1
                return items
            if self.s[self.i:self.i + 1] == "{":
                raise self.fail("inline tables are not supported")
            items.append(self.value())
            self.skip(newlines=True)
            c = self.s[self.i:self.i + 1]
            if c == ",":
                self.i += 1
            elif c != "]":
                raise self.fail("expected ',' or ']' in an array")

    def document(self) -> dict:
        root: dict = {}
        table = root
        while True:
            self.skip(newlines=True)
            if self.i >= len(self.s):
                return root
            if self.s.startswith("[[", self.i):
                raise self.fail("arrays of tables are not supported")
            if self.s[self.i] == "[":
                self.i += 1
                table = root
                while True:
                    self.skip(newlines=False)
                    name = self.key()
                    table = table.setdefault(name, {})
                    if not isinstance(table, dict):
                        raise self.fail(f"{name!r} is a value, not a table")
                    self.skip(newlines=False)
                    if self.s[self.i:self.i + 1] == ".":
                        self.i += 1
                        continue
                    if self.s[self.i:self.i + 1] != "]":
                        raise self.fail("expected ']' closing a table header")
                    self.i += 1
                    break
                self.end_of_line()
                continue
            name = self.key()
            self.skip(newlines=False)
            if self.s[self.i:self.i + 1] != "=":
                raise self.fail(f"expected '=' after the key {name!r} (dotted or quoted keys are not supported)")
            self.i += 1
            self.skip(newlines=False)
            if name in table:
                raise self.fail(f"the key {name!r} is defined twice")
            if self.s[self.i:self.i + 1] == "{":
                raise self.fail("inline tables are not supported")
            table[name] = self.value()
            self.end_of_line()


def loads(text: str, source: str = "<string>") -> dict:
    """The document as a dict (the same one ``tomllib.loads`` gives, for the subset)."""
    return _Reader(text, source).document()
