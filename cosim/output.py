"""Results of a run: results.csv, PNG plots and summary.json.

``results.csv``: header ``time,<fmu>.<variable>,...,signal.<name>``, one row per
recorded communication point; Real values with 17 significant digits (round-trip
exact, so identical runs give identical files), Integer/Boolean as whole numbers,
non-finite values as ``nan``/``inf``.

``summary.json``: status ("ok" | "check_failed" | "fmu_error" | "interrupted"),
error, checks, metrics (per recorded column: final, min, max, max_abs; wall time and
its phases, real-time factor). It is valid JSON in every ending: non-finite numbers
are written as ``null``.

Every file is written to a temporary file in the output directory, made durable
(fsync) and renamed into place, so an interrupted or failed write never leaves half a
file. A failed write raises ``OutputError`` naming the path. Inside ``unsynced()`` the
files are renamed into place without the fsync (a sweep's runs: the sweep's ledger is
their record).

Plots: every axis carries its unit (in the scenario's display unit where
``[output] display_units`` maps it, e.g. m -> mm); Integer and Boolean columns are
step plots on their own integer scale; one figure per check: the reference of an
envelope check is drawn as the loop sees it (held over each communication step), a
bounds check's limits from its ``t_start`` on, and the worst violation is marked.
"""
from __future__ import annotations

import contextlib
import contextvars
import csv
import io
import json
import math
import os
import secrets
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = [
    "RESULTS_CSV",
    "RESULTS_ARROW",
    "OutputError",
    "atomic_write",
    "unsynced",
    "synced",
    "json_safe",
    "write_csv",
    "write_arrow",
    "read_arrow",
    "as_read",
    "decimate",
    "float_array",
    "float_values",
    "string_array",
    "int_array",
    "csv_header",
    "csv_rows",
    "ResultsStream",
    "metrics",
    "write_summary",
    "display_scale",
    "signals_figure",
    "envelope_figure",
    "bounds_figure",
    "PER_FIGURE",
    "plot",
]

#: File name of a run's results in its output folder.
RESULTS_CSV = "results.csv"
#: File name of a run's results as an Arrow IPC file (``write_arrow``), for a caller that
#: reads them back as arrays (a sweep's runs).
RESULTS_ARROW = "results.arrow"


class OutputError(OSError):
    """A result file could not be written; str(err) is one line naming the path."""


#: Whether a written file is fsynced before it is renamed into place (``unsynced``), in
#: the current thread (a new thread starts with the default).
_SYNC: contextvars.ContextVar[bool] = contextvars.ContextVar("cosim_output_sync", default=True)


@contextlib.contextmanager
def unsynced():
    """Write files inside as scratch: without fsyncing them, and replacing a file by
    removing it before the new one is renamed into place. A file is never seen half
    written (each goes through a temporary file), but a killed process may leave no
    file where there was one, and a power loss may lose it.

    For the runs of a sweep: the run's folder is scratch until the sweep has its
    results, and the sweep's ledger (``cosim.sweep.ledger``) is what says that a run is
    done: a run killed before its record is run again. An fsync costs some 4 ms of
    wall time and 0.3-1 ms of CPU per file; a rename over an existing file some 0.3 ms
    (ext4 starts writing the new file back at once, ``auto_da_alloc``), against 0.05 ms
    onto a free name. A run writes four or five files, summary.json three times
    (benchmarks/sweep_scaling.py). It holds in the thread that enters it; files other
    threads write meanwhile are fsynced and replaced atomically.

    Yields
    ------
    None
    """
    token = _SYNC.set(False)
    try:
        yield
    finally:
        _SYNC.reset(token)


def synced() -> bool:
    """Whether files written now are synced and replaced atomically (False inside
    ``unsynced``).

    Returns
    -------
    bool
        False in a thread inside ``unsynced``, else True.
    """
    return _SYNC.get()


def _fsync(fd: int) -> None:
    if _SYNC.get():
        os.fsync(fd)


def atomic_write(path: Path, write: Callable, mode: str = "w") -> None:
    """Write ``path`` through a temporary file in the same folder, then rename it.

    Parameters
    ----------
    path : Path
        Final file name.
    write : callable
        ``write(fh)`` writes the content to the open temporary file ``fh``.
    mode : str
        ``"w"`` (text, ``\\n`` line ends) or ``"wb"``.


    Raises
    ------
    OutputError
        When the folder is not writable, the disk is full, or the rename fails;
        the message names ``path`` and the system's reason. No partial file is left.
    """
    path = Path(path)
    tmp = None
    try:
        # O_EXCL with mode 0o666 honours the umask, as a plain open() would (mkstemp's
        # files are 0600: results other users could not read)
        tmp = _temporary(path)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        kw = {"newline": "\n", "encoding": "utf-8"} if "b" not in mode else {}
        with os.fdopen(fd, mode, **kw) as fh:
            write(fh)
            fh.flush()
            _fsync(fh.fileno())
        if not _SYNC.get():  # scratch: onto a free name (``unsynced``)
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        os.replace(tmp, path)
        tmp = None
    except OSError as e:
        raise OutputError(f"cannot write {path} ({e.strerror or e})") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _temporary(path: Path) -> Path:
    """The temporary file of ``path``: ``.<name>.<pid>.<8 hex>.tmp`` in its folder."""
    return path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"


def write_csv(path: Path, result) -> None:
    """Write results.csv (time first).

    Parameters
    ----------
    path : Path
        File to write (atomically).
    result : cosim.master.Result
        The recorded trajectories.

    Raises
    ------
    OutputError
        The file could not be written (one line naming ``path``).

    Notes
    -----
    The values go through pyarrow's CSV writer: every float64 in its shortest
    round-trip form, so each value reads back bit-identical; the whole numbers of
    Integer/Boolean columns are written without a decimal point, NaN as ``nan`` and
    infinities as ``inf``/``-inf``; String columns are quoted as CSV quotes them (any
    content: commas, quotes doubled, line breaks), and so is the header (csv.writer).
    (numpy.savetxt with ``%.17g`` gives the same values
    at about ten times the cost: 0.1-0.2 s for a 20 s run at 1 ms.)
    ``ResultsStream`` writes the same file a block of rows at a time.
    """
    names = list(result.names)
    text = getattr(result, "text", {}) or {}

    def write(fh):
        fh.write(csv_header(names))
        fh.write(csv_rows(result.time, result.values, names, text))

    atomic_write(path, write, "wb")


def write_arrow(path: Path, result, interval: float | None = None) -> None:
    """Write the recorded rows as an Arrow IPC file (time first): the same columns as
    results.csv, each float64 column with the values results.csv reads back (``as_read``).

    Parameters
    ----------
    path : Path
        File to write (atomically).
    result : cosim.master.Result
        The recorded trajectories (without String columns: those go to results.csv).
    interval : float, optional
        Keep the rows every ``interval`` seconds only (``decimate`` of the rows as read
        back: the same rows and values as results.csv read back and decimated); None:
        every row.

    Raises
    ------
    OutputError
        The file could not be written (one line naming ``path``).

    Notes
    -----
    A sweep reads each run's rows back (``read_arrow``) into its trace dataset, at its
    trace interval. Formatting results.csv and parsing it again costs some 0.05 s of CPU
    per 20 s run at 1 ms (20,001 rows, 8 columns); this file of every row about a
    millisecond, of the rows at 0.01 s some 0.2 ms (benchmarks/sweep_scaling.py).
    """
    import pyarrow as pa

    values = np.asarray(result.values, float)
    series = {"time": np.asarray(result.time, float)}
    series.update((name, values[:, j]) for j, name in enumerate(result.names))
    series = decimate(as_read(series), interval)
    table = pa.Table.from_arrays([float_array(c) for c in series.values()], names=list(series))
    table = table.replace_schema_metadata({_AS_READ: b"1"})
    sink = pa.BufferOutputStream()  # one write of the file's bytes, not one a buffer
    with pa.ipc.new_file(sink, table.schema) as w:
        w.write_table(table)
    data = sink.getvalue()
    atomic_write(path, lambda fh: fh.write(data), "wb")


#: schema metadata key of a ``write_arrow`` file whose values are those results.csv reads
#: back already (``as_read``); a file without it has the values as recorded
_AS_READ = b"cosim.as_read"


def as_read(series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each column of ``series`` with the values results.csv reads back: NaN as the one
    NaN the text "nan" parses to, and a column whose every value is written as an
    integer literal read as integers (the CSV reader's type), so -0 as 0; every other
    value as it is (the file's text is round-trip exact).

    Parameters
    ----------
    series : dict
        ``{name: float64 array}``, whole columns (the integer test looks at every value).

    Returns
    -------
    dict
        The same keys, float64 arrays (a column that needs no change as it is).
    """
    return {name: _as_csv_reads(np.asarray(col, float)) for name, col in series.items()}


def decimate(series: dict[str, np.ndarray], interval: float | None) -> dict[str, np.ndarray]:
    """The rows of ``series`` at ``interval``: every k-th from the first.

    Parameters
    ----------
    series : dict
        ``{"time": t, name: values}``, equal lengths, fixed recording step.
    interval : float or None
        Trace interval [s]; None: every row.

    Returns
    -------
    dict
        The same keys, every k-th row, k = round(interval / step) (at least 1). Rows
        already at ``interval`` (``write_arrow``'s) stay as they are (k = 1).
    """
    t = series["time"]
    if interval is None or len(t) < 2:
        return series
    k = max(1, int(round(interval / float(t[1] - t[0]))))
    return {name: np.ascontiguousarray(v[::k]) for name, v in series.items()}


def float_array(values: np.ndarray):
    """A float64 ``pyarrow.Array`` of ``values`` (one dimension, no nulls).

    Parameters
    ----------
    values : numpy.ndarray
        The values.

    Returns
    -------
    pyarrow.Array
        Over a contiguous float64 copy of ``values`` (their own buffer where they
        are one already).

    Notes
    -----
    Built from the values' buffer (``pyarrow.Array.from_buffers``) rather than by
    ``pyarrow.array``, which imports pandas on its first call (where pandas is
    installed) to ask whether the input is a pandas type: some 0.3-0.5 s of CPU in a
    sweep's worker that never uses pandas (``benchmarks/sweep_scaling.py``).
    """
    import pyarrow as pa

    data = np.ascontiguousarray(values, dtype=np.float64)
    return pa.Array.from_buffers(pa.float64(), len(data), [None, pa.py_buffer(data)])


def _validity(values) -> tuple:
    """The validity bitmap of ``values`` (None entries invalid) as a ``pyarrow`` buffer,
    None when every entry is valid, and the number of None entries."""
    import pyarrow as pa

    valid = np.fromiter((v is not None for v in values), dtype=bool, count=len(values))
    nulls = len(valid) - int(valid.sum())
    return (pa.py_buffer(np.packbits(valid, bitorder="little")) if nulls else None), nulls


def string_array(strings):
    """A ``pyarrow.Array`` of type string of ``strings`` (None entries are nulls), built as
    ``float_array`` builds floats: from its validity, offsets and UTF-8 bytes
    (``pyarrow.Array.from_buffers``), without the pandas import of ``pyarrow.array``.

    Parameters
    ----------
    strings : sequence of str or None
        The values.

    Returns
    -------
    pyarrow.Array
        Of type ``pyarrow.string()``, ``len(strings)`` values.
    """
    import pyarrow as pa

    encoded = [b"" if s is None else s.encode("utf-8") for s in strings]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    validity, nulls = _validity(strings)
    return pa.Array.from_buffers(pa.string(), len(encoded),
                                 [validity, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))], null_count=nulls)


def int_array(values):
    """A ``pyarrow.Array`` of type int64 of ``values`` (None entries are nulls), from its
    buffers as ``string_array``.

    Parameters
    ----------
    values : sequence of int or None
        The values (within int64).

    Returns
    -------
    pyarrow.Array
        Of type ``pyarrow.int64()``.
    """
    import pyarrow as pa

    data = np.array([0 if v is None else v for v in values], dtype=np.int64)
    validity, nulls = _validity(values)
    return pa.Array.from_buffers(pa.int64(), len(data), [validity, pa.py_buffer(data)], null_count=nulls)


def float_values(column) -> np.ndarray:
    """The values of a float64 ``pyarrow`` column without nulls as a numpy array: its
    chunks' data buffers read in place (``numpy.frombuffer``), joined where there are
    several; other columns through ``to_numpy``.

    Parameters
    ----------
    column : pyarrow.Array or pyarrow.ChunkedArray
        The column.

    Returns
    -------
    numpy.ndarray
        float64, one dimension (read-only where it is a single chunk's buffer).

    Notes
    -----
    The reverse of ``float_array``: ``to_numpy`` imports pandas on its first call (as
    ``pyarrow.array`` does), some 0.3-0.5 s of CPU in a sweep's process, which reads
    every run's results file back (``read_arrow``) and never uses pandas.
    """
    import pyarrow as pa

    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    if column.type != pa.float64() or column.null_count:
        return np.asarray(column.to_numpy(zero_copy_only=False), float)
    parts = [np.frombuffer(c.buffers()[1], dtype=np.float64, count=len(c), offset=8 * c.offset) for c in chunks]
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.zeros(0)


def read_arrow(path: Path) -> dict[str, np.ndarray] | None:
    """The rows of a ``write_arrow`` file, as results.csv reads back.

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    dict or None
        ``{"time": t, name: values, ...}`` (float64 arrays, time first, then the columns
        in their order), None without a readable file. The values are those that
        results.csv reads back as with pyarrow's CSV reader (``as_read``: done by
        ``write_arrow``, which says so in the file's metadata; here for another file).
    """
    import pyarrow as pa

    try:
        with pa.OSFile(str(path)) as fh:
            table = pa.ipc.open_file(fh).read_all()
    except (OSError, pa.ArrowInvalid):
        return None
    columns = {name: float_values(table.column(name)) for name in table.column_names}
    if (table.schema.metadata or {}).get(_AS_READ) == b"1":
        return columns
    return as_read(columns)


def _as_csv_reads(col: np.ndarray) -> np.ndarray:
    """A float64 column as results.csv reads back: NaN as the one NaN the text "nan"
    parses to, and a column whose every value is written as an integer literal read
    as integers (the CSV reader's type), so -0 as 0; every other value as it is (the
    file's text is round-trip exact)."""
    nan = np.isnan(col)
    if nan.any():
        return np.where(nan, np.nan, col)
    head = col[:64]  # most columns have a fraction early on: no whole-column test then
    if not np.array_equal(head, np.trunc(head)):
        return col
    if not (np.isfinite(col).all() and np.array_equal(col, np.trunc(col))):
        return col
    if not col.any():  # zeros: "0" and "-0"
        return col + 0.0
    distinct = np.unique(col)
    text = csv_rows(distinct, np.zeros((len(distinct), 0)), []).split()
    return col + 0.0 if all(line.lstrip(b"-").isdigit() for line in text) else col


def csv_header(names) -> bytes:
    """The header line of results.csv: ``time`` and the column names (csv.writer quoting).

    Parameters
    ----------
    names : sequence of str
        Column names after time.

    Returns
    -------
    bytes
        The line, UTF-8, ending in ``\\n``.
    """
    line = io.StringIO()
    csv.writer(line, lineterminator="\n").writerow(["time"] + list(names))
    return line.getvalue().encode("utf-8")


def csv_rows(time, values, names, text: dict | None = None) -> bytes:
    """Rows of results.csv (see ``write_csv``).

    Parameters
    ----------
    time : numpy.ndarray
        (n,) times [s].
    values : numpy.ndarray
        (n, len(names)) float64.
    names : sequence of str
        Column names.
    text : dict, optional
        ``{name: list of str}``: the String columns' values (their ``values`` column is ignored).

    Returns
    -------
    bytes
        The n lines, each ending in ``\\n`` (empty for n = 0).
    """
    import pyarrow as pa
    from pyarrow import csv as pa_csv

    time = np.asarray(time, float)
    if not len(time):
        return b""
    values, text = np.asarray(values, float), text or {}
    cols = [float_array(time)] + [string_array(text[n]) if n in text else float_array(values[:, j])
                                  for j, n in enumerate(names)]
    sink = pa.BufferOutputStream()
    pa_csv.write_csv(pa.Table.from_arrays(cols, names=[f"c{j}" for j in range(len(cols))]), sink,
                     pa_csv.WriteOptions(include_header=False))
    return sink.getvalue().to_pybytes()


class ResultsStream:
    """results.csv written while the run goes: the header at once, each block of rows
    as it is recorded, into the temporary file of ``atomic_write`` (``.results.csv.<pid>.<hex>.tmp``);
    ``commit`` renames it into place.

    Each block goes to the file in one ``write`` system call of whole lines, so a run
    that is killed leaves every row up to its last block complete in the temporary file
    (a SIGKILL that lands inside that call can cut the rows of the block being
    written: Linux ends a regular-file write early at a page for a fatal signal).

    Parameters
    ----------
    path : Path
        Final file name.
    names : sequence of str
        Column names after time.

    Raises
    ------
    OutputError
        The temporary file cannot be created or written (one line naming ``path``).
    """

    def __init__(self, path: Path, names):
        from pyarrow import csv as _  # noqa: F401  imported before the run steps, not in its first chunk

        self.path, self.names = Path(path), list(names)
        self.tmp: Path | None = _temporary(self.path)
        self.rows = 0
        try:
            self.fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except OSError as e:
            self.tmp = None
            raise OutputError(f"cannot write {self.path} ({e.strerror or e})") from None
        self._write(csv_header(self.names))

    def write(self, time, values, text: dict | None = None) -> None:
        """Append rows (``csv_rows``).

        Parameters
        ----------
        time, values, text
            As ``csv_rows``.
        """
        self._write(csv_rows(time, values, self.names, text))
        self.rows += len(time)

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self.fd, view):]
        except OSError as e:
            self.abort()
            raise OutputError(f"cannot write {self.path} ({e.strerror or e})") from None

    def commit(self) -> None:
        """fsync the temporary file (but inside ``unsynced``) and rename it to ``path``.
        Raises OutputError."""
        try:
            _fsync(self.fd)
            os.close(self.fd)
            self.fd = -1
            os.replace(self.tmp, self.path)
            self.tmp = None
        except OSError as e:
            self.abort()
            raise OutputError(f"cannot write {self.path} ({e.strerror or e})") from None

    def abort(self) -> None:
        """Close and remove the temporary file (nothing is left); never raises."""
        if self.fd >= 0:
            try:
                os.close(self.fd)
            except OSError:  # pragma: no cover - already closed by the system
                pass
            self.fd = -1
        if self.tmp is not None:
            try:
                os.unlink(self.tmp)
            except OSError:
                pass
            self.tmp = None


def metrics(result) -> dict:
    """Per recorded column: final value, min, max and max |value|.

    Parameters
    ----------
    result : cosim.master.Result
        The recorded trajectories.

    Returns
    -------
    dict
        ``{column: {"final", "min", "max", "max_abs"}}`` in the column's SI unit;
        NaN values are ignored by min/max, a column without a finite value gives None.
    """
    out = {}
    text = getattr(result, "text", {}) or {}
    # the columns as rows of one contiguous copy: a strided column costs each reduction
    # some three times as much (0.5 against 0.2 ms for 7 columns of 20,001 rows)
    columns = np.ascontiguousarray(np.asarray(result.values, float).T)
    for j, name in enumerate(result.names):
        if name in text:  # a String column: its last value
            out[name] = {"final": text[name][-1] if text[name] else None}
            continue
        col = columns[j]
        if len(col):
            lo, hi = col.min(), col.max()  # NaN if there is one
            if math.isfinite(lo) and math.isfinite(hi):
                out[name] = {"final": _num(col[-1]), "min": _num(lo), "max": _num(hi),
                             "max_abs": _num(max(abs(lo), abs(hi)))}
                continue
        fin = col[np.isfinite(col)]
        if len(col) == 0 or len(fin) == 0:
            out[name] = {"final": _num(col[-1]) if len(col) else None, "min": None, "max": None, "max_abs": None}
            continue
        out[name] = {
            "final": _num(col[-1]),
            "min": _num(np.min(fin)),
            "max": _num(np.max(fin)),
            "max_abs": _num(np.max(np.abs(fin))),
        }
    return out


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def json_safe(obj):
    """A copy of ``obj`` that ``json.dump(..., allow_nan=False)`` accepts.

    Parameters
    ----------
    obj : any
        Nested dicts, lists, tuples, numbers (Python or numpy), strings, paths, None.

    Returns
    -------
    any
        The same structure with numpy scalars as Python numbers, non-finite floats as
        None, tuples as lists and paths as strings.
    """
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _num(obj)
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def write_summary(path: Path, summary: dict) -> None:
    """Write summary.json (atomically; non-finite numbers as null).

    Parameters
    ----------
    path : Path
        File to write.
    summary : dict
        The run's summary.

    """
    text = json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda fh: fh.write(text))


def display_scale(unit: str | None, display_units: dict) -> tuple[str, float]:
    """The display unit and factor of ``unit``.

    Parameters
    ----------
    unit : str or None
        SI unit of a column.
    display_units : dict
        ``{unit: (display unit, factor)}`` from ``[output] display_units``.

    Returns
    -------
    (str, float)
        Display unit ("" when unitless) and the factor to multiply SI values by
        (1.0 when the unit is not mapped).
    """
    if unit and unit in display_units:
        du, f = display_units[unit]
        return str(du), float(f)
    return unit or "", 1.0


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else f"{name} [-]"


def _held(r: np.ndarray) -> np.ndarray:
    """The reference as the loop applies it: the value at t_n is held over
    [t_n, t_n+1), and the sample at the stop time is never applied, so the last
    point repeats the one before (a square wave does not drop at the end)."""
    r = np.array(r, float)
    if len(r) > 1:
        r[-1] = r[-2]
    return r


def _integer_axis(ax, col: np.ndarray, typ: str) -> None:
    from matplotlib.ticker import MaxNLocator

    fin = col[np.isfinite(col)]
    lo, hi = (float(fin.min()), float(fin.max())) if len(fin) else (0.0, 1.0)
    if typ == "Boolean":
        ax.set_ylim(-0.2, 1.2)
        ax.set_yticks([0, 1])
        ax.set_yticklabels(["false", "true"])
    else:
        ax.set_ylim(lo - 0.5, hi + 0.5)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True, nbins=6))


def signals_figure(result, names, *, units: dict | None = None, display_units: dict | None = None):
    """One figure of recorded columns, a subplot each, sharing the time axis.

    Parameters
    ----------
    result : cosim.master.Result
        The recorded trajectories.
    names : sequence of str
        The columns to draw, in order (each a name of ``result.names``).
    units : dict, optional
        ``{column: unit}`` overriding ``result.units``.
    display_units : dict, optional
        ``{unit: (display unit, factor)}``; default no scaling.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (no pyplot: nothing global, no GUI backend).
    """
    from matplotlib.figure import Figure

    units = units or {}
    display_units = display_units or {}
    t = result.time
    fig = Figure(figsize=(8, 1.6 * len(names) + 0.8))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        j = result.names.index(name)
        typ = result.types[j]
        du, f = display_scale(units.get(name, result.units[j]), display_units)
        col = np.asarray(result.values[:, j], float)
        if typ != "Real":
            ax.plot(t, col, lw=1.0, drawstyle="steps-post")
            _integer_axis(ax, col, typ)
        else:
            y = _held(col) if name.startswith("signal.") else col
            ax.plot(t, y * f if f != 1.0 else y, lw=1.0,
                    drawstyle="steps-post" if name.startswith("signal.") else "default")
        ax.set_ylabel(_label(name, du), fontsize=8, rotation=0, ha="right", va="center")
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def envelope_figure(chk: dict, time, bounds: tuple, *, display_units: dict | None = None):
    """The figure of one envelope check: variable, held reference, bounds, worst violation.

    Parameters
    ----------
    chk : dict
        The evaluated check (``cosim.checks.evaluate``).
    time : numpy.ndarray
        The communication points [s].
    bounds : tuple
        ``(lower, upper, reference, variable)`` arrays in SI units on ``time``.
    display_units : dict, optional
        ``{unit: (display unit, factor)}``; default no scaling.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    from matplotlib.figure import Figure

    lo, hi, r, x = bounds
    n = len(x)
    tt = time[:n]
    du, f = display_scale(chk.get("unit") or None, display_units or {})
    fig = Figure(figsize=(8, 5.2), layout="constrained")
    ax = fig.subplots()
    ax.fill_between(tt, lo[:n] * f, hi[:n] * f, color="0.85", label="envelope (T_L, T_U)")
    ax.plot(tt, _held(r[:n]) * f, "k--", lw=0.8, drawstyle="steps-post", label=f"reference {chk['signal']}")
    ax.plot(tt, np.asarray(x) * f, "C0", lw=1.2, label=chk["variable"])
    mv, tv = chk.get("max_violation"), chk.get("time_of_max_violation")
    if mv is not None and tv is not None and mv > 0 and n:
        iv = int(np.argmin(np.abs(tt - tv)))
        ax.plot([tv], [x[iv] * f], "o", mfc="none", mec="C3", ms=9,
                label=f"worst violation {mv * f:.3g} {du} at {tv:.3g} s")
    state = {"passed": "inside", "failed": "OUTSIDE", "incomplete": "INCOMPLETE"}.get(
        chk.get("status"), "inside" if chk.get("passed") else "OUTSIDE")
    viol = f"{mv * f:.3g} {du}".strip() if mv is not None else "n/a"
    ax.set_title(f"{chk['name']}: {state}, max violation {viol} "
                 f"(tolerance {chk['tolerance'] * f:.3g} {du})".replace(" )", ")"), fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(_label(chk["variable"], du))
    ax.grid(True, lw=0.3)
    fig.legend(fontsize=8, loc="outside lower center", ncols=2)  # a fixed place: no loc="best" search
    return fig


def bounds_figure(chk: dict, time, x, *, display_units: dict | None = None):
    """The figure of one bounds check: the variable, its limits from ``t_start`` on, the
    worst violation.

    Parameters
    ----------
    chk : dict
        The evaluated check (``cosim.checks.evaluate``): ``min``, ``max``, ``t_start``.
    time : numpy.ndarray
        The recorded points [s].
    x : numpy.ndarray
        The variable at ``time``, in its SI unit.
    display_units : dict, optional
        ``{unit: (display unit, factor)}``; default no scaling.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    from matplotlib.figure import Figure

    du, f = display_scale(chk.get("unit") or None, display_units or {})
    x = np.asarray(x, float)
    fig = Figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.subplots()
    ax.plot(time, x * f, "C0", lw=1.2, label=chk["variable"])
    if len(time):
        t_from = max(float(time[0]), float(chk["t_start"]) if chk.get("t_start") is not None else -math.inf)
        for key, style in (("min", "C3--"), ("max", "C3-.")):
            if chk.get(key) is not None:
                ax.plot([t_from, float(time[-1])], [chk[key] * f] * 2, style, lw=0.9,
                        label=f"{key} {chk[key] * f:.4g} {du}".strip())
    mv, tv = chk.get("max_violation"), chk.get("time_of_max_violation")
    if mv is not None and tv is not None and mv > 0 and len(time):
        iv = int(np.argmin(np.abs(time - tv)))
        ax.plot([tv], [x[iv] * f], "o", mfc="none", mec="C3", ms=9,
                label=f"worst violation {mv * f:.3g} {du} at {tv:.3g} s")
    state = {"passed": "inside", "failed": "OUTSIDE", "incomplete": "INCOMPLETE"}.get(chk.get("status"), "")
    viol = f"{mv * f:.3g} {du}".strip() if mv is not None else "n/a"
    ax.set_title(f"{chk['name']}: {state}, max violation {viol} "
                 f"(tolerance {chk['tolerance'] * f:.3g} {du})".replace(" )", ")"), fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(_label(chk["variable"], du))
    ax.grid(True, lw=0.3)
    fig.legend(fontsize=8, loc="outside lower center", ncols=2)
    return fig


#: Columns per signals figure.
PER_FIGURE = 12


def plot(directory: Path, result, checks: list[dict], envelopes: dict, *,
         units: dict | None = None, display_units: dict | None = None,
         tick: Callable | None = None, return_figures: bool = False):
    """PNG figures: the recorded numeric columns (a subplot each, up to ``PER_FIGURE``
    per figure, ``signals_figure``; String columns are in results.csv only) and one
    figure per check (``check_<i>_envelope.png``, ``envelope_figure``;
    ``check_<i>_bounds.png``, ``bounds_figure``).

    Parameters
    ----------
    directory : Path
        Output folder.
    result : cosim.master.Result
        The recorded trajectories.
    checks : list of dict
        Evaluated checks (``cosim.checks.evaluate``).
    envelopes : dict
        ``{check name: (lower, upper, reference, variable)}`` arrays in SI units on
        ``result.time``.
    units : dict, optional
        ``{column: unit}`` overriding ``result.units`` (signals take the unit of the
        input they drive).
    display_units : dict, optional
        ``{unit: (display unit, factor)}``; default no scaling.
    tick : callable, optional
        Called with no argument after each figure (progress).
    return_figures : bool
        Keep the figures open and return them as well (tests read labels back).

    Returns
    -------
    list of str, or (list of str, list of Figure)
        The file names written (and the figures when ``return_figures``).
    """
    files, figs = [], []

    def save(fig, fname):
        atomic_write(directory / fname, lambda fh: fig.savefig(fh, format="png", dpi=100), mode="wb")
        files.append(fname)
        if return_figures:
            figs.append(fig)
        if tick:
            tick()

    numeric = [n for j, n in enumerate(result.names) if result.types[j] != "String"]
    for k in range(0, len(numeric), PER_FIGURE):
        fig = signals_figure(result, numeric[k:k + PER_FIGURE], units=units, display_units=display_units)
        save(fig, "signals.png" if k == 0 else f"signals_{k // PER_FIGURE + 1}.png")
    for i, chk in enumerate(checks):
        if chk["name"] in envelopes:
            fig = envelope_figure(chk, result.time, envelopes[chk["name"]], display_units=display_units)
            save(fig, f"check_{i + 1}_envelope.png")
        elif chk["kind"] == "bounds" and chk["variable"] in result.names:
            fig = bounds_figure(chk, result.time, result[chk["variable"]], display_units=display_units)
            save(fig, f"check_{i + 1}_bounds.png")
    return (files, figs) if return_figures else files
