"""``cosim identify PLANT.fmu --map MAP.toml --out CELL.toml``: characterise a plant FMU
with the tests a cell lab runs, in co-simulation with this project's master, and write
the controller's cell file.

Experiments (canonical units through the port map; each a fresh plant instance in its own
:class:`~cosim.master.System` with a base step that suits it,
:mod:`cosim.identification.experiments`):

==========  ======  =====================================================================
experiment  step    schedule
==========  ======  =====================================================================
slow        30 s    rest 10 min; CC-CV discharge at I_probe to V_min; rest; CC-CV charge
                    at I_probe to V_max (coarse capacity Q0); rest 2 h; CC-CV discharge at
                    Q0/20 h to V_min; rest 2 h; CC-CV charge at Q0/20 h to V_max; rest
thermal     10 s    at rest: heater (fault-heat input, 1 W) on until T settles, off,
                    coolant +10 K (where [inputs.T_inf] exists); without [inputs.f] (1 s
                    steps): Joule heat of a charge-neutral +-I_charge_max square wave
                    (heat = I x measured overpotential) instead of the heater
pulses      1 s     at SOC 0.2, 0.5, 0.7 (via [initial.SOC]; else positioned by charge
                    counting): rest 120 s, 1C charge pulse 900 s, rest 1800 s; and, where
                    the plant has a coolant input, at +10 K: rest 120 s, 1C 60 s, rest 60 s
hysteresis  30 s    at SOC 0.5: 1C discharge by 10 % of Q, 1C charge back (SOC 0.5 reached
                    from below), rest 4 h; 1C charge by 10 %, 1C discharge back (from
                    above), rest 4 h
entropy     60 s    rest voltage at SOC 0.1 ... 0.9 at two temperatures
==========  ======  =====================================================================

Every current of every experiment passes the cycler's voltage-window limiter
(:class:`cosim.cycler.Cycler`, the measured-trend bound of :mod:`cosim.control.limits`
on both sides of [V_min, V_max]): a CC phase ends where the limiter would cut its current,
a CV phase holds V_min or V_max on the measured voltage, and near the ends each step's
charge shrinks, so that no measured sample leaves [V_min - 2 mV, V_max + 2 mV]; the
report states the largest excursion (per experiment and overall), and an experiment
stops with an error 20 mV beyond the window (``GUARD_V``: the limiter failed on that
plant).

Fits (:mod:`cosim.identification.fits`): capacity = charge of the low-rate CC-CV
charge between the low-rate CV ends; pseudo-OCV = mean of the low-rate charge and discharge
curves; R0 = resistance 1 s after a current step (the controller's period); the best
one-RC pair (and the gain a second pair would bring) on the pulses; m*cp and h*A from the
heater/coolant steps; dOCV/dT from the rest voltages (zeros and a warning where the rest
voltage does not change with temperature); the OCV hysteresis M = half the difference of
the two rest voltages at SOC 0.5 (approached from below and from above; e.g. Plett,
Battery Management Systems Vol. I, Sec. 2.7): where it is resolved (above 0.5 mV and
above 3 x what the rests left of the relaxation), the pulse fits carry a hysteresis term
(which does not relax at rest; without it the RC fit takes it as a large slow RC pair)
and the cell file's ocv_error_mV includes M (the controller's model has no hysteresis:
its rest voltage is off by up to M). I_probe = I_charge_max / 8 (the coarse
cycle that finds the capacity for the low rate; one 30 s step at I_probe moves a cell
with a 4C rating by 0.4 % SOC).

Ratings come from the user: ``[limits]`` in the port map (or ``limits=`` / ``--limit``):
V_min_V and V_max_V are required; I_charge_max_A, T_charge_max_K and T_safe_max_K default
to the project cell's values with a warning. Errors (a bad map, a missing [limits] key, a
plant that does not respond) raise :class:`IdentificationError` naming the file, key or
variable; the report of what was measured so far is written first.

The plant's SOC output is never used (a lab does not know the SOC either).
"""
from __future__ import annotations

import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from cosim.identification.experiments import ExperimentError, Phase, Run, run_phases
from cosim.identification.fits import (HysteresisFit, OcvFit, PulseFit, RcFit, ThermalFit,
                                          fit_hysteresis, fit_rc, fit_rc_hysteresis, fit_thermal,
                                          joule_heat, pseudo_ocv, pulse_r0)
from cosim.plant.portmap import LIMIT_KEYS, PlantMap, PortMapError

__all__ = ["identify", "Identification", "IdentificationError", "resolve_limits", "STEPS"]

#: base step [s] of each experiment
STEPS = {"slow": 30.0, "thermal": 10.0, "pulse": 1.0, "entropy": 60.0, "hysteresis": 30.0}
PULSE_SOCS = (0.2, 0.5, 0.7)
#: pulse and relaxation [s] at the reference temperature (the RC fit: a 1C pulse about as
#: long as the CC part of a fast charge, so that the one-RC pair describes the
#: polarisation the estimator sees while charging), and at the second temperature (R0 only)
PULSE_S, RELAX_S = 900.0, 1800.0
PULSE_T2_S, RELAX_T2_S = 60.0, 60.0
ENTROPY_SOCS = (0.1, 0.3, 0.5, 0.7, 0.9)
HEATER_W = 1.0
#: hysteresis test: SOC, charge moved before each approach [fraction of Q] (10 % is >> the
#: 0.5-2 % over which LFP hysteresis settles: 1/gamma for gamma 50-200), rest after each
#: approach [s] (4 h: 5 time constants of a 2600 s diffusion RC pair), the window over
#: which the rest's remaining drift is measured [s], and the resolution floor [V] (5 x the
#: ~0.1 mV of a cell-lab voltage channel)
HYST_SOC, HYST_MOVE, HYST_REST_S, HYST_WINDOW_S, HYST_FLOOR_V = 0.5, 0.10, 4 * 3600.0, 900.0, 5e-4
COOLANT_STEP_K = 10.0
SLOW_RATE_H = 20.0
#: a rest-voltage change below this over the temperature step counts as "no entropic
#: response" [V] (the voltage resolution of a cell-lab channel is ~0.1 mV; 20 uV is far
#: below what the thermal model could use: 2 uV/K x 1 A x 300 K = 0.6 mW)
ENTROPY_FLOOR_V = 2e-5
#: the first step of the probe current must move V_t by more than this [V]: 0.1 mV at
#: I_charge_max/8 is a resistance below 1 mOhm/A of rating - far below any cell's (even a
#: 100 Ah cell has ~0.3 mOhm at 12.5 A: 4 mV)
MIN_RESPONSE_V = 1e-4
#: an experiment stops with an error when a measured voltage is this far beyond the
#: window [V]: ten times the 2 mV the cycler's limiter holds (cosim/cycler.py), i.e. the
#: limiter has failed on this plant (a cell lab's safety cut-off)
GUARD_V = 0.02


class IdentificationError(RuntimeError):
    """Identification failed; ``identification`` holds what was measured, ``report`` the
    path of the report written."""

    def __init__(self, message, identification=None, report=None):
        super().__init__(message)
        self.identification = identification
        self.report = report


@dataclass
class Identification:
    """Everything ``cosim identify`` measured and fitted (see the module docstring)."""

    fmu: Path
    map_source: str
    limits: dict
    limit_sources: dict
    cell: dict = field(default_factory=dict)
    ocv: OcvFit | None = None
    thermal: ThermalFit | None = None
    pulses: list[PulseFit] = field(default_factory=list)
    pulses_T1: list[PulseFit] = field(default_factory=list)
    pulse_ref: PulseFit | None = None
    pulse_desc: str = ""
    rc1: RcFit | None = None
    rc2: RcFit | None = None
    hysteresis: HysteresisFit | None = None
    arrhenius_K: float | None = None
    mu_table: np.ndarray | None = None
    entropy_points: list = field(default_factory=list)
    entropy_identified: bool = False
    entropy_note: str = ""
    T_ambient: float = math.nan
    #: coolant temperature of the experiments [K]: the plant's own start value of [inputs.T_inf]
    T_inf0: float = math.nan
    heater_W: float = HEATER_W
    coolant_step_K: float = COOLANT_STEP_K
    slow_rate_h: float = SLOW_RATE_H
    warnings: list[str] = field(default_factory=list)
    error: str | None = None
    experiments: list[dict] = field(default_factory=list)
    runs: dict = field(default_factory=dict)
    wall_s: float = 0.0
    report_name: str = ""
    cell_path: Path | None = None

    @property
    def sim_hours(self) -> float:
        return sum(e["sim_h"] for e in self.experiments)

    @property
    def n_steps(self) -> int:
        return sum(e["steps"] for e in self.experiments)

    @property
    def excursion_V(self) -> tuple[float, float]:
        """(largest V_t - V_max, largest V_min - V_t) [V] over every sample of every
        experiment: > 0 where a measured voltage left the window."""
        over = [e["V_over_V"] for e in self.experiments if e.get("V_over_V") is not None]
        under = [e["V_under_V"] for e in self.experiments if e.get("V_under_V") is not None]
        return (max(over) if over else math.nan, max(under) if under else math.nan)

    def summary(self) -> dict:
        """The identified values (SI), for tables and JSON."""
        out = {"capacity_C": None if self.ocv is None else self.ocv.capacity_C,
               "R0_ohm": None if self.pulse_ref is None else self.pulse_ref.R0,
               "mCp_J_per_K": None if self.thermal is None else self.thermal.mCp,
               "hA_W_per_K": None if self.thermal is None else self.thermal.hA,
               "tau_RC_s": None if self.rc1 is None else self.rc1.tau[0],
               "R1_ohm": None if self.rc1 is None else self.rc1.R[0],
               "rc1_rms_mV": None if self.rc1 is None else self.rc1.rms_V * 1e3,
               "rc2_rms_mV": None if self.rc2 is None else self.rc2.rms_V * 1e3,
               "hysteresis_mV": None if self.hysteresis is None else self.hysteresis.M_V * 1e3,
               "hysteresis_detected": None if self.hysteresis is None else self.hysteresis.detected,
               "hysteresis_gamma": None if self.rc1 is None else self.rc1.hyst_gamma,
               "arrhenius_K": self.arrhenius_K, "entropy_identified": self.entropy_identified,
               "V_over_max_mV": self.excursion_V[0] * 1e3, "V_under_min_mV": self.excursion_V[1] * 1e3,
               "wall_s": self.wall_s, "sim_hours": self.sim_hours, "steps": self.n_steps}
        return out


def resolve_limits(pmap: PlantMap, overrides: Mapping[str, float] | None = None):
    """(limits, sources, warnings): [limits] of the map, overridden by ``overrides`` (CLI);
    V_min_V/V_max_V required, the others default to the project cell's values."""
    from cosim.cell import NOMINAL

    defaults = {"I_charge_max_A": NOMINAL.I_charge_max_A, "T_charge_max_K": NOMINAL.T_charge_max_K,
                "T_safe_max_K": NOMINAL.T_safe_max_K}
    lim, src, warn = {}, {}, []
    for k, v in pmap.limits.items():
        lim[k], src[k] = float(v), "map"
    for k, v in (overrides or {}).items():
        if k not in LIMIT_KEYS:
            raise PortMapError(f"unknown limit {k!r}; the keys are {', '.join(LIMIT_KEYS)}")
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise PortMapError(f"limit {k} = {v!r} must be a positive number")
        lim[k], src[k] = float(v), "cli"
    for k in ("V_min_V", "V_max_V"):
        if k not in lim:
            raise PortMapError(f"{pmap.source}: [limits] {k} is required (the cell's voltage "
                               f"window cannot be identified by simulation: give it in the map's "
                               f"[limits] table or with --limit {k}=...)")
    if not lim["V_min_V"] < lim["V_max_V"]:
        raise PortMapError(f"{pmap.source}: [limits] V_min_V = {lim['V_min_V']} must be below "
                           f"V_max_V = {lim['V_max_V']}")
    for k, v in defaults.items():
        if k not in lim:
            lim[k], src[k] = float(v), "default"
            warn.append(f"{pmap.source}: [limits] {k} not given: the project cell's {v:g} is used "
                        f"(check the cell's data sheet)")
    return {k: lim[k] for k in LIMIT_KEYS}, src, warn


def _coolant_start(pmap: PlantMap, fmu: Path) -> float | None:
    """The plant's own coolant temperature (start value of [inputs.T_inf]) [K]."""
    if not pmap.has("inputs", "T_inf"):
        return None
    from fmpy import read_model_description

    spec = pmap.spec("inputs", "T_inf")
    pmap.findings(fmu)  # sets the declared unit
    for v in read_model_description(str(fmu)).modelVariables:
        if v.name == spec.variable and v.start is not None:
            return spec.to_canonical().apply(float(v.start))
    return None


def identify(fmu: str | os.PathLike | None, pmap: PlantMap | str | os.PathLike,
             out: str | os.PathLike, *, limits: Mapping[str, float] | None = None,
             report: str | os.PathLike | None = None, steps: Mapping[str, float] | None = None,
             pulse_socs=PULSE_SOCS, entropy_socs=ENTROPY_SOCS, heater_W: float = HEATER_W,
             slow_rate_h: float = SLOW_RATE_H, verbose: bool = False) -> Identification:
    """Identify the plant and write the cell file ``out`` and its report (default
    ``<out stem>_report.md`` beside it). Returns the :class:`Identification`; raises
    :class:`IdentificationError` (after writing the report) or :class:`PortMapError`."""
    wall0 = time.perf_counter()
    if not isinstance(pmap, PlantMap):
        pmap = PlantMap.load(pmap)
    fmu = pmap.fmu_path(fmu)
    if not fmu.is_file():
        raise PortMapError(f"{pmap.source}: no FMU at {fmu}")
    errors = [f for f in pmap.findings(fmu) if f.level == "error"]
    if errors:
        raise PortMapError(f"{pmap.source} does not fit {fmu.name}:\n" + "\n".join(f"  {f}" for f in errors))
    lim, src, warn = resolve_limits(pmap, limits)
    st = dict(STEPS, **(steps or {}))
    out = Path(out)
    report = Path(report) if report is not None else out.with_name(out.stem + "_report.md")
    ident = Identification(fmu, str(pmap.source), lim, src, heater_W=heater_W, slow_rate_h=slow_rate_h,
                           report_name=report.name)
    ident.cell["name"] = f"identified from {fmu.name}"
    ident.warnings += warn
    for w in warn:
        warnings.warn(w, stacklevel=2)

    def say(msg):
        if verbose:
            print(f"  identify: {msg}", flush=True)

    def record(run: Run):
        ident.runs[run.name] = run
        n = len(run.t)
        ident.experiments.append({"name": run.name, "step_s": run.step_s,
                                  "sim_h": float(run.t[-1] - run.t[0]) / 3600.0 if n else 0.0,
                                  "steps": max(n - 1, 0),
                                  "V_over_V": float(run.V.max() - lim["V_max_V"]) if n else None,
                                  "V_under_V": float(lim["V_min_V"] - run.V.min()) if n else None})

    def fail(msg):
        ident.error = msg
        ident.wall_s = time.perf_counter() - wall0
        from cosim.identification.writer import write_report
        rp = write_report(report, ident)
        raise IdentificationError(f"{fmu.name} (map {pmap.source}): {msg}; report of what was "
                                  f"measured so far: {rp}", ident, rp)

    try:
        _slow(ident, pmap, fmu, st, record, say, fail)
        _thermal(ident, pmap, fmu, st, record, say, fail)
        _hysteresis(ident, pmap, fmu, st, record, say)
        _pulses(ident, pmap, fmu, st, record, say, fail, pulse_socs)
        _entropy(ident, pmap, fmu, st, record, say, fail, entropy_socs)
    except IdentificationError:
        raise
    except (ExperimentError, ValueError, PortMapError) as e:
        if isinstance(e, ExperimentError) and e.run is not None and ident.runs.get(e.run.name) is not e.run:
            record(e.run)
        fail(str(e))
    from cosim.identification.writer import write_cell_file, write_report

    ident.cell_path = write_cell_file(out, ident)
    ident.wall_s = time.perf_counter() - wall0
    write_report(report, ident)
    # the file must load as a cell file (a writer bug must not reach the controller)
    from cosim.cell import load_cell
    load_cell(out)
    return ident


# ---- the experiments ----------------------------------------------------------------------
def _no_response_hint(run: Run, pmap: PlantMap, phase: str) -> str | None:
    try:
        a, b = run.span(phase)
    except KeyError:
        return None
    V = run.V[a:b + 1]
    I = run.I[a]
    vi, vv = pmap.spec("inputs", "I").variable, pmap.spec("outputs", "V_t").variable
    if run.error and "no voltage response" in run.error:
        return (f"no voltage response to current: [outputs.V_t] {vv!r} changed by less than "
                f"{MIN_RESPONSE_V * 1e3:g} mV when [inputs.I] {vi!r} stepped to {I:+.4g} A (canonical): "
                f"{run.error}; check the map's variables")
    if V.size > 2 and np.ptp(V) < 1e-3:
        return (f"no voltage response to current: [outputs.V_t] {vv!r} stayed within "
                f"{np.ptp(V) * 1e3:.3f} mV of {V[0]:.4f} V over {run.step_s * (b - a):.0f} s while "
                f"[inputs.I] {vi!r} carried {I:+.4g} A (canonical): check the map's variables")
    if V.size > 2 and I > 0 and V[-1] > V[0] + 5e-3:
        return (f"the voltage rose from {V[0]:.4f} V to {V[-1]:.4f} V during a discharge at "
                f"{I:+.4g} A: is the sign in [inputs.I] ({vi!r}) right?")
    return None


def _window(ident) -> dict:
    """The voltage window of every experiment's cycler (its limiter) and the guard band
    beyond it at which an experiment stops with an error (module docstring)."""
    lo, hi = ident.limits["V_min_V"], ident.limits["V_max_V"]
    return {"window": (lo, hi), "v_guard": (lo - GUARD_V, hi + GUARD_V)}


def _slow(ident, pmap, fmu, st, record, say, fail):
    lim = ident.limits
    Vmin, Vmax = lim["V_min_V"], lim["V_max_V"]
    I_probe = lim["I_charge_max_A"] / 8.0
    T_inf0 = _coolant_start(pmap, fmu)
    ident.T_inf0 = T_inf0
    rate = ident.slow_rate_h

    def q0(ctx):
        return ctx["ch0_cc.charge_C"] + ctx["ch0_cv.charge_C"]

    def i_slow(ctx):
        return q0(ctx) / (rate * 3600.0)

    phases = [
        Phase("rest0", "rest", max_s=600.0),
        Phase("dis0_cc", "cc", current=I_probe, v_limit=Vmin, max_s=12 * 3600.0),
        Phase("dis0_cv", "cv", v_limit=Vmin, i_cut=I_probe / 20.0, max_s=6 * 3600.0),
        Phase("rest1", "rest", max_s=3600.0),
        Phase("ch0_cc", "cc", current=-I_probe, v_limit=Vmax, max_s=12 * 3600.0),
        Phase("ch0_cv", "cv", v_limit=Vmax, i_cut=I_probe / 20.0, max_s=6 * 3600.0),
        Phase("rest2", "rest", max_s=7200.0),
        Phase("slow_dis_cc", "cc", current=i_slow, v_limit=Vmin, max_s=2.5 * rate * 3600.0),
        Phase("slow_dis_cv", "cv", v_limit=Vmin, i_cut=lambda c: i_slow(c) / 10.0, max_s=12 * 3600.0),
        Phase("rest3", "rest", max_s=7200.0),
        Phase("slow_ch_cc", "cc", current=lambda c: -i_slow(c), v_limit=Vmax, max_s=2.5 * rate * 3600.0),
        Phase("slow_ch_cv", "cv", v_limit=Vmax, i_cut=lambda c: i_slow(c) / 10.0, max_s=12 * 3600.0),
        Phase("rest4", "rest", max_s=600.0),
    ]
    T_cmd = T_inf0 if T_inf0 is not None else 298.15
    say(f"slow: capacity and pseudo-OCV (C/{rate:g}, {st['slow']:g} s steps)")
    try:
        run = run_phases(pmap, fmu, "slow", phases, st["slow"], T_inf0=T_cmd, **_window(ident),
                         min_response_V=MIN_RESPONSE_V)
    except ExperimentError as e:
        if e.run is not None:
            record(e.run)
            for ph in ("dis0_cc", "ch0_cc"):
                hint = _no_response_hint(e.run, pmap, ph)
                if hint:
                    fail(hint)
        raise
    record(run)
    _, b = run.span("rest0")
    ident.T_ambient = float(run.T[b])  # the plant's own rest temperature
    if T_inf0 is None:
        ident.T_inf0 = ident.T_ambient
    ident.ocv = pseudo_ocv(run, Vmin, Vmax)
    ident.warnings += ident.ocv.notes
    say(f"slow: Q = {ident.ocv.capacity_C:.2f} C")


def _thermal(ident, pmap, fmu, st, record, say, fail):
    """Heater (fault-heat input) and coolant steps at rest; without [inputs.f], Joule heat
    of a charge-neutral +-I_charge_max square wave (10 s half period, 1 s steps), the
    heat computed from the measured current and voltage."""
    T0 = ident.T_inf0
    has_c = pmap.has("inputs", "T_inf")
    has_f = pmap.has("inputs", "f")
    has_soc = pmap.has("initial", "SOC")
    settle = dict(settle_K=0.005, settle_window_s=300.0, min_s=1200.0, max_s=10 * 3600.0)
    prefix = []
    if has_f:
        heat = Phase("heat", "rest", f=ident.heater_W, **settle)
        step = st["thermal"]
    else:
        amp = ident.limits["I_charge_max_A"]
        heat = Phase("heat", "square", current=amp, half_period_s=10.0, **settle)
        step = st["pulse"]
        if not has_soc:
            prefix = _position(pmap, ident, 0.5, ident.ocv.capacity_C / 3600.0)
        ident.warnings.append(f"{pmap.source}: no [inputs.f]: heat capacity and hA from the Joule heat "
                              f"of a +-{amp:g} A square wave (heat = I x overpotential, measured)")
    phases = prefix + [Phase("rest0", "rest", max_s=600.0, T_inf=T0), heat,
                       Phase("cool", "rest", f=0.0, **settle)]
    if has_c:
        phases.append(Phase("warm", "rest", T_inf=T0 + ident.coolant_step_K, **settle))
    say(f"thermal: {'heater %g W' % ident.heater_W if has_f else 'Joule heat'}"
        f"{' and coolant step' if has_c else ''}")
    run = run_phases(pmap, fmu, "thermal", phases, step, T_inf0=T0,
                     soc0=0.5 if has_soc else None,
                     T0=T0 if pmap.has("initial", "T") else None,
                     **_window(ident))
    record(run)
    if prefix:  # fit from the rest before the heat on
        run = _tail(run, "rest0")
    if has_f:
        ident.thermal = fit_thermal(run)
    else:
        q = joule_heat(run, "heat")
        ident.heater_W = float(np.mean(q[q != 0])) if np.any(q != 0) else 0.0
        ident.thermal = fit_thermal(run, heat=q)
    ident.coolant_step_K = ident.coolant_step_K if has_c else 0.0
    say(f"thermal: mCp = {ident.thermal.mCp:.4g} J/K, hA = {ident.thermal.hA:.4g} W/K")


def _tail(run: Run, phase: str) -> Run:
    """``run`` from the first sample of ``phase`` on."""
    from dataclasses import replace

    a, _ = run.span(phase)
    return replace(run, t=run.t[a:], V=run.V[a:], T=run.T[a:], I=run.I[a:], T_inf=run.T_inf[a:],
                   f=run.f[a:], phase=run.phase[a:],
                   soc_plant=None if run.soc_plant is None else run.soc_plant[a:])


def _position(pmap, ident, soc: float, I: float) -> list[Phase]:
    """Phases that bring the cell from any state to ``soc`` by charge counting from empty
    (for maps without [initial.SOC])."""
    Q = ident.ocv.capacity_C
    return [Phase("pos_dis_cc", "cc", current=I, v_limit=ident.limits["V_min_V"], max_s=12 * 3600.0),
            Phase("pos_dis_cv", "cv", v_limit=ident.limits["V_min_V"], i_cut=I / 20.0, max_s=6 * 3600.0),
            Phase("pos_rest", "rest", max_s=3600.0),
            Phase("pos_ch", "charge", current=-I, charge_C=soc * Q, max_s=12 * 3600.0),
            Phase("pos_rest2", "rest", max_s=7200.0)]


def _temperatures(ident, pmap):
    Ts = [ident.T_inf0]
    if pmap.has("inputs", "T_inf"):
        Ts.append(ident.T_inf0 + ident.coolant_step_K)
    return Ts


def _soak(ident, pmap, T) -> list[Phase]:
    """Without [initial.T]: rest at coolant T until the cell temperature settles."""
    if pmap.has("initial", "T") or abs(T - ident.T_inf0) < 1e-9:
        return []
    tau = ident.thermal.tau_s if ident.thermal is not None else 3600.0
    return [Phase("soak", "rest", T_inf=T, settle_K=0.002, settle_window_s=max(300.0, tau / 2),
                  min_s=3 * tau, max_s=max(12 * tau, 3600.0))]


def _pulses(ident, pmap, fmu, st, record, say, fail, socs):
    Q = ident.ocv.capacity_C
    I1C = Q / 3600.0
    o = ident.ocv
    Ts = _temperatures(ident, pmap)
    has_soc = pmap.has("initial", "SOC")
    if not has_soc:
        ident.warnings.append(f"{pmap.source}: no [initial.SOC]: each pulse experiment first "
                              f"positions the cell by charge counting from empty (slow at 1 s steps)")
    for j, T in enumerate(Ts):
        pulse_s, relax_s = (PULSE_S, RELAX_S) if j == 0 else (PULSE_T2_S, RELAX_T2_S)
        for s in socs:
            label = f"SOC {s:.1f}, {T - 273.15:.1f} degC"
            phases = (_soak(ident, pmap, T) + ([] if has_soc else _position(pmap, ident, s, I1C)) +
                      [Phase("rest0", "rest", max_s=120.0, T_inf=T),
                       Phase("pulse", "cc", current=-I1C, v_limit=ident.limits["V_max_V"], max_s=pulse_s,
                             timeout_ok=True),
                       Phase("relax", "rest", max_s=relax_s)])
            say(f"pulse: {label}")
            run = run_phases(pmap, fmu, f"pulse {label}", phases, st["pulse"], T_inf0=T,
                             soc0=s if has_soc else None,
                             T0=T if pmap.has("initial", "T") else None,
                             **_window(ident))
            record(run)
            p = pulse_r0(run, o.soc, o.ocv, Q, label, soc0=s)
            if not (p.R0 > 0):
                vv = pmap.spec("outputs", "V_t").variable
                fail(f"pulse at {label}: the voltage did not rise under a charge pulse "
                     f"(R0 = {p.R0:.3g} Ohm from [outputs.V_t] {vv!r})")
            ident.pulses.append(p)
    ident.pulses_T1 = [p for p in ident.pulses if abs(p.T_K - Ts[0]) < 2.0] or ident.pulses
    ident.pulse_ref = min(ident.pulses_T1, key=lambda p: abs(p.soc0 - 0.5))
    ident.pulse_desc = (f"1C charge for {PULSE_S:.0f} s then {RELAX_S:.0f} s rest at SOC "
                        f"{', '.join(f'{p.soc0:.2f}' for p in ident.pulses_T1)}")
    h = ident.hysteresis
    if h is not None and h.detected:
        ident.rc1 = fit_rc_hysteresis(ident.pulses_T1, Q, 1)
        ident.rc2 = fit_rc_hysteresis(ident.pulses_T1, Q, 2, gamma=ident.rc1.hyst_gamma)
    else:
        ident.rc1 = fit_rc(ident.pulses_T1, 1)
        ident.rc2 = fit_rc(ident.pulses_T1, 2)
    if len(Ts) == 2:
        Bs = []
        for s in range(len(socs)):
            p1, p2 = ident.pulses[s], ident.pulses[len(socs) + s]
            Bs.append(math.log(p1.R0 / p2.R0) / (1.0 / p1.T_K - 1.0 / p2.T_K))
        ident.arrhenius_K = float(np.mean(Bs))
    say(f"pulses: R0 = {ident.pulse_ref.R0 * 1e3:.3f} mOhm, 1 RC tau = {ident.rc1.tau[0]:.1f} s")


def _hysteresis(ident, pmap, fmu, st, record, say):
    """Rest voltage at HYST_SOC approached from below and from above (module docstring)."""
    Q = ident.ocv.capacity_C
    I1C = Q / 3600.0
    dq = HYST_MOVE * Q
    has_soc = pmap.has("initial", "SOC")
    rest = dict(max_s=HYST_REST_S)
    phases = ([] if has_soc else _position(pmap, ident, HYST_SOC, I1C)) + [
        Phase("rest0", "rest", max_s=120.0),
        Phase("down1", "charge", current=I1C, charge_C=dq, max_s=2 * dq / I1C),
        Phase("up1", "charge", current=-I1C, charge_C=dq, max_s=2 * dq / I1C),
        Phase("rest_up", "rest", **rest),
        Phase("up2", "charge", current=-I1C, charge_C=dq, max_s=2 * dq / I1C),
        Phase("down2", "charge", current=I1C, charge_C=dq, max_s=2 * dq / I1C),
        Phase("rest_down", "rest", **rest)]
    say(f"hysteresis: rest voltage at SOC {HYST_SOC:g} from below and from above")
    run = run_phases(pmap, fmu, f"hysteresis SOC {HYST_SOC:.1f}", phases, st["hysteresis"],
                     T_inf0=ident.T_inf0, soc0=HYST_SOC if has_soc else None,
                     T0=ident.T_inf0 if pmap.has("initial", "T") else None,
                     **_window(ident))
    record(run)
    ident.hysteresis = h = fit_hysteresis(run, HYST_SOC, HYST_MOVE, HYST_FLOOR_V, HYST_WINDOW_S)
    say(f"hysteresis: M = {h.M_V * 1e3:.3f} mV ({'resolved' if h.detected else 'not resolved'})")


def _entropy(ident, pmap, fmu, st, record, say, fail, socs):
    o = ident.ocv
    n = len(o.soc)
    if not pmap.has("inputs", "T_inf"):
        ident.mu_table = np.zeros(n)
        ident.entropy_note = ("not identified: the plant has no coolant input ([inputs.T_inf]) to "
                              "change its temperature at rest")
        ident.warnings.append(f"dOCV/dT: {ident.entropy_note}; zeros written")
        return
    if not pmap.has("initial", "SOC"):
        ident.mu_table = np.zeros(n)
        ident.entropy_note = "not identified: the map has no [initial.SOC] to place the cell at rest"
        ident.warnings.append(f"dOCV/dT: {ident.entropy_note}; zeros written")
        return
    Ts = _temperatures(ident, pmap)
    pts, dVs = [], []
    for s in socs:
        meas = []
        for T in Ts:
            phases = _soak(ident, pmap, T) + [Phase("rest", "rest", T_inf=T, max_s=600.0)]
            run = run_phases(pmap, fmu, f"entropy SOC {s:.1f}, {T - 273.15:.1f} degC", phases,
                             st["entropy"], T_inf0=T, soc0=s,
                             T0=T if pmap.has("initial", "T") else None, **_window(ident))
            record(run)
            meas.append((float(run.V[-1]), float(run.T[-1])))
        (V1, T1), (V2, T2) = meas
        if abs(T2 - T1) < 1.0:
            fail(f"entropy at SOC {s}: the coolant step moved the cell temperature by "
                 f"{T2 - T1:.3f} K only (check [inputs.T_inf])")
        pts.append((s, (V2 - V1) / (T2 - T1)))  # the SOC set through [initial.SOC]
        dVs.append(V2 - V1)
    ident.entropy_points = pts
    if max(abs(d) for d in dVs) < ENTROPY_FLOOR_V:
        ident.mu_table = np.zeros(n)
        ident.entropy_note = (f"the rest voltage did not change with temperature (largest change "
                              f"{max(abs(d) for d in dVs) * 1e6:.2f} uV over {Ts[1] - Ts[0]:.0f} K at SOC "
                              f"{', '.join(f'{s:.1f}' for s in socs)}): the plant shows no entropic "
                              f"coefficient")
        ident.warnings.append(f"dOCV/dT: {ident.entropy_note}; zeros written")
        return
    pts_sorted = sorted(pts)
    xs = np.array([p[0] for p in pts_sorted])
    ys = np.array([p[1] for p in pts_sorted])
    ident.mu_table = np.interp(o.soc, xs, ys)
    ident.entropy_identified = True
    ident.entropy_note = (f"rest voltage at {Ts[0] - 273.15:.1f} and {Ts[1] - 273.15:.1f} degC at "
                          f"{len(pts)} SOCs, linear between them, constant beyond")
    say("entropy: identified")
