"""Scenario files: one closed-loop charging co-simulation described in TOML.

``cosim simulate SCENARIO.toml --out DIR`` checks the file, builds the
:class:`~cosim.master.System` (plant FMU + charger), runs it and writes ``DIR/result.csv``
(FMI cross-check layout), ``DIR/summary.json`` and a copy of the scenario, also when
the simulation fails (then with what was recorded up to the failure, and the error).

Format (every table but ``[system]`` optional; units in the key names)::

    [scenario]
    name = "lq-charge-fault"      # label (default: the file name)
    description = "..."

    [system]
    step_s = 1.0                  # base step [s], 0 < step_s <= 3600 (default 1)
    t_end_s = 7200.0              # end time [s] (required), a multiple of step_s
    method = "gauss-seidel"       # or "jacobi"
    check_finite = true           # stop on NaN/Inf signals

    [plant]
    fmu = "Battery.fmu"           # relative to this file (default: the project's plant FMU)
    fmi_version = "2.0"           # of the project's plant when fmu is not given: "2.0", "3.0"
    interface = "cs"              # "cs" or "me"
    solver = "auto"               # me: "auto", "dopri5" or "rosenbrock" (stiff FMUs)
    isolate = false               # run the FMU in a worker process (foreign FMUs)
    timeout_s = 60.0              # with isolate: longest FMU call [s]
    soc0 = 0.6                    # initial SOC [1], 0..1 (project's plant: default 0.5)
    T0_K = 298.15                 # initial cell temperature [K], 233.15..373.15
    capacity_Ah = 1.089           # plant capacity [Ah], > 0 (default: the nominal cell)
    R0_ohm = 0.025                # plant series resistance [Ohm], > 0 (default: nominal)
    [plant.start]                 # other start values by FMU variable name
    h = 21.04

    [controller]
    kind = "lq"                   # "lq", "cccv", "constant" or "none"
    soc_target = 0.98             # lq/cccv: charge target, 0 < soc_target <= 1
    c_rate = 1.0                  # cccv: constant-current rate [C], 0 < c_rate <= 10
    dod = 0.38                    # lq: depth of discharge the LQ design assumes, 0..1
    f_th_W = 2.0                  # lq/cccv: fault threshold of the observer [W], > 0
    current_A = -1.089            # constant: the current (I < 0 charges) [A], -100..100
    T_inf_K = 298.15              # constant: coolant temperature [K]

    [[events]]                    # set a variable at a time (faults, parameter changes)
    time_s = 600.0                # 0 <= time_s <= t_end_s, on the step grid
    target = "plant.f"            # "block.variable" (blocks: plant, charger)
    value = 3.0                   # a number or true/false

    [[stop]]                      # stop conditions
    signal = "plant.SOC"
    op = ">="                     # >=, >, <=, <, ==, !=
    value = 0.98

    [record]
    signals = ["plant.SOC", "plant.T"]   # default: all signals
    every = 1                     # record every N base steps, N >= 1

Each mistake is a :class:`cosim.config.ConfigError` naming the file, the key and the
allowed range, e.g. ``scenario.toml: plant.soc0 = 1.2 is out of range; allowed:
0 <= soc0 <= 1``; keys and values that need the FMU (``plant.start`` names, event
targets, stop and record signals) are checked against it before the run starts.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import (AnyOf, Array, Boolean, ConfigError, Integer, Map, Number, String, Table,
                     check, load_toml, suggest)
from .fmu.model_exchange import SOLVERS

__all__ = ["SCHEMA", "Scenario", "load_scenario", "parse_scenario", "build_system",
           "run_scenario"]

_OPS = (">=", ">", "<=", "<", "==", "!=")
_TARGET = r"[A-Za-z_][A-Za-z0-9_]*\.[^.\s].*"

SCHEMA = Table({
    "scenario": Table({
        "name": String(doc="label of the run"),
        "description": String(nonempty=False),
    }),
    "system": Table({
        "step_s": Number(gt=0, max=3600, unit="s", default=1.0),
        "t_end_s": Number(gt=0, max=10 * 365 * 86400.0, unit="s", required=True,
                          doc="end time of the run"),
        "method": String(choices=("gauss-seidel", "jacobi"), default="gauss-seidel"),
        "check_finite": Boolean(default=True),
    }, required=True),
    "plant": Table({
        "fmu": String(doc="path of the plant FMU, relative to the scenario file"),
        "fmi_version": String(choices=("2.0", "3.0"), default="2.0"),
        "interface": String(choices=("cs", "me"), default="cs"),
        "solver": String(choices=SOLVERS, default="auto",
                         doc="Model Exchange integrator (see cosim.fmu.FmuBlock)"),
        "isolate": Boolean(default=False),
        "timeout_s": Number(gt=0, unit="s", default=60.0),
        "soc0": Number(min=0.0, max=1.0, doc="initial SOC (default 0.5 for the project's plant)"),
        "T0_K": Number(min=233.15, max=373.15, unit="K"),
        "capacity_Ah": Number(gt=0.0, max=10000.0, unit="Ah"),
        "R0_ohm": Number(gt=0.0, max=10.0, unit="Ohm"),
        "start": Map(AnyOf(Number(), Boolean())),
    }),
    "controller": Table({
        "kind": String(choices=("lq", "cccv", "constant", "none"), default="lq"),
        "soc_target": Number(gt=0.0, max=1.0, default=0.98),
        "c_rate": Number(gt=0.0, max=10.0, unit="C", default=1.0),
        "dod": Number(min=0.0, max=1.0, default=0.5),
        "f_th_W": Number(gt=0.0, max=1000.0, unit="W", default=2.0),
        "current_A": Number(min=-100.0, max=100.0, unit="A", default=0.0),
        "T_inf_K": Number(min=233.15, max=373.15, unit="K"),
    }),
    "events": Array(Table({
        "time_s": Number(min=0.0, unit="s", required=True),
        "target": String(pattern=_TARGET, pattern_doc="'block.variable', e.g. 'plant.f'",
                         required=True),
        "value": AnyOf(Number(), Boolean(), required=True),
    })),
    "stop": Array(Table({
        "signal": String(pattern=_TARGET, pattern_doc="'block.port', e.g. 'plant.SOC'",
                         required=True),
        "op": String(choices=_OPS, required=True),
        "value": Number(required=True),
        "name": String(),
    })),
    "record": Table({
        "signals": Array(String(pattern=_TARGET, pattern_doc="'block.port'"), min_len=1),
        "every": Integer(min=1, max=10**9, default=1),
    }),
})

#: outputs of the project's plant FMU used as block ports
PLANT_OUTPUTS = ("V_t", "T", "SOC", "V_c", "theta", "R", "capacity_Ah", "Q_irreversible",
                 "Q_reversible", "Q_fault", "Q_cooling")


@dataclass
class Scenario:
    """A checked scenario: ``data`` (the file's tables with defaults), ``path``, ``name``."""

    data: dict
    path: Path | None
    name: str

    @property
    def file(self) -> str:
        return str(self.path) if self.path is not None else "<scenario>"

    def error(self, key, message, allowed=None) -> ConfigError:
        return ConfigError.at(self.file, key, message, allowed=allowed)


def _on_grid(x: float, h: float) -> bool:
    r = x / h
    return abs(r - round(r)) <= 1e-9 * max(1.0, abs(r))


def parse_scenario(data: dict, *, file: str | os.PathLike | None = None) -> Scenario:
    """Check a scenario given as a dict (parsed TOML); see the module docstring."""
    d = check(data, SCHEMA, file=file)
    path = Path(file) if file is not None else None
    name = d["scenario"].get("name") or (path.stem if path is not None else "scenario")
    scn = Scenario(d, path, name)
    sysd = d["system"]
    h, t_end = sysd["step_s"], sysd["t_end_s"]
    if not _on_grid(t_end, h):
        raise scn.error("system.t_end_s", f"= {t_end:g} is not a multiple of system.step_s = {h:g}",
                        allowed=f"k * {h:g} s for an integer k >= 1")
    for i, ev in enumerate(d["events"]):
        key = f"events[{i}].time_s"
        if ev["time_s"] > t_end:
            raise scn.error(key, f"= {ev['time_s']:g} is after system.t_end_s = {t_end:g}",
                            allowed=f"0 <= time_s <= {t_end:g}")
        if not _on_grid(ev["time_s"], h):
            raise scn.error(key, f"= {ev['time_s']:g} is not on the step grid",
                            allowed=f"a multiple of system.step_s = {h:g}")
    kind = d["controller"]["kind"]
    soc0 = d["plant"].get("soc0", 0.5)
    if kind in ("lq", "cccv") and soc0 >= d["controller"]["soc_target"]:
        raise scn.error("plant.soc0", f"= {soc0:g} is not below controller.soc_target "
                                      f"= {d['controller']['soc_target']:g} (nothing to charge)",
                        allowed=f"0 <= soc0 < {d['controller']['soc_target']:g}")
    if d["plant"].get("fmu") is not None:
        p = Path(d["plant"]["fmu"])
        if not p.is_absolute() and path is not None:
            p = path.parent / p
        if not p.is_file():
            raise scn.error("plant.fmu", f"= {d['plant']['fmu']!r}: no FMU at {p}",
                            allowed="the path of an existing .fmu file (relative to the scenario)")
        d["plant"]["fmu_path"] = str(p.resolve())
    return scn


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and check a scenario file; raises :class:`~cosim.config.ConfigError`."""
    p = Path(path)
    return parse_scenario(load_toml(p), file=p)


# ---- building ------------------------------------------------------------------------------------
def _plant(scn: Scenario):
    from .fmu import archive
    from .cell import NOMINAL
    from .fmu import FmuBlock

    pd = scn.data["plant"]
    kind = scn.data["controller"]["kind"]
    fmu = pd.get("fmu_path")
    ours = fmu is None
    if ours:
        from .build import ensure_fmus
        fmu = str(ensure_fmus()[pd["fmi_version"]])
    start: dict[str, Any] = {}
    known = None
    try:
        md = archive.read_model_description(fmu)
        known = {v.name for v in md.modelVariables}
    except (archive.FmuArchiveError, FileNotFoundError) as e:
        raise scn.error("plant.fmu", f"is not a usable FMU: {e}") from None

    def put(var, value, key):
        if var not in known:
            close = suggest(var, sorted(known))
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise scn.error(key, f"needs the FMU variable {var!r}, which {fmu} does not have{hint}")
        start[var] = value

    if "soc0" in pd or ours:
        put("SOC", pd.get("soc0", 0.5), "plant.soc0")
    if "T0_K" in pd:
        put("T", pd["T0_K"], "plant.T0_K")
    elif ours:
        start["T"] = NOMINAL.T_ambient_K
    if "capacity_Ah" in pd:
        put("theta", 1.0 / (pd["capacity_Ah"] * 3600.0), "plant.capacity_Ah")
    if "R0_ohm" in pd:
        put("R", pd["R0_ohm"], "plant.R0_ohm")
    for k, v in pd["start"].items():
        put(k, v, f"plant.start.{k}")
    outputs = None
    if ours:
        outputs = PLANT_OUTPUTS
    elif kind != "none":
        for var in ("V_t", "T", "I", "T_inf"):
            if var not in known:
                close = suggest(var, sorted(known), n=2)
                hint = f" (close: {', '.join(close)})" if close else ""
                raise scn.error("plant.fmu", f": the controller needs the plant variable {var!r}, "
                                             f"which {fmu} does not have{hint}; map a foreign "
                                             f"plant with a port-map file (cosim.exchange)")
        outputs = [n for n in ("V_t", "T", "SOC") if n in known]
    return FmuBlock("plant", fmu, start=start, outputs=outputs, interface=pd["interface"],
                    isolate=pd["isolate"], timeout=pd["timeout_s"], solver=pd["solver"])


def _controller(scn: Scenario):
    from .blocks import Constant

    c = scn.data["controller"]
    kind = c["kind"]
    if kind == "none":
        return None
    if kind == "constant":
        from .cell import NOMINAL
        T_inf = c.get("T_inf_K", NOMINAL.T_ambient_K)
        return Constant("charger", I_cmd=c["current_A"], T_inf_cmd=T_inf,
                        units={"I_cmd": "A", "T_inf_cmd": "K"})
    from .control import ChargeController
    return ChargeController("charger", mode1=kind, soc_r=c["soc_target"], dod=c["dod"],
                            c_rate=c["c_rate"], f_th=c["f_th_W"])


def build_system(scn: Scenario):
    """The :class:`~cosim.master.System` of a checked scenario (not run yet)."""
    from .master import System

    d = scn.data
    sysd = d["system"]
    system = System(sysd["step_s"], method=sysd["method"], check_finite=sysd["check_finite"])
    plant = system.add(_plant(scn))
    ctrl = _controller(scn)
    if ctrl is not None:
        system.add(ctrl)
        if d["controller"]["kind"] == "constant":
            system.connect("charger.I_cmd", "plant.I")
            system.connect("charger.T_inf_cmd", "plant.T_inf")
        else:
            system.connect("plant.V_t", "charger.V_t")
            system.connect("plant.T", "charger.T")
            system.connect("charger.I_cmd", "charger.I")  # the current V_t was measured with
            system.connect("charger.I_cmd", "plant.I")
            system.connect("charger.T_inf_cmd", "plant.T_inf")
    for i, ev in enumerate(d["events"]):
        key = f"events[{i}].target"
        bn, var = ev["target"].split(".", 1)
        blk = system.blocks.get(bn)
        if blk is None:
            raise scn.error(key, f"= {ev['target']!r}: no block {bn!r}",
                            allowed=", ".join(f"'{b}.<variable>'" for b in system.blocks))
        if blk is plant and var not in plant.variables:
            raise scn.error(key, f"= {ev['target']!r}: the plant FMU has no variable {var!r}"
                                 f"{_event_target_hint(var, plant.variables)}")
        try:
            system.at(ev["time_s"], ev["target"], ev["value"])
        except ValueError as e:
            raise scn.error(key, f"= {ev['target']!r}: {e}") from None
    try:
        system.schedule()  # builds: connections, units, event targets
    except ValueError as e:
        msg = str(e)
        for i, ev in enumerate(d["events"]):
            if repr(ev["target"]) in msg or ev["target"] in msg:
                raise scn.error(f"events[{i}].target", f"= {ev['target']!r}: {msg}") from None
        raise
    names = set(system.signal_names)

    def need_signal(sig, key):
        if sig not in names:
            close = suggest(sig, sorted(names))
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise scn.error(key, f"= {sig!r} is not a signal of the system{hint}",
                            allowed=", ".join(n for n in system.signal_names if n != "time"))

    for i, st in enumerate(d["stop"]):
        need_signal(st["signal"], f"stop[{i}].signal")
        system.stop_when(st["signal"], st["op"], st["value"], name=st.get("name"))
    rec = d["record"]
    if rec.get("signals"):
        for i, sig in enumerate(rec["signals"]):
            need_signal(sig, f"record.signals[{i}]")
    system.record(rec.get("signals") or None, every=rec["every"])  # none listed: all
    return system


def _event_target_hint(var: str, variables: dict) -> str:
    """" (did you mean ...?); its inputs: ..." for an event target the FMU does not have.
    An event sets a variable, so inputs and tunable parameters are suggested first: by
    name, then by a word of the name in their descriptions ("fault" -> the input f, "heat
    of a thermal fault"); an output only when nothing settable is close."""
    import re

    settable = [n for n, v in variables.items() if v.causality == "input"
                or (v.causality == "parameter" and v.variability == "tunable")]
    inputs = [n for n in settable if variables[n].causality == "input"]
    close = suggest(var, settable, n=2)
    if not close:
        words = {w for w in re.findall(r"[a-z]+", var.lower()) if len(w) >= 4}
        close = [n for n in inputs + settable
                 if words & set(re.findall(r"[a-z]+", (variables[n].description or "").lower()))][:2]
    if close:
        described = [f"the {variables[n].causality} {n!r}" + (f" ({variables[n].description})"
                                                             if variables[n].description else "")
                     for n in dict.fromkeys(close)]
        hint = f" (did you mean {' or '.join(described)}?)"
    else:
        other = suggest(var, list(variables), n=1)
        hint = (f" ({other[0]!r} is an {variables[other[0]].causality}: an event sets an input "
                f"or a tunable parameter)") if other else ""
    return f"{hint}; its inputs: {', '.join(inputs) or 'none'}"


def _finite_or_none(x):
    return x if isinstance(x, float) and math.isfinite(x) else None


def run_scenario(scn: Scenario, out: str | os.PathLike) -> dict:
    """Run a checked scenario; write ``result.csv``, ``summary.json`` and the scenario
    copy into ``out``; return the summary. Simulation errors do not raise: the summary
    has ``status = "error"`` and the error, ``result.csv`` what was recorded."""
    from .master import CosimError

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    system = build_system(scn)
    csv = out / "result.csv"
    summary: dict[str, Any] = {"scenario": scn.name, "file": scn.file}
    try:
        result = system.run(scn.data["system"]["t_end_s"], output=csv, progress=False)
        summary["status"] = "stopped" if result.stop else "completed"
        summary["stop"] = result.stop.name if result.stop else None
    except CosimError as e:
        result = e.result
        summary["status"] = "error"
        summary["error"] = {"type": type(e).__name__, "message": str(e), "block": e.block,
                            "function": e.function, "status": e.status,
                            "time_s": _finite_or_none(e.time),
                            "variable": getattr(e, "variable", None)}
    finally:
        system.close()
    if result is not None:
        summary["t_end_s"] = result.t_end
        summary["samples"] = len(result)
        summary["wall_time_s"] = result.wall_time
        summary["final"] = ({n: _finite_or_none(float(result[n][-1])) for n in result.names
                             if n != "time"} if len(result) else {})
        summary["events"] = [{"time_s": e.time, "target": e.target, "value": e.value}
                             for e in result.events]
    summary["result_csv"] = str(csv)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    if scn.path is not None:
        try:
            shutil.copyfile(scn.path, out / "scenario.toml")
        except shutil.SameFileError:
            pass
    return summary
