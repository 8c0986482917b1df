"""A Model Exchange integrator for one FMI 2.0 / 3.0 instance, usable on its own.

:class:`ModelExchangeIntegrator` integrates an instantiated and initialized ME FMU
between communication points with an embedded adaptive Dormand-Prince 5(4) method
(``rtol``/``atol``; atol is scaled by each state's nominal value), inputs held over the
step. Stiff FMUs (``solver="auto"``, the default): when Hairer's stiffness test of
DOPRI5 fires, the integration continues with the L-stable Rosenbrock method RODAS3 of
:mod:`cosim.fmu.rosenbrock` (``solver="dopri5"`` / ``"rosenbrock"`` force one method).
Both methods share the step loop and the event handling below; the event search uses
the method's own solution inside the step (a DP5 or RODAS3 step of the shortened
size, so the state at the event is as accurate as any step). Events:

* state events: a sign change of an event indicator over an accepted step (or, for an
  FMU without continuous states, between two checks ``max_step`` apart) is located by
  regula falsi (Illinois) to ``event_tol`` seconds; the FMU is then put in event mode at
  the first instant after the crossing;
* time events (``nextEventTime``) end an integration step exactly there;
* step events (``fmiXCompletedIntegratorStep`` asking for event mode);
* input events: :meth:`update_discrete` sets discrete inputs in event mode (an FMU
  refuses them in continuous-time mode).

``terminateSimulation`` from the FMU ends the integration: ``terminated`` holds the
time it happened, the FMU stays where it is (its outputs can still be read), and
:meth:`advance` returns at once from then on.

Use without the master::

    from fmpy.fmi2 import FMU2Model
    fmu = FMU2Model(...); fmu.instantiate(); fmu.setupExperiment(); ...
    fmu.enterInitializationMode(); fmu.exitInitializationMode()
    me = ModelExchangeIntegrator.for_fmpy(fmu, model_description, rtol=1e-8)
    me.initialize(t0)
    for k in range(n): me.advance(t0 + k*h, h)
"""
from __future__ import annotations

import ctypes
import logging
import math
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_size_t

import numpy as np

from ..errors import FmuError, FmuTerminate
from .binding import FmiBinding
from .rosenbrock import ERROR_EXPONENT, RosenbrockStep
from .variables import status_name

log = logging.getLogger("cosim.fmu")

__all__ = ["ModelExchangeIntegrator", "SOLVERS"]

# Dormand-Prince 5(4) coefficients (Dormand & Prince 1980)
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
_A_NP = [np.asarray(a) for a in _A]
_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])

#: the integrators of ``solver=`` (see ModelExchangeIntegrator)
SOLVERS = ("auto", "dopri5", "rosenbrock")
_MAX_STEPS = 1_000_000  # per communication step: a clear error instead of a hang


def me_function_names(version: int) -> list[str]:
    """The FMI functions the integrator calls."""
    v = version
    return [f"fmi{v}SetTime", f"fmi{v}SetContinuousStates",
            "fmi2GetDerivatives" if v == 2 else "fmi3GetContinuousStateDerivatives",
            f"fmi{v}GetEventIndicators", f"fmi{v}CompletedIntegratorStep",
            f"fmi{v}EnterEventMode", f"fmi{v}EnterContinuousTimeMode",
            f"fmi{v}GetContinuousStates", f"fmi{v}GetNominalsOfContinuousStates",
            "fmi2NewDiscreteStates" if v == 2 else "fmi3UpdateDiscreteStates"]


class ModelExchangeIntegrator:
    """Integrates one ME instance (see the module docstring).

    ``binding``: an :class:`~cosim.fmu.binding.FmiBinding` of the instance;
    ``n_states``, ``n_event_indicators`` from the model description; ``rtol``, ``atol``
    (times the state nominals), ``max_step`` [s] (None: the communication step),
    ``event_tol`` [s]. ``name`` labels errors and log lines.

    ``solver``: "auto" (default) integrates with Dormand-Prince 5(4) and changes, for
    the rest of the run, to the L-stable Rosenbrock method RODAS3
    (:mod:`cosim.fmu.rosenbrock`, Jacobian by finite differences) when Hairer's
    stiffness test fires (one INFO line on the ``cosim.fmu`` logger naming the FMU and
    the time; ``stiff_at`` holds that time); a non-stiff run is exactly the
    Dormand-Prince one. "dopri5": the explicit method only; on a stiff FMU it warns
    once and refuses with an error when the stability-held step could not reach the
    end of the communication step within 1e6 steps. "rosenbrock": RODAS3 from the
    start. ``sparsity``: which states each derivative depends on ((n, n) bool, see
    :func:`cosim.fmu.variables.derivative_sparsity`; None: dense), so that the Jacobian
    takes one derivative call per group of independent columns instead of one per
    state. ``directional``: (state value references, derivative value references)
    (:func:`cosim.fmu.variables.directional_derivative_refs`) of an FMU that provides
    directional derivatives: the Jacobian's columns are then the FMU's
    ``fmiXGetDirectionalDerivative``, after a check against finite differences at the
    first Jacobian (a disagreement is logged once and finite differences are used for
    the rest of the run). Statistics: ``n_steps`` (accepted), ``n_rejected``, ``n_rhs`` (derivative
    evaluations), ``n_jac`` (Jacobian evaluations).
    """

    def __init__(self, binding: FmiBinding, n_states: int, n_event_indicators: int, *,
                 rtol: float = 1e-6, atol: float = 1e-9, max_step: float | None = None,
                 event_tol: float = 1e-10, name: str | None = None, solver: str = "auto",
                 sparsity: np.ndarray | None = None,
                 directional: tuple[list[int], list[int]] | None = None):
        self.b = binding
        self.sparsity = sparsity
        #: (state, derivative) value references when the FMU provides directional
        #: derivatives (the Rosenbrock Jacobian then uses them, checked once against
        #: finite differences)
        self.directional = directional
        self.v = binding.version
        self.name = name or binding.name
        self.n = int(n_states)
        self.nz = int(n_event_indicators)
        self.rtol, self.atol, self.max_step, self.event_tol = rtol, atol, max_step, event_tol
        self.time = math.nan
        self.terminated: float | None = None
        self.n_state_events = self.n_time_events = self.n_step_events = 0
        self.event_times: list[float] = []
        self.n_rhs = 0
        if solver not in SOLVERS:
            raise ValueError(f"{self.name!r}: solver must be one of {', '.join(map(repr, SOLVERS))}, "
                             f"got {solver!r}")
        self.solver = solver
        self.n_steps = self.n_rejected = 0
        #: time [s] at which the stiffness test fired (None: it did not)
        self.stiff_at: float | None = None
        self._n_stiff = self._n_nonstiff = 0
        self._x6 = None
        binding.bind(me_function_names(self.v))
        self.raw = binding.raw
        n, nz = self.n, self.nz
        self._nx = c_size_t(n)
        self._nzc = c_size_t(nz)
        self._x = np.zeros(max(n, 1))
        self._xp = self._x.ctypes.data_as(POINTER(c_double))
        self._dx = np.zeros(max(n, 1))
        self._dxp = self._dx.ctypes.data_as(POINTER(c_double))
        self._z = np.zeros(max(nz, 1))
        self._zp = self._z.ctypes.data_as(POINTER(c_double))
        self._zs = np.zeros(max(nz, 1))  # scratch for indicator evaluations
        self._zsp = self._zs.ctypes.data_as(POINTER(c_double))
        self._nom = np.ones(max(n, 1))
        self._nomp = self._nom.ctypes.data_as(POINTER(c_double))
        self._K = np.zeros((7, max(n, 1)))
        self._t_c = c_double(0.0)
        if self.v == 2:
            from fmpy.fmi2 import fmi2EventInfo
            self._einfo = fmi2EventInfo()
            self._einfo_p = byref(self._einfo)
            self._ci1, self._ci2 = c_int(), c_int()
            self._ci_p = (ctypes.pointer(self._ci1), ctypes.pointer(self._ci2))
            self._true = 1
        else:
            self._eb = [c_bool() for _ in range(5)]
            self._ed = c_double()
            self._eb_p = [ctypes.pointer(x) for x in self._eb]
            self._ed_p = ctypes.pointer(self._ed)
            self._cb1, self._cb2 = c_bool(), c_bool()
            self._cb_p = (ctypes.pointer(self._cb1), ctypes.pointer(self._cb2))
            self._true = c_bool(True)
        self._next_event = math.inf
        self._h_int = None
        self._deriv = "fmi2GetDerivatives" if self.v == 2 else "fmi3GetContinuousStateDerivatives"
        self._method = _Rosenbrock(self) if solver == "rosenbrock" else _DormandPrince(self)

    @property
    def n_jac(self) -> int:
        """Jacobian evaluations of the Rosenbrock method (0 for Dormand-Prince)."""
        return self._method.n_jac

    @property
    def jacobian(self) -> str | None:
        """How the Rosenbrock method takes its Jacobian: "directional derivatives" (the
        FMU's, checked), "finite differences", or None (no Jacobian taken yet)."""
        st = getattr(self._method, "stepper", None)
        if st is None or st.n_jac == 0:
            return None
        return "directional derivatives" if st.jvp is not None and st.jvp_checked else "finite differences"

    @property
    def method(self) -> str:
        """The method integrating now: "dopri5" or "rosenbrock"."""
        return self._method.name

    @classmethod
    def for_fmpy(cls, fmu, model_description, **settings) -> "ModelExchangeIntegrator":
        """An integrator for an fmpy ``FMU2Model``/``FMU3Model`` after
        ``exitInitializationMode``; errors are :class:`~cosim.errors.FmuError`."""
        version = int(model_description.fmiVersion.split(".")[0])
        name = settings.pop("name", fmu.instanceName if hasattr(fmu, "instanceName") else "fmu")
        holder = {}

        def error(function, status, time=None, extra=""):
            t = holder["me"].time if time is None else time
            st = status_name(version, status)
            return FmuError(f"{name!r}: {function} returned {st} at t = {t:.9g} s"
                            + (f" ({extra})" if extra else ""), block=name, function=function,
                            status=st, time=t)

        b = FmiBinding(fmu, version, name, error, lambda: holder["me"].time)
        n = (model_description.numberOfContinuousStates if version == 3
             else len(model_description.derivatives))
        from .variables import derivative_sparsity, directional_derivative_refs

        settings.setdefault("sparsity", derivative_sparsity(model_description, int(n or 0)))
        settings.setdefault("directional", directional_derivative_refs(model_description, int(n or 0)))
        me = cls(b, int(n or 0), int(model_description.numberOfEventIndicators or 0), name=name,
                 **settings)
        holder["me"] = me
        return me

    # ---- helpers --------------------------------------------------------------------------------
    def _chk(self, fn, st, t=None, extra=""):
        if st:
            self.b.chk(fn, st, self.time if t is None else t, extra)

    def _call(self, fn, *args, t=None):
        st = self.raw[fn](self.b.comp, *args)
        if st:
            self._chk(fn, st, t)

    def initialize(self, t0: float) -> None:
        """After exitInitializationMode (the FMU is in event mode): iterate the discrete
        states, enter continuous-time mode, read the states and indicators at t0 [s].
        A termination requested here raises :class:`~cosim.errors.FmuTerminate`."""
        self.time = float(t0)
        self._event_iteration(t0)
        self._enter_ct()
        self._read_states()

    def _enter_ct(self):
        self._call(f"fmi{self.v}EnterContinuousTimeMode")

    def _read_states(self):
        v = self.v
        if self.n:
            self._call(f"fmi{v}GetContinuousStates", self._xp, self._nx)
            self._call(f"fmi{v}GetNominalsOfContinuousStates", self._nomp, self._nx)
            self._nom[self._nom <= 0] = 1.0
        if self.nz:
            self._call(f"fmi{v}GetEventIndicators", self._zp, self._nzc)

    def _event_iteration(self, t):
        """Iterate discrete states in event mode; update the next time event."""
        for _ in range(1000):
            if self.v == 2:
                e = self._einfo
                self._call("fmi2NewDiscreteStates", self._einfo_p, t=t)
                need, term = e.newDiscreteStatesNeeded, e.terminateSimulation
                nxt_def, nxt = e.nextEventTimeDefined, e.nextEventTime
            else:
                p = self._eb_p
                self._call("fmi3UpdateDiscreteStates", p[0], p[1], p[2], p[3], p[4], self._ed_p, t=t)
                need, term = self._eb[0].value, self._eb[1].value
                nxt_def, nxt = self._eb[4].value, self._ed.value
            if term:
                raise FmuTerminate(self.name, t)
            if not need:
                break
        else:
            raise self.b.error("event iteration", 3, t, "no convergence in 1000 iterations")
        self._next_event = nxt if nxt_def else math.inf

    def _set_time(self, t):
        self._t_c.value = t
        self._call(f"fmi{self.v}SetTime", self._t_c, t=t)

    def _set_states(self, t):
        if self.n:
            self._call(f"fmi{self.v}SetContinuousStates", self._xp, self._nx, t=t)

    def _jvp_function(self):
        """``jvp(t, x, seed, out)``: out = (d der / d x) seed at (t, x) from the FMU's
        directional derivatives, or None (see ``directional``)."""
        if self.directional is None or not self.n:
            return None
        states, ders = self.directional
        n, v = self.n, self.v
        fn = "fmi2GetDirectionalDerivative" if v == 2 else "fmi3GetDirectionalDerivative"
        try:
            self.b.bind([fn])
        except AttributeError:  # declared but not exported: finite differences
            log.info("%s: %s is declared but not in the binary; Jacobian by finite differences",
                     self.name, fn)
            return None
        f = self.b.raw[fn]
        known = (ctypes.c_uint32 * n)(*states)
        unknown = (ctypes.c_uint32 * n)(*ders)
        seed = np.zeros(n)
        sens = np.zeros(n)
        seed_p = seed.ctypes.data_as(POINTER(c_double))
        sens_p = sens.ctypes.data_as(POINTER(c_double))
        nn = c_size_t(n)
        comp = self.b.comp

        def jvp(t, x, direction, out):
            self._x[:n] = x
            self._set_time(t)
            self._set_states(t)
            seed[:] = direction
            if v == 2:  # (c, unknowns, nUnknown, knowns, nKnown, dvKnown, dvUnknown)
                st = f(comp, unknown, nn, known, nn, seed_p, sens_p)
            else:  # (inst, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity)
                st = f(comp, unknown, nn, known, nn, seed_p, nn, sens_p, nn)
            self._chk(fn, st, t)
            out[:] = sens
        return jvp

    def _rhs(self, t, x, out):
        """Derivatives at (t, x) into ``out``."""
        self._x[: self.n] = x
        self._set_time(t)
        self._set_states(t)
        self._call(self._deriv, self._dxp, self._nx, t=t)
        out[:] = self._dx[: self.n]
        self.n_rhs += 1

    def _indicators(self, t, x):
        """Event indicators at (t, x) (sets time and states in the FMU); a new array."""
        self._x[: self.n] = x
        self._set_time(t)
        self._set_states(t)
        self._call(f"fmi{self.v}GetEventIndicators", self._zsp, self._nzc, t=t)
        return self._zs[: self.nz].copy()

    def _rk_step(self, t, x, h, K):
        """One DP5 step from (t, x) with K[0] = f(t, x); returns (x_new, err_vector)
        and leaves K[6] = f(t + h, x_new) (FSAL; the FMU holds t + h, x_new)."""
        for i in range(1, 7):
            xi = x + h * (_A_NP[i] @ K[:i])
            self._rhs(t + _C[i] * h, xi, K[i])
            if i == 5:
                self._x6 = xi  # stage 6, also at t + h: for the stiffness test
        return xi, h * (_E @ K)  # row 6 of A is the 5th-order solution

    def _err_norm(self, x, x_new, err):
        n = self.n
        sc = self.atol * self._nom[:n] + self.rtol * np.maximum(np.abs(x), np.abs(x_new))
        return math.sqrt(float(np.mean((err / sc) ** 2))) if len(err) else 0.0

    # ---- inputs ---------------------------------------------------------------------------------
    def update_discrete(self, t: float, setter) -> None:
        """Enter event mode at t [s], call ``setter()`` (which sets discrete inputs),
        iterate, return to continuous-time mode."""
        if self.terminated is not None:
            return
        self.time = t
        self._call(f"fmi{self.v}EnterEventMode", t=t)
        setter()
        try:
            self._event_iteration(t)
        except FmuTerminate:
            self.terminated = t
            return
        self._enter_ct()
        self._read_states()

    # ---- integration ------------------------------------------------------------------------------
    def advance(self, t: float, dt: float) -> None:
        """Integrate from t to t + dt [s] with inputs held; handle events on the way.
        After a termination the FMU stays at the event and this returns at once."""
        if self.terminated is not None:
            return
        try:
            if self.n == 0:
                self._advance_no_states(t, t + dt)
            else:
                self._advance_states(t, t + dt, dt)
        except FmuTerminate as e:
            self.terminated = e.time
            self.time = e.time

    def _advance_no_states(self, t, t_end):
        """No continuous states: step the time by ``max_step`` (default: to t_end),
        watching the event indicators (functions of time and inputs) and time events."""
        eps_t = 1e-12 * max(1.0, abs(t_end))
        tc = t
        z_old = self._z[: self.nz].copy() if self.nz else None
        h_max = self.max_step or (t_end - t)
        guard = 0
        while tc < t_end - eps_t:
            guard += 1
            if guard > 1_000_000:
                raise self.b.error("integrator", 3, tc, "more than 1e6 steps in one communication step")
            tn = min(tc + h_max, t_end, self._next_event)
            if tn - tc <= eps_t:
                tn = min(t_end, self._next_event)
            if self.nz:
                z_new = self._indicators(tn, ())
                crossed = (z_old > 0) != (z_new > 0)
                if crossed.any():
                    te = self._locate(tc, tn - tc, z_old, z_new, lambda s: ((), self._indicators(tc + s, ())))[0]
                    self._set_time(te)
                    self._handle_event(te, "state")
                    z_old = self._z[: self.nz].copy()
                    tc = te
                    continue
                z_old = z_new
            else:
                self._set_time(tn)
            tc = tn
            self.time = tc
            if self._step_completed(tc) and self.nz:
                z_old = self._z[: self.nz].copy()
            if self._next_event <= tc + eps_t:
                nxt = self._next_event
                self._handle_event(tc, "time")
                if self._next_event <= nxt:
                    raise self.b.error("time event", 3, tc, "the next time event does not advance")
                if self.nz:
                    z_old = self._z[: self.nz].copy()
        self._set_time(t_end)
        self.time = t_end

    def _advance_states(self, t, t_end, dt):
        """Integrate the continuous states from t to t_end [s] with the current method
        (see :class:`_DormandPrince`, :class:`_Rosenbrock`); events as in the module
        docstring. Under ``solver="auto"`` the run changes to the Rosenbrock method
        when the Dormand-Prince stiffness test fires."""
        n, nz = self.n, self.nz
        self.time = t
        x = self._x[:n].copy()
        m = self._method
        m.start(t, x)
        max_step = self.max_step or dt
        h = self._h_int
        if h is None:
            f0 = m.f0
            sc = self.atol * self._nom[:n] + self.rtol * np.abs(x)
            d0 = math.sqrt(float(np.mean((x / sc) ** 2)))
            d1 = math.sqrt(float(np.mean((f0 / sc) ** 2)))
            h = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
            h = min(h, dt, max_step)
        z_old = self._z[:nz].copy() if nz else None
        eps_t = 1e-12 * max(1.0, abs(t_end))
        tc = t
        n_steps = 0
        while tc < t_end - eps_t:
            n_steps += 1
            if n_steps > _MAX_STEPS:
                raise self.b.error("integrator", 3, tc, "more than 1e6 steps in one communication step")
            h = min(h, max_step)
            target = min(t_end, self._next_event)
            last = False
            if tc + h >= target - eps_t:
                h = target - tc
                last = True
            x_new, err = m.attempt(tc, x, h)
            en = self._err_norm(x, x_new, err)
            if not np.all(np.isfinite(x_new)):
                en = math.inf
            ex = m.exponent
            if en > 1.0:
                self.n_rejected += 1
                h *= max(0.2, 0.9 * en ** -ex) if math.isfinite(en) else 0.2
                if h < 1e-14 * max(1.0, abs(tc)):
                    raise self.b.error("integrator", 3, tc, f"step size underflow at t = {tc:.9g} s")
                continue
            t_new = tc + h
            self.n_steps += 1
            m.accepted(t_new, x_new)  # the FMU holds (t_new, x_new) from here on
            stiff = m.detects_stiffness and self._stiffness_test(h, x_new)
            if nz:
                z_new = self._indicators(t_new, x_new)
                crossed = (z_old > 0) != (z_new > 0)
                if crossed.any():
                    x_at = m.interpolant(tc, x, h, x_new)

                    def state(s):
                        xs = x_at(s)
                        return xs, self._indicators(tc + s, xs)

                    te, xe = self._locate(tc, h, z_old, z_new, state, x_new)
                    self._x[:n] = xe
                    self._set_time(te)
                    self._set_states(te)
                    self._handle_event(te, "state")
                    x = self._x[:n].copy()
                    z_old = self._z[:nz].copy()
                    tc = te
                    m.start(tc, x)
                    continue
                z_old = z_new
            tc, x = t_new, x_new
            self.time = tc
            m.advance()
            self._x[:n] = x
            if self._step_completed(tc):
                x = self._x[:n].copy()
                z_old = self._z[:nz].copy() if nz else None
                m.start(tc, x)
            if self._next_event <= tc + eps_t:
                self._handle_event(tc, "time")
                x = self._x[:n].copy()
                z_old = self._z[:nz].copy() if nz else None
                m.start(tc, x)
            fac = 0.9 * en ** -ex if en > 0 else 5.0
            h_next = h * min(5.0, max(0.2, fac))
            if not last or self._h_int is None:
                self._h_int = h_next
            h = h_next if not last else (self._h_int or h_next)
            if stiff:
                m = self._on_stiff(m, tc, x, h, t_end, n_steps)
        # leave the FMU at (t_end, x)
        self._x[:n] = x
        self._set_time(t_end)
        self._set_states(t_end)
        self.time = t_end

    def _stiffness_test(self, h, x_new) -> bool:
        """Hairer's stiffness test for DOPRI5 (Hairer & Wanner, Solving ODEs II, Sec.
        IV.2, as in their code DOPRI5): stages 6 and 7 are both at t + h, so
        h * |f(x7) - f(x6)| / |x7 - x6| estimates h * |lambda| of the dominant
        eigenvalue; above 3.25 (near the edge of DOPRI5's stability region) the step
        size is held by stability, not accuracy. True after 15 such accepted steps in
        a row (6 steps below it reset the count)."""
        K = self._K
        num = float(np.sum((K[6, :self.n] - K[5, :self.n]) ** 2))
        den = float(np.sum((x_new - self._x6) ** 2))
        if num > 0.0 and h * h * num > 3.25 ** 2 * den:
            self._n_stiff += 1
            self._n_nonstiff = 0
            return self._n_stiff >= 15
        self._n_nonstiff += 1
        if self._n_nonstiff >= 6:
            self._n_stiff = 0
        return False

    def _on_stiff(self, m, tc, x, h, t_end, n_steps):
        """The stiffness test fired at tc [s] (K[0] = f(tc, x)): ``auto`` changes to
        the Rosenbrock method; ``dopri5`` warns once, and refuses when the step h [s]
        held by stability cannot reach t_end within the step limit."""
        self._n_stiff = 0
        if self.solver == "auto":
            self.stiff_at = tc
            log.info("%s: the FMU is stiff at t = %.9g s (DOPRI5 stiffness test): integrating "
                     "with the Rosenbrock method (RODAS3) from here on", self.name, tc)
            r = _Rosenbrock(self)
            r.start(tc, x, f0=m.f0)
            self._method = r
            return r
        left = (t_end - tc) / h
        if n_steps + left > _MAX_STEPS:
            raise self.b.error(
                "integrator", 3, tc,
                f"the FMU is stiff at t = {tc:.9g} s: with solver='dopri5' the step is held to "
                f"about {h:.3g} s by stability and reaching t = {t_end:.9g} s would take "
                f"about {left:.3g} steps, more than the limit of 1e6 per communication step; "
                f"use solver='auto' or solver='rosenbrock'")
        if self.stiff_at is None:
            self.stiff_at = tc
            log.warning("%s: the FMU is stiff at t = %.9g s (DOPRI5 stiffness test); solver="
                        "'dopri5' keeps the explicit method (slow); solver='auto' would change "
                        "to the Rosenbrock method", self.name, tc)
        return m

    def _locate(self, t, h, z_lo, z_hi, state, x_hi=()):
        """Earliest indicator crossing inside (t, t + h]: regula falsi (Illinois) on the
        step size; ``state(s)`` gives (x, z) at t + s. Returns (t_event, x_event) just
        after the crossing."""
        lo, hi = 0.0, h
        z_lo = z_lo.copy()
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
        return t + hi, np.asarray(x_hi)[: self.n]

    def _step_completed(self, t) -> bool:
        """fmiXCompletedIntegratorStep; handles a step event. True if one happened."""
        if self.v == 2:
            enter, term = self._ci1, self._ci2
            self._call("fmi2CompletedIntegratorStep", 1, self._ci_p[0], self._ci_p[1], t=t)
        else:
            enter, term = self._cb1, self._cb2
            self._call("fmi3CompletedIntegratorStep", self._true, self._cb_p[0], self._cb_p[1], t=t)
        if term.value:
            raise FmuTerminate(self.name, t)
        if enter.value:
            self._handle_event(t, "step")
            return True
        return False

    def _handle_event(self, t, kind):
        self.time = t
        self._call(f"fmi{self.v}EnterEventMode", t=t)
        self.event_times.append(float(t))
        if kind == "state":
            self.n_state_events += 1
        elif kind == "time":
            self.n_time_events += 1
        else:
            self.n_step_events += 1
        log.debug("%s: %s event at t = %.12g s", self.name, kind, t)
        self._event_iteration(t)
        self._enter_ct()
        self._read_states()


class _DormandPrince:
    """The explicit method: steps, FSAL derivative and event interpolation of DP5(4)."""
    name = "dopri5"
    exponent = 0.2  # the error estimate is O(h^5)
    n_jac = 0

    def __init__(self, me: ModelExchangeIntegrator):
        self.me = me
        self.K = me._K[:, :me.n]
        self.detects_stiffness = me.solver in ("auto", "dopri5")

    @property
    def f0(self):
        return self.K[0]

    def start(self, t, x):
        """f at the start point (t, x) of the next step."""
        self.me._rhs(t, x, self.K[0])

    def attempt(self, t, x, h):
        return self.me._rk_step(t, x, h, self.K)

    def accepted(self, t_new, x_new):
        pass  # FSAL: K[6] = f(t_new, x_new), the FMU's last evaluation

    def advance(self):
        self.K[0] = self.K[6]

    def interpolant(self, t, x, h, x_new):
        """x(t + s) for the event search: a DP5 step of size s from (t, x)."""
        me, K = self.me, self.K
        K0 = K[0].copy()
        Kl = np.empty_like(K)

        def at(s):
            Kl[0] = K0
            xs, _ = me._rk_step(t, x, s, Kl)
            return xs
        return at


class _Rosenbrock:
    """The linearly implicit method for stiff FMUs (:mod:`cosim.fmu.rosenbrock`)."""
    name = "rosenbrock"
    exponent = ERROR_EXPONENT
    detects_stiffness = False

    def __init__(self, me: ModelExchangeIntegrator):
        n = me.n
        self.me = me
        self.stepper = RosenbrockStep(me._rhs, n, me._nom[:n], me.rtol, me.atol,
                                      sparsity=me.sparsity, jvp=me._jvp_function(),
                                      name=me.name)
        self.f0 = np.zeros(n)
        self.f1 = np.zeros(n)

    @property
    def n_jac(self):
        return self.stepper.n_jac

    def start(self, t, x, f0=None):
        """f at the start point (t, x) (``f0`` if the caller has it); a new Jacobian."""
        if f0 is None:
            self.me._rhs(t, x, self.f0)
        else:
            self.f0[:] = f0
        self.stepper.new_point()

    def attempt(self, t, x, h):
        return self.stepper.step(t, x, h, self.f0)

    def accepted(self, t_new, x_new):
        self.me._rhs(t_new, x_new, self.f1)  # for the next step and the interpolant

    def advance(self):
        self.f0[:] = self.f1
        self.stepper.new_point()

    def interpolant(self, t, x, h, x_new):
        """x(t + s) for the event search: a RODAS3 step of size s from (t, x), with the
        Jacobian of (t, x) (still the current one). A cubic Hermite interpolant of the
        step would be cheaper but its O(h^4) error, at the long steps of a stiff
        problem, enters the solution at every event (Robertson: 13 rtol instead of 2)."""
        f0 = self.f0.copy()
        step = self.stepper.step
        return lambda s: step(t, x, s, f0)[0]
