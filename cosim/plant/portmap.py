"""Port-map files: how a foreign plant FMU's variables map to the controller's signals.

The controllers (:mod:`cosim.control`) speak one language, the *canonical signals* of
this project's plant (SI units, the paper's current sign). A plant FMU exported by
another tool (Dymola, OpenModelica, Simulink, PyBaMM via pythonfmu, ...) has its own
names, units and sign conventions. A port-map file (TOML) states the correspondence;
:class:`PlantMap` reads and checks it and :class:`MappedPlant` applies it *on the
connections of the master* (a :class:`cosim.ports.PortMap` gain/offset per connection),
so nothing in the controllers changes.

Canonical signals
=================

=========  =======  ==========  ===========================================================
section    signal   unit        meaning
=========  =======  ==========  ===========================================================
outputs    V_t      V           terminal voltage (required)
outputs    T        K           cell temperature (required)
outputs    SOC      1           state of charge; used by ``check-plant`` and the tests, never
                                by the controllers (optional)
inputs     I        A           cell current, > 0 discharge, < 0 charge (required)
inputs     T_inf    K           cooling (coolant/ambient) temperature; Mode 2 needs it
inputs     f        W           heat of a thermal fault (fault injection; optional)
initial    SOC      1           parameter that sets the initial SOC (optional)
initial    T        K           parameter that sets the initial temperature (optional)
=========  =======  ==========  ===========================================================

File format
===========

::

    [plant]
    name = "ThermalEcm2RC"        # informative
    fmu = "ThermalEcm2RC.fmu"     # optional default FMU, relative to this file
    interface = "me"              # optional: "cs" or "me"; default as FmuBlock picks it:
                                  # Co-Simulation if the FMU has it, else Model Exchange

    [outputs.V_t]
    variable = "u_term"           # FMU variable name (required)
    unit = "V"                    # unit of the FMU variable (optional, see below)

    [outputs.T]
    variable = "t_cell"
    unit = "degC"

    [inputs.I]
    variable = "i_chg"
    unit = "A"
    sign = -1                     # the FMU's current is positive on charge

    [initial.SOC]
    variable = "soc_init_pct"
    unit = "%"

    [parameters]                  # literal start values, in the FMU's own units
    capacity_Ah = 1.089

    [limits]                      # ratings for ``cosim identify`` (keys of a cell file's
    V_min_V = 2.0                 # [limits], SI units; V_min_V and V_max_V required there,
    V_max_V = 3.6                 # the others default to the project cell's values)
    I_charge_max_A = 4.0

One relation holds for every entry, in both directions::

    canonical value = sign * convert(FMU value)

``convert`` is the unit conversion from the FMU variable's unit to the canonical unit
(:func:`cosim.ports.unit_conversion`), or ``scale * x + offset`` when ``scale``/``offset``
are given instead (for units the registry does not know). For an input the master
applies the inverse, ``FMU value = convert^-1(canonical / sign)``. The FMU's unit is the
one its model description declares; ``unit`` in the map must agree with it, and is
needed when the FMU declares none (without either, the canonical unit is assumed and the
check says so).
"""
from __future__ import annotations

import difflib
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from cosim.blocks import Block
from cosim.ports import PortMap, UnitError, known_unit, unit_conversion

__all__ = ["CANONICAL", "LIMIT_KEYS", "Finding", "MappedPlant", "PlantMap", "PortMapError", "PortSpec",
           "RestStart", "rest_start"]

#: (section, signal) -> (canonical unit, meaning, required)
CANONICAL: dict[tuple[str, str], tuple[str, str, bool]] = {
    ("outputs", "V_t"): ("V", "terminal voltage", True),
    ("outputs", "T"): ("K", "cell temperature", True),
    ("outputs", "SOC"): ("1", "state of charge (checks and tests only)", False),
    ("inputs", "I"): ("A", "cell current, > 0 discharge, < 0 charge", True),
    ("inputs", "T_inf"): ("K", "cooling temperature", False),
    ("inputs", "f"): ("W", "fault heat", False),
    ("initial", "SOC"): ("1", "initial state of charge", False),
    ("initial", "T"): ("K", "initial cell temperature", False),
}
_SECTIONS = ("plant", "outputs", "inputs", "initial", "parameters", "limits")
#: keys of the optional [limits] table: the cell file's [limits] (ratings the user gives;
#: ``cosim identify`` needs V_min_V and V_max_V)
LIMIT_KEYS = ("V_min_V", "V_max_V", "I_charge_max_A", "T_charge_max_K", "T_safe_max_K")
_ENTRY_KEYS = {"variable", "unit", "sign", "scale", "offset", "description"}
_REAL = ("Real", "Float64", "Float32")


class PortMapError(ValueError):
    """A port-map file that cannot be used; the message names the file, key and variable."""


@dataclass(frozen=True)
class Finding:
    """One result of checking a map against an FMU: ``level`` is "error", "warning" or
    "info"; ``key`` the map key ("[outputs.T]"); ``message`` says what and how to fix it."""

    level: str
    key: str
    message: str

    def __str__(self):
        return f"{self.level.upper():7s} {self.key}: {self.message}"


@dataclass
class PortSpec:
    """One entry of a map: canonical ``signal`` of ``section`` <-> FMU ``variable``.

    ``unit``: the FMU variable's unit as the map states it (None: not stated);
    ``declared_unit``: the unit the FMU declares (set by :meth:`PlantMap.findings` /
    :meth:`PlantMap.instantiate`); ``sign``: +1 or -1; ``scale``/``offset``: explicit
    conversion instead of units.
    """

    section: str
    signal: str
    variable: str
    unit: str | None = None
    sign: int = 1
    scale: float | None = None
    offset: float | None = None
    declared_unit: str | None = None
    key: str = ""
    source: str = "<map>"

    @property
    def canonical_unit(self) -> str:
        return CANONICAL[(self.section, self.signal)][0]

    @property
    def fmu_unit(self) -> str | None:
        """Effective unit of the FMU variable (declared, else the map's)."""
        return self.declared_unit or self.unit

    def to_canonical(self) -> PortMap:
        """The map FMU value -> canonical value (a :class:`~cosim.ports.PortMap` that
        carries both units when they are known, so the master checks them)."""
        cu = self.canonical_unit
        fu = self.fmu_unit
        if self.scale is not None or self.offset is not None:
            g = 1.0 if self.scale is None else float(self.scale)
            o = 0.0 if self.offset is None else float(self.offset)
            return PortMap(self.sign * g, self.sign * o, self.declared_unit, cu)
        if fu is None or fu == cu:
            return PortMap(float(self.sign), 0.0, self.declared_unit, cu)
        try:
            g, o = unit_conversion(fu, cu)
        except UnitError as e:
            raise PortMapError(f"{self.source} {self.key}: variable {self.variable!r} in "
                               f"{fu!r} cannot be converted to the canonical {cu!r} ({e}); "
                               f"give scale/offset instead of unit") from None
        return PortMap(self.sign * g, self.sign * o, fu, cu)

    def from_canonical(self) -> PortMap:
        """The map canonical value -> FMU value (for inputs and parameters)."""
        return self.to_canonical().inverse()


def _variables(fmu) -> dict[str, Any]:
    """name -> fmpy ScalarVariable of an FMU path or model description."""
    from fmpy import read_model_description

    # leniently, as FmuBlock reads it: fmpy's semantic checks are check-plant's WARN lines
    md = fmu if hasattr(fmu, "modelVariables") else read_model_description(os.fspath(fmu), validate=False)
    return {v.name: v for v in md.modelVariables}, md


def _unit_of(v) -> str | None:
    u = getattr(v, "unit", None)
    if u is None and getattr(v, "declaredType", None) is not None:
        u = getattr(v.declaredType, "unit", None)
    return u or None


class PlantMap:
    """A parsed port-map file (see the module docstring for the format).

    ``ports``: {(section, signal): PortSpec}; ``parameters``: {FMU variable: value};
    ``plant``: the [plant] table; ``path``: the file (None for an in-memory map).
    """

    def __init__(self, data: Mapping[str, Any], source: str = "<map>", path: Path | None = None):
        self.source = source
        self.path = path
        unknown = set(data) - set(_SECTIONS)
        if unknown:
            raise PortMapError(f"{source}: unknown section(s) {sorted(unknown)}; the sections are "
                               f"{', '.join('[' + s + ']' for s in _SECTIONS)}")
        self.plant = dict(data.get("plant", {}))
        self.ports: dict[tuple[str, str], PortSpec] = {}
        for section in ("outputs", "inputs", "initial"):
            table = data.get(section, {})
            if not isinstance(table, Mapping):
                raise PortMapError(f"{source}: [{section}] must be a table")
            for signal, entry in table.items():
                key = f"[{section}.{signal}]"
                if (section, signal) not in CANONICAL:
                    known = [s for (sec, s) in CANONICAL if sec == section]
                    raise PortMapError(f"{source} {key}: {signal!r} is not a canonical {section[:-1] if section != 'initial' else 'initial'} "
                                       f"signal; known: {', '.join(known)}")
                self.ports[(section, signal)] = self._entry(entry, section, signal, key)
        for (section, signal), (_, meaning, required) in CANONICAL.items():
            if required and (section, signal) not in self.ports:
                raise PortMapError(f"{source}: [{section}.{signal}] ({meaning}) is required")
        params = data.get("parameters", {})
        if not isinstance(params, Mapping):
            raise PortMapError(f"{source}: [parameters] must be a table of name = value")
        for k, v in params.items():
            if not isinstance(v, (int, float, bool, str)):
                raise PortMapError(f"{source} [parameters]: {k!r} = {v!r} must be a number, "
                                   f"boolean or string")
        self.parameters: dict[str, Any] = dict(params)
        limits = data.get("limits", {})
        if not isinstance(limits, Mapping):
            raise PortMapError(f"{source}: [limits] must be a table of key = value")
        for k, v in limits.items():
            if k not in LIMIT_KEYS:
                close = difflib.get_close_matches(k, LIMIT_KEYS, n=1)
                raise PortMapError(f"{source} [limits]: unknown key {k!r}"
                                   f"{' (did you mean ' + repr(close[0]) + '?)' if close else ''}; "
                                   f"the keys are those of a cell file's [limits]: {', '.join(LIMIT_KEYS)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise PortMapError(f"{source} [limits]: {k} = {v!r} must be a positive number "
                                   f"(SI units: V, A, K)")
        if "V_min_V" in limits and "V_max_V" in limits and not limits["V_min_V"] < limits["V_max_V"]:
            raise PortMapError(f"{source} [limits]: V_min_V = {limits['V_min_V']} must be below "
                               f"V_max_V = {limits['V_max_V']}")
        #: the [limits] table (cell ratings, SI units), possibly empty
        self.limits: dict[str, float] = {k: float(v) for k, v in limits.items()}
        interface = self.plant.get("interface")
        if interface is not None and interface not in ("cs", "me"):
            raise PortMapError(f"{source} [plant]: interface must be 'cs' or 'me', got {interface!r}")

    def _entry(self, entry, section, signal, key) -> PortSpec:
        src = self.source
        if isinstance(entry, str):
            entry = {"variable": entry}
        if not isinstance(entry, Mapping):
            raise PortMapError(f"{src} {key}: expected a table with 'variable' (and unit, sign, ...)")
        bad = set(entry) - _ENTRY_KEYS
        if bad:
            raise PortMapError(f"{src} {key}: unknown key(s) {sorted(bad)}; allowed: "
                               f"{', '.join(sorted(_ENTRY_KEYS))}")
        var = entry.get("variable")
        if not isinstance(var, str) or not var:
            raise PortMapError(f"{src} {key}: 'variable' (the FMU variable name) is required")
        sign = entry.get("sign", 1)
        if sign not in (1, -1):
            raise PortMapError(f"{src} {key}: sign must be 1 or -1, got {sign!r}")
        unit = entry.get("unit")
        if unit is not None and not isinstance(unit, str):
            raise PortMapError(f"{src} {key}: unit must be a string, got {unit!r}")
        scale, offset = entry.get("scale"), entry.get("offset")
        for name, val in (("scale", scale), ("offset", offset)):
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val)):
                raise PortMapError(f"{src} {key}: {name} must be a finite number, got {val!r}")
        if scale is not None and scale == 0:
            raise PortMapError(f"{src} {key}: scale must not be zero")
        cu = CANONICAL[(section, signal)][0]
        if (scale is not None or offset is not None) and unit is not None and unit != cu:
            raise PortMapError(f"{src} {key}: give either unit = {unit!r} (converted to {cu!r}) "
                               f"or scale/offset, not both")
        if unit is not None and scale is None and offset is None:
            if not known_unit(unit):
                raise PortMapError(f"{src} {key}: unit {unit!r} of variable {var!r} is not in the "
                                   f"unit registry; use scale/offset (canonical = scale * x + offset)")
            try:
                unit_conversion(unit, cu)
            except UnitError:
                raise PortMapError(f"{src} {key}: unit {unit!r} of variable {var!r} has not the "
                                   f"dimension of the canonical {cu!r}") from None
        return PortSpec(section, signal, var, unit, int(sign),
                        None if scale is None else float(scale),
                        None if offset is None else float(offset), key=key, source=src)

    # ---- construction ---------------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike) -> "PlantMap":
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise PortMapError(f"no port-map file at {p}") from None
        except tomllib.TOMLDecodeError as e:
            raise PortMapError(f"{p}: not valid TOML: {e}") from None
        return cls(data, source=str(p), path=p)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<map>") -> "PlantMap":
        return cls(data, source=source)

    # ---- queries ---------------------------------------------------------------------
    def has(self, section: str, signal: str) -> bool:
        return (section, signal) in self.ports

    def spec(self, section: str, signal: str) -> PortSpec:
        try:
            return self.ports[(section, signal)]
        except KeyError:
            raise KeyError(f"{self.source}: no [{section}.{signal}] in the map") from None

    @property
    def interface(self) -> str | None:
        """[plant] interface ("cs" or "me"), or None: chosen from the FMU
        (:meth:`interface_of`)."""
        return self.plant.get("interface")

    def interface_of(self, fmu) -> str:
        """The interface used for ``fmu`` (path or fmpy model description): the map's
        [plant] interface, else as :class:`~cosim.fmu.FmuBlock` picks it - Co-Simulation if
        the FMU has it, else Model Exchange."""
        if self.interface is not None:
            return self.interface
        md = fmu if hasattr(fmu, "modelVariables") else _variables(fmu)[1]
        return "cs" if md.coSimulation is not None or md.modelExchange is None else "me"

    def fmu_path(self, fmu: str | os.PathLike | None = None) -> Path:
        """The FMU to use: ``fmu`` if given, else [plant] fmu relative to the map file."""
        if fmu is not None:
            return Path(fmu)
        rel = self.plant.get("fmu")
        if rel is None:
            raise PortMapError(f"{self.source}: no FMU given and no [plant] fmu = ... in the map")
        base = self.path.parent if self.path is not None else Path.cwd()
        return (base / rel).resolve()

    # ---- static checks against an FMU ---------------------------------------------
    def findings(self, fmu) -> list[Finding]:
        """Check the map against an FMU (path or fmpy model description): variables exist,
        have a usable causality and type, and units are compatible. Sets each spec's
        ``declared_unit``. Returns the findings (errors first)."""
        variables, md = _variables(fmu)
        out: list[Finding] = []
        if md.coSimulation is None and md.modelExchange is None:
            out.append(Finding("error", "[plant]", "the FMU declares neither a Co-Simulation nor a "
                               "Model Exchange interface"))
        elif self.interface == "cs" and md.coSimulation is None:
            out.append(Finding("error", "[plant]", "interface = \"cs\", but the FMU has no "
                               "Co-Simulation interface; remove the line (or set \"me\") to "
                               "integrate its Model Exchange interface"))
        elif self.interface == "me" and md.modelExchange is None:
            out.append(Finding("error", "[plant]", "interface = \"me\", but the FMU has no Model "
                               "Exchange interface; remove the line to co-simulate it"))
        elif self.interface is None and md.coSimulation is None:
            out.append(Finding("info", "[plant]", "the FMU has Model Exchange only: the master "
                               "integrates it (its Dormand-Prince/RODAS3 solver)"))
        for (section, signal), spec in self.ports.items():
            v = variables.get(spec.variable)
            meaning = CANONICAL[(section, signal)][1]
            if v is None:
                close = difflib.get_close_matches(spec.variable, list(variables), n=3)
                hint = f"; close matches: {', '.join(close)}" if close else ""
                out.append(Finding("error", spec.key, f"the FMU has no variable {spec.variable!r} "
                                   f"({meaning}){hint}"))
                continue
            spec.declared_unit = _unit_of(v)
            if v.type not in _REAL:
                out.append(Finding("error", spec.key, f"{spec.variable!r} is {v.type}; a mapped "
                                   f"signal must be Real/Float64"))
            caus, var = v.causality, v.variability
            if section == "outputs" and caus != "output":
                lvl = "warning" if caus == "local" else "error"
                out.append(Finding(lvl, spec.key, f"{spec.variable!r} has causality {caus}, not "
                                   f"output ({meaning})"))
            elif section == "inputs" and not (caus == "input" or (caus == "parameter" and var == "tunable")):
                out.append(Finding("error", spec.key, f"{spec.variable!r} has causality {caus}"
                                   f"{' (' + var + ')' if caus == 'parameter' else ''}; the "
                                   f"{meaning} must be an input (or a tunable parameter)"))
            elif section == "initial" and not self._settable(v):
                out.append(Finding("error", spec.key, f"{spec.variable!r} (causality {caus}, "
                                   f"initial {v.initial}) cannot be set before initialization"))
            out.extend(self._unit_findings(spec))
        for name, value in self.parameters.items():
            v = variables.get(name)
            if v is None:
                close = difflib.get_close_matches(name, list(variables), n=3)
                hint = f"; close matches: {', '.join(close)}" if close else ""
                out.append(Finding("error", f"[parameters] {name}", f"the FMU has no variable "
                                   f"{name!r}{hint}"))
            elif not self._settable(v):
                out.append(Finding("error", f"[parameters] {name}", f"{name!r} (causality "
                                   f"{v.causality}, initial {v.initial}) cannot be set"))
        out.sort(key=lambda f: {"error": 0, "warning": 1, "info": 2}[f.level])
        return out

    @staticmethod
    def _settable(v) -> bool:
        if v.causality in ("parameter", "input"):
            return v.variability != "constant"
        return v.initial in ("exact", "approx") and v.variability != "constant"

    def _unit_findings(self, spec: PortSpec) -> list[Finding]:
        out = []
        du, mu, cu = spec.declared_unit, spec.unit, spec.canonical_unit
        explicit = spec.scale is not None or spec.offset is not None
        if du and mu and du != mu:
            out.append(Finding("error", spec.key, f"the map says unit {mu!r} but the FMU declares "
                               f"{spec.variable!r} in {du!r}"))
            return out
        if explicit:
            out.append(Finding("info", spec.key, f"explicit conversion: canonical [{cu}] = "
                               f"{spec.sign} * ({spec.scale if spec.scale is not None else 1.0} * "
                               f"{spec.variable} + {spec.offset or 0.0})"))
            return out
        eff = du or mu
        if eff is None:
            out.append(Finding("warning", spec.key, f"neither the FMU nor the map gives a unit for "
                               f"{spec.variable!r}: assumed {cu!r}"))
            return out
        if not known_unit(eff):
            out.append(Finding("error", spec.key, f"unit {eff!r} of {spec.variable!r} is not in the "
                               f"unit registry; give scale/offset"))
            return out
        try:
            g, o = unit_conversion(eff, cu)
        except UnitError:
            out.append(Finding("error", spec.key, f"{spec.variable!r} is in {eff!r}, which cannot be "
                               f"converted to the canonical {cu!r} ({CANONICAL[(spec.section, spec.signal)][1]})"))
            return out
        if (g, o) != (1.0, 0.0) or spec.sign != 1:
            out.append(Finding("info", spec.key, f"{spec.variable} [{eff}] -> {spec.signal} [{cu}]: "
                               f"x * {spec.sign * g:.6g} + {spec.sign * o + 0.0:.6g}"))
        return out

    # ---- applying the map ---------------------------------------------------------
    def instantiate(self, fmu: str | os.PathLike | None = None, name: str = "plant", *,
                    soc0: float | None = None, T0: float | None = None,
                    start: Mapping[str, Any] | None = None, extra_outputs=(),
                    **fmu_kwargs) -> "MappedPlant":
        """An :class:`~cosim.fmu.FmuBlock` for the plant with the mapped inputs and outputs,
        the map's parameters, and the initial state ``soc0`` [1] / ``T0`` [K] converted
        through [initial.SOC] / [initial.T]; returned wrapped in a :class:`MappedPlant`.
        Raises :class:`PortMapError` listing every error finding."""
        from cosim.fmu import FmuBlock

        path = self.fmu_path(fmu)
        if not path.is_file():
            raise PortMapError(f"{self.source}: no FMU at {path}")
        errors = [f for f in self.findings(path) if f.level == "error"]
        if errors:
            raise PortMapError(f"{self.source} does not fit {path.name}:\n" +
                               "\n".join(f"  {f}" for f in errors))
        values: dict[str, Any] = dict(self.parameters)
        applied: dict[str, float | None] = {}
        notes: list[str] = []
        for sig, val in (("SOC", soc0), ("T", T0)):
            if val is None:
                applied[sig] = None
                continue
            if not self.has("initial", sig):
                # the plant starts from its own start values; say so instead of failing
                applied[sig] = None
                notes.append(f"{self.source}: an initial {sig} = {val:g} was asked for but the map "
                             f"has no [initial.{sig}]: the plant starts from its own start values")
                warnings.warn(notes[-1], stacklevel=2)
                continue
            spec = self.spec("initial", sig)
            values[spec.variable] = spec.from_canonical().apply(float(val))
            applied[sig] = float(val)
        values.update(start or {})
        ins = [s.variable for (sec, _), s in self.ports.items() if sec == "inputs"]
        outs: list[str] = []
        for (sec, _), s in self.ports.items():  # a variable may serve two signals: one port
            if sec == "outputs" and s.variable not in outs:
                outs.append(s.variable)
        outs += [o for o in extra_outputs if o not in outs]
        # interface=: the caller's choice over the map's (e.g. a pack wiring needs "me")
        interface = fmu_kwargs.pop("interface", None) or self.interface_of(path)
        block = FmuBlock(name, path, inputs=ins, outputs=outs, start=values,
                         interface=interface, **fmu_kwargs)
        mp = MappedPlant(self, block)
        mp.initial_applied = applied
        mp.notes = notes
        return mp


class MappedPlant:
    """A plant FMU block together with its map: connects it to canonical signals.

    ``block``: the :class:`~cosim.fmu.FmuBlock` (add it to the system);
    ``name``: its block name.
    """

    def __init__(self, pmap: PlantMap, block):
        self.map = pmap
        self.block = block
        self.name = block.name
        #: {"SOC": value or None, "T": value or None}: the initial state set through
        #: [initial.*] (canonical units); None = the plant's own start value
        self.initial_applied: dict[str, float | None] = {"SOC": None, "T": None}
        #: messages about requests that could not be applied (no [initial.*] entry)
        self.notes: list[str] = []

    def initial_state(self, result) -> dict[str, float | None]:
        """The initial state the plant really had in a run (canonical units, from the first
        recorded sample of its outputs; None when the map has no such output): what to
        report to a controller (``soc0``) when the map has no [initial.*]."""
        out = {}
        for sig in ("SOC", "T", "V_t"):
            out[sig] = float(self.signal(result, sig)[0]) if self.map.has("outputs", sig) else None
        return out

    def port(self, section: str, signal: str) -> str:
        """The master's name of the FMU port of a canonical signal ("plant.t_cell")."""
        return f"{self.name}.{self.map.spec(section, signal).variable}"

    def connect_output(self, system, signal: str, dst: str) -> None:
        """Connect the plant output of canonical ``signal`` to ``dst`` (canonical units)."""
        spec = self.map.spec("outputs", signal)
        system.connect(self.port("outputs", signal), dst, spec.to_canonical())

    def connect_input(self, system, src: str, signal: str) -> None:
        """Connect ``src`` (canonical units) to the plant input of canonical ``signal``."""
        spec = self.map.spec("inputs", signal)
        system.connect(src, self.port("inputs", signal), spec.from_canonical())

    def connect_charger(self, system, charger: str = "charger", *, coolant: bool = True,
                        current_feedback: str = "command", rest_steps: int = 1) -> None:
        """Wire a charger with inputs I, V_t, T and outputs I_cmd, T_inf_cmd (such as
        :class:`cosim.control.ChargeController`): plant V_t, T -> charger; charger I_cmd ->
        plant I; T_inf_cmd -> plant T_inf (if mapped and ``coolant``); the charger's I is
        its own previous command (``current_feedback="command"``, the master cuts that
        self-loop) or nothing (``None``).

        The loop starts with ``rest_steps`` (default 1) rest steps of the charger's period
        at zero current before the charger sees its first measurement (:func:`rest_start`):
        a foreign plant's outputs at t = 0 may not yet reflect its start parameters (it
        applies them at its first step), and the estimator initialises its SOC from the
        first voltage it sees. ``rest_steps=0`` connects the charger from t = 0."""
        self.connect_output(system, "V_t", f"{charger}.V_t")
        self.connect_output(system, "T", f"{charger}.T")
        self.connect_input(system, f"{charger}.I_cmd", "I")
        if coolant and self.map.has("inputs", "T_inf"):
            self.connect_input(system, f"{charger}.T_inf_cmd", "T_inf")
        if current_feedback == "command":
            system.connect(f"{charger}.I_cmd", f"{charger}.I")
        elif current_feedback is not None:
            raise ValueError(f"current_feedback must be 'command' or None, got {current_feedback!r}")
        if rest_steps:
            rest_start(system, charger, rest_steps)

    def at(self, system, time: float, signal: str, value: float):
        """Schedule: at ``time`` [s] set the plant input of canonical ``signal`` to
        ``value`` (canonical units, e.g. ``f`` = 5 W, ``T_inf`` = 288.15 K)."""
        spec = self.map.spec("inputs", signal)
        return system.at(time, self.port("inputs", signal), spec.from_canonical().apply(float(value)))

    def set_input(self, signal: str, value: float) -> None:
        """Start value of an unconnected plant input, in canonical units."""
        spec = self.map.spec("inputs", signal)
        self.block.set(spec.variable, spec.from_canonical().apply(float(value)))

    def signal(self, result, signal: str, section: str = "outputs"):
        """Canonical values of a plant port from a :class:`~cosim.master.Result`."""
        spec = self.map.spec(section, signal)
        pm = spec.to_canonical()
        return pm.gain * result[self.port(section, signal)] + pm.offset


class RestStart(Block):
    """A charger block that starts ``steps`` of its periods late: over them it holds its
    ``initial_outputs`` (zero current, its nominal coolant temperature) and sees nothing;
    at its first real tick it is started (``start``) with the measurement of that tick.

    Why: the estimator of :class:`cosim.control.ChargeController` initialises its SOC by
    inverting the OCV at the first voltage it is given. A plant that applies its start
    parameters at its first step shows its own defaults at t = 0; one rest step at zero
    current gives the charger a real rest voltage instead (at rest no charge moves, so the
    SOC the estimator reads is the plant's start SOC). Cost: ``steps`` periods of charge time.

    It stands in for the charger in the system (same name, ports, units, feedthrough,
    period); attributes it does not have itself are those of the charger (``inner``), so
    events and reads of the charger's attributes reach it.
    """

    _OWN = frozenset({"inner", "name", "period", "inputs", "outputs", "units", "feedthrough",
                      "initial_outputs", "steps", "allow_nonfinite", "_left", "_started"})

    def __init__(self, inner, steps: int = 1):
        if int(steps) != steps or steps < 1:
            raise ValueError(f"rest steps must be a positive integer, got {steps!r}")
        io = getattr(inner, "initial_outputs", None)
        if io is None:
            raise ValueError(f"{inner!r} declares no initial_outputs: nothing to hold during the "
                             f"rest step(s)")
        set_ = object.__setattr__
        set_(self, "inner", inner)
        set_(self, "steps", int(steps))
        for k in ("name", "period", "inputs", "outputs", "units", "feedthrough"):
            set_(self, k, getattr(inner, k))
        set_(self, "initial_outputs", tuple(io))
        # an output whose declared initial value is not finite (e.g. "no estimate yet") is
        # published as such during the rest: intended, not a numerical failure
        own = getattr(inner, "allow_nonfinite", ())
        nan_ports = tuple(p for p, x in zip(inner.outputs, io) if not math.isfinite(x))
        set_(self, "allow_nonfinite", own if own is True else tuple(own) + nan_ports)
        set_(self, "_left", int(steps))
        set_(self, "_started", False)

    def __getattr__(self, name):  # only for names the wrapper does not have
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(object.__getattribute__(self, "inner"), name)

    def __setattr__(self, name, value):
        if name in RestStart._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)

    def start(self, t0, u):
        object.__setattr__(self, "_left", self.steps)
        object.__setattr__(self, "_started", False)
        return self.initial_outputs

    def step(self, t, dt, u):
        if self._left > 0:
            object.__setattr__(self, "_left", self._left - 1)
            return self.initial_outputs
        inner = self.inner
        if not self._started:
            object.__setattr__(self, "_started", True)
            inner.start(t, u)
        return inner.step(t, dt, u)

    def finish(self):
        self.inner.finish()

    def __repr__(self):
        return f"RestStart({self.inner!r}, steps={self.steps})"


def rest_start(system, charger: str = "charger", steps: int = 1) -> RestStart:
    """Make the charger block ``charger`` of ``system`` start after ``steps`` rest steps at
    zero current (:class:`RestStart`, in its place in the system); returns the wrapper.
    Idempotent: a charger already wrapped keeps its wrapper."""
    blk = system.blocks.get(charger)
    if blk is None:
        raise KeyError(f"no block {charger!r} in the system (add the charger before connecting it)")
    if isinstance(blk, RestStart):
        return blk
    if getattr(system, "_started", False):
        raise RuntimeError(f"rest_start({charger!r}): the system has already started")
    wrapper = RestStart(blk, steps)
    system.blocks[charger] = wrapper
    return wrapper
