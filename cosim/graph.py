"""Stepping order of the FMU instances from the connection graph.

Gauss-Seidel steps the FMUs one after the other, each taking its inputs from the
outputs already computed in this communication step. The order is a topological
order of the graph "A feeds B"; a cycle (a feedback loop) is broken at the FMU
whose outputs into the cycle are all discrete-variability (a sampled controller
holds them over the step, so stepping it first gives the zero-delay sampled loop),
then at an FMU fed from outside the cycle, then at the FMU declared first.
Independent FMUs keep their declaration order.
Jacobi needs no order (every FMU sees the values of the previous communication
point); the declaration order is used for the calls.
"""
from __future__ import annotations

__all__ = ["gauss_seidel_order"]


def gauss_seidel_order(names, edges, discrete_out=frozenset()) -> list[str]:
    """Order ``names`` (declaration order) given ``edges`` {(src, dst)}.

    Parameters
    ----------
    names : iterable of str
        The FMU instances in declaration order.
    edges : iterable of (str, str)
        (src, dst): an output of src feeds an input of dst; self-loops are ignored.
    discrete_out : set of (str, str)
        The edges whose connected variables all have discrete variability (used to
        break cycles).

    Returns
    -------
    list of str
        ``names`` in Gauss-Seidel stepping order.
    """
    names = list(names)
    rank = {n: i for i, n in enumerate(names)}
    succ = {n: set() for n in names}
    for a, b in edges:
        if a != b:
            succ[a].add(b)
    return _order(names, succ, rank, set(discrete_out))


def _order(nodes, succ, rank, discrete_edges):
    nodes_set = set(nodes)
    sccs = _tarjan(nodes, {n: succ[n] & nodes_set for n in nodes})
    comp_of = {n: i for i, comp in enumerate(sccs) for n in comp}
    # Kahn on the condensation, ties by the smallest declaration rank
    indeg = [0] * len(sccs)
    csucc = [set() for _ in sccs]
    for a in nodes:
        for b in succ[a] & nodes_set:
            ca, cb = comp_of[a], comp_of[b]
            if ca != cb and cb not in csucc[ca]:
                csucc[ca].add(cb)
                indeg[cb] += 1
    key = [min(rank[n] for n in comp) for comp in sccs]
    ready = sorted((i for i in range(len(sccs)) if indeg[i] == 0), key=key.__getitem__)
    out = []
    while ready:
        c = ready.pop(0)
        comp = sccs[c]
        if len(comp) == 1:
            out.extend(comp)
        else:
            out.extend(_break_cycle(comp, succ, rank, discrete_edges))
        for d in csucc[c]:
            indeg[d] -= 1
            if indeg[d] == 0:
                ready.append(d)
        ready.sort(key=key.__getitem__)
    return out


def _break_cycle(comp, succ, rank, discrete_edges):
    comp_set = set(comp)

    fed = {m for a in succ if a not in comp_set for m in succ[a] if m in comp_set}

    def priority(n):
        outs = [(n, m) for m in succ[n] if m in comp_set]
        all_discrete = bool(outs) and all(e in discrete_edges for e in outs)
        # discrete outputs first, then an FMU fed from outside the cycle, then declaration
        return (0 if all_discrete else 1, 0 if n in fed else 1, rank[n])

    first = min(comp, key=priority)
    rest = [n for n in sorted(comp, key=rank.__getitem__) if n != first]
    return [first] + _order(rest, succ, rank, discrete_edges)


def _tarjan(nodes, succ):
    """Strongly connected components (iterative Tarjan), each in declaration order."""
    index, low, on, stack, comps = {}, {}, set(), [], []
    counter = [0]
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(sorted(succ[root], key=nodes.index)))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(succ[w], key=nodes.index))))
                    advanced = True
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                comps.append(sorted(comp, key=nodes.index))
    return comps
