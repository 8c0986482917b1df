"""The mechanism of the compiled controller stack (:mod:`cosim.compiled`): the committed C
files are those of the current sources, every attribute of a compiled class is declared,
a controller pickles across the compiled and the uncompiled stack, and the stack falls
back to its Python source (with the reason) where it cannot be compiled. That the two
give the same doubles: tests/test_control_stack_kernel.py."""
from __future__ import annotations

import ast
import functools
import importlib.util
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cosim import compiled
from cosim.control import DEFAULT_MODEL as M
from cosim.control import ChargeController, GainTable, LQDesign

ROOT = Path(__file__).resolve().parents[1]


def test_the_c_files_are_made_from_the_current_sources():
    old = compiled.stale()
    assert not old, (f"the C files of {old} are not those of the current .py/.pxd files: "
                     f"run `python -m cosim.compiled generate` and commit cosim/_compiled/")


@pytest.mark.skipif(importlib.util.find_spec("Cython") is None, reason="needs Cython")
def test_cython_makes_the_committed_c_file_again(tmp_path):
    """The generation is reproducible (no path, time or machine in the C): Cython of the
    recorded version makes the committed file byte for byte (one small module; the
    others are covered by their recorded digests)."""
    import Cython

    name = "cosim.control.decision"
    if compiled.recorded(name)["cython"] != Cython.__version__:
        pytest.skip(f"the C files were made by Cython {compiled.recorded(name)['cython']}, "
                    f"this is {Cython.__version__}")
    (made,) = compiled.generate([name], out_dir=tmp_path)
    assert made.read_bytes() == compiled.c_source(name).read_bytes()


def _self_attributes(cls: ast.ClassDef) -> set[str]:
    """Names of ``self.<name>`` assigned (=, +=, tuple targets) in the class's methods."""
    names = set()

    def targets(node):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id == "self":
            names.add(node.attr)
        elif isinstance(node, (ast.Tuple, ast.List)):
            for elt in node.elts:
                targets(elt)

    for node in ast.walk(cls):
        if isinstance(node, ast.Assign):
            for t in node.targets:
                targets(t)
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets(node.target)
    return names


@pytest.mark.parametrize("module", compiled.MODULES[1:])
def test_every_attribute_of_a_compiled_class_is_declared(module):
    """A state a law sets without declaring it in the .pxd would live in the instance
    dict (correct, but as a Python object: slow), and a declared one that is no longer
    set is stale: both fail here. Declared attributes are public (pickles, tests and
    users read them as in Python)."""
    declared = compiled.declared_fields(module)
    tree = ast.parse(compiled.source(module).read_text())
    classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    assert declared, f"{module}.pxd declares no class"
    for name, fields in declared.items():
        assert name in classes, f"{module}.pxd declares a class {name} that the .py lacks"
        assigned = _self_attributes(classes[name])
        missing = sorted(assigned - set(fields))
        assert not missing, (f"{module}.{name} sets {missing}: declare them in "
                             f"{compiled.source(module, '.pxd').name}")
        unused = sorted(set(fields) - assigned)
        assert not unused, f"{module}.{name} declares {unused} but never sets them"
        private = sorted(f for f, vis in fields.items() if vis != "public")
        assert not private, f"{module}.{name}: declare {private} `cdef public`"


# ---- pickles across the compiled and the uncompiled stack -----------------------------
def _inputs(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return [(-1.0 if k else 0.0, 3.30 + 1e-3 * rng.standard_normal(),
             M.T_ambient + 0.1 * rng.standard_normal()) for k in range(n)]


def _ticks(ctrl, inputs, k0: int = 0):
    return np.array([ctrl.step(float(k0 + k), 1.0, u) for k, u in enumerate(inputs)])


def _start_and_pickle(table, inputs) -> tuple[bytes, bool]:
    ctrl = ChargeController(table=table)
    ctrl.start(0.0, inputs[0])
    _ticks(ctrl, inputs)
    return pickle.dumps(ctrl), ctrl.compiled


def _continue(blob: bytes, inputs, k0: int):
    ctrl = pickle.loads(blob)
    return _ticks(ctrl, inputs, k0), ctrl.compiled, type(ctrl.estimator).__name__


def test_a_controller_pickled_compiled_continues_uncompiled_and_back(pure_python):
    """300 ticks, pickle, 300 more ticks on the other side: the same outputs as without
    the interruption, both ways (a sweep may send a controller to a worker whose stack
    is not compiled)."""
    if not compiled.available():
        pytest.skip(f"the compiled stack is unavailable: {compiled.unavailable_reason()}")
    table = GainTable(LQDesign(M))
    first, then = _inputs(300, 1), _inputs(300, 2)
    whole = ChargeController(table=table)
    whole.start(0.0, first[0])
    ref = np.vstack([_ticks(whole, first), _ticks(whole, then, 300)])

    blob, was = _start_and_pickle(table, first)  # compiled here ...
    out, now, est = pure_python.call(_continue, blob, then, 300)  # ... uncompiled there
    assert was is True and now is False and est == "StateEstimator"
    assert out.tobytes() == ref[300:].tobytes()

    blob, was = pure_python.call(_start_and_pickle, table, first)  # and back
    out, now, _ = _continue(blob, then, 300)
    assert was is False and now is True
    assert out.tobytes() == ref[300:].tobytes()
    assert pickle.loads(pickle.dumps(whole)).estimator.P == whole.estimator.P


# ---- the fall-back to the Python source -----------------------------------------------
_PROBE = textwrap.dedent("""
    from cosim import compiled
    from cosim.control import DEFAULT_MODEL as M, ChargeController
    c = ChargeController()
    c.start(0.0, (0.0, M.ocv(0.6), M.T_ambient))
    y = c.step(0.0, 1.0, (0.0, M.ocv(0.6), M.T_ambient))
    print(repr((c.compiled, compiled.unavailable_reason(), y)))
""")


def _probe(env: dict, cwd: Path) -> tuple:
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


@functools.lru_cache(maxsize=1)
def _reference() -> tuple:
    return _probe(dict(os.environ, COSIM_PURE_PYTHON="1"), ROOT)


def test_a_source_newer_than_its_c_file_runs_uncompiled(tmp_path):
    """An edited law whose C file was not made again runs as Python (never the old C),
    and says so."""
    pkg = tmp_path / "cosim"
    shutil.copytree(ROOT / "cosim", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    limits = pkg / "control" / "limits.py"
    limits.write_text(limits.read_text() + "\n# an edit\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path), COSIM_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("COSIM_PURE_PYTHON", None)
    was, why, y = _probe(env, tmp_path)
    assert was is False and "cosim.control.limits" in why and "generate" in why
    assert y == _reference()[2]
    assert not (tmp_path / "cache").exists()  # nothing was compiled


def test_without_a_compiler_the_stack_runs_uncompiled(tmp_path):
    env = dict(os.environ, CC=str(tmp_path / "no-such-cc"),
               COSIM_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("COSIM_PURE_PYTHON", None)
    was, why, y = _probe(env, ROOT)
    assert was is False and "no-such-cc" in why and "C compiler" in why
    assert y == _reference()[2]
