"""Packs of cells: the arrangement of the cells (:mod:`.arrangement`), and the pack
assembled from cell FMUs by a wiring block (:mod:`.wiring`). The pack plant FMU itself
is built from ``models/pack`` by :func:`cosim.build.build_pack_fmu`."""
from .arrangement import PackArrangement
from .wiring import PackWiring, battery_cell_start

__all__ = ["PackArrangement", "PackWiring", "battery_cell_start"]
