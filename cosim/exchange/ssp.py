"""The closed loop as an SSP 1.0 archive (``cosim export-ssp``), and running one.

Archive layout::

    SystemStructure.ssd          system "ChargingLoop": components, connectors (with
                                 types and units), connections (ssc:LinearTransformation
                                 where a port map converts), parameter bindings (inline
                                 ssv:ParameterSet), units, default experiment
    resources/<plant>.fmu        the plant FMU (this project's, or a foreign one + its map)
    resources/<controller>.fmu   the controller FMU (``cosim export-controller``)

Master hints are an ``ssc:Annotation`` of type ``org.battery-cosim.master`` (other tools
ignore it): the base step ``stepSize`` [s] on the system, and per component
``directFeedthrough`` (the controller: its command at t uses the measurements at t) and
``initFirst`` (initialize it before the plant; see
:func:`cosim.exchange.controller_fmu.controller_block`).

:func:`run_ssp` runs an archive with this project's master (Gauss-Seidel by default,
giving the same result as the Python blocks); :func:`simulate_with_fmpy` runs it with
fmpy's ``simulate_ssp`` (a Jacobi master that sets every connector to 0.0 before the
first step, applies no connection transformation and no parameter binding of the SSD
by itself, so the bindings are passed to it explicitly).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Mapping, Sequence
from xml.etree import ElementTree as ET

from cosim import ports
from cosim.ports import PortMap

__all__ = ["write_ssp", "read_ssp", "run_ssp", "simulate_with_fmpy", "SspSystem", "SspError"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "bc": "https://battery-cosim/ssp-annotations",
}
ANNOTATION_TYPE = "org.battery-cosim.master"
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


class SspError(ValueError):
    """An SSP archive that cannot be written or run (names the archive and element)."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmu_variables(path: Path) -> dict:
    from fmpy import read_model_description

    md = read_model_description(str(path))
    return {v.name: v for v in md.modelVariables}


def _unit_of(v) -> str | None:
    u = v.unit
    if u is None and v.declaredType is not None:
        u = getattr(v.declaredType, "unit", None)
    return u or None


def _type_element(parent, v, units_used):
    t = v.type
    tag = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer",
           "Int32": "Integer", "Int64": "Integer", "Boolean": "Boolean", "String": "String"}.get(t)
    if tag is None:
        return
    attrs = {}
    if tag == "Real":
        u = _unit_of(v)
        if u and ports.known_unit(u):
            attrs["unit"] = u
            units_used.add(u)
    ET.SubElement(parent, _q("ssc", tag), attrs)


def _parameter_values(parent, values: Mapping[str, Any], variables: dict, source: str):
    binding = ET.SubElement(ET.SubElement(parent, _q("ssd", "ParameterBindings")),
                            _q("ssd", "ParameterBinding"))
    pv = ET.SubElement(binding, _q("ssd", "ParameterValues"))
    ps = ET.SubElement(pv, _q("ssv", "ParameterSet"), {"version": "1.0", "name": "parameters"})
    plist = ET.SubElement(ps, _q("ssv", "Parameters"))
    for name, value in values.items():
        v = variables.get(name)
        if v is None:
            raise SspError(f"{source}: no variable {name!r} to bind a parameter value to")
        p = ET.SubElement(plist, _q("ssv", "Parameter"), {"name": name})
        if v.type in ("Real", "Float64", "Float32"):
            attrs = {"value": repr(float(value))}
            u = _unit_of(v)
            if u and ports.known_unit(u):
                attrs["unit"] = u
            ET.SubElement(p, _q("ssv", "Real"), attrs)
        elif v.type in ("Integer", "Int32", "Int64", "Enumeration"):
            ET.SubElement(p, _q("ssv", "Integer"), {"value": str(int(value))})
        elif v.type == "Boolean":
            ET.SubElement(p, _q("ssv", "Boolean"), {"value": "true" if value else "false"})
        else:
            ET.SubElement(p, _q("ssv", "String"), {"value": str(value)})


def write_ssp(path: str | os.PathLike, plant_fmu: str | os.PathLike,
              controller_fmu: str | os.PathLike, *, plant_map=None, soc0: float = 0.6,
              T0: float | None = None, plant_parameters: Mapping[str, Any] | None = None,
              controller_parameters: Mapping[str, Any] | None = None, step: float = 1.0,
              stop_time: float = 2000.0, plant_name: str = "plant",
              controller_name: str = "controller", coolant: bool = True) -> Path:
    """Write the closed loop plant FMU <-> controller FMU as an SSP 1.0 archive.

    ``plant_map``: a :class:`~cosim.exchange.portmap.PlantMap` for a foreign plant (its
    conversions become ssc:LinearTransformation elements and its parameters/initial
    values parameter bindings); None: the plant has this project's names (I, T_inf, f,
    V_t, T, SOC) and ``soc0`` sets its ``SOC`` start value. ``T0`` [K]: initial
    temperature (through [initial.T] of the map; for this project's plant ``T``).
    ``controller_parameters``: e.g. ``{"mode1": 2, "soc_r": 0.9}``. ``step`` [s]:
    communication step (a master hint); ``stop_time`` [s]: DefaultExperiment.
    ``coolant=False`` leaves the plant's cooling input unconnected (at its start value):
    fmpy's ``simulate_ssp`` sets every connector to 0.0 before the first step, so a
    connected coolant input would see 0 K there (Mode 1 commands the nominal coolant, so
    a charge without fault is the same loop).
    """
    path = Path(path)
    plant_fmu, controller_fmu = Path(plant_fmu), Path(controller_fmu)
    pv = _fmu_variables(plant_fmu)
    cv = _fmu_variables(controller_fmu)
    for n in ("I", "V_t", "T", "I_cmd", "T_inf_cmd"):
        if n not in cv:
            raise SspError(f"{controller_fmu}: not a controller FMU (no variable {n!r})")

    # plant ports: canonical signal -> (variable, PortMap fmu->canonical)
    if plant_map is not None:
        errors = [f for f in plant_map.findings(plant_fmu) if f.level == "error"]
        if errors:
            raise SspError(f"{plant_map.source} does not fit {plant_fmu.name}: " +
                           "; ".join(str(f) for f in errors))
        port = {(sec, sig): (s.variable, s.to_canonical()) for (sec, sig), s in plant_map.ports.items()}
        p_values: dict[str, Any] = dict(plant_map.parameters)
        if plant_map.has("initial", "SOC"):
            s = plant_map.spec("initial", "SOC")
            p_values[s.variable] = s.from_canonical().apply(soc0)
        if T0 is not None:
            s = plant_map.spec("initial", "T")
            p_values[s.variable] = s.from_canonical().apply(T0)
    else:
        port = {("outputs", "V_t"): ("V_t", PortMap()), ("outputs", "T"): ("T", PortMap()),
                ("inputs", "I"): ("I", PortMap()), ("inputs", "T_inf"): ("T_inf", PortMap()),
                ("inputs", "f"): ("f", PortMap())}
        if "SOC" in pv:
            port[("outputs", "SOC")] = ("SOC", PortMap())
        p_values = {"SOC": soc0}
        if T0 is not None:
            p_values["T"] = T0
    p_values.update(plant_parameters or {})
    c_values = dict(controller_parameters or {})

    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": "ChargingLoop"})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": "ChargingLoop",
                                                       "description": "plant FMU <-> charge controller FMU"})
    units_used: set[str] = set()
    elements = ET.SubElement(system, _q("ssd", "Elements"))

    def component(name, fmu, variables, conns, values, hints):
        c = ET.SubElement(elements, _q("ssd", "Component"),
                          {"name": name, "source": f"resources/{fmu.name}",
                           "type": "application/x-fmu-sharedlibrary"})
        cs = ET.SubElement(c, _q("ssd", "Connectors"))
        for var, kind in conns:
            v = variables[var]
            k = ET.SubElement(cs, _q("ssd", "Connector"), {"name": var, "kind": kind})
            _type_element(k, v, units_used)
        if values:
            _parameter_values(c, values, variables, f"{fmu.name}")
        ann = ET.SubElement(ET.SubElement(c, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            {"type": ANNOTATION_TYPE})
        ET.SubElement(ann, _q("bc", "Block"), {k: ("true" if v else "false") for k, v in hints.items()})

    # only connected inputs become connectors: fmpy's get_connections wires an unconnected
    # input connector to the source of the previous connection (seen with fmpy 0.3.x);
    # a fault-heat input stays reachable as an FMU variable (events "plant.f")
    plant_in = ("I", "T_inf") if coolant else ("I",)
    plant_conns = [(port[("inputs", s)][0], "input") for s in plant_in if ("inputs", s) in port]
    plant_conns += [(port[("outputs", s)][0], "output") for s in ("V_t", "T", "SOC") if ("outputs", s) in port]
    ctrl_conns = [("I", "input"), ("V_t", "input"), ("T", "input")]
    ctrl_conns += [(n, "output") for n in ("I_cmd", "T_inf_cmd", "mode", "f_hat", "SOC_hat") if n in cv]
    component(plant_name, plant_fmu, pv, plant_conns, p_values,
              {"directFeedthrough": False, "initFirst": False})
    component(controller_name, controller_fmu, cv, ctrl_conns, c_values,
              {"directFeedthrough": True, "initFirst": True})

    connections = ET.SubElement(system, _q("ssd", "Connections"))

    def connect(se, sc, ee, ec, pm: PortMap):
        c = ET.SubElement(connections, _q("ssd", "Connection"),
                          {"startElement": se, "startConnector": sc, "endElement": ee, "endConnector": ec})
        if not pm.is_identity:
            ET.SubElement(c, _q("ssc", "LinearTransformation"),
                          {"factor": repr(pm.gain), "offset": repr(pm.offset)})

    P, C = plant_name, controller_name
    connect(P, port[("outputs", "V_t")][0], C, "V_t", port[("outputs", "V_t")][1])
    connect(P, port[("outputs", "T")][0], C, "T", port[("outputs", "T")][1])
    connect(C, "I_cmd", C, "I", PortMap())
    connect(C, "I_cmd", P, port[("inputs", "I")][0], port[("inputs", "I")][1].inverse())
    if coolant and ("inputs", "T_inf") in port:
        connect(C, "T_inf_cmd", P, port[("inputs", "T_inf")][0], port[("inputs", "T_inf")][1].inverse())
    sys_ann = ET.SubElement(ET.SubElement(system, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            {"type": ANNOTATION_TYPE})
    ET.SubElement(sys_ann, _q("bc", "Master"), {"stepSize": repr(float(step))})

    if units_used:
        us = ET.SubElement(root, _q("ssd", "Units"))
        for u in sorted(units_used):
            dims, factor, offset = ports._UNITS[u]  # noqa: SLF001 - the registry is the source
            ue = ET.SubElement(us, _q("ssc", "Unit"), {"name": u})
            attrs = {a: str(d) for a, d in zip(("kg", "m", "s", "A", "K", "mol", "cd", "rad"), dims) if d}
            if factor != 1.0:
                attrs["factor"] = repr(factor)
            if offset != 0.0:
                attrs["offset"] = repr(offset)
            ET.SubElement(ue, _q("ssc", "BaseUnit"), attrs)
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(stop_time))})
    ET.indent(root)
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        z.write(plant_fmu, f"resources/{plant_fmu.name}")
        if controller_fmu.name != plant_fmu.name:
            z.write(controller_fmu, f"resources/{controller_fmu.name}")
    return path


# ---- reading and running ------------------------------------------------------------------
class SspComponent:
    def __init__(self, name, source, connectors, parameters, hints):
        self.name = name
        self.source = source
        self.connectors = connectors  # [(name, kind)]
        self.parameters = parameters  # {name: value}
        self.hints = hints  # {directFeedthrough: bool, initFirst: bool}


class SspSystem:
    """What :func:`read_ssp` found: ``components``, ``connections`` [(src, dst, PortMap)],
    ``step`` [s] (None if not stated), ``stop_time`` [s] (None if not stated)."""

    def __init__(self, path, components, connections, step, start_time, stop_time):
        self.path = path
        self.components = components
        self.connections = connections
        self.step = step
        self.start_time = start_time
        self.stop_time = stop_time


def _bool(x):
    return str(x).lower() in ("true", "1")


def read_ssp(path: str | os.PathLike) -> SspSystem:
    """Read an SSP archive: validated by ``fmpy.ssp.ssd.read_ssd`` (the SSD schema), then
    the parts this project's master needs (transformations, bindings, hints) parsed here.
    Supports one flat system of FMU components."""
    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    try:
        read_ssd(str(path), validate=True)
    except Exception as e:  # noqa: BLE001 - name the archive
        raise SspError(f"{path}: SystemStructure.ssd is not valid SSP 1.0: {e}") from e
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    system = root.find("ssd:System", NS)
    if system.find("ssd:Elements/ssd:System", NS) is not None:
        raise SspError(f"{path}: nested systems are not supported by run_ssp")
    comps = []
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name = c.get("name")
        ctype = c.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            raise SspError(f"{path}: component {name!r} is of type {ctype}, not an FMU")
        conns = [(k.get("name"), k.get("kind")) for k in c.findall("ssd:Connectors/ssd:Connector", NS)]
        params: dict[str, Any] = {}
        for b in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if b.get("source"):
                raise SspError(f"{path}: component {name!r}: parameter files (source=) are not "
                               f"supported; use inline ssd:ParameterValues")
            for p in b.findall("ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
                val = None
                for tag, conv in (("Real", float), ("Integer", int), ("Boolean", _bool), ("String", str)):
                    e = p.find(f"ssv:{tag}", NS)
                    if e is not None:
                        val = conv(e.get("value"))
                        break
                params[p.get("name")] = val
        hints = {"directFeedthrough": False, "initFirst": False}
        for a in c.findall("ssd:Annotations/ssc:Annotation", NS):
            if a.get("type") == ANNOTATION_TYPE:
                blk = a.find("bc:Block", NS)
                if blk is not None:
                    hints = {k: _bool(blk.get(k, "false")) for k in hints}
        comps.append(SspComponent(name, c.get("source"), conns, params, hints))
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        se, ee = c.get("startElement"), c.get("endElement")
        if se is None or ee is None:
            raise SspError(f"{path}: connections to system connectors are not supported")
        lt = c.find("ssc:LinearTransformation", NS)
        pm = PortMap() if lt is None else PortMap(float(lt.get("factor", 1.0)), float(lt.get("offset", 0.0)))
        connections.append((f"{se}.{c.get('startConnector')}", f"{ee}.{c.get('endConnector')}", pm))
    step = None
    for a in system.findall("ssd:Annotations/ssc:Annotation", NS):
        if a.get("type") == ANNOTATION_TYPE and a.find("bc:Master", NS) is not None:
            step = float(a.find("bc:Master", NS).get("stepSize"))
    de = root.find("ssd:DefaultExperiment", NS)
    start = float(de.get("startTime", 0.0)) if de is not None else 0.0
    stop = float(de.get("stopTime")) if de is not None and de.get("stopTime") else None
    return SspSystem(path, comps, connections, step, start, stop)


def run_ssp(path: str | os.PathLike, t_end: float | None = None, step: float | None = None, *,
            method: str = "gauss-seidel", sampled: bool = False,
            events: Sequence[tuple] = (), stop_when: Sequence = ()):
    """Run an SSP archive with this project's master; returns the
    :class:`~cosim.master.Result` (signals "component.connector").

    ``t_end`` / ``step`` [s]: default the DefaultExperiment stop time and the archive's
    step hint (else 1 s). ``sampled=True`` ignores the directFeedthrough hints (every FMU
    in sampled mode, as a Jacobi master like fmpy's treats them); ``method`` "jacobi" or
    "gauss-seidel". ``events``: (t, "component.variable", value); ``stop_when``: stop specs.
    """
    from cosim.fmu import FmuBlock
    from cosim.master import System

    ssp = read_ssp(path)
    h = step or ssp.step or 1.0
    T = t_end if t_end is not None else ssp.stop_time
    if T is None:
        raise SspError(f"{path}: no stop time (no DefaultExperiment stopTime); give t_end")
    tmp = Path(tempfile.mkdtemp(prefix="ssp_"))
    try:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        s = System(h, start_time=ssp.start_time, method=method)
        for c in ssp.components:
            fmu = tmp / c.source
            if not fmu.is_file():
                raise SspError(f"{path}: component {c.name!r}: no {c.source} in the archive")
            ins = [n for n, k in c.connectors if k == "input"]
            outs = [n for n, k in c.connectors if k == "output"]
            blk = FmuBlock(c.name, fmu, inputs=ins, outputs=outs, start=c.parameters,
                           direct_feedthrough=c.hints["directFeedthrough"] and not sampled)
            if c.hints["initFirst"]:
                blk.init_feedthrough = ()
            s.add(blk)
        for src, dst, pm in ssp.connections:
            s.connect(src, dst, pm)
        for ev in events:
            s.at(*ev)
        for sc in stop_when:
            s.stop_when(*sc) if isinstance(sc, tuple) else s.stop_when(sc)
        return s.run(T)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def simulate_with_fmpy(path: str | os.PathLike, t_end: float | None = None, step: float | None = None):
    """Run the archive with ``fmpy.ssp.simulation.simulate_ssp`` (Jacobi), passing it the
    SSD's parameter bindings (which it does not apply by itself). Returns fmpy's
    structured array (fields "time" and "component.connector")."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    ssp = read_ssp(path)
    ps = ParameterSet(name="bindings")
    for c in ssp.components:
        for n, v in c.parameters.items():
            if isinstance(v, str):
                continue  # fmpy's simulate_ssp cannot set String variables
            p = Parameter(name=f"{c.name}.{n}")
            p.value = v
            p.type = "Integer" if isinstance(v, int) and not isinstance(v, bool) else "Real"
            ps.parameters.append(p)
    h = step or ssp.step or 1.0
    T = t_end if t_end is not None else ssp.stop_time
    return simulate_ssp(str(path), start_time=ssp.start_time, stop_time=T, step_size=h,
                        parameter_set=ps)
