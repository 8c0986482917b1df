"""Subcommands of ``cosim`` for exchange with other tools (foreign plants, the controller FMU, SSP).

* ``cosim check-plant FMU --map MAP.toml [--soc0 0.5] [--cell CELL.toml] [--strict]``
* ``cosim identify FMU --map MAP.toml --out CELL.toml [--report R.md] [--limit KEY=VALUE]``
* ``cosim export-controller [--fmi 2|3|both] [--out PATH] [--python INTERPRETER]``
* ``cosim export-ssp [--plant FMU [--map MAP]] [--controller FMU] [--out loop.ssp]
  [--ssp-version 2.0|1.0] ...``
* ``cosim run-ssp ARCHIVE [--stop-time S] [--step S] [--jacobi] [--fmpy] [--csv OUT] [--strict]``
* ``cosim export-foreign [--only NAME]``: build the foreign-plant FMUs of
  ``models/foreign/`` into ``fmus/`` (:func:`cosim.resources.fmus_dir`; pythonfmu slaves,
  which need the extra ``export``; the C plant with the system C compiler).

Exit codes: 0 success; 1 a failed check, build or simulation; 2 invalid input (a missing
or invalid FMU, SSP, port map or cell file, a bad option value, an output path that
cannot be written), one line on stderr, before any work (:mod:`cosim.cli`).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from cosim.cli.common import UsageError, input_file, number, output_file

#: plant name -> (slave script, port map), relative to the model sources (cosim.resources.models_dir)
FOREIGN = {
    "ecm2rc": ("foreign/ecm2rc/ThermalEcm2RC.py", "foreign/ecm2rc/ThermalEcm2RC.toml"),
    "pybamm_lfp": ("foreign/pybamm_lfp/PybammSPMeLFP.py", "foreign/pybamm_lfp/PybammSPMeLFP.toml"),
    "ecm2rc_variant": ("foreign/ecm2rc/ThermalEcm2RCVariant.py", "foreign/ecm2rc/ThermalEcm2RCVariant.toml"),
    "nmc811": ("foreign/nmc811/Nmc811Ecm.py", "foreign/nmc811/Nmc811Ecm.toml"),
    "lfp_hyst": ("foreign/lfp_hyst/LfpHysteresisEcm.py", "foreign/lfp_hyst/LfpHysteresisEcm.toml"),
    "lco_pouch": ("foreign/lco_pouch/LcoPouchEcm.c",  # C, Model Exchange only
                  "foreign/lco_pouch/LcoPouchEcm.toml"),
}
#: extra files a slave script imports (packed into the FMU's resources)
FOREIGN_PROJECT_FILES = {"ecm2rc_variant": ("foreign/ecm2rc/ThermalEcm2RC.py",)}


def _models() -> Path:
    from cosim.resources import models_dir
    return models_dir()


def _controller_model(cell):
    if cell is None:
        return None
    from cosim.control import CellModel
    return CellModel(_cell(cell))


def _cell(path, option: str = "--cell"):
    """The cell file of ``--cell`` loaded and checked before any work (one-line error)."""
    from cosim.cell import load_cell

    input_file(path, option, "cell file")
    try:
        return load_cell(path)
    except (OSError, ValueError) as e:
        msg = str(e)
        raise UsageError(msg if str(path) in msg else f"{option} {path}: {msg}") from None


def _plant_fmu(path, option: str, interface: str | None = None, need_binary: bool = True):
    """Check a plant FMU before any work: it exists, is a sound archive (CRCs included), has
    a valid model description and (``need_binary``) a binary for this platform (one-line
    error, exit 2)."""
    from cosim.fmu import archive

    input_file(path, option, "FMU")
    try:
        return archive.check_fmu(path, interface=interface, need_binary=need_binary)
    except archive.FmuArchiveError as e:
        raise UsageError(f"{option} {e}" if not str(e).startswith(str(path)) else str(e)) from None


def _cmd_check_plant(args) -> int:
    from cosim.plant.check_plant import check_plant
    from cosim.plant.portmap import PlantMap

    model = _controller_model(args.cell)
    pmap = PlantMap.load(args.map)
    _plant_fmu(args.fmu, "FMU", pmap.interface)
    rep = check_plant(args.fmu, pmap, soc0=args.soc0, model=model,
                      strict=args.strict, cell_file=args.cell)
    print(rep.text())
    static = [c for c in rep.failed() if c.name == "fmu" or c.name.startswith("map")]
    if static:
        # the FMU or the map is unusable as given: invalid input, not a failed plant check
        print(f"cosim check-plant: {args.map} does not fit {args.fmu}: {static[0].name}: "
              f"{static[0].message}" + (f" (and {len(static) - 1} more FAIL lines above)"
                                        if len(static) > 1 else ""), file=sys.stderr)
        return 2
    return 0 if rep.ok else 1


def _parse_limits(items) -> dict:
    from cosim.plant.portmap import LIMIT_KEYS, PortMapError

    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in LIMIT_KEYS:
            raise PortMapError(f"--limit {item!r}: expected KEY=VALUE with KEY one of {', '.join(LIMIT_KEYS)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise PortMapError(f"--limit {item!r}: {value!r} is not a number") from None
    return out


def _cmd_identify(args) -> int:
    import re
    import warnings

    from cosim.identification.cell import IdentificationError, identify, resolve_limits
    from cosim.plant.portmap import PlantMap

    # every input and output path checked before the experiments (minutes of simulation)
    pmap = PlantMap.load(args.map)
    fmu = pmap.fmu_path(args.fmu)
    _plant_fmu(fmu, "FMU" if args.fmu else f"{args.map}: [plant] fmu", pmap.interface)
    limits = _parse_limits(args.limit)
    _, _, early = resolve_limits(pmap, limits)
    out = output_file(args.out, "--out", example="cell.toml")
    report = output_file(args.report or out.with_name(out.stem + "_report.md"), "--report",
                         example="report.md")
    for w in early:
        print(f"cosim identify: warning: {w}", file=sys.stderr)
    try:
        with warnings.catch_warnings():
            for w in early:  # said above
                warnings.filterwarnings("ignore", message=re.escape(w))
            ident = identify(fmu, pmap, out, limits=limits, report=report, verbose=not args.quiet)
    except IdentificationError as e:
        print(f"cosim identify: {e}", file=sys.stderr)
        return 1
    for w in ident.warnings:
        if w not in early:
            print(f"  WARN  {w}")
    s = ident.summary()
    print(f"identified {ident.fmu.name}: Q = {s['capacity_C']:.6g} C ({s['capacity_C'] / 3600:.4g} Ah), "
          f"R0 = {s['R0_ohm'] * 1e3:.4g} mOhm, R1 = {s['R1_ohm'] * 1e3:.4g} mOhm, tau = "
          f"{s['tau_RC_s']:.4g} s, m*cp = {s['mCp_J_per_K']:.4g} J/K, h*A = {s['hA_W_per_K']:.4g} W/K "
          f"in {ident.wall_s:.1f} s")
    print(f"largest excursion of the measured voltage beyond [{ident.limits['V_min_V']:g}, "
          f"{ident.limits['V_max_V']:g}] V: {s['V_over_max_mV']:+.2f} mV above V_max, "
          f"{s['V_under_min_mV']:+.2f} mV below V_min (negative: inside; bound 2 mV)")
    print(ident.cell_path)
    return 0


def controller_targets(out: str | None, fmi: str) -> list[tuple[int, Path | None]]:
    """[(FMI version, path)] that ``cosim export-controller --fmi FMI --out OUT`` writes:
    no --out: the default paths (None); a path ending in .fmu: that file for one version,
    and with ``--fmi both`` that file for FMI 2 and the same name with ``-fmi3`` before
    the suffix for FMI 3; any other path: a folder holding the default file names."""
    from cosim.exchange.controller_fmu import default_path

    versions = {"2": [2], "3": [3], "both": [2, 3]}[fmi]
    if not out:
        return [(v, None) for v in versions]
    p = Path(out)
    if p.suffix != ".fmu":
        return [(v, p / default_path(v).name) for v in versions]
    if len(versions) == 1:
        return [(versions[0], p)]
    return [(2, p), (3, p.with_name(p.stem + "-fmi3" + p.suffix))]


def _check_interpreter(python: str) -> None:
    """--python: an executable that imports numpy and scipy (what the FMU's worker needs)."""
    import shutil
    import subprocess


    exe = shutil.which(python) if os.sep not in python else (python if os.access(python, os.X_OK) else None)
    if exe is None or not os.path.isfile(exe):
        raise UsageError(f"--python {python}: no executable there")
    try:
        p = subprocess.run([exe, "-c", "import numpy, scipy"], check=False, capture_output=True,
                           text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise UsageError(f"--python {python}: cannot be run: {e}") from None
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or [f"exit status {p.returncode}"])[-1]
        raise UsageError(f"--python {python}: cannot import numpy and scipy ({last}); the "
                         f"controller FMU's worker needs both")


def _cmd_export_controller(args) -> int:
    from cosim.exchange.controller_fmu import default_path, export_controller

    targets = controller_targets(args.out, args.fmi)
    for v, dest in targets:
        output_file(dest or default_path(v), "--out", example=default_path(v).name)
    if args.python:
        _check_interpreter(args.python)
    for v, dest in targets:
        print(export_controller(dest, fmi_version=v, interpreter=args.python))
    return 0


def _cmd_export_foreign(args) -> int:
    from cosim.extras import require
    from cosim.resources import fmus_dir

    require("export")
    from cosim.exchange.pfmu import build_fmu

    names = [args.only] if args.only else list(FOREIGN)
    for n in names:
        script, _ = FOREIGN[n]
        extra = [_models() / f for f in FOREIGN_PROJECT_FILES.get(n, ())]
        print(build_fmu(_models() / script, fmus_dir(), project_files=extra))
    return 0


def _cmd_export_ssp(args) -> int:
    from cosim import build
    from cosim.exchange.controller_fmu import default_path, export_controller
    from cosim.plant.portmap import PlantMap
    from cosim.exchange.ssp import write_ssp

    # options and inputs first, then the output path, then the work
    if args.stop_time < args.step:
        raise UsageError(f"--stop-time {args.stop_time:g} is shorter than one --step "
                         f"({args.step:g} s)")
    if args.c_rate is not None and args.mode1 != "cccv":
        raise UsageError("--c-rate is the CC-CV rate: it needs --mode1 cccv")
    pmap = PlantMap.load(args.map) if args.map else None
    if args.plant:
        # no binary needed: an SSP may carry a source FMU (run-ssp compiles it)
        plant = Path(args.plant)
        _plant_fmu(plant, "--plant", pmap.interface if pmap else None, need_binary=False)
    elif pmap is not None:
        plant = pmap.fmu_path()
        _plant_fmu(plant, f"--map {args.map}: [plant] fmu", pmap.interface, need_binary=False)
    else:
        plant = None
    if args.controller:
        ctrl = input_file(args.controller, "--controller", "controller FMU")
    else:
        ctrl = default_path(2)
    if args.cell:
        _cell(args.cell)
    out = output_file(args.out, "--out", example="ChargingLoop.ssp")
    if plant is None:
        plant = Path(build.ensure_fmus()["2.0"])
    if not ctrl.is_file():
        ctrl = export_controller(ctrl)
    params = {"mode1": 1 if args.mode1 == "lq" else 2, "soc_r": args.soc_r}
    if args.c_rate is not None:
        params["c_rate"] = args.c_rate
    if args.cell:
        params["cell_file"] = str(Path(args.cell).resolve())
    elif pmap is not None:
        # a mapped plant is another cell: say that the controller is designed for ours
        from cosim.control import DEFAULT_MODEL

        print(f"cosim export-ssp: warning: --map {args.map} without --cell: the controller uses "
              f"the nominal cell ({DEFAULT_MODEL.cell.name}, {DEFAULT_MODEL.V_min}-"
              f"{DEFAULT_MODEL.V_max} V, {DEFAULT_MODEL.Q_C:.5g} C), not the plant's; give --cell "
              f"CELL.toml (e.g. from `cosim identify`)", file=sys.stderr)
    out = write_ssp(out, plant, ctrl, plant_map=pmap, soc0=args.soc0,
                    controller_parameters=params, step=args.step, stop_time=args.stop_time,
                    coolant=not args.no_coolant, ssp_version=args.ssp_version)
    print(out)
    return 0


def _cmd_run_ssp(args) -> int:
    import numpy as np

    from cosim.exchange.ssp import read_ssp, run_ssp, simulate_with_fmpy
    from cosim.exchange.ssp.run import variable_problem
    from cosim.master.observers import write_csv

    def note(msg):
        print(f"cosim run-ssp: {msg}", file=sys.stderr)

    # the archive, every option and the output path before the run
    input_file(args.archive, "ARCHIVE", "SSP archive")
    flat = read_ssp(args.archive, strict=args.strict)
    if args.t_end is not None and not args.t_end > flat.start_time:
        raise UsageError(f"--stop-time {args.t_end:g} is not after the start time "
                         f"{flat.start_time:g} s of {args.archive}")
    if args.t_end is None and flat.stop_time is None:
        raise UsageError(f"{args.archive} states no stop time (no DefaultExperiment stopTime): "
                         f"give --stop-time")
    if args.fmpy:
        for opt, given in (("--record", args.record), ("--jacobi", args.jacobi)):
            if given:
                raise UsageError(f"{opt} applies to this project's master, not to --fmpy")
        if not flat.version.startswith("1."):
            raise UsageError(f"--fmpy: fmpy's simulate_ssp reads SSP 1.x only and {args.archive} "
                             f"is SSP {flat.version}: run it without --fmpy, or write the loop as "
                             f"SSP 1.0 (cosim export-ssp --ssp-version 1.0)")
    for name in args.record or ():
        why = variable_problem(name, flat)
        if why is not None:
            raise UsageError(f"--record {name}: {why}")
    csv = output_file(args.csv, "--csv", example="result.csv") if args.csv else None
    for n in flat.notes:
        note(n)
    if args.fmpy:
        res = simulate_with_fmpy(args.archive, t_end=args.t_end, step=args.step)
        names = [n for n in res.dtype.names if n != "time"]
        sig, failed = res, False
    else:
        r = run_ssp(args.archive, t_end=args.t_end, step=args.step,
                    method="jacobi" if args.jacobi else "gauss-seidel", sampled=args.jacobi,
                    report=note, record=args.record or (), flat=flat)
        failed = r.error is not None
        if failed:
            note(f"the run failed: {r.error}")
        names, sig = [n for n in r.names if n != "time"], r.signals
    if csv is not None and len(sig):
        write_csv(csv, sig)  # also after a failure: what was recorded up to it
        print(csv)
    if len(sig):
        for n in names:
            x = np.asarray(sig[n], dtype=float)
            print(f"{n}: final {x[-1]:.6g}, min {x.min():.6g}, max {x.max():.6g}")
    return 1 if failed else 0


def _guard(fn):
    """Failures (a build, a simulation) exit 1 with one line; invalid input (a missing
    file, a bad map, SSP or FMU) is left to cosim.cli, which makes it one line and exit 2."""
    import functools

    @functools.wraps(fn)
    def run(args):
        from cosim.exchange.controller_fmu import ControllerBuildError
        from cosim.exchange.pfmu import BuildError
        from cosim.master import CosimError

        try:
            return fn(args)
        except FileNotFoundError as e:
            if e.filename is not None:
                raise
            raise UsageError(str(e)) from None
        except (BuildError, ControllerBuildError, CosimError) as e:
            print(f"cosim {args.command}: {e}", file=sys.stderr)
            return 1
    return run


def configure(sub) -> None:
    """Add the exchange subcommands to the ``cosim`` subparsers ``sub``."""
    p = sub.add_parser("check-plant", help="check a plant FMU against a port map (static checks "
                                           "+ open-loop sanity test)")
    p.add_argument("fmu", help="plant FMU (FMI 2.0/3.0, Co-Simulation or Model Exchange)")
    p.add_argument("--map", required=True, help="port-map TOML (see cosim/plant/portmap.py)")
    p.add_argument("--soc0", type=number(ge=0, le=1), default=0.5,
                   help="initial SOC of the test [1], 0..1 (default 0.5)")
    p.add_argument("--cell", help="cell TOML of the controller's model (default the nominal cell)")
    p.add_argument("--strict", action="store_true",
                   help="fmpy validation messages are FAILs (default: WARN)")
    p.set_defaults(func=_guard(_cmd_check_plant))
    p.epilog = ("exit status: 0 every check passed; 1 the plant failed a check of the open-loop "
                "test; 2 the FMU, the map or an option is unusable as given (also a map that "
                "does not fit the FMU: the FAIL lines name the variables)")

    p = sub.add_parser("identify", help="characterise a plant FMU with cell-lab tests in "
                                        "co-simulation and write the controller's cell file")
    p.add_argument("fmu", nargs="?", help="plant FMU (default: the map's [plant] fmu)")
    p.add_argument("--map", required=True, help="port-map TOML with a [limits] table")
    p.add_argument("--out", required=True, help="cell file to write (TOML, format of cosim/data/lfp_1p1ah.toml)")
    p.add_argument("--report", help="markdown report (default <out stem>_report.md; figures beside it)")
    p.add_argument("--limit", action="append", metavar="KEY=VALUE",
                   help="a rating for the cell file's [limits] (SI: V, A, K), overriding the map's; "
                        "repeatable, e.g. --limit V_min_V=2.5 --limit V_max_V=4.2 (default: the map's only)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_guard(_cmd_identify))

    p = sub.add_parser("export-controller", help="build the controller stack as a Co-Simulation "
                                                 "FMU (fmus/ChargeController.fmu)")
    p.add_argument("--fmi", choices=("2", "3", "both"), default="2", help="FMI version (default 2)")
    p.add_argument("--out", help="FMU path: a file ending in .fmu (with --fmi both: that file "
                                 "for FMI 2 and the same name with -fmi3 before .fmu for FMI 3), "
                                 "or a folder for the default names (default "
                                 "fmus/ChargeController.fmu, fmus/ChargeController-fmi3.fmu)")
    p.add_argument("--python", help="Python interpreter the FMU starts its worker with, with numpy "
                                    "and scipy (default: the one running this command)")
    p.set_defaults(func=_guard(_cmd_export_controller))

    p = sub.add_parser("export-foreign", help="build the foreign-plant FMUs of models/foreign/ into fmus/")
    p.add_argument("--only", choices=sorted(FOREIGN), help="build only this one (default all)")
    p.set_defaults(func=_guard(_cmd_export_foreign))

    p = sub.add_parser("export-ssp", help="write the closed loop (plant FMU + controller FMU) as "
                                          "an SSP archive (SSP 2.0, or 1.0 with --ssp-version)")
    p.add_argument("--plant", help="plant FMU (default fmus/Battery.fmu, or the map's [plant] fmu)")
    p.add_argument("--map", help="port map of a foreign plant (default: our plant, no map)")
    p.add_argument("--controller", help="controller FMU (default fmus/ChargeController.fmu, built if missing)")
    p.add_argument("--out", default="out/ChargingLoop.ssp", help="archive path (default out/ChargingLoop.ssp)")
    p.add_argument("--mode1", choices=("lq", "cccv"), default="lq", help="Mode 1 law (default lq)")
    p.add_argument("--soc0", type=number(ge=0, le=1), default=0.6, help="initial SOC [1], 0..1 (default 0.6)")
    p.add_argument("--soc-r", dest="soc_r", type=number(gt=0, le=1), default=0.98,
                   help="target SOC [1], 0 < soc_r <= 1 (default 0.98)")
    p.add_argument("--c-rate", dest="c_rate", type=number(gt=0, le=10),
                   help="CCCV constant-current rate in C, with --mode1 cccv (default: the "
                        "controller FMU's start value, 1C)")
    p.add_argument("--cell", help="cell TOML of the controller's model, a controller parameter "
                                  "(default the nominal cell; with --map a warning says so)")
    p.add_argument("--step", type=number(gt=0, le=3600, unit="s"), default=1.0,
                   help="communication step [s], 0 < step <= 3600 (default 1)")
    p.add_argument("--stop-time", dest="stop_time", type=number(gt=0, unit="s"), default=2000.0,
                   help="stop time [s], > 0 (default 2000)")
    p.add_argument("--ssp-version", dest="ssp_version", choices=("2.0", "1.0"), default="2.0",
                   help="SSP version written (default 2.0); the SSD is validated against its schema")
    p.add_argument("--no-coolant", action="store_true",
                   help="leave the plant's cooling input unconnected (for fmpy's simulate_ssp)")
    p.set_defaults(func=_guard(_cmd_export_ssp))

    p = sub.add_parser("run-ssp", help="run an SSP archive with this project's master (or fmpy's)")
    p.add_argument("archive", help="SSP archive (.ssp): one written by cosim export-ssp or another tool's")
    p.add_argument("--stop-time", "--t-end", dest="t_end", type=number(unit="s"),
                   help="stop time [s], after the start time (default: the DefaultExperiment's)")
    p.add_argument("--step", type=number(gt=0, unit="s"),
                   help="communication step [s], > 0 (default: the step the SSD suggests, else 1)")
    p.add_argument("--record", action="append", metavar="NAME",
                   help="also record this FMU variable (hierarchical name, repeatable; default: connectors only)")
    p.add_argument("--jacobi", action="store_true", help="Jacobi master, all FMUs sampled")
    p.add_argument("--fmpy", action="store_true", help="run with fmpy.ssp.simulation.simulate_ssp")
    p.add_argument("--csv", help="write the signals to this CSV file (default: none written)")
    p.add_argument("--strict", action="store_true",
                   help="refuse FMUs whose model description fails fmpy's semantic checks "
                        "(default: a warning, and the FMU runs as FmuBlock runs it)")
    p.set_defaults(func=_guard(_cmd_run_ssp))
