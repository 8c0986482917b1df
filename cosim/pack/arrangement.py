"""How the cells of a pack are connected and placed: ``n_parallel`` cells in parallel
per group, ``n_series`` groups in series ("4p24s": 4 cells per group, 24 groups).

Topology: parallel groups in series (the "p-then-s" or SPM arrangement that the usual
"NpMs" name denotes). The cells of a group share both terminals, so they have one
terminal voltage and the group current splits between them by their internal voltages
and resistances; the groups carry the pack current one after the other, and the pack
voltage is the sum of the group voltages. This is how modules are built from
cylindrical cells (cells welded in parallel first, the groups then stacked in series),
and it is what a battery-management system sees: one voltage measurement and one
balancing circuit per series position, since paralleled cells cannot be told apart
electrically.

Numbering: cell ``k`` (0-based here and in C, 1-based in FMI 2 names ``SOC[k+1]``)
belongs to group ``k // n_parallel``; cells ``g*n_parallel ... (g+1)*n_parallel - 1``
form group ``g``, and group 0 is at the negative end of the pack.

Placement (thermal neighbours): the cells sit on a grid, the cells of a group side by
side in one row and the rows of the groups stacked in series order. A cell exchanges
heat with the cells next to it in its row (same group, position j +- 1) and with the
cells at the same position in the rows before and after (groups g +- 1).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["PackArrangement"]


@dataclass(frozen=True)
class PackArrangement:
    """``n_parallel`` cells in parallel per group, ``n_series`` groups in series."""

    n_parallel: int
    n_series: int

    def __post_init__(self):
        for name in ("n_parallel", "n_series"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"PackArrangement: {name} must be a positive integer, got {value!r}")

    @classmethod
    def parse(cls, text: str | PackArrangement) -> PackArrangement:
        """From the usual name, e.g. "4p24s" (also "4P24S")."""
        if isinstance(text, PackArrangement):
            return text
        m = re.fullmatch(r"\s*(\d+)\s*[pP]\s*(\d+)\s*[sS]\s*", str(text))
        if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
            raise ValueError(f"pack arrangement {text!r}: expected <Np>p<Ns>s with positive "
                             f"integers, e.g. '4p24s' (4 cells in parallel per group, 24 groups "
                             f"in series)")
        return cls(int(m.group(1)), int(m.group(2)))

    @property
    def name(self) -> str:
        """"4p24s"."""
        return f"{self.n_parallel}p{self.n_series}s"

    @property
    def n_cells(self) -> int:
        return self.n_parallel * self.n_series

    def group_of(self, k: int) -> int:
        """The group of cell ``k``."""
        return k // self.n_parallel

    def cells_of(self, g: int) -> range:
        """The cells of group ``g``."""
        return range(g * self.n_parallel, (g + 1) * self.n_parallel)

    def neighbours(self, k: int) -> list[int]:
        """The thermal neighbours of cell ``k`` (see the module docstring), ascending."""
        g, j = divmod(k, self.n_parallel)
        out = []
        if g > 0:
            out.append(k - self.n_parallel)
        if j > 0:
            out.append(k - 1)
        if j < self.n_parallel - 1:
            out.append(k + 1)
        if g < self.n_series - 1:
            out.append(k + self.n_parallel)
        return out

    def neighbour_pairs(self) -> list[tuple[int, int]]:
        """Every neighbouring pair (k, n) with k < n once."""
        return [(k, n) for k in range(self.n_cells) for n in self.neighbours(k) if n > k]

    def related(self, selector: str | None, from_dim: str, index: int, to_dim: str) -> list[int]:
        """Element dependencies for the FMU generator (cosim.build): the elements of the
        dimension ``to_dim`` ("cells" or "groups") that element ``index`` of ``from_dim``
        depends on. ``selector``: None (a group's cells / a cell's group), "group" (the
        cells of the same group), "neighbours" (the cell and its thermal neighbours)."""
        if selector is None and from_dim == "groups" and to_dim == "cells":
            return list(self.cells_of(index))
        if selector is None and from_dim == "cells" and to_dim == "groups":
            return [self.group_of(index)]
        if selector == "group" and to_dim == "cells":
            g = index if from_dim == "groups" else self.group_of(index)
            return list(self.cells_of(g))
        if selector == "neighbours" and from_dim == "cells" and to_dim == "cells":
            return sorted([index] + self.neighbours(index))
        raise ValueError(f"PackArrangement {self.name}: no element relation {selector!r} from "
                         f"{from_dim!r} to {to_dim!r}")
