"""The fourth foreign test plant of this project, ``LcoPouchEcm`` (issue 20, item 6): a
LiCoO2|graphite pouch cell written in C as an FMI 2.0 Model Exchange FMU only, built by
``cosim.exchange.pfmu.build_fmu`` with the system C compiler, with steep ends beyond its
3.0-4.2 V window and its own names and units (mA positive on charge, degC, degF, mW, %).

Claims: the model description passes ``fmpy.validate_fmu`` with no message and declares
Model Exchange only; the port map without an ``interface`` key integrates it (as
FmuBlock picks it), and ``interface = "cs"`` is a clear error; the master's ME
integrator reproduces an independent transcription of the plant's equations integrated
by scipy's ``solve_ivp`` (Radau, rtol 1e-10) over charge, rest, fault heat, a coolant
step and discharge, through the map's conversions; the OCV is at least 50 V per unit of
SOC steep beyond both ends of the window, measured through the terminal voltage; the
truth sidecar matches the plant (window ends, 1 s resistance); bad parameters and a
state outside the model's range are errors that say what and when.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.blocks import Signal
from cosim.errors import FmuError
from cosim.exchange.pfmu import BuildError, build_fmu
from cosim.exchange.portmap import PlantMap
from cosim.master import CosimError, System

ROOT = Path(__file__).resolve().parents[1]
DIR = ROOT / "models" / "foreign" / "lco_pouch"
SOURCE, MAP, TRUTH = DIR / "LcoPouchEcm.c", DIR / "LcoPouchEcm.toml", DIR / "LcoPouchEcm_truth.toml"
T25 = 298.15


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(SOURCE, tmp_path_factory.mktemp("lco") / "LcoPouchEcm.fmu")


@pytest.fixture(scope="module")
def truth():
    return tomllib.loads(TRUTH.read_text())["truth"]


@pytest.fixture(scope="module")
def params(fmu):
    md = read_model_description(str(fmu))
    return {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}


def _run(fmu, profile, t_end, soc0, T0=T25, step=1.0, **fmu_kw):
    """The plant through its map, canonical inputs ``profile(t) -> (I [A], T_inf [K], f [W])``."""
    pm = PlantMap.load(MAP)
    mp = pm.instantiate(fmu, soc0=soc0, T0=T0, **fmu_kw)
    s = System(step)
    s.add(mp.block)
    for k, (sig, unit) in enumerate((("I", "A"), ("T_inf", "K"), ("f", "W"))):
        s.add(Signal(f"u{k}", lambda t, k=k: profile(t)[k], sig, unit))
        mp.connect_input(s, f"u{k}.{sig}", sig)
    r = s.run(t_end)
    return r.time, {x: np.asarray(mp.signal(r, x)) for x in ("V_t", "T", "SOC")}, mp


# ---- the FMU ------------------------------------------------------------------------------
def test_model_description_validates_and_declares_model_exchange_only(fmu):
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.coSimulation is None and md.modelExchange is not None
    assert md.numberOfEventIndicators == 0 and len(md.derivatives) == 4
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["cellCurrent"] == "mA" and units["coolantTemperature"] == "degF"
    assert units["faultHeat"] == "mW" and units["cellTemperature"] == "degC"
    assert units["nominalCapacity"] == "mAh" and units["stateOfCharge"] == "%"


def test_port_map_picks_model_exchange_as_fmublock_does(fmu, tmp_path):
    pm = PlantMap.load(MAP)
    assert pm.interface is None and pm.interface_of(fmu) == "me"
    assert not [f for f in pm.findings(fmu) if f.level == "error"]
    assert pm.instantiate(fmu, soc0=0.5).block.interface == "me"
    bad = tmp_path / "cs.toml"
    bad.write_text(MAP.read_text().replace('name = "LcoPouchEcm"', 'name = "LcoPouchEcm"\ninterface = "cs"'))
    errors = [f for f in PlantMap.load(bad).findings(fmu) if f.level == "error"]
    assert len(errors) == 1 and errors[0].key == "[plant]"
    assert "no Co-Simulation interface" in errors[0].message and "remove the line" in errors[0].message


def test_a_broken_c_source_is_a_build_error_naming_it(tmp_path):
    d = tmp_path / "broken"
    d.mkdir()
    for f in ("modelDescription.xml", "LcoPouchEcm_tables.h"):
        (d / f).write_bytes((DIR / f).read_bytes())
    (d / "LcoPouchEcm.c").write_text(SOURCE.read_text().replace("return fmi2OK;\n}", "return fmi2OK\n}", 1))
    with pytest.raises(BuildError, match=r"LcoPouchEcm\.c"):
        build_fmu(d / "LcoPouchEcm.c", tmp_path / "x.fmu")
    assert not (tmp_path / "x.fmu").exists()


# ---- the equations, integrated by the master vs solve_ivp ---------------------------------
def _profile(t):
    """Canonical inputs: rest, 1C charge, rest, 5 W fault, coolant +10 K, 1.5C discharge."""
    I = -2.28 if 60.0 <= t < 1860.0 else (3.42 if 3000.0 <= t < 3600.0 else 0.0)
    T_inf = T25 + (10.0 if t >= 2700.0 else 0.0)
    f = 5.0 if 2400.0 <= t < 2700.0 else 0.0
    return I, T_inf, f


def _reference(params, truth, soc0, t_grid):
    """The plant's equations (LcoPouchEcm.c docstring) in SI, own transcription, by
    solve_ivp step by step with the inputs held over each step."""
    from scipy.integrate import solve_ivp

    p = params
    soc_tab, ocv_tab = np.asarray(truth["soc"]), np.asarray(truth["ocv_V"])
    mu_tab = np.asarray(truth["dOCV_dT_mV_per_K"]) * 1e-3
    Q = p["nominalCapacity"] * 3.6

    def ocv(s):
        if s < 0.0:
            return ocv_tab[0] + 80.0 * s
        if s > 1.0:
            return ocv_tab[-1] + 60.0 * (s - 1.0)
        return float(np.interp(s, soc_tab, ocv_tab))

    def mu(s):
        return float(np.interp(min(max(s, 0.0), 1.0), soc_tab, mu_tab))

    def r0(T):
        return p["seriesResistance"] * math.exp(p["activationTemperature"] * (1.0 / T - 1.0 / T25))

    def volt(x, i):
        s, vf, vs, T = x
        return ocv(s) + (T - T25) * mu(s) + vf + vs + i * r0(T)

    x = np.array([soc0, 0.0, 0.0, T25])
    out = []
    for k, t in enumerate(t_grid):
        I, T_inf, f = _profile(t)
        i = -I  # the plant's current is positive on charge
        out.append((volt(x, i), x[3], x[0]))
        if k + 1 == len(t_grid):
            break

        def rhs(_t, y, i=i, T_inf=T_inf, f=f):
            s, vf, vs, T = y
            heat = i * (vf + vs) + i * i * r0(T) + i * T * mu(s) + f - p["coolingConductance"] * (T - T_inf)
            return [i / Q, (p["fastResistance"] * i - vf) / p["fastTimeConstant"],
                    (p["slowResistance"] * i - vs) / p["slowTimeConstant"], heat / p["heatCapacity"]]

        x = solve_ivp(rhs, (t, t_grid[k + 1]), x, method="Radau", rtol=1e-10, atol=1e-12).y[:, -1]
    return np.array(out)


def _input_held(t):
    """Samples where the current did not change at t_k: there the plant's V_t sample (read
    after the step that ended at t_k, so with the previous interval's current through R0)
    equals V(x(t_k), I(t_k)) of the reference."""
    return np.array([x == 0.0 or _profile(x)[0] == _profile(x - 1.0)[0] for x in t])


def test_master_me_integration_matches_solve_ivp(fmu, params, truth):
    """States (T, SOC) at every sample, the terminal voltage where the current was held."""
    t_end = 3600.0
    t, sig, _ = _run(fmu, _profile, t_end, soc0=0.3, rtol=1e-9, atol=1e-12)
    ref = _reference(params, truth, 0.3, t)
    err_T = np.abs(sig["T"] - ref[:, 1]).max()
    err_soc = np.abs(sig["SOC"] - ref[:, 2]).max()
    assert err_soc < 1e-9 and err_T < 1e-6, (err_soc, err_T)
    same = _input_held(t)
    err_V = np.abs(sig["V_t"][same] - ref[same, 0]).max()
    assert err_V < 1e-7, err_V
    # and the physics happened: charged 0.5 of SOC, heated by the fault, cooled again
    assert sig["SOC"][1860] == pytest.approx(0.3 + 2.28 * 1800.0 / 8208.0, abs=1e-6)
    assert sig["T"][2700] - sig["T"][2400] > 10.0


def test_default_integrator_settings_are_accurate_for_the_controller(fmu, params, truth):
    """The studies run the plant with FmuBlock's default ME settings (rtol 1e-6): the
    voltage stays within 0.05 mV of the reference (the controller's margin is 2 mV)."""
    t, sig, _ = _run(fmu, _profile, 2000.0, soc0=0.3)
    ref = _reference(params, truth, 0.3, t)
    same = _input_held(t)
    assert np.abs(sig["V_t"][same] - ref[same, 0]).max() < 5e-5
    assert np.abs(sig["SOC"] - ref[:, 2]).max() < 1e-7


# ---- steep ends -------------------------------------------------------------------------------
@pytest.mark.parametrize("end", ["empty", "full"])
def test_ocv_is_at_least_50_V_per_unit_soc_steep_beyond_the_window(fmu, truth, end):
    """A C/10 current through the end of the window: dV_t/dSOC beyond it (SOC from the
    plant's output) is the OCV slope up to the RC drift (< 0.3 V per unit SOC here)."""
    c10 = 0.228
    if end == "empty":
        soc0, I = 0.01, c10
    else:
        soc0, I = 0.99, -c10
    t_end = 0.016 * 8208.0 / c10
    _, sig, _ = _run(fmu, lambda t: (I, T25, 0.0), t_end, soc0=soc0)
    soc, V = sig["SOC"], sig["V_t"]
    beyond = (soc < -0.002) & (soc > -0.005) if end == "empty" else (soc > 1.002) & (soc < 1.005)
    inside = (soc > 0.002) & (soc < 0.008) if end == "empty" else (soc < 0.998) & (soc > 0.992)
    slope = np.polyfit(soc[beyond], V[beyond], 1)[0]
    slope_in = np.polyfit(soc[inside], V[inside], 1)[0]
    assert slope >= 50.0, slope
    assert slope > 2.0 * slope_in  # the end is steeper than the window's own end
    print(f"{end}: dV/dSOC {slope_in:.1f} V inside, {slope:.1f} V beyond the window")


# ---- the truth sidecar against the plant ------------------------------------------------------
def test_truth_sidecar_matches_the_plant(fmu, truth):
    for soc0, V_end in ((0.0, truth["V_min_V"]), (1.0, truth["V_max_V"])):
        _, sig, _ = _run(fmu, lambda t: (0.0, T25, 0.0), 5.0, soc0=soc0)
        assert sig["V_t"][0] == pytest.approx(V_end, abs=1e-9)  # the window's ends: SOC 0, 1
    # the 1 s resistance: a 1C charge step from rest at SOC 0.5 (the FMU's units: mA on charge)
    one_C = truth["capacity_C"] / 3600.0
    t, sig, _ = _run(fmu, lambda t: (-one_C if t >= 10.0 else 0.0, T25, 0.0), 11.0, soc0=0.5,
                     rtol=1e-10, atol=1e-12)
    k = int(np.flatnonzero(t == 10.0)[0])
    docv = float(np.interp(sig["SOC"][k + 1], truth["soc"], truth["ocv_V"])
                 - np.interp(sig["SOC"][k], truth["soc"], truth["ocv_V"]))
    R_1s = (sig["V_t"][k + 1] - sig["V_t"][k] - docv) / one_C
    assert R_1s == pytest.approx(truth["R0_ohm"], rel=1e-4)
    assert truth["capacity_C"] == pytest.approx(2280.0 * 3.6)


# ---- errors ------------------------------------------------------------------------------------
def test_bad_parameter_is_refused_naming_it(fmu):
    pm = PlantMap.load(MAP)
    mp = pm.instantiate(fmu, soc0=0.5, start={"heatCapacity": 0.0})
    s = System(1.0)
    s.add(mp.block)
    with pytest.raises((FmuError, CosimError), match="heatCapacity must be positive"):
        s.run(2.0)


def test_state_leaving_the_model_range_is_an_error_with_the_time(fmu):
    """Discharging past SOC -0.05 (4 V below the window): the FMU refuses the step."""
    with pytest.raises((FmuError, CosimError), match=r"left the model's range at t = .*soc = -0\.05"):
        _run(fmu, lambda t: (10.0, T25, 0.0), 300.0, soc0=0.02)
