"""Wall time of ``cosim identify`` on the two-RC ECM plant (pythonfmu; the issue-11
variant, ``models/foreign/ecm2rc/ThermalEcm2RCVariant``): every experiment (C/20
capacity and pseudo-OCV sweeps, heater/coolant steps, six current pulses, ten entropy
rest runs) and every fit, with the cell file and the report written.

* ``identify_s``: wall time of one identification (goal: about a minute);
* ``identify_sim_h``: simulated time of all its experiments [h];
* ``identify_steps``: plant steps taken (large base steps where the experiment allows);
* ``identify_us_per_step``: wall time per plant step (FMU + master + cycler).

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ECM = ROOT / "models" / "foreign" / "ecm2rc"


def run(print_fn=print) -> dict:
    from cosim.identification.cell import identify
    from cosim.exchange.pfmu import build_fmu

    with tempfile.TemporaryDirectory(prefix="bench_identify_") as tmp:
        fmu = build_fmu(ECM / "ThermalEcm2RCVariant.py", Path(tmp) / "ThermalEcm2RCVariant.fmu",
                        project_files=[ECM / "ThermalEcm2RC.py"])
        t0 = time.perf_counter()
        ident = identify(fmu, ECM / "ThermalEcm2RCVariant.toml", Path(tmp) / "cell.toml")
        wall = time.perf_counter() - t0
    figures = {"identify_s": wall, "identify_sim_h": ident.sim_hours, "identify_steps": ident.n_steps,
               "identify_us_per_step": wall / ident.n_steps * 1e6}
    print_fn(f"identify_s: {wall:.2f} s")
    print_fn(f"identify_sim_h: {ident.sim_hours:.1f} h")
    print_fn(f"identify_steps: {ident.n_steps} steps")
    print_fn(f"identify_us_per_step: {figures['identify_us_per_step']:.1f} us")
    return figures


if __name__ == "__main__":
    run()
