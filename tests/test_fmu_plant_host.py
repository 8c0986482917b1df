"""The plant FMUs in an independent, non-Python importer: the project's C host
(``models/host``, tests/corpus/shared.py). All four builds (FMI 2.0 / 3.0 x CS / ME)
agree with this project's master, with fmpy and with Coulomb counting, and the SOC window
guard (model_check_state) fires in each of them."""
from __future__ import annotations

import fmpy
import numpy as np
import pytest

from cosim.blocks import Constant
from cosim.cell import NOMINAL
from cosim.fmu import FmuBlock
from cosim.fmu.host import run_host
from cosim.master import System

COMBOS = [("2.0", "cs"), ("2.0", "me"), ("3.0", "cs"), ("3.0", "me")]
ONE_C = 1.0 / (3600.0 * NOMINAL.theta0)  # [A]
RTOL = 1e-9  # of the host's Dormand-Prince and fmpy's CVode for Model Exchange


def _inputs(current: float, t_end: float) -> np.ndarray:
    return np.array([(0.0, current), (t_end, current)], dtype=[("time", float), ("I", float)])


def _host(c_host, fmu, interface, current, t_end, h, start):
    return run_host(fmu, exe=c_host, inputs=_inputs(current, t_end), interface=interface, stop_time=t_end,
                    step=h, start=start, tolerance=RTOL if interface == "me" else None, timeout=120)


def _master(fmu, interface, current, t_end, h, start):
    s = System(h)
    s.add(FmuBlock("plant", fmu, interface=interface, start=start, rtol=RTOL) if interface == "me"
          else FmuBlock("plant", fmu, start=start))
    s.add(Constant("load", y=current))
    s.connect("load.y", "plant.I")
    return s.run(t_end)


@pytest.mark.parametrize("version,interface", COMBOS)
def test_plant_in_the_c_host_agrees_with_the_master_fmpy_and_coulomb_counting(
        battery_fmus, c_host, version, interface):
    fmu = battery_fmus[version]
    t_end, h, soc0 = 1800.0, 10.0, 0.3
    run = _host(c_host, fmu, interface, -ONE_C, t_end, h, {"SOC": soc0})
    assert run.returncode == 0, run.log
    res = run.result
    ref = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation" if interface == "cs" else "ModelExchange",
                            stop_time=t_end, output_interval=h, input=_inputs(-ONE_C, t_end),
                            start_values={"SOC": soc0}, relative_tolerance=RTOL if interface == "me" else None,
                            record_events=False)
    ours = _master(fmu, interface, -ONE_C, t_end, h, {"SOC": soc0})
    assert np.allclose(res["time"], ref["time"]) and np.allclose(res["time"], ours.time)
    for name in ("SOC", "V_c", "T", "V_t"):
        for other, label in ((ref[name], "fmpy"), (ours[f"plant.{name}"], "master")):
            scale = np.max(np.abs(other))
            diff = np.max(np.abs(res[name] - other)) / scale
            # CS: the FMU's own integrator in every host (the same steps); ME: the host's
            # Dormand-Prince at rtol 1e-9 against CVode at 1e-9 / the master at 1e-9
            assert diff < (1e-12 if interface == "cs" else 1e-6), (name, label, diff)
    # Eq. (1) with theta constant and I = -1C: SOC(t) = SOC0 + t / 3600 s, exactly linear
    assert np.allclose(res["SOC"], soc0 + res["time"] / 3600.0, rtol=0, atol=1e-9 if interface == "cs" else 1e-6)


@pytest.mark.parametrize("version,interface", COMBOS)
def test_over_charge_guard_fires_in_the_c_host_and_fmpy(battery_fmus, c_host, version, interface):
    fmu = battery_fmus[version]
    current, soc0, tol, h = -4.0, 0.9, 0.01, 10.0  # ~3.7C charge from SOC 0.9; SOC_tolerance = 0.01
    run = _host(c_host, fmu, interface, current, 2000.0, h, {"SOC": soc0, "SOC_tolerance": tol})
    assert run.returncode == 1  # the simulation failed (not a crash, not a usage error)
    assert "over-charged" in run.log and "returned Error at t = " in run.log
    # SOC grows by theta*|I|*h = 0.0102 per output interval: the guard stops it within one,
    # and the rows before the failure are kept
    res = run.result
    assert res is not None and 1.0 <= res["SOC"][-1] <= 1.0 + tol
    assert res["time"][-1] < (1.0 + tol - soc0) / (NOMINAL.theta0 * -current) + h

    messages = []
    with pytest.raises(Exception, match="(?i)error|failed"):
        fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation" if interface == "cs" else "ModelExchange",
                          stop_time=2000.0, output_interval=h, input=_inputs(current, 2000.0),
                          start_values={"SOC": soc0, "SOC_tolerance": tol},
                          logger=lambda *a: messages.append(a[-1]))
    assert any(b"over-charged" in (m if isinstance(m, bytes) else str(m).encode()) for m in messages)
