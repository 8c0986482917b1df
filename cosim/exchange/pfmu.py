"""Build the foreign test plants' FMUs: Co-Simulation FMUs from Python slave classes with
pythonfmu / pythonfmu3, and FMUs from a C source with its hand-written model description
(:func:`build_c_fmu`, compiled with :func:`cosim.build.compile_shared_library`).

pythonfmu packs a Python class (``Fmi2Slave``) with a prebuilt C wrapper
(``binaries/linux64/<id>.so``, no compiler needed) that runs the class in the host
process's Python interpreter: the FMU needs a host whose process has libpython loaded
(any Python-based master, e.g. fmpy or this project's master) and the packages the
class imports (numpy, scipy, pybamm, ...) in that interpreter.

pythonfmu's model description has no units and no complete ModelStructure (no
InitialUnknowns, no output dependencies), so fmpy's ``validate_fmu`` complains. This
module post-processes it from class attributes of the slave:

* ``FMI_UNITS = {"variable": "unit"}`` -> ``unit`` attributes and ``<UnitDefinitions>``
  (base-unit exponents, factor, offset from :mod:`cosim.ports`' unit registry);
* ``FMI_DEPENDENCIES = {"output": ["input", ...]}`` -> ``dependencies`` of
  ModelStructure/Outputs (outputs not listed depend on no input: no direct feedthrough);
* ``FMI_RANGES = {"variable": (min, max)}`` -> ``min`` / ``max`` attributes;
* calculated outputs are listed in ``<InitialUnknowns>``.

The class attributes are read by importing the script (the slaves here import their
heavy dependencies - pybamm - lazily, so building needs only pythonfmu).

A C plant (``build_fmu`` of a ``.c`` file) is what another tool would ship: its own
``modelDescription.xml`` beside the source (the FMU's interface, units and structure as
written, nothing post-processed), compiled with the system C compiler against fmpy's FMI
headers into ``binaries/<platform>/<modelIdentifier>.so``; the sources go into
``sources/``.
"""
from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Iterable, Mapping
from xml.etree import ElementTree as ET

from cosim import ports

__all__ = ["BuildError", "build_c_fmu", "build_fmu", "finalize_model_description",
           "finalize_model_description_fmi3", "slave_class"]


class BuildError(RuntimeError):
    """Building or validating a pythonfmu FMU failed (the message names the script)."""


_BASE_ATTRS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def slave_class(script: str | os.PathLike, fmi_version: int = 2):
    """Import ``script`` under a private module name and return its slave class (the
    Fmi2Slave / Fmi3Slave subclass with the longest hierarchy, as pythonfmu picks it)."""
    script = Path(script)
    if fmi_version == 2:
        from pythonfmu import Fmi2Slave as base
    else:
        from pythonfmu3 import Fmi3Slave as base
    name = f"_pfmu_probe_{script.stem}_{hashlib.sha1(str(script.resolve()).encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, script)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(script.parent))
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(script.parent))
    classes = [c for _, c in inspect.getmembers(mod, inspect.isclass)
               if issubclass(c, base) and c is not base and not inspect.isabstract(c)]
    if not classes:
        raise BuildError(f"{script}: no {base.__name__} subclass")
    return max(classes, key=lambda c: len(inspect.getmro(c)))


def _unit_definition(name: str) -> ET.Element:
    dims, factor, offset = ports._UNITS[name]  # noqa: SLF001 - the registry is the source
    u = ET.Element("Unit", {"name": name})
    attrs = {a: str(d) for a, d in zip(_BASE_ATTRS, dims) if d}
    if factor != 1.0:
        attrs["factor"] = repr(factor)
    if offset != 0.0:
        attrs["offset"] = repr(offset)
    ET.SubElement(u, "BaseUnit", attrs)
    return u


def finalize_model_description_fmi3(xml: bytes, units: Mapping[str, str] | None = None,
                                    dependencies: Mapping[str, Iterable[str]] | None = None,
                                    source: str = "<slave>") -> bytes:
    """FMI 3.0 counterpart of :func:`finalize_model_description` (pythonfmu3 writes
    ``Output``/``InitialUnknown`` but neither units nor dependencies)."""
    units = dict(units or {})
    dependencies = {k: list(v) for k, v in (dependencies or {}).items()}
    root = ET.fromstring(xml)
    mv = root.find("ModelVariables")
    byname = {el.get("name"): el for el in mv}
    for n in list(units) + list(dependencies):
        if n not in byname:
            raise BuildError(f"{source}: FMI_UNITS/FMI_DEPENDENCIES name {n!r}, which is not a "
                             f"registered variable ({', '.join(byname)})")
    used = []
    for n, u in units.items():
        if not ports.known_unit(u):
            raise BuildError(f"{source}: unit {u!r} of {n!r} is not in cosim.ports' registry")
        byname[n].set("unit", u)
        if u not in used:
            used.append(u)
    if used and root.find("UnitDefinitions") is None:
        ud = ET.Element("UnitDefinitions")
        for u in used:
            ud.append(_unit_definition(u))
        pos = [i for i, el in enumerate(list(root)) if el.tag in ("CoSimulation", "ModelExchange")]
        root.insert(pos[-1] + 1 if pos else 0, ud)
    inputs = {el.get("name") for el in mv if el.get("causality") == "input"}
    vr_name = {el.get("valueReference"): el.get("name") for el in mv}
    for out in root.find("ModelStructure").findall("Output"):
        n = vr_name[out.get("valueReference")]
        deps = dependencies.get(n, [])
        bad = [d for d in deps if d not in inputs]
        if bad:
            raise BuildError(f"{source}: output {n!r} depends on {bad}, which are not inputs")
        out.set("dependencies", " ".join(byname[d].get("valueReference") for d in deps))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def finalize_model_description(xml: bytes, units: Mapping[str, str] | None = None,
                               dependencies: Mapping[str, Iterable[str]] | None = None,
                               ranges: Mapping[str, tuple] | None = None,
                               source: str = "<slave>") -> bytes:
    """Add units, ranges, output dependencies and InitialUnknowns to an FMI 2.0 model
    description produced by pythonfmu (see the module docstring)."""
    units = dict(units or {})
    dependencies = {k: list(v) for k, v in (dependencies or {}).items()}
    ranges = dict(ranges or {})
    root = ET.fromstring(xml)
    mv = root.find("ModelVariables")
    svs = list(mv.findall("ScalarVariable"))
    index = {sv.get("name"): i + 1 for i, sv in enumerate(svs)}
    for n in list(units) + list(dependencies) + list(ranges):
        if n not in index:
            raise BuildError(f"{source}: FMI_UNITS/FMI_DEPENDENCIES/FMI_RANGES name {n!r}, "
                             f"which is not a registered variable ({', '.join(index)})")
    used = []
    for sv in svs:
        n = sv.get("name")
        real = sv.find("Real")
        if n in units:
            if real is None:
                raise BuildError(f"{source}: {n!r} has a unit but is not a Real")
            u = units[n]
            if not ports.known_unit(u):
                raise BuildError(f"{source}: unit {u!r} of {n!r} is not in cosim.ports' registry")
            real.set("unit", u)
            if u not in used:
                used.append(u)
        if n in ranges:
            lo, hi = ranges[n]
            if lo is not None:
                real.set("min", repr(float(lo)))
            if hi is not None:
                real.set("max", repr(float(hi)))
    if used:
        ud = ET.Element("UnitDefinitions")
        for u in used:
            ud.append(_unit_definition(u))
        pos = [i for i, el in enumerate(list(root)) if el.tag in ("CoSimulation", "ModelExchange")]
        root.insert(pos[-1] + 1 if pos else 0, ud)
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    outputs = [sv for sv in svs if sv.get("causality") == "output"]
    inputs = {sv.get("name") for sv in svs if sv.get("causality") == "input"}
    if outputs:
        on = ET.SubElement(ms, "Outputs")
        for sv in outputs:
            n = sv.get("name")
            deps = dependencies.get(n, [])
            bad = [d for d in deps if d not in inputs]
            if bad:
                raise BuildError(f"{source}: output {n!r} depends on {bad}, which are not inputs")
            ET.SubElement(on, "Unknown", {"index": str(index[n]),
                                          "dependencies": " ".join(str(index[d]) for d in deps)})
        calc = [sv for sv in outputs if sv.get("initial") in (None, "calculated")]
        if calc:
            iu = ET.SubElement(ms, "InitialUnknowns")
            for sv in calc:
                ET.SubElement(iu, "Unknown", {"index": str(index[sv.get("name")])})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _rewrite(fmu: Path, name: str, data: bytes) -> None:
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            zout.writestr(item, data if item.filename == name else zin.read(item.filename))
    os.replace(tmp, fmu)


def build_fmu(script: str | os.PathLike, dest: str | os.PathLike, *,
              project_files: Iterable[str | os.PathLike] = (), fmi_version: int = 2,
              validate: bool = True) -> Path:
    """Build ``script`` (a pythonfmu slave) into the FMU file ``dest`` (a ``.fmu`` path or
    a folder) and finalize its model description; FMI 2.0 with pythonfmu, 3.0 with
    pythonfmu3. With ``validate`` the result must pass ``fmpy.validate_fmu`` with no
    message (else :class:`BuildError` lists them). Returns the FMU path.

    A ``.c`` script is a C plant: :func:`build_c_fmu` (``project_files`` are further C
    sources or headers; ``fmi_version`` must be that of its model description)."""
    script = Path(script).resolve()
    dest = Path(dest)
    if script.suffix == ".c":
        return build_c_fmu(script, dest, extra_sources=project_files, fmi_version=fmi_version,
                           validate=validate)
    if not script.is_file():
        raise BuildError(f"no slave script at {script}")
    cls = slave_class(script, fmi_version)
    if fmi_version == 2:
        from pythonfmu.builder import FmuBuilder
    else:
        from pythonfmu3.builder import FmuBuilder
    if dest.suffix == ".fmu":
        dest.parent.mkdir(parents=True, exist_ok=True)
    else:
        dest.mkdir(parents=True, exist_ok=True)
        dest = dest / f"{cls.__name__}.fmu"
    saved_path = list(sys.path)
    with tempfile.TemporaryDirectory(prefix="pfmu_") as tmp:
        try:
            out = Path(FmuBuilder.build_FMU(script, dest=tmp,
                                            project_files=[Path(p) for p in project_files]))
        except Exception as e:  # noqa: BLE001 - name the script
            raise BuildError(f"pythonfmu could not build {script}: {type(e).__name__}: {e}") from e
        finally:
            sys.path[:] = saved_path  # the builder leaves the script folder on sys.path
        with zipfile.ZipFile(out) as z:
            xml = z.read("modelDescription.xml")
        if fmi_version == 2:
            xml = finalize_model_description(xml, getattr(cls, "FMI_UNITS", None),
                                             getattr(cls, "FMI_DEPENDENCIES", None),
                                             getattr(cls, "FMI_RANGES", None), source=str(script))
        else:
            xml = finalize_model_description_fmi3(xml, getattr(cls, "FMI_UNITS", None),
                                                  getattr(cls, "FMI_DEPENDENCIES", None),
                                                  source=str(script))
        _rewrite(out, "modelDescription.xml", xml)
        shutil.move(str(out), dest)
    sys.modules.pop(script.stem, None)  # pythonfmu imported it under its plain name
    if validate:
        from fmpy.validation import validate_fmu

        problems = validate_fmu(str(dest))
        if problems:
            raise BuildError(f"{dest.name} (from {script}) does not validate:\n  " + "\n  ".join(problems))
    return dest


def build_c_fmu(source: str | os.PathLike, dest: str | os.PathLike, *,
                extra_sources: Iterable[str | os.PathLike] = (), fmi_version: int = 2,
                validate: bool = True) -> Path:
    """Compile the C plant ``source`` (with ``modelDescription.xml`` and any ``*.h`` of its
    folder, plus ``extra_sources``) into the FMU file ``dest`` (a ``.fmu`` path or a
    folder: ``<modelIdentifier>.fmu``). Every interface the model description declares
    shares the one binary. With ``validate`` the FMU must pass ``fmpy.validate_fmu`` with
    no message. Returns the FMU path."""
    from cosim import build

    source = Path(source).resolve()
    folder = source.parent
    md_path = folder / "modelDescription.xml"
    for f in (source, md_path):
        if not f.is_file():
            raise BuildError(f"C plant {source.name}: no {f.name} in {folder}")
    md = md_path.read_bytes()
    try:
        root = ET.fromstring(md)
    except ET.ParseError as e:
        raise BuildError(f"{md_path}: not well-formed XML: {e}") from None
    version = root.get("fmiVersion", "")
    if not version.startswith(str(fmi_version)):
        raise BuildError(f"{md_path}: fmiVersion {version!r}, but FMI {fmi_version} was asked for")
    ids = {el.get("modelIdentifier") for el in root if el.tag in ("CoSimulation", "ModelExchange")}
    if len(ids) != 1 or None in ids:
        raise BuildError(f"{md_path}: expected one modelIdentifier for all interfaces, got {sorted(map(str, ids))}")
    model_id = ids.pop()
    c_files = [source] + [Path(p).resolve() for p in extra_sources if Path(p).suffix == ".c"]
    shipped = c_files + sorted(folder.glob("*.h")) + [Path(p).resolve() for p in extra_sources
                                                      if Path(p).suffix == ".h"]
    dest = Path(dest)
    if dest.suffix != ".fmu":
        dest = dest / f"{model_id}.fmu"
    dest.parent.mkdir(parents=True, exist_ok=True)
    plat2, plat3 = build.platform_dirs()
    ext = ".dylib" if sys.platform == "darwin" else ".so"
    binary = f"binaries/{plat2 if fmi_version == 2 else plat3}/{model_id}{ext}"
    with tempfile.TemporaryDirectory(prefix="cfmu_") as tmp:
        lib = Path(tmp) / f"{model_id}{ext}"
        try:
            build.compile_shared_library(c_files, [folder, build.fmi_include_dir()], lib)
        except build.BuildError as e:
            raise BuildError(f"C plant {source}: {e}") from e
        partial = dest.with_suffix(".fmu.partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(lib, binary)
            for f in shipped:
                z.write(f, f"sources/{f.name}")
    if validate:
        from fmpy.validation import validate_fmu

        problems = validate_fmu(str(partial))
        if problems:
            partial.unlink()
            raise BuildError(f"{dest.name} (from {source}) does not validate:\n  " + "\n  ".join(problems))
    os.replace(partial, dest)
    return dest
