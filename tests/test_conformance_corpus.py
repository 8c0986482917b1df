"""``cosim conformance`` over the shared corpus (tests/corpus/shared.py): the master
against fmpy (and fmusim) on FMUs from the Reference FMUs, OpenModelica, Dymola,
Simulink and Hopsan, with the limits of issue 12."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cosim import archive
from cosim.cli import main as cosim_main
from cosim.exchange import conformance
from tests.corpus.shared import FMUSIM, corpus

CS_LIMIT = 1e-6  # against fmpy at the same communication step
ME_LIMIT = 1e-4  # against fmpy's CVode at rtol 1e-9 (or a tighter reference, named in the row)
FAILED = ("refused", "error", "timeout")


@pytest.fixture(scope="module")
def rows():
    root = corpus()
    exe = str(FMUSIM) if FMUSIM.is_file() else None
    # 1 s of CPU per run: every FMU here needs a fraction of it; Roberts (stiff) over
    # its 1e8 s DefaultExperiment runs into it as Co-Simulation (the FMU's own
    # fixed-step solver) in fmpy and in the master alike; as Model Exchange the master
    # runs it (Rosenbrock method), fmpy's CVode stops with "mxstep steps taken"
    return {(r.fmu, r.interface): r for r in conformance.run_conformance(root, fmusim=exe, budget=1.0)}


def test_a_run_over_its_cpu_budget_is_a_timeout_row(rows):
    r = rows[("reference-fmus/fmi3/Roberts.fmu", "cs")]
    assert r.ran.startswith("timeout") and r.fmpy.startswith("timeout")


def test_the_stiff_roberts_runs_as_model_exchange(rows):
    r = rows[("reference-fmus/fmi3/Roberts.fmu", "me")]
    assert r.ran == "yes" and r.t_end == pytest.approx(1e8)
    assert r.events == "2 (2 state)"  # y3 rises through 0.01, y1 decays through 1e-4
    assert 0.26 < r.event_times[0] < 0.27 and 2.07e7 < r.event_times[1] < 2.09e7


def test_every_fmu_and_interface_has_a_row(rows):
    root = corpus()
    for path in sorted(root.rglob("*.fmu")):
        md = archive.read_model_description(path)
        rel = str(path.relative_to(root))
        ifaces = [k for k, x in (("cs", md.coSimulation), ("me", md.modelExchange)) if x] or ["-"]
        for i in ifaces:
            row = rows[(rel, i)]
            assert row.tool == (md.generationTool or "") and row.fmi == md.fmiVersion


def test_no_fmu_is_refused_that_fmpy_runs(rows):
    for (fmu, iface), r in rows.items():
        if r.fmpy == "yes":
            assert not r.ran.startswith(FAILED), (fmu, iface, r.ran)


def test_co_simulation_equals_fmpy(rows):
    n = 0
    for (fmu, iface), r in rows.items():
        if iface == "cs" and r.fmpy == "yes":
            has_outputs = any(v.causality == "output"
                              for v in archive.read_model_description(corpus(fmu)).modelVariables)
            assert r.max_rel_diff is not None or not has_outputs, fmu
            if r.max_rel_diff is not None:
                assert r.max_rel_diff <= CS_LIMIT, (fmu, r.max_rel_diff)
                n += 1
            if r.fmusim_max_rel_diff is not None:
                assert r.fmusim_max_rel_diff <= CS_LIMIT, (fmu, "fmusim", r.fmusim_max_rel_diff)
    assert n >= 20  # the corpus really was compared


def test_model_exchange_agrees_with_a_tight_reference(rows):
    n = 0
    for (fmu, iface), r in rows.items():
        if iface == "me" and r.max_rel_diff is not None:
            assert r.max_rel_diff <= ME_LIMIT, (fmu, r.max_rel_diff, r.reference)
            n += 1
    assert n >= 15


def _bouncing_ball_times(md) -> list[float]:
    """Bounce instants of h'' = g from (h0, 0) with restitution e, until the rebound
    speed falls below v_min (the Reference FMU then keeps the ball on the ground)."""
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    h0, g, e, v_min = start["h"], abs(start["g"]), start["e"], start["v_min"]
    t = math.sqrt(2 * h0 / g)
    v = g * t  # impact speed
    times = [t]
    while e * v >= v_min:
        v *= e  # rebound
        t += 2 * v / g
        times.append(t)
    return times


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_bouncing_ball_bounces_at_the_analytic_times(rows, fmi):
    fmu = f"reference-fmus/{fmi}/BouncingBall.fmu"
    r = rows[(fmu, "me")]
    expected = _bouncing_ball_times(archive.read_model_description(corpus(fmu)))
    assert len(r.event_times) == len(expected) == 11
    assert np.max(np.abs(np.array(r.event_times) - expected)) < 1e-8


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_stair_steps_every_second_and_stops_at_nine(rows, fmi):
    fmu = f"reference-fmus/{fmi}/Stair.fmu"
    me, cs = rows[(fmu, "me")], rows[(fmu, "cs")]
    assert np.allclose(me.event_times, np.arange(1.0, 10.0), rtol=0, atol=1e-12)
    for r in (me, cs):
        assert r.ran == "stopped at 9 s" and r.t_end == pytest.approx(9.0)


def test_replacepulse_switches_at_half_periods(rows):
    r = rows[("tools/pwmtest__0001_replacepulse_linux64.fmu", "me")]
    assert np.allclose(r.event_times, [0.5, 1.0], rtol=0, atol=1e-9)  # period 1 s, width 50 %


def test_conformance_command_prints_the_table_and_writes_csv(tmp_path, capsys):
    src = corpus("reference-fmus", "fmi2")
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name in ("Dahlquist.fmu", "Stair.fmu"):
        (folder / name).symlink_to(src / name)
    out = tmp_path / "table.csv"
    assert cosim_main(["conformance", str(folder), "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].split() == list(conformance.COLUMNS)
    with open(out) as f:
        table = list(csv.DictReader(f))
    assert [(t["fmu"], t["interface"]) for t in table] == [
        ("Dahlquist.fmu", "cs"), ("Dahlquist.fmu", "me"), ("Stair.fmu", "cs"), ("Stair.fmu", "me")]
    assert all(float(t["max_rel_diff"]) <= CS_LIMIT for t in table)
    assert table[3]["events"] == "9 (9 time)"


def test_a_broken_archive_is_a_refused_row_and_the_next_fmu_runs(tmp_path):
    folder = tmp_path / "fmus"
    folder.mkdir()
    (folder / "a_broken.fmu").write_bytes(b"this is not a zip archive")
    (folder / "b_ok.fmu").symlink_to(corpus("reference-fmus", "fmi2", "Dahlquist.fmu"))
    rows = conformance.run_conformance(folder, budget=5.0)
    assert rows[0].fmu == "a_broken.fmu" and rows[0].ran.startswith("refused: ")
    assert "not a valid FMU" in rows[0].ran and rows[0].fmpy.startswith("error: ")
    assert [(r.fmu, r.interface, r.ran) for r in rows[1:]] == [("b_ok.fmu", "cs", "yes"), ("b_ok.fmu", "me", "yes")]
