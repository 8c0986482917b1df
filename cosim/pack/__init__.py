"""Packs of cells: the arrangement of the cells (:mod:`.arrangement`), the pack
assembled from cell FMUs by a wiring block (:mod:`.wiring`) and the pack charger
(:mod:`.charger`, imported on first use: it loads the compiled controller stack). The
pack plant FMU itself is built from ``models/pack`` by :func:`cosim.build.build_pack_fmu`."""
from .arrangement import PackArrangement
from .wiring import PackWiring, battery_cell_start

__all__ = ["PackArrangement", "PackCharger", "PackWiring", "battery_cell_start"]


def __getattr__(name: str):
    if name == "PackCharger":
        from .charger import PackCharger

        return PackCharger
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
