"""FmuBlock: an FMI 2.0 / 3.0 FMU (Co-Simulation or Model Exchange) as a master block.

This is the only module of the package that talks to fmpy and to FMI libraries.

* Loading, instantiation, start values, initialization, terminate/free use fmpy's
  wrappers (``FMU2Slave``/``FMU2Model``/``FMU3Slave``/``FMU3Model``); any failing call
  raises :class:`cosim.master.FmuError` naming the block, the FMI function, the status,
  the simulation time and the FMU's last log message.
* The hot path (set inputs, step, get outputs) calls the FMI functions through bound
  ctypes function pointers without argument conversion, on preallocated value-reference
  arrays and directly on the master's signal vector (no per-step allocation).
* Model Exchange: the block integrates the FMU between communication points with an
  embedded adaptive Dormand-Prince 5(4) integrator (``rtol``/``atol``, scaled by the
  state nominals), inputs held over the step; state events (event-indicator sign
  changes) are located by regula falsi to ``event_tol`` seconds and handled through
  event mode, as are time events and step events; ``n_state_events``/``event_times``
  report them. ``terminateSimulation`` from the FMU stops the run (a stop, not an error).
* FMU log messages go to the Python logger ``cosim.fmu`` (OK -> DEBUG, Warning/Discard
  -> WARNING, Error -> ERROR, Fatal -> CRITICAL), prefixed with the block name;
  ``last_message`` keeps the last one (errors preferred) for error reports.
* ``finish()`` always terminates and frees the instance, unloads the library and removes
  the extracted directory, also after an error (the master calls it in ``finally``).
* Bad files (:mod:`cosim.archive`): the archive is checked before anything is extracted
  (corrupt zip, entries escaping the folder, symlinks, zip bombs), extraction writes only
  into the block's own temporary folder, ``modelDescription.xml`` must be well-formed,
  schema-valid and of FMI 2.0/3.x, the binary for this platform must be there (the
  error lists the platforms the FMU has), and requested variables must exist (the
  error suggests close matches). All such errors are ``ValueError``/``KeyError`` naming
  the block, the FMU file and the entry, line or variable.
* ``isolate=True`` (:mod:`cosim.isolation`) runs the FMU in a worker process: a crash,
  ``abort()`` or a hang (``timeout`` seconds per call) of the FMU becomes an
  :class:`~cosim.master.FmuError` naming the block, the FMI function and the time,
  while the master survives and keeps what it recorded. Recommended for FMUs from other
  tools. Semantics and results are the same as in-process.

Timing semantics (see :mod:`cosim.master`): in the default *sampled* mode the block's
outputs at tick t are those after its previous step (outputs at communication point t,
computed with the inputs held over the previous interval), so a controller reading
them and driving the FMU's inputs is no algebraic loop. The direct dependencies of the
outputs on the inputs from ``<ModelStructure>`` (``dependencies``) are used to order
initialization, and, with ``direct_feedthrough=True``, at every tick: the block then
sets its inputs and reads its outputs at t (before stepping), is ordered after the
blocks feeding those inputs, and a cycle through it is an algebraic loop.
"""
from __future__ import annotations

import atexit
import ctypes
import logging
import math
import os
import shutil
import tempfile
import weakref
from collections import deque
from ctypes import POINTER, addressof, byref, c_bool, c_double, c_int, c_size_t, c_uint, c_uint32, c_void_p
from typing import Any, Mapping, Sequence

import numpy as np

from . import archive
from .blocks import Block
from .config import suggest
from .master import FmuError, FmuTerminate
from . import ports

__all__ = ["FmuBlock", "FmuVariable"]

log = logging.getLogger("cosim.fmu")

_LEVEL = {0: logging.DEBUG, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR,
          4: logging.CRITICAL, 5: logging.INFO}
_STATUS2 = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
_STATUS3 = ["OK", "Warning", "Discard", "Error", "Fatal"]
_REAL_TYPES = ("Real", "Float64")  # port types (the hot path moves doubles)


def _status_name(version: int, status: int) -> str:
    names = _STATUS2 if version == 2 else _STATUS3
    return names[status] if 0 <= status < len(names) else f"illegal status {status}"


# ---- FMI 2 logger dispatch ------------------------------------------------------------
# fmpy's native proxy (which formats the variadic message) calls one global Python
# function; it is ours, and it dispatches on the componentEnvironment to the block.
_FMI2_BLOCKS: "weakref.WeakValueDictionary[int, FmuBlock]" = weakref.WeakValueDictionary()
_FMI2_NEXT_ID = [1]


def _fmi2_log(env, instance_name, status, category, message):
    blk = _FMI2_BLOCKS.get(env or 0)
    if blk is not None:
        blk._on_log(status, category, message)
    else:  # an fmpy user outside this package: keep fmpy's behaviour
        label = _status_name(2, status).upper()
        print(f"[{label}] {message.decode('utf-8', 'replace') if message else ''}")


_FMI2_C_CALLBACKS: list = []  # [logger, allocate, free] ctypes callbacks, created once


def _fmi2_callbacks(env_id: int):
    """A fmi2CallbackFunctions struct whose logger reaches the block ``env_id``."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy

    if not _FMI2_C_CALLBACKS:
        _FMI2_C_CALLBACKS.extend([fmi2CallbackLoggerTYPE(_fmi2_log),
                                  fmi2CallbackAllocateMemoryTYPE(calloc),
                                  fmi2CallbackFreeMemoryTYPE(free)])
    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _FMI2_C_CALLBACKS
    cb.componentEnvironment = env_id
    # replaces cb.logger by fmpy's native proxy, which formats the variadic message and
    # calls one global Python function: (re)make it ours before every instantiation
    addLoggerProxy(byref(cb))
    return cb


class FmuVariable:
    """Description of one FMU variable (name, value reference, type, causality, unit)."""

    __slots__ = ("name", "vr", "type", "causality", "variability", "initial", "unit", "start",
                 "description")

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

    def __repr__(self):
        return f"FmuVariable({self.name!r}, vr={self.vr}, {self.type}, {self.causality}, unit={self.unit!r})"


def _parse(value: str | None, typ: str):
    if value is None:
        return None
    if typ in _REAL_TYPES:
        return float(value)
    if typ == "Boolean":
        return value.strip().lower() in ("true", "1")
    if typ == "String":
        return value
    try:
        return int(value)
    except ValueError:
        return float(value)


class FmuBlock(Block):
    """An FMU as a block of the master.

    Parameters
    ----------
    name : block name ("plant").
    path : path of the ``.fmu`` file (FMI 2.0 or 3.0).
    inputs, outputs : FMU variable names used as block ports (default: all Real/Float64
        variables with causality input / output). Outputs may name any Real variable.
    start : start values and parameters by name, set before initialization.
    period : communication step of the block [s] (None: the master's base step).
    interface : "cs" (Co-Simulation) or "me" (Model Exchange); default "cs" when the
        FMU offers it, else "me".
    direct_feedthrough : use the ModelStructure dependencies at every tick (see module).
    debug_logging : instantiate with loggingOn (the FMU's debug messages).
    rtol, atol, max_step, event_tol : Model Exchange integrator settings (atol is
        multiplied by each state's nominal value; max_step [s]; event_tol [s]).
    tolerance : tolerance passed to the FMU at initialization (None: not defined).
    validate : also run fmpy's semantic checks of the model description (unique names,
        start values, causality/variability combinations); the XML schema is always checked.
    isolate : run the FMU in a separate worker process (see :mod:`cosim.isolation`);
        recommended for FMUs from other tools.
    timeout : with ``isolate``, the longest wall time [s] one FMU call may take before the
        FMU counts as hanging (None: no limit).
    limits : :class:`cosim.archive.ArchiveLimits` for the FMU archive (default sizes).
    """

    def __init__(self, name: str, path: str | os.PathLike, *, inputs: Sequence[str] | None = None,
                 outputs: Sequence[str] | None = None, start: Mapping[str, Any] | None = None,
                 period: float | None = None, interface: str | None = None,
                 direct_feedthrough: bool = False, debug_logging: bool = False,
                 rtol: float = 1e-6, atol: float = 1e-9, max_step: float | None = None,
                 event_tol: float = 1e-10, tolerance: float | None = None,
                 validate: bool = False, isolate: bool = False, timeout: float | None = 60.0,
                 limits: archive.ArchiveLimits | None = None):
        super().__init__(name, period)
        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise FileNotFoundError(f"FmuBlock {name!r}: no FMU at {self.path}")
        self.limits = limits or archive.DEFAULT_LIMITS
        if timeout is not None and not (timeout > 0):
            raise ValueError(f"FmuBlock {name!r}: timeout must be positive (seconds) or None, got {timeout!r}")
        self.isolate = bool(isolate)
        self.timeout = timeout
        self._init_kwargs = dict(inputs=inputs, outputs=outputs, start=dict(start or {}),
                                 period=period, interface=interface,
                                 direct_feedthrough=direct_feedthrough, debug_logging=debug_logging,
                                 rtol=rtol, atol=atol, max_step=max_step, event_tol=event_tol,
                                 tolerance=tolerance, validate=False, limits=limits)
        try:
            md = archive.read_model_description(self.path, limits=self.limits)
        except archive.FmuArchiveError as e:
            raise archive.FmuArchiveError(f"FmuBlock {name!r}: {e}", path=e.path, entry=e.entry,
                                          line=e.line, element=e.element) from None
        if validate:
            from fmpy.validation import validate_model_description
            problems = validate_model_description(md, validate_variable_names=True)
            if problems:
                raise archive.FmuArchiveError(
                    f"FmuBlock {name!r}: {self.path}: {archive.MD_NAME}: " + "; ".join(problems),
                    path=self.path, entry=archive.MD_NAME)
        self.model_description = md
        self.fmi_version = int(md.fmiVersion.split(".")[0])
        if interface is None:
            interface = "cs" if md.coSimulation is not None else "me"
        interface = interface.lower()
        if interface not in ("cs", "me"):
            raise ValueError(f"FmuBlock {name!r}: interface must be 'cs' or 'me', got {interface!r}")
        impl = md.coSimulation if interface == "cs" else md.modelExchange
        if impl is None:
            raise ValueError(f"FmuBlock {name!r}: {self.path} has no "
                             f"{'Co-Simulation' if interface == 'cs' else 'Model Exchange'} interface")
        self.interface = interface
        self.model_identifier = impl.modelIdentifier
        self.rtol, self.atol, self.max_step, self.event_tol = rtol, atol, max_step, event_tol
        self.tolerance = tolerance
        self.debug_logging = debug_logging

        self.variables: dict[str, FmuVariable] = {}
        for v in md.modelVariables:
            self.variables[v.name] = FmuVariable(v)
        for u in md.unitDefinitions or []:
            b = u.baseUnit
            if b is not None:
                ports.register_unit(u.name, (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad),
                                    b.factor, b.offset)

        def pick(names, causalities, what):
            if names is None:
                return tuple(v.name for v in md.modelVariables
                             if v.causality in causalities and v.type in _REAL_TYPES
                             and not v.dimensions)
            out = []
            for n in names:
                var = self.variables.get(n)
                if var is None:
                    close = suggest(n, self.variables, n=3)
                    hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
                    raise KeyError(f"FmuBlock {name!r}: the FMU {self.path} has no variable {n!r}"
                                   f"{hint}; {what}s: {', '.join(self._names_of(causalities))}")
                if var.type not in _REAL_TYPES:
                    raise TypeError(f"FmuBlock {name!r}: {what} {n!r} is {var.type}; ports must be "
                                    f"Real/Float64 (set other types with start= or events)")
                out.append(n)
            if len(set(out)) != len(out):
                raise ValueError(f"FmuBlock {name!r}: a {what} is listed twice")
            return tuple(out)

        self.inputs = pick(inputs, ("input",), "input")
        for n in self.inputs:
            var = self.variables[n]
            if var.causality != "input" and not (var.causality == "parameter"
                                                 and var.variability == "tunable"):
                raise ValueError(f"FmuBlock {name!r}: {n!r} has causality {var.causality}; an "
                                 f"input port must be an input or a tunable parameter")
        self.outputs = pick(outputs, ("output",), "output")
        self.units = {n: self.variables[n].unit for n in self.inputs + self.outputs
                      if self.variables[n].unit}
        self.parameters = tuple(v.name for v in md.modelVariables
                                if v.causality in ("parameter", "input"))

        # direct dependencies of outputs on inputs (ModelStructure/Outputs)
        all_inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        deps: dict[str, tuple[str, ...]] = {}
        for unk in md.outputs:
            if unk.dependencies is None:  # no attribute: depends on all knowns
                d = tuple(all_inputs)
            else:
                d = tuple(x.name for x in unk.dependencies if x.causality == "input")
            deps[unk.variable.name] = d
        for n in self.outputs:
            if n not in deps:  # not an output in ModelStructure (e.g. a local): be safe
                deps[n] = tuple(all_inputs)
        self.dependencies: dict[str, tuple[str, ...]] = {n: deps[n] for n in self.outputs}
        direct = {i for n in self.outputs for i in deps[n]}
        #: inputs that some selected output depends on directly at the same instant
        self.direct_inputs = tuple(i for i in self.inputs if i in direct)
        self.init_feedthrough = self.direct_inputs
        self.direct_feedthrough = bool(direct_feedthrough)
        self.feedthrough = self.direct_inputs if self.direct_feedthrough else False

        self.start_values: dict[str, Any] = dict(start or {})
        for n in self.start_values:
            if n not in self.variables:
                close = suggest(n, self.variables, n=3)
                hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
                raise KeyError(f"FmuBlock {name!r}: start value for unknown variable {n!r}{hint} "
                               f"(FMU {self.path})")
        self.input_start = []
        for n in self.inputs:
            v = self.start_values.get(n, _parse(self.variables[n].start, self.variables[n].type))
            self.input_start.append(0.0 if v is None else float(v))

        n_states = md.numberOfContinuousStates if self.fmi_version == 3 else len(md.derivatives)
        self.n_states = int(n_states or 0)
        self.n_event_indicators = int(md.numberOfEventIndicators or 0)

        # runtime
        self.time = math.nan
        self.last_message: str | None = None
        self.last_error_message: str | None = None
        self.messages: deque = deque(maxlen=200)
        self.n_state_events = 0
        self.n_time_events = 0
        self.n_step_events = 0
        self.event_times: list[float] = []
        self.n_rhs = 0
        self._fmu = None
        self._unzipdir: str | None = None
        self._initialized = False
        self._running = False
        self._terminated = False
        self._failed = False
        self._fast = None
        self._env_id = 0
        self._proxy = None  # isolation.WorkerProxy with isolate=True
        self._external_unzipdir: str | None = None  # set in a worker: extracted by the parent
        self._track = None  # set in a worker: wraps FMI calls to mark the one in progress
        self._dt = None

    # ---- descriptions -------------------------------------------------------------------
    def _names_of(self, causalities):
        return [v.name for v in self.variables.values() if v.causality in causalities]

    def __repr__(self):
        return (f"FmuBlock({self.name!r}, {os.path.basename(self.path)!r}, FMI {self.fmi_version}, "
                f"{self.interface.upper()})")

    # ---- logging ------------------------------------------------------------------------
    def _on_log(self, status, category, message):
        msg = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message or "")
        cat = category.decode("utf-8", "replace") if isinstance(category, bytes) else str(category or "")
        status = int(status)
        self.last_message = msg
        if status >= 1:
            self.last_error_message = msg
        self.messages.append((status, cat, msg))
        log.log(_LEVEL.get(status, logging.ERROR), "%s: [%s] %s", self.name, cat, msg)

    @property
    def fmu_message(self) -> str | None:
        """The FMU's last log message (the last warning/error one if any)."""
        return self.last_error_message or self.last_message

    def _error(self, function: str, status: int, time: float | None = None, extra: str = ""):
        t = self.time if time is None else time
        self._failed = self._failed or status >= 4  # after Fatal only freeInstance is allowed
        msg = self.fmu_message
        text = (f"block {self.name!r}: {function} returned {_status_name(self.fmi_version, status)} "
                f"at t = {t:.9g} s" + (f" ({extra})" if extra else "")
                + (f"; FMU message: {msg}" if msg else "; the FMU logged no message"))
        return FmuError(text, block=self.name, function=function,
                        status=_status_name(self.fmi_version, status), time=t, fmu_message=msg)

    def _call(self, function: str, fn, *args):
        """Call an fmpy wrapper, converting its exception into an FmuError."""
        from fmpy.fmi1 import FMICallException
        try:
            return fn(*args)
        except FMICallException as e:
            raise self._error(function, e.status) from None

    # ---- life cycle -----------------------------------------------------------------------
    def _extract(self) -> str:
        """Check the archive and the binary for this platform, extract into a new
        temporary folder (owned by this block, removed by ``finish``); returns it."""
        try:
            infos = archive.check_archive(self.path, self.limits)
            archive.check_binary(self.path, self.fmi_version, self.model_identifier,
                                 [zi.filename for zi in infos])
        except archive.FmuArchiveError as e:
            raise archive.FmuArchiveError(f"FmuBlock {self.name!r}: {e}", path=e.path,
                                          entry=e.entry) from None
        self._unzipdir = tempfile.mkdtemp(prefix=f"cosim_{self.name}_")
        _LIVE_DIRS.add(self._unzipdir)
        try:
            archive.safe_extract(self.path, self._unzipdir, self.limits)
        except archive.FmuArchiveError as e:
            raise archive.FmuArchiveError(f"FmuBlock {self.name!r}: {e}", path=e.path,
                                          entry=e.entry) from None
        except OSError as e:
            raise ValueError(f"FmuBlock {self.name!r}: cannot extract {self.path}: {e}") from e
        return self._unzipdir

    def _load(self):
        unzipdir = self._external_unzipdir or self._extract()
        md = self.model_description
        kw = dict(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=self.model_identifier,
                  instanceName=self.name)
        if self.fmi_version == 2:
            from fmpy.fmi2 import FMU2Model, FMU2Slave
            cls = FMU2Slave if self.interface == "cs" else FMU2Model
        else:
            from fmpy.fmi3 import FMU3Model, FMU3Slave
            cls = FMU3Slave if self.interface == "cs" else FMU3Model
        try:
            self._fmu = cls(**kw)
        except Exception as e:  # noqa: BLE001 - fmpy: missing functions, dlopen errors
            raise ValueError(f"FmuBlock {self.name!r}: cannot load the FMU's shared library "
                             f"from {self.path}: {e}") from None
        if self._track is not None:
            self._track(self._fmu)

    def start(self, t0: float, u: Sequence[float]) -> Sequence[float]:
        """Load, instantiate, set start values and inputs ``u``, initialize at t0 [s];
        return the outputs at t0."""
        if self._fmu is not None or self._proxy is not None:
            raise RuntimeError(f"FmuBlock {self.name!r} was already started")
        self.time = float(t0)
        if self.isolate:
            return self._start_isolated(t0, u)
        self._load()
        f = self._fmu
        if self.fmi_version == 2:
            self._env_id = _FMI2_NEXT_ID[0]
            _FMI2_NEXT_ID[0] += 1
            _FMI2_BLOCKS[self._env_id] = self
            self._callbacks = _fmi2_callbacks(self._env_id)
            try:
                f.instantiate(callbacks=self._callbacks, loggingOn=self.debug_logging)
            except Exception as e:  # noqa: BLE001 - fmpy raises a bare Exception
                raise self._instantiate_error(e) from None
        else:
            def logm(env, status, category, message):
                self._on_log(status, category, message)
            try:
                f.instantiate(loggingOn=self.debug_logging, logMessage=logm)
            except Exception as e:  # noqa: BLE001
                raise self._instantiate_error(e) from None
        self._bind_functions()
        # start values of parameters and other variables, before initialization
        for n, v in self.start_values.items():
            if n not in self.inputs:
                self.set(n, v)
        if self.fmi_version == 2:
            self._call("fmi2SetupExperiment", f.setupExperiment, self.tolerance, self.time)
            self._call("fmi2EnterInitializationMode", f.enterInitializationMode)
        else:
            self._call("fmi3EnterInitializationMode", f.enterInitializationMode, self.tolerance,
                       self.time)
        self._initialized = True
        if self.inputs:
            self._set_reals(self._vri, [float(x) for x in u], "input")
        fn = "fmi2ExitInitializationMode" if self.fmi_version == 2 else "fmi3ExitInitializationMode"
        self._call(fn, f.exitInitializationMode)
        self._running = True  # terminate is allowed from here on
        if self.interface == "me":
            self._me_init()
        return tuple(self._get_reals(self._vro)) if self.outputs else ()

    def _start_isolated(self, t0, u):
        from .isolation import WorkerProxy

        unzipdir = self._extract()
        self._proxy = WorkerProxy(self, unzipdir, self.timeout)
        spec = dict(self._init_kwargs, name=self.name, path=self.path, unzipdir=unzipdir,
                    log_level=log.getEffectiveLevel())
        self._proxy.init(spec)
        y = self._proxy.call("start", float(t0), [float(x) for x in u], dict(self.start_values),
                             self._dt, time=float(t0))
        self._running = True
        return tuple(y)

    def _instantiate_error(self, e):
        fn = ("fmi2Instantiate" if self.fmi_version == 2 else
              "fmi3InstantiateCoSimulation" if self.interface == "cs" else "fmi3InstantiateModelExchange")
        err = self._error(fn, 3, extra=str(e))
        return err

    def step(self, t: float, dt: float, u: Sequence[float]) -> Sequence[float]:
        """Set inputs ``u`` (held over the step), advance from t to t + dt [s], return the
        outputs at t + dt (slow path; the master uses the bound fast path)."""
        if self._proxy is not None:
            y = self._proxy.call("step", float(t), float(dt), [float(x) for x in u], time=float(t))
            self.time = t + dt
            return y
        if self.inputs:
            self._set_reals(self._vri, [float(x) for x in u], "input")
        self._advance(t, dt)
        return tuple(self._get_reals(self._vro)) if self.outputs else ()

    def outputs_now(self) -> tuple[float, ...]:
        """Current values of the output ports (after setting inputs: with feedthrough)."""
        if self._proxy is not None:
            return self._proxy.call("outputs_now")
        return tuple(self._get_reals(self._vro)) if self.outputs else ()

    def finish(self) -> None:
        """Terminate and free the FMU, unload its library, remove the extracted files.
        Safe to call more than once and after errors."""
        f, self._fmu = self._fmu, None
        proxy, self._proxy = self._proxy, None
        try:
            if proxy is not None:
                t_now = self._fast.V[0] if self._fast is not None else self.time
                proxy.finish(t_now)
                self._terminated = True
            if f is not None and getattr(f, "component", None):
                if self._running and not self._terminated and not self._failed:
                    try:
                        st = f.terminate()  # noqa: F841 - fmpy raises on error status
                    except Exception as e:  # noqa: BLE001 - keep freeing
                        log.warning("%s: terminate failed: %s", self.name, e)
                self._terminated = True
                try:
                    f.freeInstance()  # also unloads the library
                except Exception as e:  # noqa: BLE001
                    log.warning("%s: freeInstance failed: %s", self.name, e)
            elif f is not None:
                try:
                    f.freeLibrary()
                except Exception as e:  # noqa: BLE001
                    log.warning("%s: freeLibrary failed: %s", self.name, e)
        finally:
            self._fast = None
            self._raw = None
            if self._unzipdir is not None:
                shutil.rmtree(self._unzipdir, ignore_errors=True)
                _LIVE_DIRS.discard(self._unzipdir)
                self._unzipdir = None
            if self._env_id:
                _FMI2_BLOCKS.pop(self._env_id, None)

    def __del__(self):
        try:
            if self._fmu is not None or self._unzipdir is not None or self._proxy is not None:
                self.finish()
        except Exception:  # noqa: BLE001 - never raise from __del__
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.finish()

    # ---- variable access (slow path) ------------------------------------------------------
    def _var(self, name):
        v = self.variables.get(name)
        if v is None:
            raise KeyError(f"FmuBlock {self.name!r}: the FMU has no variable {name!r}")
        return v

    def set(self, name: str, value) -> None:
        """Set FMU variable ``name`` (any type) now, e.g. a tunable parameter or an input."""
        v = self._var(name)
        f = self._fmu
        if self._proxy is not None:
            t = self._fast.V[0] if self._fast is not None else self.time
            self._proxy.call("set", name, value, time=t)
            if name in self.inputs and self._fast is not None:
                self._fast.V[self._fast.in_off + self.inputs.index(name)] = float(value)
            return
        if f is None:
            self.start_values[name] = value
            if name in self.inputs:
                self.input_start[self.inputs.index(name)] = float(value)
            return
        t = v.type
        if self.fmi_version == 2:
            if t == "Real":
                self._call("fmi2SetReal", f.setReal, [v.vr], [float(value)])
            elif t in ("Integer", "Enumeration"):
                self._call("fmi2SetInteger", f.setInteger, [v.vr], [int(value)])
            elif t == "Boolean":
                self._call("fmi2SetBoolean", f.setBoolean, [v.vr], [bool(value)])
            elif t == "String":
                self._call("fmi2SetString", f.setString, [v.vr], [str(value)])
            else:
                raise TypeError(f"FmuBlock {self.name!r}: cannot set {name!r} of type {t}")
        else:
            setter = {"Float64": ("fmi3SetFloat64", f.setFloat64, float),
                      "Float32": ("fmi3SetFloat32", f.setFloat32, float),
                      "Int8": ("fmi3SetInt8", f.setInt8, int), "UInt8": ("fmi3SetUInt8", f.setUInt8, int),
                      "Int16": ("fmi3SetInt16", f.setInt16, int), "UInt16": ("fmi3SetUInt16", f.setUInt16, int),
                      "Int32": ("fmi3SetInt32", f.setInt32, int), "UInt32": ("fmi3SetUInt32", f.setUInt32, int),
                      "Int64": ("fmi3SetInt64", f.setInt64, int), "UInt64": ("fmi3SetUInt64", f.setUInt64, int),
                      "Enumeration": ("fmi3SetInt64", f.setInt64, int),
                      "Boolean": ("fmi3SetBoolean", f.setBoolean, bool),
                      "String": ("fmi3SetString", f.setString, str)}.get(t)
            if setter is None:
                raise TypeError(f"FmuBlock {self.name!r}: cannot set {name!r} of type {t}")
            fn, meth, conv = setter
            self._call(fn, meth, [v.vr], [conv(value)])
        if name in self.inputs and self._fast is not None:
            self._fast.V[self._fast.in_off + self.inputs.index(name)] = float(value)

    def get(self, name: str):
        """Current value of FMU variable ``name`` (any type)."""
        v = self._var(name)
        f = self._fmu
        if self._proxy is not None:
            t = self._fast.V[0] if self._fast is not None else self.time
            return self._proxy.call("get", name, time=t)
        if f is None:
            raise RuntimeError(f"FmuBlock {self.name!r} is not running")
        t = v.type
        if self.fmi_version == 2:
            getter = {"Real": ("fmi2GetReal", f.getReal), "Integer": ("fmi2GetInteger", f.getInteger),
                      "Enumeration": ("fmi2GetInteger", f.getInteger),
                      "Boolean": ("fmi2GetBoolean", f.getBoolean),
                      "String": ("fmi2GetString", f.getString)}[t]
        else:
            getter = {"Float64": ("fmi3GetFloat64", f.getFloat64), "Float32": ("fmi3GetFloat32", f.getFloat32),
                      "Int32": ("fmi3GetInt32", f.getInt32), "Int64": ("fmi3GetInt64", f.getInt64),
                      "Int8": ("fmi3GetInt8", f.getInt8), "UInt8": ("fmi3GetUInt8", f.getUInt8),
                      "Int16": ("fmi3GetInt16", f.getInt16), "UInt16": ("fmi3GetUInt16", f.getUInt16),
                      "UInt32": ("fmi3GetUInt32", f.getUInt32), "UInt64": ("fmi3GetUInt64", f.getUInt64),
                      "Enumeration": ("fmi3GetInt64", f.getInt64),
                      "Boolean": ("fmi3GetBoolean", f.getBoolean),
                      "String": ("fmi3GetString", f.getString)}[t]
        val = self._call(getter[0], getter[1], [v.vr])[0]
        return val.decode() if isinstance(val, bytes) else val

    # ---- raw ctypes binding -----------------------------------------------------------------
    def _bind_functions(self):
        """Bind the hot-path FMI functions as ctypes pointers without argtypes."""
        dll = self._fmu.dll
        FP = dll._FuncPtr

        def fn(name):
            f = FP((name, dll))
            f.restype = c_int
            return f

        self._comp = c_void_p(self._fmu.component)
        v = self.fmi_version
        self._raw = r = {}
        names = (["fmi2SetReal", "fmi2GetReal"] if v == 2 else ["fmi3SetFloat64", "fmi3GetFloat64"])
        if self.interface == "cs":
            names.append("fmi2DoStep" if v == 2 else "fmi3DoStep")
        else:
            names += ([f"fmi{v}SetTime", f"fmi{v}SetContinuousStates",
                       "fmi2GetDerivatives" if v == 2 else "fmi3GetContinuousStateDerivatives",
                       f"fmi{v}GetEventIndicators", f"fmi{v}CompletedIntegratorStep",
                       f"fmi{v}EnterEventMode", f"fmi{v}EnterContinuousTimeMode",
                       f"fmi{v}GetContinuousStates", f"fmi{v}GetNominalsOfContinuousStates",
                       "fmi2NewDiscreteStates" if v == 2 else "fmi3UpdateDiscreteStates"])
        for n in names:
            r[n] = fn(n)
        if self._track is not None and self.interface == "me":
            self._track(r)  # the worker marks each ME call (CS marks set/doStep/get inline)
        VR = c_uint if v == 2 else c_uint32
        self._vri = (VR * max(1, len(self.inputs)))(*[self.variables[n].vr for n in self.inputs])
        self._vro = (VR * max(1, len(self.outputs)))(*[self.variables[n].vr for n in self.outputs])
        self._ni = c_size_t(len(self.inputs))
        self._no = c_size_t(len(self.outputs))
        self._buf_i = (c_double * max(1, len(self.inputs)))()
        self._buf_o = (c_double * max(1, len(self.outputs)))()
        self._t_c = c_double(0.0)
        self._h_c = c_double(0.0)
        self._true = c_bool(True) if v == 3 else 1
        if v == 3:
            self._b1, self._b2, self._b3 = c_bool(), c_bool(), c_bool()
            self._d1 = c_double()
            self._pb1, self._pb2, self._pb3 = ctypes.pointer(self._b1), ctypes.pointer(self._b2), ctypes.pointer(self._b3)
            self._pd1 = ctypes.pointer(self._d1)

    def _chk(self, function, st, time=None):
        if st:
            if st == 1:
                log.warning("%s: %s returned Warning at t = %.9g s%s", self.name, function,
                            self.time if time is None else time,
                            f": {self.last_message}" if self.last_message else "")
                return
            raise self._error(function, st, time)

    def _set_reals(self, vr_arr, values, what="value"):
        n = len(values)
        buf = (c_double * max(1, n))(*values)
        if self.fmi_version == 2:
            self._chk("fmi2SetReal", self._raw["fmi2SetReal"](self._comp, vr_arr, c_size_t(n), buf))
        else:
            self._chk("fmi3SetFloat64", self._raw["fmi3SetFloat64"](self._comp, vr_arr, c_size_t(n), buf, c_size_t(n)))

    def _get_reals(self, vr_arr):
        n = len(self.outputs) if vr_arr is self._vro else len(vr_arr)
        buf = (c_double * max(1, n))()
        if self.fmi_version == 2:
            self._chk("fmi2GetReal", self._raw["fmi2GetReal"](self._comp, vr_arr, c_size_t(n), buf))
        else:
            self._chk("fmi3GetFloat64", self._raw["fmi3GetFloat64"](self._comp, vr_arr, c_size_t(n), buf, c_size_t(n)))
        return list(buf[:n])

    def _advance(self, t: float, dt: float):
        """Advance the FMU from t to t + dt [s] with the inputs already set."""
        if self.interface == "me":
            self._me_advance(t, dt)
            return
        self.time = t
        if self.fmi_version == 2:
            self._chk("fmi2DoStep", self._raw["fmi2DoStep"](self._comp, c_double(t), c_double(dt), 1))
        else:
            st = self._raw["fmi3DoStep"](self._comp, c_double(t), c_double(dt), self._true,
                                         self._pb1, self._pb2, self._pb3, self._pd1)
            self._chk("fmi3DoStep", st)
            if self._b2.value:
                raise FmuTerminate(self.name, t + dt if not self._b3.value else self._d1.value)
        self.time = t + dt

    # ---- fast path for the master ---------------------------------------------------------------
    def _fast_ops(self, V, in_off: int, out_off: int, time_cell, prefix: str):
        """Code and objects for the master's generated loop.

        ``V``: the master's ctypes double array; inputs are read from V[in_off:in_off+ni],
        outputs written to V[out_off:out_off+no]; ``time_cell``: a c_double sharing V[0]
        (the current time). Returns (namespace, set_lines, advance_lines, get_lines);
        names in the lines are prefixed with ``prefix``. Each status is checked; a
        failing call raises FmuError from ``{prefix}chk``.
        """
        p = prefix
        if self._proxy is not None:
            return self._fast_ops_isolated(V, in_off, out_off, p)
        base = addressof(V)
        ns: dict[str, Any] = {}
        self._fast = _Fast(V, in_off, out_off)
        v = self.fmi_version
        ns[p + "c"] = self._comp
        ns[p + "chk"] = self._fast_fail
        ns[p + "tc"] = time_cell
        set_lines, adv_lines, get_lines = [], [], []
        if self.inputs:
            ns[p + "sr"] = self._raw["fmi2SetReal" if v == 2 else "fmi3SetFloat64"]
            ns[p + "vri"] = self._vri
            ns[p + "ni"] = self._ni
            ns[p + "pi"] = c_void_p(base + 8 * in_off)
            extra = f", {p}ni" if v == 3 else ""
            set_lines = [f"st = {p}sr({p}c, {p}vri, {p}ni, {p}pi{extra})",
                         f"if st: {p}chk(st, 0)"]
        if self.outputs:
            ns[p + "gr"] = self._raw["fmi2GetReal" if v == 2 else "fmi3GetFloat64"]
            ns[p + "vro"] = self._vro
            ns[p + "no"] = self._no
            ns[p + "po"] = c_void_p(base + 8 * out_off)
            extra = f", {p}no" if v == 3 else ""
            get_lines = [f"st = {p}gr({p}c, {p}vro, {p}no, {p}po{extra})",
                         f"if st: {p}chk(st, 1)"]
        if self.interface == "cs":
            ns[p + "h"] = self._h_c  # value set by the master via set_period
            ns[p + "ds"] = self._raw["fmi2DoStep" if v == 2 else "fmi3DoStep"]
            if v == 2:
                adv_lines = [f"st = {p}ds({p}c, {p}tc, {p}h, 1)", f"if st: {p}chk(st, 2)"]
            else:
                ns[p + "T"] = self._true
                ns[p + "b1"], ns[p + "b2"], ns[p + "b3"], ns[p + "d1"] = self._pb1, self._pb2, self._pb3, self._pd1
                ns[p + "term"] = self._b2
                ns[p + "tchk"] = self._fast_terminate
                adv_lines = [f"st = {p}ds({p}c, {p}tc, {p}h, {p}T, {p}b1, {p}b2, {p}b3, {p}d1)",
                             f"if st: {p}chk(st, 2)",
                             f"if {p}term.value: {p}tchk()"]
        else:
            ns[p + "adv"] = self._me_advance_fast
            adv_lines = [f"{p}adv(t)"]
        return ns, set_lines, adv_lines, get_lines

    def _fast_ops_isolated(self, V, in_off, out_off, p):
        """The isolated block in the master's loop: one round trip to the worker per
        phase (set+advance+get for a state block; set+get and advance with direct
        feedthrough)."""
        self._fast = _Fast(V, in_off, out_off)
        ns, step, setget, adv = self._proxy.fast_lines(V, in_off, out_off, p)
        if self.direct_feedthrough:
            return ns, setget, adv, []
        return ns, [], step, []

    def set_period(self, dt: float) -> None:
        """Communication step size [s] used by the fast path (set by the master)."""
        self._dt = float(dt)
        if self._proxy is not None:
            self._proxy.call("set_period", float(dt))
            return
        self._h_c.value = float(dt)

    def _fast_fail(self, st, which):
        t = self._fast.V[0] if self._fast is not None else self.time
        v = self.fmi_version
        fn = [("fmi2SetReal" if v == 2 else "fmi3SetFloat64"),
              ("fmi2GetReal" if v == 2 else "fmi3GetFloat64"),
              ("fmi2DoStep" if v == 2 else "fmi3DoStep")][which]
        self.time = t
        self._chk(fn, st, t)

    def _fast_terminate(self):
        t = self._fast.V[0]
        raise FmuTerminate(self.name, t + self._dt)

    def _me_advance_fast(self, t):
        self._me_advance(t, self._dt)

    # ---- Model Exchange integration -------------------------------------------------------------
    def _me_init(self):
        v = self.fmi_version
        n, nz = self.n_states, self.n_event_indicators
        self._nx = c_size_t(n)
        self._nz = c_size_t(nz)
        self._x = np.zeros(max(n, 1))
        self._xp = self._x.ctypes.data_as(POINTER(c_double))
        self._dx = np.zeros(max(n, 1))
        self._dxp = self._dx.ctypes.data_as(POINTER(c_double))
        self._z = np.zeros(max(nz, 1))
        self._zp = self._z.ctypes.data_as(POINTER(c_double))
        self._nom = np.ones(max(n, 1))
        self._nomp = self._nom.ctypes.data_as(POINTER(c_double))
        self._K = np.zeros((7, max(n, 1)))
        if v == 2:
            from fmpy.fmi2 import fmi2EventInfo
            self._einfo = fmi2EventInfo()
            self._einfo_p = byref(self._einfo)
            self._ci1, self._ci2 = c_int(), c_int()
            self._ci_p = (ctypes.pointer(self._ci1), ctypes.pointer(self._ci2))
        else:
            self._eb = [c_bool() for _ in range(5)]
            self._ed = c_double()
            self._eb_p = [ctypes.pointer(b) for b in self._eb]
            self._ed_p = ctypes.pointer(self._ed)
            self._cb1, self._cb2 = c_bool(), c_bool()
            self._cb_p = (ctypes.pointer(self._cb1), ctypes.pointer(self._cb2))
        self._next_event = math.inf
        self._h_int = None
        # FMI 2: after exitInitializationMode the FMU is in event mode; FMI 3 also
        # (exitInitializationMode -> Event Mode for ME)
        self._event_iteration()
        self._me_enter_ct()
        self._read_states()

    def _me_enter_ct(self):
        v = self.fmi_version
        self._chk(f"fmi{v}EnterContinuousTimeMode",
                  self._raw[f"fmi{v}EnterContinuousTimeMode"](self._comp))

    def _read_states(self):
        v = self.fmi_version
        if self.n_states:
            self._chk(f"fmi{v}GetContinuousStates",
                      self._raw[f"fmi{v}GetContinuousStates"](self._comp, self._xp, self._nx))
            self._chk(f"fmi{v}GetNominalsOfContinuousStates",
                      self._raw[f"fmi{v}GetNominalsOfContinuousStates"](self._comp, self._nomp, self._nx))
            self._nom[self._nom <= 0] = 1.0
        if self.n_event_indicators:
            self._chk(f"fmi{v}GetEventIndicators",
                      self._raw[f"fmi{v}GetEventIndicators"](self._comp, self._zp, self._nz))

    def _event_iteration(self):
        """Iterate discrete states in event mode; update the next time event."""
        v = self.fmi_version
        for _ in range(1000):
            if v == 2:
                e = self._einfo
                self._chk("fmi2NewDiscreteStates", self._raw["fmi2NewDiscreteStates"](self._comp, self._einfo_p))
                need, term = e.newDiscreteStatesNeeded, e.terminateSimulation
                nxt_def, nxt = e.nextEventTimeDefined, e.nextEventTime
            else:
                p = self._eb_p
                self._chk("fmi3UpdateDiscreteStates", self._raw["fmi3UpdateDiscreteStates"](
                    self._comp, p[0], p[1], p[2], p[3], p[4], self._ed_p))
                need, term = self._eb[0].value, self._eb[1].value
                nxt_def, nxt = self._eb[4].value, self._ed.value
            if term:
                raise FmuTerminate(self.name, self.time)
            if not need:
                break
        else:
            raise self._error("event iteration", 3, extra="no convergence in 1000 iterations")
        self._next_event = nxt if nxt_def else math.inf

    def _set_time(self, t):
        self._t_c.value = t
        v = self.fmi_version
        st = self._raw[f"fmi{v}SetTime"](self._comp, self._t_c)
        if st:
            self._chk(f"fmi{v}SetTime", st, t)

    def _rhs(self, t, x, out):
        """Derivatives at (t, x) into ``out`` (numpy rows)."""
        v = self.fmi_version
        self._x[:] = x
        self._t_c.value = t
        raw = self._raw
        st = raw[f"fmi{v}SetTime"](self._comp, self._t_c)
        if st:
            self._chk(f"fmi{v}SetTime", st, t)
        st = raw[f"fmi{v}SetContinuousStates"](self._comp, self._xp, self._nx)
        if st:
            self._chk(f"fmi{v}SetContinuousStates", st, t)
        fn = "fmi2GetDerivatives" if v == 2 else "fmi3GetContinuousStateDerivatives"
        st = raw[fn](self._comp, self._dxp, self._nx)
        if st:
            self._chk(fn, st, t)
        out[:] = self._dx
        self.n_rhs += 1

    def _indicators(self, t, x):
        """Event indicators at (t, x) (sets time and states in the FMU)."""
        v = self.fmi_version
        self._x[:] = x
        self._set_time(t)
        st = self._raw[f"fmi{v}SetContinuousStates"](self._comp, self._xp, self._nx)
        if st:
            self._chk(f"fmi{v}SetContinuousStates", st, t)
        z = np.empty(self.n_event_indicators)
        zp = z.ctypes.data_as(POINTER(c_double))
        st = self._raw[f"fmi{v}GetEventIndicators"](self._comp, zp, self._nz)
        if st:
            self._chk(f"fmi{v}GetEventIndicators", st, t)
        return z

    # Dormand-Prince 5(4) coefficients
    _C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
    _A = (
        (),
        (1 / 5,),
        (3 / 40, 9 / 40),
        (44 / 45, -56 / 15, 32 / 9),
        (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
        (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
        (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
    )
    _E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])

    def _rk_step(self, t, x, h, K):
        """One DP5 step from (t, x) with K[0] = f(t, x); returns (x_new, err_vector)
        and leaves K[6] = f(t + h, x_new) (FSAL; the FMU holds t + h, x_new)."""
        A, C = self._A, self._C
        for i in range(1, 7):
            xi = x + h * (np.asarray(A[i]) @ K[:i])
            self._rhs(t + C[i] * h, xi, K[i])
        x_new = xi  # row 6 of A is the 5th-order solution
        err = h * (self._E @ K)
        return x_new, err

    def _err_norm(self, x, x_new, err):
        sc = self.atol * self._nom + self.rtol * np.maximum(np.abs(x), np.abs(x_new))
        return math.sqrt(float(np.mean((err / sc) ** 2))) if len(err) else 0.0

    def _me_advance(self, t: float, dt: float):
        """Integrate from t to t + dt [s] with inputs held; handle events on the way."""
        t_end = t + dt
        n = self.n_states
        self.time = t
        if n == 0:
            while self._next_event <= t_end + 1e-12 * max(1.0, abs(t_end)):
                tt = self._next_event
                self._set_time(tt)
                self._handle_event(tt, "time")
                if self._next_event <= tt:
                    raise self._error("time event", 3, tt, extra="the next time event does not advance")
            self._set_time(t_end)
            self._step_completed(t_end)
            self.time = t_end
            return
        x = self._x[:n].copy()
        K = self._K[:, :n]
        self._rhs(t, x, K[0])
        max_step = self.max_step or dt
        h = self._h_int
        if h is None:
            f0 = K[0]
            sc = self.atol * self._nom[:n] + self.rtol * np.abs(x)
            d0 = math.sqrt(float(np.mean((x / sc) ** 2)))
            d1 = math.sqrt(float(np.mean((f0 / sc) ** 2)))
            h = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
            h = min(h, dt, max_step)
        z_old = self._z[: self.n_event_indicators].copy() if self.n_event_indicators else None
        eps_t = 1e-12 * max(1.0, abs(t_end))
        tc = t
        n_steps = 0
        while tc < t_end - eps_t:
            n_steps += 1
            if n_steps > 1_000_000:
                raise self._error("integrator", 3, tc, extra="more than 1e6 steps in one communication step")
            h = min(h, max_step)
            target = min(t_end, self._next_event)
            last = False
            if tc + h >= target - eps_t:
                h = target - tc
                last = True
            x_new, err = self._rk_step(tc, x, h, K)
            en = self._err_norm(x, x_new, err)
            if not np.all(np.isfinite(x_new)):
                en = math.inf
            if en > 1.0:
                h *= max(0.2, 0.9 * en ** -0.2) if math.isfinite(en) else 0.2
                if h < 1e-14 * max(1.0, abs(tc)):
                    raise self._error("integrator", 3, tc, extra=f"step size underflow at t = {tc:.9g} s")
                continue
            t_new = tc + h
            # accepted: the FMU holds (t_new, x_new) from the FSAL stage
            if self.n_event_indicators:
                z_new = self._indicators(t_new, x_new)
                crossed = (z_old > 0) != (z_new > 0)
                if crossed.any():
                    te, xe = self._locate(tc, x, h, K, z_old)
                    self._x[:n] = xe
                    self._set_time(te)
                    st_fn = f"fmi{self.fmi_version}SetContinuousStates"
                    self._chk(st_fn, self._raw[st_fn](self._comp, self._xp, self._nx), te)
                    self._handle_event(te, "state")
                    x = self._x[:n].copy()
                    z_old = self._z[: self.n_event_indicators].copy()
                    tc = te
                    self._rhs(tc, x, K[0])
                    continue
                z_old = z_new
            tc, x = t_new, x_new
            K[0] = K[6]
            self._x[:n] = x
            if self._step_completed(tc):
                x = self._x[:n].copy()
                z_old = self._z[: self.n_event_indicators].copy() if self.n_event_indicators else None
                self._rhs(tc, x, K[0])
            if self._next_event <= tc + eps_t:
                self._handle_event(tc, "time")
                x = self._x[:n].copy()
                z_old = self._z[: self.n_event_indicators].copy() if self.n_event_indicators else None
                self._rhs(tc, x, K[0])
            fac = 0.9 * en ** -0.2 if en > 0 else 5.0
            h_next = h * min(5.0, max(0.2, fac))
            if not last or self._h_int is None:
                self._h_int = h_next
            h = h_next if not last else (self._h_int or h_next)
        # leave the FMU at (t_end, x)
        self._x[:n] = x
        self._set_time(t_end)
        fn = f"fmi{self.fmi_version}SetContinuousStates"
        self._chk(fn, self._raw[fn](self._comp, self._xp, self._nx), t_end)
        self.time = t_end

    def _locate(self, t, x, h, K, z_old):
        """Earliest indicator crossing inside (t, t + h]: regula falsi (Illinois) on the
        step size; returns (t_event, x_event) just after the crossing."""
        n = self.n_states
        K0 = K[0].copy()
        Kl = np.empty_like(K)

        def state(s):
            Kl[0] = K0
            xs, _ = self._rk_step(t, x, s, Kl)
            return xs, self._indicators(t + s, xs)

        lo, hi = 0.0, h
        z_lo = z_old.copy()
        x_hi, z_hi = state(hi)
        crossed = (z_lo > 0) != (z_hi > 0)
        side = 0
        for _ in range(200):
            if hi - lo <= self.event_tol:
                break
            # secant estimate per crossing indicator; take the earliest
            cand = []
            for j in np.nonzero(crossed)[0]:
                d = z_hi[j] - z_lo[j]
                frac = -z_lo[j] / d if d != 0 else 0.5
                cand.append(min(max(frac, 0.0), 1.0))
            frac = min(cand) if cand else 0.5
            s = lo + (hi - lo) * frac
            s = min(max(s, lo + 0.01 * (hi - lo)), hi - 0.01 * (hi - lo))
            x_s, z_s = state(s)
            c_s = (z_lo > 0) != (z_s > 0)
            if c_s.any():
                hi, x_hi, z_hi, crossed = s, x_s, z_s, c_s
                if side == -1:
                    z_lo = z_lo * 0.5  # Illinois
                side = -1
            else:
                lo, z_lo = s, z_s
                if side == 1:
                    z_hi = z_hi * 0.5
                side = 1
        return t + hi, x_hi[:n]

    def _step_completed(self, t) -> bool:
        """fmiXCompletedIntegratorStep; handles a step event. True if one happened."""
        v = self.fmi_version
        if v == 2:
            enter, term = self._ci1, self._ci2
            st = self._raw["fmi2CompletedIntegratorStep"](self._comp, 1, self._ci_p[0], self._ci_p[1])
        else:
            enter, term = self._cb1, self._cb2
            st = self._raw["fmi3CompletedIntegratorStep"](self._comp, self._true, self._cb_p[0], self._cb_p[1])
        if st:
            self._chk(f"fmi{v}CompletedIntegratorStep", st, t)
        if term.value:
            raise FmuTerminate(self.name, t)
        if enter.value:
            self._handle_event(t, "step")
            return True
        return False

    def _handle_event(self, t, kind):
        v = self.fmi_version
        self.time = t
        self._chk(f"fmi{v}EnterEventMode", self._raw[f"fmi{v}EnterEventMode"](self._comp), t)
        self._event_iteration()
        self._me_enter_ct()
        self._read_states()
        self.event_times.append(float(t))
        if kind == "state":
            self.n_state_events += 1
        elif kind == "time":
            self.n_time_events += 1
        else:
            self.n_step_events += 1
        log.debug("%s: %s event at t = %.12g s", self.name, kind, t)


# extraction folders of running blocks, removed at interpreter exit if a block was never
# finished (e.g. a script that did not close its System)
_LIVE_DIRS: set[str] = set()


@atexit.register
def _remove_live_dirs():
    for d in list(_LIVE_DIRS):
        shutil.rmtree(d, ignore_errors=True)
    _LIVE_DIRS.clear()


class _Fast:
    __slots__ = ("V", "in_off", "out_off")

    def __init__(self, V, in_off, out_off):
        self.V, self.in_off, self.out_off = V, in_off, out_off
