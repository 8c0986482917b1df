"""Cost of the PyBaMM aging truth (cosim.aging.pybamm_truth) per simulated second.

Baseline measured in the same run: ``Simulation.step(1 s, save=False)`` with PyBaMM's
IDAKLU solver on the same model. Prints, for a 2C charge (changing current every tick:
the worst case, like a CV taper or the LQ charger) and a constant-current stretch:

* ``pybamm_simulation_step_ms``: PyBaMM's own stepping, ms per 1 s step (its default
  tolerances);
* ``pybamm_truth_step_ms``: the in-process CVODES step (a restart every second);
* ``pybamm_truth_lookahead_ms_per_s``: the master block at constant inputs (lookahead 64);
* ``pybamm_truth_cycle_s``: one study cycle (CC-CV 1C, SOC 0.1 -> 0.8 -> 0.1, charger stack
  and drive discharge in the master at 1 s);
and the ratios to the baseline. Run: ``cosim bench --only bench_pybamm_truth``.
"""
from __future__ import annotations

import time


def run(print_fn=print) -> dict:
    from cosim.extras import available

    if not available("pybamm"):
        print_fn("pybamm_truth: skipped (needs the 'pybamm' extra)")
        return {}
    from cosim.aging.pybamm_truth import PybammAgingCell, PybammCellBlock, compiled
    from cosim.scenarios import aging_pybamm as st

    c = compiled()
    n = 300
    one_C = c.Q_window_Ah

    # baseline: PyBaMM's Simulation.step (IDAKLU at PyBaMM's default tolerances, rtol 1e-4,
    # atol 1e-6, looser than the truth's 1e-6 / 1e-8), current changing every step
    cell = PybammAgingCell(0.5)
    sim = cell.reference_simulation(rtol=1e-4, atol=1e-6)
    sim.step(1.0, save=False, inputs=cell.reference_inputs(-2.0 * one_C, c.T_ref))
    t0 = time.perf_counter()
    for k in range(n):
        sim.step(1.0, save=False, inputs=cell.reference_inputs(-2.0 * one_C * (1 - 1e-4 * k), c.T_ref))
    base = (time.perf_counter() - t0) / n * 1e3

    cell = PybammAgingCell(0.5)
    cell.step(-2.0 * one_C, c.T_ref)
    t0 = time.perf_counter()
    for k in range(n):
        cell.step(-2.0 * one_C * (1 - 1e-4 * k), c.T_ref)
    step = (time.perf_counter() - t0) / n * 1e3

    b = PybammCellBlock("p", PybammAgingCell(0.3), lookahead=64)  # 1C charge, SOC 0.3 -> 0.72
    b.start(0.0, [0.0, c.T_ref])
    b.step(0.0, 1.0, [-one_C, c.T_ref])
    m = 1500
    t0 = time.perf_counter()
    for k in range(m):
        b.step(float(k), 1.0, [-one_C, c.T_ref])
    ahead = (time.perf_counter() - t0) / m * 1e3

    charger = st._Charger("cccv_1C")
    mdl = charger.model
    cell = PybammAgingCell(st.SOC_LO, st.AMBIENT_K)
    t0 = time.perf_counter()
    sig = st.simulate_cycle(charger, cell, st.BmsMemory(st.SOC_LO, 0.0, mdl.theta0, mdl.R0), 0.0)
    cycle = time.perf_counter() - t0

    figures = {"pybamm_simulation_step_ms": base, "pybamm_truth_step_ms": step,
               "pybamm_truth_lookahead_ms_per_s": ahead, "pybamm_truth_cycle_s": cycle,
               "pybamm_truth_cycle_ticks": len(sig["t"])}
    print_fn(f"pybamm_simulation_step_ms: {base:.2f} ms (baseline, IDAKLU)")
    print_fn(f"pybamm_truth_step_ms: {step:.2f} ms ({base / step:.1f}x faster than the baseline)")
    print_fn(f"pybamm_truth_lookahead_ms_per_s: {ahead:.3f} ms ({base / ahead:.0f}x faster than the baseline)")
    print_fn(f"pybamm_truth_cycle_s: {cycle:.2f} s for {len(sig['t'])} ticks of 1 s "
             f"({cycle / len(sig['t']) * 1e3:.2f} ms per tick with the charger stack)")
    return figures


if __name__ == "__main__":
    run()
