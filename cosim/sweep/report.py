"""Results of a sweep: the per-run table, the summary and the figures.

Table (``runs.csv``, and ``runs.parquet`` when pyarrow imports), one row per run in
index order: ``index``, ``run_id``, ``status``, ``error``, one column per dimension
(its value), ``passed`` (every check passed), ``check.<i>.<kind>.<variable>`` (1/0)
for every check of the master's summary, the named columns of the sweep file's
``[columns]`` table, then every scalar of the summary's ``metrics`` flattened as
``metric.<key>[.<subkey>...]``. Missing values are empty cells (NaN in Parquet).

Named columns, ``[columns]`` in the sweep file: ``name = "path"``, a path into the
master's summary dict with ``/`` between segments; a segment ``key=value`` selects the
first list element (dict) whose ``key`` equals ``value``, an integer segment indexes a
list, anything else is a dict key, e.g.
``max_violation_mm = "checks/kind=envelope/max_violation_mm"`` or
``max_leak_lpm = "metrics/max_abs/plant.Q_l_lpm"``.

Figures, ``[figure]`` in the sweep file::

    [figure]
    worst = "max_violation_mm"  # the column whose largest value ranks the runs
    title = "G_FTC over Table 1"
    [[figure.panel]]            # one axes per panel, all runs overlaid (article Fig 11)
    variable = "plant.x_p"      # a recorded variable of the master's time series
    label = "position [mm]"
    scale = 1000.0              # multiply before plotting
    envelope = "tracking"       # optional: bounds of the base scenario's envelope check
                                # of that name (its reference must be recorded), or
                                # ["lower_col", "upper_col"]: recorded bounds; dashed

The panels go to the sweep file's ``figure_name`` (default ``responses.png``; the
article's sweeps name it ``fig11_responses.png``), ``worst_vs_parameters.png`` a scatter of the
``worst`` column against each dimension (colour by outcome), and ``scatter = [columns]``
in ``[figure]`` adds one ``scatter_<column>.png`` per further column.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from ..output import (
    RESULTS_ARROW,
    OutputError,
    atomic_write,
    float_array,
    int_array,
    json_safe,
    read_arrow,
    string_array,
)
from .execute import ERROR_STATUS, INTERRUPTED, SUMMARY
from .ledger import PENDING
from .ranking import N_WORST, PathError, flatten_metrics, lookup, rank_key, scalar, worst_key

__all__ = [
    "OutputError", "SCATTER_PNG", "run_row", "collect", "write_table",
    "write_summary", "summarize", "figure_name", "load_series", "plot_responses",
    "plot_scatters", "plot_scatter", "load_summary",
]

SCATTER_PNG = "worst_vs_parameters.png"
_MAX_POINTS = 2000  # per curve in the figures


def load_summary(run_dir) -> dict | None:
    """The master's summary.json of one run.

    Parameters
    ----------
    run_dir : str or Path
        The run directory.

    Returns
    -------
    dict or None
        The summary, None when absent or unreadable.
    """
    try:
        return json.loads((Path(run_dir) / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def run_row(spec, run, recorded) -> dict:
    """The table row of one run (its dimension values even when it never ran).

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    run : cosim.sweep.spec.Run
        The run.
    recorded : mapping or None
        Its ledger row (``cosim.sweep.ledger``: status, error, summary JSON,
        process_wall_time), None when it has none.

    Returns
    -------
    dict
        Column name -> value (None for an empty cell), in the order of the module docs.
    """
    if recorded is not None and recorded["status"] == PENDING:
        recorded = None
    summary = json.loads(recorded["summary"]) if recorded is not None and recorded["summary"] else None
    status = recorded["status"] if recorded is not None else "missing"
    row = {"index": run.index, "run_id": run.run_id, "status": status,
           "error": recorded["error"] if recorded is not None else ""}
    for d in spec.dimensions:
        row[d.name] = run.values[d.name]
    checks = (summary or {}).get("checks") or []
    # passed: the master's status is ok and every check passed (vacuously with no checks)
    row["passed"] = (int(status == "ok" and all(c.get("passed") for c in checks if isinstance(c, dict)))
                     if summary else None)
    for i, c in enumerate(checks):
        if isinstance(c, dict):
            row[f"check.{i}.{c.get('kind', 'check')}.{c.get('variable', '')}"] = scalar(c.get("passed"))
    for name, path in spec.columns.items():
        try:
            row[name] = scalar(lookup(summary, path)) if summary else None
        except PathError:
            row[name] = None
    row.update(flatten_metrics((summary or {}).get("metrics")))
    row["process_wall_time"] = recorded["process_wall_time"] if recorded is not None else None
    return row


def collect(spec, runs, ledger) -> list[dict]:
    """The table rows of ``runs`` (``run_row``) from the sweep's ledger, in their order.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    runs : list of cosim.sweep.spec.Run
        The runs.
    ledger : cosim.sweep.ledger.Ledger
        The sweep's run ledger.

    Returns
    -------
    list of dict
        One row per run.
    """
    recorded = ledger.rows(r.run_id for r in runs)
    return [run_row(spec, r, recorded.get(r.run_id)) for r in runs]


def _columns(rows: list[dict]) -> list[str]:
    cols: list[str] = []
    seen = set()
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def _csv_cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return v


def write_table(rows: list[dict], out_dir) -> list[Path]:
    """Write runs.csv (and runs.parquet when pyarrow imports), each through a temporary
    file renamed into place.

    Parameters
    ----------
    rows : list of dict
        The table rows (``collect``).
    out_dir : str or Path
        The sweep's results directory.

    Returns
    -------
    list of Path
        The files written. Raises OutputError (one line naming the file) when one
        cannot be written; no half-written table is left.
    """
    out_dir = Path(out_dir)
    cols = _columns(rows)
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(cols)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in cols])
    path = out_dir / "runs.csv"
    atomic_write(path, lambda fh: fh.write(buf.getvalue()))
    written = [path]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    # the columns from their buffers (cosim.output.float_array, ...): pyarrow.array would
    # import pandas in the sweep's process, 0.3-0.5 s of CPU for nothing else
    arrays = []
    for c in cols:
        vals = [row.get(c) for row in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds and kinds <= {int, float}:
            arrays.append(float_array(np.array([math.nan if v is None else float(v) for v in vals], float))
                          if float in kinds else int_array(vals))
        else:
            arrays.append(string_array([None if v is None else str(v) for v in vals]))
    table = pa.Table.from_arrays(arrays, names=cols)
    path = out_dir / "runs.parquet"
    atomic_write(path, lambda fh: pq.write_table(table, fh), mode="wb")
    written.append(path)
    return written


def write_summary(path, summary: dict) -> None:
    """Write the sweep's summary.json atomically; non-finite numbers become null.

    Parameters
    ----------
    path : str or Path
        The file.
    summary : dict
        The summary (``summarize``).

    Returns
    -------
    None
        Raises OutputError (one line naming the file) when it cannot be written.
    """
    text = json.dumps(json_safe(summary), indent=1, allow_nan=False) + "\n"
    atomic_write(Path(path), lambda fh: fh.write(text))


def figure_name(spec) -> str:
    """The file name of the sweep's response figure.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.

    Returns
    -------
    str
        ``spec.figure_name`` (``figure_name`` in the sweep file), default ``responses.png``.
    """
    return spec.figure_name


def summarize(spec, rows: list[dict], n_worst: int = N_WORST, extra: dict | None = None) -> dict:
    """The sweep's summary: counts by outcome, column extremes and the worst runs.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    rows : list of dict
        The table rows.
    n_worst : int
        How many of the worst runs to list.
    extra : dict, optional
        Further entries (counts of the invocation, wall time).

    Returns
    -------
    dict
        ``runs``, ``passed``, ``failed``, ``errored``, ``interrupted_runs``, ``missing``,
        ``by_status``, ``max``/``min`` per named column (NaN ignored), ``worst_by``,
        ``worst`` (runs ranked by that column, largest first), ``errors`` (first 20).
    """
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    key = worst_key(spec)
    ranked = []
    if key:
        scored = [r for r in rows if isinstance(r.get(key), (int, float)) and not math.isnan(r[key])]
        scored.sort(key=lambda r: rank_key(r[key], r["index"]))
        ranked = [
            {"run_id": r["run_id"], "status": r["status"], key: r[key], **{d.name: r[d.name] for d in spec.dimensions}}
            for r in scored[:n_worst]
        ]
    maxima, minima = {}, {}
    for name in spec.columns:
        vals = [r[name] for r in rows if isinstance(r.get(name), (int, float)) and not math.isnan(r[name])]
        if vals:
            maxima[name], minima[name] = max(vals), min(vals)
    summary = {
        "sweep": spec.name,
        "base": spec.base.name,
        "runs": len(rows),
        "passed": sum(1 for r in rows if r.get("passed") == 1),
        "failed": sum(1 for r in rows
                      if r["status"] == "check_failed" or (r["status"] == "ok" and r.get("passed") == 0)),
        "errored": sum(1 for r in rows if r["status"] in (ERROR_STATUS, "fmu_error")),
        "interrupted_runs": counts.get(INTERRUPTED, 0),
        "missing": counts.get("missing", 0),
        "by_status": dict(sorted(counts.items())),
        "max": maxima,
        "min": minima,
        "worst_by": key,
        "worst": ranked,
        "errors": [
            {"run_id": r["run_id"], "status": r["status"], "error": r["error"]}
            for r in rows
            if r["status"] in (ERROR_STATUS, "fmu_error")
        ][:20],
    }
    if extra:
        summary.update(extra)
    return summary


# --------------------------------------------------------------------------- figures
def load_series(run_dir) -> dict[str, np.ndarray] | None:
    """The recorded time series of one run.

    Parameters
    ----------
    run_dir : str or Path
        The run directory; its ``results.arrow`` (``cosim.output.write_arrow``) is read
        where there is one, else its CSV output (``results.csv`` preferred), first row
        the column names, first column time [s].

    Returns
    -------
    dict or None
        ``{"time": t, name: values, ...}`` (float arrays), None without a readable file.
    """
    run_dir = Path(run_dir)
    if (run_dir / RESULTS_ARROW).is_file():
        return read_arrow(run_dir / RESULTS_ARROW)
    candidates = [p for p in sorted(run_dir.glob("*.csv"))]
    if not candidates:
        return None
    path = candidates[0]
    for p in candidates:
        if p.stem in ("results", "timeseries", "output", "signals"):
            path = p
            break
    try:
        try:  # pyarrow's reader is some ten times faster than loadtxt
            from pyarrow import csv as pa_csv

            # one thread: the same CPU time for a 20 s run at 1 ms, eight times less for
            # a run of 51 rows (benchmarks/sweep_scale.py), beside the workers on the cores
            table = pa_csv.read_csv(path, read_options=pa_csv.ReadOptions(use_threads=False))
            cols = {n: np.asarray(table.column(n).to_numpy(), float) for n in table.column_names}
            return {**cols, "time": cols[table.column_names[0]]}
        except ImportError:
            pass
        with open(path, encoding="utf-8") as fh:
            header = next(csv.reader(fh))
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError, StopIteration):
        return None
    except Exception:  # noqa: BLE001 - pyarrow's ArrowInvalid: a truncated file
        return None
    names = [h.strip() for h in header]
    series = {n: data[:, i] for i, n in enumerate(names)}
    if "time" not in series:
        series["time"] = data[:, 0]
    return series


def _decimate(t: np.ndarray, y: np.ndarray):
    step = max(1, len(t) // _MAX_POINTS)
    return t[::step], y[::step]


def _panels(spec) -> list[dict]:
    panels = spec.figure.get("panel") or []
    return [p for p in panels if isinstance(p, dict) and isinstance(p.get("variable"), str)]


class _Envelopes:
    """Envelope bounds of a base-scenario envelope check, computed once per reference.

    The master does not record the bounds; they follow from the recorded reference
    column and the check's T_L, T_U (``cosim.checks.envelope``), so each distinct
    reference (one per step size in Fig 11) is filtered once.
    """

    def __init__(self, base):
        self.base = base
        self._checks = None
        self._cache: dict = {}

    def check(self, name):
        if self._checks is None:
            from ..scenario import load

            try:
                self._checks = {c.name: c for c in load(self.base).checks if c.kind == "envelope"}
            except Exception:  # noqa: BLE001 - figures are best effort
                self._checks = {}
        return self._checks.get(name)

    def bounds(self, name, series):
        chk = self.check(name)
        if chk is None:
            return None
        r = series.get(f"signal.{chk.signal}")
        t = series["time"]
        if r is None or len(t) < 2:
            return None
        key = (name, r.tobytes(), float(t[1] - t[0]))
        if key not in self._cache:
            import warnings

            from ..checks import envelope

            with warnings.catch_warnings():  # scipy's BadCoefficients on the ZOH of T_L
                warnings.simplefilter("ignore")
                self._cache[key] = envelope(r, float(t[1] - t[0]), chk.lower, chk.upper)
        return self._cache[key]


def plot_responses(spec, rows: list[dict], traces, out_dir, keep: list | None = None) -> Path | None:
    """All runs overlaid, one axes per ``[[figure.panel]]`` (the article's Fig 11).

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep (its ``[figure]`` table and ``figure_name``).
    rows : list of dict
        The table rows (failed runs are drawn red, on top).
    traces : cosim.sweep.dataset.TraceReader
        The runs' traces (the sweep's trace dataset).
    out_dir : str or Path
        Where the figure goes.
    keep : list, optional
        The figure is appended to it and left open (``cosim.SweepRun.plot``).

    Returns
    -------
    Path or None
        The PNG written, None without panels.
    """
    panels = _panels(spec)
    if not panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(panels)
    ncols = 2 if n > 1 else 1
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.4 * ncols, 3.6 * nrows), squeeze=False)
    axes = axes.ravel()
    envelopes = _Envelopes(spec.base)
    drawn = [set() for _ in panels]
    n_plotted = n_failed = 0
    # failed runs last, so that they show on top
    order = sorted(rows, key=lambda r: (r.get("passed") == 0 or r["status"] != "ok", r["index"]))
    for row in order:
        if row["status"] in ("missing", ERROR_STATUS, INTERRUPTED):
            continue
        series = traces.series(row["run_id"])
        if series is None:
            continue
        failed = row.get("passed") == 0 or row["status"] != "ok"
        n_plotted += 1
        n_failed += failed
        for k, (ax, p) in enumerate(zip(axes, panels)):
            _draw_run(ax, p, series, failed, envelopes, drawn[k])
    for k, (ax, p) in enumerate(zip(axes, panels)):
        ax.set_xlabel("time [s]")
        ax.set_ylabel(p.get("label", p["variable"]))
        ax.grid(True, lw=0.3)
        ax.set_title(f"({chr(ord('a') + k)})", loc="left", fontsize=10)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    title = spec.figure.get("title", spec.name)
    fig.suptitle(f"{title}: {n_plotted} runs, {n_failed} failed (red); dashed: envelopes", fontsize=11)
    fig.tight_layout()
    path = Path(out_dir) / figure_name(spec)
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=120), mode="wb")
    _close_or_keep(fig, keep)
    return path


def _draw_run(ax, panel: dict, series: dict, failed: bool, envelopes: _Envelopes, drawn: set) -> None:
    """One run's trace on the axes of ``panel``, and its envelope (dashed) unless one of
    the same end values and length is in ``drawn`` already."""
    t, y = series["time"], series.get(panel["variable"])
    if y is None:
        return
    scale = float(panel.get("scale", 1.0))
    ax.plot(*_decimate(t, y * scale), lw=0.6, alpha=0.6 if failed else 0.35,
            color="tab:red" if failed else "tab:blue")
    env = panel.get("envelope")
    if isinstance(env, list) and len(env) == 2 and all(e in series for e in env):
        lo, hi = series[env[0]], series[env[1]]
    elif isinstance(env, str):
        b = envelopes.bounds(env, series)
        if b is None:
            return
        lo, hi = b
    else:
        return
    sig = (round(float(lo[-1]), 12), round(float(hi[-1]), 12), len(lo))
    if sig not in drawn:  # one dashed pair per distinct envelope (per step size)
        drawn.add(sig)
        for b in (lo, hi):
            ax.plot(*_decimate(t[: len(b)], b * scale), "k--", lw=0.9, zorder=3)


def _close_or_keep(fig, keep: list | None) -> None:
    if keep is None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    else:
        keep.append(fig)


def plot_scatters(spec, rows: list[dict], out_dir, keep: list | None = None) -> list[Path]:
    """``worst_vs_parameters.png`` for the worst column, ``scatter_<column>.png`` for
    each further column of ``figure.scatter``.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    rows : list of dict
        The table rows.
    out_dir : str or Path
        Where the figures go.
    keep : list, optional
        The figures are appended to it and left open.

    Returns
    -------
    list of Path
        The PNGs written.
    """
    key = worst_key(spec)
    extra = [c for c in spec.figure.get("scatter", []) if isinstance(c, str) and c != key]
    out = []
    for i, col in enumerate(([key] if key else []) + extra):
        name = SCATTER_PNG if i == 0 and key else f"scatter_{col}.png"
        path = plot_scatter(spec, rows, col, Path(out_dir) / name, keep)
        if path is not None:
            out.append(path)
    return out


def plot_scatter(spec, rows: list[dict], key: str, path: Path, keep: list | None = None) -> Path | None:
    """Column ``key`` against each numeric dimension, one axes per dimension.

    Parameters
    ----------
    spec : cosim.sweep.spec.SweepSpec
        The sweep.
    rows : list of dict
        The table rows.
    key : str
        The column plotted.
    path : Path
        The PNG to write.
    keep : list, optional
        The figure is appended to it and left open.

    Returns
    -------
    Path or None
        ``path``, None without numeric dimensions or rows.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = [d for d in spec.dimensions if all(isinstance(r[d.name], (int, float)) for r in rows)]
    if not dims or not rows:
        return None
    ncols = min(4, len(dims))
    nrows = math.ceil(len(dims) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.9 * nrows), squeeze=False)
    axes = axes.ravel()
    y = np.array([r[key] if isinstance(r.get(key), (int, float)) else np.nan for r in rows], float)
    failed = np.array([r.get("passed") == 0 or r["status"] != "ok" for r in rows])
    for ax, d in zip(axes, dims):
        x = np.array([float(r[d.name]) for r in rows])
        ax.scatter(x[~failed], y[~failed], s=9, c="tab:blue", label="passed")
        if failed.any():
            ax.scatter(x[failed], y[failed], s=9, c="tab:red", label="failed")
        ax.set_xlabel(f"{d.label} [{d.unit}]" if d.unit else d.label)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.set_ylabel(key)
        ax.grid(True, lw=0.3)
    for ax in axes[len(dims):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{spec.figure.get('title', spec.name)}: {key} per run", fontsize=11)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110), mode="wb")
    _close_or_keep(fig, keep)
    return path
