"""Transfer functions in files, in one of three explicit forms.

A transfer-function table states its form, so that a table copied from one file into
another keeps its meaning::

    { num = [1.0, 2.0], den = [1.0, 3.0, 2.0] }            # form = "tf" (the default
                                                           # when num/den are given):
                                                           # polynomials in s (or z),
                                                           # highest power first
    { form = "zpk", gain = 5.0, zeros = [-2.0], poles = [-1.0, "-3+4j", "-3-4j"] }
                                                           # K prod(s - z) / prod(s - p):
                                                           # roots [rad/s], complex as
                                                           # strings in conjugate pairs
    { form = "corner", gain = 1.0, zeros = [0.55], poles = [0.9, 1.0, 1.0], n_int = 0 }
                                                           # K prod(s/z + 1) /
                                                           # (s^n_int prod(s/p + 1)):
                                                           # corner frequencies > 0 [rad/s]

Each must be proper. ``gain``/``zeros``/``poles`` without ``form`` are refused with a
message naming both forms (roots and corners used to share those keys). Design files
(``fmu_build.design_file``) and envelope bounds (``cosim.scenario``) both parse with
``TF``; it lives in ``model`` for the layering reason given in ``model.validation``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, PlainValidator, model_validator
from pydantic_core import PydanticCustomError

from .validation import Finite, Positive, Table, fail, tagged, type_name

__all__ = ["NumDen", "Zpk", "Corner", "CornerTF", "TF", "LEGACY_HINT", "poly_mul"]


def _root(v: Any) -> complex:
    if isinstance(v, str):
        try:
            c = complex(v.replace(" ", ""))
        except ValueError:
            c = None
    elif isinstance(v, (int, float)) and not isinstance(v, bool):
        c = complex(float(v))
    else:
        c = None
    if c is None or not (np.isfinite(c.real) and np.isfinite(c.imag)):
        raise PydanticCustomError("invalid", "{msg}", {"msg": f"cannot read root {v!r} ({type_name(v)}); "
                                                              "give a number or a string like \"-1+2j\""})
    return c


Root = Annotated[complex, PlainValidator(_root)]
Poly = Annotated[list[Finite], Field(min_length=1)]


def _trim(p: list[float]) -> list[float]:
    p = [float(x) for x in p]
    while len(p) > 1 and p[0] == 0.0:
        p = p[1:]
    return p


def _poly(key: str, roots) -> list[float]:
    if not roots:
        return [1.0]
    c = np.poly(np.array(roots, dtype=complex))
    if np.max(np.abs(c.imag)) > 1e-9 * np.max(np.abs(c.real)):
        fail("complex roots must come in conjugate pairs", key)
    return [float(x) for x in c.real]


@dataclass(frozen=True)
class CornerTF:
    """K prod(s/z+1) / (s^n_int prod(s/p+1)), the article's corner-frequency form.

    Parameters
    ----------
    gain : float
        K (V/m for a controller, 1 for a prefilter; times s^n_int).
    zeros : tuple of float
        Corner frequencies of the zeros [rad/s].
    poles : tuple of float
        Corner frequencies of the poles [rad/s].
    n_int : int
        Number of integrators.
    """

    gain: float
    zeros: tuple[float, ...] = ()
    poles: tuple[float, ...] = ()
    n_int: int = 0

    def num(self) -> list[float]:
        """Numerator coefficients, highest power of s first.

        Returns
        -------
        list of float
            Coefficients in the units of the gain (V/m for a controller, 1 for a
            prefilter) times s^k [s^k].
        """
        return [self.gain * c for c in _corner_poly(self.zeros)]

    def den(self) -> list[float]:
        """Denominator coefficients, highest power of s first.

        Returns
        -------
        list of float
            Coefficients [s^k], constant term 0 for each integrator.
        """
        return _corner_poly(self.poles) + [0.0] * self.n_int

    def __call__(self, s: complex) -> complex:
        """Value at a complex frequency.

        Parameters
        ----------
        s : complex or ndarray of complex
            Laplace variable [rad/s].

        Returns
        -------
        complex or ndarray of complex
            The transfer function's value there.
        """
        out = complex(self.gain)
        for z in self.zeros:
            out *= s / z + 1.0
        for p in self.poles:
            out /= s / p + 1.0
        return out / s**self.n_int if self.n_int else out


    def zpk(self) -> tuple[tuple, tuple, float]:
        """Zeros, poles [rad/s] and the zpk gain K prod(p) / prod(z).

        Returns
        -------
        tuple
            (zeros, poles, k): the roots -z and -p, and n_int poles at 0.
        """
        z = tuple(-float(c) for c in self.zeros)
        p = tuple(-float(c) for c in self.poles) + (0.0,) * self.n_int
        k = float(self.gain) * math.prod(float(c) for c in self.poles) / math.prod(float(c) for c in self.zeros)
        return z, p, float(k)


def poly_mul(a: list[float], b: list[float]) -> list[float]:
    """Product of two polynomials.

    Parameters
    ----------
    a, b : list of float
        Coefficients, highest power first.

    Returns
    -------
    list of float
        Coefficients of a * b, highest power first.
    """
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


class NumDen(Table):
    """Polynomials in s (or z), highest power first.

    Parameters
    ----------
    form : str
        "tf" (the default when ``num``/``den`` are given).
    num, den : list of float
        Numerator and denominator coefficients, highest power first; proper, ``den`` not zero.
    """

    form: Literal["tf"] = "tf"
    num: Poly
    den: Poly

    @model_validator(mode="after")
    def _proper(self):
        if all(v == 0.0 for v in self.den):
            fail("must not be zero", "den")
        if len(_trim(self.num)) > len(_trim(self.den)):
            fail("must be proper (degree of num <= degree of den)", "num")
        return self

    def num_den(self) -> tuple[list[float], list[float]]:
        """Numerator and denominator, highest power first, leading zeros removed.

        Returns
        -------
        tuple of list of float
            (num, den).
        """
        return _trim(self.num), _trim(self.den)

    def zpk(self) -> tuple[tuple, tuple, float]:
        """Zeros, poles [rad/s] and gain of num/den.

        Returns
        -------
        tuple
            (zeros, poles, k) with k the ratio of the leading coefficients.
        """
        from scipy import signal

        z, p, k = signal.tf2zpk(np.asarray(self.num, float), np.asarray(self.den, float))
        return tuple(z), tuple(p), float(k)


class Zpk(Table):
    """K prod(s - z) / prod(s - p), roots in rad/s (z-plane roots in discrete designs).

    Parameters
    ----------
    form : str
        "zpk".
    gain : float
        K.
    zeros, poles : list of complex
        Roots [rad/s]; complex ones as strings like "-3+4j", in conjugate pairs; no more
        zeros than poles.
    """

    form: Literal["zpk"]
    gain: Finite
    zeros: list[Root] = []
    poles: list[Root] = []

    @model_validator(mode="after")
    def _proper(self):
        _poly("zeros", self.zeros)
        _poly("poles", self.poles)
        if len(self.zeros) > len(self.poles):
            fail("must be proper (no more zeros than poles)", "zeros")
        return self

    def num_den(self) -> tuple[list[float], list[float]]:
        """Numerator and denominator polynomials (highest power first).

        Returns
        -------
        tuple of list of float
            (gain * prod(s - z), prod(s - p)).
        """
        return [self.gain * c for c in _poly("zeros", self.zeros)], _poly("poles", self.poles)

    def zpk(self) -> tuple[tuple, tuple, float]:
        """Zeros, poles [rad/s] and gain.

        Returns
        -------
        tuple
            (zeros, poles, gain).
        """
        return tuple(self.zeros), tuple(self.poles), float(self.gain)


class Corner(Table):
    """K prod(s/z + 1) / (s^n_int prod(s/p + 1)), corner frequencies z, p > 0 [rad/s].

    Parameters
    ----------
    form : str
        "corner".
    gain : float
        K, the low-frequency gain: the limit of s^n_int G(s) as s -> 0.
    zeros, poles : list of float
        Corner frequencies [rad/s], > 0.
    n_int : int
        Number of integrators (poles at s = 0), >= 0.
    """

    form: Literal["corner"]
    gain: Finite = 1.0
    zeros: list[Positive] = []
    poles: list[Positive] = []
    n_int: Annotated[int, Field(ge=0)] = 0

    @model_validator(mode="after")
    def _proper(self):
        if len(self.zeros) > len(self.poles) + self.n_int:
            fail("must be proper (no more zeros than poles and integrators)", "zeros")
        return self

    def tf(self) -> CornerTF:
        """The transfer function this table gives.

        Returns
        -------
        CornerTF
            The corner-form transfer function (gain, zeros, poles, n_int).
        """
        return CornerTF(float(self.gain), tuple(float(z) for z in self.zeros),
                        tuple(float(p) for p in self.poles), int(self.n_int))

    def num_den(self) -> tuple[list[float], list[float]]:
        """Numerator and denominator polynomials in s (highest power first).

        Returns
        -------
        tuple of list of float
            (gain * prod(s/z + 1), s^n_int prod(s/p + 1)), ``CornerTF.num`` and ``den``.
        """
        tf = self.tf()
        return tf.num(), tf.den()

    def zpk(self) -> tuple[tuple, tuple, float]:
        """Zeros, poles [rad/s] and the zpk gain K prod(p) / prod(z) (``CornerTF.zpk``).

        Returns
        -------
        tuple
            (zeros, poles, k).
        """
        return self.tf().zpk()


#: The message for gain/zeros/poles without a form.
LEGACY_HINT = ('form: missing; gain/zeros/poles need form = "zpk" (roots: K prod(s - z) / prod(s - p)) '
               'or form = "corner" (corner frequencies: K prod(s/z + 1) / prod(s/p + 1))')


def _default_form(table: dict):
    return "tf" if ("num" in table or "den" in table) else None


#: A transfer-function table in any of the three forms.
TF = tagged(NumDen, Zpk, Corner, noun="transfer-function form", key="form", default=_default_form,
            hint=LEGACY_HINT.removeprefix("form: "))
