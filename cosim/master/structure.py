"""The structure of a system: its blocks, their ports laid out in the signal vector, and
the checked connections between them (module docstring of :mod:`cosim.master`: "Ports").

:func:`build_structure` turns the blocks and connection specs a :class:`System` collected
into a :class:`Structure`; nothing here runs a block."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..fastblock import is_fast_block
from ..ports import PortMap, check_connection, check_kinds

__all__ = ["BlockInfo", "Conn", "Structure", "build_structure", "check_kinds_now", "split"]


class BlockInfo:
    """What the build knows of one block.

    ``idx``: position in the system; ``is_fast``: implements :mod:`cosim.fastblock` (FMU
    blocks); ``is_feedthrough``: its outputs at t depend on its inputs at t (step 3 of a
    tick), else a state block (step 6); ``period_ticks``: it runs at ticks k with
    k % period_ticks == 0, ``dt`` = period_ticks * h [s]; ``out_slot``/``in_slot``: first
    slot of its outputs/inputs in the signal vector V; ``pending_slot``: for a state block
    with period_ticks > 1, first slot where its step-6 outputs wait until its next tick
    publishes them (-1 otherwise).
    """

    def __init__(self, idx, block):
        self.idx = idx
        self.block = block
        self.name = block.name
        self.inputs = tuple(block.inputs)
        self.outputs = tuple(block.outputs)
        self.is_fast = is_fast_block(block)  # the fast-block interface (cosim.fastblock)
        sizes = getattr(block, "port_sizes", None) or {}
        kinds = getattr(block, "port_kinds", None) or {}
        #: port -> (first slot relative to out_slot/in_slot, number of slots);
        #: kinds: port -> "real"/"integer"/"boolean"
        self.out_at, self.in_at = {}, {}
        pos = 0
        for port in self.outputs:
            self.out_at[port] = (pos, int(sizes.get(port, 1)))
            pos += self.out_at[port][1]
        self.n_out = pos
        pos = 0
        for port in self.inputs:
            self.in_at[port] = (pos, int(sizes.get(port, 1)))
            pos += self.in_at[port][1]
        self.n_in = pos
        self.kinds = {port: kinds.get(port) or "real" for port in self.inputs + self.outputs}
        self.shapes = dict(getattr(block, "port_shapes", None) or {})
        ft = getattr(block, "feedthrough", False)
        self.direct = self._inputs_of(ft)
        self.is_feedthrough = (ft is True or (bool(ft) and len(self.direct) > 0)
                               or (self.is_fast and bool(block.direct_feedthrough)))
        init_ft = getattr(block, "init_feedthrough", ft)
        self.init_direct = self._inputs_of(init_ft)
        self.period_ticks = 1
        self.dt = 0.0
        self.out_slot = self.in_slot = self.pending_slot = -1

    def _inputs_of(self, ft):
        if ft is True:
            return frozenset(self.inputs)
        if not ft:
            return frozenset()
        names = frozenset(ft)
        bad = names - set(self.inputs)
        if bad:
            raise ValueError(f"block {self.name!r}: feedthrough names unknown inputs {sorted(bad)}")
        return names


@dataclass
class Conn:
    src_b: int
    src_port: str
    src_slot: int
    dst_b: int
    dst_port: str
    dst_slot: int
    mapping: PortMap
    src: str
    dst: str




@dataclass
class Structure:
    """A built system: ``blocks`` in the order of addition (``by_name``), the signal
    vector's layout (slot 0 = time; per block its outputs then its inputs; the pending
    outputs of slow state blocks after ``n_main``, ``n_slots`` in all; ``names`` and
    ``index`` of the first ``n_main`` slots, ``kinds`` of the non-real ones), and the
    connections (one per element of an array port; ``driven``: (block, input) -> the
    first of them)."""

    blocks: list[BlockInfo]
    by_name: dict[str, BlockInfo]
    names: list[str]
    index: dict[str, int]
    kinds: dict[str, str]
    n_main: int
    n_slots: int
    conns: list[Conn]
    driven: dict[tuple[int, str], Conn]


def split(ref: str, byname: Mapping[str, BlockInfo]) -> tuple[BlockInfo, str]:
    """``"block.port"`` -> (the block's info, the port name)."""
    if not isinstance(ref, str) or "." not in ref:
        raise ValueError(f"{ref!r} is not of the form 'block.port'")
    bn, port = ref.split(".", 1)
    if bn not in byname:
        raise ValueError(f"{ref!r}: no block named {bn!r} (blocks: {', '.join(byname)})")
    return byname[bn], port


def check_kinds_now(blocks: Mapping[str, Any], src: str, dst: str, mapping: PortMap | None) -> None:
    """Value kinds and array shapes of a connection whose blocks are already added
    (checked again, with everything else, when the system is built)."""
    ends = []
    for ref, attr in ((src, "outputs"), (dst, "inputs")):
        bn, _, port = ref.partition(".") if isinstance(ref, str) else ("", "", "")
        blk = blocks.get(bn)
        if blk is None or port not in tuple(getattr(blk, attr, ())):
            return
        kinds = getattr(blk, "port_kinds", None) or {}
        shapes = getattr(blk, "port_shapes", None) or {}
        ends.append((kinds.get(port) or "real", shapes.get(port) or ()))
    (sk, ss), (dk, ds) = ends
    check_kinds(src, sk, dst, dk, mapping)
    if ss != ds:
        raise ValueError(f"connection {src} -> {dst}: shapes differ ({src}: {ss or 'scalar'}, "
                         f"{dst}: {ds or 'scalar'})")


def build_structure(blocks: Mapping[str, Any], conn_specs: list, h: float) -> Structure:
    """Check the blocks (ports, periods on the grid of the base step ``h`` [s]), lay out
    the signal vector and check every connection spec ``(src, dst, mapping, convert_units)``."""
    if not blocks:
        raise ValueError("the system has no blocks")
    bl = [BlockInfo(i, b) for i, b in enumerate(blocks.values())]
    byname = {b.name: b for b in bl}
    for b in bl:
        if len(set(b.inputs)) != len(b.inputs) or len(set(b.outputs)) != len(b.outputs):
            raise ValueError(f"block {b.name!r}: duplicate port names")
        both = set(b.inputs) & set(b.outputs)
        if both:
            raise ValueError(f"block {b.name!r}: {sorted(both)} are both inputs and outputs")
        per = b.block.period
        if per is None:
            b.period_ticks = 1
        else:
            r = float(per) / h
            if not (r >= 1 - 1e-9) or abs(r - round(r)) > 1e-9 * max(1.0, r):
                raise ValueError(f"block {b.name!r}: period {per} s is not a positive integer "
                                 f"multiple of the base step {h} s")
            b.period_ticks = int(round(r))
        b.dt = b.period_ticks * h

    # slots: 0 = time; per block outputs then inputs; pending slots at the end
    names = ["time"]
    kinds = {}

    def slot_names(b, ports):
        out = []
        for port in ports:
            shape = b.shapes.get(port) or ()
            if not shape:
                out.append(f"{b.name}.{port}")
            else:  # an array port: one slot per element, row-major
                out += [f"{b.name}.{port}[{','.join(map(str, ix))}]" for ix in np.ndindex(*shape)]
            for nm in out[len(out) - (int(np.prod(shape)) if shape else 1):]:
                kinds[nm] = b.kinds[port]
        return out

    for b in bl:
        b.out_slot = len(names)
        names += slot_names(b, b.outputs)
        b.in_slot = len(names)
        names += slot_names(b, b.inputs)
    n_main = len(names)
    n = n_main
    for b in bl:
        if not b.is_feedthrough and b.period_ticks > 1 and b.outputs:
            b.pending_slot = n
            n += b.n_out

    # connections
    conns: list[Conn] = []
    driven: dict[tuple[int, str], Conn] = {}
    for src, dst, mapping, conv in conn_specs:
        sb, sp = split(src, byname)
        db, dp = split(dst, byname)
        if sp not in sb.outputs:
            raise ValueError(f"connection {src} -> {dst}: {sb.name!r} has no output {sp!r} "
                             f"(outputs: {', '.join(sb.outputs) or 'none'})")
        if dp not in db.inputs:
            raise ValueError(f"connection {src} -> {dst}: {db.name!r} has no input {dp!r} "
                             f"(inputs: {', '.join(db.inputs) or 'none'})")
        if (db.idx, dp) in driven:
            raise ValueError(f"input {dst} is connected twice (from {driven[(db.idx, dp)].src} "
                             f"and {src})")
        su = (getattr(sb.block, "units", None) or {}).get(sp)
        du = (getattr(db.block, "units", None) or {}).get(dp)
        m = check_connection(src, su, dst, du, mapping, conv)
        check_kinds(src, sb.kinds[sp], dst, db.kinds[dp], mapping)
        (so, sn), (do, dn) = sb.out_at[sp], db.in_at[dp]
        if sn != dn or (sb.shapes.get(sp) or ()) != (db.shapes.get(dp) or ()):
            raise ValueError(f"connection {src} -> {dst}: shapes differ ({src}: "
                             f"{sb.shapes.get(sp) or 'scalar'}, {dst}: {db.shapes.get(dp) or 'scalar'})")
        for j in range(sn):  # an array connection moves every element
            c = Conn(sb.idx, sp, sb.out_slot + so + j, db.idx, dp, db.in_slot + do + j,
                      m, src, dst)
            conns.append(c)
            driven.setdefault((db.idx, dp), c)
    return Structure(bl, byname, names, {nm: i for i, nm in enumerate(names)},
                     {nm: k for nm, k in kinds.items() if k != "real"}, n_main, n, conns, driven)
