"""Moved to :mod:`cosim.fmu.isolation` (the FMU layer); this path is that module itself, so
every name (and a monkeypatch of one) is shared."""
import sys

from cosim.fmu import isolation as _moved

sys.modules[__name__] = _moved
