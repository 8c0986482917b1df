"""Test helpers: drive the plant FMU directly with fmpy (independent of cosim.master) and
integrate the paper's equations with scipy as the independent reference."""
from __future__ import annotations

import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks
from fmpy.fmi3 import FMU3Slave
from scipy.integrate import solve_ivp

from cosim.cell import NOMINAL, AgingCoefficients

STATES = ("SOC", "V_c", "T", "theta", "R")
INPUTS = ("I", "T_inf", "f", "DOD")


class Plant:
    """One Co-Simulation instance of the plant FMU, with its log messages captured."""

    def __init__(self, path, start_values=None, booleans=None, instantiate_only=False):
        self.md = read_model_description(str(path))
        self.version = self.md.fmiVersion
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dir = extract(str(path))
        self.messages: list[tuple[int, str]] = []
        kw = dict(guid=self.md.guid, unzipDirectory=self.dir,
                  modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="plant")
        if self.version == "2.0":
            self.fmu = FMU2Slave(**kw)

            def log2(env, name, status, category, message):
                self.messages.append((status, message.decode()))

            self._cb = fmi2CallbackFunctions()
            self._cb.logger = fmi2CallbackLoggerTYPE(log2)
            self._cb.allocateMemory = defaultCallbacks.allocateMemory
            self._cb.freeMemory = defaultCallbacks.freeMemory
            self.fmu.instantiate(callbacks=self._cb)
        else:
            self.fmu = FMU3Slave(**kw)

            def log3(env, status, category, message):
                self.messages.append((status, message.decode()))

            self.fmu.instantiate(logMessage=log3)
        if instantiate_only:
            return
        self.initialize(start_values, booleans)

    def initialize(self, start_values=None, booleans=None):
        if self.version == "2.0":
            self.fmu.setupExperiment(startTime=0.0)
        self.set(**(start_values or {}))
        for name, value in (booleans or {}).items():
            self.fmu.setBoolean([self.vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, **values):
        if values:
            vrs = [self.vr[k] for k in values]
            if self.version == "2.0":
                self.fmu.setReal(vrs, list(values.values()))
            else:
                self.fmu.setFloat64(vrs, list(values.values()))

    def get(self, *names):
        vrs = [self.vr[k] for k in names]
        return self.fmu.getReal(vrs) if self.version == "2.0" else self.fmu.getFloat64(vrs)

    def step(self, t, h):
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:  # noqa: BLE001 - a failed terminate still frees the instance
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def profile(t):
    """Varied test profile (I [A], T_inf [K], f [W], DOD): charge, rest, dynamic
    discharge with a coolant step and a fault heat pulse."""
    if t < 1200.0:
        I = -1.5 * NOMINAL.one_C_A  # 1.5C charge
    elif t < 1500.0:
        I = 0.0
    else:
        I = NOMINAL.one_C_A * (1.0 + 0.8 * np.sin(2 * np.pi * t / 97.0) + (0.6 if (t // 45) % 2 else -0.3))
    T_inf = 298.15 if t < 2500.0 else 288.15
    f = 3.0 if 2000.0 <= t < 2300.0 else 0.0
    return I, T_inf, f, 0.4


AGING = AgingCoefficients(K_theta=(-2e-6, 4e-11, 2e-13, -3e-12, 5e-11),
                          K_R=(1e-6, 3e-9, 1e-11, 2e-10, 4e-9))


def aging_parameters(aging: AgingCoefficients) -> dict:
    out = {f"K_theta{i + 1}": k for i, k in enumerate(aging.K_theta)}
    out.update({f"K_R{i + 1}": k for i, k in enumerate(aging.K_R)})
    return out


def run_fmu(path, t_end, h, x0=(0.3, 0.0, 298.15, NOMINAL.theta0, NOMINAL.R0_ohm), aging=AGING,
            profile_fn=profile):
    """Co-simulate the FMU with inputs held over each step; states at every point."""
    start = dict(zip(STATES, x0))
    start.update(aging_parameters(aging))
    plant = Plant(path, start)
    try:
        n = int(round(t_end / h))
        out = np.empty((n + 1, len(STATES)))
        out[0] = plant.get(*STATES)
        for k in range(n):
            t = k * h
            plant.set(**dict(zip(INPUTS, profile_fn(t))))
            plant.step(t, h)
            out[k + 1] = plant.get(*STATES)
    finally:
        plant.close()
    return np.arange(n + 1) * h, out


def run_reference(t_end, h, x0=(0.3, 0.0, 298.15, NOMINAL.theta0, NOMINAL.R0_ohm), aging=AGING,
                  profile_fn=profile, rtol=1e-12):
    """solve_ivp (DOP853) of Eqs. (1)-(7) from cosim.cell, inputs held over each step."""
    n = int(round(t_end / h))
    out = np.empty((n + 1, len(STATES)))
    x = np.array(x0, dtype=float)
    out[0] = x
    atol = rtol * np.array([1.0, 0.1, 300.0, 2.5e-4, 0.025])
    for k in range(n):
        t = k * h
        I, T_inf, f, dod = profile_fn(t)
        sol = solve_ivp(lambda _t, y: NOMINAL.derivatives(y, I, T_inf, f, dod, aging), (t, t + h), x,
                        method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        out[k + 1] = x
    return np.arange(n + 1) * h, out


#: port map of this project's plant: an identity map (its names, units and sign are canonical)
OWN_PORT_MAP = """
[plant]
name = "Battery"
[outputs.V_t]
variable = "V_t"
[outputs.T]
variable = "T"
[outputs.SOC]
variable = "SOC"
[inputs.I]
variable = "I"
[inputs.T_inf]
variable = "T_inf"
[inputs.f]
variable = "f"
[initial.SOC]
variable = "SOC"
"""
