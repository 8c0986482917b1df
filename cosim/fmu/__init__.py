"""The FMU layer: the one place that talks to FMI 2.0 / 3.0 libraries.

==========================  ==============================================================
module                      job
==========================  ==============================================================
:mod:`.variables`           what one variable is: type, port kind, shape, start values
:mod:`.fmilog`              FMU log messages to the ``cosim.fmu`` logger
:mod:`.binding`             raw ctypes binding of an instance; typed value transfers
:mod:`.cosimulation`        Co-Simulation ``doStep`` and termination requests
:mod:`.model_exchange`      the Model Exchange integrator (usable without the master)
:mod:`.block`               :class:`FmuBlock`, the FMU as a block of the master
==========================  ==============================================================

Archive checks are in :mod:`cosim.fmu.archive`, errors in :mod:`cosim.errors`, the
interface to the master's generated loop in :mod:`cosim.fastblock`.
"""
from .block import FmuBlock
from .model_exchange import ModelExchangeIntegrator
from .variables import FmuVariable

__all__ = ["FmuBlock", "FmuVariable", "ModelExchangeIntegrator"]
