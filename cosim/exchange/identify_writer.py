"""Moved to :mod:`cosim.identification.writer`; this path is that module itself, so every
name (and a monkeypatch of one) is shared."""
import sys

from cosim.identification import writer as _moved

sys.modules[__name__] = _moved
