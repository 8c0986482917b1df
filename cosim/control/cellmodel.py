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

#: Environment variable naming the controller's default cell file (``cosim run/simulate
#: --cell PATH`` sets it, so that worker processes of a sweep inherit it). The plant FMUs
#: are built from the project's own cell file whatever it says.
CELL_ENV = "COSIM_CELL"


class CellModel:
    """Scalar, allocation-free view of a :class:`~cosim.cell.Cell` for Python blocks.

    Tables are linearly interpolated on the cell's evenly spaced SOC grid exactly as
    :meth:`Cell.ocv` / :meth:`Cell.mu` (and the C plant) do; SOC is clamped to [0, 1].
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
    # ocv, mu, slope, ocv3 and ocv_mu are closures built in _build_lookups (instance
    # attributes, all constants bound as default arguments): each segment k of the table
    # is stored as intercept + slope * SOC, so a lookup is a clamp, an int() and one
    # multiply-add (~0.15 us instead of ~0.6 us for a method reading attributes).
    def _build_lookups(self):
        inv, n2 = self.inv_soc_step, self.n_table - 2
        g = self.soc_grid
        so, sm = self.ocv_slope, self.mu_slope
        ao = [self.ocv_tab[k] - g[k] * so[k] for k in range(n2 + 1)]
        am = [self.mu_tab[k] - g[k] * sm[k] for k in range(n2 + 1)]

        def ocv(soc, ao=ao, so=so, inv=inv, n2=n2):
            """OCV(SOC) [V], Eq. (3); SOC clamped to [0, 1]."""
            s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
            k = int(s * inv)
            if k > n2:
                k = n2
            return ao[k] + so[k] * s

        def mu(soc, am=am, sm=sm, inv=inv, n2=n2):
            """Entropic coefficient mu(SOC) = dOCV/dT [V/K], Eq. (4)."""
            s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
            k = int(s * inv)
            if k > n2:
                k = n2
            return am[k] + sm[k] * s

        def slope(soc, so=so, inv=inv, n2=n2):
            """dOCV/dSOC of the table segment containing SOC [V]."""
            s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
            k = int(s * inv)
            if k > n2:
                k = n2
            return so[k]

        def ocv3(soc, d, ao=ao, so=so, inv=inv, n2=n2):
            """(OCV(SOC - d), OCV(SOC), OCV(SOC + d)) [V] (estimator hot path)."""
            s = soc - d
            s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
            k = int(s * inv)
            if k > n2:
                k = n2
            vm = ao[k] + so[k] * s
            s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
            k = int(s * inv)
            if k > n2:
                k = n2
            v0 = ao[k] + so[k] * s
            s = soc + d
            s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
            k = int(s * inv)
            if k > n2:
                k = n2
            return vm, v0, ao[k] + so[k] * s

        def ocv_mu(soc, ao=ao, so=so, am=am, sm=sm, inv=inv, n2=n2):
            """(OCV(SOC) [V], mu(SOC) [V/K]) (observer hot path)."""
            s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
            k = int(s * inv)
            if k > n2:
                k = n2
            return ao[k] + so[k] * s, am[k] + sm[k] * s

        self.ocv, self.mu, self.slope, self.ocv3, self.ocv_mu = ocv, mu, slope, ocv3, ocv_mu
        #: the same segments for the controller's C kernel (:mod:`cosim.control.fastpath`):
        #: OCV and mu intercepts and slopes per segment, 1/spacing, last segment index
        self.segments = (tuple(ao), tuple(so), tuple(am), tuple(sm), inv, n2)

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
