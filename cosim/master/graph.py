"""Graphs of a system's connections: strong components, the algebraic-loop check, the
topological order of the feedthrough blocks (cuts of non-direct edges), the step-6 order
of state blocks, and the start-up order with the loops settled at t0 (module docstring
of :mod:`cosim.master`: "Feedthrough and algebraic loops", "Initialization")."""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import AlgebraicLoopError, InitializationLoopError
from .structure import BlockInfo, Conn

__all__ = ["INIT_MAX_ROUNDS", "INIT_RTOL", "InitStep", "strong_components", "check_loops",
           "toposort", "step_order", "init_schedule", "settled", "init_loop_error"]


#: most rounds of the iteration of a loop at t0 in initialization mode
INIT_MAX_ROUNDS = 1000
#: a loop at t0 has settled when no exchanged value changes in a round by more than this
#: times max(|value|, 1) (SI units): far above double round-off, far below any resolution
#: of a physical quantity
INIT_RTOL = 1e-12


@dataclass
class InitStep:
    """One step of the start-up: start the blocks in ``blocks`` one after the other
    (``loop`` False: one block), or settle the FMUs of a loop at t0 in initialization
    mode first (``loop`` True; ``conns``: the connections among them)."""

    blocks: list
    loop: bool = False
    conns: list | None = None


def can_iterate(b: BlockInfo) -> bool:
    """A block the master can evaluate repeatedly at t0: an FMU in initialization mode."""
    return (b.is_fast and callable(getattr(b.block, "enter_initialization", None))
            and callable(getattr(b.block, "initialization_outputs", None)))


def strong_components(nodes: list[int], succ: dict[int, list[int]]) -> list[list[int]]:
    """Strongly connected components of the graph ``succ`` on ``nodes`` (Tarjan,
    iterative), in reverse topological order."""
    index, low, on, stack, comps = {}, {}, set(), [], []
    for root in nodes:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = len(index)
                stack.append(v)
                on.add(v)
            nxt = succ.get(v, [])
            if i < len(nxt):
                work.append((v, i + 1))
                w = nxt[i]
                if w not in index:
                    work.append((w, 0))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                comps.append(comp)
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
    return comps


def is_sampled_fmu(b: BlockInfo) -> bool:
    """An FMU state block without continuous states (a sampled controller, a discrete
    block): its outputs after a step are what it computed from the inputs it was given."""
    return (b.is_fast and not b.is_feedthrough
            and getattr(b.block, "n_states", None) == 0 and hasattr(b.block, "model_description"))


def step_order(order: list[BlockInfo], conns: list[Conn]) -> list[BlockInfo]:
    """Step-6 order: the order of addition, except that within a loop of FMU state blocks
    (a strongly connected component of their connections) the FMUs without continuous
    states step first (module docstring, step 6): a plant FMU then integrates over
    [t, t + h) with the command a controller FMU computed from the measurement at t,
    whatever the order the two were added in."""
    pos = {b.idx: i for i, b in enumerate(order)}
    fmus = [b.idx for b in order if b.is_fast and not b.is_feedthrough]
    succ: dict[int, list[int]] = {i: [] for i in fmus}
    for c in conns:
        if c.src_b in succ and c.dst_b in succ and c.dst_b not in succ[c.src_b]:
            succ[c.src_b].append(c.dst_b)
    key = {b.idx: (pos[b.idx], 1, pos[b.idx]) for b in order}
    by_idx = {b.idx: b for b in order}
    for comp in strong_components(fmus, succ):
        if len(comp) < 2:
            continue
        first = min(pos[i] for i in comp)
        for i in comp:
            key[i] = (first, 0 if is_sampled_fmu(by_idx[i]) else 1, pos[i])
    return sorted(order, key=lambda b: key[b.idx])


def init_schedule(bl: list[BlockInfo], conns: list[Conn]) -> list[InitStep]:
    """The start-up order (module docstring, "Initialization"): a block starts once every
    block feeding it has; in a cycle, a block whose missing inputs its outputs at t0 do
    not depend on (or that come from Python blocks declaring ``initial_outputs``) starts
    first; when every remaining block waits for such an input, the FMUs of a loop that
    no other waiting block feeds are settled together in initialization mode (one FMU
    alone, or a loop without FMUs, is cut at its first block)."""
    inc: dict[int, list[Conn]] = {b.idx: [] for b in bl}
    for c in conns:
        if c.src_b != c.dst_b:
            inc[c.dst_b].append(c)
    given = {b.idx for b in bl
             if not b.is_fast and getattr(b.block, "initial_outputs", None) is not None}

    def needed(c):  # the destination's outputs at t0 need this value; nothing stands in
        return c.dst_port in bl[c.dst_b].init_direct and c.src_b not in given

    done: set[int] = set()
    remaining = [b.idx for b in bl]
    steps = []
    while remaining:
        pick = next((i for i in remaining if all(c.src_b in done for c in inc[i])), None)
        if pick is None:
            pick = next((i for i in remaining
                         if all(c.src_b in done or not needed(c) for c in inc[i])), None)
        if pick is not None:
            group, loop = [pick], False
        else:
            group, loop = init_loop(bl, inc, remaining, needed)
        ids = set(group)
        inner = [c for c in conns if c.src_b in ids and c.dst_b in ids] if loop else None
        steps.append(InitStep([bl[i] for i in group], loop, inner))
        for i in group:
            remaining.remove(i)
            done.add(i)
    return steps


def init_loop(bl, inc, remaining, needed) -> tuple[list[int], bool]:
    """Every remaining block waits for a needed input from another one: the loop that no
    other waiting block feeds (the first such, in the order of addition). Returns its
    FMUs to settle together (True), or the one block to start first (False)."""
    rem = set(remaining)
    succ: dict[int, list[int]] = {i: [] for i in remaining}
    for i in remaining:
        for c in inc[i]:
            if c.src_b in rem and needed(c):
                succ[c.src_b].append(i)
    comps = strong_components(remaining, succ)
    comp_of = {i: k for k, comp in enumerate(comps) for i in comp}
    fed = {comp_of[j] for i in remaining for j in succ[i] if comp_of[j] != comp_of[i]}
    sources = [comp for k, comp in enumerate(comps) if k not in fed]
    comp = sorted(min(sources, key=min))
    fmus = [i for i in comp if can_iterate(bl[i])]
    if len(fmus) >= 2:
        return fmus, True
    if fmus:
        return fmus, False
    return [next((i for i in comp if bl[i].is_fast), comp[0])], False


def settled(prev: list[float], cur: list[float]) -> bool:
    """True when no value of ``cur`` differs from ``prev`` by more than INIT_RTOL
    times max(|value|, 1)."""
    return all(a == b or abs(a - b) <= INIT_RTOL * max(abs(a), abs(b), 1.0)
               for a, b in zip(prev, cur))


def init_loop_error(step: InitStep, what: str, t0: float) -> InitializationLoopError:
    names = [b.name for b in step.blocks]
    pairs = [(c.src, c.dst) for c in step.conns]
    seen = []
    for p in pairs:  # array connections: one entry per element
        if p not in seen:
            seen.append(p)
    return InitializationLoopError(
        f"the loop at t = {t0:.9g} s through blocks {', '.join(names)} "
        f"({', '.join(f'{a} -> {b}' for a, b in seen)}) {what}: the outputs of each of these "
        f"FMUs at the start time depend on inputs fed by the others (their model "
        f"descriptions' InitialUnknowns); give the loop a consistent start (start values, "
        f"a block with initial_outputs in the loop) or break it", names, seen, time=t0)



def check_loops(bl: list[BlockInfo], ft: list[BlockInfo], hard: dict[int, list[Conn]]) -> None:
    """Tarjan SCC on the direct edges; raise AlgebraicLoopError for a cycle."""
    adj = {i: [c.dst_b for c in cs] for i, cs in hard.items()}
    sccs = strong_components([b.idx for b in ft], adj)
    for comp in sccs:
        cs = set(comp)
        if len(comp) == 1 and comp[0] not in adj[comp[0]]:
            continue
        # an explicit cycle inside the component
        start = min(comp)
        path, conn_path, seen = [start], [], {start}

        def dfs(v):
            for c in hard[v]:
                w = c.dst_b
                if w not in cs:
                    continue
                if w == start:
                    conn_path.append(c)
                    return True
                if w not in seen:
                    seen.add(w)
                    path.append(w)
                    conn_path.append(c)
                    if dfs(w):
                        return True
                    path.pop()
                    conn_path.pop()
            return False

        dfs(start)
        names = [bl[i].name for i in path]
        text = ", ".join(f"{c.src} -> {c.dst}" for c in conn_path)
        raise AlgebraicLoopError(
            f"algebraic loop through blocks {', '.join(names)}: {text} (each of these inputs "
            f"acts directly on its block's outputs at the same tick; break the loop with a "
            f"block without feedthrough, e.g. a unit delay, or declare fewer direct inputs)",
            names, [(c.src, c.dst) for c in conn_path])

def toposort(bl: list[BlockInfo], ft: list[BlockInfo], hard: dict[int, list[Conn]],
              soft: dict[int, list[Conn]]) -> tuple[list[BlockInfo], list[Conn]]:
    """Topological order of phase A; soft edges that would close a cycle are cut."""
    ids = [b.idx for b in ft]
    edges = {i: set() for i in ids}
    for i in ids:
        for c in hard[i]:
            edges[i].add(c.dst_b)
    cut = []
    # add soft edges one by one if they keep the graph acyclic
    for i in ids:
        for c in soft[i]:
            if c.dst_b == i or reaches(edges, c.dst_b, i):
                cut.append(c)
            else:
                edges[i].add(c.dst_b)
    indeg = {i: 0 for i in ids}
    for i in ids:
        for j in edges[i]:
            indeg[j] += 1
    ready = [i for i in ids if indeg[i] == 0]
    order = []
    while ready:
        ready.sort()
        i = ready.pop(0)
        order.append(bl[i])
        for j in edges[i]:
            indeg[j] -= 1
            if indeg[j] == 0:
                ready.append(j)
    assert len(order) == len(ids), "internal: cycle left after loop check"
    return order, cut

def reaches(edges, a, b) -> bool:
    seen, todo = set(), [a]
    while todo:
        v = todo.pop()
        if v == b:
            return True
        if v in seen:
            continue
        seen.add(v)
        todo.extend(edges[v])
    return False
