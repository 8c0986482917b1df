"""pythonfmu3 (FMI 3.0 Co-Simulation) slave of the controller stack; built by
:func:`cosim.exchange.controller_fmu.export_controller` with ``fmi_version=3``. Same
variables and logic as ``ChargeController.py`` (FMI 2.0)."""
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3Variability, Float64, Int32, String

from cosim.exchange.controller_core import FMI_DEPENDENCIES, FMI_UNITS, OUTPUTS, PARAMETERS, ControllerCore


class ChargeController(Fmi3Slave):
    """Safe, health-adaptive charging controller (Sattarzadeh et al., Fig. 3)."""

    author = "battery-cosim"
    description = ("Charge controller: state estimator, sliding-mode fault observer, decision "
                   "maker, LQ (or CCCV) Mode 1, fault-tolerant Mode 2. Current I > 0 discharge.")

    FMI_UNITS = FMI_UNITS
    FMI_DEPENDENCIES = FMI_DEPENDENCIES

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.core = core = ControllerCore()
        self.time = 0.0
        C, V = Fmi3Causality, Fmi3Variability
        self.register_variable(Float64("time", causality=C.independent, variability=V.continuous))
        self.register_variable(Int32("mode1", causality=C.parameter, variability=V.fixed,
                                     description="Mode 1 law: 1 = LQ (Sec. 3.3), 2 = CCCV baseline",
                                     getter=lambda: core.mode1,
                                     setter=lambda v: setattr(core, "mode1", int(v))))
        for name, desc in PARAMETERS:
            self.register_variable(Float64(name, causality=C.parameter, variability=V.fixed,
                                           description=desc, getter=lambda n=name: getattr(core, n),
                                           setter=lambda v, n=name: setattr(core, n, float(v))))
        self.register_variable(String("cell_file", causality=C.parameter, variability=V.fixed,
                                      description="TOML file of the controller's cell model "
                                                  "(cosim.cell format); empty = nominal cell",
                                      getter=lambda: core.cell_file,
                                      setter=lambda v: setattr(core, "cell_file", str(v))))
        for name, desc in [("I", "Measured cell current [A], > 0 discharge"),
                           ("V_t", "Measured terminal voltage [V]"),
                           ("T", "Measured cell temperature [K]")]:
            self.register_variable(Float64(name, causality=C.input, description=desc,
                                           getter=lambda n=name: getattr(core, n),
                                           setter=lambda v, n=name: setattr(core, n, float(v))))
        for name, desc in OUTPUTS:
            self.register_variable(Float64(name, causality=C.output, description=desc,
                                           getter=lambda n=name: core.output(n)))

    def enter_initialization_mode(self):
        self.core.t = float(self.time)

    def exit_initialization_mode(self):
        try:
            self.core.initialize(self.core.t)
        except Exception as e:  # noqa: BLE001 - reported through the FMU log
            self.log(f"controller initialization failed: {type(e).__name__}: {e}", Fmi3Status.error)
            raise

    def do_step(self, current_time, step_size):
        msg = self.core.do_step(current_time, step_size)
        self.time = current_time + step_size
        if msg is not None:
            self.log(msg, Fmi3Status.error)
            return False
        return True
