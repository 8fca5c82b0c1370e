"""Verification of a two-degree-of-freedom QFT design over an uncertainty set.

For every member P of a :class:`~controllers.uncertainty.PlantSet` and the loop
L = G P (u = G (F r - y)):

- closed-loop stability from the poles (roots of den_G den_P + num_G num_P), not
  from margins; sampled-data: eigenvalues of the ZOH plant with the Tustin
  controller at Ts;
- max |T| = max |L/(1+L)| (Eq 26, spec 1.6) and max |S| = max |1/(1+L)| (Eq 27,
  spec 1.8), each with its worst frequency and member (peaks refined on a fine local
  grid, so the figures do not depend on the scan grid);
- tracking |T_L| <= |F T| <= |T_U| (Eq 25) and the spread form Eq 30, with the
  frequency bands where they fail and by how much (dB);
- the time domain: unit-step responses of F T against the envelope of the T_L and
  T_U step responses.

CLI (Markdown report and PNG figures)::

    python -m controllers.verify --design FTC|N [--ts 0.001] [--grid 3] [--out DIR]

Frequencies in rad/s, magnitudes as ratios or dB as named.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from . import batchlti as bl
from . import designs
from .discrete import tustin
from .uncertainty import PlantSet

#: Default analysis grid [rad/s].
W_DEFAULT = np.logspace(-2, 3, 301)
#: Below this excess [dB] a tracking bound counts as met (round-off).
DB_TOL = 1e-3


def as_tf(sys_) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) float arrays of a CornerTF, python-control TF or (num, den) pair."""
    if hasattr(sys_, "num") and callable(sys_.num):
        return np.asarray(sys_.num(), float), np.asarray(sys_.den(), float)
    if hasattr(sys_, "num") and hasattr(sys_, "den"):  # python-control
        return (np.asarray(sys_.num[0][0], float), np.asarray(sys_.den[0][0], float))
    num, den = sys_
    return np.asarray(num, float), np.asarray(den, float)


def db(x):
    return 20.0 * np.log10(np.abs(x))


@dataclass
class Worst:
    """A worst case: value (ratio or dB as named), frequency [rad/s], member index."""

    value: float
    w: float = float("nan")
    member: int = -1
    where: str = ""


@dataclass
class Loop:
    """Evaluates L = G P and F for a set, continuously or sampled at ``Ts``.

    ``mode``: 'continuous'; 'zoh' (sampled-data: ZOH plant, Tustin G and F at Ts,
    responses on z = exp(j w Ts) below the Nyquist frequency); 'tustin' (Tustin G
    and F with the continuous plant, the emulation view).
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
        return np.inf if self.mode == "continuous" else np.pi / self.Ts

    def responses(self, rows, w):
        """(L, F) at w for members ``rows`` (slice or index array); w (m,) or (k, m)."""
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
        return G * P, np.broadcast_to(F, (P.shape[0], w.shape[-1]))

    # -- stability ----------------------------------------------------------------
    def poles(self, rows=slice(None)) -> np.ndarray:
        """Closed-loop poles (continuous: s-plane; zoh: z-plane), (k, d), nan padded.

        'tustin' has no exact sampled loop (continuous plant): its poles are those of
        the 'zoh' loop.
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
        """Worst pole: max real part (continuous) or max |z| (sampled), with member."""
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
        count = 0
        for start in range(0, len(self.pset), chunk):
            rows = slice(start, min(start + chunk, len(self.pset)))
            p = self.poles(rows)
            v = np.nanmax(p.real if self.mode == "continuous" else np.abs(p), axis=1)
            count += int(np.sum(v >= (0.0 if self.mode == "continuous" else 1.0)))
        return count


@dataclass
class Verification:
    """Result of :func:`verify_frequency` (and optionally :func:`verify_time`)."""

    label: str
    n: int
    mode: str
    Ts: float | None
    w: np.ndarray
    stable: bool
    n_unstable: int
    worst_pole: Worst
    T: Worst
    S: Worst
    above_TU: Worst          # max over w of dB|FT| - dB|T_U| (> 0: violated)
    below_TL: Worst          # max over w of dB|T_L| - dB|FT|
    spread: Worst            # max over w of (spread of dB|T|) - dB|T_U/T_L| (Eq 30)
    bands: dict = field(default_factory=dict)   # name -> list of (w_lo, w_hi)
    curves: dict = field(default_factory=dict)  # name -> array over w (dB)
    time: TimeCheck | None = None
    seconds: float = 0.0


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
    """A frequency band [lo, hi] rad/s where a tracking check fails, and its worst case."""

    lo: float
    hi: float
    worst: Worst


def _tracking_excess(loop: Loop, rows, w, name):
    """dB|F T| - dB|T_U| ('above_TU') or dB|T_L| - dB|F T| ('below_TL') at w (k, m)."""
    L, Fv = loop.responses(rows, w)
    dFT = db(L / (1 + L)) + db(Fv)
    if name == "above_TU":
        return dFT - db(designs.T_U(1j * w))
    return db(designs.T_L(1j * w)) - dFT


def _refine_band(loop: Loop, w, lo, hi, name, top: int = 4096, chunk: int = 8192):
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
        e = _tracking_excess(loop, rows, wb, name)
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
    e = _tracking_excess(loop, keep, wl, name)
    k, j = np.unravel_index(np.argmax(e), e.shape)
    return Worst(float(e[k, j]), float(wl[k, j]), int(keep[k])), lo, hi


def _refine_peak(loop: Loop, w, per_member, which: str, top: int = 64):
    """Refine max over w of |T| or |S| for the members closest to the coarse maximum."""
    vals, idxw = per_member
    order = np.argsort(-vals, kind="stable")[:top]
    keep = order[vals[order] >= 0.97 * vals[order[0]]]
    lw = np.log10(w)
    step = lw[1] - lw[0]
    grid = np.linspace(-1.5 * step, 1.5 * step, 301)
    wl = 10 ** (lw[idxw[keep]][:, None] + grid[None, :])
    wl = np.minimum(wl, loop.nyquist() * (1 - 1e-9))
    L, _ = loop.responses(keep, wl)
    mag = np.abs(L / (1 + L)) if which == "T" else np.abs(1 / (1 + L))
    k, j = np.unravel_index(np.argmax(mag), mag.shape)
    return Worst(float(mag[k, j]), float(wl[k, j]), int(keep[k]))


def verify_frequency(pset: PlantSet, G, F, w=None, Ts=None, mode=None, label="",
                     chunk: int = 8192) -> Verification:
    """Frequency-domain verification of (G, F) over ``pset`` (see module docstring).

    ``Ts`` given and ``mode`` None means the sampled-data loop ('zoh'). The
    tracking and Eq 30 checks use |T_U|, |T_L| of the continuous bounds (Eq 25).
    """
    t0 = time.perf_counter()
    mode = mode or ("zoh" if Ts else "continuous")
    loop = Loop(pset, G, F, Ts, mode)
    w = np.asarray(W_DEFAULT if w is None else w, dtype=float)
    w = w[w < loop.nyquist()]
    n = len(pset)
    tu, tl = db(designs.T_U(1j * w)), db(designs.T_L(1j * w))
    stats = {
        "T_max": np.full(w.size, -np.inf), "T_min": np.full(w.size, np.inf),
        "FT_max": np.full(w.size, -np.inf), "FT_min": np.full(w.size, np.inf),
        "S_max": np.full(w.size, -np.inf),
    }
    arg = {k: np.zeros(w.size, dtype=np.int64) for k in stats}
    peakT = (np.empty(n), np.empty(n, dtype=np.int64))
    peakS = (np.empty(n), np.empty(n, dtype=np.int64))
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        L, Fv = loop.responses(rows, w)
        T = L / (1 + L)
        aT = np.abs(T)
        aS = np.abs(1 / (1 + L))
        peakT[0][rows], peakT[1][rows] = aT.max(axis=1), aT.argmax(axis=1)
        peakS[0][rows], peakS[1][rows] = aS.max(axis=1), aS.argmax(axis=1)
        dT = db(aT)
        dFT = dT + db(Fv)
        for key, arr, better in (("T_max", dT, np.greater), ("T_min", dT, np.less),
                                 ("FT_max", dFT, np.greater), ("FT_min", dFT, np.less),
                                 ("S_max", db(aS), np.greater)):
            red = arr.argmax(axis=0) if better is np.greater else arr.argmin(axis=0)
            v = arr[red, np.arange(w.size)]
            upd = better(v, stats[key])
            stats[key][upd] = v[upd]
            arg[key][upd] = red[upd] + start
    T_w = _refine_peak(loop, w, peakT, "T")
    S_w = _refine_peak(loop, w, peakS, "S")

    above = stats["FT_max"] - tu
    below = tl - stats["FT_min"]
    spread = (stats["T_max"] - stats["T_min"]) - (tu - tl)

    def worst_of(excess, key):
        i = int(np.argmax(excess))
        return Worst(float(excess[i]), float(w[i]), int(arg[key][i]))

    bands = {"above_TU": [], "below_TL": [], "spread": []}
    for name, excess, key in (("above_TU", above, "FT_max"), ("below_TL", below, "FT_min")):
        for lo, hi in _bands(w, excess):
            wc, lo, hi = _refine_band(loop, w, lo, hi, name)
            wc.where = pset.describe(wc.member)
            bands[name].append(Band(lo, hi, wc))
    for lo, hi in _bands(w, spread):
        sel = (w >= lo) & (w <= hi)
        i = int(np.flatnonzero(sel)[np.argmax(spread[sel])])
        bands["spread"].append(Band(lo, hi, Worst(float(spread[i]), float(w[i]),
                                                  int(arg["T_max"][i]))))

    def overall(name, excess, key):
        if bands[name]:
            return max((b.worst for b in bands[name]), key=lambda x: x.value)
        return worst_of(excess, key)

    stab = loop.stability()
    n_bad = loop.n_unstable() if stab.value >= (0.0 if mode == "continuous" else 1.0) else 0
    for wc in (T_w, S_w, stab):
        wc.where = pset.describe(wc.member)
    out = Verification(
        label=label, n=n, mode=mode, Ts=Ts, w=w, stable=n_bad == 0, n_unstable=n_bad,
        worst_pole=stab, T=T_w, S=S_w,
        above_TU=overall("above_TU", above, "FT_max"),
        below_TL=overall("below_TL", below, "FT_min"),
        spread=overall("spread", spread, "T_max"), bands=bands,
        curves={"T_U": tu, "T_L": tl, **{k: v for k, v in stats.items()},
                "above_TU": above, "below_TL": below, "spread": spread},
    )
    for wc in (out.above_TU, out.below_TL, out.spread):
        wc.where = pset.describe(wc.member)
    out.seconds = time.perf_counter() - t0
    return out


# -- time domain -------------------------------------------------------------------
@dataclass
class TimeCheck:
    """Unit-step responses of F T against the T_L/T_U envelope."""

    t: np.ndarray
    envelope: tuple[np.ndarray, np.ndarray]   # (lo, hi) over t
    y_min: np.ndarray                         # pointwise min over the set
    y_max: np.ndarray
    excess: np.ndarray                        # (n,) max distance outside the envelope
    worst: Worst                              # value: excess / step; w holds the time [s]
    n_outside: int
    tol: float


def closed_loop_tf_rows(pset: PlantSet, G, F):
    """(num, den) rows of F G P / (1 + G P) for every member."""
    num_P, den_P = pset.coefficients()
    gn, gd = as_tf(G)
    fn, fd = as_tf(F)
    num = bl.polymul_rows(bl.polymul_rows(num_P, gn), fn)
    den = bl.polymul_rows(bl.polyadd_rows(bl.polymul_rows(den_P, gd),
                                          bl.polymul_rows(num_P, gn)), fd)
    return num, den


def verify_time(pset: PlantSet, G, F, t_end: float = 15.0, dt: float = 0.005,
                tol: float = 1e-3, chunk: int = 4096) -> TimeCheck:
    """Step responses of the set against the envelope of the T_L and T_U responses.

    ``tol`` is the excess (fraction of the step) above which a member counts as
    outside; the envelope is the pointwise min/max of the two bound responses.
    """
    t = np.arange(0.0, t_end + dt / 2, dt)
    bounds = np.vstack([bl.step_rows(np.array([c.num()]), np.array([c.den()]), t)
                        for c in (designs.T_L, designs.T_U)])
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


def table(results: list[Verification]) -> str:
    """Markdown table of specs and worst cases, one column per verification."""
    head = "| check | " + " | ".join(r.label for r in results) + " |"
    rows = [head, "|---" * (len(results) + 1) + "|"]

    def row(name, f):
        rows.append(f"| {name} | " + " | ".join(f(r) for r in results) + " |")
    row("plants", lambda r: f"{r.n}")
    row("loop", lambda r: r.mode + (f", Ts = {r.Ts:g} s" if r.Ts else ""))
    row("closed loop stable (poles)", lambda r: ("all" if r.stable else f"{r.n_unstable} unstable")
        + (f"; max Re p = {r.worst_pole.value:.3g}" if r.mode == "continuous"
           else f"; max abs z = {r.worst_pole.value:.6f}"))
    row(f"max abs T (spec {designs.STABILITY_SPEC})",
        lambda r: f"{r.T.value:.4f} ({20 * np.log10(r.T.value):.2f} dB) at {r.T.w:.3g} rad/s")
    row(f"max abs S (spec {designs.SENSITIVITY_SPEC})",
        lambda r: f"{r.S.value:.4f} ({20 * np.log10(r.S.value):.2f} dB) at {r.S.w:.3g} rad/s")
    row("F T below T_L", lambda r: _fmt_bands(r.bands["below_TL"]))
    row("F T above T_U", lambda r: _fmt_bands(r.bands["above_TU"]))
    row("Eq 30 spread exceeded", lambda r: _fmt_bands(r.bands["spread"]) if r.bands["spread"]
        else f"holds (margin {-r.spread.value:.2f} dB)")
    if any(r.time for r in results):
        row("step outside T_L/T_U envelope", lambda r: "-" if r.time is None else
            f"{r.time.n_outside} of {r.time.excess.size} (tol {r.time.tol:g}); worst "
            f"{100 * r.time.worst.value:.2f} % at t = {r.time.worst.w:.2f} s")
    row("run time [s]", lambda r: f"{r.seconds:.1f}")
    return "\n".join(rows)


def worst_cases(results: list[Verification]) -> str:
    out = []
    for r in results:
        out.append(f"**{r.label}**\n")
        for name, wc in (("max abs T", r.T), ("max abs S", r.S),
                         ("below T_L", r.below_TL), ("above T_U", r.above_TU)):
            out.append(f"- {name}: {wc.where}")
        if r.time is not None:
            out.append(f"- step, worst: {r.time.worst.where}")
        out.append("")
    return "\n".join(out)


def _design(name: str):
    """(G, F, [(set name, label)]) of a CLI design name."""
    if name == "N":
        return designs.G_N, designs.F_N, [("N", "G_N, K_i = 0"), ("N_leak", "G_N with leakage")]
    if name == "FTC":
        return designs.G_FTC, designs.F_FTC, [("FTC", "G_FTC, K_i 0..2.4e-11")]
    if name == "LS":
        from .loopshape import load_result
        G, F = load_result()
        return G, F, [("FTC", "loop-shaped G, K_i 0..2.4e-11")]
    raise ValueError(f"--design must be N, FTC or LS, got {name!r}")


def run(design: str, Ts=None, levels: int = 3, out="build/qft", figures: bool = True,
        time_domain: bool = True) -> str:
    """Verify a design, write ``report.md`` (and PNGs) under ``out``; return the report."""
    from pathlib import Path

    from . import bounds as bd
    from . import plots
    from . import templates as tp
    from .uncertainty import design_set, leakage_levels, nominal, vertices

    G, F, sets = _design(design)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for set_name, label in sets:
        pset = design_set(set_name, levels)
        tsets = [(None, None)] + ([(Ts, "zoh"), (Ts, "tustin")] if Ts else [])
        for ts, mode in tsets:
            lab = label + ("" if ts is None else f", {mode} {ts * 1e3:g} ms")
            r = verify_frequency(pset, G, F, Ts=ts, mode=mode, label=lab)
            if ts is None and time_domain:
                t0 = time.perf_counter()
                K = (0.0,) if set_name == "N" else (0.0, leakage_levels(2)[1])
                r.time = verify_time(vertices(K), G, F)
                r.seconds += time.perf_counter() - t0
            results.append(r)
    lines = [f"# QFT verification: design {design}", "",
             f"Sets: {levels}-level Table 1 grid, all four quadrants (P1-P4, `ratio` "
             "linearization); leakage sets have 5 K_i levels 0..2.4e-11 m3/(s Pa). "
             "Step responses: vertex grid (K_i 0 and 2.4e-11 for leakage sets), unit step, "
             "envelope of the T_L/T_U responses.", "", table(results), "",
             "## Worst-case members", "", worst_cases(results)]
    if figures:
        figs = []
        w_d = np.asarray(tp.W_DESIGN)
        nom = tp.compute(nominal(), w_d)
        gph, gmag = tp.nichols(*as_tf(G), w_d)
        wf = np.logspace(-1, np.log10(300), 400)
        nf = tp.compute(nominal(), wf)
        gf = tp.nichols(*as_tf(G), wf)
        for set_name, label in sets:
            tmpl = tp.compute(design_set(set_name, levels), w_d)
            tag = set_name.lower()
            figs.append(plots.templates(tmpl, out / f"templates_{tag}.png",
                                        f"Templates, {label.split(',', 1)[-1].strip()} (Fig 4)"))
            b = bd.compute(tmpl, nom)
            L0 = (nom.phase[0] + gph, nom.mag[0] + gmag)
            figs.append(plots.bounds(b, L0, out / f"bounds_{tag}.png",
                                     f"QFT bounds and L0 = G P0, {label} (Fig 5)",
                                     loop=(nf.phase[0] + gf[0], nf.mag[0] + gf[1])))
            lines.append(f"Bound margins of L0 at the design frequencies ({label}; dB, > 0 met):\n")
            lines.append("| w [rad/s] | " + " | ".join(f"{w:g}" for w in w_d) + " |")
            lines.append("|---" * (w_d.size + 1) + "|")
            for spec in bd.SPECS:
                m = [float(b.margin(j, L0[0][j], L0[1][j])[spec][0]) for j in range(w_d.size)]
                lines.append(f"| {spec} | " + " | ".join("-" if not np.isfinite(v) else f"{v:.1f}"
                                                         for v in m) + " |")
            lines.append("")
        figs.append(plots.gain_ratio(out / "gain_ratio.png"))
        if design == "LS":
            figs.append(plots.gain_ratio(out / "gain_ratio_ls.png", G, designs.G_FTC,
                                         "|G_LS/G_FTC|"))
        for r, (set_name, _) in zip([r for r in results if r.mode == "continuous"], sets):
            if r.mode == "continuous":
                tag = set_name.lower()
                figs.append(plots.closed_loop(r, out / f"closed_loop_{tag}.png", r.label))
                if r.time is not None:
                    figs.append(plots.steps(r.time, out / f"steps_{tag}.png", r.label))
        ratio = {wv: 20 * np.log10(abs(designs.G_FTC(1j * wv) / designs.G_N(1j * wv)))
                 for wv in (1.0, 10.0)}
        lines += ["", f"|G_FTC/G_N| = {ratio[1.0]:.2f} dB at 1 rad/s, {ratio[10.0]:.2f} dB at "
                  "10 rad/s (Fig 6).", "", "## Figures", ""]
        lines += [f"![{p.stem}]({p.name})" for p in figs]
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controllers.verify",
                                 description="Verify a QFT design over the Table 1 set.")
    ap.add_argument("--design", default="FTC", help="N, FTC or LS (loop-shaped, see loopshape)")
    ap.add_argument("--ts", type=float, default=None, help="also verify sampled at Ts [s]")
    ap.add_argument("--grid", type=int, default=3, help="levels per parameter (default 3)")
    ap.add_argument("--out", default=None, help="output folder (default build/qft_<design>)")
    ap.add_argument("--no-figures", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.design not in ("N", "FTC", "LS"):
            raise ValueError(f"--design must be N, FTC or LS, got {a.design!r}")
        if a.ts is not None and not (a.ts > 0 and np.isfinite(a.ts)):
            raise ValueError(f"--ts must be a sample time > 0 s, got {a.ts!r}")
        if not 1 <= a.grid <= 5:
            raise ValueError(f"--grid must be 1-5 levels, got {a.grid!r}")
        t0 = time.perf_counter()
        text = run(a.design, a.ts, a.grid, a.out or f"build/qft_{a.design}", not a.no_figures)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text)
    print(f"wrote {a.out or f'build/qft_{a.design}'}/report.md in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
