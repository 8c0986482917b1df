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

Speed: where a C compiler exists, this module and the components' are compiled from
this same source (:mod:`cosim.compiled`; same doubles, about 10x faster).
"""
from __future__ import annotations

import math

from cosim.blocks import Block
from cosim.cell import AgingCoefficients
from cosim.compiled import is_compiled, unavailable_reason
from cosim.control.cccv import CCCVCharger
from cosim.control.cellmodel import CellModel, DEFAULT_MODEL
from cosim.control.decision import DecisionMaker, MODE_CHARGE
from cosim.control.fault_tolerant import FaultTolerantController
from cosim.control.lq import GainTable, LQCharger, LQDesign, LQWeights
from cosim.estimation.ekf import StateEstimator
from cosim.estimation.fault_observer import SlidingModeFaultObserver
from cosim.typed import Typed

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


class ChargeController(Typed, Block):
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
    fast : None (default) runs the stack compiled where it is (:mod:`cosim.compiled`;
        ``COSIM_PURE_PYTHON=1`` turns that off for the process); True requires the
        compiled stack, False the Python one (RuntimeError saying why not). The results
        are the same to the last bit.

    The components (``estimator``, ``observer``, ``decision``, ``mode1``, ``mode2``) are
    plain attributes; compiled, ``estimator``, ``observer``, ``decision`` and an LQ
    ``mode1`` must be instances of their classes (cosim/control/README.md).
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
        self.fast = fast
        if fast is not None and fast != self.compiled:
            why = (unavailable_reason() if fast else
                   "the stack is compiled in this process (set COSIM_PURE_PYTHON=1 before "
                   "cosim is imported to run its Python source)")
            raise RuntimeError(f"controller {name!r}: fast={fast}, but {why}")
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

    # --- Block --------------------------------------------------------------------------
    def start(self, t0, u):
        self.estimator.start(t0, u)
        self.observer.start(t0, u)
        self.decision.start(t0, u)
        self.mode1.start(t0, u)
        self.mode2.start(t0, u)
        return self.initial_outputs

    def step(self, t, dt, u):
        I, V_t, T = u[0], u[1], u[2]
        if not (math.isfinite(I) and math.isfinite(V_t) and math.isfinite(T)):
            # refuse before any state changes: a NaN would stay in the estimates for good
            # (a NaN f_hat never exceeds f_th: fault detection would be off)
            self._refuse(t, (I, V_t, T))
        est = self.estimator
        est.update(dt, I, V_t)
        soc, v_c, theta, R = est.soc, est.v_c, est.theta, est.R
        observer = self.observer
        f_hat = observer.f_hat
        mode = self.decision.decide(t, f_hat)
        if mode == MODE_CHARGE:
            if self.mode1_kind == "lq":
                lq = self.mode1
                I_cmd = lq.command(t, I, V_t, T, soc, v_c, theta, R, dt)
            else:
                I_cmd = self.mode1.step(t, dt, (I, V_t, T, soc))[0]
            T_inf = self.T_inf_nominal
        else:
            I_cmd, T_inf = self.mode2.command(I, V_t, T, soc, v_c, theta, R, f_hat)
        observer.advance(dt, I_cmd, V_t, T, T_inf, soc, (I_cmd - I) * R)
        return (I_cmd, T_inf, mode, f_hat)

    def _refuse(self, t: float, u: tuple[float, float, float]):
        bad = ", ".join(f"{n} = {x!r}" for n, x in zip(self.inputs, u) if not math.isfinite(x))
        raise ValueError(f"controller {self.name!r}: non-finite measurement at t = {t} s: {bad}")

    @property
    def compiled(self) -> bool:
        """True if this controller runs compiled (:mod:`cosim.compiled`)."""
        return is_compiled(ChargeController)

    @property
    def kernel_active(self) -> bool:
        """The same as :attr:`compiled` (its name from when a C kernel ran the ticks)."""
        return self.compiled

    # convenient views for recording / tests
    @property
    def estimates(self) -> tuple[float, float, float, float]:
        """(SOC, V_c, theta, R) of the estimator."""
        e = self.estimator
        return e.soc, e.v_c, e.theta, e.R
