"""Moved to :mod:`cosim.plant.check_plant` (adapting a plant); this path is that module itself, so
every name (and a monkeypatch of one) is shared."""
import sys

from cosim.plant import check_plant as _moved

sys.modules[__name__] = _moved
