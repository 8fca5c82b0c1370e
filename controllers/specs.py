"""The QFT specifications as data: one registry that bounds, verification, loop shaping,
plots and reports loop over.

A :class:`Spec` names a closed-loop function of the loop L = G P, the plant P, the
controller G and the prefilter F (all complex frequency responses at the same
points), its limit and how its QFT bound on the nominal loop L0 is computed:

- ``kind = "peak"``: abs(response) <= ``limit`` at every frequency for every member
  (Eqs 26, 27). Bound ``"quadratic"``: the response is a Moebius function
  (n0 + n1 L)/(1 + L) of the member's loop, given as ``mobius = (n0, n1)``, so each
  template point forbids one closed interval of abs(L0), solved exactly; bound
  ``"scan"``: any response, abs(L0) scanned on a magnitude grid over the template
  (slower, for responses that involve P or G on their own, e.g. control effort).
- ``kind = "spread"``: max over members of dB abs(response) minus the minimum at most
  dB abs(upper/lower) (Eq 30); bound ``"spread"`` (a magnitude scan over the
  template's hull).
- ``kind = "envelope"``: lower <= abs(response) <= upper (Eq 25) for every member; a
  property of F as much as of G, so no loop bound (``bound = None``); verified and
  reported.

``SPECS`` holds the article's four. Adding a spec is one entry here; code that takes
``specs=`` accepts any tuple of them.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from . import designs
from .designs import CornerTF

__all__ = ["BOUND_METHODS", "KINDS", "SPECS", "Spec", "allowed_spread_db", "by_kind", "get",
           "loop_bound_specs"]

KINDS = ("peak", "spread", "envelope")
BOUND_METHODS = {"peak": ("quadratic", "scan"), "spread": ("spread",), "envelope": (None,)}


def _complementary(L, P, G, F):
    return L / (1 + L)


def _sensitivity(L, P, G, F):
    return 1 / (1 + L)


def _tracking(L, P, G, F):
    return F * L / (1 + L)


@dataclass(frozen=True)
class Spec:
    """One QFT specification (see the module docstring).

    Parameters
    ----------
    name : str
        Registry key, also the key of its bound in ``controllers.bounds.Bounds.pieces``.
    label : str
        What is bounded, for reports ("max abs T").
    equation : str
        Where it is printed ("Eq 26").
    kind : str
        "peak", "spread" or "envelope".
    response : callable
        ``response(L, P, G, F)`` of complex arrays (broadcastable) -> complex array:
        the closed-loop function. F may be None where no prefilter is involved
        (peak and spread specs must not use it).
    limit : float, optional
        Peak specs: the bound on abs(response) [ratio].
    bound : str or None
        How the QFT bound is computed: "quadratic" or "scan" (peak), "spread", None.
    mobius : tuple of two complex, optional
        (n0, n1) with response = (n0 + n1 L)/(1 + L); needed by "quadratic".
    upper, lower : CornerTF, optional
        Spread and envelope specs: the tracking models T_U and T_L.
    w_max : float
        Bounds are computed only at design frequencies <= w_max [rad/s] (above, the
        spec is trivially met or irrelevant).
    symbol : str
        Short name of the response for tables and figure legends ("T").
    models : tuple of two str
        Names of ``lower`` and ``upper`` in reports ("T_L", "T_U").
    """

    name: str
    label: str
    equation: str
    kind: str
    response: Callable
    limit: float | None = None
    bound: str | None = None
    mobius: tuple[complex, complex] | None = None
    upper: CornerTF | None = None
    lower: CornerTF | None = None
    w_max: float = float("inf")
    symbol: str = ""
    models: tuple[str, str] = ("lower", "upper")

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"spec {self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.bound not in BOUND_METHODS[self.kind]:
            raise ValueError(f"spec {self.name}: bound of a {self.kind} spec must be one of "
                             f"{BOUND_METHODS[self.kind]}, got {self.bound!r}")
        if self.kind == "peak" and not (self.limit is not None and self.limit > 0):
            raise ValueError(f"spec {self.name}: a peak spec needs a limit > 0, got {self.limit!r}")
        if self.kind in ("spread", "envelope") and (self.upper is None or self.lower is None):
            raise ValueError(f"spec {self.name}: a {self.kind} spec needs upper and lower")
        if self.bound == "quadratic":
            if self.mobius is None:
                raise ValueError(f"spec {self.name}: bound 'quadratic' needs mobius = (n0, n1) "
                                 "with response (n0 + n1 L)/(1 + L); use bound 'scan' otherwise")
            n0, n1 = self.mobius
            if not (abs(n0) < self.limit and abs(n1) < self.limit):
                raise ValueError(f"spec {self.name}: bound 'quadratic' needs abs(n0) and abs(n1) "
                                 f"below the limit {self.limit} (a closed bound); use 'scan'")

    def magnitude(self, L, P=None, G=None, F=None) -> np.ndarray:
        """abs(response) at the given responses.

        Parameters
        ----------
        L, P, G, F : array_like of complex
            Loop, plant, controller and prefilter responses (broadcastable).

        Returns
        -------
        ndarray
            Magnitude [ratio].
        """
        return np.abs(self.response(L, P, G, F))


def allowed_spread_db(spec: Spec, w) -> np.ndarray:
    """The allowed spread dB abs(upper/lower) of a spread or envelope spec.

    Parameters
    ----------
    spec : Spec
        A spec with ``upper`` and ``lower``.
    w : array_like
        Frequencies [rad/s].

    Returns
    -------
    ndarray
        Allowed spread [dB] at w.
    """
    w = np.asarray(w, dtype=float)
    return 20 * np.log10(np.abs(spec.upper(1j * w) / spec.lower(1j * w)))


SPECS: tuple[Spec, ...] = (
    Spec("stability", "max abs T", "Eq 26", "peak", _complementary, limit=designs.STABILITY_SPEC,
         bound="quadratic", mobius=(0.0, 1.0), symbol="T"),
    Spec("sensitivity", "max abs S", "Eq 27", "peak", _sensitivity,
         limit=designs.SENSITIVITY_SPEC, bound="quadratic", mobius=(1.0, 0.0), symbol="S"),
    Spec("tracking", "spread of dB abs T", "Eq 30", "spread", _complementary, bound="spread",
         upper=designs.T_U, lower=designs.T_L, w_max=50.0, symbol="T", models=("T_L", "T_U")),
    Spec("envelope", "abs F T within abs T_L, abs T_U", "Eq 25", "envelope", _tracking,
         upper=designs.T_U, lower=designs.T_L, symbol="F T", models=("T_L", "T_U")),
)


def get(name: str, specs: Iterable[Spec] = SPECS) -> Spec:
    """The spec called ``name``.

    Parameters
    ----------
    name : str
        Spec name (case-insensitive).
    specs : iterable of Spec
        The registry to search.

    Returns
    -------
    Spec
        The spec; ValueError naming the valid names if there is none.
    """
    specs = tuple(specs)
    for s in specs:
        if s.name.lower() == name.lower():
            return s
    raise ValueError(f"unknown spec {name!r}; valid: {', '.join(s.name for s in specs)}")


def by_kind(kind: str, specs: Iterable[Spec] = SPECS) -> tuple[Spec, ...]:
    """The specs of one kind, in registry order.

    Parameters
    ----------
    kind : str
        "peak", "spread" or "envelope".
    specs : iterable of Spec
        The registry.

    Returns
    -------
    tuple of Spec
    """
    return tuple(s for s in specs if s.kind == kind)


def loop_bound_specs(specs: Iterable[Spec] = SPECS) -> tuple[Spec, ...]:
    """The specs that give a QFT bound on L0 (``bound`` not None).

    Parameters
    ----------
    specs : iterable of Spec
        The registry.

    Returns
    -------
    tuple of Spec
    """
    return tuple(s for s in specs if s.bound is not None)
