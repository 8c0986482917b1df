"""Safe handling of FMU archives from other tools: checks before extraction and loading.

An FMU is a zip archive written by some other tool, or by hand. Before a byte is
extracted or a library loaded, :func:`check_archive` reads the central directory and
refuses (with :class:`FmuArchiveError`, naming the FMU file and the offending entry):

* a file that is not a zip archive, or a truncated/corrupt one;
* entry names that are absolute (``/etc/x``, ``C:x``), contain ``..`` components,
  backslashes or NUL characters, or appear twice;
* symbolic links and other special files (zip external attributes), encrypted entries,
  unknown compression methods;
* more than ``max_members`` entries, a member larger than ``max_member_bytes``, a total
  uncompressed size above ``max_total_bytes``, or a member compressed more than
  ``max_ratio`` : 1 (zip bombs) - all from the sizes the archive declares, before any
  decompression; extraction never writes more than the declared sizes (zipfile stops
  there and checks the CRC).

:func:`safe_extract` then writes every member below the destination folder only
(each target path is resolved and checked; files are created exclusively, without
following links). :func:`read_model_description` checks ``modelDescription.xml``: it
must exist, be well-formed XML without DTD/entities (line and column of a syntax
error), declare a supported FMI version (2.0 or 3.x) and conform to the FMI XML schema
(the line, the element and, inside a variable, the variable's name); only then is it
parsed by fmpy. :func:`check_binary` names the shared library this platform needs and,
if it is missing, lists the platforms the FMU has binaries for.
:func:`require_variables` checks that variables an application needs exist (with a
close match when one is misspelt).

:func:`verify_data` reads every member against the CRC-32 the archive declares (a
damaged download, an altered binary), naming the member.

:class:`cosim.fmu.FmuBlock` uses all of these (the CRCs as it extracts); they are also
usable alone: ``check_fmu("Foreign.fmu")`` runs them all before a study.
"""
from __future__ import annotations

import os
import re
import stat
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

from ..config import suggest

__all__ = ["ArchiveLimits", "DEFAULT_LIMITS", "FmuArchiveError", "FmuInfo", "check_archive",
           "safe_extract", "read_model_description", "check_binary", "binary_platforms",
           "require_variables", "check_fmu", "verify_data"]

MD_NAME = "modelDescription.xml"


@dataclass(frozen=True)
class ArchiveLimits:
    """Limits against zip bombs and absurd archives (sizes as the archive declares them).

    ``max_ratio`` applies to members of at least ``ratio_min_bytes`` uncompressed bytes
    (small, very regular files such as XML legitimately compress 20-50:1).
    """

    max_members: int = 10_000
    max_total_bytes: int = 512 * 2**20
    max_member_bytes: int = 256 * 2**20
    max_ratio: float = 200.0
    ratio_min_bytes: int = 2**20
    max_xml_bytes: int = 64 * 2**20


DEFAULT_LIMITS = ArchiveLimits()


class FmuArchiveError(ValueError):
    """A bad FMU file. ``path``: the FMU; ``entry``: the archive entry concerned (or
    None); ``line``/``element``: position in modelDescription.xml (or None)."""

    def __init__(self, message: str, *, path: str, entry: str | None = None,
                 line: int | None = None, element: str | None = None):
        super().__init__(message)
        self.path = path
        self.entry = entry
        self.line = line
        self.element = element


def _err(path, text, **kw) -> FmuArchiveError:
    return FmuArchiveError(f"{path}: {text}", path=str(path), **kw)


_SUPPORTED_COMPRESSION = {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA}
_DRIVE = re.compile(r"^[A-Za-z]:")


def _name_problem(name: str) -> str | None:
    if not name:
        return "has an empty name"
    if "\x00" in name:
        return "contains a NUL character"
    if "\\" in name:
        return "contains a backslash (zip entries use '/'; a backslash may be a path separator elsewhere)"
    if name.startswith("/"):
        return "is an absolute path (would be extracted outside the extraction folder)"
    if _DRIVE.match(name):
        return "starts with a drive letter (would be extracted outside the extraction folder)"
    if any(part == ".." for part in name.split("/")):
        return "contains a '..' component (would be extracted outside the extraction folder)"
    return None


def _type_problem(zi: zipfile.ZipInfo) -> str | None:
    if zi.create_system == 3:  # Unix: st_mode in the high 16 bits of the external attributes
        mode = (zi.external_attr >> 16) & 0xFFFF
        if stat.S_ISLNK(mode):
            return "is a symbolic link (refused: it could point outside the extraction folder)"
        if mode and stat.S_IFMT(mode) not in (0, stat.S_IFREG, stat.S_IFDIR):
            return "is a special file (device, FIFO or socket)"
    if zi.flag_bits & 0x1:
        return "is encrypted"
    if zi.compress_type not in _SUPPORTED_COMPRESSION:
        return f"uses an unsupported compression method ({zi.compress_type})"
    return None


def _open_zip(path) -> zipfile.ZipFile:
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise FileNotFoundError(f"no FMU at {p}")
    try:
        return zipfile.ZipFile(p)
    except zipfile.BadZipFile as e:
        raise _err(p, f"is not a valid FMU: not a zip archive or a corrupt one ({e})") from None
    except (OSError, ValueError, EOFError) as e:  # e.g. a truncated central directory
        raise _err(p, f"is not a valid FMU: cannot read the zip archive ({e})") from None


def check_archive(path, limits: ArchiveLimits = DEFAULT_LIMITS) -> list[zipfile.ZipInfo]:
    """Check the archive's entries (names, types, declared sizes) without extracting
    anything; returns the entries. Raises :class:`FmuArchiveError`."""
    p = os.fspath(path)
    with _open_zip(p) as zf:
        try:
            infos = zf.infolist()
        except Exception as e:  # noqa: BLE001
            raise _err(p, f"is not a valid FMU: corrupt zip directory ({e})") from None
    if len(infos) > limits.max_members:
        raise _err(p, f"has {len(infos)} entries, more than the limit of {limits.max_members}")
    seen: dict[str, zipfile.ZipInfo] = {}
    unique: list[zipfile.ZipInfo] = []
    total = 0
    for zi in infos:
        name = zi.filename
        problem = _name_problem(name) or _type_problem(zi)
        if problem:
            raise _err(p, f"entry {name!r} {problem}", entry=name)
        key = name.rstrip("/")
        first = seen.get(key)
        if first is not None:
            # a byte-identical repeat (some tools write an entry twice, e.g. the Reference
            # FMU Roberts) is harmless: keep the first; differing copies are ambiguous
            if not _same_entry(p, first, zi):
                raise _err(p, f"entry {name!r} appears twice in the archive with different "
                              f"contents", entry=name)
            continue
        seen[key] = zi
        unique.append(zi)
        size = zi.file_size
        if size > limits.max_member_bytes:
            raise _err(p, f"entry {name!r} is {size} bytes uncompressed, more than the limit of "
                          f"{limits.max_member_bytes} bytes per member", entry=name)
        if size >= limits.ratio_min_bytes:
            ratio = size / max(zi.compress_size, 1)
            if ratio > limits.max_ratio:
                raise _err(p, f"entry {name!r} is compressed {ratio:.0f}:1 ({zi.compress_size} -> "
                              f"{size} bytes), more than the limit of {limits.max_ratio:.0f}:1 "
                              f"(a zip bomb?)", entry=name)
        total += size
        if total > limits.max_total_bytes:
            raise _err(p, f"uncompressed size exceeds the limit of {limits.max_total_bytes} bytes "
                          f"(at entry {name!r}; a zip bomb?)", entry=name)
    return unique


def _same_entry(path, a: zipfile.ZipInfo, b: zipfile.ZipInfo) -> bool:
    """True if two entries of the same name hold the same bytes (size and CRC-32 from
    the directory, then the data itself; a repeat is at most as large as the limits
    already allow for one member)."""
    if a.is_dir() and b.is_dir():
        return True
    if a.is_dir() != b.is_dir() or a.file_size != b.file_size or a.CRC != b.CRC:
        return False
    try:
        with _open_zip(path) as zf, zf.open(a) as fa, zf.open(b) as fb:
            while True:
                ca, cb = fa.read(1 << 20), fb.read(1 << 20)
                if ca != cb:
                    return False
                if not ca:
                    return True
    except Exception:  # noqa: BLE001 - unreadable data: not provably identical
        return False


def safe_extract(path, dest, limits: ArchiveLimits = DEFAULT_LIMITS,
                 members: Iterable[str] | None = None) -> Path:
    """Extract the FMU ``path`` into the existing folder ``dest`` after
    :func:`check_archive`; nothing is written outside ``dest``. ``members``: extract only
    these entry names. The caller owns ``dest`` (and removes it on error)."""
    p = os.fspath(path)
    infos = check_archive(p, limits)
    root = os.path.realpath(os.fspath(dest))
    if not os.path.isdir(root):
        raise NotADirectoryError(f"extraction folder {root} does not exist")
    wanted = None if members is None else set(members)
    nofollow = getattr(os, "O_NOFOLLOW", 0)
    with _open_zip(p) as zf:
        for zi in infos:
            name = zi.filename
            if wanted is not None and name not in wanted:
                continue
            target = os.path.realpath(os.path.join(root, *[x for x in name.split("/") if x]))
            if target != root and os.path.commonpath([root, target]) != root:
                raise _err(p, f"entry {name!r} resolves outside the extraction folder", entry=name)
            if zi.is_dir():
                os.makedirs(target, exist_ok=True)
                continue
            parent = os.path.dirname(target)
            os.makedirs(parent, exist_ok=True)
            if os.path.commonpath([root, os.path.realpath(parent)]) != root:
                raise _err(p, f"entry {name!r} resolves outside the extraction folder", entry=name)
            try:
                fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL | nofollow, 0o644)
            except FileExistsError:
                raise _err(p, f"entry {name!r} collides with another entry", entry=name) from None
            written = 0
            try:
                with os.fdopen(fd, "wb") as out, zf.open(zi) as src:
                    while True:
                        chunk = src.read(1 << 20)
                        if not chunk:
                            break
                        written += len(chunk)
                        if written > zi.file_size:  # zipfile stops at the declared size already
                            raise _err(p, f"entry {name!r} holds more data than it declares "
                                          f"({zi.file_size} bytes)", entry=name)
                        out.write(chunk)
            except FmuArchiveError:
                raise
            except (zipfile.BadZipFile, EOFError, OSError, ValueError, RuntimeError) as e:
                raise _err(p, f"entry {name!r} cannot be extracted: corrupt data ({e})",
                           entry=name) from None
            except Exception as e:  # noqa: BLE001 - zlib.error and lzma/bz2 errors
                raise _err(p, f"entry {name!r} cannot be extracted: corrupt data "
                              f"({type(e).__name__}: {e})", entry=name) from None
    return Path(root)


# ---- modelDescription.xml -----------------------------------------------------------------------
_SCHEMAS: dict[int, object] = {}


def _schema(major: int):
    s = _SCHEMAS.get(major)
    if s is None:
        import fmpy
        from lxml import etree

        d = Path(fmpy.__file__).parent / "schema" / (f"fmi{major}")
        s = etree.XMLSchema(file=str(d / f"fmi{major}ModelDescription.xsd"))
        _SCHEMAS[major] = s
    return s


def _read_xml(path, zf: zipfile.ZipFile, limits: ArchiveLimits) -> bytes:
    try:
        zi = zf.getinfo(MD_NAME)
    except KeyError:
        names = [n for n in zf.namelist() if n.lower().endswith(".xml")]
        hint = f"; XML entries present: {', '.join(names)}" if names else ""
        raise _err(path, f"has no {MD_NAME} at the top level of the archive{hint}",
                   entry=MD_NAME) from None
    if zi.file_size > limits.max_xml_bytes:
        raise _err(path, f"{MD_NAME} is {zi.file_size} bytes, more than the limit of "
                         f"{limits.max_xml_bytes}", entry=MD_NAME)
    try:
        return zf.read(zi)
    except Exception as e:  # noqa: BLE001 - CRC errors, truncated data
        raise _err(path, f"{MD_NAME} cannot be read: corrupt data ({e})", entry=MD_NAME) from None


def _variable_of(el) -> str | None:
    """The name of the variable an element belongs to (ScalarVariable / Float64 ...)."""
    while el is not None:
        parent = el.getparent()
        if parent is not None and parent.tag == "ModelVariables" and el.get("name") is not None:
            return el.get("name")
        el = parent
    return None


def parse_model_description_xml(path, xml: bytes, *, schema: bool = True):
    """Check the bytes of modelDescription.xml: well-formed, no DTD, supported FMI
    version, schema-valid. Returns (fmi major version, lxml root)."""
    from lxml import etree

    m = re.search(rb"<!(DOCTYPE|ENTITY)", xml)
    if m:
        line = xml[: m.start()].count(b"\n") + 1
        raise _err(path, f"{MD_NAME} line {line}: a <!{m.group(1).decode()}> declaration is not "
                         f"allowed in an FMU model description (refused: entity expansion)",
                   entry=MD_NAME, line=line)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False,
                             load_dtd=False)
    try:
        root = etree.fromstring(xml, parser)
    except etree.XMLSyntaxError as e:
        line, col = (e.position if e.position else (e.lineno, 0))
        raise _err(path, f"{MD_NAME} is not well-formed XML: line {line}, column {col}: {e.msg}",
                   entry=MD_NAME, line=line) from None
    if root.tag != "fmiModelDescription":
        raise _err(path, f"{MD_NAME} line {root.sourceline}: the root element is <{root.tag}>, "
                         f"expected <fmiModelDescription>", entry=MD_NAME, line=root.sourceline,
                   element=str(root.tag))
    version = root.get("fmiVersion")
    if version is None:
        raise _err(path, f"{MD_NAME} line {root.sourceline}: <fmiModelDescription> has no "
                         f"fmiVersion attribute", entry=MD_NAME, line=root.sourceline,
                   element="fmiModelDescription")
    if version == "2.0":
        major = 2
    elif re.fullmatch(r"3\.\d+(\.\d+)?(-.+)?", version):
        major = 3
    else:
        extra = " (export the model as FMI 2.0 or 3.0)" if version.startswith("1.") else ""
        raise _err(path, f"FMI version {version!r} is not supported; supported: 2.0 and 3.x{extra}",
                   entry=MD_NAME, line=root.sourceline, element="fmiModelDescription")
    if schema:
        xsd = _schema(major)
        if not xsd.validate(root):
            errs = list(xsd.error_log)
            e = errs[0]
            el = None
            try:
                found = root.getroottree().xpath(e.path) if e.path else []
                el = found[0] if found else None
            except Exception:  # noqa: BLE001 - an unusual path: report without the element
                el = None
            tag = el.tag if el is not None else (e.path.rsplit("/", 1)[-1] if e.path else "?")
            tag = re.sub(r"\[\d+\]$", "", str(tag))
            var = _variable_of(el) if el is not None else None
            where = f"line {e.line}, element <{tag}>" + (f" (variable {var!r})" if var else "")
            more = f" (and {len(errs) - 1} more problem(s))" if len(errs) > 1 else ""
            raise _err(path, f"{MD_NAME} does not conform to the FMI {major} schema: {where}: "
                             f"{e.message}{more}", entry=MD_NAME, line=e.line, element=tag)
    _check_references(path, major, root)
    return major, root


def _check_references(path, major: int, root) -> None:
    """Every variable the ModelStructure (and ``derivative`` attributes) refer to exists:
    FMI 2 by 1-based index, FMI 3 by value reference."""
    mv = root.find("ModelVariables")
    variables = [] if mv is None else [el for el in mv if isinstance(el.tag, str)]

    def bad(el, what, value, known):
        raise _err(path, f"{MD_NAME} line {el.sourceline}, element <{el.tag}>: {what} {value} refers "
                         f"to no variable ({known})", entry=MD_NAME, line=el.sourceline,
                   element=str(el.tag))

    if major == 2:
        n = len(variables)
        known = f"there are {n} variables, indices 1..{n}"

        def ok(tok):
            return tok.isdigit() and 1 <= int(tok) <= n
        for el in root.iterfind("ModelStructure/*/Unknown"):
            idx = el.get("index", "")
            if not ok(idx):
                bad(el, "index", idx, known)
            for tok in (el.get("dependencies") or "").split():
                if not ok(tok):
                    bad(el, "dependency index", tok, known)
        for var in variables:
            for child in var:
                d = child.get("derivative") if isinstance(child.tag, str) else None
                if d is not None and not ok(d):
                    bad(child, "derivative index", d, known)
    else:
        vrs = {el.get("valueReference") for el in variables}
        known = f"{len(vrs)} variables with value references"
        for el in root.iterfind("ModelStructure/*"):
            if not isinstance(el.tag, str):
                continue
            vr = el.get("valueReference")
            if vr is not None and vr not in vrs:
                bad(el, "valueReference", vr, known)
            for tok in (el.get("dependencies") or "").split():
                if tok not in vrs:
                    bad(el, "dependency valueReference", tok, known)
        for var in variables:
            d = var.get("derivative")
            if d is not None and d not in vrs:
                bad(var, "derivative valueReference", d, known)


def read_model_description(path, *, limits: ArchiveLimits = DEFAULT_LIMITS, schema: bool = True):
    """The fmpy ModelDescription of the FMU ``path`` after the checks of the module
    docstring. Raises :class:`FmuArchiveError` (or FileNotFoundError)."""
    from fmpy import read_model_description as fmpy_read

    p = os.fspath(path)
    check_archive(p, limits)
    with _open_zip(p) as zf:
        xml = _read_xml(p, zf, limits)
    parse_model_description_xml(p, xml, schema=schema)
    try:
        md = fmpy_read(p, validate=False)
    except Exception as e:  # noqa: BLE001 - fmpy raises bare exceptions on semantic problems
        raise _err(p, f"{MD_NAME} cannot be read: {type(e).__name__}: {e}", entry=MD_NAME) from None
    if md.fmiVersion.startswith("3"):
        _fmi3_directional_flags(md, xml)
    return md


def _fmi3_directional_flags(md, xml: bytes) -> None:
    """FMI 3 names the capability ``providesDirectionalDerivatives`` (plural); fmpy reads
    only FMI 2's ``providesDirectionalDerivative`` and reports False: set it from the XML."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    for tag, iface in (("ModelExchange", md.modelExchange), ("CoSimulation", md.coSimulation)):
        el = root.find(tag)
        if el is not None and iface is not None:
            iface.providesDirectionalDerivative = el.get("providesDirectionalDerivatives") == "true"


# ---- binaries -----------------------------------------------------------------------------
def binary_platforms(names: Iterable[str]) -> dict[str, list[str]]:
    """{platform folder: [files]} of the ``binaries/`` entries of an archive."""
    out: dict[str, list[str]] = {}
    for n in names:
        parts = n.split("/")
        if len(parts) >= 3 and parts[0] == "binaries" and parts[1] and parts[-1]:
            out.setdefault(parts[1], []).append("/".join(parts[2:]))
    return out


def current_platform(fmi_major: int) -> tuple[str, str]:
    """(platform folder, shared-library extension) this process loads, per FMI version."""
    import fmpy

    return (fmpy.platform if fmi_major == 2 else fmpy.platform_tuple), fmpy.sharedLibraryExtension


def check_binary(path, fmi_major: int, model_identifier: str, names: Iterable[str]) -> str:
    """The archive entry of the shared library this platform needs
    (``binaries/<platform>/<modelIdentifier><ext>``); raises :class:`FmuArchiveError`
    listing the platforms the FMU has binaries for when it is missing."""
    names = list(names)
    plat, ext = current_platform(fmi_major)
    entry = f"binaries/{plat}/{model_identifier}{ext}"
    if entry in names:
        return entry
    have = binary_platforms(names)
    listing = "; ".join(f"{k} ({', '.join(sorted(v))})" for k, v in sorted(have.items()))
    has_sources = any(n.startswith("sources/") and n.endswith((".c", ".cpp")) for n in names)
    text = (f"no binary for this platform ({plat}): {entry} is missing; "
            + (f"the FMU has binaries for: {listing}" if have else "the FMU has no binaries at all"))
    if has_sources:
        text += ("; it ships C sources (sources/): compile a binary for this platform, e.g. "
                 "with fmpy.build.build_platform_binary")
    raise _err(path, text, entry=entry)


# ---- variables ---------------------------------------------------------------------------
def require_variables(path, model_description, names: Mapping[str, Iterable[str] | None] | Iterable[str],
                      *, what: str = "variable") -> None:
    """Check that the variables ``names`` exist (``{name: allowed causalities or None}``
    or a list of names); the error names the FMU, the variable, a close match and the
    variables of that causality."""
    variables = {v.name: v for v in model_description.modelVariables}
    items = names.items() if isinstance(names, Mapping) else ((n, None) for n in names)
    for name, causalities in items:
        v = variables.get(name)
        allowed = None if causalities is None else tuple(causalities)
        if v is None:
            close = suggest(name, variables, n=3)
            pool = [n for n, x in variables.items() if allowed is None or x.causality in allowed]
            hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
            kinds = f" {'/'.join(allowed)}" if allowed else ""
            raise KeyError(f"{path}: the FMU has no {what} {name!r}{hint}; its{kinds} variables: "
                           f"{', '.join(pool[:40]) or 'none'}{' ...' if len(pool) > 40 else ''}")
        if allowed is not None and v.causality not in allowed:
            raise ValueError(f"{path}: {what} {name!r} has causality {v.causality!r}; expected "
                             f"{' or '.join(allowed)}")


@dataclass
class FmuInfo:
    """Result of :func:`check_fmu`."""

    path: str
    fmi_version: int
    model_description: object
    interfaces: tuple[str, ...]
    binary: str | None
    platforms: dict[str, list[str]] = field(default_factory=dict)


def verify_data(path, infos: Iterable[zipfile.ZipInfo] | None = None,
                limits: ArchiveLimits = DEFAULT_LIMITS) -> None:
    """Read every member of the archive and check it against the CRC-32 its directory
    declares (a damaged download or an altered binary); raises :class:`FmuArchiveError`
    naming the first member that does not match. Nothing is written."""
    import zlib

    p = os.fspath(path)
    infos = check_archive(p, limits) if infos is None else list(infos)
    with _open_zip(p) as zf:
        for zi in infos:
            if zi.is_dir():
                continue
            try:
                with zf.open(zi) as f:
                    while f.read(1 << 20):
                        pass
            except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError,
                    RuntimeError) as e:
                raise _err(p, f"entry {zi.filename!r} is corrupt: {e} (its data do not match the "
                              f"archive's CRC-32 or cannot be decompressed: a damaged or altered "
                              f"file)", entry=zi.filename) from None
            except Exception as e:  # noqa: BLE001 - lzma/bz2 errors
                raise _err(p, f"entry {zi.filename!r} is corrupt: {type(e).__name__}: {e}",
                           entry=zi.filename) from None


def check_fmu(path, *, interface: str | None = None, required: Mapping | Iterable[str] | None = None,
              limits: ArchiveLimits = DEFAULT_LIMITS, need_binary: bool = True) -> FmuInfo:
    """All checks of this module on one FMU: archive, every member's data against its
    CRC-32 (:func:`verify_data`), model description, the binary for this platform (for
    ``interface`` "cs"/"me", default the first available), and the ``required``
    variables. Returns an :class:`FmuInfo`; raises on the first problem."""
    p = os.fspath(path)
    infos = check_archive(p, limits)
    verify_data(p, infos, limits)
    md = read_model_description(p, limits=limits)
    major = int(md.fmiVersion.split(".")[0])
    ifaces = tuple(k for k, impl in (("cs", md.coSimulation), ("me", md.modelExchange)) if impl is not None)
    if not ifaces:
        if getattr(md, "scheduledExecution", None) is not None:
            raise _err(p, f"{MD_NAME} declares only <ScheduledExecution> (FMI 3 clocked "
                          f"partitions); cosim runs Co-Simulation and Model Exchange FMUs",
                       entry=MD_NAME)
        raise _err(p, f"{MD_NAME} declares neither <CoSimulation> nor <ModelExchange>", entry=MD_NAME)
    iface = interface or ifaces[0]
    if iface not in ifaces:
        raise _err(p, f"has no {'Co-Simulation' if iface == 'cs' else 'Model Exchange'} interface "
                      f"(it has: {', '.join(ifaces)})", entry=MD_NAME)
    impl = md.coSimulation if iface == "cs" else md.modelExchange
    names = [zi.filename for zi in infos]
    binary = check_binary(p, major, impl.modelIdentifier, names) if need_binary else None
    if required:
        require_variables(p, md, required)
    return FmuInfo(p, major, md, ifaces, binary, binary_platforms(names))
