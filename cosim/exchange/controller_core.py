"""The controller stack behind the controller FMU: sampling and direct feedthrough.

:class:`ControllerCore` wraps :class:`cosim.control.ChargeController` (estimator, fault
observer, decision maker, Mode 1, Mode 2) with the FMI Co-Simulation timing the Python
block has in the master:

* the command is computed from the inputs at a communication point t and applied over
  [t, t + dt) - a *direct feedthrough* of ``V_t`` and ``T`` (declared in the FMU's
  ModelStructure; ``I`` is the current the last ``V_t`` was measured with, not direct);
* the controller samples its inputs once per communication point, at the first output
  read or at ``doStep``, whichever comes first. A master that sets the inputs at t and
  then reads the outputs (this project's master with ``direct_feedthrough=True``, or any
  Gauss-Seidel master ordering the controller after the plant) gets exactly the
  Python block's behaviour; a Jacobi master that reads the outputs after ``doStep``
  (fmpy's ``simulate_ssp``) gets the command of the previous sample - one step of
  measurement delay, as a real sampled controller with computation delay would have;
* a sample with an implausible measurement (``V_t <= 0`` V or ``T <= 0`` K: a master that
  has not delivered a value yet, e.g. connectors initialised to 0) holds the initial
  outputs (no current, nominal coolant) and does not advance the estimator/observer;
  ``n_invalid`` counts such samples. Such a sample is not final: a later output read at
  the same communication point with valid inputs samples again (this lets a master
  initialize the controller before the plant, whose outputs are not known yet). The
  stack is started (``ChargeController.start``: observer temperature, estimator) at the
  first valid sample, not at initialization, where a master may not have set the inputs.

No FMI library here: the FMU's native binary (``models/controller/``) forwards the FMI
calls to :mod:`cosim.exchange.controller_worker`, which drives this class; the variable
table (:data:`VARIABLES`, value references included) is defined once below and used by
the export (model description, generated C header) and by the worker.
"""
from __future__ import annotations

import math

# The controller FMU's variables (FMI 2.0 and 3.0 alike; value references: variable_table)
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
FMI_UNITS = {"I": "A", "V_t": "V", "T": "K", "I_cmd": "A", "T_inf_cmd": "K", "mode": "1",
             "f_hat": "W", "SOC_hat": "1", "soc_r": "1", "dod": "1", "c_rate": "1",
             "f_th": "W", "period": "s", "soc0": "1", "sigma_V_model": "V",
             "sigma_theta0_rel": "1", "worker_timeout": "s"}
FMI_DEPENDENCIES = {"I_cmd": ["V_t", "T"], "T_inf_cmd": ["V_t", "T"], "SOC_hat": ["V_t"]}
INPUTS = [
    ("I", "Measured cell current [A], > 0 discharge (the current V_t was measured with; "
          "e.g. the previous I_cmd)"),
    ("V_t", "Measured terminal voltage [V]"),
    ("T", "Measured cell temperature [K]"),
]
#: handled by the FMU's binary, not by the stack: the longest wait for the worker [s]
WORKER_TIMEOUT = ("worker_timeout", "Longest wait for an answer of the Python worker process "
                                    "[s]; the FMU call then fails with an error (tunable: e.g. "
                                    "shorter once the initialization has built the gain table)")
WORKER_TIMEOUT_S = 60.0


def variable_table() -> list[dict]:
    """The FMU's variables in value-reference order (vr 0 is FMI 3.0's independent
    ``time``): dicts with ``vr``, ``name``, ``type`` (Real, Integer, String),
    ``causality``, ``variability``, ``start``, ``unit``, ``description`` and ``forward``
    (False for the binary's own ``worker_timeout``). Start values are those of a fresh
    :class:`ControllerCore`, so the FMU starts exactly where the Python stack does."""
    core = ControllerCore()
    rows = [dict(name="mode1", type="Integer", causality="parameter", variability="fixed",
                 start=core.mode1, description="Mode 1 law: 1 = LQ (Sec. 3.3), 2 = CCCV baseline")]
    rows += [dict(name=n, type="Real", causality="parameter", variability="fixed",
                  start=getattr(core, n), description=d) for n, d in PARAMETERS]
    rows.append(dict(name="cell_file", type="String", causality="parameter", variability="fixed",
                     start=core.cell_file, description="TOML file of the controller's cell model "
                                                       "(cosim.cell format); empty = nominal cell"))
    rows.append(dict(name=WORKER_TIMEOUT[0], type="Real", causality="parameter", variability="tunable",
                     start=WORKER_TIMEOUT_S, description=WORKER_TIMEOUT[1], forward=False))
    rows += [dict(name=n, type="Real", causality="input", variability="continuous",
                  start=getattr(core, n), description=d) for n, d in INPUTS]
    rows += [dict(name=n, type="Real", causality="output", variability="continuous",
                  start=getattr(core, n), description=d) for n, d in OUTPUTS]
    for vr, row in enumerate(rows, start=1):
        row["vr"] = vr
        row["unit"] = FMI_UNITS.get(row["name"])
        row.setdefault("forward", True)
    return rows


class ControllerCore:
    """Parameters (attributes, set before :meth:`initialize`): ``mode1`` (1 = LQ, 2 =
    CCCV), ``soc_r`` [1], ``dod`` [1], ``c_rate`` [1] (multiple of 1C), ``f_th`` [W], ``period`` [s],
    ``soc0`` [1] (< 0: from the OCV at the first measurement), ``sigma_V_model`` [V],
    ``sigma_theta0_rel`` [1], ``cell_file`` (TOML of the controller's cell model; "" =
    the nominal cell). Inputs ``I`` [A], ``V_t`` [V], ``T`` [K]; outputs ``I_cmd`` [A],
    ``T_inf_cmd`` [K], ``mode`` [1], ``f_hat`` [W], ``SOC_hat`` [1]."""

    def __init__(self):
        self.mode1 = 1
        self.soc_r = 0.98
        self.dod = 0.5
        self.c_rate = 1.0
        self.f_th = 2.0
        self.period = 1.0
        self.soc0 = -1.0
        self.sigma_V_model = 2e-3
        self.sigma_theta0_rel = 0.15
        self.cell_file = ""
        self.I = 0.0
        self.V_t = 0.0
        self.T = 0.0
        self.I_cmd = 0.0
        self.T_inf_cmd = 298.15
        self.mode = 1.0
        self.f_hat = 0.0
        self.SOC_hat = 0.0
        self.n_invalid = 0
        self.ctrl = None
        self.t = 0.0
        self._sampled_at = math.nan
        self._valid = False
        self._started = False

    def initialize(self, t0: float) -> None:
        """Build the controller stack (the LQ gain table takes about a second)."""
        from cosim.control import CellModel, ChargeController, DEFAULT_MODEL

        if self.cell_file:
            from cosim.cell import load_cell
            model = CellModel(load_cell(self.cell_file))
        else:
            model = DEFAULT_MODEL
        mode1 = {1: "lq", 2: "cccv"}.get(int(self.mode1))
        if mode1 is None:
            raise ValueError(f"mode1 must be 1 (LQ) or 2 (CCCV), got {self.mode1}")
        est = {"sigma_V_model": float(self.sigma_V_model),
               "sigma_theta0_rel": float(self.sigma_theta0_rel)}
        if self.soc0 >= 0.0:
            est["soc0"] = float(self.soc0)
        self.ctrl = ChargeController("controller_fmu", model=model, period=float(self.period),
                                     mode1=mode1, soc_r=float(self.soc_r), dod=float(self.dod),
                                     c_rate=float(self.c_rate), f_th=float(self.f_th),
                                     estimator=est)
        self.I_cmd, self.T_inf_cmd, self.mode, self.f_hat = self.ctrl.initial_outputs
        self._started = False
        self.t = float(t0)
        self._sampled_at = math.nan

    def sample(self) -> None:
        """Compute the command at the present communication point (once per point)."""
        if self.ctrl is None or (self._sampled_at == self.t and self._valid):
            return
        self._sampled_at = self.t
        self._valid = self.V_t > 0.0 and self.T > 0.0
        if not self._valid:
            self.n_invalid += 1
            self.I_cmd, self.T_inf_cmd, self.mode, self.f_hat = self.ctrl.initial_outputs
            return
        u = (self.I, self.V_t, self.T)
        if not self._started:  # start (estimator, observer T_hat) from the first valid sample
            self.ctrl.start(self.t, u)
            self._started = True
        out = self.ctrl.step(self.t, float(self.period), u)
        self.I_cmd, self.T_inf_cmd, self.mode, self.f_hat = (float(x) for x in out)
        self.SOC_hat = self.ctrl.estimates[0]

    def output(self, name: str) -> float:
        self.sample()
        return getattr(self, name)

    def do_step(self, t: float, dt: float) -> str | None:
        """Finish the sample at t (if no output was read) and move to t + dt. Returns an
        error message, or None."""
        if abs(dt - self.period) > 1e-9 * max(1.0, self.period):
            return (f"communication step {dt} s at t = {t} s differs from the controller's "
                    f"sample period {self.period} s (set the parameter 'period')")
        if abs(t - self.t) > 1e-9 * max(1.0, abs(t)):
            self.t = float(t)  # not the point the outputs were read at: sample at the host's t
        self.sample()
        self.t = float(t) + float(dt)
        return None
