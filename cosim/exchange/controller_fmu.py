"""Export the controller stack as a Co-Simulation FMU (``cosim export-controller``).

``fmus/ChargeController.fmu`` (FMI 2.0, pythonfmu) and ``fmus/ChargeController-fmi3.fmu``
(FMI 3.0, pythonfmu3): inputs ``I`` [A], ``V_t`` [V], ``T`` [K]; outputs ``I_cmd`` [A],
``T_inf_cmd`` [K], ``mode``, ``f_hat`` [W], ``SOC_hat`` [1]; parameters ``mode1`` (1 LQ,
2 CCCV), ``soc_r``, ``dod``, ``c_rate``, ``f_th`` [W], ``period`` [s], ``soc0``,
``sigma_V_model`` [V], ``sigma_theta0_rel``, ``cell_file``. Timing: see
:mod:`cosim.exchange.controller_core` (direct feedthrough of V_t and T, declared in the
ModelStructure; in this project's master use ``FmuBlock(..., direct_feedthrough=True)``).

The FMU carries the ``cosim`` modules it needs (blocks, cell, cell data, control,
estimation, the core) in ``resources/``, so a host needs only Python with numpy and
scipy - and libpython loaded in its process (pythonfmu's wrapper calls the interpreter
of the host process; see cosim/exchange/README.md for hosts that are not Python programs).
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from cosim.exchange.pfmu import build_fmu

__all__ = ["export_controller", "controller_block", "SLAVES", "INPUTS", "OUTPUTS"]

HERE = Path(__file__).resolve().parent
SLAVES = {2: HERE / "slaves" / "ChargeController.py", 3: HERE / "slaves" / "ChargeController3.py"}
INPUTS = ("I", "V_t", "T")
OUTPUTS = ("I_cmd", "T_inf_cmd", "mode", "f_hat", "SOC_hat")

#: the parts of the package the controller needs at run time (bundled in resources/)
_BUNDLE = ["__init__.py", "blocks.py", "cell.py", "ports.py", "data", "control", "estimation",
           "exchange/__init__.py", "exchange/portmap.py", "exchange/controller_core.py"]


def _stage_package(tmp: Path) -> Path:
    src = HERE.parent
    dst = tmp / "cosim"
    for rel in _BUNDLE:
        s, d = src / rel, dst / rel
        d.parent.mkdir(parents=True, exist_ok=True)
        if s.is_dir():
            shutil.copytree(s, d, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(s, d)
    return dst


def export_controller(dest: str | Path | None = None, fmi_version: int = 2) -> Path:
    """Build the controller FMU into ``dest`` (default ``fmus/ChargeController.fmu``, or
    ``fmus/ChargeController-fmi3.fmu`` for FMI 3.0); validated with fmpy. Returns the path."""
    if fmi_version not in SLAVES:
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if dest is None:
        from cosim.build import REPO_ROOT
        name = "ChargeController.fmu" if fmi_version == 2 else "ChargeController-fmi3.fmu"
        dest = REPO_ROOT / "fmus" / name
    dest = Path(dest)
    if dest.suffix != ".fmu":
        dest = dest / ("ChargeController.fmu" if fmi_version == 2 else "ChargeController-fmi3.fmu")
    with tempfile.TemporaryDirectory(prefix="ctrlfmu_") as tmp:
        pkg = _stage_package(Path(tmp))
        return build_fmu(SLAVES[fmi_version], dest, project_files=[pkg], fmi_version=fmi_version)


def controller_block(path: str | Path, name: str = "charger", **parameters):
    """The controller FMU as a block of this project's master, with the timing of the
    Python :class:`~cosim.control.ChargeController` block: ``direct_feedthrough=True``
    (command at t from V_t, T at t) and no initialization dependency on the plant
    (``init_feedthrough = ()``): in the cycle plant <-> controller at t0 the controller
    starts first, holds its initial outputs (no measurement yet) and so gives the plant
    a valid coolant temperature; it samples the measurements at tick 0. ``parameters``:
    FMU parameters (``mode1=2``, ``soc_r=0.9``, ...)."""
    from cosim.fmu import FmuBlock

    blk = FmuBlock(name, path, direct_feedthrough=True, start=parameters, debug_logging=True)
    blk.init_feedthrough = ()
    return blk
