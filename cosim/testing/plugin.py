"""The pytest plugin of battery-cosim (entry point ``pytest11``: loaded when the package
is installed): test a charger against plant FMUs.

Options:

* ``--cosim-plants DIR``: a folder of plant FMUs, ``NAME.fmu`` each with its port map
  ``NAME.toml`` beside it and optionally its cell file ``NAME_cell.toml``;
* ``--cosim-cell FILE``: the cell file for every plant (no identification).

Fixtures:

* ``cosim_plant``: a :class:`cosim.testing.PlantUnderTest` per plant of ``--cosim-plants``
  (test ids: the plant names). Without the option: this project's own plant (id
  ``Battery``: ``Battery.fmu``, FMI 2.0 Co-Simulation, with its port map and cell file), so
  the same test file runs before anyone has exported a plant. A plant without a cell file
  is identified (``cosim identify``) once per session, and the cell file cached in pytest's
  cache folder under the FMU's hash (:mod:`cosim.testing.cells`).
* ``cosim_battery_fmu``: this project's plant in each FMI version and interface (ids
  ``fmi2-cs``, ``fmi2-me``, ``fmi3-cs``, ``fmi3-me``), built if missing or stale.

Every ``loop`` of a test records its key figures as the test's user properties (what
``record_property`` records; JUnit XML ``<property>`` entries): ``charge.soc_end``,
``charge.V_t_max_V``, ``fault.detect_delay_s``, ``fault.T_max_K``, ...

Unused, the plugin costs an import of this module (standard library and pytest only:
everything else is imported when a fixture is set up) and two command-line options; it
prints nothing and sets up nothing.
"""
from __future__ import annotations

from pathlib import Path

import pytest

#: the project's own plant in each FMI version and interface: (id, FMI version, interface)
BATTERY_VARIANTS = (("fmi2-cs", "2.0", "cs"), ("fmi2-me", "2.0", "me"),
                    ("fmi3-cs", "3.0", "cs"), ("fmi3-me", "3.0", "me"))
PROJECT_PLANT = "Battery"
_CELLS = pytest.StashKey()
_PLANTS = pytest.StashKey()


def pytest_addoption(parser) -> None:
    group = parser.getgroup("cosim", "battery-cosim: a charger against plant FMUs")
    group.addoption("--cosim-plants", metavar="DIR", default=None,
                    help="folder of plant FMUs: NAME.fmu with its port map NAME.toml beside it (and "
                         "optionally its cell file NAME_cell.toml); the cosim_plant fixture runs "
                         "once per plant (default: this project's own plant)")
    group.addoption("--cosim-cell", metavar="FILE", default=None,
                    help="cell file for every plant of cosim_plant (default: NAME_cell.toml beside "
                         "the FMU, else identified by cosim identify and cached)")


class PlantSpec:
    """A plant of the session: its name, FMU, port map and own cell file (or None);
    ``project``: this project's own plant (no FMU path until it is built)."""

    def __init__(self, name: str, fmu: Path | None, map_path: Path | None, cell: Path | None,
                 project: bool = False):
        self.name, self.fmu, self.map_path, self.cell, self.project = name, fmu, map_path, cell, project

    def __repr__(self):
        return f"PlantSpec({self.name!r})"


def plant_specs(folder: str | Path) -> list[PlantSpec]:
    """The plants of a ``--cosim-plants`` folder (sorted by name); UsageError naming the
    file for a folder that is missing, empty, or holds an FMU without its port map."""
    d = Path(folder)
    if not d.is_dir():
        raise pytest.UsageError(f"--cosim-plants {folder}: no such folder")
    fmus = sorted(p for p in d.iterdir() if p.suffix == ".fmu" and p.is_file())
    if not fmus:
        raise pytest.UsageError(f"--cosim-plants {folder}: no plant FMU (*.fmu) in it")
    specs = []
    for fmu in fmus:
        pmap = fmu.with_suffix(".toml")
        if not pmap.is_file():
            raise pytest.UsageError(f"--cosim-plants {folder}: {fmu.name} has no port map {pmap.name} "
                                    f"beside it (see cosim/plant/portmap.py for the format)")
        cell = fmu.with_name(f"{fmu.stem}_cell.toml")
        specs.append(PlantSpec(fmu.stem, fmu.resolve(), pmap.resolve(), cell.resolve() if cell.is_file() else None))
    return specs


def pytest_configure(config) -> None:
    folder = config.getoption("cosim_plants", None)
    cell = config.getoption("cosim_cell", None)
    if cell is not None and not Path(cell).is_file():
        raise pytest.UsageError(f"--cosim-cell {cell}: no such file")
    config.stash[_PLANTS] = (plant_specs(folder) if folder is not None else
                             [PlantSpec(PROJECT_PLANT, None, None, None, project=True)])


def pytest_generate_tests(metafunc) -> None:
    if "cosim_plant" in metafunc.fixturenames:
        specs = metafunc.config.stash[_PLANTS]
        metafunc.parametrize("cosim_plant", specs, ids=[s.name for s in specs], indirect=True)


def _cells(config, tmp_path_factory):
    """The session's cell files (:class:`cosim.testing.cells.CellFiles`), made on first use."""
    if _CELLS not in config.stash:
        from cosim.testing.cells import CellFiles

        cache = config.cache.mkdir("cosim-cells") if getattr(config, "cache", None) is not None else None
        given = config.getoption("cosim_cell", None)
        config.stash[_CELLS] = CellFiles(cache, tmp_path_factory.mktemp("cosim-cells"),
                                         None if given is None else Path(given).resolve())
    return config.stash[_CELLS]


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    """One line per plant whose cell file was identified or read from the cache (with the
    identification's warnings); nothing when no plant needed one."""
    cells = config.stash.get(_CELLS, None)
    if cells is None or not cells.resolved:
        return
    tr = terminalreporter
    tr.write_sep("-", "cosim: identified cell files")
    for name, got, seconds in cells.resolved:
        if isinstance(got, BaseException):
            tr.write_line(f"{name}: identification failed after {seconds:.1f} s: {got}")
            continue
        tr.write_line(f"{name}: {got.source} in {seconds:.1f} s: {got.path}")
        for note in got.notes:
            tr.write_line(f"    {note}")


def _recorder(request):
    """``record_property`` without its fixture (which warns under JUnit family xunit2,
    pytest's default, although the properties are written all the same)."""
    props = request.node.user_properties

    def record(name: str, value: object) -> None:
        props.append((name, value))

    return record


@pytest.fixture
def cosim_plant(request, tmp_path_factory):
    """A plant FMU under test (:class:`cosim.testing.PlantUnderTest`), one per plant of
    ``--cosim-plants`` (default: this project's plant): ``.map``, ``.cell_path``,
    ``.limits``, ``.instantiate(soc0=, T0=)``, ``.loop(controller, t_end, fault=, noise=)``."""
    spec = getattr(request, "param", None)
    if spec is None:
        raise pytest.UsageError("cosim_plant is parametrised by the cosim plugin; do not "
                                "override its parametrisation")
    cells = _cells(request.config, tmp_path_factory)
    record = _recorder(request)
    record("plant", spec.name)
    if spec.project:
        from cosim.testing.cells import CellFile
        from cosim.testing.harness import project_plant

        given = None if cells.given is None else CellFile(cells.given, "--cosim-cell")
        return project_plant(cell=given, record=record)
    from cosim.testing.harness import PlantUnderTest

    return PlantUnderTest(spec.name, spec.fmu, spec.map_path, cells=cells, beside=spec.cell, record=record)


@pytest.fixture(params=BATTERY_VARIANTS, ids=[v[0] for v in BATTERY_VARIANTS])
def cosim_battery_fmu(request):
    """This project's plant FMU in one FMI version and interface
    (:class:`cosim.testing.PlantUnderTest`; ``.fmu`` is the FMU's path, ``.interface``
    "cs" or "me"), with its port map and its cell file."""
    from cosim.testing.harness import project_plant

    _, version, interface = request.param
    record = _recorder(request)
    plant = project_plant(version, interface, record=record)
    record("plant", plant.name)
    return plant
