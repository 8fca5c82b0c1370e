"""Execution of sweep runs: one process per run, local or on a dask.distributed cluster.

Every run is one call of the master (``cosim.run.run_file``) in a process of its own:
a run that crashes its process (an FMU aborting, say) must take down nothing but
itself, and every run starts from the same clean state.

* Local (default): ``workers`` threads, each with a *launcher* process (``serve``,
  forked from the sweep's process while it has no other thread, else a fresh
  interpreter) that has imported the master and its heavy dependencies once and forks
  one child per run, so that a run costs a fork rather than an interpreter start (a
  fresh interpreter per run where there is no fork). Before its first run a launcher
  of the default runner also *prepares* the base scenario (``prepare``): it validates
  it with the first run's overrides (the one-line error of a bad target, once),
  extracts its FMUs and imports their Python modules, so that every forked run
  inherits them instead of unzipping and importing again. The child writes its results into the run directory;
  the thread waits for it (with an optional timeout) and reads them back. Launchers
  run in a session of their own: Ctrl-C reaches the sweep only, which stops the
  running children (SIGTERM, then SIGKILL) and records their runs as "interrupted".
* Dask: each run is one task; the task starts ``python -m cosim.sweep.execute TASK.json``
  as a subprocess (dask worker processes are daemonic and may not fork children of
  their own) in a scratch directory on the worker and returns the files of the run
  directory as bytes, so the cluster needs the project installed and the scenario files
  at the same paths, but no shared result filesystem. A worker lost mid-run is dask's
  to handle: the scheduler hands its tasks to another worker.
  to handle: the scheduler hands its tasks to another worker. The sweep submits
  ``IN_FLIGHT_PER_THREAD`` tasks per worker thread and tops up as results come back,
  so the client holds a bounded number of futures whatever the run count.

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

import contextlib
import errno
import gc
import hashlib
import importlib
import importlib.util
import itertools
import json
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
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path

from ..output import OutputError
from .signals import Interruption

__all__ = [
    "DEFAULT_RUNNER", "MARKER", "SUMMARY", "ERROR_STATUS", "INTERRUPTED", "Tally", "Launchers",
    "make_task", "read_marker", "resolve_runner", "write_marker", "execute", "prepare",
    "serve", "dask_task", "run_tasks", "default_workers", "file_digest", "main", "StorageFull",
    "EXIT_STORAGE", "check_runner",
]

DEFAULT_RUNNER = "cosim.run:run_file"
MARKER = "sweep_run.json"
SUMMARY = "summary.json"
ERROR_STATUS = "error"
INTERRUPTED = "interrupted"
#: seconds a stopped run may take to end after SIGTERM before it is killed
GRACE_S = 5.0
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
              retries: int = 0, ledger=None, invocation: str | None = None, base_sha256: str | None = None) -> dict:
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
    }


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
    (the launchers import it).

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


def write_marker(task: dict, status: str, error: str = "", wall_time: float | None = None, **extra) -> dict:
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
        summary = runner(task["base"], output=str(out), quiet=True, overrides=dict(task["overrides"]))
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


# --------------------------------------------------------------------------- preparing
#: Modules a launcher of the default runner imports once so that its forked runs need
#: not (the envelope check's scipy.linalg, the results writer's pyarrow, the report's templates).
PRELOAD = ("numpy", "scipy.linalg", "fmpy", "fmpy.fmi2", "pyarrow", "pyarrow.csv", "cosim.output",
           "cosim.checks", "cosim.html_report")


def _import_fmu_modules(folder: str) -> bool:
    """Import the Python modules of an extracted pythonfmu FMU (its slave script and
    what that imports), as the FMU's binary will at instantiation: from its
    ``resources`` folder on ``sys.path``. Nothing happens for other FMUs: False for them."""
    resources = Path(folder) / "resources"
    try:
        module = (resources / "slavemodule.txt").read_text(encoding="utf-8").strip()
    except OSError:
        return False
    if str(resources) not in sys.path:
        sys.path.append(str(resources))
    try:
        importlib.import_module(module)
    except Exception:  # noqa: BLE001 - the run's own instantiation reports it
        pass
    return True


def prepare(base: str, overrides: dict) -> None:
    """Load the base scenario with ``overrides`` and make its FMUs ready to instantiate.

    Validates the scenario (raising the master's ``ScenarioError``), extracts each FMU
    into the master's per-process extraction cache, imports the Python modules of
    pythonfmu FMUs and loads the shared libraries of the others (``cosim.fmi.library``).
    Called in a launcher before it forks runs, which then inherit the extracted folders,
    the imported modules and the loaded libraries.

    Parameters
    ----------
    base : str
        The base scenario file.
    overrides : dict
        Overrides of one run (every run sets the same keys).

    """
    import numpy as np

    from .. import run
    from ..fmi import library, unzip

    # through cosim.run's own loading, so that the runs find the base file parsed and
    # the built-in FMUs built in this process (and fmu_build imported where needed)
    run._prebuild(Path(base), dict(overrides), None)
    sc = run._load(Path(base), dict(overrides), None)
    # the envelope bounds' Markov parameters over the run's grid (cosim.checks caches
    # them per process): every run checks against the same bounds at the same step
    n = sc.experiment.n_steps + 1
    for chk in sc.checks:
        if chk.kind == "envelope":
            for bound in (chk.lower, chk.upper):
                bound.response(np.zeros(n), sc.experiment.step_size)
    # the master's per-process extraction cache; the shared libraries of FMUs without
    # Python loaded too (the runs then skip fmpy's loader), a pythonfmu FMU's modules
    # imported instead (its binary is left to the run, which embeds the interpreter)
    for f in sc.fmus.values():
        if not _import_fmu_modules(unzip(Path(f.path))):
            try:
                library(Path(f.path), f.model_description)
            except Exception:  # noqa: BLE001 - the run's own loading reports it
                pass


# --------------------------------------------------------------------------- local pool
def _send(fd: int, obj) -> None:
    os.write(fd, (json.dumps(obj) + "\n").encode())


def serve(runner: str) -> None:
    """The launcher: ``python -m cosim.sweep.execute --serve RUNNER``.

    Reads one JSON line at a time from stdin: ``{"prepare": [base, overrides]}``
    (answered ``{"prepared": null}`` or ``{"prepared": "one-line error"}``), or a task,
    for which it forks a child that runs it (``execute`` with its output in run.log,
    temporary files in a folder of its own that the launcher removes afterwards) and
    answers ``{"pid": ...}`` when the child started and ``{"exit": code, "error": text}``
    when it ended (text: the child's StorageFull message, "" when none). Before each
    fork it freezes its objects out of the garbage collector's way (``gc.freeze``).
    The launcher itself never instantiates an FMU: every child starts from the same
    clean, prepared state, so a run costs a fork and not an interpreter start,
    and a run that crashes takes down only its own child.

    Parameters
    ----------
    runner : str
        The runner of the tasks; the default one gets its modules preloaded.

        Ends the process (``os._exit``) when stdin closes.
    """
    proto = os.dup(1)
    os.dup2(2, 1)  # stray prints must not corrupt the protocol
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the sweep decides (and we have our own session)
    module = runner.rpartition(":")[0]
    default = runner == DEFAULT_RUNNER
    preload = PRELOAD + (module,) if default else (() if module.endswith(".py") else (module,))
    for name in preload:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - preloading is an optimisation only
            pass
    scratch = Path(tempfile.gettempdir())
    stdin = open(0, "rb", closefd=False)  # fd 0 itself: sys.stdin may be another object (a forked launcher's)
    while True:
        line = stdin.readline()
        if not line:
            # The sweep is done with this launcher: end without the interpreter's
            # finalization (about 0.1 s of tearing down the preloaded modules, which the
            # sweep would wait for); the sweep removes the temporary folder it gave it.
            sys.stderr.flush()
            os._exit(0)
        msg = json.loads(line)
        if "prepare" in msg:
            error = None
            try:
                prepare(*msg["prepare"])
            except Exception as exc:  # noqa: BLE001 - reported to the sweep as one line
                error = _one_line(str(exc)) if type(exc).__name__ == "ScenarioError" else _one_line(
                    f"{type(exc).__name__}: {exc}")
            _send(proto, {"prepared": error})
            continue
        task = msg
        child_tmp = Path(tempfile.mkdtemp(prefix="run-", dir=scratch))
        # the child's one line when the disk is full (it can write no file then)
        why_r, why_w = os.pipe()
        # What the launcher holds (the preloaded modules, the prepared scenario: hundreds
        # of thousands of objects) goes to the permanent generation, so that the run's
        # garbage collections do not traverse it again and again (about 50 ms a run).
        gc.freeze()
        pid = os.fork()
        if pid == 0:  # the run's own process
            code = 1
            try:
                os.close(proto)
                os.close(why_r)
                signal.signal(signal.SIGINT, signal.default_int_handler)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                tempfile.tempdir = str(child_tmp)
                os.environ["TMPDIR"] = str(child_tmp)
                _isolated(task)
                code = 0
            except StorageFull as exc:
                os.write(why_w, str(exc).encode()[:4000])
                code = EXIT_STORAGE
            finally:
                # A forked child ends with os._exit: the interpreter's exit handlers
                # belong to the launcher (they would delete its extracted FMUs), and
                # what the child left in its temporary folder the launcher removes.
                os._exit(code)
        os.close(why_w)
        _send(proto, {"pid": pid})
        _, status = os.waitpid(pid, 0)
        shutil.rmtree(child_tmp, ignore_errors=True)
        # what the child wrote before it ended (a process it left behind may still hold
        # the pipe open: no waiting for its end)
        os.set_blocking(why_r, False)
        try:
            why = os.read(why_r, 8192).decode(errors="replace")
        except BlockingIOError:
            why = ""
        finally:
            os.close(why_r)
        _send(proto, {"exit": os.waitstatus_to_exitcode(status), "error": why})


class _Forked:
    """The handle of a launcher forked from this process: the part of
    ``subprocess.Popen``'s interface ``_Launcher`` uses (``pid``, ``stdin``, ``stdout``,
    ``poll``, ``wait``, ``kill``)."""

    def __init__(self, pid: int, stdin, stdout):
        self.pid, self.stdin, self.stdout = pid, stdin, stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere
                self.returncode = -1
            else:
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        delay = 0.0005
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"launcher {self.pid}", timeout)
            time.sleep(delay)
            delay = min(2 * delay, 0.02)
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _fork_serve(runner: str, tmp: Path, inherited: list[int]) -> _Forked:
    """A launcher forked from this process (which must have no other thread): it
    starts with this process's imports (numpy, pydantic, the sweep's modules) instead
    of importing them again in a fresh interpreter, about 0.2 s sooner ready.

    ``inherited``: the descriptors of earlier launchers' pipes, which the child closes
    (holding them would keep those launchers from seeing their end of input)."""
    from_parent, to_child = os.pipe()  # the launcher's stdin
    from_child, to_parent = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the launcher
        try:
            os.setsid()  # a session of its own, as start_new_session gives a fresh one
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            for fd in (to_child, from_child, *inherited):
                os.close(fd)
            os.dup2(from_parent, 0)
            os.dup2(to_parent, 1)
            for fd in (from_parent, to_parent):
                if fd > 1:
                    os.close(fd)
            os.environ["TMPDIR"] = str(tmp)
            tempfile.tempdir = str(tmp)
            serve(runner)
        except BaseException:  # noqa: BLE001 - the sweep sees the launcher die
            traceback.print_exc()
        finally:
            os._exit(1)
    os.close(from_parent)
    os.close(to_parent)
    return _Forked(pid, open(to_child, "wb", buffering=0), open(from_child, "rb", buffering=0))


class _Launcher:
    """The sweep side of one ``serve`` process (one per worker thread).

    The process is forked from this one when ``inherited`` is given (a list of the
    descriptors of the launchers forked before it, extended by this one's), else a
    fresh interpreter (``python -m cosim.sweep.execute --serve``)."""

    def __init__(self, runner: str, scratch: Path, inherited: list[int] | None = None):
        self.tmp = Path(tempfile.mkdtemp(prefix="launcher-", dir=scratch))
        if inherited is not None:
            self.proc = _fork_serve(runner, self.tmp, inherited)
            inherited += [self.proc.stdin.fileno(), self.proc.stdout.fileno()]
        else:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "cosim.sweep.execute", "--serve", runner],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                bufsize=0,
                env=dict(os.environ, TMPDIR=str(self.tmp)),
                start_new_session=True,  # Ctrl-C in the terminal reaches the sweep, not its runs
            )
        self._buf = b""
        self.used = False
        self.prepared = False
        self.pid: int | None = None  # the running child
        self.error = ""  # the StorageFull message of the last run's child ("" when none)

    def _message(self, timeout: float | None) -> dict | None:
        fd = self.proc.stdout.fileno()
        deadline = None if timeout is None else time.monotonic() + timeout
        while b"\n" not in self._buf:
            wait_s = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([fd], [], [], wait_s)
            if not ready:
                return None  # timed out
            chunk = os.read(fd, 4096)
            if not chunk:
                raise EOFError("launcher died")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return json.loads(line)

    def prepare(self, base: str, overrides: dict) -> str | None:
        """Prepare the base scenario in the launcher; the one-line error or None."""
        self.used = True
        self.proc.stdin.write((json.dumps({"prepare": [base, overrides]}) + "\n").encode())
        error = self._message(None)["prepared"]
        self.prepared = error is None
        return error

    def run(self, task: dict) -> int | str:
        """Run ``task`` in a forked child; its exit code, or "timeout"."""
        self.used = True
        self.proc.stdin.write((json.dumps(task) + "\n").encode())
        self.pid = self._message(None)["pid"]
        try:
            reply = self._message(task.get("timeout"))
            if reply is None:
                self.signal(signal.SIGKILL)
                self._message(None)
                return "timeout"
            self.error = reply.get("error", "")
            return reply["exit"]
        finally:
            self.pid = None

    def signal(self, sig: int) -> None:
        pid = self.pid
        if pid is not None:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass

    def close_stdin(self) -> None:
        """Tell the launcher to end (EOF on its stdin); one still preloading is killed."""
        if not self.used:  # still preloading, perhaps: nothing to wait for
            self.proc.kill()
        try:
            self.proc.stdin.close()
        except OSError:
            pass

    def close(self) -> None:
        """End the launcher, wait for it and remove its temporary folder."""
        self.close_stdin()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


def _subprocess_run(task: dict, stop: threading.Event) -> int | str:
    """Fallback without fork (Windows): a fresh interpreter per run."""
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "task.json"
        spec.write_text(json.dumps(task), encoding="utf-8")
        proc = subprocess.Popen([sys.executable, "-m", "cosim.sweep.execute", str(spec)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env=dict(os.environ, TMPDIR=tmp))
        deadline = None if task.get("timeout") is None else time.monotonic() + task["timeout"]
        while proc.poll() is None:
            if stop.is_set():
                proc.terminate()
            elif deadline is not None and time.monotonic() > deadline:
                proc.kill()
                proc.wait()
                return "timeout"
            time.sleep(0.05)
        return proc.returncode


class Tally:
    """What one invocation did, counted from the worker threads (thread-safe).

    Attributes: ``started`` (run ids whose process started), ``attempts`` (processes
    started, retries included), ``interrupted`` (run ids the sweep stopped), ``retried``
    (run ids run more than once after their process died), ``walls`` (run id -> wall
    time [s] from handing the run to a launcher to having its marker, local pool only).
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


def _died(task: dict, outcome, t0: float, attempt: int) -> dict:
    extra = f" (attempt {attempt} of {task.get('retries', 0) + 1})" if task.get("retries") else ""
    what = outcome if isinstance(outcome, str) else f"worker process died with exit code {outcome}"
    return write_marker(task, ERROR_STATUS, what + extra, time.perf_counter() - t0, attempts=attempt)


def _finish(task: dict, outcome, t0: float) -> dict | None:
    """The marker of a run after its process ended with ``outcome`` (exit code or
    "timeout"); None when the process died without writing one."""
    if outcome == "timeout":
        return write_marker(task, ERROR_STATUS, f"timeout after {task['timeout']} s", time.perf_counter() - t0)
    marker = read_marker(task)
    if marker is None or marker.get("run_id") != task["run_id"]:
        return None
    return marker


def _interrupted(task: dict, t0: float, tally: Tally) -> dict:
    tally.interrupt(task["run_id"])
    return write_marker(task, INTERRUPTED, "stopped by the sweep's interruption", time.perf_counter() - t0)


# --------------------------------------------------------------------------- dask
def _pack_dir(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def dask_task(task: dict) -> dict[str, bytes]:
    """Run ``task`` on a dask worker in a subprocess; return the run directory's files.

    Parameters
    ----------
    task : dict
        The task; its ``out_dir`` is replaced by a scratch folder on the worker.

    Returns
    -------
    dict
        ``{relative path: bytes}`` of the run directory, ``sweep_run.json`` among them.
        Raises StorageFull when the worker's disk is full.
    """
    scratch = Path(tempfile.mkdtemp(prefix=f"sweep-{task['run_id']}-"))
    try:
        remote = dict(task, out_dir=str(scratch / "run"), ledger=None)  # the sweep records the result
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
                    timeout=task.get("timeout"),
                    env=dict(os.environ, TMPDIR=str(scratch), SWEEP_DIE_WITH_PARENT="1"),
                )
            except subprocess.TimeoutExpired:
                write_marker(remote, ERROR_STATUS, f"timeout after {task['timeout']} s", time.perf_counter() - t0)
                break
            if proc.returncode == EXIT_STORAGE and read_marker(remote) is None and proc.stderr.strip():
                raise StorageFull(f"on dask worker {socket.gethostname()}: {proc.stderr.strip().splitlines()[-1]}")
            if read_marker(remote) is not None:
                break
            if attempt > task.get("retries", 0):
                extra = f" (attempt {attempt} of {task.get('retries', 0) + 1})" if task.get("retries") else ""
                write_marker(remote, ERROR_STATUS, f"worker process died with exit code {proc.returncode}{extra}: "
                             f"{_one_line(proc.stderr[-300:])}".rstrip(": "), time.perf_counter() - t0,
                             attempts=attempt)
                break
        return _pack_dir(Path(remote["out_dir"]))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _unpack(task: dict, files: dict[str, bytes]) -> dict:
    """Write a Dask run's files into its run directory and record its result (the
    marker of the worker's scratch run) in the task's ledger."""
    out = Path(task["out_dir"])
    with _storage():
        out.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            if name == MARKER:
                continue
            target = out / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
    marker = json.loads(files[MARKER])
    extra = {k: marker[k] for k in ("attempts", "process_cpu_time") if k in marker}
    return write_marker(task, marker["status"], marker.get("error", ""), marker.get("process_wall_time"), **extra)


# --------------------------------------------------------------------------- driver
def run_tasks(
    tasks: list[dict],
    workers: int | None = None,
    scheduler: str | None = None,
    dask_local: bool = False,
    progress: bool | None = None,
    launchers: Launchers | None = None,
    tally: Tally | None = None,
) -> Iterator[dict]:
    """Execute ``tasks`` and yield their markers as they finish (completion order).

    Parameters
    ----------
    tasks : list of dict
        The tasks (``make_task``).
    workers : int, optional
        Local processes (default all cores) or, with ``dask_local``, the LocalCluster's
        worker processes.
    scheduler : str, optional
        Address of a running dask scheduler.
    dask_local : bool
        Run on a dask LocalCluster.
    progress : bool, optional
        tqdm bar (default: when stderr is a terminal).
    launchers : Launchers, optional
        Started launchers for a local run (the caller closes them).
    tally : Tally, optional
        Counts of what happened, filled in as runs start and stop.

    Returns
    -------
    iterator of dict
        The markers. On KeyboardInterrupt the running runs are stopped and recorded
        as "interrupted" before it propagates.
    """
    if progress is None:
        progress = sys.stderr.isatty()
    tally = tally if tally is not None else Tally()
    bar = source = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", dynamic_ncols=True)
    try:
        if scheduler or dask_local:
            source = _run_dask(tasks, workers, scheduler, tally)
        else:
            source = _run_local(tasks, workers, launchers, tally)
        not_ok = {"check_failed": 0, "fmu_error": 0, ERROR_STATUS: 0}
        for marker in source:
            if bar is not None:
                if marker["status"] in not_ok:
                    not_ok[marker["status"]] += 1
                    bar.set_postfix_str(", ".join(f"{n} {k}" for k, n in not_ok.items() if n), refresh=False)
                bar.update(1)
            yield marker
    finally:
        if source is not None:
            source.close()  # stops and records the running runs when we were interrupted
        if bar is not None:
            bar.close()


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


class Launchers:
    """The launcher processes of a local sweep, started ahead of use.

    ``Launchers(runner, n)`` starts ``n`` launchers at once so that their preloading
    (about half a second) overlaps whatever the caller does before the first run;
    while this process has no other thread they are forked from it (they start with
    its imports), launchers started later (a replacement, from a worker thread) are
    fresh interpreters. ``prepare(base, overrides)`` has each prepare the base
    scenario (and raises nothing: it returns the first error); ``close()`` ends them
    and removes their temporary folders.

    Parameters
    ----------
    runner : str
        ``"module:function"`` or ``"file.py:function"`` each launcher serves (as
        ``cosim.sweep.run_sweep`` takes it).
    n : int
        Launchers to start now (more are started on demand); none where ``os.fork`` is missing.
    """

    def __init__(self, runner: str, n: int = 0):
        self.runner = runner
        self._lock = threading.Lock()
        self._all: list[_Launcher] = []
        self._free: list[_Launcher] = []
        self._prepare: tuple | None = None
        self.scratch = Path(tempfile.mkdtemp(prefix="sweep-"))
        if hasattr(os, "fork"):
            # forked while no other thread runs here; each knows its elder siblings' pipes
            inherited: list[int] | None = [] if threading.active_count() == 1 else None
            for _ in range(n):
                self._add(_Launcher(runner, self.scratch, inherited))

    def _add(self, launcher: _Launcher) -> None:
        with self._lock:
            self._all.append(launcher)
            self._free.append(launcher)

    def prepare(self, base: str, overrides: dict) -> str | None:
        """Prepare every launcher (in parallel) for runs of ``base``.

        Parameters
        ----------
        base : str
            The base scenario file.
        overrides : dict
            Dotted key -> value applied to it (the sweep's constants).

        Returns
        -------
        str or None
            The first one-line error, or None when every launcher is prepared.
        """
        self._prepare = (str(base), dict(overrides))
        with self._lock:
            launchers = list(self._free)
        errors: list = [None] * len(launchers)

        def one(i, launcher):
            try:
                errors[i] = launcher.prepare(*self._prepare)
            except (EOFError, OSError, ValueError) as exc:
                errors[i] = _one_line(f"launcher failed: {exc}")

        threads = [threading.Thread(target=one, args=(i, x)) for i, x in enumerate(launchers)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return next((e for e in errors if e), None)

    def take(self) -> _Launcher:
        """A free launcher, started (and prepared) anew when none is free.

        Returns
        -------
        _Launcher
            A launcher for one run; hand it back with ``give_back`` or ``drop``.
        """
        with self._lock:
            launcher = self._free.pop() if self._free else None
        if launcher is None:
            launcher = _Launcher(self.runner, self.scratch)
            with self._lock:
                self._all.append(launcher)
        if self._prepare is not None and not launcher.prepared:
            launcher.prepare(*self._prepare)  # a replacement launcher; runs report any error
        return launcher

    def give_back(self, launcher: _Launcher) -> None:
        """Return a launcher to the free pool after its run.

        Parameters
        ----------
        launcher : _Launcher
            A launcher from ``take``.
        """
        with self._lock:
            self._free.append(launcher)

    def drop(self, launcher: _Launcher) -> None:
        """End a launcher (one whose process died) and forget it.

        Parameters
        ----------
        launcher : _Launcher
            A launcher from ``take``.
        """
        launcher.close()
        with self._lock:
            self._all.remove(launcher)

    def signal(self, sig: int) -> None:
        """Send ``sig`` to every running run's process.

        Parameters
        ----------
        sig : int
            The signal number (``signal.SIGINT``, say).
        """
        with self._lock:
            launchers = list(self._all)
        for launcher in launchers:
            launcher.signal(sig)

    def busy(self) -> bool:
        """Whether some launcher has a run's process going.

        Returns
        -------
        bool
            True while a run's process is alive.
        """
        with self._lock:
            return any(x.pid is not None for x in self._all)

    def close(self) -> None:
        """End every launcher and remove their temporary folders."""
        with self._lock:
            launchers, self._all, self._free = self._all, [], []
        for launcher in launchers:  # all told at once, then waited for
            launcher.close_stdin()
        for launcher in launchers:
            launcher.close()
        shutil.rmtree(self.scratch, ignore_errors=True)


def _hold_signals() -> None:
    """While a sweep stops its runs, signals must not cut that short: the sweep's
    Interruption only records them from now on (without one, SIGINT is ignored)."""
    current = Interruption.current()
    if current is not None:
        current.hold()
    elif threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_local(tasks: list[dict], workers: int | None, launchers: Launchers | None, tally: Tally) -> Iterator[dict]:
    workers = min(workers or default_workers(), max(1, len(tasks)))
    if not tasks:
        return
    own = launchers is None
    if own:
        launchers = Launchers(tasks[0]["runner"])
    stop = threading.Event()

    def one(task: dict) -> dict | None:
        if stop.is_set():
            return None  # never started
        t0 = time.perf_counter()
        marker = attempts(task, t0)
        if marker is not None and marker.get("status") != INTERRUPTED:
            tally.wall(task["run_id"], time.perf_counter() - t0)
        return marker

    def attempts(task: dict, t0: float) -> dict | None:
        """Run ``task`` until it has a result, up to 1 + retries processes."""
        attempt = 0
        while True:
            attempt += 1
            tally.start(task["run_id"])
            if not hasattr(os, "fork"):  # pragma: no cover - Windows
                outcome = _subprocess_run(task, stop)
            else:
                launcher = launchers.take()
                try:
                    outcome = launcher.run(task)
                except (EOFError, OSError, ValueError) as exc:  # the launcher itself died
                    launchers.drop(launcher)
                    outcome = _one_line(f"launcher failed: {exc}")
                else:
                    launchers.give_back(launcher)
                    if outcome == EXIT_STORAGE and launcher.error:
                        raise StorageFull(launcher.error)  # stops the sweep; the run stays unfinished
            if stop.is_set():
                marker = read_marker(task)
                finished = marker is not None and marker.get("run_id") == task["run_id"] and marker.get(
                    "status") in ("ok", "check_failed")
                return marker if finished else _interrupted(task, t0, tally)
            marker = _finish(task, outcome, t0)
            if marker is not None:
                return marker
            if attempt > task.get("retries", 0):  # died: retried enough, record it
                return _died(task, outcome, t0, attempt)

    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="sweep")
    try:
        pending = {pool.submit(one, t) for t in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                marker = fut.result()
                if marker is not None:
                    yield marker
    except BaseException:
        # Ctrl-C (or an error here, a full disk): start no new run, stop the running
        # ones (SIGTERM, then SIGKILL after GRACE_S) and record them as interrupted;
        # a second Ctrl-C must not cut this short
        _hold_signals()
        stop.set()
        pool.shutdown(wait=False, cancel_futures=True)
        launchers.signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE_S
        while launchers.busy() and time.monotonic() < deadline:
            time.sleep(0.02)
        launchers.signal(signal.SIGKILL)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if own:
            launchers.close()


#: tasks in flight on a Dask cluster per worker thread: enough to keep every worker
#: busy while results travel back, few enough that the client holds a bounded number
#: of futures whatever the run count
IN_FLIGHT_PER_THREAD = 4


def _dask_client(workers: int | None, scheduler: str | None):
    """(client, cluster): connected to ``scheduler``, or to a LocalCluster of ``workers``
    processes (cluster None for a scheduler)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler), None  # timeout: dask config distributed.comm.timeouts.connect
        except (OSError, TimeoutError, ValueError) as exc:
            from .spec import SweepError

            raise SweepError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc, 200)})") from None
    cluster = LocalCluster(
        n_workers=workers or default_workers(), threads_per_worker=1, processes=True, dashboard_address=None
    )
    return Client(cluster), cluster


def _in_flight(client) -> int:
    """How many tasks may be in flight: ``IN_FLIGHT_PER_THREAD`` per worker thread
    the cluster has now (at least one worker's worth while none has joined)."""
    threads = sum(client.nthreads().values())
    return IN_FLIGHT_PER_THREAD * max(1, threads)


def _run_dask(tasks: list[dict], workers: int | None, scheduler: str | None, tally: Tally) -> Iterator[dict]:
    """Submit ``tasks`` in bounded batches (``_in_flight``), topping up as results come
    back (``as_completed``), and yield each run's marker once it is recorded."""
    from distributed import as_completed

    client, cluster = _dask_client(workers, scheduler)
    futures: dict = {}
    queue = iter(tasks)

    def submit(n: int) -> list:
        new = []
        for t in itertools.islice(queue, max(0, n)):
            fut = client.submit(dask_task, t, key=f"sweep-{t['run_id']}-{t['base_sha256'][:8]}", pure=False)
            futures[fut] = t
            new.append(fut)
        return new

    try:
        done = as_completed(submit(_in_flight(client)))
        for fut in done:
            task = futures.pop(fut)
            tally.start(task["run_id"])
            try:
                marker = _unpack(task, fut.result())
            except StorageFull:
                raise  # stops the sweep: the run stays unfinished
            except Exception as exc:  # noqa: BLE001 - a task that killed its workers fails one run only
                marker = write_marker(task, ERROR_STATUS, _one_line(f"dask: {type(exc).__name__}: {exc}"))
            fut.release()
            done.update(submit(_in_flight(client) - len(futures)))
            yield marker
    except BaseException:
        _stop_dask(client, futures, tally)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _stop_dask(client, futures: dict, tally: Tally) -> None:
    """Record the tasks executing on a worker now as interrupted (they were started;
    the scheduler's "processing" also lists the tasks queued on each worker) and cancel
    every task in flight."""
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
        ``[TASK.json]``, or ``["--serve", RUNNER]`` for the launcher (``serve``).

    Returns
    -------
    int
        0 when the run produced a result (whatever its status), 1 when it raised,
        2 on bad usage, ``EXIT_STORAGE`` when the disk is full (no marker written).
    """
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--serve":
        serve(argv[1])
        return 0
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
