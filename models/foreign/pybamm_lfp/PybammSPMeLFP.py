"""A higher-fidelity "foreign" plant: PyBaMM's SPMe with a lumped thermal model, LFP
(Prada et al. 2013 parameter set) scaled to the 1.1 Ah cell, exported with pythonfmu.

Deliberately NOT this project's conventions (see ``PybammSPMeLFP.toml``): other names,
current positive on CHARGE, temperatures in degC, plus a fault-heat input.

Model
    ``pybamm.lithium_ion.SPMe(options={"thermal": "lumped", "use lumped thermal
    capacity": "true"})`` with ``ParameterValues("Prada2013")`` (A123 2.3 Ah LFP|graphite
    cell). Scaled to the 1.1 Ah cell by the electrode width (capacity proportional to the
    electrode area): width * NominalCapacity / 2.3 Ah. Thermal data of the 18650 1.1 Ah cell
    (not in Prada2013): heat capacity m c_p = 0.039 kg * 1011 J/(kg K), cooling
    h A = 21.04 W/(m2 K) * 4.18e-3 m2, can volume pi (9 mm)^2 65 mm; current-collector
    thicknesses and conductivities (needed by PyBaMM's thermal model, absent from
    Prada2013): 10 um copper, 15 um aluminium.
Fault heat
    ``FaultHeat`` [W] enters the lumped energy balance directly: the PyBaMM model's
    temperature equation gets ``+ FaultHeat / (V_cell * rho_cp)`` (an input parameter).
State of charge
    ``StateOfCharge`` = InitialSoC - discharged charge / capacity, with the capacity of the
    stoichiometry window PyBaMM uses for ``initial_soc`` (OCV 2.0 V .. 3.6 V): 1.10 Ah.
Voltage cut-offs
    The solver's own cut-offs are set to 1.5 V / 4.2 V, outside the cell's 2.0-3.6 V
    window: keeping the cell inside it is the charger's job, not the plant's.

Runtime
    PyBaMM is imported and the model built at exitInitializationMode (about 1 s besides
    the import), so building this FMU needs pythonfmu only. Each doStep is one
    ``Simulation.step(dt, save=False)`` (a few ms). Outputs are the values at the end of
    the last step (no direct feedthrough).
"""
import math
import os

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

#: PyBaMM variables read after each step, in this order: V, T, Q, H
_VARS = {
    "V": "Voltage [V]",
    "T": "Volume-averaged cell temperature [K]",
    "Q": "Discharge capacity [A.h]",
    "H": "Total heating [W]",
}


class PybammSPMeLFP(Fmi2Slave):
    """PyBaMM SPMe + lumped thermal LFP cell (current > 0 on charge, degC)."""

    author = "battery-cosim (foreign-plant fixture)"
    description = ("PyBaMM SPMe with lumped thermal model, Prada2013 LFP scaled to 1.1 Ah; "
                   "current positive on charge, temperatures in degC, fault-heat input")

    FMI_UNITS = {
        "Current": "A", "AmbientTemperature": "degC", "FaultHeat": "W", "Voltage": "V",
        "CellTemperature": "degC", "StateOfCharge": "1", "HeatGeneration": "W",
        "InitialSoC": "1", "InitialTemperature": "degC", "NominalCapacity": "Ah",
        "HeatCapacity": "J/K", "HeatTransferCoefficient": "W/(m2.K)", "CoolingArea": "m2",
        "CellVolume": "m3", "CapacityWindow": "Ah",
    }
    FMI_RANGES = {"InitialSoC": (0.0, 1.0), "NominalCapacity": (0.01, None),
                  "AmbientTemperature": (-60.0, 100.0), "FaultHeat": (0.0, None)}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.InitialSoC = 0.5
        self.InitialTemperature = 25.0
        self.NominalCapacity = 1.1
        self.HeatCapacity = 0.039 * 1011.0
        self.HeatTransferCoefficient = 21.04
        self.CoolingArea = 4.18e-3
        self.CellVolume = math.pi * 0.009 ** 2 * 0.065
        self.Current = 0.0
        self.AmbientTemperature = 25.0
        self.FaultHeat = 0.0
        self.Voltage = 0.0
        self.CellTemperature = 25.0
        self.StateOfCharge = 0.5
        self.HeatGeneration = 0.0
        self.CapacityWindow = 0.0
        self._sim = None
        C = Fmi2Causality
        for name, desc in [
            ("InitialSoC", "Initial state of charge [1]"),
            ("InitialTemperature", "Initial cell temperature [degC]"),
            ("NominalCapacity", "Capacity the Prada2013 electrode area is scaled to [Ah]"),
            ("HeatCapacity", "Heat capacity of the cell m*c_p [J/K]"),
            ("HeatTransferCoefficient", "Convective heat-transfer coefficient [W/(m2.K)]"),
            ("CoolingArea", "Cooled surface of the cell [m2]"),
            ("CellVolume", "Cell volume [m3]"),
        ]:
            self.register_variable(Real(name, causality=C.parameter, variability=Fmi2Variability.fixed,
                                        description=desc))
        self.register_variable(Real("Current", causality=C.input,
                                    description="Cell current [A], POSITIVE WHEN CHARGING"))
        self.register_variable(Real("AmbientTemperature", causality=C.input,
                                    description="Coolant/ambient temperature [degC]"))
        self.register_variable(Real("FaultHeat", causality=C.input,
                                    description="Abnormal heat of a thermal fault [W]"))
        for name, desc in [
            ("Voltage", "Terminal voltage [V]"),
            ("CellTemperature", "Volume-averaged cell temperature [degC]"),
            ("StateOfCharge", "State of charge [1]"),
            ("HeatGeneration", "Electrochemical heat plus fault heat [W]"),
            ("CapacityWindow", "Capacity between 0 and 100 % SOC [Ah]"),
        ]:
            self.register_variable(Real(name, causality=C.output, description=desc))

    def _inputs(self):
        return {"Current function [A]": -self.Current,  # PyBaMM: > 0 discharge
                "Ambient temperature [K]": self.AmbientTemperature + 273.15,
                "Fault heat [W]": self.FaultHeat}

    def exit_initialization_mode(self):
        os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
        import pybamm

        model = pybamm.lithium_ion.SPMe(options={"thermal": "lumped",
                                                 "use lumped thermal capacity": "true"})
        p = pybamm.ParameterValues("Prada2013")
        p["Electrode width [m]"] = p["Electrode width [m]"] * self.NominalCapacity / p["Nominal cell capacity [A.h]"]
        p["Nominal cell capacity [A.h]"] = self.NominalCapacity
        p.update({
            "Negative current collector thickness [m]": 1.0e-5,
            "Positive current collector thickness [m]": 1.5e-5,
            "Negative current collector conductivity [S.m-1]": 5.96e7,
            "Positive current collector conductivity [S.m-1]": 3.55e7,
            "Cell volume [m3]": self.CellVolume,
            "Cell cooling surface area [m2]": self.CoolingArea,
            "Total heat transfer coefficient [W.m-2.K-1]": self.HeatTransferCoefficient,
            "Cell heat capacity [J.K-1.m-3]": self.HeatCapacity / self.CellVolume,
            "Initial temperature [K]": self.InitialTemperature + 273.15,
            "Current function [A]": "[input]",
            "Ambient temperature [K]": "[input]",
        }, check_already_exists=False)
        # capacity of the stoichiometry window used by initial_soc (OCV 2.0 V .. 3.6 V)
        x0, x100, _, _ = pybamm.lithium_ion.get_min_max_stoichiometries(p)
        q_n = float(p.evaluate(pybamm.LithiumIonParameters().n.Q_init))
        self.CapacityWindow = q_n * (x100 - x0)
        p.update({"Lower voltage cut-off [V]": 1.5, "Upper voltage cut-off [V]": 4.2})
        # fault heat in the lumped energy balance
        T = model.variables["Volume-averaged cell temperature [K]"]
        model.rhs[T] = model.rhs[T] + pybamm.InputParameter("Fault heat [W]") / (
            pybamm.Parameter("Cell volume [m3]") * pybamm.Parameter("Cell heat capacity [J.K-1.m-3]"))
        self._sim = pybamm.Simulation(model, parameter_values=p)
        inputs = self._inputs()
        self._sim.build(initial_soc=self.InitialSoC, inputs=inputs)
        # the outputs as one compiled casadi function of (t, y, inputs): reading them
        # through Solution[...] costs ~4 ms per variable and step, this ~0.2 ms for all
        import casadi

        bm = self._sim.built_model
        t_sym = casadi.MX.sym("t")
        y_sym = casadi.MX.sym("y", bm.concatenated_initial_conditions.shape[0])
        self._input_names = list(inputs)
        p_sym = {k: casadi.MX.sym(k) for k in self._input_names}
        exprs = [bm.get_processed_variable(n).to_casadi(t_sym, y_sym, inputs=p_sym)
                 for n in _VARS.values()]
        self._outputs_fn = casadi.Function(
            "outputs", [t_sym, y_sym] + [p_sym[k] for k in self._input_names],
            [casadi.vertcat(*exprs)])
        # outputs at the start: the state after a 1 ms step with the present inputs
        self._step(1e-3, 0.0)

    def _step(self, dt, t):
        inputs = self._inputs()
        try:
            sol = self._sim.step(dt=dt, save=False, inputs=inputs)
        except Exception as e:  # noqa: BLE001 - reported to the master through the log
            self.log(f"PyBaMM step from t = {t} s over {dt} s failed: {type(e).__name__}: {e}",
                     Fmi2Status.error)
            return False
        if sol.termination not in ("final time", None) and "final time" not in str(sol.termination):
            self.log(f"PyBaMM stopped the step at t = {t} s: {sol.termination}", Fmi2Status.error)
            return False
        out = self._outputs_fn(sol.all_ts[-1][-1], sol.all_ys[-1][:, -1],
                               *[inputs[k] for k in self._input_names])
        V, T, Q, H = (float(x) for x in out.full().ravel())
        self.Voltage = V
        self.CellTemperature = T - 273.15
        self.StateOfCharge = self.InitialSoC - Q / self.CapacityWindow
        self.HeatGeneration = H + self.FaultHeat
        return True

    def do_step(self, current_time, step_size):
        if self._sim is None:
            self.log("doStep before initialization", Fmi2Status.error)
            return False
        return self._step(step_size, current_time)
