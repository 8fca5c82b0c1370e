"""Uncertainty sets of the EHA plant (article Table 1) and their vectorized responses.

A :class:`PlantSet` holds ``n`` members of the article's linear plants P1-P4
(Eqs 14-23, the ``ratio`` linearization in quadrants I-IV): one array of length
``n`` per uncertain parameter plus the quadrant of each member. Its polynomial
coefficients and frequency responses are evaluated for all members at once with
numpy, from the printed formulas (no python-control objects), so that ~100k plants
x 200 frequencies take about a second.

Which parameters a member depends on (this fixes the grid sizes):

- every quadrant: ``tau_m, K_m, C, m_rod, m_L, f, k`` and ``K_i``;
- quadrant III (P3) also ``K_a``, quadrant IV (P4) also ``K_b``; P1 and P2 depend on
  neither, so the grid does not repeat them there.

So an ``n``-level grid with ``n_leak`` leakage levels has
``n_leak * (2 n^7 + 2 n^8)`` members: with 3 levels, 2*2187 + 2*6561 = 17 496
plants for ``K_i = 0`` ("17.5k" in docs/model.md) and 87 480 with 5 leakage levels
("87.5k"). Vertices are the 2-level grid (768 plants per leakage level).

Polynomials are highest power first. Frequencies ``w`` are in rad/s, responses are
complex arrays of shape ``(n, len(w))`` (plant x frequency).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from model.linear import printed_coefficients
from model.params import NOMINAL, RANGES, EHAParams
from model.sampling import check_method, unit_design

from .batchlti import polyval_rows

__all__ = ["AUX_GAIN", "COMMON", "QUADRANTS", "ROMAN", "VARYING", "PlantSet", "design_set",
           "from_params", "grid", "leakage_levels", "nominal", "random", "vertices"]

#: Parameters every plant depends on (leakage K_i apart).
COMMON = ("tau_m", "K_m", "C", "m_rod", "m_L", "f", "k")
#: Auxiliary-circuit gain each quadrant depends on (None: P1, P2 depend on none).
AUX_GAIN = {1: None, 2: None, 3: "K_a", 4: "K_b"}
QUADRANTS = (1, 2, 3, 4)
#: Fields of a PlantSet that vary member by member.
VARYING = COMMON + ("K_a", "K_b", "K_i")
#: Quadrant number -> Roman numeral, for reports.
ROMAN = {1: "I", 2: "II", 3: "III", 4: "IV"}


@dataclass
class PlantSet:
    """``n`` members of P1-P4: per-member parameter arrays and quadrant numbers.

    Parameters
    ----------
    values : dict of str to ndarray
        A float array of shape (n,) (or a scalar, broadcast) for every name in
        ``VARYING``, SI units (``model.params.UNITS``).
    quadrant : array_like of int, shape (n,)
        Article quadrant 1-4 of each member (docs/model.md, quadrants).
    base : EHAParams
        Supplies the fixed parameters (V_d [m3/rad], A_a [m2], alpha [1]).
    """

    values: dict[str, np.ndarray]
    quadrant: np.ndarray
    base: EHAParams = field(default=NOMINAL)

    def __post_init__(self) -> None:
        self.quadrant = np.asarray(self.quadrant, dtype=np.int64).reshape(-1)
        n = self.quadrant.size
        for name in VARYING:
            if name not in self.values:
                raise ValueError(f"PlantSet: missing parameter {name!r}")
            arr = np.broadcast_to(np.asarray(self.values[name], dtype=float), (n,))
            self.values[name] = np.ascontiguousarray(arr)
        bad = ~np.isin(self.quadrant, QUADRANTS)
        if bad.any():
            raise ValueError(f"PlantSet: quadrant must be 1-4, got {self.quadrant[bad][0]}")

    def __len__(self) -> int:
        return self.quadrant.size

    def __getitem__(self, idx) -> PlantSet:
        """Sub-set by index array, slice or boolean mask."""
        return PlantSet({k: v[idx] for k, v in self.values.items()},
                        np.atleast_1d(self.quadrant[idx]), self.base)

    def member(self, i: int) -> tuple[EHAParams, int]:
        """Member ``i`` as a parameter set and quadrant.

        Parameters
        ----------
        i : int
            Member index.

        Returns
        -------
        params : EHAParams
            Its parameters (SI).
        quadrant : int
            Its quadrant 1-4.
        """
        changes = {k: float(v[i]) for k, v in self.values.items()}
        return self.base.replace(**changes), int(self.quadrant[i])

    def describe(self, i: int) -> str:
        """One line naming member ``i``'s quadrant and parameters.

        Parameters
        ----------
        i : int
            Member index.

        Returns
        -------
        str
            E.g. "P3 (quadrant III): tau_m=2.3, ..." (SI values).
        """
        q = int(self.quadrant[i])
        names = list(COMMON) + ([AUX_GAIN[q]] if AUX_GAIN[q] else []) + ["K_i"]
        vals = ", ".join(f"{k}={self.values[k][i]:.4g}" for k in names)
        return f"P{q} (quadrant {ROMAN[q]}): {vals}"

    # -- polynomials ------------------------------------------------------------
    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Polynomials of every member, from ``model.linear.printed_coefficients``.

        Returns
        -------
        num : ndarray, shape (n, 2)
            Numerators [m/V], highest power of s first.
        den : ndarray, shape (n, 6)
            Denominators, (s + tau_m) * inner(s) with the printed inner polynomial
            of degree 3 (P1, P2; leading coefficient 0) or 4 (P3, P4).
        """
        return printed_coefficients(self.values, self.quadrant, self.base)

    # -- frequency response -----------------------------------------------------
    def freqresp(self, w, chunk: int = 16384) -> np.ndarray:
        """Frequency responses of every member.

        Parameters
        ----------
        w : array_like
            Frequencies [rad/s].
        chunk : int
            Members per batch.

        Returns
        -------
        ndarray of complex, shape (n, len(w))
            P(jw) [m/V].
        """
        w = np.asarray(w, dtype=float).reshape(-1)
        out = np.empty((len(self), w.size), dtype=complex)
        for sl, P in self.iter_freqresp(w, chunk):
            out[sl] = P
        return out

    def iter_freqresp(self, w, chunk: int = 16384):
        """Frequency responses, ``chunk`` members at a time.

        Parameters
        ----------
        w : array_like
            Frequencies [rad/s].
        chunk : int
            Members per batch.

        Yields
        ------
        rows : slice
            The members of the batch.
        P : ndarray of complex, shape (len(rows), len(w))
            Their P(jw) [m/V].
        """
        w = np.asarray(w, dtype=float).reshape(-1)
        num, den = self.coefficients()
        s = 1j * w[None, :]
        for start in range(0, len(self), chunk):
            sl = slice(start, min(start + chunk, len(self)))
            yield sl, polyval_rows(num[sl], s) / polyval_rows(den[sl], s)

    def concat(self, other: PlantSet) -> PlantSet:
        """This set followed by another.

        Parameters
        ----------
        other : PlantSet
            Set with the same ``base``.

        Returns
        -------
        PlantSet
        """
        vals = {k: np.concatenate([self.values[k], other.values[k]]) for k in VARYING}
        return PlantSet(vals, np.concatenate([self.quadrant, other.quadrant]), self.base)


# -- constructors -------------------------------------------------------------
def leakage_levels(n: int) -> np.ndarray:
    """Equally spaced leakage levels over Table 1's range.

    Parameters
    ----------
    n : int
        Number of levels (1: K_i = 0 only).

    Returns
    -------
    ndarray
        K_i levels [m3/(s Pa)] from 0 to 2.4e-11.
    """
    if n < 1:
        raise ValueError(f"leakage levels must be >= 1, got {n}")
    lo, hi = RANGES["K_i"]
    return np.array([lo]) if n == 1 else np.linspace(lo, hi, n)


def _levels(name: str, n: int) -> np.ndarray:
    lo, hi = RANGES[name]
    return np.array([0.5 * (lo + hi)]) if n == 1 else np.linspace(lo, hi, n)


def grid(levels: int = 3, K_i=(0.0,), quadrants=QUADRANTS,
         base: EHAParams = NOMINAL) -> PlantSet:
    """Full factorial grid of Table 1: ``levels`` equally spaced values per parameter.

    Quadrants I, II vary the 7 ``COMMON`` parameters, III and IV also K_a resp. K_b;
    the other auxiliary gain stays at ``base``.

    Parameters
    ----------
    levels : int
        Values per parameter (1: the midpoints).
    K_i : sequence of float
        Leakage levels [m3/(s Pa)] (``leakage_levels(5)`` for the fault-tolerant set).
    quadrants : sequence of int
        Quadrants 1-4 included.
    base : EHAParams
        Fixed parameters.

    Returns
    -------
    PlantSet
    """
    if levels < 1:
        raise ValueError(f"grid levels must be >= 1, got {levels}")
    K_i = np.atleast_1d(np.asarray(K_i, dtype=float))
    parts = []
    for q in quadrants:
        names = list(COMMON) + ([AUX_GAIN[q]] if AUX_GAIN[q] else [])
        axes = [_levels(nm, levels) for nm in names] + [K_i]
        mesh = np.array(list(itertools.product(*axes))).T
        vals = {nm: np.full(mesh.shape[1], getattr(base, nm)) for nm in VARYING}
        for nm, row in zip(names + ["K_i"], mesh):
            vals[nm] = row
        parts.append(PlantSet(vals, np.full(mesh.shape[1], q), base))
    out = parts[0]
    for p in parts[1:]:
        out = out.concat(p)
    return out


def vertices(K_i=(0.0,), quadrants=QUADRANTS, base: EHAParams = NOMINAL) -> PlantSet:
    """The 2-level grid: every corner of Table 1's box (768 plants per K_i level).

    Parameters
    ----------
    K_i : sequence of float
        Leakage levels [m3/(s Pa)].
    quadrants : sequence of int
        Quadrants 1-4 included.
    base : EHAParams
        Fixed parameters.

    Returns
    -------
    PlantSet
    """
    return grid(2, K_i, quadrants, base)


def random(n: int, seed: int = 0, leak: bool = True, quadrants=QUADRANTS,
           base: EHAParams = NOMINAL, method: str = "random") -> PlantSet:
    """Seeded samples uniform over Table 1's box, quadrants drawn uniformly.

    Parameters
    ----------
    n : int
        Number of members.
    seed : int
        Seed of numpy's Generator; same seed, same set.
    leak : bool
        Sample K_i too (False: K_i = 0).
    quadrants : sequence of int
        Quadrants drawn from.
    base : EHAParams
        Fixed parameters.
    method : str
        One of ``model.sampling.METHODS``: 'random' (numpy Generator) or 'lhs'
        (scipy.stats.qmc Latin hypercube), both from ``numpy.random.default_rng(seed)``.

    Returns
    -------
    PlantSet
    """
    names = list(COMMON) + ["K_a", "K_b"] + (["K_i"] if leak else [])
    check_method(method, "random: method")
    rng = np.random.default_rng(seed)
    u = unit_design(method, n, len(names), rng)
    vals = {nm: np.full(n, getattr(base, nm)) for nm in VARYING}
    for j, nm in enumerate(names):
        lo, hi = RANGES[nm]
        vals[nm] = lo + (hi - lo) * u[:, j]
    quads = np.asarray(quadrants)[rng.integers(0, len(quadrants), n)]
    return PlantSet(vals, quads, base)


def nominal(quadrant: int = 1, base: EHAParams = NOMINAL) -> PlantSet:
    """The one-member set of the nominal plant (Table 1 nominal, 300 kg, 130 kN/m, K_i=0).

    Quadrant I (P1) is the nominal plant P0 of the bounds and Fig 5.

    Parameters
    ----------
    quadrant : int
        Quadrant 1-4.
    base : EHAParams
        The nominal parameters.

    Returns
    -------
    PlantSet
    """
    vals = {nm: np.array([getattr(base, nm)]) for nm in VARYING}
    return PlantSet(vals, np.array([quadrant]), base)


def from_params(p: EHAParams, quadrant: int) -> PlantSet:
    """One-member set of the plant with parameters ``p`` in ``quadrant``.

    Parameters
    ----------
    p : EHAParams
        Parameters (SI).
    quadrant : int
        Quadrant 1-4.

    Returns
    -------
    PlantSet
    """
    vals = {nm: np.array([getattr(p, nm)]) for nm in VARYING}
    return PlantSet(vals, np.array([quadrant]), p)


def design_set(name: str, levels: int = 3, leak_levels: int = 5) -> PlantSet:
    """The set a design is verified over.

    Parameters
    ----------
    name : str
        'N' (K_i = 0), 'N_leak' or 'FTC' (``leak_levels`` leakage levels).
    levels : int
        Grid levels per parameter.
    leak_levels : int
        Leakage levels of the leaky sets.

    Returns
    -------
    PlantSet
    """
    if name == "N":
        return grid(levels, (0.0,))
    if name in ("FTC", "N_leak"):
        return grid(levels, leakage_levels(leak_levels))
    raise ValueError(f"design set must be 'N', 'N_leak' or 'FTC', got {name!r}")
