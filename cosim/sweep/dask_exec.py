"""Sweep runs on a dask.distributed cluster (``--scheduler`` or ``--dask-local``).

Each run is one task, run in a scratch directory on the worker, which returns the files
of the run directory as bytes, so the cluster needs the project installed and the
scenario files at the same paths, but no shared result filesystem. The worker runs the
task on a warm child process (``_warm_pool``): a ``pebble.ProcessPool`` per worker
process and runner, made at its first such task, its children forked from a forkserver
that preloaded the runner's modules, as the local pool's (``cosim.sweep.pool``). Runs
that may share a process on the local pool share a child here too (the sweep's
``warm_children``: native FMUs, no limit; pythonfmu FMUs, ``PYTHON_TASKS_PER_WORKER``
runs a child); others get a child each. A child that dies fails its run only (with its
exit code, after ``retries``), a run past its ``timeout`` has its child stopped, and a
child ends with SIGKILL when its worker does (a thread of the child watches it). A daemonic
worker process may not start children: the sweep's LocalCluster makes its workers
non-daemonic (dask config ``distributed.worker.daemon``; ``dask worker --no-nanny``
workers are not daemonic either), and a daemonic worker runs each task as
``python -m cosim.sweep.execute TASK.json`` in a fresh interpreter instead, which
imports the master for every run: 0.05 s runs of the default runner on native FMUs,
2 workers on a loaded 2-core machine, take 3.3 s of wall time a run that way against
42 ms on warm children (``benchmarks/sweep_scale.py --dask-children fresh|warm``).
The worker reads the run's traces and thins them to the sweep's trace interval itself
(``pack_run``): the sweep's process writes them to its dataset as they arrive, without
parsing a full-resolution results file per run (sent only with ``--keep-runs``). A
worker lost mid-run is dask's to handle: the scheduler hands its tasks to another
worker. The sweep submits ``IN_FLIGHT_PER_THREAD`` tasks per worker thread and tops up
as results come back, so that its memory does not grow with the run count. The run
directory and its marker are those of ``cosim.sweep.execute``: a worker's scratch run
writes ``sweep_run.json`` (no ledger there), which the sweep records in its ledger when
the result arrives.
"""
from __future__ import annotations

import atexit
import contextlib
import itertools
import json
import math
import multiprocessing
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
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

__all__ = ["FILES_KEY", "TRACES_KEY", "dask_task", "pack_run", "run_dask", "write_files"]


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
        and thins them to the trace interval (``cosim.sweep.dataset.decimate``), so that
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
    from ..output import RESULTS_ARROW, RESULTS_CSV
    from .dataset import decimate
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

    from .pool import _context, preload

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
                           initargs=(os.getpid(), folder, dict(os.environ), _extract(fmus, folder),
                                     preload(runner)),
                           context=_context(runner))
        if not _POOLS:
            atexit.register(_close_pools)
        _POOLS[key] = pool, folder
        return pool


def _extract(fmus: tuple, folder: str) -> dict:
    """``fmus`` extracted under ``folder``: .fmu path -> its folder."""
    from fmpy import extract

    return {p: str(extract(p, unzipdir=os.path.join(folder, f"fmu-{i}"))) for i, p in enumerate(dict.fromkeys(fmus))}


def _child_start(worker: int, *initargs) -> None:
    """A warm child's start: the local pool's worker start (``initargs`` its), then a
    thread that ends this child with SIGKILL when the dask worker process ``worker``
    ends (``_watch``): no child outlives its worker. (The forkserver, the child's
    parent, outlives the worker as long as a child does: every child it forks holds a
    copy of the descriptor whose closing would end it.)"""
    from .pool import _worker_start

    _worker_start(*initargs)
    threading.Thread(target=_watch, args=(worker,), name="sweep-watch-worker", daemon=True).start()


def _watch(pid: int) -> None:
    """SIGKILL for this process once process ``pid`` has ended (a pidfd where the system
    has them, else a look every second)."""
    from ..outdir import pid_alive

    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):  # no pidfd (not Linux >= 5.3), or ended already
        fd = None
    if fd is not None:
        select.select([fd], [], [])
    else:
        while pid_alive(pid):
            time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGKILL)


def _warm_run(task: dict, tmp: str) -> tuple[dict, float]:
    """In a warm child: ``task`` run (``cosim.sweep.pool._one_run``) with its temporary
    files in ``tmp``, the child's own temporary folder back in place after it."""
    from .pool import _one_run

    saved = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = tempfile.tempdir = tmp
    try:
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


#: tasks in flight on the cluster per worker thread: enough to keep every worker busy
#: while results travel back, few enough that the client holds a bounded number of
#: futures (and their results) whatever the run count
IN_FLIGHT_PER_THREAD = 4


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
    """How many tasks may be in flight: ``IN_FLIGHT_PER_THREAD`` per worker thread the
    cluster has (one worker's worth while none has joined), looked up again every
    ``NTHREADS_EVERY_S`` seconds as workers come and go."""

    def __init__(self, client):
        self.client = client
        self._at = -math.inf
        self._n = IN_FLIGHT_PER_THREAD

    def __call__(self) -> int:
        if time.monotonic() - self._at >= NTHREADS_EVERY_S:
            self._n = IN_FLIGHT_PER_THREAD * max(1, sum(self.client.nthreads().values()))
            self._at = time.monotonic()
        return self._n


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


def run_dask(tasks: list[dict], workers: int | None, scheduler: str | None, tally: Tally,
             traces: tuple | None = None, scenario=None) -> Iterator[dict]:
    """The markers of ``tasks`` run on a dask cluster, in completion order: the tasks go
    to the scheduler in bounded batches (``_Bound``), topped up each time one comes back
    (``as_completed``); each result is recorded as it comes.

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
        The markers (with ``TRACES_KEY`` given ``traces``); on an interruption the tasks executing on a worker
        are recorded as "interrupted" before it propagates.
    """
    from distributed import as_completed

    client, cluster = _client(workers, scheduler)
    in_flight, futures, queue = _Bound(client), {}, iter(tasks)
    warm = warm_children(tasks, scenario)

    def submit(n: int) -> list:  # one graph for the batch: the scheduler's cost is per graph as much as per task
        batch = list(itertools.islice(queue, max(0, n)))
        keys = [f"sweep-{t['run_id']}-{t['base_sha256'][:8]}" for t in batch]
        new = client.map(dask_task, batch, [traces] * len(batch), [warm] * len(batch), key=keys,
                         pure=False) if batch else []
        futures.update(zip(new, batch))
        return new

    try:
        arrived = as_completed(submit(in_flight()))
        for fut in arrived:
            task = futures.pop(fut)
            tally.start(task["run_id"])
            try:
                marker = _unpack(task, fut.result())
            except StorageFull:
                raise  # stops the sweep: the run stays unfinished
            except Exception as exc:  # noqa: BLE001 - a task that killed its workers fails one run only
                marker = write_marker(task, ERROR_STATUS, _one_line(f"dask: {type(exc).__name__}: {exc}"))
            fut.release()
            if len(futures) <= in_flight() // 2:  # topped up by half the bound at once
                arrived.update(submit(in_flight() - len(futures)))
            yield marker
    except BaseException:
        _stop(client, futures, tally)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _stop(client, futures: dict, tally: Tally) -> None:
    """Record the tasks executing on a worker now as interrupted (they were started;
    the scheduler's "processing" also lists the tasks queued on each worker) and
    cancel every task in flight."""
    _hold_signals()
    try:
        running = {k for keys in client.run(_executing_keys, on_error="ignore").values() for k in keys}
    except Exception:  # noqa: BLE001 - a lost cluster: nothing is known to run
        running = set()
    for fut, task in futures.items():
        if fut.key in running:
            tally.start(task["run_id"])
            with contextlib.suppress(StorageFull):  # nothing recorded: unfinished all the same
                _interrupted(task, time.perf_counter(), tally)
    client.cancel(list(futures))


def _executing_keys(dask_worker) -> list:
    """The keys of the tasks a dask worker is executing (run on the worker by
    ``Client.run``, which passes the worker as ``dask_worker``)."""
    return [ts.key for ts in dask_worker.state.executing | dask_worker.state.long_running]
