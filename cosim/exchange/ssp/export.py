"""The closed loop as an SSP archive (``cosim export-ssp``): SSP 2.0 by default, 1.0 on
request; the SSD written is validated against the schema of that version.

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

:func:`cosim.exchange.ssp.run_ssp` runs an archive with this project's master
(Gauss-Seidel by default, giving the same result as the Python blocks).
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any, Mapping
from xml.etree import ElementTree as ET

from cosim import ports
from cosim.ports import PortMap

from .model import ANNOTATION_TYPE
from .schema import NS, SUPPORTED_VERSIONS, SspError, parse, validate

__all__ = ["write_ssp"]

for _p in ("ssd", "ssc", "ssv", "bc"):
    ET.register_namespace(_p, NS[_p])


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


def _parameter_values(parent, values: Mapping[str, Any], variables: dict, source: str,
                      version: str):
    binding = ET.SubElement(ET.SubElement(parent, _q("ssd", "ParameterBindings")),
                            _q("ssd", "ParameterBinding"))
    pv = ET.SubElement(binding, _q("ssd", "ParameterValues"))
    ps = ET.SubElement(pv, _q("ssv", "ParameterSet"), {"version": version, "name": "parameters"})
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
              controller_name: str = "controller", coolant: bool = True,
              ssp_version: str = "2.0") -> Path:
    """Write the closed loop plant FMU <-> controller FMU as an SSP archive of
    ``ssp_version`` ("2.0" or "1.0"), its SSD validated against that version's schema.

    ``plant_map``: a :class:`~cosim.plant.portmap.PlantMap` for a foreign plant (its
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
    if ssp_version not in SUPPORTED_VERSIONS:
        raise SspError(f"ssp_version must be one of {', '.join(SUPPORTED_VERSIONS)}, got {ssp_version!r}")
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
                      {"version": ssp_version, "name": "ChargingLoop"})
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
            _parameter_values(c, values, variables, f"{fmu.name}", ssp_version)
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
        attrs = {"startElement": se, "startConnector": sc, "endElement": ee, "endConnector": ec}
        if not pm.is_identity:
            # the port map is the whole conversion (units included): a reader must not
            # convert the connectors' units on top of it (SSP: suppressUnitConversion)
            attrs["suppressUnitConversion"] = "true"
        c = ET.SubElement(connections, _q("ssd", "Connection"), attrs)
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
    # what we write is checked like what we read: against the schema of its version
    validate(parse(xml, archive=path, file="SystemStructure.ssd"), archive=path,
             file="SystemStructure.ssd")
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        z.write(plant_fmu, f"resources/{plant_fmu.name}")
        if controller_fmu.name != plant_fmu.name:
            z.write(controller_fmu, f"resources/{controller_fmu.name}")
    return path
