"""Results of a run: results.csv, PNG plots and summary.json.

``results.csv``: header ``time,<fmu>.<variable>,...,signal.<name>``, one row per
communication point; Real values with 17 significant digits (round-trip exact, so
identical runs give identical files), Integer/Boolean as whole numbers.

``summary.json``: status ("ok" | "check_failed" | "fmu_error"), error, checks,
metrics (per recorded column: final, min, max, max_abs; per envelope check the
errors against its reference), wall and loop times, real-time factor.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def write_csv(path: Path, result) -> None:
    """Write results.csv (time first). %.17g round-trips every float64 and prints the
    whole numbers of Integer/Boolean columns without a decimal point."""
    header = ",".join(["time"] + result.names)
    data = np.column_stack([result.time, result.values])
    with open(path, "w", newline="\n") as fh:
        fh.write(header + "\n")
        if len(data):
            np.savetxt(fh, data, fmt="%.17g", delimiter=",")


def metrics(result) -> dict:
    """Per recorded column: final value, min, max, max |value| (NaN-free JSON floats)."""
    out = {}
    for j, name in enumerate(result.names):
        col = result.values[:, j]
        if len(col) == 0:
            out[name] = {"final": None, "min": None, "max": None, "max_abs": None}
            continue
        out[name] = {
            "final": _num(col[-1]),
            "min": _num(np.min(col)),
            "max": _num(np.max(col)),
            "max_abs": _num(np.max(np.abs(col))),
        }
    return out


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def write_summary(path: Path, summary: dict) -> None:
    with open(path, "w") as fh:
        json.dump(summary, fh, indent=2, allow_nan=False)
        fh.write("\n")


def plot(directory: Path, result, checks: list[dict], envelopes: dict) -> list[str]:
    """PNG figures: one with every recorded column (a subplot each, up to 12 per
    figure) and one per envelope check (variable, reference and bounds).
    Returns the file names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    t = result.time
    per_fig = 12
    for k in range(0, len(result.names), per_fig):
        names = result.names[k:k + per_fig]
        fig, axes = plt.subplots(len(names), 1, sharex=True, figsize=(8, 1.6 * len(names) + 0.8), squeeze=False)
        for ax, name in zip(axes[:, 0], names):
            j = result.names.index(name)
            style = "steps-post" if result.types[j] != "Real" else "default"
            ax.plot(t, result.values[:, j], lw=1.0, drawstyle=style)
            unit = result.units[j]
            ax.set_ylabel(name + (f" [{unit}]" if unit else ""), fontsize=8, rotation=0, ha="right", va="center")
            ax.grid(True, lw=0.3)
        axes[-1, 0].set_xlabel("time [s]")
        fig.tight_layout()
        fname = "signals.png" if k == 0 else f"signals_{k // per_fig + 1}.png"
        fig.savefig(directory / fname, dpi=100)
        plt.close(fig)
        files.append(fname)
    for i, chk in enumerate(checks):
        if chk["name"] not in envelopes:
            continue
        lo, hi, r, x = envelopes[chk["name"]]
        n = len(x)
        tt = t[:n]
        fig, ax = plt.subplots(figsize=(8, 4.5))
        ax.fill_between(tt, lo[:n], hi[:n], color="0.85", label="envelope (T_L, T_U)")
        ax.plot(tt, r[:n], "k--", lw=0.8, label=f"reference {chk['signal']}")
        ax.plot(tt, x, "C0", lw=1.2, label=chk["variable"])
        status = "inside" if chk["passed"] else "OUTSIDE"
        ax.set_title(f"{chk['name']}: {status}, max violation {chk['max_violation']:.3g} "
                     f"(tolerance {chk['tolerance']:.3g})", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fname = f"check_{i + 1}_envelope.png"
        fig.savefig(directory / fname, dpi=100)
        plt.close(fig)
        files.append(fname)
    return files
