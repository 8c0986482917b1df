"""``cosim check-plant FMU --map MAP.toml``: is this plant FMU usable by the controller?

Three stages, each reported line by line (PASS / FAIL / WARN / INFO / SKIP):

1. **FMU**: fmpy's ``validate_fmu`` on the model description. Its messages are WARN
   (``strict=True`` / ``--strict``: FAIL): stock exports (pythonfmu 0.7 writes an empty
   ``ModelStructure/InitialUnknowns``) run fine in the master and reach the open-loop test.
2. **Map**: the port map against the FMU (:meth:`PlantMap.findings`): mapped variables
   exist (with close matches when not), have the causality and type a signal needs, and
   units compatible with the canonical units.
3. **Open-loop sanity test** through the master with the map applied, in canonical units
   (I > 0 discharge, K, W), from ``soc0`` at the cell's ambient temperature:

   ============  =========  ===============================================================
   phase         duration   input
   ============  =========  ===============================================================
   rest          120 s      I = 0
   charge        300 s      I = -1C (1C of the controller's cell model)
   rest          60 s       I = 0
   fault heat    300 s      f = 5 W (if [inputs.f] is mapped)
   coolant step  300 s      T_inf = ambient + 10 K (if [inputs.T_inf] is mapped)
   ============  =========  ===============================================================

   Checks: the outputs at t = 0 already reflect the start parameters (see below); the
   initial SOC is the requested one; the rest voltage is inside the cell's window
   [V_min, V_max] - the map's ``[limits]`` when it has them (the plant's own ratings,
   with or without ``--cell``), else the controller's cell file - (a value far outside
   names the likely unit slip, e.g. mV); the rest temperature is plausible (within 15 K
   of ambient: catches degC read as K);
   charging raises SOC (by about 1C * 300 s / capacity) and the terminal voltage (a fall
   means the current sign is reversed); the fault heat and a warmer coolant raise the
   temperature (by at least half of what the controller's lumped thermal model predicts).

The thresholds come from the controller's cell model (``cosim.control.DEFAULT_MODEL``
unless another is given): the test says whether the plant is consistent with what the
controller assumes, which is what matters for running the controller against it.

Outputs at t = 0. Some plants (simple pythonfmu exports) apply their start parameters
only at their first step, so their outputs at t = 0 still show their own defaults. That
is detected physically over the first rest step (I = 0): an SOC output that moves
(zero current moves no charge), or a voltage or temperature that jumps by more than
:data:`JUMP_RATIO` times the change of the next step (a relaxation at rest changes by a
factor exp(h / tau) per step h, so the ratio needs a time constant below
h / ln(JUMP_RATIO), 0.6 s at 1 s; a cell's rest relaxation and thermal time constants
are longer, and a plant started from rest has nothing to relax at t = 0). It is a WARN
("outputs at t = 0 do not reflect the start parameters"); the initial SOC is then
checked after that first step. The controller loop copes:
:meth:`~cosim.plant.portmap.MappedPlant.connect_charger` starts with one rest step.

4. **Model mismatch** between the plant and the controller's model, measured in the same
   runs (plus rest runs at SOC 0.2, 0.5, 0.8 where the map has [initial.SOC]): capacity
   (from dSOC of the 1C charge), rest-voltage offset at three SOCs, R0 (1 s after the
   charge step, as ``cosim identify`` defines it), heat capacity and hA (fit of the
   lumped thermal model to the fault-heat and coolant phases). Each is compared with what
   the controller tolerates (:func:`mismatch_thresholds`); a WARN above it says to run
   ``cosim identify``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.plant.portmap import PlantMap, PortMapError

__all__ = ["JUMP_RATIO", "MISMATCH_SOCS", "PHASES", "Check", "PlantReport", "check_plant",
           "mismatch_thresholds", "stale_start"]
MISMATCH_SOCS = (0.2, 0.5, 0.8)
#: first-step change / second-step change at rest beyond which it is not a relaxation
JUMP_RATIO = 5.0
#: smallest first-step jumps reported (a voltage sensor's resolution, 0.1 K, 1e-4 SOC)
JUMP_MIN = {"V_t": 1e-3, "T": 0.1, "SOC": 1e-4}

#: (name, start [s], end [s]) of the open-loop test phases
PHASES = (("rest", 0.0, 120.0), ("charge", 120.0, 420.0), ("rest2", 420.0, 480.0),
          ("fault", 480.0, 780.0), ("coolant", 780.0, 1080.0))
FAULT_W = 5.0
COOLANT_STEP_K = 10.0


@dataclass
class Check:
    """One line of the report: ``status`` PASS, FAIL, WARN, INFO or SKIP."""

    name: str
    status: str
    message: str

    def __str__(self):
        return f"{self.status:5s} {self.name}: {self.message}"


@dataclass
class PlantReport:
    fmu: Path
    map: Path | None
    checks: list[Check] = field(default_factory=list)
    #: measured values of the sanity test (SI, canonical): e.g. "V_rest", "dSOC_charge"
    values: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not any(c.status == "FAIL" for c in self.checks)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.status == "FAIL"]

    def add(self, name, status, message):
        self.checks.append(Check(name, status, message))

    def text(self) -> str:
        head = f"check-plant {self.fmu}" + (f" with map {self.map}" if self.map else "")
        lines = [head] + [f"  {c}" for c in self.checks]
        n_fail = len(self.failed())
        lines.append(f"  result: {'OK' if self.ok else f'{n_fail} check(s) FAILED'}")
        return "\n".join(lines)


def _phase_index(t: np.ndarray, time: float) -> int:
    """Index of the last sample at or before ``time``."""
    return int(np.searchsorted(t, time + 1e-9) - 1)


def check_plant(fmu: str | os.PathLike, pmap: PlantMap | str | os.PathLike, *,
                soc0: float = 0.5, model=None, step: float = 1.0, strict: bool = False,
                cell_file: str | os.PathLike | None = None) -> PlantReport:
    """Check ``fmu`` against the port map ``pmap`` (a :class:`PlantMap` or a TOML path);
    see the module docstring. Never raises for a bad FMU or map: problems are FAIL lines.
    ``strict``: fmpy validation messages are FAIL (default WARN); ``cell_file``: named in
    the report as the controller's cell file (``model`` is built from it by the CLI)."""
    from cosim.control import DEFAULT_MODEL

    m = DEFAULT_MODEL if model is None else model
    fmu = Path(fmu)
    rep = PlantReport(fmu, None)
    rep.add("controller model", "INFO", f"cell file {cell_file if cell_file else 'cosim/data/lfp_1p1ah.toml (default)'}: "
                                        f"Q = {m.Q_C:.5g} C, R0 = {m.R0 * 1e3:.4g} mOhm, window "
                                        f"[{m.V_min}, {m.V_max}] V")
    if not isinstance(pmap, PlantMap):
        rep.map = Path(pmap)
        try:
            pmap = PlantMap.load(pmap)
        except PortMapError as e:
            rep.add("map", "FAIL", str(e))
            return rep
    else:
        rep.map = pmap.path
    if not fmu.is_file():
        rep.add("fmu", "FAIL", f"no FMU at {fmu}")
        return rep
    # 1. the FMU: a damaged archive is a FAIL whatever --strict says (nothing can run it)
    from cosim.fmu import archive

    try:
        archive.verify_data(fmu)
    except (archive.FmuArchiveError, OSError) as e:
        rep.add("fmu", "FAIL", str(e))
        return rep
    from fmpy.validation import validate_fmu

    try:
        problems = validate_fmu(str(fmu))
    except Exception as e:  # noqa: BLE001 - report, do not crash
        problems = [f"cannot be read: {type(e).__name__}: {e}"]
    if problems:
        for p in problems:
            rep.add("fmu", "FAIL" if strict else "WARN",
                    f"fmpy validate_fmu: {p}" + ("" if strict else " (the master may still run it; "
                                                 "--strict makes this a FAIL)"))
    else:
        rep.add("fmu", "PASS", "fmpy validate_fmu: no messages")
    # 2. the map
    try:
        findings = pmap.findings(fmu)
    except Exception as e:  # noqa: BLE001
        rep.add("map", "FAIL", f"cannot read the model description: {e}")
        return rep
    level = {"error": "FAIL", "warning": "WARN", "info": "INFO"}
    for f in findings:
        rep.add(f"map {f.key}", level[f.level], f.message)
    if not any(f.level == "error" for f in findings):
        mapped = ", ".join(f"{sig}<-{s.variable}" for (sec, sig), s in pmap.ports.items()
                           if sec in ("inputs", "outputs"))
        rep.add("map", "PASS", f"all mapped variables fit ({mapped})")
    for sig, what in (("T_inf", "cooling input: Mode 2 cannot command the coolant"),
                      ("f", "fault-heat input: fault injection is not possible")):
        if not pmap.has("inputs", sig):
            rep.add(f"map [inputs.{sig}]", "WARN", f"not mapped - no {what}")
    if not rep.ok:
        rep.add("open-loop test", "SKIP", "fix the FAIL lines above first")
        return rep
    # 3. the open-loop sanity test
    _sanity_test(rep, fmu, pmap, m, soc0, step)
    return rep


def _window(pmap: PlantMap, m) -> tuple[float, float, str]:
    """(V_min, V_max, source): the map's [limits] where given, else the controller's model."""
    lim = pmap.limits
    if "V_min_V" in lim or "V_max_V" in lim:
        return lim.get("V_min_V", m.V_min), lim.get("V_max_V", m.V_max), "the map's [limits]"
    return m.V_min, m.V_max, "the controller's cell file"


def stale_start(signals: dict[str, np.ndarray]) -> dict[str, tuple[float, float]]:
    """The outputs whose first rest step (zero current from t = 0) the rest dynamics
    cannot explain (see the module docstring): {name: (value at t = 0, after the first
    step)} from canonical ``signals`` {"V_t": ..., "T": ..., "SOC": ...} (at least three
    samples each, one step apart, at zero current)."""
    out = {}
    for name, x in signals.items():
        if x is None or len(x) < 3:
            continue
        d1, d2 = abs(float(x[1] - x[0])), abs(float(x[2] - x[1]))
        if not (math.isfinite(d1) and math.isfinite(d2)) or d1 <= JUMP_MIN[name]:
            continue
        if name == "SOC" or d1 > JUMP_RATIO * d2:  # at rest no charge moves at all
            out[name] = (float(x[0]), float(x[1]))
    return out


def _sanity_test(rep: PlantReport, fmu: Path, pmap: PlantMap, m, soc0: float, step: float):
    from cosim.blocks import Signal
    from cosim.master import CosimError, System

    T_amb = m.T_ambient
    I1C = m.one_C
    has_f, has_tinf = pmap.has("inputs", "f"), pmap.has("inputs", "T_inf")
    has_soc = pmap.has("outputs", "SOC")
    end = PHASES[-1][2] if has_tinf else (PHASES[-2][2] if has_f else PHASES[2][2])
    try:
        mp = pmap.instantiate(fmu, "plant", soc0=soc0 if pmap.has("initial", "SOC") else None,
                              T0=T_amb if pmap.has("initial", "T") else None,
                              debug_logging=True)  # pythonfmu FMUs forward errors only then
        if not pmap.has("initial", "SOC"):
            rep.add("initial SOC", "INFO", f"no [initial.SOC] in the map: the plant starts from its "
                                           f"own start value (requested {soc0} not applied)")
        if not pmap.has("initial", "T"):
            rep.add("initial T", "INFO", "no [initial.T] in the map: the plant starts from its own "
                                         "start temperature")
    except Exception as e:  # noqa: BLE001
        rep.add("open-loop test", "FAIL", f"cannot instantiate the plant block: {e}")
        return
    s = System(step)
    s.add(mp.block)
    s.add(Signal("current", lambda t: -I1C if 120.0 <= t < 420.0 else 0.0, "I", "A"))
    mp.connect_input(s, "current.I", "I")
    if has_f:
        s.add(Signal("fault", lambda t: FAULT_W if 480.0 <= t < 780.0 else 0.0, "f", "W"))
        mp.connect_input(s, "fault.f", "f")
    if has_tinf:
        s.add(Signal("coolant", lambda t: T_amb + (COOLANT_STEP_K if t >= 780.0 else 0.0), "T_inf", "K"))
        mp.connect_input(s, "coolant.T_inf", "T_inf")
    try:
        r = s.run(end)
    except CosimError as e:
        rep.add("open-loop test", "FAIL", f"the run failed: {e}")
        return
    finally:
        s.close()
    t = r.time
    V = mp.signal(r, "V_t")
    T = mp.signal(r, "T")
    soc = mp.signal(r, "SOC") if has_soc else None
    k_rest, k_charge, k_rest2 = (_phase_index(t, x) for x in (120.0, 420.0, 480.0))
    v = rep.values
    v.update(V_rest=float(V[k_rest]), T_rest=float(T[k_rest]), V_charged=float(V[k_charge]))

    # outputs at t = 0: do they reflect the start parameters?
    stale = stale_start({"V_t": V, "T": T, "SOC": soc})
    k0 = 1 if stale else 0  # the initial state: after the first rest step when stale
    if stale:
        fmt = {"V_t": lambda x: f"{x:.4f} V", "T": lambda x: f"{x - 273.15:.2f} degC",
               "SOC": lambda x: f"{x:.4f}"}
        moved = ", ".join(f"{n} {fmt[n](a)} -> {fmt[n](b)}" for n, (a, b) in stale.items())
        v["stale_start"] = 1.0
        rep.add("initial outputs", "WARN",
                f"outputs at t = 0 do not reflect the start parameters: {moved} over the first "
                f"{float(t[1] - t[0]):g} s step with zero current, which the rest dynamics cannot "
                f"explain (no charge moves at rest; a relaxation would change by at most "
                f"{JUMP_RATIO:g} x the next step's change). The plant applies its start "
                f"parameters at its first step (as simple pythonfmu exports do): read its initial "
                f"state after one rest step. MappedPlant.connect_charger starts the loop with one "
                f"rest step at zero current, so the estimator starts from a real rest voltage")
    else:
        v["stale_start"] = 0.0
    if has_soc:
        v["SOC_0"] = float(soc[k0])
        if pmap.has("initial", "SOC"):
            ok = abs(soc[k0] - soc0) < 0.01
            when = "SOC(0)" if k0 == 0 else f"SOC after the first step ({t[k0]:g} s)"
            rep.add("initial SOC", "PASS" if ok else "FAIL",
                    f"{when} = {soc[k0]:.4f} for a requested {soc0:.4f}" +
                    ("" if ok else f": check the unit of [initial.SOC] ({pmap.spec('initial', 'SOC').variable})"))
    # rest voltage, at the SOC really used
    V_lo, V_hi, window_src = _window(pmap, m)
    vr = V[k_rest]
    if has_soc:
        soc_used = f"SOC {soc[k0]:.4f}" + ("" if pmap.has("initial", "SOC") else " (the plant's own start value)")
    elif pmap.has("initial", "SOC"):
        soc_used = f"SOC {soc0} (requested; no [outputs.SOC] to confirm)"
    else:
        soc_used = "the plant's own start SOC (unknown: no [outputs.SOC])"
    v["SOC_used"] = float(soc[k0]) if has_soc else (soc0 if pmap.has("initial", "SOC") else math.nan)
    v["V_window_min"], v["V_window_max"] = V_lo, V_hi
    if V_lo <= vr <= V_hi:
        rep.add("rest voltage", "PASS", f"V_t = {vr:.4f} V after 120 s rest at {soc_used}, inside "
                                        f"[{V_lo}, {V_hi}] V ({window_src})")
    else:
        hint = ""
        if V_lo <= vr * 1e-3 <= V_hi:
            hint = f": {vr:.1f} looks like mV - set unit = \"mV\" in [outputs.V_t]"
        elif not math.isfinite(vr) or vr <= 0:
            hint = ": check [outputs.V_t] (variable and unit)"
        rep.add("rest voltage", "FAIL", f"V_t = {vr:.6g} V at rest at {soc_used} is outside "
                                        f"[{V_lo}, {V_hi}] V ({window_src}){hint}")
    # rest temperature
    tr = T[k_rest]
    if abs(tr - T_amb) <= 15.0:
        rep.add("rest temperature", "PASS", f"T = {tr - 273.15:.2f} degC at rest (ambient "
                                            f"{T_amb - 273.15:.2f} degC)")
    else:
        hint = ""
        if abs(tr + 273.15 - T_amb) <= 15.0:
            hint = ": looks like degC read as K - set unit = \"degC\" in [outputs.T]"
        elif abs(tr - 273.15 - T_amb) <= 15.0:
            hint = ": looks like K read as degC - set unit = \"K\" in [outputs.T]"
        rep.add("rest temperature", "FAIL", f"T = {tr:.6g} K at rest, not within 15 K of the "
                                            f"ambient {T_amb} K{hint}")
    # charging
    sign_hint = (f"; the charge was I = {-I1C:.4g} A canonical = "
                 f"{pmap.spec('inputs', 'I').from_canonical().apply(-I1C):.4g} "
                 f"{pmap.spec('inputs', 'I').fmu_unit or 'A'} as {pmap.spec('inputs', 'I').variable}: "
                 f"is the sign in [inputs.I] right?")
    if has_soc:
        dsoc = float(soc[k_charge] - soc[k_rest])
        expect = I1C * 300.0 * m.theta0
        v["dSOC_charge"] = dsoc
        v["dSOC_expected"] = expect
        if dsoc <= 0:
            rep.add("charging raises SOC", "FAIL", f"SOC changed by {dsoc:+.4f} during 300 s of "
                                                   f"1C charge{sign_hint}")
        elif 0.5 * expect <= dsoc <= 2.0 * expect:
            rep.add("charging raises SOC", "PASS", f"dSOC = {dsoc:+.4f} over 300 s at 1C "
                                                   f"(controller model: {expect:+.4f})")
        else:
            rep.add("charging raises SOC", "WARN", f"dSOC = {dsoc:+.4f} over 300 s at 1C, the "
                                                   f"controller's model expects {expect:+.4f}: the "
                                                   f"capacity (or the current scale) differs by more "
                                                   f"than a factor 2")
    else:
        rep.add("charging raises SOC", "SKIP", "no [outputs.SOC] in the map")
    dv = float(V[k_charge] - V[k_rest])
    v["dV_charge"] = dv
    if dv > 0:
        rep.add("charging raises voltage", "PASS", f"V_t {V[k_rest]:.4f} V -> {V[k_charge]:.4f} V")
    else:
        rep.add("charging raises voltage", "FAIL", f"V_t {V[k_rest]:.4f} V -> {V[k_charge]:.4f} V "
                                                   f"during the charge{sign_hint}")
    # heating
    tau = m.mCp / m.hA

    def heating(name, k0, k1, step_eq, T_inf0, what):
        # effect of the stimulus = T(end) - what the lumped model predicts without it
        # (relaxation from T(k0) towards the coolant T_inf0); expected effect: the step of
        # the equilibrium temperature step_eq [K] times (1 - exp(-300 s / tau))
        T0, T1 = float(T[k0]), float(T[k1])
        baseline = T_inf0 + (T0 - T_inf0) * math.exp(-300.0 / tau)
        effect = T1 - baseline
        expect = step_eq * (1.0 - math.exp(-300.0 / tau))
        v[f"dT_{name}"] = effect
        v[f"dT_{name}_expected"] = expect
        text = (f"T {T0 - 273.15:.2f} -> {T1 - 273.15:.2f} degC in 300 s: {effect:+.2f} K above "
                f"the relaxation without it (controller model: {expect:+.2f} K)")
        if effect >= 0.5 * expect:
            rep.add(f"{what} raises temperature", "PASS", text)
        elif effect > 0:
            rep.add(f"{what} raises temperature", "WARN", text + ": heat capacity or cooling differ")
        else:
            rep.add(f"{what} raises temperature", "FAIL", text + f": check the unit and sign of [inputs."
                                                                 f"{'f' if name == 'fault' else 'T_inf'}]")

    if has_f:
        heating("fault", k_rest2, _phase_index(t, 780.0), FAULT_W / m.hA, T_amb, "fault heat")
    else:
        rep.add("fault heat raises temperature", "SKIP", "no [inputs.f] in the map")
    if has_tinf:
        heating("coolant", _phase_index(t, 780.0), _phase_index(t, 1080.0), COOLANT_STEP_K, T_amb,
                "warmer coolant")
    else:
        rep.add("warmer coolant raises temperature", "SKIP", "no [inputs.T_inf] in the map")
    _mismatch(rep, fmu, pmap, m, t, V, T, soc, k_rest, step)


def mismatch_thresholds(m, *, f_th: float = 2.0, soc_tol: float = 0.01, v_margin: float = 2e-3,
                        soc_span: float = 0.78) -> dict:
    """Largest plant/model mismatch the controller tolerates, derived from its own model
    ``m`` (a :class:`~cosim.control.CellModel`) and its accuracy targets:

    * capacity: a charge over ``soc_span`` (0.2 -> 0.98) ends within ``soc_tol`` of the
      target by coulomb counting: |dQ/Q| <= soc_tol / soc_span (1.28 %);
    * rest voltage at SOC s: the estimator reads an offset dV as a SOC error
      dV / (dOCV/dSOC): |dV| <= soc_tol * dOCV/dSOC(s), at least 1 mV (a smaller offset is
      below a cell-lab channel's voltage accuracy);
    * R0: the one-step voltage prediction at the charge-current limit stays within the
      ``v_margin`` (2 mV) of the V_max limit: |dR0| <= v_margin / I_charge_max;
    * hA: the fault observer reads dhA * (T - T_inf) as fault heat; up to the safety limit
      that stays below half its threshold: |dhA| <= f_th / 2 / (T_safe_max - T_ambient);
    * heat capacity: the observer reads dmCp * dT/dt as fault heat; with the fastest
      fault-free heating I_max^2 R0 / mCp: |dmCp / mCp| <= f_th / 2 / (I_max^2 R0).

    Returns {name: (relative or absolute tolerance, explanation)}; ``"V_offset"`` is a
    function of SOC [V].
    """
    I_max = m.I_charge_max
    out = {
        "capacity": (soc_tol / soc_span, f"a {soc_span:.2f} SOC charge ends within {soc_tol} of "
                                         f"its target by coulomb counting"),
        "R0": (v_margin / (I_max * m.R0), f"the one-step voltage prediction at {I_max:.3g} A stays "
                                           f"within {v_margin * 1e3:g} mV of V_max"),
        "hA": (f_th / 2.0 / ((m.T_safe_max - m.T_ambient) * m.hA),
               f"the observer's heat error up to {m.T_safe_max - 273.15:.0f} degC stays below "
               f"{f_th / 2:g} W (half its threshold)"),
        "mCp": (f_th / 2.0 / (I_max ** 2 * m.R0), f"the observer's heat error at the fastest "
                                                   f"fault-free heating stays below {f_th / 2:g} W"),
        "V_offset": (lambda s: max(1e-3, soc_tol * abs(m.cell.docv_dsoc(s))),
                     f"the estimator's SOC error from the offset stays below {soc_tol}"),
    }
    return out


def _mismatch(rep, fmu, pmap, m, t, V, T, soc, k_rest, step):
    """Plant vs controller model: capacity, rest voltage at three SOCs, R0, mCp, hA."""
    from cosim.identification.fits import _thermal_sim

    tol = mismatch_thresholds(m)
    over = []
    v = rep.values

    def line(name, rel, key, what):
        lim, why = tol[key]
        v[f"mismatch_{key}_rel"] = rel
        v[f"mismatch_{key}_tol"] = lim
        text = f"{what}: {rel * 100:+.1f} % (controller tolerates +-{lim * 100:.1f} %: {why})"
        if abs(rel) > lim:
            over.append(name)
            rep.add(f"model mismatch {name}", "WARN", text)
        else:
            rep.add(f"model mismatch {name}", "PASS", text)

    # capacity from the 1C charge
    if soc is not None and v.get("dSOC_charge", 0) > 0:
        Q_plant = m.one_C * 300.0 / v["dSOC_charge"]
        line("capacity", Q_plant / m.Q_C - 1.0, "capacity",
             f"plant {Q_plant:.5g} C vs model {m.Q_C:.5g} C")
    else:
        rep.add("model mismatch capacity", "SKIP", "needs [outputs.SOC] and a charge that raised it")
    # R0: 1 s after the charge step (the controller's period), model OCV change removed
    k1 = k_rest + 1
    if k1 < len(V):
        dt1 = float(t[k1] - t[k_rest])
        s0 = float(soc[k_rest]) if soc is not None else None
        docv = 0.0 if s0 is None else float(m.cell.ocv(s0 + m.one_C * dt1 * m.theta0) - m.cell.ocv(s0))
        R0_plant = (float(V[k1] - V[k_rest]) - docv) / m.one_C
        v["R0_plant"] = R0_plant
        line("R0", R0_plant / m.R0 - 1.0, "R0", f"plant {R0_plant * 1e3:.4g} mOhm ({dt1:g} s after a 1C "
                                                f"charge step) vs model {m.R0 * 1e3:.4g} mOhm")
    # rest voltage at three SOCs
    pts = []
    if pmap.has("initial", "SOC"):
        for s in MISMATCH_SOCS:
            try:
                V_rest = _rest_voltage(fmu, pmap, m, s)
            except Exception as e:  # noqa: BLE001 - a report line, not a crash
                rep.add("model mismatch rest voltage", "WARN", f"rest run at SOC {s} failed: {e}")
                continue
            pts.append((s, V_rest))
    elif soc is not None:
        pts.append((float(soc[k_rest]), float(V[k_rest])))
    if pts:
        f_tol, why = tol["V_offset"]
        parts, bad = [], False
        for s, Vr in pts:
            off = Vr - float(m.cell.ocv(s))
            v[f"V_offset_mV_soc{s:.2f}"] = off * 1e3
            lim = f_tol(s)
            bad |= abs(off) > lim
            parts.append(f"{off * 1e3:+.1f} mV at SOC {s:.2f} (tolerated +-{lim * 1e3:.1f})")
        text = "plant rest voltage - model OCV: " + ", ".join(parts) + f" ({why})"
        if bad:
            over.append("rest voltage")
        rep.add("model mismatch rest voltage", "WARN" if bad else "PASS", text)
    else:
        rep.add("model mismatch rest voltage", "SKIP", "needs [initial.SOC] or [outputs.SOC]")
    # heat capacity and hA from the fault-heat and coolant phases
    if pmap.has("inputs", "f"):
        k0 = _phase_index(t, 480.0)
        k_end = len(T) - 1
        h = float(t[1] - t[0])
        tt = t[k0:k_end]
        f_seq = np.where((tt >= 480.0) & (tt < 780.0), FAULT_W, 0.0)
        Tinf_seq = m.T_ambient + np.where(tt >= 780.0, COOLANT_STEP_K if pmap.has("inputs", "T_inf") else 0.0, 0.0)
        T_seg = T[k0:k_end + 1]
        from scipy import optimize

        def resid(p):
            return _thermal_sim(float(T_seg[0]), Tinf_seq, f_seq, h, math.exp(p[0]), math.exp(p[1])) - T_seg

        sol = optimize.least_squares(resid, [math.log(m.mCp), math.log(m.hA)])
        mCp_p, hA_p = math.exp(sol.x[0]), math.exp(sol.x[1])
        v["mCp_plant"], v["hA_plant"] = mCp_p, hA_p
        line("heat capacity", mCp_p / m.mCp - 1.0, "mCp", f"plant {mCp_p:.4g} J/K vs model {m.mCp:.4g} J/K")
        line("hA", hA_p / m.hA - 1.0, "hA", f"plant {hA_p:.4g} W/K vs model {m.hA:.4g} W/K")
    else:
        rep.add("model mismatch thermal", "SKIP", "needs [inputs.f]")
    if over:
        rep.add("model mismatch", "WARN", f"{', '.join(over)} beyond what the controller tolerates: run "
                                          f"`cosim identify {fmu} --map {pmap.source} --out CELL.toml` "
                                          f"and give the controller --cell CELL.toml")


def _rest_voltage(fmu, pmap, m, soc0: float) -> float:
    """Rest voltage of a fresh plant instance at ``soc0`` (two 60 s steps at rest)."""
    from cosim.blocks import Constant
    from cosim.master import System

    mp = pmap.instantiate(fmu, "plant", soc0=soc0, T0=m.T_ambient if pmap.has("initial", "T") else None)
    s = System(60.0)
    s.add(mp.block)
    s.add(Constant("zero", I=0.0))
    mp.connect_input(s, "zero.I", "I")
    try:
        r = s.run(120.0, progress=False)
    finally:
        s.close()
    return float(mp.signal(r, "V_t")[-1])
