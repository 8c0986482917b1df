"""matplotlib figures of the studies (Agg backend: no screen needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

KELVIN_OFFSET = 273.15
#: protocol -> colour, the same in every figure
COLORS = {"cccv_0.5C": "tab:blue", "cccv_1C": "tab:green", "cccv_2C": "tab:red", "optimal": "black",
          "lq": "black", "ftc": "tab:blue", "uncontrolled": "tab:red"}


#: protocol / run key -> the name a figure shows (the keys stay in CSV and summary.json)
LABELS = {"optimal": "LQ optimal", "lq": "LQ optimal", "cccv_0.5C": "CC-CV 0.5C",
          "cccv_1C": "CC-CV 1C", "cccv_2C": "CC-CV 2C", "ftc": "fault-tolerant control",
          "ftc_paper_betas": "fault-tolerant, paper's weights (beta2 = 1, beta3 = 5)",
          "uncontrolled": "no fault-tolerant control", "keep_current": "keep charging",
          "zero_current": "zero current", "discharge_I_L": "discharge at I_L",
          "no_fault": "no fault", "small_fault": "3 W fault at 10 min"}


def label(key: str) -> str:
    """The human name of a protocol or run key (``cccv_2C`` -> ``CC-CV 2C``)."""
    return LABELS.get(key, str(key).replace("_", " "))


def limit_line(ax, y: float, text: str, *, color: str = "grey", ls: str = ":", lw: float = 1.0,
               va: str = "bottom", side: str = "right"):
    """A horizontal limit at ``y`` with its label at the ``side`` ("left"/"right") end of
    the axes, just above the line (``va="bottom"``) or below it (``va="top"``): a limit
    line is never left unexplained."""
    ax.axhline(y, color=color, ls=ls, lw=lw)
    x, dx, ha = (0.0, 3, "left") if side == "left" else (1.0, -3, "right")
    ax.annotate(text, xy=(x, y), xycoords=("axes fraction", "data"),
                xytext=(dx, 2 if va == "bottom" else -2), textcoords="offset points", ha=ha,
                va=va, fontsize=7.5, color=color)


def legend_above(ax, ncol: int = 3, fontsize: float = 7.5, **kw):
    """The legend of ``ax`` in a row above it (between the title and the axes), where it
    can never cover data; :func:`save`'s tight layout makes room for it."""
    return ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=ncol, fontsize=fontsize,
                     borderaxespad=0.0, frameon=False, columnspacing=1.5, **kw)


def kelvin_axis(ax, label: str = "T [K]"):
    """Label ``ax`` in K (the unit of the CSV files and summary.json) and add the same
    scale in degC on the right."""
    ax.set_ylabel(label)
    sec = ax.secondary_yaxis("right", functions=(lambda k: k - KELVIN_OFFSET,
                                                  lambda c: c + KELVIN_OFFSET))
    sec.set_ylabel("[degC]")
    return sec


def panels(n: int, *, title: str | None = None, width: float = 7.0, height_per: float = 1.9, sharex=True):
    """A column of ``n`` axes sharing the time axis."""
    fig, axes = plt.subplots(n, 1, figsize=(width, 0.6 + height_per * n), sharex=sharex, squeeze=False)
    if title:
        fig.suptitle(title)
    return fig, axes[:, 0]


def save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def degc(T_K):
    """Kelvin -> degC for axis labels (plots only; SI inside)."""
    return T_K - KELVIN_OFFSET
