"""What a newcomer meets (issue 22): every ``cosim`` sub-command walked with bad inputs in
a subprocess, as a user runs it. Each must end with exit status 2 and exactly one line on
stderr that names what is wrong (the option, the file, the key), no traceback, and no
output folder left behind; the checks come before any work (a subprocess that starts
work would not fail in a second or two, and would leave its folder)."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from _plant import OWN_PORT_MAP

ROOT = Path(__file__).resolve().parents[1]
#: what the bad inputs create under the test's folder if a command starts its work
NEW = "new"


@pytest.fixture(scope="module")
def files(tmp_path_factory, battery_fmu, own_fmus):
    """Bad and good inputs: FMUs (a text file, a truncated archive, 200 flipped bytes in a
    binary stored without compression), port maps, scenarios, specs, an SSP 2.0 archive."""
    d = tmp_path_factory.mktemp("walk")
    f = {"dir": d, "fmu": Path(battery_fmu)}
    (d / "text.fmu").write_text("this is not an FMU\n")
    f["text_fmu"] = d / "text.fmu"
    data = Path(battery_fmu).read_bytes()
    (d / "truncated.fmu").write_bytes(data[: len(data) // 2])
    f["truncated_fmu"] = d / "truncated.fmu"
    f["flipped_fmu"] = flipped_binary(Path(battery_fmu), d / "flipped.fmu")
    own = d / "own.toml"
    own.write_text(OWN_PORT_MAP + "[limits]\nV_min_V = 2.0\nV_max_V = 3.6\n")
    f["map"] = own
    (d / "nolimits.toml").write_text(OWN_PORT_MAP + "[limits]\nV_min_V = 2.0\n")
    f["map_nolimits"] = d / "nolimits.toml"
    (d / "badvar.toml").write_text(OWN_PORT_MAP.replace('variable = "V_t"', 'variable = "V_tt"'))
    f["map_badvar"] = d / "badvar.toml"
    (d / "broken.toml").write_text("[outputs.V_t\nvariable = 'V_t'\n")
    f["map_broken"] = d / "broken.toml"
    (d / "fault.toml").write_text('[system]\nt_end_s = 20.0\n[[events]]\ntime_s = 5.0\n'
                                  'target = "plant.fault"\nvalue = 5.0\n')
    f["scenario_event"] = d / "fault.toml"
    (d / "typo.toml").write_text("[system]\nt_end_s = 20.0\n[plant]\nsoc_0 = 0.5\n")
    f["scenario_typo"] = d / "typo.toml"
    (d / "short.toml").write_text("[system]\nt_end_s = 5.0\n")
    f["scenario"] = d / "short.toml"
    (d / "both.toml").write_text('[sweep]\nfunction = "cosim.sweep.runs:charge_run"\nworkers = 2\n'
                                 'scheduler = "tcp://127.0.0.1:1"\n')
    f["spec_both"] = d / "both.toml"
    (d / "ok_spec.toml").write_text('[sweep]\nfunction = "cosim.sweep.runs:charge_run"\n'
                                    '[fixed]\nt_end_s = 10.0\n')
    f["spec"] = d / "ok_spec.toml"
    f["ssp"] = dahlquist_ssp(own_fmus / "fmi2" / "Dahlquist.fmu", d / "dahlquist.ssp")
    return f


def flipped_binary(src: Path, dest: Path, n: int = 200) -> Path:
    """``src`` rewritten with every member stored (no compression), then ``n`` bytes in the
    middle of the binary's data flipped in the file: the archive and its directory stay
    readable, only the member's CRC-32 tells."""
    import struct

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_STORED) as zout:
        for zi in zin.infolist():
            zout.writestr(zi.filename, zin.read(zi))
    with zipfile.ZipFile(dest) as z:
        zi = next(x for x in z.infolist() if x.filename.endswith(".so"))
    raw = bytearray(dest.read_bytes())
    # local file header: 30 bytes, then the name and the extra field (lengths at 26, 28)
    name_len, extra_len = struct.unpack_from("<HH", raw, zi.header_offset + 26)
    start = zi.header_offset + 30 + name_len + extra_len + zi.file_size // 2
    for i in range(start, start + n):
        raw[i] ^= 0xFF
    dest.write_bytes(bytes(raw))
    return dest


def dahlquist_ssp(fmu: Path, dest: Path) -> Path:
    """An SSP 2.0 archive of one component, the project's own Dahlquist test FMU."""
    ssd = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" name="d" version="2.0">
  <ssd:System name="root">
    <ssd:Elements>
      <ssd:Component name="dq" source="resources/Dahlquist.fmu">
        <ssd:Connectors><ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="1"/>
</ssd:SystemStructureDescription>"""
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu, "resources/Dahlquist.fmu")
    return dest


# (id, argv with {placeholders} of the files fixture, {new} below the test folder, text the
# line must contain); {new} is a path that must not exist after the command
CASES = [
    # build, run, simulate, bench
    ("build-pack", ["build", "--pack", "2x6"], "--pack: pack arrangement '2x6'"),
    ("build-out-file", ["build", "--out", "{map}"], "exists and is not a folder"),
    ("run-unknown-study", ["run", "chrage", "--out", "{new}/run"], "unknown study 'chrage'"),
    ("run-out-file", ["run", "charge", "--quick", "--out", "{map}"], "exists and is not a folder"),
    ("run-cell-missing", ["run", "charge", "--cell", "{dir}/nocell.toml", "--out", "{new}/run"],
     "--cell"),
    ("simulate-missing", ["simulate", "{dir}/nothere.toml", "--out", "{new}/sim"], "nothere.toml"),
    ("simulate-typo", ["simulate", "{scenario_typo}", "--out", "{new}/sim"], "did you mean 'soc0'"),
    ("simulate-event-target", ["simulate", "{scenario_event}", "--out", "{new}/sim"],
     "did you mean the input 'f'"),
    ("simulate-out-dev-null", ["simulate", "{scenario}", "--out", "/dev/null/x"],
     "--out /dev/null/x: cannot create this folder: /dev/null is not a folder"),
    ("bench-unknown", ["bench", "--only", "bench_plantt"], "did you mean 'bench_plant'"),
    # sweep
    ("sweep-missing", ["sweep", "{dir}/nospec.toml", "--out", "{new}/sw"], "nospec.toml"),
    ("sweep-workers-0", ["sweep", "{spec}", "--workers", "0", "--out", "{new}/sw"], "--workers"),
    ("sweep-workers-and-scheduler", ["sweep", "{spec_both}", "--out", "{new}/sw"], "not both"),
    ("sweep-out-file", ["sweep", "{spec}", "--out", "{map}"], "exists and is not a folder"),
    # check-plant
    ("check-plant-text-fmu", ["check-plant", "{text_fmu}", "--map", "{map}"], "not a valid FMU"),
    ("check-plant-truncated", ["check-plant", "{truncated_fmu}", "--map", "{map}"], "not a valid FMU"),
    ("check-plant-flipped", ["check-plant", "{flipped_fmu}", "--map", "{map}"],
     "entry 'binaries/linux64/Battery.so' is corrupt"),
    ("check-plant-missing-fmu", ["check-plant", "{dir}/none.fmu", "--map", "{map}"], "no FMU there"),
    ("check-plant-missing-map", ["check-plant", "{fmu}", "--map", "{dir}/none.toml"], "no port-map file"),
    ("check-plant-broken-map", ["check-plant", "{fmu}", "--map", "{map_broken}"], "not valid TOML"),
    ("check-plant-map-does-not-fit", ["check-plant", "{fmu}", "--map", "{map_badvar}"],
     "no variable 'V_tt'"),
    ("check-plant-soc0", ["check-plant", "{fmu}", "--map", "{map}", "--soc0", "1.5"],
     "argument --soc0: 1.5 is out of range"),
    ("check-plant-cell", ["check-plant", "{fmu}", "--map", "{map}", "--cell", "{dir}/no.toml"],
     "--cell"),
    # identify
    ("identify-text-fmu", ["identify", "{text_fmu}", "--map", "{map}", "--out", "{new}/c.toml"],
     "not a valid FMU"),
    ("identify-truncated", ["identify", "{truncated_fmu}", "--map", "{map}", "--out", "{new}/c.toml"],
     "not a valid FMU"),
    ("identify-missing-limit", ["identify", "{fmu}", "--map", "{map_nolimits}", "--out",
                                "{new}/c.toml"], "[limits] V_max_V is required"),
    ("identify-bad-limit", ["identify", "{fmu}", "--map", "{map}", "--out", "{new}/c.toml",
                            "--limit", "V_mx_V=3"], "--limit 'V_mx_V=3'"),
    ("identify-out-proc", ["identify", "{fmu}", "--map", "{map}", "--out", "/proc/nope/c.toml"],
     "--out /proc/nope/c.toml: cannot write"),
    ("identify-out-folder", ["identify", "{fmu}", "--map", "{map}", "--out", "{dir}"], "is a folder"),
    ("identify-report-proc", ["identify", "{fmu}", "--map", "{map}", "--out", "{new}/c.toml",
                              "--report", "/proc/nope/r.md"], "--report /proc/nope/r.md"),
    # export-controller, export-foreign
    ("export-controller-out-proc", ["export-controller", "--fmi", "both", "--out", "/proc/nope/c.fmu"],
     "--out /proc/nope/c.fmu"),
    ("export-controller-fmi", ["export-controller", "--fmi", "4"], "invalid choice: '4'"),
    ("export-controller-python", ["export-controller", "--out", "{new}/c.fmu", "--python",
                                  "{dir}/nopython"], "--python"),
    ("export-foreign-only", ["export-foreign", "--only", "ecm3rc"], "invalid choice: 'ecm3rc'"),
    # export-ssp
    ("export-ssp-stop-time", ["export-ssp", "--stop-time", "-5", "--out", "{new}/l.ssp"],
     "argument --stop-time: -5 is out of range"),
    ("export-ssp-step-0", ["export-ssp", "--step", "0", "--out", "{new}/l.ssp"], "argument --step"),
    ("export-ssp-step-negative", ["export-ssp", "--step", "-1", "--out", "{new}/l.ssp"], "argument --step"),
    ("export-ssp-stop-below-step", ["export-ssp", "--stop-time", "0.5", "--out", "{new}/l.ssp"],
     "shorter than one --step"),
    ("export-ssp-soc0", ["export-ssp", "--soc0", "1.5", "--out", "{new}/l.ssp"], "argument --soc0"),
    ("export-ssp-soc-r", ["export-ssp", "--soc-r", "0", "--out", "{new}/l.ssp"], "argument --soc-r"),
    ("export-ssp-c-rate-without-cccv", ["export-ssp", "--c-rate", "1", "--out", "{new}/l.ssp"],
     "needs --mode1 cccv"),
    ("export-ssp-nan", ["export-ssp", "--stop-time", "nan", "--out", "{new}/l.ssp"], "not a finite number"),
    ("export-ssp-plant-missing", ["export-ssp", "--plant", "{dir}/none.fmu", "--out", "{new}/l.ssp"],
     "--plant"),
    ("export-ssp-plant-text", ["export-ssp", "--plant", "{text_fmu}", "--out", "{new}/l.ssp"],
     "not a valid FMU"),
    ("export-ssp-map-missing", ["export-ssp", "--map", "{dir}/none.toml", "--out", "{new}/l.ssp"],
     "no port-map file"),
    ("export-ssp-controller-missing", ["export-ssp", "--controller", "{dir}/none.fmu", "--out",
                                      "{new}/l.ssp"], "--controller"),
    ("export-ssp-cell-missing", ["export-ssp", "--cell", "{dir}/none.toml", "--out", "{new}/l.ssp"],
     "--cell"),
    ("export-ssp-out-proc", ["export-ssp", "--out", "/proc/nope/l.ssp"], "--out /proc/nope/l.ssp"),
    ("export-ssp-out-folder", ["export-ssp", "--out", "{dir}"], "is a folder"),
    # run-ssp
    ("run-ssp-missing", ["run-ssp", "{dir}/none.ssp", "--csv", "{new}/r.csv"], "no SSP archive"),
    ("run-ssp-not-zip", ["run-ssp", "{text_fmu}", "--csv", "{new}/r.csv"], "not a ZIP archive"),
    ("run-ssp-stop-time-negative", ["run-ssp", "{ssp}", "--stop-time", "-5", "--csv", "{new}/r.csv"],
     "--stop-time -5 is not after the start time"),
    ("run-ssp-stop-time-nan", ["run-ssp", "{ssp}", "--stop-time", "nan"], "not a finite number"),
    ("run-ssp-step-0", ["run-ssp", "{ssp}", "--step", "0"], "argument --step: 0 is out of range"),
    ("run-ssp-csv-proc", ["run-ssp", "{ssp}", "--csv", "/proc/nope/r.csv"], "--csv /proc/nope/r.csv"),
    ("run-ssp-csv-folder", ["run-ssp", "{ssp}", "--csv", "{dir}"], "is a folder"),
    ("run-ssp-record-component", ["run-ssp", "{ssp}", "--record", "dqq.x", "--csv", "{new}/r.csv"],
     "names no component (did you mean 'dq'"),
    ("run-ssp-record-variable", ["run-ssp", "{ssp}", "--record", "dq.kk", "--csv", "{new}/r.csv"],
     "did you mean 'k'"),
    ("run-ssp-fmpy-ssp2", ["run-ssp", "{ssp}", "--fmpy", "--csv", "{new}/r.csv"],
     "reads SSP 1.x only"),
    # conformance
    ("conformance-no-folder", ["conformance", "{dir}/nodir", "--csv", "{new}/c.csv"], "no such folder"),
    ("conformance-a-file", ["conformance", "{map}"], "is a file, not a folder"),
    ("conformance-budget-negative", ["conformance", "{dir}", "--budget", "-1"], "argument --budget"),
    ("conformance-budget-0", ["conformance", "{dir}", "--budget", "0"], "argument --budget"),
    ("conformance-csv-proc", ["conformance", "{dir}", "--csv", "/proc/nope/c.csv"], "--csv /proc/nope"),
    ("conformance-host", ["conformance", "{dir}", "--host", "{dir}/nohost"], "--host"),
    ("conformance-fmusim", ["conformance", "{dir}", "--fmusim", "{dir}/nofmusim"], "--fmusim"),
]


def cosim(argv, cwd, timeout=120):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


@pytest.mark.parametrize("case, argv, says", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(case, argv, says, files, tmp_path):
    new = tmp_path / NEW
    subs = {k: str(v) for k, v in files.items()} | {"new": str(new)}
    args = [a.format(**subs) for a in argv]
    p = cosim(args, cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (args, p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr
    assert len(lines) == 1, p.stderr
    command = args[0]
    assert lines[0].startswith(f"cosim {command}: "), lines[0]
    assert says in lines[0], (says, lines[0])
    assert not new.exists(), f"{args}: left {sorted(str(x) for x in new.rglob('*'))} behind"
    assert not (tmp_path / "out").exists()  # nor a default output folder


def test_every_sub_command_is_walked():
    from test_cli import _subparsers

    from cosim.cli import build_parser

    walked = {c[1][0] for c in CASES}
    assert {name for name, _ in _subparsers(build_parser())} == walked


def test_a_map_that_does_not_fit_still_prints_the_report(files, tmp_path):
    """check-plant's report (the FAIL lines with their close matches) stays on stdout."""
    p = cosim(["check-plant", str(files["fmu"]), "--map", str(files["map_badvar"])], cwd=tmp_path)
    assert p.returncode == 2
    assert "FAIL  map [outputs.V_t]: the FMU has no variable 'V_tt'" in p.stdout
    assert "close matches: V_t" in p.stdout and "SKIP  open-loop test" in p.stdout


def test_archive_check_verifies_every_member_crc(files, battery_fmu):
    """200 flipped bytes in a stored binary: only its CRC-32 can tell; check_fmu names it
    (the undamaged FMU passes)."""
    from cosim import archive

    archive.check_fmu(battery_fmu)
    with pytest.raises(archive.FmuArchiveError, match=r"entry 'binaries/linux64/Battery\.so' is "
                                                      r"corrupt: Bad CRC-32") as e:
        archive.check_fmu(files["flipped_fmu"])
    assert e.value.entry == "binaries/linux64/Battery.so"
    # the damage is inside the data only: the archive's directory is intact
    assert len(archive.check_archive(files["flipped_fmu"])) == len(archive.check_archive(battery_fmu))


def test_help_has_no_markup_and_states_the_real_defaults():
    p = cosim(["--help"], cwd=ROOT)
    assert p.returncode == 0 and "``" not in p.stdout and ":func:" not in p.stdout
    assert "exit status" in p.stdout.lower() or "Exit status" in p.stdout
    p = cosim(["sweep", "--help"], cwd=ROOT)
    text = " ".join(p.stdout.split())
    assert "--progress show the progress bar also when stderr is not a terminal (default: shown only " \
           "when stderr is a terminal)" in text
    assert "default: off" not in text.split("--progress")[1].split("--dry-run")[0]
