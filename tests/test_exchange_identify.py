"""``cosim identify``: a foreign plant characterised by cell-lab experiments in
co-simulation, checked against the plant's true parameters (the test plants' truth
sidecars, which the controller never reads).

Claims (issue 11): capacity within 1 %, R0 within 5 %, heat capacity and hA within 5 %,
OCV RMS error within 5 mV; the entropic coefficient identified where the rest voltage
depends on temperature (NMC plant) and zeros with a warning where it does not (LFP ECM);
a second RC pair's gain is reported; the cell file loads with ``cosim.cell.load_cell``
and names each value's source; bad input (missing/unknown [limits] keys, a plant without
a voltage response) gets a message naming the file, key or variable, and the report of
what was measured so far is written. The PyBaMM plant is identified in the
``foreign-plants`` study test.
"""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from cosim.cell import load_cell
from cosim.cli import main
from cosim.exchange.identify import IdentificationError, identify
from cosim.exchange.portmap import PlantMap, PortMapError
from cosim.scenarios.foreign_plants import BOUNDS, PLANTS, build_plant, compare_to_truth, load_truth
from _plant import OWN_PORT_MAP

ECM_MAP = PLANTS["ecm2rc"][2]
NMC_MAP = PLANTS["nmc811"][2]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("ident_fmus")
    return {n: build_plant(n, d) for n in ("ecm2rc", "nmc811")}


@pytest.fixture(scope="module")
def identified(fmus, tmp_path_factory):
    d = tmp_path_factory.mktemp("ident_out")
    out = {}
    for n in fmus:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ident = identify(fmus[n], PLANTS[n][2], d / f"{n}_cell.toml")
        out[n] = ident
    return out


@pytest.mark.parametrize("name", ["ecm2rc", "nmc811"])
def test_identified_parameters_match_the_plant(identified, name):
    ident = identified[name]
    err = compare_to_truth(ident.cell_path, load_truth(name))
    for key in ("capacity_rel", "R0_rel", "mCp_rel", "hA_rel"):
        assert abs(err[key]) <= BOUNDS[key], (key, err)
    assert err["ocv_rms_mV"] <= BOUNDS["ocv_rms_mV"], err
    # tighter than the acceptance bound on these noise-free ECMs: what the method achieves
    assert abs(err["capacity_rel"]) < 0.002 and abs(err["R0_rel"]) < 0.002, err
    # no OCV hysteresis in these plants: none resolved, the pulse fits without the term
    assert not ident.hysteresis.detected and ident.rc1.hyst_gamma is None
    assert abs(ident.hysteresis.M_V) < ident.hysteresis.floor_V


@pytest.mark.parametrize("name", ["ecm2rc", "nmc811"])
def test_every_experiment_stays_inside_the_voltage_window(identified, name):
    """Issue 20: every current of every experiment passes the cycler's limiter: no
    measured sample leaves [V_min - 2 mV, V_max + 2 mV] (before it: the coarse CC-CV
    cycle reached V_max + 132 mV on the LFP variant), and the report states the largest
    excursion."""
    ident = identified[name]
    lo, hi = ident.limits["V_min_V"], ident.limits["V_max_V"]
    for run in ident.runs.values():
        assert run.V.max() <= hi + 2e-3 and run.V.min() >= lo - 2e-3, (run.name, run.V.min(), run.V.max())
    over, under = ident.excursion_V
    assert over == pytest.approx(max(r.V.max() for r in ident.runs.values()) - hi)
    assert under == pytest.approx(lo - min(r.V.min() for r in ident.runs.values()))
    s = ident.summary()
    assert s["V_over_max_mV"] == pytest.approx(over * 1e3) and s["V_under_min_mV"] == pytest.approx(under * 1e3)
    report = (Path(ident.cell_path).parent / ident.report_name).read_text()
    assert f"{max(over, under) * 1e3:+.2f} mV" in report and "Largest excursion" in report
    # the CV phases end on the measured voltage at the window's edges (within the bound):
    # the low-rate CC-CV discharge ends at V_min, the charge at V_max
    run = ident.runs["slow"]
    for cv, edge in (("slow_dis_cv", lo), ("slow_ch_cv", hi)):
        a, b = run.span(cv)
        assert abs(run.V[b] - edge) < 5e-3, (cv, run.V[b], edge)


def test_cycler_refuses_a_cv_phase_off_its_window():
    from cosim.cycler import Cycler, Phase

    cv = Phase("cv", "cv", v_limit=3.6, i_cut=0.01)
    with pytest.raises(ValueError, match="'cv': a CV phase holds the edge of the voltage window"):
        Cycler("c", [cv], 298.15)
    with pytest.raises(ValueError, match=r"'cv': CV at 3\.6 V, but the window is \(2\.5, 4\.2\) V"):
        Cycler("c", [cv], 298.15, window=(2.5, 4.2))
    with pytest.raises(ValueError, match="unknown kind 'pulse'"):
        Cycler("c", [Phase("p", "pulse")], 298.15)


def test_cycler_cc_phase_ends_where_the_limiter_binds():
    """A CC charge into a cell whose voltage rises ever faster (no model, a cell lab's
    first cycle): the phase ends when the limiter would cut the current - before V_max,
    and the CV phase after it holds V_max within the bound."""
    import math

    from cosim.cycler import Cycler, Phase

    R, Q, I = 0.05, 3600.0, -1.0  # Ohm, C, A
    phases = [Phase("cc", "cc", current=I, v_limit=4.2, max_s=7200.0),
              Phase("cv", "cv", v_limit=4.2, i_cut=0.02, max_s=7200.0)]
    cyc = Cycler("c", phases, 298.15, window=(3.0, 4.2))
    q, V = 0.0, 4.0
    out = cyc.start(0.0, (V, 298.15, 0.0, 0.0))
    Vs, Is, ks = [], [], []
    for k in range(4000):
        I_now = out[0]
        q -= I_now  # 1 s steps
        V = 3.9 + 0.25 * (q / Q) + 1e-3 * math.exp(min(q / (0.02 * Q), 50.0)) - I_now * R
        out = cyc.step(float(k + 1), 1.0, (V, 298.15, 0.0, 0.0))
        Vs.append(V)
        Is.append(out[0])
        ks.append(out[3])
        if out[3] < 0:
            break
    assert ks[-1] == -1.0  # finished
    Vs, ks = np.array(Vs), np.array(ks)
    assert Vs.max() <= 4.2 + 2e-3
    k_cv = int(np.argmax(ks == 1.0))
    assert Vs[k_cv] < 4.2 - 2e-3  # the CC phase ended before the limit was reached
    assert 4.2 - Vs[ks == 1.0].max() < 2e-3  # the CV phase brought it there


def test_entropic_coefficient_where_the_plant_shows_it(identified):
    nmc, ecm = identified["nmc811"], identified["ecm2rc"]
    assert nmc.entropy_identified
    err = compare_to_truth(nmc.cell_path, load_truth("nmc811"))
    truth = load_truth("nmc811")
    assert err["mu_rms_mV_per_K"] < 0.25 * np.abs(truth["dOCV_dT_mV_per_K"]).max()
    # the LFP ECM's rest voltage does not depend on T: zeros and a warning
    assert not ecm.entropy_identified
    assert np.all(load_cell(ecm.cell_path).mu_table_V_per_K == 0.0)
    assert any("dOCV/dT" in w and "zeros" in w for w in ecm.warnings)


def test_arrhenius_and_second_rc_are_reported(identified):
    ecm = identified["ecm2rc"]
    # plant: B = 2200 K on the series resistance; the 1 s resistance also holds the RC parts
    assert 1800.0 < ecm.arrhenius_K < 2400.0
    # two RC pairs (30 s and 2631 s in the plant) fit the pulses far better than one (the
    # two-pair residual, 0.5-0.7 mV, is that of the pseudo-OCV table under the pulses)
    assert ecm.rc2.rms_V < 0.25 * ecm.rc1.rms_V
    text = Path(ecm.cell_path).read_text()
    assert re.search(r"a second RC pair\s*\n# would give [\d.]+ mV \(\d+ % less", text)


def test_cell_file_names_the_sources_and_loads(identified, fmus):
    for n, ident in identified.items():
        text = Path(ident.cell_path).read_text()
        for key in ("capacity_C", "tau_RC_s", "C1_F", "R0_ohm", "cp_J_per_kgK", "h_W_per_m2K"):
            block = text.split(f"\n{key} =")[0].rsplit("\n\n", 1)[-1]
            assert f"identified from {fmus[n].name}" in block, key
        assert "fit residual" in text
        cell = load_cell(ident.cell_path)
        lim = PlantMap.load(PLANTS[n][2]).limits
        assert (cell.V_min_V, cell.V_max_V) == (lim["V_min_V"], lim["V_max_V"])
        rep = Path(ident.cell_path).with_name(Path(ident.cell_path).stem + "_report.md")
        body = rep.read_text()
        for fig in ("ocv", "pulses", "thermal", "entropy"):
            assert (rep.parent / f"{rep.stem}_{fig}.png").stat().st_size > 0
            assert f"{rep.stem}_{fig}.png" in body


def _map_variant(tmp_path, text_edit, name="map.toml"):
    p = tmp_path / name
    text = text_edit(ECM_MAP.read_text())
    p.write_text(text)
    return p


def test_missing_and_unknown_limits_name_file_and_key(fmus, tmp_path):
    no_vmax = _map_variant(tmp_path, lambda t: t.replace("V_max_V = 3.6\n", ""))
    with pytest.raises(PortMapError, match=r"map\.toml: \[limits\] V_max_V is required"):
        identify(fmus["ecm2rc"], no_vmax, tmp_path / "c.toml")
    typo = _map_variant(tmp_path, lambda t: t.replace("V_max_V = 3.6", "V_maxV = 3.6"), "typo.toml")
    with pytest.raises(PortMapError, match=r"typo\.toml \[limits\]: unknown key 'V_maxV' \(did you mean 'V_max_V'"):
        PlantMap.load(typo)
    # the CLI: the missing key given as a flag; a default rating is a warning
    only_v = _map_variant(tmp_path, lambda t: t.split("[limits]")[0] + "[limits]\nV_min_V = 2.0\n", "onlyv.toml")
    # a missing [limits] key is invalid input: exit status 2, before any experiment (issue 22)
    assert main(["identify", str(fmus["ecm2rc"]), "--map", str(only_v), "--out", str(tmp_path / "cli.toml"),
                 "--quiet"]) == 2
    assert not (tmp_path / "cli.toml").exists() and not (tmp_path / "cli_report.md").exists()
    assert main(["identify", str(fmus["ecm2rc"]), "--map", str(only_v), "--out", str(tmp_path / "cli.toml"),
                 "--limit", "V_max_V=3.6", "--quiet"]) == 0
    text = (tmp_path / "cli.toml").read_text()
    assert "# V_max_V: command line" in text
    assert "# I_charge_max_A: DEFAULT of the project cell" in text


def test_plant_without_voltage_response_is_refused_with_a_report(fmus, tmp_path):
    # V_t read from the cell temperature (a wrong variable): no response to the current
    bad = _map_variant(tmp_path, lambda t: t.replace('[outputs.V_t]\nvariable = "u_term"',
                                                     '[outputs.V_t]\nvariable = "t_cell"\nscale = 0.001\noffset = 3.2'))
    with pytest.raises(IdentificationError) as e:
        identify(fmus["ecm2rc"], bad, tmp_path / "bad.toml")
    msg = str(e.value)
    assert "no voltage response" in msg and "'t_cell'" in msg and "'i_chg'" in msg
    assert "map.toml" in msg
    report = tmp_path / "bad_report.md"
    assert report.exists() and "Identification stopped" in report.read_text()
    assert "| slow |" in report.read_text()  # what was measured is listed
    assert not (tmp_path / "bad.toml").exists()


def test_map_without_initial_entries_is_identified_by_positioning(fmus, tmp_path):
    """No [initial.*]: the pulse experiments first bring the cell to the SOC by charge
    counting from empty, and soak it at the second temperature; the entropic coefficient
    cannot be placed (zeros, a warning)."""
    text = ECM_MAP.read_text()
    text = text.split("[initial.SOC]")[0] + "[limits]" + text.split("[limits]")[1]
    p = tmp_path / "noinit.toml"
    p.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ident = identify(fmus["ecm2rc"], p, tmp_path / "noinit_cell.toml", pulse_socs=(0.5,))
    err = compare_to_truth(ident.cell_path, load_truth("ecm2rc"))
    assert abs(err["capacity_rel"]) <= BOUNDS["capacity_rel"] and abs(err["R0_rel"]) <= BOUNDS["R0_rel"], err
    assert abs(err["hA_rel"]) <= BOUNDS["hA_rel"] and abs(err["mCp_rel"]) <= BOUNDS["mCp_rel"], err
    # positioned by charge counting: the plant's true SOC at the pulse (test-only output)
    run = ident.runs["pulse SOC 0.5, 25.0 degC"]
    assert run.soc_plant[run.span("pulse")[0]] == pytest.approx(0.5, abs=0.005)
    assert {round(p.T_K - ident.T_ambient) for p in ident.pulses} == {0, 10}  # soaked at +10 K
    assert any("no [initial.SOC]" in w for w in ident.warnings)
    assert not ident.entropy_identified
    # the hysteresis test positioned by charge counting too: none in this plant
    assert not ident.hysteresis.detected and ident.rc1.hyst_gamma is None


# ---- the fits against independent computations ------------------------------------------------
def test_rc_fit_recovers_a_two_rc_response():
    """A 1C pulse response of R0 + two RC pairs computed in closed form (not with the fit's
    own recursion): the two-RC fit finds the pairs, the one-RC fit is worse."""
    from cosim.exchange.identify_fits import PulseFit, fit_rc

    h, I = 1.0, -1.0
    n_pulse, n = 900, 2700
    I_seq = np.where(np.arange(n) < n_pulse, I, 0.0)
    t = np.arange(n + 1) * h
    R0, pairs = 0.02, ((0.008, 30.0), (0.15, 2631.0))

    def rc(R, tau):  # closed form of a pulse of length n_pulse*h, then rest
        on = R * I * (1.0 - np.exp(-np.minimum(t, n_pulse * h) / tau))
        return np.where(t <= n_pulse * h, on, on[n_pulse] * np.exp(-(t - n_pulse * h) / tau))

    eta = R0 * np.concatenate([[0.0], I_seq]) + sum(rc(R, tau) for R, tau in pairs)
    p = PulseFit("synthetic", 0.5, 298.15, I, R0, t, eta, I_seq, h)
    two = fit_rc([p], 2)
    assert two.tau == pytest.approx((30.0, 2631.0), rel=1e-3)
    assert two.R == pytest.approx((0.008, 0.15), rel=1e-3)
    assert two.rms_V < 1e-6
    assert fit_rc([p], 1).rms_V > 1e-4


def test_thermal_fit_recovers_the_lumped_model():
    """Heater and coolant steps of mCp dT/dt = f - hA (T - T_inf), exact exponentials."""
    from cosim.exchange.identify_experiments import Phase, Run
    from cosim.exchange.identify_fits import fit_thermal

    mCp, hA, h = 43.37, 0.0792, 10.0
    tau = mCp / hA
    t = np.arange(0.0, 12000.0 + h, h)
    f = np.where((t >= 600) & (t < 4600), 1.0, 0.0)
    T_inf = np.where(t >= 8000, 308.15, 298.15)
    T = np.empty_like(t)
    T[0] = 298.15
    for k in range(1, len(t)):  # piecewise-constant inputs: exact step of the ODE
        target = T_inf[k - 1] + f[k - 1] / hA
        T[k] = target + (T[k - 1] - target) * np.exp(-h / tau)
    phase = np.select([t < 600, t < 4600, t < 8000], [0, 1, 2], 3)
    phases = [Phase("rest0", "rest"), Phase("heat", "rest"), Phase("cool", "rest"), Phase("warm", "rest")]
    run = Run("thermal", h, t, np.zeros_like(t), T, np.zeros_like(t), T_inf, f, phase, phases)
    fit = fit_thermal(run)
    assert fit.mCp == pytest.approx(mCp, rel=1e-6) and fit.hA == pytest.approx(hA, rel=1e-6)


def test_own_plant_gives_back_the_project_cell(battery_fmu, tmp_path):
    """This project's C plant has the controller's own structure (one RC pair): identifying
    it through an identity map gives back lfp_1p1ah.toml - on the SOC scale of the voltage
    window (its OCV table reaches 3.6 V at SOC 0.9925, so the window holds 99.25 % of Q)."""
    import math

    from cosim.cell import NOMINAL

    text = (ROOT_MAP_OWN + "\n[limits]\nV_min_V = 2.0\nV_max_V = 3.6\nI_charge_max_A = 4.356\n"
            "T_charge_max_K = 318.15\nT_safe_max_K = 323.15\n")
    p = tmp_path / "own.toml"
    p.write_text(text)
    ident = identify(battery_fmu, p, tmp_path / "own_cell.toml")
    c = load_cell(ident.cell_path)
    s_top = float(np.interp(3.6, NOMINAL.ocv_table_V, NOMINAL.soc_table))  # OCV(s_top) = V_max
    assert c.capacity_C == pytest.approx(NOMINAL.capacity_C * s_top, rel=2e-3)
    assert c.R0_ohm == pytest.approx(NOMINAL.R0_ohm + NOMINAL.R1_ohm * (1 - math.exp(-1 / NOMINAL.tau_RC_s)),
                                     rel=5e-3)
    assert c.tau_RC_s == pytest.approx(NOMINAL.tau_RC_s, rel=0.05)
    # R1 from the 900 s pulses on the pseudo-OCV (-5.1 %): the low-rate CV phases end at
    # V_min and V_max with the slow RC pair (2533 s) not relaxed, which shortens the SOC
    # scale the OCV change under a pulse is read on (before issue 20 the coarse cycle's
    # overshoot beyond V_max happened to make up for it: -4.6 %)
    assert c.R1_ohm == pytest.approx(NOMINAL.R1_ohm, rel=0.06)
    assert c.mCp_J_per_K == pytest.approx(NOMINAL.mCp_J_per_K, rel=1e-4)
    assert c.hA_W_per_K == pytest.approx(NOMINAL.hA_W_per_K, rel=1e-4)
    ocv_true = NOMINAL.ocv(c.soc_table * s_top)  # the window's SOC scale
    assert np.sqrt(np.mean((c.ocv_table_V - ocv_true) ** 2)) < 5e-3


ROOT_MAP_OWN = OWN_PORT_MAP + """[initial.T]
variable = "T"
"""


def test_without_fault_heat_input_the_thermal_model_comes_from_joule_heat(fmus, tmp_path):
    """A plant with no [inputs.f] (most exported cell models): m*cp and h*A from the Joule
    heat of a charge-neutral square wave, the heat computed from the measured voltage."""
    text = ECM_MAP.read_text().replace('[inputs.f]\nvariable = "q_fault"\n', "")
    p = tmp_path / "nof.toml"
    p.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ident = identify(fmus["ecm2rc"], p, tmp_path / "nof_cell.toml", pulse_socs=(0.5,))
    err = compare_to_truth(ident.cell_path, load_truth("ecm2rc"))
    assert abs(err["mCp_rel"]) <= BOUNDS["mCp_rel"] and abs(err["hA_rel"]) <= BOUNDS["hA_rel"], err
    assert any("no [inputs.f]" in w and "Joule" in w for w in ident.warnings)
    run = ident.runs["thermal"]
    a, b = run.span("heat")
    assert abs(run.I[a:b].sum()) <= run.I[a:b].max() + 1e-12  # charge-neutral square wave
