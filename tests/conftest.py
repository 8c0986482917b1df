"""Shared fixtures: the plant FMUs are built once per test session (cosim build)."""
import pytest
from _pure import PurePython

from cosim import build

# the package's pytest plugin (cosim_plant, cosim_battery_fmu, --cosim-plants): loaded by
# its pytest11 entry point where the package is installed; named here for a checkout on
# PYTHONPATH (an installed one is found registered under this name and not loaded twice)
pytest_plugins = ("cosim.testing.plugin",)


@pytest.fixture(scope="session")
def battery_fmus():
    """{'2.0': path, '3.0': path} of the plant FMUs, built if missing or stale."""
    return build.ensure_fmus()


@pytest.fixture(scope="session")
def battery_fmu(battery_fmus):
    """Path of the FMI 2.0 plant FMU (Co-Simulation + Model Exchange)."""
    return battery_fmus["2.0"]


@pytest.fixture(scope="session")
def battery_fmu3(battery_fmus):
    """Path of the FMI 3.0 plant FMU (Co-Simulation + Model Exchange)."""
    return battery_fmus["3.0"]


@pytest.fixture(scope="session")
def own_fmus():
    """Folder of the project's own conformance FMUs (fmi2/, fmi3/), built once per session."""
    from tests.corpus.shared import own_fmus as build_own

    return build_own()


@pytest.fixture(scope="session")
def c_host():
    """Path of the project's C host (cosim-host), built if missing or stale."""
    from tests.corpus.shared import host

    return host()


@pytest.fixture(scope="session")
def pure_python():
    """A worker process with the controller stack uncompiled (tests/_pure.py)."""
    worker = PurePython()
    yield worker
    worker.close()


@pytest.fixture(scope="session")
def lq_table():
    """The LQ gain table of the controller's default cell model, built once per session
    (about 1 s): shared by every module whose controllers use the default model."""
    from cosim.control import DEFAULT_MODEL, GainTable, LQDesign

    return GainTable(LQDesign(DEFAULT_MODEL))
