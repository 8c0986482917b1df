"""The pack charger: the single-cell stack of Fig. 3 run per cell, one pack current.

What it is built from (one source of truth with the single cell: the same classes, one
instance per cell, fed the cell's own current, voltage and temperature)

* :class:`~cosim.estimation.StateEstimator` per cell: SOC, V_c, theta, R of cell k from
  its branch current ``I_cell[k]`` and its terminal voltage ``V_t[k]``;
* :class:`~cosim.control.limits.CurrentLimiter` per cell: the most negative *cell*
  current cell k allows over the next step (its V_max bound on the measured V_t[k], its
  temperature derating on the measured T[k], the cell's charge-current limit);
* :class:`~cosim.estimation.SlidingModeFaultObserver` per cell (Eqs. (8)-(9)) with the
  heat conducted from the cell's neighbours, ``G_neighbour * sum_n (T_n - T_k)`` from the
  measured temperatures, as a known input: the fault heat f_hat[k] is then the cell's own;
* one :class:`~cosim.control.DecisionMaker` on the largest f_hat (latched Mode 2) and one
  :class:`~cosim.control.FaultTolerantController` (Algorithm 1) for the cell located.

The pack current (I > 0 discharges, paper convention)
    The cells of a parallel group share both terminals; branch j carries
    ``I_j = G_j ((a_j - abar) + dv)``, ``dv = (I + G_b abar)/(Gs + G_b)`` (the pack
    FMU's split, models/pack/README.md, with G_j = 1/R_j, Gs = sum G_j, G_b the group's
    bleed conductance). With the cells' states fixed over a step it is affine in the
    pack current, with the slope ``s_k = G_k/(Gs + G_b)`` (1 for a single cell per
    group without bleeding), so a bound ``I_cell[k] >= lo_k`` on cell k's current is the
    bound ``I >= I_meas + (lo_k - I_cell[k]) / s_k`` on the pack current (R from the
    estimates R_hat). The pack current is the largest (least charging) of these bounds
    over all cells and of the constant current: the pack takes what its weakest cell
    allows. The constant-voltage phase is thus regulated on the cell whose measured
    voltage is highest (its bound is the binding one), and a hot cell derates the pack.
CC-CV at pack level (the CC-CV baseline's law, :class:`~cosim.control.cccv.CCCVCharger`)
    CC at ``c_rate`` x 1C per cell (``n_parallel`` x that for the pack) until a cell's
    bound binds (CV); the charge ends when the mean SOC estimate reaches ``soc_target``,
    or in CV when the bound without its trend part falls below the cut-off (C/20 per
    cell).
Passive balancing (bleed resistors, per cell)
    A series position (a parallel group: its cells cannot be told apart electrically)
    is bled while its SOC estimate (mean over the group) exceeds the lowest group's by
    more than ``balance_band``; the bleed switches of all its cells close. Default band:
    the SOC one bleed current moves in ``BAND_PERIODS`` control periods,
    ``theta_nominal * V_max/R_bleed * dt * BAND_PERIODS`` (a switching hysteresis in the
    units of the actuator; the SOC estimates of cells in one string share the current
    measurement, so their differences are far more precise than their levels). Balancing
    runs while charging in Mode 1 and stops in Mode 2.
Fault location and Mode 2
    Every cell's observer runs with the single-cell design (L_T, tau, f_th = 2 W). The
    first cell whose f_hat exceeds f_th is the faulty one (``fault_cell``, 0-based; -1
    none); the decision maker latches Mode 2. Algorithm 1 then acts on that cell: its
    coolant command is the pack's, and its discharge current (a cell current) is turned
    into the pack current through the split as above, limited by every cell's V_min bound.

Inputs: ``I`` [A] (the applied pack current: connect the block's own ``I_cmd``, the
master delivers the previous tick's), ``V_t`` [V], ``T`` [K], ``I_cell`` [A] (per cell:
the measured branch currents; in a series pack the pack current plus the bleed current).
Outputs: ``I_cmd`` [A], ``T_inf_cmd`` [K], ``mode`` (1, 2), ``phase`` (0 CC, 1 CV,
2 done), ``fault_cell`` (-1 or the cell located), ``bleed`` [1], ``f_hat`` [W] and
``SOC_hat`` [1] (per cell).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from ..blocks import Block
from ..control.cccv import PHASE_CC, PHASE_CV, PHASE_DONE
from ..control.cellmodel import DEFAULT_MODEL, CellModel
from ..control.decision import MODE_CHARGE, DecisionMaker
from ..control.fault_tolerant import FaultTolerantController
from ..control.limits import CurrentLimiter
from ..estimation.ekf import StateEstimator
from ..estimation.fault_observer import SlidingModeFaultObserver
from .arrangement import PackArrangement

__all__ = ["PackCharger", "BAND_PERIODS"]

#: balancing hysteresis, in control periods of full bleed current (module docstring)
BAND_PERIODS = 60.0


class PackCharger(Block):
    """CC-CV pack charger with per-cell estimation, limits, balancing and fault location
    (module docstring).

    Parameters
    ----------
    arrangement : "4p24s" or a :class:`PackArrangement`.
    model : the controller's cell model (every cell is designed from it).
    c_rate : constant current per cell [C].   soc_target : end of charge (mean SOC_hat).
    cutoff_c_rate : CV cut-off per cell [C].   balance : bleed the high cells.
    R_bleed : the pack's bleed resistor [Ohm].   G_neighbour : the pack's conductance
        between neighbouring cells [W/K] (known to the controller from the pack design).
    f_th : fault threshold [W].   estimator, observer, mode2 : keyword dicts for the
        components' constructors.
    """

    feedthrough = ("V_t", "T", "I_cell")

    def __init__(self, name: str = "charger", arrangement: str | PackArrangement = "1p12s",
                 model: CellModel = DEFAULT_MODEL, period: float = 1.0, c_rate: float = 1.0,
                 soc_target: float = 0.95, cutoff_c_rate: float = 0.05, balance: bool = True,
                 R_bleed: float = 33.0, G_neighbour: float = 0.0,
                 balance_band: float | None = None, f_th: float = 2.0,
                 estimator: dict | None = None, observer: dict | None = None,
                 mode2: dict | None = None):
        super().__init__(name, period)
        if c_rate <= 0.0:
            raise ValueError(f"PackCharger {name!r}: c_rate must be positive, got {c_rate}")
        if not R_bleed > 0.0:
            raise ValueError(f"PackCharger {name!r}: R_bleed must be positive [Ohm], got {R_bleed}")
        arr = PackArrangement.parse(arrangement)
        self.arr = arr
        N, Np = arr.n_cells, arr.n_parallel
        self.n = N
        self.m = model
        dt = 1.0 if period is None else period
        self.I_cc = -c_rate * model.one_C * Np  # pack current of the CC phase [A]
        self.I_cut = cutoff_c_rate * model.one_C * Np
        self.soc_target = soc_target
        self.balance = balance
        self.G_bleed = 1.0 / R_bleed
        self.G_neighbour = G_neighbour
        self.balance_band = (model.theta0 * model.V_max / R_bleed * dt * BAND_PERIODS
                             if balance_band is None else balance_band)
        self.T_inf_nominal = model.T_ambient
        self.estimators = [StateEstimator(f"est[{k}]", model=model, period=period,
                                          **(estimator or {})) for k in range(N)]
        self.limiters = [CurrentLimiter(model, dt=dt) for _ in range(N)]
        self.observers = [SlidingModeFaultObserver(f"obs[{k}]", model=model, period=period,
                                                   f_th=f_th, **(observer or {}))
                          for k in range(N)]
        self.decision = DecisionMaker(f_th=f_th, period=period)
        mode2_kw = dict(f_th=f_th)
        mode2_kw.update(mode2 or {})
        self.mode2 = FaultTolerantController(model=model, period=period, **mode2_kw)
        self.neighbours = [tuple(arr.neighbours(k)) for k in range(N)]
        self.inputs = ("I", "V_t", "T", "I_cell")
        self.outputs = ("I_cmd", "T_inf_cmd", "mode", "phase", "fault_cell", "bleed", "f_hat",
                        "SOC_hat")
        per_cell = ("V_t", "T", "I_cell", "bleed", "f_hat", "SOC_hat")
        self.port_shapes = {p: ((N,) if p in per_cell else ()) for p in self.inputs + self.outputs}
        self.port_sizes = {p: (N if p in per_cell else 1) for p in self.inputs + self.outputs}
        self.units = {"I": "A", "V_t": "V", "T": "K", "I_cell": "A", "I_cmd": "A",
                      "T_inf_cmd": "K", "mode": "1", "phase": "1", "fault_cell": "1",
                      "bleed": "1", "f_hat": "W", "SOC_hat": "1"}
        self.reset()

    # ---- state -------------------------------------------------------------------------
    def reset(self) -> None:
        N = self.n
        self.phase = PHASE_CC
        self.fault_cell = -1
        self.t_located = math.nan
        self.bleed = [0.0] * N
        self.slope = [1.0] * N  # dI_cell[k]/dI of the split at the last tick
        self.decision.reset()
        self.mode2.reset()
        for lim in self.limiters:
            lim.reset()

    def start(self, t0: float, u: Sequence[float]):
        self.reset()
        N = self.n
        known = u is not None and len(u) >= 1 + 3 * N and all(math.isfinite(x) for x in u)
        for k in range(N):
            self.estimators[k].start(t0, None)  # SOC from the first measured voltage
            o = self.observers[k]
            o.start(t0, (0.0, 0.0, u[1 + N + k] if known else self.m.T_ambient))
            if not known:
                o.T_hat = math.nan  # from the first measured temperature (advance)
        soc = [e.soc if e.soc == e.soc else 0.0 for e in self.estimators]
        return self._outputs(0.0, self.T_inf_nominal, MODE_CHARGE, [0.0] * N, soc)

    def _outputs(self, I_cmd, T_inf, mode, f_hat, soc):
        return [I_cmd, T_inf, mode, self.phase, float(self.fault_cell), *self.bleed, *f_hat, *soc]

    # ---- one tick ----------------------------------------------------------------------
    def step(self, t: float, dt: float, u: Sequence[float]):
        N = self.n
        Np = self.arr.n_parallel
        I = u[0]
        V = u[1:1 + N]
        T = u[1 + N:1 + 2 * N]
        Ic = u[1 + 2 * N:1 + 3 * N]
        if not all(math.isfinite(x) for x in u):
            bad = [i for i, x in enumerate(u) if not math.isfinite(x)]
            raise ValueError(f"PackCharger {self.name!r}: non-finite measurement at t = {t} s "
                             f"(input slots {bad[:5]}: I, V_t[0..{N - 1}], T[...], I_cell[...])")
        ests, lims, obs = self.estimators, self.limiters, self.observers
        soc = [0.0] * N
        vc = [0.0] * N
        th = [0.0] * N
        R = [0.0] * N
        for k in range(N):
            e = ests[k]
            e.update(dt, Ic[k], V[k])
            soc[k], vc[k], th[k], R[k] = e.soc, e.v_c, e.theta, e.R
        # split slopes dI_cell/dI from R_hat and the bleed switches in force
        slope = self.slope
        Gb = self.G_bleed
        for g in range(self.arr.n_series):
            k0 = g * Np
            Gs = 0.0
            gb = 0.0
            for k in range(k0, k0 + Np):
                Gs += 1.0 / R[k]
                gb += self.bleed[k] * Gb
            for k in range(k0, k0 + Np):
                slope[k] = (1.0 / R[k]) / (Gs + gb) if (Np > 1 or gb > 0.0) else 1.0
        f_hat = [o.f_hat for o in obs]
        worst = max(range(N), key=f_hat.__getitem__)
        mode = self.decision.decide(t, f_hat[worst])
        if mode != MODE_CHARGE and self.fault_cell < 0:
            self.fault_cell = worst
            self.t_located = t
        if mode == MODE_CHARGE:
            I_cmd = self._charge(I, V, T, Ic, soc, vc, th, R, slope)
            T_inf = self.T_inf_nominal
            if self.balance and self.phase != PHASE_DONE:
                self._balance(soc)
            else:
                self.bleed = [0.0] * N
        else:
            self.bleed = [0.0] * N
            I_cmd, T_inf = self._fault_tolerant(I, V, T, Ic, soc, vc, th, R, slope, f_hat)
        # observers over [t, t + dt) with the commands just decided (as the single stack)
        Gn = self.G_neighbour
        nb = self.neighbours
        dI = I_cmd - I
        for k in range(N):
            Ik = Ic[k] + slope[k] * dI
            q = 0.0
            if Gn != 0.0:
                Tk = T[k]
                for n in nb[k]:
                    q += Gn * (T[n] - Tk)
            obs[k].advance(dt, Ik, V[k], T[k], T_inf, soc[k], (Ik - Ic[k]) * R[k], q)
        return self._outputs(I_cmd, T_inf, mode, f_hat, soc)

    def _charge(self, I, V, T, Ic, soc, vc, th, R, slope) -> float:
        """Pack current of CC-CV: the weakest cell's bound (module docstring)."""
        lims = self.limiters
        N = self.n
        if self.phase == PHASE_DONE:
            for k in range(N):  # keep the bounds' measured history current
                lims[k].charge_bound(Ic[k], V[k], T[k], soc[k], vc[k], th[k], R[k])
            return 0.0
        lo = -math.inf
        hold = -math.inf
        for k in range(N):
            lim = lims[k]
            lo_k = lim.charge_bound(Ic[k], V[k], T[k], soc[k], vc[k], th[k], R[k])
            s = slope[k]
            b = I + (lo_k - Ic[k]) / s
            if b > lo:
                lo = b
            h = I + (lim.i_hold - Ic[k]) / s
            if h > hold:
                hold = h
        if sum(soc) / N >= self.soc_target:
            self.phase = PHASE_DONE
            return 0.0
        lo = lo if lo < 0.0 else 0.0
        hold = hold if hold < 0.0 else 0.0
        cmd = self.I_cc if self.I_cc > lo else lo
        if self.phase == PHASE_CC and lo > self.I_cc:
            self.phase = PHASE_CV
        if self.phase == PHASE_CV and -(hold if hold > self.I_cc else self.I_cc) < self.I_cut:
            self.phase = PHASE_DONE
            return 0.0
        return cmd

    def _balance(self, soc) -> None:
        """Bleed every group whose SOC estimate exceeds the lowest group's by the band."""
        Np = self.arr.n_parallel
        G = self.arr.n_series
        sg = [sum(soc[g * Np:(g + 1) * Np]) / Np for g in range(G)]
        low = min(sg)
        band = self.balance_band
        bleed = self.bleed
        for g in range(G):
            on = bleed[g * Np] > 0.0
            # hysteresis: switch on above the band, off when back at the lowest group
            on = sg[g] - low > (0.0 if on else band)
            for k in range(g * Np, (g + 1) * Np):
                bleed[k] = 1.0 if on else 0.0

    def _fault_tolerant(self, I, V, T, Ic, soc, vc, th, R, slope, f_hat):
        """Algorithm 1 on the located cell; its cell current through the split, within
        every cell's V_min bound."""
        k = self.fault_cell
        I_k, T_inf = self.mode2.command(Ic[k], V[k], T[k], soc[k], vc[k], th[k], R[k], f_hat[k])
        I_cmd = I + (I_k - Ic[k]) / slope[k] if I_k > 0.0 else 0.0
        for j in range(self.n):
            hi = self.limiters[j].discharge_bound(Ic[j], V[j], soc[j], vc[j], th[j], R[j])
            b = I + (hi - Ic[j]) / slope[j]
            if b < I_cmd:
                I_cmd = b
        return (I_cmd if I_cmd > 0.0 else 0.0), T_inf
