"""Summary figure of a sweep: the distribution of every numeric result.

One panel per numeric result (at most :data:`MAX_PANELS`, in the order the run function
returns them): a histogram over the finished runs; when the sweep has a grid of 2 to
:data:`MAX_GROUPS` points, one outlined histogram per grid point (legend: the grid
values). Non-finite values are left out and counted in the panel title; results that
are the same in every run, or never finite, get no panel and are listed below the
panels instead.
"""
from __future__ import annotations

import math
import textwrap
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


_UNITS = {"K": "K", "V": "V", "A": "A", "W": "W", "s": "s", "Ah": "Ah", "ohm": "Ohm", "C": "C",
          "J": "J", "pct": "%", "h": "h", "mV": "mV", "mA": "mA"}


_SIGNALS = ("V_t", "f_hat", "T_inf", "SOC_hat", "I_cmd")


def result_label(name: str) -> str:
    """A result key as a panel title: ``T_max_K`` -> ``T max [K] (T_max_K)`` (the key is
    the column of summary.csv)."""
    def words(text: str) -> str:  # signal names keep their underscore (V_t, f_hat)
        for sig in _SIGNALS:
            text = text.replace(sig, sig.replace("_", "\0"))
        return text.replace("_", " ").replace("\0", "_")

    head, _, unit = name.rpartition("_")
    if head and unit in _UNITS:
        return f"{words(head)} [{_UNITS[unit]}] ({name})"
    return words(name) + (f" ({name})" if "_" in name else "")


def _affine_copy(vals: np.ndarray, other: np.ndarray) -> tuple[float, float] | None:
    """(a, b) if ``vals == a * other + b`` in every run where both are finite (and they
    are finite in the same runs), else None: such a result repeats another's panel."""
    fv, fo = np.isfinite(vals), np.isfinite(other)
    if not np.array_equal(fv, fo):
        return None
    x, y = other[fv], vals[fv]
    if len(np.unique(x)) < 3:  # through two points any two results are affine
        return None
    a = (y.max() - y.min()) / (x.max() - x.min()) * (1.0 if np.corrcoef(x, y)[0, 1] >= 0 else -1.0)
    b = float(np.mean(y - a * x))
    scale = max(float(np.max(np.abs(y))), 1e-300)
    return (float(a), b) if np.max(np.abs(a * x + b - y)) <= 1e-9 * scale else None


def _classify(ok, names):
    """Split the numeric results into those with a spread (a histogram panel each),
    constant ones ({name: value}), ones without any finite value, and ones that repeat a
    panel ({name: (other, a, b)}: name = a * other + b in every run, e.g. a step count
    that is the charge time plus one)."""
    spread, constant, empty, copies = [], {}, [], {}
    columns = {}
    for name in names:
        vals = np.array([_num((r["result"] or {}).get(name)) for r in ok], float)
        finite = vals[np.isfinite(vals)]
        if len(finite) == 0:
            empty.append(name)
        elif finite.min() == finite.max():
            constant[name] = float(finite[0])
        else:
            for other in spread:
                ab = _affine_copy(vals, columns[other])
                if ab is not None:
                    copies[name] = (other, *ab)
                    break
            else:
                spread.append(name)
                columns[name] = vals
    return spread, constant, empty, copies


def _footnote(constant: dict, empty: list, more: int, copies: dict | None = None,
              width: int = 150) -> str:
    parts = []
    if constant:
        parts.append("same in every run: " + ", ".join(f"{k} = {v:.6g}" for k, v in constant.items()))
    for name, (other, a, b) in (copies or {}).items():
        rel = (other if a == 1 else f"{a:.6g} * {other}") + (f" {'+' if b >= 0 else '-'} {abs(b):.6g}" if b else "")
        parts.append(f"{name} = {rel} in every run (no panel of its own)")
    if empty:
        parts.append("no finite value (NaN in every run, e.g. not applicable): " + ", ".join(empty))
    if more:
        parts.append(f"{more} more results in summary.csv")
    return "\n".join(textwrap.fill(p, width) for p in parts)


def plot_distributions(path: Path, records: list[dict], sweep) -> Path | None:
    """Write the figure to ``path``; None (and no file) if no run has a numeric result."""
    fig = distributions_figure(records, sweep)
    if fig is None:
        return None
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=100)
    tmp.replace(path)
    return path


def distributions_figure(records: list[dict], sweep):
    """The matplotlib Figure of :func:`plot_distributions` (None without numeric results).

    Results that vary get a panel each; constant results and results with no finite
    value in any run get no panel but are listed (with the constant's value) below the
    panels."""
    ok = [r for r in records if r["status"] == "ok"]
    names = _numeric_results(ok)
    if not names:
        return None
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    spread, constant, empty, copies = _classify(ok, names)
    shown = spread[:MAX_PANELS]
    ncol = max(1, min(3, len(shown)))
    # about 15 characters per inch at the footnote's 7.5 pt
    note = _footnote(constant, empty, len(spread) - len(shown), copies, width=int(4.2 * ncol * 15))
    n_note = note.count("\n") + 1 if note else 0
    nrow = max(1, math.ceil(len(shown) / ncol))
    # fixed margins in inches (a layout engine would draw the figure twice, seconds for
    # 12 panels): title and a legend row above the top panel's title, 0.22 in per footnote line
    top_in, bottom_in, panel_in, gap_in = 1.05, 0.45 + 0.22 * n_note, 2.4, 0.75
    height = top_in + bottom_in + nrow * panel_in + (nrow - 1) * gap_in
    fig = Figure(figsize=(4.2 * ncol, height))
    fig.subplots_adjust(left=0.07 if ncol > 1 else 0.15, right=0.98, bottom=bottom_in / height,
                        top=1.0 - top_in / height, wspace=0.3, hspace=gap_in / panel_in)
    fig.suptitle(f"sweep {sweep.name!r}: {len(ok)} finished runs, {len(records) - len(ok)} failed",
                 fontsize=10, y=1.0 - 0.12 / height, va="top")
    if note:
        fig.text(0.01, 0.08 / height, note, fontsize=7.5, va="bottom", ha="left")
    if not shown:
        ax = fig.subplots()
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no result varies between the runs (listed below)", ha="center",
                va="center", transform=ax.transAxes, fontsize=9)
    else:
        axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
        grid = list(sweep.space.grid)
        groups: dict[tuple, list[dict]] = {}
        for r in ok:
            groups.setdefault(tuple(r["params"].get(k) for k in grid), []).append(r)
        by_group = grid and 2 <= len(groups) <= MAX_GROUPS
        handles = []
        for ax, name in zip(axes, shown):
            vals = np.array([_num((r["result"] or {}).get(name)) for r in ok], float)
            finite = vals[np.isfinite(vals)]
            n_bad = len(vals) - len(finite)
            bins = np.linspace(float(finite.min()), float(finite.max()),
                               max(5, min(40, int(math.sqrt(len(finite))) + 1)))
            if by_group:
                for key, rs in groups.items():
                    v = np.array([_num((r["result"] or {}).get(name)) for r in rs], float)
                    v = v[np.isfinite(v)]
                    label = ", ".join(f"{k} = {x}" for k, x in zip(grid, key))
                    _, _, patches = ax.hist(v, bins=bins, histtype="step", linewidth=1.4, label=label)
                    if ax is axes[0]:
                        handles.append(patches[0])
            else:
                ax.hist(finite, bins=bins, color="C0", alpha=0.8)
            ax.set_title(result_label(name) + (f"  ({n_bad} runs non-finite, left out)" if n_bad else ""),
                         fontsize=9)
            ax.set_ylabel("runs")
            ax.tick_params(labelsize=8)
        for ax in axes[len(shown):]:
            ax.set_visible(False)
        if handles:  # one legend for every panel, under the title, clear of the bars
            fig.legend(handles=handles, loc="upper center", ncol=min(len(handles), 4), fontsize=8,
                       frameon=False, bbox_to_anchor=(0.5, 1.0 - 0.38 / height))
    return fig
