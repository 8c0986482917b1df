"""The plant FMU and the controller FMU closed in ecos (``ecospy``, a C++ co-simulation
engine; optional extra ``ecos``) end a charge at the SOC this project's master reaches
with the same two FMUs. Skipped where ecospy cannot be imported (not installed, or its
binary lacks the system's oneTBB, Debian package libtbb12)."""
from __future__ import annotations

import pytest

from cosim.exchange.controller_fmu import export_controller
from cosim.fmu import FmuBlock
from cosim.master import System

LOOP = [("plant.V_t", "ctrl.V_t"), ("plant.T", "ctrl.T"), ("ctrl.I_cmd", "plant.I"),
        ("ctrl.T_inf_cmd", "plant.T_inf")]
STEP, T_END = 1.0, 1800.0  # [s]: the controller's period; half an hour of charging


def _ecospy():
    try:
        import ecospy
    except (ImportError, OSError) as e:  # OSError: the package is there, a library it needs is not
        pytest.skip(f"ecospy cannot be imported: {e}")
    return ecospy


def _master(ctrl, battery_fmu, method: str):
    s = System(STEP, method=method)
    s.add(FmuBlock("ctrl", ctrl))
    s.add(FmuBlock("plant", battery_fmu))
    for a, b in LOOP:
        s.connect(a, b)
    res = s.run(T_END)
    s.close()
    return float(res["plant.SOC"][0]), float(res.final("plant.SOC"))


def test_plant_and_controller_fmus_in_ecos_end_at_the_masters_soc(battery_fmu, tmp_path):
    """Both step the two FMUs as Co-Simulation slaves on the same 1 s grid. ecos' fixed-step
    algorithm is a Jacobi scheme (every model steps from t to t + h with the inputs taken
    from the others' outputs at t): the master with ``method="jacobi"`` is the same
    algorithm and ends at the same SOC (measured: the same double). The master's default is
    Gauss-Seidel in the order the blocks were added (the controller steps first; the plant
    is then stepped with the command the controller has just computed from the plant's
    measurements at t): one step less of delay in the loop, which moves the end of half an
    hour of LQ charging by a few 1e-4 of SOC (measured 3.5e-4; the limiter's measured
    voltage trend sees the command one step later under Jacobi). The controller's input I
    is left unconnected in both."""
    ecospy = _ecospy()
    ctrl = export_controller(tmp_path / "ChargeController.fmu", 2)
    soc0, soc_jacobi = _master(ctrl, battery_fmu, "jacobi")
    _, soc_gauss_seidel = _master(ctrl, battery_fmu, "gauss-seidel")

    with ecospy.EcosSimulationStructure() as structure:
        structure.add_model("ctrl", str(ctrl))
        structure.add_model("plant", str(battery_fmu))
        for a, b in LOOP:
            structure.make_real_connection(a.replace(".", "::"), b.replace(".", "::"))
        with ecospy.EcosSimulation(structure=structure, step_size=STEP) as sim:
            sim.init()
            sim.step(round(T_END / STEP))  # (step_until stops one step short of its time)
            assert sim.get_time() == pytest.approx(T_END)
            soc_ecos = sim.get_real("plant::SOC")
            sim.terminate()
    assert soc_jacobi - soc0 > 0.2  # a real charge, not a loop that does nothing
    assert abs(soc_ecos - soc_jacobi) <= 1e-12, (soc_ecos, soc_jacobi)  # the same algorithm
    # the other algorithm: the same charge to within the loop's one step of delay
    assert 0.0 < abs(soc_ecos - soc_gauss_seidel) <= 1e-3, (soc_ecos, soc_gauss_seidel)
