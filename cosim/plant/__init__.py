"""Adapting a foreign plant FMU to the controller.

* :mod:`cosim.plant.portmap` - TOML port-map files: how a foreign plant FMU's variables
  (names, units, current sign, cooling and fault-heat inputs, parameters) map to the
  controller's signals; the master applies the map on the connections.
* :mod:`cosim.plant.check_plant` - ``cosim check-plant``: static checks of a plant FMU
  against its map and a short open-loop sanity test.
"""
