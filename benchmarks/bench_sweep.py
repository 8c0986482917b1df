"""Benchmark of sweeps (issue 7).

``run(print_fn=print) -> dict`` prints ``name: value unit`` lines and returns the values.

* ``sweep_speedup_2_workers``: wall time of one sweep of :data:`N_CHARGE` charging
  co-simulations (:func:`cosim.sweep.runs.charge_run`: plant FMU + charge-controller
  stack, CC-CV 0.5C from SOC 0.2, perturbed cell, sensor noise) on 1 local worker
  process divided by the wall time on 2, on warm worker pools (processes started and
  imports done before the clock starts: the throughput of a long sweep); runs, per-run
  record files and summary.csv (no figure). ``sweep_speedup_2_workers_cold`` is the
  same end to end, as a user sees a first sweep: worker start (spawn + imports, paid
  in parallel) included. The results of all sweeps are checked to be identical.
* ``sweep_worker_start_s``: the first run of a worker minus a typical run (the imports of
  a fresh worker process).
* ``sweep_overhead_{local,dask}_ms_per_run``: marginal cost of one more run of a run
  function that does nothing (:func:`cosim.sweep.runs.probe_run`) through the whole
  path - submit, send, execute, return, write the record - on 2 local worker processes
  and on a ``dask.distributed.LocalCluster`` of 2 single-threaded worker processes:
  (T(N2) - T(N1)) / (N2 - N1), so that pool and cluster start cancel out.
* ``sweep_dask_cluster_start_s``: starting that LocalCluster.

The machine may be shared: wall-clock numbers include whatever else runs on it;
``sweep_load_average_1min`` (before the benchmark) and ``sweep_cpu_per_wall_{1_worker,
2_workers}`` (CPU seconds the runs got per wall second of their runs, times the number
of workers: 1.0 resp. 2.0 = free cores; 2 workers at 1.0 shared one core) say how much.
"""
from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from pathlib import Path

N_CHARGE = 128
N1, N2 = 40, 440


def _charge_sweep(fmu: bytes, n: int = N_CHARGE, seed: int = 2024):
    from cosim.sweep import Normal, Seed, Sweep, Uniform

    return Sweep("cosim.sweep.runs:charge_run",
                 {"c_rate": 0.5, "soc0": 0.2, "R0_scale": Uniform(0.9, 1.1),
                  "capacity_scale": Normal(1.0, 0.02, low=0.95, high=1.05), "noise_seed": Seed()},
                 seed=seed, n=n, fmus={"Battery.fmu": fmu}, name="bench-charge")


def _warm_pool_time(sweep, fmu: bytes, out: Path, workers: int):
    """Wall time of ``sweep`` on a pool whose workers have already run a charge."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        _timed(_charge_sweep(fmu, n=4 * workers, seed=7), out / "warmup", pool)
        return _timed(sweep, out / "run", pool)


def _timed(sweep, out, executor=None, **kw):
    t0 = time.perf_counter()
    res = sweep.run(out, executor, progress=False, plots=False, rerun=True, **kw)
    return time.perf_counter() - t0, res


def _probe_sweep(n: int):
    from cosim.sweep import Sweep

    return Sweep("cosim.sweep.runs:probe_run", {"x": [float(i) for i in range(n)]}, seed=1,
                 name=f"bench-probe-{n}")


def run(print_fn=print) -> dict:
    from cosim import build

    fmu = Path(build.ensure_fmus()["2.0"]).read_bytes()
    out: dict = {"sweep_load_average_1min": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        tmp = Path(tmp)
        sweep = _charge_sweep(fmu)
        t1, r1 = _timed(sweep, tmp / "w1", workers=1)
        t2, r2 = _timed(sweep, tmp / "w2", workers=2)
        tw1, rw1 = _warm_pool_time(sweep, fmu, tmp / "warm1", 1)
        tw2, rw2 = _warm_pool_time(sweep, fmu, tmp / "warm2", 2)
        ref = {k: json.dumps(v, sort_keys=True) for k, v in r1.results().items()}
        same = all({k: json.dumps(v, sort_keys=True) for k, v in r.results().items()} == ref
                   for r in (r2, rw1, rw2))
        if not same or len(r1.ok) != N_CHARGE:
            raise RuntimeError(f"bench_sweep: 1- and 2-worker sweeps differ or failed "
                               f"({len(r1.ok)}/{len(r2.ok)} ok of {N_CHARGE})")
        walls = sorted(r["wall_time_s"] for r in r1.records)
        typical = statistics.median(walls)
        first = max(walls)
        out["sweep_charge_run_s"] = typical
        out["sweep_wall_1_worker_s"] = t1
        out["sweep_wall_2_workers_s"] = t2
        out["sweep_wall_1_worker_warm_s"] = tw1
        out["sweep_wall_2_workers_warm_s"] = tw2
        out["sweep_speedup_2_workers"] = tw1 / tw2
        out["sweep_speedup_2_workers_cold"] = t1 / t2
        out["sweep_worker_start_s"] = first - typical
        for w, r in ((1, r1), (2, r2)):
            cpu = sum(x["cpu_time_s"] for x in r.records)
            wall = sum(x["wall_time_s"] for x in r.records)
            out[f"sweep_cpu_per_wall_{w}_worker{'s' if w > 1 else ''}"] = w * cpu / wall

        ta, _ = _timed(_probe_sweep(N1), tmp / "pa", workers=2)
        tb, _ = _timed(_probe_sweep(N2), tmp / "pb", workers=2)
        out["sweep_overhead_local_ms_per_run"] = (tb - ta) / (N2 - N1) * 1e3

        try:
            from distributed import Client, LocalCluster
        except ImportError:
            out["sweep_dask_cluster_start_s"] = float("nan")
            out["sweep_overhead_dask_ms_per_run"] = float("nan")
        else:
            import logging

            quiet = logging.getLogger("distributed")
            level = quiet.level
            quiet.setLevel(logging.ERROR)
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40)
            client = Client(cluster)
            client.run(os.getpid)  # workers up and answering
            out["sweep_dask_cluster_start_s"] = time.perf_counter() - t0
            try:
                _timed(_probe_sweep(8), tmp / "dw", client)  # warm: imports on the workers
                ta, _ = _timed(_probe_sweep(N1), tmp / "da", client)
                tb, _ = _timed(_probe_sweep(N2), tmp / "db", client)
                out["sweep_overhead_dask_ms_per_run"] = (tb - ta) / (N2 - N1) * 1e3
            finally:
                client.close()
                cluster.close()
                quiet.setLevel(level)

    units = {"sweep_speedup_2_workers": "x", "sweep_speedup_2_workers_cold": "x", "sweep_overhead_local_ms_per_run": "ms",
             "sweep_overhead_dask_ms_per_run": "ms", "sweep_load_average_1min": "",
             "sweep_cpu_per_wall_1_worker": "", "sweep_cpu_per_wall_2_workers": ""}
    for k, v in out.items():
        unit = units.get(k, "s")
        print_fn(f"{k}: {v:.3f} {unit}".rstrip())
    print_fn(f"sweep_charge_runs: {N_CHARGE} runs")
    return out


if __name__ == "__main__":
    run()
