"""The PyBaMM aging truth (cosim.aging.pybamm_truth) and the aging-pybamm study.

Physics claims, each against an independent computation:
* the in-process CVODES integration follows PyBaMM's own solver (Simulation.step, IDAKLU);
* current sign, SOC bookkeeping (positive-electrode SOC = charge count) against PyBaMM's
  discharge capacity; the block's speculative stepping serves the same states;
* lithium conservation: loss of cyclable lithium = lithium to SEI + lithium to plating,
  and the total lithium drops by the same; capacity loss = eSOH sensitivity x LLI;
* capacity = what a C/20 capacity test measures, fresh and after calendar aging;
* SEI (solvent-diffusion limited) over a calendar rest follows its closed form
  L^2 = L0^2 + 2 V_bar c_sol D_sol(T) t (sqrt(t)), with the Arrhenius factor of D_sol;
* plating at high SOC increases with C-rate (2C vs 0.5C) and with SOC;
* the cell file fits the cell's rest voltage; the study feeds blast-lite the PyBaMM
  cell's own SOC/T histories; a rerun resumes from the checkpoint to the same result.

Skipped with a reason where PyBaMM is not installed (the ``pybamm`` extra).
"""
from __future__ import annotations

import json
import math
from typing import ClassVar

import numpy as np
import pytest

pytest.importorskip("pybamm", reason="the PyBaMM aging truth needs the 'pybamm' extra")

from cosim.aging.pybamm_truth import (
    FARADAY_AH_PER_MOL,
    OUTPUTS,
    PybammAgingCell,
    PybammCellBlock,
    PybammCellError,
    compiled,
)

T25 = 298.15
IX = {k: i for i, k in enumerate(OUTPUTS)}


@pytest.fixture(scope="module")
def c():
    return compiled()


def one_C(c) -> float:
    return c.Q_window_Ah


# ---- integration against PyBaMM's own solver -----------------------------------------------
def test_cvodes_integration_follows_pybamm_simulation_step(c):
    """1 s steps of a 2C charge, a rest and a 1C discharge: the in-process integration and
    Simulation.step (IDAKLU, tight tolerances) agree on voltage, temperature, SEI and plating."""
    cell = PybammAgingCell(0.5, T25)
    sim = cell.reference_simulation()
    names = ["Voltage [V]", "Volume-averaged cell temperature [K]", "Loss of lithium to negative SEI [mol]",
             "Loss of lithium to negative lithium plating [mol]", "Discharge capacity [A.h]"]
    profile = [(-2.0 * one_C(c), 240), (0.0, 60), (one_C(c), 240)]
    worst = {"V": 0.0, "T": 0.0, "sei": 0.0, "pl": 0.0}
    for I, n in profile:
        for _ in range(n):
            cell.step(I, T25)
            sol = sim.step(1.0, save=False, inputs=cell.reference_inputs(I, T25))
        ref = [float(sol[nm].entries[-1]) for nm in names]
        v = cell.values()
        worst["V"] = max(worst["V"], abs(v["V_t"] - ref[0]))
        worst["T"] = max(worst["T"], abs(v["T"] - ref[1]))
        worst["sei"] = max(worst["sei"], abs(v["Q_SEI_Ah"] / FARADAY_AH_PER_MOL - ref[2]) / ref[2])
        worst["pl"] = max(worst["pl"], abs(v["Q_plating_Ah"] / FARADAY_AH_PER_MOL - ref[3]) / ref[3])
        assert v["Q_discharged_Ah"] == pytest.approx(ref[4], abs=1e-9)
    assert worst["V"] < 2e-4, worst
    assert worst["T"] < 2e-3, worst
    assert worst["sei"] < 1e-3 and worst["pl"] < 1e-3, worst
    assert cell.values()["Q_plating_Ah"] > 1e-3  # the 2C charge at SOC 0.5-0.77 plated


def test_speculative_block_serves_the_same_states(c):
    """The block's constant-input lookahead against plain 1 s steps (lookahead=1): the same
    states within the solver tolerance, on a profile of constant segments and a ramp."""
    profile = [(-c.Q_window_Ah, 200)] + [(-c.Q_window_Ah * (1 - k / 100), 1) for k in range(60)] + \
              [(0.0, 37), (2.0 * c.Q_window_Ah, 90), (0.3 * c.Q_window_Ah, 100)]
    outs = {}
    for la in (1, 64):
        b = PybammCellBlock("p", PybammAgingCell(0.3, T25), lookahead=la)
        b.start(0.0, [0.0, T25])
        t, rows = 0.0, []
        for I, n in profile:
            for _ in range(n):
                rows.append(b.step(t, 1.0, [I, T25]))
                t += 1.0
        outs[la] = (np.array(rows), b.n_solver_calls)
    (a, n1), (s, n64) = outs[1], outs[64]
    assert n64 < n1 / 4  # the lookahead saves solver calls
    assert np.max(np.abs(a[:, 0] - s[:, 0])) < 1e-4  # V_t [V]
    assert np.max(np.abs(a[:, 2] - s[:, 2])) < 1e-8  # SOC
    assert np.max(np.abs(a[:, 5] - s[:, 5])) < 1e-3 * a[:, 5].max()  # plating [Ah]


# ---- sign and SOC bookkeeping --------------------------------------------------------------------
def test_current_sign_and_soc_bookkeeping(c):
    """I > 0 discharges (PyBaMM's own convention): SOC and V fall, the discharge capacity
    grows by the integral of I; the block's SOC (positive-electrode lithiation on the
    fresh window) equals the charge count soc0 - Q_dis/Q_window."""
    cell = PybammAgingCell(0.6, T25)
    b = PybammCellBlock("p", cell)
    o0 = b.start(0.0, [0.0, T25])
    I = 0.8 * c.Q_window_Ah
    for k in range(300):
        o = b.step(float(k), 1.0, [I, T25])
    v = cell.values()
    assert v["Q_discharged_Ah"] == pytest.approx(I * 300.0 / 3600.0, rel=1e-9)
    assert o[2] == pytest.approx(0.6 - v["Q_discharged_Ah"] / c.Q_window_Ah, abs=1e-7)
    assert o[2] < o0[2] and o[0] < o0[0]
    for k in range(300, 900):
        o = b.step(float(k), 1.0, [-2.0 * I, T25])  # a charge: SOC rises above the start
    v = cell.values()
    assert o[2] > 0.6 and o[0] > o0[0]
    assert o[2] == pytest.approx(0.6 - v["Q_discharged_Ah"] / c.Q_window_Ah, abs=1e-7)
    assert o[2] == pytest.approx(v["SOC"], abs=1e-12)


# ---- lithium conservation and capacity -----------------------------------------------------------
def test_lithium_conservation_and_capacity_loss(c):
    """After plating charges and discharges: LLI = SEI + plating (PyBaMM's own loss
    variables), the total lithium in particles and electrolyte drops by the same number of
    moles; the capacity loss equals the eSOH solver's capacity at the new cyclable lithium,
    a fraction 0.8-1 of the LLI (both electrodes keep their capacity in this model)."""
    import pybamm

    cell = PybammAgingCell(0.2, T25)
    for _ in range(2):
        cell.hold(-2.0 * c.Q_window_Ah, T25, 1150)   # 2C to SOC ~0.84
        cell.hold(0.0, T25, 600)
        cell.hold(c.Q_window_Ah, T25, 2300)          # 1C back to ~0.2
    v = cell.values()
    assert v["Q_plating_Ah"] > 0 and v["Q_SEI_Ah"] > 0
    assert v["LLI_Ah"] == pytest.approx(v["Q_SEI_Ah"] + v["Q_plating_Ah"], rel=1e-6)
    lost_mol = (v["Q_SEI_Ah"] + v["Q_plating_Ah"]) / FARADAY_AH_PER_MOL
    assert cell.n_Li0_mol - v["n_Li_mol"] == pytest.approx(lost_mol, rel=1e-6)
    q_li = cell.Q_Li0_Ah - v["LLI_Ah"]
    s = pybamm.lithium_ion.ElectrodeSOHSolver(c.published, pybamm.LithiumIonParameters()).solve(
        {"Q_Li": q_li, "Q_n": c.Q_n_Ah, "Q_p": c.Q_p_Ah})
    assert v["capacity_Ah"] == pytest.approx(float(np.asarray(s["Q"]).ravel()[0]), abs=1e-7)
    loss = cell.capacity0_Ah - v["capacity_Ah"]
    assert 0.8 * v["LLI_Ah"] < loss < 1.0 * v["LLI_Ah"]


def _crossing(cell, I: float, V_stop: float, step_s: float = 10.0) -> float:
    """Hold ``I`` until V_t crosses ``V_stop``; returns the charge moved [Ah] (interpolated
    within the last step; the cell ends at most one step past the crossing)."""
    q, V_prev = 0.0, cell.V_t
    while True:
        _, Y = cell.hold(I, cell.T_K if I else T25, 30, step_s)
        V = Y[:, IX["V_t"]]
        hit = np.nonzero((V - V_stop) * np.sign(V_prev - V_stop) <= 0.0)[0]
        if len(hit):
            k = int(hit[0])
            v0 = V[k - 1] if k else V_prev
            frac = (v0 - V_stop) / (v0 - V[k])
            return q + abs(I) * step_s * (k + frac) / 3600.0
        q += abs(I) * step_s * 30 / 3600.0
        V_prev = V[-1]


def _capacity_test(cell) -> float:
    """A lab's C/20 capacity test at 25 degC: rest 2 h, C/20 charge to 4.2 V, rest 1 h,
    C/20 discharge to 2.5 V; returns the discharged charge [Ah]."""
    I = cell.c.Q_window_Ah / 20.0
    cell.hold(0.0, T25, 24, 300.0)
    _crossing(cell, -I, cell.c.V_max)
    cell.hold(0.0, T25, 12, 300.0)
    return _crossing(cell, I, cell.c.V_min)


def test_capacity_is_what_a_c20_test_measures(c):
    """The capacity output against a C/20 capacity test: fresh within 1.5 % (the test's
    own polarisation at both ends), and the loss after a year at 45 degC and SOC 0.8
    (calendar SEI, a few % of capacity) within 5 % of the loss the test measures."""
    fresh = PybammAgingCell(0.8, T25)
    measured0 = _capacity_test(fresh)
    assert measured0 == pytest.approx(fresh.capacity0_Ah, rel=0.015)
    aged = PybammAgingCell(0.8, 318.15)
    aged.hold(0.0, 318.15, 1, 365 * 86400.0)
    cap = aged.capacity_Ah()
    assert cap < 0.98 * aged.capacity0_Ah
    measured = _capacity_test(aged)
    assert measured0 - measured == pytest.approx(aged.capacity0_Ah - cap, rel=0.05)


# ---- SEI law ---------------------------------------------------------------------------------
@pytest.mark.parametrize("T_K", [T25, 318.15])
def test_sei_grows_as_sqrt_t_over_a_calendar_rest(c, T_K):
    """Solvent-diffusion-limited SEI (Marquis 2020 Eq. 5.91, PyBaMM's law): at rest and
    constant T, L(t)^2 = L0^2 + 2 V_bar c_sol D_sol exp(E/R (1/T_ref - 1/T)) t / z, and the
    lithium lost is a V_n z (L - L0) / V_bar (a = 3 eps / R, the electrode's surface
    area per volume): checked against PyBaMM over 60 days, within 1 %."""
    p = c.published
    V_bar = p["SEI partial molar volume [m3.mol-1]"]
    c_sol = p["Bulk solvent concentration [mol.m-3]"]
    D = p["SEI solvent diffusivity [m2.s-1]"]
    E = p["SEI growth activation energy [J.mol-1]"]
    z = p["Ratio of lithium moles to SEI moles"]
    L0 = p["Initial SEI thickness [m]"]
    a = 3.0 * p["Negative electrode active material volume fraction"] / p["Negative particle radius [m]"]
    V_n = p["Negative electrode thickness [m]"] * p["Electrode width [m]"] * p["Electrode height [m]"]
    arr = math.exp(E / 8.314462618 * (1.0 / p["Reference temperature [K]"] - 1.0 / T_K))
    cell = PybammAgingCell(0.5, T_K)
    for day in (1, 5, 20, 60):
        cell.hold(0.0, T_K, 1, (day * 86400.0) - cell.t_s)
        t = cell.t_s
        L_closed = math.sqrt(L0 ** 2 + 2.0 * V_bar * c_sol * D * arr * t / z)
        v = cell.values()
        assert v["T"] == pytest.approx(T_K, abs=0.01)  # at rest the cell stays at ambient
        assert v["L_SEI_m"] == pytest.approx(L_closed, rel=0.01)
        n_closed = a * V_n * z * (L_closed - L0) / V_bar
        assert v["Q_SEI_Ah"] / FARADAY_AH_PER_MOL == pytest.approx(n_closed, rel=0.01)
    # the sqrt(t) regime: from day 20 to day 60 the loss grows by ~sqrt(3), not 3
    assert L_closed > 3 * L0


# ---- plating -------------------------------------------------------------------------------------
def _plated_during_charge(c_rate: float, soc_from: float, soc_to: float, c) -> tuple[float, float]:
    """(plated lithium at the end of a CC charge [Ah], plating rate there [Ah/s])."""
    cell = PybammAgingCell(soc_from, T25)
    I = -c_rate * c.Q_window_Ah
    n = round((soc_to - soc_from) * 3600.0 / c_rate)
    _, Y = cell.hold(I, T25, n)
    pl = Y[:, IX["n_plating_mol"]] * FARADAY_AH_PER_MOL
    return float(pl[-1]), float(pl[-1] - pl[-11]) / 10.0


def test_plating_increases_with_c_rate_at_high_soc(c):
    """Charging SOC 0.5 -> 0.8: at 2C the cell plates more lithium than at 0.5C although
    the charge lasts a quarter of the time (self-heating included, which opposes it), and
    the plating rate at SOC 0.8 is several times higher; at 2C the rate at SOC 0.8 is
    higher than at SOC 0.3 (plating at high SOC)."""
    pl_slow, r_slow = _plated_during_charge(0.5, 0.5, 0.8, c)
    pl_fast, r_fast = _plated_during_charge(2.0, 0.5, 0.8, c)
    assert pl_fast > 1.2 * pl_slow > 0.0
    assert r_fast > 3.0 * r_slow
    _, r_low = _plated_during_charge(2.0, 0.1, 0.3, c)
    assert r_fast > 1.5 * r_low


def test_the_cell_refuses_to_leave_its_model(c):
    """Discharging an almost empty cell at 3C ends in a PybammCellError naming the time;
    the state before the failing call is kept."""
    cell = PybammAgingCell(0.03, T25)
    before = cell.x.copy()
    with pytest.raises(PybammCellError, match=r"t = \d+ s"):
        cell.hold(3.0 * c.Q_window_Ah, T25, 600)
    assert np.array_equal(cell.x, before) and cell.t_s == 0.0


# ---- the controller's cell file ------------------------------------------------------------------
def test_cell_file_fits_the_cells_rest_voltage(c):
    """The committed cell file (cosim/data/okane2022_lgm50_5ah.toml) against the PyBaMM
    cell: rest voltage after 3 h at SOC 0.1 ... 0.9 within 2 mV of its OCV table; the
    capacity within 0.1 %; the 2C protocol is not clamped by its current rating. The
    hand-written nmc811_lgm50_5ah.toml is off by more than 20 mV (why a new file)."""
    from cosim.cell import cell_file_path, load_cell

    cf = load_cell(cell_file_path("okane2022_lgm50_5ah.toml"))
    old = load_cell(cell_file_path("nmc811_lgm50_5ah.toml"))
    assert cf.capacity_Ah == pytest.approx(c.Q_window_Ah, rel=1e-3)
    assert cf.I_charge_max_A >= 2.0 * cf.one_C_A
    worst_old = 0.0
    for soc in (0.1, 0.3, 0.5, 0.7, 0.9):
        cell = PybammAgingCell(soc, T25)
        cell.hold(-0.2 * c.Q_window_Ah, T25, 60)  # leave equilibrium, then relax
        cell.hold(0.0, T25, 36, 300.0)
        assert cell.V_t == pytest.approx(float(cf.ocv(cell.soc)), abs=2e-3), soc
        worst_old = max(worst_old, abs(cell.V_t - float(old.ocv(cell.soc))))
    assert worst_old > 0.02


# ---- the study ---------------------------------------------------------------------------------
def test_blast_lite_sees_the_pybamm_cells_own_histories():
    """One cycle of the study: the blast-lite state it reports is the one a fresh TrueAging
    gets from the PyBaMM cell's recorded SOC and temperature histories of that cycle; the
    histories span the cycle's SOC window and carry the cell's self-heating."""
    from cosim.aging.truth import TrueAging
    from cosim.scenarios import aging_pybamm as st

    res = st.protocol_run({"protocol": "cccv_2C", "cycles": 1})
    charger = st._Charger("cccv_2C")
    cell = PybammAgingCell(st.SOC_LO, st.AMBIENT_K)
    m = charger.model
    sig = st.simulate_cycle(charger, cell, st.BmsMemory(st.SOC_LO, 0.0, m.theta0, m.R0), 0.0)
    soc, T = sig["plant.SOC"], sig["plant.T"]
    assert soc.max() > st.SOC_HI - 0.01 and soc[0] == pytest.approx(st.SOC_LO, abs=1e-9)
    assert soc[-1] <= st.SOC_LO + 1e-3 and T.max() > st.AMBIENT_K + 5.0
    blast = TrueAging()
    blast.update(sig["t"], soc, T)
    assert res["blast_fade_pct"] == pytest.approx(100.0 * (1.0 - blast.q), rel=1e-12, abs=1e-12)
    assert res["capacity_Ah"] == pytest.approx(cell.capacity_Ah(), rel=1e-12)
    row = dict(zip(st.ROW_HEADER, json.loads(res["rows_json"])[0]))
    assert row["charge_Ah"] == pytest.approx(row["discharge_Ah"], rel=0.01)  # a closed cycle
    assert row["V_max_V"] <= m.V_max + 3e-3 and row["I_charge_max_A"] <= 2.0 * m.one_C + 1e-9


def test_a_rerun_resumes_from_the_checkpoint(tmp_path):
    """Two cycles with a checkpoint folder, then three: the same rows as three at once."""
    from cosim.scenarios import aging_pybamm as st

    ck = str(tmp_path / "ck")
    st.protocol_run({"protocol": "cccv_2C", "cycles": 2, "checkpoint_dir": ck})
    resumed = st.protocol_run({"protocol": "cccv_2C", "cycles": 3, "checkpoint_dir": ck})
    straight = st.protocol_run({"protocol": "cccv_2C", "cycles": 3})
    a, b = json.loads(resumed["rows_json"]), json.loads(straight["rows_json"])
    assert len(a) == len(b) == 3
    assert np.allclose(np.array(a, dtype=float), np.array(b, dtype=float), rtol=1e-12, atol=0.0,
                       equal_nan=True)
    assert resumed["blast_fade_pct"] == straight["blast_fade_pct"]
    # one checkpoint per protocol and ambient (runs of two conditions share the folder)
    assert [f.name for f in (tmp_path / "ck").iterdir()] == [f"cccv_2C_{st.AMBIENT_K:.2f}K.pkl"]


def test_study_ranks_every_charger_with_both_truths(tmp_path):
    """The study (serially, two cycles): a row per charger with capacity loss, lithium to
    SEI and to plating; ranks consistent with the losses; faster chargers charge faster;
    the voltage limit held; files written."""
    from cosim.scenarios import aging_pybamm as st

    s = st.run(tmp_path, cycles=2, executor="serial", conditions={"25C": st.AMBIENT_K})
    keys = list(st.PROTOCOLS)
    table = {r["protocol"]: r for r in s["ranking"]["table"]}
    assert set(table) == set(keys)
    for k in keys:
        r = table[k]
        assert r["capacity_loss_pct"] > 0 and r["Q_SEI_Ah"] > 0 and r["Q_plating_Ah"] > 0
        assert r["LLI_Ah"] == pytest.approx(r["Q_SEI_Ah"] + r["Q_plating_Ah"], rel=1e-6)
        assert s[k]["V_max_V"] <= 4.2 + 3e-3
    order = sorted(keys, key=lambda k: table[k]["capacity_loss_pct"])
    assert [table[k]["rank_pybamm"] for k in order] == list(range(1, len(keys) + 1))
    t = {k: table[k]["charge_time_mean_s"] for k in keys}
    assert t["cccv_2C"] < t["lq"] < t["cccv_1C"] < t["cccv_0.5C"]
    for f in ("summary.json", "report.md", "ranking.csv", "capacity_vs_cycle.png", "plating_vs_sei.png",
              "charge_profiles.png", "cycles_lq.csv"):
        assert (tmp_path / f).is_file(), f


class StepUpCharger:
    """A stand-in session charger (the interface of cosim.control.session): plugged in, it
    arms an LQ stack at 0.5C and asks to be woken after 300 s, when it raises the current
    to 1.5C; it records what the study called."""

    label = "step-up (test)"
    calls: ClassVar[list] = []

    def __init__(self, model):
        self.model = model

    def make_stack(self, seed, name="charger"):
        from cosim.control import ChargeController, GainTable, LQDesign, LQWeights

        w = LQWeights.for_model(self.model, I_design_c_rate=self.model.I_charge_max / self.model.one_C)
        return ChargeController(name, model=self.model, mode1="lq", soc_r=0.0,
                                table=GainTable(LQDesign(self.model, weights=w)),
                                estimator=seed.estimator_kwargs(), lq={"theta_reslice": 1e9, "soc_tol": 0.0})

    def plug_in(self, t, session, ctrl):
        StepUpCharger.calls.append(("plug_in", t, session.t_depart_s, session.soc_target))
        ctrl.mode1.set_target(session.soc_target, session.dod)
        ctrl.mode1.I_star = 0.5 * self.model.one_C
        return t + 300.0

    def wake(self, t, ctrl):
        StepUpCharger.calls.append(("wake", t))
        ctrl.mode1.I_star = 1.5 * self.model.one_C  # no further wake-up (returns None)

    def depart(self, t, ctrl):
        StepUpCharger.calls.append(("depart", t))
        ctrl.mode1.done = True

    def end_cycle(self, t_s, I_A, T_K, soc0, copies=1.0):
        StepUpCharger.calls.append(("end_cycle", float(t_s[0]), len(I_A)))


def test_a_session_charger_is_driven_through_the_cycle(monkeypatch):
    """The hook for session chargers (the health-aware charger of branch health): plugged in
    at the charge start with "departure when charged", woken when it asks, its current
    applied from then on, told of the departure and the cycle's samples."""
    from cosim.scenarios import aging_pybamm as st

    monkeypatch.setitem(st.PROTOCOLS, "step_up", {"label": StepUpCharger.label, "session": StepUpCharger})
    StepUpCharger.calls = []
    ch = st._Charger("step_up")
    m = ch.model
    cell = PybammAgingCell(st.SOC_LO, st.AMBIENT_K)
    sig = st.simulate_cycle(ch, cell, st.BmsMemory(st.SOC_LO, 0.0, m.theta0, m.R0), 1000.0)
    I, t = sig["cycler.I"], sig["t"]
    early, late = (t > 5) & (t < 295), (t > 310) & (t < 900)
    assert np.allclose(I[early], -0.5 * m.one_C) and np.allclose(I[late], -1.5 * m.one_C)
    assert sig["plant.SOC"].max() > st.SOC_HI - 0.01 and np.all(np.diff(t) == 1.0)
    kinds = [c[0] for c in StepUpCharger.calls]
    assert kinds == ["plug_in", "wake", "depart", "end_cycle"]
    assert StepUpCharger.calls[0] == ("plug_in", 1000.0, None, st.SOC_HI)
    assert StepUpCharger.calls[1][1] == pytest.approx(1300.0)


def test_block_starts_with_the_voltage_of_the_current_applied_now(c):
    """A new run on a cell left under load: the block's V_t at t0 is the cell's voltage at
    the current applied at t0 (the overpotentials follow the current at once), not the
    loaded voltage of the last run, which an estimator would read as a current step's
    jump; the state does not change."""
    cell = PybammAgingCell(0.5, T25)
    I = 2.0 * c.Q_window_Ah
    cell.hold(I, T25, 120)
    V_loaded, soc = cell.V_t, cell.soc
    out = PybammCellBlock("p", cell).start(0.0, [0.0, T25])
    assert out[2] == pytest.approx(soc, abs=1e-12)
    jump = out[0] - V_loaded  # the instantaneous part of the overpotential, ~ I R0
    assert 0.5 * I * 0.0190 < jump < 1.2 * I * 0.0190  # R0 of the cell file: 1 s after a step, 25 C
    sim = PybammAgingCell(0.5, T25)
    sim.hold(I, T25, 120)
    sim.hold(0.0, T25, 1, 1e-3)  # the current switched off for 1 ms
    assert out[0] == pytest.approx(sim.V_t, abs=2e-3)
