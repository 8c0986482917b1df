"""Moved to :mod:`cosim.identification.experiments`; this path is that module itself, so every
name (and a monkeypatch of one) is shared."""
import sys

from cosim.identification import experiments as _moved

sys.modules[__name__] = _moved
