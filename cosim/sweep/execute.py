"""Running one sweep run, and what a run leaves: the run directory and its marker.

Every run is one call of the master (``cosim.run.run_file``, or the sweep's
``--runner``) through ``execute``, in a worker process: a run that crashes its
process (an FMU aborting, say) takes down nothing but itself. The workers are those
of a local process pool (``cosim.sweep.pool``) or of a dask.distributed cluster
(``cosim.sweep.dask_exec``, whose tasks run ``python -m cosim.sweep.execute TASK.json``,
``main`` here).

A run's result, its *marker*, is written last (``write_marker``), by the run's own
process or by the sweep for a run whose process died: the run's id, index, dimension
values, overrides, the SHA-256 of the base scenario text, its status, the error
message, timings and the invocation that ran it, as one transaction in the sweep's
run ledger (``cosim.sweep.ledger``, with the master's summary), or as
``sweep_run.json`` in the scratch run directory of a Dask worker (the sweep records
it). The run directory holds the master's outputs (``summary.json`` among them) and
what the run printed (``run.log``, when anything). Statuses: those of the master's
summary ("ok", "check_failed", "fmu_error", and "interrupted" when the master stopped
early on a signal), "error" when the runner raised, the run timed out or its process
died (after ``retries`` further attempts), and "interrupted" when the sweep stopped it.

A full disk (no space or quota left, ``StorageFull``) is no outcome of a run: the run's
process records no marker and ends with ``EXIT_STORAGE``, the sweep stops its other
runs (recorded as interrupted) and raises, so that every run it touched stays
unfinished and a later invocation runs it again.
"""
from __future__ import annotations

import array
import contextlib
import errno
import functools
import hashlib
import importlib
import importlib.util
import json
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from ..output import OutputError, unsynced
from .signals import Interruption

__all__ = [
    "DEFAULT_RUNNER", "MARKER", "SUMMARY", "ERROR_STATUS", "INTERRUPTED", "Tally", "Tasks",
    "make_task", "read_marker", "resolve_runner", "write_marker", "execute",
    "default_workers", "file_digest", "main", "StorageFull",
    "EXIT_STORAGE", "check_runner",
]

DEFAULT_RUNNER = "cosim.run:run_file"
MARKER = "sweep_run.json"
SUMMARY = "summary.json"
ERROR_STATUS = "error"
INTERRUPTED = "interrupted"
#: exit status of a run's process that could not write its results for want of space
#: (the command line's exit status for "a result file could not be written")
EXIT_STORAGE = 4
_FULL = {errno.ENOSPC, errno.EDQUOT}


class StorageFull(OutputError):
    """No space (or quota) left where results go: str(err) is one line naming the file."""


def _full_disk(exc: BaseException) -> str | None:
    """The one-line message when ``exc`` (or the OSError it was raised from, as
    ``cosim.output``'s OutputError is) says the disk is full; None otherwise."""
    seen = exc
    while seen is not None:
        if isinstance(seen, StorageFull):
            return str(seen)
        if isinstance(seen, OSError) and seen.errno in _FULL:
            if isinstance(exc, OutputError):
                return str(exc)
            where = f" {seen.filename}" if seen.filename else ""
            return f"cannot write{where} ({seen.strerror or os.strerror(seen.errno)})"
        seen = seen.__cause__ or seen.__context__
    return None


@contextlib.contextmanager
def _storage():
    """A section whose OSError of a full disk becomes StorageFull."""
    try:
        yield
    except OSError as exc:
        full = _full_disk(exc)
        if full:
            raise StorageFull(full) from None
        raise


def file_digest(path) -> str:
    """SHA-256 of a file's bytes.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    str
        64 hex digits.
    """
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def make_task(run, base, out_dir, runner: str = DEFAULT_RUNNER, timeout: float | None = None,
              retries: int = 0, ledger=None, invocation: str | None = None, base_sha256: str | None = None,
              results: str = "csv", trace_interval: float | None = None, rank: dict | None = None) -> dict:
    """The JSON-able description of one run handed to a worker.

    Parameters
    ----------
    run : cosim.sweep.spec.Run
        The run (id, index, dimension values, overrides).
    base : str or Path
        The base scenario file.
    out_dir : str or Path
        The run's results directory.
    runner : str
        ``"module:function"`` called with ``run_file``'s signature.
    timeout : float, optional
        Seconds after which the run's process is killed (None: no limit).
    retries : int
        Further attempts when the run's process dies without a result.
    ledger : str or Path, optional
        The sweep's run ledger (``cosim.sweep.ledger``) the run's result goes to;
        None: a ``sweep_run.json`` marker in ``out_dir`` (a Dask worker's scratch run).
    invocation : str, optional
        The sweep invocation running it: only a result it recorded is the run's outcome.
    base_sha256 : str, optional
        The base file's digest, when the caller has it (default: computed).
    results : {"csv", "arrow"}
        The default runner's results file (``cosim.run.run_file``'s ``results``):
        "arrow" where the sweep does not keep the run's folder (it only reads the rows
        back into its trace dataset); the files of such a folder are written without
        fsync (``cosim.output.unsynced``): the ledger's record says that the run is done.
    trace_interval : float, optional
        The sweep's trace interval [s]: with ``results="arrow"`` the default runner's
        results file holds the rows at that interval only (``run_file``'s
        ``results_interval``), all the sweep keeps of them. None: every row.
    rank : dict, optional
        The sweep's worst runs' bound as the run starts
        (``cosim.sweep.ranking.WorstRuns.bound``): the default runner writes the run's
        report only where the run may rank among them (``cosim.sweep.ranking.may_rank``),
        the only runs whose folder the sweep keeps. None: the report is written.

    Returns
    -------
    dict
        The task.
    """
    return {
        "run_id": run.run_id,
        "index": run.index,
        "values": run.values,
        "overrides": run.overrides,
        "base": str(base),
        "base_sha256": base_sha256 or file_digest(base),
        "out_dir": str(out_dir),
        "runner": runner,
        "timeout": None if timeout is None else float(timeout),
        "retries": int(retries),
        "ledger": None if ledger is None else str(ledger),
        "invocation": invocation,
        "results": results,
        "trace_interval": None if trace_interval is None else float(trace_interval),
        "rank": rank,
    }


class Tasks(Sequence):
    """A sweep's tasks made from its runs when they are asked for: task k is
    ``make(runs[positions[k]])``. The sweep holds the runs' positions (none while it
    runs them all, 8 bytes a run otherwise) rather than a task dict a run (some 0.6
    kB): its memory does not grow with the number of runs. A slice is a list of tasks
    (a batch); ``subset`` picks some of them.

    Parameters
    ----------
    runs : sequence of cosim.sweep.spec.Run
        The runs (``cosim.sweep.spec.Runs``, or a list).
    make : callable
        ``make(run)`` -> the run's task (``make_task``).
    positions : sequence of int, optional
        The runs' positions in ``runs`` (default: all, in order).
    """

    def __init__(self, runs, make: Callable, positions=None):
        self.runs, self.make = runs, make
        self.positions = range(len(runs)) if positions is None else positions

    def __len__(self) -> int:
        return len(self.positions)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self.make(self.runs[p]) for p in self.positions[k]]
        return self.make(self.runs[self.positions[k]])

    def subset(self, picks) -> Tasks:
        """Some of these tasks.

        Parameters
        ----------
        picks : iterable of int
            Their positions in this sequence, in order.

        Returns
        -------
        Tasks
            The tasks at ``picks``.
        """
        return Tasks(self.runs, self.make, array.array("q", (self.positions[k] for k in picks)))


def read_marker(task: dict) -> dict | None:
    """The recorded result of ``task``: its ledger row when this invocation recorded
    it, else (a task without a ledger) the ``sweep_run.json`` of its run directory.

    Parameters
    ----------
    task : dict
        The task (``make_task``).

    Returns
    -------
    dict or None
        The marker, None when there is none (or it is unreadable).
    """
    if task.get("ledger"):
        from .ledger import fetch

        return fetch(task["ledger"], task["run_id"], task.get("invocation"))
    try:
        return json.loads((Path(task["out_dir"]) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def resolve_runner(spec: str) -> Callable:
    """The runner callable of ``spec``.

    Parameters
    ----------
    spec : str
        ``"package.module:function"`` or ``"path/to/file.py:function"``.

    Returns
    -------
    callable
        The function.
    """
    module_name, _, func = spec.rpartition(":")
    if not module_name or not func:
        raise ValueError(f"runner {spec!r}: expected 'module:function'")
    if module_name.endswith(".py"):
        name = "_sweep_runner_" + hashlib.sha1(module_name.encode()).hexdigest()[:8]
        module = sys.modules.get(name)
        if module is None:
            if not Path(module_name).is_file():
                raise FileNotFoundError(errno.ENOENT, "no such file", module_name)
            loader_spec = importlib.util.spec_from_file_location(name, module_name)
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[name] = module
            try:
                loader_spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
    else:
        module = importlib.import_module(module_name)
    return getattr(module, func)


def check_runner(spec: str) -> None:
    """Resolve a runner in this process so that a bad one is one line before any run.

    The default runner (``cosim.run:run_file``) is known good and is not imported here
    (the pool's workers import it).

    Parameters
    ----------
    spec : str
        ``"package.module:function"`` or ``"path/to/file.py:function"``.

    Raises
    ------
    ValueError
        One line naming the runner and what is wrong (no such module or file, no such
        function, importing it raised).
    """
    if spec == DEFAULT_RUNNER:
        return
    module_name, _, func = spec.rpartition(":")
    where = f"--runner {spec}"
    if not module_name or not func:
        raise ValueError(f"{where}: expected 'module:function' or 'file.py:function'")
    try:
        target = resolve_runner(spec)
    except FileNotFoundError:
        raise ValueError(f"{where}: no such file {module_name}") from None
    except ModuleNotFoundError as exc:
        raise ValueError(f"{where}: no module named {exc.name or module_name!r}") from None
    except AttributeError:
        raise ValueError(f"{where}: {module_name} has no function {func!r}") from None
    except Exception as exc:  # noqa: BLE001 - the user's module failed to import: one line
        raise ValueError(f"{where}: importing {module_name} raised {_one_line(f'{type(exc).__name__}: {exc}', 200)}"
                         ) from None
    if not callable(target):
        raise ValueError(f"{where}: {func!r} in {module_name} is not a function")


def _one_line(text: str, limit: int = 400) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, allow_nan=True), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


#: ``write_marker``'s default summary: the run directory's summary.json
_FROM_RUN_DIR = object()


def write_marker(task: dict, status: str, error: str = "", wall_time: float | None = None, *,
                 summary=_FROM_RUN_DIR, **extra) -> dict:
    """Record the run's result and return its marker: one transaction in the task's
    ledger (with the master's summary.json of the run directory, but for an error),
    or ``sweep_run.json`` in the run directory (atomically) for a task without one.

    Parameters
    ----------
    task : dict
        The task.
    status : str
        The run's status.
    error : str
        One-line error message ("" when none).
    wall_time : float, optional
        Wall time [s] of the run's process.
    summary : dict or None, optional
        The master's summary to record in the ledger (default: the run directory's
        summary.json, none for an error).
    **extra
        Further fields (``attempts``, ``process_cpu_time``).

    Returns
    -------
    dict
        The marker. Raises StorageFull when the disk is full (nothing is recorded).
    """
    marker = {
        "run_id": task["run_id"],
        "index": task["index"],
        "values": task["values"],
        "overrides": task["overrides"],
        "base": task["base"],
        "base_sha256": task["base_sha256"],
        "status": status,
        "error": error,
        "process_wall_time": wall_time,
        "invocation": task.get("invocation"),
        **extra,
    }
    out = Path(task["out_dir"])
    if task.get("ledger"):
        import sqlite3

        from .ledger import record

        if summary is _FROM_RUN_DIR:
            summary = None if status == ERROR_STATUS else _read_summary(out)
        try:
            record(task["ledger"], marker, summary)
        except sqlite3.OperationalError as exc:
            if "full" in str(exc):
                raise StorageFull(f"cannot write {task['ledger']} ({exc})") from None
            raise
        return marker
    with _storage():
        out.mkdir(parents=True, exist_ok=True)
        _write_json_atomic(out / MARKER, marker)
    return marker


def _read_summary(out: Path) -> dict | None:
    try:
        return json.loads((out / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def execute(task: dict) -> dict:
    """Run one task in this process (meant to be a fresh one); return and write its marker.

    Parameters
    ----------
    task : dict
        The task.

    Returns
    -------
    dict
        The marker. Never raises for a failing run: the error goes into the marker;
        but a full disk is no outcome of the run: StorageFull is raised and no marker
        is left, so that the run stays unfinished.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    out = Path(task["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    for stale in (MARKER, SUMMARY, "error.txt"):  # of an earlier attempt
        (out / stale).unlink(missing_ok=True)
    try:
        runner = resolve_runner(task["runner"])
        # the default runner writes the results file the sweep asks for; others their own
        kw = {"results": task["results"]} if task["runner"] == DEFAULT_RUNNER and task.get("results") else {}
        if kw.get("results") == "arrow" and task.get("trace_interval") is not None:
            kw["results_interval"] = task["trace_interval"]
        if kw and task.get("rank") is not None:
            from .ranking import may_rank

            kw["report"] = functools.partial(may_rank, task["rank"], index=task["index"])
        # a folder the sweep does not keep is scratch (no fsyncs): the record below says the run is done
        with unsynced() if task.get("results") == "arrow" else contextlib.nullcontext():
            summary = runner(task["base"], output=str(out), quiet=True, overrides=dict(task["overrides"]), **kw)
        if not isinstance(summary, dict):
            raise TypeError(f"runner returned {type(summary).__name__}, expected the summary dict")
        if not (out / SUMMARY).is_file():  # custom runners need not write it themselves
            _write_json_atomic(out / SUMMARY, summary)
        status, error = str(summary.get("status", "ok")), str(summary.get("error", "") or "")
    except BaseException as exc:  # noqa: BLE001 - a failed run is data, not a crash
        full = _full_disk(exc)
        if full:
            raise StorageFull(full) from None
        status = ERROR_STATUS
        error = _one_line(f"{type(exc).__name__}: {exc}")
        with _storage():
            (out / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
    return write_marker(task, status, _one_line(error), time.perf_counter() - t0,
                        process_cpu_time=time.process_time() - c0)


LOG = "run.log"


def _isolated(task: dict) -> dict:
    """``execute`` with this process's stdout/stderr going to the run's ``run.log``.

    Warnings and FMU chatter of hundreds of runs would bury the progress bar; the log
    keeps them with the run (deleted when empty). The process's own stdout and stderr
    are back in place when it returns (or raises StorageFull).
    """
    out = Path(task["out_dir"])
    log = out / LOG
    sys.stdout.flush()
    sys.stderr.flush()
    with _storage():
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    saved = os.dup(1), os.dup(2)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        return execute(task)
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError):  # a full disk loses the log's tail, nothing else
                stream.flush()
        for fd, saved_fd in zip((1, 2), saved):
            os.dup2(saved_fd, fd)
            os.close(saved_fd)
        if log.stat().st_size == 0:
            log.unlink()


class Tally:
    """What one invocation did, counted as runs stop (thread-safe).

    Attributes: ``started`` (run ids whose process started), ``attempts`` (processes
    started, retries included), ``interrupted`` (run ids the sweep stopped), ``retried``
    (run ids run more than once after their process died), ``walls`` (run id -> wall
    time [s] from the run's start in its worker to having its marker, local pool only).
    ``Tally()`` takes no parameters and starts at zero.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self.started: set[str] = set()
        self.attempts = 0
        self.interrupted: set[str] = set()
        self.retried: set[str] = set()
        self.walls: dict[str, float] = {}

    def wall(self, run_id: str, seconds: float) -> None:
        """Record the wall time of a run.

        Parameters
        ----------
        run_id : str
            The run.
        seconds : float
            Its wall time [s].
        """
        with self._lock:
            self.walls[run_id] = seconds

    def start(self, run_id: str) -> None:
        """Count a started process of a run (a second start of the same run is a retry).

        Parameters
        ----------
        run_id : str
            The run.
        """
        with self._lock:
            self.attempts += 1
            if run_id in self.started:
                self.retried.add(run_id)
            self.started.add(run_id)

    def interrupt(self, run_id: str) -> None:
        """Record a run the sweep stopped.

        Parameters
        ----------
        run_id : str
            The run.
        """
        with self._lock:
            self.interrupted.add(run_id)


def _interrupted(task: dict, t0: float, tally: Tally) -> dict:
    tally.interrupt(task["run_id"])
    return write_marker(task, INTERRUPTED, "stopped by the sweep's interruption", time.perf_counter() - t0)


def default_workers() -> int:
    """The number of cores this process may use.

    Returns
    -------
    int
        At least 1.
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover
        return max(1, os.cpu_count() or 1)


def _hold_signals() -> None:
    """While a sweep stops its runs, signals must not cut that short: the sweep's
    Interruption only records them from now on (without one, SIGINT is ignored)."""
    current = Interruption.current()
    if current is not None:
        current.hold()
    elif threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _die_with_parent() -> None:
    """Linux: end this process with SIGKILL when its parent (a dask worker) dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ppid = os.getppid()
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() != ppid:  # the parent died before the call
            os._exit(1)
    except (OSError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.sweep.execute TASK.json``: run one task in this process.

    Parameters
    ----------
    argv : list of str, optional
        ``[TASK.json]``.

    Returns
    -------
    int
        0 when the run produced a result (whatever its status), 1 when it raised,
        2 on bad usage, ``EXIT_STORAGE`` when the disk is full (no marker written).
    """
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m cosim.sweep.execute TASK.json", file=sys.stderr)
        return 2
    if os.environ.get("SWEEP_DIE_WITH_PARENT"):
        _die_with_parent()
    task = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    try:
        marker = _isolated(task)
    except StorageFull as exc:
        print(exc, file=sys.stderr)
        return EXIT_STORAGE
    return 0 if marker["status"] != ERROR_STATUS else 1


if __name__ == "__main__":
    sys.exit(main())

