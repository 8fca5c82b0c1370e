"""Local sweep runs on a library process pool.

Local runs go to a ``pebble.ProcessPool`` of ``workers`` processes started by
multiprocessing's *forkserver*: a server process imports the master and its heavy
dependencies once (``PRELOAD``, ``set_forkserver_preload``) and forks every worker
from that clean state, whatever threads the sweep's own process has. The pool gives
what a sweep needs of its workers:

* isolation: a worker that dies (an FMU aborting) fails its own task only, with the
  exit code (``pebble.ProcessExpired``); the pool starts a new worker for the rest;
* timeouts: a task past its ``timeout`` has its worker stopped (SIGTERM, SIGKILL after
  pebble's grace of 3 s) and fails with ``TimeoutError``;
* stopping: ``ProcessPool.stop`` ends every worker the same way;
* orphans: a worker ends itself (SIGKILL) once the sweep's process has ended, also
  when that was killed outright and could stop nothing (``watch``).

Runs of one sweep that all use the default runner and the same FMUs share their
workers: a worker runs task after task, keeps the FMUs extracted and their libraries
loaded (``cosim.fmi``'s per-process caches), and instantiates and frees them per run.
That holds for pythonfmu FMUs too, whose binary runs the slave in the worker's own
interpreter. What survives a run in such a worker changes no later run: the carried
runtime (``fmu_build/runtime/``, ``model/``, ``controllers/``) keeps no mutable module
or class state, every value lives on the instance; a slave raising a Python exception
gets fmi2Fatal and the master makes no further call to that FMU in that run (nor frees
it); the fmpy and ``cosim.fmi`` caches are keyed by file. pythonfmu 0.7's
fmi2Instantiate leaves garbage behind in the process, though: it inserts the FMU's
``resources/`` into ``sys.path`` again (two entries per Fig 11 run), and re-executes
the slave script to find its class and keeps that class alive (the worker's RSS grows
about 24 kB per run: 201.9 MB after the first of 200 Fig 11 runs of 0.2 s, 206.6 MB
after the last); and it releases a reference to the slave module's ``__dict__`` that
it does not own, which ``cosim.fmi`` makes up for before every instantiation (else a
slave script that defines no function crashes its second instantiation in a process).
So a worker of pythonfmu runs ends after ``PYTHON_TASKS_PER_WORKER`` of them and the
pool starts a fresh one; native workers run until the sweep ends. A run on a shared
worker gives the results of one on a fresh worker to the bit (``runs.csv`` and the
trace dataset; tests/test_sweep_fig11.py holds both backends to that). Sharing saves a
pythonfmu run pebble's replacement of its worker (0.1 s poll) and the fork; a crash or
a hang still costs its own run (the worker is replaced). Runs of a custom runner, or
that choose other FMUs than the first run, have a fresh worker each (``max_tasks=1``).

Why pebble: ``concurrent.futures.ProcessPoolExecutor`` and ``loky`` were measured
beside it (trivial tasks on 2 workers, forkserver, on a shared 2-core machine): on a
worker that runs task after task a task costs 0.1 ms (pebble), 0.3 ms
(ProcessPoolExecutor), 0.9 ms (loky); on a fresh worker per task 120 ms (pebble,
``max_tasks=1``: it replaces an ended worker on a 0.1 s poll) against 55 ms
(ProcessPoolExecutor, ``max_tasks_per_child=1``; loky has no such option). But with 8
tasks of which the fourth kills its worker, ProcessPoolExecutor and loky fail six of
them (``BrokenProcessPool``, ``TerminatedWorkerError``: the whole executor breaks, with
no word of which task killed it), and neither has per-task timeouts; pebble fails the
fourth alone (``ProcessExpired`` with its exit code). A crash or hang must cost its
own run only: pebble. Its slower worker replacement costs only the runs that need a
fresh worker each.

What the server preloads depends on the sweep's runner (``preload``): for the default
runner the master and its dependencies (``PRELOAD``, some 2 s of CPU: ``scipy.signal``
alone is 0.8 s); for any other runner the sweep's own execution modules and the runner
itself (a module, or a file imported by path: ``RUNNER_ENV``) with what it imports,
since such a runner need not use the master at all. The forkserver is one per process
and keeps the preload of its start: a worker forked from a server started for another
sweep of the same process imports what this sweep's runner needs and the server lacks
(once per worker, ``_worker_start``).

The sweep's process leaves to that server what needs the modules it preloads: for the
default runner, drawing a Latin hypercube (scipy), checking the base scenario
(``check_base``) and extracting its FMUs (fmpy) run in processes forked from it
(``in_server``), so that the sweep's process imports none of them a second time (some
1.5 s of CPU of a native Fig 11 sweep, ``benchmarks/sweep_scaling.py``).

Workers run in a session of their own (Ctrl-C in the terminal reaches the sweep only,
which stops them), with the sweep's environment and with their temporary files in a
folder the sweep removes. As with every forkserver or spawn pool, a worker imports the
main module of a script that started the sweep (not ``python -m cosim.sweep``'s): such
a script runs its sweep under ``if __name__ == "__main__":``.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import multiprocessing
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import zipfile
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass
from pathlib import Path

from pebble import ProcessExpired, ProcessPool

from .execute import (
    DEFAULT_RUNNER,
    ERROR_STATUS,
    StorageFull,
    Tally,
    _hold_signals,
    _interrupted,
    _isolated,
    _one_line,
    default_workers,
    read_marker,
    resolve_runner,
    write_marker,
)

__all__ = ["PRELOAD", "RUNNER_PRELOAD", "PREPARE_ENV", "RUNNER_ENV", "preload", "run_local", "LocalPool",
           "early_pool", "shares_workers", "tasks_per_worker", "start_server", "extract_once",
           "PYTHON_TASKS_PER_WORKER", "watch", "in_server", "check_base", "CheckedBase", "FmuFile"]

#: Modules the forkserver imports once, so that no worker imports them again: the
#: master, fmpy's loader and validation, the envelope check's scipy, the results writer's
#: pyarrow, the report's templates and whether a run writes one (``cosim.sweep.ranking``),
#: the compiled kernel's loader (which finds its library through fmu_build's cache and
#: compiler); last, the base scenario prepared (``cosim.sweep.prepared``). A module that
#: is not installed is skipped. Nothing a run does not use: every module here is CPU
#: that a sweep on one shared worker spends once more than it needs (pandas, which the
#: results writers do not import, ``cosim.output.float_array``, was 0.3-0.5 s of it).
PRELOAD = ("numpy", "scipy.linalg", "scipy.signal", "lxml.etree", "fmpy", "fmpy.fmi2", "fmpy.validation",
           "pyarrow", "pyarrow.csv", "cosim.output", "cosim.checks", "cosim.html_report", "cosim.run",
           "cosim.kernel", "fmu_build.builtin", "fmu_build.native", "cosim.sweep.pool", "cosim.sweep.ranking",
           "cosim.sweep.prepared")

#: tasks handed to the pool per worker process at once, topped up as each finishes:
#: enough that a worker finds its next task waiting, few enough that the sweep's process
#: neither pickles every task before the first run starts nor waits on all of them each
#: time one finishes (``concurrent.futures.wait`` goes through every future it is given)
IN_FLIGHT_PER_WORKER = 4

#: What the forkserver imports for a sweep of another runner than the default, before the
#: runner itself: this module (the sweep's execution: ``cosim.sweep.execute``, numpy).
RUNNER_PRELOAD = ("cosim.sweep.pool",)

#: environment variable of the forkserver naming what it prepares (``cosim.sweep.prepared``)
PREPARE_ENV = "COSIM_SWEEP_PREPARE"
#: environment variable of the forkserver naming the runner it imports (``RUNNER_ENV``
#: unset for the default runner, whose modules ``PRELOAD`` lists)
RUNNER_ENV = "COSIM_SWEEP_RUNNER"

#: runs a worker of a sweep with pythonfmu FMUs runs before the pool replaces it: each
#: run leaves pythonfmu's garbage in the process (``sys.path`` entries, slave classes;
#: about 24 kB of RSS per Fig 11 run), which this bounds; a new worker costs some 0.1 s
PYTHON_TASKS_PER_WORKER = 100

#: override keys that choose an FMU (its file or backend)
_FMU_CHOICE = re.compile(r"^fmu\.[^.]+\.(source|backend)$")


def _embeds_python(path) -> bool:
    """Whether an .fmu is a pythonfmu FMU (its slave module named in its resources)."""
    try:
        with zipfile.ZipFile(path) as z:
            return "resources/slavemodule.txt" in z.namelist()
    except (OSError, zipfile.BadZipFile):
        return True  # unknown: give it a process of its own


def shares_workers(tasks: list[dict], scenario) -> bool:
    """Whether the runs of ``tasks`` may share worker processes.

    Parameters
    ----------
    tasks : list of dict
        The tasks (``cosim.sweep.execute.make_task``).
    scenario : cosim.scenario.Scenario, CheckedBase or None
        The base scenario loaded with the first task's overrides (None: not known).

    Returns
    -------
    bool
        True when the tasks use the default runner and no task chooses other FMUs
        than the first (``tasks_per_worker`` says how many runs a worker then takes).
    """
    if scenario is None or not tasks or any(t["runner"] != DEFAULT_RUNNER for t in tasks):
        return False
    choice = {k: v for k, v in tasks[0]["overrides"].items() if _FMU_CHOICE.match(k)}
    return all({k: v for k, v in t["overrides"].items() if _FMU_CHOICE.match(k)} == choice for t in tasks)


def tasks_per_worker(scenario, shared: bool) -> int:
    """The runs a worker takes before the pool replaces it (pebble's ``max_tasks``).

    Parameters
    ----------
    scenario : cosim.scenario.Scenario, CheckedBase or None
        The base scenario (``shares_workers``).
    shared : bool
        Whether the runs may share workers (``shares_workers``).

    Returns
    -------
    int
        1 for runs that may not share; ``PYTHON_TASKS_PER_WORKER`` when an FMU of
        ``scenario`` embeds Python (pythonfmu); else 0 (no limit).
    """
    if not shared:
        return 1
    if scenario is None or any(_embeds_python(f.path) for f in scenario.fmus.values()):
        return PYTHON_TASKS_PER_WORKER
    return 0


def preload(runner: str) -> list[str]:
    """The modules the pool's forkserver imports for a sweep of ``runner``.

    Parameters
    ----------
    runner : str
        The sweep's runner (``module:function`` or ``file.py:function``).

    Returns
    -------
    list of str
        ``PRELOAD`` for the default runner; else ``RUNNER_PRELOAD`` and the runner's
        module (a file runner is imported by ``_import_runner``, not by name).
    """
    if runner == DEFAULT_RUNNER:
        return list(PRELOAD)
    module = runner.rpartition(":")[0]
    return [*RUNNER_PRELOAD, *(() if module.endswith(".py") else (module,))]


def _worker_start(scratch: str, environ: dict, extracted: dict, modules: list[str]) -> None:
    """A worker's start: a session of its own, the sweep's environment ``environ`` (the
    forkserver has the one of its own start), the sweep's extractions of its FMUs
    (``extracted``: .fmu path -> folder), temporary files under ``scratch``, and the
    ``modules`` of the sweep's preload imported (the server has them, but for one
    started for another sweep of this process: ``preload``)."""
    import importlib

    for name in modules:
        if name not in sys.modules:
            with contextlib.suppress(ImportError):  # as the forkserver skips a module not installed
                importlib.import_module(name)
    if hasattr(os, "setsid"):
        os.setsid()
    os.environ.clear()
    os.environ.update(environ)
    for path, folder in extracted.items():
        from ..fmi import use_extraction

        use_extraction(Path(path), folder)
    tmp = tempfile.mkdtemp(prefix="worker-", dir=scratch)
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp


def watch(pid: int) -> None:
    """End this process with SIGKILL once process ``pid`` has ended: a pidfd where the
    system has them (Linux >= 5.3: woken the moment it ends), else a look every second.
    Blocks: run it in a daemon thread.

    Parameters
    ----------
    pid : int
        The process watched.
    """
    import select

    from ..outdir import pid_alive

    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):  # no pidfd, or the process has ended already
        fd = None
    if fd is not None:
        select.select([fd], [], [])
    else:
        while pid_alive(pid):
            time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGKILL)


def _local_worker_start(sweep: int, *initargs) -> None:
    """A local worker's start (``_worker_start`` with ``initargs``), then a thread that
    ends the worker when the sweep's process ``sweep`` ends (``watch``). The worker is
    the forkserver's child, not the sweep's: a sweep killed outright (SIGKILL) stops
    neither the pool's SIGTERM nor the end of its pipes from reaching a worker busy in
    a hanging run, which would otherwise run on."""
    _worker_start(*initargs)
    threading.Thread(target=watch, args=(sweep,), name="sweep-watch", daemon=True).start()


def extract_once(scenario, scratch: str, runner: str = DEFAULT_RUNNER) -> dict:
    """Extract the FMUs of ``scenario`` under ``scratch`` for every worker to use: each
    worker then finds them extracted, with the bytecode of a pythonfmu FMU's modules
    that the first worker to import them left beside them. The extracting is done in a
    process forked from the pool's forkserver (``in_server``), which has fmpy imported
    for the workers, so that this process does not import it too.

    Parameters
    ----------
    scenario : cosim.scenario.Scenario, CheckedBase or None
        The base scenario as the runs load it (None: nothing to extract).
    scratch : str
        The sweep's temporary folder.
    runner : str
        The sweep's runner (whose forkserver extracts them).

    Returns
    -------
    dict
        .fmu path -> folder.
    """
    # as the runs' loading names them (cosim.fmi.unzip's key)
    paths = list(dict.fromkeys(str(f.path) for f in (scenario.fmus.values() if scenario is not None else ())))
    return in_server(runner, _extract, paths, scratch) if paths else {}


def _extract(paths: list[str], scratch: str) -> dict:
    """``paths`` (.fmu files) extracted under ``scratch``: path -> folder."""
    from fmpy import extract

    return {path: str(extract(path, unzipdir=os.path.join(scratch, f"fmu-{i}"))) for i, path in enumerate(paths)}


def _one_run(task: dict) -> tuple[dict, float]:
    """A task in a worker: its marker and the ``time.time()`` it began."""
    began = time.time()
    return _isolated(task), began


def _context(runner: str):
    """The forkserver context, its preload set for ``runner`` (taken when the server
    starts); the spawn context where there is no forkserver (Windows)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():  # pragma: no cover
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(preload(runner))
    return ctx


def start_server(runner: str, base=None, overrides: dict | None = None) -> None:
    """Start the pool's forkserver now, so that its preloading (``preload``: some 2 s of
    CPU for the default runner) runs beside what the sweep does before its first run
    (entering its runs in the ledger, loading the base scenario) rather than after it.
    Nothing happens where it runs already or where there is no forkserver.

    Parameters
    ----------
    runner : str
        The sweep's runner (its module is preloaded too).
    base : str or Path, optional
        The base scenario the server prepares for the default runner
        (``cosim.sweep.prepared``).
    overrides : dict, optional
        The overrides every run applies.
    """
    from multiprocessing import forkserver

    if _context(runner).get_start_method() != "forkserver":  # pragma: no cover
        return
    if runner == DEFAULT_RUNNER and base is not None:
        os.environ[PREPARE_ENV] = json.dumps([str(base), dict(overrides or {})])
    elif runner != DEFAULT_RUNNER:
        os.environ[RUNNER_ENV] = runner
    try:
        forkserver.ensure_running()  # the server takes this process's environment
    finally:
        os.environ.pop(PREPARE_ENV, None)
        os.environ.pop(RUNNER_ENV, None)


def in_server(runner: str, function, *args):
    """``function(*args)`` computed in a process forked from the pool's forkserver for
    ``runner`` (``start_server``), which has imported what the workers need: the
    sweep's process then need not import it too. For the default runner that is
    scipy (``PRELOAD``): scipy.signal imports scipy.stats, whose import (some 0.6 s of
    CPU) a sweep that draws a Latin hypercube in its own process pays once more
    (``benchmarks/sweep_scaling.py``). The same seed gives the same points in any
    process.

    Parameters
    ----------
    runner : str
        The sweep's runner.
    function : callable
        A module-level function (pickled by name).
    *args
        Its arguments (pickled).

    Returns
    -------
    object
        What it returned. Where there is no forkserver, or the pool gave no result
        (its process died, it could not start one, ``function`` raised), it is
        computed in this process: ``function``'s own errors are raised from here.
    """
    if _context(runner).get_start_method() != "forkserver":  # pragma: no cover
        return function(*args)
    pool = ProcessPool(max_workers=1, context=_context(runner))
    try:
        return pool.schedule(function, args=args).result()
    except Exception:  # noqa: BLE001 - computed here instead, which raises its own errors
        return function(*args)
    finally:
        pool.stop()
        pool.join()


@dataclass(frozen=True)
class FmuFile:
    """An FMU file of a base scenario.

    Parameters
    ----------
    path : str
        The .fmu file, as the runs' loading names it.
    """

    path: str


@dataclass(frozen=True)
class CheckedBase:
    """What a sweep's process needs of its base scenario loaded with a run's overrides
    (``check_base``).

    Parameters
    ----------
    error : str or None
        The loader's one-line message; None: the scenario loads.
    fmus : dict
        Instance name -> ``FmuFile``, as ``shares_workers``, ``tasks_per_worker`` and
        ``extract_once`` read a scenario's.
    """

    error: str | None
    fmus: dict


def check_base(base: str, overrides: dict) -> CheckedBase:
    """Load scenario ``base`` with ``overrides`` (``cosim.scenario.load``: it builds a
    built-in FMU that is not built yet) and say what the sweep needs of it.

    Run in a process forked from the pool's forkserver (``in_server``), which has the
    scenario machinery imported and the base scenario parsed (``cosim.sweep.prepared``):
    the sweep's process then imports none of it (some 0.3-0.5 s of CPU: scipy.sparse
    for the loops, fmpy, lxml; ``benchmarks/sweep_scaling.py``).

    Parameters
    ----------
    base : str
        The base scenario file.
    overrides : dict
        One run's overrides.

    Returns
    -------
    CheckedBase
        The loader's ScenarioError message, or the scenario's FMU files.
    """
    from ..scenario import ScenarioError, load

    try:
        sc = load(base, overrides=dict(overrides))
    except ScenarioError as exc:
        return CheckedBase(str(exc), {})
    return CheckedBase(None, {name: FmuFile(str(f.path)) for name, f in sc.fmus.items()})


def _outcome(fut, task: dict, attempt: int, t0: float, tally: Tally) -> dict | None:
    """The marker of a finished attempt; None when its worker died and it runs again."""
    tally.start(task["run_id"])
    try:
        marker, _ = fut.result()
        return marker
    except StorageFull:
        raise  # stops the sweep; the run stays unfinished
    except TimeoutError:
        return write_marker(task, ERROR_STATUS, f"timeout after {task['timeout']} s", time.perf_counter() - t0)
    except ProcessExpired as exc:
        marker = read_marker(task)
        if marker is not None and marker.get("run_id") == task["run_id"]:
            return marker  # the run's result was written before its worker ended
        if attempt <= task.get("retries", 0):
            return None
        extra = f" (attempt {attempt} of {task['retries'] + 1})" if task.get("retries") else ""
        return write_marker(task, ERROR_STATUS, f"worker process died with exit code {exc.exitcode}{extra}",
                            time.perf_counter() - t0, attempts=attempt)
    except Exception as exc:  # noqa: BLE001 - the pool failed the task (an unpicklable result): one run
        return write_marker(task, ERROR_STATUS, _one_line(f"pool: {type(exc).__name__}: {exc}"),
                            time.perf_counter() - t0)


def _stop(pool: ProcessPool, running: dict, tally: Tally) -> None:
    """Stop the pool's workers and record the runs they had under way as interrupted
    (those whose result was complete keep it)."""
    started = [v for f, v in running.items() if f.running() or f.done()]
    pool.stop()
    pool.join()  # each worker: SIGTERM, SIGKILL after pebble's grace
    for task, _, t0 in started:
        tally.start(task["run_id"])
        marker = read_marker(task)
        if marker is None or marker.get("run_id") != task["run_id"] or marker.get("status") not in (
                "ok", "check_failed"):
            try:
                _interrupted(task, t0, tally)
            except StorageFull:
                pass  # no marker: unfinished all the same


class LocalPool:
    """The sweep's ``pebble.ProcessPool``, its workers started in the background at once,
    so that they fork from the forkserver (once it has preloaded) while the sweep still
    reads its ledger.

    Parameters
    ----------
    runner : str
        The sweep's runner.
    workers : int
        Worker processes.
    shared : bool
        Workers run task after task (``shares_workers``; as many as
        ``tasks_per_worker`` allows), else one task each.
    scenario : cosim.scenario.Scenario or CheckedBase, optional
        The base scenario whose FMUs are extracted once for every worker.
    """

    def __init__(self, runner: str, workers: int, shared: bool = False, scenario=None):
        self.workers, self.closed = workers, False
        self.scratch = tempfile.mkdtemp(prefix="sweep-")
        self.pool = ProcessPool(max_workers=workers, max_tasks=tasks_per_worker(scenario, shared),
                                initializer=_local_worker_start,
                                initargs=(os.getpid(), self.scratch, dict(os.environ),
                                          extract_once(scenario, self.scratch, runner), preload(runner)),
                                context=_context(runner))
        self._starting = threading.Thread(target=self._start, name="sweep-pool-start", daemon=True)
        self._starting.start()

    def _start(self) -> bool:
        # pebble starts its workers when first asked whether the pool is active (a
        # worker's start waits for the forkserver's preloading: hence this thread)
        with contextlib.suppress(Exception):  # the first schedule raises it again
            return self.pool.active
        return False

    def schedule(self, task: dict):
        """Hand one task to the pool (once its workers are started).

        Parameters
        ----------
        task : dict
            The task.

        Returns
        -------
        concurrent.futures.Future
            Of ``_one_run``'s (marker, start time).
        """
        self._starting.join()
        return self.pool.schedule(_one_run, args=(task,), timeout=task.get("timeout"))

    def close(self) -> None:
        """Stop the workers (SIGTERM, SIGKILL after pebble's grace) and remove their
        temporary files; again, nothing happens."""
        if self.closed:
            return
        self.closed = True
        self._starting.join()
        self.pool.stop()
        self.pool.join()
        shutil.rmtree(self.scratch, ignore_errors=True)


def early_pool(runner: str, workers: int | None, n_tasks: int) -> LocalPool | None:
    """A pool for a sweep of another runner than the default, started before its tasks
    are known (``LocalPool``); None for the default runner, whose pool depends on the
    base scenario (made by ``run_local``), or without tasks.

    Parameters
    ----------
    runner : str
        The sweep's runner.
    workers : int, optional
        Worker processes (default all cores).
    n_tasks : int
        The most tasks the sweep may run (fewer workers when fewer).

    Returns
    -------
    LocalPool or None
        The pool, for ``run_local``.
    """
    if runner == DEFAULT_RUNNER or n_tasks < 1:
        return None
    return LocalPool(runner, min(workers or default_workers(), n_tasks))


def run_local(tasks: list[dict], workers: int | None, tally: Tally, scenario=None,
              pool: LocalPool | None = None) -> Iterator[dict]:
    """The markers of ``tasks`` run on a local pool, in completion order.

    Parameters
    ----------
    tasks : list of dict
        The tasks.
    workers : int, optional
        Worker processes (default all cores).
    tally : Tally
        Counts of what happened.
    scenario : cosim.scenario.Scenario or CheckedBase, optional
        The base scenario loaded with the first task's overrides (default runner only):
        its FMUs are extracted once for every worker, and workers run task after task
        where ``shares_workers`` allows it (else one task each).
    pool : LocalPool, optional
        The pool to run them on (``early_pool``; default one made here), closed at the end.

    Yields
    ------
    dict
        The markers. On an interruption (or a full disk) the workers are stopped and
        their runs recorded as "interrupted" before it propagates.
    """
    if not tasks:
        if pool is not None:
            pool.close()
        return
    if pool is None:
        n = min(workers or default_workers(), len(tasks))
        pool = LocalPool(tasks[0]["runner"], n, shares_workers(tasks, scenario), scenario)
    running: dict = {}
    queue = iter(tasks)

    def submit(task: dict, attempt: int) -> None:
        running[pool.schedule(task)] = (task, attempt, time.perf_counter())

    try:
        for task in itertools.islice(queue, IN_FLIGHT_PER_WORKER * pool.workers):
            submit(task, 1)
        while running:
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in done:
                task, attempt, t0 = running.pop(fut)
                marker = _outcome(fut, task, attempt, t0, tally)
                if marker is None:
                    submit(task, attempt + 1)
                    continue
                for nxt in itertools.islice(queue, 1):
                    submit(nxt, 1)
                if fut.exception() is None:  # from the run's start in its worker to its marker here
                    tally.wall(task["run_id"], time.time() - fut.result()[1])
                yield marker
    except BaseException:
        _hold_signals()
        _stop(pool.pool, running, tally)
        raise
    finally:
        pool.close()


def _import_runner() -> None:
    """In the pool's forkserver (``start_server``): import the runner that ``RUNNER_ENV``
    names, a module or a file, so that every worker forked from it finds the runner and
    what it imports imported. Errors are the runs' to report: each resolves its runner."""
    runner = os.environ.get(RUNNER_ENV)
    if runner:
        with contextlib.suppress(Exception):
            resolve_runner(runner)


_import_runner()
