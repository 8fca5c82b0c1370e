"""One run of a sweep's results directory read back (``eha-sweep show DIR RUN_ID``).

The run's ledger row (``cosim.sweep.ledger``) gives its status, error and parameters;
its traces come from the trace dataset (``cosim.sweep.dataset``) at the sweep's trace
interval. ``load_run`` returns both for use from Python.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["ShowError", "load_run", "show_run"]


class ShowError(ValueError):
    """No such results directory or run: str(err) is one line naming it."""


def load_run(directory, run_id: str) -> tuple[dict, dict[str, np.ndarray] | None]:
    """A run's ledger row and its traces.

    Parameters
    ----------
    directory : str or Path
        The sweep's results directory.
    run_id : str
        The run's id, or its index (digits).

    Returns
    -------
    tuple
        ``(row, traces)``: the row as a dict (``run_values``, ``overrides`` and
        ``summary`` parsed), the traces ``{"time": t, name: values}`` or None.
    """
    from .dataset import TraceReader
    from .ledger import LEDGER, Ledger, LedgerError

    directory = Path(directory)
    if not (directory / LEDGER).is_file():
        raise ShowError(f"{directory}: no {LEDGER} (not the results directory of a sweep)")
    try:
        ledger = Ledger(directory / LEDGER)
    except LedgerError as exc:
        raise ShowError(str(exc)) from None
    try:
        column, key = ("idx", int(run_id)) if run_id.isdigit() else ("run_id", run_id)
        found = ledger.con.execute(f"SELECT * FROM runs WHERE {column} = ?", (key,)).fetchone()
        if found is None:
            raise ShowError(f"{directory}: no run {run_id!r} in {LEDGER}")
        row = dict(found)
        where = ledger.where(row["run_id"])
    finally:
        ledger.close()
    for k in ("run_values", "overrides", "summary"):
        row[k] = json.loads(row[k]) if row[k] else None
    traces = None if where is None else TraceReader(directory, {row["run_id"]: where}).series(row["run_id"])
    return row, traces


def show_run(directory, run_id: str, plot: str | None = None, csv: str | None = None) -> list[str]:
    """What ``eha-sweep show`` prints about one run; draws or writes its traces.

    Parameters
    ----------
    directory : str or Path
        The sweep's results directory.
    run_id : str
        The run's id or index.
    plot : str, optional
        PNG file for the traces ("" for ``DIR/<run_id>.png``; None: no figure).
    csv : str, optional
        CSV file for the traces.

    Returns
    -------
    list of str
        The lines to print.
    """
    row, traces = load_run(directory, run_id)
    rid = row["run_id"]
    lines = [f"run {rid} (index {row['idx']}): {row['status']}" + (f": {row['error']}" if row["error"] else "")]
    lines += [f"  {k} = {v}" for k, v in (row["run_values"] or {}).items()]
    if traces is None:
        lines.append("  no traces in the dataset")
        return lines
    t = traces["time"]
    names = [n for n in traces if n != "time"]
    step = float(t[1] - t[0]) if len(t) > 1 else 0.0
    lines.append(f"  traces: {len(t)} rows, t = {t[0]:g} .. {t[-1]:g} s every {step:g} s; {', '.join(names)}")
    if csv is not None:
        lines.append(f"  wrote {_write_csv(Path(csv), traces)}")
    if plot is not None:
        lines.append(f"  wrote {_plot(Path(plot) if plot else Path(directory) / f'{rid}.png', rid, traces)}")
    return lines


def _write_csv(path: Path, traces: dict[str, np.ndarray]) -> Path:
    from ..output import atomic_write

    names = list(traces)
    data = np.column_stack([traces[n] for n in names])

    def write(fh):
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")

    atomic_write(path, write)
    return path


def _plot(path: Path, run_id: str, traces: dict[str, np.ndarray]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..output import atomic_write

    names = [n for n in traces if n != "time"]
    fig, axes = plt.subplots(len(names), 1, figsize=(7.0, 1.8 * max(1, len(names))), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        ax.plot(traces["time"], traces[name], lw=0.8)
        ax.set_ylabel(name, fontsize=8)
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"run {run_id}", fontsize=10)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110), mode="wb")
    plt.close(fig)
    return path
