"""The pack assembled from cell FMUs: one cell FMU per cell (this project's Battery.fmu
or any tool's, through a port map, :mod:`cosim.exchange.portmap`) and the pack's wiring,
as one block of the master with the ports of the pack plant FMU (``models/pack``).

:class:`PackWiring` connects the cells as the pack FMU does (:mod:`.arrangement`):
``n_parallel`` cells in parallel per group, ``n_series`` groups in series; a bleed
resistor ``R_bleed`` per cell switched by ``bleed[k]``; heat conduction
``G_neighbour * (T_n - T_k)`` between neighbouring cells, fed to each cell through its
fault-heat input ``f`` (the cell's own ``f[k]`` is added).

Two ways to run the cells:

* ``interface="me"`` (default): the cells' Model Exchange interfaces are integrated as
  one system by the project's integrator (:class:`cosim.fmu.ModelExchangeIntegrator`),
  so the algebraic coupling is exact at every right-hand side evaluation: the branch
  currents of each parallel group are solved from the cells themselves. A cell's
  terminal voltage is sampled at two currents (V_t at I = 0 and at a probe current)
  for an affine model V_t = c + s*I per cell (exact for an equivalent-circuit cell);
  with it the group equations V_k = V, sum I_k = I + G_bleed*V are solved in closed
  form, the currents are set and V_t is read back; a cell whose V_t is not affine in I
  (e.g. a Butler-Volmer overpotential) is refined by secant (Newton) steps until every
  V_k agrees with the group voltage to ``split_tol_V``. The sum of the branch currents
  is I + G_bleed*V by construction. Thermal coupling uses the cells' temperatures at the
  same evaluation.
* ``interface="cs"``: each cell is a Co-Simulation FMU stepped with the pack current
  held; exact only for what needs no algebraic coupling: series packs (n_parallel = 1)
  without thermal coupling or bleed, where every cell carries the pack current. For
  such a pack and this project's cell it gives, cell by cell, the doubles of the pack
  FMU (both integrate each cell with the Battery FMU's integrator).

The model of the N cells seen by the integrator (:class:`_PackModel`) is a Model
Exchange model with the FMI 3.0 calling convention of the functions the integrator
binds, so the integrator runs unchanged.

Ports, as the pack FMU's (FMI 3 arrays; recorded as ``block.port[i]``, 0-based, and
``result["block.port"]`` is samples x cells): inputs ``I`` [A] (pack current, > 0
discharge), ``T_inf`` [K] (when the map has it), ``f`` [W] (per cell, when the map has
it), ``bleed`` [1] (per cell, ME only); outputs ``V_pack`` [V], ``V_group`` [V] (per
group), ``V_t`` [V], ``T`` [K], ``SOC`` [1] (when the map has it), ``I_cell`` [A] and,
ME only, ``I_bleed`` [A] (per cell).
"""
from __future__ import annotations

import ctypes
import logging
import math
import os
from collections.abc import Mapping, Sequence
from ctypes import POINTER, c_bool, c_double, c_size_t, c_uint, c_uint32, c_void_p
from typing import Any

import numpy as np

from ..blocks import Block
from ..errors import FmuError
from .arrangement import PackArrangement

__all__ = ["BATTERY_PORT_MAP", "PackWiring", "battery_cell_start"]

log = logging.getLogger("cosim.pack")

#: the port map of this project's Battery.fmu: its names, units and sign are canonical
BATTERY_PORT_MAP = {
    "plant": {"name": "Battery"},
    "outputs": {"V_t": {"variable": "V_t"}, "T": {"variable": "T"}, "SOC": {"variable": "SOC"}},
    "inputs": {"I": {"variable": "I"}, "T_inf": {"variable": "T_inf"}, "f": {"variable": "f"}},
    "initial": {"SOC": {"variable": "SOC"}, "T": {"variable": "T"}},
}


def battery_cell_start(capacity_scale: float = 1.0, R0_scale: float = 1.0,
                       heat_capacity_scale: float = 1.0, cell=None) -> dict[str, float]:
    """Start values of Battery.fmu for a cell with the pack FMU's spread parameters
    ``capacity_scale``, ``R0_scale``, ``heat_capacity_scale`` (the same doubles: theta =
    theta_nominal/capacity_scale, R = R0_nominal*R0_scale, c_p*heat_capacity_scale)."""
    from ..cell import NOMINAL

    c = cell or NOMINAL
    return {"theta": c.theta0 / float(capacity_scale), "R": c.R0_ohm * float(R0_scale),
            "c_p": c.cp_J_per_kgK * float(heat_capacity_scale)}


class _Cell:
    """One cell FMU as the wiring drives it: raw Real get/set on preallocated buffers,
    its maps to and from the canonical signals, its slice of the pack state vector."""

    def __init__(self, mapped, index: int):
        self.mapped = mapped
        self.block = mapped.block
        self.index = index
        self.name = self.block.name
        self.pmap = mapped.map
        self.has_f = self.pmap.has("inputs", "f")
        self.has_T_inf = self.pmap.has("inputs", "T_inf")
        self.has_soc = self.pmap.has("outputs", "SOC")
        self.n = 0
        self.offset = 0

    def bind(self):
        """After the block started: bound functions, value references, buffers."""
        b = self.block.binding
        if b is None:
            raise RuntimeError(f"{self.name}: the cell FMU is not running in this process")
        self.b = b
        self.v = v = b.version
        self.comp = b.comp
        real = "Real" if v == 2 else "Float64"
        self.set_fn = f"fmi{v}Set{real}"
        self.get_fn = f"fmi{v}Get{real}"
        self.deriv_fn = "fmi2GetDerivatives" if v == 2 else "fmi3GetContinuousStateDerivatives"
        names = [self.set_fn, self.get_fn]
        if self.block.interface == "me":
            names += [f"fmi{v}SetTime", f"fmi{v}SetContinuousStates", self.deriv_fn,
                      f"fmi{v}GetContinuousStates", f"fmi{v}GetNominalsOfContinuousStates",
                      f"fmi{v}CompletedIntegratorStep", f"fmi{v}EnterEventMode",
                      f"fmi{v}EnterContinuousTimeMode",
                      "fmi2NewDiscreteStates" if v == 2 else "fmi3UpdateDiscreteStates"]
        raw = b.bind(names)
        self.raw = raw
        VR = c_uint if v == 2 else c_uint32
        var = self.block.variables
        pm = self.pmap

        def vr_of(section, signal):
            spec = pm.spec(section, signal)
            fv = var[spec.variable]
            if fv.kind != "real" or fv.size != 1:
                raise TypeError(f"{self.name}: {spec.variable!r} ({section}.{signal}) must be a "
                                f"Real scalar for the pack wiring")
            return fv.vr

        def lin(pmap_):
            return float(pmap_.gain), float(pmap_.offset)

        # canonical -> FMU for inputs, FMU -> canonical for outputs: x * gain + offset
        self.I_map = lin(pm.spec("inputs", "I").from_canonical())
        self.f_map = lin(pm.spec("inputs", "f").from_canonical()) if self.has_f else None
        self.T_inf_map = lin(pm.spec("inputs", "T_inf").from_canonical()) if self.has_T_inf else None
        self.Vt_map = lin(pm.spec("outputs", "V_t").to_canonical())
        self.T_map = lin(pm.spec("outputs", "T").to_canonical())
        self.soc_map = lin(pm.spec("outputs", "SOC").to_canonical()) if self.has_soc else None
        # one set of I (and f), one get of V_t (and T, SOC): ctypes arrays built once
        self.vr_I = (VR * 1)(vr_of("inputs", "I"))
        self.vr_If = (VR * 2)(vr_of("inputs", "I"), vr_of("inputs", "f")) if self.has_f else None
        self.vr_T_inf = (VR * 1)(vr_of("inputs", "T_inf")) if self.has_T_inf else None
        outs = [vr_of("outputs", "V_t"), vr_of("outputs", "T")]
        if self.has_soc:
            outs.append(vr_of("outputs", "SOC"))
        self.vr_out = (VR * len(outs))(*outs)
        self.n_out = len(outs)
        self.buf_in = (c_double * 2)()
        self.buf_out = (c_double * len(outs))()
        self.sz = {k: c_size_t(k) for k in (1, 2, 3)}
        self.fsetr = raw[self.set_fn]
        self.fgetr = raw[self.get_fn]
        self.n = self.block.n_states
        self.nx = c_size_t(self.n)

    # ---- values in canonical units -------------------------------------------------------
    def _set(self, vrs, n, t):
        sz = self.sz[n]
        st = (self.fsetr(self.comp, vrs, sz, self.buf_in) if self.v == 2
              else self.fsetr(self.comp, vrs, sz, self.buf_in, sz))
        if st:
            self.b.chk(self.set_fn, st, t, extra=f"while setting the cell current of {self.name}")

    def set_current(self, I: float, t: float) -> None:
        g, o = self.I_map
        self.buf_in[0] = g * I + o
        self._set(self.vr_I, 1, t)

    def set_current_and_heat(self, I: float, f: float, t: float) -> None:
        if not self.has_f:
            self.set_current(I, t)
            return
        g, o = self.I_map
        self.buf_in[0] = g * I + o
        g, o = self.f_map
        self.buf_in[1] = g * f + o
        self._set(self.vr_If, 2, t)

    def set_coolant(self, T_inf: float, t: float) -> None:
        if self.has_T_inf:
            g, o = self.T_inf_map
            self.buf_in[0] = g * T_inf + o
            self._set(self.vr_T_inf, 1, t)

    def read(self, n: int, t: float) -> ctypes.Array:
        """The first n of (V_t, T, SOC) in the FMU's units, into ``buf_out``."""
        sz = self.sz[n]
        st = (self.fgetr(self.comp, self.vr_out, sz, self.buf_out) if self.v == 2
              else self.fgetr(self.comp, self.vr_out, sz, self.buf_out, sz))
        if st:
            self.b.chk(self.get_fn, st, t, extra=f"while reading the terminal voltage of {self.name}")
        return self.buf_out

    def v_t(self, t: float) -> float:
        g, o = self.Vt_map
        return g * self.read(1, t)[0] + o

    def canonical_outputs(self, t: float) -> tuple[float, float, float]:
        """(V_t [V], T [K], SOC [1] or nan)."""
        buf = self.read(self.n_out, t)
        g, o = self.Vt_map
        vt = g * buf[0] + o
        g, o = self.T_map
        T = g * buf[1] + o
        if self.soc_map is None:
            return vt, T, math.nan
        g, o = self.soc_map
        return vt, T, g * buf[2] + o

    def call(self, fn: str, *args, t: float | None = None) -> None:
        st = self.raw[fn](self.comp, *args)
        if st:
            self.b.chk(fn, st, t)


class _PackModel:
    """The N cells as one Model Exchange model for :class:`ModelExchangeIntegrator`: the
    integrator's binding (``version``, ``name``, ``comp``, ``raw``, ``bind``, ``chk``,
    ``error``), whose ``raw`` functions follow the FMI 3.0 signatures and fan out to the
    cells; the parallel split and the conduction heat are solved at every derivative
    evaluation (see the module docstring)."""

    version = 3

    def __init__(self, wiring: PackWiring, cells: list[_Cell]):
        self.w = wiring
        self.arr = wiring.arrangement
        self.cells = cells
        self.name = wiring.name
        self.comp = c_void_p(0)
        self.n = sum(c.n for c in cells)
        self.t = math.nan
        self._views: dict[tuple[int, int], np.ndarray] = {}
        self._cell_ptrs: dict[int, list[c_void_p]] = {}
        self._in_event = [False] * len(cells)  # cells in event mode
        N = self.arr.n_cells
        self.I_cell = np.zeros(N)
        self.V_group = np.zeros(self.arr.n_series)
        self.T = [0.0] * N
        self._groups = [list(self.arr.cells_of(g)) for g in range(self.arr.n_series)]
        self._neighbours = [self.arr.neighbours(k) for k in range(N)]
        self.solved = False
        self.raw = {
            "fmi3SetTime": self._set_time,
            "fmi3SetContinuousStates": self._set_states,
            "fmi3GetContinuousStateDerivatives": self._derivatives,
            "fmi3GetEventIndicators": self._indicators,
            "fmi3CompletedIntegratorStep": self._completed,
            "fmi3EnterEventMode": self._enter_event,
            "fmi3EnterContinuousTimeMode": self._enter_ct,
            "fmi3GetContinuousStates": self._get_states,
            "fmi3GetNominalsOfContinuousStates": self._get_nominals,
            "fmi3UpdateDiscreteStates": self._update_discrete,
        }

    # ---- the binding interface of the integrator ---------------------------------------
    def bind(self, names):
        missing = [n for n in names if n not in self.raw]
        if missing:
            raise AttributeError(f"{self.name}: the pack model has no {missing}")
        return self.raw

    def error(self, function, status, time=None, extra=""):
        t = self.t if time is None else time
        return FmuError(f"block {self.name!r}: {function} failed at t = {t:.9g} s"
                        + (f" ({extra})" if extra else ""), block=self.name, function=function,
                        status="Error", time=t)

    def chk(self, function, st, time=None, extra=""):
        if st:
            raise self.error(function, st, time, extra)

    def now(self):
        return self.t

    # ---- helpers ----------------------------------------------------------------------------
    def _view(self, ptr, n) -> np.ndarray:
        addr = ctypes.cast(ptr, c_void_p).value or 0
        key = (addr, n)
        v = self._views.get(key)
        if v is None:
            v = self._views[key] = np.ctypeslib.as_array(ctypes.cast(ptr, POINTER(c_double)), (n,))
        return v

    def _slices(self, ptr) -> list[c_void_p]:
        """Pointers to each cell's slice of the vector at ``ptr``."""
        addr = ctypes.cast(ptr, c_void_p).value or 0
        out = self._cell_ptrs.get(addr)
        if out is None:
            out = self._cell_ptrs[addr] = [c_void_p(addr + 8 * c.offset) for c in self.cells]
        return out

    def _check_n(self, n, fn):
        if int(getattr(n, "value", n)) != self.n:
            raise self.error(fn, 3, extra=f"{getattr(n, 'value', n)} states for the pack's {self.n}")

    # ---- the FMI functions the integrator calls ----------------------------------------
    def _set_time(self, comp, t):
        self.t = tc = float(getattr(t, "value", t))
        tt = c_double(tc)
        for c in self.cells:
            c.call(f"fmi{c.v}SetTime", tt, t=tc)
        self.solved = False
        return 0

    def _set_states(self, comp, xp, n):
        self._check_n(n, "SetContinuousStates")
        for c, p in zip(self.cells, self._slices(xp)):
            c.call(f"fmi{c.v}SetContinuousStates", p, c.nx, t=self.t)
        self.solved = False
        return 0

    def _get_states(self, comp, xp, n):
        self._check_n(n, "GetContinuousStates")
        for c, p in zip(self.cells, self._slices(xp)):
            c.call(f"fmi{c.v}GetContinuousStates", p, c.nx, t=self.t)
        return 0

    def _get_nominals(self, comp, xp, n):
        self._check_n(n, "GetNominalsOfContinuousStates")
        for c, p in zip(self.cells, self._slices(xp)):
            c.call(f"fmi{c.v}GetNominalsOfContinuousStates", p, c.nx, t=self.t)
        return 0

    def _derivatives(self, comp, dxp, n):
        self._check_n(n, "GetContinuousStateDerivatives")
        self.solve(self.t)
        for c, p in zip(self.cells, self._slices(dxp)):
            c.call(c.deriv_fn, p, c.nx, t=self.t)
        return 0

    def _indicators(self, comp, zp, n):
        return 0  # the wiring refuses cells with event indicators

    def _completed(self, comp, no_set_state, enter_p, term_p):
        enter = term = False
        for k, c in enumerate(self.cells):
            if c.v == 2:
                e, tm = ctypes.c_int(), ctypes.c_int()
                c.call("fmi2CompletedIntegratorStep", 1, ctypes.byref(e), ctypes.byref(tm), t=self.t)
            else:
                e, tm = c_bool(), c_bool()
                c.call("fmi3CompletedIntegratorStep", c_bool(True), ctypes.byref(e),
                       ctypes.byref(tm), t=self.t)
            enter = enter or bool(e.value)
            term = term or bool(tm.value)
        enter_p.contents.value = enter
        term_p.contents.value = term
        return 0

    def _enter_event(self, comp):
        for k, c in enumerate(self.cells):
            if not self._in_event[k]:
                c.call(f"fmi{c.v}EnterEventMode", t=self.t)
                self._in_event[k] = True
        return 0

    def _update_discrete(self, comp, need_p, term_p, nominals_p, values_p, next_def_p, next_p):
        need = term = values = next_def = False
        nxt = math.inf
        for k, c in enumerate(self.cells):
            if not self._in_event[k]:
                continue  # (the cells' own start left them in continuous-time mode)
            if c.v == 2:
                from fmpy.fmi2 import fmi2EventInfo
                info = fmi2EventInfo()
                c.call("fmi2NewDiscreteStates", ctypes.byref(info), t=self.t)
                flags = (info.newDiscreteStatesNeeded, info.terminateSimulation,
                         info.valuesOfContinuousStatesChanged, info.nextEventTimeDefined)
                t_next = info.nextEventTime
            else:
                bs = [c_bool() for _ in range(5)]
                d = c_double()
                c.call("fmi3UpdateDiscreteStates", *[ctypes.byref(b) for b in bs], ctypes.byref(d),
                       t=self.t)
                flags = (bs[0].value, bs[1].value, bs[3].value, bs[4].value)
                t_next = d.value
            need = need or bool(flags[0])
            term = term or bool(flags[1])
            values = values or bool(flags[2])
            if flags[3]:
                next_def = True
                nxt = min(nxt, t_next)
        need_p.contents.value = need
        term_p.contents.value = term
        nominals_p.contents.value = False
        values_p.contents.value = values
        next_def_p.contents.value = next_def
        next_p.contents.value = nxt if next_def else 0.0
        return 0

    def _enter_ct(self, comp):
        for k, c in enumerate(self.cells):
            if self._in_event[k]:
                c.call(f"fmi{c.v}EnterContinuousTimeMode", t=self.t)
                self._in_event[k] = False
        self.solved = False
        return 0

    # ---- the algebraic part: current split and conduction --------------------------------
    def solve(self, t: float) -> None:
        """Set every cell's current (the exact split of its group) and heat input
        (fault + conduction from its neighbours) for the states the cells hold now."""
        if self.solved:
            return
        w, cells = self.w, self.cells
        I = w.I
        heat = [float(x) for x in w.f]
        G = w.G_neighbour
        if G > 0.0:
            T = self.T
            for k, c in enumerate(cells):
                T[k] = c.canonical_outputs(t)[1]
            for k, ns in enumerate(self._neighbours):
                q = 0.0
                for n in ns:
                    q += T[n] - T[k]
                heat[k] += G * q
        bleed_G = [float(b) / w.R_bleed for b in w.bleed]  # closed bleed resistors [S]
        for g, ks in enumerate(self._groups):
            gb = 0.0
            for k in ks:
                gb += bleed_G[k]
            if len(ks) == 1 and gb == 0.0:
                k = ks[0]
                cells[k].set_current_and_heat(I, heat[k], t)
                self.I_cell[k] = I
                self.V_group[g] = math.nan  # the cell's V_t, read with the outputs
                continue
            self._split_group(g, ks, I, gb, heat, t)
        self.solved = True

    def _split_group(self, g: int, ks: list[int], I: float, gb: float, heat: list[float],
                     t: float) -> None:
        """The branch currents of group g (see the module docstring)."""
        cells, w = self.cells, self.w
        n = len(ks)
        I_probe = (I + gb * 3.0) / n  # about the branch current (3 V: a cell voltage)
        if abs(I_probe) < 1e-3:
            I_probe = 1.0
        icept, slope, older = [], [], []  # V_t ~ icept + slope*I; an older (I, V_t) sample
        for k in ks:
            c = cells[k]
            c.set_current(0.0, t)
            v0 = c.v_t(t)
            c.set_current(I_probe, t)
            s = (c.v_t(t) - v0) / I_probe
            if not s < 0.0:
                raise self.error("current split", 3, t,
                                 f"group {g + 1}: the terminal voltage of cell {k + 1} does not "
                                 f"fall with its discharge current at the same instant "
                                 f"(dV_t/dI = {s:.3g} Ohm); the parallel split needs V_t to "
                                 f"depend directly on I")
            icept.append(v0)
            slope.append(s)
            older.append((I_probe, v0 + s * I_probe))
        for _ in range(w.split_max_iterations):
            if n == 1:
                V = (icept[0] + slope[0] * I) / (1.0 - slope[0] * gb)
                Ik = [I + gb * V]
            else:
                # V = c_j + s_j I_j, sum I_j = I + gb V -> V (sum 1/s_j - gb) = I + sum c_j/s_j
                sum_inv = sum_c = 0.0
                for c_j, s_j in zip(icept, slope):
                    sum_inv += 1.0 / s_j
                    sum_c += c_j / s_j
                V = (I + sum_c) / (sum_inv - gb)
                Ik = [(V - c_j) / s_j for c_j, s_j in zip(icept, slope)]
            worst = 0.0
            for j, k in enumerate(ks):
                c = cells[k]
                c.set_current_and_heat(Ik[j], heat[k], t)
                vk = c.v_t(t)
                worst = max(worst, abs(vk - V))
                i_old, v_old = older[j]
                if Ik[j] != i_old:  # secant (Newton) update of the cell's affine model
                    slope[j] = (vk - v_old) / (Ik[j] - i_old)
                icept[j] = vk - slope[j] * Ik[j]
                older[j] = (Ik[j], vk)
            if worst <= w.split_tol_V:
                break
        else:
            raise self.error("current split", 3, t,
                             f"group {g + 1}: the cell voltages did not agree to "
                             f"{w.split_tol_V:g} V after {w.split_max_iterations} secant steps "
                             f"(worst {worst:.3g} V)")
        for j, k in enumerate(ks):
            self.I_cell[k] = Ik[j]
        self.V_group[g] = V


class PackWiring(Block):
    """A pack of ``arrangement.n_cells`` cell FMUs, wired as the pack plant FMU (see the
    module docstring for the method and the ports).

    Parameters
    ----------
    name : block name ("pack"); the cells are named "<name>.cell<k>", k = 1..N.
    arrangement : "4p24s" or a :class:`~cosim.pack.PackArrangement`.
    cell_fmu : path of the cell FMU (every cell), or one path per cell.
    port_map : a :class:`~cosim.exchange.portmap.PlantMap`, the path of a port-map file,
        or None for this project's Battery.fmu (:data:`BATTERY_PORT_MAP`). Needs
        [inputs.f] for thermal coupling and fault heat, [inputs.T_inf] for the coolant.
    cell_start : one mapping of FMU start values per cell (the spread, in the FMU's own
        variable names; :func:`battery_cell_start` for Battery.fmu), or None.
    start : FMU start values for every cell (before ``cell_start``).
    soc0 : initial SOC (canonical; one value or one per cell) through [initial.SOC].
    interface : "me" (default) or "cs" (series packs without coupling or bleed).
    G_neighbour : thermal conductance between neighbouring cells [W/K].
    R_bleed : bleed resistance per cell [Ohm] (ME).
    rtol, atol, max_step, solver : the ME integrator (atol times the state nominals).
    split_tol_V : the cell voltages of a group agree to this [V] (ME).
    """

    def __init__(self, name: str, arrangement, cell_fmu: str | os.PathLike | Sequence, *,
                 port_map=None, cell_start: Sequence[Mapping[str, Any]] | None = None,
                 start: Mapping[str, Any] | None = None, soc0: float | Sequence[float] | None = None,
                 interface: str = "me", G_neighbour: float = 0.0, R_bleed: float = 33.0,
                 rtol: float = 1e-9, atol: float = 1e-9, max_step: float | None = None,
                 solver: str = "auto", split_tol_V: float = 1e-12, split_max_iterations: int = 20,
                 period: float | None = None):
        from ..exchange.portmap import PlantMap

        super().__init__(name, period)
        self.arrangement = arr = PackArrangement.parse(arrangement)
        N = arr.n_cells
        if interface not in ("me", "cs"):
            raise ValueError(f"PackWiring {name!r}: interface must be 'me' or 'cs', got {interface!r}")
        self.interface = interface
        self.G_neighbour = float(G_neighbour)
        self.R_bleed = float(R_bleed)
        if not (self.G_neighbour >= 0.0 and math.isfinite(self.G_neighbour)):
            raise ValueError(f"PackWiring {name!r}: G_neighbour = {G_neighbour!r} W/K must be >= 0")
        if not (self.R_bleed > 0.0 and math.isfinite(self.R_bleed)):
            raise ValueError(f"PackWiring {name!r}: R_bleed = {R_bleed!r} Ohm must be positive")
        if interface == "cs" and (arr.n_parallel > 1 or self.G_neighbour > 0.0):
            raise ValueError(
                f"PackWiring {name!r}: interface='cs' steps every cell with the pack current held, "
                f"exact only for a series pack without thermal coupling ({arr.name}, G_neighbour = "
                f"{self.G_neighbour:g} W/K); use interface='me' (the cells integrated together, "
                f"the parallel split and the conduction solved at every evaluation)")
        self.split_tol_V = float(split_tol_V)
        self.split_max_iterations = int(split_max_iterations)
        self.rtol, self.atol, self.max_step, self.solver = rtol, atol, max_step, solver

        if port_map is None:
            pmap = PlantMap.from_dict(BATTERY_PORT_MAP, source="Battery port map")
        elif isinstance(port_map, PlantMap):
            pmap = port_map
        else:
            pmap = PlantMap.load(port_map)
        self.port_map = pmap
        if isinstance(cell_fmu, (str, os.PathLike)):
            paths = [cell_fmu] * N
        else:
            paths = list(cell_fmu)
            if len(paths) != N:
                raise ValueError(f"PackWiring {name!r}: {len(paths)} cell FMUs for the {N} cells "
                                 f"of {arr.name}")
        if cell_start is not None and len(cell_start) != N:
            raise ValueError(f"PackWiring {name!r}: cell_start has {len(cell_start)} entries for "
                             f"the {N} cells of {arr.name}")
        socs = [None] * N if soc0 is None else (
            [float(soc0)] * N if np.ndim(soc0) == 0 else [float(x) for x in soc0])
        if len(socs) != N:
            raise ValueError(f"PackWiring {name!r}: soc0 has {len(socs)} values for {N} cells")
        if self.G_neighbour > 0.0 and not pmap.has("inputs", "f"):
            raise ValueError(f"PackWiring {name!r}: thermal coupling feeds the conducted heat to "
                             f"each cell's fault-heat input, but {pmap.source} has no [inputs.f]")
        self.cells: list[_Cell] = []
        for k in range(N):
            values = dict(start or {})
            values.update(cell_start[k] if cell_start is not None else {})
            mapped = pmap.instantiate(paths[k], name=f"{name}.cell{k + 1}", soc0=socs[k],
                                      start=values, interface=interface, rtol=rtol, atol=atol)
            if mapped.block.n_event_indicators:
                raise ValueError(f"PackWiring {name!r}: cell FMU {paths[k]} has event indicators; "
                                 f"the pack wiring integrates cells without state events")
            self.cells.append(_Cell(mapped, k))

        c0 = self.cells[0]
        ins = ["I"] + (["T_inf"] if c0.has_T_inf else []) + (["f"] if c0.has_f else [])
        if interface == "me":
            ins.append("bleed")
        outs = ["V_pack", "V_group", "V_t", "T"] + (["SOC"] if c0.has_soc else []) + ["I_cell"]
        if interface == "me":
            outs.append("I_bleed")
        self.inputs = tuple(ins)
        self.outputs = tuple(outs)
        per = {"V_group": (arr.n_series,)}
        self.port_shapes = {p: per.get(p, (N,) if p in ("f", "bleed", "V_t", "T", "SOC", "I_cell",
                                                        "I_bleed") else ()) for p in ins + outs}
        self.port_sizes = {p: math.prod(s) if s else 1 for p, s in self.port_shapes.items()}
        self.port_kinds = {p: "real" for p in ins + outs}
        self.units = {"I": "A", "T_inf": "K", "f": "W", "bleed": "1", "V_pack": "V", "V_group": "V",
                      "V_t": "V", "T": "K", "SOC": "1", "I_cell": "A", "I_bleed": "A"}
        self.units = {p: u for p, u in self.units.items() if p in ins + outs}
        # unconnected inputs: no current, no fault, open bleed switches, and the cell
        # FMU's own coolant temperature
        self.input_start = []
        for p in ins:
            if p == "T_inf":
                spec = pmap.spec("inputs", "T_inf")
                var = c0.block.variables[spec.variable]
                T0 = float(var.start) if var.start is not None else math.nan
                self.input_start.append(spec.to_canonical().apply(T0))
            else:
                self.input_start += [0.0] * self.port_sizes[p]
        self.I = 0.0
        self.T_inf = math.nan
        self.f = np.zeros(N)
        self.bleed = np.zeros(N)
        self._model: _PackModel | None = None
        self._me = None
        self.time = math.nan

    # ---- inputs --------------------------------------------------------------------------------
    def _take_inputs(self, u: Sequence[float]) -> None:
        pos = 0
        for p in self.inputs:
            n = self.port_sizes[p]
            vals = u[pos:pos + n]
            pos += n
            if p == "I":
                self.I = float(vals[0])
            elif p == "T_inf":
                self.T_inf = float(vals[0])
            elif p == "f":
                self.f[:] = vals
            elif p == "bleed":
                b = np.asarray(vals, dtype=float)
                if not np.all((b >= 0.0) & (b <= 1.0)):
                    k = int(np.nonzero(~((b >= 0.0) & (b <= 1.0)))[0][0])
                    raise ValueError(f"block {self.name!r}: bleed[{k}] = {b[k]!r} at t = "
                                     f"{self.time:.9g} s must be in [0, 1]")
                self.bleed[:] = b

    def _cell_inputs(self, c: _Cell, I_cell: float, heat: float) -> list[float]:
        """The cell block's input ports (the map's [inputs] order), in the FMU's units."""
        out = []
        for (sec, sig), spec in c.pmap.ports.items():
            if sec != "inputs":
                continue
            value = {"I": I_cell, "T_inf": self.T_inf, "f": heat}[sig]
            out.append(spec.from_canonical().apply(value))
        return out

    # ---- the block interface -----------------------------------------------------------------
    def start(self, t0: float, u: Sequence[float]) -> Sequence[float]:
        self.time = float(t0)
        self._take_inputs(list(u))
        try:
            for c in self.cells:
                c.block.start(t0, self._cell_inputs(c, self.I, float(self.f[c.index])))
                c.bind()
            if self.interface == "me":
                self._start_me(t0)
            return self._outputs(t0)
        except BaseException:
            self.finish()
            raise

    def _start_me(self, t0: float) -> None:
        from ..fmu.model_exchange import ModelExchangeIntegrator

        off = 0
        for c in self.cells:
            c.offset = off
            off += c.n
        self._model = _PackModel(self, self.cells)
        self._me = ModelExchangeIntegrator(self._model, self._model.n, 0, rtol=self.rtol,
                                           atol=self.atol, max_step=self.max_step,
                                           name=self.name, solver=self.solver)
        self._me.initialize(t0)

    def step(self, t: float, dt: float, u: Sequence[float]) -> Sequence[float]:
        self.time = t
        self._take_inputs(u)
        if self.interface == "cs":
            for c in self.cells:
                c.block.step(t, dt, self._cell_inputs(c, self.I, float(self.f[c.index])))
            self.time = t + dt
            return self._outputs(t + dt)
        for c in self.cells:
            c.set_coolant(self.T_inf, t)
        m = self._model
        m.solved = False  # new inputs
        self._me.advance(t, dt)
        if self._me.terminated is not None:
            raise FmuError(f"block {self.name!r}: a cell FMU asked to terminate at t = "
                           f"{self._me.terminated:.9g} s", block=self.name,
                           function="CompletedIntegratorStep", status="OK", time=self._me.terminated)
        self.time = t + dt
        return self._outputs(t + dt)

    def _outputs(self, t: float) -> list[float]:
        arr = self.arrangement
        N = arr.n_cells
        vt, T, soc = np.empty(N), np.empty(N), np.empty(N)
        if self.interface == "me":
            self._model.solve(t)
            I_cell = self._model.I_cell.copy()
            V_group = self._model.V_group.copy()
        else:
            I_cell = np.full(N, self.I)
            V_group = np.full(arr.n_series, math.nan)
        for k, c in enumerate(self.cells):
            vt[k], T[k], soc[k] = c.canonical_outputs(t)
        for g in range(arr.n_series):
            if math.isnan(V_group[g]):  # a series cell: the group voltage is its V_t
                V_group[g] = vt[arr.n_parallel * g]
        I_bleed = self.bleed * V_group[[arr.group_of(k) for k in range(N)]] / self.R_bleed
        # the group voltages added in series order (as the pack FMU adds them)
        values = {"V_pack": [sum(float(v) for v in V_group)], "V_group": V_group, "V_t": vt, "T": T,
                  "SOC": soc, "I_cell": I_cell, "I_bleed": I_bleed}
        out: list[float] = []
        for p in self.outputs:
            out.extend(float(x) for x in values[p])
        return out

    def finish(self) -> None:
        """Finish every cell FMU; safe after errors and more than once."""
        for c in self.cells:
            try:
                c.block.finish()
            except Exception as e:  # noqa: BLE001 - free the other cells too
                log.warning("%s: finishing %s failed: %s", self.name, c.name, e)
        self._me = None
        self._model = None
