"""A Co-Simulation host process for one FMU: ``python _fmpy_host.py FMU IN.csv OUT.csv``.

Run by tests/test_exchange_controller_fmu_portable.py under ``env -i`` as a stand-in
for a C host (the interpreter running this script only hosts the FMU; the controller
FMU's worker is another process with its own interpreter). fmpy's ``simulate_fmu``
applies the inputs of t_k, steps from t_k and reads the outputs at t_{k+1} (the
schedule of fmusim), logging on; fmpy prints the FMU's log to stdout. Exit status 0 when the
simulation ran to the end, 1 with the error on stderr otherwise.
"""
from __future__ import annotations

import sys

import numpy as np
from fmpy import simulate_fmu

OUTPUTS = ["I_cmd", "T_inf_cmd", "mode", "f_hat"]


def main(fmu: str, inputs: str, outputs: str) -> int:
    rows = np.genfromtxt(inputs, delimiter=",", names=True)
    signals = np.zeros(len(rows), dtype=[(n, float) for n in rows.dtype.names])
    for name in rows.dtype.names:
        signals[name] = rows[name]

    try:
        res = simulate_fmu(fmu, stop_time=float(rows["time"][-1]), output_interval=1.0, input=signals,
                           output=OUTPUTS, debug_logging=True)
    except Exception as e:  # noqa: BLE001 - the host's verdict for the test
        print(f"host: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    np.savetxt(outputs, np.column_stack([res[n] for n in ["time", *OUTPUTS]]), delimiter=",",
               header=",".join(["time", *OUTPUTS]), comments="", fmt="%.17g")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
