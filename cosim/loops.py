"""Algebraic loops: cycles of direct feedthrough through the connections.

An output of an FMU depends directly on the inputs its model description lists in
``<ModelStructure><Outputs><Unknown dependencies="...">`` (no ``dependencies``
attribute: on every input; ``dependencies=""``: on none). With the connections
(output -> input) that gives a graph over the variables; every strongly connected
component of more than one variable is an algebraic loop: the values on it must
satisfy each other at the same instant, which a fixed-step master can only
approximate, by delaying one connection (``[experiment] loops = "delay"``) or by
iterating the step until the loop's values agree (``loops = "iterate"``).

``find_loops(fmus, connections)`` lists them (``Loop``); ``delayed(loop, order,
algorithm)`` names the connections of a loop that read a value of the previous
point under a stepping order.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["Loop", "delayed", "feedthrough", "find_loops"]


@dataclass(frozen=True)
class Loop:
    """One algebraic loop.

    Parameters
    ----------
    fmus : tuple of str
        Its FMU instances, in declaration order.
    variables : tuple of str
        Its variables ("fmu.var"), inputs and outputs, in declaration order.
    connections : tuple of cosim.scenario.Connection
        The connections between its variables, in scenario order.
    """

    fmus: tuple[str, ...]
    variables: tuple[str, ...]
    connections: tuple

    def describe(self) -> str:
        """One line: the FMUs and the connections of the loop.

        Returns
        -------
        str
            E.g. ``FMUs a, b: a.y -> b.u, b.y -> a.u``.
        """
        edges = ", ".join(f"{c.src.key} -> {c.dst.key}" for c in self.connections)
        return f"FMUs {', '.join(self.fmus)}: {edges}"


def feedthrough(cfg) -> dict[str, set[str]]:
    """Output name -> the names of the inputs it depends on directly, of one FMU.

    Parameters
    ----------
    cfg : cosim.scenario.FMUConfig
        The FMU instance.

    Returns
    -------
    dict of str to set of str
        Every output of the model description; one without declared dependencies
        depends on every input.
    """
    md = cfg.model_description
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    out = {v.name: set(inputs) for v in md.modelVariables if v.causality == "output"}
    for u in md.outputs or ():
        if u.dependencies is not None:
            out[u.variable.name] = {d.name for d in u.dependencies if d.causality == "input"}
    return out


def find_loops(fmus: dict, connections) -> list[Loop]:
    """Every algebraic loop of a scenario's FMUs and connections.

    Parameters
    ----------
    fmus : dict of str to cosim.scenario.FMUConfig
        The FMU instances (declaration order).
    connections : list of cosim.scenario.Connection
        The connections.

    Returns
    -------
    list of Loop
        In the order of their first FMU and variable.
    """
    keys: list[str] = []
    index: dict[str, int] = {}

    def node(key: str) -> int:
        if key not in index:
            index[key] = len(keys)
            keys.append(key)
        return index[key]

    rows, cols = [], []
    for c in connections:
        rows.append(node(c.src.key))
        cols.append(node(c.dst.key))
    connected_inputs = {c.dst.key for c in connections}
    for name, cfg in fmus.items():
        for out, ins in feedthrough(cfg).items():
            for i in ins:
                if f"{name}.{i}" in connected_inputs:
                    rows.append(node(f"{name}.{i}"))
                    cols.append(node(f"{name}.{out}"))
    if not keys:
        return []
    label = _components(len(keys), tuple(rows), tuple(cols))
    rank = {f"{n}.{v}": (i, j) for i, (n, cfg) in enumerate(fmus.items()) for j, v in enumerate(cfg.variables)}
    loops = []
    for comp in sorted(set(label), key=lambda c: min(rank[k] for k, lab in zip(keys, label) if lab == c)):
        members = sorted((k for k, lab in zip(keys, label) if lab == comp), key=rank.get)
        if len(members) < 2:
            continue
        inside = set(members)
        names = tuple(n for n in fmus if any(k.partition(".")[0] == n for k in inside))
        conns = tuple(c for c in connections if c.src.key in inside and c.dst.key in inside)
        loops.append(Loop(names, tuple(members), conns))
    return loops


@functools.lru_cache(maxsize=64)
def _components(n: int, rows: tuple, cols: tuple) -> tuple:
    """The strongly connected component of each of ``n`` nodes of the graph with edges
    ``rows[i] -> cols[i]`` (``scipy.sparse.csgraph.connected_components``). Cached: the
    runs of a sweep load the same graph, some 0.3 ms of each run's loading."""
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return tuple(connected_components(graph, directed=True, connection="strong")[1].tolist())


def delayed(loop: Loop, order: list[str], algorithm: str) -> list[str]:
    """The connections of a loop that read the value of the previous point.

    Parameters
    ----------
    loop : Loop
        The loop.
    order : list of str
        The stepping order of the FMU instances.
    algorithm : str
        "gauss-seidel" or "jacobi" (every connection reads the previous point).

    Returns
    -------
    list of str
        "src -> dst" of each such connection: in Gauss-Seidel order those into an
        FMU stepped before (or as) the FMU they come from.
    """
    pos = {n: i for i, n in enumerate(order)}
    return [f"{c.src.key} -> {c.dst.key}" for c in loop.connections
            if algorithm == "jacobi" or pos[c.dst.fmu] <= pos[c.src.fmu]]
