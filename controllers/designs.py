"""The article's QFT designs and specifications (MODEL.md section 5, Eqs 25-32).

Standard library only at import: the controller FMUs take their coefficients from
here. ``tf(name)`` gives a python-control ``TransferFunction`` for analysis.

A design is held in the article's corner-frequency form

    K * prod(s/z_i + 1) / (s**n_int * prod(s/p_j + 1))

with corner frequencies in rad/s. Polynomials are coefficient lists, highest power
first (numpy / python-control convention).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CornerTF:
    """K prod(s/z+1) / (s^n_int prod(s/p+1)); corners in rad/s."""

    gain: float
    zeros: tuple[float, ...] = ()
    poles: tuple[float, ...] = ()
    n_int: int = 0

    def num(self) -> list[float]:
        return [self.gain * c for c in _corner_poly(self.zeros)]

    def den(self) -> list[float]:
        return _corner_poly(self.poles) + [0.0] * self.n_int

    def __call__(self, s: complex) -> complex:
        """Value at the complex frequency s [rad/s]."""
        out = complex(self.gain)
        for z in self.zeros:
            out *= s / z + 1.0
        for p in self.poles:
            out /= s / p + 1.0
        return out / s**self.n_int if self.n_int else out


def poly_mul(a: list[float], b: list[float]) -> list[float]:
    """Product of two polynomials, highest power first."""
    out = [0.0] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] += ai * bj
    return out


def _corner_poly(corners) -> list[float]:
    p = [1.0]
    for c in corners:
        p = poly_mul(p, [1.0 / c, 1.0])
    return p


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

#: The two published designs: (G, F).
DESIGNS: dict[str, tuple[CornerTF, CornerTF]] = {
    "N": (G_N, F_N),
    "FTC": (G_FTC, F_FTC),
}

_ALL = {"G_N": G_N, "F_N": F_N, "G_FTC": G_FTC, "F_FTC": F_FTC, "T_U": T_U, "T_L": T_L}


def tf(name_or_corner):
    """python-control TransferFunction of a design by name ('G_N', 'T_U', ...) or CornerTF."""
    import control

    c = _ALL[name_or_corner] if isinstance(name_or_corner, str) else name_or_corner
    return control.tf(c.num(), c.den())
