"""Seeded designs on the unit cube: the one sampler of the QFT uncertainty sets
(``controllers.uncertainty.random``) and the robustness sweeps (``cosim.sweep.spec``).

Two methods, ``METHODS``: "lhs" (scipy.stats.qmc's Latin hypercube) and "random"
(independent uniform draws of numpy's Generator). One seed convention: an integer seed
becomes ``numpy.random.default_rng(seed)``, and that Generator drives both methods, so
the same method, size and seed give the same points wherever they are drawn.
"""
from __future__ import annotations

import numpy as np

__all__ = ["METHODS", "RENAMED", "check_method", "unit_design"]

#: The sampling methods.
METHODS = ("lhs", "random")

#: Earlier names of the methods; a one-line error points from each to its name in ``METHODS``.
RENAMED = {"uniform": "random"}


def check_method(method: str, where: str = "method") -> str:
    """``method`` if it is one of ``METHODS``, else a one-line ValueError naming it.

    Parameters
    ----------
    method : str
        The method name.
    where : str
        What to call the setting in the message.

    Returns
    -------
    str
        ``method``.
    """
    if method in METHODS:
        return method
    hint = f" (it is called {RENAMED[method]!r} now)" if method in RENAMED else ""
    raise ValueError(f"{where} = {method!r}: expected one of {', '.join(map(repr, METHODS))}{hint}")


def unit_design(method: str, n: int, d: int, rng: np.random.Generator | int | None) -> np.ndarray:
    """``n`` points in the unit cube of dimension ``d``.

    Parameters
    ----------
    method : str
        One of ``METHODS``.
    n, d : int
        Number of points and dimensions.
    rng : numpy.random.Generator or int or None
        The Generator to draw from (its state advances), or a seed for
        ``numpy.random.default_rng``.

    Returns
    -------
    numpy.ndarray
        Shape (n, d), values in [0, 1).
    """
    check_method(method)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    if method == "random":
        return rng.random((n, d))
    from scipy.stats import qmc

    try:  # scipy >= 1.15 spells the seed `rng`
        engine = qmc.LatinHypercube(d, rng=rng)
    except TypeError:  # pragma: no cover - older scipy
        engine = qmc.LatinHypercube(d, seed=rng)
    return engine.random(n)
