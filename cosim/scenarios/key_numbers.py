"""The key numbers of each study, printed on the terminal by ``cosim run STUDY`` (the
full set is in the study's ``summary.json``, the comparison with the paper in its
``report.md``).

Each study lists (label, key path into its summary, format). A path is a tuple of keys;
``"*"`` stands for every key at that level (protocols, plants, runs) and gives one value
per key on the label's line. Keys a summary does not have are left out, so a study whose
summary changes still prints what it has; a study with none of its keys (or none listed)
prints its top-level numbers instead.
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Any

__all__ = ["KEY_NUMBERS", "key_lines"]

Path = tuple[str, ...]

KEY_NUMBERS: dict[str, list[tuple[str, Path, str]]] = {
    "charge": [
        ("end SOC (target 0.98)", ("*", "soc_end"), ".4f"),
        ("charge time from SOC 0.6 [s]", ("*", "charge_time_s"), ".0f"),
        ("t(SOC 0.65 -> 0.9) [s]", ("*", "charge_time_065_090_s"), ".0f"),
        ("V_t max [V] (limit 3.6)", ("*", "V_t_max_V"), ".4f"),
        ("T max [K]", ("*", "T_max_K"), ".2f"),
    ],
    "aging-fit": [
        ("R^2 of the capacity-fade rate (train, held out)", ("*", "r2_theta_rate"), ".3f"),
        ("R^2 of the resistance rate (train, held out)", ("*", "r2_R_rate"), ".3f"),
    ],
    "year": [
        ("capacity fade in the year [%]", ("*", "capacity_fade_pct"), ".2f"),
        ("resistance rise in the year [%]", ("*", "resistance_rise_pct"), ".2f"),
        ("cycles in the year", ("*", "cycles"), "d"),
    ],
    "year-check": [
        ("fade: representative - every cycle [pp]", ("*", "fade_difference_pp"), ".3f"),
    ],
    "uncertainty": [
        ("charge-time spread over R1*C1 x 0.8-1.2 [%]", ("R1C1", "charge_time_spread_pct"), ".2f"),
        ("charge-time spread over theta x 0.9-1.1 [%]", ("theta", "charge_time_spread_pct"), ".2f"),
    ],
    "observer": [
        ("SOC_hat settles within 0.01 after [s]", ("*", "soc_hat_settle_s"), ".0f"),
        ("max f_hat without a fault after 60 s [W]", ("*", "f_hat_max_no_fault_after_60s_W"), ".3f"),
        ("detection delay of the 3 W fault [s]", ("small_fault", "detect_delay_s"), ".0f"),
    ],
    "fault-case-1": [
        ("detection delay [s]", ("detect_delay_s",), ".0f"),
        ("T max [K] (limit 323.15)", ("runs", "*", "T_max_K"), ".2f"),
    ],
    "fault-case-2": [
        ("detection delay [s]", ("detect_delay_s",), ".0f"),
        ("T max [K] (limit 323.15)", ("runs", "*", "T_max_K"), ".2f"),
        ("discharge at I_L ends at SOC", ("soc_end",), ".4f"),
    ],
    "entropy": [
        ("T max after the detection [K]", ("T_max_K", "*"), ".3f"),
        ("ordering of T max", ("ordering_T_max",), ""),
    ],
    "threshold": [
        ("fault threshold f_th [W] (paper: 2)", ("f_th_W",), ".2f"),
        ("max f_hat over the no-fault calibration runs [W]", ("f_hat_max_calibration_W",), ".3f"),
        ("false alarms per hour (validation)", ("false_alarms_per_hour",), ".3g"),
    ],
    "foreign-plants": [
        ("end SOC of the LQ charge from 0.6 (target 0.98)", ("plants", "*", "charges", "lq_0.6", "soc_end"), ".4f"),
        ("5 W fault detected after [s]", ("plants", "*", "fault", "detect_delay_s"), ".0f"),
        ("every check passes", ("all_pass",), ""),
    ],
    "pack": [
        ("max V_t - V_max [mV]", ("charges", "*", "V_t_max_over_limit_mV"), ".2f"),
        ("final SOC spread with / without balancing", ("charges", "*", "soc_spread_ratio"), ".3f"),
        ("5 W faults located in the right cell", ("fault_location", "*", "n_located"), "d"),
        ("false alarms", ("fault_location", "*", "n_false_alarms"), "d"),
    ],
}


def _lookup(d: Any, path: Path, names: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    """(the keys "*" stood for, value) of every match of ``path`` in the nested dict ``d``."""
    if not path:
        yield names, d
        return
    if not isinstance(d, dict):
        return
    head, rest = path[0], path[1:]
    if head == "*":
        for k, v in d.items():
            yield from _lookup(v, rest, names + (str(k),))
    elif head in d:
        yield from _lookup(d[head], rest, names)


def _fmt(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool) or not fmt:
        return str(value)
    try:
        return format(value, fmt)
    except (TypeError, ValueError):
        return str(value)


def key_lines(study: str, summary: dict | None, limit: int = 12) -> list[str]:
    """Lines ``label: value`` (or ``label: name value, name value, ...``) for the study's
    key numbers in ``summary``."""
    summary = summary or {}
    lines = []
    for label, path, fmt in KEY_NUMBERS.get(study, ()):
        found = [(names, v) for names, v in _lookup(summary, path)
                 if v is None or isinstance(v, (int, float, str))]
        if not found:
            continue
        if len(found) == 1 and not found[0][0]:
            lines.append(f"{label}: {_fmt(found[0][1], fmt)}")
        else:
            lines.append(f"{label}: " + ", ".join(f"{'/'.join(n)} {_fmt(v, fmt)}" for n, v in found))
    if not lines:  # a study without a list (or whose summary has none of its keys)
        for k, v in summary.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                lines.append(f"{k}: {v:.6g}")
            elif isinstance(v, (bool, str)) and len(str(v)) < 80:
                lines.append(f"{k}: {v}")
    return lines[:limit]
