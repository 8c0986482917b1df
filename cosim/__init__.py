"""battery-cosim: FMI co-simulation of safe, health-adaptive fast charging (Sattarzadeh et al.)."""
import sys as _sys

__version__ = "0.1.0"


class _CompiledStack:
    """The import hook of the controller stack compiled from its source: see
    :mod:`cosim.compiled` (imported by the first import of a submodule)."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        if not fullname.startswith("cosim.") or fullname == "cosim.compiled":
            return None
        from cosim import compiled

        return compiled.find_spec(fullname, path, target)


if _CompiledStack not in _sys.meta_path:
    _sys.meta_path.insert(0, _CompiledStack)
