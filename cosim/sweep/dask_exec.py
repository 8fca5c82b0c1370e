"""Sweep runs on a dask.distributed cluster (``--scheduler`` or ``--dask-local``).

The runs go to the cluster in batches, a Dask task each (``dask_batch``, ``batch_size``:
as many runs as take about half a second, at most ``MAX_BATCH``, fewer towards the
end); a worker runs each in a scratch directory and sends back the files of the run
directory as bytes, so the cluster needs the project installed and the scenario files
at the same paths, but no shared result filesystem. The worker runs each run on a warm
child process (``_warm_pool``): a ``pebble.ProcessPool`` per worker process and runner,
made at its first such run, its children forked from a forkserver that preloaded the
runner's modules, as the local pool's (``cosim.sweep.pool``). Runs that may share a
process on the local pool share a child here too (the sweep's ``warm_children``: native
FMUs, no limit; pythonfmu FMUs, ``PYTHON_TASKS_PER_WORKER`` runs a child); others get a
child each. A child that dies fails its run only (with its exit code, after
``retries``), a run past its ``timeout`` has its child stopped, and a child ends with
SIGKILL when its worker does (a thread of the child watches it). A daemonic worker
process may not start children: the sweep's LocalCluster makes its workers
non-daemonic (dask config ``distributed.worker.daemon``; ``dask worker --no-nanny``
workers are not daemonic either), and a daemonic worker runs each run as
``python -m cosim.sweep.execute TASK.json`` in a fresh interpreter instead, which
imports the master for every run: 0.05 s runs of the default runner on native FMUs,
2 workers on a loaded 2-core machine, take 3.3 s of wall time a run that way against
42 ms on warm children (``benchmarks/sweep_scale.py --dask-children fresh|warm``).
The worker reads the run's traces and thins them to the sweep's trace interval itself
(``pack_run``): the sweep's process writes them to its dataset as they arrive, without
parsing a full-resolution results file per run (sent only with ``--keep-runs``). A
worker lost mid-batch is dask's to handle: the scheduler hands its tasks to another
worker, which runs the batch again. A batch whose Dask task fails for good (its runs
killed the workers) goes again one run to a task, so that a poison run fails alone.
The sweep keeps ``IN_FLIGHT_PER_THREAD`` Dask tasks per worker thread in flight and
tops up as results come back, so that its memory does not grow with the run count,
and records the results that have come in one ledger transaction. The run directory
and its marker are those of ``cosim.sweep.execute``: a worker's scratch run writes
``sweep_run.json`` (no ledger there), which the sweep records in its ledger when the
result arrives.
"""
from __future__ import annotations

import atexit
import collections
import contextlib
import json
import math
import multiprocessing
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

from .execute import (
    ERROR_STATUS,
    EXIT_STORAGE,
    MARKER,
    SUMMARY,
    StorageFull,
    Tally,
    _hold_signals,
    _interrupted,
    _one_line,
    _storage,
    default_workers,
    read_marker,
    write_marker,
)

__all__ = ["FILES_KEY", "TRACES_KEY", "batch_size", "dask_batch", "dask_task", "pack_run", "run_dask",
           "write_files"]


def _pack_dir(path: Path, skip: tuple[str, ...] = ()) -> dict[str, bytes]:
    return {name: p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file() and (name := str(p.relative_to(path))) not in skip}


#: the key of a Dask run's result holding its traces at the sweep's trace interval
#: (``pack_run``); its other keys are the run directory's files
TRACES_KEY = "traces"


def pack_run(run_dir: Path, traces: tuple | None) -> dict:
    """What a Dask worker sends back of a finished run in ``run_dir``.

    Parameters
    ----------
    run_dir : Path
        The worker's scratch run directory.
    traces : tuple or None
        ``(trace_interval, keep_runs)`` of the sweep: the worker reads the run's traces
        and thins them to the trace interval (``cosim.output.decimate``), so that
        the sweep's process writes them to its dataset as they come, and sends the
        run's full-resolution results file only with ``keep_runs``. None: every file as it is.

    Returns
    -------
    dict
        ``{relative path: bytes}`` of the run directory (``sweep_run.json`` among them),
        and with ``traces`` the key ``TRACES_KEY``: ``{"time": t, name: values}`` (numpy
        arrays) or None for a run that recorded none.
    """
    if traces is None:
        return _pack_dir(run_dir)
    from ..output import RESULTS_ARROW, RESULTS_CSV, decimate
    from .report import load_series

    interval, keep_runs = traces
    series = load_series(run_dir)
    out: dict = _pack_dir(run_dir, skip=() if keep_runs else (RESULTS_CSV, RESULTS_ARROW))
    out[TRACES_KEY] = None if series is None else decimate(series, interval)
    return out


def dask_task(task: dict, traces: tuple | None = None, warm: tuple = (1, ())) -> dict:
    """Run ``task`` on a dask worker in a child process; return what the sweep needs of it.

    Parameters
    ----------
    task : dict
        The task; its ``out_dir`` is replaced by a scratch folder on the worker.
    traces : tuple, optional
        ``(trace_interval, keep_runs)`` (``pack_run``).
    warm : tuple
        ``(tasks_per_child, fmus)``: the runs a warm child of this worker takes before
        it is replaced (``cosim.sweep.pool.tasks_per_worker``: 0 no limit, 1 a child per
        run) and the .fmu files the worker extracts once for its children
        (``_warm_pool``). A daemonic worker process, which may not start children of
        its own, runs each task in a fresh interpreter instead (``_run_fresh``).

    Returns
    -------
    dict
        ``pack_run``'s files and traces. Raises StorageFull when the worker's disk is full.
    """
    scratch = Path(tempfile.mkdtemp(prefix=f"sweep-{task['run_id']}-"))
    try:
        remote = dict(task, out_dir=str(scratch / "run"), ledger=None)  # the sweep records the result
        if multiprocessing.current_process().daemon:
            _run_fresh(remote, scratch)
        else:
            _run_warm(remote, scratch, warm)
        return pack_run(Path(remote["out_dir"]), traces)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _run_fresh(remote: dict, scratch: Path) -> None:
    """Run ``remote`` as ``python -m cosim.sweep.execute TASK.json`` (with ``retries``
    further attempts when its process dies), its temporary files in ``scratch``; the
    marker is in its ``out_dir`` after it."""
    spec = scratch / "task.json"
    spec.write_text(json.dumps(remote), encoding="utf-8")
    t0 = time.perf_counter()
    attempt = 0
    while True:
        attempt += 1
        try:
            # the run dies with this worker (SWEEP_DIE_WITH_PARENT) rather than run on as an orphan
            proc = subprocess.run(
                [sys.executable, "-m", "cosim.sweep.execute", str(spec)],
                capture_output=True,
                text=True,
                timeout=remote.get("timeout"),
                env=dict(os.environ, TMPDIR=str(scratch), SWEEP_DIE_WITH_PARENT="1"),
            )
        except subprocess.TimeoutExpired:
            write_marker(remote, ERROR_STATUS, f"timeout after {remote['timeout']} s", time.perf_counter() - t0)
            return
        if proc.returncode == EXIT_STORAGE and read_marker(remote) is None and proc.stderr.strip():
            raise StorageFull(f"on dask worker {socket.gethostname()}: {proc.stderr.strip().splitlines()[-1]}")
        if read_marker(remote) is not None:
            return
        if attempt > remote.get("retries", 0):
            extra = f" (attempt {attempt} of {remote.get('retries', 0) + 1})" if remote.get("retries") else ""
            write_marker(remote, ERROR_STATUS, f"worker process died with exit code {proc.returncode}{extra}: "
                         f"{_one_line(proc.stderr[-300:])}".rstrip(": "), time.perf_counter() - t0,
                         attempts=attempt)
            return


def _run_warm(remote: dict, scratch: Path, warm: tuple) -> None:
    """Run ``remote`` on a warm child of this worker (``_warm_pool``) as the local pool
    runs a task (``cosim.sweep.pool._outcome``: a child that dies fails this run alone,
    with its exit code, after ``retries`` further attempts; past its ``timeout`` the
    child is stopped), its temporary files in ``scratch``; the marker is in its
    ``out_dir`` after it."""
    from .pool import _outcome

    pool = _warm_pool(remote["runner"], *warm)
    tmp = scratch / "tmp"
    tmp.mkdir()
    t0 = time.perf_counter()
    attempt = 0
    while True:
        attempt += 1
        fut = pool.schedule(_warm_run, args=(remote, str(tmp)), timeout=remote.get("timeout"))
        try:
            if _outcome(fut, remote, attempt, t0, Tally()) is not None:
                return
        except StorageFull as exc:
            raise StorageFull(f"on dask worker {socket.gethostname()}: {exc}") from None


#: the warm pools of this dask worker process, made as its first task of each kind
#: comes (``_warm_pool``): (runner, tasks per child, .fmu files) -> (pool, its folder)
_POOLS: dict[tuple, tuple] = {}
_POOLS_LOCK = threading.Lock()


def _warm_pool(runner: str, tasks_per_child: int, fmus: tuple):
    """This worker's ``pebble.ProcessPool`` for tasks of ``runner``: as many children as
    the worker has threads, forked from a forkserver with the runner's preload
    (``cosim.sweep.pool._context``), each taking ``tasks_per_child`` tasks (0: no
    limit), started as the local pool's (``cosim.sweep.pool._worker_start``) with the
    ``fmus`` extracted once for all of them, and ended with SIGKILL when this worker
    ends (``_child_start``). Stopped, and its folder removed, when
    the worker's process exits."""
    from distributed import get_worker
    from pebble import ProcessPool

    from .pool import _context, _extract, preload

    key = (runner, tasks_per_child, tuple(fmus))
    with _POOLS_LOCK:
        if key in _POOLS:
            return _POOLS[key][0]
        folder = tempfile.mkdtemp(prefix="sweep-warm-")
        try:
            threads = get_worker().state.nthreads
        except ValueError:  # not in a dask worker (called directly)
            threads = 1
        pool = ProcessPool(max_workers=threads, max_tasks=tasks_per_child, initializer=_child_start,
                           initargs=(os.getpid(), folder, dict(os.environ), _extract(list(dict.fromkeys(fmus)), folder),
                                     preload(runner)),
                           context=_context(runner))
        if not _POOLS:
            atexit.register(_close_pools)
        _POOLS[key] = pool, folder
        return pool


def _child_start(worker: int, *initargs) -> None:
    """A warm child's start: the local pool's worker start (``initargs`` its), then a
    thread that ends this child with SIGKILL when the dask worker process ``worker``
    ends (``cosim.sweep.pool.watch``): no child outlives its worker. (The forkserver,
    the child's parent, outlives the worker as long as a child does: every child it
    forks holds a copy of the descriptor whose closing would end it.)"""
    from .pool import _worker_start, watch

    _worker_start(*initargs)
    threading.Thread(target=watch, args=(worker,), name="sweep-watch-worker", daemon=True).start()


def _warm_run(task: dict, tmp: str) -> tuple[dict, float]:
    """In a warm child: ``task`` run (``cosim.sweep.pool._one_run``) with its temporary
    files in ``tmp``, the child's own temporary folder back in place after it. Its run
    folder is the worker's scratch, sent back and removed: nothing in it is fsynced
    (``cosim.output.unsynced``; the sweep's ledger records the run), with ``--keep-runs``
    too."""
    from ..output import unsynced
    from .pool import _one_run

    saved = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = tempfile.tempdir = tmp
    try:
        with unsynced():
            return _one_run(task)
    finally:
        if saved[0] is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = saved[0]
        tempfile.tempdir = saved[1]


def _close_pools() -> None:
    """Stop this worker's warm pools (each child: SIGTERM, SIGKILL after pebble's
    grace) and remove their folders."""
    with _POOLS_LOCK:
        for pool, folder in _POOLS.values():
            pool.stop()
            pool.join()
            shutil.rmtree(folder, ignore_errors=True)
        _POOLS.clear()


#: the key of a marker from ``run_dask`` holding the files of a run whose traces came
#: with it (``TRACES_KEY``), for the sweep to write into its folder where they stay
#: (``write_files``); the folder of any other run is written when it arrives
FILES_KEY = "files"


def write_files(out: Path, files: dict[str, bytes]) -> None:
    """Write a Dask run's files into its folder.

    Parameters
    ----------
    out : Path
        The run's folder (created).
    files : dict
        Relative path -> bytes. Raises StorageFull when the disk is full.
    """
    with _storage():
        out.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            target = out / name
            if "/" in name:
                target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)


def _unpack(task: dict, files: dict) -> dict:
    """Record a Dask run's result (the marker of the worker's scratch run, the master's
    summary it sent) as the task's marker. A run that sent its traces (``pack_run``) and
    recorded some carries them under ``TRACES_KEY`` and its files under ``FILES_KEY``;
    any other run's files are written into its folder here."""
    from .ledger import TRACED

    sent = json.loads(files[MARKER])
    status = sent["status"]
    summary = json.loads(files[SUMMARY]) if SUMMARY in files and status != ERROR_STATUS else None
    rest = {n: d for n, d in files.items() if n not in (MARKER, TRACES_KEY)}
    deferred = TRACES_KEY in files and status in TRACED
    if not deferred:
        write_files(Path(task["out_dir"]), rest)
    extra = {k: sent[k] for k in ("attempts", "process_cpu_time") if k in sent}
    marker = write_marker(task, status, sent.get("error", ""), sent.get("process_wall_time"), summary=summary,
                          **extra)
    if TRACES_KEY in files:
        marker[TRACES_KEY] = files[TRACES_KEY]
    if deferred:
        marker[FILES_KEY] = rest
    return marker


#: Dask tasks in flight on the cluster per worker thread: enough to keep every worker
#: busy while results travel back, few enough that the client holds a bounded number of
#: futures (and their results) whatever the run count
IN_FLIGHT_PER_THREAD = 4
#: the most runs one Dask task takes (``batch_size``): with it, the runs in flight are at
#: most ``IN_FLIGHT_PER_THREAD * MAX_BATCH`` per worker thread
MAX_BATCH = 16
#: the wall time [s] a Dask task of several runs aims at (``batch_size``)
TASK_SECONDS = 0.5
#: a batch takes at most the runs not yet submitted over this many per worker thread
#: (``batch_size``)
SHARES_PER_THREAD = 8


def batch_size(remaining: int, threads: int, run_s: float | None) -> int:
    """How many runs the next Dask task takes.

    A Dask task costs the scheduler and the client some milliseconds whatever it does
    (its state transitions, a result gathered through the scheduler, a future
    released), as much as a short run itself; a task of several runs (``dask_batch``)
    pays it once for them. The batch is as many runs as take about ``TASK_SECONDS``
    at the mean wall time of the runs so far (one run until a result has come back,
    so that long runs go one to a task and arrive as they finish), at most
    ``MAX_BATCH``, and at most the runs not yet submitted over ``SHARES_PER_THREAD``
    per worker thread, so that the last batches shrink to single runs and the workers
    finish together (guided self-scheduling).

    Parameters
    ----------
    remaining : int
        Runs not yet submitted.
    threads : int
        Worker threads of the cluster.
    run_s : float or None
        Mean wall time [s] of a run on a worker so far (None: none has come back).

    Returns
    -------
    int
        At least 1.
    """
    by_time = 1 if run_s is None else int(TASK_SECONDS / max(run_s, 1e-4))
    by_count = math.ceil(remaining / (SHARES_PER_THREAD * max(1, threads)))
    return max(1, min(MAX_BATCH, by_time, by_count))


#: runs under way in this dask worker process, ``(token, run_id)``, and the tokens of the
#: sweeps that stopped (``dask_batch``, ``_stop_runs``)
_RUNNING: set[tuple[str, str]] = set()
_STOPPED: set[str] = set()
_RUNS_LOCK = threading.Lock()


def dask_batch(tasks: list[dict], token: str, run=None, traces: tuple | None = None,
               warm: tuple = (1, ())) -> list[tuple[dict, float]]:
    """Run ``tasks`` one after another on a dask worker (``run``, default ``dask_task``).

    Parameters
    ----------
    tasks : list of dict
        The tasks of one Dask task (``batch_size``).
    token : str
        The sweep's: once the sweep stops (``_stop_runs``) no further run of it starts here.
    run : callable, optional
        ``run(task, traces, warm)`` -> the run's result (default ``dask_task``).
    traces, warm : tuple
        ``dask_task``'s.

    Returns
    -------
    list of (dict, float)
        Each run's result and its wall time [s] here, in the order of ``tasks`` (fewer
        when the sweep stopped). A run that raises (StorageFull) fails the Dask task.
    """
    run = dask_task if run is None else run
    out = []
    for task in tasks:
        mine = (token, task["run_id"])
        with _RUNS_LOCK:
            if token in _STOPPED:
                break
            _RUNNING.add(mine)
        t0 = time.perf_counter()
        try:
            out.append((run(task, traces, warm), time.perf_counter() - t0))
        finally:
            with _RUNS_LOCK:
                _RUNNING.discard(mine)
    return out


def _stop_runs(token: str) -> list[str]:
    """On a dask worker (``Client.run``): start no further run of the sweep ``token``;
    the ids of its runs under way here."""
    with _RUNS_LOCK:
        _STOPPED.add(token)
        return [rid for t, rid in _RUNNING if t == token]


def _client(workers: int | None, scheduler: str | None):
    """(client, cluster): connected to ``scheduler``, or to a LocalCluster of ``workers``
    processes (cluster None for a scheduler)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler), None  # timeout: dask config distributed.comm.timeouts.connect
        except (OSError, TimeoutError, ValueError) as exc:
            from .spec import SweepError

            raise SweepError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc, 200)})") from None
    import dask

    with dask.config.set({"distributed.worker.daemon": False}):  # the workers may start warm children
        cluster = LocalCluster(
            n_workers=workers or default_workers(), threads_per_worker=1, processes=True, dashboard_address=None
        )
    return Client(cluster), cluster


#: seconds between two looks at the cluster's worker threads (a scheduler round trip)
NTHREADS_EVERY_S = 5.0


class _Bound:
    """The cluster's worker threads (``threads``, one while none has joined), looked up
    again every ``NTHREADS_EVERY_S`` seconds as workers come and go; called, how many
    Dask tasks may be in flight: ``IN_FLIGHT_PER_THREAD`` per worker thread."""

    def __init__(self, client):
        self.client = client
        self._at = -math.inf
        self._n = 1

    @property
    def threads(self) -> int:
        if time.monotonic() - self._at >= NTHREADS_EVERY_S:
            self._n = max(1, sum(self.client.nthreads().values()))
            self._at = time.monotonic()
        return self._n

    def __call__(self) -> int:
        return IN_FLIGHT_PER_THREAD * self.threads


def warm_children(tasks: list[dict], scenario) -> tuple:
    """``dask_task``'s ``warm`` for ``tasks``: the runs a warm child takes, as on the
    local pool (``cosim.sweep.pool.shares_workers``, ``tasks_per_worker``), and the .fmu
    files of ``scenario`` for each dask worker to extract once.

    Parameters
    ----------
    tasks : list of dict
        The tasks.
    scenario : cosim.scenario.Scenario or None
        The base scenario loaded with the first task's overrides (default runner only).

    Returns
    -------
    tuple
        ``(tasks_per_child, fmus)``.
    """
    from .pool import shares_workers, tasks_per_worker

    fmus = tuple(str(f.path) for f in scenario.fmus.values()) if scenario is not None else ()
    return tasks_per_worker(scenario, shares_workers(tasks, scenario)), fmus


class _Feed:
    """The sweep's runs going to a dask cluster in batches (``batch_size``), at most
    ``_Bound`` Dask tasks in flight, and their results recorded as they come back
    (``collect``). The runs of a batch whose Dask task fails (its workers died, dask
    gave up on it) go again one to a task, so that such a run fails alone."""

    def __init__(self, client, tasks: list[dict], traces: tuple | None, warm: tuple):
        self.client, self.tasks, self.traces, self.warm = client, tasks, traces, warm
        self.bound, self.futures, self.singles = _Bound(client), {}, collections.deque()
        self.next, self.token = 0, uuid.uuid4().hex
        self.ledger = {"ledger": tasks[0]["ledger"]} if len(tasks) else {}  # every task's ledger
        self._walls = [0.0, 0]  # the runs' wall times on the workers: sum, count

    def submit(self) -> list:
        """Top up the tasks in flight to the bound, once they are down to half of it
        (one graph for several tasks: the scheduler's cost is per graph as much as per
        task); the new futures."""
        room = self.bound() - len(self.futures)
        if room < max(1, self.bound() // 2) or not (self.singles or self.next < len(self.tasks)):
            return []
        batches = []
        while room > 0 and self.singles:
            batches.append([self.singles.popleft()])
            room -= 1
        run_s = self._walls[0] / self._walls[1] if self._walls[1] else None
        while room > 0 and self.next < len(self.tasks):
            n = batch_size(len(self.tasks) - self.next, self.bound.threads, run_s)
            batches.append(self.tasks[self.next:self.next + n])
            self.next += n
            room -= 1
        keys = [f"sweep-{self.token[:8]}-{b[0]['run_id']}-x{len(b)}" for b in batches]
        new = self.client.map(dask_batch, batches, key=keys, pure=False, token=self.token, run=dask_task,
                              traces=self.traces, warm=self.warm)
        self.futures.update(zip(new, batches))
        return new

    def collect(self, ready: list, tally: Tally) -> list[dict]:
        """The markers of the runs of ``ready`` (``(future, result)`` from
        ``as_completed``), recorded in the ledger in one transaction."""
        markers = []
        with _recording(self.ledger):
            for fut, result in ready:
                batch = self.futures.pop(fut)
                if fut.status == "finished":
                    markers += self._unpack(batch, result, tally)
                else:  # "error" (result: type, exception, traceback) or "cancelled"
                    exc = result[1] if isinstance(result, tuple) else result
                    if isinstance(exc, StorageFull):
                        raise exc  # stops the sweep: its runs stay unfinished
                    if len(batch) > 1:
                        self.singles.extend(batch)
                    else:  # a task that killed its workers fails one run only
                        tally.start(batch[0]["run_id"])
                        markers.append(write_marker(batch[0], ERROR_STATUS,
                                                    _one_line(f"dask: {type(exc).__name__}: {exc}")))
                fut.release()
        return markers

    def _unpack(self, batch: list[dict], result: list, tally: Tally) -> list[dict]:
        self.singles.extend(batch[len(result):])  # none but where the sweep stopped
        out = []
        for task, (files, seconds) in zip(batch, result):
            tally.start(task["run_id"])
            out.append(_unpack(task, files))
            self._walls[0] += seconds
            self._walls[1] += 1
        return out

    def stop(self, tally: Tally) -> None:
        """Start no further run on the workers, record the runs under way there now as
        interrupted (they were started) and cancel every task in flight."""
        _hold_signals()
        try:
            running = {r for ids in self.client.run(_stop_runs, self.token, on_error="ignore").values() for r in ids}
        except Exception:  # noqa: BLE001 - a lost cluster: nothing is known to run
            running = set()
        for batch in self.futures.values():
            for task in batch:
                if task["run_id"] in running:
                    tally.start(task["run_id"])
                    with contextlib.suppress(StorageFull):  # nothing recorded: unfinished all the same
                        _interrupted(task, time.perf_counter(), tally)
        self.client.cancel(list(self.futures))


@contextlib.contextmanager
def _recording(task: dict):
    """The ledger records of the block in one transaction (``cosim.sweep.ledger.recording``),
    for tasks with a ledger (``task["ledger"]``); a full disk is StorageFull (nothing recorded)."""
    if not task.get("ledger"):
        yield
        return
    import sqlite3

    from .ledger import recording

    try:
        with recording(task["ledger"]):
            yield
    except sqlite3.OperationalError as exc:
        if "full" in str(exc):
            raise StorageFull(f"cannot write {task['ledger']} ({exc})") from None
        raise


def run_dask(tasks: list[dict], workers: int | None, scheduler: str | None, tally: Tally,
             traces: tuple | None = None, scenario=None) -> Iterator[dict]:
    """The markers of ``tasks`` run on a dask cluster, in completion order: the tasks go
    to the scheduler in batches of runs (``batch_size``), at most ``_Bound`` Dask tasks
    in flight, topped up as they come back (``as_completed``, their results gathered
    in the background); the results that have come are recorded together (``_Feed``).

    Parameters
    ----------
    tasks : list of dict
        The tasks (``cosim.sweep.execute.make_task``).
    workers : int, optional
        Worker processes of the LocalCluster started when no ``scheduler`` is given.
    scheduler : str, optional
        Address of a running dask scheduler.
    tally : Tally
        Counts of what happened.
    traces : tuple, optional
        ``(trace_interval, keep_runs)`` for the workers (``pack_run``).
    scenario : cosim.scenario.Scenario, optional
        The base scenario loaded with the first task's overrides: its runs share the
        workers' warm children where the local pool's would (``warm_children``).

    Yields
    ------
    dict
        The markers (with ``TRACES_KEY`` given ``traces``); on an interruption the runs under way on a worker
        are recorded as "interrupted" before it propagates.
    """
    from distributed import as_completed

    if not tasks:
        return
    client, cluster = _client(workers, scheduler)
    feed = _Feed(client, tasks, traces, warm_children(tasks, scenario))
    try:
        arrived = as_completed(feed.submit(), with_results=True, raise_errors=False)
        for ready in arrived.batches():
            markers = feed.collect(ready, tally)
            arrived.update(feed.submit())
            yield from markers
    except BaseException:
        feed.stop(tally)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
