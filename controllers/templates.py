"""Plant templates on the Nichols chart (article Fig 4).

A template at frequency w is the set {P(jw, beta)} of the uncertainty set, drawn as
(phase [deg], magnitude [dB]). Phases are continuous in frequency for each member
(sums of factor angles), so a template never splits at +-180 deg.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import batchlti as bl
from .uncertainty import PlantSet

__all__ = ["W_DESIGN", "Templates", "compute", "hull_boundary", "nichols"]

#: Design frequencies [rad/s] of the templates and bounds (the article does not list
#: its own): low band where leakage matters, crossover, the hydraulic resonance.
W_DESIGN = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 85.0, 200.0)


@dataclass
class Templates:
    """Nichols coordinates of every member at each frequency.

    Parameters
    ----------
    w : ndarray
        Frequencies [rad/s].
    phase : ndarray, shape (n, len(w))
        Phase of each member [deg], continuous in frequency.
    mag : ndarray, shape (n, len(w))
        Magnitude of each member [dB re 1 m/V].
    """

    w: np.ndarray
    phase: np.ndarray
    mag: np.ndarray

    def hull(self, j: int, densify: int = 6) -> np.ndarray:
        """Boundary points of the convex hull of template j.

        Each hull edge is subdivided into ``densify`` pieces so that functions of the
        boundary (bounds computations) see its edges, not only its corners.

        Parameters
        ----------
        j : int
            Index of the frequency.
        densify : int
            Pieces per hull edge.

        Returns
        -------
        ndarray, shape (k, 2)
            (phase [deg], magnitude [dB]) points.
        """
        pts = np.column_stack([self.phase[:, j], self.mag[:, j]])
        return hull_boundary(pts, densify)


def hull_boundary(pts: np.ndarray, densify: int = 6) -> np.ndarray:
    """Densified convex-hull boundary of 2-D points; degenerate sets as given.

    Parameters
    ----------
    pts : ndarray, shape (k, 2)
        Points (phase [deg], magnitude [dB]).
    densify : int
        Pieces per hull edge.

    Returns
    -------
    ndarray, shape (m, 2)
        Boundary points (same units).
    """
    from scipy.spatial import ConvexHull, QhullError

    uniq = np.unique(np.round(pts, 9), axis=0)
    if len(uniq) < 3:
        return uniq
    # normalize the axes so that hull and subdivision do not depend on units
    scale = np.ptp(uniq, axis=0)
    scale[scale == 0] = 1.0
    try:
        h = ConvexHull(uniq / scale)
    except QhullError:
        return uniq
    v = uniq[h.vertices]
    nxt = np.roll(v, -1, axis=0)
    t = np.linspace(0.0, 1.0, densify, endpoint=False)[None, :, None]
    return (v[:, None, :] + t * (nxt - v)[:, None, :]).reshape(-1, 2)


def compute(pset: PlantSet, w=W_DESIGN, chunk: int = 16384) -> Templates:
    """Templates of a plant set at some frequencies.

    The phase is the sum of the angles of the zero and pole factors (jw - r), each
    in (-180, 180]: continuous in w for these stable, minimum-phase plants, so no
    unwrapping sweep is needed.

    Parameters
    ----------
    pset : PlantSet
        The plants.
    w : array_like
        Frequencies [rad/s].
    chunk : int
        Members per batch.

    Returns
    -------
    Templates
    """
    w = np.asarray(w, dtype=float)
    num, den = pset.coefficients()
    n = len(pset)
    phase = np.empty((n, w.size))
    mag = np.empty((n, w.size))
    s = 1j * w[None, None, :]
    for start in range(0, n, chunk):
        sl = slice(start, min(start + chunk, n))
        ph = np.zeros((sl.stop - sl.start, w.size))
        for coef, sign in ((num[sl], 1.0), (den[sl], -1.0)):
            r = bl.roots_rows(coef)
            ang = np.angle(s - r[:, :, None])
            ph += sign * np.where(np.isnan(r)[:, :, None], 0.0, ang).sum(axis=1)
        # leading coefficients are positive for these plants; keep the sign anyway
        P = bl.polyval_rows(num[sl], s[0]) / bl.polyval_rows(den[sl], s[0])
        ph += np.angle(P * np.exp(-1j * ph))  # ~0 or +-pi: the sign of the gain
        phase[sl] = np.degrees(ph)
        mag[sl] = 20.0 * np.log10(np.abs(P))
    return Templates(w, phase, mag)


def nichols(num, den, w, w_start: float = 1e-3, per_decade: int = 400):
    """Nichols coordinates of one transfer function, phase unwrapped from ``w_start``.

    Parameters
    ----------
    num, den : array_like
        Coefficients, highest power first.
    w : array_like
        Frequencies [rad/s].
    w_start : float
        Frequency [rad/s] the unwrapping starts from.
    per_decade : int
        Points per decade of the unwrapping sweep.

    Returns
    -------
    phase : ndarray
        Phase at w [deg].
    mag : ndarray
        Magnitude at w [dB].
    """
    w = np.asarray(w, dtype=float)
    lo, hi = np.log10(w_start), np.log10(w.max()) + 0.01
    sweep = np.unique(np.concatenate([np.logspace(lo, hi, int((hi - lo) * per_decade) + 1), w]))
    s = 1j * sweep
    H = np.polyval(num, s) / np.polyval(den, s)
    ph = np.degrees(np.unwrap(np.angle(H)))
    pick = np.searchsorted(sweep, w)
    return ph[pick], 20.0 * np.log10(np.abs(H[pick]))
