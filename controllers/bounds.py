"""QFT bounds on the nominal loop L0 = G P0 (article Fig 5).

At each design frequency w and for each phase phi of L0 on a grid over [-360, 0]
deg, a bound is the set of magnitudes |L0| for which some template point violates a
spec (the method of the MATLAB QFT toolbox's ``sisobnds`` / openQsyn's ``makebnd``):
with g_i = P_i(jw)/P0(jw) every member's loop is L_i = L0 g_i.

- stability (Eq 26) |L_i/(1+L_i)| <= mu and sensitivity (Eq 27) |1/(1+L_i)| <= mu:
  each template point forbids one closed interval of |L0| (a quadratic in |L0|,
  solved exactly); the bound is the hull of their union, a closed bound around
  -180 deg;
- tracking spread (Eq 30) max_i dB|T_i| - min_i dB|T_i| <= dB|T_U| - dB|T_L|: a
  scan of |L0| over the densified convex hull of the template (the extremes of |T|
  over a region of the Nichols plane lie on its boundary); the forbidden set is
  kept as up to ``MAX_PIECES`` intervals per phase: at low frequency an open bound
  (everything below a magnitude), near crossover often a closed one around the
  critical point.

All magnitudes are in dB, phases in degrees. ``Bounds.margin`` gives the signed
distance of a loop point from the forbidden set (dB, > 0 means satisfied), which the
automatic loop shaping (``controllers.loopshape``) uses as constraints.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import designs
from .templates import Templates

PHASE_GRID = np.arange(-360.0, 0.0 + 1e-9, 2.5)
#: Most forbidden intervals of |L0| kept per phase and spec.
MAX_PIECES = 3
SPECS = ("stability", "sensitivity", "tracking")


@dataclass
class Bounds:
    """Bounds at frequencies ``w`` on the phase grid ``phase`` [deg].

    ``pieces[spec]`` is an array (len(w), len(phase), MAX_PIECES, 2) of forbidden
    intervals [lo, hi] of |L0| in dB (nan rows: unused; lo = -inf marks an open
    bound, L0 must lie above hi).
    """

    w: np.ndarray
    phase: np.ndarray
    pieces: dict

    def margin(self, j: int, phi, mag_db) -> dict:
        """Signed dB distance of L0 = (phi [deg], mag_db) from each bound at frequency j.

        Positive: outside every forbidden interval (+inf: no bound). Evaluated at the
        two grid phases around phi and the smaller kept (conservative, no
        interpolation of bound shapes).
        """
        phi = np.atleast_1d(np.mod(np.asarray(phi, float), 360.0) - 360.0)
        mag_db = np.broadcast_to(np.asarray(mag_db, float), phi.shape)
        k1 = np.clip(np.searchsorted(self.phase, phi), 1, self.phase.size - 1)
        out = {}
        for spec in SPECS:
            best = np.full(phi.shape, np.inf)
            for k in (k1 - 1, k1):
                iv = self.pieces[spec][j, k]  # (len(phi), P, 2)
                with np.errstate(invalid="ignore"):
                    d = np.maximum(iv[..., 0] - mag_db[:, None], mag_db[:, None] - iv[..., 1])
                d = np.where(np.isnan(d), np.inf, d).min(axis=1)
                best = np.minimum(best, d)
            out[spec] = best
        return out

    def worst_margin(self, j: int, phi, mag_db) -> float:
        return float(min(np.min(v) for v in self.margin(j, phi, mag_db).values()))


def _closed_interval(theta, r, kind, mu):
    """Forbidden interval [lo, hi] of |L0| (linear) per point, nan where none.

    theta: phase of L_i = |L0| r e^{j theta} [rad]; r = |g_i|.
    """
    c = np.cos(theta)
    if kind == "stability":  # (mu^2-1) x^2 + 2 mu^2 c x + mu^2 < 0, x = |L_i|
        a = mu**2 - 1.0
        disc = mu**4 * c**2 - a * mu**2
        ok = (disc >= 0) & (c < 0)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        x1, x2 = (-mu**2 * c - sq) / a, (-mu**2 * c + sq) / a
    else:  # sensitivity: x^2 + 2 c x + 1 - 1/mu^2 < 0
        disc = c**2 - 1.0 + 1.0 / mu**2
        ok = (disc >= 0) & (c < 0)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        x1, x2 = -c - sq, -c + sq
    lo = np.where(ok, np.maximum(x1, 0.0) / r, np.inf)
    hi = np.where(ok, x2 / r, 0.0)
    return lo, hi


def phase_extremes(phase, mag, width: float = 0.25) -> np.ndarray:
    """Indices of the highest and lowest point of each ``width``-degree phase bin.

    For a fixed phase the one-point stability and sensitivity bounds only shift
    with the point's magnitude, so these points carry the union of the forbidden
    intervals (up to the bound's variation across one bin).
    """
    b = np.floor((phase - phase.min()) / width).astype(np.int64)
    order = np.lexsort((mag, b))
    bs = b[order]
    first = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]])
    last = np.r_[first[1:] - 1, bs.size - 1]
    return np.unique(np.concatenate([order[first], order[last]]))


def compute(tmpl: Templates, nominal: Templates, member: int = 0,
            stability: float = designs.STABILITY_SPEC,
            sensitivity: float = designs.SENSITIVITY_SPEC,
            T_U=designs.T_U, T_L=designs.T_L, phase=PHASE_GRID,
            mag_grid=np.arange(-60.0, 100.0, 0.25), track_upto: float = 50.0) -> Bounds:
    """Bounds of the templates ``tmpl`` around the nominal plant (row ``member`` of
    ``nominal``, a Templates at the same frequencies).

    Stability and sensitivity use the extreme points of every 0.25-deg phase bin
    of the template (``phase_extremes``); tracking uses the
    template's densified hull and is computed for w <= ``track_upto`` rad/s (above,
    the allowed spread dB|T_U/T_L| is wide and the bound trivial).
    """
    w = tmpl.w
    phase = np.asarray(phase, float)
    nw, nphi = w.size, phase.size
    pieces = {sp: np.full((nw, nphi, MAX_PIECES, 2), np.nan) for sp in SPECS}
    for j in range(nw):
        keep = phase_extremes(tmpl.phase[:, j], tmpl.mag[:, j])
        dph = np.radians(tmpl.phase[keep, j] - nominal.phase[member, j])
        r = 10 ** ((tmpl.mag[keep, j] - nominal.mag[member, j]) / 20.0)
        for kind, mu in (("stability", stability), ("sensitivity", sensitivity)):
            lo = np.full(nphi, np.inf)
            hi = np.zeros(nphi)
            for k0 in range(0, nphi, 16):  # phase blocks keep temporaries small
                th = np.radians(phase[k0:k0 + 16])[:, None] + dph[None, :]
                a, b = _closed_interval(th, r[None, :], kind, mu)
                lo[k0:k0 + 16] = a.min(axis=1)
                hi[k0:k0 + 16] = b.max(axis=1)
            has = np.isfinite(lo) & (hi > 0)
            with np.errstate(divide="ignore"):
                pieces[kind][j, has, 0, 0] = 20 * np.log10(np.maximum(lo[has], 1e-300))
                pieces[kind][j, has, 0, 1] = 20 * np.log10(hi[has])
        if w[j] <= track_upto:
            pieces["tracking"][j] = _tracking_pieces(tmpl, nominal, member, j, phase,
                                                     np.asarray(mag_grid, float), T_U, T_L)
    return Bounds(w, phase, pieces)


def _tracking_pieces(tmpl, nominal, member, j, phase, mag_grid, T_U, T_L):
    """Forbidden |L0| intervals [dB] of Eq 30 per phase, edges interpolated."""
    w = tmpl.w[j]
    delta = 20 * np.log10(abs(T_U(1j * w)) / abs(T_L(1j * w)))
    pts = tmpl.hull(j)
    dph = np.radians(pts[:, 0] - nominal.phase[member, j])
    r = 10 ** ((pts[:, 1] - nominal.mag[member, j]) / 20.0)
    m = 10 ** (mag_grid / 20.0)
    out = np.full((phase.size, MAX_PIECES, 2), np.nan)
    for k, phi in enumerate(np.radians(phase)):
        L = m[:, None] * (r * np.exp(1j * (phi + dph)))[None, :]
        dT = 20 * np.log10(np.abs(L / (1 + L)))
        ex = dT.max(axis=1) - dT.min(axis=1) - delta
        bad = ex > 0
        if not bad.any():
            continue
        edges = np.flatnonzero(np.diff(bad.astype(np.int8)))
        starts = ([0] if bad[0] else []) + [e + 1 for e in edges if not bad[e]]
        ends = [e for e in edges if bad[e]] + ([mag_grid.size - 1] if bad[-1] else [])

        def cross(i):  # ex changes sign between grid points i and i+1
            t = ex[i] / (ex[i] - ex[i + 1])
            return mag_grid[i] + t * (mag_grid[i + 1] - mag_grid[i])
        ivs = []
        for a, b in zip(starts, ends):
            lo = -np.inf if a == 0 else cross(a - 1)
            hi = np.inf if b == mag_grid.size - 1 else cross(b)
            ivs.append((lo, hi))
        extra = len(ivs) - MAX_PIECES
        if extra > 0:  # merge the lowest ones into one (conservative)
            ivs = [(ivs[0][0], ivs[extra][1])] + ivs[extra + 1:]
        out[k, :len(ivs)] = ivs
    return out
