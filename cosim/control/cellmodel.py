"""The controller's own model of the cell, in a form cheap enough for the hot path.

Controllers and estimators are designed from :mod:`cosim.cell` (the shared source of
truth for nominal parameters and tables) and from identified aging coefficients, never
from the plant FMU. This module turns a :class:`cosim.cell.Cell` into plain Python
floats and lists so that a block's ``step`` does no numpy call on tiny arrays: a table
lookup here costs a few hundred nanoseconds, ``numpy.interp`` on a scalar about 1 us.

Notation

=========  =============================================  ========
symbol     meaning                                        unit
=========  =============================================  ========
SOC        state of charge                                1
OCV        open-circuit voltage OCV(SOC)                  V
mu         entropic coefficient dOCV/dT (SOC)             V/K
theta      1/C_bat, inverse capacity                      1/C
R0, R1     series and RC-pair resistance                  Ohm
C1         RC-pair capacitance                            F
tau_RC     R1*C1                                          s
mCp        heat capacity m*C_p                            J/K
hA         convective conductance h*A                     W/K
=========  =============================================  ========
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from cosim.cell import NOMINAL, Cell, load_cell
from cosim.typed import Typed

#: Environment variable naming the controller's default cell file (``cosim run/simulate
#: --cell PATH`` sets it, so that worker processes of a sweep inherit it). The plant FMUs
#: are built from the project's own cell file whatever it says.
CELL_ENV = "COSIM_CELL"


class CellModel(Typed):
    """Scalar, allocation-free view of a :class:`~cosim.cell.Cell` for Python blocks.

    Tables are linearly interpolated on the cell's evenly spaced SOC grid exactly as
    :meth:`Cell.ocv` / :meth:`Cell.mu` (and the C plant) do; SOC is clamped to [0, 1].
    Compiled with the stack (C types in ``cellmodel.pxd``, see :mod:`cosim.compiled`).
    """

    def __init__(self, cell: Cell | str | os.PathLike = NOMINAL):
        if not isinstance(cell, Cell):
            cell = load_cell(cell)
        self.cell = cell
        soc = [float(s) for s in cell.soc_table]
        self.n_table = len(soc)
        self.soc_step = soc[1] - soc[0]
        self.inv_soc_step = 1.0 / self.soc_step
        self.soc_grid = soc
        self.ocv_tab = [float(v) for v in cell.ocv_table_V]
        self.mu_tab = [float(v) for v in cell.mu_table_V_per_K]
        # slope of each segment [V per unit SOC], [V/K per unit SOC]
        self.ocv_slope = [(self.ocv_tab[k + 1] - self.ocv_tab[k]) * self.inv_soc_step
                          for k in range(self.n_table - 1)]
        self.mu_slope = [(self.mu_tab[k + 1] - self.mu_tab[k]) * self.inv_soc_step
                         for k in range(self.n_table - 1)]
        self._build_lookups()
        # constants [SI]
        self.Q_C = cell.capacity_C
        self.theta0 = cell.theta0
        self.R0 = cell.R0_ohm
        self.R1 = cell.R1_ohm
        self.C1 = cell.C1_F
        self.tau_RC = cell.tau_RC_s
        self.mCp = cell.mCp_J_per_K
        self.hA = cell.hA_W_per_K
        self.one_C = cell.one_C_A
        self.V_min = cell.V_min_V
        self.V_max = cell.V_max_V
        self.I_charge_max = cell.I_charge_max_A
        self.T_charge_max = cell.T_charge_max_K
        self.T_safe_max = cell.T_safe_max_K
        self.T_ambient = cell.T_ambient_K
        self.ocv_error = cell.ocv_error_V
        self.hyst_M = cell.hysteresis_V  # [V]
        self.hyst_gamma = cell.hysteresis_gamma  # [1]
        self.soc_low = cell.soc_entropy_positive
        # entropic coefficient bound [V/K] (observer's model-error heat, Mode 2)
        self.mu_abs_max = max(abs(float(v)) for v in cell.mu_table_V_per_K)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "CellModel":
        """The model of the cell file at ``path`` (format of ``cosim/data/lfp_1p1ah.toml``)."""
        return cls(load_cell(path))

    def c_rate(self, rate: float) -> float:
        """Current [A] of ``rate`` C for this cell's capacity."""
        return rate * self.one_C

    # --- tables -----------------------------------------------------------------------
    # Each segment k of a table is stored as intercept + slope * SOC, so that a lookup is
    # a clamp, an int() and one multiply-add (the estimator does three per tick).
    def _build_lookups(self):
        g = self.soc_grid
        self._n2 = self.n_table - 2  # index of the last segment
        self._ao = [self.ocv_tab[k] - g[k] * self.ocv_slope[k] for k in range(self._n2 + 1)]
        self._am = [self.mu_tab[k] - g[k] * self.mu_slope[k] for k in range(self._n2 + 1)]

    def _segment(self, soc: float) -> tuple[float, int]:
        """(SOC clamped to [0, 1], index of its table segment); ValueError for a NaN."""
        s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
        if s != s:
            raise ValueError("the controller's cell model was asked for a table value at "
                             "SOC = nan")
        k = int(s * self.inv_soc_step)
        return s, (k if k < self._n2 else self._n2)

    def _on_segment(self, intercepts: list, slopes: list, soc: float) -> float:
        """intercepts[k] + slopes[k] * SOC on the segment k of SOC (clamped to [0, 1])."""
        s, k = self._segment(soc)
        a, b = intercepts[k], slopes[k]  # C doubles, compiled (cellmodel.pxd)
        return a + b * s

    def ocv(self, soc: float) -> float:
        """OCV(SOC) [V], Eq. (3); SOC clamped to [0, 1]."""
        return self._on_segment(self._ao, self.ocv_slope, soc)

    def mu(self, soc: float) -> float:
        """Entropic coefficient mu(SOC) = dOCV/dT [V/K], Eq. (4)."""
        return self._on_segment(self._am, self.mu_slope, soc)

    def slope(self, soc: float) -> float:
        """dOCV/dSOC of the table segment containing SOC [V]."""
        return self.ocv_slope[self._segment(soc)[1]]

    def ocv3(self, soc: float, d: float) -> tuple[float, float, float]:
        """(OCV(SOC - d), OCV(SOC), OCV(SOC + d)) [V] (estimator hot path)."""
        return self.ocv(soc - d), self.ocv(soc), self.ocv(soc + d)

    def ocv_mu(self, soc: float) -> tuple[float, float]:
        """(OCV(SOC) [V], mu(SOC) [V/K]) (observer hot path)."""
        return self.ocv(soc), self.mu(soc)

    def secant_slope(self, soc: float, half_width: float) -> float:
        """(OCV(SOC + w) - OCV(SOC - w)) / (2 w) [V]: the slope seen by a spread of SOC.

        With ``half_width`` = one standard deviation of the SOC estimate this is the
        statistical (regression) linearisation of a central-difference Kalman filter,
        which behaves well on the kinks of a piecewise-linear OCV table.
        """
        return (self.ocv(soc + half_width) - self.ocv(soc - half_width)) / (2.0 * half_width)

    def soc_from_ocv(self, v: float) -> float:
        """Inverse of the (monotone) OCV table [1]; clamps to [0, 1]."""
        o = self.ocv_tab
        if v <= o[0]:
            return 0.0
        if v >= o[-1]:
            return 1.0
        for k in range(self.n_table - 1):
            if v <= o[k + 1]:
                return self.soc_grid[k] + (v - o[k]) / self.ocv_slope[k]
        return 1.0  # pragma: no cover

    def rc_factors(self, dt: float) -> tuple[float, float]:
        """Exact zero-order-hold discretisation of Eq. (2): V_c+ = a V_c + b I.

        Returns (a, b) with a = exp(-dt/tau_RC) [1] and b = R1 (1 - a) [Ohm].
        """
        a = math.exp(-dt / self.tau_RC)
        return a, self.R1 * (1.0 - a)


def _default_cell() -> Cell:
    path = os.environ.get(CELL_ENV)
    return load_cell(path) if path else NOMINAL


DEFAULT_MODEL = CellModel(_default_cell())
"""The controller's default model: the project's cell, or the file named by $COSIM_CELL."""


def use_cell(path: str | os.PathLike | None) -> CellModel:
    """Make the cell file at ``path`` (None: the project's cell) the controller's default
    model, in this process and in the worker processes it starts (via $COSIM_CELL).

    DEFAULT_MODEL is re-initialised in place, so every block constructed afterwards with
    the default ``model`` is designed from that file. Bad files raise ValueError naming
    the file and key before anything is changed.
    """
    cell = NOMINAL if path is None else load_cell(path)
    if path is None:
        os.environ.pop(CELL_ENV, None)
    else:
        os.environ[CELL_ENV] = str(Path(path).resolve())
    DEFAULT_MODEL.__init__(cell)
    return DEFAULT_MODEL
