"""OCV hysteresis end to end: the LFP plant with Plett's one-state hysteresis
(``models/foreign/lfp_hyst``), its identification (``cosim identify``'s hysteresis test and
the pulse fit's hysteresis term) and the estimator's hysteresis state (ekf.py point 6).

Claims, each against an independent computation:

* the plant's hysteresis state follows the closed form h = 1 - (1 - h0) exp(-gamma q / Q)
  in the charge passed, holds at rest, and its rest voltages after a charge and after a
  discharge differ by 2 M;
* the pulse fit with a hysteresis term recovers R, tau, gamma and the hysteresis change of
  a closed-form pulse response (and the fit without the term takes the change as a large
  slow RC pair - what the identification did before);
* ``cosim identify`` measures M within 2 % and gamma within 15 % of the plant's (gamma
  trades with the RC pair over one pulse) and writes both into a cell file that loads;
  the plants without hysteresis get no hysteresis term (their fits unchanged);
* with the hysteresis state, the estimator starting on the wrong branch on the LFP plateau
  ends a charge within 0.01 of the true SOC; the same cell model without the state, told
  the hysteresis as its OCV error bound, does not;
* cell files with bad hysteresis keys are refused naming the file and key; the
  controller's C kernel steps a model with hysteresis to the same bits as Python.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import math
import tomllib
import warnings

import numpy as np
import pytest

from cosim.cell import NOMINAL, load_cell
from cosim.control import CellModel
from cosim.estimation import StateEstimator
from cosim.scenarios.foreign_plants import BOUNDS, PLANTS, build_plant, compare_to_truth, load_truth

SCRIPT, _, MAP, TRUTH = PLANTS["lfp_hyst"]


def _slave_class():
    spec = importlib.util.spec_from_file_location("LfpHysteresisEcm_test", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_plant_hysteresis_follows_the_closed_form_and_holds_at_rest():
    mod = _slave_class()
    s = mod.LfpHysteresisEcm(instance_name="t")
    s.initial_soc, s.initial_hyst = 50.0, -1.0
    s.exit_initialization_mode()
    Q = 3600.0 * s.capacity_Ah
    I = Q / 3600.0  # 1C charge (positive on charge in this FMU)
    s.cell_current = I
    for k in range(60):
        s.do_step(k * 1.0, 1.0)
    q = 60.0 * I
    assert s.h == pytest.approx(1.0 - 2.0 * math.exp(-s.gamma_hyst * q / Q), abs=1e-12)
    assert s.soc == pytest.approx(0.5 + q / Q, abs=1e-12)
    h_end = s.h
    s.cell_current = 0.0
    for k in range(100):
        s.do_step(60.0 + 100.0 * k, 100.0)
    assert s.h == h_end  # no relaxation of h at rest
    # rest voltages at one SOC from the two branches: 2 M apart once the RC pairs relaxed
    v = {}
    for h0 in (-1.0, 1.0):
        c = mod.LfpHysteresisEcm(instance_name="r")
        c.initial_soc, c.initial_hyst = 50.0, h0
        c.exit_initialization_mode()
        v[h0] = c._v_t()
    assert v[1.0] - v[-1.0] == pytest.approx(2.0 * s.M_hyst, abs=1e-12)


def test_rc_fit_with_hysteresis_term_recovers_a_closed_form_pulse():
    from cosim.exchange.identify_fits import PulseFit, fit_rc, fit_rc_hysteresis

    h, I, Q = 1.0, -1.1, 4000.0
    n_pulse, n = 900, 2700
    I_seq = np.where(np.arange(n) < n_pulse, I, 0.0)
    t = np.arange(n + 1) * h
    R0, R1, tau, gamma, A = 0.02, 0.1, 1500.0, 110.0, 0.03
    t_on = np.minimum(t, n_pulse * h)
    on = R1 * I * (1.0 - np.exp(-t_on / tau))
    rc = np.where(t <= n_pulse * h, on, on[n_pulse] * np.exp(-(t - n_pulse * h) / tau))
    hyst = -A * (1.0 - np.exp(-gamma * abs(I) * t_on / Q))  # charge: V rises, eta falls
    eta = R0 * np.concatenate([[0.0], I_seq]) + rc + hyst
    p = PulseFit("synthetic", 0.5, 298.15, I, R0, t, eta, I_seq, h)
    fit = fit_rc_hysteresis([p], Q, 1)
    assert fit.tau[0] == pytest.approx(tau, rel=1e-3)
    assert fit.R[0] == pytest.approx(R1, rel=1e-3)
    assert fit.hyst_gamma == pytest.approx(gamma, rel=1e-3)
    assert fit.hyst_amp_V[0] == pytest.approx(A, rel=1e-3)
    assert fit.rms_V < 1e-6
    plain = fit_rc([p], 1)  # the change that never relaxes, read as a slow RC pair
    assert plain.R[0] > 1.5 * R1 and plain.rms_V > 1e-3


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    from cosim.exchange.identify import identify

    d = tmp_path_factory.mktemp("hyst")
    fmu = build_plant("lfp_hyst", d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(fmu, MAP, d / "cell.toml")


def test_identify_measures_the_hysteresis_and_writes_it(identified):
    truth = tomllib.loads(TRUTH.read_text())["truth"]
    h = identified.hysteresis
    assert h.detected and h.drift_V < 1e-4
    assert h.M_V * 1e3 == pytest.approx(truth["hysteresis_mV"], rel=0.02)
    assert identified.rc1.hyst_gamma == pytest.approx(truth["hysteresis_gamma"], rel=0.15)
    # with the term the one-RC residual is that of a 2-RC plant, not of the hysteresis
    assert identified.rc1.rms_V < 2e-3
    err = compare_to_truth(identified.cell_path, load_truth("lfp_hyst"))
    for key in ("capacity_rel", "R0_rel", "mCp_rel", "hA_rel"):
        assert abs(err[key]) <= BOUNDS[key], (key, err)
    assert err["ocv_rms_mV"] <= BOUNDS["ocv_rms_mV"], err
    cell = load_cell(identified.cell_path)
    assert cell.hysteresis_V == pytest.approx(h.M_V, rel=1e-4)
    assert cell.hysteresis_gamma == pytest.approx(identified.rc1.hyst_gamma, rel=1e-4)
    # the model error left once the estimator models the hysteresis: below M
    assert cell.ocv_error_V < 0.2 * cell.hysteresis_V


def _plateau_charge(model: CellModel, est_model: CellModel, h0: float, soc0: float, n: int):
    """A 1C charge of the 1-RC model of ``model`` plus Plett hysteresis (closed form per
    step), measured by a StateEstimator designed from ``est_model``; returns the SOC
    errors over the run."""
    M, gamma = model.hyst_M, model.hyst_gamma
    Q = model.Q_C
    I = -model.one_C
    a, b = model.rc_factors(1.0)
    est = StateEstimator(model=est_model)
    est.start(0.0, None)
    soc, v_c, h = soc0, 0.0, h0
    errs = []
    V = model.ocv(soc) + M * h  # at rest
    est.update(1.0, 0.0, V)
    for _ in range(n):
        soc -= I / Q
        v_c = a * v_c + b * I
        h = 1.0 - (1.0 - h) * math.exp(-gamma * abs(I) / Q)
        V = model.ocv(soc) + M * h - v_c - I * model.R0
        est.update(1.0, I, V)
        errs.append(est.soc - soc)
    return np.array(errs)


def test_estimator_hysteresis_state_reads_the_branch_not_the_soc():
    """The project cell's curve with a 15 mV hysteresis: starts at SOC 0.2 and 0.55 on
    either branch (at 0.55 the rest voltage's 15 mV are 0.1-0.25 of SOC by table
    inversion), a 1C charge to SOC 0.985 (into the steep top, where the voltage resolves
    the SOC): with the hysteresis state every end error is below 0.01 (measured 0.001);
    the same model without the state, told the hysteresis as its OCV error bound, keeps
    the start's error (measured up to 0.18)."""
    base = dataclasses.replace(NOMINAL, hysteresis_V=0.015, hysteresis_gamma=120.0, ocv_error_V=1e-3)
    model = CellModel(base)
    blind = CellModel(dataclasses.replace(base, hysteresis_V=0.0, hysteresis_gamma=0.0, ocv_error_V=0.015))
    ends, ends0 = [], []
    for soc0 in (0.2, 0.55):
        for h0 in (-1.0, 1.0):
            n = int((0.985 - soc0) * model.Q_C / model.one_C)
            ends.append(_plateau_charge(model, model, h0, soc0, n)[-1])
            ends0.append(_plateau_charge(model, blind, h0, soc0, n)[-1])
    assert max(abs(e) for e in ends) < 0.01, ends
    assert max(abs(e) for e in ends0) > 0.05, ends0


def test_bad_hysteresis_keys_name_file_and_key(tmp_path):
    src = (tmp_path / "ok.toml")
    base = open(NOMINAL_PATH()).read()
    src.write_text(base.replace("[tables]\n", "[tables]\nhysteresis_mV = 15.0\nhysteresis_gamma = 100.0\n", 1))
    c = load_cell(src)
    assert c.hysteresis_V == pytest.approx(0.015) and c.hysteresis_gamma == 100.0
    bad = tmp_path / "bad.toml"
    bad.write_text(base.replace("[tables]\n", "[tables]\nhysteresis_mV = 15.0\n", 1))
    with pytest.raises(ValueError, match=r"bad\.toml.*hysteresis_gamma"):
        load_cell(bad)
    bad.write_text(base.replace("[tables]\n", "[tables]\nhysteresis_mV = -1.0\nhysteresis_gamma = 1.0\n", 1))
    with pytest.raises(ValueError, match=r"bad\.toml.*hysteresis_mV"):
        load_cell(bad)


def NOMINAL_PATH():
    from cosim.cell import cell_file_path

    return cell_file_path("lfp_1p1ah.toml")


def _hysteresis_charge(m):
    """A charge of a cell with hysteresis, started on the discharge branch: the commands
    and the estimator's (h, var_h, SOC, theta, P), and whether the stack was compiled."""
    from cosim.control import ChargeController

    rng = np.random.default_rng(3)
    noise = rng.standard_normal((700, 2))
    c = ChargeController("charger", model=m, mode1="lq")
    soc, v_c, h, T, I = 0.4, 0.0, -1.0, m.T_ambient, 0.0
    a, b = m.rc_factors(1.0)
    c.start(0.0, (0.0, m.ocv(soc) + m.hyst_M * h, T))
    out = []
    for k in range(700):
        V = m.ocv(soc) + m.hyst_M * h - v_c - I * m.R0 + 1e-3 * noise[k, 0]
        y = c.step(float(k), 1.0, (I, V, T + 0.1 * noise[k, 1]))
        out.append(y)
        I = y[0]
        a_h = math.exp(-m.hyst_gamma * m.theta0 * abs(I))
        h = a_h * h + (1.0 - a_h) * (-1.0 if I > 0.0 else 1.0)
        soc -= m.theta0 * I
        v_c = a * v_c + b * I
    e = c.estimator
    return np.array(out, float).tobytes(), (e.h, e.var_h, e.soc, e.theta, e.P), c.compiled


def test_the_compiled_stack_steps_a_model_with_hysteresis_to_the_same_bits(pure_python):
    """The compiled stack carries the hysteresis state too: a charge of the project cell's
    curve with a 15 mV hysteresis, started on the discharge branch, gives the same doubles
    compiled and uncompiled (commands and the estimator's h, var_h, SOC)."""
    from cosim import compiled

    if not compiled.available():
        pytest.skip(f"the compiled stack is unavailable: {compiled.unavailable_reason()}")
    m = CellModel(dataclasses.replace(NOMINAL, hysteresis_V=0.015, hysteresis_gamma=120.0,
                                      ocv_error_V=1e-3))
    fast = _hysteresis_charge(m)
    pure = pure_python.call(_hysteresis_charge, m)
    assert fast[2] is True and pure[2] is False
    assert fast[:2] == pure[:2]
    assert pure[1][0] > 0.9  # the charge moved the estimate onto the charge branch
