"""The READMEs say what the code does (issue 22): their numbers are the committed results'
(``results/*/summary.json``, at the precision the README shows), their examples run as
written (the master example prints what the README says it prints; the commands on
``examples/`` run), and the sweep-spec example in ``cosim/sweep/spec.py`` is a valid spec.

A README number is checked by a phrase (a regular expression whose groups are the
numbers) and the result it comes from, formatted as the README formats it. When a study
is rerun with other numbers, this test names each phrase to update."""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
EXCHANGE_README = ROOT / "cosim" / "exchange" / "README.md"
K0 = 273.15


def summary(study: str) -> dict:
    return json.loads((ROOT / "results" / study / "summary.json").read_text())


def degc(T_K: float) -> float:
    return T_K - K0


def lit(text: str) -> str:
    """``text`` as a regex that matches it literally (spaces stay spaces: see below)."""
    return re.escape(text).replace("\\ ", " ")


#: README phrase -> (study values it shows, format of each). The regex groups are the
#: README's numbers, in the order of the values.
PROTOCOLS = {"CC-CV 0.5C": "cccv_0.5C", "CC-CV 1C": "cccv_1C", "CC-CV 2C": "cccv_2C", "LQ optimal": "optimal"}
NUM = r"(-?[\d.]+)"


def _checks():
    ch = summary("charge")["optimal"]
    yr = summary("year")
    yc = summary("year-check")
    un = summary("uncertainty")
    f1, f2, en = summary("fault-case-1"), summary("fault-case-2"), summary("entropy")
    checks = [
        (r"the charger ends the charge at t = (\d+) s", [ch["charge_time_s"]], [".0f"]),
        (r"the plant's true SOC\s+is then " + NUM + ",", [ch["soc_end"]], [".4f"]),
        (r"Over one month the representative cycles differ from co-simulating\s+every cycle by at most "
         + NUM + " percentage points",
         [max(abs(v["fade_difference_pp"]) for v in yc.values() if isinstance(v, dict)
              and "fade_difference_pp" in v)], [".3f"]),
        (r"fade " + " / ".join([NUM] * 4) + r" %, within\s+" + NUM + r" percentage points of the representative",
         [*(yr["full_resolution"][p]["capacity_fade_pct"] for p in ("cccv_0.5C", "cccv_1C", "cccv_2C", "optimal")),
          yr["full_resolution"]["max_abs_fade_difference_pp"]], [".3f"] * 4 + [".3f"]),
        (r"\(0\.5C: \+" + NUM + r" %, 3C: " + NUM + r" %\)",
         [yr["cccv_0.5C"]["resistance_rise_pct"], yr["cccv_3C"]["resistance_rise_pct"]], [".1f"] * 2),
        (r"fade per 1000 EFC falls from " + NUM + r" % \(0\.25C\) to " + NUM + r" % \(3C\)",
         [yr["cccv_0.25C"]["capacity_fade_per_1000_efc_pct"], yr["cccv_3C"]["capacity_fade_per_1000_efc_pct"]],
         [".2f"] * 2),
        (r"\(`uncertainty`: " + NUM + r" % spread of the charge time over R1\*C1\s+x 0\.8-1\.2, " + NUM
         + r" % over theta", [un["R1C1"]["charge_time_spread_pct"], un["theta"]["charge_time_spread_pct"]],
         [".1f"] * 2),
        (r"\| Case I \(5 W at 10 min\): detection delay \| (\d+) s \|", [f1["detect_delay_s"]], [".0f"]),
        (r"coolant down to -20 C\) \| " + NUM + r" C \|", [degc(f1["T_max_ftc_K"])], [".1f"]),
        (r"beta2 = 1, beta3 = 5 \| " + NUM + r" C \|", [degc(f1["T_max_ftc_paper_betas_K"])], [".1f"]),
        (r"Case I peak T without control \| " + NUM + r" C \|", [degc(f1["T_max_uncontrolled_K"])], [".1f"]),
        (r"discharge at I_L until \| (\d+) s; SOC_low = " + NUM, [f2["detect_delay_s"], f2["soc_low"]],
         [".0f", ".3f"]),
        (r"Case II peak T \(default / paper weights / none\) \| " + NUM + " / " + NUM + " / " + NUM + " C",
         [degc(f2["T_max_ftc_K"]), degc(f2["T_max_ftc_paper_betas_K"]), degc(f2["T_max_uncontrolled_K"])],
         [".1f"] * 3),
        (r"\(" + NUM + " < " + NUM + " < " + NUM + r" C\)",
         [degc(en["T_max_K"][p]) for p in ("discharge_I_L", "zero_current", "keep_current")], [".3f"] * 3),
    ]
    for label, key in PROTOCOLS.items():
        p = yr[key]
        months = p["charge_time_065_090_s"]
        checks.append((r"\| " + lit(label) + r" \| " + r" \| ".join([NUM] * 4) + r" \| (\d+) / (\d+) \| (\d+) \|",
                       [p["capacity_fade_pct"], None, p["resistance_rise_pct"], None, months[0], months[-1],
                        p["cycles"]], [".2f", None, ".2f", None, ".0f", ".0f", "d"]))
    fair = {"CC-CV 0.25C": "cccv_0.25C", "CC-CV 1C": "cccv_1C", "CC-CV 2C": "cccv_2C", "CC-CV 3C": "cccv_3C",
            "LQ optimal": "optimal", "health-aware": "health_aware",
            "health-aware without the coolant": "health_aware_no_coolant"}
    for label, key in fair.items():
        p = yr[key]
        checks.append((r"\| " + lit(label) + r" \| " + NUM + r" \| " + NUM + r" \| " + " / ".join([NUM] * 3)
                       + r" \| " + NUM + r" \| (\d+) \| " + NUM + r" \|",
                       [p["capacity_fade_pct"], p["capacity_fade_per_1000_efc_pct"], p["fade_calendar_pct"],
                        p["fade_cycle_pct"], p["fade_break_in_pct"], p["resistance_rise_pct"], p["efc"],
                        p["charge_065_090_s_mean"] / 60],
                       [".2f", ".3f", ".2f", ".2f", ".2f", ".2f", "d", ".1f"]))
    fp = summary("foreign-plants")["plants"]
    names = {"ecm2rc": "2-RC LFP (issue 11)", "pybamm_lfp": "PyBaMM SPMe LFP", "nmc811": "NMC811 2-RC ECM",
             "lfp_hyst": "LFP 2-RC ECM with hysteresis", "lco_pouch": "LCO pouch, C, Model Exchange"}
    for key, label in names.items():
        p = fp[key]
        ends = [p["charges"][c]["soc_end"] for c in ("lq_0.2", "lq_0.6", "cccv_0.2", "cccv_0.6")]
        over = max((c["V_meas_max_V"] - c["V_limit_max_V"]) * 1e3 for c in p["charges"].values())
        fa = p["false_alarms"]
        soc = r"\**" + NUM + r"\**"
        ie = p["identification_error"]
        checks.append((r"\| " + lit(label) + r" \| " + " / ".join([NUM] * 4) + r" \| " + NUM + r" \| "
                       + ", ".join([soc] * 4) + r" \| " + NUM + r" \| (\d+) s, " + NUM + r" C \| (\d+)/(\d+) \|",
                       [100 * ie["capacity_rel"], 100 * ie["R0_rel"], 100 * ie["mCp_rel"], 100 * ie["hA_rel"],
                        ie["ocv_rms_mV"], *ends, over, p["fault"]["detect_delay_s"],
                        degc(p["fault"]["T_max_K"]), fa["false_alarms"], fa["runs"]],
                       [".2f", ".2f", ".2f", ".0f", ".1f", ".3f", ".3f", ".3f", ".3f", ".1f", ".0f", ".1f", "d", "d"]))
    checks += _pack_checks()
    return checks


def _pack_checks():
    """The pack study (issue 25): README section "Packs"."""
    pk = summary("pack")
    ch, fl = pk["charges"], pk["fault_location"]
    checks = []
    for key, c in ch.items():
        label = (f"| {c['arrangement']} | {'yes' if c['balance'] else 'no'} | "
                 f"{c['soc_target']:.2f} | ")
        checks.append((r"\| " + lit(label[2:]) + NUM + " / " + NUM + r" mV \| " + NUM + r" C \| "
                       + NUM + " / " + NUM + r" \|",
                       [c["V_t_max_over_limit_mV"], c["V_t_meas_max_over_limit_mV"],
                        degc(c["T_max_K"]), c["soc_spread_final"], c["group_soc_spread_final"]],
                       [".2f", ".2f", ".2f", ".4f", ".4f"]))
    checks.append((r"final SOC spread to " + NUM + r" of the unbalanced one on the 1p12s pack to "
                   r"0\.95, and to " + NUM + r" \(1p12s\) and " + NUM + r" \(4p24s groups\) on the "
                   r"charges to full; on the 4p24s pack to 0\.95 only to " + NUM + r" of it \(groups; "
                   + NUM + " for the cells",
                   [ch["1p12s_balanced"]["soc_spread_ratio"], ch["1p12s_full"]["soc_spread_ratio"],
                    ch["4p24s_full"]["group_soc_spread_ratio"],
                    ch["4p24s_balanced"]["group_soc_spread_ratio"],
                    ch["4p24s_balanced"]["soc_spread_ratio"]], [".3f"] * 5))
    checks.append((r"\(" + NUM + r" % of SOC on average",
                   [100 * ch["4p24s_balanced"]["group_soc_hat_error_spread"]], [".2f"]))
    a, b = fl["1p12s"], fl["4p24s"]
    checks.append((r"located in the right cell in (\d+) of (\d+) placements \(1p12s\) and (\d+) of "
                   r"(\d+) \(4p24s\), (\d+) s after the onset on average \(at most (\d+) s\), with "
                   r"(\d+) false alarms over (\d+) full charges",
                   [a["n_located"], a["n_placements"], b["n_located"], b["n_placements"],
                    (a["delay_mean_s"] + b["delay_mean_s"]) / 2, max(a["delay_max_s"], b["delay_max_s"]),
                    a["n_false_alarms"] + b["n_false_alarms"],
                    a["n_no_fault_packs"] + b["n_no_fault_packs"]], ["d"] * 8))
    checks.append((r"the faulty cell peaks at " + NUM + " C", [degc(pk["mode2"]["T_max_faulty_K"])],
                   [".1f"]))
    return checks


def _format(value, fmt):
    text = format(round(value) if fmt == "d" else value, fmt)
    return text[1:] if text.startswith("-") and float(text) == 0 else text  # no "-0.00"


def test_the_readme_numbers_are_the_committed_results():
    text = README.read_text()
    wrong = []
    for phrase, values, fmts in _checks():
        m = re.search(phrase.replace(" ", r"\s+"), text)  # the README wraps its lines
        if m is None:
            wrong.append(f"README.md: no phrase matching {phrase!r}")
            continue
        for shown, value, fmt in zip(m.groups(), values, fmts):
            if fmt is None:
                continue  # a paper number, or one with its own precision (checked elsewhere)
            if shown != _format(value, fmt):
                wrong.append(f"README.md: {m.group(0)!r} shows {shown}, the committed result is "
                             f"{_format(value, fmt)} ({value!r})")
    assert not wrong, "\n".join(wrong)


def test_the_readme_names_the_paper_numbers_of_report_py():
    """The year table's paper columns are the numbers the study reports compare with."""
    from cosim.scenarios.report import PAPER

    text = README.read_text()
    for label, key in PROTOCOLS.items():
        m = re.search(r"\| " + lit(label) + r" \| " + r" \| ".join([NUM] * 4), text)
        assert m, label
        assert float(m.group(2)) == PAPER["year"]["capacity_fade_pct"][key]
        assert float(m.group(4)) == PAPER["year"]["resistance_rise_pct"][key]


def test_identify_statistics_in_the_readmes_are_the_benchmark_figures():
    """``identify_sim_h`` and ``identify_steps`` of ``bench_identify`` (deterministic) as the
    READMEs state them; the LCO pouch cell's as its committed report states them."""
    pytest.importorskip("pythonfmu")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_identify
    finally:
        sys.path.pop(0)
    fig = bench_identify.run(print_fn=lambda line: None)
    main, exchange = README.read_text(), EXCHANGE_README.read_text()
    m = re.search(r"`identify_sim_h` ([\d.]+) h of cell-lab tests in `identify_steps` ([\d,]+) plant steps", main)
    assert m and m.group(1) == f"{fig['identify_sim_h']:.1f}" and m.group(2) == f"{fig['identify_steps']:,}"
    m = re.search(r"`identify_sim_h` ([\d.]+) h simulated in\s+`identify_steps` ([\d.]+)k plant steps", exchange)
    assert m and m.group(1) == f"{fig['identify_sim_h']:.1f}" and m.group(2) == f"{fig['identify_steps'] / 1e3:.1f}"
    report = (ROOT / "results" / "foreign-plants" / "lco_pouch" / "cell_report.md").read_text()
    h, steps = re.search(r"\(([\d.]+) h simulated in (\d+) plant steps\)", report).groups()
    m = re.search(r"LCO pouch cell in\s+about \d+ s \((\d+) h simulated in ([\d.]+)k steps", exchange)
    assert m and m.group(1) == f"{float(h):.0f}" and m.group(2) == f"{int(steps) / 1e3:.1f}"


def _block_after(text: str, heading: str, lang: str = "python") -> str:
    sec = text.split(heading, 1)[1]
    return re.search(r"```" + lang + r"\n(.*?)```", sec, re.DOTALL).group(1)


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def test_the_master_example_prints_what_the_readme_says(tmp_path, battery_fmus):
    """The README's co-simulation example, run as written (from a folder with the plant
    FMU at fmus/Battery.fmu), prints exactly the lines the README shows."""
    text = README.read_text()
    heading = "## The master: a co-simulation in a few lines"
    code = _block_after(text, heading)
    printed = re.search(r"It prints\n\n```\n(.*?)```", text.split(heading, 1)[1], re.DOTALL).group(1)
    (tmp_path / "fmus").symlink_to(Path(battery_fmus["2.0"]).parent)
    (tmp_path / "example.py").write_text(code)
    p = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, env=_env(), capture_output=True,
                       text=True, timeout=600, check=False)
    assert p.returncode == 0, p.stderr
    assert p.stdout == printed
    assert (tmp_path / "out" / "run.csv").is_file()


def _readme_commands(prefix: str) -> list[str]:
    """The README's shell lines that start with ``prefix`` (comments stripped)."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(), re.DOTALL):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith(prefix):
                out.append(line)
    return out


def test_the_readme_commands_on_the_examples_run_as_written(tmp_path, battery_fmus):
    """``cosim simulate examples/...`` and ``cosim sweep examples/...`` as the README writes
    them, from a checkout-like folder: they run, and what they write is what the files ask."""
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    cmds = _readme_commands("cosim simulate examples/") + _readme_commands("cosim sweep examples/")
    assert len(cmds) == 2, cmds
    for cmd in cmds:
        argv = shlex.split(cmd)
        p = subprocess.run([sys.executable, "-m", "cosim.cli", *argv[1:]], cwd=tmp_path, env=_env(),
                           capture_output=True, text=True, timeout=900, check=False)
        assert p.returncode == 0, (cmd, p.stderr)
    sim = json.loads((tmp_path / "out" / "lq_charge_fault" / "summary.json").read_text())
    scn = tomllib.loads((ROOT / "examples" / "lq_charge_fault.toml").read_text())
    assert sim["status"] == "completed" and sim["t_end_s"] == scn["system"]["t_end_s"]
    # the 5 W fault at 10 min is detected: Mode 2 at the end, its estimate near 5 W
    assert sim["final"]["charger.mode"] == 2.0 and abs(sim["final"]["charger.f_hat"] - 5.0) < 0.5
    spec = tomllib.loads((ROOT / "examples" / "charge_mc.toml").read_text())
    n_runs = spec["sweep"]["samples"] * len(spec["grid"]["c_rate"])
    import csv

    with open(tmp_path / "out" / "sweeps" / "charge-mc" / "summary.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == n_runs and all(r["status"] == "ok" for r in table)
    assert {float(r["c_rate"]) for r in table} == set(spec["grid"]["c_rate"])
    # every run charged to its target (the capacity and R0 drawn within 10 %)
    assert all(abs(float(r["SOC_final"]) - spec["fixed"]["soc_target"]) < 5e-3 for r in table)


def test_the_sweep_spec_example_in_its_docstring_is_a_valid_spec():
    import cosim.sweep.spec as spec_module
    from cosim.sweep.spec import parse_spec

    block = re.search(r"::\n\n((?:    .*\n|\n)+)", spec_module.__doc__).group(1)
    text = "\n".join(line[4:] for line in block.splitlines())
    # as the docstring says, a spec in examples/ of a checkout (its [fmus] path is relative)
    spec = parse_spec(tomllib.loads(text), path=ROOT / "examples" / "docstring_example.toml")
    assert spec.workers == 2 and spec.scheduler is None
    assert spec.out == (ROOT / "out" / "sweeps" / "charge-mc").resolve() or \
        spec.out.resolve() == (ROOT / "out" / "sweeps" / "charge-mc").resolve()
    assert len(spec.sweep.runs) == 2 * 100


def test_every_example_is_named_in_the_readme():
    text = README.read_text()
    for f in (ROOT / "examples").iterdir():
        assert f"examples/{f.name}" in text, f.name
