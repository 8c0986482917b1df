"""Many runs: parameter sweeps and Monte-Carlo studies, local processes or a Dask cluster.

Python API::

    from cosim.sweep import Sweep, Uniform, Seed, project_fmus

    sweep = Sweep("cosim.sweep.runs:charge_run",
                  {"c_rate": [1.0, 2.0],                    # grid axis
                   "R0_scale": Uniform(0.9, 1.1),          # random, n draws per grid point
                   "noise_seed": Seed(),
                   "soc0": 0.6},                            # constant
                  seed=1, n=50, fmus=project_fmus())
    res = sweep.run("out/sweeps/charge")                   # local processes, one per core
    res = sweep.run("out/sweeps/charge", executor="tcp://host:8786")   # a Dask cluster
    res.table, res.failed, res.column("T_max_K")

Command line: ``cosim sweep SPEC.toml [--out DIR] [--workers N] [--scheduler ADDR]`` with
a TOML spec (:mod:`cosim.sweep.spec`).

Each run is independent and deterministic for its parameters and its seed; results are
written per run as they finish (``out/runs/<run_id>.json``), a rerun skips finished runs,
a failing run is recorded with its error; ``summary.csv`` and ``distributions.png`` are
written at the end. Modules: :mod:`~cosim.sweep.space` (parameters, sampling, run ids),
:mod:`~cosim.sweep.engine` (executors, records, resume), :mod:`~cosim.sweep.spec` (TOML),
:mod:`~cosim.sweep.runs` (ready-made run functions), :mod:`~cosim.sweep.report` (figure).
"""
from .space import (Choice, Distribution, IntUniform, LogUniform, Normal, RunSpec, Seed,
                    Space, Uniform, run_id_of)
from .engine import (RunContext, Sweep, SweepError, SweepResult, fmu_digest, load_records,
                     project_fmus)
from .spec import SpecError, load_spec

__all__ = [
    "Sweep", "SweepResult", "SweepError", "RunContext", "Space", "RunSpec", "Distribution",
    "Uniform", "LogUniform", "Normal", "IntUniform", "Choice", "Seed", "run_id_of",
    "project_fmus", "fmu_digest", "load_records", "load_spec", "SpecError",
]
