"""pythonfmu (FMI 2.0 Co-Simulation) slave of the controller stack; built by
:func:`cosim.exchange.controller_fmu.export_controller`. The logic is in
:class:`cosim.exchange.controller_core.ControllerCore` (see there for the timing)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from cosim.exchange.controller_core import FMI_DEPENDENCIES, FMI_UNITS, OUTPUTS, PARAMETERS, ControllerCore


class ChargeController(Fmi2Slave):
    """Safe, health-adaptive charging controller (Sattarzadeh et al., Fig. 3)."""

    author = "battery-cosim"
    description = ("Charge controller: state estimator, sliding-mode fault observer, decision "
                   "maker, LQ (or CCCV) Mode 1, fault-tolerant Mode 2. Current I > 0 discharge.")

    FMI_UNITS = FMI_UNITS
    FMI_DEPENDENCIES = FMI_DEPENDENCIES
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
