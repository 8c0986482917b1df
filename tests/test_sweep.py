"""Sweeps (issue 7): sampling and run ids, specs, local processes vs a Dask LocalCluster,
resume after an interruption, failing and crashing runs, the CLI.

The co-simulation runs are real: :func:`cosim.sweep.runs.charge_run` (plant FMU +
charge-controller stack with noisy sensors) on short charges (about 0.05 s each).
"""
from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.sweep import (Choice, IntUniform, LogUniform, Normal, RunContext, Seed, Space,
                         SpecError, Sweep, SweepError, Uniform, fmu_digest, load_spec,
                         run_id_of)
from cosim.sweep.runs import charge_run, probe_run

CHARGE = "cosim.sweep.runs:charge_run"
PROBE = "cosim.sweep.runs:probe_run"


def read_rows(path):
    """The rows of a summary.csv (the file closed again)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _canon(result: dict) -> str:
    """Exact text of a result (floats as shortest repr, NaN as NaN)."""
    return json.dumps(result, sort_keys=True)


def _by_id(res) -> dict[str, str]:
    return {r["run_id"]: (r["status"], _canon(r["result"]) if r["result"] else r["error"])
            for r in res.records}


@pytest.fixture(scope="module")
def fmu_bytes(battery_fmu):
    return Path(battery_fmu).read_bytes()


def _charge_sweep(fmus, n=2):
    """4 short charges (2 grid points x 2 samples) with a perturbed cell and noise, plus an
    injected failure: soc0 = 1.2 makes the plant FMU refuse to initialise."""
    space = {"soc0": [0.8, 1.2, 0.85], "c_rate": 2.0, "R0_scale": Uniform(0.9, 1.1),
             "capacity_scale": Normal(1.0, 0.03, low=0.9, high=1.1), "noise_seed": Seed()}
    return Sweep(CHARGE, space, seed=7, n=n, fmus=fmus, name="charge-test")


# ---- space, ids, seeds -----------------------------------------------------------------
def test_grid_times_samples_and_stable_ids():
    sp = {"a": [1, 2, 3], "b": ["x", "y"], "u": Uniform(0.0, 1.0), "k": 5}
    runs = Sweep(PROBE, sp, seed=3, n=4).runs
    assert len(runs) == 3 * 2 * 4
    assert [r.index for r in runs] == list(range(24))
    assert len({r.run_id for r in runs}) == 24
    # sample j sees the same draws at every grid point (common random numbers)
    for j in range(4):
        us = {r.params["u"] for r in runs if r.sample == j}
        assert len(us) == 1
    # ids: independent of the order of the space's keys; change with the seed/values
    again = Sweep(PROBE, {"k": 5, "u": Uniform(0.0, 1.0), "b": ["x", "y"], "a": [1, 2, 3]},
                  seed=3, n=4).runs
    assert {r.run_id for r in runs} == {r.run_id for r in again}
    other_seed = Sweep(PROBE, sp, seed=4, n=4).runs
    assert not ({r.run_id for r in runs} & {r.run_id for r in other_seed})
    # more samples keep the earlier runs (ids and draws); another grid value only adds
    more = Sweep(PROBE, sp, seed=3, n=6).runs
    assert {r.run_id for r in runs} < {r.run_id for r in more}
    wider = Sweep(PROBE, {**sp, "a": [1, 2, 3, 4]}, seed=3, n=4).runs
    assert {r.run_id for r in runs} < {r.run_id for r in wider}
    # a changed distribution changes the ids of the runs that use it
    moved = Sweep(PROBE, {**sp, "u": Uniform(0.0, 2.0)}, seed=3, n=4).runs
    assert not ({r.run_id for r in runs} & {r.run_id for r in moved})
    # the id is the documented hash
    r0 = runs[0]
    assert r0.run_id == run_id_of(PROBE, 3, r0.params, 0)
    assert runs[1].run_id == run_id_of(PROBE, 3, runs[1].params, 1)


def test_draws_per_parameter_do_not_depend_on_the_rest():
    a = Space({"u": Uniform(0.0, 1.0)}, n=5)
    b = Space({"u": Uniform(0.0, 1.0), "v": Normal(0.0, 1.0), "g": [1, 2]}, n=5)
    assert [a.draws(11, j)["u"] for j in range(5)] == [b.draws(11, j)["u"] for j in range(5)]
    assert a.draws(11, 0)["u"] != a.draws(12, 0)["u"]


def test_distributions_stay_in_their_support():
    rng = np.random.default_rng(0)
    u = [Uniform(2.0, 3.0).sample(rng) for _ in range(2000)]
    assert 2.0 <= min(u) and max(u) < 3.0
    assert abs(np.mean(u) - 2.5) < 0.03
    lu = np.array([LogUniform(1e-3, 1e1).sample(rng) for _ in range(2000)])
    assert lu.min() >= 1e-3 and lu.max() < 1e1
    assert abs(np.mean(np.log10(lu)) - (-1.0)) < 0.1  # uniform in the exponent
    nt = [Normal(1.0, 0.5, low=0.8, high=1.1).sample(rng) for _ in range(2000)]
    assert 0.8 <= min(nt) and max(nt) <= 1.1
    iu = [IntUniform(3, 5).sample(rng) for _ in range(300)]
    assert set(iu) == {3, 4, 5}
    ch = [Choice(["a", "b"], p=[0.9, 0.1]).sample(rng) for _ in range(2000)]
    assert 0.85 < ch.count("a") / 2000 < 0.95
    s = [Seed().sample(rng) for _ in range(100)]
    assert all(isinstance(x, int) and 0 <= x < 2 ** 31 for x in s) and len(set(s)) == 100


@pytest.mark.parametrize("space, n, message", [
    ({"a": []}, None, "grid axis 'a' has no values"),
    ({"a": [1, 1]}, None, "repeats a value"),
    ({"a": [[1, 2]]}, None, "values must be numbers, strings or booleans"),
    ({"a": float("nan")}, None, "must be finite"),
    ({"u": Uniform(0, 1)}, None, "need a number of samples n"),
    ({"a": [1]}, 0, "positive integer"),
])
def test_space_validation(space, n, message):
    with pytest.raises((TypeError, ValueError), match=message):
        Space(space, n)


def test_run_function_must_be_importable():
    with pytest.raises(SweepError, match="lambdas and nested functions"):
        Sweep(lambda p, c: {}, {"a": [1]})

    def local(p, c):
        return {}

    with pytest.raises(SweepError, match="lambdas and nested functions"):
        Sweep(local, {"a": [1]})
    with pytest.raises(SweepError, match="has no 'nope'"):
        Sweep("cosim.sweep.runs:nope", {"a": [1]})
    assert Sweep(probe_run, {"a": [1]}).function == PROBE


def test_run_context_seed_depends_on_run_id_and_sweep_seed_only():
    a = RunContext("00000000000000ff", 0, 0, 5)
    b = RunContext("00000000000000ff", 9, 3, 5)  # other position, same run
    c = RunContext("00000000000000fe", 0, 0, 5)
    assert a.rng().standard_normal() == b.rng().standard_normal()
    assert a.rng().standard_normal() != c.rng().standard_normal()
    assert a.rng(1).standard_normal() != a.rng(2).standard_normal()
    assert a.seed_int(0) == b.seed_int(0) != a.seed_int(1)


def test_fmu_digest_ignores_zip_timestamps(battery_fmu, tmp_path):
    data = Path(battery_fmu).read_bytes()

    def rezip(date_time, change=None):
        src = zipfile.ZipFile(io.BytesIO(data))
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for name in src.namelist():
                body = src.read(name)
                if name == change:
                    body += b" "
                z.writestr(zipfile.ZipInfo(name, date_time), body)
        return buf.getvalue()

    a, b = rezip((2001, 1, 1, 0, 0, 0)), rezip((2024, 6, 30, 12, 0, 0))
    assert a != b
    assert fmu_digest(a) == fmu_digest(b) == fmu_digest(data)
    assert fmu_digest(rezip((2001, 1, 1, 0, 0, 0), change="modelDescription.xml")) != fmu_digest(a)


# ---- specs -----------------------------------------------------------------------------
SPEC = """
[sweep]
function = "cosim.sweep.runs:charge_run"
name = "spec-demo"
seed = 4
samples = 3
out = "result"
workers = 2

[fixed]
soc0 = 0.85

[grid]
c_rate = [1.0, 2.0]

[random]
R0_scale = {dist = "uniform", low = 0.9, high = 1.1}
T_ambient_K = {dist = "choice", values = [288.15, 298.15]}
noise_seed = {dist = "seed"}
"""


def test_spec_builds_the_same_sweep_as_the_api(tmp_path, battery_fmu):
    path = tmp_path / "s.toml"
    path.write_text(SPEC + f'\n[fmus]\n"Battery.fmu" = "{battery_fmu}"\n')
    spec = load_spec(path)
    api = Sweep(charge_run, {"soc0": 0.85, "c_rate": [1.0, 2.0], "R0_scale": Uniform(0.9, 1.1),
                             "T_ambient_K": Choice([288.15, 298.15]), "noise_seed": Seed()},
                seed=4, n=3)
    assert [(r.run_id, r.params) for r in spec.sweep.runs] == [(r.run_id, r.params) for r in api.runs]
    assert spec.out == tmp_path / "result" and spec.workers == 2 and spec.scheduler is None
    assert spec.sweep.name == "spec-demo" and len(spec.sweep) == 6


@pytest.mark.parametrize("edit, message", [
    (("samples = 3", "sample = 3"), r"\[sweep\] unknown key\(s\) \['sample'\]; allowed: function, name"),
    (("seed = 4", 'seed = "4"'), r"\[sweep\] seed must be an integer, got '4'"),
    (("samples = 3", ""), r"\[sweep\] samples is required with \[random\]"),
    (('dist = "uniform"', 'dist = "uni"'), r"unknown dist 'uni'; allowed: uniform, loguniform, normal"),
    (("low = 0.9, high", "lo = 0.9, high"), r"R0_scale: dist 'uniform' does not take \['lo'\]; its keys: low, high"),
    (("c_rate = [1.0, 2.0]", "c_rate = 1.0"), r"\[grid\] c_rate must be a non-empty array"),
    (("[fixed]\nsoc0 = 0.85", "[fixed]\nc_rate = 0.85"), r"'c_rate' is in both \[fixed\] and \[grid\]"),
    (("[grid]", "[grids]"), r"unknown table\(s\) \['grids'\]; allowed: \[sweep\], \[fmus\]"),
    (("charge_run", "charge_runs"), r"\[sweep\] function: .*has no 'charge_runs'"),
    (("workers = 2", 'workers = 2\nscheduler = "tcp://x:1"'), "workers .* or scheduler .*, not both"),
])
def test_spec_errors_name_file_key_and_allowed_values(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    old, new = edit
    assert old in SPEC
    path.write_text(SPEC.replace(old, new) + '\n[fmus]\n')
    with pytest.raises(SpecError, match=message) as e:
        load_spec(path)
    assert str(e.value).startswith(str(path) + ": ")


# ---- executors -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_result(tmp_path_factory, fmu_bytes):
    out = tmp_path_factory.mktemp("local")
    return _charge_sweep({"Battery.fmu": fmu_bytes}).run(out, workers=2, progress=False)


def test_local_processes_run_the_sweep_and_record_the_injected_failure(local_result):
    res = local_result
    assert res.executor == "local" and res.n_executed == 6 and res.n_skipped == 0
    assert len(res.ok) == 4 and len(res.failed) == 2
    for r in res.failed:
        assert r["params"]["soc0"] == 1.2
        assert r["error"].startswith("FmuError: block 'plant': fmi2ExitInitializationMode returned Error")
        assert "SOC = 1.200000 at t = 0 s left [0, 1]" in r["error"]
        assert "the cell is over-charged" in r["error"]
        assert "Traceback" in r["traceback"] and "charge_run" in r["traceback"]
        assert any("over-charged" in line for line in r["log"])  # the FMU's log message
    for r in res.ok:
        assert r["pid"] != os.getpid()  # ran in worker processes
        out = r["result"]
        assert out["charged"] and out["stop"] == "charged"
        assert r["params"]["soc0"] + 0.05 < out["SOC_final"] < 1.0  # charged...
        assert out["V_t_max_V"] < 3.6 + 5e-3  # ...within the charger's voltage limit
        assert out["T_max_K"] > 298.15 and out["f_hat_max_W"] < 2.0 and not out["detected"]
    # the random draws differ between samples, the noise seeds too
    assert len({r["params"]["R0_scale"] for r in res.records}) == 2
    # per-run files, written atomically (no temporary file left)
    files = sorted(p.name for p in (res.out_dir / "runs").iterdir())
    assert files == sorted(f"{r.run_id}.json" for r in res.sweep.runs)


def test_summary_csv_is_exact(local_result):
    res = local_result
    rows = read_rows(res.summary_csv)
    assert [row["run_id"] for row in rows] == [r.run_id for r in res.sweep.runs]
    for row, rec in zip(rows, res.records):
        assert row["status"] == rec["status"]
        assert float(row["R0_scale"]) == rec["params"]["R0_scale"]
        if rec["status"] == "ok":
            assert float(row["T_max_K"]) == rec["result"]["T_max_K"]
            assert float(row["charge_time_s"]) == rec["result"]["charge_time_s"]
            assert row["charged"] == "true" and row["error"] == ""
        else:
            assert row["T_max_K"] == "" and "over-charged" in row["error"]
    assert res.column("T_max_K").shape == (4,)
    assert res.plot is not None and res.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_serial_gives_the_same_results(local_result, tmp_path, fmu_bytes):
    res = _charge_sweep({"Battery.fmu": fmu_bytes}).run(tmp_path, "serial", progress=False,
                                                        plots=False)
    assert _by_id(res) == _by_id(local_result)


def _need_distributed():
    try:
        import importlib

        importlib.import_module("distributed")
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail("CI must install the dask extra: pip install -e '.[test,dask]'")
        pytest.skip("dask[distributed] is not installed (optional extra 'dask')")


@pytest.fixture(scope="module")
def dask_cluster():
    _need_distributed()
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    yield cluster
    cluster.close()


def test_dask_local_cluster_gives_identical_results(dask_cluster, local_result, tmp_path,
                                                    fmu_bytes):
    from distributed import Client

    with Client(dask_cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        # the FMU travels as bytes only: no path of this process is given
        res = _charge_sweep({"Battery.fmu": fmu_bytes}).run(tmp_path / "client", client,
                                                            progress=False, plots=False)
        assert client.status == "running"  # a client we pass is left open
    assert res.executor == "dask"
    assert _by_id(res) == _by_id(local_result)  # bitwise: shortest-repr floats equal
    assert {r["pid"] for r in res.ok} <= worker_pids
    with Client(dask_cluster) as client:
        probe = Sweep(PROBE, {"x": [1.0, 2.0, 3.0, 4.0], "fmu": "Battery.fmu"},
                      fmus={"Battery.fmu": fmu_bytes}).run(tmp_path / "probe", client,
                                                           progress=False, plots=False)
    assert len(probe.ok) == 4
    for r in probe.ok:  # written from the bytes into each worker's own temporary folder
        assert r["result"]["fmu_bytes"] == len(fmu_bytes)
        assert f"cosim-sweep-{r['pid']}-" in r["result"]["fmu_path"]
    # a scheduler address: the sweep opens (and closes) its own client
    res2 = _charge_sweep({"Battery.fmu": fmu_bytes}).run(
        tmp_path / "address", dask_cluster.scheduler_address, progress=False, plots=False)
    assert _by_id(res2) == _by_id(local_result)


# ---- resume, failures ------------------------------------------------------------------
def test_resume_skips_finished_runs(local_result, tmp_path, fmu_bytes):
    import shutil

    out = tmp_path / "resume"
    shutil.copytree(local_result.out_dir, out)
    runs = local_result.sweep.runs
    ok_ids = [r["run_id"] for r in local_result.ok]
    # an interrupted sweep: two finished runs never got their file
    for rid in ok_ids[:2]:
        (out / "runs" / f"{rid}.json").unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    sweep = _charge_sweep({"Battery.fmu": fmu_bytes})
    res = sweep.run(out, workers=2, progress=False, plots=False, retry_failed=False)
    assert res.n_skipped == 4 and res.n_executed == 2  # 2 ok + 2 failed kept
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir() if p.name in kept} == kept
    assert _by_id(res) == _by_id(local_result)
    # again: nothing to do (failed runs kept); then retry the failed ones only
    again = sweep.run(out, progress=False, plots=False, retry_failed=False)
    assert (again.n_skipped, again.n_executed) == (6, 0)
    retried = sweep.run(out, workers=1, progress=False, plots=False)
    assert (retried.n_skipped, retried.n_executed) == (4, 2)
    assert len(retried.failed) == 2
    # more samples: the 6 earlier runs are kept, only the new grid points x samples run
    more = _charge_sweep({"Battery.fmu": fmu_bytes}, n=3)
    res3 = more.run(out, "serial", progress=False, plots=False, retry_failed=False)
    assert (res3.n_skipped, res3.n_executed) == (6, 3) and len(res3.records) == len(runs) + 3
    # a changed FMU invalidates the finished runs (content digest, not the path)
    data = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(fmu_bytes)) as src, zipfile.ZipFile(data, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, src.read(name) + (b"\n" if name == "modelDescription.xml" else b""))
    changed = _charge_sweep({"Battery.fmu": data.getvalue()}).run(
        out, "serial", progress=False, plots=False, retry_failed=False)
    assert (changed.n_skipped, changed.n_executed) == (0, 6)


def test_crashing_worker_is_recorded_and_the_rest_complete(tmp_path):
    sweep = Sweep(PROBE, {"x": [1.0, 2.0, 3.0, 4.0, 5.0], "crash": [False, True]}, seed=2)
    res = sweep.run(tmp_path, workers=2, progress=False, plots=False)
    assert len(res.records) == 10 and res.complete
    assert len(res.ok) == 5 and all(r["result"]["y"] == 2 * r["params"]["x"] for r in res.ok)
    assert [r["params"]["crash"] for r in res.failed] == [True] * 5
    assert all(r["error"].startswith("WorkerDied: the worker process died during this run")
               for r in res.failed)


def test_exception_and_bad_result_are_recorded(tmp_path):
    res = Sweep(PROBE, {"fail": ["", "boom 42"], "x": 1.5}, seed=0).run(
        tmp_path, "serial", progress=False, plots=False)
    ok, bad = res.records
    assert ok["status"] == "ok" and ok["result"]["y"] == 3.0
    assert bad["status"] == "failed" and bad["error"] == "ValueError: boom 42"
    res = Sweep(PROBE, {"fmu": ["Missing.fmu"]}, fmus={}).run(tmp_path / "m", "serial",
                                                              progress=False, plots=False)
    assert "no FMU 'Missing.fmu' was given to the sweep (given: none)" in res.failed[0]["error"]
    # a result named like a parameter keeps both columns apart in the table
    res = Sweep(PROBE, {"x": [2.0], "y": 7}).run(tmp_path / "c", "serial", progress=False)
    row = res.table[0]
    assert row["y"] == 7 and row["result.y"] == 4.0 and res.column("result.y")[0] == 4.0


# ---- the command line ------------------------------------------------------------------
def test_cli_runs_a_spec_and_resumes(tmp_path, battery_fmu, capsys):
    from cosim.cli import main

    path = tmp_path / "s.toml"
    path.write_text(SPEC.replace("c_rate = [1.0, 2.0]", "c_rate = [2.0]").replace("samples = 3", "samples = 2")
                    + f'\n[fmus]\n"Battery.fmu" = "{battery_fmu}"\n')
    assert main(["sweep", str(path), "--no-progress", "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "sweep 'spec-demo': 2 runs, executed 2, skipped 0" in out and "ok 2, failed 0" in out
    rows = read_rows(tmp_path / "result" / "summary.csv")
    assert len(rows) == 2 and {r["status"] for r in rows} == {"ok"}
    assert main(["sweep", str(path), "--no-progress", "--no-plots"]) == 0
    # a rerun of a finished sweep says so (issue 22: not "0.9 s on none")
    rerun = capsys.readouterr().out
    assert "all 2 runs had finished before" in rerun and "nothing run" in rerun and "on none" not in rerun
    assert main(["sweep", str(path), "--dry-run"]) == 0
    listing = capsys.readouterr().out
    assert all(r["run_id"] in listing for r in rows)
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep]\nfunction = 3\n")
    assert main(["sweep", str(bad)]) == 2
    assert f"{bad}: [sweep] function must be a string, got 3" in capsys.readouterr().err


def test_cli_interrupted_sweep_resumes(tmp_path):
    """Ctrl-C in the middle of a sweep: the finished runs are on disk, a rerun skips them."""
    spec = tmp_path / "slow.toml"
    spec.write_text('[sweep]\nfunction = "cosim.sweep.runs:probe_run"\nname = "slow"\n'
                    'workers = 2\n[fixed]\nsleep_s = 0.25\n[grid]\nx = ['
                    + ", ".join(str(float(i)) for i in range(24)) + "]\n[fmus]\n")
    cmd = [sys.executable, "-m", "cosim.cli", "sweep", str(spec), "--no-progress", "--no-plots"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    runs = tmp_path / "out" / "sweeps" / "slow" / "runs"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(runs.glob("*.json"))) < 4:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; the finished runs are kept" in err
    n_done = len(list(runs.glob("*.json")))
    assert 4 <= n_done < 24
    assert not list(runs.glob(".*"))  # no half-written file
    rows = read_rows(runs.parent / "summary.csv")
    assert len(rows) == n_done  # the table of what finished is written on interruption
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"executed {24 - n_done}, skipped {n_done}" in done.stdout
    rows = read_rows(runs.parent / "summary.csv")
    assert [float(r["y"]) for r in rows] == [2.0 * i for i in range(24)]


# ---- a newcomer's sweeps (issue 15) ------------------------------------------------------
_SCRIPT = """from cosim.sweep import Sweep
{indent}sweep = Sweep("cosim.sweep.runs:probe_run", {{"x": [1.0, 2.0, 3.0], "fmu": "Battery.fmu"}})
{indent}res = sweep.run("out", workers=2, progress=False, plots=False)
{indent}print("ok", len(res.ok), "failed", len(res.failed))
"""


def _script(tmp_path, guard: bool):
    body = _SCRIPT.format(indent="    " if guard else "")
    text = ('if __name__ == "__main__":\n    ' + body) if guard else body
    path = tmp_path / ("guarded.py" if guard else "unguarded.py")
    path.write_text(text)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[1])] + os.environ.get("PYTHONPATH", "").split(os.pathsep))}
    return subprocess.run([sys.executable, str(path)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env=env)


def test_a_script_without_the_main_guard_gets_one_clear_error(tmp_path):
    p = _script(tmp_path, guard=False)
    assert p.returncode != 0
    assert "line 3: the sweep runs at the top level of the main script" in p.stderr
    assert 'if __name__ == "__main__":' in p.stderr
    # one error, before any worker started: no multiprocessing bootstrapping errors
    assert p.stderr.count("Traceback") == 1 and "bootstrapping" not in p.stderr
    assert not (tmp_path / "out" / "runs").exists() or not list((tmp_path / "out" / "runs").iterdir())


def test_a_guarded_script_runs_with_the_project_fmus_by_default(tmp_path):
    p = _script(tmp_path, guard=True)
    assert p.returncode == 0, p.stderr
    assert "ok 3 failed 0" in p.stdout


def test_misspelt_parameter_is_refused_before_running(tmp_path, capsys):
    from cosim.cli import main

    with pytest.raises(SweepError, match=r"has no parameter 'c_rat' \(did you mean 'c_rate'\?\)"):
        Sweep(CHARGE, {"c_rat": [1.0, 2.0]})
    with pytest.raises(SweepError, match=r"'socc0' \(did you mean 'soc0'\?\), 'zzz';"):
        Sweep(CHARGE, {"socc0": 0.5, "zzz": [1]})
    spec = tmp_path / "typo.toml"
    spec.write_text('[sweep]\nfunction = "cosim.sweep.runs:charge_run"\n[grid]\nc_rat = [1.0]\n')
    assert main(["sweep", str(spec), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert f"{spec}: [grid] cosim.sweep.runs:charge_run has no parameter 'c_rat'" in err
    assert "did you mean 'c_rate'?" in err and len(err.strip().splitlines()) == 1


def test_failed_runs_give_exit_status_1_unless_allowed(tmp_path, capsys):
    from cosim.cli import main

    spec = tmp_path / "f.toml"
    spec.write_text('[sweep]\nfunction = "cosim.sweep.runs:probe_run"\n[grid]\n'
                    'fail = ["", "boom"]\n[fmus]\n')
    common = ["sweep", str(spec), "--serial", "--no-progress", "--no-plots", "--rerun"]
    assert main(common) == 1
    assert "ok 1, failed 1" in capsys.readouterr().out
    assert main(common + ["--strict"]) == 1            # the old flag: accepted, the default
    assert main(common + ["--allow-failures"]) == 0
    assert "failed" in capsys.readouterr().err


def _fake_records(results):
    return [{"run_id": f"{i:016x}", "index": i, "sample": 0, "status": "ok", "params": {},
             "result": r} for i, r in enumerate(results)]


def test_distributions_skip_constant_and_non_finite_results_and_keep_the_title_clear():
    from cosim.sweep.report import distributions_figure

    nan = float("nan")
    recs = _fake_records([{"a": float(i), "b": 5.0, "c": nan, "d": i * i + (nan if i == 2 else 0)}
                          for i in range(8)])
    sweep = Sweep(PROBE, {"x": [0.0]})
    fig = distributions_figure(recs, sweep)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["a", "d  (1 runs non-finite, left out)"]
    texts = " ".join(t.get_text() for t in fig.texts)
    assert "same in every run: b = 5" in texts and "no finite value" in texts and ": c" in texts
    # nothing overlaps the figure title: not the panels, not their titles
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    title = fig._suptitle.get_window_extent(r)
    for ax in fig.axes:
        if ax.get_visible():
            assert not title.overlaps(ax.get_tightbbox(r)), ax.get_title()


def test_main_guard_recognised_in_its_forms():
    import ast

    from cosim.sweep.engine import _guarded

    tree = ast.parse('import x\n'
                     'if __name__ == "__main__" and x.ok:\n    run()\n'      # 2-3: guarded
                     'if "__main__" == __name__:\n    run()\n'              # 4-5: guarded
                     'if __name__ != "__main__":\n    run()\n'              # 6-7: not
                     'if __name__ == "__main__":\n    pass\nelse:\n    run()\n'  # 8-11: else is not
                     'run()\n')                                             # 12: not
    assert [_guarded(tree, n) for n in (3, 5, 7, 9, 11, 12)] == [True, True, False, True, False, False]


def test_distributions_names_results_and_leaves_out_repeated_panels():
    """Issue 22: a result that is another plus a constant in every run (n_steps =
    charge_time_s + 1) gets no panel but a footnote; titles name the quantity and unit."""
    from cosim.sweep.report import _classify, _footnote, result_label

    t = [600.0, 750.0, 1200.0, float("nan")]
    ok = [{"status": "ok", "result": {"charge_time_s": x, "n_steps": x + 1, "T_max_K": 300.0 + i,
                                      "const": 2.0, "never": float("nan")}}
          for i, x in enumerate(t)]
    # n_steps is NaN where charge_time_s is: both finite in the same runs
    ok[-1]["result"]["n_steps"] = float("nan")
    spread, constant, empty, copies = _classify(ok, ["charge_time_s", "n_steps", "T_max_K", "const", "never"])
    assert spread == ["charge_time_s", "T_max_K"]
    assert constant == {"const": 2.0} and empty == ["never"]
    assert copies == {"n_steps": ("charge_time_s", pytest.approx(1.0), pytest.approx(1.0))}
    assert "n_steps = charge_time_s + 1 in every run" in _footnote(constant, empty, 0, copies)
    # two runs: any two results are affine through two points - not a copy
    assert _classify(ok[:2], ["charge_time_s", "n_steps"])[3] == {}
    assert result_label("T_max_K") == "T max [K] (T_max_K)"
    assert result_label("V_t_max_V") == "V_t max [V] (V_t_max_V)"
    assert result_label("charge_time_s") == "charge time [s] (charge_time_s)"
