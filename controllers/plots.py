"""Figures of the QFT analysis (matplotlib, Agg backend): article Figs 4-6 and the
closed-loop magnitudes against the specs. Each function writes one PNG and returns
its path."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import designs  # noqa: E402
from .bounds import Bounds  # noqa: E402
from .templates import Templates  # noqa: E402


def _colors(n):
    return plt.cm.viridis(np.linspace(0.0, 0.9, n))


def templates(tmpl: Templates, path, title: str) -> Path:
    """Fig 4: the templates (hull outline and points) on the Nichols chart."""
    fig, ax = plt.subplots(figsize=(7, 5))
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
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def bounds(b: Bounds, L0: tuple[np.ndarray, np.ndarray], path, title: str,
           loop=None) -> Path:
    """Fig 5: bounds at each design frequency and the nominal loop L0 = G P0.

    ``L0`` is (phase, dB) at the design frequencies (markers); ``loop`` optional
    (phase, dB) of L0 on a fine grid (line). Solid: stability/sensitivity edges,
    dashed: tracking (Eq 30).
    """
    fig, ax = plt.subplots(figsize=(8, 6))
    for j, c in zip(range(b.w.size), _colors(b.w.size)):
        first = True
        for spec, ls in (("stability", "-"), ("sensitivity", "-"), ("tracking", "--")):
            iv = b.pieces[spec][j]
            for k in range(iv.shape[1]):
                for e in (0, 1):
                    y = iv[:, k, e]
                    if np.isfinite(y).any():
                        ax.plot(b.phase, np.where(np.isfinite(y), y, np.nan), ls, color=c,
                                lw=1, label=f"{b.w[j]:g} rad/s" if first else None)
                        first = False
    if loop is not None:
        ph = np.mod(loop[0], 360.0) - 360.0
        br = np.r_[False, np.abs(np.diff(ph)) > 180]
        ax.plot(np.where(br, np.nan, ph), loop[1], "k", lw=1.5, label="L0")
    ph = np.mod(L0[0], 360.0) - 360.0
    for j, c in zip(range(b.w.size), _colors(b.w.size)):
        ax.plot(ph[j], L0[1][j], "o", color=c, mec="k")
    ax.set_xlim(-360, 0)
    ax.set_ylim(-60, 60)
    ax.set_xlabel("phase of L0 [deg]")
    ax.set_ylabel("|L0| [dB]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def gain_ratio(path, G_a=designs.G_FTC, G_b=designs.G_N, label="|G_FTC/G_N|") -> Path:
    """Fig 6: |G_a(jw)/G_b(jw)| in dB."""
    w = np.logspace(-2, 3, 500)
    r = 20 * np.log10(np.abs(G_a(1j * w) / G_b(1j * w)))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogx(w, r, label=label)
    for wm in (1.0, 10.0):
        v = 20 * np.log10(abs(G_a(1j * wm) / G_b(1j * wm)))
        ax.plot(wm, v, "o")
        ax.annotate(f"{v:.2f} dB", (wm, v), textcoords="offset points", xytext=(5, -12))
    ax.set_xlabel("w [rad/s]")
    ax.set_ylabel("ratio [dB]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return _save(fig, path)


def closed_loop(ver, path, title: str) -> Path:
    """|F T| envelope against |T_L|, |T_U|; max |T| and max |S| against their specs."""
    w, c = ver.w, ver.curves
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    a1.fill_between(w, c["FT_min"], c["FT_max"], color="C0", alpha=0.4, label="|F T| over set")
    a1.semilogx(w, c["T_U"], "k--", label="|T_U|")
    a1.semilogx(w, c["T_L"], "k:", label="|T_L|")
    a1.set_ylim(-80, 10)
    a1.set_ylabel("dB")
    a1.legend(fontsize=8)
    a1.set_title(title)
    a2.semilogx(w, c["T_max"], label="max |T|")
    a2.semilogx(w, c["S_max"], label="max |S|")
    a2.axhline(20 * np.log10(designs.STABILITY_SPEC), color="C0", ls="--", lw=0.8)
    a2.axhline(20 * np.log10(designs.SENSITIVITY_SPEC), color="C1", ls="--", lw=0.8)
    a2.set_ylim(-40, 10)
    a2.set_xlabel("w [rad/s]")
    a2.set_ylabel("dB")
    a2.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def steps(tc, path, title: str) -> Path:
    """Step responses of the set (min/max band) inside the T_L/T_U envelope."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.fill_between(tc.t, tc.y_min, tc.y_max, color="C0", alpha=0.4, label="F T over set")
    ax.plot(tc.t, tc.envelope[0], "k:", label="envelope")
    ax.plot(tc.t, tc.envelope[1], "k:")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y / step")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
