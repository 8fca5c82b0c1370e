"""Verification of a two-degree-of-freedom QFT design over an uncertainty set.

For every member P of a :class:`~controllers.uncertainty.PlantSet` and the loop
L = G P (u = G (F r - y)), against every spec of ``controllers.specs.SPECS``:

- closed-loop stability from the poles (roots of den_G den_P + num_G num_P), not
  from margins; sampled-data: eigenvalues of the ZOH plant with the Tustin
  controller at Ts;
- peak specs (max abs T, Eq 26, 1.6; max abs S, Eq 27, 1.8): the largest value over
  the set with its worst frequency and member (peaks refined on a fine local grid, so
  the figures do not depend on the scan grid);
- envelope specs (abs T_L <= abs F T <= abs T_U, Eq 25) and spread specs (Eq 30), with
  the frequency bands where they fail and by how much (dB);
- the time domain: unit-step responses of F T against the envelope of the T_L and
  T_U step responses.

CLI (Markdown report and PNG figures; ``--help`` lists the options)::

    python -m controllers.verify --design FTC [--ts 0.001] [--grid 3] [--out DIR]

Frequencies in rad/s, magnitudes as ratios or dB as named.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from model.cli import CommandParser

from . import batchlti as bl
from . import designs
from . import specs as sp
from .discrete import tustin
from .uncertainty import PlantSet

__all__ = [
    "DB_TOL", "W_DEFAULT", "Band", "Loop", "TimeCheck", "Verification", "Worst", "as_tf",
    "closed_loop_tf_rows", "db", "main", "progress_bar", "run", "table", "verify_frequency",
    "verify_time", "worst_cases",
]

#: Default analysis grid [rad/s].
W_DEFAULT = np.logspace(-2, 3, 301)
#: Below this excess [dB] a tracking bound counts as met (round-off).
DB_TOL = 1e-3


def as_tf(sys_) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient arrays of a transfer function.

    Parameters
    ----------
    sys_ : CornerTF, control.TransferFunction or (num, den)
        A SISO transfer function.

    Returns
    -------
    num, den : ndarray
        Coefficients, highest power of s first (units of the transfer function).
    """
    if hasattr(sys_, "num") and callable(sys_.num):
        return np.asarray(sys_.num(), float), np.asarray(sys_.den(), float)
    if hasattr(sys_, "num") and hasattr(sys_, "den"):  # python-control
        return (np.asarray(sys_.num[0][0], float), np.asarray(sys_.den[0][0], float))
    num, den = sys_
    return np.asarray(num, float), np.asarray(den, float)


def db(x):
    """Decibels of a magnitude.

    Parameters
    ----------
    x : array_like
        Ratio or complex value.

    Returns
    -------
    ndarray
        20 log10 abs(x) [dB].
    """
    return 20.0 * np.log10(np.abs(x))


@dataclass
class Worst:
    """A worst case of a check.

    Parameters
    ----------
    value : float
        The value (ratio or dB as the check names it; pole: real part [1/s] or abs(z)).
    w : float
        Where: frequency [rad/s] (time checks: time [s]).
    member : int
        Index of the member in its set.
    where : str
        The member described (``PlantSet.describe``).
    """

    value: float
    w: float = float("nan")
    member: int = -1
    where: str = ""


@dataclass
class Loop:
    """Evaluates L = G P and F for a set, continuously or sampled at ``Ts``.

    Parameters
    ----------
    pset : PlantSet
        The plants [m/V].
    G, F : CornerTF, control.TransferFunction or (num, den)
        Controller [V/m] and prefilter, continuous.
    Ts : float, optional
        Sample time [s] (required unless continuous).
    mode : str
        'continuous'; 'zoh' (sampled-data: ZOH plant, Tustin G and F at Ts, responses on
        z = exp(j w Ts) below the Nyquist frequency); 'tustin' (Tustin G and F with the
        continuous plant, the emulation view).
    """

    pset: PlantSet
    G: object
    F: object
    Ts: float | None = None
    mode: str = "continuous"

    def __post_init__(self):
        if self.mode not in ("continuous", "zoh", "tustin"):
            raise ValueError(f"mode must be continuous, zoh or tustin, got {self.mode!r}")
        if self.mode != "continuous" and not (self.Ts and self.Ts > 0):
            raise ValueError(f"sample time Ts must be > 0 for mode {self.mode}, got {self.Ts!r}")
        self.num_P, self.den_P = self.pset.coefficients()
        self.gn, self.gd = as_tf(self.G)
        self.fn, self.fd = as_tf(self.F)
        if self.mode != "continuous":
            self.gnz, self.gdz = (np.asarray(c) for c in tustin(self.gn, self.gd, self.Ts))
            self.fnz, self.fdz = (np.asarray(c) for c in tustin(self.fn, self.fd, self.Ts))

    def nyquist(self) -> float:
        """Nyquist frequency of the loop.

        Returns
        -------
        float
            pi / Ts [rad/s], inf for the continuous loop.
        """
        return np.inf if self.mode == "continuous" else np.pi / self.Ts

    def responses(self, rows, w):
        """Loop and prefilter responses of some members.

        Parameters
        ----------
        rows : slice or array of int
            Members of the set.
        w : array_like, shape (m,) or (k, m)
            Frequencies [rad/s] (per member if 2-D).

        Returns
        -------
        L, F : ndarray of complex, shape (k, m)
            L = G P and F at w.
        """
        L, _, _, F = self.parts(rows, w)
        return L, F

    def parts(self, rows, w):
        """L, P, G and F of some members at w (see ``responses``).

        Parameters
        ----------
        rows : slice or array of int
            Members of the set.
        w : array_like, shape (m,) or (k, m)
            Frequencies [rad/s].

        Returns
        -------
        L, P, G, F : ndarray of complex
            Loop, plant [m/V], controller [V/m] and prefilter; L and F of shape
            (k, m), G of shape (1, m) or (k, m).
        """
        w = np.atleast_2d(w)
        num, den = self.num_P[rows], self.den_P[rows]
        if self.mode == "zoh":
            z = np.exp(1j * w * self.Ts)
            lam, beta, r = bl.zoh_modal(num, den, self.Ts)
            P = bl.modal_freqresp(lam, beta, r, z)
        else:
            P = bl.polyval_rows(num, 1j * w) / bl.polyval_rows(den, 1j * w)
        if self.mode == "continuous":
            s = 1j * w
            G = np.polyval(self.gn, s) / np.polyval(self.gd, s)
            F = np.polyval(self.fn, s) / np.polyval(self.fd, s)
        else:
            z = np.exp(1j * w * self.Ts)
            G = np.polyval(self.gnz, z) / np.polyval(self.gdz, z)
            F = np.polyval(self.fnz, z) / np.polyval(self.fdz, z)
        return G * P, P, G, np.broadcast_to(F, (P.shape[0], w.shape[-1]))

    # -- stability ----------------------------------------------------------------
    def poles(self, rows=slice(None)) -> np.ndarray:
        """Closed-loop poles of some members.

        'tustin' has no exact sampled loop (continuous plant): its poles are those of
        the 'zoh' loop.

        Parameters
        ----------
        rows : slice or array of int
            Members of the set.

        Returns
        -------
        ndarray of complex, shape (k, d)
            Poles (continuous: s-plane [1/s]; sampled: z-plane), nan padded.
        """
        num, den = self.num_P[rows], self.den_P[rows]
        if self.mode == "continuous":
            char = bl.polyadd_rows(bl.polymul_rows(den, self.gd), bl.polymul_rows(num, self.gn))
            return bl.roots_rows(char)
        lam, beta, r = bl.zoh_modal(num, den, self.Ts)
        Ac, Bc, Cc, Dc = bl.controllable_ss(self.gnz, self.gdz)
        k, n = lam.shape
        m = Ac.shape[0]
        A = np.zeros((k, n + m, n + m), dtype=complex)
        # plant x+ = diag(lam) x + beta u, y = r.x; controller on e = -y
        A[:, np.arange(n), np.arange(n)] = lam
        A[:, :n, :n] -= beta[:, :, None] * Dc[0, 0] * r[:, None, :]
        A[:, :n, n:] = beta[:, :, None] * Cc[None, :, :]
        A[:, n:, :n] = -Bc[None, :, :] * r[:, None, :]
        A[:, n:, n:] = Ac
        return np.linalg.eigvals(A)

    def stability(self, chunk: int = 16384) -> Worst:
        """The worst closed-loop pole over the set.

        Parameters
        ----------
        chunk : int
            Members per batch.

        Returns
        -------
        Worst
            Max real part [1/s] (continuous) or max abs(z) (sampled), with its member.
        """
        worst = Worst(-np.inf)
        for start in range(0, len(self.pset), chunk):
            rows = slice(start, min(start + chunk, len(self.pset)))
            p = self.poles(rows)
            v = np.nanmax(p.real if self.mode == "continuous" else np.abs(p), axis=1)
            i = int(np.argmax(v))
            if v[i] > worst.value:
                worst = Worst(float(v[i]), member=start + i)
        return worst

    def n_unstable(self, chunk: int = 16384) -> int:
        """Number of members whose closed loop is unstable.

        Parameters
        ----------
        chunk : int
            Members per batch.

        Returns
        -------
        int
        """
        count = 0
        for start in range(0, len(self.pset), chunk):
            rows = slice(start, min(start + chunk, len(self.pset)))
            p = self.poles(rows)
            v = np.nanmax(p.real if self.mode == "continuous" else np.abs(p), axis=1)
            count += int(np.sum(v >= (0.0 if self.mode == "continuous" else 1.0)))
        return count


@dataclass
class Verification:
    """Result of :func:`verify_frequency` (and optionally :func:`verify_time`).

    Parameters
    ----------
    label : str
        Name in reports.
    n : int
        Number of members.
    mode : str
        'continuous', 'zoh' or 'tustin'.
    Ts : float or None
        Sample time [s].
    w : ndarray
        Scan frequencies [rad/s].
    stable : bool
        Every closed loop stable.
    n_unstable : int
        Members with an unstable closed loop.
    worst_pole : Worst
        The slowest closed-loop pole (real part [1/s] or abs(z)).
    worst : dict of str to Worst
        Per check: a peak spec's name (its max abs value, ratio), a spread spec's name
        (largest excess [dB]), ``"<envelope spec>:above"`` / ``":below"`` (largest
        excess [dB], > 0 violated).
    bands : dict of str to list of Band
        Per spread or envelope check: the failing bands.
    curves : dict of str to ndarray
        dB curves over ``w``: for a peak spec its max over the set under the spec's name,
        for spread and envelope specs ``<name>_max``/``<name>_min`` and
        ``<name>_upper``/``<name>_lower``, and the excess of each check.
    specs : tuple of Spec
        The specs checked.
    time : TimeCheck, optional
        Step responses (``verify_time``).
    seconds : float
        Run time [s].
    """

    label: str
    n: int
    mode: str
    Ts: float | None
    w: np.ndarray
    stable: bool
    n_unstable: int
    worst_pole: Worst
    worst: dict = field(default_factory=dict)   # check -> Worst
    bands: dict = field(default_factory=dict)   # check -> list of Band
    curves: dict = field(default_factory=dict)  # name -> array over w (dB)
    specs: tuple = sp.SPECS
    time: TimeCheck | None = None
    seconds: float = 0.0

    @property
    def T(self) -> Worst:
        """The stability spec's peak, max abs T (Eq 26)."""
        return self.worst["stability"]

    @property
    def S(self) -> Worst:
        """The sensitivity spec's peak, max abs S (Eq 27)."""
        return self.worst["sensitivity"]


def _bands(w, excess, tol=DB_TOL):
    """Frequency intervals where excess > tol, edges linearly interpolated in log w."""
    bad = excess > tol
    out = []
    i = 0
    lw = np.log10(w)
    while i < w.size:
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < w.size and bad[j + 1]:
            j += 1

        def edge(a, b):  # crossing of excess = tol between grid points a (ok) and b (bad)
            t = (tol - excess[a]) / (excess[b] - excess[a])
            return float(10 ** (lw[a] + t * (lw[b] - lw[a])))
        lo = float(w[i]) if i == 0 else edge(i - 1, i)
        hi = float(w[j]) if j == w.size - 1 else edge(j + 1, j)
        out.append((lo, hi))
        i = j + 1
    return out


@dataclass
class Band:
    """A frequency band where a tracking check fails, and its worst case.

    Parameters
    ----------
    lo, hi : float
        Band edges [rad/s].
    worst : Worst
        Largest excess [dB] in the band.
    """

    lo: float
    hi: float
    worst: Worst


def _envelope_excess(loop: Loop, rows, w, spec: sp.Spec, side: str):
    """dB excess of an envelope spec at w (k, m): above its upper or below its lower."""
    L, P, G, Fv = loop.parts(rows, w)
    dFT = db(spec.response(L, P, G, Fv))
    if side == "above":
        return dFT - db(spec.upper(1j * w))
    return db(spec.lower(1j * w)) - dFT


def _refine_band(loop: Loop, w, lo, hi, spec, side, top: int = 4096, chunk: int = 8192):
    """Worst tracking excess in [lo, hi]: every member on the scan points of the band
    (widened by two points each side), then the members within 0.5 dB of the worst
    on a fine local grid around their own worst point (resonance peaks are narrow)."""
    i0 = max(int(np.searchsorted(w, lo)) - 2, 0)
    i1 = min(int(np.searchsorted(w, hi, side="right")) + 2, w.size)
    # 20x finer than the scan, at most 200 points (narrow bands are the sharp ones)
    wb = np.geomspace(w[i0], w[i1 - 1], min(20 * (i1 - i0), 200))
    n = len(loop.pset)
    best, bestw = np.empty(n), np.empty(n)
    emax = np.full(wb.size, -np.inf)
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        e = _envelope_excess(loop, rows, wb, spec, side)
        best[rows] = e.max(axis=1)
        bestw[rows] = wb[e.argmax(axis=1)]
        emax = np.maximum(emax, e.max(axis=0))
    fine = _bands(wb, emax)
    if fine:  # band edges from the fine scan where it resolves them
        lo = min(lo, fine[0][0]) if i0 > 0 else lo
        hi = max(hi, fine[-1][1]) if i1 < w.size else hi
    order = np.argsort(-best, kind="stable")[:top]
    keep = order[best[order] >= best[order[0]] - 0.1]
    step = np.log10(wb[1] / wb[0])
    grid = np.linspace(-1.5 * step, 1.5 * step, 301)
    wl = 10 ** (np.log10(bestw[keep])[:, None] + grid[None, :])
    wl = np.clip(wl, wb[0], min(wb[-1], loop.nyquist() * (1 - 1e-9)))
    e = _envelope_excess(loop, keep, wl, spec, side)
    k, j = np.unravel_index(np.argmax(e), e.shape)
    return Worst(float(e[k, j]), float(wl[k, j]), int(keep[k])), lo, hi


def _refine_peak(loop: Loop, w, per_member, spec: sp.Spec, top: int = 64):
    """Refine max over w of a peak spec for the members closest to the coarse maximum."""
    vals, idxw = per_member
    order = np.argsort(-vals, kind="stable")[:top]
    keep = order[vals[order] >= 0.97 * vals[order[0]]]
    lw = np.log10(w)
    step = lw[1] - lw[0]
    grid = np.linspace(-1.5 * step, 1.5 * step, 301)
    wl = 10 ** (lw[idxw[keep]][:, None] + grid[None, :])
    wl = np.minimum(wl, loop.nyquist() * (1 - 1e-9))
    mag = spec.magnitude(*loop.parts(keep, wl))
    k, j = np.unravel_index(np.argmax(mag), mag.shape)
    return Worst(float(mag[k, j]), float(wl[k, j]), int(keep[k]))


def verify_frequency(pset: PlantSet, G, F, w=None, Ts=None, mode=None, label="",
                     chunk: int = 8192, specs=sp.SPECS, progress=None) -> Verification:
    """Frequency-domain verification of (G, F) over ``pset`` (see module docstring).

    Parameters
    ----------
    pset : PlantSet
        The uncertainty set.
    G, F : CornerTF, control.TransferFunction or (num, den)
        Controller [V/m] and prefilter (continuous).
    w : array_like, optional
        Scan frequencies [rad/s] (default ``W_DEFAULT``; cut at the Nyquist frequency).
    Ts : float, optional
        Sample time [s]; given with ``mode`` None it means the sampled-data loop ('zoh').
    mode : str, optional
        'continuous', 'zoh' or 'tustin' (see ``Loop``).
    label : str
        Name of the result in reports.
    chunk : int
        Members per batch.
    specs : tuple of Spec
        The specs checked (``controllers.specs.SPECS``); spread and envelope specs use
        their continuous upper and lower models.
    progress : callable, optional
        Called with the fraction (0..1] of the work just done, for progress bars.

    Returns
    -------
    Verification
    """
    t0 = time.perf_counter()
    tick = progress or (lambda frac: None)
    mode = mode or ("zoh" if Ts else "continuous")
    loop = Loop(pset, G, F, Ts, mode)
    w = np.asarray(W_DEFAULT if w is None else w, dtype=float)
    w = w[w < loop.nyquist()]
    peaks = sp.by_kind("peak", specs)
    ranged = sp.by_kind("spread", specs) + sp.by_kind("envelope", specs)
    stats, arg, per_member = _scan(loop, w, len(pset), peaks, ranged, chunk, tick)
    worst = {spec.name: _refine_peak(loop, w, per_member[spec.name], spec) for spec in peaks}
    bands = {}
    curves = dict(stats)
    for spec in ranged:
        _ranged_checks(spec, loop, pset, w, stats, arg, curves, bands, worst)
    stab = loop.stability()
    n_bad = loop.n_unstable() if stab.value >= (0.0 if mode == "continuous" else 1.0) else 0
    stab.where = pset.describe(stab.member)
    for wc in worst.values():
        wc.where = pset.describe(wc.member)
    tick(0.2)
    return Verification(
        label=label, n=len(pset), mode=mode, Ts=Ts, w=w, stable=n_bad == 0, n_unstable=n_bad,
        worst_pole=stab, worst=worst, bands=bands, curves=curves, specs=tuple(specs),
        seconds=time.perf_counter() - t0)


def _scan(loop, w, n, peaks, ranged, chunk, tick):
    """The members in batches of ``chunk``: the extreme dB value over the set at each
    frequency and which member holds it (``stats``, ``arg``; peak specs by name, spread
    and envelope specs as ``<name>_max`` and ``<name>_min``), and each member's peak
    magnitude and its frequency index per peak spec (``per_member``)."""
    stats = {}
    for spec in peaks:
        stats[spec.name] = np.full(w.size, -np.inf)
    for spec in ranged:
        stats[spec.name + "_max"] = np.full(w.size, -np.inf)
        stats[spec.name + "_min"] = np.full(w.size, np.inf)
    arg = {k: np.zeros(w.size, dtype=np.int64) for k in stats}
    per_member = {spec.name: (np.empty(n), np.empty(n, dtype=np.int64)) for spec in peaks}
    n_chunks = max(1, -(-n // chunk))
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        parts = loop.parts(rows, w)
        curves = []
        for spec in peaks:
            a = spec.magnitude(*parts)
            per_member[spec.name][0][rows] = a.max(axis=1)
            per_member[spec.name][1][rows] = a.argmax(axis=1)
            curves.append((spec.name, db(a), np.greater))
        for spec in ranged:
            d = db(spec.response(*parts))
            curves += [(spec.name + "_max", d, np.greater), (spec.name + "_min", d, np.less)]
        for key, arr, better in curves:
            red = arr.argmax(axis=0) if better is np.greater else arr.argmin(axis=0)
            v = arr[red, np.arange(w.size)]
            upd = better(v, stats[key])
            stats[key][upd] = v[upd]
            arg[key][upd] = red[upd] + start
        tick(0.8 / n_chunks)
    return stats, arg, per_member


def _ranged_checks(spec, loop, pset, w, stats, arg, curves, bands, worst) -> None:
    """A spread or envelope spec's excess curves, violated bands and worst cases, added
    to ``curves``, ``bands`` and ``worst`` (a spread spec under its name, an envelope
    spec as ``<name>:above`` and ``<name>:below``)."""
    curves[spec.name + "_upper"] = up = db(spec.upper(1j * w))
    curves[spec.name + "_lower"] = lo_ = db(spec.lower(1j * w))
    if spec.kind == "spread":
        excess = (stats[spec.name + "_max"] - stats[spec.name + "_min"]) - (up - lo_)
        curves[spec.name] = excess
        bands[spec.name] = []
        for lo, hi in _bands(w, excess):
            sel = (w >= lo) & (w <= hi)
            i = int(np.flatnonzero(sel)[np.argmax(excess[sel])])
            bands[spec.name].append(Band(lo, hi, Worst(float(excess[i]), float(w[i]),
                                                       int(arg[spec.name + "_max"][i]))))
        checks = [(spec.name, excess, spec.name + "_max")]
    else:
        checks = []
        for side, excess, key in (("above", stats[spec.name + "_max"] - up, "_max"),
                                  ("below", lo_ - stats[spec.name + "_min"], "_min")):
            name = f"{spec.name}:{side}"
            curves[name] = excess
            bands[name] = []
            for lo, hi in _bands(w, excess):
                wc, lo, hi = _refine_band(loop, w, lo, hi, spec, side)
                wc.where = pset.describe(wc.member)
                bands[name].append(Band(lo, hi, wc))
            checks.append((name, excess, spec.name + key))
    for name, excess, key in checks:
        if bands[name]:
            worst[name] = max((b.worst for b in bands[name]), key=lambda x: x.value)
        else:
            i = int(np.argmax(excess))
            worst[name] = Worst(float(excess[i]), float(w[i]), int(arg[key][i]))


# -- time domain -------------------------------------------------------------------
@dataclass
class TimeCheck:
    """Unit-step responses of F T against the T_L/T_U envelope.

    Parameters
    ----------
    t : ndarray
        Times [s].
    envelope : tuple of two ndarray
        (lower, upper) envelope over t (fraction of the step).
    y_min, y_max : ndarray
        Pointwise min and max of the responses over the set.
    excess : ndarray, shape (n,)
        Largest distance of each member's response outside the envelope (fraction).
    worst : Worst
        The worst member; value: excess (fraction of the step), w: its time [s].
    n_outside : int
        Members with an excess above ``tol``.
    tol : float
        Tolerance (fraction of the step).
    """

    t: np.ndarray
    envelope: tuple[np.ndarray, np.ndarray]   # (lo, hi) over t
    y_min: np.ndarray                         # pointwise min over the set
    y_max: np.ndarray
    excess: np.ndarray                        # (n,) max distance outside the envelope
    worst: Worst                              # value: excess / step; w holds the time [s]
    n_outside: int
    tol: float


def closed_loop_tf_rows(pset: PlantSet, G, F):
    """Closed-loop transfer functions F G P / (1 + G P) of every member.

    Parameters
    ----------
    pset : PlantSet
        The plants [m/V].
    G, F : CornerTF, control.TransferFunction or (num, den)
        Controller [V/m] and prefilter.

    Returns
    -------
    num, den : ndarray
        Rows of coefficients (one member each), highest power of s first; the
        transfer functions are dimensionless (y/r).
    """
    num_P, den_P = pset.coefficients()
    gn, gd = as_tf(G)
    fn, fd = as_tf(F)
    num = bl.polymul_rows(bl.polymul_rows(num_P, gn), fn)
    den = bl.polymul_rows(bl.polyadd_rows(bl.polymul_rows(den_P, gd),
                                          bl.polymul_rows(num_P, gn)), fd)
    return num, den


def verify_time(pset: PlantSet, G, F, t_end: float = 15.0, dt: float = 0.005,
                tol: float = 1e-3, chunk: int = 4096, spec: sp.Spec | None = None) -> TimeCheck:
    """Step responses of the set against the envelope of the lower and upper model's.

    Parameters
    ----------
    pset : PlantSet
        The plants.
    G, F : CornerTF, control.TransferFunction or (num, den)
        Controller [V/m] and prefilter.
    t_end, dt : float
        Length and step of the time grid [s].
    tol : float
        Excess (fraction of the step) above which a member counts as outside.
    chunk : int
        Members per batch.
    spec : Spec, optional
        The envelope spec whose ``lower``/``upper`` give the envelope (default: the
        registry's first envelope spec, Eq 25); the envelope is the pointwise min/max
        of the two models' step responses.

    Returns
    -------
    TimeCheck
    """
    spec = spec or sp.by_kind("envelope")[0]
    t = np.arange(0.0, t_end + dt / 2, dt)
    bounds = np.vstack([bl.step_rows(np.array([c.num()]), np.array([c.den()]), t)
                        for c in (spec.lower, spec.upper)])
    lo, hi = bounds.min(axis=0), bounds.max(axis=0)
    num, den = closed_loop_tf_rows(pset, G, F)
    n = len(pset)
    excess = np.empty(n)
    ymin, ymax = np.full(t.size, np.inf), np.full(t.size, -np.inf)
    wt = np.zeros(n)
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        y = bl.step_rows(num[rows], den[rows], t)
        e = np.maximum(y - hi, lo - y)
        excess[rows] = e.max(axis=1)
        wt[rows] = t[e.argmax(axis=1)]
        ymin = np.minimum(ymin, y.min(axis=0))
        ymax = np.maximum(ymax, y.max(axis=0))
    i = int(np.argmax(excess))
    return TimeCheck(t, (lo, hi), ymin, ymax, excess,
                     Worst(float(excess[i]), float(wt[i]), i, pset.describe(i)),
                     int(np.sum(excess > tol)), tol)


# -- report and CLI ----------------------------------------------------------------
def _fmt_bands(bands):
    if not bands:
        return "none"
    return "; ".join(f"{b.worst.value:.2f} dB at {b.worst.w:.3g} rad/s (band {b.lo:.3g}-{b.hi:.3g})"
                     for b in bands)


def check_rows(specs=sp.SPECS):
    """The report's rows of spec checks, one or two per spec.

    Parameters
    ----------
    specs : tuple of Spec
        The registry.

    Returns
    -------
    list of (str, str, callable)
        (row title, check key of ``Verification.worst``/``bands``, formatter of a
        Verification).
    """
    rows = []
    for spec in specs:
        if spec.kind == "peak":
            def fmt(r, key=spec.name):
                wc = r.worst[key]
                return f"{wc.value:.4f} ({20 * np.log10(wc.value):.2f} dB) at {wc.w:.3g} rad/s"
            rows.append((f"{spec.label} ({spec.equation}, spec {spec.limit:g})", spec.name, fmt))
        elif spec.kind == "envelope":
            for side, model in zip(("below", "above"), spec.models):
                key = f"{spec.name}:{side}"
                rows.append((f"{spec.symbol} {side} {model} ({spec.equation})", key,
                             lambda r, key=key: _fmt_bands(r.bands[key])))
        else:
            rows.append((f"{spec.equation} {spec.label} exceeded", spec.name,
                         lambda r, key=spec.name: _fmt_bands(r.bands[key]) if r.bands[key]
                         else f"holds (margin {-r.worst[key].value:.2f} dB)"))
    return rows


def table(results: list[Verification]) -> str:
    """Markdown table of specs and worst cases, one column per verification.

    Parameters
    ----------
    results : list of Verification
        Verifications over the same specs.

    Returns
    -------
    str
        The table (Markdown).
    """
    head = "| check | " + " | ".join(r.label for r in results) + " |"
    rows = [head, "|---" * (len(results) + 1) + "|"]

    def row(name, f):
        rows.append(f"| {name} | " + " | ".join(f(r) for r in results) + " |")
    row("plants", lambda r: f"{r.n}")
    row("loop", lambda r: r.mode + (f", Ts = {r.Ts:g} s" if r.Ts else ""))
    row("closed loop stable (poles)", lambda r: ("all" if r.stable else f"{r.n_unstable} unstable")
        + (f"; max Re p = {r.worst_pole.value:.3g}" if r.mode == "continuous"
           else f"; max abs z = {r.worst_pole.value:.6f}"))
    for title, _, fmt in check_rows(results[0].specs if results else sp.SPECS):
        row(title, fmt)
    if any(r.time for r in results):
        row("step outside T_L/T_U envelope", lambda r: "-" if r.time is None else
            f"{r.time.n_outside} of {r.time.excess.size} (tol {r.time.tol:g}); worst "
            f"{100 * r.time.worst.value:.2f} % at t = {r.time.worst.w:.2f} s")
    row("run time [s]", lambda r: f"{r.seconds:.1f}")
    return "\n".join(rows)


def worst_cases(results: list[Verification]) -> str:
    """Markdown list of the worst-case member of every check.

    Parameters
    ----------
    results : list of Verification
        The verifications.

    Returns
    -------
    str
        One bullet per check and result (Markdown).
    """
    out = []
    for r in results:
        out.append(f"**{r.label}**\n")
        for title, key, _ in check_rows(r.specs):
            out.append(f"- {title}: {r.worst[key].where}")
        if r.time is not None:
            out.append(f"- step, worst: {r.time.worst.where}")
        out.append("")
    return "\n".join(out)


def progress_bar(total: float, quiet: bool = False, desc: str = ""):
    """A tqdm progress bar with an ETA on stderr, silent off a terminal or when quiet.

    Parameters
    ----------
    total : float
        Units of work (fractions allowed in ``update``).
    quiet : bool
        Never draw.
    desc : str
        Initial description.

    Returns
    -------
    tqdm.tqdm
        The bar (use ``update``, ``set_description``, ``close``).
    """
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=quiet or not sys.stderr.isatty(), file=sys.stderr,
                unit="task", leave=False,
                bar_format="{desc}{percentage:3.0f}%|{bar}| {elapsed}<{remaining}")


def run(design: str, Ts=None, levels: int = 3, out="build/qft", figures: bool = True,
        time_domain: bool = True, quiet: bool = True, specs=sp.SPECS) -> str:
    """Verify a design, write ``report.md`` (and PNGs) under ``out``; return the report.

    Parameters
    ----------
    design : str
        A name of ``controllers.designs.REGISTRY`` (case-insensitive).
    Ts : float, optional
        Also verify sampled at Ts [s] (ZOH plant and Tustin emulation).
    levels : int
        Grid levels per Table 1 parameter (1-5).
    out : path-like
        Output folder (created).
    figures : bool
        Write the PNG figures (templates, bounds, closed loop, steps, gain ratio).
    time_domain : bool
        Also check step responses over the vertex set.
    quiet : bool
        No progress bar (it is drawn only on a terminal anyway).
    specs : tuple of Spec
        The specs checked and reported.

    Returns
    -------
    str
        The report (Markdown).

    Examples
    --------
    G_N on the 1-level grid, frequency domain only:

    >>> import tempfile
    >>> from controllers.verify import run
    >>> with tempfile.TemporaryDirectory() as d:
    ...     report = run("N", levels=1, out=d, figures=False, time_domain=False)
    >>> print(report.splitlines()[0])
    # QFT verification: design N
    >>> print(next(line for line in report.splitlines() if line.startswith("| closed loop stable")))
    | closed loop stable (poles) | all; max Re p = -0.859 | all; max Re p = -0.859 |
    """
    from pathlib import Path

    from .uncertainty import design_set, leakage_levels, vertices

    d = designs.design(design)
    G, F = d.G, d.F
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tsets = [(None, None)] + ([(Ts, "zoh"), (Ts, "tustin")] if Ts else [])
    total = len(d.sets) * (len(tsets) + (1 if time_domain else 0) + (2 if figures else 0)) + \
        (1 if figures else 0)
    bar = progress_bar(total, quiet, f"verify {d.name}")
    results = []
    try:
        for set_name, label in d.sets:
            pset = design_set(set_name, levels)
            for ts, mode in tsets:
                lab = label + ("" if ts is None else f", {mode} {ts * 1e3:g} ms")
                bar.set_description(f"{lab}: frequency ({len(pset)} plants)")
                r = verify_frequency(pset, G, F, Ts=ts, mode=mode, label=lab, specs=specs,
                                     progress=bar.update)
                if ts is None and time_domain:
                    bar.set_description(f"{lab}: step responses")
                    t0 = time.perf_counter()
                    K = (0.0,) if set_name == "N" else (0.0, leakage_levels(2)[1])
                    r.time = verify_time(vertices(K), G, F)
                    r.seconds += time.perf_counter() - t0
                    bar.update(1)
                results.append(r)
        lines = [f"# QFT verification: design {d.name}", "",
                 f"Sets: {levels}-level Table 1 grid, all four quadrants (P1-P4, `ratio` "
                 "linearization); leakage sets have 5 K_i levels 0..2.4e-11 m3/(s Pa). "
                 "Step responses: vertex grid (K_i 0 and 2.4e-11 for leakage sets), unit step, "
                 "envelope of the T_L/T_U responses.", "", table(results), "",
                 "## Worst-case members", "", worst_cases(results)]
        if figures:
            lines += _figures(d, results, levels, out, bar, specs)
    finally:
        bar.close()
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    return text


def _figures(d, results, levels, out, bar, specs) -> list[str]:
    """Write the design's figures; return the report lines that show them."""
    from . import bounds as bd
    from . import plots
    from . import templates as tp
    from .uncertainty import design_set, nominal

    G = d.G
    lines, figs = [], []
    w_d = np.asarray(tp.W_DESIGN)
    nom = tp.compute(nominal(), w_d)
    gph, gmag = tp.nichols(*as_tf(G), w_d)
    wf = np.logspace(-1, np.log10(300), 400)
    nf = tp.compute(nominal(), wf)
    gf = tp.nichols(*as_tf(G), wf)
    for set_name, label in d.sets:
        bar.set_description(f"{label}: templates and bounds")
        tmpl = tp.compute(design_set(set_name, levels), w_d)
        tag = set_name.lower()
        figs.append(plots.templates(tmpl, out / f"templates_{tag}.png",
                                    f"Templates, {label.split(',', 1)[-1].strip()} (Fig 4)"))
        b = bd.compute(tmpl, nom, specs=specs)
        bar.update(1)
        L0 = (nom.phase[0] + gph, nom.mag[0] + gmag)
        figs.append(plots.bounds(b, L0, out / f"bounds_{tag}.png",
                                 f"QFT bounds and L0 = G P0, {label} (Fig 5)",
                                 loop=(nf.phase[0] + gf[0], nf.mag[0] + gf[1])))
        lines.append(f"Bound margins of L0 at the design frequencies ({label}; dB, > 0 met):\n")
        lines.append("| w [rad/s] | " + " | ".join(f"{w:g}" for w in w_d) + " |")
        lines.append("|---" * (w_d.size + 1) + "|")
        for name in b.pieces:
            m = [float(b.margin(j, L0[0][j], L0[1][j])[name][0]) for j in range(w_d.size)]
            lines.append(f"| {name} | " + " | ".join("-" if not np.isfinite(v) else f"{v:.1f}"
                                                     for v in m) + " |")
        lines.append("")
        bar.update(1)
    bar.set_description("figures")
    figs.append(plots.gain_ratio(out / "gain_ratio.png"))  # Fig 6, G_FTC against G_N
    if d.compare_to and (d.name, d.compare_to) != ("FTC", "N"):  # a comparison Fig 6 lacks
        other = designs.design(d.compare_to)
        figs.append(plots.gain_ratio(out / f"gain_ratio_{d.name.lower()}.png", G, other.G,
                                     f"abs(G_{d.name}/G_{other.name})"))
    for r, (set_name, _) in zip([r for r in results if r.mode == "continuous"], d.sets):
        tag = set_name.lower()
        figs.append(plots.closed_loop(r, out / f"closed_loop_{tag}.png", r.label))
        if r.time is not None:
            figs.append(plots.steps(r.time, out / f"steps_{tag}.png", r.label))
    bar.update(1)
    ratio = {wv: 20 * np.log10(abs(designs.G_FTC(1j * wv) / designs.G_N(1j * wv)))
             for wv in (1.0, 10.0)}
    lines += ["", f"abs(G_FTC/G_N) = {ratio[1.0]:.2f} dB at 1 rad/s, {ratio[10.0]:.2f} dB at "
              "10 rad/s (Fig 6).", "", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figs]
    return lines


EPILOG = """examples:
  python -m controllers.verify --design FTC                 continuous, 3-level grid
  python -m controllers.verify --design ftc --ts 0.001      also ZOH and Tustin at 1 ms
  python -m controllers.verify --design LS --grid 2 --no-figures --out /tmp/ls
  python -m controllers.verify --design N --quiet           no progress bar

The report (report.md) and the figures go to build/qft_<design>/ unless --out is given.
Designs: {designs}."""


def main(argv=None) -> int:
    """Command line of ``python -m controllers.verify`` (see ``--help``).

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 done, 2 bad input.
    """
    ap = CommandParser(
        prog="python -m controllers.verify",
        description="Verify a QFT design over the Table 1 uncertainty set: closed-loop "
                    "poles, every spec of controllers.specs, step responses; writes a "
                    "Markdown report and figures.",
        epilog=EPILOG.format(designs=", ".join(f"{k} ({v.description})"
                                               for k, v in designs.REGISTRY.items())),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--design", default="FTC",
                    help=f"design name, case-insensitive: {', '.join(designs.REGISTRY)} "
                         "(default FTC)")
    ap.add_argument("--ts", type=float, default=None, metavar="SECONDS",
                    help="also verify sampled at this sample time [s]")
    ap.add_argument("--grid", type=int, default=3, metavar="LEVELS",
                    help="levels per Table 1 parameter, 1-5 (default 3)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="output folder (default build/qft_<design>)")
    ap.add_argument("--no-figures", action="store_true", help="write the report only")
    ap.add_argument("--quiet", action="store_true",
                    help="no progress bar and no report on stdout (only the final line)")
    a = ap.parse_args(argv)
    try:
        try:
            d = designs.design(a.design)
        except ValueError as e:
            raise ValueError(f"--design: {e}") from None
        if a.ts is not None and not (a.ts > 0 and np.isfinite(a.ts)):
            raise ValueError(f"--ts must be a sample time > 0 s, got {a.ts!r}")
        if not 1 <= a.grid <= 5:
            raise ValueError(f"--grid must be 1-5 levels, got {a.grid!r}")
        out = a.out or f"build/qft_{d.name}"
        t0 = time.perf_counter()
        text = run(d.name, a.ts, a.grid, out, not a.no_figures, quiet=a.quiet)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not a.quiet:
        print(text)
    print(f"wrote {out}/report.md in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
