"""Exchange with other tools: foreign plant FMUs, the controller FMU, SSP.

* port maps and ``cosim check-plant`` are in :mod:`cosim.plant` (re-exported here:
  ``cosim.exchange.portmap``, ``cosim.exchange.check_plant``, the names below).
* :mod:`cosim.exchange.pfmu` - building pythonfmu FMUs (foreign plants in
  ``models/foreign/``) with units and a complete ModelStructure.
* :mod:`cosim.exchange.controller_fmu` - the controller stack as a Co-Simulation FMU
  (FMI 2.0 and 3.0): a native C binary (``models/controller/``) that loads in any C host
  and runs the Python stack in a worker process
  (:mod:`cosim.exchange.controller_worker`).
* :mod:`cosim.exchange.ssp` - SSP 1.0/2.0: the closed loop as an archive; running SSPs of other tools.
"""
__all__ = ["CANONICAL", "PlantMap", "PortMapError", "PortSpec"]


def __getattr__(name: str):
    """The port-map names, imported on first use: the controller FMU's worker imports
    this package and must not need the port-map reader (nor tomllib on Python 3.10)."""
    if name in __all__:
        from cosim.plant import portmap

        return getattr(portmap, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
