"""FmuBlock: an FMI 2.0 / 3.0 FMU (Co-Simulation or Model Exchange) as a master block.

* Loading, instantiation, start values, initialization, terminate/free use fmpy's
  wrappers (``FMU2Slave``/``FMU2Model``/``FMU3Slave``/``FMU3Model``); any failing call
  raises :class:`cosim.errors.FmuError` naming the block, the FMI function, the status,
  the simulation time, the variables being set (for a set call) and the FMU's last log
  message.
* Ports: inputs and outputs of every numeric FMI type (see
  :mod:`cosim.fmu.variables`: kinds "real", "integer", "boolean"; FMI 3 arrays with
  their shapes). ``port_kinds``/``port_sizes`` tell the master; the master's signal
  vector holds doubles, converted on the way in and out.
* The hot path (set inputs, step, get outputs) is the fast-block interface
  (:mod:`cosim.fastblock`): bound ctypes functions on preallocated value-reference
  arrays, directly on the master's signal vector when all ports are Float64/Real.
* Co-Simulation stepping: :mod:`cosim.fmu.cosimulation`; Model Exchange: the
  integrator of :mod:`cosim.fmu.model_exchange` (``n_state_events``/``event_times``
  report its events). A termination requested by the FMU (CS or ME) stops the run at
  the end of the communication step in which it happened, with that step's outputs.
* The tolerance passed to the FMU at initialization is ``tolerance`` or, when not
  given, the model description's ``<DefaultExperiment tolerance>``.
* FMU log messages go to the Python logger ``cosim.fmu`` (:mod:`cosim.fmu.fmilog`),
  prefixed with the block name; ``last_message`` keeps the last one (errors preferred).
* ``finish()`` always terminates (unless the FMU failed with Error/Fatal) and frees
  the instance, unloads the library and hands the extracted directory to a background
  removal (:mod:`cosim.fmu.extracted`: removing it takes 1-20 ms of disk writes).
* Bad files (:mod:`cosim.fmu.archive`): checked before anything is extracted; errors are
  ``ValueError``/``KeyError`` naming the block, the FMU file and the entry or variable.
* ``isolate=True`` (:mod:`cosim.fmu.isolation`) runs the FMU in a worker process.

Timing semantics (see :mod:`cosim.master`): in the default *sampled* mode the block's
outputs at tick t are those after its previous step, so a controller reading them and
driving the FMU's inputs is no algebraic loop. The initial dependencies of
``<ModelStructure>`` (``<InitialUnknowns>``, ``init_feedthrough``) order the start-up,
the run-time ones (``<Outputs>``, ``dependencies``), with ``direct_feedthrough=True``,
every tick. For a loop of FMUs at the start time the master calls
``enter_initialization`` on each, exchanges values with ``initialization_outputs``
until they settle, then ``start`` (which exits initialization mode).
"""
from __future__ import annotations

import logging
import math
import os
from collections import deque
from ctypes import addressof, c_size_t, c_uint, c_uint32, c_void_p
from typing import Any, Mapping, Sequence

from .. import ports
from ..blocks import Block
from ..config import suggest
from ..errors import FmuError, FmuTerminate
from ..fastblock import FastOps
from . import archive, extracted, fmilog
from .binding import FmiBinding, TypedValues, describe_values
from .cosimulation import CoSimulationStepper
from .isolation import WorkerProxy
from .model_exchange import SOLVERS, ModelExchangeIntegrator
from .variables import (FmuVariable, derivative_sparsity, directional_derivative_refs, parse_start,
                        port_kind, resolve_shapes, start_values_flat, status_name)

__all__ = ["FmuBlock"]

log = logging.getLogger("cosim.fmu")



class FmuBlock(Block):
    """An FMU as a block of the master.

    Parameters
    ----------
    name : block name ("plant").
    path : path of the ``.fmu`` file (FMI 2.0 or 3.0).
    inputs, outputs : FMU variable names used as block ports (default: all variables
        of a numeric or Boolean type with causality input / output, arrays included).
        Outputs may name any such variable.
    start : start values and parameters by name, set before initialization.
    period : communication step of the block [s] (None: the master's base step).
    interface : "cs" (Co-Simulation) or "me" (Model Exchange); default "cs" when the
        FMU offers it, else "me".
    direct_feedthrough : use the ModelStructure dependencies at every tick (see module).
    debug_logging : instantiate with loggingOn (the FMU's debug messages).
    rtol, atol, max_step, event_tol : Model Exchange integrator settings (atol is
        multiplied by each state's nominal value; max_step [s]; event_tol [s]).
    solver : Model Exchange method: "auto" (default: Dormand-Prince 5(4), changing to
        the L-stable Rosenbrock method RODAS3 when the FMU turns out stiff; logged at
        INFO, time in ``stiff_at``), "dopri5" (explicit only; a stiff FMU is refused
        with a clear error when it would take more than 1e6 steps per communication
        step) or "rosenbrock" (from the start). See
        :class:`~cosim.fmu.model_exchange.ModelExchangeIntegrator`.
    tolerance : tolerance passed to the FMU at initialization (None: the
        DefaultExperiment tolerance of the model description, if it has one).
    validate : also run fmpy's semantic checks of the model description.
    isolate : run the FMU in a separate worker process (see :mod:`cosim.fmu.isolation`).
    timeout : with ``isolate``, the longest wall time [s] one FMU call may take.
    limits : :class:`cosim.fmu.archive.ArchiveLimits` for the FMU archive (default sizes).
    """

    def __init__(self, name: str, path: str | os.PathLike, *, inputs: Sequence[str] | None = None,
                 outputs: Sequence[str] | None = None, start: Mapping[str, Any] | None = None,
                 period: float | None = None, interface: str | None = None,
                 direct_feedthrough: bool = False, debug_logging: bool = False,
                 rtol: float = 1e-6, atol: float = 1e-9, max_step: float | None = None,
                 event_tol: float = 1e-10, solver: str = "auto", tolerance: float | None = None,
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
                                 solver=solver, tolerance=tolerance, validate=False, limits=limits)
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
        if md.coSimulation is None and md.modelExchange is None:
            if getattr(md, "scheduledExecution", None) is not None:
                raise ValueError(f"FmuBlock {name!r}: {self.path} is a Scheduled Execution FMU only "
                                 f"(FMI 3 clocked partitions); FmuBlock runs Co-Simulation and "
                                 f"Model Exchange FMUs")
            raise ValueError(f"FmuBlock {name!r}: {self.path} declares neither Co-Simulation nor "
                             f"Model Exchange")
        if interface is None:
            interface = "cs" if md.coSimulation is not None else "me"
        interface = interface.lower()
        if interface not in ("cs", "me"):
            raise ValueError(f"FmuBlock {name!r}: interface must be 'cs' or 'me', got {interface!r}")
        impl = md.coSimulation if interface == "cs" else md.modelExchange
        if impl is None:
            have = [k for k, x in (("cs", md.coSimulation), ("me", md.modelExchange)) if x is not None]
            raise ValueError(f"FmuBlock {name!r}: {self.path} has no "
                             f"{'Co-Simulation' if interface == 'cs' else 'Model Exchange'} interface "
                             f"(it has: {', '.join(have)})")
        self.interface = interface
        self.model_identifier = impl.modelIdentifier
        self.rtol, self.atol, self.max_step, self.event_tol = rtol, atol, max_step, event_tol
        if solver not in SOLVERS:
            raise ValueError(f"FmuBlock {name!r}: solver must be one of "
                             f"{', '.join(map(repr, SOLVERS))}, got {solver!r}")
        self.solver = solver
        de = md.defaultExperiment
        de_tol = getattr(de, "tolerance", None) if de is not None else None
        self.tolerance = tolerance if tolerance is not None else (float(de_tol) if de_tol else None)
        self.debug_logging = debug_logging

        self.variables: dict[str, FmuVariable] = {}
        for v in md.modelVariables:
            self.variables[v.name] = FmuVariable(v)
        self.start_values: dict[str, Any] = dict(start or {})
        for n in self.start_values:
            if n not in self.variables:
                close = suggest(n, self.variables, n=3)
                hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
                raise KeyError(f"FmuBlock {name!r}: start value for unknown variable {n!r}{hint} "
                               f"(FMU {self.path})")
        resolve_shapes(self.variables, self.start_values)
        for u in md.unitDefinitions or []:
            b = u.baseUnit
            if b is not None:
                ports.register_unit(u.name, (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad),
                                    b.factor, b.offset)

        self.inputs = self._pick(inputs, ("input",), "input")
        for n in self.inputs:
            var = self.variables[n]
            if var.causality != "input" and not (var.causality == "parameter"
                                                 and var.variability == "tunable"):
                raise ValueError(f"FmuBlock {name!r}: {n!r} has causality {var.causality}; an "
                                 f"input port must be an input or a tunable parameter")
        self.outputs = self._pick(outputs, ("output",), "output")
        ports_all = self.inputs + self.outputs
        self.units = {n: self.variables[n].unit for n in ports_all if self.variables[n].unit}
        #: port -> "real" / "integer" / "boolean"
        self.port_kinds = {n: self.variables[n].kind for n in ports_all}
        #: port -> shape (() for scalars); port_sizes: number of signal slots
        self.port_shapes = {n: self.variables[n].shape for n in ports_all}
        self.port_sizes = {n: self.variables[n].size for n in ports_all}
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
        init_deps = self._initial_dependencies(all_inputs, deps)
        init_direct = {i for d in init_deps.values() for i in d}
        #: inputs that some selected output depends on during initialization (the master
        #: starts the blocks feeding them first, or iterates a loop in initialization mode)
        self.init_feedthrough = tuple(i for i in self.inputs if i in init_direct)
        self.direct_feedthrough = bool(direct_feedthrough)
        self.feedthrough = self.direct_inputs if self.direct_feedthrough else False

        self.input_start = []
        for n in self.inputs:
            var = self.variables[n]
            v = self.start_values.get(n, parse_start(var.start, var.type))
            self.input_start += start_values_flat(var, v)

        n_states = md.numberOfContinuousStates if self.fmi_version == 3 else len(md.derivatives)
        self.n_states = int(n_states or 0)
        self.n_event_indicators = int(md.numberOfEventIndicators or 0)

        # runtime
        self.time = math.nan
        self.last_message: str | None = None
        self.last_error_message: str | None = None
        self.messages: deque = deque(maxlen=200)
        self._counters = dict(n_state_events=0, n_time_events=0, n_step_events=0, n_rhs=0,
                              n_steps=0, n_rejected=0, stiff_at=None, jacobian=None)
        self._n_jac = 0
        self._event_times: list[float] = []
        self._fmu = None
        self._bind = None
        self._me: ModelExchangeIntegrator | None = None
        self._cs: CoSimulationStepper | None = None
        self._unzipdir: str | None = None
        self._initialized = False
        self._running = False
        self._terminated = False
        self._failed = False
        self._V = None  # the master's signal vector and offsets, once fast_ops is called
        self._in_off = self._out_off = 0
        self._env_id = 0
        self._proxy = None  # isolation.WorkerProxy with isolate=True
        self._external_unzipdir: str | None = None  # set in a worker: extracted by the parent
        self._track = None  # set in a worker: wraps FMI calls to mark the one in progress
        self._dt = None
        #: time [s] at which the FMU asked to end the simulation (inf: not yet)
        self._t_term = [math.inf]

    # ---- descriptions -------------------------------------------------------------------
    def _initial_dependencies(self, all_inputs, output_deps) -> dict[str, tuple[str, ...]]:
        """Output port -> input ports its initial value depends on, from
        ``<ModelStructure><InitialUnknowns>`` (FMI 2) / ``<InitialUnknown>`` (FMI 3): a listed
        output without ``dependencies`` depends on every input; an output not listed has
        ``initial="exact"`` (its start value, no input dependency); an output neither listed
        nor exact (a model description that omits it) falls back to its run-time
        dependencies ``output_deps``."""
        listed = {}
        for unk in self.model_description.initialUnknowns or []:
            if unk.dependencies is None:
                listed[unk.variable.name] = tuple(all_inputs)
            else:
                listed[unk.variable.name] = tuple(x.name for x in unk.dependencies
                                                  if x.causality == "input")
        ports = set(self.inputs)
        out = {}
        for n in self.outputs:
            if n in listed:
                d = listed[n]
            elif self.variables[n].initial == "exact":
                d = ()
            else:
                d = output_deps[n]
            out[n] = tuple(i for i in d if i in ports)
        return out

    def _pick(self, names, causalities, what):
        md = self.model_description
        if names is None:
            return tuple(v.name for v in md.modelVariables
                         if v.causality in causalities and port_kind(v.type) is not None
                         and self.variables[v.name].size > 0)
        out = []
        for n in names:
            var = self.variables.get(n)
            if var is None:
                close = suggest(n, self.variables, n=3)
                hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
                raise KeyError(f"FmuBlock {self.name!r}: the FMU {self.path} has no variable {n!r}"
                               f"{hint}; {what}s: {', '.join(self._names_of(causalities))}")
            if var.kind is None:
                raise TypeError(f"FmuBlock {self.name!r}: {what} {n!r} is {var.type}; ports must be "
                                f"of a numeric or Boolean type (set {var.type} variables with "
                                f"start= or events)")
            if var.size == 0:
                raise ValueError(f"FmuBlock {self.name!r}: {what} {n!r} is an empty array "
                                 f"(shape {var.shape})")
            out.append(n)
        if len(set(out)) != len(out):
            raise ValueError(f"FmuBlock {self.name!r}: a {what} is listed twice")
        return tuple(out)

    def _names_of(self, causalities):
        return [v.name for v in self.variables.values() if v.causality in causalities]

    def __repr__(self):
        return (f"FmuBlock({self.name!r}, {os.path.basename(self.path)!r}, FMI {self.fmi_version}, "
                f"{self.interface.upper()})")

    @property
    def initial_outputs(self) -> list[float]:
        """Flat start values of the output ports (0 where none is given)."""
        out = []
        for n in self.outputs:
            var = self.variables[n]
            try:
                out += start_values_flat(var, parse_start(var.start, var.type))
            except (ValueError, TypeError):
                out += [0.0] * var.size
        return out

    # event counters: of the ME integrator while it runs (or the worker's, isolated)
    def _counter(name):  # noqa: N805 - property factory
        def get(self):
            me = self._me
            return getattr(me, name) if me is not None else self._counters[name]

        def set_(self, value):
            if self._me is not None:
                setattr(self._me, name, value)
            self._counters[name] = value
        return property(get, set_)

    n_state_events = _counter("n_state_events")
    n_time_events = _counter("n_time_events")
    n_step_events = _counter("n_step_events")
    n_rhs = _counter("n_rhs")
    #: ME integrator statistics: accepted / rejected steps, the time the FMU turned stiff
    n_steps = _counter("n_steps")
    n_rejected = _counter("n_rejected")
    stiff_at = _counter("stiff_at")
    #: "directional derivatives" / "finite differences": the Rosenbrock Jacobian's source
    jacobian = _counter("jacobian")
    del _counter

    @property
    def n_jac(self) -> int:
        """Jacobian evaluations of the ME integrator's Rosenbrock method."""
        return self._me.n_jac if self._me is not None else self._n_jac

    @property
    def event_times(self) -> list[float]:
        return self._me.event_times if self._me is not None else self._event_times

    @event_times.setter
    def event_times(self, value):
        if self._me is not None:
            self._me.event_times = list(value)
        self._event_times = list(value)

    @property
    def binding(self) -> FmiBinding | None:
        """The raw FMI binding of the running instance (None before ``start`` and after
        ``finish``, and for an isolated FMU), for code that drives the instance itself
        (e.g. :mod:`cosim.pack.wiring`, which integrates many cell FMUs as one system)."""
        return self._bind

    @property
    def variable_step(self) -> bool:
        """True if the block can take a communication step of another size than its
        period (Model Exchange always; Co-Simulation when the FMU declares
        canHandleVariableCommunicationStepSize)."""
        if self.interface == "me":
            return True
        return bool(getattr(self.model_description.coSimulation,
                            "canHandleVariableCommunicationStepSize", False))

    @property
    def terminated_at(self) -> float | None:
        """Time [s] at which the FMU asked to end the simulation, None if it did not."""
        return None if math.isinf(self._t_term[0]) else self._t_term[0] + 1e-9 * (self._dt or 1.0)

    # ---- logging ------------------------------------------------------------------------
    def _on_log(self, status, category, message):
        msg = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message or "")
        cat = category.decode("utf-8", "replace") if isinstance(category, bytes) else str(category or "")
        status = int(status)
        self.last_message = msg
        if status >= 1:
            self.last_error_message = msg
        self.messages.append((status, cat, msg))
        log.log(fmilog.LEVEL.get(status, logging.ERROR), "%s: [%s] %s", self.name, cat, msg)

    @property
    def fmu_message(self) -> str | None:
        """The FMU's last log message (the last warning/error one if any)."""
        return self.last_error_message or self.last_message

    def _now(self) -> float:
        return self._V[0] if self._V is not None else self.time

    def _error(self, function: str, status: int, time: float | None = None, extra: str = ""):
        t = self.time if time is None else time
        # after Error the instance may only be freed (FMI 2.0 4.2.4 / FMI 3.0 state machine)
        self._failed = self._failed or status >= 3
        msg = self.fmu_message
        text = (f"block {self.name!r}: {function} returned {status_name(self.fmi_version, status)} "
                f"at t = {t:.9g} s" + (f" ({extra})" if extra else "")
                + (f"; FMU message: {msg}" if msg else "; the FMU logged no message"))
        return FmuError(text, block=self.name, function=function,
                        status=status_name(self.fmi_version, status), time=t, fmu_message=msg)

    def _call(self, function: str, fn, *args, extra: str = ""):
        """Call an fmpy wrapper, converting its exception into an FmuError."""
        from fmpy.fmi1 import FMICallException
        try:
            return fn(*args)
        except FMICallException as e:
            raise self._error(function, e.status, extra=extra) from None

    def _term_hit(self, t_stop: float) -> None:
        """The FMU asked to end the simulation in the step ending at ``t_stop`` [s].
        Right after logging an Error or Fatal message it is a failure, not a stop (e.g.
        pythonfmu answers an exception in do_step with Discard + fmi2Terminated)."""
        if self.messages and self.messages[-1][0] >= 3:
            v = self.fmi_version
            fn = ("fmi2DoStep" if v == 2 else "fmi3DoStep") if self.interface == "cs" else \
                f"fmi{v}{'NewDiscreteStates' if v == 2 else 'UpdateDiscreteStates'}"
            t = t_stop - (self._dt or 0.0) if self.interface == "cs" else self._now()
            raise self._error(fn, 2, t, extra="the FMU asked to terminate right after logging "
                                              "an error")
        if self._track is not None:  # in an isolation worker: report it to the parent
            raise FmuTerminate(self.name, t_stop)
        # a hair early, so that the master's tick t0 + k*h at t_stop compares true
        self._t_term[0] = min(self._t_term[0], t_stop - 1e-9 * (self._dt or 1.0))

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
        # removed by finish() in the background, or at exit if never finished (extracted)
        self._unzipdir = extracted.create(prefix=f"cosim_{self.name}_")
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

    def enter_initialization(self, t0: float) -> None:
        """Load, instantiate, set start values and enter initialization mode at t0 [s]
        (the first half of :meth:`start`). Until :meth:`start` ends it, the master may
        exchange values with :meth:`initialization_outputs` (a loop between FMUs at t0)."""
        if self._fmu is not None or self._proxy is not None:
            raise RuntimeError(f"FmuBlock {self.name!r} was already started")
        self.time = float(t0)
        if self.isolate:
            self._enter_isolated(t0)
            return
        self._load()
        f = self._fmu
        if self.fmi_version == 2:
            self._env_id = fmilog.register(self)
            self._callbacks = fmilog.fmi2_callbacks(self._env_id)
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

    def initialization_outputs(self, u: Sequence[float]) -> Sequence[float]:
        """In initialization mode (after :meth:`enter_initialization`): set the inputs
        ``u`` and return the outputs the FMU computes from them."""
        if self._proxy is not None:
            return tuple(self._proxy.call("initialization_outputs", [float(x) for x in u],
                                          time=self.time))
        if not self._initialized or self._running:
            raise RuntimeError(f"FmuBlock {self.name!r} is not in initialization mode")
        if self.inputs:
            self._in_vals.set([float(x) for x in u], self.time)
        return tuple(self._out_vals.get(time=self.time)) if self.outputs else ()

    def start(self, t0: float, u: Sequence[float]) -> Sequence[float]:
        """Load, instantiate, set start values and inputs ``u``, initialize at t0 [s]
        (after :meth:`enter_initialization`, if it was called: set ``u`` and exit
        initialization mode); return the outputs at t0."""
        in_init = self._initialized and not self._running
        if not in_init:
            self.enter_initialization(t0)
        if self._proxy is not None:
            y = self._proxy.call("start", float(t0), [float(x) for x in u], dict(self.start_values),
                                 self._dt, time=float(t0))
            self._running = True
            return tuple(y)
        f = self._fmu
        if self.inputs:
            u = [float(x) for x in u]
            self._in_vals.set(u, self.time)
            if self.interface == "me":
                self._disc_last = [u[i] for i in self._disc_pos]
        fn = "fmi2ExitInitializationMode" if self.fmi_version == 2 else "fmi3ExitInitializationMode"
        self._call(fn, f.exitInitializationMode)
        self._running = True  # terminate is allowed from here on
        if self.interface == "me":
            self._me = ModelExchangeIntegrator(
                self._bind, self.n_states, self.n_event_indicators, rtol=self.rtol,
                atol=self.atol, max_step=self.max_step, event_tol=self.event_tol, name=self.name,
                solver=self.solver,
                sparsity=derivative_sparsity(self.model_description, self.n_states),
                directional=directional_derivative_refs(self.model_description, self.n_states))
            if self._track is not None:
                self._track(self._bind.raw)  # the worker marks each ME call
            self._me.initialize(self.time)
        return tuple(self._out_vals.get(time=self.time)) if self.outputs else ()

    def _enter_isolated(self, t0):

        unzipdir = self._extract()
        self._proxy = WorkerProxy(self, unzipdir, self.timeout)
        spec = dict(self._init_kwargs, name=self.name, path=self.path, unzipdir=unzipdir,
                    log_level=log.getEffectiveLevel())
        self._proxy.init(spec)
        self._proxy.call("enter_initialization", float(t0), dict(self.start_values),
                         time=float(t0))
        self._initialized = True

    def _instantiate_error(self, e):
        fn = ("fmi2Instantiate" if self.fmi_version == 2 else
              "fmi3InstantiateCoSimulation" if self.interface == "cs" else "fmi3InstantiateModelExchange")
        return self._error(fn, 3, extra=str(e))

    def _bind_functions(self):
        """The raw binding, typed value transfers of the ports, the stepper."""
        self._bind = b = FmiBinding(self._fmu, self.fmi_version, self.name, self._error, self._now)
        self._comp = b.comp
        invars = [self.variables[n] for n in self.inputs]
        self._in_vals = TypedValues(b, invars)
        self._out_vals = TypedValues(b, [self.variables[n] for n in self.outputs])
        # Model Exchange: discrete inputs only in event mode; continuous ones any time
        if self.interface == "me":
            self._in_cont = TypedValues(b, [v for v in invars if not v.discrete])
            self._in_disc = TypedValues(b, [v for v in invars if v.discrete])
            self._disc_pos = []
            pos = 0
            for v in invars:
                if v.discrete:
                    self._disc_pos += range(pos, pos + v.size)
                pos += v.size
            self._cont_pos = [i for i in range(self._in_vals.size) if i not in set(self._disc_pos)]
            self._disc_last = None
        else:
            self._cs = CoSimulationStepper(b, self._term_hit)
        if self._track is not None and self.interface == "cs":
            self._track(b.raw)

    def step(self, t: float, dt: float, u: Sequence[float]) -> Sequence[float]:
        """Set inputs ``u`` (held over the step), advance from t to t + dt [s], return the
        outputs at t + dt (slow path; the master uses the fast path)."""
        if self._proxy is not None:
            y = self._proxy.call("step", float(t), float(dt), [float(x) for x in u], time=float(t))
            self.time = t + dt
            return y
        self.time = t
        if self.inputs:
            self._set_inputs(t, [float(x) for x in u])
        self._advance(t, dt)
        return tuple(self._out_vals.get(time=self.time)) if self.outputs else ()

    def _set_inputs(self, t, u):
        if self.interface == "cs":
            self._in_vals.set(u, t)
            return
        if self._in_cont.size:
            self._in_cont.set([u[i] for i in self._cont_pos], t)
        if self._in_disc.size:
            d = [u[i] for i in self._disc_pos]
            if d != self._disc_last:
                self._me.update_discrete(t, lambda: self._in_disc.set(d, t))
                self._disc_last = d
                if self._me.terminated is not None:
                    self._term_hit(t + (self._dt or 0.0))

    def _advance(self, t: float, dt: float):
        """Advance the FMU from t to t + dt [s] with the inputs already set."""
        if self.interface == "me":
            me = self._me
            was = me.terminated
            me.advance(t, dt)
            self.time = me.time
            if me.terminated is not None and was is None:
                self._term_hit(t + dt)
            return
        self.time = t
        self._cs.do_step(t, dt)
        self.time = t + dt

    def outputs_now(self) -> tuple[float, ...]:
        """Current values of the output ports (after setting inputs: with feedthrough)."""
        if self._proxy is not None:
            return self._proxy.call("outputs_now")
        return tuple(self._out_vals.get(time=self.time)) if self.outputs else ()

    def finish(self) -> None:
        """Terminate and free the FMU, unload its library, remove the extracted files.
        Safe to call more than once and after errors."""
        f, self._fmu = self._fmu, None
        proxy, self._proxy = self._proxy, None
        try:
            if proxy is not None:
                proxy.finish(self._now())
                self._terminated = True
            if f is not None and getattr(f, "component", None):
                if self._running and not self._terminated and not self._failed:
                    try:
                        f.terminate()  # fmpy raises on an error status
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
            me = self._me
            if me is not None:  # keep the event statistics after the run
                for k in self._counters:
                    self._counters[k] = getattr(me, k)
                self._n_jac = me.n_jac
                self._event_times = list(me.event_times)
                self._me = None
            self._V = None
            self._bind = None
            if self._unzipdir is not None:
                # off the critical path: a folder costs 1-20 ms to remove (extracted)
                extracted.remove_later(self._unzipdir)
                self._unzipdir = None
            if self._env_id:
                fmilog.unregister(self._env_id)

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

    def _input_slot(self, name):
        pos = 0
        for n in self.inputs:
            if n == name:
                return pos
            pos += self.port_sizes[n]
        return None

    def set(self, name: str, value) -> None:
        """Set FMU variable ``name`` (any type; a sequence for an array) now, e.g. a
        tunable parameter or an input. In Model Exchange a discrete variable is set in
        event mode."""
        v = self._var(name)
        slot = self._input_slot(name)
        if self._proxy is not None:
            self._proxy.call("set", name, value, time=self._now())
            if slot is not None and self._V is not None:
                for j, x in enumerate(start_values_flat(v, value)):
                    self._V[self._in_off + slot + j] = x
            return
        f = self._fmu
        if f is None:
            self.start_values[name] = value
            if slot is not None:
                self.input_start[slot:slot + v.size] = start_values_flat(v, value)
            return
        t = self._now()
        if self.interface == "me" and self._me is not None and v.discrete:
            self._me.update_discrete(t, lambda: self._set_now(v, value, t))
            if self._me.terminated is not None:
                self._term_hit(t)
        else:
            self._set_now(v, value, t)
        if slot is not None and self._V is not None:
            for j, x in enumerate(start_values_flat(v, value)):
                self._V[self._in_off + slot + j] = x

    def _set_now(self, v: FmuVariable, value, t):
        if v.kind is not None:
            TypedValues(self._bind, [v]).set(start_values_flat(v, value), t)
        elif v.type == "String":
            self._call(f"fmi{self.fmi_version}SetString", self._fmu.setString, [v.vr], [str(value)],
                       extra=f"while setting {v.name} = {str(value)!r}")
        else:
            raise TypeError(f"FmuBlock {self.name!r}: cannot set {v.name!r} of type {v.type}")

    def get(self, name: str):
        """Current value of FMU variable ``name`` (a list for an array)."""
        v = self._var(name)
        if self._proxy is not None:
            return self._proxy.call("get", name, time=self._now())
        f = self._fmu
        if f is None:
            raise RuntimeError(f"FmuBlock {self.name!r} is not running")
        if v.kind is not None and self._bind is not None:
            vals = TypedValues(self._bind, [v]).get(time=self._now())
            if v.kind == "integer":
                vals = [int(x) for x in vals]
            elif v.kind == "boolean":
                vals = [bool(x) for x in vals]
            return vals if v.shape else vals[0]
        typ = v.type
        if typ == "Enumeration":
            typ = "Integer" if self.fmi_version == 2 else "Int64"
        meth = getattr(f, f"get{typ}")
        val = self._call(f"fmi{self.fmi_version}Get{typ}", meth, [v.vr])[0]
        return val.decode() if isinstance(val, bytes) else val

    # ---- fast path (cosim.fastblock) ------------------------------------------------------------
    def set_period(self, dt: float) -> None:
        """Communication step size [s] used by the fast path (set by the master)."""
        self._dt = float(dt)
        if self._proxy is not None:
            self._proxy.call("set_period", float(dt))
            return
        if self._cs is not None:
            self._cs.h.value = float(dt)

    def fast_ops(self, V, in_off: int, out_off: int, time_cell, prefix: str) -> FastOps:
        """Lines for the master's generated loop (see :mod:`cosim.fastblock`)."""
        p = prefix
        self._V, self._in_off, self._out_off = V, in_off, out_off
        if self._proxy is not None:
            return self._fast_ops_isolated(V, in_off, out_off, p)
        ops = FastOps()
        ns = ops.namespace
        v = self.fmi_version
        real = "Real" if v == 2 else "Float64"
        b = self._bind
        ns[p + "c"] = b.comp
        ns[p + "chk"] = self._fast_fail
        base = addressof(V)
        n_in, n_out = self._in_vals.size, self._out_vals.size
        all_real_in = all(self.variables[n].type == real for n in self.inputs)
        all_real_out = all(self.variables[n].type == real for n in self.outputs)
        if self.inputs:
            if self.interface == "cs" and all_real_in or (self.interface == "me" and all_real_in
                                                          and not self._in_disc.size):
                ns[p + "sr"] = b.raw[f"fmi{v}Set{real}"]
                ns[p + "vri"] = self._vr_array([self.variables[n] for n in self.inputs])
                ns[p + "ni"] = c_size_t(len(self.inputs))
                ns[p + "nvi"] = c_size_t(n_in)
                ns[p + "pi"] = c_void_p(base + 8 * in_off)
                extra = f", {p}nvi" if v == 3 else ""
                ops.set_lines = [f"st = {p}sr({p}c, {p}vri, {p}ni, {p}pi{extra})",
                                 f"if st: {p}chk(st, 0)"]
            else:  # typed ports, or ME with discrete inputs: converted in Python
                ns[p + "si"] = self._fast_set_typed
                ops.set_lines = [f"{p}si()"]
        if self.outputs:
            if all_real_out:
                ns[p + "gr"] = b.raw[f"fmi{v}Get{real}"]
                ns[p + "vro"] = self._vr_array([self.variables[n] for n in self.outputs])
                ns[p + "no"] = c_size_t(len(self.outputs))
                ns[p + "nvo"] = c_size_t(n_out)
                ns[p + "po"] = c_void_p(base + 8 * out_off)
                extra = f", {p}nvo" if v == 3 else ""
                ops.get_lines = [f"st = {p}gr({p}c, {p}vro, {p}no, {p}po{extra})",
                                 f"if st: {p}chk(st, 1)"]
            else:
                ns[p + "go"] = self._fast_get_typed
                ops.get_lines = [f"{p}go()"]
        if self.interface == "cs":
            ops.advance_lines = self._cs.fast_lines(ns, p, time_cell, p + "chk")
        else:
            ns[p + "adv"] = self._me_advance_fast
            ops.advance_lines = [f"{p}adv(t)"]
        ns[p + "tt"] = self._t_term
        ops.terminated = f"{p}tt[0] <= t"
        return ops

    def _vr_array(self, variables):
        VR = c_uint if self.fmi_version == 2 else c_uint32
        return (VR * max(1, len(variables)))(*[x.vr for x in variables])

    def _fast_set_typed(self):
        V, off = self._V, self._in_off
        self._set_inputs(V[0], V[off:off + self._in_vals.size])

    def _fast_get_typed(self):
        V, off = self._V, self._out_off
        V[off:off + self._out_vals.size] = self._out_vals.get(time=V[0])

    def _fast_fail(self, st, which):
        t = self._now()
        self.time = t
        v = self.fmi_version
        real = "Real" if v == 2 else "Float64"
        if which == 2:
            self._cs.failed(st, t, self._dt)
            return
        if which == 0:
            vals = list(self._V[self._in_off:self._in_off + self._in_vals.size])
            raise self._error(f"fmi{v}Set{real}", st, t, extra="while setting "
                              + describe_values(self._in_vals.variables, vals))
        raise self._error(f"fmi{v}Get{real}", st, t, extra="while getting " + ", ".join(self.outputs))

    def _me_advance_fast(self, t):
        self._advance(t, self._dt)

    def _fast_ops_isolated(self, V, in_off, out_off, p) -> FastOps:
        """The isolated block in the master's loop: one round trip to the worker per
        phase (set+advance+get for a state block; set+get and advance with direct
        feedthrough). A termination in the worker arrives as FmuTerminate: its outputs
        are fetched and the stop recorded like in-process."""
        proxy = self._proxy
        ns, step, setget, adv = proxy.fast_lines(V, in_off, out_off, p)
        wait = ns[p + "wait"]  # called when an ack is late or the worker reported an error
        shm = proxy.shm

        def wait_or_stop(r):
            try:
                wait(r)
            except FmuTerminate as e:
                y = proxy.call("outputs_now", time=self._now())
                for j, x in enumerate(y):  # copied into V by the lines after this call
                    shm.D[shm.d_out + j] = x
                self._t_term[0] = min(self._t_term[0], e.time - 1e-9 * (self._dt or 1.0))

        ns[p + "wait"] = wait_or_stop
        ns[p + "tt"] = self._t_term
        ops = FastOps(namespace=ns, terminated=f"{p}tt[0] <= t")
        if self.direct_feedthrough:
            ops.set_lines, ops.advance_lines = setget, adv
        else:
            ops.advance_lines = step
        return ops
