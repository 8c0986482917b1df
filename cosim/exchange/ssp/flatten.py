"""Flattening an SSD tree (nested systems, system connectors, parameter bindings) into the
FMU blocks and connections of one master :class:`~cosim.master.System`.

Names keep the hierarchy: the component ``circuit`` in system ``SCSystem`` of the root
system ``Root`` is ``Root.SCSystem.circuit`` and its connector ``u`` the signal
``Root.SCSystem.circuit.u``. (The master's block names may not contain '.', so the block
is named ``Root__SCSystem__circuit``; :mod:`.run` names the results by the hierarchy.)

Connections through system connectors are followed to the FMU connector that drives
them; the unit conversions and linear transformations of every hop are composed into
one :class:`~cosim.ports.PortMap` (per hop: unit conversion first, then the linear
transformation - SSP 2.0, ssc:LinearTransformation documentation; no unit conversion
where ``suppressUnitConversion="true"``). A connection is oriented by the causality of
its ends (a few tools write start/end the other way round); two driving or two driven
ends are refused.

Parameter values, precedence (SSP standard 1.0 and 2.0, the ParameterBindings element of
the System Structure Description chapter; the normative text is repeated in the
documentation of ssd:TParameterBindings/ssd:ParameterBinding in
SystemStructureDescription.xsd of both versions, as shipped by pyssp-standard):

* several bindings of one element: a later binding in document order wins over an
  earlier one;
* bindings on several levels: the higher level wins (a system's binding over those of its
  sub-systems and components);
* names in a binding are relative to its element (``addP.k1`` in the system containing
  ``addP``); a name that matches no variable or connector is ignored (as the standard
  says), and listed in :attr:`FlatSystem.notes`;
* a value for a system connector reaches the FMU variables connected to it; a
  connection into a variable takes precedence over a binding of that variable itself (a
  connected input or parameter takes the value of its source at initialization, as
  OMSimulator does: its test ``import_export_parameters1`` gives ``addP.k1 = k_cref``).

Values with a unit different from the variable's are converted (units of the SSD's
ssc:Unit definitions, the FMUs' UnitDefinitions and :mod:`cosim.ports`).
"""
from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass, field
from typing import Any

from cosim import ports
from cosim.ports import PortMap, UnitError

from .model import Component, Ssd, SystemNode
from .schema import SspError

__all__ = ["FlatComponent", "FlatSystem", "flatten", "BLOCK_SEP"]

BLOCK_SEP = "__"  # block names become temporary file names: no "/" (and no "." in the master)
_REAL = ("Real", "Float64", "Float32")
_SOURCE_KINDS_CHILD = ("output", "calculatedParameter")  # an element's connector that drives
_SOURCE_KINDS_SELF = ("input", "parameter")  # a system's own connector, seen from inside


@dataclass
class FlatComponent:
    """One FMU of the flattened system: ``name`` the hierarchical name
    ("Root.SCSystem.circuit"), ``block_name`` the master's block name, ``source`` the FMU's
    path in the archive, ``interface`` "cs", "me" or None (the FMU's choice), ``inputs`` /
    ``outputs`` the FMU variables that are ports, ``parameters`` the start values to set
    (bindings and values from system connectors), ``hints`` this project's annotations."""

    name: str
    block_name: str
    source: str
    interface: str | None
    inputs: list[str]
    outputs: list[str]
    parameters: dict[str, Any]
    hints: dict[str, bool]
    model_description: Any
    line: int | None


@dataclass
class FlatSystem:
    """The flattened SSP: ``components``, ``connections`` [(src, dst, PortMap)] with
    hierarchical signal names, ``aliases`` {system connector name: ("signal", src, PortMap)
    or ("value", v)}, ``step`` [s] (suggested by the SSD; None if not), ``start_time`` /
    ``stop_time`` [s] (DefaultExperiment; None if not stated), ``notes`` (what was ignored)."""

    path: Any
    version: str
    name: str
    components: list[FlatComponent]
    connections: list[tuple[str, str, PortMap]]
    aliases: dict[str, tuple]
    step: float | None
    start_time: float
    stop_time: float | None
    notes: list[str] = field(default_factory=list)

    def component(self, name: str) -> FlatComponent:
        """The component of hierarchical name ``name`` (or relative to the root system)."""
        for c in self.components:
            if c.name == name or c.name == f"{self.name}.{name}":
                return c
        raise KeyError(f"{self.path}: no component {name!r} (components: "
                       f"{', '.join(c.name for c in self.components)})")


def _md_of(z: zipfile.ZipFile, source: str):
    """(fmpy ModelDescription, problems) of the FMU ``source`` in the archive: read as
    leniently as :class:`~cosim.fmu.FmuBlock` reads an FMU (the XML schema, not fmpy's
    semantic checks, decides; the semantic checks' messages are returned, e.g. an
    Enumeration input declared continuous by Simulink's FMI Kit)."""
    from fmpy import read_model_description
    from fmpy.validation import validate_model_description

    try:
        with zipfile.ZipFile(io.BytesIO(z.read(source))) as fz:
            xml = fz.read("modelDescription.xml")
    except KeyError:
        raise SspError(f"{source}: the FMU has no modelDescription.xml") from None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:  # incl. CRC errors
        raise SspError(f"{source}: not a readable FMU: {e}") from None
    import os
    import tempfile
    fd, tmp = tempfile.mkstemp(suffix=".xml")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(xml)
        try:
            md = read_model_description(tmp, validate=False)
        except Exception as e:  # noqa: BLE001 - fmpy raises bare exceptions
            raise SspError(f"{source}: modelDescription.xml cannot be read: {e}") from None
    finally:
        os.unlink(tmp)
    try:
        problems = list(validate_model_description(md, validate_variable_names=False))
    except Exception as e:  # noqa: BLE001 - the checker itself failing is one more message
        problems = [f"fmpy's checks could not run: {type(e).__name__}: {e}"]
    return md, problems


def _port_type(fmi_type: str) -> str | None:
    """The port kind of an FMI type ("real", "integer", "boolean"), None if not a port."""
    if fmi_type in _REAL:
        return "real"
    if fmi_type == "Enumeration" or fmi_type.startswith(("Int", "UInt")):
        return "integer"
    if fmi_type == "Boolean":
        return "boolean"
    return None


def _unit_of(v) -> str | None:
    u = v.unit
    if u is None and v.declaredType is not None:
        u = getattr(v.declaredType, "unit", None)
    return u or None


class _Flattener:
    def __init__(self, ssd: Ssd, z: zipfile.ZipFile, strict: bool = False):
        self.ssd, self.z = ssd, z
        self.strict = strict
        self.notes: list[str] = []
        self.components: dict[tuple, Component] = {}
        self.systems: dict[tuple, SystemNode] = {}
        self.mds: dict[tuple, Any] = {}
        self.vars: dict[tuple, dict] = {}
        for u, (dims, f, o) in ssd.units.items():
            ports.register_unit(u, dims, f, o)
        self._walk(ssd.root, (ssd.root.name,))

    def err(self, msg, line=None, element=None):
        return SspError(msg, archive=self.ssd.archive, file="SystemStructure.ssd", line=line,
                        element=element)

    def _walk(self, s: SystemNode, path: tuple):
        self.systems[path] = s
        for name, e in s.elements.items():
            p = path + (name,)
            if isinstance(e, SystemNode):
                self._walk(e, p)
            else:
                self.components[p] = e
                try:
                    md, problems = _md_of(self.z, e.source)
                except SspError as x:
                    raise self.err(f"component {'.'.join(p)!r}: {x}", e.line, "ssd:Component") from None
                for problem in problems:
                    what = (f"component {'.'.join(p)!r} ({e.source}): fmpy's check of "
                            f"modelDescription.xml: {problem}")
                    if self.strict:
                        raise self.err(what + " (refused: --strict)", e.line, "ssd:Component")
                    self.notes.append(f"warning: {what} (run anyway, as FmuBlock does; "
                                      f"--strict refuses it)")
                self.mds[p] = md
                self.vars[p] = {v.name: v for v in md.modelVariables}
                for ud in md.unitDefinitions or []:
                    b = ud.baseUnit
                    if b is not None:
                        ports.register_unit(ud.name, (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad),
                                            b.factor, b.offset)
                for c in e.connectors.values():
                    v = self.vars[p].get(c.name)
                    if v is None:
                        raise self.err(f"component {'.'.join(p)!r}: the FMU {e.source} has no "
                                       f"variable {c.name!r}", c.line, "ssd:Connector")
                    if c.type is not None:
                        ftype = "Real" if v.type in _REAL else v.type
                        if ftype != c.type and not (c.type == "Integer" and ftype.startswith(("Int", "UInt"))):
                            raise self.err(f"connector {'.'.join(p + (c.name,))!r} is declared "
                                           f"{c.type}, the FMU variable is {v.type}", c.line, "ssd:Connector")

    # ---- names, units --------------------------------------------------------------------
    @staticmethod
    def full(key) -> str:
        return ".".join(key[0] + (key[1],))

    def unit_of(self, key) -> str | None:
        path, name = key
        if path in self.components:
            c = self.components[path].connectors.get(name)
            if c is not None and c.unit:
                return c.unit
            v = self.vars[path].get(name)
            return _unit_of(v) if v is not None else None
        c = self.systems[path].connectors.get(name)
        return c.unit if c is not None else None

    def type_of(self, key) -> str | None:
        """"Real", "Integer", "Boolean", "Enumeration", "String"; None for a system connector
        that declares no type (it takes the type of what it is connected to)."""
        path, name = key
        if path in self.components:
            t = self.vars[path][name].type
        else:
            t = self.systems[path].connectors[name].type
            if t is None:
                return None
        return "Real" if t in _REAL else ("Integer" if t.startswith(("Int", "UInt")) else t)

    def convert(self, frm, to, what, line, element) -> PortMap:
        if not frm or not to or frm == to:
            return PortMap()
        try:
            g, o = ports.unit_conversion(frm, to)
        except UnitError as e:
            raise self.err(f"{what}: cannot convert {frm!r} to {to!r} ({e})", line, element) from None
        return PortMap(g, o)

    # ---- parameter bindings --------------------------------------------------------------
    def resolve(self, path: tuple, name: str):
        """Key (element path, variable/connector) of the hierarchical ``name`` relative to
        the element at ``path``, or None."""
        if path in self.components:
            return (path, name) if name in self.vars[path] else None
        s = self.systems[path]
        if name in s.connectors:
            return (path, name)
        head, dot, rest = name.partition(".")
        if dot and head in s.elements:
            return self.resolve(path + (head,), rest)
        return None

    def bound_values(self) -> dict[tuple, tuple]:
        entries = []  # (depth, seq, key, ParameterValue)
        seq = 0
        owners = [(p, c.bindings) for p, c in self.components.items()]
        owners += [(p, s.bindings) for p, s in self.systems.items()]
        for path, bindings in owners:
            for b in bindings:
                for pv in b:
                    seq += 1
                    key = self.resolve(path, pv.name)
                    if key is None:
                        self.notes.append(f"{pv.file}:{pv.line}: parameter {pv.name!r} of "
                                          f"{'.'.join(path)} matches no variable; ignored")
                        continue
                    entries.append((len(path), seq, key, pv))
        values: dict[tuple, tuple] = {}
        # deepest first, document order within a level; the last write wins (see module doc)
        for _, _, key, pv in sorted(entries, key=lambda t: (-t[0], t[1])):
            value = pv.value
            if pv.type == "Real" and pv.unit:
                value = self.convert(pv.unit, self.unit_of(key), f"parameter {pv.name!r}",
                                     pv.line, "ssv:Real").apply(value)
            values[key] = (value, pv)
        return values

    def fmu_value(self, key, value, pv):
        """``value`` as the FMU variable ``key`` takes it: an Enumeration item name becomes
        its integer value (the FMU's type definition), an Integer/Boolean stays typed."""
        v = self.vars[key[0]][key[1]]
        initial = v.initial or ("exact" if v.causality == "parameter" else None)
        if v.variability == "constant" or not (v.causality == "input" or initial in ("exact", "approx")):
            # SSP: eligible for parameterization are variables with variability != constant
            # and initial = exact or approx (FMI 2.0), i.e. those the FMU lets one set
            raise SspError(f"parameter {pv.name!r}: {self.full(key)} cannot be set before "
                           f"initialization (causality {v.causality}, variability "
                           f"{v.variability}, initial {v.initial or 'default'})",
                           archive=self.ssd.archive, file=pv.file, line=pv.line, element="ssv:Parameter")
        if v.type == "Enumeration" and isinstance(value, str):
            items = {i.name: int(i.value) for i in (getattr(v.declaredType, "items", None) or [])}
            if value not in items:
                raise SspError(f"parameter {pv.name!r}: {value!r} is no item of the enumeration "
                               f"{getattr(v.declaredType, 'name', '?')} ({', '.join(items)})",
                               archive=self.ssd.archive, file=pv.file, line=pv.line,
                               element="ssv:Enumeration")
            return items[value]
        return value

    # ---- connections ---------------------------------------------------------------------
    def endpoint(self, spath: tuple, element: str, connector: str, conn):
        """(key, drives) of one end of a connection in the system at ``spath``."""
        s = self.systems[spath]
        if not element:
            c = s.connectors.get(connector)
            if c is None:
                raise self.err(f"system {'.'.join(spath)!r} has no connector {connector!r}",
                               conn.line, "ssd:Connection")
            return (spath, connector), c.kind in _SOURCE_KINDS_SELF
        if element not in s.elements:
            raise self.err(f"system {'.'.join(spath)!r} has no element {element!r}",
                           conn.line, "ssd:Connection")
        e = s.elements[element]
        c = e.connectors.get(connector)
        if c is None:
            raise self.err(f"element {'.'.join(spath + (element,))!r} has no connector "
                           f"{connector!r}", conn.line, "ssd:Connection")
        return (spath + (element,), connector), c.kind in _SOURCE_KINDS_CHILD

    def drivers(self) -> dict[tuple, tuple]:
        """sink key -> (source key, (convert units?, ssc:LinearTransformation or None), line)."""
        out: dict[tuple, tuple] = {}
        for spath, s in self.systems.items():
            for c in s.connections:
                a, a_src = self.endpoint(spath, c.start_element, c.start_connector, c)
                b, b_src = self.endpoint(spath, c.end_element, c.end_connector, c)
                if a_src == b_src:
                    raise self.err(f"connection {self.full(a)} -> {self.full(b)}: both ends "
                                   f"{'drive' if a_src else 'are driven'} (connector kinds)",
                                   c.line, "ssd:Connection")
                if not a_src:  # written end -> start: orient by causality
                    a, b = b, a
                    self.notes.append(f"SystemStructure.ssd:{c.line}: connection "
                                      f"{self.full(b)} -> {self.full(a)} read as "
                                      f"{self.full(a)} -> {self.full(b)} (connector kinds)")
                ta, tb = self.type_of(a), self.type_of(b)
                if ta is not None and tb is not None and ta != tb:
                    raise self.err(f"connection {self.full(a)} -> {self.full(b)}: {ta} to {tb}",
                                   c.line, "ssd:Connection")
                real = (ta or tb or "Real") == "Real"
                if c.transform is not None and not real:
                    raise self.err("ssc:LinearTransformation on a non-Real connection",
                                   c.line, "ssd:Connection")
                hop = (real and not c.suppress_unit_conversion, c.transform)
                if b in out:
                    raise self.err(f"{self.full(b)} is driven twice (also from "
                                   f"{self.full(out[b][0])}, line {out[b][2]})", c.line, "ssd:Connection")
                out[b] = (a, hop, c.line)
        return out

    def trace(self, key, drivers):
        """(source key, PortMap source->key) following the drivers back from ``key``.

        Per hop: the unit conversion between the two ends (unless suppressed), then the
        linear transformation. A system connector that declares no unit carries the unit
        of what drives it (so mV -> untyped system connector -> V still converts)."""
        chain, seen, k = [], {key}, key
        while k in drivers:
            src, hop, line = drivers[k]
            if src in seen:
                raise self.err(f"connections form a loop through {self.full(src)}", line, "ssd:Connection")
            seen.add(src)
            chain.append((src, k, hop, line))
            k = src
        m, unit = PortMap(), self.unit_of(k)
        for a, b, (convert, transform), line in reversed(chain):
            to = self.unit_of(b) or unit
            if convert:
                m = m.then(self.convert(unit, to, f"connection {self.full(a)} -> {self.full(b)}",
                                        line, "ssd:Connection"))
            if transform is not None:
                m = m.then(transform)
            unit = to
        return k, m

    # ---- result --------------------------------------------------------------------------
    def run(self) -> FlatSystem:
        values = self.bound_values()
        drivers = self.drivers()
        comps: dict[tuple, FlatComponent] = {}
        for path, c in self.components.items():
            impl = c.implementation
            interface = {"ModelExchange": "me", "CoSimulation": "cs"}.get(impl)
            params = {k[1]: self.fmu_value(k, v, pv) for k, (v, pv) in values.items() if k[0] == path}
            ins, outs = [], []
            for con in c.connectors.values():
                var = self.vars[path][con.name]
                if con.kind not in ("input", "output"):
                    continue
                if _port_type(var.type) is None or getattr(var, "dimensions", None):
                    connected = (path, con.name) in drivers or any(
                        src == (path, con.name) for src, _, _ in drivers.values())
                    if connected:
                        raise self.err(f"connector {'.'.join(path + (con.name,))!r}: "
                                       f"{'array' if getattr(var, 'dimensions', None) else var.type} "
                                       f"connectors cannot be connected (ports are Real, Integer, "
                                       f"Boolean and Enumeration scalars)", con.line, "ssd:Connector")
                    self.notes.append(f"SystemStructure.ssd:{con.line}: {var.type} connector "
                                      f"{'.'.join(path + (con.name,))} is not connected; not a port")
                    continue
                (ins if con.kind == "input" else outs).append(con.name)
            block = BLOCK_SEP.join(p.replace(".", "_") for p in path)
            while block in {fc.block_name for fc in comps.values()}:
                block += "_"
            comps[path] = FlatComponent(".".join(path), block, c.source, interface,
                                        ins, outs, params, dict(c.hints), self.mds[path], c.line)
        connections = []
        for sink, (_, _, line) in drivers.items():
            spath, name = sink
            if spath not in self.components:
                continue  # a system connector: an alias, below
            src, m = self.trace(sink, drivers)
            fc = comps[spath]
            if src[0] in self.components:
                kind = self.components[spath].connectors[name].kind
                if kind != "input":
                    raise self.err(f"{self.full(sink)} ({kind}) is connected to the output "
                                   f"{self.full(src)}: only inputs can follow a signal",
                                   line, "ssd:Connection")
                src_fc = comps[src[0]]
                if src[1] not in src_fc.outputs:  # e.g. a calculatedParameter: read as an output
                    src_fc.outputs.append(src[1])
                connections.append((f"{self.full(src)}", f"{self.full(sink)}", m))
            elif src in values:
                v, pv = values[src]
                v = m.apply(v) if isinstance(v, float) else v
                if (spath, name) in values and values[(spath, name)][0] != v:
                    self.notes.append(f"{self.full(sink)}: the connection from {self.full(src)} "
                                      f"sets {v!r} (binding {values[(spath, name)][0]!r} not used)")
                fc.parameters[name] = self.fmu_value(sink, v, pv)
            else:
                self.notes.append(f"{self.full(sink)}: connected to {self.full(src)}, which has no "
                                  f"value; the FMU's start value is used")
        aliases: dict[str, tuple] = {}
        for spath, s in self.systems.items():
            for cname in s.connectors:
                key = (spath, cname)
                src, m = self.trace(key, drivers)
                if src[0] in self.components and src != key:
                    aliases[self.full(key)] = ("signal", self.full(src), m)
                elif src in values:
                    v = values[src][0]
                    aliases[self.full(key)] = ("value", m.apply(v) if isinstance(v, float) else v)
        return FlatSystem(self.ssd.archive, self.ssd.version, self.ssd.root.name,
                          list(comps.values()), connections, aliases, self.ssd.root.step,
                          self.ssd.start_time or 0.0, self.ssd.stop_time, self.ssd.notes + self.notes)


def flatten(ssd: Ssd, strict: bool = False) -> FlatSystem:
    """Flatten the tree ``ssd`` (see the module documentation for the rules). FMUs are
    read as leniently as :class:`~cosim.fmu.FmuBlock` reads them: fmpy's semantic checks
    of a model description are warnings in :attr:`FlatSystem.notes`; ``strict=True``
    refuses such an FMU (:class:`SspError`)."""
    with zipfile.ZipFile(ssd.archive) as z:
        return _Flattener(ssd, z, strict).run()
