"""A stiff Model Exchange FMU: the project's own test FMU ``Roberts.fmu``
(models/testfmus/roberts, FMI 3, Robertson's chemical kinetics with three states and its
Jacobian as directional derivatives) over its DefaultExperiment 1e-5 .. 1e8 s,
communication step 1e6 s,
the block's defaults (``solver="auto"``, rtol 1e-6): Dormand-Prince until the stiffness
test fires, then the Rosenbrock method RODAS3 (:mod:`cosim.fmu.rosenbrock`).

* ``roberts_me_s``: CPU time of the run (DOPRI5 alone: about 7e10 steps, a timeout);
* ``roberts_me_steps`` / ``roberts_me_jac``: accepted steps / Jacobian evaluations;
* ``roberts_me_max_rel_err``: max over the outputs y1, y2, y3 and the output times of
  the error relative to the value, against scipy's Radau at rtol 1e-10.

The FMU is built into a temporary folder (cosim/exchange/testfmus.py; needs a C
compiler). Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _radau(times, k):
    """Radau at rtol 1e-10 with the FMU's rate constants k = (k1, k2, k3)."""
    from scipy.integrate import solve_ivp

    k1, k2, k3 = k

    def f(t, y):
        return [-k1 * y[0] + k3 * y[1] * y[2], k1 * y[0] - k3 * y[1] * y[2] - k2 * y[1] ** 2, k2 * y[1] ** 2]
    return solve_ivp(f, (times[0], times[-1]), [1.0, 0.0, 0.0], method="Radau", rtol=1e-10,
                     atol=1e-14, t_eval=times).y


def run(print_fn=print) -> dict:
    from cosim.build import BuildError
    from cosim.exchange.testfmus import TESTFMUS_DIR, build_test_fmu

    with tempfile.TemporaryDirectory(prefix="bench_stiff_") as tmp:
        try:
            roberts = build_test_fmu(TESTFMUS_DIR / "roberts", "3", Path(tmp))
        except BuildError as e:
            print(f"bench_stiff: the test FMU Roberts cannot be built ({e}); skipped", file=sys.stderr)
            return {}
        return _measure(roberts, print_fn)


def _measure(roberts: Path, print_fn) -> dict:
    from cosim.fmu import archive
    from cosim.fmu import FmuBlock
    from cosim.master import System

    start = {v.name: v.start for v in archive.read_model_description(roberts).modelVariables}
    k = tuple(float(start[n]) for n in ("k1", "k2", "k3"))
    best = None
    log = logging.getLogger("cosim.fmu")
    level = log.level
    for rep in range(3):  # best of three: the machine is shared
        s = System(1e6, start_time=1e-5)
        blk = s.add(FmuBlock("rob", roberts, interface="me"))
        c = time.process_time()
        if rep:  # the repetitions say what the first said (the switch to RODAS3): once is enough
            log.setLevel(logging.WARNING)
        try:
            r = s.run(1e8)
        finally:
            log.setLevel(level)
        cpu = time.process_time() - c
        if best is None or cpu < best[0]:
            best = (cpu, r, blk.n_steps, blk.n_jac)
    cpu, r, steps, jac = best
    ref = _radau(np.asarray(r.time), k)
    err = 0.0
    for i, n in enumerate(("y1", "y2", "y3")):
        ok = ref[i] > 0
        err = max(err, float(np.max(np.abs(r[f"rob.{n}"][ok] - ref[i][ok]) / ref[i][ok])))
    figures = {"roberts_me_s": cpu, "roberts_me_steps": steps, "roberts_me_jac": jac,
               "roberts_me_max_rel_err": err}
    print_fn(f"roberts_me_s: {cpu:.3f} s")
    print_fn(f"roberts_me_steps: {steps} steps")
    print_fn(f"roberts_me_jac: {jac} evaluations")
    print_fn(f"roberts_me_max_rel_err: {err:.2g}")
    return figures
