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
