"""FMU variables and their types: what the FMU layer knows about one variable, which
FMI types can be ports, and how a port's values are represented in the master.

The master's signal vector holds doubles; a port's *kind* says what the double means:

=========  ==========================================================  ===============
kind       FMI types                                                   recorded as
=========  ==========================================================  ===============
"real"     Real (FMI 2); Float64, Float32 (FMI 3)                      float64
"integer"  Integer, Enumeration (FMI 2); Int8..UInt64, Enumeration     int64
"boolean"  Boolean                                                     bool
=========  ==========================================================  ===============

String, Binary and Clock variables are not ports (set them with ``start=`` or events).
An FMI 3 array variable is one port of ``shape`` (from its ``<Dimension>`` elements);
its values take ``prod(shape)`` consecutive slots, in row-major order as FMI 3 stores them.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

__all__ = ["FmuVariable", "REAL_TYPES", "INTEGER_TYPES", "PORT_KINDS", "port_kind", "parse_start",
           "status_name"]

REAL_TYPES = frozenset({"Real", "Float64", "Float32"})
INTEGER_TYPES = frozenset({"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                           "UInt32", "Int64", "UInt64"})
PORT_KINDS = ("real", "integer", "boolean")

_STATUS2 = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
_STATUS3 = ["OK", "Warning", "Discard", "Error", "Fatal"]


def status_name(version: int, status: int) -> str:
    names = _STATUS2 if version == 2 else _STATUS3
    return names[status] if 0 <= status < len(names) else f"illegal status {status}"


def port_kind(fmi_type: str) -> str | None:
    """"real", "integer", "boolean", or None when variables of this type cannot be ports."""
    if fmi_type in REAL_TYPES:
        return "real"
    if fmi_type in INTEGER_TYPES:
        return "integer"
    if fmi_type == "Boolean":
        return "boolean"
    return None


class FmuVariable:
    """Description of one FMU variable (name, value reference, type, causality,
    variability, unit, start, ``shape``: () for a scalar, the FMI 3 array dimensions
    otherwise)."""

    __slots__ = ("name", "vr", "type", "causality", "variability", "initial", "unit", "start",
                 "description", "shape", "dimension_refs", "nominal")

    def __init__(self, v):
        self.name = v.name
        self.vr = v.valueReference
        self.type = v.type
        self.causality = v.causality
        self.variability = v.variability
        self.initial = v.initial
        unit = v.unit
        if unit is None and v.declaredType is not None:
            unit = getattr(v.declaredType, "unit", None)
        self.unit = unit
        self.start = v.start
        self.description = v.description
        self.nominal = getattr(v, "nominal", None)
        dims = list(getattr(v, "dimensions", None) or [])
        self.dimension_refs = tuple((d.start, getattr(d, "variable", None) and d.variable.name)
                                    for d in dims)
        self.shape = tuple(getattr(v, "shape", None) or ()) if dims else ()

    @property
    def kind(self) -> str | None:
        """Port kind (see the module docstring), None if this type cannot be a port."""
        return port_kind(self.type)

    @property
    def size(self) -> int:
        """Number of scalar values (1 for a scalar)."""
        return math.prod(self.shape) if self.shape else 1

    @property
    def discrete(self) -> bool:
        """True if the FMU accepts new values only in event or initialization mode
        (Model Exchange): discrete Real/Float inputs, and every non-Real input."""
        return self.variability in ("discrete", "fixed", "tunable", "constant") or self.kind != "real"

    def __repr__(self):
        shape = f", shape={self.shape}" if self.shape else ""
        return (f"FmuVariable({self.name!r}, vr={self.vr}, {self.type}, {self.causality}, "
                f"unit={self.unit!r}{shape})")


def resolve_shapes(variables: Mapping[str, FmuVariable], start: Mapping[str, Any]) -> None:
    """Recompute array shapes whose ``<Dimension>`` names a structural parameter that
    ``start`` overrides."""
    for var in variables.values():
        if not var.dimension_refs:
            continue
        shape = []
        for fixed, ref in var.dimension_refs:
            if fixed is not None:
                shape.append(int(fixed))
            elif ref in start:
                shape.append(int(start[ref]))
            else:
                sp = variables[ref].start if ref in variables else None
                shape.append(int(parse_start(sp, "UInt64")) if sp is not None else 0)
        var.shape = tuple(shape)


def parse_start(value: str | None, typ: str):
    """A start attribute as a Python value (a list for arrays written with spaces)."""
    if value is None:
        return None
    if isinstance(value, str) and typ != "String" and len(value.split()) > 1:
        return [parse_start(x, typ) for x in value.split()]
    if typ in REAL_TYPES:
        return float(value)
    if typ == "Boolean":
        return str(value).strip().lower() in ("true", "1")
    if typ == "String":
        return value
    try:
        return int(value)
    except ValueError:
        return float(value)


def start_values_flat(var: FmuVariable, value) -> list[float]:
    """``value`` (scalar, sequence or None) as ``var.size`` doubles for the signal vector."""
    n = var.size
    if value is None:
        return [0.0] * n
    if isinstance(value, (list, tuple)) or hasattr(value, "__array__"):
        import numpy as np

        flat = [float(x) for x in np.asarray(value, dtype=float).ravel()]
        if len(flat) == 1 and n > 1:
            flat = flat * n
        if len(flat) != n:
            raise ValueError(f"{var.name!r} has shape {var.shape} ({n} values); got {len(flat)} values")
        return flat
    x = float(value)
    return [x] * n


def scalar_state_derivatives(md, n_states: int):
    """The ``ModelStructure`` derivative elements (FMI 2 ``Derivatives``, FMI 3
    ``ContinuousStateDerivative``) as (element, derivative variable, state variable), in
    state-vector order (FMI 2.0 Sec. 3.3.1, FMI 3.0 Sec. 2.4.8); None when they do not
    describe ``n_states`` scalar states one to one (array states, a differing count)."""
    ders = list(getattr(md, "derivatives", None) or [])
    if len(ders) != n_states or n_states == 0:
        return None
    out = []
    for u in ders:
        v = u.variable
        if v is None or getattr(v, "dimensions", None) or v.derivative is None:
            return None
        out.append((u, v, v.derivative))
    return out


def derivative_sparsity(md, n_states: int):
    """Which states each state derivative depends on, from the model description's
    ``ModelStructure``: an (n, n) bool array, row i = derivative i, column j = state j
    (:func:`scalar_state_derivatives` order). None (dense: every entry may be non-zero)
    when it cannot be told: an element without ``dependencies`` (meaning "depends on
    everything"), or states :func:`scalar_state_derivatives` does not describe."""
    import numpy as np

    elements = scalar_state_derivatives(md, n_states)
    if elements is None:
        return None
    position = {id(state): j for j, (_, _, state) in enumerate(elements)}
    pattern = np.zeros((n_states, n_states), dtype=bool)
    for i, (u, _, _) in enumerate(elements):
        if u.dependencies is None:
            return None
        for dep in u.dependencies:
            j = position.get(id(dep))
            if j is not None:  # inputs and parameters are not states
                pattern[i, j] = True
    return pattern


def directional_derivative_refs(md, n_states: int):
    """(state value references, derivative value references), in state-vector order,
    for ``fmiXGetDirectionalDerivative`` (knowns = states, unknowns = their derivatives),
    when the model description says the FMU provides directional derivatives; None
    otherwise (or for states :func:`scalar_state_derivatives` does not describe)."""
    iface = getattr(md, "modelExchange", None)
    if iface is None or not getattr(iface, "providesDirectionalDerivative", False):
        return None
    elements = scalar_state_derivatives(md, n_states)
    if elements is None:
        return None
    return ([int(state.valueReference) for _, _, state in elements],
            [int(der.valueReference) for _, der, _ in elements])
