"""Subcommands of ``cosim`` for exchange with other tools (issue 6).

* ``cosim check-plant FMU --map MAP.toml [--soc0 0.5] [--cell CELL.toml] [--strict]``
* ``cosim identify FMU --map MAP.toml --out CELL.toml [--report R.md] [--limit KEY=VALUE]``
* ``cosim export-controller [--fmi 2|3|both] [--out PATH] [--python INTERPRETER]``
* ``cosim export-ssp [--plant FMU [--map MAP]] [--controller FMU] [--out loop.ssp]
  [--ssp-version 2.0|1.0] ...``
* ``cosim run-ssp ARCHIVE [--stop-time S] [--step S] [--jacobi] [--fmpy] [--csv OUT]``
* ``cosim export-foreign [--only NAME]``: build the foreign-plant FMUs of
  ``models/foreign/`` into ``fmus/`` (:func:`cosim.resources.fmus_dir`; pythonfmu slaves,
  which need the extra ``export``; the C plant with the system C compiler).

Exit codes: 0 success, 1 a failed check or build, 2 bad arguments.
"""
from __future__ import annotations

import sys
from pathlib import Path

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
    from cosim.cell import load_cell
    from cosim.control import CellModel
    return CellModel(load_cell(cell))


def _cmd_check_plant(args) -> int:
    from cosim.exchange.check_plant import check_plant

    rep = check_plant(args.fmu, args.map, soc0=args.soc0, model=_controller_model(args.cell),
                      strict=args.strict, cell_file=args.cell)
    print(rep.text())
    return 0 if rep.ok else 1


def _parse_limits(items) -> dict:
    from cosim.exchange.portmap import LIMIT_KEYS, PortMapError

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
    from cosim.exchange.identify import IdentificationError, identify

    try:
        ident = identify(args.fmu, args.map, args.out, limits=_parse_limits(args.limit),
                         report=args.report, verbose=not args.quiet)
    except IdentificationError as e:
        print(f"cosim identify: {e}", file=sys.stderr)
        return 1
    for w in ident.warnings:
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


def _cmd_export_controller(args) -> int:
    from cosim.exchange.controller_fmu import export_controller

    versions = {"2": [2], "3": [3], "both": [2, 3]}[args.fmi]
    for v in versions:
        dest = args.out if (args.out and len(versions) == 1) else None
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
    from cosim.exchange.controller_fmu import export_controller
    from cosim.exchange.portmap import PlantMap
    from cosim.exchange.ssp import write_ssp

    pmap = PlantMap.load(args.map) if args.map else None
    if args.plant:
        plant = Path(args.plant)
    elif pmap is not None:
        plant = pmap.fmu_path()
    else:
        plant = Path(build.ensure_fmus()["2.0"])
    from cosim.exchange.controller_fmu import default_path

    ctrl = Path(args.controller) if args.controller else default_path(2)
    if not ctrl.is_file():
        if args.controller:
            print(f"cosim export-ssp: no controller FMU at {ctrl}", file=sys.stderr)
            return 2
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
    out = write_ssp(args.out, plant, ctrl, plant_map=pmap, soc0=args.soc0,
                    controller_parameters=params, step=args.step, stop_time=args.stop_time,
                    coolant=not args.no_coolant, ssp_version=args.ssp_version)
    print(out)
    return 0


def _cmd_run_ssp(args) -> int:
    import numpy as np

    from cosim.exchange.ssp import run_ssp, simulate_with_fmpy
    from cosim.recorder import write_csv

    def note(msg):
        print(f"cosim run-ssp: {msg}", file=sys.stderr)

    if args.fmpy:
        res = simulate_with_fmpy(args.archive, t_end=args.t_end, step=args.step)
        names = [n for n in res.dtype.names if n != "time"]
        sig = res
    else:
        r = run_ssp(args.archive, t_end=args.t_end, step=args.step,
                    method="jacobi" if args.jacobi else "gauss-seidel", sampled=args.jacobi,
                    report=note, record=args.record or ())
        for n in r.flat.notes:
            note(n)
        if r.error is not None:
            note(f"the run failed: {r.error}")
        names, sig = [n for n in r.names if n != "time"], r.signals
    if args.csv:
        write_csv(args.csv, sig)
        print(args.csv)
    for n in names:
        x = np.asarray(sig[n], dtype=float)
        print(f"{n}: final {x[-1]:.6g}, min {x.min():.6g}, max {x.max():.6g}")
    return 0


def _guard(fn):
    """Errors with a clear message (file, key, variable) exit 1 without a traceback."""
    import functools

    @functools.wraps(fn)
    def run(args):
        from cosim.exchange.controller_fmu import ControllerBuildError
        from cosim.exchange.pfmu import BuildError
        from cosim.exchange.portmap import PortMapError
        from cosim.exchange.ssp import SspError
        from cosim.master import CosimError

        try:
            return fn(args)
        except (PortMapError, SspError, BuildError, ControllerBuildError, CosimError,
                FileNotFoundError) as e:
            print(f"cosim {args.command}: {e}", file=sys.stderr)
            return 1
    return run


def configure(sub) -> None:
    """Add the exchange subcommands to the ``cosim`` subparsers ``sub``."""
    p = sub.add_parser("check-plant", help="check a plant FMU against a port map (static checks "
                                           "+ open-loop sanity test)")
    p.add_argument("fmu", help="plant FMU (FMI 2.0/3.0, Co-Simulation or Model Exchange)")
    p.add_argument("--map", required=True, help="port-map TOML (see cosim/exchange/portmap.py)")
    p.add_argument("--soc0", type=float, default=0.5, help="initial SOC of the test [1] (default 0.5)")
    p.add_argument("--cell", help="cell TOML of the controller's model (default the nominal cell)")
    p.add_argument("--strict", action="store_true",
                   help="fmpy validation messages are FAILs (default: WARN)")
    p.set_defaults(func=_guard(_cmd_check_plant))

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
    p.add_argument("--out", help="FMU path (default fmus/ChargeController[-fmi3].fmu)")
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
    p.add_argument("--soc0", type=float, default=0.6, help="initial SOC [1] (default 0.6)")
    p.add_argument("--soc-r", dest="soc_r", type=float, default=0.98, help="target SOC [1] (default 0.98)")
    p.add_argument("--c-rate", dest="c_rate", type=float,
                   help="CCCV constant-current rate in C, with --mode1 cccv (default: the "
                        "controller FMU's start value, 1C)")
    p.add_argument("--cell", help="cell TOML of the controller's model, a controller parameter "
                                  "(default the nominal cell; with --map a warning says so)")
    p.add_argument("--step", type=float, default=1.0, help="communication step [s] (default 1)")
    p.add_argument("--stop-time", dest="stop_time", type=float, default=2000.0, help="stop time [s] (default 2000)")
    p.add_argument("--ssp-version", dest="ssp_version", choices=("2.0", "1.0"), default="2.0",
                   help="SSP version written (default 2.0); the SSD is validated against its schema")
    p.add_argument("--no-coolant", action="store_true",
                   help="leave the plant's cooling input unconnected (for fmpy's simulate_ssp)")
    p.set_defaults(func=_guard(_cmd_export_ssp))

    p = sub.add_parser("run-ssp", help="run an SSP archive with this project's master (or fmpy's)")
    p.add_argument("archive", help="SSP archive (.ssp): one written by cosim export-ssp or another tool's")
    p.add_argument("--stop-time", "--t-end", dest="t_end", type=float,
                   help="stop time [s] (default: the DefaultExperiment's)")
    p.add_argument("--step", type=float,
                   help="communication step [s] (default: the step the SSD suggests, else 1)")
    p.add_argument("--record", action="append", metavar="NAME",
                   help="also record this FMU variable (hierarchical name, repeatable; default: connectors only)")
    p.add_argument("--jacobi", action="store_true", help="Jacobi master, all FMUs sampled")
    p.add_argument("--fmpy", action="store_true", help="run with fmpy.ssp.simulation.simulate_ssp")
    p.add_argument("--csv", help="write the signals to this CSV file (default: none written)")
    p.set_defaults(func=_guard(_cmd_run_ssp))
