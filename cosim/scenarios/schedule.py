"""How the cell is used, as data: drives, plug-in and departure, charger limits, ambient.

A :class:`Usage` is loaded from a TOML file (:func:`load_usage`, checked with the typed
checker of :mod:`cosim.config`: every mistake names the file, the key and the allowed
range) and run by :mod:`cosim.scenarios.bench` under an aging truth with any charger of
:mod:`cosim.control.session`. The studies' own schedules are in
``cosim/scenarios/schedules/`` (:func:`builtin`).

Two kinds of schedule:

* ``periodic``: a day or a week repeated; each drive starts at a fixed time of the
  period and lasts ``duration_h``; after it the car is plugged in (``plug_in``, after
  ``plug_in_delay_h``) until the next drive starts (the departure), which wants
  ``soc_departure``.
* ``continuous``: the paper's accelerated cycling: one drive until the SOC falls to
  ``soc_end``, plugged in at once, departure as soon as the charger has reached
  ``soc_departure`` (a charger may take up to ``max_charge_h``), and again.

Format (units in the key names; defaults in brackets)::

    name = "daily-25C"                # label [the file name]
    description = "..."
    kind = "periodic"                 # "periodic" or "continuous"
    period = "day"                    # periodic: "day" or "week"
    soc_initial = 0.9                 # SOC at the start [1]

    [charger]
    power_limit_W = 8.0               # the charger's power limit [W], 0 < P <= 1000
    soc_departure = 0.9               # SOC wanted at every departure [1] (a drive may override)
    coolant_min_C = 15.0              # lowest coolant a charger may command while charging
                                      # [degC] [the ambient: no chiller]
    max_charge_h = 1.0                # continuous: longest charge a charger may plan [h]

    [ambient]                         # piecewise constant over the period
    hours = [0.0, 8.0, 20.0]          # start of each piece, hours into the period (first 0)
    T_C = [22.0, 30.0, 22.0]          # ambient temperature of each piece [degC]

    [[drive]]
    start_h = 7.0                     # periodic: hours into the period (week: 0 <= h < 168)
    duration_h = 1.0                  # periodic: length of the drive [h]
    soc_end = 0.6                     # continuous: the drive ends at this SOC [1]
    profile = "drive_cycle"           # "drive_cycle", "power" or "current"
    mean_c_rate = 0.4                 # drive_cycle: mean discharge rate [C], or
    soc_drop = 0.4                    #   the SOC it takes from a new cell over duration_h, or
    pattern_scale = 1.0               #   the pattern's multiples of 1C times this
    time_s = [0.0, 30.0]              # power/current: piecewise constant, repeated [s]
    power_W = [4.0, -1.0]             # power: > 0 discharges the cell [W]
    current_A = [1.2, -0.3]           # current: > 0 discharges the cell [A]
    plug_in = true                    # plugged in after this drive [true]
    plug_in_delay_h = 0.0             # after the drive ends [h] [0]
    soc_departure = 0.9               # the SOC wanted when this drive starts [charger's]

The drive cycle is the 300 s pattern of :mod:`cosim.scenarios.cycling` (1.6C/0.6C/2.0C/
-0.3C regen/0.15C, mean 1.0133C) scaled to the mean rate; 1C is the nominal cell's.
A power profile is turned into current by the bench with the measured terminal voltage
(I = P / V_t), so a drive takes the same energy from a new and an aged cell; a
drive-cycle or current profile takes the same charge [Ah].

Units inside: SI (s, K, A, W). Current sign as in the paper: I > 0 discharges.
"""
from __future__ import annotations

import bisect
import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..aging.profiles import DYNAMIC_PATTERN
from ..cell import NOMINAL
from ..config import (
    MISSING,
    Array,
    Boolean,
    ConfigError,
    Number,
    String,
    Table,
    load_toml,
)

__all__ = [
    "PATTERN_MEAN",
    "SCHEDULE_DIR",
    "Drive",
    "DriveProfile",
    "Usage",
    "builtin",
    "load_usage",
    "parse_usage",
]

C2K = 273.15
HOUR = 3600.0
PERIODS = {"day": 86400.0, "week": 7 * 86400.0}
SCHEDULE_DIR = Path(__file__).with_name("schedules")
#: time-weighted mean of the drive-cycle pattern's multiples of 1C (304/300)
PATTERN_MEAN = sum(m * d for m, d in DYNAMIC_PATTERN) / sum(d for _, d in DYNAMIC_PATTERN)

_PROFILE_KEYS = ("mean_c_rate", "soc_drop", "pattern_scale", "time_s", "power_W", "current_A")

SCHEMA = Table({
    "name": String(),
    "description": String(nonempty=False),
    "kind": String(choices=("periodic", "continuous"), required=True),
    "period": String(choices=tuple(PERIODS), default="day"),
    "soc_initial": Number(min=0.0, max=1.0, required=True),
    "charger": Table({
        "power_limit_W": Number(gt=0.0, max=1000.0, unit="W", required=True),
        "soc_departure": Number(gt=0.0, max=1.0, required=True),
        "coolant_min_C": Number(min=-30.0, max=60.0, unit="degC"),
        "max_charge_h": Number(gt=0.0, max=48.0, unit="h"),
    }, required=True),
    "ambient": Table({
        "hours": Array(Number(min=0.0, max=168.0, unit="h"), min_len=1, required=True),
        "T_C": Array(Number(min=-30.0, max=60.0, unit="degC"), min_len=1, required=True),
    }, required=True),
    "drive": Array(Table({
        "start_h": Number(min=0.0, lt=168.0, unit="h"),
        "duration_h": Number(gt=0.0, max=24.0, unit="h"),
        "soc_end": Number(min=0.0, lt=1.0),
        "profile": String(choices=("drive_cycle", "power", "current"), default="drive_cycle"),
        "mean_c_rate": Number(gt=0.0, max=10.0, unit="C"),
        "soc_drop": Number(gt=0.0, max=1.0),
        "pattern_scale": Number(gt=0.0, max=10.0),
        "time_s": Array(Number(min=0.0, unit="s"), min_len=1, default=MISSING),
        "power_W": Array(Number(min=-1000.0, max=1000.0, unit="W"), min_len=1, default=MISSING),
        "current_A": Array(Number(min=-100.0, max=100.0, unit="A"), min_len=1, default=MISSING),
        "plug_in": Boolean(default=True),
        "plug_in_delay_h": Number(min=0.0, max=168.0, unit="h", default=0.0),
        "soc_departure": Number(gt=0.0, max=1.0),
    }), min_len=1, required=True),
})


@dataclass(frozen=True)
class DriveProfile:
    """The current a drive draws: the drive cycle scaled by ``scale`` (multiples of
    ``one_C_A``), or a piecewise-constant power [W] / current [A] profile repeated
    with period ``time_s[-1]`` + its last piece's length (= the first breakpoint gap)."""

    kind: str  # "drive_cycle", "power", "current"
    scale: float = 1.0
    time_s: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    period_s: float = 0.0
    one_C_A: float = NOMINAL.one_C_A

    @property
    def mean_value(self) -> float:
        """Time-mean of the profile: [A] for drive_cycle and current, [W] for power."""
        if self.kind == "drive_cycle":
            return self.scale * PATTERN_MEAN * self.one_C_A
        edges = list(self.time_s) + [self.period_s]
        return sum(v * (edges[k + 1] - edges[k]) for k, v in enumerate(self.values)) / self.period_s

    def value(self, tau_s: float) -> float:
        """Current [A] (drive_cycle, current) or power [W] at ``tau_s`` into the drive."""
        if self.kind == "drive_cycle":
            period = 300.0
            k = tau_s % period
            for multiple, duration in DYNAMIC_PATTERN:
                if k < duration:
                    return self.scale * multiple * self.one_C_A
                k -= duration
            return self.scale * DYNAMIC_PATTERN[-1][0] * self.one_C_A
        k = tau_s % self.period_s
        return self.values[bisect.bisect_right(self.time_s, k) - 1]

    def table(self, step_s: float) -> list[float] | None:
        """The profile at tau = 0, step, 2 step, ... over one period, if the period is a
        whole number of steps (the bench then looks it up by index), else None."""
        cache = self.__dict__.setdefault("_tables", {})
        if step_s not in cache:
            cache[step_s] = self._table(step_s)
        return cache[step_s]

    def _table(self, step_s: float) -> list[float] | None:
        period = 300.0 if self.kind == "drive_cycle" else self.period_s
        n = period / step_s
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            return None
        return [self.value(k * step_s) for k in range(round(n))]


@dataclass(frozen=True)
class Drive:
    """One drive of a schedule (see the module docstring)."""

    profile: DriveProfile
    start_s: float = 0.0  # periodic: into the period [s]
    duration_s: float | None = None  # periodic
    soc_end: float | None = None  # continuous
    plug_in: bool = True
    plug_in_delay_s: float = 0.0
    soc_departure: float | None = None  # wanted at this drive's start (None: the charger's)


@dataclass(frozen=True)
class Usage:
    """A usage schedule (module docstring). Times in s, temperatures in K, power in W."""

    name: str
    kind: str  # "periodic" or "continuous"
    drives: tuple[Drive, ...]
    soc_initial: float
    soc_departure: float
    power_limit_W: float
    ambient_start_s: tuple[float, ...] = (0.0,)
    ambient_K: tuple[float, ...] = (298.15,)
    period_s: float = 86400.0
    coolant_min_K: float | None = None
    max_charge_s: float | None = None
    description: str = ""
    file: str | None = field(default=None, compare=False)

    @property
    def continuous(self) -> bool:
        return self.kind == "continuous"

    def ambient(self, t_s: float) -> float:
        """Ambient temperature [K] at absolute time ``t_s`` (the profile repeats)."""
        k = t_s % self.period_s if not self.continuous else 0.0
        return self.ambient_K[bisect.bisect_right(self.ambient_start_s, k) - 1]

    def next_ambient_change(self, t_s: float) -> float:
        """The first time after ``t_s`` where the ambient temperature changes (inf: never)."""
        if len(set(self.ambient_K)) <= 1:
            return math.inf
        base = math.floor(t_s / self.period_s) * self.period_s
        for cycle in (0, 1):
            for s in self.ambient_start_s:
                t = base + cycle * self.period_s + s
                if t > t_s + 1e-9 and self.ambient(t) != self.ambient(t - 1e-6 * self.period_s):
                    return t
        return math.inf

    @property
    def ambient_range_K(self) -> tuple[float, float]:
        return min(self.ambient_K), max(self.ambient_K)

    def coolant_floor(self, t_s: float) -> float:
        """Lowest coolant a charger may command at ``t_s`` [K] (no chiller: the ambient)."""
        amb = self.ambient(t_s)
        return amb if self.coolant_min_K is None else min(amb, self.coolant_min_K)

    def departure_target(self, k: int) -> float:
        """SOC wanted at the start of drive k."""
        d = self.drives[k % len(self.drives)]
        return self.soc_departure if d.soc_departure is None else d.soc_departure


def _profile(d: dict, key: str, file, duration_s: float | None) -> DriveProfile:
    kind = d["profile"]
    given = [k for k in _PROFILE_KEYS if k in d]
    if kind == "drive_cycle":
        choice = [k for k in given if k in ("mean_c_rate", "soc_drop", "pattern_scale")]
        stray = [k for k in given if k not in ("mean_c_rate", "soc_drop", "pattern_scale")]
        if stray:
            raise ConfigError.at(file, f"{key}.{stray[0]}", "is not used by profile = 'drive_cycle'",
                                 allowed="mean_c_rate, soc_drop or pattern_scale")
        if len(choice) != 1:
            raise ConfigError.at(file, key, f"needs exactly one of mean_c_rate, soc_drop, pattern_scale "
                                 f"for profile = 'drive_cycle' (got {', '.join(choice) or 'none'})")
        if choice[0] == "soc_drop":
            if duration_s is None:
                raise ConfigError.at(file, f"{key}.soc_drop", "needs duration_h (the SOC it takes over "
                                     "the drive's duration)", allowed="use mean_c_rate with soc_end")
            scale = d["soc_drop"] / (duration_s / HOUR) / PATTERN_MEAN
        elif choice[0] == "mean_c_rate":
            scale = d["mean_c_rate"] / PATTERN_MEAN
        else:
            scale = d["pattern_scale"]
        return DriveProfile("drive_cycle", scale=scale)
    vkey = "power_W" if kind == "power" else "current_A"
    stray = [k for k in given if k not in ("time_s", vkey)]
    if stray:
        raise ConfigError.at(file, f"{key}.{stray[0]}", f"is not used by profile = {kind!r}",
                             allowed=f"time_s and {vkey}")
    for k in ("time_s", vkey):
        if k not in d:
            raise ConfigError.at(file, f"{key}.{k}", f"is required for profile = {kind!r}")
    t, v = d["time_s"], d[vkey]
    if len(t) != len(v):
        raise ConfigError.at(file, f"{key}.{vkey}", f"has {len(v)} values for {len(t)} times",
                             allowed="one value per time_s entry")
    if t[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(t)):
        raise ConfigError.at(file, f"{key}.time_s", "must start at 0 and increase",
                             allowed="0 = t0 < t1 < ... [s]")
    last = t[-1] - t[-2] if len(t) > 1 else 1.0
    return DriveProfile(kind, time_s=tuple(t), values=tuple(v), period_s=t[-1] + last)


def parse_usage(data: dict, *, file: str | os.PathLike | None = None, name: str | None = None) -> Usage:
    """A :class:`Usage` from a TOML table already checked against :data:`SCHEMA`
    (:func:`load_usage` does both); cross-key checks raise ConfigError naming the key."""
    from ..config import check

    d = check(data, SCHEMA, file=file)
    cont = d["kind"] == "continuous"
    period = PERIODS[d["period"]]
    amb = d["ambient"]
    hours, temps = amb["hours"], amb["T_C"]
    if len(hours) != len(temps):
        raise ConfigError.at(file, "ambient.T_C", f"has {len(temps)} values for {len(hours)} hours",
                             allowed="one temperature per entry of ambient.hours")
    if hours[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(hours)) or hours[-1] * HOUR >= period:
        raise ConfigError.at(file, "ambient.hours", "must start at 0 and increase within the period",
                             allowed=f"0 = h0 < h1 < ... < {period / HOUR:g}")
    if cont and len(set(temps)) > 1:
        raise ConfigError.at(file, "ambient.T_C", "must be one temperature for a continuous schedule",
                             allowed="a single value")
    ch = d["charger"]
    if "max_charge_h" in ch and not cont:
        raise ConfigError.at(file, "charger.max_charge_h", "is for continuous schedules (a periodic "
                             "one has its departure times)", allowed="remove it, or kind = 'continuous'")
    drives = []
    for k, dr in enumerate(d["drive"]):
        key = f"drive[{k}]"
        if cont:
            if "soc_end" not in dr:
                raise ConfigError.at(file, f"{key}.soc_end", "is required for a continuous schedule")
            for bad in ("start_h", "duration_h", "plug_in_delay_h"):
                if bad in data["drive"][k]:
                    raise ConfigError.at(file, f"{key}.{bad}", "is for periodic schedules",
                                         allowed="soc_end (the drive ends at that SOC)")
            if dr["soc_end"] >= ch["soc_departure"]:
                raise ConfigError.at(file, f"{key}.soc_end", f"= {dr['soc_end']:g} must be below "
                                     f"charger.soc_departure = {ch['soc_departure']:g}")
        else:
            for req in ("start_h", "duration_h"):
                if req not in dr:
                    raise ConfigError.at(file, f"{key}.{req}", "is required for a periodic schedule")
            if "soc_end" in dr:
                raise ConfigError.at(file, f"{key}.soc_end", "is for continuous schedules",
                                     allowed="duration_h")
            if dr["start_h"] * HOUR >= period:
                raise ConfigError.at(file, f"{key}.start_h", f"= {dr['start_h']:g} is outside the {d['period']}",
                                     allowed=f"0 <= start_h < {period / HOUR:g}")
        dur = dr["duration_h"] * HOUR if "duration_h" in dr else None
        drives.append(Drive(profile=_profile(dr, key, file, dur), start_s=dr.get("start_h", 0.0) * HOUR,
                            duration_s=dur, soc_end=dr.get("soc_end"), plug_in=dr["plug_in"],
                            plug_in_delay_s=dr["plug_in_delay_h"] * HOUR, soc_departure=dr.get("soc_departure")))
    if cont and len(drives) != 1:
        raise ConfigError.at(file, "drive", f"has {len(drives)} drives; a continuous schedule has one",
                             allowed="1 item")
    if not cont:
        order = sorted(range(len(drives)), key=lambda j: drives[j].start_s)
        if order != list(range(len(drives))):
            raise ConfigError.at(file, "drive", "must be in order of start_h", allowed="increasing start_h")
        for k, dr in enumerate(drives):
            nxt = drives[k + 1].start_s if k + 1 < len(drives) else drives[0].start_s + period
            end = dr.start_s + dr.duration_s
            if end > nxt:
                raise ConfigError.at(file, f"drive[{k}].duration_h", f"= {dr.duration_s / HOUR:g} h runs "
                                     f"into the next drive (at {nxt / HOUR % (period / HOUR):g} h)",
                                     allowed=f"duration_h <= {(nxt - dr.start_s) / HOUR:g}")
            if dr.plug_in and end + dr.plug_in_delay_s >= nxt:
                raise ConfigError.at(file, f"drive[{k}].plug_in_delay_h", "leaves no time plugged in "
                                     "before the next drive", allowed=f"< {(nxt - end) / HOUR:g} h")
    coolant = ch.get("coolant_min_C")
    label = d.get("name") or name or (Path(file).stem if file else "usage")
    return Usage(name=label, kind=d["kind"], drives=tuple(drives), soc_initial=d["soc_initial"],
                 soc_departure=ch["soc_departure"], power_limit_W=ch["power_limit_W"],
                 ambient_start_s=tuple(h * HOUR for h in hours), ambient_K=tuple(T + C2K for T in temps),
                 period_s=period, coolant_min_K=None if coolant is None else coolant + C2K,
                 max_charge_s=ch["max_charge_h"] * HOUR if "max_charge_h" in ch else None,
                 description=d.get("description", ""), file=None if file is None else str(file))


def load_usage(path: str | os.PathLike) -> Usage:
    """Read and check a usage file (ConfigError naming the file, key and allowed range)."""
    return parse_usage(load_toml(path), file=path)


def builtin(name: str) -> Usage:
    """A schedule shipped in ``cosim/scenarios/schedules/NAME.toml``."""
    path = SCHEDULE_DIR / f"{name}.toml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCHEDULE_DIR.glob("*.toml")))
        raise ConfigError(f"no built-in usage schedule {name!r}; known: {known}")
    return load_usage(path)
