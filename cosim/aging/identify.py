"""Identification of the linear aging model, Eqs. (5)-(6), from "true" (blast-lite) data.

Paper Sec. 4.1: the coefficients K_theta1..5 and K_R1..5 are identified by linear least
squares, with NREL's LFP degradation model as the "true" degradation. Here:

1. **Data.** Each cycling protocol (:class:`cosim.aging.profiles.CyclingProtocol`: SOC
   window, temperature, charge and discharge C-rates, CC or dynamic discharge) is aged
   by :class:`cosim.aging.truth.TrueAging` over ``days``. Every ``resim_days`` the
   representative cycle is simulated again with the aged theta and R (cosim.aging.profiles);
   in between the cycle is repeated (``TrueAging.repeat``). The aging time is cut into
   windows of ``window_days``; each window gives one row: the true change of theta and
   R over the window and the cycle's stress (:class:`cosim.aging.linear.CycleStress`).
2. **Fit.** Per window j, the mean rates over the window are regressed on
   (theta_mid, SOC, T, I, DOD) (Eq. (5)) and (R_mid, SOC, T, I, DOD) (Eq. (6)), with
   theta_mid, R_mid the window's midpoint values: ordinary linear least squares
   (``numpy.linalg.lstsq`` on unit-RMS scaled columns). No intercept: Eqs. (5)-(6) have none.
3. **Quality.** R^2 and RMS residuals of the rates on the training rows; on held-out
   protocols (never used in the fit), R^2 of the rates and the error of the predicted
   q(t), r(t) (integrating Eqs. (5)-(6) exactly window by window from beginning of life,
   :meth:`cosim.aging.linear.LinearAging.predict`) against the truth.

``run_aging_fit(out_dir)`` runs all of it (the ``aging-fit`` study) and writes
``fit.csv``, ``summary.json`` and ``heldout.png``.

Measured with the defaults (20 training and 6 held-out protocols of one year, break-in
kept; numbers asserted with margins in ``tests/test_aging_identify.py``): rate R^2
0.66 (theta) and 0.74 (R) on the training windows, 0.69 and 0.74 held out; R^2 of the
predicted q(t), r(t) on the held-out protocols 0.85 and 0.81; one-year fade error at
most 1.4 points (0.04-0.19 on the paper's window at 25 degC; 1.4 at 45 degC), at most
2.7 points at any time of the year; resistance-rise error at most 4.5 points (45 degC).

Limits of the linear structure (not of the fit): blast-lite's fade has a break-in knee
(saturating within ~1000 EFC) followed by a nearly linear decline, and its temperature
dependence is Arrhenius-like; Eq. (5) can only approximate the knee by an exponential
saturation (K_theta1 < 0, time constant ~100 days) and the temperature linearly. Beyond
one year the linear model flattens while the truth keeps declining. An output-error fit
(trajectories instead of rates, K_theta1 by a 1-D search) was tried and gave held-out
errors of the same size, so the paper's plain linear least squares is kept.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..cell import NOMINAL, AgingCoefficients, Cell
from .linear import CycleStress, LinearAging
from .profiles import CyclingProtocol, periodic_cycle

DAY = 86400.0
C2K = 273.15


# --- protocols ---------------------------------------------------------------------------
#: ranges of the training design: (low, high) of the top of the SOC window, DOD,
#: cooling temperature [degC], CC charge rate [C], mean discharge rate [C]
TRAINING_RANGES = {
    "soc_max": (0.9, 1.0),
    "dod": (0.25, 0.5),
    "T_degC": (15.0, 45.0),
    "charge_c": (0.5, 3.0),
    "discharge_c": (0.75, 1.25),
}


def training_protocols(n: int = 20, seed: int = 5) -> list[tuple[str, CyclingProtocol]]:
    """A space-filling (Latin hypercube, fixed seed) set of cycling protocols.

    The ranges (:data:`TRAINING_RANGES`) surround the studies' operating region (the
    paper's Sec. 4.2: charging from SOC 0.6 to 0.98, a dynamic discharge, 25 degC, CC-CV
    at 0.5-2C and the optimal charging current): a linear model is a local one, and a
    training design over all of blast-lite's range fits the studies' region worse
    (measured: held-out fade errors of 1.6-2.4 points instead of < 0.5 for the paper's
    window). Every other protocol uses the dynamic discharge, every fourth a 30 min
    rest after the discharge (fewer EFC per day).
    """
    rng = np.random.default_rng(seed)
    u = (np.stack([rng.permutation(n) for _ in range(5)], axis=1) + rng.random((n, 5))) / n

    def pick(key, x):
        lo, hi = TRAINING_RANGES[key]
        return lo + (hi - lo) * x

    out = []
    for k in range(n):
        soc_max = pick("soc_max", u[k, 0])
        p = CyclingProtocol(
            soc_min=max(0.0, soc_max - pick("dod", u[k, 1])), soc_max=soc_max,
            T_ambient_K=C2K + pick("T_degC", u[k, 2]),
            charge_c=pick("charge_c", u[k, 3]), discharge_c=pick("discharge_c", u[k, 4]),
            dynamic=(k % 2 == 1), rest_after_discharge_s=1800.0 if k % 4 == 3 else 0.0,
        )
        out.append((f"train{k:02d}", p))
    return out


def heldout_protocols() -> list[tuple[str, CyclingProtocol]]:
    """Held-out protocols (never fitted): the paper's window (SOC 0.6 -> 0.98, dynamic 1C
    discharge, 25 degC) at 0.5, 1 and 2C charge and at 45 degC, and two other windows."""
    paper = CyclingProtocol(soc_min=0.6, soc_max=0.98, discharge_c=1.0, dynamic=True)
    return [
        ("paper_0.5C", paper.with_(charge_c=0.5)),
        ("paper_1C", paper.with_(charge_c=1.0)),
        ("paper_2C", paper.with_(charge_c=2.0)),
        ("paper_1C_45C", paper.with_(charge_c=1.0, T_ambient_K=C2K + 45.0)),
        ("w55-95_1.5C_35C", CyclingProtocol(soc_min=0.55, soc_max=0.95, charge_c=1.5, discharge_c=1.0,
                                            T_ambient_K=C2K + 35.0)),
        ("w65-100_2.5C_20C", CyclingProtocol(soc_min=0.65, soc_max=1.0, charge_c=2.5, discharge_c=1.2,
                                             dynamic=True, T_ambient_K=C2K + 20.0)),
    ]


# --- truth data --------------------------------------------------------------------------
@dataclass
class Trajectory:
    """True aging of one protocol, window by window (index 0 = beginning of life)."""

    name: str
    protocol: CyclingProtocol
    t_s: np.ndarray  # window boundaries [s]
    q: np.ndarray
    r: np.ndarray
    stresses: list[CycleStress]  # stress of each window (len = len(t_s) - 1)
    efc: np.ndarray
    cell: Cell = field(default=NOMINAL, repr=False)

    @property
    def theta(self) -> np.ndarray:
        return 1.0 / (self.q * self.cell.capacity_C)

    @property
    def R(self) -> np.ndarray:
        return self.r * self.cell.R0_ohm


def simulate_truth(name: str, protocol: CyclingProtocol, *, days: float = 365.0, window_days: float = 10.0,
                   resim_days: float = 30.0, rel_step: float | None = 0.02, refresh_every: int = 3,
                   break_in: bool | None = None, cell: Cell = NOMINAL, dt: float = 10.0) -> Trajectory:
    """Age ``protocol`` with blast-lite for ``days`` (see the module docstring, step 1).

    ``rel_step``/``refresh_every`` are passed to :meth:`TrueAging.repeat` (None: every
    cycle is a full blast-lite update).
    """
    from .truth import BREAK_IN_DEFAULT, TrueAging

    truth = TrueAging(break_in=BREAK_IN_DEFAULT if break_in is None else break_in, cell=cell)
    end = days * DAY
    window_s = window_days * DAY
    n_win = max(1, int(round(resim_days / window_days)))
    ts, qs, rs, efcs, stresses = [0.0], [1.0], [1.0], [0.0], []
    start = None
    while truth.t_s < end - 1.0:
        cyc = periodic_cycle(protocol, cell=cell, q=truth.q, r=truth.r, dt=dt, warmup=1 if start else 2,
                             start=start)
        start = (cyc.end_state[1], cyc.end_state[2])
        stress = CycleStress.from_series(cyc.t, cyc.soc, cyc.T, cyc.I)
        for w in range(n_win):
            if truth.t_s >= end - 1.0:
                break
            n = max(1, int(round(min(window_s, end - truth.t_s) / cyc.duration_s)))
            if w == 0:
                truth.update(cyc.t, cyc.soc, cyc.T)
                n -= 1
            truth.repeat(n, rel_step=rel_step, refresh_every=refresh_every)
            ts.append(truth.t_s)
            qs.append(truth.q)
            rs.append(truth.r)
            efcs.append(truth.efc)
            stresses.append(stress)
    return Trajectory(name, protocol, np.array(ts), np.array(qs), np.array(rs), stresses, np.array(efcs), cell)


# --- least squares -----------------------------------------------------------------------
def design_rows(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(X_theta, y_theta, X_R, y_R, dt) of a trajectory's windows (module docstring, step 2)."""
    th, R, t = traj.theta, traj.R, traj.t_s
    dt = np.diff(t)
    U = np.array([s.vector() for s in traj.stresses])  # SOC, T, I, DOD
    X_t = np.column_stack([(th[:-1] + th[1:]) / 2, U])
    X_R = np.column_stack([(R[:-1] + R[1:]) / 2, U])
    return X_t, np.diff(th) / dt, X_R, np.diff(R) / dt, dt


def lstsq_scaled(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares solution of X k = y on unit-RMS columns; returns (k, condition number)."""
    s = np.sqrt(np.mean(X**2, axis=0))
    s[s == 0] = 1.0
    Xs = X / s
    k, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    return k / s, float(np.linalg.cond(Xs))


def r_squared(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Coefficient of determination 1 - SS_res/SS_tot (SS_tot about the mean of y)."""
    ss_res = float(np.sum((y - y_hat) ** 2))
    ss_tot = float(np.sum((y - np.mean(y)) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")


@dataclass
class FitResult:
    coeffs: AgingCoefficients
    r2_theta: float
    r2_R: float
    rms_theta: float  # RMS residual of d theta/dt [1/(C s)]
    rms_R: float  # RMS residual of dR/dt [Ohm/s]
    cond_theta: float
    cond_R: float
    n_rows: int


def fit(trajectories: list[Trajectory]) -> FitResult:
    """Linear least squares of Eqs. (5)-(6) on the windows of ``trajectories``."""
    rows = [design_rows(tr) for tr in trajectories]
    X_t = np.vstack([r[0] for r in rows])
    y_t = np.concatenate([r[1] for r in rows])
    X_R = np.vstack([r[2] for r in rows])
    y_R = np.concatenate([r[3] for r in rows])
    k_t, c_t = lstsq_scaled(X_t, y_t)
    k_R, c_R = lstsq_scaled(X_R, y_R)
    coeffs = AgingCoefficients(K_theta=tuple(float(v) for v in k_t), K_R=tuple(float(v) for v in k_R))
    return FitResult(
        coeffs=coeffs,
        r2_theta=r_squared(y_t, X_t @ k_t), r2_R=r_squared(y_R, X_R @ k_R),
        rms_theta=float(np.sqrt(np.mean((y_t - X_t @ k_t) ** 2))),
        rms_R=float(np.sqrt(np.mean((y_R - X_R @ k_R) ** 2))),
        cond_theta=c_t, cond_R=c_R, n_rows=len(y_t),
    )


def evaluate(coeffs: AgingCoefficients, traj: Trajectory) -> dict:
    """Prediction errors of Eqs. (5)-(6) on one trajectory (from beginning of life).

    q/r errors are in percentage points, 100*(pred - true), over the window boundaries.
    """
    model = LinearAging(coeffs, traj.cell)
    pred = model.predict(traj.stresses, np.diff(traj.t_s))
    eq = 100.0 * (pred["q"] - traj.q)
    er = 100.0 * (pred["r"] - traj.r)
    return {
        "days": float(traj.t_s[-1] / DAY),
        "fade_true_pct": float(100.0 * (1.0 - traj.q[-1])),
        "fade_pred_pct": float(100.0 * (1.0 - pred["q"][-1])),
        "q_final_err_pp": float(eq[-1]),
        "q_max_abs_err_pp": float(np.max(np.abs(eq))),
        "q_rms_err_pp": float(np.sqrt(np.mean(eq**2))),
        "rise_true_pct": float(100.0 * (traj.r[-1] - 1.0)),
        "rise_pred_pct": float(100.0 * (pred["r"][-1] - 1.0)),
        "r_final_err_pp": float(er[-1]),
        "r_max_abs_err_pp": float(np.max(np.abs(er))),
        "r_rms_err_pp": float(np.sqrt(np.mean(er**2))),
        "pred": pred,
    }


# --- the aging-fit study -------------------------------------------------------------------
def identify(train: list[Trajectory]) -> AgingCoefficients:
    """The identified coefficients (a shortcut for ``fit(train).coeffs``)."""
    return fit(train).coeffs


def _write_csv(path: Path, trajs: list[tuple[str, Trajectory]], coeffs: AgingCoefficients) -> None:
    kt, kr = np.array(coeffs.K_theta), np.array(coeffs.K_R)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["set", "profile", "t0_days", "t1_days", "soc_mean", "T_mean_K", "I_charge_A", "dod",
                    "theta0_per_C", "theta1_per_C", "R0_ohm", "R1_ohm", "q1", "r1",
                    "dtheta_dt_true", "dtheta_dt_fit", "dR_dt_true", "dR_dt_fit"])
        for set_name, tr in trajs:
            X_t, y_t, X_R, y_R, _ = design_rows(tr)
            p_t, p_R = X_t @ kt, X_R @ kr
            for j, st in enumerate(tr.stresses):
                w.writerow([set_name, tr.name, f"{tr.t_s[j] / DAY:.6g}", f"{tr.t_s[j + 1] / DAY:.6g}",
                            f"{st.soc_mean:.6g}", f"{st.T_mean_K:.6g}", f"{st.I_charge_A:.6g}", f"{st.dod:.6g}",
                            f"{tr.theta[j]:.10g}", f"{tr.theta[j + 1]:.10g}", f"{tr.R[j]:.10g}",
                            f"{tr.R[j + 1]:.10g}", f"{tr.q[j + 1]:.8g}", f"{tr.r[j + 1]:.8g}",
                            f"{y_t[j]:.6e}", f"{p_t[j]:.6e}", f"{y_R[j]:.6e}", f"{p_R[j]:.6e}"])


def _profile_label(name: str) -> str:
    """A held-out protocol's name for a legend: ``paper_1C_45C`` -> ``SOC 0.6-0.98, 1C, 45 degC``."""
    import re

    m = re.fullmatch(r"paper_([\d.]+C)(?:_(\d+)C)?", name)
    if m:
        return f"SOC 0.6-0.98, {m.group(1)}, {m.group(2) or 25} degC"
    m = re.fullmatch(r"w(\d+)-(\d+)_([\d.]+C)_(\d+)C", name)
    if m:
        return f"SOC {int(m.group(1)) / 100:g}-{int(m.group(2)) / 100:g}, {m.group(3)}, {m.group(4)} degC"
    return name.replace("_", " ")


def _plot(path: Path, held: list[Trajectory], evals: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, (ax_q, ax_r) = plt.subplots(1, 2, figsize=(11, 4.8))
    handles = []
    for k, (tr, ev) in enumerate(zip(held, evals)):
        c = f"C{k}"
        d = tr.t_s / DAY
        ax_q.plot(d, 100 * tr.q, "-", color=c)
        ax_q.plot(d, 100 * ev["pred"]["q"], "--", color=c)
        ax_r.plot(d, 100 * tr.r, "-", color=c)
        ax_r.plot(d, 100 * ev["pred"]["r"], "--", color=c)
        handles.append(Line2D([], [], color=c, label=_profile_label(tr.name)))
    handles += [Line2D([], [], color="grey", ls="-", label="blast-lite (the truth)"),
                Line2D([], [], color="grey", ls="--", label="identified Eqs. (5)-(6)")]
    ax_q.set_xlabel("time [days]")
    ax_q.set_ylabel("relative capacity q [%]")
    ax_q.set_title("Held-out protocols: capacity, Eq. (5)", fontsize=9)
    ax_r.set_xlabel("time [days]")
    ax_r.set_ylabel("relative resistance r [%]")
    ax_r.set_title("Held-out protocols: resistance, Eq. (6)", fontsize=9)
    for ax in (ax_q, ax_r):
        ax.grid(alpha=0.3)
    # below the panels, clear of the curves
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7.5, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_aging_fit(out_dir, *, days: float = 365.0, n_train: int = 20, window_days: float = 10.0,
                  resim_days: float = 30.0, rel_step: float | None = 0.02, refresh_every: int = 3,
                  break_in: bool | None = None) -> dict:
    """The ``aging-fit`` study: truth data, least squares, held-out check, files in out_dir.

    Writes ``fit.csv`` (one row per window: stress, true and fitted rates),
    ``summary.json`` (returned as a dict: R^2, RMS residuals, held-out errors,
    coefficients, settings) and ``heldout.png`` (true vs predicted q and r).
    """
    from .truth import BREAK_IN_DEFAULT

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bi = BREAK_IN_DEFAULT if break_in is None else break_in
    kw = dict(days=days, window_days=window_days, resim_days=resim_days, rel_step=rel_step,
              refresh_every=refresh_every, break_in=bi)
    train = [simulate_truth(name, p, **kw) for name, p in training_protocols(n_train)]
    held = [simulate_truth(name, p, **kw) for name, p in heldout_protocols()]
    t_data = time.perf_counter() - t_start
    res = fit(train)
    evals = [evaluate(res.coeffs, tr) for tr in held]
    train_evals = [evaluate(res.coeffs, tr) for tr in train]

    # held-out rate R^2 over all held-out windows together
    rows = [design_rows(tr) for tr in held]
    X_t, y_t = np.vstack([r[0] for r in rows]), np.concatenate([r[1] for r in rows])
    X_R, y_R = np.vstack([r[2] for r in rows]), np.concatenate([r[3] for r in rows])
    kt, kr = np.array(res.coeffs.K_theta), np.array(res.coeffs.K_R)

    def strip(ev):
        return {k: v for k, v in ev.items() if k != "pred"}

    theta0 = NOMINAL.theta0
    summary = {
        "coefficients": {
            "K_theta": list(res.coeffs.K_theta), "K_R": list(res.coeffs.K_R),
            "units": {"K_theta": ["1/s", "1/(C s)", "1/(C s K)", "1/(C s A)", "1/(C s)"],
                      "K_R": ["1/s", "Ohm/s", "Ohm/(s K)", "Ohm/(s A)", "Ohm/s"]},
            "regressors": ["theta or R (window midpoint)", "SOC (cycle time mean)", "T [K] (cycle time mean)",
                           "I [A] (mean charging current, < 0)", "DOD (cycle)"],
        },
        "train": {
            "n_profiles": len(train), "n_rows": res.n_rows,
            "r2_theta_rate": res.r2_theta, "r2_R_rate": res.r2_R,
            "rms_resid_theta_rate": res.rms_theta, "rms_resid_R_rate": res.rms_R,
            "rms_resid_theta_rate_pct_per_30d": 100 * res.rms_theta * 30 * DAY / theta0,
            "rms_resid_R_rate_pct_per_30d": 100 * res.rms_R * 30 * DAY / NOMINAL.R0_ohm,
            "cond_theta": res.cond_theta, "cond_R": res.cond_R,
            "q_max_abs_err_pp_worst": max(e["q_max_abs_err_pp"] for e in train_evals),
            "r_max_abs_err_pp_worst": max(e["r_max_abs_err_pp"] for e in train_evals),
        },
        "heldout": {
            "n_profiles": len(held),
            "r2_theta_rate": r_squared(y_t, X_t @ kt), "r2_R_rate": r_squared(y_R, X_R @ kr),
            "rms_resid_theta_rate": float(np.sqrt(np.mean((y_t - X_t @ kt) ** 2))),
            "rms_resid_R_rate": float(np.sqrt(np.mean((y_R - X_R @ kr) ** 2))),
            "q_final_abs_err_pp_max": max(abs(e["q_final_err_pp"]) for e in evals),
            "q_max_abs_err_pp_max": max(e["q_max_abs_err_pp"] for e in evals),
            "r_final_abs_err_pp_max": max(abs(e["r_final_err_pp"]) for e in evals),
            "r_max_abs_err_pp_max": max(e["r_max_abs_err_pp"] for e in evals),
            # R^2 of the predicted trajectories q(t), r(t) over all held-out window boundaries
            "r2_q_trajectory": r_squared(np.concatenate([tr.q[1:] for tr in held]),
                                         np.concatenate([e["pred"]["q"][1:] for e in evals])),
            "r2_r_trajectory": r_squared(np.concatenate([tr.r[1:] for tr in held]),
                                         np.concatenate([e["pred"]["r"][1:] for e in evals])),
            "profiles": {tr.name: strip(e) for tr, e in zip(held, evals)},
        },
        "protocols": {name: asdict(p) for name, p in training_protocols(n_train) + heldout_protocols()},
        "settings": {"method": "linear least squares of window-mean rates (equation error), Eqs. (5)-(6)",
                     "days": days, "window_days": window_days, "resim_days": resim_days,
                     "rel_step": rel_step, "refresh_every": refresh_every, "break_in": bi,
                     "training_ranges": TRAINING_RANGES, "truth": _truth_version()},
        "timing_s": {"data": t_data},
    }
    _write_csv(out / "fit.csv", [("train", tr) for tr in train] + [("heldout", tr) for tr in held], res.coeffs)
    _plot(out / "heldout.png", held, evals)
    summary["timing_s"]["total"] = time.perf_counter() - t_start
    with open(out / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2)
    return summary


def _truth_version() -> str:
    try:
        from importlib.metadata import version

        return f"blast-lite {version('blast-lite')} Lfp_Gr_SonyMurata3Ah_Battery"
    except Exception:  # noqa: BLE001  # pragma: no cover - metadata missing
        return "blast-lite Lfp_Gr_SonyMurata3Ah_Battery"


COEFFICIENTS_MODULE = Path(__file__).with_name("coefficients.py")


def write_coefficients_module(summary: dict, path: Path | str = COEFFICIENTS_MODULE) -> Path:
    """Write the identified coefficients of ``summary`` as ``cosim/aging/coefficients.py``.

    The controllers read :data:`cosim.aging.coefficients.IDENTIFIED` instead of running
    blast-lite; ``tests/test_aging_identify.py`` checks that a fresh ``run_aging_fit``
    (same settings) reproduces the file.
    """
    c = summary["coefficients"]
    tr, ho, st = summary["train"], summary["heldout"], summary["settings"]
    kt = ",\n        ".join(repr(float(v)) for v in c["K_theta"])
    kr = ",\n        ".join(repr(float(v)) for v in c["K_R"])
    text = f'''"""Coefficients of Eqs. (5)-(6) identified from blast-lite (generated file).

Written by ``cosim.aging.identify.write_coefficients_module`` from
``run_aging_fit`` with its default settings ({st["truth"]}, break-in kept:
{st["break_in"]}, {summary["train"]["n_profiles"]} training protocols, {st["days"]:g} days each);
regenerate with ``python -m cosim.aging.identify OUT_DIR --write-coefficients``.
``tests/test_aging_identify.py`` checks that a fresh identification reproduces them.

Regressors (cycle-averaged rate laws, see cosim.aging.linear): theta [1/C] or R [Ohm],
mean SOC, mean T [K], mean charging current I [A] (< 0), DOD; time in s.

Fit quality at generation: training rate R^2 {tr["r2_theta_rate"]:.3f} (theta), {tr["r2_R_rate"]:.3f} (R);
held-out rate R^2 {ho["r2_theta_rate"]:.3f} (theta), {ho["r2_R_rate"]:.3f} (R); held-out one-year
fade error <= {ho["q_final_abs_err_pp_max"]:.2f} points (max over the year {ho["q_max_abs_err_pp_max"]:.2f}),
resistance-rise error <= {ho["r_final_abs_err_pp_max"]:.2f} points.
"""
from ..cell import AgingCoefficients

IDENTIFIED = AgingCoefficients(
    K_theta=(
        {kt},
    ),
    K_R=(
        {kr},
    ),
)
'''
    p = Path(path)
    p.write_text(text)
    return p


def main(argv=None) -> int:
    """``python -m cosim.aging.identify OUT_DIR [--write-coefficients]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m cosim.aging.identify", description=main.__doc__)
    ap.add_argument("out_dir")
    ap.add_argument("--write-coefficients", action="store_true",
                    help="also rewrite cosim/aging/coefficients.py with the identified coefficients")
    args = ap.parse_args(argv)
    summary = run_aging_fit(args.out_dir)
    if args.write_coefficients:
        print("wrote", write_coefficients_module(summary))
    print(json.dumps({k: summary[k] for k in ("coefficients", "train")}, indent=2))
    h = {k: v for k, v in summary["heldout"].items() if k != "profiles"}
    print(json.dumps(h, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
