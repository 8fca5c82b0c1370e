"""Figures of the QFT analysis: article Figs 4-6 and the closed-loop magnitudes against
the specs. Each function writes one PNG and returns its path; ``bounds_figure`` also
returns the figure object (for inspection and tests).

Figures are built with ``matplotlib.figure.Figure`` directly (no pyplot, no global
backend choice), so importing this module leaves the importer's matplotlib set-up
alone.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from . import designs
from . import specs as sp
from .bounds import Bounds
from .templates import Templates

__all__ = ["bounds", "bounds_figure", "closed_loop", "gain_ratio", "steps", "templates"]

#: Magnitude window [dB] of the bounds figure and its resolution.
BOUNDS_DB = (-60.0, 60.0, 0.1)


def _colors(n):
    """n colours that stay apart: tab10 up to 10, viridis beyond."""
    if n <= 10:
        return matplotlib.colormaps["tab10"](np.arange(n))
    return matplotlib.colormaps["viridis"](np.linspace(0.0, 0.9, n))


def templates(tmpl: Templates, path, title: str) -> Path:
    """Fig 4: the templates (hull outline and points) on the Nichols chart.

    Parameters
    ----------
    tmpl : Templates
        Templates (phase [deg], magnitude [dB]) at the design frequencies [rad/s].
    path : path-like
        PNG to write.
    title : str
        Figure title.

    Returns
    -------
    Path
        The PNG written.
    """
    fig = Figure(figsize=(7, 5))
    ax = fig.subplots()
    for j, c in zip(range(tmpl.w.size), _colors(tmpl.w.size)):
        h = tmpl.hull(j, densify=1)
        ax.scatter(tmpl.phase[::7, j], tmpl.mag[::7, j], s=1, color=c, alpha=0.3)
        if len(h) > 2:
            ax.fill(h[:, 0], h[:, 1], facecolor="none", edgecolor=c, lw=1.2,
                    label=f"{tmpl.w[j]:g} rad/s")
    ax.set_xlabel("phase [deg]")
    ax.set_ylabel("magnitude [dB]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    return _save(fig, path)


def _loop_window(phase, ref):
    """Unwrapped phase [deg] shifted by whole turns so that ``ref`` lies in [-360, 0)."""
    turns = np.floor(np.asarray(ref, float) / 360.0)
    return np.asarray(phase, float) - 360.0 * (turns + 1.0)


def bounds_figure(b: Bounds, L0: tuple[np.ndarray, np.ndarray], title: str,
                  loop=None) -> Figure:
    """Fig 5 as a figure object: the composite bound per design frequency and L0.

    For each design frequency one closed contour (its colour) encloses the (phase,
    magnitude) region of L0 that violates at least one spec (``Bounds.composite``, the
    union of every spec's bound, as the QFT toolbox draws it); L0 must lie outside it
    at that frequency (open bounds: above it). L0 = G P0 is drawn with its phase
    unwrapped (no wrap-around segments), the design frequencies marked in their colours.

    Parameters
    ----------
    b : Bounds
        The bounds.
    L0 : tuple of two arrays
        Phase [deg] and magnitude [dB] of L0 at the design frequencies ``b.w``.
    title : str
        Figure title.
    loop : tuple of two arrays, optional
        Phase [deg] (continuous in frequency) and magnitude [dB] of L0 on a fine grid.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(9.5, 6))
    ax = fig.subplots()
    lo, hi, step = BOUNDS_DB
    mag = np.arange(lo, hi + step / 2, step)
    colors = _colors(b.w.size)
    handles = []
    for j, c in zip(range(b.w.size), colors):
        dist = b.composite(j, mag)
        if (dist < 0).any():
            # zero contour of the signed distance, interpolated between grid phases
            ax.contour(b.phase, mag, np.minimum(dist, 100.0), levels=[0.0], colors=[c],
                       linewidths=1.3)
        handles.append(Line2D([], [], color=c, lw=1.3, marker="o", mec="k",
                              label=f"{b.w[j]:g} rad/s"))
    ph0 = np.asarray(L0[0], float)
    ref = ph0[0]
    if loop is not None:
        ph = _loop_window(loop[0], ref)
        ax.plot(ph, loop[1], "k", lw=1.5, label="L0 = G P0")
        handles.append(Line2D([], [], color="k", lw=1.5, label="L0 = G P0"))
    ph = _loop_window(ph0, ref)
    for j, c in zip(range(b.w.size), colors):
        ax.plot(ph[j], L0[1][j], "o", color=c, mec="k")
    ax.set_xlim(-360, 0)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("phase of L0 [deg]")
    ax.set_ylabel("abs(L0) [dB]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    names = ", ".join(f"{s.equation}" for s in sp.loop_bound_specs())
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              title=f"composite bound\n({names})\nand L0 at", title_fontsize=8)
    fig.text(0.01, 0.01, "L0 must lie outside each closed contour (above an open one) at its "
             "frequency.", fontsize=7)
    return fig


def bounds(b: Bounds, L0: tuple[np.ndarray, np.ndarray], path, title: str,
           loop=None) -> Path:
    """Fig 5: write ``bounds_figure`` to a PNG.

    Parameters
    ----------
    b : Bounds
        The bounds.
    L0 : tuple of two arrays
        Phase [deg] and magnitude [dB] of L0 at ``b.w``.
    path : path-like
        PNG to write.
    title : str
        Figure title.
    loop : tuple of two arrays, optional
        L0 on a fine grid (phase [deg], magnitude [dB]).

    Returns
    -------
    Path
        The PNG written.
    """
    return _save(bounds_figure(b, L0, title, loop), path)


def gain_ratio(path, G_a=designs.G_FTC, G_b=designs.G_N, label="abs(G_FTC/G_N)") -> Path:
    """Fig 6: abs(G_a(jw)/G_b(jw)) in dB.

    Parameters
    ----------
    path : path-like
        PNG to write.
    G_a, G_b : CornerTF
        The two controllers [V/m].
    label : str
        Legend of the curve.

    Returns
    -------
    Path
        The PNG written.
    """
    w = np.logspace(-2, 3, 500)
    r = 20 * np.log10(np.abs(G_a(1j * w) / G_b(1j * w)))
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.semilogx(w, r, label=label)
    for wm in (1.0, 10.0):
        v = 20 * np.log10(abs(G_a(1j * wm) / G_b(1j * wm)))
        ax.plot(wm, v, "o")
        ax.annotate(f"{v:.2f} dB", (wm, v), textcoords="offset points", xytext=(5, -12))
    ax.set_xlabel("w [rad/s]")
    ax.set_ylabel("ratio [dB]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left")
    return _save(fig, path)


def closed_loop(ver, path, title: str) -> Path:
    """The closed loop over the set against every spec of the verification.

    Top: each envelope spec's band of abs(F T) over the set against its lower and
    upper models; bottom: each peak spec's max over the set against its limit.

    Parameters
    ----------
    ver : Verification
        A result of ``controllers.verify.verify_frequency``.
    path : path-like
        PNG to write.
    title : str
        Figure title.

    Returns
    -------
    Path
        The PNG written.
    """
    w, c = ver.w, ver.curves
    fig = Figure(figsize=(7, 7))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for spec in sp.by_kind("envelope", ver.specs):
        a1.fill_between(w, c[spec.name + "_min"], c[spec.name + "_max"], color="C0", alpha=0.4,
                        label=f"abs({spec.symbol}) over set")
        a1.semilogx(w, c[spec.name + "_upper"], "k--", label=f"abs({spec.models[1]})")
        a1.semilogx(w, c[spec.name + "_lower"], "k:", label=f"abs({spec.models[0]})")
    a1.set_ylim(-80, 10)
    a1.set_ylabel("magnitude [dB]")
    a1.legend(fontsize=8, loc="lower left")
    a1.set_title(title)
    for k, spec in enumerate(sp.by_kind("peak", ver.specs)):
        a2.semilogx(w, c[spec.name], color=f"C{k}", label=f"{spec.label} ({spec.equation})")
        a2.axhline(20 * np.log10(spec.limit), color=f"C{k}", ls="--", lw=0.8,
                   label=f"limit {spec.limit:g}")
    a2.set_ylim(-40, 10)
    a2.set_xlabel("w [rad/s]")
    a2.set_ylabel("magnitude [dB]")
    a2.legend(fontsize=8, loc="lower left")
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def steps(tc, path, title: str) -> Path:
    """Step responses of the set (min/max band) inside the T_L/T_U envelope.

    Parameters
    ----------
    tc : TimeCheck
        A result of ``controllers.verify.verify_time``.
    path : path-like
        PNG to write.
    title : str
        Figure title.

    Returns
    -------
    Path
        The PNG written.
    """
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.fill_between(tc.t, tc.y_min, tc.y_max, color="C0", alpha=0.4, label="F T over set")
    ax.plot(tc.t, tc.envelope[0], "k:", label="envelope")
    ax.plot(tc.t, tc.envelope[1], "k:")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y / step")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
