"""Fits of the cell-lab experiments (:mod:`cosim.identification.experiments`) to the
controller's cell model (:mod:`cosim.cell`): capacity, pseudo-OCV table, series
resistance and RC pair(s), heat capacity and cooling conductance, entropic coefficient.

All inputs are canonical (I > 0 discharge, V, K, W, s). Each fit returns its values and
a residual, so the cell file and the report can say how well the model describes the
plant.

Notation: Q capacity [C]; R0 series resistance [Ohm]; R_k, tau_k RC pairs [Ohm], [s];
mCp heat capacity [J/K]; hA cooling conductance [W/K]; mu = dOCV/dT [V/K].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

__all__ = ["OcvFit", "PulseFit", "RcFit", "ThermalFit", "HysteresisFit", "pseudo_ocv", "pulse_r0",
           "fit_rc", "fit_rc_hysteresis", "fit_hysteresis", "hysteresis_response", "fit_thermal",
           "joule_heat", "ocv_inverse"]


# ---- capacity and pseudo-OCV -------------------------------------------------------------
@dataclass
class OcvFit:
    """Pseudo-OCV from a low-rate charge and discharge between the voltage limits.

    ``soc``/``ocv``: the table (even grid, SOC 0 = empty at V_min, 1 = full at V_max);
    ``Q_dis``/``Q_ch``: charge of the low-rate discharge / charge [C] (CC + CV);
    ``half_gap``: (V_charge - V_discharge)/2 on the grid [V] (the low-rate overpotential);
    curves for the figure: ``soc_ch, V_ch, soc_dis, V_dis``.
    """

    soc: np.ndarray
    ocv: np.ndarray
    Q_dis: float
    Q_ch: float
    half_gap: np.ndarray
    soc_ch: np.ndarray
    V_ch: np.ndarray
    soc_dis: np.ndarray
    V_dis: np.ndarray
    notes: list[str] = field(default_factory=list)
    #: uncertainty of the table [V]: RMS deviation of the half gap from its median over SOC
    #: 0.05-0.95 - the part of the low-rate charge/discharge difference that a constant
    #: resistance does not explain (hysteresis, SOC-dependent polarisation), i.e. how far
    #: the mean of the two curves may be from the rest voltage
    error_V: float = 0.0

    @property
    def capacity_C(self) -> float:
        """Charge of the low-rate CC-CV charge from empty (CV at V_min) to full (CV at V_max)."""
        return self.Q_ch


def _cc_curve(run, cc: str, cv: str, Q: float, from_full: bool):
    """SOC (coulomb counted) and V of the CC part of a low-rate sweep. A charge starts at
    empty (SOC 0); a discharge is anchored at its own end, the empty state after its CV
    phase (so that an overcharge before it does not shift its SOC axis)."""
    a, b = run.span(cc)
    _, e = run.span(cv)
    # V[k] is measured after the current of step k-1: pair V[k] with the charge up to k
    I = run.I
    q = np.concatenate([[0.0], np.cumsum(I[a:e] * run.step_s)])  # charge out since a [C]
    V = run.V[a:e + 1]
    soc = ((q[-1] - q) / Q) if from_full else (-q / Q)
    n_cc = b - a
    return soc[1:n_cc + 1], V[1:n_cc + 1]


def pseudo_ocv(run, V_min: float, V_max: float, n_grid: int = 101) -> OcvFit:
    """Pseudo-OCV table from the low-rate phases "slow_dis_cc/cv" (from full to empty) and
    "slow_ch_cc/cv" (from that empty state to full) of the slow experiment. The capacity is
    the charge of the low-rate CC-CV charge: between the two CV ends (empty at V_min,
    full at V_max) of the low-rate sweeps.

    On the grid, OCV = (V_ch + V_dis)/2 where both CC curves exist; towards the ends,
    where one curve is in its CV phase, the other curve minus/plus the nearest measured
    half gap. The end points are the limits by definition of the SOC window.
    """
    Q_dis = run.charge_C("slow_dis_cc") + run.charge_C("slow_dis_cv")
    Q_ch = -(run.charge_C("slow_ch_cc") + run.charge_C("slow_ch_cv"))
    notes = []
    if Q_dis <= 0 or Q_ch <= 0:
        raise ValueError(f"the low-rate sweeps moved no charge (discharge {Q_dis:.4g} C, charge "
                         f"{Q_ch:.4g} C)")
    s_dis, V_dis = _cc_curve(run, "slow_dis_cc", "slow_dis_cv", Q_ch, True)
    s_ch, V_ch = _cc_curve(run, "slow_ch_cc", "slow_ch_cv", Q_ch, False)
    if abs(Q_dis / Q_ch - 1.0) > 0.002:
        notes.append(f"the low-rate discharge moved {Q_dis:.6g} C, the charge after it {Q_ch:.6g} C "
                     f"({(Q_dis / Q_ch - 1) * 100:+.2f} %): the discharge started from another state "
                     f"(e.g. overcharged by the coarse cycle); the capacity is the charge's")
    grid = np.linspace(0.0, 1.0, n_grid)
    o_dis, o_ch = np.argsort(s_dis), np.argsort(s_ch)
    vd = np.interp(grid, s_dis[o_dis], V_dis[o_dis], left=np.nan, right=np.nan)
    vc = np.interp(grid, s_ch[o_ch], V_ch[o_ch], left=np.nan, right=np.nan)
    both = np.isfinite(vd) & np.isfinite(vc)
    if both.sum() < 3:
        raise ValueError("the low-rate charge and discharge curves do not overlap in SOC")
    gap = np.full(n_grid, np.nan)
    gap[both] = 0.5 * (vc[both] - vd[both])
    k_both = np.flatnonzero(both)
    gap_f = np.interp(np.arange(n_grid), k_both, gap[k_both])  # nearest-end extension
    ocv = np.where(both, 0.5 * (vc + vd), np.where(np.isfinite(vc), vc - gap_f, vd + gap_f))
    ocv[0], ocv[-1] = V_min, V_max
    if np.any(~np.isfinite(ocv)):
        raise ValueError("pseudo-OCV: SOC points covered by neither curve")
    dips = np.diff(ocv) <= 0.0
    if np.any(dips):
        # the estimator inverts the table: it must increase strictly (cosim.cell.load_cell)
        notes.append(f"the pseudo-OCV does not increase at {int(dips.sum())} grid step(s) (largest "
                     f"dip {max(0.0, -np.diff(ocv).min()) * 1e3:.3f} mV): made strictly increasing "
                     f"(running maximum + 1 uV per step)")
        ocv = np.maximum.accumulate(ocv)
        for k in range(1, n_grid):
            ocv[k] = max(ocv[k], ocv[k - 1] + 1e-6)
        if ocv[-1] > V_max + 1e-3:
            notes.append(f"after that the top of the table is {ocv[-1]:.4f} V, above V_max")
    m = (grid >= 0.05) & (grid <= 0.95) & both
    dev = gap[m] - np.median(gap[m]) if m.any() else np.zeros(1)
    err = float(np.sqrt(np.mean(dev ** 2)))
    return OcvFit(grid, ocv, Q_dis, Q_ch, gap_f, s_ch, V_ch, s_dis, V_dis, notes, err)


def ocv_inverse(soc: np.ndarray, ocv: np.ndarray, V: float) -> float:
    """SOC of a rest voltage V on a (made monotonic) OCV table."""
    mono = np.maximum.accumulate(ocv)
    mono = mono + np.arange(len(mono)) * 1e-9  # strictly increasing for interp
    return float(np.interp(V, mono, soc))


# ---- pulses: R0, RC pairs ------------------------------------------------------------------
@dataclass
class PulseFit:
    """One current pulse from rest: ``soc0`` (from the rest voltage on the OCV table),
    ``T_K``, ``I`` [A] (canonical), ``R0`` [Ohm] (1 s resistance); ``t, eta`` the measured
    overpotential [s], [V] (rest-relative, OCV change removed) and ``I_seq`` the applied
    current over each step (for refits)."""

    label: str
    soc0: float
    T_K: float
    I: float
    R0: float
    t: np.ndarray
    eta: np.ndarray
    I_seq: np.ndarray
    step_s: float


def pulse_r0(run, soc_tab, ocv_tab, Q: float, label: str = "", soc0: float | None = None) -> PulseFit:
    """R0 = (V(1 s) - V(0) - dOCV) / (-I) of the "pulse" phase of ``run`` (1 s steps), with
    the overpotential eta(t) = V_rest + OCV(SOC(t)) - OCV(SOC0) - V(t) for the RC fits.
    ``soc0``: the SOC at the pulse (as set or positioned); None: from the rest voltage on
    the OCV table (imprecise on a flat OCV plateau)."""
    a, b = run.span("pulse")
    _, e = run.span("relax")
    h = run.step_s
    V_rest = float(run.V[a])
    I_p = float(run.I[a])
    if I_p == 0.0:
        raise ValueError(f"pulse {label}: no current was applied")
    if soc0 is None:
        soc0 = ocv_inverse(soc_tab, ocv_tab, V_rest)
    I_seq = run.I[a:e]  # current over [t_k, t_k + h), k = a .. e-1
    soc = soc0 - np.concatenate([[0.0], np.cumsum(I_seq * h)]) / Q
    V = run.V[a:e + 1]
    base = V_rest + np.interp(soc, soc_tab, ocv_tab) - np.interp(soc0, soc_tab, ocv_tab)
    eta = base - V  # > 0 for a discharge
    R0 = float(eta[1] / I_p)
    return PulseFit(label, soc0, float(run.T[a]), I_p, R0, np.arange(len(V)) * h, eta, I_seq, h)


@dataclass
class RcFit:
    """Best fit of n RC pairs (R0 of each pulse fixed): ``R`` [Ohm], ``tau`` [s] (same for
    all pulses), ``rms_V`` residual RMS [V], ``n_samples``; with a hysteresis term
    (:func:`fit_rc_hysteresis`) also its rate ``hyst_gamma`` [1] and the hysteresis
    voltage change of each pulse ``hyst_amp_V`` [V] (None / () without)."""

    R: tuple[float, ...]
    tau: tuple[float, ...]
    rms_V: float
    n_samples: int
    hyst_gamma: float | None = None
    hyst_amp_V: tuple[float, ...] = ()

    @property
    def C(self) -> tuple[float, ...]:
        return tuple(t / r if r > 0 else math.inf for r, t in zip(self.R, self.tau))


def _unit_response(I_seq, h, tau):
    """x[k] (k = 0..N) of x' = (I - x)/tau, zero-order hold of I over each step, x[0] = 0."""
    a = math.exp(-h / tau)
    x = np.empty(len(I_seq) + 1)
    x[0] = 0.0
    acc = 0.0
    for k, i in enumerate(I_seq):
        acc = a * acc + (1.0 - a) * i
        x[k + 1] = acc
    return x


def _design(pulses, taus):
    rows, ys = [], []
    for p in pulses:
        cols = [_unit_response(p.I_seq, p.step_s, tau)[1:] for tau in taus]
        y = p.eta[1:] - p.R0 * p.I_seq  # eta[k] after the step with I_seq[k-1]
        rows.append(np.column_stack(cols))
        ys.append(y)
    return np.vstack(rows), np.concatenate(ys)


def _ls(pulses, taus):
    A, y = _design(pulses, taus)
    R, _ = optimize.nnls(A, y)
    r = y - A @ R
    return R, float(np.sqrt(np.mean(r ** 2))), len(y)


def fit_rc(pulses: list[PulseFit], n_rc: int = 1, tau_range=(2.0, 20000.0)) -> RcFit:
    """Best ``n_rc`` RC pairs common to ``pulses`` (each with its own R0 fixed): the time
    constants by a log grid search refined with Nelder-Mead, the resistances by
    non-negative least squares."""
    lo, hi = math.log(tau_range[0]), math.log(tau_range[1])
    grid = np.linspace(lo, hi, 25)
    best = None
    if n_rc == 1:
        cands = [(g,) for g in grid]
    else:
        cands = [(g1, g2) for i, g1 in enumerate(grid) for g2 in grid[i + 2:]]
    for c in cands:
        _, rms, _ = _ls(pulses, [math.exp(x) for x in c])
        if best is None or rms < best[0]:
            best = (rms, c)

    def obj(lt):
        lt = np.clip(lt, lo, hi)
        return _ls(pulses, [math.exp(x) for x in lt])[1]

    res = optimize.minimize(obj, np.array(best[1]), method="Nelder-Mead",
                            options={"xatol": 1e-3, "fatol": 1e-9, "maxiter": 200})
    taus = [math.exp(x) for x in np.clip(res.x, lo, hi)]
    R, rms, n = _ls(pulses, taus)
    order = np.argsort(taus)
    return RcFit(tuple(float(R[i]) for i in order), tuple(float(taus[i]) for i in order), rms, n)


# ---- OCV hysteresis -------------------------------------------------------------------------
@dataclass
class HysteresisFit:
    """Rest voltages at one SOC approached from below (after a charge: V_up) and from above
    (after a discharge: V_down), each after a long rest [V]. ``M_V`` = (V_up - V_down)/2:
    the hysteresis voltage (half the gap between the charge and the discharge branch);
    ``drift_V``: the largest change of the voltage over the last ``window_s`` of either rest
    (what the relaxation had left); ``detected``: M_V is above ``floor_V`` and above 3 x the
    drift (a gap that is neither resolution nor unfinished relaxation)."""

    soc: float
    move: float
    V_up: float
    V_down: float
    drift_V: float
    rest_s: float
    window_s: float
    floor_V: float

    @property
    def M_V(self) -> float:
        return 0.5 * (self.V_up - self.V_down)

    @property
    def detected(self) -> bool:
        return self.M_V > self.floor_V and self.M_V > 3.0 * self.drift_V


def fit_hysteresis(run, soc: float, move: float, floor_V: float, window_s: float) -> HysteresisFit:
    """:class:`HysteresisFit` of the rests "rest_up" and "rest_down" of ``run``."""
    drift, ends = 0.0, []
    for ph in ("rest_up", "rest_down"):
        a, b = run.span(ph)
        V = run.V[a:b + 1]  # V[b]: after the last rest step
        k = max(0, len(V) - 1 - int(round(window_s / run.step_s)))
        drift = max(drift, abs(float(V[-1] - V[k])))
        ends.append(float(V[-1]))
    a, b = run.span("rest_up")
    return HysteresisFit(soc, move, ends[0], ends[1], drift, (b - a) * run.step_s, window_s, floor_V)


def hysteresis_response(p: PulseFit, Q: float, gamma: float) -> np.ndarray:
    """Overpotential shape of Plett's one-state hysteresis over pulse ``p`` (samples 1..N):
    h' = -|gamma I / Q| (h + sgn I) moves h exponentially in the charge passed q(t), so the
    rest voltage changes by A (1 - exp(-gamma q / Q)) (A >= 0 the change of M h from the
    pulse's start branch); as overpotential (OCV - V_t) it has the sign of the current.
    (G. L. Plett, Battery Management Systems Vol. I, Sec. 2.7.)"""
    q = np.cumsum(np.abs(p.I_seq)) * p.step_s
    return np.sign(p.I) * -np.expm1(-gamma * q / Q)


def _unit_response_fast(I_seq, h, tau):
    """:func:`_unit_response` (samples 1..N) as a linear filter (same recursion)."""
    from scipy.signal import lfilter

    a = math.exp(-h / tau)
    return lfilter([1.0 - a], [1.0, -a], np.asarray(I_seq, dtype=float))


def fit_rc_hysteresis(pulses: list[PulseFit], Q: float, n_rc: int = 1, tau_range=(2.0, 20000.0),
                      gamma_range=(5.0, 1000.0), gamma: float | None = None) -> RcFit:
    """As :func:`fit_rc`, with a hysteresis term per pulse (:func:`hysteresis_response`,
    its amplitude >= 0 fitted per pulse by the same non-negative least squares: each pulse
    starts from its own branch): the time constants and the hysteresis rate ``gamma`` by a
    log grid search refined with Nelder-Mead, or with ``gamma`` given, only the taus.
    ``Q`` [C] is the identified capacity. The hysteresis change does not relax at rest,
    which an RC pair cannot describe: without this term the fit takes it as a large, slow
    RC pair."""
    lo, hi = math.log(tau_range[0]), math.log(tau_range[1])
    glo, ghi = math.log(gamma_range[0]), math.log(gamma_range[1])
    ys = np.concatenate([p.eta[1:] - p.R0 * p.I_seq for p in pulses])
    rows = np.cumsum([0] + [len(p.I_seq) for p in pulses])
    cache: dict = {}

    def rc_cols(tau):
        key = round(tau, 12)
        if key not in cache:
            cache[key] = np.concatenate([_unit_response_fast(p.I_seq, p.step_s, tau) for p in pulses])
        return cache[key]

    def hyst_cols(g):
        H = np.zeros((rows[-1], len(pulses)))
        for j, p in enumerate(pulses):
            H[rows[j]:rows[j + 1], j] = hysteresis_response(p, Q, g)
        return H

    def solve(taus, g):
        A = np.column_stack([rc_cols(t) for t in taus] + [hyst_cols(g)])
        x, _ = optimize.nnls(A, ys)
        r = ys - A @ x
        return x, float(np.sqrt(np.mean(r ** 2)))

    grid = np.linspace(lo, hi, 25)
    ggrid = [math.log(gamma)] if gamma is not None else list(np.linspace(glo, ghi, 9))
    cands = [(g,) for g in grid] if n_rc == 1 else [(g1, g2) for i, g1 in enumerate(grid) for g2 in grid[i + 2:]]
    best = None
    for c in cands:
        for lg in ggrid:
            _, rms = solve([math.exp(x) for x in c], math.exp(lg))
            if best is None or rms < best[0]:
                best = (rms, c, lg)

    def unpack(v):
        lt = np.clip(v[:n_rc], lo, hi)
        lg = math.log(gamma) if gamma is not None else float(np.clip(v[n_rc], glo, ghi))
        return [math.exp(x) for x in lt], math.exp(lg)

    x0 = np.array(list(best[1]) + ([] if gamma is not None else [best[2]]))
    res = optimize.minimize(lambda v: solve(*unpack(v))[1], x0, method="Nelder-Mead",
                            options={"xatol": 1e-3, "fatol": 1e-9, "maxiter": 300})
    taus, g = unpack(res.x)
    x, rms = solve(taus, g)
    order = np.argsort(taus)
    return RcFit(tuple(float(x[i]) for i in order), tuple(float(taus[i]) for i in order), rms, len(ys),
                 float(g), tuple(float(v) for v in x[n_rc:]))


# ---- thermal ---------------------------------------------------------------------------------
@dataclass
class ThermalFit:
    """Lumped thermal model mCp dT/dt = f - hA (T - T_inf) fitted to the heater and
    coolant steps at rest: ``mCp`` [J/K], ``hA`` [W/K], ``rms_K`` residual, and the data."""

    mCp: float
    hA: float
    rms_K: float
    t: np.ndarray
    T: np.ndarray
    T_model: np.ndarray

    @property
    def tau_s(self) -> float:
        return self.mCp / self.hA


def _thermal_sim(T0, T_inf, f, h, mCp, hA):
    a = math.exp(-h * hA / mCp)
    out = np.empty(len(T_inf) + 1)
    out[0] = T0
    x = T0
    for k in range(len(T_inf)):
        x = a * x + (1.0 - a) * (T_inf[k] + f[k] / hA)
        out[k + 1] = x
    return out


def joule_heat(run, phase: str = "heat") -> np.ndarray:
    """Heat [W] over each step of ``run`` from its current and the measured voltage:
    I_k (V_ref - V_{k+1}) in phase ``phase`` (a charge-neutral square wave from rest, V_ref
    the rest voltage before it: the overpotential times the current, i.e. the irreversible
    heat; the reversible part -I T mu averages out over the symmetric wave), 0 elsewhere."""
    a, b = run.span(phase)
    n = len(run.T) - 1
    q = np.zeros(n)
    V_ref = float(run.V[a])
    k = np.arange(a, min(b, n))
    q[k] = run.I[k] * (V_ref - run.V[k + 1])
    return q


def fit_thermal(run, heat: np.ndarray | None = None) -> ThermalFit:
    """Fit (mCp, hA) to the whole thermal run (output error, exact zero-order-hold
    discretisation of the first-order model with the commanded f - or ``heat`` [W] per
    step, e.g. :func:`joule_heat` - and T_inf)."""
    T = run.T
    h = run.step_s
    n = len(T) - 1
    T_inf = run.T_inf[:n]
    f = run.f[:n] if heat is None else np.asarray(heat, dtype=float)[:n]
    a, b = run.span("heat")
    dT = T[b] - T[a]
    F = float(np.mean(f[a:b])) if b > a else 0.0
    if not (dT > 1e-3):
        raise ValueError(f"the heater ({F:g} W) raised T by {dT:.2e} K only: no thermal response")
    hA0 = F / dT
    # time to 63 % of the heater's rise
    k63 = a + int(np.argmax(T[a:b + 1] - T[a] >= 0.632 * dT))
    tau0 = max((k63 - a) * h, h)

    def resid(p):
        mCp, hA = math.exp(p[0]), math.exp(p[1])
        return _thermal_sim(T[0], T_inf, f, h, mCp, hA) - T

    sol = optimize.least_squares(resid, [math.log(tau0 * hA0), math.log(hA0)], x_scale=1.0,
                                 xtol=1e-12, ftol=1e-12)
    mCp, hA = math.exp(sol.x[0]), math.exp(sol.x[1])
    model = _thermal_sim(T[0], T_inf, f, h, mCp, hA)
    return ThermalFit(mCp, hA, float(np.sqrt(np.mean((model - T) ** 2))), run.t, T, model)
