"""Running an SSP archive with this project's master (:func:`run_ssp`), or with fmpy's
``simulate_ssp`` for comparison (:func:`simulate_with_fmpy`).

Defaults of a run: the step size the SSD suggests (:mod:`.model`; else 1 s, with a
message), the DefaultExperiment's start and stop time; ``step`` / ``t_end`` override them.
Results are named by the hierarchy (``Root.SCSystem.circuit.u``); names relative to the
root system (``SCSystem.circuit.u``) are accepted when looking a signal up. System
connectors appear as signals too (the FMU signal they carry, converted, or their value).
"""
from __future__ import annotations

import difflib
import math
import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .binaries import ensure_binary
from .flatten import FlatSystem, flatten
from .model import read_ssd_tree
from .schema import SspError

__all__ = ["read_ssp", "build_system", "run_ssp", "SspResult", "simulate_with_fmpy"]

DEFAULT_STEP = 1.0  # [s] when neither the caller nor the SSD gives one


def read_ssp(path: str | os.PathLike, *, strict: bool = False) -> FlatSystem:
    """Read, validate and flatten an SSP archive (SSP 1.0 or 2.0); see :mod:`.flatten`.
    FMUs are read as leniently as :class:`~cosim.fmu.FmuBlock` reads them (fmpy's
    semantic checks are warnings in ``notes``); ``strict=True`` refuses them."""
    return flatten(read_ssd_tree(path), strict=strict)


def _report_default(msg: str) -> None:
    import logging
    logging.getLogger("cosim.exchange.ssp").info("%s", msg)


class SspResult:
    """The master's :class:`~cosim.master.Result` with signals named by the SSP hierarchy.

    ``signals`` (structured array: "time", every FMU port, every system connector),
    ``names``, ``time``, ``result[name]``, ``final(name)``, ``to_csv(path)``; ``stop``,
    ``events``, ``t_end``, ``error`` as the master's; ``result`` the master's Result."""

    def __init__(self, result, flat: FlatSystem):
        self.result, self.flat = result, flat
        self.stop, self.events, self.t_end = result.stop, result.events, result.t_end
        self.error = result.error
        self._hier = {c.block_name: c.name for c in flat.components}
        self._signals = None

    def _name(self, master_name: str) -> str:
        block, dot, port = master_name.partition(".")
        return self._hier.get(block, block) + dot + port

    @property
    def signals(self) -> np.ndarray:
        if self._signals is None:
            raw = self.result.signals
            cols = {self._name(n): raw[n] for n in raw.dtype.names}
            for alias, spec in self.flat.aliases.items():
                if alias in cols:
                    continue
                if spec[0] == "signal":
                    src = cols.get(spec[1])
                    if src is not None:
                        cols[alias] = src if spec[2].is_identity else spec[2].gain * src + spec[2].offset
                else:
                    try:
                        cols[alias] = np.full(len(raw), float(spec[1]))
                    except (TypeError, ValueError):
                        pass  # a String/Enumeration value: not a column
            # typed ports keep the master's dtypes (int64, bool); converted aliases are float
            out = np.empty(len(raw), dtype=[(n, np.asarray(v).dtype) for n, v in cols.items()])
            for n, v in cols.items():
                out[n] = v
            self._signals = out
        return self._signals

    @property
    def names(self) -> list[str]:
        return list(self.signals.dtype.names)

    @property
    def time(self) -> np.ndarray:
        return self.signals["time"]

    def __getitem__(self, name: str) -> np.ndarray:
        s = self.signals
        for n in (name, f"{self.flat.name}.{name}"):
            if n in s.dtype.names:
                return s[n]
        raise KeyError(f"signal {name!r} was not recorded; recorded: {', '.join(s.dtype.names)}")

    def final(self, name: str) -> float:
        return float(self[name][-1])

    def to_csv(self, path) -> None:
        from cosim.master.observers import write_csv
        write_csv(path, self.signals)

    def __len__(self):
        return len(self.signals)

    def __repr__(self):
        return f"<SspResult {self.flat.name}: {len(self)} samples x {len(self.names)} signals>"


def _component_of(name: str, flat: FlatSystem):
    """(component, variable name) of the hierarchical (or root-relative) ``name``; None
    when it names no component."""
    for n in (name, f"{flat.name}.{name}"):
        best = None
        for c in flat.components:
            if n.startswith(c.name + ".") and (best is None or len(c.name) > len(best.name)):
                best = c
        if best is not None:
            return best, n[len(best.name) + 1:]
    return None


def _block_ref(name: str, flat: FlatSystem) -> str:
    """Master name ("Root__Sys__comp.var") of the hierarchical ``name`` (or root-relative)."""
    found = _component_of(name, flat)
    if found is None:
        raise SspError(_no_component(name, flat), archive=flat.path)
    c, var = found
    return f"{c.block_name}.{var}"


def _no_component(name: str, flat: FlatSystem) -> str:
    from cosim.config import suggest

    names = [c.name for c in flat.components]
    rel = [n[len(flat.name) + 1:] if n.startswith(flat.name + ".") else n for n in names]
    head = name.rsplit(".", 1)[0]
    close = suggest(head, rel + names, n=2)
    hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
    return (f"{name!r} names no component{hint}; the components: {', '.join(names)} "
            f"(a name is COMPONENT.VARIABLE, e.g. {names[0] + '.x' if names else 'comp.x'})")


def variable_problem(name: str, flat: FlatSystem, *, settable: bool = False) -> str | None:
    """Why the hierarchical ``name`` is no variable of a component of ``flat`` (None if it
    is one): the component, a close match and the component's inputs and outputs.
    ``settable``: the name is an event target, so inputs and parameters come first."""
    from cosim.config import suggest

    found = _component_of(name, flat)
    if found is None:
        return _no_component(name, flat)
    c, var = found
    mvs = c.model_description.modelVariables
    if any(v.name == var for v in mvs):
        return None
    ins = [v.name for v in mvs if v.causality == "input"]
    outs = [v.name for v in mvs if v.causality == "output"]
    pars = [v.name for v in mvs if v.causality == "parameter"]
    first = (ins + pars) if settable else (outs + ins)
    every = [v.name for v in mvs]
    # short names ("kk" for "k1") need a looser match than difflib's default
    close = (suggest(var, first, n=2) or suggest(var, every, n=2)
             or difflib.get_close_matches(var, first + every, n=2, cutoff=0.5))
    hint = f" (did you mean {' or '.join(repr(x) for x in dict.fromkeys(close))}?)" if close else ""

    def some(names):
        return (", ".join(names[:20]) + (" ..." if len(names) > 20 else "")) or "none"

    lists = [f"inputs: {some(ins)}", f"outputs: {some(outs)}"]
    if settable:
        lists.insert(1, f"parameters: {some(pars)}")
    elif len(mvs) > len(ins) + len(outs):
        lists.append(f"and {len(mvs) - len(ins) - len(outs)} other variables (any can be recorded)")
    return f"{c.name} has no variable {var!r}{hint}; its {'; '.join(lists)}"


def record_targets(flat: FlatSystem, names: Sequence[str]) -> dict[str, list[str]]:
    """{master block name: [FMU variables]} of the hierarchical ``names`` to record;
    raises :class:`SspError` for a name that is no variable (see :func:`variable_problem`)."""
    extra: dict[str, list[str]] = {}
    for name in names:
        why = variable_problem(name, flat)
        if why is not None:
            raise SspError(f"cannot record {name!r}: {why}", archive=flat.path)
        block, _, var = _block_ref(name, flat).partition(".")
        extra.setdefault(block, []).append(var)
    return extra


def build_system(path, step: float | None = None, *, workdir, method: str = "gauss-seidel",
                 sampled: bool = False, report: Callable[[str], None] | None = None,
                 isolate: bool = False, flat: FlatSystem | None = None, record: Sequence[str] = ()):
    """(master System, FlatSystem) of the archive ``path``, its FMUs extracted into
    ``workdir`` (which must outlive the run). FMUs without a binary for this platform are
    compiled (:mod:`.binaries`); ``report`` receives the messages. ``record``: further
    FMU variables to record (hierarchical names, e.g. "Root.SCSystem.circuit.inductor.i")."""
    from cosim.fmu import FmuBlock
    from cosim.master import System

    report = report or _report_default
    path = Path(path)
    flat = flat or read_ssp(path)
    h = step if step is not None else flat.step  # step=0 is an error below, not "none given"
    if h is None:
        h = DEFAULT_STEP
        report(f"{path.name}: the SSD suggests no step size; using {h} s (give step=/--step)")
    if not (h > 0):
        raise SspError(f"step must be positive, got {h!r}", archive=path)
    workdir = Path(workdir)
    with zipfile.ZipFile(path) as z:
        for c in flat.components:
            z.extract(c.source, workdir)
    s = System(h, start_time=flat.start_time, method=method)
    extra = record_targets(flat, record)
    for c in flat.components:
        md = c.model_description
        impls = [i for i in ((md.coSimulation, "cs"), (md.modelExchange, "me"))
                 if i[0] is not None and (c.interface is None or c.interface == i[1])]
        if not impls:
            raise SspError(f"component {c.name!r}: the FMU has no "
                           f"{'Model Exchange' if c.interface == 'me' else 'Co-Simulation'} "
                           f"interface (implementation= of the component)", archive=path,
                           file="SystemStructure.ssd", line=c.line, element="ssd:Component")
        interface = c.interface or impls[0][1]
        ident = (md.coSimulation if interface == "cs" else md.modelExchange).modelIdentifier
        fmu = ensure_binary(workdir / c.source, [ident], md.fmiVersion, archive=path,
                            component=c.name, report=report)
        outputs = c.outputs + [v for v in extra.get(c.block_name, ()) if v not in c.outputs + c.inputs]
        try:
            blk = FmuBlock(c.block_name, fmu, inputs=c.inputs, outputs=outputs, start=c.parameters,
                           interface=interface, isolate=isolate,
                           direct_feedthrough=c.hints["directFeedthrough"] and not sampled)
        except (ValueError, TypeError, KeyError) as e:  # the FMU does not fit its SSD entry
            msg = str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)
            # name the FMU in the archive, not the temporary folder it was extracted into
            msg = msg.replace(str(workdir / c.source), c.source).replace(str(workdir), path.name)
            raise SspError(f"component {c.name!r}: {msg}", archive=path, file="SystemStructure.ssd",
                           line=c.line, element="ssd:Component") from None
        if c.hints["initFirst"]:
            blk.init_feedthrough = ()
        s.add(blk)
    for src, dst, pm in flat.connections:
        s.connect(_block_ref(src, flat), _block_ref(dst, flat), pm)
    return s, flat


def run_ssp(path: str | os.PathLike, t_end: float | None = None, step: float | None = None, *,
            method: str = "gauss-seidel", sampled: bool = False, events: Sequence[tuple] = (),
            stop_when: Sequence = (), report: Callable[[str], None] | None = None,
            isolate: bool = False, record: Sequence[str] = (), strict: bool = False,
            flat: FlatSystem | None = None) -> SspResult:
    """Run an SSP archive with this project's master; returns an :class:`SspResult`.

    ``t_end`` / ``step`` [s]: default the DefaultExperiment stop time and the SSD's step
    suggestion. ``method`` "gauss-seidel" or "jacobi"; ``sampled=True`` ignores the
    directFeedthrough hints of this project's archives. ``events``: (t, "name.variable",
    value) with hierarchical names; ``stop_when``: stop specs of the master. ``report``:
    receives messages (compiled FMUs, the step used); default the logger
    ``cosim.exchange.ssp``. ``isolate``: FMUs in worker processes. ``record``: further
    FMU variables to record (hierarchical names). ``strict``: refuse FMUs whose model
    description fails fmpy's semantic checks (default: a warning in ``flat.notes``).
    ``flat``: the archive already read with :func:`read_ssp`.
    """
    path = Path(path)
    flat = flat or read_ssp(path, strict=strict)
    T = t_end if t_end is not None else flat.stop_time
    if T is None:
        raise SspError("no stop time (no DefaultExperiment stopTime); give t_end / --stop-time",
                       archive=path)
    if not (math.isfinite(T) and T > flat.start_time):
        raise SspError(f"the stop time {T!r} s is not after the start time {flat.start_time:g} s",
                       archive=path)
    tmp = Path(tempfile.mkdtemp(prefix="ssp_"))
    try:
        s, flat = build_system(path, step, workdir=tmp, method=method, sampled=sampled,
                               report=report, isolate=isolate, flat=flat, record=record)
        for t, target, value in events:
            s.at(t, _block_ref(target, flat), value)
        for sc in stop_when:
            s.stop_when(*sc) if isinstance(sc, tuple) else s.stop_when(sc)
        return SspResult(s.run(T), flat)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def simulate_with_fmpy(path: str | os.PathLike, t_end: float | None = None, step: float | None = None):
    """Run the archive with ``fmpy.ssp.simulation.simulate_ssp`` (Jacobi; flat SSP 1.0
    systems only), passing it the SSD's parameter bindings (which it does not apply by
    itself). Returns fmpy's structured array (fields "time" and "component.connector",
    names relative to the root system)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    flat = read_ssp(path)
    if not flat.version.startswith("1."):
        raise SspError(f"fmpy's simulate_ssp reads SSP 1.x only and this archive is SSP "
                       f"{flat.version}: run it with this project's master (without --fmpy), or "
                       f"write it as SSP 1.0 (cosim export-ssp --ssp-version 1.0)", archive=path)
    ps = ParameterSet(name="bindings")
    for c in flat.components:
        rel = c.name[len(flat.name) + 1:]
        for n, v in c.parameters.items():
            if isinstance(v, str):
                continue  # fmpy's simulate_ssp cannot set String variables
            p = Parameter(name=f"{rel}.{n}")
            p.value = v
            p.type = "Integer" if isinstance(v, int) and not isinstance(v, bool) else "Real"
            ps.parameters.append(p)
    h = step if step is not None else (flat.step or DEFAULT_STEP)
    if not (h > 0):
        raise SspError(f"step must be positive, got {h!r}", archive=path)
    T = t_end if t_end is not None else flat.stop_time
    return simulate_ssp(str(path), start_time=flat.start_time, stop_time=T, step_size=h,
                        parameter_set=ps)
