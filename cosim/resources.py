"""Where the package finds its model sources and writes its FMUs: one place for every path.

The same code runs from a source checkout (``pip install -e .``, or ``PYTHONPATH``
pointing at it) and from an installed wheel, and reads nothing else:

* :func:`models_dir`: the model sources (``models/`` of the checkout; in a wheel the
  same files, shipped as the package data ``cosim/_models``, mapped by pyproject.toml).
* :func:`fmus_dir`: the default output folder of ``cosim build`` and
  ``cosim export-controller``: ``fmus/`` of the checkout, otherwise the per-user cache
  ``$COSIM_CACHE_DIR/fmus`` (default ``$XDG_CACHE_HOME/cosim/fmus`` or
  ``~/.cache/cosim/fmus``; :func:`cosim.ccache.cache_dir`).
* :func:`source_checkout`: the checkout the running package lives in, or None when it
  is installed; only ``cosim bench`` (``benchmarks/``) and the committed study results
  (``results/``) need one.

The cell data (``cosim/data``) and the C sources of the package's own libraries
(``cosim/fmu/handshake.c``, ``cosim/control/*.c``) are package data next to the modules that
read them.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["ResourceError", "benchmarks_dir", "fmus_dir", "models_dir", "results_dir", "source_checkout"]

_PACKAGE_DIR = Path(__file__).resolve().parent
#: name of the model sources inside an installed package (pyproject.toml: package-dir)
PACKAGED_MODELS = "_models"


class ResourceError(RuntimeError):
    """A resource the command needs is not part of this installation (the message says which)."""


def source_checkout() -> Path | None:
    """The repository folder this package runs from, or None for an installed package.

    A checkout is the folder above ``cosim/`` holding ``pyproject.toml`` and ``models/``
    (an installed package sits in ``site-packages``, which has neither)."""
    root = _PACKAGE_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / "models").is_dir():
        return root
    return None


def models_dir() -> Path:
    """The folder of the model sources (``battery/``, ``controller/``, ``fmi/``, ``foreign/``)."""
    root = source_checkout()
    if root is not None:
        return root / "models"
    packaged = _PACKAGE_DIR / PACKAGED_MODELS
    if packaged.is_dir():
        return packaged
    raise ResourceError(f"the model sources are missing: neither a source checkout above {_PACKAGE_DIR} "
                        f"nor the package data {packaged} (reinstall battery-cosim)")


def fmus_dir() -> Path:
    """Default folder of the FMUs this package builds (see the module doc)."""
    root = source_checkout()
    if root is not None:
        return root / "fmus"
    from cosim.ccache import cache_dir

    return cache_dir() / "fmus"


def benchmarks_dir() -> Path | None:
    """``benchmarks/`` of the source checkout (None for an installed package)."""
    root = source_checkout()
    return root / "benchmarks" if root is not None and (root / "benchmarks").is_dir() else None


def results_dir() -> Path | None:
    """``results/`` of the source checkout: the committed runs of the studies (None for an
    installed package, which does not ship them)."""
    root = source_checkout()
    return root / "results" if root is not None and (root / "results").is_dir() else None
