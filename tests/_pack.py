"""Test helpers for the pack plant (models/pack): drive a pack FMU with fmpy (FMI 2.0
indexed scalars or FMI 3.0 arrays, by the same array names), a spread of cell
parameters, and an independent numpy reference of the pack equations."""
from __future__ import annotations

import re

import numpy as np
from _plant import Plant

from cosim.cell import NOMINAL
from cosim.pack import PackArrangement

#: the cell state arrays of the pack FMU, in the Battery FMU's state order
CELL_STATES = ("SOC", "V_c", "T", "theta", "R")


class PackPlant(Plant):
    """A pack FMU (Co-Simulation) whose array variables are set and read by name as
    numpy arrays in both FMI versions (FMI 2: ``name[1]`` ... ``name[n]``)."""

    def __init__(self, path, arrangement, start_values=None, instantiate_only=False):
        self.arr = PackArrangement.parse(arrangement)
        super().__init__(path, instantiate_only=True)
        self.sizes = {}  # array name -> number of elements
        for v in self.md.modelVariables:
            if self.version == "2.0":
                m = re.fullmatch(r"(\w+)\[(\d+)\]", v.name)
                if m:
                    self.sizes[m.group(1)] = max(self.sizes.get(m.group(1), 0), int(m.group(2)))
            elif getattr(v, "shape", None):
                self.sizes[v.name] = int(np.prod(v.shape))
        if not instantiate_only:
            self.initialize(start_values)

    def initialize(self, start_values=None, booleans=None):
        if self.version == "2.0":
            self.fmu.setupExperiment(startTime=0.0)
        self.put(**(start_values or {}))
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def _refs(self, name):
        n = self.sizes.get(name, 1)
        if self.version == "2.0" and name in self.sizes:
            return [self.vr[f"{name}[{j + 1}]"] for j in range(n)], n
        return [self.vr[name]], n

    def put(self, **values):
        """Set variables by name; an array takes a sequence (or one value for all)."""
        for name, value in values.items():
            refs, n = self._refs(name)
            vals = np.broadcast_to(np.asarray(value, dtype=float).ravel(), (n,)).tolist()
            if self.version == "2.0":
                self.fmu.setReal(refs, vals)
            else:
                self.fmu.setFloat64(refs, vals)

    def take(self, name) -> np.ndarray:
        """An array (or a scalar as a 1-element array) by name."""
        refs, n = self._refs(name)
        if self.version == "2.0":
            return np.array(self.fmu.getReal(refs))
        return np.array(self.fmu.getFloat64(refs, n))


def spread(arrangement, seed=1, capacity=0.02, resistance=0.05, heat_capacity=0.03):
    """Per-cell parameters: capacity +-2 %, R0 +-5 %, heat capacity +-3 % (uniform)."""
    arr = PackArrangement.parse(arrangement)
    rng = np.random.default_rng(seed)
    n = arr.n_cells
    return {"capacity_scale": 1.0 + capacity * rng.uniform(-1, 1, n),
            "R0_scale": 1.0 + resistance * rng.uniform(-1, 1, n),
            "heat_capacity_scale": 1.0 + heat_capacity * rng.uniform(-1, 1, n)}


def pack_current(t, n_parallel=1):
    """Pack current [A] (> 0 discharge): a 1C charge of every branch, a rest, and a
    dynamic discharge."""
    one_c = NOMINAL.one_C_A * n_parallel
    if t < 900.0:
        return -1.0 * one_c
    if t < 1100.0:
        return 0.0
    return one_c * (0.8 + 0.6 * np.sin(2 * np.pi * t / 97.0) + (0.5 if (t // 45) % 2 else -0.2))


class PackReference:
    """The pack equations in numpy, independent of the C code: Eqs. (1)-(7) per cell
    (cosim.cell's OCV and entropy tables), the parallel split by a linear solve, and
    conduction G*(T_n - T_k) between the neighbours of cosim.pack.PackArrangement."""

    def __init__(self, arrangement, capacity_scale, R0_scale, heat_capacity_scale,
                 G_neighbour=0.0, R_bleed=33.0, cell=NOMINAL):
        self.arr = PackArrangement.parse(arrangement)
        self.c = cell
        self.mcp = cell.mass_kg * (cell.cp_J_per_kgK * np.asarray(heat_capacity_scale))
        self.theta0 = cell.theta0 / np.asarray(capacity_scale)
        self.R0 = cell.R0_ohm * np.asarray(R0_scale)
        self.G = G_neighbour
        self.R_bleed = R_bleed
        n = self.arr.n_cells
        self.L = np.zeros((n, n))  # the conduction: q = G * L @ T
        for k, m in self.arr.neighbour_pairs():
            self.L[k, m] += 1.0
            self.L[m, k] += 1.0
            self.L[k, k] -= 1.0
            self.L[m, m] -= 1.0

    def initial_state(self, soc0, T0=None):
        n = self.arr.n_cells
        T0 = self.c.T_ambient_K if T0 is None else T0
        return np.concatenate([np.broadcast_to(soc0, (n,)), np.zeros(n), np.full(n, T0),
                               self.theta0, self.R0])

    def split(self, soc, v_c, R, I, bleed):
        """Branch currents and group voltages: per group, [R_j I_j + V = a_j] and
        [sum I_j - G_bleed V = I], solved with numpy.linalg.solve."""
        arr = self.arr
        Np = arr.n_parallel
        a = self.c.ocv(soc) - v_c
        I_cell = np.empty(arr.n_cells)
        V = np.empty(arr.n_series)
        for g in range(arr.n_series):
            ks = list(arr.cells_of(g))
            A = np.zeros((Np + 1, Np + 1))
            b = np.zeros(Np + 1)
            for j, k in enumerate(ks):
                A[j, j] = R[k]
                A[j, Np] = 1.0
                b[j] = a[k]
                A[Np, j] = 1.0
            A[Np, Np] = -np.sum(np.asarray(bleed)[ks]) / self.R_bleed
            b[Np] = I
            x = np.linalg.solve(A, b)
            I_cell[ks] = x[:Np]
            V[g] = x[Np]
        return I_cell, V

    def derivatives(self, x, I, T_inf, f, bleed=0.0, dod=0.0, aging=None):
        n = self.arr.n_cells
        soc, v_c, T, theta, R = x.reshape(5, n)
        bleed = np.broadcast_to(bleed, (n,))
        Ik, _ = self.split(soc, v_c, R, I, bleed)
        c = self.c
        q_irr = Ik * v_c + Ik * Ik * R
        q_rev = -Ik * T * c.mu(soc)
        q_cond = self.G * (self.L @ T)
        dsoc = -theta * Ik
        dv_c = -v_c / c.tau_RC_s + Ik / c.C1_F
        dT = (-c.hA_W_per_K * (T - T_inf) + q_irr + q_rev + f + q_cond) / self.mcp
        if aging is None:
            dth = dR = np.zeros(n)
        else:
            dth, dR = aging.rates(theta, R, soc, T, Ik, dod)
        return np.concatenate([dsoc, dv_c, dT, dth, dR])
