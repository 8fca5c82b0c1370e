"""The trace dataset of a sweep: every run's recorded traces in compressed Parquet.

Layout: ``traces/part-<n>.parquet`` in the results directory, each part file one row
group per run, columns ``run_id`` (string), ``time`` [s], then the run's recorded
variables (float64, byte-stream-split and zstd: smooth traces compress some tenfold).
The ledger (``cosim.sweep.ledger``) says which part and row group hold a run; the
part files also read as one table with any Parquet reader
(``pandas.read_parquet("traces")``, ``pyarrow.dataset``), filtered on ``run_id``.

Traces are kept at the sweep's trace interval (``trace_interval`` in the sweep file,
``cosim.sweep.spec``): every k-th recorded row from the first, k the interval over the
recording step, rounded (at least 1). The checks of a run see every step: they are
the master's, done before this.

The sweep collects finished runs (``TraceWriter.add``) and writes them as one part
file every ``FLUSH_RUNS`` runs or ``FLUSH_S`` seconds (temporary file renamed into
place, then the ledger updated in one transaction), and when it ends; a run's own
folder stays until its traces are written, so a sweep killed at any point loses
no trace: the next invocation writes those of finished runs without traces first.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..output import decimate

__all__ = ["TRACES", "FLUSH_RUNS", "FLUSH_S", "TraceWriter", "TraceReader"]

TRACES = "traces"
FLUSH_RUNS = 256
FLUSH_S = 30.0


def _row_groups(runs: list[tuple[str, dict]]) -> list:
    """The tables of ``runs`` ((run id, series) each), in their order, each with
    ``run_id``, ``time`` and the run's variables. The runs that recorded the same
    variables (a sweep's usual case: all of them) are slices of one table built from
    their columns joined end to end (``_joined``): a few Arrow arrays in all, where a
    table of its own per run cost about 1 ms a run."""
    groups: dict[tuple, list[int]] = {}
    for i, (_, series) in enumerate(runs):
        groups.setdefault(tuple(series), []).append(i)
    out: list = [None] * len(runs)
    for members in groups.values():
        for i, table in zip(members, _joined([runs[i] for i in members])):
            out[i] = table
    return out


def _joined(runs: list[tuple[str, dict]]) -> list:
    """A table of each of ``runs`` (the same variables, in the same order: ``run_id``,
    ``time``, the variables), as slices of one table. Its arrays are built from numpy
    buffers (``cosim.output.float_array``, ``string_array``): ``pyarrow.array`` would
    import pandas in the sweep's process."""
    import pyarrow as pa

    from ..output import float_array, string_array

    names = ["time"] + [n for n in runs[0][1] if n != "time"]
    lengths = np.array([len(s["time"]) for _, s in runs])
    index = np.repeat(np.arange(len(runs), dtype=np.int32), lengths)
    ids = pa.DictionaryArray.from_buffers(pa.dictionary(pa.int32(), pa.string()), len(index),
                                          [None, pa.py_buffer(index)],
                                          string_array([rid for rid, _ in runs])).cast(pa.string())
    cols = [ids] + [float_array(np.concatenate([np.asarray(s[n], dtype=np.float64) for _, s in runs]))
                    for n in names]
    whole = pa.Table.from_arrays(cols, names=["run_id"] + names)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return [whole.slice(int(a), int(n)) for a, n in zip(starts, lengths)]


class TraceWriter:
    """Collects the traces of finished runs and writes them as part files.

    Parameters
    ----------
    out_dir : str or Path
        The sweep's results directory (part files go to ``traces/`` in it).
    ledger : cosim.sweep.ledger.Ledger
        The sweep's ledger: told where each run's traces went.
    interval : float or None
        Trace interval [s] (``cosim.output.decimate``).
    """

    def __init__(self, out_dir, ledger, interval: float | None):
        self.folder = Path(out_dir) / TRACES
        self.ledger = ledger
        self.interval = interval
        self._runs: list[tuple[str, dict]] = []
        self._dirs: list[tuple[str, Path]] = []
        self._since = time.monotonic()

    def add(self, run_id: str, run_dir, series: dict[str, np.ndarray] | None) -> list[Path]:
        """Collect one run's traces (``series``: as recorded, None when it recorded none).

        Parameters
        ----------
        run_id : str
            The run.
        run_dir : str or Path
            Its folder (returned by the flush that writes its traces).
        series : dict or None
            ``{"time": t, name: values}`` at the run's recording step.

        Returns
        -------
        list of Path
            The run folders whose traces were written by this call (a flush), else [].
        """
        if series is not None:
            self._runs.append((run_id, decimate(series, self.interval)))
        self._dirs.append((run_id, Path(run_dir)))
        if len(self._dirs) >= FLUSH_RUNS or time.monotonic() - self._since >= FLUSH_S:
            return self.flush()
        return []

    def flush(self) -> list[Path]:
        """Write the collected traces as one part file and record them in the ledger.

        Returns
        -------
        list of Path
            The run folders of the collected runs (their traces are written).
        """
        runs, dirs = self._runs, self._dirs
        self._runs, self._dirs, self._since = [], [], time.monotonic()
        tables = list(zip((rid for rid, _ in runs), _row_groups(runs)))
        name = ""
        if tables:
            import pyarrow as pa
            import pyarrow.parquet as pq

            from ..output import OutputError

            self.folder.mkdir(parents=True, exist_ok=True)
            name = _part_name(self.folder)
            tmp = self.folder / f".{name}.{os.getpid()}.tmp"
            schema = pa.unify_schemas([t.schema for _, t in tables])
            floats = [f.name for f in schema if f.name != "run_id"]
            try:
                with pq.ParquetWriter(tmp, schema, compression="zstd", compression_level=9,
                                      use_byte_stream_split=floats, use_dictionary=["run_id"]) as w:
                    for _, table in tables:  # one row group per run
                        w.write_table(_conform(table, schema), row_group_size=max(1, table.num_rows))
                os.replace(tmp, self.folder / name)
            except OSError as exc:
                tmp.unlink(missing_ok=True)
                raise OutputError(f"cannot write {self.folder / name} ({exc.strerror or exc})") from None
        placed = {rid: (rid, name, i) for i, (rid, _) in enumerate(tables)}
        self.ledger.set_traces(placed.get(rid, (rid, "", -1)) for rid, _ in dirs)
        return [d for _, d in dirs]


def _conform(table, schema):
    """``table`` with the columns of ``schema`` (a missing variable is all null)."""
    import pyarrow as pa

    if table.schema.equals(schema):
        return table
    cols = [table.column(f.name) if f.name in table.column_names else pa.nulls(table.num_rows, f.type)
            for f in schema]
    return pa.Table.from_arrays(cols, schema=schema)


def _part_name(folder: Path) -> str:
    """The next free ``part-<n>.parquet`` name in ``folder``."""
    taken = [int(p.stem.split("-")[1]) for p in folder.glob("part-*.parquet") if p.stem.split("-")[1].isdigit()]
    return f"part-{max(taken, default=-1) + 1:06d}.parquet"


class TraceReader:
    """Reads runs' traces from the dataset, each part file opened once.

    Parameters
    ----------
    out_dir : str or Path
        The sweep's results directory.
    places : dict
        run id -> ``(part file name, row group)`` (runs without traces absent).
    """

    def __init__(self, out_dir, places: dict[str, tuple[str, int]]):
        self.folder = Path(out_dir) / TRACES
        self.places = places
        self._files: dict = {}

    def series(self, run_id: str) -> dict[str, np.ndarray] | None:
        """The traces of one run, None when it has none (or its part file is unreadable).

        Parameters
        ----------
        run_id : str
            The run.

        Returns
        -------
        dict or None
            ``{"time": t, name: values}``.
        """
        import pyarrow.parquet as pq

        where = self.places.get(run_id)
        if where is None or not where[0]:
            return None
        part, group = where
        try:
            if part not in self._files:
                self._files[part] = pq.ParquetFile(self.folder / part)
            table = self._files[part].read_row_group(group)
        except (OSError, ValueError):
            return None
        return {n: table.column(n).to_numpy() for n in table.column_names if n != "run_id"}
