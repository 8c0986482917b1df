"""pythonfmu (FMI 2.0 Co-Simulation) slave of the controller stack; built by
:func:`cosim.exchange.controller_fmu.export_controller`. The logic is in
:class:`cosim.exchange.controller_core.ControllerCore` (see there for the timing)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from cosim.exchange.controller_core import ControllerCore

PARAMETERS = [
    ("soc_r", "Charge target SOC_r [1]"),
    ("dod", "Depth of discharge of the usage history (LQ gain schedule) [1]"),
    ("c_rate", "CCCV constant-current rate in C [1] (mode1 = 2)"),
    ("f_th", "Fault detection threshold on f_hat [W]"),
    ("period", "Sample period of the controller = communication step [s]"),
    ("soc0", "Initial SOC estimate [1]; < 0: from the OCV at the first measurement"),
    ("sigma_V_model", "Model error of V_t assumed by the state estimator [V]"),
    ("sigma_theta0_rel", "Initial relative uncertainty of the capacity estimate [1]"),
]
OUTPUTS = [
    ("I_cmd", "Current command [A], > 0 discharge, < 0 charge, held over the next step"),
    ("T_inf_cmd", "Coolant temperature command [K]"),
    ("mode", "1 = fast charging (Mode 1), 2 = fault-tolerant (Mode 2)"),
    ("f_hat", "Estimated fault heat [W]"),
    ("SOC_hat", "Estimated state of charge [1]"),
]


class ChargeController(Fmi2Slave):
    """Safe, health-adaptive charging controller (Sattarzadeh et al., Fig. 3)."""

    author = "battery-cosim"
    description = ("Charge controller: state estimator, sliding-mode fault observer, decision "
                   "maker, LQ (or CCCV) Mode 1, fault-tolerant Mode 2. Current I > 0 discharge.")

    FMI_UNITS = {"I": "A", "V_t": "V", "T": "K", "I_cmd": "A", "T_inf_cmd": "K", "mode": "1",
                 "f_hat": "W", "SOC_hat": "1", "soc_r": "1", "dod": "1", "c_rate": "1",
                 "f_th": "W", "period": "s", "soc0": "1", "sigma_V_model": "V",
                 "sigma_theta0_rel": "1"}
    FMI_DEPENDENCIES = {"I_cmd": ["V_t", "T"], "T_inf_cmd": ["V_t", "T"], "SOC_hat": ["V_t"]}
    FMI_RANGES = {"soc_r": (0.0, 1.0), "dod": (0.0, 1.0), "period": (1e-3, None)}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.core = core = ControllerCore()
        C, V = Fmi2Causality, Fmi2Variability
        self.register_variable(Integer("mode1", causality=C.parameter, variability=V.fixed,
                                       description="Mode 1 law: 1 = LQ (Sec. 3.3), 2 = CCCV baseline",
                                       getter=lambda: core.mode1,
                                       setter=lambda v: setattr(core, "mode1", int(v))))
        for name, desc in PARAMETERS:
            self.register_variable(Real(name, causality=C.parameter, variability=V.fixed,
                                        description=desc, getter=lambda n=name: getattr(core, n),
                                        setter=lambda v, n=name: setattr(core, n, float(v))))
        self.register_variable(String("cell_file", causality=C.parameter, variability=V.fixed,
                                      description="TOML file of the controller's cell model "
                                                  "(cosim.cell format); empty = nominal cell",
                                      getter=lambda: core.cell_file,
                                      setter=lambda v: setattr(core, "cell_file", str(v))))
        for name, desc in [("I", "Measured cell current [A], > 0 discharge (the current V_t "
                                 "was measured with; e.g. the previous I_cmd)"),
                           ("V_t", "Measured terminal voltage [V]"),
                           ("T", "Measured cell temperature [K]")]:
            self.register_variable(Real(name, causality=C.input, description=desc,
                                        getter=lambda n=name: getattr(core, n),
                                        setter=lambda v, n=name: setattr(core, n, float(v))))
        for name, desc in OUTPUTS:
            self.register_variable(Real(name, causality=C.output, description=desc,
                                        getter=lambda n=name: core.output(n)))

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.core.t = float(start_time)

    def exit_initialization_mode(self):
        try:
            self.core.initialize(self.core.t)
        except Exception as e:  # noqa: BLE001 - reported through the FMU log
            self.log(f"controller initialization failed: {type(e).__name__}: {e}", Fmi2Status.error)
            raise

    def do_step(self, current_time, step_size):
        msg = self.core.do_step(current_time, step_size)
        if msg is not None:
            self.log(msg, Fmi2Status.error)
            return False
        return True
