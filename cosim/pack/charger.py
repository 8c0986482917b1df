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

Many channels, one current
    The pack current is the least of the cells' bounds, so a false positive of any one
    channel's measured-trend bound (:class:`~cosim.control.limits.TrendBound`: an
    approach beyond 2 standard deviations of the voltage noise, 2.3 % of the periods for
    one cell) throttles the pack, n times as often for n independent voltage
    measurements (the parallel groups). The cells' limiters are therefore the single-cell
    law designed for the noise ``trend_sigma(sigma_V, n_series)`` (Sidak-corrected: the
    pack's false-positive rate is the single cell's; sigma_V itself for one group), or a
    noisy CV phase of a long string stalls at a small current below V_max.
Measurements
    ``V_t[k]``: a parallel group has one voltage (its cells share their terminals);
    ``I_cell[k]``: the branch currents (a current sensor per branch, as the pack FMU
    outputs them; for one cell per group this is the pack current plus the bleed current
    the charger commanded). Thresholds (f_th, L_T, tau, the voltage margin, the
    derating band) are the single-cell design's, for the same sensors.

Inputs: ``I`` [A] (the applied pack current: connect the block's own ``I_cmd``, the
master delivers the previous tick's), ``V_t`` [V], ``T`` [K], ``I_cell`` [A] (per cell:
the measured branch currents; in a series pack the pack current plus the bleed current).
Outputs: ``I_cmd`` [A], ``T_inf_cmd`` [K], ``mode`` (1, 2), ``phase`` (0 CC, 1 CV,
2 done), ``fault_cell`` (-1 or the cell located), ``bleed`` [1], ``f_hat`` [W] and
``SOC_hat`` [1] (per cell).
"""
from __future__ import annotations

import math

from cosim.blocks import Block
from cosim.compiled import is_compiled
from cosim.control.cellmodel import DEFAULT_MODEL, CellModel
from cosim.control.decision import MODE_CHARGE, DecisionMaker
from cosim.control.fault_tolerant import FaultTolerantController
from cosim.control.limits import SIGMA_V, SIGNIFICANCE, CurrentLimiter
from cosim.estimation.ekf import StateEstimator
from cosim.estimation.fault_observer import SlidingModeFaultObserver
from cosim.pack.arrangement import PackArrangement
from cosim.typed import Typed

__all__ = ["BAND_PERIODS", "PackCharger", "trend_sigma"]

#: balancing hysteresis, in control periods of full bleed current (module docstring)
BAND_PERIODS = 60.0
#: phase codes of the ``phase`` output (those of cosim.control.cccv)
PHASE_CC, PHASE_CV, PHASE_DONE = 0.0, 1.0, 2.0
_INF = float("inf")


def trend_sigma(sigma_V: float, n_channels: int) -> float:
    """The voltage noise [V] the cells' trend bounds are designed for when the pack
    current is the least of ``n_channels`` independent voltage measurements' bounds.

    A single cell's trend bound counts a measured approach as current-driven beyond
    SIGNIFICANCE (2) standard deviations of its noise: a false positive in 2.3 % of the
    periods. The pack takes the smallest of n channels' bounds, so one false positive
    of any channel throttles the pack: n times as often. Keeping the pack's rate at the
    single cell's (Sidak: each channel at 1 - (1 - p)^(1/n)) puts the threshold at z_n
    standard deviations, i.e. the single-cell law with sigma_V * z_n / SIGNIFICANCE
    (1.0 for n = 1; 1.54 for 24 groups)."""
    if n_channels <= 1:
        return sigma_V
    from statistics import NormalDist

    nd = NormalDist()
    p = 1.0 - nd.cdf(SIGNIFICANCE)
    z = nd.inv_cdf((1.0 - p) ** (1.0 / n_channels))
    return sigma_V * z / SIGNIFICANCE


class PackCharger(Typed, Block):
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
    f_th : fault threshold [W].   sigma_V : standard deviation of the voltage
        measurement [V] (module docstring, "Many channels").   estimator, observer,
        mode2 : keyword dicts for the components' constructors.
    """

    feedthrough = ("V_t", "T", "I_cell")

    def __init__(self, name: str = "charger", arrangement: str | PackArrangement = "1p12s",
                 model: CellModel = DEFAULT_MODEL, period: float = 1.0, c_rate: float = 1.0,
                 soc_target: float = 0.95, cutoff_c_rate: float = 0.05, balance: bool = True,
                 R_bleed: float = 33.0, G_neighbour: float = 0.0,
                 balance_band: float | None = None, f_th: float = 2.0,
                 sigma_V: float = SIGMA_V,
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
        self.n_parallel, self.n_series = Np, arr.n_series
        self.estimators = [StateEstimator(f"est[{k}]", model=model, period=period,
                                          **(estimator or {})) for k in range(N)]
        self.sigma_V = sigma_V
        self.sigma_V_trend = trend_sigma(sigma_V, arr.n_series)
        self.limiters = [CurrentLimiter(model, dt=dt, sigma_V=self.sigma_V_trend)
                         for _ in range(N)]
        self.observers = [SlidingModeFaultObserver(f"obs[{k}]", model=model, period=period,
                                                   f_th=f_th, **(observer or {}))
                          for k in range(N)]
        self.decision = DecisionMaker(f_th=f_th, period=period)
        mode2_kw = {"f_th": f_th}
        mode2_kw.update(mode2 or {})
        self.mode2 = FaultTolerantController(model=model, period=period, **mode2_kw)
        # thermal neighbours, flat: cell k's are nb_flat[nb_start[k]:nb_start[k + 1]]
        self.nb_start, self.nb_flat = [0], []
        for k in range(N):
            self.nb_flat += arr.neighbours(k)
            self.nb_start.append(len(self.nb_flat))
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

    def start(self, t0, u):
        self.reset()
        N = self.n
        known = u is not None and len(u) >= 1 + 3 * N and all(math.isfinite(x) for x in u)
        for k in range(N):
            self.estimators[k].start(t0, None)  # SOC from the first measured voltage
            o = self.observers[k]
            o.start(t0, (0.0, 0.0, u[1 + N + k] if known else self.m.T_ambient))
            if not known:
                o.T_hat = math.nan  # from the first measured temperature (advance)
        return ([0.0, self.T_inf_nominal, MODE_CHARGE, self.phase, -1.0] + [0.0] * (2 * N)
                + [self.m.soc_from_ocv(0.5 * (self.m.V_min + self.m.V_max))] * N)

    @property
    def compiled(self) -> bool:
        """True if the pack charger runs compiled (:mod:`cosim.compiled`)."""
        return is_compiled(PackCharger)

    # ---- one tick ----------------------------------------------------------------------
    def step(self, t, dt, u):
        N = self.n
        Np = self.n_parallel
        I = u[0]
        for k in range(3 * N + 1):
            x = u[k]
            if x != x or x - x != 0.0:
                self._refuse(t, u)
        ests, obs = self.estimators, self.observers
        # 1. every cell's estimator on its branch current and voltage
        for k in range(N):
            e = ests[k]
            e.update(dt, u[1 + 2 * N + k], u[1 + k])
        # 2. split slopes dI_cell/dI from R_hat and the bleed switches in force
        slope, bleed = self.slope, self.bleed
        Gb = self.G_bleed
        for g in range(self.n_series):
            k0 = g * Np
            Gs = 0.0
            gb = 0.0
            for k in range(k0, k0 + Np):
                e = ests[k]
                Gs += 1.0 / e.R
                b = bleed[k]
                gb += b * Gb
            for k in range(k0, k0 + Np):
                e = ests[k]
                slope[k] = (1.0 / e.R) / (Gs + gb) if (Np > 1 or gb > 0.0) else 1.0
        # 3. decision on the largest fault estimate; the first cell above f_th is located
        worst = 0
        f_max = -_INF
        for k in range(N):
            o = obs[k]
            if o.f_hat > f_max:
                f_max = o.f_hat
                worst = k
        mode = self.decision.decide(t, f_max)
        if mode != MODE_CHARGE and self.fault_cell < 0:
            self.fault_cell = worst
            self.t_located = t
        if mode == MODE_CHARGE:
            I_cmd = self._charge(I, u)
            T_inf = self.T_inf_nominal
            if self.balance and self.phase != PHASE_DONE:
                self._balance()
            else:
                for k in range(N):
                    bleed[k] = 0.0
        else:
            for k in range(N):
                bleed[k] = 0.0
            I_cmd, T_inf = self._fault_tolerant(I, u)
        # 4. observers over [t, t + dt) with the commands just decided (as the single stack)
        Gn = self.G_neighbour
        nb_start, nb_flat = self.nb_start, self.nb_flat
        dI = I_cmd - I
        out = [I_cmd, T_inf, mode, self.phase, float(self.fault_cell)] + bleed + [0.0] * (2 * N)
        for k in range(N):
            e = ests[k]
            Ic = u[1 + 2 * N + k]
            Tk = u[1 + N + k]
            s = slope[k]
            Ik = Ic + s * dI
            q = 0.0
            if Gn != 0.0:
                for j in range(nb_start[k], nb_start[k + 1]):
                    n = nb_flat[j]
                    q += Gn * (u[1 + N + n] - Tk)
            o = obs[k]
            out[5 + N + k] = o.f_hat
            out[5 + 2 * N + k] = e.soc
            o.advance(dt, Ik, u[1 + k], Tk, T_inf, e.soc, (Ik - Ic) * e.R, q)
        return out

    def _refuse(self, t, u):
        N = self.n
        bad = [i for i in range(len(u)) if not math.isfinite(u[i])]
        raise ValueError(f"PackCharger {self.name!r}: non-finite measurement at t = {t} s "
                         f"(input slots {bad[:5]} of I, V_t[0..{N - 1}], T[...], I_cell[...])")

    def _charge(self, I, u):
        """Pack current of CC-CV: the weakest cell's bound (module docstring)."""
        N = self.n
        ests, lims, slope = self.estimators, self.limiters, self.slope
        lo = -_INF
        hold = -_INF
        soc_sum = 0.0
        for k in range(N):
            e = ests[k]
            lim = lims[k]
            Ic = u[1 + 2 * N + k]
            lo_k = lim.charge_bound(Ic, u[1 + k], u[1 + N + k], e.soc, e.v_c, e.theta, e.R)
            s = slope[k]
            b = I + (lo_k - Ic) / s
            if b > lo:
                lo = b
            h = I + (lim.i_hold - Ic) / s
            if h > hold:
                hold = h
            soc_sum += e.soc
        if self.phase == PHASE_DONE:
            return 0.0  # the bounds above keep their measured history current
        if soc_sum / N >= self.soc_target:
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

    def _balance(self):
        """Bleed every group whose SOC estimate exceeds the lowest group's by the band;
        hysteresis: on above the band, off when back at the lowest group."""
        Np = self.n_parallel
        G = self.n_series
        ests, bleed = self.estimators, self.bleed
        sg = [0.0] * G
        low = _INF
        for g in range(G):
            x = 0.0
            for k in range(g * Np, (g + 1) * Np):
                e = ests[k]
                x += e.soc
            x = x / Np
            sg[g] = x
            if x < low:
                low = x
        band = self.balance_band
        for g in range(G):
            b = bleed[g * Np]
            x = sg[g]
            on = x - low > (0.0 if b > 0.0 else band)
            for k in range(g * Np, (g + 1) * Np):
                bleed[k] = 1.0 if on else 0.0

    def _fault_tolerant(self, I, u):
        """Algorithm 1 on the located cell; its cell current through the split, within
        every cell's V_min bound."""
        N = self.n
        ests, lims, slope = self.estimators, self.limiters, self.slope
        k = self.fault_cell
        e = ests[k]
        o = self.observers[k]
        Ic = u[1 + 2 * N + k]
        I_k, T_inf = self.mode2.command(Ic, u[1 + k], u[1 + N + k], e.soc, e.v_c, e.theta,
                                        e.R, o.f_hat)
        s = slope[k]
        I_cmd = I + (I_k - Ic) / s if I_k > 0.0 else 0.0
        for j in range(N):
            e = ests[j]
            lim = lims[j]
            Ic = u[1 + 2 * N + j]
            hi = lim.discharge_bound(Ic, u[1 + j], e.soc, e.v_c, e.theta, e.R)
            s = slope[j]
            b = I + (hi - Ic) / s
            if b < I_cmd:
                I_cmd = b
        return (I_cmd if I_cmd > 0.0 else 0.0), T_inf
