"""The plant FMU (models/battery) against the paper's equations and the FMI standard."""
from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, simulate_fmu
from fmpy.validation import validate_fmu

from _plant import AGING, INPUTS, STATES, Plant, aging_parameters, profile, run_fmu, run_reference
from cosim import build
from cosim.cell import NOMINAL

# Co-Simulation vs solve_ivp (DOP853, rtol 1e-12) with inputs held over each step:
# absolute tolerances per state [SOC, V_c (V), T (K), theta (1/C), R (Ohm)].
CS_TOL = np.array([1e-9, 1e-9, 1e-4, 1e-15, 1e-12])


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_validate_fmu_reports_nothing(battery_fmus, version):
    assert validate_fmu(str(battery_fmus[version])) == []


@pytest.mark.parametrize("h", [1.0, 10.0, 300.0])
def test_co_simulation_matches_solve_ivp(battery_fmu, h):
    t_end = 3600.0
    _, x = run_fmu(battery_fmu, t_end, h)
    _, x_ref = run_reference(t_end, h)
    err = np.abs(x - x_ref).max(axis=0)
    assert np.all(err < CS_TOL), dict(zip(STATES, err))
    # the profile really exercised the model: charge, temperature rise, aging
    assert x[:, 0].max() > 0.75 and x[:, 2].max() > 305.0
    assert abs(x[-1, 3] - x[0, 3]) > 1e-9 and abs(x[-1, 4] - x[0, 4]) > 1e-6


def test_variable_step_sizes_match_reference(battery_fmu):
    """Steps that change from call to call (0.5 s .. 450 s) on the same reference grid."""
    steps = [0.5, 1.5, 7.0, 450.0, 3.0, 120.0, 0.25, 300.0, 17.75] * 3
    grid = np.concatenate([[0.0], np.cumsum(steps)])

    def held(t):  # inputs held over each variable-size step
        return profile(grid[np.searchsorted(grid, t, side="right") - 1])

    x0 = (0.3, 0.0, 298.15, NOMINAL.theta0, NOMINAL.R0_ohm)
    plant = Plant(battery_fmu, {**dict(zip(STATES, x0)), **aging_parameters(AGING)})
    try:
        for t, h in zip(grid[:-1], steps):
            plant.set(**dict(zip(INPUTS, held(t))))
            plant.step(t, h)
        x = np.array(plant.get(*STATES))
    finally:
        plant.close()
    from scipy.integrate import solve_ivp

    y = np.array(x0, dtype=float)
    for t, h in zip(grid[:-1], steps):
        I, T_inf, f, dod = held(t)
        y = solve_ivp(lambda _t, z: NOMINAL.derivatives(z, I, T_inf, f, dod, AGING), (t, t + h), y,
                      method="DOP853", rtol=1e-12, atol=1e-12 * np.array([1, 0.1, 300, 2.5e-4, 0.025])).y[:, -1]
    assert np.all(np.abs(x - y) < CS_TOL), dict(zip(STATES, np.abs(x - y)))


def _me_run(path, t_end):
    """fmpy's CVode on the Model Exchange interface with step inputs."""
    knots = np.arange(0.0, t_end, 10.0)  # inputs held over 10 s, as in run_reference
    rows = []
    for t in knots:  # piecewise constant: each change as two rows at the same time
        u = profile(t) + (NOMINAL.theta0, NOMINAL.R0_ohm)
        if rows:
            rows.append((t,) + rows[-1][1:])
        rows.append((t, *u))
    rows.append((t_end,) + rows[-1][1:])
    names = INPUTS + ("theta_ext", "R_ext")
    signals = np.array(rows, dtype=[("time", float)] + [(n, float) for n in names])
    start = {"SOC": 0.3, **aging_parameters(AGING)}
    return simulate_fmu(str(path), fmi_type="ModelExchange", stop_time=t_end, input=signals,
                        start_values=start, output=list(STATES), output_interval=10.0,
                        relative_tolerance=1e-9, record_events=False)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_model_exchange_cvode_matches_reference(battery_fmus, version):
    t_end = 3600.0
    res = _me_run(battery_fmus[version], t_end)
    _, x_ref = run_reference(t_end, 10.0, rtol=1e-10)
    x = np.column_stack([res[n] for n in STATES])[: len(x_ref)]
    assert np.allclose(res["time"][: len(x_ref)], np.arange(len(x_ref)) * 10.0)
    # CVode (rtol 1e-9) through fmpy's input handling: looser than the CS integrator
    tol = np.array([2e-6, 2e-6, 2e-3, 1e-12, 1e-9])
    err = np.abs(x - x_ref).max(axis=0)
    assert np.all(err < tol), dict(zip(STATES, err))


def test_fmi2_and_fmi3_give_the_same_results(battery_fmus):
    _, x2 = run_fmu(battery_fmus["2.0"], 1800.0, 5.0)
    _, x3 = run_fmu(battery_fmus["3.0"], 1800.0, 5.0)
    assert np.array_equal(x2, x3)


def test_charge_sign_and_coulomb_count(battery_fmu):
    """I = -1 A (charge) for 100 s raises SOC by exactly 100*theta."""
    plant = Plant(battery_fmu, {"SOC": 0.5})
    try:
        plant.set(I=-1.0)
        for k in range(100):
            plant.step(float(k), 1.0)
        soc, theta = plant.get("SOC", "theta")
    finally:
        plant.close()
    assert soc - 0.5 == pytest.approx(100.0 * NOMINAL.theta0, rel=1e-10)


def test_steady_state_thermal_balance(battery_fmu):
    """Fault heat only: h*A*(T - T_inf) = f at steady state (20 thermal time constants)."""
    plant = Plant(battery_fmu, {"SOC": 0.5})
    try:
        plant.set(I=0.0, f=2.0, T_inf=293.15)
        plant.step(0.0, 20 * NOMINAL.mCp_J_per_K / NOMINAL.hA_W_per_K)
        T, q_cool = plant.get("T", "Q_cooling")
    finally:
        plant.close()
    assert q_cool == pytest.approx(2.0, rel=1e-7)
    assert T - 293.15 == pytest.approx(2.0 / NOMINAL.hA_W_per_K, rel=1e-7)


def test_periodic_energy_balance_with_current(battery_fmu):
    """Symmetric +-2 A square wave: over periods at periodic steady state the mean heat
    removed equals the mean heat generated (T periodic, so mean dT/dt = 0)."""
    plant = Plant(battery_fmu, {"SOC": 0.7})
    period, h = 40, 1.0
    try:
        plant.set(f=0.5)
        t = 0.0
        gen, cool = [], []
        for k in range(30000):
            plant.set(I=2.0 if (k // (period // 2)) % 2 else -2.0)
            plant.step(t, h)
            t += h
            if k >= 30000 - 50 * period:
                q_irr, q_rev, q_f, q_c = plant.get("Q_irreversible", "Q_reversible", "Q_fault", "Q_cooling")
                gen.append(q_irr + q_rev + q_f)
                cool.append(q_c)
    finally:
        plant.close()
    # sampled at step ends (not exact quadrature): agreement to a fraction of a percent
    assert np.mean(cool) == pytest.approx(np.mean(gen), rel=5e-3)
    assert np.mean(gen) > 0.5  # Joule heat is present on top of the fault heat


def test_terminal_voltage_and_heat_outputs(battery_fmu):
    """Eq. (3) and the heat terms against cosim.cell at one operating point."""
    plant = Plant(battery_fmu, {"SOC": 0.63, "V_c": 0.05, "T": 305.0})
    try:
        plant.set(I=-1.7, f=1.25)
        v_t, ocv, q_irr, q_rev, q_f = plant.get("V_t", "OCV", "Q_irreversible", "Q_reversible", "Q_fault")
    finally:
        plant.close()
    assert ocv == pytest.approx(float(NOMINAL.ocv(0.63)), abs=1e-12)
    assert v_t == pytest.approx(float(NOMINAL.terminal_voltage(0.63, 0.05, -1.7, NOMINAL.R0_ohm)), abs=1e-12)
    ref = NOMINAL.heat_terms(0.63, 0.05, 305.0, -1.7, NOMINAL.R0_ohm, 1.25)
    assert (q_irr, q_rev, q_f) == pytest.approx(tuple(float(x) for x in ref), abs=1e-12)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_state_save_restore_and_serialization_reproduce_a_continued_run(battery_fmus, version):
    path = battery_fmus[version]

    def run(plant, t0, n):
        out = []
        for k in range(n):
            t = t0 + k * 2.0
            plant.set(**dict(zip(INPUTS, profile(t))))
            plant.step(t, 2.0)
            out.append(plant.get(*STATES, "V_t"))
        return np.array(out)

    a = Plant(path, {"SOC": 0.3})
    b = Plant(path, {"SOC": 0.9})  # a different instance that receives a's state
    try:
        run(a, 0.0, 400)
        state = a.fmu.getFMUState() if version == "3.0" else a.fmu.getFMUstate()
        first = run(a, 800.0, 300)
        if version == "2.0":
            a.fmu.setFMUstate(state)
            blob = a.fmu.serializeFMUstate(state)
            b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
        else:
            a.fmu.setFMUState(state)
            blob = a.fmu.serializeFMUState(state)
            b.fmu.setFMUState(b.fmu.deserializeFMUState(blob))
        again = run(a, 800.0, 300)
        other = run(b, 800.0, 300)
    finally:
        a.close()
        b.close()
    assert np.array_equal(first, again)
    assert np.array_equal(first, other)


def _assert_error(plant, fn, *, contains):
    with pytest.raises(Exception):
        fn()
    assert any(status >= 3 and contains in msg for status, msg in plant.messages), plant.messages


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_bad_inputs_give_error_status_and_message(battery_fmus, version):
    path = battery_fmus[version]
    # NaN and Inf inputs
    for bad in (float("nan"), float("inf")):
        p = Plant(path, {"SOC": 0.5})
        try:
            _assert_error(p, lambda: p.set(I=bad), contains="I = ")
        finally:
            p.close()
    # non-positive capacity (theta) and heat capacity, at the end of initialization
    for start, text in (({"theta": -1e-4}, "capacity"), ({"m": 0.0}, "heat capacity"),
                        ({"SOC": 1.5}, "over-charged")):
        p = Plant(path, instantiate_only=True)
        try:
            _assert_error(p, lambda: p.initialize(start), contains=text)
        finally:
            p.fmu.freeInstance()
            shutil.rmtree(p.dir, ignore_errors=True)
    # SOC leaving [0, 1] beyond the tolerance during a step: over-discharge
    p = Plant(path, {"SOC": 0.02})
    try:
        p.set(I=5.0)
        _assert_error(p, lambda: [p.step(float(k), 10.0) for k in range(0, 100, 10)], contains="over-discharged")
    finally:
        p.close()
    # external aging with a non-positive capacity input
    p = Plant(path, {"SOC": 0.5}, booleans={"use_external_aging": True})
    try:
        _assert_error(p, lambda: (p.set(theta_ext=0.0), p.step(0.0, 1.0)), contains="theta_ext")
    finally:
        p.close()


def test_external_aging_drives_theta_and_R(battery_fmu):
    """use_external_aging: theta and R follow the inputs set between steps."""
    p = Plant(battery_fmu, {"SOC": 0.5, "K_theta2": 1e-6}, booleans={"use_external_aging": True})
    try:
        p.set(theta_ext=1.0 / 3000.0, R_ext=0.04, I=1.0)
        p.step(0.0, 100.0)
        soc, theta, R, v_t, cap = p.get("SOC", "theta", "R", "V_t", "capacity_Ah")
    finally:
        p.close()
    assert theta == 1.0 / 3000.0 and R == 0.04  # K_theta2 is ignored in this mode
    assert soc == pytest.approx(0.5 - 100.0 / 3000.0, rel=1e-10)
    assert cap == pytest.approx(3000.0 / 3600.0)
    assert v_t == pytest.approx(float(NOMINAL.ocv(soc)) - p_vc(100.0, 1.0) - 0.04, abs=1e-9)


def p_vc(t, I):
    """Eq. (2) closed form from V_c(0) = 0 under constant current."""
    R1 = NOMINAL.R1_ohm
    return I * R1 * (1.0 - np.exp(-t / NOMINAL.tau_RC_s))


def test_rc_pair_closed_form(battery_fmu):
    p = Plant(battery_fmu, {"SOC": 0.8})
    try:
        p.set(I=2.0)
        p.step(0.0, 500.0)
        (v_c,) = p.get("V_c")
    finally:
        p.close()
    assert v_c == pytest.approx(p_vc(500.0, 2.0), rel=1e-9)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_rebuild_from_fmu_sources(battery_fmus, version, tmp_path):
    """The FMU's sources rebuild into a working binary with fmpy's CMake build."""
    from fmpy.build import build_platform_binary

    unzip = Path(extract(str(battery_fmus[version]), unzipdir=str(tmp_path / "fmu")))
    shutil.rmtree(unzip / "binaries")
    build_dir = tmp_path / "cmake"
    build_dir.mkdir()
    build_platform_binary(unzip, build_dir=build_dir)
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for f in unzip.rglob("*"):
            if f.is_file():
                zf.write(f, f.relative_to(unzip).as_posix())
    _, x_new = run_fmu(rebuilt, 600.0, 10.0)
    _, x_old = run_fmu(battery_fmus[version], 600.0, 10.0)
    assert np.allclose(x_new, x_old, rtol=1e-12, atol=1e-14)


def test_reference_result_of_the_default_experiment(battery_fmu):
    """Regression against the committed cross-check result (models/battery/*_ref.csv)."""
    ref = np.genfromtxt(build.MODELS_DIR / "battery" / "Battery_ref.csv", delimiter=",", names=True)
    res = build.simulate_reference(battery_fmu)[:: build.REFERENCE_DECIMATION]
    for name in ref.dtype.names:
        assert np.allclose(res[name], ref[name], rtol=1e-9, atol=1e-12), name


def test_build_skips_when_unchanged(battery_fmu):
    before = battery_fmu.stat().st_mtime_ns
    assert build.build_fmu("battery", "2.0") == battery_fmu
    assert battery_fmu.stat().st_mtime_ns == before
