"""Usage as data, the usage bench, the session chargers and the health-aware charger
(issue 24): schedule files and their errors; the physics of a few days of the daily
usage on the plant FMU under blast-lite (throughput conserved between chargers, the
departure SOC reached, T and V limits held, the just-in-time advantage against blast-lite
driven directly with the same SOC and temperature histories)."""
import dataclasses
import math

import numpy as np
import pytest

from cosim.cell import NOMINAL
from cosim.config import ConfigError
from cosim.control.cellmodel import CellModel
from cosim.scenarios.schedule import PATTERN_MEAN, SCHEDULE_DIR, builtin, load_usage

DAILY = """
name = "t"
kind = "periodic"
period = "day"
soc_initial = 0.9
[charger]
power_limit_W = 8.0
soc_departure = 0.9
[ambient]
hours = [0.0]
T_C = [25.0]
[[drive]]
start_h = 7.0
duration_h = 1.0
profile = "drive_cycle"
soc_drop = 0.4
"""


# --- schedule files ---------------------------------------------------------------------------
def test_builtin_schedules():
    names = sorted(p.stem for p in SCHEDULE_DIR.glob("*.toml"))
    assert {"daily_25C", "daily_35C", "paper_continuous_35C"} <= set(names)
    d = builtin("daily_25C")
    assert d.kind == "periodic" and d.period_s == 86400.0 and d.ambient(12 * 3600.0) == pytest.approx(298.15)
    # the drive cycle scaled to 0.4 SOC over 1 h: mean 0.4C
    assert d.drives[0].profile.mean_value == pytest.approx(0.4 * NOMINAL.one_C_A, rel=1e-12)
    c = builtin("paper_continuous_35C")
    assert c.continuous and c.drives[0].soc_end == 0.6 and c.soc_departure == 0.98
    assert c.drives[0].profile.mean_value == pytest.approx(PATTERN_MEAN * NOMINAL.one_C_A)


def test_drive_profile_tables_match_the_pattern():
    from cosim.scenarios.cycling import drive_current

    p = builtin("paper_continuous_35C").drives[0].profile
    tab = p.table(1.0)
    assert len(tab) == 300
    for tau in (0.0, 89.0, 90.0, 239.0, 245.0, 299.0, 300.0, 1234.0):
        assert p.value(tau) == drive_current(tau, NOMINAL.one_C_A)
        assert tab[int(tau) % 300] == p.value(tau)


def _write(tmp_path, text, name="u.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


@pytest.mark.parametrize("edit, key, words", [
    (("soc_initial = 0.9", "soc_initial = 1.5"), "soc_initial", "0 <= soc_initial <= 1"),
    (("soc_drop = 0.4", "soc_drop = 0.4\n[[drive]]\nstart_h = 7.5\nduration_h = 0.5\npattern_scale = 1.0"),
     "drive[0].duration_h", "runs into the next drive"),
    (("duration_h = 1.0", "duration_h = 24.0"), "drive[0].plug_in_delay_h", "no time plugged in"),
    (("soc_drop = 0.4", "soc_drop = 0.4\ntime_s = [0.0]"), "drive[0].time_s", "not used by profile"),
    (('profile = "drive_cycle"\nsoc_drop = 0.4', 'profile = "power"\ntime_s = [0.0, 10.0]\npower_W = [1.0]'),
     "drive[0].power_W", "has 1 values for 2 times"),
    (("hours = [0.0]\nT_C = [25.0]", "hours = [0.0, 12.0]\nT_C = [25.0]"), "ambient.T_C", "one temperature"),
    (("start_h = 7.0", "start_hh = 7.0"), "drive[0].start_hh", "did you mean 'start_h'"),
    (("duration_h = 1.0", "soc_end = 0.5"), "drive[0].duration_h", "required for a periodic"),
])
def test_schedule_errors_name_file_key_and_range(tmp_path, edit, key, words):
    f = _write(tmp_path, DAILY.replace(*edit))
    with pytest.raises(ConfigError) as e:
        load_usage(f)
    msg = str(e.value)
    assert str(f) in msg and key in msg and words in msg, msg


def test_power_profile_and_week(tmp_path):
    text = DAILY.replace('period = "day"', 'period = "week"').replace(
        'profile = "drive_cycle"\nsoc_drop = 0.4', 'profile = "power"\ntime_s = [0.0, 30.0]\npower_W = [3.0, -1.0]')
    text += "\n[[drive]]\nstart_h = 55.0\nduration_h = 0.5\npattern_scale = 1.0\n"
    u = load_usage(_write(tmp_path, text))
    p = u.drives[0].profile
    assert u.period_s == 7 * 86400.0 and p.period_s == 60.0
    assert (p.value(10.0), p.value(30.0), p.value(70.0)) == (3.0, -1.0, 3.0)
    assert p.mean_value == pytest.approx(1.0)  # W
    assert u.drives[1].start_s == 55 * 3600.0


# --- CC-CV on the stack's LQ Mode 1 is CC-CV ------------------------------------------------------
@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_stack_cccv_matches_the_cccv_charger(battery_fmu, rate):
    """The CC-CV of the usage studies (the stack's LQ Mode 1 saturated at I_star, K2 = 0)
    against the baseline CCCVCharger on the plant FMU: same 0.65 -> 0.9 time and end SOC."""
    from cosim.control import ChargeController
    from cosim.control.session import BmsSeed, arm, cccv_stack
    from cosim.master import System
    from cosim.scenarios.common import charge_time, connect_charger, plant_block

    model = CellModel(dataclasses.replace(NOMINAL, T_ambient_K=308.15))
    out = {}
    for kind in ("cccv", "stack"):
        s = System(1.0)
        s.add(plant_block(0.6, T0=308.15, extra_start={"T_inf": 308.15}))
        if kind == "cccv":
            s.add(ChargeController("charger", model=model, mode1="cccv", c_rate=rate, soc_r=0.98,
                                   estimator={"soc0": 0.6}))
        else:
            ctrl = s.add(cccv_stack(model, BmsSeed(0.6, 0.0, model.theta0, model.R0)))
            arm(ctrl, soc_target=0.98, dod=0.38, I_A=rate * model.one_C, coolant_K=308.15)
        connect_charger(s, "charger")
        s.record(["plant.SOC", "plant.I", "plant.V_t"])
        r = s.run(2 * 3600.0)
        I = r["plant.I"]
        done = np.flatnonzero(I < 0)[-1]
        out[kind] = (charge_time(r.time, r["plant.SOC"], 0.65, 0.9), r["plant.SOC"][done + 1], I.min(),
                     r["plant.V_t"].max())
    a, b = out["cccv"], out["stack"]
    assert b[0] == pytest.approx(a[0], abs=1.0)  # s
    assert b[1] == pytest.approx(a[1], abs=1e-3)
    assert b[2] == pytest.approx(-rate * NOMINAL.one_C_A, rel=1e-9) == pytest.approx(a[2], rel=1e-9)
    assert b[3] <= NOMINAL.V_max_V + 2e-3


# --- the bench over a few days of the daily usage ------------------------------------------------------
QUICK_DAYS = 3.0
CHARGERS = ("cccv_1C", "cccv_2C", "cccv_1C_departure", "optimal", "health_aware")


@pytest.fixture(scope="module")
def daily(battery_fmu):
    """Three days of daily_25C for five chargers, every day co-simulated; the truth's raw
    (unthinned) cycles kept."""
    from cosim.scenarios import usage
    from cosim.scenarios.bench import BlastTruth, run_usage

    class Recording(BlastTruth):
        def __init__(self):
            super().__init__()
            self.chunks = []

        def end_cycle(self, system, t, chunk):
            self.chunks.append(chunk)
            super().end_cycle(system, t, chunk)

    u = builtin("daily_25C")
    model = usage.controller_model(u)
    out = {}
    for p in CHARGERS:
        truth = Recording()
        ch = usage.make_charger(p, model)
        out[p] = (run_usage(u, ch, truth, QUICK_DAYS), truth, ch)
    return u, out


def test_drives_take_the_same_charge_from_every_charger(daily):
    """Throughput is conserved between protocols: the drives take the same Ah (the same
    current profile for the same time), and each day's charge returns what the drive
    took, up to the change of the stored charge between departures."""
    u, out = daily
    ref = out["cccv_1C"][0].col("Ah_driven")
    assert ref[0] == pytest.approx(0.4 * NOMINAL.capacity_Ah, rel=2e-3)  # a 0.4 SOC drive
    for p, (res, _, _) in out.items():
        Ah_d, Ah_c = res.col("Ah_driven"), res.col("Ah_charged")
        assert np.allclose(Ah_d, ref, rtol=1e-9, atol=0), p
        # charge balance of each day: charged - driven = Q (SOC_dep(k) - SOC_dep(k-1))
        soc_dep = np.concatenate([[u.soc_initial], res.col("soc_departure")])
        Q_Ah = NOMINAL.capacity_Ah * res.col("q")
        assert np.allclose(Ah_c - Ah_d, Q_Ah * np.diff(soc_dep), atol=2e-4), p


def test_departure_soc_reached_and_limits_held(daily):
    u, out = daily
    for p, (res, _, ch) in out.items():
        soc = res.col("soc_departure")
        assert len(soc) == QUICK_DAYS and (soc >= u.soc_departure - 0.005).all(), (p, soc)
        assert np.nanmax(res.col("T_max_charge_K")) <= NOMINAL.T_charge_max_K
        assert np.nanmax(res.col("V_max_charge_V")) <= NOMINAL.V_max_V + 2e-3
        assert res.col("mode2_s").sum() == 0 and ch.false_alarms == 0
    # the scheduled and the health-aware chargers finish shortly before departure, the
    # others sit at the target for most of the day
    for p in ("cccv_1C_departure", "health_aware"):
        res = out[p][0]
        wait = res.col("t_end_s") - res.col("t_charge_end_s")
        assert (wait < 3600.0).all() and (wait > 0).all(), (p, wait)
    assert (out["cccv_1C"][0].col("high_soc_s") > 20 * 3600.0).all()


def _direct_blast(chunks) -> float:
    """Fade [%] of blast-lite's LFP model (with the project's NaN guards) driven directly
    with every cycle's SOC and temperature samples, without cosim's TrueAging."""
    from cosim.aging.truth import guarded_model_class

    model = guarded_model_class()()
    for c in chunks:
        model.update_battery_state(c.t - c.t[0], np.clip(c.soc, 0.0, 1.0), c.T - 273.15)
    return 100.0 * (1.0 - float(model.outputs["q"][-1]))


def test_just_in_time_advantage_against_blast_lite_driven_directly(daily):
    """The fade the study reports is blast-lite's for the recorded SOC and T histories
    (thinning the rests changes it by < 1e-5 relative), and finishing the charge just
    before departure ages the cell much less than charging at plug-in."""
    _, out = daily
    direct = {}
    for p, (res, truth, _) in out.items():
        direct[p] = _direct_blast(truth.chunks)
        assert 100.0 * (1.0 - res.final["q"]) == pytest.approx(direct[p], rel=1e-5), p
    for p in ("cccv_1C_departure", "health_aware"):
        for plug_in in ("cccv_1C", "cccv_2C", "optimal"):
            assert direct[p] < 0.75 * direct[plug_in], (p, plug_in, direct)
    # calendar fade is what differs: the cycle parts are the same within 1e-6 (absolute)
    parts = {p: out[p][0].final for p in out}
    for p in parts:
        assert abs(parts[p]["fade_cycle"] - parts["cccv_1C"]["fade_cycle"]) < 1e-6


def test_representative_days_match_every_day(battery_fmu):
    """Two days co-simulated and the truth carried over the others agree with every day
    co-simulated over six days (the daily cycle repeats; blast-lite's updates are per day)."""
    from cosim.scenarios import usage
    from cosim.scenarios.bench import BlastTruth, run_usage

    u = builtin("daily_35C")
    model = usage.controller_model(u)
    fade = {}
    for rep in (None, 3.0):
        res = run_usage(u, usage.make_charger("cccv_1C", model), BlastTruth(), 6.0, rep_days=rep)
        fade[rep] = 100.0 * (1.0 - res.final["q"])
        assert res.final["t_s"] == pytest.approx(6 * 86400.0, abs=2.0)
        assert res.cycles == pytest.approx(6.0)
    assert fade[3.0] == pytest.approx(fade[None], abs=0.005)


# --- the health-aware planner ------------------------------------------------------------------------
def _session(u, soc_target=0.9):
    from cosim.control.session import ChargeSession

    t_plug, t_dep = 8 * 3600.0, 31 * 3600.0
    return ChargeSession(t_plug, t_dep, soc_target, u.power_limit_W, u.coolant_floor(t_plug), u.ambient,
                         u.ambient(t_plug), dod=0.4)


def test_plan_reaches_the_target_late_and_cheaper_than_now():
    from cosim.control.charge_model import predict_charge
    from cosim.control.health_aware import HealthAwareCharger

    u = builtin("daily_25C")
    model = CellModel(dataclasses.replace(NOMINAL, T_ambient_K=298.15))
    ch = HealthAwareCharger(model)
    s = _session(u)
    est = (0.5, 0.0, model.theta0, model.R0)
    p = ch.plan(s.t_plug_s, s, est, 298.15)
    assert p.feasible
    # it reaches 0.9 before departure, with the margins, and starts as late as they allow
    end = p.t_start_s + p.duration_s
    assert end <= s.t_depart_s - ch.margin_s
    assert s.t_depart_s - end <= ch.margin_s + ch.margin_rel * p.duration_s + 1.0
    pred = predict_charge(model, soc0=0.5, soc_target=0.9, I_A=p.I_A, T0_K=298.15, coolant_K=p.coolant_K,
                          theta=model.theta0, R=model.R0)
    assert pred.reached and pred.soc[-1] >= 0.9 - 1e-9
    # the same charge started at plug-in, or half-way, costs more (predicted)
    for start in (s.t_plug_s, 0.5 * (s.t_plug_s + p.t_start_s)):
        other, _, _ = ch._evaluate(s.t_plug_s, s, est, 298.15, p.I_A, p.coolant_K, starts=[start])
        assert other.cost > p.cost and other.dQ_cal > p.dQ_cal
    # limits: the current within the power limit over V_max, the coolant within the chiller
    assert p.I_A * NOMINAL.V_max_V <= u.power_limit_W + 1e-9
    assert u.coolant_floor(s.t_plug_s) <= p.coolant_K <= u.ambient(s.t_plug_s)


def test_plan_adapts_to_health():
    """An old cell (large calendar counter: the capacity the cell still loses at high SOC
    is small; resistance grows faster at low SOC) is charged earlier; a smaller capacity
    needs a shorter charge for the same SOC window."""
    from cosim.aging.surrogate import HealthState
    from cosim.control.health_aware import HealthAwareCharger

    u = builtin("daily_25C")
    model = CellModel(dataclasses.replace(NOMINAL, T_ambient_K=298.15))
    ch = HealthAwareCharger(model)
    s = _session(u)
    new = ch.plan(s.t_plug_s, s, (0.5, 0.0, model.theta0, model.R0), 298.15)
    ch.health = HealthState(Q_cal=0.15, r_cal=0.15)
    old = ch.plan(s.t_plug_s, s, (0.5, 0.0, model.theta0 / 0.85, model.R0 * 1.15), 298.15)
    assert old.t_start_s < new.t_start_s - 3600.0
    assert old.duration_s < new.duration_s


def test_continuous_plan_is_per_efc_and_respects_the_charge_window():
    from cosim.control.health_aware import HealthAwareCharger
    from cosim.control.session import ChargeSession

    u = builtin("paper_continuous_35C")
    model = CellModel(dataclasses.replace(NOMINAL, T_ambient_K=308.15))
    ch = HealthAwareCharger(model)
    def mk(m):
        return ChargeSession(0.0, None, 0.98, u.power_limit_W, u.coolant_floor(0.0), u.ambient, 308.15,
                             dod=0.38, max_charge_s=m, next_drive_s=1300.0)
    free = ch.plan(0.0, mk(None), (0.6, 0.0, model.theta0, model.R0), 308.15)
    assert free.t_start_s == 0.0 and free.feasible
    slow = ch.plan(0.0, mk(3600.0), (0.6, 0.0, model.theta0, model.R0), 308.15)
    assert slow.duration_s <= 3600.0
    none = ch.plan(0.0, mk(60.0), (0.6, 0.0, model.theta0, model.R0), 308.15)
    assert not none.feasible and math.isnan(none.cost)  # the fastest, flagged infeasible


def test_full_resolution_is_an_option_of_the_year_study(tmp_path, capsys):
    from cosim import cli

    assert cli.main(["run", "charge", "--full-resolution", "--out", str(tmp_path)]) == 2
    assert "--full-resolution is an option of the year study" in capsys.readouterr().err
