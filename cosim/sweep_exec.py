"""Execution of sweep runs: one process per run, local or on a dask.distributed cluster.

Every run is one call of the master (``cosim.run.run_file``) in a process of its own:
pythonfmu FMUs whose scripts share a module name collide within one process, and a run
that crashes its process (an FMU aborting, say) must take down nothing but itself.

* Local (default): ``workers`` threads, each with a *launcher* process (``serve``) that
  has imported the master and its heavy dependencies once and forks one child per run,
  so that a run costs a fork rather than an interpreter start (a fresh interpreter per
  run where there is no fork). The child writes its results into the run directory; the
  thread waits for it (with an optional timeout) and reads them back. (multiprocessing's
  forkserver would do the same but re-imports the caller's ``__main__`` in each child.)
* Dask: each run is one task; the task starts ``python -m cosim.sweep_exec TASK.json``
  as a subprocess (dask worker processes are daemonic and may not fork children of
  their own) in a scratch directory on the worker and returns the files of the run
  directory as bytes, so the cluster needs the project installed and the scenario files
  at the same paths, but no shared result filesystem.

A finished run directory holds the master's outputs (``summary.json`` among them), what
the run printed (``run.log``, when anything) and ``sweep_run.json``, written last and atomically: the run's id, index, dimension values,
overrides, the SHA-256 of the base scenario text, its status ("ok", "check_failed",
"fmu_error", or "error" when the master raised or the process died) and the error
message. ``is_done`` uses it to resume: a run is skipped when its ``sweep_run.json``
and ``summary.json`` exist, the overrides and the base scenario are unchanged and the
status is not "error" (errors are retried on the next invocation).
"""
from __future__ import annotations

import atexit
import hashlib
import importlib
import importlib.util
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path

from .sweep_spec import canonical_json

DEFAULT_RUNNER = "cosim.run:run_file"
MARKER = "sweep_run.json"
SUMMARY = "summary.json"
ERROR_STATUS = "error"


def file_digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def make_task(run, base, out_dir, runner: str = DEFAULT_RUNNER, timeout: float | None = None) -> dict:
    """The JSON-able description of one run handed to a worker."""
    return {
        "run_id": run.run_id,
        "index": run.index,
        "values": run.values,
        "overrides": run.overrides,
        "base": str(base),
        "base_sha256": file_digest(base),
        "out_dir": str(out_dir),
        "runner": runner,
        "timeout": timeout,
    }


def read_marker(out_dir) -> dict | None:
    try:
        return json.loads((Path(out_dir) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_done(task: dict) -> bool:
    """True when the run directory holds a finished, current result for ``task``."""
    marker = read_marker(task["out_dir"])
    return (
        marker is not None
        and marker.get("status") != ERROR_STATUS
        and (Path(task["out_dir"]) / SUMMARY).is_file()
        and canonical_json(marker.get("overrides")) == canonical_json(task["overrides"])
        and marker.get("base_sha256") == task["base_sha256"]
    )


def resolve_runner(spec: str) -> Callable:
    """``"package.module:function"`` or ``"path/to/file.py:function"`` -> the callable."""
    module_name, _, func = spec.rpartition(":")
    if not module_name or not func:
        raise ValueError(f"runner {spec!r}: expected 'module:function'")
    if module_name.endswith(".py"):
        name = "_sweep_runner_" + hashlib.sha1(module_name.encode()).hexdigest()[:8]
        loader_spec = importlib.util.spec_from_file_location(name, module_name)
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[name] = module
        loader_spec.loader.exec_module(module)
    else:
        module = importlib.import_module(module_name)
    return getattr(module, func)


def _one_line(text: str, limit: int = 400) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, allow_nan=True), encoding="utf-8")
    os.replace(tmp, path)


def write_marker(task: dict, status: str, error: str = "", wall_time: float | None = None) -> dict:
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
    }
    out = Path(task["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    _write_json_atomic(out / MARKER, marker)
    return marker


def execute(task: dict) -> dict:
    """Run one task in this process (meant to be a fresh one); return and write its marker.

    Never raises for a failing run: the error goes into the marker.
    """
    t0 = time.perf_counter()
    out = Path(task["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    for stale in (MARKER, "error.txt"):  # of an earlier attempt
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
        status = ERROR_STATUS
        error = _one_line(f"{type(exc).__name__}: {exc}")
        (out / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
    return write_marker(task, status, _one_line(error), time.perf_counter() - t0)


LOG = "run.log"


def _isolated(task: dict) -> dict:
    """``execute`` with this process's stdout/stderr going to the run's ``run.log``.

    Warnings and FMU chatter of hundreds of runs would bury the progress bar; the log
    keeps them with the run (deleted when empty).
    """
    out = Path(task["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    log = out / LOG
    sys.stdout.flush()
    sys.stderr.flush()
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        return execute(task)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        if log.stat().st_size == 0:
            log.unlink()


# --------------------------------------------------------------------------- local pool
#: Modules a launcher of the default runner imports once so that its forked runs need
#: not (the master's envelope check uses scipy.signal, about a second to import).
PRELOAD = ("numpy", "scipy.signal", "fmpy")


def serve(runner: str) -> None:
    """The launcher: ``python -m cosim.sweep_exec --serve RUNNER``.

    Reads one task (a JSON line) at a time from stdin, forks a child that runs it
    (``execute`` with its output in run.log) and exits, and answers two JSON lines on
    its stdout: ``{"pid": ...}`` when the child started, ``{"exit": code}`` when it
    ended. The launcher itself never loads an FMU: every child starts from the same
    clean, preloaded state, so a run costs a fork and not an interpreter start, and a
    run that crashes takes down only its own child.
    """
    proto = os.dup(1)
    os.dup2(2, 1)  # stray prints must not corrupt the protocol
    # Ctrl-C reaches the whole process group: the running child records the interruption
    # as its error; the launcher just ends when the sweep closes its stdin.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    module = runner.rpartition(":")[0]
    preload = PRELOAD + (module,) if runner == DEFAULT_RUNNER else (() if module.endswith(".py") else (module,))
    for name in preload:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - preloading is an optimisation only
            pass
    stdin = sys.stdin.buffer
    while True:
        line = stdin.readline()
        if not line:
            return
        task = json.loads(line)
        pid = os.fork()
        if pid == 0:  # the run's own process
            code = 1
            try:
                os.close(proto)
                signal.signal(signal.SIGINT, signal.default_int_handler)
                _isolated(task)
                code = 0
            finally:
                # os._exit skips the interpreter's finalization (pythonfmu FMUs can
                # corrupt the heap there) but also the atexit handlers, among them the
                # master's removal of its extracted FMU folders: run those first.
                try:
                    atexit._run_exitfuncs()
                except BaseException:  # noqa: BLE001
                    pass
                os._exit(code)
        os.write(proto, (json.dumps({"pid": pid}) + "\n").encode())
        _, status = os.waitpid(pid, 0)
        os.write(proto, (json.dumps({"exit": os.waitstatus_to_exitcode(status)}) + "\n").encode())


class _Launcher:
    """The sweep side of one ``serve`` process (one per worker thread)."""

    def __init__(self, runner: str):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cosim.sweep_exec", "--serve", runner],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            bufsize=0,
        )
        self._buf = b""
        self.used = False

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

    def run(self, task: dict) -> int | str:
        """Run ``task`` in a forked child; its exit code, or "timeout"."""
        self.used = True
        self.proc.stdin.write((json.dumps(task) + "\n").encode())
        pid = self._message(None)["pid"]
        reply = self._message(task.get("timeout"))
        if reply is None:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._message(None)
            return "timeout"
        return reply["exit"]

    def close(self) -> None:
        if not self.used:  # still preloading, perhaps: nothing to wait for
            self.proc.kill()
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _subprocess_run(task: dict) -> int | str:
    """Fallback without fork (Windows): a fresh interpreter per run."""
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "task.json"
        spec.write_text(json.dumps(task), encoding="utf-8")
        try:
            proc = subprocess.run([sys.executable, "-m", "cosim.sweep_exec", str(spec)], timeout=task.get("timeout"),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            return "timeout"
        return proc.returncode


def _finish(task: dict, outcome, t0: float) -> dict:
    """The marker of a run after its process ended with ``outcome`` (exit code or "timeout")."""
    if outcome == "timeout":
        return write_marker(task, ERROR_STATUS, f"timeout after {task['timeout']} s", time.perf_counter() - t0)
    marker = read_marker(task["out_dir"])
    if marker is None or marker.get("run_id") != task["run_id"]:
        return write_marker(task, ERROR_STATUS, f"worker process died with exit code {outcome}",
                            time.perf_counter() - t0)
    return marker


# --------------------------------------------------------------------------- dask
def _pack_dir(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def dask_task(task: dict) -> dict[str, bytes]:
    """Run ``task`` on a dask worker in a subprocess; return the run directory's files."""
    scratch = Path(tempfile.mkdtemp(prefix=f"sweep-{task['run_id']}-"))
    try:
        remote = dict(task, out_dir=str(scratch / "run"))
        spec = scratch / "task.json"
        spec.write_text(json.dumps(remote), encoding="utf-8")
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "cosim.sweep_exec", str(spec)],
                capture_output=True,
                text=True,
                timeout=task.get("timeout"),
            )
            died = None if read_marker(remote["out_dir"]) else (
                f"worker process died with exit code {proc.returncode}: {_one_line(proc.stderr[-300:])}"
            )
        except subprocess.TimeoutExpired:
            died = f"timeout after {task['timeout']} s"
        if died:
            write_marker(remote, ERROR_STATUS, died, time.perf_counter() - t0)
        return _pack_dir(Path(remote["out_dir"]))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _unpack(task: dict, files: dict[str, bytes]) -> dict:
    out = Path(task["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).unlink(missing_ok=True)
    for name, data in files.items():
        if name == MARKER:
            continue
        target = out / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    marker = json.loads(files[MARKER])
    marker["base"] = task["base"]
    _write_json_atomic(out / MARKER, marker)  # last: the completion marker
    return marker


# --------------------------------------------------------------------------- driver
def run_tasks(
    tasks: list[dict],
    workers: int | None = None,
    scheduler: str | None = None,
    dask_local: bool = False,
    progress: bool | None = None,
    launchers: Launchers | None = None,
) -> Iterator[dict]:
    """Execute ``tasks`` and yield their markers as they finish (completion order).

    ``workers``: local processes (default all cores) or, with ``dask_local``, the
    LocalCluster's worker processes. ``scheduler``: address of a running dask scheduler.
    ``progress``: tqdm bar (default: when stderr is a terminal). ``launchers``: started
    ``Launchers`` to use for a local run (the caller closes them).
    """
    if progress is None:
        progress = sys.stderr.isatty()
    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", dynamic_ncols=True)
    try:
        if scheduler or dask_local:
            source = _run_dask(tasks, workers, scheduler)
        else:
            source = _run_local(tasks, workers, launchers)
        not_ok = {"check_failed": 0, "fmu_error": 0, ERROR_STATUS: 0}
        for marker in source:
            if bar is not None:
                if marker["status"] in not_ok:
                    not_ok[marker["status"]] += 1
                    bar.set_postfix_str(", ".join(f"{n} {k}" for k, n in not_ok.items() if n), refresh=False)
                bar.update(1)
            yield marker
    finally:
        if bar is not None:
            bar.close()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover
        return max(1, os.cpu_count() or 1)


class Launchers:
    """The launcher processes of a local sweep, started ahead of use.

    ``Launchers(runner, n)`` starts ``n`` launchers at once so that their preloading
    (about a second) overlaps whatever the caller does before the first run (reading
    the sweep, validating the base scenario); ``close()`` ends them.
    """

    def __init__(self, runner: str, n: int = 0):
        self.runner = runner
        self._lock = threading.Lock()
        self._all: list[_Launcher] = []
        self._free: list[_Launcher] = []
        if hasattr(os, "fork"):
            for _ in range(n):
                self._add(_Launcher(runner))

    def _add(self, launcher: _Launcher) -> None:
        with self._lock:
            self._all.append(launcher)
            self._free.append(launcher)

    def take(self) -> _Launcher:
        with self._lock:
            if self._free:
                return self._free.pop()
        launcher = _Launcher(self.runner)
        with self._lock:
            self._all.append(launcher)
        return launcher

    def give_back(self, launcher: _Launcher) -> None:
        with self._lock:
            self._free.append(launcher)

    def drop(self, launcher: _Launcher) -> None:
        launcher.close()
        with self._lock:
            self._all.remove(launcher)

    def close(self) -> None:
        with self._lock:
            launchers, self._all, self._free = self._all, [], []
        for launcher in launchers:
            launcher.close()


def _run_local(tasks: list[dict], workers: int | None, launchers: Launchers | None = None) -> Iterator[dict]:
    workers = min(workers or default_workers(), max(1, len(tasks)))
    if not tasks:
        return
    own = launchers is None
    if own:
        launchers = Launchers(tasks[0]["runner"])

    def one(task: dict) -> dict:
        t0 = time.perf_counter()
        if not hasattr(os, "fork"):  # pragma: no cover - Windows
            return _finish(task, _subprocess_run(task), t0)
        launcher = launchers.take()
        try:
            outcome = launcher.run(task)
        except (EOFError, OSError, ValueError) as exc:  # the launcher itself died
            launchers.drop(launcher)
            return write_marker(task, ERROR_STATUS, _one_line(f"launcher failed: {exc}"), time.perf_counter() - t0)
        launchers.give_back(launcher)
        return _finish(task, outcome, t0)

    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="sweep")
    try:
        pending = {pool.submit(one, t) for t in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
    finally:
        # on an interruption start no new run; the running ones finish or die with SIGINT
        pool.shutdown(wait=True, cancel_futures=True)
        if own:
            launchers.close()


def _run_dask(tasks: list[dict], workers: int | None, scheduler: str | None) -> Iterator[dict]:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler)  # timeout: dask config distributed.comm.timeouts.connect
        except (OSError, TimeoutError, ValueError) as exc:
            from .sweep_spec import SweepError

            raise SweepError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc, 200)})") from None
    else:
        cluster = LocalCluster(
            n_workers=workers or default_workers(), threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    try:
        futures = {}
        for t in tasks:
            fut = client.submit(dask_task, t, key=f"sweep-{t['run_id']}-{t['base_sha256'][:8]}", pure=False)
            futures[fut] = t
        for fut in as_completed(list(futures)):
            task = futures[fut]
            try:
                marker = _unpack(task, fut.result())
            except Exception as exc:  # noqa: BLE001 - a lost worker fails one run only
                marker = write_marker(task, ERROR_STATUS, _one_line(f"dask: {type(exc).__name__}: {exc}"))
            fut.release()
            yield marker
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.sweep_exec TASK.json``: run one task in this process
    (``--serve RUNNER``: the launcher, see ``serve``)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--serve":
        serve(argv[1])
        return 0
    if len(argv) != 1:
        print("usage: python -m cosim.sweep_exec TASK.json", file=sys.stderr)
        return 2
    task = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    marker = _isolated(task)
    return 0 if marker["status"] != ERROR_STATUS else 1


if __name__ == "__main__":
    _code = main()
    # as in the launcher's children: skip the interpreter's finalization, where
    # pythonfmu FMUs can corrupt the heap, after the atexit handlers
    sys.stdout.flush()
    sys.stderr.flush()
    atexit._run_exitfuncs()
    os._exit(_code)
