"""The QFT designs (the article's and the loop-shaped one) and the specs' values
(docs/model.md, the QFT designs; article Eqs 25-32).

The controller FMUs take their coefficients from here. The corner form is
``model.tf_forms.CornerTF``, the one type of it (design files read into it too).
``REGISTRY`` holds every design by name (``design(name)`` looks one up,
case-insensitive); ``tf(name)`` gives a python-control ``TransferFunction`` for analysis.
The specs themselves (what is bounded, how) are ``controllers.specs``.

A design is held in the article's corner-frequency form

    K * prod(s/z_i + 1) / (s**n_int * prod(s/p_j + 1))

with corner frequencies in rad/s. Polynomials are coefficient lists, highest power
first (numpy / python-control convention).
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass

from model.tf_forms import CornerTF, poly_mul

__all__ = [
    "DESIGNS", "F_FTC", "F_LS", "F_N", "G_FTC", "G_LS", "G_N", "REGISTRY", "SENSITIVITY_SPEC",
    "STABILITY_SPEC", "T_L", "T_U", "CornerTF", "Design", "design", "poly_mul", "tf",
]


#: Eq 28, controller for normal operation.
G_N = CornerTF(50.0, (), (6.0, 6.0))
#: Eq 31, prefilter for G_N.
F_N = CornerTF(1.0, (2.0, 4.0, 150.0), (0.5, 30.0, 500.0))
#: Eq 29, fault-tolerant controller (integrating).
G_FTC = CornerTF(80.0, (1.0, 2.0), (10.0, 20.0), n_int=1)
#: Eq 32, prefilter for G_FTC.
F_FTC = CornerTF(1.0, (5.0, 5.0, 180.0), (0.5, 1.5, 15.0))
#: Eq 25, upper and lower tracking bounds.
T_U = CornerTF(1.0, (0.55,), (0.9, 1.0, 1.0))
T_L = CornerTF(1.0, (), (0.5, 1.0, 5.0, 30.0, 200.0, 200.0))

#: Eq 26: max |GP/(1+GP)| over all w.
STABILITY_SPEC = 1.6
#: Eq 27: max |1/(1+GP)| over all w.
SENSITIVITY_SPEC = 1.8

#: Loop-shaped fault-tolerant pair (``python -m controllers.loopshape``, corners rounded
#: to 4 digits; the tests re-verify it over the leaky set).
G_LS = CornerTF(37.13, (0.6294, 1.391), (4.03, 4.03), n_int=1)
F_LS = CornerTF(1.0, (2.463, 2.464, 162.4), (0.4003, 2.72, 27.43))


@dataclass(frozen=True)
class Design:
    """A two-degree-of-freedom design u = G (F r - y) and how it is verified.

    Parameters
    ----------
    name : str
        Registry key ("N", "FTC", "LS").
    G : CornerTF
        Controller [V/m].
    F : CornerTF
        Prefilter.
    description : str
        One line for reports and FMU descriptions.
    sets : tuple of (str, str)
        (uncertainty set name of ``controllers.uncertainty.design_set``, label) pairs
        the verification runs over.
    compare_to : str, optional
        Design whose G the reports compare against (abs(G/G_other)).
    """

    name: str
    G: CornerTF
    F: CornerTF
    description: str
    sets: tuple[tuple[str, str], ...]
    compare_to: str | None = None


#: Every design by name, in report order.
REGISTRY: dict[str, Design] = {d.name: d for d in (
    Design("N", G_N, F_N, "normal-operation design G_N, F_N (Eqs 28, 31)",
           (("N", "G_N, K_i = 0"), ("N_leak", "G_N with leakage"))),
    Design("FTC", G_FTC, F_FTC, "fault-tolerant integrating design G_FTC, F_FTC (Eqs 29, 32)",
           (("FTC", "G_FTC, K_i 0..2.4e-11"),), compare_to="N"),
    Design("LS", G_LS, F_LS, "loop-shaped fault-tolerant design G_LS, F_LS "
           "(controllers.loopshape)", (("FTC", "loop-shaped G, K_i 0..2.4e-11"),),
           compare_to="FTC"),
)}

#: (G, F) of every design by name (a view of ``REGISTRY``).
DESIGNS: dict[str, tuple[CornerTF, CornerTF]] = {k: (d.G, d.F) for k, d in REGISTRY.items()}


def design(name: str) -> Design:
    """The design called ``name``, case-insensitive.

    Parameters
    ----------
    name : str
        Design name ("N", "ftc", "LS", ...).

    Returns
    -------
    Design
        The registry entry. An unknown name raises ValueError with the valid names and
        a case-insensitive "did you mean".
    """
    by_lower = {k.lower(): d for k, d in REGISTRY.items()}
    key = str(name).lower()
    if key in by_lower:
        return by_lower[key]
    close = difflib.get_close_matches(key, list(by_lower), n=1, cutoff=0.5)
    hint = f"; did you mean {by_lower[close[0]].name!r}?" if close else ""
    raise ValueError(f"unknown design {name!r}: valid designs are {', '.join(REGISTRY)}{hint}")


_ALL = {"G_N": G_N, "F_N": F_N, "G_FTC": G_FTC, "F_FTC": F_FTC, "G_LS": G_LS, "F_LS": F_LS,
        "T_U": T_U, "T_L": T_L}


def tf(name_or_corner):
    """python-control TransferFunction of a design's G or F, or of a tracking model.

    Parameters
    ----------
    name_or_corner : str or CornerTF
        "G_N", "F_N", "G_FTC", "F_FTC", "G_LS", "F_LS", "T_U", "T_L" or a CornerTF.

    Returns
    -------
    control.TransferFunction
        The transfer function (units of the gain).
    """
    import control

    c = _ALL[name_or_corner] if isinstance(name_or_corner, str) else name_or_corner
    return control.tf(c.num(), c.den())
