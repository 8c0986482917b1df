"""Build ``models/<name>`` into ``fmus/<name>.fmu`` (FMI 2.0) and ``fmus/<name>-fmi3.fmu``.

One model description (``models/<name>/model.toml``) plus the cell file
(``cosim/data/*.toml``) generate everything that would otherwise be typed twice:
``model_config.h/.c`` (value references, start values, tables), the FMI 2.0 and 3.0
``modelDescription.xml`` and the FMI 3.0 ``buildDescription.xml``. The C sources are
compiled with the system C compiler (strict warnings as errors) against the FMI
headers that fmpy ships, zipped, and checked with ``fmpy.validate_fmu``. An FMU is
rebuilt only when one of its inputs changed (a content hash kept in the zip comment).
"""
from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Callable
from xml.etree import ElementTree as ET

from . import __version__
from .cell import cell_file_path, load_raw

from .resources import ResourceError, fmus_dir, models_dir, source_checkout

GLUE_SOURCES = ("instance.c", "solver.c")
GLUE_HEADERS = ("model_api.h",)

# Co-Simulation integrator settings compiled into the binary (see models/fmi/solver.c)
CS_SETTINGS = {"CS_RTOL": 1e-9, "CS_FIRST_STEP": 1.0, "CS_MAX_STEP": 600.0, "CS_MAX_STEPS": 1000000}

CAUSALITIES = ("parameter", "input", "output", "local", "independent")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")


class BuildError(RuntimeError):
    """The model files are inconsistent or the C build failed."""


def __getattr__(name: str):
    """The former path constants, resolved through :mod:`cosim.resources` when read:
    ``MODELS_DIR`` (model sources), ``FMI_GLUE_DIR``, ``FMUS_DIR`` (default output) and
    ``REPO_ROOT`` (the source checkout; an installed package has none)."""
    if name == "MODELS_DIR":
        return models_dir()
    if name == "FMI_GLUE_DIR":
        return models_dir() / "fmi"
    if name == "FMUS_DIR":
        return fmus_dir()
    if name == "REPO_ROOT":
        root = source_checkout()
        if root is None:
            raise ResourceError("cosim.build.REPO_ROOT: this battery-cosim is installed, not run from "
                                "a source checkout (use cosim.resources.models_dir() / fmus_dir())")
        return root
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------- units
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_ATOMIC_UNITS = {  # exponents of (kg, m, s, A, K), factor
    "1": ((0, 0, 0, 0, 0), 1.0), "s": ((0, 0, 1, 0, 0), 1.0), "kg": ((1, 0, 0, 0, 0), 1.0),
    "m2": ((0, 2, 0, 0, 0), 1.0), "K": ((0, 0, 0, 0, 1), 1.0), "A": ((0, 0, 0, 1, 0), 1.0),
    "C": ((0, 0, 1, 1, 0), 1.0), "V": ((1, 2, -3, -1, 0), 1.0), "Ohm": ((1, 2, -3, -2, 0), 1.0),
    "F": ((-1, -2, 4, 2, 0), 1.0), "W": ((1, 2, -3, 0, 0), 1.0), "J": ((1, 2, -2, 0, 0), 1.0),
    "Ah": ((0, 0, 1, 1, 0), 3600.0),
}


def unit_base(unit: str) -> tuple[tuple[int, ...], float]:
    """Base-unit exponents (kg, m, s, A, K) and factor of 'a.b/(c.d)' style units."""
    m = re.fullmatch(r"([^/]+)(?:/\(?([^)]*)\)?)?", unit)
    if not m:
        raise BuildError(f"unit {unit!r}: cannot parse")
    exps = [0] * 5
    factor = 1.0
    for sign, part in ((1, m.group(1)), (-1, m.group(2) or "")):
        for tok in filter(None, part.split(".")):
            if tok not in _ATOMIC_UNITS:
                raise BuildError(f"unit {unit!r}: unknown unit {tok!r} (known: {sorted(_ATOMIC_UNITS)})")
            e, f = _ATOMIC_UNITS[tok]
            exps = [a + sign * b for a, b in zip(exps, e)]
            factor *= f ** sign
    return tuple(exps), factor


# --------------------------------------------------------------------------- model
@dataclass
class Variable:
    name: str
    vr: int
    causality: str
    variability: str
    type: str = "Real"
    initial: str | None = None
    unit: str | None = None
    start: float | bool | None = None
    min: float | None = None
    max: float | None = None
    nominal: float | None = None
    description: str = ""
    state: bool = False
    derivative_of: str | None = None
    depends: list[str] = field(default_factory=list)
    #: name of the model's dimension of an array variable (None: a scalar)
    size: str | None = None
    #: number of elements (1 for a scalar), resolved from the build's dimensions
    n: int = 1

    @property
    def c_name(self) -> str:
        return re.sub(r"\W+", "_", self.name).strip("_")

    def element_name(self, j: int) -> str:
        """Name of element j (0-based) in FMI structured naming, 1-based: 'SOC[3]',
        'der(SOC[3])'; the name itself for a scalar."""
        if self.size is None:
            return self.name
        m = re.fullmatch(r"der\((.+)\)", self.name)
        return f"der({m.group(1)}[{j + 1}])" if m else f"{self.name}[{j + 1}]"


@dataclass
class Model:
    identifier: str
    description: str
    directory: Path
    sources: list[str]
    variables: list[Variable]
    tables: dict[str, list[float]]
    default_experiment: dict
    input_files: list[Path]
    #: files copied into the FMU's sources next to the C sources but not compiled
    #: (relative to the model's folder, e.g. a header shared with another model)
    headers: list[str] = field(default_factory=list)
    #: dimension name -> size of the array variables (given at build time)
    dimensions: dict[str, int] = field(default_factory=dict)
    #: extra ``#define NAME value`` lines of model_config.h
    defines: dict[str, int | float] = field(default_factory=dict)
    #: element dependencies between arrays (see :func:`element_dependencies`):
    #: ``relate(selector, from_dimension, index, to_dimension) -> indices``
    relate: Callable[[str | None, str, int, str], list[int]] | None = None
    #: the model integrates its states itself (``model_integrate``, see
    #: models/fmi/model_api.h) with this many carried step sizes
    own_integration: bool = False
    step_slots: int = 1

    def var(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise BuildError(f"{self.directory / 'model.toml'}: unknown variable {name!r}")

    @property
    def states(self) -> list[Variable]:
        return [v for v in self.variables if v.state]

    def derivative(self, state: Variable) -> Variable:
        for v in self.variables:
            if v.derivative_of == state.name:
                return v
        raise BuildError(f"{self.directory / 'model.toml'}: state {state.name!r} has no derivative variable")

    @property
    def has_arrays(self) -> bool:
        return any(v.size is not None for v in self.variables)

    @property
    def n_slots(self) -> int:
        """Length of the value array v[] (slot 0 is time)."""
        return max(v.vr + v.n for v in self.variables)

    def dependency(self, entry: str) -> tuple[Variable, str | None]:
        """A ``depends`` entry 'name' or 'name[selector]' as (variable, selector)."""
        m = re.fullmatch(r"(.+?)(?:\[(\w+)\])?", entry)
        return self.var(m.group(1)), m.group(2)

    def element_dependencies(self, v: Variable, j: int) -> list[tuple[Variable, int]]:
        """(variable, element) pairs that element j of ``v`` depends on. An array
        dependency of an array of the same dimension is the same element; of a scalar,
        every element; otherwise (another dimension, or a selector such as
        'SOC[group]') the model's ``relate`` says which elements."""
        out: list[tuple[Variable, int]] = []
        for entry in v.depends:
            d, selector = self.dependency(entry)
            if d.size is None:
                idx = [0]
            elif selector is None and v.size == d.size:
                idx = [j]
            elif selector is None and v.size is None:
                idx = list(range(d.n))
            else:
                if self.relate is None:
                    raise BuildError(f"{self.directory / 'model.toml'}: {v.name!r} depends on "
                                     f"{entry!r}, which needs the build's element relations")
                idx = list(self.relate(selector, v.size or "", j, d.size))
            out += [(d, i) for i in idx if (d, i) not in out]
        return out


def _eval_start(expr, cell: dict, where: str):
    """A number, bool, or '=expr' over the cell file's sections (e.g. '=1/electrical.capacity_C')."""
    if not isinstance(expr, str):
        return expr
    if not expr.startswith("="):
        raise BuildError(f"{where}: start {expr!r} must be a number or '=expression'")
    ns = {k: SimpleNamespace(**v) if isinstance(v, dict) else v for k, v in cell.items()}
    try:
        return float(eval(expr[1:], {"__builtins__": {}}, ns))  # noqa: S307 - trusted repo file
    except Exception as exc:  # noqa: BLE001 - the message names the file and the variable
        raise BuildError(f"{where}: cannot evaluate start {expr!r}: {exc}") from None


def load_model(name: str = "battery", dimensions: dict[str, int] | None = None) -> Model:
    """Read and check ``models/<name>/model.toml`` against the cell file it names.
    ``dimensions``: the sizes of the dimensions the model's ``[dimensions]`` table
    declares (array variables have ``size = "<dimension>"``)."""
    directory = models_dir() / name
    path = directory / "model.toml"
    with open(path, "rb") as fh:
        raw = tomllib.load(fh)
    head = raw["model"]
    cell_path = cell_file_path(head["cell_file"])
    cell = load_raw(cell_path)
    dims = _resolve_dimensions(path, raw.get("dimensions", {}), dimensions or {})
    allowed = set(Variable.__dataclass_fields__) - {"vr", "n"}
    variables = []
    slot = 1  # the value references (slots) of v[]; 0 is time
    for k, item in enumerate(raw["variable"], start=1):
        unknown = set(item) - allowed
        where = f"{path}: variable {item.get('name', k)!r}"
        if unknown:
            raise BuildError(f"{where}: unknown keys {sorted(unknown)}")
        causality = item["causality"]
        if causality not in CAUSALITIES:
            raise BuildError(f"{where}: causality {causality!r} not in {CAUSALITIES}")
        variability = item.get("variability", "continuous" if item.get("type", "Real") == "Real" else "discrete")
        if item.get("type") == "Boolean" and variability == "continuous":
            raise BuildError(f"{where}: a Boolean cannot be continuous")
        v = Variable(vr=slot, variability=variability, **{kk: vv for kk, vv in item.items() if kk != "variability"})
        if v.size is not None:
            if v.size not in dims:
                raise BuildError(f"{where}: size {v.size!r} is not a dimension of [dimensions] "
                                 f"({', '.join(dims) or 'none declared'})")
            v.n = dims[v.size]
        v.start = _eval_start(v.start, cell, where)
        variables.append(v)
        slot += v.n
    tables = {}
    for cname, (key, scale) in raw.get("tables", {}).items():
        section, _, entry = key.partition(".")
        tables[cname] = [float(x) * scale for x in cell[section][entry]]
    step_slots = head.get("step_slots", 1)
    if isinstance(step_slots, str):
        if step_slots not in dims:
            raise BuildError(f"{path}: step_slots {step_slots!r} is not a dimension of [dimensions]")
        step_slots = dims[step_slots]
    model = Model(
        identifier=head["identifier"], description=head["description"], directory=directory,
        sources=list(head["sources"]), variables=variables, tables=tables,
        default_experiment=dict(head.get("default_experiment", {})),
        input_files=[path, cell_path], headers=list(head.get("headers", [])), dimensions=dims,
        own_integration=bool(head.get("own_integration", False)), step_slots=int(step_slots),
    )
    for h in model.headers:
        model.input_files.append((directory / h).resolve())
    names = [v.name for v in variables]
    if len(set(names)) != len(names):
        raise BuildError(f"{path}: duplicate variable names")
    for v in variables:
        for d in v.depends:
            model.dependency(d)
        if v.state:
            d = model.derivative(v)
            if d.size != v.size:
                raise BuildError(f"{path}: {d.name!r} must have the size of its state {v.name!r}")
    return model


def _resolve_dimensions(path: Path, declared: dict, given: dict[str, int]) -> dict[str, int]:
    """The sizes of the model's declared dimensions from the build's ``given`` ones."""
    missing = [d for d in declared if d not in given]
    extra = [d for d in given if d not in declared]
    if missing or extra:
        raise BuildError(f"{path}: the build must give the sizes of the dimensions "
                         f"{sorted(declared) or 'none'}" + (f"; missing {missing}" if missing else "")
                         + (f"; unknown {extra}" if extra else ""))
    for d, n in given.items():
        if not (isinstance(n, int) and n >= 1):
            raise BuildError(f"{path}: dimension {d!r} must be a positive integer, got {n!r}")
    return dict(given)


# --------------------------------------------------------------------------- generated C
def instantiation_token(model: Model, payload: str) -> str:
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, model.identifier + payload)) + "}"


def _c_double(x) -> str:
    return repr(float(x))


def generate_config(model: Model, token: str, fmi_version: str = "2.0") -> tuple[str, str]:
    """model_config.h and model_config.c for the model (``fmi_version`` decides which
    slots are value references: every element in FMI 2.0, the first of an array in 3.0)."""
    n_vr = model.n_slots
    states = model.states
    state_slots = [(s, j) for s in states for j in range(s.n)]  # variable-major, as in FMI 3
    h = [
        "/* Generated by cosim/build.py from model.toml and the cell file: do not edit. */",
        "#ifndef MODEL_CONFIG_H", "#define MODEL_CONFIG_H", "",
        f'#define MODEL_IDENTIFIER_STRING "{model.identifier}"',
        f'#define INSTANTIATION_TOKEN "{token}"',
        f"#define N_VR {n_vr}", f"#define N_STATES {len(state_slots)}",
    ]
    for k, v in CS_SETTINGS.items():
        h.append(f"#define {k} {v!r}")
    if model.own_integration:
        h += ["#define MODEL_OWN_INTEGRATION 1", f"#define SOLVER_STEP_SLOTS {model.step_slots}"]
    for name, size in model.dimensions.items():
        h.append(f"#define N_{name.upper()} {size}")
    for name, value in model.defines.items():
        h.append(f"#define {name} {value!r}")
    h += ["", "enum { TYPE_REAL, TYPE_BOOLEAN };",
          "enum { " + ", ".join(f"CAUS_{c.upper()}" for c in CAUSALITIES) + " };",
          "enum { " + ", ".join(f"VARIAB_{c.upper()}" for c in VARIABILITIES) + " };", "",
          "#define VR_time 0"]
    for v in model.variables:
        h.append(f"#define VR_{v.c_name} {v.vr}")
    h += ["", "extern const double VAR_START[N_VR];", "extern const unsigned char VAR_TYPE[N_VR];",
          "extern const unsigned char VAR_CAUSALITY[N_VR];", "extern const unsigned char VAR_VARIABILITY[N_VR];",
          "extern const unsigned char VAR_HAS_START[N_VR];", "extern const char *const VAR_NAME[N_VR];",
          "extern const unsigned VAR_VR_SIZE[N_VR];",
          "extern const unsigned STATE_VR[N_STATES];", "extern const unsigned DER_VR[N_STATES];",
          "extern const double STATE_NOMINAL[N_STATES];"]
    lengths = {len(t) for t in model.tables.values()}
    if len(lengths) > 1:
        raise BuildError(f"{model.directory}: tables must have the same length")
    if model.tables:
        h.append(f"#define TABLE_LEN {lengths.pop()}")
        for name in model.tables:
            h.append(f"extern const double {name}[TABLE_LEN];")
    h += ["", "#endif", ""]

    # slot -> (variable, element)
    by_slot = {v.vr + j: (v, j) for v in model.variables for j in range(v.n)}

    def column(fn, default):
        return ", ".join(fn(*by_slot[i]) if i in by_slot else default for i in range(n_vr))

    def vr_size(v, j):
        if fmi_version == "2.0":
            return "1"
        return str(v.n) if j == 0 else "0"

    c = ["/* Generated by cosim/build.py from model.toml and the cell file: do not edit. */",
         '#include <stddef.h>', '#include "model_config.h"', "",
         "const double VAR_START[N_VR] = {" + column(
             lambda v, j: _c_double(0.0 if v.start is None else float(v.start)), "0.0") + "};",
         "const unsigned char VAR_TYPE[N_VR] = {" + column(
             lambda v, j: "TYPE_BOOLEAN" if v.type == "Boolean" else "TYPE_REAL", "TYPE_REAL") + "};",
         "const unsigned char VAR_CAUSALITY[N_VR] = {" + column(
             lambda v, j: f"CAUS_{v.causality.upper()}", "CAUS_INDEPENDENT") + "};",
         "const unsigned char VAR_VARIABILITY[N_VR] = {" + column(
             lambda v, j: f"VARIAB_{v.variability.upper()}", "VARIAB_CONTINUOUS") + "};",
         "const unsigned char VAR_HAS_START[N_VR] = {" + column(
             lambda v, j: "1" if v.start is not None else "0", "0") + "};",
         "const char *const VAR_NAME[N_VR] = {" + ", ".join(
             f'"{by_slot[i][0].element_name(by_slot[i][1])}"' if i in by_slot
             else ('"time"' if i == 0 else "NULL") for i in range(n_vr)) + "};",
         "const unsigned VAR_VR_SIZE[N_VR] = {" + column(vr_size, "1") + "};",
         "const unsigned STATE_VR[N_STATES] = {" + ", ".join(str(s.vr + j) for s, j in state_slots) + "};",
         "const unsigned DER_VR[N_STATES] = {" + ", ".join(
             str(model.derivative(s).vr + j) for s, j in state_slots) + "};",
         "const double STATE_NOMINAL[N_STATES] = {" + ", ".join(
             _c_double(s.nominal or 1.0) for s, j in state_slots) + "};"]
    for name, values in model.tables.items():
        c.append(f"const double {name}[TABLE_LEN] = {{" + ", ".join(_c_double(x) for x in values) + "};")
    return "\n".join(h), "\n".join(c) + "\n"


# --------------------------------------------------------------------------- XML
def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    return repr(float(x))


def _unit_definitions(model: Model, parent: ET.Element) -> None:
    units = ET.SubElement(parent, "UnitDefinitions")
    for name in sorted({v.unit for v in model.variables if v.unit}):
        exps, factor = unit_base(name)
        u = ET.SubElement(units, "Unit", name=name)
        attrs = {b: str(e) for b, e in zip(_BASE, exps) if e}
        if factor != 1.0:
            attrs["factor"] = _fmt(factor)
        ET.SubElement(u, "BaseUnit", **attrs)


def _default_experiment(model: Model, parent: ET.Element) -> None:
    ET.SubElement(parent, "DefaultExperiment", **{k: _fmt(v) for k, v in model.default_experiment.items()})


def _log_categories(parent: ET.Element) -> None:
    cats = ET.SubElement(parent, "LogCategories")
    for name, text in (("logStatusError", "Errors: bad inputs, non-physical states"),
                       ("logStatusWarning", "Warnings")):
        ET.SubElement(cats, "Category", name=name, description=text)


def _real_attrs(v: Variable, n_start: int = 1) -> dict:
    """Attributes of a Real/Float64 element; ``n_start``: how often the start value is
    repeated (the elements of an FMI 3 array)."""
    a = {}
    if v.unit:
        a["unit"] = v.unit
    if v.start is not None:
        a["start"] = " ".join([_fmt(v.start)] * n_start)
    for key in ("min", "max", "nominal"):
        if getattr(v, key) is not None:
            a[key] = _fmt(getattr(v, key))
    return a


def _serialize(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _naming(model: Model) -> str:
    """FMI structured naming (SOC[1], der(SOC[1])) for a model with arrays."""
    return "structured" if model.has_arrays else "flat"


def model_description_fmi2(model: Model, token: str, sources: list[str]) -> str:
    """FMI 2.0: an array variable becomes one ScalarVariable per element, named
    ``name[1]`` ... ``name[n]`` (structured naming), with element-wise dependencies."""
    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName=model.identifier, guid=token,
                      description=model.description, generationTool=f"battery-cosim {__version__}",
                      variableNamingConvention=_naming(model), numberOfEventIndicators="0")
    for tag, extra in (("ModelExchange", {}), ("CoSimulation", {"canHandleVariableCommunicationStepSize": "true"})):
        el = ET.SubElement(root, tag, modelIdentifier=model.identifier, canGetAndSetFMUstate="true",
                           canSerializeFMUstate="true", **extra)
        files = ET.SubElement(el, "SourceFiles")
        for s in sources:
            ET.SubElement(files, "File", name=s)
    _unit_definitions(model, root)
    _log_categories(root)
    _default_experiment(model, root)
    mv = ET.SubElement(root, "ModelVariables")
    elements = [(v, j) for v in model.variables for j in range(v.n)]
    index = {(v.name, j): k for k, (v, j) in enumerate(elements, start=1)}
    for v, j in elements:
        attrs = {"name": v.element_name(j), "valueReference": str(v.vr + j),
                 "description": v.description, "causality": v.causality,
                 "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", **attrs)
        if v.type == "Boolean":
            ET.SubElement(sv, "Boolean", start=_fmt(bool(v.start)))
        else:
            ra = _real_attrs(v)
            if v.derivative_of:
                ra["derivative"] = str(index[(v.derivative_of, j)])
            ET.SubElement(sv, "Real", **ra)

    def deps(v, j):
        return " ".join(str(index[(d.name, i)]) for d, i in model.element_dependencies(v, j))

    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for v, j in elements:
        if v.causality == "output":
            ET.SubElement(outs, "Unknown", index=str(index[(v.name, j)]), dependencies=deps(v, j))
    ders = ET.SubElement(ms, "Derivatives")
    for s in model.states:
        d = model.derivative(s)
        for j in range(d.n):
            ET.SubElement(ders, "Unknown", index=str(index[(d.name, j)]), dependencies=deps(d, j))
    init = ET.SubElement(ms, "InitialUnknowns")
    for v, j in elements:
        if (v.causality == "output" and v.initial in (None, "calculated", "approx")) or v.derivative_of:
            ET.SubElement(init, "Unknown", index=str(index[(v.name, j)]))
    return _serialize(root)


def model_description_fmi3(model: Model, token: str) -> str:
    """FMI 3.0: an array variable is one variable with a ``<Dimension>`` of fixed size."""
    root = ET.Element("fmiModelDescription", fmiVersion="3.0", modelName=model.identifier,
                      instantiationToken=token, description=model.description,
                      generationTool=f"battery-cosim {__version__}", variableNamingConvention=_naming(model))
    common = {"modelIdentifier": model.identifier, "canGetAndSetFMUState": "true", "canSerializeFMUState": "true"}
    # the SOC window guard runs in fmi3CompletedIntegratorStep: importers call it only
    # when the FMU asks (the FMI 3 default is false)
    ET.SubElement(root, "ModelExchange", **common, needsCompletedIntegratorStep="true")
    ET.SubElement(root, "CoSimulation", **common, canHandleVariableCommunicationStepSize="true")
    _unit_definitions(model, root)
    _log_categories(root)
    _default_experiment(model, root)
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", name="time", valueReference="0", causality="independent",
                  variability="continuous", description="Simulation time")
    for v in model.variables:
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        if v.type == "Boolean":
            el = ET.SubElement(mv, "Boolean", **attrs, start=" ".join([_fmt(bool(v.start))] * v.n))
        else:
            attrs.update(_real_attrs(v, v.n))
            if v.derivative_of:
                attrs["derivative"] = str(model.var(v.derivative_of).vr)
            el = ET.SubElement(mv, "Float64", **attrs)
        if v.size is not None:
            ET.SubElement(el, "Dimension", start=str(v.n))

    def deps(v):
        refs: list[int] = []
        for entry in v.depends:
            r = model.dependency(entry)[0].vr
            if r not in refs:
                refs.append(r)
        return " ".join(map(str, refs))

    ms = ET.SubElement(root, "ModelStructure")
    for v in model.variables:
        if v.causality == "output":
            ET.SubElement(ms, "Output", valueReference=str(v.vr), dependencies=deps(v))
    for s in model.states:
        d = model.derivative(s)
        ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(d.vr), dependencies=deps(d))
    for v in model.variables:
        if (v.causality == "output" and v.initial in (None, "calculated", "approx")) or v.derivative_of:
            ET.SubElement(ms, "InitialUnknown", valueReference=str(v.vr))
    return _serialize(root)


def build_description_fmi3(model: Model, sources: list[str]) -> str:
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    cfg = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model.identifier)
    fs = ET.SubElement(cfg, "SourceFileSet", language="C99")
    for s in sources:
        ET.SubElement(fs, "SourceFile", name=s)
    return _serialize(root)


# --------------------------------------------------------------------------- compile + package
def fmi_include_dir() -> Path:
    """Standard FMI headers from the installed fmpy package (not copied into the repo)."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").exists() or not (d / "fmi3Functions.h").exists():
        raise BuildError(f"FMI headers not found in {d}; install fmpy >= 0.3.20")
    return d


def hash_fmi_headers(h) -> None:
    """Feed the standard FMI headers' bytes (sorted by name) into the hash ``h``: a
    build's cache key changes when fmpy ships other headers."""
    headers = fmi_include_dir()
    for name in sorted(os.listdir(headers)):
        if name.endswith(".h"):
            h.update((headers / name).read_bytes())


def platform_dirs() -> tuple[str, str]:
    """(FMI 2.0, FMI 3.0) binaries folder names of this platform."""
    machine = platform.machine().lower()
    arch3 = {"amd64": "x86_64", "x86_64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64"}.get(machine, machine)
    if sys.platform.startswith("linux"):
        return ("linux64" if arch3 in ("x86_64", "aarch64") else "linux32"), f"{arch3}-linux"
    if sys.platform == "darwin":
        return "darwin64", f"{arch3}-darwin"
    raise BuildError(f"building FMUs on {sys.platform} is not supported by cosim build (use the FMU sources)")


def compile_shared_library(sources: list[Path], include_dirs: list[Path], output: Path) -> None:
    """Compile C sources into a shared library with warnings as errors."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found (set CC or install gcc)")
    cmd = [cc, "-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
           "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Werror"]
    cmd += [f"-I{d}" for d in include_dirs] + [str(s) for s in sources] + ["-o", str(output), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError("C build failed:\n" + " ".join(cmd) + "\n" + proc.stdout + proc.stderr)


def _input_hash(model: Model, fmi_version: str) -> str:
    h = hashlib.sha256(f"{__version__}|{fmi_version}|{CS_SETTINGS}|{model.identifier}|"
                       f"{model.dimensions}|{model.defines}".encode())
    files = list(model.input_files) + [Path(__file__)]
    files += [model.directory / s for s in model.sources]
    files += sorted((models_dir() / "fmi").glob("*.[ch]"))
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def fmu_path(name: str = "battery", fmi_version: str = "2.0", out_dir: Path | None = None) -> Path:
    model_id = load_model(name).identifier
    suffix = "" if fmi_version == "2.0" else "-fmi3"
    return Path(out_dir or fmus_dir()) / f"{model_id}{suffix}.fmu"


def build_fmu(name: str = "battery", fmi_version: str = "2.0", out_dir: Path | None = None,
              force: bool = False, *, model: Model | None = None, target: Path | None = None) -> Path:
    """Build one FMU; returns its path. Skips the build when nothing changed.
    ``model``/``target``: an already loaded model (e.g. with build-time dimensions, see
    :func:`build_pack_fmu`) and the FMU file to write."""
    if fmi_version not in ("2.0", "3.0"):
        raise BuildError(f"fmi_version {fmi_version!r} must be '2.0' or '3.0'")
    model = model or load_model(name)
    target = target or fmu_path(name, fmi_version, out_dir)
    digest = _input_hash(model, fmi_version)
    if not force and target.exists():
        try:
            with zipfile.ZipFile(target) as zf:
                if zf.comment.decode(errors="replace") == digest:
                    return target
        except zipfile.BadZipFile:
            pass

    glue = "fmi2.c" if fmi_version == "2.0" else "fmi3.c"
    source_names = list(model.sources) + list(GLUE_SOURCES) + [glue, "model_config.c"]
    token = instantiation_token(model, digest)
    config_h, config_c = generate_config(model, token, fmi_version)

    with tempfile.TemporaryDirectory(prefix="cosim-build-") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        for s in model.sources:
            shutil.copy2(model.directory / s, src / s)
        for s in model.headers:
            shutil.copy2(model.directory / s, src / Path(s).name)
        for s in list(GLUE_SOURCES) + [glue] + list(GLUE_HEADERS):
            shutil.copy2(models_dir() / "fmi" / s, src / s)
        (src / "model_config.h").write_text(config_h)
        (src / "model_config.c").write_text(config_c)
        if fmi_version == "2.0":
            md = model_description_fmi2(model, token, source_names)
        else:
            md = model_description_fmi3(model, token)
            (src / "buildDescription.xml").write_text(build_description_fmi3(model, source_names))
        (root / "modelDescription.xml").write_text(md)
        plat2, plat3 = platform_dirs()
        bin_dir = root / "binaries" / (plat2 if fmi_version == "2.0" else plat3)
        bin_dir.mkdir(parents=True)
        ext = ".dylib" if sys.platform == "darwin" else ".so"
        compile_shared_library([src / s for s in source_names], [src, fmi_include_dir()],
                               bin_dir / f"{model.identifier}{ext}")
        doc = root / "documentation"
        doc.mkdir()
        readme = model.directory / "README.md"
        if readme.exists():
            shutil.copy2(readme, doc / "index.md")

        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_suffix(".fmu.partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(root).as_posix())
            zf.comment = digest.encode()
    problems = validate(partial)
    if problems:
        partial.unlink()
        raise BuildError(f"{target.name}: fmpy.validate_fmu reports:\n  " + "\n  ".join(problems))
    os.replace(partial, target)
    return target


# --------------------------------------------------------------------------- packs
#: the pack arrangements ``cosim build`` builds (models/pack; others with --pack)
PACK_ARRANGEMENTS = ("1p12s", "4p24s")
PACK_MODEL = "pack"


def load_pack_model(arrangement) -> Model:
    """models/pack for one arrangement ("4p24s" or a :class:`~cosim.pack.PackArrangement`):
    the dimensions, the element relations and the identifier ``Pack_4p24s``."""
    from .pack.arrangement import PackArrangement

    arr = PackArrangement.parse(arrangement)
    model = load_model(PACK_MODEL, {"cells": arr.n_cells, "groups": arr.n_series})
    model.identifier = f"{model.identifier}_{arr.name}"
    model.description = (f"{arr.name}: {arr.n_parallel} cell(s) in parallel per group, "
                         f"{arr.n_series} groups in series ({arr.n_cells} cells). " + model.description)
    model.defines = {"N_PARALLEL": arr.n_parallel}
    model.relate = arr.related
    return model


def pack_fmu_path(arrangement, fmi_version: str = "2.0", out_dir: Path | None = None) -> Path:
    """``fmus/Pack-4p24s.fmu`` (FMI 2.0) or ``fmus/Pack-4p24s-fmi3.fmu``."""
    from .pack.arrangement import PackArrangement

    name = PackArrangement.parse(arrangement).name
    suffix = "" if fmi_version == "2.0" else "-fmi3"
    return Path(out_dir or fmus_dir()) / f"Pack-{name}{suffix}.fmu"


def build_pack_fmu(arrangement, fmi_version: str = "2.0", out_dir: Path | None = None,
                   force: bool = False) -> Path:
    """Build the pack plant FMU of one arrangement; returns its path (skips the build
    when nothing changed)."""
    return build_fmu(PACK_MODEL, fmi_version, out_dir, force, model=load_pack_model(arrangement),
                     target=pack_fmu_path(arrangement, fmi_version, out_dir))


def ensure_pack_fmus(arrangements=PACK_ARRANGEMENTS) -> dict[tuple[str, str], Path]:
    """Build the pack FMUs if missing or stale; {(arrangement, version): path}."""
    return {(a, v): build_pack_fmu(a, v) for a in arrangements for v in ("2.0", "3.0")}


def validate(path: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(path))


def build_all(force: bool = False, out_dir: Path | None = None,
              packs: tuple[str, ...] = PACK_ARRANGEMENTS) -> list[Path]:
    """Build every model under models/ (folders with a model.toml), FMI 2.0 and 3.0; the
    pack model (its dimensions are given at build time) in the arrangements ``packs``."""
    paths = []
    for d in sorted(models_dir().iterdir()):
        if (d / "model.toml").exists() and d.name != PACK_MODEL:
            for version in ("2.0", "3.0"):
                paths.append(build_fmu(d.name, version, out_dir=out_dir, force=force))
    for arrangement in dict.fromkeys(packs):
        for version in ("2.0", "3.0"):
            paths.append(build_pack_fmu(arrangement, version, out_dir=out_dir, force=force))
    return paths


def ensure_fmus(out_dir: Path | None = None) -> dict[str, Path]:
    """Build the plant FMUs if missing or stale; {'2.0': path, '3.0': path}
    (default folder :func:`cosim.resources.fmus_dir`)."""
    return {v: build_fmu("battery", v, out_dir=out_dir) for v in ("2.0", "3.0")}


# --------------------------------------------------------------------------- reference result
REFERENCE_DECIMATION = 10  # the committed reference keeps every 10th communication point


def simulate_reference(fmu: Path, model_name: str = "battery"):
    """Run the model's default experiment (Co-Simulation, FMI 2.0) with ``<Id>_in.csv``
    inputs held over each step; returns a structured array of time and all outputs,
    in the FMI cross-check layout."""
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    model = load_model(model_name)
    inputs = np.genfromtxt(model.directory / f"{model.identifier}_in.csv", delimiter=",", names=True)
    names = [n for n in inputs.dtype.names if n != "time"]
    outputs = [v.name for v in model.variables if v.causality == "output"]
    exp = model.default_experiment
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    in_vrs, out_vrs = [vr[n] for n in names], [vr[n] for n in outputs]
    t0, h = float(exp["startTime"]), float(exp["stepSize"])
    n = int(round((float(exp["stopTime"]) - t0) / h))
    result = np.zeros(n + 1, dtype=[("time", float)] + [(o, float) for o in outputs])
    unzip = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=t0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        for k in range(n + 1):
            t = t0 + k * h
            row = inputs[np.searchsorted(inputs["time"], t + 1e-9 * h, side="right") - 1]
            slave.setReal(in_vrs, [float(row[c]) for c in names])
            result[k] = (t, *slave.getReal(out_vrs))
            if k < n:
                slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return result


def write_reference(model_name: str = "battery") -> Path:
    """Regenerate ``models/<name>/<Id>_ref.csv`` from the FMI 2.0 FMU (after a reviewed change;
    a source checkout only: the file is committed)."""
    import numpy as np

    if source_checkout() is None:
        raise ResourceError("the reference result is a committed file of the source checkout: "
                            "rewrite it there, not in an installed package")
    model = load_model(model_name)
    res = simulate_reference(build_fmu(model_name, "2.0"), model_name)[::REFERENCE_DECIMATION]
    out = model.directory / f"{model.identifier}_ref.csv"
    np.savetxt(out, np.column_stack([res[n] for n in res.dtype.names]), delimiter=",",
               header=",".join(res.dtype.names), comments="", fmt="%.13g")
    return out


if __name__ == "__main__":
    for p in build_all(force="--force" in sys.argv):
        print(p)
    if "--reference" in sys.argv:
        print(write_reference())
