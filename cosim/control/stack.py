"""The charge-controller stack of Fig. 3 as one block.

State estimator + fault detector/estimator + decision maker + Control Mode 1 (LQ, or the
CCCV baseline) + Control Mode 2, with exactly the inputs a charger measures and the
outputs it commands. The same components are separate blocks
(:class:`~cosim.estimation.StateEstimator`, :class:`~cosim.estimation.SlidingModeFaultObserver`,
:class:`~cosim.control.DecisionMaker`, :class:`~cosim.control.LQCharger`,
:class:`~cosim.control.FaultTolerantController`) for composition by the master; the stack
calls their methods directly (no per-step tuple building between them) and feeds the
observer the commands it has just decided, which a chain of separate blocks gets one
step late.

Order within one tick t (inputs measured at t, commands held over [t, t + dt)):

1. estimator: SOC, V_c, theta, R at t from (I, V_t) (I = the current V_t was measured with);
2. decision maker on the observer's f_hat(t) (latched Mode 2 once f_hat > f_th);
3. Mode 1 or Mode 2 command (I_cmd, T_inf_cmd);
4. observer: Eqs. (8)-(9) over [t, t + dt) with T(t) and the commands just decided.

Speed: a Mode 1 (LQ) tick is run by a C transcription of these components when it can be
built (:mod:`cosim.control.fastpath`; same results to the last bit, ~10x faster); the
components, read through the controller's properties, always show the current state.
"""
from __future__ import annotations

import math

from cosim.blocks import Block
from cosim.cell import AgingCoefficients
from cosim.control import fastpath
from cosim.control.cccv import CCCVCharger
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.control.decision import DecisionMaker, MODE_CHARGE
from cosim.control.fault_tolerant import FaultTolerantController
from cosim.control.limits import CurrentLimiter
from cosim.control.lq import GainTable, LQCharger, LQDesign, LQWeights
from cosim.estimation.ekf import StateEstimator
from cosim.estimation.fault_observer import SlidingModeFaultObserver


#: Connections of the same stack composed of separate blocks named ``est``
#: (StateEstimator), ``obs`` (SlidingModeFaultObserver), ``dec`` (DecisionMaker) and
#: ``lq`` (LQCharger) around a plant block ``plant``; ``lq.I_cmd -> est.I`` and
#: ``lq.I_cmd -> lq.I`` are cut by the master (one-tick delay: the measured current).
SEPARATE_BLOCKS_WIRING = (
    ("plant.V_t", "est.V_t"), ("lq.I_cmd", "est.I"),
    ("plant.V_t", "lq.V_t"), ("plant.T", "lq.T"), ("lq.I_cmd", "lq.I"),
    ("est.SOC_hat", "lq.SOC_hat"), ("est.V_c_hat", "lq.V_c_hat"),
    ("est.theta_hat", "lq.theta_hat"), ("est.R_hat", "lq.R_hat"),
    ("lq.I_cmd", "obs.I"), ("plant.V_t", "obs.V_t"), ("plant.T", "obs.T"),
    ("lq.T_inf_cmd", "obs.T_inf"), ("est.SOC_hat", "obs.SOC_hat"),
    ("obs.f_hat", "dec.f_hat"), ("lq.I_cmd", "plant.I"),
    ("lq.T_inf_cmd", "plant.T_inf"),
)

class _Component:
    """A component of the stack, read and set through the controller: the C kernel's
    state is brought back into the Python objects first (see ChargeController)."""

    def __init__(self, doc: str):
        self.__doc__ = doc

    def __set_name__(self, owner, name):
        self.attr = "_" + name

    def __get__(self, ctrl, owner=None):
        if ctrl is None:
            return self
        ctrl._own()
        return getattr(ctrl, self.attr)

    def __set__(self, ctrl, value):
        ctrl._own()
        setattr(ctrl, self.attr, value)


class ChargeController(Block):
    """Safe, health-adaptive charging controller (Fig. 3) as a single block.

    Inputs: ``I`` [A] (measured applied current, > 0 discharge), ``V_t`` [V], ``T`` [K].
    Outputs: ``I_cmd`` [A], ``T_inf_cmd`` [K], ``mode`` (1 charging, 2 fault-tolerant),
    ``f_hat`` [W].

    Parameters
    ----------
    model : the controller's cell model; ``cell`` (a cell-file path or a
        :class:`~cosim.cell.Cell`) instead designs the whole stack from that cell: LQ
        weights and gain table, estimator, observer, Mode 2 gains and every limit.
    mode1 : "lq" (Sec. 3.3) or "cccv" (baseline, ``c_rate``).
    soc_r, dod : charge target and depth of discharge.
    aging : identified aging coefficients (controller design input; never the plant's).
    weights, table : LQ weights (default :meth:`LQWeights.for_model`) or a prebuilt
        :class:`GainTable` (shared across runs; it must be designed for the same model).
    estimator, observer, mode2 : keyword dicts for the components' constructors.
    fast : None (default) runs Mode 1 LQ ticks in the C kernel of
        :mod:`cosim.control.fastpath` when it can be built (``COSIM_PURE_PYTHON=1``
        disables it), True requires it (RuntimeError saying why not), False runs Python
        only. The results are the same to the last bit.

    The components (``estimator``, ``observer``, ``decision``, ``mode1``, ``mode2``) are
    properties: reading one brings the kernel's state back into the Python objects. Read
    them through the controller again after further ticks.
    """

    inputs = ("I", "V_t", "T")
    outputs = ("I_cmd", "T_inf_cmd", "mode", "f_hat")
    units = {"I": "A", "V_t": "V", "T": "K", "I_cmd": "A", "T_inf_cmd": "K", "mode": "1",
             "f_hat": "W"}
    #: V_t and T act at the same tick. I is the current V_t was measured with: connect a
    #: current measurement, or the block's own I_cmd (the master cuts that self-loop, as
    #: I is not a direct input, and delivers the previous tick's command).
    feedthrough = ("V_t", "T")

    def __init__(self, name: str = "charger", model: CellModel = DEFAULT_MODEL,
                 period: float = 1.0, mode1: str = "lq", soc_r: float = 0.98,
                 dod: float = 0.5, c_rate: float = 1.0,
                 aging: AgingCoefficients = AgingCoefficients(),
                 weights: LQWeights | None = None, table: GainTable | None = None,
                 f_th: float = 2.0, estimator: dict | None = None,
                 observer: dict | None = None, mode2: dict | None = None,
                 lq: dict | None = None, cell=None, fast: bool | None = None):
        super().__init__(name, period)
        self._kernel = None
        self.fast = fast
        if cell is not None:
            model = CellModel(cell)
        self.m = model
        self.estimator = StateEstimator(model=model, period=period, **(estimator or {}))
        self.observer = SlidingModeFaultObserver(model=model, period=period, f_th=f_th,
                                                 **(observer or {}))
        self.decision = DecisionMaker(f_th=f_th, period=period)
        mode2_kw = dict(f_th=f_th)
        mode2_kw.update(mode2 or {})
        self.mode2 = FaultTolerantController(model=model, period=period, **mode2_kw)
        if mode1 == "lq":
            if table is None:
                table = GainTable(LQDesign(model, aging, weights))
            self.mode1 = LQCharger(soc_r=soc_r, dod=dod, table=table, model=model,
                                   period=period, **(lq or {}))
        elif mode1 == "cccv":
            self.mode1 = CCCVCharger(c_rate=c_rate, soc_target=soc_r, model=model,
                                     period=period)
        else:
            raise ValueError(f"mode1 must be 'lq' or 'cccv', got {mode1!r}")
        self.mode1_kind = mode1
        self.T_inf_nominal = model.T_ambient
        self.initial_outputs = (0.0, self.T_inf_nominal, MODE_CHARGE, 0.0)

    # --- the components, always current (see the class docstring) -----------------------
    def _own(self):
        """Bring the kernel's state into the Python objects (they become the state)."""
        k = self._kernel
        if k is not None and k.kernel_owns:
            self._kernel_pull()

    estimator = _Component("the StateEstimator")
    observer = _Component("the SlidingModeFaultObserver")
    decision = _Component("the DecisionMaker")
    mode1 = _Component("Mode 1: the LQCharger or CCCVCharger")
    mode2 = _Component("Mode 2: the FaultTolerantController")

    # --- Block --------------------------------------------------------------------------
    def start(self, t0, u):
        self._own()
        self._estimator.start(t0, u)
        self._observer.start(t0, u)
        self._decision.start(t0, u)
        self._mode1.start(t0, u)
        self._mode2.start(t0, u)
        self._install_kernel()
        return self.initial_outputs

    def step(self, t, dt, u):
        """One tick in Python (the reference; :meth:`start` may put the C kernel's
        ``step``, which computes the same, in its place on this instance)."""
        return self._python_step(t, dt, u)

    def _python_step(self, t, dt, u):
        I, V_t, T = u[0], u[1], u[2]
        if not (math.isfinite(I) and math.isfinite(V_t) and math.isfinite(T)):
            # refuse before any state changes: a NaN would stay in the estimates for good
            # (a NaN f_hat never exceeds f_th: fault detection would be off)
            bad = ", ".join(f"{n} = {x!r}" for n, x in zip(self.inputs, (I, V_t, T))
                            if not math.isfinite(x))
            raise ValueError(f"controller {self.name!r}: non-finite measurement at "
                             f"t = {t} s: {bad}")
        est = self._estimator
        est.update(dt, I, V_t)
        soc, v_c, theta, R = est.soc, est.v_c, est.theta, est.R
        observer = self._observer
        f_hat = observer.f_hat
        mode = self._decision.decide(t, f_hat)
        if mode == MODE_CHARGE:
            if self.mode1_kind == "lq":
                I_cmd = self._mode1.command(t, I, V_t, T, soc, v_c, theta, R, dt)
            else:
                I_cmd = self._mode1.step(t, dt, (I, V_t, T, soc))[0]
            T_inf = self.T_inf_nominal
        else:
            I_cmd, T_inf = self._mode2.command(I, V_t, T, soc, v_c, theta, R, f_hat)
            if self._kernel is not None:  # Mode 2 is latched: Python from now on
                self._kernel.python_only = True
        observer.advance(dt, I_cmd, V_t, T, T_inf, soc, (I_cmd - I) * R)
        return (I_cmd, T_inf, mode, f_hat)

    def finish(self):
        self._own()

    # --- the C kernel (cosim.control.fastpath) ------------------------------------------
    def _kernel_refusal(self) -> str | None:
        """Why this controller's ticks cannot run in the kernel (None: they can)."""
        if type(self).step is not ChargeController.step:
            return f"{type(self).__name__} overrides step"
        if self.mode1_kind != "lq":
            return f"Mode 1 is {self.mode1_kind!r} (the kernel runs the LQ charger)"
        kinds = ((self._estimator, StateEstimator), (self._observer, SlidingModeFaultObserver),
                 (self._decision, DecisionMaker), (self._mode1, LQCharger),
                 (self._mode1.limiter, CurrentLimiter))
        for obj, cls in kinds:
            if type(obj) is not cls:
                return f"a component is a {type(obj).__name__}, not a {cls.__name__}"
        for obj in (self._estimator, self._observer, self._mode1, self._mode1.limiter):
            if obj.m is not self.m:
                return "the components are designed from different cell models"
        if not fastpath.available():
            return fastpath.unavailable_reason()
        return None

    def _install_kernel(self):
        """Step with the kernel from now on, if allowed and possible (see ``fast``)."""
        self.__dict__.pop("step", None)
        if self._kernel is not None:
            self._kernel.bind(None)
            self._kernel = None
        if self.fast is False:
            return
        why = self._kernel_refusal()
        if why is not None:
            if self.fast:
                raise RuntimeError(f"controller {self.name!r}: fast=True, but its ticks "
                                   f"cannot run in the C kernel: {why}")
            return
        k = fastpath.new_kernel()
        k.bind(self)
        self._kernel = k
        self.step = k.step  # the master binds block.step after start

    @property
    def kernel_active(self) -> bool:
        """True while the C kernel steps this controller (after :meth:`start`)."""
        return self._kernel is not None and not self._kernel.python_only

    def _kernel_push(self):
        """The Python objects' state into the kernel (called by the kernel)."""
        sl = self._mode1.slice
        self._kernel.load(fastpath.state_of(self), self.m.segments,
                          None if sl is None else fastpath.slice_info(sl))

    def _kernel_pull(self):
        """The kernel's state into the Python objects (called by the kernel and _own)."""
        k = self._kernel
        values, sl = k.dump()
        fastpath.set_state(self, values, sl)
        k.kernel_owns = False

    def _kernel_slice(self, theta: float) -> tuple:
        """The gain-table slice for theta, for the kernel (LQCharger.command)."""
        q = self._mode1
        return fastpath.slice_info(q.table.lattice_slice(theta, q.theta_reslice, q.dod, q.soc_r))

    def __getstate__(self):
        self._own()
        d = dict(self.__dict__)
        d.pop("step", None)
        d["_kernel"] = None
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)

    # convenient views for recording / tests
    @property
    def estimates(self) -> tuple[float, float, float, float]:
        """(SOC, V_c, theta, R) of the estimator (read without a state sync)."""
        k = self._kernel
        if k is not None and k.kernel_owns:
            g, i = k.get, fastpath.INDEX
            return g(i["e_soc"]), g(i["e_v_c"]), g(i["e_theta"]), g(i["e_R"])
        e = self._estimator
        return e.soc, e.v_c, e.theta, e.R
