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


def test_plant_and_controller_fmus_in_ecos_end_at_the_masters_soc(battery_fmu, tmp_path):
    """Algorithms differ: both step the two FMUs as Co-Simulation slaves on the same 1 s
    grid, but ecos' fixed-step algorithm is a Jacobi scheme (every model steps from t to
    t + h with the inputs taken from the others' outputs at t), while the master's default
    is Gauss-Seidel in the order the blocks were added (the controller steps first; the
    plant is then stepped with the command the controller has just computed from the
    plant's measurements at t). Over half an hour of LQ charging both end within 1e-4 of
    SOC (measured: 3.4e-5; the controller's input I is left unconnected in both)."""
    ecospy = _ecospy()
    ctrl = export_controller(tmp_path / "ChargeController.fmu", 2)
    s = System(STEP)
    s.add(FmuBlock("ctrl", ctrl))
    s.add(FmuBlock("plant", battery_fmu))
    for a, b in LOOP:
        s.connect(a, b)
    ours = s.run(T_END)
    s.close()
    soc_master = float(ours.final("plant.SOC"))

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
    soc0 = float(ours["plant.SOC"][0])
    assert soc_master - soc0 > 0.2  # a real charge, not a loop that does nothing
    assert abs(soc_ecos - soc_master) <= 1e-4, (soc_ecos, soc_master)
