"""QFT bounds on the nominal loop L0 = G P0 (article Fig 5).

At each design frequency w and for each phase phi of L0 on a grid over [-360, 0]
deg, a bound is the set of magnitudes abs(L0) for which some template point violates
a spec (the method of the MATLAB QFT toolbox's ``sisobnds`` / openQsyn's
``makebnd``): with g_i = P_i(jw)/P0(jw) every member's loop is L_i = L0 g_i. Which
specs, and how each bound is computed, comes from the registry
``controllers.specs.SPECS`` (``Spec.bound``):

- ``"quadratic"`` (stability Eq 26 abs(T) <= mu, sensitivity Eq 27 abs(S) <= mu, any
  Moebius response (n0 + n1 L)/(1 + L)): each template point forbids one closed
  interval of abs(L0), a quadratic in abs(L0) solved exactly; the bound is the hull
  of their union, a closed bound around -180 deg;
- ``"spread"`` (tracking spread Eq 30, max_i dB abs(T_i) - min_i dB abs(T_i) <=
  dB abs(T_U/T_L)) and ``"scan"`` (any peak response): a scan of abs(L0) over the
  densified convex hull of the template (the extremes of abs(T) over a region of the
  Nichols plane lie on its boundary); the forbidden set is kept as up to
  ``MAX_PIECES`` intervals per phase: at low frequency an open bound (everything
  below a magnitude), near crossover often a closed one around the critical point.

``Bounds.composite`` merges the specs' forbidden sets into the composite bound of
each frequency (what Fig 5 draws). All magnitudes are in dB, phases in degrees.
``Bounds.margin`` gives the signed distance of a loop point from each forbidden set
(dB, > 0 means satisfied).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import specs as sp
from .templates import Templates

__all__ = ["MAG_GRID", "MAX_PIECES", "PHASE_GRID", "Bounds", "compute", "phase_extremes"]

PHASE_GRID = np.arange(-360.0, 0.0 + 1e-9, 2.5)
#: Magnitude grid of abs(L0) [dB] of the scanned bounds.
MAG_GRID = np.arange(-60.0, 100.0, 0.25)
#: Most forbidden intervals of abs(L0) kept per phase and spec.
MAX_PIECES = 3


@dataclass
class Bounds:
    """Bounds at frequencies ``w`` on the phase grid ``phase``.

    Parameters
    ----------
    w : ndarray
        Design frequencies [rad/s].
    phase : ndarray
        Phase grid of L0 [deg].
    pieces : dict of str to ndarray
        Per spec name with a loop bound (``controllers.specs``, registry order): an array
        (len(w), len(phase), MAX_PIECES, 2) of forbidden intervals [lo, hi] of abs(L0) in
        dB (nan rows: unused; lo = -inf marks an open bound, L0 must lie above hi).
    """

    w: np.ndarray
    phase: np.ndarray
    pieces: dict

    def margin(self, j: int, phi, mag_db) -> dict:
        """Signed distance of loop points from each bound at frequency j.

        Evaluated at the two grid phases around phi and the smaller kept
        (conservative, no interpolation of bound shapes).

        Parameters
        ----------
        j : int
            Index of the design frequency in ``w``.
        phi : array_like
            Phase of L0 [deg] (any multiple of 360 apart is the same point).
        mag_db : array_like
            abs(L0) [dB], broadcast against phi.

        Returns
        -------
        dict of str to ndarray
            Per spec name: distance [dB] outside the forbidden set (> 0 met, +inf no
            bound at that phase).
        """
        phi = np.atleast_1d(np.mod(np.asarray(phi, float), 360.0) - 360.0)
        mag_db = np.broadcast_to(np.asarray(mag_db, float), phi.shape)
        k1 = np.clip(np.searchsorted(self.phase, phi), 1, self.phase.size - 1)
        out = {}
        for name, pieces in self.pieces.items():
            best = np.full(phi.shape, np.inf)
            for k in (k1 - 1, k1):
                iv = pieces[j, k]  # (len(phi), P, 2)
                with np.errstate(invalid="ignore"):
                    d = np.maximum(iv[..., 0] - mag_db[:, None], mag_db[:, None] - iv[..., 1])
                d = np.where(np.isnan(d), np.inf, d).min(axis=1)
                best = np.minimum(best, d)
            out[name] = best
        return out

    def worst_margin(self, j: int, phi, mag_db) -> float:
        """Smallest margin over all specs and points.

        Parameters
        ----------
        j : int
            Index of the design frequency.
        phi, mag_db : array_like
            Phase [deg] and abs(L0) [dB] of the points.

        Returns
        -------
        float
            Margin [dB], > 0 when every bound is met.
        """
        return float(min(np.min(v) for v in self.margin(j, phi, mag_db).values()))

    def composite(self, j: int, mag_db) -> np.ndarray:
        """The composite bound at frequency j on a magnitude grid.

        Parameters
        ----------
        j : int
            Index of the design frequency.
        mag_db : array_like, shape (m,)
            abs(L0) grid [dB].

        Returns
        -------
        ndarray, shape (m, len(phase))
            Signed distance [dB] of each (magnitude, phase) point from the union of
            every spec's forbidden set: < 0 inside (violates at least one spec), > 0
            outside, +inf where no spec bounds that phase. Its zero contour is the
            composite bound.
        """
        m = np.asarray(mag_db, float)[:, None, None]
        out = np.full((m.shape[0], self.phase.size), np.inf)
        for pieces in self.pieces.values():
            iv = pieces[j]  # (nphi, P, 2)
            with np.errstate(invalid="ignore"):
                d = np.maximum(iv[None, :, :, 0] - m, m - iv[None, :, :, 1])
            out = np.minimum(out, np.where(np.isnan(d), np.inf, d).min(axis=2))
        return out


def _closed_interval(theta, r, spec: sp.Spec):
    """Forbidden interval [lo, hi] of abs(L0) (linear) per point, nan where none.

    theta: phase of L_i = abs(L0) r e^{j theta} [rad]; r = abs(g_i). With the spec's
    response (n0 + n1 L)/(1 + L) and limit mu, the point violates where
    g(x) = (abs(n1)^2 - mu^2) x^2 + 2 (Re(conj(n0) n1 e^{j theta}) - mu^2 cos theta) x
    + abs(n0)^2 - mu^2 > 0, x = abs(L_i): between the two positive roots (``Spec``
    admits only abs(n0), abs(n1) < mu, so the leading and constant terms are < 0).
    """
    if spec.bound != "quadratic" or spec.mobius is None:
        raise ValueError(f"spec {spec.name}: no closed-form bound (bound {spec.bound!r})")
    n0, n1 = (complex(c) for c in spec.mobius)
    mu2 = spec.limit**2
    a = abs(n1) ** 2 - mu2
    b = 2.0 * ((np.conj(n0) * n1 * np.exp(1j * theta)).real - mu2 * np.cos(theta))
    c = abs(n0) ** 2 - mu2
    disc = b**2 - 4.0 * a * c
    ok = (disc >= 0) & (b > 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    x1, x2 = (-b + sq) / (2.0 * a), (-b - sq) / (2.0 * a)
    lo = np.where(ok, np.maximum(x1, 0.0) / r, np.inf)
    hi = np.where(ok, x2 / r, 0.0)
    return lo, hi


def phase_extremes(phase, mag, width: float = 0.25) -> np.ndarray:
    """Indices of the highest and lowest point of each ``width``-degree phase bin.

    For a fixed phase the one-point stability and sensitivity bounds only shift with
    the point's magnitude, so these points carry the union of the forbidden intervals
    (up to the bound's variation across one bin).

    Parameters
    ----------
    phase, mag : ndarray
        Template points: phase [deg], magnitude [dB].
    width : float
        Bin width [deg].

    Returns
    -------
    ndarray of int
        Indices into the points.
    """
    b = np.floor((phase - phase.min()) / width).astype(np.int64)
    order = np.lexsort((mag, b))
    bs = b[order]
    first = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]])
    last = np.r_[first[1:] - 1, bs.size - 1]
    return np.unique(np.concatenate([order[first], order[last]]))


def compute(tmpl: Templates, nominal: Templates, member: int = 0, specs=sp.SPECS,
            phase=PHASE_GRID, mag_grid=MAG_GRID) -> Bounds:
    """Bounds of the templates ``tmpl`` around the nominal plant, one per spec.

    Quadratic bounds use the extreme points of every 0.25-deg phase bin of the
    template (``phase_extremes``); scanned bounds the template's densified hull, at
    design frequencies up to the spec's ``w_max`` (above, Eq 30's allowed spread
    dB abs(T_U/T_L) is wide and the bound trivial).

    Parameters
    ----------
    tmpl : Templates
        Templates of the uncertainty set at the design frequencies [rad/s].
    nominal : Templates
        Templates of the nominal plant at the same frequencies.
    member : int
        Row of ``nominal`` that is P0.
    specs : tuple of Spec
        The specs (``controllers.specs.SPECS``); those with ``bound`` None are skipped.
    phase : array_like
        Phase grid of L0 [deg] over [-360, 0].
    mag_grid : array_like
        Magnitude grid of the scans [dB].

    Returns
    -------
    Bounds
    """
    w = tmpl.w
    phase = np.asarray(phase, float)
    mag_grid = np.asarray(mag_grid, float)
    nw, nphi = w.size, phase.size
    bound_specs = sp.loop_bound_specs(specs)
    pieces = {s.name: np.full((nw, nphi, MAX_PIECES, 2), np.nan) for s in bound_specs}
    for j in range(nw):
        keep = phase_extremes(tmpl.phase[:, j], tmpl.mag[:, j])
        dph = np.radians(tmpl.phase[keep, j] - nominal.phase[member, j])
        r = 10 ** ((tmpl.mag[keep, j] - nominal.mag[member, j]) / 20.0)
        for spec in bound_specs:
            if w[j] > spec.w_max:
                continue
            if spec.bound == "quadratic":
                lo = np.full(nphi, np.inf)
                hi = np.zeros(nphi)
                for k0 in range(0, nphi, 16):  # phase blocks keep temporaries small
                    th = np.radians(phase[k0:k0 + 16])[:, None] + dph[None, :]
                    a, b = _closed_interval(th, r[None, :], spec)
                    lo[k0:k0 + 16] = a.min(axis=1)
                    hi[k0:k0 + 16] = b.max(axis=1)
                has = np.isfinite(lo) & (hi > 0)
                with np.errstate(divide="ignore"):
                    pieces[spec.name][j, has, 0, 0] = 20 * np.log10(np.maximum(lo[has], 1e-300))
                    pieces[spec.name][j, has, 0, 1] = 20 * np.log10(hi[has])
            else:  # "spread" or "scan"
                pieces[spec.name][j] = _scan_pieces(tmpl, nominal, member, j, phase, mag_grid,
                                                    spec)
    return Bounds(w, phase, pieces)


def _excess(spec: sp.Spec, L, P, G, w):
    """Per magnitude row: how far the worst template point violates ``spec`` (> 0 bad)."""
    if spec.kind == "spread":
        dT = 20 * np.log10(spec.magnitude(L, P, G))
        return dT.max(axis=1) - dT.min(axis=1) - sp.allowed_spread_db(spec, w)
    return 20 * np.log10(spec.magnitude(L, P, G).max(axis=1) / spec.limit)


def _inside_convex(poly, x, y):
    """Whether points (x, y) lie inside the convex polygon ``poly`` (k, 2), either order."""
    if len(poly) < 3:
        return np.zeros(np.shape(x), dtype=bool)
    v, nxt = poly, np.roll(poly, -1, axis=0)
    cr = ((nxt[:, 0] - v[:, 0])[None, :] * (y[:, None] - v[None, :, 1])
          - (nxt[:, 1] - v[:, 1])[None, :] * (x[:, None] - v[None, :, 0]))
    return (cr >= 0).all(axis=1) | (cr <= 0).all(axis=1)


def _scan_pieces(tmpl, nominal, member, j, phase, mag_grid, spec):
    """Forbidden abs(L0) intervals [dB] of a scanned spec per phase, edges interpolated.

    The responses are evaluated on the template's densified hull; where the critical
    point lies inside the template (some member's 1 + L_i = 0 is enclosed: the
    boundary alone does not see the peak) the magnitude is forbidden outright.
    """
    w = tmpl.w[j]
    pts = tmpl.hull(j)
    rel = pts - np.array([nominal.phase[member, j], nominal.mag[member, j]])
    center = rel[:, 0].mean() if len(rel) else 0.0
    dph = np.radians(pts[:, 0] - nominal.phase[member, j])
    r = 10 ** ((pts[:, 1] - nominal.mag[member, j]) / 20.0)
    P = 10 ** (pts[:, 1] / 20.0) * np.exp(1j * np.radians(pts[:, 0]))
    P0 = 10 ** (nominal.mag[member, j] / 20.0) * np.exp(1j * np.radians(nominal.phase[member, j]))
    m = 10 ** (mag_grid / 20.0)
    out = np.full((phase.size, MAX_PIECES, 2), np.nan)
    for k, phi in enumerate(np.radians(phase)):
        L = m[:, None] * (r * np.exp(1j * (phi + dph)))[None, :]
        G = (m * np.exp(1j * phi) / P0)[:, None]
        ex = _excess(spec, L, P[None, :], G, w)
        # g = P_i/P0 with L0 g = -1, in the template's relative Nichols coordinates
        crit = 180.0 - np.degrees(phi)
        crit += 360.0 * np.round((center - crit) / 360.0)
        enclosed = _inside_convex(rel, np.full(mag_grid.size, crit), -mag_grid)
        ex = np.where(enclosed, 1e3, ex)
        bad = ex > 0
        if not bad.any():
            continue
        edges = np.flatnonzero(np.diff(bad.astype(np.int8)))
        starts = ([0] if bad[0] else []) + [e + 1 for e in edges if not bad[e]]
        ends = [e for e in edges if bad[e]] + ([mag_grid.size - 1] if bad[-1] else [])

        def cross(i, ex=ex):  # ex changes sign between grid points i and i+1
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
