"""The ``cosim`` command as a newcomer meets it (issue 15): user errors are one line
naming what and where with exit status 2; every option shows its help and default."""
import argparse

import pytest

from cosim import cli
from cosim.scenarios import STUDIES


def bad_outs(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return {"/proc/forbidden": "/proc", str(a_file): "exists and is not a folder",
            "/dev/null/x": "/dev/null is not a folder"}


@pytest.mark.parametrize("command", ["run", "simulate"])
def test_unusable_output_folder_is_one_line_and_status_2(command, tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text("[system]\nt_end_s = 5.0\n")
    first = ["run", "charge", "--quick"] if command == "run" else ["simulate", str(scenario)]
    for out, why in bad_outs(tmp_path).items():
        assert cli.main(first + ["--out", out]) == 2
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith(f"cosim {command}: --out {out}: ") and why in lines[0]


def test_unknown_study_and_missing_scenario_are_usage_errors(tmp_path, capsys):
    assert cli.main(["run", "chrage"]) == 2
    err = capsys.readouterr().err
    assert "unknown study 'chrage'" in err and "charge" in err
    assert cli.main(["simulate", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_run_help_lists_every_study(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    out = capsys.readouterr().out
    for name in STUDIES:
        assert f"  {name} " in out, name
    assert set(cli.STUDY_HELP) == set(STUDIES)


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def test_every_argument_has_help_and_every_option_its_default():
    parser = cli.build_parser()
    missing = []
    for name, sub in _subparsers(parser):
        formatter = sub._get_formatter()
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            if not action.help:
                missing.append(f"{name} {action.dest}: no help")
                continue
            if action.option_strings and not action.required:
                text = formatter._get_help_string(action) % {"default": action.default}
                if "default" not in text.lower():
                    missing.append(f"{name} {action.option_strings[0]}: no default in {text!r}")
    assert not missing, "\n".join(missing)


def test_export_controller_both_honours_out(tmp_path, capsys):
    """--fmi both --out F.fmu: F.fmu (FMI 2.0) and F-fmi3.fmu (FMI 3.0), nothing in fmus/;
    a path without .fmu is a folder for the default names (issue 22)."""
    from fmpy import read_model_description

    from cosim.exchange.cli import controller_targets
    from cosim.exchange.controller_fmu import default_path

    before = {v: (default_path(v).stat().st_mtime if default_path(v).exists() else None) for v in (2, 3)}
    out = tmp_path / "sub" / "cc.fmu"
    assert cli.main(["export-controller", "--fmi", "both", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out), str(tmp_path / "sub" / "cc-fmi3.fmu")]
    assert read_model_description(str(out)).fmiVersion == "2.0"
    assert read_model_description(printed[1]).fmiVersion == "3.0"
    assert before == {v: (default_path(v).stat().st_mtime if default_path(v).exists() else None)
                      for v in (2, 3)}
    assert controller_targets(str(tmp_path / "d"), "both") == [
        (2, tmp_path / "d" / "ChargeController.fmu"), (3, tmp_path / "d" / "ChargeController-fmi3.fmu")]
    assert controller_targets(str(out), "3") == [(3, out)]
    assert controller_targets(None, "2") == [(2, None)]


def test_run_all_says_which_study_how_far_and_how_long(tmp_path, monkeypatch):
    """cosim run all prints a line as each study starts and ends, with its key numbers."""
    from cosim import scenarios

    def fake(name):
        def run(out, quick=False):
            out.mkdir(parents=True, exist_ok=True)
            (out / "report.md").write_text(f"# {name}\n\nok\n")
            return {"optimal": {"soc_end": 0.97954}} if name == "charge" else {"x": 1.5}
        return run

    monkeypatch.setattr(scenarios, "STUDIES", {n: fake(n) for n in scenarios.STUDIES})
    lines = []
    scenarios.run_all(tmp_path, quick=True, progress=lines.append)
    n = len(scenarios.STUDIES) - 1  # without "all"
    starts = [x for x in lines if x.endswith(" ...")]
    ends = [x for x in lines if " done in " in x]
    assert len(starts) == len(ends) == n
    assert starts[0].startswith(f"[1/{n}] charge: running into ") and ends[-1].startswith(f"[{n}/{n}] ")
    assert "    end SOC (target 0.98): optimal 0.9795" in lines
    assert (tmp_path / "report.md").is_file()
