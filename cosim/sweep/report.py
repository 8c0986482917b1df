"""Summary figure of a sweep: the distribution of every numeric result.

One panel per numeric result (at most :data:`MAX_PANELS`, in the order the run function
returns them): a histogram over the finished runs; when the sweep has a grid of 2 to
:data:`MAX_GROUPS` points, one outlined histogram per grid point (legend: the grid
values). Non-finite values are left out and counted in the panel title.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

MAX_PANELS = 12
MAX_GROUPS = 8


def _numeric_results(records) -> list[str]:
    names: list[str] = []
    for r in records:
        for k, v in (r.get("result") or {}).items():
            if k not in names and isinstance(v, (int, float)) and not isinstance(v, bool):
                names.append(k)
    return names


def _num(v) -> float:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return math.nan


def plot_distributions(path: Path, records: list[dict], sweep) -> Path | None:
    """Write the figure to ``path``; None (and no file) if no run has a numeric result."""
    ok = [r for r in records if r["status"] == "ok"]
    names = _numeric_results(ok)
    if not names:
        return None
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    shown = names[:MAX_PANELS]
    ncol = min(3, len(shown))
    nrow = math.ceil(len(shown) / ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.0 * nrow + 0.7))
    # fixed margins: a layout engine would draw the figure twice (seconds for 12 panels)
    fig.subplots_adjust(left=0.07 if ncol > 1 else 0.15, right=0.98, bottom=0.22 / nrow + 0.02,
                        top=1.0 - 0.5 / (3.0 * nrow + 0.7), wspace=0.3, hspace=0.45)
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()

    grid = list(sweep.space.grid)
    groups: dict[tuple, list[dict]] = {}
    for r in ok:
        groups.setdefault(tuple(r["params"].get(k) for k in grid), []).append(r)
    by_group = grid and 2 <= len(groups) <= MAX_GROUPS

    for ax, name in zip(axes, shown):
        vals = np.array([_num((r["result"] or {}).get(name)) for r in ok], float)
        finite = vals[np.isfinite(vals)]
        n_bad = len(vals) - len(finite)
        if len(finite) == 0:
            ax.text(0.5, 0.5, "no finite value", ha="center", va="center", transform=ax.transAxes)
        else:
            lo, hi = float(finite.min()), float(finite.max())
            if hi <= lo:
                lo, hi = lo - 0.5 * (abs(lo) or 1.0) * 1e-3, hi + 0.5 * (abs(hi) or 1.0) * 1e-3
            bins = np.linspace(lo, hi, max(5, min(40, int(math.sqrt(len(finite))) + 1)))
            if by_group:
                for key, rs in groups.items():
                    v = np.array([_num((r["result"] or {}).get(name)) for r in rs], float)
                    v = v[np.isfinite(v)]
                    label = ", ".join(f"{k}={x}" for k, x in zip(grid, key))
                    ax.hist(v, bins=bins, histtype="step", linewidth=1.4, label=label)
                ax.legend(fontsize=7)
            else:
                ax.hist(finite, bins=bins, color="C0", alpha=0.8)
        title = name + (f"  ({n_bad} non-finite)" if n_bad else "")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("runs")
        ax.tick_params(labelsize=8)
    for ax in axes[len(shown):]:
        ax.set_visible(False)
    n_failed = len(records) - len(ok)
    extra = f"; {len(names) - len(shown)} more results in summary.csv" if len(names) > len(shown) else ""
    fig.suptitle(f"sweep {sweep.name!r}: {len(ok)} finished runs, {n_failed} failed{extra}",
                 fontsize=10)
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=100)
    tmp.replace(path)
    return path
