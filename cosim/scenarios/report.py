"""Study outputs: ``summary.json`` (key figures), ``report.md`` (ours beside the paper's),
CSV tables. Every study writes into its own folder and keeps what it wrote if a later
step fails."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

#: Published numbers of Sattarzadeh et al. that the studies compare with (Sec. 4).
PAPER = {
    "year": {
        "capacity_fade_pct": {"optimal": 17.73, "cccv_0.5C": 19.46, "cccv_1C": 19.73, "cccv_2C": 21.16},
        "resistance_rise_pct": {"optimal": 4.3, "cccv_0.5C": 4.8, "cccv_1C": 4.9, "cccv_2C": 5.6},
        "charge_time": "optimal near 2C early in life, between 1C and 2C later (Fig. 7a)",
    },
    "fault-case-1": {"T_max_ftc": "below 50 C (Fig. 9d)", "fault_W": 5.0, "injected_at_s": 600.0},
    "fault-case-2": {"fault_W": 3.0, "injected_at_s": 600.0, "SOC_low": 0.4},
    "entropy": {"ordering": "discharge at I_L < zero current < keep charging (Fig. 11)"},
    "threshold": {"f_th_W": 2.0, "f_lim_W": 4.0},
}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, Path):
        return str(x)
    return x


def write_summary(out: Path, summary: dict) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    path.write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    return path


def write_table(path: Path, header: list[str], rows: list[list]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
    return path


def markdown_table(header: list[str], rows: list[list], formats: list[str | None] | None = None) -> str:
    """A Markdown table; ``formats``: a format spec per column (None: the default, four
    significant digits below 100, whole numbers above), so that a number is shown with
    the precision it has (an end SOC of 0.9795 is not 0.98)."""
    def fmt(v, spec):
        if isinstance(v, float) and not math.isfinite(v):
            return "-"
        if spec and isinstance(v, (int, float)) and not isinstance(v, bool):
            return format(v, spec)
        if isinstance(v, float):
            return f"{v:.0f}" if abs(v) >= 100 else f"{v:.4g}"
        return str(v)

    specs = list(formats or []) + [None] * (len(header) - len(formats or []))
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v, f) for v, f in zip(r, specs)) + " |" for r in rows]
    return "\n".join(lines)


def write_report(out: Path, title: str, sections: list[tuple[str, str]]) -> Path:
    """report.md: a title and (heading, markdown body) sections."""
    out.mkdir(parents=True, exist_ok=True)
    text = [f"# {title}", ""]
    for heading, body in sections:
        text += [f"## {heading}", "", body.strip(), ""]
    path = out / "report.md"
    path.write_text("\n".join(text))
    return path
