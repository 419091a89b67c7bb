"""Graph helpers: strongly connected components, levels, Gauss-Seidel order.

Kept free of FMI so it can be tested on plain integers/strings.
"""

from __future__ import annotations

from typing import Callable, Hashable, Iterable, Mapping, Sequence, TypeVar

N = TypeVar("N", bound=Hashable)

__all__ = ["strongly_connected_components", "condensation_levels", "gauss_seidel_order"]


def strongly_connected_components(nodes: Sequence[N], succ: Mapping[N, Iterable[N]]) -> list[list[N]]:
    """Tarjan's algorithm (iterative).  Returns SCCs in reverse topological order
    (an SCC comes before the SCCs it is reached from)."""
    index: dict[N, int] = {}
    low: dict[N, int] = {}
    on_stack: set[N] = set()
    stack: list[N] = []
    out: list[list[N]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(succ.get(w, ()))))
                    advanced = True
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(comp)
    return out


def condensation_levels(nodes: Sequence[N], succ: Mapping[N, Iterable[N]]) -> list[tuple[int, list[N], bool]]:
    """SCCs with their level (longest path from a source in the condensed DAG).

    Returns ``(level, members, is_cycle)`` sorted by level; ``is_cycle`` is true
    for an SCC with more than one node or a self-edge (an algebraic loop).
    Members keep the order of ``nodes``.
    """
    sccs = strongly_connected_components(nodes, succ)
    pos = {n: i for i, n in enumerate(nodes)}
    comp_of: dict[N, int] = {}
    for ci, members in enumerate(sccs):
        for m in members:
            comp_of[m] = ci
    level = [0] * len(sccs)
    # Tarjan yields SCCs in reverse topological order: iterate from the end
    for ci in range(len(sccs) - 1, -1, -1):
        for m in sccs[ci]:
            for w in succ.get(m, ()):
                cj = comp_of[w]
                if cj != ci:
                    level[cj] = max(level[cj], level[ci] + 1)
    result = []
    for ci, members in enumerate(sccs):
        members = sorted(members, key=pos.__getitem__)
        cyc = len(members) > 1 or any(m in set(succ.get(members[0], ())) for m in members[:1])
        result.append((level[ci], members, cyc))
    result.sort(key=lambda x: (x[0], pos[x[1][0]]))
    return result


def gauss_seidel_order(
    components: Sequence[N],
    edges: Iterable[tuple[N, N]],
    breaks_loop: Callable[[N, set[N]], bool],
) -> list[N]:
    """Order components for Gauss-Seidel stepping.

    ``edges`` are ``(source, receiver)`` pairs (receiver reads source's output).
    Kahn's algorithm: repeatedly take the first component (in the given order)
    none of whose sources is still unordered.  When every remaining component
    waits for another (a feedback cycle), take the first one for which
    ``breaks_loop(c, remaining)`` is true -- the master passes "all outputs of
    ``c`` read by remaining components are free of direct feedthrough", so the
    value it hands on after its step is final -- else the one with the fewest
    unordered sources.  Ties go to declaration order.
    """
    srcs: dict[N, set[N]] = {c: set() for c in components}
    for a, b in edges:
        if a != b:
            srcs[b].add(a)
    remaining = list(components)
    order: list[N] = []
    while remaining:
        rem = set(remaining)
        ready = [c for c in remaining if not (srcs[c] & rem)]
        if ready:
            pick = ready[0]
        else:
            cands = [c for c in remaining if breaks_loop(c, rem)]
            if cands:
                pick = cands[0]
            else:
                pick = min(remaining, key=lambda c: (len(srcs[c] & rem), remaining.index(c)))
        order.append(pick)
        remaining.remove(pick)
    return order
