"""A second, physics-based aging truth: a PyBaMM cell with SEI growth and lithium plating.

Model
    ``pybamm.lithium_ion.SPM`` with options (:data:`MODEL_OPTIONS`)::

        {"SEI": "solvent-diffusion limited", "SEI porosity change": "true",
         "lithium plating": "partially reversible", "lithium plating porosity change": "true",
         "thermal": "lumped"}

    and ``ParameterValues("OKane2022")``: the LG M50 NMC811|graphite-SiOx 5 Ah cell of
    O'Kane et al., Phys. Chem. Chem. Phys. 24 (2022) 7909 (Chen et al. 2020 electrodes),
    whose paper uses the same SEI law (solvent-diffusion limited) and partially
    reversible plating (O'Kane et al. 2020). The parameter set is used as published;
    the only changes are the model inputs (current, ambient temperature, initial state).
    SPM, not SPMe or DFN: 46 states. Its reactions are averaged over each electrode: it
    sees neither the electrolyte polarisation nor the uneven reaction across the
    negative electrode that concentrate plating near the separator in a DFN, so it tends
    to under-state plating at high rate (a property of this truth).

Laws (PyBaMM's, quoted so that tests can check them)
    SEI, solvent-diffusion limited (Marquis 2020, Eq. 5.91): j_SEI = -F c_sol D_sol(T)/L,
    and L grows as dL/dt = -V_bar j_SEI/(z F) (z = 1 here, "Ratio of lithium moles to SEI
    moles"): at constant T, L(t)^2 = L0^2 + 2 V_bar c_sol D_sol t, independent of the
    potential and the current: SEI loss depends on the charger only through time and
    temperature (D_sol Arrhenius, E_a = 38 kJ/mol).
    Plating, partially reversible (O'Kane 2020, 2022): Butler-Volmer plating and
    stripping on the graphite surface (exchange current F k c_e, k = 1e-9 m/s), the
    plating rate growing exponentially as the surface potential phi_s - phi_e (less the
    film drop) falls towards 0 V vs Li: high current at high SOC and low temperature
    plate. Reversible plated lithium turns into dead lithium at the rate
    gamma_0 L_SEI,0 / L_SEI (gamma_0 = 1e-6 1/s): the longer plated lithium stays before
    it is stripped, the more of it is lost.

Integration (why not ``Simulation.step``)
    PyBaMM's discretised model is an ODE here (46 states, no algebraic equations). It is
    integrated in-process with CasADi's CVODES (BDF, rtol 1e-6, atol 1e-8 on PyBaMM's
    scaled states) on the right-hand side PyBaMM exports (``concatenated_rhs.to_casadi``),
    the outputs a tick needs as one CasADi function of the state (the rest on demand).
    Measured here (``cosim bench --only bench_pybamm_truth``, 2 shared cores): a 1 s step
    costs 0.75-1.8 ms, 3-5x less than ``Simulation.step`` with IDAKLU at its default
    tolerances (6-10 ms, mostly its Python bookkeeping per call), and a stretch at
    constant inputs integrated on one output grid 0.1-0.35 ms per second (CVODES keeps
    its step size, no restart; the block's lookahead).
    ``tests/test_aging_pybamm.py`` checks the trajectory against ``Simulation.step`` with
    PyBaMM's own solver. The solver's voltage cut-offs are not events here: keeping the
    cell in its window is the charger's job; the plant refuses (:class:`PybammCellError`,
    naming the time) to go where the model is not defined (a surface stoichiometry
    outside (0, 1), a non-finite output).

Why a master block, not an FMU
    A pythonfmu export would run the same Python code in the same process (pythonfmu
    embeds the interpreter) behind an FMI call layer, and would have to serialise the
    aging state to carry it from one cycle's run to the next; the block keeps the cell
    object across runs and costs nothing per call. An FMU of a PyBaMM cell for other
    tools exists already (``models/foreign/pybamm_lfp``, the foreign-plants study).

Observables
    SOC: the positive electrode's average lithiation on the fresh cell's window,
    (y_0 - y)/(y_0 - y_100). No side reaction acts on the positive electrode, so this is
    also the charge count soc0 - Q_discharged/Q_window (tested); it is the test bench's
    SOC (a charge count), not the aged cell's usable fraction.
    Lithium lost to SEI and to plating: PyBaMM's ``Loss of lithium to negative SEI
    [mol]`` and ``Loss of lithium to negative lithium plating [mol]`` (plated lithium,
    reversible and dead), as charge in Ah (x F / 3600 C/Ah). Dead lithium: the dead
    share of the plated concentration.
    Loss of lithium inventory LLI: the drop of ``Total lithium capacity in particles
    [A.h]`` (conservation: LLI = SEI + plating, tested).
    Capacity: the electrode state-of-health equations (those of PyBaMM's
    ``ElectrodeSOHSolver``): the charge between the OCV limits 2.5 V and 4.2 V for the
    present cyclable lithium and the electrode capacities, which do not change (no loss
    of active material in this model), solved by Newton on exact nodes 0.1 mAh apart and
    interpolated per tick. It is what a slow capacity test measures (tested against a
    C/20 test and against ElectrodeSOHSolver).

Current sign: I > 0 discharge, I < 0 charge (PyBaMM's ``Current function [A]`` has the
same sign). SI units at the interface (A, V, K, s); charges in Ah where named so.
"""
from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..blocks import Block

__all__ = [
    "DEFAULT_SPEC",
    "FARADAY_AH_PER_MOL",
    "MODEL_OPTIONS",
    "N_TICK",
    "OUTPUTS",
    "CellSpec",
    "PybammAgingCell",
    "PybammCellBlock",
    "PybammCellError",
]

#: the PyBaMM model options of the default truth (module docstring)
MODEL_OPTIONS = {
    "SEI": "solvent-diffusion limited",
    "SEI porosity change": "true",
    "lithium plating": "partially reversible",
    "lithium plating porosity change": "true",
    "thermal": "lumped",
}
#: Faraday constant over 3600 s/h: Ah per mol of lithium
FARADAY_AH_PER_MOL = 96485.33212 / 3600.0

_I = "Current function [A]"
_T_AMB = "Ambient temperature [K]"
_C_N0 = "Initial concentration in negative electrode [mol.m-3]"
_C_P0 = "Initial concentration in positive electrode [mol.m-3]"
_T0 = "Initial temperature [K]"
#: order of the model's input vector p
_INPUTS = (_I, _T_AMB, _C_N0, _C_P0, _T0)

#: PyBaMM variables evaluated after every step, in this order (the block's outputs and
#: the guards need them; ~45 us per step together)
_TICK_VARIABLES = (
    ("V_t", "Voltage [V]"),
    ("T", "Volume-averaged cell temperature [K]"),
    ("y_av", "Average positive particle stoichiometry"),
    ("Q_Li_Ah", "Total lithium capacity in particles [A.h]"),
    ("n_SEI_mol", "Loss of lithium to negative SEI [mol]"),
    ("n_plating_mol", "Loss of lithium to negative lithium plating [mol]"),
    ("x_surf", "X-averaged negative particle surface stoichiometry"),
    ("y_surf", "X-averaged positive particle surface stoichiometry"),
)
#: further variables, evaluated on demand (``full=True``; the total heat alone costs as
#: much as the voltage)
_EXTRA_VARIABLES = (
    ("Q_discharged_Ah", "Discharge capacity [A.h]"),
    ("c_plated", "Volume-averaged negative lithium plating concentration [mol.m-3]"),
    ("c_dead", "Volume-averaged negative dead lithium concentration [mol.m-3]"),
    ("heat_W", "Total heating [W]"),
    ("L_SEI_m", "X-averaged negative SEI thickness [m]"),
    ("n_Li_mol", "Total lithium [mol]"),
)
#: names of the output rows: the tick outputs first, then (full) the extra ones
OUTPUTS = tuple(k for k, _ in _TICK_VARIABLES + _EXTRA_VARIABLES)
N_TICK = len(_TICK_VARIABLES)
_IX = {k: i for i, k in enumerate(OUTPUTS)}
# PybammCellBlock._out reads the first six rows by position
assert OUTPUTS[:6] == ("V_t", "T", "y_av", "Q_Li_Ah", "n_SEI_mol", "n_plating_mol")


class PybammCellError(RuntimeError):
    """The PyBaMM cell cannot go on (solver failure, or a state where its model is not
    defined); the message names the time, the current and what failed."""


@dataclass(frozen=True)
class CellSpec:
    """Which PyBaMM cell is simulated (hashable: one compiled model per spec and process).

    ``updates``: parameter changes (name, value) on top of the parameter set (none by
    default: the set as published). ``rtol``/``atol``: CVODES tolerances on PyBaMM's
    scaled states.
    """

    model: str = "SPM"
    parameter_set: str = "OKane2022"
    sei: str = MODEL_OPTIONS["SEI"]
    plating: str = MODEL_OPTIONS["lithium plating"]
    updates: tuple[tuple[str, float], ...] = ()
    rtol: float = 1e-6
    atol: float = 1e-8

    @property
    def options(self) -> dict:
        o = dict(MODEL_OPTIONS)
        o["SEI"] = self.sei
        o["lithium plating"] = self.plating
        return o


DEFAULT_SPEC = CellSpec()


def _pybamm():
    os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
    try:
        import pybamm
    except ImportError as e:  # the 'pybamm' extra
        raise ImportError("the PyBaMM aging truth needs PyBaMM: pip install 'battery-cosim[pybamm]'") from e
    return pybamm


class _Compiled:
    """The built PyBaMM model of a spec as CasADi functions (one per process and spec)."""

    def __init__(self, spec: CellSpec):
        pybamm = _pybamm()
        import casadi

        self.spec = spec
        self.casadi = casadi
        model_cls = getattr(pybamm.lithium_ion, spec.model)
        self.model = model_cls(options=spec.options)
        published = pybamm.ParameterValues(spec.parameter_set)
        if spec.updates:
            published.update(dict(spec.updates))
        self.published = published
        param = pybamm.LithiumIonParameters()
        # the fresh cell's window: stoichiometries at the OCV limits (what initial_soc uses)
        self.x0, self.x100, self.y100, self.y0 = (
            float(v) for v in pybamm.lithium_ion.get_min_max_stoichiometries(published))
        self.Q_n_Ah = float(published.evaluate(param.n.Q_init))
        self.Q_p_Ah = float(published.evaluate(param.p.Q_init))
        self.Q_Li0_Ah = float(published.evaluate(param.Q_Li_particles_init))
        self.Q_window_Ah = self.Q_n_Ah * (self.x100 - self.x0)
        self.c_n_max = float(published["Maximum concentration in negative electrode [mol.m-3]"])
        self.c_p_max = float(published["Maximum concentration in positive electrode [mol.m-3]"])
        self.V_min = float(published["Lower voltage cut-off [V]"])
        self.V_max = float(published["Upper voltage cut-off [V]"])
        self.T_ref = float(published["Ambient temperature [K]"])
        self._capacity_setup(pybamm, published)
        # the model with inputs: current, ambient, initial state
        p = published.copy()
        p.update({k: "[input]" for k in _INPUTS})
        self.parameter_values = p
        self.sim = pybamm.Simulation(self.model, parameter_values=p)
        self.sim.build(inputs=self.default_inputs(0.5, self.T_ref))
        bm = self.sim.built_model
        if len(bm.algebraic):
            raise PybammCellError(f"{spec.model} with {spec.options} has algebraic equations; "
                                  f"this integrator handles ODE models only")
        self.n_states = bm.concatenated_initial_conditions.shape[0]
        t = casadi.MX.sym("t")
        y = casadi.MX.sym("y", self.n_states)
        ps = {k: casadi.MX.sym(k) for k in _INPUTS}
        pv = casadi.vertcat(*[ps[k] for k in _INPUTS])
        rhs = bm.concatenated_rhs.to_casadi(t, y, inputs=ps)
        if casadi.depends_on(rhs, t):
            raise PybammCellError("the model's right-hand side depends on time; inputs must be "
                                  "the only time-varying terms")
        self._y, self._p, self._rhs = y, pv, rhs
        exprs = [bm.get_processed_variable(name).to_casadi(t, y, inputs=ps)
                 for _, name in _TICK_VARIABLES + _EXTRA_VARIABLES]
        self.outputs = casadi.Function("outputs", [y, pv], [casadi.vertcat(*exprs[:N_TICK])])
        self.outputs_full = casadi.Function("outputs_full", [y, pv], [casadi.vertcat(*exprs)])
        y0 = bm.concatenated_initial_conditions.to_casadi(t, y, inputs=ps)
        self.initial = casadi.Function("initial", [pv], [y0])
        self._steppers: dict[tuple[float, int], object] = {}

    def _capacity_setup(self, pybamm, p) -> None:
        """The capacity's equations: OCV(x) - V_lim = U_p((Q_Li - x Q_n)/Q_p) - U_n(x) - V_lim
        and its derivative in x, as one CasADi function of (x, Q_Li, V_lim)."""
        ca = self.casadi
        sto = pybamm.InputParameter("sto")
        un = p.process_symbol(pybamm.FunctionParameter("Negative electrode OCP [V]",
                                                       {"Negative particle stoichiometry": sto}))
        up = p.process_symbol(pybamm.FunctionParameter("Positive electrode OCP [V]",
                                                       {"Positive particle stoichiometry": sto}))
        x, q, v = ca.MX.sym("x"), ca.MX.sym("Q_Li"), ca.MX.sym("V")
        f = up.to_casadi(inputs={"sto": (q - x * self.Q_n_Ah) / self.Q_p_Ah}) - un.to_casadi(inputs={"sto": x}) - v
        self._ocv_residual = ca.Function("ocv_residual", [x, q, v], [f, ca.jacobian(f, x)])
        self._cap_nodes: dict[int, float] = {}

    def _x_at(self, Q_Li_Ah: float, V: float, x: float) -> float:
        """Negative-electrode stoichiometry where the cell's OCV is ``V`` (Newton)."""
        for _ in range(40):
            f, d = self._ocv_residual(x, Q_Li_Ah, V)
            dx = -float(f) / float(d)
            x += dx
            if not 0.0 < x < 1.0 or not math.isfinite(x):
                break
            if abs(dx) < 1e-13:
                return x
        raise PybammCellError(f"no OCV = {V} V stoichiometry for cyclable lithium {Q_Li_Ah:.5f} Ah "
                              f"(the cell has lost too much lithium for its window)")

    def capacity_exact(self, Q_Li_Ah: float) -> float:
        """Capacity [Ah] between the OCV limits for cyclable lithium ``Q_Li_Ah``: the
        electrode state-of-health equations (Mohtat et al. 2019, PyBaMM's
        ElectrodeSOHSolver), Q = Q_n (x_100 - x_0), solved by Newton (~0.15 ms)."""
        x100 = self._x_at(Q_Li_Ah, self.V_max, self.x100)
        x0 = self._x_at(Q_Li_Ah, self.V_min, self.x0)
        return self.Q_n_Ah * (x100 - x0)

    #: spacing of the capacity's interpolation nodes [Ah] (error < 1e-7 Ah)
    CAPACITY_NODE_AH = 1e-4

    def capacity(self, Q_Li_Ah: float) -> float:
        """Capacity [Ah] (OCV 2.5 .. 4.2 V window) for cyclable lithium ``Q_Li_Ah``: linear
        interpolation between exact solutions on nodes 0.1 mAh apart, solved on demand."""
        u = (Q_Li_Ah - self.Q_Li0_Ah) / self.CAPACITY_NODE_AH
        k = math.floor(u)
        nodes = self._cap_nodes
        a = nodes.get(k)
        if a is None:
            a = nodes[k] = self.capacity_exact(self.Q_Li0_Ah + k * self.CAPACITY_NODE_AH)
        b = nodes.get(k + 1)
        if b is None:
            b = nodes[k + 1] = self.capacity_exact(self.Q_Li0_Ah + (k + 1) * self.CAPACITY_NODE_AH)
        return a + (u - k) * (b - a)

    def default_inputs(self, soc: float, T0_K: float, I_A: float = 0.0,
                       T_amb_K: float | None = None) -> dict:
        if not 0.0 <= soc <= 1.0:
            raise ValueError(f"initial SOC must be in [0, 1], got {soc}")
        x = self.x0 + soc * (self.x100 - self.x0)
        y = self.y0 + soc * (self.y100 - self.y0)
        return {_I: float(I_A), _T_AMB: float(T0_K if T_amb_K is None else T_amb_K),
                _C_N0: x * self.c_n_max, _C_P0: y * self.c_p_max, _T0: float(T0_K)}

    def stepper(self, dt: float, n: int, full: bool = False):
        """CasADi function (y0, p) -> (states n_states x n, outputs x n) over n steps of
        ``dt`` seconds at constant inputs (one CVODES run, outputs at each step; the tick
        outputs, or all of :data:`OUTPUTS` with ``full``)."""
        key = (float(dt), int(n), bool(full))
        f = self._steppers.get(key)
        if f is None:
            ca = self.casadi
            grid = [dt * (k + 1) for k in range(n)]
            F = ca.integrator("F", "cvodes", {"x": self._y, "p": self._p, "ode": self._rhs}, 0.0, grid,
                              {"abstol": self.spec.atol, "reltol": self.spec.rtol,
                               "max_num_steps": 100000})
            X = F(x0=self._y, p=self._p)["xf"]
            out = self.outputs_full if full else self.outputs
            Y = out.map(n)(X, ca.repmat(self._p, 1, n))
            f = ca.Function(f"step_{n}", [self._y, self._p], [X, Y])
            self._steppers[key] = f
        return f


@functools.lru_cache(maxsize=4)
def compiled(spec: CellSpec = DEFAULT_SPEC) -> _Compiled:
    """The compiled model of ``spec``, built once per process (about 3-6 s)."""
    return _Compiled(spec)


class PybammAgingCell:
    """One PyBaMM cell (its state vector), stepped in-process; independent of the master.

    ``step(I_A, T_amb_K, dt_s)`` advances one step; ``hold(I_A, T_amb_K, n, dt_s)``
    advances n steps at constant inputs in one CVODES run and returns the outputs at each
    step. :meth:`values` returns the observables of the current state (module docstring).
    """

    def __init__(self, soc0: float = 0.5, T0_K: float | None = None, *,
                 spec: CellSpec = DEFAULT_SPEC):
        self.c = compiled(spec)
        self.spec = spec
        T0 = self.c.T_ref if T0_K is None else float(T0_K)
        self.soc0 = float(soc0)
        self.T0_K = T0
        inp = self.c.default_inputs(self.soc0, T0)
        self._p = [inp[k] for k in _INPUTS]
        self.x = np.asarray(self.c.initial(self._p)).ravel()
        self.t_s = 0.0
        self.y = self._full()
        self.Q_Li0_Ah = float(self.y[_IX["Q_Li_Ah"]])
        self.n_Li0_mol = float(self.y[_IX["n_Li_mol"]])
        self.capacity0_Ah = self.c.capacity(self.Q_Li0_Ah)
        self.n_steps = 0

    # --- stepping -----------------------------------------------------------------------
    def _inputs(self, I_A: float, T_amb_K: float):
        p = self._p
        p[0] = float(I_A)
        p[1] = float(T_amb_K)
        return p

    def hold(self, I_A: float, T_amb_K: float, n: int = 1, dt_s: float = 1.0, *,
             full: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``n`` steps of ``dt_s`` at current ``I_A`` (> 0 discharge) and ambient
        ``T_amb_K``. Returns (states (n_states, n), outputs (n, k)): the outputs named by
        :data:`OUTPUTS`, the first :data:`N_TICK` of them or all with ``full``. The cell
        ends at the last step."""
        if n < 1 or not dt_s > 0.0:
            raise ValueError(f"need n >= 1 and dt_s > 0, got n={n}, dt_s={dt_s}")
        if not (math.isfinite(I_A) and math.isfinite(T_amb_K)):
            raise PybammCellError(f"t = {self.t_s:.0f} s: non-finite input I = {I_A} A, T_amb = {T_amb_K} K")
        p = self._inputs(I_A, T_amb_K)
        try:
            X, Y = self.c.stepper(dt_s, n, full)(self.x, p)
        except RuntimeError as e:
            raise PybammCellError(f"t = {self.t_s:.0f} s: CVODES failed at I = {I_A:+.4g} A, "
                                  f"T_amb = {T_amb_K:.2f} K (SOC {self.soc:.4f}, V_t "
                                  f"{self.V_t:.4f} V): {str(e).splitlines()[-1]}") from None
        X, Y = np.asarray(X), np.asarray(Y).T
        self._check(Y, I_A, dt_s)
        self.x = X[:, -1]
        self.y = Y[-1]
        self.t_s += n * dt_s
        self.n_steps += n
        return X, Y

    def step(self, I_A: float, T_amb_K: float, dt_s: float = 1.0) -> np.ndarray:
        """One step; returns the tick outputs at its end (in the order of OUTPUTS)."""
        return self.hold(I_A, T_amb_K, 1, dt_s)[1][0]

    def set_state(self, x: np.ndarray, y: np.ndarray, t_s: float) -> None:
        """Put the cell into a state computed by :meth:`hold` (speculative stepping)."""
        self.x, self.y, self.t_s = x, y, t_s

    def refresh(self, I_A: float, T_amb_K: float) -> np.ndarray:
        """Re-evaluate the outputs of the present state with the current ``I_A`` applied
        now (the state does not change): the voltage at the instant the current steps."""
        self.y = np.asarray(self.c.outputs(self.x, self._inputs(I_A, T_amb_K))).ravel()
        return self.y

    def _full(self) -> np.ndarray:
        return np.asarray(self.c.outputs_full(self.x, self._p)).ravel()

    def _check(self, Y: np.ndarray, I_A: float, dt_s: float) -> None:
        xs, ys = Y[:, _IX["x_surf"]], Y[:, _IX["y_surf"]]
        bad = ~np.all(np.isfinite(Y), axis=1) | (xs <= 0.0) | (xs >= 1.0) | (ys <= 0.0) | (ys >= 1.0)
        if bad.any():
            k = int(np.argmax(bad))
            raise PybammCellError(
                f"t = {self.t_s + (k + 1) * dt_s:.0f} s: the PyBaMM cell left the range of its model "
                f"at I = {I_A:+.4g} A: surface stoichiometry negative {xs[k]:.4g}, positive {ys[k]:.4g}, "
                f"V_t {Y[k, _IX['V_t']]:.4g} V (keep the cell in its voltage window)")

    # --- observables --------------------------------------------------------------------
    def soc_of(self, y: np.ndarray) -> float:
        """SOC of an output row: positive-electrode lithiation on the fresh window."""
        c = self.c
        return (c.y0 - float(y[_IX["y_av"]])) / (c.y0 - c.y100)

    @property
    def soc(self) -> float:
        return self.soc_of(self.y)

    @property
    def V_t(self) -> float:
        return float(self.y[_IX["V_t"]])

    @property
    def T_K(self) -> float:
        return float(self.y[_IX["T"]])

    def capacity_Ah(self, y: np.ndarray | None = None) -> float:
        """Capacity [Ah] of the cell at the state of output row ``y`` (default: now)."""
        y = self.y if y is None else y
        return self.c.capacity(float(y[_IX["Q_Li_Ah"]]))

    def values(self) -> dict[str, float]:
        """All observables of the current state (SI; charges in Ah; module docstring)."""
        y = self._full()
        sei = float(y[_IX["n_SEI_mol"]]) * FARADAY_AH_PER_MOL
        plating = float(y[_IX["n_plating_mol"]]) * FARADAY_AH_PER_MOL
        cp, cd = float(y[_IX["c_plated"]]), float(y[_IX["c_dead"]])
        return {"t_s": self.t_s, "V_t": float(y[_IX["V_t"]]), "T": float(y[_IX["T"]]),
                "SOC": self.soc_of(y), "capacity_Ah": self.capacity_Ah(y), "Q_SEI_Ah": sei,
                "Q_plating_Ah": plating, "Q_dead_Ah": plating * cd / (cp + cd) if cp + cd > 0.0 else 0.0,
                "LLI_Ah": self.Q_Li0_Ah - float(y[_IX["Q_Li_Ah"]]), "heat_W": float(y[_IX["heat_W"]]),
                "L_SEI_m": float(y[_IX["L_SEI_m"]]), "n_Li_mol": float(y[_IX["n_Li_mol"]]),
                "Q_discharged_Ah": float(y[_IX["Q_discharged_Ah"]])}

    # --- for tests and derivations ------------------------------------------------------
    def reference_simulation(self, rtol: float = 1e-8, atol: float = 1e-10):
        """A ``pybamm.Simulation`` of the same model, parameters and initial state, with
        PyBaMM's own solver (IDAKLU, tolerances ``rtol``/``atol``): the independent
        reference of the tests. Step it with
        ``sim.step(dt, save=False, inputs=cell.reference_inputs(I, T_amb))``."""
        pybamm = _pybamm()
        p = self.c.parameter_values.copy()
        p.update({"Lower voltage cut-off [V]": 0.0, "Upper voltage cut-off [V]": 10.0})
        sim = pybamm.Simulation(self.c.model.new_copy(), parameter_values=p,
                                solver=pybamm.IDAKLUSolver(rtol=rtol, atol=atol))
        sim.build(inputs=self.reference_inputs(0.0, self.T0_K))
        return sim

    def reference_inputs(self, I_A: float, T_amb_K: float) -> dict:
        return dict(zip(_INPUTS, [float(I_A), float(T_amb_K)] + list(self._p[2:])))


class PybammCellBlock(Block):
    """Master block: the PyBaMM aging cell as the plant.

    Inputs: ``I`` [A] (> 0 discharge), ``T_inf`` [K] (ambient/coolant). Outputs: ``V_t``
    [V], ``T`` [K], ``SOC`` [1], ``capacity_Ah`` [Ah], ``Q_SEI_Ah``, ``Q_plating_Ah``,
    ``LLI_Ah`` [Ah] (lithium lost to SEI, to plating, in total; see
    :mod:`cosim.aging.pybamm_truth`). No direct feedthrough: ``step(t, dt, u)`` returns the
    state at t + dt for the inputs held over [t, t + dt).

    ``cell`` is kept across runs (the aging state lives in it): a new :class:`System`
    per cycle may wrap the same cell in a new block.

    Speculative constant-input stepping (``lookahead``, default 64): while the inputs stay
    exactly the same from tick to tick (a CC phase, a drive-cycle segment), the block
    integrates ahead on one output grid of k steps (k = the number of ticks the inputs
    have been constant so far, at most ``lookahead``) and serves the next ticks from it;
    a change of the inputs discards the rest and integrates from the served state. The
    served states are those of the same model and tolerances integrated without restarts;
    the master sees the same causal block. ``lookahead=1`` steps every tick on its own.
    """

    inputs = ("I", "T_inf")
    outputs = ("V_t", "T", "SOC", "capacity_Ah", "Q_SEI_Ah", "Q_plating_Ah", "LLI_Ah")
    units: ClassVar[dict[str, str]] = {"I": "A", "T_inf": "K", "V_t": "V", "T": "K", "SOC": "1",
                                       "capacity_Ah": "Ah", "Q_SEI_Ah": "Ah", "Q_plating_Ah": "Ah", "LLI_Ah": "Ah"}
    feedthrough = False

    def __init__(self, name: str = "plant", cell: PybammAgingCell | None = None, *,
                 period: float | None = None, lookahead: int = 64):
        super().__init__(name, period)
        if lookahead < 1:
            raise ValueError(f"lookahead must be >= 1, got {lookahead}")
        self.cell = cell if cell is not None else PybammAgingCell()
        self.lookahead = int(lookahead)
        self._reset_spec()
        self.n_solver_calls = 0

    def _reset_spec(self):
        self._u_last: tuple[float, float] | None = None
        self._run = 0
        self._ahead: list = []  # [(x, y), ...] for the next ticks at inputs _u_last
        self._k = 0

    def _out(self, y) -> tuple[float, ...]:
        c = self.cell
        q_li = float(y[3])  # Q_Li_Ah (OUTPUTS order)
        return (float(y[0]), float(y[1]), c.soc_of(y), c.c.capacity(q_li),
                float(y[4]) * FARADAY_AH_PER_MOL, float(y[5]) * FARADAY_AH_PER_MOL, c.Q_Li0_Ah - q_li)

    def start(self, t0, u):
        self._reset_spec()
        # the terminal voltage depends on the current at the same instant (the overpotentials
        # of the SPM): the outputs at t0 are those of the cell's state with the current
        # applied now (0 where the master does not know it yet), not with the current of a
        # previous run, which a charger's estimator would read as a jump it did not cause
        I0 = float(u[0]) if u is not None and len(u) and math.isfinite(u[0]) else 0.0
        T_inf = float(u[1]) if u is not None and len(u) > 1 and math.isfinite(u[1]) else self.cell.T_K
        self.cell.refresh(I0, T_inf)
        return self._out(self.cell.y)

    def step(self, t: float, dt: float, u: Sequence[float]):
        uu = (float(u[0]), float(u[1]))
        c = self.cell
        if uu == self._u_last:
            self._run += 1
            if self._k < len(self._ahead):
                x, y = self._ahead[self._k]
                self._k += 1
                c.set_state(x, y, c.t_s + dt)
                c.n_steps += 1
                return self._out(y)
        else:
            self._run = 1
            self._u_last = uu
        n = min(self._run, self.lookahead)
        try:
            X, Y = c.hold(uu[0], uu[1], n, dt)
        except PybammCellError:
            if n == 1:
                raise
            # the speculation ran past a state the model refuses; only the next step counts
            n, self._run = 1, 1
            X, Y = c.hold(uu[0], uu[1], 1, dt)
        self.n_solver_calls += 1
        if n > 1:
            self._ahead = [(X[:, k], Y[k]) for k in range(1, n)]  # numpy views
            self._k = 0
            # hold() moved the cell to the end of the grid: serve the first step now
            c.set_state(X[:, 0], Y[0], c.t_s - (n - 1) * dt)
            c.n_steps -= n - 1
        else:
            self._ahead = []
            self._k = 0
        return self._out(Y[0])
