"""Where the shared conformance corpus is: ``$COSIM_SHARED`` or, by default,
``<repo>/../shared`` (a clean clone with the shared folder beside it); tests that need it
skip, saying which path is missing, when it is not there. The project's own conformance
FMUs and its C host, which the tests run FMUs in besides fmpy and the master, are
built here: :func:`own_fmus` and :func:`host`."""
from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("COSIM_SHARED", REPO.parent / "shared"))
CORPUS = SHARED / "corpus"


def corpus(*parts: str) -> Path:
    """A path in the corpus; skips the test when the corpus or the path is not there."""
    if not CORPUS.is_dir():
        pytest.skip(f"conformance corpus not found at {CORPUS} (set COSIM_SHARED to the shared folder)")
    p = CORPUS.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} is not in the corpus")
    return p


_OWN: list[Path] = []


def own_fmus() -> Path:
    """The folder of the project's own conformance FMUs (``fmi2/``, ``fmi3/``; models in
    ``models/testfmus``), built once per test session into a temporary folder (the
    compiled libraries are cached by content hash, see cosim/exchange/testfmus.py)."""
    if not _OWN:
        from cosim.exchange.testfmus import build_test_fmus

        root = Path(tempfile.mkdtemp(prefix="cosim-testfmus-"))
        atexit.register(shutil.rmtree, root, True)
        build_test_fmus(root)
        _OWN.append(root)
    return _OWN[0]


def own(*parts: str) -> Path:
    """One of the own FMUs, e.g. ``own("fmi3", "Roberts.fmu")``."""
    p = own_fmus().joinpath(*parts)
    assert p.is_file(), f"{p}: no such test FMU (models/testfmus)"
    return p


def host() -> Path:
    """The project's C host ``cosim-host`` (models/host), built once if needed."""
    from cosim.fmu.host import build_host

    return build_host()
