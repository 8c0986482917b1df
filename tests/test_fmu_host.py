"""The project's C host, ``cosim-host`` (models/host, cosim/fmu/host.py): its integrators
against closed forms, its input table (linear / held, array elements, input events in
Model Exchange), its output CSV, and its refusals of bad input with a message naming the
file, line or option. The plant and controller FMUs in it: tests/test_fmu_plant_host.py,
tests/test_exchange_controller_fmu_hosts.py; every own test FMU:
tests/test_conformance_corpus.py."""
from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from cosim.fmu import host as hostmod
from cosim.fmu.host import extract, host_command, read_output, run_host


def test_the_build_is_cached_by_content(c_host):
    assert hostmod.built_host() == c_host == hostmod.build_host()
    assert c_host.name.startswith("cosim-host-") and c_host.stat().st_size > 0
    proc = subprocess.run([str(c_host), "--help"], check=False, capture_output=True, text=True)
    assert proc.returncode == 0 and "--input-file" in proc.stdout


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_model_exchange_integrators_on_the_test_equation(own_fmus, c_host, fmi):
    """Dahlquist x' = -k x: explicit Euler on a fixed step h is x_n = (1 - k h)^n exactly;
    Dormand-Prince at rtol 1e-10 is exp(-k t) to about that."""
    path = own_fmus / fmi / "Dahlquist.fmu"
    euler = run_host(path, exe=c_host, interface="me", solver="euler", stop_time=2.0, step=0.1, euler_step=0.025)
    assert euler.returncode == 0, euler.log
    t, x = euler.result["time"], euler.result["x"]
    assert np.allclose(x, (1 - 0.025) ** np.round(t / 0.025), rtol=1e-12, atol=0)
    rk = run_host(path, exe=c_host, interface="me", stop_time=10.0, step=0.1, tolerance=1e-10)
    assert rk.returncode == 0, rk.log
    assert np.max(np.abs(rk.result["x"] - np.exp(-rk.result["time"]))) < 1e-9


def test_inputs_linear_or_held_in_both_interfaces(own_fmus, c_host, tmp_path):
    """A continuous input is interpolated linearly between rows (or held with
    --interpolation hold), a discrete one is held; two rows at one time are a step. In
    Model Exchange the Feedthrough's outputs at t are the inputs at t; in Co-Simulation
    the output recorded at t_k+1 comes from the inputs set at t_k (a Jacobi schedule)."""
    csv = tmp_path / "in.csv"
    csv.write_text("time,Float64_continuous_input,Int32_input\n0,0,1\n1,2,5\n1,10,7\n2,10,9\n")
    path = own_fmus / "fmi3" / "Feedthrough.fmu"

    def linear(t):
        return np.where(t < 1, 2 * t, 10.0)
    me = run_host(path, exe=c_host, interface="me", inputs=csv, stop_time=2.0, step=0.25)
    assert me.returncode == 0, me.log
    t = me.result["time"]
    assert np.allclose(me.result["Float64_continuous_output"], linear(t), rtol=0, atol=1e-15)
    assert list(me.result["Int32_output"]) == [1, 1, 1, 1, 7, 7, 7, 7, 9]
    cs = run_host(path, exe=c_host, inputs=csv, stop_time=2.0, step=0.25)
    assert cs.returncode == 0, cs.log
    assert np.array_equal(cs.result["time"], t)
    t_set = np.concatenate([[0.0], t[:-1]])  # when the recorded output's inputs were set
    assert np.allclose(cs.result["Float64_continuous_output"], linear(t_set), rtol=0, atol=1e-15)
    assert list(cs.result["Int32_output"]) == [1, 1, 1, 1, 1, 7, 7, 7, 7]
    hold = run_host(path, exe=c_host, interface="me", inputs=csv, stop_time=2.0, step=0.25, interpolation="hold")
    assert list(hold.result["Float64_continuous_output"]) == [0.0] * 4 + [10.0] * 5


def test_array_inputs_by_element_and_array_outputs(own_fmus, c_host, tmp_path):
    """StateSpace with C = 0 is y = D u: the columns u[0..2] in, y[0..2] out."""
    csv = tmp_path / "in.csv"
    csv.write_text("time,u[0],u[2]\n0,1,3\n")
    run = run_host(own_fmus / "fmi3" / "StateSpace.fmu", exe=c_host, inputs=csv, stop_time=0.1, step=0.05,
                   start={"C": [0.0] * 6, "D": [2, 0, 0, 0, 3, 0, 0, 0, 4]})
    assert run.returncode == 0, run.log
    assert run.result.dtype.names == ("time", "y[0]", "y[1]", "y[2]")
    assert [run.result[f"y[{i}]"][-1] for i in range(3)] == [2.0, 0.0, 12.0]  # u[1] keeps its start 0


def test_model_exchange_discrete_input_changes_at_an_event(own_fmus, c_host, tmp_path):
    """A discrete input row between output points is an input event: the FMU takes it in
    Event Mode (it refuses it in Continuous-Time Mode), the next output shows it."""
    csv = tmp_path / "in.csv"
    csv.write_text("time,Float64_discrete_input,Boolean_input\n0,0,0\n0.55,3,1\n")
    for fmi in ("fmi2", "fmi3"):
        run = run_host(own_fmus / fmi / "Feedthrough.fmu", exe=c_host, interface="me", inputs=csv,
                       stop_time=1.0, step=0.1)
        assert run.returncode == 0, run.log
        t = run.result["time"]
        assert np.array_equal(run.result["Float64_discrete_output"], np.where(t > 0.55, 3.0, 0.0))
        assert np.array_equal(run.result["Boolean_output"], np.where(t > 0.55, 1.0, 0.0))


def test_every_fmi3_type_in_the_output_csv(own_fmus, c_host, tmp_path):
    start = {"Int8_input": -128, "UInt64_input": 2 ** 64 - 1, "Int64_input": -2 ** 63, "Float32_discrete_input": 0.1,
             "Boolean_input": True, "String_input": 'say "hi", twice', "Binary_input": "cafe00",
             "Enumeration_input": 3}
    d = extract(own_fmus / "fmi3" / "Feedthrough.fmu", tmp_path / "ft")
    out = tmp_path / "out.csv"
    proc = subprocess.run(host_command(c_host, d, start=start, stop_time=0.2, step=0.1, output_file=out),
                          check=False, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    r = read_output(out)
    assert r["Int8_output"][-1] == -128 and r["Boolean_output"][-1] == 1 and r["Enumeration_output"][-1] == 3
    assert np.float32(r["Float32_discrete_output"][-1]) == np.float32(0.1)  # 9 digits give the Float32 back
    assert list(r["String_output"]) == ['say "hi", twice'] * 3 and list(r["Binary_output"]) == ["cafe00"] * 3
    # 64-bit integers beyond a double's 53 bits are written exactly
    text = out.read_text()
    assert ",18446744073709551615," in text and ",-9223372036854775808," in text


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_stair_ends_the_run_early_in_both_interfaces(own_fmus, c_host, fmi):
    for iface in ("cs", "me"):
        run = run_host(own_fmus / fmi / "Stair.fmu", exe=c_host, interface=iface, step=0.5)
        assert run.returncode == 0 and "the FMU ended the simulation at t = 9 s" in run.log, run.log
        assert run.result["time"][-1] == 9.0 and run.result["counter"][-1] == 10
        assert np.array_equal(run.result["counter"], 1 + np.floor(run.result["time"]))


def test_bouncing_ball_state_events_in_the_host(own_fmus, c_host):
    """The host locates the impacts on steps of its own method: at the output points the
    height is the closed-form flight within the tolerance."""
    from fmpy import read_model_description

    from tests.test_conformance_corpus import bouncing_ball_times

    path = own_fmus / "fmi3" / "BouncingBall.fmu"
    times = bouncing_ball_times(read_model_description(str(path)), 4.0)
    run = run_host(path, exe=c_host, interface="me", tolerance=1e-10, stop_time=4.0, step=0.01)
    assert run.returncode == 0, run.log
    assert np.array_equal(run.result["bounces"], np.searchsorted(times, run.result["time"], side="right"))
    first = run.result["time"] < times[0]
    assert np.allclose(run.result["h"][first], 1.0 - 0.5 * 9.81 * run.result["time"][first] ** 2, atol=1e-9)
    assert np.all(run.result["h"][run.result["time"] > times[-1]] == 0.0)  # at rest


@pytest.mark.parametrize("content, message", [
    ("time,Nope\n0,1\n", r"in\.csv:1: column 'Nope' is not a variable of the FMU"),
    ("time,Int32_output\n0,1\n", r"in\.csv:1: column 'Int32_output' is not an input of the FMU"),
    ("time,Int32_input\n0,1\n2,3\n1,4\n", r"in\.csv:4: time 1 s is before the previous row's 2 s"),
    ("time,Int32_input\n0,1.5\n", r"in\.csv:2: column 'Int32_input': '1\.5' is not a Int32 value"),
    ("time,Int32_input\n0,1,2\n", r"in\.csv:2: 3 fields, the header has 2"),
    ("t,Int32_input\n0,1\n", r"in\.csv:1: the first column must be 'time'"),
])
def test_a_bad_input_file_is_refused_naming_the_line(own_fmus, c_host, tmp_path, content, message):
    csv = tmp_path / "in.csv"
    csv.write_text(content)
    run = run_host(own_fmus / "fmi3" / "Feedthrough.fmu", exe=c_host, inputs=csv)
    assert run.returncode == 2 and run.result is None
    assert re.search(message, run.log), run.log


@pytest.mark.parametrize("options, message", [
    ({"start": {"nope": 1}}, r"--start: no variable 'nope' in modelDescription\.xml"),
    ({"start": {"Int8_input": 300}}, r"--start: 'Int8_input' takes 1 Int8 value, got \"300\""),
    ({"interface": "me", "step": -1.0}, r"--step: '-1\.0' is not a positive number"),
    ({"output_variables": ["missing"]}, r"--output-variables: no variable 'missing'"),
])
def test_bad_options_are_refused_naming_them(own_fmus, c_host, options, message):
    run = run_host(own_fmus / "fmi3" / "Feedthrough.fmu", exe=c_host, **options)
    assert run.returncode == 2 and re.search(message, run.log), run.log


def test_fmus_it_cannot_run_are_refused_with_the_reason(own_fmus, c_host, tmp_path):
    run = run_host(own_fmus / "fmi3" / "Ticker.fmu", exe=c_host)
    assert run.returncode == 2 and "only Scheduled Execution" in run.log
    d = extract(own_fmus / "fmi2" / "Dahlquist.fmu", tmp_path / "d")
    for lib in (d / "binaries").rglob("*.so"):
        lib.rename(lib.with_suffix(".dll"))
    proc = subprocess.run(host_command(c_host, d), check=False, capture_output=True, text=True)
    assert proc.returncode == 2 and "binaries/linux64/Dahlquist.so is not in the FMU" in proc.stderr


def test_a_failing_fmu_keeps_the_rows_before_it(own_fmus, c_host, tmp_path):
    """BouncingBall refuses e > 1 at the end of initialization: exit 1, the message of the
    FMU and the call that failed; an output file with the header only."""
    out = tmp_path / "out.csv"
    d = extract(own_fmus / "fmi2" / "BouncingBall.fmu", tmp_path / "bb")
    proc = subprocess.run(host_command(c_host, d, start={"e": 1.5}, output_file=out), check=False, capture_output=True,
                          text=True)
    assert proc.returncode == 1
    assert "0 <= e <= 1" in proc.stderr and "fmi2ExitInitializationMode returned Error at t = 0 s" in proc.stderr
    assert read_output(out).dtype.names == ("time", "h", "v", "bounces") and len(read_output(out)) == 0
