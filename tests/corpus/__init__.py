"""Builders of bad FMUs and files for the hardening tests (tests/test_hardening_*.py).

Nothing here is a committed binary: every file is built by the tests (into pytest's
tmp_path), from the plant FMU, from the C source ``crashy.c`` (compiled with
:func:`cosim.build.compile_shared_library` against fmpy's FMI headers) or from scratch.

Every builder returns the path of the file it wrote; the docstring says what is wrong
and where (the entry, the line of modelDescription.xml) so that the tests can assert
that the error names exactly that.
"""
from __future__ import annotations

import shutil
import stat
import struct
import sys
import zipfile
from pathlib import Path

from cosim import build

HERE = Path(__file__).resolve().parent
PLATFORM2 = "linux64" if sys.platform.startswith("linux") else "darwin64"
EXT = ".dylib" if sys.platform == "darwin" else ".so"

# ---- the Crashy FMU (FMI 2.0 CS) ------------------------------------------------------
#: line numbers of modelDescription.xml the tests refer to
LINE_VAR_U = 8  # <ScalarVariable name="u" ...>

CRASHY_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Crashy" guid="{crashy-test-0001}" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Crashy" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="1"/>
  <ModelVariables>
    <ScalarVariable name="mode" valueReference="0" causality="parameter" variability="fixed"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fail_step" valueReference="1" causality="parameter" variability="fixed"><Real start="1e9"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="5" causality="output" variability="discrete" initial="exact"><Real start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""
assert 'name="u"' in CRASHY_MD.splitlines()[LINE_VAR_U - 1]

#: crashy modes (parameter ``mode``)
FINE, SEGFAULT, ABORT, HANG, NAN_OUT, INF_OUT, EXIT3, ABORT_MSG, SEGFAULT_INIT = range(9)

_SO_CACHE: dict[str, Path] = {}


def crashy_library(work: Path) -> Path:
    """Compile crashy.c once per test session (cached), return the shared library."""
    lib = _SO_CACHE.get("crashy")
    if lib is None or not lib.exists():
        work.mkdir(parents=True, exist_ok=True)
        lib = work / f"Crashy{EXT}"
        build.compile_shared_library([HERE / "crashy.c"], [build.fmi_include_dir(), HERE], lib)
        _SO_CACHE["crashy"] = lib
    return lib


def write_fmu(path: Path, members: dict[str, bytes | str | Path]) -> Path:
    """A zip with the given entries (bytes, text, or a file to copy)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            if isinstance(data, Path):
                data = data.read_bytes()
            z.writestr(name, data)
    return path


def crashy_fmu(dest: Path, md: str = CRASHY_MD, platform: str = PLATFORM2, name: str = "Crashy.fmu") -> Path:
    """The Crashy FMU (valid unless ``md`` or ``platform`` say otherwise)."""
    dest.mkdir(parents=True, exist_ok=True)
    lib = crashy_library(dest / "_build")
    ext = {"win64": ".dll", "win32": ".dll", "darwin64": ".dylib"}.get(platform, EXT)
    return write_fmu(dest / name, {"modelDescription.xml": md,
                                   f"binaries/{platform}/Crashy{ext}": lib})


def c_fmu(dest: Path, model_identifier: str, c_source: str, model_description: str) -> Path:
    """An FMI 2.0 FMU ``dest/<model_identifier>.fmu`` compiled from ``c_source`` (which may
    ``#include "fmi2_unsupported.inc"``) against fmpy's FMI headers."""
    import subprocess

    dest.mkdir(parents=True, exist_ok=True)
    src = dest / f"{model_identifier}.c"
    src.write_text(c_source)
    lib = dest / f"{model_identifier}{EXT}"
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", f"-I{build.fmi_include_dir()}", f"-I{HERE}",
                    str(src), "-o", str(lib), "-lm"], check=True)
    return write_fmu(dest / f"{model_identifier}.fmu", {
        "modelDescription.xml": model_description,
        f"binaries/{PLATFORM2}/{model_identifier}{EXT}": lib})


# ---- bad archives -------------------------------------------------------------------------
def corrupt_zip(dest: Path) -> Path:
    """Not a zip at all: text with an .fmu name."""
    p = dest / "corrupt.fmu"
    p.write_bytes(b"This is not an FMU, just some text that someone renamed.\n" * 20)
    return p


def truncated_zip(dest: Path, source: Path) -> Path:
    """A valid FMU cut to its first half (central directory missing)."""
    data = Path(source).read_bytes()
    p = dest / "truncated.fmu"
    p.write_bytes(data[: len(data) // 2])
    return p


def bad_crc(dest: Path) -> Path:
    """Entry ``resources/data.bin`` (stored, not compressed) has one flipped byte: the
    directory is fine, the CRC check fails on extraction."""
    p = dest / "badcrc.fmu"
    payload = bytes(range(256)) * 64
    with zipfile.ZipFile(p, "w", zipfile.ZIP_STORED) as z:
        z.writestr("modelDescription.xml", CRASHY_MD)
        z.writestr("resources/data.bin", payload)
    raw = bytearray(p.read_bytes())
    k = raw.find(payload[:64])
    raw[k + 100] ^= 0xFF
    p.write_bytes(bytes(raw))
    return p


def traversal(dest: Path, entry: str = "../evil.txt") -> Path:
    """A valid Crashy FMU plus an entry whose name climbs out of the folder."""
    p = crashy_fmu(dest, name="traversal.fmu")
    with zipfile.ZipFile(p, "a") as z:
        z.writestr(entry, "written outside the extraction folder\n")
    return p


def absolute(dest: Path, target: str) -> Path:
    """A valid Crashy FMU plus an entry with an absolute path ``target``. (Python's
    zipfile strips a leading '/' when writing, so the name is patched in the bytes.)"""
    p = crashy_fmu(dest, name="absolute.fmu")
    placeholder = "A" + target[1:]
    assert target.startswith("/")
    with zipfile.ZipFile(p, "a") as z:
        z.writestr(placeholder, "absolute\n")
    raw = p.read_bytes().replace(placeholder.encode(), target.encode())
    p.write_bytes(raw)
    return p


def symlink(dest: Path, entry: str = "resources/link", target: str = "/etc/passwd") -> Path:
    """A valid Crashy FMU plus a symbolic-link entry pointing to ``target``."""
    p = crashy_fmu(dest, name="symlink.fmu")
    zi = zipfile.ZipInfo(entry)
    zi.create_system = 3
    zi.external_attr = (stat.S_IFLNK | 0o777) << 16
    with zipfile.ZipFile(p, "a") as z:
        z.writestr(zi, target)
    return p


def declared_huge(dest: Path, entry: str = "resources/huge.bin", size: int = 2**30) -> Path:
    """An entry whose headers declare ``size`` uncompressed bytes (1 GiB) although it
    holds a few: the archive limit must refuse it from the header alone."""
    p = crashy_fmu(dest, name="huge.fmu")
    with zipfile.ZipFile(p, "a", zipfile.ZIP_STORED) as z:
        z.writestr(entry, b"x" * 16)
    raw = bytearray(p.read_bytes())
    name = entry.encode()
    # central directory header: signature PK\x01\x02, uncompressed size at offset 24
    i = raw.find(b"PK\x01\x02")  # first central directory header
    while i >= 0:
        n = struct.unpack_from("<H", raw, i + 28)[0]
        if raw[i + 46: i + 46 + n] == name:
            struct.pack_into("<I", raw, i + 24, size)
            break
        i = raw.find(b"PK\x01\x02", i + 4)
    p.write_bytes(bytes(raw))
    return p


def zip_bomb(dest: Path, entry: str = "resources/zeros.bin", size: int = 8 * 2**20) -> Path:
    """An entry of ``size`` zero bytes, deflated about 1000:1 (limit: 200:1)."""
    p = crashy_fmu(dest, name="bomb.fmu")
    with zipfile.ZipFile(p, "a", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        z.writestr(entry, b"\0" * size)
    return p


def many_members(dest: Path, n: int) -> Path:
    """A valid Crashy FMU plus ``n`` tiny resource files."""
    p = crashy_fmu(dest, name="many.fmu")
    with zipfile.ZipFile(p, "a") as z:
        for i in range(n):
            z.writestr(f"resources/f{i}.txt", "x")
    return p


def duplicate_entry(dest: Path, entry: str = "resources/a.txt") -> Path:
    p = crashy_fmu(dest, name="duplicate.fmu")
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate name
        with zipfile.ZipFile(p, "a") as z:
            z.writestr(entry, "one")
            z.writestr(entry, "two")
    return p


def other_platforms_only(dest: Path) -> Path:
    """The Crashy FMU with binaries for win64 and darwin64 only (and C sources)."""
    lib = crashy_library(dest / "_build")
    return write_fmu(dest / "otherplatforms.fmu", {
        "modelDescription.xml": CRASHY_MD,
        "binaries/win64/Crashy.dll": lib,
        "binaries/darwin64/Crashy.dylib": lib,
        "sources/crashy.c": HERE / "crashy.c"})


# ---- bad model descriptions -----------------------------------------------------------------
def with_md(dest: Path, md: str, name: str) -> Path:
    return crashy_fmu(dest, md=md, name=name)


def md_malformed() -> tuple[str, int]:
    """modelDescription.xml with an unclosed <ScalarVariable> for u: (text, line)."""
    md = CRASHY_MD.replace('<Real start="0"/></ScalarVariable>\n    <ScalarVariable name="x"',
                           '<Real start="0"/>\n    <ScalarVariable name="x"', 1)
    # the parser notices at the closing </ModelVariables>, where </ScalarVariable> is due
    line = md.splitlines().index("  </ModelVariables>") + 1
    return md, line


def md_schema_invalid() -> tuple[str, int]:
    """causality="inptu" on variable u: (text, line)."""
    md = CRASHY_MD.replace('name="u" valueReference="2" causality="input"',
                           'name="u" valueReference="2" causality="inptu"')
    return md, LINE_VAR_U


def md_version(version: str) -> str:
    return CRASHY_MD.replace('fmiVersion="2.0"', f'fmiVersion="{version}"')


def md_doctype() -> str:
    """A 'billion laughs' entity declaration in front of the model description."""
    head = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
            '<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">]>\n')
    return head + CRASHY_MD.split("\n", 1)[1].replace('modelName="Crashy"', 'modelName="&lol2;"')


def md_dangling_reference() -> tuple[str, int]:
    """ModelStructure lists an output index 9 (there are 6 variables): (text, line)."""
    md = CRASHY_MD.replace('<Unknown index="6" dependencies=""/>', '<Unknown index="9" dependencies=""/>')
    line = next(i for i, s in enumerate(md.splitlines(), 1) if 'index="9"' in s)
    return md, line


def no_model_description(dest: Path) -> Path:
    lib = crashy_library(dest / "_build")
    return write_fmu(dest / "nomd.fmu", {"model.xml": CRASHY_MD, f"binaries/{PLATFORM2}/Crashy{EXT}": lib})


def copy(src: Path, dest: Path) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dest)
    return dest


# ---- a small TOML writer (the tests write scenario and port-map files) ------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v != v:
            return "nan"
        if abs(v) == float("inf"):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} as TOML")


def _toml_key(k: str) -> str:
    import re
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _toml_value(k)


def toml_dumps(data: dict, _prefix: str = "") -> str:
    """TOML text of nested dicts: scalars and arrays first, then [tables], [[arrays of tables]]."""
    lines, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{_prefix}{_toml_key(k)}"
        out += f"\n[{name}]\n" + toml_dumps(v, name + ".")
    for k, v in arrays:
        name = f"{_prefix}{_toml_key(k)}"
        for item in v:
            out += f"\n[[{name}]]\n" + toml_dumps(item, name + ".")
    return out
