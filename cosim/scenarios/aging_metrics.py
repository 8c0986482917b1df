"""The numbers every aging study reports, from a :class:`~cosim.scenarios.bench.UsageResult`.

Fair comparisons (issue 24): fade per year and per equivalent full cycle (protocols
that charge faster fit more cycles into a year), the calendar, cycle and break-in parts
of the fade and the calendar and cycle parts of the resistance rise (blast-lite's state),
the charge time, the time at high SOC, the limits seen while charging and the departures
reached.
"""
from __future__ import annotations

import math

import numpy as np

from .bench import HIGH_SOC, UsageResult

DAY = 86400.0
#: a departure counts as reached when the plant's SOC is within this of the target
#: (the charger stops on its estimate; the estimator's error at the top of the LFP
#: curve is a few 1e-4)
DEPARTURE_TOL = 0.005


def _wmean(x: np.ndarray, w: np.ndarray) -> float:
    ok = np.isfinite(x) & (w > 0)
    return float(np.sum(x[ok] * w[ok]) / np.sum(w[ok])) if ok.any() else math.nan


def metrics(res: UsageResult) -> dict:
    """The summary numbers of one charger over a schedule (module docstring)."""
    f = res.final
    days = f["t_s"] / DAY
    fade = 100.0 * (1.0 - f["q"])
    w = res.col("copies")
    target = res.col("soc_target")
    dep = res.col("soc_departure")
    has_target = np.isfinite(target) & np.isfinite(dep)
    missed = int(np.sum(w[has_target] * (dep[has_target] < target[has_target] - DEPARTURE_TOL)))
    efc = f["efc"]
    return {
        "label": res.charger.label,
        "days": days,
        "capacity_fade_pct": fade,
        "capacity_fade_per_year_pct": fade * 365.0 / days if days > 0 else math.nan,
        "efc": efc,
        "capacity_fade_per_efc_pct": fade / efc if efc > 0 else math.nan,
        "capacity_fade_per_1000_efc_pct": 1000.0 * fade / efc if efc > 0 else math.nan,
        "fade_calendar_pct": 100.0 * f["fade_calendar"],
        "fade_cycle_pct": 100.0 * f["fade_cycle"],
        "fade_break_in_pct": 100.0 * f["fade_break_in"],
        "resistance_rise_pct": 100.0 * (f["r"] - 1.0),
        "rise_calendar_pct": 100.0 * f["rise_calendar"],
        "rise_cycle_pct": 100.0 * f["rise_cycle"],
        "cycles": round(res.cycles),
        "cycles_simulated": len(res.rows),
        "charge_s_mean": _wmean(res.col("charge_s"), w),
        "charge_065_090_s_mean": _wmean(res.col("charge_065_090_s"), w),
        f"time_soc_above_{HIGH_SOC:g}_h_per_day": float(np.sum(res.col("high_soc_s") * w)) / 3600.0 / max(days, 1e-9),
        "T_max_K": float(np.nanmax(res.col("T_max_K"))),
        "T_max_charge_K": float(np.nanmax(res.col("T_max_charge_K"))) if np.isfinite(res.col("T_max_charge_K")).any() else math.nan,
        "V_max_charge_V": float(np.nanmax(res.col("V_max_charge_V"))) if np.isfinite(res.col("V_max_charge_V")).any() else math.nan,
        "soc_departure_min": float(np.min(dep[has_target])) if has_target.any() else math.nan,
        "departures": int(np.sum(w[has_target])),
        "departures_missed": missed,
        "Ah_driven_per_day": float(np.sum(res.col("Ah_driven") * w)) / max(days, 1e-9),
        "Ah_charged_per_day": float(np.sum(res.col("Ah_charged") * w)) / max(days, 1e-9),
        "false_alarms": int(res.charger.false_alarms + np.sum(res.col("mode2_s") > 0)),
        "stranded": int(np.sum(res.col("stranded"))),
        "wall_s": res.wall_s,
        "mode": res.mode,
    }


#: columns of the fair-comparison table: (header, key, format)
TABLE = (
    ("fade [%/yr]", "capacity_fade_per_year_pct", "{:.2f}"),
    ("fade per 1000 EFC [%]", "capacity_fade_per_1000_efc_pct", "{:.3f}"),
    ("calendar [%]", "fade_calendar_pct", "{:.2f}"),
    ("cycle [%]", "fade_cycle_pct", "{:.3f}"),
    ("break-in [%]", "fade_break_in_pct", "{:.2f}"),
    ("R rise [%/yr]", "resistance_rise_pct", "{:.2f}"),
    ("R calendar / cycle [%]", ("rise_calendar_pct", "rise_cycle_pct"), "{:.2f} / {:.2f}"),
    ("EFC", "efc", "{:.0f}"),
    ("charge time [min]", "charge_s_mean", "{:.1f}"),
    ("t(0.65->0.9) [min]", "charge_065_090_s_mean", "{:.1f}"),
    (f"SOC >= {HIGH_SOC:g} [h/day]", f"time_soc_above_{HIGH_SOC:g}_h_per_day", "{:.1f}"),
    ("T max charging [C]", "T_max_charge_K", "{:.1f}"),
    ("V max charging [V]", "V_max_charge_V", "{:.3f}"),
)


def _cell(s: dict, key, fmt: str) -> str:
    keys = key if isinstance(key, tuple) else (key,)
    vals = []
    for k in keys:
        v = s.get(k, math.nan)
        if v is None:
            v = math.nan
        if k.endswith("_K"):
            v = v - 273.15
        if k in ("charge_s_mean", "charge_065_090_s_mean"):
            v = v / 60.0
        vals.append(v)
    if any(not math.isfinite(v) for v in vals):
        return "-"
    return fmt.format(*vals)


def comparison_table(summaries: dict, order, extra=(), skip=()) -> str:
    """Markdown table of the fair comparison for the protocols in ``order`` (columns of
    :data:`TABLE` whose key is in ``skip`` left out, ``extra`` columns added)."""
    cols = [c for c in TABLE if c[1] not in skip] + list(extra)
    lines = ["| charger | " + " | ".join(c[0] for c in cols) + " |", "|" + "---|" * (len(cols) + 1)]
    for p in order:
        s = summaries[p]
        lines.append(f"| {s['label']} | " + " | ".join(_cell(s, k, f) for _, k, f in cols) + " |")
    return "\n".join(lines)
