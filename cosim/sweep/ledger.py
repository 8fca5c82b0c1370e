"""The run ledger of a sweep: one SQLite file (``runs.sqlite``) in its results directory.

One row per run of the sweep (table ``runs``): ``run_id`` (primary key), ``idx``,
``run_values`` and ``overrides`` (canonical JSON), ``base_sha256`` (of the base
scenario's text), ``status`` ("pending" until a run's result is recorded, then one
of the statuses of ``cosim.sweep.execute``), ``error`` (one line), ``attempts``,
``process_wall_time`` and ``process_cpu_time`` [s], ``summary`` (the master's summary
of the run as JSON: its checks and metrics), ``finished`` (Unix time the result was
recorded), ``invocation`` (the sweep invocation that recorded it) and where its traces
are in the trace dataset (``traces``: the part file, ``trace_group``: its row group;
NULL until written, ``cosim.sweep.dataset``). Table ``meta`` holds ``format``
(``FORMAT``).

The file is in WAL mode: the processes of the runs write their own results while
the sweep reads and writes (``busy_timeout`` makes a writer wait for another instead
of failing), and every write is one transaction, so a sweep killed at any moment
leaves a consistent ledger: a run's row holds its last recorded result or nothing
new. (WAL needs the file on a local file system, not a network share; a Dask sweep
writes it from the sweep's own process only.)
"""
from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from .spec import canonical_json

__all__ = ["LEDGER", "FORMAT", "PENDING", "TRACED", "LedgerError", "connect", "Ledger", "record", "recording",
           "fetch", "kept"]

LEDGER = "runs.sqlite"
FORMAT = "eha-sweep-ledger-1"
PENDING = "pending"
#: statuses whose runs recorded traces (written to the trace dataset, ``cosim.sweep.dataset``)
TRACED = ("ok", "check_failed", "fmu_error")
#: milliseconds a writer waits for another one before SQLite gives up
BUSY_MS = 60_000

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    idx INTEGER NOT NULL,
    run_values TEXT NOT NULL,
    overrides TEXT NOT NULL,
    base_sha256 TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'pending',
    error TEXT NOT NULL DEFAULT '',
    attempts INTEGER NOT NULL DEFAULT 0,
    process_wall_time REAL,
    process_cpu_time REAL,
    summary TEXT,
    finished REAL,
    invocation TEXT,
    traces TEXT,
    trace_group INTEGER
);
CREATE INDEX IF NOT EXISTS runs_status ON runs (status);
"""

#: the marker fields (``cosim.sweep.execute.write_marker``) and their columns
_MARKER_COLUMNS = ("status", "error", "attempts", "process_wall_time", "process_cpu_time", "summary", "invocation")


class LedgerError(OSError):
    """The ledger cannot be opened or is not a sweep ledger: str(err) is one line naming the file."""


def connect(path) -> sqlite3.Connection:
    """An open connection to the ledger at ``path`` (created with its tables when missing).

    Parameters
    ----------
    path : str or Path
        The ``runs.sqlite`` file.

    Returns
    -------
    sqlite3.Connection
        In WAL mode, ``synchronous=NORMAL`` (a commit is durable once the WAL is
        checkpointed; a killed process loses no committed transaction), autocommit off.
    """
    try:
        con = sqlite3.connect(str(path), timeout=BUSY_MS / 1000, isolation_level=None)
        con.execute(f"PRAGMA busy_timeout = {BUSY_MS}")
        con.execute("PRAGMA journal_mode = WAL")
        con.execute("PRAGMA synchronous = NORMAL")
        con.executescript(_SCHEMA)
        con.execute("INSERT OR IGNORE INTO meta VALUES ('format', ?)", (FORMAT,))
        fmt = con.execute("SELECT value FROM meta WHERE key = 'format'").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        raise LedgerError(f"{path}: not a sweep ledger ({exc})") from None
    if fmt != FORMAT:
        con.close()
        raise LedgerError(f"{path}: ledger format {fmt!r}, this eha-sweep reads {FORMAT!r}")
    return con


def _summary_text(summary) -> str | None:
    return None if summary is None else json.dumps(summary, separators=(",", ":"), allow_nan=True)


#: this process's connection to the ledger it last wrote, (pid, path) -> connection (a
#: forked child opens its own)
_OPEN: dict = {}
_OPEN_LOCK = threading.RLock()


def _shared(path) -> sqlite3.Connection:
    """This process's connection to the ledger at ``path``, kept open for the next call
    (opening one costs the schema check, about a millisecond); the connection to
    another ledger it held before is closed (those a fork inherited from its parent are
    left alone: not ours to close). Called with ``_OPEN_LOCK`` held."""
    key = (os.getpid(), str(path))
    con = _OPEN.get(key)
    if con is None:
        for old in [k for k in _OPEN if k[0] == key[0]]:
            _OPEN.pop(old).close()
        con = _OPEN[key] = connect(path)
        con.row_factory = sqlite3.Row
    return con


def record(path, marker: dict, summary: dict | None = None) -> None:
    """Record one run's result (its marker fields and the master's summary) in one transaction.

    Parameters
    ----------
    path : str or Path
        The ledger file.
    marker : dict
        ``run_id`` and the fields of ``cosim.sweep.execute.write_marker``.
    summary : dict, optional
        The master's summary of the run.
    """
    with _OPEN_LOCK:
        _upsert(_shared(path), marker, summary)


@contextlib.contextmanager
def recording(path):
    """The ``record`` calls of this thread inside go into one transaction on the ledger
    at ``path``, committed at the end (rolled back, nothing recorded, when the block
    raises): the sweep's process records a batch of arriving results at once, one
    commit for all. Other threads' calls wait until it ends.

    Parameters
    ----------
    path : str or Path
        The ledger file.
    """
    with _OPEN_LOCK:
        con = _shared(path)
        con.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            con.execute("ROLLBACK")
            raise
        con.execute("COMMIT")


def _upsert(con: sqlite3.Connection, marker: dict, summary) -> None:
    row = {
        "run_id": marker["run_id"], "idx": marker["index"], "run_values": canonical_json(marker["values"]),
        "overrides": canonical_json(marker["overrides"]), "base_sha256": marker["base_sha256"],
        "status": marker["status"], "error": marker.get("error", ""), "attempts": marker.get("attempts", 1),
        "process_wall_time": marker.get("process_wall_time"), "process_cpu_time": marker.get("process_cpu_time"),
        "summary": _summary_text(summary), "invocation": marker.get("invocation"), "finished": time.time(),
    }
    cols = ", ".join(row)
    marks = ", ".join(f":{c}" for c in row)
    # a new result: its traces are not written yet
    updates = ", ".join(f"{c} = excluded.{c}" for c in row if c != "run_id") + ", traces = NULL, trace_group = NULL"
    con.execute(f"INSERT INTO runs ({cols}) VALUES ({marks}) ON CONFLICT (run_id) DO UPDATE SET {updates}", row)


def _marker(row: sqlite3.Row) -> dict:
    out = {k: row[k] for k in _MARKER_COLUMNS if k != "summary"}
    out.update(run_id=row["run_id"], index=row["idx"], values=json.loads(row["run_values"]),
               overrides=json.loads(row["overrides"]), base_sha256=row["base_sha256"])
    return out


def fetch(path, run_id: str, invocation: str | None = None) -> dict | None:
    """The marker of one run as recorded, optionally only when ``invocation`` recorded it.

    Parameters
    ----------
    path : str or Path
        The ledger file.
    run_id : str
        The run.
    invocation : str, optional
        Only a result recorded by this invocation counts (None: any result).

    Returns
    -------
    dict or None
        The marker fields; None for a run without a result (pending, absent, or of
        another invocation).
    """
    with _OPEN_LOCK:
        row = _shared(path).execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()
    if row is None or row["status"] == PENDING or (invocation is not None and row["invocation"] != invocation):
        return None
    return _marker(row)


def kept(row, task: dict, rerun_failed: bool = False) -> bool:
    """Whether a run's recorded result stands for ``task`` (a resumed sweep keeps it).

    Parameters
    ----------
    row : sqlite3.Row or None
        The run's ledger row (``Ledger.results`` or ``Ledger.outcomes``).
    task : dict
        The task (``cosim.sweep.execute.make_task``).
    rerun_failed : bool
        Count only passed runs (status "ok") as done.

    Returns
    -------
    bool
        False for a run without a result, a stale one (other overrides or base
        scenario), an interrupted one, and with ``rerun_failed`` one that did not pass.
    """
    if row is None or row["overrides"] != canonical_json(task["overrides"]) or row["base_sha256"] != task[
            "base_sha256"]:
        return False
    status = row["status"]
    return status not in (PENDING, "interrupted") and not (rerun_failed and status != "ok")


class Ledger:
    """The sweep's own connection to its ledger (the runs' processes use ``record``).

    Parameters
    ----------
    path : str or Path
        The ``runs.sqlite`` file (created when missing).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.con = connect(self.path)
        self.con.row_factory = sqlite3.Row

    def close(self) -> None:
        """Close the connection (a checkpoint folds the WAL into the file)."""
        self.con.close()

    def plan(self, tasks: Iterable[dict]) -> None:
        """Enter every task's run as pending (parameters, overrides, base digest);
        runs already in the ledger are left as they are.

        Parameters
        ----------
        tasks : iterable of dict
            The tasks (``cosim.sweep.execute.make_task``).
        """
        known = {r[0] for r in self.con.execute("SELECT run_id FROM runs")}
        rows = ((t["run_id"], t["index"], canonical_json(t["values"]), canonical_json(t["overrides"]),
                 t["base_sha256"]) for t in tasks if t["run_id"] not in known)
        with self.con:
            self.con.execute("BEGIN")
            self.con.executemany("INSERT OR IGNORE INTO runs (run_id, idx, run_values, overrides, base_sha256) "
                                 "VALUES (?, ?, ?, ?, ?)", rows)

    def results(self) -> dict[str, sqlite3.Row]:
        """Every run that has a result: run id -> its row.

        Returns
        -------
        dict
            The rows (``sqlite3.Row``, columns of the module docs).
        """
        cur = self.con.execute("SELECT * FROM runs WHERE status != ?", (PENDING,))
        return {r["run_id"]: r for r in cur}

    def outcomes(self) -> dict[str, sqlite3.Row]:
        """Every run that has a result, with what ``kept`` reads of it (status, overrides,
        base digest; not the summaries, some kilobytes a run).

        Returns
        -------
        dict
            run id -> row (``sqlite3.Row``).
        """
        cur = self.con.execute("SELECT run_id, status, overrides, base_sha256 FROM runs WHERE status != ?", (PENDING,))
        return {r["run_id"]: r for r in cur}

    def rows(self, run_ids: Iterable[str]) -> dict[str, sqlite3.Row]:
        """The rows of ``run_ids`` that are in the ledger (pending ones too).

        Parameters
        ----------
        run_ids : iterable of str
            The runs.

        Returns
        -------
        dict
            run id -> row.
        """
        want = set(run_ids)
        return {r["run_id"]: r for r in self.con.execute("SELECT * FROM runs") if r["run_id"] in want}

    def summary(self, run_id: str) -> dict | None:
        """The master's summary of one run as recorded.

        Parameters
        ----------
        run_id : str
            The run.

        Returns
        -------
        dict or None
            The summary; None for a run without one (pending, errored, absent).
        """
        row = self.con.execute("SELECT summary FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        return json.loads(row[0]) if row is not None and row[0] else None

    def record(self, marker: dict, summary: dict | None = None) -> None:
        """``record`` on this connection.

        Parameters
        ----------
        marker : dict
            The run's marker fields.
        summary : dict, optional
            The master's summary of the run.
        """
        _upsert(self.con, marker, summary)

    def untraced(self) -> list[str]:
        """The finished runs whose traces are not in the dataset yet.

        Returns
        -------
        list of str
            Their run ids, in index order.
        """
        marks = ", ".join("?" * len(TRACED))
        cur = self.con.execute(f"SELECT run_id FROM runs WHERE status IN ({marks}) AND traces IS NULL ORDER BY idx",
                               TRACED)
        return [r[0] for r in cur]

    def set_traces(self, placed: Iterable[tuple[str, str, int]]) -> None:
        """Record where runs' traces were written, in one transaction.

        Parameters
        ----------
        placed : iterable of (run_id, part file name, row group)
            The runs of one part file of the dataset (part "" for a run that
            recorded no traces).
        """
        with self.con:
            self.con.execute("BEGIN")
            self.con.executemany("UPDATE runs SET traces = ?, trace_group = ? WHERE run_id = ?",
                                 ((part, group, rid) for rid, part, group in placed))

    def places(self) -> dict[str, tuple[str, int]]:
        """Where every run with traces has them.

        Returns
        -------
        dict
            run id -> ``(part file name, row group)``.
        """
        cur = self.con.execute("SELECT run_id, traces, trace_group FROM runs WHERE traces IS NOT NULL AND traces != ''")
        return {r[0]: (r[1], int(r[2])) for r in cur}

    def where(self, run_id: str) -> tuple[str, int] | None:
        """The part file and row group holding a run's traces.

        Parameters
        ----------
        run_id : str
            The run.

        Returns
        -------
        tuple or None
            ``(part file name, row group)``; None when the run has no traces.
        """
        row = self.con.execute("SELECT traces, trace_group FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        return None if row is None or not row[0] else (row[0], int(row[1]))
