"""``cosim conformance``: the master against fmpy and the project's C host
(``models/host``) on the project's own conformance FMUs (``models/testfmus``, built by the
session, tests/corpus/shared.py) with the limits of issue 12, and on the FMUs of
OpenModelica, Dymola, Simulink and Hopsan in the shared corpus (``tools/``).

Expected values are derived from each model's own parameters (its start values in the
model description): the bounce instants of the ball in closed form, the stair's whole
seconds, the pulse's switching instants, Robertson's events from scipy's Radau."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim import archive
from cosim.cli import main as cosim_main
from cosim.exchange import conformance
from tests.corpus.shared import corpus

CS_LIMIT = 1e-6  # against fmpy at the same communication step
ME_LIMIT = 1e-4  # against fmpy's CVode at rtol 1e-9 (or a tighter reference, named in the row)
ME_OWN = 3.2e-7  # the own FMUs in ME: 32 times the master's rtol (cosim/exchange/README.md)
FAILED = ("refused", "error", "timeout")


@pytest.fixture(scope="module")
def rows(own_fmus, c_host):
    # 1 s of CPU per run: every FMU here needs a fraction of it; Roberts (stiff) over its
    # 1e8 s DefaultExperiment runs into it as Co-Simulation (the FMU's own fixed-step
    # solver) in fmpy and in the master alike, and as Model Exchange in the C host (an
    # explicit integrator); the master runs it as ME (Rosenbrock method), fmpy's CVode
    # stops with "mxstep steps taken"
    return {(r.fmu, r.interface): r
            for r in conformance.run_conformance(own_fmus, host=str(c_host), budget=1.0)}


@pytest.fixture(scope="module")
def tool_rows(c_host):
    return {(r.fmu, r.interface): r
            for r in conformance.run_conformance(corpus("tools"), host=str(c_host), budget=1.0)}


def _starts(md) -> dict[str, float]:
    out = {}
    for v in md.modelVariables:
        try:
            out[v.name] = float(v.start)
        except (TypeError, ValueError):
            pass
    return out


def test_a_run_over_its_cpu_budget_is_a_timeout_row(rows):
    r = rows[("fmi3/Roberts.fmu", "cs")]
    assert r.ran.startswith("timeout") and r.fmpy.startswith("timeout")


def _robertson_events(md, t0, t1):
    """Radau at rtol 1e-10 on the FMU's equations (its parameters): the instants where y1
    falls through y1_mark and y3 rises through y3_mark."""
    p = _starts(md)
    k1, k2, k3 = p["k1"], p["k2"], p["k3"]

    def f(t, y):
        return [-k1 * y[0] + k3 * y[1] * y[2], k1 * y[0] - k3 * y[1] * y[2] - k2 * y[1] ** 2, k2 * y[1] ** 2]
    ref = solve_ivp(f, (t0, t1), [p["y1"], p["y2"], p["y3"]], method="Radau", rtol=1e-10, atol=1e-14,
                    events=(lambda t, y: y[0] - p["y1_mark"], lambda t, y: y[2] - p["y3_mark"]))
    return sorted(float(t) for ts in ref.t_events for t in ts)


def test_the_stiff_roberts_runs_as_model_exchange(rows, own_fmus):
    r = rows[("fmi3/Roberts.fmu", "me")]
    md = archive.read_model_description(own_fmus / "fmi3" / "Roberts.fmu")
    t0, t1, _ = conformance.experiment_of(md)
    assert r.ran == "yes" and r.t_end == pytest.approx(t1) == pytest.approx(1e8)
    expected = _robertson_events(md, t0, t1)
    assert len(expected) == 2 and r.events == "2 (2 state)"  # y1 falls, then y3 rises through its mark
    assert np.allclose(r.event_times, expected, rtol=1e-5, atol=0)
    # the C host's explicit Dormand-Prince is held to tiny steps by stability: no run in 1 s
    assert r.host.startswith("timeout")


def _table(request, which):
    """(rows, folder) of the own test FMUs or of the shared corpus's tools/."""
    if which == "own":
        return request.getfixturevalue("rows"), request.getfixturevalue("own_fmus")
    return request.getfixturevalue("tool_rows"), corpus("tools")


@pytest.mark.parametrize("which", ["own", "tools"])
def test_every_fmu_and_interface_has_a_row(request, which):
    table, root = _table(request, which)
    for path in sorted(root.rglob("*.fmu")):
        md = archive.read_model_description(path)
        rel = str(path.relative_to(root))
        ifaces = [k for k, x in (("cs", md.coSimulation), ("me", md.modelExchange)) if x] or ["-"]
        for i in ifaces:
            row = table[(rel, i)]
            assert row.tool == (md.generationTool or "") and row.fmi == md.fmiVersion


def test_the_scheduled_execution_fmu_is_a_row_saying_so(rows):
    r = rows[("fmi3/Ticker.fmu", "-")]
    assert r.ran.startswith("refused: ") and "declares only <ScheduledExecution>" in r.ran
    assert r.fmpy.startswith("not run: no Co-Simulation or Model Exchange") and r.host == r.fmpy


@pytest.mark.parametrize("which", ["own", "tools"])
def test_no_fmu_is_refused_that_fmpy_runs(request, which):
    table, _ = _table(request, which)
    for (fmu, iface), r in table.items():
        if r.fmpy == "yes":
            assert not r.ran.startswith(FAILED), (fmu, iface, r.ran)
            # the C host has no stiff integrator: a timeout is its budget, not a refusal
            assert not r.host.startswith(("refused", "error")), (fmu, iface, "host", r.host)


def _compared(table, root, iface):
    """The rows of one interface that fmpy ran, and whether the FMU has outputs."""
    for (fmu, i), r in table.items():
        if i == iface and r.fmpy == "yes":
            has_outputs = any(v.causality == "output"
                              for v in archive.read_model_description(root / fmu).modelVariables)
            yield fmu, r, has_outputs


def test_co_simulation_of_the_own_fmus_is_the_same_in_all_importers(rows, own_fmus):
    # the same doubles in the master, fmpy and the C host: the FMUs' fixed internal steps
    # do not depend on how an importer rounds its step sizes
    n = 0
    for fmu, r, has_outputs in _compared(rows, own_fmus, "cs"):
        assert has_outputs and r.max_rel_diff == 0, (fmu, r.max_rel_diff)
        assert r.host_max_rel_diff == 0, (fmu, "host", r.host_max_rel_diff)
        n += 1
    assert n >= 12  # every own Co-Simulation FMU but Roberts (over its budget)


def test_co_simulation_of_the_tools_fmus_equals_fmpy_and_the_c_host(tool_rows):
    m = 0
    for fmu, r, has_outputs in _compared(tool_rows, corpus("tools"), "cs"):
        assert r.max_rel_diff is not None or not has_outputs, fmu
        if r.max_rel_diff is not None:
            assert r.max_rel_diff <= CS_LIMIT, (fmu, r.max_rel_diff)
            m += 1
        if r.host_max_rel_diff is not None:
            assert r.host_max_rel_diff <= CS_LIMIT, (fmu, "host", r.host_max_rel_diff)
    assert m >= 8  # the tools' FMUs really were compared


def test_model_exchange_of_the_own_fmus_agrees_with_a_tight_reference_and_the_c_host(rows, own_fmus):
    n = 0
    for fmu, r, _ in _compared(rows, own_fmus, "me"):
        if fmu == "fmi3/Roberts.fmu":
            # fmpy's CVode is no reference for the stiff Roberts: it stops with "mxstep
            # steps taken" or, at these marks, runs through and finds only the first of its
            # two state events; the reference is Radau (the test above, tests/test_fmu_stiff.py)
            continue
        assert r.max_rel_diff is not None and r.max_rel_diff <= ME_OWN, (fmu, r.max_rel_diff, r.reference)
        # the C host at rtol 1e-9: the same limit against the master
        assert r.host == r.ran and r.host_max_rel_diff <= ME_OWN, (fmu, r.host, r.host_max_rel_diff)
        n += 1
    assert n >= 12  # every own Model Exchange FMU but Roberts (no fmpy reference)


def test_model_exchange_of_the_tools_fmus_agrees_with_a_tight_reference(tool_rows):
    m = 0
    for (fmu, iface), r in tool_rows.items():
        if iface == "me" and r.max_rel_diff is not None:
            assert r.max_rel_diff <= ME_LIMIT, (fmu, r.max_rel_diff, r.reference)
            if r.host_max_rel_diff is not None:
                assert r.host_max_rel_diff <= ME_LIMIT, (fmu, "host", r.host_max_rel_diff)
            m += 1
    assert m >= 6


def bouncing_ball_times(md, t_end: float) -> list[float]:
    """Impact instants of h'' = g from (h, v = 0) at the start values, each rebound at e
    times the impact speed, until the rebound would be slower than v_min (the ball then
    rests: that impact is the last); those up to t_end."""
    p = _starts(md)
    h0, g, e, v_min = p["h"], abs(p["g"]), p["e"], p["v_min"]
    t = math.sqrt(2 * h0 / g)
    v = g * t  # impact speed
    times = [t]
    while e * v >= v_min:
        v *= e  # rebound speed, then the same speed at the next impact
        t += 2 * v / g
        times.append(t)
    return [x for x in times if x <= t_end]


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_bouncing_ball_bounces_at_the_analytic_times(rows, own_fmus, fmi):
    fmu = f"{fmi}/BouncingBall.fmu"
    r = rows[(fmu, "me")]
    md = archive.read_model_description(own_fmus / fmu)
    expected = bouncing_ball_times(md, conformance.experiment_of(md)[1])
    assert len(expected) >= 8 and len(r.event_times) == len(expected)
    assert r.events == f"{len(expected)} ({len(expected)} state)"
    assert np.max(np.abs(np.array(r.event_times) - expected)) < 1e-8


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_stair_steps_every_second_and_stops_at_nine(rows, fmi):
    fmu = f"{fmi}/Stair.fmu"
    me, cs = rows[(fmu, "me")], rows[(fmu, "cs")]
    assert np.allclose(me.event_times, np.arange(1.0, 10.0), rtol=0, atol=1e-12)
    for r in (me, cs):
        assert r.ran == "stopped at 9 s" == r.host and r.t_end == pytest.approx(9.0)


def pulse_switches(md, t_end: float) -> np.ndarray:
    """The pulse's switching instants in (0, t_end]: k period and (k + duty) period."""
    p = _starts(md)
    k = np.arange(0, math.ceil(t_end / p["period"]) + 1)
    t = np.sort(np.concatenate([k * p["period"], (k + p["duty"]) * p["period"]]))
    return t[(t > 0) & (t <= t_end)]


def test_pulse_without_states_switches_at_its_instants(rows, own_fmus):
    fmu = "fmi2/Pulse.fmu"
    r = rows[(fmu, "me")]
    md = archive.read_model_description(own_fmus / fmu)
    expected = pulse_switches(md, conformance.experiment_of(md)[1])
    assert len(expected) >= 4 and r.events == f"{len(expected)} ({len(expected)} state)"
    # each switch a state event just before its instant (1e-9 period: y is right-continuous)
    assert np.allclose(r.event_times, expected, rtol=0, atol=2e-9 * _starts(md)["period"])
    assert r.max_rel_diff == 0 and r.host_max_rel_diff == 0  # the same y at every output point


def test_conformance_command_prints_the_table_and_writes_csv(tmp_path, capsys, own_fmus, c_host):
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name in ("Dahlquist.fmu", "Stair.fmu"):
        (folder / name).symlink_to(own_fmus / "fmi2" / name)
    out = tmp_path / "table.csv"
    # the C host is run by default once built (the c_host fixture built it)
    assert cosim_main(["conformance", str(folder), "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    # the text table fits 120 columns (issue 22); the CSV has every column
    assert text.splitlines()[0].split() == [h for h, _, _ in conformance.TEXT_COLUMNS]
    assert max(len(line) for line in text.splitlines()) <= 120
    with open(out) as f:
        table = list(csv.DictReader(f))
    assert [(t["fmu"], t["interface"]) for t in table] == [
        ("Dahlquist.fmu", "cs"), ("Dahlquist.fmu", "me"), ("Stair.fmu", "cs"), ("Stair.fmu", "me")]
    assert all(float(t["max_rel_diff"]) <= CS_LIMIT for t in table)
    assert table[3]["events"] == "9 (9 time)"
    assert [t["host"] for t in table] == ["yes", "yes", "stopped at 9 s", "stopped at 9 s"]
    assert float(table[0]["host_max_rel_diff"]) == 0.0
    assert cosim_main(["conformance", str(folder), "--csv", str(out), "--no-host"]) == 0
    with open(out) as f:
        assert {t["host"] for t in csv.DictReader(f)} == {""}


def test_a_broken_archive_is_a_refused_row_and_the_next_fmu_runs(tmp_path, own_fmus):
    folder = tmp_path / "fmus"
    folder.mkdir()
    (folder / "a_broken.fmu").write_bytes(b"this is not a zip archive")
    (folder / "b_ok.fmu").symlink_to(own_fmus / "fmi2" / "Dahlquist.fmu")
    rows = conformance.run_conformance(folder, budget=5.0)
    assert rows[0].fmu == "a_broken.fmu" and rows[0].ran.startswith("refused: ")
    assert "not a valid FMU" in rows[0].ran and rows[0].fmpy.startswith("error: ")
    assert [(r.fmu, r.interface, r.ran) for r in rows[1:]] == [("b_ok.fmu", "cs", "yes"), ("b_ok.fmu", "me", "yes")]


# ---- issue 22: source FMUs compiled, reasons in every failing cell, FMU output named ----
def test_source_fmus_without_a_binary_are_compiled_and_run(tmp_path, c_host):
    """OpenModelica's source FMUs of OMSimulator's pwmtest (win64 binaries and C sources
    only) are compiled for this platform (cached, as run-ssp does) and run everywhere."""
    import zipfile

    folder = tmp_path / "sources"
    folder.mkdir()
    with zipfile.ZipFile(corpus("ssp", "pwmtest.ssp")) as z:
        for name in z.namelist():
            if name.endswith(".fmu"):
                (folder / name.rsplit("/", 1)[-1]).write_bytes(z.read(name))
    rows = conformance.run_conformance(folder, host=str(c_host), budget=20.0)
    assert {r.fmu for r in rows} == {p.name for p in folder.glob("*.fmu")}
    for r in rows:
        assert r.ran == "yes" and r.fmpy == "yes" and r.host == "yes", r
        assert "compiled from its sources" in r.notes
    cs = [r for r in rows if r.interface == "cs" and r.max_rel_diff is not None]
    assert cs and all(r.max_rel_diff <= CS_LIMIT for r in cs)


def test_the_text_table_fits_120_columns_and_every_failing_cell_says_why(rows):
    table = conformance.format_table(list(rows.values()))
    lines = table.splitlines()
    assert max(len(x) for x in lines) <= 120
    text = " ".join(table.split())  # the notes are wrapped
    failing = [(r, c) for r in rows.values() for c in ("ran", "fmpy", "host")
               if getattr(r, c) not in ("yes", "") and not getattr(r, c).startswith("stopped at")]
    assert failing  # Roberts' timeouts, Ticker's refusal
    for r, c in failing:
        reason = " ".join(getattr(r, c).split())
        assert f"{r.fmu} ({r.interface}) {c}: {reason}" in text, (r.fmu, c, reason)
    md = conformance.format_table(list(rows.values()), markdown=True)
    for r, c in failing:
        assert " ".join(getattr(r, c).split()).replace("|", "/") in md


def test_what_fmpy_and_the_fmus_print_is_named(tmp_path, own_fmus):
    """fmpy's CVode writes its errors from C to the process's stderr: they reach the user
    with the FMU's name and the run (here Roberts as ME in fmpy's CVode at rtol 1e-12)."""
    import os
    import subprocess
    import sys

    folder = tmp_path / "stiff"
    folder.mkdir()
    (folder / "Roberts.fmu").symlink_to(own_fmus / "fmi3" / "Roberts.fmu")
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "conformance", str(folder), "--budget", "1",
                        "--no-host"], env=env, capture_output=True, text=True, timeout=600, check=False)
    assert p.returncode == 0, p.stderr
    err = p.stderr.strip().splitlines()
    assert any("CVode" in x for x in err), p.stderr
    assert all(x.startswith("cosim conformance: Roberts.fmu (") for x in err), p.stderr
