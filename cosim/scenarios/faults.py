"""Fault studies of Sec. 4.3: ``observer`` (Fig. 8), ``fault-case-1`` (Fig. 9),
``fault-case-2`` (Fig. 10) and ``entropy`` (Fig. 11).

Every run co-simulates the plant FMU with the whole charge-controller stack of Fig. 3
(:class:`~cosim.control.ChargeController`: state estimator, sliding-mode fault observer,
decision maker, Mode 1 LQ charging, Mode 2 fault-tolerant control) through the master.
The controller sees only what a charger measures: ``V_t`` and ``T`` pass through
:class:`SensorNoise` (white Gaussian noise, 1 mV and 0.1 K standard deviation, seeded
numpy Generator) and ``I`` is its own previous command. A thermal fault is a step of the
plant input ``f`` [W] at ``t_fault_s`` (a scheduled event of the master).

Definitions used in the studies
-------------------------------
* **Detection delay**: time of the first tick in Mode 2 minus the fault onset [s].
* **Fault-tolerant control (FTC)**: the stack as designed, Algorithm 1 in Mode 2, with
  the default weights ``DEFAULT_BETAS`` (beta2, beta3) = (10, 1); the paper's weights
  ``PAPER_BETAS`` = (1, 5) are run as a second variant ("paper betas").
* **Uncontrolled** ("no control", Fig. 9d): the same charger with detection disabled
  (f_th = inf): it stays in Mode 1 - the LQ charge goes on (derated to zero by the
  charger's own 42-45 C charging-temperature limit, then to SOC_r) with the nominal
  25 C coolant, then rests at zero current while the fault keeps heating; T approaches
  T_inf + f/hA (82 C for 5 W).
* **"SOC = 0"** of the Case I discharge: a run stops when the plant's SOC reaches
  ``SOC_STOP`` = 0.005 (the plant FMU accepts SOC down to -0.01), or at the time limit.
* **Entropy scenarios** (Fig. 11), after detection and with the Mode 2 coolant law on:
  ``keep_current`` - the charge goes on with the Mode 1 (LQ) current law, as it was;
  ``zero_current`` - I = 0; ``discharge_I_L`` - I = I_L = 0.5C for the whole window.

Notation

==========  ==============================================  =====
symbol      meaning                                         unit
==========  ==============================================  =====
f, f_hat    fault heat, its estimate (Eq. (9))              W
f_th        detection threshold (Sec. 3.1, 2 W)             W
f_lim       large/small fault threshold (Algorithm 1, 4 W)  W
T_hat       observer temperature (Eq. (8))                  K
I_H, I_L    Mode 2 discharge currents (1C, 0.5C)            A
SOC_low     lower SOC of the I_L discharge                  1
==========  ==============================================  =====
"""
from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import plots
from ..blocks import Block
from ..cell import NOMINAL
from ..control import (DEFAULT_BETAS, PAPER_BETAS, ChargeController, FaultTolerantController,
                       GainTable, LQDesign)
from ..control.cellmodel import DEFAULT_MODEL
from ..estimation import SlidingModeFaultObserver
from ..master import Result, System
from .common import plant_block
from .report import PAPER, markdown_table, write_report, write_summary

# --- study constants -------------------------------------------------------------------
SOC_0 = 0.6  # initial SOC of every fault study (Sec. 4.2: SOC_0 = 0.6)
SOC_R = 0.98  # charge target (Sec. 4.2)
T_FAULT_S = 600.0  # fault onset: t = 10 min (Sec. 4.3)
F_CASE_1_W = 5.0  # Case I, f > f_lim
F_CASE_2_W = 3.0  # Case II, f_th < f < f_lim
F_TH_W = 2.0  # detection threshold of Sec. 4.3
F_LIM_W = 4.0  # large/small fault threshold of Sec. 4.3
SIGMA_V_V = 1e-3  # voltage sensor noise [V]
SIGMA_T_K = 0.1  # temperature sensor noise [K]
SOC_STOP = 0.005  # "SOC = 0" of the Case I discharge (plant window: SOC >= -0.01)
SEED = 2024  # sensor-noise seed of the single runs (the threshold study draws its own)
T_SAFE_K = NOMINAL.T_safe_max_K  # 50 C safety limit of Sec. 4.3
POLICIES = ("keep_current", "zero_current", "discharge_I_L")
OBSERVER = SlidingModeFaultObserver()  # the stack's default observer design (L_T, tau, phi)

SIGNALS = ["plant.SOC", "plant.V_t", "plant.T", "plant.I", "plant.T_inf", "plant.f", "plant.V_c",
           "plant.theta", "plant.R", "plant.Q_irreversible", "plant.Q_reversible",
           "plant.Q_fault", "plant.Q_cooling", "sensor.V_t_meas", "sensor.T_meas",
           "charger.I_cmd", "charger.T_inf_cmd", "charger.mode", "charger.f_hat",
           "charger.SOC_hat", "charger.V_c_hat", "charger.theta_hat", "charger.R_hat",
           "charger.T_hat"]


# --- blocks ----------------------------------------------------------------------------
class SensorNoise(Block):
    """Measured V_t and T: the plant's values plus white Gaussian noise.

    Inputs: ``V_t`` [V], ``T`` [K] (true). Outputs: ``V_t_meas`` [V], ``T_meas`` [K].
    ``sigma_V`` [V], ``sigma_T`` [K]: standard deviations; ``seed``: of the numpy
    Generator (normals drawn in chunks of 4096 samples, the same sequence for the same
    seed whatever the run length).
    """

    inputs = ("V_t", "T")
    outputs = ("V_t_meas", "T_meas")
    units = {"V_t": "V", "T": "K", "V_t_meas": "V", "T_meas": "K"}
    feedthrough = True
    parameters = ("sigma_V", "sigma_T")

    def __init__(self, name: str = "sensor", sigma_V: float = SIGMA_V_V,
                 sigma_T: float = SIGMA_T_K, seed: int = SEED, period: float | None = None):
        super().__init__(name, period)
        if sigma_V < 0.0 or sigma_T < 0.0:
            raise ValueError("noise standard deviations must be >= 0")
        self.sigma_V, self.sigma_T = float(sigma_V), float(sigma_T)
        self.seed = seed
        self._rng = None
        self._buf: list = []
        self._k = 0

    def _noise(self):
        if self._k >= len(self._buf):
            self._buf = self._rng.standard_normal((4096, 2)).tolist()
            self._k = 0
        n = self._buf[self._k]
        self._k += 1
        return n

    def start(self, t0, u):
        self._rng = np.random.default_rng(self.seed)
        self._buf, self._k = [], 0
        return (u[0], u[1])

    def step(self, t, dt, u):
        n = self._noise()
        return (u[0] + self.sigma_V * n[0], u[1] + self.sigma_T * n[1])


class ScenarioMode2(FaultTolerantController):
    """Mode 2 with the current branch of Algorithm 1 replaced by a study policy.

    ``policy``: "algorithm1" (unchanged), "keep_current" (the charger's Mode 1 current
    law goes on), "zero_current", "discharge_I_L". The coolant law (B.8)-(B.9) is
    always Algorithm 1's, computed with the current actually commanded.
    """

    def __init__(self, policy: str, charger: "StudyCharger", **kw):
        if policy not in ("algorithm1",) + POLICIES:
            raise ValueError(f"unknown Mode 2 policy {policy!r}")
        super().__init__(**kw)
        self.policy = policy
        self.charger = charger
        self._I_keep = 0.0

    def command(self, I_meas, V_t, T, soc, v_c, theta, R, f_hat):
        if self.policy == "keep_current":
            c = self.charger
            if c.mode1_kind == "lq":
                self._I_keep = c.mode1.command(c._t, I_meas, V_t, T, soc, v_c, theta, R, c._dt)
            else:
                self._I_keep = c.mode1.step(c._t, c._dt, (I_meas, V_t, T, soc))[0]
        return super().command(I_meas, V_t, T, soc, v_c, theta, R, f_hat)

    def current(self, f_hat: float, soc: float) -> float:
        p = self.policy
        if p == "algorithm1":
            return super().current(f_hat, soc)
        if p == "zero_current":
            return 0.0
        if p == "discharge_I_L":
            return self.I_L
        return self._I_keep


class StudyCharger(ChargeController):
    """The :class:`ChargeController` stack with its estimates as extra outputs and a
    selectable Mode 2 current policy (see :class:`ScenarioMode2`).

    Extra outputs: ``SOC_hat`` [1], ``V_c_hat`` [V], ``theta_hat`` [1/C], ``R_hat``
    [Ohm] (estimator, at t) and ``T_hat`` [K] (observer, at t, i.e. before it advances).
    ``betas``: (beta2, beta3) of Mode 2; ``f_hat0``: initial fault estimate [W] (to show
    convergence from a wrong start; the observer's own start is 0).
    """

    outputs = ChargeController.outputs + ("SOC_hat", "V_c_hat", "theta_hat", "R_hat", "T_hat")
    units = dict(ChargeController.units, SOC_hat="1", V_c_hat="V", theta_hat="1/C",
                 R_hat="Ohm", T_hat="K")

    def __init__(self, name: str = "charger", *, policy: str = "algorithm1",
                 betas: Sequence[float] = DEFAULT_BETAS, f_hat0: float = 0.0,
                 f_th: float = F_TH_W, mode2: dict | None = None, **kw):
        super().__init__(name, f_th=f_th, **kw)
        mode2_kw = dict(f_th=f_th, f_lim=F_LIM_W, beta2=float(betas[0]), beta3=float(betas[1]))
        mode2_kw.update(mode2 or {})
        self.mode2 = ScenarioMode2(policy, self, model=self.m, period=self.period, **mode2_kw)
        self.policy = policy
        self.f_hat0 = float(f_hat0)
        self._t, self._dt = 0.0, 1.0
        e = self.estimator
        self.initial_outputs = self.initial_outputs + (
            0.5 if e.soc_init is None else e.soc_init, e.v_c0, e.theta_init, e.R_init, math.nan)

    def start(self, t0, u):
        super().start(t0, u)
        self.observer.f_hat = self.f_hat0
        e, o = self.estimator, self.observer
        soc = e.soc if e.soc == e.soc else self.initial_outputs[4]
        return self.initial_outputs[:4] + (soc, e.v_c, e.theta, e.R, o.T_hat)

    def step(self, t, dt, u):
        self._t, self._dt = t, dt
        T_hat = self.observer.T_hat
        if T_hat != T_hat:  # not yet started from a measurement
            T_hat = u[2] + self.observer.T_hat_offset
        y = super().step(t, dt, u)
        e = self.estimator
        return (y[0], y[1], y[2], y[3], e.soc, e.v_c, e.theta, e.R, T_hat)


@lru_cache(maxsize=1)
def gain_table() -> GainTable:
    """The Mode 1 LQ gain table, built once per process (~1 s) and shared by all runs."""
    return GainTable(LQDesign(DEFAULT_MODEL))


# --- one run ---------------------------------------------------------------------------
def build_system(*, soc0: float = SOC_0, fault_W: float = 0.0, t_fault_s: float = T_FAULT_S,
                 seed: int = SEED, noise: bool = True, plant_start: dict | None = None,
                 theta: float | None = None, R: float | None = None,
                 soc_stop: float | None = SOC_STOP, signals: Sequence[str] | None = SIGNALS,
                 fmu: Path | str | None = None, **charger_kw) -> System:
    """Plant FMU -> sensor noise -> :class:`StudyCharger` -> plant, with a fault step.

    ``charger_kw`` go to :class:`StudyCharger` (``policy``, ``betas``, ``f_th``,
    ``estimator``, ``observer``, ``soc_r``, ...); ``plant_start`` are extra start values
    of the plant FMU (e.g. ``{"h": ...}``); ``theta``/``R`` the plant's true values;
    ``fmu`` the plant FMU file (default the project's FMI 2.0 build).
    """
    system = System(1.0)
    system.add(plant_block(soc0, theta=theta, R=R, extra_start=plant_start,
                           fmu=None if fmu is None else Path(fmu)))
    system.add(SensorNoise("sensor", SIGMA_V_V if noise else 0.0, SIGMA_T_K if noise else 0.0,
                           seed=seed))
    charger_kw.setdefault("table", gain_table())
    charger_kw.setdefault("soc_r", SOC_R)
    system.add(StudyCharger("charger", **charger_kw))
    system.connect("plant.V_t", "sensor.V_t")
    system.connect("plant.T", "sensor.T")
    system.connect("sensor.V_t_meas", "charger.V_t")
    system.connect("sensor.T_meas", "charger.T")
    system.connect("charger.I_cmd", "charger.I")  # measured I = previous command
    system.connect("charger.I_cmd", "plant.I")
    system.connect("charger.T_inf_cmd", "plant.T_inf")
    if fault_W:
        system.at(t_fault_s, "plant.f", float(fault_W))
    if soc_stop is not None:
        system.stop_when("plant.SOC", "<=", soc_stop, name="SOC = 0 (discharged)")
    if signals is not None:
        system.record(list(signals))
    return system


def simulate(t_end_s: float, out: Path | None = None, label: str | None = None, **kw) -> Result:
    """Build (see :func:`build_system`) and run to ``t_end_s``; CSV ``out/label.csv``."""
    system = build_system(**kw)
    output = None if out is None or label is None else Path(out) / f"{label}.csv"
    return system.run(t_end_s, output=output)


# --- measures --------------------------------------------------------------------------
def detection_time(r: Result) -> float:
    """Time [s] of the first tick in Mode 2 (NaN if none)."""
    k = np.nonzero(r["charger.mode"] >= 2.0)[0]
    return float(r.time[k[0]]) if len(k) else math.nan


def first_time(t: np.ndarray, mask: np.ndarray) -> float:
    k = np.nonzero(mask)[0]
    return float(t[k[0]]) if len(k) else math.nan


def settle_time(t: np.ndarray, err: np.ndarray, tol: float, t_from: float = -math.inf) -> float:
    """Time [s] after which |err| <= tol for good (from ``t_from`` on); NaN if never."""
    m = t >= t_from
    tt, bad = t[m], np.abs(err[m]) > tol
    if not len(tt) or bad[-1]:
        return math.nan
    k = np.nonzero(bad)[0]
    return float(tt[0]) if not len(k) else float(tt[k[-1] + 1])


def _at(r: Result, name: str, t: float) -> float:
    if not math.isfinite(t):
        return math.nan
    return float(np.interp(t, r.time, r[name]))


def _degc(T_K: float) -> float:
    return T_K - plots.KELVIN_OFFSET


def _fmt(x, nd=1):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _integral(r: Result, name: str, t_from: float) -> float:
    """Integral [J] of a heat signal [W] from ``t_from`` to the end (1 s samples)."""
    m = r.time >= t_from
    return float(np.trapezoid(r[name][m], r.time[m])) if m.sum() > 1 else 0.0


# --- figures ---------------------------------------------------------------------------
def _case_figure(runs: dict[str, Result], path: Path, title: str, fault_W: float,
                 t_fault_s: float, soc_low: float | None = None) -> Path:
    """Five panels as Figs. 9 and 10: (a) f_hat, (b) current, (c) SOC, (d) T, (e) T_inf;
    every limit labelled, temperatures in K (as in the CSV files and summary.json) with
    degC on the right, the legend above the panels."""
    fig, ax = plots.panels(5, title=title, height_per=1.75)
    styles = {"ftc": "-", "ftc_paper_betas": "--", "uncontrolled": ":"}
    colors = {"ftc": plots.COLORS["ftc"], "ftc_paper_betas": "tab:purple",
              "uncontrolled": plots.COLORS["uncontrolled"]}
    for name, r in runs.items():
        t_min = r.time / 60.0
        kw = dict(color=colors.get(name), ls=styles.get(name, "-"), lw=1.2, label=plots.label(name))
        ax[0].plot(t_min, r["charger.f_hat"], **kw)
        ax[1].plot(t_min, r["plant.I"], **kw)
        ax[2].plot(t_min, r["plant.SOC"], **kw)
        ax[3].plot(t_min, r["plant.T"], **kw)
        ax[4].plot(t_min, r["plant.T_inf"], **kw)
    t_all = max(float(r.time[-1]) for r in runs.values()) / 60.0
    ax[0].plot([0, t_fault_s / 60.0, t_fault_s / 60.0, t_all], [0, 0, fault_W, fault_W],
               color="grey", lw=0.8, label=f"true fault heat f ({fault_W:g} W from {t_fault_s / 60:g} min)")
    plots.limit_line(ax[0], F_TH_W, f"f_th = {F_TH_W:g} W: detection threshold", color="k")
    plots.limit_line(ax[0], F_LIM_W, f"f_lim = {F_LIM_W:g} W: above it a large fault (Algorithm 1)",
                     color="k", ls="-.", va="top")
    ax[0].set_ylim(top=max(F_LIM_W, fault_W) + 0.8)
    ax[0].set_ylabel("(a) f_hat [W]")
    plots.legend_above(ax[0], ncol=2)
    ax[1].set_ylabel("(b) I [A]\n(>0 discharge)")
    ax[2].set_ylabel("(c) SOC [1]")
    if soc_low is not None:
        plots.limit_line(ax[2], soc_low, f"SOC_low = {soc_low:.3f}: the entropy's sign change "
                                         f"(Algorithm 1 stops the discharge)", color="k", va="top")
    plots.kelvin_axis(ax[3], "(d) T [K]")
    top = max(T_SAFE_K + 5.0, max(float(r["plant.T"].max()) for r in runs.values()) + 3.0)
    ax[3].axhline(T_SAFE_K, color="red", lw=0.8)
    ax[3].axhspan(T_SAFE_K, top, color="red", alpha=0.12, lw=0)  # unsafe zone, as in Fig. 9d
    # the label in the zone's top-left corner: before the fault every run is near ambient
    ax[3].annotate(f"unsafe: T > T_safe = {T_SAFE_K:g} K ({_degc(T_SAFE_K):g} degC)",
                   xy=(0.0, top), xycoords=("axes fraction", "data"), xytext=(3, -2),
                   textcoords="offset points", fontsize=7.5, color="red", va="top", ha="left")
    ax[3].set_ylim(top=top)
    plots.kelvin_axis(ax[4], "(e) T_inf [K]")
    ax[4].set_xlabel("time [min]")
    return plots.save(fig, path)


# --- observer (Fig. 8) -----------------------------------------------------------------
def _observer_metrics(r: Result, fault_W: float, t_fault_s: float) -> dict:
    t = r.time
    T = r["plant.T"]
    e_T = r["charger.T_hat"] - T
    f_true = np.where(t >= t_fault_s, fault_W, 0.0) if fault_W else np.zeros_like(t)
    e_f = r["charger.f_hat"] - f_true
    e_soc = r["charger.SOC_hat"] - r["plant.SOC"]
    pre = t < (t_fault_s if fault_W else math.inf)
    ts = settle_time(t[pre], e_T[pre], 3 * SIGMA_T_K)
    out = {
        "T_hat_error0_K": float(e_T[0]),
        "f_hat0_W": float(r["charger.f_hat"][0]),
        # before a fault: T_hat within 3 sensor sigmas of the true T for good
        "T_hat_settle_s": ts,
        "T_hat_rms_error_after_settle_K": (float(np.sqrt(np.mean(e_T[pre & (t >= ts)] ** 2)))
                                           if math.isfinite(ts) else math.nan),
        # f_hat within 0.25 W of the true fault (0) before the onset, for good
        "f_hat_settle_no_fault_s": settle_time(t[pre], e_f[pre], 0.25),
        "f_hat_max_no_fault_after_60s_W": float(r["charger.f_hat"][pre & (t >= 60.0)].max()),
        "soc_hat_settle_s": settle_time(t, e_soc, 0.02),
        "soc_hat_error_end": float(e_soc[-1]),
        "theta_hat_rel_error_end": float(r["charger.theta_hat"][-1] / r["plant.theta"][-1] - 1.0),
        "R_hat_rel_error_end": float(r["charger.R_hat"][-1] / r["plant.R"][-1] - 1.0),
        "false_alarm": bool(np.any(r["charger.mode"][pre] >= 2.0)),
    }
    if fault_W:
        t_det = detection_time(r)
        post = t >= t_fault_s + 5 * OBSERVER.tau  # 5 filter time constants after the onset
        out.update({
            "fault_W": fault_W,
            "detect_delay_s": t_det - t_fault_s,
            # step response of the filter (9): f (1 - exp(-t/tau)) > f_th
            "detect_delay_first_order_s": OBSERVER.tau * math.log(fault_W / (fault_W - F_TH_W)),
            "f_hat_mean_after_5tau_W": float(r["charger.f_hat"][post].mean()),
            "f_hat_rel_error_after_5tau": float(r["charger.f_hat"][post].mean() / fault_W - 1.0),
            "f_hat_std_after_5tau_W": float(r["charger.f_hat"][post].std()),
            "f_hat_fraction_within_5pct_after_5tau": float(np.mean(np.abs(e_f[post]) <= 0.05 * fault_W)),
            # sliding in the boundary layer: L_T (T - T_hat)/phi = f, T_hat lags by f phi/L_T
            "T_hat_bias_after_5tau_K": float(e_T[post].mean()),
            "T_hat_bias_boundary_layer_K": -fault_W * OBSERVER.phi / OBSERVER.L_T,
        })
    return out


def run_observer(out: Path, quick: bool = False) -> dict:
    """Fig. 8: temperature and fault estimates (and the SOC/theta/R estimates) from wrong
    initial values, under no fault and under a small fault (3 W at t = 10 min)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_end = 1500.0 if quick else 3000.0
    # wrong initial estimates: SOC 0.2 low, theta 10 % high, R 30 % high (estimator);
    # no fault: T_hat 2 K above T and f_hat = 1 W; small fault: T_hat 1 K below T
    est = dict(soc0=SOC_0 - 0.2, theta0=1.1 * NOMINAL.theta0, R0=1.3 * NOMINAL.R0_ohm)
    cases = {
        "no_fault": dict(fault_W=0.0, observer=dict(T_hat_offset=2.0), f_hat0=1.0),
        "small_fault": dict(fault_W=F_CASE_2_W, observer=dict(T_hat_offset=-1.0), f_hat0=0.0),
    }
    runs, summary = {}, {"t_fault_s": T_FAULT_S, "initial_estimates": {
        "soc_hat0": est["soc0"], "soc0_true": SOC_0, "theta_hat0_rel": 1.1, "R_hat0_rel": 1.3,
        "T_hat_offset_K": {k: c["observer"]["T_hat_offset"] for k, c in cases.items()},
        "f_hat0_W": {k: c["f_hat0"] for k, c in cases.items()}}}
    for name, c in cases.items():
        r = simulate(t_end, out, f"observer_{name}", estimator=est, soc_stop=None, **c)
        runs[name] = r
        summary[name] = _observer_metrics(r, c["fault_W"], T_FAULT_S)

    fig, ax = plots.panels(4, title="Fault detector and estimator (Fig. 8)", height_per=1.85)
    for i, (name, r) in enumerate(runs.items()):
        t_min = r.time / 60.0
        a_T, a_f = ax[2 * i], ax[2 * i + 1]
        a_T.plot(t_min, r["sensor.T_meas"], color="0.75", lw=0.6, label="T measured (0.1 K noise)")
        a_T.plot(t_min, r["plant.T"], color="k", lw=1.0, label="T true")
        a_T.plot(t_min, r["charger.T_hat"], color="tab:blue", ls="--", lw=1.0,
                 label="T_hat (observer)")
        plots.kelvin_axis(a_T, f"({'ac'[i]}) T [K]")
        a_f.plot(t_min, r["plant.f"], color="k", lw=1.0, label="f true (fault heat)")
        a_f.plot(t_min, r["charger.f_hat"], color="tab:blue", lw=1.0, label="f_hat (observer)")
        plots.limit_line(a_f, F_TH_W, f"f_th = {F_TH_W:g} W: detection threshold", color="k", va="top")
        a_f.set_ylabel(f"({'bd'[i]}) f [W]")
        handles = a_T.get_legend_handles_labels()[0] + a_f.get_legend_handles_labels()[0]
        plots.legend_above(a_T, ncol=3, fontsize=7, handles=handles,
                           title=plots.label(name), title_fontsize=8)
    ax[-1].set_xlabel("time [min]")
    plots.save(fig, out / "fig8_observer.png")

    fig, ax = plots.panels(3, title="State estimates from wrong initial values")
    for name, r in runs.items():
        t_min = r.time / 60.0
        c = "tab:blue" if name == "no_fault" else "tab:red"
        what = plots.label(name)
        ax[0].plot(t_min, r["plant.SOC"], color=c, lw=1.0, label=f"SOC true, {what}")
        ax[0].plot(t_min, r["charger.SOC_hat"], color=c, ls="--", lw=1.0, label=f"SOC_hat, {what}")
        ax[1].plot(t_min, r["charger.theta_hat"] / r["plant.theta"], color=c, lw=1.0, label=what)
        ax[2].plot(t_min, r["charger.R_hat"] / r["plant.R"], color=c, lw=1.0, label=what)
    ax[0].set_ylabel("SOC [1]")
    plots.legend_above(ax[0], ncol=2, fontsize=7)
    ax[1].set_ylabel("theta_hat / theta [1]")
    ax[2].set_ylabel("R_hat / R [1]")
    ax[2].set_xlabel("time [min]")
    plots.save(fig, out / "fig8_states.png")

    write_summary(out, summary)
    rows = []
    keys = [("T_hat_error0_K", "initial T_hat - T [K]", 2), ("f_hat0_W", "initial f_hat [W]", 2),
            ("T_hat_settle_s", "T_hat within 0.3 K of T from [s]", 0),
            ("T_hat_rms_error_after_settle_K", "rms(T_hat - T) after that [K]", 3),
            ("f_hat_settle_no_fault_s", "f_hat within 0.25 W of 0 (pre-fault) from [s]", 0),
            ("f_hat_max_no_fault_after_60s_W", "max f_hat without fault, t > 60 s [W]", 3),
            ("soc_hat_settle_s", "abs(SOC_hat - SOC) < 0.02 from [s]", 0),
            ("soc_hat_error_end", "SOC_hat - SOC at the end", 4),
            ("theta_hat_rel_error_end", "theta_hat/theta - 1 at the end", 4),
            ("R_hat_rel_error_end", "R_hat/R - 1 at the end", 4),
            ("detect_delay_s", "detection delay [s]", 0),
            ("detect_delay_first_order_s", "tau ln(f/(f - f_th)) [s]", 0),
            ("f_hat_mean_after_5tau_W", "mean f_hat from 5 tau after onset [W]", 3),
            ("f_hat_std_after_5tau_W", "std f_hat from 5 tau after onset [W]", 3),
            ("f_hat_fraction_within_5pct_after_5tau", "fraction of f_hat within 5 % of f", 3),
            ("T_hat_bias_after_5tau_K", "mean T_hat - T under the fault [K]", 3),
            ("T_hat_bias_boundary_layer_K", "boundary-layer lag -f phi/L_T [K]", 3)]
    for k, label, nd in keys:
        rows.append([label] + [_fmt(summary[n].get(k, math.nan), nd) for n in cases])
    body = markdown_table(["quantity", "no fault", f"small fault ({F_CASE_2_W:g} W at 10 min)"], rows)
    write_report(out, "Fault detector and estimator (Fig. 8)", [
        ("Setup", (
            f"Plant FMU from SOC {SOC_0}, LQ charge to {SOC_R} (Mode 1), sensor noise "
            f"{SIGMA_T_K} K on T and {SIGMA_V_V * 1e3:g} mV on V_t (seed {SEED}). Wrong initial "
            f"estimates: SOC_hat0 = {est['soc0']:.2f} (true {SOC_0}), theta_hat0 = 1.1 theta, "
            "R_hat0 = 1.3 R; T_hat0 = T + 2 K and f_hat0 = 1 W (no fault), T_hat0 = T - 1 K "
            "(small fault). The observer runs inside the closed loop: after the detection the "
            "stack is in Mode 2 (coolant and current change), which the estimates must follow. "
            "A T_hat started *below* T drives f_hat up during the reaching phase "
            "(by ~mCp |T~(0)|/tau = 1 W per K): an observer started at the measured T avoids "
            "that false-alarm risk.")),
        ("Result", body + "\n\n![Fig. 8](fig8_observer.png)\n\n![states](fig8_states.png)"),
        ("Paper", (
            "Fig. 8 / Sec. 4.3: starting from incorrect initial conditions, both state and fault "
            "estimates converge to the true values (no numbers given).")),
    ])
    return summary


# --- Case I and II (Figs. 9, 10) -------------------------------------------------------
def _case_runs(out: Path, prefix: str, fault_W: float, t_end: float,
               uncontrolled: bool = True) -> dict[str, Result]:
    runs = {
        "ftc": simulate(t_end, out, f"{prefix}_ftc", fault_W=fault_W),
        "ftc_paper_betas": simulate(t_end, out, f"{prefix}_ftc_paper_betas", fault_W=fault_W,
                                    betas=PAPER_BETAS),
    }
    if uncontrolled:
        runs["uncontrolled"] = simulate(t_end, out, f"{prefix}_uncontrolled", fault_W=fault_W,
                                        f_th=math.inf)
    return runs


def _run_measures(r: Result, t_fault_s: float) -> dict:
    t_det = detection_time(r)
    T = r["plant.T"]
    return {
        "detect_delay_s": t_det - t_fault_s,
        "T_max_K": float(T.max()),
        "t_T_max_s": float(r.time[int(T.argmax())]),
        "soc_end": r.final("plant.SOC"),
        "soc_at_detection": _at(r, "plant.SOC", t_det),
        "T_at_detection_K": _at(r, "plant.T", t_det),
        "T_inf_min_K": float(r["plant.T_inf"].min()),
        "t_end_s": float(r.time[-1]),
        "stop": r.stop.name if r.stop else "time limit",
    }


def run_fault_case_1(out: Path, quick: bool = False) -> dict:
    """Fig. 9: 5 W fault at t = 10 min during the charge; FTC versus no control."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_end = 1500.0 if quick else 5000.0
    runs = _case_runs(out, "case1", F_CASE_1_W, t_end)
    m = {k: _run_measures(r, T_FAULT_S) for k, r in runs.items()}
    r = runs["ftc"]
    t_det = detection_time(r)
    t_large = first_time(r.time, (r["charger.f_hat"] > F_LIM_W) & (r.time >= T_FAULT_S))
    k_det = np.searchsorted(r.time, t_det)
    summary = {
        "fault_W": F_CASE_1_W, "t_fault_s": T_FAULT_S, "f_th_W": F_TH_W, "f_lim_W": F_LIM_W,
        "betas": list(DEFAULT_BETAS), "paper_betas": list(PAPER_BETAS),
        "detect_delay_s": m["ftc"]["detect_delay_s"],
        "T_max_ftc_K": m["ftc"]["T_max_K"],
        "T_max_uncontrolled_K": m["uncontrolled"]["T_max_K"],
        "soc_end": m["ftc"]["soc_end"],
        "T_max_ftc_paper_betas_K": m["ftc_paper_betas"]["T_max_K"],
        "detect_delay_paper_betas_s": m["ftc_paper_betas"]["detect_delay_s"],
        "soc_end_paper_betas": m["ftc_paper_betas"]["soc_end"],
        "large_fault_delay_s": t_large - T_FAULT_S,  # f_hat > f_lim: I_L -> I_H
        "I_H_A": float(np.max(r["charger.I_cmd"][k_det:])) if len(r.time) > k_det else math.nan,
        "T_limit_K": T_SAFE_K,
        "uncontrolled_definition": (
            "same charger with detection disabled (f_th = inf): Mode 1 LQ charge with its own "
            "42-45 C charging derating, nominal 25 C coolant, then rest at I = 0; fault on"),
        "runs": m,
    }
    write_summary(out, summary)
    _case_figure(runs, out / "fig9_case1.png",
                 f"Case I: {F_CASE_1_W:g} W fault at t = 10 min (Fig. 9)", F_CASE_1_W, T_FAULT_S)
    rows = [[k, _fmt(v["detect_delay_s"], 0), _fmt(_degc(v["T_max_K"]), 1),
             _fmt(v["t_T_max_s"] / 60.0, 1), _fmt(v["soc_at_detection"], 3), _fmt(v["soc_end"], 3),
             _fmt(_degc(v["T_inf_min_K"]), 1), v["stop"]] for k, v in m.items()]
    body = markdown_table(["run", "detection delay [s]", "T max [degC]", "at [min]",
                           "SOC at detection", "SOC end", "T_inf min [degC]", "end"], rows)
    paper = PAPER["fault-case-1"]
    comp = markdown_table(["quantity", "ours", "paper"], [
        ["fault", f"{F_CASE_1_W:g} W at {T_FAULT_S:g} s", f"{paper['fault_W']:g} W at {paper['injected_at_s']:g} s"],
        ["detection delay [s]", _fmt(summary["detect_delay_s"], 0), "not stated (Fig. 9a: shortly after onset)"],
        ["T max, FTC, betas (10, 1) [degC]", _fmt(_degc(summary["T_max_ftc_K"]), 1), "-"],
        ["T max, FTC, paper betas (1, 5) [degC]", _fmt(_degc(summary["T_max_ftc_paper_betas_K"]), 1),
         paper["T_max_ftc"]],
        ["T max, no control [degC]", _fmt(_degc(summary["T_max_uncontrolled_K"]), 1),
         "above 50 C (unsafe zone, Fig. 9d)"],
        ["SOC at the end (FTC)", _fmt(summary["soc_end"], 3), "0 (Fig. 9c, discharged at I_H = 1C)"],
    ])
    ftc = m["ftc"]
    if ftc["stop"] == "time limit":  # the discharge ended at the measured-voltage floor
        discharge = (f"then I_H = 1C until the measured-voltage floor (V_min + 2 mV) ends the "
                     f"discharge for good at plant SOC {ftc['soc_end']:.4f}, above the run's "
                     f"stop at SOC {SOC_STOP}, so the run rests (I = 0) to the time limit")
    else:
        discharge = f"then I_H = 1C to SOC = 0 (run stopped at plant SOC {SOC_STOP})"
    notes = (
        f"FTC = Algorithm 1: after the detection (f_hat > {F_TH_W:g} W) the small-fault branch "
        f"(I_L) runs until f_hat > f_lim = {F_LIM_W:g} W ({_fmt(summary['large_fault_delay_s'], 0)} s "
        f"after the onset), {discharge}, with the coolant law (B.8)-(B.9) clipped to [-20 C, 25 C]. "
        f"No control: {summary['uncontrolled_definition']}.\n\n"
        "With the paper's weights beta2 = 1, beta3 = 5 the coolant offset of (B.9) is only "
        "-(1 - sqrt(5/6)) (f + Q)/hA = -0.087 (f + Q)/hA, about -5 K for 5 W with this cell's "
        "hA = 0.088 W/K (the paper gives no area A): the cell then passes 50 C, unlike the "
        "paper's Fig. 9d. The default weights (10, 1) give a fault part of -0.70 f/hA, the "
        "chiller saturates at -20 C and T stays below 50 C - the paper's claim, with other "
        "weights.")
    write_report(out, "Case I: large fault (Fig. 9)", [
        ("Result", body + "\n\n![Fig. 9](fig9_case1.png)"),
        ("Ours beside the paper", comp),
        ("Notes", notes),
    ])
    return summary


def _current_check(r: Result, t_det: float, soc_low: float, I_L: float) -> dict:
    """Algorithm 1, small fault: I = I_L while SOC_hat >= SOC_low, then I = 0 (latched)."""
    t = r.time
    after = t >= t_det
    I = r["charger.I_cmd"][after]
    soc_hat = r["charger.SOC_hat"][after]
    zero = np.nonzero(I == 0.0)[0]
    t_zero = float(t[after][zero[0]]) if len(zero) else math.nan
    above = soc_hat >= soc_low
    # I_L may be tapered by the V_min bound only near empty; here it must be I_L exactly
    ok_IL = bool(np.all(np.isclose(I[above & (I != 0.0)], I_L))) and bool(
        np.all(I[: zero[0]] > 0.0) if len(zero) else np.all(I > 0.0))
    ok_zero = bool(np.all(I[zero[0]:] == 0.0)) if len(zero) else True
    return {
        "t_switch_to_zero_s": t_zero,
        "soc_hat_at_switch": _at(r, "charger.SOC_hat", t_zero),
        "soc_at_switch": _at(r, "plant.SOC", t_zero),
        "current_I_L_while_soc_hat_above_soc_low": ok_IL,
        "current_zero_after_switch": ok_zero,
    }


def run_fault_case_2(out: Path, quick: bool = False) -> dict:
    """Fig. 10: 3 W fault at t = 10 min: discharge at I_L while SOC >= SOC_low, then I = 0."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_end = 2700.0 if quick else 5000.0
    runs = _case_runs(out, "case2", F_CASE_2_W, t_end)
    m = {k: _run_measures(r, T_FAULT_S) for k, r in runs.items()}
    ftc = FaultTolerantController()
    soc_low, I_L = ftc.soc_low, ftc.I_L
    chk = {k: _current_check(runs[k], detection_time(runs[k]), soc_low, I_L)
           for k in ("ftc", "ftc_paper_betas")}
    summary = {
        "fault_W": F_CASE_2_W, "t_fault_s": T_FAULT_S, "f_th_W": F_TH_W, "f_lim_W": F_LIM_W,
        "betas": list(DEFAULT_BETAS),
        "soc_low": soc_low, "soc_low_paper": PAPER["fault-case-2"]["SOC_low"], "I_L_A": I_L,
        "detect_delay_s": m["ftc"]["detect_delay_s"],
        "T_max_ftc_K": m["ftc"]["T_max_K"],
        "T_max_ftc_paper_betas_K": m["ftc_paper_betas"]["T_max_K"],
        "T_max_uncontrolled_K": m["uncontrolled"]["T_max_K"],
        "soc_end": m["ftc"]["soc_end"],
        "soc_at_detection": m["ftc"]["soc_at_detection"],
        **chk["ftc"],
        "paper_betas": {"betas": list(PAPER_BETAS), **chk["ftc_paper_betas"],
                        "detect_delay_s": m["ftc_paper_betas"]["detect_delay_s"],
                        "soc_end": m["ftc_paper_betas"]["soc_end"]},
        "runs": m,
    }
    write_summary(out, summary)
    _case_figure(runs, out / "fig10_case2.png",
                 f"Case II: {F_CASE_2_W:g} W fault at t = 10 min (Fig. 10)", F_CASE_2_W, T_FAULT_S,
                 soc_low=soc_low)
    rows = [[k, _fmt(v["detect_delay_s"], 0), _fmt(_degc(v["T_max_K"]), 1),
             _fmt(v["soc_at_detection"], 3), _fmt(v["soc_end"], 3), _fmt(_degc(v["T_inf_min_K"]), 1)]
            for k, v in m.items()]
    body = markdown_table(["run", "detection delay [s]", "T max [degC]", "SOC at detection",
                           "SOC end", "T_inf min [degC]"], rows)
    comp = markdown_table(["quantity", "ours", "paper"], [
        ["fault", f"{F_CASE_2_W:g} W at {T_FAULT_S:g} s", f"{PAPER['fault-case-2']['fault_W']:g} W at 600 s"],
        ["SOC_low (entropic coefficient turns positive)", _fmt(soc_low, 3), _fmt(summary["soc_low_paper"], 2)],
        ["detection delay [s]", _fmt(summary["detect_delay_s"], 0), "not stated"],
        ["current after detection", f"I_L = {I_L:.3f} A until SOC_hat < SOC_low at "
         f"t = {_fmt(summary['t_switch_to_zero_s'] / 60.0, 1)} min (SOC {_fmt(summary['soc_at_switch'], 3)}), then 0",
         "I_L while SOC > SOC_low (Fig. 10b, c)"],
        ["T max, FTC betas (10, 1) / paper betas (1, 5) [degC]",
         f"{_fmt(_degc(summary['T_max_ftc_K']), 1)} / {_fmt(_degc(summary['T_max_ftc_paper_betas_K']), 1)}",
         "smaller rise than without the entropic cooling (Fig. 10d, no number)"],
        ["T max, no control [degC]", _fmt(_degc(summary["T_max_uncontrolled_K"]), 1), "-"],
    ])
    notes = (
        "Algorithm 1, small-fault branch (f_th < f_hat <= f_lim): I = I_L = 0.5C while "
        "SOC_hat >= SOC_low, then I = 0 (latched), coolant by (B.8)-(B.9). Checks from the run: "
        f"I = I_L while SOC_hat >= SOC_low: {summary['current_I_L_while_soc_hat_above_soc_low']}; "
        f"I = 0 after the switch: {summary['current_zero_after_switch']}. "
        "This cell's entropic coefficient is positive only above SOC 0.654 (the paper's cell: "
        "0.4), so the I_L discharge - and its entropic cooling - covers SOC "
        f"{_fmt(summary['soc_at_detection'], 2)} -> {_fmt(soc_low, 2)} only.")
    write_report(out, "Case II: small fault (Fig. 10)", [
        ("Result", body + "\n\n![Fig. 10](fig10_case2.png)"),
        ("Ours beside the paper", comp),
        ("Notes", notes),
    ])
    return summary


# --- entropy (Fig. 11) -----------------------------------------------------------------
ENTROPY_T_END_S = 2000.0  # window: the I_L discharge stays above SOC_low over it
ENTROPY_SOC0_LOW = 0.2  # second region: detection at SOC ~0.46, where mu < 0


def _ordering(values: dict[str, float]) -> str:
    return " < ".join(sorted(values, key=values.get))


def _entropy_set(out: Path | None, soc0: float, betas, t_end: float, seed: int,
                 tag: str | None) -> dict[str, Result]:
    return {p: simulate(t_end, out if tag else None, f"entropy_{tag}_{p}" if tag else None,
                        soc0=soc0, fault_W=F_CASE_2_W, policy=p, betas=betas, seed=seed)
            for p in POLICIES}


def _entropy_measures(runs: dict[str, Result]) -> dict:
    res = {}
    for p, r in runs.items():
        t_det = detection_time(r)
        after = r.time >= t_det
        T = r["plant.T"]
        span = float(r.time[-1] - t_det)
        q_rev = _integral(r, "plant.Q_reversible", t_det)
        q_irr = _integral(r, "plant.Q_irreversible", t_det)
        res[p] = {
            "T_max_K": float(T.max()),
            "t_T_max_s": float(r.time[int(T.argmax())]),
            "T_end_K": r.final("plant.T"),
            "T_mean_after_detection_K": float(T[after].mean()),
            "soc_at_detection": _at(r, "plant.SOC", t_det),
            "soc_end": r.final("plant.SOC"),
            "detect_delay_s": t_det - T_FAULT_S,
            "Q_reversible_after_detection_J": q_rev,
            "Q_irreversible_after_detection_J": q_irr,
            "P_reversible_mean_after_detection_W": q_rev / span if span > 0 else math.nan,
            "P_irreversible_mean_after_detection_W": q_irr / span if span > 0 else math.nan,
        }
    return res


def run_entropy(out: Path, quick: bool = False) -> dict:
    """Fig. 11: after detecting a 3 W fault, (i) keep the charging current, (ii) zero
    current, (iii) discharge at I_L; coolant control on in all three.

    Variants: the default weights (the main result, ``T_max_K``) and the paper's, each
    with the fault detected at SOC ~0.86 (mu > 0) and - not in quick mode - at SOC ~0.46
    (start at SOC 0.2, mu < 0)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_end = 1200.0 if quick else ENTROPY_T_END_S
    soc_low = FaultTolerantController().soc_low
    variants = {"default": (SOC_0, DEFAULT_BETAS), "paper_betas": (SOC_0, PAPER_BETAS)}
    if not quick:
        variants["low_soc"] = (ENTROPY_SOC0_LOW, DEFAULT_BETAS)
        variants["low_soc_paper_betas"] = (ENTROPY_SOC0_LOW, PAPER_BETAS)
    runs = {v: _entropy_set(out, soc0, betas, t_end, SEED, v) for v, (soc0, betas) in variants.items()}
    meas = {v: _entropy_measures(rs) for v, rs in runs.items()}
    # robustness of the orderings over sensor-noise seeds (default variant)
    seeds = [SEED + k for k in range(1, 2 if quick else 6)]
    other = [_entropy_measures(_entropy_set(None, SOC_0, DEFAULT_BETAS, t_end, s, None)) for s in seeds]
    d = meas["default"]

    def key(v, k):
        return {p: meas[v][p][k] for p in POLICIES}

    summary = {
        "fault_W": F_CASE_2_W, "t_fault_s": T_FAULT_S, "soc0": SOC_0, "t_end_s": t_end,
        "soc_low": soc_low, "betas": list(DEFAULT_BETAS),
        "T_max_K": key("default", "T_max_K"),
        "ordering_T_max": _ordering(key("default", "T_max_K")),
        "T_mean_after_detection_K": key("default", "T_mean_after_detection_K"),
        "ordering_T_mean": _ordering(key("default", "T_mean_after_detection_K")),
        "soc_at_detection": d["zero_current"]["soc_at_detection"],
        "other_seeds": {"seeds": seeds,
                        "ordering_T_max": [_ordering({p: o[p]["T_max_K"] for p in POLICIES}) for o in other],
                        "ordering_T_mean": [_ordering({p: o[p]["T_mean_after_detection_K"] for p in POLICIES})
                                            for o in other]},
        "variants": {v: {"soc0": variants[v][0], "betas": list(variants[v][1]),
                         "T_max_K": key(v, "T_max_K"),
                         "ordering_T_max": _ordering(key(v, "T_max_K")),
                         "ordering_T_mean": _ordering(key(v, "T_mean_after_detection_K")),
                         "ordering_T_end": _ordering(key(v, "T_end_K")),
                         "runs": meas[v]} for v in variants},
    }
    write_summary(out, summary)

    fig, ax = plots.panels(4, title=f"Entropy effect after a {F_CASE_2_W:g} W fault (Fig. 11)")
    colors = {"keep_current": "tab:red", "zero_current": "k", "discharge_I_L": "tab:blue"}
    weights = {"default": "our weights", "paper_betas": "paper's weights"}
    for v, ls in (("default", "-"), ("paper_betas", "--")):
        for p, r in runs[v].items():
            t_min = r.time / 60.0
            kw = dict(color=colors[p], ls=ls, lw=1.1, label=f"{plots.label(p)} ({weights[v]})")
            ax[0].plot(t_min, r["plant.T"], **kw)
            ax[1].plot(t_min, r["plant.I"], **kw)
            ax[2].plot(t_min, r["plant.SOC"], **kw)
            ax[3].plot(t_min, r["plant.Q_reversible"] * 1e3, **kw)
    plots.kelvin_axis(ax[0], "T [K]")
    from matplotlib.lines import Line2D

    # colour: what Mode 2 does after the detection; line style: the weights
    b_ours, b_paper = variants["default"][1], variants["paper_betas"][1]
    handles = [Line2D([], [], color=colors[p], lw=1.1, label=plots.label(p)) for p in POLICIES]
    handles += [Line2D([], [], color="grey", ls="-", lw=1.1,
                       label=f"our weights (beta2 = {b_ours[0]:g}, beta3 = {b_ours[1]:g})"),
                Line2D([], [], color="grey", ls="--", lw=1.1,
                       label=f"paper's weights (beta2 = {b_paper[0]:g}, beta3 = {b_paper[1]:g})")]
    plots.legend_above(ax[0], ncol=3, fontsize=7, handles=handles)
    ax[1].set_ylabel("I [A] (>0 discharge)")
    ax[2].set_ylabel("SOC [1]")
    plots.limit_line(ax[2], soc_low, f"SOC_low = {soc_low:.3f}: the entropy changes sign",
                     va="top")
    ax[3].set_ylabel("Q_rev [mW]\n(< 0: entropic cooling)")
    ax[3].set_xlabel("time [min]")
    plots.save(fig, out / "fig11_entropy.png")
    # T relative to the zero-current run: the differences are hundredths of a kelvin
    fig, ax = plots.panels(len(variants), title="T - T(zero current) after the detection")
    for a, v in zip(ax, variants):
        ref = runs[v]["zero_current"]
        for p, r in runs[v].items():
            n = min(len(r.time), len(ref.time))
            a.plot(r.time[:n] / 60.0, (r["plant.T"][:n] - ref["plant.T"][:n]) * 1e3,
                   color=colors[p], label=plots.label(p))
        a.set_ylabel("dT [mK]")
        b2, b3 = variants[v][1]
        a.set_title(f"from SOC {variants[v][0]:g}, weights beta2 = {b2:g}, beta3 = {b3:g}"
                    + (" (the paper's)" if (b2, b3) == tuple(PAPER_BETAS) else ""), fontsize=8, loc="left")
    ax[0].legend(loc="upper left", fontsize=7)  # every run is at dT = 0 before the detection
    ax[-1].set_xlabel("time [min]")
    plots.save(fig, out / "fig11_difference.png")

    rows = []
    for v in variants:
        for p in POLICIES:
            x = meas[v][p]
            rows.append([v, p, _fmt(x["soc_at_detection"], 3), _fmt(_degc(x["T_max_K"]), 3),
                         _fmt(x["t_T_max_s"], 0), _fmt(_degc(x["T_mean_after_detection_K"]), 3),
                         _fmt(_degc(x["T_end_K"]), 3),
                         _fmt(x["P_reversible_mean_after_detection_W"] * 1e3, 2),
                         _fmt(x["P_irreversible_mean_after_detection_W"] * 1e3, 2), _fmt(x["soc_end"], 3)])
    body = markdown_table(["variant", "after detection", "SOC at det.", "T max [degC]", "at [s]",
                           "T mean after det. [degC]", "T end [degC]", "mean Q_rev [mW]",
                           "mean Q_irr [mW]", "SOC end"], rows)
    ords = "\n".join(
        f"- {v} (SOC_0 {variants[v][0]}, betas {variants[v][1]}): T max: "
        f"{summary['variants'][v]['ordering_T_max']}; T mean after detection: "
        f"{summary['variants'][v]['ordering_T_mean']}; T at the end: {summary['variants'][v]['ordering_T_end']}"
        for v in variants)
    dI = d["discharge_I_L"]
    notes = (
        f"Setup: {F_CASE_2_W:g} W at t = 10 min during the LQ charge from SOC {SOC_0} (SOC at "
        f"detection {_fmt(summary['soc_at_detection'], 3)}, above SOC_low = {soc_low:.3f} where this "
        f"cell's mu turns positive); window to t = {t_end:g} s, over which the I_L discharge "
        f"stays above SOC_low (SOC end {_fmt(dI['soc_end'], 3)}). "
        + ("The low_soc variants start at SOC "
           f"{ENTROPY_SOC0_LOW}, so the fault is detected where mu < 0. " if not quick else "")
        + f"\n\nOrderings (lowest first):\n{ords}\n\nOther noise seeds {seeds} (default variant), "
        "T max: " + "; ".join(summary["other_seeds"]["ordering_T_max"]) + ". T mean: "
        + "; ".join(summary["other_seeds"]["ordering_T_mean"]) + ".\n\n"
        "Why: the entropic heat is Q_rev = -I T mu(SOC). Where mu > 0 a discharge (I > 0) "
        f"cools (mean Q_rev {_fmt(dI['P_reversible_mean_after_detection_W'] * 1e3, 1)} mW at I_L = "
        "0.5C here) and a charge heats; where mu < 0 the signs reverse. Right after a charge "
        "the RC-pair voltage V_c is still negative, so the irreversible heat "
        "I (OCV - V_t) = I V_c + I^2 R of a discharge is negative for a while too (mean Q_irr "
        f"{_fmt(dI['P_irreversible_mean_after_detection_W'] * 1e3, 1)} mW): part of the benefit of (iii) "
        "is that relaxation, not entropy; it acts in the first minutes after the detection in "
        "either SOC region, while the entropic term keeps its sign over the whole discharge "
        "(the low_soc rows: mu < 0 there, and Q_rev of the discharge is positive). Against a "
        "3 W fault these are milliwatts: the temperature differences are hundredths (default "
        "weights) to tenths (paper weights) of a kelvin and the coolant law dominates; with "
        "the default weights T peaks within a minute or two of the detection (column 'at'), so "
        "T max mostly reflects the first minutes after it, while T mean and T end show the "
        "longer-term effect of the current choice.")
    write_report(out, "Entropy effect (Fig. 11)", [
        ("Result", body + "\n\n![Fig. 11](fig11_entropy.png)\n\n![difference](fig11_difference.png)"),
        ("Ours beside the paper", markdown_table(["", "ours", "paper"], [
            ["ordering of T max (lowest first), betas (10, 1)", summary["ordering_T_max"],
             PAPER["entropy"]["ordering"]],
            ["same, paper betas (1, 5)", summary["variants"]["paper_betas"]["ordering_T_max"],
             PAPER["entropy"]["ordering"]],
            ["SOC where mu turns positive", f"{soc_low:.3f}", "about 0.4 (Fig. 2)"]])),
        ("Notes", notes),
    ])
    return summary


def run(out: Path, quick: bool = False) -> dict:
    """All four fault studies into ``out/<study>``."""
    out = Path(out)
    return {"observer": run_observer(out / "observer", quick),
            "fault-case-1": run_fault_case_1(out / "fault-case-1", quick),
            "fault-case-2": run_fault_case_2(out / "fault-case-2", quick),
            "entropy": run_entropy(out / "entropy", quick)}
