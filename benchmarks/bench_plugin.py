"""What the pytest plugin (``cosim.testing.plugin``) costs a test session that does not use
it: its import, and pytest's start with and without it (``cosim bench --only bench_plugin``).

* ``plugin_import_ms``: importing the plugin in a fresh interpreter that has imported
  pytest (what pytest does when it loads the entry point); best of 7 interpreters;
* ``pytest_import_ms``: importing pytest itself, the same way (the baseline);
* ``plugin_import_vs_pytest_ratio``: the two above;
* ``pytest_collect_ms_with_plugin`` / ``_without_plugin``: ``pytest --collect-only`` of
  a one-test file, with the plugin and with it blocked (``-p no:...``), taking turns,
  best of 5 each; ``pytest_collect_overhead_ratio``: with / without;
* ``heavy_modules_imported``: numpy, scipy, fmpy and the master among the modules the
  import loaded (0: nothing heavy before a fixture is used).

Prints ``name: value unit`` lines and returns the figures as a dict.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "fmpy", "cosim.master", "cosim.fmu", "cosim.control")
_TIMED_IMPORT = """
import json, sys, time
{pre}
t0 = time.perf_counter()
import {module}
dt = time.perf_counter() - t0
print(json.dumps([dt, sorted(m for m in sys.modules if m in {heavy!r})]))
"""


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _timed_import(module: str, pre: str = "") -> tuple[float, list[str]]:
    code = _TIMED_IMPORT.format(pre=pre, module=module, heavy=HEAVY)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), check=True)
    dt, heavy = json.loads(out.stdout.strip().splitlines()[-1])
    return dt, heavy


def _collect(folder: Path, *args: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", *args],
                   cwd=folder, capture_output=True, env=_env(), check=True)
    return time.perf_counter() - t0


def run(print_fn=print, imports: int = 7, collects: int = 5) -> dict:
    """Run the plugin benchmark; print ``name: value unit`` lines; return the figures."""
    plugin = [_timed_import("cosim.testing.plugin", "import pytest") for _ in range(imports)]
    base = [_timed_import("pytest")[0] for _ in range(imports)]
    with tempfile.TemporaryDirectory(prefix="bench_plugin_") as tmp:
        folder = Path(tmp)
        (folder / "test_one.py").write_text("def test_one():\n    pass\n")
        with_, without = [], []
        for _ in range(collects):  # taking turns: both see the same load of the machine
            with_.append(_collect(folder, "-p", "cosim.testing.plugin"))
            without.append(_collect(folder, "-p", "no:cosim.testing.plugin"))
    out = {
        "plugin_import_ms": min(dt for dt, _ in plugin) * 1e3,
        "pytest_import_ms": min(base) * 1e3,
        "plugin_import_vs_pytest_ratio": min(dt for dt, _ in plugin) / min(base),
        "pytest_collect_ms_with_plugin": min(with_) * 1e3,
        "pytest_collect_ms_without_plugin": min(without) * 1e3,
        "pytest_collect_overhead_ratio": min(with_) / min(without),
        "heavy_modules_imported": max(len(h) for _, h in plugin),
    }
    units = {"plugin_import_ms": "ms", "pytest_import_ms": "ms", "pytest_collect_ms_with_plugin": "ms",
             "pytest_collect_ms_without_plugin": "ms"}
    for k, v in out.items():
        print_fn(f"{k}: {v:.4g}{' ' + units[k] if k in units else ''}")
    return out


if __name__ == "__main__":
    run()
